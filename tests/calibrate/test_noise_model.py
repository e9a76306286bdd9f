"""The calibration's noise model (``CalibrationParams.view_noise``): each dot weighted by the
centre noise of its view and of its size class, estimated from the residuals.

Synthetic sessions with known, unequal noise: the weights must come out in the ratio of the
true noise levels (their estimate from a few thousand residuals is good to a few per cent), and
weighting must lower the error against the truth that equal weights leave (inverse-variance
weighting is the maximum-likelihood solve; with 10x noisier views or dots mixed in, equal
weights let them set the lens).
"""

import dataclasses

import numpy as np

from runecal.calibrate import CalibrationParams, calibrate
from runecal.calibrate.uncertainty import projection_error_vs_truth
from runecal.camera import builtin_camera
from runecal.observations import synthetic_observations
from runecal.testing.synthetic import sample_views

CAM = builtin_camera("strong")


def _exact(grid, views, seed):
    rts = sample_views(CAM, (297.0, 210.0), views, np.random.default_rng(seed))
    return synthetic_observations(CAM, grid[0], rts, 0.0, np.random.default_rng(seed))


def _solve(obs, pts, view_noise):
    return calibrate(obs, pts, CalibrationParams(view_noise=view_noise, deformation="none"))


def test_views_are_weighted_by_their_noise(grid):
    obs = _exact(grid, 16, 5)
    rng = np.random.default_rng(6)
    # every third view 10x noisier; 0.05 px stays under the rejection floor (0.15 px), so equal
    # weights keep those views at full weight (expected error ratio ~0.2)
    sigma = np.where(np.arange(obs.n_views) % 3 == 0, 0.05, 0.005)
    q = tuple(a + rng.normal(0.0, s, a.shape) for a, s in zip(obs.q, sigma))
    obs = dataclasses.replace(obs, q=q)
    w = _solve(obs, grid[0], True)
    e = _solve(obs, grid[0], False)
    wv = np.array([np.median(a) for a in w.observations.weight])
    ratio = np.median(wv[sigma == 0.05]) / np.median(wv[sigma == 0.005])
    assert 0.085 < ratio < 0.118  # true 0.1
    e_w = projection_error_vs_truth(w.camera, CAM)[0]
    e_e = projection_error_vs_truth(e.camera, CAM)[0]
    assert e_w < 0.6 * e_e
    assert abs(w.camera.fx - CAM.fx) < 4 * w.sigma["fx"]
    # the sigmas follow the weighting: the clean views carry the information
    assert w.sigma["fx"] < 0.6 * e.sigma["fx"]


def test_dots_are_weighted_by_their_size(grid):
    obs = _exact(grid, 14, 8)
    rng = np.random.default_rng(9)
    # small dots (2 px) 8x noisier than large ones (6 px), mixed within every view
    rad = tuple(np.where(rng.random(len(a)) < 0.5, 2.0, 6.0) for a in obs.q)
    q = tuple(a + rng.normal(0.0, 1.0, a.shape) * np.where(r < 4, 0.08, 0.01)[:, None] for a, r in zip(obs.q, rad))
    obs = dataclasses.replace(obs, q=q, dot_radius_px=rad)
    w = _solve(obs, grid[0], True)
    e = _solve(obs, grid[0], False)
    wt = np.concatenate(w.observations.weight)
    r = np.concatenate(rad)
    kept = wt > 0
    ratio = np.median(wt[kept & (r < 4)]) / np.median(wt[kept & (r > 4)])
    assert 0.11 < ratio < 0.14  # true 1/8
    assert projection_error_vs_truth(w.camera, CAM)[0] < 0.6 * projection_error_vs_truth(e.camera, CAM)[0]


def test_equal_noise_gives_equal_weights(grid):
    obs = _exact(grid, 12, 3)
    rng = np.random.default_rng(4)
    obs = dataclasses.replace(obs, q=tuple(a + rng.normal(0.0, 0.05, a.shape) for a in obs.q))
    res = _solve(obs, grid[0], True)
    s = res.observations.weight_summary()
    lo, hi = s.weight_range
    # per-view estimates from ~300-600 coordinates each, shrunk: within ~10 % of each other
    assert 0.9 < lo <= 1.0 <= hi < 1.1 and s.n_down_weighted == 0
    assert abs(res.camera.fx - CAM.fx) < 4 * res.sigma["fx"]


def test_a_noisy_view_rejected_against_the_pooled_level_comes_back_weighted(grid):
    obs = _exact(grid, 16, 5)
    rng = np.random.default_rng(6)
    sigma = np.where(np.arange(obs.n_views) % 3 == 0, 0.2, 0.02)  # 0.2 px: most dots over the floor
    obs = dataclasses.replace(obs, q=tuple(a + rng.normal(0.0, s, a.shape) for a, s in zip(obs.q, sigma)))
    e = _solve(obs, grid[0], False)
    assert {r.view for r in e.rejected_views} == set(np.flatnonzero(sigma == 0.2))
    w = _solve(obs, grid[0], True)
    assert not w.rejected_views
    wv = np.array([np.median(a) for a in w.observations.weight])
    assert 0.085 < np.median(wv[sigma == 0.2]) / np.median(wv[sigma == 0.02]) < 0.118
    assert abs(w.camera.fx - CAM.fx) < 4 * w.sigma["fx"]


def test_size_weights_follow_a_noise_falling_with_the_radius(grid):
    # a linear render's centre noise falls as 1 / sqrt(radius) (edge samples grow with the
    # perimeter); radii spread over 2-6 px as on the six-tag board: the classes at quantiles
    # of the radius must weight the smallest and the largest dots in the ratio of their noise
    obs = _exact(grid, 14, 21)
    rng = np.random.default_rng(22)
    rad = tuple(rng.uniform(2.0, 6.0, len(a)) for a in obs.q)
    sig = tuple(0.02 * np.sqrt(2.0 / r) for r in rad)
    obs = dataclasses.replace(obs, q=tuple(a + rng.normal(0.0, 1.0, a.shape) * s[:, None] for a, s in zip(obs.q, sig)),
                              dot_radius_px=rad)
    res = _solve(obs, grid[0], True)
    wt, r, s = (np.concatenate(x) for x in (res.observations.weight, rad, sig))
    lo, hi = r < np.quantile(r, 1 / 8), r > np.quantile(r, 7 / 8)
    ratio = np.median(wt[lo]) / np.median(wt[hi])
    true = np.sqrt(np.mean(s[hi] ** 2) / np.mean(s[lo] ** 2))  # 0.62
    # each class from ~1200 residual coordinates: its robust scale is good to ~2.5 %
    assert abs(ratio / true - 1.0) < 0.1
    assert abs(res.camera.fx - CAM.fx) < 4 * res.sigma["fx"]


def test_a_broken_view_is_not_let_back_in_at_its_own_level(grid):
    # a 10x noisier view is a noisy view (weighted, kept: the test above); one at 100x the
    # others' noise is a broken one (a wrong pose, a misread): the weights' range stops at 20x,
    # so against the others' level most of its dots are outliers and the view is rejected
    obs = _exact(grid, 14, 11)
    rng = np.random.default_rng(12)
    sigma = np.where(np.arange(obs.n_views) == 4, 2.0, 0.02)
    obs = dataclasses.replace(obs, q=tuple(a + rng.normal(0.0, s, a.shape) for a, s in zip(obs.q, sigma)))
    w = _solve(obs, grid[0], True)
    assert {r.view for r in w.rejected_views} == {4}
    assert w.rms_per_coordinate_px < 1.5 * 0.02
    assert abs(w.camera.fx - CAM.fx) < 4 * w.sigma["fx"]
