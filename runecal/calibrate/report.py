"""The calibration report: an HTML page with PNG figures and a text summary.

What a calibration engineer looks at: a parameter table (estimate, 1-sigma, the most
correlated other parameter, what the sigmas exclude), the warnings, then figures with every
axis labelled in its unit: residual vectors over the image (rejected points marked), the
residual field binned over the image, residual magnitude vs radius, the residual histogram,
per-view RMS by name, the coverage map naming never-covered image corners, the distortion
field, mrcal's projection uncertainty (capped, contoured scale, observations overlaid), the
board poses in the camera frame, and the refinement passes converging.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .. import __version__
from ..fileio import atomic_path, write_text

__all__ = ["summary_text", "write_report"]


def deformation_lines(result, length_unit: str = "mm") -> list[str]:
    """Text lines on the target's estimated print scale and shape (with 1-sigma), heights in
    ``length_unit`` (the target's unit: "squares" for a chessboard of unknown square size)."""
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
        lines.append(f"  height {n} (s^{n[1]} t^{n[2]}) {v:+.4f} +- {s:.4f} {length_unit}")
    bx, by = d.bow_mm()
    lines.append(f"  bow: middle {bx:+.3f} {length_unit} (x) / {by:+.3f} {length_unit} (y) nearer the camera than "
                 "the edges")
    lines.append("")
    return lines


def summary_text(result, truth=None, points: str = "dots", length_unit: str = "mm") -> str:
    """Plain-text summary of a calibration (optionally against a true camera).

    ``points`` names the calibration points ("dots" on RUNE targets, "corners" on chessboards);
    ``length_unit`` is the target's length unit ("squares" for a chessboard of unknown square).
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
    lines.append(f"  converged: {result.converged}" + (f" ({result.convergence})" if result.convergence else ""))
    if truth is not None:
        e = projection_error_vs_truth(result.mrcal_model if result.lens_model == "splined" else cam, truth)[0]
        lines.append(f"projection error vs truth (RMS over the image, after the rotation fit): {e:.4f} px")
    lines.append("")
    lines.extend(deformation_lines(result, length_unit))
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

    names = [Path(n).name for n in result.observations.names]
    rejected_views = {rv.view for rv in result.rejected_views}
    q_rej = np.concatenate([result.observations.q[v][~result.inlier[v]] for v in range(result.observations.n_views)
                            if v not in rejected_views] or [np.zeros((0, 2))])

    def image_axes(ax):
        ax.set_xlim(-0.5, w - 0.5); ax.set_ylim(h - 0.5, -0.5); ax.set_aspect("equal")
        ax.set_xlabel("u (px)"); ax.set_ylabel("v (px)")

    def mark_rejected(ax):
        if len(q_rej):
            ax.plot(q_rej[:, 0], q_rej[:, 1], "x", color="red", ms=5, mew=1.2,
                    label=f"rejected ({len(q_rej)})")
            ax.legend(loc="upper right", fontsize=8)

    # 1. residual vectors
    fig, ax = plt.subplots(figsize=(8, 6), layout="constrained")
    e = np.linalg.norm(r, axis=1)
    scale = 0.05 * w / max(np.percentile(e, 99) if len(e) else 1.0, 1e-9)
    qv = ax.quiver(q[:, 0], q[:, 1], r[:, 0] * scale, r[:, 1] * scale, e, angles="xy", scale_units="xy", scale=1,
                   cmap="viridis", width=0.002)
    fig.colorbar(qv, ax=ax, label="|q_hat - q| (px)", shrink=0.8)
    image_axes(ax); mark_rejected(ax)
    ax.set_title(f"residuals q_hat - q, arrows x{scale:.0f}\nRMS per point {result.rms_per_point_px:.3f} px",
                 fontsize=10)
    figs.append(("residuals.png", "Residual vectors over the image (rejected points: red x)", fig))

    # 2. binned residual field: a systematic pattern survives the averaging, noise does not
    fig, ax = plt.subplots(figsize=(8, 6), layout="constrained")
    nb = (16, 12)
    iu = np.clip((q[:, 0] + 0.5) * nb[0] // w, 0, nb[0] - 1).astype(int) if len(q) else np.zeros(0, int)
    iv = np.clip((q[:, 1] + 0.5) * nb[1] // h, 0, nb[1] - 1).astype(int) if len(q) else np.zeros(0, int)
    cell = iv * nb[0] + iu
    cnt = np.bincount(cell, minlength=nb[0] * nb[1])
    mu = np.stack([np.bincount(cell, r[:, k], minlength=nb[0] * nb[1]) for k in (0, 1)], axis=1)
    ok = cnt >= 3
    mu[ok] /= cnt[ok, None]
    cu = (np.arange(nb[0] * nb[1]) % nb[0] + 0.5) * w / nb[0] - 0.5
    cv = (np.arange(nb[0] * nb[1]) // nb[0] + 0.5) * h / nb[1] - 0.5
    mm = np.linalg.norm(mu[ok], axis=1)
    bscale = 0.5 * w / nb[0] / max(mm.max() if len(mm) else 1.0, 1e-9)
    qv = ax.quiver(cu[ok], cv[ok], mu[ok, 0] * bscale, mu[ok, 1] * bscale, mm, angles="xy", scale_units="xy",
                   scale=1, cmap="plasma", width=0.004)
    fig.colorbar(qv, ax=ax, label="mean residual in the cell (px)", shrink=0.8)
    image_axes(ax)
    ax.set_title(f"mean residual per {nb[0]}x{nb[1]} cell (cells with >= 3 points), arrows x{bscale:.0f}",
                 fontsize=10)
    figs.append(("residual_field.png", "Binned residual field: a pattern here is a model error, not noise", fig))

    # 3. residual magnitude vs radius
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    rad = np.linalg.norm(q - [cam.cx, cam.cy], axis=1)
    ax.plot(rad, e, ".", ms=2, alpha=0.4, color="tab:blue", label="inlier points")
    if len(rad) > 20:
        edges = np.linspace(0, rad.max(), 13)
        k = np.digitize(rad, edges) - 1
        med = [np.sqrt(np.mean(e[k == i] ** 2)) if np.any(k == i) else np.nan for i in range(12)]
        ax.plot(0.5 * (edges[1:] + edges[:-1]), med, "o-", color="black", label="RMS per radius bin")
    if len(q_rej):
        rr = []
        for v in range(result.observations.n_views):
            if v in rejected_views:
                continue
            m = ~result.inlier[v]
            rr.append(np.c_[np.linalg.norm(result.observations.q[v][m] - [cam.cx, cam.cy], axis=1),
                            np.linalg.norm(result.residuals[v][m], axis=1)])
        rr = np.concatenate(rr)
        ax.plot(rr[:, 0], rr[:, 1], "x", color="red", label="rejected")
    ax.set_xlabel("distance from the principal point (px)"); ax.set_ylabel("|q_hat - q| (px)")
    ax.legend(fontsize=8); ax.set_title("residual magnitude vs image radius", fontsize=10)
    figs.append(("residual_radius.png", "Residual magnitude vs radius (a rising curve: the lens model is too "
                                        "simple for the image edges)", fig))

    # 4. histogram
    fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
    ax.hist(r.ravel(), bins=80, color="tab:blue", alpha=0.8, density=True, label="u and v residuals")
    s = result.rms_per_coordinate_px
    x = np.linspace(r.min(initial=-1e-3), r.max(initial=1e-3), 200)
    ax.plot(x, np.exp(-0.5 * (x / s) ** 2) / (s * np.sqrt(2 * np.pi)), "k--", label=f"N(0, {s:.3f}^2)")
    ax.set_xlabel("residual per coordinate (px)"); ax.set_ylabel("density (1/px)"); ax.legend()
    figs.append(("histogram.png", "Residual histogram (per coordinate, inliers)", fig))

    # 5. per-image RMS, with the views' names
    V = result.observations.n_views
    fig, ax = plt.subplots(figsize=(max(7, 0.3 * V), 4.5), layout="constrained")
    rms = [float(np.sqrt(np.mean(np.sum(result.residuals[v][result.inlier[v]] ** 2, axis=1))))
           if result.inlier[v].any() else 0.0 for v in range(V)]
    ax.bar(range(V), rms, color=["tab:red" if v in rejected_views else "tab:blue" for v in range(V)])
    ax.set_xticks(range(V)); ax.set_xticklabels(names, rotation=90, fontsize=7)
    ax.set_xlabel("view (red: rejected)"); ax.set_ylabel("RMS per point (px)")
    figs.append(("per_image_rms.png", "Per-image RMS", fig))

    # 6. coverage, with the never-covered image corners named
    fig, ax = plt.subplots(figsize=(8, 6), layout="constrained")
    c = coverage_counts(q, cam.size, (32, 24))
    im = ax.imshow(c, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="magma")
    fig.colorbar(im, ax=ax, label="points per cell (cell = 1/32 x 1/24 of the image)", shrink=0.8)
    image_axes(ax)
    f = result.params.corner_fraction
    corners = {"top-left": (q[:, 0] < f * w) & (q[:, 1] < f * h), "top-right": (q[:, 0] > (1 - f) * w) & (q[:, 1] < f * h),
               "bottom-left": (q[:, 0] < f * w) & (q[:, 1] > (1 - f) * h),
               "bottom-right": (q[:, 0] > (1 - f) * w) & (q[:, 1] > (1 - f) * h)}
    never = [k for k, m in corners.items() if not m.any()]
    ax.set_title("coverage of the image by the points used; never covered: " + (", ".join(never) or "none"),
                 fontsize=10)
    figs.append(("coverage.png", "Coverage heat map" + (f" (never covered: {', '.join(never)} corner; the "
                                                         "distortion there is extrapolated)" if never else ""), fig))

    # 7. distortion field
    fig, ax = plt.subplots(figsize=(8, 6), layout="constrained")
    gu, gv = np.meshgrid(np.linspace(0, w - 1, 24), np.linspace(0, h - 1, 18))
    g = np.c_[gu.ravel(), gv.ravel()]
    und = cam.undistort_pixels(g)
    d = g - und
    mag = np.linalg.norm(d, axis=1)
    cs = ax.contourf(gu, gv, mag.reshape(gu.shape), levels=20, cmap="Blues")
    fig.colorbar(cs, ax=ax, label="|distorted - undistorted| (px)", shrink=0.8)
    ax.quiver(und[:, 0], und[:, 1], d[:, 0], d[:, 1], angles="xy", scale_units="xy", scale=1, width=0.002)
    image_axes(ax)
    ax.set_title(f"distortion field ({cam.lens_model}):\narrows from the undistorted to the distorted pixel",
                 fontsize=10)
    figs.append(("distortion.png", "Distortion field", fig))

    # 8. projection uncertainty: capped, contoured scale, observations overlaid
    try:
        gq, sig = projection_uncertainty_map(result.mrcal_model, grid=(32, 24))
        fig, ax = plt.subplots(figsize=(8, 6), layout="constrained")
        med = float(np.median(sig))
        cap = float(min(np.max(sig), max(5.0 * med, 1e-6)))
        levels = np.linspace(0, cap, 11)
        cs = ax.contourf(gq[..., 0], gq[..., 1], np.minimum(sig, cap), levels=levels, cmap="viridis", extend="max")
        cl = ax.contour(gq[..., 0], gq[..., 1], sig, levels=levels[1:-1:2], colors="white", linewidths=0.6)
        ax.clabel(cl, fmt="%.3g", fontsize=7)
        fig.colorbar(cs, ax=ax, label=f"projection uncertainty, px (1-sigma, capped at {cap:.3g})", shrink=0.8)
        ax.plot(q[:, 0], q[:, 1], ",", color="white", alpha=0.5)
        image_axes(ax)
        ax.set_title(f"mrcal projection uncertainty at infinity\nmedian {med:.4f} px, max {np.max(sig):.3g} px "
                     f"(white: the observations)", fontsize=10)
        figs.append(("uncertainty.png", "Projection uncertainty map (mrcal; the noise-only part: see the note "
                                        "on the sigmas)", fig))
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:  # reported, not fatal
        figs.append(("", f"Projection uncertainty unavailable: {exc}", None))

    # 9. board poses in the camera frame
    act = np.flatnonzero(np.isfinite(result.rt_cam_board[:, 0]))
    if len(act) and _board_outline(result) is not None:
        from ..camera import transform_points

        P = _board_outline(result)
        fig = plt.figure(figsize=(8, 6), layout="constrained")
        ax = fig.add_subplot(projection="3d")
        for v in act:
            o = transform_points(result.rt_cam_board[v], P)
            ax.plot(o[:, 0], o[:, 2], -o[:, 1], "-", lw=1)
        z = max(float(np.nanmedian(result.rt_cam_board[act, 5])), 1.0)
        fr = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * [w / 2 / cam.fx, h / 2 / cam.fy] * 0.2 * z
        for a in fr[:4]:
            ax.plot([0, a[0]], [0, 0.2 * z], [0, -a[1]], color="black", lw=0.8)
        ax.plot(fr[:, 0], np.full(5, 0.2 * z), -fr[:, 1], color="black", lw=0.8)
        ax.set_xlabel("x (mm)"); ax.set_ylabel("z, forward (mm)"); ax.set_zlabel("-y, up (mm)")
        ax.set_title(f"{len(act)} board poses in the camera frame (camera: black frustum)", fontsize=10)
        figs.append(("poses.png", "Board poses", fig))

    # 10. iterations
    fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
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
    ax.set_xlabel("pass (0 = before re-measuring the points with the model)"); ax.set_ylabel("px")
    ax.legend(); ax.set_xticks(its)
    figs.append(("iterations.png", "Refinement passes", fig))

    for name, _, fig in figs:
        if fig is not None:
            _save(fig, folder / name)
    views_html = _view_panels(result, folder, rms, names, rejected_views)
    text = summary_text(result, truth)
    write_text(folder / "summary.txt", text)
    body = "\n".join(f"<h2>{html.escape(cap)}</h2>" + (f'<img src="{name}" alt="{html.escape(cap)}">' if name else "")
                     for name, cap, _ in figs)
    warn = "".join(f"<li>{html.escape(x)}</li>" for x in result.warnings)
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>body{{font-family:sans-serif;max-width:1000px;margin:auto}}img{{max-width:100%}}"
            f"table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 8px;text-align:right}}"
            f"pre{{background:#f4f4f4;padding:8px;white-space:pre-wrap}}</style></head><body>"
            f"<h1>{html.escape(title)}</h1>{parameter_table_html(result, truth)}"
            + (f"<h2>Warnings</h2><ul>{warn}</ul>" if warn else "")
            + f"{body}{views_html}<h2>Full summary</h2><pre>{html.escape(text)}</pre></body></html>\n")
    write_text(folder / "index.html", page)
    return folder / "index.html"


def _view_panels(result, folder: Path, rms, names, rejected_views, width: int = 480, max_views: int = 60) -> str:
    """One thumbnail per view (``views/<n>.jpg``): the image when readable (else white), the
    points used (green), their residuals q_hat - q magnified (yellow, same factor in every
    view), the rejected points (red x); returns the HTML section."""
    import cv2

    from ..fileio import write_bytes

    V = min(result.observations.n_views, max_views)
    if V == 0:
        return ""
    w, h = result.camera.size
    k = width / w
    e_all = [np.linalg.norm(result.residuals[v][result.inlier[v]], axis=1) for v in range(V)
             if v not in rejected_views and result.inlier[v].any()]
    e99 = np.percentile(np.concatenate(e_all), 99) if e_all else 1.0
    mag = 0.03 * width / max(e99, 1e-9)  # thumbnail px per px of residual
    cells = []
    for v in range(V):
        img = None
        path = Path(result.observations.names[v])
        if path.is_file():
            img = cv2.imread(str(path), cv2.IMREAD_REDUCED_GRAYSCALE_2 if w >= 2 * width else cv2.IMREAD_GRAYSCALE)
        if img is None or img.shape[1] < 8:
            img = np.full((int(round(h * k)), width), 255, np.uint8)
        img = cv2.cvtColor(cv2.resize(img, (width, int(round(h * k))), interpolation=cv2.INTER_AREA),
                           cv2.COLOR_GRAY2BGR)
        q = result.observations.q[v] * k
        m = result.inlier[v]
        r = result.residuals[v]
        for (u0, v0), ok, (du, dv) in zip(q, m, np.nan_to_num(r)):
            p0 = (int(round(u0)), int(round(v0)))
            if ok and v not in rejected_views:
                cv2.circle(img, p0, 2, (0, 200, 0), -1)
                cv2.line(img, p0, (int(round(u0 + du * mag)), int(round(v0 + dv * mag))), (0, 220, 255), 1)
            else:
                cv2.drawMarker(img, p0, (0, 0, 255), cv2.MARKER_TILTED_CROSS, 7, 2)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
        if not ok:
            continue
        write_bytes(folder / "views" / f"{v:03d}.jpg", buf.tobytes())
        state = "rejected: " + next(rv.reason for rv in result.rejected_views if rv.view == v) \
            if v in rejected_views else f"RMS {rms[v]:.3f} px/point, {int(m.sum())} used, {int((~m).sum())} rejected"
        cells.append(f'<figure style="display:inline-block;margin:4px;width:{width}px">'
                     f'<img src="views/{v:03d}.jpg" alt="{html.escape(names[v])}">'
                     f"<figcaption><b>{html.escape(names[v])}</b>: {html.escape(state)}</figcaption></figure>")
    more = (f"<p>(the first {V} of {result.observations.n_views} views)</p>"
            if result.observations.n_views > V else "")
    return (f"<h2>Views</h2><p>Green: points used; yellow: their residuals q_hat - q magnified {mag:.0f}x; red x: "
            f"rejected points.</p>{more}" + "".join(cells))


def _board_outline(result) -> np.ndarray | None:
    """(5, 3) float, mm, board frame: the outline of the target points of the solve, or None."""
    try:
        pts = result.solution.optimization_inputs.get("points")
    except AttributeError:
        pts = None
    if pts is None or not len(pts):
        return None
    P = np.asarray(pts, float)
    (x0, y0), (x1, y1) = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, 0]], float)


def parameter_table_html(result, truth=None) -> str:
    """HTML table of the intrinsics: estimate, 1-sigma, the most correlated other parameter.

    The sigmas come from the residual noise alone (mrcal/OpenCV covariance); a systematic
    bias of the measured points (dot-centre or corner bias, a wrong target model) is not in
    them, and the note under the table says so.
    """
    from .uncertainty import INTRINSIC_NAMES, intrinsics_vector

    cam = result.camera
    names = INTRINSIC_NAMES(len(cam.dist))
    vec = intrinsics_vector(cam)
    tv = intrinsics_vector(truth) if truth is not None and len(truth.dist) == len(cam.dist) else None
    cov = result.covariance
    corr = None
    if cov is not None and np.shape(cov) == (len(names), len(names)):
        sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
        corr = np.asarray(cov) / np.outer(sd, sd)
    unit = {"fx": "px", "fy": "px", "cx": "px", "cy": "px"}
    rows = []
    for i, n in enumerate(names):
        sg = result.sigma.get(n, float("nan"))
        cells = [html.escape(n), f"{vec[i]:.6g}", f"{sg:.3g}" if np.isfinite(sg) else "-", unit.get(n, "")]
        if corr is not None:
            c = corr[i].copy()
            c[i] = 0
            j = int(np.argmax(np.abs(c)))
            cells.append(f"{names[j]} {c[j]:+.2f}")
        if tv is not None:
            cells += [f"{tv[i]:.6g}", f"{vec[i] - tv[i]:+.3g}"]
        rows.append("<tr>" + "".join(f"<td>{x}</td>" for x in cells) + "</tr>")
    hdr = ["parameter", "estimate", "1-sigma", "unit"] + (["strongest correlation"] if corr is not None else []) \
        + (["truth", "error"] if tv is not None else [])
    n_used = int(np.isfinite(result.rt_cam_board[:, 0]).sum())
    return (f"<p>runecal {__version__}, lens model <b>{html.escape(result.lens_model)}</b>, image "
            f"{cam.size[0]} x {cam.size[1]} px, {n_used} of {result.observations.n_views} views, "
            f"{result.n_inliers} points; RMS per point {result.rms_per_point_px:.4f} px (OpenCV's), per coordinate "
            f"{result.rms_per_coordinate_px:.4f} px (mrcal's).</p>"
            "<table><tr>" + "".join(f"<th>{x}</th>" for x in hdr) + "</tr>" + "".join(rows) + "</table>"
            "<p><small>The 1-sigma values come from the residual noise alone (the covariance of the least-squares "
            "solve). They exclude systematic errors: a bias of the measured dot centres or corners, a target that "
            "is not as described, a lens model too simple for the lens. Such errors show as a pattern in the "
            "binned residual field below, not in these numbers."
            + (" Splined model: the table is its opencv8 approximation." if result.lens_model == "splined" else "")
            + "</small></p>")
