"""Benchmark the renderer: self-error and speed; writes reports/render.{md,json} and example PNGs.

    .venv/bin/python scripts/bench_render.py

Self-error: (1) fronto-parallel pinhole dots vs exact analytic pixel areas (hard edges);
(2) strong distortion, tilted board: centroid change when the sampling step halves;
(3) the PSF: centroid vs projected centre with the default blur for both ``Look.psf`` modes,
and the continuous mode against a brute-force blur-then-integrate reference on small crops;
speed: seconds per 1280x960 image (builtin 'mild', the shipped targets/rune129_a4.json).
Examples use the shipped targets (targets/*.json).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from runecal import __version__  # noqa: E402
from runecal.camera import Camera, R_from_r, builtin_camera  # noqa: E402
from runecal.render import Look, render_scene, render_view  # noqa: E402
from runecal.render import raster  # noqa: E402
from runecal.render.synthetic import dots_target, simple_chessboard  # noqa: E402
from runecal.targets.model import read_target  # noqa: E402
from runecal.testing.references import (brute_force_blurred, centroid, crop_camera, exact_disc_image,  # noqa: E402
                                        fronto_dot)
from runecal.testing.synthetic import circle_image_centres  # noqa: E402

SEED = 2024

EXACT = Look(blur_sigma_px=0.0, noise_sigma=0.0, dtype="float32", paper=0.9, ink=0.1, background_level=0.9)


def cov(img):
    return (0.9 - img.astype(float)) / 0.8


def self_error(rng):
    cam = Camera(K=np.array([[400.0, 0, 79.5], [0, 400.0, 59.5], [0, 0, 1]]), dist=np.zeros(5), size=(160, 120))
    rows = []
    for r in (1.5, 2.5, 5.0, 10.0, 20.0):
        for _ in range(4):
            q = np.array([80.0, 60.0]) + rng.uniform(-0.5, 0.5, 2)
            tgt, rt = fronto_dot(cam, q, r)
            img, tr = render_view(tgt, cam, rt, EXACT, rng)
            c = cov(img)
            ex = exact_disc_image(q[0], q[1], r, c.shape)
            rows.append({"r_px": r, "max_pixel_err": float(np.abs(c - ex).max()),
                         "centroid_vs_exact_px": float(np.linalg.norm(centroid(c) - centroid(ex))),
                         "centroid_vs_projected_px": float(np.linalg.norm(centroid(c) - tr.dot_xy[0])),
                         "exact_sampling_alias_px": float(np.linalg.norm(centroid(ex) - q))})
    return rows


def halving(rng):
    cam = Camera(K=np.array([[225.0, 0, 162.05], [0, 225.4, 117.97], [0, 0, 1]]),
                 dist=np.array([-0.35, 0.15, 0.0008, -0.0004, -0.03]), size=(320, 240))
    cs = [[x, y] for x in (20.0, 45.0, 70.0) for y in (20.0, 45.0)]
    tgt = dots_target(cs, [4.0] * len(cs), sheet=(90.0, 65.0))
    out = {}
    rt = np.array([0.35, -0.45, 0.2, 0, 0, 0])
    R = R_from_r(rt[:3])
    rt[3:] = np.array([70.0, 45.0, 160.0]) - R @ np.array([45.0, 32.0, 0.0])
    imgs = {n: render_view(tgt, cam, rt, EXACT.replace(supersample=n))[0] for n in (2, 4, 8, 16)}
    tr = render_view(tgt, cam, rt, EXACT)[1]
    for a, b in ((2, 4), (4, 8), (8, 16)):
        sh = []
        for q in tr.dot_xy:
            u0, v0 = np.rint(q).astype(int)
            win = np.s_[v0 - 14: v0 + 15, u0 - 14: u0 + 15]
            sh.append(float(np.linalg.norm(centroid(cov(imgs[b])[win]) - centroid(cov(imgs[a])[win]))))
        out[f"{a}->{b}"] = max(sh)
    return out


def psf_centroids(rng):
    """Default blur 0.6 px, fronto-parallel pinhole: centroid of ink vs projected centre."""
    cam = Camera(K=np.array([[400.0, 0, 79.5], [0, 400.0, 59.5], [0, 0, 1]]), dist=np.zeros(5), size=(160, 120))
    base = Look(noise_sigma=0.0, dtype="float32", paper=1.0, ink=0.0, background_level=1.0)
    rows = []
    for r in (1.5, 2.0, 3.0, 5.0, 10.0):
        err = {"grid": [], "continuous": []}
        for _ in range(6):
            q = np.array([80.0, 60.0]) + rng.uniform(-0.5, 0.5, 2)
            tgt, rt = fronto_dot(cam, q, r)
            for mode in err:
                img, tr = render_view(tgt, cam, rt, base.replace(psf=mode))
                err[mode].append(float(np.linalg.norm(centroid(1.0 - img.astype(float)) - tr.dot_xy[0])))
        rows.append({"r_px": r, "max_centroid_err_grid_px": max(err["grid"]),
                     "max_centroid_err_continuous_px": max(err["continuous"])})
    return rows


def psf_brute_force():
    """Continuous PSF vs hard edges at 8x, sampled Gaussian, 8x8 block means (small crops)."""
    cont = Look(psf="continuous", noise_sigma=0.0, dtype="float32", paper=1.0, ink=0.0, background_level=1.0)
    cam = Camera(K=np.array([[400.0, 0, 31.5], [0, 400.0, 23.5], [0, 0, 1]]), dist=np.zeros(5), size=(64, 48))
    out = []

    def pose(rvec, at, c):
        rt = np.concatenate([rvec, [0.0, 0.0, 0.0]])
        rt[3:] = np.asarray(at) - R_from_r(rt[:3]) @ np.array([c[0], c[1], 0.0])
        return rt

    strong = builtin_camera("strong")
    m = strong.unproject(np.array([[1132.2, 823.6]]))[0]
    cases = []
    for r in (1.5, 2.0, 3.0, 5.0):
        tgt, rt = fronto_dot(cam, np.array([31.3, 23.7]), r)
        cases.append((f"fronto dot r={r} px", tgt, cam, rt, None))
    for r_mm, tilt in ((0.65, 0.7), (1.3, 0.7), (1.3, 1.0)):
        c = [50.0, 40.0]
        rt = pose([tilt, 0.3, 0.0], [0.3, -0.2, 130.0], c)
        cases.append((f"dot r~{r_mm * 400 / 130:.0f} px, tilt {np.degrees(np.arccos(R_from_r(rt[:3])[2, 2])):.0f} deg",
                      dots_target([c], [r_mm]), cam, rt, (c, r_mm)))
    cases.append(("builtin:strong corner, tilted, r~3 px", dots_target([[50.0, 40.0]], [1.2]),
                  crop_camera(strong, 1100, 800, (64, 48)), pose([0.3, -0.4, 0.1], [m[0] * 300, m[1] * 300, 300.0], [50, 40]), None))
    cases.append(("chessboard 10 mm, tilted 29 deg", simple_chessboard(inner=(3, 3), square=10.0, margin=5), cam,
                  pose([0.4, 0.3, 0.1], [0, 0, 400.0], [25.0, 25.0]), None))
    for name, tgt, c_, rt, conic in cases:
        ref = brute_force_blurred(tgt, c_, rt, 0.6)
        img = 1.0 - render_view(tgt, c_, rt, cont)[0].astype(float)
        row = {"case": name, "max_pixel_diff": float(np.abs(img - ref).max()),
               "centroid_diff_px": float(np.linalg.norm(centroid(img) - centroid(ref)))}
        if conic is not None:
            ell = circle_image_centres(c_.K, rt, np.array([[conic[0][0], conic[0][1], 0.0]]), np.array([conic[1]]))[0][0]
            row["centroid_vs_conic_centre_px"] = float(np.linalg.norm(centroid(img) - ell))
            row["reference_vs_conic_centre_px"] = float(np.linalg.norm(centroid(ref) - ell))
        out.append(row)
    return out


def halving_continuous():
    cam = Camera(K=np.array([[225.0, 0, 162.05], [0, 225.4, 117.97], [0, 0, 1]]),
                 dist=np.array([-0.35, 0.15, 0.0008, -0.0004, -0.03]), size=(320, 240))
    cs = [[x, y] for x in (20.0, 45.0, 70.0) for y in (20.0, 45.0)]
    tgt = dots_target(cs, [4.0] * len(cs), sheet=(90.0, 65.0))
    rt = np.array([0.35, -0.45, 0.2, 0, 0, 0])
    rt[3:] = np.array([70.0, 45.0, 160.0]) - R_from_r(rt[:3]) @ np.array([45.0, 32.0, 0.0])
    cont = Look(psf="continuous", noise_sigma=0.0, dtype="float32", paper=1.0, ink=0.0, background_level=1.0)
    imgs = {n: 1.0 - render_view(tgt, cam, rt, cont.replace(supersample=n))[0].astype(float) for n in (2, 4, 8)}
    tr = render_view(tgt, cam, rt, EXACT)[1]
    out = {}
    for a, b in ((2, 4), (4, 8)):
        sh = []
        for q in tr.dot_xy:
            u0, v0 = np.rint(q).astype(int)
            win = np.s_[v0 - 16: v0 + 17, u0 - 16: u0 + 17]
            sh.append(float(np.linalg.norm(centroid(imgs[b][win]) - centroid(imgs[a][win]))))
        out[f"{a}->{b}"] = max(sh)
    return out


def speed(board, rt, look, repeats=3):
    cam = builtin_camera("mild")
    raster._RAYS_CACHE.clear()
    t0 = time.perf_counter()
    render_view(board, cam, rt, look, np.random.default_rng(0))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    raster._RAYS_CACHE.clear()
    raster.pixel_rays(cam)
    rays = time.perf_counter() - t0
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        render_view(board, cam, rt, look, np.random.default_rng(i))
        times.append(time.perf_counter() - t0)
    return {"first_call_s": first, "ray_grid_s": rays, "per_image_s": times}


def main():
    rng = np.random.default_rng(SEED)
    rep = {"runecal": __version__, "seed": SEED, "command": "scripts/bench_render.py", "look_exact": EXACT.to_dict()}
    rep["self_error"] = se = self_error(rng)
    rep["halving_max_centroid_shift_px"] = hv = halving(rng)
    rep["psf_centroids"] = pc = psf_centroids(rng)
    rep["psf_brute_force"] = bf = psf_brute_force()
    rep["psf_halving_max_centroid_shift_px"] = hvc = halving_continuous()
    # speed
    board = read_target(ROOT / "targets" / "rune129_a4.json")
    rt = np.array([0.3, -0.2, 0.1, -148.0, -105.0, 450.0])
    cam = builtin_camera("mild")
    load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
    sp = {"grid": speed(board, rt, Look()), "continuous": speed(board, rt, Look(psf="continuous"), repeats=1)}
    rep["speed"] = {"image": [1280, 960], "camera": "builtin:mild", "target": "targets/rune129_a4.json",
                    "dots": int(len(board.dot_xyz)), "load_average_1min": load, **sp}
    times = sp["grid"]["per_image_s"]
    first = sp["grid"]["first_call_s"]
    # examples
    outdir = ROOT / "reports" / "render"
    outdir.mkdir(parents=True, exist_ok=True)
    looks = {
        "default": Look(), "blur_defocus": Look(blur_sigma_px=1.2, defocus_px=1.5),
        "noise_shot": Look(noise_sigma=6.0, shot_noise=2.0), "gradient_vignetting": Look(gradient=0.15, vignetting=0.4),
        "gamma_jpeg": Look(gamma=2.2, jpeg_quality=40), "occluded_30pct": Look(occlude_fraction=0.3),
        "texture_background": Look(background="texture"), "photo_background": Look(background="photo"),
    }
    strong = builtin_camera("strong")
    cb = read_target(ROOT / "targets" / "chessboard_9x6_25mm.json")
    tag = read_target(ROOT / "targets" / "rune129_tag.json")
    files = {}
    for name, lk in looks.items():
        img, _ = render_view(board, strong if name == "default" else cam, rt, lk, np.random.default_rng(SEED))
        small = cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(outdir / f"{name}.png"), small)
        files[name] = f"render/{name}.png"
    img, _ = render_scene(cam, [(board, np.array([0.2, 0.5, 0.0, -330, -105, 800.0])),
                                (cb, np.array([-0.3, -0.2, 0.1, 20, -105, 700.0])),
                                (tag, np.array([0.1, -0.4, 0.0, -60, 60, 500.0]))], Look(background="texture"),
                          np.random.default_rng(SEED))
    cv2.imwrite(str(outdir / "scene_two_targets.png"), cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA))
    files["scene_two_targets"] = "render/scene_two_targets.png"
    img, tr = render_view(board, cam, np.array([0.1, 0.3, 0.0, -420, -105, 450.0]), Look(), np.random.default_rng(SEED))
    cv2.imwrite(str(outdir / "partly_out_of_frame.png"), cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA))
    files["partly_out_of_frame"] = "render/partly_out_of_frame.png"
    img, _ = render_view(cb, strong, np.array([0.25, -0.35, 0.05, -150, -105, 420.0]), Look(psf="continuous"),
                         np.random.default_rng(SEED))
    cv2.imwrite(str(outdir / "chessboard_continuous_psf.png"), cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA))
    files["chessboard_continuous_psf"] = "render/chessboard_continuous_psf.png"
    rep["examples"] = files
    (ROOT / "reports" / "render.json").write_text(json.dumps(rep, indent=1) + "\n")
    # markdown
    by_r = {}
    for row in se:
        by_r.setdefault(row["r_px"], []).append(row)
    lines = ["# Renderer self-error and speed", "",
             f"runecal {__version__}; seed {SEED}; regenerate with `.venv/bin/python scripts/bench_render.py`.", "",
             "## Self-error (fronto-parallel pinhole, supersample 4, no blur/noise, float output)", "",
             "| dot radius px | max pixel error vs exact area | centroid vs exact-area centroid px | centroid vs projected centre px | exact area sampling's own alias px |",
             "|---|---|---|---|---|"]
    for r, rows in by_r.items():
        lines.append(f"| {r} | {max(x['max_pixel_err'] for x in rows):.1e} | {max(x['centroid_vs_exact_px'] for x in rows):.1e} | "
                     f"{max(x['centroid_vs_projected_px'] for x in rows):.4f} | {max(x['exact_sampling_alias_px'] for x in rows):.4f} |")
    lines += ["", "The hard-edge path matches exact (analytic) pixel areas to ~1e-4 px in centroid. A sharp dot's *exact* area-sampled",
              "centroid is itself off the projected centre by pixel aliasing (last column): small unblurred dots (r < ~6 px)",
              "cannot meet 0.002 px by any renderer; a PSF applied on the pixel grid (`psf='grid'`) keeps that alias.", "",
              "## PSF before pixel integration (`Look.psf='continuous'`, blur 0.6 px, fronto-parallel, 6 random phases)", "",
              "| dot radius px | centroid vs projected centre, grid PSF px | continuous PSF px |", "|---|---|---|"]
    lines += [f"| {x['r_px']} | {x['max_centroid_err_grid_px']:.4f} | {x['max_centroid_err_continuous_px']:.1e} |" for x in pc]
    lines += ["", "Against brute force (hard edges at 8x, sampled Gaussian, 8x8 block means; 64x48 crops, ink 0 / paper 1):", "",
              "| case | max pixel diff (of contrast) | centroid diff px | centroid vs conic centre px (reference's) |", "|---|---|---|---|"]
    lines += [f"| {x['case']} | {x['max_pixel_diff']:.1e} | {x['centroid_diff_px']:.1e} | "
              + (f"{x['centroid_vs_conic_centre_px']:.1e} ({x['reference_vs_conic_centre_px']:.1e})" if 'centroid_vs_conic_centre_px' in x else "-")
              + " |" for x in bf]
    lines += ["", "Continuous PSF under strong distortion (opencv5 k1=-0.35, tilted, dots toward a corner):", "",
              "| supersample | max centroid change px |", "|---|---|"]
    lines += [f"| {k} | {v:.1e} |" for k, v in hvc.items()]
    lines += ["",
              "## Convergence under strong distortion (opencv5 k1=-0.35, tilted board, dots toward a corner)", "",
              "| supersample | max centroid change px |", "|---|---|"]
    lines += [f"| {k} | {v:.1e} |" for k, v in hv.items()]
    lines += ["", "## Speed", "", f"1280x960, builtin:mild, targets/rune129_a4.json ({len(board.dot_xyz)} dots), 1-min load average {load} on 2 cores:", "",
              "| Look | first image with a new camera s | of which ray grid s | per image s |", "|---|---|---|---|"]
    lines += [f"| psf={k} | {v['first_call_s']:.2f} | {v['ray_grid_s']:.2f} | {np.median(v['per_image_s']):.2f} |" for k, v in sp.items()]
    lines += ["",
              "## Examples (downscaled to 640x480)", ""]
    lines += [f"### {k}\n\n![{k}]({v})\n" for k, v in files.items()]
    (ROOT / "reports" / "render.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:60]))


if __name__ == "__main__":
    main()
