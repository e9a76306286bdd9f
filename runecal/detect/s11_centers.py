"""Detector stage ``centers``: bias-corrected projected dot centres for calibration.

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
distortion. :func:`corrected_tags` does it for the detected tags with stage ``pose``'s board
pose, and fits that pose again from the corrected centres.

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

from dataclasses import replace

import numpy as np

from ..camera import Camera, R_from_r, distort_normalized, undistort_normalized
from .conics import ellipse_from_conic, fit_conic_points, sample_ellipse
from .dots import Ellipses
from .s10_pose import pose_from_points

__all__ = ["circle_center_image", "correct_centers", "corrected_tags", "pose_rotation", "project_undistorted",
           "undistort_conics"]


def corrected_tags(tags: list, ellipses: Ellipses, camera: Camera, rt_cam_board: np.ndarray,
                   dot_xyz: np.ndarray):
    """Stage ``centers``: the tags' dots at their bias-corrected projected centres.

    Parameters
    ----------
    tags : list of TagDetection
    ellipses : Ellipses
        The image's dots (``TagDetection.dot_index_image`` indexes them).
    camera : Camera
    rt_cam_board : (6,) float
        Stage ``pose``'s board pose.
    dot_xyz : (P, 3) float, mm
        The target's dots.

    Returns
    -------
    tags : list of TagDetection
        With ``xy`` the corrected centres and ``centre_kind = 'projected'``; unchanged when a
        corrected centre is not finite.
    rt_cam_board : (6,) float
        The pose fitted again from the corrected centres (ellipse centres are biased), or the
        given one.
    centre_kind : str
        ``'projected'``, or ``'ellipse'`` when unchanged.
    """
    idx_img = np.concatenate([d.dot_index_image for d in tags])
    idx_tgt = np.concatenate([d.dot_index for d in tags])
    xy_all = correct_centers(ellipses.subset(idx_img), camera, rt_cam_board)
    if not np.all(np.isfinite(xy_all)):
        return tags, rt_cam_board, "ellipse"
    kind = "projected"
    out, k0 = [], 0
    for d in tags:
        n = len(d)
        out.append(replace(d, xy=np.asarray(xy_all[k0:k0 + n], float), centre_kind=kind))
        k0 += n
    rt2 = pose_from_points(dot_xyz[idx_tgt], camera.unproject(xy_all), rt0=rt_cam_board)
    return out, (rt2 if rt2 is not None else rt_cam_board), kind


def pose_rotation(pose) -> np.ndarray:
    """R_cam_board (3, 3) from a (6,) rt, a (4, 3) Rt or a (3, 3) R.

    Raises ValueError for any other shape."""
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


def project_undistorted(camera: Camera, q_u: np.ndarray) -> np.ndarray:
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
        raise TypeError(f"ellipses must be an Ellipses, got {type(ellipses).__name__}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a runecal Camera, got {type(camera).__name__}")
    R = pose_rotation(pose)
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
    return project_undistorted(camera, qu)


def _centres_lib():
    import ctypes

    from .._native.loader import CENTERS

    dp, i64 = ctypes.POINTER(ctypes.c_double), ctypes.c_int64
    return CENTERS.function("runecal_circle_centres",
                            [i64, dp, dp, dp, dp, dp, dp, i64, i64, ctypes.c_double, dp, dp])


def _correct_centers_native(fn, conic: np.ndarray, camera: Camera, n_cam: np.ndarray,
                            n_samples: int = 8, with_conics: bool = False):
    """:func:`correct_centers` by the compiled kernel (``runecal_circle_centres`` in
    ``runecal/_native/_centers.c``): per dot the same steps as :func:`undistort_conics`,
    :func:`circle_center_image` and :func:`project_undistorted`. Returns ``xy (N, 2)`` and, with
    ``with_conics``, the undistorted conics ``(N, 3, 3)`` too."""
    import ctypes

    from ..camera import distortion_coefficients_12

    dp = ctypes.POINTER(ctypes.c_double)
    center, axes, angle = (np.ascontiguousarray(a, float) for a in ellipse_from_conic(conic))
    K = np.ascontiguousarray(camera.K, float)
    d12 = distortion_coefficients_12(camera.dist)
    n = np.ascontiguousarray(n_cam, float)
    out = np.empty((len(center), 2))
    Cu = np.empty((len(center), 3, 3)) if with_conics else None
    fn(len(center), center.ctypes.data_as(dp), axes.ctypes.data_as(dp), angle.ctypes.data_as(dp),
       K.ctypes.data_as(dp), d12.ctypes.data_as(dp), n.ctypes.data_as(dp), int(n_samples), 20, 1e-14,
       out.ctypes.data_as(dp), Cu.ctypes.data_as(dp) if with_conics else None)
    return (out, Cu) if with_conics else out
