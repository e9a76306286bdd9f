"""The paper's Fig. 7 and 8 protocol on rendered sessions with known truth -> reports/exp_fig78.md/.json.

    .venv/bin/python scripts/exp_fig78_calibration.py [--full] [-j 2] [--cameras mild[,strong]]
                                                      [--seed 78] [--out reports]

Bergamasco et al. (PAMI 2016), Sec. 3.2: camera poses in 3 tilt groups (0-20, 20-40, 0-60 deg
between the camera z-axis and the target normal), a growing number of photos drawn at random
from a pool, many repeats; mean and spread of fx, fy, cx, cy, k1, k2 against the truth.

Targets (one pool of rendered views per tilt bin per target, all fully in frame, the default
``Look``: Gaussian PSF 0.6 px, read noise 2 grey levels):

* ``tag``   a single RUNE-129 tag, R = 50 mm (the paper's Fig. 7 target);
* ``board`` the RUNE-129 A4 board (3x2 tags);
* ``cb10``  a 10x10 inner-corner chessboard of 10 mm squares (110 mm, about the tag's size;
  the paper's Fig. 8 baseline);
* ``cbA4``  a 10x6 inner-corner chessboard of 25 mm squares filling the same A4 sheet.

Views are rendered for tilt bins 0-20, 20-40 and 40-60 deg; the 0-60 group is the union of the
three bins. Each view is detected as ``runecal calibrate`` detects a photo set (RUNE: the whole
pool through the CLI's ``detect_two_pass``: without a camera, then again with the camera of a
loop-free calibration from what that read, see ``detect_pool``; chessboards: OpenCV's classic detector + cornerSubPix and
``findChessboardCornersSB`` + ``CALIB_CB_ACCURACY`` through ``runecal.chessboard``), then every
(group, N, repeat) draws N usable views and calibrates with:

* ``rune``        runecal calibrate (Zhang, mrcal, robust), no refinement loop;
* ``rune+loop``   the same with the image re-localisation loop (``image_relocalizer``);
* ``cv-classic`` / ``cv-sb``   plain ``cv2.calibrateCamera`` on the classic / SB corners;
* ``runecal-chess``   runecal calibrate on the better chessboard detector's corners.

All fits are opencv5 (k1 k2 p1 p2 k3). Prints one line per stage and writes the report, the
JSON (every calibration) and PNG figures under ``reports/exp/``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

QUICK = dict(pool=5, ns=(3, 4, 10), repeats=5)
FULL = dict(pool=40, ns=(5, 10, 15, 20, 30), repeats=30)
BINS = ((0.0, 20.0), (20.0, 40.0), (40.0, 60.0))
GROUPS = {"0-20": (0,), "20-40": (1,), "0-60": (0, 1, 2)}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--full", action="store_true", help=f"complete protocol {FULL} (hours); default quick {QUICK}")
    p.add_argument("-j", "--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--cameras", default=None, help="built-in cameras, comma separated (quick: mild; full: mild,strong)")
    p.add_argument("--seed", type=int, default=78, help="master seed (default 78)")
    p.add_argument("--pool", type=int, default=None, help="views per tilt bin per target (overrides the preset)")
    p.add_argument("--repeats", type=int, default=None, help="random subsets per (group, N) (overrides the preset)")
    p.add_argument("--ns", default=None, help="numbers of photos, comma separated (overrides the preset)")
    p.add_argument("--out", default="reports", help="report folder (default reports)")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite the report and figures from OUT/exp_fig78.json (no rendering or calibration)")
    return p.parse_args(argv)


ARGS = parse_args() if __name__ == "__main__" else None

import numpy as np  # noqa: E402

from runecal.testing.baselines import opencv_calibrate  # noqa: E402
from runecal.testing.experiments import mean_std, observations_from_lists, run_tasks, subset_draws  # noqa: E402
from runecal.testing.metrics import PARAM6, intrinsics6  # noqa: E402

from _exp_common import (SCRATCH, cached_result, chess_detect_cached, code_hash, command_line,  # noqa: E402
                         render_cached, report_header, rune_detect_cached, rune_two_pass_cached, rune_usable)

TARGET_KEYS = ("tag", "board", "cb10", "cbA4")
METHODS = {"tag": ("rune", "rune+loop"), "board": ("rune", "rune+loop"),
           "cb10": ("cv-classic", "cv-sb", "runecal-chess"), "cbA4": ("cv-classic", "cv-sb", "runecal-chess")}
LABEL = {"tag": "RUNE-129 tag", "board": "RUNE-129 A4 board", "cb10": "chessboard 10x10", "cbA4": "chessboard A4 10x6"}
MIN_POINTS = 12
#: A calibration whose projection error vs truth exceeds this (px) is counted as a gross failure.
GROSS_PX = 2.0

# Filled before the worker processes fork (read-only there).
_DATA: dict = {}


def make_targets() -> dict:
    from runecal.targets import chessboard, rune_board, rune_tag

    return {"tag": rune_tag("rune129", radius=50.0), "board": rune_board("rune129", sheet="A4"),
            "cb10": chessboard(inner=(10, 10), square=10.0), "cbA4": chessboard(inner=(10, 6), square=25.0, sheet="A4")}


def _render_task(t):
    cam_name, tkey, b, i, rt, seed = t
    from runecal.camera import builtin_camera
    from runecal.render import Look

    target = _DATA["targets"][tkey]
    v = render_cached(SCRATCH / "fig78" / cam_name / tkey, [(target, rt)], builtin_camera(cam_name), Look(),
                      (seed, 1, TARGET_KEYS.index(tkey), b, i))
    if target.kind == "rune":
        return v, {"rune": rune_detect_cached(v, target)}
    return v, {m: chess_detect_cached(v, target.corners_shape, m) for m in ("classic", "sb")}


def _calib_task(t):
    """One calibration: (camera, target key, method, group, N, repeat, view indices into the pool)."""
    cam_name, tkey, method, group, n, rep, views = t
    pool = _DATA["pools"][(cam_name, tkey)]
    dets = [pool["det"][v].get("rune") for v in views]
    det_key = None
    if dets and dets[0] is not None:  # the calibration depends on which detection pass is used
        import hashlib

        h = hashlib.sha1()
        for d in dets:
            h.update(np.ascontiguousarray(d["point_index"]).tobytes())
            h.update(np.ascontiguousarray(d["xy"]).tobytes())
        det_key = h.hexdigest()[:16]
    key = (t[:6], [pool["views"][v].path for v in views], _DATA["best_chess"].get((cam_name, tkey)), det_key)
    return cached_result(SCRATCH / "fig78" / "calib", key, lambda: _calibrate(t))


def _calibrate(t):
    cam_name, tkey, method, group, n, rep, views = t
    from runecal.calibrate import CalibrationParams, calibrate, projection_error_vs_truth
    from runecal.camera import builtin_camera
    from runecal.errors import RunecalError

    truth = builtin_camera(cam_name)
    target = _DATA["targets"][tkey]
    pool = _DATA["pools"][(cam_name, tkey)]
    out = {"camera": cam_name, "target": tkey, "method": method, "group": group, "n": int(n), "repeat": int(rep),
           "views": [int(v) for v in views], "ok": False, "reason": ""}
    t0 = time.perf_counter()
    try:
        if target.kind == "rune":
            dets = [pool["det"][v]["rune"] for v in views]
            obs = observations_from_lists([d["point_index"] for d in dets], [d["xy"] for d in dets], truth.size,
                                          [pool["views"][v].path for v in views])
            reloc = None
            params = CalibrationParams(max_iterations=0)
            if method == "rune+loop":
                from runecal.loop.relocalize import image_relocalizer

                imgs = [pool["views"][v] for v in views]
                reloc = image_relocalizer(lambda i: imgs[i].image(), target, obs)
                params = CalibrationParams(max_iterations=5)
            res = calibrate(obs, target.points, params, relocalize=reloc)
            cam = res.camera
            out["views_used"] = int(np.isfinite(res.rt_cam_board[:, 0]).sum())
            out["iterations"] = len(res.history) - 1
        else:
            det_name = {"cv-classic": "classic", "cv-sb": "sb"}.get(method, _DATA["best_chess"][(cam_name, tkey)])
            dets = [pool["det"][v][det_name] for v in views]
            idx = [np.arange(len(d["corners"])) for d in dets]
            qs = [d["corners"] for d in dets]
            if method.startswith("cv-"):
                cv = opencv_calibrate([target.points[np.asarray(i, int)] for i in idx], qs, truth.size)
                cam = cv.camera
                if cam is None:
                    out["reason"] = cv.reason
                    return out
                out["views_used"] = len(views)
            else:
                obs = observations_from_lists(idx, qs, truth.size)
                res = calibrate(obs, target.points, CalibrationParams(max_iterations=0))
                cam = res.camera
                out["views_used"] = int(np.isfinite(res.rt_cam_board[:, 0]).sum())
    except (RunecalError, ValueError, np.linalg.LinAlgError) as e:
        out["reason"] = f"{type(e).__name__}: {e}"
        return out
    out.update(ok=True, params=intrinsics6(cam).tolist(), dist=np.asarray(cam.dist).ravel().tolist(),
               projection_error_px=projection_error_vs_truth(cam, truth)[0], time_s=time.perf_counter() - t0)
    return out


def build_pools(cam_name: str, targets: dict, pool_n: int, seed: int, jobs: int) -> dict:
    from runecal.camera import builtin_camera
    from runecal.render import sample_poses

    cam = builtin_camera(cam_name)
    tasks = []
    for tkey in TARGET_KEYS:
        for b, tilt in enumerate(BINS):
            rng = np.random.default_rng([seed, 0, TARGET_KEYS.index(tkey), b])
            poses = sample_poses(cam, targets[tkey], pool_n, rng, tilt_deg=tilt, out_of_frame_fraction=0.0)
            tasks += [(cam_name, tkey, b, i, poses[i], seed) for i in range(pool_n)]
    res = run_tasks(_render_task, tasks, jobs, progress=f"{cam_name}: render + detect")
    pools = {}
    for tkey in TARGET_KEYS:
        sel = [(t, r) for t, r in zip(tasks, res) if t[1] == tkey]
        pools[(cam_name, tkey)] = {"views": [r[0] for _, r in sel], "det": [r[1] for _, r in sel],
                                   "bin": np.array([t[2] for t, _ in sel])}
    return pools


def detect_pool(pools: dict, cam_name: str, tkey: str, target, jobs: int) -> dict:
    """``runecal calibrate``'s detection of a photo set on a RUNE pool (in place).

    The whole pool is one photo set for the CLI's ``runecal.workflows.mono.detect_two_pass``
    (through ``rune_two_pass_cached``: camera-less pass with the lens scan, loop-free
    calibration, second pass with its camera). Its detections replace the pool's camera-less
    ones (kept as ``rune_camera_less``). Returns the usable views of both and the passes' notes.
    """
    pool = pools[(cam_name, tkey)]
    n_camera_less = int(usable(pool, tkey, "rune").sum())
    dets, notes = rune_two_pass_cached(pool["views"], target, jobs)
    for v, d in enumerate(dets):
        pool["det"][v] = {"rune": d, "rune_camera_less": pool["det"][v]["rune"]}
    return {"views_camera_less_usable": n_camera_less, "views_usable": int(usable(pool, tkey, "rune").sum()),
            "notes": notes}


def usable(pool: dict, tkey: str, det_name: str) -> np.ndarray:
    """Pool indices whose detection can enter a calibration."""
    return np.array([rune_usable(d[det_name], MIN_POINTS) if det_name == "rune" else bool(d[det_name]["found"])
                     for d in pool["det"]], bool)


def detection_stats(pool: dict, target) -> dict:
    out = {}
    for name in (("rune",) if target.kind == "rune" else ("classic", "sb")):
        ok = usable(pool, "", name)
        e = []
        for v, d in zip(pool["views"], pool["det"]):
            x = d[name]
            if not x["found"]:
                continue
            if name == "rune":
                e.append(np.sqrt(np.mean(np.sum((x["xy"] - v.point_xy[x["point_index"]]) ** 2, axis=1))))
            else:
                e.append(x["corner_rms_px"])
        n_pts = [len(d[name]["point_index"]) if name == "rune" else len(d[name]["corners"]) for d in pool["det"]]
        out[name] = {"views": int(len(ok)), "usable": int(ok.sum()), "median_point_rms_px": float(np.median(e)) if e else None,
                     "max_point_rms_px": float(np.max(e)) if e else None,
                     "views_over_0.2px": int(np.sum(np.asarray(e) > 0.2)),
                     "mean_points_per_view": float(np.mean(n_pts)),
                     "median_time_s": float(np.median([d[name]["time_s"] for d in pool["det"]]))}
    return out


def summarise(results: list, truth_params: np.ndarray) -> dict:
    """Per (camera, target, method, group, n): mean, std, RMS error vs truth of each parameter."""
    groups: dict = {}
    for r in results:
        groups.setdefault((r["camera"], r["target"], r["method"], r["group"], r["n"]), []).append(r)
    out = {}
    for k, rs in groups.items():
        ok = [r for r in rs if r["ok"]]
        P = np.array([r["params"] for r in ok]) if ok else np.zeros((0, 6))
        s = {"runs": len(rs), "ok": len(ok), "failures": sorted({r["reason"] for r in rs if not r["ok"]})}
        for j, name in enumerate(PARAM6):
            m, sd, n = mean_std(P[:, j]) if len(P) else (float("nan"), float("nan"), 0)
            err = P[:, j] - truth_params[k[0]][j] if len(P) else np.zeros(0)
            s[name] = {"mean": m, "std": sd, "rms_err": float(np.sqrt(np.mean(err ** 2))) if len(err) else float("nan"),
                       "bias": float(np.mean(err)) if len(err) else float("nan")}
        pe = [r["projection_error_px"] for r in ok]
        s["gross"] = int(sum(p > GROSS_PX for p in pe))
        s["projection_error_px"] = {"median": float(np.median(pe)) if pe else float("nan"),
                                    "rms": float(np.sqrt(np.mean(np.square(pe)))) if pe else float("nan")}
        out[k] = s
    return out


def plot(summary: dict, cam_name: str, truth, methods: list, title: str, path: Path, ns) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(PARAM6), len(GROUPS), figsize=(11, 13), sharex=True)
    colours = ["C0", "C3", "C2", "C1", "C4", "C5"]
    tp = intrinsics6(truth)
    for gi, g in enumerate(GROUPS):
        for pi, pname in enumerate(PARAM6):
            ax = axes[pi, gi]
            ax.axhline(tp[pi], color="k", lw=1, label="truth")
            for mi, (tkey, method) in enumerate(methods):
                xs, ms, ss = [], [], []
                for n in ns:
                    s = summary.get((cam_name, tkey, method, g, n))
                    if s and s["ok"]:
                        xs.append(n + (mi - (len(methods) - 1) / 2) * 0.12)
                        ms.append(s[pname]["mean"])
                        ss.append(s[pname]["std"] if np.isfinite(s[pname]["std"]) else 0.0)
                if xs:
                    ax.errorbar(xs, ms, yerr=ss, color=colours[mi % len(colours)], marker="o", ms=3, lw=1, capsize=2,
                                label=f"{LABEL[tkey]}: {method}")
            if pi == 0:
                ax.set_title(f"tilt {g} deg")
            if gi == 0:
                ax.set_ylabel(pname)
            if pi == len(PARAM6) - 1:
                ax.set_xlabel("photos")
            ax.tick_params(labelsize=7)
            ax.yaxis.get_offset_text().set_fontsize(7)
    h, lab = axes[0, 0].get_legend_handles_labels()
    fig.legend(h, lab, loc="lower center", ncol=3, fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=60)
    plt.close(fig)


def plot_rms(summary: dict, cam_name: str, path: Path, ns) -> None:
    """RMS error vs truth of each parameter vs N (log axis), every method: the comparison at a glance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(PARAM6) + 1, len(GROUPS), figsize=(11, 15), sharex=True)
    style = {"tag": ("C0", "-"), "board": ("C2", "-"), "cb10": ("C3", "--"), "cbA4": ("C1", "--")}
    marks = {"rune": "o", "rune+loop": "s", "cv-classic": "v", "cv-sb": "^", "runecal-chess": "D"}
    for gi, g in enumerate(GROUPS):
        for pi, pname in enumerate(PARAM6 + ("proj",)):
            ax = axes[pi, gi]
            for tkey in TARGET_KEYS:
                for method in METHODS[tkey]:
                    xs, ys = [], []
                    for n in ns:
                        st = summary.get((cam_name, tkey, method, g, n))
                        if st and st["ok"]:
                            xs.append(n)
                            ys.append(st["projection_error_px"]["median"] if pname == "proj" else st[pname]["rms_err"])
                    if xs:
                        c, ls = style[tkey]
                        ax.plot(xs, ys, color=c, ls=ls, marker=marks[method], ms=4, lw=1,
                                mfc="none" if method in ("rune", "cv-classic") else c, label=f"{tkey}: {method}")
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
            ax.tick_params(labelsize=7)
            if pi == 0:
                ax.set_title(f"tilt {g} deg")
            if gi == 0:
                ax.set_ylabel(("RMS err " + pname) if pname != "proj" else "proj. err px (median)", fontsize=8)
            if pi == len(PARAM6):
                ax.set_xlabel("photos")
    h, lab = axes[0, 2].get_legend_handles_labels()
    fig.legend(h, lab, loc="lower center", ncol=5, fontsize=7)
    fig.suptitle(f"RMS error vs truth, camera '{cam_name}' (solid: RUNE, dashed: chessboard)", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.98))
    fig.savefig(path, dpi=60)
    plt.close(fig)


def main(args) -> int:
    from runecal.camera import builtin_camera

    t_start = time.perf_counter()
    if args.report_only:
        import json

        doc = json.loads((Path(args.out) / "exp_fig78.json").read_text())
        _DATA["targets"] = make_targets()
        _DATA["best_chess"] = {tuple(k.split("/")): v for k, v in doc["best_chess_detector"].items()}
        _DATA["code_hash"] = doc.get("code_hash", "97300db8fa420479")  # the quick run of this commit
        preset = {k: tuple(v) if isinstance(v, list) else v for k, v in doc["preset"].items()}
        cams = doc["cameras"]
        truth_params = {c: intrinsics6(builtin_camera(c)) for c in cams}
        sys.argv = doc["command"].split()[1:]  # the report keeps the command that made the numbers
        args.full = "--full" in sys.argv
        write_outputs(args, preset, cams, _DATA["targets"], doc["detection"], doc["calibrations"],
                      summarise(doc["calibrations"], truth_params), doc["elapsed_s"])
        return 0
    preset = dict(FULL if args.full else QUICK)
    if args.pool:
        preset["pool"] = args.pool
    if args.repeats:
        preset["repeats"] = args.repeats
    if args.ns:
        preset["ns"] = tuple(int(v) for v in args.ns.split(","))
    cams = (args.cameras or ("mild,strong" if args.full else "mild")).split(",")
    targets = make_targets()
    _DATA["targets"] = targets
    _DATA["pools"] = {}
    _DATA["best_chess"] = {}
    det_stats = {}
    for cam_name in cams:
        print(f"[{cam_name}] rendering and detecting {len(TARGET_KEYS)} x {len(BINS)} x {preset['pool']} views", flush=True)
        pools = build_pools(cam_name, targets, preset["pool"], args.seed, args.jobs)
        _DATA["pools"].update(pools)
        two_pass = {}
        for tkey in TARGET_KEYS:
            if targets[tkey].kind == "rune":
                two_pass[tkey] = detect_pool(_DATA["pools"], cam_name, tkey, targets[tkey], args.jobs)
                print(f"  {tkey} two-pass detection: {two_pass[tkey]}", flush=True)
        for tkey in TARGET_KEYS:
            ds = detection_stats(pools[(cam_name, tkey)], targets[tkey])
            if tkey in two_pass:
                ds["rune"]["two_pass"] = two_pass[tkey]
            det_stats[f"{cam_name}/{tkey}"] = ds
            if targets[tkey].kind == "chessboard":
                e = {m: ds[m]["median_point_rms_px"] if ds[m]["median_point_rms_px"] is not None else np.inf for m in ds}
                _DATA["best_chess"][(cam_name, tkey)] = min(e, key=e.get)
            print(f"  {tkey}: {ds}", flush=True)
            if targets[tkey].kind == "rune":
                rc = relocalize_check(pools[(cam_name, tkey)], targets[tkey], builtin_camera(cam_name))
                det_stats[f"{cam_name}/{tkey}"]["relocalize_with_truth"] = rc
                print(f"  {tkey} relocalize with the true model: {rc}", flush=True)
    # the calibrations
    tasks = []
    for cam_name in cams:
        for tkey in TARGET_KEYS:
            pool = _DATA["pools"][(cam_name, tkey)]
            for method in METHODS[tkey]:
                det_name = "rune" if targets[tkey].kind == "rune" else {"cv-classic": "classic", "cv-sb": "sb"}.get(
                    method, _DATA["best_chess"][(cam_name, tkey)])
                ok = usable(pool, tkey, det_name)
                for gi, (g, bins) in enumerate(GROUPS.items()):
                    cand = np.flatnonzero(ok & np.isin(pool["bin"], bins))
                    for n in preset["ns"]:
                        if n >= len(cand):  # every subset would be the whole pool: no spread to measure
                            continue
                        # the same seed for every method of a target: the same subsets where possible
                        rng = np.random.default_rng([args.seed, 2, cams.index(cam_name), TARGET_KEYS.index(tkey), gi, n])
                        for rep, sub in enumerate(subset_draws(len(cand), n, preset["repeats"], rng)):
                            tasks.append((cam_name, tkey, method, g, n, rep, cand[sub]))
    print(f"calibrating {len(tasks)} subsets", flush=True)
    # the expensive (loop) tasks first so the pool stays balanced
    order = sorted(range(len(tasks)), key=lambda i: (tasks[i][2] != "rune+loop", -tasks[i][4]))
    res_sorted = run_tasks(_calib_task, [tasks[i] for i in order], args.jobs, progress="calibrate")
    results = [None] * len(tasks)
    for i, r in zip(order, res_sorted):
        results[i] = r
    truth_params = {c: intrinsics6(builtin_camera(c)) for c in cams}
    summary = summarise(results, truth_params)
    elapsed = time.perf_counter() - t_start
    write_outputs(args, preset, cams, targets, det_stats, results, summary, elapsed)
    return 0


def _fmt(x, p=3):
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:.{p}g}" if abs(x) < 1e-2 else f"{x:.{p}f}"


def write_outputs(args, preset, cams, targets, det_stats, results, summary, elapsed):
    from runecal.camera import builtin_camera
    from runecal.fileio import write_json, write_text

    out = Path(args.out)
    figdir = out / "exp"
    argv = sys.argv[1:]
    cmd = command_line(__file__, argv)
    ns = preset["ns"]
    nmax = max(ns)
    figs = []
    for cam_name in cams:
        truth = builtin_camera(cam_name)
        f7 = figdir / f"fig7_{cam_name}.png"
        plot(summary, cam_name, truth, [("tag", "rune"), ("tag", "rune+loop")],
             f"Fig. 7 protocol, single RUNE-129 tag, camera '{cam_name}': mean +- std over {preset['repeats']} subsets", f7, ns)
        f8 = figdir / f"fig8_{cam_name}.png"
        plot(summary, cam_name, truth,
             [("tag", "rune+loop"), ("cb10", _best_cv(summary, cam_name, "cb10")), ("board", "rune+loop"),
              ("cbA4", _best_cv(summary, cam_name, "cbA4"))],
             f"Fig. 8 protocol, RUNE vs chessboard (OpenCV's best), camera '{cam_name}'", f8, ns)
        fr = figdir / f"fig78_rmserr_{cam_name}.png"
        plot_rms(summary, cam_name, fr, ns)
        figs += [f7, f8, fr]
    L = report_header("Fig. 7 / Fig. 8 protocol: calibration accuracy vs number of photos", cmd, args.seed, elapsed,
                      code=_DATA.get("code_hash"))
    L += ["## Setup", "",
          f"* Preset: {'full' if args.full else 'quick'}: {preset['pool']} rendered views per tilt bin (0-20, 20-40, "
          f"40-60 deg) per target; group 0-60 = the union of the three bins; N in {list(ns)} photos; "
          f"{preset['repeats']} random subsets per (group, N). Cameras: {', '.join(cams)} (`runecal.camera.builtin_camera`).",
          "* Poses: `sample_poses(camera, target, n, rng, tilt_deg=bin, out_of_frame_fraction=0)` (whole image "
          "covered, corners first; every view fully in frame). Look: runecal's default (`Look()`: PSF sigma 0.6 px, "
          "read noise 2 grey levels, 8 bit, area sampling 4x4).",
          "* Targets: " + "; ".join(f"`{k}` = {LABEL[k]} ({targets[k].name}, {len(targets[k].points)} points, sheet "
                                     f"{targets[k].sheet_size[0]:g} x {targets[k].sheet_size[1]:g} mm)" for k in TARGET_KEYS) + ".",
          "* Detection once per view for chessboards; RUNE in `runecal calibrate`'s two passes: "
          "`runecal.detect.detect_image` without a camera (focal estimated), a loop-free calibration from the "
          "whole pool's first-pass dots, every view detected again with that camera (kept unless it has fewer "
          "tags or under 90 % of the first pass's dots); a RUNE view is usable with >= 12 dots. Chessboards by `runecal.chessboard."
          "detect_chessboard` with `method='classic'` (findChessboardCorners + cornerSubPix) and `method='sb'` "
          "(findChessboardCornersSB + CALIB_CB_ACCURACY); a chessboard view is usable only when the whole board is "
          "found. 'OpenCV's best' = the detector with the smaller median corner error vs truth on the pool.",
          "* Methods: `rune` = runecal calibrate (Zhang, mrcal, robust), no loop; `rune+loop` = with the image "
          "re-localisation loop (max 5 passes); `cv-classic`, `cv-sb` = plain `cv2.calibrateCamera` (default flags, "
          "opencv5, as the paper); `runecal-chess` = runecal calibrate on the better chessboard corners. All opencv5.",
          "* Metric: RMS over the repeats of (estimate - truth) per parameter; projection error = RMS over a 40x30 "
          "image grid of estimated minus true projection after the best rotation (`projection_error_vs_truth`), "
          "median over the repeats.", ""]
    summary_at = len(L)
    key_lines: list[str] = []
    L += ["## Detection on the pools", "",
          "Point error = RMS over a view's points of detected minus true projected position; median and worst "
          "over the views found.", "",
          "| camera / target | detector | views | usable | points per view | median point error px | worst view px | views > 0.2 px | median time s |",
          "|---|---|---|---|---|---|---|---|---|"]
    for k, ds in det_stats.items():
        for m, s in ds.items():
            if m == "relocalize_with_truth":
                continue
            L.append(f"| {k} | {m} | {s['views']} | {s['usable']} | {s['mean_points_per_view']:.1f} | "
                     f"{_fmt(s['median_point_rms_px'])} | {_fmt(s['max_point_rms_px'])} | {s['views_over_0.2px']} | "
                     f"{s['median_time_s']:.2f} |")
    tp = [(k, ds["rune"]["two_pass"]) for k, ds in det_stats.items() if "two_pass" in ds.get("rune", {})]
    L += ["", "The point error of RUNE is that of the detector's bias-corrected centres after `runecal calibrate`'s "
          "two-pass detection of the pool (`detect_two_pass`: camera-less, then with the camera of a loop-free "
          "calibration of what that read); the loop re-localises them with the current model. Detection: "
          + "; ".join(f"{k}: {v['views_usable']} usable views ({v['views_camera_less_usable']} from a camera-less "
                      f"detection alone; {'; '.join(v['notes']) or 'one pass'})" for k, v in tp) + ".", "",
          "**The loop's floor**: the dots of the first 6 usable views re-localised by `image_relocalizer` with the "
          "*true* camera and poses (what the loop would do with a perfect model), RMS vs the true projected centres:", "",
          "| camera / target | views | dots (re-localised) | detector centres px | ellipse centres px | re-localised px |",
          "|---|---|---|---|---|---|"]
    for k, ds in det_stats.items():
        rc = ds.get("relocalize_with_truth")
        if rc:
            L.append(f"| {k} | {rc['views']} | {rc['dots']} ({rc['dots_relocalised']}) | {_fmt(rc['detector_rms_px'])} | "
                     f"{_fmt(rc['ellipse_rms_px'])} | {_fmt(rc['relocalised_rms_px'])} |")
    L += [""]
    # main tables
    for cam_name in cams:
        tp = intrinsics6(builtin_camera(cam_name))
        L += [f"## Camera '{cam_name}': RMS error vs truth at N = {nmax} photos", "",
              f"Truth: fx {tp[0]:g}, fy {tp[1]:g}, cx {tp[2]:g}, cy {tp[3]:g}, k1 {tp[4]:g}, k2 {tp[5]:g}. "
              "Cells: RMS error over the successful repeats (ok/runs); px for fx..cy.", "",
              f"'gross' = calibrations that returned but project more than {GROSS_PX:g} px off the truth (they "
              "dominate an RMS; the median projection error is robust to them).", "",
              "| group | target | method | ok/runs | gross | fx | fy | cx | cy | k1 | k2 | proj. err px (median) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for g in GROUPS:
            for tkey in TARGET_KEYS:
                for method in METHODS[tkey]:
                    n_use = max([n for n in ns if (cam_name, tkey, method, g, n) in summary], default=None)
                    s = summary.get((cam_name, tkey, method, g, n_use))
                    if not s:
                        continue
                    tag = "" if n_use == nmax else f" (N={n_use})"
                    L.append(f"| {g} | {tkey} | {method}{tag} | {s['ok']}/{s['runs']} | {s['gross']} | "
                             + " | ".join(_fmt(s[p]["rms_err"]) for p in PARAM6)
                             + f" | {_fmt(s['projection_error_px']['median'])} |")
        L += [""]
        L += [f"### Verdict per (group, N): is RUNE + loop better than OpenCV's best chessboard on every parameter? ('{cam_name}')", "",
              "Pairs of equal size: single tag vs 10x10 chessboard (the paper's Fig. 8), A4 board vs A4 chessboard. "
              "'OpenCV' = plain calibrateCamera on the corners of whichever OpenCV detector (classic or SB) gives the "
              "smaller projection error in that cell (the strongest OpenCV baseline). "
              "A cell lists the parameters where RUNE's RMS error is *not* lower ('all' = better on every one).", "",
              "Columns 'vs runecal' compare with runecal's own calibration of the same chessboard corners.", "",
              "| group | N | tag vs cb10 (OpenCV) | board vs cbA4 (OpenCV) | tag vs cb10 (runecal) | board vs cbA4 (runecal) |",
              "|---|---|---|---|---|---|"]
        verdicts = []
        wins: dict = {}
        for g in GROUPS:
            for n in ns:
                cells = []
                for rk, ck, cm in (("tag", "cb10", "cv"), ("board", "cbA4", "cv"),
                                   ("tag", "cb10", "runecal-chess"), ("board", "cbA4", "runecal-chess")):
                    a = summary.get((cam_name, rk, "rune+loop", g, n))
                    if cm == "cv":  # OpenCV's best in this cell: the detector whose calibration projects better
                        cands = [summary.get((cam_name, ck, m, g, n)) for m in ("cv-classic", "cv-sb")]
                        cands = [c for c in cands if c and c["ok"]]
                        b = min(cands, key=lambda c: c["projection_error_px"]["median"]) if cands else None
                    else:
                        b = summary.get((cam_name, ck, cm, g, n))
                    if not a or not b or not a["ok"] or not b["ok"]:
                        cells.append("n/a")
                        continue
                    worse = [p for p in PARAM6 if not a[p]["rms_err"] < b[p]["rms_err"]]
                    if not (a["projection_error_px"]["median"] < b["projection_error_px"]["median"]):
                        worse.append("proj")
                    if cm == "cv":
                        verdicts.append(not worse)
                        for p_ in PARAM6:
                            wins.setdefault(p_, []).append(p_ not in worse)
                    cells.append("all" if not worse else "not: " + ", ".join(worse))
                L.append(f"| {g} | {n} | " + " | ".join(cells) + " |")
        L += ["", f"RUNE + loop better on every parameter (and the projection) in {sum(verdicts)} of {len(verdicts)} "
              "comparisons with OpenCV's best chessboard pipeline.", ""]
        key_lines.append(f"* '{cam_name}': RUNE + loop beats OpenCV's best chessboard pipeline (plain calibrateCamera "
                         f"on the better of the classic/SB corners, same-size target) on every one of fx, fy, cx, cy, "
                         f"k1, k2 and on the projection error in {sum(verdicts)} of {len(verdicts)} (group, N) "
                         "comparisons; the exceptions are listed in the verdict table. Per parameter, RUNE + loop "
                         "has the lower RMS error in: " + ", ".join(f"{p_} {sum(v)}/{len(v)}" for p_, v in wins.items())
                         + " (the paper found the chessboard better on cx, cy and RUNE better on fx, fy).")
        L += ["### Loop vs no loop (single tag and board, RMS error ratio loop / no loop at N = %d)" % nmax, "",
              "| group | target | " + " | ".join(PARAM6) + " | proj. |", "|---|---|" + "---|" * (len(PARAM6) + 1)]
        for g in GROUPS:
            for tkey in ("tag", "board"):
                n_use = max([n for n in ns if (cam_name, tkey, "rune", g, n) in summary], default=None)
                a, b = summary.get((cam_name, tkey, "rune+loop", g, n_use)), summary.get((cam_name, tkey, "rune", g, n_use))
                if a and b and a["ok"] and b["ok"]:
                    L.append(f"| {g} | {tkey} | " + " | ".join(_fmt(a[p]["rms_err"] / b[p]["rms_err"], 2) for p in PARAM6)
                             + f" | {_fmt(a['projection_error_px']['median'] / b['projection_error_px']['median'], 2)} |")
        L += [""]
        ratios = []
        for k, a in summary.items():
            if k[0] == cam_name and k[2] == "rune+loop":
                b = summary.get((k[0], k[1], "rune", k[3], k[4]))
                if a["ok"] and b and b["ok"]:
                    ratios.append(a["projection_error_px"]["median"] / b["projection_error_px"]["median"])
        if ratios:
            txt = (f"Over all {len(ratios)} (target, group, N) cells the loop lowers the median projection error in "
                   f"{sum(r < 1 for r in ratios)}; median ratio loop / no loop {np.median(ratios):.2f} "
                   f"(range {min(ratios):.2f}-{max(ratios):.2f}).")
            L += [txt, ""]
            key_lines.append(f"* '{cam_name}', refinement loop: " + txt)
        L += [f"![RMS error vs N, {cam_name}](exp/fig78_rmserr_{cam_name}.png)", "",
              f"![Fig. 7 protocol, {cam_name}](exp/fig7_{cam_name}.png)", "",
              f"![Fig. 8 protocol, {cam_name}](exp/fig8_{cam_name}.png)", ""]
    for cam_name in cams:
        g = {}
        for k, st in summary.items():
            if k[0] == cam_name and st["gross"]:
                g.setdefault(f"{k[1]}/{k[2]}", [0, 0])
                g[f"{k[1]}/{k[2]}"][0] += st["gross"]
        for k, st in summary.items():
            if k[0] == cam_name and f"{k[1]}/{k[2]}" in g:
                g[f"{k[1]}/{k[2]}"][1] += st["ok"]
        if g:
            key_lines.append(f"* '{cam_name}': gross failures (calibration returned, projection > {GROSS_PX:g} px off): "
                             + ", ".join(f"{k} {a}/{b}" for k, (a, b) in sorted(g.items())) + ".")
    for k, ds in det_stats.items():
        rc = ds.get("relocalize_with_truth")
        if rc:
            key_lines.append(f"* {k}: dot centres vs truth: detector {_fmt(rc['detector_rms_px'])} px, ellipse centres "
                             f"{_fmt(rc['ellipse_rms_px'])} px, re-localised with the true model "
                             f"{_fmt(rc['relocalised_rms_px'])} px (the loop's floor).")
    L[summary_at:summary_at] = ["## Summary (computed from the tables below)", ""] + key_lines + [""]
    fails = {}
    for r in results:
        if not r["ok"]:
            fails.setdefault(f"{r['camera']}/{r['target']}/{r['method']}", []).append(r["reason"])
    L += ["## Failures", ""]
    if fails:
        for k, v in fails.items():
            L.append(f"* {k}: {len(v)} ({'; '.join(sorted(set(v))[:3])})")
    else:
        L.append("None.")
    L += ["", "## The paper beside ours", "",
          "* Paper, Fig. 7 (single RUNE-129, real camera, >200 photos per group, truth from a 20x20 chessboard in 200 "
          "poses): the spread of every parameter falls as photos are added; the focal length is better with the "
          "0-60 deg group, the principal point better with views closer to fronto-parallel (attributed to the "
          "ellipse-centre bias); k1 behaves like the principal point, k2 like the focal length. The paper proposes "
          "(end of Sec. 3.2) the re-localisation loop that `rune+loop` implements.",
          "* Paper, Fig. 8 (RUNE vs a 10x10 chessboard, OpenCV calibrateCamera): comparable results; the chessboard "
          "more stable on the principal point, RUNE better on the focal length.",
          "* Ours (rendered truth, so the 'truth' is exact rather than another calibration): see the tables and the "
          "verdict above. The target: RUNE + loop better on every parameter.", "",
          "## Limits", "",
          f"* {preset['pool']} views per tilt bin, {preset['repeats']} random subsets per (group, N): the spreads "
          f"themselves have ~{100 / np.sqrt(2 * (preset['repeats'] - 1)):.0f} % uncertainty (the std of a std from n "
          "samples is ~1/sqrt(2(n-1)))"
          + (f". `--full`: {FULL['pool']} views per bin, {FULL['repeats']} subsets." if preset != FULL else "."),
          "* Rendered images: the renderer is exact to ~0.01 px (reports/render.md); real prints add printing and "
          "flatness errors that affect both targets.", ""]
    write_text(out / "exp_fig78.md", "\n".join(L))
    doc = {"command": cmd, "seed": args.seed, "preset": {k: list(v) if isinstance(v, tuple) else v for k, v in preset.items()},
           "cameras": cams, "bins_deg": BINS, "groups": {k: list(v) for k, v in GROUPS.items()},
           "targets": {k: targets[k].name for k in TARGET_KEYS}, "best_chess_detector": {f"{c}/{t}": v for (c, t), v in _DATA["best_chess"].items()},
           "detection": det_stats, "params": list(PARAM6),
           "truth": {c: intrinsics6(builtin_camera(c)).tolist() for c in cams},
           "summary": [dict(zip(("camera", "target", "method", "group", "n"), k), **v) for k, v in summary.items()],
           "calibrations": results, "elapsed_s": elapsed, "figures": [str(f) for f in figs],
           "code_hash": _DATA.get("code_hash") or code_hash()}
    write_json(out / "exp_fig78.json", doc)
    print(f"wrote {out / 'exp_fig78.md'}, {out / 'exp_fig78.json'}, " + ", ".join(map(str, figs)), flush=True)


def _best_cv(summary, cam_name, tkey):
    """The plain-OpenCV chessboard method (cv-classic or cv-sb) with the smaller median projection error overall."""
    def score(m):
        v = [s["projection_error_px"]["median"] for k, s in summary.items() if k[:3] == (cam_name, tkey, m) and s["ok"]]
        return float(np.median(v)) if v else np.inf
    return min(("cv-classic", "cv-sb"), key=score)


def relocalize_check(pool: dict, target, truth, max_views: int = 6) -> dict:
    """Re-localise the detected dots with the *true* camera and poses: the loop's floor.

    The refinement loop can only help if its re-localised centres, given a perfect model, are
    closer to the truth than the detector's bias-corrected centres. Returns the RMS (px, over
    all dots of the first ``max_views`` usable views) of detector centres, ellipse centres and
    re-localised centres vs the true projected centres.
    """
    from runecal.loop.relocalize import image_relocalizer

    vs = [i for i in np.flatnonzero(usable(pool, "", "rune"))[:max_views]]
    dets = [pool["det"][v]["rune"] for v in vs]
    views = [pool["views"][v] for v in vs]
    obs = observations_from_lists([d["point_index"] for d in dets], [d["xy"] for d in dets], truth.size)
    hook = image_relocalizer(lambda i: views[i].image(), target, obs)
    new = hook(truth, np.array([v.rt_cam_board for v in views]))

    def rms(qs, idxs):
        e = np.concatenate([q - views[i].point_xy[ix] for i, (q, ix) in enumerate(zip(qs, idxs))])
        return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))

    return {"views": len(vs), "dots": int(sum(len(d["point_index"]) for d in dets)),
            "dots_relocalised": int(new.n_observations),
            "detector_rms_px": rms([d["xy"] for d in dets], [d["point_index"] for d in dets]),
            "ellipse_rms_px": rms([d["xy_ellipse"] for d in dets], [d["point_index"] for d in dets]),
            "relocalised_rms_px": rms(list(new.q), list(new.point_index))}


if __name__ == "__main__":
    sys.exit(main(ARGS))
