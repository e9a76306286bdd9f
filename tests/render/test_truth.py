"""Truth: consistency with the written camera, determinism, in-frame and occlusion flags, poses."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import Camera, R_from_r, read_camera, transform_points
from runecal.fileio import read_json
from runecal.render import (Look, compose_rt, read_truth, render_scene, render_view, sample_poses,
                            sample_stereo_poses, sample_stereo_rig, write_session)
from runecal.render.poses import in_frame_fraction
from runecal.targets.model import read_target

FAST = Look(supersample=2)


def test_session_truth_reprojects_with_written_camera(tmp_path, distorted_small, rune_target):
    rng = np.random.default_rng(11)
    poses = sample_poses(distorted_small, rune_target, 3, rng, out_of_frame_fraction=0.34)
    out = write_session(tmp_path / "s", rune_target, distorted_small, poses, FAST, rng, progress=False,
                        meta={"seed": 11})
    cam = read_camera(out / "camera.yaml")
    tgt = read_target(out / "target.json")
    truths, meta = read_truth(out)
    assert meta["meta"]["seed"] == 11 and meta["runecal"] and len(truths) == 3
    for tr, rt in zip(truths, poses):
        assert (out / tr.image).is_file()
        assert np.allclose(tr.rt_cam_board, rt, rtol=0, atol=1e-12)
        q = cam.project_board(tr.rt_cam_board, tgt.dot_xyz)
        assert np.max(np.abs(q - tr.dot_xy)) < 1e-9
        assert tr.dot_visible.sum() > 0.3 * len(q)
    raw = read_json(out / "truth.json")["images"][0]["dots"][0]
    assert set(raw) == {"index", "tag", "tag_index", "layer", "sector", "xy", "visible", "in_frame", "occluded"}


def test_stereo_session_rig_and_truth(tmp_path, distorted_small, chessboard):
    rng = np.random.default_rng(5)
    right = distorted_small.replace(name="r")
    rt_rl = sample_stereo_rig(60.0, rng)
    C_right_in_left = -R_from_r(rt_rl[:3]).T @ rt_rl[3:]
    assert abs(C_right_in_left[0] - 60.0) < 1.8 and np.all(np.abs(C_right_in_left[1:]) < 1.8)
    poses = sample_stereo_poses(distorted_small, right, rt_rl, chessboard, 2, rng, out_of_frame_fraction=0.0)
    out = write_session(tmp_path / "st", chessboard, (distorted_small, right), poses, FAST, rng, progress=False,
                        rt_right_left=rt_rl)
    truths, meta = read_truth(out)
    assert [t.camera for t in truths] == ["left", "right", "left", "right"]
    rig = np.array(read_json(out / "rig.json")["rt_right_left"])
    camr = read_camera(out / "right" / "camera.yaml")
    for left, rgt in zip(truths[0::2], truths[1::2]):
        assert np.allclose(rgt.rt_cam_board, compose_rt(rig, left.rt_cam_board), atol=1e-12)
        # the same 3D corners, seen by both cameras
        p_left = transform_points(left.rt_cam_board, chessboard.corner_xyz)
        assert np.allclose(camr.project(transform_points(rig, p_left)), rgt.corner_xy, atol=1e-9)
        assert left.corner_visible.all() and rgt.corner_visible.all()


def test_deterministic_under_seed(distorted_small, rune_target):
    rt = sample_poses(distorted_small, rune_target, 1, np.random.default_rng(3), out_of_frame_fraction=0.0)[0]
    look = FAST.replace(background="texture", occlude_fraction=0.2, gradient=0.05, shot_noise=1.0)
    a = render_view(rune_target, distorted_small, rt, look, np.random.default_rng(42))
    b = render_view(rune_target, distorted_small, rt, look, np.random.default_rng(42))
    c = render_view(rune_target, distorted_small, rt, look, np.random.default_rng(43))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1].dot_occluded, b[1].dot_occluded)
    assert not np.array_equal(a[0], c[0])
    p1 = sample_poses(distorted_small, rune_target, 4, np.random.default_rng(9))
    p2 = sample_poses(distorted_small, rune_target, 4, np.random.default_rng(9))
    assert np.array_equal(p1, p2)


def test_out_of_frame_flags(distorted_small, rune_target):
    # fronto-parallel, tag 0's centre on the left border of the image
    p = np.append(distorted_small.unproject(np.array([[2.0, 120.0]]))[0], 1.0) * 250.0
    rt = np.concatenate([[0.0, 0.0, 0.0], p - np.array([60.0, 60.0, 0.0])])
    img, tr = render_view(rune_target, distorted_small, rt, FAST.replace(noise_sigma=0.0, blur_sigma_px=0.0))
    W, H = distorted_small.size
    inside = (tr.dot_xy[:, 0] > -0.5) & (tr.dot_xy[:, 0] < W - 0.5) & (tr.dot_xy[:, 1] > -0.5) & (tr.dot_xy[:, 1] < H - 0.5)
    assert (~inside).any() and inside.any()
    assert not tr.dot_in_frame[~inside].any()
    # in-frame dots are dark at their centre, and keep the margin from the border
    q = tr.dot_xy[tr.dot_in_frame]
    assert np.all(q[:, 0] > FAST.truth_margin_px) and np.all(q[:, 0] < W - 1 - FAST.truth_margin_px)
    vals = img[np.rint(q[:, 1]).astype(int), np.rint(q[:, 0]).astype(int)].astype(float)
    assert np.all(vals < 255 * (FAST.ink + 0.5 * (FAST.paper - FAST.ink)))
    assert np.array_equal(tr.dot_visible, tr.dot_in_frame & ~tr.dot_occluded)


@pytest.mark.parametrize("fraction", [0.2, 0.5])
def test_occluder_covers_fraction_of_tag(rune_target, fraction):
    cam = Camera(K=np.array([[800.0, 0, 159.5], [0, 800.0, 119.5], [0, 0, 1]]), dist=np.zeros(5), size=(320, 240))
    rt = np.array([0.0, 0.0, 0.0, -117.5, -60.0, 620.0])
    look = FAST.replace(occlude_fraction=fraction, occlude_tag=1, noise_sigma=0.0, blur_sigma_px=0.0)
    img, tr = render_view(rune_target, cam, rt, look, np.random.default_rng(1))
    tag1 = rune_target.dot_tag == 1
    got = tr.dot_occluded[tag1].mean()
    assert fraction - 0.02 <= got <= fraction + 0.12
    assert not tr.dot_occluded[~tag1].any()
    assert tr.dot_in_frame.all()
    # the occluder really hides the dots the truth says it hides
    q = np.rint(tr.dot_xy).astype(int)
    vals = img[q[:, 1], q[:, 0]].astype(float) / 255
    covered = tr.dot_occluded & (np.abs(vals - look.occluder_level) < 0.02)
    assert covered.sum() >= 0.8 * tr.dot_occluded.sum()
    assert np.all(vals[tr.dot_visible] < look.ink + 0.25)


def test_nearer_sheet_occludes(distorted_small, rune_target, chessboard):
    far = np.array([0.0, 0.0, 0.0, -117.0, -60.0, 400.0])
    near = np.array([0.0, 0.0, 0.0, -170.0, -40.0, 260.0])  # a chessboard sheet in front
    look = FAST.replace(noise_sigma=0.0, blur_sigma_px=0.0)
    both, (t_far, t_near) = render_scene(distorted_small, [(rune_target, far), (chessboard, near)], look)
    alone, (t_alone,) = render_scene(distorted_small, [(rune_target, far)], look)
    assert t_far.dot_occluded.any() and not t_far.dot_occluded.all()
    assert not t_alone.dot_occluded.any() and not t_near.corner_occluded.any()
    diff = np.abs(both.astype(int) - alone.astype(int))
    for k, q in enumerate(t_far.dot_xy):
        if not t_far.dot_in_frame[k]:
            continue
        u, v = np.rint(q).astype(int)
        if diff[v, u] > 20:  # the near sheet is painted over this dot's centre
            assert t_far.dot_occluded[k]
        if not t_far.dot_occluded[k]:  # nothing painted over an unoccluded dot
            assert diff[v - 3: v + 4, u - 3: u + 4].max() == 0


def test_pose_sampler_session(distorted_small, rune_target):
    rng = np.random.default_rng(2)
    n = 16
    poses = sample_poses(distorted_small, rune_target, n, rng, tilt_deg=(10.0, 50.0), out_of_frame_fraction=0.25)
    fr = np.array([in_frame_fraction(distorted_small, rune_target, rt) for rt in poses])
    assert (fr < 1.0).sum() == 4 and np.all(fr[fr < 1.0] >= 0.5)
    tilt = np.array([np.degrees(np.arccos(R_from_r(rt[:3])[2, 2])) for rt in poses])
    assert np.all((tilt >= 10.0 - 1e-9) & (tilt <= 50.0 + 1e-9))
    # coverage: every image corner region (a fifth of each side) holds some point of some view
    W, H = distorted_small.size
    q = np.concatenate([distorted_small.project_board(rt, rune_target.points) for rt, f in zip(poses, fr) if f == 1.0])
    for cu, cv in [(0, 0), (W, 0), (0, H), (W, H)]:
        assert np.any((np.abs(q[:, 0] - cu) < 0.2 * W) & (np.abs(q[:, 1] - cv) < 0.2 * H)), (cu, cv)


def test_bad_arguments(distorted_small, rune_target):
    with pytest.raises(ValueError, match="occlude_tag"):
        render_view(rune_target, distorted_small, np.array([0, 0, 0, -100, -60, 300.0]),
                    Look(occlude_fraction=0.3, occlude_tag=5))
    with pytest.raises(ValueError, match="rt_cam_board"):
        render_view(rune_target, distorted_small, np.zeros(5))
    with pytest.raises(ValueError, match="jpeg_quality"):
        Look(jpeg_quality=80, dtype="uint16")
    with pytest.raises(ValueError, match="coverage"):
        sample_poses(distorted_small, rune_target, 2, np.random.default_rng(0), coverage="corners")


def test_seeded_session_is_the_same_for_any_jobs_and_each_view_has_its_own_noise(tmp_path, distorted_small,
                                                                                  rune_target):
    import cv2

    poses = sample_poses(distorted_small, rune_target, 3, np.random.default_rng(2))
    look = Look(supersample=2, noise_sigma=3.0)
    a = write_session(tmp_path / "a", rune_target, distorted_small, poses, look, progress=False, seed=9, jobs=1)
    b = write_session(tmp_path / "b", rune_target, distorted_small, poses, look, progress=False, seed=9, jobs=2)
    c = write_session(tmp_path / "c", rune_target, distorted_small, poses, look, progress=False, seed=10, jobs=2)
    for i in range(3):
        ia, ib, ic = (cv2.imread(str(d / f"view_{i:03d}.png"), cv2.IMREAD_UNCHANGED) for d in (a, b, c))
        assert np.array_equal(ia, ib)
        # another seed: the same scene, other noise (sigma 3 grey: the images differ almost everywhere)
        diff = ia.astype(float) - ic.astype(float)
        assert np.mean(diff != 0) > 0.5 and abs(np.std(diff) - 3.0 * np.sqrt(2)) < 1.0
    # a view's noise depends on the seed and the view's index only, not on how many views follow
    one = write_session(tmp_path / "d", rune_target, distorted_small, poses[:2], look, progress=False, seed=9)
    assert np.array_equal(cv2.imread(str(one / "view_001.png"), cv2.IMREAD_UNCHANGED),
                          cv2.imread(str(a / "view_001.png"), cv2.IMREAD_UNCHANGED))
    with pytest.raises(ValueError, match="seed"):
        write_session(tmp_path / "e", rune_target, distorted_small, poses, look, np.random.default_rng(0),
                      progress=False, jobs=2)
