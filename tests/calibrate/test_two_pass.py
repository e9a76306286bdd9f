"""Two-pass detection of runecal calibrate (camera-less pass, rough calibration, pass with it)."""

import numpy as np
import pytest

from runecal.calibrate.pipeline import detect_two_pass, observations_from_image_detections
from runecal.calibrate.solve import CalibrationParams
from runecal.camera import builtin_camera
from runecal.detect import detect_paths
from runecal.render import Look, render_view, sample_poses
from runecal.targets.layout import rune_board


@pytest.fixture(scope="module")
def strong_session(tmp_path_factory):
    import cv2

    cam = builtin_camera("strong")
    board = rune_board("rune129", sheet="A4")
    rng = np.random.default_rng(0)
    poses = sample_poses(cam, board, 10, rng)  # corner views first: small, squeezed tags
    d = tmp_path_factory.mktemp("strong")
    files, truths = [], []
    for i, rt in enumerate(poses):
        img, tr = render_view(board, cam, rt, Look(), np.random.default_rng([0, i]))
        p = d / f"v{i:02d}.png"
        cv2.imwrite(str(p), img)
        files.append(str(p))
        truths.append(tr)
    return cam, board, files, truths


def test_second_pass_adds_dots_and_they_are_right(strong_session):
    cam, board, files, truths = strong_session
    one = detect_paths(files, board, progress=False)
    two, notes = detect_two_pass(files, board, CalibrationParams(), progress=False)
    assert any("second detection pass" in n for n in notes), notes
    n1 = [0 if d.board is None else len(d.board) for d in one]
    n2 = [0 if d.board is None else len(d.board) for d in two]
    # pass 1 uses a cheaper search than `one`; pass 2 (with the rough camera) must beat both
    assert sum(n2) > sum(n1), (n1, n2)
    for d, tr in zip(two, truths):
        if d.board is None:
            continue
        e = np.linalg.norm(d.board.xy - tr.dot_xy[d.board.point_index], axis=1)
        assert np.all(tr.dot_visible[d.board.point_index])
        # the right dots (neighbouring slots are >= 5 px apart even in the squeezed corners);
        # tiny corner dots are biased up to ~0.3 px here (the loop's re-localisation fixes them)
        assert np.median(e) < 0.05 and np.max(e) < 1.0
    obs, _, _ = observations_from_image_detections(two, board)
    assert obs.n_views >= 8
