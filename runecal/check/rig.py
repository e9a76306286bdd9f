"""Checking a rig: each camera as a mono check, then every camera's transform to the reference.

Both rig files are read: ``runecal rig``'s N-camera ``rig.yaml`` (a ``cameras`` sequence,
:func:`runecal.rig.read_multi_rig`) and ``runecal stereo``'s (``K1 D1 K2 D2 R T``,
:func:`runecal.stereo.read_rig`: cameras "left" (the reference) and "right"). The transforms
``rt_cam_ref`` are re-estimated from the new frames with every camera's intrinsics fixed at the
file's (:func:`runecal.rig.calibrate_multi_rig`, frames matched by file stem with
:func:`runecal.rig.match_frames`), and each non-reference camera's is compared with the file's:

- baseline ``b = |t|`` (distance of its centre from the reference camera's): change ``db`` in mm
  and in sigmas of both estimates, ``z_b = db / sqrt(sigma_b,file^2 + sigma_b,new^2)`` (normal);
- rotation: the angle ``theta`` of ``R_new R_file^T`` in degrees. Each estimate's
  ``sigma_rotation_deg`` is the RMS of its rotation-error angle (the square root of the trace of
  the axis-angle covariance), so for roughly isotropic errors
  ``3 theta^2 / (sigma_rot,file^2 + sigma_rot,new^2)`` is chi-square with 3 degrees of freedom.

Each is tested at ``alpha_params / (2 (C - 1))`` (Bonferroni over the ``C - 1`` transforms).
With the intrinsics fixed the new estimate's sigmas leave out the intrinsics' own uncertainty,
so they are optimistic when the file's cameras were calibrated from few views.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..errors import CameraFileError, InputFileError
from .core import CheckParams, Reference, sheet_from_record

__all__ = ["TransformChange", "RigCheck", "load_rig", "references_from_rig", "transform_test", "check_rig_transforms",
           "parse_inputs_field"]


def _num(v) -> float:
    try:
        f = float(np.asarray(v, float).ravel()[0])
    except (TypeError, ValueError, IndexError):
        return float("nan")
    return f if np.isfinite(f) else float("nan")


def load_rig(path: str | Path):
    """Read either rig file as a :class:`runecal.rig.MultiRig`.

    A stereo ``rig.yaml`` becomes cameras ``left`` (the reference) and ``right``; its
    ``sigma_baseline_mm``, ``sigma_rotation_deg`` and ``sigma_intrinsics_1/2`` go to
    ``extra["cameras_extra"]`` as the N-camera file has them.

    Raises
    ------
    CameraFileError
        If the file is neither.
    """
    from ..rig import MultiRig, read_multi_rig

    try:
        return read_multi_rig(path)
    except CameraFileError as e:
        if "no 'cameras' sequence" not in str(e):
            raise
    from ..stereo import read_rig

    st, _ = read_rig(path)
    ex = dict(st.extra)
    cex = [{"sigma_intrinsics": ex.pop("sigma_intrinsics_1", np.zeros(0))},
           {"sigma_intrinsics": ex.pop("sigma_intrinsics_2", np.zeros(0)),
            "sigma_baseline_mm": ex.get("sigma_baseline_mm"), "sigma_rotation_deg": ex.get("sigma_rotation_deg")}]
    ex["cameras_extra"] = cex
    return MultiRig((st.camera_left.replace(name="left"), st.camera_right.replace(name="right")), ("left", "right"),
                    np.vstack([np.zeros(6), st.rt_right_left]), 0, ex)


def references_from_rig(rig) -> dict[str, Reference]:
    """Each camera of a :class:`runecal.rig.MultiRig` as a :class:`Reference`.

    Sigmas from each camera's ``sigma_intrinsics`` (zeros, "fixed in the rig solve", are
    unknown), the noise from the file's ``noise_sigma_px``, else ``rms_per_coordinate_px``.
    """
    from ..calibrate.uncertainty import INTRINSIC_NAMES

    ex = rig.extra
    noise, src = _num(ex.get("noise_sigma_px")), "noise_sigma_px of the rig file"
    if not np.isfinite(noise):
        noise, src = _num(ex.get("rms_per_coordinate_px")), "rms_per_coordinate_px of the rig file"
    if not np.isfinite(noise):
        src = "the rig file records no noise level (noise_sigma_px, rms_per_coordinate_px)"
    cex = ex.get("cameras_extra") or [{} for _ in rig.cameras]
    sheet = sheet_from_record(rig.extra.get("target_deformation"))
    refs = {}
    for c, (name, cam) in enumerate(zip(rig.names, rig.cameras)):
        names = INTRINSIC_NAMES(len(cam.dist))
        raw = cex[c].get("sigma_intrinsics") if c < len(cex) else None
        s = np.zeros(0) if raw is None or isinstance(raw, str) else np.asarray(raw, float).ravel()
        sigma = {n: float(s[i]) for i, n in enumerate(names) if i < len(s) and np.isfinite(s[i]) and s[i] > 0}
        refs[name] = Reference(camera=cam.replace(name=name), noise_sigma_px=noise, noise_source=src, sigma=sigma,
                               target_deformation=sheet)
    return refs


@dataclass(frozen=True)
class TransformChange:
    """One camera's transform to the reference: the file's against the new frames'.

    Attributes
    ----------
    name : str
    baseline_file_mm, baseline_new_mm, change_mm : float, mm
    sigma_file_mm, sigma_new_mm : float, mm
    z : float
        ``change / sqrt(sigma_file^2 + sigma_new^2)``.
    rotation_change_deg : float, degrees
        Angle of ``R_new R_file^T``.
    sigma_rotation_file_deg, sigma_rotation_new_deg : float, degrees
    rotation_sigmas : float
        ``rotation_change / sqrt(sigma_file^2 + sigma_new^2)``.
    p_baseline, p_rotation : float
    flagged : tuple of str
        What changed beyond the test's level ("" entries never).
    rt_cam_ref_new : (6,) float
    """

    name: str
    baseline_file_mm: float
    baseline_new_mm: float
    change_mm: float
    sigma_file_mm: float
    sigma_new_mm: float
    z: float
    rotation_change_deg: float
    sigma_rotation_file_deg: float
    sigma_rotation_new_deg: float
    rotation_sigmas: float
    p_baseline: float
    p_rotation: float
    flagged: tuple
    rt_cam_ref_new: np.ndarray

    def to_dict(self) -> dict:
        def f(v):
            return None if v is None or not np.isfinite(v) else float(v)

        return {"baseline_mm": {"rig_file": f(self.baseline_file_mm), "new": f(self.baseline_new_mm),
                                "change": f(self.change_mm), "sigma_rig_file": f(self.sigma_file_mm),
                                "sigma_new": f(self.sigma_new_mm), "z": f(self.z), "p_value": f(self.p_baseline)},
                "rotation_deg": {"change": f(self.rotation_change_deg), "sigma_rig_file": f(self.sigma_rotation_file_deg),
                                 "sigma_new": f(self.sigma_rotation_new_deg), "sigmas": f(self.rotation_sigmas),
                                 "p_value": f(self.p_rotation)},
                "flagged": list(self.flagged), "rt_cam_ref_new": [float(x) for x in self.rt_cam_ref_new]}


@dataclass(frozen=True)
class RigCheck:
    """Every non-reference camera's transform re-estimated and compared (falsy ``reason`` "" ok).

    Attributes
    ----------
    verdict : str
    reasons : tuple of str
    reference : str
    n_frames, n_frames_used : int
    changes : tuple of TransformChange
    reason : str
        Why the transforms could not be re-estimated ("" when they were).
    notes : tuple of str
    """

    verdict: str
    reasons: tuple = ()
    reference: str = ""
    n_frames: int = 0
    n_frames_used: int = 0
    changes: tuple = ()
    reason: str = ""
    notes: tuple = field(default_factory=tuple)

    def text(self) -> str:
        if self.reason:
            return f"rig transforms: not re-estimated ({self.reason})"
        L = [f"rig transforms to {self.reference} (intrinsics fixed, {self.n_frames_used}/{self.n_frames} frames):"]
        for c in self.changes:
            L.append(f"  {c.name}: baseline {c.baseline_file_mm:.4f} -> {c.baseline_new_mm:.4f} mm, change "
                     f"{c.change_mm:+.4f} mm = {c.z:+.2f} sigma (sigmas {c.sigma_file_mm:.4f} / {c.sigma_new_mm:.4f} mm, "
                     f"p = {c.p_baseline:.3g}); rotation change {c.rotation_change_deg:.5f} deg = "
                     f"{c.rotation_sigmas:.2f} sigma (sigmas {c.sigma_rotation_file_deg:.5f} / "
                     f"{c.sigma_rotation_new_deg:.5f} deg, p = {c.p_rotation:.3g})"
                     + (" CHANGED" if c.flagged else ""))
        return "\n".join(L + [f"  note: {n}" for n in self.notes])

    def to_dict(self) -> dict:
        return {"verdict": self.verdict, "reasons": list(self.reasons), "reason": self.reason,
                "reference": self.reference, "n_frames": self.n_frames, "n_frames_used": self.n_frames_used,
                "cameras": {c.name: c.to_dict() for c in self.changes}, "notes": list(self.notes)}


def transform_test(rig, result, params: CheckParams = CheckParams()) -> RigCheck:
    """Compare a rig file's transforms with a re-estimate (:class:`runecal.rig.MultiRigResult`)."""
    from scipy.stats import chi2, norm

    from ..camera import R_from_r
    from ..stereo import rotation_angle_deg

    ref_name = rig.names[rig.reference]
    if not result:
        return RigCheck(verdict="invalid", reasons=(f"rig transforms not re-estimated: {result.reason}",),
                        reference=ref_name, n_frames=len(result.frame_used), reason=result.reason)
    cex = rig.extra.get("cameras_extra") or [{} for _ in rig.cameras]
    others = [c for c in range(len(rig.cameras)) if c != rig.reference]
    level = params.alpha_params / (2 * max(len(others), 1))
    changes, reasons, notes = [], [], []
    for c in others:
        name = rig.names[c]
        sa_b = _num(cex[c].get("sigma_baseline_mm")) if c < len(cex) else float("nan")
        sa_r = _num(cex[c].get("sigma_rotation_deg")) if c < len(cex) else float("nan")
        if not (np.isfinite(sa_b) and np.isfinite(sa_r)):
            notes.append(f"{name}: the rig file has no sigma_baseline_mm / sigma_rotation_deg; the new estimate's "
                         "sigmas alone are used")
        ba = float(np.linalg.norm(rig.rt_cam_ref[c][3:]))
        bb, sb_b, sb_r = float(result.baseline_mm[c]), float(result.sigma_baseline_mm[c]), float(result.sigma_rotation_deg[c])
        db = bb - ba
        s_b = float(np.sqrt(np.nansum([sa_b ** 2, sb_b ** 2])))
        z = db / s_b if s_b > 0 else float("nan")
        th = rotation_angle_deg(R_from_r(result.rt_cam_ref[c][:3]), R_from_r(rig.rt_cam_ref[c][:3]))
        s_r = float(np.sqrt(np.nansum([sa_r ** 2, sb_r ** 2])))
        zr = th / s_r if s_r > 0 else float("nan")
        p_b = float(2 * norm.sf(abs(z))) if np.isfinite(z) else float("nan")
        p_r = float(chi2.sf(3 * zr ** 2, 3)) if np.isfinite(zr) else float("nan")
        flagged = []
        if np.isfinite(p_b) and p_b < level:
            flagged.append(f"{name}: baseline changed by {db:+.4f} mm ({z:+.1f} sigma)")
        if np.isfinite(p_r) and p_r < level:
            flagged.append(f"{name}: rotation changed by {th:.4f} deg ({zr:.1f} sigma)")
        reasons += flagged
        changes.append(TransformChange(name, ba, bb, db, sa_b, sb_b, z, th, sa_r, sb_r, zr, p_b, p_r, tuple(flagged),
                                       np.asarray(result.rt_cam_ref[c], float)))
    return RigCheck(verdict="degraded" if reasons else "consistent", reasons=tuple(reasons), reference=ref_name,
                    n_frames=len(result.frame_used), n_frames_used=int(result.frame_used.sum()),
                    changes=tuple(changes), notes=tuple(notes))


def check_rig_transforms(rig, observations: Mapping[str, object], paths: Mapping[str, Sequence[str]],
                         points: np.ndarray, params: CheckParams = CheckParams()) -> RigCheck:
    """Match the cameras' views into frames, re-estimate the transforms (intrinsics fixed), compare.

    Parameters
    ----------
    rig : runecal.rig.MultiRig
    observations : dict camera name -> Observations
        Each camera's views with the target (``paths[name]`` their image paths, same order).
    paths : dict camera name -> list of str
    points : (P, 3) float, mm, board frame
    """
    from ..rig import FrameObservations, MultiRigParams, calibrate_multi_rig, match_frames

    names = list(rig.names)
    for n in names:
        if len(paths[n]) != observations[n].n_views:
            raise ValueError(f"paths of {n} must name the views of its observations, in their order")
    try:
        keys, index = match_frames([list(paths[n]) for n in names], names)
    except ValueError as e:
        raise InputFileError(f"cannot match the cameras' images into frames: {e}") from None
    pi, q = [], []
    for row in index:
        pi.append(tuple(observations[n].point_index[i] if i >= 0 else np.zeros(0, int) for n, i in zip(names, row)))
        q.append(tuple(observations[n].q[i] if i >= 0 else np.zeros((0, 2)) for n, i in zip(names, row)))
    ref_name = names[rig.reference]
    if not keys:
        return RigCheck(verdict="invalid", reasons=("no frame with the target",), reference=ref_name,
                        reason="no frames")
    frames = FrameObservations(camera_names=tuple(names), sizes=tuple(c.size for c in rig.cameras),
                               point_index=tuple(pi), q=tuple(q), frame_names=tuple(keys))
    mp = MultiRigParams(fix_intrinsics=tuple(names), reject_k=params.k_sigma, min_outlier_px=params.min_outlier_px)
    res = calibrate_multi_rig(frames, points, list(rig.cameras), mp, reference=rig.reference)
    return transform_test(rig, res, params)


def parse_inputs_field(value) -> dict | None:
    """The ``inputs`` field of a rig file (a JSON string) as a dict, or None."""
    if isinstance(value, dict):
        return value
    if isinstance(value, str):
        try:
            d = json.loads(value)
        except ValueError:
            return None
        return d if isinstance(d, dict) else None
    return None
