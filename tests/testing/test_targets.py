"""runecal.testing.targets: an ArUco marker the renderer draws and OpenCV reads."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import Camera
from runecal.testing.targets import aruco_target, blank_card


def test_aruco_target_matches_the_dictionary_and_is_detected_when_rendered():
    import cv2

    from runecal.render import Look, render_view

    t = aruco_target(7, side_mm=60.0, dictionary="DICT_4X4_50", margin_mm=15.0)
    bits = np.array(t.meta["aruco"]["bits"])
    assert bits.shape == (6, 6) and bits[0].all() and bits[-1].all() and bits[:, 0].all() and bits[:, -1].all()
    assert len(t.squares) == int(bits.sum())
    np.testing.assert_allclose(t.corner_xyz[:, :2], [[15, 15], [75, 15], [75, 75], [15, 75]])
    assert t.sheet_size == (90.0, 90.0)
    cam = Camera(K=np.array([[500.0, 0, 159.5], [0, 500.0, 119.5], [0, 0, 1]]), dist=np.zeros(5), size=(320, 240))
    rt = np.r_[0.2, -0.1, 0.05, -45.0, -45.0, 250.0]
    img, truth = render_view(t, cam, rt, Look(noise_sigma=1.0), np.random.default_rng(0))
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(d, p).detectMarkers(img)
    assert ids is not None and 7 in ids.ravel().tolist()
    c = corners[ids.ravel().tolist().index(7)].reshape(4, 2)
    # ArUco's corner order is the target's corner order (TL, TR, BR, BL on the print)
    assert np.max(np.linalg.norm(c - truth.corner_xy, axis=1)) < 1.0


def test_aruco_target_rejects_bad_arguments():
    with pytest.raises(ValueError):
        aruco_target(0, side_mm=0.0)
    with pytest.raises(ValueError):
        aruco_target(0, dictionary="DICT_NOPE")


def test_blank_card_has_no_ink():
    c = blank_card(40.0, 30.0)
    assert c.sheet_size == (40.0, 30.0) and len(c.points) == 0 and len(c.squares) == 0
