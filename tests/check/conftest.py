"""Synthetic check sessions (seeded, no images): a calibration of a known camera and its files."""

import numpy as np
import pytest

from runecal.calibrate import CalibrationParams, calibrate
from runecal.observations import synthetic_observations
from runecal.camera import Camera
from runecal.render import sample_poses
from runecal.targets.model import read_target

TARGET = "targets/rune129_a4_1tag.json"
#: Centre noise per coordinate of the synthetic detections, pixels.
SIGMA = 0.05


def true_camera() -> Camera:
    return Camera(K=np.array([[520.0, 0, 321.3], [0, 520.0, 238.7], [0, 0, 1]]),
                  dist=np.array([-0.12, 0.06, 0.0004, -0.0003, 0.0]), size=(640, 480), name="true")


def session(camera: Camera, points, target, seed: int, n_views: int = 10):
    """Observations of ``n_views`` poses (``sample_poses``) through ``camera``, noise SIGMA."""
    rng = np.random.default_rng(seed)
    rt = sample_poses(camera, target, n_views, rng)
    return synthetic_observations(camera, points, rt, SIGMA, rng, margin_px=2.0)


@pytest.fixture(scope="session")
def target():
    from pathlib import Path

    return read_target(Path(__file__).resolve().parents[2] / TARGET)


@pytest.fixture(scope="session")
def calibration(target):
    """CalibrationResult of a 10-view session of the true camera."""
    return calibrate(session(true_camera(), target.points, target, 1), target.points,
                     CalibrationParams(max_iterations=0))
