"""What a check prints and writes: the summary text, the JSON document, the HTML report.

``write_report(folder, result)`` writes::

    folder/index.html        verdict, reasons, tests, per-image table, parameter table
    folder/residual_map.png  inlier residual vectors (magnified) over the image, the cells of
                             the spatial test with their mean residual, flagged cells outlined
    folder/check.json        the same numbers as ``--json``
    folder/compare/          the projection-difference report (runecal compare), when the
                             intrinsics were re-estimated
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .core import CheckResult

__all__ = ["summary_text", "result_to_dict", "write_report"]


def _f(v):
    """JSON number or None (NaN, inf)."""
    if v is None:
        return None
    v = float(v)
    return v if np.isfinite(v) else None


def _fmt(v, spec: str = ".4g") -> str:
    return "n/a" if v is None or not np.isfinite(v) else format(float(v), spec)


def summary_text(res: CheckResult, label: str = "") -> str:
    """The lines ``runecal check`` prints (one camera)."""
    L = []
    head = f"{label}: " if label else ""
    g, fit = res.global_, res.fit
    n = res.observations.n_views
    L.append(f"{head}verdict: {res.verdict.upper()}" + (" (" + "; ".join(res.reasons) + ")" if res.reasons else ""))
    L.append(f"  noise level tested against: {_fmt(res.noise_sigma_px)} px per coordinate ({res.noise_source})")
    L.append(f"  views with the target: {n}, used: {int(fit.view_used.sum())}, dots rejected: {fit.n_rejected_dots}")
    L.append(f"  RMS per point {_fmt(g.rms_per_point_px)} px (sqrt(mean |q - q_hat|^2)), per coordinate "
             f"{_fmt(g.rms_per_coordinate_px)} px; {_fmt(g.noise_ratio, '.3f')}x the calibration's noise; "
             f"chi2 {_fmt(g.chi2, '.1f')} on {g.dof} dof, p = {_fmt(g.p_value, '.3g')} against noise <= "
             f"{res.params.noise_tolerance:g}x")
    rms = fit.view_rms_per_point_px()
    for v in range(n):
        nm = res.observations.names[v]
        if fit.view_used[v]:
            L.append(f"    {nm}: {len(res.observations.q[v])} dots, {int(fit.inlier[v].sum())} inliers, "
                     f"RMS per point {rms[v]:.4f} px")
        else:
            L.append(f"    {nm}: not used ({fit.view_reason[v]})")
    sp = res.spatial
    L.append(f"  spatial test ({sp.grid[0]}x{sp.grid[1]} cells, p < {sp.threshold_p:.2g} per cell): "
             + ("systematic residuals in " + ", ".join(sp.flagged) if sp.flagged else "no cell flagged"))
    pt = res.params_test
    if not pt:
        L.append(f"  intrinsics re-estimated: no ({pt.reason})")
    else:
        L.append(f"  intrinsics re-estimated from these photos ({pt.method}; p = {_fmt(pt.p_value, '.3g')}"
                 + (f", D2 = {pt.D2:.1f} on {pt.dof} dof" if np.isfinite(pt.D2) else "")
                 + f"; a parameter moved when |z| > {pt.z_threshold:.2f})")
        L.append(f"    {'param':>6} {'calibration':>13} {'sigma':>9} {'new photos':>13} {'sigma':>9} {'diff':>10} "
                 f"{'z (both)':>9} {'z (calib)':>9}")
        for r in pt.rows:
            L.append(f"    {r.name:>6} {r.a:13.6g} {_fmt(r.sigma_a, '.3g'):>9} {r.b:13.6g} {_fmt(r.sigma_b, '.3g'):>9} "
                     f"{r.diff:10.3g} {_fmt(r.z, '+.2f'):>9} {_fmt(r.z_a, '+.2f'):>9}" + ("  moved" if r.moved else ""))
        if pt.moved:
            L.append("    moved: " + ", ".join(pt.moved))
    for note in res.notes:
        L.append(f"  note: {note}")
    return "\n".join(L) + "\n"


def result_to_dict(res: CheckResult) -> dict:
    """JSON-friendly numbers of one camera's check (NaN -> null)."""
    from dataclasses import asdict

    g, fit, sp, pt = res.global_, res.fit, res.spatial, res.params_test
    rms = fit.view_rms_per_point_px()
    return {
        "verdict": res.verdict, "exit_code": res.exit_code, "reasons": list(res.reasons),
        "camera": res.reference.camera.to_dict(),
        "noise_sigma_px": _f(res.noise_sigma_px), "noise_source": res.noise_source,
        "rms_definition": "rms_per_point_px = sqrt(mean over inlier dots of |q - q_hat|^2) (OpenCV); "
                          "rms_per_coordinate_px = rms_per_point_px / sqrt(2) (mrcal)",
        "global_test": {"chi2": _f(g.chi2), "dof": g.dof, "sigma_px": _f(g.sigma_px),
                        "rms_per_point_px": _f(g.rms_per_point_px), "rms_per_coordinate_px": _f(g.rms_per_coordinate_px),
                        "noise_ratio": _f(g.noise_ratio), "p_value": _f(g.p_value), "rejected": g.rejected,
                        "invalid": g.invalid},
        "spatial_test": {"grid": list(sp.grid), "threshold_p": sp.threshold_p, "flagged": sp.flagged,
                         "cells": [{"name": c.name, "row": c.row, "col": c.col, "n": c.n,
                                    "mean_px": [_f(x) for x in c.mean_px], "stderr_px": _f(c.stderr_px),
                                    "T": _f(c.T), "p_value": _f(c.p_value), "flagged": c.flagged} for c in sp.cells]},
        "parameter_test": {"done": bool(pt), "reason": pt.reason, "method": pt.method, "D2": _f(pt.D2),
                           "dof": pt.dof, "p_value": _f(pt.p_value), "z_threshold": _f(pt.z_threshold),
                           "rejected": pt.rejected, "moved": pt.moved,
                           "camera_new": None if pt.camera_b is None else pt.camera_b.to_dict(),
                           "rows": [{"name": r.name, "calibration": _f(r.a), "sigma_calibration": _f(r.sigma_a),
                                     "new": _f(r.b), "sigma_new": _f(r.sigma_b), "diff": _f(r.diff),
                                     "z_combined": _f(r.z), "z_calibration": _f(r.z_a), "moved": r.moved}
                                    for r in pt.rows]},
        "views": [{"name": res.observations.names[v], "n_dots": int(len(res.observations.q[v])),
                   "n_inliers": int(fit.inlier[v].sum()), "used": bool(fit.view_used[v]),
                   "reason": fit.view_reason[v], "rms_per_point_px": _f(rms[v]),
                   "rt_cam_board": None if not fit.view_used[v] else [float(x) for x in fit.rt_cam_board[v]]}
                  for v in range(res.observations.n_views)],
        "n_rejected_dots": fit.n_rejected_dots, "session_sigma_hat_px": _f(fit.sigma_hat_px),
        "notes": list(res.notes), "params": {k: (list(v) if isinstance(v, tuple) else v)
                                             for k, v in asdict(res.params).items()},
    }


def _residual_map(res: CheckResult, path: Path, title: str) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from ..fileio import write_bytes

    w, h = res.reference.camera.size
    fit, obs, sp = res.fit, res.observations, res.spatial
    q = [obs.q[v][fit.inlier[v]] for v in range(obs.n_views) if fit.view_used[v]]
    r = [fit.residuals[v][fit.inlier[v]] for v in range(obs.n_views) if fit.view_used[v]]
    q = np.concatenate(q) if q else np.zeros((0, 2))
    r = np.concatenate(r) if r else np.zeros((0, 2))
    scale = 0.08 * w / max(3 * res.noise_sigma_px, 1e-9) if np.isfinite(res.noise_sigma_px) else 1.0
    fig, ax = plt.subplots(figsize=(8, 8 * h / w + 0.6))
    ax.quiver(q[:, 0], q[:, 1], r[:, 0], r[:, 1], angles="xy", scale_units="xy", scale=1 / scale, width=0.0015,
              color="0.55")
    nx, ny = sp.grid
    for c in sp.cells:
        x0, y0 = c.col * w / nx - 0.5, c.row * h / ny - 0.5
        ax.add_patch(Rectangle((x0, y0), w / nx, h / ny, fill=False, lw=2.5 if c.flagged else 0.6,
                               ec="red" if c.flagged else "0.3"))
        if c.n and np.all(np.isfinite(c.mean_px)):
            cx, cy = x0 + w / nx / 2, y0 + h / ny / 2
            ax.annotate("", (cx + c.mean_px[0] * scale * 5, cy + c.mean_px[1] * scale * 5), (cx, cy),
                        arrowprops=dict(arrowstyle="->", color="red" if c.flagged else "blue", lw=2))
            ax.text(x0 + 4, y0 + 14, f"n={c.n} T={c.T:.1f}", fontsize=7)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(f"{title}: residuals q_hat - q x{scale:.3g} (grey), cell means x{5 * scale:.3g} (arrows)",
                 fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    write_bytes(path, buf.getvalue())


def write_report(folder: str | Path, results: dict, doc: dict, comparisons: dict | None = None) -> Path:
    """Write the HTML report of a check.

    Parameters
    ----------
    folder : path
    results : dict str -> CheckResult
        One per camera (``"camera"`` for a mono check).
    doc : dict
        The JSON document (written as ``check.json``; its verdict, rig part and provenance
        are shown).
    comparisons : dict str -> runecal.compare.Comparison, optional
        Projection-difference comparisons, per camera.

    Returns
    -------
    Path
        ``folder / "index.html"``.
    """
    from ..compare import write_report as write_compare
    from ..fileio import write_json, write_text

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    parts = [f"<h1>runecal check: {html.escape(doc['verdict'].upper())}</h1>",
             "<ul>" + "".join(f"<li>{html.escape(r)}</li>" for r in doc.get("reasons", [])) + "</ul>"]
    for name, res in results.items():
        png = f"residual_map_{name}.png" if len(results) > 1 else "residual_map.png"
        _residual_map(res, out / png, name)
        parts.append(f"<h2>{html.escape(name)}</h2><pre>{html.escape(summary_text(res))}</pre>"
                     f"<img src='{png}' style='max-width:100%'>")
        if comparisons and name in comparisons:
            sub = f"compare_{name}" if len(results) > 1 else "compare"
            write_compare(comparisons[name], out / sub)
            parts.append(f"<p><a href='{sub}/index.html'>projection difference, calibration vs these photos</a></p>")
    if doc.get("rig"):
        parts.append("<h2>rig</h2><pre>" + html.escape(doc["rig"].get("text", "")) + "</pre>")
    parts.append(f"<p>runecal {html.escape(str(doc.get('runecal')))}; command: "
                 f"{html.escape(str(doc.get('inputs', {}).get('command')))}</p>")
    write_json(out / "check.json", doc)
    page = out / "index.html"
    write_text(page, "<!doctype html><html><head><meta charset='utf-8'><title>runecal check</title></head><body>"
               + "\n".join(parts) + "</body></html>\n")
    return page
