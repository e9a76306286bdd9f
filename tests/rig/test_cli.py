"""`runecal rig` end to end on synthetic detections of a real RUNE board (three cameras, one pair bridged)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from runecal.camera import R_from_r, compose_rt, invert_rt, write_camera
from runecal.cli import main
from runecal.rig import read_multi_rig, synthetic_frame_observations
from runecal.stereo import rotation_angle_deg
from runecal.targets.layout import rune_board
from runecal.targets.model import write_target
from ..stereo.test_cli import _detections
from runecal.testing.rigs import bridged_poses, three_cameras

SIGMA = 0.1


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    d = tmp_path_factory.mktemp("rig_session")
    target = rune_board()
    write_target(d / "target.json", target)
    cams, rt = three_cameras()
    rng = np.random.default_rng(21)
    poses, drop = bridged_poses(5, rng, target.points, z_range=(550, 800), spread=0.1)
    obs = synthetic_frame_observations(cams, rt, target.points, poses, SIGMA, rng, drop=drop)
    for c, name in enumerate(obs.camera_names):
        # a camera misses a frame: no file at all for it (not an empty detection)
        keep = [f for f in range(obs.n_frames) if len(obs.point_index[f][c])]
        files = [f"{name}/{name}_{f:04d}.png" for f in keep]
        doc = _detections(target, [obs.point_index[f][c] for f in keep], [obs.q[f][c] for f in keep],
                          cams[c].size, files)
        (d / f"{name}.json").write_text(json.dumps(doc))
        write_camera(d / f"{name}.yaml", cams[c].replace(dist=cams[c].dist[:4]))
    return d, cams, rt


def _run(d, *extra):
    return main(["rig", "--target", str(d / "target.json"), "--cam", f"cam0={d / 'cam0.json'}",
                 "--cam", f"cam1={d / 'cam1.json'}", "--cam", f"cam2={d / 'cam2.json'}", "--quiet", *extra])


def test_cli_full_run(session, capsys):
    import cv2
    import mrcal
    import yaml

    d, cams, rt = session
    rc = _run(d, "-o", str(d / "rig.yaml"), "--model", "opencv4", "--report", str(d / "report"),
              "--export", "kalibr", "--export", "ros")
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "bridged" in out and "cam0 -> cam2" in out
    rig = read_multi_rig(d / "rig.yaml")
    assert rig.names == ("cam0", "cam1", "cam2") and rig.reference == 0
    ex = rig.extra["cameras_extra"]
    for k in (1, 2):
        st = ex[k]["sigma_T_mm"].ravel()
        assert np.all(np.abs(rig.rt_cam_ref[k][3:] - rt[k][3:]) < 4 * st)
        assert rotation_angle_deg(R_from_r(rig.rt_cam_ref[k][:3]), R_from_r(rt[k][:3])) < 3 * ex[k]["sigma_rotation_deg"]
    assert rig.extra["rms_per_point_px"] == pytest.approx(SIGMA * np.sqrt(2), rel=0.1)
    assert json.loads(rig.extra["inputs"])["reference"] == "cam0"
    # plain OpenCV reads the pair table: cam0 -> cam2 (bridged) maps cam0 coordinates to cam2's
    fs = cv2.FileStorage(str(d / "rig.yaml"), cv2.FILE_STORAGE_READ)
    pairs = fs.getNode("pairs")
    p02 = [pairs.at(i) for i in range(pairs.size()) if pairs.at(i).getNode("b").string() == "cam2"
           and pairs.at(i).getNode("a").string() == "cam0"][0]
    T02, sT02 = p02.getNode("T").mat().ravel(), p02.getNode("sigma_T_mm").mat().ravel()
    assert int(p02.getNode("shared_frames").real()) == 0
    fs.release()
    truth02 = compose_rt(rt[2], invert_rt(rt[0]))
    assert np.all(np.abs(T02 - truth02[3:]) < 4 * sT02)
    models = [mrcal.cameramodel(str(d / "rig_mrcal" / f"cam{c}.cameramodel")) for c in range(3)]
    rt20 = mrcal.compose_rt(models[2].extrinsics_rt_fromref(), mrcal.invert_rt(models[0].extrinsics_rt_fromref()))
    assert np.allclose(rt20[3:], T02, atol=1e-9)
    chain = yaml.safe_load((d / "rig_kalibr_camchain.yaml").read_text())
    assert chain["cam0"]["cam_overlaps"] == [1] and chain["cam1"]["cam_overlaps"] == [0, 2]
    for f in ("rig_ros/cam0.yaml", "rig_ros/cam2.yaml", "report/index.html", "report/rig3d.png",
              "report/covisibility.png", "report/residuals.png", "report/per_frame.png"):
        assert (d / f).is_file(), f
    assert not list(d.rglob(".runecal-tmp-*"))


def test_cli_fixed_intrinsics_and_another_reference(session, capsys):
    d, cams, rt = session
    rc = _run(d, "-o", str(d / "rig_fixed.yaml"), "--fix", f"cam1={d / 'cam1.yaml'}", "--reference", "cam1")
    assert rc == 0, capsys.readouterr()
    rig = read_multi_rig(d / "rig_fixed.yaml")
    assert rig.reference == 1 and np.all(rig.rt_cam_ref[1] == 0)
    assert np.allclose(rig.cameras[1].K, cams[1].K) and np.all(rig.extra["cameras_extra"][1]["sigma_intrinsics"] == 0)
    truth = compose_rt(rt[2], invert_rt(rt[1]))
    st = rig.extra["cameras_extra"][2]["sigma_T_mm"].ravel()
    assert np.all(np.abs(rig.rt_cam_ref[2][3:] - truth[3:]) < 4 * st)


@pytest.mark.parametrize("argv, msg, code", [
    (["--model", "opencv5", "--export", "kalibr"], "--model opencv4", 2),
    (["--reference", "cam7"], "no such camera", 2),
    (["--fix", "cam9=x.yaml"], "no camera cam9", 2),
    (["--cam", "cam0=elsewhere.json"], "given twice", 2),
    (["--cam", "bad name=x"], "camera name", 2),
])
def test_cli_bad_input_is_one_line(session, capsys, argv, msg, code):
    d, _, _ = session
    rc = _run(d, "-o", str(d / "bad.yaml"), *argv)
    err = capsys.readouterr().err
    assert rc == code and msg in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (d / "bad.yaml").exists() and not (d / "bad_mrcal").exists()


def test_cli_disconnected_cameras_name_the_groups(session, tmp_path, capsys):
    d, _, _ = session
    # cam0 and cam2 alone never share a frame: {cam0} | {cam2}
    rc = main(["rig", "--target", str(d / "target.json"), "--cam", f"cam0={d / 'cam0.json'}",
               "--cam", f"cam2={d / 'cam2.json'}", "--fix", f"cam0={d / 'cam0.yaml'}", "--fix", f"cam2={d / 'cam2.yaml'}",
               "-o", str(tmp_path / "rig.yaml"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and len(err.strip().splitlines()) == 1, err
    assert "{cam0} | {cam2}" in err or "both cameras" in err
    assert not (tmp_path / "rig.yaml").exists()


class _FakeBoard:
    def __init__(self, idx, xy):
        self.point_index, self.xy = idx, xy

    def __len__(self):
        return len(self.point_index)


class _FakeDetections:
    """What ``detect_paths`` returns per image, for a folder session without rendering."""

    def __init__(self, path, size, idx, xy):
        self.path, self.size, self.skipped, self.reason = path, size, False, ""
        self.board = _FakeBoard(idx, xy)

    def __bool__(self):
        return len(self.board) > 0


def test_cli_folders_matched_by_stem(tmp_path, monkeypatch, capsys):
    """Folders of images named <camera>_<frame>.png, each camera missing some frames."""
    import runecal.detect as dp

    target = rune_board()
    write_target(tmp_path / "target.json", target)
    cams, rt = three_cameras()
    rng = np.random.default_rng(31)
    poses, drop = bridged_poses(4, rng, target.points, z_range=(550, 800), spread=0.1)
    obs = synthetic_frame_observations(cams, rt, target.points, poses, SIGMA, rng, drop=drop)
    truth = {}
    for c, name in enumerate(obs.camera_names):
        (tmp_path / name).mkdir()
        write_camera(tmp_path / f"{name}.yaml", cams[c])
        for f in range(obs.n_frames):
            if len(obs.point_index[f][c]):
                p = tmp_path / name / f"{name}_{f:04d}.png"
                p.write_bytes(b"")  # listed by name only: detection is replaced below
                truth[str(p)] = (cams[c].size, obs.point_index[f][c], obs.q[f][c])
    seen_cameras = []

    def fake_detect_paths(paths, target, camera=None, **kw):
        seen_cameras.append(camera)
        return [_FakeDetections(str(p), *truth[str(p)]) for p in paths]

    monkeypatch.setattr(dp, "detect_paths", fake_detect_paths)
    argv = ["rig", "--target", str(tmp_path / "target.json"), "-o", str(tmp_path / "rig.yaml"), "--quiet"]
    for name in obs.camera_names:
        argv += ["--cam", f"{name}={tmp_path / name}", "--fix", f"{name}={tmp_path / name}.yaml"]
    rc = main(argv)
    assert rc == 0, capsys.readouterr()
    # the fixed cameras were used for detection, and the frames matched across folders
    assert all(c is not None for c in seen_cameras)
    rig = read_multi_rig(tmp_path / "rig.yaml")
    frames = json.loads(rig.extra["inputs"])["frames"]
    assert sorted(frames) == [f"{f:04d}" for f in range(obs.n_frames)]
    assert frames["0000"]["cam2"] is None and frames["0007"]["cam0"] is None
    for k in (1, 2):
        st = rig.extra["cameras_extra"][k]["sigma_T_mm"].ravel()
        assert np.all(np.abs(rig.rt_cam_ref[k][3:] - rt[k][3:]) < 4 * st)
