"""The ``runecal rig`` workflow: cameras' folders -> frames -> detect -> intrinsics -> rig solve -> files.

Stages
------
1. Per camera, list the images of its folder (or read its ``detections.json``) and match the
   cameras' files into frames by stem (:func:`runecal.rig.match_frames`: the camera's name
   and words shared by all its files are ignored, so ``cam0_0001.png`` / ``cam1_0001.png`` or
   ``a/img_7.png`` / ``b/img_7.png`` are one frame). A camera may miss any frame.
2. Detect the target in every image (:func:`runecal.detect.detect_paths`, with the given
   camera when its intrinsics are fixed).
3. Per-camera intrinsics: the mono stage (:func:`runecal.calibrate.calibrate`) on each free
   camera's views; the given camera file for a fixed one.
4. Joint rig solve (:func:`runecal.rig.calibrate_multi_rig`) over every dot of every camera.
5. Files, written together (:class:`runecal.fileio.OutputSet`: all or nothing): ``rig.yaml``,
   ``<stem>_mrcal/<camera>.cameramodel``, and on request the Kalibr camchain, the ROS
   camera_info files and the HTML report.
"""

from __future__ import annotations

import re
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import CalibrationError, InputFileError
from .observations import FrameObservations, match_frames

__all__ = ["rig_inputs", "parse_camera_args", "EXPORT_FORMATS"]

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


class _Views:
    """One camera's per-image dots: ``point_index``, ``q``, ``image_size``, ``names`` (paths)."""

    def __init__(self, point_index, q, image_size, names):
        self.point_index = tuple(np.asarray(a, int).reshape(-1) for a in point_index)
        self.q = tuple(np.asarray(a, float).reshape(-1, 2) for a in q)
        self.image_size = tuple(int(v) for v in image_size)
        self.names = tuple(str(n) for n in names)


def _views_from_json(path: str, target, name: str) -> _Views:
    from ..calibrate.observations import observations_from_detections
    from ..detect.io import read_detections

    d = read_detections(path)
    try:
        obs = observations_from_detections(d, target)
    except ValueError as e:
        raise InputFileError(f"{path}: {e}") from None
    if not len(obs.q):
        raise InputFileError(f"{path}: no images (camera {name})")
    base = Path(path).parent
    names = [n if Path(n).is_absolute() or Path(n).is_file() else str(base / n) for n in obs.names]
    return _Views(obs.point_index, obs.q, obs.image_size, names)


def _views_from_detections(dets, name: str) -> _Views:
    sizes = {tuple(d.size) for d in dets if not d.skipped and tuple(d.size) != (0, 0)}
    if not sizes:
        raise InputFileError(f"camera {name}: no readable image")
    if len(sizes) > 1:
        raise InputFileError(f"camera {name}: the images have different sizes: {sorted(sizes)}")
    pi, q = [], []
    for d in dets:
        b = d.board
        if b is None or not len(b):
            pi.append(np.zeros(0, int))
            q.append(np.zeros((0, 2)))
        else:
            pi.append(b.point_index)
            q.append(b.xy)
    return _Views(pi, q, sizes.pop(), [d.path for d in dets])


def _mono(views: _Views, points: np.ndarray, model: str, name: str, sheet_size=None):
    from ..calibrate import CalibrationParams, Observations, calibrate

    keep = [i for i in range(len(views.q)) if len(views.q[i]) >= 12]
    if len(keep) < 3:
        raise CalibrationError(f"camera {name}: only {len(keep)} images with 12 or more dots; mono calibration "
                               f"needs at least 3 (or give --fix {name}=camera.yaml)")
    obs = Observations(point_index=tuple(views.point_index[i] for i in keep), q=tuple(views.q[i] for i in keep),
                       image_size=views.image_size, names=tuple(views.names[i] for i in keep))
    # the mono stage has no opencv4: its opencv5 start is truncated to k1 k2 p1 p2 by the rig
    # solve (lens_model), which then refines the four coefficients jointly
    try:
        return calibrate(obs, points, CalibrationParams(model="opencv5" if model == "opencv4" else model),
                         sheet_size=sheet_size)
    except CalibrationError as e:
        raise CalibrationError(f"camera {name}: {e}") from None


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


def rig_inputs(cameras: Sequence[tuple[str, str]], target_path: str, output: str,
               fix: Mapping[str, str] | None = None, reference: str | None = None, model: str = "opencv5",
               report: str | None = None, exports: Sequence[str] = (), jobs: int = 1, progress: bool = True,
               params=None, argv: Sequence[str] | None = None, focal: float | None = None) -> dict:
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
    dict with ``result`` (MultiRigResult), ``observations`` (FrameObservations), ``summary``
    (str), ``notes`` (list of str), ``written`` (list of str), ``timings_s``.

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
    from ..targets.model import read_target
    from .files import MultiRig, kalibr_camchain_multi, ros_camera_info_multi, write_cameramodels, write_multi_rig
    from .solve import MultiRigParams, calibrate_multi_rig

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
    views: list[_Views] = []
    for n, p in cameras:
        if p.lower().endswith(".json"):
            views.append(_views_from_json(p, target, n))
        else:
            from ..detect.pipeline import detect_paths
            from ..workflows.files import list_images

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
            views.append(_views_from_detections(dets, n))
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
            m = _mono(views[c], points, model, n, target.sheet_size)
            cam = m.camera
            mono_rms[n] = m.rms_per_point_px
            monos[n] = m
        cams.append(cam.replace(name=n, extra={}))
    if monos:
        # every camera saw the same physical sheet: the rig uses the best-determined estimate of
        # its print scale and shape (the mono calibration that kept the most dots)
        best_name, best = max(monos.items(), key=lambda kv: kv[1].n_inliers)
        if getattr(best, "deformation", None) is not None:
            points = best.deformation.deformation.apply(points)
            notes.append(f"target deformation from camera {best_name}'s calibration: model "
                         f"{best.deformation.model.name}, bow "
                         + " / ".join(f"{b:+.3f}" for b in best.deformation.deformation.bow_mm()) + " mm")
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
            from .report import write_report

            doc = {"runecal": __version__, "inputs": inputs, "parameters": parameters}
            outset.add_folder(Path(report), lambda d: write_report(d, res, obs, provenance=doc))
        written = [str(p) for p in outset.commit()]
    timings["total"] = time.perf_counter() - t0
    return {"result": res, "observations": obs, "summary": summary_text(res, obs, mono_rms), "notes": notes,
            "written": written, "timings_s": timings}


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
