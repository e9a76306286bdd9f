"""Benchmark of detector stages 1, 2 and 6: dot-centre accuracy, noise floor and speed.

    .venv/bin/python scripts/bench_ellipses.py [--quick] [--out reports]
        -> reports/ellipses.json (all numbers) and the tables of reports/ellipses.md on stdout

Images are made by ``runecal.render`` (the same renderer and targets as
scripts/bench_detect.py): a RUNE-129 tag from ``runecal.targets.layout.rune_tag`` (R = 50 mm,
79 dots, dot radii 1.87-2.81 mm) seen by the built-in ``small`` camera (1024x768, f = 1100 px)
with (``small``) and without (``pinhole``) its distortion, 420-560 mm away, tilted 0-60 deg
about a random axis, random roll and offset; ``Look(blur_sigma_px=0.6, noise_sigma=2.0)``,
otherwise the renderer's defaults (paper 0.85, ink 0.08 of full scale: contrast 196 grey
levels; 4x4 analytic sub-cells per edge pixel; uint8).

Each pose is rendered once in linear light (``render_linear`` + ``effects.optics``, the first
two stages of ``render_view``) and passed through ``effects.sensor`` several times: with
noise (``--noise-draws`` independent draws, the ``render_view`` image) and once noise-free
without quantisation (``dtype='float32'``). Per dot, against the true projected centre
(``ViewTruth.dot_xy``, distortion included):

- ``ellipse``: stage-2 ellipse centre (``Ellipses.center``, JSON ``xy_ellipse``);
- ``corrected``: :func:`runecal.detect.s11_centers.correct_centers` with the true pose (``xy``);
- ``relocalized``: :func:`runecal.loop.conic.relocalize` with the true model and
  predictions perturbed by 1 px;
- ``systematic``: ``corrected`` on the noise-free image (renderer + estimator bias);
- ``noise``: ``corrected`` (noisy) minus ``corrected`` (noise-free) for the same dot, i.e. the
  part the noise causes; compared with
- ``crlb``: the Cramer-Rao bound of a centre measured from a blurred step edge (see
  :func:`crlb_center`).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from scipy.spatial import cKDTree  # noqa: E402

from runecal import __version__  # noqa: E402
from runecal.camera import builtin_camera  # noqa: E402
from runecal.detect.s11_centers import correct_centers  # noqa: E402
from runecal.detect.conics import ellipse_from_conic, project_circle_conic  # noqa: E402
from runecal.detect.dots import EllipseParams  # noqa: E402
from runecal.detect.ellipses import find_ellipses  # noqa: E402
from runecal.loop.conic import relocalize  # noqa: E402
from runecal.fileio import write_json  # noqa: E402
from runecal.render import Look, look_at_pose  # noqa: E402
from runecal.render import effects  # noqa: E402
from runecal.render.scene import render_linear  # noqa: E402
from runecal.targets.layout import rune_tag  # noqa: E402

TILTS = [0, 15, 30, 45, 60]
CAMERAS = ("pinhole", "small")


def refined(E, params):
    """The dots stage 2 fitted (``residual <= max_residual_px``), dropping the stage-1
    fallbacks that ``EllipseParams.keep_unrefined`` returns."""
    return E.subset(E.residual <= params.max_residual_px) if E else E


def crlb_center(conic_px, contrast, blur_px, noise_sigma):
    """Cramer-Rao bound of a dot's centre from its blurred edge, per-point RMS, pixels.

    A straight step edge of height ``A`` blurred by a Gaussian of ``sigma_b`` and integrated
    over the unit pixel (variance 1/12) has the profile derivative ``A g(x)``, ``g`` a unit
    Gaussian of ``s^2 = sigma_b^2 + 1/12``; with white noise ``sigma_n`` (plus 1/12 grey^2 of
    quantisation) the Fisher information on the edge's normal offset per pixel of edge length
    is ``I_l = A^2 / (2 sqrt(pi) s sigma_n^2)``. A centre shift ``dq`` moves the edge at arc
    position ``l`` by ``n(l) . dq``, so ``F = I_l \\oint n n^T dl`` (centre decoupled from the
    axes, angle, contrast and blur by the ellipse's symmetry) and the bound on the per-point
    RMS is ``sqrt(trace F^-1)`` (``2 / sqrt(P I_l)`` for a circle of perimeter ``P``).

    Parameters
    ----------
    conic_px : (N, 3, 3) float
        The dots' image conics (undistorted pinhole projection is close enough).
    contrast : float, grey levels
    blur_px : float, pixels
    noise_sigma : float, grey levels

    Returns
    -------
    (N,) float, pixels
    """
    _, axes, _ = ellipse_from_conic(conic_px)
    a, b = axes[:, :1], axes[:, 1:]
    t = np.linspace(0, 2 * np.pi, 256, endpoint=False)[None]
    tx, ty = -a * np.sin(t), b * np.cos(t)  # tangent (ellipse frame)
    dl = np.hypot(tx, ty) * (2 * np.pi / t.shape[1])
    nx, ny = ty / np.hypot(tx, ty), -tx / np.hypot(tx, ty)
    Fxx, Fyy = (nx * nx * dl).sum(1), (ny * ny * dl).sum(1)  # Fxy = 0 by symmetry
    s = np.sqrt(blur_px ** 2 + 1 / 12)
    I_l = contrast ** 2 / (2 * np.sqrt(np.pi) * s * (noise_sigma ** 2 + 1 / 12))
    return np.sqrt(1 / (I_l * Fxx) + 1 / (I_l * Fyy))


def match(E, truth, tol=2.0):
    """Index into E of the ellipse nearest each true centre, and which are within tol px."""
    if not E:
        return np.zeros(len(truth), int), np.zeros(len(truth), bool)
    d, j = cKDTree(E.center).query(truth)
    return j, d < tol


def run_accuracy(args, params, tg, look):
    rows = []
    cams = {"small": builtin_camera("small")}
    cams["pinhole"] = cams["small"].replace(dist=np.zeros(5))
    for cam_name in CAMERAS:
        cam = cams[cam_name]
        for tilt in TILTS:
            for k in range(args.poses):
                rng = np.random.default_rng([args.seed, tilt, k])
                z, axis, roll = rng.uniform(420, 560), rng.uniform(0, 180), rng.uniform(0, 360)
                off = rng.uniform(-60, 60, 2)
                rt = look_at_pose((off[0], off[1], z), tg.tags[0].center, np.radians(tilt), np.radians(axis),
                                  np.radians(roll))
                lin, truths, _ = render_linear(cam, [(tg, rt)], look, rng)
                lin = effects.optics(lin, look)
                tr = truths[0]
                vis = tr.dot_visible
                truth = tr.dot_xy[vis]
                clean = effects.sensor(lin, replace(look, noise_sigma=0.0, dtype="float32"), rng)
                # the refined dots only (EllipseParams.keep_unrefined: a caller that needs
                # sub-pixel centres keeps residual <= max_residual_px)
                E0 = refined(find_ellipses(clean, params), params)
                j0, f0 = match(E0, truth)
                xy0 = np.full_like(truth, np.nan)
                if f0.any():
                    xy0[f0] = correct_centers(E0.subset(j0[f0]), cam, rt)
                C = project_circle_conic(cam.K, rt, tg.dot_xyz[vis], tg.dot_radius[vis])
                crlb = crlb_center(C, (look.paper - look.ink) * 255, look.blur_sigma_px,
                                   look.noise_sigma)
                for draw in range(args.noise_draws):
                    img = effects.sensor(lin, look, rng)
                    E = refined(find_ellipses(img, params), params)
                    j, f = match(E, truth)
                    Em = E.subset(j[f]) if f.any() else None
                    xy = correct_centers(Em, cam, rt) if f.any() else np.zeros((0, 2))
                    approx = truth + rng.normal(0, 1.0, truth.shape)
                    rad = cam.fx * tg.dot_radius[vis] / (rt[5] if rt[5] > 0 else 500.0)
                    xr, _, _, okr = relocalize(img, cam, approx, rad, rt, params)
                    both = f & f0
                    d_noise = xy[both[f]] - xy0[both] if f.any() else np.zeros((0, 2))
                    rows.append(dict(
                        camera=cam_name, tilt_deg=tilt, pose=k, draw=draw, rt_cam_board=rt.tolist(),
                        n_true=int(len(truth)), n_found=int(f.sum()), n_candidates=len(E),
                        n_relocalized=int(okr.sum()), n_found_clean=int(f0.sum()),
                        ellipse=np.linalg.norm(Em.center - truth[f], axis=1).tolist() if f.any() else [],
                        corrected=np.linalg.norm(xy - truth[f], axis=1).tolist(),
                        relocalized=np.linalg.norm(xr[okr] - truth[okr], axis=1).tolist(),
                        systematic=np.linalg.norm(xy0[f0] - truth[f0], axis=1).tolist() if draw == 0 else [],
                        noise=np.linalg.norm(d_noise, axis=1).tolist(),
                        crlb=crlb[both].tolist(),
                        radius_px=np.sqrt(np.prod(ellipse_from_conic(C)[1], axis=1)).tolist()
                        if draw == 0 else []))
                print(f"{cam_name} tilt {tilt} pose {k}: found {rows[-1]['n_found']}/{len(truth)}, "
                      f"corrected RMS {rms(rows[-1]['corrected']):.4f}", flush=True)
    return rows


def run_timing(args, params, tg, look):
    """CPU time (``time.process_time``, OpenCV on one thread) per stage, min / median.

    CPU time rather than wall time because the benchmark machines are shared: the wall time
    of a loaded 2-core machine is 3-8x inflated and varies run to run, the CPU time of this
    process much less so (it still grows under load, through cache sharing and page faults).
    """
    import cv2

    cv2.setNumThreads(1)
    cam = builtin_camera("small")
    rng = np.random.default_rng([args.seed, 99])
    rt = look_at_pose((0.0, 0.0, 480), tg.tags[0].center, np.radians(30), np.radians(20), np.radians(10))
    lin, truths, _ = render_linear(cam, [(tg, rt)], look, rng)
    img = effects.sensor(effects.optics(lin, look), look, rng)
    truth = truths[0].dot_xy
    rad = cam.fx * tg.dot_radius / rt[5]
    stage1 = replace(params, refine=False)
    dual = replace(params, model_fit=False)
    E = find_ellipses(img, params)
    steps = {"find_ellipses": lambda: find_ellipses(img, params),
             "stage1_only": lambda: find_ellipses(img, stage1),
             "find_ellipses_model_fit_false": lambda: find_ellipses(img, dual),
             "correct_centers": lambda: correct_centers(E, cam, rt),
             "relocalize": lambda: relocalize(img, cam, truth, rad, rt, params)}
    times = {k: [] for k in steps}
    for _ in range(args.timing_runs):
        for k, f in steps.items():
            t0 = time.process_time()
            f()
            times[k].append((time.process_time() - t0) * 1e3)
    return ({k: dict(min=float(np.min(v)), median=float(np.median(v))) for k, v in times.items()},
            dict(size=list(cam.size), dots=int(len(truth)), candidates=len(E),
                 rt_cam_board=rt.tolist(), clock="process_time", opencv_threads=1,
                 runs=args.timing_runs))


def rms(e):
    e = np.asarray(e, float)
    return float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")


def stats(e):
    e = np.asarray(e, float)
    if e.size == 0:
        return dict(rms=float("nan"), mean=float("nan"), p95=float("nan"), max=float("nan"), n=0)
    return dict(rms=rms(e), mean=float(e.mean()), p95=float(np.percentile(e, 95)),
                max=float(e.max()), n=int(e.size))


KEYS = ("ellipse", "corrected", "relocalized", "systematic", "noise", "crlb")


def summarise(rows):
    summary = []
    for cam_name in CAMERAS:
        for tilt in TILTS:
            rs = [r for r in rows if r["camera"] == cam_name and r["tilt_deg"] == tilt]
            if not rs:
                continue
            n_true = sum(r["n_true"] for r in rs)
            summary.append(dict(camera=cam_name, tilt_deg=tilt,
                                found=[sum(r["n_found"] for r in rs), n_true],
                                relocalized_ok=[sum(r["n_relocalized"] for r in rs), n_true],
                                candidates_max=max(r["n_candidates"] for r in rs),
                                **{k: stats(np.concatenate([r[k] for r in rs])) for k in KEYS}))
    overall = {k: stats(np.concatenate([r[k] for r in rows])) for k in KEYS}
    overall["found"] = [sum(r["n_found"] for r in rows), sum(r["n_true"] for r in rows)]
    return summary, overall


def write_reports(out_dir, cmd, rows, timing, timing_image, params, setup):
    summary, overall = summarise(rows)
    out = dict(runecal=__version__, command=cmd, setup=setup, params=asdict(params),
               summary=summary, overall=overall, timing_ms=timing, timing_image=timing_image,
               machine=dict(platform=platform.platform(), cpus=os.cpu_count(),
                            load_avg_1min=os.getloadavg()[0]),
               per_view=[{k: v for k, v in r.items() if k not in KEYS + ("radius_px",)} for r in rows])
    write_json(out_dir / "ellipses.json", out)
    L = ["| camera | tilt deg | found | ellipse RMS | corrected RMS | corrected p95 | corrected max "
         "| relocalized RMS | systematic RMS | noise RMS | CRLB RMS |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        L.append(f"| {s['camera']} | {s['tilt_deg']} | {s['found'][0]}/{s['found'][1]} | "
                 f"{s['ellipse']['rms']:.4f} | {s['corrected']['rms']:.4f} | {s['corrected']['p95']:.4f} | "
                 f"{s['corrected']['max']:.4f} | {s['relocalized']['rms']:.4f} | "
                 f"{s['systematic']['rms']:.4f} | {s['noise']['rms']:.4f} | {s['crlb']['rms']:.4f} |")
    o = overall
    L += ["", f"Overall: found {o['found'][0]}/{o['found'][1]}; " + ", ".join(
        f"{k} RMS {o[k]['rms']:.4f} / max {o[k]['max']:.4f} px" for k in KEYS)]
    L += ["", f"CPU time on {timing_image['size'][0]}x{timing_image['size'][1]}, one RUNE-129 tag "
          f"({timing_image['dots']} dots), one OpenCV thread, min / median of "
          f"{timing_image['runs']} runs, ms (load average {os.getloadavg()[0]:.1f}):", "",
          "| step | min | median |", "|---|---|---|"]
    L += [f"| {k} | {v['min']:.2f} | {v['median']:.2f} |" for k, v in timing.items()]
    text = "\n".join(L)
    print(text)
    return summary, overall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one pose per tilt, one noise draw")
    ap.add_argument("--poses", type=int, default=4, help="poses per (camera, tilt)")
    ap.add_argument("--noise-draws", type=int, default=2, help="noise draws per pose")
    ap.add_argument("--timing-runs", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "reports"))
    args = ap.parse_args(argv)
    if args.quick:
        args.poses, args.noise_draws, args.timing_runs = 1, 1, 10
    params = EllipseParams()
    tg = rune_tag("rune129", radius=50.0)
    look = Look(blur_sigma_px=0.6, noise_sigma=2.0)
    t0 = time.perf_counter()
    rows = run_accuracy(args, params, tg, look)
    timing, timing_image = run_timing(args, params, tg, look)
    cmd = "python scripts/bench_ellipses.py" + (" --quick" if args.quick else "") + \
        ("" if args.seed == 1 else f" --seed {args.seed}")
    setup = dict(target="rune_tag('rune129', radius=50.0)", n_dots=len(tg.dot_xyz),
                 camera="builtin small (1024x768, f=1100 px)", cameras=list(CAMERAS), tilts_deg=TILTS,
                 distance_mm=[420, 560], offset_mm=[-60, 60], poses=args.poses,
                 noise_draws=args.noise_draws, seed=args.seed, look=asdict(look),
                 contrast_grey=(look.paper - look.ink) * 255, seconds=time.perf_counter() - t0)
    write_reports(Path(args.out), cmd, rows, timing, timing_image, params, setup)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
