"""End to end: images (or detections.json) -> observations -> calibration -> files and report.

The thin ``runecal calibrate`` and ``runecal demo`` commands call :func:`calibrate_inputs` /
:func:`calibrate_detections`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import CalibrationError, InputFileError
from .observations import Observations, observations_from_detections
from .solve import CalibrationParams, CalibrationResult, calibrate

__all__ = ["observations_from_image_detections", "calibrate_detections", "calibrate_inputs"]


def observations_from_image_detections(dets: Sequence, target) -> tuple[Observations, list[str], list[str]]:
    """Observations from ``runecal.detect`` results (one per image).

    Returns
    -------
    observations : Observations
        Only images where the target was found.
    paths : list of str
        Their paths, in the same order.
    notes : list of str
        One line per image left out, with the detector's reason.
    """
    pi, qs, qe, names, notes, sizes = [], [], [], [], [], set()
    for d in dets:
        b = getattr(d, "board", None)
        if not d or b is None or len(b) == 0:
            notes.append(f"{d.path}: no target found ({d.reason or 'no dots'})")
            continue
        ok = np.all(np.isfinite(b.xy), axis=1)
        idx = np.asarray(b.point_index)[ok]
        _, first = np.unique(idx, return_index=True)
        pi.append(idx[first])
        qs.append(np.asarray(b.xy)[ok][first])
        qe.append(np.asarray(b.xy_ellipse)[ok][first])
        names.append(d.path)
        sizes.add(tuple(d.size))
    if not names:
        raise CalibrationError("the target was found in no image" + (f" ({notes[0]})" if notes else ""))
    if len(sizes) > 1:
        raise InputFileError(f"images of one calibration must share one size, got {sorted(sizes)}")
    obs = Observations(point_index=tuple(pi), q=tuple(qs), image_size=sizes.pop(), names=tuple(names),
                       q_ellipse=tuple(qe))
    return obs, names, notes


def calibrate_detections(obs: Observations, target, params: CalibrationParams, image_paths: Sequence[str] | None,
                         jobs: int = 1) -> tuple[CalibrationResult, list[str]]:
    """Calibrate, with the image re-localisation loop when the images are readable."""
    notes: list[str] = []
    reloc = None
    if params.max_iterations > 0:
        if image_paths is not None and all(Path(p).is_file() for p in image_paths):
            from .relocalize import image_relocalizer

            reloc = image_relocalizer(list(image_paths), target, obs, jobs=jobs)
        else:
            notes.append("images not readable: re-localisation loop skipped (calibrated on the detected centres)")
    return calibrate(obs, target.points, params, relocalize=reloc), notes


def calibrate_inputs(inputs: Sequence[str], target_path: str, output: str, model: str = "opencv5",
                     iterations: int = 5, focal: float | None = None, jobs: int = 1, k_sigma: float = 4.0,
                     report: str | None = None, exports: tuple[str, ...] = (), progress: bool = True,
                     argv: list[str] | None = None, truth=None) -> dict:
    """The ``runecal calibrate`` pipeline.

    Returns
    -------
    dict with ``result`` (CalibrationResult), ``summary`` (str), ``notes`` (list of str),
    ``written`` (list of paths) and ``timings_s`` (dict).
    """
    from ..targets.model import read_target
    from .export import write_outputs
    from .report import summary_text, write_report

    target = read_target(target_path)
    if target.kind != "rune":
        raise InputFileError(f"{target_path}: calibrate needs a RUNE target (use `runecal chessboard` for chessboards)")
    params = CalibrationParams(model=model, max_iterations=iterations, focal=focal, k_sigma=k_sigma)
    t0 = time.perf_counter()
    jsons = [p for p in inputs if str(p).lower().endswith(".json")]
    notes: list[str] = []
    if jsons:
        if len(jsons) != len(inputs) or len(jsons) > 1:
            raise ValueError("give either one detections.json or images/folders, not both")
        from ..detect.io import read_detections

        d = read_detections(jsons[0])
        obs = observations_from_detections(d, target)
        keep = [v for v in range(obs.n_views) if len(obs.q[v])]
        notes += [f"{obs.names[v]}: no target dots in detections" for v in range(obs.n_views) if not len(obs.q[v])]
        obs = obs.select([np.ones(len(a), bool) for a in obs.q], views=keep)
        base = Path(jsons[0]).parent
        paths = [p if Path(p).is_absolute() or Path(p).is_file() else str(base / p) for p in obs.names]
    else:
        from ..detect.pipeline import detect_paths, list_images

        files = list_images(list(inputs))
        if not files:
            raise InputFileError("no images found in " + ", ".join(map(str, inputs)))
        dets = detect_paths(files, target, camera=None, focal=focal, jobs=jobs, progress=progress)
        obs, paths, n2 = observations_from_image_detections(dets, target)
        notes += n2
    t_det = time.perf_counter() - t0
    result, n3 = calibrate_detections(obs, target, params, paths, jobs=jobs)
    notes += n3
    t_cal = time.perf_counter() - t0 - t_det
    inputs_rec = {"argv": argv or [], "target": str(target_path), "images": list(paths), "notes": notes}
    out = write_outputs(result, output, exports=exports, inputs=inputs_rec)
    notes += [f"--export {k} skipped: {v}" for k, v in out["skipped"].items()]
    written = list(out["written"])
    if report:
        written.append(str(write_report(result, report, truth=truth)))
    return {"result": result, "summary": summary_text(result, truth), "notes": notes, "written": written,
            "timings_s": {"detect": t_det, "calibrate": t_cal, "total": time.perf_counter() - t0},
            "observations": obs, "target": target}
