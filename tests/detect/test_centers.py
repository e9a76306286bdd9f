"""Tests of stage ``centers`` (runecal.detect.s11_centers): bias-corrected projected dot centres,
and of the loop's conic re-localisation (runecal.loop.conic) built on it.

Ground truth is the projection (distortion included) of each rendered circle's 3-D centre.
Rendering as in test_ellipses (6x6 area samples, blur 0.6 px, noise 2 grey levels): the noise
alone moves a centre by ~0.003 px, so an RMS tolerance of 0.02 px is ~2x the measured error
(0.008-0.014 px) while the uncorrected ellipse centres at 45-60 deg tilt are off by 0.03-0.05 px
and fail it.
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from runecal.camera import Camera, R_from_r, builtin_camera
from runecal.detect.s11_centers import circle_center_image, correct_centers, undistort_conics
from runecal.detect.conics import conic_from_ellipse, ellipse_from_conic, project_circle_conic
from runecal.detect.dots import Ellipses
from runecal.detect.ellipses import find_ellipses
from runecal.loop.conic import relocalize
from runecal.testing.images import render_dots

PINHOLE = Camera(K=np.array([[1100.0, 0, 319.5], [0, 1100.0, 239.5], [0, 0, 1]]),
                 dist=np.zeros(5), size=(640, 480))


def grid(nx=7, ny=5, step=12.0, z=0.0):
    xs, ys = np.meshgrid((np.arange(nx) - (nx - 1) / 2) * step, (np.arange(ny) - (ny - 1) / 2) * step)
    return np.stack([xs.ravel(), ys.ravel(), 0 * xs.ravel() + z], -1)


def rms(e):
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=-1))))


def detect_matched(img, truth):
    E = find_ellipses(img)
    d, j = cKDTree(E.center).query(truth)
    assert np.all(d < 3)
    return E.subset(j)


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0, 45.0, 60.0])
def test_correct_centers_pinhole(tilt_deg):
    rng = np.random.default_rng(20 + int(tilt_deg))
    rt = np.array([np.radians(tilt_deg), 0.15, 0.05, 5.0, -3.0, 400.0])
    C = grid()
    img = render_dots(PINHOLE, rt, C, 3.5, rng)
    truth = PINHOLE.project_board(rt, C)
    E = detect_matched(img, truth)
    xy = correct_centers(E, PINHOLE, rt)
    assert rms(xy - truth) < 0.02
    if tilt_deg >= 45:
        assert rms(E.center - truth) > 0.02  # the bias is real and removed
    # the pose may be given as R or Rt too
    R = R_from_r(rt[:3])
    assert np.allclose(correct_centers(E, PINHOLE, R), xy)
    assert np.allclose(correct_centers(E, PINHOLE, np.vstack([R, rt[3:]])), xy)


@pytest.mark.parametrize("cam_name", ["mild", "strong"])
def test_correct_centers_with_distortion(cam_name):
    cam = builtin_camera(cam_name)
    rng = np.random.default_rng(30)
    # board off-centre, where distortion is strong, tilted 45 deg
    rt = np.array([np.radians(45.0), np.radians(-20.0), 0.0, -120.0, -80.0, 420.0])
    C = grid(7, 5, 14.0)
    img = render_dots(cam, rt, C, 4.0, rng)
    truth = cam.project_board(rt, C)
    E = detect_matched(img, truth)
    xy = correct_centers(E, cam, rt)
    assert rms(xy - truth) < 0.025


def test_undistort_conics_matches_exact_undistorted_conic():
    cam = builtin_camera("strong")
    rt = np.array([0.5, -0.3, 0.1, -150.0, -100.0, 400.0])
    C = grid(5, 3, 20.0)
    # distorted image of each circle: sample the rim, project with distortion, fit an ellipse
    th = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    from runecal.detect.conics import fit_conic_points
    rims = C[:, None, :] + 4.0 * np.stack([np.cos(th), np.sin(th), 0 * th], -1)[None]
    q_d = cam.project_board(rt, rims.reshape(-1, 3)).reshape(len(C), -1, 2)
    Cu = undistort_conics(fit_conic_points(q_d), cam)
    exact = project_circle_conic(cam.K, rt, C, 4.0)
    c1, a1, _ = ellipse_from_conic(Cu)
    c2, a2, _ = ellipse_from_conic(exact)
    assert np.abs(c1 - c2).max() < 5e-3 and np.abs(a1 - a2).max() < 5e-3
    # no distortion: identity
    C0 = conic_from_ellipse([[10.0, 10.0]], [[3.0, 2.0]], [0.2])
    assert np.allclose(undistort_conics(C0, PINHOLE), C0)


@pytest.mark.parametrize("cam_name", ["pinhole", "strong"])
def test_relocalize(cam_name):
    cam = PINHOLE if cam_name == "pinhole" else builtin_camera("strong")
    rng = np.random.default_rng(40)
    rt = np.array([np.radians(50.0), np.radians(15.0), 0.0, -60.0, -40.0, 420.0])
    if cam_name == "pinhole":
        rt[3:5] = 0.0
    C = grid(7, 5, 14.0)
    img = render_dots(cam, rt, C, 4.0, rng)
    truth = cam.project_board(rt, C)
    approx = truth + rng.normal(0, 1.0, truth.shape)  # a rough current model
    xy, xy_e, res, ok = relocalize(img, cam, approx, 8.0, rt)
    assert ok.all()
    assert rms(xy - truth) < 0.02
    assert rms(xy_e - truth) > rms(xy - truth)
    assert np.all(res < 0.2)
    # predictions far from any dot are not matched; others unaffected
    approx2 = approx.copy()
    approx2[:3] += 40.0
    xy2, _, _, ok2 = relocalize(img, cam, approx2, 8.0, rt)
    assert not ok2[:3].any() and ok2[3:].all() and np.all(np.isnan(xy2[:3]))
    assert np.allclose(xy2[3:], xy[3:], atol=1e-9)


def test_relocalize_and_correct_misuse_and_empty():
    img = np.full((100, 100), 200, np.uint8)
    xy, xy_e, res, ok = relocalize(img, PINHOLE, np.array([[50.0, 50.0]]), 5.0, np.zeros(6))
    assert not ok.any() and np.isnan(xy).all()
    with pytest.raises(TypeError):
        relocalize(img, "camera", np.zeros((1, 2)), 5.0, np.zeros(6))
    with pytest.raises(ValueError):
        relocalize(img, PINHOLE, np.zeros((3, 2)), np.ones(2), np.zeros(6))
    with pytest.raises(ValueError):
        correct_centers(Ellipses.empty(), PINHOLE, np.zeros(5))
    with pytest.raises(TypeError):
        correct_centers("ellipses", PINHOLE, np.zeros(6))
    assert correct_centers(Ellipses.empty(), PINHOLE, np.zeros(6)).shape == (0, 2)
    # a plane through the optical centre has its vanishing line through the conic's pole ...
    q = circle_center_image(conic_from_ellipse([0.0, 0.0], [3.0, 2.0], 0.0), np.eye(3), [0, 0, 1])
    assert np.allclose(q, 0) and q.shape == (2,)
    # ... and an invalid conic gives NaN, not an exception
    assert np.isnan(circle_center_image(np.full((3, 3), np.nan), np.eye(3), [0, 0, 1])).all()


def test_compiled_correct_centers_matches_numpy(monkeypatch):
    # the compiled chain (sample, exact undistortion from a guess, conic fit, pole, lens) gives
    # the numpy chain's centres to rounding, including NaN for an invalid conic
    from runecal.detect import s11_centers as CE

    fn = CE._centres_lib()
    if fn is None:
        pytest.skip("runecal._native._centers is not built")
    rng = np.random.default_rng(31)
    for name in ("mild", "strong"):
        cam = builtin_camera(name)
        w, h = cam.size
        n = 400
        c = np.column_stack([rng.uniform(20, w - 20, n), rng.uniform(20, h - 20, n)])
        ax = np.column_stack([rng.uniform(3, 12, n), rng.uniform(1.5, 3, n)])
        ax[:, 0] = np.maximum(ax[:, 0], ax[:, 1])
        conic = conic_from_ellipse(c, ax, rng.uniform(-1.5, 1.5, n))
        conic[7] = np.nan
        E = Ellipses.from_conics(conic, np.zeros(n), np.ones(n), np.full(n, 20), np.ones(n, int))
        conic = E.conic
        R = R_from_r(np.array([0.6, -0.4, 0.2]))
        got, Cu = CE._correct_centers_native(fn, conic, cam, R[:, 2], with_conics=True)
        Cu_ref = undistort_conics(conic, cam)
        ref = CE.project_undistorted(cam, circle_center_image(Cu_ref, cam.K, R[:, 2]))
        assert np.array_equal(np.isnan(got), np.isnan(ref)) and np.isnan(got[7]).all()
        fin = np.isfinite(ref[:, 0])
        assert np.abs(got[fin] - ref[fin]).max() < 1e-9  # measured ~4e-11 px
        assert np.abs(Cu[fin] - Cu_ref[fin]).max() < 1e-12
        # correct_centers takes the compiled path; RUNECAL_NATIVE=0 the numpy one
        a = correct_centers(E, cam, R)
        monkeypatch.setenv("RUNECAL_NATIVE", "0")
        b = correct_centers(E, cam, R)
        monkeypatch.delenv("RUNECAL_NATIVE")
        assert np.array_equal(a, got, equal_nan=True)
        assert np.array_equal(np.isnan(b), np.isnan(ref)) and np.abs(b[fin] - ref[fin]).max() < 1e-9
