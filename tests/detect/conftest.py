"""Shared fixtures of the detector tests (targets, camera, seeded rng)."""

import numpy as np
import pytest

from runecal.camera import builtin_camera


@pytest.fixture(scope="session")
def camera():
    return builtin_camera("small")


@pytest.fixture(scope="session")
def tag129():
    from runecal.targets.layout import rune_tag
    return rune_tag("rune129", radius=50.0)


@pytest.fixture(scope="session")
def tag43():
    from runecal.targets.layout import rune_tag
    return rune_tag("rune43", radius=50.0)


@pytest.fixture
def rng():
    return np.random.default_rng(20160101)
