"""Tests of runecal.detect.conics: ellipse <-> conic, projected circles, pole of the vanishing
line, point and dual-conic fits. Exact geometry: tolerances are numerical (1e-9 relative)."""

import numpy as np
import pytest

from runecal.camera import R_from_r
from runecal.detect.conics import (conic_from_ellipse, conic_point_distance, ellipse_from_conic,
                                   fit_conic_points, fit_dual_conics, normalize_conic,
                                   project_circle_conic, sample_ellipse)
from runecal.detect.s11_centers import circle_center_image

K = np.array([[1100.0, 0, 511.5], [0, 1100.0, 383.5], [0, 0, 1]])


def _random_ellipses(rng, n, far=False):
    c = rng.uniform(-50, 50, (n, 2)) + (np.array([3000.0, -2000.0]) if far else 0)
    b = rng.uniform(1.5, 40, n)
    a = b * rng.uniform(1.0, 6.0, n)
    ang = rng.uniform(-np.pi / 2 + 1e-3, np.pi / 2, n)
    return c, np.stack([a, b], -1), ang


@pytest.mark.parametrize("far", [False, True])
def test_ellipse_conic_round_trip(far):
    rng = np.random.default_rng(1)
    c, ax, ang = _random_ellipses(rng, 200, far)
    C = conic_from_ellipse(c, ax, ang)
    assert np.allclose(np.linalg.norm(C, axis=(1, 2)), 1)
    c2, ax2, ang2 = ellipse_from_conic(C)
    assert np.allclose(c2, c, atol=1e-7 * (1 + np.abs(c).max()))
    assert np.allclose(ax2, ax, rtol=1e-7)
    # angles compared as axes (mod pi), only where the ellipse is not a circle
    round_ = ax[:, 0] / ax[:, 1] < 1.001
    d = np.angle(np.exp(2j * (ang2 - ang))) / 2
    assert np.all(np.abs(d[~round_]) < 1e-6)
    # inside negative, points on the ellipse on the conic
    qh = np.concatenate([c, np.ones((len(c), 1))], 1)
    assert np.all(np.einsum("ni,nij,nj->n", qh, C, qh) < 0)
    q = sample_ellipse(c, ax, ang, 16)
    assert np.abs(conic_point_distance(C, q)).max() < 1e-6 * (1 + far * 100)


def test_ellipse_from_conic_rejects_non_ellipses():
    hyperbola = np.diag([1.0, -1.0, -1.0])
    imaginary = np.diag([1.0, 1.0, 1.0])
    c, ax, ang = ellipse_from_conic(np.stack([hyperbola, imaginary, np.zeros((3, 3))]))
    assert np.all(np.isnan(c)) and np.all(np.isnan(ax)) and np.all(np.isnan(ang))
    # sign and scale do not matter for a real ellipse
    C = conic_from_ellipse([10.0, 20.0], [5.0, 3.0], 0.3)
    for k in (-7.0, 0.01):
        c2, ax2, _ = ellipse_from_conic(k * C)
        assert np.allclose(c2, [10, 20]) and np.allclose(ax2, [5, 3])
    assert np.allclose(normalize_conic(-3 * C), C)


@pytest.mark.parametrize("tilt_deg", [0.0, 25.0, 50.0, 70.0])
def test_project_circle_conic_contains_projected_rim(tilt_deg):
    rng = np.random.default_rng(2)
    rt = np.array([np.radians(tilt_deg), 0.3, 0.1, -20.0, 15.0, 400.0])
    centers = np.concatenate([rng.uniform(-60, 60, (10, 2)), np.zeros((10, 1))], 1)
    radius = 3.0
    C = project_circle_conic(K, rt, centers, radius)
    R = R_from_r(rt[:3])
    th = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    for k in range(10):
        rim = centers[k] + radius * np.stack([np.cos(th), np.sin(th), 0 * th], -1)
        p = rim @ R.T + rt[3:]
        q = (p @ K.T)[:, :2] / p[:, 2:]
        assert np.abs(conic_point_distance(C[k], q)).max() < 1e-8
        # circle_center_image is the exact image of the circle's centre ...
        pc = R @ centers[k] + rt[3:]
        qc = (K @ pc)[:2] / pc[2]
        assert np.allclose(circle_center_image(C[k], K, R[:, 2]), qc, atol=1e-8)
        assert np.allclose(circle_center_image(C[k], K, -5 * R[:, 2]), qc, atol=1e-8)
    # ... and differs from the ellipse centre under tilt (the perspective bias)
    ce, _, _ = ellipse_from_conic(C)
    p = centers @ R.T + rt[3:]
    q = (p @ K.T)[:, :2] / p[:, 2:]
    bias = np.linalg.norm(ce - q, axis=1)
    if tilt_deg >= 25:
        assert bias.max() > 0.01
    # vectorised form equals the loop
    assert np.allclose(circle_center_image(C, K, R[:, 2]), q, atol=1e-8)


def test_project_circle_conic_misuse():
    with pytest.raises(ValueError):
        project_circle_conic(K, np.zeros(5), np.zeros(3), 1.0)
    with pytest.raises(ValueError):
        project_circle_conic(K, np.array([0, 0, 0, 0, 0, 100.0]), np.zeros(3), -1.0)
    with pytest.raises(ValueError):
        project_circle_conic(K, np.array([0, 0, 0, 0, 0, -100.0]), np.zeros(3), 1.0)
    with pytest.raises(ValueError):
        circle_center_image(np.eye(3), np.eye(2), [0, 0, 1])


@pytest.mark.parametrize("far", [False, True])
def test_fit_conic_points_exact(far):
    rng = np.random.default_rng(3)
    c, ax, ang = _random_ellipses(rng, 50, far)
    q = sample_ellipse(c, ax, ang, 12)
    c2, ax2, _ = ellipse_from_conic(fit_conic_points(q))
    assert np.allclose(c2, c, atol=1e-6) and np.allclose(ax2, ax, rtol=1e-6)
    with pytest.raises(ValueError):
        fit_conic_points(q[:, :4])


def _fit_conic_points_svd(q):
    """Reference: smallest right singular vector of the Hartley-normalised design matrix."""
    m = q.mean(axis=1, keepdims=True)
    d = q - m
    s = np.sqrt(2.0) / np.sqrt((d ** 2).sum(-1).mean(-1))
    x, y = d[..., 0] * s[:, None], d[..., 1] * s[:, None]
    A = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], -1)
    p = np.linalg.svd(A)[2][:, -1, :]  # full V: also for 5 points
    Cn = np.stack([np.stack([p[:, 0], p[:, 1] / 2, p[:, 3] / 2], -1),
                   np.stack([p[:, 1] / 2, p[:, 2], p[:, 4] / 2], -1),
                   np.stack([p[:, 3] / 2, p[:, 4] / 2, p[:, 5]], -1)], -2)
    T = np.zeros((len(q), 3, 3))
    T[:, 0, 0] = T[:, 1, 1] = s
    T[:, 0, 2], T[:, 1, 2], T[:, 2, 2] = -s * m[:, 0, 0], -s * m[:, 0, 1], 1.0
    return normalize_conic(np.swapaxes(T, -1, -2) @ Cn @ T)


@pytest.mark.parametrize("noise, n_pts", [(1e-4, 16), (1e-2, 16), (0.3, 16), (0.0, 5)])
def test_fit_conic_points_equals_svd_reference(noise, n_pts):
    # inverse iteration on the moment scatter finds the same least-squares conic as the SVD
    rng = np.random.default_rng(11)
    c, ax, ang = _random_ellipses(rng, 200, False)
    q = sample_ellipse(c, ax, ang, n_pts) + rng.normal(0, noise, (200, n_pts, 2))
    A, B = fit_conic_points(q), _fit_conic_points_svd(q)
    B = B * np.sign((A * B).sum((1, 2)))[:, None, None]
    assert np.abs(A - B).max() < 1e-9
    ca, cb = ellipse_from_conic(A)[0], ellipse_from_conic(B)[0]
    assert np.abs(ca - cb).max() < 1e-8 * (1 + noise * 1e3)


@pytest.mark.parametrize("far", [False, True])
def test_fit_dual_conics_recovers_exact_tangents(far):
    """Lines tangent to known ellipses (and lines of pixels offset symmetrically along the
    normal, as in a blurred edge band) give back the ellipse centre."""
    rng = np.random.default_rng(4)
    n = 30
    c, ax, ang = _random_ellipses(rng, n, far)
    C = conic_from_ellipse(c, ax, ang)
    q = sample_ellipse(c, ax, ang, 40)  # (n, 40, 2)
    qh = np.concatenate([q, np.ones(q.shape[:2] + (1,))], -1)
    g = np.einsum("nij,nmj->nmi", C, qh)[..., :2]
    nrm = g / np.linalg.norm(g, axis=-1, keepdims=True)
    group = np.repeat(np.arange(n), 40)
    w = rng.uniform(0.5, 2.0, n * 40)
    Cf, dist = fit_dual_conics(group, q.reshape(-1, 2), nrm.reshape(-1, 2), w, n, c + 0.7,
                               ax[:, 0] * 1.1)
    c2, ax2, _ = ellipse_from_conic(Cf)
    assert np.allclose(c2, c, atol=1e-6) and np.allclose(ax2, ax, rtol=1e-6)
    assert np.abs(dist).max() < 1e-5
    # a group with fewer than 5 lines fails as NaN, others unaffected
    keep = ~((group == 0) & (np.arange(n * 40) % 40 >= 3))
    Cf, _ = fit_dual_conics(group[keep], q.reshape(-1, 2)[keep], nrm.reshape(-1, 2)[keep],
                            w[keep], n, c, ax[:, 0])
    assert np.all(np.isnan(Cf[0])) and np.all(np.isfinite(Cf[1:]))
