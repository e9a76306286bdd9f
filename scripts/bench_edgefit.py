"""Edge-model benchmark: numpy reference vs the compiled kernel of ``fit_edge_model``.

    .venv/bin/python scripts/bench_edgefit.py [--n 10] [--seed 1] [--repeat 7] [--quick]
        -> reports/edgefit.md + reports/edgefit.json

Renders ``--n`` 1024x768 images (built-in ``small`` camera) of one RUNE-129 tag (radius 50 mm)
at distance U(380, 520) mm and tilt U(0, 60) deg (the poses of scripts/bench_detect.py's timing
row), records the samples that ``find_ellipses`` passes to ``fit_edge_model``, and times
``_fit_edge_model_numpy`` and the native kernel (``runecal._native.edgefit``) on them in CPU
time (``time.process_time``, one OpenCV / BLAS thread). Each fit is run ``--repeat`` times,
interleaved, and the per-image minimum is kept (the machine may be shared: the minimum is the
cost, the rest is other processes); the table gives the median over images of those minima,
plus the median of all single runs. The native kernel is timed right after the numpy run
(caches as the numpy code left them, as in the detector) and once more at once (warm caches).
Also reported: the largest differences between the two
(centre px, relative contrast / sigma / residual, n_used) and stage 1-2 (``find_ellipses``) per
image with the native kernel on and off.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from runecal import __version__  # noqa: E402
import runecal.detect.ellipses as E  # noqa: E402
import runecal.detect.s04_edgemodel as S4  # noqa: E402
from runecal.camera import builtin_camera  # noqa: E402
from runecal._native import edgefit  # noqa: E402
from runecal._native.loader import EDGEFIT  # noqa: E402
from runecal.detect.conics import ellipse_from_conic  # noqa: E402
from runecal.detect.dots import EllipseParams  # noqa: E402
from runecal.fileio import write_json, write_text  # noqa: E402
from runecal.render import Look, look_at_pose, render_view  # noqa: E402
from runecal.targets.layout import rune_tag  # noqa: E402


CAM = builtin_camera("small")


def kernel_fit(*a, **k):
    """The compiled kernel on fit_edge_model's arguments (None where it declines)."""
    return edgefit.fit_edge_model(*a, robust_from=S4.ROBUST_FROM, freeze_from=S4.FREEZE_FROM, **k)


def record_samples(img):
    """find_ellipses(img) with fit_edge_model recorded: [(args, kwargs)]."""
    calls = []
    ref = S4.fit_edge_model

    def rec(*a, **k):
        calls.append((a, k))
        return ref(*a, **k)

    S4.fit_edge_model = rec
    try:
        E.find_ellipses(img)
    finally:
        S4.fit_edge_model = ref
    return calls


def cpu_ms(f, *a, **k):
    t = time.process_time()
    out = f(*a, **k)
    return (time.process_time() - t) * 1e3, out


def differences(ref, out):
    """Largest differences of the native result ``out`` from the numpy ``ref``."""
    bad_r = ~np.all(np.isfinite(ref[0]), axis=(1, 2))
    bad_o = ~np.all(np.isfinite(out[0]), axis=(1, 2))
    cr = ellipse_from_conic(ref[0][~bad_r])[0]
    co = ellipse_from_conic(out[0][~bad_r])[0]
    fin = np.isfinite(cr) & np.isfinite(co)
    d = dict(center_px=float(np.max(np.abs(cr[fin] - co[fin]), initial=0.0)),
             nan_mismatch=int(np.sum(bad_r != bad_o)))
    for name, i in (("contrast_rel", 1), ("sigma_rel", 2), ("residual_rel", 3)):
        r, o = ref[i], out[i]
        d["nan_mismatch"] += int(np.sum(np.isnan(r) != np.isnan(o)))
        m = np.isfinite(r) & np.isfinite(o) & (r != 0)
        d[name] = float(np.max(np.abs(o[m] - r[m]) / np.abs(r[m]), initial=0.0))
    d["n_used"] = int(np.max(np.abs(ref[4] - out[4]), initial=0))
    return d


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10, help="rendered images")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=7, help="timed runs per image and method")
    ap.add_argument("--quick", action="store_true", help="3 images, 3 runs (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "reports"))
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.repeat = 3, 3
    cv2.setNumThreads(1)
    os.environ.pop("RUNECAL_NATIVE", None)
    if not EDGEFIT.available():
        print(f"native kernel not available: {EDGEFIT.load_error()}", file=sys.stderr)
        return 1
    rng = np.random.default_rng(args.seed)
    tg = rune_tag("rune129", radius=50)
    look = Look()
    rows = []
    for k in range(args.n):
        dist, tilt = rng.uniform(380, 520), rng.uniform(0, 60)
        rt = look_at_pose((0.0, 0.0, dist), tg.tags[0].center, np.radians(tilt), np.radians(rng.uniform(0, 180)),
                          np.radians(rng.uniform(0, 360)))
        img, _ = render_view(tg, CAM, rt, look, rng)
        calls = record_samples(img)
        tn, tc, tw, te_on, te_off = [], [], [], [], []
        for rep in range(args.repeat):
            t_np = t_c = t_w = 0.0
            for a, kw in calls:
                dt, ref = cpu_ms(S4._fit_edge_model_numpy, *a, **kw)
                t_np += dt
                # caches as the numpy code left them, then warm
                dt, out = cpu_ms(kernel_fit, *a, **kw)
                t_c += dt
                t_w += cpu_ms(kernel_fit, *a, **kw)[0]
            tn.append(t_np)
            tc.append(t_c)
            tw.append(t_w)
            te_on.append(cpu_ms(E.find_ellipses, img)[0])
            os.environ["RUNECAL_NATIVE"] = "0"
            te_off.append(cpu_ms(E.find_ellipses, img)[0])
            del os.environ["RUNECAL_NATIVE"]
        diff = [differences(S4._fit_edge_model_numpy(*a, **kw),
                            kernel_fit(*a, **kw)) for a, kw in calls]
        rows.append(dict(
            distance_mm=dist, tilt_deg=tilt, calls=len(calls),
            dots=int(sum(a[3] for a, _ in calls)), samples=int(sum(len(a[0]) for a, _ in calls)),
            numpy_ms=dict(min=min(tn), runs=tn), native_ms=dict(min=min(tc), runs=tc),
            native_warm_ms=dict(min=min(tw), runs=tw),
            find_ellipses_native_ms=dict(min=min(te_on), runs=te_on),
            find_ellipses_numpy_ms=dict(min=min(te_off), runs=te_off),
            diff={key: max(d[key] for d in diff) for key in diff[0]}))
        r = rows[-1]
        print(f"image {k}: {r['dots']} dots, {r['samples']} samples; numpy "
              f"{r['numpy_ms']['min']:.2f} ms, native {r['native_ms']['min']:.3f} ms; max centre "
              f"diff {r['diff']['center_px']:.1e} px")

    def med(key, which="min"):
        if which == "min":
            return float(np.median([r[key]["min"] for r in rows]))
        return float(np.median(np.concatenate([r[key]["runs"] for r in rows])))

    summary = dict(
        numpy_ms=med("numpy_ms"), native_ms=med("native_ms"), native_warm_ms=med("native_warm_ms"),
        numpy_ms_all_runs=med("numpy_ms", "all"), native_ms_all_runs=med("native_ms", "all"),
        native_warm_ms_all_runs=med("native_warm_ms", "all"),
        find_ellipses_numpy_ms=med("find_ellipses_numpy_ms"),
        find_ellipses_native_ms=med("find_ellipses_native_ms"),
        max_diff={key: max(r["diff"][key] for r in rows) for key in rows[0]["diff"]},
        dots_median=float(np.median([r["dots"] for r in rows])),
        samples_median=float(np.median([r["samples"] for r in rows])))
    summary["speedup"] = summary["numpy_ms"] / summary["native_ms"]
    cmd = "python scripts/bench_edgefit.py" + (" --quick" if args.quick else "") + \
        ("" if args.seed == 1 else f" --seed {args.seed}") + \
        ("" if args.n == 10 or args.quick else f" --n {args.n}") + \
        ("" if args.repeat == 7 or args.quick else f" --repeat {args.repeat}")
    P = EllipseParams()
    out = dict(runecal=__version__, command=cmd,
               setup=dict(camera="small", size=list(CAM.size),
                          target="rune_tag('rune129', radius=50)",
                          look="Look() defaults", distance_mm=[380, 520], tilt_deg=[0, 60],
                          images=args.n, seed=args.seed, repeat=args.repeat,
                          model_iterations=P.model_iterations, model_tol_px=P.model_tol_px,
                          band_px=P.band_px),
               native=dict(isa=edgefit.isa(), library=str(EDGEFIT.library_path())),
               timing="CPU time (time.process_time), cv2.setNumThreads(1), BLAS threads 1; "
                      "per image the minimum over the repeats, then the median over images",
               summary=summary,
               machine=dict(platform=platform.platform(), python=platform.python_version(),
                            numpy=np.__version__, cpus=os.cpu_count(),
                            load_avg_1min=os.getloadavg()[0]),
               per_image=rows)
    out_dir = Path(args.out)
    write_json(out_dir / "edgefit.json", out)
    s = summary
    md = s["max_diff"]
    L = ["# Edge model: numpy vs compiled kernel", "",
         f"`{cmd}` (runecal {__version__}). {args.n} rendered 1024x768 images of one RUNE-129 tag "
         f"(camera `small`, distance U(380, 520) mm, tilt U(0, 60) deg, `Look()` defaults); the "
         f"samples are those `find_ellipses` passes to `fit_edge_model` (median "
         f"{s['dots_median']:.0f} dots, {s['samples_median']:.0f} samples per image; "
         f"model_iterations {P.model_iterations}, model_tol_px {P.model_tol_px}).", "",
         f"CPU time per image, one thread; per image the minimum of {args.repeat} interleaved "
         "runs, "
         f"median over images (median of all runs in brackets; load average "
         f"{os.getloadavg()[0]:.1f}, {os.cpu_count()} CPUs). Native copy: `{edgefit.isa()}`.", "",
         "| | numpy | native | speed-up |", "|---|---|---|---|",
         f"| fit_edge_model, ms | {s['numpy_ms']:.2f} ({s['numpy_ms_all_runs']:.2f}) | "
         f"{s['native_ms']:.3f} ({s['native_ms_all_runs']:.3f}) | {s['speedup']:.1f}x |",
         f"| fit_edge_model again at once (warm caches), ms | | {s['native_warm_ms']:.3f} "
         f"({s['native_warm_ms_all_runs']:.3f}) | |",
         f"| find_ellipses (stages 1-2), ms | {s['find_ellipses_numpy_ms']:.2f} | "
         f"{s['find_ellipses_native_ms']:.2f} | |", "",
         "Largest difference native - numpy over all dots: centre "
         f"{md['center_px']:.1e} px; relative contrast {md['contrast_rel']:.1e}, sigma "
         f"{md['sigma_rel']:.1e}, residual {md['residual_rel']:.1e}; n_used {md['n_used']}; "
         f"NaN mismatches {md['nan_mismatch']}.", "",
         "The two implement the same algorithm in the same order of operations; they differ by "
         "rounding only (sequential vs pairwise / BLAS sums, LU implementation, exp and ndtr "
         "within 1-2 ulp). `RUNECAL_NATIVE=0` selects the numpy path."]
    text = "\n".join(L) + "\n"
    write_text(out_dir / "edgefit.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
