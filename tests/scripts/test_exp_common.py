"""scripts/_exp_common.py's caches (loaded from its file: it is a sibling module of the scripts)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from runecal.camera import Camera
from runecal.testing.targets import blank_card



@pytest.fixture(scope="module")
def X(exp_common):
    return exp_common


def test_render_cached_reuses_the_image(X, tmp_path):
    from runecal.render import Look

    t = blank_card(40.0, 30.0)
    cam = Camera(K=np.array([[300.0, 0, 79.5], [0, 300.0, 59.5], [0, 0, 1]]), dist=np.zeros(5), size=(160, 120))
    rt = np.r_[0.0, 0.0, 0.0, -20.0, -15.0, 200.0]
    a = X.render_cached(tmp_path, [(t, rt)], cam, Look(), (1, 2))
    mtime = Path(a.path).stat().st_mtime_ns
    b = X.render_cached(tmp_path, [(t, rt)], cam, Look(), (1, 2))
    assert a.path == b.path and Path(b.path).stat().st_mtime_ns == mtime
    c = X.render_cached(tmp_path, [(t, rt)], cam, Look(), (1, 3))
    assert c.path != a.path
    assert a.image().shape == (120, 160)


def test_cached_result_runs_once_per_key(X, tmp_path):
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


def test_rune_usable_needs_found_and_enough_dots(X):
    assert X.rune_usable(_det(12)) and not X.rune_usable(_det(11))
    assert not X.rune_usable(_det(100, found=False))
    assert X.rune_usable(_det(5), min_points=5)


@pytest.mark.slow
def test_rune_two_pass_cached_is_the_cli_two_pass_and_is_reused(X, tmp_path):
    from runecal.calibrate.solve import CalibrationParams
    from runecal.camera import builtin_camera
    from runecal.render import Look, sample_poses
    from runecal.targets.layout import rune_board
    from runecal.workflows.mono import detect_two_pass

    cam = builtin_camera("mild")
    board = rune_board("rune129", sheet="A4")
    poses = sample_poses(cam, board, 6, np.random.default_rng(0), out_of_frame_fraction=0.0)
    views = [X.render_cached(tmp_path, [(board, rt)], cam, Look(), (0, i)) for i, rt in enumerate(poses)]
    got, notes = X.rune_two_pass_cached(views, board)
    want, want_notes = detect_two_pass([v.path for v in views], board, CalibrationParams(), progress=False)
    assert notes == want_notes and any("second detection pass" in n for n in notes)
    for g, w in zip(got, want):
        assert g["found"] and g["n_tags"] == len(w.tags)
        np.testing.assert_array_equal(g["point_index"], w.board.point_index)
        np.testing.assert_array_equal(g["xy"], w.board.xy)
    cached = sorted(tmp_path.glob("*.rune2_*.npz"))
    assert len(cached) == len(views)
    mtimes = [f.stat().st_mtime_ns for f in cached]
    again, notes2 = X.rune_two_pass_cached(views, board)
    assert notes2 == notes and [f.stat().st_mtime_ns for f in cached] == mtimes
    for a, g in zip(again, got):
        np.testing.assert_array_equal(a["xy"], g["xy"])
