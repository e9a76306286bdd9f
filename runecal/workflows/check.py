"""The check workflow: camera file(s) + photos -> detections -> check -> outputs.

Stages
------
1. Read the calibration: ``camera.yaml`` and, next to it, ``camera.json`` (full covariance of
   the intrinsics) and ``camera.cameramodel`` (mrcal, for the projection uncertainty); or a
   ``rig.yaml`` (its two cameras, their sigmas, the rig transform and its sigmas).
2. Detect the target in the given image files with the calibration's camera
   (:func:`runecal.detect.detect_paths`), or read a ``detections.json``.
3. Check (:func:`runecal.check.check_observations`): pose-only fit, global and spatial tests.
4. When the photos suffice, re-estimate the intrinsics (:func:`.mono.calibrate_observations`,
   the same lens model and the re-localisation loop when the images are readable), the
   parameter test, and the projection difference (:mod:`runecal.compare`).
5. Rig: every camera's transform to the reference re-estimated with the intrinsics fixed
   (:mod:`runecal.check.rig`).
6. Outputs: ``--json``, ``--report``, written atomically; the verdict decides the exit status.

The file lists come from the caller (the command expands folders with :func:`.files.list_images`).
:func:`run_check` chains the stages and returns a :class:`CheckRun`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..check.core import (EXIT_CODES, VERDICTS, CheckParams, ParamTest, Reference, check_observations,
                          reference_from_camera)
from ..errors import CalibrationError, InputFileError

__all__ = ["CheckRun", "run_check", "read_reference", "observations_for_check", "relocalized", "check_camera",
           "worst_verdict"]


@dataclass(frozen=True)
class CheckRun:
    """What one check run found.

    Attributes
    ----------
    verdict : str
        The worst of every camera's (and the rig transforms') verdict.
    exit_code : int
        The command's exit status for it (:data:`runecal.check.EXIT_CODES`).
    results : mapping camera name -> CheckResult
    rig : RigCheck or None
        The rig transforms' test (``--rig``).
    recalibrations : mapping camera name -> CalibrationResult or None
        The intrinsics re-estimated from the photos, where they sufficed.
    summary : str
    document : dict
        Every number, as written with ``--json``.
    notes : tuple of str
    written : tuple of str
    """

    verdict: str
    exit_code: int
    results: Mapping[str, Any]
    rig: Any
    recalibrations: Mapping[str, Any]
    summary: str
    document: dict
    notes: tuple
    written: tuple


def worst_verdict(verdicts: Sequence[str]) -> str:
    """The worst of several verdicts (invalid > degraded > consistent)."""
    return max(verdicts, key=VERDICTS.index) if verdicts else "invalid"


def read_reference(camera_path: str | Path) -> tuple[Reference, dict | None, Path | None]:
    """Stage 1: the calibration in ``camera_path`` and its siblings.

    Returns
    -------
    reference : Reference
    calibration_json : dict or None
        ``<stem>.json`` when it is a runecal calibration document.
    cameramodel : Path or None
        ``<stem>.cameramodel`` when present.
    """
    from ..camera import read_camera
    from ..fileio import read_json

    p = Path(camera_path)
    cam = read_camera(p)
    doc = None
    js = p.with_suffix(".json")
    if js.is_file() and js != p:
        try:
            d = read_json(js, what="calibration file")
        except InputFileError:
            d = None
        if isinstance(d, dict) and d.get("format") == "runecal-calibration-1":
            doc = d
    cm = p.with_suffix(".cameramodel")
    return reference_from_camera(cam, doc), doc, (cm if cm.is_file() else None)


def observations_for_check(inputs: Sequence[str], target, camera, jobs: int = 1, progress: bool = True):
    """Stage 2: observations of the target in image files (or one detections.json).

    Returns
    -------
    observations : Observations
        Views where the target was found (possibly none).
    paths : list of str
        Their image paths.
    notes : list of str
        One per image without the target.
    n_images : int
    """
    from ..observations import Observations, observations_from_detections
    from .mono import detections_observations

    jsons = [p for p in inputs if str(p).lower().endswith(".json")]
    notes: list[str] = []
    if jsons:
        if len(jsons) != len(inputs) or len(jsons) > 1:
            raise ValueError("give either one detections.json or images, not both")
        from ..detect import read_detections

        d = read_detections(jsons[0])
        try:
            obs, _ = observations_from_detections(d, target)
        except ValueError as e:
            raise InputFileError(f"{jsons[0]}: {e}") from None
        keep = [v for v in range(obs.n_views) if len(obs.q[v])]
        notes += [f"{obs.names[v]}: no target dots in detections" for v in range(obs.n_views) if not len(obs.q[v])]
        n_images = obs.n_views
        obs = obs.select_views(keep)
        base = Path(jsons[0]).parent
        paths = [p if Path(p).is_absolute() or Path(p).is_file() else str(base / p) for p in obs.names]
        return obs, paths, notes, n_images
    from ..detect import detect_paths

    dets = detect_paths(list(inputs), target, camera=camera, jobs=jobs, progress=progress)
    unread = [d for d in dets if d.skipped]
    if unread and len(unread) == len(dets):
        raise InputFileError(f"no readable image ({unread[0].path}: {unread[0].reason})")
    try:
        obs, notes = detections_observations(dets, target)
        paths = list(obs.names)
    except CalibrationError:
        notes = [f"{d.path}: no target found ({d.reason or 'no dots'})" for d in dets]
        obs, paths = Observations(point_index=(), q=(), image_size=camera.size), []
    return obs, list(paths), notes, len(dets)


def _recalibrate(ref: Reference, obs, target, paths, jobs: int, k_sigma: float, relocalize: bool):
    """Stage 4's calibration of the new photos, or a falsy ParamTest saying why there is none."""
    from dataclasses import replace

    from ..calibrate.solve import CalibrationParams
    from .mono import calibrate_observations

    model = ref.camera.extra.get("lens_model")
    model = model if model in ("opencv5", "opencv8", "opencv12") else ref.camera.lens_model
    if model not in ("opencv5", "opencv8", "opencv12"):
        return ParamTest(reason=f"lens model {model} cannot be re-estimated here (opencv5/8/12 only)")
    cp = CalibrationParams(model=model, k_sigma=k_sigma, focal=ref.camera.fx)
    if obs.n_views < cp.min_views:
        return ParamTest(reason=f"the new photos do not suffice to re-estimate the intrinsics: {obs.n_views} views "
                                f"with the target (< {cp.min_views})")
    if not relocalize:
        cp = replace(cp, max_iterations=0)
    try:
        result, _ = calibrate_observations(obs, target, cp, paths if relocalize else None, jobs=jobs)
    except (CalibrationError, ValueError) as e:
        return ParamTest(reason=f"the new photos do not suffice to re-estimate the intrinsics: {e}")
    return result


def check_camera(ref: Reference, obs, target, paths: Sequence[str], params: CheckParams, cameramodel=None,
                 recalibrate: bool = True, relocalize: bool = True, jobs: int = 1, n_images: int | None = None,
                 designed_target: bool = False):
    """Stages 3-4 for one camera.

    The poses are fitted to the target as the calibration measured the print
    (:meth:`Reference.target_points`: its print scale and bow), or, with ``designed_target``,
    to the design.

    Returns
    -------
    result : CheckResult
    comparison : runecal.compare.Comparison or None
        Calibration against the re-estimate (projection difference), when there is one.
    recalibration : CalibrationResult or None
    """
    from ..calibrate.solve import CalibrationResult

    recal = None
    if recalibrate:
        recal = _recalibrate(ref, obs, target, paths, jobs, params.k_sigma, relocalize)
    points, how = ref.target_points(target.points, target.sheet_size, designed=designed_target)
    obs_c, notes = obs, [how] if how else []
    if relocalize and obs.n_views:
        obs_c, n2 = relocalized(ref, obs, target, paths, params, jobs, points=points)
        notes += n2
    res = check_observations(ref, obs_c, points, params, recalibration=recal, n_images=n_images)
    for n in notes:
        res = _with_note(res, n)
    comp = None
    if isinstance(recal, CalibrationResult):
        from ..compare import CompareParams, compare_sessions, load_session, session_from_camera, session_from_result

        try:
            a = load_session(cameramodel, "calibration") if cameramodel is not None else \
                session_from_camera(ref.camera, "calibration")
            comp = compare_sessions(a, session_from_result(recal, "new photos"), CompareParams(gridn_width=40))
        except (ValueError, InputFileError) as e:
            res = _with_note(res, f"projection difference not computed: {e}")
    return res, comp, (recal if isinstance(recal, CalibrationResult) else None)


def relocalized(ref: Reference, obs, target, paths: Sequence[str], params: CheckParams, jobs: int = 1,
                points: np.ndarray | None = None):
    """The dots re-localised as the calibration's own were (one pass of its loop's image step).

    ``runecal calibrate`` measures its noise on dots re-localised with its model (the
    re-localisation loop), which are more accurate than the detector's centres; testing the
    detector's centres against that noise would flag every session. So the dots of the new
    photos are re-localised once with the calibration's camera and the poses of a first
    pose-only fit (:func:`runecal.loop.relocalize.image_relocalizer`), against ``points`` (the
    target model; default the design).

    Returns
    -------
    observations : Observations
        Same views; dots that did not re-localise dropped.
    notes : list of str
    """
    from ..loop import image_relocalizer
    from ..check.core import fit_poses

    if not all(Path(p).is_file() for p in paths):
        return obs, ["images not readable: dots not re-localised (the detector's centres are tested against "
                     "the calibration's re-localised noise level)"]
    points = np.asarray(target.points if points is None else points, float)
    fit = fit_poses(ref.camera, obs, points, params)
    hook = image_relocalizer(list(paths), target, obs, jobs=jobs)
    return hook(ref.camera, fit.rt_cam_board, points), []


def _with_note(res, note: str):
    from dataclasses import replace

    return replace(res, notes=tuple(res.notes) + (note,))


def _comparison_summary(comp) -> dict:
    st = comp.pdiff.stats("all")
    sig = comp.significance()
    out = {"method": "mrcal.projection_diff", "fit": comp.pdiff.fit_description,
           "rotation_deg": comp.pdiff.rotation_deg, "median_px": st["median"], "p95_px": st["p95"],
           "max_px": st["max"]}
    if sig is not None:
        from ..compare import RAYLEIGH_95

        out["fraction_significant_95"] = float(np.mean(sig > RAYLEIGH_95))
    return out


def run_check(camera_path: str | None, inputs: dict[str, Sequence[str]], target_path: str | None = None,
              rig_path: str | None = None, params: CheckParams = CheckParams(), report: str | None = None,
              json_out: str | None = None, jobs: int = 1, progress: bool = True, recalibrate: bool = True,
              relocalize: bool = True, argv: list[str] | None = None, designed_target: bool = False) -> CheckRun:
    """The whole ``runecal check`` (see the module docstring).

    Parameters
    ----------
    camera_path : str or None
        The camera file (mono); None with ``rig_path``.
    inputs : dict str -> list of str
        Image files (or one detections.json) per camera: ``{"camera": [...]}`` for a mono
        check, one entry per camera name of the rig file for a rig (a stereo rig file's
        cameras are "left" and "right"); a rig's frames are matched by file stem.
    target_path : str, optional
        Target JSON; default the one the calibration names (camera.json ``inputs.target``).
    rig_path : str, optional
        ``rig.yaml`` of ``runecal rig`` (N cameras) or ``runecal stereo``.
    designed_target : bool
        Fit the poses to the target as designed, not as the calibration measured the print.

    Returns
    -------
    CheckRun

    Raises
    ------
    ValueError, InputFileError
        Bad arguments or inputs (the CLI exits 2).
    """
    from .. import __version__
    from ..targets.model import read_target
    from ..check.report import result_to_dict, summary_text, write_report

    t0 = time.perf_counter()
    if (camera_path is None) == (rig_path is None):
        raise ValueError("give a camera file or --rig, not both")
    refs: dict[str, tuple[Reference, Path | None]] = {}
    calib_doc = None
    rig_a = None
    if rig_path is not None:
        from ..check.rig import load_rig, references_from_rig

        rig_a = load_rig(rig_path)
        refs = {k: (v, None) for k, v in references_from_rig(rig_a).items()}
        calib_doc = rig_a.extra
    else:
        ref, calib_doc, cm = read_reference(camera_path)
        refs = {"camera": (ref, cm)}
    missing = [k for k in refs if not inputs.get(k)]
    if missing:
        raise ValueError(f"no images given for {', '.join(missing)}")
    extra = [k for k in inputs if k not in refs]
    if extra:
        raise ValueError(f"images given for unknown camera(s) {', '.join(extra)} (have: {', '.join(refs)})")
    if target_path is None:
        tp = None
        if isinstance(calib_doc, dict):
            from ..check.rig import parse_inputs_field

            ins = parse_inputs_field(calib_doc.get("inputs"))
            if ins is not None and isinstance(ins.get("target"), str):
                tp = ins["target"]
                # a relative path was relative to where the calibration ran; try the file's folder too
                near = Path(camera_path or rig_path).parent / tp
                if not Path(tp).is_file() and not Path(tp).is_absolute() and near.is_file():
                    tp = str(near)
        if tp is None or not Path(tp).is_file():
            raise ValueError("give --target (the calibration does not name a readable target file)")
        target_path = tp
    target = read_target(target_path)
    if target.kind != "rune":
        raise InputFileError(f"{target_path}: check needs a RUNE target")
    results, comps, recals, obs_all, paths_all, notes = {}, {}, {}, {}, {}, []
    for name, (ref, cm) in refs.items():
        obs, paths, nn, n_img = observations_for_check(inputs[name], target, ref.camera, jobs=jobs, progress=progress)
        if n_img == 0:
            raise InputFileError(f"no images found for {name} in " + ", ".join(map(str, inputs[name])))
        if obs.n_views and tuple(obs.image_size) != tuple(ref.camera.size):
            raise InputFileError(f"the {name} images are {obs.image_size[0]}x{obs.image_size[1]}, the calibration "
                                 f"is for {ref.camera.size[0]}x{ref.camera.size[1]}")
        notes += nn
        res, comp, recal = check_camera(ref, obs, target, paths, params, cameramodel=cm, recalibrate=recalibrate,
                                        relocalize=relocalize, jobs=jobs, n_images=n_img,
                                        designed_target=designed_target)
        results[name], obs_all[name], paths_all[name] = res, obs, paths
        if comp is not None:
            comps[name] = comp
        recals[name] = recal
    rig_check = None
    if rig_a is not None:
        from ..check.rig import check_rig_transforms

        ref0 = next(iter(refs.values()))[0]  # every camera of the rig saw the same sheet
        rig_points = ref0.target_points(target.points, target.sheet_size, designed=designed_target)[0]
        rig_check = check_rig_transforms(rig_a, obs_all, paths_all, rig_points, params)
    verdicts = [r.verdict for r in results.values()] + ([rig_check.verdict] if rig_check is not None else [])
    verdict = worst_verdict(verdicts)
    reasons = [f"{n}: {r}" if len(results) > 1 else r for n, res in results.items() for r in res.reasons]
    if rig_check is not None:
        reasons += [f"rig: {r}" for r in rig_check.reasons]
    text = "".join(summary_text(res, label=name if len(results) > 1 else "") for name, res in results.items())
    for name, comp in comps.items():
        s = _comparison_summary(comp)
        text += (f"  projection difference ({name}, calibration vs new photos, {s['fit']}): median "
                 f"{s['median_px']:.4f} px, 95% {s['p95_px']:.4f} px, max {s['max_px']:.4f} px"
                 + (f"; significant (95%) on {100 * s['fraction_significant_95']:.1f}% of the image"
                    if "fraction_significant_95" in s else "") + "\n")
    if rig_check is not None:
        text += rig_check.text() + "\n"
    text += "".join(f"  - {r}\n" for r in reasons)
    text += f"VERDICT: {verdict.upper()} (exit status {EXIT_CODES[verdict]})\n"
    doc = {
        "runecal": __version__, "format": "runecal-check-1", "verdict": verdict, "exit_code": EXIT_CODES[verdict],
        "reasons": reasons,
        "cameras": {n: {**result_to_dict(r), **({"projection_difference": _comparison_summary(comps[n])}
                                                 if n in comps else {})} for n, r in results.items()},
        "rig": None if rig_check is None else {**rig_check.to_dict(), "text": rig_check.text()},
        "notes": notes,
        "inputs": {"camera": camera_path, "rig": rig_path, "target": str(target_path),
                   "images": {k: list(v) for k, v in inputs.items()},
                   "command": " ".join(argv) if argv else None},
        "parameters": {"recalibrate": recalibrate, "relocalize": relocalize, "designed_target": designed_target},
        "exit_codes": dict(EXIT_CODES),
    }
    written: list[str] = []
    if report:
        written.append(str(write_report(report, results, doc, comps)))
    if json_out:
        from ..fileio import write_json

        write_json(json_out, doc)
        written.append(str(json_out))
    doc["time_s"] = time.perf_counter() - t0
    return CheckRun(verdict=verdict, exit_code=EXIT_CODES[verdict], results=results, rig=rig_check,
                    recalibrations=recals, summary=text, document=doc, notes=tuple(notes), written=tuple(written))
