"""The chessboard path on OpenCV's real stereo sample photos -> reports/chessboard_real.{md,json} + figures.

    .venv/bin/python scripts/exp_chessboard_real.py [--data DIR] [--out reports]

Measures: corners found per image (SB / classic), mono calibration per camera with runecal's
machinery (default detector = classic + cornerSubPix with the SB fallback, and SB forced), plain
OpenCV cross-checks (calibrateCamera with cornerSubPix half-windows 5 and 11, the latter
reproducing the dataset README), the stereo rig (runecal.stereo, intrinsics free and fixed;
cv2.stereoCalibrate with fixed intrinsics), and a runecal compare of the two detectors' left
calibrations. Takes about a minute.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


#: The 9 x 6 inner corners in OpenCV's order, in squares (the photos' square size is unknown).
SQUARES = np.zeros((54, 3), np.float32)
SQUARES[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2)


def opencv_mono(files, win):
    """Plain OpenCV on one camera's photos: classic corners, ``cornerSubPix(win)``, ``calibrateCamera``."""
    import cv2

    from runecal.testing.baselines import opencv_chessboard_calibrate

    images = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]
    cal, corners = opencv_chessboard_calibrate(images, SQUARES, (9, 6), (640, 480), method="classic",
                                               subpix_window=win, min_views=1)
    K, dist = cal.camera.K, cal.camera.dist
    return {"win": win, "n": cal.n_views, "rms_per_point_px": cal.rms_per_point_px, "fx": float(K[0, 0]),
            "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]), "dist": dist.tolist(),
            "camera": cal.camera, "corners": corners}


def main(argv=None) -> int:
    from runecal.testing import data_dir

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(data_dir() / "opencv-stereo-chessboard"))
    ap.add_argument("--out", default="reports")
    a = ap.parse_args(argv)
    import cv2

    from runecal import __version__
    from runecal.chessboard import ChessboardParams, detect_chessboard_files, draw_detection, read_gray
    from runecal.workflows.chessboard import run_chessboard, run_chessboard_stereo
    from runecal.compare import compare_sessions, load_session, summary_text, write_report
    from runecal.fileio import write_bytes, write_json, write_text
    from runecal.testing.baselines import opencv_stereo_calibrate

    t0 = time.perf_counter()
    data = Path(a.data)
    out = Path(a.out)
    figs = out / "chessboard_real"
    figs.mkdir(parents=True, exist_ok=True)
    work = figs / "models"  # the calibrations compared below (kept: small)
    L = sorted(data.glob("left*.jpg"))
    R = sorted(data.glob("right*.jpg"))
    res: dict = {"runecal": __version__, "command": "python scripts/exp_chessboard_real.py " + " ".join(argv or sys.argv[1:]),
                 "data": str(data), "n_images": len(L) + len(R)}

    # 1. detection
    det = {}
    for m in ("auto", "sb"):
        det[m] = detect_chessboard_files(L + R, "9x6", ChessboardParams(method=m))
    res["detections"] = [{"image": d.name.split("/")[-1], "found_auto": bool(d), "method_auto": d.method,
                          "subpix_window_auto": d.subpix_window,
                          "reversed_auto": d.reversed, "found_sb": bool(c), "reversed_sb": c.reversed,
                          "parity_contrast": d.parity_contrast, "spacing_px": d.spacing_px, "edge_width_px": d.sharpness_px,
                          "max_sb_vs_classic_px": float(np.abs(d.corners - c.corners).max())}
                         for d, c in zip(det["auto"], det["sb"])]
    img = read_gray(L[0])
    ok, buf = cv2.imencode(".png", draw_detection(img, det["auto"][0]))
    write_bytes(figs / "left01_corners.png", buf.tobytes())

    # 2. mono, runecal machinery
    mono = {}
    for side, files in (("left", L), ("right", R)):
        for m in ("auto", "sb"):
            o = run_chessboard([str(f) for f in files], "9x6", None, str(work / f"{side}_{m}.yaml"),
                               det_params=ChessboardParams(method=m),
                               report=str(figs / f"mono_{side}_{m}") if m == "auto" else None)
            r = o.result
            mono[f"{side}_{m}"] = {"rms_per_point_px": r.rms_per_point_px, "rms_per_coordinate_px": r.rms_per_coordinate_px,
                                   "n_views": int(np.isfinite(r.rt_cam_board[:, 0]).sum()), "n_inliers": r.n_inliers,
                                   "n_rejected_points": len(r.rejected_points),
                                   "intrinsics": dict(zip(["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"],
                                                          map(float, r.intrinsics))),
                                   "sigma": r.sigma, "warnings": list(r.warnings)}
    res["mono"] = mono

    # 3. plain OpenCV cross-check
    cv = {}
    for side, files in (("left", L), ("right", R)):
        for w in (5, 11):
            cv[f"{side}_win{w}"] = opencv_mono(files, w)
    res["opencv_mono"] = {k: {kk: vv for kk, vv in v.items() if kk not in ("camera", "corners")} for k, v in cv.items()}

    # 4. stereo
    st = {}
    for m in ("auto", "sb"):
        for fix in (False, True):
            o = run_chessboard_stereo([str(f) for f in L], [str(f) for f in R], "9x6", None,
                                      str(work / f"rig_{m}_{'fixed' if fix else 'free'}.yaml"),
                                      det_params=ChessboardParams(method=m), fix_intrinsics=fix)
            rr = o.result
            st[f"{m}_{'fixed' if fix else 'free'}"] = {
                "pairs_used": int(rr.pair_used.sum()), "pairs": len(rr.pair_used),
                "pair_reasons": [x for x in rr.pair_reason if x], "rms_per_point_px": rr.rms_per_point_px,
                "rms_per_coordinate_px": rr.rms_per_coordinate_px, "rms_left_px": rr.rms_per_point_left_px,
                "rms_right_px": rr.rms_per_point_right_px, "epipolar_rms_px": rr.epipolar_rms_px,
                "baseline_squares": rr.baseline_mm, "sigma_baseline_squares": rr.sigma_baseline_mm,
                "t_squares": rr.rig.rt_right_left[3:].tolist(), "rejected_corners": rr.rejected_dots}
    l5, r5 = cv["left_win5"], cv["right_win5"]
    l11, r11 = cv["left_win11"], cv["right_win11"]
    for tag, (lo, ro) in (("win5", (l5, r5)), ("win11", (l11, r11))):
        sc = opencv_stereo_calibrate(SQUARES, lo["corners"], ro["corners"], (640, 480), (640, 480),
                                     intrinsics=(lo["camera"], ro["camera"]), flags=cv2.CALIB_FIX_INTRINSIC)
        T = sc.rt_right_left[3:]
        st[f"opencv_stereoCalibrate_fixed_{tag}"] = {"rms_per_point_px": sc.rms_per_point_px,
                                                     "baseline_squares": float(np.linalg.norm(T)), "t_squares": T.tolist()}
    res["stereo"] = st

    # 5. compare: left, classic vs auto (SB) corners
    ca = load_session(work / "left_auto.cameramodel", "left classic")
    cb = load_session(work / "left_sb.cameramodel", "left SB")
    comp = compare_sessions(ca, cb)
    write_report(comp, figs / "compare_left_classic_vs_sb")
    res["compare_summary"] = summary_text(comp)
    res["runtime_s"] = time.perf_counter() - t0
    write_json(out / "chessboard_real.json", res)
    write_text(out / "chessboard_real.md", render_md(res))
    print(f"wrote {out / 'chessboard_real.md'} in {res['runtime_s']:.0f} s")
    return 0


def render_md(r: dict) -> str:
    m, cv, st = r["mono"], r["opencv_mono"], r["stereo"]
    n_auto = sum(d["found_auto"] for d in r["detections"])
    n_cl = sum(d["method_auto"] == "classic" for d in r["detections"])
    n_sb = sum(d["found_sb"] for d in r["detections"])
    rows = "\n".join(f"| {d['image']} | {'yes' if d['found_auto'] else 'NO'} ({d['method_auto']}, half-window "
                     f"{d['subpix_window_auto']} px) | {'yes' if d['found_sb'] else 'NO'} | "
                     f"{'yes' if d['reversed_auto'] else 'no'} / {'yes' if d['reversed_sb'] else 'no'} | "
                     f"{d['parity_contrast']:.0f} | {d['spacing_px']:.1f} | "
                     f"{d['edge_width_px']:.2f} | {d['max_sb_vs_classic_px']:.2f} |" for d in r["detections"])

    def mrow(k):
        x = m[k]
        i, s = x["intrinsics"], x["sigma"]
        label = k.replace("_auto", " classic (default)").replace("_sb", " SB").replace("_", " ")
        return (f"| {label} | {x['rms_per_point_px']:.3f} | {x['rms_per_coordinate_px']:.3f} | "
                f"{x['n_inliers']} ({x['n_rejected_points']} rej.) | {i['fx']:.2f} ± {s['fx']:.2f} | {i['fy']:.2f} ± {s['fy']:.2f} | "
                f"{i['cx']:.2f} ± {s['cx']:.2f} | {i['cy']:.2f} ± {s['cy']:.2f} | {i['k1']:.4f} ± {s['k1']:.4f} | "
                f"{i['k2']:.3f} ± {s['k2']:.3f} |")

    def crow(k):
        x = cv[k]
        return f"| {k.replace('_', ' ')} | {x['rms_per_point_px']:.3f} | {x['fx']:.2f} | {x['fy']:.2f} | {x['cx']:.2f} | {x['cy']:.2f} |"

    def srow(k):
        x = st[k]
        used = f"{x['pairs_used']}/{x['pairs']}" if "pairs" in x else "13/13"
        epi = f"{x['epipolar_rms_px']:.3f}" if "epipolar_rms_px" in x else "-"
        label = k.replace("auto_", "classic (default) ").replace("sb_", "SB ").replace("_", " ")
        return (f"| {label} | {used} | {x['rms_per_point_px']:.3f} | {epi} | {x['baseline_squares']:.4f} | "
                f"({', '.join(f'{v:.3f}' for v in x['t_squares'])}) |")

    return f"""# The chessboard path on real photographs (OpenCV stereo sample)

Regenerate (a few minutes on this machine): `.venv/bin/python scripts/exp_chessboard_real.py`
(runecal {r['runecal']}; data `{r['data']}`; numbers also in `reports/chessboard_real.json`; this run
took {r['runtime_s']:.0f} s).

Data: 26 real 640x480 photos, 13 stereo pairs, 9x6 inner corners. **Square size unknown: the unit
length is 1 square** (intrinsics unaffected; translations and baseline in squares). The board frame
has its origin at the outer corner of the top-left square, in either unit, so that a run with
`--square` gives the same intrinsics and pairs, its lengths multiplied by the square size.
RMS definitions (docs/conventions.md): *per point* = sqrt(mean |q - q_hat|^2) (OpenCV's
`calibrateCamera` value); *per coordinate* = per point / sqrt(2) (mrcal's).

## Corners

Found: **{n_auto}/26** with the default detector (classic `findChessboardCorners` + `cornerSubPix`
with the half-window sized from the corner spacing, min(5, 0.45 x spacing) px; {n_cl} by the
classic detector, {n_auto - n_cl} by the SB fallback), {n_sb}/26 with `findChessboardCornersSB` +
`CALIB_CB_ACCURACY` forced.
Without canonical ordering SB returns every photo in the exact reverse (180-degree) order of the
classic detector (OpenCV issue #22083); runecal puts corner 0 next to the black corner square
(colour parity, cols + rows = 15 odd), so "reversed" is always no for classic and yes for SB and
both give the same physical corners. `SB vs classic` is the largest corner disagreement in the image.

| image | default (method, window) | SB | reversed default / SB | black/white contrast (grey) | min spacing (px) | edge width (px) | SB vs classic (px) |
|---|---|---|---|---|---|---|---|
{rows}

![corners](chessboard_real/left01_corners.png) (left01, default detector, corner 0 ringed in red)

## Mono calibration (runecal machinery: Zhang, mrcal, 4-sigma rejection, sheet deformation auto; opencv5)

| camera, detector | RMS/point px | RMS/coord px | corners used | fx | fy | cx | cy | k1 | k2 |
|---|---|---|---|---|---|---|---|---|---|
{mrow('left_auto')}
{mrow('left_sb')}
{mrow('right_auto')}
{mrow('right_sb')}

(± = 1-sigma from the calibration's covariance, noise estimated from the residuals.)
HTML reports for the default runs: `chessboard_real/mono_left_auto/`, `chessboard_real/mono_right_auto/`.

Plain OpenCV on the same photos (`findChessboardCorners` + `cornerSubPix(winSize=(w, w))` + `calibrateCamera`, per-point RMS):

| run | RMS/point px | fx | fy | cx | cy |
|---|---|---|---|---|---|
{crow('left_win5')}
{crow('left_win11')}
{crow('right_win5')}
{crow('right_win11')}

**Why classic + cornerSubPix is the default.** On rendered boards with known corners
(tests/chessboard/test_detect.py) `cornerSubPix` is within 0.01-0.13 px of the truth while SB with
`CALIB_CB_ACCURACY` errs by 0.2-0.45 px RMS (a bias that depends on the sub-pixel phase). On these
photos SB's corners reach a similar RMS only after runecal's 4-sigma rejection has removed 30-50 of
them (none of the classic corners are rejected). SB remains the fallback: it is the more robust
finder (blur, clutter, low contrast); here the classic detector found every board.

**Difference from the dataset README (0.41 / 0.46 px).** The README's numbers are reproduced exactly by
`cornerSubPix` with half-window 11 (a 23x23 px window, OpenCV's sample setting): on these photos
neighbouring corners are only 21-37 px apart, so the window takes in the next corners' edges and
biases the corners (RMS 0.41 / 0.46 px, fx 536 / 542). runecal sizes the window from the spacing
(half-window 5 px here) and gets the win5 rows. The remaining fx difference between left and right
(533 vs 537) is real: two cameras. runecal's fx on the same classic corners differs from plain
OpenCV's win5 value by under one sigma: runecal also estimates the sheet's deformation (a quadratic
height field chosen by BIC here), which OpenCV takes as flat.

## Stereo (13 pairs)

| run | pairs used | RMS/point px | epipolar RMS px | baseline (squares) | t (squares) |
|---|---|---|---|---|---|
{srow('auto_free')}
{srow('auto_fixed')}
{srow('sb_free')}
{srow('sb_fixed')}
{srow('opencv_stereoCalibrate_fixed_win5')}
{srow('opencv_stereoCalibrate_fixed_win11')}

runecal.stereo's rig solve rejects pairs whose RMS is over 3x the median pair's (pair reasons in
the JSON). The README's 0.45 px is `stereoCalibrate` with fixed intrinsics on the half-window-11
corners (reproduced above); with the spacing-sized window the same OpenCV call gives the win5 row.
The baseline is almost purely horizontal, about 3.3 squares, as the README says.

## Compare: left camera, classic (default) vs SB corners

`runecal compare` of the two left calibrations (same photos, so not independent sessions: the
"difference in sigmas" overstates agreement). Report: `chessboard_real/compare_left_classic_vs_sb/index.html`.

```
{r['compare_summary']}
```

![diff](chessboard_real/compare_left_classic_vs_sb/projection_diff.png)
![unc](chessboard_real/compare_left_classic_vs_sb/uncertainty.png)
"""


if __name__ == "__main__":
    sys.exit(main())
