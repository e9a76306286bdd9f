"""Detect RUNE tags in images and write their dots as calibration observations.

    runecal detect --target T.json [--camera C.yaml | --focal F] [-j N] [--draw DIR]
                   [--response linear|srgb|gamma:G|auto] [--channel gray|green|red|blue]
                   IMAGES... -o detections.json

IMAGES are files or folders (their .png/.jpg/.tif/... files, sorted). Without --camera or
--focal the focal length is estimated per image (principal point at the image centre; the
paper's section 2.2, refined from the decoded tags) and reported. The camera's tone curve is
undone before the edges are fitted (--response; auto estimates it per image and reports it,
with the image's blur, in detections.json); colour images are converted to BT.601 grey, or
one channel is used (--channel).

Output (detections.json, see docs/detect.md): per image its size, per tag family, id (runecal
and original numbering), rotation, errors, erasures, margin, homography, pose and dots with
"xy" (best estimate of the projected dot centre: bias-corrected when a pose is known) and
"xy_ellipse" (fitted ellipse centre), plus timings per stage. A bad or unreadable image is
reported and skipped. Prints one summary line per image with --verbose, and a total:

    detect: 12 images, 12 with tags, 24 tags, 0 skipped -> detections.json

Files: -o (and the --draw overlays) may not be a file this command reads (the target, the
camera, an image); an existing -o that is not a runecal detections file is kept unless --force.
The outputs are written together, and only when the run succeeds: if no image can be read, or
an overlay cannot be written, the previous files stay as they were. Images above --max-pixels
(default 250 MP) are refused from their header, before decoding.
"""

from __future__ import annotations

import argparse

from . import add_jobs_argument, resolve_jobs

HELP = "detect RUNE tags in images -> detections.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("images", nargs="+", metavar="IMAGES", help="image files or folders")
    p.add_argument("--target", required=True, help="target JSON written by 'runecal target'")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--camera", help="camera file (OpenCV YAML); skips the focal estimate")
    g.add_argument("--focal", type=float, help="focal length, pixels (principal point at the image centre)")
    p.add_argument("-o", "--output", required=True, help="detections JSON to write")
    add_jobs_argument(p)
    p.add_argument("--draw", metavar="DIR", help="write overlays (dots, ids, slots) into DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar (none either when stderr is not a terminal)")
    p.add_argument("--no-progress", action="store_true", help="deprecated spelling of --quiet (kept for one release)")
    p.add_argument("--verbose", "-v", action="store_true", help="one line per image")
    p.add_argument("--response", default="auto", metavar="R",
                   help="tone response undone before fitting edges: linear | srgb | gamma:<g> | auto "
                        "(default auto: estimated per image from the dots' edge profiles)")
    p.add_argument("--channel", default="gray", choices=("gray", "green", "red", "blue"),
                   help="grey conversion of colour images (default gray: BT.601 luminance; green "
                        "for lenses with strong lateral colour)")
    from ..fileio import add_force_argument
    from ..imageio import add_max_pixels_argument

    add_max_pixels_argument(p)
    add_force_argument(p)


def run(args) -> int:
    import sys
    from pathlib import Path

    from ..camera import read_camera
    from dataclasses import replace

    from ..detect.io import FORMAT, draw_detections, write_detections
    from ..detect.pipeline import DetectParams, iter_detect_paths, read_image
    from ..workflows.files import list_images
    from ..errors import DetectionError, InputFileError
    from ..fileio import OutputSet, check_outputs, check_replaceable, input_files
    from ..imageio import set_max_pixels
    from ..targets import read_target

    args.jobs = resolve_jobs(args.jobs)
    if args.no_progress:
        print("runecal detect: note: --no-progress is deprecated, use --quiet", file=sys.stderr)
        args.quiet = True
    if args.focal is not None and not (args.focal > 0 and args.focal < float("inf")):
        raise ValueError(f"--focal must be a positive number of pixels, got {args.focal}")
    set_max_pixels(args.max_pixels)
    target = read_target(args.target)
    if target.kind != "rune" or not target.tags:
        raise InputFileError(f"{args.target} is not a RUNE target (kind {target.kind!r})")
    camera = read_camera(args.camera) if args.camera else None
    files = list_images(args.images)
    if not files:
        raise InputFileError("no image files found in " + " ".join(args.images))
    overlays = {f: Path(args.draw) / (Path(f).stem + ".detect.png") for f in files} if args.draw else {}
    check_outputs([args.output, *overlays.values()], input_files([args.target, args.camera, *files]))
    check_replaceable(args.output, [FORMAT], args.force, what="detections file")
    params = DetectParams(response=args.response, channel=args.channel)  # ValueError: one line
    cmd = "runecal detect " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else None
    # Streamed: each image's result is written (and its overlay drawn) as it arrives, then only
    # a summary of it is kept (``dets``: no dots), so memory does not grow with the images.
    dets, lines = [], []
    n_tags = n_found = n_skip = 0

    def on_image(d):
        nonlocal n_tags, n_found, n_skip
        n_tags += len(d.tags)
        n_found += bool(d)
        n_skip += bool(d.skipped)
        if d.skipped:
            lines.append((sys.stderr, f"detect: skipped {d.path}: {d.reason}"))
        elif args.verbose:
            ids = ", ".join(f"{t.family}:{t.id}" for t in d.tags) or d.reason
            lines.append((sys.stdout, f"{d.path}: {len(d.tags)} tags ({ids}), "
                                      f"{d.timings_ms.get('total', 0):.1f} ms, {d.cpu_ms.get('total', 0):.1f} ms CPU"))
        if args.draw and not d.skipped:
            img = read_image(d.path)
            if img is not None:
                def png(tmp, d=d, img=img):
                    import cv2

                    ok, buf = cv2.imencode(".png", draw_detections(img, d, target))
                    if not ok:
                        raise DetectionError(f"cannot encode the overlay of {d.path}")
                    tmp.write_bytes(buf.tobytes())

                out.add(overlays[d.path], png)
        dets.append(replace(d, tags=(), board=None, ellipses=None))

    # detections.json and the overlays are one output set: a failure leaves the old ones
    with OutputSet() as out:
        out.add(args.output, lambda tmp: write_detections(
            tmp, iter_detect_paths(files, target, camera=camera, focal=args.focal, params=params,
                                   jobs=args.jobs, progress=not args.quiet),
            target, params, on_image=on_image, target_path=args.target, camera=camera, command=cmd))
        for stream, line in lines:
            print(line, file=stream)
        if n_skip == len(dets):
            raise DetectionError(f"no image could be read ({dets[0].reason}); nothing written")
        out.commit()
    print(f"detect: {len(dets)} images, {n_found} with tags, {n_tags} tags, "
          f"{n_skip} skipped -> {args.output}")
    unsure = [d for d in dets if d.response_estimate is not None and not d.response_estimate.determined]
    if unsure:
        print(f"detect: warning: the tone response could not be measured in {len(unsure)} of {len(dets)} "
              f"images ({unsure[0].path}: {unsure[0].response_estimate.reason}); they were taken as "
              f"linear: pass --response srgb for camera JPEGs, --response linear for raw data",
              file=sys.stderr)
    return 0
