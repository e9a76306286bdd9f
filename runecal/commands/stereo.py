"""Calibrate a stereo rig from image pairs of a RUNE-Tag target.

    runecal stereo --target T.json --left L... --right R... -o rig.yaml
                   [--fix-intrinsics CAM1 CAM2] [--model opencv5] [--pair-by auto|name|order]
                   [--report DIR] [--export ros] [--export kalibr] [--maps] [--alpha A] [-j N]

--left/--right take image files, folders of images, or one detections.json each. Images are
paired by file name (a trailing left/right/l/r/cam0/cam1 tag is ignored) or, failing that, by
sorted order. Every dot seen by either camera is used.

Pipeline: detect in both cameras -> per-camera intrinsics (mono stage; or the given camera
files with --fix-intrinsics, which also keeps them fixed) -> joint rigid-rig solve (one board
pose per pair + the fixed left -> right transform; k-sigma rejection of dots and of whole
pairs) -> covariance -> cv2.stereoRectify.

Writes rig.yaml (OpenCV FileStorage): K1 D1 K2 D2 R T E F R1 R2 P1 P2 Q, image sizes,
rms_per_point_px (OpenCV's) and rms_per_coordinate_px (= per point / sqrt 2), epipolar_rms_px,
sigma_baseline_mm, sigma_rotation_deg, sigma_T_mm, sigma_intrinsics_1/2, parameters and
inputs. R, T map left-camera to right-camera coordinates (p_right = R p_left + T), mm.
--export ros writes <stem>_ros/left.yaml and right.yaml (camera_info pair); --export kalibr
<stem>_kalibr_camchain.yaml (T_cn_cnm1 in metres); --maps <stem>_maps.npz (cv2.remap maps).

Prints the baseline and rotation with 1-sigma, both cameras' intrinsics, the RMS values, and
one line per pair (dots, RMS per camera, epipolar RMS, rejected pairs with the reason).

No output may be a file this command reads; the same images on both sides (every dot within
0.5 px in the left and right image of every pair) fail with the reason instead of a rig of
baseline 0. Images above --max-pixels are refused from their header.
"""

from __future__ import annotations

import argparse

from . import add_jobs_argument, resolve_jobs

HELP = "calibrate a stereo rig from left/right image pairs of a RUNE target"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--target", required=True, help="target description (runecal target JSON)")
    parser.add_argument("--left", nargs="+", required=True, metavar="L", help="left images, folders, or detections.json")
    parser.add_argument("--right", nargs="+", required=True, metavar="R", help="right images, folders, or detections.json")
    parser.add_argument("-o", "--output", required=True, help="rig file to write (.yaml)")
    parser.add_argument("--fix-intrinsics", nargs=2, metavar=("CAM1", "CAM2"), default=None,
                        help="left and right camera files; their intrinsics are used as given (not refined)")
    parser.add_argument("--model", choices=("opencv4", "opencv5", "opencv8", "opencv12"), default="opencv5",
                        help="lens model when the intrinsics are calibrated here (default opencv5)")
    parser.add_argument("--pair-by", choices=("auto", "name", "order"), default="auto",
                        help="how to pair left and right images (default auto: by name, else by order)")
    parser.add_argument("--k-sigma", type=float, default=4.0,
                        help="dot rejection threshold in noise sigmas (default 4)")
    parser.add_argument("--alpha", type=float, default=0.0,
                        help="rectification scaling: 0 valid pixels only (default), 1 all pixels, -1 OpenCV's")
    parser.add_argument("--report", metavar="DIR", default=None, help="write an HTML report with figures here")
    parser.add_argument("--export", action="append", choices=("ros", "kalibr"), default=[],
                        help="also write a ROS camera_info pair / a Kalibr camchain (repeatable)")
    parser.add_argument("--maps", action="store_true", help="also write the rectification maps (<stem>_maps.npz)")
    parser.add_argument("--focal", type=float, default=None, metavar="F",
                        help="approximate focal length in pixels, for detection without a camera file "
                             "(default: estimated per image)")
    add_jobs_argument(parser, "detection worker processes")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    from ..imageio import add_max_pixels_argument

    add_max_pixels_argument(parser)


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    if Path(args.output).suffix.lower() not in (".yaml", ".yml", ".xml"):
        raise ValueError(f"-o must name a .yaml (or .xml) rig file, got {args.output}")
    args.jobs = resolve_jobs(args.jobs)
    if not args.k_sigma > 0:
        raise ValueError(f"--k-sigma must be > 0, got {args.k_sigma}")

    from ..fileio import check_outputs, input_files
    from ..imageio import set_max_pixels

    set_max_pixels(args.max_pixels)
    stem = str(Path(args.output).with_suffix(""))
    outs = [args.output, stem + "_kalibr_camchain.yaml", stem + "_maps.npz", stem + "_ros/left.yaml",
            stem + "_ros/right.yaml"]
    check_outputs(outs, input_files([args.target, *args.left, *args.right, *(args.fix_intrinsics or [])]))

    from ..stereo.geometry import RectifyParams
    from ..stereo.solve import RigParams
    from ..workflows.stereo import run_stereo

    RectifyParams(alpha=args.alpha)  # validate before the slow part
    out = run_stereo(args.left, args.right, args.target, args.output,
                     fix_intrinsics=tuple(args.fix_intrinsics) if args.fix_intrinsics else None,
                     model=args.model, pair_by=args.pair_by, report=args.report, exports=tuple(args.export),
                     maps=args.maps, alpha=args.alpha, jobs=args.jobs, progress=not args.quiet, focal=args.focal,
                     rig_params=RigParams(reject_k=args.k_sigma), argv=["runecal", "stereo"] + sys.argv[2:])
    print(out.summary, end="")
    for n in out.notes:
        print(f"note: {n}")
    print("wrote " + ", ".join(out.written))
    return 0
