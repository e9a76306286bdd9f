"""The rig workflow: cameras' folders -> frames -> detect -> intrinsics -> rig solve -> files.

Stages
------
1. Per camera, list the images of its folder (or read its ``detections.json``) and match the
   cameras' files into frames by stem (:func:`runecal.rig.match_frames`: the camera's name
   and words shared by all its files are ignored, so ``cam0_0001.png`` / ``cam1_0001.png`` or
   ``a/img_7.png`` / ``b/img_7.png`` are one frame). A camera may miss any frame.
2. Detect the target in every image (:func:`runecal.detect.detect_paths`, with the given
   camera when its intrinsics are fixed) and read each camera's
   :class:`~runecal.observations.Observations` (:func:`.stereo.camera_observations`).
3. Per-camera intrinsics: the mono stage (:func:`.mono.mono_stage`) on each free camera's
   views; the given camera file for a fixed one.
4. Joint rig solve (:func:`runecal.rig.calibrate_multi_rig`) over every dot of every camera.
5. Files, written together (:class:`runecal.fileio.OutputSet`: all or nothing): ``rig.yaml``,
   ``<stem>_mrcal/<camera>.cameramodel``, and on request the Kalibr camchain, the ROS
   camera_info files and the HTML report.
"""

from __future__ import annotations

import re
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import CalibrationError, InputFileError
from ..observations import Observations
from ..rig.observations import FrameObservations, match_frames
from .mono import mono_stage
from .stereo import camera_observations, camera_observations_from_json

__all__ = ["RigRun", "run_rig", "parse_camera_args", "EXPORT_FORMATS"]


@dataclass(frozen=True)
class RigRun:
    """What one N-camera rig calibration run did.

    Attributes
    ----------
    result : MultiRigResult
    observations : FrameObservations
        Every frame's dots, every camera.
    cameras : tuple of C Observations
        Each camera's observations, one view per image of that camera, with the detection
        evidence.
    mono : dict camera name -> CalibrationResult
        The mono stage of each free camera.
    summary : str
    notes : tuple of str
    written : tuple of str
    timings_s : mapping str -> float, seconds
        ``detect``, ``mono``, ``rig``, ``total``.
    """

    result: Any
    observations: FrameObservations
    cameras: tuple
    mono: Mapping[str, Any]
    summary: str
    notes: tuple
    written: tuple
    timings_s: Mapping[str, float]


EXPORT_FORMATS = ("ros", "kalibr")
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")


def parse_camera_args(items: Sequence[str], what: str = "--cam") -> list[tuple[str, str]]:
    """``NAME=PATH`` strings -> ``[(name, path)]``, in order.

    Raises
    ------
    ValueError
        If an item has no ``=``, an empty or unusual name (letters, digits, ``_ . -``), or a
        name repeats.
    """
    out: list[tuple[str, str]] = []
    for it in items:
        name, sep, path = str(it).partition("=")
        if not sep or not name or not path:
            raise ValueError(f"{what} takes NAME=PATH, got {it!r}")
        if not _NAME_RE.match(name):
            raise ValueError(f"{what}: camera name {name!r} must be letters, digits, '_', '.' or '-'")
        if name in [n for n, _ in out]:
            raise ValueError(f"{what}: camera {name} given twice")
        out.append((name, path))
    return out


def _kalibr_check(model: str, free: Sequence[str], fixed: Mapping[str, Any]) -> None:
    """Refuse a Kalibr export up front when a camera's model is not exactly pinhole-radtan."""
    if free and model != "opencv4":
        raise ValueError(f"--export kalibr: Kalibr's pinhole-radtan holds k1 k2 p1 p2 only, and {model} adds k3 "
                         f"(or more) to cameras {', '.join(free)}: calibrate with --model opencv4 for a Kalibr export")
    for name, cam in fixed.items():
        d = np.asarray(cam.dist, float)
        if len(d) > 4 and np.any(d[4:]):
            raise ValueError(f"--export kalibr: camera {name}'s file has non-zero terms past p2 ({cam.lens_model}), "
                             "which Kalibr's pinhole-radtan cannot hold: use an opencv4 calibration (--model opencv4)")


def run_rig(cameras: Sequence[tuple[str, str]], target_path: str, output: str,
            fix: Mapping[str, str] | None = None, reference: str | None = None, model: str = "opencv5",
            report: str | None = None, exports: Sequence[str] = (), jobs: int = 1, progress: bool = True,
            params=None, argv: Sequence[str] | None = None, focal: float | None = None) -> RigRun:
    """Run the whole rig pipeline (see the module docstring).

    Parameters
    ----------
    cameras : sequence of (name, path)
        Each camera's name and its folder of images (or one ``detections.json``), in the rig's
        order (Kalibr's ``cam0..``). At least two.
    target_path : str
        Target JSON (RUNE).
    output : str
        ``rig.yaml`` to write (FileStorage); the other files share its stem.
    fix : mapping name -> camera file, optional
        Cameras whose intrinsics are used as given (and detected with).
    reference : str, optional
        The reference camera (default: the first).
    model : str
        Lens model of the free cameras (mono stage and rig solve).
    report : str, optional
        Folder for the HTML report.
    exports : sequence of {"ros", "kalibr"}
    jobs : int
        Detection worker processes.
    params : MultiRigParams, optional
        Overrides for the rig solve (``fix_intrinsics``/``lens_model`` are set from the
        arguments).
    argv : sequence of str, optional
        The command line, recorded in the files.
    focal : float, optional, pixels
        Approximate focal length for detecting the cameras that have no ``fix`` camera file.

    Returns
    -------
    RigRun

    Raises
    ------
    ValueError, InputFileError
        Bad arguments or inputs (checked before any heavy work where possible).
    CalibrationError
        When a camera or the rig cannot be calibrated (a disconnected co-visibility graph
        names its components).
    """
    from .. import __version__
    from ..camera import read_camera
    from ..fileio import OutputSet, check_outputs
    from ..rig.files import MultiRig, kalibr_camchain_multi, ros_camera_info_multi, write_cameramodels, write_multi_rig
    from ..rig.results import rig_file_fields, summary_text
    from ..rig.solve import MultiRigParams, calibrate_multi_rig
    from ..targets.model import read_target

    # -- arguments ---------------------------------------------------------------------
    cameras = [(str(n), str(p)) for n, p in cameras]
    names = [n for n, _ in cameras]
    if len(cameras) < 2:
        raise ValueError(f"a rig needs at least two cameras (--cam NAME=PATH, repeated), got {len(cameras)}")
    if len(set(names)) != len(names):
        raise ValueError(f"camera names must be unique, got {names}")
    fix = dict(fix or {})
    for n in fix:
        if n not in names:
            raise ValueError(f"--fix {n}=...: no camera {n} (have: {', '.join(names)})")
    reference = reference if reference is not None else names[0]
    if reference not in names:
        raise ValueError(f"--reference {reference}: no such camera (have: {', '.join(names)})")
    for e in exports:
        if e not in EXPORT_FORMATS:
            raise ValueError(f"unknown export format {e!r} (have: {', '.join(EXPORT_FORMATS)})")
    out_path = Path(output)
    if out_path.suffix.lower() not in (".yaml", ".yml", ".xml"):
        raise ValueError(f"-o must name a .yaml (or .xml) rig file, got {output}")
    for n, p in cameras:
        if not Path(p).exists():
            raise InputFileError(f"camera {n}: {p} not found")
    target = read_target(target_path)
    if target.kind != "rune":
        raise InputFileError(f"{target_path}: rig calibration needs a RUNE target")
    points = target.points
    fixed_cams = {n: read_camera(p) for n, p in fix.items()}
    free_names = [n for n in names if n not in fix]
    if "kalibr" in exports:
        _kalibr_check(model, free_names, fixed_cams)
    stem = out_path.with_suffix("")
    mrcal_dir = Path(f"{stem}_mrcal")
    check_outputs([out_path, mrcal_dir, Path(f"{stem}_kalibr_camchain.yaml"), Path(f"{stem}_ros"), report],
                  [target_path] + [p for _, p in cameras] + list(fix.values()), "rig")
    timings: dict[str, float] = {}
    notes: list[str] = []
    t0 = time.perf_counter()

    # -- 1-2: frames and detection -----------------------------------------------------
    views: list[Observations] = []
    for n, p in cameras:
        if p.lower().endswith(".json"):
            v = camera_observations_from_json(p, target)
            if not v.n_views:
                raise InputFileError(f"{p}: no images (camera {n})")
            views.append(v)
        else:
            from ..detect import detect_paths
            from .files import list_images

            files = list_images([p])
            if not files:
                raise InputFileError(f"camera {n}: no images in {p}")
            if progress:
                print(f"camera {n}: {len(files)} images")
            cam_n = fixed_cams.get(n)
            dets = detect_paths(files, target, camera=cam_n, jobs=jobs, progress=progress,
                                focal=focal if cam_n is None else None)
            for d in dets:
                if not d:
                    notes.append(f"{d.path}: {d.reason or 'no tag found'}")
            views.append(camera_observations(dets, target, f"camera {n}"))
    keys, index = match_frames([v.names for v in views], names)
    if not keys:
        raise InputFileError("no frames")
    C = len(cameras)
    PI = tuple(tuple(views[c].point_index[i] if i >= 0 else np.zeros(0, int) for c, i in enumerate(row))
               for row in index)
    Q = tuple(tuple(views[c].q[i] if i >= 0 else np.zeros((0, 2)) for c, i in enumerate(row)) for row in index)
    obs = FrameObservations(tuple(names), tuple(v.image_size for v in views), PI, Q, tuple(keys))
    frame_files = [[views[c].names[i] if i >= 0 else None for c, i in enumerate(row)] for row in index]
    timings["detect"] = time.perf_counter() - t0

    # -- 3: intrinsics -----------------------------------------------------------------
    t1 = time.perf_counter()
    cams = []
    mono_rms = {}
    monos = {}
    for c, (n, _) in enumerate(cameras):
        if n in fixed_cams:
            cam = fixed_cams[n]
            if tuple(cam.size) != tuple(obs.sizes[c]):
                raise InputFileError(f"--fix {n}: the camera file is for {cam.size[0]}x{cam.size[1]} images, "
                                     f"camera {n}'s images are {obs.sizes[c][0]}x{obs.sizes[c][1]}")
        else:
            m = mono_stage(views[c], points, model, f"camera {n}", f"(or give --fix {n}=camera.yaml)",
                           target.sheet_size)
            cam = m.camera
            mono_rms[n] = m.rms_per_point_px
            monos[n] = m
        cams.append(cam.replace(name=n, extra={}))
    sheet = None  # the printed sheet as the rig solve takes it (recorded in rig.yaml)
    if monos:
        # every camera saw the same physical sheet: the rig uses the best-determined estimate of
        # its print scale and shape (the mono calibration that kept the most dots)
        best_name, best = max(monos.items(), key=lambda kv: kv[1].n_inliers)
        if getattr(best, "deformation", None) is not None:
            sheet = best.deformation.deformation
            points = sheet.apply(points)
            notes.append(f"target deformation from camera {best_name}'s calibration: model "
                         f"{best.deformation.model.name}, bow "
                         + " / ".join(f"{b:+.3f}" for b in sheet.bow_mm()) + " mm")
    timings["mono"] = time.perf_counter() - t1

    # -- 4: rig --------------------------------------------------------------------------
    t2 = time.perf_counter()
    rp = replace(params or MultiRigParams(), fix_intrinsics=tuple(fix), lens_model=None if not free_names else model)
    res = calibrate_multi_rig(obs, points, cams, rp, reference=reference)
    if not res:
        raise CalibrationError(f"rig: {res.reason}")
    for f in np.flatnonzero(~res.frame_used):
        notes.append(f"frame {obs.frame_names[f]} not used: {res.frame_reason[f]}")
    timings["rig"] = time.perf_counter() - t2

    # -- 5: files ------------------------------------------------------------------------
    inputs = {"target": str(target_path), "cameras": {n: p for n, p in cameras}, "fix": fix,
              "reference": reference, "frames": {k: dict(zip(names, row)) for k, row in zip(keys, frame_files)},
              "command": " ".join(argv) if argv else None}
    parameters = {"rig": asdict(rp), "model": model, "exports": list(exports)}
    rig = MultiRig.from_result(res)
    top, per_cam, pairs = rig_file_fields(res)
    top.update({"parameters": parameters, "inputs": inputs})
    if sheet is not None:
        top["target_deformation"] = sheet.to_dict()
    overlaps = [[j for j in range(C) if j != i and res.shared_frames[i, j] > 0] for i in range(C)]
    written: list[str] = []
    with OutputSet() as outset:
        outset.add(out_path, lambda tmp: write_multi_rig(tmp, rig, extra=top, camera_extra=per_cam, pairs=pairs))
        outset.add_folder(mrcal_dir, lambda d: write_cameramodels(d, rig))
        if "kalibr" in exports:
            outset.add(Path(f"{stem}_kalibr_camchain.yaml"), kalibr_camchain_multi(rig, overlaps=overlaps))
        if "ros" in exports:
            texts = ros_camera_info_multi(rig)
            outset.add_folder(Path(f"{stem}_ros"), lambda d: [Path(d, f"{rn}.yaml").write_text(t) for rn, t in texts])
        if report:
            from ..rig.report import write_report

            doc = {"runecal": __version__, "inputs": inputs, "parameters": parameters}
            outset.add_folder(Path(report), lambda d: write_report(d, res, obs, provenance=doc))
        written = [str(p) for p in outset.commit()]
    timings["total"] = time.perf_counter() - t0
    return RigRun(result=res, observations=obs, cameras=tuple(views), mono=dict(monos),
                  summary=summary_text(res, obs, mono_rms), notes=tuple(notes), written=tuple(written),
                  timings_s=timings)


