"""The PSF applied before pixel integration (Look.psf='continuous'): alias-free dot images.

Reference: the continuous image blurred by the Gaussian and then box-integrated over each pixel.
``brute_force_blurred`` builds it independently (hard edges at 8x resolution, a sampled
Gaussian, 8x8 block means). Tolerances: the reference itself is good to ~5e-4 of the contrast
per pixel (its fine hard-edge pixels, truncation) and ~1e-4 px in centroid.
"""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import Camera, R_from_r, builtin_camera
from runecal.render import Look, render_view
from runecal.render.raster import bivariate_normal_cdf, blurred_disc_profile
from runecal.render.synthetic import dots_target, simple_chessboard
from runecal.testing.references import brute_force_blurred, centroid, crop_camera, fronto_dot
from .test_accuracy import conic_centre

#: Default blur, continuous PSF, linear noiseless float output with paper 1, ink 0.
CONT = Look(psf="continuous", noise_sigma=0.0, dtype="float32", paper=1.0, ink=0.0, background_level=1.0)
SMALL = Camera(K=np.array([[400.0, 0, 31.5], [0, 400.0, 23.5], [0, 0, 1]]), dist=np.zeros(5), size=(64, 48))


def ink(img):
    return 1.0 - img.astype(float)


def test_disc_profile_and_wedge_formulas():
    """Marcum-Q / 3-point disc profile against numeric 2-D integration; Owen's-T wedge vs product."""
    rng = np.random.default_rng(3)
    z = rng.standard_normal((400000, 2))
    for R, t in [(1.5, 0.3), (2.0, -0.4), (4.0, 0.5), (8.0, -0.2)]:
        s = 0.6
        mc = np.mean(np.hypot(R - t + s * z[:, 0], s * z[:, 1]) < R)  # point at distance R - t from the centre
        assert abs(blurred_disc_profile(np.array([t]), np.array([R]), s)[0] - mc) < 4 * np.sqrt(0.25 / len(z)) + 2e-4
    h, k = rng.uniform(-2, 2, 50), rng.uniform(-2, 2, 50)
    from scipy.special import ndtr
    assert np.allclose(bivariate_normal_cdf(h, k, 0.0), ndtr(h) * ndtr(k), atol=1e-12)
    assert np.allclose(bivariate_normal_cdf(h, k, 1 - 1e-13), ndtr(np.minimum(h, k)), atol=1e-5)


@pytest.mark.parametrize("r_px", [2.0, 3.0, 5.0, 10.0])
def test_fronto_centroid_is_projected_centre_with_default_blur(r_px):
    """Default blur 0.6 px, no distortion, random sub-pixel phases: centroid == projected
    centre to 0.002 px (measured: <= 6e-5 px); the ink mass is the disc's area to 2e-4."""
    cam = Camera(K=np.array([[400.0, 0, 79.5], [0, 400.0, 59.5], [0, 0, 1]]), dist=np.zeros(5), size=(160, 120))
    rng = np.random.default_rng(int(r_px * 10))
    for _ in range(3):
        q = np.array([80.0, 60.0]) + rng.uniform(-0.5, 0.5, 2)
        tgt, rt = fronto_dot(cam, q, r_px)
        img, tr = render_view(tgt, cam, rt, CONT, rng)
        c = ink(img)
        assert np.linalg.norm(centroid(c) - tr.dot_xy[0]) < 0.002
        assert abs(c.sum() / (np.pi * r_px ** 2) - 1) < 2e-4


@pytest.mark.parametrize("case", ["fronto_r2", "tilted_r4", "strong_corner", "chessboard"])
def test_matches_brute_force_blur_then_integrate(case):
    """Pixel values vs the brute-force reference on small crops (max difference < 2e-3 of the
    contrast; measured 4e-4 .. 9e-4)."""
    cam = SMALL
    if case == "fronto_r2":
        tgt, rt = fronto_dot(cam, np.array([31.3, 23.7]), 2.0)
    elif case == "tilted_r4":
        tgt = dots_target([[50.0, 40.0]], [1.3])
        rt = np.array([0.7, 0.3, 0.0, 0.0, 0.0, 0.0])
        rt[3:] = np.array([0.3, -0.2, 130.0]) - R_from_r(rt[:3]) @ np.array([50.0, 40.0, 0.0])
    elif case == "strong_corner":  # builtin:strong, 64x48 window near the bottom-right corner
        full = builtin_camera("strong")
        cam = crop_camera(full, 1100, 800, (64, 48))
        m = full.unproject(np.array([[1132.2, 823.6]]))[0]
        tgt = dots_target([[50.0, 40.0]], [1.2])
        rt = np.array([0.3, -0.4, 0.1, 0, 0, 0])
        rt[3:] = np.array([m[0] * 300, m[1] * 300, 300.0]) - R_from_r(rt[:3]) @ np.array([50.0, 40.0, 0.0])
    else:
        tgt = simple_chessboard(inner=(3, 3), square=10.0, margin=5)
        rt = np.array([0.4, 0.3, 0.1, 0, 0, 0])
        rt[3:] = np.array([0, 0, 400.0]) - R_from_r(rt[:3]) @ np.array([25.0, 25.0, 0.0])
    ref = brute_force_blurred(tgt, cam, rt, 0.6)
    img = ink(render_view(tgt, cam, rt, CONT)[0])
    assert np.max(np.abs(img - ref)) < 2e-3


def test_tilted_dot_centroid_is_ellipse_centre():
    """Blur preserves the area centroid: under perspective it is the conic's centre (measured
    error 1e-3 px at 40 deg, 2e-3 at 57 deg: the local affine image distance misses the
    perspective change of scale across the blur, a second-order effect)."""
    for tilt, tol in ((0.7, 0.0015), (1.0, 0.0025)):
        r_mm = 1.3
        tgt = dots_target([[50.0, 40.0]], [r_mm])
        rt = np.array([tilt, 0.3, 0.0, 0.0, 0.0, 0.0])
        rt[3:] = np.array([0.3, -0.2, 130.0]) - R_from_r(rt[:3]) @ np.array([50.0, 40.0, 0.0])
        cen = centroid(ink(render_view(tgt, SMALL, rt, CONT)[0]))
        assert np.linalg.norm(cen - conic_centre(SMALL.K, rt, [50.0, 40.0], r_mm)) < tol


def test_distorted_centroids_converge_when_sampling_step_halves(distorted_small):
    """Strong distortion, tilted board, dots towards the corner: supersample 4 -> 8 moves the
    blurred dots' centroids by < 0.002 px."""
    cs = [[x, y] for x in (20.0, 45.0, 70.0) for y in (20.0, 45.0)]
    tgt = dots_target(cs, [4.0] * len(cs), sheet=(90.0, 65.0))
    rt = np.array([0.35, -0.45, 0.2, 0.0, 0.0, 0.0])
    rt[3:] = np.array([70.0, 45.0, 160.0]) - R_from_r(rt[:3]) @ np.array([45.0, 32.0, 0.0])
    imgs = [render_view(tgt, distorted_small, rt, CONT.replace(supersample=n))[0] for n in (4, 8)]
    truth = render_view(tgt, distorted_small, rt, CONT.replace(blur_sigma_px=0.0))[1]
    shifts = []
    for q in truth.dot_xy:
        u0, v0 = int(round(q[0])), int(round(q[1]))
        win = np.s_[v0 - 16: v0 + 17, u0 - 16: u0 + 17]
        c = [centroid(ink(im)[win]) for im in imgs]
        shifts.append(np.linalg.norm(c[1] - c[0]))
    assert max(shifts) < 0.002, shifts


def test_grid_and_continuous_agree_away_from_aliasing(pinhole_small):
    """For a large dot the two PSF modes agree in ink mass and centroid (where grid aliasing is
    negligible). Their edge profiles differ by up to ~5 % of the contrast: OpenCV's Gaussian
    sampled at sigma = 0.6 px has variance 0.33 px^2, not 0.36, so the grid mode is a little
    sharper than asked (the continuous mode is exact, see the brute-force test)."""
    tgt, rt = fronto_dot(pinhole_small, np.array([80.2, 60.4]), 12.0)
    a = ink(render_view(tgt, pinhole_small, rt, CONT)[0])
    b = ink(render_view(tgt, pinhole_small, rt, CONT.replace(psf="grid"))[0])
    assert abs(a.sum() - b.sum()) < 1e-3 * a.sum()
    assert np.linalg.norm(centroid(a) - centroid(b)) < 0.002
    assert 0.01 < np.max(np.abs(a - b)) < 0.08
