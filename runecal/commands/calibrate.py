"""Calibrate one camera from photos of a RUNE-Tag target (or from detections.json).

    runecal calibrate --target T.json [--model opencv4|opencv5|opencv8|opencv12|splined]
                      [--iterations N] [--focal F] [-j N] IMAGES_OR_DIRS_OR_DETECTIONS_JSON...
                      -o camera.yaml [--report DIR] [--export ros|kalibr] [--camera-name NAME]

Pipeline: detect the tags -> Zhang initialisation -> non-linear refinement (mrcal) with k-sigma
rejection of bad dots and views -> N passes of re-localising every dot with the current model
(undistorted neighbourhood, perspective bias removed with the current pose) and
re-calibrating, until the model stops moving -> final solve and uncertainty (mrcal).

Writes camera.yaml (OpenCV FileStorage: camera_matrix, distortion_coefficients, image_width,
image_height, rms_per_point_px (OpenCV's), rms_per_coordinate_px (mrcal's = per point /
sqrt 2), sigma_<param>), and next to it camera.json (everything, with rejections and
iterations) and camera.cameramodel (mrcal, with its optimisation inputs for uncertainty).
--export ros writes <stem>_ros.yaml (camera_info; camera_name from --camera-name, default the
file stem); --export kalibr <stem>_kalibr_camchain.yaml.

Exports are exact or refused before anything runs: Kalibr's pinhole-radtan is k1 k2 p1 p2, so
--export kalibr needs --model opencv4; ROS's plumb_bob / rational_polynomial hold opencv4,
opencv5 and opencv8 (not opencv12's thin-prism terms). With --model splined, camera.yaml, the
printed table and the ROS file are the spline's opencv8 approximation: stderr says how far
(pixels RMS over the image) it is from the spline, which is in camera.cameramodel.

Prints the estimate with 1-sigma per parameter, the RMS values, every iteration, every
rejection with its reason and warnings about weak sessions.

An input ending in .json is read as detections.json (the re-localisation loop then needs
the images it names to be readable; otherwise it is skipped with a warning).

Files: no output may be a file this command reads (-o det.yaml next to det.json, or -o T.yaml
next to the target T.json, is refused). Earlier outputs (camera.yaml, a runecal camera.json,
camera.cameramodel, the report) are replaced, all together and only when the run succeeds;
an existing camera.json that is not a runecal calibration is kept unless --force. Images above
--max-pixels are refused from their header. A session whose views cannot determine the
camera (identical views, singular problem, sigma(f) > 10 % of f) fails with the reason.
"""

from __future__ import annotations

import argparse

from . import add_jobs_argument, resolve_jobs

HELP = "calibrate a camera from images (or detections.json) of a RUNE target"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..calibrate.solve import CalibrationParams, LENS_MODEL_CHOICES

    d = CalibrationParams()
    parser.add_argument("inputs", nargs="+", metavar="IMAGES_OR_DIRS", help="images, folders of images, or detections.json")
    parser.add_argument("--target", required=True, help="target description (runecal target JSON)")
    parser.add_argument("-o", "--output", required=True, metavar="FILE",
                        help="camera file to write (.yaml); camera.json, camera.cameramodel and the exports "
                             "are written next to it")
    parser.add_argument("--model", choices=LENS_MODEL_CHOICES, default=d.model,
                        help=f"lens model (default {d.model}; opencv4: k1 k2 p1 p2, Kalibr's radtan; splined: "
                             "mrcal's, needs full image coverage)")
    parser.add_argument("--iterations", type=int, default=d.max_iterations,
                        help=f"re-localisation iterations (default {d.max_iterations}; 0: none)")
    parser.add_argument("--focal", type=float, default=None, help="approximate focal length, pixels")
    add_jobs_argument(parser, "worker processes (detection and the re-localisation loop)")
    parser.add_argument("--k-sigma", type=float, default=d.k_sigma,
                        help=f"dot rejection threshold in noise sigmas (default {d.k_sigma:g})")
    from ..calibrate.deform import DEFORMATION_CHOICES

    parser.add_argument("--deformation", choices=DEFORMATION_CHOICES, default=d.deformation,
                        help="how the printed target may differ from its description, estimated with the camera "
                             f"(default {d.deformation}: the x/y print scale and a bowed sheet, as far as the "
                             "photos determine them; none: a target known to be exact and flat)")
    parser.add_argument("--equal-weights", action="store_true",
                        help="weigh every dot the same, as OpenCV and mrcal do (default: each dot weighted by the "
                             "centre noise of its view and its size, estimated from the residuals)")
    parser.add_argument("--measured-scale", type=float, default=None, metavar="RATIO",
                        help="measured / nominal length of the printed scale bar (e.g. 100.12 mm / 100 mm = "
                             "1.0012); sets the target's absolute scale (poses, not intrinsics)")
    parser.add_argument("--report", metavar="DIR", default=None, help="write an HTML report with figures here")
    parser.add_argument("--export", action="append", choices=("ros", "kalibr"), default=[],
                        help="also write ROS camera_info / Kalibr camchain YAML (repeatable; refused when "
                             "the format cannot hold the lens model exactly)")
    parser.add_argument("--camera-name", default=None, metavar="NAME",
                        help="ROS camera_name (letters, digits, _; default: the -o file stem with other "
                             "characters as _)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    from ..fileio import add_force_argument
    from ..imageio import add_max_pixels_argument

    add_max_pixels_argument(parser)
    add_force_argument(parser)


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from ..workflows.mono import run_mono

    if args.iterations < 0:
        raise ValueError(f"--iterations must be >= 0, got {args.iterations}")
    args.jobs = resolve_jobs(args.jobs)
    if Path(args.output).suffix.lower() not in (".yaml", ".yml", ".xml", ".json"):
        raise ValueError(f"-o must name a .yaml (or .xml) camera file, got {args.output}")
    if Path(args.output).suffix.lower() == ".json":
        raise ValueError("-o must be the .yaml camera file; camera.json is written next to it")
    from ..calibrate.export import CALIBRATION_FORMAT, output_paths
    from ..fileio import check_outputs, check_replaceable, input_files
    from ..imageio import set_max_pixels

    set_max_pixels(args.max_pixels)
    from ..calibrate.export import model_export_refusal, ros_camera_name, splined_note

    for e in dict.fromkeys(args.export):
        why = model_export_refusal(args.model, e)
        if why:
            raise ValueError(why)
    if args.camera_name is not None:
        ros_camera_name(args.camera_name)
    outs = output_paths(args.output, tuple(args.export))
    check_outputs(outs, input_files([args.target, *args.inputs]))
    check_replaceable(outs[1], [CALIBRATION_FORMAT], args.force, what="calibration")
    mono = run_mono(args.inputs, args.target, args.output, model=args.model, iterations=args.iterations,
                    focal=args.focal, jobs=args.jobs, k_sigma=args.k_sigma, report=args.report,
                    deformation=args.deformation, measured_scale=args.measured_scale,
                    exports=tuple(dict.fromkeys(args.export)), progress=not args.quiet,
                    camera_name=args.camera_name, equal_weights=args.equal_weights,
                    argv=["runecal", "calibrate"] + sys.argv[2:])
    print(mono.summary, end="")
    note = splined_note(mono.result)
    if note:
        print(f"runecal calibrate: {note}", file=sys.stderr)
    for w in mono.notes:
        print(f"note: {w}")
    print(mono.weights.text())
    t = mono.timings_s
    print(f"time: detect {t['detect']:.1f} s, calibrate {t['calibrate']:.1f} s, total {t['total']:.1f} s wall; "
          f"CPU {t['total_cpu']:.1f} s (-j {args.jobs})")
    print("wrote " + ", ".join(mono.written))
    return 0
