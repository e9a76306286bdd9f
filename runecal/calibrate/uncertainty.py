"""Parameter covariance, Cramer-Rao bound, projection uncertainty, and error against the truth.

For the OpenCV lens models the Jacobian of every projected point with respect to the
intrinsics ``(fx, fy, cx, cy, d_1..d_D)`` and its view's pose ``(r, t)`` comes from
``cv2.projectPoints``. With independent Gaussian noise of standard deviation ``sigma`` per
coordinate the covariance of the least-squares estimate is ``sigma^2 (J^T W J)^-1``; the
intrinsics block is obtained by eliminating each view's 6 pose parameters (Schur complement),
so the cost is linear in the number of views. Evaluated at the true parameters with the true
noise this is the Cramer-Rao bound.

Symbols: ``V`` views, ``N`` observations, ``I`` intrinsics (4 + D), ``G`` grid points.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera

__all__ = ["INTRINSIC_NAMES", "intrinsics_vector", "camera_from_intrinsics", "intrinsics_covariance",
           "projection_error_vs_truth", "projection_uncertainty_map"]

_DIST_NAMES = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"]


def INTRINSIC_NAMES(n_dist: int) -> list[str]:
    """Names of the intrinsics vector entries: ``fx fy cx cy`` then OpenCV's distortion names."""
    return ["fx", "fy", "cx", "cy"] + _DIST_NAMES[:n_dist]


def intrinsics_vector(camera: Camera) -> np.ndarray:
    """(4 + D,) ``fx fy cx cy d...`` (mrcal's layout of an OpenCV model)."""
    return np.r_[camera.fx, camera.fy, camera.cx, camera.cy, camera.dist]


def camera_from_intrinsics(intrinsics: np.ndarray, size: tuple[int, int], name: str = "") -> Camera:
    """Camera from an mrcal OpenCV intrinsics vector ``fx fy cx cy d...``."""
    x = np.asarray(intrinsics, float)
    K = np.array([[x[0], 0, x[2]], [0, x[1], x[3]], [0, 0, 1.0]])
    return Camera(K=K, dist=x[4:], size=size, name=name)


def intrinsics_covariance(camera: Camera, rt_cam_board: np.ndarray, points: np.ndarray, view: np.ndarray,
                          point_index: np.ndarray, sigma_px: float, weight: np.ndarray | None = None) -> np.ndarray:
    """Covariance of the intrinsics of a least-squares calibration.

    Parameters
    ----------
    camera : Camera
        Camera at which the Jacobian is evaluated (the estimate, or the truth for the bound).
    rt_cam_board : (V, 6) float
        Poses at which it is evaluated.
    points : (P, 3) float, mm, board frame
    view, point_index : (N,) int
        Which view saw which target point.
    sigma_px : float, pixels
        Noise standard deviation per coordinate.
    weight : (N,) float, optional
        Relative weights (the noise of observation n is ``sigma_px / weight[n]``).

    Returns
    -------
    cov : (I, I) float
        In the order of :func:`intrinsics_vector` (units: pixels for fx..cy, unitless for
        the distortion coefficients, squared).
    """
    import cv2

    D = len(camera.dist)
    nI = 4 + D
    A = np.zeros((nI, nI))
    view = np.asarray(view, int)
    point_index = np.asarray(point_index, int)
    w = np.ones(len(view)) if weight is None else np.asarray(weight, float)
    dist = camera.dist if D else np.zeros(0)
    for v in np.unique(view):
        m = view == v
        rt = np.asarray(rt_cam_board[v], float)
        _, J = cv2.projectPoints(points[point_index[m]].reshape(-1, 1, 3), rt[:3], rt[3:], camera.K,
                                 dist if D else None)
        # columns: r(3) t(3) f(2) c(2) dist(D)
        Jp = J[:, :6]
        Ji = J[:, 6:6 + nI]
        ww = np.repeat(w[m] ** 2, 2)  # rows alternate u, v of each point
        Jpw = Jp * ww[:, None]
        C = Jp.T @ Jpw
        B = Ji.T @ Jpw
        A += Ji.T @ (Ji * ww[:, None]) - B @ np.linalg.solve(C, B.T)
    # Jacobi scaling before the inversion: fx (~1e3 px) and s4 (~1e-3) differ by 1e6
    d = 1.0 / np.sqrt(np.maximum(np.diag(A), 1e-300))
    cov = d[:, None] * np.linalg.inv(A * d[:, None] * d[None, :]) * d[None, :]
    return sigma_px ** 2 * 0.5 * (cov + cov.T)


def _rotation_fit(project_est, v_true: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R minimising |project_est(R v) - q|^2 (mrcal projection_diff's implied transform at infinity)."""
    from scipy.optimize import least_squares

    from ..camera import R_from_r

    def fun(r):
        return (project_est(v_true @ R_from_r(r).T) - q).ravel()

    sol = least_squares(fun, np.zeros(3), method="lm", x_scale=1e-3)
    R = R_from_r(sol.x)
    return R, project_est(v_true @ R.T)


def projection_error_vs_truth(cam_est, cam_true: Camera, grid: tuple[int, int] = (40, 30),
                              fit_rotation: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """RMS over a dense image grid of the estimated minus the true projection.

    The grid pixels are unprojected with the true camera (observation directions at
    infinity); a rotation between the two camera frames is fitted first (as
    ``mrcal.projection_diff`` does at infinity), since a small rotation of the camera frame is
    indistinguishable from a shift of the principal point across the views' poses.

    Parameters
    ----------
    cam_est : Camera or mrcal.cameramodel
        The estimate (an mrcal model for splined fits).
    cam_true : Camera
    grid : (int, int)
        Grid points across (width, height); they span the whole image (centres of cells).
    fit_rotation : bool
        Fit the implied rotation (default) or compare in the same frame.

    Returns
    -------
    rms_px : float
        sqrt(mean |q_est - q_true|^2) over the grid (per point), pixels.
    q_true : (G, 2) float, pixels
    diff : (G, 2) float, pixels
        ``q_est - q_true`` at each grid point.
    """
    w, h = cam_true.size
    gu = (np.arange(grid[0]) + 0.5) * w / grid[0] - 0.5
    gv = (np.arange(grid[1]) + 0.5) * h / grid[1] - 0.5
    q = np.stack(np.meshgrid(gu, gv), axis=-1).reshape(-1, 2)
    xy = cam_true.unproject(q)
    ok = np.all(np.isfinite(xy), axis=1)
    q, xy = q[ok], xy[ok]
    v = np.c_[xy, np.ones(len(xy))]
    if isinstance(cam_est, Camera):
        project_est = cam_est.project
    else:
        import mrcal

        lens, intr = cam_est.intrinsics()

        def project_est(p):
            return mrcal.project(np.ascontiguousarray(p), lens, intr)
    if fit_rotation:
        _, q_est = _rotation_fit(project_est, v, q)
    else:
        q_est = project_est(v)
    diff = q_est - q
    return float(np.sqrt(np.mean(np.sum(diff ** 2, axis=1)))), q, diff


def projection_uncertainty_map(model, grid: tuple[int, int] = (32, 24), distance_mm: float | None = None):
    """Projection uncertainty across the image from mrcal (``rms-stdev``, pixels).

    Parameters
    ----------
    model : mrcal.cameramodel
        Carrying its optimisation inputs.
    grid : (int, int)
        Grid points across (width, height).
    distance_mm : float, optional
        Distance of the observed points; default at infinity.

    Returns
    -------
    q : (gh, gw, 2) float, pixels
    sigma : (gh, gw) float, pixels
        mrcal's ``rms-stdev`` (sqrt of the mean of the two eigenvalues of the 2x2 projection
        covariance) with the noise level estimated from the solve's residuals.
    """
    import mrcal

    w, h = model.imagersize()
    gu = (np.arange(grid[0]) + 0.5) * w / grid[0] - 0.5
    gv = (np.arange(grid[1]) + 0.5) * h / grid[1] - 0.5
    q = np.stack(np.meshgrid(gu, gv), axis=-1)
    v = mrcal.unproject(np.ascontiguousarray(q), *model.intrinsics(), normalize=True)
    if distance_mm is None:
        s = mrcal.projection_uncertainty(v, model=model, atinfinity=True, what="rms-stdev")
    else:
        s = mrcal.projection_uncertainty(v * distance_mm, model=model, atinfinity=False, what="rms-stdev")
    return q, np.asarray(s)
