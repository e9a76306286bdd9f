"""Calibration outputs: camera.yaml (OpenCV FileStorage), camera.json, camera.cameramodel (mrcal),
and optionally ROS camera_info and Kalibr camchain YAML.

Every file records the runecal version, the lens model, the RMS values with their
definitions (docs/conventions.md) and the parameters that produced it.

An export holds the calibration exactly or is refused (:func:`export_refusal`, with the
``--model`` to calibrate with): Kalibr's ``pinhole-radtan`` is an ``opencv4`` lens; ROS's
``plumb_bob``/``rational_polynomial`` hold ``opencv4``/``opencv5``/``opencv8``. A ``splined``
calibration's camera.yaml and ROS file are its opencv8 fit, and say how far that is from the
spline (:func:`splined_approximation_px`); the spline itself is the ``.cameramodel``.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..camera import write_camera

__all__ = ["write_outputs", "output_paths", "CALIBRATION_FORMAT", "result_to_dict", "ros_camera_info",
           "kalibr_camchain", "EXPORT_FORMATS", "EXPORT_MODELS", "export_refusal", "model_export_refusal",
           "ros_camera_name", "default_ros_camera_name", "splined_approximation_px", "splined_note"]

EXPORT_FORMATS = ("ros", "kalibr")
#: ``format`` of the camera.json :func:`write_outputs` writes; an existing JSON of another
#: format at that path is not replaced without ``force`` (:func:`runecal.fileio.check_replaceable`).
CALIBRATION_FORMAT = "runecal-calibration-1"


def _params_dict(params) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(params).items()}


def result_to_dict(result, inputs: dict | None = None, timings: dict | None = None) -> dict[str, Any]:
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
        "convergence": result.convergence,
        "warnings": list(result.warnings),
        "initialisation": {"method": result.zhang.method, "K": result.zhang.K},
        "params": _params_dict(result.params),
        "target_deformation": (None if getattr(result, "deformation", None) is None
                               else dict(result.deformation.summary(), notes=list(result.deformation_notes))),
    }
    if inputs:
        d["inputs"] = inputs
    if timings:
        d["timings"] = timings
    return d


#: Lens models (``--model``) each export holds exactly; anything else is refused
#: (:func:`export_refusal`). Kalibr's ``pinhole-radtan`` is k1 k2 p1 p2; ROS's ``plumb_bob`` is
#: k1 k2 p1 p2 k3 (opencv4 is plumb_bob with k3 = 0) and ``rational_polynomial`` k1..k6. A
#: ``splined`` calibration's OpenCV-form camera is its opencv8 approximation: ROS gets that,
#: with the distance to the spline said (:func:`splined_approximation_px`).
EXPORT_MODELS = {"kalibr": ("opencv4",), "ros": ("opencv4", "opencv5", "opencv8", "splined")}

#: What to calibrate with for each export (named in the refusal).
_EXPORT_ADVICE = {"kalibr": "--model opencv4", "ros": "--model opencv8 (or opencv5)"}

_ROS_NAME_RE = re.compile(r"^[A-Za-z0-9_]+$")


def model_export_refusal(model: str, fmt: str) -> str:
    """Why ``fmt`` cannot hold a calibration with lens model ``model`` ('' if it can).

    Used before a calibration runs, so that a run that would end in a refused export is
    refused up front.

    Raises
    ------
    ValueError
        Unknown export format.
    """
    if fmt not in EXPORT_MODELS:
        raise ValueError(f"unknown export format {fmt!r} (have: {', '.join(EXPORT_FORMATS)})")
    if model in EXPORT_MODELS[fmt]:
        return ""
    what = {"kalibr": "Kalibr's pinhole-radtan holds k1 k2 p1 p2 only",
            "ros": "ROS camera_info holds plumb_bob (k1 k2 p1 p2 k3) or rational_polynomial (k1..k6)"}[fmt]
    return f"--export {fmt}: {what}, not a {model} lens; calibrate with {_EXPORT_ADVICE[fmt]}"


def export_refusal(camera, fmt: str) -> str:
    """Why ``fmt`` cannot represent ``camera`` exactly ('' if it can).

    Kalibr (``pinhole-radtan``): k1 k2 p1 p2 and every further coefficient exactly zero. ROS:
    every coefficient past k3 zero (``plumb_bob``) or every coefficient past k6 zero
    (``rational_polynomial``). A refusal names the ``--model`` to calibrate with.
    """
    if fmt not in EXPORT_MODELS:
        raise ValueError(f"unknown export format {fmt!r} (have: {', '.join(EXPORT_FORMATS)})")
    d = np.asarray(camera.dist, float)
    if fmt == "kalibr":
        if len(d) > 4 and np.any(d[4:]):
            names = ["k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"][:len(d) - 4]
            terms = ", ".join(f"{n} = {v:.4g}" for n, v in zip(names, d[4:]) if v)
            return (f"--export kalibr: Kalibr's pinhole-radtan holds k1 k2 p1 p2 only and this {camera.lens_model} "
                    f"camera has {terms}; dropping them would move the projection by up to "
                    f"{_dropped_shift_px(camera, d[:4]):.2f} px: calibrate with {_EXPORT_ADVICE['kalibr']}")
        return ""
    if len(d) > 8 and np.any(d[8:]):
        return (f"--export ros: ROS camera_info has no thin-prism terms (s1..s4 of {camera.lens_model}); "
                f"calibrate with {_EXPORT_ADVICE['ros']}")
    return ""


def _dropped_shift_px(camera, d_kept: np.ndarray) -> float:
    """Largest projection move (pixels, over a 40x30 grid of the image) when only ``d_kept`` is kept."""
    from .uncertainty import projection_error_vs_truth

    _, _, diff = projection_error_vs_truth(camera.replace(dist=np.asarray(d_kept, float)), camera,
                                           fit_rotation=False)
    return float(np.max(np.linalg.norm(diff, axis=1))) if len(diff) else float("nan")


def ros_camera_name(name: str) -> str:
    """``name`` checked against camera_info_manager's rule: letters, digits and ``_`` only.

    Raises
    ------
    ValueError
        Empty, or holding any other character (ROS's camera_info_manager refuses such a
        ``camera_name`` when it loads the file).
    """
    if not isinstance(name, str) or not _ROS_NAME_RE.match(name):
        raise ValueError(f"ROS camera_name must be letters, digits and '_' only (camera_info_manager's rule), "
                         f"got {name!r}")
    return name


def default_ros_camera_name(stem: str) -> str:
    """A legal ROS ``camera_name`` from a file stem: every other character becomes ``_``."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", str(stem)).strip("_")
    return s or "camera"


def ros_camera_info(camera, name: str = "camera", comment: str = "") -> tuple[str | None, str]:
    """ROS ``camera_info`` YAML (camera_calibration_parsers format) or (None, reason).

    ``plumb_bob`` holds k1 k2 p1 p2 k3 (an opencv4 camera is written with k3 = 0, exactly);
    ``rational_polynomial`` holds k1..k6 (an opencv12 camera whose s1..s4 are all zero is
    written as its 8 coefficients). Thin-prism terms have no ROS model: refused with the
    reason. The projection matrix is ``[K | 0]`` (no rectification of a mono camera).

    Parameters
    ----------
    camera : Camera
    name : str
        ``camera_name`` (letters, digits, ``_``: :func:`ros_camera_name`).
    comment : str
        Extra comment lines (without ``#``) written at the top.

    Raises
    ------
    ValueError
        An illegal ``name``.
    """
    name = ros_camera_name(name)
    why = export_refusal(camera, "ros")
    if why:
        return None, why
    d = np.asarray(camera.dist, float)
    if len(d) <= 5:
        model, dist = "plumb_bob", np.r_[d, np.zeros(5 - len(d))]
    else:
        model, dist = "rational_polynomial", d[:8]
    K = camera.K
    P = np.c_[K, np.zeros(3)]

    def mat(rows, cols, data):
        return f"  rows: {rows}\n  cols: {cols}\n  data: [{', '.join(repr(float(x)) for x in np.ravel(data))}]\n"

    head = "".join(f"# {line}\n" for line in comment.splitlines() if line.strip())
    text = (f"# written by runecal {__version__}\n{head}"
            f"image_width: {camera.size[0]}\nimage_height: {camera.size[1]}\ncamera_name: {name}\n"
            f"camera_matrix:\n{mat(3, 3, K)}distortion_model: {model}\n"
            f"distortion_coefficients:\n{mat(1, len(dist), dist)}"
            f"rectification_matrix:\n{mat(3, 3, np.eye(3))}projection_matrix:\n{mat(3, 4, P)}")
    return text, ""


def kalibr_camchain(camera, rostopic: str = "/cam0/image_raw") -> tuple[str | None, str]:
    """Kalibr camchain YAML (``pinhole-radtan``, one camera ``cam0``) or (None, reason).

    Kalibr's ``radtan`` holds k1 k2 p1 p2: only a camera whose further coefficients are all
    exactly zero (an ``opencv4`` calibration) is written; any other is refused with the reason
    and the projection error dropping the terms would cause (:func:`export_refusal`).
    ``cam_overlaps`` is empty (one camera).
    """
    why = export_refusal(camera, "kalibr")
    if why:
        return None, why
    d4 = np.r_[np.asarray(camera.dist, float), np.zeros(4)][:4]
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    text = (f"# written by runecal {__version__}\ncam0:\n  cam_overlaps: []\n  camera_model: pinhole\n"
            f"  intrinsics: [{fx!r}, {fy!r}, {cx!r}, {cy!r}]\n  distortion_model: radtan\n"
            f"  distortion_coeffs: [{', '.join(repr(float(x)) for x in d4)}]\n"
            f"  resolution: [{camera.size[0]}, {camera.size[1]}]\n  rostopic: {rostopic}\n")
    return text, ""


def splined_approximation_px(result) -> tuple[float, float]:
    """How far a splined calibration's OpenCV-form camera (its opencv8 fit) is from the spline.

    Pixels of the image grid (40 x 30) are unprojected with the opencv8 camera and projected
    with the splined model, after the best-fitting rotation between the two (as
    ``mrcal.projection_diff``: a rotation of the camera frame is not a lens difference).

    Returns
    -------
    rms_px, max_px : float, pixels
        RMS and largest distance over the grid. (0, 0) for a calibration that is not splined.
    """
    if result.lens_model != "splined" or result.mrcal_model is None:
        return 0.0, 0.0
    from .uncertainty import projection_error_vs_truth

    rms, _, diff = projection_error_vs_truth(result.mrcal_model, result.camera)
    return float(rms), float(np.max(np.linalg.norm(diff, axis=1)))


def splined_note(result) -> str:
    """One line saying that a splined run's table and OpenCV/ROS files are its opencv8 fit ('' otherwise)."""
    if result.lens_model != "splined":
        return ""
    rms, mx = splined_approximation_px(result)
    return (f"splined model: the printed parameter table, camera.yaml and any ROS export are its opencv8 "
            f"approximation, {rms:.3f} px RMS ({mx:.3f} px at worst) from the spline over the image; the spline "
            f"itself is in the .cameramodel file (mrcal)")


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
                  output_set=None, camera_name: str | None = None, timings: dict | None = None) -> dict:
    """Write camera.yaml and, alongside, camera.json, camera.cameramodel and any exports.

    The files are one :class:`runecal.fileio.OutputSet`: all are written to temporaries and
    then renamed together, so that a failure leaves the previous set as it was. An export that
    cannot represent the calibration exactly (:func:`export_refusal`) is refused before any
    file is written.

    Parameters
    ----------
    result : CalibrationResult
    yaml_path : path
        The OpenCV FileStorage camera file (``.yaml``); the others share its stem.
    exports : tuple of {"ros", "kalibr"}
    inputs : dict, optional
        Provenance recorded in camera.json (command line, image paths, target).
    timings : dict, optional
        What the run cost, recorded in camera.json (``timings``: wall and CPU seconds per stage).
    output_set : OutputSet, optional
        Add the files to this set and leave the commit to the caller (who adds more, e.g. the
        report); by default a set of these files is committed here.
    camera_name : str, optional
        ROS ``camera_name`` (letters, digits, ``_``); default: the file stem with every other
        character replaced by ``_`` (:func:`default_ros_camera_name`).

    Returns
    -------
    dict
        ``{"written": [paths], "skipped": {}}`` (nothing is ever skipped: a refused export
        raises).

    Raises
    ------
    ValueError
        Unknown export format, an illegal ``camera_name``, or an export that cannot hold the
        calibration (the message names the ``--model`` to calibrate with).
    """
    from ..fileio import OutputSet, json_text

    for e in exports:
        if e not in EXPORT_FORMATS:
            raise ValueError(f"unknown export format {e!r} (have: {', '.join(EXPORT_FORMATS)})")
    yaml_path = Path(yaml_path)
    stem = yaml_path.with_suffix("")
    name = ros_camera_name(camera_name) if camera_name is not None else default_ros_camera_name(stem.name)
    for e in exports:
        why = export_refusal(result.camera, e)
        if why:
            raise ValueError(why)
    if output_set is None:
        with OutputSet() as oset:
            out = write_outputs(result, yaml_path, exports, inputs, output_set=oset, camera_name=camera_name,
                                timings=timings)
            oset.commit()
        return out
    oset = output_set
    written: list[str] = []
    extra = dict(result.camera.extra)
    extra["runecal_params"] = repr(_params_dict(result.params))
    comment = ""
    if result.lens_model == "splined":
        rms, mx = splined_approximation_px(result)
        extra["opencv8_vs_splined_rms_px"] = rms
        extra["opencv8_vs_splined_max_px"] = mx
        comment = (f"opencv8 approximation of a splined calibration: {rms:.3f} px RMS ({mx:.3f} px at worst) "
                   f"from the spline over the image; the spline is in {stem.name}.cameramodel (mrcal)")
    written.append(str(oset.add(yaml_path, lambda tmp: write_camera(tmp, result.camera, extra=extra))))
    written.append(str(oset.add(stem.with_suffix(".json"), json_text(result_to_dict(result, inputs, timings)))))
    model = result.mrcal_model
    note = (f"runecal {__version__}: {result.lens_model}, RMS per coordinate "
            f"{result.rms_per_coordinate_px:.4f} px (mrcal's definition)")
    written.append(str(oset.add(stem.with_suffix(".cameramodel"), lambda tmp: model.write(str(tmp), note=note))))
    if "ros" in exports:
        text, why = ros_camera_info(result.camera, name=name, comment=comment)
        written.append(str(oset.add(Path(f"{stem}_ros.yaml"), text)))
    if "kalibr" in exports:
        text, why = kalibr_camchain(result.camera)
        written.append(str(oset.add(Path(f"{stem}_kalibr_camchain.yaml"), text)))
    return {"written": written, "skipped": {}}
