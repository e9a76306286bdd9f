"""rig.yaml, mrcal cameramodels, Kalibr camchain and ROS camera_info of an N-camera rig."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from runecal.camera import transform_points
from runecal.errors import CameraFileError
from runecal.rig import (MultiRig, kalibr_camchain_multi, read_multi_rig, ros_camera_info_multi, write_cameramodels,
                         write_multi_rig)
from runecal.testing.rigs import three_cameras


@pytest.fixture
def rig():
    cams, rt = three_cameras()
    cams = [c.replace(dist=c.dist[:4]) for c in cams]  # opencv4: what Kalibr's radtan holds exactly
    return MultiRig(tuple(cams), ("cam0", "cam1", "cam2"), rt, reference=0)


def test_rig_yaml_read_by_opencv_and_back(tmp_path, rig):
    import cv2

    path = tmp_path / "rig.yaml"
    write_multi_rig(path, rig, extra={"rms_per_point_px": 0.3, "parameters": {"reject_k": 4.0}},
                    camera_extra=[{"sigma_baseline_mm": 0.0}, {"sigma_baseline_mm": 0.1}, {"sigma_baseline_mm": 0.2}],
                    pairs=[{"a": "cam0", "b": "cam2", "rt_b_a": rig.rt_between(0, 2), "sigma_baseline_mm": 0.2}])
    assert [p.name for p in tmp_path.iterdir()] == ["rig.yaml"]  # no temporary left behind
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    cams = fs.getNode("cameras")
    assert cams.size() == 3 and fs.getNode("reference").string() == "cam0"
    K2 = cams.at(2).getNode("K").mat()
    R2, T2 = cams.at(2).getNode("R_cam_ref").mat(), cams.at(2).getNode("T_cam_ref").mat().ravel()
    pair = fs.getNode("pairs").at(0)
    Rp, Tp = pair.getNode("R").mat(), pair.getNode("T").mat().ravel()
    fs.release()
    assert np.allclose(K2, rig.cameras[2].K)
    p_ref = np.array([[30.0, -20.0, 700.0]])
    # p_cam = R_cam_ref p_ref + T_cam_ref, and the pair's R, T map cam0 to cam2
    assert np.allclose(p_ref @ R2.T + T2, transform_points(rig.rt_cam_ref[2], p_ref))
    assert np.allclose(p_ref @ Rp.T + Tp, p_ref @ R2.T + T2)
    back = read_multi_rig(path)
    assert back.names == rig.names and back.reference == 0
    assert np.allclose(back.rt_cam_ref, rig.rt_cam_ref, atol=1e-12)
    assert np.allclose(back.cameras[1].dist, rig.cameras[1].dist) and back.cameras[1].size == (1280, 960)
    assert back.extra["rms_per_point_px"] == 0.3 and back.extra["cameras_extra"][2]["sigma_baseline_mm"] == 0.2


def test_read_multi_rig_errors(tmp_path):
    with pytest.raises(CameraFileError, match="not found"):
        read_multi_rig(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\n---\nK1: 1\n")
    with pytest.raises(CameraFileError, match="cameras"):
        read_multi_rig(bad)


def test_cameramodels_load_in_mrcal_with_consistent_extrinsics(tmp_path, rig):
    import mrcal

    paths = write_cameramodels(tmp_path, rig)
    models = [mrcal.cameramodel(str(p)) for p in paths]
    for m, cam, rt in zip(models, rig.cameras, rig.rt_cam_ref):
        lens, intr = m.intrinsics()
        assert lens == "LENSMODEL_OPENCV4" and np.allclose(intr, np.r_[cam.fx, cam.fy, cam.cx, cam.cy, cam.dist])
        assert np.allclose(m.extrinsics_rt_fromref(), rt)
    # mrcal's own composition of two models gives the pair transform (cam0 -> cam2)
    rt_20 = mrcal.compose_rt(models[2].extrinsics_rt_fromref(), mrcal.invert_rt(models[0].extrinsics_rt_fromref()))
    assert np.allclose(rt_20, rig.rt_between(0, 2), atol=1e-9)
    # and mrcal projects a point seen by camera 1 exactly as runecal does
    p_ref = np.array([40.0, 10.0, 800.0])
    p1 = mrcal.transform_point_rt(models[1].extrinsics_rt_fromref(), p_ref)
    assert np.allclose(mrcal.project(p1, *models[1].intrinsics()),
                       rig.cameras[1].project(transform_points(rig.rt_cam_ref[1], p_ref[None]))[0], atol=1e-9)


def test_kalibr_camchain_chain_and_overlaps(rig):
    d = yaml.safe_load(kalibr_camchain_multi(rig, overlaps=[[1], [0, 2], [1]]))
    assert sorted(d) == ["cam0", "cam1", "cam2"] and "T_cn_cnm1" not in d["cam0"]
    p0 = np.array([0.05, -0.02, 0.9])  # metres, camera 0
    p = np.r_[p0, 1.0]
    for n in (1, 2):
        p = np.array(d[f"cam{n}"]["T_cn_cnm1"]) @ p
    # the chain cam0 -> cam1 -> cam2 maps camera-0 coordinates to camera 2's
    assert np.allclose(p[:3] * 1000, transform_points(rig.rt_between(0, 2), p0[None] * 1000)[0])
    assert d["cam0"]["cam_overlaps"] == [1] and d["cam1"]["cam_overlaps"] == [0, 2]
    assert d["cam2"]["distortion_model"] == "radtan" and d["cam2"]["resolution"] == [1280, 960]
    k3 = MultiRig(tuple(c.replace(dist=np.r_[c.dist, 0.01]) for c in rig.cameras), rig.names, rig.rt_cam_ref)
    with pytest.raises(ValueError, match="--model opencv4"):
        kalibr_camchain_multi(k3)
    zero_k3 = MultiRig(tuple(c.replace(dist=np.r_[c.dist, 0.0]) for c in rig.cameras), rig.names, rig.rt_cam_ref)
    assert "radtan" in kalibr_camchain_multi(zero_k3)  # opencv5 with k3 = 0 is radtan exactly


def test_ros_camera_info_per_camera(rig):
    named = MultiRig(rig.cameras, ("front-left", "2nd cam", "rear.right"), rig.rt_cam_ref)
    out = ros_camera_info_multi(named)
    assert [n for n, _ in out] == ["front_left", "cam_2nd_cam", "rear_right"]
    for (name, text), cam in zip(out, rig.cameras):
        d = yaml.safe_load(text)
        assert d["camera_name"] == name and d["distortion_model"] == "plumb_bob"
        assert np.allclose(np.reshape(d["camera_matrix"]["data"], (3, 3)), cam.K)


def test_multirig_validates():
    cams, rt = three_cameras()
    with pytest.raises(ValueError, match="unique"):
        MultiRig(tuple(cams), ("a", "a", "b"), rt)
    with pytest.raises(ValueError):
        MultiRig(tuple(cams), ("a", "b"), rt)
