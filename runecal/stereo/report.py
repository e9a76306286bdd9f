"""The stereo report: ``index.html`` + ``report.json`` + figures.

Contents: baseline with its sigma, relative rotation with its sigma, per-camera intrinsics with
sigmas, RMS values (per point and per coordinate, named so), per-pair table and figure of the
epipolar error, reprojection residuals of both cameras, and a rectified example pair with
horizontal lines (needs the images to be readable).
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["write_report", "rectified_pair_image"]


def _save(fig, path: Path) -> None:
    from ..fileio import atomic_path

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    import matplotlib.pyplot as plt

    plt.close(fig)


def _grey8(img: np.ndarray) -> np.ndarray:
    import cv2

    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)
    if img.dtype == np.uint16:
        img = (img / 257.0).astype(np.uint8)
    elif img.dtype != np.uint8:
        img = np.clip(np.asarray(img, float) * (255.0 if img.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    return img


def rectified_pair_image(img_left: np.ndarray, img_right: np.ndarray, rig, rect, q_left: np.ndarray | None = None,
                         q_right: np.ndarray | None = None, n_lines: int = 24) -> np.ndarray:
    """Side-by-side rectified images with horizontal lines (and matched dots, if given).

    Parameters
    ----------
    img_left, img_right : (H, W) or (H, W, 3) arrays, raw images
    rig : Rig
    rect : Rectification
    q_left, q_right : (C, 2) float, pixels, raw images, optional
        Matching dots: drawn at their rectified positions (same row if the rig is right).
    n_lines : int
        Horizontal lines drawn across both images.

    Returns
    -------
    (H, 2W, 3) uint8, BGR
    """
    import cv2

    from .geometry import rectify_maps, rectify_points

    (mlx, mly), (mrx, mry) = rectify_maps(rect, rig.camera_left, rig.camera_right)
    L = cv2.remap(_grey8(img_left), mlx, mly, cv2.INTER_LINEAR)
    R = cv2.remap(_grey8(img_right), mrx, mry, cv2.INTER_LINEAR)
    out = cv2.cvtColor(np.hstack([L, R]), cv2.COLOR_GRAY2BGR)
    H, W = L.shape
    colours = [(0, 0, 255), (0, 160, 0), (255, 0, 0), (0, 160, 255)]
    for k, y in enumerate(np.linspace(H / (n_lines + 1), H - H / (n_lines + 1), n_lines)):
        cv2.line(out, (0, int(round(y))), (2 * W - 1, int(round(y))), colours[k % 4], 1, cv2.LINE_AA)
    if q_left is not None and q_right is not None and len(q_left):
        a = rectify_points(rig.camera_left, rect.R1, rect.P1, q_left)
        b = rectify_points(rig.camera_right, rect.R2, rect.P2, q_right)
        for (u, v) in a:
            cv2.circle(out, (int(round(u)), int(round(v))), 3, (0, 255, 255), 1, cv2.LINE_AA)
        for (u, v) in b:
            cv2.circle(out, (int(round(u + W)), int(round(v))), 3, (0, 255, 255), 1, cv2.LINE_AA)
    return out


def write_report(folder: str | Path, res, obs, rect, pairs: Sequence[tuple[str, str]] | None = None,
                 mono: Sequence[Any] = (None, None),
                 inputs: dict | None = None, title: str = "runecal stereo calibration") -> Path:
    """Write the report into ``folder``; returns the path of ``index.html``.

    Parameters
    ----------
    folder : path
    res : RigResult
    obs : RigObservations
    rect : Rectification or None
    pairs : list of (left_path, right_path), optional
        Image files, for the rectified example pair (skipped when unreadable).
    mono : (CalibrationResult or None, CalibrationResult or None)
        Mono results, summarised when given.
    inputs : dict, optional
        Provenance recorded in report.json.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .. import __version__
    from ..fileio import write_json, write_text
    from ..detect.pipeline import read_image

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    V = obs.n_pairs
    figs: list[tuple[str, str]] = []
    notes: list[str] = []

    # -- epipolar error and RMS per pair -------------------------------------------------
    fig, ax = plt.subplots(figsize=(max(6, 0.35 * V + 2), 3.6))
    x = np.arange(V)
    ax.bar(x - 0.27, res.pair_rms_per_point_px[:, 0], 0.27, label="reprojection RMS left (px, per point)")
    ax.bar(x, res.pair_rms_per_point_px[:, 1], 0.27, label="reprojection RMS right (px, per point)")
    ax.bar(x + 0.27, res.pair_epipolar_rms_px, 0.27, label="epipolar RMS (px)", color="k")
    for v in np.flatnonzero(~res.pair_used):
        ax.axvspan(v - 0.5, v + 0.5, color="r", alpha=0.15)
    ax.set_xticks(x)
    ax.set_xticklabels([str(v) for v in x], fontsize=7)
    ax.set_xlabel("pair (red: rejected)")
    ax.set_ylabel("pixels")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=3)
    ax.set_title("per-pair errors")
    _save(fig, folder / "per_pair.png")
    figs.append(("per_pair.png", "Per-pair reprojection RMS of each camera and epipolar RMS (distance of a dot to "
                 "the epipolar line of its match, both images, distortion removed)."))

    # -- residual scatter -----------------------------------------------------------------
    fig, axes = plt.subplots(1, 2, figsize=(8, 4))
    for ax, side, resid, inl in ((axes[0], "left", res.residual_left, res.inlier_left),
                                 (axes[1], "right", res.residual_right, res.inlier_right)):
        r_in = np.concatenate([r[m] for r, m in zip(resid, inl)] + [np.zeros((0, 2))])
        r_out = np.concatenate([r[~m] for r, m, u in zip(resid, inl, res.pair_used) if u] + [np.zeros((0, 2))])
        ax.plot(r_in[:, 0], r_in[:, 1], ".", ms=1.5, alpha=0.5, label=f"inliers ({len(r_in)})")
        if len(r_out):
            ax.plot(r_out[:, 0], r_out[:, 1], "rx", ms=4, label=f"rejected ({len(r_out)})")
        lim = 4 * max(res.sigma_px, 1e-3)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_title(f"{side} residuals (px)")
        ax.legend(fontsize=7)
    _save(fig, folder / "residuals.png")
    figs.append(("residuals.png", "Reprojection residuals (projected - measured, px) of every dot, each camera."))

    # -- rectified example pair ------------------------------------------------------------
    example = None
    if rect is not None and pairs:
        order = np.argsort([-(len(obs.common(v)[0]) if res.pair_used[v] else -1) for v in range(V)])
        for v in order[:3]:
            a, b = pairs[v]
            ia, ib = read_image(a), read_image(b)
            if ia is None or ib is None:
                continue
            _, ql, qr = obs.common(v)
            img = rectified_pair_image(ia, ib, res.rig, rect, ql, qr)
            import cv2

            from ..fileio import atomic_path

            with atomic_path(folder / "rectified_pair.png", suffix=".png") as tmp:
                cv2.imwrite(str(tmp), img)
            example = int(v)
            figs.append(("rectified_pair.png", f"Pair {v} ({html.escape(obs.names[v])}) rectified, with horizontal "
                         "lines; yellow circles: the dots seen by both cameras, at their rectified positions "
                         "(on one row when the calibration is right)."))
            break
        if example is None:
            notes.append("no readable image pair: rectified example skipped")

    # -- numbers ------------------------------------------------------------------------------
    cl, cr = res.camera_left, res.camera_right
    doc = {
        "runecal": __version__,
        "format": "runecal-stereo-report-1",
        "inputs": inputs or {},
        "params": {k: getattr(res.params, k) for k in res.params.__dataclass_fields__},
        "baseline_mm": res.baseline_mm, "sigma_baseline_mm": res.sigma_baseline_mm,
        "rt_right_left": res.rt_right_left.tolist(), "sigma_translation_mm": res.sigma_translation_mm.tolist(),
        "sigma_rotation_deg": res.sigma_rotation_deg, "sigma_rotation_axes_deg": res.sigma_rotation_axes_deg.tolist(),
        "rms_per_point_px": res.rms_per_point_px, "rms_per_coordinate_px": res.rms_per_coordinate_px,
        "epipolar_rms_px": res.epipolar_rms_px, "noise_sigma_px": res.sigma_px,
        "camera_left": cl.to_dict(), "camera_right": cr.to_dict(),
        "sigma_intrinsics_left": res.sigma_intrinsics_left.tolist(),
        "sigma_intrinsics_right": res.sigma_intrinsics_right.tolist(),
        "pairs": [{"name": obs.names[v], "used": bool(res.pair_used[v]), "reason": res.pair_reason[v],
                   "n_dots_left": int(obs.counts()[v, 0]), "n_dots_right": int(obs.counts()[v, 1]),
                   "n_common": int(len(obs.common(v)[0])),
                   "rms_per_point_left_px": _num(res.pair_rms_per_point_px[v, 0]),
                   "rms_per_point_right_px": _num(res.pair_rms_per_point_px[v, 1]),
                   "epipolar_rms_px": _num(res.pair_epipolar_rms_px[v])} for v in range(V)],
        "rejected_dots": res.rejected_dots, "example_pair": example, "notes": notes,
    }
    write_json(folder / "report.json", doc)

    def row(*cells):
        return "<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>"

    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"]
    intr_rows = []
    for side, cam, s in (("left", cl, res.sigma_intrinsics_left), ("right", cr, res.sigma_intrinsics_right)):
        vals = np.r_[cam.fx, cam.fy, cam.cx, cam.cy, cam.dist]
        intr_rows.append(row(side, " ".join(f"{n}={v:.6g}&plusmn;{e:.2g}" for n, v, e in zip(names, vals, s))))
    pair_rows = "".join(row(v, html.escape(obs.names[v]), "yes" if res.pair_used[v] else "no: " +
                            html.escape(res.pair_reason[v]), f"{obs.counts()[v, 0]}/{obs.counts()[v, 1]}",
                            len(obs.common(v)[0]), f"{res.pair_rms_per_point_px[v, 0]:.3f}",
                            f"{res.pair_rms_per_point_px[v, 1]:.3f}", f"{res.pair_epipolar_rms_px[v]:.3f}")
                        for v in range(V))
    t = res.rt_right_left
    body = f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} td{{padding:2px 8px}}
table{{border-collapse:collapse}} tr:nth-child(even){{background:#f4f4f4}} img{{max-width:100%}}</style></head><body>
<h1>{html.escape(title)}</h1>
<p>runecal {__version__}. Convention: <code>p_right = R p_left + T</code> (OpenCV stereoCalibrate's R, T), mm.</p>
<h2>Rig</h2><table>
{row("baseline |T|", f"{res.baseline_mm:.4f} &plusmn; {res.sigma_baseline_mm:.4f} mm (1 sigma)")}
{row("T", " ".join(f"{v:.4f}" for v in t[3:]) + " mm &plusmn; " + " ".join(f"{v:.4f}" for v in res.sigma_translation_mm))}
{row("R (Rodrigues, deg)", " ".join(f"{np.degrees(v):.5f}" for v in t[:3]))}
{row("rotation sigma", f"{res.sigma_rotation_deg:.5f} deg (RMS of the rotation-error angle); per axis "
     + " ".join(f"{v:.5f}" for v in res.sigma_rotation_axes_deg))}
{row("reprojection RMS", f"{res.rms_per_point_px:.4f} px per point = {res.rms_per_coordinate_px:.4f} px per coordinate "
     f"(left {res.rms_per_point_left_px:.4f}, right {res.rms_per_point_right_px:.4f} per point)")}
{row("epipolar RMS", f"{res.epipolar_rms_px:.4f} px (dots seen by both cameras, both images)")}
{row("noise sigma", f"{res.sigma_px:.4f} px per coordinate (used for the covariance)")}
{row("pairs used", f"{int(res.pair_used.sum())} / {V}; dots rejected: {res.rejected_dots}")}
</table>
<h2>Intrinsics (1 sigma)</h2><table>{"".join(intr_rows)}</table>
<h2>Pairs</h2><table>{row("#", "pair", "used", "dots L/R", "common", "RMS L px/pt", "RMS R px/pt", "epipolar px")}
{pair_rows}</table>
{"".join(f'<h3>{html.escape(f)}</h3><p>{c}</p><img src="{f}">' for f, c in figs)}
{"".join(f"<p>note: {html.escape(n)}</p>" for n in notes)}
</body></html>
"""
    write_text(folder / "index.html", body)
    return folder / "index.html"


def _num(x) -> float | None:
    return None if not np.isfinite(x) else float(x)
