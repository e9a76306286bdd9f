"""Test helpers: exact disc pixel areas, centroids, fronto-parallel one-dot scenes."""

from __future__ import annotations

import numpy as np
from scipy.integrate import quad

from runecal.camera import Camera
from runecal.render.synthetic import dots_target


def disc_pixel_area(cx: float, cy: float, r: float, u: int, v: int) -> float:
    """Exact area of the disc (centre (cx, cy), radius r, pixels) inside pixel (u, v)."""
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
    """(H, W) exact pixel coverage of a disc (area sampling, no blur)."""
    H, W = shape
    out = np.zeros(shape)
    for v in range(max(0, int(cy - r) - 1), min(H, int(cy + r) + 3)):
        for u in range(max(0, int(cx - r) - 1), min(W, int(cx + r) + 3)):
            out[v, u] = disc_pixel_area(cx, cy, r, u, v)
    return out


def centroid(w: np.ndarray) -> np.ndarray:
    """Intensity centroid (u, v) of a weight image ``w[v, u]``."""
    vv, uu = np.mgrid[: w.shape[0], : w.shape[1]]
    return np.array([(w * uu).sum(), (w * vv).sum()]) / w.sum()


def fronto_dot(camera: Camera, q: np.ndarray, r_px: float, depth: float = 400.0):
    """A one-dot target and a fronto-parallel pose putting the dot's centre at pixel ``q``."""
    f = camera.fx
    r_mm = r_px * depth / f
    c = np.array([50.0, 40.0])
    tgt = dots_target([c], [r_mm])
    xy = camera.unproject(np.asarray(q, float)[None])[0] * depth
    rt = np.array([0, 0, 0, xy[0] - c[0], xy[1] - c[1], depth])
    return tgt, rt

