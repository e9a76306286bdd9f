"""The chessboard path end to end: images -> corners -> runecal's calibration -> files and report.

Stages: 1. :func:`~runecal.chessboard.detect.detect_chessboard_files` (SB with the accuracy flag,
classic + ``cornerSubPix`` as fallback, canonical corner order); 2.
:func:`~runecal.chessboard.detect.chessboard_observations`; 3. the RUNE path's own
:func:`runecal.calibrate.calibrate` (Zhang, mrcal refinement, k-sigma rejection, covariance),
without its re-localisation stage (that re-measures RUNE dots; chessboard corners are already
refined by the detector); 4. its writers (camera.yaml / .json / .cameramodel) and HTML report.
Stereo pairs go on to :func:`runecal.stereo.calibrate_rig` seeded with the two mono results.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence


from ..errors import CalibrationError, DetectionError
from .detect import (ChessboardDetection, ChessboardParams, board_target, chessboard_observations,
                     detect_chessboard_files)

__all__ = ["detections_summary", "calibrate_chessboard", "calibrate_chessboard_stereo", "square_note"]


def square_note(target) -> str:
    """The sentence every output carries about the length unit."""
    if target.meta.get("square_unit") == "square":
        return ("square size not given: unit length = 1 square (translations and baseline are in squares, "
                "not mm); intrinsics are unaffected")
    return f"square size {target.square:g} mm"


def detections_summary(dets: Sequence[ChessboardDetection]) -> str:
    """One line per image: found or why not, detector, order decision, sharpness."""
    lines = []
    for d in dets:
        if d:
            lines.append(f"  {d.name}: {len(d.corners)} corners ({d.method}{', reversed to canonical order' if d.reversed else ''}"
                         f"{', ORDER AMBIGUOUS' if d.order_ambiguous else ''}), spacing >= {d.spacing_px:.1f} px, "
                         f"parity contrast {d.parity_contrast:.0f}, edge width {d.sharpness_px:.2f} px")
        else:
            lines.append(f"  {d.name}: not found ({d.reason})")
    n = sum(bool(d) for d in dets)
    return f"chessboard found in {n}/{len(dets)} images\n" + "\n".join(lines) + "\n"


def _list(inputs: Sequence[str]) -> list[str]:
    from ..detect.pipeline import list_images

    files = list_images(list(inputs))
    if not files:
        raise ValueError("no images found in " + ", ".join(map(str, inputs)))
    return files


def _mono(files, target, det_params, model, k_sigma):
    from ..calibrate import CalibrationParams, calibrate

    dets = detect_chessboard_files(files, target.corners_shape, det_params)
    found = [d for d in dets if d]
    if not found:
        raise DetectionError(f"no {target.corners_shape[0]}x{target.corners_shape[1]} chessboard found in any of "
                             f"{len(dets)} images ({dets[0].reason})")
    obs = chessboard_observations(found)
    params = CalibrationParams(model=model, k_sigma=k_sigma, max_iterations=0)
    from ..calibrate.checks import session_degeneracy
    from ..errors import DegenerateSessionError

    why = session_degeneracy(obs, target.points)
    if why:
        raise DegenerateSessionError(f"degenerate session: {why}")
    return dets, obs, calibrate(obs, target.points, params)


def calibrate_chessboard(inputs: Sequence[str], board: str, square: str | None, output: str | None,
                         model: str = "opencv5", k_sigma: float = 4.0,
                         det_params: ChessboardParams = ChessboardParams(), report: str | None = None,
                         argv: list[str] | None = None) -> dict:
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

    Returns
    -------
    dict with ``result`` (CalibrationResult), ``detections``, ``target``, ``summary`` (str),
    ``notes`` (list of str), ``written`` (list of str), ``timings_s``.

    Raises
    ------
    DetectionError
        If no image shows the board.
    CalibrationError
        If the calibration cannot be done (too few views, ...).
    """
    from ..calibrate.export import write_outputs
    from ..calibrate.report import summary_text, write_report

    target = board_target(board, square)
    t0 = time.perf_counter()
    files = _list(inputs)
    dets, obs, result = _mono(files, target, det_params, model, k_sigma)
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
            out = write_outputs(result, output, inputs=inputs_rec, output_set=oset)
            written += list(out["written"])
        if report:
            written.append(str(oset.add_folder(report, lambda d: write_report(
                result, d, title="runecal chessboard calibration"))))
        oset.commit()
    summary = detections_summary(dets) + summary_text(result)
    return {"result": result, "detections": dets, "target": target, "summary": summary, "notes": notes,
            "written": written, "timings_s": {"total": t_det_cal}, "observations": obs}


def calibrate_chessboard_stereo(left: Sequence[str], right: Sequence[str], board: str, square: str | None,
                                output: str | None, model: str = "opencv5", k_sigma: float = 4.0,
                                det_params: ChessboardParams = ChessboardParams(),
                                fix_intrinsics: bool = False, report: str | None = None,
                                argv: list[str] | None = None) -> dict:
    """Stereo rig calibration from chessboard image pairs.

    Each camera is first calibrated alone (:func:`calibrate_chessboard`'s stages); the rig is
    then solved jointly by :func:`runecal.stereo.calibrate_rig` (intrinsics free, seeded by the
    mono results, or fixed to them with ``fix_intrinsics``). The canonical corner order makes
    the corner indices of the two images of a pair refer to the same physical corners even
    when one camera falls back to the classic detector.

    Returns
    -------
    dict with ``rig_result`` (RigResult), ``mono`` (left, right CalibrationResult),
    ``detections`` (left, right lists), ``pairs``, ``summary``, ``notes``, ``written``.

    Raises
    ------
    CalibrationError
        If the rig solve fails.
    """
    from ..stereo import RigObservations, RigParams, calibrate_rig, pair_paths, write_rig

    target = board_target(board, square)
    pairs, unpaired = pair_paths(_list(left), _list(right))
    if not pairs:
        raise ValueError("no left/right image pairs (pair by file name or give equally many images per camera)")
    lf, rf = [p[0] for p in pairs], [p[1] for p in pairs]
    dl, ol, rl = _mono(lf, target, det_params, model, k_sigma)
    dr, or_, rr = _mono(rf, target, det_params, model, k_sigma)
    # rig observations over all pairs (a camera that missed the board keeps an empty view)
    obs_l = chessboard_observations(dl)
    obs_r = chessboard_observations(dr)
    from ..calibrate.checks import rig_degeneracy

    why = rig_degeneracy(obs_l, obs_r)
    if why:
        from ..errors import DegenerateSessionError

        raise DegenerateSessionError(f"degenerate rig: {why}")
    rig_obs = RigObservations.from_mono(obs_l, obs_r, names=[f"{a}|{b}" for a, b in pairs])
    amb = [p for p, a, b in zip(pairs, dl, dr) if (a and a.order_ambiguous) or (b and b.order_ambiguous)]
    notes = [square_note(target)] + [f"unpaired image: {u}" for u in unpaired]
    if amb:
        notes.append(f"{len(amb)} pair(s) with an ambiguous corner order (board with cols + rows even): OpenCV's "
                     "order kept; a 180-degree mismatch shows up as a rejected pair")
    rp = RigParams(fix_intrinsics_left=fix_intrinsics, fix_intrinsics_right=fix_intrinsics, reject_k=k_sigma)
    res = calibrate_rig(rig_obs, target.points, rl.camera, rr.camera, rp)
    if not res:
        raise CalibrationError(f"stereo calibration failed: {res.reason}")
    written: list[str] = []
    if output:
        extra = {"board": f"{target.corners_shape[0]}x{target.corners_shape[1]}", "square": float(target.square),
                 "square_unit": str(target.meta.get("square_unit")),
                 "rms_per_point_px": res.rms_per_point_px, "rms_per_coordinate_px": res.rms_per_coordinate_px,
                 "epipolar_rms_px": res.epipolar_rms_px, "baseline": res.baseline_mm,
                 "sigma_baseline": res.sigma_baseline_mm, "fix_intrinsics": int(fix_intrinsics),
                 "command": " ".join(argv or [])}
        write_rig(output, res.rig, extra=extra)
        written.append(str(output))
    if report:
        from ..calibrate.report import write_report

        base = Path(report)
        written.append(str(write_report(rl, base / "left", title="runecal chessboard calibration (left)")))
        written.append(str(write_report(rr, base / "right", title="runecal chessboard calibration (right)")))
    unit = "squares" if target.meta.get("square_unit") == "square" else "mm"
    summary = ("left:  " + detections_summary(dl) + "right: " + detections_summary(dr)
               + f"mono RMS per point: left {rl.rms_per_point_px:.4f} px, right {rr.rms_per_point_px:.4f} px\n"
               + f"stereo ({'intrinsics fixed' if fix_intrinsics else 'intrinsics free'}): "
               + res.summary().replace(" mm", f" {unit}") + "\n")
    return {"rig_result": res, "mono": (rl, rr), "detections": (dl, dr), "pairs": pairs, "target": target,
            "summary": summary, "notes": notes, "written": written}
