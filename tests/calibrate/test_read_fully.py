"""Which first-pass detections the second pass of ``runecal calibrate`` may skip."""

from dataclasses import replace

import numpy as np

from runecal.workflows.mono import read_fully
from runecal.camera import builtin_camera
from runecal.detect.pipeline import ImageDetections, detect_image
from runecal.targets.layout import rune_tag

from runecal.render import look_at_pose
from runecal.testing.images import render_dot_scene


def test_read_fully_means_every_tag_with_every_expected_dot():
    cam = builtin_camera("small")
    tag = rune_tag("rune129", radius=50.0)
    img, _ = render_dot_scene(cam, [(tag, look_at_pose((0.0, 0.0, 450), tag.tags[0].center, np.radians(20.0)))],
                    np.random.default_rng(2))
    det = detect_image(img, tag, path="whole.png")
    (t,) = det.tags
    assert len(t.dot_index) == t.n_expected == len(tag.points)  # the whole tag in view, read
    assert read_fully(det, tag)
    # one expected dot not read: a second pass might find it
    short = replace(t, dot_index=t.dot_index[1:])
    assert not read_fully(replace(det, tags=(short,)), tag)
    # a dot in a slot the codeword leaves empty: the reading is doubtful
    assert not read_fully(replace(det, tags=(replace(t, n_spurious=1),)), tag)
    assert not read_fully(ImageDetections(path="none.png", size=det.size), tag)
