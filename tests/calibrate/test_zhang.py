"""Zhang initialisation: exact on noise-free pinhole data, sane on distorted data."""

import numpy as np
import pytest

from runecal.camera import Camera, builtin_camera
from runecal.calibrate import zhang_init
from runecal.observations import synthetic_observations
from runecal.calibrate.zhang import homography_dlt, intrinsics_from_homographies, pose_from_homography
from runecal.testing.synthetic import sample_views


def _pinhole(cam):
    return Camera(K=cam.K, dist=np.zeros(5), size=cam.size)


def test_homography_exact_far_from_origin():
    rng = np.random.default_rng(0)
    H = np.array([[2.0, 0.3, 5000.0], [-0.2, 1.8, 4000.0], [1e-4, -2e-4, 1.0]])
    p = rng.uniform(1000, 1300, (30, 2))
    qh = np.c_[p, np.ones(30)] @ H.T
    q = qh[:, :2] / qh[:, 2:]
    He = homography_dlt(p, q)
    np.testing.assert_allclose(He, H / H[2, 2], rtol=1e-7, atol=1e-10)


def test_homography_degenerate_is_none():
    p = np.c_[np.arange(10.0), 2 * np.arange(10.0)]  # collinear
    assert homography_dlt(p, p) is None
    assert homography_dlt(p[:3], p[:3]) is None


@pytest.mark.parametrize("name", ["mild", "strong", "small"])
def test_zhang_exact_on_pinhole(name, grid):
    cam = _pinhole(builtin_camera(name))
    rts = sample_views(cam, (297.0, 210.0), 8, np.random.default_rng(3))
    obs = synthetic_observations(cam, grid[0], rts, 0.0, np.random.default_rng(0))
    z = zhang_init(obs, grid[0])
    assert z and z.method == "zhang"
    np.testing.assert_allclose(z.K, cam.K, rtol=1e-6, atol=1e-6)
    # poses: rotation to 1e-6 rad, translation to 1e-6 relative
    np.testing.assert_allclose(z.rt_cam_board[:, :3], rts[:, :3], atol=1e-6)
    np.testing.assert_allclose(z.rt_cam_board[:, 3:], rts[:, 3:], rtol=1e-6)


def test_pose_from_homography_in_front():
    cam = _pinhole(builtin_camera("mild"))
    rt = np.array([0.2, -0.3, 0.1, -100.0, -80.0, 600.0])
    from runecal.camera import R_from_r
    R = R_from_r(rt[:3])
    H = cam.K @ np.c_[R[:, 0], R[:, 1], rt[3:]]
    np.testing.assert_allclose(pose_from_homography(-H / 7.0, cam.K), rt, atol=1e-9)


def test_fixed_principal_point_fallback_on_fronto_parallel(grid):
    cam = _pinhole(builtin_camera("mild"))
    rts = sample_views(cam, (297.0, 210.0), 6, np.random.default_rng(5), tilt_deg=(8.0, 12.0))
    obs = synthetic_observations(cam, grid[0], rts, 0.0, np.random.default_rng(0))
    Hs = [homography_dlt(grid[0][i, :2], q) for i, q in zip(obs.point_index, obs.q)]
    K, reason = intrinsics_from_homographies(Hs, cam.size, fix_principal_point=True)
    assert reason == ""
    # principal point assumed at the centre (0.8 px and 1.1 px from the truth): focal within 0.5 %
    assert abs(K[0, 0] / cam.fx - 1) < 5e-3 and abs(K[1, 1] / cam.fy - 1) < 5e-3


def test_zhang_needs_planar_target(grid):
    cam = builtin_camera("mild")
    obs = synthetic_observations(cam, grid[0], sample_views(cam, (297.0, 210.0), 3, np.random.default_rng(1)),
                                 0.0, np.random.default_rng(0))
    p = grid[0].copy()
    p[0, 2] = 5.0
    with pytest.raises(ValueError, match="planar"):
        zhang_init(obs, p)


def test_focal_given_skips_closed_form(grid):
    cam = builtin_camera("mild")
    obs = synthetic_observations(cam, grid[0], sample_views(cam, (297.0, 210.0), 4, np.random.default_rng(1)),
                                 0.0, np.random.default_rng(0))
    z = zhang_init(obs, grid[0], focal=950.0)
    assert z.method == "focal-given" and z.K[0, 0] == 950.0
    with pytest.raises(ValueError):
        zhang_init(obs, grid[0], focal=-1.0)


def test_focal_scan_fallback_finds_the_focal(grid):
    from runecal.calibrate.zhang import _focal_scan

    cam = _pinhole(builtin_camera("strong"))
    rts = sample_views(cam, (297.0, 210.0), 4, np.random.default_rng(6))
    obs = synthetic_observations(cam, grid[0], rts, 0.0, np.random.default_rng(0))
    K, why = _focal_scan(obs, grid[0], cam.size)
    # the principal point is assumed at the centre (8.7 px, 7.6 px off): focal within 2 %
    assert why == "" and abs(K[0, 0] / cam.fx - 1) < 0.02
