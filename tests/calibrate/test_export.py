"""Camera files read back with cv2.FileStorage, runecal.camera.read_camera, mrcal and YAML."""

import json

import numpy as np
import pytest

from runecal.camera import builtin_camera, read_camera
from runecal.calibrate import CalibrationParams, calibrate, projection_error_vs_truth, synthetic_observations
from runecal.calibrate.export import kalibr_camchain, ros_camera_info, write_outputs
from runecal.calibrate.synthetic import sample_views


@pytest.fixture(scope="module")
def result(grid):
    cam = builtin_camera("mild")
    rts = sample_views(cam, (297.0, 210.0), 12, np.random.default_rng(8))
    obs = synthetic_observations(cam, grid[0], rts, 0.1, np.random.default_rng(1))
    return calibrate(obs, grid[0], CalibrationParams())


def test_files_read_back(result, tmp_path):
    import cv2
    import mrcal
    import yaml

    out = write_outputs(result, tmp_path / "camera.yaml", exports=("ros", "kalibr"), inputs={"argv": ["x"]})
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
    np.testing.assert_allclose(intr, result.intrinsics, rtol=1e-10)
    assert m.optimization_inputs() is not None  # uncertainty can be recomputed from the file

    d = json.loads((tmp_path / "camera.json").read_text())
    assert d["rms_per_point_px"] == pytest.approx(result.rms_per_point_px) and d["inputs"] == {"argv": ["x"]}
    assert len(d["iterations"]) == len(result.history) and len(d["views"]) == result.observations.n_views

    ros = yaml.safe_load((tmp_path / "camera_ros.yaml").read_text())
    assert ros["distortion_model"] == "plumb_bob"
    np.testing.assert_allclose(np.reshape(ros["camera_matrix"]["data"], (3, 3)), result.camera.K)
    kal = yaml.safe_load((tmp_path / "camera_kalibr_camchain.yaml").read_text())
    assert kal["cam0"]["distortion_model"] == "radtan" and kal["cam0"]["resolution"] == [1280, 960]
    np.testing.assert_allclose(kal["cam0"]["intrinsics"], result.camera.K[[0, 1, 0, 1], [0, 1, 2, 2]])


def test_exports_refuse_what_they_cannot_hold():
    cam = builtin_camera("mild").replace(dist=np.r_[builtin_camera("mild").dist, 0, 0, 0, 0.1, 0, 0, 0])
    assert ros_camera_info(cam)[0] is None and "12" in ros_camera_info(cam)[1]
    assert kalibr_camchain(cam)[0] is None
    strong = builtin_camera("strong")
    text, note = kalibr_camchain(strong)
    assert "k3" in note and text.startswith("#")
    with pytest.raises(ValueError):
        write_outputs(None, "x.yaml", exports=("matlab",))


def test_mrcal_projection_uncertainty_is_sane(result):
    from runecal.calibrate import projection_uncertainty_map

    q, s = projection_uncertainty_map(result.mrcal_model, grid=(8, 6))
    assert q.shape == (6, 8, 2) and s.shape == (6, 8)
    # centre of the image better known than its corners; everything a fraction of the noise
    assert s[2:4, 3:5].mean() < s[[0, 0, -1, -1], [0, -1, 0, -1]].mean()
    assert np.all(s < 0.5) and np.all(s > 0)
