"""`runecal stereo` end to end on synthetic detections of a real RUNE board (and drawn images)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from runecal.camera import R_from_r, write_camera
from runecal.cli import main
from runecal.stereo import (read_rig, rotation_angle_deg, synthetic_rig_observations)
from runecal.targets.layout import rune_board
from runecal.targets.model import write_target
from runecal.testing.rigs import stereo_board_poses, true_rig

SIGMA = 0.1


def _detections(target, idx_list, q_list, size, names):
    images = []
    for idx, q, name in zip(idx_list, q_list, names):
        tags = {}
        for k, xy in zip(idx, q):
            ti = int(target.dot_tag[k])
            t = target.tags[ti]
            tags.setdefault(ti, {"family": t.family, "id": int(t.id), "margin": 10, "dots": []})["dots"].append(
                {"layer": int(target.dot_layer[k]), "sector": int(target.dot_sector[k]), "xy": [float(v) for v in xy]})
        images.append({"path": name, "size": list(size), "tags": list(tags.values())})
    return {"runecal": "test", "format": "runecal-detections-1", "images": images}


def _draw(cam, q, path):
    import cv2

    img = np.full((cam.size[1], cam.size[0]), 220, np.uint8)
    for u, v in q:
        cv2.circle(img, (int(round(u * 4)), int(round(v * 4))), 16, 30, -1, cv2.LINE_AA, shift=2)
    cv2.imwrite(str(path), img)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    d = tmp_path_factory.mktemp("stereo_session")
    target = rune_board()
    write_target(d / "target.json", target)
    cl, cr, rt_rl = true_rig()
    rng = np.random.default_rng(11)
    pts = target.points
    poses = stereo_board_poses(10, rng, pts, z_range=(500, 800))
    obs = synthetic_rig_observations(cl, cr, rt_rl, pts, poses, SIGMA, rng, drop_right=[3])
    (d / "left").mkdir()
    (d / "right").mkdir()
    ln = [f"left/view_{i:03d}.png" for i in range(obs.n_pairs)]
    rn = [f"right/view_{i:03d}.png" for i in range(obs.n_pairs)]
    for i in (0, 1):  # two drawn pairs are enough for the rectified example
        _draw(cl, obs.q_left[i], d / ln[i])
        _draw(cr, obs.q_right[i], d / rn[i])
    (d / "left.json").write_text(json.dumps(_detections(target, obs.point_index_left, obs.q_left, cl.size, ln)))
    (d / "right.json").write_text(json.dumps(_detections(target, obs.point_index_right, obs.q_right, cr.size, rn)))
    write_camera(d / "cam_left.yaml", cl)
    write_camera(d / "cam_right.yaml", cr)
    return d, (cl, cr, rt_rl)


def test_cli_full_run(session, capsys):
    d, (cl, cr, rt_rl) = session
    rc = main(["stereo", "--target", str(d / "target.json"), "--left", str(d / "left.json"),
               "--right", str(d / "right.json"), "-o", str(d / "rig.yaml"), "--report", str(d / "report"),
               "--export", "ros", "--export", "kalibr", "--model", "opencv4", "--maps"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "baseline" in out and "per point" in out and "per coordinate" in out
    rig, rect = read_rig(d / "rig.yaml")
    sb = rig.extra["sigma_baseline_mm"]
    sr = rig.extra["sigma_rotation_deg"]
    assert 0 < sb < 0.2 and 0 < sr < 0.1
    assert abs(rig.baseline_mm - np.linalg.norm(rt_rl[3:])) < 4 * sb
    assert rotation_angle_deg(rig.R, R_from_r(rt_rl[:3])) < 3 * sr
    assert rig.extra["rms_per_point_px"] == pytest.approx(SIGMA * np.sqrt(2), rel=0.1)
    assert rig.extra["n_pairs_used"] == 10
    assert json.loads(rig.extra["inputs"])["fix_intrinsics"] is None
    for f in ("rig_ros/left.yaml", "rig_ros/right.yaml", "rig_kalibr_camchain.yaml", "rig_maps.npz",
              "report/index.html", "report/report.json", "report/per_pair.png", "report/residuals.png",
              "report/rectified_pair.png"):
        assert (d / f).is_file(), f
    rep = json.loads((d / "report" / "report.json").read_text())
    assert rep["pairs"][3]["n_dots_right"] == 0 and rep["pairs"][3]["epipolar_rms_px"] is None
    assert rep["example_pair"] in (0, 1)
    maps = np.load(d / "rig_maps.npz")
    assert maps["left_x"].shape == (cl.size[1], cl.size[0])
    import yaml

    chain = yaml.safe_load((d / "rig_kalibr_camchain.yaml").read_text())
    T = np.array(chain["cam1"]["T_cn_cnm1"])
    assert np.allclose(T[:3, :3], rig.R) and np.allclose(T[:3, 3] * 1000, rig.T)
    assert chain["cam0"]["cam_overlaps"] == [1]
    # one mrcal model per camera; composing their extrinsics gives the rig's transform
    import mrcal

    ml = mrcal.cameramodel(str(d / "rig_mrcal" / "left.cameramodel"))
    mr = mrcal.cameramodel(str(d / "rig_mrcal" / "right.cameramodel"))
    rt_rl_files = mrcal.compose_rt(mr.rt_cam_ref(), mrcal.invert_rt(ml.rt_cam_ref()))
    np.testing.assert_allclose(rt_rl_files, rig.rt_right_left, atol=1e-9)


def test_cli_kalibr_needs_a_model_radtan_holds(session, capsys):
    d, _ = session
    rc = main(["stereo", "--target", str(d / "target.json"), "--left", str(d / "left.json"),
               "--right", str(d / "right.json"), "-o", str(d / "rig5.yaml"), "--export", "kalibr"])
    err = capsys.readouterr().err
    assert rc == 2 and "--model opencv4" in err
    assert not (d / "rig5.yaml").exists()


def test_cli_fixed_intrinsics(session, capsys):
    d, (cl, cr, rt_rl) = session
    rc = main(["stereo", "--target", str(d / "target.json"), "--left", str(d / "left.json"),
               "--right", str(d / "right.json"), "-o", str(d / "rig_fixed.yaml"),
               "--fix-intrinsics", str(d / "cam_left.yaml"), str(d / "cam_right.yaml")])
    assert rc == 0, capsys.readouterr()
    rig, _ = read_rig(d / "rig_fixed.yaml")
    assert np.allclose(rig.camera_left.K, cl.K) and np.allclose(rig.camera_right.dist, cr.dist)
    assert np.all(rig.extra["sigma_intrinsics_1"] == 0)
    assert abs(rig.baseline_mm - np.linalg.norm(rt_rl[3:])) < 4 * rig.extra["sigma_baseline_mm"]


@pytest.mark.parametrize("argv, msg", [
    (["--left", "nope.json", "--right", "nope2.json"], "not found"),
    (["--left", "{d}/left.json", "--right", "{d}/right"], "one detections.json per camera"),
    (["--left", "{d}/left.json", "--right", "{d}/right.json", "--alpha", "3"], "alpha"),
    (["--left", "{d}/left.json", "--right", "{d}/right.json", "--fix-intrinsics", "{d}/none.yaml", "{d}/x.yaml"],
     "not found"),
])
def test_cli_bad_input_is_one_line(session, capsys, argv, msg):
    d, _ = session
    argv = [a.format(d=d) for a in argv]
    rc = main(["stereo", "--target", str(d / "target.json"), "-o", str(d / "bad.yaml")] + argv)
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
