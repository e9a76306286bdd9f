"""rig.yaml written and read back (by runecal and by plain OpenCV), ROS / Kalibr exports."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from runecal.camera import Camera
from runecal.errors import CameraFileError
from runecal.stereo import (Rig, essential_matrix, fundamental_matrix, kalibr_camchain, read_rig, rectify,
                            ros_camera_info_pair, write_kalibr_camchain, write_rig, write_ros_camera_info_pair)
from runecal.testing.rigs import true_rig


@pytest.fixture
def rig():
    cl, cr, rt_rl = true_rig()
    return Rig(cl, cr, rt_rl)


def test_rig_yaml_read_back_by_opencv(tmp_path, rig):
    import cv2

    path = tmp_path / "rig.yaml"
    write_rig(path, rig, extra={"rms_per_point_px": 0.31, "sigma_baseline_mm": 0.012,
                                "parameters": {"reject_k": 4.0}, "sigma_T": np.array([0.01, 0.02, 0.03])})
    assert not [p for p in tmp_path.iterdir() if p.name != "rig.yaml"]  # no temporary left behind
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    K1, D1, K2, D2 = (fs.getNode(k).mat() for k in ("K1", "D1", "K2", "D2"))
    R, T, E, F = (fs.getNode(k).mat() for k in ("R", "T", "E", "F"))
    R1, R2, P1, P2, Q = (fs.getNode(k).mat() for k in ("R1", "R2", "P1", "P2", "Q"))
    w, h = int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())
    rms = fs.getNode("rms_per_point_px").real()
    fs.release()
    assert np.allclose(K1, rig.camera_left.K) and np.allclose(D2.ravel(), rig.camera_right.dist)
    assert np.allclose(R, rig.R) and np.allclose(T.ravel(), rig.T)
    assert np.allclose(E, essential_matrix(rig.rt_right_left))
    assert np.allclose(F, fundamental_matrix(rig.camera_left, rig.camera_right, rig.rt_right_left))
    assert (w, h) == rig.camera_left.size and rms == 0.31
    # plain OpenCV can use what it read: rectify again and get the same matrices
    out = cv2.stereoRectify(K1, D1, K2, D2, (w, h), R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
    for a, b in zip(out[:5], (R1, R2, P1, P2, Q)):
        assert np.allclose(a, b)


def test_rig_yaml_round_trip(tmp_path, rig):
    path = tmp_path / "sub" / "rig.yaml"
    write_rig(path, rig, extra={"sigma_rotation_deg": 0.002, "note": "hello"})
    back, rect = read_rig(path)
    assert np.allclose(back.rt_right_left, rig.rt_right_left, atol=1e-12)
    assert np.allclose(back.camera_right.K, rig.camera_right.K)
    assert back.camera_left.size == rig.camera_left.size
    assert back.extra["sigma_rotation_deg"] == 0.002 and back.extra["note"] == "hello"
    assert "runecal_version" in back.extra
    ref = rectify(rig.camera_left, rig.camera_right, rig.rt_right_left)
    assert np.allclose(rect.P2, ref.P2) and rect.roi1 == ref.roi1 and rect.horizontal


def test_read_rig_errors(tmp_path):
    with pytest.raises(CameraFileError, match="not found"):
        read_rig(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\n---\nimage_width: 10\nimage_height: 10\n")
    with pytest.raises(CameraFileError, match="missing"):
        read_rig(bad)


def test_ros_pair(tmp_path, rig):
    rect = rectify(rig.camera_left, rig.camera_right, rig.rt_right_left)
    pl, pr = write_ros_camera_info_pair(tmp_path, rig, rect)
    left, right = yaml.safe_load(pl.read_text()), yaml.safe_load(pr.read_text())
    assert left["distortion_model"] == "plumb_bob" and left["image_width"] == 1280
    assert np.allclose(np.reshape(left["camera_matrix"]["data"], (3, 3)), rig.camera_left.K)
    assert np.allclose(np.reshape(right["rectification_matrix"]["data"], (3, 3)), rect.R2)
    P2 = np.reshape(right["projection_matrix"]["data"], (3, 4))
    # ROS: Tx = -fx' * B with B in metres (the rectified baseline is all along x)
    assert P2[0, 3] == pytest.approx(-P2[0, 0] * rig.baseline_mm / 1000, rel=1e-9)
    twelve = Rig(rig.camera_left.replace(dist=np.r_[rig.camera_left.dist, 0, 0, 0, 0.01, 0, 0, 0]),
                 rig.camera_right, rig.rt_right_left)
    with pytest.raises(ValueError, match="thin-prism"):
        ros_camera_info_pair(twelve, rect)


def test_kalibr_camchain(tmp_path, rig):
    four = Rig(rig.camera_left.replace(dist=rig.camera_left.dist[:4]),
               rig.camera_right.replace(dist=np.r_[rig.camera_right.dist[:4], 0.0]), rig.rt_right_left)
    d = yaml.safe_load(write_kalibr_camchain(tmp_path / "camchain.yaml", four).read_text())
    T = np.array(d["cam1"]["T_cn_cnm1"])
    # maps cam0 (left) coordinates to cam1 (right), metres
    p_left_m = np.array([0.1, -0.05, 0.8])
    p_right_mm = rig.R @ (p_left_m * 1000) + rig.T
    assert np.allclose((T @ np.r_[p_left_m, 1])[:3] * 1000, p_right_mm)
    assert d["cam0"]["intrinsics"] == pytest.approx([four.camera_left.fx, four.camera_left.fy,
                                                     four.camera_left.cx, four.camera_left.cy])
    assert d["cam1"]["resolution"] == [1280, 960] and d["cam0"]["distortion_model"] == "radtan"
    assert d["cam0"]["cam_overlaps"] == [1] and d["cam1"]["cam_overlaps"] == [0]
    # radtan holds k1 k2 p1 p2 only: a non-zero k3 is refused, naming the model to use and how
    # far dropping it would move the projection
    with pytest.raises(ValueError, match="opencv4") as e:
        kalibr_camchain(Rig(rig.camera_left.replace(dist=np.r_[rig.camera_left.dist[:4], 0.02]),
                            rig.camera_right, rig.rt_right_left))
    moved = float(str(e.value).split("up to ")[1].split(" px")[0])
    assert 2 < moved < 8  # k3 r^6 r f at the corner (r ~ 0.8 normalized): 0.02 * 0.26 * 0.8 * 1000 ~ 4 px
    with pytest.raises(ValueError, match="radtan"):
        kalibr_camchain(Rig(rig.camera_left.replace(dist=np.r_[rig.camera_left.dist, 0.1, 0, 0]),
                            rig.camera_right, rig.rt_right_left))


def test_rig_validates():
    cam = Camera(K=np.eye(3), dist=[], size=(10, 10))
    with pytest.raises(ValueError):
        Rig(cam, cam, np.r_[0, 0, 0, np.nan, 0, 0])
