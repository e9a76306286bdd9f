"""Joint rigid-rig calibration of a stereo pair: the two-camera case of :mod:`runecal.rig.solve`.

The unknowns are

* ``rt_left_board[i]`` (6 per used pair): board -> left camera,
* ``rt_right_left`` (6): left camera -> right camera, shared by every pair (the rigid rig),
* the intrinsics ``fx fy cx cy d_1..d_D`` of each camera, unless fixed.

:func:`calibrate_rig` is :func:`runecal.rig.calibrate_multi_rig` with the cameras ``left``
(the reference) and ``right``: the same parameter layout, Levenberg-Marquardt iterations,
rejection of dots and of whole pairs (frames) and covariance, presented with the stereo names
(``rt_right_left``, ``pair_*``, ``*_left``/``*_right``) and the epipolar errors a stereo pair
adds.

The right camera sees the board through ``rt_right_board = rt_right_left o rt_left_board``, so
every dot seen by *either* camera constrains the rig (a dot seen only by the right camera still
pins that pair's pose and the rig transform). The cost is the sum of squared reprojection errors
in pixels of both cameras.

Robustness: k-sigma rejection of dots (per-point residual against a robust per-coordinate
sigma), then of whole pairs (a pair whose inlier RMS is far above the median pair, or that lost
most of its dots: typically an unsynchronised pair), re-solving each round.

Uncertainty: ``Cov = s^2 (J^T J)^-1`` at the solution, ``s^2`` the residual variance per
coordinate (``2 cost / (m - n)``) or a given noise level. The baseline's sigma is the
delta-method sigma of ``|t|``; the rotation's is the RMS of the rotation-error angle,
``sqrt(trace(J_l C_r J_l^T))`` with ``J_l`` the left Jacobian of SO(3).

Symbols: ``V`` pairs, ``P`` target points, ``D`` distortion coefficients, ``n`` parameters,
``m`` residual coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import Camera
from ..rig.observations import FrameObservations
from ..rig.solve import MultiRigParams, calibrate_multi_rig, initial_multi_rig
from .geometry import compose_rt, epipolar_distances
from .observations import RigObservations
from .rig import Rig

__all__ = ["RigParams", "RigResult", "calibrate_rig", "initial_rig", "rig_residuals"]


@dataclass(frozen=True)
class RigParams:
    """Parameters of the joint rig solve.

    Attributes
    ----------
    fix_intrinsics_left, fix_intrinsics_right : bool, default False
        Keep that camera's ``K`` and distortion as given (e.g. from a trusted mono calibration
        with many more views than the stereo session). Fixing both makes the solve much
        smaller and the rig sigmas optimistic by the intrinsics' own uncertainty.
    lens_model : str or None, default None
        ``opencv5``/``opencv8``/``opencv12`` etc. for the *free* cameras (coefficients padded
        with zeros or truncated); None keeps each given camera's model.
    reject_k : float, sigma units, default 4.0
        A dot is an outlier when its residual norm (px) exceeds ``reject_k`` times the robust
        per-coordinate sigma (for Gaussian noise ``exp(-k^2/2)`` of good dots, 3e-4 at 4). Lower
        it for detectors with heavy tails; raise it to keep more dots when the noise is clean.
    min_outlier_px : float, pixels, default 0.15
        A dot whose residual norm is below this is never an outlier, whatever ``reject_k``
        says (as in the mono stage: real centre noise has heavier tails than one Gaussian, and
        rejecting 0.05 px residuals only throws data away). Lower it for very clean data.
    min_pair_rms_px : float, pixels, default 0.01
        Floor of the median pair RMS in the pair test (keeps noise-free data from rejecting
        pairs over rounding-level differences).
    reject_pair_ratio : float, unitless, default 3.0
        A pair is rejected when its inlier per-point RMS exceeds this times the median pair's
        (unsynchronised or mis-paired images). Lower it for very uniform sessions.
    min_inlier_fraction : float, unitless, default 0.5
        A pair is also rejected when fewer than this fraction of its dots are inliers.
    max_rounds : int, default 6
        Solve/reject rounds.
    min_points : int, default 6
        Fewest dots a camera must see in a pair for its own PnP initial pose; a pair with fewer
        in both cameras is not used. A camera with fewer dots still contributes them once its
        partner fixes the pose.
    max_iterations : int, default 100
        Levenberg-Marquardt iterations per round.
    noise_px : float or None, pixels per coordinate, default None
        Known detection noise for the covariance; None estimates it from the residuals.
    """

    fix_intrinsics_left: bool = False
    fix_intrinsics_right: bool = False
    lens_model: str | None = None
    reject_k: float = 4.0
    min_outlier_px: float = 0.15
    min_pair_rms_px: float = 0.01
    reject_pair_ratio: float = 3.0
    min_inlier_fraction: float = 0.5
    max_rounds: int = 6
    min_points: int = 6
    max_iterations: int = 100
    noise_px: float | None = None

    def __post_init__(self) -> None:
        # the same rules as the N-camera solve's parameters, named in this class's words
        try:
            _multi_params(self)
        except ValueError as e:
            raise ValueError(str(e).replace("min_frame_rms_px", "min_pair_rms_px")
                             .replace("reject_frame_ratio", "reject_pair_ratio")) from None


@dataclass(frozen=True)
class RigResult:
    """A calibrated rig with its evidence. Falsy (with ``reason``) when the solve failed.

    Attributes
    ----------
    ok : bool
    reason : str
        Empty on success, else why the rig could not be calibrated.
    rig : Rig or None
        Both cameras and ``rt_right_left`` (left -> right; rad, mm).
    rt_left_board : (V, 6) float
        Board -> left camera per pair; NaN rows for pairs not used.
    pair_used : (V,) bool
    pair_reason : tuple of V str
        Why a pair was not used (``""`` if used).
    inlier_left, inlier_right : tuple of V (N_i,) / (M_i,) bool
        Dots kept by the rejection (all False in unused pairs).
    residual_left, residual_right : tuple of V (N_i, 2) / (M_i, 2) float, pixels
        ``projected - measured`` of every dot at the solution (NaN in unused pairs).
    rms_per_point_px, rms_per_coordinate_px : float, pixels
        Over inlier dots of both cameras (per point = sqrt(mean |r|^2), per coordinate = that
        / sqrt(2)).
    rms_per_point_left_px, rms_per_point_right_px : float, pixels
    pair_rms_per_point_px : (V, 2) float, pixels
        Per-point RMS of inliers in each pair and camera (NaN where none).
    epipolar_rms_px : float, pixels
        Symmetric epipolar RMS over inlier dots seen by both cameras (point-to-line distance in
        both images, distortion removed).
    pair_epipolar_rms_px : (V,) float, pixels
    sigma_px : float, pixels per coordinate
        Noise level used for the covariance (estimated or given).
    covariance : (n, n) float
        Parameter covariance in the order of ``param_names`` (rad, mm, px, unitless).
    param_names : tuple of n str
    baseline_mm, sigma_baseline_mm : float, mm
        ``|t|`` of ``rt_right_left`` and its 1-sigma.
    sigma_translation_mm : (3,) float, mm
        1-sigma of ``t`` per axis (right-camera frame).
    sigma_rotation_deg : float, degrees
        RMS of the rotation-error angle of ``R`` (``sqrt(trace)`` of its axis-angle covariance).
    sigma_rotation_axes_deg : (3,) float, degrees
        1-sigma of that axis-angle error per axis (right-camera frame).
    sigma_intrinsics_left, sigma_intrinsics_right : (4 + D,) float
        1-sigma of ``fx fy cx cy d...`` (px, unitless); zeros when fixed.
    n_rounds : int
    n_iterations : int
        Total LM iterations.
    converged : bool
    rejected_dots : int
        Dots (both cameras) rejected as outliers in used pairs.
    params : RigParams
    """

    ok: bool
    reason: str = ""
    rig: Rig | None = None
    rt_left_board: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    pair_used: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    pair_reason: tuple = ()
    inlier_left: tuple = ()
    inlier_right: tuple = ()
    residual_left: tuple = ()
    residual_right: tuple = ()
    rms_per_point_px: float = float("nan")
    rms_per_coordinate_px: float = float("nan")
    rms_per_point_left_px: float = float("nan")
    rms_per_point_right_px: float = float("nan")
    pair_rms_per_point_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    epipolar_rms_px: float = float("nan")
    pair_epipolar_rms_px: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma_px: float = float("nan")
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    param_names: tuple = ()
    baseline_mm: float = float("nan")
    sigma_baseline_mm: float = float("nan")
    sigma_translation_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    sigma_rotation_deg: float = float("nan")
    sigma_rotation_axes_deg: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    sigma_intrinsics_left: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma_intrinsics_right: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_rounds: int = 0
    n_iterations: int = 0
    converged: bool = False
    rejected_dots: int = 0
    params: RigParams = field(default_factory=RigParams)

    def __bool__(self) -> bool:
        return bool(self.ok)

    @property
    def camera_left(self) -> Camera | None:
        return None if self.rig is None else self.rig.camera_left

    @property
    def camera_right(self) -> Camera | None:
        return None if self.rig is None else self.rig.camera_right

    @property
    def rt_right_left(self) -> np.ndarray | None:
        return None if self.rig is None else self.rig.rt_right_left

    def summary(self) -> str:
        """A few human-readable lines."""
        if not self.ok:
            return f"rig calibration failed: {self.reason}"
        n = int(self.pair_used.sum())
        return (f"{n}/{len(self.pair_used)} pairs used, {self.rejected_dots} dots rejected; "
                f"RMS {self.rms_per_point_px:.4f} px per point ({self.rms_per_coordinate_px:.4f} per coordinate); "
                f"epipolar RMS {self.epipolar_rms_px:.4f} px\n"
                f"baseline {self.baseline_mm:.4f} +- {self.sigma_baseline_mm:.4f} mm, "
                f"rotation sigma {self.sigma_rotation_deg:.5f} deg")


# ------------------------------------------------------------------------------------------
# The two-camera case of the N-camera solve
# ------------------------------------------------------------------------------------------

_NAMES = ("left", "right")


def _frames(obs: RigObservations) -> FrameObservations:
    return FrameObservations(_NAMES, (obs.size_left, obs.size_right),
                             tuple(zip(obs.point_index_left, obs.point_index_right)),
                             tuple(zip(obs.q_left, obs.q_right)), obs.names)


def _multi_params(params: RigParams) -> MultiRigParams:
    fixed = tuple(n for n, f in zip(_NAMES, (params.fix_intrinsics_left, params.fix_intrinsics_right)) if f)
    return MultiRigParams(fix_intrinsics=fixed, lens_model=params.lens_model, reject_k=params.reject_k,
                          min_outlier_px=params.min_outlier_px, min_frame_rms_px=params.min_pair_rms_px,
                          reject_frame_ratio=params.reject_pair_ratio,
                          min_inlier_fraction=params.min_inlier_fraction, max_rounds=params.max_rounds,
                          min_points=params.min_points, max_iterations=params.max_iterations,
                          noise_px=params.noise_px)


def _pair_words(s: str) -> str:
    return s.replace("frame RMS", "pair RMS").replace("every frame", "every pair").replace("frames", "pairs")


def initial_rig(obs: RigObservations, points: np.ndarray, cam_left: Camera, cam_right: Camera,
                min_points: int = 6) -> tuple[np.ndarray | None, np.ndarray, list[str]]:
    """Initial rig transform and board poses from per-camera PnP.

    Parameters
    ----------
    obs : RigObservations
    points : (P, 3) float, mm, board frame
    cam_left, cam_right : Camera
        Initial intrinsics (e.g. from mono calibration).
    min_points : int
        Fewest dots for a camera's own PnP in a pair.

    Returns
    -------
    rt_right_left : (6,) float or None
        Robust mean over pairs where both cameras have a pose; None if there is no such pair.
    rt_left_board : (V, 6) float
        NaN rows for pairs where neither camera has a pose.
    reasons : list of V str
        ``""`` or why the pair has no initial pose.
    """
    init = initial_multi_rig(_frames(obs), np.asarray(points, float), [cam_left, cam_right], 0, min_points)
    rt = None if init.rt_cam_ref is None else init.rt_cam_ref[1].copy()
    return rt, init.rt_ref_board, list(init.reasons)


def calibrate_rig(obs: RigObservations, points: np.ndarray, cam_left: Camera, cam_right: Camera,
                  params: RigParams | None = None) -> RigResult:
    """Calibrate a stereo rig jointly from image pairs of a known target.

    Parameters
    ----------
    obs : RigObservations
        Dots seen by each camera in each pair (every dot seen by either camera is used).
    points : (P, 3) float, mm, board frame
        Target points the observation indices refer to.
    cam_left, cam_right : Camera
        Initial (or, with ``fix_intrinsics_*``, fixed) intrinsics, e.g. from mono calibration.
        Their sizes must match ``obs.size_left`` / ``obs.size_right``.
    params : RigParams, optional

    Returns
    -------
    RigResult
        Falsy with a reason when no pair is seen by both cameras, or too few dots remain.

    Raises
    ------
    ValueError
        If the inputs are inconsistent (sizes, point indices out of range, non-finite values).
    """
    params = params or RigParams()
    points = np.asarray(points, float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (P, 3), got shape {points.shape}")
    if not isinstance(obs, RigObservations):
        raise TypeError(f"obs must be RigObservations, got {type(obs).__name__}")
    for side, cam, size in (("left", cam_left, obs.size_left), ("right", cam_right, obs.size_right)):
        if tuple(cam.size) != tuple(size):
            raise ValueError(f"{side} camera size {cam.size} differs from the {side} images' {size}")
    m = calibrate_multi_rig(_frames(obs), points, [cam_left, cam_right], _multi_params(params), reference=0)
    V = obs.n_pairs
    if not m:
        return RigResult(ok=False, reason=_pair_words(m.reason), rt_left_board=np.full((V, 6), np.nan),
                         pair_used=np.zeros(V, bool), pair_reason=tuple(_pair_words(r) for r in m.frame_reason),
                         params=params)
    cl, cr = m.cameras
    rt_rl = m.rt_cam_ref[1].copy()
    rig = Rig(camera_left=cl, camera_right=cr, rt_right_left=rt_rl)
    # epipolar error over inlier dots seen by both cameras
    pair_epi = np.full(V, np.nan)
    all_d = []
    for v in range(V):
        if not m.frame_used[v]:
            continue
        a, bidx = obs.point_index_left[v], obs.point_index_right[v]
        _, ia, ib = np.intersect1d(a, bidx, assume_unique=True, return_indices=True)
        keep = m.inlier[v][0][ia] & m.inlier[v][1][ib]
        if keep.any():
            d = epipolar_distances(cl, cr, rt_rl, obs.q_left[v][ia[keep]], obs.q_right[v][ib[keep]])
            pair_epi[v] = float(np.sqrt(np.mean(d**2)))
            all_d.append(d.ravel())
    epi = float(np.sqrt(np.mean(np.concatenate(all_d) ** 2))) if all_d else np.nan
    names = tuple(n.replace("right.r", "rig.r").replace("right.t", "rig.t") for n in m.param_names)
    return RigResult(
        ok=True, reason="", rig=rig, rt_left_board=m.rt_ref_board, pair_used=m.frame_used,
        pair_reason=tuple(_pair_words(r) for r in m.frame_reason),
        inlier_left=tuple(i[0] for i in m.inlier), inlier_right=tuple(i[1] for i in m.inlier),
        residual_left=tuple(r[0] for r in m.residual), residual_right=tuple(r[1] for r in m.residual),
        rms_per_point_px=m.rms_per_point_px, rms_per_coordinate_px=m.rms_per_coordinate_px,
        rms_per_point_left_px=float(m.camera_rms_per_point_px[0]),
        rms_per_point_right_px=float(m.camera_rms_per_point_px[1]), pair_rms_per_point_px=m.frame_rms_per_point_px,
        epipolar_rms_px=epi, pair_epipolar_rms_px=pair_epi, sigma_px=m.sigma_px, covariance=m.covariance,
        param_names=names, baseline_mm=float(m.baseline_mm[1]), sigma_baseline_mm=float(m.sigma_baseline_mm[1]),
        sigma_translation_mm=m.sigma_translation_mm[1].copy(), sigma_rotation_deg=float(m.sigma_rotation_deg[1]),
        sigma_rotation_axes_deg=m.sigma_rotation_axes_deg[1].copy(), sigma_intrinsics_left=m.sigma_intrinsics[0],
        sigma_intrinsics_right=m.sigma_intrinsics[1], n_rounds=m.n_rounds, n_iterations=m.n_iterations,
        converged=m.converged, rejected_dots=m.rejected_dots, params=params)


def rig_residuals(rig: Rig, obs: RigObservations, points: np.ndarray, rt_left_board: np.ndarray):
    """Reprojection residuals of given rig and poses (``projected - measured``, pixels).

    Returns
    -------
    residual_left, residual_right : lists of V (N_i, 2) / (M_i, 2) float, pixels
        NaN rows for pairs with a NaN pose.
    """
    out_l, out_r = [], []
    for v in range(obs.n_pairs):
        rt = np.asarray(rt_left_board[v], float)
        for cam, rt_cam, idx, q, out in (
                (rig.camera_left, rt, obs.point_index_left[v], obs.q_left[v], out_l),
                (rig.camera_right, compose_rt(rig.rt_right_left, rt) if np.all(np.isfinite(rt)) else rt,
                 obs.point_index_right[v], obs.q_right[v], out_r)):
            if not np.all(np.isfinite(rt_cam)):
                out.append(np.full((len(idx), 2), np.nan))
            else:
                out.append(cam.project_board(rt_cam, points[idx]) - q)
    return out_l, out_r
