"""Detector stage 6: dot centres for calibration, and their re-localisation.

Under perspective the centre of the ellipse that images a circle is NOT the image of the
circle's centre (the "perspective bias", up to a few tenths of a pixel for tilted dots). Given
the plane's orientation the true image of the centre follows exactly from the conic:

*Derivation.* In the board plane the centre ``c`` of a circle ``Q`` is the pole of the line at
infinity ``l_inf``: ``c ~ Q^-1 l_inf`` ([3] sec. 2.8.1; for ``Q = diag(1, 1, -r^2)`` and
``l_inf = (0, 0, 1)`` this gives ``(0, 0, 1)``). A homography ``H`` (board plane -> undistorted
pixels) maps points as ``q = H x``, conics as ``C = H^-T Q H^-1`` and lines as
``l = H^-T l_b``, so pole-polar relations are preserved: the image of the centre is the pole of
the image of ``l_inf`` with respect to the image conic, ``q_c ~ C^-1 l_v``. The image of the
plane's line at infinity is its vanishing line ``l_v = K^-T n`` ([3] eqn. 8.16; ``n`` the
plane normal in the camera frame: a direction ``d`` in the plane, ``n . d = 0``, images to
``q = K d``, so ``(K^-T n) . q = 0``). Only the orientation of the plane is needed, not its
distance; the sign of ``n`` does not matter.

With lens distortion the image of a circle is not a conic. :func:`correct_centers` samples each
fitted ellipse, undistorts the samples, re-fits a conic in undistorted pixels (where it is a
true conic again), applies the pole construction there and maps the point back through the
distortion. :func:`relocalize` goes further for the calibration loop: it re-fits each dot's
dual conic directly in undistorted coordinates, moving each band pixel and its gradient through
the undistortion map (positions by the exact inverse, gradients by the inverse-transpose of its
Jacobian).

Symbols: ``N`` dots. Pixels follow docs/conventions.md.

References
----------
.. [1] F. Bergamasco et al., "An Accurate and Robust Artificial Marker based on Cyclic Codes",
   IEEE PAMI 38(12), 2016.
.. [2] J.-N. Ouellet, P. Hebert, "Precise ellipse estimation without contour point
   extraction", Machine Vision and Applications 21(1), 2009.
.. [3] R. Hartley, A. Zisserman, "Multiple View Geometry", 2nd ed.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera, R_from_r, distort_normalized, undistort_normalized
from .conics import ellipse_from_conic, fit_conic_points, sample_ellipse
from .ellipses import (EllipseParams, Ellipses, _band_samples, _gray_native, _perimeter,
                       _refine_core, find_ellipses, fit_edge_model)

__all__ = ["circle_center_image", "correct_centers", "undistort_conics", "relocalize"]


def _rotation(pose) -> np.ndarray:
    """R_cam_board (3, 3) from a (6,) rt, a (4, 3) Rt or a (3, 3) R."""
    p = np.asarray(pose, float)
    if p.shape == (6,):
        return R_from_r(p[:3])
    if p.shape == (4, 3):
        return p[:3]
    if p.shape == (3, 3):
        return p
    raise ValueError(f"pose must be rt_cam_board (6,), Rt_cam_board (4, 3) or R_cam_board (3, 3), "
                     f"got shape {p.shape}")


def circle_center_image(conic: np.ndarray, K: np.ndarray, n_cam: np.ndarray) -> np.ndarray:
    """Image of the centre of a circle from its (undistorted) conic and its plane's normal.

    ``q_c ~ C^-1 l_v`` with the vanishing line ``l_v = K^-T n_cam`` (derivation in the module
    docstring).

    Parameters
    ----------
    conic : (3, 3) or (N, 3, 3) float
        Conic(s) in undistorted pixels (any scale and sign).
    K : (3, 3) float
        Camera matrix, pixels.
    n_cam : (3,) or (N, 3) float
        Normal of the circle's plane in the camera frame (any length, either sign); for board
        dots, the third column of ``R_cam_board``.

    Returns
    -------
    q : (2,) or (N, 2) float, undistorted pixels
        NaN where the pole is at infinity (the circle's plane contains the optical centre).
    """
    C = np.asarray(conic, float)
    single = C.ndim == 2
    C = C.reshape(-1, 3, 3)
    K = np.asarray(K, float)
    if K.shape != (3, 3):
        raise ValueError(f"K must be (3, 3), got {K.shape}")
    n = np.broadcast_to(np.asarray(n_cam, float).reshape(-1, 3), (len(C), 3))
    lv = np.linalg.solve(K.T, n.T).T  # l_v = K^-T n
    # scale conics for conditioning before solving C x = l_v
    s = np.linalg.norm(C, axis=(1, 2))
    Cs = C / np.where(s > 0, s, 1.0)[:, None, None]
    with np.errstate(all="ignore"):
        bad = ~np.all(np.isfinite(Cs), axis=(1, 2))
        Cs[bad] = np.eye(3)
        x = np.linalg.solve(Cs, lv[..., None])[..., 0]
        q = x[:, :2] / np.where(np.abs(x[:, 2:]) > 1e-300, x[:, 2:], np.nan)
    q[bad] = np.nan
    return q[0] if single else q


def undistort_conics(conic: np.ndarray, camera: Camera, n_samples: int = 8) -> np.ndarray:
    """Carry pixel conics (ellipses) of the distorted image to undistorted pixels.

    Each ellipse is sampled at ``n_samples`` points, the points are undistorted exactly
    (``camera.undistort_pixels``) and a conic is fitted to them (Hartley-normalised algebraic
    fit). The local non-affine part of the distortion over a dot (second order, ~1e-3 px for a
    10 px dot with k1 = -0.1) makes the undistorted curve not exactly a conic; its second
    harmonic does not move the fitted centre to first order: 8 samples gave the same projected
    centres as 48 to 1.6e-10 px (16 samples: 1.8e-10 px; 8 strong-lens A4 board views, k1 = -0.35,
    and a ten-tag RUNE-129 board, k1 = -0.08), the compiled chain in 0.7x the time of 16.

    Parameters
    ----------
    conic : (N, 3, 3) float, distorted pixels
    camera : Camera

    Returns
    -------
    conic_u : (N, 3, 3) float, undistorted pixels (NaN where undistortion failed)
    """
    conic = np.asarray(conic, float).reshape(-1, 3, 3)
    if not np.any(camera.dist):
        return conic.copy()
    center, axes, angle = ellipse_from_conic(conic)
    q = sample_ellipse(center, axes, angle, n_samples)
    # exact inverse of every sample, started from the first-order guess at the dot's centre
    # (x_c + J^-1 (q_d - q_dc) in normalised coordinates, J the distortion's Jacobian at the
    # centre's exact inverse x_c): the same result in two or three Newton steps instead of ~6
    qn = camera.pixel_to_normalized(q.reshape(-1, 2)).reshape(q.shape)
    cn = camera.pixel_to_normalized(center)
    xc = undistort_normalized(cn, camera.dist)
    _, J = distort_normalized(np.where(np.isfinite(xc), xc, cn), camera.dist, jacobian=True)
    det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
    du, dv = qn[..., 0] - cn[:, :1], qn[..., 1] - cn[:, 1:]
    with np.errstate(all="ignore"):
        guess = np.stack([xc[:, :1] + (J[:, 1:2, 1] * du - J[:, 0:1, 1] * dv) / det[:, None],
                          xc[:, 1:] + (J[:, 0:1, 0] * dv - J[:, 1:2, 0] * du) / det[:, None]], -1)
    xu = undistort_normalized(qn.reshape(-1, 2), camera.dist, x0=guess.reshape(-1, 2))
    qu = camera.normalized_to_pixel(xu).reshape(q.shape)
    bad = ~np.all(np.isfinite(qu), axis=(1, 2))
    qu[bad] = sample_ellipse(np.zeros((1, 2)), np.ones((1, 2)), np.zeros(1), n_samples)[0]
    out = fit_conic_points(qu)
    out[bad] = np.nan
    return out


def _project_undistorted(camera: Camera, q_u: np.ndarray) -> np.ndarray:
    """Undistorted pixels (N, 2) -> distorted pixels through the ray (x, y, 1)."""
    Kinv = np.linalg.inv(camera.K)
    xy = (np.concatenate([q_u, np.ones((len(q_u), 1))], 1) @ Kinv.T)
    return camera.project(xy / xy[:, 2:])


def correct_centers(ellipses: Ellipses, camera: Camera, pose) -> np.ndarray:
    """Bias-corrected projected circle centres of dots on the board plane.

    For each dot: its conic is carried to undistorted pixels (:func:`undistort_conics`), the
    image of the circle's centre is the pole of the board's vanishing line
    (:func:`circle_center_image`, with ``n_cam = R_cam_board[:, 2]``), and that point is mapped
    back through the lens (``camera.project`` of its ray).

    Parameters
    ----------
    ellipses : Ellipses
        Dots in the (distorted) image.
    camera : Camera
        Current camera model.
    pose : (6,) rt_cam_board, (4, 3) Rt_cam_board or (3, 3) R_cam_board
        Board -> camera pose (only the rotation is used).

    Returns
    -------
    xy : (N, 2) float, distorted pixels
        Projected circle centres (``xy`` in JSON); ``ellipses.center`` is the ellipse centre
        (``xy_ellipse``). NaN where a conic was invalid.
    """
    if not isinstance(ellipses, Ellipses):
        raise ValueError(f"ellipses must be an Ellipses, got {type(ellipses).__name__}")
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be a runecal Camera, got {type(camera).__name__}")
    R = _rotation(pose)
    if len(ellipses) == 0:
        return np.zeros((0, 2))
    if not np.any(camera.dist):
        return circle_center_image(ellipses.conic, camera.K, R[:, 2])
    fn = _centres_lib()
    if fn is not None and len(camera.dist) <= 12 and abs(camera.K[1, 0]) + abs(camera.K[2, 0]) \
            + abs(camera.K[2, 1]) == 0 and camera.K[2, 2] == 1:
        # the same chain per dot, compiled (tests/detect/test_centers.py compares them)
        return _correct_centers_native(fn, ellipses.conic, camera, R[:, 2])
    Cu = undistort_conics(ellipses.conic, camera)
    qu = circle_center_image(Cu, camera.K, R[:, 2])
    return _project_undistorted(camera, qu)


def _centres_lib():
    import ctypes

    from ..kernels import symbol

    dp, i64 = ctypes.POINTER(ctypes.c_double), ctypes.c_int64
    return symbol("runecal.detect._chordink", "runecal_circle_centres",
                  [i64, dp, dp, dp, dp, dp, dp, i64, i64, ctypes.c_double, dp, dp])


def _correct_centers_native(fn, conic: np.ndarray, camera: Camera, n_cam: np.ndarray,
                            n_samples: int = 8, with_conics: bool = False):
    """:func:`correct_centers` by the compiled kernel (``runecal_circle_centres`` in
    ``_chordink.c``): per dot the same steps as :func:`undistort_conics`,
    :func:`circle_center_image` and :func:`_project_undistorted`. Returns ``xy (N, 2)`` and, with
    ``with_conics``, the undistorted conics ``(N, 3, 3)`` too."""
    import ctypes

    from ..camera import _full_dist

    dp = ctypes.POINTER(ctypes.c_double)
    center, axes, angle = (np.ascontiguousarray(a, float) for a in ellipse_from_conic(conic))
    K = np.ascontiguousarray(camera.K, float)
    d12 = np.ascontiguousarray(_full_dist(np.asarray(camera.dist, float).ravel()))
    n = np.ascontiguousarray(n_cam, float)
    out = np.empty((len(center), 2))
    Cu = np.empty((len(center), 3, 3)) if with_conics else None
    fn(len(center), center.ctypes.data_as(dp), axes.ctypes.data_as(dp), angle.ctypes.data_as(dp),
       K.ctypes.data_as(dp), d12.ctypes.data_as(dp), n.ctypes.data_as(dp), int(n_samples), 20, 1e-14,
       out.ctypes.data_as(dp), Cu.ctypes.data_as(dp) if with_conics else None)
    return (out, Cu) if with_conics else out


def _undistort_samples(camera: Camera, xy: np.ndarray, grad: np.ndarray):
    """Move pixel positions and gradients to undistorted pixels.

    Positions: exact inverse of the distortion. Gradients: with ``J = d q_d / d q_u`` (pixel
    Jacobian of the distortion at the undistorted point), ``grad_u = J^T grad_d`` (chain
    rule), and the normal of a level line transforms the same way.
    """
    xn = camera.unproject(xy)  # undistorted normalised
    _, Jd = distort_normalized(xn, camera.dist, jacobian=True)  # d xy_d / d xy
    K2 = camera.K[:2, :2]
    K2inv = np.linalg.inv(K2)
    J = K2 @ Jd @ K2inv  # d q_d / d q_u, (S, 2, 2)
    g_u = np.einsum("sji,sj->si", J, grad)
    q_u = camera.normalized_to_pixel(xn)
    return q_u, g_u


def _find_near(gray: np.ndarray, q: np.ndarray, reach: np.ndarray, params: EllipseParams) -> Ellipses:
    """Stages 1-2 (dual conic only) on the crop of ``gray`` that holds the predicted dots.

    The crop is the bounding box of ``q`` (M, 2) distorted pixels, grown by ``reach`` (M,)
    pixels and by the threshold's half-window plus the refinement band, so that every
    candidate within ``reach`` of a prediction sees the same threshold context as in the
    whole image (even offsets keep the 2x downscale of stage 1 aligned). The result is in
    whole-image pixels. When the crop would cover most of the image the whole image is used.
    """
    from dataclasses import replace

    h, w = gray.shape
    # the dual conic only gives the start and the band of the edge-model fit that follows (which
    # applies max_residual_px itself), and it is ~2x noisier on crowded, thin dots: twice the
    # residual is allowed here so that it does not drop dots the edge model keeps
    # (stage-2 failures are not kept here: the dots relocalize can use are the fitted ones)
    quick = replace(params, model_fit=False, max_residual_px=2 * params.max_residual_px,
                    keep_unrefined=False) \
        if params.model_fit else replace(params, keep_unrefined=False)
    if len(q) == 0:
        return Ellipses.empty("no finite prediction")
    margin = int(params.block_size_px) // 2 + params.band_px + 4
    lo = np.floor(np.min(q - reach[:, None], 0) - margin)
    hi = np.ceil(np.max(q + reach[:, None], 0) + margin)
    u0, v0 = (max(int(x) // 2 * 2, 0) for x in lo)
    u1, v1 = min(int(hi[0]) + 1, w), min(int(hi[1]) + 1, h)
    if u1 <= u0 or v1 <= v0:
        return Ellipses.empty("predictions outside the image")
    if (u1 - u0) * (v1 - v0) > 0.6 * w * h:
        return find_ellipses(gray, quick)
    found = find_ellipses(gray[v0:v1, u0:u1], quick)
    if not found:
        return found
    # crop -> image pixels: q_crop = q - (u0, v0), so C = T^T C_crop T, T = [[1,0,-u0],[0,1,-v0],[0,0,1]]
    T = np.array([[1.0, 0.0, -u0], [0.0, 1.0, -v0], [0.0, 0.0, 1.0]])
    return Ellipses.from_conics(T.T @ found.conic @ T, found.residual, found.contrast,
                                found.n_edge, found.polarity)


def relocalize(image, camera: Camera, approx_xy: np.ndarray, approx_radius_px: np.ndarray, pose,
               params: EllipseParams = EllipseParams(), max_match_px: float | None = None):
    """Re-localise known dots in the distortion-corrected neighbourhood (calibration loop).

    1. Candidates near ``approx_xy`` are found with :func:`find_ellipses` (stage 1 and the
       dual-conic stage 2, in the distorted image, on the crop that holds the predictions
       plus the threshold's window: no whole-image detection), matched to the nearest
       approximate position within ``max_match_px`` (default ``max(3, approx_radius_px)``)
       with a radius within a factor 2.
    2. Each matched dot's band pixels are moved to undistorted pixels with the current model
       (:func:`_undistort_samples`), where the dot is a true conic again, and the
       blurred-edge model (:func:`runecal.detect.ellipses.fit_edge_model`, neighbours
       modelled) is re-fitted there; with ``params.model_fit=False`` the dual conic [2] is
       re-fitted from the moved Scharr gradients instead.
    3. The perspective bias is removed with the current pose (:func:`circle_center_image`),
       and the point is mapped back through the distortion.

    Parameters
    ----------
    image : (H, W) or (H, W, 3|4) array
    camera : Camera
        Current model (intrinsics and distortion).
    approx_xy : (N, 2) float, distorted pixels
        Predicted dot positions (e.g. projections with the current model).
    approx_radius_px : (N,) float, pixels
        Predicted dot radii (semi-major axis is fine).
    pose : (6,) rt_cam_board, (4, 3) Rt_cam_board or (3, 3) R_cam_board
    params : EllipseParams
    max_match_px : float, optional, pixels

    Returns
    -------
    xy : (N, 2) float, distorted pixels
        Bias-corrected projected centres (NaN where not ``ok``).
    xy_ellipse : (N, 2) float, distorted pixels
        Ellipse centres in the distorted image (stage 2), NaN where not found. With
        ``params.model_fit`` the centre of the edge model fitted in undistorted pixels,
        mapped back through the lens.
    residual : (N,) float, pixels
        Residual of the undistorted re-fit (as :attr:`Ellipses.residual`).
    ok : (N,) bool
    """
    from scipy.spatial import cKDTree

    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be a runecal Camera, got {type(camera).__name__}")
    approx_xy = np.asarray(approx_xy, float).reshape(-1, 2)
    rad = np.broadcast_to(np.asarray(approx_radius_px, float).ravel(), (len(approx_xy),)) \
        if np.size(approx_radius_px) in (1, len(approx_xy)) else None
    if rad is None:
        raise ValueError(f"approx_radius_px must be a scalar or ({len(approx_xy)},), got "
                         f"{np.shape(approx_radius_px)}")
    R = _rotation(pose)
    N = len(approx_xy)
    xy = np.full((N, 2), np.nan)
    xy_e = np.full((N, 2), np.nan)
    residual = np.full(N, np.nan)
    ok = np.zeros(N, bool)
    gray = _gray_native(image, params.max_image_pixels)
    if N == 0 or gray.size == 0:
        return xy, xy_e, residual, ok
    lim = np.maximum(3.0, rad) if max_match_px is None else np.full(N, float(max_match_px))
    fin = np.all(np.isfinite(approx_xy), 1)
    found = _find_near(gray, approx_xy[fin], (lim + 2 * rad)[fin], params)
    if not found:
        return xy, xy_e, residual, ok
    tree = cKDTree(found.center)
    d, j = tree.query(np.where(fin[:, None], approx_xy, 0.0))
    match = fin & (d <= lim)
    ra = found.axes[np.minimum(j, len(found) - 1), 0]
    match &= (ra <= 2 * rad) & (ra >= 0.5 * rad)
    # one dot per candidate: keep the closer prediction
    order = np.argsort(d)
    seen = set()
    for i in order:
        if match[i]:
            if j[i] in seen:
                match[i] = False
            seen.add(j[i])
    idx = np.flatnonzero(match)
    if len(idx) == 0:
        return xy, xy_e, residual, ok
    dots = found.subset(j[idx])
    xy_e[idx] = dots.center
    n = len(dots)
    fitted = False
    # band samples come from the distorted-image conics; the fit runs in undistorted pixels
    Cu = undistort_conics(dots.conic, camera)
    smp = _band_samples(gray, dots.conic, params.band_px, return_index=True,
                        gradient=not params.model_fit)
    if smp is not None:
        grp, q, grad, _, _, pix = smp
        if params.model_fit:  # positions only
            q_u = camera.normalized_to_pixel(camera.unproject(q))
            g_u = np.zeros_like(q_u)
        else:
            q_u, g_u = _undistort_samples(camera, q, grad)
        good = np.all(np.isfinite(q_u), 1)
        grp, q_u, g_u, pix = grp[good], q_u[good], g_u[good], pix[good]
        val = gray.ravel()[pix].astype(float)
        cu, au, an = ellipse_from_conic(Cu)
        if params.model_fit:
            # the blurred-edge model in undistorted pixels: positions moved exactly, values
            # kept (the local distortion is affine to ~1e-3 px over a dot; its scaling of
            # the blur is absorbed by the fitted edge sigma)
            Cn, _, _, res, _ = fit_edge_model(grp, q_u, val, n, cu, au, an, dots.polarity,
                                              pixel=pix, iterations=params.model_iterations,
                                              tol_px=params.model_tol_px)
        else:
            qh = np.concatenate([q_u, np.ones((len(q_u), 1))], 1)
            Cq = np.einsum("sij,sj->si", Cu[grp], qh)
            normal = Cq[:, :2] / np.maximum(np.linalg.norm(Cq[:, :2], axis=1, keepdims=True),
                                            1e-300)
            Cn, res, _, _ = _refine_core(grp, q_u, g_u, normal, n, cu, au, dots.polarity,
                                         params, _perimeter(au))
        fine = np.all(np.isfinite(Cn), axis=(1, 2)) & np.isfinite(res)
        Cu = np.where(fine[:, None, None], Cn, np.nan)
        residual[idx] = res
        fitted = params.model_fit
    if fitted:
        # the stage-2 ellipse centre (xy_ellipse) from the edge model: the centre of the
        # undistorted fit mapped back through the lens (the distortion is affine to ~1e-3 px
        # over a dot, so this is the distorted image's ellipse centre)
        cu_fit = ellipse_from_conic(Cu)[0]
        back = _project_undistorted(camera, cu_fit) if np.any(camera.dist) else cu_fit
        xy_e[idx] = np.where(np.isfinite(back), back, xy_e[idx])
    qc = circle_center_image(Cu, camera.K, R[:, 2])
    q_d = _project_undistorted(camera, qc) if np.any(camera.dist) else qc
    good = np.all(np.isfinite(q_d), 1) & (residual[idx] <= params.max_residual_px)
    xy[idx[good]] = q_d[good]
    ok[idx[good]] = True
    return xy, xy_e, residual, ok
