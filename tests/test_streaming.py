"""detections.json written one image at a time: same text as the whole batch, nothing kept,
nothing left half-written; CPU time recorded next to wall time."""

import json

import numpy as np
import pytest

from runecal.camera import builtin_camera
from runecal.detect.io import detections_to_dict, write_detections
from runecal.detect.pipeline import DetectParams, ImageDetections, detect_image
from runecal.fileio import json_text
from runecal.targets.layout import rune_tag

from runecal.render import look_at_pose
from runecal.testing.images import render_dot_scene


@pytest.fixture(scope="module")
def batch():
    cam = builtin_camera("small")
    tag = rune_tag("rune129", radius=50.0)
    rng = np.random.default_rng(11)
    dets = []
    for k, tilt in enumerate((10.0, 45.0)):
        img, _ = render_dot_scene(cam, [(tag, look_at_pose((0.0, 0.0, 450), tag.tags[0].center,
                                                           np.radians(tilt)))], rng)
        dets.append(detect_image(img, tag, path=f"v{k}.png"))
    dets.append(ImageDetections(path="bad.png", size=(0, 0), reason="unreadable", skipped=True))
    return tag, dets


def test_streamed_file_is_the_batch_text_and_each_image_is_handed_on_before_the_next(tmp_path, batch):
    tag, dets = batch
    assert all(len(d.tags) == 1 for d in dets[:2])
    seen = []

    def produce():
        for k, d in enumerate(dets):
            assert len(seen) == k  # the previous image was written and passed on already
            yield d

    path = tmp_path / "d.json"
    n = write_detections(path, produce(), tag, DetectParams(), on_image=seen.append, target_path="t.json",
                         command="runecal detect x")
    assert n == 3 and seen == dets
    whole = json_text(detections_to_dict(dets, tag, DetectParams(), target_path="t.json",
                                         command="runecal detect x"), indent=None)
    assert path.read_text() == whole
    im = json.loads(whole)["images"][0]
    # the CPU time of the detection is recorded beside its wall-clock time
    assert 0 < im["cpu_ms"]["total"] and 0 < im["timings_ms"]["total"]


def test_a_failure_midway_leaves_the_previous_file(tmp_path, batch):
    tag, dets = batch
    path = tmp_path / "d.json"
    path.write_text("previous")

    def produce():
        yield dets[0]
        raise RuntimeError("worker died")

    with pytest.raises(RuntimeError):
        write_detections(path, produce(), tag)
    assert path.read_text() == "previous"
    assert [p.name for p in tmp_path.iterdir()] == ["d.json"]
