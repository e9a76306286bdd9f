"""runecal calibrate on a detections.json (no images: the loop is skipped with a note)."""

import json

import numpy as np
import pytest

from runecal.camera import builtin_camera, read_camera
from runecal.cli import main
from runecal.calibrate import projection_error_vs_truth
from runecal.observations import synthetic_observations
from runecal.testing.synthetic import sample_views
from runecal.fileio import write_json
from runecal.targets.model import TagPlacement, Target, write_target


@pytest.fixture(scope="module")
def files(tmp_path_factory, grid):
    P = grid[0]
    n = len(P)
    tags = tuple(TagPlacement(family="rune129", id=i, center=(100.0 + i, 100.0), radius=40.0,
                              codeword=np.zeros(43, int)) for i in range((n + 128) // 129))
    k = np.arange(n)
    target = Target(name="grid", kind="rune", sheet_size=(297.0, 210.0), tags=tags, dot_tag=k // 129,
                    dot_layer=(k % 129) // 43, dot_sector=k % 43, dot_xyz=P, dot_radius=np.full(n, 2.5))
    d = tmp_path_factory.mktemp("cli")
    write_target(d / "target.json", target)
    cam = builtin_camera("mild")
    obs = synthetic_observations(cam, P, sample_views(cam, (297.0, 210.0), 12, np.random.default_rng(5)), 0.1,
                                 np.random.default_rng(6))
    images = []
    for v in range(obs.n_views):
        idx = obs.point_index[v]
        dots = [{"layer": int(target.dot_layer[i]), "sector": int(target.dot_sector[i]), "xy": list(q),
                 "xy_ellipse": list(q), "residual": 0.0} for i, q in zip(idx, obs.q[v])]
        tags_json = []
        for t in range(len(tags)):
            m = target.dot_tag[idx] == t
            tags_json.append({"family": "rune129", "id": t, "rotation": 0, "errors": 0, "erasures": 0,
                              "margin": 10, "dots": [x for x, keep in zip(dots, m) if keep]})
        images.append({"path": f"img{v:02d}.png", "size": [1280, 960], "tags": tags_json})
    write_json(d / "detections.json", {"runecal": "0.1.0", "target": {}, "images": images})
    return d, cam


def test_cli_calibrate_from_detections(files, capsys):
    d, cam = files
    rc = main(["calibrate", "--target", str(d / "target.json"), str(d / "detections.json"), "-o",
               str(d / "out" / "camera.yaml"), "--export", "ros", "--export", "kalibr", "--report", str(d / "rep"),
               "--model", "opencv4", "--camera-name", "front_left"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "re-localisation loop skipped" in out and "RMS per point" in out
    est = read_camera(d / "out" / "camera.yaml")
    assert projection_error_vs_truth(est, cam)[0] < 0.1
    for f in ["camera.json", "camera.cameramodel", "camera_ros.yaml", "camera_kalibr_camchain.yaml"]:
        assert (d / "out" / f).is_file(), f
    for f in ["index.html", "summary.txt", "residuals.png", "histogram.png", "per_image_rms.png", "coverage.png",
              "distortion.png", "uncertainty.png", "iterations.png"]:
        assert (d / "rep" / f).is_file(), f
    j = json.loads((d / "out" / "camera.json").read_text())
    assert j["inputs"]["argv"][:2] == ["runecal", "calibrate"]
    # what the run cost, per stage, wall and CPU (the process and its workers)
    t = j["timings"]
    assert t["calibrate"]["cpu_s"] > 0 and t["calibrate"]["wall_s"] > 0 and t["detect"]["cpu_s"] >= 0
    assert "time: detect" in out and "CPU" in out
    assert "camera_name: front_left\n" in (d / "out" / "camera_ros.yaml").read_text()


def test_cli_equal_weights(files, capsys):
    d, cam = files
    outs = {}
    for name, extra in (("noise", []), ("equal", ["--equal-weights"])):
        rc = main(["calibrate", "--target", str(d / "target.json"), str(d / "detections.json"), "-o",
                   str(d / name / "camera.yaml"), "--quiet", *extra])
        assert rc == 0
        outs[name] = capsys.readouterr().out
        assert projection_error_vs_truth(read_camera(d / name / "camera.yaml"), cam)[0] < 0.1
    # the weights line says how the dots were weighed: spread with the noise model, none without
    assert "weights 1.00-1.00 x the median" in outs["equal"]
    assert "weights 1.00-1.00 x the median" not in outs["noise"]


@pytest.mark.parametrize("extra, says", [(["--export", "kalibr"], "--model opencv4"),
                                         (["--export", "ros", "--model", "opencv12"], "--model opencv8"),
                                         (["--export", "ros", "--camera-name", "left-cam"], "letters, digits")])
def test_cli_inexact_export_refused_before_running(files, capsys, extra, says):
    d, _ = files
    out = d / "refused"
    rc = main(["calibrate", "--target", str(d / "target.json"), str(d / "detections.json"), "-o",
               str(out / "camera.yaml"), *extra])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and says in err
    assert not out.exists()


def test_cli_bad_input_is_one_line(files, capsys):
    d, _ = files
    rc = main(["calibrate", "--target", str(d / "missing.json"), str(d / "detections.json"), "-o", str(d / "c.yaml")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "error" in err
    rc = main(["calibrate", "--target", str(d / "target.json"), str(d / "detections.json"), "-o", str(d / "c.txt")])
    assert rc == 2 and ".yaml" in capsys.readouterr().err
