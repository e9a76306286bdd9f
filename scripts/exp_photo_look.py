"""Ground the renderer's ``photo`` look in real photographs; writes reports/photo_look.{md,json}.

    .venv/bin/python scripts/exp_photo_look.py [--quick]

Measures, with one set of estimators, real photographs of printed targets and renders of
comparable scenes with ``Look.preset('photo')``, side by side:

- white-noise sigma (grey levels): the detector's Immerkaer estimator
  (``runecal.detect.s01_image.estimate_noise_sigma``, whole image) and the median Immerkaer
  response of the flattest 30 % of 16x16 blocks (``flat``: less inflated by edges);
- edge profile width: the 10-90 % rise (px, along the gradient) of strong, isolated black/white
  edges (Canny edges with flat plateaus 4.5-6 px either side, contrast > 60 levels, monotone),
  median and quartiles; for a Gaussian PSF of sigma ``s`` it is ``2.563 sqrt(s^2 + 1/12)``;
- paper and ink levels (grey levels of 255): medians of those edges' bright and dark plateaus;
- JPEG quality: from the luminance quantisation table in the JPEG header (parsed here: DQT
  segment, zig-zag order), matched to the IJG scaling of the standard table (exact match =
  residual 0);
- 8x8 blocking: mean |jump| across block boundaries / mean |jump| inside blocks, on smooth
  parts (|jump| < 8 levels), averaged over both directions; 1.0 = no blocking.

Real data: ``../shared/data/opencv-stereo-chessboard/*.jpg`` (26 640x480 grey JPEGs of a
printed 9x6 chessboard) and ``../shared/data/cctag-real-photos/*.png`` (two 1920x1440
photos of printed CCTag rings). Renders: the shipped chessboard (9x6, 25 mm) through a
640x480 camera like OpenCV's sample one (fx 536), and the shipped RUNE-129 A4 board through a
1920x1440 camera and the builtin 'mild' 1280x960 camera. Sweeps around the preset (one field at
a time, on the 1920x1440 RUNE scene, one linear render re-used) show how each measurement
depends on blur, JPEG quality and full well. The preset's blur is per pixel of a 1280 px wide
image; renders at other widths use it scaled by width / 1280 (the same optics at another
pixel pitch). Also: speed of a 1280x960 ``photo`` view
against a default one (best of 2).
"""

from __future__ import annotations

import argparse
import glob
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from runecal import __version__  # noqa: E402
from runecal.camera import Camera, builtin_camera  # noqa: E402
from runecal.detect.s01_image import estimate_noise_sigma  # noqa: E402
from runecal.fileio import write_json, write_text  # noqa: E402
from runecal.render import Look, effects, render_view, sample_poses  # noqa: E402
from runecal.render.look import LOOKS  # noqa: E402
from runecal.render.scene import render_linear  # noqa: E402
from runecal.targets.model import read_target  # noqa: E402
from runecal.testing import data_dir  # noqa: E402

SEED = 18
DATA = data_dir()
CHESS_GLOB = str(DATA / "opencv-stereo-chessboard" / "*.jpg")
CCTAG_GLOB = str(DATA / "cctag-real-photos" / "*.png")

# ------------------------------------------------------------------------------------------
# JPEG header: quantisation tables and the IJG quality they come from
# ------------------------------------------------------------------------------------------

#: The standard luminance quantisation table (ITU-T T.81 Annex K, Table K.1), row-major.
STD_LUMA = np.array([
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55,
    14, 13, 16, 24, 40, 57, 69, 56, 14, 17, 22, 29, 51, 87, 80, 62,
    18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113, 92,
    49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99]).reshape(8, 8)


def zigzag_order() -> list[tuple[int, int]]:
    """(row, col) of the 64 coefficients in JPEG zig-zag order (T.81 Figure A.6)."""
    out = []
    for s in range(15):
        cells = [(i, s - i) for i in range(s + 1) if i < 8 and s - i < 8]
        out += cells[::-1] if s % 2 == 0 else cells
    return out


def quant_tables(data: bytes) -> dict[int, np.ndarray]:
    """Quantisation tables ``{id: (8, 8) int}`` of a JPEG byte string (empty if none / not JPEG)."""
    tabs: dict[int, np.ndarray] = {}
    if data[:2] != b"\xff\xd8":
        return tabs
    zz = zigzag_order()
    i = 2
    while i + 4 <= len(data) and data[i] == 0xFF:
        marker = data[i + 1]
        if marker == 0xD8 or 0xD0 <= marker <= 0xD7 or marker == 0x01:
            i += 2
            continue
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if marker == 0xDB:  # DQT: (Pq << 4 | Tq) then 64 values, 8 or 16 bit
            j = i + 4
            while j < i + 2 + length:
                pq, tq = data[j] >> 4, data[j] & 15
                j += 1
                n = 128 if pq else 64
                vals = np.frombuffer(data[j:j + n], dtype=">u2" if pq else np.uint8).astype(int)
                j += n
                t = np.zeros((8, 8), int)
                for k, (r, c) in enumerate(zz):
                    t[r, c] = vals[k]
                tabs[tq] = t
        if marker == 0xDA:  # start of scan: no more tables
            break
        i += 2 + length
    return tabs


def ijg_luma_table(quality: int) -> np.ndarray:
    """libjpeg's luminance table at ``quality`` (jcparam.c: scale 5000/Q below 50, else 200 - 2Q)."""
    s = 5000.0 / quality if quality < 50 else 200.0 - 2.0 * quality
    return np.clip(np.floor((STD_LUMA * s + 50.0) / 100.0), 1, 255)


def jpeg_quality(data: bytes) -> tuple[int | None, int | None]:
    """(IJG quality whose luminance table is nearest, sum of |differences|); (None, None) if no table."""
    t = quant_tables(data).get(0)
    if t is None:
        return None, None
    err = [int(np.abs(ijg_luma_table(q) - t).sum()) for q in range(1, 101)]
    q = int(np.argmin(err)) + 1
    return q, err[q - 1]


# ------------------------------------------------------------------------------------------
# Image measurements
# ------------------------------------------------------------------------------------------

def to_grey(img: np.ndarray) -> np.ndarray:
    """The documented grey conversion (BT.601, cv2.COLOR_BGR2GRAY) of a BGR image; grey as is."""
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def edge_widths(g: np.ndarray, rng: np.random.Generator, min_contrast: float = 60.0, half: float = 6.0,
                step: float = 0.25, max_pts: int = 4000):
    """10-90 % rise widths (px) and plateau levels of strong isolated edges of grey image ``g``.

    Returns ``(widths, dark, bright)``, each (M,) float.
    """
    g = g.astype(np.float32)
    sm = cv2.GaussianBlur(g, (0, 0), 1.0)
    gx = cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=3) / 8
    gy = cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=3) / 8
    mag = np.hypot(gx, gy)
    edges = cv2.Canny(np.clip(sm, 0, 255).astype(np.uint8), 40, 100) > 0
    H, W = g.shape
    b = int(half) + 3
    vv, uu = np.nonzero(edges[b:H - b, b:W - b])
    vv, uu = vv + b, uu + b
    if len(vv) > 4 * max_pts:
        sel = rng.choice(len(vv), 4 * max_pts, replace=False)
        vv, uu = vv[sel], uu[sel]
    nx = gx[vv, uu] / np.maximum(mag[vv, uu], 1e-6)
    ny = gy[vv, uu] / np.maximum(mag[vv, uu], 1e-6)
    t = np.arange(-half, half + 1e-9, step)
    prof = np.zeros((len(vv), len(t)), np.float32)
    for s in (-0.5, 0.0, 0.5):  # three parallel lines, 0.5 px apart along the edge
        mx = (uu[:, None] + t[None] * nx[:, None] - s * ny[:, None]).astype(np.float32)
        my = (vv[:, None] + t[None] * ny[:, None] + s * nx[:, None]).astype(np.float32)
        prof += cv2.remap(g, mx, my, cv2.INTER_LINEAR) / 3
    n_end = int(1.5 / step)
    lo, hi = prof[:, :n_end].mean(1), prof[:, -n_end:].mean(1)
    contrast = hi - lo
    flat = (prof[:, :n_end].std(1) < 0.06 * contrast) & (prof[:, -n_end:].std(1) < 0.06 * contrast)
    ok = flat & (contrast > min_contrast)
    p = (prof[ok] - lo[ok, None]) / contrast[ok, None]
    mono = np.all(np.diff(p[:, n_end:-n_end], axis=1) > -0.08, axis=1)
    p, lo, hi = p[mono], lo[ok][mono], hi[ok][mono]

    def cross(level):
        i = np.clip(np.argmax(p >= level, axis=1), 1, p.shape[1] - 1)
        a, c = p[np.arange(len(p)), i - 1], p[np.arange(len(p)), i]
        return t[i - 1] + step * (level - a) / np.maximum(c - a, 1e-9)

    return cross(0.9) - cross(0.1), lo, hi


def blockiness(g: np.ndarray) -> float:
    """Mean |jump| across 8x8 block boundaries over mean |jump| inside blocks (smooth parts)."""
    g = g.astype(np.float32)
    out = []
    for d in (np.abs(np.diff(g, axis=1)), np.abs(np.diff(g, axis=0)).T):
        bd = (np.arange(d.shape[1]) % 8) == 7
        smooth = d < 8.0
        a = d[:, bd][smooth[:, bd]]
        c = d[:, ~bd][smooth[:, ~bd]]
        out.append(float(a.mean() / c.mean()) if len(a) and len(c) and c.mean() > 0 else float("nan"))
    return float(np.mean(out))


def flat_noise(g: np.ndarray, block: int = 16) -> float:
    """Median Immerkaer response (as a sigma, grey levels) of the 30 % flattest 16x16 blocks."""
    g = g.astype(np.float32)
    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    r = np.abs(cv2.filter2D(g, -1, k))[1:-1, 1:-1] * np.sqrt(np.pi / 2) / 6
    H, W = r.shape
    H, W = H - H % block, W - W % block
    rb = r[:H, :W].reshape(H // block, block, W // block, block).mean(axis=(1, 3))
    gb = g[1:H + 1, 1:W + 1].reshape(H // block, block, W // block, block)
    span = gb.max(axis=(1, 3)) - gb.min(axis=(1, 3))
    return float(np.median(rb[span <= np.percentile(span, 30)]))


def measure(img: np.ndarray, rng: np.random.Generator) -> dict:
    g = to_grey(img)
    w, lo, hi = edge_widths(g, rng)
    return {"size": [int(g.shape[1]), int(g.shape[0])], "channels": 1 if img.ndim == 2 else int(img.shape[2]),
            "colour": bool(img.ndim == 3 and np.any(img[..., 0] != img[..., 2])),
            "noise_immerkaer": estimate_noise_sigma(g), "noise_flat": flat_noise(g),
            "edges": int(len(w)), "edge_10_90_px": float(np.median(w)) if len(w) else float("nan"),
            "edge_q25": float(np.percentile(w, 25)) if len(w) else float("nan"),
            "edge_q75": float(np.percentile(w, 75)) if len(w) else float("nan"),
            "ink": float(np.median(lo)) if len(lo) else float("nan"),
            "paper": float(np.median(hi)) if len(hi) else float("nan"), "blocking": blockiness(g)}


KEYS = ("noise_immerkaer", "noise_flat", "edge_10_90_px", "ink", "paper", "blocking")


def summary(rows: list[dict]) -> dict:
    return {k: float(np.nanmedian([r[k] for r in rows])) for k in KEYS}


# ------------------------------------------------------------------------------------------
# Scenes
# ------------------------------------------------------------------------------------------

def webcam_camera() -> Camera:
    """640x480, like the camera of OpenCV's stereo samples (fx ~ 536, mild barrel)."""
    return Camera(K=np.array([[536.0, 0, 342.0], [0, 536.0, 236.0], [0, 0, 1]]), dist=np.array([-0.28, 0.08, 0, 0, 0]),
                  size=(640, 480), name="webcam-like")


def hires_camera() -> Camera:
    """1920x1440 wide-ish lens (fx 1500), like the CCTag photographs' framing."""
    return Camera(K=np.array([[1500.0, 0, 959.5], [0, 1500.0, 719.5], [0, 0, 1]]), dist=np.array([-0.1, 0.02, 0, 0, 0]),
                  size=(1920, 1440), name="hires")


#: Image width the preset's pixel blur is meant for (the builtin cameras' 1280x960).
PRESET_WIDTH = 1280


def scaled(look: Look, cam: Camera) -> Look:
    """The look as the same optics give it at ``cam``'s resolution: blur (and margin) scale with width."""
    f = cam.size[0] / PRESET_WIDTH
    return look.replace(blur_sigma_px=round(look.blur_sigma_px * f, 3), truth_margin_px=round(look.truth_margin_px * f, 3))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one view per scene, no sweeps (a smoke test)")
    ap.add_argument("--out", default=str(ROOT / "reports" / "photo_look"), help="report path without extension")
    args = ap.parse_args(argv)
    t_start = time.time()
    rng = np.random.default_rng(SEED)
    photo = LOOKS["photo"]
    out: dict = {"runecal": __version__, "seed": SEED, "look_photo": photo.to_dict(),
                 "command": ".venv/bin/python scripts/exp_photo_look.py" + (" --quick" if args.quick else ""),
                 "opencv": cv2.__version__, "numpy": np.__version__, "python": platform.python_version()}

    # 1. Real photographs.
    real = {}
    for name, pattern in (("opencv_chessboard", CHESS_GLOB), ("cctag", CCTAG_GLOB)):
        rows = []
        for f in sorted(glob.glob(pattern)):
            data = Path(f).read_bytes()
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            r = measure(img, rng)
            r["file"] = Path(f).name
            r["jpeg_quality"], r["jpeg_table_residual"] = jpeg_quality(data)
            rows.append(r)
            print(f"  real {r['file']}: edge {r['edge_10_90_px']:.2f} px, noise {r['noise_immerkaer']:.2f}, "
                  f"Q {r['jpeg_quality']}", file=sys.stderr)
        real[name] = {"files": rows, "summary": summary(rows),
                      "jpeg_quality": sorted({r["jpeg_quality"] for r in rows}, key=lambda v: (v is None, v))}
    out["real"] = real

    # 2. Renders of comparable scenes with the photo look.
    chess = read_target(ROOT / "targets" / "chessboard_9x6_25mm.json")
    board = read_target(ROOT / "targets" / "rune129_a4.json")
    n_views = 1 if args.quick else 3
    web, hi = webcam_camera(), hires_camera()
    scenes = [("chessboard 9x6, 640x480", chess, web, n_views, scaled(photo, web)),
              ("chessboard 9x6, 640x480, JPEG 50", chess, web, n_views, scaled(photo, web).replace(jpeg_quality=50)),
              ("RUNE-129 A4, 1920x1440", board, hi, max(1, n_views - 1), scaled(photo, hi)),
              ("RUNE-129 A4, 1280x960 (builtin mild)", board, builtin_camera("mild"), max(1, n_views - 1), photo)]
    rendered = {}
    for label, tgt, cam, n, look in scenes:
        poses = sample_poses(cam, tgt, n, np.random.default_rng(SEED + n), tilt_deg=(5.0, 45.0), out_of_frame_fraction=0.0)
        rows = []
        for i, rt in enumerate(poses):
            img, _ = render_view(tgt, cam, rt, look, np.random.default_rng(SEED + 100 + i))
            r = measure(img, rng)
            ok, buf = cv2.imencode(".jpg", img, [int(cv2.IMWRITE_JPEG_QUALITY), look.jpeg_quality])
            r["jpeg_quality"], r["jpeg_table_residual"] = jpeg_quality(buf.tobytes())
            rows.append(r)
            print(f"  render {label} view {i}: edge {r['edge_10_90_px']:.2f} px, noise {r['noise_immerkaer']:.2f}",
                  file=sys.stderr)
        rendered[label] = {"rows": rows, "summary": summary(rows), "camera": cam.to_dict(),
                           "blur_sigma_px": look.blur_sigma_px, "jpeg_quality": look.jpeg_quality}
    out["rendered"] = rendered

    # 3. Sweeps around the preset on the 1920x1440 RUNE scene (one linear render re-used).
    sweeps = {}
    if not args.quick:
        cam = hires_camera()
        poses = sample_poses(cam, board, 2, np.random.default_rng(SEED + 7), tilt_deg=(10.0, 45.0), out_of_frame_fraction=0.0)
        lins = []
        for i, rt in enumerate(poses):
            lin, _, info = render_linear(cam, [(board, rt)], photo, np.random.default_rng(SEED + 200 + i))
            lins.append((lin, info))

        def run(look):
            rows = []
            for i, (lin, info) in enumerate(lins):
                img = effects.optics(lin, look, info.get("depth"), cam.fx, info.get("focus_mm"))
                if look.color:
                    img = effects.lateral_colour(img, look, (cam.cx, cam.cy))
                rows.append(measure(effects.sensor(img, look, np.random.default_rng(SEED + 300 + i)), rng))
            return summary(rows)

        base = scaled(photo, cam)
        grid = {"blur_sigma_px": [0.8, 1.1, 1.4, 1.65, 2.0], "jpeg_quality": [50, 75, 90, 95, 97, 99, None],
                "full_well_e": [2500.0, 5000.0, 10000.0, 20000.0, 40000.0]}
        for field, values in grid.items():
            sweeps[field] = []
            for v in values:
                s = run(base.replace(**{field: v}))
                s["value"] = v
                sweeps[field].append(s)
                print(f"  sweep {field}={v}: edge {s['edge_10_90_px']:.2f}, noise {s['noise_immerkaer']:.2f}/"
                      f"{s['noise_flat']:.2f}, blocking {s['blocking']:.3f}", file=sys.stderr)
        # The 640x480 chessboard scene: blur only (edges against the OpenCV photos).
        web = webcam_camera()
        rts = sample_poses(web, chess, 3, np.random.default_rng(SEED + 9), tilt_deg=(5.0, 45.0), out_of_frame_fraction=0.0)
        sweeps["blur_sigma_px (640x480 chessboard)"] = []
        for v in (0.4, 0.55, 0.7, 0.9):
            look = scaled(photo, web).replace(blur_sigma_px=v)
            rows = [measure(render_view(chess, web, rt, look, np.random.default_rng(SEED + 400 + i))[0], rng)
                    for i, rt in enumerate(rts)]
            s = summary(rows)
            s["value"] = v
            sweeps["blur_sigma_px (640x480 chessboard)"].append(s)
            print(f"  sweep 640 blur={v}: edge {s['edge_10_90_px']:.2f}", file=sys.stderr)
    out["sweeps"] = sweeps
    if sweeps:
        def interp(rows, target):
            e = np.array([r["edge_10_90_px"] for r in rows])
            v = np.array([r["value"] for r in rows], float)
            return float(np.interp(target, e, v))

        def nearest(rows, key, target):
            return min(rows, key=lambda r: abs(r[key] - target))["value"]

        cc, oc = real["cctag"]["summary"], real["opencv_chessboard"]["summary"]
        m = {"blur_cctag": interp(sweeps["blur_sigma_px"], cc["edge_10_90_px"]),
             "blur_opencv": interp(sweeps["blur_sigma_px (640x480 chessboard)"], oc["edge_10_90_px"]),
             "q_cctag": nearest([r for r in sweeps["jpeg_quality"] if r["value"] is not None], "blocking", cc["blocking"]),
             "fw_cctag": min(sweeps["full_well_e"], key=lambda r: abs(r["noise_flat"] - cc["noise_flat"])
                             + abs(r["noise_immerkaer"] - cc["noise_immerkaer"]))["value"]}
        m["blur_cctag_1280"] = m["blur_cctag"] * PRESET_WIDTH / 1920
        m["blur_opencv_1280"] = m["blur_opencv"] * PRESET_WIDTH / 640
        out["matches"] = m

    # 4. Speed: 1280x960 builtin mild, RUNE-129 A4, default vs photo (best of 2 after a warm-up).
    cam = builtin_camera("mild")
    rt = sample_poses(cam, board, 1, np.random.default_rng(SEED), out_of_frame_fraction=0.0)[0]
    speed = {}
    render_view(board, cam, rt, Look(), np.random.default_rng(0))  # warm the ray cache
    for name, look in (("default", Look()), ("photo", photo)):
        ts = []
        for _ in range(2):
            t0 = time.perf_counter()
            render_view(board, cam, rt, look, np.random.default_rng(0))
            ts.append(time.perf_counter() - t0)
        speed[name] = min(ts)
    speed["ratio"] = speed["photo"] / speed["default"]
    out["speed_s"] = speed
    out["elapsed_s"] = time.time() - t_start

    write_json(Path(args.out).with_suffix(".json"), out)
    write_text(Path(args.out).with_suffix(".md"), report(out))
    print(f"wrote {Path(args.out).with_suffix('.md')} ({out['elapsed_s']:.0f} s)")
    return 0


def _row(label: str, s: dict, q) -> str:
    return (f"| {label} | {s['edge_10_90_px']:.2f} | {s['noise_immerkaer']:.2f} | {s['noise_flat']:.2f} | "
            f"{s['paper']:.0f} | {s['ink']:.0f} | {q} | {s['blocking']:.3f} |")


def report(o: dict) -> str:
    lk = o["look_photo"]
    L = ["# The `photo` look, measured against real photographs", "",
         f"Regenerate: `{o['command']}` ({o['elapsed_s']:.0f} s on this machine, 2 shared cores). "
         f"runecal {o['runecal']}, OpenCV {o['opencv']}, numpy {o['numpy']}, Python {o['python']}, seed {o['seed']}.", "",
         "Estimators (the same code on real and rendered images; `scripts/exp_photo_look.py` docstring): edge = median "
         "10-90 % rise of strong isolated edges along the gradient (px; a Gaussian PSF of sigma s gives "
         "2.563 sqrt(s^2 + 1/12)); noise = Immerkaer white-noise sigma (grey levels; whole image, the detector's "
         "estimator, and the 30 % flattest 16x16 blocks); paper / ink = median edge plateaus (grey levels); JPEG "
         "quality from the header's luminance quantisation table (IJG scaling, residual 0 = exact); blocking = "
         "|jump| across 8x8 boundaries / inside blocks on smooth parts (1 = none). Colour renders are measured "
         "on their BT.601 luminance.", "",
         "## Side by side", "",
         "| images | edge 10-90 px | noise (whole) | noise (flat) | paper | ink | JPEG Q | blocking |",
         "|---|---|---|---|---|---|---|---|"]
    names = {"opencv_chessboard": "real: OpenCV stereo chessboard, 26 x 640x480 JPEG",
             "cctag": "real: CCTag photos, 2 x 1920x1440 PNG"}
    for k, v in o["real"].items():
        qs = [q for q in v["jpeg_quality"] if q is not None]
        L.append(_row(names[k], v["summary"], ", ".join(map(str, qs)) if qs else "n/a (PNG)"))
    for label, v in o["rendered"].items():
        L.append(_row(f"render `photo`: {label}, blur {v['blur_sigma_px']} px, {len(v['rows'])} views", v["summary"],
                      v["jpeg_quality"]))
    L += ["", "The RUNE scenes' ink reads high: their dots are too small for a flat 1.5 px plateau 4.5 px inside the "
          "edge, so it samples the blurred interior; the chessboard rows give the ink level.", "",
          f"The header estimator reads the renders' JPEG tables as Q "
          f"{sorted({r['jpeg_quality'] for v in o['rendered'].values() for r in v['rows']})} "
          f"(residual {max(r['jpeg_table_residual'] for v in o['rendered'].values() for r in v['rows'])}): exact.", ""]
    if o["sweeps"]:
        L += ["## Sweeps around the preset (RUNE-129 A4, 1920x1440, 2 views, blur scaled by 1920 / 1280; the last "
              "block: the 640x480 chessboard, 3 views; one field changed at a time)", "",
              "| field = value | edge 10-90 px | noise (whole) | noise (flat) | ink | blocking |", "|---|---|---|---|---|---|"]
        for field, rows in o["sweeps"].items():
            for s in rows:
                L.append(f"| {field} = {s['value']} | {s['edge_10_90_px']:.2f} | {s['noise_immerkaer']:.2f} | "
                         f"{s['noise_flat']:.2f} | {s['ink']:.0f} | {s['blocking']:.3f} |")
        L.append("")
    sp = o["speed_s"]
    cc, oc = o["real"]["cctag"]["summary"], o["real"]["opencv_chessboard"]["summary"]
    m = o.get("matches", {})
    blur_txt = "(sweeps not run)"
    if m:
        blur_txt = (f"edge rise: interpolating the sweeps, the CCTag photos' {cc['edge_10_90_px']:.2f} px (1920 px wide) "
                    f"need sigma {m['blur_cctag']:.2f} px ({m['blur_cctag_1280']:.2f} per 1280 px of width), the OpenCV "
                    f"photos' {oc['edge_10_90_px']:.2f} px (640 px wide) {m['blur_opencv']:.2f} px "
                    f"({m['blur_opencv_1280']:.2f} per 1280 px); the preset takes about their mean for the builtin "
                    "1280x960 cameras (the renders above use it scaled by width / 1280, as the same optics would "
                    "give; scale it likewise for other sensors)")
    L += ["## How the preset's values follow from the numbers", "",
          "| field | value | from |", "|---|---|---|",
          f"| blur_sigma_px | {lk['blur_sigma_px']} | {blur_txt} |",
          f"| jpeg_quality | {lk['jpeg_quality']} | the CCTag photos (stored as PNG, but with {cc['blocking']:.2f} "
          f"8x8 blocking, i.e. once JPEG-compressed) are nearest the sweep's Q{m.get('q_cctag', '?')}; the OpenCV "
          "webcam samples are Q50 by their header (an old webcam: `--jpeg 50` models its compression) |",
          f"| full_well_e, read_noise_e | {lk['full_well_e']:.0f} e-, {lk['read_noise_e']} e- | the CCTag photos' white "
          f"noise ({cc['noise_flat']:.2f} levels flat, {cc['noise_immerkaer']:.2f} whole) is nearest the sweep's "
          f"{m.get('fw_cctag', '?'):.0f} e- behind this JPEG quality (an effective value: the real ISP's denoising is "
          "not modelled, and phones' small pixels hold 3000-6000 e-); the Q50 webcam images still show "
          f"{oc['noise_immerkaer']:.2f} after JPEG 50, which removes nearly all of this sensor's noise (rendered row "
          "'JPEG 50'), so that webcam was much noisier before compression |",
          f"| paper, ink (linear) | {lk['paper']}, {lk['ink']} | sRGB-encoded 219 / 49: between the real sets' "
          "plateaus (OpenCV 217-245 / 26-32, CCTag 186-231 / 60-66) |",
          f"| bayer, tone | {lk['bayer']}, {lk['tone']} | a phone's ISP (edge-aware demosaic, sRGB); the real sets are "
          "grey, so demosaicing itself is not measured here |",
          f"| ca_red, ca_blue | {lk['ca_red']}, {lk['ca_blue']} | typical lateral colour; not measurable on grey photos |",
          f"| vignetting | {lk['vignetting']} | typical; the real scenes' lighting dominates their brightness falloff |",
          f"| aperture_mm | {lk['aperture_mm']} | a 4.3 mm f/1.8 phone lens, focused on the target (depth-dependent "
          "defocus: sharp in one band of a tilted board) |",
          f"| truth_margin_px | {lk['truth_margin_px']} | 2.5 x blur_sigma_px, as the Look docstring advises |", "",
          "## Speed", "",
          f"One 1280x960 view of the RUNE-129 A4 board (builtin mild), best of 2: default look {sp['default']:.2f} s, "
          f"`photo` {sp['photo']:.2f} s (x{sp['ratio']:.2f}).", "",
          "Limits: two real sets only, both grey (no Bayer or lateral-colour evidence); the noise estimators see "
          "JPEG-filtered noise, so full well is an effective value behind the chosen JPEG quality; the edge "
          "estimator mixes lens blur, defocus, motion and demosaicing, as a detector sees them.", ""]
    return "\n".join(L)


if __name__ == "__main__":
    sys.exit(main())
