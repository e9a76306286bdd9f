"""Checking a stereo rig: each camera as a mono check, then the rig transform.

The rig transform ``rt_right_left`` is re-estimated from the new image pairs with both cameras'
intrinsics fixed at the rig file's (:func:`runecal.stereo.calibrate_rig`), and compared with the
file's:

- baseline ``b = |t|``: change ``db`` in mm and in sigmas of both estimates,
  ``z_b = db / sqrt(sigma_b,A^2 + sigma_b,B^2)`` (normal);
- rotation: the angle ``theta`` of ``R_B R_A^T`` in degrees. Each estimate's
  ``sigma_rotation_deg`` is the RMS of its rotation-error angle (the square root of the trace
  of the axis-angle covariance), so for roughly isotropic errors
  ``3 theta^2 / (sigma_rot,A^2 + sigma_rot,B^2)`` is chi-square with 3 degrees of freedom.

Both are tested at ``alpha_params / 2`` each. With the intrinsics fixed the new estimate's
sigmas leave out the intrinsics' own uncertainty, so they are optimistic when the rig file's
cameras were calibrated from few views.

This module is small on purpose: it uses only the public two-camera API of
:mod:`runecal.stereo` (``read_rig``, ``RigObservations``, ``pair_paths``, ``calibrate_rig``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputFileError
from .core import CheckParams, Reference

__all__ = ["RigCheck", "references_from_rig", "rig_transform_test", "check_rig_transform"]


def _num(v) -> float:
    try:
        f = float(np.asarray(v, float).ravel()[0])
    except (TypeError, ValueError, IndexError):
        return float("nan")
    return f if np.isfinite(f) else float("nan")


def references_from_rig(path: str | Path):
    """The rig file's two cameras as :class:`Reference` objects.

    Sigmas come from ``sigma_intrinsics_1``/``_2`` (zeros, meaning "fixed in the rig solve", are
    treated as unknown), the noise from ``noise_sigma_px``, else ``rms_per_coordinate_px``.

    Returns
    -------
    rig : runecal.stereo.Rig
    refs : dict {"left": Reference, "right": Reference}
    """
    from ..calibrate.uncertainty import INTRINSIC_NAMES
    from ..stereo import read_rig

    rig, _ = read_rig(path)
    ex = rig.extra
    noise, src = _num(ex.get("noise_sigma_px")), "noise_sigma_px of the rig file"
    if not np.isfinite(noise):
        noise, src = _num(ex.get("rms_per_coordinate_px")), "rms_per_coordinate_px of the rig file"
    if not np.isfinite(noise):
        src = "the rig file records no noise level (noise_sigma_px, rms_per_coordinate_px)"
    refs = {}
    for side, cam, key in (("left", rig.camera_left, "sigma_intrinsics_1"), ("right", rig.camera_right,
                                                                             "sigma_intrinsics_2")):
        names = INTRINSIC_NAMES(len(cam.dist))
        s = np.asarray(ex.get(key, []), float).ravel() if not isinstance(ex.get(key), str) else np.zeros(0)
        sigma = {n: float(s[i]) for i, n in enumerate(names) if i < len(s) and np.isfinite(s[i]) and s[i] > 0}
        refs[side] = Reference(camera=cam.replace(name=side), noise_sigma_px=noise, noise_source=src, sigma=sigma)
    return rig, refs


@dataclass(frozen=True)
class RigCheck:
    """The rig transform re-estimated from the new pairs, against the rig file's.

    Attributes
    ----------
    verdict : str
    reasons : tuple of str
    n_pairs, n_pairs_used : int
    baseline_a_mm, baseline_b_mm, d_baseline_mm : float, mm
    sigma_baseline_a_mm, sigma_baseline_b_mm : float, mm
    z_baseline : float
        ``d_baseline / sqrt(sigma_a^2 + sigma_b^2)``.
    rotation_change_deg : float, degrees
        Angle of ``R_B R_A^T``.
    sigma_rotation_a_deg, sigma_rotation_b_deg : float, degrees
    rotation_sigmas : float
        ``rotation_change / sqrt(sigma_a^2 + sigma_b^2)``.
    p_baseline, p_rotation : float
    rt_right_left_b : (6,) float or None
    reason : str
        Why the transform could not be re-estimated ("" when it was).
    """

    verdict: str
    reasons: tuple = ()
    n_pairs: int = 0
    n_pairs_used: int = 0
    baseline_a_mm: float = float("nan")
    baseline_b_mm: float = float("nan")
    d_baseline_mm: float = float("nan")
    sigma_baseline_a_mm: float = float("nan")
    sigma_baseline_b_mm: float = float("nan")
    z_baseline: float = float("nan")
    rotation_change_deg: float = float("nan")
    sigma_rotation_a_deg: float = float("nan")
    sigma_rotation_b_deg: float = float("nan")
    rotation_sigmas: float = float("nan")
    p_baseline: float = float("nan")
    p_rotation: float = float("nan")
    rt_right_left_b: np.ndarray | None = None
    reason: str = ""
    notes: tuple = field(default_factory=tuple)

    def text(self) -> str:
        if self.reason:
            return f"rig transform: not re-estimated ({self.reason})"
        return (f"rig transform (intrinsics fixed, {self.n_pairs_used}/{self.n_pairs} pairs): baseline "
                f"{self.baseline_a_mm:.4f} -> {self.baseline_b_mm:.4f} mm, change {self.d_baseline_mm:+.4f} mm = "
                f"{self.z_baseline:+.2f} sigma (sigmas {self.sigma_baseline_a_mm:.4f} / {self.sigma_baseline_b_mm:.4f} mm,"
                f" p = {self.p_baseline:.3g}); rotation change {self.rotation_change_deg:.5f} deg = "
                f"{self.rotation_sigmas:.2f} sigma (sigmas {self.sigma_rotation_a_deg:.5f} / "
                f"{self.sigma_rotation_b_deg:.5f} deg, p = {self.p_rotation:.3g}); verdict {self.verdict}")

    def to_dict(self) -> dict:
        def f(v):
            return None if v is None or not np.isfinite(v) else float(v)

        return {"verdict": self.verdict, "reasons": list(self.reasons), "reason": self.reason,
                "n_pairs": self.n_pairs, "n_pairs_used": self.n_pairs_used,
                "baseline_mm": {"rig_file": f(self.baseline_a_mm), "new": f(self.baseline_b_mm),
                                "change": f(self.d_baseline_mm), "sigma_rig_file": f(self.sigma_baseline_a_mm),
                                "sigma_new": f(self.sigma_baseline_b_mm), "z": f(self.z_baseline),
                                "p_value": f(self.p_baseline)},
                "rotation_deg": {"change": f(self.rotation_change_deg), "sigma_rig_file": f(self.sigma_rotation_a_deg),
                                 "sigma_new": f(self.sigma_rotation_b_deg), "sigmas": f(self.rotation_sigmas),
                                 "p_value": f(self.p_rotation)},
                "rt_right_left_new": None if self.rt_right_left_b is None else [float(x) for x in self.rt_right_left_b],
                "notes": list(self.notes)}


def rig_transform_test(rig_a, result_b, params: CheckParams = CheckParams()) -> RigCheck:
    """Compare a rig file's transform with a re-estimate (:class:`runecal.stereo.RigResult`)."""
    from scipy.stats import chi2, norm

    from ..camera import R_from_r
    from ..stereo import rotation_angle_deg

    n_pairs = len(result_b.pair_used)
    if not result_b:
        return RigCheck(verdict="invalid", reasons=(f"rig transform not re-estimated: {result_b.reason}",),
                        n_pairs=n_pairs, reason=result_b.reason)
    ex = rig_a.extra
    sa_b, sa_r = _num(ex.get("sigma_baseline_mm")), _num(ex.get("sigma_rotation_deg"))
    sb_b, sb_r = float(result_b.sigma_baseline_mm), float(result_b.sigma_rotation_deg)
    ba, bb = rig_a.baseline_mm, float(result_b.baseline_mm)
    db = bb - ba
    s_b = float(np.sqrt(np.nansum([sa_b ** 2, sb_b ** 2])))
    z_b = db / s_b if s_b > 0 else float("nan")
    th = rotation_angle_deg(R_from_r(result_b.rt_right_left[:3]), rig_a.R)
    s_r = float(np.sqrt(np.nansum([sa_r ** 2, sb_r ** 2])))
    zr = th / s_r if s_r > 0 else float("nan")
    p_b = float(2 * norm.sf(abs(z_b))) if np.isfinite(z_b) else float("nan")
    p_r = float(chi2.sf(3 * zr ** 2, 3)) if np.isfinite(zr) else float("nan")
    level = params.alpha_params / 2
    reasons = []
    if np.isfinite(p_b) and p_b < level:
        reasons.append(f"baseline changed by {db:+.4f} mm ({z_b:+.1f} sigma)")
    if np.isfinite(p_r) and p_r < level:
        reasons.append(f"rotation changed by {th:.4f} deg ({zr:.1f} sigma)")
    notes = []
    if not np.isfinite(sa_b) or not np.isfinite(sa_r):
        notes.append("the rig file has no sigma_baseline_mm / sigma_rotation_deg: the new estimate's sigmas alone")
    return RigCheck(verdict="degraded" if reasons else "consistent", reasons=tuple(reasons), n_pairs=n_pairs,
                    n_pairs_used=int(result_b.pair_used.sum()), baseline_a_mm=ba, baseline_b_mm=bb, d_baseline_mm=db,
                    sigma_baseline_a_mm=sa_b, sigma_baseline_b_mm=sb_b, z_baseline=z_b, rotation_change_deg=th,
                    sigma_rotation_a_deg=sa_r, sigma_rotation_b_deg=sb_r, rotation_sigmas=zr, p_baseline=p_b,
                    p_rotation=p_r, rt_right_left_b=np.asarray(result_b.rt_right_left, float), notes=tuple(notes))


def check_rig_transform(rig_a, obs_left, paths_left: Sequence[str], obs_right, paths_right: Sequence[str],
                        points: np.ndarray, params: CheckParams = CheckParams(), pair_by: str = "auto") -> RigCheck:
    """Pair the two cameras' views, re-estimate the rig transform (intrinsics fixed), compare.

    Parameters
    ----------
    rig_a : runecal.stereo.Rig
        The rig file.
    obs_left, obs_right : Observations
        Each camera's views with the target (``paths_*`` their image paths, same order).
    points : (P, 3) float, mm, board frame
    pair_by : {"auto", "name", "order"}
        As ``runecal stereo --pair-by``.
    """
    from ..stereo import RigObservations, RigParams, calibrate_rig, pair_paths

    if len(paths_left) != obs_left.n_views or len(paths_right) != obs_right.n_views:
        raise ValueError("paths must name the views of the observations, in their order")
    try:
        pairs, _ = pair_paths(list(paths_left), list(paths_right), pair_by)
    except ValueError as e:
        raise InputFileError(f"cannot pair the left and right images: {e}") from None
    if not pairs:
        return RigCheck(verdict="invalid", reasons=("no left/right pair with the target in both images",),
                        reason="no pairs")
    il = {p: i for i, p in enumerate(paths_left)}
    ir = {p: i for i, p in enumerate(paths_right)}
    sel_l, sel_r = obs_left.select([np.ones(len(a), bool) for a in obs_left.q], views=[il[a] for a, _ in pairs]), \
        obs_right.select([np.ones(len(a), bool) for a in obs_right.q], views=[ir[b] for _, b in pairs])
    robs = RigObservations.from_mono(sel_l, sel_r, names=[f"{Path(a).name}|{Path(b).name}" for a, b in pairs])
    rp = RigParams(fix_intrinsics_left=True, fix_intrinsics_right=True, reject_k=params.k_sigma,
                   min_outlier_px=params.min_outlier_px)
    res = calibrate_rig(robs, points, rig_a.camera_left, rig_a.camera_right, rp)
    return rig_transform_test(rig_a, res, params)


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
