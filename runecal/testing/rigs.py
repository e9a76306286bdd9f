"""Synthetic stereo pairs and N-camera rigs with known truth (no images).

- :func:`grid_points`: a planar grid of target points.
- :func:`true_rig`, :func:`three_cameras`: fixed true cameras and their relative poses.
- :func:`stereo_board_poses`, :func:`bridged_poses`: board poses in front of a rig's cameras.
- :func:`perturbed`: an initial camera guess as a mono calibration might give.

Poses: ``rt_right_left`` maps left-camera coordinates to the right camera (``p_right = R
p_left + t``, OpenCV ``stereoCalibrate``'s ``R, T``); ``rt_cam_ref`` maps the reference
camera's coordinates to camera ``k``; board poses are board -> camera. Rodrigues radians, mm.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera, builtin_camera
from ..render.poses import look_at_pose

__all__ = ["grid_points", "true_rig", "three_cameras", "stereo_board_poses", "bridged_poses", "perturbed"]


def grid_points(cols: int = 16, rows: int = 11, pitch: float = 14.0) -> np.ndarray:
    """Planar grid of target points, row by row from the origin.

    Parameters
    ----------
    cols, rows : int
    pitch : float, mm

    Returns
    -------
    points : (cols * rows, 3) float, mm, board frame (z = 0)
    """
    gx, gy = np.meshgrid(np.arange(cols) * pitch, np.arange(rows) * pitch)
    return np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]


def true_rig() -> tuple[Camera, Camera, np.ndarray]:
    """A true stereo rig: the built-in mild camera on the left, a slightly different lens on the right.

    Returns
    -------
    camera_left, camera_right : Camera
        1280 x 960 pixels.
    rt_right_left : (6,) float
        120 mm baseline along -x of the right camera, 3 degrees of toe-in.
    """
    cl = builtin_camera("mild")
    cr = Camera(K=np.array([[1012.0, 0, 633.0], [0, 1010.5, 486.0], [0, 0, 1]]),
                dist=np.array([-0.12, 0.07, 0.0002, 0.0004, 0.0]), size=(1280, 960), name="right-true")
    rt_rl = np.r_[0.004, -0.052, 0.006, -120.0, 1.2, 2.5]
    return cl, cr, rt_rl


def three_cameras() -> tuple[list[Camera], np.ndarray]:
    """Three true cameras in a row, 120 mm apart, each toed in by about 2 degrees.

    Returns
    -------
    cameras : list of 3 Camera
        1280 x 960 pixels; the first is the built-in mild camera.
    rt_cam_ref : (3, 6) float
        Reference (camera 0) -> camera ``k``; the first row is zero.
    """
    c0 = builtin_camera("mild")
    c1 = Camera(K=np.array([[1012.0, 0, 633.0], [0, 1010.5, 486.0], [0, 0, 1]]),
                dist=np.array([-0.12, 0.07, 0.0002, 0.0004, 0.0]), size=(1280, 960), name="true1")
    c2 = Camera(K=np.array([[995.0, 0, 642.0], [0, 996.0, 478.0], [0, 0, 1]]),
                dist=np.array([-0.09, 0.05, -0.0003, 0.0001, 0.0]), size=(1280, 960), name="true2")
    rt = np.array([np.zeros(6),
                   np.r_[0.004, -0.035, 0.006, -120.0, 1.2, 2.5],
                   np.r_[-0.003, -0.07, -0.004, -241.0, -0.8, 6.0]])
    return [c0, c1, c2], rt


def _pose_in_front(rng: np.random.Generator, x: float, c_board: np.ndarray, z_range: tuple[float, float],
                   spread: float, max_tilt_deg: float) -> np.ndarray:
    """One board pose (rt, board -> camera 0) looking at ``c_board`` from in front of ``x`` (mm).

    The board's centre is at depth ``z`` (uniform in ``z_range``), ``x +- spread z`` across and
    ``+-0.75 spread z`` down; tilted by 5 to ``max_tilt_deg`` degrees about a random in-plane
    axis and rolled by up to 0.4 rad (the draws in that order).
    """
    z = rng.uniform(*z_range)
    c = np.r_[x + rng.uniform(-spread, spread) * z, rng.uniform(-spread, spread) * 0.75 * z, z]
    return look_at_pose(c, c_board, np.radians(rng.uniform(5, max_tilt_deg)), rng.uniform(0, 2 * np.pi),
                        rng.uniform(-0.4, 0.4))


def stereo_board_poses(n: int, rng: np.random.Generator, points: np.ndarray, baseline: float = 120.0,
                       z_range: tuple[float, float] = (450.0, 850.0), max_tilt_deg: float = 40.0,
                       spread: float = 0.25) -> np.ndarray:
    """Board -> left-camera poses in front of both cameras of a horizontal rig.

    The board's centroid is placed at depth ``z`` (uniform in ``z_range``), at ``baseline / 2``
    plus ``+-spread z`` across and ``+-0.75 spread z`` down, tilted by 5 to ``max_tilt_deg``
    about a random in-plane axis and rolled by up to 0.4 rad.

    Parameters
    ----------
    n : int
    rng : numpy.random.Generator
    points : (P, 3) float, mm, board frame
    baseline : float, mm
    z_range : (float, float), mm
    max_tilt_deg : float, degrees
    spread : float
        Lateral range as a fraction of the depth.

    Returns
    -------
    rt_left_board : (n, 6) float
    """
    c_board = points.mean(axis=0)
    return np.array([_pose_in_front(rng, baseline / 2, c_board, z_range, spread, max_tilt_deg) for _ in range(n)])


def bridged_poses(n_per_pair: int, rng: np.random.Generator, points: np.ndarray, pitch: float = 120.0,
                  z_range: tuple[float, float] = (450.0, 800.0),
                  spread: float = 0.2) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Board -> camera-0 poses for three cameras in a row, and the views to drop.

    Half the frames are in front of cameras 0-1, half in front of 1-2; the views dropped make
    cameras 0 and 2 never see the board in the same frame (camera 2 misses the first half,
    camera 0 the second), so only camera 1 links them.

    Parameters
    ----------
    n_per_pair : int
    rng : numpy.random.Generator
    points : (P, 3) float, mm, board frame
    pitch : float, mm
        Distance between neighbouring cameras.
    z_range : (float, float), mm
    spread : float
        Lateral range as a fraction of the depth.

    Returns
    -------
    rt_cam0_board : (2 n_per_pair, 6) float
    drop : list of (frame, camera)
    """
    c_board = points.mean(axis=0)
    poses, drop = [], []
    for k in range(2 * n_per_pair):
        second = k >= n_per_pair
        poses.append(_pose_in_front(rng, pitch * (1.5 if second else 0.5), c_board, z_range, spread, 40.0))
        drop.append((k, 0 if second else 2))
    return np.array(poses), drop


def perturbed(cam: Camera, rng: np.random.Generator, rel: float = 0.01) -> Camera:
    """An initial guess as a mono calibration might give.

    Parameters
    ----------
    cam : Camera
        The true camera.
    rng : numpy.random.Generator
    rel : float
        Relative range of the focal lengths' errors.

    Returns
    -------
    Camera
        fx, fy off by up to ``rel``, the principal point by up to 5 pixels, the distortion
        scaled by 0.8; named ``guess``.
    """
    K = cam.K.copy()
    K[0, 0] *= 1 + rng.uniform(-rel, rel)
    K[1, 1] *= 1 + rng.uniform(-rel, rel)
    K[0, 2] += rng.uniform(-5, 5)
    K[1, 2] += rng.uniform(-5, 5)
    return cam.replace(K=K, dist=cam.dist * 0.8, name="guess")
