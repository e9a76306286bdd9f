"""The renderer's own error: area sampling against exact disc areas and projected centres."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import R_from_r
from runecal.render import Look, render_view
from runecal.render.synthetic import dots_target
from runecal.testing.references import centroid, exact_disc_image, fronto_dot
from runecal.testing.synthetic import circle_image_centres

#: Linear, unblurred, noiseless float output: the image is exactly paper - (paper - ink) * coverage.
EXACT = Look(blur_sigma_px=0.0, noise_sigma=0.0, dtype="float32", paper=0.9, ink=0.1, background_level=0.9)


def ink_coverage(img: np.ndarray, look: Look = EXACT) -> np.ndarray:
    return (look.paper - img.astype(float)) / (look.paper - look.ink)


@pytest.mark.parametrize("r_px", [1.5, 4.0, 9.0])
def test_pixels_match_exact_disc_areas(pinhole_small, r_px):
    """Each pixel equals the exact area of the disc inside it (fronto-parallel, no distortion)."""
    rng = np.random.default_rng(int(r_px * 10))
    q = np.array([80.0, 60.0]) + rng.uniform(-0.5, 0.5, 2)
    tgt, rt = fronto_dot(pinhole_small, q, r_px)
    img, truth = render_view(tgt, pinhole_small, rt, EXACT, rng)
    assert np.allclose(truth.dot_xy[0], q, atol=1e-9)
    cov = ink_coverage(img)
    ex = exact_disc_image(q[0], q[1], r_px, cov.shape)
    # float32 output: 6e-8 quantisation; sub-cell straight-edge approximation: < 1e-3 per pixel.
    assert np.max(np.abs(cov - ex)) < 1.5e-3
    assert abs(cov.sum() - np.pi * r_px**2) < 2e-3 * 2 * np.pi * r_px  # < 0.002 px of radius
    assert np.linalg.norm(centroid(cov) - centroid(ex)) < 3e-4


@pytest.mark.parametrize("r_px", [8.0, 12.0, 20.0])
def test_fronto_centroid_is_projected_centre(pinhole_small, r_px):
    """Intensity centroid == projected centre within 0.002 px (a fifth of the 0.01 px the detector resolves), no blur, no distortion.

    Below ~6 px of radius this cannot hold for *any* area-sampled image: exact pixel areas of
    a sharp disc (see ``exact_disc_image``) alias, moving the pixel centroid by up to ~0.005 px
    at r = 2.5 px and ~0.002 px at r = 5 px; ``test_pixels_match_exact_disc_areas`` covers the
    renderer there. (The PSF is applied on the pixel grid, so it does not remove this.)
    """
    rng = np.random.default_rng(int(r_px * 100))
    for _ in range(3):
        q = np.array([80.0, 60.0]) + rng.uniform(-0.5, 0.5, 2)
        tgt, rt = fronto_dot(pinhole_small, q, r_px)
        img, truth = render_view(tgt, pinhole_small, rt, EXACT, rng)
        err = centroid(ink_coverage(img)) - truth.dot_xy[0]
        assert np.linalg.norm(err) < 0.002, err


def conic_centre(K, rt, c, r):
    """Centre (pixels) of the image conic of the board circle (c, r) under pinhole K, pose rt."""
    return circle_image_centres(K, rt, np.array([[c[0], c[1], 0.0]]), np.array([float(r)]))[0][0]


def test_tilted_centroid_is_ellipse_centre_not_projected_centre(pinhole_small):
    """Under perspective the rendered dot's area centroid is the ellipse centre (to 0.002 px),
    which differs from the projected centre: the renderer reproduces the known bias."""
    r_mm = 3.0  # ~9 px: aliasing < 0.001 px
    tgt = dots_target([[50.0, 40.0]], [r_mm])
    rt = np.array([0.7, 0.3, 0.0, 0.0, 0.0, 0.0])
    R = R_from_r(rt[:3])
    rt[3:] = np.array([-8.0, 6.0, 130.0]) - R @ np.array([50.0, 40.0, 0.0])
    img, truth = render_view(tgt, pinhole_small, rt, EXACT)
    cen = centroid(ink_coverage(img))
    ell = conic_centre(pinhole_small.K, rt, [50.0, 40.0], r_mm)
    assert np.linalg.norm(cen - ell) < 0.002
    assert np.linalg.norm(ell - truth.dot_xy[0]) > 0.02  # the bias is real and resolved


def test_distorted_centroids_converge_when_sampling_step_halves(distorted_small):
    """Strong distortion, tilted board, dots towards the corner: supersample 4 -> 8 moves
    centroids by < 0.002 px (a fifth of the detector's 0.01 px), measured on the unblurred linear image."""
    cs = [[x, y] for x in (20.0, 45.0, 70.0) for y in (20.0, 45.0)]
    tgt = dots_target(cs, [4.0] * len(cs), sheet=(90.0, 65.0))
    rt = np.array([0.35, -0.45, 0.2, 0.0, 0.0, 0.0])
    R = R_from_r(rt[:3])
    rt[3:] = np.array([70.0, 45.0, 160.0]) - R @ np.array([45.0, 32.0, 0.0])
    imgs = [render_view(tgt, distorted_small, rt, EXACT.replace(supersample=n))[0] for n in (4, 8)]
    truth = render_view(tgt, distorted_small, rt, EXACT)[1]
    assert truth.dot_in_frame.all()
    shifts = []
    for q in truth.dot_xy:
        u0, v0 = int(round(q[0])), int(round(q[1]))
        win = np.s_[v0 - 14: v0 + 15, u0 - 14: u0 + 15]
        c = [centroid(ink_coverage(im)[win]) for im in imgs]
        shifts.append(np.linalg.norm(c[1] - c[0]))
    assert max(shifts) < 0.002, shifts


def test_chessboard_ink_area_is_exact(pinhole_small, chessboard):
    """Fronto-parallel squares: total ink equals their projected area (edges box-integrated)."""
    depth = 2000.0
    rt = np.array([0, 0, 0, -70.0 + 0.37, -60.0 + 0.21, depth])
    img, truth = render_view(chessboard, pinhole_small, rt, EXACT)
    scale = pinhole_small.fx / depth
    area = len(chessboard.squares) * (chessboard.square * scale) ** 2
    assert abs(ink_coverage(img).sum() - area) < 1e-3 * area
    assert truth.corner_in_frame.all() and len(truth.corner_xy) == 20
