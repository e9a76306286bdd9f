"""Pose accuracy, the paper's Fig. 6 protocol -> reports/exp_pose.md/.json and reports/exp/pose_*.png.

    .venv/bin/python scripts/exp_pose_accuracy.py [--full] [-j 2] [--seed 6] [--out reports]

Bergamasco et al. (PAMI 2016), Sec. 3.1: a 1024x768 camera, one marker at the image centre
spanning about 400x400 pixels, rendered with additive Gaussian noise, blur and view angle;
the error is the angle between the recovered and the true marker-plane normal (the paper's
Delta alpha: arc-cosine of the dot product of the last columns of the rotation matrices).

Markers (all the same outer size, 105.6 mm = 2 R (1 + 1/17.8) for R = 50 mm, i.e. the outer
dots' extent, seen from 290 mm so that it spans 400 px):

* RUNE-43 and RUNE-129 tags (``runecal.targets.rune_tag``), detected by
  ``runecal.detect.detect_image`` with the known camera (bias-corrected dot centres);
* an OpenCV ArUco marker (DICT_4X4_50 id 0, black border included in the 105.6 mm), rendered
  by runecal's renderer through ``runecal.testing.targets.aruco_target`` (its black cells as a
  chessboard-kind target) and detected by ``cv2.aruco.ArucoDetector`` with
  ``CORNER_REFINE_SUBPIX``.

Pose from the detected points by ``cv2.solvePnP`` (IPPE, then ITERATIVE (LM) from it) with the
known camera (K and distortion). Three sweeps (each the others at their base value):
noise sigma (grey levels of 255; base 5 for the other sweeps), Gaussian blur sigma (px; base 0),
view angle (deg between the marker normal and the optical axis; base 0.3 rad = 17.2 deg as the
paper's noise test). Every repeat draws the tilt axis and the in-plane roll at random.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

QUICK = dict(noise=(0, 20, 50, 80), blur=(0.0, 1.5, 3.0), angle=(0, 30, 60, 70), repeats=3)
FULL = dict(noise=(0, 5, 10, 20, 30, 40, 50, 60, 70, 80), blur=(0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0),
            angle=(0, 10, 20, 30, 40, 50, 60, 70), repeats=30)
BASE = dict(noise=5.0, blur=0.0, angle=float(__import__("math").degrees(0.3)))


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--full", action="store_true", help=f"complete protocol {FULL}; default quick {QUICK}")
    p.add_argument("-j", "--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--seed", type=int, default=6, help="master seed (default 6)")
    p.add_argument("--repeats", type=int, default=None, help="repeats per condition (overrides the preset)")
    p.add_argument("--out", default="reports", help="report folder (default reports)")
    return p.parse_args(argv)


ARGS = parse_args() if __name__ == "__main__" else None

import numpy as np  # noqa: E402

from runecal.render import look_at_pose  # noqa: E402
from runecal.testing.experiments import robust_summary, run_tasks  # noqa: E402
from runecal.testing.metrics import normal_angle_deg  # noqa: E402
from runecal.testing.targets import aruco_target  # noqa: E402

from _exp_common import SCRATCH, command_line, render_cached, report_header, rune_detect_cached  # noqa: E402

MARKERS = ("rune43", "rune129", "aruco")
LABEL = {"rune43": "RUNE-43", "rune129": "RUNE-129", "aruco": "ArUco 4x4 (OpenCV)"}
RADIUS = 50.0
SIDE = 2 * RADIUS * (1 + 1 / 17.8)  # outer extent of the outer dots, mm
SPAN_PX = 400.0

_DATA: dict = {}


def make_targets() -> dict:
    from runecal.targets import rune_tag

    return {"rune43": rune_tag("rune43", radius=RADIUS), "rune129": rune_tag("rune129", radius=RADIUS),
            "aruco": aruco_target(0, side_mm=SIDE, dictionary="DICT_4X4_50")}


def centre_of(target) -> np.ndarray:
    """Board-frame centre of the marker (tag centre or the middle of the ArUco corners), mm."""
    if target.kind == "rune":
        return np.asarray(target.tags[0].center, float)
    return target.corner_xyz[:, :2].mean(axis=0)


def pose_at_centre(target, camera, tilt_deg: float, azimuth: float, roll: float) -> np.ndarray:
    """rt_cam_board with the marker centre on the optical axis at the depth where it spans SPAN_PX."""
    return look_at_pose((0.0, 0.0, camera.fx * SIDE / SPAN_PX), centre_of(target), np.radians(tilt_deg), azimuth, roll)


def solve_pnp(p_board: np.ndarray, q: np.ndarray, camera) -> np.ndarray:
    """IPPE then iterative LM (``cv2.solvePnP``) with the known camera; NaN when it fails."""
    import cv2

    if len(p_board) < 4:
        return np.full(6, np.nan)
    obj = np.ascontiguousarray(p_board, np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(q, np.float64).reshape(-1, 1, 2)
    K, dist = np.asarray(camera.K, float), np.asarray(camera.dist, float)
    ok, r, t = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return np.full(6, np.nan)
    ok, r, t = cv2.solvePnP(obj, img, K, dist, r, t, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
    return np.r_[r.ravel(), t.ravel()] if ok else np.full(6, np.nan)


def detect_aruco(img: np.ndarray, marker_id: int = 0) -> np.ndarray | None:
    """The 4 corners (4, 2) px of ``marker_id`` (ArUco order), or None."""
    import cv2

    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(d, p)
    corners, ids, _ = det.detectMarkers(img)
    if ids is None:
        return None
    for c, i in zip(corners, ids.ravel()):
        if int(i) == marker_id:
            return np.asarray(c, float).reshape(4, 2)
    return None


def _task(t):
    sweep, value, rep, mkey, seed = t
    from runecal.camera import builtin_camera
    from runecal.render import Look

    cam = builtin_camera("small")
    target = _DATA["targets"][mkey]
    noise = value if sweep == "noise" else BASE["noise"]
    blur = value if sweep == "blur" else BASE["blur"]
    angle = value if sweep == "angle" else BASE["angle"]
    # the same pose for every marker in a (sweep, value, repeat): drawn from a seed without the marker
    rng = np.random.default_rng([seed, 0, ("noise", "blur", "angle").index(sweep), int(round(value * 100)), rep])
    az, roll = rng.uniform(0, 2 * np.pi), rng.uniform(-np.pi, np.pi)
    rt = pose_at_centre(target, cam, angle, az, roll)
    look = Look(blur_sigma_px=float(blur), noise_sigma=float(noise), truth_margin_px=max(1.5, 2.5 * blur))
    v = render_cached(SCRATCH / "pose" / mkey, [(target, rt)], cam, look,
                      (seed, 1, ("noise", "blur", "angle").index(sweep), int(round(value * 100)), rep, MARKERS.index(mkey)))
    out = {"sweep": sweep, "value": float(value), "repeat": int(rep), "marker": mkey, "found": False,
           "n_points": 0, "err_deg": float("nan"), "err_detector_deg": float("nan"), "point_rms_px": float("nan")}
    if target.kind == "rune":
        d = rune_detect_cached(v, target, camera=cam)
        if d["found"] and len(d["point_index"]) >= 4:
            rt_est = solve_pnp(target.points[d["point_index"]], d["xy"], cam)
            out.update(found=True, n_points=int(len(d["point_index"])), err_deg=normal_angle_deg(rt_est, rt),
                       err_detector_deg=normal_angle_deg(d["rt"], rt),
                       point_rms_px=float(np.sqrt(np.mean(np.sum((d["xy"] - v.point_xy[d["point_index"]]) ** 2, axis=1)))))
    else:
        c = detect_aruco(v.image())
        if c is not None:
            rt_est = solve_pnp(target.corner_xyz, c, cam)
            out.update(found=True, n_points=4, err_deg=normal_angle_deg(rt_est, rt),
                       point_rms_px=float(np.sqrt(np.mean(np.sum((c - v.point_xy) ** 2, axis=1)))))
    return out


def plot(summary: dict, preset: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    xl = {"noise": "noise sigma (grey levels of 255)", "blur": "blur sigma (px)", "angle": "view angle (deg)"}
    for ax, sweep in zip(axes, ("noise", "blur", "angle")):
        for mi, m in enumerate(MARKERS):
            xs = list(preset[sweep])
            med = np.array([summary[(sweep, float(x), m)]["median"] for x in xs])
            lo = np.array([summary[(sweep, float(x), m)]["p25"] for x in xs])
            hi = np.array([summary[(sweep, float(x), m)]["p75"] for x in xs])
            ax.plot(xs, med, marker="o", ms=3, color=f"C{mi}", label=LABEL[m])
            ax.fill_between(xs, lo, hi, color=f"C{mi}", alpha=0.2)
        ax.set_yscale("log")
        ax.set_xlabel(xl[sweep])
        ax.set_ylabel("normal angle error (deg)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Fig. 6 protocol: pose (plane normal) error, median and 25-75 % band", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=70)
    plt.close(fig)


def _f(x, p=3):
    return "-" if x is None or not np.isfinite(x) else f"{x:.{p}g}"


def main(args) -> int:
    from runecal.fileio import write_json, write_text

    t0 = time.perf_counter()
    preset = dict(FULL if args.full else QUICK)
    if args.repeats:
        preset["repeats"] = args.repeats
    _DATA["targets"] = make_targets()
    tasks = [(sweep, float(v), rep, m, args.seed) for sweep in ("noise", "blur", "angle") for v in preset[sweep]
             for rep in range(preset["repeats"]) for m in MARKERS]
    print(f"{len(tasks)} renders + detections", flush=True)
    res = run_tasks(_task, tasks, args.jobs, progress="pose")
    summary, rate, npts, perr = {}, {}, {}, {}
    for sweep in ("noise", "blur", "angle"):
        for v in preset[sweep]:
            for m in MARKERS:
                rs = [r for r in res if r["sweep"] == sweep and r["value"] == float(v) and r["marker"] == m]
                summary[(sweep, float(v), m)] = robust_summary([r["err_deg"] for r in rs])
                summary[(sweep, float(v), m)]["detector_median"] = robust_summary([r["err_detector_deg"] for r in rs])["median"]
                rate[(sweep, float(v), m)] = sum(r["found"] for r in rs) / len(rs)
                npts[(sweep, float(v), m)] = float(np.mean([r["n_points"] for r in rs if r["found"]] or [0]))
                perr[(sweep, float(v), m)] = robust_summary([r["point_rms_px"] for r in rs])["median"]
    out = Path(args.out)
    fig = out / "exp" / "pose_fig6.png"
    plot(summary, preset, fig)
    elapsed = time.perf_counter() - t0
    cmd = command_line(__file__, sys.argv[1:])
    from runecal.camera import builtin_camera

    cam = builtin_camera("small")
    L = report_header("Fig. 6 protocol: pose accuracy of RUNE-43, RUNE-129 and ArUco", cmd, args.seed, elapsed)
    L += ["## Setup", "",
          f"* Camera `builtin_camera('small')`: 1024x768, fx = fy = {cam.fx:g} px, distortion {np.asarray(cam.dist).tolist()} "
          "(known to the detectors and to PnP).",
          f"* Markers of one outer size, {SIDE:.1f} mm (RUNE: R = {RADIUS:g} mm, extent of the outer dots; ArUco "
          f"DICT_4X4_50 id 0, border included), centre on the optical axis at {cam.fx * SIDE / SPAN_PX:.1f} mm, so the "
          f"marker spans {SPAN_PX:g} px fronto-parallel. Each repeat draws the tilt axis and the roll; the three "
          "markers of a repeat share the pose.",
          f"* Sweeps (the others at base: noise {BASE['noise']:g} grey levels, blur {BASE['blur']:g} px, angle "
          f"{BASE['angle']:.1f} deg = 0.3 rad): noise {list(preset['noise'])}, blur {list(preset['blur'])}, angle "
          f"{list(preset['angle'])}; {preset['repeats']} repeats each. Look otherwise runecal's default (flat "
          "background, 8 bit, area sampling); blur 0 = no PSF.",
          "* RUNE: `detect_image(img, tag, camera=cam)` -> bias-corrected dot centres -> `cv2.solvePnP` (IPPE, then "
          "ITERATIVE from it). ArUco: `cv2.aruco.ArucoDetector` (CORNER_REFINE_SUBPIX) -> 4 corners -> the same PnP.",
          "* Error: angle between recovered and true plane normal (`atan2(|n1 x n2|, n1.n2)`), degrees "
          "(1 deg = 17.5 mrad). Median and 25-75 % over the repeats where the marker was found; 'found' = "
          "detection rate.", "",
          "## Results", ""]
    for sweep, unit in (("noise", "grey levels"), ("blur", "px"), ("angle", "deg")):
        L += [f"### {sweep} ({unit})", "",
              "| " + sweep + " | " + " | ".join(f"{LABEL[m]} median deg [p25, p75] (found)" for m in MARKERS)
              + " | ArUco / RUNE-129 | ArUco / RUNE-43 |", "|---|" + "---|" * (len(MARKERS) + 2)]
        for v in preset[sweep]:
            cells = []
            for m in MARKERS:
                s = summary[(sweep, float(v), m)]
                cells.append(f"{_f(s['median'])} [{_f(s['p25'], 2)}, {_f(s['p75'], 2)}] ({rate[(sweep, float(v), m)]:.0%})")
            a = summary[(sweep, float(v), "aruco")]["median"]
            r1 = summary[(sweep, float(v), "rune129")]["median"]
            r4 = summary[(sweep, float(v), "rune43")]["median"]
            L.append(f"| {v:g} | " + " | ".join(cells) + f" | {_f(a / r1, 2)}x | {_f(a / r4, 2)}x |")
        L += [""]
    ratios129 = [summary[k[:2] + ("aruco",)]["median"] / summary[k]["median"] for k in summary if k[2] == "rune129"
                 and np.isfinite(summary[k]["median"]) and np.isfinite(summary[k[:2] + ("aruco",)]["median"])]
    ratios43 = [summary[k[:2] + ("aruco",)]["median"] / summary[k]["median"] for k in summary if k[2] == "rune43"
                and np.isfinite(summary[k]["median"]) and np.isfinite(summary[k[:2] + ("aruco",)]["median"])]
    L += ["### Summary", "",
          f"* Median over all conditions of (ArUco median error / RUNE median error): RUNE-129 "
          f"{_f(float(np.median(ratios129)) if ratios129 else float('nan'), 3)}x (range {_f(min(ratios129, default=float('nan')), 2)}"
          f"-{_f(max(ratios129, default=float('nan')), 2)}x), RUNE-43 {_f(float(np.median(ratios43)) if ratios43 else float('nan'), 3)}x "
          f"(range {_f(min(ratios43, default=float('nan')), 2)}-{_f(max(ratios43, default=float('nan')), 2)}x).",
          "* Points used per detection (mean over found): " + "; ".join(
              f"{LABEL[m]} {np.mean([npts[k] for k in npts if k[2] == m]):.0f}" for m in MARKERS) + ".",
          "* Median point error vs truth at the lowest noise level of the sweep: " + "; ".join(
              f"{LABEL[m]} {_f(perr[('noise', float(preset['noise'][0]), m)])} px (noise {preset['noise'][0]})"
              for m in MARKERS) + ".",
          "* The detector's own board pose (`ImageDetections.rt_cam_board`, IPPE + LM on undistorted points) gives "
          "(median over all conditions) RUNE-129 " + _f(float(np.nanmedian([summary[k]['detector_median'] for k in summary
                                                                          if k[2] == 'rune129']))) + " deg, RUNE-43 "
          + _f(float(np.nanmedian([summary[k]['detector_median'] for k in summary if k[2] == 'rune43']))) + " deg.", "",
          "![Fig. 6 protocol](exp/pose_fig6.png)", "",
          "## The paper beside ours", "",
          "* Paper, Fig. 6 (1024x768, one marker at the centre spanning 400x400 px, against ARToolkit and "
          "ARToolkitPlus): RUNE-43 and RUNE-129 always recover a more faithful pose, RUNE-129 better than RUNE-43 "
          "(more correspondences); ARToolkitPlus breaks beyond noise sigma 80; blur matters little; larger view angles "
          "give *smaller* errors while the marker is still recognised; overall RUNE is 'about one order of "
          "magnitude' better, with errors around 1e-3 rad (0.057 deg). The paper's baselines are ARToolkit(Plus); "
          "ours is OpenCV's ArUco with sub-pixel corner refinement, today's common choice.",
          "* Ours: see the ratio columns. The tables give the numbers; the figure has the same layout as the paper's "
          "Fig. 6 (error on a log axis vs noise, blur, angle).", "",
          "## Limits", "",
          f"* {preset['repeats']} repeats per condition"
          + (": a median is one draw of a few and the ratios are rough (`--full`: 30 repeats)." if preset["repeats"] < 10
             else "; the 25-75 % columns show the spread of one draw."),
          "* ArUco gives 4 points only (the marker's outer corners). Its corner refinement was chosen by a probe "
          "(5 random poses, noise 5, blur 0; corner RMS vs truth): NONE 0.68 px, SUBPIX 0.21 px, CONTOUR 0.37 px, "
          "APRILTAG 0.71 px, so SUBPIX (default window) is used.",
          "* RUNE detections at noise sigma 80: see the 'found' column; the paper reports RUNE working where "
          "ARToolkitPlus breaks (beyond 80).", ""]
    write_text(out / "exp_pose.md", "\n".join(L))
    write_json(out / "exp_pose.json", {
        "command": cmd, "seed": args.seed, "preset": {k: list(v) if isinstance(v, tuple) else v for k, v in preset.items()},
        "base": BASE, "side_mm": SIDE, "span_px": SPAN_PX, "camera": "small",
        "summary": [dict(sweep=k[0], value=k[1], marker=k[2], found=rate[k], mean_points=npts[k],
                         median_point_rms_px=perr[k], **v) for k, v in summary.items()],
        "runs": res, "elapsed_s": elapsed, "figure": str(fig)})
    print(f"wrote {out / 'exp_pose.md'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(ARGS))
