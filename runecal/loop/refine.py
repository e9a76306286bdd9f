"""Model-based dot localisation with a known camera and pose (the calibration loop's image step).

The end of section 3.2 of [1] proposes to iterate calibration: with the current model,
re-localise the dot centres where the outlines are true conics again, remove the perspective
bias, map back through the distortion, re-calibrate. Doing that through ellipse fits in
*undistorted* pixels puts the blur and the pixel integration in the wrong domain: they act in
the distorted image, and under strong distortion the undistortion map is very anisotropic
(radial/tangential scale 0.49/0.83 near the corners for k1 = -0.35), so an isotropic blurred
edge in undistorted pixels is the wrong model there.

:func:`refine_dots` needs no ellipse (and so has no ellipse-centre bias): every pixel centre of
a small patch around a dot's predicted image is mapped *once* to the board plane through the
current camera (exact inverse distortion, ray-plane intersection with the pose), with the
Jacobian ``J = d p_board / d q`` of that map. The pixel value is modelled in the distorted
image itself::

    I(q) = P - A Phi(-d(q) / sigma) - sum over neighbours j of A_j Phi(-d_j(q) / sigma_j)
    d(q) = (|p(q) - c - o| - s rho) / |J(q)^T n(q)|,   n = (p - c - o) / |p - c - o|

``d`` is the signed distance in *pixels* from the pixel to the image of the dot's outline
(board-plane signed distance over the norm of its image-space gradient), ``Phi`` the unit
normal CDF (a straight edge blurred by a Gaussian PSF; the pixel box adds ~1/12 px^2 to
``sigma^2``). Unknowns per dot: the board-plane centre offset ``o`` (2, mm), the radius scale
``s`` (print scale, ink spread, the inward shift of a blurred curved edge), the edge sigma,
the paper level ``P`` and the step ``A = P - ink``. One paper level per dot is right only under
even light: before the fit the light on the sheet (vignetting, a lamp to one side) is divided
out of every patch, a low-order field over the image fitted to the dots' paper levels
(:func:`illumination_field`, ``RefineParams.flat_field``). Neighbouring dots' ink is part of the model
(their current estimates, updated every iteration), so a neighbour's edge is explained rather
than absorbed. The fit is Gauss-Newton with Huber weights, vectorised over all dots (one
batched 6x6 solve per iteration). The result is ``xy = camera.project_board(rt, c + o)``: the
projected circle centre by construction. A slightly wrong camera or pose (the loop's early
iterations) only moves the board-plane map by a near-affine amount, which ``o`` and ``s``
absorb; the output goes back through the same camera and pose, so it stays consistent.

Symbols: ``N`` dots, ``m`` pixels per dot patch (padded), ``k`` neighbours per dot.

References
----------
.. [1] F. Bergamasco, A. Albarelli, L. Cosmo, E. Rodola, A. Torsello, "An Accurate and Robust
   Artificial Marker based on Cyclic Codes", IEEE PAMI 38(12), 2016, end of section 3.2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera, R_from_r, distort_normalized, transform_points

__all__ = ["RefineParams", "RefinedDots", "refine_dots", "board_plane_map", "illumination_field"]

#: Unknowns per dot: offset u, offset v (mm, board frame), radius scale, sigma (px), paper, step.
_NP = 6
#: Dots with a paper level needed per term of the illumination polynomial (``flat_field``).
FLAT_FIELD_MIN_DOTS_PER_TERM = 5


@dataclass(frozen=True)
class RefineParams:
    """Parameters of :func:`refine_dots`.

    Attributes
    ----------
    margin_px : float, pixels, default 2.5
        A dot's patch holds the pixels whose predicted distance outside its outline is below
        this (the whole interior included). ~4 blur sigmas; raise it for blur > 0.8 px.
    sigma0_px : float, pixels, default 0.7
        Initial edge sigma (PSF sigma combined with the pixel box, sqrt(s^2 + 1/12)).
    iterations : int, default 8
        Largest number of Gauss-Newton iterations.
    tol_px : float, pixels, default 1e-4
        A dot whose centre step is below this (after the Huber weights are in use) stops.
    max_offset_px : float, pixels, default 2.0
        A dot whose fitted centre lies farther than this from its prediction is not ``ok``
        (wrong association or a pose far off). Raise it for poor initial models.
    neighbours : bool, default True
        Model the other dots' ink in each patch. Off only for isolated dots.
    max_neighbours : int, default 8
        Neighbours per dot considered (the nearest whose patches can overlap).
    huber_k : float, multiples of the robust noise sigma, default 3.0
        Huber threshold of the pixel residuals (print defects, clutter, other marks).
    min_contrast : float, grey levels, default 8.0
        Smallest accepted ``paper - ink``.
    sigma_range_px : (float, float), pixels, default (0.2, 4.0)
        Accepted edge sigmas.
    scale_range : (float, float), default (0.7, 1.3)
        Accepted radius scales ``s``.
    max_residual : float, fraction of the contrast, default 0.08
        Largest accepted RMS pixel residual relative to the contrast (noise 2 grey levels on a
        contrast of 200 gives ~0.01).
    tangent_nodes : int, default 5
        Gauss-Hermite nodes across the PSF along the outline (the forward model's quadrature,
        :func:`_chord_ink`). 3 is 40 % faster and a little less exact on 1-2 px dots.
    response : str, default 'linear'
        The image's tone response (``'linear'``, ``'srgb'``, ``'gamma:<g>'``; see
        :mod:`runecal.detect.response`), undone before the fit: the blurred-disc model is in
        linear light. Pass the detection's ``ImageDetections.response`` for camera files.
    flat_field : int, default 2
        Degree of the polynomial over the image that models the light falling on the sheet
        (vignetting, uneven lighting), fitted to the dots' paper levels and divided out of each
        patch before the fit (:func:`illumination_field`); 0: none. The disc model has one
        paper level per dot, and a brightness ramp across a dot moves its fitted outline
        towards the darker side: in the image corners outwards, where it looks like
        distortion. Needs at least :data:`FLAT_FIELD_MIN_DOTS_PER_TERM` dots per term.
    """

    margin_px: float = 2.5
    sigma0_px: float = 0.7
    iterations: int = 8
    tol_px: float = 1e-4
    max_offset_px: float = 2.0
    neighbours: bool = True
    max_neighbours: int = 8
    huber_k: float = 3.0
    min_contrast: float = 8.0
    sigma_range_px: tuple[float, float] = (0.2, 4.0)
    scale_range: tuple[float, float] = (0.7, 1.3)
    max_residual: float = 0.08
    tangent_nodes: int = 5
    response: str = "linear"
    flat_field: int = 2

    def __post_init__(self) -> None:
        if not (isinstance(self.flat_field, int) and 0 <= self.flat_field <= 4):
            raise ValueError(f"flat_field must be an int in 0..4, got {self.flat_field!r}")
        if not self.margin_px > 0.5:
            raise ValueError(f"margin_px must be > 0.5 px, got {self.margin_px}")
        if not self.sigma0_px > 0:
            raise ValueError(f"sigma0_px must be positive, got {self.sigma0_px}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ValueError(f"iterations must be an int >= 1, got {self.iterations!r}")
        if not self.tol_px >= 0 or not self.max_offset_px > 0:
            raise ValueError(f"tol_px must be >= 0 and max_offset_px > 0, got {self.tol_px}, {self.max_offset_px}")
        if not (isinstance(self.max_neighbours, int) and self.max_neighbours >= 0):
            raise ValueError(f"max_neighbours must be an int >= 0, got {self.max_neighbours!r}")
        from ..detect.response import parse_response

        if parse_response(self.response).kind == "auto":
            raise ValueError("RefineParams.response must be a known response (the detection's), not 'auto'")
        if not (isinstance(self.tangent_nodes, int) and 1 <= self.tangent_nodes <= 15):
            raise ValueError(f"tangent_nodes must be an int in 1..15, got {self.tangent_nodes!r}")
        if not self.huber_k > 0 or not self.max_residual > 0:
            raise ValueError(f"huber_k and max_residual must be positive, got {self.huber_k}, {self.max_residual}")
        lo, hi = self.sigma_range_px
        if not 0 < lo < hi:
            raise ValueError(f"sigma_range_px must be 0 < lo < hi, got {self.sigma_range_px}")
        lo, hi = self.scale_range
        if not 0 < lo < 1 < hi:
            raise ValueError(f"scale_range must bracket 1, got {self.scale_range}")


@dataclass(frozen=True)
class RefinedDots:
    """Dots localised by :func:`refine_dots`; falsy when none is ``ok``.

    Attributes
    ----------
    xy : (N, 2) float, pixels (distorted image)
        Projected circle centres ``camera.project_board(rt, c + offset)``; NaN where not ``ok``.
    offset_mm : (N, 2) float, mm, board frame
        Fitted centre offset from the nominal ``dot_xyz`` (absorbs pose/model errors).
    residual : (N,) float, fraction of the contrast
        RMS pixel residual of the fit over the patch divided by ``paper - ink``.
    ok : (N,) bool
    scale : (N,) float
        Fitted radius scale ``s`` (outline radius / nominal radius).
    sigma_px : (N,) float, pixels
        Fitted edge sigma (PSF and pixel box together).
    contrast : (N,) float, grey levels
        Fitted ``paper - ink``.
    n_pixels : (N,) int
        Pixels in the dot's patch.
    centre_sigma_px : (N,) float, pixels
        1-sigma error of ``xy`` per coordinate predicted from the fit (Gauss-Newton covariance
        times the fit's residual variance): the Cramer-Rao bound when the model is right;
        larger for small, blurred or crowded dots. A calibration can weight dots by it.
    reason : str
        Why dots failed (counts per cause); '' when all are ``ok``.
    """

    xy: np.ndarray
    offset_mm: np.ndarray
    residual: np.ndarray
    ok: np.ndarray
    scale: np.ndarray
    sigma_px: np.ndarray
    contrast: np.ndarray
    n_pixels: np.ndarray
    centre_sigma_px: np.ndarray
    reason: str = ""

    def __bool__(self) -> bool:
        return bool(np.any(self.ok))

    def __len__(self) -> int:
        return len(self.ok)


def board_plane_map(camera: Camera, rt_cam_board: np.ndarray, q: np.ndarray, x0: np.ndarray | None = None):
    """Board-plane points of pixels and the Jacobian of the map (exact inverse distortion).

    Parameters
    ----------
    camera : Camera
    rt_cam_board : (6,) float
        Board -> camera pose (Rodrigues rad, mm).
    q : (..., 2) float, pixels
        Pixel positions ``(u, v)``.
    x0 : (..., 2) float, optional
        Guess of their undistorted normalized coordinates (speeds up the exact inverse).

    Returns
    -------
    p : (..., 2) float, mm, board frame (z = 0)
        Intersection of each pixel's ray with the board plane; NaN where the ray misses it
        (behind the camera) or the distortion cannot be inverted.
    J : (..., 2, 2) float, mm per pixel
        ``J[..., i, j] = d p_i / d q_j``.
    """
    q = np.asarray(q, float)
    R = R_from_r(np.asarray(rt_cam_board, float)[:3])
    H = np.column_stack([R[:, 0], R[:, 1], np.asarray(rt_cam_board, float)[3:6]])
    Hi = np.linalg.inv(H)
    fn = _plane_map_lib()
    if fn is not None and q.shape[-1:] == (2,) and len(camera.dist) <= 12:
        # the same operations compiled, in one pass over the pixels (bit for bit;
        # tests/detect/test_refine.py compares them)
        import ctypes

        from ..camera import UNDISTORT_ITERATIONS, UNDISTORT_TOL, distortion_coefficients_12

        dp = ctypes.POINTER(ctypes.c_double)
        flat = np.ascontiguousarray(q.reshape(-1, 2))
        guess = None if x0 is None else \
            np.ascontiguousarray(np.broadcast_to(np.asarray(x0, float), q.shape).reshape(-1, 2))
        K = camera.K
        k5 = np.array([K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]])
        d12 = distortion_coefficients_12(camera.dist)
        Hi_c, Ki = np.ascontiguousarray(Hi), np.ascontiguousarray(np.linalg.inv(K[:2, :2]))
        p, J = np.empty_like(flat), np.empty((len(flat), 2, 2))
        fn(len(flat), flat.ctypes.data_as(dp), None if guess is None else guess.ctypes.data_as(dp),
           k5.ctypes.data_as(dp), d12.ctypes.data_as(dp), int(not np.any(camera.dist)), UNDISTORT_ITERATIONS,
           UNDISTORT_TOL,
           Hi_c.ctypes.data_as(dp), Ki.ctypes.data_as(dp), p.ctypes.data_as(dp), J.ctypes.data_as(dp))
        return p.reshape(q.shape), J.reshape(q.shape[:-1] + (2, 2))
    return _board_plane_map_numpy(camera, Hi, q, x0)


def _plane_map_lib():
    """The compiled :func:`board_plane_map` (``runecal/_native/_chordink.c``) or None."""
    import ctypes

    from .._native.loader import CHORDINK

    dp = ctypes.POINTER(ctypes.c_double)
    return CHORDINK.function("runecal_board_plane_map", [ctypes.c_int64] + [dp] * 4
                             + [ctypes.c_int, ctypes.c_int64, ctypes.c_double] + [dp] * 4)


def _board_plane_map_numpy(camera: Camera, Hi: np.ndarray, q: np.ndarray, x0: np.ndarray | None):
    """numpy implementation of :func:`board_plane_map` (the reference); ``Hi`` the inverse of
    the pose's plane homography ``[r1 r2 t]``."""
    xy = camera.unproject(q, x0=x0)  # undistorted normalized
    _, Jd = distort_normalized(xy, camera.dist, jacobian=True)  # d xy_d / d xy
    w0 = Hi[0, 0] * xy[..., 0] + Hi[0, 1] * xy[..., 1] + Hi[0, 2]
    w1 = Hi[1, 0] * xy[..., 0] + Hi[1, 1] * xy[..., 1] + Hi[1, 2]
    w2 = Hi[2, 0] * xy[..., 0] + Hi[2, 1] * xy[..., 1] + Hi[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        iw = np.where(w2 > 0, 1.0 / w2, np.nan)  # w2 = 1 / depth: the plane is in front
    X, Y = w0 * iw, w1 * iw
    # d(X, Y)/d(x, y) of the homography, then through the inverse distortion and K
    Jh = np.empty(q.shape[:-1] + (2, 2))
    Jh[..., 0, 0] = (Hi[0, 0] - X * Hi[2, 0]) * iw
    Jh[..., 0, 1] = (Hi[0, 1] - X * Hi[2, 1]) * iw
    Jh[..., 1, 0] = (Hi[1, 0] - Y * Hi[2, 0]) * iw
    Jh[..., 1, 1] = (Hi[1, 1] - Y * Hi[2, 1]) * iw
    Jq = _mul2(_inv2(Jd), np.linalg.inv(camera.K[:2, :2]))  # d xy / d q
    return np.stack([X, Y], -1), _mul2(Jh, Jq)


def _mul2(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` of (..., 2, 2) matrices (broadcasting), element by element (numpy's batched
    matmul is several times slower on 2 x 2 blocks)."""
    a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    e, f, g, h = B[..., 0, 0], B[..., 0, 1], B[..., 1, 0], B[..., 1, 1]
    out = np.empty(np.broadcast_shapes(A.shape, B.shape))
    out[..., 0, 0] = a * e + b * g
    out[..., 0, 1] = a * f + b * h
    out[..., 1, 0] = c * e + d * g
    out[..., 1, 1] = c * f + d * h
    return out


def _inv2(A: np.ndarray) -> np.ndarray:
    """Inverses of (..., 2, 2) matrices in closed form (NaN where singular)."""
    a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    det = a * d - b * c
    with np.errstate(divide="ignore", invalid="ignore"):
        idet = np.where(det != 0, 1.0 / np.where(det != 0, det, 1.0), np.nan)
    out = np.empty(A.shape)
    out[..., 0, 0] = d * idet
    out[..., 0, 1] = -b * idet
    out[..., 1, 0] = -c * idet
    out[..., 1, 1] = a * idet
    return out


def _poly_terms(u: np.ndarray, v: np.ndarray, degree: int) -> np.ndarray:
    """(len(u), T) monomials u^i v^j, i + j <= degree."""
    return np.stack([u ** i * v ** j for i in range(degree + 1) for j in range(degree + 1 - i)], axis=-1)


def illumination_field(xy: np.ndarray, level: np.ndarray, degree: int, size: tuple[int, int],
                       rounds: int = 3, k: float = 3.0):
    """A smooth illumination field over the image, fitted to the paper levels at points.

    Parameters
    ----------
    xy : (N, 2) float, pixels
        Where the levels were measured (the dots' predicted centres).
    level : (N,) float, grey levels (linear light)
        Paper level around each dot (NaN: none).
    degree : int
        Degree of the polynomial in ``(u - W/2) / W, (v - H/2) / W``.
    size : (W, H)
    rounds, k : int, float
        Iteratively re-weighted fit: levels more than ``k`` robust sigmas off the field are
        dropped (a neighbour's ink, clutter, a highlight).

    Returns
    -------
    callable or None
        ``field(u, v) -> level`` (arrays of pixel coordinates), or None when fewer than
        :data:`FLAT_FIELD_MIN_DOTS_PER_TERM` levels per term are known or the fit fails.
    """
    W, H = float(size[0]), float(size[1])
    xy = np.asarray(xy, float)
    level = np.asarray(level, float)
    ok = np.isfinite(level) & np.all(np.isfinite(xy), axis=1) & (level > 0)
    A = _poly_terms((xy[:, 0] - W / 2) / W, (xy[:, 1] - H / 2) / W, degree)
    if ok.sum() < FLAT_FIELD_MIN_DOTS_PER_TERM * A.shape[1]:
        return None
    use = ok.copy()
    coef = None
    for _ in range(rounds):
        coef = np.linalg.lstsq(A[use], level[use], rcond=None)[0]
        r = level - A @ coef
        s = 1.4826 * np.median(np.abs(r[ok]))
        new = ok & (np.abs(r) <= k * max(s, 1e-9))
        if new.sum() < FLAT_FIELD_MIN_DOTS_PER_TERM * A.shape[1] or np.array_equal(new, use):
            break
        use = new
    fit = A[ok] @ coef
    if not np.all(np.isfinite(coef)) or not np.all(fit > 0):
        return None
    return lambda u, v: _poly_terms((np.asarray(u, float) - W / 2) / W, (np.asarray(v, float) - H / 2) / W,
                                    degree) @ coef


def _gray(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        import cv2

        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3|4), got shape {np.shape(image)}")
    return img


def _distance(px, py, J, cx, cy, rho):
    """Signed pixel distance to the outline and its pieces, all broadcast to the sample shape.

    ``px, py`` board points (mm), ``J`` (..., 2, 2) their Jacobians, ``cx, cy, rho`` the
    circle (mm). Returns ``d, D, r, nx, ny, G, mx, my`` with ``m = J g``, ``g = J^T n``.
    """
    ex, ey = px - cx, py - cy
    r = np.hypot(ex, ey)
    r_safe = np.maximum(r, 1e-12)
    nx, ny = ex / r_safe, ey / r_safe
    gx = J[..., 0, 0] * nx + J[..., 1, 0] * ny
    gy = J[..., 0, 1] * nx + J[..., 1, 1] * ny
    G = np.maximum(np.hypot(gx, gy), 1e-300)
    D = r - rho
    mx = J[..., 0, 0] * gx + J[..., 0, 1] * gy
    my = J[..., 1, 0] * gx + J[..., 1, 1] * gy
    return D / G, D, r_safe, nx, ny, G, mx, my


def _chord_lib():
    """The compiled ``_chord_ink`` (``runecal/_native/_chordink.c``) or None.

    None when it is not built (no C compiler at install time) or ``RUNECAL_NATIVE=0``.
    """
    import ctypes

    from .._native.loader import CHORDINK

    dp = ctypes.POINTER(ctypes.c_double)
    return CHORDINK.function("runecal_chord_ink", [ctypes.c_int64] + [dp] * 10
                             + [ctypes.c_int64, dp, dp, ctypes.c_int] + [dp] * 5)


def _chord_ink(px, py, J, cx, cy, rr, sg, gh_y, gh_w, deriv: bool):
    """:func:`_chord_ink_numpy`, by the compiled kernel when it is built (same results up to
    rounding; ``tests/detect/test_refine.py`` compares them)."""
    fn = _chord_lib()
    if fn is None:
        return _chord_ink_numpy(px, py, J, cx, cy, rr, sg, gh_y, gh_w, deriv)
    import ctypes

    J = np.asarray(J, float)
    arrs = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float), J[..., 0, 0], J[..., 0, 1],
                               J[..., 1, 0], J[..., 1, 1], np.asarray(cx, float), np.asarray(cy, float),
                               np.asarray(rr, float), np.asarray(sg, float))
    shape = arrs[0].shape
    flat = [np.ascontiguousarray(a, float).ravel() for a in arrs]
    n = flat[0].size
    gy = np.ascontiguousarray(gh_y, float)
    gw = np.ascontiguousarray(gh_w, float)
    outs = [np.empty(n) for _ in range(5 if deriv else 1)]
    dp = ctypes.POINTER(ctypes.c_double)

    def ptr(a):
        return a.ctypes.data_as(dp)

    o = [ptr(a) for a in outs] + [None] * (5 - len(outs))
    fn(n, *[ptr(a) for a in flat], len(gy), ptr(gy), ptr(gw), int(bool(deriv)), *o)
    res = [a.reshape(shape) for a in outs]
    return tuple(res) if deriv else res[0]


def _chord_ink_numpy(px, py, J, cx, cy, rr, sg, gh_y, gh_w, deriv: bool):
    """Blurred ink fraction of a dot at pixels, and its derivatives (the forward model).

    The isotropic Gaussian PSF (sigma ``sg`` px) at pixel ``q`` is split into a part along the
    image normal ``n`` of the outline (``n`` along ``J^T (p - c)``) and a tangential part
    ``y``. For each Gauss-Hermite node ``y_k = sg * gh_y[k]`` the chord of the dot along ``n``
    through ``q + y_k tau`` is exact under the pixel's local affine map ``p + J dq``: the roots
    ``x_+-`` of ``|w_k + x J n|^2 = rr^2`` with ``w_k = p - c + y_k J tau``; its blurred mass is
    ``Phi(x_+ / sg) - Phi(x_- / sg)``. Unlike ``Phi(-d / sigma)`` of a straight edge this holds
    for dots of radius comparable to the blur (1-2 px in the corners of a wide-angle image).

    Parameters
    ----------
    px, py : array, mm, board frame
        Board points of the pixels.
    J : array (..., 2, 2), mm per pixel
        ``d p / d q`` at the pixels.
    cx, cy, rr : array broadcasting to ``px``, mm
        Dot centre and radius.
    sg : array broadcasting to ``px``, pixels
        Edge sigma.
    gh_y, gh_w : (K,) float
        Probabilists' Gauss-Hermite nodes and normalised weights.
    deriv : bool
        Also return the derivatives.

    Returns
    -------
    f : array
        Ink fraction in [0, 1].
    df_dcx, df_dcy, df_drr, df_dsg : arrays, only if ``deriv``
        Derivatives with respect to the centre (per mm), the radius (per mm) and the sigma
        (per px); the normal direction is held fixed (the exact integral does not depend on
        it), chord ends closer than 0.05 px to tangency have their derivatives capped.
    """
    from scipy.special import ndtr

    wx, wy = px - cx, py - cy
    J00, J01, J10, J11 = J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1]
    gu = J00 * wx + J10 * wy
    gv = J01 * wx + J11 * wy
    gn = np.hypot(gu, gv)
    has = gn > 1e-300
    nu = np.where(has, gu / np.where(has, gn, 1.0), 1.0)
    nv = np.where(has, gv / np.where(has, gn, 1.0), 0.0)
    anx, any_ = J00 * nu + J01 * nv, J10 * nu + J11 * nv  # J n, mm per px
    atx, aty = -J00 * nv + J01 * nu, -J10 * nv + J11 * nu  # J tau
    B = anx * anx + any_ * any_
    iB = 1.0 / B
    rr2 = rr * rr
    isg = 1.0 / sg
    f = 0.0
    if deriv:
        dcx = dcy = drr = dsg = 0.0
    for yk, wk in zip(gh_y, gh_w):
        y = yk * sg
        ux, uy = wx + y * atx, wy + y * aty
        Cb = ux * anx + uy * any_
        disc = Cb * Cb - B * (ux * ux + uy * uy - rr2)
        inside = disc > 0
        sq = np.sqrt(np.where(inside, disc, 0.0))
        xp, xm = (sq - Cb) * iB, (-sq - Cb) * iB
        zp, zm = xp * isg, xm * isg
        f = f + wk * np.where(inside, ndtr(zp) - ndtr(zm), 0.0)
        if not deriv:
            continue
        php = np.where(inside, np.exp(-0.5 * zp * zp), 0.0) * (wk / np.sqrt(2 * np.pi)) * isg
        phm = np.where(inside, np.exp(-0.5 * zm * zm), 0.0) * (wk / np.sqrt(2 * np.pi)) * isg
        isq = 1.0 / np.maximum(sq, 0.05 * B)
        # x_+ (sign +1) and x_- (sign -1): d x / d c = s (u + x J n) / sq, d x / d rr = s rr / sq,
        # d x / d y = -s (u + x J n) . J tau / sq
        epx, epy = ux + xp * anx, uy + xp * any_
        emx, emy = ux + xm * anx, uy + xm * any_
        dcx = dcx + (php * epx + phm * emx) * isq
        dcy = dcy + (php * epy + phm * emy) * isq
        drr = drr + (php + phm) * rr * isq
        dyp = -(epx * atx + epy * aty) * isq
        dym = (emx * atx + emy * aty) * isq
        dsg = dsg + php * (dyp * yk - zp) - phm * (dym * yk - zm)
    if not deriv:
        return f
    return f, dcx, dcy, drr, dsg


def _normal_lib():
    """The compiled ``_normal_equations`` (``runecal/_native/_chordink.c``) or None."""
    import ctypes

    from .._native.loader import CHORDINK

    dp, ip, i64 = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int64), ctypes.c_int64
    return CHORDINK.function("runecal_refine_normal", [i64, ip, i64] + [dp] * 11
                             + [i64, dp, dp, ctypes.c_double, dp, dp, dp])


def _normal_equations(rows, PX, PY, JJ, VAL, VALID, nbink, cx, cy, rho, th, counts, gh_y, gh_w,
                      huber_k: float | None):
    """:func:`_normal_equations_numpy`, by the compiled kernel when it is built (same results up
    to rounding; ``tests/detect/test_refine.py`` compares them)."""
    fn = _normal_lib()
    if fn is None:
        return _normal_equations_numpy(rows, PX, PY, JJ, VAL, VALID, nbink, cx, cy, rho, th, counts,
                                       gh_y, gh_w, huber_k)
    import ctypes

    dp = ctypes.POINTER(ctypes.c_double)
    rows = np.ascontiguousarray(rows, np.int64)
    nr, m = len(rows), PX.shape[1]
    arrs = [np.ascontiguousarray(a, float) for a in (PX, PY, JJ, VAL, VALID)]
    nb = None if nbink is None else np.ascontiguousarray(nbink, float)
    per_dot = [np.ascontiguousarray(a, float) for a in (cx, cy, rho, th, counts)]
    gy, gw = np.ascontiguousarray(gh_y, float), np.ascontiguousarray(gh_w, float)
    res, H, g = np.empty((nr, m)), np.empty((nr, _NP, _NP)), np.empty((nr, _NP))
    rc = fn(nr, rows.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)), m, *[a.ctypes.data_as(dp) for a in arrs],
            None if nb is None else nb.ctypes.data_as(dp), *[a.ctypes.data_as(dp) for a in per_dot],
            len(gy), gy.ctypes.data_as(dp), gw.ctypes.data_as(dp), -1.0 if huber_k is None else float(huber_k),
            res.ctypes.data_as(dp), H.ctypes.data_as(dp), g.ctypes.data_as(dp))
    if rc != 0:
        raise MemoryError("refine_dots: out of memory in the compiled normal equations")
    return res, H, g


def _normal_equations_numpy(rows, PX, PY, JJ, VAL, VALID, nbink, cx, cy, rho, th, counts, gh_y, gh_w,
                            huber_k: float | None):
    """One Gauss-Newton evaluation of the dot fits ``rows``: residuals, Hessian and gradient.

    Parameters
    ----------
    rows : (r,) int
        The dots (rows of the per-dot arrays) to evaluate.
    PX, PY : (n, m) float, mm
        Board points of each dot's padded pixel samples.
    JJ : (n, m, 2, 2) float, mm per pixel
        Their Jacobians ``d p / d q``.
    VAL, VALID : (n, m) float
        Grey levels of the samples, and 1 for a sample, 0 for padding.
    nbink : (r, m) float or None, grey levels
        The neighbours' blurred ink at the samples of each evaluated dot.
    cx, cy, rho : (n,) float, mm
        Nominal centres and radii.
    th : (n, 6) float
        Parameters: offset u, v (mm), radius scale, edge sigma (px), paper, step.
    counts : (n,) int
        Number of samples of each dot.
    gh_y, gh_w : (K,) float
        Gauss-Hermite nodes and normalised weights of :func:`_chord_ink`.
    huber_k : float or None
        Huber weights with threshold ``huber_k * max(1.25 mean |res|, 0.25)`` grey levels;
        None: every sample weight 1.

    Returns
    -------
    res : (r, m) float
        Residuals, image minus model (grey levels); 0 at padding.
    H : (r, 6, 6) float
        ``sum_j w_j J_j J_j^T`` of the model Jacobian ``J_j`` (undamped).
    g : (r, 6) float
        ``sum_j w_j J_j res_j``.
    """
    tr = th[rows]
    ox, oy, s, sg, Pl, A = (tr[:, j:j + 1] for j in range(_NP))
    sg = np.maximum(sg, 0.05)
    rh = rho[rows, None]
    VALr, VALIDr = VAL[rows], VALID[rows]
    f, dfo_x, dfo_y, dfr, dfs = _chord_ink(PX[rows], PY[rows], JJ[rows], cx[rows, None] + ox, cy[rows, None] + oy,
                                           s * rh, sg, gh_y, gh_w, True)
    model = Pl - A * f
    if nbink is not None:
        model = model - nbink
    res = VALr - model
    if huber_k is not None:
        ar = np.abs(res)
        scale_r = 1.25 * (ar * VALIDr).sum(1) / np.maximum(counts[rows], 1)
        kh = huber_k * np.maximum(scale_r, 0.25)[:, None]
        W = np.minimum(kh / np.maximum(ar, 1e-12), 1.0) * VALIDr
    else:
        W = VALIDr
    Jm = np.empty((len(rows), _NP, VALr.shape[1]))
    Jm[:, 0] = -A * dfo_x
    Jm[:, 1] = -A * dfo_y
    Jm[:, 2] = -A * dfr * rh
    Jm[:, 3] = -A * dfs
    Jm[:, 4] = 1.0
    Jm[:, 5] = -f
    Jw = Jm * W[:, None, :]
    return np.where(VALIDr > 0, res, 0.0), Jw @ np.swapaxes(Jm, 1, 2), (Jw * res[:, None, :]).sum(2)


def refine_dots(image, camera: Camera, rt_cam_board: np.ndarray, dot_xyz: np.ndarray, dot_radius: np.ndarray,
                params: RefineParams = RefineParams()) -> RefinedDots:
    """Localise known dots by fitting a blurred-disc model in the distorted image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3|4) array, ``image[v, u]``
        Grey levels (any dtype), encoded by ``params.response``.
    camera : Camera
        Current model (intrinsics and distortion).
    rt_cam_board : (6,) float
        Current board -> camera pose (Rodrigues rad, mm).
    dot_xyz : (N, 3) float, mm, board frame (z = 0)
        Nominal dot centres.
    dot_radius : (N,) float, mm
        Nominal dot radii.
    params : RefineParams

    Returns
    -------
    RefinedDots
        Falsy (with a reason) when no dot could be refined. Dots whose patch leaves the image,
        whose ray misses the board, or whose fit fails or lands farther than
        ``params.max_offset_px`` from the prediction are not ``ok``.

    Raises
    ------
    ValueError
        Malformed arguments.
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a runecal Camera, got {type(camera).__name__}")
    if not isinstance(params, RefineParams):
        raise TypeError(f"params must be RefineParams, got {type(params).__name__}")
    rt = np.asarray(rt_cam_board, float).ravel()
    if rt.shape != (6,) or not np.all(np.isfinite(rt)):
        raise ValueError(f"rt_cam_board must be a finite (6,) pose, got {np.shape(rt_cam_board)}")
    P3 = np.asarray(dot_xyz, float)
    if P3.ndim != 2 or P3.shape[1] != 3:
        raise ValueError(f"dot_xyz must be (N, 3), got shape {P3.shape}")
    N = len(P3)
    rho = np.broadcast_to(np.asarray(dot_radius, float).ravel(), (N,)) if np.size(dot_radius) in (1, N) else None
    if rho is None or not np.all(rho > 0):
        raise ValueError(f"dot_radius must be positive, scalar or ({N},), got shape {np.shape(dot_radius)}")
    gray = _gray(image)
    if params.response != "linear":
        from ..detect.response import linearize

        gray = linearize(gray, params.response)
    Hh, Ww = gray.shape
    out_xy = np.full((N, 2), np.nan)
    empty = dict(offset_mm=np.zeros((N, 2)), residual=np.full(N, np.nan), scale=np.full(N, np.nan),
                 sigma_px=np.full(N, np.nan), contrast=np.full(N, np.nan), n_pixels=np.zeros(N, int),
                 centre_sigma_px=np.full(N, np.nan))
    if N == 0:
        return RefinedDots(xy=out_xy, ok=np.zeros(0, bool), reason="no dots", **empty)
    c = P3[:, :2].copy()

    # -- patches: predicted centre and outline size from the map's Jacobian at the centre ----
    q0 = camera.project_board(rt, P3)
    fin = np.all(np.isfinite(q0), 1)
    q0s = np.where(fin[:, None], q0, 0.0)
    pc = transform_points(rt, P3)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = pc[:, :2] / pc[:, 2:3]  # the centres' undistorted normalized coordinates, exactly
    p0, J0 = board_plane_map(camera, rt, q0s, x0=xc)
    fin &= np.all(np.isfinite(p0), 1) & np.all(np.isfinite(J0), axis=(1, 2))
    J0 = np.where(fin[:, None, None], J0, np.eye(2))
    A0 = np.linalg.inv(J0)  # pixels per mm at the centre
    a_px = rho * np.linalg.svd(A0, compute_uv=False)[:, 0]  # semi-major axis, pixels
    half = np.ceil(a_px + params.margin_px + 1.0).astype(int)
    u0, v0 = np.rint(q0s[:, 0]).astype(int), np.rint(q0s[:, 1]).astype(int)
    inside = fin & (u0 - half >= 0) & (v0 - half >= 0) & (u0 + half <= Ww - 1) & (v0 + half <= Hh - 1)
    reasons: dict[str, int] = {}

    def fail(mask, why):
        n_ = int(mask.sum())
        if n_:
            reasons[why] = reasons.get(why, 0) + n_

    fail(~fin, "not in front of the camera")
    fail(fin & ~inside, "patch leaves the image")
    idx = np.flatnonzero(inside)
    if len(idx) == 0:
        return RefinedDots(xy=out_xy, ok=np.zeros(N, bool), reason=_reason(reasons), **empty)
    n = len(idx)
    Hm = int(half[idx].max())
    g = np.arange(-Hm, Hm + 1)
    du, dv = np.meshgrid(g, g)
    du, dv = du.ravel(), dv.ravel()
    U = u0[idx, None] + du[None]
    V = v0[idx, None] + dv[None]
    in_box = (np.abs(du)[None] <= half[idx, None]) & (np.abs(dv)[None] <= half[idx, None])
    # board points and Jacobians of the box pixels (once per patch)
    qb = np.stack([U[in_box], V[in_box]], -1).astype(float)
    # start the exact inverse distortion of the box pixels from their centre's, moved by the
    # local inverse Jacobian (Newton then needs ~2 iterations instead of ~8)
    cid = np.nonzero(in_box)[0]  # the dot (row of idx) of each box pixel
    _, Jd0 = distort_normalized(xc[idx], camera.dist, jacobian=True)
    Jq0 = _mul2(_inv2(Jd0), np.linalg.inv(camera.K[:2, :2]))
    Jc, dq = Jq0[cid], qb - q0s[idx][cid]
    x0b = xc[idx][cid] + np.stack([Jc[:, 0, 0] * dq[:, 0] + Jc[:, 0, 1] * dq[:, 1],
                                   Jc[:, 1, 0] * dq[:, 0] + Jc[:, 1, 1] * dq[:, 1]], -1)
    pb, Jb = board_plane_map(camera, rt, qb, x0=x0b)
    okb = np.all(np.isfinite(pb), 1) & np.all(np.isfinite(Jb), axis=(1, 2))
    dpred = _distance(pb[:, 0], pb[:, 1], Jb, c[idx][cid, 0], c[idx][cid, 1], rho[idx][cid])[0]
    keep = okb & (dpred < params.margin_px)
    cid, pb, Jb = cid[keep], pb[keep], Jb[keep]
    pix_u, pix_v = U[in_box][keep], V[in_box][keep]
    counts = np.bincount(cid, minlength=n)
    m = int(counts.max())
    starts = np.cumsum(counts) - counts
    col = np.arange(len(cid)) - starts[cid]
    PX, PY = np.zeros((n, m)), np.zeros((n, m))
    JJ = np.tile(np.eye(2), (n, m, 1, 1))
    VAL, VALID = np.zeros((n, m)), np.zeros((n, m))
    PX[cid, col], PY[cid, col] = pb[:, 0], pb[:, 1]
    JJ[cid, col] = Jb
    VAL[cid, col] = gray[pix_v, pix_u].astype(float)
    VALID[cid, col] = 1.0
    vb = VALID > 0
    cxi, cyi, rhoi = c[idx, 0:1], c[idx, 1:2], rho[idx, None]

    # -- neighbours whose outline can reach a patch (nearest first) --------------------------
    k = params.max_neighbours if params.neighbours and n > 1 else 0
    NB = np.zeros((n, 0), int)
    if k:
        from ..detect.neighbours import nearest_within

        # the k nearest dots within the largest reach (the others cannot reach a patch)
        dist, nb = nearest_within(q0s[idx], k, (half[idx].max() + a_px[idx].max() + params.margin_px) * np.sqrt(2))
        reach = half[idx, None] + a_px[idx][np.maximum(nb, 0)] + params.margin_px
        NB = np.where((nb >= 0) & (dist <= reach * np.sqrt(2)), nb, -1)
        keep_cols = np.any(NB >= 0, axis=0)
        NB = NB[:, keep_cols]

    # -- initial levels: paper outside, ink inside -------------------------------------------
    d0 = _distance(PX, PY, JJ, cxi, cyi, rhoi)[0]
    out_m = (d0 > 1.5) & vb
    in_m = (d0 < -1.0) & vb
    has_o, has_i = out_m.any(1), in_m.any(1)
    with np.errstate(invalid="ignore"):
        paper = np.where(has_o, np.nanmedian(np.where(out_m, VAL, np.nan), axis=1) if has_o.any() else 0.0,
                         np.where(vb, VAL, -np.inf).max(1))
        ink = np.where(has_i, np.where(in_m, VAL, np.inf).min(1), np.where(vb, VAL, np.inf).min(1))
    if params.flat_field:
        # the light on the sheet divided out of each patch, relative to the dot's centre
        field = illumination_field(q0s[idx], np.where(has_o, paper, np.nan), params.flat_field, (Ww, Hh))
        if field is not None:
            Ldot = field(q0s[idx, 0], q0s[idx, 1])
            Lpix = field(pix_u, pix_v)
            good_l = (Lpix > 0) & (Ldot[cid] > 0)
            VAL[cid, col] = np.where(good_l, VAL[cid, col] * (Ldot[cid] / np.where(good_l, Lpix, 1.0)),
                                     VAL[cid, col])
    th = np.zeros((n, _NP))
    th[:, 2] = 1.0
    th[:, 3] = params.sigma0_px
    th[:, 4] = paper
    th[:, 5] = paper - ink
    # neighbour pairs: sample (row i, column) of dot i reached by the blurred ink of dot j
    pr_i = pr_c = pr_j = np.zeros(0, int)
    if NB.shape[1]:
        li, lc, lj = [], [], []
        PU, PV = np.zeros((n, m)), np.zeros((n, m))
        PU[cid, col], PV[cid, col] = pix_u, pix_v
        qi, ai = q0s[idx], a_px[idx]
        for col_j in range(NB.shape[1]):
            jj = NB[:, col_j]
            has = jj >= 0
            js = np.where(has, jj, 0)
            # pixels that can be within margin_px of dot j's outline: a conservative disc around
            # its predicted centre (semi-major axis + margin, 20 % + 1 px of slack) first, the
            # exact distance only there
            reach = (1.2 * ai[js] + params.margin_px + 1.0)[:, None]
            near = vb & has[:, None] & (np.hypot(PU - qi[js, 0:1], PV - qi[js, 1:2]) < reach)
            ii, cc = np.nonzero(near)
            if len(ii):
                jn = js[ii]
                dj = _distance(PX[ii, cc], PY[ii, cc], JJ[ii, cc], c[idx][jn, 0], c[idx][jn, 1], rho[idx][jn])[0]
                hit = dj < params.margin_px
                ii, cc = ii[hit], cc[hit]
            li.append(ii), lc.append(cc), lj.append(js[ii])
        pr_i, pr_c, pr_j = (np.concatenate(z) for z in (li, lc, lj))
    # the pairs' samples, gathered once
    pr_px, pr_py, pr_J = PX[pr_i, pr_c], PY[pr_i, pr_c], JJ[pr_i, pr_c]
    gh_y, gh_w = np.polynomial.hermite_e.hermegauss(params.tangent_nodes)
    gh_w = gh_w / gh_w.sum()
    lam = 1e-4
    eye = np.eye(_NP)
    active = np.ones(n, bool)
    okfit = counts >= 4 * _NP
    fail_local = np.zeros(n, bool)
    R = np.zeros((n, m))
    cov_px = np.full((n, 2, 2), np.nan)
    cxy = c[idx]
    rho_i = rho[idx]
    for it in range(params.iterations):
        # only the dots still moving are evaluated (a frozen dot keeps its last residuals and
        # covariance; as a neighbour it contributes with its final parameters)
        rows = np.flatnonzero(active)
        if len(rows) == 0:
            break
        tr = th[rows]
        nbink = None
        if len(pr_i):
            pos = np.full(n, -1)
            pos[rows] = np.arange(len(rows))
            sel = pos[pr_i] >= 0
            if sel.any():
                qi, qc, qj = pr_i[sel], pr_c[sel], pr_j[sel]
                t = th[qj]
                fj = _chord_ink(pr_px[sel], pr_py[sel], pr_J[sel], cxy[qj, 0] + t[:, 0],
                                cxy[qj, 1] + t[:, 1], t[:, 2] * rho_i[qj], np.maximum(t[:, 3], 0.05),
                                gh_y, gh_w, False)
                nbink = np.bincount(pos[qi] * m + qc, t[:, 5] * fj, len(rows) * m).reshape(len(rows), m)
        res, Hs, gs = _normal_equations(rows, PX, PY, JJ, VAL, VALID, nbink, cxy[:, 0], cxy[:, 1], rho_i, th,
                                        counts, gh_y, gh_w, params.huber_k if it >= 1 else None)
        R[rows] = res
        dg = np.einsum("nii->ni", Hs)
        Hs = Hs + lam * dg[:, :, None] * eye + 1e-12 * eye * np.maximum(dg.max(1), 1e-300)[:, None, None]
        good = np.all(np.isfinite(Hs), axis=(1, 2)) & np.all(np.isfinite(gs), 1) & (dg[:, 0] > 0) & okfit[rows]
        Hs[~good] = eye
        gs[~good] = 0.0
        step = np.linalg.solve(Hs, gs[..., None])[..., 0]
        # centre covariance (pixels^2 per unit noise variance) from this evaluation's Hessian
        Ci = np.linalg.inv(Hs)[:, :2, :2]
        A0r = A0[idx][rows]
        cov_px[rows] = A0r @ Ci @ np.swapaxes(A0r, 1, 2)
        spx = np.einsum("nij,nj->ni", A0r, step[:, :2])
        sn = np.hypot(spx[:, 0], spx[:, 1])
        big = sn > 1.0
        step[big] *= (1.0 / sn[big])[:, None]
        step[:, 2] = np.clip(step[:, 2], -0.1, 0.1)
        step[:, 3] = np.clip(step[:, 3], -0.5 * tr[:, 3], 0.5 * tr[:, 3])
        fail_local[rows] |= ~good
        th[rows] += step
        if it >= 1:
            active[rows] = ~(sn < params.tol_px) & good
        else:
            active[rows] = good
    # -- outputs and checks --------------------------------------------------------------------
    off = th[:, :2]
    xy = camera.project_board(rt, np.column_stack([c[idx] + off, np.zeros(n)]))
    off_px = np.hypot(*np.einsum("nij,nj->ni", A0[idx], off).T)
    contrast = th[:, 5]
    rms_gl = np.sqrt((R * R * VALID).sum(1) / np.maximum(counts, 1))
    rms = rms_gl / np.maximum(np.abs(contrast), 1e-12)
    # 1-sigma centre error: sqrt of the mean eigenvalue of the centre covariance, with the
    # fit's own noise (RMS residual, degrees-of-freedom corrected)
    noise2 = rms_gl ** 2 * counts / np.maximum(counts - _NP, 1)
    csig = np.sqrt(0.5 * np.abs(np.trace(cov_px, axis1=1, axis2=2)) * noise2)
    lo_s, hi_s = params.sigma_range_px
    lo_k, hi_k = params.scale_range
    checks = [
        (~okfit, "too few pixels"),
        (fail_local, "singular fit"),
        (~np.all(np.isfinite(th), 1) | ~np.all(np.isfinite(xy), 1), "fit diverged"),
        (contrast < params.min_contrast, f"contrast < {params.min_contrast:g} grey levels"),
        ((th[:, 3] < lo_s) | (th[:, 3] > hi_s), f"edge sigma outside {lo_s:g}..{hi_s:g} px"),
        ((th[:, 2] < lo_k) | (th[:, 2] > hi_k), f"radius scale outside {lo_k:g}..{hi_k:g}"),
        (off_px > params.max_offset_px, f"centre moved > {params.max_offset_px:g} px from the prediction"),
        (~(rms <= params.max_residual), f"residual > {params.max_residual:g} of the contrast"),
    ]
    bad = np.zeros(n, bool)
    for mask, why in checks:
        fail(mask & ~bad, why)
        bad |= mask
    ok = np.zeros(N, bool)
    ok[idx] = ~bad
    out_xy[idx] = np.where(bad[:, None], np.nan, xy)
    offset = np.zeros((N, 2))
    offset[idx] = off
    full = lambda a, fill=np.nan: (lambda o: (o.__setitem__(idx, a), o)[1])(np.full(N, fill, dtype=float))  # noqa: E731
    npx = np.zeros(N, int)
    npx[idx] = counts
    return RefinedDots(xy=out_xy, offset_mm=offset, residual=full(rms), ok=ok, scale=full(th[:, 2]),
                       sigma_px=full(th[:, 3]), contrast=full(contrast), n_pixels=npx,
                       centre_sigma_px=full(csig), reason=_reason(reasons))


def _reason(reasons: dict[str, int]) -> str:
    return "; ".join(f"{v} dot{'s' if v != 1 else ''}: {k}" for k, v in reasons.items())
