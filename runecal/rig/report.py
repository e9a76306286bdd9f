"""The rig report: ``index.html`` + ``report.json`` + static figures.

Contents: every camera's intrinsics with sigmas and reprojection RMS; every camera pair's
baseline and rotation with their sigmas (bridged pairs marked); figures of each camera's
residuals, the per-frame co-visibility matrix (dots each camera saw in each frame, rejected
frames marked), the per-frame RMS, and the rig drawn in 3D in the reference camera's frame
with each camera's baseline sigma.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["write_report"]

_INTR = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"]


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)


def _num(x) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def _fig_residuals(res, folder: Path) -> str:
    import matplotlib.pyplot as plt

    C = len(res.cameras)
    cols = min(C, 4)
    rows = int(np.ceil(C / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.4 * rows), squeeze=False)
    lim = 4 * max(res.sigma_px, 1e-3)
    for c in range(rows * cols):
        ax = axes[c // cols][c % cols]
        if c >= C:
            ax.axis("off")
            continue
        F = len(res.frame_used)
        r_in = np.concatenate([res.residual[f][c][res.inlier[f][c]] for f in range(F)] + [np.zeros((0, 2))])
        r_out = np.concatenate([res.residual[f][c][~res.inlier[f][c]] for f in range(F) if res.frame_used[f]]
                               + [np.zeros((0, 2))])
        ax.plot(r_in[:, 0], r_in[:, 1], ".", ms=1.5, alpha=0.5, label=f"inliers ({len(r_in)})")
        if len(r_out):
            ax.plot(r_out[:, 0], r_out[:, 1], "rx", ms=4, label=f"rejected ({len(r_out)})")
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel("u residual (px)")
        ax.set_ylabel("v residual (px)")
        ax.set_title(f"{res.camera_names[c]}: RMS {res.camera_rms_per_point_px[c]:.3f} px/point", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    _save(fig, folder / "residuals.png")
    return "residuals.png"


def _fig_covisibility(res, obs, folder: Path) -> str:
    import matplotlib.pyplot as plt

    counts = obs.counts().astype(float)
    F, C = counts.shape
    fig, ax = plt.subplots(figsize=(1.2 * C + 2.5, max(3.0, 0.18 * F + 1.2)))
    shown = np.where(counts > 0, counts, np.nan)
    im = ax.imshow(shown, aspect="auto", cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=ax, label="dots seen (blank: none)")
    for f in np.flatnonzero(~res.frame_used):
        ax.axhspan(f - 0.5, f + 0.5, color="r", alpha=0.25)
    ax.set_xticks(range(C))
    ax.set_xticklabels(res.camera_names, rotation=30, fontsize=8)
    step = max(1, F // 30)
    ax.set_yticks(range(0, F, step))
    ax.set_yticklabels([obs.frame_names[f][:16] for f in range(0, F, step)], fontsize=7)
    ax.set_xlabel("camera")
    ax.set_ylabel("frame (red: rejected)")
    ax.set_title("co-visibility: dots per camera and frame")
    _save(fig, folder / "covisibility.png")
    return "covisibility.png"


def _fig_frame_rms(res, folder: Path) -> str:
    import matplotlib.pyplot as plt

    F, C = res.frame_rms_per_point_px.shape
    fig, ax = plt.subplots(figsize=(max(6, 0.3 * F + 2), 3.4))
    w = 0.8 / C
    x = np.arange(F)
    for c in range(C):
        ax.bar(x - 0.4 + (c + 0.5) * w, res.frame_rms_per_point_px[:, c], w, label=res.camera_names[c])
    ax.set_xlabel("frame index")
    ax.set_ylabel("reprojection RMS (px per point)")
    ax.legend(fontsize=7, ncol=min(C, 6))
    ax.set_title("per-frame reprojection RMS of each camera")
    _save(fig, folder / "per_frame.png")
    return "per_frame.png"


def _fig_rig3d(res, folder: Path) -> str:
    import matplotlib.pyplot as plt

    from ..camera import R_from_r

    C = len(res.cameras)
    centres, axes_z, axes_x = [], [], []
    for c in range(C):
        R = R_from_r(res.rt_cam_ref[c][:3])
        centres.append(-R.T @ res.rt_cam_ref[c][3:])
        axes_z.append(R.T @ np.array([0.0, 0.0, 1.0]))
        axes_x.append(R.T @ np.array([1.0, 0.0, 0.0]))
    P = np.array(centres)
    span = max(float(np.ptp(P, axis=0).max()), 50.0)
    L = 0.3 * span
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    # plotted as (x, z, -y): x right, z forward, y down in the camera convention
    def tr(p):
        return p[..., 0], p[..., 2], -p[..., 1]

    for a in range(C):
        for b in range(a + 1, C):
            if res.shared_frames[a, b] > 0:
                seg = P[[a, b]]
                ax.plot(*tr(seg), color="0.7", lw=0.8)
    for c in range(C):
        ax.scatter(*tr(P[c:c + 1]), s=30, color="k")
        ax.plot(*tr(np.array([P[c], P[c] + L * axes_z[c]])), color="b", lw=1.5)
        ax.plot(*tr(np.array([P[c], P[c] + 0.5 * L * axes_x[c]])), color="r", lw=1.0)
        label = res.camera_names[c]
        if c != res.reference:
            label += (f"\n{res.baseline_mm[c]:.2f} \u00b1 {res.sigma_baseline_mm[c]:.3f} mm"
                      f"\n\u03c3rot {res.sigma_rotation_deg[c]:.4f}\u00b0")
        else:
            label += " (reference)"
        ax.text(*tr(P[c]), label, fontsize=7)
    ax.set_xlabel("x (mm, reference camera)")
    ax.set_ylabel("z, forward (mm)")
    ax.set_zlabel("-y, up (mm)")
    lo, hi = P.min(axis=0) - L, P.max(axis=0) + L
    mid, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max())
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[2] - half, mid[2] + half)
    ax.set_zlim(-mid[1] - half, -mid[1] + half)
    ax.set_title("rig (blue: optical axes, red: x axes; grey: pairs sharing frames)", fontsize=9)
    _save(fig, folder / "rig3d.png")
    return "rig3d.png"


def write_report(folder: str | Path, res, obs, provenance: Mapping[str, Any] | None = None,
                 title: str = "runecal rig calibration") -> Path:
    """Write the report into ``folder``; returns the path of ``index.html``.

    Parameters
    ----------
    folder : path
    res : MultiRigResult
    obs : FrameObservations
    provenance : mapping, optional
        Version, inputs and parameters recorded in report.json.
    """
    import matplotlib

    matplotlib.use("Agg")

    from .. import __version__
    from ..fileio import write_json, write_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    figs = [
        (_fig_rig3d(res, folder), "The rig in the reference camera's frame (mm), each camera's distance to the "
                                  "reference with its 1-sigma and its rotation sigma."),
        (_fig_covisibility(res, obs, folder), "Dots each camera saw in each frame; cameras that never share a "
                                              "frame are tied through the others."),
        (_fig_residuals(res, folder), "Reprojection residuals (projected - measured, px) of every dot, per camera."),
        (_fig_frame_rms(res, folder), "Per-frame reprojection RMS (px per point) of each camera."),
    ]
    C = len(res.cameras)
    counts = obs.counts()
    doc = dict(provenance or {})
    doc.setdefault("runecal", __version__)
    doc.update({
        "format": "runecal-rig-report-1",
        "reference": res.camera_names[res.reference],
        "rms_per_point_px": res.rms_per_point_px, "rms_per_coordinate_px": res.rms_per_coordinate_px,
        "noise_sigma_px": res.sigma_px, "rejected_dots": res.rejected_dots,
        "cameras": [{"name": res.camera_names[c], "camera": res.cameras[c].to_dict(),
                     "sigma_intrinsics": res.sigma_intrinsics[c].tolist(),
                     "rt_cam_ref": res.rt_cam_ref[c].tolist(), "baseline_mm": float(res.baseline_mm[c]),
                     "sigma_baseline_mm": float(res.sigma_baseline_mm[c]),
                     "sigma_rotation_deg": float(res.sigma_rotation_deg[c]),
                     "rms_per_point_px": _num(res.camera_rms_per_point_px[c]),
                     "frames_seen": int((counts[:, c] > 0).sum())} for c in range(C)],
        "pairs": [{"a": p.names[0], "b": p.names[1], "rt_b_a": p.rt_b_a.tolist(), "baseline_mm": p.baseline_mm,
                   "sigma_baseline_mm": p.sigma_baseline_mm, "sigma_rotation_deg": p.sigma_rotation_deg,
                   "shared_frames": p.shared_frames} for p in res.pairs],
        "frames": [{"name": obs.frame_names[f], "used": bool(res.frame_used[f]), "reason": res.frame_reason[f],
                    "dots": counts[f].tolist(),
                    "rms_per_point_px": [_num(v) for v in res.frame_rms_per_point_px[f]]}
                   for f in range(obs.n_frames)],
        "shared_frames": res.shared_frames.tolist(),
        "spanning_tree": [[res.camera_names[a], res.camera_names[b]] for a, b in res.spanning_tree],
    })
    write_json(folder / "report.json", doc)

    def row(*cells, tag="td"):
        return "<tr>" + "".join(f"<{tag}>{c}</{tag}>" for c in cells) + "</tr>"

    cam_rows = []
    for c in range(C):
        cam = res.cameras[c]
        vals = np.r_[cam.fx, cam.fy, cam.cx, cam.cy, cam.dist]
        s = res.sigma_intrinsics[c]
        cam_rows.append(row(html.escape(res.camera_names[c]) + (" (reference)" if c == res.reference else ""),
                            " ".join(f"{n}={v:.6g}&plusmn;{e:.2g}" for n, v, e in zip(_INTR, vals, s)),
                            f"{res.camera_rms_per_point_px[c]:.4f}", int((counts[:, c] > 0).sum())))
    pair_rows = [row(html.escape(f"{p.names[0]} -> {p.names[1]}"), f"{p.baseline_mm:.4f} &plusmn; {p.sigma_baseline_mm:.4f}",
                     " ".join(f"{v:.4f}" for v in p.rt_b_a[3:]) + " &plusmn; "
                     + " ".join(f"{v:.4f}" for v in p.sigma_translation_mm),
                     f"{p.sigma_rotation_deg:.5f}", p.shared_frames if p.shared_frames else "0 (bridged)")
                 for p in res.pairs]
    body = f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} td,th{{padding:2px 8px}}
table{{border-collapse:collapse}} tr:nth-child(even){{background:#f4f4f4}} img{{max-width:100%}}</style></head><body>
<h1>{html.escape(title)}</h1>
<p>runecal {__version__}. {C} cameras, reference <b>{html.escape(res.camera_names[res.reference])}</b>;
{int(res.frame_used.sum())} of {len(res.frame_used)} frames used, {res.rejected_dots} dots rejected.
Reprojection RMS {res.rms_per_point_px:.4f} px per point = {res.rms_per_coordinate_px:.4f} px per coordinate;
noise sigma {res.sigma_px:.4f} px per coordinate (used for the covariance).
Convention: <code>p_b = R p_a + T</code> (mm); rotation sigma = RMS of the rotation-error angle.</p>
<h2>Cameras (1 sigma)</h2><table>{row("camera", "intrinsics", "RMS px/point", "frames", tag="th")}{"".join(cam_rows)}</table>
<h2>Camera pairs</h2><table>{row("pair", "baseline mm", "T mm", "rotation sigma deg", "shared frames", tag="th")}
{"".join(pair_rows)}</table>
{"".join(f'<h3>{html.escape(f)}</h3><p>{c}</p><img src="{f}">' for f, c in figs)}
</body></html>
"""
    write_text(folder / "index.html", body)
    return folder / "index.html"
