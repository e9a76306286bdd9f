"""Shared fixtures for the renderer tests: small cameras, synthetic targets, exact disc areas."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import Camera
from runecal.render.synthetic import random_rune_target, simple_chessboard


@pytest.fixture
def pinhole_small() -> Camera:
    """160x120, f = 400 px, no distortion."""
    return Camera(K=np.array([[400.0, 0, 79.5], [0, 400.0, 59.5], [0, 0, 1]]), dist=np.zeros(5), size=(160, 120))


@pytest.fixture
def distorted_small() -> Camera:
    """320x240 with the builtin 'strong' lens's distortion over the same field of view (opencv8)."""
    return Camera(K=np.array([[225.0, 0, 162.05], [0, 225.4, 117.97], [0, 0, 1]]),
                  dist=np.array([-0.35, 0.15, 0.0008, -0.0004, -0.03, 0.01, -0.005, 0.002]), size=(320, 240))


@pytest.fixture
def rune_target():
    return random_rune_target(np.random.default_rng(7), family="rune129", centers=((60.0, 60.0), (175.0, 60.0)),
                              radius=40.0, sheet=(235.0, 120.0))


@pytest.fixture
def chessboard():
    return simple_chessboard(inner=(5, 4), square=20.0)
