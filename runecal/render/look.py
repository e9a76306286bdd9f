"""Parameters of the renderer: how a rendered image looks (one frozen dataclass, ``Look``).

Radiometric levels are in *linear light*, as fractions of the sensor's full scale (1.0 = the
brightest representable value); noise levels are in grey levels of 255 so that they read the
same for 8-bit and 16-bit output.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from ..targets.deform import SheetDeformation

__all__ = ["Look", "LOOKS", "Print", "PRINTS", "BACKGROUNDS", "PHOTOS", "PSF_MODES", "BAYER_MODES", "TONES"]

#: Kinds of scene behind the sheet.
BACKGROUNDS = ("flat", "texture", "photo")

#: Where the Gaussian PSF is applied (``Look.psf``).
PSF_MODES = ("grid", "continuous")

#: OpenCV demosaicing of the RGGB mosaic (``Look.bayer``): bilinear, edge-aware, VNG.
BAYER_MODES = ("bilinear", "ea", "vng")

#: Camera tone curves (``Look.tone``).
TONES = ("gamma", "linear", "srgb", "scurve")

#: scikit-image bundled photos used by ``background='photo'`` (grey-converted).
PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "camera", "brick", "grass", "gravel",
          "hubble_deep_field", "immunohistochemistry", "coins", "moon")


@dataclass(frozen=True)
class Look:
    """How a rendered image looks: optics, radiometry, sensor and clutter.

    The pipeline (``runecal.render.scene``) is: area-sampled scene in linear light (paper, ink,
    occluders, background) -> illumination gradient and vignetting -> defocus (pillbox, then
    the depth-dependent thin-lens blur) -> motion blur -> Gaussian PSF -> lateral chromatic
    aberration (colour) -> Bayer mosaic -> sensor noise (read + shot) -> demosaicing -> tone
    curve -> quantisation -> JPEG. With ``psf='continuous'`` the Gaussian PSF is instead
    applied to the continuous image before the pixels integrate it (inside the area
    sampling), and defocus follows it.

    Colour: the output is a 3-channel BGR image (``image[v, u, c]``) when ``bayer`` is set or
    a lateral chromatic aberration factor differs from 1 (``Look.color``); otherwise grey.
    Paper and ink are neutral (equal in R, G, B). The truth of a colour image is the geometry
    that its BT.601 luminance (``cv2.COLOR_BGR2GRAY``: 0.299 R + 0.587 G + 0.114 B) sees, see
    :func:`runecal.render.scene.luminance_camera`.

    Every field defaults to the value that leaves earlier renders unchanged; ``LOOKS['photo']``
    (``Look.preset('photo')``) is a typical phone / machine-vision JPEG camera.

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
    bayer : str or None, default None
        Sample the image through an RGGB colour filter mosaic (pixel (0, 0) red, (1, 1) blue)
        and demosaic with OpenCV: ``'bilinear'`` (``COLOR_BayerRGGB2BGR``), ``'ea'``
        (edge-aware, ``_EA``), ``'vng'`` (``_VNG``; OpenCV's VNG takes 8-bit input only, so
        it runs after the tone curve, as in cheap webcams). Bilinear and EA run on the raw
        linear mosaic quantised to 16 bits, before the tone curve, as a camera's ISP does.
        None: a monochrome sensor.
    full_well_e : float, default 0.0, electrons
        Electrons at full scale; with it, shot noise is Poisson-like: variance ``I * full_well``
        electrons, i.e. ``I / full_well`` in units of full scale (``I`` the linear signal).
        0 disables. Phones 3000-10000 e- (small pixels), machine-vision 10000-30000.
    read_noise_e : float, default 0.0, electrons
        Read noise (needs ``full_well_e``): ``read_noise_e / full_well_e`` of full scale,
        added in linear light. Typical: 2-10 e-.
    tone : str, default 'gamma'
        Camera tone curve applied after the sensor: ``'gamma'`` (``lin ** (1 / gamma)``),
        ``'linear'``, ``'srgb'`` (IEC 61966-2-1 encoding: linear below 0.0031308, then
        ``1.055 x^(1/2.4) - 0.055``), ``'scurve'`` (sRGB then a contrast S,
        ``y - k sin(2 pi y) / (2 pi)`` with ``k = tone_contrast``: darker shadows and
        brighter highlights, slope ``1 + k`` at mid-grey, like a phone's picture profile).
    tone_contrast : float, default 0.25
        ``k`` of the ``'scurve'`` tone (0 <= k < 1 keeps it strictly monotone).
    ca_red, ca_blue : float, default 1.0
        Lateral chromatic aberration: the red and blue images are magnified about the
        principal point by these factors relative to green (typical lenses ``1 +- 2e-4``, i.e.
        0.1 px at 500 px from the centre). Makes the output colour.
    aperture_mm : float, default 0.0, mm
        Entrance-pupil diameter of a thin lens for depth-dependent defocus: a point at depth
        ``Z`` (camera frame, mm) blurs into a disc of radius
        ``0.5 * aperture_mm * f_px * |1/focus_mm - 1/Z|`` pixels (f_px the camera's focal
        length in pixels), so a tilted board is sharp in one band only. 0 disables. A phone
        (4.3 mm f/1.8) has 2.4 mm, a machine-vision 8 mm f/4 lens 2 mm.
    focus_mm : float or None, default None, mm
        Focus distance (camera-frame depth in focus). None: focused on the first target's
        sheet centre (autofocus). The background (no depth) is at infinity.
    motion_px : float, default 0.0, pixels
        Length of a linear motion-blur kernel (camera shake during the exposure): a uniform
        segment centred on the pixel, so it blurs without shifting. 0 disables.
    motion_deg : float, default 0.0, degrees
        Direction of the motion blur in the image (0 = +u, 90 = +v).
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
    bayer: str | None = None
    full_well_e: float = 0.0
    read_noise_e: float = 0.0
    tone: str = "gamma"
    tone_contrast: float = 0.25
    ca_red: float = 1.0
    ca_blue: float = 1.0
    aperture_mm: float = 0.0
    focus_mm: float | None = None
    motion_px: float = 0.0
    motion_deg: float = 0.0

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
        if self.bayer is not None and self.bayer not in BAYER_MODES:
            raise ValueError(f"bayer must be one of {BAYER_MODES} or None, got {self.bayer!r}")
        if self.bayer == "vng" and self.dtype != "uint8":
            raise ValueError(f"bayer='vng' needs dtype='uint8' (OpenCV's VNG is 8-bit only), got dtype={self.dtype!r}")
        for name in ("full_well_e", "read_noise_e", "aperture_mm", "motion_px"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 and v != float("inf")):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.read_noise_e > 0 and self.full_well_e <= 0:
            raise ValueError("read_noise_e needs full_well_e (electrons at full scale) to set its scale")
        if self.tone not in TONES:
            raise ValueError(f"tone must be one of {TONES}, got {self.tone!r}")
        if not (isinstance(self.tone_contrast, (int, float)) and 0.0 <= self.tone_contrast < 1.0):
            raise ValueError(f"tone_contrast must be in [0, 1), got {self.tone_contrast!r}")
        for name in ("ca_red", "ca_blue"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.95 <= v <= 1.05):
                raise ValueError(f"{name} must be a magnification in [0.95, 1.05], got {v!r}")
        if self.focus_mm is not None and not (isinstance(self.focus_mm, (int, float)) and 0 < self.focus_mm < float("inf")):
            raise ValueError(f"focus_mm must be a positive distance (mm) or None, got {self.focus_mm!r}")
        if not (isinstance(self.motion_deg, (int, float)) and self.motion_deg == self.motion_deg):
            raise ValueError(f"motion_deg must be a number (degrees), got {self.motion_deg!r}")

    @property
    def color(self) -> bool:
        """Whether the output is a 3-channel BGR image (Bayer sensor or lateral colour)."""
        return self.bayer is not None or self.ca_red != 1.0 or self.ca_blue != 1.0

    @classmethod
    def preset(cls, name: str, **changes: Any) -> "Look":
        """The named look (:data:`LOOKS`), with some fields changed."""
        if name not in LOOKS:
            raise ValueError(f"unknown look {name!r}; known: {sorted(LOOKS)}")
        return LOOKS[name].replace(**changes)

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


#: Named looks (``Look.preset``, ``runecal render --look``). ``'photo'``: a typical phone /
#: machine-vision camera writing JPEGs, for a 1280x960 image; its values are measured on real
#: photographs of printed targets (``scripts/exp_photo_look.py``, ``reports/photo_look.md``):
#: the 10-90 % edge rise of the two real sets, scaled to 1280 px wide, needs a 1.0-1.25 px PSF
#: (after demosaicing and JPEG); their paper / ink levels bracket 219 / 49 of 255 (sRGB of 0.75
#: / 0.03); the high-resolution set's 8x8 blocking is nearest JPEG 97's; its white noise
#: (0.3 grey levels) is that of a 20000 e- full well behind JPEG 97 (an effective value: real
#: cameras denoise, which is not modelled). Lateral colour (the real
#: photos are grey), vignetting and the 2.4 mm pupil (a 4.3 mm f/1.8 phone lens, focused on
#: the target) are typical values, not measured here.
LOOKS: dict[str, Look] = {
    "default": Look(),
    "photo": Look(blur_sigma_px=1.1, noise_sigma=0.0, full_well_e=20000.0, read_noise_e=3.0, bayer="ea", tone="srgb",
                  jpeg_quality=97, ca_red=1.0002, ca_blue=0.9998, vignetting=0.15, paper=0.75, ink=0.03,
                  aperture_mm=2.4, truth_margin_px=2.75),
}

#: Named print presets (``Print.preset``): fixed values, not drawn, so that a session is
#: reproducible and its deformation is known exactly. ``'laser'``: an office laser printer's
#: anisotropic scale (+0.12 % along x, -0.09 % along y), a sheet taped to a board (bow 1.5 mm
#: across x, 0.5 mm across y) and toner spread of 0.04 mm on the radius.
PRINTS = {
    "flat": {"scale_x": 1.0, "scale_y": 1.0, "bow_x": 0.0, "bow_y": 0.0, "twist": 0.0, "dot_gain_mm": 0.0},
    "laser": {"scale_x": 1.0012, "scale_y": 0.9991, "bow_x": 1.5, "bow_y": 0.5, "twist": 0.0, "dot_gain_mm": 0.04},
}


@dataclass(frozen=True)
class Print:
    """How the target was printed and mounted: the physical sheet the camera sees.

    Attributes
    ----------
    deformation : SheetDeformation or None, default None
        Print scale and height field of the sheet (``runecal.targets.deform``): a designed
        point ``(x, y)`` is physically at ``(scale_x x, scale_y y, h(x, y))`` (mm, board
        frame). None: printed at exactly 100 % on a flat sheet.
    dot_gain_mm : float, default 0.0, mm
        Ink spread: every printed dot's radius grows by this much (negative: thinner), and every
        chessboard square's sides move out by it. Laser printers: 0.02-0.08; inkjet on plain
        paper: up to 0.15. The dot centres do not move.
    """

    deformation: SheetDeformation | None = None
    dot_gain_mm: float = 0.0

    def __post_init__(self) -> None:
        if self.deformation is not None and not isinstance(self.deformation, SheetDeformation):
            raise TypeError(f"deformation must be a SheetDeformation or None, got {type(self.deformation).__name__}")
        g = self.dot_gain_mm
        if not (isinstance(g, (int, float)) and not isinstance(g, bool) and abs(g) < 5.0):
            raise ValueError(f"dot_gain_mm must be a number of mm with |gain| < 5, got {g!r}")
        object.__setattr__(self, "dot_gain_mm", float(g))

    @property
    def is_exact(self) -> bool:
        """True when the sheet is printed exactly and flat (the plain renderer's case)."""
        return (self.deformation is None or self.deformation.is_flat) and self.dot_gain_mm == 0.0

    @property
    def sheet(self) -> SheetDeformation | None:
        """The deformation if it is not the identity, else None."""
        return None if self.deformation is None or self.deformation.is_flat else self.deformation

    @classmethod
    def preset(cls, name: str, sheet_size: tuple[float, float]) -> "Print":
        """The named print (:data:`PRINTS`) on a sheet of ``sheet_size`` (mm)."""
        if name not in PRINTS:
            raise ValueError(f"unknown print preset {name!r}; known: {sorted(PRINTS)}")
        d = PRINTS[name]
        return cls.make(sheet_size, **d)

    @classmethod
    def make(cls, sheet_size: tuple[float, float], scale_x: float = 1.0, scale_y: float = 1.0, bow_x: float = 0.0,
             bow_y: float = 0.0, twist: float = 0.0, dot_gain_mm: float = 0.0) -> "Print":
        """A print from physical parameters (see :meth:`SheetDeformation.bowed`; mm, ratios)."""
        deform = SheetDeformation.bowed(tuple(sheet_size), bow_x=bow_x, bow_y=bow_y, twist=twist,
                                        scale_x=scale_x, scale_y=scale_y)
        return cls(deformation=None if deform.is_flat else deform, dot_gain_mm=dot_gain_mm)

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``{"deformation": SheetDeformation.to_dict() or None, "dot_gain_mm"}``."""
        return {"deformation": None if self.deformation is None else self.deformation.to_dict(),
                "dot_gain_mm": self.dot_gain_mm}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Print":
        """Inverse of :meth:`to_dict`; malformed input raises ``ValueError``."""
        if not isinstance(d, dict):
            raise ValueError(f"a print must be a JSON object, got {type(d).__name__}")
        dd = d.get("deformation")
        return cls(deformation=None if dd is None else SheetDeformation.from_dict(dd),
                   dot_gain_mm=float(d.get("dot_gain_mm", 0.0)))
