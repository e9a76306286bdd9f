"""Rigid-transform algebra, epipolar geometry, rectification and triangulation for a stereo rig.

Conventions (docs/conventions.md): ``rt_right_left`` (6,) maps left-camera coordinates to the
right camera, ``p_right = R p_left + t`` (OpenCV ``stereoCalibrate``'s ``R, T``); board poses
are ``rt_cam_board`` (board -> camera); lengths in mm, pixels with (0, 0) at the centre of the
top-left pixel. Rotations are Rodrigues vectors in radians in code, degrees in reports.

Symbols: ``N`` points.

References
----------
.. [1] R. Hartley, A. Zisserman, "Multiple View Geometry in Computer Vision", 2nd ed., 2004:
       essential and fundamental matrices (eqs. 9.12 and 9.1), triangulation (sec. 12.2).
.. [2] J. Sola, J. Deray, D. Atchuthan, "A micro Lie theory for state estimation in robotics",
       arXiv:1812.01537, 2018: the left Jacobian of SO(3) (eq. 174).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera, R_from_r, compose_rt, invert_rt, r_from_R
from ..rig.solve import so3_left_jacobian

__all__ = [
    "r_from_R", "compose_rt", "invert_rt", "rotation_angle_deg", "so3_left_jacobian", "skew",
    "essential_matrix", "fundamental_matrix", "epipolar_distances",
    "RectifyParams", "Rectification", "rectify", "rectify_maps", "rectify_points",
    "triangulate", "fit_rigid",
]


def skew(v: np.ndarray) -> np.ndarray:
    """(3, 3) cross-product matrix ``[v]_x`` of a (3,) vector (``[v]_x w = v x w``)."""
    v = np.asarray(v, float).ravel()
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (degrees) of the rotation ``R_a R_b^T`` (the geodesic distance on SO(3)).

    Computed from the Rodrigues vector, not from a cosine, so that it is accurate for tiny angles
    (``arccos`` of a trace loses half the digits near zero).
    """
    dR = np.asarray(R_a, float) @ np.asarray(R_b, float).T
    return float(np.degrees(np.linalg.norm(r_from_R(dR))))


# ------------------------------------------------------------------------------------------
# Epipolar geometry
# ------------------------------------------------------------------------------------------

def essential_matrix(rt_right_left: np.ndarray) -> np.ndarray:
    """(3, 3) essential matrix ``E = [t]_x R`` [1, eq. 9.12]; ``x_r^T E x_l = 0`` for normalized points."""
    rt = np.asarray(rt_right_left, float).ravel()
    return skew(rt[3:]) @ R_from_r(rt[:3])


def fundamental_matrix(cam_left: Camera, cam_right: Camera, rt_right_left: np.ndarray) -> np.ndarray:
    """(3, 3) fundamental matrix ``F = K_r^-T E K_l^-1`` for *undistorted* pixels (OpenCV's ``F``).

    ``q_r^T F q_l = 0`` with ``q = (u, v, 1)`` undistorted pixel coordinates of each camera's own
    ``K`` (:meth:`Camera.undistort_pixels`). Scaled so that ``F[2, 2] = 1`` when possible, as
    OpenCV does.
    """
    F = np.linalg.inv(cam_right.K).T @ essential_matrix(rt_right_left) @ np.linalg.inv(cam_left.K)
    return F / F[2, 2] if abs(F[2, 2]) > 1e-12 * np.abs(F).max() else F / np.linalg.norm(F)


def epipolar_distances(cam_left: Camera, cam_right: Camera, rt_right_left: np.ndarray,
                       q_left: np.ndarray, q_right: np.ndarray) -> np.ndarray:
    """Distance of each point to the epipolar line of its match, in both images.

    Distortion is removed first (each camera's own ``K``), so the lines are straight.

    Parameters
    ----------
    cam_left, cam_right : Camera
    rt_right_left : (6,) float
        Left camera -> right camera.
    q_left, q_right : (N, 2) float, pixels
        Matching observations (the same target point) in the raw images.

    Returns
    -------
    d : (N, 2) float, pixels
        ``d[:, 0]``: distance of the left point to the epipolar line of the right one (in the
        left image); ``d[:, 1]``: of the right point to the line of the left one (right image).
        Signed (the side of the line); RMS over both columns is the symmetric epipolar RMS.
    """
    q_left = np.asarray(q_left, float).reshape(-1, 2)
    q_right = np.asarray(q_right, float).reshape(-1, 2)
    if len(q_left) != len(q_right):
        raise ValueError(f"q_left has {len(q_left)} points, q_right {len(q_right)}")
    F = fundamental_matrix(cam_left, cam_right, rt_right_left)
    hl = np.c_[cam_left.undistort_pixels(q_left), np.ones(len(q_left))]
    hr = np.c_[cam_right.undistort_pixels(q_right), np.ones(len(q_right))]
    lr = hl @ F.T  # lines in the right image, (N, 3)
    ll = hr @ F  # lines in the left image
    d_r = np.sum(hr * lr, axis=1) / np.hypot(lr[:, 0], lr[:, 1])
    d_l = np.sum(hl * ll, axis=1) / np.hypot(ll[:, 0], ll[:, 1])
    return np.c_[d_l, d_r]


# ------------------------------------------------------------------------------------------
# Rectification
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RectifyParams:
    """Parameters of stereo rectification (``cv2.stereoRectify``).

    Attributes
    ----------
    alpha : float, unitless in [0, 1] or -1, default 0.0
        0: crop the rectified images to valid pixels only; 1: keep every source pixel (black
        borders); -1: OpenCV's default scaling. Raise it when the corners of the field matter.
    zero_disparity : bool, default True
        Make the principal points of the rectified cameras coincide (``CALIB_ZERO_DISPARITY``),
        so that points at infinity have zero disparity. Turn off to maximise the common area.
    """

    alpha: float = 0.0
    zero_disparity: bool = True

    def __post_init__(self) -> None:
        if not (self.alpha == -1 or 0.0 <= self.alpha <= 1.0):
            raise ValueError(f"alpha must be in [0, 1] or -1, got {self.alpha}")


@dataclass(frozen=True)
class Rectification:
    """Output of :func:`rectify` (OpenCV's names and meanings).

    Attributes
    ----------
    R1, R2 : (3, 3) float
        Rotation from each camera's frame to its rectified frame.
    P1, P2 : (3, 4) float
        Projection matrices of the rectified cameras, in the *left rectified* frame, pixels;
        ``P2[0, 3] = f * b_x`` (``-f * baseline`` for a horizontal rig).
    Q : (4, 4) float
        Disparity-to-depth matrix (mm).
    roi1, roi2 : (4,) int
        Valid-pixel rectangles ``(x, y, width, height)`` in the rectified images.
    size : (int, int)
        Rectified image ``(width, height)``.
    horizontal : bool
        True if the rig is side by side (epipolar lines are rows), False if vertical (columns).
    """

    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    roi1: tuple
    roi2: tuple
    size: tuple[int, int]
    horizontal: bool = True


def rectify(cam_left: Camera, cam_right: Camera, rt_right_left: np.ndarray,
            params: RectifyParams | None = None) -> Rectification:
    """Rectifying rotations and projections with ``cv2.stereoRectify``.

    Parameters
    ----------
    cam_left, cam_right : Camera
        Must have the same image size (OpenCV rectifies one size).
    rt_right_left : (6,) float
        Left -> right camera.
    params : RectifyParams, optional

    Returns
    -------
    Rectification

    Raises
    ------
    ValueError
        If the two cameras have different image sizes.
    """
    import cv2

    params = params or RectifyParams()
    if tuple(cam_left.size) != tuple(cam_right.size):
        raise ValueError(f"stereoRectify needs one image size, got {cam_left.size} and {cam_right.size}")
    rt = np.asarray(rt_right_left, float).ravel()
    R = R_from_r(rt[:3])
    T = rt[3:].reshape(3, 1)
    flags = cv2.CALIB_ZERO_DISPARITY if params.zero_disparity else 0
    R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
        cam_left.K, _dist(cam_left), cam_right.K, _dist(cam_right), tuple(cam_left.size), R, T,
        flags=flags, alpha=float(params.alpha))
    horizontal = bool(abs(P2[0, 3]) >= abs(P2[1, 3]))
    return Rectification(R1=R1, R2=R2, P1=P1, P2=P2, Q=Q, roi1=tuple(int(v) for v in roi1),
                         roi2=tuple(int(v) for v in roi2), size=tuple(cam_left.size), horizontal=horizontal)


def _dist(cam: Camera) -> np.ndarray:
    return np.asarray(cam.dist, float) if len(cam.dist) else np.zeros(5)


def rectify_maps(rect: Rectification, cam_left: Camera, cam_right: Camera):
    """Pixel maps for ``cv2.remap`` that produce the rectified images.

    Returns
    -------
    (map_left_x, map_left_y), (map_right_x, map_right_y) : (H, W) float32 arrays
        ``rectified[v, u] = raw[map_y[v, u], map_x[v, u]]`` (pixel coordinates in the raw image).
    """
    import cv2

    out = []
    for cam, Rr, Pr in ((cam_left, rect.R1, rect.P1), (cam_right, rect.R2, rect.P2)):
        mx, my = cv2.initUndistortRectifyMap(cam.K, _dist(cam), Rr, Pr, tuple(rect.size), cv2.CV_32FC1)
        out.append((mx, my))
    return out[0], out[1]


def rectify_points(cam: Camera, R_rect: np.ndarray, P_rect: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Raw pixels of ``cam`` -> pixels of its rectified image (``R_rect``, ``P_rect`` from :func:`rectify`).

    Parameters
    ----------
    q : (N, 2) float, pixels, raw image

    Returns
    -------
    (N, 2) float, pixels, rectified image
    """
    xy = cam.unproject(np.asarray(q, float).reshape(-1, 2))
    ray = np.c_[xy, np.ones(len(xy))] @ np.asarray(R_rect, float).T
    h = ray @ np.asarray(P_rect, float)[:, :3].T
    return h[:, :2] / h[:, 2:3]


# ------------------------------------------------------------------------------------------
# Triangulation and rigid fit
# ------------------------------------------------------------------------------------------

def triangulate(cam_left: Camera, cam_right: Camera, rt_right_left: np.ndarray, q_left: np.ndarray,
                q_right: np.ndarray) -> np.ndarray:
    """Triangulate matching observations into the left camera frame.

    Linear (DLT) triangulation on undistorted normalized coordinates [1, sec. 12.2], then one
    Gauss-Newton polish of the two-view reprojection error in normalized coordinates (so that
    the estimate does not depend on the DLT's algebraic weighting).

    Parameters
    ----------
    q_left, q_right : (N, 2) float, pixels, raw images

    Returns
    -------
    p_left : (N, 3) float, mm, left camera frame
    """
    import cv2

    rt = np.asarray(rt_right_left, float).ravel()
    R = R_from_r(rt[:3])
    t = rt[3:]
    xl = cam_left.unproject(np.asarray(q_left, float).reshape(-1, 2))
    xr = cam_right.unproject(np.asarray(q_right, float).reshape(-1, 2))
    P1 = np.c_[np.eye(3), np.zeros(3)]
    P2 = np.c_[R, t]
    X = cv2.triangulatePoints(P1, P2, xl.T.copy(), xr.T.copy())
    p = (X[:3] / X[3]).T
    for _ in range(3):  # Gauss-Newton on the normalized reprojection error of both views
        pr = p @ R.T + t
        res = np.concatenate([p[:, :2] / p[:, 2:3] - xl, pr[:, :2] / pr[:, 2:3] - xr], axis=1)  # (N, 4)
        J = np.zeros((len(p), 4, 3))
        for k, (pp, M) in enumerate(((p, np.eye(3)), (pr, R))):
            z = pp[:, 2]
            dproj = np.zeros((len(p), 2, 3))
            dproj[:, 0, 0] = 1 / z
            dproj[:, 1, 1] = 1 / z
            dproj[:, 0, 2] = -pp[:, 0] / z**2
            dproj[:, 1, 2] = -pp[:, 1] / z**2
            J[:, 2 * k:2 * k + 2] = dproj @ M
        JtJ = np.einsum("nki,nkj->nij", J, J)
        Jtr = np.einsum("nki,nk->ni", J, res)
        p = p - np.linalg.solve(JtJ, Jtr[..., None])[..., 0]
    return p


def fit_rigid(p_from: np.ndarray, p_to: np.ndarray) -> np.ndarray:
    """Least-squares rigid transform ``rt_to_from`` with ``p_to ~ R p_from + t`` (Kabsch/Umeyama).

    Parameters
    ----------
    p_from, p_to : (N, 3) float, N >= 3 non-collinear

    Returns
    -------
    rt_to_from : (6,) float
    """
    a = np.asarray(p_from, float)
    b = np.asarray(p_to, float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or len(a) < 3:
        raise ValueError(f"need two (N, 3) arrays with N >= 3, got {a.shape} and {b.shape}")
    ca, cb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((b - cb).T @ (a - ca))
    R = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    return np.r_[r_from_R(R), cb - R @ ca]
