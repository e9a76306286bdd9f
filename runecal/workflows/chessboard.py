"""The chessboard workflows: images -> corners -> runecal's calibration -> files and report.

Stages: 1. :func:`runecal.chessboard.detect_chessboard_files` (classic + ``cornerSubPix``, SB
with the accuracy flag where it finds nothing, canonical corner order); 2.
:func:`runecal.chessboard.chessboard_observations` (:class:`~runecal.observations.Observations`
without detection evidence); 3. the RUNE path's own :func:`runecal.calibrate.calibrate` (Zhang,
mrcal refinement, k-sigma rejection, covariance), without its re-localisation stage (that
re-measures RUNE dots; chessboard corners are already refined by the detector); 4. its writers
(camera.yaml / .json / .cameramodel) and HTML report (:func:`run_chessboard`). Stereo pairs go
on to :func:`runecal.stereo.calibrate_rig` seeded with the two mono results and ``runecal
stereo``'s writers (:func:`run_chessboard_stereo`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..chessboard import (ChessboardDetection, ChessboardParams, board_target, chessboard_observations,
                          detect_chessboard_files)
from ..errors import CalibrationError, DetectionError, InputFileError
from ..observations import Observations, WeightSummary

__all__ = ["ChessboardRun", "ChessboardStereoRun", "run_chessboard", "run_chessboard_stereo", "detections_summary",
           "square_note", "chessboard_target", "with_rejection_warnings"]


@dataclass(frozen=True)
class ChessboardRun:
    """What one mono chessboard calibration run did.

    Attributes
    ----------
    result : CalibrationResult
    observations : Observations
        The corners of the images where the board was found (no detection evidence: NaN / -1).
    detections : tuple of ChessboardDetection
        One per image, found or not (with the reason).
    target : Target
        The chessboard (its length unit in ``meta["square_unit"]``).
    weights : WeightSummary
        Corners the robust stage down-weighted or rejected.
    summary : str
    notes : tuple of str
    written : tuple of str
    timings_s : mapping str -> float, seconds
        ``total``.
    """

    result: Any
    observations: Observations
    detections: tuple
    target: Any
    weights: WeightSummary
    summary: str
    notes: tuple
    written: tuple
    timings_s: Mapping[str, float]


@dataclass(frozen=True)
class ChessboardStereoRun:
    """What one stereo chessboard calibration run did.

    Attributes
    ----------
    result : RigResult
    observations : RigObservations
    mono : (CalibrationResult or None, CalibrationResult or None)
        Each camera's mono calibration (None with given camera files).
    detections : (tuple, tuple) of ChessboardDetection
        Left and right, one per paired image.
    pairs : tuple of (str, str)
    target : Target
    rectification : Rectification or None
    summary : str
    notes : tuple of str
    written : tuple of str
    """

    result: Any
    observations: Any
    mono: tuple
    detections: tuple
    pairs: tuple
    target: Any
    rectification: Any
    summary: str
    notes: tuple
    written: tuple


def square_note(target) -> str:
    """The sentence every output carries about the length unit."""
    if target.meta.get("square_unit") == "square":
        return ("square size not given: unit length = 1 square (translations and baseline are in squares, "
                "not mm); intrinsics are unaffected")
    return f"square size {target.square:g} mm"


def detections_summary(dets: Sequence[ChessboardDetection]) -> str:
    """Which detector found each board (with its ``cornerSubPix`` window), the corner order
    decision, corner spacing and edge width; or why nothing was found."""
    lines = []
    for d in dets:
        if d:
            how = (f"classic + cornerSubPix, half-window {d.subpix_window} px" if d.method == "classic"
                   else "SB detector, CALIB_CB_ACCURACY")
            order = ("corner order undecidable (symmetric board): OpenCV's kept" if d.order_ambiguous else
                     f"corner 0 at the black corner square (black/white contrast {d.parity_contrast:.0f} grey levels"
                     f"{', order turned 180 deg' if d.reversed else ''})")
            lines.append(f"  {Path(d.name).name}: {len(d.corners)} corners ({how}); {order}; corner spacing >= "
                         f"{d.spacing_px:.1f} px, edge width {d.sharpness_px:.2f} px")
        else:
            lines.append(f"  {Path(d.name).name}: not found ({d.reason})")
    n = sum(bool(d) for d in dets)
    n_cl = sum(bool(d) and d.method == "classic" for d in dets)
    return (f"chessboard found in {n}/{len(dets)} images ({n_cl} by findChessboardCorners + cornerSubPix with the "
            f"window sized from the corner spacing, {n - n_cl} by findChessboardCornersSB)\n"
            + "\n".join(lines) + "\n")


def _list(inputs: Sequence[str]) -> list[str]:
    from .files import list_images

    files = list_images(list(inputs))
    if not files:
        raise InputFileError("no images found in " + ", ".join(map(str, inputs)))
    return files


def chessboard_target(board: str | None = None, square: str | None = None, target=None):
    """The chessboard :class:`~runecal.targets.model.Target` of a run.

    ``target`` (a Target, or the path of the JSON ``runecal target chessboard`` writes) gives
    the board exactly as printed (its frame, mm); otherwise ``board``/``square`` describe it
    (:func:`~runecal.chessboard.detect.board_target`). With both, ``board`` must agree with the
    file's inner corners.

    Raises
    ------
    ValueError
        Neither given, or ``board`` disagreeing with the target file.
    TargetFileError
        A target file that is not a chessboard.
    """
    from ..chessboard import parse_board
    from ..errors import TargetFileError

    if target is None:
        if board is None:
            raise ValueError("give --board COLSxROWS or --target chessboard.json")
        return board_target(board, square)
    path = None
    if not hasattr(target, "kind"):
        from ..targets.model import read_target

        path, target = str(target), read_target(target)
    if target.kind != "chessboard":
        raise TargetFileError(f"{path or target.name}: not a chessboard target (a {target.kind} target: "
                              "use `runecal calibrate` for RUNE targets)")
    if board is not None and parse_board(board) != tuple(target.corners_shape):
        c, r = target.corners_shape
        raise ValueError(f"--board {board} disagrees with the target file's {c}x{r} inner corners")
    if square is not None:
        raise ValueError("--square is given by the target file (its squares are in mm): drop --square")
    meta = dict(target.meta)
    meta.setdefault("square_unit", "mm")  # a target file's lengths are mm
    import dataclasses

    return dataclasses.replace(target, meta=meta)


def _mono(files, target, det_params, model, k_sigma, jobs=1, progress=False, focal=None):
    from ..calibrate import CalibrationParams, calibrate

    dets = detect_chessboard_files(files, target.corners_shape, det_params, jobs=jobs, progress=progress)
    found = [d for d in dets if d]
    if not found:
        raise DetectionError(f"no {target.corners_shape[0]}x{target.corners_shape[1]} chessboard found in any of "
                             f"{len(dets)} images ({dets[0].reason})")
    obs = chessboard_observations(found)
    params = CalibrationParams(model=model, k_sigma=k_sigma, max_iterations=0, focal=focal)
    from ..calibrate.checks import session_degeneracy
    from ..errors import DegenerateSessionError

    why = session_degeneracy(obs, target.points, focal_given=focal is not None)
    if why:
        raise DegenerateSessionError(f"degenerate session: {why}")
    if progress:
        from .mono import status_line

        status_line(f"chessboard: solving ({obs.n_views} views, {model})", progress)
    try:
        result = calibrate(obs, target.points, params, sheet_size=target.sheet_size)
    finally:
        if progress:
            status_line("", progress)
    return dets, obs, with_rejection_warnings(result, target.points)


def with_rejection_warnings(result, points):
    """``result`` with a warning for each region where its rejected points cluster
    (:mod:`runecal.calibrate.rejections`)."""
    import dataclasses

    from ..calibrate.rejections import rejection_cluster_warnings

    extra = rejection_cluster_warnings(result, points)
    return dataclasses.replace(result, warnings=tuple(result.warnings) + tuple(extra)) if extra else result


def run_chessboard(inputs: Sequence[str], board: str | None, square: str | None, output: str | None,
                   model: str = "opencv5", k_sigma: float = 4.0,
                   det_params: ChessboardParams = ChessboardParams(), report: str | None = None,
                   argv: list[str] | None = None, target=None, jobs: int = 1, progress: bool = False,
                   exports: tuple[str, ...] = (), camera_name: str | None = None,
                   focal: float | None = None) -> ChessboardRun:
    """Mono calibration from chessboard images (the ``runecal chessboard`` pipeline).

    Parameters
    ----------
    inputs : sequence of str
        Image files and folders.
    board, square : str
        ``"9x6"`` inner corners; ``"25mm"`` or None (unit = 1 square).
    output : str or None
        camera.yaml to write (with camera.json and camera.cameramodel next to it); None writes
        nothing.
    model : str
        Lens model, as for ``runecal calibrate``.
    k_sigma : float
        Corner rejection threshold in noise sigmas.
    det_params : ChessboardParams
    report : str, optional
        Folder for the HTML report.
    target : Target or path, optional
        The chessboard as ``runecal target chessboard`` wrote it (instead of board/square).
    jobs : int
        Worker processes for the corner detection.
    progress : bool
        Progress on stderr when it is a terminal.
    exports : tuple of {"ros", "kalibr"}
        As for ``runecal calibrate`` (exact or refused, :mod:`runecal.calibrate.export`).
    camera_name : str, optional
        ROS camera_name.
    focal : float, optional, pixels
        Approximate focal length (skips Zhang's closed form).

    Returns
    -------
    ChessboardRun

    Raises
    ------
    InputFileError
        If a path does not exist or the inputs hold no images.
    DetectionError
        If no image shows the board.
    CalibrationError
        If the calibration cannot be done (too few views, ...).
    """
    from ..calibrate.export import model_export_refusal, write_outputs
    from ..calibrate.report import summary_text, write_report

    for e in exports:
        why = model_export_refusal(model, e)
        if why:
            raise ValueError(why)
    target = chessboard_target(board, square, target)
    t0 = time.perf_counter()
    files = _list(inputs)
    dets, obs, result = _mono(files, target, det_params, model, k_sigma, jobs=jobs, progress=progress, focal=focal)
    t_det_cal = time.perf_counter() - t0
    notes = [square_note(target)] + [f"{d.name}: {d.reason}" for d in dets if not d]
    if any(d.order_ambiguous for d in dets if d):
        notes.append("corner order is ambiguous for this board (cols + rows even, or square): OpenCV's order kept; "
                     "harmless for mono, check stereo pairs")
    from ..calibrate.checks import solution_degeneracy
    from ..errors import DegenerateSessionError
    from ..fileio import OutputSet

    why = solution_degeneracy(result.sigma, result.camera)
    if why:
        raise DegenerateSessionError(f"degenerate session: {why}")
    written: list[str] = []
    # camera files and report are one output set: renamed together, only when all are written
    with OutputSet() as oset:
        if output:
            inputs_rec = {"argv": argv or [], "board": f"{target.corners_shape[0]}x{target.corners_shape[1]}",
                          "square": target.square, "square_unit": target.meta.get("square_unit"),
                          "images": files, "detections": [d.to_dict() for d in dets], "notes": notes}
            out = write_outputs(result, output, exports=tuple(exports), inputs=inputs_rec, output_set=oset,
                                camera_name=camera_name)
            written += list(out["written"])
        if report:
            written.append(str(oset.add_folder(report, lambda d: write_report(
                result, d, title="runecal chessboard calibration"))))
        oset.commit()
    if target.meta.get("square_unit") == "square":  # lengths in squares are never under a key named *_mm
        for w in written:
            if Path(w).suffix.lower() in (".yaml", ".yml", ".json"):
                _mm_keys_to_squares(Path(w))
    summary = detections_summary(dets) + summary_text(
        result, points="corners", length_unit="squares" if target.meta.get("square_unit") == "square" else "mm")
    return ChessboardRun(result=result, observations=obs, detections=tuple(dets), target=target,
                         weights=result.observations.weight_summary(), summary=summary, notes=tuple(notes),
                         written=tuple(written), timings_s={"total": t_det_cal})


def _mm_keys_to_squares(path: Path) -> None:
    """Rename every ``*_mm`` key of a YAML (FileStorage) or JSON file to ``*_squares``, in place.

    For a board of unknown square size the lengths are in squares; the stereo writers name
    their length keys in mm.
    """
    import re

    text = path.read_text()
    if path.suffix.lower() == ".json":
        text = re.sub(r'"([A-Za-z0-9_]*?)_mm"(\s*:)', r'"\1_squares"\2', text)
    else:
        text = re.sub(r"(?m)^(\s*[A-Za-z0-9_]*?)_mm(\s*:)", r"\1_squares\2", text)
    from ..fileio import write_text

    write_text(path, text)


def run_chessboard_stereo(left: Sequence[str], right: Sequence[str], board: str | None, square: str | None,
                          output: str | None, model: str = "opencv5", k_sigma: float = 4.0,
                          det_params: ChessboardParams = ChessboardParams(),
                          fix_intrinsics: bool | tuple = False, report: str | None = None,
                          argv: list[str] | None = None, target=None, jobs: int = 1,
                          progress: bool = False, exports: tuple[str, ...] = (),
                          focal: float | None = None, alpha: float = 0.0) -> ChessboardStereoRun:
    """Stereo rig calibration from chessboard image pairs.

    Each camera is first calibrated alone (:func:`run_chessboard`'s stages); the rig is
    then solved jointly by :func:`runecal.stereo.calibrate_rig` (intrinsics free, seeded by the
    mono results, or fixed: ``fix_intrinsics=True`` holds them at the mono results,
    ``fix_intrinsics=(camera_left, camera_right)`` (Camera objects or camera files) at those
    cameras, without a mono calibration, as ``runecal stereo --fix-intrinsics CAM1 CAM2``). The
    canonical corner order makes
    the corner indices of the two images of a pair refer to the same physical corners even
    when one camera falls back to the SB detector. The outputs are ``runecal stereo``'s:
    rig.yaml (with rectification), its report (rig table with sigmas, per-pair table with the
    reasons of rejected pairs, epipolar errors, a rectified pair), and the ROS pair / Kalibr
    camchain exports (Kalibr needs ``opencv4``).

    Returns
    -------
    ChessboardStereoRun

    Raises
    ------
    InputFileError
        If a path does not exist, a camera holds no images, no left/right pairs are found, or a
        camera file is for another image size.
    CalibrationError
        If the rig solve fails.
    ValueError
        An export that cannot hold the model.
    """
    from dataclasses import asdict

    from ..calibrate.export import model_export_refusal
    from ..fileio import OutputSet
    from ..stereo import RigObservations, RigParams, calibrate_rig, pair_paths, write_rig
    from ..stereo.geometry import RectifyParams, rectify
    from ..stereo.results import rig_file_fields, summary_text as rig_summary

    for e in exports:
        if e not in ("ros", "kalibr"):
            raise ValueError(f"unknown export format {e!r} (have: ros, kalibr)")
        why = model_export_refusal(model, e) or ("--export ros: the stereo ROS pair needs an OpenCV model, "
                                                 "not splined" if model == "splined" and e == "ros" else "")
        if why:
            raise ValueError(why)
    target = chessboard_target(board, square, target)
    pairs, unpaired = pair_paths(_list(left), _list(right))
    if not pairs:
        raise InputFileError("no left/right image pairs (pair by file name or give equally many images per camera)")
    lf, rf = [p[0] for p in pairs], [p[1] for p in pairs]
    given = None
    if isinstance(fix_intrinsics, (tuple, list)):
        from ..camera import read_camera

        if len(fix_intrinsics) != 2:
            raise ValueError(f"fix_intrinsics needs two cameras (left, right), got {len(fix_intrinsics)}")
        given = tuple(c if hasattr(c, "K") else read_camera(c) for c in fix_intrinsics)
    if given is None:
        dl, ol, rl = _mono(lf, target, det_params, model, k_sigma, jobs=jobs, progress=progress, focal=focal)
        dr, or_, rr = _mono(rf, target, det_params, model, k_sigma, jobs=jobs, progress=progress, focal=focal)
        cam_l, cam_r = rl.camera, rr.camera
    else:
        dl = detect_chessboard_files(lf, target.corners_shape, det_params, jobs=jobs, progress=progress)
        dr = detect_chessboard_files(rf, target.corners_shape, det_params, jobs=jobs, progress=progress)
        rl = rr = None
        cam_l, cam_r = given
        for side, cam, d in (("left", cam_l, dl), ("right", cam_r, dr)):
            if tuple(cam.size) != tuple(d[0].image_size):
                raise InputFileError(f"the {side} camera file is for {cam.size[0]}x{cam.size[1]} images, the {side} "
                                     f"images are {d[0].image_size[0]}x{d[0].image_size[1]}")
    fixed = bool(fix_intrinsics) or given is not None
    # rig observations over all pairs (a camera that missed the board keeps an empty view)
    obs_l = chessboard_observations(dl)
    obs_r = chessboard_observations(dr)
    from ..calibrate.checks import rig_degeneracy

    why = rig_degeneracy(obs_l, obs_r)
    if why:
        from ..errors import DegenerateSessionError

        raise DegenerateSessionError(f"degenerate rig: {why}")
    names = [f"{Path(a).name}|{Path(b).name}" for a, b in pairs]
    rig_obs = RigObservations.from_mono(obs_l, obs_r, names=names)
    amb = [p for p, a, b in zip(pairs, dl, dr) if (a and a.order_ambiguous) or (b and b.order_ambiguous)]
    notes = [square_note(target)] + [f"unpaired image: {u}" for u in unpaired]
    notes += [f"{d.name}: {d.reason}" for d in list(dl) + list(dr) if not d]
    if amb:
        notes.append(f"{len(amb)} pair(s) with an ambiguous corner order (board with cols + rows even): OpenCV's "
                     "order kept; a 180-degree mismatch shows up as a rejected pair")
    rp = RigParams(fix_intrinsics_left=fixed, fix_intrinsics_right=fixed, reject_k=k_sigma)
    res = calibrate_rig(rig_obs, target.points, cam_l.replace(name="left", extra={}),
                        cam_r.replace(name="right", extra={}), rp)
    if not res:
        raise CalibrationError(f"stereo calibration failed: {res.reason}")
    for v in np.flatnonzero(~res.pair_used):
        notes.append(f"pair {rig_obs.names[v]} not used: {res.pair_reason[v]}")
    rig = res.rig
    rect_params = RectifyParams(alpha=alpha)
    rect = None
    if tuple(rig.camera_left.size) == tuple(rig.camera_right.size):
        rect = rectify(rig.camera_left, rig.camera_right, rig.rt_right_left, rect_params)
    squares = target.meta.get("square_unit") == "square"
    unit = "squares" if squares else "mm"

    def unit_keys(d: dict) -> dict:  # lengths in squares are never under a key named *_mm
        return {(k.replace("_mm", "_squares") if squares else k): v for k, v in d.items()}

    written: list[str] = []
    inputs = {"board": f"{target.corners_shape[0]}x{target.corners_shape[1]}", "square": float(target.square),
              "square_unit": str(target.meta.get("square_unit")), "left": lf, "right": rf,
              "command": " ".join(argv or [])}
    with OutputSet() as oset:
        if output:
            extra = unit_keys(rig_file_fields(res))
            extra.update({"length_unit": unit, "baseline": res.baseline_mm, "fix_intrinsics": int(fixed),
                          "board": inputs["board"], "square": inputs["square"], "square_unit": inputs["square_unit"],
                          "parameters": {"rig": asdict(rp), "rectify": asdict(rect_params), "model": model,
                                         "detector": det_params.method},
                          "inputs": inputs})
            def rig_writer(tmp):
                write_rig(tmp, rig, rect, extra=extra)
                if squares:
                    _mm_keys_to_squares(Path(tmp))

            written.append(str(oset.add(Path(output), rig_writer)))
            stem = Path(output).with_suffix("")
            # one mrcal model per camera (rt_cam_ref, left camera as reference), as runecal stereo
            from ..rig.files import cameramodel

            for name, cam, rt in (("left", rig.camera_left, np.zeros(6)), ("right", rig.camera_right,
                                                                          rig.rt_right_left)):
                def model_writer(tmp, cam=cam, rt=rt, name=name):
                    cameramodel(cam, rt).write(str(tmp), note=f"runecal chessboard stereo: {name} camera, "
                                                               f"extrinsics in {unit}")
                written.append(str(oset.add(Path(f"{stem}_mrcal") / f"{name}.cameramodel", model_writer)))
            if "ros" in exports:
                if rect is None:
                    raise ValueError("--export ros: the two cameras have different image sizes (no rectification)")
                from ..stereo.rig import ros_camera_info_pair

                tl, tr = ros_camera_info_pair(rig, rect)
                written.append(str(oset.add(Path(f"{stem}_ros") / "left.yaml", tl)))
                written.append(str(oset.add(Path(f"{stem}_ros") / "right.yaml", tr)))
            if "kalibr" in exports:
                from ..stereo.rig import kalibr_camchain

                text, _ = kalibr_camchain(rig)
                written.append(str(oset.add(Path(f"{stem}_kalibr_camchain.yaml"), text)))
        if report:
            from ..stereo.report import write_report as stereo_report

            def report_writer(d):
                index = stereo_report(d, res, rig_obs, rect, pairs=pairs, mono=(rl, rr),
                                      inputs=inputs, title="runecal chessboard stereo calibration")
                if squares:
                    for f in Path(d).glob("*.json"):
                        _mm_keys_to_squares(f)
                return index

            written.append(str(oset.add_folder(report, report_writer)))
        oset.commit()
    text = rig_summary(res, rig_obs)
    if squares:
        text = text.replace(" mm", " squares").replace(", mm:", ", squares:")
    summary = ("left:  " + detections_summary(dl) + "right: " + detections_summary(dr)
               + (f"mono RMS per point: left {rl.rms_per_point_px:.4f} px, right {rr.rms_per_point_px:.4f} px\n"
                  if given is None else "intrinsics from the given camera files\n")
               + f"stereo ({'intrinsics fixed' if fixed else 'intrinsics free'}), lengths in {unit}:\n"
               + text)
    for side, m in (("left", rl), ("right", rr)) if given is None else ():
        notes += [f"{side}: {w}" for w in m.warnings]
    return ChessboardStereoRun(result=res, observations=rig_obs, mono=(rl, rr), detections=(tuple(dl), tuple(dr)),
                               pairs=tuple(pairs), target=target, rectification=rect, summary=summary,
                               notes=tuple(notes), written=tuple(written))
