"""Benchmark: what real cameras and real prints cost, one effect at a time -> reports/realism.md + .json.

    .venv/bin/python scripts/bench_realism.py [--quick] [--views 20] [--seeds 0] [-j 2]
        [--cameras strong,mild] [--effects clean,bayer,...] [--workdir /tmp/runecal-realism]

Every row renders one session of the RUNE-129 A4 board (``targets/rune129_a4.json``'s layout)
through a built-in camera with one effect of a photographed print turned on (or all of them:
``photo`` = the camera look ``Look.preset('photo')``, ``laser`` = the print ``Print.preset
('laser')``, ``all`` = both), then runs ``runecal calibrate``'s own workflow on it
(:func:`runecal.workflows.mono.run_mono`: camera-less two-pass detection, Zhang,
mrcal, the target's deformation, the re-localisation loop) with its defaults. The same poses
with the same look and print feed OpenCV's best chessboard pipeline (``findChessboardCornersSB``
with ``CALIB_CB_ACCURACY``, ``calibrateCamera``, opencv5) on a 9x6 chessboard of the same sheet.

Measured per row:

- recall: dots in the final observations / dots whose whole image is in frame and unoccluded
  (truth.json); wrong dots: observations more than 2 px from their own dot's truth;
- dot-centre RMS (per coordinate, px) of the detector's centres and of the loop's final centres
  against the truth (the projection of each printed dot's centre on the physical sheet, through
  the camera that the BT.601 luminance sees);
- calibration: projection error vs the true camera (RMS over a 40x30 grid after the rotation
  fit), the worst intrinsic error in its own sigmas, rejected dots;
- the target's estimated deformation against the truth: x/y scale ratio (ppm) and bow (mm).

The truth camera of a colour session is the one its ``camera.yaml`` records (the luminance
camera, which differs from the green channel's by lateral colour).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from _exp_common import code_hash

ROOT = Path(__file__).resolve().parents[1]

#: Camera-side effects: Look fields changed from the plain render (blur 0.6 px, noise 2).
CAMERA_EFFECTS = {
    "clean": {},
    "bayer": {"bayer": "ea"},
    "tone-srgb": {"tone": "srgb"},
    "tone-scurve": {"tone": "scurve"},
    "jpeg90": {"jpeg_quality": 90},
    "shot-noise": {"noise_sigma": 0.0, "full_well_e": 6000.0, "read_noise_e": 3.0},
    "lateral-colour": {"bayer": "ea", "ca_red": 1.0002, "ca_blue": 0.9998},
    "depth-defocus": {"aperture_mm": 2.4},
    "motion-blur": {"motion_px": 1.5, "motion_deg": 30.0},
}
#: Print-side effects (runecal.render.Print.make arguments).
PRINT_EFFECTS = {
    "dot-gain": {"dot_gain_mm": 0.04},
    "print-scale": {"scale_x": 1.0012, "scale_y": 0.9991},
    "bow": {"bow_x": 1.5, "bow_y": 0.5},
}
COMBINED = ("photo", "laser", "all")
#: What in runecal answers each effect (the mechanism, not a measurement).
REMEDY = {
    "clean": "-",
    "bayer": "grey = BT.601 of the demosaiced image; the edge model's free blur absorbs the demosaic's softening",
    "tone-srgb": "the tone response is undone before edge fitting (DetectParams.response)",
    "tone-scurve": "as tone-srgb; an S-curve is not sRGB, so only the response estimate can follow it",
    "jpeg90": "nothing specific: the block noise averages over a dot's edge",
    "shot-noise": "nothing specific: weighted edge fits",
    "lateral-colour": "truth and calibration are the luminance camera; --channel green for strong colour",
    "depth-defocus": "the edge model's blur is fitted per dot",
    "motion-blur": "the edge model's blur is fitted per dot (isotropic: a residual bias along the motion)",
    "dot-gain": "the dot radius is free in the edge model and the re-localisation",
    "print-scale": "the target model's x/y scale (calibrate --deformation)",
    "bow": "the target model's height field (calibrate --deformation)",
    "photo": "all camera-side remedies",
    "laser": "the target model, free radius",
    "all": "all of the above",
}
ALL_EFFECTS = tuple(CAMERA_EFFECTS) + tuple(PRINT_EFFECTS) + COMBINED
#: Rows that also get the chessboard baseline (it costs a second render per view).
CHESS_ROWS = ("clean", "photo", "laser", "all")


def look_and_print(effect: str, sheet):
    from runecal.render import Look
    from runecal.render.look import Print

    if effect in CAMERA_EFFECTS:
        return Look(**CAMERA_EFFECTS[effect]), None
    if effect in PRINT_EFFECTS:
        return Look(), Print.make(sheet, **PRINT_EFFECTS[effect])
    look = Look.preset("photo") if effect in ("photo", "all") else Look()
    printed = Print.preset("laser", sheet) if effect in ("laser", "all") else None
    return look, printed


def _key(*parts) -> str:
    return hashlib.sha1(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:12]


def render_session(folder: Path, target, cam, poses, look, printed, seed: int) -> Path:
    """Write (or reuse) a rendered session; its key covers everything that made it.

    That is the inputs and the code that writes a session (``runecal/render``, the PNG writer
    ``runecal/imageio.py``): a session written by other code, e.g. before the PNGs declared
    their tone curve, is rendered again (the same pixels: the seed is part of the key).
    """
    from runecal import __version__
    from runecal.render.session import write_session

    key = _key(__version__, code_hash(("render", "imageio.py")), target.to_dict(), cam.to_dict(), poses.tolist(),
               look.to_dict(), None if printed is None else printed.to_dict(), seed)
    stamp = folder / "KEY"
    if stamp.exists() and stamp.read_text() == key:
        return folder
    write_session(folder, target, cam, poses, look, rng=np.random.default_rng(seed), progress=False, printed=printed)
    stamp.write_text(key)
    return folder


def chessboard_baseline(folder: Path, board, size):
    """OpenCV's best chessboard pipeline (SB + ACCURACY, calibrateCamera) on a rendered session's
    images, read as grey."""
    import cv2

    from runecal.testing.baselines import opencv_chessboard_calibrate

    files = sorted(folder.glob("view_*.png"))
    cal, _ = opencv_chessboard_calibrate([cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files], board.corner_xyz,
                                         board.corners_shape, size)
    return cal.camera, cal.n_views, len(files)


def _centre_errors(obs, truths):
    """Per-coordinate errors of observed centres against the truth, and the gross ones.

    Observations hold only the images where the target was found: each view is matched to its
    truth by the image's file name.
    """
    by_name = {Path(t.image).name: t for t in truths}
    errs = []
    wrong = 0
    for v in range(obs.n_views):
        t = by_name[Path(obs.names[v]).name].dot_xy[obs.point_index[v]]
        e = obs.q[v] - t
        d = np.linalg.norm(e, axis=1)
        wrong += int(np.sum(~(d <= 2.0)))
        errs.append(e[d <= 2.0])
    e = np.concatenate(errs) if errs else np.zeros((0, 2))
    return (float(np.sqrt(np.mean(e ** 2))) if len(e) else float("nan")), wrong


def row_session(cam_name: str, effect: str, n_views: int, seed: int, workdir: Path):
    """The rendered RUNE session of one row (rendered or reused, :func:`render_session`).

    Returns ``(folder, base, cam, poses, look, printed)``: the session folder, the row's work
    folder, the camera, the poses, the look and the print it was rendered with.
    """
    from runecal.camera import builtin_camera
    from runecal.render import sample_poses
    from runecal.targets.layout import rune_board

    cam = builtin_camera(cam_name)
    rune = rune_board(family="rune129", sheet="A4")
    poses = sample_poses(cam, rune, n_views, np.random.default_rng([seed, n_views]))
    look, printed = look_and_print(effect, rune.sheet_size)
    base = workdir / f"{cam_name}_{n_views}_{seed}_{effect}"
    folder = render_session(base / "rune", rune, cam, poses, look, printed, seed)
    return folder, base, cam, poses, look, printed


def run_row(cam_name: str, effect: str, n_views: int, seed: int, jobs: int, workdir: Path, chess: bool) -> dict:
    from runecal.workflows.mono import run_mono
    from runecal.calibrate.uncertainty import INTRINSIC_NAMES, intrinsics_vector, projection_error_vs_truth
    from runecal.camera import read_camera
    from runecal.render.session import read_print, read_truth
    from runecal.targets.layout import chessboard

    t0 = time.perf_counter()
    folder, base, cam, poses, look, printed = row_session(cam_name, effect, n_views, seed, workdir)
    t_render = time.perf_counter() - t0
    truth_cam = read_camera(folder / "camera.yaml")
    truths, _ = read_truth(folder)
    t0 = time.perf_counter()
    res = run_mono([str(folder)], str(folder / "target.json"), str(base / "out" / "camera.yaml"),
                   jobs=jobs, progress=False, truth=truth_cam)
    t_cal = time.perf_counter() - t0
    r = res.result
    visible = sum(int(t.dot_visible.sum()) for t in truths)
    det_rms, det_wrong = _centre_errors(res.observations, truths)
    fin_rms, fin_wrong = _centre_errors(r.observations, truths)
    names = INTRINSIC_NAMES(len(r.camera.dist))
    err = intrinsics_vector(r.camera) - intrinsics_vector(truth_cam)
    z = [abs(e) / r.sigma[n] for e, n in zip(err, names) if r.sigma.get(n, 0) > 0]
    row = {"camera": cam_name, "effect": effect, "views": n_views, "seed": seed, "render_s": t_render,
           "calibrate_s": t_cal,
           "rune": {"views_used": int(np.isfinite(r.rt_cam_board[:, 0]).sum()), "dots_used": r.n_inliers,
                    "dots_observed": r.observations.n_observations, "dots_visible": visible,
                    "recall": r.observations.n_observations / max(visible, 1),
                    "wrong_dots_detector": det_wrong, "wrong_dots_final": fin_wrong,
                    "centre_rms_detector_px": det_rms, "centre_rms_final_px": fin_rms,
                    "rejected_dots": len(r.rejected_points), "rms_per_coordinate_px": r.rms_per_coordinate_px,
                    "projection_error_px": projection_error_vs_truth(r.camera, truth_cam)[0],
                    "max_param_error_sigma": float(max(z)) if z else None,
                    "param_errors": dict(zip(names, err.tolist())), "sigma": r.sigma,
                    "warnings": list(r.warnings)}}
    true_def = read_print(folder).deformation if printed is not None else None
    fit = r.deformation
    d = {"model": fit.model.name if fit else "none"}
    if fit:
        est = fit.deformation
        d["scale_ratio_ppm"] = 1e6 * (est.scale_x / est.scale_y - 1)
        d["bow_x_mm"], d["bow_y_mm"] = est.bow_mm()
        d["summary"] = fit.summary()
    if true_def is not None:
        d["true_scale_ratio_ppm"] = 1e6 * (true_def.scale_x / true_def.scale_y - 1)
        d["true_bow_x_mm"], d["true_bow_y_mm"] = true_def.bow_mm()
    row["deformation"] = d
    if chess:
        board = chessboard(inner=(9, 6), square=25.0, sheet="A4")
        cfold = render_session(base / "chess", board, cam, poses, look, printed, seed + 1000)
        ccam, n_ok, n_all = chessboard_baseline(cfold, board, cam.size)
        row["chessboard"] = None if ccam is None else {
            "views_detected": n_ok, "views": n_all, "rms_per_point_px": ccam.extra["rms_per_point_px"],
            "projection_error_px": projection_error_vs_truth(ccam, read_camera(cfold / "camera.yaml"))[0]}
    return row


def _f(v, fmt="{:.4f}"):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


#: The targets of the headline sessions (strong lens, every effect on, ``--headline-views``).
TARGETS = {"centre_rms_px": 0.015, "projection_error_px": 0.01, "bow_mm": 0.05, "chessboard_ratio": 20.0}


def _headline(rows: list[dict], args) -> list[str]:
    """The headline sessions' verdicts, judged on every seed (a target met by one lucky seed is
    not met)."""
    hv = getattr(args, "headline_views", 0)
    hs = [r for r in rows if r["camera"] == "strong" and r["effect"] == "all" and r["views"] == hv]
    if not hs:
        return []
    pe = np.array([r["rune"]["projection_error_px"] for r in hs])
    ce = np.array([r["rune"]["centre_rms_final_px"] for r in hs])
    bow = np.array([max(abs(r["deformation"].get("bow_x_mm", np.nan) - r["deformation"].get("true_bow_x_mm", 0.0)),
                        abs(r["deformation"].get("bow_y_mm", np.nan) - r["deformation"].get("true_bow_y_mm", 0.0)))
                    for r in hs])
    ratio = np.array([(r["chessboard"] or {}).get("projection_error_px", np.nan) / r["rune"]["projection_error_px"]
                      if r.get("chessboard") else np.nan for r in hs])
    T = TARGETS

    def verdict(x, target, below=True):
        ok = (x <= target) if below else (x >= target)
        return f"{int(ok.sum())} of {len(x)} sessions"

    seeds = ", ".join(str(r["seed"]) for r in hs)
    return ["", f"Headline: strong lens, every effect on, {hv} views, seeds {seeds} "
            f"(median / worst over the sessions; each session is one row of the table):", "",
            "| target | median | worst | met in |", "|---|---|---|---|",
            f"| dot-centre RMS <= {T['centre_rms_px']} px | {np.median(ce):.4f} | {ce.max():.4f} | "
            f"{verdict(ce, T['centre_rms_px'])} |",
            f"| projection error <= {T['projection_error_px']} px | {np.median(pe):.4f} | {pe.max():.4f} | "
            f"{verdict(pe, T['projection_error_px'])} |",
            f"| bow within {T['bow_mm']} mm | {np.median(bow):.4f} | {bow.max():.4f} | {verdict(bow, T['bow_mm'])} |",
            f"| RUNE >= {T['chessboard_ratio']:.0f}x better than the chessboard | {np.nanmedian(ratio):.0f}x | "
            f"{np.nanmin(ratio):.0f}x | {verdict(ratio, T['chessboard_ratio'], below=False)} |"]


def write_report(rows: list[dict], args, elapsed: float) -> None:
    from runecal import __version__
    from runecal.fileio import write_json, write_text

    cmd = "scripts/bench_realism.py " + " ".join(a for a in sys.argv[1:] if a != "--resume")
    lines = [f"# What real cameras and prints cost (runecal {__version__})", "",
             f"Regenerate: `.venv/bin/python {cmd}` ({elapsed / 60:.1f} min here for the rows this run computed; "
             "`--resume` keeps the rows of an earlier run). Every row is one rendered "
             "session of the RUNE-129 A4 board calibrated by `runecal calibrate`'s own workflow with its defaults "
             "(camera-less two-pass detection, the target's deformation estimated, the loop); see the script's "
             "docstring for the effects and the metrics. Centre RMS and projection errors are per coordinate / "
             "RMS over the image, in pixels, against the exact truth.", "",
             "| camera | effect | views used | recall | wrong dots | centre RMS detector | centre RMS final | "
             "rejected | projection error | worst param (sigma) | deformation model | x/y scale ppm (true) | "
             "bow x / y mm (true) | chessboard projection error | RUNE advantage | cost vs clean: centres / projection "
             "| what answers it |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    clean = {(r["camera"], r["views"]): r["rune"] for r in rows if r["effect"] == "clean"}
    for r in rows:
        ru, d, cb = r["rune"], r["deformation"], r.get("chessboard")
        scale = _f(d.get("scale_ratio_ppm"), "{:+.0f}") + (f" ({d['true_scale_ratio_ppm']:+.0f})"
                                                          if "true_scale_ratio_ppm" in d else "")
        bow = (_f(d.get("bow_x_mm"), "{:+.3f}") + " / " + _f(d.get("bow_y_mm"), "{:+.3f}")
               + (f" ({d['true_bow_x_mm']:+.2f} / {d['true_bow_y_mm']:+.2f})" if "true_bow_x_mm" in d else ""))
        cbe = cb["projection_error_px"] if cb else None
        adv = (f"{cbe / ru['projection_error_px']:.0f}x" if cbe and ru["projection_error_px"] > 0 else "-")
        c = clean.get((r["camera"], r["views"]))
        cost = "-" if c is None or r["effect"] == "clean" else (
            f"{ru['centre_rms_final_px'] / c['centre_rms_final_px']:.2f}x / "
            f"{ru['projection_error_px'] / c['projection_error_px']:.2f}x")
        lines.append(
            f"| {r['camera']} | {r['effect']} | {ru['views_used']}/{r['views']} | {100 * ru['recall']:.1f} % | "
            f"{ru['wrong_dots_final']} | {_f(ru['centre_rms_detector_px'])} | {_f(ru['centre_rms_final_px'])} | "
            f"{ru['rejected_dots']} | {_f(ru['projection_error_px'])} | {_f(ru['max_param_error_sigma'], '{:.1f}')} | "
            f"{d['model']} | {scale} | {bow} | {_f(cbe)} | {adv} | {cost} | {REMEDY.get(r['effect'], '')} |")
    lines += _headline(rows, args)
    lines += ["", "Per-row parameters, sigmas, warnings and the deformation's own sigmas are in "
              "`reports/realism.json`.", ""]
    out = ROOT / "reports"
    write_json(out / "realism.json", {"runecal": __version__, "command": cmd, "elapsed_s": elapsed,
                                      "camera_effects": CAMERA_EFFECTS, "print_effects": PRINT_EFFECTS,
                                      "rows": rows})
    write_text(out / "realism.md", "\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="strong lens, clean and all, 12 views")
    ap.add_argument("--cameras", default="strong,mild")
    ap.add_argument("--effects", default=",".join(ALL_EFFECTS))
    ap.add_argument("--mild-effects", default="clean,photo,laser,all", help="effects run with the mild lens")
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--workdir", default="/tmp/runecal-realism")
    ap.add_argument("--no-chessboard", action="store_true")
    ap.add_argument("--resume", action="store_true",
                    help="keep the rows reports/realism.json already holds (same camera, effect, seed, views)")
    ap.add_argument("--render-only", action="store_true",
                    help="only render (and cache) the sessions, last row first; no report")
    ap.add_argument("--headline-views", type=int, default=30,
                    help="also run the strong lens with every effect on at this many views (0: not)")
    ap.add_argument("--headline-seeds", default="0,1,2,3",
                    help="seeds of the headline sessions (the targets are judged on every one of them)")
    args = ap.parse_args(argv)
    if args.quick:
        args.cameras, args.effects, args.views = "strong", "clean,all", 12
    effects = [e for e in args.effects.split(",") if e]
    bad = [e for e in effects if e not in ALL_EFFECTS]
    if bad:
        ap.error(f"unknown effects {bad}; known: {', '.join(ALL_EFFECTS)}")
    t0 = time.perf_counter()
    rows = []
    jobs = []
    done = {}
    if args.resume and (ROOT / "reports" / "realism.json").exists():
        for r in json.loads((ROOT / "reports" / "realism.json").read_text())["rows"]:
            done[(r["camera"], r["effect"], r["seed"], r["views"])] = r
    for cam in args.cameras.split(","):
        for e in effects if cam == "strong" else [e for e in args.mild_effects.split(",") if e in effects]:
            for s in (int(x) for x in args.seeds.split(",")):
                jobs.append((cam, e, s, args.views))
    if args.headline_views and not args.quick:
        jobs += [("strong", "all", int(x), args.headline_views) for x in args.headline_seeds.split(",")]
    if args.render_only:
        from runecal.camera import builtin_camera
        from runecal.render import sample_poses
        from runecal.targets.layout import chessboard, rune_board

        for cam_name, e, s, nv in reversed(jobs):
            cam = builtin_camera(cam_name)
            rune = rune_board(family="rune129", sheet="A4")
            poses = sample_poses(cam, rune, nv, np.random.default_rng([s, nv]))
            look, printed = look_and_print(e, rune.sheet_size)
            base = Path(args.workdir) / f"{cam_name}_{nv}_{s}_{e}"
            print(f"render {base.name}", file=sys.stderr, flush=True)
            render_session(base / "rune", rune, cam, poses, look, printed, s)
            if not args.no_chessboard and e in CHESS_ROWS:
                render_session(base / "chess", chessboard(inner=(9, 6), square=25.0, sheet="A4"), cam, poses, look,
                               printed, s + 1000)
        return 0
    for i, (cam, e, s, nv) in enumerate(jobs):
        if (cam, e, s, nv) in done:
            rows.append(done[(cam, e, s, nv)])
            continue
        print(f"[{i + 1}/{len(jobs)}] {cam} {e} seed {s}, {nv} views", file=sys.stderr, flush=True)
        row = run_row(cam, e, nv, s, args.jobs, Path(args.workdir),
                      chess=not args.no_chessboard and e in CHESS_ROWS)
        print(f"    projection error {row['rune']['projection_error_px']:.4f} px, centre RMS "
              f"{row['rune']['centre_rms_final_px']:.4f} px, deformation {row['deformation']['model']}",
              file=sys.stderr, flush=True)
        rows.append(row)
        write_report(rows, args, time.perf_counter() - t0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
