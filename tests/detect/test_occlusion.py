"""Occlusion (paper Table 2 protocol, via ``runecal.render``): a wedge occluder hides a fraction
of one tag's dots. The paper's detector loses RUNE-129 at 70% (67%) and RUNE-43 from 10%; ours
must keep both (RUNE-129 to 70 % and beyond, RUNE-43 well past 10 %), which rests on two things tested here: the paper level is
measured between the layers of visible sectors (not in the empty slots, which a large occluder
mostly hides), and a RUNE-129 word with more erasures than the code corrects is matched against
the target's codewords (``TagParams.match_min_known``)."""

import numpy as np
import pytest

from runecal.detect import TagParams, detect_image
from runecal.render import Look, look_at_pose, render_view



@pytest.mark.parametrize("family, fraction, seed", [("rune129", 0.5, 1), ("rune129", 0.7, 2),
                                                    ("rune129", 0.7, 3), ("rune43", 0.2, 4)])
def test_occluded_tag_is_recognised(family, fraction, seed, camera, tag129, tag43):
    rng = np.random.default_rng(seed)
    tg = tag129 if family == "rune129" else tag43
    rt = look_at_pose((0.0, 0.0, rng.uniform(380, 480)), tg.tags[0].center,
                      np.radians(rng.uniform(0, 40)), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
    img, truth = render_view(tg, camera, rt, Look(occlude_fraction=fraction, occlude_tag=0), rng)
    assert truth.dot_occluded.mean() >= fraction - 0.05
    det = detect_image(img, tg, camera=camera)
    assert det, det.reason
    (d,) = det.tags
    assert (d.family, d.id) == (family, tg.tags[0].id)
    # no dot under the occluder is reported; those next to its edge (which the truth marks as
    # occluded within 1.5 px) are whole and must be accurate, every one at its own board dot
    err = np.linalg.norm(d.xy - truth.dot_xy[d.dot_index], axis=1)
    assert err.max() < 0.25
    assert truth.dot_in_frame[d.dot_index].all()
    # the hidden dots are not counted as expected (they are erasures, not missing dots)
    assert len(d) <= d.n_expected <= len(d) + 3


def test_rune129_heavy_occlusion_needs_the_target_match(camera, tag129):
    rng = np.random.default_rng(2)
    rt = look_at_pose((0.0, 0.0, 430), tag129.tags[0].center, np.radians(20), np.radians(50), np.radians(10))
    img, _ = render_view(tag129, camera, rt, Look(occlude_fraction=0.7, occlude_tag=0), rng)
    from runecal.detect import DetectParams
    off = DetectParams(tags=TagParams(target_match=False))
    assert not detect_image(img, tag129, camera=camera, params=off)  # 30 erasures > d - 1 = 29
    assert detect_image(img, tag129, camera=camera)


def test_match_min_known_validated():
    with pytest.raises(ValueError):
        TagParams(match_min_known=0)
    assert TagParams().match_min_known is None
