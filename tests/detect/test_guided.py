"""Board-guided completion (TagParams.board_guided), re-detection from stored ellipses and the
ring search's failure budget (RingParams.max_failures)."""

from dataclasses import replace

import numpy as np
import pytest

from runecal.detect import DetectParams, RingParams, TagParams, detect_image
from runecal.targets.layout import rune_board

from runecal.render import look_at_pose
from runecal.testing.images import render_dot_scene

NO_GUIDE = DetectParams(tags=replace(TagParams(), board_guided=False))


@pytest.fixture(scope="module")
def board():
    return rune_board("rune129", sheet="A4")


def _view(camera, board, ox, seed=5):
    rt = look_at_pose((ox, 0, 420), np.array(board.sheet_size) / 2, np.radians(20), np.radians(30))
    img, (truth,) = render_dot_scene(camera, [(board, rt)], np.random.default_rng(seed))
    vis = np.array([truth["visible"][board.dot_tag == i].mean() for i in range(len(board.tags))])
    return img, truth, vis


@pytest.mark.parametrize("ox", [220.0, 310.0])
def test_tags_cut_by_the_border_are_found_from_the_board(camera, board, ox):
    img, truth, vis = _view(camera, board, ox)
    alone = detect_image(img, board, camera=camera, params=NO_GUIDE)
    det = detect_image(img, board, camera=camera)
    found_alone = {d.tag_index for d in alone.tags}
    found = {d.tag_index: d for d in det.tags}
    assert found_alone <= set(found)
    extra = set(found) - found_alone
    # the partly visible tags (a fifth to a half of their dots in the image) are all found; those
    # the search alone cannot read (its slot evidence reads some of them), the layout predicts
    partly = {i for i in range(len(board.tags)) if 0.2 < vis[i] < 0.5}
    assert partly and partly <= set(found), (vis, set(found))
    assert extra or partly <= found_alone, (vis, found_alone)
    for ti in extra:
        d = found[ti]
        assert d.guided and 0.2 < vis[ti] < 0.5
        assert d.id == board.tags[ti].id
        assert np.all(board.dot_tag[d.dot_index] == ti)
        assert truth["visible"][d.dot_index].all()
        # as accurate as a decoded tag's dots (the renderer's noise: ~0.01-0.02 px)
        err = np.linalg.norm(d.xy - truth["xy"][d.dot_index], axis=1)
        assert np.sqrt(np.mean(err ** 2)) < 0.05
        # dots cut by the image border are not fitted
        assert len(d) >= 0.8 * truth["visible"][board.dot_tag == ti].sum()
    assert sum(not d.guided for d in det.tags) >= 1  # the first tag is always decoded


def test_guided_search_rejects_a_print_with_other_codes(camera, board):
    # the print carries the target's ids in cells 0 and 3 only; the other cells hold other
    # tags at exactly the predicted places: the layout must not make them the target's
    from runecal.coding import get_family

    ids = [t.id for t in board.tags]
    spare = [int(i) for i in get_family("rune129").ids[1000:1004]]
    other = rune_board("rune129", sheet="A4", ids=[ids[0], *spare[:2], ids[3], *spare[2:]])
    assert np.allclose(other.dot_xyz[other.dot_tag == 0], board.dot_xyz[board.dot_tag == 0])
    rt = look_at_pose((0.0, 0.0, 420), np.array(other.sheet_size) / 2, np.radians(20), np.radians(30))
    img, _ = render_dot_scene(camera, [(other, rt)], np.random.default_rng(3))
    det = detect_image(img, board, camera=camera)
    assert {d.tag_index for d in det.tags} == {0, 3}
    assert det.rejections.get("dots in empty slots", 0) + det.rejections.get("fit residual too large", 0) \
        + det.rejections.get("too few of the expected dots", 0) >= 1


def test_whole_board_unchanged_by_guidance(camera, board):
    img, truth, vis = _view(camera, board, 0.0)
    assert np.all(vis == 1)
    a = detect_image(img, board, camera=camera, params=NO_GUIDE)
    b = detect_image(img, board, camera=camera)
    assert {d.tag_index for d in a.tags} == {d.tag_index for d in b.tags} == set(range(len(board.tags)))
    assert np.array_equal(a.board.point_index, b.board.point_index)
    err = b.board.xy - truth["xy"][b.board.point_index]
    assert np.sqrt((err ** 2).sum(1).mean()) < 0.05


def test_redetect_from_stored_ellipses_equals_full_detection(camera, board):
    img, _, _ = _view(camera, board, 180.0)
    full = detect_image(img, board, camera=camera)
    assert full.ellipses is not None and len(full.ellipses) == full.n_ellipses
    again = detect_image(img, board, camera=camera, ellipses=full.ellipses)
    assert [(d.tag_index, len(d)) for d in again.tags] == [(d.tag_index, len(d)) for d in full.tags]
    assert np.array_equal(again.board.point_index, full.board.point_index)
    assert np.allclose(again.board.xy, full.board.xy, atol=1e-9)
    with pytest.raises(TypeError, match="Ellipses"):
        detect_image(img, board, camera=camera, ellipses=np.zeros((3, 3)))


def test_failure_budget_keeps_readable_tags(camera, board):
    assert RingParams().max_failures == 0
    with pytest.raises(ValueError, match="max_failures"):
        RingParams(max_failures=-1)
    img, truth, vis = _view(camera, board, 0.0)
    fast = DetectParams(rings=replace(RingParams(), max_failures=2))
    det = detect_image(img, board, camera=camera, params=fast)
    assert {d.tag_index for d in det.tags} == set(range(len(board.tags)))
