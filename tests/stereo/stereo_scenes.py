"""Synthetic stereo scenes shared by the stereo tests (known truth, seeded noise)."""

from __future__ import annotations

import numpy as np


from runecal.camera import Camera, R_from_r, builtin_camera
from runecal.stereo import compose_rt, r_from_R


def grid_points(cols: int = 16, rows: int = 11, pitch: float = 14.0) -> np.ndarray:
    """(P, 3) planar dot grid, mm, board frame (z = 0)."""
    gx, gy = np.meshgrid(np.arange(cols) * pitch, np.arange(rows) * pitch)
    return np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]


def true_rig() -> tuple[Camera, Camera, np.ndarray]:
    """Left = builtin mild camera; right = a slightly different lens; 120 mm baseline, 3 deg toe-in."""
    cl = builtin_camera("mild")
    cr = Camera(K=np.array([[1012.0, 0, 633.0], [0, 1010.5, 486.0], [0, 0, 1]]),
                dist=np.array([-0.12, 0.07, 0.0002, 0.0004, 0.0]), size=(1280, 960), name="right-true")
    rt_rl = np.r_[0.004, -0.052, 0.006, -120.0, 1.2, 2.5]
    return cl, cr, rt_rl


def look_pose(center_cam: np.ndarray, tilt_rad: float, tilt_dir: float, spin: float,
              center_board: np.ndarray) -> np.ndarray:
    """Board -> camera pose putting ``center_board`` at ``center_cam``, tilted about an in-plane axis."""
    axis = np.r_[np.cos(tilt_dir), np.sin(tilt_dir), 0.0]
    R = R_from_r(axis * tilt_rad) @ R_from_r([0, 0, spin])
    return np.r_[r_from_R(R), np.asarray(center_cam, float) - R @ center_board]


def sample_poses(n: int, rng: np.random.Generator, points: np.ndarray, baseline: float = 120.0,
                 z_range=(450.0, 850.0), max_tilt_deg: float = 40.0, spread: float = 0.25) -> np.ndarray:
    """(n, 6) board -> left poses in front of both cameras of a horizontal rig."""
    c_board = points.mean(axis=0)
    out = []
    for _ in range(n):
        z = rng.uniform(*z_range)
        c = np.r_[baseline / 2 + rng.uniform(-spread, spread) * z, rng.uniform(-spread, spread) * 0.75 * z, z]
        out.append(look_pose(c, np.radians(rng.uniform(5, max_tilt_deg)), rng.uniform(0, 2 * np.pi),
                             rng.uniform(-0.4, 0.4), c_board))
    return np.array(out)


def perturbed(cam: Camera, rng: np.random.Generator, rel: float = 0.01) -> Camera:
    """An initial guess as a mono calibration might give: K off by ~1 %, distortion by 20 %."""
    K = cam.K.copy()
    K[0, 0] *= 1 + rng.uniform(-rel, rel)
    K[1, 1] *= 1 + rng.uniform(-rel, rel)
    K[0, 2] += rng.uniform(-5, 5)
    K[1, 2] += rng.uniform(-5, 5)
    return cam.replace(K=K, dist=cam.dist * 0.8, name="guess")




__all__ = ["grid_points", "true_rig", "look_pose", "sample_poses", "perturbed", "compose_rt"]
