"""runecal check from the command line: verdicts, exit status, outputs, clean errors."""

import json
from pathlib import Path

import numpy as np
import pytest

from runecal.calibrate.export import write_outputs
from runecal.cli import main
from runecal.fileio import write_json

from .conftest import TARGET, session, true_camera

ROOT = Path(__file__).resolve().parents[2]


def _detections(path: Path, obs) -> Path:
    """A detections.json holding ``obs`` (board dots only; the images are not on disk)."""
    images = [{"path": f"view_{v:03d}.png", "size": list(obs.image_size), "tags": [], "reason": "",
               "board": {"point_index": obs.point_index[v].tolist(), "xy": obs.q[v].tolist()}}
              for v in range(obs.n_views)]
    write_json(path, {"format": "runecal-detections-1", "images": images})
    return path


@pytest.fixture(scope="module")
def camera_file(tmp_path_factory, calibration):
    d = tmp_path_factory.mktemp("cal")
    write_outputs(calibration, d / "camera.yaml", inputs={"target": str(ROOT / TARGET)})
    return d / "camera.yaml"


def test_consistent_exit_0(tmp_path, camera_file, target, capsys):
    dets = _detections(tmp_path / "good.json", session(true_camera(), target.points, target, 30))
    code = main(["check", str(camera_file), str(dets), "--json", str(tmp_path / "out.json"), "--report",
                 str(tmp_path / "rep")])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "VERDICT: CONSISTENT (exit status 0)" in out and "per coordinate" in out
    doc = json.loads((tmp_path / "out.json").read_text())
    assert doc["verdict"] == "consistent" and doc["exit_code"] == 0 and doc["runecal"]
    cam = doc["cameras"]["camera"]
    assert cam["parameter_test"]["done"] and len(cam["views"]) == 10
    assert (tmp_path / "rep" / "index.html").is_file() and (tmp_path / "rep" / "residual_map.png").is_file()
    assert (tmp_path / "rep" / "compare" / "index.html").is_file()


def test_focal_change_exit_3_or_4(tmp_path, camera_file, target, capsys):
    cam = true_camera()
    bent = cam.replace(K=cam.K @ np.diag([1.02, 1.0, 1.0]))
    dets = _detections(tmp_path / "bent.json", session(bent, target.points, target, 31))
    code = main(["check", str(camera_file), str(dets)])
    out = capsys.readouterr().out
    assert code in (3, 4), out
    assert "moved: fx" in out
    # the pose-only tests alone see it too (residuals far beyond the calibration's noise)
    code = main(["check", str(camera_file), str(dets), "--quiet", "--no-recalibrate"])
    out = capsys.readouterr().out
    assert code in (3, 4) and out.strip().startswith("VERDICT:") and len(out.strip().splitlines()) == 1


@pytest.mark.parametrize("args, message", [
    (["nothere.yaml", "x.json"], "camera file not found"),
    (["{cam}"], "give the images"),
    (["{cam}", "{small}"], "the camera images are 320x240, the calibration is for 640x480"),
    (["{cam}", "{good}", "--target", "nothere.json"], "target not found"),
    (["{cam}", "{good}", "--alpha", "3"], "alpha must be in (0, 1)"),
    (["{cam}", "{good}", "--left", "a"], "--left/--right/--cam need --rig"),
    (["--rig", "{cam}", "--cam", "left"], "--cam takes NAME=PATH"),
])
def test_bad_input_exit_2_one_line(tmp_path, camera_file, target, capsys, args, message):
    obs = session(true_camera(), target.points, target, 32, n_views=3)
    good = _detections(tmp_path / "g.json", obs)
    small = _detections(tmp_path / "s.json", obs.__class__(point_index=obs.point_index, q=obs.q, image_size=(320, 240)))
    argv = [a.format(cam=camera_file, good=good, small=small) for a in args]
    out_json = tmp_path / "never.json"
    assert main(["check", *argv, "--json", str(out_json)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("runecal check: error:") and message in err[0], err
    assert not out_json.exists() and not list(tmp_path.glob(".never.json*"))


def test_target_found_next_to_the_calibration(tmp_path, calibration, target, capsys, monkeypatch):
    """camera.json names the target relative to where calibrate ran: found next to camera.yaml too."""
    import shutil

    d = tmp_path / "cal"
    d.mkdir()
    shutil.copy(ROOT / TARGET, d / "board.json")
    write_outputs(calibration, d / "camera.yaml", inputs={"target": "board.json"})
    dets = _detections(tmp_path / "g.json", session(true_camera(), target.points, target, 33, n_views=4))
    monkeypatch.chdir(tmp_path)
    assert main(["check", str(d / "camera.yaml"), str(dets), "--no-recalibrate", "--quiet"]) == 0
    assert "CONSISTENT" in capsys.readouterr().out


def test_a_bowed_print_is_checked_as_the_calibration_measured_it(tmp_path, target, capsys):
    """New photos of the same bowed, scaled print: consistent against the print the calibration
    measured (camera.json's target_deformation), not against the flat design."""
    from runecal.calibrate import CalibrationParams, calibrate
    from runecal.targets.deform import SheetDeformation

    sheet = SheetDeformation.bowed(target.sheet_size, bow_x=2.0, bow_y=-1.0, scale_x=1.0015)
    printed = sheet.apply(target.points)
    cal = calibrate(session(true_camera(), printed, target, 41, n_views=12), target.points,
                    CalibrationParams(max_iterations=0, deformation="quadratic"), sheet_size=target.sheet_size)
    assert cal.deformation is not None
    write_outputs(cal, tmp_path / "camera.yaml", inputs={"target": str(ROOT / TARGET)})
    dets = _detections(tmp_path / "again.json", session(true_camera(), printed, target, 42))
    code = main(["check", str(tmp_path / "camera.yaml"), str(dets), "--no-recalibrate", "--json",
                 str(tmp_path / "out.json")])
    out = capsys.readouterr().out
    assert code == 0, out
    import re

    m = re.search(r"target as the calibration measured the print: .* bow \+(\d\.\d+) / -(\d\.\d+) mm", out)
    assert m and abs(float(m.group(1)) - 2.0) < 0.15 and abs(float(m.group(2)) - 1.0) < 0.15, out
    assert json.loads((tmp_path / "out.json").read_text())["parameters"]["designed_target"] is False
    code = main(["check", str(tmp_path / "camera.yaml"), str(dets), "--no-recalibrate", "--designed-target"])
    out = capsys.readouterr().out
    assert code in (3, 4), out
