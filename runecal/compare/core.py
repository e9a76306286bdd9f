"""Comparing two calibrations: parameters in sigmas, projection difference vs uncertainty.

Stages (numbered as in :func:`compare_sessions`):

1. Parameter table: each intrinsic of A and B with its 1-sigma and the difference
   ``d = B - A`` in units of ``sigma_d = sqrt(sigma_A^2 + sigma_B^2)`` (the two sessions are
   independent estimates). When only one side has a sigma, that one is used and the row says
   so; when neither has one, the ratio is NaN.
2. Projection difference with ``mrcal.projection_diff`` [1]: grid the imager, unproject each
   grid pixel with A, move the ray by the *implied rotation* ``R_BA`` (fitted so that the two
   models agree where they are trustworthy; a calibration cannot know the camera frame's
   orientation relative to the housing, so a pure rotation between A's and B's camera frames
   is not a difference), project with B, measure ``|q_B - q|``, pixels. The fit uses the
   uncertainties (whole imager, weighted) when both models carry their optimisation inputs,
   otherwise the pixels within ``focus_radius`` of ``focus_center`` (mrcal's default: radius
   ``min(W, H) / 6`` around the image centre). The distance of the world points is
   ``distance`` (None: at infinity, then the fit is a pure rotation; finite: rotation and
   translation).
3. Projection uncertainty of each model on the same grid (mrcal's ``rms-stdev``, per
   coordinate, pixels, noise level from its own solve), when available. The difference is
   significant at ~95 % where ``|diff| > 2.45 sqrt(u_A^2 + u_B^2)`` (2.45 = 95 % point of a
   2-D isotropic Gaussian's radius with unit per-coordinate sigma).

A focal change is the canonical check: scaling ``fx, fy`` by ``1 + e`` maps every pixel to
``c + (1 + e)(q - c)`` (``c`` the principal point; distortion acts before ``K``), a radial
displacement of ``e |q - c|``. No rotation can imitate a radial field, so with the principal
point at the focus centre the implied rotation is the identity and the difference map is
exactly ``e r`` (tests/compare).

References
----------
.. [1] D. Kogan, mrcal documentation, "Projection differences",
   https://mrcal.secretsauce.net/differencing.html
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .session import Session

__all__ = ["CompareParams", "ParamRow", "ProjectionDiff", "UncertaintyMap", "Comparison", "parameter_table",
           "projection_difference", "uncertainty_map", "compare_sessions", "summary_text", "RAYLEIGH_95"]

#: 95 % point of the radius of a 2-D isotropic Gaussian with unit per-coordinate sigma:
#: sqrt(-2 ln 0.05).
RAYLEIGH_95 = float(np.sqrt(-2.0 * np.log(0.05)))

_OPENCV_FAMILY = ("LENSMODEL_PINHOLE", "LENSMODEL_OPENCV4", "LENSMODEL_OPENCV5", "LENSMODEL_OPENCV8",
                  "LENSMODEL_OPENCV12")


@dataclass(frozen=True)
class CompareParams:
    """Parameters of the comparison.

    Attributes
    ----------
    gridn_width : int, default 60
        Grid points across the image for the difference and uncertainty maps (rows follow the
        aspect ratio). More for smoother maps, fewer for speed.
    distance : float or None, default None
        Distance of the world points along each ray, in the models' length unit (mm, or
        squares for a chessboard of unknown size); None = at infinity. Set it to the working
        distance (or the calibration distance, where the models are most trustworthy).
    focus_radius_px : float or None, pixels, default None
        Radius of the region used to fit the implied rotation when uncertainties are not
        used; None = mrcal's default ``min(W, H) / 6``. Ignored when uncertainties are used
        (the whole imager is then weighted by them).
    focus_center_px : (float, float) or None, pixels, default None
        Centre of that region; None = image centre ``((W - 1) / 2, (H - 1) / 2)``.
    use_uncertainties : str or bool, default "auto"
        Weight the fit by the models' uncertainties: "auto" = when both carry optimisation
        inputs; True requires them; False uses the focus disc.
    intrinsics_only : bool, default False
        Identity transform instead of the fitted rotation (shows also the part of the
        difference a rotation explains; usually not what you want).
    """

    gridn_width: int = 60
    distance: float | None = None
    focus_radius_px: float | None = None
    focus_center_px: tuple | None = None
    use_uncertainties: str | bool = "auto"
    intrinsics_only: bool = False

    def __post_init__(self) -> None:
        if int(self.gridn_width) < 4:
            raise ValueError(f"gridn_width must be >= 4, got {self.gridn_width}")
        if self.distance is not None and not (np.isfinite(self.distance) and self.distance > 0):
            raise ValueError(f"distance must be positive (or None = infinity), got {self.distance}")
        if self.focus_radius_px is not None and not self.focus_radius_px > 0:
            raise ValueError(f"focus_radius_px must be positive, got {self.focus_radius_px}")
        if self.use_uncertainties not in ("auto", True, False):
            raise ValueError(f"use_uncertainties must be 'auto', True or False, got {self.use_uncertainties!r}")


@dataclass(frozen=True)
class ParamRow:
    """One parameter of both models.

    Attributes
    ----------
    name : str
    a, b : float
        Values (pixels for fx, fy, cx, cy; unitless distortion). NaN when the model lacks it.
    sigma_a, sigma_b : float
        1-sigma, NaN when unknown.
    diff : float
        ``b - a``.
    diff_sigmas : float
        ``diff / sqrt(sigma_a^2 + sigma_b^2)`` over the sigmas known; NaN if none.
    sigma_basis : str
        "both", "A only", "B only" or "none".
    """

    name: str
    a: float
    b: float
    sigma_a: float
    sigma_b: float
    diff: float
    diff_sigmas: float
    sigma_basis: str


@dataclass(frozen=True)
class ProjectionDiff:
    """Output of stage 2.

    Attributes
    ----------
    q : (gh, gw, 2) float, pixels
        Grid pixels (in A's image).
    diff : (gh, gw) float, pixels
        ``|q_B - q|`` after the implied transform.
    diff_vec : (gh, gw, 2) float, pixels
    Rt_BA : (4, 3) float
        The transform used (A's camera frame -> B's), mrcal Rt layout.
    rotation_deg : float
        Angle of its rotation, degrees.
    distance : float or None
        As used (None: infinity).
    used_uncertainties : bool
    focus_center_px : (2,) float
    focus_radius_px : float
        As used (``inf`` when the whole imager was used, uncertainty-weighted).
    fit_description : str
        One sentence saying how the transform was obtained.
    """

    q: np.ndarray
    diff: np.ndarray
    diff_vec: np.ndarray
    Rt_BA: np.ndarray
    rotation_deg: float
    distance: float | None
    used_uncertainties: bool
    focus_center_px: np.ndarray
    focus_radius_px: float
    fit_description: str

    def stats(self, region: str = "all") -> dict[str, float]:
        """Median, 95th percentile, max and RMS of ``diff`` over "all" or "focus" pixels."""
        d = self.diff
        if region == "focus" and np.isfinite(self.focus_radius_px):
            m = np.linalg.norm(self.q - self.focus_center_px, axis=-1) <= self.focus_radius_px
            d = d[m]
        d = np.asarray(d, float).ravel()
        d = d[np.isfinite(d)]
        if not len(d):
            return {"median": float("nan"), "p95": float("nan"), "max": float("nan"), "rms": float("nan")}
        return {"median": float(np.median(d)), "p95": float(np.percentile(d, 95)), "max": float(d.max()),
                "rms": float(np.sqrt(np.mean(d ** 2)))}


@dataclass(frozen=True)
class UncertaintyMap:
    """Projection uncertainty of one model on the comparison grid (falsy when not available).

    Attributes
    ----------
    label : str
    sigma : (gh, gw) float, pixels, or None
        mrcal's ``rms-stdev`` per coordinate.
    reason : str
        Why it is not available ("" when it is).
    """

    label: str
    sigma: np.ndarray | None
    reason: str = ""

    def __bool__(self) -> bool:
        return self.sigma is not None


@dataclass(frozen=True)
class Comparison:
    """Everything :func:`compare_sessions` found."""

    a: Session
    b: Session
    params: CompareParams
    rows: tuple
    rows_note: str
    pdiff: ProjectionDiff
    unc_a: UncertaintyMap
    unc_b: UncertaintyMap
    notes: tuple = field(default_factory=tuple)

    def significance(self) -> np.ndarray | None:
        """(gh, gw) ``|diff| / sqrt(u_A^2 + u_B^2)``, or None without both uncertainty maps."""
        if not (self.unc_a and self.unc_b):
            return None
        s = np.sqrt(self.unc_a.sigma ** 2 + self.unc_b.sigma ** 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.pdiff.diff / s


# ------------------------------------------------------------------------------------------

def parameter_table(a: Session, b: Session) -> tuple[tuple[ParamRow, ...], str]:
    """Stage 1: rows for the parameters of both models, and a note on comparability."""
    fam_a, fam_b = a.lensmodel in _OPENCV_FAMILY, b.lensmodel in _OPENCV_FAMILY
    note = ""
    if fam_a and fam_b:
        names = list(a.names) if len(a.names) >= len(b.names) else list(b.names)
        if a.lensmodel != b.lensmodel:
            note = (f"lens models differ ({a.lensmodel} vs {b.lensmodel}): a coefficient absent from a model "
                    "is 0 there (fixed, no sigma)")
    else:
        names = ["fx", "fy", "cx", "cy"]
        note = (f"lens models {a.lensmodel} and {b.lensmodel} are of different families: only fx, fy, cx, cy are "
                "listed and they do not mean the same thing; compare the projection maps instead")
    rows = []
    for n in names:
        va = float(a.intrinsics[a.names.index(n)]) if n in a.names else (0.0 if fam_a else float("nan"))
        vb = float(b.intrinsics[b.names.index(n)]) if n in b.names else (0.0 if fam_b else float("nan"))
        sa = float(a.sigma.get(n, np.nan)) if n in a.names else (0.0 if fam_a else float("nan"))
        sb = float(b.sigma.get(n, np.nan)) if n in b.names else (0.0 if fam_b else float("nan"))
        known = [s for s in (sa, sb) if np.isfinite(s)]
        basis = {(True, True): "both", (True, False): "A only", (False, True): "B only",
                 (False, False): "none"}[(bool(np.isfinite(sa)), bool(np.isfinite(sb)))]
        d = vb - va
        sd = float(np.sqrt(sum(s * s for s in known))) if known else float("nan")
        ratio = d / sd if known and sd > 0 else float("nan")
        rows.append(ParamRow(n, va, vb, sa, sb, d, ratio, basis))
    return tuple(rows), note


def _imager_center(size: tuple[int, int]) -> np.ndarray:
    return np.array([(size[0] - 1) / 2.0, (size[1] - 1) / 2.0])


def projection_difference(a: Session, b: Session, params: CompareParams = CompareParams()) -> ProjectionDiff:
    """Stage 2: ``mrcal.projection_diff`` of B against A.

    Raises
    ------
    ValueError
        If the image sizes differ, or uncertainties are required but missing.
    """
    import mrcal

    if a.imagersize != b.imagersize:
        raise ValueError(f"cannot compare models of different image sizes: {a.label} {a.imagersize}, "
                         f"{b.label} {b.imagersize}")
    size = a.imagersize
    both = a.has_uncertainty and b.has_uncertainty
    if params.use_uncertainties is True and not both:
        raise ValueError("use_uncertainties=True needs both models to carry their optimisation inputs "
                         f"({a.label}: {a.has_uncertainty}, {b.label}: {b.has_uncertainty})")
    use_unc = both if params.use_uncertainties == "auto" else bool(params.use_uncertainties)
    center = (np.asarray(params.focus_center_px, float) if params.focus_center_px is not None
              else _imager_center(size))
    if params.intrinsics_only:
        radius = float("nan")
        desc = "identity transform (intrinsics only, no fitted rotation)"
    elif use_unc:
        radius = float("inf")
        desc = ("implied transform fitted over the whole imager, each point weighted by the models' projection "
                "uncertainty")
    else:
        radius = float(params.focus_radius_px) if params.focus_radius_px is not None else min(size) / 6.0
        desc = (f"implied transform fitted to the pixels within {radius:.1f} px of "
                f"({center[0]:.1f}, {center[1]:.1f}) (no uncertainties used)")
    dist_txt = "at infinity (rotation only)" if params.distance is None else f"at distance {params.distance:g}"
    desc += f"; world points {dist_txt}"
    kw = dict(gridn_width=int(params.gridn_width), intrinsics_only=bool(params.intrinsics_only),
              distance=params.distance, use_uncertainties=use_unc)
    if not params.intrinsics_only and not use_unc:
        kw.update(focus_center=center, focus_radius=radius)
    # mrcal starts its rotation fit from np.random.random(3) * 1e-5 (the global RNG): seed it
    # for reproducible output and restore the caller's state afterwards. The fit stops within
    # ~1e-5 rad of the optimum, i.e. a floor of f * 1e-5 * (1 + (r / f)^2) px (<= ~0.02 px).
    state = np.random.get_state()
    try:
        np.random.seed(0)
        difflen, diffv, q0, Rt = mrcal.projection_diff((a.model, b.model), **kw)
    finally:
        np.random.set_state(state)
    Rt = np.asarray(Rt, float).reshape(4, 3)
    cosang = np.clip((np.trace(Rt[:3]) - 1.0) / 2.0, -1.0, 1.0)
    # angle from the rotation matrix via atan2 of (sin, cos) for precision at small angles
    sinang = np.linalg.norm(np.array([Rt[2, 1] - Rt[1, 2], Rt[0, 2] - Rt[2, 0], Rt[1, 0] - Rt[0, 1]])) / 2.0
    ang = float(np.degrees(np.arctan2(sinang, cosang)))
    return ProjectionDiff(q=np.asarray(q0, float), diff=np.asarray(difflen, float), diff_vec=np.asarray(diffv, float),
                          Rt_BA=Rt, rotation_deg=ang, distance=params.distance, used_uncertainties=use_unc,
                          focus_center_px=center, focus_radius_px=radius, fit_description=desc)


def uncertainty_map(s: Session, q: np.ndarray, distance: float | None = None) -> UncertaintyMap:
    """Stage 3: mrcal's projection uncertainty (``rms-stdev``, pixels) of ``s`` at grid pixels ``q``.

    Parameters
    ----------
    s : Session
    q : (gh, gw, 2) float, pixels
    distance : float or None
        As in :class:`CompareParams` (None: at infinity).

    Returns
    -------
    UncertaintyMap
        Falsy, with a reason, when the model has no optimisation inputs or mrcal fails.
    """
    import mrcal

    if not s.has_uncertainty:
        return UncertaintyMap(s.label, None, "not available: the model carries no optimisation inputs "
                                             "(an OpenCV .yaml never does; use the .cameramodel)")
    try:
        v = mrcal.unproject(np.ascontiguousarray(q, float), *s.model.intrinsics(), normalize=True)
        if distance is None:
            sig = mrcal.projection_uncertainty(v, model=s.model, atinfinity=True, what="rms-stdev")
        else:
            sig = mrcal.projection_uncertainty(v * distance, model=s.model, atinfinity=False, what="rms-stdev")
    except Exception as e:  # mrcal raises plain exceptions for unsupported problem layouts
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        return UncertaintyMap(s.label, None, f"not available: mrcal.projection_uncertainty failed ({msg})")
    return UncertaintyMap(s.label, np.asarray(sig, float))


def compare_sessions(a: Session, b: Session, params: CompareParams = CompareParams()) -> Comparison:
    """Compare two calibrations (stages 1-3 of the module docstring).

    Parameters
    ----------
    a, b : Session
        The reference and the other calibration (differences are ``b - a``).
    params : CompareParams

    Returns
    -------
    Comparison

    Raises
    ------
    ValueError
        If the models cannot be compared (image sizes differ).
    """
    if not isinstance(params, CompareParams):
        raise TypeError(f"params must be CompareParams, got {type(params).__name__}")
    rows, note = parameter_table(a, b)                      # 1.
    pdiff = projection_difference(a, b, params)            # 2.
    ua = uncertainty_map(a, pdiff.q, params.distance)       # 3.
    ub = uncertainty_map(b, pdiff.q, params.distance)
    notes = tuple(f"{s.label}: {n}" for s in (a, b) for n in s.notes)
    return Comparison(a=a, b=b, params=params, rows=rows, rows_note=note, pdiff=pdiff, unc_a=ua, unc_b=ub,
                      notes=notes)


def _fmt(v: float, nd: int = 4) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.{nd}g}"


def summary_text(c: Comparison) -> str:
    """The text summary printed on stdout by ``runecal compare``."""
    a, b, p = c.a, c.b, c.pdiff
    L = [f"A = {a.label} ({a.source}): {a.lensmodel}, {a.imagersize[0]}x{a.imagersize[1]}",
         f"B = {b.label} ({b.source}): {b.lensmodel}, {b.imagersize[0]}x{b.imagersize[1]}",
         "RMS: per point = sqrt(mean |q - q_hat|^2) (OpenCV); per coordinate = per point / sqrt(2) (mrcal)"]
    for s in (a, b):
        L.append(f"  {s.label}: rms per point {_fmt(s.rms_per_point_px)} px, per coordinate "
                 f"{_fmt(s.rms_per_coordinate_px)} px, views {s.n_views if s.n_views >= 0 else 'n/a'}")
    L.append("")
    L.append(f"{'param':>6} {'A':>12} {'sigma A':>10} {'B':>12} {'sigma B':>10} {'B-A':>11} {'(B-A)/sd':>9}  basis")
    for r in c.rows:
        L.append(f"{r.name:>6} {_fmt(r.a, 7):>12} {_fmt(r.sigma_a, 3):>10} {_fmt(r.b, 7):>12} {_fmt(r.sigma_b, 3):>10} "
                 f"{_fmt(r.diff, 3):>11} {_fmt(r.diff_sigmas, 3):>9}  {r.sigma_basis}")
    if c.rows_note:
        L.append(f"note: {c.rows_note}")
    L.append("")
    L.append(f"projection difference (mrcal.projection_diff): {p.fit_description}")
    L.append(f"  implied rotation {p.rotation_deg:.4f} deg, translation {np.linalg.norm(p.Rt_BA[3]):.4g}")
    st = p.stats("all")
    L.append(f"  whole image: median {st['median']:.4f} px, 95% {st['p95']:.4f} px, max {st['max']:.4f} px")
    if np.isfinite(p.focus_radius_px):
        sf = p.stats("focus")
        L.append(f"  focus disc:  median {sf['median']:.4f} px, 95% {sf['p95']:.4f} px, max {sf['max']:.4f} px")
    for u in (c.unc_a, c.unc_b):
        if u:
            L.append(f"  projection uncertainty {u.label}: median {np.nanmedian(u.sigma):.4f} px, "
                     f"max {np.nanmax(u.sigma):.4f} px (1-sigma per coordinate: mrcal's rms-stdev, the RMS of the u and v "
                     f"standard deviations)")
        else:
            L.append(f"  projection uncertainty {u.label}: {u.reason}")
    sig = c.significance()
    if sig is not None:
        frac = float(np.mean(sig > RAYLEIGH_95))
        L.append(f"  difference > {RAYLEIGH_95:.2f} x combined uncertainty (95% level) on {100 * frac:.1f}% of the image")
    for n in c.notes:
        L.append(f"note: {n}")
    return "\n".join(L)
