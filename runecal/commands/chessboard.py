"""Calibrate a camera (or a stereo rig) from photos of a plain chessboard.

    runecal chessboard --board 9x6 [--square 25mm] IMAGES_OR_DIRS... -o camera.yaml
                       [--model opencv5|opencv8|opencv12|splined] [--k-sigma K]
                       [--detector auto|sb|classic] [--report DIR]
    runecal chessboard --board 9x6 [--square 25mm] --left L... --right R... -o rig.yaml
                       [--fix-intrinsics] [--report DIR]

Corners: OpenCV's findChessboardCornersSB with CALIB_CB_ACCURACY, falling back to the classic
findChessboardCorners + cornerSubPix (window from the corner spacing). Corner 0 is put next to
the black corner square when the board's colours decide it (cols + rows odd, e.g. 9x6); on a
board with cols + rows even OpenCV's order is kept and the output says so.

Then the RUNE path's machinery: Zhang initialisation, mrcal refinement, k-sigma rejection of
corners and views, parameter sigmas; camera.yaml (OpenCV FileStorage with rms_per_point_px =
OpenCV's RMS, rms_per_coordinate_px = mrcal's = per point / sqrt 2, sigma_<param>), camera.json
and camera.cameramodel next to it. With --left/--right the pairs (matched by file name, else by
order) are calibrated jointly into rig.yaml after a mono calibration of each camera.

--square: the printed square size (25mm, 2.5cm, 1in; a bare number is mm). Without it the unit
length is one square: intrinsics are unaffected, translations and the baseline are in squares
(every output says so).

Prints one line per image (detector used, order decision, sharpness), the estimate with
1-sigma per parameter, the RMS values, rejections and warnings.

Files: no output may be an input image; an existing camera.json beside -o that is not a
runecal calibration is kept unless --force; earlier outputs are replaced together, only when
the run succeeds. Images above --max-pixels are refused from their header; an image smaller
than 8 x 8 pixels is refused with its size.
"""

from __future__ import annotations

import argparse

HELP = "calibrate a camera or stereo rig from chessboard photos (OpenCV corners, runecal's calibration)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="*", metavar="IMAGES_OR_DIRS", help="images or folders (mono)")
    parser.add_argument("--board", required=True, help="inner corners COLSxROWS, e.g. 9x6")
    parser.add_argument("--square", default=None, help="square size, e.g. 25mm (default: unit = 1 square)")
    parser.add_argument("-o", "--output", required=True, help="camera.yaml (mono) or rig.yaml (stereo) to write")
    parser.add_argument("--left", nargs="+", default=None, metavar="L", help="left images/folders (stereo)")
    parser.add_argument("--right", nargs="+", default=None, metavar="R", help="right images/folders (stereo)")
    parser.add_argument("--model", default="opencv5", choices=("opencv5", "opencv8", "opencv12", "splined"),
                        help="lens model (default opencv5)")
    parser.add_argument("--k-sigma", type=float, default=4.0,
                        help="corner rejection threshold in noise sigmas (default 4)")
    parser.add_argument("--detector", default="auto", choices=("auto", "sb", "classic"),
                        help="auto: SB then classic fallback (default)")
    parser.add_argument("--fix-intrinsics", action="store_true",
                        help="stereo: keep each camera's mono intrinsics fixed in the rig solve")
    parser.add_argument("--report", metavar="DIR", default=None, help="write an HTML report here")
    from ..fileio import add_force_argument
    from ..imageio import add_max_pixels_argument

    add_max_pixels_argument(parser)
    add_force_argument(parser)


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from ..chessboard.detect import ChessboardParams, parse_board, parse_square
    from ..chessboard.pipeline import calibrate_chessboard, calibrate_chessboard_stereo

    parse_board(args.board)
    parse_square(args.square)
    if not args.k_sigma > 0:
        raise ValueError(f"--k-sigma must be > 0, got {args.k_sigma}")
    stereo = args.left is not None or args.right is not None
    if stereo and (args.left is None or args.right is None):
        raise ValueError("stereo needs both --left and --right")
    if stereo and args.inputs:
        raise ValueError("give either IMAGES (mono) or --left/--right (stereo), not both")
    if not stereo and not args.inputs:
        raise ValueError("no images given (IMAGES_OR_DIRS, or --left/--right for a stereo rig)")
    if Path(args.output).suffix.lower() not in (".yaml", ".yml", ".xml"):
        raise ValueError(f"-o must name a .yaml (or .xml) file, got {args.output}")
    from ..calibrate.export import CALIBRATION_FORMAT, output_paths
    from ..fileio import check_outputs, check_replaceable, input_files
    from ..imageio import set_max_pixels

    set_max_pixels(args.max_pixels)
    images = list(args.inputs) + list(args.left or []) + list(args.right or [])
    outs = [Path(args.output)] if stereo else output_paths(args.output)
    check_outputs(outs, input_files(images))
    if not stereo:
        check_replaceable(outs[1], [CALIBRATION_FORMAT], args.force, what="calibration")
    det = ChessboardParams(method=args.detector)
    argv = ["runecal", "chessboard"] + sys.argv[2:]
    if stereo:
        out = calibrate_chessboard_stereo(args.left, args.right, args.board, args.square, args.output,
                                          model=args.model, k_sigma=args.k_sigma, det_params=det,
                                          fix_intrinsics=args.fix_intrinsics, report=args.report, argv=argv)
    else:
        out = calibrate_chessboard(args.inputs, args.board, args.square, args.output, model=args.model,
                                   k_sigma=args.k_sigma, det_params=det, report=args.report, argv=argv)
    print(out["summary"], end="")
    for n in out["notes"]:
        print(f"note: {n}")
    print("wrote " + ", ".join(out["written"]))
    return 0
