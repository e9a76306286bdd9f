"""Experiment: what the calibration's noise model does to accuracy -> reports/exp_noise_model.md + .json.

    .venv/bin/python scripts/exp_noise_model.py [--seeds 0,1,2,3,4,5] [--views 15]
        [--clean strong:board6,mild:board6,strong:tag,mild:tag,strong:board6:30,strong:tag:30]
        [--photo strong,mild]
        [--photo-seeds 0,1,2] [--photo-views 20] [-j 2]

Every session is rendered (``runecal.render.session.write_session``), detected once with
``runecal calibrate``'s own two-pass detection (:func:`runecal.workflows.mono.detect_two_pass`,
cached on disk) and calibrated in-process by the CLI's calibration
(:func:`runecal.workflows.mono.calibrate_observations`: Zhang, mrcal, the target's
deformation, the image re-localisation loop) twice on the same detections: with the noise
model (``CalibrationParams.view_noise=True``, the default) and with equal weights
(``view_noise=False``, ``runecal calibrate --equal-weights``).

Sessions:

- *clean*: linear renders (blur 0.6 px, noise 2 grey levels, the plain look of
  ``scripts/bench_calibrate.py`` part A) of the A4 RUNE-129 six-tag board (*board6*, dots of
  2-6 px radius in the image) or one RUNE-129 tag filling the sheet (*tag*, 6-17 px), through
  the built-in ``strong`` (k1 = -0.35) or ``mild`` lens, 15 views (and 30 with the strong
  lens, as ``bench_calibrate`` part A);
- *photo*: the six-tag board printed on a laser printer (``Print.preset('laser')``: print
  scale, bow, toner spread) seen through the phone-like look ``Look.preset('photo')`` (RGGB
  mosaic and demosaicing, sRGB tone curve, shot noise, JPEG, lateral colour, vignetting), the
  ``all`` rows of ``reports/realism.md``.

Measured per calibration, against the true camera (a colour session's luminance camera,
its ``camera.yaml``): the projection error (RMS over a 40x30 image grid of estimated minus
true projection after the rotation fit, :func:`runecal.calibrate.projection_error_vs_truth`),
that of the first solve (loop pass 0), its 1-sigma from the result's own covariance (RMS over
40 draws of the intrinsics, as ``bench_calibrate``'s *loop 1σ*), each intrinsic's error in its
own sigma, the principal point's distance, and the CPU time of the calibration. Per group the
two weightings are compared seed by seed: the mean paired difference of the projection
errors with its standard error, t statistic and Wilcoxon signed-rank p, and the ratio of their
RMS over seeds; pooled over all sessions of a kind, the same in units of each session's own
projection 1-sigma. Per dot-size class, the final centres' true error against the truth and
the weight the noise model gave them, beside the weight inverse-variance weighting would give.

Units: pixels, millimetres; seconds of CPU (user + system, this process and its workers).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from _exp_common import SCRATCH, code_hash, command_line, report_header

ROOT = Path(__file__).resolve().parents[1]

#: The weightings compared: name -> CalibrationParams fields changed from the defaults.
VARIANTS = {"noise model": {"view_noise": True}, "equal weights": {"view_noise": False}}
#: Boards of the clean sessions (``rune_board`` arguments).
BOARDS = {"board6": {}, "tag": {"grid": (1, 1)}}
#: Draws of the intrinsics for the projection error's 1-sigma.
SIGMA_DRAWS = 40


def _key(*parts) -> str:
    return hashlib.sha1(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def session(kind: str, cam_name: str, board: str, seed: int, n_views: int, jobs: int) -> Path:
    """Render (or reuse) one session folder; its key covers its inputs and the renderer's code."""
    from runecal import __version__
    from runecal.camera import builtin_camera
    from runecal.render import Look, sample_poses
    from runecal.render.look import Print
    from runecal.render.session import write_session
    from runecal.targets.layout import rune_board

    cam = builtin_camera(cam_name)
    target = rune_board(family="rune129", sheet="A4", **BOARDS[board])
    poses = sample_poses(cam, target, n_views, np.random.default_rng([seed, n_views, 7]))
    if kind == "photo":
        look, printed = Look.preset("photo"), Print.preset("laser", target.sheet_size)
    else:
        look, printed = Look(blur_sigma_px=0.6, noise_sigma=2.0), None
    key = _key(__version__, code_hash(("render", "imageio.py")), target.to_dict(), cam.to_dict(), poses.tolist(),
               look.to_dict(), None if printed is None else printed.to_dict(), seed)
    folder = SCRATCH / "noise_model" / f"{kind}_{cam_name}_{board}_{n_views}_{seed}"
    stamp = folder / "KEY"
    if not (stamp.exists() and stamp.read_text() == key):
        write_session(folder, target, cam, poses, look, progress=False, printed=printed, seed=seed, jobs=jobs)
        stamp.write_text(key)
    return folder


def detections(folder: Path, jobs: int):
    """``runecal calibrate``'s detection of a session folder (cached beside it).

    Returns the observations, the image paths, each view's tone response, the target and the
    detection's CPU seconds. Keyed on the images and on the code detection runs (the detector,
    the codes, the camera model, the observations, the mono workflow and the calibration of its
    rough solve, which uses equal weights).
    """
    from runecal.calibrate import CalibrationParams
    from runecal.parallel import cpu_seconds
    from runecal.targets.model import read_target
    from runecal.workflows.files import list_images
    from runecal.workflows.mono import detect_two_pass, detections_observations

    target = read_target(folder / "target.json")
    files = list_images([str(folder)])
    code = code_hash(("detect", "coding", "camera.py", "observations.py", "workflows"))
    # keyed on the call too: pass 2 reads every image, as runecal calibrate does
    f = folder / f"detections_{_key(code, (folder / 'KEY').read_text(), 'pass 2 in every image')}.pkl"
    if f.is_file():
        with open(f, "rb") as fh:
            return pickle.load(fh)
    c0 = cpu_seconds()
    dets, _ = detect_two_pass(files, target, CalibrationParams(), jobs=jobs, progress=False)
    obs, _ = detections_observations(dets, target)
    by_path = {str(d.path): getattr(d, "response", "linear") for d in dets}
    out = (obs, list(obs.names), [by_path.get(str(p), "linear") for p in obs.names], target, cpu_seconds() - c0)
    with open(f, "wb") as fh:
        pickle.dump(out, fh)
    return out


def projection_sigma(result, truth_size) -> float:
    """Projection error expected from noise alone (px): RMS over :data:`SIGMA_DRAWS` intrinsics
    drawn from the result's covariance of their projection error against the estimate."""
    from runecal.calibrate import intrinsics_vector, projection_error_vs_truth
    from runecal.calibrate.uncertainty import camera_from_intrinsics

    cov = result.covariance
    if cov is None or not np.all(np.isfinite(cov)):
        return float("nan")
    x0 = intrinsics_vector(result.camera)
    xs = np.random.default_rng(0).multivariate_normal(x0, cov, size=SIGMA_DRAWS, method="eigh")
    e = [projection_error_vs_truth(camera_from_intrinsics(x, truth_size), result.camera)[0] for x in xs]
    return float(np.sqrt(np.mean(np.square(e))))


#: Dot-size classes of the centre-error diagnostic (quantiles of the apparent radius).
SIZE_CLASSES = 4


def size_classes(result, dot_truth: dict) -> list[dict]:
    """Per dot-size class (:data:`SIZE_CLASSES` quantiles of the apparent radius, px) of the
    result's inlier dots: the true error of the final centres (RMS per coordinate against the
    truth, px) and the mean weight the solve gave them. Inverse-variance weighting would give
    weights in the inverse ratio of the true errors."""
    o = result.observations
    r, e, w = [], [], []
    for v in range(o.n_views):
        keep = result.inlier[v]
        if not keep.any():
            continue
        xy = dot_truth[Path(o.names[v]).name][o.point_index[v][keep]]
        r.append(o.dot_radius_px[v][keep])
        e.append(o.q[v][keep] - xy)
        w.append(o.weight[v][keep])
    r, e, w = np.concatenate(r), np.concatenate(e), np.concatenate(w)
    edges = np.quantile(r, np.linspace(0, 1, SIZE_CLASSES + 1))
    out = []
    for b in range(SIZE_CLASSES):
        m = (r >= edges[b]) & ((r < edges[b + 1]) if b < SIZE_CLASSES - 1 else (r <= edges[b + 1]))
        out.append({"radius_px": [float(edges[b]), float(edges[b + 1])], "dots": int(m.sum()),
                    "true_error_px": float(np.sqrt(np.mean(e[m] ** 2))), "mean_weight": float(np.mean(w[m]))})
    return out


def calibrate_once(obs, paths, responses, target, truth, dot_truth: dict, fields: dict, jobs: int) -> dict:
    """One calibration of the detections with ``CalibrationParams(**fields)``; errors vs ``truth``
    (the camera) and ``dot_truth`` (image file name -> (P, 2) true dot centres, px)."""
    import dataclasses

    from runecal.calibrate import CalibrationParams, intrinsics_vector, projection_error_vs_truth
    from runecal.calibrate.uncertainty import INTRINSIC_NAMES
    from runecal.parallel import cpu_seconds
    from runecal.workflows.mono import calibrate_observations

    params = dataclasses.replace(CalibrationParams(), **fields)
    c0 = cpu_seconds()
    r, _ = calibrate_observations(obs, target, params, paths, jobs=jobs, progress=False, responses=responses)
    cpu = cpu_seconds() - c0
    names = INTRINSIC_NAMES(len(r.camera.dist))
    err = intrinsics_vector(r.camera) - intrinsics_vector(truth)
    z = {n: float(e / r.sigma[n]) for e, n in zip(err, names) if r.sigma.get(n, 0) > 0}
    w = np.concatenate([r.observations.weight[v][r.inlier[v]] for v in range(r.observations.n_views)])
    return {"projection_error_px": projection_error_vs_truth(r.camera, truth)[0],
            "first_solve_projection_error_px": projection_error_vs_truth(r.history[0].camera, truth)[0],
            "projection_sigma_px": projection_sigma(r, truth.size),
            "pp_error_px": float(np.hypot(*(r.camera.K[:2, 2] - truth.K[:2, 2]))),
            "param_errors": dict(zip(names, err.tolist())), "param_error_sigmas": z,
            "max_param_error_sigma": float(max(abs(v) for v in z.values())) if z else None,
            "rms_per_coordinate_px": r.rms_per_coordinate_px, "dots_used": r.n_inliers,
            "views_used": int(np.isfinite(r.rt_cam_board[:, 0]).sum()), "loop_kept": bool(r.camera.extra["loop_kept"]),
            "iterations": int(r.camera.extra["iterations"]),
            "weight_range": [float(np.percentile(w, 5)), float(np.percentile(w, 95))] if len(w) else None,
            "size_classes": size_classes(r, dot_truth), "calibrate_cpu_s": cpu}


def run_session(kind, cam_name, board, seed, n_views, jobs) -> dict:
    from runecal.camera import read_camera
    from runecal.render.session import read_truth

    folder = session(kind, cam_name, board, seed, n_views, jobs)
    truth = read_camera(folder / "camera.yaml")
    dot_truth = {Path(t.image).name: t.dot_xy for t in read_truth(folder)[0]}
    obs, paths, responses, target, det_cpu = detections(folder, jobs)
    row = {"kind": kind, "camera": cam_name, "board": board, "seed": seed, "views": n_views,
           "views_detected": obs.n_views, "dots_detected": int(obs.n_observations), "detect_cpu_s": det_cpu,
           "variants": {}}
    for name, fields in VARIANTS.items():
        row["variants"][name] = calibrate_once(obs, paths, responses, target, truth, dot_truth, fields, jobs)
    return row


def paired(rows: list[dict], a: str, b: str, key: str = "projection_error_px", scale: str | None = None) -> dict:
    """Seed-by-seed comparison of variant ``a`` with ``b`` on ``key`` (px).

    With ``scale`` (a key of ``b``, e.g. its projection sigma) each session's difference is
    divided by it: sessions of different noise levels pooled in units of their own sigma.
    Returns the RMS of each, the mean difference with its standard error and t statistic, the
    two-sided p of Wilcoxon's signed-rank test, the count where ``a`` is lower, and the ratio
    of the RMS.
    """
    from scipy.stats import wilcoxon

    ea = np.array([r["variants"][a][key] for r in rows])
    eb = np.array([r["variants"][b][key] for r in rows])
    d = ea - eb
    if scale is not None:
        d = d / np.array([r["variants"][b][scale] for r in rows])
    n = len(d)
    se = float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    p = float(wilcoxon(d).pvalue) if n > 1 and np.any(d != 0) else float("nan")
    return {"n": n, "rms_a": float(np.sqrt(np.mean(ea ** 2))), "rms_b": float(np.sqrt(np.mean(eb ** 2))),
            "mean_diff": float(d.mean()), "se_diff": se, "t": float(d.mean() / se) if se > 0 else float("nan"),
            "wilcoxon_p": p, "a_better": int(np.sum(d < 0)),
            "ratio_rms": float(np.sqrt(np.mean(ea ** 2) / np.mean(eb ** 2)))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0,1,2,3,4,5")
    ap.add_argument("--views", type=int, default=15)
    ap.add_argument("--clean", default="strong:board6,mild:board6,strong:tag,mild:tag,strong:board6:30,strong:tag:30",
                    help="camera:board[:views] groups of clean renders (views: --views)")
    ap.add_argument("--photo", default="strong,mild", help="cameras of the photo-like sessions ('' for none)")
    ap.add_argument("--photo-seeds", default="0,1,2")
    ap.add_argument("--photo-views", type=int, default=20)
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "reports" / "exp_noise_model"))
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    seeds = [int(s) for s in a.seeds.split(",") if s]
    pseeds = [int(s) for s in a.photo_seeds.split(",") if s]
    groups = []
    for g in a.clean.split(","):
        if g:
            cam, board, *nv = g.split(":")
            groups.append(("clean", cam, board, seeds, int(nv[0]) if nv else a.views))
    groups += [("photo", c, "board6", pseeds, a.photo_views) for c in a.photo.split(",") if c]
    rows = []
    for kind, cam, board, ss, nv in groups:
        for s in ss:
            r = run_session(kind, cam, board, s, nv, a.jobs)
            v = r["variants"]
            print(f"{kind} {cam} {board} seed {s}: " + ", ".join(
                f"{n} {x['projection_error_px']:.4f} (1s {x['projection_sigma_px']:.4f}, first {x['first_solve_projection_error_px']:.4f})"
                for n, x in v.items()), flush=True)
            rows.append(r)
    names = list(VARIANTS)
    summary = []
    for kind, cam, board, ss, nv in groups:
        rs = [r for r in rows if (r["kind"], r["camera"], r["board"], r["views"]) == (kind, cam, board, nv)]
        p = paired(rs, names[0], names[1])
        p0 = paired(rs, names[0], names[1], "first_solve_projection_error_px")
        sig = {n: float(np.sqrt(np.mean([r["variants"][n]["projection_sigma_px"] ** 2 for r in rs]))) for n in names}
        zmax = {n: float(np.median([r["variants"][n]["max_param_error_sigma"] for r in rs])) for n in names}
        cpu = {n: float(np.mean([r["variants"][n]["calibrate_cpu_s"] for r in rs])) for n in names}
        summary.append({"kind": kind, "camera": cam, "board": board, "views": nv, "seeds": ss, "paired": p,
                        "paired_first_solve": p0, "projection_sigma_rms": sig, "median_max_param_error_sigma": zmax,
                        "mean_calibrate_cpu_s": cpu})
    pooled = {kind: paired([r for r in rows if r["kind"] == kind], names[0], names[1], scale="projection_sigma_px")
              for kind in dict.fromkeys(g[0] for g in groups)}
    elapsed = time.perf_counter() - t0
    write_report(Path(a.out), rows, summary, pooled, command_line(__file__, argv if argv is not None else sys.argv[1:]),
                 elapsed, vars(a))
    return 0


def class_weight_mismatch(rows: list[dict], variant: str) -> float:
    """Largest relative difference (fraction) over the size classes between the mean weight
    ``variant`` gave a class and the inverse-variance weight (1 / true error, scaled to the same
    mean), from the classes' errors and weights pooled over ``rows``."""
    ncls = len(rows[0]["variants"][variant]["size_classes"])
    err = np.array([np.sqrt(np.mean([r["variants"][variant]["size_classes"][k]["true_error_px"] ** 2 for r in rows]))
                    for k in range(ncls)])
    wt = np.array([np.mean([r["variants"][variant]["size_classes"][k]["mean_weight"] for r in rows])
                   for k in range(ncls)])
    ideal = (1.0 / err) * wt.mean() / np.mean(1.0 / err)
    return float(np.max(np.abs(wt / ideal - 1.0)))


def reading(rows, summary, pooled, a: str, b: str) -> list[str]:
    """The report's summary lines, from the numbers (significance: |t| beyond the two-sided 5 %
    point of Student's t with n - 1 degrees of freedom)."""
    from scipy.stats import t as student

    out = []
    for kind in pooled:
        ss = [s for s in summary if s["kind"] == kind]
        crit = {s["paired"]["n"]: float(student.ppf(0.975, s["paired"]["n"] - 1)) for s in ss}
        worse = [s for s in ss if s["paired"]["t"] > crit[s["paired"]["n"]]]
        better = [s for s in ss if s["paired"]["t"] < -crit[s["paired"]["n"]]]
        lower = sum(s["paired"]["mean_diff"] < 0 for s in ss)
        p = pooled[kind]

        def names(g):
            return ", ".join(f"{s['camera']} {s['board']} {s['views']} views (t = {s['paired']['t']:+.1f})"
                             for s in g) or "none"

        sig = [s["projection_sigma_rms"][a] / s["projection_sigma_rms"][b] for s in ss]
        mism = [class_weight_mismatch([r for r in rows if (r["kind"], r["camera"], r["board"], r["views"])
                                       == (s["kind"], s["camera"], s["board"], s["views"])], a) for s in ss]
        out.append(f"- *{kind}*: *{a}*'s mean error is the lower in {lower} of {len(ss)} groups; significantly "
                   f"higher (5 %) in: {names(worse)}; significantly lower in: {names(better)}. Pooled over its "
                   f"{p['n']} sessions in units of each session's 1σ: {p['mean_diff']:+.2f} +- {p['se_diff']:.2f} "
                   f"(t = {p['t']:+.1f}, Wilcoxon p = {p['wilcoxon_p']:.3f}; *{a}* lower in {p['a_better']}). "
                   f"Its own projection 1σ is {min(sig):.2f}-{max(sig):.2f}x *{b}*'s; its size-class weights "
                   f"are within {100 * min(mism):.0f}-{100 * max(mism):.0f} % of 1 / true centre error.")
    more = [r for r in rows if r["variants"][a]["views_used"] > r["variants"][b]["views_used"]]
    out.append(f"- Sessions where *{a}* kept views that *{b}* rejected: "
               + ("; ".join(f"{r['kind']} {r['camera']} {r['board']} {r['views']} views seed {r['seed']} "
                            f"({r['variants'][a]['views_used']} / {r['variants'][b]['views_used']} views, error "
                            f"{r['variants'][a]['projection_error_px']:.4f} / {r['variants'][b]['projection_error_px']:.4f} px, "
                            f"weights 5-95 % {r['variants'][a]['weight_range'][0]:.2f}-"
                            f"{r['variants'][a]['weight_range'][1]:.2f})" for r in more) or "none") + ".")
    return out


def write_report(out: Path, rows, summary, pooled: dict, command: str, elapsed: float, args: dict,
                 code: str | None = None) -> None:
    """Write ``out``.md and .json; ``code``: the :func:`code_hash` the numbers came from
    (default: the current code)."""
    from runecal.fileio import write_json, write_text

    code = code or code_hash()
    names = list(VARIANTS)
    a, b = names
    lines = report_header("Noise model vs equal weights: projection error against the truth", command, 0, elapsed,
                          code=code, extra=[f"Parameters: {json.dumps(args)}. Variants: "
                           + "; ".join(f"*{n}*: `CalibrationParams({', '.join(f'{k}={v!r}' for k, v in f.items())})`"
                                       for n, f in VARIANTS.items()) + ".", "",
                           (__doc__ or "").split("\n\n", 2)[2].strip(), ""])
    lines += ["## Paired over seeds", "",
              f"Projection error vs truth, px: RMS over seeds of each; mean paired difference "
              f"({a} - {b}) +- its standard error, t = mean / SE (|t| > 2.57 at 6 seeds, 4.30 at 3, is "
              f"significant at 5 %), p: two-sided Wilcoxon signed-rank (6 seeds cannot go below 0.031, 3 below "
              f"0.25); seeds where *{a}* is better; *1σ*: RMS over seeds of each result's own "
              f"projection-error sigma; *first solve*: the same for loop pass 0; |z|max: median over seeds of "
              f"the largest intrinsic error in its own sigma.", "",
              f"| images | camera | board | views | seeds | {a} px | {b} px | ratio | diff px (+- SE) | t | p | "
              f"{a} better | 1σ {a} / {b} px | first solve {a} / {b} px (t) | |z|max {a} / {b} | "
              f"calibrate CPU s {a} / {b} |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        p, p0 = s["paired"], s["paired_first_solve"]
        lines.append(f"| {s['kind']} | {s['camera']} | {s['board']} | {s['views']} | {p['n']} | {p['rms_a']:.4f} | "
                     f"{p['rms_b']:.4f} | {p['ratio_rms']:.2f} | {p['mean_diff']:+.4f} +- {p['se_diff']:.4f} | "
                     f"{p['t']:+.1f} | {p['wilcoxon_p']:.2f} | {p['a_better']}/{p['n']} | "
                     f"{s['projection_sigma_rms'][a]:.4f} / "
                     f"{s['projection_sigma_rms'][b]:.4f} | {p0['rms_a']:.4f} / {p0['rms_b']:.4f} ({p0['t']:+.1f}) | "
                     f"{s['median_max_param_error_sigma'][a]:.1f} / {s['median_max_param_error_sigma'][b]:.1f} | "
                     f"{s['mean_calibrate_cpu_s'][a]:.1f} / {s['mean_calibrate_cpu_s'][b]:.1f} |")
    lines += ["", f"Pooled over every session of a kind, each session's difference ({a} - {b}) in units of "
              f"*{b}*'s own projection 1σ:", "",
              "| images | sessions | mean diff (1σ units, +- SE) | t | p | " + f"{a} better |", "|---|---|---|---|---|---|"]
    for kind, p in pooled.items():
        lines.append(f"| {kind} | {p['n']} | {p['mean_diff']:+.2f} +- {p['se_diff']:.2f} | {p['t']:+.1f} | "
                     f"{p['wilcoxon_p']:.3f} | {p['a_better']}/{p['n']} |")
    lines += ["", "## Reading", ""] + reading(rows, summary, pooled, a, b)
    lines += ["", "## Centre error by dot size", "",
              f"The final centres' true error per dot-size class (quartiles of the apparent radius of the inlier "
              f"dots, px; the class's radius range is the median over seeds), RMS per coordinate over the seeds "
              f"(px), under each weighting, the mean weight *{a}* gave the class, and the weight inverse-variance "
              f"weighting would give (1 / true error, scaled to the same mean weight).", "",
              f"| images | camera | board, views | radius px | true error {a} / {b} px | weight {a} | "
              f"1 / error weight |", "|---|---|---|---|---|---|---|"]
    for s in summary:
        rs = [r for r in rows if (r["kind"], r["camera"], r["board"], r["views"])
              == (s["kind"], s["camera"], s["board"], s["views"])]
        ncls = len(rs[0]["variants"][a]["size_classes"])
        err = {n: np.array([[np.sqrt(np.mean([r["variants"][n]["size_classes"][k]["true_error_px"] ** 2
                                              for r in rs]))] for k in range(ncls)]).ravel() for n in names}
        wt = np.array([np.mean([r["variants"][a]["size_classes"][k]["mean_weight"] for r in rs]) for k in range(ncls)])
        ideal = (1.0 / err[a]) * wt.mean() / np.mean(1.0 / err[a])
        for k in range(ncls):
            lo = np.median([r["variants"][a]["size_classes"][k]["radius_px"][0] for r in rs])
            hi = np.median([r["variants"][a]["size_classes"][k]["radius_px"][1] for r in rs])
            lines.append(f"| {s['kind']} | {s['camera']} | {s['board']} {s['views']} | {lo:.1f}-{hi:.1f} | "
                         f"{err[a][k]:.4f} / {err[b][k]:.4f} | {wt[k]:.2f} | {ideal[k]:.2f} |")
    lines += ["", "## Sessions", "",
              f"| images | camera | board | seed | views used | dots | {a} proj / 1σ / first px | "
              f"{b} proj / 1σ / first px | loop kept {a} / {b} | weights 5-95 % ({a}) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        x, y = r["variants"][a], r["variants"][b]
        wr = x["weight_range"]
        lines.append(f"| {r['kind']} | {r['camera']} | {r['board']} | {r['seed']} | {x['views_used']}/{r['views']} | "
                     f"{x['dots_used']} | {x['projection_error_px']:.4f} / {x['projection_sigma_px']:.4f} / "
                     f"{x['first_solve_projection_error_px']:.4f} | {y['projection_error_px']:.4f} / "
                     f"{y['projection_sigma_px']:.4f} / {y['first_solve_projection_error_px']:.4f} | "
                     f"{'yes' if x['loop_kept'] else 'no'} / {'yes' if y['loop_kept'] else 'no'} | "
                     + (f"{wr[0]:.2f}-{wr[1]:.2f} |" if wr else "- |"))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(out.with_suffix(".md"), "\n".join(lines) + "\n")
    write_json(out.with_suffix(".json"), {"command": command, "args": args, "code_hash": code, "elapsed_s": elapsed,
                                          "variants": VARIANTS, "summary": summary, "pooled": pooled, "rows": rows})


if __name__ == "__main__":
    sys.exit(main())
