"""RUNE board vs chessboard on one (rendered) camera, through `runecal compare --rune ... --chessboard ...`.

    .venv/bin/python scripts/exp_compare_rendered.py [--views N] [--seed S] [--workdir DIR]

Renders two sessions of the built-in 'mild' camera with the same pose sampler, distance and tilt
range and the same look (blur 0.6 px, noise 2 grey levels): the shipped RUNE-129 A4 board and
the shipped 9x6 / 25 mm chessboard; then runs the one-go comparison, which calibrates both with
the same machinery (opencv5) and compares the two models. Writes reports/compare_rendered.md and
.json (with the truth beside both estimates) and the comparison figures under
reports/compare_rendered/.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=10)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--workdir", default="/tmp/runecal-compare-rendered")
    args = ap.parse_args()

    from runecal import __version__
    from runecal.camera import builtin_camera, read_camera
    from runecal.fileio import write_json, write_text

    exe = [sys.executable, "-m", "runecal"]
    wd = Path(args.workdir)
    if wd.exists():
        shutil.rmtree(wd)
    common = ["--camera", "builtin:mild", "--views", str(args.views), "--seed", str(args.seed),
              "--tilt-deg", "5", "45", "--distance-mm", "350", "600"]
    cmds = [
        exe + ["render", "--target", str(ROOT / "targets/rune129_a4.json"), *common, "-o", str(wd / "rune")],
        exe + ["render", "--target", str(ROOT / "targets/chessboard_9x6_25mm.json"), *common, "--out-of-frame", "0",
               "-o", str(wd / "chess")],
        exe + ["compare", "--rune", str(wd / "rune"), "--target", str(ROOT / "targets/rune129_a4.json"),
               "--chessboard", str(wd / "chess"), "--board", "9x6", "--square", "25",
               "--report", str(wd / "report"), "--out", str(wd / "out")],
    ]
    t0 = time.perf_counter()
    outputs = []
    for c in cmds:
        print("$", " ".join(c), file=sys.stderr)
        r = subprocess.run(c, capture_output=True, text=True)
        if r.returncode != 0:
            print(r.stdout + r.stderr, file=sys.stderr)
            return r.returncode
        outputs.append(r.stdout)
    elapsed = time.perf_counter() - t0
    truth = builtin_camera("mild")
    est = {}
    for name in ("rune", "chessboard"):
        y = wd / "out" / f"{name}.yaml"
        cam = read_camera(y) if y.is_file() else None
        est[name] = None if cam is None else {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
                                              "dist": cam.dist.tolist()}
    rep_dir = ROOT / "reports" / "compare_rendered"
    if rep_dir.exists():
        shutil.rmtree(rep_dir)
    shutil.copytree(wd / "report", rep_dir)
    cmd = f".venv/bin/python scripts/exp_compare_rendered.py --views {args.views} --seed {args.seed}"
    rows = ["| | fx | fy | cx | cy | k1 |", "|---|---|---|---|---|---|",
            f"| truth | {truth.fx:.3f} | {truth.fy:.3f} | {truth.cx:.3f} | {truth.cy:.3f} | {truth.dist[0]:.5f} |"]
    for name, e in est.items():
        if e:
            rows.append(f"| {name} | {e['fx']:.3f} | {e['fy']:.3f} | {e['cx']:.3f} | {e['cy']:.3f} | {e['dist'][0]:.5f} |")
    md = [f"# RUNE board vs chessboard on one camera (runecal {__version__})", "",
          f"Regenerate: `{cmd}` ({elapsed:.0f} s here). Seed {args.seed}; built-in 'mild' camera (1280x960, "
          "f = 1000 px, k1 = -0.10); both sessions: the same pose sampler with distance 350-600 mm and tilt "
          "5-45 deg, blur 0.6 px, noise 2 grey levels; the chessboard session keeps the whole board in frame "
          "(OpenCV's detectors need it), the RUNE session does not. Both are calibrated by the same runecal "
          "machinery (opencv5, robust stage; RUNE adds the re-localisation loop).", "",
          "Estimates against the truth:", "", *rows, "",
          "Output of `runecal compare` (the comparison report with maps is in `reports/compare_rendered/`):", "",
          "```", outputs[-1].rstrip(), "```", ""]
    write_text(ROOT / "reports" / "compare_rendered.md", "\n".join(md))
    write_json(ROOT / "reports" / "compare_rendered.json",
               {"runecal": __version__, "command": cmd, "seed": args.seed, "views": args.views,
                "truth": {"fx": truth.fx, "fy": truth.fy, "cx": truth.cx, "cy": truth.cy, "dist": truth.dist.tolist()},
                "estimates": est, "compare_stdout": outputs[-1],
                "compare": json.loads((wd / "report" / "compare.json").read_text())
                if (wd / "report" / "compare.json").is_file() else None})
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
