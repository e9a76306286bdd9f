"""Render a synthetic calibration session with exact ground truth.

    runecal render --target T.json --camera C.yaml [--views N] [--seed S] [look options] -o DIR
    runecal render --target targets/rune129_a4.json --camera builtin:mild --views 20 -o session
    runecal render --target targets/chessboard_9x6_25mm.json --camera builtin:strong --stereo --baseline-mm 120 -o rig
    runecal render --target targets/rune129_a4.json --psf continuous --dtype float32 --noise-sigma 0 -o exact
    runecal render --target targets/rune129_a4.json --print laser --views 20 -o printed
    runecal render --target targets/rune129_a4.json --print-scale 1.001 0.999 --bow 2 0.5 --dot-gain 0.05 -o bowed

--camera takes a camera file (OpenCV FileStorage YAML) or builtin:mild | builtin:strong |
builtin:small. Poses are sampled to cover the whole image, corners included; a fraction of the
views (--out-of-frame) is left partly outside the frame.

Writes into DIR: view_000.png ... (stereo: left/ and right/), camera.yaml (stereo: one per
side, and rig.json with rt_right_left), target.json, and truth.json: per image the exact pose
rt_cam_board and, for every dot, its projected centre xy (the image of the circle's centre,
distortion included, pixel (0,0) = centre of the top-left pixel) with visible / in_frame /
occluded flags; for chessboards every inner corner. With a print (--print, --print-scale,
--bow, --twist, --dot-gain) the sheet is rendered as printed and mounted, xy is the projection
of each dot's printed centre on that sheet, and truth.json records "deformation" and
"dot_gain_mm". Prints one line per image and a summary:

    wrote 10 images (3120 visible points) to DIR
"""

from __future__ import annotations

import argparse
import shlex
import sys

HELP = "render synthetic images of a target with exact ground truth (truth.json)"

#: Look fields exposed as options: name -> (type, metavar, default, help). A static table so
#: that building the parser imports nothing heavy (the CLI rule: arguments are parsed before
#: heavy imports); ``tests/render/test_look.py`` checks it against ``runecal.render.Look``.
LOOK_OPTIONS = {
    "supersample": (int, "N", 4, "sub-cells per pixel side in edge pixels"),
    "blur_sigma_px": (float, "PX", 0.6, "Gaussian PSF sigma, pixels (0 disables)"),
    "psf": (str, "MODE", "grid", "where the PSF acts: grid (after area sampling) | continuous (before pixel integration, alias-free)"),
    "defocus_px": (float, "PX", 0.0, "radius of the pillbox defocus kernel, pixels"),
    "noise_sigma": (float, "GREY", 2.0, "read noise, grey levels of 255"),
    "shot_noise": (float, "GREY", 0.0, "shot noise: variance shot_noise * I, grey levels of 255"),
    "paper": (float, "LEVEL", 0.85, "linear level of the sheet"),
    "ink": (float, "LEVEL", 0.08, "linear level of the ink"),
    "background": (str, "KIND", "flat", "flat | texture | photo"),
    "background_level": (float, "LEVEL", 0.35, "level of the flat background (mean of the others)"),
    "gradient": (float, "GREY_PER_PX", 0.0, "illumination gradient, grey levels per pixel from the centre"),
    "gradient_deg": (float, "DEG", None, "direction of the gradient (default: random)"),
    "vignetting": (float, "FRAC", 0.0, "relative light loss at the farthest corner"),
    "gamma": (float, "G", 1.0, "encoding exponent (2.2 looks like a camera JPEG)"),
    "dtype": (str, "TYPE", "uint8", "uint8 | uint16 | float32"),
    "jpeg_quality": (int, "Q", None, "JPEG quality 1..100 (default: lossless)"),
    "occlude_fraction": (float, "FRAC", 0.0, "fraction of one tag's dots (or corners) covered by an occluder"),
    "occlude_tag": (int, "INDEX", None, "index of the tag to occlude (default: random)"),
    "occluder_level": (float, "LEVEL", 0.3, "linear level of the occluder"),
    "truth_margin_px": (float, "PX", 1.5, "margin from the image border and occluders for visible points"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--target", required=True, help="target JSON file (from `runecal target`)")
    parser.add_argument("--camera", default="builtin:mild", help="camera file or builtin:mild|strong|small (default: builtin:mild)")
    parser.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--views", type=int, default=10, help="number of views (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--distance-mm", type=float, nargs=2, metavar=("LO", "HI"), default=None,
                        help="range of target distance (default: from target size and focal length)")
    parser.add_argument("--tilt-deg", type=float, nargs=2, metavar=("LO", "HI"), default=(0.0, 60.0),
                        help="range of board tilt w.r.t. the optical axis (default 0 60)")
    parser.add_argument("--coverage", choices=("full", "centre"), default="full", help="where views are aimed (default full)")
    parser.add_argument("--out-of-frame", type=float, default=0.1, metavar="FRAC",
                        help="fraction of views left partly out of frame (default 0.1)")
    parser.add_argument("--stereo", action="store_true", help="render a stereo rig (left/ and right/)")
    parser.add_argument("--camera-right", default=None, help="right camera (default: same as --camera)")
    parser.add_argument("--baseline-mm", type=float, default=120.0, help="stereo baseline (default 120)")
    parser.add_argument("--quiet", action="store_true", help="no per-image progress lines")
    pg = parser.add_argument_group("print (runecal.render.Print: the physical sheet; default exact and flat)")
    pg.add_argument("--print", dest="print_preset", choices=("flat", "laser"), default=None,
                    help="print preset: laser = scale 1.0012 x 0.9991, bow 1.5 mm (x) 0.5 mm (y), dot gain 0.04 mm; "
                         "the options below override its values")
    pg.add_argument("--print-scale", type=float, nargs=2, metavar=("SX", "SY"), default=None,
                    help="printed / designed length along the board's x and y (e.g. 1.0012 0.9991)")
    pg.add_argument("--bow", type=float, nargs=2, metavar=("BX", "BY"), default=None,
                    help="mm the sheet's middle sits nearer the camera than its left/right (BX) and top/bottom (BY) edges")
    pg.add_argument("--twist", type=float, default=None, metavar="MM",
                    help="saddle: mm the corners (0,0) and (W,H) move away from the camera, the other two towards it")
    pg.add_argument("--dot-gain", type=float, default=None, metavar="MM",
                    help="ink spread on every dot's radius (and square side), mm; negative = thinner")
    g = parser.add_argument_group("look (runecal.render.Look; defaults in brackets)")
    for name, (typ, metavar, default, text) in LOOK_OPTIONS.items():
        g.add_argument("--" + name.replace("_", "-"), dest="look_" + name, type=typ, metavar=metavar, default=None,
                       help=f"{text} [{default}]")


def _camera(spec: str):
    from runecal.camera import builtin_camera, read_camera

    if spec.startswith("builtin:"):
        return builtin_camera(spec.split(":", 1)[1])
    return read_camera(spec)


def _print(args: argparse.Namespace, target):
    """The Print from --print and the individual print options (None when none is given)."""
    from runecal.render.look import PRINTS, Print

    given = [args.print_preset, args.print_scale, args.bow, args.twist, args.dot_gain]
    if all(v is None for v in given):
        return None
    d = dict(PRINTS[args.print_preset or "flat"])
    if args.print_scale is not None:
        d["scale_x"], d["scale_y"] = args.print_scale
    if args.bow is not None:
        d["bow_x"], d["bow_y"] = args.bow
    if args.twist is not None:
        d["twist"] = args.twist
    if args.dot_gain is not None:
        d["dot_gain_mm"] = args.dot_gain
    return Print.make(target.sheet_size, **d)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from runecal.render import Look, sample_poses, sample_stereo_poses, sample_stereo_rig, write_session
    from runecal.render.scene import ViewTruth  # noqa: F401  (documents the truth type)
    from runecal.targets.model import read_target

    if args.views < 1:
        raise ValueError(f"--views must be >= 1, got {args.views}")
    changes = {name: getattr(args, "look_" + name) for name in LOOK_OPTIONS
               if getattr(args, "look_" + name, None) is not None}
    look = Look(**changes)
    target = read_target(args.target)
    printed = _print(args, target)
    cam = _camera(args.camera)
    rng = np.random.default_rng(args.seed)
    kw = dict(distance=tuple(args.distance_mm) if args.distance_mm else None, tilt_deg=tuple(args.tilt_deg),
              coverage=args.coverage, out_of_frame_fraction=args.out_of_frame)
    meta = {"command": "runecal render " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if len(sys.argv) > 2 else "",
            "seed": args.seed, "views": args.views, "camera_spec": args.camera, "target_file": args.target,
            "pose_sampler": {k: (list(v) if isinstance(v, tuple) else v) for k, v in kw.items()}}
    if args.stereo:
        cam_r = _camera(args.camera_right) if args.camera_right else cam.replace(name=(cam.name or "camera") + "-right")
        rt_rl = sample_stereo_rig(args.baseline_mm, rng)
        poses = sample_stereo_poses(cam, cam_r, rt_rl, target, args.views, rng, **kw)
        meta.update(stereo=True, baseline_mm=args.baseline_mm, camera_right_spec=args.camera_right)
        out = write_session(args.out, target, (cam, cam_r), poses, look, rng, progress=not args.quiet,
                            rt_right_left=rt_rl, meta=meta, printed=printed)
    else:
        poses = sample_poses(cam, target, args.views, rng, **kw)
        out = write_session(args.out, target, cam, poses, look, rng, progress=not args.quiet, meta=meta,
                            printed=printed)
    from runecal.render import read_truth

    truths, _ = read_truth(out)
    n_vis = sum(t.n_visible for t in truths)
    print(f"wrote {len(truths)} images ({n_vis} visible points) to {out}")
    return 0
