"""Synthetic N-camera rigs shared by the rig tests (known truth, seeded noise)."""

from __future__ import annotations

import numpy as np

from runecal.camera import Camera, builtin_camera

from ..stereo.stereo_scenes import grid_points, look_pose, perturbed

__all__ = ["three_cameras", "bridged_poses", "grid_points", "perturbed"]


def three_cameras() -> tuple[list[Camera], np.ndarray]:
    """Three cameras in a row, 120 mm apart, each toed in by ~2 deg; ``rt_cam_ref`` with cam0 the reference."""
    c0 = builtin_camera("mild")
    c1 = Camera(K=np.array([[1012.0, 0, 633.0], [0, 1010.5, 486.0], [0, 0, 1]]),
                dist=np.array([-0.12, 0.07, 0.0002, 0.0004, 0.0]), size=(1280, 960), name="true1")
    c2 = Camera(K=np.array([[995.0, 0, 642.0], [0, 996.0, 478.0], [0, 0, 1]]),
                dist=np.array([-0.09, 0.05, -0.0003, 0.0001, 0.0]), size=(1280, 960), name="true2")
    rt = np.array([np.zeros(6),
                   np.r_[0.004, -0.035, 0.006, -120.0, 1.2, 2.5],
                   np.r_[-0.003, -0.07, -0.004, -241.0, -0.8, 6.0]])
    return [c0, c1, c2], rt


def bridged_poses(n_per_pair: int, rng: np.random.Generator, points: np.ndarray, pitch: float = 120.0,
                  z_range=(450.0, 800.0), spread: float = 0.2) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Board -> cam0 poses: half in front of cameras 0-1, half in front of 1-2; and the views to drop.

    Returns the (2 n, 6) poses and the (frame, camera) views that are removed so that cameras 0
    and 2 never see the board in the same frame (camera 2 misses the first half, camera 0 the
    second).
    """
    c_board = points.mean(axis=0)
    poses, drop = [], []
    for k in range(2 * n_per_pair):
        second = k >= n_per_pair
        z = rng.uniform(*z_range)
        c = np.r_[pitch * (1.5 if second else 0.5) + rng.uniform(-spread, spread) * z,
                  rng.uniform(-spread, spread) * 0.75 * z, z]
        poses.append(look_pose(c, np.radians(rng.uniform(5, 40)), rng.uniform(0, 2 * np.pi),
                               rng.uniform(-0.4, 0.4), c_board))
        drop.append((k, 0 if second else 2))
    return np.array(poses), drop
