"""What a stereo rig calibration writes and prints: the ``rig.yaml`` evidence fields and the summary.

The workflow that produces a :class:`~runecal.stereo.solve.RigResult` from images is
:mod:`runecal.workflows.stereo`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .observations import RigObservations

__all__ = ["rig_file_fields", "summary_text"]


def rig_file_fields(res) -> dict[str, Any]:
    """The RMS, sigma and evidence fields ``rig.yaml`` records for a :class:`RigResult`."""
    return {
        "rms_per_point_px": res.rms_per_point_px,
        "rms_per_coordinate_px": res.rms_per_coordinate_px,
        "rms_definition": "per point: sqrt(mean |q - q_hat|^2) over inlier dots of both cameras (OpenCV's); "
                          "per coordinate: that / sqrt(2) (mrcal's)",
        "rms_per_point_px_1": res.rms_per_point_left_px,
        "rms_per_point_px_2": res.rms_per_point_right_px,
        "epipolar_rms_px": res.epipolar_rms_px,
        "epipolar_definition": "RMS over inlier dots seen by both cameras of the distance to the epipolar line "
                               "of the match, in both images, distortion removed",
        "noise_sigma_px": res.sigma_px,
        "sigma_baseline_mm": res.sigma_baseline_mm,
        "sigma_T_mm": res.sigma_translation_mm.reshape(3, 1),
        "sigma_rotation_deg": res.sigma_rotation_deg,
        "sigma_rotation_axes_deg": res.sigma_rotation_axes_deg.reshape(3, 1),
        "sigma_intrinsics_1": res.sigma_intrinsics_left.reshape(-1, 1),
        "sigma_intrinsics_2": res.sigma_intrinsics_right.reshape(-1, 1),
        "sigma_intrinsics_order": "fx fy cx cy then the distortion coefficients (OpenCV order); 0 when fixed",
        "n_pairs": int(len(res.pair_used)),
        "n_pairs_used": int(res.pair_used.sum()),
        "n_dots_rejected": int(res.rejected_dots),
    }


def summary_text(res, obs: RigObservations) -> str:
    """Human-readable summary printed by the CLI."""
    cl, cr = res.camera_left, res.camera_right
    sl, sr = res.sigma_intrinsics_left, res.sigma_intrinsics_right
    lines = [res.summary()]
    for side, cam, s in (("left ", cl, sl), ("right", cr, sr)):
        lines.append(f"{side}: fx {cam.fx:.3f} +- {s[0]:.3f}  fy {cam.fy:.3f} +- {s[1]:.3f}  "
                     f"cx {cam.cx:.3f} +- {s[2]:.3f}  cy {cam.cy:.3f} +- {s[3]:.3f}  dist "
                     + " ".join(f"{d:.5f}" for d in cam.dist))
    t = res.rt_right_left
    lines.append("R (left -> right), Rodrigues deg: " + " ".join(f"{np.degrees(v):.5f}" for v in t[:3])
                 + "  +- " + " ".join(f"{v:.5f}" for v in res.sigma_rotation_axes_deg))
    lines.append("T (left -> right), mm: " + " ".join(f"{v:.4f}" for v in t[3:])
                 + "  +- " + " ".join(f"{v:.4f}" for v in res.sigma_translation_mm))
    lines.append("pair                                   used  dots L/R  RMS L/R px/point  epipolar px")
    for v in range(obs.n_pairs):
        c = obs.counts()[v]
        rl, rr = res.pair_rms_per_point_px[v]
        lines.append(f"{obs.names[v][:38]:38s} {'yes' if res.pair_used[v] else 'no ':4s} {c[0]:4d}/{c[1]:<4d} "
                     f"{rl:7.3f}/{rr:<7.3f} {res.pair_epipolar_rms_px[v]:8.3f}")
    return "\n".join(lines) + "\n"
