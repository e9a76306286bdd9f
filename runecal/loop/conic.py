"""The calibration loop's ``conic`` image step: re-detect each dot near its prediction and
re-fit it where its outline is a true conic again (undistorted pixels).

:func:`relocalize` re-fits each dot's blurred-edge model (or dual conic) directly in undistorted
coordinates, moving each band pixel (and its gradient) through the undistortion map (positions
by the exact inverse, gradients by the inverse-transpose of its Jacobian), removes the
perspective bias with the current pose and maps the centre back through the lens. Kept for
comparison with :mod:`runecal.loop.refine` (the default): its isotropic blur model in
undistorted pixels is wrong under strong distortion (reports/calibration.md).

Symbols: ``N`` dots, ``S`` band samples. Pixels follow docs/conventions.md.

References
----------
.. [2] J.-N. Ouellet, P. Hebert, "Precise ellipse estimation without contour point
   extraction", Machine Vision and Applications 21(1), 2009.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera, distort_normalized
from ..detect.conics import ellipse_from_conic, ellipse_perimeter
from ..detect.dots import EllipseParams, Ellipses
from ..detect.ellipses import find_ellipses
from ..detect.s01_image import gray_native
from ..detect.s03_dualconic import band_samples, dual_conic_pass
from ..detect.s04_edgemodel import fit_edge_model
from ..detect.s11_centers import circle_center_image, pose_rotation, project_undistorted, undistort_conics

__all__ = ["relocalize"]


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
    """Stages ``candidates`` and ``dualconic`` on the crop of ``gray`` that holds the predicted dots.

    The crop is the bounding box of ``q`` (M, 2) distorted pixels, grown by ``reach`` (M,)
    pixels and by the threshold's half-window plus the refinement band, so that every
    candidate within ``reach`` of a prediction sees the same threshold context as in the
    whole image (even offsets keep the 2x downscale of stage ``candidates`` aligned). The result is in
    whole-image pixels. When the crop would cover most of the image the whole image is used.
    """
    from dataclasses import replace

    h, w = gray.shape
    # the dual conic only gives the start and the band of the edge-model fit that follows (which
    # applies max_residual_px itself), and it is ~2x noisier on crowded, thin dots: twice the
    # residual is allowed here so that it does not drop dots the edge model keeps
    # (sub-pixel failures are not kept here: the dots relocalize can use are the fitted ones)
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

    1. Candidates near ``approx_xy`` are found with :func:`~runecal.detect.ellipses.find_ellipses`
       (stages ``candidates`` and ``dualconic``, in the distorted image, on the crop that holds
       the predictions plus the threshold's window: no whole-image detection), matched to the
       nearest approximate position within ``max_match_px`` (default ``max(3, approx_radius_px)``)
       with a radius within a factor 2.
    2. Each matched dot's band pixels are moved to undistorted pixels with the current model
       (:func:`_undistort_samples`), where the dot is a true conic again, and the
       blurred-edge model (:func:`runecal.detect.s04_edgemodel.fit_edge_model`, neighbours
       modelled) is re-fitted there; with ``params.model_fit=False`` the dual conic [2] is
       re-fitted from the moved Scharr gradients instead.
    3. The perspective bias is removed with the current pose
       (:func:`runecal.detect.s11_centers.circle_center_image`),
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
        Ellipse centres in the distorted image (stage ``dualconic``), NaN where not found. With
        ``params.model_fit`` the centre of the edge model fitted in undistorted pixels,
        mapped back through the lens.
    residual : (N,) float, pixels
        Residual of the undistorted re-fit (as :attr:`Ellipses.residual`).
    ok : (N,) bool
    """
    from scipy.spatial import cKDTree

    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a runecal Camera, got {type(camera).__name__}")
    approx_xy = np.asarray(approx_xy, float).reshape(-1, 2)
    rad = np.broadcast_to(np.asarray(approx_radius_px, float).ravel(), (len(approx_xy),)) \
        if np.size(approx_radius_px) in (1, len(approx_xy)) else None
    if rad is None:
        raise ValueError(f"approx_radius_px must be a scalar or ({len(approx_xy)},), got "
                         f"{np.shape(approx_radius_px)}")
    R = pose_rotation(pose)
    N = len(approx_xy)
    xy = np.full((N, 2), np.nan)
    xy_e = np.full((N, 2), np.nan)
    residual = np.full(N, np.nan)
    ok = np.zeros(N, bool)
    gray = gray_native(image, params.max_image_pixels)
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
    smp = band_samples(gray, dots.conic, params.band_px, return_index=True,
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
            Cn, res, _, _ = dual_conic_pass(grp, q_u, g_u, normal, n, cu, au, dots.polarity,
                                         params, ellipse_perimeter(au))
        fine = np.all(np.isfinite(Cn), axis=(1, 2)) & np.isfinite(res)
        Cu = np.where(fine[:, None, None], Cn, np.nan)
        residual[idx] = res
        fitted = params.model_fit
    if fitted:
        # the sub-pixel ellipse centre (xy_ellipse) from the edge model: the centre of the
        # undistorted fit mapped back through the lens (the distortion is affine to ~1e-3 px
        # over a dot, so this is the distorted image's ellipse centre)
        cu_fit = ellipse_from_conic(Cu)[0]
        back = project_undistorted(camera, cu_fit) if np.any(camera.dist) else cu_fit
        xy_e[idx] = np.where(np.isfinite(back), back, xy_e[idx])
    qc = circle_center_image(Cu, camera.K, R[:, 2])
    q_d = project_undistorted(camera, qc) if np.any(camera.dist) else qc
    good = np.all(np.isfinite(q_d), 1) & (residual[idx] <= params.max_residual_px)
    xy[idx[good]] = q_d[good]
    ok[idx[good]] = True
    return xy, xy_e, residual, ok
