"""Tests of runecal.loop.refine.refine_dots on rendered images with known truth.

Images are small crops of the built-in cameras (the crop is exact: a camera whose principal
point is shifted by the crop origin), rendered with ``Look(psf='continuous')`` (blur before
pixel integration, no aliasing) so that the noise floor can be checked; blur 0.6 px, noise 2
grey levels as in the ellipse report (Cramer-Rao floor ~0.006 px per coordinate for dots of
radius 3-6 px).
"""

import numpy as np
import pytest

from runecal.camera import Camera, builtin_camera
from runecal.loop.refine import RefineParams, RefinedDots, board_plane_map, refine_dots
from runecal.render import Look, look_at_pose, render_view
from runecal.targets.layout import rune_tag
from runecal.testing.references import crop_camera

LOOK = Look(blur_sigma_px=0.6, noise_sigma=2.0, psf="continuous")


@pytest.fixture(scope="module")
def tag():
    return rune_tag("rune129", radius=50.0)


def pose_at(camera: Camera, target, q_target, tilt_deg, azimuth_deg=30.0, depth=550.0):
    """Pose putting the tag centre on pixel ``q_target``, tilted about an axis at ``azimuth``."""
    ray = np.r_[camera.unproject(np.asarray(q_target, float)[None])[0], 1.0]
    return look_at_pose(ray * depth, target.tags[0].center, np.deg2rad(tilt_deg), np.deg2rad(azimuth_deg), 0.4)


def render_crop(camera, target, rt, look, seed, size=(240, 240)):
    q = camera.project_board(rt, np.r_[target.tags[0].center, 0.0][None])[0]
    u0 = int(np.clip(q[0] - size[0] / 2, 0, camera.size[0] - size[0]))
    v0 = int(np.clip(q[1] - size[1] / 2, 0, camera.size[1] - size[1]))
    cam = crop_camera(camera, u0, v0, size)
    img, truth = render_view(target, cam, rt, look, np.random.default_rng(seed))
    return cam, img, truth


@pytest.mark.parametrize("cam_name,where,tilt,azimuth", [
    ("strong", "centre", 0.0, 30.0), ("strong", "corner", 30.0, 30.0), ("strong", "corner", 60.0, 210.0),
    ("mild", "corner", 45.0, 30.0), ("mild", "centre", 60.0, 30.0)])
def test_noise_floor(tag, cam_name, where, tilt, azimuth):
    camera = builtin_camera(cam_name)
    W, H = camera.size
    q = (W / 2, H / 2) if where == "centre" else (0.12 * W, 0.85 * H)
    rt = pose_at(camera, tag, q, tilt, azimuth)
    cam, img, truth = render_crop(camera, tag, rt, LOOK, seed=int(tilt) + 7)
    vis = truth.dot_visible
    assert vis.sum() >= 40
    res = refine_dots(img, cam, rt, tag.dot_xyz[vis], tag.dot_radius[vis])
    assert res and res.ok.mean() > 0.95, res.reason
    e = (res.xy - truth.dot_xy[vis])[res.ok]
    rms = np.sqrt(np.mean(e ** 2))               # per coordinate
    floor = np.sqrt(np.mean(res.centre_sigma_px[res.ok] ** 2))
    # at the noise floor: the error is what the fit's own covariance predicts ...
    assert rms < 1.4 * floor + 1e-3, (rms, floor)
    # ... which is the Cramer-Rao level of the ellipse report (~0.006-0.01 px for 3-6 px dots;
    # the strong lens's corners squeeze the dots to ~2 px radially, hence the 0.02)
    assert rms < 0.02
    # no systematic shift (mean over dots well below the per-dot noise)
    assert np.all(np.abs(e.mean(0)) < 4 * floor / np.sqrt(len(e)) + 5e-4)
    print(f"rms {rms:.4f} floor {floor:.4f} mean {e.mean(0)} scale {np.median(res.scale[res.ok]):.4f}")
    assert abs(np.median(res.scale[res.ok]) - 1) < 0.01


def test_noise_free_is_exact(tag):
    camera = builtin_camera("strong")
    rt = pose_at(camera, tag, (0.15 * camera.size[0], 0.2 * camera.size[1]), 50.0)
    cam, img, truth = render_crop(camera, tag, rt, LOOK.replace(noise_sigma=0.0, dtype="float32"), seed=1)
    vis = truth.dot_visible
    res = refine_dots(img * 255.0, cam, rt, tag.dot_xyz[vis], tag.dot_radius[vis])
    e = np.linalg.norm(res.xy - truth.dot_xy[vis], axis=1)[res.ok]
    assert res.ok.all(), res.reason
    # a residual systematic error of ~2e-3 px remains in the strong lens's corners (the local
    # affine map over the PSF footprint, the quadrature across the PSF): 1/5 of the noise floor
    assert np.sqrt(np.mean(e ** 2)) < 3e-3 and e.max() < 0.012


def test_wrong_pose_and_camera_converge(tag):
    """The loop's early iterations: pose and model a few tenths of a pixel off."""
    camera = builtin_camera("strong")
    rt = pose_at(camera, tag, (0.2 * camera.size[0], 0.25 * camera.size[1]), 35.0)
    cam, img, truth = render_crop(camera, tag, rt, LOOK, seed=3)
    vis = truth.dot_visible
    rng = np.random.default_rng(11)
    rt_bad = rt + np.r_[rng.normal(0, 3e-4, 3), rng.normal(0, 0.15, 3)]
    K = cam.K.copy()
    K[0, 0] += 0.4
    K[1, 2] -= 0.3
    cam_bad = Camera(K=K, dist=cam.dist + np.r_[0.002, -0.001, 0, 0, 0], size=cam.size)
    shift = np.linalg.norm(cam_bad.project_board(rt_bad, tag.dot_xyz[vis]) - truth.dot_xy[vis], axis=1)
    assert 0.1 < np.median(shift) < 1.5  # the prediction really is off
    res = refine_dots(img, cam_bad, rt_bad, tag.dot_xyz[vis], tag.dot_radius[vis])
    assert res.ok.mean() > 0.95, res.reason
    e = (res.xy - truth.dot_xy[vis])[res.ok]
    assert np.sqrt(np.mean(e ** 2)) < 0.015


def test_grid_psf_small_bias(tag):
    """The renderer's default PSF on the pixel grid aliases small dots: a little above the floor."""
    camera = builtin_camera("mild")
    rt = pose_at(camera, tag, (0.5 * camera.size[0], 0.5 * camera.size[1]), 20.0)
    cam, img, truth = render_crop(camera, tag, rt, Look(blur_sigma_px=0.6, noise_sigma=2.0), seed=5)
    vis = truth.dot_visible
    res = refine_dots(img, cam, rt, tag.dot_xyz[vis], tag.dot_radius[vis])
    e = (res.xy - truth.dot_xy[vis])[res.ok]
    assert res.ok.mean() > 0.95
    assert np.sqrt(np.mean(e ** 2)) < 0.015


def test_board_plane_map_jacobian():
    camera = builtin_camera("strong")
    rt = np.r_[0.3, -0.2, 0.1, -40.0, 20.0, 500.0]
    q = np.array([[30.0, 40.0], [640.0, 480.0], [1200.0, 900.0]])
    p, J = board_plane_map(camera, rt, q)
    assert np.allclose(camera.project_board(rt, np.c_[p, np.zeros(3)]), q, atol=1e-8)
    h = 1e-4
    for j in range(2):
        dq = np.zeros(2)
        dq[j] = h
        fd = (board_plane_map(camera, rt, q + dq)[0] - board_plane_map(camera, rt, q - dq)[0]) / (2 * h)
        assert np.allclose(fd, J[:, :, j], rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("cam_name", ["strong", "mild", "pinhole"])
def test_compiled_board_plane_map_matches_numpy(cam_name):
    from runecal.loop import refine as R

    if R._plane_map_lib() is None:
        pytest.skip("runecal._native._chordink is not built")
    camera = builtin_camera("strong")
    if cam_name == "mild":
        camera = builtin_camera("mild")
    elif cam_name == "pinhole":
        camera = camera.replace(dist=np.zeros(5))
    rt = np.r_[0.3, -0.2, 0.1, -40.0, 20.0, 500.0]
    rng = np.random.default_rng(5)
    q = rng.uniform([0, 0], camera.size, (500, 2))
    x0 = camera.unproject(q) + rng.normal(0, 1e-3, q.shape)
    x0[::7] = np.nan  # no guess there
    Hi = np.linalg.inv(np.column_stack([R.R_from_r(rt[:3])[:, :2], rt[3:]]))
    for guess in (None, x0):
        p, J = board_plane_map(camera, rt, q, x0=guess)
        p_ref, J_ref = R._board_plane_map_numpy(camera, Hi, q, guess)
        assert np.all(np.isfinite(p_ref))
        assert np.array_equal(p, p_ref) and np.array_equal(J, J_ref)  # same operations, same order
    # a pixel whose ray misses the plane: NaN in both
    rt_behind = np.r_[0.0, 0.0, 0.0, 0.0, 0.0, -500.0]
    Hb = np.linalg.inv(np.column_stack([np.eye(3)[:, :2], rt_behind[3:]]))
    assert np.all(np.isnan(board_plane_map(camera, rt_behind, q[:3])[0]))
    assert np.all(np.isnan(R._board_plane_map_numpy(camera, Hb, q[:3], None)[0]))


def test_falsy_and_errors(tag):
    camera = builtin_camera("mild")
    rt = pose_at(camera, tag, (640, 480), 0.0)
    img = np.full((960, 1280), 200, np.uint8)
    far = np.array([[900.0, 0.0, 0.0]])  # in front of the camera, outside the image
    res = refine_dots(img, camera, rt, far, [2.0])
    assert isinstance(res, RefinedDots) and not res and "leaves the image" in res.reason
    assert np.all(np.isnan(res.xy))
    # a blank image: no contrast, nothing refined, with a reason
    res = refine_dots(img, camera, rt, tag.dot_xyz[:20], tag.dot_radius[:20])
    assert not res and res.reason
    with pytest.raises(ValueError):
        refine_dots(img, camera, rt[:5], tag.dot_xyz, tag.dot_radius)
    with pytest.raises(ValueError):
        refine_dots(img, camera, rt, tag.dot_xyz[:, :2], tag.dot_radius)
    with pytest.raises(ValueError):
        refine_dots(img, camera, rt, tag.dot_xyz, -tag.dot_radius)
    with pytest.raises(TypeError):
        refine_dots(img, "camera", rt, tag.dot_xyz, tag.dot_radius)
    with pytest.raises(ValueError):
        RefineParams(scale_range=(1.1, 1.3))


def _random_samples(rng, n, m):
    """Board points and Jacobians of n x m pixel samples near dots of ~1-2 mm, and 5 normalised
    Gauss-Hermite nodes."""
    px, py = rng.normal(0, 2.0, (n, m)), rng.normal(0, 2.0, (n, m))
    J = np.eye(2) * rng.uniform(0.3, 1.2, (n, m, 1, 1)) + rng.normal(0, 0.1, (n, m, 2, 2))
    gy, gw = np.polynomial.hermite_e.hermegauss(5)
    return px, py, J, gy, gw / gw.sum()


def test_compiled_chord_ink_matches_numpy(monkeypatch):
    from runecal.loop import refine as R

    if R._chord_lib() is None:
        pytest.skip("runecal._native._chordink is not built")
    rng = np.random.default_rng(2)
    n, m = 40, 60
    px, py, J, gy, gw = _random_samples(rng, n, m)
    cx, cy = rng.normal(0, 0.2, (n, 1)), rng.normal(0, 0.2, (n, 1))
    rr, sg = rng.uniform(0.8, 2.5, (n, 1)), rng.uniform(0.3, 1.5, (n, 1))
    ref = R._chord_ink_numpy(px, py, J, cx, cy, rr, sg, gy, gw, True)
    got = R._chord_ink(px, py, J, cx, cy, rr, sg, gy, gw, True)
    assert 0.05 < ref[0].mean() < 0.95  # both inside and outside the dots
    # Phi by A&S 7.1.26 (|error| <= 1.5e-7); the derivatives use the exact Gaussian
    assert np.max(np.abs(got[0] - ref[0])) < 2e-7
    for a, b in zip(got[1:], ref[1:]):
        assert np.allclose(a, b, rtol=1e-9, atol=1e-12)
    f_only = R._chord_ink(px, py, J, cx, cy, rr, sg, gy, gw, False)
    assert np.array_equal(f_only, got[0])
    monkeypatch.setenv("RUNECAL_NATIVE", "0")
    assert R._chord_lib() is None


def test_refine_dots_same_with_and_without_compiled_kernel(tag, monkeypatch):
    from runecal.loop import refine as R

    if R._chord_lib() is None:
        pytest.skip("runecal._native._chordink is not built")
    camera = builtin_camera("strong")
    rt = pose_at(camera, tag, (300, 250), 35.0)
    img, _ = render_view(tag, camera, rt, Look(), np.random.default_rng(4))
    a = refine_dots(img, camera, rt, tag.dot_xyz, tag.dot_radius)
    monkeypatch.setenv("RUNECAL_NATIVE", "0")
    b = refine_dots(img, camera, rt, tag.dot_xyz, tag.dot_radius)
    assert a.ok.sum() > 0.9 * len(a.ok) and np.array_equal(a.ok, b.ok)
    # 1.5e-7 of the step in the model moves centres by ~1e-6 px at most
    assert np.nanmax(np.abs(a.xy - b.xy)) < 1e-5


def test_compiled_normal_equations_match_numpy():
    from runecal.loop import refine as R

    if R._normal_lib() is None:
        pytest.skip("runecal._native._chordink is not built")
    rng = np.random.default_rng(3)
    n, m = 30, 50
    PX, PY, JJ, gy, gw = _random_samples(rng, n, m)
    VALID = (rng.uniform(size=(n, m)) < 0.85).astype(float)
    VAL = rng.uniform(20, 230, (n, m)) * VALID
    cx, cy, rho = rng.normal(0, 0.2, n), rng.normal(0, 0.2, n), rng.uniform(0.8, 2.5, n)
    th = np.column_stack([rng.normal(0, 0.05, (n, 2)), rng.uniform(0.9, 1.1, n), rng.uniform(0.02, 1.5, n),
                          rng.uniform(180, 230, n), rng.uniform(100, 180, n)])  # sigma < 0.05 is clamped
    counts = VALID.sum(1).astype(int)
    rows = np.array([0, 3, 4, 17, 29])
    nbink = rng.uniform(0, 30, (len(rows), m))
    for nb, hk in ((None, None), (nbink, 1.5), (nbink, None)):
        ref = R._normal_equations_numpy(rows, PX, PY, JJ, VAL, VALID, nb, cx, cy, rho, th, counts, gy, gw, hk)
        got = R._normal_equations(rows, PX, PY, JJ, VAL, VALID, nb, cx, cy, rho, th, counts, gy, gw, hk)
        for a, b in zip(got, ref):
            assert a.shape == b.shape
            scale = np.max(np.abs(b), axis=tuple(range(1, b.ndim)), keepdims=True)
            assert np.all(np.abs(a - b) <= 1e-10 * scale)  # summation order only
        # the Huber weights change the result: the comparison is not vacuous
        if hk is not None:
            plain = R._normal_equations(rows, PX, PY, JJ, VAL, VALID, nb, cx, cy, rho, th, counts, gy, gw, None)
            assert np.max(np.abs(plain[1] - got[1])) > 1e-3 * np.max(np.abs(got[1]))


@pytest.mark.parametrize("vignetting, gradient", [(0.6, 0.0), (0.0, 0.5)])
def test_uneven_light_is_divided_out(tag, vignetting, gradient):
    """Vignetting or a lighting gradient puts a brightness ramp across each dot, which pulls a
    disc fitted with one paper level towards the darker side (in a vignetted corner: outwards,
    like distortion). The illumination field fitted to the dots' paper levels and divided out
    of the patches (``flat_field``, default) removes the bias; on evenly lit images it changes
    nothing."""
    cam = builtin_camera("strong")
    rt = pose_at(cam, tag, (1120.0, 820.0), 30.0)
    look = Look(blur_sigma_px=0.6, noise_sigma=2.0, psf="continuous", vignetting=vignetting, gradient=gradient,
                gradient_deg=45.0)
    even = Look(blur_sigma_px=0.6, noise_sigma=2.0, psf="continuous")
    stats = {}
    for name, lk in (("uneven", look), ("even", even)):
        c, img, tr = render_crop(cam, tag, rt, lk, 1)
        idx = np.flatnonzero(tr.dot_visible)
        for ff in (0, 2):
            r = refine_dots(img, c, rt, tag.dot_xyz[idx], tag.dot_radius[idx], RefineParams(flat_field=ff))
            assert r.ok.all()
            e = r.xy - tr.dot_xy[idx]
            d = tr.dot_xy[idx] - cam.K[:2, 2] + (cam.K[:2, 2] - c.K[:2, 2])  # from the principal point
            radial = np.mean(np.sum(e * d, 1) / np.linalg.norm(d, axis=1))
            stats[name, ff] = (float(np.sqrt(np.mean(e ** 2))), float(radial))
    # evenly lit: the same centres to well under the noise (the field is flat)
    assert abs(stats["even", 2][0] - stats["even", 0][0]) < 0.05 * stats["even", 0][0]
    # uneven: biased without the field (mean over 79 dots, noise ~0.007 px each: SE < 0.001 px)
    rms0, rad0 = stats["uneven", 0]
    rms2, rad2 = stats["uneven", 2]
    assert rms2 < 0.9 * rms0
    assert abs(rad2) < 0.4 * abs(rad0)
    with pytest.raises(ValueError):
        RefineParams(flat_field=5)


def test_illumination_field_recovers_a_smooth_field():
    from runecal.loop.refine import illumination_field

    rng = np.random.default_rng(3)
    xy = rng.uniform([0, 0], [1280, 960], (300, 2))
    true = lambda u, v: 200.0 * (1.0 - 0.3 * (((u - 640) ** 2 + (v - 480) ** 2) / 800.0 ** 2)) + 0.01 * u  # noqa: E731
    level = true(xy[:, 0], xy[:, 1]) + rng.normal(0, 1.0, 300)
    level[:20] -= 80.0  # a neighbour's ink in the paper ring: dropped by the re-weighted fit
    f = illumination_field(xy, level, 2, (1280, 960))
    g = rng.uniform([0, 0], [1280, 960], (100, 2))
    assert np.max(np.abs(f(g[:, 0], g[:, 1]) - true(g[:, 0], g[:, 1]))) < 0.6
    assert illumination_field(xy[:20], level[:20], 2, (1280, 960)) is None  # too few per term
