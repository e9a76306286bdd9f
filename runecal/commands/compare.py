"""Compare two calibrations of one camera: parameters in sigmas, projection difference vs uncertainty.

    runecal compare A.yaml|A.cameramodel B.yaml|B.cameramodel [--report DIR]
                    [--distance D] [--focus-radius PX] [--gridn N] [--no-uncertainties]
    runecal compare --rune DIR --target T.json --chessboard DIR --board 9x6 [--square S]
                    [--model opencv5] [--report DIR] [--out DIR]

Prints the parameters side by side with their 1-sigma and the difference in units of
sqrt(sigma_A^2 + sigma_B^2); the projection difference from mrcal.projection_diff after fitting
the implied rotation between the two camera frames (the distance and focus region used are
printed); each model's projection uncertainty where it exists (a .cameramodel written by
runecal carries its optimisation inputs; an OpenCV .yaml does not: "not available"); the RMS
values with their definitions (per point = OpenCV's, per coordinate = mrcal's = per point /
sqrt 2).

--report DIR writes index.html, compare.json and PNG maps with contours (difference,
uncertainties on the same colour scale, difference / uncertainty), residual histograms and
coverage (when the sessions carry them).

--distance: the world distance along each ray, in the models' length unit (mm; squares for a
chessboard of unknown size); default infinity. --focus-radius: pixels around the image centre
used to fit the rotation when uncertainties are not used (default min(W, H) / 6, mrcal's).

The second form calibrates a folder of RUNE photos and a folder of chessboard photos of the
same camera (writing rune.yaml / chessboard.yaml and their .cameramodel into --out, default
the report folder or ./compare_out) and compares them.
"""

from __future__ import annotations

import argparse

HELP = "compare two calibrations (parameters, projection difference vs uncertainty)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("models", nargs="*", metavar="MODEL", help="two camera files (.yaml or .cameramodel)")
    parser.add_argument("--report", metavar="DIR", default=None, help="write the HTML report and figures here")
    parser.add_argument("--distance", type=float, default=None,
                        help="world distance along each ray (model length unit); default infinity")
    parser.add_argument("--focus-radius", type=float, default=None, metavar="PX",
                        help="radius of the rotation-fit disc when uncertainties are not used (default min(W,H)/6)")
    parser.add_argument("--gridn", type=int, default=60, help="grid points across the image (default 60)")
    parser.add_argument("--no-uncertainties", action="store_true",
                        help="fit the rotation on the focus disc even when uncertainties exist")
    parser.add_argument("--labels", nargs=2, default=None, metavar=("A", "B"), help="names of the two models")
    g = parser.add_argument_group("calibrate both first")
    g.add_argument("--rune", metavar="DIR", default=None, help="RUNE photos (folder or files)")
    g.add_argument("--target", default=None, help="RUNE target JSON")
    g.add_argument("--chessboard", metavar="DIR", default=None, help="chessboard photos (folder)")
    g.add_argument("--board", default=None, help="chessboard inner corners, e.g. 9x6")
    g.add_argument("--square", default=None, help="chessboard square size (default: 1 square)")
    from ..calibrate.solve import LENS_MODEL_CHOICES
    from . import add_jobs_argument

    g.add_argument("--model", default="opencv5", choices=LENS_MODEL_CHOICES,
                   help="lens model for both calibrations (default opencv5)")
    g.add_argument("-o", "--output", "--out", dest="out", default=None, metavar="DIR",
                   help="folder for the two calibrations' files")
    add_jobs_argument(g, "worker processes of the two calibrations")
    g.add_argument("--quiet", action="store_true", help="no progress while the two calibrations run")


def _check_session(s) -> None:
    """Refuse a model whose focal lengths or intrinsics are not finite positive numbers
    (an OpenCV file is checked on read; a .cameramodel here)."""
    import numpy as np

    from ..errors import CameraFileError

    intr = np.asarray(s.intrinsics, float)
    if len(intr) < 4 or not np.all(np.isfinite(intr)):
        bad = [n for n, v in zip(s.names, intr) if not np.isfinite(v)]
        raise CameraFileError(f"{s.source}: intrinsic {bad[0] if bad else '?'} is not finite")
    if not (intr[0] > 0 and intr[1] > 0):
        raise CameraFileError(f"{s.source}: focal lengths must be positive, got fx {intr[0]:g}, fy {intr[1]:g}")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    one_go = any(v is not None for v in (args.rune, args.chessboard, args.target, args.board))
    if one_go and args.models:
        raise ValueError("give either two model files or --rune/--chessboard, not both")
    if not one_go and len(args.models) != 2:
        raise ValueError(f"compare needs exactly two model files, got {len(args.models)}")
    if one_go:
        missing = [n for n, v in (("--rune", args.rune), ("--target", args.target), ("--chessboard", args.chessboard),
                                  ("--board", args.board)) if v is None]
        if missing:
            raise ValueError("the one-go form needs " + ", ".join(missing))
    if args.gridn < 4:
        raise ValueError(f"--gridn must be >= 4, got {args.gridn}")

    from ..compare import CompareParams, compare_sessions, load_session, session_from_result, summary_text, write_report

    params = CompareParams(gridn_width=args.gridn, distance=args.distance, focus_radius_px=args.focus_radius,
                           use_uncertainties=False if args.no_uncertainties else "auto")
    if one_go:
        from ..chessboard import parse_board, parse_square
        from ..workflows.chessboard import run_chessboard
        from ..workflows.mono import run_mono

        parse_board(args.board)
        parse_square(args.square)
        from ..fileio import check_outputs, input_files

        out = Path(args.out or args.report or "compare_out")
        check_outputs([out / f"{n}.{e}" for n in ("rune", "chessboard") for e in ("yaml", "json", "cameramodel")],
                      input_files([args.rune, args.chessboard, args.target]))
        from . import resolve_jobs

        jobs = resolve_jobs(args.jobs)
        r = run_mono([args.rune], args.target, str(out / "rune.yaml"), model=args.model,
                     progress=not args.quiet, jobs=jobs, report=str(out / "rune_report"))
        c = run_chessboard([args.chessboard], args.board, args.square, str(out / "chessboard.yaml"),
                           model=args.model, report=str(out / "chessboard_report"), jobs=jobs,
                           progress=not args.quiet)
        la, lb = args.labels or ("rune", "chessboard")
        a = session_from_result(r.result, la, source=str(out / "rune.cameramodel"))
        b = session_from_result(c.result, lb, source=str(out / "chessboard.cameramodel"))
        for n in c.notes[:1]:
            print(f"note: chessboard: {n}")
    else:
        la, lb = args.labels or (None, None)
        a = load_session(args.models[0], la)
        b = load_session(args.models[1], lb)
        if args.labels is None and a.label == b.label:
            a, b = load_session(args.models[0], "A"), load_session(args.models[1], "B")
    for s in (a, b):
        _check_session(s)
    comp = compare_sessions(a, b, params)
    print(summary_text(comp))
    if args.report:
        print(f"wrote {write_report(comp, args.report)}")
    return 0
