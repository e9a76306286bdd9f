"""Tests of stages ``candidates``, ``dualconic`` and ``edgemodel`` (runecal.detect.ellipses) against
exactly rendered dots.

The renderer below area-samples each board circle through the camera (6x6 samples per pixel,
distortion included), then blurs (Gaussian, 0.6 px) and adds Gaussian noise (2 grey levels) and
quantises. With a contrast of 160 grey levels and ~60 edge pixels per dot, noise alone moves a
centre by ~0.003 px; rendering and fit bias stay below ~0.01 px, so centre tolerances of
0.02-0.03 px here are ~2-3x the expected error, yet an off-by-half-pixel convention or a broken
refinement (stage-``candidates`` centres err by 0.1-0.3 px) fails them.
"""

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from runecal.camera import Camera
from runecal.detect.conics import conic_from_ellipse, project_circle_conic, ellipse_from_conic
from runecal.detect.dots import EllipseParams, Ellipses
from runecal.detect.ellipses import find_ellipses, refine_ellipses
from runecal.detect.s01_image import as_gray

from runecal.render import look_at_pose
from runecal.testing import data_dir
from runecal.testing.images import render_dots

CAM = Camera(K=np.array([[1100.0, 0, 319.5], [0, 1100.0, 239.5], [0, 0, 1]]), dist=np.zeros(5),
             size=(640, 480))
PHOTOS = data_dir() / "cctag-real-photos"


def grid(nx=7, ny=5, step=12.0):
    xs, ys = np.meshgrid((np.arange(nx) - (nx - 1) / 2) * step, (np.arange(ny) - (ny - 1) / 2) * step)
    return np.stack([xs.ravel(), ys.ravel(), 0 * xs.ravel()], -1)


def match(E, truth, tol=3.0):
    d, j = cKDTree(E.center).query(truth)
    assert np.all(d < tol), f"{np.sum(d >= tol)} true dots not found"
    return j


@pytest.mark.parametrize("tilt_deg,radius", [(0.0, 2.5), (0.0, 4.0), (40.0, 3.0), (65.0, 4.0)])
def test_refined_ellipse_matches_true_conic(tilt_deg, radius):
    rng = np.random.default_rng(10)
    rt = np.array([np.radians(tilt_deg), 0.2, 0.0, 0.0, 0.0, 450.0])
    C = grid()
    img = render_dots(CAM, rt, C, radius, rng)
    E = find_ellipses(img)
    true_c, true_ax, _ = ellipse_from_conic(project_circle_conic(CAM.K, rt, C, radius))
    j = match(E, true_c)
    assert len(E) == len(C)  # no spurious candidates on clean paper
    err = np.linalg.norm(E.center[j] - true_c, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.02, err.max()
    assert np.abs(E.axes[j] - true_ax).max() < 0.12
    # the gradient integral across the edge is the step (160), less where the band of a thin
    # (steep) dot reaches the opposite edge's blur
    assert np.all(np.abs(E.contrast[j] - 160) < (0.3 if tilt_deg > 60 else 0.1) * 160)
    assert np.all(E.residual[j] < 0.15) and np.all(E.n_edge[j] >= 20)
    assert np.all(E.axes[:, 0] >= E.axes[:, 1])
    # stage candidates alone is coarser but finds the same dots
    E1 = find_ellipses(img, EllipseParams(refine=False))
    j1 = match(E1, true_c)
    err1 = np.linalg.norm(E1.center[j1] - true_c, axis=1)
    assert err1.max() < 0.6


def test_neighbouring_dots_do_not_contaminate():
    """RUNE-129-like packing: dot radius 4.5 px, gaps of 2.5 px between dot edges."""
    rng = np.random.default_rng(11)
    rt = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 500.0])
    mm_per_px = 500.0 / 1100.0
    r = 4.5 * mm_per_px
    C = grid(9, 7, step=(2 * 4.5 + 2.5) * mm_per_px)
    img = render_dots(CAM, rt, C, r, rng)
    E = find_ellipses(img)
    truth = CAM.project_board(rt, C)
    j = match(E, truth)
    err = np.linalg.norm(E.center[j] - truth, axis=1)
    # inner dots have neighbours on all sides: their centres stay unbiased by symmetry only if
    # the edges do not leak, so test the border dots (one-sided neighbours) too
    assert np.sqrt(np.mean(err ** 2)) < 0.025 and err.max() < 0.06
    assert np.allclose(E.axes[j], 4.5, atol=0.12)


def test_illumination_gradient():
    rng = np.random.default_rng(12)
    rt = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 450.0])
    C = grid()
    u = np.linspace(0, 1, CAM.size[0])
    shading = np.broadcast_to(0.35 + 0.8 * u, (CAM.size[1], CAM.size[0]))  # x3.3 across
    img = render_dots(CAM, rt, C, 3.5, rng, shading=shading)
    E = find_ellipses(img)
    true_c, _, _ = ellipse_from_conic(project_circle_conic(CAM.K, rt, C, 3.5))
    j = match(E, true_c)
    err = np.linalg.norm(E.center[j] - true_c, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.03


def test_polarity():
    rng = np.random.default_rng(13)
    rt = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 450.0])
    C = grid()
    img = 255 - render_dots(CAM, rt, C, 3.5, rng)  # light dots on dark
    truth = CAM.project_board(rt, C)
    El = find_ellipses(img, EllipseParams(polarity="light"))
    j = match(El, truth)
    assert np.all(El.polarity == -1) and np.all(El.contrast[j] > 140)
    assert np.sqrt(np.mean(np.sum((El.center[j] - truth) ** 2, 1))) < 0.02
    Ed = find_ellipses(img, EllipseParams(polarity="dark"))
    if Ed:
        assert cKDTree(Ed.center).query(truth)[0].min() > 3
    Eb = find_ellipses(img, EllipseParams(polarity="both"))
    match(Eb, truth)


@pytest.fixture(scope="module")
def dot_image():
    rng = np.random.default_rng(14)
    rt = np.array([0.4, 0.0, 0.0, 0.0, 0.0, 450.0])
    return render_dots(CAM, rt, grid(), 3.5, rng)


def test_image_types_agree(dot_image):
    ref = find_ellipses(dot_image)
    assert len(ref) == 35
    variants = {
        "uint16": dot_image.astype(np.uint16) * 257,
        "float01": dot_image / 255.0,
        "float255": dot_image.astype(np.float64) + 0.25,  # max > 1: taken as grey levels
        "bgr": np.repeat(dot_image[..., None], 3, axis=2),
        "bgra": np.concatenate([np.repeat(dot_image[..., None], 3, 2),
                                np.full(dot_image.shape + (1,), 255, np.uint8)], 2),
        "hw1": dot_image[..., None],
        "int32": dot_image.astype(np.int32),
        "noncontiguous": np.asfortranarray(dot_image),
    }
    for name, im in variants.items():
        E = find_ellipses(im)
        assert len(E) == len(ref), name
        assert np.abs(E.center - ref.center).max() < 2e-3, name
    assert as_gray(dot_image.astype(np.uint16) * 257).max() == pytest.approx(dot_image.max())


def test_nothing_there_is_falsy_with_reason():
    # (a plain 1200x1100 page: large enough to be thresholded by tiles, none of which can hold ink)
    page = np.clip(np.random.default_rng(2).normal(180, 1.0, (1200, 1100)), 0, 255).astype(np.uint8)
    for im in [np.zeros((0, 0), np.uint8), np.zeros((5, 7), np.uint8),
               np.full((200, 300), 128, np.uint8), np.full((100, 100), np.nan), page]:
        E = find_ellipses(im)
        assert not E and len(E) == 0 and E.reason
    assert find_ellipses(np.zeros((0, 10, 3), np.uint8)).reason


def test_corrupt_input_raises_value_error_and_wrong_types_type_error(dot_image):
    for bad in [None, "image.png", [[1, 2], [3, 4]], np.zeros((4, 4, 2), np.uint8),
                np.zeros((2, 3, 4, 5), np.uint8), np.array([["a"]], dtype=object), np.zeros(10)]:
        with pytest.raises(ValueError):
            find_ellipses(bad)
    # a file that fails to decode arrives as None
    with pytest.raises(ValueError, match="None"):
        find_ellipses(cv2.imdecode(np.frombuffer(b"\x89PNG garbage", np.uint8), cv2.IMREAD_UNCHANGED))
    huge = np.broadcast_to(np.uint8(200), (40000, 40000))  # no memory behind it
    with pytest.raises(ValueError, match="max_image_pixels"):
        find_ellipses(huge)
    with pytest.raises(TypeError):
        find_ellipses(dot_image, params={"refine": False})
    with pytest.raises(TypeError):
        refine_ellipses(dot_image, "not ellipses")
    for kw in [dict(polarity="grey"), dict(block_size_px=60), dict(min_axis_px=0),
               dict(min_axis_ratio=1.5), dict(band_px=0.5), dict(max_gradient_angle_deg=120)]:
        with pytest.raises(ValueError):
            EllipseParams(**kw)


def test_partly_corrupt_image_still_works(dot_image):
    im = dot_image.astype(float)
    im[:60] = np.nan  # a truncated decode / dead rows
    im[-40:] = 0.0
    E = find_ellipses(im)
    truth = CAM.project_board(np.array([0.4, 0, 0, 0, 0, 450.0]), grid())
    inside = (truth[:, 1] > 70) & (truth[:, 1] < 480 - 50)
    match(E, truth[inside])


def test_large_image_and_noise_keep_counts_sane():
    rng = np.random.default_rng(15)
    noise = np.clip(128 + rng.normal(0, 25, (1500, 2000)), 0, 255).astype(np.uint8)
    assert len(find_ellipses(noise)) < 20
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (600, 800)), (0, 0), 3)
    assert len(find_ellipses(texture)) < 100


def test_ellipses_container():
    E = Ellipses.empty("why")
    assert not E and E.reason == "why" and E.center.shape == (0, 2) and E.conic.shape == (0, 3, 3)
    C = conic_from_ellipse(np.array([[10.0, 20], [30, 40]]), np.array([[5.0, 3], [4, 4]]),
                           np.array([0.1, 0.0]))
    F = Ellipses.from_conics(C, [0.1, 0.2], [100, 90], [30, 40], [1, -1])
    assert len(F) == 2 and F
    assert np.allclose(F.center, [[10, 20], [30, 40]])
    G = Ellipses.concatenate([F, E, F.subset([1])])
    assert len(G) == 3 and np.allclose(G.residual, [0.1, 0.2, 0.2])
    assert len(G.subset(G.polarity > 0)) == 1
    assert not F.subset(np.zeros(2, bool))
    with pytest.raises(ValueError):
        F.subset(np.zeros(3, bool))
    with pytest.raises(ValueError):
        Ellipses(center=np.zeros((2, 2)), axes=np.zeros((3, 2)), angle=np.zeros(2),
                 conic=np.zeros((2, 3, 3)), residual=np.zeros(2), contrast=np.zeros(2),
                 n_edge=np.zeros(2), polarity=np.ones(2))


@pytest.mark.skipif(not PHOTOS.is_dir(), reason="CCTag photos not present")
@pytest.mark.parametrize("name", ["cctag_01.png", "cctag_02.png"])
def test_real_photos_yield_cctag_ring_edges(name):
    """The printed CCTag markers' ring edges come out as concentric ellipses (no ground truth:
    a marker is a cluster of >= 2 ellipses with centres within 2 px and distinct sizes)."""
    im = cv2.imread(str(PHOTOS / name), cv2.IMREAD_UNCHANGED)
    E = find_ellipses(im, EllipseParams(polarity="both"))
    assert 0 < len(E) < 300
    big = np.flatnonzero(E.axes[:, 0] >= 15)
    lab = np.arange(len(big))
    for i, j in cKDTree(E.center[big]).query_pairs(2.0):
        lab[lab == lab[j]] = lab[i]
    sizes = np.bincount(lab)
    markers = np.flatnonzero(sizes >= 2)
    assert len(markers) >= 4, sizes
    assert np.sum(sizes >= 4) >= 2
    for m in markers:  # ring edges of one marker: distinct radii, good fits
        members = big[lab == m]
        a = np.sort(E.axes[members, 0])
        assert np.all(np.diff(a) > 1.0)
        assert np.median(E.residual[members]) < 0.2


# ----------------------------------------------------------------------------------------------
# real targets through runecal.render (the images scripts/bench_ellipses.py measures)
# ----------------------------------------------------------------------------------------------

def _tag_pose(target, distance, tilt_deg, axis_deg, roll_deg):
    """rt_cam_board looking at the tag centre from ``distance`` mm (as bench_ellipses)."""
    return look_at_pose((0.0, 0.0, distance), target.tags[0].center,
                        np.radians(tilt_deg), np.radians(axis_deg), np.radians(roll_deg))


def _crlb(conic, contrast, blur, noise):
    """Per-point Cramer-Rao bound of a dot centre from its blurred edge (bench_ellipses)."""
    _, axes, _ = ellipse_from_conic(conic)
    a, b = axes[:, :1], axes[:, 1:]
    t = np.linspace(0, 2 * np.pi, 256, endpoint=False)[None]
    tx, ty = -a * np.sin(t), b * np.cos(t)
    dl = np.hypot(tx, ty) * (2 * np.pi / 256)
    nx, ny = ty / np.hypot(tx, ty), -tx / np.hypot(tx, ty)
    s = np.sqrt(blur ** 2 + 1 / 12)
    I_l = contrast ** 2 / (2 * np.sqrt(np.pi) * s * (noise ** 2 + 1 / 12))
    return np.sqrt(1 / (I_l * (nx * nx * dl).sum(1)) + 1 / (I_l * (ny * ny * dl).sum(1)))


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0, 60.0])
def test_rune129_tag_every_dot_found_at_the_noise_floor(tag129, camera, tilt_deg):
    """A real RUNE-129 tag (79 dots, gaps down to ~1.1 px between inner dots at 60 deg) by
    runecal.render: every visible dot is found, and the bias-corrected centre is within the
    target 0.015 px RMS of the true projected centre. The noise alone gives ~0.006 px here
    (Cramer-Rao bound ~0.0055-0.0068 px, asserted below with 40 % margin), the renderer and
    the edge model ~0.003-0.009 px; the previous dual-conic fit measured 0.015-0.032 px and
    lost ~30 % of the dots at 60 deg."""
    from runecal.detect.s11_centers import correct_centers
    from runecal.render import Look, render_view

    rng = np.random.default_rng(100 + int(tilt_deg))
    rt = _tag_pose(tag129, 540.0, tilt_deg, rng.uniform(0, 180), rng.uniform(0, 360))
    look = Look(blur_sigma_px=0.6, noise_sigma=2.0)
    img, truth = render_view(tag129, camera, rt, look, rng)
    q = truth.dot_xy[truth.dot_visible]
    assert len(q) == len(tag129.dot_xyz)
    E = find_ellipses(img)
    # accuracy is that of the refined dots (the stage-candidates fallbacks fail max_residual_px, see
    # EllipseParams.keep_unrefined)
    E = E.subset(E.residual <= EllipseParams().max_residual_px)
    d, j = cKDTree(E.center).query(q)
    found = d < 1.0
    # bench: 0 misses in 632 dots per tilt up to 45 deg, 1 in 632 at 60 deg
    assert np.sum(~found) <= (0 if tilt_deg < 45 else 1), f"{np.sum(~found)} of {len(q)} dots not found"
    j, q = j[found], q[found]
    xy = correct_centers(E.subset(j), camera, rt)
    err = np.linalg.norm(xy - q, axis=1)
    # target 0.015 px; at 60 deg a view with a missed (unmodelled) neighbour measures 0.0166
    # (bench: pinhole 60 deg 0.0106, small 60 deg 0.0164 over 8 views), so 0.02 there
    assert np.sqrt(np.mean(err ** 2)) < (0.015 if tilt_deg < 45 else 0.02), \
        (np.sqrt(np.mean(err ** 2)), err.max())
    # worst dot: thin (b ~ 1.7 px), crowded inner dots at 60 deg still reach ~0.07-0.1 px
    assert err.max() < (0.06 if tilt_deg < 45 else 0.12)
    # evidence: contrast ~ the rendered step (0.77 of 255), residuals small
    # (thin dots at 60 deg fit a step 5-10 % low)
    assert np.all(np.abs(E.contrast[j] - 0.77 * 255) < (0.1 if tilt_deg < 45 else 0.15) * 0.77 * 255)
    assert np.median(E.residual[j]) < 0.05
    # the noise floor itself
    C = project_circle_conic(camera.K, rt, tag129.dot_xyz, tag129.dot_radius)
    floor = np.sqrt(np.mean(_crlb(C, 0.77 * 255, 0.6, 2.0) ** 2))
    assert 0.004 < floor < 0.008


def test_edge_model_noise_part_is_near_the_cramer_rao_bound(tag129, camera):
    """Same view without and with noise: the noise-induced part of the centre (difference of
    the two fits, per dot) is within 1.5x of the Cramer-Rao bound (an efficient estimator gives
    1.0-1.2x; the dual-conic fit gave ~1.3x plus its bias)."""
    from dataclasses import replace

    from runecal.render import Look, effects
    from runecal.render.scene import render_linear

    camera = camera.replace(dist=np.zeros(5))  # so that the exact image conic is known
    rng = np.random.default_rng(7)
    rt = _tag_pose(tag129, 500.0, 35.0, 30.0, 10.0)
    look = Look(blur_sigma_px=0.6, noise_sigma=2.0)
    lin, truths, _ = render_linear(camera, [(tag129, rt)], look, rng)
    lin = effects.optics(lin, look)
    q = truths[0].dot_xy
    clean = effects.sensor(lin, replace(look, noise_sigma=0.0, dtype="float32"), rng)
    E0 = find_ellipses(clean)
    j0 = match(E0, q, 1.0)
    sys_err = np.linalg.norm(E0.center[j0] - q, axis=1)
    diffs = []
    for _ in range(3):
        E = find_ellipses(effects.sensor(lin, look, rng))
        j = match(E, q, 1.0)
        diffs.append(E.center[j] - E0.center[j0])
    noise_rms = np.sqrt(np.mean(np.sum(np.concatenate(diffs) ** 2, 1)))
    C = project_circle_conic(camera.K, rt, tag129.dot_xyz, tag129.dot_radius)
    floor = np.sqrt(np.mean(_crlb(C, 0.77 * 255, 0.6, 2.0) ** 2))
    assert noise_rms < 1.5 * floor, (noise_rms, floor)
    assert noise_rms > 0.7 * floor  # a bound is a bound: far below it the test is broken
    # without noise the ellipse centres sit on the exact conic's centre to ~0.005 px (the
    # ellipse centre itself is biased from the projected centre by < 0.02 px at 35 deg)
    true_c, _, _ = ellipse_from_conic(C)
    sys_conic = np.linalg.norm(E0.center[j0] - true_c, axis=1)
    assert np.sqrt(np.mean(sys_conic ** 2)) < 0.008, sys_conic.max()
    assert sys_err.max() < 0.1


def test_fit_edge_model_recovers_an_exact_model():
    """Samples of the model itself (blurred ellipse + paper gradient, no noise) are fitted back
    to 1e-6 px from a start 0.3 px and 0.3 px-in-axis off."""
    from scipy.special import ndtr

    from runecal.detect.s04_edgemodel import _edge_distance, fit_edge_model

    rng = np.random.default_rng(3)
    n = 5
    c = rng.uniform(20, 80, (n, 2))
    ax = np.stack([rng.uniform(4, 9, n), rng.uniform(2, 4, n)], 1)
    an = rng.uniform(-1.5, 1.5, n)
    groups, xy, val = [], [], []
    for i in range(n):
        uu, vv = np.meshgrid(np.arange(int(c[i, 0]) - 12, int(c[i, 0]) + 13),
                             np.arange(int(c[i, 1]) - 12, int(c[i, 1]) + 13))
        q = np.stack([uu.ravel(), vv.ravel()], 1).astype(float)
        cs, sn = np.cos(an[i]), np.sin(an[i])
        M = np.array([[cs, -sn], [sn, cs]]) @ np.diag(1 / ax[i] ** 2) @ np.array([[cs, sn], [-sn, cs]])
        x, y = q[:, 0] - c[i, 0], q[:, 1] - c[i, 1]
        d = _edge_distance(x, y, M[0, 0], M[0, 1], M[1, 1])
        keep = np.abs(d) < 2.5
        v = 200 + 0.5 * x - 0.3 * y - 150 * ndtr(-d / 0.7)
        groups.append(np.full(keep.sum(), i))
        xy.append(q[keep])
        val.append(v[keep])
    Cf, con, sig, res, nu = fit_edge_model(np.concatenate(groups), np.concatenate(xy),
                                           np.concatenate(val), n, c + 0.3, ax + 0.3, an + 0.05,
                                           np.ones(n, int), iterations=8, tol_px=0.0)
    cf, af, _ = ellipse_from_conic(Cf)
    assert np.abs(cf - c).max() < 1e-6 and np.abs(af - ax).max() < 1e-6
    assert np.allclose(con, 150, atol=1e-4) and np.allclose(sig, 0.7, atol=1e-6)
    assert np.all(res < 1e-6)
    # with the default early exit (a dot stops once its robust centre step is < 1e-3 px) the
    # centre is still within 1e-4 px, far below the ~6e-3 px noise floor of real images
    Cd = fit_edge_model(np.concatenate(groups), np.concatenate(xy), np.concatenate(val), n,
                        c + 0.3, ax + 0.3, an + 0.05, np.ones(n, int), iterations=8)[0]
    assert np.abs(ellipse_from_conic(Cd)[0] - c).max() < 1e-4


def test_small_dots_stage2_cannot_fit_are_kept_with_a_failing_residual(tag129, camera):
    """A RUNE-129 tag at 900 mm and 60 deg (b ~ 1.1-1.6 px): the dots the sub-pixel fit fails on
    come back with their moment ellipse (keep_unrefined) and a residual of at least
    2 max_residual_px; filtering on ``residual <= max_residual_px`` gives exactly the
    keep_unrefined=False result. Measured: 91 % of the dots within 1 px (66 % refined
    only; 38 % with the former min_axis_px=1.5 and no fallback)."""
    from dataclasses import replace

    from runecal.render import Look, render_view

    rng = np.random.default_rng(11)
    rt = _tag_pose(tag129, 900.0, 60.0, 30.0, 10.0)
    img, truth = render_view(tag129, camera, rt, Look(blur_sigma_px=0.6, noise_sigma=2.0), rng)
    q = truth.dot_xy[truth.dot_visible]
    P = EllipseParams()
    E = find_ellipses(img, P)
    Er = find_ellipses(img, replace(P, keep_unrefined=False))
    good = E.residual <= P.max_residual_px
    assert np.array_equal(E.subset(good).center, Er.center)
    assert np.array_equal(E.subset(good).residual, Er.residual)
    assert np.all(E.residual[~good] >= 2 * P.max_residual_px)
    d_all = cKDTree(E.center).query(q)[0]
    d_ref = cKDTree(Er.center).query(q)[0]
    assert np.sum(~good) > 0 and np.mean(d_all < 1.0) > np.mean(d_ref < 1.0)
    assert np.mean(d_all < 1.0) >= 0.85, np.mean(d_all < 1.0)
    # the kept stage-candidates centres are sub-pixel, just not refined
    assert np.percentile(d_all[d_all < 1.0], 90) < 0.4
