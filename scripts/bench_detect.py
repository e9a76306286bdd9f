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
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from runecal import __version__  # noqa: E402
from runecal.camera import Camera, R_from_r, builtin_camera  # noqa: E402
import runecal.detect.pipeline as _pipeline  # noqa: E402
from runecal.detect import DetectParams, detect_image  # noqa: E402
from runecal.render import Look, look_at_pose, render_view  # noqa: E402
from runecal.targets.layout import rune_board, rune_tag  # noqa: E402

CAM = builtin_camera("small")


#: Every tag detected in the rendered single-tag runs: (right, wrong) ids.
TALLY = {"right": 0, "wrong": 0}


def correct(det, fam, tid):
    """Whether the tag was found; every detection is also tallied as a right or wrong id."""
    for d in det.tags:
        TALLY["right" if (d.family, d.id) == (fam, tid) else "wrong"] += 1
    return any(d.family == fam and d.id == tid for d in det.tags)


def detect(img, target, **kw):
    """``detect_image`` timed in CPU seconds (the machine is shared: wall time is not ours)."""
    t = time.process_time()
    det = detect_image(img, target, **kw)
    return det, (time.process_time() - t) * 1e3


#: Detections of each timed image: the machine is shared and its speed drifts, so each stage's
#: time is also reported as the per-image minimum over these repeats (the least disturbed run).
TIME_REPEATS = 3


def _timed_runs(img, target, stages_first, stages_best, **kw):
    best: dict = {}
    det = None
    for r in range(TIME_REPEATS):
        det = detect_image(img, target, **kw)
        for k, v in det.timings_ms.items():
            if r == 0:
                stages_first.setdefault(k, []).append(v)
            best[k] = min(best.get(k, np.inf), v)
    for k, v in best.items():
        stages_best.setdefault(k, []).append(v)
    return det


def bench_time(rng, n, out):
    tg = rune_tag("rune129", radius=50)
    first: dict[str, list] = {}
    best: dict[str, list] = {}
    for _ in range(n):
        rt = look_at_pose((0.0, 0.0, rng.uniform(380, 520)), tg.tags[0].center, np.radians(rng.uniform(0, 60)),
                          np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
        img, _ = render_view(tg, CAM, rt, Look(), rng)
        _timed_runs(img, tg, first, best, camera=CAM)
    med = lambda st: {k: float(np.median(v)) for k, v in st.items()}  # noqa: E731
    one, one_first = med(best), med(first)
    board = rune_board("rune129", sheet="A3", grid=(5, 2))
    first10: dict[str, list] = {}
    best10: dict[str, list] = {}
    rec = []
    for _ in range(max(3, n // 2)):
        rt = look_at_pose((0.0, 0.0, rng.uniform(430, 470)), np.array(board.sheet_size) / 2,
                          np.radians(rng.uniform(0, 25)), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(-5, 5)))
        img, tr = render_view(board, CAM, rt, Look(), rng)
        det = _timed_runs(img, board, first10, best10, camera=CAM)
        full = [i for i in range(len(board.tags)) if tr.dot_visible[board.dot_tag == i].mean() > 0.9]
        rec.append((len({d.tag_index for d in det.tags} & set(full)), len(full)))
    out["time"] = {"one_rune129_ms": one, "ten_rune129_ms": med(best10),
                   "one_rune129_single_run_ms": one_first, "ten_rune129_single_run_ms": med(first10),
                   "repeats": TIME_REPEATS, "n_images": n,
                   "ten_tags_recall": [int(sum(a for a, _ in rec)), int(sum(b for _, b in rec))]}


def bench_centres(rng, n, out):
    tg = rune_tag("rune129", radius=50)
    rows = {}
    for lo, hi in [(0, 20), (20, 40), (40, 60)]:
        e, ee = [], []
        for _ in range(n):
            rt = look_at_pose((0.0, 0.0, rng.uniform(380, 480)), tg.tags[0].center, np.radians(rng.uniform(lo, hi)),
                              np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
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
                rt = look_at_pose((0.0, 0.0, rng.uniform(380, 480)), tg.tags[0].center,
                                  np.radians(rng.uniform(0, 40)), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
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
            rt = look_at_pose((0.0, 0.0, z), tg.tags[0].center, np.radians(tilt), np.radians(rng.uniform(0, 180)),
                              np.radians(rng.uniform(0, 360)))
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
            rt = look_at_pose((0.0, 0.0, rng.uniform(400, 480)), tg.tags[0].center, np.radians(rng.uniform(0, 40)),
                              np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
            img, _ = render_view(tg, CAM, rt, Look(background="texture"), rng)
            for _ in range(n_false):  # false ellipses of dot-like sizes anywhere (paper Fig. 12)
                c = (int(rng.uniform(0, 1024)), int(rng.uniform(0, 768)))
                a = rng.uniform(2, 9)
                cv2.ellipse(img, c, (int(a), int(a * rng.uniform(0.4, 1))), rng.uniform(0, 180), 0, 360,
                            int(rng.uniform(0, 60)), -1, cv2.LINE_AA)
            det = detect_image(img, tg, camera=CAM)
            ok += correct(det, "rune129", tg.tags[0].id)
            times.append(det.timings_ms["total"])  # CPU ms (see main)
        rows[str(n_false)] = {"recall": ok / n, "median_ms": float(np.median(times))}
    out["clutter"] = rows


def bench_focal(rng, n, out):
    tg = rune_tag("rune129", radius=50)
    rows = {}
    for tilt in (10, 20, 30, 45, 60):
        ev, er, ok = [], [], 0
        for _ in range(n):
            rt = look_at_pose((0.0, 0.0, rng.uniform(380, 480)), tg.tags[0].center, np.radians(tilt),
                              np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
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
    """Stages 3-5 on exact conics of a whole 12-tag board (+ centre noise, dropped dots,
    clutter): every detection is checked dot by dot against the truth (image dot ``i < K``
    is board dot ``i``), so one trial checks up to 12 ids."""
    from runecal.detect.s06_planes import dot_planes
    from runecal.detect.s07_rings import RingParams, find_rings
    from runecal.detect.s08_decode_verify import TagVerifier
    cam = Camera(K=CAM.K, dist=[], size=CAM.size)
    boards = {f: rune_board(f, sheet="A3", grid=(4, 3)) for f in ("rune129", "rune43")}
    wrong = right = missed = misassigned = 0
    clutter_taken, clutter_dist = 0, []
    n_dots_checked = 0

    class E:
        pass

    for i in range(n):
        fam = "rune129" if i % 2 == 0 else "rune43"
        board = boards[fam]
        rt = look_at_pose((0.0, 0.0, rng.uniform(450, 700)), np.array(board.sheet_size) / 2,
                          np.radians(rng.uniform(0, 60)), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(-30, 30)))
        R, t = R_from_r(rt[:3]), rt[3:]
        K = len(board.dot_xyz)
        # exact pixel conics of every board dot (pinhole), centre noise ~0.05 px
        P = board.dot_xyz @ R.T + t
        Hs = cam.K @ np.stack([np.broadcast_to(R[:, 0], P.shape), np.broadcast_to(R[:, 1], P.shape), P], -1)
        Hi = np.linalg.inv(Hs)
        D = np.zeros((K, 3, 3))
        D[:, 0, 0] = D[:, 1, 1] = 1.0
        D[:, 2, 2] = -board.dot_radius ** 2
        C = np.swapaxes(Hi, 1, 2) @ D @ Hi
        T = np.tile(np.eye(3), (K, 1, 1))
        T[:, :2, 2] = rng.normal(0, 0.05, (K, 2))
        Ti = np.linalg.inv(T)
        C = np.swapaxes(Ti, 1, 2) @ C @ Ti
        keep = np.flatnonzero(rng.random(K) >= rng.uniform(0, 0.3))  # missing dots
        Cs = [C[keep]]
        u, v, a = rng.uniform(0, 1024, 60), rng.uniform(0, 768, 60), rng.uniform(2, 9, 60)  # clutter
        Z = np.zeros((60, 3, 3))
        Z[:, 0, 0] = Z[:, 1, 1] = 1.0
        Z[:, 0, 2] = Z[:, 2, 0] = -u
        Z[:, 1, 2] = Z[:, 2, 1] = -v
        Z[:, 2, 2] = u * u + v * v - a * a
        C = np.concatenate(Cs + [Z])
        truth = np.concatenate([keep, np.full(60, -1)])  # board dot of each image dot
        planes = dot_planes(C, cam)
        e = E()
        e.conic, e.center, e.residual = C, np.zeros((len(C), 2)), np.zeros(len(C))
        ii = (lambda x, H, tt, r: np.ones(len(x), bool))
        ver = TagVerifier(board, planes, e, cam, ii)
        found = find_rings(planes, [fam], ver, ii, RingParams(), max_tags={fam: len(board.tags)})
        got = set()
        for d in found:
            true_dot = truth[d.dot_index_image]
            tags_true = board.dot_tag[true_dot[true_dot >= 0]]
            major = np.bincount(tags_true).argmax() if len(tags_true) else -1
            if major == d.tag_index:
                right += 1
                got.add(d.tag_index)
            else:
                wrong += 1
            # a real dot given another dot's label is an error; a clutter circle taken for a
            # dropped dot sits where that dot would be (it is indistinguishable from it): counted
            # apart, with its distance to that dot's projection
            misassigned += int(((true_dot >= 0) & (true_dot != d.dot_index)).sum())
            cl = np.flatnonzero(true_dot < 0)
            if len(cl):
                cc = C[d.dot_index_image[cl]]
                ctr = np.linalg.solve(cc[:, :2, :2], -cc[:, :2, 2:])[..., 0]
                q = cam.project(board.dot_xyz[d.dot_index[cl]] @ R.T + t)
                clutter_taken += len(cl)
                clutter_dist += np.linalg.norm(ctr - q, axis=1).tolist()
            n_dots_checked += len(d)
        # a tag counts as missed only if enough of it was left to detect (>= 60% of its dots)
        for ti in range(len(board.tags)):
            if ti not in got and np.isin(np.flatnonzero(board.dot_tag == ti), keep).mean() >= 0.6:
                missed += 1
    out["wrong_ids"] = {"trials": n, "correct": right, "wrong": wrong, "missed": missed,
                        "dots_checked": n_dots_checked, "dots_misassigned": misassigned,
                        "clutter_taken_for_dropped_dots": clutter_taken,
                        "clutter_taken_max_dist_px": max(clutter_dist) if clutter_dist else None,
                        "rendered_runs": dict(TALLY)}


def report(out, path_md):
    o = out
    la0, la1 = o.get("load_average_start"), o.get("load_average")
    load = (f"1-min load average {la0[0]:.1f} at the start and {la1[0]:.1f} at the end"
            if la0 and la1 else "load unknown")
    L = []
    L.append("# Detection benchmark\n")
    L.append(f"runecal {o['runecal']}, seed {o['seed']}, {o['machine']}, {o['n']} images per rate "
             f"(every rate has >= 20 trials unless stated), {o['elapsed_s'] / 60:.1f} min. Regenerate with:\n")
    L.append(f"    {o['command']}\n")
    L.append(f"**Machine load caveat.** This run shared a 2-core machine with other engineers' jobs ({load}). "
             "Times are CPU time of the detector process (`time.process_time`, `cv2.setNumThreads(1)`), "
             "which other jobs inflate far less than wall time, but cache and frequency contention still "
             "inflate them, perhaps 1.5-2x; compare stages within this run, and rerun on a quiet machine "
             "for absolute figures.\n")
    L.append("Camera: built-in `small` (1024x768, f = 1100 px, k1 = -0.08); renderer `runecal.render` "
             "(Look defaults: blur 0.6 px, noise 2 grey levels) unless stated. Detector: `DetectParams()` defaults.\n")
    t = o["time"]
    reps = t.get("repeats", 1)
    L.append("## Time per image (median CPU ms)\n")
    if reps > 1:
        L.append(f"Each image is detected {reps} times in a row; the first rows take, per image, the least "
                 f"CPU time of the {reps} for each stage (the run least disturbed by the shared machine), the "
                 "'single run' rows the first detection only; both are medians over the images.\n")
    L.append("| case | total | ellipses (1-2) | planes | rings (3) | tags (5) | pose | centers (6) | stages 3-5 + pose + planes | target | original / paper |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|")
    cases = [("one RUNE-129", "one_rune129_ms", "total <= 10; 3-5+pose+planes <= 4",
              "original C++ 360-380; paper 15 (RUNE-43, 1 tag) to 180 (RUNE-129, 10 tags), Core2 2 GHz"),
             ("ten RUNE-129", "ten_rune129_ms", "total <= 40; 3-5+pose+planes <= 15",
              "paper ~180 (RUNE-129, 10 tags, Fig. 12)")]
    if reps > 1:
        cases += [(f"{name}, single run", key.replace("_ms", "_single_run_ms"), tgt, ref)
                  for name, key, tgt, ref in cases]
    for name, key, tgt, ref in cases:
        x = t[key]
        mine = sum(x.get(k, 0) for k in ("planes", "rings", "tags", "pose"))
        L.append(f"| {name} | {x.get('total', 0):.1f} | {x.get('ellipses', 0):.1f} | {x.get('planes', 0):.1f} | "
                 f"{x.get('rings', 0):.1f} | {x.get('tags', 0):.1f} | {x.get('pose', 0):.1f} | "
                 f"{x.get('centers', 0):.1f} | {mine:.1f} | {tgt} | {ref} |")
    L.append(f"\nTen-tag board recall (tags > 90% visible): {t['ten_tags_recall'][0]}/{t['ten_tags_recall'][1]}. "
             "Stage 2's edge-model fit runs in the compiled kernel when it is built (`runecal/_native/_edgefit.c`, reports/edgefit.md; `RUNECAL_NATIVE=0` for numpy).\n")
    L.append("## Dot-centre error vs the true projected centre (blur 0.6 px, noise 2)\n")
    L.append("| tilt (deg) | RMS bias-corrected `xy` (px) | RMS ellipse centre (px) | max `xy` (px) | dots | target | anchors |")
    L.append("|---|---|---|---|---|---|---|")
    for k, r in o["centres"].items():
        L.append(f"| {k} | {r['rms_corrected_px']:.4f} | {r['rms_ellipse_px']:.4f} | {r['max_corrected_px']:.3f} | "
                 f"{r['n_dots']} | <= 0.015 | original ellipse centres 0.06-0.10 mean; OpenCV chessboard 0.04, circle grid 0.064 |")
    L.append("\n## Occlusion (paper Table 2 protocol: fraction of one tag's dots hidden by a wedge occluder; recognition rate)\n")
    L.append(f"| family | 0 | 0.1 | 0.2 | 0.5 | 0.7 | trials per cell | target | paper (Table 2) |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for fam, tgt, ref in (("rune129", "100% to 0.5, >= 90% at 0.7", "100 / 100 / 100 / 100 / 67"),
                          ("rune43", ">= 95% at 0.1, >= 80% at 0.2", "100 / 69 / 40 / 0 / 0")):
        vals = " | ".join(f"{100 * o['occlusion'][f'{fam}@{f:.1f}']:.0f}%" for f in (0.0, 0.1, 0.2, 0.5, 0.7))
        L.append(f"| {fam} | {vals} | {o['n']} | {tgt} | {ref} |")
    L.append("\n## Size (outer-ring minor axis, px; RUNE-129 recognition)\n")
    L.append("| minor axis px | " + " | ".join(o["size"]) + " | target | paper |")
    L.append("|---" * (len(o["size"]) + 3) + "|")
    L.append("| recognised | " + " | ".join(f"{100 * v:.0f}%" for v in o["size"].values())
             + " | 100% down to 100 px | 100% down to ~130 px |")
    L.append("\n## Clutter (false ellipses drawn over a textured scene; paper Fig. 12)\n")
    L.append("| false ellipses | recall | median total CPU ms | paper (Fig. 12) |")
    L.append("|---|---|---|---|")
    for k, r in o["clutter"].items():
        L.append(f"| {k} | {100 * r['recall']:.0f}% | {r['median_ms']:.1f} | time grows with false ellipses; recognition kept |")
    L.append("\n## Uncalibrated (no camera): focal estimate, median |f/f_true - 1|\n")
    L.append("| tilt (deg) | vote (sec. 2.2) | views with a vote | refined from homography | recall | paper |")
    L.append("|---|---|---|---|---|---|")
    for k, r in o["focal"].items():
        v = "-" if r["vote_median_rel_err"] is None else f"{100 * r['vote_median_rel_err']:.1f}%"
        rf = "-" if r["refined_median_rel_err"] is None else f"{100 * r['refined_median_rel_err']:.2f}%"
        L.append(f"| {k} | {v} | {r['vote_n']} | {rf} | {100 * r['recall']:.0f}% | \"a raw estimation ... good enough\" (Fig. 5), no numbers |")
    p = o["photos"]
    w = o["wrong_ids"]
    rr = w["rendered_runs"]
    total = w["correct"] + w["wrong"] + rr["right"] + rr["wrong"]
    L.append("\n## False positives and wrong ids\n")
    L.append("| check | ours | target | paper / anchor |")
    L.append("|---|---|---|---|")
    L.append(f"| tags found in scikit-image's bundled photos | {p['detections']} in {p['images']} images x "
             f"{p['targets_per_image']} targets | 0 | paper: no false positives reported; AprilTag 3 reports per-family rates |")
    L.append(f"| wrong ids, all synthetic detections | {w['wrong'] + rr['wrong']} in {total} | 0 in >= 10,000 | "
             f"paper: \"no completely wrong calibrations due to mis-detections\" (sec. 3.5) |")
    L.append(f"| - dedicated run: whole 12-tag boards, stages 3-5 on exact conics | {w['wrong']} wrong in "
             f"{w['correct'] + w['wrong']} detections ({w['trials']} boards; {w['missed']} tags with >= 60% of their "
             f"dots present missed) | 0 | - |")
    L.append(f"| - real dots given another dot's label in that run | {w['dots_misassigned']} of {w['dots_checked']} | 0 | - |")
    if "clutter_taken_for_dropped_dots" in w:
        dmax = w["clutter_taken_max_dist_px"]
        L.append(f"| - clutter circles taken for a dropped dot (each within "
                 f"{'-' if dmax is None else f'{dmax:.2f}'} px of where that dot would be) | "
                 f"{w['clutter_taken_for_dropped_dots']} | - | 60 random clutter circles per image: one that lands "
                 "within the slot tolerance of a dropped dot is read as that dot (a real blob there would be too); "
                 "not a wrong label, but an error of that many px for the calibration's robust stage to reject |")
    L.append(f"| - every tag detected in the rendered occlusion / size / clutter / focal runs | {rr['wrong']} wrong in "
             f"{rr['right'] + rr['wrong']} | 0 | - |")
    L.append("\nDedicated run: each trial projects a whole A3 board of 12 tags (alternately RUNE-129 and RUNE-43) at "
             "450-700 mm, 0-60 deg tilt, as exact pixel conics with 0.05 px centre noise, 0-30% of the dots dropped "
             "at random (for RUNE-43 these are errors, not erasures: beyond 6 the tag is rightly missed) and 60 "
             "clutter circles; every detection is checked dot by dot against the truth.\n")
    Path(path_md).write_text("\n".join(L) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--n", type=int, default=20, help="images per table cell (>= 20 for rates)")
    ap.add_argument("--n-ids", type=int, default=1000,
                    help="wrong-id trials (whole 12-tag boards: ~11 detections each)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "reports" / "detection"))
    a = ap.parse_args(argv)
    n = 3 if a.quick else a.n
    n_ids = 30 if a.quick else a.n_ids
    rng = np.random.default_rng(a.seed)
    import cv2

    cv2.setNumThreads(1)
    _pipeline._clock = time.process_time  # stage times in CPU ms: the machine is shared
    out = {"runecal": __version__, "seed": a.seed, "n": n, "n_ids": n_ids,
           "machine": f"{platform.machine()} {platform.python_version()}",
           "command": ".venv/bin/python scripts/bench_detect.py " + " ".join(argv or sys.argv[1:]),
           "params": DetectParams().to_dict(),
           "load_average_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}
    t0 = time.perf_counter()
    for name, fn in (("time", lambda: bench_time(rng, n, out)), ("centres", lambda: bench_centres(rng, n, out)),
                     ("occlusion", lambda: bench_occlusion(rng, n, out)), ("size", lambda: bench_size(rng, n, out)),
                     ("clutter", lambda: bench_clutter(rng, n, out)),
                     ("focal", lambda: bench_focal(rng, n, out)), ("photos", lambda: bench_photos(out)),
                     ("wrong_ids", lambda: bench_wrong_ids(rng, n_ids, out))):
        t = time.perf_counter()
        fn()
        print(f"{name}: {time.perf_counter() - t:.1f} s", file=sys.stderr)
    out["elapsed_s"] = time.perf_counter() - t0
    out["load_average"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out + ".json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    report(out, a.out + ".md")
    print(Path(a.out + ".md").read_text())


if __name__ == "__main__":
    main()
