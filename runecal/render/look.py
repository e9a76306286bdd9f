"""Parameters of the renderer: how a rendered image looks (one frozen dataclass, ``Look``).

Radiometric levels are in *linear light*, as fractions of the sensor's full scale (1.0 = the
brightest representable value); noise levels are in grey levels of 255 so that they read the
same for 8-bit and 16-bit output.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

__all__ = ["Look", "BACKGROUNDS", "PHOTOS", "PSF_MODES"]

#: Kinds of scene behind the sheet.
BACKGROUNDS = ("flat", "texture", "photo")

#: Where the Gaussian PSF is applied (``Look.psf``).
PSF_MODES = ("grid", "continuous")

#: scikit-image bundled photos used by ``background='photo'`` (grey-converted).
PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "camera", "brick", "grass", "gravel",
          "hubble_deep_field", "immunohistochemistry", "coins", "moon")


@dataclass(frozen=True)
class Look:
    """How a rendered image looks: optics, radiometry, sensor and clutter.

    The pipeline (``runecal.render.scene``) is: area-sampled scene in linear light (paper, ink,
    occluders, background) -> illumination gradient and vignetting -> defocus (pillbox) ->
    Gaussian PSF -> sensor noise (read + shot) -> gamma encoding -> quantisation -> JPEG.
    With ``psf='continuous'`` the Gaussian PSF is instead applied to the continuous image
    before the pixels integrate it (inside the area sampling), and defocus follows it.

    Attributes
    ----------
    supersample : int, default 4
        Sub-cells per pixel side (``supersample**2`` samples) used only in pixels that an
        ink, sheet or occluder edge crosses; each sub-cell's coverage is the exact box
        integral of the locally straight edge. Raise it (8) to check convergence; 1 still
        anti-aliases (one analytic cell per pixel).
    blur_sigma_px : float, default 0.6, pixels
        Standard deviation of the Gaussian PSF (lens + sensor). 0 disables. Raise for soft
        lenses (1-2 px); the detector must cope with 0.3-1.5.
    psf : str, default 'grid'
        Where the Gaussian PSF acts. ``'grid'``: a discrete Gaussian on the pixel grid after
        area sampling (fast; a small sharp dot keeps its pixel-grid aliasing, e.g. its centroid
        is off the projected centre by up to 0.007 px at r = 2.5 px). ``'continuous'``: the
        physical order -- the continuous image is blurred, then integrated over each pixel
        (no aliasing: centroid error <= 1e-4 px for r >= 1.5 px, fronto-parallel); about 5x
        slower per image on small-dot targets. Use it for accuracy studies at the 0.01 px level.
    defocus_px : float, default 0.0, pixels
        Radius of a pillbox (uniform disc) defocus kernel applied before the Gaussian PSF.
    noise_sigma : float, default 2.0, grey levels of 255
        Standard deviation of the signal-independent (read) noise, added in linear light.
    shot_noise : float, default 0.0, grey levels of 255
        Signal-dependent (photon) noise: variance ``shot_noise * I`` with ``I`` the linear
        signal in grey levels of 255 (so ``shot_noise = 1`` is Poisson-like at 255 e-/full
        scale). Typical phones: 0.5-2.
    paper : float, default 0.85, fraction of full scale
        Linear level of the white sheet under unit illumination.
    ink : float, default 0.08, fraction of full scale
        Linear level of the printed ink (dots, chessboard squares).
    background : str, default 'flat'
        Scene behind the sheet: ``'flat'`` (``background_level``), ``'texture'`` (procedural
        clutter: multi-scale noise, blobs, bars), ``'photo'`` (one of scikit-image's bundled
        photos, chosen by ``rng``; procedural texture when scikit-image is not installed).
    background_level : float, default 0.35, fraction of full scale
        Level of the flat background (and the mean level of the others).
    gradient : float, default 0.0, grey levels of 255 per pixel
        Illumination gradient as in the paper (Sec. 3.4, Fig. 11): the amount added to a pixel
        per pixel of distance from the image centre along ``gradient_deg``. 1.0 saturates a
        pixel 255 px from the centre. Applied in linear light, before blur and noise.
    gradient_deg : float or None, default None, degrees
        Direction of increasing light in the image (0 = +u, 90 = +v). None: drawn from ``rng``.
    vignetting : float, default 0.0, fraction
        Relative loss of light at the farthest image corner from the principal point; the
        gain is ``(1 - vignetting) ** ((rho / rho_corner) ** 2)`` with ``rho`` the distance
        from the principal point (smooth, ``cos^4``-like). 0.3 is a typical wide-angle lens.
    gamma : float, default 1.0
        Encoding exponent: ``out = linear ** (1 / gamma)``. 1.0 keeps the output linear (what
        accuracy tests want); 2.2 looks like a typical camera JPEG.
    dtype : str, default 'uint8'
        ``'uint8'``, ``'uint16'`` (full scale 65535) or ``'float32'`` (no quantisation, no
        JPEG; values in [0, 1]; for the renderer's own accuracy tests).
    jpeg_quality : int or None, default None
        JPEG quality 1..100 (OpenCV's encoder) applied to the 8-bit output; None: lossless.
    occlude_fraction : float, default 0.0, fraction in [0, 1]
        Fraction of one tag's dots (RUNE targets) or of the corners (chessboards) covered by
        an opaque occluder lying on the board (a contiguous wedge of sectors, like a thumb).
        Truth marks every dot the occluder touches (within ``truth_margin_px``) as occluded.
    occlude_tag : int or None, default None
        Index into ``target.tags`` of the tag to occlude; None: drawn from ``rng``.
    occluder_level : float, default 0.3, fraction of full scale
        Linear level of the occluder (darker than paper, lighter than ink).
    truth_margin_px : float, default 1.5, pixels
        A dot (or corner) is ``in_frame`` only if its whole outline stays this far inside the
        image, and not ``occluded`` only if every occluder (and every nearer sheet) stays this
        far from its outline. Raise it when blur is large (about 2.5 * blur_sigma_px).
    """

    supersample: int = 4
    blur_sigma_px: float = 0.6
    defocus_px: float = 0.0
    noise_sigma: float = 2.0
    shot_noise: float = 0.0
    paper: float = 0.85
    ink: float = 0.08
    background: str = "flat"
    background_level: float = 0.35
    gradient: float = 0.0
    gradient_deg: float | None = None
    vignetting: float = 0.0
    gamma: float = 1.0
    dtype: str = "uint8"
    jpeg_quality: int | None = None
    occlude_fraction: float = 0.0
    occlude_tag: int | None = None
    occluder_level: float = 0.3
    truth_margin_px: float = 1.5
    psf: str = "grid"

    def __post_init__(self) -> None:
        if not isinstance(self.supersample, int) or isinstance(self.supersample, bool) or not 1 <= self.supersample <= 64:
            raise ValueError(f"supersample must be an int in 1..64, got {self.supersample!r}")
        for name in ("blur_sigma_px", "defocus_px", "noise_sigma", "shot_noise", "truth_margin_px"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0 and v == v and v != float("inf")):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        for name in ("paper", "ink", "background_level", "occluder_level"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be a level in [0, 1], got {v!r}")
        if not isinstance(self.gradient, (int, float)) or self.gradient != self.gradient:
            raise ValueError(f"gradient must be a number (grey levels per pixel), got {self.gradient!r}")
        if not (isinstance(self.vignetting, (int, float)) and 0.0 <= self.vignetting < 1.0):
            raise ValueError(f"vignetting must be in [0, 1), got {self.vignetting!r}")
        if not (isinstance(self.gamma, (int, float)) and 0.1 <= self.gamma <= 10):
            raise ValueError(f"gamma must be in [0.1, 10], got {self.gamma!r}")
        if self.psf not in PSF_MODES:
            raise ValueError(f"psf must be one of {PSF_MODES}, got {self.psf!r}")
        if self.background not in BACKGROUNDS:
            raise ValueError(f"background must be one of {BACKGROUNDS}, got {self.background!r}")
        if self.dtype not in ("uint8", "uint16", "float32"):
            raise ValueError(f"dtype must be 'uint8', 'uint16' or 'float32', got {self.dtype!r}")
        if self.jpeg_quality is not None:
            if not isinstance(self.jpeg_quality, int) or not 1 <= self.jpeg_quality <= 100:
                raise ValueError(f"jpeg_quality must be an int in 1..100 or None, got {self.jpeg_quality!r}")
            if self.dtype != "uint8":
                raise ValueError(f"jpeg_quality needs dtype='uint8', got dtype={self.dtype!r}")
        if not (isinstance(self.occlude_fraction, (int, float)) and 0.0 <= self.occlude_fraction <= 1.0):
            raise ValueError(f"occlude_fraction must be in [0, 1], got {self.occlude_fraction!r}")
        if self.occlude_tag is not None and (not isinstance(self.occlude_tag, int) or self.occlude_tag < 0):
            raise ValueError(f"occlude_tag must be a tag index >= 0 or None, got {self.occlude_tag!r}")

    def replace(self, **changes: Any) -> "Look":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (every field)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Look":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        bad = set(d) - names
        if bad:
            raise ValueError(f"unknown Look fields: {sorted(bad)}")
        return cls(**d)
