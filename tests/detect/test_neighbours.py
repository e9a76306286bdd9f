"""Radius pairs and nearest neighbours of runecal.detect.neighbours against scipy's k-d tree."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from runecal.detect.neighbours import nearest_within, pairs_within


@pytest.mark.parametrize("seed,n,r", [(0, 300, 25.0), (1, 2000, 4.0), (2, 50, 1e4), (3, 400, 0.5)])
def test_pairs_within_equals_the_kdtree(seed, n, r):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 500, (n, 2))
    pts[::17] = pts[1::17][: len(pts[::17])]  # coincident points
    pts[5] = np.nan  # takes part in no pair
    i, j, d = pairs_within(pts, r)
    fin = np.flatnonzero(np.all(np.isfinite(pts), 1))
    ref = cKDTree(pts[fin]).query_pairs(r, output_type="ndarray")
    ref = {(int(fin[a]), int(fin[b])) for a, b in ref}
    got = {(int(a), int(b)) for a, b in zip(i, j)}
    assert np.all(i < j) and len(got) == len(i) and got == ref
    assert np.allclose(d, np.linalg.norm(pts[i] - pts[j], axis=1)) and np.all(d <= r)
    assert pairs_within(pts[:1], r)[0].size == 0 and pairs_within(pts, 0.0)[0].size == 0


def test_nearest_within_equals_the_kdtree_neighbours_within_the_radius():
    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 300, (500, 2))
    k, r = 8, 30.0
    dist, nb = nearest_within(pts, k, r)
    rd, rn = cKDTree(pts).query(pts, k=k + 1)
    rd, rn = rd[:, 1:], rn[:, 1:]  # the point itself first
    inside = rd <= r
    assert np.array_equal(nb >= 0, inside)
    assert np.array_equal(np.where(inside, rn, -1), nb)
    assert np.allclose(np.where(inside, rd, np.inf), dist)
    # fewer points than k: as many columns as other points
    d2, n2 = nearest_within(pts[:3], k, 1e9)
    assert d2.shape == (3, 2) and set(n2[0]) == {1, 2}
