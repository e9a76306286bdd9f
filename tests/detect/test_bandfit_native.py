"""The compiled dual-conic kernel (runecal/_native/_bandfit.c) against the numpy reference.

``refine_ellipses_aligned`` runs one dual-conic pass per iteration through the kernel when it is
built (``runecal._native.bandfit.refine_pass``: band pixels, Scharr gradients, the dual-conic
fit, residual, contrast, n_edge) and ``_band_samples`` enumerates band pixels through it; the
numpy code (``_band_samples_numpy``, ``_refine_core``, ``conics.fit_dual_conics``) is the
reference. The band samples are the same (positions, indices and gradients exactly; distances
and normals by the same operations); the fit differs by rounding only (Gram matrix, 5x5 solve,
3x3 inverse: BLAS / LAPACK against plain C), measured (this machine) <= 3e-15 on the
normalised conics, <= 5e-13 px on the dual-conic centres of real dots and 1.3e-10 px over all
candidates (ill-conditioned clutter fits included); after the edge model, which amplifies such
differences at some dots, <= 6e-10 px. The tolerances (1e-12 on conic entries, 1e-9 px on
centres, 1e-7 relative on residuals) leave room for other machines while any difference of
algorithm (a missed sample, another weight, a wrong sector) is orders of magnitude larger.
Stage ``candidates``' contour moments and residuals (runecal/_native/_contours.c) are compared
bit for bit.
"""

import os
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pytest
from scipy.special import ndtr

import runecal.detect.conics as CN
import runecal.detect.s01_image as S1
import runecal.detect.s02_candidates as S2
import runecal.detect.s03_dualconic as S3
from runecal.camera import builtin_camera
from runecal._native import bandfit, contours
from runecal._native.loader import BANDFIT, Library
from runecal.detect.conics import conic_from_ellipse, ellipse_from_conic, normalize_conic
from runecal.detect.dots import EllipseParams, Ellipses
from runecal.detect.ellipses import find_ellipses, refine_ellipses_aligned
from runecal.detect.s04_edgemodel import _edge_distance
from runecal.render import Look, look_at_pose, render_view
from runecal.targets.layout import rune_board, rune_tag


needs_lib = pytest.mark.skipif(not BANDFIT.built(),
                               reason=f"native band kernel not built: {BANDFIT.load_error()}")

P = EllipseParams()
COS_MAX = np.cos(np.radians(P.max_gradient_angle_deg))


@pytest.fixture
def native_on(monkeypatch):
    """The compiled kernels enabled whatever RUNECAL_NATIVE says (these tests are about them)."""
    monkeypatch.delenv("RUNECAL_NATIVE", raising=False)
    assert BANDFIT.available()


def _no_band_kernel(monkeypatch):
    """Only these kernels (dual-conic pass, contour sums) disabled (the edge-model kernel stays
    as it is)."""
    monkeypatch.setattr(bandfit, "_fn", lambda *a: None)
    monkeypatch.setattr(contours, "_fn", lambda *a: None)


# ----------------------------------------------------------------------------------------------
# images
# ----------------------------------------------------------------------------------------------

def _synthetic(h, w, ells, rng, blur=0.7, noise=2.0, paper=200.0, ink=40.0, grad=(0.05, -0.03),
               light=False):
    """Float image of blurred filled ellipses ``(centre, axes, angle)`` (the edge model's own
    profile), with a paper gradient and Gaussian noise."""
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    img = paper + grad[0] * (uu - w / 2) + grad[1] * (vv - h / 2)
    for c, ax, an in ells:
        cs, sn = np.cos(an), np.sin(an)
        Rot = np.array([[cs, -sn], [sn, cs]])
        M = Rot @ np.diag(1 / np.asarray(ax, float) ** 2) @ Rot.T
        d = _edge_distance(uu - c[0], vv - c[1], M[0, 0], M[0, 1], M[1, 1])
        img = img - (paper - ink) * ndtr(-d / blur)
    if light:
        img = 255.0 - img
    return img + rng.normal(0, noise, img.shape)


def _border_scene(rng):
    """Dots of assorted size and tilt, several of them cut by the image border (conics from
    the truth, not from stage ``candidates``, which drops such dots)."""
    h, w = 90, 130
    ells = [((3.2, 40.3), (6.0, 4.0), 0.3), ((126.7, 20.4), (5.0, 3.0), -1.0),
            ((60.2, 1.6), (4.5, 4.2), 0.0), ((70.4, 87.9), (7.0, 2.5), 1.2),
            ((0.4, 0.3), (5.0, 5.0), 0.0), ((30.3, 30.7), (4.0, 3.5), 0.7),
            ((80.6, 45.2), (9.0, 6.0), -0.4), ((105.1, 70.8), (2.2, 1.3), 0.9),
            ((50.5, 60.5), (1.2, 0.9), 0.2)]
    img = _synthetic(h, w, ells, rng)
    # start conics off the truth by up to 0.4 px / 0.3 px / 0.05 rad
    C = np.stack([conic_from_ellipse(np.add(c, rng.uniform(-0.4, 0.4, 2)),
                                     np.add(ax, rng.uniform(-0.3, 0.3, 2)),
                                     an + rng.uniform(-0.05, 0.05)) for c, ax, an in ells])
    return img, C


def _pose(target, distance, tilt_deg, axis_deg, roll_deg):
    return look_at_pose((0.0, 0.0, distance), target.tags[0].center,
                        np.radians(tilt_deg), np.radians(axis_deg), np.radians(roll_deg))


@pytest.fixture(scope="module")
def rendered():
    """Rendered RUNE-Tag images (name, uint8 image, params)."""
    cam = builtin_camera("small")
    tag = rune_tag("rune129", radius=50.0)
    board = rune_board("rune129", sheet="A3", grid=(5, 2))
    rng = np.random.default_rng(20240611)
    out = []
    for name, target, pose, look, light in [
            ("tag 430 mm 15 deg", tag, (430.0, 15.0, 40.0, 10.0), Look(), False),
            ("tag 520 mm 60 deg", tag, (520.0, 60.0, 100.0, 200.0), Look(), False),
            ("tag blur 1.2, gradient, noise", tag, (380.0, 35.0, 250.0, 80.0),
             Look(blur_sigma_px=1.2, gradient=0.2, noise_sigma=3.0), False),
            ("tag light dots", tag, (450.0, 40.0, 60.0, 300.0), Look(), True),
            ("board 700 mm 30 deg", board, (700.0, 30.0, 20.0, 5.0), Look(), False)]:
        img, _ = render_view(target, cam, _pose(target, *pose), look, rng)
        params = EllipseParams()
        if light:
            img = (255 - img.astype(np.int16)).astype(np.uint8)
            params = EllipseParams(polarity="light")
        out.append((name, img, params))
    return out


# ----------------------------------------------------------------------------------------------
# comparison helpers
# ----------------------------------------------------------------------------------------------

def _numpy_pass(gray, C, center, axes, polarity, params=P):
    """One dual-conic pass by the numpy reference; None where _band_samples is None."""
    smp = S3._band_samples_numpy(gray, C, params.band_px)
    if smp is None:
        return None
    grp, xy, grad, _, normal = smp
    Cn, res, con, ne = S3.dual_conic_pass(grp, xy, grad, normal, len(C), center, axes, polarity,
                                      params, CN.ellipse_perimeter(axes))
    cn, ax, _ = ellipse_from_conic(Cn)
    return Cn, res, con, ne, cn, ax


def _native_pass(gray, C, center, axes, polarity, params=P):
    out = bandfit.refine_pass(gray, C, center, axes, polarity, params.band_px,
                                  np.cos(np.radians(params.max_gradient_angle_deg)))
    assert out is not None, "the kernel declined the input"
    return None if out[0] == 0 else out[1:]


def assert_same_pass(ref, out, center_tol=1e-9, conic_tol=1e-12, rel=1e-7, axes_rel=1e-6):
    """Native pass ``out`` equals the numpy ``ref`` (conic, residual, contrast, n_edge, centre,
    axes) up to rounding. The semi-axes are the worst conditioned: from ``k = F + d . q0``,
    which cancels by ~(|q0| / a)^2 ~ 1e4 for dots hundreds of pixels from the origin, and for a
    thin bad fit (b ~ 0.2 px) by its small eigenvalue as well (measured 3e-7 relative there,
    ~1e-11 on real dots)."""
    if ref is None:
        assert out is None
        return
    Cr, rr, cr, nr, ctr, axr = ref
    Co, ro, co, no, cto, axo = out
    assert Co.shape == Cr.shape and ro.shape == rr.shape and no.dtype == nr.dtype
    np.testing.assert_array_equal(no, nr, err_msg="n_edge")
    fin = np.all(np.isfinite(Cr), axis=(1, 2))
    np.testing.assert_array_equal(np.all(np.isfinite(Co), axis=(1, 2)), fin, err_msg="failed fits")
    assert np.all(np.isnan(Co[~fin]))
    if fin.any():
        d = np.abs(Co[fin] - Cr[fin]).max()
        assert d <= conic_tol, d
    np.testing.assert_array_equal(np.isfinite(cto), np.isfinite(ctr), err_msg="centre NaN")
    np.testing.assert_array_equal(np.isfinite(axo), np.isfinite(axr), err_msg="axes NaN")
    f = np.isfinite(ctr)
    if f.any():
        d = np.abs(cto[f] - ctr[f]).max()
        assert d <= center_tol, d
    f = np.isfinite(axr)
    np.testing.assert_allclose(axo[f], axr[f], rtol=axes_rel, atol=0, err_msg="axes")
    np.testing.assert_array_equal(np.isnan(ro), np.isnan(rr), err_msg="residual NaN")
    np.testing.assert_allclose(ro, rr, rtol=rel, atol=1e-12, err_msg="residual")
    # same samples, same order, same operations: the contrast sums are equal
    np.testing.assert_allclose(co, cr, rtol=1e-13, atol=1e-13, err_msg="contrast")


def assert_same_samples(gray, C, band=P.band_px, return_index=True, gradient=True):
    """Native _band_samples equals _band_samples_numpy (the samples exactly)."""
    ref = S3._band_samples_numpy(gray, C, band, return_index=return_index, gradient=gradient)
    out = S3.band_samples(gray, C, band, return_index=return_index, gradient=gradient)
    if ref is None:
        assert out is None
        return None
    assert len(out) == len(ref)
    names = ["group", "xy", "grad", "dist", "normal", "index"]
    for name, r, o in zip(names, ref, out):
        if r is None:
            assert o is None, name
            continue
        assert o.shape == r.shape and o.dtype == r.dtype, name
        if name in ("dist", "normal"):
            np.testing.assert_allclose(o, r, rtol=1e-15, atol=1e-15, err_msg=name)
        else:
            np.testing.assert_array_equal(o, r, err_msg=name)
    return ref


def _candidates(img, params=P):
    gray = S1.gray_native(img)
    sign = -1 if params.polarity == "light" else 1
    return gray, S2._candidates(gray, params, sign, S2._LocalRange(gray, params))


# ----------------------------------------------------------------------------------------------
# one dual-conic pass and the band samples
# ----------------------------------------------------------------------------------------------

@needs_lib
def test_pass_matches_numpy_on_rendered_tags(rendered, native_on):
    for name, img, params in rendered:
        gray, cand = _candidates(img, params)
        assert len(cand) >= 60, name
        args = (gray, cand.conic, cand.center, cand.axes, cand.polarity, params)
        ref = _numpy_pass(*args)
        assert_same_pass(ref, _native_pass(*args))
        assert np.isfinite(ref[0]).all((1, 2)).mean() > 0.9, name  # real fits were compared
        # and a second pass from the refined ellipses (refine_iterations=2)
        good = np.isfinite(ref[4]).all(1)
        args2 = (gray, ref[0][good], ref[4][good], ref[5][good], cand.polarity[good], params)
        assert_same_pass(_numpy_pass(*args2), _native_pass(*args2))


@needs_lib
def test_samples_match_numpy_on_rendered_tags(rendered, native_on):
    for name, img, params in rendered[:3]:
        gray, cand = _candidates(img, params)
        assert_same_samples(gray, cand.conic)
        assert_same_samples(gray, cand.conic, return_index=True, gradient=False)
        assert_same_samples(gray, cand.conic, return_index=False, gradient=True)
        assert_same_samples(gray, cand.conic[::3], band=1.5)


@needs_lib
@pytest.mark.parametrize("kind", ["uint8", "float32", "float64"])
def test_pass_matches_numpy_with_border_dots(native_on, kind):
    """Dots cut by the image border (boxes clipped to the one-pixel interior), tiny ones, light
    and dark polarity, every image type the kernel takes (uint8: integer Scharr sums)."""
    rng = np.random.default_rng(11)
    img, C = _border_scene(rng)
    gray = {"uint8": np.clip(np.round(img), 0, 255).astype(np.uint8),
            "float32": img.astype(np.float32), "float64": img}[kind]
    c, ax, _ = ellipse_from_conic(C)
    for pol in (1, -1):
        g = gray if pol > 0 else (255 - gray if kind == "uint8" else 255.0 - gray)
        pv = np.full(len(C), pol)
        ref = _numpy_pass(g, C, c, ax, pv)
        assert_same_pass(ref, _native_pass(g, C, c, ax, pv))
        assert np.isfinite(ref[4]).all(1).sum() >= 5  # most of the cut dots still fit
        assert_same_samples(g, C)


@needs_lib
def test_degenerate_and_nan_conics(native_on):
    """NaN, all-zero, hyperbola, imaginary, out-of-image and image-filling conics mixed with
    good ones: the same failures (NaN rows), the same samples, the same fits."""
    rng = np.random.default_rng(12)
    img, C = _border_scene(rng)
    gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    h, w = gray.shape
    bad = [np.full((3, 3), np.nan),
           np.zeros((3, 3)),
           np.diag([1.0, -1.0, -4.0]),  # hyperbola
           np.diag([1.0, 1.0, 4.0]),  # imaginary ellipse
           conic_from_ellipse([1e4, -3e3], [5.0, 4.0], 0.2),  # far outside
           conic_from_ellipse([w / 2, h / 2], [400.0, 300.0], 0.1),  # box = whole image
           conic_from_ellipse([40.0, 40.0], [1e-3, 1e-3], 0.0),  # no pixel in the band
           np.array([[1.0, 0, np.inf], [0, 1.0, 0], [np.inf, 0, 1.0]])]
    CC = np.concatenate([np.stack(bad), C, np.stack(bad)[::-1]])
    n = len(CC)
    pol = np.ones(n, int)
    with np.errstate(all="ignore"):
        c0, a0, _ = ellipse_from_conic(CC)
        cen = np.where(np.isfinite(c0), c0, 50.0)
        axs = np.where(np.isfinite(a0), a0, 5.0)
        ref = _numpy_pass(gray, CC, cen, axs, pol)
        assert_same_pass(ref, _native_pass(gray, CC, cen, axs, pol))
        assert_same_samples(gray, CC)
    assert np.all(np.isnan(ref[0][:4])) and np.all(np.isnan(ref[0][-4:]))
    # NaN centres / axes of otherwise good conics (normalisation frame undefined): no fit
    cen2, axs2 = cen.copy(), axs.copy()
    cen2[9] = np.nan
    axs2[10, 0] = np.nan
    with np.errstate(all="ignore"):
        assert_same_pass(_numpy_pass(gray, CC, cen2, axs2, pol),
                         _native_pass(gray, CC, cen2, axs2, pol))


@needs_lib
def test_empty_input_and_images_without_usable_pixels(native_on):
    gray = np.full((40, 50), 120, np.uint8)
    z = np.zeros((0, 3, 3))
    # no conics: _band_samples is None, the pass has nothing to do
    assert S3._band_samples_numpy(gray, z, 2.5) is None
    assert S3.band_samples(gray, z, 2.5) is None
    assert bandfit.refine_pass(gray, z, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0),
                                   2.5, COS_MAX)[0] == 0
    # conics whose boxes hold no interior pixel
    C = np.stack([conic_from_ellipse([-30.0, 20.0], [4.0, 3.0], 0.0),
                  conic_from_ellipse([25.0, 90.0], [4.0, 3.0], 0.0)])
    c, ax, _ = ellipse_from_conic(C)
    assert _numpy_pass(gray, C, c, ax, np.ones(2, int)) is None
    assert _native_pass(gray, C, c, ax, np.ones(2, int)) is None
    assert S3.band_samples(gray, C, 2.5) is None
    # a flat image: samples but no gradient -> no fit, contrast 0
    C1 = conic_from_ellipse([25.0, 20.0], [6.0, 4.0], 0.3)[None]
    c1, ax1, _ = ellipse_from_conic(C1)
    ref = _numpy_pass(gray, C1, c1, ax1, np.ones(1, int))
    assert_same_pass(ref, _native_pass(gray, C1, c1, ax1, np.ones(1, int)))
    assert ref[3][0] == 0 and ref[2][0] == 0 and np.isnan(ref[0]).all()
    # a 3x3 image (no interior beyond one pixel) and the refinement of an empty set
    tiny = np.full((3, 3), 100, np.uint8)
    assert_same_samples(tiny, C1)
    out, ok = refine_ellipses_aligned(gray, Ellipses.empty(), P)
    assert len(out) == 0 and ok.shape == (0,)
    # refine_ellipses_aligned with every conic outside: all rows fail, as with numpy
    ell = Ellipses.from_conics(C, np.zeros(2), np.zeros(2), np.zeros(2, int), np.ones(2, int))
    out, ok = refine_ellipses_aligned(gray, ell, P)
    assert not ok.any() and np.isnan(out.center).all()


@needs_lib
def test_unsupported_image_type_falls_back_to_numpy(native_on):
    """The kernel takes uint8, float32, float64; anything else runs the numpy code."""
    rng = np.random.default_rng(13)
    img, C = _border_scene(rng)
    g16 = np.clip(np.round(img * 100), 0, 65535).astype(np.uint16)
    assert bandfit.band_samples(g16, C, 2.5) is None
    c, ax, _ = ellipse_from_conic(C)
    assert bandfit.refine_pass(g16, C, c, ax, np.ones(len(C)), 2.5, COS_MAX) is None
    ref = S3._band_samples_numpy(g16, C, 2.5, return_index=True)
    out = S3.band_samples(g16, C, 2.5, return_index=True)
    for r, o in zip(ref, out):
        np.testing.assert_array_equal(r, o)


# ----------------------------------------------------------------------------------------------
# the detector with and without the kernel
# ----------------------------------------------------------------------------------------------

def _same_ellipses(En, Ep, center_tol=1e-9, rel=1e-7):
    assert len(En) == len(Ep)
    np.testing.assert_array_equal(np.isfinite(En.center), np.isfinite(Ep.center))
    f = np.isfinite(Ep.center)
    d = np.abs(En.center[f] - Ep.center[f]).max() if f.any() else 0.0
    assert d <= center_tol, d
    np.testing.assert_allclose(En.axes, Ep.axes, rtol=rel, atol=0)
    np.testing.assert_allclose(En.residual, Ep.residual, rtol=rel, atol=1e-12)
    np.testing.assert_allclose(En.contrast, Ep.contrast, rtol=rel, atol=1e-9)
    # (the edge model's n_used: a weight can cross 0.5 differently by rounding)
    assert np.all(np.abs(En.n_edge - Ep.n_edge) <= 1)
    np.testing.assert_array_equal(En.polarity, Ep.polarity)


@needs_lib
def test_refine_ellipses_aligned_same_with_and_without_kernel(rendered, native_on, monkeypatch):
    """Refined centres (dual-conic passes + edge model) with the kernel equal the numpy ones
    to ~1e-12 px; with model_fit off (the dual-conic result itself) likewise; with two passes
    too."""
    for name, img, params in rendered:
        gray, cand = _candidates(img, params)
        for p in (params, EllipseParams(polarity=params.polarity, model_fit=False),
                  EllipseParams(polarity=params.polarity, refine_iterations=2)):
            with monkeypatch.context() as m:
                outn, okn = refine_ellipses_aligned(gray, cand, p)
                _no_band_kernel(m)
                outp, okp = refine_ellipses_aligned(gray, cand, p)
            np.testing.assert_array_equal(okn, okp, err_msg=name)
            assert okn.sum() >= 60, name
            _same_ellipses(outn.subset(okn), outp.subset(okp))


@needs_lib
def test_find_ellipses_same_with_and_without_native(rendered, monkeypatch):
    """The detector's dot stages (``candidates`` to ``edgemodel``) with all kernels against
    RUNECAL_NATIVE=0 (numpy only), and against the numpy dual-conic pass with the edge-model
    kernel; uint8 and float input."""
    for k, (name, img, params) in enumerate(rendered):
        # (float input: as_gray's float32 image)
        for im, all_numpy in [(img, True)] + ([(img / 255.0, k < 2)] if k < 3 else []):
            monkeypatch.delenv("RUNECAL_NATIVE", raising=False)
            En = find_ellipses(im, params)
            assert len(En) >= 60, name
            with monkeypatch.context() as m:
                _no_band_kernel(m)
                _same_ellipses(En, find_ellipses(im, params))
            if all_numpy:
                monkeypatch.setenv("RUNECAL_NATIVE", "0")
                assert not BANDFIT.available()
                _same_ellipses(En, find_ellipses(im, params))


@needs_lib
def test_find_ellipses_without_refinement_same(rendered, monkeypatch):
    """refine=False: the band-gradient contrast of the moment ellipses (native samples)."""
    name, img, params = rendered[0]
    p = EllipseParams(refine=False)
    monkeypatch.delenv("RUNECAL_NATIVE", raising=False)
    En = find_ellipses(img, p)
    monkeypatch.setenv("RUNECAL_NATIVE", "0")
    Ep = find_ellipses(img, p)
    assert len(En) == len(Ep) >= 60
    np.testing.assert_array_equal(En.center, Ep.center)
    np.testing.assert_allclose(En.contrast, Ep.contrast, rtol=1e-13)


@needs_lib
def test_stage1_contour_kernels_are_exact(rendered, native_on, monkeypatch):
    """Stage ``candidates``' contour moments and contour residuals (the same sums in the same
    order): the candidates are bit for bit those of numpy, both threshold levels, both
    polarities."""
    for name, img, params in rendered:
        gray = S1.gray_native(img)
        rng = S2._LocalRange(gray, params)
        for sign in (1, -1):
            a = S2._candidates(gray, params, sign, rng)
            with monkeypatch.context() as m:
                _no_band_kernel(m)
                b = S2._candidates(gray, params, sign, rng)
            assert len(a) == len(b) and a.reason == b.reason, name
            for k in Ellipses._ARRAYS:
                np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=f"{name} {k}")
    # and directly, with degenerate polygons (a point, a line, a 2-cycle, clockwise)
    polys = [np.array([[5, 5]]), np.array([[0, 0], [4, 0]]), np.array([[1, 1], [2, 2], [1, 1]]),
             np.array([[0, 0], [0, 3], [3, 3], [3, 0]]), np.array([[0, 0], [3, 0], [3, 3], [0, 3]]),
             np.array([[10, 10], [12, 9], [15, 11], [14, 16], [11, 15]])]
    lens = np.array([len(q) for q in polys])
    pts = np.concatenate(polys).astype(np.int32)
    ref = np.stack(S2._contour_moments(pts.astype(float), np.repeat(np.arange(len(lens)), lens),
                                      len(lens)), 1)
    np.testing.assert_array_equal(contours.contour_moments(lens, pts), ref)
    cu, cv, M00, M01, M11 = (np.linspace(0.5, 3.0, len(lens)) * f for f in (1, 2, 0.1, 0.01, 0.2))
    M00[0] = np.nan  # non-finite distances count as 1e6
    np.testing.assert_array_equal(
        contours.contour_residual(lens, pts, cu, cv, M00, M01, M11),
        S2._contour_residual_numpy(pts.astype(float), lens, cu, cv, M00, M01, M11))


@needs_lib
@pytest.mark.parametrize("shape, tile", [((1, 1), 1), ((30, 47), 8), ((256, 300), 256), ((700, 1100), 64)])
def test_live_tiles_kernel_is_opencvs_dilated_liveness(shape, tile, native_on):
    """Stage ``candidates``' compiled live tiles: a tile is live when its pixels of the 3 x 3
    dilation (``cv2.dilate``) of ``hi - lo > live_above`` hold one, bit for bit, for sparse
    and dense live pixels, on tile edges and image edges."""
    rng = np.random.default_rng(tile)
    h, w = shape
    ny, nx = -(-h // tile), -(-w // tile)
    edge = np.zeros(shape, bool)  # single live pixels on the first and last rows / columns of tiles
    for k in range(1, max(ny, nx)):
        for e in (k * tile - 1, k * tile):
            edge[min(e, h - 1), rng.integers(0, w)] = edge[rng.integers(0, h), min(e, w - 1)] = True
    for density in (0.0, 1e-4, 3e-3, 0.5, edge):
        lo = rng.integers(0, 100, shape).astype(np.uint8)
        sel = edge if density is edge else rng.random(shape) < density
        hi = lo + np.where(sel, 40, rng.integers(0, 13, shape)).astype(np.uint8)
        for above in (12, 39, 255):
            live = cv2.dilate(cv2.compare(cv2.subtract(hi, lo), np.full_like(hi, above), cv2.CMP_GT),
                              np.ones((3, 3), np.uint8))
            padded = np.zeros((ny * tile, nx * tile), np.uint8)
            padded[:h, :w] = live
            ref = padded.reshape(ny, tile, nx, tile).max(axis=(1, 3)) > 0
            np.testing.assert_array_equal(contours.live_tiles(hi, lo, above, tile), ref)


@needs_lib
@pytest.mark.parametrize("shape, k", [((2, 2), 3), ((32, 32), 31), ((40, 34), 15), ((96, 66), 61),
                                      ((1000, 1502), 31), ((30, 2000), 29), ((64, 98), 1)])
def test_local_range_kernel_is_opencvs_area_downscale_dilate_and_erode(shape, k, native_on):
    """Stage ``candidates``' compiled local range: ``cv2.dilate`` / ``cv2.erode`` over a k x k
    rectangle of the 2x ``INTER_AREA`` downscale (k = 1: the downscale itself), bit for bit
    (windows wider than the image included)."""
    rng = np.random.default_rng(k)
    for gray in (rng.integers(0, 256, shape).astype(np.uint8), (rng.integers(0, 5, shape) * 60).astype(np.uint8)):
        small = cv2.resize(gray, (shape[1] // 2, shape[0] // 2), interpolation=cv2.INTER_AREA)
        rect = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
        hi, lo = contours.local_range(gray, k)
        np.testing.assert_array_equal(hi, cv2.dilate(small, rect))
        np.testing.assert_array_equal(lo, cv2.erode(small, rect))


@needs_lib
@pytest.mark.parametrize("shape", [(32, 32), (34, 66), (94, 130), (1030, 2048)])
def test_threshold_kernel_is_opencvs_upscale_and_compare(shape, native_on):
    """Stage ``candidates``' compiled threshold: in every box, the ink of ``cv2.compare`` with
    the level image upscaled by ``cv2.resize`` (``_level_image``), bit for bit, on images of
    every grey level (any local range, image edges, both polarities, both levels, a range that
    never passes, a mask and a crop origin); untouched outside the boxes."""
    rng = np.random.default_rng(shape[0])
    h, w = shape
    gray = rng.integers(0, 256, shape).astype(np.uint8)
    gray[: h // 2] = np.clip(gray[: h // 2] // 8 + 100, 0, 255)  # low ranges too
    for off in (0.0, 6.0, 127.5):
        params = EllipseParams(threshold_offset=off)
        lr = S2._LocalRange(gray, params)
        assert lr.exact2
        for sign in (1, -1):
            for level in (0.5, 0.25):
                ref = cv2.compare(gray, S2._level_image(lr, params, sign, level),
                                  cv2.CMP_LT if sign > 0 else cv2.CMP_GT)
                boxes = [(0, 0, w, h)] + [tuple(int(x) for x in (u0, v0, min(u0 + du, w), min(v0 + dv, h)))
                                          for u0, v0, du, dv in zip(rng.integers(0, w, 5), rng.integers(0, h, 5),
                                                                    rng.integers(1, 300, 5), rng.integers(1, 300, 5))]
                for box in boxes:
                    out = np.full(shape, 7, np.uint8)
                    assert contours.threshold(lr.hi, lr.lo, S2._level_step(level), S2._live_above(off), sign,
                                              gray, [box], out) is out
                    u0, v0, u1, v1 = box
                    np.testing.assert_array_equal(out[v0:v1, u0:u1], ref[v0:v1, u0:u1])
                    out[v0:v1, u0:u1] = 7
                    assert (out == 7).all()
                # a crop of the image as the output, with a mask (split pass form)
                u0, v0, u1, v1 = w // 4, h // 3, w, h
                mask = (rng.random((v1 - v0, u1 - u0 + 3)) < 0.5).astype(np.uint8)[:, 1:-2] * 255
                crop = np.zeros((v1 - v0, u1 - u0), np.uint8)
                contours.threshold(lr.hi, lr.lo, S2._level_step(level), S2._live_above(off), sign, gray,
                                   [(u0, v0, u1, v1)], crop, (u0, v0), mask)
                np.testing.assert_array_equal(crop, ref[v0:v1, u0:u1] & mask)


# ----------------------------------------------------------------------------------------------
# implementation details
# ----------------------------------------------------------------------------------------------

@needs_lib
def test_compiled_copies_agree(rendered, native_on, monkeypatch):
    """The baseline copy and the AVX2/FMA one (if the CPU has it) both match numpy; they may
    differ from each other in the last bits (the FMA copy sums the Gram matrix with fused
    multiply-adds, as numpy's BLAS does there), the band samples not at all."""
    name, img, params = rendered[2]
    gray, cand = _candidates(img, params)
    args = (gray, cand.conic, cand.center, cand.axes, cand.polarity, params)
    ref = _numpy_pass(*args)
    outs = {}
    for mode in (0, 1):
        monkeypatch.setattr(bandfit, "_ISA", mode)
        outs[mode] = _native_pass(*args)
        assert_same_pass(ref, outs[mode])
        smp = assert_same_samples(gray, cand.conic)
        assert smp is not None
    np.testing.assert_array_equal(outs[0][3], outs[1][3])  # n_edge
    np.testing.assert_array_equal(outs[0][2], outs[1][2])  # contrast
    assert BANDFIT.isa(1) == "baseline" and BANDFIT.isa(0) in ("baseline", "avx2-fma")


@needs_lib
def test_kernel_is_thread_safe(rendered, native_on):
    """Concurrent calls (ctypes releases the GIL; the C code has no shared state, the sample
    buffers are per thread) give the serial results."""
    jobs = []
    for name, img, params in rendered[:4]:
        gray, cand = _candidates(img, params)
        jobs.append((gray, cand, params))
    serial = [refine_ellipses_aligned(g, c, p)[0] for g, c, p in jobs]
    with ThreadPoolExecutor(4) as ex:
        par = list(ex.map(lambda j: refine_ellipses_aligned(*j)[0], jobs * 3))
    for i, out in enumerate(par):
        np.testing.assert_array_equal(out.conic, serial[i % len(jobs)].conic)


@needs_lib
def test_sample_buffers_are_not_reused_while_referenced(native_on):
    """The enumerator's sample arrays share one per-thread buffer, reused only once no earlier
    result references it."""
    rng = np.random.default_rng(14)
    img, C = _border_scene(rng)
    gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    a = S3.band_samples(gray, C, 2.5, return_index=True)
    keep = [x.copy() for x in a if x is not None]
    b = S3.band_samples(gray, C[::-1].copy(), 2.5, return_index=True)
    c = S3.band_samples(gray, C[:3], 1.0, return_index=True)
    for x, y in zip([x for x in a if x is not None], keep):
        np.testing.assert_array_equal(x, y)
    assert b[1].base is not a[1].base and c[1].base is not b[1].base
    base = id(c[1].base)
    del a, b, c
    d = S3.band_samples(gray, C, 2.5)
    assert id(d[1].base) == base  # free again: reused


def test_stale_build_falls_back_to_numpy(monkeypatch):
    """A library of another ABI version is not used; the numpy code runs unchanged."""
    rng = np.random.default_rng(15)
    img, C = _border_scene(rng)
    gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    monkeypatch.delenv("RUNECAL_NATIVE", raising=False)
    stale = Library(BANDFIT.module, BANDFIT.abi + 1000, BANDFIT.isa_names)
    monkeypatch.setattr(bandfit, "BANDFIT", stale)
    assert not stale.built() and not stale.available()
    assert bandfit.refine_pass(gray, C, *ellipse_from_conic(C)[:2], np.ones(len(C)), 2.5,
                               COS_MAX) is None
    if os.path.isfile(str(stale.library_path())):
        assert "ABI" in stale.load_error()
    ref = S3._band_samples_numpy(gray, C, 2.5, return_index=True)
    for r, o in zip(ref, S3.band_samples(gray, C, 2.5, return_index=True)):
        np.testing.assert_array_equal(r, o)


def test_runecal_native_0_disables(monkeypatch):
    monkeypatch.setenv("RUNECAL_NATIVE", "0")
    assert not BANDFIT.available()
    rng = np.random.default_rng(16)
    img, C = _border_scene(rng)
    gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    assert bandfit.band_samples(gray, C, 2.5) is None
    assert bandfit.ellipses(C) is None


def test_ellipses_of_conics_match_numpy(native_on):
    """_ellipse_of (Ellipses.from_conics' derivation, by the kernel) against numpy: conics,
    centres and axes bit for bit, angles to the last bit (arctan2 implementations)."""
    if not BANDFIT.built():
        pytest.skip(f"native band kernel not built: {BANDFIT.load_error()}")
    rng = np.random.default_rng(17)
    n = 2000
    C = conic_from_ellipse(rng.uniform(0, 1000, (n, 2)),
                           np.stack([rng.uniform(1, 50, n), rng.uniform(1, 50, n)], 1),
                           rng.uniform(-3, 3, n)) * rng.uniform(-5, 5, (n, 1, 1))
    C[:50] = rng.normal(size=(50, 3, 3))
    C[50] = np.nan
    C[51] = 0.0
    Cn, c, ax, an = S3.ellipse_of(C)
    Cr = normalize_conic(C)
    cr, axr, anr = ellipse_from_conic(Cr)
    np.testing.assert_array_equal(Cn, Cr)
    np.testing.assert_array_equal(c, cr)
    np.testing.assert_array_equal(ax, axr)
    np.testing.assert_allclose(an, anr, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(np.isnan(an), np.isnan(anr))
