"""Robustness the chessboard cannot match -> reports/exp_robustness.md/.json and reports/exp/robust_*.png.

    .venv/bin/python scripts/exp_robustness.py [--full] [-j 2] [--camera mild] [--seed 11] [--out reports]

Calibration sessions in which the target is partly out of frame or partly occluded, with a
RUNE-129 A4 board and an A4 chessboard (10x6 inner corners, 25 mm squares) on the *same*
poses (both are A4 sheets, so one ``rt_cam_board`` places either). For every session: how many
views each method can use and the accuracy of the calibration from them.

View pools (a built-in camera, ``--camera``: 'mild' by default, or 'strong'; tilt 0-60 deg,
runecal's default Look), per seed:

* ``clean``  fully in frame (``sample_poses(..., out_of_frame_fraction=0)``);
* ``oof``    partly out of frame (``out_of_frame_fraction=1``: 50-90 % of the RUNE dots inside);
* ``card``   the clean poses with a blank white card 3 mm in front of the sheet covering a band
  of 25-45 % of the sheet from one side (the same physical occluder for both targets);
* ``thumb``  the clean poses with the renderer's own occluder, ``Look(occlude_fraction=0.3)``
  (RUNE: a wedge over 30 % of one tag's dots; chessboard: 30 % of the corners).

Sessions: ``clean``; ``oof-50`` / ``card-50`` (half the views clean, half affected);
``oof-100`` / ``card-100`` / ``thumb-100`` (every view affected).

RUNE views are detected as ``runecal calibrate`` detects a photo set (see ``detect_seeds``):
per seed, all its views of the four pools through the CLI's ``detect_two_pass`` (without a
camera, then again with the camera of a loop-free calibration of what that read); chessboards
once.

Methods: ``rune`` (runecal calibrate, no loop), ``rune+loop`` (image re-localisation loop),
``cv-classic`` / ``cv-sb`` (plain ``cv2.calibrateCamera`` on the views where OpenCV's classic /
SB detector finds the whole board), ``runecal-chess`` (runecal calibrate on the better
detector's corners). All opencv5.

Outputs for a camera other than 'mild' carry its name: ``exp_robustness_strong.md/.json``,
``exp/robust_sessions_strong.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

QUICK = dict(pool=8, seeds=1)
FULL = dict(pool=24, seeds=4)
SESSIONS = {"clean": (("clean", 1.0),), "oof-50": (("clean", 0.5), ("oof", 0.5)), "oof-100": (("oof", 1.0),),
            "card-50": (("clean", 0.5), ("card", 0.5)), "card-100": (("card", 1.0),), "thumb-100": (("thumb", 1.0),)}
POOLS = ("clean", "oof", "card", "thumb")
#: The camera whose outputs keep the plain names (reports/exp_robustness.md, exp/robust_sessions.png).
DEFAULT_CAMERA = "mild"


def output_paths(out: str | Path, camera: str) -> dict[str, Path]:
    """Report, JSON and figure paths under ``out``; a camera other than the default adds ``_<camera>``."""
    sfx = "" if camera == DEFAULT_CAMERA else f"_{camera}"
    out = Path(out)
    return {"md": out / f"exp_robustness{sfx}.md", "json": out / f"exp_robustness{sfx}.json",
            "fig": out / "exp" / f"robust_sessions{sfx}.png"}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--full", action="store_true", help=f"complete protocol {FULL}; default quick {QUICK}")
    p.add_argument("-j", "--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--seed", type=int, default=11, help="master seed (default 11)")
    p.add_argument("--pool", type=int, default=None, help="views per pool (overrides the preset)")
    p.add_argument("--camera", default=DEFAULT_CAMERA,
                   help=f"built-in camera of runecal.camera.builtin_camera, e.g. mild or strong (default {DEFAULT_CAMERA})")
    p.add_argument("--out", default="reports", help="report folder (default reports)")
    return p.parse_args(argv)


ARGS = parse_args() if __name__ == "__main__" else None

import numpy as np  # noqa: E402

from runecal.testing.baselines import opencv_calibrate  # noqa: E402
from runecal.testing.experiments import observations_from_lists, run_tasks  # noqa: E402
from runecal.testing.metrics import PARAM6, intrinsics6  # noqa: E402
from runecal.testing.targets import blank_card  # noqa: E402

from _exp_common import (SCRATCH, cached_result, chess_detect_cached, command_line,  # noqa: E402
                         render_cached, report_header, rune_detect_cached, rune_two_pass_cached, rune_usable)

METHODS = ("rune", "rune+loop", "cv-classic", "cv-sb", "runecal-chess")
MIN_POINTS = 12
# Filled before the worker processes fork (read-only there): targets, views, best_chess.
_DATA: dict = {}


def camera_description(cam) -> str:
    """One line from the camera object: size, K and the opencv5 distortion."""
    d = ", ".join(f"{k} = {v:g}" for k, v in zip(("k1", "k2", "p1", "p2", "k3"), np.asarray(cam.dist, float).ravel()))
    return (f"{cam.size[0]}x{cam.size[1]}, fx = {cam.fx:g}, fy = {cam.fy:g}, cx = {cam.cx:g}, cy = {cam.cy:g} px, "
            f"{d}")


def make_targets() -> dict:
    from runecal.targets import chessboard, rune_board

    return {"rune": rune_board("rune129", sheet="A4"), "chess": chessboard(inner=(10, 6), square=25.0, sheet="A4")}


def card_placement(sheet: tuple[float, float], rng: np.random.Generator) -> tuple:
    """A blank card over a band of 25-45 % of the sheet from a random side, 3 mm in front.

    Returns
    -------
    card : Target
    rt_board_card : (6,) float
        Card -> board transform (no rotation; z = -3 mm is towards the camera).
    """
    w, h = sheet
    side = int(rng.integers(4))
    f = rng.uniform(0.25, 0.45)
    over = 40.0  # the card reaches this far beyond the sheet
    if side in (0, 1):  # left / right band
        cw, ch = f * w + over, h + 2 * over
        x0 = -over if side == 0 else w - f * w
        y0 = -over
    else:  # top / bottom band
        cw, ch = w + 2 * over, f * h + over
        x0 = -over
        y0 = -over if side == 2 else h - f * h
    return blank_card(round(cw, 3), round(ch, 3)), np.array([0.0, 0.0, 0.0, x0, y0, -3.0]), {"side": side, "fraction": f}


def _render_task(t):
    cam_name, pool, i, rt, seed = t
    from runecal.camera import builtin_camera
    from runecal.render import Look, compose_rt

    cam = builtin_camera(cam_name)
    tg = _DATA["targets"]
    look = Look(occlude_fraction=0.3) if pool == "thumb" else Look()
    extra, info = [], {}
    if pool == "card":
        card, rt_bc, info = card_placement(tg["rune"].sheet_size, np.random.default_rng([seed, 7, i]))
        # runecal paints sheets far to near by the depth of their centres: lift the card towards the
        # camera (along the board normal) until its centre is nearer than the sheet's, at least 3 mm
        from runecal.camera import R_from_r, transform_points

        R = R_from_r(np.asarray(rt, float)[:3])
        w, h = tg["rune"].sheet_size
        c_card = np.array([rt_bc[3] + card.sheet_size[0] / 2, rt_bc[4] + card.sheet_size[1] / 2, 0.0])
        z_sheet = transform_points(rt, np.array([[w / 2, h / 2, 0.0]]))[0, 2]
        z_card = transform_points(rt, c_card[None])[0, 2]
        lift = max(3.0, (z_card - z_sheet + 5.0) / max(R[2, 2], 0.2))
        rt_bc = rt_bc.copy()
        rt_bc[5] = -lift
        info["lift_mm"] = float(lift)
        extra = [(card, compose_rt(rt, rt_bc))]
    out = {}
    for k, target in tg.items():
        v = render_cached(SCRATCH / "robust" / cam_name / pool / k, [(target, rt)] + extra, cam, look,
                          (seed, 1, POOLS.index(pool), i, 0 if k == "rune" else 1))
        if k == "rune":
            out[k] = (v, {"rune": rune_detect_cached(v, target)})
        else:
            out[k] = (v, {m: chess_detect_cached(v, target.corners_shape, m) for m in ("classic", "sb")})
    out["info"] = info
    return out


def detect_seeds(seeds, jobs: int) -> dict:
    """``runecal calibrate``'s detection of a photo set on every seed's RUNE views (in ``_DATA``, in place).

    Per seed, its RUNE views of the four pools are one photo set for the CLI's
    ``runecal.workflows.mono.detect_two_pass`` (through ``rune_two_pass_cached``: camera-less pass
    with the lens scan, loop-free calibration, second pass with its camera). Its detections replace
    the camera-less ones (kept as ``rune_camera_less``). Returns, per seed, the usable views of
    both and the passes' notes.
    """
    views = _DATA["views"]
    info = {}
    for seed in seeds:
        keys = [k for k in views if k[0] == seed]
        n_camera_less = sum(rune_usable(views[k]["rune"][1]["rune"], MIN_POINTS) for k in keys)
        dets, notes = rune_two_pass_cached([views[k]["rune"][0] for k in keys], _DATA["targets"]["rune"], jobs)
        for k, d in zip(keys, dets):
            views[k]["rune"][1].update(rune=d, rune_camera_less=views[k]["rune"][1]["rune"])
        info[seed] = {"views": len(keys), "views_camera_less_usable": n_camera_less,
                      "views_usable": sum(rune_usable(views[k]["rune"][1]["rune"], MIN_POINTS) for k in keys),
                      "notes": notes}
    return info


def _calib_task(t):
    cam_name, seed, session, method, views = t  # views: list of (pool, index)
    # the two-pass detections (a function of the images and the code, which the cache is keyed on)
    key = ("v4", cam_name, seed, session, method, [_DATA["views"][(seed, p, i)]["rune"][0].path for p, i in views],
           _DATA["best_chess"])
    return cached_result(SCRATCH / "robust" / cam_name / "calib", key, lambda: _calibrate(t))


def _calibrate(t):
    cam_name, seed, session, method, views = t
    from runecal.calibrate import CalibrationParams, calibrate, projection_error_vs_truth
    from runecal.camera import builtin_camera
    from runecal.errors import RunecalError

    truth = builtin_camera(cam_name)
    tg = _DATA["targets"]
    recs = [_DATA["views"][(seed, p, i)] for p, i in views]
    out = {"seed": seed, "session": session, "method": method, "views_total": len(views), "ok": False, "reason": ""}
    t0 = time.perf_counter()
    try:
        if method in ("rune", "rune+loop"):
            use = [(v, d["rune"]) for v, d in (r["rune"] for r in recs) if rune_usable(d["rune"], MIN_POINTS)]
            out["views_detected"] = len(use)
            out["points"] = int(sum(len(d["point_index"]) for _, d in use))
            if len(use) < 3:
                out["reason"] = f"{len(use)} usable views"
                return out
            obs = observations_from_lists([d["point_index"] for _, d in use], [d["xy"] for _, d in use], truth.size)
            reloc, params = None, CalibrationParams(max_iterations=0)
            if method == "rune+loop":
                from runecal.loop.relocalize import image_relocalizer

                reloc = image_relocalizer(lambda i: use[i][0].image(), tg["rune"], obs)
                params = CalibrationParams(max_iterations=5)
            res = calibrate(obs, tg["rune"].points, params, relocalize=reloc)
            cam = res.camera
            out["views_used"] = int(np.isfinite(res.rt_cam_board[:, 0]).sum())
        else:
            det = {"cv-classic": "classic", "cv-sb": "sb"}.get(method, _DATA["best_chess"])
            use = [d[det] for _, d in (r["chess"] for r in recs) if d[det]["found"]]
            out["views_detected"] = len(use)
            out["points"] = int(sum(len(d["corners"]) for d in use))
            if len(use) < 3:
                out["reason"] = f"{len(use)} views with the whole board found"
                return out
            idx = [np.arange(len(d["corners"])) for d in use]
            qs = [d["corners"] for d in use]
            if method.startswith("cv-"):
                cv = opencv_calibrate([tg["chess"].points[np.asarray(i, int)] for i in idx], qs, truth.size)
                cam = cv.camera
                if cam is None:
                    out["reason"] = cv.reason
                    return out
                out["views_used"] = len(use)
            else:
                res = calibrate(observations_from_lists(idx, qs, truth.size), tg["chess"].points,
                                CalibrationParams(max_iterations=0))
                cam = res.camera
                out["views_used"] = int(np.isfinite(res.rt_cam_board[:, 0]).sum())
    except (RunecalError, ValueError, np.linalg.LinAlgError) as e:
        out["reason"] = f"{type(e).__name__}: {e}"
        return out
    out.update(ok=True, params=intrinsics6(cam).tolist(), err=(intrinsics6(cam) - intrinsics6(truth)).tolist(),
               projection_error_px=projection_error_vs_truth(cam, truth)[0], time_s=time.perf_counter() - t0)
    return out


def _f(x, p=3):
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:.{p}g}" if abs(x) < 1e-2 else f"{x:.{p}f}"


def plot(rows: dict, path: Path, cam_name: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    ss = list(SESSIONS)
    x = np.arange(len(ss))
    wdt = 0.8 / len(METHODS)
    for mi, m in enumerate(METHODS):
        used = [rows[(s, m)]["views_detected_mean"] / rows[(s, m)]["views_total_mean"] for s in ss]
        pe = [rows[(s, m)]["projection_error_median"] for s in ss]
        axes[0].bar(x + (mi - 2) * wdt, used, wdt, label=m, color=f"C{mi}")
        axes[1].bar(x + (mi - 2) * wdt, [p if np.isfinite(p) else 0 for p in pe], wdt, label=m, color=f"C{mi}")
        for xi, p in zip(x, pe):
            if not np.isfinite(p):
                axes[1].text(xi + (mi - 2) * wdt, 0.02, "x", ha="center", va="bottom", color=f"C{mi}", fontsize=9,
                             transform=axes[1].get_xaxis_transform())
    axes[0].set_ylabel("fraction of views usable")
    axes[1].set_ylabel("projection error vs truth (px, median)")
    axes[1].set_yscale("log")
    for ax in axes:
        ax.set_xticks(x, ss, fontsize=8)
    h, lab = axes[0].get_legend_handles_labels()
    fig.legend(h, lab, loc="lower center", ncol=len(METHODS), fontsize=8)
    axes[1].set_title("x = no calibration possible", fontsize=8)
    fig.suptitle(f"Partly out of frame / occluded sessions, camera '{cam_name}': RUNE-129 A4 board vs A4 chessboard "
                 "(same poses)", fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=70)
    plt.close(fig)


def main(args) -> int:
    from runecal.camera import builtin_camera
    from runecal.fileio import write_json, write_text
    from runecal.render import sample_poses

    t_start = time.perf_counter()
    cam_name = args.camera
    try:
        cam = builtin_camera(cam_name)
    except ValueError as e:
        print(f"{Path(__file__).name}: error: --camera: {e}", file=sys.stderr)
        return 2
    preset = dict(FULL if args.full else QUICK)
    if args.pool:
        preset["pool"] = args.pool
    P = preset["pool"]
    seeds = [args.seed + s for s in range(preset["seeds"])]
    tg = make_targets()
    _DATA["targets"] = tg
    tasks = []
    for seed in seeds:
        clean = sample_poses(cam, tg["rune"], P, np.random.default_rng([seed, 0, 0]), tilt_deg=(0, 60),
                             out_of_frame_fraction=0.0)
        oof = sample_poses(cam, tg["rune"], P, np.random.default_rng([seed, 0, 1]), tilt_deg=(0, 60),
                           out_of_frame_fraction=1.0)
        for pool, poses in (("clean", clean), ("oof", oof), ("card", clean), ("thumb", clean)):
            tasks += [(cam_name, pool, i, poses[i], seed) for i in range(P)]
    print(f"[{cam_name}] rendering and detecting {len(tasks)} poses x 2 targets", flush=True)
    res = run_tasks(_render_task, tasks, args.jobs, progress="render + detect")
    _DATA["views"] = {(t[4], t[1], t[2]): r for t, r in zip(tasks, res)}  # (seed, pool, i); res's dicts, shared
    first_found = {pool: sum(rune_usable(r["rune"][1]["rune"], MIN_POINTS) for t, r in zip(tasks, res) if t[1] == pool)
                   for pool in POOLS}
    two_pass = detect_seeds(seeds, args.jobs)
    for seed, tp in two_pass.items():
        print(f"  seed {seed} two-pass detection: {tp}", flush=True)
    # which chessboard detector is OpenCV's best here (corner error vs truth on the clean pool)
    err = {m: np.nanmedian([r["chess"][1][m]["corner_rms_px"] for t, r in zip(tasks, res) if t[1] == "clean"] or [np.nan])
           for m in ("classic", "sb")}
    _DATA["best_chess"] = min(err, key=lambda m: err[m] if np.isfinite(err[m]) else np.inf)
    # per-pool detection statistics
    pool_stats = {}
    for pool in POOLS:
        rs = [r for t, r in zip(tasks, res) if t[1] == pool]
        vis = [float(np.mean(r["rune"][0].point_visible)) for r in rs]
        pool_stats[pool] = {
            "views": len(rs), "rune_visible_dot_fraction_mean": float(np.mean(vis)),
            "rune_found": sum(rune_usable(r["rune"][1]["rune"], MIN_POINTS) for r in rs),
            "rune_found_camera_less": first_found[pool],
            "rune_dots_mean": float(np.mean([len(r["rune"][1]["rune"]["point_index"]) for r in rs])),
            "rune_dots_visible_mean": float(np.mean([r["rune"][0].point_visible.sum() for r in rs])),
            "chess_corners_visible_mean": float(np.mean([r["chess"][0].point_visible.sum() for r in rs])),
            "classic_found": sum(r["chess"][1]["classic"]["found"] for r in rs),
            "sb_found": sum(r["chess"][1]["sb"]["found"] for r in rs),
            "card": [r["info"] for r in rs] if pool == "card" else None}
        print(f"  {pool}: {pool_stats[pool]}", flush=True)
    ctasks = []
    for seed in seeds:
        for session, parts in SESSIONS.items():
            views = []
            for pool, frac in parts:
                n = int(round(frac * P))
                # half sessions: clean views 0..n-1 and affected views P-n..P-1 (different poses)
                idx = range(n) if pool == "clean" or len(parts) == 1 else range(P - n, P)
                views += [(pool, i) for i in idx]
            for m in METHODS:
                ctasks.append((cam_name, seed, session, m, views))
    print(f"calibrating {len(ctasks)} sessions", flush=True)
    order = sorted(range(len(ctasks)), key=lambda i: ctasks[i][3] != "rune+loop")
    cr = run_tasks(_calib_task, [ctasks[i] for i in order], args.jobs, progress="calibrate")
    results = [None] * len(ctasks)
    for i, r in zip(order, cr):
        results[i] = r
    rows = {}
    for session in SESSIONS:
        for m in METHODS:
            rs = [r for r in results if r["session"] == session and r["method"] == m]
            ok = [r for r in rs if r["ok"]]
            E = np.array([r["err"] for r in ok]) if ok else np.zeros((0, 6))
            rows[(session, m)] = {
                "runs": len(rs), "ok": len(ok), "views_total_mean": float(np.mean([r["views_total"] for r in rs])),
                "views_detected_mean": float(np.mean([r.get("views_detected", 0) for r in rs])),
                "views_used_mean": float(np.mean([r.get("views_used", 0) for r in ok])) if ok else 0.0,
                "points_mean": float(np.mean([r.get("points", 0) for r in rs])),
                "projection_error_median": float(np.median([r["projection_error_px"] for r in ok])) if ok else float("nan"),
                "rms_err": dict(zip(PARAM6, np.sqrt(np.mean(E ** 2, axis=0)).tolist())) if ok else {p: float("nan") for p in PARAM6},
                "reasons": sorted({r["reason"] for r in rs if not r["ok"]})}
    paths = output_paths(args.out, cam_name)
    fig = paths["fig"]
    plot(rows, fig, cam_name)
    elapsed = time.perf_counter() - t_start
    cmd = command_line(__file__, sys.argv[1:])
    L = report_header(f"Robustness: partly out-of-frame and occluded calibration sessions, camera '{cam_name}'",
                      cmd, args.seed, elapsed)
    key = ["## Summary (computed from the tables below)", "",
           "| session | RUNE views usable | RUNE proj. err px (no loop / loop) | chessboard views usable (OpenCV) | "
           "OpenCV best proj. err px | runecal on chessboard px |", "|---|---|---|---|---|---|"]
    for session in SESSIONS:
        r, rl = rows[(session, "rune")], rows[(session, "rune+loop")]
        cv = [rows[(session, m)] for m in ("cv-classic", "cv-sb")]
        cvb = min((c["projection_error_median"] for c in cv if np.isfinite(c["projection_error_median"])), default=float("nan"))
        rc = rows[(session, "runecal-chess")]
        key.append(f"| {session} | {r['views_detected_mean']:.1f} / {r['views_total_mean']:.0f} | "
                   f"{_f(r['projection_error_median'])} / {_f(rl['projection_error_median'])} | "
                   f"{max(c['views_detected_mean'] for c in cv):.1f} / {r['views_total_mean']:.0f} | "
                   f"{_f(cvb) if np.isfinite(cvb) else 'no calibration'} | "
                   f"{_f(rc['projection_error_median']) if rc['ok'] else 'no calibration'} |")
    L += key + [""]
    L += ["## Setup", "",
          f"* Camera `builtin_camera('{cam_name}')` ({camera_description(cam)}). Targets on the same A4 sheet and "
          f"the same poses: {tg['rune'].name} ({len(tg['rune'].points)} dots) and {tg['chess'].name} "
          f"({len(tg['chess'].points)} corners). Tilt 0-60 deg, runecal's default Look.",
          f"* {P} poses per pool, {preset['seeds']} seed(s) (seeds {args.seed}..{args.seed + preset['seeds'] - 1}); "
          "pools: clean, oof (partly out of frame: sample_poses with out_of_frame_fraction=1, 50-90 % of the dots "
          "inside), card (a blank white card in front of the sheet, >= 3 mm, covering 25-45 % of the sheet from one side, the same for "
          "both targets), thumb (`Look(occlude_fraction=0.3)`: RUNE 30 % of one tag's dots, chessboard 30 % of the "
          "corners).",
          "* Sessions: clean = all clean views; X-50 = the first half of the clean views + the second half of the X "
          "views; X-100 = all X views.",
          "* Detection once per view for chessboards; RUNE as `runecal calibrate` detects a photo set, per seed "
          "(the seed's views of the four pools): `detect_two_pass`, without a camera (focal estimated, lens scan "
          "when that reads too little), a loop-free calibration of what that read, every view detected again "
          "with that camera (kept unless it has fewer tags or under 90 % of the first pass's dots; "
          "`second_pass_better`). The tables below use the final detections.",
          f"* A RUNE view is usable with >= {MIN_POINTS} decoded dots; a chessboard view only when OpenCV finds the whole board "
          "(its detectors return all corners or none). A calibration needs >= 3 usable views.",
          f"* OpenCV's best chessboard detector on the clean pool: `{_DATA['best_chess']}` (median corner error "
          + ", ".join(f"{m} {_f(e)} px" for m, e in err.items()) + "); `runecal-chess` uses it.", "",
          "## Pools", "",
          "| pool | views | RUNE dots visible (mean) | RUNE views found | RUNE dots decoded (mean) | chessboard corners visible (mean of 60) | classic found | SB found |",
          "|---|---|---|---|---|---|---|---|"]
    for pool, s in pool_stats.items():
        L.append(f"| {pool} | {s['views']} | {s['rune_dots_visible_mean']:.0f} | {s['rune_found']} | {s['rune_dots_mean']:.0f} | "
                 f"{s['chess_corners_visible_mean']:.0f} | {s['classic_found']} | {s['sb_found']} |")
    L += ["", "RUNE views found after the two passes; found by a camera-less detection alone: "
          + ", ".join(f"{p} {s['rune_found_camera_less']}" for p, s in pool_stats.items()) + ".", "",
          "## Two-pass RUNE detection", "",
          "Per seed: usable RUNE views of a camera-less detection alone and after `detect_two_pass`, and its "
          "account of the passes.", "",
          "| seed | RUNE views | usable camera-less | usable after two passes | passes |",
          "|---|---|---|---|---|"]
    for seed, tp in two_pass.items():
        L.append(f"| {seed} | {tp['views']} | {tp['views_camera_less_usable']} | {tp['views_usable']} | "
                 f"{'; '.join(tp['notes']) or '-'} |")
    L += ["", "## Sessions: usable views and accuracy", "",
          "Views: usable / in the session (mean over seeds). Errors: RMS over seeds of estimate - truth (px for "
          "fx..cy); projection error = RMS over a 40x30 grid after the rotation fit, median over seeds.", "",
          "| session | method | views usable | points | ok/runs | proj. err px | fx | fy | cx | cy | k1 | k2 |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for session in SESSIONS:
        for m in METHODS:
            r = rows[(session, m)]
            why = f" ({'; '.join(r['reasons'])})" if r["reasons"] and not r["ok"] else ""
            L.append(f"| {session} | {m} | {r['views_detected_mean']:.1f} / {r['views_total_mean']:.0f} | {r['points_mean']:.0f} | "
                     f"{r['ok']}/{r['runs']}{why} | {_f(r['projection_error_median'])} | "
                     + " | ".join(_f(r["rms_err"][p]) for p in PARAM6) + " |")
    L += ["", f"![sessions](exp/{fig.name})", "",
          "## Reading", "",
          "* The chessboard's views count only when the whole board is inside and unoccluded; RUNE keeps every tag "
          "it decodes, and the dots of partly visible tags (RUNE-129 decodes with up to ~2/3 of a tag's dots missing, "
          "paper Sec. 3.4 / Table 2).",
          "* Partly-out-of-frame views are the ones that reach the image corners, where distortion is largest: a "
          "method that must drop them loses exactly the data that constrains k1, k2.",
          "* Paper, Sec. 3.4 / Table 2: RUNE-129 recognition 100 % up to 50 % occlusion, 67 % at 70 %; RUNE-43 69 % "
          "at 10 %, 0 % at 50 %. The paper has no chessboard occlusion experiment; its Sec. 3.2 names a chessboard's "
          "limited robustness to occlusion as the reason to calibrate with RUNE.", "",
          "## Limits", "",
          "* Quick preset: one seed of 8 poses per pool; `--full` runs 4 seeds of 24.",
          "* The card is white paper in front of the sheet (lifted along the normal until runecal's painter, which orders "
          "sheets by the depth of their centres, draws it last; the lift is in the JSON); "
          "a real hand or clamp is darker and textured.", ""]
    write_text(paths["md"], "\n".join(L))
    write_json(paths["json"], {
        "command": cmd, "seed": args.seed, "preset": preset, "camera": cam_name, "camera_model": cam.to_dict(),
        "sessions": {k: list(v) for k, v in SESSIONS.items()},
        "best_chess_detector": _DATA["best_chess"], "chess_corner_error_px": err, "pools": pool_stats,
        "two_pass": [dict(seed=k, **v) for k, v in two_pass.items()],
        "rows": [dict(session=k[0], method=k[1], **v) for k, v in rows.items()], "calibrations": results,
        "elapsed_s": elapsed, "figure": str(fig)})
    print(f"wrote {paths['md']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(ARGS))
