"""Slot evidence (TagParams.infer_occlusion): an empty slot whose image is not paper is an erasure.

A card, a thumb or the image border cut through sectors, so a hidden dot's slot reads "empty"
(a wrong symbol, 2 units of the ``2t + e <= d - 1`` budget) unless its image says it is not
paper (an erasure, 1 unit). Tested on synthetic slot readings of a rendered tag (paper, an
occluder, outside the image), on a card-occluded render the plain reading cannot decode, and
by a small fuzz of card and blob occluders for wrong ids.
"""

import cv2
import numpy as np
import pytest

from runecal.camera import R_from_r
from runecal.detect import DetectParams, TagParams, detect_image
from runecal.detect.ellipses import find_ellipses
from runecal.detect.layout import layer_radii, slot_coordinates
from runecal.detect.s06_planes import dot_planes
from runecal.detect.s07_rings import RingCandidate, slot_in_image
from runecal.detect.s08_decode_verify import TagVerifier
from runecal.render import Look, look_at_pose, render_view
from runecal.targets.model import RING_TO_DOT


PAPER = 0.85 * 255


def _paint_halfplane(img, p0, nrm, level, ss=4):
    """Grey card over the half-plane (q - p0) . nrm > 0 (pixels), anti-aliased and blurred 0.6 px."""
    h, w = img.shape
    tang = np.array([-nrm[1], nrm[0]])
    far = 4.0 * max(w, h)
    P = np.array([p0 + far * tang, p0 + far * tang + far * nrm, p0 - far * tang + far * nrm, p0 - far * tang])
    return _paint_polygon(img, P, level, ss)


def _paint_polygon(img, P, level, ss=4, texture=None):
    h, w = img.shape
    m = np.zeros((h * ss, w * ss), np.uint8)
    Q = np.round((np.asarray(P) * ss + (ss - 1) / 2.0) * 16).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(m, [Q], 1, lineType=cv2.LINE_8, shift=4)
    a = cv2.GaussianBlur(cv2.resize(m.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA), (0, 0), 0.6)
    occ = np.full((h, w), float(level), np.float32) + (0 if texture is None else texture)
    return np.clip(np.rint(img * (1 - a) + occ * a), 0, 255).astype(np.uint8)


def _reading(tg, camera, rt, hidden):
    """The ideal slot reading of tag 0 at pose ``rt``: a dot where the codeword has one and it
    is not ``hidden`` ((L, 43) bool), else empty; and its grid (tag-reference -> normalized)."""
    tag = tg.tags[0]
    R = R_from_r(rt[:3])
    Hb = np.column_stack([R[:, 0], R[:, 1], rt[3:]])
    Hr = Hb @ np.array([[tag.radius, 0, tag.center[0]], [0, tag.radius, tag.center[1]], [0, 0, 1]])
    L = 3
    has_dot = np.zeros((L, 43), bool)
    sel = tg.dot_tag == 0
    has_dot[tg.dot_layer[sel], tg.dot_sector[sel]] = True
    state = np.where(has_dot & ~hidden, 1, 0).astype(np.int8)
    return RingCandidate(family="rune129", slot_dot=np.full((L, 43), -1), slot_state=state, H=Hr / Hr[2, 2],
                         pair=(0, 1)), has_dot


def _slot_px(tg, camera, rt):
    """(L, 43, 5, 2) pixels of the 5 sample points of every slot, and the dot radius (L,) mm."""
    tag = tg.tags[0]
    t = slot_coordinates("rune129")
    r = layer_radii("rune129") / RING_TO_DOT
    offs = np.array([[0, 0], [0.6, 0], [-0.6, 0], [0, 0.6], [0, -0.6]])
    pts = t[..., None, :] + r[:, None, None, None] * offs
    b = tag.center + tag.radius * pts
    q = camera.project_board(rt, np.concatenate([b.reshape(-1, 2), np.zeros((b.size // 2, 1))], 1))
    return q.reshape(pts.shape)


def _verifier(tg, camera, img):
    ell = find_ellipses(img)
    return TagVerifier(tg, dot_planes(ell.conic, camera), ell, camera, slot_in_image(camera), TagParams(), gray=img)


@pytest.fixture(scope="module")
def view(camera, tag129):
    rt = look_at_pose((0.0, 0.0, 420), tag129.tags[0].center, np.radians(25), np.radians(40), np.radians(15))
    img, truth = render_view(tag129, camera, rt, Look(), np.random.default_rng(11))
    return rt, img, truth


def test_paper_slots_are_not_erased(camera, tag129, view):
    rt, img, _ = view
    cand, has_dot = _reading(tag129, camera, rt, np.zeros((3, 43), bool))
    occ = _verifier(tag129, camera, img)._occluded(cand)
    assert not occ.any()  # every empty slot of a clean tag shows paper


@pytest.mark.parametrize("level", [0.1, 0.45, 0.72])
def test_slots_under_a_card_are_erased(camera, tag129, view, level):
    """A grey card from 0.1 to 0.72 of full scale (the paper is 0.85): the slots under it are
    erasures, including those of the dots it hides; the visible empty slots are not."""
    rt, img, _ = view
    c = camera.project_board(rt, np.array([[*tag129.tags[0].center, 0.0]]))[0]
    nrm = np.array([np.cos(0.7), np.sin(0.7)])
    p0 = c - 15.0 * nrm  # the card covers a bit more than half the tag
    occl = _paint_halfplane(img.astype(np.float32), p0, nrm, 255 * level)
    q = _slot_px(tag129, camera, rt)
    s = (q - p0) @ nrm  # (L, 43, 5) signed distance into the card, pixels
    under = (s > 1.5).all(axis=-1)
    clear = (s < -2.5).all(axis=-1)
    sel = tag129.dot_tag == 0
    dot_under = np.zeros((3, 43), bool)
    dot_under[tag129.dot_layer[sel], tag129.dot_sector[sel]] = True
    # the hidden dots: those whose outline (1.3 x the slot's sample radius) meets the card
    hidden = dot_under & (s.max(axis=-1) > -3.0)
    cand, has_dot = _reading(tag129, camera, rt, hidden)
    occ = _verifier(tag129, camera, occl)._occluded(cand)
    empty = cand.slot_state == 0
    assert (occ[empty & under]).all()
    assert (occ[hidden & under]).all()
    assert not occ[empty & clear].any()


def test_slots_outside_the_image_are_erased(camera, tag129):
    rt = look_at_pose((-200.0, 0.0, 420), tag129.tags[0].center, np.radians(10))
    img, _ = render_view(tag129, camera, rt, Look(), np.random.default_rng(12))
    q = _slot_px(tag129, camera, rt)
    w, h = camera.size
    out = ((q[..., 0] < -0.5) | (q[..., 0] > w - 0.5) | (q[..., 1] < -0.5) | (q[..., 1] > h - 0.5)).any(axis=-1)
    inside = ((q[..., 0] > 2) & (q[..., 0] < w - 3) & (q[..., 1] > 2) & (q[..., 1] < h - 3)).all(axis=-1)
    assert out.sum() > 10 and inside.sum() > 30
    cand, _ = _reading(tag129, camera, rt, out)
    occ = _verifier(tag129, camera, img)._occluded(cand)
    empty = cand.slot_state == 0
    assert occ[empty & out].all()
    assert not occ[empty & inside].any()


def _card_view(tg, camera, seed, fraction, level):
    """A render of tag 0 with a card over ``fraction`` of its dots (by their centres)."""
    rng = np.random.default_rng(seed)
    rt = look_at_pose((0.0, 0.0, rng.uniform(350, 450)), tg.tags[0].center,
                      np.radians(rng.uniform(0, 40)), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
    img, truth = render_view(tg, camera, rt, Look(), rng)
    ang = rng.uniform(0, 2 * np.pi)
    nrm = np.array([np.cos(ang), np.sin(ang)])
    s = truth.dot_xy @ nrm
    p0 = nrm * np.quantile(s, 1 - fraction)
    return _paint_halfplane(img.astype(np.float32), p0, nrm, 255 * level), truth, rng


def test_card_over_most_of_a_tag_is_decoded_with_the_evidence(camera, tag129):
    img, truth, _ = _card_view(tag129, camera, seed=21, fraction=0.65, level=0.4)
    plain = detect_image(img, tag129, camera=camera, params=DetectParams(tags=TagParams(infer_occlusion=False)))
    assert not plain  # the hidden dots read as empty slots: too many symbol errors
    det = detect_image(img, tag129, camera=camera)
    assert det, det.reason
    (d,) = det.tags
    assert d.id == tag129.tags[0].id
    err = np.linalg.norm(d.xy - truth.dot_xy[d.dot_index], axis=1)
    assert err.max() < 0.25 and len(d) >= 15


def test_no_wrong_ids_under_cards_and_blobs(camera, tag129):
    """Fuzz: cards and textured blobs over 50-85 % of the dots, dark to paper-light, and
    clutter without any tag; every detection must carry the right id and its own dots."""
    found = 0
    n = 10
    for k in range(n):
        if k % 2 == 0:
            img, truth, rng = _card_view(tag129, camera, seed=100 + k, fraction=0.5 + 0.035 * k,
                                         level=[0.1, 0.4, 0.6, 0.75, 0.9][k // 2])
        else:
            rng = np.random.default_rng(100 + k)
            rt = look_at_pose((0.0, 0.0, rng.uniform(350, 450)), tag129.tags[0].center,
                              np.radians(rng.uniform(0, 40)), np.radians(rng.uniform(0, 180)))
            img, truth = render_view(tag129, camera, rt, Look(background="texture"), rng)
            c = truth.dot_xy.mean(axis=0) + rng.uniform(-20, 20, 2)
            th = np.linspace(0, 2 * np.pi, 60, endpoint=False)
            rr = 1 + 0.15 * np.cos(3 * th + rng.uniform(0, 6)) + 0.1 * np.cos(5 * th + rng.uniform(0, 6))
            rad = np.quantile(np.linalg.norm(truth.dot_xy - c, axis=1), rng.uniform(0.5, 0.85))
            P = c + rad * rr[:, None] * np.stack([np.cos(th), np.sin(th)], -1)
            tex = cv2.GaussianBlur(rng.normal(0, 12, img.shape).astype(np.float32), (0, 0), 2.0)
            img = _paint_polygon(img.astype(np.float32), P, 255 * rng.uniform(0.1, 0.7), texture=tex)
        det = detect_image(img, tag129, camera=camera)
        for d in det.tags:
            assert d.id == tag129.tags[0].id
            err = np.linalg.norm(d.xy - truth.dot_xy[d.dot_index], axis=1)
            assert np.median(err) < 0.5 and np.mean(err > 1.0) < 0.05
        found += bool(det)
    assert found >= 3  # the decoder is exercised, not only the rejections
