"""Benchmark of the stereo rig calibration on rendered rigs with known truth.

    .venv/bin/python scripts/bench_stereo.py [--quick] [--pairs 20] [--noise 2] [--seed 0] [--out reports]
        -> reports/stereo.md, reports/stereo.json, reports/stereo/*.png

Experiment A (rig accuracy). A rig of two 1280x960 cameras (left: builtin ``mild``; right: a
slightly different lens), ``sample_stereo_rig(120 mm, vergence 2 deg, jitter)``; ``--pairs``
board poses from ``sample_stereo_poses`` (10 % deliberately partly out of frame); every pose
rendered by ``runecal.render`` (``Look(noise_sigma=--noise)``) twice:

- RUNE: the A4 3x2 RUNE-129 board (``rune_board()``, 447 dots); dots from
  ``runecal.detect.detect_image`` (no camera given); per-camera intrinsics by the mono stage
  (``runecal.calibrate.calibrate``, opencv5), then ``runecal.stereo.calibrate_rig``.
- chessboard: a 9x6-corner, 25 mm chessboard (``chessboard()``) at the same poses; corners from
  ``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` (11x11 window); per-camera
  ``cv2.calibrateCamera`` then ``cv2.stereoCalibrate(CALIB_USE_INTRINSIC_GUESS)`` on the pairs
  where both cameras found the board (OpenCV's chessboard stereo calibration). The same
  corners are also given to ``calibrate_rig`` (solver comparison on identical data).

Figures against the truth: baseline-length error (mm and %), relative-rotation error (the
angle of ``R_est R_true^T``, degrees), epipolar RMS in the calibration images (dots seen by
both cameras), and epipolar RMS against the truth (noise-free projections of 2000 random
points 400-1500 mm in front of the rig, measured with the estimated calibration).

Two RUNE rows: with every dot the runecal detector finds (when it finds at least 15 % of the
visible dots; it was being written concurrently), and idealised: every visible dot at its true
projected centre plus Gaussian noise of ``--fallback-sigma`` px per coordinate (the
corrected-centre RMS of reports/ellipses.md at noise 2), i.e. what the rig solve gives once
the detector delivers all dots at that accuracy. The report says which is which.

Experiment B (the paper's Fig. 9). Two RUNE-129 tags (R = 14 mm, 30 mm across) rigidly 50 mm
apart (``rune_board(sheet=(110, 60), grid=(2, 1), radius=14)``) moved 230-320 mm in front of the
rig, tilted 0-65 deg (dots of a pair where the detector finds less than half: truth + noise). Their centre distance is measured by each camera alone (per-tag PnP with
the calibrated camera, ``SOLVEPNP_IPPE`` + iterative refinement) and by the calibrated rig
(triangulate each tag's dots seen by both cameras, fit the tag model rigidly, distance of the
centres), as a function of the angle between the first tag's normal and the left optical axis;
and (Fig. 9 right) the first tag's rotation about its normal, mono vs stereo.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from runecal import __version__  # noqa: E402
from runecal.camera import Camera, R_from_r, builtin_camera, transform_points  # noqa: E402
from runecal.stereo import (RigObservations, RigParams, calibrate_rig, compose_rt, epipolar_distances,  # noqa: E402
                            fit_rigid, rotation_angle_deg, triangulate)
from runecal.testing.baselines import opencv_stereo_calibrate  # noqa: E402


_CACHE: dict = {"dir": None, "n": 0, "seed": 0}


def render_cached(target, camera, rt, look, rng):
    """``render_view`` with its own generator per image, ``default_rng([seed, 7, k])`` for the
    k-th image, so that the images do not depend on anything else drawn; memoised on disk in
    ``--cache`` (re-runs with the same arguments skip rendering). ``rng`` is not used."""
    import pickle

    from runecal.render import render_view

    k = _CACHE["n"]
    _CACHE["n"] += 1
    d = _CACHE["dir"]
    if d is not None:
        p = Path(d) / f"img_{k:04d}.pkl"
        key = (target.name, camera.name, tuple(np.round(camera.K.ravel(), 9)), repr(look))
        if p.is_file():
            saved = pickle.loads(p.read_bytes())
            img, truth, rt_saved = saved[:3]
            if np.allclose(rt_saved, rt) and (len(saved) == 3 or saved[3] == key):
                return img, truth
    img, truth = render_view(target, camera, rt, look, np.random.default_rng([_CACHE["seed"], 7, k]))
    if d is not None:
        Path(d).mkdir(parents=True, exist_ok=True)
        p.write_bytes(pickle.dumps((img, truth, np.asarray(rt),
                                    (target.name, camera.name, tuple(np.round(camera.K.ravel(), 9)), repr(look)))))
    return img, truth


def right_camera() -> Camera:
    return Camera(K=np.array([[1008.0, 0, 636.4], [0, 1006.5, 483.2], [0, 0, 1]]),
                  dist=np.array([-0.11, 0.06, 0.0003, 0.0002, 0.0]), size=(1280, 960), name="bench-right")


# ------------------------------------------------------------------------------------------
# Observations from rendered images
# ------------------------------------------------------------------------------------------

def rune_views(images, truths, target, fallback_sigma, rng, min_fraction=0.5):
    """Detected dots per image, or truth + noise when the detector finds < ``min_fraction`` of the dots.

    Returns
    -------
    views : list of ((N_i,) int, (N_i, 2) float)
    info : dict (``mode`` is ``"detector"`` or a description of the fallback)
    """
    from runecal.detect import detect_image

    out, found, visible, errs = [], 0, 0, []
    t0 = time.perf_counter()
    for img, tr in zip(images, truths):
        det = detect_image(img, target)
        visible += int(tr.dot_visible.sum())
        if det and det.board is not None and len(det.board):
            idx, xy = det.board.point_index, det.board.xy
            found += len(idx)
            e = xy - tr.dot_xy[idx]
            errs.append(e[np.all(np.isfinite(e), axis=1)])
            out.append((idx, xy))
        else:
            out.append((np.zeros(0, int), np.zeros((0, 2))))
    e = np.concatenate(errs) if errs else np.zeros((0, 2))
    info = {"detector_found": found, "visible": visible, "detect_s": time.perf_counter() - t0,
            "detector_rms_per_point_px": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if len(e) else None,
            "mode": "detector"}
    if found < min_fraction * visible:
        out = ideal_views(truths, fallback_sigma, rng)
        info["mode"] = f"fallback: truth + N(0, {fallback_sigma} px) per coordinate (detector found {found}/{visible})"
    return out, info


def ideal_views(truths, sigma, rng):
    """Every visible dot at its true projected centre plus Gaussian noise (per coordinate)."""
    out = []
    for tr in truths:
        idx = np.flatnonzero(tr.dot_visible)
        out.append((idx, tr.dot_xy[idx] + rng.normal(0, sigma, (len(idx), 2))))
    return out


def chessboard_views(images, truths, target):
    import cv2

    cols, rows = target.corners_shape
    out = []
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    errs = []
    for img, tr in zip(images, truths):
        g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        ok, c = cv2.findChessboardCorners(g, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            out.append(None)
            continue
        c = cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit).reshape(-1, 2).astype(float)
        # OpenCV may report the grid from the opposite corner: fix the order with the truth
        # (ordering only; it does not change any corner's position)
        if np.nanmean(np.linalg.norm(c[::-1] - tr.corner_xy, axis=1)) < np.nanmean(np.linalg.norm(c - tr.corner_xy, axis=1)):
            c = c[::-1].copy()
        e = c - tr.corner_xy
        errs.append(e)
        out.append(c)
    e = np.concatenate(errs) if errs else np.zeros((0, 2))
    per_view = [float(np.sqrt(np.mean(np.sum(x**2, axis=1)))) for x in errs]
    return out, {"found": int(sum(o is not None for o in out)), "n_images": len(out),
                 "corner_rms_per_point_px": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if len(e) else None,
                 "corner_rms_per_view_px": per_view}


# ------------------------------------------------------------------------------------------
# Metrics
# ------------------------------------------------------------------------------------------

def test_points(cl, cr, rt_rl, rng, n=2000):
    p = np.c_[rng.uniform(-0.45, 0.45, n), rng.uniform(-0.35, 0.35, n), np.ones(n)] * rng.uniform(400, 1500, n)[:, None]
    p[:, 0] += 60
    ql = cl.project(p)
    qr = cr.project(transform_points(rt_rl, p))
    ok = np.all(np.isfinite(ql), 1) & np.all(np.isfinite(qr), 1)
    for q, c in ((ql, cl), (qr, cr)):
        ok &= (q[:, 0] > 0) & (q[:, 0] < c.size[0] - 1) & (q[:, 1] > 0) & (q[:, 1] < c.size[1] - 1)
    return ql[ok], qr[ok]


def metrics(cl_est, cr_est, rt_est, rt_true, tp):
    b_true = float(np.linalg.norm(rt_true[3:]))
    b = float(np.linalg.norm(rt_est[3:]))
    d = epipolar_distances(cl_est, cr_est, rt_est, *tp)
    return {"baseline_mm": b, "baseline_error_mm": b - b_true, "baseline_error_pct": 100 * (b - b_true) / b_true,
            "rotation_error_deg": rotation_angle_deg(R_from_r(rt_est[:3]), R_from_r(rt_true[:3])),
            "translation_error_mm": (np.asarray(rt_est[3:]) - rt_true[3:]).tolist(),
            "epipolar_rms_truth_px": float(np.sqrt(np.mean(d**2)))}


def rig_from_views(views_l, views_r, size_l, size_r, names):
    return RigObservations(point_index_left=tuple(v[0] for v in views_l), q_left=tuple(v[1] for v in views_l),
                           point_index_right=tuple(v[0] for v in views_r), q_right=tuple(v[1] for v in views_r),
                           size_left=size_l, size_right=size_r, names=names)


def mono_then_rig(obs: RigObservations, points):
    from runecal.calibrate import CalibrationParams, calibrate
    from runecal.observations import Observations

    cams = []
    for side in ("left", "right"):
        pi, q, size = obs.side(side)
        keep = [i for i in range(len(q)) if len(q[i]) >= 12]
        o = Observations(point_index=tuple(pi[i] for i in keep), q=tuple(q[i] for i in keep), image_size=size)
        cams.append(calibrate(o, points, CalibrationParams(model="opencv5")).camera)
    cl = cams[0].replace(extra={})
    cr = cams[1].replace(extra={})
    return calibrate_rig(obs, points, cl, cr, RigParams())


# ------------------------------------------------------------------------------------------
# Experiment A
# ------------------------------------------------------------------------------------------

def experiment_a(args, rng, figdir):
    import cv2

    from runecal.render import Look, sample_stereo_poses, sample_stereo_rig
    from runecal.targets.layout import chessboard, rune_board

    cl, cr = builtin_camera("mild"), right_camera()
    rt_rl = sample_stereo_rig(120.0, rng)
    rune = rune_board()
    cb = chessboard(inner=(9, 6), square=25.0)
    poses = sample_stereo_poses(cl, cr, rt_rl, rune, args.pairs, rng)
    look = Look(noise_sigma=args.noise)
    t0 = time.perf_counter()
    imgs = {"rune": ([], [], [], []), "cb": ([], [], [], [])}
    for pose in poses:
        for key, tgt in (("rune", rune), ("cb", cb)):
            il, tl = render_cached(tgt, cl, pose, look, rng)
            ir, tr = render_cached(tgt, cr, compose_rt(rt_rl, pose), look, rng)
            for lst, x in zip(imgs[key], (il, tl, ir, tr)):
                lst.append(x)
    t_render = time.perf_counter() - t0
    tp = test_points(cl, cr, rt_rl, rng)
    out = {"rig_truth": {"rt_right_left": rt_rl.tolist(), "baseline_mm": float(np.linalg.norm(rt_rl[3:]))},
           "cameras_truth": {"left": cl.to_dict(), "right": cr.to_dict()}, "poses": poses.tolist(),
           "render_s": t_render}

    # -- RUNE: with the detector's dots (any it finds), and idealised -----------------------
    il, tl, ir, tr = imgs["rune"]
    names = [f"pair{i:02d}" for i in range(len(poses))]
    # both cameras in one call; min_fraction 0.15: use the detector's dots whenever it works at all
    v, info = rune_views(il + ir, tl + tr, rune, args.fallback_sigma, rng, min_fraction=0.15)
    runs = {}
    if info["mode"] == "detector":
        runs["rune"] = rig_from_views(v[:len(il)], v[len(il):], cl.size, cr.size, names)
    runs["rune_ideal"] = rig_from_views(ideal_views(tl, args.fallback_sigma, rng),
                                        ideal_views(tr, args.fallback_sigma, rng), cl.size, cr.size, names)
    rig_est = None
    for key, obs in runs.items():
        t1 = time.perf_counter()
        res = mono_then_rig(obs, rune.points)
        t_solve = time.perf_counter() - t1
        m = metrics(res.camera_left, res.camera_right, res.rt_right_left, rt_rl, tp)
        m.update({"sigma_baseline_mm": res.sigma_baseline_mm, "sigma_rotation_deg": res.sigma_rotation_deg,
                  "epipolar_rms_px": res.epipolar_rms_px, "rms_per_point_px": res.rms_per_point_px,
                  "rms_per_coordinate_px": res.rms_per_coordinate_px, "pairs_used": int(res.pair_used.sum()),
                  "rejected_dots": res.rejected_dots, "solve_s": t_solve, "detection": info,
                  "dots_left": int(obs.counts()[:, 0].sum()), "dots_right": int(obs.counts()[:, 1].sum()),
                  "dots_common": int(sum(len(obs.common(i)[0]) for i in range(obs.n_pairs)))})
        out[key] = m
        if rig_est is None:
            rig_est = (res, obs)
    rune_res, rune_obs = rig_est

    # -- chessboard: OpenCV, and calibrate_rig on the same corners ------------------------------
    il, tl, ir, tr = imgs["cb"]
    cbl, info_cl = chessboard_views(il, tl, cb)
    cbr, info_cr = chessboard_views(ir, tr, cb)
    both = [v for v in range(len(poses)) if cbl[v] is not None and cbr[v] is not None]
    allidx = np.arange(len(cb.points))
    for key, prune in (("chessboard_opencv", False), ("chessboard_opencv_pruned", True)):
        st = opencv_stereo_calibrate(cb.corner_xyz, cbl, cbr, cl.size, cr.size, prune=prune,
                                     criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10))
        cam_l, cam_r, rt_cv = st.camera_left, st.camera_right, st.rt_right_left
        info = {"mono_rms_left": st.mono_rms_left_px, "mono_rms_right": st.mono_rms_right_px,
                "stereo_rms_per_point_px": st.rms_per_point_px, "n_pairs": len(st.pairs),
                "dropped_pairs": st.dropped_pairs}
        mc = metrics(cam_l, cam_r, rt_cv, rt_rl, tp)
        use = [v for v in both if v not in info["dropped_pairs"]]
        d = np.concatenate([epipolar_distances(cam_l, cam_r, rt_cv, cbl[v], cbr[v]) for v in use])
        mc.update(info)
        mc.update({"epipolar_rms_px": float(np.sqrt(np.mean(d**2))), "detection_left": info_cl,
                   "detection_right": info_cr})
        out[key] = mc
    vl = [(allidx, c) if c is not None else (np.zeros(0, int), np.zeros((0, 2))) for c in cbl]
    vr = [(allidx, c) if c is not None else (np.zeros(0, int), np.zeros((0, 2))) for c in cbr]
    obs_cb = rig_from_views(vl, vr, cl.size, cr.size, [f"pair{i:02d}" for i in range(len(poses))])
    res_cb = mono_then_rig(obs_cb, cb.points)
    mr = metrics(res_cb.camera_left, res_cb.camera_right, res_cb.rt_right_left, rt_rl, tp)
    mr.update({"sigma_baseline_mm": res_cb.sigma_baseline_mm, "sigma_rotation_deg": res_cb.sigma_rotation_deg,
               "epipolar_rms_px": res_cb.epipolar_rms_px, "rms_per_point_px": res_cb.rms_per_point_px,
               "pairs_used": int(res_cb.pair_used.sum())})
    out["chessboard_runecal_solver"] = mr

    # -- figure: rectified RUNE example pair -----------------------------------------------------
    from runecal.stereo import rectify
    from runecal.stereo.report import rectified_pair_image

    rect = rectify(rune_res.camera_left, rune_res.camera_right, rune_res.rt_right_left)
    v = int(np.argmax([len(rune_obs.common(i)[0]) for i in range(rune_obs.n_pairs)]))
    _, a, b = rune_obs.common(v)
    img = rectified_pair_image(imgs["rune"][0][v], imgs["rune"][2][v], rune_res.rig, rect, a, b)
    cv2.imwrite(str(figdir / "rectified_pair.png"), img[::2, ::2])
    out["fig9_rig_from"] = "rune" if "rune" in out else "rune_ideal"
    return out, (rune_res.camera_left, rune_res.camera_right, rune_res.rt_right_left)


# ------------------------------------------------------------------------------------------
# Experiment B: the paper's Fig. 9
# ------------------------------------------------------------------------------------------

def experiment_b(args, rng, rig_est, rig_true, figdir):
    import cv2

    from runecal.render import Look, look_at_pose
    from runecal.targets.layout import rune_board

    cl_t, cr_t, rt_t = rig_true
    cl, cr, rt_rl = rig_est
    tgt = rune_board(sheet=(110, 60), grid=(2, 1), radius=14, margin=5)
    centres = np.array([np.r_[t.center, 0.0] for t in tgt.tags])
    d_true = float(np.linalg.norm(centres[1] - centres[0]))
    look = Look(noise_sigma=args.noise)
    mid = centres.mean(axis=0)
    rows = []
    detector_used = 0
    for i in range(args.fig9_poses):
        tilt = np.radians(rng.uniform(0, 65))
        az = rng.uniform(0, 2 * np.pi)
        spin = rng.uniform(-np.pi, np.pi)
        z = rng.uniform(230, 320)
        c = np.r_[60 + rng.uniform(-30, 30), rng.uniform(-25, 25), z]
        pose = look_at_pose(c, mid, tilt, az, spin)
        il, tl = render_cached(tgt, cl_t, pose, look, rng)
        ir, tr = render_cached(tgt, cr_t, compose_rt(rt_t, pose), look, rng)
        (vl, vr), info = rune_views([il, ir], [tl, tr], tgt, args.fallback_sigma, rng)
        detector_used += 2 * int(info["mode"] == "detector")
        R = cv2.Rodrigues(np.asarray(pose[:3], float))[0]  # board -> left camera rotation
        row = {"angle_deg": float(np.degrees(np.arccos(abs(R[2, 2])))), "depth_mm": float(z),
               "mode": "detector" if info["mode"] == "detector" else "fallback"}
        cen = {}
        spin_est = {}
        for side, cam, (idx, q) in (("left", cl, vl), ("right", cr, vr)):
            for k in range(2):
                m = tgt.dot_tag[idx] == k
                if m.sum() < 8:
                    continue
                P = tgt.points[idx[m]]
                ok, r, t = cv2.solvePnP(P, q[m], cam.K, cam.dist, flags=cv2.SOLVEPNP_IPPE)
                ok, r, t = cv2.solvePnP(P, q[m], cam.K, cam.dist, r, t, useExtrinsicGuess=True,
                                        flags=cv2.SOLVEPNP_ITERATIVE)
                cen[(side, k)] = transform_points(np.r_[r.ravel(), t.ravel()], centres[k:k + 1])[0]
                if side == "left" and k == 0:
                    spin_est["mono"] = _spin(R_from_r(r.ravel()))
        for side in ("left", "right"):
            if (side, 0) in cen and (side, 1) in cen:
                row[f"{side}_mm"] = float(np.linalg.norm(cen[(side, 1)] - cen[(side, 0)]))
        common, ia, ib = np.intersect1d(vl[0], vr[0], return_indices=True)
        sc = []
        for k in range(2):
            m = tgt.dot_tag[common] == k
            if m.sum() < 8:
                break
            p = triangulate(cl, cr, rt_rl, vl[1][ia[m]], vr[1][ib[m]])
            rt = fit_rigid(tgt.points[common[m]], p)
            sc.append(transform_points(rt, centres[k:k + 1])[0])
            if k == 0:
                spin_est["stereo"] = _spin(R_from_r(rt[:3]))
        if len(sc) == 2:
            row["stereo_mm"] = float(np.linalg.norm(sc[1] - sc[0]))
        row["spin_true_deg"] = _spin(R)
        row.update({f"spin_{k}_deg": v for k, v in spin_est.items()})
        rows.append(row)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ax = axes[0]
    for key, col, lab in (("left_mm", "r", "left camera (PnP)"), ("right_mm", "g", "right camera (PnP)"),
                          ("stereo_mm", "b", "stereo (triangulation)")):
        for mode, fill in (("detector", col), ("fallback", "none")):
            pts = np.array([(r["angle_deg"], r[key]) for r in rows if key in r and r["mode"] == mode])
            if len(pts):
                ax.plot(pts[:, 0], pts[:, 1], "o", color=col, mfc=fill, ms=4,
                        label=lab + ("" if mode == "detector" else " (truth + noise)"))
    ax.axhline(d_true, color="k", lw=0.8, ls="--", label=f"true {d_true:.1f} mm")
    ax.set_xlabel("angle between tag normal and left optical axis (deg)")
    ax.set_ylabel("distance between tag centres (mm)")
    ax.legend(fontsize=8)
    ax.set_title("Fig. 9 left: two tags 50 mm apart")
    ax = axes[1]
    pts = np.array([(r["spin_stereo_deg"], r["spin_mono_deg"]) for r in rows if "spin_stereo_deg" in r and "spin_mono_deg" in r])
    if len(pts):
        ax.plot(pts[:, 0], pts[:, 1], "o", ms=4)
        lo, hi = pts.min(), pts.max()
        ax.plot([lo, hi], [lo, hi], "r-", lw=0.8)
    ax.set_xlabel("rotation about the normal, stereo (deg)")
    ax.set_ylabel("rotation about the normal, left camera PnP (deg)")
    ax.set_title("Fig. 9 right")
    fig.savefig(figdir / "fig9.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    summ = {}
    for key in ("left_mm", "right_mm", "stereo_mm"):
        e = np.array([r[key] - d_true for r in rows if key in r])
        a = np.array([r["angle_deg"] for r in rows if key in r])
        summ[key] = {"n": int(len(e)), "mean_error_mm": float(e.mean()) if len(e) else None,
                     "std_mm": float(e.std()) if len(e) else None,
                     "rms_error_mm": float(np.sqrt(np.mean(e**2))) if len(e) else None,
                     "rms_error_below_30deg_mm": float(np.sqrt(np.mean(e[a < 30] ** 2))) if (a < 30).any() else None,
                     "rms_error_above_30deg_mm": float(np.sqrt(np.mean(e[a >= 30] ** 2))) if (a >= 30).any() else None}
    ds = np.array([(r["spin_mono_deg"] - r["spin_stereo_deg"] + 180) % 360 - 180
                   for r in rows if "spin_stereo_deg" in r and "spin_mono_deg" in r])
    summ["spin_mono_minus_stereo_deg"] = {"mean": float(ds.mean()) if len(ds) else None,
                                          "std": float(ds.std()) if len(ds) else None}
    return {"true_distance_mm": d_true, "rows": rows, "summary": summ,
            "detector_images": detector_used, "images": 2 * args.fig9_poses}


def _spin(R: np.ndarray) -> float:
    """Rotation of the tag about its own normal (deg): the in-plane angle of its x axis."""
    x = R[:, 0]
    return float(np.degrees(np.arctan2(x[1], x[0])))


# ------------------------------------------------------------------------------------------

def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 pairs and 8 Fig. 9 poses")
    ap.add_argument("--pairs", type=int, default=20)
    ap.add_argument("--noise", type=float, default=2.0, help="image noise, grey levels")
    ap.add_argument("--fallback-sigma", type=float, default=0.02, help="px per coordinate (see the docstring)")
    ap.add_argument("--fig9-poses", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", default=None, help="folder to keep rendered images in (re-runs skip rendering)")
    ap.add_argument("--out", default=str(ROOT / "reports"))
    args = ap.parse_args()
    if args.quick:
        args.pairs, args.fig9_poses = 8, 8
    out = Path(args.out)
    figdir = out / "stereo"
    figdir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    _CACHE["dir"] = args.cache
    _CACHE["seed"] = args.seed
    t0 = time.perf_counter()
    a, rig_est = experiment_a(args, rng, figdir)
    cl, cr = builtin_camera("mild"), right_camera()
    rt_true = np.array(a["rig_truth"]["rt_right_left"])
    # Fig. 9 uses the rig calibrated in experiment A (RUNE)
    b = experiment_b(args, rng, rig_est, (cl, cr, rt_true), figdir)
    doc = {"runecal": __version__, "command": "python scripts/bench_stereo.py " + " ".join(sys.argv[1:]),
           "seed": args.seed, "parameters": vars(args), "python": platform.python_version(),
           "machine": platform.machine(), "total_s": time.perf_counter() - t0,
           "cpu_s": time.process_time(), "load_average": list(os.getloadavg()), "experiment_a": a,
           "experiment_b": b}
    from runecal.fileio import write_json, write_text

    write_json(out / "stereo.json", doc)
    write_text(out / "stereo.md", markdown(doc))
    print(markdown(doc))
    return 0


def markdown(doc) -> str:
    a, b = doc["experiment_a"], doc["experiment_b"]
    p = doc["parameters"]
    R = a.get("rune")
    I, C, S = a["rune_ideal"], a["chessboard_opencv"], a["chessboard_runecal_solver"]
    L = [f"# Stereo rig calibration: accuracy on rendered rigs", "",
         f"runecal {doc['runecal']}; regenerate with `.venv/bin/python scripts/bench_stereo.py"
         f"{' --quick' if p['quick'] else ''}` (seed {doc['seed']}; also writes `reports/stereo.json` and "
         f"`reports/stereo/*.png`; `--cache DIR` keeps the rendered images for re-runs); {doc['total_s']:.0f} s wall, "
         f"{doc.get('cpu_s', float('nan')):.0f} s CPU on this shared machine (load average "
         f"{', '.join(f'{x:.1f}' for x in doc.get('load_average', []))}; rendering dominates).", "",
         f"Rig: left builtin `mild`, right a slightly different 1280x960 lens; true baseline "
         f"{a['rig_truth']['baseline_mm']:.3f} mm (`sample_stereo_rig(120)`, 2 deg vergence + jitter). "
         f"{p['pairs']} pairs from `sample_stereo_poses`, rendered with noise {p['noise']} grey levels.", "",
         f"RUNE dots: the runecal detector (no camera given) found {I['detection']['detector_found']} of "
         f"{I['detection']['visible']} visible dots"
         + (f", error vs truth {I['detection']['detector_rms_per_point_px']:.4f} px per point"
            if I['detection']['detector_rms_per_point_px'] is not None else "")
         + (f"; every dot it found is used (left {R['dots_left']}, right {R['dots_right']}, seen by both "
            f"{R['dots_common']}: every dot seen by either camera enters the solve)." if R else
            "; too few for a calibration, so only the idealised row is given.")
         + f" The idealised row uses every visible dot at its true centre + N(0, {p['fallback_sigma']} px) per "
         "coordinate (the bias-corrected centre RMS of reports/ellipses.md at noise 2): what the rig solve gives "
         "once the detector delivers all dots at that accuracy.", "",
         "| method | pairs | baseline error mm | baseline error % | rotation error deg | epipolar RMS px (calib. images) | epipolar RMS px (truth points) | sigma baseline mm | sigma rotation deg |",
         "|---|---|---|---|---|---|---|---|---|"]

    def f(x, n=4):
        return "-" if x is None else f"{x:.{n}f}"

    for lab, X in (("RUNE, runecal detector + mono + joint rig", R), ("RUNE idealised dots, mono + joint rig", I)):
        if X is None:
            continue
        L.append(f"| {lab} | {X['pairs_used']} | {X['baseline_error_mm']:+.4f} | "
                 f"{X['baseline_error_pct']:+.4f} | {X['rotation_error_deg']:.5f} | {X['epipolar_rms_px']:.4f} | "
                 f"{X['epipolar_rms_truth_px']:.4f} | {X['sigma_baseline_mm']:.4f} | {X['sigma_rotation_deg']:.5f} |")
    CP = a["chessboard_opencv_pruned"]
    for lab, X in (("chessboard, OpenCV calibrateCamera + stereoCalibrate", C),
                   ("chessboard, OpenCV, pairs with per-view RMS > 3x median dropped", CP)):
        L.append(f"| {lab} | {X['n_pairs']} | {X['baseline_error_mm']:+.4f} | "
                 f"{X['baseline_error_pct']:+.4f} | {X['rotation_error_deg']:.5f} | {X['epipolar_rms_px']:.4f} | "
                 f"{X['epipolar_rms_truth_px']:.4f} | - | - |")
    L.append(f"| chessboard corners, runecal solver | {S['pairs_used']} | {S['baseline_error_mm']:+.4f} | "
             f"{S['baseline_error_pct']:+.4f} | {S['rotation_error_deg']:.5f} | {S['epipolar_rms_px']:.4f} | "
             f"{S['epipolar_rms_truth_px']:.4f} | {S['sigma_baseline_mm']:.4f} | {S['sigma_rotation_deg']:.5f} |")
    L.append("")
    for lab, X in (("detector", R), ("idealised", I)):
        if X is None:
            continue
        ok_b = abs(X["baseline_error_pct"]) <= 0.05
        ok_r = X["rotation_error_deg"] <= 0.005
        better = all(abs(X["baseline_error_mm"]) < abs(Y["baseline_error_mm"])
                     and X["rotation_error_deg"] < Y["rotation_error_deg"] for Y in (C, CP))
        L.append(f"Targets, RUNE {lab} (noise 2, 20 pairs): baseline error <= 0.05 %: **{'met' if ok_b else 'NOT met'}**; "
                 f"rotation error <= 0.005 deg: **{'met' if ok_r else 'NOT met'}**; better than both OpenCV chessboard rows on both: "
                 f"**{'yes' if better else 'no'}**; reprojection RMS {X['rms_per_point_px']:.4f} px per point = "
                 f"{X['rms_per_coordinate_px']:.4f} px per coordinate.  ")
    L += ["", "One seed: an error within ~2 sigma of zero is what to expect; the sigma columns give the expected size.", "",
          f"Chessboard stereoCalibrate RMS {C['stereo_rms_per_point_px']:.4f} px per point (OpenCV's; "
          f"{CP['stereo_rms_per_point_px']:.4f} after dropping pairs {CP['dropped_pairs']}). "
          f"Chessboard corner RMS per view vs truth, right camera: "
          + ", ".join(f"{x:.3f}" for x in C['detection_right']['corner_rms_per_view_px']) + " px. "
          f"Chessboard corner error vs truth: left {f(C['detection_left']['corner_rms_per_point_px'])}, right "
          f"{f(C['detection_right']['corner_rms_per_point_px'])} px per point "
          f"({C['detection_left']['found']}/{C['detection_left']['n_images']} and "
          f"{C['detection_right']['found']}/{C['detection_right']['n_images']} boards found).", "",
          "Epipolar RMS: distance of a point to the epipolar line of its match, both images, distortion removed; "
          "'truth points' are noise-free projections of random 3D points 400-1500 mm away.", "",
          "![rectified pair](stereo/rectified_pair.png)", "",
          "## Fig. 9: two RUNE-129 tags rigidly 50 mm apart", "",
          f"{b['images']} images, {b['detector_images']} with detector dots (where the detector found less than half "
          f"of a pair's dots: truth + N(0, {p['fallback_sigma']} px)). True centre distance {b['true_distance_mm']:.3f} mm; "
          f"tags 230-320 mm away, 0-65 deg tilt; the rig and cameras are those calibrated above "
          f"({'with the detector' if a['fig9_rig_from'] == 'rune' else 'idealised dots'}). A missing measurement: "
          "a tag with fewer than 8 dots in that camera (PnP) or in both (stereo).", "",
          "| measured by | n | mean error mm | std mm | RMS error mm | RMS < 30 deg | RMS >= 30 deg |", "|---|---|---|---|---|---|---|"]
    for key, lab in (("left_mm", "left camera, PnP per tag"), ("right_mm", "right camera, PnP per tag"),
                     ("stereo_mm", "rig, triangulation + rigid fit")):
        s = b["summary"][key]
        L.append(f"| {lab} | {s['n']} | {f(s['mean_error_mm'])} | {f(s['std_mm'])} | {f(s['rms_error_mm'])} | "
                 f"{f(s['rms_error_below_30deg_mm'])} | {f(s['rms_error_above_30deg_mm'])} |")
    sp = b["summary"]["spin_mono_minus_stereo_deg"]
    L += ["", f"Rotation about the tag normal, left-camera PnP minus stereo: mean {f(sp['mean'])} deg, std "
          f"{f(sp['std'])} deg (Fig. 9 right: no bias expected).", "", "![fig9](stereo/fig9.png)", ""]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
