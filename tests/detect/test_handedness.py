"""Handedness of a reading: a camera sees the printed side, so the board -> image map keeps the
print's orientation (``s08_decode_verify.mirrored``).

A tag whose codeword, read backwards, is a rotation of itself (RUNE-129 id 24) is its own
mirror image up to a rotation: a hypothesis that labels its dots as the print seen in a mirror
associates every dot, with no decoding error, each on the wrong slot (tens of pixels off). The
verifier must refuse it and keep the true labelling.
"""

from types import SimpleNamespace

import numpy as np

from runecal.camera import R_from_r
from runecal.detect import TagParams
from runecal.detect.ellipses import find_ellipses
from runecal.detect.s06_planes import dot_planes
from runecal.detect.s07_rings import slot_in_image
from runecal.detect.s08_decode_verify import TagVerifier, mirrored
from runecal.render import Look, look_at_pose, render_view
from runecal.targets.layout import rune_tag


def _self_mirror(tg):
    """A reflection F (3x3, board mm) that maps tag 0's dots onto its dots, or None."""
    c = np.asarray(tg.tags[0].center, float)
    xy = tg.dot_xyz[tg.dot_tag == 0, :2]
    for m in range(86):
        phi = np.pi * m / 86
        R = np.array([[np.cos(2 * phi), np.sin(2 * phi)], [np.sin(2 * phi), -np.cos(2 * phi)]])
        y = (xy - c) @ R.T + c
        d = np.linalg.norm(y[:, None] - xy[None], axis=2).min(axis=1)
        if np.all(d < 1e-6):
            F = np.eye(3)
            F[:2, :2] = R
            F[:2, 2] = c - R @ c
            return F
    return None


def test_mirrored_hypothesis_of_a_self_mirror_tag_is_refused(camera):
    tg = rune_tag("rune129", tag_id=24, radius=50.0)
    F = _self_mirror(tg)
    assert F is not None, "RUNE-129 id 24 is expected to be its own mirror image up to a rotation"
    rt = look_at_pose((0.0, 0.0, 430.0), tg.tags[0].center, np.radians(25), np.radians(40), np.radians(15))
    img, truth = render_view(tg, camera, rt, Look(), np.random.default_rng(3))
    ell = find_ellipses(img)
    R = R_from_r(rt[:3])
    Hb = np.column_stack([R[:, 0], R[:, 1], rt[3:]])  # board (mm) -> normalized image, the truth
    dec = SimpleNamespace(id=24, original_id=24, rotation=0, errors=0, erasures=0, margin=30)

    def verifier():
        return TagVerifier(tg, dot_planes(ell.conic, camera), ell, camera, slot_in_image(camera), TagParams(),
                           gray=img)

    assert not mirrored(Hb, tg.tags[0].center) and mirrored(Hb @ F, tg.tags[0].center)
    good = verifier().finish("rune129", Hb, 0, dec)
    assert good is not None
    err = np.linalg.norm(good.xy - truth.dot_xy[good.dot_index], axis=1)
    assert len(good.dot_index) >= 0.95 * truth.dot_visible.sum() and err.max() < 0.5
    # the mirrored labelling finds a dot in every slot of the codeword (it would pass every other
    # check: that is the failure mode), but is refused for its handedness
    ver = verifier()
    assert ver.finish("rune129", Hb @ F, 0, dec) is None
    assert ver.rejections == {"mirrored reading": 1}
