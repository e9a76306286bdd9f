"""Rigid transforms, epipolar geometry, rectification and triangulation against exact values."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import R_from_r, transform_points
from runecal.stereo import (RectifyParams, compose_rt, epipolar_distances, fit_rigid, fundamental_matrix,
                            invert_rt, r_from_R, rectify, rectify_maps, rectify_points, rotation_angle_deg,
                            triangulate)
from runecal.stereo.geometry import so3_left_jacobian
from runecal.testing.rigs import true_rig


@pytest.mark.parametrize("angle", [1e-12, 1e-9, 1e-6, 1e-4, 0.3, 2.0, 3.1])
def test_r_from_R_is_exact_down_to_tiny_angles(angle):
    rng = np.random.default_rng(0)
    axis = rng.normal(size=3)
    r = axis / np.linalg.norm(axis) * angle
    assert np.allclose(r_from_R(R_from_r(r)), r, rtol=1e-9, atol=1e-15)
    # an angle stated as an angle: 1e-6 rad must read as 5.7e-5 degrees, not 0
    assert rotation_angle_deg(R_from_r(r), np.eye(3)) == pytest.approx(np.degrees(angle), rel=1e-8)


def test_compose_and_invert():
    rng = np.random.default_rng(1)
    a, b = np.r_[rng.normal(size=3), rng.normal(size=3) * 100], np.r_[rng.normal(size=3), rng.normal(size=3) * 100]
    p = rng.normal(size=(5, 3)) * 50
    assert np.allclose(transform_points(compose_rt(a, b), p), transform_points(a, transform_points(b, p)))
    assert np.allclose(transform_points(invert_rt(a), transform_points(a, p)), p)


def test_left_jacobian_matches_finite_differences():
    r = np.array([0.4, -1.1, 0.7])
    J = so3_left_jacobian(r)
    eps = 1e-7
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        w = r_from_R(R_from_r(r + d) @ R_from_r(r).T) / eps
        assert np.allclose(w, J[:, k], atol=1e-6)


def _scene(n=50, seed=2):
    rng = np.random.default_rng(seed)
    cl, cr, rt_rl = true_rig()
    p_left = np.c_[rng.uniform(-300, 300, n), rng.uniform(-200, 200, n), rng.uniform(500, 1500, n)]
    ql = cl.project(p_left)
    qr = cr.project(transform_points(rt_rl, p_left))
    return cl, cr, rt_rl, p_left, ql, qr


def test_epipolar_distance_zero_for_true_matches_and_exact_for_a_shift():
    cl, cr, rt_rl, p, ql, qr = _scene()
    d = epipolar_distances(cl, cr, rt_rl, ql, qr)
    assert np.abs(d).max() < 1e-8
    # move the right points perpendicular to their (undistorted) epipolar line by 0.7 px
    F = fundamental_matrix(cl, cr, rt_rl)
    qr_u = cr.undistort_pixels(qr)
    line = np.c_[cl.undistort_pixels(ql), np.ones(len(ql))] @ F.T
    nrm = line[:, :2] / np.hypot(line[:, 0], line[:, 1])[:, None]
    # distort the shifted ideal pixel back into the raw image
    from runecal.camera import distort_normalized

    xy = (qr_u + 0.7 * nrm - cr.K[:2, 2]) / np.diag(cr.K)[:2]
    qr_moved = cr.normalized_to_pixel(distort_normalized(xy, cr.dist))
    d = epipolar_distances(cl, cr, rt_rl, ql, qr_moved)
    assert np.allclose(d[:, 1], 0.7, atol=1e-6)


def test_fundamental_matches_opencv_convention():
    import cv2

    cl, cr, rt_rl, p, ql, qr = _scene()
    F = fundamental_matrix(cl, cr, rt_rl)
    ul, ur = cl.undistort_pixels(ql), cr.undistort_pixels(qr)
    F_cv, _ = cv2.findFundamentalMat(ul, ur, cv2.FM_8POINT)
    F_cv = F_cv / F_cv[2, 2]
    assert np.allclose(F / np.linalg.norm(F), F_cv / np.linalg.norm(F_cv), atol=1e-6)


def test_rectification_puts_matches_on_one_row():
    import cv2

    cl, cr, rt_rl, p, ql, qr = _scene()
    rect = rectify(cl, cr, rt_rl, RectifyParams(alpha=0.0))
    assert rect.horizontal
    yl = rectify_points(cl, rect.R1, rect.P1, ql)
    yr = rectify_points(cr, rect.R2, rect.P2, qr)
    assert np.abs(yl[:, 1] - yr[:, 1]).max() < 1e-6
    # same as OpenCV's own point rectification
    ocv = cv2.undistortPoints(ql.reshape(-1, 1, 2), cl.K, cl.dist, R=rect.R1, P=rect.P1,
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)).reshape(-1, 2)
    assert np.abs(ocv - yl).max() < 1e-3
    # and the disparity gives the depth back through Q
    disp = yl[:, 0] - yr[:, 0]
    X = np.c_[yl, disp, np.ones(len(disp))] @ rect.Q.T
    p_rect = X[:, :3] / X[:, 3:4]
    assert np.allclose(p_rect, p @ rect.R1.T, rtol=1e-6, atol=1e-4)
    (mlx, mly), (mrx, mry) = rectify_maps(rect, cl, cr)
    assert mlx.shape == (cl.size[1], cl.size[0]) and mlx.dtype == np.float32
    # the map sends a rectified pixel to the raw pixel it came from
    i = 7
    u, v = np.round(yl[i]).astype(int)
    if 0 <= u < cl.size[0] and 0 <= v < cl.size[1]:
        raw = np.r_[mlx[v, u], mly[v, u]]
        back = rectify_points(cl, rect.R1, rect.P1, raw[None])[0]
        assert np.allclose(back, [u, v], atol=1e-2)
    with pytest.raises(ValueError, match="one image size"):
        rectify(cl, cr.replace(size=(640, 480)), rt_rl)


def test_triangulation_and_rigid_fit():
    cl, cr, rt_rl, p, ql, qr = _scene()
    assert np.allclose(triangulate(cl, cr, rt_rl, ql, qr), p, atol=1e-6)
    rng = np.random.default_rng(3)
    rt = np.r_[0.3, -0.2, 0.5, 10.0, -20.0, 300.0]
    a = rng.normal(size=(20, 3)) * 30
    assert np.allclose(fit_rigid(a, transform_points(rt, a)), rt, atol=1e-9)
    with pytest.raises(ValueError):
        fit_rigid(a[:2], a[:2])
