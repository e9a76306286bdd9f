"""Checking a calibration on new photos: pose-only fit, residual tests, parameter re-estimation.

Stages (numbered as they run in :func:`check_observations`):

1. **Pose-only fit.** With the intrinsics fixed at the calibration's, every view's board pose
   ``rt_cam_board`` is solved from its dots (``cv2.solvePnP`` IPPE for the planar target, then
   Levenberg-Marquardt, ``cv2.solvePnPRefineLM``). Outlier dots are rejected by the
   calibration's own rule (:func:`runecal.calibrate.robust.classify_observations`: a dot is an
   outlier when ``|r| > max(k_sigma * sigma_hat, min_outlier_px)``, ``sigma_hat`` = 1.4826 MAD
   of the pooled residual coordinates; whole views with too few inliers, too many outliers or
   an RMS far above the median view's are left out), re-fitting until the classification is
   stable. Rejections are counted and listed.
2. **Global test** (noise level). With ``sigma`` the per-coordinate noise the calibration
   measured, ``chi2 = sum |r|^2 / sigma^2`` over the inlier dots has, for a camera that still
   fits, a chi-square distribution with ``dof = sum_v (2 N_v - 6)`` degrees of freedom (6
   pose parameters per view). The detector's centre noise is not a constant of the camera: it
   changes by tens of percent with light, blur and the dots' size in the image. The null
   hypothesis is therefore "the noise is at most ``noise_tolerance`` times the calibration's",
   rejected when ``chi2 / noise_tolerance^2`` exceeds the chi-square quantile at
   ``1 - alpha_global``. The residuals are called unexplainable (verdict *invalid*) when their
   RMS per coordinate is more than ``invalid_noise_ratio`` times ``sigma``.
3. **Spatial test** (where the model no longer fits). The inlier residual vectors are binned
   over the image (``cells`` = 4 x 3 by default). In a cell with ``n`` dots the mean residual
   ``m`` of white noise has per-coordinate variance ``s^2 / n`` (``s^2`` the cell's own
   residual variance about its mean, so that a session noisier than the calibration does not
   look like a model error), so ``T = n |m|^2 / s^2`` is chi-square with 2 degrees of freedom
   (``P(T > t) = exp(-t / 2)``). A cell is flagged when that p-value is below
   ``alpha_spatial / n_cells`` (Bonferroni over the cells). The pose fit removes 6 degrees of
   freedom per view, which only makes the residuals smaller: the test is conservative.
4. **Parameter test** (what moved), when the new photos suffice to calibrate (at least
   ``CalibrationParams.min_views`` views, one tilted beyond ``fronto_parallel_deg``, focal
   sigma within ``max_focal_rel_sigma``: the calibration's own warnings): the intrinsics
   re-estimated from the new photos, ``theta_B``, against the calibration's, ``theta_A``.
   The two are independent estimates, so ``d = theta_B - theta_A`` has covariance
   ``Sigma_A + Sigma_B`` and ``D^2 = d^T (Sigma_A + Sigma_B)^-1 d`` is chi-square with ``I``
   (number of intrinsics) degrees of freedom; flagged when its p-value is below
   ``alpha_params``. Each parameter's ``z = d_i / sqrt(sigma_A,i^2 + sigma_B,i^2)`` names what
   moved (``|z|`` beyond the Bonferroni threshold over ``I`` parameters). Without the
   calibration's full covariance (a camera.yaml without its camera.json) only the
   per-parameter tests are made (Bonferroni), which ignores the correlations of ``Sigma_A``.

Verdict: *invalid* when the target was found in fewer than ``min_views`` images or the
residuals are beyond ``invalid_noise_ratio``; *degraded* when any test rejects (the global
test, a cell, the parameter test) or more than ``max_rejected_view_fraction`` of the views were
left out; *consistent* otherwise. The false-alarm rate of a good camera is at most
``alpha_global + alpha_spatial + alpha_params`` (each test's level is its share of
``CheckParams.alpha``), measured in reports/check.md.

The power of the parameter test has a hard limit: a perturbation ``delta`` of one parameter is
found with probability 95 % at a false-alarm rate of 1 % only when ``delta`` is at least about
``(2.58 + 1.64) = 4.2`` times the combined sigma ``sqrt(sigma_A^2 + sigma_B^2)`` (two-sided
normal test); with a check session as large as the calibration's, that is ``4.2 sqrt 2 = 6``
of the calibration's own sigmas.

Symbols: ``V`` views, ``N_v`` dots of view ``v``, ``I`` intrinsics, ``C`` image cells.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..camera import Camera
from ..observations import Observations
from ..calibrate.robust import classify_observations
from ..calibrate.uncertainty import INTRINSIC_NAMES, intrinsics_vector

__all__ = ["CheckParams", "Reference", "ViewFit", "GlobalTest", "CellTest", "SpatialTest", "ParamChange",
           "ParamTest", "CheckResult", "VERDICTS", "EXIT_CODES", "reference_from_camera", "sheet_from_record",
           "fit_pose", "fit_poses", "global_test", "spatial_test", "parameter_test", "recalibration_test", "check_observations",
           "cell_names"]

#: The verdicts, best first.
VERDICTS = ("consistent", "degraded", "invalid")
#: Exit status of ``runecal check`` per verdict (scripts and CI read it).
EXIT_CODES = {"consistent": 0, "degraded": 3, "invalid": 4}


@dataclass(frozen=True)
class CheckParams:
    """Parameters of the check.

    Attributes
    ----------
    alpha : float, default 0.01
        Total false-alarm probability of a camera that still fits (the three tests share it:
        ``alpha_global = alpha_spatial = alpha / 4``, ``alpha_params = alpha / 2``). Lower it
        for fewer false alarms at the price of missing smaller changes.
    noise_tolerance : float, default 1.5
        The global test accepts centre noise up to this many times the calibration's (new
        light, blur or distances change the detector's noise without any change of the
        camera). 1 makes it a strict test of the calibration's noise level.
    invalid_noise_ratio : float, default 5.0
        Residual RMS (per coordinate) beyond this many times the calibration's noise: the
        model cannot explain the photos at all (another lens, another camera, a broken
        target), verdict *invalid*.
    k_sigma, view_k_sigma, max_view_outlier_fraction, min_points_per_view, min_sigma_px, min_outlier_px
        The calibration's rejection rule (:class:`runecal.calibrate.CalibrationParams`, same
        defaults).
    max_rejection_rounds : int, default 8
        Fit/classify rounds of stage 1.
    min_views : int, default 3
        Fewer views with the target (after rejection): verdict *invalid*.
    max_rejected_view_fraction : float, default 0.25
        More of the views than this rejected as outliers: verdict *degraded*.
    cells : (int, int), default (4, 3)
        Cells across (width, height) of the spatial test. More cells localise better but
        each holds fewer dots.
    min_cell_points : int, default 30
        Cells with fewer inlier dots are not tested.
    """

    alpha: float = 0.01
    noise_tolerance: float = 1.5
    invalid_noise_ratio: float = 5.0
    k_sigma: float = 4.0
    view_k_sigma: float = 2.5
    max_view_outlier_fraction: float = 0.3
    min_points_per_view: int = 12
    min_sigma_px: float = 0.005
    min_outlier_px: float = 0.15
    max_rejection_rounds: int = 8
    min_views: int = 3
    max_rejected_view_fraction: float = 0.25
    cells: tuple[int, int] = (4, 3)
    min_cell_points: int = 30

    def __post_init__(self) -> None:
        if not 0 < self.alpha < 1:
            raise ValueError(f"alpha must be in (0, 1), got {self.alpha}")
        if not self.noise_tolerance >= 1:
            raise ValueError(f"noise_tolerance must be >= 1, got {self.noise_tolerance}")
        if not self.invalid_noise_ratio > self.noise_tolerance:
            raise ValueError(f"invalid_noise_ratio must exceed noise_tolerance, got {self.invalid_noise_ratio}")
        if not self.k_sigma > 0 or not self.view_k_sigma > 0:
            raise ValueError(f"k_sigma and view_k_sigma must be positive, got {self.k_sigma}, {self.view_k_sigma}")
        if self.min_points_per_view < 6:
            raise ValueError(f"min_points_per_view must be >= 6, got {self.min_points_per_view}")
        if self.min_views < 1:
            raise ValueError(f"min_views must be >= 1, got {self.min_views}")
        if not 0 <= self.max_rejected_view_fraction < 1:
            raise ValueError(f"max_rejected_view_fraction must be in [0, 1), got {self.max_rejected_view_fraction}")
        c = tuple(int(v) for v in self.cells)
        if len(c) != 2 or min(c) < 1:
            raise ValueError(f"cells must be two positive ints (across width, height), got {self.cells}")
        object.__setattr__(self, "cells", c)

    @property
    def alpha_global(self) -> float:
        return self.alpha / 4

    @property
    def alpha_spatial(self) -> float:
        return self.alpha / 4

    @property
    def alpha_params(self) -> float:
        return self.alpha / 2


@dataclass(frozen=True)
class Reference:
    """What the calibration being checked measured about itself.

    Attributes
    ----------
    camera : Camera
    noise_sigma_px : float, pixels per coordinate
        Its centre-noise estimate; NaN when the file holds none.
    noise_source : str
        Where ``noise_sigma_px`` comes from (a field name), or why there is none.
    sigma : dict str -> float
        1-sigma of each intrinsic (``fx fy cx cy k1 ...``; pixels, unitless).
    covariance : (I, I) float or None
        Full covariance of the intrinsics in the order of
        :func:`runecal.calibrate.intrinsics_vector`, when known (camera.json).
    target_deformation : runecal.targets.deform.SheetDeformation or None
        The printed sheet as the calibration measured it (camera.json ``target_deformation``:
        print scale, bow), when it estimated one.
    target_measured_scale : float or None
        The scale the calibration was told the print has (``--measured-scale``).
    """

    camera: Camera
    noise_sigma_px: float = float("nan")
    noise_source: str = ""
    sigma: dict = field(default_factory=dict)
    covariance: np.ndarray | None = None
    target_deformation: Any = None
    target_measured_scale: float | None = None

    @property
    def names(self) -> list[str]:
        return INTRINSIC_NAMES(len(self.camera.dist))

    def target_points(self, design: np.ndarray, sheet_size: tuple[float, float],
                      designed: bool = False) -> tuple[np.ndarray, str]:
        """The target's points as the calibration saw the print, and a note saying which.

        ``design`` (P, 3) mm scaled by :attr:`target_measured_scale` and deformed by
        :attr:`target_deformation` (the same print photographed again is bowed and scaled as it
        was: tested against the flat design, its poses leave residuals of tenths of a pixel).
        A deformation measured on a sheet of another size (another target) is not applied.
        With ``designed``: the design itself (photos of another print).
        """
        pts = np.asarray(design, float)
        if designed:
            return pts, "target as designed (flat, exact scale)"
        said = []
        if self.target_measured_scale is not None:
            pts = pts * np.array([self.target_measured_scale, self.target_measured_scale, 1.0])
            said.append(f"measured scale {self.target_measured_scale:.6f}")
        d = self.target_deformation
        if d is not None:
            if not np.allclose(d.sheet_size, sheet_size, rtol=1e-6, atol=1e-6):
                return pts, (f"the calibration's target deformation is for a {d.sheet_size[0]:g} x "
                             f"{d.sheet_size[1]:g} mm sheet, this target is {sheet_size[0]:g} x {sheet_size[1]:g} mm: "
                             "tested against the design")
            pts = d.apply(pts)
            bx, by = d.bow_mm()
            said.append(f"print scale x/y {d.scale_x / d.scale_y:.6f}, bow {bx:+.3f} / {by:+.3f} mm (x / y)")
        if not said:
            return pts, ""
        return pts, "target as the calibration measured the print: " + ", ".join(said)


def _num(v) -> float | None:
    if isinstance(v, (bool, np.bool_)):
        return None
    if isinstance(v, (int, float, np.integer, np.floating)) and np.isfinite(v):
        return float(v)
    return None


def reference_from_camera(camera: Camera, calibration: dict | None = None) -> Reference:
    """The :class:`Reference` of a camera file (its ``extra`` fields) and its camera.json.

    Parameters
    ----------
    camera : Camera
        As read by :func:`runecal.camera.read_camera`; ``noise_sigma_px`` (the calibration's
        degrees-of-freedom corrected noise), else ``rms_per_coordinate_px``, else
        ``rms_per_point_px / sqrt 2`` give the noise; ``sigma_<name>`` the sigmas.
    calibration : dict, optional
        The camera.json document (``runecal calibrate``): ``covariance`` with
        ``covariance_order``, and ``sigma`` when the yaml has none.

    Returns
    -------
    Reference
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a Camera, got {type(camera).__name__}")
    ex = camera.extra
    names = INTRINSIC_NAMES(len(camera.dist))
    noise, src = float("nan"), "the camera file records no noise level (noise_sigma_px, rms_per_coordinate_px)"
    for key, scale in (("noise_sigma_px", 1.0), ("rms_per_coordinate_px", 1.0), ("rms_per_point_px", 2 ** -0.5)):
        v = _num(ex.get(key))
        if v is not None and v > 0:
            noise, src = v * scale, key if scale == 1.0 else f"{key} / sqrt(2)"
            break
    sigma = {n: _num(ex.get(f"sigma_{n}")) for n in names}
    sigma = {k: v for k, v in sigma.items() if v is not None}
    cov = None
    if isinstance(calibration, dict):
        if not sigma and isinstance(calibration.get("sigma"), dict):
            sigma = {k: float(v) for k, v in calibration["sigma"].items() if k in names and _num(v) is not None}
        c, order = calibration.get("covariance"), calibration.get("covariance_order")
        if c is not None and order is not None:
            c = np.asarray(c, float)
            if c.shape == (len(order), len(order)) and list(order) == names and np.all(np.isfinite(c)):
                cov = c
    fit = calibration.get("target_deformation") if isinstance(calibration, dict) else None
    deformation = sheet_from_record(fit.get("deformation") if isinstance(fit, dict) else None)
    return Reference(camera=camera, noise_sigma_px=noise, noise_source=src, sigma=sigma, covariance=cov,
                     target_deformation=deformation, target_measured_scale=_num(ex.get("target_measured_scale")))


def sheet_from_record(raw):
    """The printed sheet a calibration or rig file records (``SheetDeformation.to_dict()``, or
    that as a JSON string, as FileStorage holds it), or None when there is none, it is flat or
    it is malformed."""
    import json

    from ..targets.deform import SheetDeformation

    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except ValueError:
            return None
    if not isinstance(raw, dict):
        return None
    try:
        sheet = SheetDeformation.from_dict(raw)
    except ValueError:
        return None
    return None if sheet.is_flat else sheet


# ------------------------------------------------------------------------------------------
# Stage 1: pose-only fit with robust rejection
# ------------------------------------------------------------------------------------------

def fit_pose(camera: Camera, p_board: np.ndarray, q: np.ndarray, rt0: np.ndarray | None = None) -> np.ndarray:
    """Board pose of one view with the intrinsics fixed.

    Parameters
    ----------
    camera : Camera
    p_board : (N, 3) float, mm, board frame (a deformed sheet's points: z near 0)
    q : (N, 2) float, pixels
    rt0 : (6,) float, optional
        Starting pose (else planar PnP, ``cv2.SOLVEPNP_IPPE``, on the points' plane
        projection; the refinement then uses them as they are).

    Returns
    -------
    rt_cam_board : (6,) float
        Board -> camera (Rodrigues rad, mm); NaN when fewer than 4 dots or PnP failed.
    """
    import cv2

    p = np.ascontiguousarray(np.asarray(p_board, float).reshape(-1, 3))
    q = np.ascontiguousarray(np.asarray(q, float).reshape(-1, 2))
    if len(p) < 4:
        return np.full(6, np.nan)
    dist = camera.dist if len(camera.dist) else None
    if rt0 is not None and np.all(np.isfinite(rt0)):
        r, t = np.asarray(rt0[:3], float).reshape(3, 1).copy(), np.asarray(rt0[3:], float).reshape(3, 1).copy()
    else:
        try:
            flat = p.copy()
            flat[:, 2] = 0.0  # IPPE takes a plane; a bowed sheet is within millimetres of it
            ok, r, t = cv2.solvePnP(flat, q, camera.K, dist, flags=cv2.SOLVEPNP_IPPE)
        except cv2.error:
            ok = False
        if not ok:
            return np.full(6, np.nan)
    try:
        r, t = cv2.solvePnPRefineLM(p, q, camera.K, dist, r, t,
                                    criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-12))
    except cv2.error:
        return np.full(6, np.nan)
    return np.r_[np.ravel(r), np.ravel(t)]


@dataclass(frozen=True)
class ViewFit:
    """Stage 1's result.

    Attributes
    ----------
    rt_cam_board : (V, 6) float
        Pose of every view (NaN rows for views left out).
    residuals : tuple of V (N_v, 2) float, pixels
        ``q_hat - q`` of every dot (NaN rows in views left out).
    inlier : tuple of V (N_v,) bool
    view_used : (V,) bool
    view_reason : tuple of V str
        Why a view was left out ("" if used).
    sigma_hat_px : float, pixels per coordinate
        Robust noise of this session (1.4826 MAD of the inlier residual coordinates).
    n_rejected_dots : int
        Outlier dots in the views used.
    """

    rt_cam_board: np.ndarray
    residuals: tuple
    inlier: tuple
    view_used: np.ndarray
    view_reason: tuple
    sigma_hat_px: float
    n_rejected_dots: int

    def view_rms_per_point_px(self) -> np.ndarray:
        """(V,) per-point RMS of each view's inliers, pixels (NaN for views left out)."""
        out = np.full(len(self.residuals), np.nan)
        for v, (r, m) in enumerate(zip(self.residuals, self.inlier)):
            if self.view_used[v] and m.any():
                out[v] = float(np.sqrt(np.mean(np.sum(r[m] ** 2, axis=1))))
        return out


def fit_poses(camera: Camera, obs: Observations, points: np.ndarray, params: CheckParams = CheckParams()) -> ViewFit:
    """Stage 1: pose per view with fixed intrinsics, outliers rejected by the calibration's rule.

    Parameters
    ----------
    camera : Camera
    obs : Observations
        Its ``image_size`` must be ``camera.size``.
    points : (P, 3) float, mm, board frame
    params : CheckParams

    Returns
    -------
    ViewFit
    """
    V = obs.n_views
    active = np.array([len(q) >= params.min_points_per_view for q in obs.q], bool)
    reason = ["" if active[v] else f"only {len(obs.q[v])} dots detected (< {params.min_points_per_view})"
              for v in range(V)]
    inlier = [np.full(len(q), bool(active[v])) for v, q in enumerate(obs.q)]
    rt = np.full((V, 6), np.nan)
    res = [np.full((len(q), 2), np.nan) for q in obs.q]
    sigma = float("nan")
    for _ in range(params.max_rejection_rounds):
        for v in np.flatnonzero(active):
            m = inlier[v]
            P = points[obs.point_index[v]]
            rt[v] = fit_pose(camera, P[m], obs.q[v][m], rt[v] if np.all(np.isfinite(rt[v])) else None)
            if not np.all(np.isfinite(rt[v])):
                active[v] = False
                reason[v] = "no pose (PnP failed)"
                res[v] = np.full((len(m), 2), np.nan)
                continue
            res[v] = camera.project_board(rt[v], P) - obs.q[v]
        if not active.any():
            break
        new, view_ok, sigma, why = classify_observations(res, list(obs.weight), active, inlier, params.k_sigma,
                                                         params.view_k_sigma, params.max_view_outlier_fraction,
                                                         params.min_points_per_view, params.min_sigma_px,
                                                         params.min_outlier_px)
        changed = False
        for v in np.flatnonzero(active):
            if not view_ok[v]:
                active[v] = False
                reason[v] = why[v]
                changed = True
            elif not np.array_equal(new[v], inlier[v]):
                changed = True
            inlier[v] = new[v] if active[v] else np.zeros(len(new[v]), bool)
        if not changed:
            break
    for v in range(V):
        if not active[v]:
            rt[v] = np.nan
            res[v] = np.full((len(obs.q[v]), 2), np.nan)
            inlier[v] = np.zeros(len(obs.q[v]), bool)
    n_rej = int(sum(int((~inlier[v]).sum()) for v in range(V) if active[v]))
    return ViewFit(rt_cam_board=rt, residuals=tuple(res), inlier=tuple(inlier), view_used=active,
                   view_reason=tuple(reason), sigma_hat_px=float(sigma), n_rejected_dots=n_rej)


# ------------------------------------------------------------------------------------------
# Stage 2: global test
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GlobalTest:
    """Stage 2: the residuals against the calibration's noise level.

    Attributes
    ----------
    chi2 : float
        ``sum |r|^2 / sigma^2`` over the inlier dots (NaN without a noise level).
    dof : int
        ``sum_v (2 N_v - 6)``.
    sigma_px : float, pixels per coordinate
        The calibration's noise used.
    rms_per_coordinate_px, rms_per_point_px : float, pixels
        Of the inlier residuals.
    noise_ratio : float
        ``sqrt(chi2 / dof)``: this session's noise in units of the calibration's.
    p_value : float
        ``P(chi2_dof > chi2 / noise_tolerance^2)`` (NaN without a noise level).
    rejected : bool
        ``p_value < alpha_global``.
    invalid : bool
        ``noise_ratio > invalid_noise_ratio``.
    """

    chi2: float
    dof: int
    sigma_px: float
    rms_per_coordinate_px: float
    rms_per_point_px: float
    noise_ratio: float
    p_value: float
    rejected: bool
    invalid: bool


def global_test(fit: ViewFit, sigma_px: float, params: CheckParams = CheckParams()) -> GlobalTest:
    """Stage 2 (module docstring). ``sigma_px`` NaN: the RMS only, no test."""
    from scipy.stats import chi2 as chi2_dist

    r = [fit.residuals[v][fit.inlier[v]] for v in range(len(fit.residuals)) if fit.view_used[v]]
    n = [len(a) for a in r]
    rr = np.concatenate(r) if r else np.zeros((0, 2))
    dof = int(sum(2 * k - 6 for k in n))
    ss = float(np.sum(rr ** 2))
    rms_c = float(np.sqrt(ss / max(2 * len(rr), 1))) if len(rr) else float("nan")
    if not (np.isfinite(sigma_px) and sigma_px > 0) or dof <= 0:
        return GlobalTest(float("nan"), dof, float(sigma_px), rms_c, rms_c * np.sqrt(2), float("nan"), float("nan"),
                          False, False)
    chi2 = ss / sigma_px ** 2
    ratio = float(np.sqrt(chi2 / dof))
    p = float(chi2_dist.sf(chi2 / params.noise_tolerance ** 2, dof))
    return GlobalTest(chi2, dof, float(sigma_px), rms_c, rms_c * np.sqrt(2), ratio, p,
                      bool(p < params.alpha_global), bool(ratio > params.invalid_noise_ratio))


# ------------------------------------------------------------------------------------------
# Stage 3: spatial test
# ------------------------------------------------------------------------------------------

_COLS = {1: ["centre"], 2: ["left", "right"], 3: ["left", "centre", "right"],
         4: ["left", "centre-left", "centre-right", "right"]}
_ROWS = {1: ["middle"], 2: ["top", "bottom"], 3: ["top", "middle", "bottom"],
         4: ["top", "upper-middle", "lower-middle", "bottom"]}


def cell_names(cells: tuple[int, int]) -> list[list[str]]:
    """(rows, cols) names of the cells of a ``cells = (across, down)`` grid, e.g. "top-left"."""
    nx, ny = cells
    cols = _COLS.get(nx, [f"column {i + 1}" for i in range(nx)])
    rows = _ROWS.get(ny, [f"row {j + 1}" for j in range(ny)])
    return [[f"{rows[j]} {cols[i]}" if nx > 1 and ny > 1 else (rows[j] if nx == 1 else cols[i])
             for i in range(nx)] for j in range(ny)]


@dataclass(frozen=True)
class CellTest:
    """One image cell of stage 3.

    Attributes
    ----------
    name : str
        "top left", "middle centre-right", ...
    row, col : int
    n : int
        Inlier dots in the cell.
    mean_px : (2,) float, pixels
        Mean residual vector ``q_hat - q``.
    stderr_px : float, pixels per coordinate
        ``s / sqrt(n)``.
    T : float
        ``n |m|^2 / s^2`` (chi-square, 2 dof).
    p_value : float
    flagged : bool
    """

    name: str
    row: int
    col: int
    n: int
    mean_px: np.ndarray
    stderr_px: float
    T: float
    p_value: float
    flagged: bool


@dataclass(frozen=True)
class SpatialTest:
    """Stage 3: every cell, the threshold used, and the flagged regions."""

    cells: tuple
    grid: tuple[int, int]
    threshold_p: float

    @property
    def flagged(self) -> list[str]:
        return [c.name for c in self.cells if c.flagged]

    @property
    def rejected(self) -> bool:
        return any(c.flagged for c in self.cells)


def spatial_test(fit: ViewFit, q: tuple, image_size: tuple[int, int], params: CheckParams = CheckParams()) -> SpatialTest:
    """Stage 3 (module docstring).

    Parameters
    ----------
    fit : ViewFit
    q : tuple of V (N_v, 2) float, pixels
        The measured dots (cell membership).
    image_size : (int, int)
    """
    nx, ny = params.cells
    w, h = image_size
    r = [fit.residuals[v][fit.inlier[v]] for v in range(len(q)) if fit.view_used[v]]
    pos = [q[v][fit.inlier[v]] for v in range(len(q)) if fit.view_used[v]]
    rr = np.concatenate(r) if r else np.zeros((0, 2))
    qq = np.concatenate(pos) if pos else np.zeros((0, 2))
    ix = np.clip(((qq[:, 0] + 0.5) / w * nx).astype(int), 0, nx - 1)
    iy = np.clip(((qq[:, 1] + 0.5) / h * ny).astype(int), 0, ny - 1)
    names = cell_names((nx, ny))
    tested = sum(int(np.sum((ix == i) & (iy == j)) >= params.min_cell_points) for j in range(ny) for i in range(nx))
    thr = params.alpha_spatial / max(tested, 1)
    out = []
    for j in range(ny):
        for i in range(nx):
            m = (ix == i) & (iy == j)
            n = int(m.sum())
            if n < params.min_cell_points:
                out.append(CellTest(names[j][i], j, i, n, np.full(2, np.nan), float("nan"), float("nan"),
                                    float("nan"), False))
                continue
            mean = rr[m].mean(axis=0)
            s2 = float(np.sum((rr[m] - mean) ** 2) / (2 * (n - 1)))
            T = float(n * np.sum(mean ** 2) / s2) if s2 > 0 else float("inf")
            p = float(np.exp(-T / 2))
            out.append(CellTest(names[j][i], j, i, n, mean, float(np.sqrt(s2 / n)), T, p, bool(p < thr)))
    return SpatialTest(cells=tuple(out), grid=(nx, ny), threshold_p=thr)


# ------------------------------------------------------------------------------------------
# Stage 4: parameter test
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParamChange:
    """One intrinsic, calibration (A) against the new photos (B).

    Attributes
    ----------
    name : str
    a, b : float
        Values (pixels for fx fy cx cy, unitless distortion).
    sigma_a, sigma_b : float
        1-sigma of each (NaN when unknown).
    diff : float
        ``b - a``.
    z : float
        ``diff / sqrt(sigma_a^2 + sigma_b^2)``: sigmas of both calibrations combined.
    z_a : float
        ``diff / sigma_a``: sigmas of the calibration being checked.
    moved : bool
        ``|z|`` beyond the Bonferroni threshold.
    """

    name: str
    a: float
    b: float
    sigma_a: float
    sigma_b: float
    diff: float
    z: float
    z_a: float
    moved: bool


@dataclass(frozen=True)
class ParamTest:
    """Stage 4; falsy (with ``reason``) when the new photos do not suffice to calibrate.

    Attributes
    ----------
    rows : tuple of ParamChange
    D2 : float
        Mahalanobis ``d^T (Sigma_A + Sigma_B)^-1 d`` (NaN without ``Sigma_A``).
    dof : int
    p_value : float
        Of ``D2`` (chi-square, ``dof``), or Bonferroni ``I min_i p_i`` when only sigmas are known.
    method : str
        "mahalanobis" or "per-parameter (Bonferroni)".
    z_threshold : float
        ``|z|`` that names a parameter as moved.
    rejected : bool
    reason : str
    camera_b : Camera or None
        The re-estimated camera.
    """

    rows: tuple = ()
    D2: float = float("nan")
    dof: int = 0
    p_value: float = float("nan")
    method: str = ""
    z_threshold: float = float("nan")
    rejected: bool = False
    reason: str = ""
    camera_b: Camera | None = None

    def __bool__(self) -> bool:
        return not self.reason

    @property
    def moved(self) -> list[str]:
        """Parameters named as moved: ``|z|`` over threshold; if only the joint test rejects,
        the two with the largest ``|z|``."""
        named = [r.name for r in self.rows if r.moved]
        if self.rejected and not named:
            top = sorted((r for r in self.rows if np.isfinite(r.z)), key=lambda r: -abs(r.z))[:2]
            named = [f"{r.name} (jointly)" for r in top]
        return named


def parameter_test(ref: Reference, camera_b: Camera, sigma_b: dict, cov_b: np.ndarray | None,
                   params: CheckParams = CheckParams()) -> ParamTest:
    """Stage 4: the re-estimated intrinsics against the calibration's (module docstring).

    Parameters
    ----------
    ref : Reference
        The calibration (A).
    camera_b : Camera
        Re-estimated from the new photos, same lens model as ``ref.camera``.
    sigma_b : dict str -> float
    cov_b : (I, I) float or None
    params : CheckParams
    """
    from scipy.stats import chi2 as chi2_dist
    from scipy.stats import norm

    if len(camera_b.dist) != len(ref.camera.dist):
        raise ValueError(f"camera_b has {len(camera_b.dist)} distortion coefficients, the calibration "
                         f"{len(ref.camera.dist)}")
    names = ref.names
    a, b = intrinsics_vector(ref.camera), intrinsics_vector(camera_b)
    sa = np.array([ref.sigma.get(n, np.nan) for n in names], float)
    sb = np.array([sigma_b.get(n, np.nan) for n in names], float)
    d = b - a
    both = np.where(np.isfinite(sa), sa ** 2, 0.0) + np.where(np.isfinite(sb), sb ** 2, 0.0)
    known = np.isfinite(sa) | np.isfinite(sb)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(known & (both > 0), d / np.sqrt(both), np.nan)
        za = np.where(np.isfinite(sa) & (sa > 0), d / sa, np.nan)
    I = int(np.isfinite(z).sum())
    if I == 0:
        return ParamTest(reason="no parameter sigmas in either calibration", camera_b=camera_b)
    zthr = float(norm.isf(params.alpha_params / (2 * I)))
    rows = tuple(ParamChange(n, float(a[i]), float(b[i]), float(sa[i]), float(sb[i]), float(d[i]), float(z[i]),
                             float(za[i]), bool(np.isfinite(z[i]) and abs(z[i]) > zthr)) for i, n in enumerate(names))
    if ref.covariance is not None and cov_b is not None and np.shape(cov_b) == ref.covariance.shape:
        S = ref.covariance + np.asarray(cov_b, float)
        sc = 1.0 / np.sqrt(np.diag(S))
        D2 = float((d * sc) @ np.linalg.solve(S * sc[:, None] * sc[None, :], d * sc))
        p = float(chi2_dist.sf(D2, len(d)))
        return ParamTest(rows=rows, D2=D2, dof=len(d), p_value=p, method="mahalanobis", z_threshold=zthr,
                         rejected=bool(p < params.alpha_params), camera_b=camera_b)
    pz = 2 * norm.sf(np.abs(z[np.isfinite(z)]))
    p = float(min(1.0, I * float(np.min(pz))))
    return ParamTest(rows=rows, dof=I, p_value=p, method="per-parameter (Bonferroni)", z_threshold=zthr,
                     rejected=bool(p < params.alpha_params), camera_b=camera_b)


# ------------------------------------------------------------------------------------------
# All stages
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CheckResult:
    """Everything :func:`check_observations` found.

    Attributes
    ----------
    verdict : str
        One of :data:`VERDICTS`.
    reasons : tuple of str
        Why (one line per test that rejected; empty when consistent).
    reference : Reference
    observations : Observations
    fit : ViewFit
    global_ : GlobalTest
    spatial : SpatialTest
    params_test : ParamTest
        Falsy with its reason when the new photos did not suffice.
    noise_sigma_px : float, pixels per coordinate
        The noise level the tests used.
    noise_source : str
    notes : tuple of str
    params : CheckParams
    """

    verdict: str
    reasons: tuple
    reference: Reference
    observations: Observations
    fit: ViewFit
    global_: GlobalTest
    spatial: SpatialTest
    params_test: ParamTest
    noise_sigma_px: float
    noise_source: str
    notes: tuple
    params: CheckParams

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.verdict]


def check_observations(ref: Reference, obs: Observations, points: np.ndarray, params: CheckParams = CheckParams(),
                       recalibration=None, n_images: int | None = None) -> CheckResult:
    """Check a calibration on new observations (stages 1-4 of the module docstring).

    Parameters
    ----------
    ref : Reference
        The calibration being checked.
    obs : Observations
        Dots detected in the new photos (with ``ref.camera``); ``image_size`` must be the
        camera's.
    points : (P, 3) float, mm, board frame
    params : CheckParams
    recalibration : CalibrationResult, ParamTest or None
        Stage 4's input: the calibration of the new photos (``runecal.calibrate.calibrate``
        on ``obs``, same lens model), or a falsy :class:`ParamTest` saying why there is none.
        None: stage 4 is not run ("not asked").
    n_images : int, optional
        Images looked at (default ``obs.n_views``; images without the target have no view).

    Returns
    -------
    CheckResult

    Raises
    ------
    ValueError
        If the image size differs from the camera's, or ``points`` is malformed.
    """
    if not isinstance(ref, Reference):
        raise TypeError(f"ref must be a Reference, got {type(ref).__name__}")
    if not isinstance(obs, Observations):
        raise TypeError(f"obs must be Observations, got {type(obs).__name__}")
    if not isinstance(params, CheckParams):
        raise TypeError(f"params must be CheckParams, got {type(params).__name__}")
    points = np.asarray(points, float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (P, 3), got shape {points.shape}")
    cam = ref.camera
    if tuple(obs.image_size) != tuple(cam.size):
        raise ValueError(f"the images are {obs.image_size[0]}x{obs.image_size[1]}, the camera is for "
                         f"{cam.size[0]}x{cam.size[1]}")
    notes: list[str] = []
    fit = fit_poses(cam, obs, points, params)                                       # 1.
    sigma, src = ref.noise_sigma_px, ref.noise_source
    if not np.isfinite(sigma):
        notes.append(f"{src}: the global test uses this session's own noise (1.4826 MAD of its residuals), so "
                     "it cannot see a change of noise level")
        sigma, src = fit.sigma_hat_px, "this session's residuals (1.4826 MAD)"
    g = global_test(fit, sigma, params)                                             # 2.
    sp = spatial_test(fit, obs.q, obs.image_size, params)                           # 3.
    if recalibration is None:                                                       # 4.
        pt = ParamTest(reason="not asked")
    elif isinstance(recalibration, ParamTest):
        pt = recalibration
    else:
        pt = recalibration_test(ref, recalibration, params)
    n_used = int(fit.view_used.sum())
    n_views = obs.n_views
    n_img = n_views if n_images is None else int(n_images)
    reasons: list[str] = []
    verdict = "consistent"
    if n_used < params.min_views:
        verdict = "invalid"
        reasons.append(f"the target was usable in {n_used} of {n_img} images (< {params.min_views})")
    elif g.invalid:
        verdict = "invalid"
        reasons.append(f"residual RMS {g.rms_per_coordinate_px:.3g} px per coordinate is {g.noise_ratio:.1f}x the "
                       f"calibration's noise {g.sigma_px:.3g} px (> {params.invalid_noise_ratio:g}x): the model does "
                       "not describe these photos")
    else:
        if g.rejected:
            reasons.append(f"residuals {g.noise_ratio:.2f}x the calibration's noise (p = {g.p_value:.2g} against "
                           f"<= {params.noise_tolerance:g}x)")
        if sp.rejected:
            reasons.append("systematic residuals in " + ", ".join(sp.flagged))
        if pt and pt.rejected:
            reasons.append(f"intrinsics moved (p = {pt.p_value:.2g}, {pt.method}): " + ", ".join(
                f"{r.name} {r.z:+.1f} sigma" for r in pt.rows if r.name in {m.split(' ')[0] for m in pt.moved}))
        n_rej = n_views - n_used
        if n_views and n_rej > params.max_rejected_view_fraction * n_views:
            reasons.append(f"{n_rej} of {n_views} views rejected as outliers (> "
                           f"{100 * params.max_rejected_view_fraction:.0f}%)")
        if reasons:
            verdict = "degraded"
    return CheckResult(verdict=verdict, reasons=tuple(reasons), reference=ref, observations=obs, fit=fit, global_=g,
                       spatial=sp, params_test=pt, noise_sigma_px=float(sigma), noise_source=src, notes=tuple(notes),
                       params=params)


def recalibration_test(ref: Reference, result, params: CheckParams = CheckParams(), calib_params=None) -> ParamTest:
    """Stage 4 from a :class:`runecal.calibrate.CalibrationResult` of the new photos.

    The new photos suffice when the calibration of them is not weak by its own standards
    (:class:`runecal.calibrate.CalibrationParams`): at least ``min_views`` views used, one view
    tilted beyond ``fronto_parallel_deg``, ``sigma(fx) / fx <= max_focal_rel_sigma``.
    """
    from ..calibrate.checks import view_tilts_deg

    cp = calib_params if calib_params is not None else result.params
    rt = np.asarray(result.rt_cam_board, float)
    used = np.all(np.isfinite(rt), axis=1)
    why = []
    if used.sum() < cp.min_views:
        why.append(f"only {int(used.sum())} views usable for a calibration (< {cp.min_views})")
    tilts = view_tilts_deg(rt[used])
    if len(tilts) and np.nanmax(tilts) < cp.fronto_parallel_deg:
        why.append(f"no view tilted beyond {cp.fronto_parallel_deg:g} deg (max {np.nanmax(tilts):.1f})")
    sfx = result.sigma.get("fx") if result.sigma else None
    if sfx is not None and result.camera.fx > 0 and sfx / result.camera.fx > cp.max_focal_rel_sigma:
        why.append(f"sigma(fx)/fx = {100 * sfx / result.camera.fx:.2f}% (> {100 * cp.max_focal_rel_sigma:.2f}%)")
    if len(result.camera.dist) != len(ref.camera.dist):
        why.append(f"lens model differs ({len(result.camera.dist)} vs {len(ref.camera.dist)} coefficients)")
    if why:
        return ParamTest(reason="the new photos do not suffice to re-estimate the intrinsics: " + "; ".join(why),
                         camera_b=result.camera)
    return parameter_test(ref, result.camera, dict(result.sigma), result.covariance, params)
