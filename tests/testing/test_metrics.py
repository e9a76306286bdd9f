"""runecal.testing.metrics and .experiments: estimate-vs-truth measures and experiment bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import R_from_r, r_from_R
from runecal.testing.experiments import mean_std, robust_summary, run_tasks, subset_draws
from runecal.testing.metrics import match_grid_order, normal_angle_deg


def _rt(tilt_deg, azimuth=0.3, t=(0.0, 0.0, 300.0)):
    axis = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    return np.r_[axis * np.radians(tilt_deg), t]


@pytest.mark.parametrize("angle_deg", [0.0, 1e-5, 0.01, 1.0, 30.0, 89.0])
def test_normal_angle_is_the_angle_between_normals(angle_deg):
    rt_true = _rt(20.0)
    # rotate the true pose about an axis in the camera's image plane by angle_deg
    extra = R_from_r(np.radians(angle_deg) * np.array([0.0, 1.0, 0.0]))
    R = extra @ R_from_r(rt_true[:3])
    n_true, n_est = R_from_r(rt_true[:3])[:, 2], R[:, 2]
    want = np.degrees(np.arccos(np.clip(n_true @ n_est, -1, 1))) if angle_deg > 0.1 else None
    got = normal_angle_deg(np.r_[r_from_R(R), rt_true[3:]], rt_true)
    if want is not None:
        assert got == pytest.approx(want, abs=1e-9)
    # a rotation about an in-plane axis tilts the normal by at most the angle; here the normal
    # is not along that axis, so the angle is strictly positive and bounded by angle_deg
    assert 0.0 <= got <= angle_deg + 1e-12
    if angle_deg > 0:
        assert got > 0.3 * angle_deg


def test_normal_angle_ignores_roll_about_the_normal_and_nan_input():
    rt = _rt(35.0)
    R = R_from_r(rt[:3]) @ R_from_r(np.array([0.0, 0.0, 1.234]))  # roll in the board plane
    assert normal_angle_deg(np.r_[r_from_R(R), rt[3:]], rt) == pytest.approx(0.0, abs=1e-10)
    assert np.isnan(normal_angle_deg(np.full(6, np.nan), rt))
    with pytest.raises(ValueError):
        normal_angle_deg(np.zeros(5), rt)


@pytest.mark.parametrize("shape", [(10, 10), (10, 6), (9, 6)])
def test_match_grid_order_undoes_the_grid_symmetries(shape):
    cols, rows = shape
    rng = np.random.default_rng(3)
    truth = np.stack(np.meshgrid(np.arange(cols) * 20.0, np.arange(rows) * 17.0), -1).reshape(-1, 2) + rng.normal(0, 0.5, (cols * rows, 2))
    g = truth.reshape(rows, cols, 2)
    perms = [g, g[::-1, ::-1]]
    if cols == rows:
        perms.append(g.transpose(1, 0, 2)[::-1])
    for p in perms:
        noisy = p.reshape(-1, 2) + rng.normal(0, 0.01, (cols * rows, 2))
        got, rms = match_grid_order(noisy, truth, shape)
        assert rms < 0.05
        np.testing.assert_allclose(got, truth, atol=0.1)


def test_subset_draws_are_distinct_sorted_and_reproducible():
    a = subset_draws(20, 5, 7, np.random.default_rng(1))
    b = subset_draws(20, 5, 7, np.random.default_rng(1))
    assert len(a) == 7
    for s, t in zip(a, b):
        np.testing.assert_array_equal(s, t)
        assert len(np.unique(s)) == 5 and np.all(np.diff(s) > 0) and s.max() < 20
    assert subset_draws(4, 5, 3, np.random.default_rng(0)) == []
    with pytest.raises(ValueError):
        subset_draws(4, 0, 3, np.random.default_rng(0))


def test_summaries():
    m, s, n = mean_std([1.0, 2.0, np.nan, 3.0])
    assert (m, n) == (2.0, 3) and s == pytest.approx(1.0)
    assert np.isnan(mean_std([5.0])[1])
    r = robust_summary([1, 2, 3, 4, np.nan])
    assert r["median"] == 2.5 and r["n"] == 4
    assert robust_summary([])["n"] == 0


def _square(x):
    return x * x


def test_run_tasks_keeps_the_order_with_one_or_two_workers():
    assert run_tasks(_square, range(7), jobs=1) == [x * x for x in range(7)]
    assert run_tasks(_square, range(7), jobs=2) == [x * x for x in range(7)]
