"""Image-formation effects applied after area sampling: backgrounds, illumination, optics, sensor.

All functions work on linear-light float images ``(H, W)`` with 1.0 = sensor full scale, and
take the ``rng`` (``numpy.random.Generator``) they draw from explicitly.
"""

from __future__ import annotations

import numpy as np

from .look import PHOTOS, Look

__all__ = ["background", "illumination", "optics", "sensor", "gaussian_psf"]


def _value_noise(shape: tuple[int, int], rng: np.random.Generator, cells: int) -> np.ndarray:
    import cv2

    H, W = shape
    n = max(2, int(cells))
    small = rng.random((max(2, n * H // max(H, W)) + 1, max(2, n * W // max(H, W)) + 1)).astype(np.float32)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC).astype(float)


def procedural_texture(shape: tuple[int, int], rng: np.random.Generator, mean: float = 0.35) -> np.ndarray:
    """Cluttered procedural background: multi-octave noise plus random bars, blobs and rings.

    Parameters
    ----------
    shape : (H, W)
    rng : numpy.random.Generator
    mean : float
        Target mean level (linear, fraction of full scale).

    Returns
    -------
    img : (H, W) float in [0.02, 0.98]
    """
    import cv2

    H, W = shape
    img = np.zeros((H, W))
    for cells, amp in ((3, 0.5), (9, 0.25), (27, 0.15), (81, 0.1)):
        img += amp * (_value_noise(shape, rng, cells) - 0.5)
    img = mean + 0.6 * img
    canvas = img.astype(np.float32)
    scale = max(H, W)
    for _ in range(int(rng.integers(8, 20))):
        kind = int(rng.integers(3))
        level = float(rng.uniform(0.05, 0.9))
        c = (int(rng.uniform(0, W)), int(rng.uniform(0, H)))
        if kind == 0:  # bar / box
            wh = rng.uniform(0.02, 0.25, 2) * scale
            box = ((float(c[0]), float(c[1])), (float(wh[0]), float(wh[1])), float(rng.uniform(0, 180)))
            pts = cv2.boxPoints(box).astype(np.int32)
            cv2.fillConvexPoly(canvas, pts, level, lineType=cv2.LINE_AA)
        elif kind == 1:  # blob (ellipse): dot-like clutter the detector must reject
            ax = (int(rng.uniform(0.005, 0.08) * scale) + 1, int(rng.uniform(0.005, 0.08) * scale) + 1)
            cv2.ellipse(canvas, c, ax, float(rng.uniform(0, 180)), 0, 360, level, -1, lineType=cv2.LINE_AA)
        else:  # ring / arc
            rad = int(rng.uniform(0.02, 0.2) * scale) + 2
            cv2.circle(canvas, c, rad, level, int(rng.integers(1, 6)), lineType=cv2.LINE_AA)
    return np.clip(canvas.astype(float), 0.02, 0.98)


def photo_background(shape: tuple[int, int], rng: np.random.Generator, mean: float = 0.35) -> np.ndarray | None:
    """A scikit-image bundled photo, grey, linearised, randomly scaled/cropped/flipped.

    Returns None when scikit-image (or the chosen image) is unavailable.
    """
    import cv2

    try:
        import skimage.data as data
    except ImportError:
        return None
    name = PHOTOS[int(rng.integers(len(PHOTOS)))]
    try:
        im = np.asarray(getattr(data, name)())
    except (AttributeError, ImportError, OSError, ValueError):  # not bundled in this version
        return None
    if im.ndim == 3:
        im = im[..., :3].astype(float) @ np.array([0.2126, 0.7152, 0.0722])
    im = im.astype(float) / (255.0 if im.max() > 1.5 else 1.0)
    lin = np.clip(im, 0, 1) ** 2.2  # sRGB-like decoding to linear light
    H, W = shape
    zoom = max(H / lin.shape[0], W / lin.shape[1]) * float(rng.uniform(1.0, 1.6))
    big = cv2.resize(lin.astype(np.float32), (int(np.ceil(lin.shape[1] * zoom)) + 1, int(np.ceil(lin.shape[0] * zoom)) + 1),
                     interpolation=cv2.INTER_CUBIC).astype(float)
    y0 = int(rng.integers(0, big.shape[0] - H + 1))
    x0 = int(rng.integers(0, big.shape[1] - W + 1))
    out = big[y0:y0 + H, x0:x0 + W]
    if rng.random() < 0.5:
        out = out[:, ::-1]
    out = out * (mean / max(float(out.mean()), 1e-3))
    return np.clip(out, 0.0, 0.98)


def background(shape: tuple[int, int], look: Look, rng: np.random.Generator) -> tuple[np.ndarray, str]:
    """The scene behind the sheets.

    Returns
    -------
    img : (H, W) float, linear
    kind : str
        What was used (``'flat'``, ``'texture'`` or ``'photo:<name>'``-less ``'photo'``); a
        ``'photo'`` request falls back to ``'texture'`` when scikit-image is missing.
    """
    if look.background == "flat":
        return np.full(shape, float(look.background_level)), "flat"
    if look.background == "photo":
        img = photo_background(shape, rng, look.background_level)
        if img is not None:
            return img, "photo"
    return procedural_texture(shape, rng, look.background_level), "texture"


def illumination(shape: tuple[int, int], look: Look, principal_point: tuple[float, float],
                 rng: np.random.Generator) -> tuple[np.ndarray | None, np.ndarray | None, float | None]:
    """Illumination gradient (additive, paper Sec. 3.4) and vignetting gain.

    Returns
    -------
    add : (H, W) float or None
        Linear level added: ``gradient / 255`` per pixel of distance from the image centre
        along the gradient direction.
    gain : (H, W) float or None
        Vignetting gain ``(1 - v) ** ((rho / rho_corner) ** 2)`` about the principal point.
    gradient_deg : float or None
        Direction used (drawn from ``rng`` when ``look.gradient_deg`` is None).
    """
    H, W = shape
    add = gain = None
    ang = None
    if look.gradient != 0.0:
        ang = float(look.gradient_deg) if look.gradient_deg is not None else float(rng.uniform(0, 360))
        a = np.deg2rad(ang)
        u = np.arange(W) - (W - 1) / 2
        v = np.arange(H) - (H - 1) / 2
        add = (look.gradient / 255.0) * (np.cos(a) * u[None, :] + np.sin(a) * v[:, None])
    if look.vignetting > 0.0:
        cx, cy = principal_point
        corners = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [-0.5, H - 0.5], [W - 0.5, H - 0.5]])
        rc2 = float(np.max((corners[:, 0] - cx) ** 2 + (corners[:, 1] - cy) ** 2))
        u = np.arange(W) - cx
        v = np.arange(H) - cy
        rho2 = (u[None, :] ** 2 + v[:, None] ** 2) / rc2
        gain = (1.0 - look.vignetting) ** rho2
    return add, gain, ang


def _disc_kernel(radius: float) -> np.ndarray:
    n = int(np.ceil(radius)) + 1
    g = (np.arange(8 * (2 * n + 1)) + 0.5) / 8 - (n + 0.5)
    X, Y = np.meshgrid(g, g)
    fine = (X * X + Y * Y <= radius * radius).astype(float)
    k = fine.reshape(2 * n + 1, 8, 2 * n + 1, 8).mean(axis=(1, 3))
    return k / k.sum()


def gaussian_psf(img: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur on the pixel grid (``sigma_px`` pixels, reflected borders).

    Only for image-space content (backgrounds) or images not made by ``render_linear``: the
    targets themselves are blurred before pixel integration (``raster.coverage``).
    """
    import cv2

    out = np.asarray(img, np.float64)
    if sigma_px <= 0:
        return out
    return cv2.GaussianBlur(out, (0, 0), sigmaX=sigma_px, sigmaY=sigma_px, borderType=cv2.BORDER_REFLECT)


def optics(img: np.ndarray, look: Look) -> np.ndarray:
    """Optics on the pixel grid after ``render_linear``: defocus, then (``psf='grid'``) the Gaussian.

    Defocus is a pillbox of radius ``defocus_px`` (kernel area-sampled at 8x8), always a
    post-filter on the pixel grid. The Gaussian PSF (``blur_sigma_px``) is applied here only
    for ``look.psf == 'grid'``; with ``'continuous'`` ``render_linear`` has already sampled it
    into the pixels (blur before pixel integration).
    """
    import cv2

    out = img.astype(np.float64)
    if look.defocus_px > 0:
        out = cv2.filter2D(out, -1, _disc_kernel(look.defocus_px), borderType=cv2.BORDER_REFLECT)
    if look.psf == "grid" and look.blur_sigma_px > 0:
        out = gaussian_psf(out, look.blur_sigma_px)
    return out


def sensor(img: np.ndarray, look: Look, rng: np.random.Generator) -> np.ndarray:
    """Noise, gamma, quantisation and JPEG: linear float image -> output image.

    Read noise ``noise_sigma`` and shot noise (variance ``shot_noise * I``, I in grey levels)
    are added in linear light; then ``out = clip(lin) ** (1 / gamma)``; then rounding to the
    output type, and JPEG encode/decode if asked.

    Returns
    -------
    out : (H, W) uint8, uint16 or float32
    """
    import cv2

    lin = img
    if look.noise_sigma > 0 or look.shot_noise > 0:
        var = (look.noise_sigma / 255.0) ** 2 + look.shot_noise * np.clip(lin, 0, None) / 255.0
        lin = lin + np.sqrt(var) * rng.standard_normal(lin.shape)
    lin = np.clip(lin, 0.0, 1.0)
    enc = lin if look.gamma == 1.0 else lin ** (1.0 / look.gamma)
    if look.dtype == "float32":
        return enc.astype(np.float32)
    if look.dtype == "uint16":
        return np.rint(enc * 65535.0).astype(np.uint16)
    out = np.rint(enc * 255.0).astype(np.uint8)
    if look.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [int(cv2.IMWRITE_JPEG_QUALITY), int(look.jpeg_quality)])
        if not ok:  # pragma: no cover - OpenCV always encodes a valid uint8 image
            raise RuntimeError("JPEG encoding failed")
        out = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return out
