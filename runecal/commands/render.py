"""Render a synthetic calibration session with exact ground truth.

    runecal render --target T.json --camera C.yaml [--views N] [--seed S] [look options] -o DIR
    runecal render --target targets/rune129_a4.json --camera builtin:mild --views 20 -o session
    runecal render --target targets/chessboard_9x6_25mm.json --camera builtin:strong --stereo --baseline-mm 120 -o rig
    runecal render --target targets/rune129_a4.json --psf continuous --dtype float32 --noise-sigma 0 -o exact
    runecal render --target targets/rune129_a4.json --print laser --views 20 -o printed
    runecal render --target targets/rune129_a4.json --look photo --print laser --views 20 -o photo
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
"dot_gain_mm". With a colour look (--look photo, --bayer, --ca-red/--ca-blue) the images
are BGR and camera.yaml and xy follow the geometry of their BT.601 luminance
(cv2.COLOR_BGR2GRAY). Prints one line per image on a terminal (stderr; none in logs) and a
summary:

    wrote 10 images (3120 visible points) to DIR

Rendering into a folder that holds an earlier session first removes that session's view_*
images and truth (so that truth.json describes every image there); a non-empty folder without
a session is refused unless --force; -o may not hold the --target or --camera file read.
"""

from __future__ import annotations

import argparse
import shlex
import sys

from . import add_jobs_argument, resolve_jobs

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
    "bayer": (str, "MODE", None, "RGGB Bayer sensor, OpenCV demosaicing: bilinear | ea | vng | none (colour BGR output; default: mono)"),
    "full_well_e": (float, "E", 0.0, "electrons at full scale: shot noise variance I * full_well e- (0: off)"),
    "read_noise_e": (float, "E", 0.0, "read noise, electrons (needs --full-well-e)"),
    "tone": (str, "CURVE", "gamma", "camera tone curve: gamma (uses --gamma) | linear | srgb | scurve"),
    "tone_contrast": (float, "K", 0.25, "strength of the scurve tone's contrast S, 0 <= K < 1"),
    "ca_red": (float, "MAG", 1.0, "lateral colour: red magnification about the principal point (e.g. 1.0002)"),
    "ca_blue": (float, "MAG", 1.0, "lateral colour: blue magnification about the principal point (e.g. 0.9998)"),
    "aperture_mm": (float, "MM", 0.0, "thin-lens entrance pupil diameter for depth-dependent defocus, mm (0: off)"),
    "focus_mm": (float, "MM", None, "focus distance, mm (default: the target's centre)"),
    "motion_px": (float, "PX", 0.0, "length of the linear motion blur, pixels"),
    "motion_deg": (float, "DEG", 0.0, "direction of the motion blur (0 = +u, 90 = +v)"),
}

#: Extra spellings of some look options.
LOOK_ALIASES = {"jpeg_quality": ("--jpeg",), "aperture_mm": ("--defocus-aperture",)}

#: Names of ``runecal.render.look.LOOKS`` (static, like LOOK_OPTIONS; checked by the tests).
LOOK_PRESETS = ("default", "photo")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--target", required=True, help="target JSON file (from `runecal target`)")
    parser.add_argument("--camera", default="builtin:mild", help="camera file or builtin:mild|strong|small (default: builtin:mild)")
    parser.add_argument("-o", "--output", "--out", dest="out", required=True, metavar="DIR",
                        help="output folder (the session: images, camera.yaml, target.json, truth.json)")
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
    add_jobs_argument(parser, "processes rendering views in parallel (the images are the same for any -j)")
    parser.add_argument("--force", action="store_true",
                        help="render into a non-empty folder that holds no earlier session (an earlier "
                             "session's view_* images and truth are always replaced)")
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
    g.add_argument("--look", choices=LOOK_PRESETS, default=None,
                   help="named look: photo = a phone / machine-vision JPEG camera (Bayer + edge-aware demosaic, "
                        "sRGB tone, shot + read noise, JPEG, mild lateral colour and vignetting); the options "
                        "below override its fields")
    for name, (typ, metavar, default, text) in LOOK_OPTIONS.items():
        g.add_argument("--" + name.replace("_", "-"), *LOOK_ALIASES.get(name, ()), dest="look_" + name, type=typ,
                       metavar=metavar, default=None, help=f"{text} [{default}]")
    g.add_argument("--motion-blur", type=float, nargs=2, metavar=("L", "ANGLE"), default=None,
                   help="motion blur of length L pixels along ANGLE degrees (= --motion-px L --motion-deg ANGLE)")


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


#: Files of an earlier session in the output folder (and its left/ and right/): replaced.
_SESSION_FILE = r"^(view_\d+\.(png|tif|tiff|jpg|jpeg|pgm|ppm|exr|npy)|truth\.json|rig\.json)$"


def _prepare_folder(args) -> None:
    """Refuse or clear the output folder so that its files describe one session.

    An earlier session there (``truth.json``) has its view images and truth removed first; a
    non-empty folder without one is refused unless ``--force``; a file this command reads
    (``--target``, ``--camera``) is never among the outputs.
    """
    import re
    from pathlib import Path

    from runecal.errors import OutputFileError
    from runecal.fileio import check_outputs

    out = Path(args.out)
    names = ["target.json", "truth.json", "camera.yaml", "rig.json", "left/camera.yaml", "right/camera.yaml"]
    cams = [c for c in (args.camera, args.camera_right) if c and not c.startswith("builtin:")]
    check_outputs([out / n for n in names], [args.target, *cams])
    if out.exists() and not out.is_dir():
        raise OutputFileError(f"cannot render into {out}: it exists and is not a folder")
    if not out.is_dir() or not any(out.iterdir()):
        return
    keep = {str(Path(p).resolve()) for p in [args.target, *cams]}
    pat = re.compile(_SESSION_FILE)
    stale = [f for d in (out, out / "left", out / "right") if d.is_dir() for f in d.iterdir()
             if f.is_file() and pat.match(f.name) and str(f.resolve()) not in keep]
    if not (out / "truth.json").is_file() and not args.force:
        raise OutputFileError(f"{out} is not empty and holds no runecal session (no truth.json): choose an empty "
                              "folder, or pass --force")
    for f in stale:
        f.unlink()
    if stale and not args.quiet:
        print(f"render: removed the earlier session's {len(stale)} view and truth files from {out}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from runecal.render import Look, sample_poses, sample_stereo_poses, sample_stereo_rig, write_session
    from runecal.render.scene import ViewTruth  # noqa: F401  (documents the truth type)
    from runecal.targets.model import read_target

    if args.views < 1:
        raise ValueError(f"--views must be >= 1, got {args.views}")
    changes = {name: getattr(args, "look_" + name) for name in LOOK_OPTIONS
               if getattr(args, "look_" + name, None) is not None}
    if changes.get("bayer") == "none":  # lets --bayer none turn a preset's mosaic off
        changes["bayer"] = None
    if args.motion_blur is not None:
        changes.update(motion_px=args.motion_blur[0], motion_deg=args.motion_blur[1])
    look = Look.preset(args.look, **changes) if args.look else Look(**changes)
    target = read_target(args.target)
    _prepare_folder(args)
    printed = _print(args, target)
    cam = _camera(args.camera)
    rng = np.random.default_rng(args.seed)  # poses; each view's noise has its own stream from the seed
    jobs = resolve_jobs(args.jobs)
    progress = not args.quiet and sys.stderr.isatty()  # per-image lines on a terminal only
    kw = dict(distance=tuple(args.distance_mm) if args.distance_mm else None, tilt_deg=tuple(args.tilt_deg),
              coverage=args.coverage, out_of_frame_fraction=args.out_of_frame)
    meta = {"command": "runecal render " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if len(sys.argv) > 2 else "",
            "seed": args.seed, "noise_streams": "numpy SeedSequence(seed).spawn(views): one per view",
            "views": args.views, "camera_spec": args.camera, "target_file": args.target,
            "pose_sampler": {k: (list(v) if isinstance(v, tuple) else v) for k, v in kw.items()}}
    if args.stereo:
        cam_r = _camera(args.camera_right) if args.camera_right else cam.replace(name=(cam.name or "camera") + "-right")
        rt_rl = sample_stereo_rig(args.baseline_mm, rng)
        poses = sample_stereo_poses(cam, cam_r, rt_rl, target, args.views, rng, **kw)
        meta.update(stereo=True, baseline_mm=args.baseline_mm, camera_right_spec=args.camera_right)
        out = write_session(args.out, target, (cam, cam_r), poses, look, progress=progress,
                            rt_right_left=rt_rl, meta=meta, printed=printed, seed=args.seed, jobs=jobs)
    else:
        poses = sample_poses(cam, target, args.views, rng, **kw)
        out = write_session(args.out, target, cam, poses, look, progress=progress, meta=meta,
                            printed=printed, seed=args.seed, jobs=jobs)
    from runecal.render import read_truth

    truths, _ = read_truth(out)
    n_vis = sum(t.n_visible for t in truths)
    print(f"wrote {len(truths)} images ({n_vis} visible points) to {out}")
    return 0
