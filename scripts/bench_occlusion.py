"""Real occluders: a card, a blob, a thumb or the image border cutting through a tag's sectors.

    .venv/bin/python scripts/bench_occlusion.py [--quick] [--seed 1] [--views 20]
        -> reports/occlusion.md + reports/occlusion.json

The paper's occlusion test (Table 2) and ``Look.occlude_fraction`` hide whole sectors (a
wedge from the tag's centre), which the decoder sees as erasures. Real occluders cut through
sectors instead, so a sector can show some of its dots and hide others, and a hidden dot's slot
reads "empty" unless its image evidence says it is not paper (``TagParams.infer_occlusion``).

Each view of the single-tag target (``targets/rune129_tag.json``, R = 50 mm, 330-450 mm away,
tilted 0-45 deg) or of the shipped A4 board (``targets/rune129_a4.json``, six RUNE-129 tags,
one of them occluded; 560-700 mm away) is rendered by ``runecal.render`` (the default linear
look: blur 0.6 px, noise 2 grey levels), with the built-in ``small`` camera (1024x768,
f = 1100 px) known to the detector. The occluder is then painted on the image, in linear light,
anti-aliased (4x supersampled coverage) and blurred like the scene (0.6 px):

* ``card``: a half-plane at a random angle, uniform grey between 0.1 and 0.75 of full scale
  (the paper is 0.85, the ink 0.08);
* ``white card``: the same at 0.80-0.95, as light as the paper (the hard case: an occluded slot
  then looks like paper);
* ``thumb``: an ellipse (axis ratio 0.6) reaching in from a random side, grey 0.25-0.55 with a
  smooth shading of +-20 %;
* ``blob``: a random star-shaped polygon (5 harmonics) around a random point of the tag, grey
  0.1-0.7 with a +-10 grey-level texture;
* ``border``: no occluder; the view is shifted so that part of the tag lies outside the image.

The occluder's size (or the shift) is set by bisection so that the wanted fraction of the tag's
dots is covered: a dot counts as covered when any point of its outline comes within 1.5 px of the
occluder (or of the image border). A view counts as recognised when the occluded tag is detected
with its id; ``wrong ids``: detections with an id not in the view, or with the occluded tag's
id but most of its dots more than 1 px from their truth; ``dots``: the mean number of dots of the
recognised tag; ``bad dots``: reported dots more than 1 px from their truth. Each view is detected
with the slot evidence (default) and without it (``TagParams(infer_occlusion=False)``: an empty
slot is a 0 symbol). On the board, ``guided`` counts recognitions through the board layout
(``TagParams.board_guided``) rather than decoding.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

import cv2  # noqa: E402

from runecal import __version__  # noqa: E402
from runecal.camera import builtin_camera  # noqa: E402
from runecal.detect import DetectParams, TagParams, detect_image  # noqa: E402
from runecal.fileio import write_text  # noqa: E402
from runecal.render import Look, look_at_pose, render_view  # noqa: E402
from runecal.targets import read_target  # noqa: E402

CAM = builtin_camera("small")
KINDS = ("card", "white card", "thumb", "blob", "border")
FRACTIONS = {"card": (0.5, 0.6, 0.7, 0.8), "white card": (0.5, 0.7), "thumb": (0.5, 0.6, 0.7, 0.8),
             "blob": (0.5, 0.6, 0.7, 0.8), "border": (0.3, 0.45, 0.6)}
SS = 4  # supersampling of the occluder's coverage
MARGIN_PX = 1.5
PAPER, INK = 0.85, 0.08


def outlines(target, rt, sel, n=32):
    """Pixel outlines (K, n, 2) of the dots ``sel``, radius grown by MARGIN_PX (approximately:
    the margin is added in pixels along each outline's radius)."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    xyz = target.dot_xyz[sel]
    r = target.dot_radius[sel]
    pts = xyz[:, None, :] + r[:, None, None] * np.stack([np.cos(th), np.sin(th), 0 * th], -1)[None]
    q = CAM.project_board(rt, pts.reshape(-1, 3)).reshape(len(sel), n, 2)
    c = CAM.project_board(rt, xyz)
    d = q - c[:, None]
    nrm = np.linalg.norm(d, axis=2, keepdims=True)
    return c[:, None] + d * (1 + MARGIN_PX / np.maximum(nrm, 1e-9))


def covered_halfplane(q, p0, nrm):
    """Dots (K,) whose outline points q (K, n, 2) reach the half-plane (x - p0) . nrm > 0."""
    return ((q - p0) @ nrm > 0).any(axis=1)


def covered_ellipse(q, c, a, b, ang):
    ca, sa = np.cos(ang), np.sin(ang)
    x, y = q[..., 0] - c[0], q[..., 1] - c[1]
    xr, yr = ca * x + sa * y, -sa * x + ca * y
    return ((xr / a) ** 2 + (yr / b) ** 2 < 1).any(axis=1)


def covered_polygon(q, P):
    from matplotlib.path import Path as MPath

    return MPath(P).contains_points(q.reshape(-1, 2)).reshape(q.shape[:2]).any(axis=1)


def bisect(fn, lo, hi, want, n_dots, it=30):
    """Parameter x in [lo, hi] with fn(x) (covered count, increasing in x) closest to want * n_dots."""
    best = None
    for _ in range(it):
        mid = 0.5 * (lo + hi)
        k = fn(mid)
        if best is None or abs(k - want * n_dots) < abs(best[1] - want * n_dots):
            best = (mid, k)
        if k < want * n_dots:
            lo = mid
        else:
            hi = mid
    return best[0]


def paint(img, mask_hi, level, shading=None):
    """Composite an occluder of coverage ``mask_hi`` (supersampled uint8 0/1) at ``level``
    (full-scale fraction; ``shading`` (H, W) multiplies it) onto the uint8 linear image."""
    h, w = img.shape
    a = cv2.resize(mask_hi.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    a = cv2.GaussianBlur(a, (0, 0), 0.6)
    occ = np.full((h, w), 255.0 * level, np.float32)
    if shading is not None:
        occ = occ * shading
    out = img.astype(np.float32) * (1 - a) + occ * a
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def hi_poly(P, h, w):
    m = np.zeros((h * SS, w * SS), np.uint8)
    Q = np.round((np.asarray(P) * SS + (SS - 1) / 2.0) * 16).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(m, [Q], 1, lineType=cv2.LINE_8, shift=4)
    return m


def make_view(kind, frac, target, ti, rt, rng):
    """(image, covered (K,) bool over the tag's dots, rt) for one occluded view."""
    tag = target.tags[ti]
    sel = np.flatnonzero(target.dot_tag == ti)
    w, h = CAM.size
    if kind == "border":
        # shift the board sideways (camera frame) until frac of the tag's dots leave the image
        ang = rng.uniform(0, 2 * np.pi)
        dirn = np.array([np.cos(ang), np.sin(ang), 0.0])

        def count(s):
            rt2 = rt.copy()
            rt2[3:] = rt[3:] + s * dirn
            q = outlines(target, rt2, sel)
            out = (q[..., 0] < -0.5 + MARGIN_PX) | (q[..., 0] > w - 0.5 - MARGIN_PX) | \
                (q[..., 1] < -0.5 + MARGIN_PX) | (q[..., 1] > h - 0.5 - MARGIN_PX)
            return int(out.any(axis=1).sum())

        s = bisect(count, 0.0, 600.0, frac, len(sel))
        rt2 = rt.copy()
        rt2[3:] = rt[3:] + s * dirn
        img, truth = render_view(target, CAM, rt2, Look(), rng)
        q = outlines(target, rt2, sel)
        cov = ((q[..., 0] < -0.5 + MARGIN_PX) | (q[..., 0] > w - 0.5 - MARGIN_PX) | (q[..., 1] < -0.5 + MARGIN_PX)
               | (q[..., 1] > h - 0.5 - MARGIN_PX)).any(axis=1)
        return img, truth, cov, rt2
    img, truth = render_view(target, CAM, rt, Look(), rng)
    q = outlines(target, rt, sel)
    c = CAM.project_board(rt, np.array([[*tag.center, 0.0]]))[0]
    rad_px = float(np.median(np.linalg.norm(q.mean(axis=1) - c, axis=1))) * 1.2
    if kind in ("card", "white card"):
        ang = rng.uniform(0, 2 * np.pi)
        nrm = np.array([np.cos(ang), np.sin(ang)])
        # the half-plane (x - (c + t nrm)) . nrm > 0 ... moving t down covers more
        t = bisect(lambda x: int(covered_halfplane(q, c - x * nrm, nrm).sum()), -2 * rad_px, 2 * rad_px, frac,
                   len(sel))
        p0 = c - t * nrm
        far = 4 * max(w, h)
        tang = np.array([-nrm[1], nrm[0]])
        P = np.array([p0 + far * tang, p0 + far * tang + far * nrm, p0 - far * tang + far * nrm, p0 - far * tang])
        level = rng.uniform(0.1, 0.75) if kind == "card" else rng.uniform(0.80, 0.95)
        img = paint(img, hi_poly(P, h, w), level)
        cov = covered_halfplane(q, p0, nrm)
    elif kind == "thumb":
        ang = rng.uniform(0, 2 * np.pi)
        dirn = np.array([np.cos(ang), np.sin(ang)])
        A, B = 1.6 * rad_px, 0.6 * 1.6 * rad_px
        # the thumb's tip at distance x from the tag centre along -dirn, its axis along dirn
        x = bisect(lambda s: int(covered_ellipse(q, c + (A - s) * dirn, A, B, ang).sum()), -rad_px, 2.2 * rad_px,
                   frac, len(sel))
        ce = c + (A - x) * dirn
        th = np.linspace(0, 2 * np.pi, 200, endpoint=False)
        E = ce + np.stack([A * np.cos(th) * np.cos(ang) - B * np.sin(th) * np.sin(ang),
                           A * np.cos(th) * np.sin(ang) + B * np.sin(th) * np.cos(ang)], -1)
        vv, uu = np.mgrid[0:h, 0:w]
        shade = 1 + 0.2 * (((uu - ce[0]) * np.cos(ang) + (vv - ce[1]) * np.sin(ang)) / A)
        img = paint(img, hi_poly(E, h, w), rng.uniform(0.25, 0.55), shading=np.clip(shade, 0.6, 1.4))
        cov = covered_ellipse(q, ce, A, B, ang)
    elif kind == "blob":
        pc = c + rng.uniform(-0.5, 0.5, 2) * rad_px
        th = np.linspace(0, 2 * np.pi, 120, endpoint=False)
        amp = rng.normal(0, 0.12, 5)
        ph = rng.uniform(0, 2 * np.pi, 5)
        rr = 1 + sum(amp[k] * np.cos((k + 2) * th + ph[k]) for k in range(5))
        shape = np.stack([np.cos(th), np.sin(th)], -1) * rr[:, None]
        s = bisect(lambda x: int(covered_polygon(q, pc + x * shape).sum()), 0.0, 3 * rad_px, frac, len(sel))
        P = pc + s * shape
        tex = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 3.0)
        tex = tex / max(float(tex.std()), 1e-6) * 10.0
        level = rng.uniform(0.1, 0.7)
        img = paint(img, hi_poly(P, h, w), level, shading=1 + tex / (255 * level))
        cov = covered_polygon(q, P)
    else:
        raise ValueError(kind)
    return img, truth, cov, rt


def score(det, target, ti, truth, board_ids):
    tid = target.tags[ti].id
    found, guided, n_dots, bad, wrong = False, False, 0, 0, 0
    for d in det.tags:
        err = np.linalg.norm(d.xy - truth.dot_xy[d.dot_index], axis=1)
        bad += int((err > 1.0).sum())
        if d.id not in board_ids or (d.id == tid and np.median(err) > 1.0):
            wrong += 1
        elif d.id == tid:
            found, guided, n_dots = True, bool(d.guided), len(d)
    return found, guided, n_dots, bad, wrong


def run(kind, frac, target, name, n, seed, board):
    rng = np.random.default_rng(seed)
    board_ids = {t.id for t in target.tags}
    res = {True: [], False: []}
    covered = []
    for k in range(n):
        ti = int(rng.integers(len(target.tags)))
        if board:
            rt = look_at_pose((0.0, 0.0, rng.uniform(560, 700)), np.array(target.sheet_size) / 2,
                              np.radians(rng.uniform(0, 40)), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(-20, 20)))
        else:
            rt = look_at_pose((0.0, 0.0, rng.uniform(330, 450)), target.tags[ti].center,
                              np.radians(rng.uniform(0, 45)), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
        img, truth, cov, rt = make_view(kind, frac, target, ti, rt, rng)
        covered.append(cov.mean())
        for ev in (True, False):
            p = DetectParams(response="linear", tags=TagParams(infer_occlusion=ev))
            det = detect_image(img, target, camera=CAM, params=p)
            res[ev].append(score(det, target, ti, truth, board_ids))
    out = {"kind": kind, "fraction": frac, "target": name, "views": n, "seed": seed,
           "covered_mean": float(np.mean(covered))}
    for ev in (True, False):
        r = np.array(res[ev], dtype=float)
        key = "evidence" if ev else "no_evidence"
        out[key] = {"found": int(r[:, 0].sum()), "guided": int(r[:, 1].sum()),
                    "dots_mean": float(r[r[:, 0] > 0, 2].mean()) if (r[:, 0] > 0).any() else 0.0,
                    "bad_dots": int(r[:, 3].sum()), "wrong_ids": int(r[:, 4].sum())}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--no-board", action="store_true", help="single tag only")
    ap.add_argument("--out", default=str(ROOT / "reports" / "occlusion"))
    a = ap.parse_args(argv)
    n = 4 if a.quick else a.views
    t0 = time.perf_counter()
    targets = [("single tag", read_target(ROOT / "targets" / "rune129_tag.json"), False)]
    if not a.no_board:
        targets.append(("A4 board", read_target(ROOT / "targets" / "rune129_a4.json"), True))
    rows = []
    for ni, (name, tg, board) in enumerate(targets):
        for ki, kind in enumerate(KINDS):
            for fi, f in enumerate(FRACTIONS[kind]):
                seed = int(np.random.SeedSequence([a.seed, ni, ki, fi]).generate_state(1)[0])
                r = run(kind, f, tg, name, n, seed, board)
                rows.append(r)
                e, o = r["evidence"], r["no_evidence"]
                print(f"{name:10s} {kind:10s} {f:.2f} covered {r['covered_mean']:.2f}: found {e['found']}/{n} "
                      f"(without evidence {o['found']}/{n}), wrong {e['wrong_ids']}/{o['wrong_ids']}, "
                      f"dots {e['dots_mean']:.0f}, bad dots {e['bad_dots']}/{o['bad_dots']}", flush=True)
    elapsed = time.perf_counter() - t0
    cmd = ".venv/bin/python scripts/bench_occlusion.py" + (" --quick" if a.quick else "") + \
        (f" --seed {a.seed}" if a.seed != 1 else "") + (f" --views {a.views}" if a.views != 20 else "") + \
        (" --no-board" if a.no_board else "")
    L = ["# Occluders that cut through sectors: recognition with and without the slot evidence", "",
         f"Regenerate: `{cmd}` ({elapsed:.0f} s on 2 shared cores). runecal {__version__}, "
         f"OpenCV {cv2.__version__}, numpy {np.__version__}, Python {platform.python_version()}; master seed "
         f"{a.seed} (each row's seed, derived by `numpy.random.SeedSequence([seed, target, kind, fraction])`, is "
         "in the JSON). The occluders, the views and what counts: the docstring of `scripts/bench_occlusion.py`.",
         "", "The paper (Table 2, a wedge of the tag's area): RUNE-129 recognised in 67 % of the views at 70 %.",
         "", "| target | occluder | dots covered (wanted / mean) | recognised | without slot evidence | guided "
             "(board) | wrong ids (with / without) | dots of the tag | bad dots (with / without) |",
         "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        e, o = r["evidence"], r["no_evidence"]
        n_ = r["views"]
        L.append(f"| {r['target']} | {r['kind']} | {r['fraction']:.0%} / {r['covered_mean']:.0%} | "
                 f"{e['found']}/{n_} ({e['found'] / n_:.0%}) | {o['found']}/{n_} ({o['found'] / n_:.0%}) | "
                 f"{e['guided']} | {e['wrong_ids']} / {o['wrong_ids']} | {e['dots_mean']:.1f} | "
                 f"{e['bad_dots']} / {o['bad_dots']} |")
    L.append("")
    write_text(a.out + ".md", "\n".join(L) + "\n")
    write_text(a.out + ".json", json.dumps({"runecal": __version__, "seed": a.seed, "views": n, "command": cmd,
                                            "rows": rows}, indent=1) + "\n")
    print(f"-> {a.out}.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
