"""Area sampling of printed targets through a distorted camera (the renderer's geometric core).

Every pixel is back-projected through the *exact* inverse of the OpenCV distortion to a ray,
which is intersected with the board plane; a pixel's value is the mean of the scene over its
footprint. Pixels whose footprint an edge (dot outline, square side, sheet border, occluder
border) can reach are split into ``N x N`` sub-cells, each with its own exactly undistorted
ray; each sub-cell's coverage is the box integral of the edge, taken as straight across the
sub-cell (the error is of the order of the sub-cell size squared over the edge's radius of
curvature). Pixels far from every edge take one sample.

Symbols: ``H, W`` image height and width, ``P`` pixels or (pixel, shape) pairs, ``S = N**2``
sub-samples per pixel, ``K`` dots, ``E`` polygon edges. Pixel convention: (0, 0) is the centre
of the top-left pixel; flat pixel index ``v * W + u``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera, R_from_r, distort_normalized

__all__ = ["PixelRays", "pixel_rays", "BoardMap", "board_map", "halfplanes", "Shapes", "coverage",
           "box_edge_coverage", "undistort_from"]

#: Samples evaluated per chunk (bounds memory: about 20 float64 arrays of this length).
_CHUNK = 1 << 18

#: Safety factor on the footprint radius used to decide that no edge can reach a pixel
#: (covers the footprint's departure from a parallelogram under perspective and distortion).
_FOOTPRINT_SAFETY = 1.1


# ------------------------------------------------------------------------------------------
# Exact inverse distortion
# ------------------------------------------------------------------------------------------

def undistort_from(xy_d: np.ndarray, xy0: np.ndarray, dist: np.ndarray, max_iter: int = 12,
                   tol: float = 1e-14):
    """Invert the OpenCV distortion by Newton's method from a good starting point.

    Parameters
    ----------
    xy_d : (..., 2) float
        Distorted normalized coordinates.
    xy0 : (..., 2) float
        Starting guesses (e.g. a neighbour's solution plus a Jacobian step).
    dist : (D,) float
        OpenCV distortion coefficients.

    Returns
    -------
    xy : (..., 2) float
        Undistorted normalized coordinates (NaN where not converged).
    J : (..., 2, 2) float
        ``d distort / d xy`` at ``xy``.
    """
    xy = np.array(xy0, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for it in range(max_iter + 1):
            f, J = distort_normalized(xy, dist, jacobian=True)
            r = f - xy_d
            err = np.max(np.abs(r), axis=-1)
            if it == max_iter or not np.any(err > tol):
                break
            det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
            sx = (J[..., 1, 1] * r[..., 0] - J[..., 0, 1] * r[..., 1]) / det
            sy = (-J[..., 1, 0] * r[..., 0] + J[..., 0, 0] * r[..., 1]) / det
            n = np.maximum(np.hypot(sx, sy), 1e-300)
            damp = np.where(n > 0.25, 0.25 / n, 1.0)
            xy[..., 0] -= sx * damp
            xy[..., 1] -= sy * damp
        bad = ~(err < 1e-11)
    xy[bad] = np.nan
    return xy, J


# ------------------------------------------------------------------------------------------
# Per-camera rays at pixel centres (cached: a session renders many views with one camera)
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PixelRays:
    """Rays through every pixel centre of a camera.

    Attributes
    ----------
    m : (H*W, 2) float
        Undistorted normalized coordinates ``(X/Z, Y/Z)`` of the ray through pixel centre
        ``(u, v) = (i % W, i // W)``; NaN where the distortion cannot be inverted.
    Jm : (H*W, 2, 2) float
        ``d m / d q``, q in pixels.
    K2inv : (2, 2) float
        Inverse of the upper-left 2x2 of K (normalized per pixel, before distortion).
    """

    m: np.ndarray
    Jm: np.ndarray
    K2inv: np.ndarray


_RAYS_CACHE: dict[tuple, PixelRays] = {}


def _camera_key(camera: Camera) -> tuple:
    return (camera.K.tobytes(), camera.dist.tobytes(), tuple(camera.size))


def pixel_rays(camera: Camera) -> PixelRays:
    """Exact rays through all pixel centres of ``camera`` (cached for the last 4 cameras)."""
    key = _camera_key(camera)
    hit = _RAYS_CACHE.get(key)
    if hit is not None:
        return hit
    W, H = camera.size
    K2inv = np.linalg.inv(camera.K[:2, :2])
    uu, vv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    q = np.stack([uu.ravel(), vv.ravel()], axis=-1)
    xd = camera.pixel_to_normalized(q)
    if not np.any(camera.dist):
        m = xd
        Jm = np.broadcast_to(K2inv, (len(q), 2, 2)).copy()
    else:
        # Coarse grid with the shared (cold-start) inverse, bilinear start, then Newton.
        cu = np.unique(np.concatenate([np.arange(0, W, 16), [W - 1]])).astype(float)
        cv = np.unique(np.concatenate([np.arange(0, H, 16), [H - 1]])).astype(float)
        gu, gv = np.meshgrid(cu, cv)
        mc = camera.unproject(np.stack([gu.ravel(), gv.ravel()], -1)).reshape(len(cv), len(cu), 2)
        m0 = _bilinear_grid(mc, cu, cv, np.arange(W, dtype=float), np.arange(H, dtype=float)).reshape(-1, 2)
        bad0 = ~np.isfinite(m0).all(axis=1)
        m0[bad0] = xd[bad0]
        m, Jd = undistort_from(xd, m0, camera.dist)
        det = Jd[:, 0, 0] * Jd[:, 1, 1] - Jd[:, 0, 1] * Jd[:, 1, 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            Jdinv = np.stack([np.stack([Jd[:, 1, 1], -Jd[:, 0, 1]], -1),
                              np.stack([-Jd[:, 1, 0], Jd[:, 0, 0]], -1)], -2) / det[:, None, None]
        Jm = Jdinv @ K2inv
    rays = PixelRays(m=m, Jm=Jm, K2inv=K2inv)
    if len(_RAYS_CACHE) >= 4:
        _RAYS_CACHE.pop(next(iter(_RAYS_CACHE)))
    _RAYS_CACHE[key] = rays
    return rays


def _bilinear_grid(vals: np.ndarray, cu: np.ndarray, cv: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Separable bilinear interpolation of ``vals (len(cv), len(cu), C)`` at the grid ``v x u``."""
    def weights(c, x):
        i0 = np.clip(np.searchsorted(c, x, side="right") - 1, 0, len(c) - 2)
        w = (x - c[i0]) / (c[i0 + 1] - c[i0])
        return i0, w
    iu, wu = weights(cu, u)
    rows = vals[:, iu] * (1 - wu)[None, :, None] + vals[:, iu + 1] * wu[None, :, None]
    iv, wv = weights(cv, v)
    return rows[iv] * (1 - wv)[:, None, None] + rows[iv + 1] * wv[:, None, None]


# ------------------------------------------------------------------------------------------
# Pixel -> board plane
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BoardMap:
    """Where every pixel centre's ray meets the board plane ``z_board = 0``.

    Attributes
    ----------
    Hinv : (3, 3) float
        Maps undistorted normalized homogeneous ``(x, y, 1)`` to board ``(x_b, y_b, 1)`` up to
        scale (inverse of ``[r1 r2 t]``).
    p : (H*W, 2) float, mm, board frame
        Board point of each pixel centre (NaN where the ray misses the plane's front).
    J : (H*W, 2, 2) float, mm per pixel
        ``d p / d q`` at each pixel centre.
    reach : (H*W,) float, mm
        Radius of a board-plane disc certainly containing the pixel's footprint.
    front : bool
        Whether the camera sees the printed side of the sheet.
    """

    Hinv: np.ndarray
    p: np.ndarray
    J: np.ndarray
    reach: np.ndarray
    front: bool


def _plane_homography_inv(rt_cam_board: np.ndarray) -> tuple[np.ndarray, bool]:
    rt = np.asarray(rt_cam_board, float).ravel()
    if rt.shape != (6,) or not np.all(np.isfinite(rt)):
        raise ValueError(f"rt_cam_board must be 6 finite numbers, got {rt_cam_board!r}")
    R = R_from_r(rt[:3])
    t = rt[3:]
    G = np.column_stack([R[:, 0], R[:, 1], t])  # (x_b, y_b, 1) -> p_cam
    if abs(np.linalg.det(G)) < 1e-9 * max(1.0, float(t @ t)) ** 1.5:
        raise ValueError("the board plane passes through the camera centre (edge-on view)")
    front = bool((-(R.T @ t))[2] < 0)  # camera centre on the printed side (z_board < 0)
    return np.linalg.inv(G), front


def _apply_hinv(Hinv: np.ndarray, m: np.ndarray):
    """Board points and the homogeneous scale for normalized coordinates ``m (..., 2)``."""
    h0 = Hinv[0, 0] * m[..., 0] + Hinv[0, 1] * m[..., 1] + Hinv[0, 2]
    h1 = Hinv[1, 0] * m[..., 0] + Hinv[1, 1] * m[..., 1] + Hinv[1, 2]
    h2 = Hinv[2, 0] * m[..., 0] + Hinv[2, 1] * m[..., 1] + Hinv[2, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        h2 = np.where(h2 > 0, h2, np.nan)  # ray parameter lambda = 1 / h2 must be > 0
        return np.stack([h0 / h2, h1 / h2], axis=-1), h2


def board_map(rays: PixelRays, rt_cam_board: np.ndarray) -> BoardMap:
    """Intersect every pixel ray with the board plane of pose ``rt_cam_board`` (board -> camera)."""
    Hinv, front = _plane_homography_inv(rt_cam_board)
    p, h2 = _apply_hinv(Hinv, rays.m)
    # d p / d m = (Hinv[:2, :2] - p (x) Hinv[2, :2]) / h2, then chain with d m / d q.
    a00 = (Hinv[0, 0] - p[:, 0] * Hinv[2, 0]) / h2
    a01 = (Hinv[0, 1] - p[:, 0] * Hinv[2, 1]) / h2
    a10 = (Hinv[1, 0] - p[:, 1] * Hinv[2, 0]) / h2
    a11 = (Hinv[1, 1] - p[:, 1] * Hinv[2, 1]) / h2
    Jm = rays.Jm
    J = np.empty_like(Jm)
    J[:, 0, 0] = a00 * Jm[:, 0, 0] + a01 * Jm[:, 1, 0]
    J[:, 0, 1] = a00 * Jm[:, 0, 1] + a01 * Jm[:, 1, 1]
    J[:, 1, 0] = a10 * Jm[:, 0, 0] + a11 * Jm[:, 1, 0]
    J[:, 1, 1] = a10 * Jm[:, 0, 1] + a11 * Jm[:, 1, 1]
    # The footprint (a parallelogram spanned by the columns of J, centred on p) lies within
    # half the sum of the column lengths of p.
    reach = 0.5 * (np.hypot(J[:, 0, 0], J[:, 1, 0]) + np.hypot(J[:, 0, 1], J[:, 1, 1])) * _FOOTPRINT_SAFETY
    return BoardMap(Hinv=Hinv, p=p, J=J, reach=reach, front=front)


# ------------------------------------------------------------------------------------------
# Shapes on the board and their box-filtered coverage
# ------------------------------------------------------------------------------------------

def halfplanes(vertices: np.ndarray) -> np.ndarray:
    """Half-planes ``n . p <= o`` of a convex polygon.

    Parameters
    ----------
    vertices : (V, 2) float, mm, board frame
        Vertices in order (either orientation), V >= 3, convex.

    Returns
    -------
    hp : (V, 3) float
        Rows ``(n_x, n_y, o)`` with unit outward normals: ``n . p - o`` is the signed distance
        (mm, positive outside) to each edge's line.
    """
    v = np.asarray(vertices, float).reshape(-1, 2)
    if len(v) < 3:
        raise ValueError(f"a polygon needs >= 3 vertices, got {len(v)}")
    c = v.mean(axis=0)
    e = np.roll(v, -1, axis=0) - v
    n = np.stack([e[:, 1], -e[:, 0]], axis=-1)
    ln = np.hypot(n[:, 0], n[:, 1])
    keep = ln > 1e-12
    n = n[keep] / ln[keep, None]
    o = np.einsum("ij,ij->i", n, v[keep])
    flip = (n @ c - o) > 0
    n[flip] *= -1
    o[flip] *= -1
    return np.column_stack([n, o])


@dataclass(frozen=True)
class Shapes:
    """Everything printed on, or lying on, one sheet, in board coordinates (mm).

    Attributes
    ----------
    sheet : (E, 3) float
        Half-planes of the sheet outline.
    dot_center : (K, 2) float, mm
    dot_radius : (K,) float, mm
    ink_polys : tuple of (E, 3) float arrays
        Convex black polygons (chessboard squares).
    occluders : tuple of (E, 3) float arrays
        Convex opaque occluders lying on the board plane.
    """

    sheet: np.ndarray
    dot_center: np.ndarray
    dot_radius: np.ndarray
    ink_polys: tuple = ()
    occluders: tuple = ()


def box_edge_coverage(t: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Fraction of an axis-aligned box (sides ``a x b`` along the edge normal) behind an edge.

    The box's points projected onto the edge normal are the sum of two uniform variables of
    widths ``a`` and ``b`` (the box's extents along the normal); the covered fraction is that
    sum's (trapezoidal) distribution function at ``t``.

    Parameters
    ----------
    t : array, pixels
        Signed distance from the box centre to the edge, positive when the centre is inside.
    a, b : arrays, pixels
        ``s |m_u|`` and ``s |m_v|`` for a box of side ``s`` and unit image normal ``m``.
    """
    hi = np.maximum(a, b)
    lo = np.minimum(a, b)
    h1 = 0.5 * (hi + lo)
    h2 = 0.5 * (hi - lo)
    ab2 = np.maximum(2.0 * hi * lo, 1e-300)
    with np.errstate(invalid="ignore", divide="ignore"):
        mid = 0.5 + t / np.maximum(hi, 1e-300)
        low = (t + h1) ** 2 / ab2
        high = 1.0 - (h1 - t) ** 2 / ab2
    out = np.where(t <= -h2, np.where(t <= -h1, 0.0, low), np.where(t < h2, mid, np.where(t >= h1, 1.0, high)))
    return out


def _subcell_offsets(N: int) -> np.ndarray:
    g = (np.arange(N) + 0.5) / N - 0.5
    du, dv = np.meshgrid(g, g)
    return np.stack([du.ravel(), dv.ravel()], axis=-1)  # (S, 2), pixels


def _disc_pairs(camera: Camera, rt: np.ndarray, bm: BoardMap, centers: np.ndarray, radii: np.ndarray):
    """(pixel, dot) candidate pairs from each dot's image bounding box (or a brute-force scan)."""
    from ..camera import transform_points

    W, H = camera.size
    K = len(centers)
    if K == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], -1)
    pts = centers[:, None, :] + 1.03 * radii[:, None, None] * ring[None]  # (K, 24, 2)
    p3 = np.concatenate([pts.reshape(-1, 2), np.zeros((K * 24, 1))], axis=1)
    pc = transform_points(rt, p3)
    q = camera.project(pc)
    ok = np.isfinite(q).all(axis=1)
    if np.any(camera.dist):  # reject points beyond the fold of the distortion polynomial
        with np.errstate(invalid="ignore", divide="ignore"):
            back = camera.unproject(np.where(ok[:, None], q, 0.0))
            xy = pc[:, :2] / pc[:, 2:3]
        ok &= np.linalg.norm(back - xy, axis=1) < 1e-7
    ok = ok.reshape(K, 24).all(axis=1)
    qk = q.reshape(K, 24, 2)
    idx_list, k_list = [], []
    good = np.flatnonzero(ok)
    if len(good):
        qg = qk[good]
        u0 = np.clip(np.floor(qg[..., 0].min(1) - 2.0), 0, W - 1).astype(np.int64)
        u1 = np.clip(np.ceil(qg[..., 0].max(1) + 2.0), -1, W - 1).astype(np.int64)
        v0 = np.clip(np.floor(qg[..., 1].min(1) - 2.0), 0, H - 1).astype(np.int64)
        v1 = np.clip(np.ceil(qg[..., 1].max(1) + 2.0), -1, H - 1).astype(np.int64)
        inside = (qg[..., 0].max(1) >= -3) & (qg[..., 0].min(1) <= W + 2) & (qg[..., 1].max(1) >= -3) & (qg[..., 1].min(1) <= H + 2)
        w = np.where(inside, np.maximum(u1 - u0 + 1, 0), 0)
        h = np.where(inside, np.maximum(v1 - v0 + 1, 0), 0)
        n = w * h
        tot = int(n.sum())
        if tot:
            kk = np.repeat(np.arange(len(good)), n)
            local = np.arange(tot) - np.repeat(np.cumsum(n) - n, n)
            uu = u0[kk] + local % w[kk]
            vv = v0[kk] + local // w[kk]
            idx_list.append(vv * W + uu)
            k_list.append(good[kk])
    for k in np.flatnonzero(~ok):  # partly beyond the lens's useful field: scan all pixels
        with np.errstate(invalid="ignore"):
            d = np.hypot(bm.p[:, 0] - centers[k, 0], bm.p[:, 1] - centers[k, 1]) - radii[k]
            sel = np.flatnonzero(d <= bm.reach)
        idx_list.append(sel)
        k_list.append(np.full(len(sel), k, np.int64))
    if not idx_list:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(idx_list), np.concatenate(k_list)


def _poly_pixels(camera: Camera, rt: np.ndarray, hp: np.ndarray, bm: BoardMap) -> np.ndarray:
    """Candidate pixels of a convex polygon: its image bounding box, or all pixels if unsure."""
    from ..camera import transform_points

    W, H = camera.size
    # Vertices from consecutive edge lines.
    n, o = hp[:, :2], hp[:, 2]
    n2, o2 = np.roll(n, -1, 0), np.roll(o, -1)
    det = n[:, 0] * n2[:, 1] - n[:, 1] * n2[:, 0]
    verts = np.stack([(o * n2[:, 1] - n[:, 1] * o2) / det, (n[:, 0] * o2 - o * n2[:, 0]) / det], -1)
    s = np.linspace(0, 1, 9)[:-1]
    nxt = np.roll(verts, -1, 0)
    pts = (verts[:, None, :] * (1 - s)[None, :, None] + nxt[:, None, :] * s[None, :, None]).reshape(-1, 2)
    pc = transform_points(rt, np.concatenate([pts, np.zeros((len(pts), 1))], axis=1))
    q = camera.project(pc)
    ok = np.isfinite(q).all()
    if ok and np.any(camera.dist):
        with np.errstate(invalid="ignore", divide="ignore"):
            ok = bool(np.all(np.linalg.norm(camera.unproject(q) - pc[:, :2] / pc[:, 2:3], axis=1) < 1e-7))
    if not ok:
        return np.flatnonzero(np.isfinite(bm.p[:, 0]))
    u0 = int(np.clip(np.floor(q[:, 0].min() - 2), 0, W))
    u1 = int(np.clip(np.ceil(q[:, 0].max() + 2), -1, W - 1))
    v0 = int(np.clip(np.floor(q[:, 1].min() - 2), 0, H))
    v1 = int(np.clip(np.ceil(q[:, 1].max() + 2), -1, H - 1))
    if u1 < u0 or v1 < v0:
        return np.zeros(0, np.int64)
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
    return (vv * W + uu).ravel()


def coverage(camera: Camera, rt_cam_board: np.ndarray, shapes: Shapes, supersample: int = 4,
             rays: PixelRays | None = None):
    """Area-sampled coverage of the sheet, its ink and its occluders in every pixel.

    Parameters
    ----------
    camera : Camera
    rt_cam_board : (6,) float
        Board -> camera pose (Rodrigues rad, mm).
    shapes : Shapes
        Board-frame geometry of the sheet.
    supersample : int
        Sub-cells per pixel side in edge pixels.
    rays : PixelRays, optional
        Precomputed :func:`pixel_rays` of ``camera``.

    Returns
    -------
    sheet, ink, occ : (H, W) float
        Fraction of each pixel's footprint covered by the sheet, by ink (a subset of the
        sheet, for a target printed inside it) and by occluders. Ink is empty when the
        camera sees the back of the sheet.
    bm : BoardMap
    """
    W, H = camera.size
    rt = np.asarray(rt_cam_board, float).ravel()
    rays = pixel_rays(camera) if rays is None else rays
    bm = board_map(rays, rt)
    HW = W * H
    cov = [np.zeros(HW), np.zeros(HW), np.zeros(HW)]
    # Edge pairs to supersample: (pixel, kind, shape, layer); kind 0 = disc, 1 = polygon.
    e_pix, e_kind, e_shape, e_layer = [], [], [], []
    polys = [(shapes.sheet, 0)]
    if bm.front:
        polys += [(hp, 1) for hp in shapes.ink_polys]
    polys += [(hp, 2) for hp in shapes.occluders]
    with np.errstate(invalid="ignore"):
        for j, (hp, layer) in enumerate(polys):
            pix = np.flatnonzero(np.isfinite(bm.p[:, 0])) if layer == 0 else _poly_pixels(camera, rt, hp, bm)
            if not len(pix):
                continue
            p = bm.p[pix]
            dmax = np.max(p @ hp[:, :2].T - hp[:, 2], axis=1)
            r = bm.reach[pix]
            inside = dmax < -r
            edge = np.abs(dmax) <= r
            cov[layer][pix[inside]] += 1.0
            e_pix.append(pix[edge])
            e_kind.append(np.ones(int(edge.sum()), np.int8))
            e_shape.append(np.full(int(edge.sum()), j, np.int64))
            e_layer.append(np.full(int(edge.sum()), layer, np.int8))
        if bm.front and len(shapes.dot_center):
            pix, k = _disc_pairs(camera, rt, bm, shapes.dot_center, shapes.dot_radius)
            d = np.hypot(bm.p[pix, 0] - shapes.dot_center[k, 0], bm.p[pix, 1] - shapes.dot_center[k, 1]) - shapes.dot_radius[k]
            r = bm.reach[pix]
            inside = d < -r
            edge = np.abs(d) <= r
            cov[1] += np.bincount(pix[inside], minlength=HW)
            e_pix.append(pix[edge])
            e_kind.append(np.zeros(int(edge.sum()), np.int8))
            e_shape.append(k[edge])
            e_layer.append(np.ones(int(edge.sum()), np.int8))
    if e_pix:
        e_pix_a = np.concatenate(e_pix)
        if len(e_pix_a):
            _supersample_edges(camera, rays, bm, shapes, polys, supersample, e_pix_a, np.concatenate(e_kind),
                               np.concatenate(e_shape), np.concatenate(e_layer), cov)
    sheet, ink, occ = (np.clip(c, 0.0, 1.0).reshape(H, W) for c in cov)
    return sheet, ink, occ, bm


def _supersample_edges(camera, rays, bm, shapes, polys, N, e_pix, e_kind, e_shape, e_layer, cov):
    """Average the sub-cell coverages of every edge pair and add them to ``cov``."""
    W, _ = camera.size
    order = np.argsort(e_pix, kind="stable")
    e_pix, e_kind, e_shape, e_layer = e_pix[order], e_kind[order], e_shape[order], e_layer[order]
    upix, first = np.unique(e_pix, return_index=True)
    offs = _subcell_offsets(N)  # (S, 2)
    S = len(offs)
    s = 1.0 / N
    distorted = bool(np.any(camera.dist))
    per_chunk = max(1, _CHUNK // S)
    bounds = np.append(first, len(e_pix))
    for a in range(0, len(upix), per_chunk):
        b = min(a + per_chunk, len(upix))
        up = upix[a:b]
        # Exact ray of every sub-cell centre: warm start m + Jm delta, then Newton.
        q = np.stack([up % W, up // W], -1).astype(float)[:, None, :] + offs[None]  # (U, S, 2)
        m0 = rays.m[up][:, None, :] + np.einsum("uij,sj->usi", rays.Jm[up], offs)
        if distorted:
            xd = camera.pixel_to_normalized(q)
            ms, _ = undistort_from(xd, m0, camera.dist)
        else:
            ms = m0
        ps, _ = _apply_hinv(bm.Hinv, ms)  # (U, S, 2), mm
        lo, hi = bounds[a], bounds[b]
        pix = e_pix[lo:hi]
        pos = np.searchsorted(up, pix)
        kind, shape, layer = e_kind[lo:hi], e_shape[lo:hi], e_layer[lo:hi]
        J = bm.J[pix]  # (P, 2, 2) d p / d q
        val = np.zeros(len(pix))
        with np.errstate(invalid="ignore", divide="ignore"):
            dm = kind == 0
            if np.any(dm):
                k = shape[dm]
                p = ps[pos[dm]]  # (P, S, 2)
                dx = p[..., 0] - shapes.dot_center[k, 0][:, None]
                dy = p[..., 1] - shapes.dot_center[k, 1][:, None]
                rho = np.hypot(dx, dy)
                d = rho - shapes.dot_radius[k][:, None]
                nx, ny = dx / rho, dy / rho
                Jd = J[dm]
                gu = Jd[:, 0, 0, None] * nx + Jd[:, 1, 0, None] * ny  # grad_q d = J^T n
                gv = Jd[:, 0, 1, None] * nx + Jd[:, 1, 1, None] * ny
                g = np.hypot(gu, gv)
                # Curvature: across a sub-cell the outline bends away from its tangent by
                # x^2 / (2 rho) at lateral offset x, i.e. s^2 / (24 rho) on average, with rho the
                # radius of curvature in the image: for an affine map A = J^-1 a circle's
                # curvature 1/r becomes det(A) / (r |A tau|^3) (tau the unit tangent).
                detJ = np.abs(Jd[:, 0, 0] * Jd[:, 1, 1] - Jd[:, 0, 1] * Jd[:, 1, 0])[:, None]
                au = (Jd[:, 1, 1, None] * -ny - Jd[:, 0, 1, None] * nx) / detJ
                av = (-Jd[:, 1, 0, None] * -ny + Jd[:, 0, 0, None] * nx) / detJ
                rho_px = shapes.dot_radius[k][:, None] * np.hypot(au, av) ** 3 * detJ
                t = -d / g - s * s / (24.0 * rho_px)
                c = box_edge_coverage(t, s * np.abs(gu) / g, s * np.abs(gv) / g)
                val[dm] = np.mean(np.where(np.isfinite(c), c, 0.0), axis=1)
            for j in np.unique(shape[~dm]):
                sel = (~dm) & (shape == j)
                hp = polys[int(j)][0]
                p = ps[pos[sel]]
                Jp = J[sel]
                c = np.ones(p.shape[:2])
                for nx, ny, o in hp:
                    d = p[..., 0] * nx + p[..., 1] * ny - o
                    gu = (Jp[:, 0, 0] * nx + Jp[:, 1, 0] * ny)[:, None]
                    gv = (Jp[:, 0, 1] * nx + Jp[:, 1, 1] * ny)[:, None]
                    g = np.hypot(gu, gv)
                    c = c * box_edge_coverage(-d / g, s * np.abs(gu) / g, s * np.abs(gv) / g)
                val[sel] = np.mean(np.where(np.isfinite(c), c, 0.0), axis=1)
        for layer_id in (0, 1, 2):
            sel = layer == layer_id
            if np.any(sel):
                cov[layer_id] += np.bincount(pix[sel], weights=val[sel], minlength=len(cov[layer_id]))
