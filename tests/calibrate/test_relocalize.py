"""The calibration loop's image hook (runecal.loop.relocalize.image_relocalizer).

Small rendered views (a 320x240 crop of the strong camera's corner region) so the test stays
fast; the hook must return Observations of the same views whose centres, given the true camera
and pose, are at the noise floor, and keep views with NaN poses as they were.
"""

import numpy as np
import pytest

from runecal.observations import Observations
from runecal.loop.relocalize import image_relocalizer
from runecal.camera import Camera, builtin_camera
from runecal.render import Look, look_at_pose, render_view
from runecal.targets.layout import rune_tag


@pytest.fixture(scope="module")
def session():
    tag = rune_tag("rune129", radius=50.0)
    big = builtin_camera("strong")
    K = big.K.copy()
    K[0, 2] -= 40
    K[1, 2] -= 40
    cam = Camera(K=K, dist=big.dist, size=(320, 240))
    rng = np.random.default_rng(5)
    imgs, truths, rts = [], [], []
    for i, tilt in enumerate((10.0, 40.0)):
        ray = np.r_[cam.unproject(np.array([[160.0, 120.0]]))[0], 1.0]
        rt = look_at_pose(ray * 600.0, tag.tags[0].center, np.deg2rad(tilt), np.arctan2(0.8, 0.6))
        img, tr = render_view(tag, cam, rt, Look(blur_sigma_px=0.6, noise_sigma=2.0), rng)
        imgs.append(img), truths.append(tr), rts.append(rt)
    idx = tuple(np.flatnonzero(t.dot_visible) for t in truths)
    # initial observations: truth plus 0.05 px of "detector" noise
    q = tuple(t.dot_xy[i] + rng.normal(0, 0.05, (len(i), 2)) for t, i in zip(truths, idx))
    obs = Observations(point_index=idx, q=q, image_size=cam.size)
    return tag, cam, imgs, truths, np.array(rts), obs


def test_hook_refines_to_truth(session):
    tag, cam, imgs, truths, rts, obs = session
    hook = image_relocalizer(lambda v: imgs[v], tag, obs)
    # the model fit's centres hardly depend on the model (the offset is free): a slightly
    # different camera moves them by far less than it moves the prediction
    moved = cam.replace(K=cam.K + np.array([[0.5, 0, 0.3], [0, 0.5, -0.3], [0, 0, 0]]))
    a, b = hook(cam, rts), hook(moved, rts)
    shift = np.concatenate([qa - qb for qa, qb in zip(a.q, b.q)])
    pred = np.concatenate([cam.project_board(r, tag.dot_xyz[i]) - moved.project_board(r, tag.dot_xyz[i])
                           for r, i in zip(rts, obs.point_index)])
    assert hook.probe_convergence and np.sqrt(np.mean(shift ** 2)) < 0.05 * np.sqrt(np.mean(pred ** 2))
    assert not image_relocalizer(lambda v: imgs[v], tag, obs, method="conic").probe_convergence
    new = hook(cam, rts)
    assert isinstance(new, Observations) and new.n_views == obs.n_views
    for v in range(obs.n_views):
        assert len(new.q[v]) >= 0.95 * len(obs.q[v])
        err = new.q[v] - truths[v].dot_xy[new.point_index[v]]
        assert np.sqrt(np.mean(err ** 2)) < 0.02  # per coordinate, vs 0.05 before (grid PSF, squeezed dots)
        assert np.all(new.weight[v] == 1.0)


def test_hook_weighted_and_nan_pose(session):
    tag, cam, imgs, truths, rts, obs = session
    hook = image_relocalizer(lambda v: imgs[v], tag, obs, weighted=True)
    rt = rts.copy()
    rt[1] = np.nan  # a rejected view keeps its observations
    new = hook(cam, rt)
    assert np.array_equal(new.q[1], obs.q[1])
    w = new.weight[0]
    assert np.all((w >= 0.25) & (w <= 2.0)) and np.isclose(np.median(w), 1.0, atol=0.05)


def test_hook_arguments(session):
    tag, cam, imgs, truths, rts, obs = session
    with pytest.raises(ValueError):
        image_relocalizer(lambda v: imgs[v], tag, obs, method="centroid")
    with pytest.raises(ValueError):
        image_relocalizer(["a.png"], tag, obs)
    with pytest.raises(TypeError):
        image_relocalizer(lambda v: imgs[v], tag, obs, params=object())


def test_hook_in_worker_processes_equals_serial(session, tmp_path):
    import cv2

    tag, cam, imgs, truths, rts, obs = session
    paths = []
    for v, im in enumerate(imgs):
        p = tmp_path / f"v{v}.png"
        cv2.imwrite(str(p), im)
        paths.append(str(p))
    serial = image_relocalizer(paths, tag, obs, jobs=1)(cam, rts)
    procs = image_relocalizer(paths, tag, obs, jobs=2)(cam, rts)
    for v in range(obs.n_views):
        assert np.array_equal(serial.point_index[v], procs.point_index[v])
        assert np.array_equal(serial.q[v], procs.q[v])


def test_hook_follows_a_bowed_sheet():
    """A sheet bowed by millimetres puts its dots pixels away from the design's prediction: given
    the deformed target's points, the hook re-localises every dot at the noise floor; given only
    the design, the dots where the sheet has moved most fail the fit's offset check."""
    from runecal.render.look import Print

    tag = rune_tag("rune129", radius=50.0)
    cam = Camera(K=np.array([[900.0, 0, 320], [0, 900.0, 240], [0, 0, 1]]), dist=np.zeros(5), size=(640, 480))
    printed = Print.make(tag.sheet_size, bow_x=6.0, bow_y=-3.0, scale_x=1.002)
    rng = np.random.default_rng(11)
    ray = np.r_[cam.unproject(np.array([[320.0, 240.0]]))[0], 1.0]
    rt = look_at_pose(ray * 450.0, tag.tags[0].center, np.deg2rad(45.0), 0.3)
    img, tr = render_view(tag, cam, rt, Look(blur_sigma_px=0.6, noise_sigma=2.0), rng, printed=printed)
    idx = np.flatnonzero(tr.dot_visible)
    obs = Observations(point_index=(idx,), q=(tr.dot_xy[idx],), image_size=cam.size)
    hook = image_relocalizer(lambda v: img, tag, obs)
    assert hook.takes_points
    pts = printed.sheet.apply(tag.dot_xyz)
    moved = np.hypot(*(cam.project_board(rt, pts[idx]) - cam.project_board(rt, tag.dot_xyz[idx])).T)
    assert moved.max() > 3.0  # the bow moves the far dots beyond the fit's 2 px offset limit
    flat = hook(cam, rt[None])
    bowed = hook(cam, rt[None], pts)
    assert len(flat.q[0]) < 0.9 * len(idx)
    assert len(bowed.q[0]) == len(idx)
    err = bowed.q[0] - tr.dot_xy[bowed.point_index[0]]
    assert np.sqrt(np.mean(err ** 2)) < 0.02
    with pytest.raises(ValueError):
        hook(cam, rt[None], pts[:-1])
