"""Benchmark of the N-camera rig calibration on rendered rigs with known truth.

    .venv/bin/python scripts/bench_rig.py [--quick] [--seeds 2] [--ideal-seeds 25] [--noise 2] [--cache DIR]
        -> reports/rig.md, reports/rig.json

Two rigs of 800x600 cameras (f ~ 700 px, mild barrel distortion, each lens slightly
different), cameras in a row 130 mm apart and turned outwards so that the outer cameras do
not overlap:

- ``3cam``: cameras 0 1 2, yaw -20/0/+20 deg; frames aimed at cameras (0, 1) or (1, 2). Cameras
  0 and 2 never see the board in the same frame (a pose is redrawn until one of them sees no
  dot at all): the pair (0, 2) is bridged through camera 1.
- ``4cam``: cameras 0 1 2 3, yaw -22.5/-7.5/+7.5/+22.5 deg; frames aimed at (0, 1), (1, 2), (2, 3),
  (0, 1, 2) and (1, 2, 3); cameras 0 and 3 never share a frame: the pair (0, 3) is bridged.

Each seed draws new board poses (the A4 3x2 RUNE-129 board, 350-600 mm away, tilted up to
35 deg) and renders every view a camera sees at least one dot of (``runecal.render``,
``Look(noise_sigma=--noise)``); a camera that sees nothing takes no picture. Dots from
``runecal.detect.detect_image`` (no camera given); per-camera intrinsics by the mono stage
(``runecal.calibrate.calibrate``, opencv5); then

- joint: ``runecal.rig.calibrate_multi_rig`` over every dot of every camera (reference cam0);
- Kalibr-style chaining: ``runecal.stereo.calibrate_rig`` on each adjacent pair of the chain
  (cam0-cam1, cam1-cam2, ...), composed along the chain; each link on the frames either camera
  saw (as ``runecal stereo`` would use two folders), and again on the frames both saw (a
  classic two-camera calibration per link).

Figures against the truth: per camera, the error of ``rt_cam_ref`` (translation per axis, mm;
rotation-error angle, deg) with the predicted 1-sigma; the normalised errors ``e / sigma``
pooled over seeds, axes and cameras (their RMS is 1 when the sigmas are right); and the
bridged pair's error, joint vs chained.

Idealised runs (``--ideal-seeds``): the same rigs and pose sampler, every visible dot at its
true projected centre + Gaussian noise of the detector's measured per-coordinate error (from
the rendered runs), no rendering, solves started from the true intrinsics: many seeds, so the
spread-vs-sigma ratio per quantity is measured to ~15 %.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small dense solves: threads only contend on a shared machine

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from runecal import __version__  # noqa: E402
from runecal.camera import Camera, R_from_r, compose_rt, invert_rt, r_from_R, transform_points  # noqa: E402
from runecal.rig import FrameObservations, MultiRigParams, calibrate_multi_rig  # noqa: E402
from runecal.stereo import RigObservations, RigParams, calibrate_rig  # noqa: E402


# ------------------------------------------------------------------------------------------
# Rigs and poses
# ------------------------------------------------------------------------------------------

def _Ry(deg: float) -> np.ndarray:
    return R_from_r(np.array([0.0, np.radians(deg), 0.0]))


def make_rig(kind: str):
    """Cameras, true ``rt_cam_ref`` (C, 6), frame groups, the bridged pair and the chain order."""
    base = [(700.0, 701.5, 399.5, 299.5, -0.10), (706.0, 705.0, 402.0, 297.0, -0.12),
            (695.0, 696.5, 396.0, 302.5, -0.09), (702.0, 700.0, 401.0, 300.5, -0.11)]
    if kind == "3cam":
        yaws, groups, bridged = [-20.0, 0.0, 20.0], [(0, 1), (1, 2)], (0, 2)
    elif kind == "4cam":
        yaws, groups, bridged = [-22.5, -7.5, 7.5, 22.5], [(0, 1), (1, 2), (2, 3), (0, 1, 2), (1, 2, 3)], (0, 3)
    else:
        raise ValueError(kind)
    cams, rts = [], []
    jit = np.random.default_rng(12345)
    for c, yaw in enumerate(yaws):
        fx, fy, cx, cy, k1 = base[c]
        cams.append(Camera(K=np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]),
                           dist=np.array([k1, 0.04, 0.0002 * (c - 1), -0.0001 * c, 0.0]), size=(800, 600),
                           name=f"cam{c}"))
        R_w_c = _Ry(yaw) @ R_from_r(np.radians(0.5) * jit.uniform(-1, 1, 3))
        centre = np.array([130.0 * c, 2.0 * jit.uniform(-1, 1), 2.0 * jit.uniform(-1, 1)])
        R_c_w = R_w_c.T
        rts.append(np.r_[r_from_R(R_c_w), -R_c_w @ centre])  # world (rig) frame -> camera
    # cam0 is the reference: rt_cam_ref = rt_cam_world o rt_world_cam0
    rt_w0 = invert_rt(rts[0])
    rt_cam_ref = np.array([np.zeros(6)] + [compose_rt(rt, rt_w0) for rt in rts[1:]])
    return cams, rt_cam_ref, groups, bridged, list(range(len(cams)))


def visible_fraction(cam: Camera, rt_cam_board: np.ndarray, pts: np.ndarray, margin_px: float = 4.0) -> float:
    p = transform_points(rt_cam_board, pts)
    ok = p[:, 2] > 1.0
    q = np.full((len(pts), 2), np.nan)
    q[ok] = cam.project(p[ok])
    w, h = cam.size
    with np.errstate(invalid="ignore"):
        ok &= np.all(np.isfinite(q), axis=1) & (q[:, 0] >= margin_px - 0.5) & (q[:, 0] <= w - 0.5 - margin_px)
        ok &= (q[:, 1] >= margin_px - 0.5) & (q[:, 1] <= h - 0.5 - margin_px)
    return float(ok.mean())


def sample_frames(cams, rt_cam_ref, groups, bridged, target, n_frames, rng):
    """(F, 6) board -> cam0 poses, each seen well by its group's cameras and never by both bridged cameras."""
    pts = target.points
    c_board = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    centres = [-R_from_r(rt[:3]).T @ rt[3:] for rt in rt_cam_ref]
    axes = [R_from_r(rt[:3]).T @ np.array([0.0, 0.0, 1.0]) for rt in rt_cam_ref]
    out, group_of = [], []
    for k in range(n_frames):
        g = groups[k % len(groups)]
        a = np.mean([axes[c] for c in g], axis=0)
        a /= np.linalg.norm(a)
        origin = np.mean([centres[c] for c in g], axis=0)
        for _ in range(1000):
            z = rng.uniform(350.0, 600.0)
            P = origin + z * a + np.array([rng.uniform(-0.12, 0.12) * z, rng.uniform(-0.1, 0.1) * z, 0.0])
            xb = np.cross([0.0, 1.0, 0.0], a)
            xb /= np.linalg.norm(xb)
            R_face = np.c_[xb, np.cross(a, xb), a]
            tilt_axis = np.r_[np.cos(az := rng.uniform(0, 2 * np.pi)), np.sin(az), 0.0]
            R = R_face @ R_from_r(tilt_axis * np.radians(rng.uniform(5, 35))) @ R_from_r([0, 0, rng.uniform(-np.pi, np.pi)])
            rt = np.r_[r_from_R(R), P - R @ c_board]
            fr = [visible_fraction(cam, compose_rt(rt_cam_ref[c], rt), pts, margin_px=-2.0)
                  for c, cam in enumerate(cams)]
            if min(fr[c] for c in g) >= 0.35 and min(fr[bridged[0]], fr[bridged[1]]) == 0.0:
                out.append(rt)
                group_of.append(g)
                break
        else:
            raise RuntimeError(f"no pose found for group {g}")
    return np.array(out), group_of


# ------------------------------------------------------------------------------------------
# Observations
# ------------------------------------------------------------------------------------------

def render_observations(cams, rt_cam_ref, target, poses, look, seed, cache):
    """Render and detect every view a camera sees; returns FrameObservations and detector stats."""
    import pickle

    from runecal.detect import detect_image
    from runecal.render import render_view

    F, C = len(poses), len(cams)
    PI = [[np.zeros(0, int)] * C for _ in range(F)]
    Q = [[np.zeros((0, 2))] * C for _ in range(F)]
    errs, found, visible, n_img, n_cached = [], 0, 0, 0, 0
    for f, rt in enumerate(poses):
        for c, cam in enumerate(cams):
            rt_cb = compose_rt(rt_cam_ref[c], rt)
            if visible_fraction(cam, rt_cb, target.points, margin_px=-2.0) == 0.0:
                continue  # this camera takes no picture of the frame
            key = None
            if cache:
                key = Path(cache) / f"s{seed}_{C}cam_f{f:03d}_c{c}.pkl"
            if key is not None and key.is_file():
                saved = pickle.loads(key.read_bytes())
                if np.allclose(saved["rt"], rt_cb):
                    idx, xy, tv, txy = saved["idx"], saved["xy"], saved["tv"], saved["txy"]
                    n_cached += 1
                else:
                    key.unlink()
            if key is None or not key.is_file():
                img, truth = render_view(target, cam, rt_cb, look, np.random.default_rng([seed, 11, f, c]))
                det = detect_image(img, target)
                if det and det.board is not None and len(det.board):
                    idx, xy = np.asarray(det.board.point_index, int), np.asarray(det.board.xy, float)
                else:
                    idx, xy = np.zeros(0, int), np.zeros((0, 2))
                tv, txy = truth.dot_visible, truth.dot_xy
                if key is not None:
                    key.parent.mkdir(parents=True, exist_ok=True)
                    key.write_bytes(pickle.dumps({"rt": rt_cb, "idx": idx, "xy": xy, "tv": tv, "txy": txy}))
            n_img += 1
            visible += int(np.sum(tv))
            found += len(idx)
            PI[f][c], Q[f][c] = idx, xy
            if len(idx):
                e = xy - txy[idx]
                errs.append(e[np.all(np.isfinite(e), axis=1)])
    e = np.concatenate(errs) if errs else np.zeros((0, 2))
    obs = FrameObservations(tuple(cam.name for cam in cams), tuple(cam.size for cam in cams),
                            tuple(tuple(p) for p in PI), tuple(tuple(q) for q in Q))
    return obs, {"images": n_img, "from_cache": n_cached, "found": found, "visible": visible,
                 "detector_rms_per_point_px": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if len(e) else None,
                 "detector_rms_per_coordinate_px": float(np.sqrt(np.mean(e**2))) if len(e) else None}


def ideal_observations(cams, rt_cam_ref, target, poses, sigma, rng):
    """Every dot a camera sees (4 px inside the frame) at its true centre + N(0, sigma) per coordinate."""
    F, C = len(poses), len(cams)
    PI, Q = [], []
    for rt in poses:
        pis, qs = [], []
        for c, cam in enumerate(cams):
            p = transform_points(compose_rt(rt_cam_ref[c], rt), target.points)
            ok = p[:, 2] > 1.0
            q = np.full((len(p), 2), np.nan)
            q[ok] = cam.project(p[ok])
            w, h = cam.size
            with np.errstate(invalid="ignore"):
                ok &= (q[:, 0] >= 3.5) & (q[:, 0] <= w - 4.5) & (q[:, 1] >= 3.5) & (q[:, 1] <= h - 4.5)
            idx = np.flatnonzero(ok)
            pis.append(idx)
            qs.append(q[idx] + rng.normal(0, sigma, (len(idx), 2)))
        PI.append(tuple(pis))
        Q.append(tuple(qs))
    return FrameObservations(tuple(cam.name for cam in cams), tuple(cam.size for cam in cams), tuple(PI), tuple(Q))


# ------------------------------------------------------------------------------------------
# Solves
# ------------------------------------------------------------------------------------------

def mono_cameras(obs: FrameObservations, points):
    from runecal.calibrate import CalibrationParams, calibrate
    from runecal.observations import Observations

    out = []
    for c in range(obs.n_cameras):
        keep = [f for f in range(obs.n_frames) if len(obs.point_index[f][c]) >= 12]
        o = Observations(point_index=tuple(obs.point_index[f][c] for f in keep),
                         q=tuple(obs.q[f][c] for f in keep), image_size=obs.sizes[c])
        out.append(calibrate(o, points, CalibrationParams(model="opencv5")).camera.replace(
            name=obs.camera_names[c], extra={}))
    return out


def chained(obs: FrameObservations, points, cams0, chain, common_only: bool = False):
    """Kalibr-style: a stereo solve per adjacent pair of the chain, composed. Returns rt_cam_ref (C, 6).

    Each pair uses the frames either camera saw (as ``runecal stereo`` would), or with
    ``common_only`` only the frames both saw (a classic stereo calibration of that pair).
    """
    rt = np.zeros((obs.n_cameras, 6))
    links = []
    for a, b in zip(chain[:-1], chain[1:]):
        na = [len(obs.point_index[f][a]) for f in range(obs.n_frames)]
        nb = [len(obs.point_index[f][b]) for f in range(obs.n_frames)]
        frames = [f for f in range(obs.n_frames) if (na[f] and nb[f]) or (not common_only and (na[f] or nb[f]))]
        sub = obs.select_frames(frames)
        ro = RigObservations(tuple(p[a] for p in sub.point_index), tuple(q[a] for q in sub.q),
                             tuple(p[b] for p in sub.point_index), tuple(q[b] for q in sub.q),
                             sub.sizes[a], sub.sizes[b])
        res = calibrate_rig(ro, points, cams0[a], cams0[b], RigParams())
        if not res:
            raise RuntimeError(f"pairwise solve {a}-{b} failed: {res.reason}")
        rt[b] = compose_rt(res.rt_right_left, rt[a])
        links.append({"pair": [a, b], "frames": len(frames), "baseline_mm": res.baseline_mm,
                      "sigma_baseline_mm": res.sigma_baseline_mm, "sigma_rotation_deg": res.sigma_rotation_deg})
    return rt, links


def rt_errors(rt_est, rt_true):
    """Translation error (3,) mm and rotation-error vector (3,) rad (left, output frame)."""
    w = r_from_R(R_from_r(rt_est[:3]) @ R_from_r(rt_true[:3]).T)
    return rt_est[3:] - rt_true[3:], w


def evaluate(res, rt_true, bridged, rt_chain, rt_chain_common):
    C = len(rt_true)
    cams = []
    z = []
    for c in range(1, C):
        et, w = rt_errors(res.rt_cam_ref[c], rt_true[c])
        zt = et / res.sigma_translation_mm[c]
        zr = np.degrees(w) / res.sigma_rotation_axes_deg[c]
        z += list(zt) + list(zr)
        cams.append({"camera": c, "translation_error_mm": et.tolist(), "sigma_translation_mm": res.sigma_translation_mm[c].tolist(),
                     "rotation_error_deg": float(np.degrees(np.linalg.norm(w))),
                     "sigma_rotation_deg": float(res.sigma_rotation_deg[c]),
                     "baseline_error_mm": float(res.baseline_mm[c] - np.linalg.norm(rt_true[c][3:])),
                     "sigma_baseline_mm": float(res.sigma_baseline_mm[c]), "z": list(zt) + list(zr)})
    a, b = bridged
    p = res.pair(a, b)
    truth = compose_rt(rt_true[b], invert_rt(rt_true[a]))
    et, w = rt_errors(p.rt_b_a, truth)
    ch = compose_rt(rt_chain[b], invert_rt(rt_chain[a]))
    ct, cw = rt_errors(ch, truth)
    cc = compose_rt(rt_chain_common[b], invert_rt(rt_chain_common[a]))
    kt, kw = rt_errors(cc, truth)
    zb = list(et / p.sigma_translation_mm)
    return {"cameras": cams, "z": z,
            "bridged": {"pair": [a, b], "shared_frames": p.shared_frames,
                        "joint_translation_error_mm": et.tolist(), "joint_translation_error_norm_mm": float(np.linalg.norm(et)),
                        "joint_rotation_error_deg": float(np.degrees(np.linalg.norm(w))),
                        "sigma_translation_mm": p.sigma_translation_mm.tolist(),
                        "sigma_translation_norm_mm": float(np.linalg.norm(p.sigma_translation_mm)),
                        "sigma_rotation_deg": p.sigma_rotation_deg, "sigma_baseline_mm": p.sigma_baseline_mm,
                        "joint_baseline_error_mm": float(p.baseline_mm - np.linalg.norm(truth[3:])),
                        "chain_translation_error_mm": ct.tolist(), "chain_translation_error_norm_mm": float(np.linalg.norm(ct)),
                        "chain_rotation_error_deg": float(np.degrees(np.linalg.norm(cw))),
                        "chain_baseline_error_mm": float(np.linalg.norm(ch[3:]) - np.linalg.norm(truth[3:])),
                        "common_translation_error_norm_mm": float(np.linalg.norm(kt)),
                        "common_rotation_error_deg": float(np.degrees(np.linalg.norm(kw))),
                        "common_baseline_error_mm": float(np.linalg.norm(cc[3:]) - np.linalg.norm(truth[3:])), "z": zb}}


def run_one(kind, obs, points, rt_true, bridged, chain, mono=None):
    t0 = time.perf_counter()
    cams0 = mono if mono is not None else mono_cameras(obs, points)
    t1 = time.perf_counter()
    res = calibrate_multi_rig(obs, points, cams0, MultiRigParams(lens_model="opencv5"))
    if not res:
        raise RuntimeError(f"{kind}: {res.reason}")
    t2 = time.perf_counter()
    rt_chain, links = chained(obs, points, cams0, chain)
    rt_common, _ = chained(obs, points, cams0, chain, common_only=True)
    t3 = time.perf_counter()
    out = evaluate(res, rt_true, bridged, rt_chain, rt_common)
    out.update({"frames_used": int(res.frame_used.sum()), "frames": int(len(res.frame_used)),
                "rms_per_point_px": res.rms_per_point_px, "noise_sigma_px": res.sigma_px,
                "rejected_dots": res.rejected_dots, "shared_frames": res.shared_frames.tolist(),
                "chain_links": links, "time_s": {"mono": t1 - t0, "joint": t2 - t1, "chain": t3 - t2}})
    return out


# ------------------------------------------------------------------------------------------
# Summary
# ------------------------------------------------------------------------------------------

def summarise(runs):
    z = np.concatenate([r["z"] for r in runs]) if runs else np.zeros(0)
    zb = np.concatenate([r["bridged"]["z"] for r in runs]) if runs else np.zeros(0)
    C = len(runs[0]["cameras"]) + 1 if runs else 0
    per_cam = []
    for k in range(C - 1):
        et = np.array([r["cameras"][k]["translation_error_mm"] for r in runs])
        st = np.array([r["cameras"][k]["sigma_translation_mm"] for r in runs])
        er = np.array([r["cameras"][k]["rotation_error_deg"] for r in runs])
        sr = np.array([r["cameras"][k]["sigma_rotation_deg"] for r in runs])
        eb = np.array([r["cameras"][k]["baseline_error_mm"] for r in runs])
        sb = np.array([r["cameras"][k]["sigma_baseline_mm"] for r in runs])
        per_cam.append({"camera": k + 1, "rms_translation_error_mm": np.sqrt(np.mean(et**2, axis=0)).tolist(),
                        "rms_sigma_translation_mm": np.sqrt(np.mean(st**2, axis=0)).tolist(),
                        "ratio_translation": (np.sqrt(np.mean(et**2, axis=0)) / np.sqrt(np.mean(st**2, axis=0))).tolist(),
                        "rms_rotation_error_deg": float(np.sqrt(np.mean(er**2))),
                        "rms_sigma_rotation_deg": float(np.sqrt(np.mean(sr**2))),
                        "ratio_rotation": float(np.sqrt(np.mean(er**2)) / np.sqrt(np.mean(sr**2))),
                        "rms_baseline_error_mm": float(np.sqrt(np.mean(eb**2))),
                        "rms_sigma_baseline_mm": float(np.sqrt(np.mean(sb**2))),
                        "ratio_baseline": float(np.sqrt(np.mean(eb**2)) / np.sqrt(np.mean(sb**2)))})
    B = [r["bridged"] for r in runs]
    jt = np.array([b["joint_translation_error_norm_mm"] for b in B])
    ct = np.array([b["chain_translation_error_norm_mm"] for b in B])
    jr = np.array([b["joint_rotation_error_deg"] for b in B])
    cr = np.array([b["chain_rotation_error_deg"] for b in B])
    kt = np.array([b["common_translation_error_norm_mm"] for b in B])
    kr = np.array([b["common_rotation_error_deg"] for b in B])
    kb = np.array([b["common_baseline_error_mm"] for b in B])
    jb = np.array([b["joint_baseline_error_mm"] for b in B])
    cb = np.array([b["chain_baseline_error_mm"] for b in B])
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))  # noqa: E731
    return {"n_runs": len(runs), "z_rms": rms(z), "z_count": int(len(z)), "bridged_z_rms": rms(zb),
            "per_camera": per_cam,
            "bridged": {"joint_rms_translation_error_mm": rms(jt), "chain_rms_translation_error_mm": rms(ct),
                        "joint_rms_rotation_error_deg": rms(jr), "chain_rms_rotation_error_deg": rms(cr),
                        "joint_rms_baseline_error_mm": rms(jb), "chain_rms_baseline_error_mm": rms(cb),
                        "common_rms_translation_error_mm": rms(kt), "common_rms_rotation_error_deg": rms(kr),
                        "common_rms_baseline_error_mm": rms(kb), "joint_better_than_common_translation": int(np.sum(jt < kt)),
                        "rms_sigma_translation_norm_mm": rms([b["sigma_translation_norm_mm"] for b in B]),
                        "rms_sigma_rotation_deg": rms([b["sigma_rotation_deg"] for b in B]),
                        "joint_better_translation": int(np.sum(jt < ct)), "joint_better_rotation": int(np.sum(jr < cr))}}


def markdown(doc) -> str:
    p = doc["parameters"]
    L = ["# N-camera rig calibration: accuracy on rendered rigs", "",
         f"runecal {doc['runecal']}; regenerate with `.venv/bin/python scripts/bench_rig.py"
         f"{' --quick' if p['quick'] else ''}` (seeds 0..{p['seeds'] - 1} rendered, {p['ideal_seeds']} idealised; "
         f"also writes `reports/rig.json`; `--cache DIR` keeps the detections of rendered images for re-runs); "
         f"{doc['total_s']:.0f} s wall, {doc['cpu_s']:.0f} s CPU on this shared machine (load average "
         f"{', '.join(f'{x:.1f}' for x in doc['load_average'])}).", "",
         "Rigs: 800x600 cameras (f ~ 700 px, k1 ~ -0.1), in a row 130 mm apart and turned outwards; the outer pair "
         "never sees the board in the same frame (a pose is redrawn until one of them sees no dot), so it is "
         "bridged through the cameras between. `3cam`: yaw -20/0/+20 deg, frames aimed at (0,1) or (1,2), bridged "
         "pair (0,2). `4cam`: yaw -22.5/-7.5/+7.5/+22.5 deg, frames aimed at (0,1), (1,2), (2,3), (0,1,2), (1,2,3), bridged "
         f"pair (0,3). A4 RUNE-129 3x2 board, 350-600 mm away, tilt 5-35 deg; {p['frames_3cam']} / "
         f"{p['frames_4cam']} frames; image noise {p['noise']} grey levels.", "",
         "Joint: `calibrate_multi_rig` (mono-stage opencv5 intrinsics as the start, every camera's intrinsics free, "
         "reference cam0). Chained (Kalibr-style pairwise): `calibrate_rig` on each adjacent pair of the chain "
         "(cam0-cam1, cam1-cam2, ...) with the same starting intrinsics, the transforms composed.", "",
         "z = error / predicted sigma, per axis of every camera's translation (mm) and rotation-error vector "
         "(deg), pooled over cameras and seeds: RMS z = 1 when the sigmas are right; the target is spread within "
         "1.25x of the predicted sigma (RMS z <= 1.25).", "", "## Summary", "",
         "Bridged pair, RMS over seeds of the translation error norm (mm): joint; chained from pairwise solves on the "
         "frames either camera saw (as `runecal stereo` would); chained from pairwise solves on the frames both "
         "saw (a classic two-camera calibration per link).", "",
         "| run | seeds | pooled RMS z | joint | chained (either) | joint lower by | joint better in | chained (both) | joint lower by | joint better in |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for mode in ("rendered", "ideal"):
        for kind in ("3cam", "4cam"):
            S = doc[mode].get(kind)
            if not S:
                continue
            s, b = S["summary"], S["summary"]["bridged"]
            gain = 100 * (1 - b["joint_rms_translation_error_mm"] / b["chain_rms_translation_error_mm"])
            gain2 = 100 * (1 - b["joint_rms_translation_error_mm"] / b["common_rms_translation_error_mm"])
            L.append(f"| {mode} {kind} | {s['n_runs']} | {s['z_rms']:.2f} | {b['joint_rms_translation_error_mm']:.4f} | "
                     f"{b['chain_rms_translation_error_mm']:.4f} | {gain:+.0f} % | {b['joint_better_translation']}/{s['n_runs']} | "
                     f"{b['common_rms_translation_error_mm']:.4f} | {gain2:+.0f} % | "
                     f"{b['joint_better_than_common_translation']}/{s['n_runs']} |")
    ideal = [doc["ideal"][k]["summary"] for k in ("3cam", "4cam") if doc["ideal"].get(k)]
    rend = [doc["rendered"][k]["summary"] for k in ("3cam", "4cam") if doc["rendered"].get(k)]
    gains = [100 * (1 - s["bridged"]["joint_rms_translation_error_mm"] / s["bridged"][key])
             for s in ideal for key in ("chain_rms_translation_error_mm", "common_rms_translation_error_mm")]
    if ideal and rend:
        z_ideal = ", ".join(f"{s['z_rms']:.2f}" for s in ideal)
        z_rend = ", ".join(f"{s['z_rms']:.2f}" for s in rend)
        L += ["", f"Sigmas: pooled RMS z {z_ideal} with idealised dots "
              f"(a correct noise model, {ideal[0]['n_runs']} seeds per rig: the spread is within "
              f"{100 * (max(s['z_rms'] for s in ideal) - 1):.0f} % of the predicted sigma) and "
              f"{z_rend} with rendered images and the detector "
              f"({rend[0]['n_runs']} seeds per rig; such a few-seed RMS scatters by ~1/sqrt(2 n) of its own). "
              f"Joint vs chained on the bridged pair, idealised dots: the joint solve's RMS translation error is "
              f"{min(gains):.0f}-{max(gains):.0f} % lower. With a single chain of cameras (3cam) both use nearly "
              "the same information (the joint solve adds one set of intrinsics for the middle camera and every "
              "frame once); 4cam's three-camera frames add a second path. The gain is small against the "
              "seed-to-seed scatter, so the few rendered seeds do not resolve it (either sign there is noise).", ""]
    for mode, title in (("rendered", "Rendered images, runecal detector"), ("ideal", "Idealised dots (truth + the detector's measured noise)")):
        L += [f"## {title}", ""]
        for kind in ("3cam", "4cam"):
            S = doc[mode].get(kind)
            if not S:
                continue
            s = S["summary"]
            det = S.get("detection")
            L.append(f"### {kind} ({s['n_runs']} seeds)")
            L.append("")
            if det:
                L.append(f"Detector: {det['found']} of {det['visible']} visible dots found in {det['images']} images "
                         f"({det.get('from_cache', 0)} of them rendered and detected by an earlier run, read from "
                         "--cache); "
                         f"error vs truth {det['detector_rms_per_point_px']:.4f} px per point "
                         f"({det['detector_rms_per_coordinate_px']:.4f} per coordinate). Joint-solve reprojection "
                         f"RMS {np.mean([r['rms_per_point_px'] for r in S['runs']]):.4f} px per point (mean over seeds).")
            elif "sigma_px" in S:
                L.append(f"Noise {S['sigma_px']:.4f} px per coordinate.")
            L += ["", "| camera | RMS error t (x, y, z) mm | RMS sigma t mm | ratio | RMS rot. error deg | RMS sigma rot. deg | ratio |",
                  "|---|---|---|---|---|---|---|"]
            for c in s["per_camera"]:
                L.append(f"| cam{c['camera']} | {', '.join(f'{v:.4f}' for v in c['rms_translation_error_mm'])} | "
                         f"{', '.join(f'{v:.4f}' for v in c['rms_sigma_translation_mm'])} | "
                         f"{', '.join(f'{v:.2f}' for v in c['ratio_translation'])} | {c['rms_rotation_error_deg']:.5f} | "
                         f"{c['rms_sigma_rotation_deg']:.5f} | {c['ratio_rotation']:.2f} |")
            b = s["bridged"]
            ok = s["z_rms"] <= 1.25
            L += ["", f"Pooled RMS z over {s['z_count']} normalised errors: **{s['z_rms']:.2f}** "
                  f"({'within' if ok else 'NOT within'} 1.25); bridged pair alone (translation): {s['bridged_z_rms']:.2f}.", "",
                  "| bridged pair | RMS translation error mm | RMS rotation error deg | RMS baseline error mm |", "|---|---|---|---|",
                  f"| joint | {b['joint_rms_translation_error_mm']:.4f} | {b['joint_rms_rotation_error_deg']:.5f} | "
                  f"{b['joint_rms_baseline_error_mm']:.4f} |",
                  f"| chained pairwise (frames either saw) | {b['chain_rms_translation_error_mm']:.4f} | "
                  f"{b['chain_rms_rotation_error_deg']:.5f} | {b['chain_rms_baseline_error_mm']:.4f} |",
                  f"| chained pairwise (frames both saw) | {b['common_rms_translation_error_mm']:.4f} | "
                  f"{b['common_rms_rotation_error_deg']:.5f} | {b['common_rms_baseline_error_mm']:.4f} |",
                  f"| joint's predicted sigma | {b['rms_sigma_translation_norm_mm']:.4f} (norm) | {b['rms_sigma_rotation_deg']:.5f} | - |",
                  "", f"Joint better than chained on the bridged pair in {b['joint_better_translation']}/{s['n_runs']} seeds "
                  f"(translation) and {b['joint_better_rotation']}/{s['n_runs']} (rotation).", ""]
    return "\n".join(L) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 rendered seed, 4 idealised, 12/15 frames")
    ap.add_argument("--seeds", type=int, default=5, help="rendered seeds per rig")
    ap.add_argument("--ideal-seeds", type=int, default=25, help="idealised seeds per rig")
    ap.add_argument("--frames-3cam", type=int, default=20)
    ap.add_argument("--frames-4cam", type=int, default=24)
    ap.add_argument("--noise", type=float, default=2.0, help="image noise, grey levels")
    ap.add_argument("--cache", default=None, help="folder for detections of rendered images (re-runs skip rendering)")
    ap.add_argument("--out", default=str(ROOT / "reports"))
    args = ap.parse_args()
    if args.quick:
        args.seeds, args.ideal_seeds, args.frames_3cam, args.frames_4cam = 1, 4, 12, 15
    from runecal.render import Look
    from runecal.targets.layout import rune_board

    target = rune_board()
    look = Look(noise_sigma=args.noise)
    t0 = time.perf_counter()
    doc = {"runecal": __version__, "command": "python scripts/bench_rig.py " + " ".join(sys.argv[1:]),
           "parameters": vars(args), "python": platform.python_version(), "machine": platform.machine(),
           "rendered": {}, "ideal": {}}
    sigma_det = {}
    for kind, n_frames in (("3cam", args.frames_3cam), ("4cam", args.frames_4cam)):
        cams, rt_true, groups, bridged, chain = make_rig(kind)
        runs, dets = [], []
        for seed in range(args.seeds):
            rng = np.random.default_rng([seed, len(cams)])
            poses, _ = sample_frames(cams, rt_true, groups, bridged, target, n_frames, rng)
            obs, det = render_observations(cams, rt_true, target, poses, look, seed, args.cache)
            dets.append(det)
            r = run_one(kind, obs, target.points, rt_true, bridged, chain)
            r.update({"seed": seed, "detection": det})
            runs.append(r)
            print(f"{kind} rendered seed {seed}: z RMS {np.sqrt(np.mean(np.square(r['z']))):.2f}; bridged joint "
                  f"{r['bridged']['joint_translation_error_norm_mm']:.4f} mm vs chained "
                  f"{r['bridged']['chain_translation_error_norm_mm']:.4f} mm ({time.perf_counter() - t0:.0f} s)", flush=True)
        det = {"images": sum(d["images"] for d in dets), "from_cache": sum(d["from_cache"] for d in dets),
               "found": sum(d["found"] for d in dets),
               "visible": sum(d["visible"] for d in dets)}
        e2 = [d["detector_rms_per_coordinate_px"] ** 2 * d["found"] for d in dets if d["found"]]
        det["detector_rms_per_coordinate_px"] = float(np.sqrt(sum(e2) / max(det["found"], 1)))
        det["detector_rms_per_point_px"] = det["detector_rms_per_coordinate_px"] * np.sqrt(2)
        sigma_det[kind] = det["detector_rms_per_coordinate_px"] if args.seeds else 0.03
        doc["rendered"][kind] = {"truth": {"rt_cam_ref": rt_true.tolist(), "cameras": [c.to_dict() for c in cams]},
                                 "detection": det, "runs": runs, "summary": summarise(runs)}
        # -- idealised ------------------------------------------------------------------
        iruns = []
        for seed in range(args.ideal_seeds):
            rng = np.random.default_rng([1000 + seed, len(cams)])
            poses, _ = sample_frames(cams, rt_true, groups, bridged, target, n_frames, rng)
            obs = ideal_observations(cams, rt_true, target, poses, sigma_det[kind], rng)
            # started from the true intrinsics (the mono stage's 4 s per run saved: the solves
            # reach the same minimum from either start, to ~1e-7 of a sigma)
            r = run_one(kind, obs, target.points, rt_true, bridged, chain, mono=cams)
            r["seed"] = 1000 + seed
            iruns.append(r)
        if iruns:
            doc["ideal"][kind] = {"sigma_px": sigma_det[kind], "runs": iruns, "summary": summarise(iruns)}
            s = doc["ideal"][kind]["summary"]
            print(f"{kind} idealised x{len(iruns)}: z RMS {s['z_rms']:.2f}; bridged joint "
                  f"{s['bridged']['joint_rms_translation_error_mm']:.4f} vs chained "
                  f"{s['bridged']['chain_rms_translation_error_mm']:.4f} mm ({time.perf_counter() - t0:.0f} s)", flush=True)
    doc["total_s"] = time.perf_counter() - t0
    doc["cpu_s"] = time.process_time()
    doc["load_average"] = list(os.getloadavg())
    from runecal.fileio import write_json, write_text

    out = Path(args.out)
    write_json(out / "rig.json", doc)
    write_text(out / "rig.md", markdown(doc))
    print(markdown(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
