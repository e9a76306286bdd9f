"""The calibration report: an HTML page with PNG figures and a text summary.

Figures (what a calibration engineer looks at): residual vectors over the image, residual
histogram, per-image RMS, coverage heat map, distortion field, projection uncertainty map
(mrcal), and the refinement iterations converging.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .. import __version__
from ..fileio import atomic_path, write_text

__all__ = ["summary_text", "write_report"]


def deformation_lines(result) -> list[str]:
    """Text lines on the target's estimated print scale and shape (with 1-sigma)."""
    fit = getattr(result, "deformation", None)
    if fit is None:
        asked = result.params.deformation
        why = "asked" if asked == "none" else "no deformation model was better by BIC"
        return [f"target taken as described (flat, exact scale): {why}", ""]
    d = fit.deformation
    lines = [f"target deformation (model {fit.model.name}, estimated with the camera; 1-sigma):"]
    k = 0
    if fit.model.scale:
        lines.append(f"  print scale x / y {d.scale_x / d.scale_y:.6f} +- {fit.sigma[0]:.6f} "
                     f"({1e6 * (d.scale_x / d.scale_y - 1):+.0f} ppm)")
        k = 1
    names = fit.model.param_names
    for n, v, s in zip(names[k:], fit.theta[k:], fit.sigma[k:]):
        lines.append(f"  height {n} (s^{n[1]} t^{n[2]}) {v:+.4f} +- {s:.4f} mm")
    bx, by = d.bow_mm()
    lines.append(f"  bow: middle {bx:+.3f} mm (x) / {by:+.3f} mm (y) nearer the camera than the edges")
    lines.append("")
    return lines


def summary_text(result, truth=None, points: str = "dots") -> str:
    """Plain-text summary of a calibration (optionally against a true camera).

    ``points`` names the calibration points ("dots" on RUNE targets, "corners" on chessboards).
    """
    from .uncertainty import INTRINSIC_NAMES, intrinsics_vector, projection_error_vs_truth

    cam = result.camera
    lines = [f"runecal {__version__} mono calibration, lens model {result.lens_model} ({result.lensmodel_mrcal})",
             f"image {cam.size[0]}x{cam.size[1]}, views used {int(np.isfinite(result.rt_cam_board[:, 0]).sum())}"
             f"/{result.observations.n_views}, {points} used {result.n_inliers}",
             f"RMS per point {result.rms_per_point_px:.4f} px (OpenCV's definition), "
             f"per coordinate {result.rms_per_coordinate_px:.4f} px (mrcal's; = per point / sqrt 2)",
             f"initialisation: {result.zhang.method}", ""]
    names = INTRINSIC_NAMES(len(cam.dist))
    vec = intrinsics_vector(cam)
    tv = intrinsics_vector(truth) if truth is not None and len(truth.dist) == len(cam.dist) else None
    hdr = f"{'param':>6} {'estimate':>14} {'sigma':>11}" + (f" {'truth':>14} {'error':>11}" if tv is not None else "")
    lines.append(hdr)
    for i, n in enumerate(names):
        s = result.sigma.get(n, float("nan"))
        row = f"{n:>6} {vec[i]:>14.6f} {s:>11.6f}"
        if tv is not None:
            row += f" {tv[i]:>14.6f} {vec[i] - tv[i]:>+11.6f}"
        lines.append(row)
    lines.append("")
    lines.append("refinement passes (0: the first solve; each later pass re-measures every dot with the current "
                 "model and solves again):" if len(result.history) > 1 else "solve:")
    for h in result.history:
        ch = "" if not np.isfinite(h.change_px) else f", change {h.change_px:.4f} px"
        err = ""
        if truth is not None:
            err = f", error vs truth {projection_error_vs_truth(h.camera, truth)[0]:.4f} px"
        lines.append(f"  {h.iteration}: fx {h.camera.fx:.3f} cx {h.camera.cx:.3f} cy {h.camera.cy:.3f} "
                     f"k1 {h.camera.dist[0]:+.5f}, RMS per coordinate {h.rms_per_coordinate_px:.4f} px{ch}{err}")
    lines.append(f"  converged: {result.converged}")
    if truth is not None:
        e = projection_error_vs_truth(result.mrcal_model if result.lens_model == "splined" else cam, truth)[0]
        lines.append(f"projection error vs truth (RMS over the image, after the rotation fit): {e:.4f} px")
    lines.append("")
    lines.extend(deformation_lines(result))
    lines.append(f"rejected views: {len(result.rejected_views)}")
    for r in result.rejected_views:
        lines.append(f"  {r.name}: {r.reason}")
    lines.append(f"rejected {points}: {len(result.rejected_points)}")
    for r in result.rejected_points[:20]:
        lines.append(f"  {r.name} point {r.point}: {r.reason}")
    if len(result.rejected_points) > 20:
        lines.append(f"  ... {len(result.rejected_points) - 20} more (camera.json lists all)")
    lines.append("")
    lines.append("warnings: " + ("none" if not result.warnings else ""))
    for w in result.warnings:
        lines.append(f"  - {w}")
    return "\n".join(lines) + "\n"


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    import matplotlib.pyplot as plt

    plt.close(fig)


def _inliers(result):
    qs, rs, names = [], [], []
    for v in range(result.observations.n_views):
        m = result.inlier[v]
        if m.any():
            qs.append(result.observations.q[v][m])
            rs.append(result.residuals[v][m])
    return (np.concatenate(qs), np.concatenate(rs)) if qs else (np.zeros((0, 2)), np.zeros((0, 2)))


def write_report(result, folder: str | Path, truth=None, title: str = "runecal calibration") -> Path:
    """Write ``index.html``, ``summary.txt`` and the PNG figures into ``folder``.

    Parameters
    ----------
    result : CalibrationResult
    folder : path
    truth : Camera, optional
        True camera (rendered sessions): the summary then gives errors against it.

    Returns
    -------
    Path of index.html.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .checks import coverage_counts
    from .uncertainty import projection_uncertainty_map

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cam = result.camera
    w, h = cam.size
    q, r = _inliers(result)
    figs = []

    # 1. residual vectors
    fig, ax = plt.subplots(figsize=(8, 6))
    e = np.linalg.norm(r, axis=1)
    scale = 0.05 * w / max(np.percentile(e, 99), 1e-9)
    ax.quiver(q[:, 0], q[:, 1], r[:, 0] * scale, r[:, 1] * scale, e, angles="xy", scale_units="xy", scale=1,
              cmap="viridis", width=0.002)
    ax.set_xlim(-0.5, w - 0.5); ax.set_ylim(h - 0.5, -0.5); ax.set_aspect("equal")
    ax.set_title(f"residuals q_hat - q (arrows x{scale:.0f}); per-point RMS {result.rms_per_point_px:.3f} px")
    figs.append(("residuals.png", "Residual vectors over the image", fig))

    # 2. histogram
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.hist(r.ravel(), bins=80, color="tab:blue", alpha=0.8, density=True, label="u and v residuals")
    s = result.rms_per_coordinate_px
    x = np.linspace(r.min(initial=-1e-3), r.max(initial=1e-3), 200)
    ax.plot(x, np.exp(-0.5 * (x / s) ** 2) / (s * np.sqrt(2 * np.pi)), "k--", label=f"N(0, {s:.3f}^2)")
    ax.set_xlabel("residual per coordinate (px)"); ax.legend()
    figs.append(("histogram.png", "Residual histogram (per coordinate, inliers)", fig))

    # 3. per-image RMS
    fig, ax = plt.subplots(figsize=(max(6, 0.25 * result.observations.n_views), 4))
    rms = [float(np.sqrt(np.mean(np.sum(result.residuals[v][result.inlier[v]] ** 2, axis=1))))
           if result.inlier[v].any() else 0.0 for v in range(result.observations.n_views)]
    rejected = {rv.view for rv in result.rejected_views}
    ax.bar(range(len(rms)), rms, color=["tab:red" if v in rejected else "tab:blue" for v in range(len(rms))])
    ax.set_xlabel("view (red: rejected)"); ax.set_ylabel("RMS per point (px)")
    figs.append(("per_image_rms.png", "Per-image RMS", fig))

    # 4. coverage
    fig, ax = plt.subplots(figsize=(8, 6))
    c = coverage_counts(q, cam.size, (32, 24))
    im = ax.imshow(c, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="magma")
    fig.colorbar(im, ax=ax, label="dots per cell")
    ax.set_title("coverage of the image by the dots used")
    figs.append(("coverage.png", "Coverage heat map", fig))

    # 5. distortion field
    fig, ax = plt.subplots(figsize=(8, 6))
    gu, gv = np.meshgrid(np.linspace(0, w - 1, 24), np.linspace(0, h - 1, 18))
    g = np.c_[gu.ravel(), gv.ravel()]
    und = cam.undistort_pixels(g)
    d = g - und
    mag = np.linalg.norm(d, axis=1)
    cs = ax.contourf(gu, gv, mag.reshape(gu.shape), levels=20, cmap="Blues")
    fig.colorbar(cs, ax=ax, label="|distorted - undistorted| (px)")
    ax.quiver(und[:, 0], und[:, 1], d[:, 0], d[:, 1], angles="xy", scale_units="xy", scale=1, width=0.002)
    ax.set_xlim(-0.5, w - 0.5); ax.set_ylim(h - 0.5, -0.5); ax.set_aspect("equal")
    ax.set_title(f"distortion field ({cam.lens_model}): arrows from the undistorted to the distorted pixel")
    figs.append(("distortion.png", "Distortion field", fig))

    # 6. projection uncertainty
    try:
        gq, sig = projection_uncertainty_map(result.mrcal_model, grid=(32, 24))
        fig, ax = plt.subplots(figsize=(8, 6))
        cs = ax.contourf(gq[..., 0], gq[..., 1], sig, levels=20, cmap="viridis")
        fig.colorbar(cs, ax=ax, label="projection uncertainty, rms-stdev (px)")
        ax.set_xlim(-0.5, w - 0.5); ax.set_ylim(h - 0.5, -0.5); ax.set_aspect("equal")
        ax.set_title(f"mrcal projection uncertainty at infinity (median {np.median(sig):.4f} px)")
        figs.append(("uncertainty.png", "Projection uncertainty map (mrcal)", fig))
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:  # reported, not fatal
        figs.append(("", f"Projection uncertainty unavailable: {exc}", None))

    # 7. iterations
    fig, ax = plt.subplots(figsize=(7, 4))
    its = [hh.iteration for hh in result.history]
    ax.semilogy(its, [hh.rms_per_coordinate_px for hh in result.history], "o-", label="RMS per coordinate (px)")
    ch = [hh.change_px for hh in result.history]
    if len(its) > 1:
        ax.semilogy(its[1:], ch[1:], "s-", label="model change (px, RMS over image)")
        ax.axhline(result.params.tol_px, color="gray", ls=":", label="tolerance")
    if truth is not None:
        from .uncertainty import projection_error_vs_truth

        ax.semilogy(its, [projection_error_vs_truth(hh.camera, truth)[0] for hh in result.history], "^-",
                    label="error vs truth (px)")
    ax.set_xlabel("iteration (0 = before re-localisation)"); ax.legend()
    ax.set_xticks(its)
    figs.append(("iterations.png", "Refinement iterations", fig))

    for name, _, fig in figs:
        if fig is not None:
            _save(fig, folder / name)
    text = summary_text(result, truth)
    write_text(folder / "summary.txt", text)
    body = "\n".join(f"<h2>{html.escape(cap)}</h2>" + (f'<img src="{name}" alt="{html.escape(cap)}">' if name else "")
                     for name, cap, _ in figs)
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>body{{font-family:sans-serif;max-width:1000px;margin:auto}}img{{max-width:100%}}"
            f"pre{{background:#f4f4f4;padding:8px}}</style></head><body><h1>{html.escape(title)}</h1>"
            f"<pre>{html.escape(text)}</pre>{body}</body></html>\n")
    write_text(folder / "index.html", page)
    return folder / "index.html"
