"""Joint rigid-rig calibration: one board pose per pair plus the fixed left -> right transform.

Stage 2 of issue 5. The unknowns are

* ``rt_left_board[i]`` (6 per used pair): board -> left camera,
* ``rt_right_left`` (6): left camera -> right camera, shared by every pair (the rigid rig),
* the intrinsics ``fx fy cx cy d_1..d_D`` of each camera, unless fixed.

The right camera sees the board through ``rt_right_board = rt_right_left o rt_left_board``, so
every dot seen by *either* camera constrains the rig (a dot seen only by the right camera still
pins that pair's pose and the rig transform). The cost is the sum of squared reprojection errors
in pixels of both cameras, minimised by Levenberg-Marquardt on the normal equations. The
parameter count is small (``6 V + 6 + 2 (4 + D)``), so ``J^T J`` is formed densely from per-view
blocks (each view touches only its pose, the rig transform and one camera's intrinsics); the
Jacobians are analytic: ``cv2.projectPoints`` for projection, ``cv2.composeRT`` for the chain
through the rig transform.

Robustness as in the mono stage: k-sigma rejection of dots (per-point residual against a robust
per-coordinate sigma), then of whole pairs (a pair whose inlier RMS is far above the median
pair, or that lost most of its dots: typically an unsynchronised pair), re-solving each round.

Uncertainty: ``Cov = s^2 (J^T J)^-1`` at the solution, ``s^2`` the residual variance per
coordinate (``2 cost / (m - n)``) or a given noise level. The baseline's sigma is the
delta-method sigma of ``|t|``; the rotation's is the RMS of the rotation-error angle,
``sqrt(trace(J_l C_r J_l^T))`` with ``J_l`` the left Jacobian of SO(3).

Symbols: ``V`` pairs, ``P`` target points, ``D`` distortion coefficients, ``n`` parameters,
``m`` residual coordinates.

References
----------
.. [1] B. Triggs, P. McLauchlan, R. Hartley, A. Fitzgibbon, "Bundle adjustment - a modern
       synthesis", 2000: sparse normal equations, covariance from the inverse Hessian (sec. 6, 9).
.. [2] D. W. Marquardt, "An algorithm for least-squares estimation of nonlinear parameters",
       SIAM J. Appl. Math. 11(2), 1963: the damped step ``(H + lambda diag(H)) dx = -g``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import LENS_MODELS, Camera, R_from_r
from .geometry import compose_rt, epipolar_distances, invert_rt, r_from_R, so3_left_jacobian
from .observations import RigObservations
from .rig import Rig

__all__ = ["RigParams", "RigResult", "calibrate_rig", "initial_rig", "rig_residuals"]

_DIST_NAMES = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"]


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
        if self.lens_model is not None and self.lens_model not in LENS_MODELS:
            raise ValueError(f"lens_model must be one of {sorted(LENS_MODELS)} or None, got {self.lens_model!r}")
        if not self.reject_k > 0:
            raise ValueError(f"reject_k must be > 0, got {self.reject_k}")
        if not (self.min_outlier_px >= 0 and self.min_pair_rms_px >= 0):
            raise ValueError(f"min_outlier_px and min_pair_rms_px must be >= 0, got "
                             f"{self.min_outlier_px}, {self.min_pair_rms_px}")
        if not self.reject_pair_ratio > 1:
            raise ValueError(f"reject_pair_ratio must be > 1, got {self.reject_pair_ratio}")
        if not 0 <= self.min_inlier_fraction < 1:
            raise ValueError(f"min_inlier_fraction must be in [0, 1), got {self.min_inlier_fraction}")
        if self.max_rounds < 1 or self.max_iterations < 1:
            raise ValueError("max_rounds and max_iterations must be >= 1")
        if self.min_points < 4:
            raise ValueError(f"min_points must be >= 4 (PnP), got {self.min_points}")
        if self.noise_px is not None and not self.noise_px > 0:
            raise ValueError(f"noise_px must be > 0 or None, got {self.noise_px}")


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
# Initialisation
# ------------------------------------------------------------------------------------------

def _dist_for(cam: Camera, lens_model: str | None) -> np.ndarray:
    d = np.asarray(cam.dist, float)
    if lens_model is None:
        return d
    D = LENS_MODELS[lens_model]
    out = np.zeros(D)
    out[:min(D, len(d))] = d[:D]
    return out


def _pnp(cam: Camera, P: np.ndarray, q: np.ndarray) -> np.ndarray | None:
    """Board -> camera pose from one view (IPPE for planar targets, SQPnP otherwise), or None."""
    import cv2

    dist = cam.dist if len(cam.dist) else None
    planar = np.ptp(P[:, 2]) < 1e-9 * max(1.0, np.abs(P).max())
    try:
        if planar:
            ok, r, t = cv2.solvePnP(P, q, cam.K, dist, flags=cv2.SOLVEPNP_IPPE)
        else:
            ok, r, t = cv2.solvePnP(P, q, cam.K, dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            return None
        ok, r, t = cv2.solvePnP(P, q, cam.K, dist, r, t, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
    except cv2.error:
        return None
    rt = np.r_[r.ravel(), t.ravel()]
    if not ok or not np.all(np.isfinite(rt)) or rt[5] <= 0:
        return None
    return rt


def _mean_rt(rts: np.ndarray) -> np.ndarray:
    """Robust mean of rigid transforms: chordal L2 mean rotation, per-axis median translation."""
    Rs = np.array([R_from_r(rt[:3]) for rt in rts])
    U, _, Vt = np.linalg.svd(Rs.sum(axis=0))
    R = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    return np.r_[r_from_R(R), np.median(rts[:, 3:], axis=0)]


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
    V = obs.n_pairs
    pose_l = np.full((V, 6), np.nan)
    pose_r = np.full((V, 6), np.nan)
    for i in range(V):
        for cam, idx, q, out in ((cam_left, obs.point_index_left[i], obs.q_left[i], pose_l),
                                 (cam_right, obs.point_index_right[i], obs.q_right[i], pose_r)):
            if len(idx) >= min_points:
                rt = _pnp(cam, points[idx], q)
                if rt is not None:
                    out[i] = rt
    both = np.flatnonzero(np.isfinite(pose_l[:, 0]) & np.isfinite(pose_r[:, 0]))
    reasons = ["" for _ in range(V)]
    if len(both) == 0:
        return None, pose_l, [f"fewer than {min_points} dots or no PnP pose" for _ in range(V)]
    rl = np.array([compose_rt(pose_r[i], invert_rt(pose_l[i])) for i in both])
    rt_rl = _mean_rt(rl)
    rt_lr = invert_rt(rt_rl)
    for i in range(V):
        if not np.isfinite(pose_l[i, 0]):
            if np.isfinite(pose_r[i, 0]):
                pose_l[i] = compose_rt(rt_lr, pose_r[i])
            else:
                reasons[i] = f"fewer than {min_points} dots (or no PnP pose) in both cameras"
    return rt_rl, pose_l, reasons


# ------------------------------------------------------------------------------------------
# The least-squares problem
# ------------------------------------------------------------------------------------------

class _Problem:
    """Parameter layout, residuals and normal equations of the rig solve."""

    def __init__(self, obs: RigObservations, points: np.ndarray, dist_len: tuple[int, int],
                 free: tuple[bool, bool], pairs: np.ndarray):
        self.obs = obs
        self.points = points
        self.D = dist_len
        self.free = free
        self.pairs = np.asarray(pairs, int)  # used pair indices, in parameter order
        nI = [4 + d if f else 0 for d, f in zip(dist_len, free)]
        self.off_intr = (0, nI[0])
        self.n_intr = tuple(nI)
        self.off_rig = nI[0] + nI[1]
        self.off_pose = self.off_rig + 6
        self.n = self.off_pose + 6 * len(self.pairs)

    def names(self) -> tuple[str, ...]:
        out = []
        for side, f, D in (("left", self.free[0], self.D[0]), ("right", self.free[1], self.D[1])):
            if f:
                out += [f"{side}.{nm}" for nm in ["fx", "fy", "cx", "cy"] + _DIST_NAMES[:D]]
        out += [f"rig.{nm}" for nm in ("rx", "ry", "rz", "tx", "ty", "tz")]
        for v in self.pairs:
            out += [f"pose{v}.{nm}" for nm in ("rx", "ry", "rz", "tx", "ty", "tz")]
        return tuple(out)

    def pack(self, intr_l: np.ndarray, intr_r: np.ndarray, rt_rl: np.ndarray, poses: np.ndarray) -> np.ndarray:
        x = np.zeros(self.n)
        if self.free[0]:
            x[self.off_intr[0]:self.off_intr[0] + self.n_intr[0]] = intr_l
        if self.free[1]:
            x[self.off_intr[1]:self.off_intr[1] + self.n_intr[1]] = intr_r
        x[self.off_rig:self.off_rig + 6] = rt_rl
        x[self.off_pose:] = np.asarray(poses, float)[self.pairs].ravel()
        return x

    def unpack_intr(self, x: np.ndarray, fixed: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        out = []
        for k in range(2):
            if self.free[k]:
                out.append(x[self.off_intr[k]:self.off_intr[k] + self.n_intr[k]])
            else:
                out.append(fixed[k])
        return out[0], out[1]

    def evaluate(self, x: np.ndarray, fixed_intr, masks, want_normal: bool = True, all_points: bool = False):
        """Cost, normal matrix, gradient and per-view residuals at ``x``.

        ``masks`` are per-camera, per-pair boolean masks of the dots used. With ``all_points``
        residuals are computed for every dot (for rejection) but only masked ones enter the cost.
        """
        import cv2

        intr = self.unpack_intr(x, fixed_intr)
        rt_rl = x[self.off_rig:self.off_rig + 6]
        H = np.zeros((self.n, self.n)) if want_normal else None
        g = np.zeros(self.n) if want_normal else None
        cost = 0.0
        m = 0
        res_out: list[dict[int, np.ndarray]] = [{}, {}]
        rig_cols = np.arange(self.off_rig, self.off_rig + 6)
        for j, v in enumerate(self.pairs):
            rt_lb = x[self.off_pose + 6 * j:self.off_pose + 6 * j + 6]
            pose_cols = np.arange(self.off_pose + 6 * j, self.off_pose + 6 * j + 6)
            comp = None
            for k in range(2):
                idx = (self.obs.point_index_left, self.obs.point_index_right)[k][v]
                q = (self.obs.q_left, self.obs.q_right)[k][v]
                mask = masks[k][v]
                sel = np.ones(len(idx), bool) if all_points else mask
                if not sel.any():
                    res_out[k][v] = np.zeros((len(idx), 2)) * np.nan if all_points else np.zeros((0, 2))
                    continue
                fx, fy, cx, cy = intr[k][:4]
                Kc = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
                dist = intr[k][4:] if self.D[k] else None
                if k == 0:
                    rvec, tvec = rt_lb[:3], rt_lb[3:]
                else:
                    comp = cv2.composeRT(rt_lb[:3], rt_lb[3:], rt_rl[:3], rt_rl[3:])
                    rvec, tvec = comp[0].ravel(), comp[1].ravel()
                P = self.points[idx[sel]].reshape(-1, 1, 3)
                qh, J = cv2.projectPoints(P, rvec, tvec, Kc, dist)
                r = (qh.reshape(-1, 2) - q[sel])
                if all_points:
                    res_out[k][v] = r
                    r = r[mask[sel]]
                    J = J.reshape(-1, 2, J.shape[1])[mask[sel]].reshape(-1, J.shape[-1])
                else:
                    res_out[k][v] = r
                rf = r.ravel()
                cost += 0.5 * float(rf @ rf)
                m += rf.size
                if not want_normal or rf.size == 0:
                    continue
                Jp = J[:, 0:6]
                blocks, cols = [], []
                if k == 0:
                    blocks.append(Jp)
                    cols.append(pose_cols)
                else:
                    _, _, dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = comp
                    M1 = np.block([[dr3dr1, dr3dt1], [dt3dr1, dt3dt1]])  # d rt_RB / d rt_LB
                    M2 = np.block([[dr3dr2, dr3dt2], [dt3dr2, dt3dt2]])  # d rt_RB / d rt_RL
                    blocks += [Jp @ M1, Jp @ M2]
                    cols += [pose_cols, rig_cols]
                if self.free[k]:
                    blocks.append(J[:, 6:10 + self.D[k]])
                    cols.append(np.arange(self.off_intr[k], self.off_intr[k] + self.n_intr[k]))
                Jv = np.hstack(blocks)
                cv = np.concatenate(cols)
                H[np.ix_(cv, cv)] += Jv.T @ Jv
                g[cv] += Jv.T @ rf
        return cost, H, g, res_out, m


def _lm(prob: _Problem, x: np.ndarray, fixed_intr, masks, max_iterations: int):
    """Levenberg-Marquardt with Marquardt's diagonal scaling [2]. Returns x, cost, H, iterations, converged."""
    cost, H, g, _, m = prob.evaluate(x, fixed_intr, masks)
    lam = 1e-3
    it = 0
    converged = False
    while it < max_iterations:
        it += 1
        d = np.diag(H).copy()
        d[d <= 0] = 1.0
        accepted = False
        for _ in range(12):
            try:
                step = np.linalg.solve(H + lam * np.diag(d), -g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            x_new = x + step
            cost_new, H_new, g_new, _, _ = prob.evaluate(x_new, fixed_intr, masks)
            if np.isfinite(cost_new) and cost_new <= cost:
                accepted = True
                break
            lam *= 10
        if not accepted:
            converged = True  # no descent direction left at machine precision
            break
        dcost = cost - cost_new
        x, cost, H, g = x_new, cost_new, H_new, g_new
        lam = max(lam / 10, 1e-12)
        # statistically negligible progress: the chi^2 (cost / s^2, s^2 ~ 2 cost / m) moved
        # by less than 2e-6, i.e. the parameters by ~1e-3 of their sigma
        if dcost <= 1e-6 * max(cost, 1e-300) / max(m, 1) or np.max(np.abs(step)) < 1e-12:
            converged = True
            break
    return x, cost, H, it, converged


# ------------------------------------------------------------------------------------------
# Public solve
# ------------------------------------------------------------------------------------------

def _fail(reason: str, V: int, params: RigParams, pair_reason=None) -> RigResult:
    return RigResult(ok=False, reason=reason, rt_left_board=np.full((V, 6), np.nan),
                     pair_used=np.zeros(V, bool), pair_reason=tuple(pair_reason or [reason] * V), params=params)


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
    for idx_list in (obs.point_index_left, obs.point_index_right):
        for idx in idx_list:
            if len(idx) and idx.max() >= len(points):
                raise ValueError(f"a point index ({idx.max()}) is out of range for {len(points)} target points")
    for ql in (obs.q_left, obs.q_right):
        for q in ql:
            if not np.all(np.isfinite(q)):
                raise ValueError("observations contain non-finite pixel positions")
    V = obs.n_pairs
    if V == 0:
        return _fail("no image pairs", 0, params)

    free = (not params.fix_intrinsics_left, not params.fix_intrinsics_right)
    cams = []
    for cam, f in zip((cam_left, cam_right), free):
        cams.append(cam.replace(dist=_dist_for(cam, params.lens_model)) if f else cam)
    cam_left, cam_right = cams
    D = (len(cam_left.dist), len(cam_right.dist))

    rt_rl, poses, reasons = initial_rig(obs, points, cam_left, cam_right, params.min_points)
    if rt_rl is None:
        return _fail("no pair in which both cameras see enough of the target for a pose "
                     f"(>= {params.min_points} dots each)", V, params, reasons)
    active = np.array([r == "" for r in reasons])
    masks = [[np.ones(len(a), bool) if active[v] else np.zeros(len(a), bool)
              for v, a in enumerate(idx_list)] for idx_list in (obs.point_index_left, obs.point_index_right)]
    fixed_intr = (np.r_[cam_left.fx, cam_left.fy, cam_left.cx, cam_left.cy, cam_left.dist],
                  np.r_[cam_right.fx, cam_right.fy, cam_right.cx, cam_right.cy, cam_right.dist])
    pair_reason = list(reasons)
    x = None
    total_it = 0
    converged = False
    n_rounds = 0
    prob = None
    for rnd in range(params.max_rounds):
        n_rounds = rnd + 1
        pairs = np.flatnonzero(active)
        n_obs = sum(int(masks[k][v].sum()) for k in range(2) for v in pairs)
        prob = _Problem(obs, points, D, free, pairs)
        if 2 * n_obs <= prob.n:
            return _fail(f"too few dots ({n_obs}) for {prob.n} unknowns", V, params, pair_reason)
        if x is None:
            x0 = prob.pack(fixed_intr[0], fixed_intr[1], rt_rl, poses)
        else:  # carry the previous solution over to the (possibly smaller) set of pairs
            x0 = prob.pack(*prob_prev.unpack_intr(x, fixed_intr), x[prob_prev.off_rig:prob_prev.off_rig + 6],
                           _poses_of(prob_prev, x, poses))
        x, cost, H, it, converged = _lm(prob, x0, fixed_intr, masks, params.max_iterations)
        total_it += it
        prob_prev = prob
        # -- rejection ---------------------------------------------------------------------
        _, _, _, res_all, _ = prob.evaluate(x, fixed_intr, masks, want_normal=False, all_points=True)
        inl = np.concatenate([res_all[k][v][masks[k][v]].ravel() for k in range(2) for v in pairs])
        sigma = 1.4826 * float(np.median(np.abs(inl))) if inl.size else np.nan
        changed = False
        new_masks = [list(masks[0]), list(masks[1])]
        for k in range(2):
            for v in pairs:
                nm = np.linalg.norm(res_all[k][v], axis=1) <= max(params.reject_k * sigma, params.min_outlier_px)
                if not np.array_equal(nm, masks[k][v]):
                    changed = True
                new_masks[k][v] = nm
        pair_rms = np.full(V, np.nan)
        frac = np.full(V, np.nan)
        for v in pairs:
            r = np.concatenate([res_all[k][v][new_masks[k][v]] for k in range(2)])
            n_all = sum(len(res_all[k][v]) for k in range(2))
            pair_rms[v] = np.sqrt(np.mean(np.sum(r**2, axis=1))) if len(r) else np.inf
            frac[v] = len(r) / max(n_all, 1)
        med = float(np.nanmedian(pair_rms[pairs])) if len(pairs) else np.nan
        for v in pairs:
            why = ""
            if len(pairs) >= 3 and pair_rms[v] > params.reject_pair_ratio * max(med, params.min_pair_rms_px):
                why = f"pair RMS {pair_rms[v]:.3f} px > {params.reject_pair_ratio:g} x median {med:.3f} px"
            elif frac[v] < params.min_inlier_fraction:
                why = f"only {100 * frac[v]:.0f}% of its dots are inliers"
            if why:
                active[v] = False
                pair_reason[v] = why
                new_masks[0][v] = np.zeros(len(new_masks[0][v]), bool)
                new_masks[1][v] = np.zeros(len(new_masks[1][v]), bool)
                changed = True
        masks = new_masks
        if not changed:
            break
        if not active.any():
            return _fail("every pair was rejected", V, params, pair_reason)
    else:
        # last round changed the masks: solve once more with them
        pairs = np.flatnonzero(active)
        prob = _Problem(obs, points, D, free, pairs)
        x0 = prob.pack(*prob_prev.unpack_intr(x, fixed_intr), x[prob_prev.off_rig:prob_prev.off_rig + 6],
                       _poses_of(prob_prev, x, poses))
        x, cost, H, it, converged = _lm(prob, x0, fixed_intr, masks, params.max_iterations)
        total_it += it
    return _finish(obs, points, prob, x, fixed_intr, masks, active, pair_reason, params, n_rounds,
                   total_it, converged, cam_left, cam_right)


def _poses_of(prob: _Problem, x: np.ndarray, poses_init: np.ndarray) -> np.ndarray:
    out = np.array(poses_init, float, copy=True)
    for j, v in enumerate(prob.pairs):
        out[v] = x[prob.off_pose + 6 * j:prob.off_pose + 6 * j + 6]
    return out


def _finish(obs, points, prob: _Problem, x, fixed_intr, masks, active, pair_reason, params, n_rounds,
            total_it, converged, cam_left, cam_right) -> RigResult:
    V = obs.n_pairs
    cost, H, _, res_all, m = prob.evaluate(x, fixed_intr, masks, want_normal=True, all_points=True)
    intr_l, intr_r = prob.unpack_intr(x, fixed_intr)
    rt_rl = x[prob.off_rig:prob.off_rig + 6].copy()
    cl = Camera(K=np.array([[intr_l[0], 0, intr_l[2]], [0, intr_l[1], intr_l[3]], [0, 0, 1.0]]),
                dist=intr_l[4:], size=cam_left.size, name=cam_left.name or "left")
    cr = Camera(K=np.array([[intr_r[0], 0, intr_r[2]], [0, intr_r[1], intr_r[3]], [0, 0, 1.0]]),
                dist=intr_r[4:], size=cam_right.size, name=cam_right.name or "right")
    rig = Rig(camera_left=cl, camera_right=cr, rt_right_left=rt_rl)
    dof = m - prob.n
    s2 = params.noise_px**2 if params.noise_px is not None else (2 * cost / dof if dof > 0 else np.nan)
    try:
        cov = s2 * np.linalg.inv(H)
    except np.linalg.LinAlgError:
        cov = np.full((prob.n, prob.n), np.nan)
    ir = slice(prob.off_rig, prob.off_rig + 3)
    it_ = slice(prob.off_rig + 3, prob.off_rig + 6)
    t = rt_rl[3:]
    b = float(np.linalg.norm(t))
    gb = t / b
    sigma_b = float(np.sqrt(max(gb @ cov[it_, it_] @ gb, 0.0)))
    Jl = so3_left_jacobian(rt_rl[:3])
    Cw = Jl @ cov[ir, ir] @ Jl.T
    sig_rot = float(np.degrees(np.sqrt(max(np.trace(Cw), 0.0))))
    sig_intr = []
    for k in range(2):
        if prob.free[k]:
            sl = slice(prob.off_intr[k], prob.off_intr[k] + prob.n_intr[k])
            sig_intr.append(np.sqrt(np.clip(np.diag(cov[sl, sl]), 0, None)))
        else:
            sig_intr.append(np.zeros(4 + prob.D[k]))
    rt_lb = np.full((V, 6), np.nan)
    for j, v in enumerate(prob.pairs):
        rt_lb[v] = x[prob.off_pose + 6 * j:prob.off_pose + 6 * j + 6]
    residual = [[], []]
    inlier = [[], []]
    pair_rms = np.full((V, 2), np.nan)
    for k, idx_list in enumerate((obs.point_index_left, obs.point_index_right)):
        for v in range(V):
            if v in res_all[k]:
                r = res_all[k][v]
                if r.shape[0] != len(idx_list[v]):  # a camera with no dots in a used pair
                    r = np.full((len(idx_list[v]), 2), np.nan)
            else:
                r = np.full((len(idx_list[v]), 2), np.nan)
            residual[k].append(r)
            mk = masks[k][v] if active[v] else np.zeros(len(idx_list[v]), bool)
            inlier[k].append(mk)
            if mk.any():
                pair_rms[v, k] = float(np.sqrt(np.mean(np.sum(r[mk] ** 2, axis=1))))
    rin = [np.concatenate([residual[k][v][inlier[k][v]] for v in range(V)] + [np.zeros((0, 2))]) for k in range(2)]
    both = np.concatenate(rin)
    rms_pt = float(np.sqrt(np.mean(np.sum(both**2, axis=1)))) if len(both) else np.nan
    rms_l = float(np.sqrt(np.mean(np.sum(rin[0] ** 2, axis=1)))) if len(rin[0]) else np.nan
    rms_r = float(np.sqrt(np.mean(np.sum(rin[1] ** 2, axis=1)))) if len(rin[1]) else np.nan
    # epipolar error over inlier dots seen by both cameras
    pair_epi = np.full(V, np.nan)
    all_d = []
    for v in range(V):
        if not active[v]:
            continue
        a, bidx = obs.point_index_left[v], obs.point_index_right[v]
        _, ia, ib = np.intersect1d(a, bidx, assume_unique=True, return_indices=True)
        keep = inlier[0][v][ia] & inlier[1][v][ib]
        if keep.any():
            d = epipolar_distances(cl, cr, rt_rl, obs.q_left[v][ia[keep]], obs.q_right[v][ib[keep]])
            pair_epi[v] = float(np.sqrt(np.mean(d**2)))
            all_d.append(d.ravel())
    epi = float(np.sqrt(np.mean(np.concatenate(all_d) ** 2))) if all_d else np.nan
    rejected = int(sum((~inlier[k][v]).sum() for k in range(2) for v in range(V) if active[v]))
    for v in range(V):
        if not active[v] and not pair_reason[v]:
            pair_reason[v] = "not used"
    return RigResult(
        ok=True, reason="", rig=rig, rt_left_board=rt_lb, pair_used=active.copy(),
        pair_reason=tuple(pair_reason), inlier_left=tuple(inlier[0]), inlier_right=tuple(inlier[1]),
        residual_left=tuple(residual[0]), residual_right=tuple(residual[1]),
        rms_per_point_px=rms_pt, rms_per_coordinate_px=rms_pt / np.sqrt(2), rms_per_point_left_px=rms_l,
        rms_per_point_right_px=rms_r, pair_rms_per_point_px=pair_rms, epipolar_rms_px=epi,
        pair_epipolar_rms_px=pair_epi, sigma_px=float(np.sqrt(s2)), covariance=cov, param_names=prob.names(),
        baseline_mm=b, sigma_baseline_mm=sigma_b,
        sigma_translation_mm=np.sqrt(np.clip(np.diag(cov[it_, it_]), 0, None)),
        sigma_rotation_deg=sig_rot, sigma_rotation_axes_deg=np.degrees(np.sqrt(np.clip(np.diag(Cw), 0, None))),
        sigma_intrinsics_left=sig_intr[0], sigma_intrinsics_right=sig_intr[1], n_rounds=n_rounds,
        n_iterations=total_it, converged=bool(converged), rejected_dots=rejected, params=params)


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
