"""Two-pass detection of runecal calibrate (camera-less pass, rough calibration, pass with it)."""

import numpy as np
import pytest

from runecal.workflows.mono import detect_two_pass, detections_observations
from runecal.calibrate.solve import CalibrationParams
from runecal.camera import builtin_camera
from runecal.detect import detect_paths
from runecal.render import Look, render_view, sample_poses
from runecal.targets.layout import rune_board


def _render(d, target, cam, poses, views, look, seed_of):
    """Write views ``views`` of ``poses`` to ``d``; their paths and truths."""
    import cv2

    files, truths = [], []
    for i in views:
        img, tr = render_view(target, cam, poses[i], look, np.random.default_rng(seed_of(i)))
        p = d / f"v{i:02d}.png"
        cv2.imwrite(str(p), img)
        files.append(str(p))
        truths.append(tr)
    return files, truths


@pytest.fixture(scope="module")
def strong_session(tmp_path_factory):
    cam = builtin_camera("strong")
    board = rune_board("rune129", sheet="A4")
    poses = sample_poses(cam, board, 10, np.random.default_rng(0))  # corner views first: small, squeezed tags
    files, truths = _render(tmp_path_factory.mktemp("strong"), board, cam, poses, range(10), Look(),
                            lambda i: [0, i])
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
    obs, _ = detections_observations(two, board)
    assert obs.n_views >= 8


def test_seed_grows_while_it_reads_too_few_views(strong_session, tmp_path):
    import cv2

    from runecal.workflows.mono import SEED_MIN_READ, seed_indices

    cam, board, files, truths = strong_session
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((cam.size[1], cam.size[0]), 200, np.uint8))
    first = seed_indices(16, 6)
    assert first == [0, 3, 6, 9, 12, 15]
    # half of the first seed is blank paper: it reads 3 views, fewer than SEED_MIN_READ
    empty = {0, 6, 12}
    real = iter(files * 2)
    session = [str(blank) if i in empty else next(real) for i in range(16)]
    dets, notes = detect_two_pass(session, board, CalibrationParams(), progress=False, seed_views=6)
    grown = sorted(set(first) | set(seed_indices(16, 12)))
    assert SEED_MIN_READ > 3
    assert any(f"pass 1 (camera-less) in {len(grown)} of 16 images" in n for n in notes), notes
    assert not any(dets[i].tags for i in empty)
    assert sum(bool(d.tags) for d in dets) >= 12


@pytest.fixture(scope="module")
def large_tag_session(tmp_path_factory):
    """Views of one RUNE-129 filling A4 under the strong lens that the camera-less pass cannot read
    (its outer rings reach the lens's border; chosen from 30 sampled poses, see lens_scan)."""
    cam = builtin_camera("strong")
    tag = rune_board("rune129", sheet="A4", grid=(1, 1))
    poses = sample_poses(cam, tag, 30, np.random.default_rng(0))
    files, truths = _render(tmp_path_factory.mktemp("large_tag"), tag, cam, poses, (0, 1, 3, 6, 12),
                            Look(blur_sigma_px=0.6, noise_sigma=2.0), lambda i: [0, i, 0])
    return cam, tag, files, truths


def test_lens_scan_reads_large_tags_the_pinhole_pass_cannot(large_tag_session):
    from dataclasses import replace

    from runecal.workflows.mono import lens_scan
    from runecal.detect.pipeline import DetectParams

    cam, tag, files, truths = large_tag_session
    fast = replace(DetectParams(), rings=replace(DetectParams().rings, max_failures=2))
    one = detect_paths(files, tag, params=fast, progress=False)
    assert not any(d.tags for d in one)
    dets, n_tried, n_found = lens_scan(list(one), tag, fast)
    assert n_tried == len(files) and n_found >= len(files) - 1
    for d, tr in zip(dets, truths):
        if not d.tags:
            continue
        # the right dots (neighbouring slots of this tag are >= 12 px apart in these views), bias-
        # corrected with the trial lens: measured 0.007-0.017 px median, <= 0.1 px worst
        e = np.linalg.norm(d.board.xy - tr.dot_xy[d.board.point_index], axis=1)
        assert len(e) >= 60 and np.median(e) < 0.05 and np.max(e) < 0.5, (len(e), np.median(e), np.max(e))


def test_two_pass_calibrates_a_session_only_the_lens_scan_can_start(large_tag_session):
    cam, tag, files, truths = large_tag_session
    two, notes = detect_two_pass(files, tag, CalibrationParams(), progress=False)
    assert any("lens scan" in n for n in notes) and any("second detection pass" in n for n in notes), notes
    found = [(d, tr) for d, tr in zip(two, truths) if d.tags]
    assert len(found) == len(files)
    for d, tr in found:
        e = np.linalg.norm(d.board.xy - tr.dot_xy[d.board.point_index], axis=1)
        # with the rough calibration's lens: whole rings, right labels, centres at the noise
        # (0.005-0.01 px per coordinate at blur 0.6 px, noise 2; measured <= 0.021 px worst)
        assert len(e) >= 66 and np.median(e) < 0.015 and np.max(e) < 0.06, (len(e), np.median(e), np.max(e))


def test_camera_less_pass_on_a_seed_of_the_images_reads_the_same(strong_session):
    from runecal.workflows.mono import seed_indices

    cam, board, files, truths = strong_session
    assert seed_indices(10, 6) == [0, 2, 4, 5, 7, 9] and seed_indices(4, 6) == [0, 1, 2, 3]
    every, _ = detect_two_pass(files, board, CalibrationParams(), progress=False, seed_views=None)
    seeded, notes = detect_two_pass(files, board, CalibrationParams(), progress=False, seed_views=6)
    assert any("pass 1 (camera-less) in 6 of 10 images" in n for n in notes), notes
    n_every = sum(0 if d.board is None else len(d.board) for d in every)
    n_seeded = sum(0 if d.board is None else len(d.board) for d in seeded)
    # the images outside the seed are read once, with the seed's rough camera: as many dots
    # (pass 2 reads with a camera either way), and the right ones
    assert n_seeded >= 0.98 * n_every, (n_seeded, n_every)
    for i in sorted(set(range(10)) - set(seed_indices(10, 6))):
        d, tr = seeded[i], truths[i]
        if d.board is None:
            continue
        e = np.linalg.norm(d.board.xy - tr.dot_xy[d.board.point_index], axis=1)
        assert np.all(tr.dot_visible[d.board.point_index]) and np.median(e) < 0.05 and np.max(e) < 1.0
