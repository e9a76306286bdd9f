"""Real data: mrcal's own 24 MP wide-lens chessboard session, re-solved by runecal -> reports/mrcal_tour.md + .json.

    .venv/bin/python scripts/exp_mrcal_tour.py [--models none,bow,quadratic,auto]

The observations are those inside ``../shared/data/mrcal-tour-real-board/opencv8-0.cameramodel``
(186 views of a 10 x 10 chessboard, 18,597 corners; read by
:func:`runecal.chessboard.mrcal_inputs.read_mrcal_board_session`). runecal's calibration
(:func:`runecal.calibrate.calibrate`, opencv8, its own k-sigma rejection and target deformation
models) starts from mrcal's solution (``seed``: this compares the optimum, not the
initialisation) and is compared with mrcal's answer:

- residual RMS per coordinate, rejected corners;
- the board deformation against mrcal's ``calobject_warp`` (mrcal's shape, a parabola in x and in
  y over the corner grid, is runecal's ``bow`` model; ``c20 = -warp_x``, ``c02 = -warp_y``);
- the projection difference between the two models (``mrcal.projection_diff``, RMS and median over
  a 60-wide grid, within the observed area) against mrcal's own projection uncertainty
  (``mrcal.projection_uncertainty``, worst direction, at infinity) over the same grid.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from runecal.testing import data_dir

ROOT = Path(__file__).resolve().parents[1]
DATA = data_dir() / "mrcal-tour-real-board" / "opencv8-0.cameramodel"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="none@50,bow@50,quadratic@50,auto@50,none,bow,auto",
                    help="runecal deformation models, each optionally @K: its k-sigma rejection threshold "
                         "(default 4; 50 keeps every corner, as mrcal's solve did with its 3 outliers)")
    ap.add_argument("--data", default=str(DATA))
    args = ap.parse_args(argv)
    import mrcal

    from runecal import __version__
    from runecal.calibrate.solve import CalibrationParams, calibrate
    from runecal.chessboard.mrcal_inputs import read_mrcal_board_session
    from runecal.fileio import write_json, write_text

    if not Path(args.data).exists():
        print(f"exp_mrcal_tour: {args.data} not found (the shared data folder)", file=sys.stderr)
        return 2
    s = read_mrcal_board_session(args.data)
    m_ref = mrcal.cameramodel(args.data)
    oi = m_ref.optimization_inputs()
    rt = np.array(oi["rt_ref_frame"], float)
    rt[:, 3:] *= 1000.0  # m -> mm
    W, H = s.observations.image_size
    # the observed area: grid cells that hold corners
    q_all = np.concatenate(s.observations.q)
    gw = 60
    gh = int(round(gw * H / W))
    cells = np.zeros((gh, gw), bool)
    ci = np.clip((q_all[:, 0] / W * gw).astype(int), 0, gw - 1)
    cj = np.clip((q_all[:, 1] / H * gh).astype(int), 0, gh - 1)
    cells[cj, ci] = True
    unc = mrcal.projection_uncertainty(
        mrcal.unproject(np.stack(np.meshgrid((np.arange(gw) + 0.5) * W / gw, (np.arange(gh) + 0.5) * H / gh),
                                 axis=-1).astype(float), *m_ref.intrinsics(), normalize=True),
        model=m_ref, atinfinity=True, what="worstdirection-stdev")
    rows = []
    t_all = time.perf_counter()
    for spec in args.models.split(","):
        name, _, k = spec.partition("@")
        k_sigma = float(k) if k else 4.0
        t0 = time.perf_counter()
        # an explicit k-sigma keeps every corner at mrcal's own weights, as mrcal solves them (no
        # noise model); the default rejection runs with runecal's noise model
        r = calibrate(s.observations, s.points, CalibrationParams(model="opencv8", deformation=name, max_iterations=0,
                                                                  k_sigma=k_sigma, view_k_sigma=max(2.5, k_sigma),
                                                                  max_view_outlier_fraction=0.9 if k else 0.3,
                                                                  view_noise=not k),
                      sheet_size=s.grid_extent_mm, seed=(s.intrinsics, rt))
        dt = time.perf_counter() - t0
        m_ours = r.mrcal_model
        difflen, _, q0, _ = mrcal.projection_diff((m_ours, m_ref), gridn_width=gw, use_uncertainties=False,
                                                  distance=None)
        d = difflen.reshape(gh, gw)[cells]
        fit = r.deformation
        row = {"model": name, "k_sigma": k_sigma, "weights": "mrcal's" if k else "noise model", "chosen": fit.model.name if fit else "none", "time_s": dt,
               "rms_per_coordinate_px": r.rms_per_coordinate_px, "rejected": len(r.rejected_points),
               "views_used": int(np.isfinite(r.rt_cam_board[:, 0]).sum()),
               "intrinsics": r.camera.K[[0, 1, 0, 1], [0, 1, 2, 2]].tolist(),
               "diff_rms_px": float(np.sqrt(np.mean(d ** 2))), "diff_median_px": float(np.median(d)),
               "diff_over_uncertainty_median": float(np.median(d / unc[cells]))}
        if fit:
            dd = dict(fit.deformation.height)
            names = fit.model.param_names
            sig = dict(zip(names, fit.sigma))
            row["c20_mm"], row["c02_mm"] = dd.get((2, 0), 0.0), dd.get((0, 2), 0.0)
            row["c20_sigma_mm"], row["c02_sigma_mm"] = sig.get("c20"), sig.get("c02")
            row["scale_ratio_ppm"] = 1e6 * (fit.deformation.scale_x / fit.deformation.scale_y - 1)
            row["summary"] = fit.summary()
        rows.append(row)
        print(f"{name}: {row}", file=sys.stderr, flush=True)
    elapsed = time.perf_counter() - t_all
    ref = {"intrinsics": s.intrinsics[:4].tolist(), "warp_mm": s.warp_mm.tolist(),
           "c20_mm": -float(s.warp_mm[0]), "c02_mm": -float(s.warp_mm[1]),
           "uncertainty_median_px": float(np.median(unc[cells])), "outliers": s.n_outliers}
    cmd = "scripts/exp_mrcal_tour.py " + " ".join(sys.argv[1:])
    lines = [f"# mrcal's real wide-lens chessboard session, re-solved by runecal ({__version__})", "",
             f"Regenerate: `.venv/bin/python {cmd}` ({elapsed / 60:.1f} min here). Data: "
             "`../shared/data/mrcal-tour-real-board/opencv8-0.cameramodel` (186 real views, 18,597 corners, "
             "6016x4016, opencv8). runecal starts from mrcal's solution and solves the same corners with its own "
             "rejection and target model; see the script's docstring. Weights: \"mrcal's\" = the corners' weights from "
             "the .cameramodel, as mrcal solved them; \"noise model\" = runecal's default "
             "(CalibrationParams.view_noise: each view weighted by its own residual level).", "",
             f"mrcal: fx fy cx cy = {', '.join(f'{v:.2f}' for v in ref['intrinsics'])}; board warp "
             f"{ref['warp_mm'][0]:+.3f} / {ref['warp_mm'][1]:+.3f} mm (= c20 {ref['c20_mm']:+.3f}, c02 "
             f"{ref['c02_mm']:+.3f} mm in runecal's terms); its projection uncertainty (worst direction, median over "
             f"the observed area) {ref['uncertainty_median_px']:.3f} px.", "",
             "| runecal model | k-sigma | weights | chosen | RMS/coord px | rejected corners | c20 mm | c02 mm | x/y scale ppm | "
             "projection diff to mrcal: RMS / median px | median diff / mrcal's uncertainty |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c20 = "-" if "c20_mm" not in r else f"{r['c20_mm']:+.3f} +- {r['c20_sigma_mm'] or 0:.3f}"
        c02 = "-" if "c02_mm" not in r else f"{r['c02_mm']:+.3f} +- {r['c02_sigma_mm'] or 0:.3f}"
        sc = "-" if "scale_ratio_ppm" not in r or r["chosen"] in ("bow",) else f"{r['scale_ratio_ppm']:+.0f}"
        lines.append(f"| {r['model']} | {r['k_sigma']:g} | {r['weights']} | {r['chosen']} | {r['rms_per_coordinate_px']:.4f} | {r['rejected']} | {c20} | "
                     f"{c02} | {sc} | {r['diff_rms_px']:.3f} / {r['diff_median_px']:.3f} | "
                     f"{r['diff_over_uncertainty_median']:.2f} |")
    lines.append("")
    write_json(ROOT / "reports" / "mrcal_tour.json", {"runecal": __version__, "command": cmd, "mrcal": ref,
                                                      "rows": rows, "elapsed_s": elapsed})
    write_text(ROOT / "reports" / "mrcal_tour.md", "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
