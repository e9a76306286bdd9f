"""Benchmark the renderer: self-error and speed; writes reports/render.{md,json} and example PNGs.

    .venv/bin/python scripts/bench_render.py

Self-error: (1) fronto-parallel pinhole dots vs exact analytic pixel areas; (2) strong
distortion, tilted board: centroid change when the sampling step halves (supersample 4 -> 8);
speed: seconds per 1280x960 image (builtin 'mild', a 4-tag RUNE-129 board, default Look).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "render"))

from runecal import __version__  # noqa: E402
from runecal.camera import Camera, R_from_r, builtin_camera  # noqa: E402
from runecal.render import Look, render_scene, render_view  # noqa: E402
from runecal.render.synthetic import dots_target, random_rune_target, simple_chessboard  # noqa: E402
from helpers import centroid, exact_disc_image, fronto_dot  # noqa: E402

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


def main():
    rng = np.random.default_rng(SEED)
    rep = {"runecal": __version__, "seed": SEED, "command": "scripts/bench_render.py", "look_exact": EXACT.to_dict()}
    rep["self_error"] = se = self_error(rng)
    rep["halving_max_centroid_shift_px"] = hv = halving(rng)
    # speed
    cam = builtin_camera("mild")
    board = random_rune_target(np.random.default_rng(1), centers=((60, 80), (150, 80), (60, 200), (150, 200)), radius=40)
    rt = np.array([0.3, -0.2, 0.1, -105, -148, 450.0])
    t0 = time.perf_counter()
    render_view(board, cam, rt, Look(), np.random.default_rng(0))
    first = time.perf_counter() - t0
    times = []
    for i in range(3):
        t0 = time.perf_counter()
        render_view(board, cam, rt, Look(), np.random.default_rng(i))
        times.append(time.perf_counter() - t0)
    rep["speed"] = {"image": [1280, 960], "camera": "builtin:mild", "dots": int(len(board.dot_xyz)),
                    "first_call_s (incl. per-camera ray grid)": first, "per_image_s": times}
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
    files = {}
    for name, lk in looks.items():
        img, _ = render_view(board, strong if name == "default" else cam, rt, lk, np.random.default_rng(SEED))
        small = cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(outdir / f"{name}.png"), small)
        files[name] = f"render/{name}.png"
    cb = simple_chessboard()
    img, _ = render_scene(cam, [(board, np.array([0.2, 0.5, 0.0, -250, -148, 700.0])),
                                (cb, np.array([-0.3, -0.2, 0.1, 60, -60, 600.0]))], Look(background="texture"),
                          np.random.default_rng(SEED))
    cv2.imwrite(str(outdir / "scene_two_targets.png"), cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA))
    files["scene_two_targets"] = "render/scene_two_targets.png"
    img, tr = render_view(board, cam, np.array([0.1, 0.3, 0.0, -400, -148, 450.0]), Look(), np.random.default_rng(SEED))
    cv2.imwrite(str(outdir / "partly_out_of_frame.png"), cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA))
    files["partly_out_of_frame"] = "render/partly_out_of_frame.png"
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
    lines += ["", "The renderer matches exact (analytic) pixel areas to ~1e-4 px in centroid. A sharp dot's *exact* area-sampled",
              "centroid is itself off the projected centre by pixel aliasing (last column): small unblurred dots (r < ~6 px)",
              "cannot meet 0.002 px by any renderer. The PSF is applied on the pixel grid, so it does not remove that alias.", "",
              "## Convergence under strong distortion (opencv5 k1=-0.35, tilted board, dots toward a corner)", "",
              "| supersample | max centroid change px |", "|---|---|"]
    lines += [f"| {k} | {v:.1e} |" for k, v in hv.items()]
    lines += ["", "## Speed", "", f"1280x960, builtin:mild, {len(board.dot_xyz)} dots, default Look: "
              f"{np.median(times):.2f} s per image (first image with a new camera: {first:.2f} s, including the exact ray grid).", "",
              "## Examples (downscaled to 640x480)", ""]
    lines += [f"### {k}\n\n![{k}]({v})\n" for k, v in files.items()]
    (ROOT / "reports" / "render.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:30]))


if __name__ == "__main__":
    main()
