"""Mono calibration: Zhang -> robust non-linear refinement -> re-localisation loop -> final solve.

The pipeline, stages numbered in the order they run:

1. observations (:mod:`.observations`);
2. Zhang initialisation (:mod:`.zhang`) then non-linear refinement with the chosen lens model
   (mrcal's solver, :mod:`.mrcal_solve`);
3. the refinement loop proposed at the end of section 3.2 of Bergamasco et al. (PAMI 2016):
   with the current model, re-localise the dot centres where conics are true conics again
   (undistorted), remove the perspective bias of the ellipse centre with the current pose, map
   back through the distortion, re-calibrate; repeat until the model stops moving. The image
   work is a callable hook ``relocalize(camera, rt_cam_board) -> Observations`` so the loop is
   independent of the detector (:mod:`runecal.loop` plugs the images in through
   :func:`runecal.loop.relocalize.image_relocalizer`);
4. robust rejection of dots and whole views (:mod:`.robust`), every rejection with its reason;
5. final solve and uncertainty from mrcal (projection uncertainty) and from the Jacobian
   (per-parameter sigma, :mod:`.uncertainty`).

Symbols: ``V`` views, ``P`` target points, ``N_i`` observations of view i, ``I`` intrinsics.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..camera import Camera
from ..errors import CalibrationError
from .checks import session_warnings
from .deform import (DEFORMATION_CHOICES, DeformationFit, FreePointsFit, auto_deformation, fit_deformation,
                     fit_free_points, undetermined_reason)
from .mrcal_solve import MrcalSolution, build_cameramodel, mrcal_lensmodel, project_points, solve_mrcal
from ..observations import Observations
from .robust import RejectedPoint, RejectedView, classify_observations
from .uncertainty import (INTRINSIC_NAMES, camera_from_intrinsics, intrinsics_covariance,
                          projection_error_vs_truth)
from .zhang import ZhangResult, zhang_init

__all__ = ["CalibrationParams", "IterationRecord", "CalibrationResult", "calibrate", "LENS_MODEL_CHOICES"]

LENS_MODEL_CHOICES = ("opencv4", "opencv5", "opencv8", "opencv12", "splined")
_NDIST = {"opencv4": 4, "opencv5": 5, "opencv8": 8, "opencv12": 12}


@dataclass(frozen=True)
class CalibrationParams:
    """Parameters of the mono calibration.

    Attributes
    ----------
    model : str
        ``opencv4`` (k1 k2 p1 p2: exactly Kalibr's pinhole-radtan), ``opencv5`` (default:
        k1 k2 p1 p2 k3, right for most lenses), ``opencv8`` (rational
        k4..k6: wide angle), ``opencv12`` (thin prism s1..s4: decentred/cheap lenses), or
        ``splined`` (mrcal's splined stereographic model: any lens, needs data over the whole
        image).
    k_sigma : float, multiples of the noise sigma per coordinate
        A dot is rejected when its 2-D residual exceeds ``k_sigma * sigma_hat``. 4 rejects
        3.4e-4 of good dots; lower it (3) for dirty data, raise it (5) for very few dots.
    view_k_sigma : float
        A view is rejected when its RMS per coordinate exceeds ``view_k_sigma`` times the
        median view RMS (and ``min_outlier_px``): blurred or mis-associated views.
    max_view_outlier_fraction : float in (0, 1)
        A view is rejected when more of its dots than this are outliers.
    min_points_per_view : int
        Views with fewer usable dots are rejected (a pose has 6 unknowns; 12 dots keep a
        view's pose well determined).
    max_rejection_rounds : int
        Solve/classify rounds of the robust stage (it stops earlier once nothing changes).
    min_sigma_px : float, pixels
        Floor of the noise estimate used for rejection (noise-free data).
    min_outlier_px : float, pixels
        A dot whose residual is below this is never an outlier, whatever ``k_sigma`` says:
        real centre noise varies with dot size and blur (heavier tails than one Gaussian),
        and rejecting 0.05 px residuals only throws data away. Lower it for very clean data.
    max_iterations : int
        Re-localisation iterations (stage 3); 0 disables the loop.
    tol_px : float, pixels
        The loop stops when successive models' projections differ by less than this (RMS
        over the image).
    focal : float or None, pixels
        Known approximate focal length: skips Zhang's closed form (use when all views are
        nearly fronto-parallel).
    min_views : int
        Fewer usable views raise a warning.
    fronto_parallel_deg : float, degrees
        A warning when no view is tilted more than this.
    corner_fraction : float
        Size of an image "corner" (fraction of width and height) for the coverage warning.
    max_focal_rel_sigma : float
        A warning when sigma(fx)/fx exceeds this.
    spline_grid : (int, int)
        Knots (Nx, Ny) of the splined model.
    spline_coverage : float
        A warning (splined) when fewer of the knot cells than this hold data.
    deformation : str
        How the printed target is taken to differ from its description
        (:mod:`runecal.calibrate.deform`): ``auto`` (default: the richest of none / x-y print
        scale / quadratic / cubic / quartic height field that the session determines and the
        data prefer), ``none`` (the target is exactly as described: only for targets known to
        be flat and exact, e.g. glass), or one model by name (``scale``, ``bow``,
        ``quadratic``, ``cubic``, ``quartic``). Ordinary prints on paper or foam board are off
        by 0.05-0.3 % in scale and bow by 0.5-3 mm, which without a model moves the
        projection by pixels.
    loop_min_gain : float
        The re-localisation loop's result is kept only when it lowers the inlier RMS by this
        fraction and the dots it keeps carry 90 % of the first solve's information (the sum
        of ``1 / sigma_i^2`` under the noise model); otherwise the first solve on the detector's
        bias-corrected centres is the result. The loop lowers it by ~40 % where its model fits
        the pixels (linear images); on demosaiced JPEGs it gains under 1 %.
    view_noise : bool
        Weigh each view by its own centre noise (default): a view of small or blurred dots
        measures its centres several times worse than a close, sharp one (on demosaiced JPEGs
        0.01 to 0.1 px), and least squares with equal weights lets the noisy views set the
        lens. After each robust solve every view's noise ``s_v`` is estimated from its inlier
        residuals (robust, corrected for its pose's 6 unknowns, shrunk towards the pooled
        level by :data:`VIEW_NOISE_PRIOR` coordinates) and its dots weighted by
        ``s_pool / s_v``; the rejection threshold then follows each view's own noise. False:
        every dot weighs the same (as OpenCV and mrcal do).
    measured_scale : float or None
        Printed length / designed length of the target's scale bar (along the sheet's x), as
        measured by the user: scales the whole target (the x/y ratio is estimated from the
        images). It changes only the distances (poses, baselines), never the intrinsics.
    """

    model: str = "opencv5"
    k_sigma: float = 4.0
    view_k_sigma: float = 2.5
    max_view_outlier_fraction: float = 0.3
    min_points_per_view: int = 12
    max_rejection_rounds: int = 8
    min_sigma_px: float = 0.005
    min_outlier_px: float = 0.15
    max_iterations: int = 5
    tol_px: float = 0.005
    focal: float | None = None
    min_views: int = 8
    fronto_parallel_deg: float = 15.0
    corner_fraction: float = 0.15
    max_focal_rel_sigma: float = 0.01
    spline_grid: tuple[int, int] = (16, 12)
    spline_coverage: float = 0.8
    deformation: str = "auto"
    measured_scale: float | None = None
    loop_min_gain: float = 0.05
    view_noise: bool = True

    def __post_init__(self) -> None:
        if self.model not in LENS_MODEL_CHOICES:
            raise ValueError(f"model must be one of {LENS_MODEL_CHOICES}, got {self.model!r}")
        if not self.k_sigma > 0 or not self.view_k_sigma > 0:
            raise ValueError(f"k_sigma and view_k_sigma must be positive, got {self.k_sigma}, {self.view_k_sigma}")
        if not 0 < self.max_view_outlier_fraction < 1:
            raise ValueError(f"max_view_outlier_fraction must be in (0, 1), got {self.max_view_outlier_fraction}")
        if self.max_iterations < 0:
            raise ValueError(f"max_iterations must be >= 0, got {self.max_iterations}")
        if self.min_points_per_view < 6:
            raise ValueError(f"min_points_per_view must be >= 6, got {self.min_points_per_view}")
        if self.focal is not None and not self.focal > 0:
            raise ValueError(f"focal must be positive (pixels), got {self.focal}")
        if self.deformation not in DEFORMATION_CHOICES:
            raise ValueError(f"deformation must be one of {DEFORMATION_CHOICES}, got {self.deformation!r}")
        if self.measured_scale is not None and not (np.isfinite(self.measured_scale)
                                                     and 0.9 < self.measured_scale < 1.1):
            raise ValueError(f"measured_scale must be a ratio within 10 % of 1, got {self.measured_scale!r}")


@dataclass(frozen=True)
class IterationRecord:
    """State after one pass of the refinement loop (iteration 0: before any re-localisation).

    Attributes
    ----------
    iteration : int
    camera : Camera
        The OpenCV-model estimate after this pass.
    rms_per_coordinate_px, rms_per_point_px : float, pixels
        Inlier residual RMS (mrcal's and OpenCV's definitions).
    n_inliers : int
    n_rejected_points, n_rejected_views : int
    change_px : float, pixels
        RMS over the image of the projection change from the previous pass (NaN for pass 0).
    """

    iteration: int
    camera: Camera
    rms_per_coordinate_px: float
    rms_per_point_px: float
    n_inliers: int
    n_rejected_points: int
    n_rejected_views: int
    change_px: float


@dataclass(frozen=True)
class CalibrationResult:
    """A mono calibration.

    Attributes
    ----------
    camera : Camera
        The estimate in OpenCV form (for ``splined``: the opencv8 fit that seeded the spline;
        the splined model itself is ``mrcal_model``). ``camera.extra`` holds the RMS values
        and sigmas as written to camera.yaml.
    lens_model : str
        The model asked for.
    lensmodel_mrcal : str
    intrinsics : (I,) float
        Final intrinsics in mrcal's layout.
    rt_cam_board : (V, 6) float
        Board -> camera pose of every input view; NaN rows for rejected views.
    observations : Observations
        The final observations (after the last re-localisation), all input views, with the
        input's detection evidence; weight 0 for every point the robust stage rejected.
    inlier : tuple of V (N_i,) bool
    residuals : tuple of V (N_i, 2) float, pixels
        ``q_hat - q`` of every final observation (NaN for rejected views).
    rms_per_coordinate_px : float
        mrcal's RMS: sqrt(mean r^2) over the u and v residuals of the inliers.
    rms_per_point_px : float
        OpenCV's RMS: sqrt(mean |r|^2) over inlier points (= sqrt(2) x per coordinate).
    noise_sigma_px : float
        Robust noise estimate per coordinate (1.4826 MAD).
    sigma : dict of str -> float
        1-sigma of each intrinsic (opencv models; pixels for fx..cy).
    covariance : (I, I) float or None
    rejected_points, rejected_views : tuple
        :class:`RejectedPoint`, :class:`RejectedView`.
    history : tuple of IterationRecord
    converged : bool
        The refinement loop met ``tol_px`` (True when the loop was not asked for).
    convergence : str
        How the loop ended ('' without a loop): the last pass's change under ``tol_px``, a
        convergence probe (:func:`_probe_shift`), the loop not kept, or the pass limit.
    warnings : tuple of str
    zhang : ZhangResult
    solution : MrcalSolution
        The final mrcal solve (its ``optimization_inputs`` give the uncertainty).
    params : CalibrationParams
    deformation : DeformationFit or None
        The target's estimated print scale and height field with sigmas (None when the
        deformation model is ``none``); ``deformation.deformation.apply(points)`` are the
        target points every solve used.
    deformation_notes : tuple of str
        How ``auto`` chose the model (why richer models were not taken).
    free_points : FreePointsFit or None
        With ``deformation='free'``: every target point's offset from the parametric sheet
        (then ``free_points.points(design)`` are the points every solve used).
    """

    camera: Camera
    lens_model: str
    lensmodel_mrcal: str
    intrinsics: np.ndarray
    rt_cam_board: np.ndarray
    observations: Observations
    inlier: tuple
    residuals: tuple
    rms_per_coordinate_px: float
    rms_per_point_px: float
    noise_sigma_px: float
    sigma: dict
    covariance: np.ndarray | None
    rejected_points: tuple
    rejected_views: tuple
    history: tuple
    converged: bool
    warnings: tuple
    zhang: ZhangResult
    solution: MrcalSolution
    params: CalibrationParams
    deformation: DeformationFit | None = None
    deformation_notes: tuple = ()
    free_points: FreePointsFit | None = None
    convergence: str = ""
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def mrcal_model(self):
        """``mrcal.cameramodel`` of the final solve (built once)."""
        if "model" not in self._cache:
            self._cache["model"] = build_cameramodel(self.solution)
        return self._cache["model"]

    @property
    def n_inliers(self) -> int:
        return int(sum(int(m.sum()) for m in self.inlier))


# ------------------------------------------------------------------------------------------

@dataclass
class _State:
    lensmodel: str
    intr: np.ndarray
    rt: np.ndarray                   # (V, 6) all views
    view_active: np.ndarray          # (V,) bool
    view_reason: list
    inlier: list
    sigma_hat: float = float("nan")
    solution: MrcalSolution | None = None
    residuals: list | None = None


def _residuals_all(obs: Observations, points, lensmodel, intr, rt, view_active) -> list[np.ndarray]:
    out = []
    for v in range(obs.n_views):
        if view_active[v] and len(obs.q[v]):
            out.append(project_points(lensmodel, intr, rt[v], points[obs.point_index[v]]) - obs.q[v])
        else:
            out.append(np.full((len(obs.q[v]), 2), np.nan))
    return out


def _robust_solve(obs: Observations, points: np.ndarray, st: _State, params: CalibrationParams,
                  regularization: bool) -> _State:
    """Stage 4 around stage 2b: solve, classify, re-solve until the classification is stable."""
    V = obs.n_views
    for _ in range(params.max_rejection_rounds):
        act = [v for v in range(V) if st.view_active[v]]
        if len(act) < 3:
            raise CalibrationError(f"only {len(act)} usable views remain (need >= 3): "
                                   + "; ".join(f"{obs.names[v]}: {st.view_reason[v]}" for v in range(V)
                                               if st.view_reason[v])[:400])
        _solve_inliers(obs, points, st, act, regularization)
        inl, view_ok, sigma, reasons = classify_observations(
            st.residuals, list(obs.weight), st.view_active, st.inlier, params.k_sigma, params.view_k_sigma,
            params.max_view_outlier_fraction, params.min_points_per_view, params.min_sigma_px,
            params.min_outlier_px)
        st.sigma_hat = sigma
        # reject views gradually: only those within a factor 2 of the worst offender, so that a
        # single bad view that has bent the intrinsics does not take good views with it
        bad = [v for v in act if not view_ok[v]]
        if bad:
            def score(v):
                r = st.residuals[v][inl[v]]
                return np.sqrt(np.mean(r ** 2)) if len(r) else np.inf
            worst = max(score(v) for v in bad)
            for v in bad:
                if score(v) >= 0.5 * worst or inl[v].sum() < params.min_points_per_view:
                    st.view_active[v] = False
                    st.view_reason[v] = reasons[v]
        changed = bool(bad) or any(not np.array_equal(inl[v], st.inlier[v]) for v in act)
        st.inlier = [inl[v] if st.view_active[v] else np.zeros(len(inl[v]), bool) for v in range(V)]
        if not changed:
            break
    else:
        # the last classification changed something: re-solve once on it
        _solve_inliers(obs, points, st, [v for v in range(V) if st.view_active[v]], regularization)
    return st


#: Coordinates of pooled noise level that shrink each view's own estimate (``view_noise``).
VIEW_NOISE_PRIOR = 40.0
#: Range of the relative view weights ``s_pool / s_v`` (``view_noise``).
VIEW_WEIGHT_RANGE = (0.05, 20.0)


#: Largest number of dot-size classes of the noise model (``view_noise``), and the fewest
#: residual coordinates a class holds.
NOISE_SIZE_CLASSES = 8
NOISE_MIN_CLASS_COORDS = 400


def _robust_scale(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x))) if len(x) else float("nan")


def _view_noise_weights(obs: Observations, base: tuple, residuals: list, inlier: list,
                        active: np.ndarray) -> Observations:
    """``obs`` weighted by a noise model of the ``inlier`` residuals of the ``active`` views
    (see ``view_noise``).

    The centre noise of dot ``i`` of view ``v`` is modelled as ``g(r_i) h_v``: ``g`` a step
    function of the dot's apparent radius ``r_i`` (pixels; up to :data:`NOISE_SIZE_CLASSES`
    classes at quantiles of the radii, each with at least :data:`NOISE_MIN_CLASS_COORDS`
    residual coordinates; one class when the radii are unknown), ``h_v`` a factor per view
    (blur, motion, exposure), shrunk towards 1 by :data:`VIEW_NOISE_PRIOR` coordinates. Both
    are robust scales (1.4826 x median absolute residual), fitted alternately. Each dot is
    weighted by ``base * s / (g h)``, ``s`` the typical level (the median dot's), clipped to
    :data:`VIEW_WEIGHT_RANGE`. Returns the weighted observations.
    """
    V = obs.n_views
    act = [v for v in range(V) if active[v] and inlier[v].sum() >= 4]
    if len(act) < 2:
        return obs
    rad = obs.dot_radius_px
    res = {v: (residuals[v] * base[v][:, None])[inlier[v]] for v in act}
    r_all = np.concatenate([rad[v][inlier[v]] for v in act])
    n_coord = 2 * len(r_all)
    n_cls = int(np.clip(n_coord // NOISE_MIN_CLASS_COORDS, 1, NOISE_SIZE_CLASSES))
    known = np.isfinite(r_all)
    edges = (np.quantile(r_all[known], np.linspace(0, 1, n_cls + 1)[1:-1]) if known.mean() > 0.9 and n_cls > 1
             else np.zeros(0))

    def cls(r):
        return np.searchsorted(edges, np.where(np.isfinite(r), r, np.nanmedian(r_all) if known.any() else 0.0))

    c = {v: cls(rad[v]) for v in range(V)}
    h = np.ones(V)
    g = np.ones(len(edges) + 1)
    for _ in range(3):
        for b in range(len(g)):
            x = np.concatenate([(res[v] / h[v])[c[v][inlier[v]] == b].ravel() for v in act])
            g[b] = _robust_scale(x) if len(x) >= 20 else np.nan
        g = np.where(np.isfinite(g) & (g > 0), g, np.nanmedian(g) if np.isfinite(g).any() else 1.0)
        for v in act:
            x = (res[v] / g[c[v][inlier[v]]][:, None]).ravel()
            n = len(x)
            s = _robust_scale(x) * np.sqrt(n / max(n - 6, 1))
            h[v] = np.sqrt((n * s * s + VIEW_NOISE_PRIOR) / (n + VIEW_NOISE_PRIOR)) if np.isfinite(s) and s > 0 else 1.0
    sig = {v: g[c[v]] * h[v] for v in range(V)}
    # the typical dot's level (a median: one broken view's huge level must not raise every
    # other view's weight, which would let it back in at its own level)
    pooled = float(np.median(np.concatenate([sig[v][inlier[v]] for v in act])))
    weight = tuple(base[v] * (np.clip(pooled / sig[v], *VIEW_WEIGHT_RANGE) if active[v] else 1.0)
                   for v in range(V))
    return dataclasses.replace(obs, weight=weight)


def _weighted_solve(obs: Observations, base: tuple, points, st: _State, params: CalibrationParams,
                    entered: np.ndarray, reasons: list, rounds: int = 2,
                    solved: bool = False) -> tuple[Observations, _State]:
    """:func:`_robust_solve` (unless ``solved``: ``st`` is already its result on ``obs``), then
    (``params.view_noise``) re-weigh the views by their noise and solve again, ``rounds``
    times; returns the weighted observations and the state. Views in ``entered`` (V,) bool
    that the robust stage rejected come back for each re-weighted solve (``reasons``: why the
    others are out)."""
    entered = np.asarray(entered, bool) & np.all(np.isfinite(st.rt), axis=1)
    if not solved:
        st = _robust_solve(obs, points, st, params, regularization=False)
    if not params.view_noise:
        return obs, st
    for _ in range(rounds):
        # every view that entered, at its last pose: a view rejected against the pooled noise
        # level gets its own level (its dots' median residual) and a second chance
        cand = entered & np.all(np.isfinite(st.rt), axis=1)
        res = _residuals_all(obs, points, st.lensmodel, st.intr, st.rt, cand)
        inl = [st.inlier[v] if st.view_active[v] else np.all(np.isfinite(res[v]), axis=1) for v in range(obs.n_views)]
        obs = _view_noise_weights(obs, base, res, inl, cand)
        back = cand & ~st.view_active
        st.view_active = cand.copy()
        st.view_reason = [reasons[v] if not cand[v] else "" for v in range(obs.n_views)]
        st.inlier = [inl[v] if not back[v] else np.ones(len(inl[v]), bool) for v in range(obs.n_views)]
        st = _robust_solve(obs, points, st, params, regularization=False)
    return obs, st


def _solve_inliers(obs: Observations, points, st: _State, act: list[int], regularization) -> None:
    """Solve (mrcal) on the inlier dots of the active views ``act``; update ``st`` in place."""
    remap = {v: i for i, v in enumerate(act)}
    view = np.concatenate([np.full(int(st.inlier[v].sum()), remap[v]) for v in act])
    pidx = np.concatenate([obs.point_index[v][st.inlier[v]] for v in act])
    q = np.concatenate([obs.q[v][st.inlier[v]] for v in act])
    w = np.concatenate([obs.weight[v][st.inlier[v]] for v in act])
    sol = solve_mrcal(st.lensmodel, st.intr, st.rt[act], points, view, pidx, q, w, obs.image_size,
                      regularization=regularization)
    st.intr, st.solution = sol.intrinsics, sol
    st.rt[act] = sol.rt_cam_board
    st.residuals = _residuals_all(obs, points, st.lensmodel, st.intr, st.rt, st.view_active)


def _rms(st: _State) -> tuple[float, int]:
    r = np.concatenate([st.residuals[v][st.inlier[v]] for v in range(len(st.inlier)) if st.view_active[v]])
    return float(np.sqrt(np.mean(r ** 2))), len(r)


def _weighted_rms(obs: Observations, st: _State) -> float:
    """RMS per coordinate of the weighted inlier residuals ``w r`` (the noise of a dot of
    weight 1), pixels; 0 without inliers."""
    r = [(st.residuals[v] * obs.weight[v][:, None])[st.inlier[v]] for v in range(obs.n_views) if st.view_active[v]]
    r = np.concatenate(r) if r else np.zeros((0, 2))
    return float(np.sqrt(np.mean(r ** 2))) if len(r) else 0.0


def _information(obs: Observations, st: _State) -> float:
    """Sum over the inlier dots of ``1 / sigma_i^2`` (1/px^2): ``sigma_i = s / w_i``, ``s`` the
    weighted residual RMS per coordinate (:func:`_weighted_rms`)."""
    w = [obs.weight[v][st.inlier[v]] for v in range(obs.n_views) if st.view_active[v]]
    s = _weighted_rms(obs, st)
    return float(np.sum(np.concatenate(w) ** 2) / s ** 2) if w and s > 0 else 0.0


#: Views re-measured by the loop's convergence probe: this fraction of the active views (at
#: least :data:`PROBE_MIN_VIEWS`); no probe when that would be over a third of them.
PROBE_FRACTION = 1.0 / 6.0
PROBE_MIN_VIEWS = 3
#: A probe shift under ``tol_px / PROBE_MARGIN`` lets the next pass reuse the centres.
PROBE_MARGIN = 4.0


#: The loop stops after its first pass when the dots that pass keeps carry under
#: ``0.9 - LOOP_EARLY_MARGIN`` of the first solve's information, or its RMS rose
#: (:func:`_loop_hopeless`).
LOOP_EARLY_MARGIN = 0.05


def _loop_hopeless(rms0: float, rms1: float, information_ratio: float) -> bool:
    """Whether the loop, after its first pass, cannot be kept (the test after the loop: RMS
    ``loop_min_gain`` below the first solve's and 90 % of its information).

    Where the blurred-disc model of the re-localisation does not describe the pixels
    (demosaiced JPEGs), the first pass already drops the small dots it cannot fit, and later
    passes do not bring them back: on a 10-view photo-look session the information ratio went
    0.80, 0.84, 0.84, 0.83, 0.85 over five passes, never near 0.9. A first pass under
    ``0.9 - LOOP_EARLY_MARGIN``, or one that raised the RMS, ends the loop there (its verdict
    would be the same; the passes it saves are most of a photo session's CPU).
    """
    return bool(rms1 >= rms0 or information_ratio < 0.9 - LOOP_EARLY_MARGIN)


def _call_hook(relocalize, camera: Camera, rt: np.ndarray, points: np.ndarray):
    """``relocalize(camera, rt)``, with the current target model's points when the hook takes
    them (its attribute ``takes_points``: a deformed sheet's dots are not where the design has
    them)."""
    if getattr(relocalize, "takes_points", False):
        return relocalize(camera, rt, points)
    return relocalize(camera, rt)


def _probe_shift(relocalize, camera: Camera, st: _State, obs: Observations,
                 points: np.ndarray | None = None) -> tuple[float, int, int] | None:
    """How far a next loop pass would move the dots, measured on a few views.

    Used when the hook says its centres hardly depend on the model (its attribute
    ``probe_convergence`` is true, as for :func:`runecal.loop.relocalize.image_relocalizer`'s
    ``model`` method). There a pass re-measures every dot with the current model and pose; the
    fitted centre's offset is free, so the model enters a dot's fit only through the local
    shape of its outline (a second-order effect): once the first pass has replaced the
    detector's centres, a further pass moves them by a small fraction of that (30 strong-lens views: 0.0007 px RMS after a
    first pass that changed the model by 0.02 px). Re-measuring :data:`PROBE_FRACTION` of the
    active views (evenly spread) with the current model measures that shift directly. When it
    is under ``tol_px / PROBE_MARGIN``, the loop's next pass solves again on the centres it has
    (the weights and the sheet still settle) instead of re-measuring every view. The margin
    covers the amplification from the dots' shift to the model's RMS change over the whole
    image, which extrapolates beyond the dots (up to ~5x on synthetic strong-lens sessions).

    Returns
    -------
    (shift_px, n_views, n_dots) or None
        RMS over the probed dots of ``|q_new - q|`` (pixels, per point), or None when the
        session is too small for a probe to save a pass.
    """
    act = np.flatnonzero(st.view_active)
    k = max(PROBE_MIN_VIEWS, int(np.ceil(PROBE_FRACTION * len(act))))
    if 3 * k > len(act):
        return None
    pick = act[np.unique(np.round(np.linspace(0, len(act) - 1, k)).astype(int))]
    rt = np.full_like(st.rt, np.nan)
    rt[pick] = st.rt[pick]
    new = _call_hook(relocalize, camera, rt, points)
    if not isinstance(new, Observations) or new.n_views != obs.n_views:
        raise CalibrationError("relocalize must return Observations of the same views")
    d = []
    for v in pick:
        _, i0, i1 = np.intersect1d(obs.point_index[v], new.point_index[v], assume_unique=True, return_indices=True)
        d.append(new.q[v][i1] - obs.q[v][i0])
    d = np.concatenate(d) if d else np.zeros((0, 2))
    if len(d) == 0:
        return None
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)))), len(pick), len(d)


def _record(it: int, st: _State, size, prev: Camera | None, n_dist: int) -> IterationRecord:
    cam = camera_from_intrinsics(st.intr[:4 + n_dist], size)
    rms, n = _rms(st)
    n_rej = int(sum(int((~st.inlier[v]).sum()) for v in range(len(st.inlier)) if st.view_active[v]))
    change = float("nan") if prev is None else projection_error_vs_truth(cam, prev, fit_rotation=False)[0]
    return IterationRecord(iteration=it, camera=cam, rms_per_coordinate_px=rms, rms_per_point_px=rms * np.sqrt(2),
                           n_inliers=n, n_rejected_points=n_rej,
                           n_rejected_views=int((~st.view_active).sum()), change_px=change)


def _initial_state(obs: Observations, points: np.ndarray, params: CalibrationParams,
                   lensmodel: str, n_dist: int, seed=None) -> tuple[_State, ZhangResult]:
    V = obs.n_views
    reasons = [""] * V
    active = np.ones(V, bool)
    for v in range(V):
        if len(obs.q[v]) < params.min_points_per_view:
            active[v] = False
            reasons[v] = f"only {len(obs.q[v])} dots detected (< {params.min_points_per_view})"
    if active.sum() < 3:
        raise CalibrationError(f"only {int(active.sum())} views have >= {params.min_points_per_view} dots (need >= 3)")
    if seed is not None:
        intr, rt = (np.array(a, float) for a in seed)
        if intr.shape != (4 + n_dist,) or rt.shape != (V, 6):
            raise ValueError(f"seed must be ({4 + n_dist},) intrinsics and ({V}, 6) poses, "
                             f"got {intr.shape} and {rt.shape}")
        active &= np.all(np.isfinite(rt), axis=1)
        K = np.array([[intr[0], 0, intr[2]], [0, intr[1], intr[3]], [0, 0, 1.0]])
        st = _State(lensmodel=lensmodel, intr=intr, rt=rt, view_active=active, view_reason=reasons,
                    inlier=[np.full(len(a), bool(active[v])) for v, a in enumerate(obs.q)])
        return st, ZhangResult(K=K, rt_cam_board=rt.copy(), method="seed", reason="")
    sub = obs.select([np.ones(len(a), bool) for a in obs.q], views=np.flatnonzero(active))
    z = zhang_init(sub, points, focal=params.focal)
    if not z:
        raise CalibrationError(f"initialisation failed: {z.reason}; give --focal (approximate focal length in pixels)")
    rt = np.full((V, 6), np.nan)
    rt[active] = z.rt_cam_board
    for v in np.flatnonzero(active):
        if not np.all(np.isfinite(rt[v])):
            active[v] = False
            reasons[v] = "no homography (collinear dots)"
    K = z.K
    intr = np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], np.zeros(n_dist)]
    st = _State(lensmodel=lensmodel, intr=intr, rt=rt, view_active=active, view_reason=reasons,
                inlier=[np.ones(len(a), bool) if active[v] else np.zeros(len(a), bool) for v, a in enumerate(obs.q)])
    zfull = ZhangResult(K=z.K, rt_cam_board=rt.copy(), method=z.method, reason=z.reason)
    return st, zfull


def _fit_target(obs: Observations, points: np.ndarray, st: _State, params: CalibrationParams, n_dist: int,
                sheet_size: tuple[float, float], model: str, start=None) -> tuple[DeformationFit, list[str]]:
    """Stage 2c: the target's deformation, jointly with the camera, on the current inliers.

    ``model='auto'`` walks the candidates (:func:`~runecal.calibrate.deform.auto_deformation`);
    a named model that the session does not determine is kept, with a warning in the notes.
    """
    def fit(m):
        return fit_deformation(obs, points, st.inlier, st.view_active, st.intr, st.rt, n_dist, m, sheet_size,
                               start=start)

    if model == "auto":
        return auto_deformation(fit)
    one = fit(model)
    why = undetermined_reason(one)
    notes = [] if why is None else [f"target deformation '{model}' is poorly determined by this session ({why}); "
                                     "use more tilted views or --deformation none"]
    return one, notes


def calibrate(observations: Observations, points: np.ndarray, params: CalibrationParams = CalibrationParams(),
              relocalize: Callable[[Camera, np.ndarray], Observations] | None = None,
              sheet_size: tuple[float, float] | None = None,
              seed: tuple[np.ndarray, np.ndarray] | None = None) -> CalibrationResult:
    """Calibrate one camera from planar-target observations.

    Parameters
    ----------
    observations : Observations
        V views of the target (image size in ``observations.image_size``).
    points : (P, 3) float, mm, board frame (z = 0)
        Target points indexed by ``observations.point_index``.
    params : CalibrationParams
    relocalize : callable, optional
        ``relocalize(camera, rt_cam_board) -> Observations``: the re-localisation of stage 3.
        With a true attribute ``probe_convergence`` the loop may probe a few views instead of
        re-measuring all of them when the centres have settled (:func:`_probe_shift`).
        ``camera`` is the current OpenCV-model estimate, ``rt_cam_board`` (V, 6) the current
        poses (NaN rows for rejected views). It returns new observations of the same V views
        (any subset of points). Without it, stage 3 is skipped.
    sheet_size : (float, float), mm, optional
        The target sheet's ``(width, height)``: the frame of the deformation's height field
        (default: the points' extent from the origin).
    seed : ((I,) float, (V, 6) float), optional
        Start from these intrinsics (OpenCV order, ``params.model``'s length) and poses instead
        of Zhang's closed form: to re-solve another solver's problem from its answer (e.g. a
        mrcal model's optimisation inputs), or for lenses too wide for a pinhole start.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ValueError
        Malformed arguments.
    CalibrationError
        Too few usable views, or the initialisation failed.
    """
    if not isinstance(observations, Observations):
        raise TypeError(f"observations must be Observations, got {type(observations).__name__}")
    if not isinstance(params, CalibrationParams):
        raise TypeError(f"params must be CalibrationParams, got {type(params).__name__}")
    points = np.asarray(points, float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (P, 3), got shape {points.shape}")
    for v, idx in enumerate(observations.point_index):
        if len(idx) and (idx.min() < 0 or idx.max() >= len(points)):
            raise ValueError(f"view {v}: point index out of range 0..{len(points) - 1}")
    size = observations.image_size
    base_model = "opencv8" if params.model == "splined" else params.model
    n_dist = _NDIST[base_model]
    lensmodel = mrcal_lensmodel(base_model)
    obs = observations
    if params.measured_scale is not None:
        points = points * np.array([params.measured_scale, params.measured_scale, 1.0])
    if sheet_size is None:
        sheet_size = (float(max(points[:, 0].max(), 1e-6)), float(max(points[:, 1].max(), 1e-6)))
    points_design = points

    # -- stage 2: Zhang, then the non-linear refinement (with stage 4 around it) ----------
    st, zres = _initial_state(obs, points, params, lensmodel, n_dist, seed)
    active0 = st.view_active.copy()
    reasons0 = list(st.view_reason)
    if n_dist > 5 and seed is None:
        # a rational/prism model from zero distortion can wander: seed it with opencv5
        st.lensmodel = mrcal_lensmodel("opencv5")
        st.intr = st.intr[:9]
        st = _robust_solve(obs, points, st, params, regularization=False)
        st.lensmodel = lensmodel
        st.intr = np.r_[st.intr, np.zeros(n_dist - 5)]
    st = _robust_solve(obs, points, st, params, regularization=False)

    # -- stage 2c: the printed target's own geometry (print scale, bowed sheet) -----------
    def_fit, def_notes, free_fit = None, [], None
    sheet_model = "auto" if params.deformation == "free" else params.deformation
    if params.deformation != "none":
        for _round in range(2):
            if def_fit is None:
                def_fit, def_notes = _fit_target(obs, points_design, st, params, n_dist, sheet_size, sheet_model)
            else:  # the model is chosen: refit it on the inliers of the deformed target
                def_fit = fit_deformation(obs, points_design, st.inlier, st.view_active, st.intr, st.rt, n_dist,
                                          def_fit.model, sheet_size, start=def_fit.deformation)
            if def_fit.model.n_params == 0:
                break
            points = def_fit.deformation.apply(points_design)
            # dots and views rejected against the undeformed target get a second chance
            st.view_active = active0.copy()
            st.view_reason = list(reasons0)
            st.inlier = [np.full(len(a), bool(active0[v])) for v, a in enumerate(obs.q)]
            st = _robust_solve(obs, points, st, params, regularization=False)
        if params.deformation == "free":
            free_fit = fit_free_points(obs, points_design, st.inlier, st.view_active, def_fit, n_dist)
            points = free_fit.points(points_design)
            st = _robust_solve(obs, points, st, params, regularization=False)
        elif def_fit.model.n_params == 0:
            def_fit = None
    # each view weighted by its own noise, measured once the target model explains the dots
    base = obs.weight
    obs, st = _weighted_solve(obs, base, points, st, params, active0, reasons0, solved=True)
    if params.view_noise and def_fit is not None and free_fit is None:
        def_fit = fit_deformation(obs, points_design, st.inlier, st.view_active, st.intr, st.rt, n_dist,
                                  def_fit.model, sheet_size, start=def_fit.deformation)
        points = def_fit.deformation.apply(points_design)
        st = _robust_solve(obs, points, st, params, regularization=False)
    history = [_record(0, st, size, None, n_dist)]

    # -- stage 3: re-localise with the current model, re-calibrate, until it stops moving --
    converged = relocalize is None or params.max_iterations == 0
    convergence = ""
    loop_note = ""
    final = 0  # the history entry whose camera is the result
    if relocalize is not None:
        import copy

        before = (copy.deepcopy(st), obs, def_fit, free_fit, points)
        info0 = _information(obs, st)  # the first solve's, against which the loop is judged
        stopped_early = False
        measured = None  # a pass's re-measured centres, reused while the probe finds them stable
        probe = None
        for it in range(1, params.max_iterations + 1):
            rt_in = st.rt.copy()
            rt_in[~st.view_active] = np.nan
            reused = probe is not None
            new = measured if reused else _call_hook(relocalize, history[-1].camera, rt_in, points)
            if not isinstance(new, Observations) or new.n_views != obs.n_views:
                raise CalibrationError("relocalize must return Observations of the same views")
            measured = obs = new
            for v in range(obs.n_views):
                if st.view_active[v] and len(obs.q[v]) < params.min_points_per_view:
                    st.view_active[v] = False
                    st.view_reason[v] = f"only {len(obs.q[v])} dots re-localised (< {params.min_points_per_view})"
            st.inlier = [np.full(len(a), bool(st.view_active[v])) for v, a in enumerate(obs.q)]
            # one re-weighting per pass: the passes refine the weights as they refine the centres
            obs, st = _weighted_solve(obs, obs.weight, points, st, params, st.view_active.copy(),
                                      list(st.view_reason), rounds=1)
            if def_fit is not None and free_fit is None:
                # the sheet refitted to these centres, and the camera solved on it: each pass ends
                # consistent (a camera solved on the previous pass's sheet would make the next
                # pass's change the sheet's lag, not the centres')
                def_fit = fit_deformation(obs, points_design, st.inlier, st.view_active, st.intr, st.rt, n_dist,
                                          def_fit.model, sheet_size, start=def_fit.deformation)
                points = def_fit.deformation.apply(points_design)
                st = _robust_solve(obs, points, st, params, regularization=False)
            history.append(_record(it, st, size, history[-1].camera, n_dist))
            if it == 1 and _loop_hopeless(history[0].rms_per_coordinate_px, _rms(st)[0],
                                          _information(obs, st) / max(info0, 1e-300)):
                stopped_early = True
                break
            if history[-1].change_px < params.tol_px:
                converged = True
                convergence = f"pass {it} changed the model by {history[-1].change_px:.4f} px < {params.tol_px:g} px"
                if reused:
                    convergence += (f" (pass {it - 1}'s centres solved again: re-measured with pass {it - 1}'s "
                                    f"model, {probe[2]} dots of {probe[1]} views moved {probe[0]:.4f} px RMS)")
                break
            probe = None
            if it < params.max_iterations and not reused and getattr(relocalize, "probe_convergence", False):
                # would a re-measurement move the centres? if not, the next pass only re-solves
                p = _probe_shift(relocalize, history[-1].camera, st, measured, points)
                probe = p if p is not None and PROBE_MARGIN * p[0] < params.tol_px else None
        if free_fit is not None:
            free_fit = fit_free_points(obs, points_design, st.inlier, st.view_active, def_fit, n_dist)
            points = free_fit.points(points_design)
            st = _robust_solve(obs, points, st, params, regularization=False)
        final = len(history) - 1
        # The loop removes the ellipse-centre bias, so it lowers the misfit clearly on images the
        # re-localisation models well (the plain renders: by 40 %). Where it does not (its
        # blurred-disc model meets what it does not describe: demosaicing, JPEG, lateral
        # colour) it gains under 1 % or loses, and drops the dots it cannot fit: the detector's
        # bias-corrected centres stay the better measurement. Judged on the residuals alone:
        # the loop is kept when it lowers the RMS by params.loop_min_gain and the dots it keeps
        # carry 90 % of the first solve's information (sum of 1 / sigma_i^2 under the noise
        # model: it drops mostly small, noisy dots, so this is not a count of dots).
        r0, (r1, n1) = history[0].rms_per_coordinate_px, _rms(st)
        n0 = history[0].n_inliers
        if not (r1 < (1.0 - params.loop_min_gain) * r0
                and _information(obs, st) >= 0.9 * info0):
            st, obs, def_fit, free_fit, points = before
            final = 0
            converged = True
            convergence = ("the loop was not kept (see the warnings)" if not stopped_early else
                           "the loop was stopped after its first pass and not kept (see the warnings)")
            loop_note = (f"the re-localisation loop did not clearly lower the residuals (RMS per coordinate "
                         f"{r0:.4f} -> {r1:.4f} px, {n0} -> {n1} dots): the detector's bias-corrected centres "
                         "are kept")

    # -- stage 5: final model -------------------------------------------------------------
    cam_cv = history[final].camera
    if params.model == "splined":
        st = _splined_solve(obs, points, st, params, cam_cv)
    rms, n = _rms(st)
    I = len(st.intr)
    dof = max(2 * n - (I + 6 * int(st.view_active.sum())), 1)
    # the noise of a dot of weight 1 (the covariance scales it by 1 / weight per dot)
    sigma_noise = _weighted_rms(obs, st) * np.sqrt(2 * n / dof)
    sigma: dict = {}
    cov = None
    act = np.flatnonzero(st.view_active)
    if params.model != "splined":
        view = np.concatenate([np.full(int(st.inlier[v].sum()), v) for v in act])
        pidx = np.concatenate([obs.point_index[v][st.inlier[v]] for v in act])
        w = np.concatenate([obs.weight[v][st.inlier[v]] for v in act])
        cov = intrinsics_covariance(cam_cv, st.rt, points, view, pidx, sigma_noise, w)
        if def_fit is not None and free_fit is None:
            # the intrinsics' covariance with the deformation's own uncertainty marginalised
            def_fit = fit_deformation(obs, points_design, st.inlier, st.view_active, st.intr, st.rt, n_dist,
                                      def_fit.model, sheet_size, start=def_fit.deformation, max_iterations=3)
            cov = def_fit.covariance[:len(cov), :len(cov)]
        diag = np.diag(cov)  # negative only when the problem is numerically singular
        sigma = {k: float(np.sqrt(diag[i])) if diag[i] >= 0 else float("nan")
                 for i, k in enumerate(INTRINSIC_NAMES(n_dist))}
    rejected_views = tuple(RejectedView(int(v), obs.names[v], st.view_reason[v]) for v in range(obs.n_views)
                           if not st.view_active[v])
    rejected_points = []
    for v in act:
        e = np.linalg.norm(st.residuals[v], axis=1)
        for j in np.flatnonzero(~st.inlier[v]):
            rejected_points.append(RejectedPoint(int(v), obs.names[v], int(obs.point_index[v][j]), float(e[j]),
                                                 f"residual {e[j]:.3f} px > max({params.k_sigma:g} x sigma, "
                                                 f"{params.min_outlier_px:g} px) = "
                                                 f"{max(params.k_sigma * st.sigma_hat, params.min_outlier_px):.3f} px"))
    _check_plausible(cam_cv, size, rms, len(act))
    q_in = np.concatenate([obs.q[v][st.inlier[v]] for v in act])
    sig_for_warn = dict(sigma, fx_value=cam_cv.fx) if sigma else None
    warns = session_warnings(q_in, st.rt[act], size, params.model, params, sig_for_warn)
    if loop_note:
        warns.append(loop_note)
    if not converged:
        convergence = f"stopped after {params.max_iterations} passes"
        warns.append(f"refinement loop did not converge in {params.max_iterations} iterations "
                     f"(last change {history[-1].change_px:.4f} px > {params.tol_px:g} px)")
    rt_out = st.rt.copy()
    rt_out[~st.view_active] = np.nan
    residuals = tuple(st.residuals[v] if st.view_active[v] else np.full((len(obs.q[v]), 2), np.nan)
                      for v in range(obs.n_views))
    extra = {"lens_model": params.model, "rms_per_point_px": rms * np.sqrt(2), "rms_per_coordinate_px": rms,
             "rms_definition": "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); "
                               "rms_per_coordinate_px = sqrt(mean over inlier u and v residuals of r^2) (mrcal) "
                               "= rms_per_point_px / sqrt(2)",
             "noise_sigma_px": sigma_noise, "n_views": int(st.view_active.sum()), "n_points": int(n),
             "n_rejected_views": len(rejected_views), "n_rejected_points": len(rejected_points),
             "iterations": len(history) - 1, "loop_kept": final > 0}
    extra.update({f"sigma_{k}": v for k, v in sigma.items()})
    extra["target_deformation_model"] = def_fit.model.name if def_fit is not None else (
        "none (asked)" if params.deformation == "none" else "none (chosen)")
    if def_fit is not None:
        bx, by = def_fit.deformation.bow_mm()
        extra.update({"target_scale_ratio_x_over_y": def_fit.deformation.scale_x / def_fit.deformation.scale_y,
                      "target_bow_x_mm": bx, "target_bow_y_mm": by})
        if def_fit.deformation.height:
            extra["target_height_terms_mm"] = [[i, j, c] for (i, j), c in def_fit.deformation.height]
        extra.update({f"sigma_target_{n}": float(v) for n, v in zip(def_fit.model.param_names, def_fit.sigma)})
    if free_fit is not None:
        extra["target_deformation_model"] += " + free points"
        extra["target_point_offset_rms_mm"] = float(np.sqrt(np.mean(free_fit.offsets ** 2)))
    if params.measured_scale is not None:
        extra["target_measured_scale"] = params.measured_scale
    warns.extend(n for n in def_notes if "poorly determined" in n)
    if params.model == "splined":
        extra["note"] = ("camera_matrix and distortion_coefficients are the opencv8 fit that seeded the splined "
                         "model; the splined model itself is in the .cameramodel file (mrcal)")
    camera = cam_cv.replace(name="runecal-" + params.model, extra=extra)
    return CalibrationResult(
        camera=camera, lens_model=params.model, lensmodel_mrcal=st.lensmodel, intrinsics=st.intr.copy(),
        rt_cam_board=rt_out, observations=obs.with_evidence(observations).with_robust_weight(st.inlier),
        inlier=tuple(st.inlier), residuals=residuals,
        rms_per_coordinate_px=rms, rms_per_point_px=rms * np.sqrt(2), noise_sigma_px=st.sigma_hat,
        sigma=sigma, covariance=cov, rejected_points=tuple(rejected_points), rejected_views=rejected_views,
        history=tuple(history), converged=converged, convergence=convergence, warnings=tuple(warns), zhang=zres, solution=st.solution,
        params=params, deformation=def_fit, deformation_notes=tuple(def_notes), free_points=free_fit)


def _check_plausible(cam: Camera, size, rms_per_coordinate_px: float, n_views: int) -> None:
    """Refuse a solution no physical camera can have (a solve that fell into a degenerate basin).

    With too few views or too little of the image covered (e.g. one small tag in 3-4 views under
    strong distortion) the least squares can converge to, say, fx = 3 px with a tiny residual.
    Returning that as a calibration would be worse than failing: a focal length below 5 % of the
    image size (a field of view over ~170 deg for a pinhole), an aspect ratio fx/fy outside 1/3..3,
    or a principal point outside the image is refused with the reason.
    """
    w, h = size
    reasons = []
    if not (np.isfinite(cam.fx) and np.isfinite(cam.fy)) or min(cam.fx, cam.fy) < 0.05 * max(w, h):
        reasons.append(f"fx = {cam.fx:.3g} px, fy = {cam.fy:.3g} px for a {w}x{h} image")
    elif not 1 / 3 < cam.fx / cam.fy < 3:
        reasons.append(f"aspect ratio fx/fy = {cam.fx / cam.fy:.3g}")
    if not (-0.5 <= cam.cx <= w - 0.5 and -0.5 <= cam.cy <= h - 0.5):
        reasons.append(f"principal point ({cam.cx:.1f}, {cam.cy:.1f}) outside the image")
    if reasons:
        raise CalibrationError(
            "the solve converged to an implausible camera (" + "; ".join(reasons) + f"; {n_views} views, RMS "
            f"{rms_per_coordinate_px:.3g} px per coordinate): the session does not constrain the model; add views "
            "at varied tilts covering the image, or give --focal")


def _splined_solve(obs: Observations, points: np.ndarray, st: _State, params: CalibrationParams,
                   cam_cv: Camera) -> _State:
    """Seed mrcal's splined model from the opencv8 fit, then solve it robustly on the data.

    Seeding: with the poses fixed, fit the spline to the opencv8 model's own projections of
    the observed dots (noise-free, so it converges from a zero spline), then release
    everything on the real observations.
    """
    lensmodel = mrcal_lensmodel("splined", fx=cam_cv.fx, image_size=obs.image_size, spline_grid=params.spline_grid)
    import mrcal

    n_spline = mrcal.lensmodel_num_params(lensmodel) - 4
    intr0 = np.r_[cam_cv.fx, cam_cv.fy, cam_cv.cx, cam_cv.cy, np.zeros(n_spline)]
    act = [v for v in range(obs.n_views) if st.view_active[v]]
    view = np.concatenate([np.full(int(st.inlier[v].sum()), i) for i, v in enumerate(act)])
    pidx = np.concatenate([obs.point_index[v][st.inlier[v]] for v in act])
    q_model = np.concatenate([cam_cv.project_board(st.rt[v], points[obs.point_index[v][st.inlier[v]]]) for v in act])
    seed = solve_mrcal(lensmodel, intr0, st.rt[act], points, view, pidx, q_model, np.ones(len(pidx)),
                       obs.image_size, optimize_extrinsics=False, regularization=True)
    st.lensmodel = lensmodel
    st.intr = seed.intrinsics
    return _robust_solve(obs, points, st, params, regularization=True)
