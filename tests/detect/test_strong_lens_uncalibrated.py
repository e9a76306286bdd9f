"""Detection without a camera under a strong lens (k1 = -0.35, wide angle): the ring search
runs on a guessed pinhole camera, wrong towards the image border, so most ring hypotheses read a
few stray dots. The readings holding most of a tag are verified first
(``RingParams.strong_fraction``): every tag must be found, each dot at its own board dot, with
few failed readings, and with the same tags as when every reading is verified as it is read."""

from dataclasses import replace

import numpy as np

from runecal.camera import builtin_camera
from runecal.detect import DetectParams, detect_image
from runecal.render import Look, render_view, sample_poses
from runecal.targets.layout import rune_board


def test_strong_lens_board_without_camera_reads_every_tag_first():
    cam = builtin_camera("strong")
    board = rune_board(family="rune129", sheet="A4")
    # a view of a 100-view session whose tags, verified as read, follow ~60 failed readings
    rt = sample_poses(cam, board, 100, np.random.default_rng(17))[5]
    img, truth = render_view(board, cam, rt, Look(blur_sigma_px=0.6, noise_sigma=2.0),
                             np.random.default_rng([17, 5, 0]))
    det = detect_image(img, board)
    assert det, det.reason
    assert det.camera_source == "estimated"
    assert sorted(t.tag_index for t in det.tags) == list(range(len(board.tags)))
    for t in det.tags:
        assert truth.dot_in_frame[t.dot_index].all()
        # a dot taken for a neighbouring slot would be >= 2.6 dot radii (> 10 px) away; the
        # ellipse centre of a whole dot is within a pixel of the projected centre (its bias)
        err = np.linalg.norm(t.xy_ellipse - truth.dot_xy[t.dot_index], axis=1)
        assert err.max() < 1.5
    assert sum(len(t) for t in det.tags) >= 0.8 * truth.dot_in_frame.sum()
    assert det.rejections.get("undecodable", 0) <= 5

    as_read = DetectParams(rings=replace(DetectParams().rings, strong_fraction=0.0, weak_failures=0))
    ref = detect_image(img, board, params=as_read)
    assert sorted(t.tag_index for t in ref.tags) == sorted(t.tag_index for t in det.tags)
    assert ref.rejections.get("undecodable", 0) > 20
