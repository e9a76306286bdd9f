"""The whole detector on rendered images with known truth (seeded), and on bad input.

Centre tolerance: with noise sigma = 2 grey levels on a 180-level edge blurred by 0.6 px, the
edge gradient is ~70 levels/px, so each edge pixel is located to ~0.03 px and a dot with ~50
edge pixels to ~0.03 * sqrt(2 / 50) ~ 0.006 px per coordinate; the 96-gon rendering adds
< 0.001 px. We allow 0.06 px RMS (10 x the noise term: the ellipse stage's own bias budget),
and require the bias-corrected centres to beat the ellipse centres at strong tilt, where the
perspective bias of the ellipse centre (~0.03-0.05 px here) dominates.
"""

import numpy as np
import pytest

from runecal.camera import builtin_camera
from runecal.detect import DetectParams, detect_image
from runecal.detect.s05_focal import estimate_focal

from runecal.render import look_at_pose
from runecal.testing.images import render_dot_scene


def _err(d, truth):
    e = d.xy - truth["xy"][d.dot_index]
    e_ell = d.xy_ellipse - truth["xy"][d.dot_index]
    return np.sqrt((e ** 2).sum(1).mean()), np.sqrt((e_ell ** 2).sum(1).mean())


@pytest.mark.parametrize("family", ["rune129", "rune43"])
@pytest.mark.parametrize("tilt", [0.0, 30.0, 55.0])
def test_recall_id_and_centres(family, tilt, camera, tag129, tag43, rng):
    tg = tag129 if family == "rune129" else tag43
    rt = look_at_pose((0.0, 0.0, 430), tg.tags[0].center,
                      np.radians(tilt), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
    img, (truth,) = render_dot_scene(camera, [(tg, rt)], rng, blur=0.6, noise=2.0)
    det = detect_image(img, tg, camera=camera)
    assert det, det.reason
    assert len(det.tags) == 1
    d = det.tags[0]
    assert (d.family, d.id) == (family, tg.tags[0].id)
    assert d.centre_kind == "projected"
    # recall of stages planes to board: every dot the dot stages found (an ellipse within 0.5 px
    # of the truth)
    from scipy.spatial import cKDTree
    from runecal.detect.ellipses import find_ellipses
    dist, _ = cKDTree(find_ellipses(img).center).query(truth["xy"])
    have = np.flatnonzero(dist < 0.5)
    assert np.isin(have, d.dot_index).mean() >= 0.98
    # overall (the dot stages lose some far, foreshortened dots at 55 deg)
    assert len(d) >= (0.95 if tilt < 50 else 0.75) * truth["visible"].sum()
    rms, rms_ell = _err(d, truth)
    assert rms < 0.06
    if tilt >= 50:  # the correction removes the perspective bias (not worse beyond noise)
        assert rms < rms_ell + 0.005
    # pose: board -> camera close to the truth (translation in mm, rotation in degrees)
    assert np.linalg.norm(det.rt_cam_board[3:] - rt[3:]) < 2.0
    from runecal.camera import R_from_r
    dR = R_from_r(det.rt_cam_board[:3]).T @ R_from_r(rt[:3])
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.5
    assert {"ellipses", "rings", "tags", "centers", "total"} <= set(det.timings_ms)


def test_several_tags_and_board_observation(camera, rng):
    from runecal.targets.layout import rune_board
    board = rune_board("rune129", sheet="A4")
    rt = look_at_pose((0.0, 0.0, 400), np.array(board.sheet_size) / 2, np.radians(25), np.radians(60), np.radians(5))
    img, (truth,) = render_dot_scene(camera, [(board, rt)], rng)
    det = detect_image(img, board, camera=camera)
    fully = [i for i in range(len(board.tags)) if truth["visible"][board.dot_tag == i].all()]
    assert len(fully) >= 4
    found = {d.tag_index for d in det.tags}
    assert set(fully) <= found
    assert all(d.id == board.tags[d.tag_index].id for d in det.tags)
    ob = det.board
    assert len(ob) == sum(len(d) for d in det.tags)
    assert len(np.unique(ob.point_index)) == len(ob)
    e = ob.xy - truth["xy"][ob.point_index]
    assert np.sqrt((e ** 2).sum(1).mean()) < 0.06


def test_two_targets_in_one_image_each_found(camera, tag129, tag43, rng):
    rt1 = look_at_pose((-75, 0, 560), tag129.tags[0].center, np.radians(20))
    rt2 = look_at_pose((85, 0, 560), tag43.tags[0].center, np.radians(20))
    img, truths = render_dot_scene(camera, [(tag129, rt1), (tag43, rt2)], rng)
    d1 = detect_image(img, tag129, camera=camera)
    d2 = detect_image(img, tag43, camera=camera)
    assert [t.id for t in d1.tags] == [tag129.tags[0].id]
    assert [t.id for t in d2.tags] == [tag43.tags[0].id]


@pytest.mark.parametrize("fraction", [0.3, 0.5])
def test_occluded_rune129(fraction, camera, tag129, rng):
    rt = look_at_pose((0.0, 0.0, 430), tag129.tags[0].center, np.radians(20), 0.0, np.radians(40))
    q = camera.project_board(rt, tag129.dot_xyz)
    # occluder: a half-plane through the tag hiding `fraction` of its dots
    d = np.array([np.cos(0.7), np.sin(0.7)])
    s = (q - q.mean(0)) @ d
    cut = np.quantile(s, 1 - fraction)
    c0 = q.mean(0) + d * cut
    n = np.array([-d[1], d[0]])
    P = [c0 + 2000 * n, c0 + 2000 * n + 2000 * d, c0 - 2000 * n + 2000 * d, c0 - 2000 * n]
    img, (truth,) = render_dot_scene(camera, [(tag129, rt)], rng, occluders=[P])
    det = detect_image(img, tag129, camera=camera)
    assert det, det.reason
    t = det.tags[0]
    assert t.id == tag129.tags[0].id
    # no dot reported under the occluder; a dot cut by its edge, if kept, must still be accurate
    err = np.linalg.norm(t.xy - truth["xy"][t.dot_index], axis=1)
    assert np.all(truth["visible"][t.dot_index] | (err < 0.25))
    assert len(t) >= 0.9 * truth["visible"].sum()


def test_tag_partly_out_of_frame(camera, tag129, rng):
    rt = look_at_pose((150, 0, 380), tag129.tags[0].center, np.radians(15))
    img, (truth,) = render_dot_scene(camera, [(tag129, rt)], rng)
    assert 0.3 < truth["visible"].mean() < 0.9
    det = detect_image(img, tag129, camera=camera)
    assert det, det.reason
    t = det.tags[0]
    assert t.id == tag129.tags[0].id and t.erasures > 0
    assert truth["visible"][t.dot_index].all()


@pytest.mark.parametrize("tilt", [35.0, 55.0])
def test_uncalibrated_focal_estimate(tilt, camera, tag129, rng):
    rt = look_at_pose((0.0, 0.0, 430), tag129.tags[0].center, np.radians(tilt), np.radians(10))
    img, (truth,) = render_dot_scene(camera, [(tag129, rt)], rng)
    det = detect_image(img, tag129)  # no camera, no focal
    assert det, det.reason
    assert det.camera_source == "estimated"
    f = det.focal
    assert abs(f.focal / camera.fx - 1) < 0.25  # the vote (paper: "a raw estimation")
    # refined from the homography (principal point off by 0-0.5 px, lens k1 = -0.08 ignored)
    assert abs(f.refined / camera.fx - 1) < 0.05
    assert det.tags[0].id == tag129.tags[0].id


def test_focal_vote_falsy_when_frontal(camera, tag129, rng):
    rt = look_at_pose((0.0, 0.0, 430), tag129.tags[0].center, np.radians(0))
    img, _ = render_dot_scene(camera, [(tag129, rt)], rng)
    from runecal.detect.ellipses import find_ellipses
    est = estimate_focal(find_ellipses(img).conic, camera.size)
    assert not est and "frontal" in est.reason
    det = detect_image(img, tag129)  # still detected: the focal hardly matters frontally
    assert det and det.tags[0].id == tag129.tags[0].id


def test_given_focal_is_used(camera, tag129, rng):
    rt = look_at_pose((0.0, 0.0, 430), tag129.tags[0].center, np.radians(30))
    img, _ = render_dot_scene(camera, [(tag129, rt)], rng)
    det = detect_image(img, tag129, focal=1100.0)
    assert det and det.camera_source == "focal" and det.focal is None


NATURAL = ["astronaut", "coffee", "chelsea", "camera", "coins", "rocket", "page", "text", "moon",
           "horse", "clock", "immunohistochemistry", "hubble_deep_field", "brick", "grass", "gravel",
           "cell", "retina"]


@pytest.mark.parametrize("name", NATURAL)
def test_no_detection_in_natural_photos(name, tag129, tag43):
    import skimage.data
    from runecal.targets.layout import rune_board
    img = getattr(skimage.data, name)()
    if img.ndim == 3:
        img = img[..., ::-1].copy()  # RGB -> BGR like cv2.imread
    for tg in (tag129, tag43, rune_board("rune43", sheet="A4")):
        det = detect_image(img, tg)
        assert not det.tags, (name, [(t.family, t.id) for t in det.tags])


def test_bad_images_are_reported_not_raised(camera, tag129, rng):
    det = detect_image(np.zeros((0, 0), np.uint8), tag129)
    assert not det and det.skipped and "empty" in det.reason
    det = detect_image(np.full((768, 1024), 200, np.uint8), tag129, camera=camera)
    assert not det and not det.skipped and det.reason
    det = detect_image(np.zeros((100, 100), np.uint8), tag129, camera=camera)
    assert not det and det.skipped and "camera" in det.reason
    with pytest.raises(ValueError):
        detect_image("not an image", tag129)
    with pytest.raises(ValueError):
        detect_image(np.zeros((10, 10), np.uint8), tag129, focal=-3)


def test_sixteen_bit_and_colour_images(camera, tag129, rng):
    rt = look_at_pose((0.0, 0.0, 430), tag129.tags[0].center, np.radians(30))
    img, _ = render_dot_scene(camera, [(tag129, rt)], rng)
    d8 = detect_image(img, tag129, camera=camera)
    d16 = detect_image(img.astype(np.uint16) * 257, tag129, camera=camera)
    dc = detect_image(np.dstack([img, img, img]), tag129, camera=camera)
    for d in (d16, dc):
        assert d and d.tags[0].id == d8.tags[0].id
        np.testing.assert_allclose(d.tags[0].xy, d8.tags[0].xy, atol=1e-3)


def test_huge_blank_image_is_handled(tag129):
    det = detect_image(np.full((6000, 8000), 255, np.uint8), tag129)
    assert not det and det.reason


def test_board_observation_holds_only_sub_pixel_fitted_dots():
    """Stage-1 fallback ellipses may help decode a tag but never become calibration points."""
    from runecal.camera import builtin_camera
    from runecal.detect import DetectParams, detect_image
    from runecal.render import Look, render_view
    from runecal.targets import rune_board

    target = rune_board("rune129", sheet="A4")
    cam = builtin_camera("strong")
    # far and tilted: many inner dots are ~1-1.5 px across their minor axis
    rt = np.array([0.7, 0.2, 0.1, -150.0, -100.0, 650.0])
    img, truth = render_view(target, cam, rt, Look(), np.random.default_rng(3))
    params = DetectParams()
    det = detect_image(img, target, camera=cam, params=params)
    assert det, det.reason
    res = np.concatenate([np.asarray(d.residual) for d in det.tags])
    n_fallback = int((res > params.ellipses.max_residual_px).sum())
    assert len(det.board) == sum(len(d) for d in det.tags) - n_fallback
    assert n_fallback > 10  # the scene does exercise the fallback path
    err = np.linalg.norm(det.board.xy - truth.dot_xy[det.board.point_index], axis=1)
    idx = np.concatenate([d.dot_index for d in det.tags])
    err_all = np.linalg.norm(np.concatenate([d.xy for d in det.tags]) - truth.dot_xy[idx], axis=1)
    rms, rms_all = np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(err_all ** 2))
    # fitted dots only: clearly better than with the fallbacks (0.1-0.3 px off), and sub-pixel
    assert rms < 0.75 * rms_all and rms < 0.05, (rms, rms_all)


def test_compiled_in_image_equals_numpy(monkeypatch):
    # the slot readability test, compiled and numpy, on slots across and beyond the image border
    from runecal.detect import s07_rings as RI

    if RI._in_image_lib() is None:
        pytest.skip("runecal._native._inimage is not built")
    rng = np.random.default_rng(8)
    for name in ("small", "strong"):
        cam = builtin_camera(name)
        native = RI.slot_in_image(cam)
        monkeypatch.setenv("RUNECAL_NATIVE", "0")
        ref = RI.slot_in_image(cam)
        monkeypatch.delenv("RUNECAL_NATIVE")
        for _ in range(20):
            H = np.eye(3) + rng.normal(0, 0.05, (3, 3))
            t = rng.uniform(-1.5, 1.5, (300, 2))
            th = t @ H[:, :2].T + H[:, 2]
            x = th[:, :2] / th[:, 2:]
            x[:3] = np.nan
            r = rng.uniform(0.01, 0.2, 300)
            a, b = native(x, H, t, r), ref(x, H, t, r)
            assert a.dtype == b.dtype == bool and np.array_equal(a, b)
            assert 0 < a.sum() < len(a)


@pytest.mark.parametrize("sigma", [0.0, 2.0, 25.0, 60.0])
def test_noise_sigma_estimate(sigma):
    from runecal.detect.s01_image import estimate_noise_sigma

    rng = np.random.default_rng(3)
    h, w = 480, 640
    yy, xx = np.mgrid[0:h, 0:w]
    ramp = 40 + 0.1 * xx + 0.05 * yy + 1e-4 * xx * yy  # planes and ramps are invisible to the mask
    img = ramp + rng.normal(0, sigma, (h, w))
    est = estimate_noise_sigma(img)
    # the mean of |response| over ~19k samples: relative spread ~ 0.6 % at one sigma
    assert abs(est - sigma) <= 0.03 * sigma + 0.01, est


@pytest.mark.parametrize("family", ["rune129", "rune43"])
def test_very_noisy_images_are_smoothed_and_read(family, camera, tag129, tag43, rng):
    """At noise 80 grey levels thresholding shatters the dots; the smoothed image reads."""
    tg = tag129 if family == "rune129" else tag43
    rt = look_at_pose((0.0, 0.0, 430), tg.tags[0].center,
                      np.radians(20), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
    img, (truth,) = render_dot_scene(camera, [(tg, rt)], rng, blur=0.6, noise=80.0)
    raw = detect_image(img, tg, camera=camera, params=DetectParams(denoise_above=0))
    assert not raw.denoised and not np.isfinite(raw.noise_sigma)
    assert not raw.tags  # why the smoothing exists (if the raw image reads one day, drop this line)
    det = detect_image(img, tg, camera=camera)
    assert det.denoised and det.noise_sigma > 60
    assert det and det.tags[0].id == tg.tags[0].id, det.reason
    e = np.linalg.norm(det.board.xy - truth["xy"][det.board.point_index], axis=1)
    # noise 80 on dots of ~6 px radius: ~0.2 px per dot (measured 0.19-0.28 px RMS on 400 px tags)
    assert np.sqrt(np.mean(e ** 2)) < 0.5 and np.max(e) < 2.0
    # the same detection from the dot candidates it returned (the second pass of runecal calibrate)
    again = detect_image(img, tg, camera=camera, ellipses=det.ellipses)
    assert again.denoised and np.array_equal(again.board.xy, det.board.xy)


def test_clean_images_are_not_smoothed(camera, tag129, rng):
    rt = look_at_pose((0.0, 0.0, 430), tag129.tags[0].center, np.radians(20))
    img, _ = render_dot_scene(camera, [(tag129, rt)], rng, blur=0.6, noise=2.0)
    det = detect_image(img, tag129, camera=camera)
    assert det and not det.denoised and 1.0 < det.noise_sigma < 4.0
