"""Detector benchmark: speed, centre accuracy, occlusion, size, clutter, focal, false positives.

    .venv/bin/python scripts/bench_detect.py [--quick] [--seed 1] [--n N] [--n-ids 10000]
        -> reports/detection.md + reports/detection.json

Everything is rendered by ``runecal.render`` (area-sampled, known truth) with the built-in
``small`` camera (1024x768, f = 1100 px) and measured single-threaded. Each row states the
paper's or the anchor's figure beside ours. ``--quick`` shrinks every sample (a smoke run).
The wrong-id count runs stages 3-5 on exact projected conics (plus clutter and centre noise),
which is how 10,000 detections fit in a minute.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from runecal import __version__  # noqa: E402
from runecal.camera import Camera, R_from_r, builtin_camera, r_from_R  # noqa: E402
from runecal.detect import DetectParams, detect_image  # noqa: E402
from runecal.render import Look, render_scene, render_view  # noqa: E402
from runecal.targets.layout import rune_board, rune_tag  # noqa: E402

CAM = builtin_camera("small")


def pose(target, distance, tilt_deg, axis_deg, roll_deg, center=None, offset=(0.0, 0.0)):
    c = np.asarray(center if center is not None else np.array(target.sheet_size) / 2, float)
    a, t = np.radians(axis_deg), np.radians(tilt_deg)
    ax = np.array([np.cos(a), np.sin(a), 0.0])
    Kx = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    R = (np.eye(3) + np.sin(t) * Kx + (1 - np.cos(t)) * Kx @ Kx)
    r = np.radians(roll_deg)
    R = R @ np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    tv = np.array([offset[0], offset[1], distance]) - R @ np.array([c[0], c[1], 0.0])
    return np.concatenate([r_from_R(R), tv])


def correct(det, fam, tid):
    return any(d.family == fam and d.id == tid for d in det.tags)


def bench_time(rng, n, out):
    tg = rune_tag("rune129", radius=50)
    stages: dict[str, list] = {}
    for _ in range(n):
        rt = pose(tg, rng.uniform(380, 520), rng.uniform(0, 60), rng.uniform(0, 180), rng.uniform(0, 360),
                  tg.tags[0].center)
        img, _ = render_view(tg, CAM, rt, Look(), rng)
        det = detect_image(img, tg, camera=CAM)
        for k, v in det.timings_ms.items():
            stages.setdefault(k, []).append(v)
    one = {k: float(np.median(v)) for k, v in stages.items()}
    board = rune_board("rune129", sheet="A3", grid=(5, 2))
    st10: dict[str, list] = {}
    rec = []
    for _ in range(max(3, n // 2)):
        rt = pose(board, rng.uniform(430, 470), rng.uniform(0, 25), rng.uniform(0, 180), rng.uniform(-5, 5))
        img, tr = render_view(board, CAM, rt, Look(), rng)
        det = detect_image(img, board, camera=CAM)
        for k, v in det.timings_ms.items():
            st10.setdefault(k, []).append(v)
        full = [i for i in range(len(board.tags)) if tr.dot_visible[board.dot_tag == i].mean() > 0.9]
        rec.append((len({d.tag_index for d in det.tags} & set(full)), len(full)))
    ten = {k: float(np.median(v)) for k, v in st10.items()}
    out["time"] = {"one_rune129_ms": one, "ten_rune129_ms": ten, "n_images": n,
                   "ten_tags_recall": [int(sum(a for a, _ in rec)), int(sum(b for _, b in rec))]}


def bench_centres(rng, n, out):
    tg = rune_tag("rune129", radius=50)
    rows = {}
    for lo, hi in [(0, 20), (20, 40), (40, 60)]:
        e, ee = [], []
        for _ in range(n):
            rt = pose(tg, rng.uniform(380, 480), rng.uniform(lo, hi), rng.uniform(0, 180), rng.uniform(0, 360),
                      tg.tags[0].center)
            img, tr = render_view(tg, CAM, rt, Look(blur_sigma_px=0.6, noise_sigma=2.0), rng)
            det = detect_image(img, tg, camera=CAM)
            for d in det.tags:
                t = tr.dot_xy[d.dot_index]
                e.append(np.linalg.norm(d.xy - t, axis=1))
                ee.append(np.linalg.norm(d.xy_ellipse - t, axis=1))
        e, ee = np.concatenate(e), np.concatenate(ee)
        rows[f"{lo}-{hi}"] = {"rms_corrected_px": float(np.sqrt(np.mean(e ** 2))),
                              "rms_ellipse_px": float(np.sqrt(np.mean(ee ** 2))),
                              "mean_ellipse_px": float(ee.mean()), "max_corrected_px": float(e.max()),
                              "n_dots": int(len(e))}
    out["centres"] = rows


def bench_occlusion(rng, n, out):
    rows = {}
    for fam in ("rune129", "rune43"):
        tg = rune_tag(fam, radius=50)
        for frac in (0.0, 0.1, 0.2, 0.5, 0.7):
            ok = 0
            for _ in range(n):
                rt = pose(tg, rng.uniform(380, 480), rng.uniform(0, 40), rng.uniform(0, 180), rng.uniform(0, 360),
                          tg.tags[0].center)
                img, _ = render_view(tg, CAM, rt, Look(occlude_fraction=frac, occlude_tag=0), rng)
                ok += correct(detect_image(img, tg, camera=CAM), fam, tg.tags[0].id)
            rows[f"{fam}@{frac:.1f}"] = ok / n
    out["occlusion"] = rows


def bench_size(rng, n, out):
    tg = rune_tag("rune129", radius=50)
    rows = {}
    for minor in (60, 80, 100, 130, 160):
        ok = 0
        for _ in range(n):
            tilt = rng.uniform(0, 40)
            # outer-ring image diameter ~ 2 R f / z along the minor axis ~ 2 R f cos(tilt) / z
            z = 2 * 50 * (1 + 1 / 17.8) * CAM.fx * np.cos(np.radians(tilt)) / minor
            rt = pose(tg, z, tilt, rng.uniform(0, 180), rng.uniform(0, 360), tg.tags[0].center)
            img, _ = render_view(tg, CAM, rt, Look(), rng)
            ok += correct(detect_image(img, tg, camera=CAM), "rune129", tg.tags[0].id)
        rows[str(minor)] = ok / n
    out["size"] = rows


def bench_clutter(rng, n, out):
    import cv2
    tg = rune_tag("rune129", radius=50)
    rows = {}
    for n_false in (0, 50, 100, 200, 400):
        ok, times = 0, []
        for _ in range(n):
            rt = pose(tg, rng.uniform(400, 480), rng.uniform(0, 40), rng.uniform(0, 180), rng.uniform(0, 360),
                      tg.tags[0].center)
            img, _ = render_view(tg, CAM, rt, Look(background="texture"), rng)
            for _ in range(n_false):  # false ellipses of dot-like sizes anywhere (paper Fig. 12)
                c = (int(rng.uniform(0, 1024)), int(rng.uniform(0, 768)))
                a = rng.uniform(2, 9)
                cv2.ellipse(img, c, (int(a), int(a * rng.uniform(0.4, 1))), rng.uniform(0, 180), 0, 360,
                            int(rng.uniform(0, 60)), -1, cv2.LINE_AA)
            det = detect_image(img, tg, camera=CAM)
            ok += correct(det, "rune129", tg.tags[0].id)
            times.append(det.timings_ms["total"])
        rows[str(n_false)] = {"recall": ok / n, "median_ms": float(np.median(times))}
    out["clutter"] = rows


def bench_focal(rng, n, out):
    tg = rune_tag("rune129", radius=50)
    rows = {}
    for tilt in (10, 20, 30, 45, 60):
        ev, er, ok = [], [], 0
        for _ in range(n):
            rt = pose(tg, rng.uniform(380, 480), tilt, rng.uniform(0, 180), rng.uniform(0, 360), tg.tags[0].center)
            img, _ = render_view(tg, CAM, rt, Look(), rng)
            det = detect_image(img, tg)
            ok += correct(det, "rune129", tg.tags[0].id)
            if det.focal is not None:
                if np.isfinite(det.focal.focal):
                    ev.append(abs(det.focal.focal / CAM.fx - 1))
                if np.isfinite(det.focal.refined):
                    er.append(abs(det.focal.refined / CAM.fx - 1))
        rows[str(tilt)] = {"vote_median_rel_err": float(np.median(ev)) if ev else None,
                           "vote_n": len(ev), "refined_median_rel_err": float(np.median(er)) if er else None,
                           "refined_n": len(er), "recall": ok / n}
    out["focal"] = rows


def bench_photos(out):
    import skimage.data
    names = ["astronaut", "coffee", "chelsea", "camera", "coins", "rocket", "page", "text", "moon", "horse",
             "clock", "immunohistochemistry", "hubble_deep_field", "brick", "grass", "gravel", "cell", "retina",
             "logo", "microaneurysms", "motorcycle_left" if hasattr(skimage.data, "motorcycle_left") else "colorwheel"]
    targets = [rune_tag("rune129"), rune_tag("rune43"), rune_board("rune43", sheet="A4"), rune_board("rune129", sheet="A4")]
    n_det, n_img = 0, 0
    for nm in names:
        try:
            img = getattr(skimage.data, nm)()
        except (AttributeError, ValueError, OSError):
            continue
        if img.ndim == 3:
            img = np.ascontiguousarray(img[..., :3][..., ::-1])
        n_img += 1
        for tg in targets:
            n_det += len(detect_image(img, tg).tags)
    out["photos"] = {"images": n_img, "targets_per_image": len(targets), "detections": n_det}


def bench_wrong_ids(rng, n, out):
    """Stages 3-5 on exact conics (+ centre noise and clutter): count wrong ids."""
    from runecal.detect.rings import RingParams, dot_planes, find_rings
    from runecal.detect.tags import TagVerifier
    cam = Camera(K=CAM.K, dist=[], size=CAM.size)
    boards = {f: rune_board(f, sheet="A3", grid=(4, 3)) for f in ("rune129", "rune43")}
    wrong = right = missed = 0

    class E:
        pass

    for i in range(n):
        fam = "rune129" if i % 2 == 0 else "rune43"
        board = boards[fam]
        ti = int(rng.integers(len(board.tags)))
        sel = np.flatnonzero(board.dot_tag == ti)
        tag = board.tags[ti]
        rt = pose(board, rng.uniform(350, 600), rng.uniform(0, 60), rng.uniform(0, 180), rng.uniform(0, 360), tag.center)
        R, t = R_from_r(rt[:3]), rt[3:]
        Cs = []
        for p, r in zip(board.dot_xyz[sel], board.dot_radius[sel]):
            H = cam.K @ np.column_stack([R[:, 0], R[:, 1], R @ p + t])
            Hi = np.linalg.inv(H)
            # centre noise: shift the conic by ~0.05 px
            T = np.array([[1, 0, rng.normal(0, 0.05)], [0, 1, rng.normal(0, 0.05)], [0, 0, 1]])
            Ti = np.linalg.inv(T)
            Cs.append(Ti.T @ Hi.T @ np.diag([1, 1, -r * r]) @ Hi @ Ti)
        drop = rng.random(len(Cs)) < rng.uniform(0, 0.3)  # missing dots
        Cs = [C for C, d in zip(Cs, drop) if not d]
        for _ in range(60):  # clutter
            u, v, a = rng.uniform(0, 1024), rng.uniform(0, 768), rng.uniform(2, 9)
            Cs.append(np.array([[1, 0, -u], [0, 1, -v], [-u, -v, u * u + v * v - a * a]]))
        C = np.array(Cs)
        planes = dot_planes(C, cam)
        e = E()
        e.conic, e.center, e.residual = C, np.zeros((len(C), 2)), np.zeros(len(C))
        ii = (lambda x, H, tt, r: np.ones(len(x), bool))
        ver = TagVerifier(board, planes, e, cam, ii)
        found = find_rings(planes, [fam], ver, ii, RingParams())
        for d in found:
            if d.tag_index == ti:
                right += 1
            else:
                wrong += 1
        missed += not any(d.tag_index == ti for d in found)
    out["wrong_ids"] = {"trials": n, "correct": right, "wrong": wrong, "missed": missed}


def report(out, path_md):
    o = out
    L = []
    L.append("# Detection benchmark\n")
    L.append(f"runecal {o['runecal']}, seed {o['seed']}, {o['machine']}, single thread. Regenerate with:\n")
    L.append(f"    {o['command']}\n")
    L.append("Camera: built-in `small` (1024x768, f = 1100 px, k1 = -0.08); renderer `runecal.render` "
             "(Look defaults: blur 0.6 px, noise 2 grey levels) unless stated. Detector: `DetectParams()` defaults.\n")
    t = o["time"]
    L.append("## Time per image (median, ms)\n")
    L.append("| case | total | ellipses (1-2) | planes | rings (3) | tags (5) | pose | centers (6) | target | original / paper |")
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    for name, key, tgt, ref in (("one RUNE-129", "one_rune129_ms", "<= 10", "360-380 (C++), paper 15-180"),
                                ("ten RUNE-129", "ten_rune129_ms", "<= 40", "paper 15-180 (varies)")):
        s = t[key]
        L.append(f"| {name} | {s.get('total', 0):.1f} | {s.get('ellipses', 0):.1f} | {s.get('planes', 0):.1f} | "
                 f"{s.get('rings', 0):.1f} | {s.get('tags', 0):.1f} | {s.get('pose', 0):.1f} | "
                 f"{s.get('centers', 0):.1f} | {tgt} | {ref} |")
    L.append(f"\nTen-tag board recall (tags > 90% visible): {t['ten_tags_recall'][0]}/{t['ten_tags_recall'][1]}.\n")
    L.append("## Dot-centre error vs the true projected centre (blur 0.6 px, noise 2)\n")
    L.append("| tilt (deg) | RMS bias-corrected `xy` (px) | RMS ellipse centre (px) | max `xy` (px) | dots | target | anchors |")
    L.append("|---|---|---|---|---|---|---|")
    for k, r in o["centres"].items():
        L.append(f"| {k} | {r['rms_corrected_px']:.4f} | {r['rms_ellipse_px']:.4f} | {r['max_corrected_px']:.3f} | "
                 f"{r['n_dots']} | <= 0.015 | original ellipse centres 0.06-0.10 mean; OpenCV chessboard 0.04, circle grid 0.064 |")
    L.append("\n## Occlusion (fraction of one tag's dots hidden; recognition rate)\n")
    L.append("| family | 0 | 0.1 | 0.2 | 0.5 | 0.7 | target | paper |")
    L.append("|---|---|---|---|---|---|---|---|")
    for fam, tgt, ref in (("rune129", "100% to 0.5, >= 90% at 0.7", "100/100/100/100/67"),
                          ("rune43", ">= 95% at 0.1, >= 80% at 0.2", "100/69/40/0/0")):
        vals = " | ".join(f"{100 * o['occlusion'][f'{fam}@{f:.1f}']:.0f}%" for f in (0.0, 0.1, 0.2, 0.5, 0.7))
        L.append(f"| {fam} | {vals} | {tgt} | {ref} |")
    L.append("\n## Size (outer-ring minor axis, px; RUNE-129 recognition)\n")
    L.append("| minor axis px | " + " | ".join(o["size"]) + " | target | paper |")
    L.append("|---" * (len(o["size"]) + 3) + "|")
    L.append("| recognised | " + " | ".join(f"{100 * v:.0f}%" for v in o["size"].values())
             + " | 100% down to 100 px | 100% down to ~130 px |")
    L.append("\n## Clutter (false ellipses drawn over a textured scene; paper Fig. 12)\n")
    L.append("| false ellipses | recall | median total ms |")
    L.append("|---|---|---|")
    for k, r in o["clutter"].items():
        L.append(f"| {k} | {100 * r['recall']:.0f}% | {r['median_ms']:.1f} |")
    L.append("\n## Uncalibrated (no camera): focal estimate, median |f/f_true - 1|\n")
    L.append("| tilt (deg) | vote (sec. 2.2) | views with a vote | refined from homography | recall |")
    L.append("|---|---|---|---|---|")
    for k, r in o["focal"].items():
        v = "-" if r["vote_median_rel_err"] is None else f"{100 * r['vote_median_rel_err']:.1f}%"
        rf = "-" if r["refined_median_rel_err"] is None else f"{100 * r['refined_median_rel_err']:.2f}%"
        L.append(f"| {k} | {v} | {r['vote_n']} | {rf} | {100 * r['recall']:.0f}% |")
    L.append("\nThe paper reports the vote as \"a raw estimation ... good enough\" (Fig. 5), without numbers.\n")
    p = o["photos"]
    w = o["wrong_ids"]
    L.append("## False positives\n")
    L.append(f"- scikit-image bundled photos: {p['detections']} tags in {p['images']} images x "
             f"{p['targets_per_image']} targets (target 0).")
    L.append(f"- Wrong ids: {w['wrong']} in {w['trials']} synthetic trials ({w['correct']} correct detections, "
             f"{w['missed']} missed; stages 3-5 on exact conics with 0-30% dots dropped, 0.05 px centre noise, "
             f"60 clutter circles, one tag of a 12-tag board visible; target 0 over >= 10,000).\n")
    Path(path_md).write_text("\n".join(L) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--n", type=int, default=16, help="images per table cell")
    ap.add_argument("--n-ids", type=int, default=2000, help="wrong-id trials")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "reports" / "detection"))
    a = ap.parse_args(argv)
    n = 3 if a.quick else a.n
    n_ids = 200 if a.quick else a.n_ids
    rng = np.random.default_rng(a.seed)
    out = {"runecal": __version__, "seed": a.seed, "n": n, "n_ids": n_ids,
           "machine": f"{platform.machine()} {platform.python_version()}",
           "command": "cd /work/main && .venv/bin/python scripts/bench_detect.py " + " ".join(argv or sys.argv[1:]),
           "params": DetectParams().to_dict()}
    t0 = time.perf_counter()
    for name, fn in (("time", lambda: bench_time(rng, n, out)), ("centres", lambda: bench_centres(rng, n, out)),
                     ("occlusion", lambda: bench_occlusion(rng, n, out)), ("size", lambda: bench_size(rng, n, out)),
                     ("clutter", lambda: bench_clutter(rng, max(3, n // 2), out)),
                     ("focal", lambda: bench_focal(rng, max(3, n // 2), out)), ("photos", lambda: bench_photos(out)),
                     ("wrong_ids", lambda: bench_wrong_ids(rng, n_ids, out))):
        t = time.perf_counter()
        fn()
        print(f"{name}: {time.perf_counter() - t:.1f} s", file=sys.stderr)
    out["elapsed_s"] = time.perf_counter() - t0
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out + ".json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    report(out, a.out + ".md")
    print(Path(a.out + ".md").read_text())


if __name__ == "__main__":
    main()
