"""What an N-camera rig calibration writes and prints: the ``rig.yaml`` fields and the summary.

The workflow that produces a :class:`~runecal.rig.solve.MultiRigResult` from images is
:mod:`runecal.workflows.rig`.
"""

from __future__ import annotations

from typing import Any, Mapping

from .observations import FrameObservations

__all__ = ["rig_file_fields", "summary_text"]


def rig_file_fields(res) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """Top-level, per-camera and per-pair fields ``rig.yaml`` records for a :class:`MultiRigResult`."""
    top = {
        "rms_per_point_px": res.rms_per_point_px,
        "rms_per_coordinate_px": res.rms_per_coordinate_px,
        "rms_definition": "per point: sqrt(mean |q - q_hat|^2) over inlier dots of every camera (OpenCV's); "
                          "per coordinate: that / sqrt(2) (mrcal's)",
        "noise_sigma_px": res.sigma_px,
        "n_frames": int(len(res.frame_used)),
        "n_frames_used": int(res.frame_used.sum()),
        "n_dots_rejected": int(res.rejected_dots),
        "sigma_intrinsics_order": "fx fy cx cy then the distortion coefficients (OpenCV order); 0 when fixed",
        "sigma_rotation_definition": "RMS of the rotation-error angle (deg), sqrt(trace) of its axis-angle covariance",
    }
    per_cam = []
    for c in range(len(res.cameras)):
        per_cam.append({
            "rms_per_point_px": float(res.camera_rms_per_point_px[c]),
            "baseline_mm": float(res.baseline_mm[c]), "sigma_baseline_mm": float(res.sigma_baseline_mm[c]),
            "sigma_T_mm": res.sigma_translation_mm[c].reshape(3, 1),
            "sigma_rotation_deg": float(res.sigma_rotation_deg[c]),
            "sigma_rotation_axes_deg": res.sigma_rotation_axes_deg[c].reshape(3, 1),
            "sigma_intrinsics": res.sigma_intrinsics[c].reshape(-1, 1),
            "intrinsics_fixed": int(res.camera_names[c] in res.params.fix_intrinsics),
            "n_frames_seen": int(sum(len(res.inlier[f][c]) > 0 for f in range(len(res.frame_used)))),
        })
    pairs = []
    for p in res.pairs:
        pairs.append({"a": p.names[0], "b": p.names[1], "rt_b_a": p.rt_b_a.reshape(6, 1),
                      "baseline_mm": p.baseline_mm, "sigma_baseline_mm": p.sigma_baseline_mm,
                      "sigma_T_mm": p.sigma_translation_mm.reshape(3, 1), "sigma_rotation_deg": p.sigma_rotation_deg,
                      "shared_frames": p.shared_frames})
    return top, per_cam, pairs


def summary_text(res, obs: FrameObservations, mono_rms: Mapping[str, float] | None = None) -> str:
    """Human-readable summary printed by the CLI."""
    lines = [res.summary(), "", "camera        fx          fy          cx          cy       RMS px/point  frames"]
    counts = obs.counts()
    for c, (name, cam) in enumerate(zip(res.camera_names, res.cameras)):
        s = res.sigma_intrinsics[c]
        lines.append(f"{name[:10]:10s} {cam.fx:9.3f}+-{s[0]:<6.3f} {cam.fy:9.3f}+-{s[1]:<6.3f} "
                     f"{cam.cx:8.3f}+-{s[2]:<6.3f} {cam.cy:8.3f}+-{s[3]:<6.3f} {res.camera_rms_per_point_px[c]:8.4f}"
                     f"  {int((counts[:, c] > 0).sum()):4d}")
    lines += ["", "pair (a -> b)          baseline mm          rotation sigma deg  shared frames"]
    for p in res.pairs:
        lines.append(f"{p.names[0][:10]:>10s} -> {p.names[1][:10]:10s} {p.baseline_mm:10.4f} +- {p.sigma_baseline_mm:<8.4f}"
                     f" {p.sigma_rotation_deg:10.5f}  {p.shared_frames:8d}" + ("  (bridged)" if p.shared_frames == 0 else ""))
    return "\n".join(lines) + "\n"
