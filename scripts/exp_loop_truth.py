"""Experiment: does the re-localisation loop bring a photo-look calibration closer to the truth?
-> reports/exp_loop_truth.md + .json

    .venv/bin/python scripts/exp_loop_truth.py [--seeds 0,1,2,3] [--views 20,30] [-j 2]
        [--workdir /tmp/runecal-realism]

The loop is kept when it lowers the residuals (docs/calibrate.md, stage 3); on plain renders
that also brings the camera closer to the truth, but the residuals cannot see a bias that every
view shares. Here the same sessions as ``scripts/bench_realism.py`` (the RUNE-129 A4 board
through the built-in strong lens; ``photo`` = ``Look.preset('photo')``, ``all`` = it with
``Print.preset('laser')``; renders shared with that benchmark's work folder) are calibrated by
``runecal calibrate``'s workflow with its defaults (:func:`runecal.workflows.mono.run_mono`),
and the projection error against the true camera (RMS over a 40x30 grid after the rotation
fit) is measured after the first solve (the detector's bias-corrected centres) and after every
loop pass.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run(spec: tuple[str, str, int, int], jobs: int, workdir: Path) -> dict:
    import bench_realism as B
    from runecal.calibrate.uncertainty import projection_error_vs_truth
    from runecal.camera import read_camera
    from runecal.workflows.mono import run_mono

    cam_name, effect, n_views, seed = spec
    folder, base, *_ = B.row_session(cam_name, effect, n_views, seed, workdir)
    truth = read_camera(folder / "camera.yaml")
    res = run_mono([str(folder)], str(folder / "target.json"), str(base / "out_loop" / "camera.yaml"), jobs=jobs,
                   progress=False, truth=truth)
    r = res.result
    passes = [projection_error_vs_truth(h.camera, truth)[0] for h in r.history]
    return {"camera": cam_name, "effect": effect, "views": n_views, "seed": seed,
            "projection_error_px": passes, "rms_per_coordinate_px": [h.rms_per_coordinate_px for h in r.history],
            "final_px": projection_error_vs_truth(r.camera, truth)[0],
            "loop_kept": len(r.history) > 1 and not any("did not clearly lower" in w for w in r.warnings)}


def write_report(rows: list[dict], command: str, elapsed: float) -> None:
    from runecal import __version__
    from runecal.fileio import write_json, write_text

    method = __doc__.split("\n\n")[2].replace("\n", " ").replace("``", "`")
    L = [f"# The re-localisation loop against the truth on photo-look sessions (runecal {__version__})", "",
         f"Regenerate: `{command}` ({elapsed:.0f} s here). " + method, "",
         "| lens | effect | views | seed | first solve px | after the loop px | loop / first | residuals first -> "
         "loop px | loop kept |", "|---|---|---|---|---|---|---|---|---|"]
    ratios = []
    for r in rows:
        p0, p1 = r["projection_error_px"][0], r["final_px"]
        ratios.append(p1 / p0)
        L.append(f"| {r['camera']} | {r['effect']} | {r['views']} | {r['seed']} | {p0:.4f} | {p1:.4f} | "
                 f"{p1 / p0:.2f} | {r['rms_per_coordinate_px'][0]:.4f} -> {r['rms_per_coordinate_px'][-1]:.4f} | "
                 f"{'yes' if r['loop_kept'] else 'no'} |")
    ratios = np.array(ratios)
    L += ["", f"The loop's result is closer to the truth than the first solve in {int((ratios < 1).sum())} of "
          f"{len(ratios)} sessions; geometric mean of loop / first {np.exp(np.mean(np.log(ratios))):.2f} "
          f"(median {np.median(ratios):.2f}, worst {ratios.max():.2f}).", ""]
    write_json(ROOT / "reports" / "exp_loop_truth.json", {"runecal": __version__, "command": command,
                                                          "elapsed_s": elapsed, "rows": rows})
    write_text(ROOT / "reports" / "exp_loop_truth.md", "\n".join(L))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--views", default="20,30", help="20: photo and all; 30: all (the realism headline)")
    ap.add_argument("--mild", action="store_true", help="also the mild lens (all, 20 views, seed 0)")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--workdir", default="/tmp/runecal-realism")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "scripts"))
    specs = []
    seeds = [int(s) for s in args.seeds.split(",") if s]
    for nv in (int(v) for v in args.views.split(",") if v):
        for e in (("photo", "all") if nv == 20 else ("all",)):
            specs += [("strong", e, nv, s) for s in seeds]
    if args.mild:
        specs.append(("mild", "all", 20, 0))
    t0 = time.perf_counter()
    rows = []
    for i, sp in enumerate(specs):
        print(f"[{i + 1}/{len(specs)}] {sp}", file=sys.stderr, flush=True)
        rows.append(run(sp, args.jobs, Path(args.workdir)))
        write_report(rows, " ".join([".venv/bin/python", "scripts/exp_loop_truth.py"] + list(argv or sys.argv[1:])),
                     time.perf_counter() - t0)
    print(json.dumps({"sessions": len(rows)}), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
