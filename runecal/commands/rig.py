"""Calibrate an N-camera rig (N >= 2) from photos of a RUNE-Tag target.

    runecal rig --target T.json --cam NAME=PATH --cam NAME=PATH [--cam ...] -o rig.yaml
                [--fix NAME=camera.yaml ...] [--reference NAME] [--model opencv4|opencv5|opencv8|opencv12]
                [--report DIR] [--export kalibr] [--export ros] [--k-sigma K] [-j N]

Each --cam gives a camera's name and its folder of images (or one detections.json). Files are
matched into frames by stem: the camera's name and words shared by all its files are ignored
(cam0_0001.png and cam1_0001.png, or a/img_7.png and b/img_7.png, are one frame; a timestamp
stem is its own key). A camera may miss any frame. Cameras that never see the board in the same
frame as the reference are tied to it through the others; when some cannot be (the cameras'
co-visibility graph is not connected) the error names the groups.

Pipeline: detect in every camera -> per-camera intrinsics (mono stage; or the file given with
--fix NAME=camera.yaml, kept fixed) -> initial transforms by PnP along the co-visibility
graph's maximum spanning tree -> joint solve (every camera's intrinsics, one board pose per
frame, one rigid transform per camera to the reference; k-sigma rejection of dots and frames)
-> covariance of every camera's transform and of every camera pair.

Writes rig.yaml (OpenCV FileStorage: a 'cameras' sequence with each camera's name, K, D,
image size, rt_cam_ref / R_cam_ref / T_cam_ref (reference -> camera, mm) and sigmas; a 'pairs'
sequence with R, T (camera a -> b), baseline and sigmas; RMS, parameters, inputs) and
<stem>_mrcal/NAME.cameramodel (mrcal, extrinsics rt_cam_ref in mm, so mrcal-stereo and
mrcal-show-projection-uncertainty work on any pair). --export kalibr writes
<stem>_kalibr_camchain.yaml (T_cn_cnm1 chain in metres, cam_overlaps; needs --model opencv4:
Kalibr's pinhole-radtan holds k1 k2 p1 p2 only); --export ros <stem>_ros/NAME.yaml
(camera_info per camera); --report DIR an HTML report.

Prints every camera's intrinsics with 1-sigma and RMS, and every pair's baseline with its
1-sigma and rotation sigma (pairs without a shared frame marked 'bridged').

Exit status: 0 done; 2 bad arguments or input; 1 a rig that cannot be calibrated.
"""

from __future__ import annotations

import argparse

from . import add_jobs_argument, resolve_jobs

HELP = "calibrate an N-camera rig from each camera's images of a RUNE target"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--target", required=True, help="target description (runecal target JSON)")
    parser.add_argument("--cam", action="append", required=True, metavar="NAME=PATH", default=[],
                        help="a camera's name and its folder of images or detections.json (repeat per camera)")
    parser.add_argument("-o", "--output", required=True, help="rig file to write (.yaml)")
    parser.add_argument("--fix", action="append", metavar="NAME=CAMERA.yaml", default=[],
                        help="use this camera file for camera NAME, unrefined (repeatable)")
    parser.add_argument("--reference", metavar="NAME", default=None,
                        help="reference camera of every transform (default: the first --cam)")
    parser.add_argument("--model", choices=("opencv4", "opencv5", "opencv8", "opencv12"), default="opencv5",
                        help="lens model of the cameras calibrated here (default opencv5; opencv4 for Kalibr)")
    parser.add_argument("--k-sigma", type=float, default=4.0, help="dot rejection threshold in noise sigmas (default 4)")
    parser.add_argument("--report", metavar="DIR", default=None, help="write an HTML report with figures here")
    parser.add_argument("--export", action="append", choices=("kalibr", "ros"), default=[],
                        help="also write a Kalibr camchain / ROS camera_info per camera (repeatable)")
    parser.add_argument("--focal", type=float, default=None, metavar="F",
                        help="approximate focal length in pixels, for detection without a camera file "
                             "(default: estimated per image)")
    add_jobs_argument(parser, "detection worker processes")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def run(args: argparse.Namespace) -> int:
    import sys

    from ..workflows.rig import parse_camera_args

    cams = parse_camera_args(args.cam, "--cam")
    fix = dict(parse_camera_args(args.fix, "--fix"))
    args.jobs = resolve_jobs(args.jobs)
    if not args.k_sigma > 0:
        raise ValueError(f"--k-sigma must be > 0, got {args.k_sigma}")

    from ..rig.solve import MultiRigParams
    from ..workflows.rig import run_rig

    out = run_rig(cams, args.target, args.output, fix=fix, reference=args.reference, model=args.model,
                  report=args.report, exports=tuple(dict.fromkeys(args.export)), jobs=args.jobs, focal=args.focal,
                  progress=not args.quiet, params=MultiRigParams(reject_k=args.k_sigma),
                  argv=["runecal", "rig"] + sys.argv[2:])
    print(out.summary, end="")
    for n in out.notes:
        print(f"note: {n}")
    print("wrote " + ", ".join(out.written))
    return 0
