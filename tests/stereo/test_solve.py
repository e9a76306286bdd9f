"""Joint rig solve on synthetic rigs with known truth: recovery within noise-derived tolerances."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import R_from_r
from runecal.stereo import (RigObservations, RigParams, calibrate_rig, compose_rt, rotation_angle_deg,
                            synthetic_rig_observations)
from runecal.testing.rigs import grid_points, perturbed, stereo_board_poses, true_rig

SIGMA = 0.25  # px per coordinate


def _scene(seed: int, n_pairs: int = 14, sigma: float = SIGMA, **kw):
    rng = np.random.default_rng(seed)
    cl, cr, rt_rl = true_rig()
    pts = grid_points()
    poses = stereo_board_poses(n_pairs, rng, pts)
    obs = synthetic_rig_observations(cl, cr, rt_rl, pts, poses, sigma, rng, **kw)
    return rng, cl, cr, rt_rl, pts, poses, obs


def _errors(res, rt_rl):
    eb = res.baseline_mm - np.linalg.norm(rt_rl[3:])
    er = rotation_angle_deg(R_from_r(res.rt_right_left[:3]), R_from_r(rt_rl[:3]))
    return eb, er


def test_noise_free_recovers_truth_exactly():
    rng, cl, cr, rt_rl, pts, poses, obs = _scene(0, sigma=0.0)
    res = calibrate_rig(obs, pts, perturbed(cl, rng), perturbed(cr, rng))
    assert res and res.converged
    assert np.abs(res.rt_right_left - rt_rl).max() < 1e-8
    assert np.abs(res.camera_left.K - cl.K).max() < 1e-6
    assert np.abs(res.camera_right.dist - cr.dist).max() < 1e-9
    assert np.abs(res.rt_left_board - poses).max() < 1e-6
    assert res.rejected_dots == 0 and res.pair_used.all()


@pytest.mark.parametrize("fix", [False, True])
def test_recovery_within_noise_derived_sigma(fix):
    rng, cl, cr, rt_rl, pts, poses, obs = _scene(1)
    guess_l, guess_r = (cl, cr) if fix else (perturbed(cl, rng), perturbed(cr, rng))
    # the true noise level gives the Cramer-Rao-like sigma of this geometry (J at the estimate)
    res = calibrate_rig(obs, pts, guess_l, guess_r,
                        RigParams(fix_intrinsics_left=fix, fix_intrinsics_right=fix, noise_px=SIGMA))
    assert res
    eb, er = _errors(res, rt_rl)
    assert abs(eb) < 4 * res.sigma_baseline_mm
    # rotation-error angle: sigma_rotation_deg is its RMS (3 axes); 3 x RMS has p < 1e-4
    assert er < 3 * res.sigma_rotation_deg
    et = res.rt_right_left[3:] - rt_rl[3:]
    assert np.all(np.abs(et) < 4 * res.sigma_translation_mm)
    # the estimated noise is the true one (about 4000 coordinates: 3 % relative spread)
    est = calibrate_rig(obs, pts, guess_l, guess_r, RigParams(fix_intrinsics_left=fix, fix_intrinsics_right=fix))
    assert est.sigma_px == pytest.approx(SIGMA, rel=0.08)
    # per-coordinate RMS is per-point / sqrt(2), and both are close to the noise
    assert est.rms_per_coordinate_px == pytest.approx(est.rms_per_point_px / np.sqrt(2))
    assert est.rms_per_coordinate_px == pytest.approx(SIGMA, rel=0.08)
    if not fix:
        sl = res.sigma_intrinsics_left
        assert np.all(np.abs(res.camera_left.K[[0, 1, 0, 1], [0, 1, 2, 2]] - cl.K[[0, 1, 0, 1], [0, 1, 2, 2]])
                      < 4 * sl[:4])
    else:
        assert np.array_equal(res.camera_left.K, cl.K) and np.all(res.sigma_intrinsics_left == 0)


def test_reported_sigma_matches_spread_over_seeds():
    # one geometry, 24 noise draws: the spread of the errors is what the covariance predicts
    cl, cr, rt_rl = true_rig()
    pts = grid_points()
    poses = stereo_board_poses(10, np.random.default_rng(5), pts)
    eb, er, sb, sr = [], [], [], []
    for seed in range(24):
        rng = np.random.default_rng(1000 + seed)
        obs = synthetic_rig_observations(cl, cr, rt_rl, pts, poses, SIGMA, rng)
        res = calibrate_rig(obs, pts, perturbed(cl, rng), perturbed(cr, rng))
        assert res
        b, r = _errors(res, rt_rl)
        eb.append(b)
        er.append(r)
        sb.append(res.sigma_baseline_mm)
        sr.append(res.sigma_rotation_deg)
    # 24 samples: the RMS of the errors has ~15 % relative spread (1 sigma) around the truth;
    # sigma_rotation_deg is the RMS of the rotation-error angle by definition.
    ratio_b = np.sqrt(np.mean(np.square(eb))) / np.mean(sb)
    ratio_r = np.sqrt(np.mean(np.square(er))) / np.mean(sr)
    assert 0.65 < ratio_b < 1.45, ratio_b
    assert 0.65 < ratio_r < 1.45, ratio_r
    # and the reported sigma itself is stable across draws (it is a property of the geometry)
    assert np.std(sb) < 0.1 * np.mean(sb)


def test_one_camera_missing_the_board_in_some_pairs():
    rng, cl, cr, rt_rl, pts, poses, obs = _scene(2, n_pairs=14, drop_left=[2, 7], drop_right=[4, 9, 11])
    assert (obs.counts()[[2, 7], 0] == 0).all() and (obs.counts()[[4, 9, 11], 1] == 0).all()
    res = calibrate_rig(obs, pts, perturbed(cl, rng), perturbed(cr, rng), RigParams(noise_px=SIGMA))
    assert res and res.pair_used.all(), res.pair_reason
    eb, er = _errors(res, rt_rl)
    assert abs(eb) < 4 * res.sigma_baseline_mm and er < 3 * res.sigma_rotation_deg
    # a pair seen by the right camera only still gets its board pose (through the rig)
    sub = np.sqrt(np.diag(res.covariance))
    names = res.param_names
    for v in (2, 7):
        j = names.index(f"pose{v}.tx")
        assert np.all(np.abs(res.rt_left_board[v, 3:] - poses[v, 3:]) < 5 * sub[j:j + 3])
    assert np.all(np.isfinite(res.residual_right[2])) and res.residual_left[2].shape == (0, 2)
    # epipolar errors exist only where both cameras saw dots
    assert np.isnan(res.pair_epipolar_rms_px[[2, 7, 4, 9, 11]]).all()
    assert np.isfinite(np.delete(res.pair_epipolar_rms_px, [2, 7, 4, 9, 11])).all()


def test_partial_views_use_every_dot_seen_by_either_camera():
    # boards pushed to the edges so that many pairs are seen only partly, and differently, by each camera
    rng = np.random.default_rng(3)
    cl, cr, rt_rl = true_rig()
    pts = grid_points()
    poses = stereo_board_poses(14, rng, pts, spread=0.5, z_range=(380, 600))
    obs = synthetic_rig_observations(cl, cr, rt_rl, pts, poses, SIGMA, rng)
    c = obs.counts()
    n_common = np.array([len(obs.common(i)[0]) for i in range(obs.n_pairs)])
    partial = (c.min(axis=1) < len(pts))
    assert partial.sum() >= 5 and (n_common < c.max(axis=1)).sum() >= 5
    res = calibrate_rig(obs, pts, perturbed(cl, rng), perturbed(cr, rng), RigParams(noise_px=SIGMA))
    assert res
    used = sum(int(res.inlier_left[v].sum() + res.inlier_right[v].sum()) for v in range(obs.n_pairs))
    # every dot of the used pairs entered the solve (inlier or rejected), not only the common ones
    assert used + res.rejected_dots == c[res.pair_used].sum() > 2 * n_common[res.pair_used].sum()
    eb, er = _errors(res, rt_rl)
    assert abs(eb) < 4 * res.sigma_baseline_mm and er < 3 * res.sigma_rotation_deg


def test_rejects_outlier_dots_and_an_unsynchronised_pair():
    rng, cl, cr, rt_rl, pts, poses, obs = _scene(4, n_pairs=12)
    ql = [q.copy() for q in obs.q_left]
    # 30 gross outliers (5-15 px) in the left images
    bad = []
    for k in range(30):
        v = int(rng.integers(obs.n_pairs))
        i = int(rng.integers(len(ql[v])))
        ql[v][i] += rng.uniform(5, 15, 2) * rng.choice([-1, 1], 2)
        bad.append((v, i))
    # pair 5: the board moved 3 mm between the two exposures (right image re-rendered)
    moved = compose_rt(rt_rl, poses[5] + np.r_[0, 0, 0, 3.0, -2.0, 0.0])
    qr = list(obs.q_right)
    qr[5] = cr.project_board(moved, pts[obs.point_index_right[5]]) + rng.normal(0, SIGMA, qr[5].shape)
    obs2 = RigObservations(obs.point_index_left, tuple(ql), obs.point_index_right, tuple(qr),
                           obs.size_left, obs.size_right)
    res = calibrate_rig(obs2, pts, perturbed(cl, rng), perturbed(cr, rng), RigParams(noise_px=SIGMA))
    assert res
    assert not res.pair_used[5] and ("RMS" in res.pair_reason[5] or "inliers" in res.pair_reason[5])
    assert res.pair_used.sum() == obs.n_pairs - 1
    for v, i in bad:
        if v != 5:
            assert not res.inlier_left[v][i]
    # few good dots lost: at 4 sigma, p = exp(-8) per dot
    n_good = sum(len(a) for v, a in enumerate(obs.q_left) if v != 5) * 2
    assert res.rejected_dots <= len(bad) + 0.002 * n_good + 3
    eb, er = _errors(res, rt_rl)
    assert abs(eb) < 4 * res.sigma_baseline_mm and er < 3 * res.sigma_rotation_deg


def test_agrees_with_opencv_stereo_calibrate():
    import cv2

    from runecal.testing.baselines import opencv_stereo_calibrate

    rng, cl, cr, rt_rl, pts, poses, obs = _scene(5, n_pairs=10, margin_px=-1e9)
    # OpenCV needs every point seen by both cameras: keep the scene fully in view
    c = obs.counts()
    keep = [v for v in range(obs.n_pairs) if c[v, 0] == c[v, 1] == len(pts)]
    assert len(keep) >= 5
    obs = obs.select(keep)
    res = calibrate_rig(obs, pts, cl, cr, RigParams(fix_intrinsics_left=True, fix_intrinsics_right=True,
                                                    reject_k=1e3))
    cv = opencv_stereo_calibrate(pts, obs.q_left, obs.q_right, cl.size, cr.size, intrinsics=(cl, cr),
                                 flags=cv2.CALIB_FIX_INTRINSIC,
                                 criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 300, 1e-14))
    rms, R, T = cv.rms_per_point_px, R_from_r(cv.rt_right_left[:3]), cv.rt_right_left[3:]
    # same model, same data, same cost: the minimisers agree far below the noise-induced sigma
    assert rms == pytest.approx(res.rms_per_point_px, rel=1e-5)
    assert np.all(np.abs(T - res.rt_right_left[3:]) < 0.01 * res.sigma_translation_mm)
    assert rotation_angle_deg(R, R_from_r(res.rt_right_left[:3])) < 0.01 * res.sigma_rotation_deg


@pytest.mark.parametrize("model, D", [("opencv4", 4)])
def test_other_lens_models(model, D):
    # (opencv8 is not tested here: for a mild lens its rational terms are nearly degenerate,
    # num/den cancel, and LM crawls along that valley for hundreds of iterations.)
    rng, cl, cr, rt_rl, pts, poses, obs = _scene(6, n_pairs=16)
    res = calibrate_rig(obs, pts, perturbed(cl, rng), perturbed(cr, rng),
                        RigParams(lens_model=model, noise_px=SIGMA))
    assert res and len(res.camera_left.dist) == D and len(res.sigma_intrinsics_right) == 4 + D
    eb, er = _errors(res, rt_rl)
    assert abs(eb) < 4 * res.sigma_baseline_mm and er < 3 * res.sigma_rotation_deg


def test_failures_are_falsy_with_a_reason_and_misuse_raises():
    rng, cl, cr, rt_rl, pts, poses, obs = _scene(7, n_pairs=4)
    # no pair with both cameras: not a bug, a falsy result
    lonely = RigObservations(obs.point_index_left[:2] + ((), ()), obs.q_left[:2] + (np.zeros((0, 2)),) * 2,
                             ((), ()) + obs.point_index_right[2:], (np.zeros((0, 2)),) * 2 + obs.q_right[2:],
                             obs.size_left, obs.size_right)
    res = calibrate_rig(lonely, pts, cl, cr)
    assert not res and "both cameras" in res.reason and len(res.pair_reason) == 4
    with pytest.raises(ValueError, match="size"):
        calibrate_rig(obs, pts, cl.replace(size=(640, 480)), cr)
    with pytest.raises(ValueError, match="out of range"):
        calibrate_rig(obs, pts[:10], cl, cr)
    with pytest.raises(ValueError):
        RigParams(reject_k=0)
    with pytest.raises(ValueError):
        RigParams(lens_model="fisheye")
    with pytest.raises(TypeError):
        synthetic_rig_observations(cl, cr, rt_rl, pts, poses, 0.1, rng=1)
