"""Dots far larger than the threshold window (close-ups): found and fitted to the noise floor."""

import numpy as np
from scipy.spatial import cKDTree

from runecal.camera import Camera
from runecal.detect.conics import ellipse_from_conic, project_circle_conic
from runecal.detect.dots import EllipseParams
from runecal.detect.ellipses import find_ellipses
from runecal.testing.images import render_dots

CAM = Camera(K=np.array([[1100.0, 0, 639.5], [0, 1100.0, 479.5], [0, 0, 1]]), dist=np.zeros(5),
             size=(1280, 960))


def test_dots_of_300_to_410_px_across():
    """Three dots of 30 mm radius ~200 mm away, tilted 30 deg: 150-205 px semi-major axes,
    three to six times the 61 px threshold window (their centres are hollow in the binary
    image)."""
    rng = np.random.default_rng(21)
    centers = np.array([[-45.0, -36.0, 0.0], [45.0, -36.0, 0.0], [0.0, 40.0, 0.0]])
    rt = np.array([np.radians(30.0), np.radians(8.0), 0.0, 0.0, 0.0, 195.0])
    img = render_dots(CAM, rt, centers, 30.0, rng, blur=1.0, noise=2.0, ss=2)
    true_c, true_ax, _ = ellipse_from_conic(project_circle_conic(CAM.K, rt, centers, 30.0))
    assert true_ax[:, 0].min() > 150 and true_ax[:, 0].max() < 210
    E = find_ellipses(img)
    d, j = cKDTree(E.center).query(true_c)
    # the edge-model fit over ~2000 edge pixels (2 DN noise, 160 DN step): 0.01-0.02 px
    assert np.all(d < 0.06), d
    assert np.all(E.residual[j] <= EllipseParams().max_residual_px)  # sub-pixel fits
    assert np.abs(E.axes[j] - true_ax).max() < 0.06
    assert len(E) == len(centers)  # nothing spurious (the hollows are not dots)
