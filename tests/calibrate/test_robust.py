"""Outlier dots and bad views are rejected, with reasons; weak sessions are warned about."""

import numpy as np
import pytest

from runecal.camera import builtin_camera
from runecal.calibrate import CalibrationParams, calibrate, projection_error_vs_truth
from runecal.observations import synthetic_observations
from runecal.calibrate.robust import classify_observations, robust_sigma
from runecal.testing.synthetic import sample_views


def test_robust_sigma_ignores_outliers():
    rng = np.random.default_rng(0)
    r = rng.normal(0, 0.2, 20000)
    r[:1000] = 50.0  # 5 % gross outliers
    assert robust_sigma(r) == pytest.approx(0.2, rel=0.1)
    assert robust_sigma(np.zeros(10), min_sigma_px=0.01) == 0.01


@pytest.mark.parametrize("seed", [0, 1])
def test_injected_outliers_and_bad_view_are_rejected(seed, grid):
    cam = builtin_camera("strong")
    P = grid[0]
    rts = sample_views(cam, (297.0, 210.0), 16, np.random.default_rng(20 + seed))
    sigma = 0.1
    rng = np.random.default_rng(seed)
    clean = synthetic_observations(cam, P, rts, sigma, rng)
    q = [a.copy() for a in clean.q]
    injected = set()
    for _ in range(30):  # gross dot outliers: 2-20 px (>= 14 sigma per point)
        v = int(rng.integers(len(q)))
        j = int(rng.integers(len(q[v])))
        ang = rng.uniform(0, 2 * np.pi)
        q[v][j] += rng.uniform(2.0, 20.0) * np.array([np.cos(ang), np.sin(ang)])
        injected.add((v, int(clean.point_index[v][j])))
    bad_view = 5
    q[bad_view] = q[bad_view] + rng.normal(0, 1.0, q[bad_view].shape)  # a view 10x noisier (blur, wrong target)
    dirty = clean.with_q(q)
    # equal weights (view_noise off): the noisy view is rejected as a whole
    res = calibrate(dirty, P, CalibrationParams(max_iterations=0, view_noise=False))
    assert [r.view for r in res.rejected_views] == [bad_view]
    assert "outliers" in res.rejected_views[0].reason or "median view RMS" in res.rejected_views[0].reason
    rejected = {(r.view, r.point) for r in res.rejected_points}
    expected = {x for x in injected if x[0] != bad_view}
    assert expected <= rejected
    # false rejections: about exp(-8) of the good dots
    assert len(rejected - expected) <= 3.4e-4 * dirty.n_observations + 4
    assert all("sigma" in r.reason for r in res.rejected_points)
    # the result is as good as a calibration of the clean data without that view
    ref = calibrate(clean.select([np.ones(len(a), bool) for a in clean.q],
                                 views=[v for v in range(clean.n_views) if v != bad_view]), P,
                    CalibrationParams(max_iterations=0))
    assert projection_error_vs_truth(res.camera, ref.camera)[0] < 0.03
    assert res.noise_sigma_px == pytest.approx(sigma, rel=0.1)
    # the noise model (default) keeps it at its own level: weight ~ 0.1 / 1.0 of the others',
    # its gross outliers still rejected, the result as good as without the view
    res_w = calibrate(dirty, P, CalibrationParams(max_iterations=0))
    assert not res_w.rejected_views
    w = np.array([np.median(a[a > 0]) for a in res_w.observations.weight])
    assert 0.07 < w[bad_view] / np.median(np.delete(w, bad_view)) < 0.14
    rejected_w = {(r.view, r.point) for r in res_w.rejected_points}
    assert expected <= rejected_w and len(rejected_w - injected) <= 3.4e-4 * dirty.n_observations + 4
    assert projection_error_vs_truth(res_w.camera, ref.camera)[0] < 0.03


def test_view_with_too_few_dots_is_rejected(grid):
    cam = builtin_camera("mild")
    P = grid[0]
    obs = synthetic_observations(cam, P, sample_views(cam, (297.0, 210.0), 10, np.random.default_rng(4)), 0.1,
                                 np.random.default_rng(0))
    keep = [np.ones(len(a), bool) for a in obs.q]
    keep[3][8:] = False
    res = calibrate(obs.select(keep), P, CalibrationParams(max_iterations=0))
    assert [r.view for r in res.rejected_views] == [3]
    assert "8 dots" in res.rejected_views[0].reason
    assert np.all(np.isnan(res.rt_cam_board[3]))


def test_classify_flags_by_k_sigma():
    rng = np.random.default_rng(1)
    r = [rng.normal(0, 0.1, (500, 2)) for _ in range(3)]
    r[1][7] = [3.0, 0.0]
    inl, ok, s, why = classify_observations(r, [np.ones(500)] * 3, np.ones(3, bool), [np.ones(500, bool)] * 3,
                                            k_sigma=4.0, view_k_sigma=2.5, max_view_outlier_fraction=0.3,
                                            min_points_per_view=12, min_sigma_px=0.0)
    assert ok.all() and s == pytest.approx(0.1, rel=0.1)
    assert not inl[1][7] and inl[1].sum() >= 498


def test_weak_sessions_are_warned_about(grid):
    cam = builtin_camera("mild")
    P = grid[0]
    rng = np.random.default_rng(3)
    # few views
    few = synthetic_observations(cam, P, sample_views(cam, (297.0, 210.0), 5, rng), 0.1, rng)
    w = calibrate(few, P).warnings
    assert any("only 5 usable views" in x for x in w)
    # all nearly fronto-parallel
    fp = synthetic_observations(cam, P, sample_views(cam, (297.0, 210.0), 12, rng, tilt_deg=(2.0, 8.0)), 0.1, rng)
    w = calibrate(fp, P).warnings
    assert any("fronto-parallel" in x for x in w)
    # the board small and in the middle only: corners never covered
    mid = synthetic_observations(cam, P, sample_views(cam, (297.0, 210.0), 12, rng, fill=(0.3, 0.35)), 0.1, rng,
                                 margin_px=0)
    keep = [(np.abs(q[:, 0] - 640) < 400) & (np.abs(q[:, 1] - 480) < 300) for q in mid.q]
    w = calibrate(mid.select(keep), P).warnings
    assert any("corner(s) never covered" in x for x in w)
    # a good session has no warning
    good = synthetic_observations(cam, P, sample_views(cam, (297.0, 210.0), 20, rng), 0.1, rng)
    assert calibrate(good, P).warnings == ()


def test_implausible_solution_is_refused_with_a_reason():
    """A degenerate basin (fx of a few pixels) must not come back as a calibration."""
    from runecal.calibrate.solve import _check_plausible
    from runecal.camera import builtin_camera
    from runecal.errors import CalibrationError

    cam = builtin_camera("strong")
    _check_plausible(cam, cam.size, 0.01, 10)  # a real camera passes
    bad = cam.replace(K=np.array([[3.2, 0, 640.0], [0, 3.1, 480.0], [0, 0, 1]]))
    with pytest.raises(CalibrationError, match="implausible camera.*fx = 3.2 px"):
        _check_plausible(bad, cam.size, 0.01, 4)
    off = cam.replace(K=np.array([[900.0, 0, 2000.0], [0, 900.0, 480.0], [0, 0, 1]]))
    with pytest.raises(CalibrationError, match="principal point"):
        _check_plausible(off, cam.size, 0.01, 4)
