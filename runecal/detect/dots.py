"""The dot candidates that stages ``candidates`` to ``centers`` pass along: :class:`Ellipses`,
and :class:`EllipseParams`, the parameters of the stages that make them (``candidates``,
``dualconic``, ``edgemodel``; chained by :func:`runecal.detect.ellipses.find_ellipses`).

Pixel coordinates follow docs/conventions.md: ``(u, v)`` with (0, 0) the centre of the top-left
pixel. Symbols: ``N`` candidates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .conics import ellipse_from_conic, normalize_conic

__all__ = ["EllipseParams", "Ellipses"]


_POLARITIES = ("dark", "light", "both")


@dataclass(frozen=True)
class EllipseParams:
    """Parameters of stages ``candidates``, ``dualconic`` and ``edgemodel`` (dot candidates and
    sub-pixel ellipses).

    Grey levels are on a 0-255 scale whatever the input type (16-bit images are divided by
    257, float images in [0, 1] multiplied by 255).

    Attributes
    ----------
    min_axis_px : float, pixels, default 1.0
        Smallest semi-minor axis kept (the inner RUNE-129 dots at 60 deg tilt and ~550 mm
        have b ~ 1.7 px; board views at 700 mm and 60 deg have many at 1.0-1.5 px). Below
        ~1.5 px the sub-pixel fit is often not reliable; such dots come back with their
        stage-``candidates`` ellipse and a large ``residual`` (see ``keep_unrefined``). Raise it (2-3) to
        cut small clutter when the tags are large in the image.
    max_axis_px : float or None, pixels, default None
        Largest semi-major axis kept. None: no limit but the image's, which any dot meets: the
        whole ellipse and its refinement band must lie inside the image, so dots up to about the
        short side of the image across are kept, at any resolution (measured on rendered dots
        of 6-1500 px across in 6000x4000 images and 6-300 px in 1280x960 ones, centres within
        0.02 px; the sub-pixel fit's cost grows with the perimeter). A number bounds it, e.g.
        to cut large elliptical clutter when the dots are known to be small.
    min_axis_ratio : float, default 0.15
        Smallest ``b / a`` kept (0.15 ~ 81 deg of tilt). Raise it to reject elongated clutter.
    max_contour_residual_px : float, pixels, default 1.0
        Stage ``candidates``: largest RMS distance of a contour's pixels to its moment ellipse. Raise it for
        heavily noisy or blurred images; lower it to cut non-elliptical blobs early.
    max_residual_px : float, pixels, default 0.35
        Sub-pixel fit: largest refinement residual (see :class:`Ellipses`). A clean dot gives
        0.02-0.08 px; clutter, merged dots and partially occluded dots give more.
    block_size_px : int, pixels, default 61
        Side of the window of the threshold's local paper and ink levels (odd). It does not
        bound the dot size: a dot wider than the window is hollowed out in the binary image
        (its centre sees no paper), but its outer contour, which is all stage ``candidates``
        uses, stays whole, so the default serves dots of any size in images of any resolution.
        It must exceed the ink-to-paper ramp of a blurred edge (~6 blur sigma) and the gaps
        between packed dots; larger windows let more of an illumination gradient through.
    threshold_offset : float, grey levels, default 8.0
        A pixel is ink if it is darker than its local mean by more than this. Raise it in noisy
        images (fewer noise blobs), lower it for low-contrast prints.
    min_contrast : float, grey levels, default 12.0
        Smallest paper-minus-ink contrast (measured on the refined edge) of a kept candidate.
    polarity : str, default ``'dark'``
        ``'dark'`` dots on light paper, ``'light'`` dots on a dark background, or ``'both'``.
    refine : bool, default True
        Run stages ``dualconic`` and ``edgemodel``. Without it centres are the contour-moment
        ones (~0.1-0.3 px error) and ``residual`` is the contour residual.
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
        A refined centre that moved more than ``max(this, 0.25 b)`` from the stage-``candidates`` centre is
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
        :func:`find_ellipses` only. A stage-``candidates`` candidate whose sub-pixel fit fails its filters
        (``max_residual_px``, size, ``max_center_shift_px``, or no fit at all: typically a
        dot with b < 2 px in a crowded, steeply tilted tag) is returned anyway, with its
        stage-``candidates`` (contour-moment) ellipse, ~0.1-0.3 px accurate, and ``residual`` set to
        ``max(its failed sub-pixel residual, 2 * max_residual_px)``. Against clutter, such a
        dot needs a stage-``candidates`` edge contrast of at least ``3 * min_contrast`` and a fifth of
        the median contrast of the refined dots of the image (none without refined dots;
        measured: true fallbacks 37-165 grey levels, noise/texture blobs <= 31 on 196
        levels of dot contrast, reports/ellipses.md). The ring search needs these dots to read the code. **A caller that needs
        sub-pixel centres keeps ``residual <= max_residual_px``** (exactly the set returned
        with ``keep_unrefined=False``). Turn it off where clutter matters more than recall.
    """

    min_axis_px: float = 1.0
    max_axis_px: float | None = None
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

    def axis_limit(self) -> float:
        """``max_axis_px`` as a number, pixels (infinite when None)."""
        return float("inf") if self.max_axis_px is None else float(self.max_axis_px)

    def __post_init__(self) -> None:
        if self.polarity not in _POLARITIES:
            raise ValueError(f"polarity must be one of {_POLARITIES}, got {self.polarity!r}")
        if not (self.min_axis_px > 0 and (self.max_axis_px is None
                                          or self.max_axis_px > self.min_axis_px)):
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
        :func:`runecal.detect.s11_centers.correct_centers`).
    axes : (N, 2) float, pixels
        Semi-axes ``a >= b``.
    angle : (N,) float, rad
        Angle of the major axis from +u towards +v, in ``(-pi/2, pi/2]``.
    conic : (N, 3, 3) float
        Pixel conics, ``||C||_F = 1``, inside negative.
    residual : (N,) float, pixels
        Refined: RMS over 16 angular sectors of the gradient-weighted mean signed distance
        between the sectors' pixel tangent lines and the conic, i.e. how far the edge departs
        from an ellipse (clean rendered dots: 0.02-0.08 px). Stage ``candidates`` only: RMS distance of the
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
