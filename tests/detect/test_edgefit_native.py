"""The compiled edge-model kernel (runecal/_native/_edgefit.c) against the numpy reference.

``fit_edge_model`` runs the C kernel when it is built (``runecal._native.edgefit``) and the numpy
implementation ``_fit_edge_model_numpy`` otherwise. Both implement the same algorithm with the
same order of operations; they differ only by rounding (sequential vs pairwise/BLAS sums, LU
implementation, exp/ndtr to 1-2 ulp), so on real samples centres agree to ~1e-12 px. The
tolerances here (1e-9 px, 1e-7 relative) leave room for other machines' BLAS and libm while
any difference of algorithm (a missed neighbour term, a wrong Huber scale, one iteration
more or less) is orders of magnitude larger.

The samples are those of the detector itself: ``find_ellipses`` on rendered RUNE-Tag images
(dark and light dots, a single tag and a board) with ``fit_edge_model`` recorded.
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy.special import ndtr

import runecal.detect.s04_edgemodel as S4
from runecal.camera import builtin_camera
from runecal._native import edgefit
from runecal._native.loader import EDGEFIT
from runecal.detect.conics import conic_from_ellipse, ellipse_from_conic
from runecal.detect.dots import EllipseParams
from runecal.detect.ellipses import find_ellipses
from runecal.detect.s04_edgemodel import _edge_distance
from runecal.render import Look, look_at_pose, render_view
from runecal.targets.layout import rune_board, rune_tag


needs_lib = pytest.mark.skipif(not EDGEFIT.built(),
                               reason=f"native edge-model kernel not built: {EDGEFIT.load_error()}")


@pytest.fixture
def native_on(monkeypatch):
    """The compiled kernel enabled whatever RUNECAL_NATIVE says (these tests are about it)."""
    monkeypatch.delenv("RUNECAL_NATIVE", raising=False)
    assert EDGEFIT.available()


def _pose(target, distance, tilt_deg, axis_deg, roll_deg):
    """rt_cam_board looking at the first tag's centre (as scripts/bench_detect.py pose())."""
    return look_at_pose((0.0, 0.0, distance), target.tags[0].center,
                        np.radians(tilt_deg), np.radians(axis_deg), np.radians(roll_deg))


def _recorded_calls(monkeypatch, img, params=EllipseParams()):
    """The (args, kwargs) of every fit_edge_model call of find_ellipses(img)."""
    calls = []
    ref = S4.fit_edge_model

    def rec(*a, **k):
        calls.append((a, k))
        return ref(*a, **k)

    with monkeypatch.context() as m:
        m.setattr(S4, "fit_edge_model", rec)
        find_ellipses(img, params)
    assert calls, "find_ellipses did not run the edge model"
    return calls


@pytest.fixture(scope="module")
def detector_samples():
    """Edge-model inputs of the detector on rendered images: (name, args, kwargs)."""
    cam = builtin_camera("small")
    tag = rune_tag("rune129", radius=50.0)
    board = rune_board("rune129", sheet="A3", grid=(5, 2))
    rng = np.random.default_rng(20240607)
    mp = pytest.MonkeyPatch()
    out = []
    try:
        scenes = [("tag 420 mm 10 deg", tag, (420.0, 10.0, 30.0, 15.0), Look(), False),
                  ("tag 520 mm 60 deg", tag, (520.0, 60.0, 100.0, 200.0), Look(), False),
                  ("tag 380 mm 35 deg, blur 1.2, gradient", tag, (380.0, 35.0, 250.0, 80.0),
                   Look(blur_sigma_px=1.2, gradient=0.2, noise_sigma=3.0), False),
                  ("tag light dots", tag, (450.0, 40.0, 60.0, 300.0), Look(), True),
                  ("board 700 mm 30 deg", board, (700.0, 30.0, 20.0, 5.0), Look(), False)]
        for name, target, (dist, tilt, axis, roll), look, light in scenes:
            img, _ = render_view(target, cam, _pose(target, dist, tilt, axis, roll), look, rng)
            params = EllipseParams()
            if light:
                img = (255 - img.astype(np.int16)).astype(np.uint8)
                params = EllipseParams(polarity="light")
            for a, k in _recorded_calls(mp, img, params):
                out.append((name, a, k))
    finally:
        mp.undo()
    return out


def assert_same(ref, out, center_tol=1e-9, rel=1e-7):
    """Native ``out`` equals numpy ``ref`` (fit_edge_model's 5 outputs) to rounding."""
    assert len(ref) == len(out) == 5
    for r, o in zip(ref, out):
        assert r.shape == o.shape and r.dtype == o.dtype
    Cr, Co = ref[0], out[0]
    bad_r = ~np.all(np.isfinite(Cr), axis=(1, 2))
    bad_o = ~np.all(np.isfinite(Co), axis=(1, 2))
    np.testing.assert_array_equal(bad_r, bad_o, err_msg="failed fits differ")
    good = ~bad_r
    cr, ar, _ = ellipse_from_conic(Cr)
    co, ao, _ = ellipse_from_conic(Co)
    np.testing.assert_array_equal(np.isfinite(cr[good]), np.isfinite(co[good]))
    # fits that collapsed below any dot the detector keeps (EllipseParams.min_axis_px) are
    # ill-conditioned: a 1e-12 change of the input moves them by more than 1e-7 relative, and the
    # two implementations sum in different orders (the compiled copy with FMA where the CPU has
    # it); only their success is compared
    with np.errstate(invalid="ignore"):
        real = good & np.isfinite(cr[:, 0]) & (ar[:, 1] >= EllipseParams().min_axis_px)
    assert real.sum() >= 0.5 * good.sum(), (real.sum(), good.sum())  # most fits are compared
    np.testing.assert_allclose(Co[real], Cr[real], rtol=0, atol=rel)
    assert np.all(np.abs(co[real] - cr[real]) <= center_tol), np.max(np.abs(co[real] - cr[real]))
    np.testing.assert_allclose(ao[real], ar[real], rtol=rel, atol=0)
    for name, r, o in (("contrast", ref[1], out[1]), ("sigma", ref[2], out[2]),
                       ("residual", ref[3], out[3])):
        np.testing.assert_array_equal(np.isnan(r[real]), np.isnan(o[real]), err_msg=f"NaN {name}")
        np.testing.assert_allclose(o[real], r[real], rtol=rel, atol=1e-12, err_msg=name)
    # a sample's weight can only cross 0.5 differently by rounding
    assert np.all(np.abs(out[4] - ref[4]) <= 1), np.max(np.abs(out[4] - ref[4]))


def _kernel_fit(*a, **k):
    """The compiled kernel on fit_edge_model's arguments (None where it declines)."""
    return edgefit.fit_edge_model(*a, robust_from=S4.ROBUST_FROM, freeze_from=S4.FREEZE_FROM, **k)


def _native_fit(*a, **k):
    out = _kernel_fit(*a, **k)
    assert out is not None, "the native kernel declined the input"
    return out


# ----------------------------------------------------------------------------------------------
# realistic inputs
# ----------------------------------------------------------------------------------------------

@needs_lib
def test_native_matches_numpy_on_detector_samples(detector_samples, native_on):
    names = set()
    for name, a, k in detector_samples:
        assert_same(S4._fit_edge_model_numpy(*a, **k), _native_fit(*a, **k))
        names.add(name)
    assert len(names) == 5


@needs_lib
def test_native_matches_numpy_variants_of_the_detector_samples(detector_samples, native_on):
    """The same samples without the neighbour model, with iterations 0 / 1 / 8, tol_px 0 and
    a different start sigma (every branch of the iteration control)."""
    name, a, k = detector_samples[0]
    variants = [dict(pixel=None), dict(iterations=0), dict(iterations=1), dict(tol_px=0.0),
                dict(iterations=8, tol_px=0.0), dict(iterations=0, pixel=None),
                dict(sigma0=1.5), dict(tol_px=1.0)]
    for v in variants:
        kw = dict(k)
        kw.update(v)
        assert_same(S4._fit_edge_model_numpy(*a, **kw), _native_fit(*a, **kw))


@needs_lib
def test_fit_edge_model_dispatches_to_native(detector_samples, native_on, monkeypatch):
    """fit_edge_model returns the native result when available, the numpy one with
    RUNECAL_NATIVE=0."""
    name, a, k = detector_samples[1]
    nat = _native_fit(*a, **k)
    got = S4.fit_edge_model(*a, **k)
    for x, y in zip(nat, got):
        np.testing.assert_array_equal(x, y)
    monkeypatch.setenv("RUNECAL_NATIVE", "0")
    assert not EDGEFIT.available()
    assert _kernel_fit(*a, **k) is None
    ref = S4._fit_edge_model_numpy(*a, **k)
    got = S4.fit_edge_model(*a, **k)
    for x, y in zip(ref, got):
        np.testing.assert_array_equal(x, y)


@needs_lib
def test_find_ellipses_same_with_and_without_native(monkeypatch):
    """The detector's sub-pixel output (``dualconic``, ``edgemodel``) with the kernel equals the
    numpy one to rounding."""
    cam = builtin_camera("small")
    tag = rune_tag("rune129", radius=50.0)
    img, _ = render_view(tag, cam, _pose(tag, 480.0, 45.0, 70.0, 10.0), Look(),
                         np.random.default_rng(5))
    monkeypatch.delenv("RUNECAL_NATIVE", raising=False)
    En = find_ellipses(img)
    monkeypatch.setenv("RUNECAL_NATIVE", "0")
    Ep = find_ellipses(img)
    assert len(En) == len(Ep) >= 60
    assert np.abs(En.center - Ep.center).max() < 1e-9
    np.testing.assert_allclose(En.residual, Ep.residual, rtol=1e-7)
    np.testing.assert_allclose(En.contrast, Ep.contrast, rtol=1e-7)
    np.testing.assert_array_equal(En.n_edge, Ep.n_edge)


@needs_lib
@pytest.mark.skipif(not EDGEFIT.built() or EDGEFIT.isa(0) == "baseline",
                    reason="the CPU has neither AVX2 nor AVX-512: only the baseline copy runs")
def test_compiled_copies_are_bit_identical(detector_samples, native_on, monkeypatch):
    """The baseline, AVX2 and AVX-512 copies do the same IEEE operations in the same order."""
    modes = (0, 1, 2)  # the best copy, the baseline one, at most AVX2
    assert len({EDGEFIT.isa(m) for m in modes}) >= 2
    for name, a, k in detector_samples[:6]:
        outs = {}
        for m in modes:
            monkeypatch.setattr(edgefit, "_ISA", m)
            outs[EDGEFIT.isa(m)] = _native_fit(*a, **k)
        ref = outs["baseline"]
        for isa, o in outs.items():
            for x, y in zip(ref, o):
                np.testing.assert_array_equal(x, y, err_msg=isa)


@needs_lib
def test_native_is_thread_safe(detector_samples, native_on):
    """Concurrent calls (the kernel runs without the GIL, one workspace per thread) give the
    serial results."""
    jobs = [(a, k) for _, a, k in detector_samples[:8]]
    serial = [_native_fit(*a, **k) for a, k in jobs]
    with ThreadPoolExecutor(4) as ex:
        par = list(ex.map(lambda j: _native_fit(*j[0], **j[1]), jobs * 3))
    for i, p in enumerate(par):
        for x, y in zip(serial[i % len(jobs)], p):
            np.testing.assert_array_equal(x, y)


# ----------------------------------------------------------------------------------------------
# edge cases (synthetic samples of the model itself)
# ----------------------------------------------------------------------------------------------

def _model_dots(n, rng, light=False, crowd=False, half=12):
    """Samples (band |d| < 2.5) of n blurred ellipses: group, xy, value, pixel, truth."""
    if crowd:  # a row of dots whose bands overlap: shared pixels, neighbour model active
        c = np.stack([30.0 + 11.0 * np.arange(n) + rng.uniform(-0.3, 0.3, n),
                      40.0 + rng.uniform(-0.3, 0.3, n)], 1)
        ax = np.stack([rng.uniform(3.5, 4.5, n), rng.uniform(2.5, 3.5, n)], 1)
    else:
        c = np.stack([30.0 + 30.0 * np.arange(n), rng.uniform(30, 50, n)], 1)
        ax = np.stack([rng.uniform(4, 9, n), rng.uniform(2, 4, n)], 1)
    an = rng.uniform(-1.5, 1.5, n)
    W = 2000
    groups, xy, val, pix = [], [], [], []
    for i in range(n):
        uu, vv = np.meshgrid(np.arange(int(c[i, 0]) - half, int(c[i, 0]) + half + 1),
                             np.arange(int(c[i, 1]) - half, int(c[i, 1]) + half + 1))
        q = np.stack([uu.ravel(), vv.ravel()], 1).astype(float)
        cs, sn = np.cos(an[i]), np.sin(an[i])
        Rot = np.array([[cs, -sn], [sn, cs]])
        M = Rot @ np.diag(1 / ax[i] ** 2) @ Rot.T
        x, y = q[:, 0] - c[i, 0], q[:, 1] - c[i, 1]
        d = _edge_distance(x, y, M[0, 0], M[0, 1], M[1, 1])
        keep = np.abs(d) < 2.5
        step = 150 * ndtr(-d / 0.7)
        v = 200 + 0.5 * x - 0.3 * y - step if not light else 40 + 0.2 * x + step
        v = v + rng.normal(0, 1.0, len(v))
        groups.append(np.full(keep.sum(), i))
        xy.append(q[keep])
        val.append(v[keep])
        pix.append((q[keep, 1] * W + q[keep, 0]).astype(np.int64))
    return (np.concatenate(groups), np.concatenate(xy), np.concatenate(val),
            np.concatenate(pix), c, ax, an)


def _start(c, ax, an, rng):
    n = len(c)
    return c + rng.uniform(-0.3, 0.3, (n, 2)), ax + rng.uniform(-0.3, 0.3, (n, 2)), \
        an + rng.uniform(-0.05, 0.05, n)


def _both(*a, **k):
    ref = S4._fit_edge_model_numpy(*a, **k)
    out = _native_fit(*a, **k)
    assert_same(ref, out)
    return ref, out


@needs_lib
@pytest.mark.parametrize("light", [False, True])
@pytest.mark.parametrize("crowd", [False, True])
def test_edge_cases_model_samples(native_on, light, crowd):
    rng = np.random.default_rng(7 + light + 2 * crowd)
    grp, xy, val, pix, c, ax, an = _model_dots(6, rng, light=light, crowd=crowd)
    cs, axs, ans = _start(c, ax, an, rng)
    pol = -np.ones(6, int) if light else np.ones(6, int)
    for kw in (dict(pixel=pix, iterations=4), dict(pixel=None, iterations=4),
               dict(pixel=pix, iterations=0), dict(pixel=pix, iterations=6, tol_px=0.0)):
        ref, out = _both(grp, xy, val, 6, cs, axs, ans, pol, **kw)
        if kw["iterations"] >= 4:  # and the fit is right
            cf = ellipse_from_conic(out[0])[0]
            assert np.abs(cf - c).max() < 0.05
            assert np.all(np.sign(out[1]) == 1)  # contrast A * polarity > 0


@needs_lib
def test_edge_case_single_dot_and_empty(native_on):
    rng = np.random.default_rng(3)
    grp, xy, val, pix, c, ax, an = _model_dots(1, rng)
    cs, axs, ans = _start(c, ax, an, rng)
    _both(grp, xy, val, 1, cs, axs, ans, np.ones(1, int), pixel=pix, iterations=4)
    # no dots, no samples
    z2 = np.zeros((0, 2))
    _both(np.zeros(0, int), z2, np.zeros(0), 0, z2, z2, np.zeros(0), np.zeros(0, int),
          pixel=np.zeros(0, np.int64), iterations=4)


@needs_lib
def test_edge_case_dots_with_too_few_samples(native_on):
    """ok = counts >= 3 * _NP: dots below 30 samples (and one with none) come back NaN."""
    rng = np.random.default_rng(4)
    grp, xy, val, pix, c, ax, an = _model_dots(4, rng, crowd=True)
    keep = np.ones(len(grp), bool)
    keep[np.flatnonzero(grp == 1)[25:]] = False  # dot 1: 25 samples
    keep[grp == 2] = False  # dot 2: none
    grp, xy, val, pix = grp[keep], xy[keep], val[keep], pix[keep]
    cs, axs, ans = _start(c, ax, an, rng)
    ref, out = _both(grp, xy, val, 4, cs, axs, ans, np.ones(4, int), pixel=pix, iterations=4)
    bad = ~np.all(np.isfinite(out[0]), axis=(1, 2))
    np.testing.assert_array_equal(bad, [False, True, True, False])
    assert out[4][2] == 0


@needs_lib
def test_edge_case_failing_dots(native_on):
    """A flat patch (no edge: zero centre derivatives, ~okh) and a dot with a NaN value (NaN
    paper level, non-finite normal equations) fail in both implementations."""
    rng = np.random.default_rng(5)
    grp, xy, val, pix, c, ax, an = _model_dots(5, rng, crowd=True)
    val = val.copy()
    val[grp == 1] = 120.0
    val[np.flatnonzero(grp == 3)[10]] = np.nan
    cs, axs, ans = _start(c, ax, an, rng)
    ref, out = _both(grp, xy, val, 5, cs, axs, ans, np.ones(5, int), iterations=4)
    bad = ~np.all(np.isfinite(out[0]), axis=(1, 2))
    np.testing.assert_array_equal(bad, [False, True, False, True, False])
    # with the neighbour model the NaN dot's (NaN) ink also reaches the neighbours sharing
    # pixels with it (here 4, not 2); the flat dot's (zero) ink harms nobody
    ref, out = _both(grp, xy, val, 5, cs, axs, ans, np.ones(5, int), iterations=4, pixel=pix)
    bad = ~np.all(np.isfinite(out[0]), axis=(1, 2))
    np.testing.assert_array_equal(bad, [False, True, False, True, True])


@needs_lib
def test_edge_case_nested_rings(native_on):
    """Concentric edges (a ring marker) share pixels but are fitted without the neighbour
    model (_nested)."""
    rng = np.random.default_rng(6)
    c0, c2 = np.array([50.3, 40.7]), np.array([88.4, 86.2])
    uu, vv = np.meshgrid(np.arange(30, 100), np.arange(20, 100))
    q = np.stack([uu.ravel(), vv.ravel()], 1).astype(float)
    r = np.linalg.norm(q - c0, axis=1)
    r2 = np.linalg.norm(q - c2, axis=1)
    img = (200 - 150 * ndtr(-(r - 12) / 0.7) + 150 * ndtr(-(r - 6) / 0.7)
           - 150 * ndtr(-(r2 - 5) / 0.7) + rng.normal(0, 1, len(r)))
    groups, xy, val, pix = [], [], [], []
    for i, (rr, R) in enumerate(((r, 12.0), (r, 6.0), (r2, 5.0))):
        keep = np.abs(rr - R) < 2.5
        groups.append(np.full(keep.sum(), i))
        xy.append(q[keep])
        val.append(img[keep])
        pix.append((q[keep, 1] * 1000 + q[keep, 0]).astype(np.int64))
    grp, xy, val, pix = map(np.concatenate, (groups, xy, val, pix))
    cen = np.array([c0 + 0.2, c0 - 0.1, c2 + 0.2])
    axs = np.array([[12.2, 11.9], [6.1, 5.9], [5.0, 5.0]])
    pol = np.array([1, -1, 1])
    assert S4._nested(cen, axs, pol).tolist() == [True, True, False]
    ref, out = _both(grp, xy, val, 3, cen, axs, np.zeros(3), pol, pixel=pix, iterations=4)
    cf = ellipse_from_conic(out[0])[0]
    assert np.abs(cf - [c0, c0, c2]).max() < 0.02


@needs_lib
def test_unsorted_group_falls_back_to_numpy(native_on):
    rng = np.random.default_rng(8)
    grp, xy, val, pix, c, ax, an = _model_dots(3, rng)
    cs, axs, ans = _start(c, ax, an, rng)
    order = rng.permutation(len(grp))
    args = (grp[order], xy[order], val[order], 3, cs, axs, ans, np.ones(3, int))
    assert _kernel_fit(*args, pixel=pix[order]) is None
    ref = S4._fit_edge_model_numpy(*args, pixel=pix[order])
    got = S4.fit_edge_model(*args, pixel=pix[order])
    for x, y in zip(ref, got):
        np.testing.assert_array_equal(x, y)


@needs_lib
def test_exact_model_is_recovered_by_native(native_on):
    """As test_ellipses.test_fit_edge_model_recovers_an_exact_model, through the kernel."""
    rng = np.random.default_rng(3)
    n = 5
    c = rng.uniform(20, 80, (n, 2))
    ax = np.stack([rng.uniform(4, 9, n), rng.uniform(2, 4, n)], 1)
    an = rng.uniform(-1.5, 1.5, n)
    groups, xy, val = [], [], []
    for i in range(n):
        C = conic_from_ellipse(c[i], ax[i], an[i])
        uu, vv = np.meshgrid(np.arange(int(c[i, 0]) - 12, int(c[i, 0]) + 13),
                             np.arange(int(c[i, 1]) - 12, int(c[i, 1]) + 13))
        q = np.stack([uu.ravel(), vv.ravel()], 1).astype(float)
        cc, axx, aa = ellipse_from_conic(C)
        cs, sn = np.cos(aa), np.sin(aa)
        Rot = np.array([[cs, -sn], [sn, cs]])
        M = Rot @ np.diag(1 / axx ** 2) @ Rot.T
        x, y = q[:, 0] - cc[0], q[:, 1] - cc[1]
        d = _edge_distance(x, y, M[0, 0], M[0, 1], M[1, 1])
        keep = np.abs(d) < 2.5
        groups.append(np.full(keep.sum(), i))
        xy.append(q[keep])
        val.append((200 + 0.5 * x - 0.3 * y - 150 * ndtr(-d / 0.7))[keep])
    args = (np.concatenate(groups), np.concatenate(xy), np.concatenate(val), n, c + 0.3, ax + 0.3,
            an + 0.05, np.ones(n, int))
    ref, out = _both(*args, iterations=8, tol_px=0.0)
    assert np.abs(ellipse_from_conic(out[0])[0] - c).max() < 1e-6


# ----------------------------------------------------------------------------------------------
# availability
# ----------------------------------------------------------------------------------------------

def test_runecal_native_0_disables(monkeypatch):
    monkeypatch.setenv("RUNECAL_NATIVE", "0")
    assert not EDGEFIT.available()
    assert edgefit.isa() is None
