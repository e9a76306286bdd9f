"""Fast tests of scripts/exp_robustness.py's options and output names (no experiment is run)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.fixture(scope="module")
def R(exp_robustness):
    return exp_robustness


def test_camera_option_defaults_to_mild(R):
    assert R.parse_args([]).camera == "mild"
    assert R.parse_args(["--camera", "strong"]).camera == "strong"


@pytest.mark.parametrize("camera, md, js, fig", [
    ("mild", "exp_robustness.md", "exp_robustness.json", "exp/robust_sessions.png"),
    ("strong", "exp_robustness_strong.md", "exp_robustness_strong.json", "exp/robust_sessions_strong.png")])
def test_outputs_are_named_after_the_camera(R, tmp_path, camera, md, js, fig):
    args = R.parse_args(["--camera", camera, "--out", str(tmp_path)])
    p = R.output_paths(args.out, args.camera)
    assert p == {"md": tmp_path / md, "json": tmp_path / js, "fig": tmp_path / fig}


def test_camera_description_comes_from_the_camera(R):
    from runecal.camera import builtin_camera

    d = R.camera_description(builtin_camera("strong"))
    assert d.startswith("1280x960, fx = 900, fy = 901.5") and "k1 = -0.35" in d and "k2 = 0.15" in d


def test_unknown_camera_is_a_one_line_error(tmp_path):
    r = subprocess.run([sys.executable, str(SCRIPTS / "exp_robustness.py"), "--camera", "nope", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    assert r.stderr.strip().count("\n") == 0 and "unknown built-in camera 'nope'" in r.stderr
    assert "Traceback" not in r.stderr and not any(tmp_path.iterdir())
