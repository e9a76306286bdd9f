"""runecal.check: the tests' levels and powers against synthetic ground truth."""

import numpy as np
import pytest

from runecal.calibrate import CalibrationParams, calibrate
from runecal.check import (CheckParams, Reference, check_observations, fit_poses, global_test, parameter_test,
                           reference_from_camera, spatial_test)

from .conftest import SIGMA, session, true_camera


def _ref(cal):
    doc = {"covariance": cal.covariance, "covariance_order": ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]}
    return reference_from_camera(cal.camera, doc)


def test_reference_fields(calibration):
    ref = _ref(calibration)
    assert ref.noise_source == "noise_sigma_px"
    # the calibration's dof-corrected noise estimate recovers the simulated noise (2N >> 1 dof)
    assert ref.noise_sigma_px == pytest.approx(SIGMA, rel=0.05)
    assert ref.covariance is not None and set(ref.sigma) == set(ref.names)
    bare = reference_from_camera(calibration.camera.replace(extra={"rms_per_point_px": 0.1}))
    assert bare.noise_sigma_px == pytest.approx(0.1 / np.sqrt(2)) and bare.covariance is None
    with pytest.raises(TypeError):
        reference_from_camera("camera.yaml")


def test_pose_fit_recovers_truth(target):
    cam = true_camera()
    rng = np.random.default_rng(3)
    from runecal.observations import synthetic_observations
    from runecal.render import sample_poses

    rt = sample_poses(cam, target, 4, rng)
    obs = synthetic_observations(cam, target.points, rt, 0.0, rng, margin_px=2.0)
    fit = fit_poses(cam, obs, target.points)
    assert fit.view_used.all() and fit.n_rejected_dots == 0
    # noise-free dots: the pose is exact to round-off (translation in mm, rotation in rad)
    assert np.max(np.abs(fit.rt_cam_board - rt)) < 1e-6
    assert max(np.max(np.abs(r)) for r in fit.residuals) < 1e-6


def test_consistent_session(calibration, target):
    ref = _ref(calibration)
    obs = session(true_camera(), target.points, target, 20)
    b = calibrate(obs, target.points, CalibrationParams(max_iterations=0))
    res = check_observations(ref, obs, target.points, recalibration=b)
    assert res.verdict == "consistent" and res.exit_code == 0, res.reasons
    # sqrt(chi2 / dof) of white noise is 1 within a few sqrt(1 / (2 dof))
    assert abs(res.global_.noise_ratio - 1) < 5 / np.sqrt(2 * res.global_.dof)
    assert res.params_test and not res.params_test.rejected and not res.params_test.moved


def test_focal_change_is_flagged_and_named(calibration, target):
    ref = _ref(calibration)
    cam = true_camera()
    bent = cam.replace(K=cam.K @ np.diag([1.02, 1.0, 1.0]))   # fx + 2 %
    obs = session(bent, target.points, target, 21)
    b = calibrate(obs, target.points, CalibrationParams(max_iterations=0))
    res = check_observations(ref, obs, target.points, recalibration=b)
    assert res.verdict in ("degraded", "invalid") and res.exit_code in (3, 4)
    assert "fx" in res.params_test.moved
    row = {r.name: r for r in res.params_test.rows}["fx"]
    # the re-estimate finds the 2 % (10.4 px) within a few of its sigmas
    assert row.diff == pytest.approx(0.02 * cam.fx, abs=5 * np.hypot(row.sigma_a, row.sigma_b))


def test_too_few_views_is_invalid(calibration, target):
    obs = session(true_camera(), target.points, target, 22, n_views=2)
    res = check_observations(_ref(calibration), obs, target.points)
    assert res.verdict == "invalid" and res.exit_code == 4
    assert "usable in 2 of 2" in res.reasons[0]
    assert not res.params_test and res.params_test.reason == "not asked"


def test_noise_level_test(calibration, target):
    """Noise within the tolerance passes; twice the tolerance is rejected; 6x is invalid."""
    ref = _ref(calibration)
    obs = session(true_camera(), target.points, target, 23)
    rng = np.random.default_rng(5)
    for factor, expect in ((1.3, "consistent"), (3.0, "degraded"), (6.0, "invalid")):
        extra = SIGMA * np.sqrt(factor ** 2 - 1)
        noisy = obs.with_q([q + rng.normal(0, extra, q.shape) for q in obs.q])
        res = check_observations(ref, noisy, target.points, CheckParams(k_sigma=10, min_outlier_px=10))
        assert res.verdict == expect, (factor, res.reasons)
        assert res.global_.noise_ratio == pytest.approx(factor, rel=0.1)


def test_spatial_test_names_the_region(calibration, target):
    ref = _ref(calibration)
    obs = session(true_camera(), target.points, target, 24)
    w, h = obs.image_size
    # dots in one twelfth of the image (second column, middle row) moved 0.1 px right (2 sigma):
    # a local deformation no pose can follow
    qs = [np.where(((q[:, 0] >= w / 4) & (q[:, 0] < w / 2) & (q[:, 1] >= h / 3) & (q[:, 1] < 2 * h / 3))[:, None],
                   q + [0.1, 0.0], q) for q in obs.q]
    res = check_observations(ref, obs.with_q(qs), target.points)
    assert res.verdict == "degraded"
    assert "middle centre-left" in res.spatial.flagged
    cell = next(c for c in res.spatial.cells if c.name == "middle centre-left")
    # the pose fit absorbs part of the shift; what remains points the way the dots moved
    # (residual = projected - measured, so negative u)
    assert cell.mean_px[0] < -0.02
    clean = spatial_test(fit_poses(ref.camera, obs, target.points), obs.q, obs.image_size)
    assert not clean.flagged


def test_parameter_test_level_and_names():
    """D^2 of differences drawn from Sigma_A + Sigma_B is chi-square: ~alpha rejections; a
    6-sigma shift of one parameter is named."""
    cam = true_camera()
    rng = np.random.default_rng(7)
    A = rng.normal(size=(9, 9))
    cov = 1e-4 * (A @ A.T + 9 * np.eye(9)) * np.r_[[1e3] * 4, [1e-3] * 5][:, None] * np.r_[[1e3] * 4, [1e-3] * 5]
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]
    sig = {n: float(np.sqrt(cov[i, i])) for i, n in enumerate(names)}
    ref = Reference(camera=cam, noise_sigma_px=0.05, noise_source="test", sigma=sig, covariance=cov)
    L = np.linalg.cholesky(2 * cov)
    x0 = np.r_[cam.fx, cam.fy, cam.cx, cam.cy, cam.dist]
    from runecal.calibrate import camera_from_intrinsics

    n, rej = 2000, 0
    for _ in range(n):
        b = camera_from_intrinsics(x0 + L @ rng.normal(size=9), cam.size)
        rej += parameter_test(ref, b, sig, cov).rejected
    # binomial: alpha_params = 0.005, n = 2000 -> 10 +- 3.2 expected
    assert rej <= 10 + 4 * np.sqrt(10)
    x = x0.copy()
    x[4] += 6 * np.sqrt(2) * sig["k1"]
    t = parameter_test(ref, camera_from_intrinsics(x, cam.size), sig, cov)
    assert t.rejected and "k1" in t.moved


def test_bad_arguments(calibration, target):
    ref = _ref(calibration)
    obs = session(true_camera(), target.points, target, 25, n_views=3)
    with pytest.raises(ValueError, match="640x480"):
        check_observations(reference_from_camera(ref.camera.replace(size=(800, 600))), obs, target.points)
    with pytest.raises(TypeError):
        check_observations(ref, obs.q, target.points)
    with pytest.raises(ValueError):
        CheckParams(alpha=2)
    with pytest.raises(ValueError):
        global_test(fit_poses(ref.camera, obs, target.points), 0.05, CheckParams(noise_tolerance=0.5))
