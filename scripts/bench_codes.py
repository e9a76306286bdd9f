"""Benchmark the RUNE code decoders: speed, and miscorrection beyond capability.

    .venv/bin/python scripts/bench_codes.py [--n-speed 400] [--n-beyond 400] [--seed 12345]
                                            [--out reports/codes]

Writes ``<out>.md`` and ``<out>.json`` (default reports/codes.md, reports/codes.json) with the
runecal version, parameters, seeds, machine and the command that regenerates them.

Measured, per family:

* decode time per call (mean / median / p95, ms) and decodes per second for clean words, half
  capability, the paper's limit and the code's limit (``2 t + e <= d - 1``), plus the cost of
  the exhaustive nearest-codeword search (RUNE-129 exact margin);
* beyond capability: the fraction of corrupted tags that are refused, miscorrected (decoded
  to a wrong id or rotation) or decoded right;
* random words: the measured false-decode rate against its exact value
  ``(q^k - q) V(43, t) / q^43`` (Hamming balls of radius t <= (d-1)/2 are disjoint);
* RUNE-43 under calibration's acceptance rule
  (``runecal.calibrate.checks.RUNE43_MAX_ERRORS``): of words with 7-15 errors, the wrong ids
  the decoder returns, and those the rule still accepts without the board geometry (decoded
  with at most the bound's errors).

Target: <= 1 ms per decode.
"""

from __future__ import annotations

import argparse
import platform
import shlex
import sys
import time
from math import comb
from pathlib import Path


def corrupt(fam, rng, t, e, np):
    ident = int(rng.choice(fam.ids))
    rot = int(rng.integers(43))
    obs = np.roll(fam.codeword(ident), -rot)
    pos = rng.permutation(43)
    ep, er = pos[:t], pos[t:t + e]
    obs[ep] = (obs[ep] + rng.integers(1, fam.q, size=t)) % fam.q
    obs[er] = -1
    return obs, ident, rot


def time_case(fam, t, e, n, rng, np, params=None):
    obss = [corrupt(fam, rng, t, e, np) for _ in range(n)]
    dt, cpu, right = [], [], 0
    methods = {}
    for obs, ident, rot in obss:
        c0 = time.process_time()
        t0 = time.perf_counter()
        d = fam.decode(obs, params)
        dt.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        right += bool(d) and d.id == ident and d.rotation == rot
        methods[d.method or "-"] = methods.get(d.method or "-", 0) + 1
    dt, cpu = np.array(dt) * 1e3, np.array(cpu) * 1e3
    return {"t": t, "e": e, "n": n, "cpu_mean_ms": float(cpu.mean()),
            "cpu_median_ms": float(np.median(cpu)), "cpu_p95_ms": float(np.percentile(cpu, 95)),
            "wall_mean_ms": float(dt.mean()), "wall_median_ms": float(np.median(dt)),
            "decodes_per_cpu_s": float(1e3 / cpu.mean()), "right": int(right),
            "methods": methods}


def beyond_case(fam, t, e, n, rng, np):
    refused = wrong = right = 0
    for _ in range(n):
        obs, ident, rot = corrupt(fam, rng, t, e, np)
        d = fam.decode(obs)
        if not d:
            refused += 1
        elif d.id == ident and d.rotation == rot:
            right += 1
        else:
            wrong += 1
    return {"t": t, "e": e, "n": n, "refused": refused, "miscorrected": wrong, "right": right,
            "miscorrection_rate": wrong / n}


def rule_case(fam, n, rng, np, ts=range(7, 16)):
    """Wrong ids beyond capability, before and after calibration's RUNE-43 acceptance rule."""
    from runecal.calibrate.checks import RUNE43_MAX_ERRORS

    rows = []
    for t in ts:
        wrong = wrong_kept = 0
        for _ in range(n):
            obs, ident, rot = corrupt(fam, rng, t, 0, np)
            d = fam.decode(obs)
            if d and not (d.id == ident and d.rotation == rot):
                wrong += 1
                wrong_kept += int(d.errors) <= RUNE43_MAX_ERRORS
        rows.append({"t": t, "n": n, "wrong": wrong, "wrong_rate": wrong / n, "wrong_kept": wrong_kept,
                     "wrong_kept_rate": wrong_kept / n})
    tot = sum(r["n"] for r in rows)
    return {"max_errors": RUNE43_MAX_ERRORS, "rows": rows, "n": tot,
            "wrong": sum(r["wrong"] for r in rows), "wrong_kept": sum(r["wrong_kept"] for r in rows)}


def ball(n, t, q):
    return sum(comb(n, i) * (q - 1) ** i for i in range(t + 1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-speed", type=int, default=400, help="decodes per speed case")
    ap.add_argument("--n-beyond", type=int, default=400, help="trials per beyond-capability case")
    ap.add_argument("--n-random", type=int, default=20000, help="random words per family")
    ap.add_argument("--n-rule", type=int, default=4000, help="RUNE-43 words per error count for the rule")
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--out", default="reports/codes", help="output path without extension")
    args = ap.parse_args(argv)

    import numpy as np

    import runecal
    from runecal.coding import RUNE43, RUNE129, DecodeParams, nearest_codewords
    from runecal.fileio import write_json, write_text

    rng = np.random.default_rng(args.seed)
    t_start = time.time()
    res = {"runecal": runecal.__version__,
           "command": " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]),
           "parameters": vars(args), "seed": args.seed,
           "machine": {"python": platform.python_version(), "numpy": np.__version__,
                       "platform": platform.platform(), "processor": platform.processor()},
           "families": {}}

    speed_cases = {
        "rune43": [("clean", 0, 0), ("half: 3 errors", 3, 0), ("paper limit: 5 errors", 5, 0),
                   ("code limit: 6 errors", 6, 0), ("3 errors + 6 erasures", 3, 6),
                   ("12 erasures", 0, 12)],
        "rune129": [("clean", 0, 0), ("half: 7 errors", 7, 0), ("half: 14 erasures", 0, 14),
                    ("paper limit: 14 errors", 14, 0), ("paper limit: 28 erasures", 0, 28),
                    ("paper limit: 7 errors + 14 erasures", 7, 14),
                    ("code limit: 14 errors + 1 erasure", 14, 1),
                    ("code limit: 29 erasures", 0, 29),
                    ("code limit: 7 errors + 15 erasures", 7, 15)],
    }
    beyond_cases = {
        "rune43": [(7, 0), (8, 0), (9, 0), (10, 0), (12, 0), (4, 5), (2, 9), (0, 13)],
        "rune129": [(15, 0), (16, 0), (18, 0), (20, 0), (25, 0), (1, 28), (8, 14), (14, 2),
                    (10, 12)],
    }
    for fam in (RUNE43, RUNE129):
        fam.ids
        fam.decode(fam.codeword(int(fam.ids[0])))           # build tables outside the timing
        nearest_codewords(fam, fam.codeword(int(fam.ids[0])))
        fr = {"q": fam.q, "k": fam.k, "d": fam.d, "n_classes": fam.n_classes, "speed": [],
              "beyond": [], "random": {}}
        for label, t, e in speed_cases[fam.name]:
            r = time_case(fam, t, e, args.n_speed, rng, np)
            r["label"] = label
            fr["speed"].append(r)
            print(f"{fam.name} {label:40s} {r['cpu_mean_ms']:.3f} ms cpu, "
                  f"{r['wall_mean_ms']:.3f} ms wall ({r['right']}/{r['n']})", flush=True)
        if fam.q == 7:
            r = time_case(fam, 7, 0, max(50, args.n_speed // 8), rng, np,
                          DecodeParams(exact_margin=True))
            r["label"] = "half: 7 errors, exact margin (exhaustive search)"
            fr["speed"].append(r)
        obs = corrupt(fam, rng, 3, 5, np)[0]
        ts = []
        for _ in range(30):
            t0 = time.process_time()
            nearest_codewords(fam, obs)
            ts.append(time.process_time() - t0)
        fr["exhaustive_search_ms"] = float(np.median(ts) * 1e3)
        for t, e in beyond_cases[fam.name]:
            n = args.n_beyond
            r = beyond_case(fam, t, e, n, rng, np)
            fr["beyond"].append(r)
            print(f"{fam.name} beyond t={t} e={e}: miscorrected {r['miscorrected']}/{n}",
                  flush=True)
        # random words (no erasures): measured vs exact false-decode rate
        n = args.n_random if fam.q == 2 else max(1000, args.n_random // 10)
        words = rng.integers(0, fam.q, size=(n, 43))
        hits = sum(bool(fam.decode(w)) for w in words)
        radius = (fam.d - 1) // 2
        exact = (fam.q ** fam.k - fam.q) * ball(43, radius, fam.q) / fam.q ** 43
        fr["random"] = {"n": n, "decoded": hits, "rate": hits / n, "exact_rate": exact,
                        "exact_rate_by_max_errors": {
                            str(t): (fam.q ** fam.k - fam.q) * ball(43, t, fam.q) / fam.q ** 43
                            for t in range(radius + 1)}}
        if fam.name == "rune43":
            fr["rule"] = rule_case(fam, args.n_rule, rng, np)
        res["families"][fam.name] = fr
    res["elapsed_s"] = time.time() - t_start

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out.with_suffix(".json"), res)
    write_text(out.with_suffix(".md"), render_md(res))
    print(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.json')}")
    return 0


def render_md(res) -> str:
    L = ["# RUNE code decoding benchmark", "",
         f"runecal {res['runecal']}; seed {res['seed']}; {res['machine']['platform']}, "
         f"Python {res['machine']['python']}, numpy {res['machine']['numpy']}; "
         f"{res['elapsed_s']:.0f} s.", "",
         f"Regenerate: `{res['command']}`", "",
         f"Parameters: `{res['parameters']}`", "",
         "Timings are per `fam.decode(observed)` call, pure Python + numpy, single thread. "
         "The machine (2 cores) is shared with other jobs, so CPU time (`time.process_time`) "
         "is the figure to read; wall time is shown for reference. t = symbol errors, "
         "e = erasures; capability is 2t + e <= d - 1. 'right' counts decodes with the true "
         "id and rotation.", ""]
    for name, fr in res["families"].items():
        L += [f"## {name} (q={fr['q']}, k={fr['k']}, d={fr['d']}, {fr['n_classes']} tags)", "",
              "| case | t | e | CPU mean ms | CPU median ms | CPU p95 ms | decodes per CPU s "
              "| wall mean ms | right | method |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        for r in fr["speed"]:
            meth = ", ".join(f"{k} {v}" for k, v in sorted(r["methods"].items()))
            L.append(f"| {r['label']} | {r['t']} | {r['e']} | {r['cpu_mean_ms']:.3f} | "
                     f"{r['cpu_median_ms']:.3f} | {r['cpu_p95_ms']:.3f} | "
                     f"{r['decodes_per_cpu_s']:.0f} | {r['wall_mean_ms']:.3f} | "
                     f"{r['right']}/{r['n']} | {meth} |")
        L += ["", f"Exhaustive nearest-codeword search over all {fr['q']}^{fr['k']} codewords "
              f"(packed bit planes, XOR + popcount): {fr['exhaustive_search_ms']:.2f} ms CPU "
              "median.",
              "", "Beyond capability (2t + e > d - 1): outcome of decoding corrupted tags.", "",
              "| t | e | 2t+e | trials | refused | miscorrected | right | miscorrection rate |",
              "|---|---|---|---|---|---|---|---|"]
        for r in fr["beyond"]:
            L.append(f"| {r['t']} | {r['e']} | {2 * r['t'] + r['e']} | {r['n']} | "
                     f"{r['refused']} | {r['miscorrected']} | {r['right']} | "
                     f"{r['miscorrection_rate']:.4f} |")
        rr = fr["random"]
        L += ["", f"Uniformly random words (no erasures): {rr['decoded']}/{rr['n']} decoded "
              f"(rate {rr['rate']:.2e}); exact rate (q^k - q) V(43, t) / q^43 = "
              f"{rr['exact_rate']:.2e}.", "",
              "Exact false-decode rate of a random word by `DecodeParams(max_errors=t)`: " +
              ", ".join(f"t={t}: {v:.1e}" for t, v in rr["exact_rate_by_max_errors"].items()),
              ""]
        if "rule" in fr:
            ru = fr["rule"]
            b = ru["max_errors"]
            L += ["### Calibration's acceptance rule", "",
                  f"A RUNE-43 tag decoded with more than {b} corrected errors is used by calibration only "
                  "when the board geometry verifies it (board-guided, or placed by the view's other "
                  "tags; `runecal.calibrate.checks.tags_to_drop`). Words with t errors beyond capability: "
                  "wrong ids the decoder returns, and those the rule still accepts on the code alone "
                  f"(decoded with <= {b} errors).", "",
                  "| t | trials | wrong ids | rate | wrong ids with <= bound errors | rate |",
                  "|---|---|---|---|---|---|"]
            for r in ru["rows"]:
                L.append(f"| {r['t']} | {r['n']} | {r['wrong']} | {r['wrong_rate']:.4f} | "
                         f"{r['wrong_kept']} | {r['wrong_kept_rate']:.5f} |")
            L += ["", f"All t = 7-15: {ru['wrong']}/{ru['n']} wrong ids ({ru['wrong'] / ru['n']:.2%}); "
                  f"{ru['wrong_kept']}/{ru['n']} ({ru['wrong_kept'] / ru['n']:.3%}) accepted without the "
                  "geometry.", ""]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
