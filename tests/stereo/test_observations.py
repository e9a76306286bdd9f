"""Pairing images and the RigObservations container."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.stereo import RigObservations, pair_paths


def test_pair_by_name_ignores_camera_tags_and_reports_unpaired():
    left = ["cap/left/img_003.png", "cap/left/img_001.png", "cap/left/img_002.png"]
    right = ["cap/right/img_001.png", "cap/right/img_002.png", "cap/right/img_004.png"]
    pairs, unpaired = pair_paths(left, right, "name")
    assert pairs == [("cap/left/img_001.png", "cap/right/img_001.png"),
                     ("cap/left/img_002.png", "cap/right/img_002.png")]
    assert unpaired == ["cap/left/img_003.png", "cap/right/img_004.png"]
    pairs, _ = pair_paths(["a/0001_left.jpg", "a/0002_left.jpg"], ["b/0002_right.jpg", "b/0001_right.jpg"])
    assert pairs == [("a/0001_left.jpg", "b/0001_right.jpg"), ("a/0002_left.jpg", "b/0002_right.jpg")]


def test_pair_by_order_and_auto_fallback():
    left = ["l/a.png", "l/b.png"]
    right = ["r/x.png", "r/y.png"]
    assert pair_paths(left, right, "auto") == ([("l/a.png", "r/x.png"), ("l/b.png", "r/y.png")], [])
    assert pair_paths(left, right, "order")[0] == [("l/a.png", "r/x.png"), ("l/b.png", "r/y.png")]
    with pytest.raises(ValueError, match="by order"):
        pair_paths(left, right + ["r/z.png"], "order")
    with pytest.raises(ValueError):
        pair_paths(left, right, "closest")


def test_rig_observations_validate_and_select():
    pl = (np.array([0, 1, 2]), np.array([], int))
    ql = (np.zeros((3, 2)), np.zeros((0, 2)))
    pr = (np.array([1, 2, 3, 4]), np.array([5]))
    qr = (np.ones((4, 2)), np.ones((1, 2)))
    obs = RigObservations(pl, ql, pr, qr, (640, 480), (640, 480))
    assert obs.n_pairs == 2 and obs.counts().tolist() == [[3, 4], [0, 1]]
    idx, a, b = obs.common(0)
    assert idx.tolist() == [1, 2] and a.shape == b.shape == (2, 2)
    assert obs.select([1]).counts().tolist() == [[0, 1]] and obs.select([1]).names == ("pair001",)
    with pytest.raises(ValueError, match="observed twice"):
        RigObservations((np.array([1, 1]),), (np.zeros((2, 2)),), ((),), (np.zeros((0, 2)),), (64, 48), (64, 48))
    with pytest.raises(ValueError, match="pixel positions"):
        RigObservations((np.array([1]),), (np.zeros((2, 2)),), ((),), (np.zeros((0, 2)),), (64, 48), (64, 48))
    with pytest.raises(ValueError, match="one entry per pair"):
        RigObservations(pl, ql, pr[:1], qr[:1], (64, 48), (64, 48))
