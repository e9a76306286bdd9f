"""Detector stage ``planes``: every dot's cone and its two feasible planes, for one camera
(Bergamasco et al. 2016, section 2.1, eqs. (1)-(2)).

Every dot's conic is moved to undistorted normalized coordinates (principal point at the
origin, divided by the focal length: the paper's eq. (1)); its two feasible plane orientations
come from the eigen-decomposition of that cone (eq. (2), :func:`runecal.detect.conics.plane_normals`).
The result, :class:`DotPlanes`, is what the stages ``rings``, ``decode_verify`` and ``board``
read; its :meth:`DotPlanes.index` (a :class:`DotIndex`, built once) answers their nearest-dot
queries, and :func:`match_slots` associates predicted slots with dots for all three.

Symbols: ``N`` dots, ``M`` predicted slots.

References
----------
.. [1] F. Bergamasco, A. Albarelli, L. Cosmo, E. Rodola, A. Torsello, "An Accurate and Robust
   Artificial Marker based on Cyclic Codes", IEEE PAMI 38(12), 2016.
.. [2] Q. Chen, H. Wu, T. Wada, "Camera calibration with two arbitrary coplanar circles",
   ECCV 2004 (the cone/plane decomposition behind eq. (2), the paper's [27]).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from .conics import conic_center_shape, plane_normals

__all__ = ["DotPlanes", "DotIndex", "dot_planes", "normalized_conics", "match_slots"]


def normalized_conics(conic_px: np.ndarray, camera) -> tuple[np.ndarray, np.ndarray]:
    """Dot conics in undistorted normalized coordinates (eq. (1) with ``f`` divided out).

    Without distortion this is exact (``Q = K^T C K``); with distortion the ellipse is mapped
    by the undistortion's Jacobian at its centre (first order: the dot is small).

    Parameters
    ----------
    conic_px : (N, 3, 3) float
        Pixel conics ``q_h^T C q_h = 0`` (distorted image).
    camera : runecal.camera.Camera

    Returns
    -------
    Q : (N, 3, 3) float
        Conics in undistorted normalized coordinates, scaled so that ``Q[2, 2] < 0`` inside
        ``(x - x0)^T S (x - x0) = 1`` form (``S`` positive definite).
    x0 : (N, 2) float
        Undistorted normalized images of the ellipse centres; NaN where undefined.
    """
    C = np.asarray(conic_px, float).reshape(-1, 3, 3)
    q0, S = conic_center_shape(C)
    if not np.any(camera.dist):
        Kinv = np.linalg.inv(camera.K)
        x0 = (q0 - camera.K[:2, 2]) @ Kinv[:2, :2].T
        # x = K^-1 q  =>  q - q0 = K2 (x - x0) with K2 the upper-left 2x2 of K
        K2 = camera.K[:2, :2]
        Sn = K2.T @ S @ K2
    else:
        from ..camera import distort_normalized

        x0 = camera.unproject(q0)
        # dq/dx at the centre: K2 (d x_distorted / d x), analytic (the inverse of dx/dq)
        _, Jd = distort_normalized(np.nan_to_num(x0), camera.dist, jacobian=True)
        Ji = np.einsum("ij,njk->nik", camera.K[:2, :2], Jd)
        Sn = np.swapaxes(Ji, 1, 2) @ S @ Ji  # J^-T S J^-1 with J = dx/dq
    Q = np.empty((len(C), 3, 3))
    Q[:, :2, :2] = Sn
    Sx = np.einsum("nij,nj->ni", Sn, x0)
    Q[:, :2, 2] = -Sx
    Q[:, 2, :2] = -Sx
    Q[:, 2, 2] = np.einsum("ni,ni->n", x0, Sx) - 1.0
    return Q, x0


@dataclass(frozen=True)
class DotPlanes:
    """Per-dot geometry in undistorted normalized coordinates (input of the ring search).

    Attributes
    ----------
    Q : (N, 3, 3) float
        Normalized conics.
    x0 : (N, 2) float
        Undistorted normalized ellipse centres.
    normals : (N, 2, 3) float
        The two feasible plane normals (board ``z`` axis in the camera frame, ``z > 0``).
    size : (N,) float
        Geometric-mean semi-axis, normalized units (a scale for neighbourhoods).
    ok : (N,) bool
        Usable dots (real ellipse, finite centre).
    """

    Q: np.ndarray
    x0: np.ndarray
    normals: np.ndarray
    size: np.ndarray
    ok: np.ndarray

    def __len__(self) -> int:
        return len(self.x0)

    def index(self) -> "DotIndex | None":
        """The :class:`DotIndex` of the usable dots (built once, shared by the ring reader and
        the tag verifier); None when no dot is usable."""
        cached = self.__dict__.get("_index", False)
        if cached is False:
            good = np.flatnonzero(self.ok)
            cached = DotIndex(self, good) if len(good) else None
            object.__setattr__(self, "_index", cached)  # a cache, not a field
        return cached


def dot_planes(conic_px: np.ndarray, camera) -> DotPlanes:
    """Precompute :class:`DotPlanes` for pixel conics ``(N, 3, 3)`` seen by ``camera``."""
    Q, x0 = normalized_conics(conic_px, camera)
    m, ok = plane_normals(Q)
    _, S = conic_center_shape(Q)
    with np.errstate(all="ignore"):
        size = np.linalg.det(S) ** -0.25
    ok = ok & np.all(np.isfinite(x0), axis=1) & np.isfinite(size) & (size > 0)
    return DotPlanes(Q=Q, x0=x0, normals=m, size=np.where(ok, size, np.nan), ok=ok)


class _DotIdx(ctypes.Structure):
    """Layout of ``DotIdx`` in ``runecal/_native/_dotindex.c``."""

    _fields_ = [("n", ctypes.c_int64), ("ng", ctypes.c_int64), ("nx", ctypes.c_int64),
                ("ny", ctypes.c_int64), ("gx", ctypes.c_double), ("gy", ctypes.c_double),
                ("h", ctypes.c_double), ("x0", ctypes.c_void_p), ("size", ctypes.c_void_p),
                ("pts", ctypes.c_void_p), ("good", ctypes.c_void_p), ("order", ctypes.c_void_p),
                ("start", ctypes.c_void_p)]


def _match_lib():
    from .._native.loader import DOTINDEX

    i64, vp, f64 = ctypes.c_int64, ctypes.c_void_p, ctypes.c_double
    ix = ctypes.POINTER(_DotIdx)
    nn = DOTINDEX.function("runecal_grid_nn", [ix, i64, vp, vp])
    ms = DOTINDEX.function("runecal_match_slots", [ix, i64, vp, vp, vp, vp, vp, f64, f64, vp, vp, vp],
                           restype=ctypes.c_int64)
    knn = DOTINDEX.function("runecal_grid_knn", [ix, i64, vp, i64, vp, vp])
    return (nn, ms, knn) if nn is not None and ms is not None and knn is not None else None


class DotIndex:
    """Nearest-dot queries over the usable dots ``planes.x0[good]`` (the tree of
    :func:`match_slots`).

    With the compiled kernels (``runecal/_native/_dotindex.c``) a uniform grid of about one dot
    per cell, whose queries visit rings of cells until no closer cell is left, and
    :func:`match_slots` runs compiled as a whole; otherwise a ``scipy.spatial.cKDTree`` and
    numpy. Both find the nearest
    dot (tests/detect/test_rings.py compares them).
    """

    def __init__(self, planes: "DotPlanes", good: np.ndarray):
        self.good = np.ascontiguousarray(good, np.int64)
        self.pts = np.ascontiguousarray(planes.x0[good], float)
        self.lib = _match_lib() if len(good) else None
        if self.lib is None:
            from scipy.spatial import cKDTree

            self.tree = cKDTree(self.pts)
            return
        lo = self.pts.min(0)
        span = np.maximum(self.pts.max(0) - lo, 1e-12)
        h = max(float(np.sqrt(span[0] * span[1] / len(good))), float(span.max()) / 4096, 1e-12)
        nx, ny = (int(v) for v in np.floor(span / h).astype(int) + 1)
        cell = np.minimum(((self.pts[:, 1] - lo[1]) / h).astype(np.int64), ny - 1) * nx \
            + np.minimum(((self.pts[:, 0] - lo[0]) / h).astype(np.int64), nx - 1)
        self.order = np.ascontiguousarray(np.argsort(cell, kind="stable"), np.int64)
        self.start = np.ascontiguousarray(np.searchsorted(cell[self.order], np.arange(nx * ny + 1)),
                                          np.int64)
        self.x0 = np.ascontiguousarray(planes.x0, float)
        self.size = np.ascontiguousarray(planes.size, float)
        self.ix = _DotIdx(len(self.x0), len(self.good), nx, ny, float(lo[0]), float(lo[1]), h,
                          self.x0.ctypes.data, self.size.ctypes.data, self.pts.ctypes.data,
                          self.good.ctypes.data, self.order.ctypes.data, self.start.ctypes.data)

    def query(self, x: np.ndarray, k: int = 1):
        """``(None, nn)``: index into ``good`` of each point's nearest dot (cKDTree's
        ``query`` with the compiled grid, which returns no distances)."""
        if self.lib is None:
            return self.tree.query(x, k=k)
        q = np.ascontiguousarray(x, float)
        out = np.empty(q.shape[:-1], np.int64)
        self.lib[0](ctypes.byref(self.ix), out.size, q.ctypes.data, out.ctypes.data)
        return None, np.maximum(out, 0)

    def query_k(self, x: np.ndarray, k: int):
        """``(dist, nn)`` of the ``k`` nearest dots of each point, nearest first, as cKDTree's
        ``query(x, k)`` (missing neighbours: index ``len(good)``, distance inf)."""
        if self.lib is None or not 1 <= k <= 64:
            from scipy.spatial import cKDTree

            tree = getattr(self, "tree", None) or cKDTree(self.pts)
            dist, nn = tree.query(x, k=k)
            return dist.reshape(len(x), k), nn.reshape(len(x), k)
        q = np.ascontiguousarray(x, float)
        nn = np.empty((len(q), k), np.int64)
        dist = np.empty((len(q), k))
        self.lib[2](ctypes.byref(self.ix), len(q), q.ctypes.data, int(k), nn.ctypes.data, dist.ctypes.data)
        return dist, nn

    def match(self, used, H, x, t_ref, r_ref, tol, size_tol):
        """:func:`match_slots`, compiled."""
        x = np.ascontiguousarray(x, float)
        m = len(x)
        slot, dot, d = np.empty(m, np.int64), np.empty(m, np.int64), np.empty(m)
        cnt = self.lib[1](ctypes.byref(self.ix), m, x.ctypes.data,
                          np.ascontiguousarray(t_ref, float).ctypes.data,
                          np.ascontiguousarray(r_ref, float).ctypes.data,
                          np.ascontiguousarray(used, np.bool_).ctypes.data,
                          np.ascontiguousarray(H, float).ctypes.data, float(tol),
                          -1.0 if size_tol is None else float(size_tol), slot.ctypes.data,
                          dot.ctypes.data, d.ctypes.data)
        if cnt == -1:
            raise MemoryError("runecal_match_slots: out of memory")
        if cnt < 0:  # singular H
            return slot[:0], dot[:0], d[:0]
        return slot[:cnt], dot[:cnt], d[:cnt]


def match_slots(planes: "DotPlanes", tree, good: np.ndarray, used: np.ndarray, H: np.ndarray, x: np.ndarray,
                t_ref: np.ndarray, r_ref: np.ndarray, tol: float, size_tol: float | None):
    """One-to-one association of predicted slots with detected dots (ring reading and tag check).

    Each prediction takes its nearest candidate dot in the image; the dot's centre is mapped back
    through ``H^-1`` to the reference (tag or board) plane, where distance and size are measured
    in dot radii. A dot answers at most one slot: the closest.

    Parameters
    ----------
    planes : DotPlanes
        Its ``x0`` (normalized dot centres) and ``size`` (normalized dot radii).
    tree : DotIndex or scipy.spatial.cKDTree
        Over ``planes.x0[good]`` (a :class:`DotIndex` with the compiled kernels runs this
        function compiled).
    good : (G,) int
        Dot indices the tree holds.
    used : (N,) bool
        Dots already claimed (never matched again).
    H : (3, 3) float
        Reference plane -> normalized image.
    x : (M, 2) float
        Predicted normalized image positions of the slots (finite).
    t_ref : (M, 2) float
        The slots in reference coordinates.
    r_ref : (M,) float
        Their dot radii in reference units.
    tol : float
        Largest distance, in dot radii.
    size_tol : float or None
        Largest relative radius error; None skips the size test.

    Returns
    -------
    slot : (K,) int
        Indices into ``x`` of the matched slots.
    dot : (K,) int
        Their dots.
    d : (K,) float
        Distances in dot radii.
    """
    empty = np.zeros(0, int)
    if isinstance(tree, DotIndex) and tree.lib is not None:
        return tree.match(used, H, x, t_ref, r_ref, tol, size_tol)
    try:
        Hi = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return empty, empty, np.zeros(0)
    _, nn = tree.query(x, k=1)
    cand = good[nn]
    xc = planes.x0[cand]
    wh = xc @ Hi[2, :2] + Hi[2, 2]
    with np.errstate(all="ignore"):
        tc = (xc @ Hi[:2, :2].T + Hi[:2, 2]) / wh[:, None]
        d = np.linalg.norm(tc - t_ref, axis=1) / r_ref
        if size_tol is None:
            size_ok = True
        else:
            # rectified radius: normalized size x sqrt(|det| of the Jacobian of H^-1), which is
            # det(H^-1) / w^3 for a homography (first order over the dot)
            rad = planes.size[cand] * np.sqrt(np.abs(np.linalg.det(Hi) / wh ** 3))
            size_ok = np.abs(rad / r_ref - 1.0) < size_tol
    hit = np.flatnonzero((d < tol) & size_ok & ~used[cand])
    hit = hit[np.argsort(d[hit], kind="stable")]
    _, first = np.unique(cand[hit], return_index=True)
    win = hit[first]
    return win, cand[win], d[win]
