"""Scripts loaded as modules from their files.

A script imports its sibling ``_exp_common`` by name (its own folder is on ``sys.path`` only
when it runs as a script); here each is loaded from its path and registered in
``sys.modules`` under that name for the tests that use it.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


def _load(name: str, m: pytest.MonkeyPatch):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    m.setitem(sys.modules, name, mod)  # dataclasses look their module up while it executes
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def exp_common():
    """``scripts/_exp_common.py``."""
    with pytest.MonkeyPatch.context() as m:
        yield _load("_exp_common", m)


@pytest.fixture(scope="module")
def exp_robustness():
    """``scripts/exp_robustness.py``, with its ``_exp_common``."""
    with pytest.MonkeyPatch.context() as m:
        _load("_exp_common", m)
        yield _load("exp_robustness", m)
