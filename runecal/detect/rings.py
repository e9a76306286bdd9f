"""Stage 3: ring search with a known camera (Bergamasco et al. 2016, section 2.1).

Every dot's conic is moved to undistorted normalized coordinates (principal point at the
origin, divided by the focal length: the paper's eq. (1)); its two feasible plane orientations
come from the eigen-decomposition of that cone (eq. (2)). Pairs of nearby dots with compatible
plane normals and equal rectified radii span two ring hypotheses each (ring radius
``kappa^-1 = 17.8`` rectified dot radii, through both centres); a slot grid of 43 sectors by L
layers is generated on the image from each hypothesis, refined by a homography fitted to the dots
it reads, and handed to a verifier (stage 5, :mod:`runecal.detect.tags`).

Speed comes from pruning before any reading: a pair is only tried if its two dots are image
neighbours, have compatible normals and rectified radii, are at most a ring diameter apart on the
rectified plane, and subtend a multiple of the sector angle ``2 pi / 43`` on the hypothesised
ring. Dots taken by an accepted tag are never used again, and a reading is only verified once
(readings are hashed by the set of dots they contain).

Frames: ``tag-reference`` coordinates are those of an (unknown) tag scaled so that its outer
ring has radius 1, with the board's handedness (x right, y down the print), centre at the origin
and observed sector position ``j`` at angle ``2 pi j / 43`` counter-clockwise on the print:
``t = r_l (cos theta_j, -sin theta_j)``.

Symbols: ``N`` dots, ``P`` candidate pairs, ``L`` layers (1 or 3), ``S = 43`` sectors.

References
----------
.. [1] F. Bergamasco, A. Albarelli, L. Cosmo, E. Rodola, A. Torsello, "An Accurate and Robust
   Artificial Marker based on Cyclic Codes", IEEE PAMI 38(12), 2016.
.. [2] Q. Chen, H. Wu, T. Wada, "Camera calibration with two arbitrary coplanar circles",
   ECCV 2004 (the cone/plane decomposition behind eq. (2), the paper's [27]).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from ..targets.model import FAMILIES, RING_TO_DOT

__all__ = [
    "RingParams",
    "DotPlanes",
    "DotIndex",
    "RingCandidate",
    "layer_radii",
    "normalized_conics",
    "plane_normals",
    "dot_planes",
    "rotation_with_axis",
    "rectify_conics",
    "fit_homography",
    "find_rings",
]

#: Sectors per tag (both families).
SECTORS = 43


@dataclass(frozen=True)
class RingParams:
    """Parameters of the ring search (stage 3).

    Attributes
    ----------
    neighbours : int, default 10
        Partners per dot considered for a pair (its nearest image neighbours). Raise it for
        heavily occluded or very sparse tags; lower it for speed in dense clutter.
    normal_tol_deg : float, default 14, degrees
        Largest angle between the plane normals of the two dots of a pair (paper: "inner
        product of the relative plane normals above a threshold"). Raise it when the focal
        length is only guessed or the dots are tiny (< 4 px radius).
    radius_ratio : float, default 1.3
        Largest ratio of the two rectified dot radii of a pair (dots of one ring have equal
        rectified radii). Raise it for blurry or tiny dots.
    sector_tol : float, default 0.3, sectors
        Largest distance of the pair's angular separation on the hypothesised ring from a whole
        number of sectors (``2 pi / 43``). Raise it with the normal tolerance.
    read_tol : float, default 0.9, dot radii
        First reading: a dot is taken for a slot if its centre is within this many expected dot
        radii (slots of one layer are 2.6 dot radii apart). Lower it for dense clutter.
    refine_tol : float, default 0.5, dot radii
        Readings after the homography refinement.
    size_tol : float, default 0.35
        Largest relative difference between a dot's rectified radius and the slot's expected
        dot radius. Raise it for strongly blurred dots.
    min_dots : int, default 8
        Fewest dots a reading needs before it is verified.
    max_hypotheses : int, default 4000
        Budget of slot-grid readings per family and image (guards against pathological
        clutter; each costs ~0.1 ms).
    kappa_inv : float, default 17.8
        Ring radius / dot radius of the printed tags (the paper's 1 / kappa). Change it only for
        tags made by another generator.
    max_failures : int, default 0 (off)
        When > 0, a pair is skipped once both its dots were read into this many rings that
        failed verification. This bounds the cost of tags that cannot be read (too small, too
        tilted, a guessed focal length under strong distortion) to a few readings each, at some
        loss of recall: on 30 strong-lens views of an A4 board, 2 cut the detection time 1.5x
        with the true camera (164 -> 160 tags) and 3.3x without one (148 -> 126 tags).
        ``runecal calibrate`` uses 2 for its first, camera-less pass.
    """

    neighbours: int = 10
    normal_tol_deg: float = 14.0
    radius_ratio: float = 1.3
    sector_tol: float = 0.3
    read_tol: float = 0.9
    refine_tol: float = 0.5
    size_tol: float = 0.35
    min_dots: int = 8
    max_hypotheses: int = 4000
    kappa_inv: float = RING_TO_DOT
    max_failures: int = 0

    def __post_init__(self) -> None:
        if self.neighbours < 1:
            raise ValueError(f"neighbours must be >= 1, got {self.neighbours}")
        if not 0 < self.normal_tol_deg < 90:
            raise ValueError(f"normal_tol_deg must be in (0, 90), got {self.normal_tol_deg}")
        if self.radius_ratio < 1:
            raise ValueError(f"radius_ratio must be >= 1, got {self.radius_ratio}")
        if not 0 < self.sector_tol <= 0.5:
            raise ValueError(f"sector_tol must be in (0, 0.5], got {self.sector_tol}")
        if self.read_tol <= 0 or self.refine_tol <= 0 or self.size_tol <= 0:
            raise ValueError("read_tol, refine_tol and size_tol must be positive")
        if self.min_dots < 4:
            raise ValueError(f"min_dots must be >= 4, got {self.min_dots}")
        if self.kappa_inv <= 1:
            raise ValueError(f"kappa_inv must be > 1, got {self.kappa_inv}")
        if self.max_failures < 0:
            raise ValueError(f"max_failures must be >= 0, got {self.max_failures}")


def layer_radii(family: str) -> np.ndarray:
    """Ring radii of a family's layers, as fractions of the outer ring radius ``R``.

    Returns
    -------
    (L,) float
        ``(4 + l) / 6`` for RUNE-129 (``l = 0`` innermost), ``[1]`` for RUNE-43.
    """
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {sorted(FAMILIES)}, got {family!r}")
    n_layers = FAMILIES[family][0]
    if n_layers == 1:
        return np.ones(1)
    return (4.0 + np.arange(n_layers)) / (3.0 + n_layers)


# ------------------------------------------------------------------------------------------
# Per-dot geometry
# ------------------------------------------------------------------------------------------

def _conic_center_shape(C: np.ndarray):
    """Centre (N, 2) and shape matrix S (N, 2, 2) with ``(q - q0)^T S (q - q0) = 1``."""
    A = C[:, :2, :2]
    b = C[:, :2, 2]
    with np.errstate(all="ignore"):
        q0 = -np.linalg.solve(A, b[..., None])[..., 0]
        k = np.einsum("ni,ni->n", b, -q0) - C[:, 2, 2]  # b^T A^-1 b - c
        S = A / k[:, None, None]
    return q0, S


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
    q0, S = _conic_center_shape(C)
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


def plane_normals(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two feasible plane orientations of each circle's cone (eq. (2)).

    With the cone ``X^T Q X = 0`` scaled to eigenvalues ``l1 >= l2 > 0 > l3`` and eigenvectors
    ``v1, v2, v3``, the supporting plane's normal is ``h v1 +/- g v3`` with
    ``h = sqrt((l1 - l2)/(l1 - l3))``, ``g = sqrt((l2 - l3)/(l1 - l3))`` (eq. (2), third column of
    ``R_Q``; the two back-facing solutions are dropped).

    Parameters
    ----------
    Q : (N, 3, 3) float
        Conics in undistorted normalized coordinates.

    Returns
    -------
    m : (N, 2, 3) float
        Unit normals, camera frame, oriented as the board's ``z`` axis (into the print, away
        from the camera: ``m_z > 0``).
    ok : (N,) bool
        False where the conic is not a real ellipse (signature not ``(+, +, -)``).
    """
    Q = np.asarray(Q, float)
    fn = _normals_lib()
    if fn is not None and Q.ndim == 3 and Q.shape[1:] == (3, 3):
        # the same per conic, compiled (3x3 Jacobi eigen-decomposition instead of LAPACK's;
        # tests/detect/test_rings.py compares them); the two normals may come in either order
        Qc = np.ascontiguousarray(Q)
        m = np.empty((len(Q), 2, 3))
        ok = np.empty(len(Q), np.bool_)
        fn(len(Q), Qc.ctypes.data, m.ctypes.data, ok.ctypes.data)
        return m, ok
    return _plane_normals_numpy(Q)


def _normals_lib():
    from ..kernels import symbol

    vp = ctypes.c_void_p
    return symbol("runecal.detect._chordink", "runecal_plane_normals", [ctypes.c_int64, vp, vp, vp])


def _plane_normals_numpy(Q: np.ndarray):
    """numpy implementation of :func:`plane_normals` (the reference)."""
    fin = np.all(np.isfinite(Q), axis=(1, 2))
    if not fin.all():  # LAPACK raises on NaN: those conics are no ellipses (ok False)
        Q = np.where(fin[:, None, None], Q, np.eye(3))
    with np.errstate(all="ignore"):
        lam, V = np.linalg.eigh(Q)  # ascending
    # make the signature (+, +, -): flip when two eigenvalues are negative
    flip = (lam[:, 1] < 0)
    lam = np.where(flip[:, None], -lam[:, ::-1], lam)
    V = np.where(flip[:, None, None], V[:, :, ::-1], V)
    # now lam ascending: l3 = lam[:,0] < 0 < l2 = lam[:,1] <= l1 = lam[:,2]
    l3, l2, l1 = lam[:, 0], lam[:, 1], lam[:, 2]
    ok = (l3 < 0) & (l2 > 0) & np.isfinite(l1) & fin
    den = np.where(ok, l1 - l3, 1.0)
    h = np.sqrt(np.clip((l1 - l2) / den, 0, 1))
    g = np.sqrt(np.clip((l2 - l3) / den, 0, 1))
    v1 = V[:, :, 2]
    v3 = V[:, :, 0]
    m = np.stack([h[:, None] * v1 + g[:, None] * v3, -h[:, None] * v1 + g[:, None] * v3], axis=1)
    m *= np.where(m[..., 2:3] < 0, -1.0, 1.0)
    with np.errstate(all="ignore"):
        m /= np.linalg.norm(m, axis=-1, keepdims=True)
    ok &= np.all(np.isfinite(m), axis=(1, 2))
    return m, ok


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
    _, S = _conic_center_shape(Q)
    with np.errstate(all="ignore"):
        size = np.linalg.det(S) ** -0.25
    ok = ok & np.all(np.isfinite(x0), axis=1) & np.isfinite(size) & (size > 0)
    return DotPlanes(Q=Q, x0=x0, normals=m, size=np.where(ok, size, np.nan), ok=ok)


def rotation_with_axis(m: np.ndarray) -> np.ndarray:
    """Rotations ``R`` (P, 3, 3) whose third column is the unit vector ``m`` (P, 3).

    The first column is the camera ``x`` axis made orthogonal to ``m`` (the free in-plane angle
    ``alpha`` of eq. (2) fixed this way), so ``R^T`` maps camera rays to a rectified plane with
    the board's handedness.
    """
    m = np.asarray(m, float)
    ex = np.zeros_like(m)
    ex[:, 0] = 1.0
    u1 = ex - m[:, 0:1] * m
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    u2 = np.cross(m, u1)
    return np.stack([u1, u2, m], axis=-1)


def rectify_conics(Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres and radii of conics on the rectified plane ``z' = 1`` of rotations ``R``.

    Parameters
    ----------
    Q : (P, 3, 3) float
        Normalized conics.
    R : (P, 3, 3) float
        Rotations camera <- rectified (``X = R X'``).

    Returns
    -------
    c : (P, 2) float
        Rectified centres (units of the plane's distance along its normal).
    r : (P,) float
        Rectified radii (geometric mean of the semi-axes).
    """
    Qr = np.swapaxes(R, 1, 2) @ Q @ R  # R^T Q R
    c, S = _conic_center_shape(Qr)
    with np.errstate(all="ignore"):
        r = np.linalg.det(S) ** -0.25
    return c, r


# ------------------------------------------------------------------------------------------
# Homographies
# ------------------------------------------------------------------------------------------

def fit_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """Least-squares homography ``dst ~ H src`` over all points (OpenCV's normalized DLT + LM).

    Parameters
    ----------
    src, dst : (M, 2) float, M >= 4

    Returns
    -------
    H : (3, 3) float with ``H[2, 2] = 1``, or None when degenerate.
    """
    import cv2

    src = np.ascontiguousarray(src, np.float64).reshape(-1, 2)
    dst = np.ascontiguousarray(dst, np.float64).reshape(-1, 2)
    if len(src) < 4 or not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        return None
    try:
        H, _ = cv2.findHomography(src, dst, 0)
    except cv2.error:
        return None
    if H is None or not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-300:
        return None
    return H / H[2, 2]


def apply_h(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply a homography (3, 3) to points (M, 2)."""
    ph = p @ H[:, :2].T + H[:, 2]
    with np.errstate(all="ignore"):
        return ph[:, :2] / ph[:, 2:3]


class _DotIdx(ctypes.Structure):
    """Layout of ``DotIdx`` in ``_chordink.c``."""

    _fields_ = [("n", ctypes.c_int64), ("ng", ctypes.c_int64), ("nx", ctypes.c_int64),
                ("ny", ctypes.c_int64), ("gx", ctypes.c_double), ("gy", ctypes.c_double),
                ("h", ctypes.c_double), ("x0", ctypes.c_void_p), ("size", ctypes.c_void_p),
                ("pts", ctypes.c_void_p), ("good", ctypes.c_void_p), ("order", ctypes.c_void_p),
                ("start", ctypes.c_void_p)]


def _match_lib():
    from ..kernels import symbol

    i64, vp, f64 = ctypes.c_int64, ctypes.c_void_p, ctypes.c_double
    ix = ctypes.POINTER(_DotIdx)
    nn = symbol("runecal.detect._chordink", "runecal_grid_nn", [ix, i64, vp, vp])
    ms = symbol("runecal.detect._chordink", "runecal_match_slots",
                [ix, i64, vp, vp, vp, vp, vp, f64, f64, vp, vp, vp], restype=ctypes.c_int64)
    knn = symbol("runecal.detect._chordink", "runecal_grid_knn", [ix, i64, vp, i64, vp, vp])
    return (nn, ms, knn) if nn is not None and ms is not None and knn is not None else None


class DotIndex:
    """Nearest-dot queries over the usable dots ``planes.x0[good]`` (the tree of
    :func:`match_slots`).

    With the compiled kernels (``_chordink.c``) a uniform grid of about one dot per cell, whose
    queries visit rings of cells until no closer cell is left, and :func:`match_slots` runs
    compiled as a whole; otherwise a ``scipy.spatial.cKDTree`` and numpy. Both find the nearest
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


# ------------------------------------------------------------------------------------------
# Candidates
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RingCandidate:
    """One slot-grid reading of a hypothesised tag (output of stage 3, input of stage 5).

    Attributes
    ----------
    family : str
    slot_dot : (L, 43) int
        Dot index read in each slot (layer, observed sector position), -1 if none.
    slot_state : (L, 43) int8
        1 dot present, 0 slot empty, -1 slot unreadable (outside the image: an erasure).
    H : (3, 3) float
        Homography tag-reference coordinates -> undistorted normalized image coordinates.
    pair : (int, int)
        The two dots that spawned the hypothesis.
    """

    family: str
    slot_dot: np.ndarray
    slot_state: np.ndarray
    H: np.ndarray
    pair: tuple[int, int]

    @property
    def members(self) -> frozenset:
        """The set of dot indices read (the hash that keeps a ring from being decoded twice)."""
        return frozenset(int(i) for i in self.slot_dot.ravel() if i >= 0)

    @property
    def n_dots(self) -> int:
        return int((self.slot_dot >= 0).sum())


def slot_coordinates(family: str) -> np.ndarray:
    """Slot centres in tag-reference coordinates.

    Returns
    -------
    t : (L, 43, 2) float
        ``t[l, j] = r_l (cos theta_j, -sin theta_j)``, ``theta_j = 2 pi j / 43``, with ``r_l``
        from :func:`layer_radii`.
    """
    r = layer_radii(family)
    th = 2 * np.pi * np.arange(SECTORS) / SECTORS
    return r[:, None, None] * np.stack([np.cos(th), -np.sin(th)], axis=-1)[None]


class _Reader:
    """Reads slot grids against the detected dots (one per image and family)."""

    def __init__(self, planes: DotPlanes, family: str, params: RingParams, in_image: Callable):
        self.planes = planes
        self.family = family
        self.params = params
        self.in_image = in_image
        self.t = slot_coordinates(family)  # (L, 43, 2)
        self.L = self.t.shape[0]
        self.t_flat = self.t.reshape(-1, 2)
        self.dot_r = (layer_radii(family) / params.kappa_inv)  # (L,) tag-reference dot radii
        self.dot_r_flat = np.repeat(self.dot_r, SECTORS)
        self.tree = planes.index()
        self.good = self.tree.good if self.tree is not None else np.zeros(0, np.int64)

    def read(self, H: np.ndarray, tol: float, used: np.ndarray, light: bool = False,
             border: bool = True):
        """Read all slots of the grid ``H``; returns (slot_dot (L,43), slot_state (L,43)).

        ``light``: a quick first look (no image-border and dot-size checks; states unset).
        ``border``: test which slots lie inside the image (state -1 outside); off for the
        intermediate readings of :meth:`refine`, whose states are not used.
        """
        nslot = len(self.t_flat)
        slot_dot = np.full(nslot, -1)
        state = np.zeros(nslot, np.int8)
        x = apply_h(H, self.t_flat)
        finite = np.all(np.isfinite(x), axis=1)
        inside = np.zeros(nslot, bool)
        if light or not border:
            inside = finite
        elif finite.any():
            inside[finite] = self.in_image(x[finite], H, self.t_flat[finite], self.dot_r_flat[finite])
        state[~inside] = -1
        if self.tree is None or not inside.any():
            return slot_dot.reshape(self.L, SECTORS), state.reshape(self.L, SECTORS)
        idx_in = np.flatnonzero(inside)
        win, dots, _ = match_slots(self.planes, self.tree, self.good, used, H, x[idx_in], self.t_flat[idx_in],
                                   self.dot_r_flat[idx_in], tol, None if light else self.params.size_tol)
        slot_dot[idx_in[win]] = dots
        state[idx_in[win]] = 1
        return slot_dot.reshape(self.L, SECTORS), state.reshape(self.L, SECTORS)

    def read_light_many(self, Hs: np.ndarray, tol: float, used: np.ndarray):
        """Quick first look at several grids at once (no border or size checks).

        Parameters
        ----------
        Hs : (h, 3, 3) float
            Grids (tag-reference -> normalized).

        Returns
        -------
        counts : (h,) int
            Slots answered by an unused dot within ``tol`` slot dot radii.
        slot_dot : (h, L, 43) int
            The dot read in each slot, -1 if none. With ``tol`` below half the slot spacing
            (1.3 dot radii) no dot can answer two slots, so no de-duplication is needed.
        """
        nh = len(Hs)
        nslot = len(self.t_flat)
        slot_dot = np.full((nh, nslot), -1)
        if self.tree is None or nh == 0:
            return np.zeros(nh, int), slot_dot.reshape(nh, self.L, SECTORS)
        th = np.concatenate([self.t_flat, np.ones((nslot, 1))], 1)  # (S, 3)
        xh = th @ np.swapaxes(Hs, 1, 2)  # (h, S, 3)
        with np.errstate(all="ignore"):
            x = xh[..., :2] / xh[..., 2:3]
        fin = np.all(np.isfinite(x), axis=-1)
        x = np.where(fin[..., None], x, 1e9)
        _, nn = self.tree.query(x.reshape(-1, 2), k=1)
        nn = np.minimum(nn, len(self.good) - 1).reshape(nh, nslot)
        cand = self.good[nn]
        with np.errstate(all="ignore"):
            Hi = np.linalg.inv(Hs)
            ch = np.concatenate([self.planes.x0[cand], np.ones((nh, nslot, 1))], -1) \
                @ np.swapaxes(Hi, 1, 2)
            tc = ch[..., :2] / ch[..., 2:3]
            d = np.linalg.norm(tc - self.t_flat[None], axis=-1) / self.dot_r_flat[None]
            hit = fin & (d < tol) & ~used[cand]
        slot_dot[hit] = cand[hit]
        return hit.sum(1), slot_dot.reshape(nh, self.L, SECTORS)

    def refine(self, H: np.ndarray, slot_dot: np.ndarray, used: np.ndarray, iterations: int = 2):
        """Refit ``H`` to the dots of a first reading and reread with ``refine_tol``, until the
        reading no longer changes (at most ``iterations`` times).

        Returns ``(H, slot_dot, slot_state)`` or None when too few dots support the grid.
        """
        p = self.params
        state = None
        for it in range(iterations):
            m = slot_dot.ravel() >= 0
            if m.sum() < max(6, p.min_dots // 2):
                return None
            H2 = fit_homography(self.t_flat[m], self.planes.x0[slot_dot.ravel()[m]])
            if H2 is None:
                return None
            H = H2
            prev = slot_dot
            slot_dot, state = self.read(H, p.refine_tol, used)
            if np.array_equal(slot_dot, prev):  # converged: a refit would give the same H
                break
        if state is None or (slot_dot >= 0).sum() < p.min_dots:
            return None
        return H, slot_dot, state


class _CandidatePairs:
    """Pairs of dots that may lie on one ring, best first, with their averaged rotations.

    The cheap tests (image neighbours, size ratio, compatible plane normals) run on every pair
    at construction and fix the order (best first: close pairs, adjacent slots, in units of dot
    size); the rectification of the two conics and the chord tests run lazily, in chunks, as
    :meth:`__iter__` reaches them. The search usually stops after a few pairs (one decoded tag
    of a board guides the rest), so most pairs are never rectified. The pairs yielded, and
    their order, are those of rectifying every pair first.

    Iterating yields ``(k, w, R (3, 3), c (2, 2), r (2,))``: the two dots, the averaged rotation
    (rectified -> camera), the rectified centres and radii of the two dots.
    """

    _CHUNK = 16

    def __init__(self, planes: DotPlanes, params: RingParams, used: np.ndarray):
        self.planes, self.params = planes, params
        self.n_tested = 0  # pairs rectified so far
        self.gi = self.gj = np.zeros(0, int)
        good = np.flatnonzero(planes.ok & ~used)
        if len(good) < 2:
            return
        x = planes.x0[good]
        sz = planes.size[good]
        k = min(params.neighbours + 1, len(good))
        # scale-free neighbourhood: the nearest neighbours in the image
        index = planes.index() if not used.any() else DotIndex(planes, good)
        dist, nn = index.query_k(x, k)
        i = np.repeat(np.arange(len(good)), k - 1)
        j = nn[:, 1:].ravel()
        dd = dist[:, 1:].ravel()
        keep = np.isfinite(dd) & (j < len(good)) & (i < j)
        # dots of one ring are at most a ring diameter apart (loose in the image: 2.5 x)
        keep &= dd < 2.5 * params.kappa_inv * np.maximum(sz[i], sz[np.minimum(j, len(good) - 1)])
        i, j, dd = i[keep], j[keep], dd[keep]
        # dedupe symmetric pairs found from both ends
        key = i * len(good) + j
        key, first = np.unique(key, return_index=True)
        i, j, dd = i[first], j[first], dd[first]
        if not len(i):
            return
        ratio = sz[i] / sz[j]
        keep = (ratio < 1.6) & (ratio > 1 / 1.6)
        i, j, dd = i[keep], j[keep], dd[keep]
        gi, gj = good[i], good[j]
        # compatible normals: best of the 2 x 2 combinations (paper: inner product threshold)
        ni, nj = planes.normals[gi], planes.normals[gj]
        dots = np.empty((len(gi), 4))
        for a in range(2):  # the four inner products m_i,a . m_j,b, column by column (no einsum)
            for b in range(2):
                dots[:, 2 * a + b] = (ni[:, a, 0] * nj[:, b, 0] + ni[:, a, 1] * nj[:, b, 1]
                                      + ni[:, a, 2] * nj[:, b, 2])
        best = np.argmax(dots, axis=1)
        keep = dots[np.arange(len(best)), best] > math.cos(math.radians(params.normal_tol_deg))
        i, j, gi, gj, dd, best = i[keep], j[keep], gi[keep], gj[keep], dd[keep], best[keep]
        # best first: close pairs (adjacent slots) in units of dot size
        order = np.argsort(dd / np.sqrt(sz[i] * sz[j]), kind="stable")
        self.gi, self.gj, self.best = gi[order], gj[order], best[order]

    def __len__(self) -> int:
        """Pairs that passed the cheap tests (an upper bound of those yielded)."""
        return len(self.gi)

    def _chunk(self, lo: int, hi: int):
        planes, params = self.planes, self.params
        gi, gj, best = self.gi[lo:hi], self.gj[lo:hi], self.best[lo:hi]
        self.n_tested += len(gi)
        a, b = best // 2, best % 2
        m = planes.normals[gi, a] + planes.normals[gj, b]  # rotation average (axis mean)
        m /= np.linalg.norm(m, axis=1, keepdims=True)
        R = rotation_with_axis(m)
        P = len(gi)
        c, r = rectify_conics(np.concatenate([planes.Q[gi], planes.Q[gj]]), np.concatenate([R, R]))
        c = np.stack([c[:P], c[P:]], axis=1)
        r = np.stack([r[:P], r[P:]], axis=1)
        with np.errstate(all="ignore"):
            rr = r[:, 0] / r[:, 1]
            chord = np.linalg.norm(c[:, 0] - c[:, 1], axis=1)
            rho = params.kappa_inv * r.mean(1)
            # angle subtended by the chord on the ring: a whole number of sectors
            n_sec = 2 * np.arcsin(np.clip(chord / (2 * rho), 0, 1)) * SECTORS / (2 * np.pi)
        keep = (np.isfinite(rr) & (rr < params.radius_ratio) & (rr > 1 / params.radius_ratio)
                & (chord < 2 * rho) & (n_sec > 0.5)
                & (np.abs(n_sec - np.round(n_sec)) < params.sector_tol))
        return [(int(gi[q]), int(gj[q]), R[q], c[q], r[q]) for q in np.flatnonzero(keep)]

    def __iter__(self):
        lo, step = 0, self._CHUNK
        while lo < len(self.gi):
            hi = min(lo + step, len(self.gi))
            yield from self._chunk(lo, hi)
            lo, step = hi, 2 * step  # a long search: larger chunks


def _hypotheses(R: np.ndarray, c: np.ndarray, r: np.ndarray, family: str, kappa_inv: float):
    """The ring hypotheses of one pair as initial grids ``H`` (tag-reference -> normalized).

    Two centres (either side of the chord, paper Fig. 3b) times one hypothesis per layer the
    pair's ring may be (RUNE-129: 3), the pair's first dot at observed position 0.

    Returns
    -------
    (2 L, 3, 3) float
    """
    rho = kappa_inv * r.mean()
    mid = c.mean(0)
    chord = c[1] - c[0]
    L = np.linalg.norm(chord)
    perp = np.array([-chord[1], chord[0]]) / L
    off = math.sqrt(max(rho * rho - L * L / 4, 0.0))
    radii = layer_radii(family)
    centres = np.stack([mid + off * perp, mid - off * perp])  # (2, 2)
    v = c[0] - centres
    th = np.arctan2(-v[:, 1], v[:, 0])  # CCW as seen on the print (y down)
    ct, st = np.cos(th)[:, None], np.sin(th)[:, None]
    sc = rho / radii[None, :]  # (1, L): rectified outer radius when the pair is on layer l
    A = np.zeros((2, len(radii), 3, 3))
    A[..., 0, 0] = sc * ct
    A[..., 0, 1] = sc * st
    A[..., 1, 0] = -sc * st
    A[..., 1, 1] = sc * ct
    A[..., 0, 2] = centres[:, None, 0]
    A[..., 1, 2] = centres[:, None, 1]
    A[..., 2, 2] = 1.0
    return R @ A.reshape(-1, 3, 3)


def find_rings(planes: DotPlanes, families: Iterable[str], verify: Callable, in_image: Callable,
               params: RingParams = RingParams(), used: np.ndarray | None = None,
               stats: dict | None = None, max_tags: dict | None = None,
               complete: Callable | None = None) -> list:
    """Search rings and hand each new reading to ``verify`` (stages 3 -> 5).

    Parameters
    ----------
    planes : DotPlanes
        From :func:`dot_planes`.
    families : iterable of str
        Families to look for.
    verify : callable ``(RingCandidate) -> result or None``
        Stage 5. A truthy result must have ``dot_index_image`` ((D,) int): the dots it takes,
        which no later hypothesis may use.
    in_image : callable ``(x (M,2), H, t (M,2), dot_r (M,)) -> (M,) bool``
        Whether a slot (normalized image position ``x``) can be read: False outside the image.
    params : RingParams
    used : (N,) bool, optional
        Dots already taken (updated in place).
    stats : dict, optional
        Filled with counters ``pairs`` (pairs rectified), ``readings``, ``verified``.
    max_tags : dict str -> int, optional
        Most tags of each family that can be present (the target's count): the search of a
        family stops once that many are accepted. It also stops when fewer than
        ``params.min_dots`` unused dots are left.
    complete : callable ``(list of results) -> list of results``, optional
        Called after every accepted result with all results so far; returns further results
        found without a search (e.g. the other tags of a board where the layout predicts them,
        ``TagVerifier.complete``). They count towards ``max_tags`` (by their ``family``) and
        take their dots like any result.

    Returns
    -------
    list
        The accepted results of ``verify``, in the order found.
    """
    n = len(planes)
    used = np.zeros(n, bool) if used is None else used
    results = []
    st = {"pairs": 0, "readings": 0, "verified": 0, "skipped_pairs": 0}
    # how many failed verifications each dot took part in (see RingParams.max_failures)
    failed = np.zeros(n, np.int32)
    max_fail = int(params.max_failures)
    found = {}  # family -> accepted results

    def accept(res):
        nonlocal n_free_all
        results.append(res)
        took = np.asarray(res.dot_index_image, int)
        n_free_all -= int((planes.ok[took] & ~used[took]).sum())
        used[took] = True
        found[res.family] = found.get(res.family, 0) + 1

    n_free_all = int((planes.ok & ~used).sum())
    for family in families:
        reader = _Reader(planes, family, params, in_image)
        pairs = _CandidatePairs(planes, params, used)
        seen: set = set()
        budget = params.max_hypotheses
        want = None if max_tags is None else max_tags.get(family)
        for k, w, R_p, c_p, r_p in pairs:
            # stop once every tag of the family is found or too few dots are left for one
            if budget <= 0 or n_free_all < params.min_dots or (want is not None and found.get(family, 0) >= want):
                break
            if used[k] or used[w]:
                continue
            if max_fail and failed[k] >= max_fail and failed[w] >= max_fail:
                st["skipped_pairs"] += 1
                continue
            # first reading of every hypothesis of the pair at once; refine the best ones
            Hs = _hypotheses(R_p, c_p, r_p, family, params.kappa_inv)
            budget -= len(Hs)
            st["readings"] += len(Hs)
            counts, sds = reader.read_light_many(Hs, params.read_tol, used)
            top = counts.max()
            for h in np.argsort(-counts, kind="stable"):
                if counts[h] < max(params.min_dots // 2, 0.5 * top) or used[k] or used[w]:
                    break
                got = reader.refine(Hs[h], sds[h], used)
                if got is None:
                    continue
                H, slot_dot, state = got
                cand = RingCandidate(family=family, slot_dot=slot_dot, slot_state=state, H=H,
                                     pair=(int(k), int(w)))
                key = cand.members
                if key in seen:
                    continue
                seen.add(key)
                st["verified"] += 1
                res = verify(cand)
                if res:
                    accept(res)
                    if complete is not None:
                        for more in complete(list(results)):
                            accept(more)
                    break
                failed[list(key)] += 1
        st["pairs"] += pairs.n_tested
    if stats is not None:
        stats.update(st)
    return results
