"""Calibration outputs: camera.yaml (OpenCV FileStorage), camera.json, camera.cameramodel (mrcal),
and optionally ROS camera_info and Kalibr camchain YAML.

Every file records the runecal version, the lens model, the RMS values with their
definitions (docs/conventions.md) and the parameters that produced it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..camera import write_camera

__all__ = ["write_outputs", "output_paths", "CALIBRATION_FORMAT", "result_to_dict", "ros_camera_info", "kalibr_camchain", "EXPORT_FORMATS"]

EXPORT_FORMATS = ("ros", "kalibr")
#: ``format`` of the camera.json :func:`write_outputs` writes; an existing JSON of another
#: format at that path is not replaced without ``force`` (:func:`runecal.fileio.check_replaceable`).
CALIBRATION_FORMAT = "runecal-calibration-1"


def _params_dict(params) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(params).items()}


def result_to_dict(result, inputs: dict | None = None) -> dict[str, Any]:
    """JSON form of a :class:`CalibrationResult` (camera, errors, rejections, iterations, warnings)."""
    cam = result.camera
    d: dict[str, Any] = {
        "runecal": __version__,
        "format": CALIBRATION_FORMAT,
        "camera": cam.to_dict(),
        "lens_model": result.lens_model,
        "lensmodel_mrcal": result.lensmodel_mrcal,
        "intrinsics_mrcal": result.intrinsics,
        "rms_per_point_px": result.rms_per_point_px,
        "rms_per_coordinate_px": result.rms_per_coordinate_px,
        "rms_definition": cam.extra.get("rms_definition", ""),
        "noise_sigma_px": result.noise_sigma_px,
        "sigma": result.sigma,
        "covariance": result.covariance,
        "covariance_order": ["fx", "fy", "cx", "cy"] + list(k for k in result.sigma if k not in ("fx", "fy", "cx", "cy")),
        "n_views_used": int(np.isfinite(result.rt_cam_board[:, 0]).sum()),
        "n_points_used": result.n_inliers,
        "views": [{"name": n, "rt_cam_board": (None if not np.all(np.isfinite(rt)) else rt.tolist()),
                   "n_dots": int(len(q)), "n_inliers": int(m.sum()),
                   "rms_per_point_px": (float(np.sqrt(np.mean(np.sum(r[m] ** 2, axis=1)))) if m.any() else None)}
                  for n, rt, q, m, r in zip(result.observations.names, result.rt_cam_board, result.observations.q,
                                            result.inlier, result.residuals)],
        "rejected_views": [dataclasses.asdict(r) for r in result.rejected_views],
        "rejected_points": [dataclasses.asdict(r) for r in result.rejected_points],
        "iterations": [{"iteration": h.iteration, "K": h.camera.K, "dist": h.camera.dist,
                        "rms_per_coordinate_px": h.rms_per_coordinate_px, "rms_per_point_px": h.rms_per_point_px,
                        "n_inliers": h.n_inliers, "n_rejected_points": h.n_rejected_points,
                        "n_rejected_views": h.n_rejected_views,
                        "change_px": (None if not np.isfinite(h.change_px) else h.change_px)} for h in result.history],
        "converged": result.converged,
        "warnings": list(result.warnings),
        "initialisation": {"method": result.zhang.method, "K": result.zhang.K},
        "params": _params_dict(result.params),
        "target_deformation": (None if getattr(result, "deformation", None) is None
                               else dict(result.deformation.summary(), notes=list(result.deformation_notes))),
    }
    if inputs:
        d["inputs"] = inputs
    return d


def ros_camera_info(camera, name: str = "camera") -> tuple[str | None, str]:
    """ROS ``camera_info`` YAML (camera_calibration_parsers format) or (None, reason).

    ``plumb_bob`` holds k1 k2 p1 p2 k3; ``rational_polynomial`` holds 8; thin-prism (12) terms
    have no ROS model.
    """
    D = len(camera.dist)
    if D not in (4, 5, 8):
        return None, f"ROS camera_info has no distortion model for {D} coefficients (use opencv5 or opencv8)"
    model = "plumb_bob" if D <= 5 else "rational_polynomial"
    dist = np.r_[camera.dist, np.zeros(5 - D)] if D < 5 else camera.dist
    K = camera.K
    P = np.c_[K, np.zeros(3)]

    def mat(rows, cols, data):
        return f"  rows: {rows}\n  cols: {cols}\n  data: [{', '.join(repr(float(x)) for x in np.ravel(data))}]\n"

    text = (f"# written by runecal {__version__}\n"
            f"image_width: {camera.size[0]}\nimage_height: {camera.size[1]}\ncamera_name: {name}\n"
            f"camera_matrix:\n{mat(3, 3, K)}distortion_model: {model}\n"
            f"distortion_coefficients:\n{mat(1, len(dist), dist)}"
            f"rectification_matrix:\n{mat(3, 3, np.eye(3))}projection_matrix:\n{mat(3, 4, P)}")
    return text, ""


def kalibr_camchain(camera) -> tuple[str | None, str]:
    """Kalibr camchain YAML (``pinhole-radtan``) or (None, reason).

    Kalibr's ``radtan`` holds k1 k2 p1 p2 only; a non-zero k3 is dropped and the file says how
    far (pixels, worst over the image) that moves the projection.
    """
    from .uncertainty import projection_error_vs_truth

    D = len(camera.dist)
    if D > 5 and np.any(camera.dist[5:]):
        return None, f"Kalibr radtan cannot hold {D} coefficients (use opencv5)"
    d4 = np.r_[camera.dist, np.zeros(4)][:4]
    note = ""
    if D == 5 and camera.dist[4] != 0:
        _, _, diff = projection_error_vs_truth(camera.replace(dist=d4), camera, fit_rotation=False)
        note = (f"# k3 = {camera.dist[4]:.6g} dropped (radtan has 4 coefficients): projection moves by up to "
                f"{np.max(np.linalg.norm(diff, axis=1)):.3f} px\n")
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    text = (f"# written by runecal {__version__}\n{note}cam0:\n  camera_model: pinhole\n"
            f"  intrinsics: [{fx!r}, {fy!r}, {cx!r}, {cy!r}]\n  distortion_model: radtan\n"
            f"  distortion_coeffs: [{', '.join(repr(float(x)) for x in d4)}]\n"
            f"  resolution: [{camera.size[0]}, {camera.size[1]}]\n  rostopic: /cam0/image_raw\n")
    return text, note


def output_paths(yaml_path: str | Path, exports: tuple[str, ...] = ()) -> list[Path]:
    """Every file :func:`write_outputs` may write for ``yaml_path`` (for the input/output guard)."""
    yaml_path = Path(yaml_path)
    stem = yaml_path.with_suffix("")
    out = [yaml_path, stem.with_suffix(".json"), stem.with_suffix(".cameramodel")]
    if "ros" in exports:
        out.append(Path(f"{stem}_ros.yaml"))
    if "kalibr" in exports:
        out.append(Path(f"{stem}_kalibr_camchain.yaml"))
    return out



def write_outputs(result, yaml_path: str | Path, exports: tuple[str, ...] = (), inputs: dict | None = None,
                  output_set=None) -> dict:
    """Write camera.yaml and, alongside, camera.json, camera.cameramodel and any exports.

    The files are one :class:`runecal.fileio.OutputSet`: all are written to temporaries and
    then renamed together, so that a failure leaves the previous set as it was.

    Parameters
    ----------
    result : CalibrationResult
    yaml_path : path
        The OpenCV FileStorage camera file (``.yaml``); the others share its stem.
    exports : tuple of {"ros", "kalibr"}
    inputs : dict, optional
        Provenance recorded in camera.json (command line, image paths, target).
    output_set : OutputSet, optional
        Add the files to this set and leave the commit to the caller (who adds more, e.g. the
        report); by default a set of these files is committed here.

    Returns
    -------
    dict
        ``{"written": [paths], "skipped": {format: reason}}``.
    """
    from ..fileio import OutputSet, json_text

    for e in exports:
        if e not in EXPORT_FORMATS:
            raise ValueError(f"unknown export format {e!r} (have: {', '.join(EXPORT_FORMATS)})")
    if output_set is None:
        with OutputSet() as oset:
            out = write_outputs(result, yaml_path, exports, inputs, output_set=oset)
            oset.commit()
        return out
    oset = output_set
    yaml_path = Path(yaml_path)
    stem = yaml_path.with_suffix("")
    written, skipped = [], {}
    extra = dict(result.camera.extra)
    extra["runecal_params"] = repr(_params_dict(result.params))
    written.append(str(oset.add(yaml_path, lambda tmp: write_camera(tmp, result.camera, extra=extra))))
    written.append(str(oset.add(stem.with_suffix(".json"), json_text(result_to_dict(result, inputs)))))
    model = result.mrcal_model
    note = (f"runecal {__version__}: {result.lens_model}, RMS per coordinate "
            f"{result.rms_per_coordinate_px:.4f} px (mrcal's definition)")
    written.append(str(oset.add(stem.with_suffix(".cameramodel"), lambda tmp: model.write(str(tmp), note=note))))
    if "ros" in exports:
        text, why = ros_camera_info(result.camera, name=result.camera.name or "camera")
        if text is None:
            skipped["ros"] = why
        else:
            written.append(str(oset.add(Path(f"{stem}_ros.yaml"), text)))
    if "kalibr" in exports:
        text, why = kalibr_camchain(result.camera)
        if text is None:
            skipped["kalibr"] = why
        else:
            written.append(str(oset.add(Path(f"{stem}_kalibr_camchain.yaml"), text)))
    return {"written": written, "skipped": skipped}
