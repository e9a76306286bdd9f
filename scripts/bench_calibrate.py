"""Benchmark of the mono calibration -> reports/calibration.md + .json.

    .venv/bin/python scripts/bench_calibrate.py [--quick] [-j 2]

Parts:

A. Rendered sessions (images through the real detector), per built-in camera ('mild',
   'strong', and 'strong' with the paper's single-tag target): RUNE-129 on an A4 sheet (six-tag
   board, or one tag filling it) vs OpenCV's best chessboard pipeline (findChessboardCornersSB
   with CALIB_CB_ACCURACY, calibrateCamera, opencv5) on the same poses, the same A4 sheet,
   the same look (blur 0.6 px, noise 2 grey levels). Metric: RMS over a 40x30 image grid of
   estimated minus true projection after the rotation fit (projection_error_vs_truth), plus
   parameter errors. Records Zhang-only (iteration 0) vs after the re-localisation loop,
   and the end-to-end time (detect + calibrate + refine).
B. Cramer-Rao check (no images): the same poses, centre noise = the noise measured in part A,
   many seeds; spread of each parameter vs the bound from the Jacobian at the truth.
C. Iteration gain on synthetic ellipse-centre observations (no images, several seeds, strong
   distortion, large dots): Zhang-only vs loop.
D. (``--loop-gain``, run on its own and spliced into the report) loop gain on rendered
   sessions with the refine_dots re-localisation: Zhang-only / ellipse centres without the loop
   (the conventional baseline) / first solve (detector's bias-corrected centres) / after the loop,
   on the six-tag board or (``--loop-board tag``) the paper's single tag; ``--loop-weighted`` adds
   the loop weighted by each dot's predicted centre sigma. Each run replaces its own rows
   (camera, board, psf, seed, views) of the section and keeps the others.

    .venv/bin/python scripts/bench_calibrate.py --loop-gain [--loop-cameras strong,mild]
        [--loop-seeds 0,1,2] [--loop-views 15] [--loop-psf grid,continuous] [--loop-board tag]
        [--loop-weighted]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from runecal import __version__  # noqa: E402
from runecal.camera import builtin_camera  # noqa: E402
from runecal.calibrate import (CalibrationParams, calibrate, intrinsics_covariance, intrinsics_vector,  # noqa: E402
                               projection_error_vs_truth)
from runecal.calibrate.uncertainty import INTRINSIC_NAMES, camera_from_intrinsics  # noqa: E402
from runecal.fileio import write_json, write_text  # noqa: E402
from runecal.testing.baselines import opencv_chessboard_calibrate  # noqa: E402

NAMES = INTRINSIC_NAMES(5)


def param_errors(cam, truth):
    return {n: float(e) for n, e in zip(NAMES, intrinsics_vector(cam) - intrinsics_vector(truth))}


def part_a(name, n_views, seed, jobs, workdir, report=None, board="board6"):
    import cv2

    from runecal.workflows.mono import run_mono
    from runecal.render import Look, render_view, sample_poses
    from runecal.targets.layout import chessboard, rune_board
    from runecal.targets.model import write_target

    cam = builtin_camera(name)
    rune = rune_board(family="rune129", sheet="A4", **LOOP_BOARDS[board][1])
    chess = chessboard(inner=(9, 6), square=25.0, sheet="A4")
    rng = np.random.default_rng(seed)
    poses = sample_poses(cam, rune, n_views, rng)
    look = Look(blur_sigma_px=0.6, noise_sigma=2.0)
    d = Path(workdir) / (f"{name}_{seed}" + ("" if board == "board6" else f"_{board}"))
    (d / "images").mkdir(parents=True, exist_ok=True)
    write_target(d / "target.json", rune)
    t0 = time.perf_counter()
    chess_imgs = []
    for i, rt in enumerate(poses):
        img, _ = render_view(rune, cam, rt, look, np.random.default_rng([seed, i, 0]))
        cv2.imwrite(str(d / "images" / f"view_{i:03d}.png"), img)
        cimg, _ = render_view(chess, cam, rt, look, np.random.default_rng([seed, i, 1]))
        chess_imgs.append(cimg)
    t_render = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = run_mono([str(d / "images")], str(d / "target.json"), str(d / "camera.yaml"), iterations=5,
                   jobs=jobs, progress=False, truth=cam, report=report)
    t_rune = time.perf_counter() - t0
    r = res.result
    t0 = time.perf_counter()
    cv, _ = opencv_chessboard_calibrate(chess_imgs, chess.corner_xyz, chess.corners_shape, cam.size)
    cb, n_cb = cv.camera, cv.n_views
    t_cb = time.perf_counter() - t0
    out = {
        "camera": name, "board": board, "seed": seed, "views": n_views, "render_s": t_render,
        "rune": {"views_detected": r.observations.n_views, "views_used": int(np.isfinite(r.rt_cam_board[:, 0]).sum()),
                 "dots_used": r.n_inliers, "rejected_dots": len(r.rejected_points),
                 "rms_per_point_px": r.rms_per_point_px, "rms_per_coordinate_px": r.rms_per_coordinate_px,
                 "projection_error_px": projection_error_vs_truth(r.camera, cam)[0],
                 "zhang_only_projection_error_px": projection_error_vs_truth(r.history[0].camera, cam)[0],
                 "zhang_only_pp_error_px": float(np.hypot(*(r.history[0].camera.K[:2, 2] - cam.K[:2, 2]))),
                 "pp_error_px": float(np.hypot(*(r.camera.K[:2, 2] - cam.K[:2, 2]))),
                 "iterations": [{"iteration": h.iteration, "error_px": projection_error_vs_truth(h.camera, cam)[0],
                                 "change_px": None if not np.isfinite(h.change_px) else h.change_px,
                                 "rms_per_coordinate_px": h.rms_per_coordinate_px} for h in r.history],
                 "param_errors": param_errors(r.camera, cam), "sigma": r.sigma,
                 "time_detect_s": res.timings_s["detect"], "time_calibrate_s": res.timings_s["calibrate"],
                 "time_total_s": t_rune, "warnings": list(r.warnings)},
        "chessboard": None if cb is None else {
            "views_detected": n_cb, "rms_per_point_px": cb.extra["rms_per_point_px"],
            "projection_error_px": projection_error_vs_truth(cb, cam)[0], "param_errors": param_errors(cb, cam),
            "time_s": t_cb},
        "_poses": poses, "_obs": res.observations, "_rt": r.rt_cam_board, "_points": res.target.points,
    }
    return out


def part_b(cam, rt, obs_idx, points, sigma, n_seeds, rng_seed):
    """Spread of the estimates over seeds vs the Cramer-Rao bound (same poses, same dots)."""
    ok = np.all(np.isfinite(rt), axis=1)
    rts = rt[ok]
    idx = [obs_idx[v] for v in np.flatnonzero(ok)]
    est = []
    for s in range(n_seeds):
        rng = np.random.default_rng([rng_seed, s])
        qs = [cam.project_board(rts[i], points[idx[i]]) + rng.normal(0, sigma, (len(idx[i]), 2)) for i in range(len(rts))]
        from runecal.observations import Observations

        o = Observations(point_index=tuple(idx), q=tuple(qs), image_size=cam.size)
        r = calibrate(o, points, CalibrationParams(max_iterations=0, min_outlier_px=1.0))
        est.append(intrinsics_vector(r.camera))
    est = np.array(est)
    view = np.concatenate([np.full(len(a), i) for i, a in enumerate(idx)])
    crb = np.sqrt(np.diag(intrinsics_covariance(cam, rts, points, view, np.concatenate(idx), sigma)))
    spread = est.std(axis=0, ddof=1)
    return {"sigma_px": sigma, "seeds": n_seeds, "views": len(rts),
            "crb": dict(zip(NAMES, crb.tolist())), "spread": dict(zip(NAMES, spread.tolist())),
            "ratio": dict(zip(NAMES, (spread / crb).tolist())),
            "bias_over_crb": dict(zip(NAMES, ((est.mean(0) - intrinsics_vector(cam)) / crb).tolist()))}


def part_c(n_seeds):
    from runecal.testing.synthetic import (SyntheticRelocalizer, ellipse_centre_observations, planar_dot_grid,
                                           sample_views)

    cam = builtin_camera("strong")
    P, rad = planar_dot_grid(spacing=20.0, radius=6.0, margin=15.0)
    rows = []
    for s in range(n_seeds):
        rng = np.random.default_rng(100 + s)
        rts = sample_views(cam, (297.0, 210.0), 20, rng, tilt_deg=(20.0, 55.0))
        obs, noise = ellipse_centre_observations(cam, P, rad, rts, 0.02, rng)
        r = calibrate(obs, P, CalibrationParams(), relocalize=SyntheticRelocalizer(cam, P, rad, rts, obs, noise))
        h0 = r.history[0].camera
        rows.append({"seed": 100 + s, "iterations": len(r.history) - 1,
                     "zhang_only_error_px": projection_error_vs_truth(h0, cam)[0],
                     "loop_error_px": projection_error_vs_truth(r.camera, cam)[0],
                     "zhang_only_pp_px": float(np.hypot(*(h0.K[:2, 2] - cam.K[:2, 2]))),
                     "loop_pp_px": float(np.hypot(*(r.camera.K[:2, 2] - cam.K[:2, 2])))})
    return rows


def pp_sigma(sigma) -> float:
    """1-sigma of the principal-point distance: sqrt(sigma_cx^2 + sigma_cy^2) (RMS of |pp - truth|)."""
    try:
        return float(np.hypot(sigma["cx"], sigma["cy"]))
    except (KeyError, TypeError):
        return float("nan")


def projection_sigma(result, n_samples: int = 40, seed: int = 0) -> float:
    """Projection error expected from noise alone: RMS over intrinsics drawn from the result's
    covariance of projection_error_vs_truth(sample, estimate) (same 40x30 grid and rotation fit)."""
    cov = getattr(result, "covariance", None)
    if cov is None or not np.all(np.isfinite(cov)):
        return float("nan")
    x0 = intrinsics_vector(result.camera)
    xs = np.random.default_rng(seed).multivariate_normal(x0, cov, size=n_samples, method="eigh")
    e = [projection_error_vs_truth(camera_from_intrinsics(x, result.camera.size), result.camera)[0] for x in xs]
    return float(np.sqrt(np.mean(np.square(e))))


#: Part D's targets: the A4 six-tag RUNE-129 board of parts A-C (small dots, 2-6 px radius in the
#: image) and one RUNE-129 tag filling an A4 sheet, the target of the paper's Fig. 7/8
#: calibration experiment (dots of 6-17 px radius).
LOOP_BOARDS = {"board6": ("A4 board, six RUNE-129 tags", {}),
               "tag": ("A4 sheet, one RUNE-129 tag (the paper's calibration target)", {"grid": (1, 1)})}


def _board(r) -> str:
    """A row's board (rows from before boards were a key are the six-tag board)."""
    return r.get("board", "board6")


def part_loop_gain(cameras, seeds, n_views, workdir, jobs, psf="grid", board="board6", weighted=False):
    """Loop gain on rendered sessions: Zhang-only / ellipse centres / first solve / after the loop.

    Each session: ``n_views`` poses from ``sample_poses``, an A4 RUNE-129 target
    (:data:`LOOP_BOARDS`), blur 0.6 px,
    noise 2 grey levels (``Look.psf`` as given); detection by the real detector; calibrate with
    ``image_relocalizer(method='model')`` (runecal.loop.refine.refine_dots). Baselines on the
    same detections: Zhang's closed form; the fitted ellipse centres (``q_ellipse``) through the
    same Zhang + mrcal refinement + robust stage, no loop (the conventional circle-grid pipeline);
    the detector's bias-corrected centres (``q``), no loop (pass 0 of the loop). Errors vs truth:
    projection error (40x30 grid, rotation fit) and principal-point distance. With ``weighted`` the
    loop is run a second time with ``image_relocalizer(weighted=True)`` (row key ``loop_weighted``).
    """
    import cv2

    from runecal.workflows.mono import detections_observations
    from runecal.loop.relocalize import image_relocalizer
    from runecal.detect.pipeline import detect_image
    from runecal.render import Look, render_view, sample_poses
    from runecal.targets.layout import rune_board

    rune = rune_board(family="rune129", sheet="A4", **LOOP_BOARDS[board][1])
    look = Look(blur_sigma_px=0.6, noise_sigma=2.0, psf=psf)
    rows = []
    for name in cameras:
        cam = builtin_camera(name)
        for seed in seeds:
            rng = np.random.default_rng(seed)
            poses = sample_poses(cam, rune, n_views, rng)
            imgs, dets = [], []
            c0 = time.process_time()
            for i, rt in enumerate(poses):
                img, _ = render_view(rune, cam, rt, look, np.random.default_rng([seed, i, 0]))
                imgs.append(img)
            c_render = time.process_time() - c0
            c0 = time.process_time()
            for i, img in enumerate(imgs):
                dets.append(detect_image(img, rune, path=f"view_{i:03d}"))
            c_detect = time.process_time() - c0
            obs, _ = detections_observations(dets, rune)
            names = obs.names
            index = {f"view_{i:03d}": i for i in range(len(imgs))}
            order = [index[p] for p in names]
            c0 = time.process_time()
            r0 = calibrate(obs, rune.points, CalibrationParams(max_iterations=0))
            c_first = time.process_time() - c0
            # conventional baseline: the fitted ellipse centres (no perspective-bias correction, no
            # re-localisation), same Zhang + mrcal refinement + robust stage
            obs_e = obs.with_q(obs.q_ellipse, keep=[np.all(np.isfinite(a), axis=1) for a in obs.q_ellipse])
            c0 = time.process_time()
            re_ = calibrate(obs_e, rune.points, CalibrationParams(max_iterations=0))
            c_ellipse = time.process_time() - c0
            hook = image_relocalizer(lambda v: imgs[order[v]], rune, obs, jobs=jobs)
            c0 = time.process_time()
            r = calibrate(obs, rune.points, CalibrationParams(max_iterations=5), relocalize=hook)
            c_loop = time.process_time() - c0
            zK = r.zhang.K
            from runecal.camera import Camera

            zcam = Camera(K=zK, dist=np.zeros(5), size=cam.size)

            def pp(c):
                return float(np.hypot(*(c.K[:2, 2] - cam.K[:2, 2])))

            row = {"camera": name, "board": board, "seed": seed, "views": n_views, "views_detected": obs.n_views,
                   "dots": int(sum(len(a) for a in obs.q)), "psf": psf,
                   "zhang_only": {"projection_error_px": projection_error_vs_truth(zcam, cam)[0], "pp_error_px": pp(zcam)},
                   "ellipse_no_loop": {"projection_error_px": projection_error_vs_truth(re_.camera, cam)[0],
                                       "pp_error_px": pp(re_.camera), "rms_per_point_px": re_.rms_per_point_px,
                                       "dots_used": re_.n_inliers, "param_errors": param_errors(re_.camera, cam),
                                       "sigma": re_.sigma, "pp_sigma_px": pp_sigma(re_.sigma),
                                       "projection_sigma_px": projection_sigma(re_)},
                   "first_solve": {"projection_error_px": projection_error_vs_truth(r0.camera, cam)[0],
                                   "pp_error_px": pp(r0.camera), "rms_per_point_px": r0.rms_per_point_px,
                                   "dots_used": r0.n_inliers, "param_errors": param_errors(r0.camera, cam),
                                   "sigma": r0.sigma, "pp_sigma_px": pp_sigma(r0.sigma),
                                   "projection_sigma_px": projection_sigma(r0)},
                   "loop": {"projection_error_px": projection_error_vs_truth(r.camera, cam)[0],
                            "pp_error_px": pp(r.camera), "rms_per_point_px": r.rms_per_point_px,
                            "iterations": len(r.history) - 1, "converged": r.converged, "dots_used": r.n_inliers,
                            "per_pass_error_px": [projection_error_vs_truth(h.camera, cam)[0] for h in r.history],
                            "param_errors": param_errors(r.camera, cam), "sigma": r.sigma,
                            "pp_sigma_px": pp_sigma(r.sigma), "projection_sigma_px": projection_sigma(r)},
                   "cpu_s": {"render": c_render, "detect": c_detect, "first_solve": c_first,
                             "ellipse_no_loop": c_ellipse, "calibrate_with_loop": c_loop}}
            if weighted:
                hook_w = image_relocalizer(lambda v: imgs[order[v]], rune, obs, jobs=jobs, weighted=True)
                c0 = time.process_time()
                rw = calibrate(obs, rune.points, CalibrationParams(max_iterations=5), relocalize=hook_w)
                row["loop_weighted"] = {"projection_error_px": projection_error_vs_truth(rw.camera, cam)[0],
                                        "pp_error_px": pp(rw.camera), "rms_per_point_px": rw.rms_per_point_px,
                                        "iterations": len(rw.history) - 1, "dots_used": rw.n_inliers,
                                        "pp_sigma_px": pp_sigma(rw.sigma), "projection_sigma_px": projection_sigma(rw),
                                        "cpu_s": time.process_time() - c0}
            e, f, lp = row["ellipse_no_loop"], row["first_solve"], row["loop"]
            print(f"loop gain {name} {board} {psf} seed {seed}: proj ellipse {e['projection_error_px']:.4f} / first "
                  f"{f['projection_error_px']:.4f} -> loop {lp['projection_error_px']:.4f} px; pp ellipse "
                  f"{e['pp_error_px']:.4f} / first {f['pp_error_px']:.4f} -> loop {lp['pp_error_px']:.4f} px "
                  f"(1-sigma {lp['pp_sigma_px']:.4f})", file=sys.stderr)
            rows.append(row)
    return rows


LOOP_GAIN_TITLE = "## D. Loop gain on rendered sessions (refine_dots re-localisation)"
LOOP_GAIN_KEY = ("camera", "board", "psf", "seed", "views")


def _key(r) -> tuple:
    return tuple(_board(r) if k == "board" else r[k] for k in LOOP_GAIN_KEY)


def _ratio(a, b) -> float:
    return float(a) / float(b) if b else float("inf")


def _f4(x) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.4f}"


def _fx(x) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.2f}x"


def _gains(rows, base, metric):
    """Ratios base/loop of ``metric`` over ``rows`` (None where the baseline was not run)."""
    return [(_ratio(r[base][metric], r["loop"][metric]) if base in r else None) for r in rows]


def _gain_list(rows, base, metric) -> str:
    g = _gains(rows, base, metric)
    ok = [x for x in g if x is not None]
    return (", ".join(_fx(x) for x in g) + f" (>= 3x on {sum(x >= 3 for x in ok)} of {len(ok)})") if ok else "n/a"


def _session_labels(rows) -> str:
    return ", ".join(f"{r['psf']} {r['seed']} ({r['views']})" for r in rows)


def loop_gain_summary(D) -> list[str]:
    """Numbers-bearing bullets of section D, computed from its rows (no hand-copied numbers)."""
    rows = D["rows"]
    out = []
    z = [_ratio(r["zhang_only"]["projection_error_px"], r["loop"]["projection_error_px"]) for r in rows]
    if z:
        out.append(f"Zhang's closed form (no distortion) -> loop: >= {min(z):.0f}x on every session; trivial "
                   "(the closed form has no distortion term), so it says nothing about the loop.")
    for cam, board in dict.fromkeys((r["camera"], _board(r)) for r in rows):
        rs = [r for r in rows if r["camera"] == cam and _board(r) == board]
        cam = f"{cam}, {board}"
        s = [r["loop"].get("pp_sigma_px", pp_sigma(r["loop"].get("sigma"))) for r in rs]
        sp = [r["loop"].get("projection_sigma_px", float("nan")) for r in rs]

        def units(key, metric, sig):
            return ", ".join("n/a" if key not in r or not np.isfinite(x) else f"{r[key][metric] / x:.1f}"
                             for r, x in zip(rs, sig))
        out.append(
            f"**{cam}** (sessions {_session_labels(rs)}). Ellipse centres -> loop: projection "
            f"{_gain_list(rs, 'ellipse_no_loop', 'projection_error_px')}; principal point "
            f"{_gain_list(rs, 'ellipse_no_loop', 'pp_error_px')}. First solve -> loop: projection "
            f"{_gain_list(rs, 'first_solve', 'projection_error_px')}; principal point "
            f"{_gain_list(rs, 'first_solve', 'pp_error_px')}.")
        out.append(
            f"**{cam}**, errors in units of the loop's 1σ. Projection: ellipse centres "
            f"{units('ellipse_no_loop', 'projection_error_px', sp)}; first solve "
            f"{units('first_solve', 'projection_error_px', sp)}; loop {units('loop', 'projection_error_px', sp)}. "
            f"Principal point: ellipse centres {units('ellipse_no_loop', 'pp_error_px', s)}; first solve "
            f"{units('first_solve', 'pp_error_px', s)}; loop {units('loop', 'pp_error_px', s)}.")
        be = [r for r in rs if "ellipse_no_loop" in r and "projection_sigma_px" in r["ellipse_no_loop"]]
        if be:
            own = [r["ellipse_no_loop"]["projection_error_px"] / r["ellipse_no_loop"]["projection_sigma_px"]
                   for r in be]
            nr = [r["ellipse_no_loop"]["projection_sigma_px"] / r["loop"]["projection_sigma_px"] for r in be]
            biased = [f"{r['psf']} {r['seed']} ({r['views']})" for r, x in zip(be, own) if x >= 3]
            rms_e = [r["ellipse_no_loop"]["rms_per_point_px"] for r in be]
            rms_l = [r["loop"]["rms_per_point_px"] for r in be]
            out.append(
                f"**{cam}**, what the loop removes. Ellipse-centre projection error in units of its own 1σ: "
                + ", ".join(f"{x:.1f}" for x in own)
                + f" (a bias above the noise, >= 3σ, on {len(biased)} of {len(be)}"
                + (f": {', '.join(biased)}" if biased else "") + "). Gain expected from the lower noise alone "
                "(ellipse-centre 1σ / loop 1σ, projection): " + ", ".join(f"{x:.2f}x" for x in nr)
                + f". Residual RMS per point: ellipse centres {min(rms_e):.4f}-{max(rms_e):.4f} px, loop "
                f"{min(rms_l):.4f}-{max(rms_l):.4f} px.")
    return out


def loop_gain_aggregate(rows) -> list[str]:
    """RMS over the seeds of each (camera, psf, views) group: baselines, loop and the gains."""
    out = []
    groups = {}
    for r in rows:
        groups.setdefault((r["camera"], _board(r), r["psf"], r["views"]), []).append(r)
    for (cam, board, psf, views), rs in groups.items():
        if len(rs) < 2:
            continue
        def rms(key, metric):
            return _rms_of(rs, key, metric)

        lp, lc = rms("loop", "projection_error_px"), rms("loop", "pp_error_px")
        parts = []
        for key, label in (("first_solve", "first solve"), ("ellipse_no_loop", "ellipse centres")):
            bp, bc = rms(key, "projection_error_px"), rms(key, "pp_error_px")
            parts.append(f"{label} {bp:.4f} / {bc:.4f} px -> loop {lp:.4f} / {lc:.4f} px "
                         f"(gain {_fx(_ratio(bp, lp))} / {_fx(_ratio(bc, lc))})")
        out.append(f"**{cam}, {board}, {psf}, {views} views**, RMS over {len(rs)} seeds (projection / principal "
                   "point): " + "; ".join(parts) + ".")
        rw = [r for r in rs if r.get("loop_weighted")]
        if len(rw) >= 2:
            def rms_w(key, metric):
                return _rms_of(rw, key, metric)
            out.append(
                f"**{cam}, {board}, {psf}, {views} views**, the loop weighted by each dot's predicted centre sigma "
                f"(`image_relocalizer(weighted=True)`), RMS over the same {len(rw)} seeds: projection "
                f"{rms_w('loop_weighted', 'projection_error_px'):.4f} px (unweighted "
                f"{rms_w('loop', 'projection_error_px'):.4f}), principal point "
                f"{rms_w('loop_weighted', 'pp_error_px'):.4f} px (unweighted {rms_w('loop', 'pp_error_px'):.4f}); "
                f"principal-point 1σ {np.median([r['loop_weighted']['pp_sigma_px'] for r in rw]):.4f} px (unweighted "
                f"{np.median([r['loop']['pp_sigma_px'] for r in rw]):.4f}), median over seeds.")
    return out


def _rms_of(rs, key, metric) -> float:
    v = [r[key][metric] for r in rs if r.get(key) is not None]
    return float(np.sqrt(np.mean(np.square(v)))) if v else float("nan")


def loop_gain_groups(rows) -> list[dict]:
    """Strong-lens groups (board, psf, views) of >= 2 seeds with their RMS-over-seeds gains
    (projection, principal point) against both baselines; the paper's target first."""
    groups: dict = {}
    for r in rows:
        if r["camera"] == "strong":
            groups.setdefault((_board(r), r["psf"], r["views"]), []).append(r)
    out = []
    for (board, psf, views), rs in sorted(groups.items(), key=lambda kv: (kv[0][0] != "tag", -kv[0][2], kv[0][1])):
        if len(rs) < 2:
            continue
        lp, lc = _rms_of(rs, "loop", "projection_error_px"), _rms_of(rs, "loop", "pp_error_px")
        g = {key: (_ratio(_rms_of(rs, key, "projection_error_px"), lp), _ratio(_rms_of(rs, key, "pp_error_px"), lc))
             for key in ("first_solve", "ellipse_no_loop")}
        out.append({"board": board, "psf": psf, "views": views, "rows": rs, "gains": g,
                    "met": all(x >= 3 for pair in g.values() for x in pair)})
    return out


def loop_gain_verdict(rows) -> str:
    """Section D's verdict on the iteration-gain target, computed from the rows (strong lens)."""
    parts, met = [], []
    for G in loop_gain_groups(rows):
        g = G["gains"]
        label = f"{G['board']}, {G['views']} views, {G['psf']}"
        parts.append(f"{label} ({len(G['rows'])} seeds): first solve -> loop {_fx(g['first_solve'][0])} / "
                     f"{_fx(g['first_solve'][1])}, ellipse centres -> loop {_fx(g['ellipse_no_loop'][0])} / "
                     f"{_fx(g['ellipse_no_loop'][1])}")
        if G["met"]:
            met.append(label)
    per = []
    for board in dict.fromkeys(_board(r) for r in rows if r["camera"] == "strong"):
        lower = [r for r in rows if r["camera"] == "strong" and _board(r) == board and r.get("first_solve")]
        k = sum(r["loop"]["projection_error_px"] < r["first_solve"]["projection_error_px"] for r in lower)
        both = sum(all(_ratio(r[b][m], r["loop"][m]) >= 3 for b in ("first_solve", "ellipse_no_loop")
                       for m in ("projection_error_px", "pp_error_px")) for r in lower)
        per.append(f"{board}: the loop lowers the projection error against the first solve on {k} of {len(lower)} "
                   f"sessions; all four per-session gains >= 3x on {both} of {len(lower)}")
    return ("Verdict on the iteration-gain target (>= 3x lower projection and principal-point error with "
            "strong distortion), computed from the rows above. Over the seeds (RMS of the errors; projection / "
            "principal point): " + "; ".join(parts) + ". Both gains >= 3x against both baselines: "
            + (", ".join(met) if met else "in no group") + ". Per session (strong): " + "; ".join(per)
            + ". These sessions detect once without a camera (no iteration of any kind before the loop); "
            "`runecal calibrate` itself detects twice (the second pass with a rough calibration), which already "
            "does part of the loop's work.")


def _board_gain_text(rows) -> str:
    """Per-session gains and noise levels of one board's strong sessions (targets section)."""
    gp = [x for x in _gains(rows, "ellipse_no_loop", "projection_error_px") if x is not None]
    gc = [x for x in _gains(rows, "ellipse_no_loop", "pp_error_px") if x is not None]
    fp = _gains(rows, "first_solve", "projection_error_px")
    fc = _gains(rows, "first_solve", "pp_error_px")

    def verdict(g):
        if not g:
            return "not measured"
        k = sum(x >= 3 for x in g)
        return (f">= 3x on all {len(g)} sessions (min {min(g):.2f}x)" if k == len(g)
                else f">= 3x on {k} of {len(g)} sessions (ratios " + ", ".join(f"{x:.2f}x" for x in g) + ")")

    txt = (f"per session against the ellipse centres: projection {verdict(gp)}, principal point {verdict(gc)}; "
           f"against the first solve: projection {verdict(fp)}, principal point {verdict(fc)}. ")
    s = np.array([r["loop"].get("pp_sigma_px", pp_sigma(r["loop"].get("sigma"))) for r in rows])
    be = [r for r in rows if "ellipse_no_loop" in r]
    ze = np.array([r["ellipse_no_loop"]["pp_error_px"] for r in be]) / np.array(
        [r["loop"].get("pp_sigma_px", pp_sigma(r["loop"].get("sigma"))) for r in be])
    zl = np.array([r["loop"]["pp_error_px"] for r in rows]) / s
    txt += (f"Noise: the loop's principal-point 1σ is {s.min():.3f}-{s.max():.3f} px; the ellipse-centre "
            f"baseline's principal-point error is {ze.min():.1f}-{ze.max():.1f}σ ({int((ze >= 3).sum())} of {len(ze)} "
            f"sessions >= 3σ) and the loop's {zl.min():.1f}-{zl.max():.1f}σ.")
    sp = np.array([r["loop"].get("projection_sigma_px", float("nan")) for r in rows])
    if np.all(np.isfinite(sp)):
        zp = np.array([r["loop"]["projection_error_px"] for r in rows]) / sp
        txt += (f" The loop's projection error is {zp.min():.1f}-{zp.max():.1f}x its own 1σ "
                f"({sp.min():.4f}-{sp.max():.4f} px).")
    return txt


def iteration_gain_bullet(rep) -> str:
    """The 'Iteration gain' line of the targets section, from parts A and D of ``rep``."""
    D = rep.get("loop_gain_rendered") or {}
    rows = [r for r in D.get("rows", []) if r["camera"] == "strong"]
    txt = "- Iteration gain >= 3x (projection and principal-point error) with strong distortion: "
    if not rows:
        return txt + "see A (iterations) and C."
    txt += (f"against Zhang's closed form it is trivially met (>= "
            f"{min(_ratio(r['zhang_only']['projection_error_px'], r['loop']['projection_error_px']) for r in rows):.0f}x). "
            "Against the conventional pipeline without the loop (fitted ellipse centres, same refinement and "
            "robust stage) and against the detector's already bias-corrected centres (pass 0 of the loop), D, "
            "RMS over the seeds: ")
    groups = loop_gain_groups(rows)
    txt += "; ".join(f"{G['board']}, {G['views']} views ({len(G['rows'])} seeds): "
                     f"{_fx(G['gains']['ellipse_no_loop'][0])} / {_fx(G['gains']['ellipse_no_loop'][1])} and "
                     f"{_fx(G['gains']['first_solve'][0])} / {_fx(G['gains']['first_solve'][1])} "
                     f"(projection / principal point), {'MET' if G['met'] else 'NOT met'}" for G in groups) + ". "
    for board in dict.fromkeys(_board(r) for r in rows):
        rs = [r for r in rows if _board(r) == board]
        txt += f"**{board}** ({LOOP_BOARDS[board][0]}): " + _board_gain_text(rs) + " "
    A = [a for a in rep.get("rendered", []) if a.get("camera") == "strong" and _board(a) == "board6"]
    if A:
        a = A[0]["rune"]
        txt += (f"A (strong, six-tag board, {A[0]['views']} views, pass 0 -> loop): projection "
                f"{_ratio(a['zhang_only_projection_error_px'], a['projection_error_px']):.1f}x, principal point "
                f"{a['zhang_only_pp_error_px']:.3f} -> {a['pp_error_px']:.3f} px (1σ {pp_sigma(a.get('sigma')):.3f} px).")
    return txt.rstrip()


def loop_gain_markdown(D) -> list[str]:
    runs = D.get("runs") or [{"command": D["command"], "elapsed_s": D["elapsed_s"]}]
    regen = " and ".join(f"`{u['command']}` ({u['elapsed_s']:.0f} s wall)" for u in runs)
    L = [LOOP_GAIN_TITLE, "",
         f"Regenerate this section only: {regen}, on this loaded 2-core machine; each run replaces its own rows "
         "(camera, board, psf, seed, views) and keeps the others. "
         "Rendered A4 RUNE-129 sessions (sample_poses) of two targets: *board6*, the six-tag board of parts A-C "
         "(447 dots of 1.4-2.1 mm radius, 2-6 px in the image), and *tag*, one RUNE-129 tag filling the sheet, "
         "the target of the paper's Fig. 7/8 calibration (79 dots of 2.7-4.1 mm, 6-17 px); blur 0.6 px, noise 2 grey levels, the real detector; "
         "opencv5. Four estimates from the same detections: "
         "*Zhang-only*: Zhang's closed form (no distortion); "
         "*ellipse centres*: the fitted ellipse centres (`Observations.q_ellipse`, no perspective-bias "
         "correction, no re-localisation) through Zhang + mrcal refinement + robust stage, i.e. the "
         "conventional circle-target pipeline (as OpenCV's circle grid) that the paper's section 3.2 discusses; "
         "*first solve*: the same solve on the detector's centres `q`, which the detector has already "
         "bias-corrected with its uncalibrated pinhole guess (a first, distortion-free pass of the loop; pass 0 "
         "below); *loop*: re-localisation with `runecal.loop.refine.refine_dots` (blurred-disc model fitted "
         "in the distorted image through the current camera and pose) and re-calibration until the model moves "
         "< 0.005 px. Errors vs truth: projection error px (40x30 grid, rotation fit) / principal-point "
         "distance px. *loop 1σ*: the error the loop's result is expected to have from noise alone, from its "
         "intrinsics covariance (scaled by the residual noise; part B shows it matches the spread over seeds): "
         "projection = RMS over 40 intrinsics drawn from the covariance of their projection error against the "
         "estimate (same grid and rotation fit), principal point = sqrt(σcx² + σcy²). An error below ~2σ is "
         "indistinguishable from noise, and a gain whose baseline error is below ~3σ cannot reach 3x except by "
         "chance.", "",
         "| camera | board | psf | seed | views | dots | Zhang-only proj / pp | ellipse centres proj / pp | "
         "first solve proj / pp | loop proj / pp | loop 1σ proj / pp | gain ellipse/loop proj / pp | "
         "gain first/loop proj / pp | passes | per-pass proj. err | loop CPU s |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in D["rows"]:
        z, f, lp = r["zhang_only"], r["first_solve"], r["loop"]
        e = r.get("ellipse_no_loop")
        es = "n/a" if e is None else f"{e['projection_error_px']:.4f} / {e['pp_error_px']:.4f}"
        eg = ("n/a" if e is None else
              f"{_fx(_ratio(e['projection_error_px'], lp['projection_error_px']))} / "
              f"{_fx(_ratio(e['pp_error_px'], lp['pp_error_px']))}")
        L.append(f"| {r['camera']} | {_board(r)} | {r['psf']} | {r['seed']} | {r['views_detected']}/{r['views']} | {r['dots']} | "
                 f"{z['projection_error_px']:.2f} / {z['pp_error_px']:.2f} | {es} | "
                 f"{f['projection_error_px']:.4f} / {f['pp_error_px']:.4f} | "
                 f"{lp['projection_error_px']:.4f} / {lp['pp_error_px']:.4f} | "
                 f"{_f4(lp.get('projection_sigma_px'))} / {lp.get('pp_sigma_px', pp_sigma(lp.get('sigma'))):.4f} | {eg} | "
                 f"{_fx(_ratio(f['projection_error_px'], lp['projection_error_px']))} / "
                 f"{_fx(_ratio(f['pp_error_px'], lp['pp_error_px']))} | {lp['iterations']} | "
                 + ", ".join(f"{x:.4f}" for x in lp["per_pass_error_px"])
                 + f" | {r['cpu_s']['calibrate_with_loop']:.1f} |")
    L += [""] + [f"- {s}" for s in loop_gain_aggregate(D["rows"])] + [f"- {s}" for s in loop_gain_summary(D)] \
        + [f"- {loop_gain_verdict(D['rows'])}"] \
        + [f"- {s}" for s in LOOP_GAIN_NOTES]
    gits = [u["git"] for u in runs if u.get("git")]
    if gits:
        heads = sorted({g["head"][:10] for g in gits})
        files = sorted({f for g in gits for f in g["uncommitted_runecal_files"]})
        L.append(f"- Code: HEAD {', '.join(heads)}" + (f" plus uncommitted changes to {', '.join(files)} (working "
                                                        "tree at the start of each run; `runs[].git` in the JSON)"
                                                        if files else "") + ".")
    return L


def merge_loop_gain(old: dict | None, rows: list, command: str, elapsed_s: float, git: dict | None = None) -> dict:
    """Section D's data with ``rows`` replacing the old rows of the same (camera, psf, seed, views)."""
    old = old or {}
    old_rows = [dict(r, command=r.get("command", old.get("command", ""))) for r in old.get("rows", [])]
    merged = {_key(r): r for r in old_rows}
    for r in rows:
        merged[_key(r)] = dict(r, command=command)
    runs = {u["command"]: u for u in (old.get("runs") or ([{"command": old["command"], "elapsed_s": old["elapsed_s"]}]
                                                          if "command" in old else []))}
    runs[command] = {"command": command, "elapsed_s": elapsed_s, **({"git": git} if git else {})}
    used = {r["command"] for r in merged.values()}
    return {"runs": [u for c, u in runs.items() if c in used], "rows": list(merged.values()), "notes": LOOP_GAIN_NOTES}


def _git_state() -> dict:
    """HEAD and the uncommitted runecal/ files at the start of a run (read-only git calls)."""
    import subprocess

    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=30).stdout
        except (OSError, subprocess.SubprocessError):
            return ""
    dirty = [ln[3:] for ln in git("status", "--porcelain", "--", "runecal").splitlines() if len(ln) > 3]
    return {"head": git("rev-parse", "HEAD").strip(), "uncommitted_runecal_files": dirty}


def loop_report_only(args) -> int:
    """Re-render section D (and the targets line) of the report from its JSON, without running."""
    out = Path(args.out)
    rep = json.loads(out.with_suffix(".json").read_text())
    D = rep["loop_gain_rendered"]
    md_path = out.with_suffix(".md")
    write_text(md_path, splice_loop_gain(md_path.read_text(), "\n".join(loop_gain_markdown(D)) + "\n", rep))
    return 0


def main_loop_gain(args) -> int:
    t0 = time.perf_counter()
    git_state = _git_state()
    cams = args.loop_cameras.split(",")
    seeds = [int(s) for s in args.loop_seeds.split(",")]
    rows = []
    for psf in args.loop_psf.split(","):
        rows += part_loop_gain(cams, seeds, args.loop_views, args.workdir, args.jobs, psf=psf,
                               board=args.loop_board, weighted=args.loop_weighted)
    cmd = ("nice -n 5 .venv/bin/python scripts/bench_calibrate.py --loop-gain "
           f"--loop-cameras {args.loop_cameras} --loop-seeds {args.loop_seeds} --loop-views {args.loop_views} "
           f"--loop-psf {args.loop_psf}" + ("" if args.loop_board == "board6" else f" --loop-board {args.loop_board}")
           + (" --loop-weighted" if args.loop_weighted else "") + f" -j {args.jobs}")
    out = Path(args.out)
    # re-read just before writing (a long run; the rest of the report may have changed meanwhile)
    rep = json.loads(out.with_suffix(".json").read_text()) if out.with_suffix(".json").is_file() else {}
    D = merge_loop_gain(rep.get("loop_gain_rendered"), rows, cmd, time.perf_counter() - t0, git_state)
    rep["loop_gain_rendered"] = D
    write_json(out.with_suffix(".json"), rep)  # atomic: temporary file + os.replace (runecal.fileio)
    md_path = out.with_suffix(".md")
    md = md_path.read_text() if md_path.is_file() else ""
    write_text(md_path, splice_loop_gain(md, "\n".join(loop_gain_markdown(D)) + "\n", rep))
    print("\n".join(loop_gain_markdown(D)))
    return 0


def splice_loop_gain(md: str, section: str, rep: dict | None = None) -> str:
    """Replace section D of an existing report (or insert it before the targets section).

    With ``rep`` (the JSON report holding ``loop_gain_rendered``) the 'Iteration gain' line of the
    targets section is regenerated too; everything else is kept byte for byte.
    """
    if LOOP_GAIN_TITLE in md:
        a = md.index(LOOP_GAIN_TITLE)
        b = md.find("\n## ", a + 1)
        md = md[:a] + section + ("" if b < 0 else "\n" + md[b + 1:])
    else:
        k = md.find("## Targets")
        md = md + "\n" + section if k < 0 else md[:k] + section + "\n" + md[k:]
    t = md.find("## Targets")
    if rep is not None and t >= 0:
        a = md.find("\n- Iteration gain", t)
        if a >= 0:
            b = md.find("\n", a + 1)
            md = md[:a + 1] + iteration_gain_bullet(rep) + ("" if b < 0 else md[b:])
    return md


LOOP_GAIN_NOTES = [
    "Why the gain depends on the target: the ellipse-centre bias that the loop removes grows with the square "
    "of the dot's radius in the image (perspective: about f (R/Z)² tan θ; lens: about k1 r² x / f in pixels, "
    "~0.003 px for a 3 px dot near the strong lens's edge), while the calibration's noise falls only as "
    "1/sqrt(dots). On *board6* (2-6 px dots) the strong lens's ellipse-centre baseline is within ~2 of its own "
    "1σ, i.e. the bias is below the noise, and the loop can gain little more than the ratio of the two noise "
    "levels (~1.7x, the better localiser) except by chance. On *tag* (the paper's single RUNE-129, 6-17 px "
    "dots) the bias stands many σ above the noise and the loop removes it: this is the regime of the paper's "
    "section 3.2, whose principal-point remark was made with that target. The detector's own pinhole bias "
    "correction (first solve) already removes most of the perspective part; what it leaves is the lens's.",
    "The principal point on *board6*: every baseline principal-point error in the strong rows is within ~3σ "
    "of zero and the loop's within ~1σ, so those ratios (including the ones >= 3x and the ones < 1x) are "
    "noise; a 3x principal-point gain on that board can neither be shown nor ruled out with 15-30 views.",
    "Part C is the same comparison on synthetic observations with larger dots (6 mm at 20 mm spacing, "
    "0.02 px noise): its 'Zhang-only' column is in fact pass 0 = the full refinement on ellipse centres; "
    "there the bias is well above the noise and the loop gains 7.8-15.9x on 3 of 5 seeds, 2.5x and 2.8x on "
    "the other two.",
    "refine_dots alone (tests/detect/test_refine.py, psf='continuous', exact pose): per-coordinate error = "
    "its own predicted sigma (0.0044-0.014 px; the larger values are the strong lens's corners, where dots "
    "are squeezed to ~2 px); noise-free residual error <= 0.0023 px RMS in the strong corners, 1e-4 px "
    "elsewhere. With psf='grid' (the default renderer) pixel-grid aliasing adds ~0.004-0.01 px "
    "on small dots, which limits the loop on those sessions.",
    "What remains: dots smaller than ~1.5 px or closer than ~1 px to a neighbour (extreme corners of "
    "strong-lens views) are biased (0.05-0.15 px) and only caught by the robust stage (uneven light "
    "is divided out before the fit: RefineParams.flat_field). Weighting the loop by RefinedDots.centre_sigma_px "
    "(image_relocalizer(weighted=True); the rows run with --loop-weighted, bullets above) does not lower "
    "the error or the 1σ, so it stays off by default.",
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer views and seeds (smoke run)")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--workdir", default="/tmp/runecal-bench-calibrate")
    ap.add_argument("--out", default=str(ROOT / "reports" / "calibration"))
    ap.add_argument("--loop-gain", action="store_true",
                    help="run only part D (loop gain on rendered sessions) and splice it into the report")
    ap.add_argument("--loop-cameras", default="strong,mild")
    ap.add_argument("--loop-seeds", default="0,1,2")
    ap.add_argument("--loop-views", type=int, default=15)
    ap.add_argument("--loop-psf", default="grid", help="Look.psf values, comma-separated (grid, continuous)")
    ap.add_argument("--loop-board", default="board6", choices=sorted(LOOP_BOARDS),
                    help="part D's target: board6 (A4 six-tag board) or tag (one RUNE-129 filling A4)")
    ap.add_argument("--loop-weighted", action="store_true",
                    help="part D: also run the loop weighted by each dot's predicted centre sigma")
    ap.add_argument("--loop-report-only", action="store_true",
                    help="re-render part D of the report from its JSON (no run)")
    args = ap.parse_args(argv)
    if args.loop_report_only:
        return loop_report_only(args)
    if args.loop_gain:
        return main_loop_gain(args)
    t_all = time.perf_counter()
    sessions = [("mild", 8 if args.quick else 15, 0, "board6"), ("strong", 10 if args.quick else 30, 0, "board6"),
                ("strong", 10 if args.quick else 30, 0, "tag")]
    A = []
    for name, n, seed, board in sessions:
        print(f"part A: {name}, {board}, {n} views, seed {seed}", file=sys.stderr)
        A.append(part_a(name, n, seed, args.jobs, args.workdir, board=board,
                        report=args.out if (name, board) == ("strong", "board6") else None))
    B = []
    for a in A:
        cam = builtin_camera(a["camera"])
        B.append(dict(camera=a["camera"], board=a["board"], **part_b(cam, a["_rt"], list(a["_obs"].point_index), a["_points"],
                                                   a["rune"]["rms_per_coordinate_px"], 8 if args.quick else 40, 7)))
    C = part_c(2 if args.quick else 5)
    for a in A:
        for k in [k for k in a if k.startswith("_")]:
            del a[k]
    cmd = ".venv/bin/python scripts/bench_calibrate.py" + (" --quick" if args.quick else "")
    rep = {"runecal": __version__, "command": cmd, "elapsed_s": time.perf_counter() - t_all,
           "look": {"blur_sigma_px": 0.6, "noise_sigma": 2.0}, "target": "rune129 A4 (rune_board): board6 = six tags, tag = grid (1, 1)",
           "chessboard": "9x6 inner corners, 25 mm, A4 (chessboard(inner=(9, 6), square=25.0, sheet='A4'))",
           "params": {"model": "opencv5", "iterations": 5, "k_sigma": 4.0}, "seeds": {"poses": [s for _, _, s, _ in sessions],
                                                                                     "crb": 7, "loop": "100.."},
           "rendered": A, "cramer_rao": B, "loop_synthetic": C}
    out = Path(args.out)
    md = markdown(rep)
    old_json = out.with_suffix(".json")
    if old_json.is_file():  # part D is regenerated separately (--loop-gain): keep it
        import json

        D = json.loads(old_json.read_text()).get("loop_gain_rendered")
        if D:
            rep["loop_gain_rendered"] = D
            md = splice_loop_gain(md, "\n".join(loop_gain_markdown(D)) + "\n", rep)
    write_json(out.with_suffix(".json"), rep)
    write_text(out.with_suffix(".md"), md)
    print(md)
    return 0


def markdown(rep) -> str:
    L = [f"# Mono calibration benchmark (runecal {rep['runecal']})", "",
         f"Regenerate: `{rep['command']}` ({rep['elapsed_s']:.0f} s on this machine). Raw numbers: "
         "`reports/calibration.json`.", "",
         "Report with figures of the strong session: `reports/calibration/index.html`.", "",
         "Projection error = RMS over a 40x30 grid of the image of estimated minus true projection, after the "
         "rotation fit (as mrcal's projection_diff). RMS per point is OpenCV's definition (per coordinate = "
         "per point / sqrt 2).", "",
         "## A. Rendered sessions: RUNE-129 vs OpenCV chessboard, same poses, sheet and look", "",
         "| camera | target | views | RUNE views used | RUNE dots | RUNE RMS/pt px | RUNE proj. err px | first solve (loop pass 0) proj. err px | "
         "chessboard views | chess RMS/pt px | chess proj. err px | ratio RUNE/chess | RUNE time s (detect+cal) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for a in rep["rendered"]:
        r, c = a["rune"], a["chessboard"]
        ratio = "n/a" if c is None else f"{r['projection_error_px'] / c['projection_error_px']:.2f}"
        L.append(f"| {a['camera']} | {_board(a)} | {a['views']} | {r['views_used']}/{r['views_detected']} | {r['dots_used']} | "
                 f"{r['rms_per_point_px']:.4f} | {r['projection_error_px']:.4f} | {r['zhang_only_projection_error_px']:.4f} | "
                 + ("n/a | n/a | n/a" if c is None else
                    f"{c['views_detected']} | {c['rms_per_point_px']:.4f} | {c['projection_error_px']:.4f}")
                 + f" | {ratio} | {r['time_total_s']:.1f} ({r['time_detect_s']:.1f}+{r['time_calibrate_s']:.1f}) |")
    L += ["", "Parameter errors (estimate - truth):", "",
          "| camera | target | method | " + " | ".join(NAMES) + " |", "|---|---|---|" + "---|" * len(NAMES)]
    for a in rep["rendered"]:
        for meth, d in (("RUNE", a["rune"]), ("chessboard", a["chessboard"])):
            if d is not None:
                L.append(f"| {a['camera']} | {_board(a)} | {meth} | " + " | ".join(f"{d['param_errors'][n]:+.2e}" for n in NAMES) + " |")
    L += ["", "Iterations of the re-localisation loop (error vs truth per pass):", ""]
    for a in rep["rendered"]:
        its = ", ".join(f"{h['iteration']}: {h['error_px']:.4f}" for h in a["rune"]["iterations"])
        L.append(f"- {a['camera']}, {_board(a)}: {its} px; principal point error {a['rune']['zhang_only_pp_error_px']:.3f} -> "
                 f"{a['rune']['pp_error_px']:.3f} px")
    L += ["", "## B. Spread over seeds vs the Cramer-Rao bound", "",
          "Same poses and dots as part A, centre noise = the per-coordinate RMS measured in part A, "
          "synthetic centres (no images). Ratio = sample std over seeds / CRB (target <= 1.25).", "",
          "| camera | target | sigma px | seeds | " + " | ".join(NAMES) + " |", "|---|---|---|---|" + "---|" * len(NAMES)]
    for b in rep["cramer_rao"]:
        L.append(f"| {b['camera']} | {_board(b)} | {b['sigma_px']:.4f} | {b['seeds']} | " + " | ".join(f"{b['ratio'][n]:.2f}" for n in NAMES) + " |")
    L += ["", "## C. Iteration gain on synthetic ellipse centres (strong distortion, 6 mm dots, 0.02 px noise)", "",
          "| seed | iterations | Zhang-only proj. err px | loop proj. err px | gain | pp err before px | pp err after px |",
          "|---|---|---|---|---|---|---|"]
    for c in rep["loop_synthetic"]:
        L.append(f"| {c['seed']} | {c['iterations']} | {c['zhang_only_error_px']:.4f} | {c['loop_error_px']:.4f} | "
                 f"{c['zhang_only_error_px'] / c['loop_error_px']:.1f}x | {c['zhang_only_pp_px']:.3f} | {c['loop_pp_px']:.3f} |")
    L += ["", "## Targets", "",
          "- Accuracy <= 0.5x chessboard: see the ratio column of A.",
          iteration_gain_bullet(rep),
          "- Spread within 1.25x of the CRB: see B.",
          "- 30 images end to end <= 15 s: see the time column of A (strong, 30 views, both targets)."]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
