"""Detector stage ``image``: the grey image the dot stages read.

:func:`prepare_image` selects the colour channel (:func:`runecal.detect.response.select_channel`)
and, when the image's white-noise sigma (:func:`estimate_noise_sigma`) reaches the
``denoise_above`` level, smooths it (thresholding breaks the dots of very noisy images into noise
blobs). :func:`as_gray` and :func:`gray_native` convert any supported image to the grey levels
(0-255 scale) every later stage samples. The tone response is undone after this stage, in linear
light, by :func:`runecal.detect.pipeline.detect_image` (:mod:`runecal.detect.response`; ``'auto'``
estimates it from the dots' edges, so it needs stages ``candidates`` to ``edgemodel`` once).

Pixel coordinates follow docs/conventions.md; images are indexed ``img[v, u]``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_gray", "gray_native", "estimate_noise_sigma", "prepare_image"]


def gray_native(image, max_pixels: int = 100_000_000) -> np.ndarray:
    """Like :func:`as_gray` but a uint8 grey image is returned as is (no float copy), the form
    the compiled kernels and the threshold of stage ``candidates`` read."""
    if isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 2 \
            and image.shape[0] * image.shape[1] <= max_pixels:
        return np.ascontiguousarray(image)
    return as_gray(image, max_pixels)


def estimate_noise_sigma(image, row_step: int = 16, max_samples: int = 150_000) -> float:
    """White-noise standard deviation of an image, grey levels 0-255 (Immerkaer 1996).

    The image is filtered with the mask ``[[1, -2, 1], [-2, 4, -2], [1, -2, 1]]`` (the difference
    of two Laplacians, blind to planes and ramps); for white noise of sigma ``s`` the mean
    absolute response is ``6 s sqrt(2 / pi)``. Only every ``row_step``-th row triple is filtered,
    and fewer when that would filter more than ``max_samples`` pixels (the step is then raised
    to keep about ``max_samples``: from ~2.4 MP up, e.g. every 80th row of a 4000x3000 image;
    the mean of 150 000 responses is within ~0.2 % of its expectation), and only those rows are
    converted to grey (:func:`as_gray`), so a colour or 16-bit image costs no full conversion
    (one in 16 rows of a 1280x960 image: ~0.15 ms; the same ~1 ms at any larger size). Edges
    add to it, so on a strongly textured image it reads high by a few grey levels.

    Returns NaN for an image smaller than 3x3.
    """
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3):
        raise ValueError(f"image must be a (H, W) or (H, W, C) numpy array, got {type(image).__name__}")
    H, W = image.shape[:2]
    if H < 3 or W < 3:
        return float("nan")
    step = max(1, int(row_step))
    n = len(range(1, H - 1, step))
    if n * (W - 2) > max_samples:
        step = int(np.ceil(step * n * (W - 2) / max_samples))
    r = np.arange(1, H - 1, step)
    g = image[np.stack([r - 1, r, r + 1], 1).ravel()]
    g = (g if g.dtype == np.uint8 and g.ndim == 2 else as_gray(g)).astype(np.float32).reshape(len(r), 3, W)
    v = g[:, 0] - 2.0 * g[:, 1] + g[:, 2]  # vertical second difference, (R, W)
    m = v[:, :-2] - 2.0 * v[:, 1:-1] + v[:, 2:]
    return float(np.mean(np.abs(m)) * np.sqrt(np.pi / 2.0) / 6.0)


def as_gray(image, max_pixels: int = 100_000_000) -> np.ndarray:
    """Grey float32 image on a 0-255 scale from any supported image.

    Parameters
    ----------
    image : (H, W) or (H, W, 1|3|4) array
        uint8, uint16 (divided by 257), other integers (taken as grey levels), bool, or float
        (multiplied by 255 when its finite values lie in [0, 1]). Colour is BGR(A) as from
        ``cv2.imread``. Non-finite pixels are replaced by the median of the finite ones.

    Returns
    -------
    gray : (H, W) float32, grey levels 0-255

    Raises
    ------
    ValueError
        If ``image`` is not an image array (None, wrong rank, object dtype, too many pixels).
    """
    import cv2

    if image is None:
        raise ValueError("image is None (an unreadable or missing image file?)")
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy array, got {type(image).__name__}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (3, 4))):
        raise ValueError(f"image must be (H, W) grey or (H, W, 3|4) colour, got shape {image.shape}")
    if image.dtype.kind not in "biuf":
        raise ValueError(f"image dtype must be bool, integer or float, got {image.dtype}")
    h, w = image.shape[:2]
    if h * w > max_pixels:
        raise ValueError(f"image of {w}x{h} = {h * w} pixels exceeds max_image_pixels = "
                         f"{max_pixels}")
    if h == 0 or w == 0:
        return np.zeros((h, w), np.float32)
    if image.dtype == np.uint8:
        g = image
    elif image.dtype == np.uint16:
        g = image.astype(np.float32) * np.float32(1 / 257)
    elif image.dtype.kind == "b":
        g = image.astype(np.float32) * 255
    elif image.dtype.kind in "iu":
        g = image.astype(np.float32)
    else:
        g = image.astype(np.float32)
        fin = np.isfinite(g)
        if not fin.all():
            g = np.where(fin, g, np.median(g[fin]) if fin.any() else 0.0).astype(np.float32)
        if g.size and 0 <= float(g.min()) and float(g.max()) <= 1.0:
            g = g * 255
    if g.ndim == 3:
        code = cv2.COLOR_BGR2GRAY if g.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        g = cv2.cvtColor(np.ascontiguousarray(g), code)
    return np.ascontiguousarray(g, dtype=np.float32)


def prepare_image(image, channel: str = "gray", denoise_above: float = 60.0, denoise_sigma_px: float = 1.0,
                  max_pixels: int = 100_000_000):
    """Stage ``image``: the channel to detect in, smoothed when it is very noisy.

    Parameters
    ----------
    image : (H, W) or (H, W, 3|4) array
        Grey or BGR(A), uint8 / uint16 / float (see :func:`as_gray`).
    channel : str
        ``DetectParams.channel`` (:func:`runecal.detect.response.select_channel`).
    denoise_above : float, grey levels
        Smooth when the white-noise sigma is at least this (0: never, and no estimate).
    denoise_sigma_px : float, pixels
        Sigma of the Gaussian that smooths.
    max_pixels : int
        Larger images are refused (``EllipseParams.max_image_pixels``).

    Returns
    -------
    image : array
        The image to detect in: the selected channel, or the smoothed uint8 grey image.
    record : dict
        ``ImageDetections`` fields: ``noise_sigma`` (when estimated) and ``denoised`` (when
        smoothed).

    Raises
    ------
    ValueError
        For an unusable image (too large, bad dtype or shape).
    """
    from .response import select_channel

    image = select_channel(image, channel)
    if not denoise_above > 0:
        return image, {}
    import cv2

    sigma = estimate_noise_sigma(image)
    if not sigma >= denoise_above:
        return image, {"noise_sigma": sigma}
    gray = gray_native(image, max_pixels)
    smooth = cv2.GaussianBlur(gray.astype(np.float32, copy=False), (0, 0), float(denoise_sigma_px))
    # back to uint8 grey levels (the rounding adds 0.3 grey levels to a noise of >= denoise_above)
    return np.clip(np.rint(smooth), 0, 255).astype(np.uint8), {"noise_sigma": sigma, "denoised": True}
