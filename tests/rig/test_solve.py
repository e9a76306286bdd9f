"""N-camera rig solve on synthetic rigs with known truth: recovery within noise-derived sigmas."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import R_from_r, compose_rt, invert_rt
from runecal.rig import (FrameObservations, MultiRigParams, calibrate_multi_rig, components, frame_key,
                         match_frames, spanning_tree, synthetic_frame_observations)
from runecal.stereo import RigObservations, RigParams, calibrate_rig, rotation_angle_deg
from runecal.testing.rigs import bridged_poses, grid_points, perturbed, three_cameras

SIGMA = 0.25  # px per coordinate


def _bridged(seed: int, n_per_pair: int = 6, sigma: float = SIGMA):
    rng = np.random.default_rng(seed)
    cams, rt = three_cameras()
    pts = grid_points(12, 8, 18.0)
    poses, drop = bridged_poses(n_per_pair, rng, pts)
    obs = synthetic_frame_observations(cams, rt, pts, poses, sigma, rng, drop=drop)
    return rng, cams, rt, pts, poses, obs


def _rt_errors(rt_est, rt_true):
    """Per-axis translation error (mm) and rotation-error angle (deg)."""
    return rt_est[3:] - rt_true[3:], rotation_angle_deg(R_from_r(rt_est[:3]), R_from_r(rt_true[:3]))


def test_bridged_three_camera_rig_recovers_extrinsics_within_sigma():
    rng, cams, rt, pts, poses, obs = _bridged(1)
    c = obs.counts()
    assert not ((c[:, 0] > 0) & (c[:, 2] > 0)).any()  # cameras 0 and 2 never share a frame
    res = calibrate_multi_rig(obs, pts, [perturbed(cam, rng) for cam in cams], MultiRigParams(noise_px=SIGMA))
    assert res and res.frame_used.all(), res.frame_reason
    assert res.shared_frames[0, 2] == 0 and set(res.spanning_tree) == {(0, 1), (1, 2)}
    for k in (1, 2):
        et, er = _rt_errors(res.rt_cam_ref[k], rt[k])
        # per-axis: 4 sigma (p ~ 6e-5 each); the rotation-error angle against its RMS: 3 x
        assert np.all(np.abs(et) < 4 * res.sigma_translation_mm[k]), (k, et, res.sigma_translation_mm[k])
        assert er < 3 * res.sigma_rotation_deg[k]
    # the bridged pair: its transform and sigmas come through camera 1
    p = res.pair("cam0", "cam2")
    truth = compose_rt(rt[2], invert_rt(rt[0]))
    et, er = _rt_errors(p.rt_b_a, truth)
    assert p.shared_frames == 0 and np.all(np.abs(et) < 4 * p.sigma_translation_mm) and er < 3 * p.sigma_rotation_deg
    assert abs(p.baseline_mm - np.linalg.norm(truth[3:])) < 4 * p.sigma_baseline_mm
    # bridged through camera 1, the pair is less certain than either of its links
    assert p.sigma_rotation_deg > max(res.pair(0, 1).sigma_rotation_deg, res.pair(1, 2).sigma_rotation_deg)
    # intrinsics of every camera, per parameter
    for k, cam in enumerate(cams):
        est = res.cameras[k]
        e = np.r_[est.fx, est.fy, est.cx, est.cy] - np.r_[cam.fx, cam.fy, cam.cx, cam.cy]
        assert np.all(np.abs(e) < 4 * res.sigma_intrinsics[k][:4])


def test_noise_free_is_exact_and_the_reference_is_only_a_choice_of_frame():
    rng, cams, rt, pts, poses, obs = _bridged(2, n_per_pair=3, sigma=0.0)
    res = calibrate_multi_rig(obs, pts, [perturbed(cam, rng) for cam in cams])
    assert res and res.converged and res.rejected_dots == 0
    assert np.abs(res.rt_cam_ref - rt).max() < 1e-7
    assert np.abs(res.rt_ref_board - poses).max() < 1e-6
    # noisy data, reference cam1 instead of cam0: the same minimum, expressed in another frame
    rng, cams, rt, pts, poses, obs = _bridged(3)
    guesses = [perturbed(cam, rng) for cam in cams]
    a = calibrate_multi_rig(obs, pts, guesses, MultiRigParams(noise_px=SIGMA), reference="cam0")
    b = calibrate_multi_rig(obs, pts, guesses, MultiRigParams(noise_px=SIGMA), reference="cam1")
    assert a and b and b.reference == 1 and np.all(b.rt_cam_ref[1] == 0)
    pa, pb = a.pair(0, 2), b.pair(0, 2)
    # converged to 1e-6 of the sigmas (LM stops when chi^2 moves by < 2e-6)
    assert np.all(np.abs(pa.rt_b_a[3:] - pb.rt_b_a[3:]) < 1e-3 * pa.sigma_translation_mm)
    assert pb.sigma_baseline_mm == pytest.approx(pa.sigma_baseline_mm, rel=1e-3)
    assert pb.sigma_rotation_deg == pytest.approx(pa.sigma_rotation_deg, rel=1e-3)


def test_sigmas_match_the_spread_over_noise_draws():
    cams, rt = three_cameras()
    pts = grid_points(10, 7, 20.0)
    poses, drop = bridged_poses(4, np.random.default_rng(7), pts)
    z = []
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        obs = synthetic_frame_observations(cams, rt, pts, poses, SIGMA, rng, drop=drop)
        res = calibrate_multi_rig(obs, pts, cams, MultiRigParams(noise_px=SIGMA))
        assert res
        for a, b in ((0, 1), (1, 2), (0, 2)):
            p = res.pair(a, b)
            truth = compose_rt(rt[b], invert_rt(rt[a]))
            z += list((p.rt_b_a[3:] - truth[3:]) / p.sigma_translation_mm)
    # 72 normalised errors (correlated across pairs; ~40 independent): RMS within 0.7-1.35
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.7 < rms < 1.35, rms


def test_disconnected_graph_names_its_components():
    rng, cams, rt, pts, poses, obs = _bridged(4)
    # camera 1 takes no picture at all: {cam0} and {cam2} are not tied together
    drop = [(f, 1) for f in range(obs.n_frames)]
    obs = synthetic_frame_observations(cams, rt, pts, poses, SIGMA, rng, drop=drop + [(f, 0) for f in range(6, 12)]
                                       + [(f, 2) for f in range(6)])
    res = calibrate_multi_rig(obs, pts, cams)
    assert not res
    assert "not connected" in res.reason and "{cam0} | {cam1} | {cam2}" in res.reason
    assert components(res.shared_frames) == [[0], [1], [2]]


def test_two_cameras_is_the_stereo_solve():
    rng, cams, rt, pts, poses, obs = _bridged(5)
    sub = obs.select_frames(range(6)).select_cameras(["cam0", "cam1"])
    gl, gr = perturbed(cams[0], rng), perturbed(cams[1], rng)
    m = calibrate_multi_rig(sub, pts, [gl, gr])
    s = calibrate_rig(RigObservations(tuple(p[0] for p in sub.point_index), tuple(q[0] for q in sub.q),
                                      tuple(p[1] for p in sub.point_index), tuple(q[1] for q in sub.q),
                                      sub.sizes[0], sub.sizes[1]), pts, gl, gr, RigParams())
    assert m and s
    assert np.array_equal(s.rt_right_left, m.rt_cam_ref[1]) and np.array_equal(s.covariance, m.covariance)
    assert s.sigma_baseline_mm == m.sigma_baseline_mm[1] and s.rms_per_point_px == m.rms_per_point_px
    assert np.array_equal(s.camera_right.dist, m.cameras[1].dist)


def test_frame_rejection_and_fixed_intrinsics():
    rng, cams, rt, pts, poses, obs = _bridged(6)
    # frame 3: camera 1's picture was taken after the board moved by 3 mm (unsynchronised)
    q = [list(qf) for qf in obs.q]
    moved = compose_rt(rt[1], poses[3] + np.r_[0, 0, 0, 3.0, -2.0, 0.0])
    q[3][1] = cams[1].project_board(moved, pts[obs.point_index[3][1]]) + rng.normal(0, SIGMA, q[3][1].shape)
    bad = FrameObservations(obs.camera_names, obs.sizes, obs.point_index, tuple(tuple(x) for x in q))
    res = calibrate_multi_rig(bad, pts, cams, MultiRigParams(fix_intrinsics=("cam0", "cam1", "cam2"), noise_px=SIGMA))
    assert res and not res.frame_used[3] and res.frame_used.sum() == obs.n_frames - 1
    assert "RMS" in res.frame_reason[3] or "inliers" in res.frame_reason[3]
    assert all(np.array_equal(a.K, b.K) for a, b in zip(res.cameras, cams))
    assert all(np.all(s == 0) for s in res.sigma_intrinsics)
    for k in (1, 2):
        et, er = _rt_errors(res.rt_cam_ref[k], rt[k])
        assert np.all(np.abs(et) < 4 * res.sigma_translation_mm[k]) and er < 3 * res.sigma_rotation_deg[k]


def test_misuse_raises():
    rng, cams, rt, pts, poses, obs = _bridged(7, n_per_pair=2)
    with pytest.raises(ValueError, match="size"):
        calibrate_multi_rig(obs, pts, [cams[0].replace(size=(640, 480))] + cams[1:])
    with pytest.raises(ValueError, match="no camera"):
        calibrate_multi_rig(obs, pts, cams, reference="nope")
    with pytest.raises(ValueError, match="no camera"):
        calibrate_multi_rig(obs, pts, cams, MultiRigParams(fix_intrinsics=("cam9",)))
    with pytest.raises(ValueError, match="3 cameras"):
        calibrate_multi_rig(obs, pts, cams[:2])
    with pytest.raises(TypeError):
        MultiRigParams(fix_intrinsics="cam0")
    with pytest.raises(ValueError, match="unique"):
        FrameObservations(("a", "a"), ((10, 10), (10, 10)), (), ())


def test_spanning_tree_prefers_the_most_shared_frames():
    S = np.array([[9, 2, 5, 0], [2, 9, 4, 1], [5, 4, 9, 3], [0, 1, 3, 9]])
    assert spanning_tree(S, 0) == [(0, 2), (2, 1), (2, 3)]
    assert components(np.diag([1, 1, 1])) == [[0], [1], [2]]


@pytest.mark.parametrize("names, files, keys", [
    (["cam0", "cam1"], [["a/cam0_0001.png", "a/cam0_0002.png"], ["a/cam1_0002.png", "a/cam1_0003.png"]],
     ["0001", "0002", "0003"]),
    (["left", "right"], [["l/img_7.png", "l/img_10.png"], ["r/img_10.png", "r/img_7.png"]], ["7", "10"]),
    (["a", "b"], [["x/1700000000123.png"], ["y/1700000000123.png", "y/1700000000456.png"]],
     ["1700000000123", "1700000000456"]),
])
def test_match_frames_by_stem(names, files, keys):
    got, index = match_frames(files, names)
    assert got == keys
    for k, row in zip(got, index):
        for c, i in enumerate(row):
            if i >= 0:
                assert frame_key(files[c][i].split("/")[-1].split(".")[0], names[c],
                                 frozenset({"img"})) == k


def test_match_frames_refuses_ambiguous_names():
    with pytest.raises(ValueError, match="same frame key"):
        match_frames([["a/cam0_1.png", "a/1.png"], ["b/1.png"]], ["cam0", "cam1"])


def test_normal_equations_match_finite_differences():
    from runecal.rig.solve import _Problem

    rng, cams, rt, pts, poses, obs = _bridged(8, n_per_pair=2)
    F, C = obs.n_frames, obs.n_cameras
    prob = _Problem(obs, pts, (5, 5, 5), (True, True, True), 0, np.arange(F))
    fixed = [np.r_[c.fx, c.fy, c.cx, c.cy, c.dist] for c in cams]
    x = prob.pack(fixed, rt, poses) + rng.normal(0, 1e-3, prob.n)
    masks = [[np.ones(len(obs.point_index[f][c]), bool) for c in range(C)] for f in range(F)]
    _, H, g, _, _ = prob.evaluate(x, fixed, masks)

    def residuals(x):
        res = prob.evaluate(x, fixed, masks, want_normal=False)[3]
        return np.concatenate([res[f, c].ravel() for f in range(F) for c in range(C)])

    J = np.zeros((len(residuals(x)), prob.n))
    for k in range(prob.n):
        e = np.zeros(prob.n)
        e[k] = 1e-6 * max(1.0, abs(x[k]))
        J[:, k] = (residuals(x + e) - residuals(x - e)) / (2 * e[k])
    Hn = J.T @ J
    # central differences: relative truncation + rounding error ~1e-7 of each entry's scale
    scale = np.sqrt(np.outer(np.diag(Hn), np.diag(Hn)))
    assert np.max(np.abs(H - Hn) / scale) < 1e-5
    assert np.max(np.abs(g - J.T @ residuals(x))) < 1e-6 * np.max(np.abs(g))
