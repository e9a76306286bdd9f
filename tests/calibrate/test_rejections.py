"""Rejected points that cluster (image outer ring, target edge) are a warning; scattered ones are not."""

import numpy as np
import pytest

from runecal.camera import builtin_camera
from runecal.calibrate import CalibrationParams, calibrate
from runecal.observations import synthetic_observations
from runecal.calibrate.rejections import rejection_cluster_warnings, rejection_clusters
from runecal.testing.synthetic import sample_views


@pytest.fixture(scope="module")
def obs(grid):
    cam = builtin_camera("mild")
    rts = sample_views(cam, (297.0, 210.0), 12, np.random.default_rng(3))
    return synthetic_observations(cam, grid[0], rts, 0.1, np.random.default_rng(4))


def _masks(obs, rejected):
    return [~rejected(v, obs.q[v], obs.point_index[v]) for v in range(obs.n_views)]


@pytest.mark.parametrize("seed", range(5))
def test_scattered_rejections_are_noise(obs, grid, seed):
    rng = np.random.default_rng(seed)
    inl = _masks(obs, lambda v, q, i: rng.random(len(q)) < 0.01)
    assert sum((~m).sum() for m in inl) > 20
    assert rejection_clusters(obs.q, inl, obs.point_index, grid[0], obs.image_size) == []


def test_outer_ring_rejections_are_systematic(obs, grid):
    rng = np.random.default_rng(1)
    c = np.array([639.5, 479.5])
    far = lambda q: np.linalg.norm(q - c, axis=1) > 0.85 * np.hypot(640, 480)  # noqa: E731
    inl = _masks(obs, lambda v, q, i: far(q) & (rng.random(len(q)) < 0.5))
    found = rejection_clusters(obs.q, inl, obs.point_index, grid[0], obs.image_size)
    # (the target's edge is over-represented in the image corners, so it may be named too)
    assert found[0].region == "image outer ring" and all(found[0].p_value <= f.p_value for f in found)
    assert found[0].k_region == found[0].k_total and found[0].p_value < 1e-6
    assert "--model opencv8" in found[0].message()


def test_edge_column_rejections_are_systematic(obs, grid):
    P = grid[0]
    col = np.isclose(P[:, 0], P[:, 0].max())  # the target's outermost column of points
    inl = _masks(obs, lambda v, q, i: col[i])
    found = rejection_clusters(obs.q, inl, obs.point_index, P, obs.image_size)
    assert "target edge" in [f.region for f in found]
    # too few rejections to tell: nothing said
    few = [m.copy() for m in inl]
    for m in few:
        m[:] = True
    few[0][:4] = False
    assert rejection_clusters(obs.q, few, obs.point_index, P, obs.image_size) == []


def test_biased_edge_column_is_flagged_after_calibration(obs, grid):
    """Points of the outermost column moved 0.6 px (6 sigma): k-sigma rejection removes them,
    and the warning says that this is systematic."""
    import dataclasses

    P = grid[0]
    col = np.isclose(P[:, 0], P[:, 0].max())
    q = tuple(np.where(col[i][:, None], qv + [0.6, 0.0], qv) for qv, i in zip(obs.q, obs.point_index))
    biased = dataclasses.replace(obs, q=q)
    res = calibrate(biased, P, CalibrationParams(deformation="none", max_iterations=0))
    assert len(res.rejected_points) >= 20
    w = rejection_cluster_warnings(res, P)
    assert any("target edge" in x for x in w), (w, len(res.rejected_points))
    clean = calibrate(obs, P, CalibrationParams(deformation="none", max_iterations=0))
    assert rejection_cluster_warnings(clean, P) == []


def test_bad_arguments():
    with pytest.raises(ValueError):
        rejection_clusters([np.zeros((1, 2))], [], [np.zeros(1, int)], np.zeros((1, 3)), (10, 10))
    with pytest.raises(ValueError):
        rejection_clusters([], [], [], np.zeros((1, 3)), (10, 10), ring_fraction=1.5)


def _ring_views(obs, frac=0.7):
    c = np.array([639.5, 479.5])
    return [np.linalg.norm(q - c, axis=1) > frac * np.hypot(640, 480) for q in obs.q]


def test_ring_rejections_without_radial_bias_are_worse_dots_not_the_lens(obs, grid):
    """Ring points that scatter more (zero-mean) are rejected more: the warning says that the dots
    are measured worse there; a coherent radial offset there names the lens model."""
    rng = np.random.default_rng(7)
    far = _ring_views(obs)
    c = np.array([639.5, 479.5])
    noisy = [rng.normal(0, 0.1, q.shape) * np.where(f, 2.5, 1.0)[:, None] for q, f in zip(obs.q, far)]
    inl = [np.linalg.norm(r, axis=1) < 0.4 for r in noisy]  # 4 sigma of the nominal noise
    found = rejection_clusters(obs.q, inl, obs.point_index, grid[0], obs.image_size, residuals=noisy)
    ring = [f for f in found if f.region == "image outer ring"][0]
    assert ring.radial_bias_p is not None and ring.radial_bias_p > 1e-3
    assert "measured worse" in ring.message() and "--model opencv8" not in ring.message()
    # the same rejections, the kept ring points 0.1 px outward (less than their noise, coherent)
    biased = [r + np.where(f, 0.1, 0.0)[:, None] * (q - c) / np.linalg.norm(q - c, axis=1, keepdims=True)
              for r, f, q in zip(noisy, far, obs.q)]
    found = rejection_clusters(obs.q, inl, obs.point_index, grid[0], obs.image_size, residuals=biased)
    ring = [f for f in found if f.region == "image outer ring"][0]
    assert ring.radial_bias_p < 1e-4 and "--model opencv8" in ring.message()


def test_too_simple_lens_model_is_named_after_calibration(grid):
    """A strong lens (k3 = -0.03) calibrated with opencv4 (no k3) misfits the corners: the kept
    ring points have a radial bias, and the warning names the lens model."""
    cam = builtin_camera("strong")
    rts = sample_views(cam, (297.0, 210.0), 16, np.random.default_rng(3))
    o = synthetic_observations(cam, grid[0], rts, 0.05, np.random.default_rng(4))
    res = calibrate(o, grid[0], CalibrationParams(model="opencv4", deformation="none", max_iterations=0))
    w = [x for x in rejection_cluster_warnings(res, grid[0]) if "outer ring" in x]
    assert w and "systematic radial residual" in w[0] and "--model opencv8" in w[0], w
    # the right model: no cluster
    res5 = calibrate(o, grid[0], CalibrationParams(model="opencv5", deformation="none", max_iterations=0))
    assert not [x for x in rejection_cluster_warnings(res5, grid[0]) if "outer ring" in x]
