"""Shared synthetic sessions for the calibration tests (seeded, no images)."""

import numpy as np
import pytest

from runecal.camera import builtin_camera
from runecal.testing.synthetic import planar_dot_grid, sample_views


@pytest.fixture(scope="session")
def grid():
    """(points (P, 3) mm, radii (P,) mm) of an A4 sheet of dots every 12 mm."""
    return planar_dot_grid()


@pytest.fixture(scope="session", params=["mild", "strong"])
def session(request, grid):
    """(camera, points, rt_cam_board (20, 6)) for each built-in camera."""
    cam = builtin_camera(request.param)
    rts = sample_views(cam, (297.0, 210.0), 20, np.random.default_rng(11))
    return cam, grid[0], rts
