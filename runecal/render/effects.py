"""Image-formation effects applied after area sampling: backgrounds, illumination, optics, sensor.

All functions work on linear-light float images ``(H, W)`` with 1.0 = sensor full scale, and
take the ``rng`` (``numpy.random.Generator``) they draw from explicitly.
"""

from __future__ import annotations

import numpy as np

from .look import PHOTOS, Look

__all__ = ["background", "illumination", "optics", "sensor", "gaussian_psf", "tone_encode", "tone_decode",
           "lateral_colour", "motion_kernel", "defocus_radius", "bayer_mosaic", "demosaic", "GREY_WEIGHTS"]

#: BT.601 luminance weights (B, G, R) of ``cv2.COLOR_BGR2GRAY``: the documented grey conversion
#: of a colour render, whose geometry the truth follows.
GREY_WEIGHTS = (0.114, 0.587, 0.299)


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


def motion_kernel(length_px: float, angle_deg: float) -> np.ndarray:
    """Linear motion-blur kernel: a uniform segment of ``length_px`` along ``angle_deg``.

    The segment ``t (cos a, sin a)``, ``t`` in ``[-L/2, L/2]``, is integrated exactly along its
    length by 64 samples per pixel, each split bilinearly over its four pixels; the kernel is
    point-symmetric about its centre pixel (so it shifts nothing) and sums to 1.

    Returns
    -------
    k : (2n + 1, 2n + 1) float, ``k[v, u]``; (1, 1) for ``length_px <= 0``.
    """
    L = float(length_px)
    if L <= 0:
        return np.ones((1, 1))
    a = np.deg2rad(float(angle_deg))
    n = int(np.ceil(0.5 * L)) + 1
    m = max(2, int(np.ceil(64 * L)))
    t = ((np.arange(m) + 0.5) / m - 0.5) * L
    t = np.concatenate([t, -t])  # exactly symmetric samples
    x, y = t * np.cos(a) + n, t * np.sin(a) + n
    k = np.zeros((2 * n + 1, 2 * n + 1))
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(k, (y0 + dy, x0 + dx), w)
    return k / k.sum()


def defocus_radius(depth_mm: np.ndarray, aperture_mm: float, focus_mm: float, f_px: float) -> np.ndarray:
    """Thin-lens blur-disc radius in pixels: ``0.5 A f_px |1/Z_f - 1/Z|``.

    Parameters
    ----------
    depth_mm : array, mm
        Camera-frame depth ``Z`` (``inf`` for the background).
    aperture_mm : float, mm
        Entrance-pupil diameter ``A``.
    focus_mm : float, mm
        Depth in focus ``Z_f``.
    f_px : float, pixels
        Focal length.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(np.isfinite(depth_mm) & (depth_mm > 0), 1.0 / np.asarray(depth_mm, float), 0.0)
    return 0.5 * float(aperture_mm) * float(f_px) * np.abs(1.0 / float(focus_mm) - inv)


#: Step (pixels of blur radius) between the layers of the depth-dependent defocus.
_DEFOCUS_STEP_PX = 0.25

#: Largest depth-dependent blur radius rendered (pixels); larger ones are clipped to it.
_DEFOCUS_MAX_PX = 24.0


def _depth_defocus(img: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Spatially varying pillbox blur: per pixel, linear interpolation between the image blurred
    at the two nearest layer radii (multiples of ``_DEFOCUS_STEP_PX``). Layered ("gather")
    approximation of a depth-varying PSF: exact where the radius is constant, smooth across a
    tilted board; at depth discontinuities it does not model occlusion of the blur."""
    import cv2

    r = np.clip(radius, 0.0, _DEFOCUS_MAX_PX) / _DEFOCUS_STEP_PX
    k0 = np.floor(r).astype(int)
    w = r - k0
    out = np.zeros_like(img)
    for k in range(int(k0.min()), int(k0.max()) + 2):
        sel0, sel1 = k0 == k, k0 == k - 1
        if not (np.any(sel0) or np.any(sel1)):
            continue
        rk = k * _DEFOCUS_STEP_PX
        b = img if rk <= 0 else cv2.filter2D(img, -1, _disc_kernel(rk), borderType=cv2.BORDER_REFLECT)
        out[sel0] += (1.0 - w[sel0]) * b[sel0]
        out[sel1] += w[sel1] * b[sel1]
    return out


def optics(img: np.ndarray, look: Look, depth: np.ndarray | None = None, f_px: float | None = None,
           focus_mm: float | None = None) -> np.ndarray:
    """Optics on the pixel grid after ``render_linear``: defocus, motion, then (``psf='grid'``) the Gaussian.

    Defocus is a pillbox of radius ``defocus_px`` (kernel area-sampled at 8x8), always a
    post-filter on the pixel grid; then, with ``look.aperture_mm > 0``, the depth-dependent
    thin-lens blur (:func:`defocus_radius` per pixel from ``depth``, layered pillboxes, see
    ``_depth_defocus``); then the motion blur (:func:`motion_kernel`). The Gaussian PSF
    (``blur_sigma_px``) is applied here only for ``look.psf == 'grid'``; with
    ``'continuous'`` ``render_linear`` has already sampled it into the pixels (blur before
    pixel integration).

    Parameters
    ----------
    img : (H, W) float, linear
    look : Look
    depth : (H, W) float, mm, optional
        Camera-frame depth of each pixel (``render_linear``'s ``info['depth']``; ``inf`` for
        the background); required when ``look.aperture_mm > 0``.
    f_px : float, pixels, optional
        Focal length (required with ``aperture_mm``).
    focus_mm : float, mm, optional
        Depth in focus (``look.focus_mm`` when set takes precedence).
    """
    import cv2

    out = img.astype(np.float64)
    if look.defocus_px > 0:
        out = cv2.filter2D(out, -1, _disc_kernel(look.defocus_px), borderType=cv2.BORDER_REFLECT)
    if look.aperture_mm > 0:
        zf = look.focus_mm if look.focus_mm is not None else focus_mm
        if depth is None or f_px is None or zf is None:
            raise ValueError("aperture_mm > 0 needs the depth map, the focal length and a focus distance")
        out = _depth_defocus(out, defocus_radius(depth, look.aperture_mm, zf, f_px))
    if look.motion_px > 0:
        out = cv2.filter2D(out, -1, motion_kernel(look.motion_px, look.motion_deg), borderType=cv2.BORDER_REFLECT)
    if look.psf == "grid" and look.blur_sigma_px > 0:
        out = gaussian_psf(out, look.blur_sigma_px)
    return out


def lateral_colour(img: np.ndarray, look: Look, principal_point: tuple[float, float]) -> np.ndarray:
    """Linear BGR image from the linear grey scene, with lateral chromatic aberration.

    Green is ``img``; red and blue are ``img`` magnified about the principal point ``c`` by
    ``ca_red`` / ``ca_blue``: ``R(q) = img(c + (q - c) / ca_red)``, resampled bilinearly from
    the already blurred image (the sub-pixel shift, at most ``|a - 1|`` times the distance
    from ``c``, ~0.1 px: the bilinear weights' mean is exactly that shift, so centroids move by
    exactly the magnification; the extra blur is ``delta (1 - delta)`` px^2 of variance,
    < 0.1 of a 0.6 px PSF's). The scene is neutral, so without aberration R = G = B.

    Returns
    -------
    (H, W, 3) float, linear, channels B, G, R
    """
    import cv2

    H, W = img.shape
    g = img.astype(np.float64)
    out = np.empty((H, W, 3))
    out[..., 1] = g
    cx, cy = principal_point
    g32 = g.astype(np.float32)
    for ch, a in ((2, look.ca_red), (0, look.ca_blue)):
        if a == 1.0:
            out[..., ch] = g
            continue
        # dst(q) = src(c + (q - c) / a): an affine map, sampled with the inverse-map flag.
        M = np.array([[1.0 / a, 0.0, cx - cx / a], [0.0, 1.0 / a, cy - cy / a]])
        out[..., ch] = cv2.warpAffine(g32, M, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                      borderMode=cv2.BORDER_REFLECT)
    return out


def bayer_mosaic(bgr: np.ndarray) -> np.ndarray:
    """RGGB mosaic of a (H, W, 3) BGR image: red at even rows and columns, blue at odd ones."""
    raw = bgr[..., 1].copy()
    raw[0::2, 0::2] = bgr[0::2, 0::2, 2]
    raw[1::2, 1::2] = bgr[1::2, 1::2, 0]
    return raw


def demosaic(raw: np.ndarray, mode: str) -> np.ndarray:
    """OpenCV demosaicing of an RGGB mosaic (uint8 or uint16; ``'vng'``: uint8) -> BGR."""
    import cv2

    names = {"bilinear": ("COLOR_BayerRGGB2BGR", "COLOR_BayerBG2BGR"),
             "ea": ("COLOR_BayerRGGB2BGR_EA", "COLOR_BayerBG2BGR_EA"),
             "vng": ("COLOR_BayerRGGB2BGR_VNG", "COLOR_BayerBG2BGR_VNG")}[mode]
    # OpenCV >= 5 names patterns by their top-left 2x2 (RGGB); older releases called it BG.
    code = getattr(cv2, names[0], None)
    if code is None:
        code = getattr(cv2, names[1])
    return cv2.cvtColor(raw, code)


def _srgb(x: np.ndarray) -> np.ndarray:
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.maximum(x, 0.0031308) ** (1.0 / 2.4) - 0.055)


def _srgb_inv(y: np.ndarray) -> np.ndarray:
    return np.where(y <= 0.04045, y / 12.92, ((np.maximum(y, 0.04045) + 0.055) / 1.055) ** 2.4)


def tone_encode(lin: np.ndarray, look: Look) -> np.ndarray:
    """The camera tone curve of ``look`` on linear values in [0, 1] (see ``Look.tone``)."""
    if look.tone == "gamma":
        return lin if look.gamma == 1.0 else lin ** (1.0 / look.gamma)
    if look.tone == "linear":
        return lin
    y = _srgb(lin)
    if look.tone == "srgb":
        return y
    k = look.tone_contrast
    return y - k * np.sin(2.0 * np.pi * y) / (2.0 * np.pi)


def tone_decode(enc: np.ndarray, look: Look) -> np.ndarray:
    """Inverse of :func:`tone_encode` (``'scurve'``: Newton on the monotone S, to 1e-12)."""
    enc = np.asarray(enc, float)
    if look.tone == "gamma":
        return enc if look.gamma == 1.0 else np.clip(enc, 0, None) ** look.gamma
    if look.tone == "linear":
        return enc
    if look.tone == "scurve":
        k = look.tone_contrast
        y = enc.copy()
        for _ in range(30):
            f = y - k * np.sin(2.0 * np.pi * y) / (2.0 * np.pi) - enc
            y = y - f / (1.0 - k * np.cos(2.0 * np.pi * y))
            if np.all(np.abs(f) < 1e-12):
                break
        enc = y
    return _srgb_inv(enc)


def sensor(img: np.ndarray, look: Look, rng: np.random.Generator) -> np.ndarray:
    """Noise, gamma, quantisation and JPEG: linear float image -> output image.

    Read noise ``noise_sigma`` and shot noise (variance ``shot_noise * I``, I in grey levels;
    and/or ``I / full_well_e`` plus ``(read_noise_e / full_well_e)^2`` in full-scale units)
    are added in linear light; then the tone curve (:func:`tone_encode`; default
    ``clip(lin) ** (1 / gamma)``); then rounding to the output type, and JPEG encode/decode if
    asked.

    A colour image ``(H, W, 3)`` (BGR linear, from :func:`lateral_colour`) goes through the
    colour camera: RGGB mosaic (``look.bayer``; none: a three-sensor camera), noise on the raw
    samples, demosaicing (OpenCV, on the raw mosaic quantised to 16 bits; ``'vng'`` on the
    8-bit tone-encoded mosaic), tone curve, rounding, JPEG with 4:2:0 chroma subsampling.

    Returns
    -------
    out : (H, W) or (H, W, 3) BGR; uint8, uint16 or float32
    """
    if img.ndim == 3:
        return _sensor_colour(img, look, rng)
    lin = _add_noise(img, look, rng)
    lin = np.clip(lin, 0.0, 1.0)
    enc = tone_encode(lin, look)
    if look.dtype == "float32":
        return enc.astype(np.float32)
    if look.dtype == "uint16":
        return np.rint(enc * 65535.0).astype(np.uint16)
    out = np.rint(enc * 255.0).astype(np.uint8)
    if look.jpeg_quality is not None:
        out = _jpeg(out, look.jpeg_quality)
    return out


def _add_noise(lin: np.ndarray, look: Look, rng: np.random.Generator) -> np.ndarray:
    """Read + shot noise in linear light (one normal draw per sample, none when noiseless)."""
    fw = float(look.full_well_e)
    if look.noise_sigma > 0 or look.shot_noise > 0 or fw > 0:
        var = (look.noise_sigma / 255.0) ** 2 + look.shot_noise * np.clip(lin, 0, None) / 255.0
        if fw > 0:
            var = var + np.clip(lin, 0, None) / fw + (look.read_noise_e / fw) ** 2
        lin = lin + np.sqrt(var) * rng.standard_normal(lin.shape)
    return lin


def _jpeg(out: np.ndarray, quality: int) -> np.ndarray:
    import cv2

    params = [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)]
    if out.ndim == 3 and hasattr(cv2, "IMWRITE_JPEG_SAMPLING_FACTOR"):
        params += [int(cv2.IMWRITE_JPEG_SAMPLING_FACTOR), int(cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420)]
    ok, buf = cv2.imencode(".jpg", out, params)
    if not ok:  # pragma: no cover - OpenCV always encodes a valid uint8 image
        raise RuntimeError("JPEG encoding failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR if out.ndim == 3 else cv2.IMREAD_GRAYSCALE)


def _sensor_colour(bgr: np.ndarray, look: Look, rng: np.random.Generator) -> np.ndarray:
    """The colour camera of :func:`sensor` on a linear (H, W, 3) BGR image."""
    if look.bayer is not None:
        raw = np.clip(_add_noise(bayer_mosaic(bgr), look, rng), 0.0, 1.0)
        if look.bayer == "vng":
            enc = np.rint(tone_encode(raw, look) * 255.0).astype(np.uint8)
            out = demosaic(enc, "vng")
            return _jpeg(out, look.jpeg_quality) if look.jpeg_quality is not None else out
        raw16 = demosaic(np.rint(raw * 65535.0).astype(np.uint16), look.bayer)
        # The tone curve of 16-bit values through a 65536-entry table: the same numbers as
        # evaluating it per pixel, 10x faster.
        enc = tone_encode(np.arange(65536, dtype=np.float64) / 65535.0, look)[raw16]
    else:
        enc = tone_encode(np.clip(_add_noise(bgr, look, rng), 0.0, 1.0), look)
    if look.dtype == "float32":
        return enc.astype(np.float32)
    if look.dtype == "uint16":
        return np.rint(enc * 65535.0).astype(np.uint16)
    out = np.rint(enc * 255.0).astype(np.uint8)
    return _jpeg(out, look.jpeg_quality) if look.jpeg_quality is not None else out
