"""Tone response, colour mosaic and dot gain: what they cost the detector's dot centres.

    .venv/bin/python scripts/bench_response.py [--quick] [--seed 1] [--views 10]
        -> reports/response.md + reports/response.json

Each view of a RUNE-129 tag (R = 50 mm, 350-480 mm away, tilted 0-50 deg; the built-in
``small`` camera, 1024x768, f = 1100 px, known to the detector) is rendered once by
``runecal.render`` in linear light without quantisation (``Look(dtype='float32')``, the
continuous PSF: the optics blur the scene before the pixels integrate it, as in a camera).
This script then makes the camera's file from it, as a camera's processing does:

* read noise (1.5 grey levels) in linear light;
* optionally an RGGB Bayer mosaic of the (grey) scene, demosaiced by OpenCV
  (``COLOR_BayerRG2BGR``: bilinear, or ``_EA``: edge-aware) in linear light, 16 bits;
* a tone curve: linear, sRGB (IEC 61966-2-1), a power law 2.2, or an S-curve (sRGB followed by
  the contrast curve ``e^a / (e^a + (1 - e)^a)``, a = 1.5, the look of phone JPEGs);
* quantisation to 8 bits, optionally JPEG (OpenCV, quality 90).

Each image is detected with every ``--response`` setting (``linear``, ``srgb``, ``gamma:2.2``,
``auto``); a detection counts only with the right id. The dot-centre error is ``board.xy``
(the bias-corrected projected centres) against the rendered truth (the projected centre of
each dot), RMS over all dots of all views. The grey conversion is BT.601 (``channel gray``);
the scene is grey, so the mosaic's channels share one geometry.

Dot gain: the same views rendered (linear, uint8, the renderer's default look) with every
printed dot's radius grown by the gain (ink spread), detected with the *nominal* target: the
mean signed error along u and v and the RMS say whether a wrong radius biases the centres.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

import cv2  # noqa: E402

from runecal import __version__  # noqa: E402
from runecal.camera import builtin_camera  # noqa: E402
import runecal.detect.pipeline as _pipeline  # noqa: E402
from runecal.detect import DetectParams, detect_image  # noqa: E402
from runecal.detect.response import encode  # noqa: E402
from runecal.fileio import write_text  # noqa: E402
from runecal.render import Look, look_at_pose, render_view  # noqa: E402
from runecal.targets.layout import rune_tag  # noqa: E402

CAM = builtin_camera("small")
RESPONSES = ("linear", "srgb", "gamma:2.2", "auto")
#: name -> (tone curve, Bayer demosaic code or None, JPEG quality or None)
ENCODINGS = {
    "linear": ("linear", None, None),
    "srgb": ("srgb", None, None),
    "gamma 2.2": ("gamma:2.2", None, None),
    "S-curve": ("scurve", None, None),
    "linear + Bayer (bilinear)": ("linear", cv2.COLOR_BayerRG2BGR, None),
    "sRGB + Bayer (bilinear)": ("srgb", cv2.COLOR_BayerRG2BGR, None),
    "sRGB + Bayer (edge-aware)": ("srgb", cv2.COLOR_BayerRG2BGR_EA, None),
    "sRGB + Bayer + JPEG 90": ("srgb", cv2.COLOR_BayerRG2BGR, 90),
}
NOISE = 1.5  # read noise, grey levels of 255, linear light


def scurve(e: np.ndarray, a: float = 1.5) -> np.ndarray:
    e = np.clip(e, 1e-6, 1 - 1e-6)
    return e ** a / (e ** a + (1 - e) ** a)


def camera_file(lin: np.ndarray, enc: str, rng: np.random.Generator) -> np.ndarray:
    """The 8-bit file a camera writes from linear light ``lin`` (H, W) in [0, 1]."""
    curve, bayer, q = ENCODINGS[enc]
    x = lin + rng.normal(0.0, NOISE / 255.0, lin.shape)
    if bayer is not None:
        raw = np.clip(np.rint(x * 65535), 0, 65535).astype(np.uint16)  # the mosaic: one sample per pixel
        x = cv2.cvtColor(raw, bayer).astype(np.float64) / 65535.0  # (H, W, 3) BGR, linear
    e = scurve(encode(x, "srgb")) if curve == "scurve" else encode(x, curve)
    img = np.clip(np.rint(255 * e), 0, 255).astype(np.uint8)
    if q is not None:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(q)])
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return img


def views(tg, n, blur, rng):
    out = []
    for _ in range(n):
        rt = look_at_pose((0.0, 0.0, rng.uniform(350, 480)), tg.tags[0].center, np.radians(rng.uniform(0, 50)),
                          np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
        img, truth = render_view(tg, CAM, rt, Look(dtype="float32", blur_sigma_px=blur, noise_sigma=0.0,
                                                   psf="continuous"), rng)
        out.append((img, truth))
    return out


def score(det, tg, truth):
    ok = any(d.id == tg.tags[0].id for d in det.tags)
    wrong = sum(d.id != tg.tags[0].id for d in det.tags)
    if not ok or det.board is None:
        return ok, wrong, np.zeros((0, 2))
    b = det.board
    return ok, wrong, b.xy - truth.dot_xy[b.point_index]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--views", type=int, default=10)
    ap.add_argument("--out", default=str(ROOT / "reports" / "response"))
    a = ap.parse_args(argv)
    n = 3 if a.quick else a.views
    _pipeline._clock = time.process_time
    t0 = time.perf_counter()
    tg = rune_tag("rune129", radius=50.0)
    blurs = (0.5, 1.0)
    rows = []
    for bi, blur in enumerate(blurs):
        rng = np.random.default_rng([a.seed, bi])
        vs = views(tg, n, blur, rng)
        for enc in ENCODINGS:
            files = [camera_file(img, enc, np.random.default_rng([a.seed, bi, k, len(enc)])) for k, (img, _) in
                     enumerate(vs)]
            for resp in RESPONSES:
                p = DetectParams(response=resp)
                found, wrong, errs, ms, chosen, blur_est = 0, 0, [], [], [], []
                for f, (_, truth) in zip(files, vs):
                    det = detect_image(f, tg, camera=CAM, params=p)
                    ok, w, e = score(det, tg, truth)
                    found += ok
                    wrong += w
                    errs.append(e)
                    ms.append(det.timings_ms.get("ellipses", np.nan))
                    chosen.append(det.response)
                    blur_est.append(det.blur_px)
                e = np.concatenate(errs)
                rms = float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))) if len(e) else float("nan")
                vals, cnt = np.unique(chosen, return_counts=True)
                rows.append({"blur_px": blur, "encoding": enc, "response": resp, "views": n, "found": found,
                             "wrong_ids": wrong, "dots": int(len(e)), "rms_px": rms,
                             "ellipses_ms": float(np.nanmedian(ms)),
                             "blur_estimate_px": float(np.nanmedian(blur_est)) if np.isfinite(blur_est).any()
                             else None,
                             "chosen": {str(v): int(c) for v, c in zip(vals, cnt)}})
                print(f"blur {blur} {enc:28s} {resp:10s} found {found}/{n} rms {rms:.4f} "
                      f"{dict(zip(vals, cnt))}", flush=True)
    # dot gain
    gains = (-0.15, -0.05, 0.0, 0.05, 0.15)
    rng = np.random.default_rng([a.seed, 99])
    poses = [look_at_pose((0.0, 0.0, rng.uniform(350, 480)), tg.tags[0].center, np.radians(rng.uniform(0, 50)),
                          np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360))) for _ in range(n)]
    gain_rows = []
    for gi, g in enumerate(gains):
        printed = replace(tg, dot_radius=tg.dot_radius + g)
        errs, found = [], 0
        for k, rt in enumerate(poses):
            img, truth = render_view(printed, CAM, rt, Look(), np.random.default_rng([a.seed, 99, k]))
            det = detect_image(img, tg, camera=CAM, params=DetectParams(response="linear"))
            ok, _, e = score(det, tg, truth)
            found += ok
            errs.append(e)
        e = np.concatenate(errs)
        gain_rows.append({"gain_mm": g, "found": found, "views": n, "dots": int(len(e)),
                          "mean_u_px": float(e[:, 0].mean()), "mean_v_px": float(e[:, 1].mean()),
                          "rms_px": float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))})
        print(f"gain {g:+.2f} mm found {found}/{n} rms {gain_rows[-1]['rms_px']:.4f} "
              f"mean ({gain_rows[-1]['mean_u_px']:+.4f}, {gain_rows[-1]['mean_v_px']:+.4f})", flush=True)
    elapsed = time.perf_counter() - t0
    cmd = ".venv/bin/python scripts/bench_response.py" + (" --quick" if a.quick else "") + \
        (f" --seed {a.seed}" if a.seed != 1 else "") + (f" --views {a.views}" if a.views != 10 else "")
    L = ["# Tone response, Bayer mosaic and dot gain: dot-centre accuracy", "",
         f"Regenerate: `{cmd}` ({elapsed:.0f} s on 2 shared cores). runecal {__version__}, "
         f"OpenCV {cv2.__version__}, numpy {np.__version__}, Python {platform.python_version()}; seed {a.seed} "
         f"(`numpy.random.default_rng([seed, ...])`). How the images are made: the docstring of "
         "`scripts/bench_response.py`.", "",
         f"RUNE-129 (R = 50 mm), {n} views per blur, read noise {NOISE} grey levels, camera known. RMS: "
         "dot-centre error of `board.xy` against the rendered projected centres, per point, over all dots of "
         "the views where the tag was found with its id. `auto` column `chosen`: the response it applied.", ""]
    for blur in blurs:
        L += [f"## Edge sigma {blur} px (continuous PSF)", "",
              "| image | " + " | ".join(f"`{r}` RMS px (found)" for r in RESPONSES) + " | auto chose | stage 1-2 ms (auto) |",
              "|---|" + "---|" * (len(RESPONSES) + 2)]
        for enc in ENCODINGS:
            rs = [r for r in rows if r["blur_px"] == blur and r["encoding"] == enc]
            cells = [f"{r['rms_px']:.4f} ({r['found']}/{r['views']})" for r in rs]
            au = rs[-1]
            ch = ", ".join(f"{k} x{v}" for k, v in au["chosen"].items())
            L.append(f"| {enc} | " + " | ".join(cells) + f" | {ch} | {au['ellipses_ms']:.1f} |")
        L.append("")
    L += ["## Dot gain (ink spread), linear images, nominal target", "",
          "| gain mm | found | dots | mean error u px | mean error v px | RMS px |", "|---|---|---|---|---|---|"]
    for r in gain_rows:
        L.append(f"| {r['gain_mm']:+.2f} | {r['found']}/{r['views']} | {r['dots']} | {r['mean_u_px']:+.4f} | "
                 f"{r['mean_v_px']:+.4f} | {r['rms_px']:.4f} |")
    L.append("")
    write_text(a.out + ".md", "\n".join(L) + "\n")
    write_text(a.out + ".json", json.dumps({"runecal": __version__, "seed": a.seed, "views": n, "noise": NOISE,
                                            "command": cmd, "rows": rows, "dot_gain": gain_rows},
                                           indent=1) + "\n")
    print(f"-> {a.out}.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
