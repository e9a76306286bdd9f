"""Run the whole pipeline on a built-in rendered session and compare with the truth.

    runecal demo [-o DIR] [--views N] [--seed S] [--model opencv5] [-j N] [--quiet]

Renders a RUNE-129 A4 board seen by the built-in 'strong' camera (1280x960, f = 900 px,
k1 = -0.35) in N views (default 20; blur 0.6 px, noise 2 grey levels), writes the images and
the target to DIR (default runecal-demo), detects, calibrates (Zhang -> mrcal refinement ->
re-localisation loop -> final solve), writes DIR/camera.yaml (+ .json, .cameramodel) and the
report DIR/report/index.html, and prints recovered vs true parameters and the projection
error against the true camera (RMS over the image, after the rotation fit).
"""

from __future__ import annotations

import argparse

from . import add_jobs_argument, resolve_jobs

HELP = "render a built-in session, detect, calibrate, report; print errors vs the truth"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..calibrate.solve import LENS_MODEL_CHOICES

    parser.add_argument("-o", "--output", default="runecal-demo", metavar="DIR",
                        help="output folder (default runecal-demo): images/, target.json, camera.yaml, report/")
    parser.add_argument("--views", type=int, default=20, help="number of views (default 20)")
    parser.add_argument("--seed", type=int, default=1, help="random seed of poses and noise (default 1)")
    parser.add_argument("--model", default="opencv5", choices=LENS_MODEL_CHOICES,
                        help="lens model (default opencv5)")
    parser.add_argument("--iterations", type=int, default=5, help="re-localisation iterations (default 5)")
    parser.add_argument("--look", default="plain", choices=("plain", "photo"),
                        help="how the camera renders: plain (linear, grey, blur 0.6 px, noise 2) or photo (a "
                             "phone-like JPEG camera: Bayer, sRGB, shot noise, JPEG 95, lateral colour; "
                             "docs/render.md)")
    parser.add_argument("--print", dest="print_", default="flat", choices=("flat", "laser"),
                        help="how the target was printed: flat (exact, flat) or laser (an office print taped to "
                             "a board: x/y scale +0.12 %% / -0.09 %%, bow 1.5 / 0.5 mm, toner spread 0.04 mm)")
    add_jobs_argument(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress output (none either when stderr is not "
                                                                "a terminal)")


def run(args: argparse.Namespace) -> int:
    import sys
    import time
    from pathlib import Path

    import numpy as np

    from ..workflows.mono import run_mono
    from ..camera import builtin_camera
    from ..render import Look, sample_poses, write_session
    from ..targets.layout import rune_board
    from ..targets.model import write_target

    args.jobs = resolve_jobs(args.jobs)
    if args.views < 3:
        raise ValueError(f"--views must be >= 3, got {args.views}")
    from ..fileio import ensure_folder

    out = Path(args.output)
    ensure_folder(out)
    # the demo owns DIR/images: an earlier demo's views would otherwise be calibrated too
    images = out / "images"
    if images.is_dir():
        for f in images.glob("view_*"):
            if f.is_file():
                f.unlink()
    t0 = time.perf_counter()
    target = rune_board(family="rune129", sheet="A4")
    write_target(out / "target.json", target)
    cam = builtin_camera("strong")
    rng = np.random.default_rng(args.seed)
    # A careful session: the board fills a good part of the frame (300-560 mm: its smallest dots
    # stay >= ~1.5 px across), tilted up to 45 deg, and it is moved into every corner.
    poses = sample_poses(cam, target, args.views, rng, distance=(300.0, 560.0), tilt_deg=(5.0, 45.0))
    from ..camera import read_camera
    from ..render.look import Print

    look = Look(blur_sigma_px=0.6, noise_sigma=2.0) if args.look == "plain" else Look.preset("photo")
    printed = Print.preset(args.print_, target.sheet_size)
    if not args.quiet:
        print(f"demo: rendering {args.views} views -> {out / 'images'}", file=sys.stderr)
    # every view's noise from its own stream of the seed: rendered on every core, the same images
    write_session(out / "images", target, cam, poses, look=look, progress=not args.quiet, printed=printed,
                  seed=args.seed, jobs=args.jobs,
                  meta={"command": "runecal demo", "seed": args.seed, "look": args.look, "print": args.print_})
    # the truth is the camera the images' grey conversion sees (lateral colour moves it a little)
    cam = read_camera(out / "images" / "camera.yaml")
    t_render = time.perf_counter() - t0
    print(f"rendered {args.views} views of {target.name or 'RUNE-129 A4'} with builtin-strong in {t_render:.1f} s "
          f"-> {out / 'images'}; detecting and calibrating", file=sys.stderr)
    res = run_mono([str(out / "images")], str(out / "target.json"), str(out / "camera.yaml"),
                   model=args.model, iterations=args.iterations, jobs=args.jobs,
                   report=str(out / "report"), progress=not args.quiet, truth=cam,
                   argv=["runecal", "demo"] + sys.argv[2:])
    print(res.summary, end="")
    if printed.sheet is not None:
        d = printed.sheet
        print(f"true print: x/y scale {d.scale_x / d.scale_y:.6f}, bow "
              + " / ".join(f"{b:+.3f}" for b in d.bow_mm()) + " mm (x / y)")
    for n in res.notes:
        print(f"note: {n}")
    print(res.weights.text())
    t = res.timings_s
    print(f"time: render {t_render:.1f} s, detect {t['detect']:.1f} s, calibrate + refine {t['calibrate']:.1f} s")
    print("wrote " + ", ".join(res.written))
    return 0
