"""Pairs of image points closer than a radius, and each point's nearest neighbours.

A uniform grid of cells of the radius: each point is compared with the points of its own cell
and of the four cells after it (right, and the three below), so every pair closer than the
radius is found once. numpy only; used where a k-d tree's import (``scipy.spatial``, about
0.5 s CPU in a fresh process) would cost more than the queries: the edge model's nesting test
and the calibration loop's neighbour search.
"""

from __future__ import annotations

import numpy as np

__all__ = ["pairs_within", "nearest_within"]

#: Cell offsets (x, y) of the half neighbourhood: with the own cell, each pair of cells once.
_HALF = ((1, 0), (-1, 1), (0, 1), (1, 1))


def pairs_within(points: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair of points at most ``r`` apart.

    Parameters
    ----------
    points : (N, 2) float
        Positions (any unit); rows with a NaN take part in no pair.
    r : float
        Radius, same unit.

    Returns
    -------
    i, j : (M,) int
        The pairs, ``i < j``, each once (in no particular order).
    d : (M,) float
        Their distances, ``<= r``.
    """
    p = np.asarray(points, float).reshape(-1, 2)
    empty = np.zeros(0, np.intp)
    keep = np.flatnonzero(np.all(np.isfinite(p), axis=1))
    if len(keep) < 2 or not (np.isfinite(r) and r > 0):
        return empty, empty, np.zeros(0)
    q = p[keep]
    cell = np.floor((q - q.min(axis=0)) / r).astype(np.int64)
    ncols = int(cell[:, 0].max()) + 3  # x shifted by one: the cell left of column 0 exists
    key = (cell[:, 1] + 1) * ncols + cell[:, 0] + 1
    order = np.argsort(key, kind="stable")
    ks = key[order]
    pos = np.empty(len(q), np.intp)
    pos[order] = np.arange(len(q))
    ii, jj = [], []
    for dx, dy in ((0, 0),) + _HALF:
        nk = key + dy * ncols + dx
        hi = np.searchsorted(ks, nk, side="right")
        # own cell: only the points after this one in the sorted order (each pair once)
        lo = pos + 1 if (dx, dy) == (0, 0) else np.searchsorted(ks, nk, side="left")
        cnt = np.maximum(hi - lo, 0)
        total = int(cnt.sum())
        if not total:
            continue
        first = np.cumsum(cnt) - cnt
        a = np.repeat(np.arange(len(q)), cnt)
        b = order[np.repeat(lo, cnt) + np.arange(total) - np.repeat(first, cnt)]
        ii.append(a), jj.append(b)
    if not ii:
        return empty, empty, np.zeros(0)
    a, b = np.concatenate(ii), np.concatenate(jj)
    d = np.hypot(q[a, 0] - q[b, 0], q[a, 1] - q[b, 1])
    near = d <= r
    a, b, d = keep[a[near]], keep[b[near]], d[near]
    return np.minimum(a, b), np.maximum(a, b), d


def nearest_within(points: np.ndarray, k: int, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Each point's ``k`` nearest other points among those at most ``r`` away.

    Parameters
    ----------
    points : (N, 2) float
    k : int
        Neighbours per point.
    r : float
        Largest distance.

    Returns
    -------
    dist : (N, min(k, N - 1)) float
        Distances, nearest first (ties: lower index first); inf where a point has fewer
        neighbours within ``r``.
    nb : (N, min(k, N - 1)) int
        Their indices; -1 where missing.
    """
    p = np.asarray(points, float).reshape(-1, 2)
    n = len(p)
    kk = max(min(int(k), n - 1), 0)
    dist = np.full((n, kk), np.inf)
    nb = np.full((n, kk), -1, np.intp)
    if kk == 0:
        return dist, nb
    i, j, d = pairs_within(p, r)
    src, dst, dd = np.r_[i, j], np.r_[j, i], np.r_[d, d]
    o = np.lexsort((dst, dd, src))  # by point, then distance, then neighbour index
    src, dst, dd = src[o], dst[o], dd[o]
    start = np.searchsorted(src, np.arange(n))
    rank = np.arange(len(src)) - start[src]
    sel = rank < kk
    dist[src[sel], rank[sel]] = dd[sel]
    nb[src[sel], rank[sel]] = dst[sel]
    return dist, nb
