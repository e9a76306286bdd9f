"""Brute-force references the renderer and the detector are tested against.

- :func:`disc_pixel_area`, :func:`exact_disc_image`: exact area of a disc inside pixels
  (adaptive quadrature of the chord length).
- :func:`centroid`: intensity centroid of a weight image.
- :func:`brute_force_blurred`: ink coverage with the blur applied before pixel integration,
  by rendering hard edges at a finer pixel pitch.
- :func:`fronto_dot`, :func:`crop_camera`, :func:`upsampled_camera`: the scenes and cameras
  these references are computed for.

Pixel convention: pixel ``(u, v)`` covers ``[u - 0.5, u + 0.5] x [v - 0.5, v + 0.5]``
(docs/conventions.md).
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..render.synthetic import dots_target
from ..targets.model import Target

__all__ = ["disc_pixel_area", "exact_disc_image", "centroid", "fronto_dot", "crop_camera", "upsampled_camera",
           "brute_force_blurred"]


def disc_pixel_area(cx: float, cy: float, r: float, u: int, v: int) -> float:
    """Exact area of a disc inside one pixel.

    Parameters
    ----------
    cx, cy : float, pixels
        Disc centre.
    r : float, pixels
        Disc radius.
    u, v : int
        Pixel column and row.

    Returns
    -------
    area : float, pixels^2
        In [0, 1].
    """
    from scipy.integrate import quad

    x0, x1, y0, y1 = u - 0.5 - cx, u + 0.5 - cx, v - 0.5 - cy, v + 0.5 - cy
    a, b = max(x0, -r), min(x1, r)
    if a >= b:
        return 0.0

    def chord(x):
        h = np.sqrt(max(r * r - x * x, 0.0))
        return max(0.0, min(y1, h) - max(y0, -h))

    pts = [s * np.sqrt(r * r - y * y) for y in (y0, y1) if abs(y) < r for s in (-1, 1)]
    pts = [p for p in pts if a < p < b]
    return quad(chord, a, b, points=pts or None, epsabs=1e-13, epsrel=1e-12, limit=200)[0]


def exact_disc_image(cx: float, cy: float, r: float, shape: tuple[int, int]) -> np.ndarray:
    """Exact pixel coverage of a disc (area sampling, no blur).

    Parameters
    ----------
    cx, cy, r : float, pixels
        Disc centre and radius.
    shape : (H, W)

    Returns
    -------
    coverage : (H, W) float
        Area of the disc in each pixel, in [0, 1].
    """
    H, W = shape
    out = np.zeros(shape)
    for v in range(max(0, int(cy - r) - 1), min(H, int(cy + r) + 3)):
        for u in range(max(0, int(cx - r) - 1), min(W, int(cx + r) + 3)):
            out[v, u] = disc_pixel_area(cx, cy, r, u, v)
    return out


def centroid(w: np.ndarray) -> np.ndarray:
    """Intensity centroid of a weight image.

    Parameters
    ----------
    w : (H, W) float
        Weights ``w[v, u]``.

    Returns
    -------
    (2,) float, pixels
        ``(u, v)``.
    """
    vv, uu = np.mgrid[: w.shape[0], : w.shape[1]]
    return np.array([(w * uu).sum(), (w * vv).sum()]) / w.sum()


def fronto_dot(camera: Camera, q: np.ndarray, r_px: float, depth: float = 400.0) -> tuple[Target, np.ndarray]:
    """A one-dot target and a fronto-parallel pose putting the dot's centre at a pixel.

    Parameters
    ----------
    camera : Camera
    q : (2,) float, pixels
        Where the dot's centre is seen.
    r_px : float, pixels
        Dot radius in the image (at the principal point: ``r_mm = r_px depth / fx``).
    depth : float, mm

    Returns
    -------
    target : Target
        One dot at (50, 40) mm.
    rt_cam_board : (6,) float
    """
    f = camera.fx
    r_mm = r_px * depth / f
    c = np.array([50.0, 40.0])
    tgt = dots_target([c], [r_mm])
    xy = camera.unproject(np.asarray(q, float)[None])[0] * depth
    rt = np.array([0, 0, 0, xy[0] - c[0], xy[1] - c[1], depth])
    return tgt, rt


def crop_camera(camera: Camera, u0: int, v0: int, size: tuple[int, int]) -> Camera:
    """The window of ``camera``'s image whose top-left pixel is ``(u0, v0)``.

    Parameters
    ----------
    camera : Camera
    u0, v0 : int, pixels
    size : (w, h), pixels

    Returns
    -------
    Camera
        Same lens, principal point shifted by the window's origin.
    """
    K = camera.K.copy()
    K[0, 2] -= u0
    K[1, 2] -= v0
    return Camera(K=K, dist=camera.dist.copy(), size=tuple(size))


def upsampled_camera(camera: Camera, f: int) -> Camera:
    """The same lens with pixels ``f`` times smaller: coarse ``q`` is fine ``f q + (f - 1) / 2``.

    Parameters
    ----------
    camera : Camera
    f : int
        Upsampling factor.

    Returns
    -------
    Camera
        Image size ``f`` times larger.
    """
    K = camera.K.copy()
    K[:2, :] *= f
    K[0, 2] += (f - 1) / 2
    K[1, 2] += (f - 1) / 2
    return Camera(K=K, dist=camera.dist.copy(), size=(camera.size[0] * f, camera.size[1] * f))


def brute_force_blurred(target: Target, camera: Camera, rt: np.ndarray, sigma_px: float, f: int = 8) -> np.ndarray:
    """Reference ink coverage with a Gaussian PSF applied *before* pixel integration.

    Renders hard edges (exact box integrals) at ``f`` times the resolution, convolves with a
    sampled Gaussian of ``f sqrt(sigma^2 - 1 / (12 f^2))`` fine pixels (truncated at 7 sigma;
    the fine pixels' own box adds the ``1 / (12 f^2)``), then averages ``f x f`` blocks.

    Parameters
    ----------
    target : Target
    camera : Camera
    rt : (6,) float
        ``rt_cam_board`` (radians, mm).
    sigma_px : float, pixels
        PSF sigma in coarse pixels (> ``1 / sqrt(12) / f``).
    f : int
        Upsampling factor.

    Returns
    -------
    coverage : (H, W) float
        Blurred ink coverage of each coarse pixel, in [0, 1].
    """
    import cv2

    from ..render import Look, render_view

    look = Look(blur_sigma_px=0.0, noise_sigma=0.0, dtype="float32", paper=1.0, ink=0.0, background_level=1.0)
    fine = upsampled_camera(camera, f)
    img = render_view(target, fine, rt, look)[0].astype(float)
    cov = 1.0 - img
    s = f * np.sqrt(sigma_px ** 2 - 1.0 / (12 * f * f))
    n = int(np.ceil(7 * s))
    x = np.arange(-n, n + 1, dtype=float)
    g = np.exp(-0.5 * (x / s) ** 2)
    g /= g.sum()
    cov = cv2.sepFilter2D(cov, cv2.CV_64F, g, g, borderType=cv2.BORDER_REPLICATE)
    W, H = camera.size
    return cov.reshape(H, f, W, f).mean(axis=(1, 3))
