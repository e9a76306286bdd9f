"""calibrate(): exact and noisy recovery against ground truth, every lens model."""

import numpy as np
import pytest

from runecal.camera import Camera, builtin_camera
from runecal.calibrate import (CalibrationParams, calibrate, intrinsics_covariance, intrinsics_vector,
                               projection_error_vs_truth)
from runecal.observations import Observations, synthetic_observations
from runecal.testing.synthetic import sample_views
from runecal.errors import CalibrationError


def test_exact_recovery_noise_free(session):
    cam, P, rts = session
    obs = synthetic_observations(cam, P, rts, 0.0, np.random.default_rng(0))
    res = calibrate(obs, P, CalibrationParams(max_iterations=0))
    np.testing.assert_allclose(intrinsics_vector(res.camera), intrinsics_vector(cam), rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(res.rt_cam_board, rts, atol=1e-7)
    assert res.rms_per_coordinate_px < 1e-6
    assert projection_error_vs_truth(res.camera, cam)[0] < 1e-6
    assert not res.rejected_points and not res.rejected_views


def test_noisy_recovery_within_the_noise(session):
    """Each intrinsic within 4.5 sigma of the truth, sigma = Cramer-Rao bound at the truth."""
    cam, P, rts = session
    sigma = 0.15
    obs = synthetic_observations(cam, P, rts, sigma, np.random.default_rng(7))
    res = calibrate(obs, P, CalibrationParams())
    view, pidx, _, _ = obs.flat()
    crb = np.sqrt(np.diag(intrinsics_covariance(cam, rts, P, view, pidx, sigma)))
    z = (intrinsics_vector(res.camera) - intrinsics_vector(cam)) / crb
    assert np.all(np.abs(z) < 4.5), z
    # RMS per coordinate estimates the noise: 2N ~ 8000 coordinates, relative sd ~ 1/sqrt(4N) < 1 %
    assert abs(res.rms_per_coordinate_px / sigma - 1) < 0.05
    assert res.rms_per_point_px == pytest.approx(np.sqrt(2) * res.rms_per_coordinate_px)
    # reported sigma agrees with the bound to 10 %
    est = np.array([res.sigma[k] for k in ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]])
    np.testing.assert_allclose(est, crb, rtol=0.1)
    # rejections: k = 4 rejects exp(-8) = 3.4e-4 of good dots
    assert len(res.rejected_points) <= 3.4e-4 * obs.n_observations + 4


@pytest.mark.parametrize("model,dist", [
    ("opencv8", [-0.3, 0.1, 0.0005, -0.0003, 0.01, 0.05, -0.02, 0.01]),
    ("opencv12", [-0.2, 0.05, 0.0005, -0.0003, 0.0, 0.0, 0.0, 0.0, 0.002, -0.001, 0.001, 0.0005]),
])
def test_exact_recovery_rich_models(model, dist, grid):
    cam = Camera(K=np.array([[950.0, 0, 645.0], [0, 948.0, 475.0], [0, 0, 1]]), dist=np.array(dist), size=(1280, 960))
    rts = sample_views(cam, (297.0, 210.0), 20, np.random.default_rng(2))
    obs = synthetic_observations(cam, grid[0], rts, 0.0, np.random.default_rng(0))
    res = calibrate(obs, grid[0], CalibrationParams(model=model))
    assert len(res.camera.dist) == len(dist)
    assert projection_error_vs_truth(res.camera, cam)[0] < 1e-5
    np.testing.assert_allclose(res.camera.K, cam.K, atol=1e-4)


def test_projection_error_matches_mrcal_projection_diff():
    import mrcal

    cam = builtin_camera("strong")
    est = cam.replace(K=cam.K + np.array([[0.5, 0, 0.8], [0, 0.3, -0.6], [0, 0, 0]]),
                      dist=cam.dist + np.array([0.001, 0, 0, 0, 0]))
    models = [mrcal.cameramodel(intrinsics=("LENSMODEL_OPENCV5", intrinsics_vector(c)), imagersize=c.size)
              for c in (est, cam)]
    diff, *_ = mrcal.projection_diff(models, gridn_width=40, gridn_height=30, use_uncertainties=False)
    ours, _, d = projection_error_vs_truth(est, cam, grid=(40, 30))
    # mrcal's grid includes the image edges and fits a full transform at infinity: agree to 15 %
    assert ours == pytest.approx(float(np.sqrt(np.mean(diff ** 2))), rel=0.15)
    assert projection_error_vs_truth(cam, cam)[0] < 1e-9
    # without the rotation fit the error can only be larger
    assert projection_error_vs_truth(est, cam, fit_rotation=False)[0] >= ours


def test_too_few_views_is_a_calibration_error(grid):
    cam = builtin_camera("mild")
    obs = synthetic_observations(cam, grid[0], sample_views(cam, (297.0, 210.0), 2, np.random.default_rng(1)),
                                 0.1, np.random.default_rng(0))
    with pytest.raises(CalibrationError, match="views"):
        calibrate(obs, grid[0])


def test_misuse_is_value_error(grid):
    cam = builtin_camera("mild")
    obs = synthetic_observations(cam, grid[0], sample_views(cam, (297.0, 210.0), 4, np.random.default_rng(1)),
                                 0.1, np.random.default_rng(0))
    with pytest.raises(ValueError):
        calibrate(obs, grid[0][:10])  # indices out of range
    with pytest.raises(ValueError):
        CalibrationParams(model="fisheye")
    with pytest.raises(TypeError):
        calibrate("obs", grid[0])
    with pytest.raises(ValueError):
        Observations(point_index=([0, 0],), q=([[1, 2], [3, 4]],), image_size=(10, 10))


def test_unobserved_target_points_are_fine(grid):
    """mrcal needs observed points numbered without gaps: points nobody saw must not matter."""
    cam = builtin_camera("mild")
    P = grid[0]
    obs = synthetic_observations(cam, P, sample_views(cam, (297.0, 210.0), 8, np.random.default_rng(9)), 0.0,
                                 np.random.default_rng(0))
    keep = [(i % 3 != 0) & (i > 40) for i in obs.point_index]
    res = calibrate(obs.select(keep), P, CalibrationParams())
    assert projection_error_vs_truth(res.camera, cam)[0] < 1e-6
