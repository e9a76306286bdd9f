"""The comparison report: PNG maps with contours, residual histograms, coverage, HTML and JSON.

``write_report(comparison, out_dir)`` writes::

    out_dir/compare.json          numbers (parameters, diff statistics, settings, notes)
    out_dir/index.html            the page (tables and figures)
    out_dir/projection_diff.png   |diff| map with contours, focus disc drawn
    out_dir/uncertainty.png       each model's projection uncertainty (or "not available")
    out_dir/significance.png      |diff| / combined uncertainty (when both uncertainties exist)
    out_dir/residuals.png         residual distributions of both sessions (when available)
    out_dir/coverage.png          observed pixels of both sessions (when available)
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .core import RAYLEIGH_95, Comparison

__all__ = ["write_report", "comparison_to_dict"]


def _finite(v):
    return None if v is None or not np.isfinite(v) else float(v)


def comparison_to_dict(c: Comparison) -> dict:
    """JSON-friendly numbers of a comparison (NaN -> null)."""
    from .. import __version__

    p = c.pdiff

    def sess(s):
        return {"label": s.label, "source": s.source, "lensmodel": s.lensmodel, "imagersize": list(s.imagersize),
                "rms_per_point_px": _finite(s.rms_per_point_px),
                "rms_per_coordinate_px": _finite(s.rms_per_coordinate_px), "n_views": s.n_views,
                "sigma_source": s.sigma_source, "has_uncertainty": s.has_uncertainty,
                "n_residuals": None if s.residuals is None else int(len(s.residuals)), "notes": list(s.notes)}

    sig = c.significance()
    return {
        "runecal": __version__,
        "format": "runecal-compare-1",
        "rms_definition": "rms_per_point_px = sqrt(mean |q - q_hat|^2) over points (OpenCV); "
                          "rms_per_coordinate_px = rms_per_point_px / sqrt(2) (mrcal)",
        "a": sess(c.a), "b": sess(c.b),
        "params": {"gridn_width": c.params.gridn_width, "distance": c.params.distance,
                   "focus_radius_px": c.params.focus_radius_px,
                   "focus_center_px": None if c.params.focus_center_px is None else list(c.params.focus_center_px),
                   "use_uncertainties": c.params.use_uncertainties, "intrinsics_only": c.params.intrinsics_only},
        "parameters": [{"name": r.name, "a": _finite(r.a), "sigma_a": _finite(r.sigma_a), "b": _finite(r.b),
                        "sigma_b": _finite(r.sigma_b), "diff": _finite(r.diff), "diff_sigmas": _finite(r.diff_sigmas),
                        "sigma_basis": r.sigma_basis} for r in c.rows],
        "parameters_note": c.rows_note,
        "projection_diff": {
            "method": "mrcal.projection_diff", "fit": p.fit_description,
            "distance": p.distance, "distance_text": "infinity" if p.distance is None else f"{p.distance:g}",
            "focus_center_px": p.focus_center_px.tolist(),
            "focus_radius_px": None if not np.isfinite(p.focus_radius_px) else float(p.focus_radius_px),
            "used_uncertainties": p.used_uncertainties, "implied_rotation_deg": p.rotation_deg,
            "implied_Rt_BA": p.Rt_BA.tolist(), "stats_all_px": p.stats("all"),
            "stats_focus_px": p.stats("focus") if np.isfinite(p.focus_radius_px) else None,
            "grid_shape": list(p.diff.shape)},
        "uncertainty": {u.label: ({"median_px": float(np.nanmedian(u.sigma)), "max_px": float(np.nanmax(u.sigma)),
                                   "what": "mrcal rms-stdev per coordinate"} if u else {"reason": u.reason})
                        for u in (c.unc_a, c.unc_b)},
        "significant_fraction": None if sig is None else float(np.mean(sig > RAYLEIGH_95)),
        "significance_threshold": RAYLEIGH_95,
        "notes": list(c.notes),
    }


def _extent(size):
    w, h = size
    return (-0.5, w - 0.5, h - 0.5, -0.5)


def _map(ax, q, z, size, title, cmap="viridis", vmax=None, levels=None):
    """Filled map of z on grid q with labelled contours; image orientation (v down)."""
    z = np.asarray(z, float)
    vmax = float(np.nanpercentile(z, 99)) if vmax is None else vmax
    vmax = vmax if np.isfinite(vmax) and vmax > 0 else 1.0
    im = ax.pcolormesh(q[..., 0], q[..., 1], z, cmap=cmap, vmin=0, vmax=vmax, shading="auto")
    lv = levels if levels is not None else np.unique(np.round(np.linspace(0, vmax, 7)[1:], 6))
    if np.nanmax(z) > np.nanmin(z):
        cs = ax.contour(q[..., 0], q[..., 1], z, levels=lv, colors="w", linewidths=0.7)
        ax.clabel(cs, fmt="%.3g", fontsize=7)
    ax.set_xlim(-0.5, size[0] - 0.5)
    ax.set_ylim(size[1] - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    return im


def write_report(c: Comparison, out_dir: str | Path) -> Path:
    """Write the figures, ``compare.json`` and ``index.html`` into ``out_dir``.

    Returns
    -------
    Path
        ``out_dir / "index.html"``.
    """
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    from ..fileio import write_bytes, write_json, write_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    size = c.a.imagersize
    p = c.pdiff
    figs: list[tuple[str, str]] = []

    def save(fig, name, caption):
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        write_bytes(out / name, buf.getvalue())
        figs.append((name, caption))

    dist_txt = "infinity" if p.distance is None else f"{p.distance:g}"
    # diff and uncertainties share a colour scale so they can be read against each other
    uncs = [u.sigma for u in (c.unc_a, c.unc_b) if u]
    vmax = float(np.nanpercentile(p.diff, 99))
    if uncs:
        vmax = max(vmax, max(float(np.nanpercentile(u, 99)) for u in uncs))

    fig, ax = plt.subplots(figsize=(6.4, 4.8 * size[1] / size[0] + 0.8))
    im = _map(ax, p.q, p.diff, size, f"|projection difference| B vs A (px), distance {dist_txt}", "magma", vmax)
    if np.isfinite(p.focus_radius_px):
        ax.add_patch(Circle(tuple(p.focus_center_px), p.focus_radius_px, fill=False, ec="c", ls="--", lw=1))
    fig.colorbar(im, ax=ax, label="px")
    save(fig, "projection_diff.png", f"Projection difference after the implied transform ({p.fit_description}). "
                                     f"Implied rotation {p.rotation_deg:.4f} deg. Dashed circle: focus disc.")

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.8 * size[1] / size[0] + 0.8))
    for ax, u in zip(axs, (c.unc_a, c.unc_b)):
        if u:
            im = _map(ax, p.q, u.sigma, size, f"{u.label}: projection uncertainty (px, 1-sigma per coordinate)", "magma", vmax)
            fig.colorbar(im, ax=ax, label="px")
        else:
            ax.text(0.5, 0.5, "\n".join(_wrap(u.reason, 40)), ha="center", va="center", transform=ax.transAxes,
                    fontsize=9)
            ax.set_title(f"{u.label}: projection uncertainty", fontsize=9)
            ax.set_axis_off()
    save(fig, "uncertainty.png", "Each model's projection uncertainty on the same grid and colour scale as the "
                                 f"difference, distance {dist_txt} (1-sigma per coordinate: mrcal's rms-stdev, the RMS of the u and v standard deviations).")

    sig = c.significance()
    if sig is not None:
        fig, ax = plt.subplots(figsize=(6.4, 4.8 * size[1] / size[0] + 0.8))
        im = _map(ax, p.q, sig, size, "|diff| / sqrt(u_A^2 + u_B^2)", "coolwarm",
                  max(2 * RAYLEIGH_95, float(np.nanpercentile(sig, 99))), levels=[RAYLEIGH_95])
        fig.colorbar(im, ax=ax)
        save(fig, "significance.png", f"Difference in units of the combined uncertainty; the contour is "
                                      f"{RAYLEIGH_95:.2f} (95 % level of a 2-D Gaussian radius): beyond it the "
                                      "difference is larger than the uncertainty explains.")

    have_res = [s for s in (c.a, c.b) if s.residuals is not None and len(s.residuals)]
    if have_res:
        fig, axs = plt.subplots(1, 2, figsize=(11, 3.8))
        hi = max(float(np.percentile(np.abs(s.residuals), 99.5)) for s in have_res)
        bins = np.linspace(-hi, hi, 61)
        for s in have_res:
            axs[0].hist(s.residuals.ravel(), bins=bins, histtype="step", density=True,
                        label=f"{s.label}: per-coord RMS {s.rms_per_coordinate_px:.3f} px")
            axs[1].hist(np.linalg.norm(s.residuals, axis=1), bins=np.linspace(0, hi * 1.5, 61), histtype="step",
                        density=True, label=f"{s.label}: per-point RMS {s.rms_per_point_px:.3f} px")
        axs[0].set_xlabel("residual coordinate u or v (px)")
        axs[1].set_xlabel("|residual| per point (px)")
        for ax in axs:
            ax.legend(fontsize=8)
            ax.set_ylabel("density")
        save(fig, "residuals.png", "Residual distributions (inliers). Per-coordinate RMS = sqrt(mean r^2) over u "
                                   "and v; per-point RMS = sqrt(mean |r|^2) = sqrt(2) x per-coordinate.")
    have_cov = [s for s in (c.a, c.b) if s.q_observed is not None and len(s.q_observed)]
    if have_cov:
        fig, axs = plt.subplots(1, len(have_cov), figsize=(5.5 * len(have_cov), 4.8 * size[1] / size[0] + 0.6),
                                squeeze=False)
        for ax, s in zip(axs[0], have_cov):
            ax.plot(s.q_observed[:, 0], s.q_observed[:, 1], ".", ms=1.5, alpha=0.5)
            ax.set_xlim(-0.5, size[0] - 0.5)
            ax.set_ylim(size[1] - 0.5, -0.5)
            ax.set_aspect("equal")
            ax.set_title(f"{s.label}: {len(s.q_observed)} observed points, {s.n_views} views", fontsize=9)
        save(fig, "coverage.png", "Coverage: every observed point of each session. The difference can only be "
                                  "trusted where both sessions have data.")

    d = comparison_to_dict(c)
    d["figures"] = [f for f, _ in figs]
    write_json(out / "compare.json", d)
    write_text(out / "index.html", _html(c, d, figs))
    return out / "index.html"


def _wrap(text: str, n: int) -> list[str]:
    words, lines, cur = text.split(), [], ""
    for w in words:
        if len(cur) + len(w) + 1 > n and cur:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}".strip()
    return lines + ([cur] if cur else [])


def _html(c: Comparison, d: dict, figs) -> str:
    e = html.escape

    def f(v, nd=6):
        return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{nd}g}"

    rows = "".join(f"<tr><td>{e(r.name)}</td><td>{f(r.a)}</td><td>{f(r.sigma_a, 3)}</td><td>{f(r.b)}</td>"
                   f"<td>{f(r.sigma_b, 3)}</td><td>{f(r.diff, 3)}</td><td>{f(r.diff_sigmas, 3)}</td>"
                   f"<td>{e(r.sigma_basis)}</td></tr>" for r in c.rows)
    sess = "".join(f"<tr><td>{e(s.label)}</td><td>{e(s.source)}</td><td>{e(s.lensmodel)}</td>"
                   f"<td>{f(s.rms_per_point_px, 4)}</td><td>{f(s.rms_per_coordinate_px, 4)}</td>"
                   f"<td>{s.n_views if s.n_views >= 0 else 'n/a'}</td><td>{e(s.sigma_source or 'none')}</td></tr>"
                   for s in (c.a, c.b))
    pd = d["projection_diff"]
    st = pd["stats_all_px"]
    sf = pd["stats_focus_px"]
    figs_html = "".join(f"<figure><img src='{e(n)}'><figcaption>{e(cap)}</figcaption></figure>" for n, cap in figs)
    notes = "".join(f"<li>{e(n)}</li>" for n in ([c.rows_note] if c.rows_note else []) + list(c.notes))
    unc = "".join(f"<li>{e(k)}: " + (f"median {v['median_px']:.4f} px, max {v['max_px']:.4f} px" if "median_px" in v
                                    else e(v["reason"])) + "</li>" for k, v in d["uncertainty"].items())
    sigfrac = ("" if d["significant_fraction"] is None else
               f"<p>The difference exceeds {RAYLEIGH_95:.2f} x the combined uncertainty on "
               f"<b>{100 * d['significant_fraction']:.1f} %</b> of the image.</p>")
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>runecal compare: {e(c.a.label)} vs {e(c.b.label)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 6px;text-align:right}}img{{max-width:100%}}
figcaption{{font-size:90%;color:#444}}</style></head><body>
<h1>Comparison: {e(c.a.label)} (A) vs {e(c.b.label)} (B)</h1>
<p>runecal {e(d['runecal'])}. RMS definitions: {e(d['rms_definition'])}.</p>
<h2>Sessions</h2>
<table><tr><th>label</th><th>source</th><th>lens model</th><th>RMS per point (px)</th>
<th>RMS per coordinate (px)</th><th>views</th><th>sigmas from</th></tr>{sess}</table>
<h2>Parameters</h2>
<p>Difference B - A in units of sqrt(sigma_A^2 + sigma_B^2) (independent sessions).</p>
<table><tr><th>param</th><th>A</th><th>sigma A</th><th>B</th><th>sigma B</th><th>B - A</th><th>(B - A)/sd</th>
<th>sigmas</th></tr>{rows}</table>
<h2>Projection difference</h2>
<p>mrcal.projection_diff; {e(pd['fit'])}. Distance: {e(pd['distance_text'])}. Implied rotation
{pd['implied_rotation_deg']:.4f} deg.</p>
<p>Whole image: median {st['median']:.4f} px, 95 % {st['p95']:.4f} px, max {st['max']:.4f} px.
{'' if sf is None else f"Focus disc: median {sf['median']:.4f} px, 95 % {sf['p95']:.4f} px, max {sf['max']:.4f} px."}</p>
<p>Projection uncertainty:</p><ul>{unc}</ul>{sigfrac}
{figs_html}
<h2>Notes</h2><ul>{notes}</ul>
</body></html>
"""
