"""Area sampling of printed targets through a distorted camera (the renderer's geometric core).

A pixel's value is the mean over its footprint of the scene *after* the lens's point-spread
function (PSF): the ink/sheet/occluder indicators are convolved with a Gaussian of
``sigma`` pixels in the continuous image and then integrated over the pixel, as a real lens
and sensor do. Pixels far from every edge (dot outline, square side, sheet border, occluder
border) are wholly inside or outside; pixels an edge can reach (decided from the pixel's
board-plane footprint, grown by ``5.5 sigma``) are split into ``N x N`` sub-cells, each with
its own exactly undistorted ray onto the board plane:

* ``sigma = 0`` (hard edges): each sub-cell's coverage is the exact box integral of the
  locally straight edge (error of the order of the sub-cell size squared over the edge's
  radius of curvature, corrected to first order for dots).
* ``sigma > 0`` (blurred edges): each sub-cell takes the value of the *blurred* edge profile
  at its centre, from the signed image distance ``t`` to the projected edge (board-plane
  signed distance over ``|J^T n|``, ``J = dp/dq`` at the sub-cell itself). A straight edge
  gives ``Phi(t / sigma_e)``; a dot's outline, locally its osculating circle of image radius
  ``R_c``, gives the Gaussian mass of that circle (Marcum Q, exact for a fronto-parallel
  circle) or, for ``R_c >= 5 sigma_e``, its 3-point Gauss-Hermite form
  ``2/3 Phi(t/s) + 1/3 Phi((t - R_c + sqrt(R_c^2 - 3 s^2))/s)`` (error < 2e-4 of the
  contrast); a polygon's two nearest sides give the bivariate normal probability of their
  wedge (Owen's T). ``sigma_e^2 = sigma^2 + 1/(12 N^2)`` folds in the sub-cell's own box, so
  the mean of the sub-cells is the pixel integral of the blurred image to second order; the
  integrand is smooth, so ``N = 4`` does not alias.

Rays through pixel *centres* only classify pixels (inside / outside / edge): they are
interpolated from an exact coarse grid, with the interpolation error bounded and added to the
classification margin; every sub-cell ray is exact (Newton from the interpolated start).

Symbols: ``H, W`` image height and width, ``P`` pixels or (pixel, shape) pairs, ``S = N**2``
sub-samples per pixel, ``K`` dots, ``E`` polygon edges. Pixel convention: (0, 0) is the centre
of the top-left pixel; flat pixel index ``v * W + u``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera, R_from_r, distort_normalized

__all__ = ["PixelRays", "pixel_rays", "BoardMap", "board_map", "surface_points", "halfplanes", "Shapes", "coverage",
           "box_edge_coverage", "undistort_from", "blurred_disc_profile", "bivariate_normal_cdf",
           "blur_subcells", "REACH_SIGMAS"]

#: Samples evaluated per chunk (bounds memory: about 20 float64 arrays of this length).
_CHUNK = 1 << 18

#: Safety factor on the footprint radius used to decide that no edge can reach a pixel
#: (covers the footprint's departure from a parallelogram under perspective and distortion).
_FOOTPRINT_SAFETY = 1.1

#: Blurred edges are evaluated out to this many (effective) sigmas; beyond, the blurred profile
#: is 0 or 1 to ``Phi(-5.5) = 1.9e-8`` of the contrast.
REACH_SIGMAS = 5.5

#: Spacing (pixels) of the exact coarse ray grid from which pixel-centre rays are interpolated.
_RAY_GRID = 8

#: Dots whose image radius of curvature is below this many effective sigmas use the exact
#: Gaussian mass of the osculating circle (Marcum Q) instead of the 3-point form.
_MARCUM_BELOW = 5.0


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
        ``(u, v) = (i % W, i // W)``; NaN where the distortion cannot be inverted. Exact
        without distortion; with distortion, interpolated from an exact grid to within
        ``err_px``.
    Jm : (H*W, 2, 2) float
        ``d m / d q``, q in pixels (interpolated likewise).
    K2inv : (2, 2) float
        Inverse of the upper-left 2x2 of K (normalized per pixel, before distortion).
    err_px : float, pixels
        Bound on the image-plane error of ``m`` (twice the largest error measured at the
        centres of the interpolation cells); classification margins include it.
    """

    m: np.ndarray
    Jm: np.ndarray
    K2inv: np.ndarray
    err_px: float = 0.0


_RAYS_CACHE: dict[tuple, PixelRays] = {}


def _camera_key(camera: Camera) -> tuple:
    return (camera.K.tobytes(), camera.dist.tobytes(), tuple(camera.size))


def _exact_rays(camera: Camera, q: np.ndarray, K2inv: np.ndarray):
    """Exact rays ``m (N, 2)`` and ``dm/dq (N, 2, 2)`` at pixels ``q (N, 2)`` (NaN beyond the fold)."""
    m = camera.unproject(q)
    _, Jd = distort_normalized(np.where(np.isfinite(m), m, 0.0), camera.dist, jacobian=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        Jm = np.linalg.inv(np.where(np.isfinite(m)[..., None], Jd, np.nan)) @ K2inv
    return m, Jm


def pixel_rays(camera: Camera) -> PixelRays:
    """Rays through all pixel centres of ``camera`` (cached for the last 4 cameras).

    With distortion: exact rays (Newton) on a grid every ``_RAY_GRID`` pixels, bilinear
    interpolation in between, exact Newton for pixels of grid cells that touch the
    distortion's fold (a non-finite corner). The interpolation error, measured at every cell
    centre, is returned as ``err_px`` (about 1e-3 px for builtin:strong).
    """
    key = _camera_key(camera)
    hit = _RAYS_CACHE.get(key)
    if hit is not None:
        return hit
    W, H = camera.size
    K2inv = np.linalg.inv(camera.K[:2, :2])
    err_px = 0.0
    if not np.any(camera.dist):
        uu, vv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        m = camera.pixel_to_normalized(np.stack([uu.ravel(), vv.ravel()], axis=-1))
        Jm = np.broadcast_to(K2inv, (W * H, 2, 2)).copy()
    else:
        g = _RAY_GRID
        cu = np.unique(np.concatenate([np.arange(0, W, g), [W - 1]])).astype(float)
        cv = np.unique(np.concatenate([np.arange(0, H, g), [H - 1]])).astype(float)
        gu, gv = np.meshgrid(cu, cv)
        mc, Jc = _exact_rays(camera, np.stack([gu.ravel(), gv.ravel()], -1), K2inv)
        vals = np.concatenate([mc, Jc.reshape(-1, 4)], axis=1).reshape(len(cv), len(cu), 6)
        uf, vf = np.arange(W, dtype=float), np.arange(H, dtype=float)
        allv = _bilinear_grid(vals, cu, cv, uf, vf).reshape(-1, 6)
        m, Jm = allv[:, :2].copy(), allv[:, 2:].reshape(-1, 2, 2).copy()
        bad = ~np.isfinite(allv).all(axis=1)
        if np.any(bad):  # cells touching the fold: exact per pixel
            ib = np.flatnonzero(bad)
            m[ib], Jm[ib] = _exact_rays(camera, np.stack([ib % W, ib // W], -1).astype(float), K2inv)
        # Interpolation error at the cell centres (where bilinear interpolation is worst).
        mu, mv = 0.5 * (cu[:-1] + cu[1:]), 0.5 * (cv[:-1] + cv[1:])
        pu, pv = np.meshgrid(mu, mv)
        qp = np.stack([pu.ravel(), pv.ravel()], -1)
        me, Je = _exact_rays(camera, qp, K2inv)
        mi = _bilinear_grid(vals[..., :2], cu, cv, mu, mv).reshape(-1, 2)
        fin = np.isfinite(me).all(axis=1) & np.isfinite(mi).all(axis=1) & np.isfinite(Je).all(axis=(1, 2))
        dq = np.linalg.solve(Je[fin], (mi - me)[fin][..., None])[..., 0]
        err_px = 2.0 * float(np.max(np.hypot(dq[:, 0], dq[:, 1]), initial=0.0)) + 1e-9
    rays = PixelRays(m=m, Jm=Jm, K2inv=K2inv, err_px=err_px)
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
    deformation : SheetDeformation or None
        The physical sheet (print scale and height field) when it is not flat: then ``p`` and
        ``J`` are the *designed* board coordinates (where the printer was told to put ink) of
        the point where each ray meets the deformed sheet, and their derivatives; None: the
        plane ``z_board = 0``, ``p`` from ``Hinv``.
    rt : (6,) float or None
        Board -> camera pose (kept for the deformed-sheet intersection).
    depth : (H*W,) float or None, mm
        Camera-frame ``Z`` of each pixel centre's surface point (filled only when asked for).
    """

    Hinv: np.ndarray
    p: np.ndarray
    J: np.ndarray
    reach: np.ndarray
    front: bool
    deformation: object = None
    rt: np.ndarray | None = None
    depth: np.ndarray | None = None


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


#: Newton steps along the ray onto a deformed sheet stop when the height residual is below this
#: (mm); slopes of a bowed sheet are ~1e-2, so 2-4 steps from the plane solution reach it.
_SURFACE_TOL_MM = 1e-10
_SURFACE_MAX_ITER = 12


def surface_points(deformation, rt_cam_board: np.ndarray, m: np.ndarray, jacobian: bool = False):
    """Where rays meet a deformed sheet, in designed board coordinates.

    The physical sheet is ``P(x, y) = (s_x x, s_y y, h(x, y))`` in the board frame
    (:class:`runecal.targets.deform.SheetDeformation`). A ray ``lambda (m_x, m_y, 1)`` (camera
    frame) is, in the board frame, ``C + lambda a`` with ``C = -R^T t``, ``a = R^T m~``. Newton
    on ``g(lambda) = C_z + lambda a_z - h((C_x + lambda a_x) / s_x, (C_y + lambda a_y) / s_y)``
    from the plane solution ``lambda_0 = -C_z / a_z`` converges quadratically (slopes ~1e-2).

    Parameters
    ----------
    deformation : SheetDeformation
    rt_cam_board : (6,) float
    m : (..., 2) float
        Undistorted normalized ray coordinates.
    jacobian : bool
        Also return ``d (x, y) / d m``.

    Returns
    -------
    xy : (..., 2) float, mm, designed board coordinates (NaN where the ray misses: lambda <= 0
        or no convergence).
    lam : (...,) float, mm
        Camera-frame depth ``Z`` of the surface point.
    Jxy : (..., 2, 2) float or None
        ``d xy / d m``: with ``n = (-h_x / s_x, -h_y / s_y, 1)`` (normal of the surface in
        physical coordinates, unnormalised), ``dP = lambda (I - a n^T / (n . a)) R^T [dm; 0]``
        and ``d xy = diag(1 / s_x, 1 / s_y) dP_xy``.
    """
    rt = np.asarray(rt_cam_board, float).ravel()
    R = R_from_r(rt[:3])
    C = -R.T @ rt[3:]
    sx, sy = deformation.scale_x, deformation.scale_y
    mx, my = m[..., 0], m[..., 1]
    # a = R^T (mx, my, 1): row i of R^T is column i of R.
    ax = R[0, 0] * mx + R[1, 0] * my + R[2, 0]
    ay = R[0, 1] * mx + R[1, 1] * my + R[2, 1]
    az = R[0, 2] * mx + R[1, 2] * my + R[2, 2]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        lam = -C[2] / az
        for _ in range(_SURFACE_MAX_ITER):
            xy = np.stack([(C[0] + lam * ax) / sx, (C[1] + lam * ay) / sy], axis=-1)
            g = C[2] + lam * az - deformation.heights(xy)
            if not np.any(np.abs(g) > _SURFACE_TOL_MM):
                break
            grad = deformation.height_gradient(xy)
            dg = az - grad[..., 0] * ax / sx - grad[..., 1] * ay / sy
            lam = lam - g / dg
        xy = np.stack([(C[0] + lam * ax) / sx, (C[1] + lam * ay) / sy], axis=-1)
        g = C[2] + lam * az - deformation.heights(xy)
        bad = ~((lam > 0) & (np.abs(g) < 1e3 * _SURFACE_TOL_MM))
        xy[bad] = np.nan
        lam = np.where(bad, np.nan, lam)
        if not jacobian:
            return xy, lam, None
        grad = deformation.height_gradient(xy)
        nx, ny = -grad[..., 0] / sx, -grad[..., 1] / sy
        na = nx * ax + ny * ay + az
        # columns of R^T[:, :2]: (R[0, j], R[1, j], R[2, j])^T... R^T[i, j] = R[j, i].
        Jxy = np.empty(m.shape[:-1] + (2, 2))
        a_vec = (ax, ay)
        scl = (sx, sy)
        for j in range(2):
            w = (R[j, 0], R[j, 1], R[j, 2])  # R^T e_j, board frame
            nw = nx * w[0] + ny * w[1] + w[2]
            for i in range(2):
                Jxy[..., i, j] = lam * (w[i] - a_vec[i] * nw / na) / scl[i]
    return xy, lam, Jxy


def board_map(rays: PixelRays, rt_cam_board: np.ndarray, deformation=None, want_depth: bool = False) -> BoardMap:
    """Intersect every pixel ray with the board (its plane, or the deformed sheet).

    Parameters
    ----------
    rays : PixelRays
    rt_cam_board : (6,) float
        Board -> camera pose.
    deformation : SheetDeformation, optional
        A non-flat / rescaled physical sheet (see :func:`surface_points`); None or flat: the
        plane ``z_board = 0``.
    want_depth : bool
        Fill ``BoardMap.depth`` (camera-frame Z of each pixel centre's surface point, mm).
    """
    Hinv, front = _plane_homography_inv(rt_cam_board)
    if deformation is not None and not deformation.is_flat:
        rt = np.asarray(rt_cam_board, float).ravel()
        p, lam, A = surface_points(deformation, rt, rays.m, jacobian=True)
        J = A @ rays.Jm
        c1, c2 = np.hypot(J[:, 0, 0], J[:, 1, 0]), np.hypot(J[:, 0, 1], J[:, 1, 1])
        reach = (0.5 * (c1 + c2) + np.hypot(c1, c2) * getattr(rays, "err_px", 0.0)) * _FOOTPRINT_SAFETY
        return BoardMap(Hinv=Hinv, p=p, J=J, reach=reach, front=front, deformation=deformation, rt=rt,
                        depth=lam if want_depth else None)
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
    # A pixel-centre position wrong by up to ``rays.err_px`` moves it by at most |J|_F err_px.
    c1, c2 = np.hypot(J[:, 0, 0], J[:, 1, 0]), np.hypot(J[:, 0, 1], J[:, 1, 1])
    reach = (0.5 * (c1 + c2) + np.hypot(c1, c2) * getattr(rays, "err_px", 0.0)) * _FOOTPRINT_SAFETY
    depth = None
    if want_depth:
        with np.errstate(invalid="ignore", divide="ignore"):
            depth = 1.0 / h2  # ray (m, 1) scaled by lambda = 1 / h2: Z = lambda
    return BoardMap(Hinv=Hinv, p=p, J=J, reach=reach, front=front, depth=depth)


def _board_points(bm: BoardMap, m: np.ndarray) -> np.ndarray:
    """Designed board points (..., 2) of rays ``m`` on the map's surface (plane or deformed sheet)."""
    if bm.deformation is None:
        return _apply_hinv(bm.Hinv, m)[0]
    return surface_points(bm.deformation, bm.rt, m)[0]


def _board_to_camera(deformation, rt: np.ndarray, p_board: np.ndarray) -> np.ndarray:
    """Camera-frame points of designed board points ``p_board (N, 3)`` (z = 0) on the physical sheet."""
    from ..camera import transform_points

    if deformation is not None and not deformation.is_flat:
        p_board = deformation.apply(p_board)
    return transform_points(rt, p_board)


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


def _disc_pairs(camera: Camera, rt: np.ndarray, bm: BoardMap, centers: np.ndarray, radii: np.ndarray,
                pad_px: float = 0.0, ext: np.ndarray | float = 0.0):
    """(pixel, dot) candidate pairs from each dot's image bounding box (or a brute-force scan).

    ``pad_px`` grows the boxes (the blur's reach, pixels); ``ext`` (mm, per pixel) grows the
    brute-force scan's reach likewise.
    """
    W, H = camera.size
    K = len(centers)
    if K == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], -1)
    pts = centers[:, None, :] + 1.03 * radii[:, None, None] * ring[None]  # (K, 24, 2)
    p3 = np.concatenate([pts.reshape(-1, 2), np.zeros((K * 24, 1))], axis=1)
    pc = _board_to_camera(bm.deformation, rt, p3)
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
        u0 = np.clip(np.floor(qg[..., 0].min(1) - 2.0 - pad_px), 0, W - 1).astype(np.int64)
        u1 = np.clip(np.ceil(qg[..., 0].max(1) + 2.0 + pad_px), -1, W - 1).astype(np.int64)
        v0 = np.clip(np.floor(qg[..., 1].min(1) - 2.0 - pad_px), 0, H - 1).astype(np.int64)
        v1 = np.clip(np.ceil(qg[..., 1].max(1) + 2.0 + pad_px), -1, H - 1).astype(np.int64)
        inside = ((qg[..., 0].max(1) >= -3 - pad_px) & (qg[..., 0].min(1) <= W + 2 + pad_px)
                  & (qg[..., 1].max(1) >= -3 - pad_px) & (qg[..., 1].min(1) <= H + 2 + pad_px))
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
            sel = np.flatnonzero(d <= bm.reach + ext)
        idx_list.append(sel)
        k_list.append(np.full(len(sel), k, np.int64))
    if not idx_list:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(idx_list), np.concatenate(k_list)


def _poly_pixels(camera: Camera, rt: np.ndarray, hp: np.ndarray, bm: BoardMap, pad_px: float = 0.0) -> np.ndarray:
    """Candidate pixels of a convex polygon: its image bounding box, or all pixels if unsure."""
    W, H = camera.size
    # Vertices from consecutive edge lines.
    n, o = hp[:, :2], hp[:, 2]
    n2, o2 = np.roll(n, -1, 0), np.roll(o, -1)
    det = n[:, 0] * n2[:, 1] - n[:, 1] * n2[:, 0]
    verts = np.stack([(o * n2[:, 1] - n[:, 1] * o2) / det, (n[:, 0] * o2 - o * n2[:, 0]) / det], -1)
    s = np.linspace(0, 1, 9)[:-1]
    nxt = np.roll(verts, -1, 0)
    pts = (verts[:, None, :] * (1 - s)[None, :, None] + nxt[:, None, :] * s[None, :, None]).reshape(-1, 2)
    pc = _board_to_camera(bm.deformation, rt, np.concatenate([pts, np.zeros((len(pts), 1))], axis=1))
    q = camera.project(pc)
    ok = np.isfinite(q).all()
    if ok and np.any(camera.dist):
        with np.errstate(invalid="ignore", divide="ignore"):
            ok = bool(np.all(np.linalg.norm(camera.unproject(q) - pc[:, :2] / pc[:, 2:3], axis=1) < 1e-7))
    if not ok:
        return np.flatnonzero(np.isfinite(bm.p[:, 0]))
    u0 = int(np.clip(np.floor(q[:, 0].min() - 2 - pad_px), 0, W))
    u1 = int(np.clip(np.ceil(q[:, 0].max() + 2 + pad_px), -1, W - 1))
    v0 = int(np.clip(np.floor(q[:, 1].min() - 2 - pad_px), 0, H))
    v1 = int(np.clip(np.ceil(q[:, 1].max() + 2 + pad_px), -1, H - 1))
    if u1 < u0 or v1 < v0:
        return np.zeros(0, np.int64)
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
    return (vv * W + uu).ravel()


def blur_subcells(supersample: int, blur_sigma_px: float) -> tuple[int, float]:
    """Sub-cells per pixel side and effective sigma used for blurred edges.

    ``N = max(supersample, min(16, ceil(1.2 / sigma)))`` keeps the sub-cell no wider than
    ``sigma / 1.2``; ``sigma_e = sqrt(sigma^2 + 1 / (12 N^2))`` adds the sub-cell box's
    variance (its mean over the box is the blurred edge at ``sigma_e`` to second order).
    """
    s = float(blur_sigma_px)
    N = max(int(supersample), min(16, int(np.ceil(1.2 / s))))
    return N, float(np.sqrt(s * s + 1.0 / (12.0 * N * N)))


def coverage(camera: Camera, rt_cam_board: np.ndarray, shapes: Shapes, supersample: int = 4,
             rays: PixelRays | None = None, blur_sigma_px: float = 0.0, deformation=None,
             want_depth: bool = False):
    """Area-sampled (and optionally PSF-blurred) coverage of the sheet, its ink and its occluders.

    Parameters
    ----------
    camera : Camera
    rt_cam_board : (6,) float
        Board -> camera pose (Rodrigues rad, mm).
    shapes : Shapes
        Board-frame geometry of the sheet.
    supersample : int
        Sub-cells per pixel side in edge pixels (blurred edges may use more, see
        :func:`blur_subcells`).
    rays : PixelRays, optional
        Precomputed :func:`pixel_rays` of ``camera``.
    blur_sigma_px : float, pixels, default 0
        Standard deviation of the Gaussian PSF convolved with the continuous image *before*
        the pixels integrate it (see the module docstring). 0: hard edges, exact box integral.
    deformation : SheetDeformation, optional
        The physical sheet: ``shapes`` are in *designed* board coordinates and every ray
        (pixel centre and sub-cell) is intersected with ``(s_x x, s_y y, h(x, y))``
        (:func:`surface_points`), with the Jacobian of that composed map for the edge
        coverage. None: the plane ``z_board = 0``.
    want_depth : bool
        Fill ``bm.depth`` (camera-frame Z per pixel, mm).

    Returns
    -------
    sheet, ink, occ : (H, W) float
        Pixel integral of the (blurred) indicator of the sheet, of ink (a subset of the
        sheet, for a target printed inside it) and of occluders. Ink is empty when the
        camera sees the back of the sheet.
    bm : BoardMap
    """
    W, H = camera.size
    rt = np.asarray(rt_cam_board, float).ravel()
    rays = pixel_rays(camera) if rays is None else rays
    bm = board_map(rays, rt, deformation, want_depth)
    HW = W * H
    blur = float(blur_sigma_px)
    if not (blur >= 0 and np.isfinite(blur)):
        raise ValueError(f"blur_sigma_px must be a finite number >= 0, got {blur_sigma_px!r}")
    if blur > 0:
        N, sig = blur_subcells(supersample, blur)
        pad_px = REACH_SIGMAS * sig
        J = bm.J
        # |J|_F bounds the board-plane length of an image displacement of one pixel.
        ext = pad_px * np.hypot(np.hypot(J[:, 0, 0], J[:, 1, 0]), np.hypot(J[:, 0, 1], J[:, 1, 1])) * _FOOTPRINT_SAFETY
    else:
        N, sig, pad_px, ext = int(supersample), 0.0, 0.0, 0.0
    reach = bm.reach + ext
    cov = [np.zeros(HW), np.zeros(HW), np.zeros(HW)]
    # Edge pairs to supersample: (pixel, kind, shape, layer); kind 0 = disc, 1 = polygon.
    e_pix, e_kind, e_shape, e_layer = [], [], [], []
    polys = [(shapes.sheet, 0)]
    if bm.front:
        polys += [(hp, 1) for hp in shapes.ink_polys]
    polys += [(hp, 2) for hp in shapes.occluders]
    with np.errstate(invalid="ignore"):
        for j, (hp, layer) in enumerate(polys):
            pix = np.flatnonzero(np.isfinite(bm.p[:, 0])) if layer == 0 else _poly_pixels(camera, rt, hp, bm, pad_px)
            if not len(pix):
                continue
            p = bm.p[pix]
            dmax = np.max(p @ hp[:, :2].T - hp[:, 2], axis=1)
            r = reach[pix]
            inside = dmax < -r
            edge = np.abs(dmax) <= r
            cov[layer][pix[inside]] += 1.0
            e_pix.append(pix[edge])
            e_kind.append(np.ones(int(edge.sum()), np.int8))
            e_shape.append(np.full(int(edge.sum()), j, np.int64))
            e_layer.append(np.full(int(edge.sum()), layer, np.int8))
        if bm.front and len(shapes.dot_center):
            pix, k = _disc_pairs(camera, rt, bm, shapes.dot_center, shapes.dot_radius, pad_px, ext if blur > 0 else 0.0)
            d = np.hypot(bm.p[pix, 0] - shapes.dot_center[k, 0], bm.p[pix, 1] - shapes.dot_center[k, 1]) - shapes.dot_radius[k]
            r = reach[pix]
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
            args = (camera, rays, bm, shapes, polys, N, e_pix_a, np.concatenate(e_kind), np.concatenate(e_shape),
                    np.concatenate(e_layer), cov)
            if blur > 0:
                _blurred_edges(*args, sig=sig)
            else:
                _supersample_edges(*args)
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
        ps = _board_points(bm, ms)  # (U, S, 2), mm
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


# ------------------------------------------------------------------------------------------
# Blurred edges: the PSF applied to the continuous image, then pixel integration
# ------------------------------------------------------------------------------------------

def blurred_disc_profile(t: np.ndarray, Rc: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian-blurred indicator of a disc, as a function of the distance to its outline.

    Parameters
    ----------
    t : array, pixels
        Signed distance from the evaluation point to the outline, positive inside.
    Rc : array, pixels
        Radius of the disc (for a general outline: of its osculating circle).
    sigma : float, pixels
        PSF standard deviation.

    Returns
    -------
    array in [0, 1]
        ``P(|x + sigma Z - c| < Rc)``, Z standard normal in 2-D: the non-central chi-square
        CDF (Marcum Q) for ``Rc < 5 sigma``; otherwise the 3-point Gauss-Hermite rule over the
        offset along the outline, ``2/3 Phi(t/sigma) + 1/3 Phi((t - delta)/sigma)`` with
        ``delta = Rc - sqrt(Rc^2 - 3 sigma^2)`` the circle's sag at ``sqrt(3) sigma`` (exact to
        the fourth moment; error < 2e-4 at ``Rc = 5 sigma``, 1e-5 at ``Rc = 17 sigma``). A
        straight-edge ``Phi(t / sigma)`` would be off by ``~ sigma / (2 Rc) phi``: 0.06 of the
        contrast at ``Rc = 2``, ``sigma = 0.6`` (the outline would look ``sigma^2 / 2Rc`` too far
        out).
    """
    from scipy.special import chndtr, ndtr

    t, Rc = np.broadcast_arrays(np.asarray(t, float), np.asarray(Rc, float))
    out = np.empty(t.shape)
    small = Rc < _MARCUM_BELOW * sigma
    big = ~small
    if np.any(big):
        tb, rb = t[big], Rc[big]
        delta = rb - np.sqrt(rb * rb - 3.0 * sigma * sigma)
        out[big] = (2.0 / 3.0) * ndtr(tb / sigma) + (1.0 / 3.0) * ndtr((tb - delta) / sigma)
    if np.any(small):
        ts, rs = t[small], Rc[small]
        out[small] = chndtr((rs / sigma) ** 2, 2.0, ((rs - ts) / sigma) ** 2)
    return out


def bivariate_normal_cdf(h: np.ndarray, k: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """``P(X < h, Y < k)`` for standard normals of correlation ``rho`` (Owen 1956, via Owen's T).

    ``Phi2 = Phi(h)/2 + Phi(k)/2 - T(h, a_h) - T(k, a_k) - beta`` with
    ``a_h = (k - rho h) / (h sqrt(1 - rho^2))`` (and symmetrically), ``beta = 1/2`` when
    ``h k < 0``. ``rho`` is clipped to ``+-(1 - 1e-12)``.
    """
    from scipy.special import ndtr, owens_t

    h, k, rho = np.broadcast_arrays(np.asarray(h, float), np.asarray(k, float), np.asarray(rho, float))
    rho = np.clip(rho, -1 + 1e-12, 1 - 1e-12)
    sq = np.sqrt(1.0 - rho * rho)
    h = np.where(h == 0, 1e-300, h)
    k = np.where(k == 0, 1e-300, k)
    with np.errstate(over="ignore", invalid="ignore"):
        out = (0.5 * ndtr(h) + 0.5 * ndtr(k) - owens_t(h, (k - rho * h) / (h * sq))
               - owens_t(k, (h - rho * k) / (k * sq)) - np.where(h * k < 0, 0.5, 0.0))
    return np.clip(out, 0.0, 1.0)


def _sample_rays(camera: Camera, rays: PixelRays, bm: BoardMap, up: np.ndarray, offs: np.ndarray):
    """Exact board points and ``dp/dq`` of the sub-cell centres of pixels ``up``.

    Returns ``ps (U, S, 2)`` mm and ``Js (U, S, 2, 2)`` mm per pixel.
    """
    W, _ = camera.size
    q = np.stack([up % W, up // W], -1).astype(float)[:, None, :] + offs[None]  # (U, S, 2)
    m0 = rays.m[up][:, None, :] + np.einsum("uij,sj->usi", rays.Jm[up], offs)
    if np.any(camera.dist):
        ms, Jd = undistort_from(camera.pixel_to_normalized(q), m0, camera.dist)
        det = Jd[..., 0, 0] * Jd[..., 1, 1] - Jd[..., 0, 1] * Jd[..., 1, 0]
        inv = np.stack([np.stack([Jd[..., 1, 1], -Jd[..., 0, 1]], -1),
                        np.stack([-Jd[..., 1, 0], Jd[..., 0, 0]], -1)], -2) / det[..., None, None]
        Jm = inv @ rays.K2inv
    else:
        ms, Jm = m0, np.broadcast_to(rays.K2inv, q.shape[:2] + (2, 2))
    if bm.deformation is not None:
        ps, _, A = surface_points(bm.deformation, bm.rt, ms, jacobian=True)
        return ps, A @ Jm
    ps, h2 = _apply_hinv(bm.Hinv, ms)
    Hi = bm.Hinv
    # d p / d m = (Hinv[:2, :2] - p (x) Hinv[2, :2]) / h2
    A = (Hi[None, None, :2, :2] - ps[..., :, None] * Hi[None, None, 2, None, :2]) / h2[..., None, None]
    return ps, A @ Jm


#: Gauss-Legendre nodes for the chord integral of small or thin dots.
_GL_NODES = 24


def _chord_mass(w: np.ndarray, J: np.ndarray, r: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian mass of the ellipse ``{y : |w + J y| < r}`` (the dot under the local affine map).

    Splits the isotropic PSF offset into a normal part ``s`` (along ``J^T w``) and a lateral
    part ``y``; for each ``y`` the chord of the ellipse in ``s`` is exact (a quadratic), its
    mass ``Phi(s_+/sigma) - Phi(s_-/sigma)``; the ``y`` integral (Gaussian weight) runs over
    where the chord exists, clipped to +-6 sigma, with ``y = y_m + h sin(theta)`` (which
    removes the square-root ends) and 16-node Gauss-Legendre in ``theta``. For ``r``
    comparable to ``sigma`` this is accurate to ~1e-5 of the contrast (the osculating-circle
    form is not: it fails inside thin or small ellipses).

    Parameters
    ----------
    w : (M, 2) float, mm: sample minus dot centre, board frame.
    J : (M, 2, 2) float, mm per pixel: ``dp/dq`` at the sample.
    r : (M,) float, mm.
    """
    from scipy.special import ndtr

    g = np.einsum("mji,mj->mi", J, w)  # J^T w: image direction of growing |w|
    gn = np.hypot(g[:, 0], g[:, 1])
    ok = gn > 0
    nu = np.where(ok, g[:, 0] / np.where(ok, gn, 1.0), 1.0)
    nv = np.where(ok, g[:, 1] / np.where(ok, gn, 1.0), 0.0)
    a = J[:, :, 0] * nu[:, None] + J[:, :, 1] * nv[:, None]  # J n
    e = J[:, :, 0] * -nv[:, None] + J[:, :, 1] * nu[:, None]  # J tau
    al, be, ga = np.einsum("mi,mi->m", a, w), np.einsum("mi,mi->m", a, e), np.einsum("mi,mi->m", a, a)
    we, ee, ww = np.einsum("mi,mi->m", w, e), np.einsum("mi,mi->m", e, e), np.einsum("mi,mi->m", w, w)
    A2 = be * be - ga * ee
    A1 = 2 * al * be - 2 * ga * we
    A0 = al * al - ga * (ww - r * r)
    disc = A1 * A1 - 4 * A2 * A0
    A2s = np.where(A2 < 0, A2, -1e-300)
    sq = np.sqrt(np.maximum(disc, 0.0))
    ya, yb = (-A1 + sq) / (2 * A2s), (-A1 - sq) / (2 * A2s)
    y1 = np.maximum(np.minimum(ya, yb), -6 * sigma)
    y2 = np.minimum(np.maximum(ya, yb), 6 * sigma)
    has = (disc > 0) & (y2 > y1)
    x, wt = np.polynomial.legendre.leggauss(_GL_NODES)
    th = 0.5 * np.pi * x
    ym, h = 0.5 * (y1 + y2)[:, None], 0.5 * (y2 - y1)[:, None]
    y = ym + h * np.sin(th)[None]
    D = np.maximum(A2[:, None] * y * y + A1[:, None] * y + A0[:, None], 0.0)
    sd = np.sqrt(D)
    b = al[:, None] + y * be[:, None]
    sp, sm = (-b + sd) / ga[:, None], (-b - sd) / ga[:, None]
    f = np.exp(-0.5 * (y / sigma) ** 2) / (np.sqrt(2 * np.pi) * sigma) * (ndtr(sp / sigma) - ndtr(sm / sigma))
    val = (f * (0.5 * np.pi * wt * np.cos(th))[None]).sum(axis=1) * h[:, 0]
    return np.where(has, np.clip(val, 0.0, 1.0), 0.0)


def _disc_blurred(p: np.ndarray, J: np.ndarray, c: np.ndarray, r: np.ndarray, sigma: float) -> np.ndarray:
    """Blurred dot indicator at samples ``p (P, S, 2)`` mm with local ``J = dp/dq (P, S, 2, 2)``.

    Dots whose image ellipse (local affine map) has a smallest radius of curvature
    ``b^2 / a >= 5 sigma`` use the osculating circle at the nearest outline point
    (:func:`blurred_disc_profile`, 3-point form); smaller or thinner ones the exact chord
    integral of the affine ellipse (:func:`_chord_mass`).
    """
    dx = p[..., 0] - c[:, None, 0]
    dy = p[..., 1] - c[:, None, 1]
    rho = np.hypot(dx, dy)
    at_c = ~(rho > 1e-12 * r[:, None])
    rho = np.where(at_c, 1.0, rho)
    nx, ny = np.where(at_c, 1.0, dx / rho), np.where(at_c, 0.0, dy / rho)
    d = np.where(at_c, 0.0, rho) - r[:, None]
    gu = J[..., 0, 0] * nx + J[..., 1, 0] * ny  # grad_q d = J^T n
    gv = J[..., 0, 1] * nx + J[..., 1, 1] * ny
    t = -d / np.hypot(gu, gv)
    # Image radius of curvature of the outline: for the local affine map A = J^-1 a circle of
    # radius r becomes a curve of radius r |A tau|^3 / det A (tau the unit tangent).
    detJ = np.abs(J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0])
    au = (J[..., 1, 1] * -ny - J[..., 0, 1] * nx) / detJ
    av = (-J[..., 1, 0] * -ny + J[..., 0, 0] * nx) / detJ
    Rc = r[:, None] * np.hypot(au, av) ** 3 * detJ
    # Smallest radius of curvature of the image ellipse: b^2 / a = r s_min^2 / s_max, with
    # s the singular values of A = J^-1 (1 / singular values of J).
    fro2 = (J ** 2).sum(axis=(-2, -1))
    disc = np.sqrt(np.maximum(fro2 * fro2 - 4 * detJ * detJ, 0.0))
    sJmax, sJmin = np.sqrt(0.5 * (fro2 + disc)), np.sqrt(np.maximum(0.5 * (fro2 - disc), 1e-300))
    rc_min = r[:, None] * sJmin / (sJmax * sJmax)
    # The osculating circle models the outline only near the nearest outline point; a small or
    # eccentric ellipse (smallest radius of curvature < 5 sigma) takes the chord integral.
    small = rc_min < _MARCUM_BELOW * sigma
    out = np.empty(t.shape)
    big = ~small & np.isfinite(t)
    out[big] = blurred_disc_profile(t[big], Rc[big], sigma)
    if np.any(small):
        idx = np.nonzero(small)
        rr = np.broadcast_to(r[:, None], t.shape)[idx]
        w = np.stack([dx[idx], dy[idx]], -1)
        out[idx] = _chord_mass(w, J[idx], rr, sigma)
    out[~np.isfinite(t) & ~small] = 0.0
    return out


def _poly_blurred(p: np.ndarray, J: np.ndarray, hp: np.ndarray, sigma: float) -> np.ndarray:
    """Blurred convex-polygon indicator: the Gaussian mass of the wedge of its two nearest sides."""
    from scipy.special import ndtr

    E = len(hp)
    T = np.empty((E,) + p.shape[:2])
    NU = np.empty_like(T)
    NV = np.empty_like(T)
    for i, (nx, ny, o) in enumerate(hp):
        d = p[..., 0] * nx + p[..., 1] * ny - o
        gu = J[..., 0, 0] * nx + J[..., 1, 0] * ny
        gv = J[..., 0, 1] * nx + J[..., 1, 1] * ny
        g = np.hypot(gu, gv)
        T[i], NU[i], NV[i] = -d / g, gu / g, gv / g
    if E == 1:
        return ndtr(T[0] / sigma)
    order = np.argsort(T, axis=0)[:2]
    t1, t2 = np.take_along_axis(T, order[:1], 0)[0], np.take_along_axis(T, order[1:2], 0)[0]
    out = ndtr(t1 / sigma)
    near = t2 < REACH_SIGMAS * sigma
    if np.any(near):
        idx = np.nonzero(near)
        nu1 = np.take_along_axis(NU, order[:1], 0)[0][near]
        nv1 = np.take_along_axis(NV, order[:1], 0)[0][near]
        nu2 = np.take_along_axis(NU, order[1:2], 0)[0][near]
        nv2 = np.take_along_axis(NV, order[1:2], 0)[0][near]
        out[idx] = bivariate_normal_cdf(t1[near] / sigma, t2[near] / sigma, nu1 * nu2 + nv1 * nv2)
    return out


def _blurred_edges(camera, rays, bm, shapes, polys, N, e_pix, e_kind, e_shape, e_layer, cov, sig):
    """Average the blurred indicators over each edge pixel's sub-cells and add them to ``cov``."""
    order = np.argsort(e_pix, kind="stable")
    e_pix, e_kind, e_shape, e_layer = e_pix[order], e_kind[order], e_shape[order], e_layer[order]
    upix, first = np.unique(e_pix, return_index=True)
    offs = _subcell_offsets(N)  # (S, 2)
    S = len(offs)
    per_chunk = max(1, _CHUNK // S)
    bounds = np.append(first, len(e_pix))
    for a in range(0, len(upix), per_chunk):
        b = min(a + per_chunk, len(upix))
        up = upix[a:b]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            ps, Js = _sample_rays(camera, rays, bm, up, offs)
            lo, hi = bounds[a], bounds[b]
            pix = e_pix[lo:hi]
            pos = np.searchsorted(up, pix)
            kind, shape, layer = e_kind[lo:hi], e_shape[lo:hi], e_layer[lo:hi]
            val = np.zeros(len(pix))
            dm = kind == 0
            if np.any(dm):
                k = shape[dm]
                v = _disc_blurred(ps[pos[dm]], Js[pos[dm]], shapes.dot_center[k], shapes.dot_radius[k], sig)
                val[dm] = np.mean(np.where(np.isfinite(v), v, 0.0), axis=1)
            for j in np.unique(shape[~dm]):
                sel = (~dm) & (shape == j)
                v = _poly_blurred(ps[pos[sel]], Js[pos[sel]], polys[int(j)][0], sig)
                val[sel] = np.mean(np.where(np.isfinite(v), v, 0.0), axis=1)
        for layer_id in (0, 1, 2):
            sel = layer == layer_id
            if np.any(sel):
                cov[layer_id] += np.bincount(pix[sel], weights=val[sel], minlength=len(cov[layer_id]))
