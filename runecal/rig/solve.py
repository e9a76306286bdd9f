"""Joint calibration of an N-camera rig: intrinsics, one board pose per frame, one transform per camera.

The unknowns are

* the intrinsics ``fx fy cx cy d_1..d_D`` of every camera whose intrinsics are free,
* ``rt_cam_ref[c]`` (6 per camera but the reference): reference camera -> camera ``c``,
  shared by every frame (the rigid rig),
* ``rt_ref_board[f]`` (6 per used frame): board -> reference camera.

Camera ``c`` sees the board of frame ``f`` through ``rt_c_board = rt_cam_ref[c] o
rt_ref_board[f]``, so every dot seen by *any* camera constrains the rig, and a frame the
reference camera missed still has its pose (through the cameras that saw it). The cost is the
sum of squared reprojection errors in pixels over all cameras, minimised by
Levenberg-Marquardt on the normal equations. ``J^T J`` is formed densely from per-view blocks
(each view touches its frame's pose, its camera's transform and its camera's intrinsics; ``n =
6 F + 6 (C - 1) + sum (4 + D_c)`` stays a few hundred); the Jacobians are analytic:
``cv2.projectPoints`` for projection, ``cv2.composeRT`` for the chain through the camera's
transform. With two cameras this is exactly the stereo solve (:func:`runecal.stereo.calibrate_rig`
is this function with ``C = 2``).

Stages, in the order they run:

1. PnP of every (frame, camera) with at least ``min_points`` dots, with the initial intrinsics.
2. The co-visibility graph (:mod:`.graph`): cameras joined where both have a pose in a frame.
   A graph that is not connected cannot be calibrated: the result is falsy and its reason
   names the components.
3. Initial transforms along the maximum spanning tree from the reference: for each tree edge
   (parent, child) the robust mean (chordal L2 rotation, per-axis median translation) of
   ``rt_child_board o rt_parent_board^-1`` over their shared frames, chained to the reference.
   Each frame's initial pose: the reference camera's PnP, else that of the camera with the
   most dots, moved to the reference frame through its initial transform.
4. Levenberg-Marquardt, then k-sigma rejection of dots (per-point residual against a robust
   per-coordinate sigma) and of whole frames (inlier RMS far above the median frame's, or most
   dots lost: an unsynchronised frame), re-solving each round.
5. Covariance ``s^2 (J^T J)^-1`` at the solution (``s^2 = 2 cost / (m - n)`` or the given
   noise); per camera the sigmas of its transform to the reference, and for every pair of
   cameras those of the transform between them by the delta method through the composition.

Symbols: ``F`` frames, ``C`` cameras, ``P`` target points, ``D_c`` distortion coefficients of
camera ``c``, ``n`` parameters, ``m`` residual coordinates.

References
----------
.. [1] B. Triggs, P. McLauchlan, R. Hartley, A. Fitzgibbon, "Bundle adjustment - a modern
       synthesis", 2000: sparse normal equations, covariance from the inverse Hessian (sec. 6, 9).
.. [2] D. W. Marquardt, "An algorithm for least-squares estimation of nonlinear parameters",
       SIAM J. Appl. Math. 11(2), 1963: the damped step ``(H + lambda diag(H)) dx = -g``.
.. [3] J. Sola, J. Deray, D. Atchuthan, "A micro Lie theory for state estimation in robotics",
       arXiv:1812.01537, 2018: the left Jacobian of SO(3) (eq. 174), used for rotation sigmas.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..camera import LENS_MODELS, Camera, R_from_r, compose_rt, invert_rt, r_from_R
from .graph import components, describe_components, shared_frames, spanning_tree
from .observations import FrameObservations

__all__ = ["MultiRigParams", "MultiRigResult", "PairExtrinsics", "InitialRig", "calibrate_multi_rig",
           "initial_multi_rig", "pair_extrinsics", "so3_left_jacobian"]

_DIST_NAMES = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"]
_RT_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")


def so3_left_jacobian(r: np.ndarray) -> np.ndarray:
    """(3, 3) left Jacobian of SO(3) at the Rodrigues vector ``r`` (rad) [3].

    ``R(r + dr) = exp([J dr]_x) R(r)`` to first order, so a covariance ``C`` of ``r`` becomes
    the covariance ``J C J^T`` of the small rotation error expressed as an axis-angle vector in
    the output frame (rad^2); its trace is the mean squared rotation-error angle.
    """
    import math

    r = np.asarray(r, float).ravel()
    th = math.sqrt(float(r @ r))
    S = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    if th < 1e-8:
        return np.eye(3) + 0.5 * S + S @ S / 6.0
    return np.eye(3) + (1 - math.cos(th)) / th**2 * S + (th - math.sin(th)) / th**3 * (S @ S)


@dataclass(frozen=True)
class MultiRigParams:
    """Parameters of the joint N-camera rig solve.

    Attributes
    ----------
    fix_intrinsics : tuple of str, default ()
        Names of the cameras whose ``K`` and distortion are kept as given (e.g. from a trusted
        mono calibration with many more views). Their uncertainty is then not in the rig's
        sigmas, which are optimistic by that much.
    lens_model : str or None, default None
        ``opencv4``/``opencv5``/``opencv8``/``opencv12`` for the *free* cameras (coefficients
        padded with zeros or truncated); None keeps each given camera's model.
    reject_k : float, sigma units, default 4.0
        A dot is an outlier when its residual norm (px) exceeds ``reject_k`` times the robust
        per-coordinate sigma (for Gaussian noise ``exp(-k^2/2)`` of good dots, 3e-4 at 4).
        Lower it for detectors with heavy tails; raise it to keep more dots on clean data.
    min_outlier_px : float, pixels, default 0.15
        A dot whose residual norm is below this is never an outlier (real centre noise has
        heavier tails than one Gaussian; rejecting 0.05 px residuals only throws data away).
    min_frame_rms_px : float, pixels, default 0.01
        Floor of the median frame RMS in the frame test (keeps noise-free data from
        rejecting frames over rounding-level differences).
    reject_frame_ratio : float, unitless, default 3.0
        A frame is rejected when its inlier per-point RMS exceeds this times the median
        frame's (unsynchronised or mismatched pictures). Tested only with 3 or more frames.
    min_inlier_fraction : float, unitless, default 0.5
        A frame is also rejected when fewer than this fraction of its dots are inliers.
    max_rounds : int, default 6
        Solve/reject rounds.
    min_points : int, default 6
        Fewest dots a camera must see in a frame for its own PnP pose (initialisation and the
        co-visibility graph). A camera with fewer still contributes its dots to the solve.
    max_iterations : int, default 100
        Levenberg-Marquardt iterations per round.
    noise_px : float or None, pixels per coordinate, default None
        Known detection noise for the covariance; None estimates it from the residuals.
    """

    fix_intrinsics: tuple = ()
    lens_model: str | None = None
    reject_k: float = 4.0
    min_outlier_px: float = 0.15
    min_frame_rms_px: float = 0.01
    reject_frame_ratio: float = 3.0
    min_inlier_fraction: float = 0.5
    max_rounds: int = 6
    min_points: int = 6
    max_iterations: int = 100
    noise_px: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.fix_intrinsics, str):
            raise TypeError("fix_intrinsics must be a tuple of camera names, not a string")
        object.__setattr__(self, "fix_intrinsics", tuple(str(n) for n in self.fix_intrinsics))
        if self.lens_model is not None and self.lens_model not in LENS_MODELS:
            raise ValueError(f"lens_model must be one of {sorted(LENS_MODELS)} or None, got {self.lens_model!r}")
        if not self.reject_k > 0:
            raise ValueError(f"reject_k must be > 0, got {self.reject_k}")
        if not (self.min_outlier_px >= 0 and self.min_frame_rms_px >= 0):
            raise ValueError(f"min_outlier_px and min_frame_rms_px must be >= 0, got "
                             f"{self.min_outlier_px}, {self.min_frame_rms_px}")
        if not self.reject_frame_ratio > 1:
            raise ValueError(f"reject_frame_ratio must be > 1, got {self.reject_frame_ratio}")
        if not 0 <= self.min_inlier_fraction < 1:
            raise ValueError(f"min_inlier_fraction must be in [0, 1), got {self.min_inlier_fraction}")
        if self.max_rounds < 1 or self.max_iterations < 1:
            raise ValueError("max_rounds and max_iterations must be >= 1")
        if self.min_points < 4:
            raise ValueError(f"min_points must be >= 4 (PnP), got {self.min_points}")
        if self.noise_px is not None and not self.noise_px > 0:
            raise ValueError(f"noise_px must be > 0 or None, got {self.noise_px}")


@dataclass(frozen=True)
class PairExtrinsics:
    """The transform between two cameras of a calibrated rig, with its 1-sigma.

    Attributes
    ----------
    a, b : int
        Camera indices; ``names`` their names.
    rt_b_a : (6,) float
        Camera ``a`` -> camera ``b`` (Rodrigues rad, mm): ``p_b = R p_a + t``.
    baseline_mm, sigma_baseline_mm : float, mm
        Distance between the optical centres (``|t|``) and its 1-sigma (delta method).
    sigma_translation_mm : (3,) float, mm
        1-sigma of ``t`` per axis (camera ``b`` frame).
    sigma_rotation_deg : float, degrees
        RMS of the rotation-error angle (``sqrt(trace)`` of the axis-angle error covariance).
    sigma_rotation_axes_deg : (3,) float, degrees
        1-sigma of that axis-angle error per axis (camera ``b`` frame).
    shared_frames : int
        Frames in which both cameras had their own pose (0: the pair is bridged through others).
    """

    a: int
    b: int
    names: tuple
    rt_b_a: np.ndarray
    baseline_mm: float
    sigma_baseline_mm: float
    sigma_translation_mm: np.ndarray
    sigma_rotation_deg: float
    sigma_rotation_axes_deg: np.ndarray
    shared_frames: int


@dataclass(frozen=True)
class MultiRigResult:
    """A calibrated N-camera rig with its evidence. Falsy (with ``reason``) when the solve failed.

    Attributes
    ----------
    ok : bool
    reason : str
        Empty on success, else why the rig could not be calibrated.
    camera_names : tuple of C str
    reference : int
        Index of the reference camera (its ``rt_cam_ref`` is zero).
    cameras : tuple of C Camera
        Calibrated (or fixed) intrinsics.
    rt_cam_ref : (C, 6) float
        Reference camera -> camera (Rodrigues rad, mm): ``p_cam = R p_ref + t``.
    rt_ref_board : (F, 6) float
        Board -> reference camera per frame; NaN rows for frames not used.
    frame_used : (F,) bool
    frame_reason : tuple of F str
        Why a frame was not used (``""`` if used).
    inlier : tuple of F tuples of C (N_fc,) bool
        Dots kept by the rejection (all False in unused frames).
    residual : tuple of F tuples of C (N_fc, 2) float, pixels
        ``projected - measured`` of every dot at the solution (NaN in unused frames).
    rms_per_point_px, rms_per_coordinate_px : float, pixels
        Over inlier dots of every camera (per point = sqrt(mean |r|^2); per coordinate = that
        / sqrt(2)).
    camera_rms_per_point_px : (C,) float, pixels
    frame_rms_per_point_px : (F, C) float, pixels
        Per-point RMS of inliers in each frame and camera (NaN where none).
    sigma_px : float, pixels per coordinate
        Noise level used for the covariance (estimated or given).
    covariance : (n, n) float
        Parameter covariance in the order of ``param_names`` (rad, mm, px, unitless).
    param_names : tuple of n str
        ``<camera>.fx`` ..., ``<camera>.rx`` ... (its ``rt_cam_ref``), ``pose<f>.rx`` ...
    baseline_mm, sigma_baseline_mm : (C,) float, mm
        Distance of each camera's centre from the reference camera's, and its 1-sigma.
    sigma_translation_mm : (C, 3) float, mm
        1-sigma of ``t`` of ``rt_cam_ref`` per axis (zeros for the reference).
    sigma_rotation_deg : (C,) float, degrees
        RMS of the rotation-error angle of ``rt_cam_ref``.
    sigma_rotation_axes_deg : (C, 3) float, degrees
    sigma_intrinsics : tuple of C (4 + D_c,) float
        1-sigma of ``fx fy cx cy d...`` (px, unitless); zeros when fixed.
    pairs : tuple of PairExtrinsics
        Every pair ``a < b`` of cameras: ``rt_b_a`` and its sigmas.
    shared_frames : (C, C) int
        Co-visibility graph: frames in which both cameras had their own PnP pose.
    spanning_tree : tuple of (int, int)
        (parent, child) edges the initial transforms followed.
    n_rounds, n_iterations : int
    converged : bool
    rejected_dots : int
        Dots rejected as outliers in used frames.
    params : MultiRigParams
    """

    ok: bool
    reason: str = ""
    camera_names: tuple = ()
    reference: int = 0
    cameras: tuple = ()
    rt_cam_ref: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    rt_ref_board: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    frame_used: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    frame_reason: tuple = ()
    inlier: tuple = ()
    residual: tuple = ()
    rms_per_point_px: float = float("nan")
    rms_per_coordinate_px: float = float("nan")
    camera_rms_per_point_px: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frame_rms_per_point_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    sigma_px: float = float("nan")
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    param_names: tuple = ()
    baseline_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma_baseline_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma_translation_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sigma_rotation_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma_rotation_axes_deg: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sigma_intrinsics: tuple = ()
    pairs: tuple = ()
    shared_frames: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), int))
    spanning_tree: tuple = ()
    n_rounds: int = 0
    n_iterations: int = 0
    converged: bool = False
    rejected_dots: int = 0
    params: MultiRigParams = field(default_factory=MultiRigParams)

    def __bool__(self) -> bool:
        return bool(self.ok)

    def pair(self, a: int | str, b: int | str) -> PairExtrinsics:
        """The transform camera ``a`` -> camera ``b`` (indices or names) with its sigmas."""
        ia = a if isinstance(a, (int, np.integer)) else self.camera_names.index(a)
        ib = b if isinstance(b, (int, np.integer)) else self.camera_names.index(b)
        return pair_extrinsics(self, int(ia), int(ib))

    def summary(self) -> str:
        """A few human-readable lines."""
        if not self.ok:
            return f"rig calibration failed: {self.reason}"
        n = int(self.frame_used.sum())
        lines = [f"{len(self.cameras)} cameras (reference {self.camera_names[self.reference]}), "
                 f"{n}/{len(self.frame_used)} frames used, {self.rejected_dots} dots rejected; "
                 f"RMS {self.rms_per_point_px:.4f} px per point ({self.rms_per_coordinate_px:.4f} per coordinate)"]
        for c, name in enumerate(self.camera_names):
            if c == self.reference:
                continue
            lines.append(f"{name}: {self.baseline_mm[c]:.4f} +- {self.sigma_baseline_mm[c]:.4f} mm from "
                         f"{self.camera_names[self.reference]}, rotation sigma {self.sigma_rotation_deg[c]:.5f} deg")
        return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# Stage 1-3: initialisation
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


@dataclass(frozen=True)
class InitialRig:
    """Initial transforms and poses (stages 1-3).

    Attributes
    ----------
    rt_cam_ref : (C, 6) float or None
        Reference -> camera (rad, mm); None when the co-visibility graph is not connected.
    rt_ref_board : (F, 6) float
        Board -> reference camera per frame; NaN rows for frames without any PnP pose.
    reasons : list of F str
        ``""`` or why a frame has no initial pose.
    shared : (C, C) int
        Co-visibility graph (frames in which both cameras have a PnP pose).
    tree : list of (int, int)
        (parent, child) edges of the maximum spanning tree from the reference.
    comps : list of lists of int
        The graph's connected components.
    """

    rt_cam_ref: np.ndarray | None
    rt_ref_board: np.ndarray
    reasons: list
    shared: np.ndarray
    tree: list
    comps: list


def initial_multi_rig(obs: FrameObservations, points: np.ndarray, cameras: Sequence[Camera], reference: int = 0,
                      min_points: int = 6) -> InitialRig:
    """Initial camera transforms and frame poses from per-camera PnP along the spanning tree.

    Parameters
    ----------
    obs : FrameObservations
    points : (P, 3) float, mm, board frame
    cameras : sequence of C Camera
        Initial intrinsics (e.g. from mono calibration).
    reference : int
        Index of the reference camera.
    min_points : int
        Fewest dots for a camera's own PnP in a frame.

    Returns
    -------
    InitialRig
    """
    F, C = obs.n_frames, obs.n_cameras
    pose = np.full((F, C, 6), np.nan)
    for f in range(F):
        for c in range(C):
            idx = obs.point_index[f][c]
            if len(idx) >= min_points:
                rt = _pnp(cameras[c], points[idx], obs.q[f][c])
                if rt is not None:
                    pose[f, c] = rt
    has = np.isfinite(pose[:, :, 0])
    shared = shared_frames(has)
    comps = components(shared)
    tree = spanning_tree(shared, reference)
    both_word = "both cameras" if C == 2 else "every camera"
    if len(comps) > 1:
        return InitialRig(None, pose[:, reference].copy(), [f"fewer than {min_points} dots or no PnP pose"] * F,
                     shared, tree, comps)
    rt_cam_ref = np.zeros((C, 6))
    for parent, child in tree:
        fr = np.flatnonzero(has[:, parent] & has[:, child])
        rel = np.array([compose_rt(pose[f, child], invert_rt(pose[f, parent])) for f in fr])
        rt_cp = _mean_rt(rel)
        rt_cam_ref[child] = rt_cp if parent == reference else compose_rt(rt_cp, rt_cam_ref[parent])
    rt_ref_cam = [None if c == reference else invert_rt(rt_cam_ref[c]) for c in range(C)]
    poses = np.full((F, 6), np.nan)
    reasons = ["" for _ in range(F)]
    counts = obs.counts()
    for f in range(F):
        if has[f, reference]:
            poses[f] = pose[f, reference]
            continue
        cands = [c for c in range(C) if has[f, c]]
        if not cands:
            reasons[f] = f"fewer than {min_points} dots (or no PnP pose) in {both_word}"
            continue
        c = max(cands, key=lambda k: (counts[f, k], -k))
        poses[f] = compose_rt(rt_ref_cam[c], pose[f, c])
    return InitialRig(rt_cam_ref, poses, reasons, shared, tree, comps)


# ------------------------------------------------------------------------------------------
# Stage 4: the least-squares problem
# ------------------------------------------------------------------------------------------

class _Problem:
    """Parameter layout, residuals and normal equations of the rig solve.

    Layout: the free cameras' intrinsics (camera order), the non-reference cameras'
    ``rt_cam_ref`` (camera order), the used frames' ``rt_ref_board``.
    """

    def __init__(self, obs: FrameObservations, points: np.ndarray, dist_len: Sequence[int],
                 free: Sequence[bool], reference: int, frames: np.ndarray):
        self.obs = obs
        self.points = points
        self.D = tuple(int(d) for d in dist_len)
        self.free = tuple(bool(f) for f in free)
        self.ref = int(reference)
        self.frames = np.asarray(frames, int)
        C = len(self.D)
        off = 0
        self.off_intr, self.n_intr = [], []
        for c in range(C):
            n = 4 + self.D[c] if self.free[c] else 0
            self.off_intr.append(off)
            self.n_intr.append(n)
            off += n
        self.off_ext = {}
        for c in range(C):
            if c != self.ref:
                self.off_ext[c] = off
                off += 6
        self.off_pose = off
        self.n = off + 6 * len(self.frames)

    def names(self) -> tuple[str, ...]:
        out = []
        cn = self.obs.camera_names
        for c in range(len(self.D)):
            if self.free[c]:
                out += [f"{cn[c]}.{nm}" for nm in ["fx", "fy", "cx", "cy"] + _DIST_NAMES[:self.D[c]]]
        for c in self.off_ext:
            out += [f"{cn[c]}.{nm}" for nm in _RT_NAMES]
        for f in self.frames:
            out += [f"pose{f}.{nm}" for nm in _RT_NAMES]
        return tuple(out)

    def pack(self, intr: Sequence[np.ndarray], rt_cam_ref: np.ndarray, poses: np.ndarray) -> np.ndarray:
        x = np.zeros(self.n)
        for c in range(len(self.D)):
            if self.free[c]:
                x[self.off_intr[c]:self.off_intr[c] + self.n_intr[c]] = intr[c]
        for c, o in self.off_ext.items():
            x[o:o + 6] = rt_cam_ref[c]
        x[self.off_pose:] = np.asarray(poses, float)[self.frames].ravel()
        return x

    def unpack_intr(self, x: np.ndarray, fixed: Sequence[np.ndarray]) -> list[np.ndarray]:
        return [x[self.off_intr[c]:self.off_intr[c] + self.n_intr[c]] if self.free[c] else fixed[c]
                for c in range(len(self.D))]

    def unpack_ext(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros((len(self.D), 6))
        for c, o in self.off_ext.items():
            out[c] = x[o:o + 6]
        return out

    def poses_of(self, x: np.ndarray, poses_init: np.ndarray) -> np.ndarray:
        out = np.array(poses_init, float, copy=True)
        for j, f in enumerate(self.frames):
            out[f] = x[self.off_pose + 6 * j:self.off_pose + 6 * j + 6]
        return out

    def evaluate(self, x: np.ndarray, fixed_intr, masks, want_normal: bool = True, all_points: bool = False):
        """Cost, normal matrix, gradient and per-view residuals at ``x``.

        ``masks[f][c]`` are boolean masks of the dots used. With ``all_points`` residuals are
        computed for every dot (for rejection) but only masked ones enter the cost. Residuals
        are returned as a dict ``(f, c) -> (N, 2)``.
        """
        import cv2

        intr = self.unpack_intr(x, fixed_intr)
        H = np.zeros((self.n, self.n)) if want_normal else None
        g = np.zeros(self.n) if want_normal else None
        cost = 0.0
        m = 0
        res_out: dict[tuple[int, int], np.ndarray] = {}
        C = len(self.D)
        Ks = []
        for c in range(C):
            fx, fy, cx, cy = intr[c][:4]
            Ks.append(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]))
        for j, f in enumerate(self.frames):
            rt_rb = x[self.off_pose + 6 * j:self.off_pose + 6 * j + 6]
            pose_cols = np.arange(self.off_pose + 6 * j, self.off_pose + 6 * j + 6)
            for c in range(C):
                idx = self.obs.point_index[f][c]
                q = self.obs.q[f][c]
                mask = masks[f][c]
                sel = np.ones(len(idx), bool) if all_points else mask
                if not sel.any():
                    res_out[f, c] = np.zeros((len(idx), 2)) * np.nan if all_points else np.zeros((0, 2))
                    continue
                dist = intr[c][4:] if self.D[c] else None
                comp = None
                if c == self.ref:
                    rvec, tvec = rt_rb[:3], rt_rb[3:]
                else:
                    o = self.off_ext[c]
                    comp = cv2.composeRT(rt_rb[:3], rt_rb[3:], x[o:o + 3], x[o + 3:o + 6])
                    rvec, tvec = comp[0].ravel(), comp[1].ravel()
                P = self.points[idx[sel]].reshape(-1, 1, 3)
                qh, J = cv2.projectPoints(P, rvec, tvec, Ks[c], dist)
                r = (qh.reshape(-1, 2) - q[sel])
                res_out[f, c] = r
                if all_points:
                    r = r[mask[sel]]
                    J = J.reshape(-1, 2, J.shape[1])[mask[sel]].reshape(-1, J.shape[-1])
                rf = r.ravel()
                cost += 0.5 * float(rf @ rf)
                m += rf.size
                if not want_normal or rf.size == 0:
                    continue
                Jp = J[:, 0:6]
                blocks, cols = [], []
                if comp is None:
                    blocks.append(Jp)
                    cols.append(pose_cols)
                else:
                    _, _, dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = comp
                    M1 = np.block([[dr3dr1, dr3dt1], [dt3dr1, dt3dt1]])  # d rt_CB / d rt_RB
                    M2 = np.block([[dr3dr2, dr3dt2], [dt3dr2, dt3dt2]])  # d rt_CB / d rt_CR
                    blocks += [Jp @ M1, Jp @ M2]
                    cols += [pose_cols, np.arange(self.off_ext[c], self.off_ext[c] + 6)]
                if self.free[c]:
                    blocks.append(J[:, 6:10 + self.D[c]])
                    cols.append(np.arange(self.off_intr[c], self.off_intr[c] + self.n_intr[c]))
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

def _fail(reason: str, obs: FrameObservations, ref: int, params: MultiRigParams, frame_reason=None,
          shared=None, tree=()) -> MultiRigResult:
    F = obs.n_frames
    C = obs.n_cameras
    return MultiRigResult(ok=False, reason=reason, camera_names=obs.camera_names, reference=ref,
                          rt_ref_board=np.full((F, 6), np.nan), frame_used=np.zeros(F, bool),
                          frame_reason=tuple(frame_reason or [reason] * F),
                          shared_frames=np.zeros((C, C), int) if shared is None else shared,
                          spanning_tree=tuple(tree), params=params)


def calibrate_multi_rig(obs: FrameObservations, points: np.ndarray, cameras: Sequence[Camera],
                        params: MultiRigParams | None = None, reference: int | str = 0) -> MultiRigResult:
    """Calibrate an N-camera rig jointly from frames of a known target.

    Parameters
    ----------
    obs : FrameObservations
        Dots seen by each camera in each frame (every dot seen by any camera is used).
    points : (P, 3) float, mm, board frame
        Target points the observation indices refer to.
    cameras : sequence of C Camera
        Initial (or, for the cameras named in ``params.fix_intrinsics``, fixed) intrinsics, in
        the order of ``obs.camera_names``; sizes must match ``obs.sizes``.
    params : MultiRigParams, optional
    reference : int or str
        The reference camera (index or name); every transform maps it to a camera.

    Returns
    -------
    MultiRigResult
        Falsy with a reason when the co-visibility graph is not connected (the reason names its
        components) or too few dots remain.

    Raises
    ------
    ValueError, TypeError
        If the inputs are inconsistent (camera count or sizes, unknown camera names, point
        indices out of range, non-finite values).
    """
    params = params or MultiRigParams()
    if not isinstance(obs, FrameObservations):
        raise TypeError(f"obs must be FrameObservations, got {type(obs).__name__}")
    points = np.asarray(points, float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (P, 3), got shape {points.shape}")
    C = obs.n_cameras
    cameras = list(cameras)
    if len(cameras) != C:
        raise ValueError(f"{len(cameras)} cameras given for {C} cameras observed")
    ref = reference if isinstance(reference, (int, np.integer)) else obs.camera_index(reference)
    if not 0 <= int(ref) < C:
        raise ValueError(f"reference {reference!r} out of range for {C} cameras")
    ref = int(ref)
    for nm in params.fix_intrinsics:
        obs.camera_index(nm)  # raises on an unknown name
    for name, cam, size in zip(obs.camera_names, cameras, obs.sizes):
        if not isinstance(cam, Camera):
            raise TypeError(f"camera {name}: expected a Camera, got {type(cam).__name__}")
        if tuple(cam.size) != tuple(size):
            raise ValueError(f"{name} camera size {cam.size} differs from the {name} images' {size}")
    for f in range(obs.n_frames):
        for c in range(C):
            idx = obs.point_index[f][c]
            if len(idx) and idx.max() >= len(points):
                raise ValueError(f"a point index ({idx.max()}) is out of range for {len(points)} target points")
            if not np.all(np.isfinite(obs.q[f][c])):
                raise ValueError("observations contain non-finite pixel positions")
    F = obs.n_frames
    if F == 0:
        return _fail("no frames", obs, ref, params)

    free = tuple(name not in params.fix_intrinsics for name in obs.camera_names)
    cams = [cam.replace(dist=_dist_for(cam, params.lens_model)) if fr else cam for cam, fr in zip(cameras, free)]
    D = tuple(len(cam.dist) for cam in cams)

    # -- stages 1-3 ----------------------------------------------------------------------
    init = initial_multi_rig(obs, points, cams, ref, params.min_points)
    if init.rt_cam_ref is None:
        if C == 2:
            why = ("no pair in which both cameras see enough of the target for a pose "
                   f"(>= {params.min_points} dots each)")
        else:
            why = ("the cameras' co-visibility graph is not connected (cameras in different groups never see "
                   f">= {params.min_points} dots of the board in a common frame): "
                   + describe_components(init.comps, obs.camera_names))
        return _fail(why, obs, ref, params, init.reasons, init.shared, init.tree)
    rt_cr, poses, reasons = init.rt_cam_ref, init.rt_ref_board, init.reasons
    active = np.array([r == "" for r in reasons])
    masks = [[np.ones(len(obs.point_index[f][c]), bool) if active[f] else np.zeros(len(obs.point_index[f][c]), bool)
              for c in range(C)] for f in range(F)]
    fixed_intr = [np.r_[cam.fx, cam.fy, cam.cx, cam.cy, cam.dist] for cam in cams]
    frame_reason = list(reasons)

    # -- stage 4 -------------------------------------------------------------------------
    x = None
    total_it = 0
    converged = False
    n_rounds = 0
    prob = prob_prev = None
    for rnd in range(params.max_rounds):
        n_rounds = rnd + 1
        frames = np.flatnonzero(active)
        n_obs = sum(int(masks[f][c].sum()) for c in range(C) for f in frames)
        prob = _Problem(obs, points, D, free, ref, frames)
        if 2 * n_obs <= prob.n:
            return _fail(f"too few dots ({n_obs}) for {prob.n} unknowns", obs, ref, params, frame_reason,
                         init.shared, init.tree)
        if x is None:
            x0 = prob.pack(fixed_intr, rt_cr, poses)
        else:  # carry the previous solution over to the (possibly smaller) set of frames
            x0 = prob.pack(prob_prev.unpack_intr(x, fixed_intr), prob_prev.unpack_ext(x), prob_prev.poses_of(x, poses))
        x, cost, H, it, converged = _lm(prob, x0, fixed_intr, masks, params.max_iterations)
        total_it += it
        prob_prev = prob
        # -- rejection ---------------------------------------------------------------------
        _, _, _, res_all, _ = prob.evaluate(x, fixed_intr, masks, want_normal=False, all_points=True)
        inl = np.concatenate([res_all[f, c][masks[f][c]].ravel() for c in range(C) for f in frames])
        sigma = 1.4826 * float(np.median(np.abs(inl))) if inl.size else np.nan
        changed = False
        new_masks = [list(m) for m in masks]
        for c in range(C):
            for f in frames:
                nm = np.linalg.norm(res_all[f, c], axis=1) <= max(params.reject_k * sigma, params.min_outlier_px)
                if not np.array_equal(nm, masks[f][c]):
                    changed = True
                new_masks[f][c] = nm
        frame_rms = np.full(F, np.nan)
        frac = np.full(F, np.nan)
        for f in frames:
            r = np.concatenate([res_all[f, c][new_masks[f][c]] for c in range(C)])
            n_all = sum(len(res_all[f, c]) for c in range(C))
            frame_rms[f] = np.sqrt(np.mean(np.sum(r**2, axis=1))) if len(r) else np.inf
            frac[f] = len(r) / max(n_all, 1)
        med = float(np.nanmedian(frame_rms[frames])) if len(frames) else np.nan
        for f in frames:
            why = ""
            if len(frames) >= 3 and frame_rms[f] > params.reject_frame_ratio * max(med, params.min_frame_rms_px):
                why = f"frame RMS {frame_rms[f]:.3f} px > {params.reject_frame_ratio:g} x median {med:.3f} px"
            elif frac[f] < params.min_inlier_fraction:
                why = f"only {100 * frac[f]:.0f}% of its dots are inliers"
            if why:
                active[f] = False
                frame_reason[f] = why
                for c in range(C):
                    new_masks[f][c] = np.zeros(len(new_masks[f][c]), bool)
                changed = True
        masks = new_masks
        if not changed:
            break
        if not active.any():
            return _fail("every frame was rejected", obs, ref, params, frame_reason, init.shared, init.tree)
    else:
        # last round changed the masks: solve once more with them
        frames = np.flatnonzero(active)
        prob = _Problem(obs, points, D, free, ref, frames)
        x0 = prob.pack(prob_prev.unpack_intr(x, fixed_intr), prob_prev.unpack_ext(x), prob_prev.poses_of(x, poses))
        x, cost, H, it, converged = _lm(prob, x0, fixed_intr, masks, params.max_iterations)
        total_it += it
    if not _still_connected(obs, masks, active, ref, params.min_points):
        return _fail("after rejecting frames the cameras are no longer tied to the reference through shared frames",
                     obs, ref, params, frame_reason, init.shared, init.tree)
    return _finish(obs, points, prob, x, fixed_intr, masks, active, frame_reason, params, n_rounds, total_it,
                   converged, cams, init)


def _still_connected(obs, masks, active, ref, min_points) -> bool:
    """Whether the used frames' inlier dots still tie every camera to the others."""
    F, C = obs.n_frames, obs.n_cameras
    has = np.array([[active[f] and masks[f][c].sum() >= 1 for c in range(C)] for f in range(F)], bool).reshape(F, C)
    if C == 1:
        return True
    return len(components(shared_frames(has))) == 1


# ------------------------------------------------------------------------------------------
# Stage 5: covariance and the result
# ------------------------------------------------------------------------------------------

def _rt_sigmas(rt: np.ndarray, cov6: np.ndarray):
    """Baseline, its sigma, per-axis translation sigmas, rotation sigma (deg) and per-axis (deg)."""
    t = rt[3:]
    b = float(np.linalg.norm(t))
    gb = t / b if b > 0 else np.zeros(3)
    sigma_b = float(np.sqrt(max(gb @ cov6[3:, 3:] @ gb, 0.0)))
    Jl = so3_left_jacobian(rt[:3])
    Cw = Jl @ cov6[:3, :3] @ Jl.T
    sig_rot = float(np.degrees(np.sqrt(max(np.trace(Cw), 0.0))))
    return (b, sigma_b, np.sqrt(np.clip(np.diag(cov6[3:, 3:]), 0, None)), sig_rot,
            np.degrees(np.sqrt(np.clip(np.diag(Cw), 0, None))))


def _ext_cov(res: MultiRigResult, a: int, b: int) -> np.ndarray:
    """(12, 12) covariance of (rt_cam_ref[a], rt_cam_ref[b]); zero blocks for the reference."""
    names = res.param_names
    idx = []
    for c in (a, b):
        if c == res.reference:
            idx.append(None)
        else:
            k = names.index(f"{res.camera_names[c]}.rx")
            idx.append(np.arange(k, k + 6))
    out = np.zeros((12, 12))
    for i, ii in enumerate(idx):
        for j, jj in enumerate(idx):
            if ii is not None and jj is not None:
                out[6 * i:6 * i + 6, 6 * j:6 * j + 6] = res.covariance[np.ix_(ii, jj)]
    return out


def pair_extrinsics(res: MultiRigResult, a: int, b: int) -> PairExtrinsics:
    """Camera ``a`` -> camera ``b`` transform of a calibrated rig and its 1-sigma.

    ``rt_b_a = rt_cam_ref[b] o rt_cam_ref[a]^-1``; its covariance is ``J Cov J^T`` with ``J``
    the (6, 12) Jacobian of that composition with respect to both transforms (central
    differences, step 1e-6 rad / mm: the composition is smooth and the truncation error is
    ~1e-12 of the sigmas), ``Cov`` their joint (12, 12) covariance from the solve.
    """
    if not res.ok:
        raise ValueError(f"the rig solve failed: {res.reason}")
    C = len(res.cameras)
    if not (0 <= a < C and 0 <= b < C) or a == b:
        raise ValueError(f"need two different cameras in 0..{C - 1}, got {a}, {b}")

    def f(v):
        return compose_rt(v[6:], invert_rt(v[:6]))

    v0 = np.r_[res.rt_cam_ref[a], res.rt_cam_ref[b]]
    rt = f(v0)
    J = np.zeros((6, 12))
    h = 1e-6
    for k in range(12):
        e = np.zeros(12)
        e[k] = h
        J[:, k] = (f(v0 + e) - f(v0 - e)) / (2 * h)
    cov = J @ _ext_cov(res, a, b) @ J.T
    if a == res.reference:  # exact block (no differencing): rt_b_a = rt_cam_ref[b]
        rt = res.rt_cam_ref[b].copy()
        cov = _ext_cov(res, a, b)[6:, 6:]
    bl, sb, st, sr, sra = _rt_sigmas(rt, cov)
    return PairExtrinsics(a=a, b=b, names=(res.camera_names[a], res.camera_names[b]), rt_b_a=rt, baseline_mm=bl,
                          sigma_baseline_mm=sb, sigma_translation_mm=st, sigma_rotation_deg=sr,
                          sigma_rotation_axes_deg=sra, shared_frames=int(res.shared_frames[a, b]))


def _finish(obs, points, prob: _Problem, x, fixed_intr, masks, active, frame_reason, params, n_rounds,
            total_it, converged, cams0, init) -> MultiRigResult:
    from dataclasses import replace

    F, C = obs.n_frames, obs.n_cameras
    cost, H, _, res_all, m = prob.evaluate(x, fixed_intr, masks, want_normal=True, all_points=True)
    intr = prob.unpack_intr(x, fixed_intr)
    rt_cam_ref = prob.unpack_ext(x)
    cams = []
    for c in range(C):
        v = intr[c]
        cams.append(Camera(K=np.array([[v[0], 0, v[2]], [0, v[1], v[3]], [0, 0, 1.0]]), dist=np.array(v[4:]),
                           size=cams0[c].size, name=cams0[c].name or obs.camera_names[c]))
    dof = m - prob.n
    s2 = params.noise_px**2 if params.noise_px is not None else (2 * cost / dof if dof > 0 else np.nan)
    try:
        cov = s2 * np.linalg.inv(H)
    except np.linalg.LinAlgError:
        cov = np.full((prob.n, prob.n), np.nan)
    base = np.zeros(C)
    sig_b = np.zeros(C)
    sig_t = np.zeros((C, 3))
    sig_r = np.zeros(C)
    sig_ra = np.zeros((C, 3))
    for c, o in prob.off_ext.items():
        base[c], sig_b[c], sig_t[c], sig_r[c], sig_ra[c] = _rt_sigmas(rt_cam_ref[c], cov[o:o + 6, o:o + 6])
    sig_intr = []
    for c in range(C):
        if prob.free[c]:
            sl = slice(prob.off_intr[c], prob.off_intr[c] + prob.n_intr[c])
            sig_intr.append(np.sqrt(np.clip(np.diag(cov[sl, sl]), 0, None)))
        else:
            sig_intr.append(np.zeros(4 + prob.D[c]))
    rt_rb = np.full((F, 6), np.nan)
    for j, f in enumerate(prob.frames):
        rt_rb[f] = x[prob.off_pose + 6 * j:prob.off_pose + 6 * j + 6]
    residual = [[None] * C for _ in range(F)]
    inlier = [[None] * C for _ in range(F)]
    frame_rms = np.full((F, C), np.nan)
    for c in range(C):
        for f in range(F):
            n_fc = len(obs.point_index[f][c])
            r = res_all.get((f, c))
            if r is None or r.shape[0] != n_fc:
                r = np.full((n_fc, 2), np.nan)
            residual[f][c] = r
            mk = masks[f][c] if active[f] else np.zeros(n_fc, bool)
            inlier[f][c] = mk
            if mk.any():
                frame_rms[f, c] = float(np.sqrt(np.mean(np.sum(r[mk] ** 2, axis=1))))
    rin = [np.concatenate([residual[f][c][inlier[f][c]] for f in range(F)] + [np.zeros((0, 2))]) for c in range(C)]
    allr = np.concatenate(rin)
    rms_pt = float(np.sqrt(np.mean(np.sum(allr**2, axis=1)))) if len(allr) else np.nan
    cam_rms = np.array([float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) if len(r) else np.nan for r in rin])
    rejected = int(sum((~inlier[f][c]).sum() for c in range(C) for f in range(F) if active[f]))
    for f in range(F):
        if not active[f] and not frame_reason[f]:
            frame_reason[f] = "not used"
    res = MultiRigResult(
        ok=True, reason="", camera_names=obs.camera_names, reference=prob.ref, cameras=tuple(cams),
        rt_cam_ref=rt_cam_ref, rt_ref_board=rt_rb, frame_used=active.copy(), frame_reason=tuple(frame_reason),
        inlier=tuple(tuple(i) for i in inlier), residual=tuple(tuple(r) for r in residual),
        rms_per_point_px=rms_pt, rms_per_coordinate_px=rms_pt / np.sqrt(2), camera_rms_per_point_px=cam_rms,
        frame_rms_per_point_px=frame_rms, sigma_px=float(np.sqrt(s2)), covariance=cov, param_names=prob.names(),
        baseline_mm=base, sigma_baseline_mm=sig_b, sigma_translation_mm=sig_t, sigma_rotation_deg=sig_r,
        sigma_rotation_axes_deg=sig_ra, sigma_intrinsics=tuple(sig_intr), shared_frames=init.shared,
        spanning_tree=tuple(init.tree), n_rounds=n_rounds, n_iterations=total_it, converged=bool(converged),
        rejected_dots=rejected, params=params)
    pairs = tuple(pair_extrinsics(res, a, b) for a in range(C) for b in range(a + 1, C))
    return replace(res, pairs=pairs)
