"""Calibrate a camera (or a stereo rig) from photos of a plain chessboard.

    runecal chessboard --board 9x6 [--square 25mm] IMAGES_OR_DIRS... -o camera.yaml
                       [--model opencv4|opencv5|opencv8|opencv12|splined] [--k-sigma K]
                       [--detector auto|classic|sb] [--report DIR] [--export ros|kalibr]
                       [--camera-name NAME] [--focal F] [-j N] [--quiet]
    runecal chessboard --target chessboard.json IMAGES_OR_DIRS... -o camera.yaml ...
    runecal chessboard --board 9x6 [--square 25mm] --left L... --right R... -o rig.yaml
                       [--fix-intrinsics [CAM1 CAM2]] [--report DIR] [--export ros|kalibr]

Corners (default --detector auto): OpenCV's classic findChessboardCorners + cornerSubPix with
the window sized from the corner spacing (half-window min(5, 0.45 x spacing) px, so that it
never reaches the neighbouring corners), the more accurate corners on our benchmark
(reports/chessboard_real.md); findChessboardCornersSB with CALIB_CB_ACCURACY where the classic
detector finds nothing. The output says, per image, which detector and window were used.
Corner 0 is put next to the black corner square when the board's colours decide it
(cols + rows odd, e.g. 9x6); on a board with cols + rows even OpenCV's order is kept and the
output says so.

Then the RUNE path's machinery: Zhang initialisation, mrcal refinement, k-sigma rejection of
corners and views (with a warning when the rejected corners cluster in the image's outer ring
or on the board's outer rows and columns: a systematic misfit, not noise), parameter sigmas;
camera.yaml (OpenCV FileStorage with rms_per_point_px = OpenCV's RMS, rms_per_coordinate_px =
mrcal's = per point / sqrt 2, sigma_<param>), camera.json and camera.cameramodel next to it;
--export ros / kalibr as in `runecal calibrate` (exact or refused: Kalibr needs --model
opencv4). With --left/--right the pairs (matched by file name, else by order) are calibrated
jointly into rig.yaml after a mono calibration of each camera, with runecal stereo's report
and exports.

--target: the chessboard JSON `runecal target chessboard` writes (its frame and squares, mm).
--square: the printed square size (25mm, 2.5cm, 1in; a bare number is mm). Without it the
unit length is one square: intrinsics are the same as with it (the board geometry has the
same shape in either unit), translations and the baseline are in squares and every output
says so (no *_mm key holds squares).

Files: no output may be an input image; an existing camera.json beside -o that is not a
runecal calibration is kept unless --force; earlier outputs are replaced together, only when
the run succeeds. Images above --max-pixels are refused from their header; an image smaller
than 8 x 8 pixels is refused with its size.
"""

from __future__ import annotations

import argparse

from . import add_jobs_argument, resolve_jobs

HELP = "calibrate a camera or stereo rig from chessboard photos (OpenCV corners, runecal's calibration)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..calibrate.solve import LENS_MODEL_CHOICES

    parser.add_argument("inputs", nargs="*", metavar="IMAGES_OR_DIRS", help="images or folders (mono)")
    parser.add_argument("--board", default=None, help="inner corners COLSxROWS, e.g. 9x6")
    parser.add_argument("--square", default=None, help="square size, e.g. 25mm (default: unit = 1 square)")
    parser.add_argument("--target", default=None, metavar="JSON",
                        help="chessboard target file from `runecal target chessboard` (instead of --board/--square)")
    parser.add_argument("-o", "--output", required=True, metavar="FILE",
                        help="camera file (mono, .yaml; camera.json and camera.cameramodel next to it) or rig "
                             "file (stereo, .yaml) to write")
    parser.add_argument("--left", nargs="+", default=None, metavar="L", help="left images/folders (stereo)")
    parser.add_argument("--right", nargs="+", default=None, metavar="R", help="right images/folders (stereo)")
    parser.add_argument("--model", default="opencv5", choices=LENS_MODEL_CHOICES,
                        help="lens model (default opencv5; opencv4: k1 k2 p1 p2, Kalibr's radtan)")
    parser.add_argument("--k-sigma", type=float, default=4.0,
                        help="corner rejection threshold in noise sigmas (default 4)")
    parser.add_argument("--detector", default="auto", choices=("auto", "classic", "sb"),
                        help="auto (default): classic + cornerSubPix, SB where it finds nothing")
    parser.add_argument("--focal", type=float, default=None, help="approximate focal length, pixels")
    parser.add_argument("--fix-intrinsics", nargs="*", metavar="CAM", default=None,
                        help="stereo: hold the intrinsics fixed in the rig solve: at the two camera files given "
                             "(CAM1 CAM2, as runecal stereo), or with no file at each camera's mono calibration")
    parser.add_argument("--report", metavar="DIR", default=None, help="write an HTML report into this folder")
    parser.add_argument("--export", action="append", choices=("ros", "kalibr"), default=[],
                        help="also write ROS camera_info / Kalibr camchain YAML (repeatable; refused when the "
                             "format cannot hold the lens model exactly)")
    parser.add_argument("--camera-name", default=None, metavar="NAME",
                        help="mono: ROS camera_name (letters, digits, _; default: the -o file stem)")
    add_jobs_argument(parser, "worker processes (corner detection)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    from ..fileio import add_force_argument
    from ..imageio import add_max_pixels_argument

    add_max_pixels_argument(parser)
    add_force_argument(parser)


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from ..chessboard import ChessboardParams, parse_board, parse_square
    from ..workflows.chessboard import chessboard_target, run_chessboard, run_chessboard_stereo

    if args.board is None and args.target is None:
        raise ValueError("give --board COLSxROWS (and --square) or --target chessboard.json")
    if args.board is not None:
        parse_board(args.board)
    parse_square(args.square)
    if not args.k_sigma > 0:
        raise ValueError(f"--k-sigma must be > 0, got {args.k_sigma}")
    if args.focal is not None and not args.focal > 0:
        raise ValueError(f"--focal must be > 0 pixels, got {args.focal}")
    jobs = resolve_jobs(args.jobs)
    stereo = args.left is not None or args.right is not None
    if stereo and (args.left is None or args.right is None):
        raise ValueError("stereo needs both --left and --right")
    if stereo and args.inputs:
        raise ValueError("give either IMAGES (mono) or --left/--right (stereo), not both")
    if not stereo and not args.inputs:
        raise ValueError("no images given (IMAGES_OR_DIRS, or --left/--right for a stereo rig)")
    if Path(args.output).suffix.lower() not in (".yaml", ".yml", ".xml"):
        raise ValueError(f"-o must name a .yaml (or .xml) file, got {args.output}")
    from ..calibrate.export import CALIBRATION_FORMAT, model_export_refusal, output_paths, ros_camera_name
    from ..fileio import check_outputs, check_replaceable, input_files
    from ..imageio import set_max_pixels

    exports = tuple(dict.fromkeys(args.export))
    for e in exports:
        why = model_export_refusal(args.model, e)
        if why:
            raise ValueError(why)
    if args.camera_name is not None:
        ros_camera_name(args.camera_name)
    target = chessboard_target(args.board, args.square, args.target)
    set_max_pixels(args.max_pixels)
    if args.fix_intrinsics is not None and not stereo:
        raise ValueError("--fix-intrinsics is for a stereo rig (--left/--right)")
    images = list(args.inputs) + list(args.left or []) + list(args.right or [])
    if stereo:
        stem = Path(args.output).with_suffix("")
        outs = [Path(args.output), Path(f"{stem}_kalibr_camchain.yaml"), Path(f"{stem}_ros") / "left.yaml",
                Path(f"{stem}_ros") / "right.yaml"]
    else:
        outs = output_paths(args.output, exports)
    check_outputs(outs, input_files(images + [args.target] + list(args.fix_intrinsics or [])))
    if not stereo:
        check_replaceable(outs[1], [CALIBRATION_FORMAT], args.force, what="calibration")
    det = ChessboardParams(method=args.detector)
    argv = ["runecal", "chessboard"] + sys.argv[2:]
    common = dict(model=args.model, k_sigma=args.k_sigma, det_params=det, report=args.report, argv=argv,
                  target=target, jobs=jobs, progress=not args.quiet, exports=exports, focal=args.focal)
    if stereo:
        fix = args.fix_intrinsics
        if fix is not None and len(fix) not in (0, 2):
            raise ValueError(f"--fix-intrinsics takes two camera files (left, right) or none, got {len(fix)}")
        out = run_chessboard_stereo(args.left, args.right, None, None, args.output,
                                    fix_intrinsics=tuple(fix) if fix else fix is not None, **common)
    else:
        out = run_chessboard(args.inputs, None, None, args.output, camera_name=args.camera_name, **common)
        from ..calibrate.export import splined_note

        note = splined_note(out.result)
        if note:
            print(f"runecal chessboard: {note}", file=sys.stderr)
    print(out.summary, end="")
    for n in out.notes:
        print(f"note: {n}")
    if not stereo:
        print(out.weights.text())
    print("wrote " + ", ".join(out.written))
    return 0
