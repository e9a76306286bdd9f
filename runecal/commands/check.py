"""Check a calibration on new photos: is the camera still the one that was calibrated?

    runecal check CAMERA.yaml IMAGES_OR_DIRS... [--target T.json] [--report DIR] [--json OUT]
                  [-j N] [--quiet] [--alpha A] [--noise-tolerance X] [--no-recalibrate]
    runecal check --rig rig.yaml --cam NAME=DIR --cam NAME=DIR [...] [--target T.json] [...]
    runecal check --rig rig.yaml --left L... --right R... [...]      (a runecal stereo rig.yaml)

Detects the target in the photos with the given camera, solves each view's board pose with the
intrinsics fixed, rejects outlier dots by the calibration's own k-sigma rule, and tests:

- the residuals against the noise the calibration measured (noise_sigma_px of camera.yaml):
  chi-square with sum(2 N - 6) degrees of freedom, accepting noise up to --noise-tolerance
  (default 1.5) times the calibration's;
- the mean residual vector in each of 4 x 3 image cells against its standard error (names the
  regions where the model no longer fits);
- when the photos suffice for a calibration (8 views, some tilt), the intrinsics re-estimated
  from them against the calibration's: the difference in sigmas of both calibrations combined
  (full covariance from camera.json when present), which parameters moved, and the projection
  difference map (as runecal compare).

RMS values are printed per point (sqrt(mean |q - q_hat|^2), OpenCV's) and per coordinate (that /
sqrt 2, mrcal's). --rig checks each camera of a rig.yaml (runecal rig, or runecal stereo whose
cameras are named left and right) and every camera's transform to the reference re-estimated
with the intrinsics fixed (baseline change in mm and sigmas, rotation change in degrees and
sigmas); --cam NAME=DIR gives each camera's images, matched into frames by file stem.

Exit status: 0 consistent, 3 degraded (a test rejected; the reasons are printed), 4 invalid
(the target found in fewer than 3 images, or residuals beyond 5x the calibration's noise);
2 bad input, 1 a failure. The false-alarm rate on a camera that did not change is at most
--alpha (default 0.01).

--json OUT writes every number (per image, per cell, per parameter); --report DIR an HTML page
with the residual map and the projection-difference report.
"""

from __future__ import annotations

import argparse

HELP = "check a calibration on new photos (exit 0 consistent, 3 degraded, 4 invalid)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("camera", nargs="?", default=None, metavar="CAMERA.yaml",
                        help="camera file from runecal calibrate (camera.json next to it adds the covariance)")
    parser.add_argument("images", nargs="*", metavar="IMAGES", help="images, folders of images, or detections.json")
    parser.add_argument("--target", default=None, help="target JSON (default: the one the calibration names)")
    parser.add_argument("--rig", default=None, metavar="rig.yaml", help="check a stereo rig file instead of a camera")
    parser.add_argument("--left", nargs="+", default=None, metavar="L",
                        help="with --rig: images of camera 'left' (same as --cam left=...)")
    parser.add_argument("--right", nargs="+", default=None, metavar="R",
                        help="with --rig: images of camera 'right' (same as --cam right=...)")
    parser.add_argument("--cam", action="append", default=[], metavar="NAME=PATH",
                        help="with --rig: images (folder, files or detections.json) of camera NAME; repeatable")
    parser.add_argument("--report", metavar="DIR", default=None, help="write an HTML report here")
    parser.add_argument("--json", metavar="OUT", default=None, help="write every number as JSON here")
    parser.add_argument("--alpha", type=float, default=0.01, help="false-alarm probability (default 0.01)")
    parser.add_argument("--noise-tolerance", type=float, default=1.5,
                        help="accepted ratio of the photos' noise to the calibration's (default 1.5)")
    parser.add_argument("--designed-target", action="store_true",
                        help="fit the poses to the target as designed (flat, exact scale), not as the calibration "
                             "measured the print (its scale and bow; for photos of another print)")
    parser.add_argument("--no-recalibrate", action="store_true",
                        help="do not re-estimate the intrinsics from the photos (pose-only tests)")
    from . import add_jobs_argument

    add_jobs_argument(parser, "worker processes (detection)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, verdict line only")


def _inputs(args) -> tuple[str | None, dict]:
    from pathlib import Path

    from ..errors import InputFileError
    from ..workflows.files import list_images

    def files(paths):
        if len(paths) == 1 and str(paths[0]).lower().endswith(".json"):
            return list(paths)
        missing = [p for p in paths if not Path(p).exists()]
        if missing:
            raise InputFileError(f"not found: {missing[0]}")
        return list_images(list(paths))

    if args.rig is None:
        if args.left or args.right or args.cam:
            raise ValueError("--left/--right/--cam need --rig")
        if args.camera is None:
            raise ValueError("give a camera file and images")
        if not args.images:
            raise ValueError("give the images to check (files, folders or one detections.json)")
        return args.camera, {"camera": files(args.images)}
    if args.camera is not None:
        raise ValueError("with --rig give the images with --left/--right or --cam NAME=PATH, not positionally")
    cams: dict[str, list] = {}
    if args.left:
        cams["left"] = list(args.left)
    if args.right:
        cams["right"] = list(args.right)
    for c in args.cam:
        name, sep, path = c.partition("=")
        if not sep or not name or not path:
            raise ValueError(f"--cam takes NAME=PATH, got {c!r}")
        cams.setdefault(name, []).append(path)
    if not cams:
        raise ValueError("--rig needs the images of every camera (--cam NAME=PATH)")
    return None, {k: files(v) for k, v in cams.items()}


def run(args: argparse.Namespace) -> int:
    import sys

    from . import resolve_jobs

    args.jobs = resolve_jobs(args.jobs)
    from pathlib import Path

    from ..errors import InputFileError

    for what, path in (("camera file", args.camera), ("rig file", args.rig), ("target", args.target)):
        if path is not None and not Path(path).is_file():
            raise InputFileError(f"{what} not found: {path}")
    camera, inputs = _inputs(args)
    for k, v in inputs.items():
        if not v:
            raise InputFileError(f"no images found for {k}")

    from ..check.core import CheckParams
    from ..workflows.check import run_check

    params = CheckParams(alpha=args.alpha, noise_tolerance=args.noise_tolerance)
    out = run_check(camera, inputs, target_path=args.target, rig_path=args.rig, params=params,
                    report=args.report, json_out=args.json, jobs=args.jobs, progress=not args.quiet,
                    recalibrate=not args.no_recalibrate, designed_target=args.designed_target,
                    argv=["runecal", "check"] + sys.argv[2:])
    if args.quiet:
        print(out.summary.splitlines()[-1])
    else:
        print(out.summary, end="")
        for n in out.notes:
            print(f"note: {n}")
        if out.written:
            print("wrote " + ", ".join(out.written))
    return out.exit_code
