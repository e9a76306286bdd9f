"""The stereo workflow: pair images, detect, mono intrinsics, rig solve, files, report.

Stages
------
1. Pair the left and right images by name or order (:func:`runecal.stereo.pair_paths`), or
   read two ``detections.json`` files and pair their images the same way.
2. Detect the target in every image (:func:`runecal.detect.detect_paths`; with the given
   cameras when the intrinsics are fixed) and read each camera's
   :class:`~runecal.observations.Observations` (:func:`camera_observations`).
3. Per-camera intrinsics: the mono stage (:func:`.mono.mono_stage`) on each camera's views, or
   the given camera files (``--fix-intrinsics``).
4. Joint rig solve (:func:`runecal.stereo.calibrate_rig`) over every dot seen by either camera.
5. Rectification, ``rig.yaml``, mrcal models, exports, optional rectification maps and report.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import CalibrationError, InputFileError
from ..observations import Observations, observations_from_detections
from ..stereo.observations import RigObservations, pair_paths
from .mono import mono_stage

__all__ = ["StereoRun", "run_stereo", "camera_observations", "camera_observations_from_json"]


@dataclass(frozen=True)
class StereoRun:
    """What one stereo calibration run did.

    Attributes
    ----------
    result : RigResult
    observations : RigObservations
        Every pair's dots, both cameras.
    cameras : (Observations, Observations)
        Each camera's observations, one view per pair (empty where it saw nothing), with the
        detection evidence.
    mono : (CalibrationResult or None, CalibrationResult or None)
        The mono stage of each camera (None with fixed intrinsics).
    rectification : Rectification or None
        None when the two image sizes differ.
    summary : str
    notes : tuple of str
    written : tuple of str
    timings_s : mapping str -> float, seconds
        ``detect``, ``mono``, ``rig``, ``total``.
    """

    result: Any
    observations: RigObservations
    cameras: tuple
    mono: tuple
    rectification: Any
    summary: str
    notes: tuple
    written: tuple
    timings_s: Mapping[str, float]


def camera_observations(dets: Sequence[Any], target, what: str) -> Observations:
    """One camera's observations from its ``ImageDetections``, one view per image (empty when
    the target was not found), in input order.

    Raises
    ------
    InputFileError
        If no image could be read, or the images have different sizes (``what`` names them).
    """
    try:
        return observations_from_detections(dets, target, keep_empty=True)[0]
    except InputFileError as e:
        raise InputFileError(f"{what}: {e}") from None


def camera_observations_from_json(path: str, target) -> Observations:
    """One camera's observations from its ``detections.json``, views named by image path
    (relative paths taken next to the file when they do not exist as given)."""
    from ..detect import read_detections

    d = read_detections(path)
    try:
        obs, _ = observations_from_detections(d, target)
    except ValueError as e:
        raise InputFileError(f"{path}: {e}") from None
    base = Path(path).parent
    return obs.with_names([n if Path(n).is_absolute() or Path(n).is_file() else str(base / n) for n in obs.names])


def run_stereo(left: Sequence[str], right: Sequence[str], target_path: str, output: str,
               fix_intrinsics: tuple[str, str] | None = None, model: str = "opencv5", pair_by: str = "auto",
               report: str | None = None, exports: tuple[str, ...] = (), maps: bool = False,
               alpha: float = 0.0, jobs: int = 1, progress: bool = True, rig_params=None,
               argv: list[str] | None = None, focal: float | None = None) -> StereoRun:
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
        Rectification scaling (see :class:`runecal.stereo.RectifyParams`).
    rig_params : RigParams, optional
        Overrides for the rig solve (``fix_intrinsics_*``/``lens_model`` are set from the
        arguments).
    focal : float, optional, pixels
        Approximate focal length for the detection when no camera files are given.

    Returns
    -------
    StereoRun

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
    from ..stereo.geometry import RectifyParams, rectify, rectify_maps
    from ..stereo.results import rig_file_fields, summary_text
    from ..stereo.rig import write_rig, write_ros_camera_info_pair
    from ..stereo.solve import RigParams, calibrate_rig
    from ..targets.model import read_target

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
        vl, vr = camera_observations_from_json(jl[0], target), camera_observations_from_json(jr[0], target)
        pairs, unpaired = pair_paths(vl.names, vr.names, pair_by)
        il = {n: i for i, n in enumerate(vl.names)}
        ir = {n: i for i, n in enumerate(vr.names)}
        vl = vl.select_views([il[a] for a, _ in pairs])
        vr = vr.select_views([ir[b] for _, b in pairs])
    else:
        from ..detect import detect_paths
        from .files import list_images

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
        vl, vr = camera_observations(dl, target, "the left images"), camera_observations(dr, target, "the right images")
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
    sheet = None  # the printed sheet as the rig solve takes it (recorded in rig.yaml)
    if cams is None:
        hint = "(or give --fix-intrinsics)"
        mono = [mono_stage(vl, points, model, "left camera", hint, target.sheet_size),
                mono_stage(vr, points, model, "right camera", hint, target.sheet_size)]
        cams = (mono[0].camera, mono[1].camera)
        # both cameras saw the same physical sheet: the rig uses the better-determined estimate
        # of its print scale and shape (the camera that kept more dots)
        best = max(mono, key=lambda m: m.n_inliers)
        if best.deformation is not None:
            sheet = best.deformation.deformation
            points = sheet.apply(points)
            notes.append(f"target deformation from the {'left' if best is mono[0] else 'right'} camera's "
                         f"calibration: model {best.deformation.model.name}, bow "
                         + " / ".join(f"{b:+.3f}" for b in sheet.bow_mm()) + " mm")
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
    if sheet is not None:
        extra["target_deformation"] = sheet.to_dict()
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
        from ..fileio import write_text
        from ..stereo.rig import kalibr_camchain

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
        from ..stereo.report import write_report

        written.append(str(write_report(report, res, obs, rect, pairs=pairs, mono=mono,
                                        inputs=extra["inputs"])))
    timings["total"] = time.perf_counter() - t0
    return StereoRun(result=res, observations=obs, cameras=(vl, vr), mono=tuple(mono), rectification=rect,
                     summary=summary_text(res, obs), notes=tuple(notes), written=tuple(written), timings_s=timings)


