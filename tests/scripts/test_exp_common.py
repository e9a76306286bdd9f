"""Small fast tests of scripts/_exp_common.py (the helpers of the issue-6 experiments)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import _exp_common as X  # noqa: E402
from runecal.camera import Camera, R_from_r, r_from_R  # noqa: E402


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
    got = X.normal_angle_deg(np.r_[r_from_R(R), rt_true[3:]], rt_true)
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
    assert X.normal_angle_deg(np.r_[r_from_R(R), rt[3:]], rt) == pytest.approx(0.0, abs=1e-10)
    assert np.isnan(X.normal_angle_deg(np.full(6, np.nan), rt))
    with pytest.raises(ValueError):
        X.normal_angle_deg(np.zeros(5), rt)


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
        got, rms = X.match_grid_order(noisy, truth, shape)
        assert rms < 0.05
        np.testing.assert_allclose(got, truth, atol=0.1)


def test_subset_draws_are_distinct_sorted_and_reproducible():
    a = X.subset_draws(20, 5, 7, np.random.default_rng(1))
    b = X.subset_draws(20, 5, 7, np.random.default_rng(1))
    assert len(a) == 7
    for s, t in zip(a, b):
        np.testing.assert_array_equal(s, t)
        assert len(np.unique(s)) == 5 and np.all(np.diff(s) > 0) and s.max() < 20
    assert X.subset_draws(4, 5, 3, np.random.default_rng(0)) == []
    with pytest.raises(ValueError):
        X.subset_draws(4, 0, 3, np.random.default_rng(0))


def test_intrinsics6_and_opencv_calibrate_recover_an_exact_camera():
    cam = Camera(K=np.array([[800.0, 0, 321.0], [0, 805.0, 238.0], [0, 0, 1]]), dist=np.array([-0.1, 0.02, 0, 0, 0]),
                 size=(640, 480))
    np.testing.assert_allclose(X.intrinsics6(cam), [800, 805, 321, 238, -0.1, 0.02])
    jj, ii = np.divmod(np.arange(9 * 6), 9)
    pts = np.c_[ii * 20.0, jj * 20.0, np.zeros(54)]
    idx, qs = [], []
    for k, tilt in enumerate([10, 25, 35, 40, 20, 30]):
        rt = _rt(tilt, azimuth=k * 1.1, t=(-80.0 + 10 * k, -50.0, 400.0 + 20 * k))
        idx.append(np.arange(54))
        qs.append(cam.project_board(rt, pts))
    est, rms, reason = X.opencv_calibrate(idx, qs, pts, cam.size)
    assert reason == "" and rms < 1e-3
    np.testing.assert_allclose(X.intrinsics6(est)[:4], X.intrinsics6(cam)[:4], atol=1e-2)
    assert X.param_errors6(est, cam)["k1"] == pytest.approx(0.0, abs=1e-4)
    none, _, why = X.opencv_calibrate(idx[:1], qs[:1], pts, cam.size)
    assert none is None and "views" in why


def test_aruco_target_matches_the_dictionary_and_is_detected_when_rendered(tmp_path):
    import cv2

    from runecal.render import Look, render_view

    t = X.aruco_target(7, side_mm=60.0, dictionary="DICT_4X4_50", margin_mm=15.0)
    bits = np.array(t.meta["aruco"]["bits"])
    assert bits.shape == (6, 6) and bits[0].all() and bits[-1].all() and bits[:, 0].all() and bits[:, -1].all()
    assert len(t.squares) == int(bits.sum())
    np.testing.assert_allclose(t.corner_xyz[:, :2], [[15, 15], [75, 15], [75, 75], [15, 75]])
    assert t.sheet_size == (90.0, 90.0)
    cam = Camera(K=np.array([[500.0, 0, 159.5], [0, 500.0, 119.5], [0, 0, 1]]), dist=np.zeros(5), size=(320, 240))
    rt = np.r_[0.2, -0.1, 0.05, -45.0, -45.0, 250.0]
    img, truth = render_view(t, cam, rt, Look(noise_sigma=1.0), np.random.default_rng(0))
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(d, p).detectMarkers(img)
    assert ids is not None and 7 in ids.ravel().tolist()
    c = corners[ids.ravel().tolist().index(7)].reshape(4, 2)
    # ArUco's corner order is the target's corner order (TL, TR, BR, BL on the print)
    assert np.max(np.linalg.norm(c - truth.corner_xy, axis=1)) < 1.0


def test_aruco_target_rejects_bad_arguments():
    with pytest.raises(ValueError):
        X.aruco_target(0, side_mm=0.0)
    with pytest.raises(ValueError):
        X.aruco_target(0, dictionary="DICT_NOPE")


def test_render_cached_reuses_the_image(tmp_path):
    from runecal.render import Look

    t = X.blank_card(40.0, 30.0)
    cam = Camera(K=np.array([[300.0, 0, 79.5], [0, 300.0, 59.5], [0, 0, 1]]), dist=np.zeros(5), size=(160, 120))
    rt = np.r_[0.0, 0.0, 0.0, -20.0, -15.0, 200.0]
    a = X.render_cached(tmp_path, [(t, rt)], cam, Look(), (1, 2))
    mtime = Path(a.path).stat().st_mtime_ns
    b = X.render_cached(tmp_path, [(t, rt)], cam, Look(), (1, 2))
    assert a.path == b.path and Path(b.path).stat().st_mtime_ns == mtime
    c = X.render_cached(tmp_path, [(t, rt)], cam, Look(), (1, 3))
    assert c.path != a.path
    assert a.image().shape == (120, 160)


def test_summaries():
    m, s, n = X.mean_std([1.0, 2.0, np.nan, 3.0])
    assert (m, n) == (2.0, 3) and s == pytest.approx(1.0)
    assert np.isnan(X.mean_std([5.0])[1])
    r = X.robust_summary([1, 2, 3, 4, np.nan])
    assert r["median"] == 2.5 and r["n"] == 4
    assert X.robust_summary([])["n"] == 0


def test_cached_result_runs_once_per_key(tmp_path):
    calls = []

    def fn():
        calls.append(1)
        return {"x": np.float64(1.5), "a": np.arange(3), "nan": float("nan")}

    a = X.cached_result(tmp_path, ("k", 1), fn)
    b = X.cached_result(tmp_path, ("k", 1), fn)
    c = X.cached_result(tmp_path, ("k", 2), fn)
    assert len(calls) == 2
    assert a["x"] == b["x"] == c["x"] == 1.5 and a["a"] == [0, 1, 2] and np.isnan(b["nan"])
    assert len(X.code_hash()) == 16


def _det(n_dots, n_tags=1, found=True):
    return {"found": found, "point_index": np.arange(n_dots), "xy": np.zeros((n_dots, 2)), "n_tags": n_tags}


def test_rune_usable_needs_found_and_enough_dots():
    assert X.rune_usable(_det(12)) and not X.rune_usable(_det(11))
    assert not X.rune_usable(_det(100, found=False))
    assert X.rune_usable(_det(5), min_points=5)


def test_second_pass_replaces_follows_runecal_calibrate_rule():
    first = [_det(100, 2), _det(100, 2), _det(100, 2), _det(100, 2), _det(0, 0, found=False)]
    second = [_det(90, 2), _det(89, 2), _det(120, 1), _det(100, 3, found=False), _det(40, 1)]
    assert X.second_pass_replaces(first, second) == [True, False, False, False, True]
    with pytest.raises(ValueError):
        X.second_pass_replaces(first, second[:2])


def test_rough_camera_recovers_an_exact_camera():
    from runecal.camera import builtin_camera
    from runecal.render import sample_poses
    from runecal.targets import rune_board

    truth, target = builtin_camera("strong"), rune_board("rune129", sheet="A4")
    dets = []
    for rt in sample_poses(truth, target, 5, np.random.default_rng(4), tilt_deg=(10, 50), out_of_frame_fraction=0.0):
        q = truth.project_board(rt, target.points)
        ok = np.flatnonzero((q[:, 0] > 0) & (q[:, 1] > 0) & (q[:, 0] < truth.size[0] - 1) & (q[:, 1] < truth.size[1] - 1))
        dets.append({"found": True, "point_index": ok, "xy": q[ok], "n_tags": 6})
    cam = X.rough_camera(dets, target.points, truth.size)
    np.testing.assert_allclose(X.intrinsics6(cam), X.intrinsics6(truth), rtol=1e-4, atol=1e-4)
