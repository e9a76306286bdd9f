"""Camera files read back with cv2.FileStorage, runecal.camera.read_camera, mrcal and YAML;
exports hold the calibration exactly or are refused."""

import json
import types

import numpy as np
import pytest

from runecal.camera import builtin_camera, read_camera
from runecal.calibrate import CalibrationParams, calibrate, projection_error_vs_truth
from runecal.observations import synthetic_observations
from runecal.calibrate.export import (default_ros_camera_name, export_refusal, kalibr_camchain, model_export_refusal,
                                      ros_camera_info, ros_camera_name, splined_approximation_px, splined_note,
                                      write_outputs)
from runecal.testing.synthetic import sample_views


@pytest.fixture(scope="module")
def obs(grid):
    cam = builtin_camera("mild")  # k3 = 0: the opencv4 model holds this lens exactly
    rts = sample_views(cam, (297.0, 210.0), 12, np.random.default_rng(8))
    return cam, synthetic_observations(cam, grid[0], rts, 0.1, np.random.default_rng(1))


@pytest.fixture(scope="module")
def result(grid, obs):
    return calibrate(obs[1], grid[0], CalibrationParams())


@pytest.fixture(scope="module")
def result4(grid, obs):
    return calibrate(obs[1], grid[0], CalibrationParams(model="opencv4"))


def test_files_read_back(result, tmp_path):
    import cv2
    import mrcal
    import yaml

    out = write_outputs(result, tmp_path / "camera.yaml", exports=("ros",), inputs={"argv": ["x"]})
    assert out["skipped"] == {}
    fs = cv2.FileStorage(str(tmp_path / "camera.yaml"), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), result.camera.K, rtol=1e-12)
    np.testing.assert_allclose(fs.getNode("distortion_coefficients").mat().ravel(), result.camera.dist, rtol=1e-12)
    assert int(fs.getNode("image_width").real()) == 1280 and int(fs.getNode("image_height").real()) == 960
    assert fs.getNode("rms_per_point_px").real() == pytest.approx(result.rms_per_point_px)
    assert fs.getNode("rms_per_coordinate_px").real() == pytest.approx(result.rms_per_coordinate_px)
    assert "sqrt(2)" in fs.getNode("rms_definition").string()
    assert fs.getNode("sigma_fx").real() == pytest.approx(result.sigma["fx"])
    fs.release()
    cam = read_camera(tmp_path / "camera.yaml")
    assert cam.lens_model == "opencv5" and cam.extra["sigma_k1"] == pytest.approx(result.sigma["k1"])

    m = mrcal.cameramodel(str(tmp_path / "camera.cameramodel"))
    lens, intr = m.intrinsics()
    assert lens == "LENSMODEL_OPENCV5"
    # the .cameramodel text keeps 10 significant digits: relative rounding <= 5e-10
    np.testing.assert_allclose(intr, result.intrinsics, rtol=1e-9)
    assert m.optimization_inputs() is not None  # uncertainty can be recomputed from the file

    d = json.loads((tmp_path / "camera.json").read_text())
    assert d["rms_per_point_px"] == pytest.approx(result.rms_per_point_px) and d["inputs"] == {"argv": ["x"]}
    assert len(d["iterations"]) == len(result.history) and len(d["views"]) == result.observations.n_views

    ros = yaml.safe_load((tmp_path / "camera_ros.yaml").read_text())
    assert ros["distortion_model"] == "plumb_bob" and ros["camera_name"] == "camera"
    np.testing.assert_allclose(np.reshape(ros["camera_matrix"]["data"], (3, 3)), result.camera.K)
    np.testing.assert_allclose(ros["distortion_coefficients"]["data"], result.camera.dist)


def _radtan_project(intrinsics, coeffs, p_cam):
    """Kalibr's pinhole-radtan projection, written from its definition (k1 k2 radial, p1 p2 tangential)."""
    fx, fy, cx, cy = intrinsics
    k1, k2, p1, p2 = coeffs
    x, y = p_cam[:, 0] / p_cam[:, 2], p_cam[:, 1] / p_cam[:, 2]
    r2 = x * x + y * y
    rad = k1 * r2 + k2 * r2 * r2
    xd = x + x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y + y * rad + 2 * p2 * x * y + p1 * (r2 + 2 * y * y)
    return np.c_[fx * xd + cx, fy * yd + cy]


def test_kalibr_export_of_an_opencv4_calibration_projects_as_the_camera(result4, obs, tmp_path):
    import mrcal
    import yaml

    write_outputs(result4, tmp_path / "cam.yaml", exports=("kalibr", "ros"))
    kal = yaml.safe_load((tmp_path / "cam_kalibr_camchain.yaml").read_text())["cam0"]
    assert kal["camera_model"] == "pinhole" and kal["distortion_model"] == "radtan"
    assert kal["resolution"] == [1280, 960] and kal["cam_overlaps"] == []
    # rays over the whole field of view: Kalibr's projection of the file equals mrcal's of the
    # .cameramodel (the same camera) to rounding
    m = mrcal.cameramodel(str(tmp_path / "cam.cameramodel"))
    lens, intr = m.intrinsics()
    assert lens == "LENSMODEL_OPENCV4"
    u, v = np.meshgrid(np.linspace(0, 1279, 17), np.linspace(0, 959, 13))
    p = mrcal.unproject(np.c_[u.ravel(), v.ravel()].astype(float), lens, intr)
    q_kalibr = _radtan_project(kal["intrinsics"], kal["distortion_coeffs"], p)
    np.testing.assert_allclose(q_kalibr, np.c_[u.ravel(), v.ravel()], atol=1e-6)
    # and the opencv4 fit of this k3 = 0 lens is as good as the opencv5 one (within its noise)
    assert projection_error_vs_truth(result4.camera, obs[0])[0] < 0.05
    ros = yaml.safe_load((tmp_path / "cam_ros.yaml").read_text())
    assert ros["distortion_model"] == "plumb_bob" and ros["camera_name"] == "cam"
    np.testing.assert_array_equal(ros["distortion_coefficients"]["data"], np.r_[result4.camera.dist, 0.0])


def test_kalibr_refuses_k3_and_nothing_is_written(result, tmp_path):
    (tmp_path / "camera.yaml").write_text("earlier\n")
    with pytest.raises(ValueError, match="--model opencv4"):
        write_outputs(result, tmp_path / "camera.yaml", exports=("ros", "kalibr"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["camera.yaml"]
    assert (tmp_path / "camera.yaml").read_text() == "earlier\n"
    # the strong lens's k3: dropping it moves the image corners by tens of pixels, and the reason says so
    strong = builtin_camera("strong")
    text, why = kalibr_camchain(strong)
    assert text is None and "k3 = -0.03" in why and "--model opencv4" in why
    shift = float(why.split("up to ")[1].split(" px")[0])
    _, _, d = projection_error_vs_truth(strong.replace(dist=strong.dist[:4]), strong, fit_rotation=False)
    assert shift == pytest.approx(np.max(np.linalg.norm(d, axis=1)), abs=0.006) and shift > 10


def test_exports_refuse_what_they_cannot_hold():
    mild = builtin_camera("mild")
    prism = mild.replace(dist=np.r_[mild.dist, 0, 0, 0, 0.1, 0, 0, 0])
    assert ros_camera_info(prism)[0] is None and "thin-prism" in ros_camera_info(prism)[1]
    assert kalibr_camchain(prism)[0] is None
    # opencv12 with every prism term zero is rational_polynomial exactly
    rational = mild.replace(dist=np.r_[mild.dist, 0.01, 0, 0, 0, 0, 0, 0])
    text, _ = ros_camera_info(rational)
    assert "rational_polynomial" in text and text.count("cols: 8") == 1
    assert export_refusal(rational, "ros") == "" and "k4 = 0.01" in export_refusal(rational, "kalibr")
    assert export_refusal(mild.replace(dist=mild.dist[:4]), "kalibr") == ""
    assert export_refusal(mild, "kalibr") == ""  # opencv5 whose k3 is exactly 0 is radtan exactly
    for model in ("opencv5", "opencv8", "opencv12", "splined"):
        assert "--model opencv4" in model_export_refusal(model, "kalibr")
    assert model_export_refusal("opencv4", "kalibr") == ""
    assert [m for m in ("opencv4", "opencv5", "opencv8", "opencv12", "splined")
            if model_export_refusal(m, "ros")] == ["opencv12"]
    with pytest.raises(ValueError):
        write_outputs(None, "x.yaml", exports=("matlab",))
    with pytest.raises(ValueError):
        model_export_refusal("opencv5", "matlab")


def test_ros_camera_name_follows_camera_info_manager():
    import re

    for good in ("camera", "left_cam2", "2cam", "A_b_9"):
        assert ros_camera_name(good) == good
    for bad in ("", "runecal-opencv5", "my cam", "cam/left", "caméra", "a.b"):
        with pytest.raises(ValueError, match="letters, digits"):
            ros_camera_name(bad)
    for stem in ("camera", "my-cam.v2", "---", "left cam", "cam_ros"):
        n = default_ros_camera_name(stem)
        assert re.fullmatch(r"[A-Za-z0-9_]+", n)
    assert default_ros_camera_name("my-cam.v2") == "my_cam_v2" and default_ros_camera_name("---") == "camera"
    with pytest.raises(ValueError):
        ros_camera_info(builtin_camera("mild"), name="runecal-opencv5")


def test_splined_approximation_is_the_projection_difference():
    import mrcal

    cam = builtin_camera("mild")
    other = cam.replace(dist=cam.dist + np.r_[0.002, 0, 0, 0, 0])
    model = mrcal.cameramodel(intrinsics=("LENSMODEL_OPENCV5", np.r_[other.fx, other.fy, other.cx, other.cy,
                                                                     other.dist]), imagersize=cam.size)
    res = types.SimpleNamespace(lens_model="splined", mrcal_model=model, camera=cam)
    rms, mx = splined_approximation_px(res)
    expect, _, d = projection_error_vs_truth(other, cam)
    assert rms == pytest.approx(expect, rel=1e-6) and mx == pytest.approx(np.max(np.linalg.norm(d, axis=1)), rel=1e-6)
    assert rms > 0.1 and mx > rms
    note = splined_note(res)
    assert "opencv8 approximation" in note and f"{rms:.3f} px RMS" in note
    same = types.SimpleNamespace(lens_model="splined", mrcal_model=mrcal.cameramodel(
        intrinsics=("LENSMODEL_OPENCV5", np.r_[cam.fx, cam.fy, cam.cx, cam.cy, cam.dist]), imagersize=cam.size),
        camera=cam)
    assert splined_approximation_px(same)[1] < 1e-6
    assert splined_note(types.SimpleNamespace(lens_model="opencv5")) == ""


def test_mrcal_projection_uncertainty_is_sane(result):
    from runecal.calibrate import projection_uncertainty_map

    q, s = projection_uncertainty_map(result.mrcal_model, grid=(8, 6))
    assert q.shape == (6, 8, 2) and s.shape == (6, 8)
    # centre of the image better known than its corners; everything a fraction of the noise
    assert s[2:4, 3:5].mean() < s[[0, 0, -1, -1], [0, -1, 0, -1]].mean()
    assert np.all(s < 0.5) and np.all(s > 0)
