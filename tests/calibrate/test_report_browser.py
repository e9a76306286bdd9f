"""The calibration report rendered by a real headless browser (Debian's chromium): the page loads
with its figures. Skipped where no browser is installed."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(not any(shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome")),
                                reason="no headless browser installed")


def test_report_screenshot(grid, tmp_path):
    import cv2

    from runecal.camera import builtin_camera
    from runecal.calibrate import CalibrationParams, calibrate
    from runecal.observations import synthetic_observations
    from runecal.calibrate.report import write_report
    from runecal.testing.synthetic import sample_views

    cam = builtin_camera("mild")
    obs = synthetic_observations(cam, grid[0], sample_views(cam, (297.0, 210.0), 8, np.random.default_rng(5)), 0.1,
                                 np.random.default_rng(6))
    res = calibrate(obs, grid[0], CalibrationParams(deformation="none", max_iterations=0))
    index = write_report(res, tmp_path / "rep")
    shot = tmp_path / "shot.png"
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "report_screenshot.py"), str(index), "-o", str(shot),
                        "--height", "2500"], capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (2500, 1100)
    # the figures loaded: they are in colour (colour maps, arrows) where the page's text and table
    # are black on white; a page whose images are broken shows next to no colour
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    assert float((hsv[..., 1] > 60).mean()) > 0.02
