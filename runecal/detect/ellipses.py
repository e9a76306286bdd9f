"""Detector stages 1 and 2: dot candidates and their sub-pixel ellipses.

Stage 1 (:func:`find_ellipses` without refinement): a local mid-level threshold (half-way
between the local maximum and minimum over ``block_size_px``, on a 2x downscaled copy; robust
to illumination gradients and, unlike a local mean, not pulled towards the paper where ink is
dense), contours of the dark (or light) regions, an ellipse from each contour's area moments,
and filters on size, axis ratio and contour fit residual. A second pass at a deeper level
(25 % of the range above the ink) separates packed dots that touch at the mid-level under
steep tilt; it runs only inside the mid-level blobs that were rejected, and its blobs not
inside a first-pass ellipse are added. The local max/min are computed once per image and
shared by both levels and polarities.

Stage 2 (:func:`refine_ellipses`): for every candidate, the pixels of a band around its ellipse
give tangent lines (position + gradient direction) to which a dual conic is fitted
(Ouellet & Hebert [2], the paper's [25]); a pixel is used only if its gradient points along the
candidate's own outward normal (within ``max_gradient_angle_deg``). The dual conic carries a
pixel-phase bias of ~0.01 px, so (``model_fit``) the band's pixel values are then fitted with a
blurred filled ellipse (:func:`fit_edge_model`: Gauss-Newton on centre, shape, paper level and
gradient, step and edge sigma, Huber-weighted), in which the neighbouring candidates' blurred
edges are part of the model instead of leaking into the fit.

Everything is vectorised over candidates and pixels (one flat array of samples, or an
``(N, m)`` padded one in the edge model; contour moments by Green's theorem over all contours at
once); the only Python loops are over Gauss-Newton iterations and the rejected blobs' masks.

Compiled kernels: when built (``setup.py``; ``RUNECAL_NATIVE=0`` disables them), the edge model
runs in ``runecal/detect/_edgefit.c`` and the rest of stage 2 in ``runecal/detect/_bandfit.c``
(``_bandnative``): one call does a whole dual-conic pass (band pixels, Scharr gradients,
gradient test, contrast, dual-conic fit, residual) for all candidates, one the band pixels of
the edge model; the same kernel computes stage 1's contour moments and contour residuals. The
numpy code here is their reference and runs without them: the same samples, results equal up to
floating-point rounding (stage 1's exactly).

Pixel coordinates follow docs/conventions.md: ``(u, v)`` with (0, 0) the centre of the top-left
pixel; images are indexed ``img[v, u]``. Symbols: ``N`` candidates, ``S`` edge samples.

References
----------
.. [1] F. Bergamasco et al., "An Accurate and Robust Artificial Marker based on Cyclic Codes",
   IEEE PAMI 38(12), 2016, sec. 2.1 (dot candidates).
.. [2] J.-N. Ouellet, P. Hebert, "Precise ellipse estimation without contour point extraction",
   Machine Vision and Applications 21(1), 2009.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from . import _bandnative, _native
from .conics import (conic_from_ellipse, conic_point_distance, ellipse_from_conic,
                     fit_dual_conics, normalize_conic)

__all__ = ["EllipseParams", "Ellipses", "find_ellipses", "refine_ellipses",
           "refine_ellipses_aligned", "fit_edge_model", "as_gray"]

_POLARITIES = ("dark", "light", "both")


@dataclass(frozen=True)
class EllipseParams:
    """Parameters of stages 1-2 (dot candidates and sub-pixel ellipses).

    Grey levels are on a 0-255 scale whatever the input type (16-bit images are divided by
    257, float images in [0, 1] multiplied by 255).

    Attributes
    ----------
    min_axis_px : float, pixels, default 1.0
        Smallest semi-minor axis kept (the inner RUNE-129 dots at 60 deg tilt and ~550 mm
        have b ~ 1.7 px; board views at 700 mm and 60 deg have many at 1.0-1.5 px). Below
        ~1.5 px the stage-2 fit is often not reliable; such dots come back with their
        stage-1 ellipse and a large ``residual`` (see ``keep_unrefined``). Raise it (2-3) to
        cut small clutter when the tags are large in the image.
    max_axis_px : float, pixels, default 150.0
        Largest semi-major axis kept. Raise it for dots larger than that (close-ups, big prints)
        together with ``block_size_px``.
    min_axis_ratio : float, default 0.15
        Smallest ``b / a`` kept (0.15 ~ 81 deg of tilt). Raise it to reject elongated clutter.
    max_contour_residual_px : float, pixels, default 1.0
        Stage 1: largest RMS distance of a contour's pixels to its moment ellipse. Raise it for
        heavily noisy or blurred images; lower it to cut non-elliptical blobs early.
    max_residual_px : float, pixels, default 0.35
        Stage 2: largest refinement residual (see :class:`Ellipses`). A clean dot gives
        0.02-0.08 px; clutter, merged dots and partially occluded dots give more.
    block_size_px : int, pixels, default 61
        Side of the local-mean window of the threshold (odd). Make it >= ~3 dot diameters:
        too small hollows out large dots, too large lets illumination gradients through.
    threshold_offset : float, grey levels, default 8.0
        A pixel is ink if it is darker than its local mean by more than this. Raise it in noisy
        images (fewer noise blobs), lower it for low-contrast prints.
    min_contrast : float, grey levels, default 12.0
        Smallest paper-minus-ink contrast (measured on the refined edge) of a kept candidate.
    polarity : str, default ``'dark'``
        ``'dark'`` dots on light paper, ``'light'`` dots on a dark background, or ``'both'``.
    refine : bool, default True
        Run stage 2. Without it centres are the contour-moment ones (~0.1-0.3 px error) and
        ``residual`` is the contour residual.
    band_px : float, pixels, default 2.5
        Half-width of the band of pixels around the ellipse used by the refinement. It must
        cover the blurred edge (~2.5 sigma of the blur + 1 px); keep it below the gap between
        neighbouring dots.
    refine_iterations : int, default 1
        Dual-conic passes; the band is re-centred on the previous fit before each pass. With
        ``model_fit`` one pass is an adequate start; without it use 2.
    max_gradient_angle_deg : float, degrees, default 45.0
        A band pixel is used only if its gradient is within this angle of the candidate's own
        outward (dark dots) / inward (light dots) normal; this rejects neighbours' edges.
    max_center_shift_px : float, pixels, default 2.0
        A refined centre that moved more than ``max(this, 0.25 b)`` from the stage-1 centre is
        a failed refinement; the candidate is dropped.
    max_candidates : int, default 20000
        Stage-1 contours beyond this count (smallest first dropped) are ignored, bounding the
        time spent on clutter.
    max_image_pixels : int, default 100_000_000
        Images with more pixels are refused with ValueError (memory); raise it if you mean it.
    model_fit : bool, default True
        After the dual-conic passes, fit a blurred filled ellipse to the band's pixel values
        (:func:`fit_edge_model`, neighbours modelled). This is what brings centres from
        ~0.02 px to the noise floor (reports/ellipses.md); turn it off only to save ~1-2 ms
        where 0.02 px is enough.
    model_iterations : int, default 4
        Gauss-Newton iterations of the edge model. Isolated and moderately tilted dots
        converge in 2 from the dual-conic start; thin (b < 2 px), crowded dots at 60 deg
        need 4-5 (measured in reports/ellipses.md). A maximum: see ``model_tol_px``.
    model_tol_px : float, pixels, default 1e-3
        A dot leaves the Gauss-Newton loop once a robust step moved its centre by less than
        this (the steps after it are ~5x smaller again: ~2e-4 px RMS from the converged fit,
        against a ~6e-3 px noise floor). 0 runs all ``model_iterations`` for every dot.
    keep_unrefined : bool, default True
        :func:`find_ellipses` only. A stage-1 candidate whose stage-2 fit fails its filters
        (``max_residual_px``, size, ``max_center_shift_px``, or no fit at all: typically a
        dot with b < 2 px in a crowded, steeply tilted tag) is returned anyway, with its
        stage-1 (contour-moment) ellipse, ~0.1-0.3 px accurate, and ``residual`` set to
        ``max(its failed stage-2 residual, 2 * max_residual_px)``. Against clutter, such a
        dot needs a stage-1 edge contrast of at least ``3 * min_contrast`` and a fifth of
        the median contrast of the refined dots of the image (none without refined dots;
        measured: true fallbacks 37-165 grey levels, noise/texture blobs <= 31 on 196
        levels of dot contrast, reports/ellipses.md). The ring search needs these dots to read the code. **A caller that needs
        sub-pixel centres keeps ``residual <= max_residual_px``** (exactly the set returned
        with ``keep_unrefined=False``). Turn it off where clutter matters more than recall.
    """

    min_axis_px: float = 1.0
    max_axis_px: float = 150.0
    min_axis_ratio: float = 0.15
    max_contour_residual_px: float = 1.0
    max_residual_px: float = 0.35
    block_size_px: int = 61
    threshold_offset: float = 8.0
    min_contrast: float = 12.0
    polarity: str = "dark"
    refine: bool = True
    band_px: float = 2.5
    refine_iterations: int = 1
    max_gradient_angle_deg: float = 45.0
    max_center_shift_px: float = 2.0
    max_candidates: int = 20000
    max_image_pixels: int = 100_000_000
    model_fit: bool = True
    model_iterations: int = 4
    model_tol_px: float = 1e-3
    keep_unrefined: bool = True

    def __post_init__(self) -> None:
        if self.polarity not in _POLARITIES:
            raise ValueError(f"polarity must be one of {_POLARITIES}, got {self.polarity!r}")
        if not (self.min_axis_px > 0 and self.max_axis_px > self.min_axis_px):
            raise ValueError(f"need 0 < min_axis_px < max_axis_px, got {self.min_axis_px}, "
                             f"{self.max_axis_px}")
        if not 0 < self.min_axis_ratio <= 1:
            raise ValueError(f"min_axis_ratio must be in (0, 1], got {self.min_axis_ratio}")
        if int(self.block_size_px) != self.block_size_px or self.block_size_px < 3 \
                or self.block_size_px % 2 == 0:
            raise ValueError(f"block_size_px must be an odd integer >= 3, got {self.block_size_px}")
        if not self.band_px >= 1:
            raise ValueError(f"band_px must be >= 1, got {self.band_px}")
        if int(self.model_iterations) < 1:
            raise ValueError(f"model_iterations must be >= 1, got {self.model_iterations}")
        if not self.model_tol_px >= 0:
            raise ValueError(f"model_tol_px must be >= 0, got {self.model_tol_px}")
        if int(self.refine_iterations) < 1:
            raise ValueError(f"refine_iterations must be >= 1, got {self.refine_iterations}")
        if not 0 < self.max_gradient_angle_deg <= 90:
            raise ValueError(f"max_gradient_angle_deg must be in (0, 90], got "
                             f"{self.max_gradient_angle_deg}")


@dataclass(frozen=True)
class Ellipses:
    """N dot candidates (arrays aligned); falsy when empty, with ``reason`` saying why.

    Attributes
    ----------
    center : (N, 2) float, pixels
        Ellipse centres ``(u, v)`` (NOT the projected circle centres: see
        :func:`runecal.detect.centers.correct_centers`).
    axes : (N, 2) float, pixels
        Semi-axes ``a >= b``.
    angle : (N,) float, rad
        Angle of the major axis from +u towards +v, in ``(-pi/2, pi/2]``.
    conic : (N, 3, 3) float
        Pixel conics, ``||C||_F = 1``, inside negative.
    residual : (N,) float, pixels
        Refined: RMS over 16 angular sectors of the gradient-weighted mean signed distance
        between the sectors' pixel tangent lines and the conic, i.e. how far the edge departs
        from an ellipse (clean rendered dots: 0.02-0.08 px). Stage 1 only: RMS distance of the
        contour pixels to the moment ellipse.
    contrast : (N,) float, grey levels
        Paper minus ink (positive for a dot of the requested polarity): the integral of the
        gradient across the edge, ``sum_i grad I_i . n_i / perimeter``.
    n_edge : (N,) int
        Edge samples used (band pixels accepted by the refinement; contour pixels otherwise).
    polarity : (N,) int
        +1 for a dark dot on light paper, -1 for a light dot on dark.
    reason : str
        Why the set is empty ('' when it is not).
    response : str
        The tone response undone in the image they were fitted in (``'linear'``, ``'srgb'``,
        ``'gamma:<g>'``; see :mod:`runecal.detect.response`), '' when not recorded (taken as
        linear). Set by the detection pipeline; kept by :meth:`subset`.
    """

    center: np.ndarray
    axes: np.ndarray
    angle: np.ndarray
    conic: np.ndarray
    residual: np.ndarray
    contrast: np.ndarray
    n_edge: np.ndarray
    polarity: np.ndarray
    reason: str = field(default="", compare=False)
    response: str = field(default="", compare=False)

    _ARRAYS = ("center", "axes", "angle", "conic", "residual", "contrast", "n_edge", "polarity")

    def __post_init__(self) -> None:
        shapes = {"center": (2,), "axes": (2,), "angle": (), "conic": (3, 3), "residual": (),
                  "contrast": (), "n_edge": (), "polarity": ()}
        n = None
        for name, tail in shapes.items():
            dt = int if name in ("n_edge", "polarity") else float
            a = np.asarray(getattr(self, name), dtype=dt)
            if a.ndim == 1 + len(tail) - 1 and len(tail) and a.size == 0:
                a = a.reshape((0,) + tail)
            if a.shape[1:] != tail:
                raise ValueError(f"Ellipses.{name} must have shape (N,)+{tail}, got {a.shape}")
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise ValueError(f"Ellipses arrays disagree in length: {name} has {a.shape[0]}, "
                                 f"expected {n}")
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return int(self.center.shape[0])

    def __bool__(self) -> bool:
        return len(self) > 0

    def subset(self, index) -> "Ellipses":
        """Candidates selected by a boolean mask or an integer index array."""
        index = np.asarray(index)
        if index.dtype == bool and index.shape != (len(self),):
            raise ValueError(f"mask must have shape ({len(self)},), got {index.shape}")
        kw = {k: getattr(self, k)[index] for k in self._ARRAYS}
        n = len(kw["center"])
        return Ellipses(**kw, reason="" if n else (self.reason or "no candidate selected"),
                        response=self.response)

    @classmethod
    def empty(cls, reason: str = "no dot candidates") -> "Ellipses":
        """An empty (falsy) set carrying ``reason``."""
        return cls(center=np.zeros((0, 2)), axes=np.zeros((0, 2)), angle=np.zeros(0),
                   conic=np.zeros((0, 3, 3)), residual=np.zeros(0), contrast=np.zeros(0),
                   n_edge=np.zeros(0, int), polarity=np.zeros(0, int), reason=reason)

    @classmethod
    def concatenate(cls, parts) -> "Ellipses":
        """Join several sets (order kept)."""
        parts = list(parts)
        if not parts:
            return cls.empty("nothing to concatenate")
        kw = {k: np.concatenate([getattr(p, k) for p in parts]) for k in cls._ARRAYS}
        reason = "" if len(kw["center"]) else "; ".join(p.reason for p in parts if p.reason)
        return cls(**kw, reason=reason)

    @classmethod
    def from_conics(cls, conic, residual, contrast, n_edge, polarity) -> "Ellipses":
        """Build from conics (centre, axes and angle derived)."""
        conic = normalize_conic(conic)
        center, axes, angle = ellipse_from_conic(conic)
        return cls(center=center, axes=axes, angle=angle, conic=conic, residual=residual,
                   contrast=contrast, n_edge=n_edge, polarity=polarity)


# ----------------------------------------------------------------------------------------------
# input handling
# ----------------------------------------------------------------------------------------------

def _gray_native(image, max_pixels: int = 100_000_000) -> np.ndarray:
    """Like :func:`as_gray` but a uint8 grey image is returned as is (no float copy)."""
    if isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 2 \
            and image.shape[0] * image.shape[1] <= max_pixels:
        return np.ascontiguousarray(image)
    return as_gray(image, max_pixels)


def estimate_noise_sigma(image, row_step: int = 16) -> float:
    """White-noise standard deviation of an image, grey levels 0-255 (Immerkaer 1996).

    The image is filtered with the mask ``[[1, -2, 1], [-2, 4, -2], [1, -2, 1]]`` (the difference
    of two Laplacians, blind to planes and ramps); for white noise of sigma ``s`` the mean
    absolute response is ``6 s sqrt(2 / pi)``. Only every ``row_step``-th row triple is filtered,
    and only those rows are converted to grey (:func:`as_gray`), so a colour or 16-bit image
    costs no full conversion (one in 16 rows of a 1280x960 image: ~0.15 ms). Edges add to it,
    so on a strongly textured image it reads high by a few grey levels.

    Returns NaN for an image smaller than 3x3.
    """
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3):
        raise ValueError(f"image must be a (H, W) or (H, W, C) numpy array, got {type(image).__name__}")
    H, W = image.shape[:2]
    if H < 3 or W < 3:
        return float("nan")
    r = np.arange(1, H - 1, max(1, int(row_step)))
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


# ----------------------------------------------------------------------------------------------
# stage 1: candidates
# ----------------------------------------------------------------------------------------------

class _LocalRange:
    """Local paper and ink levels for the threshold, computed once per image: the maximum
    (``hi``) and minimum (``lo``) over a ``block_size_px`` window of a 2x area-downscaled copy
    (which also averages the noise); ``f`` is the downscale factor (1 for tiny images)."""

    def __init__(self, gray: np.ndarray, params: EllipseParams):
        import cv2

        h, w = gray.shape
        self.shape = (h, w)
        self.f = f = 2 if min(h, w) >= 32 else 1
        small = cv2.resize(gray, (w // f, h // f), interpolation=cv2.INTER_AREA) if f > 1 else gray
        k = max(3, int(params.block_size_px) // f) | 1
        k = min(k, (2 * (min(small.shape) // 2) - 1)) if min(small.shape) < k else k
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (max(k, 3), max(k, 3)))
        self.hi = cv2.dilate(small, kernel)
        self.lo = cv2.erode(small, kernel)
        self.u8 = gray.dtype == np.uint8
        # (2x upscaling of a crop with a one-pixel margin is then exact, see _level_image)
        self.exact2 = f == 2 and h % 2 == 0 and w % 2 == 0


def _level_image(rng: _LocalRange, params: EllipseParams, sign: int, level: float,
                 box=None) -> np.ndarray:
    """Full-resolution threshold image of ``level`` (or its ``box = (u0, v0, u1, v1)`` crop,
    full-resolution pixels, end exclusive): uint8 for uint8 input (``gray < t`` / ``gray > t``
    is then the exact integer form of the float comparison), float32 otherwise."""
    import cv2

    h, w = rng.shape
    off = float(params.threshold_offset)
    if rng.u8:
        # t = ceil(lo + level (hi - lo)) = lo + ceil(level r) (dark), hi - ceil(level r)
        # (light), exact for the dyadic levels used; where the local range r is too small
        # nothing is ink: t = 0 (dark) / 255 (light), a level no pixel passes
        r = cv2.subtract(rng.hi, rng.lo)
        lut = np.ceil(np.float32(level) * np.arange(256, dtype=np.float32)).astype(np.uint8)
        stepv = cv2.LUT(r, lut)
        live = cv2.compare(r, np.full_like(r, min(int(np.floor(2 * off)), 255)), cv2.CMP_GT) \
            if 2 * off < 255 else np.zeros_like(r)
        if sign > 0:
            t = cv2.bitwise_and(cv2.add(rng.lo, stepv), live)
        else:
            t = cv2.bitwise_or(cv2.subtract(rng.hi, stepv), cv2.bitwise_not(live))
    else:
        hi = rng.hi.astype(np.float32)
        lo = rng.lo.astype(np.float32)
        t = (lo + level * (hi - lo)) if sign > 0 else (hi - level * (hi - lo))
        t[(hi - lo) <= 2.0 * off] = np.float32(-1e6 if sign > 0 else 1e6)
    if rng.f == 1:
        return t if box is None else t[box[1]:box[3], box[0]:box[2]]
    if box is None or not rng.exact2:
        full = cv2.resize(t, (w, h), interpolation=cv2.INTER_LINEAR)
        return full if box is None else full[box[1]:box[3], box[0]:box[2]]
    # crop of the small image with a one-pixel margin, upscaled 2x: bit-identical to the
    # same crop of the full upscale (the bilinear weights of an exact 2x are periodic)
    u0, v0, u1, v1 = box
    su0, sv0 = max(u0 // 2 - 1, 0), max(v0 // 2 - 1, 0)
    su1, sv1 = min((u1 + 1) // 2 + 1, t.shape[1]), min((v1 + 1) // 2 + 1, t.shape[0])
    up = cv2.resize(t[sv0:sv1, su0:su1], (2 * (su1 - su0), 2 * (sv1 - sv0)),
                    interpolation=cv2.INTER_LINEAR)
    return up[v0 - 2 * sv0:v1 - 2 * sv0, u0 - 2 * su0:u1 - 2 * su0]


def _threshold(gray: np.ndarray, params: EllipseParams, sign: int, level: float = 0.5,
               rng: _LocalRange | None = None) -> np.ndarray:
    """Binary uint8 mask (255 = ink) from a local mid-level threshold ([1] sec. 2.1).

    The local paper and ink levels are the maximum and minimum over a ``block_size_px``
    window, taken on a 2x area-downscaled copy (which also averages the noise) and upscaled
    bilinearly; a pixel is ink when it is darker (``sign > 0``) or lighter than the mid-level
    and the local range exceeds ``2 * threshold_offset``. Unlike a local mean, the mid-level
    does not move towards the paper where ink is dense, so the 50 % contour stays at the true
    edge and the gaps between packed dots stay open under tilt.
    """
    import cv2

    rng = rng if rng is not None else _LocalRange(gray, params)
    t = _level_image(rng, params, sign, level)
    g = gray if rng.u8 else gray.astype(np.float32)
    return cv2.compare(g, t, cv2.CMP_LT if sign > 0 else cv2.CMP_GT)


def _nearest_index(ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(M,) int: index of the nearest row of ``ref`` ((N, 2), N >= 1) to each row of ``q`` ((M, 2)).

    Exhaustive in blocks of about 1e6 distances (no tree to build or import for the few
    queries of the split pass); the lowest index wins a tie."""
    out = np.empty(len(q), np.intp)
    step = max(1, 1_000_000 // max(len(ref), 1))
    for a in range(0, len(q), step):
        d = ((q[a:a + step, None, :] - ref[None, :, :]) ** 2).sum(-1)
        out[a:a + step] = d.argmin(1)
    return out


def _candidates(gray: np.ndarray, params: EllipseParams, sign: int,
                rng: _LocalRange | None = None) -> Ellipses:
    """Stage 1 for one polarity: mid-level blobs, then a deeper-threshold pass for the dots that
    merged with a neighbour at the mid-level (packed dots under steep tilt) and were rejected
    as non-elliptical; its new blobs not already inside a first-pass ellipse are added.

    The deeper level's ink is a subset of the mid-level's, so each of its blobs lies inside
    one mid-level blob: the split pass is run only inside the mid-level blobs that were
    rejected (masked to them, on the crop that holds them)."""
    import cv2

    rng = rng if rng is not None else _LocalRange(gray, params)
    binary = _threshold(gray, params, sign, 0.5, rng)
    contours, hier = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    first, rejected = _candidates_from(contours, hier, gray.shape, params, sign, 0.0)
    if not rejected:
        return first
    h, w = gray.shape
    boxes = np.array([cv2.boundingRect(contours[i]) for i in rejected])
    u0, v0 = max(int(boxes[:, 0].min()) - 1, 0), max(int(boxes[:, 1].min()) - 1, 0)
    u1 = min(int((boxes[:, 0] + boxes[:, 2]).max()) + 1, w)
    v1 = min(int((boxes[:, 1] + boxes[:, 3]).max()) + 1, h)
    mask = np.zeros((v1 - v0, u1 - u0), np.uint8)
    for i in rejected:  # one by one: filled together, nested contours would cancel out
        # (a one-contour list: drawContours converts the whole list it is given at every
        # call, quadratic in the number of contours of a noisy image)
        cv2.drawContours(mask, (contours[i],), 0, 255, -1, offset=(-u0, -v0))
    t = _level_image(rng, params, sign, _SPLIT_LEVEL, (u0, v0, u1, v1))
    g = gray[v0:v1, u0:u1]
    b2 = cv2.compare(g if rng.u8 else g.astype(np.float32), t,
                     cv2.CMP_LT if sign > 0 else cv2.CMP_GT)
    b2 = cv2.bitwise_and(b2, mask)
    c2, h2 = cv2.findContours(b2, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE, offset=(u0, v0))
    second, _ = _candidates_from(c2, h2, gray.shape, params, sign, _SPLIT_GROW)
    if not second:
        return first
    if first:
        # drop second-pass blobs whose centre lies inside a first-pass ellipse (the nearest
        # first-pass centre's; brute force in blocks of ~1e6 pairs: the split pass adds few blobs)
        j = _nearest_index(first.center, second.center)
        qh = np.concatenate([second.center, np.ones((len(second), 1))], 1)
        inside = np.einsum("ni,nij,nj->n", qh, first.conic[j], qh) < 0
        second = second.subset(~inside)
        if not second:
            return first
        return Ellipses.concatenate([first, second])
    return second


#: Level (fraction of the local ink-to-paper range above the ink) of the split pass, and the
#: outward offset (pixels) of its 75 %-ink contour from the 50 % edge for a ~0.65 px edge
#: sigma (0.67 sigma), added back to its moment axes.
_SPLIT_LEVEL = 0.25
_SPLIT_GROW = 0.45


def _contour_moments(pts: np.ndarray, grp: np.ndarray, n: int):
    """``m00, m10, m01, m20, m11, m02`` of closed polygons (Green's theorem, as
    ``cv2.moments`` of a contour, orientation-free).

    ``pts`` (P, 2) float vertices of all polygons in order, ``grp`` (P,) sorted polygon index.
    """
    x, y = pts[:, 0], pts[:, 1]
    nxt = np.arange(1, len(pts) + 1)
    last = np.flatnonzero(np.r_[grp[1:] != grp[:-1], True])
    first = np.r_[0, last[:-1] + 1]
    nxt[last] = first
    x1, y1 = x[nxt], y[nxt]
    a = x * y1 - x1 * y
    xs, ys = x + x1, y + y1
    m00 = np.bincount(grp, a, n) / 2
    m10 = np.bincount(grp, a * xs, n) / 6
    m01 = np.bincount(grp, a * ys, n) / 6
    m20 = np.bincount(grp, a * (x * x + x * x1 + x1 * x1), n) / 12
    m11 = np.bincount(grp, a * (xs * ys + x * y + x1 * y1), n) / 24
    m02 = np.bincount(grp, a * (y * y + y * y1 + y1 * y1), n) / 12
    sgn = np.where(m00 < 0, -1.0, 1.0)
    return tuple(v * sgn for v in (m00, m10, m01, m20, m11, m02))


def _contour_residual_numpy(P, n_k, cu, cv_, M00, M01, M11):
    """RMS Sampson distance of each contour's pixels ``P`` (float, the ``n_k[k]`` of contour k
    in turn) to its centred ellipse ``q^T M q = 1``, ``|d|`` capped at 1e6 (see
    :func:`_candidates_from`)."""
    grp = np.repeat(np.arange(len(n_k)), n_k)
    with np.errstate(all="ignore"):
        x = P[:, 0] - cu[grp]
        y = P[:, 1] - cv_[grp]
        mx = M00[grp] * x + M01[grp] * y
        my = M01[grp] * x + M11[grp] * y
        d = (x * mx + y * my - 1.0) / np.maximum(2 * np.sqrt(mx * mx + my * my), 1e-300)
        d = np.where(np.isfinite(d), np.minimum(np.abs(d), 1e6), 1e6)
        return np.sqrt(np.bincount(grp, d * d, len(n_k)) / n_k)


def _candidates_at(gray: np.ndarray, params: EllipseParams, sign: int, level: float,
                   grow: float) -> Ellipses:
    """Stage 1 for one polarity and one threshold level over the whole image."""
    import cv2

    binary = _threshold(gray, params, sign, level)
    contours, hier = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    return _candidates_from(contours, hier, gray.shape, params, sign, grow)[0]


def _candidates_from(contours, hier, shape, params: EllipseParams, sign: int, grow: float):
    """Contours -> moment ellipses -> filters.

    Returns the candidates and the indices of the outer contours of a plausible length
    that did not become one (where the split pass looks)."""
    h, w = shape
    if not contours:
        return Ellipses.empty("no ink regions after thresholding"), []
    outer = hier[0][:, 3] < 0
    # a contour of an ellipse with semi-axes a >= b has ~ 4 * 0.9 * (a + b) >= 7 b pixels
    lmin = max(5, int(4 * params.min_axis_px))
    lmax = int(2 * np.pi * params.max_axis_px * 1.5) + 8
    lens = np.fromiter((len(c) for c in contours), int, len(contours))
    plausible = outer & (lens >= lmin)
    keep = np.flatnonzero(plausible & (lens <= lmax))
    if len(keep) > params.max_candidates:
        keep = keep[np.argsort(-lens[keep], kind="stable")[: params.max_candidates]]
    accepted = np.zeros(len(contours), bool)

    def rejected():
        return list(np.flatnonzero(plausible & ~accepted))

    if len(keep) == 0:
        return Ellipses.empty("no contour of a plausible dot size"), rejected()
    n_k = lens[keep]
    Pi = np.concatenate([contours[i].reshape(-1, 2) for i in keep])
    # the compiled moments and residuals (runecal/detect/_bandfit.c) when available, else
    # numpy: the same sums in the same order, identical results
    mom = _bandnative.contour_moments(n_k, Pi) if Pi.dtype == np.int32 else None
    if mom is not None:
        m00, m10, m01, m20, m11, m02 = mom.T
    else:
        P = Pi.astype(float)
        m00, m10, m01, m20, m11, m02 = _contour_moments(P, np.repeat(np.arange(len(keep)), n_k),
                                                        len(keep))
    good = m00 > 0
    m00s = np.where(good, m00, 1.0)
    cu, cv_ = m10 / m00s, m01 / m00s
    # central second moments of the polygon region -> covariance of a filled ellipse
    # (covariance of a uniform ellipse with semi-axes a, b is diag(a^2, b^2) / 4)
    suu = m20 / m00s - cu * cu
    suv = m11 / m00s - cu * cv_
    svv = m02 / m00s - cv_ * cv_
    tr = suu + svv
    disc = np.sqrt(np.maximum(((suu - svv) / 2) ** 2 + suv ** 2, 0))
    l1, l2 = tr / 2 + disc, tr / 2 - disc
    good &= l2 > 0
    # the contour runs through the centres of the boundary pixels, half a pixel inside the
    # region's true boundary: add it back
    a = 2 * np.sqrt(np.maximum(l1, 0)) + 0.5 + grow
    b = 2 * np.sqrt(np.maximum(l2, 0)) + 0.5 + grow
    ang = 0.5 * np.arctan2(2 * suv, suu - svv)
    good &= (b >= params.min_axis_px) & (a <= params.max_axis_px)
    good &= b >= params.min_axis_ratio * a
    # whole ellipse (plus the refinement band) inside the image
    ex = np.sqrt((a * np.cos(ang)) ** 2 + (b * np.sin(ang)) ** 2) + params.band_px + 2
    ey = np.sqrt((a * np.sin(ang)) ** 2 + (b * np.cos(ang)) ** 2) + params.band_px + 2
    good &= (cu - ex >= 0) & (cu + ex <= w - 1) & (cv_ - ey >= 0) & (cv_ + ey <= h - 1)
    # contour residual: RMS Sampson distance of the contour pixels (shifted outwards by the
    # half pixel added above, approximately, by comparing against the ellipse shrunk by 0.5):
    # in centred form, Q = x^T M x - 1, grad Q = 2 M x, M = Rot diag(1/a'^2, 1/b'^2) Rot^T
    ai, bi = np.maximum(a - 0.5, 0.25), np.maximum(b - 0.5, 0.25)
    c, s_ = np.cos(ang), np.sin(ang)
    with np.errstate(all="ignore"):
        M00 = c * c / ai ** 2 + s_ * s_ / bi ** 2
        M01 = c * s_ * (1 / ai ** 2 - 1 / bi ** 2)
        M11 = s_ * s_ / ai ** 2 + c * c / bi ** 2
    res = _bandnative.contour_residual(n_k, Pi, cu, cv_, M00, M01, M11) \
        if mom is not None else None
    if res is None:
        res = _contour_residual_numpy(P, n_k, cu, cv_, M00, M01, M11)
    sel = np.flatnonzero(good & (res <= params.max_contour_residual_px))
    accepted[keep[sel]] = True
    if len(sel) == 0:
        why = "no contour passed the size, axis-ratio and border filters" if not good.any() \
            else "no contour is elliptical within max_contour_residual_px"
        return Ellipses.empty(why), rejected()
    center = np.stack([cu[sel], cv_[sel]], -1)
    axes = np.stack([a[sel], b[sel]], -1)
    angle = ang[sel]
    C = conic_from_ellipse(center, axes, angle)
    angle = np.where(angle <= -np.pi / 2, angle + np.pi, angle)
    return (Ellipses(center=center, axes=axes, angle=angle, conic=C, residual=res[sel],
                     contrast=np.full(len(sel), np.nan), n_edge=n_k[sel],
                     polarity=np.full(len(sel), sign, int)), rejected())


# ----------------------------------------------------------------------------------------------
# stage 2: dual-conic refinement
# ----------------------------------------------------------------------------------------------

def _scharr_at(gray: np.ndarray, i: np.ndarray) -> np.ndarray:
    """Scharr gradient (S, 2) float, grey levels per pixel (``d/du, d/dv``, the 3x3 kernel
    normalised by 1/32), at the flat pixel indices ``i`` (S,) of ``gray`` (one pixel of
    margin assumed): eight gathers of the neighbours, no image-wide filter."""
    w = gray.shape[1]
    g = gray.ravel()
    dt = np.int32 if gray.dtype == np.uint8 else np.float64

    def at(o):
        return g[i + o].astype(dt)

    p00, p01, p02 = at(-w - 1), at(-w), at(-w + 1)
    p10, p12 = at(-1), at(1)
    p20, p21, p22 = at(w - 1), at(w), at(w + 1)
    a = p22 - p00
    b = p02 - p20
    out = np.empty((len(i), 2))
    out[:, 0] = 3 * (a + b) + 10 * (p12 - p10)
    out[:, 1] = 3 * (a - b) + 10 * (p21 - p01)
    out *= 1.0 / 32.0
    return out


def _band_samples(gray: np.ndarray, conic: np.ndarray, band: float, return_index: bool = False,
                  gradient: bool = True):
    """Pixels within ``band`` of each conic, with Scharr gradients (flat, grouped by conic).

    Returns ``group (S,), xy (S, 2) float px, grad (S, 2) grey/px, dist (S,) px`` (Sampson
    distance to the conic, negative inside), ``normal (S, 2)`` (unit normal of the conic at
    the pixel) and, with ``return_index``, the flat pixel index ``(S,) int``; or None when no
    conic is usable. Samples are in conic order, then row-major within the conic's box.
    ``grad`` is None when ``gradient`` is False.

    Runs the compiled enumerator (``runecal/detect/_bandfit.c``) when it is available, else
    :func:`_band_samples_numpy`, the reference (same samples; values equal up to rounding).
    """
    out = _bandnative.band_samples(gray, conic, band, gradient=gradient)
    if out is None:
        return _band_samples_numpy(gray, conic, band, return_index, gradient)
    smp = out[0]
    if smp is None:
        return None
    res = (smp["group"], smp["xy"], smp["grad"] if gradient else None, smp["dist"],
           smp["normal"])
    return res + (smp["index"],) if return_index else res


def _band_samples_numpy(gray: np.ndarray, conic: np.ndarray, band: float,
                        return_index: bool = False, gradient: bool = True):
    """numpy implementation of :func:`_band_samples` (the reference of the compiled kernel)."""
    h, w = gray.shape
    center, axes, angle = ellipse_from_conic(conic)
    n = len(conic)
    a, b = axes[:, 0], axes[:, 1]
    ex = np.sqrt((a * np.cos(angle)) ** 2 + (b * np.sin(angle)) ** 2) + band + 1
    ey = np.sqrt((a * np.sin(angle)) ** 2 + (b * np.cos(angle)) ** 2) + band + 1
    ok = np.isfinite(ex + ey + center.sum(1))
    u0 = np.where(ok, np.floor(center[:, 0] - ex), 1).astype(int)
    u1 = np.where(ok, np.ceil(center[:, 0] + ex), 1).astype(int)
    v0 = np.where(ok, np.floor(center[:, 1] - ey), 1).astype(int)
    v1 = np.where(ok, np.ceil(center[:, 1] + ey), 1).astype(int)
    # clip to the interior (the 3x3 gradient needs one pixel of margin)
    u0, v0 = np.maximum(u0, 1), np.maximum(v0, 1)
    u1, v1 = np.minimum(u1, w - 2), np.minimum(v1, h - 2)
    bw = np.where(ok, np.maximum(u1 - u0 + 1, 0), 0)
    bh = np.where(ok, np.maximum(v1 - v0 + 1, 0), 0)
    cnt = bw * bh
    total = int(cnt.sum())
    if total == 0:
        return None
    # Sampson distance to the current conic in centred form: Q(q) = (q-q0)^T M (q-q0) + k,
    # grad Q = 2 M (q - q0), negative inside
    Cn = normalize_conic(conic)
    cc = np.where(ok[:, None], center, 0.0)
    k = Cn[:, 2, 2] + Cn[:, 0, 2] * cc[:, 0] + Cn[:, 1, 2] * cc[:, 1]
    m00, m01, m11 = Cn[:, 0, 0].copy(), Cn[:, 0, 1].copy(), Cn[:, 1, 1].copy()
    bwm, bhm = int(bw.max()), int(bh.max())
    if n * bwm * bhm <= 2 * total + 4096:
        # boxes of similar size: one padded (n, bh, bw) grid, broadcast per conic
        col = np.arange(bwm)
        row = np.arange(bhm)
        x = (u0 - cc[:, 0])[:, None, None] + col[None, None, :]
        y = (v0 - cc[:, 1])[:, None, None] + row[None, :, None]
        c00, c01, c11 = m00[:, None, None], m01[:, None, None], m11[:, None, None]
        mx = c00 * x + c01 * y
        my = c01 * x + c11 * y
        gn = np.sqrt(mx * mx + my * my)
        dist = (x * mx + y * my + k[:, None, None]) / np.maximum(2 * gn, 1e-300)
        keep = np.abs(dist) <= band
        keep &= col[None, None, :] < bw[:, None, None]
        keep &= row[None, :, None] < bh[:, None, None]
        grp, ri, ci = np.nonzero(keep)
        dist, gn = dist[keep], np.maximum(gn[keep], 1e-300)
        normal = np.stack([mx[keep] / gn, my[keep] / gn], -1)
        xy = np.empty((len(grp), 2))
        xy[:, 0] = u0[grp] + ci
        xy[:, 1] = v0[grp] + ri
    else:
        # very different box sizes: flat enumeration of every box pixel
        grp = np.repeat(np.arange(n), cnt)
        start = np.cumsum(cnt) - cnt
        loc = (np.arange(total) - start[grp]).astype(float)
        bwg = bw[grp].astype(float)
        dv_i = np.floor((loc + 0.5) / bwg)  # exact: loc < 2^52, row index = loc // bw
        du_i = loc - dv_i * bwg
        x = (u0 - cc[:, 0])[grp] + du_i  # u - u_c
        y = (v0 - cc[:, 1])[grp] + dv_i  # v - v_c
        c01 = m01[grp]
        mx = m00[grp] * x + c01 * y
        my = c01 * x + m11[grp] * y
        gn = np.sqrt(mx * mx + my * my)
        dist = (x * mx + y * my + k[grp]) / np.maximum(2 * gn, 1e-300)
        sel = np.flatnonzero(np.abs(dist) <= band)
        grp, dist, gn = grp[sel], dist[sel], np.maximum(gn[sel], 1e-300)
        normal = np.stack([mx[sel] / gn, my[sel] / gn], -1)
        xy = np.empty((len(sel), 2))
        xy[:, 0] = x[sel] + cc[:, 0].copy()[grp]
        xy[:, 1] = y[sel] + cc[:, 1].copy()[grp]
    i = (xy[:, 1] * w + xy[:, 0] + 0.5).astype(np.intp)
    grad = _scharr_at(gray, i) if gradient else None
    if return_index:
        return grp, xy, grad, dist, normal, i
    return grp, xy, grad, dist, normal


def _refine_core(group, xy, grad, normal, n, center, axes, polarity, params, perimeter):
    """One dual-conic pass over prepared samples (any pixel frame). Returns
    ``conic (n,3,3), residual (n,), contrast (n,), n_edge (n,)``.

    This (after :func:`_band_samples_numpy`) is the reference of the compiled pass
    ``runecal_bandfit_refine`` (``runecal/detect/_bandfit.c``) that
    :func:`refine_ellipses_aligned` runs when it is available."""
    pol = polarity.astype(float)[group]
    gu, gv = grad[:, 0], grad[:, 1]
    gmag = np.sqrt(gu * gu + gv * gv)
    # projection of the gradient on the own outward normal, signed by polarity:
    # positive for the candidate's own edge
    gproj = (gu * normal[:, 0] + gv * normal[:, 1]) * pol
    contrast = np.bincount(group, gproj, n) / np.maximum(perimeter, 1e-9)
    cos_max = np.cos(np.radians(params.max_gradient_angle_deg))
    use = np.flatnonzero((gproj > cos_max * gmag) & (gmag > 0))
    g2 = group[use]
    gm = gmag[use]
    nrm = np.empty((len(use), 2))
    nrm[:, 0] = gu[use] / gm
    nrm[:, 1] = gv[use] / gm
    xyu = xy[use]
    wgt = gm * gm  # residual variance ~ 1/|grad|^2 -> weight |grad|^2
    C, dist = fit_dual_conics(g2, xyu, nrm, wgt, n, center, np.maximum(axes[:, 0], 1.0))
    n_edge = np.bincount(g2, minlength=n)
    # residual: departure of the edge from the conic, per angular sector (see Ellipses)
    ctr, _, _ = ellipse_from_conic(C)
    ctr = np.where(np.isfinite(ctr), ctr, center)
    ru = xyu[:, 0] - ctr[:, 0].copy()[g2]
    rv = xyu[:, 1] - ctr[:, 1].copy()[g2]
    sector = ((np.arctan2(rv, ru) + np.pi) * (16 / (2 * np.pi))).astype(int) % 16
    key = g2 * 16 + sector
    dd = np.where(np.isfinite(dist), dist, 0.0)
    sw = np.bincount(key, wgt, n * 16)
    sd = np.bincount(key, wgt * dd, n * 16)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_d = np.where(sw > 0, sd / sw, np.nan).reshape(n, 16)
    fin = np.isfinite(mean_d)
    nb = fin.sum(1)
    residual = np.sqrt(np.where(fin, mean_d, 0.0) ** 2 @ np.ones(16) / np.maximum(nb, 1))
    residual = np.where(nb >= 8, residual, np.nan)
    return C, residual, contrast, n_edge


# ----------------------------------------------------------------------------------------------
# stage 2b: blurred-edge intensity model (Gauss-Newton), the accurate centre
# ----------------------------------------------------------------------------------------------

#: Unknowns of the edge model per dot: centre (2), centred quadratic form M (3), paper level,
#: step height, edge sigma, paper gradient (2).
_NP = 10

#: First Gauss-Newton iteration with Huber weights (earlier ones would down-weight the edge
#: pixels of a still misplaced edge and slow convergence).
_ROBUST_FROM = 1

#: First iteration after which a converged dot may stop (see fit_edge_model, tol_px).
_FREEZE_FROM = 1


def _edge_distance(x, y, m00, m01, m11):
    """Signed distance (px, negative inside) of centred points to the ellipse
    ``q^T M q = 1``: ``(f - 1) / |grad f|`` with ``f = sqrt(q^T M q)``.

    Exact for circles; for ellipses its error is second order in the distance and point
    symmetric, so it does not move the centre.
    """
    mx = m00 * x + m01 * y
    my = m01 * x + m11 * y
    f = np.sqrt(np.maximum(x * mx + y * my, 0.0))
    g = np.sqrt(mx * mx + my * my)
    return np.where(g > 1e-12, (f - 1.0) * f / np.maximum(g, 1e-12),
                    -1.0 / np.sqrt(np.maximum(m00 + m11, 1e-12)))


def _nested(center, axes, polarity):
    """(N,) bool: a candidate whose centre lies inside another candidate's ellipse (or the
    other's inside it), e.g. the ring edges of a concentric marker. Such edges are fitted
    without the neighbour model (their filled-ellipse images would contradict each other)."""
    from scipy.spatial import cKDTree

    n = len(center)
    out = np.zeros(n, bool)
    if n < 2:
        return out
    pairs = cKDTree(center).query_pairs(float(np.max(axes[:, 0])), output_type="ndarray")
    if len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        d = np.linalg.norm(center[i] - center[j], axis=1)
        nest = d < np.maximum(axes[i, 1], axes[j, 1])
        out[i[nest]] = True
        out[j[nest]] = True
    return out


def _dup_pairs(pixel, flat, keep):
    """Ordered pairs ``(receiver, source)`` of flat padded-sample indices that share a pixel.

    ``pixel`` (S,) is each sample's pixel identity, ``flat`` (S,) its index in the padded
    ``(n, m)`` layout, ``keep`` (S,) bool the samples that take part in the neighbour model.
    A pixel seen by k dots gives k (k - 1) pairs; k is 2-3 in the gaps between dots.
    """
    pixel = np.asarray(pixel)
    empty = np.zeros(0, np.intp)
    order = np.argsort(pixel, kind="stable")
    ps = pixel[order]
    if len(ps) < 2:
        return empty, empty
    same = ps[1:] == ps[:-1]
    dup = np.zeros(len(ps), bool)
    dup[1:] |= same
    dup[:-1] |= same
    sel = order[dup & keep[order]]  # kept duplicated samples, sorted by pixel
    if len(sel) < 2:
        return empty, empty
    p2 = pixel[sel]
    first = np.ones(len(sel), bool)
    first[1:] = p2[1:] != p2[:-1]
    rid = np.cumsum(first) - 1
    rs = np.flatnonzero(first)
    rl = np.diff(np.append(rs, len(sel)))
    loc = np.arange(len(sel)) - rs[rid]
    L = rl[rid]
    recv, src = [], []
    for o in range(1, int(rl.max())):
        i = np.flatnonzero(o < L)
        recv.append(i)
        src.append(rs[rid[i]] + (loc[i] + o) % L[i])
    if not recv:
        return empty, empty
    f = flat[sel]
    return f[np.concatenate(recv)], f[np.concatenate(src)]


def _edge_terms(x, y, m00, m01, m11):
    """``d, mx, my, 1/|M q|, f`` of :func:`_edge_distance` (shared with the Jacobian)."""
    mx = m00 * x + m01 * y
    my = m01 * x + m11 * y
    f = np.sqrt(np.maximum(x * mx + y * my, 0.0))
    g = np.sqrt(mx * mx + my * my)
    inv_g = 1.0 / np.maximum(g, 1e-12)
    d = np.where(g > 1e-12, (f - 1.0) * f * inv_g, -1.0 / np.sqrt(np.maximum(m00 + m11, 1e-12)))
    return d, mx, my, inv_g, f


def fit_edge_model(group, xy, value, n, center, axes, angle, polarity, pixel=None,
                   iterations: int = 3, sigma0: float = 0.8, tol_px: float = 1e-3):
    """Fit a blurred filled ellipse to the pixel values around each dot (Gauss-Newton).

    Model of pixel ``q`` near dot ``i`` (grey levels):
    ``I(q) = P_i + g_i . (q - c_ref) - A_i Phi(-d_i(q) / s_i) - O(q)``, with ``d_i`` the signed
    distance to the ellipse (centre ``c_i``, centred quadratic form ``M_i``), ``Phi`` the unit
    normal CDF (a step blurred by a Gaussian PSF and the pixel box, ``s_i`` the combined
    sigma), ``P_i`` the paper level, ``g_i`` its local gradient (illumination), ``A_i`` the
    step (negative for light dots) and ``O(q)`` the modelled ink of the *other* candidates
    that reach the pixel (their own current fits), so that a neighbour's blurred edge is
    explained rather than absorbed into this dot's edge. This is the maximum-likelihood
    estimate under white noise; it reaches the Cramer-Rao bound of the edge (see
    scripts/bench_ellipses.py) where the dual-conic fit [2] carries a pixel-phase bias of
    ~0.01 px. Huber weights (3 robust sigmas) limit unmodelled clutter.

    Implementation: the samples are laid out as an ``(n, m)`` array (``m`` the largest
    sample count, zero-weight padding), so every per-dot parameter broadcasts as an
    ``(n, 1)`` column and the normal equations of all dots are one batched product of the
    weighted ``(n, 11, m)`` Jacobian-and-residual block. The neighbour term only concerns
    pixels shared by several dots' bands; it is a sum over precomputed pairs of them. A dot
    stops iterating once a robust step has moved its centre by less than ``tol_px``; its
    residual and weights are those of its last evaluation (before that last sub-``tol_px``
    step); the dots still moving after ``iterations`` are evaluated once more at their final
    parameters.

    Parameters
    ----------
    group : (S,) int, sorted ascending
        Dot index of each sample.
    xy : (S, 2) float, pixels
        Sample positions (pixel centres; may be undistorted positions, see
        :func:`runecal.detect.centers.relocalize`).
    value : (S,) float, grey levels
    n : int
        Number of dots.
    center, axes, angle : (n, 2), (n, 2), (n,) float
        Initial ellipses (within ~0.3 px).
    polarity : (n,) int
        +1 dark dots, -1 light dots (sign of the initial step).
    pixel : (S,) int, optional
        Pixel identity of each sample (e.g. flat index); enables the neighbour model.
    iterations : int
        Largest number of Gauss-Newton iterations.
    sigma0 : float, pixels
        Initial edge sigma.
    tol_px : float, pixels, default 1e-3
        A dot whose centre step (from the second iteration on, once the Huber weights are
        in use) is below this is converged and frozen; the steps that follow such a step are
        ~5x smaller still (reports/ellipses.md). 0 runs every dot for ``iterations``.

    Returns
    -------
    conic : (n, 3, 3) float
        Normalised conics (NaN where the fit failed).
    contrast : (n,) float, grey levels
        ``A_i * polarity_i``.
    sigma : (n,) float, pixels
        Edge sigma ``s_i``.
    residual : (n,) float, pixels
        RMS over 16 angular sectors of the sector's mean edge offset implied by the
        intensity residuals (``sum J_d r / sum J_d^2``): how far the edge departs from the
        fitted ellipse. NaN with fewer than 8 populated sectors.
    n_used : (n,) int
        Samples with non-zero weight.
    """
    if _native.available():  # the compiled kernel of the same algorithm (runecal/detect/_edgefit.c)
        out = _native.fit_edge_model_native(group, xy, value, n, center, axes, angle, polarity,
                                            pixel=pixel, iterations=iterations, sigma0=sigma0,
                                            tol_px=tol_px)
        if out is not None:
            return out
    return _fit_edge_model_numpy(group, xy, value, n, center, axes, angle, polarity, pixel=pixel,
                                 iterations=iterations, sigma0=sigma0, tol_px=tol_px)


def _fit_edge_model_numpy(group, xy, value, n, center, axes, angle, polarity, pixel=None,
                          iterations: int = 3, sigma0: float = 0.8, tol_px: float = 1e-3):
    """numpy implementation of :func:`fit_edge_model` (the reference of the compiled kernel)."""
    from scipy.special import ndtr

    group = np.asarray(group, np.intp)
    S = len(group)
    n = int(n)
    pol = np.asarray(polarity, float)
    center = np.asarray(center, float).reshape(n, 2)
    axes = np.asarray(axes, float).reshape(n, 2)
    ang = np.asarray(angle, float).reshape(n)
    a, b = axes[:, 0], axes[:, 1]
    c, s_ = np.cos(ang), np.sin(ang)
    # M = Rot diag(1/a^2, 1/b^2) Rot^T
    th = np.empty((n, _NP))
    th[:, 0:2] = center
    th[:, 2] = c * c / a ** 2 + s_ * s_ / b ** 2
    th[:, 3] = c * s_ * (1 / a ** 2 - 1 / b ** 2)
    th[:, 4] = s_ * s_ / a ** 2 + c * c / b ** 2
    th[:, 7] = sigma0
    th[:, 8:10] = 0.0
    counts = np.bincount(group, minlength=n)[:n]
    # padded (n, m) layout: sample k of dot i at [i, k]; du, dv relative to the start centre
    m = max(int(counts.max()) if n else 1, 1)
    starts = np.cumsum(counts) - counts
    flat = group * m + (np.arange(S) - starts[group])
    DU = np.zeros(n * m)
    DV = np.zeros(n * m)
    VAL = np.zeros(n * m)
    VALID = np.zeros(n * m)
    DU[flat] = xy[:, 0] - center[group, 0]
    DV[flat] = xy[:, 1] - center[group, 1]
    VAL[flat] = value
    VALID[flat] = 1.0
    DU, DV, VAL, VALID = (z.reshape(n, m) for z in (DU, DV, VAL, VALID))
    vb = VALID > 0
    # initial levels: paper outside, ink inside
    d0 = _edge_terms(DU, DV, th[:, 2:3], th[:, 3:4], th[:, 4:5])[0]
    out_m = (d0 > 1.2) & vb
    in_m = (d0 < -0.8) & vb
    cnt_o, cnt_i = out_m.sum(1), in_m.sum(1)
    P = (VAL * out_m).sum(1) / np.maximum(cnt_o, 1)
    Ink = (VAL * in_m).sum(1) / np.maximum(cnt_i, 1)
    vmin = np.where(vb, VAL * pol[:, None], np.inf).min(1)
    th[:, 5] = P
    th[:, 6] = P - np.where(cnt_i > 0, Ink, vmin * pol)
    ok = counts >= 3 * _NP
    use_nb = pixel is not None and n > 1
    if use_nb:
        nested = _nested(center, axes, polarity)
        recv, src = _dup_pairs(pixel, flat, ~nested[group])
        use_nb = len(recv) > 0
        own_all = np.zeros((n, m))
    W = VALID.copy()  # weights of each dot's last evaluation
    R = np.zeros((n, m))  # residuals of each dot's last evaluation
    JD = np.zeros((n, m))  # d model / d edge offset, ditto
    eye = np.eye(_NP)
    lam = 1e-3
    act = np.flatnonzero(ok)
    # one Jacobian block for all iterations (fresh large arrays cost page faults)
    K_all = np.empty((len(act), _NP + 1, m))
    for it in range(int(iterations)):
        na = len(act)
        if na == 0:
            break
        # rows of the dots still iterating (views while all of them are)
        rows = slice(None) if na == n else act
        t = th[rows]
        du, dv, vl = DU[rows], DV[rows], VALID[rows]
        x = du - (t[:, 0:1] - center[rows, 0:1])
        y = dv - (t[:, 1:2] - center[rows, 1:2])
        m00, m01, m11 = t[:, 2:3], t[:, 3:4], t[:, 4:5]
        d, mx, my, inv_g, f = _edge_terms(x, y, m00, m01, m11)
        sg = np.maximum(t[:, 7:8], 0.05)
        A = t[:, 6:7]
        z = d * (-1.0 / sg)
        cov = ndtr(z)
        dIdd = np.exp(-0.5 * z * z)
        dIdd *= A / (sg * np.sqrt(2 * np.pi))  # dI/dd = A phi(z) / s
        r = VAL[rows] - (t[:, 5:6] + t[:, 8:9] * du + t[:, 9:10] * dv)
        r += A * cov
        if use_nb:
            own_all[rows] = A * cov
            r += np.bincount(recv, own_all.ravel()[src], n * m).reshape(n, m)[rows]
        # robust scale per dot (after the first pass; mean |r| of a normal = 0.8 sigma) and
        # Huber weights at 3 sigma
        if it >= _ROBUST_FROM:
            ar = np.abs(r)
            k = 3.0 * np.maximum(1.25 * (ar * vl).sum(1) / np.maximum(counts[rows], 1), 0.5)[:, None]
            w = np.minimum(k / np.maximum(ar, 1e-12), 1.0)
            w *= vl
            W[rows] = w
            rw = np.sqrt(w)
        else:
            rw = vl
        R[rows] = r
        JD[rows] = dIdd
        # weighted Jacobian rows (times sqrt w) and residual, (na, 11, m). Of
        # d = (F - sqrt F) / G, F = q^T M q, G = |M q|, analytically:
        # dd = ((1 - 1 / (2 sqrt F)) dF - d dG) / G, dG = (mx dmx + my dmy) / G
        dw = dIdd * rw
        c1 = (1.0 - 0.5 / np.maximum(f, 1e-6)) * inv_g
        c1 *= dw
        c2 = d * inv_g
        c2 *= inv_g
        c2 *= dw
        c1x, c1y = c1 * x, c1 * y
        aa = c1x - c2 * mx
        bb = c1y - c2 * my
        K = K_all[:na]
        # centre: dF = -2 (M q), dmx = -(m00, m01), dmy = -(m01, m11)
        c1x += aa
        c1y += bb
        np.negative(m00 * c1x + m01 * c1y, out=K[:, 0])
        np.negative(m01 * c1x + m11 * c1y, out=K[:, 1])
        # form: dF = (x^2, 2xy, y^2), dmx = (x, y, 0), dmy = (0, x, y)
        np.multiply(x, aa, out=K[:, 2])
        np.multiply(y, aa, out=K[:, 3])
        K[:, 3] += x * bb
        np.multiply(y, bb, out=K[:, 4])
        K[:, 5] = rw  # paper level
        np.multiply(cov, -rw, out=K[:, 6])  # step
        np.multiply(dw, d * (-1.0 / sg), out=K[:, 7])  # edge sigma
        np.multiply(du, rw, out=K[:, 8])  # paper gradient
        np.multiply(dv, rw, out=K[:, 9])
        np.multiply(r, rw, out=K[:, 10])
        Gm = K @ np.swapaxes(K, 1, 2)
        H = Gm[:, :_NP, :_NP]
        g = Gm[:, :_NP, _NP]
        dg = np.einsum("nii->ni", H)
        H = H + (lam * dg)[:, :, None] * eye + 1e-9 * eye * np.maximum(dg.max(1), 1e-12)[:, None, None]
        okh = np.all(np.isfinite(H), axis=(1, 2)) & np.all(dg[:, :2] > 0, 1)
        H[~okh] = eye
        g[~okh] = 0.0
        step = np.linalg.solve(H, g[..., None])[..., 0]
        # keep steps sane: centre within 1 px, sigma positive, form positive definite
        sn = np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2)
        big = sn > 1.0
        step[big] *= (1.0 / sn[big])[:, None]
        th_new = t + step
        pd = (th_new[:, 2] > 0) & (th_new[:, 4] > 0) & \
            (th_new[:, 2] * th_new[:, 4] - th_new[:, 3] ** 2 > 0) & (th_new[:, 7] > 0.05)
        upd = okh & pd
        th[act[upd]] = th_new[upd]
        ok[act[~okh]] = False
        # a dot whose robust step was tiny has converged; one whose normal equations failed
        # is dropped (a rejected, non-definite step is retried: the weights and the
        # neighbours change)
        done = ~okh | (upd & (sn < tol_px) if it >= max(_ROBUST_FROM, _FREEZE_FROM) else False)
        act = act[~done]
    if len(act):
        # dots that were still moving when the iterations ran out: evaluate them again at
        # their final parameters (the others' last evaluation was at a sub-tol_px distance)
        rows = act
        t = th[rows]
        du, dv = DU[rows], DV[rows]
        x = du - (t[:, 0:1] - center[rows, 0:1])
        y = dv - (t[:, 1:2] - center[rows, 1:2])
        d = _edge_terms(x, y, t[:, 2:3], t[:, 3:4], t[:, 4:5])[0]
        sg = np.maximum(t[:, 7:8], 0.05)
        z = d * (-1.0 / sg)
        own = t[:, 6:7] * ndtr(z)
        r = VAL[rows] - (t[:, 5:6] + t[:, 8:9] * du + t[:, 9:10] * dv)
        r += own
        if use_nb:
            own_all[rows] = own
            r += np.bincount(recv, own_all.ravel()[src], n * m).reshape(n, m)[rows]
        R[rows] = r
        JD[rows] = np.exp(-0.5 * z * z) * (t[:, 6:7] / (sg * np.sqrt(2 * np.pi)))
    # residual per angular sector, from each dot's last evaluation
    x = DU - (th[:, 0:1] - center[:, 0:1])
    y = DV - (th[:, 1:2] - center[:, 1:2])
    sector = ((np.arctan2(y, x) + np.pi) * (16 / (2 * np.pi))).astype(np.intp) % 16
    sector += (16 * np.arange(n))[:, None]
    key = sector.ravel()
    wj = W * JD
    wjj = wj * JD
    sw = np.bincount(key, wjj.ravel(), n * 16)
    sd = np.bincount(key, (wj * R).ravel(), n * 16)
    with np.errstate(invalid="ignore", divide="ignore"):
        # sector offset of the edge (px): r ~ J_d dd  ->  dd = sum J r / sum J^2; only sectors
        # with at least one edge pixel's worth of information
        thr = 0.05 * np.maximum(wjj.sum(1) / 16, 1e-12)
        mean_d = np.where(sw > np.repeat(thr, 16), sd / sw, np.nan).reshape(n, 16)
    fin = np.isfinite(mean_d)
    nbs = fin.sum(1)
    residual = np.sqrt((np.where(fin, mean_d, 0.0) ** 2).sum(1) / np.maximum(nbs, 1))
    residual = np.where(nbs >= 8, residual, np.nan)
    Mq = np.zeros((n, 3, 3))
    M00, M01, M11, cu, cv = th[:, 2], th[:, 3], th[:, 4], th[:, 0], th[:, 1]
    Mq[:, 0, 0], Mq[:, 0, 1], Mq[:, 1, 0], Mq[:, 1, 1] = M00, M01, M01, M11
    Mq[:, 0, 2] = Mq[:, 2, 0] = -(M00 * cu + M01 * cv)
    Mq[:, 1, 2] = Mq[:, 2, 1] = -(M01 * cu + M11 * cv)
    Mq[:, 2, 2] = M00 * cu * cu + 2 * M01 * cu * cv + M11 * cv * cv - 1.0
    C = normalize_conic(Mq)
    fine = ok & np.all(np.isfinite(th), 1)
    C[~fine] = np.nan
    n_used = ((W > 0.5) & vb).sum(1).astype(int)
    return C, th[:, 6] * pol, th[:, 7], residual, n_used


def _perimeter(axes: np.ndarray) -> np.ndarray:
    """Ramanujan's approximation of the ellipse perimeter, pixels."""
    a, b = axes[:, 0], axes[:, 1]
    hh = ((a - b) / np.maximum(a + b, 1e-12)) ** 2
    return np.pi * (a + b) * (1 + 3 * hh / (10 + np.sqrt(4 - 3 * hh)))


def refine_ellipses(image, ellipses: Ellipses, params: EllipseParams = EllipseParams()) -> Ellipses:
    """Stage 2: sub-pixel ellipses from image gradients (dual-conic fit, Ouellet & Hebert).

    Parameters
    ----------
    image : (H, W) or (H, W, 3|4) array
        The image the candidates came from (any type accepted by :func:`as_gray`).
    ellipses : Ellipses
        Initial ellipses (stage 1, or any approximate ones: centre within ~1 px, axes within
        ~1 px, so that the true edge lies in the band).
    params : EllipseParams

    Returns
    -------
    Ellipses
        The refined candidates that passed the stage-2 filters (``max_residual_px``,
        ``min_contrast``, size, axis ratio, ``max_center_shift_px``), in input order. Use
        :func:`refine_ellipses_aligned` to keep one row per input.
    """
    out, ok = refine_ellipses_aligned(image, ellipses, params)
    res = out.subset(ok)
    if not res:
        return Ellipses.empty(f"no candidate survived refinement ({len(ellipses)} tried)")
    return res


def _ellipse_of(conic, normalize: bool = True):
    """``normalize_conic(conic)`` and ``ellipse_from_conic`` of it (centre, axes, angle), as
    :meth:`Ellipses.from_conics` derives them (without ``normalize``: None and
    ``ellipse_from_conic(conic)``), by the compiled kernel when available (the same
    operations: equal but for the last bit of some angles), else by numpy."""
    out = _bandnative.ellipses(conic, normalize)
    if out is None:
        Cn = normalize_conic(conic) if normalize else None
        out = (Cn,) + ellipse_from_conic(Cn if normalize else conic)
    return out


def refine_ellipses_aligned(image, ellipses: Ellipses, params: EllipseParams = EllipseParams()):
    """:func:`refine_ellipses` keeping one row per input.

    Returns
    -------
    refined : Ellipses
        Length N (same as ``ellipses``); rows that failed hold NaN geometry.
    ok : (N,) bool
        Rows that passed the stage-2 filters.
    """
    if not isinstance(ellipses, Ellipses):
        raise ValueError(f"ellipses must be an Ellipses, got {type(ellipses).__name__}")
    if not isinstance(params, EllipseParams):
        raise ValueError(f"params must be an EllipseParams, got {type(params).__name__}")
    gray = _gray_native(image, params.max_image_pixels)
    n = len(ellipses)
    if n == 0:
        return ellipses, np.zeros(0, bool)
    C = ellipses.conic.copy()
    center0 = ellipses.center
    center, axes = ellipses.center.copy(), ellipses.axes.copy()
    residual = np.full(n, np.nan)
    contrast = np.full(n, np.nan)
    n_edge = np.zeros(n, int)
    alive = np.all(np.isfinite(C), axis=(1, 2))
    cos_max = np.cos(np.radians(params.max_gradient_angle_deg))
    for _ in range(int(params.refine_iterations)):
        idx = np.flatnonzero(alive)
        if len(idx) == 0:
            break
        # the compiled pass (runecal/detect/_bandfit.c) of the numpy code below, if available
        nat = _bandnative.refine_pass(gray, C[idx], center[idx], axes[idx],
                                      ellipses.polarity[idx], params.band_px, cos_max)
        if nat is not None:
            if nat[0] == 0:
                alive[:] = False
                break
            _, Cn, res, con, ne, cn, ax = nat
        else:
            smp = _band_samples_numpy(gray, C[idx], params.band_px)
            if smp is None:
                alive[:] = False
                break
            grp, xy, grad, _, normal = smp
            Cn, res, con, ne = _refine_core(grp, xy, grad, normal, len(idx), center[idx],
                                            axes[idx], ellipses.polarity[idx], params,
                                            _perimeter(axes[idx]))
            cn, ax, _ = ellipse_from_conic(Cn)
        good = np.all(np.isfinite(cn), 1) & np.all(np.isfinite(ax), 1)
        C[idx[good]] = Cn[good]
        center[idx[good]], axes[idx[good]] = cn[good], ax[good]
        residual[idx], contrast[idx], n_edge[idx] = res, con, ne
        alive[idx[~good]] = False
    if params.model_fit:
        idx = np.flatnonzero(alive)
        nat = _bandnative.band_samples(gray, C[idx], params.band_px, value=True,
                                       gradient=False, ellipse=True,
                                       geometry=False) if len(idx) else None
        if nat is not None:
            smp, (cn, ax, an) = nat
            if smp is not None:
                grp, xy, pix, val = smp["group"], smp["xy"], smp["index"], smp["value"]
        else:
            smp = _band_samples_numpy(gray, C[idx], params.band_px, return_index=True,
                                      gradient=False) if len(idx) else None
            if smp is not None:
                grp, xy, _, _, _, pix = smp
                val = gray.ravel()[pix].astype(float)
                cn, ax, an = ellipse_from_conic(C[idx])
        if smp is not None:
            Cm, con, _, res, ne = fit_edge_model(grp, xy, val, len(idx), cn, ax, an,
                                                 ellipses.polarity[idx], pixel=pix,
                                                 iterations=params.model_iterations,
                                                 tol_px=params.model_tol_px)
            cm, am = _ellipse_of(Cm, normalize=False)[1:3]
            good = np.all(np.isfinite(cm), 1) & np.all(np.isfinite(am), 1)
            C[idx[good]] = Cm[good]
            residual[idx], contrast[idx], n_edge[idx] = res, con, ne
            alive[idx[~good]] = False
    Cn, cn, ax, an = _ellipse_of(np.where(alive[:, None, None], C, np.nan))
    out = Ellipses(center=cn, axes=ax, angle=an, conic=Cn, residual=residual,
                   contrast=contrast, n_edge=n_edge, polarity=ellipses.polarity)
    a, b = out.axes[:, 0], out.axes[:, 1]
    shift = np.linalg.norm(out.center - center0, axis=1)
    with np.errstate(invalid="ignore"):
        ok = alive & np.isfinite(a) & np.isfinite(residual)
        ok &= (b >= params.min_axis_px) & (a <= params.max_axis_px)
        ok &= b >= params.min_axis_ratio * a
        ok &= residual <= params.max_residual_px
        ok &= contrast >= params.min_contrast
        ok &= shift <= np.maximum(params.max_center_shift_px, 0.25 * b)
    return out, ok


def find_ellipses(image, params: EllipseParams = EllipseParams()) -> Ellipses:
    """Stages 1-2: dot candidates as (sub-pixel) ellipses.

    Parameters
    ----------
    image : (H, W) uint8/uint16/float grey, or (H, W, 3|4) BGR(A) colour
        See :func:`as_gray` for the accepted types and scaling.
    params : EllipseParams

    Returns
    -------
    Ellipses
        The candidates (refined if ``params.refine``); empty and falsy, with a reason, when the
        image holds nothing dot-like (including an empty or constant image).

    Raises
    ------
    ValueError
        If ``image`` is not an image array or ``params`` not an :class:`EllipseParams`.
    """
    if not isinstance(params, EllipseParams):
        raise ValueError(f"params must be an EllipseParams, got {type(params).__name__}")
    gray = _gray_native(image, params.max_image_pixels)
    if gray.size == 0:
        return Ellipses.empty("empty image")
    if min(gray.shape) < 8:
        return Ellipses.empty(f"image too small ({gray.shape[1]}x{gray.shape[0]})")
    signs = {"dark": (1,), "light": (-1,), "both": (1, -1)}[params.polarity]
    rng = _LocalRange(gray, params)  # shared by both polarities and both threshold levels
    parts = [_candidates(gray, params, s, rng) for s in signs]
    cand = Ellipses.concatenate(parts)
    if not cand:
        return cand
    if not params.refine:
        # contrast from the band gradients, no fit
        smp = _band_samples(gray, cand.conic, params.band_px)
        if smp is not None:
            grp, xy, grad, _, normal = smp
            g = (grad * normal).sum(1) * cand.polarity[grp]
            con = np.bincount(grp, g, len(cand)) / _perimeter(cand.axes)
            cand = Ellipses(center=cand.center, axes=cand.axes, angle=cand.angle,
                            conic=cand.conic, residual=cand.residual, contrast=con,
                            n_edge=cand.n_edge, polarity=cand.polarity)
        res = cand.subset(cand.contrast >= params.min_contrast)
        return res if res else Ellipses.empty("no candidate with min_contrast")
    if not params.keep_unrefined:
        return refine_ellipses(gray, cand, params)
    out, ok = refine_ellipses_aligned(gray, cand, params)
    keep = ok.copy()
    fb = np.flatnonzero(~ok)
    residual, contrast = out.residual.copy(), out.contrast.copy()
    if len(fb):
        # candidates stage 2 could not fit: their stage-1 ellipse, with a residual that fails
        # max_residual_px (see EllipseParams.keep_unrefined) and the band-gradient contrast of
        # the stage-1 edge (min_contrast still applies)
        sub = cand.subset(fb)
        smp = _band_samples(gray, sub.conic, params.band_px)
        if smp is not None:
            grp, _, grad, _, normal = smp
            g = (grad * normal).sum(1) * sub.polarity[grp]
            con = np.bincount(grp, g, len(sub)) / _perimeter(sub.axes)
            floor = 2.0 * params.max_residual_px
            r2 = out.residual[fb]
            with np.errstate(invalid="ignore"):
                residual[fb] = np.where(np.isfinite(r2), np.maximum(r2, floor), floor)
            contrast[fb] = con
            # clutter (noise, texture) reaches min_contrast too: an unrefined dot must show a
            # real edge, 3 min_contrast and a fifth of the refined dots' median step
            ref = out.contrast[ok]
            need = max(3.0 * params.min_contrast, 0.2 * float(np.median(ref))) \
                if len(ref) else np.inf
            keep[fb] = con >= need
    use = ok[:, None]
    res = Ellipses(center=np.where(use, out.center, cand.center),
                   axes=np.where(use, out.axes, cand.axes),
                   angle=np.where(ok, out.angle, cand.angle),
                   conic=np.where(ok[:, None, None], out.conic, cand.conic),
                   residual=residual, contrast=contrast,
                   n_edge=np.where(ok, out.n_edge, cand.n_edge),
                   polarity=cand.polarity).subset(keep)
    if not res:
        return Ellipses.empty(f"no candidate survived refinement ({len(cand)} tried)")
    return res


def _param_doc() -> dict:
    """Field name -> default, for reports."""
    return {f.name: f.default for f in fields(EllipseParams)}
