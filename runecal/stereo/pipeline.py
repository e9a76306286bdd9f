"""The ``runecal stereo`` pipeline: pair images, detect, mono intrinsics, rig solve, files, report.

Stages
------
1. Pair the left and right images by name or order (:func:`runecal.stereo.pair_paths`), or
   read two ``detections.json`` files and pair their images the same way.
2. Detect the target in every image (:func:`runecal.detect.detect_paths`; with the given
   cameras when the intrinsics are fixed).
3. Per-camera intrinsics: the mono stage (:func:`runecal.calibrate.calibrate`) on each
   camera's views, or the given camera files (``--fix-intrinsics``).
4. Joint rig solve (:func:`runecal.stereo.calibrate_rig`) over every dot seen by either camera.
5. Rectification, ``rig.yaml``, exports, optional rectification maps and report.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import CalibrationError, InputFileError
from .observations import RigObservations, pair_paths

__all__ = ["stereo_inputs", "views_from_detections"]


class _Views:
    """Per-camera observations in the shape ``calibrate``/``RigObservations.from_mono`` read."""

    def __init__(self, point_index, q, image_size, names):
        self.point_index = tuple(np.asarray(a, int).reshape(-1) for a in point_index)
        self.q = tuple(np.asarray(a, float).reshape(-1, 2) for a in q)
        self.image_size = tuple(int(v) for v in image_size)
        self.names = tuple(str(n) for n in names)


def views_from_detections(dets: Sequence[Any], side: str) -> _Views:
    """Per-image dots from ``ImageDetections`` (one camera), in input order.

    Raises
    ------
    InputFileError
        If no image could be read, or the images have different sizes.
    """
    sizes = {tuple(d.size) for d in dets if not d.skipped and tuple(d.size) != (0, 0)}
    if not sizes:
        raise InputFileError(f"no readable {side} image")
    if len(sizes) > 1:
        raise InputFileError(f"the {side} images have different sizes: {sorted(sizes)}")
    pi, q, names = [], [], []
    for d in dets:
        b = d.board
        if b is None or not len(b):
            pi.append(np.zeros(0, int))
            q.append(np.zeros((0, 2)))
        else:
            pi.append(b.point_index)
            q.append(b.xy)
        names.append(d.path)
    return _Views(pi, q, sizes.pop(), names)


def _views_from_json(path: str, target, side: str) -> _Views:
    from ..calibrate.observations import observations_from_detections
    from ..detect.io import read_detections

    d = read_detections(path)
    try:
        obs = observations_from_detections(d, target)
    except ValueError as e:
        raise InputFileError(f"{path}: {e}") from None
    base = Path(path).parent
    names = [n if Path(n).is_absolute() or Path(n).is_file() else str(base / n) for n in obs.names]
    return _Views(obs.point_index, obs.q, obs.image_size, names)


def _subset(v: _Views, idx: Sequence[int]) -> _Views:
    return _Views([v.point_index[i] for i in idx], [v.q[i] for i in idx], v.image_size, [v.names[i] for i in idx])


def _mono(views: _Views, points: np.ndarray, model: str, side: str, sheet_size=None):
    from ..calibrate import CalibrationParams, Observations, calibrate

    keep = [i for i in range(len(views.q)) if len(views.q[i]) >= 12]
    if len(keep) < 3:
        raise CalibrationError(f"{side} camera: only {len(keep)} images with 12 or more dots; "
                               "mono calibration needs at least 3 (or give --fix-intrinsics)")
    obs = Observations(point_index=tuple(views.point_index[i] for i in keep), q=tuple(views.q[i] for i in keep),
                       image_size=views.image_size, names=tuple(views.names[i] for i in keep))
    # the mono stage has no opencv4: its opencv5 start is truncated to k1 k2 p1 p2 by the rig
    # solve (lens_model), which then refines the four coefficients jointly
    try:
        res = calibrate(obs, points, CalibrationParams(model="opencv5" if model == "opencv4" else model),
                        sheet_size=sheet_size)
    except CalibrationError as e:
        raise CalibrationError(f"{side} camera: {e}") from None
    return res


def stereo_inputs(left: Sequence[str], right: Sequence[str], target_path: str, output: str,
                  fix_intrinsics: tuple[str, str] | None = None, model: str = "opencv5", pair_by: str = "auto",
                  report: str | None = None, exports: tuple[str, ...] = (), maps: bool = False,
                  alpha: float = 0.0, jobs: int = 1, progress: bool = True, rig_params=None,
                  argv: list[str] | None = None, focal: float | None = None) -> dict:
    """Run the whole stereo pipeline (see the module docstring).

    Parameters
    ----------
    left, right : sequence of str
        Image files or folders of each camera, or exactly one ``detections.json`` each.
    target_path : str
        Target JSON (RUNE).
    output : str
        ``rig.yaml`` to write (FileStorage).
    fix_intrinsics : (str, str), optional
        Left and right camera files: keep their intrinsics fixed (and detect with them).
    model : str
        Lens model of the mono stage and the rig solve when intrinsics are free.
    pair_by : {"auto", "name", "order"}
    report : str, optional
        Folder for the HTML report.
    exports : tuple of {"ros", "kalibr"}
    maps : bool
        Also write ``<stem>_maps.npz`` (rectification maps for ``cv2.remap``).
    alpha : float
        Rectification scaling (see :class:`RectifyParams`).
    rig_params : RigParams, optional
        Overrides for the rig solve (``fix_intrinsics_*``/``lens_model`` are set from the
        arguments).
    focal : float, optional, pixels
        Approximate focal length for the detection when no camera files are given.

    Returns
    -------
    dict with ``result`` (RigResult), ``observations`` (RigObservations), ``rectification``,
    ``summary`` (str), ``notes`` (list of str), ``written`` (list of str), ``timings_s``.

    Raises
    ------
    ValueError, InputFileError
        Bad arguments or inputs.
    CalibrationError
        When a camera or the rig cannot be calibrated.
    """
    from dataclasses import asdict, replace

    from .. import __version__
    from ..camera import read_camera
    from ..targets.model import read_target
    from .geometry import RectifyParams, rectify, rectify_maps
    from .rig import write_rig, write_ros_camera_info_pair
    from .solve import RigParams, calibrate_rig

    for e in exports:
        if e not in ("ros", "kalibr"):
            raise ValueError(f"unknown export format {e!r} (have: ros, kalibr)")
    if "kalibr" in exports and fix_intrinsics is None and model != "opencv4":
        raise ValueError(f"--export kalibr: Kalibr's pinhole-radtan holds k1 k2 p1 p2 only and --model {model} "
                         "solves more: calibrate with --model opencv4")
    rect_params = RectifyParams(alpha=alpha)
    target = read_target(target_path)
    if target.kind != "rune":
        raise InputFileError(f"{target_path}: stereo needs a RUNE target")
    points = target.points
    timings: dict[str, float] = {}
    notes: list[str] = []
    t0 = time.perf_counter()
    cams = None
    if fix_intrinsics is not None:
        cams = (read_camera(fix_intrinsics[0]), read_camera(fix_intrinsics[1]))

    # -- 1-2: pair and detect ------------------------------------------------------------
    jl = [p for p in left if str(p).lower().endswith(".json")]
    jr = [p for p in right if str(p).lower().endswith(".json")]
    if jl or jr:
        if not (len(jl) == len(left) == 1 and len(jr) == len(right) == 1):
            raise ValueError("give one detections.json per camera, or images/folders for both")
        vl, vr = _views_from_json(jl[0], target, "left"), _views_from_json(jr[0], target, "right")
        pairs, unpaired = pair_paths(vl.names, vr.names, pair_by)
        il = {n: i for i, n in enumerate(vl.names)}
        ir = {n: i for i, n in enumerate(vr.names)}
        vl = _subset(vl, [il[a] for a, _ in pairs])
        vr = _subset(vr, [ir[b] for _, b in pairs])
    else:
        from ..detect.pipeline import detect_paths
        from ..workflows.files import list_images

        fl, fr = list_images(list(left)), list_images(list(right))
        if not fl or not fr:
            raise InputFileError(f"no {'left' if not fl else 'right'} images found")
        pairs, unpaired = pair_paths(fl, fr, pair_by)
        if not pairs:
            raise InputFileError("no left/right image pairs (check the names, or use --pair-by order)")
        f = focal if cams is None else None  # a camera file gives the focal length itself
        dl = detect_paths([a for a, _ in pairs], target, camera=None if cams is None else cams[0], jobs=jobs,
                          progress=progress, focal=f)
        dr = detect_paths([b for _, b in pairs], target, camera=None if cams is None else cams[1], jobs=jobs,
                          progress=progress, focal=f)
        for d in dl + dr:
            if not d:
                notes.append(f"{d.path}: {d.reason or 'no tag found'}")
        vl, vr = views_from_detections(dl, "left"), views_from_detections(dr, "right")
    notes += [f"{u}: no partner image, ignored" for u in unpaired]
    if not pairs:
        raise InputFileError("no left/right image pairs")
    timings["detect"] = time.perf_counter() - t0

    from ..calibrate.checks import rig_degeneracy

    why = rig_degeneracy(vl, vr)  # the same images on both sides: a rig of baseline 0
    if why:
        from ..errors import DegenerateSessionError

        raise DegenerateSessionError(f"degenerate rig: {why}")

    # -- 3: intrinsics ------------------------------------------------------------------
    t1 = time.perf_counter()
    mono = [None, None]
    if cams is None:
        mono = [_mono(vl, points, model, "left", target.sheet_size),
                _mono(vr, points, model, "right", target.sheet_size)]
        cams = (mono[0].camera, mono[1].camera)
        # both cameras saw the same physical sheet: the rig uses the better-determined estimate
        # of its print scale and shape (the camera that kept more dots)
        best = max(mono, key=lambda m: m.n_inliers)
        if best.deformation is not None:
            points = best.deformation.deformation.apply(points)
            notes.append(f"target deformation from the {'left' if best is mono[0] else 'right'} camera's "
                         f"calibration: model {best.deformation.model.name}, bow "
                         + " / ".join(f"{b:+.3f}" for b in best.deformation.deformation.bow_mm()) + " mm")
    else:
        for side, cam, v in (("left", cams[0], vl), ("right", cams[1], vr)):
            if tuple(cam.size) != tuple(v.image_size):
                raise InputFileError(f"{side} camera file is for {cam.size[0]}x{cam.size[1]} images, "
                                     f"the {side} images are {v.image_size[0]}x{v.image_size[1]}")
    timings["mono"] = time.perf_counter() - t1

    # -- 4: rig -------------------------------------------------------------------------
    t2 = time.perf_counter()
    names = [f"{Path(a).name}|{Path(b).name}" for a, b in pairs]
    obs = RigObservations.from_mono(vl, vr, names=names)
    fixed = fix_intrinsics is not None
    rp = replace(rig_params or RigParams(), fix_intrinsics_left=fixed, fix_intrinsics_right=fixed,
                 lens_model=None if fixed else model)
    cl = cams[0].replace(name="left", extra={})
    cr = cams[1].replace(name="right", extra={})
    res = calibrate_rig(obs, points, cl, cr, rp)
    if not res:
        raise CalibrationError(f"rig: {res.reason}")
    for v in np.flatnonzero(~res.pair_used):
        notes.append(f"pair {obs.names[v]} not used: {res.pair_reason[v]}")
    timings["rig"] = time.perf_counter() - t2

    # -- 5: outputs ---------------------------------------------------------------------
    rig = res.rig
    rect = None
    if tuple(rig.camera_left.size) == tuple(rig.camera_right.size):
        rect = rectify(rig.camera_left, rig.camera_right, rig.rt_right_left, rect_params)
    else:
        notes.append("the two cameras have different image sizes: no rectification")
    written: list[str] = []
    extra = rig_file_fields(res)
    extra["parameters"] = {"rig": asdict(rp), "rectify": asdict(rect_params), "model": model,
                           "pair_by": pair_by}
    extra["inputs"] = {"target": str(target_path), "left": [a for a, _ in pairs], "right": [b for _, b in pairs],
                       "fix_intrinsics": list(fix_intrinsics) if fix_intrinsics else None,
                       "command": " ".join(argv) if argv else None}
    write_rig(output, rig, rect, extra=extra)
    written.append(str(output))
    stem = Path(output).with_suffix("")
    # one mrcal model per camera, extrinsics rt_cam_ref with the left camera as the reference,
    # so that mrcal-stereo and mrcal-show-geometry work on the rig as it is
    from ..rig.files import MultiRig, write_cameramodels

    pair = MultiRig(cameras=(rig.camera_left, rig.camera_right), names=("left", "right"),
                    rt_cam_ref=np.vstack([np.zeros(6), rig.rt_right_left]), reference=0)
    written += [str(p) for p in write_cameramodels(Path(str(stem) + "_mrcal"), pair, note="runecal stereo rig")]
    if "ros" in exports:
        if rect is None:
            notes.append("ROS export skipped: no rectification")
        else:
            try:
                pl, pr = write_ros_camera_info_pair(Path(str(stem) + "_ros"), rig, rect)
                written += [str(pl), str(pr)]
            except ValueError as e:
                notes.append(f"ROS export skipped: {e}")
    if "kalibr" in exports:
        from .rig import kalibr_camchain
        from ..fileio import write_text

        try:
            text, note = kalibr_camchain(rig)
            p = Path(str(stem) + "_kalibr_camchain.yaml")
            write_text(p, text)
            written.append(str(p))
            if note:
                notes.append(f"Kalibr export: {note}")
        except ValueError as e:  # fixed intrinsics that radtan cannot hold
            raise ValueError(f"Kalibr export refused: {e}") from None
    if maps and rect is not None:
        from ..fileio import atomic_path

        (mlx, mly), (mrx, mry) = rectify_maps(rect, rig.camera_left, rig.camera_right)
        p = Path(str(stem) + "_maps.npz")
        with atomic_path(p, suffix=".npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, left_x=mlx, left_y=mly, right_x=mrx, right_y=mry,
                                    size=np.array(rect.size), runecal=__version__)
        written.append(str(p))
    if report:
        from .report import write_report

        written.append(str(write_report(report, res, obs, rect, pairs=pairs, points=points, mono=mono,
                                        inputs=extra["inputs"])))
    timings["total"] = time.perf_counter() - t0
    return {"result": res, "observations": obs, "rectification": rect, "summary": summary_text(res, obs),
            "notes": notes, "written": written, "timings_s": timings}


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
