"""Benchmark of ``runecal check``: false alarms on an unchanged camera, detection of known changes.

    .venv/bin/python scripts/bench_check.py [--quick] [--cal-sessions 20] [--good 10] [--pert 2]
                                            [--real 20] [--rig-cal 10] [-j 2] [--seed 0] [--out reports]
        -> reports/check.md, reports/check.json

Camera: 640x480, f = 520 px, k1 = -0.12 (a small machine-vision camera). Target: one RUNE-129
tag filling an A4 sheet (``targets/rune129_a4_1tag.json``, 79 dots; at 640x480 the dots of the
six-tag board are 1-3 px and too small for the detector). Sessions: 10 views from
``runecal.render.sample_poses``.

Part R (real renders, the whole workflow). One calibration session rendered
(``Look(blur_sigma_px=0.6, noise_sigma=2)``) and calibrated by ``runecal calibrate``'s pipeline
(``run_mono``: two detection passes, re-localisation loop); then ``--real`` check sessions
of the same, unchanged camera and a few of changed cameras, each rendered and checked by
``runecal check``'s workflow (``run_check``: detection with the camera, re-localisation,
tests, re-estimation with the loop). It measures the false alarms of the real detector and the
centre noise of its re-localised dots against the rendered truth (per coordinate), which sets
the noise of part S.

Part S (synthetic detections, the statistics at scale). Rendering 200+ sessions is too slow, and
the tests only see the dots: each session's dots are the exact projections of the target's dot
centres plus Gaussian noise of part R's measured centre noise (``synthetic_observations``). For
each of ``--cal-sessions`` calibrations (``runecal.calibrate.calibrate`` of a separate 10-view
session of the true camera): ``--good`` sessions of the true camera (false alarms) and ``--pert``
sessions for each perturbation (detections): focal length f (fx and fy) +0.05/0.1/0.2 %,
principal point cx +0.5/1/2 px, k1 +2e-4/5e-4/1e-3, and, per calibration, 2/3/4.2/6 of its own
sigmas of f, fx alone, cx and k1. Each session is checked by ``check_observations`` with the
re-estimation (``calibrate``, no loop: synthetic dots have no bias to remove). A session is
"flagged" when the verdict is not *consistent*.

Part T (rig transforms, synthetic). A stereo rig of two 640x480 cameras 120 mm apart
(``sample_stereo_rig``), ``--rig-cal`` calibrations of it (``runecal.rig.calibrate_multi_rig``,
intrinsics free, 10 frames); each checked by ``--rig-good`` new unchanged sessions and
``--rig-pert`` sessions per change (baseline +0.5 mm, +3 and +6 of the calibration's baseline
sigmas, rotation by 6 of its rotation sigmas about the y axis): the transforms re-estimated with
the intrinsics fixed at the calibration's and ``runecal.check.rig.transform_test``.

The statistical limit stated in docs/check.md: at 1 % false alarms a change is detected with
95 % probability only from about 4.2 sigmas of the difference of two calibrations (two-sided
normal test), i.e. ~6 of the calibration's own sigmas when the check session is as large as the
calibration's.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from runecal import __version__  # noqa: E402
from runecal.camera import Camera  # noqa: E402

TARGET = ROOT / "targets" / "rune129_a4_1tag.json"
N_VIEWS = 10
SIGMA_LEVELS = (2.0, 3.0, 4.2, 6.0)
ABS_LEVELS = {"f": (0.0005, 0.001, 0.002), "cx": (0.5, 1.0, 2.0), "k1": (2e-4, 5e-4, 1e-3)}
FAMILIES = ("f", "fx", "cx", "k1")


def true_camera() -> Camera:
    return Camera(K=np.array([[520.0, 0, 321.3], [0, 520.0, 238.7], [0, 0, 1]]),
                  dist=np.array([-0.12, 0.06, 0.0004, -0.0003, 0.0]), size=(640, 480), name="true")


def perturbed(cam: Camera, family: str, size: float) -> Camera:
    """``cam`` with one change: f (fx and fy) x (1 + size), fx x (1 + size), cx + size px, k1 + size."""
    K, d = cam.K.copy(), cam.dist.copy()
    if family == "f":
        K[0, 0] *= 1 + size
        K[1, 1] *= 1 + size
    elif family == "fx":
        K[0, 0] *= 1 + size
    elif family == "cx":
        K[0, 2] += size
    elif family == "k1":
        d[0] += size
    else:
        raise ValueError(family)
    return cam.replace(K=K, dist=d, name=f"{family}{size:+g}")


def sigma_of(cal, family: str) -> float:
    """The calibration's 1-sigma of a perturbation family, in that family's unit."""
    s = cal.sigma
    return {"f": s["fx"] / cal.camera.fx, "fx": s["fx"] / cal.camera.fx, "cx": s["cx"], "k1": s["k1"]}[family]


def _reference(cal):
    from runecal.check import reference_from_camera

    names = ["fx", "fy", "cx", "cy"] + ["k1", "k2", "p1", "p2", "k3"][:len(cal.camera.dist)]
    return reference_from_camera(cal.camera, {"covariance": cal.covariance, "covariance_order": names})


def _one_session(cam, target, seed, sigma):
    from runecal.observations import synthetic_observations
    from runecal.render import sample_poses

    rng = np.random.default_rng(seed)
    rt = sample_poses(cam, target, N_VIEWS, rng)
    return synthetic_observations(cam, target.points, rt, sigma, rng, margin_px=2.0)


def _check_synthetic(ref, cam, target, seed, sigma):
    from runecal.calibrate import CalibrationParams, calibrate
    from runecal.check import ParamTest, check_observations
    from runecal.errors import CalibrationError

    obs = _one_session(cam, target, seed, sigma)
    try:
        b = calibrate(obs, target.points, CalibrationParams(max_iterations=0, focal=ref.camera.fx))
    except CalibrationError as e:
        b = ParamTest(reason=str(e))
    r = check_observations(ref, obs, target.points, recalibration=b)
    pt = r.params_test
    return {"verdict": r.verdict, "global": bool(r.global_.rejected or r.global_.invalid), "spatial": r.spatial.rejected,
            "params": bool(pt and pt.rejected), "moved": pt.moved if pt else [], "noise_ratio": r.global_.noise_ratio,
            "D2": pt.D2 if pt else None}


def synthetic_group(args):
    """One calibration and its check sessions (a worker's task)."""
    from runecal.calibrate import CalibrationParams, calibrate
    from runecal.targets.model import read_target

    a_idx, seed, sigma, n_good, n_pert = args
    target = read_target(TARGET)
    cam = true_camera()
    cal = calibrate(_one_session(cam, target, [seed, a_idx, 0], sigma), target.points,
                    CalibrationParams(max_iterations=0, focal=cam.fx))
    ref = _reference(cal)
    rows = []
    for k in range(n_good):
        rows.append({"cal": a_idx, "family": "none", "level": "none", "size": 0.0, "size_sigma_a": 0.0,
                     **_check_synthetic(ref, cam, target, [seed, a_idx, 1, k], sigma)})
    levels = [(f, "abs", s) for f, ss in ABS_LEVELS.items() for s in ss] + \
             [(f, "sigma", m) for f in FAMILIES for m in SIGMA_LEVELS]
    for li, (fam, kind, val) in enumerate(levels):
        sa = sigma_of(cal, fam)
        size = val if kind == "abs" else val * sa
        for k in range(n_pert):
            out = _check_synthetic(ref, perturbed(cam, fam, size), target, [seed, a_idx, 2, li, k], sigma)
            rows.append({"cal": a_idx, "family": fam, "level": f"{val:g}" + (" sigma" if kind == "sigma" else ""),
                         "size": size, "size_sigma_a": size / sa, **out})
    return {"cal": a_idx, "sigma": dict(cal.sigma), "rows": rows}


# ------------------------------------------------------------------------------------------
# Part T: rig transforms (synthetic)
# ------------------------------------------------------------------------------------------

RIG_LEVELS = (("baseline", "abs", 0.5), ("baseline", "sigma", 3.0), ("baseline", "sigma", 6.0),
              ("rotation", "sigma", 6.0))


def rig_group(args):
    """One stereo-rig calibration (intrinsics free) and its transform checks (intrinsics fixed)."""
    from runecal.camera import R_from_r, r_from_R
    from runecal.check.core import CheckParams
    from runecal.check.rig import transform_test
    from runecal.render import sample_stereo_poses, sample_stereo_rig
    from runecal.rig import MultiRig, MultiRigParams, calibrate_multi_rig, synthetic_frame_observations
    from runecal.rig.results import rig_file_fields
    from runecal.targets.model import read_target

    a_idx, seed, sigma, n_good, n_pert = args
    target = read_target(TARGET)
    cl = true_camera().replace(name="left")
    cr = cl.replace(K=cl.K + np.diag([4.0, 4.0, 0.0]) + np.array([[0, 0, -2.0], [0, 0, 1.5], [0, 0, 0]]),
                    name="right")
    rt_rl = sample_stereo_rig(120.0)
    names = ("left", "right")

    def frames(rt, s):
        rng = np.random.default_rng(s)
        poses = sample_stereo_poses(cl, cr, rt, target, N_VIEWS, rng, out_of_frame_fraction=0.0)
        return synthetic_frame_observations([cl, cr], np.vstack([np.zeros(6), rt]), target.points, poses, sigma,
                                            rng, names=names, margin_px=2.0)

    A = calibrate_multi_rig(frames(rt_rl, [seed, 7, a_idx, 0]), target.points, [cl, cr], MultiRigParams())
    top, per_cam, _ = rig_file_fields(A)
    rig = MultiRig.from_result(A, extra={**top, "cameras_extra": per_cam})
    sb, sr = float(A.sigma_baseline_mm[1]), float(A.sigma_rotation_deg[1])
    rows = []

    def one(rt, s, family, level, size, size_sigma):
        B = calibrate_multi_rig(frames(rt, s), target.points, list(rig.cameras),
                                MultiRigParams(fix_intrinsics=names))
        t = transform_test(rig, B, CheckParams())
        ch = t.changes[0] if t.changes else None
        rows.append({"cal": a_idx, "family": family, "level": level, "size": size, "size_sigma_a": size_sigma,
                     "verdict": t.verdict, "z_baseline": None if ch is None else ch.z,
                     "rotation_sigmas": None if ch is None else ch.rotation_sigmas})

    for k in range(n_good):
        one(rt_rl, [seed, 7, a_idx, 1, k], "none", "none", 0.0, 0.0)
    for li, (fam, kind, val) in enumerate(RIG_LEVELS):
        for k in range(n_pert):
            rt = rt_rl.copy()
            if fam == "baseline":
                d = val if kind == "abs" else val * sb
                rt[3:] *= 1 + d / np.linalg.norm(rt[3:])
                size, ss = d, d / sb
            else:
                ang = np.radians(val * sr)
                rt[:3] = r_from_R(R_from_r([0.0, ang, 0.0]) @ R_from_r(rt[:3]))
                size, ss = val * sr, val
            one(rt, [seed, 7, a_idx, 2, li, k], fam, f"{val:g}" + (" sigma" if kind == "sigma" else " mm"), size, ss)
    return {"cal": a_idx, "sigma_baseline_mm": sb, "sigma_rotation_deg": sr,
            "baseline_error_sigmas": (float(A.baseline_mm[1]) - float(np.linalg.norm(rt_rl[3:]))) / sb, "rows": rows}


def summarise_rig(groups: list) -> dict:
    rows = [r for g in groups for r in g["rows"]]
    good = [r for r in rows if r["family"] == "none"]
    fa = sum(r["verdict"] != "consistent" for r in good)
    out = {"false_alarms": fa, "n_good": len(good), "false_alarm_ci95": _wilson(fa, len(good)),
           "sigma_baseline_mm_median": float(np.median([g["sigma_baseline_mm"] for g in groups])),
           "sigma_rotation_deg_median": float(np.median([g["sigma_rotation_deg"] for g in groups])), "levels": []}
    for fam, kind, val in RIG_LEVELS:
        lev = f"{val:g}" + (" sigma" if kind == "sigma" else " mm")
        rs = [r for r in rows if r["family"] == fam and r["level"] == lev]
        k = sum(r["verdict"] != "consistent" for r in rs)
        out["levels"].append({"family": fam, "level": lev, "n": len(rs), "detected": k, "rate": k / max(len(rs), 1),
                              "ci95": _wilson(k, len(rs)),
                              "size_sigma_a_median": float(np.median([r["size_sigma_a"] for r in rs]))})
    return out


# ------------------------------------------------------------------------------------------
# Part R: real renders
# ------------------------------------------------------------------------------------------

def _render_session(folder: Path, target, cam, seed, look):
    import cv2

    from runecal.render import render_view, sample_poses

    folder.mkdir(parents=True, exist_ok=True)
    rt = sample_poses(cam, target, N_VIEWS, np.random.default_rng(seed))
    truths = {}
    for i, r in enumerate(rt):
        p = folder / f"view_{i:03d}.png"
        img, tr = render_view(target, cam, r, look, np.random.default_rng([*seed, i, 9]))
        cv2.imwrite(str(p), img)
        truths[str(p)] = tr.dot_xy
    return truths


def part_real(work: Path, n_real: int, n_pert_real: int, seed: int, jobs: int) -> dict:
    from runecal.workflows.mono import run_mono
    from runecal.check import CheckParams
    from runecal.workflows.check import run_check
    from runecal.render import Look
    from runecal.targets.model import read_target

    target = read_target(TARGET)
    cam = true_camera()
    look = Look(blur_sigma_px=0.6, noise_sigma=2.0)
    t0 = time.perf_counter()
    _render_session(work / "cal", target, cam, [seed, 100], look)
    cal = run_mono([str(work / "cal")], str(TARGET), str(work / "cal" / "camera.yaml"), jobs=jobs,
                   progress=False)
    res_a = cal.result
    sessions = [("none", 0.0, k) for k in range(n_real)]
    for fam, size in (("f", 0.001), ("cx", 1.0), ("k1", 5e-4)):
        sessions += [(fam, size, k) for k in range(n_pert_real)]
    rows = []
    for fam, size, k in sessions:
        c = cam if fam == "none" else perturbed(cam, fam, size)
        folder = work / f"{fam}_{size:g}_{k:02d}"
        fam_id = 0 if fam == "none" else 1 + FAMILIES.index(fam)
        truths = _render_session(folder, target, c, [seed, 200, fam_id, k], look)
        out = run_check(str(work / "cal" / "camera.yaml"), {"camera": sorted(truths)}, target_path=str(TARGET),
                        params=CheckParams(), jobs=jobs, progress=False)
        r = out.results["camera"]
        errs = []
        for v, name in enumerate(r.observations.names):
            if r.fit.view_used[v]:
                e = r.observations.q[v] - truths[name][r.observations.point_index[v]]
                errs.append(e[r.fit.inlier[v]])
        e = np.concatenate(errs) if errs else np.zeros((0, 2))
        pt = r.params_test
        rows.append({"family": fam, "size": size, "session": k, "verdict": out.verdict, "reasons": list(r.reasons),
                     "views_used": int(r.fit.view_used.sum()), "noise_ratio": r.global_.noise_ratio,
                     "centre_error_rms_per_coordinate_px": float(np.sqrt(np.mean(e ** 2))) if len(e) else None,
                     "residual_rms_per_coordinate_px": r.global_.rms_per_coordinate_px,
                     "params_done": bool(pt), "params_reason": pt.reason, "D2": pt.D2 if pt else None,
                     "moved": pt.moved if pt else [], "spatial": r.spatial.flagged,
                     "z": {row.name: row.z for row in pt.rows} if pt else {}})
        print(f"  real {fam} {size:g} #{k}: {out.verdict} noise x{r.global_.noise_ratio:.2f} "
              f"{'; '.join(r.reasons)[:120]}", file=sys.stderr)
    return {"calibration": {"rms_per_coordinate_px": res_a.rms_per_coordinate_px,
                            "noise_sigma_px": float(res_a.camera.extra["noise_sigma_px"]), "sigma": dict(res_a.sigma),
                            "views_used": int(np.isfinite(res_a.rt_cam_board[:, 0]).sum()),
                            "fx": res_a.camera.fx, "cx": res_a.camera.cx, "k1": float(res_a.camera.dist[0])},
            "rows": rows, "time_s": time.perf_counter() - t0}


# ------------------------------------------------------------------------------------------
# Report
# ------------------------------------------------------------------------------------------

def _wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson interval of a binomial proportion."""
    if n == 0:
        return float("nan"), float("nan")
    z = 1.96
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, c - h), min(1.0, c + h)


def summarise_synthetic(groups: list) -> dict:
    rows = [r for g in groups for r in g["rows"]]
    good = [r for r in rows if r["family"] == "none"]
    fa = sum(r["verdict"] != "consistent" for r in good)
    out = {"false_alarms": fa, "n_good": len(good), "false_alarm_rate": fa / max(len(good), 1),
           "false_alarm_ci95": _wilson(fa, len(good)),
           "false_alarms_by_test": {t: sum(r[t] for r in good) for t in ("global", "spatial", "params")},
           "levels": []}
    keys = []
    for r in rows:
        if r["family"] != "none" and (r["family"], r["level"]) not in keys:
            keys.append((r["family"], r["level"]))
    for fam, lev in keys:
        rs = [r for r in rows if r["family"] == fam and r["level"] == lev]
        k = sum(r["verdict"] != "consistent" for r in rs)
        named = sum(any(m.split(" ")[0] in {"f": ("fx", "fy"), "fx": ("fx",), "cx": ("cx",), "k1": ("k1",)}[fam]
                        for m in r["moved"]) for r in rs)
        out["levels"].append({"family": fam, "level": lev, "n": len(rs), "detected": k, "rate": k / len(rs),
                              "ci95": _wilson(k, len(rs)), "named": named,
                              "size_median": float(np.median([r["size"] for r in rs])),
                              "size_sigma_a_median": float(np.median([r["size_sigma_a"] for r in rs])),
                              "by_test": {t: sum(r[t] for r in rs) for t in ("global", "spatial", "params")}})
    return out


_FAM_TEXT = {"f": "focal f (fx, fy)", "fx": "fx alone", "cx": "principal point cx", "k1": "k1"}


def _size_text(fam: str, lev: str, size: float) -> str:
    if lev.endswith("sigma"):
        return f"{lev}"
    return {"f": f"+{100 * size:.2g} %", "fx": f"+{100 * size:.2g} %", "cx": f"+{size:g} px", "k1": f"+{size:g}"}[fam]


def markdown(rep: dict) -> str:
    S, R = rep["synthetic"], rep.get("real")
    p = rep["parameters"]
    L = ["# runecal check: false alarms and detection of known changes", "",
         f"runecal {rep['runecal']}; command `{rep['command']}`; {rep['elapsed_s']:.0f} s on "
         f"{rep['machine']}. Regenerate with that command (seeds from `--seed {p['seed']}`).", "",
         f"Camera 640x480, f = 520 px, k1 = -0.12; target `targets/rune129_a4_1tag.json` (one RUNE-129 tag filling "
         f"A4, 79 dots); {N_VIEWS} views per session (`sample_poses`); `CheckParams()` defaults (alpha = 0.01: "
         "global test 0.0025, spatial 0.0025, parameters 0.005). Method: `scripts/bench_check.py` docstring; "
         "tests: docs/check.md.", ""]
    if R:
        rows = R["rows"]
        good = [r for r in rows if r["family"] == "none"]
        fa = sum(r["verdict"] != "consistent" for r in good)
        ce = [r["centre_error_rms_per_coordinate_px"] for r in good if r["centre_error_rms_per_coordinate_px"]]
        C = R["calibration"]
        tc = true_camera()
        zt = {"fx": (C["fx"] - tc.fx) / C["sigma"]["fx"], "cx": (C["cx"] - tc.cx) / C["sigma"]["cx"],
              "k1": (C["k1"] - tc.dist[0]) / C["sigma"]["k1"]}
        L += ["## R. Real renders, the whole workflow (`run_check`: detector, re-localisation, loop)", "",
              f"Calibration (rendered, `run_mono`): {C['views_used']} views, noise "
              f"{C['noise_sigma_px']:.4f} px per coordinate, sigma fx {C['sigma']['fx']:.3f} px, "
              f"cx {C['sigma']['cx']:.3f} px, k1 {C['sigma']['k1']:.2g}; its own error against the truth: fx "
              f"{zt['fx']:+.1f}, cx {zt['cx']:+.1f}, k1 {zt['k1']:+.1f} of its sigmas. Every session of this part "
              "is checked against this one calibration, so its false-alarm rate is conditional on that error "
              "(part S draws a new calibration for every 10 sessions).", "",
              f"- unchanged camera: **{fa} false alarm{'s' if fa != 1 else ''} in {len(good)} sessions**; noise ratio (residuals / the "
              f"calibration's noise) median {np.median([r['noise_ratio'] for r in good]):.2f}, range "
              f"{min(r['noise_ratio'] for r in good):.2f}-{max(r['noise_ratio'] for r in good):.2f};",
              f"- centre error of the re-localised dots against the rendered truth: "
              f"{np.median(ce):.4f} px per coordinate (median over sessions; part S uses "
              f"{rep['parameters']['sigma_px']:.4f} px).", ""]
        reasons = [f"{r['family']} {r['size']:g} #{r['session']}: {'; '.join(r['reasons'])}" for r in rows
                   if r["verdict"] != "consistent" and r["family"] == "none"]
        if reasons:
            L += ["False alarms:", ""] + [f"- {x}" for x in reasons] + [""]
        L += ["| change | sessions | flagged | parameter named | z of the changed parameter (median) |", "|---|---|---|---|---|"]
        for fam, size in sorted({(r["family"], r["size"]) for r in rows if r["family"] != "none"}):
            rs = [r for r in rows if r["family"] == fam and r["size"] == size]
            par = {"f": "fx", "cx": "cx", "k1": "k1"}[fam]
            zs = [r["z"].get(par) for r in rs if r["z"].get(par) is not None]
            named = sum(any(m.split(" ")[0] in ({"fx", "fy"} if fam == "f" else {par}) for m in r["moved"]) for r in rs)
            L.append(f"| {_FAM_TEXT[fam]} {_size_text(fam, '', size)} | {len(rs)} | "
                     f"{sum(r['verdict'] != 'consistent' for r in rs)} | {named} | "
                     f"{np.median(zs):+.1f} |" if zs else f"| {_FAM_TEXT[fam]} {size:g} | {len(rs)} | - | - | - |")
        L.append("")
    lo, hi = S["false_alarm_ci95"]
    L += ["## S. Synthetic detections (exact projections + Gaussian noise of part R's centre error)", "",
          f"{p['cal_sessions']} calibrations x ({p['good']} unchanged + {p['pert']} per change) sessions; noise "
          f"{p['sigma_px']:.4f} px per coordinate.", "",
          f"- **false alarms: {S['false_alarms']} / {S['n_good']} = {100 * S['false_alarm_rate']:.2f} %** (95 % interval "
          f"{100 * lo:.2f}-{100 * hi:.2f} %; target <= 1 %); by test: global {S['false_alarms_by_test']['global']}, "
          f"spatial {S['false_alarms_by_test']['spatial']}, parameters {S['false_alarms_by_test']['params']}.", "",
          "Detection rate (verdict not consistent) per change; size in the calibration's own sigma of that "
          "parameter (median over calibrations; for f and fx: sigma(fx) / fx); 'named' = the changed parameter "
          "listed as moved.", "",
          "| change | size | size / sigma_A | sessions | detected | 95 % interval | named | by test (global / spatial / params) |",
          "|---|---|---|---|---|---|---|---|"]
    for lv in S["levels"]:
        a, b = lv["ci95"]
        L.append(f"| {_FAM_TEXT[lv['family']]} | {_size_text(lv['family'], lv['level'], lv['size_median'])} | "
                 f"{lv['size_sigma_a_median']:.1f} | {lv['n']} | **{100 * lv['rate']:.0f} %** | {100 * a:.0f}-{100 * b:.0f} % | "
                 f"{lv['named']} | {lv['by_test']['global']} / {lv['by_test']['spatial']} / {lv['by_test']['params']} |")
    T = rep.get("rig")
    if T:
        lo_t, hi_t = T["false_alarm_ci95"]
        L += ["", "## T. Stereo rig transforms (synthetic, `transform_test`)", "",
              f"Two 640x480 cameras 120 mm apart (`sample_stereo_rig`), {p.get('rig_cal', 0)} rig calibrations "
              f"(`calibrate_multi_rig`, intrinsics free; median sigma of the baseline "
              f"{T['sigma_baseline_mm_median']:.4f} mm, of the rotation {T['sigma_rotation_deg_median']:.5f} deg), each "
              f"checked by new {N_VIEWS}-frame sessions with the intrinsics fixed at the calibration's "
              "(the transform test alone, not the per-camera checks).", "",
              f"- false alarms: **{T['false_alarms']} / {T['n_good']}** (95 % interval {100 * lo_t:.1f}-{100 * hi_t:.1f} %).",
              ""] + ["| change | size / sigma_A | sessions | detected | 95 % interval |", "|---|---|---|---|---|"] + [
              f"| {lv['family']} {lv['level']} | {lv['size_sigma_a_median']:.1f} | {lv['n']} | **{100 * lv['rate']:.0f} %** | "
              f"{100 * lv['ci95'][0]:.0f}-{100 * lv['ci95'][1]:.0f} % |" for lv in T["levels"]]
    three = [lv for lv in S["levels"] if lv["level"] == "3 sigma"]
    six = [lv for lv in S["levels"] if lv["level"] == "6 sigma"]
    ok3 = [lv for lv in three if lv["rate"] >= 0.95]
    L += ["", "## Targets", "",
          f"- false alarms <= 1 % over >= 200 unchanged sessions: "
          f"**{'met' if S['false_alarm_rate'] <= 0.01 and S['n_good'] >= 200 else 'not met'}** "
          f"({S['false_alarms']} / {S['n_good']} synthetic"
          + (f"; real renders {sum(r['verdict'] != 'consistent' for r in R['rows'] if r['family'] == 'none')} / "
             f"{sum(r['family'] == 'none' for r in R['rows'])}, against one calibration" if R else "") + ").",
          "- changes of 3 of the calibration's sigmas detected >= 95 %: "
          + ("**met** for " + ", ".join(_FAM_TEXT[lv["family"]] for lv in ok3) if ok3 else "**met for none**")
          + ("; **not met** for " + ", ".join(f"{_FAM_TEXT[lv['family']]} ({100 * lv['rate']:.0f} %)"
                                               for lv in three if lv["rate"] < 0.95) if len(ok3) < len(three) else "")
          + ". How many sigmas a change is depends on its direction. fx alone and k1 alone break the "
          "calibration's correlations (fx with fy; k1 with k2 and k3): in the joint (Mahalanobis) sense they are "
          "many more than 3 sigmas from the calibration, and are found. The focal length of both axes moves along "
          "the calibration's least certain direction, where the marginal sigma is the whole story: 3 calibration "
          "sigmas are 3 / sqrt(2) = 2.1 sigmas of the difference of two equal sessions, and even a test of that one "
          "parameter, known in advance, at 1 % false alarms (|z| > 2.58) finds it with probability "
          "P(Z > 2.58 - 2.12) = 32 %. So no test at <= 1 % false alarms meets this target for such changes; 95 % "
          "needs 2.58 + 1.64 = 4.2 combined sigmas, ~6 calibration sigmas with equal sessions (measured at 6 sigma: "
          + ", ".join(f"{_FAM_TEXT[lv['family']]} {100 * lv['rate']:.0f} %" for lv in six)
          + "), or a check session k times as large as the calibration: 4.2 sqrt(1 + 1/k) combined sigmas. The "
          "principal point lies in between (partly correlated with the views' rotations).",
          "- the target's changes (f +0.05/0.1/0.2 %, principal point 0.5/1/2 px, k1): in the table; their "
          "size in sigmas depends on the session (here the calibration's sigma(fx)/fx is "
          f"{100 * np.median([g['sigma']['fx'] for g in rep['synthetic_groups_sigma']]) / 520:.3f} %).", ""]
    return "\n".join(L) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few sessions only (smoke test)")
    ap.add_argument("--cal-sessions", type=int, default=20)
    ap.add_argument("--good", type=int, default=10, help="unchanged sessions per calibration")
    ap.add_argument("--pert", type=int, default=2, help="sessions per change and calibration")
    ap.add_argument("--real", type=int, default=20, help="rendered unchanged sessions (part R)")
    ap.add_argument("--real-pert", type=int, default=3, help="rendered sessions per change (part R)")
    ap.add_argument("--sigma", type=float, default=None,
                    help="centre noise of part S, px per coordinate (default: part R's measurement)")
    ap.add_argument("--rig-cal", type=int, default=10, help="stereo rig calibrations (part T)")
    ap.add_argument("--rig-good", type=int, default=10, help="unchanged rig sessions per calibration")
    ap.add_argument("--rig-pert", type=int, default=3, help="rig sessions per change and calibration")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "reports"))
    ap.add_argument("--work", default="/tmp/runecal-bench-check")
    ap.add_argument("--report-only", action="store_true", help="rewrite the .md from the existing .json")
    ap.add_argument("--merge", nargs="+", metavar="JSON", default=None,
                    help="R.json S.json [T.json]: write --out/check.json and .md from a part-R run "
                         "(--cal-sessions 0 --rig-cal 0), a part-S run (--real 0 --rig-cal 0) and a part-T run, "
                         "e.g. run side by side")
    args = ap.parse_args()
    if args.merge:
        import json

        from runecal.fileio import write_json, write_text

        docs = [json.loads(Path(p).read_text()) for p in args.merge]
        r, s_ = docs[0], docs[1]
        rep = dict(s_)
        rep["real"] = r["real"]
        rep["command"] = "; ".join(d["command"] for d in docs) + "; merged by python scripts/bench_check.py --merge " \
            + " ".join(args.merge)
        rep["elapsed_s"] = max(d["elapsed_s"] for d in docs)
        rep["parameters"] = {**s_["parameters"], "real": r["parameters"]["real"],
                             "real_pert": r["parameters"]["real_pert"]}
        if len(docs) > 2:
            t = docs[2]
            rep["rig"], rep["rig_rows"] = t.get("rig"), t.get("rig_rows", [])
            rep["parameters"].update({k: t["parameters"][k] for k in ("rig_cal", "rig_good", "rig_pert")})
        write_json(Path(args.out) / "check.json", rep)
        write_text(Path(args.out) / "check.md", markdown(rep))
        return 0
    if args.report_only:
        import json

        from runecal.fileio import write_text

        name = "check_quick" if args.quick else "check"
        rep = json.loads((Path(args.out) / f"{name}.json").read_text())
        write_text(Path(args.out) / f"{name}.md", markdown(rep))
        return 0
    if args.quick:
        args.cal_sessions, args.good, args.pert, args.real, args.real_pert = 2, 3, 1, 2, 1
        args.rig_cal, args.rig_good, args.rig_pert = 1, 2, 1
    t0 = time.perf_counter()
    import platform
    import shlex

    from runecal.fileio import write_json, write_text

    rep: dict = {"runecal": __version__, "command": " ".join(["python scripts/bench_check.py"]
                                                             + [shlex.quote(a) for a in sys.argv[1:]]),
                 "machine": f"{platform.machine()} {os.cpu_count()} cores"}
    real = None
    if args.real > 0:
        print("part R: real renders", file=sys.stderr)
        real = part_real(Path(args.work), args.real, args.real_pert, args.seed, 1)
    sigma = args.sigma
    if sigma is None:
        ce = [r["centre_error_rms_per_coordinate_px"] for r in (real or {}).get("rows", [])
              if r["family"] == "none" and r["centre_error_rms_per_coordinate_px"]]
        sigma = float(np.median(ce)) if ce else 0.007
    print(f"part S: synthetic, sigma {sigma:.4f} px", file=sys.stderr)
    tasks = [(a, args.seed, sigma, args.good, args.pert) for a in range(args.cal_sessions)]
    groups = []
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=args.jobs) as ex:
            for g in ex.map(synthetic_group, tasks):
                groups.append(g)
                print(f"  calibration {g['cal']} done", file=sys.stderr)
    else:
        for t in tasks:
            groups.append(synthetic_group(t))
            print(f"  calibration {t[0]} done", file=sys.stderr)
    rig_groups = []
    if args.rig_cal > 0:
        print(f"part T: rig transforms, sigma {sigma:.4f} px", file=sys.stderr)
        for a in range(args.rig_cal):
            rig_groups.append(rig_group((a, args.seed, sigma, args.rig_good, args.rig_pert)))
            print(f"  rig calibration {a} done", file=sys.stderr)
    rep["rig"] = summarise_rig(rig_groups) if rig_groups else None
    rep["rig_rows"] = [r for g in rig_groups for r in g["rows"]]
    rep["parameters"] = {"seed": args.seed, "cal_sessions": args.cal_sessions, "good": args.good, "pert": args.pert,
                         "real": args.real, "real_pert": args.real_pert, "sigma_px": sigma, "views": N_VIEWS,
                         "rig_cal": args.rig_cal, "rig_good": args.rig_good, "rig_pert": args.rig_pert,
                         "sigma_levels": list(SIGMA_LEVELS), "abs_levels": ABS_LEVELS,
                         "camera": true_camera().to_dict(), "target": str(TARGET.relative_to(ROOT))}
    rep["real"] = real
    rep["synthetic"] = summarise_synthetic(groups)
    rep["synthetic_groups_sigma"] = [{"cal": g["cal"], "sigma": g["sigma"]} for g in groups]
    rep["synthetic_rows"] = [r for g in groups for r in g["rows"]]
    rep["elapsed_s"] = time.perf_counter() - t0
    out = Path(args.out)
    name = "check_quick" if args.quick else "check"
    write_json(out / f"{name}.json", rep)
    write_text(out / f"{name}.md", markdown(rep))
    print(f"wrote {out / (name + '.md')}, {out / (name + '.json')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
