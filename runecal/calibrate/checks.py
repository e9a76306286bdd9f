"""Session-quality checks: weak sessions are warned about, never silently accepted.

- too few views;
- all views nearly fronto-parallel (the focal length is then ill-determined: a change of
  focal is absorbed by the board distance);
- corners of the image never covered by a dot (the distortion there is extrapolated);
- for the splined model, knot cells without data (the spline is then held only by the
  regulariser).
"""

from __future__ import annotations

import numpy as np

from ..camera import R_from_r

__all__ = ["view_tilts_deg", "coverage_counts", "session_warnings"]


def view_tilts_deg(rt_cam_board: np.ndarray) -> np.ndarray:
    """(V,) angle between the optical axis and the board normal, degrees (NaN for NaN poses)."""
    out = []
    for rt in np.asarray(rt_cam_board, float).reshape(-1, 6):
        if not np.all(np.isfinite(rt)):
            out.append(np.nan)
            continue
        R = R_from_r(rt[:3])
        out.append(np.degrees(np.arccos(min(1.0, abs(R[2, 2])))))
    return np.array(out)


def coverage_counts(q: np.ndarray, image_size: tuple[int, int], cells: tuple[int, int]) -> np.ndarray:
    """(cells_y, cells_x) int: observations per cell of a regular grid over the image."""
    w, h = image_size
    q = np.asarray(q, float).reshape(-1, 2)
    ix = np.clip(((q[:, 0] + 0.5) / w * cells[0]).astype(int), 0, cells[0] - 1)
    iy = np.clip(((q[:, 1] + 0.5) / h * cells[1]).astype(int), 0, cells[1] - 1)
    counts = np.zeros((cells[1], cells[0]), int)
    np.add.at(counts, (iy, ix), 1)
    return counts


def session_warnings(q_inliers: np.ndarray, rt_cam_board: np.ndarray, image_size: tuple[int, int],
                     model: str, params, sigma: dict | None = None) -> list[str]:
    """Warnings about a weak session.

    Parameters
    ----------
    q_inliers : (N, 2) float, pixels
        Every observation used in the final solve.
    rt_cam_board : (V, 6) float
        Poses of the views in the final solve.
    image_size : (int, int)
    model : str
        Lens model name.
    params : CalibrationParams
        Thresholds (``min_views``, ``fronto_parallel_deg``, ``corner_fraction``,
        ``spline_coverage``, ``spline_grid``).
    sigma : dict, optional
        Per-parameter standard deviations (used to flag a poorly determined focal length).
    """
    out = []
    rt = np.asarray(rt_cam_board, float).reshape(-1, 6)
    if len(rt) < params.min_views:
        out.append(f"only {len(rt)} usable views (< {params.min_views}): the calibration is weakly "
                   f"constrained; take more views at varied tilts")
    tilts = view_tilts_deg(rt)
    if len(tilts) and np.nanmax(tilts) < params.fronto_parallel_deg:
        out.append(f"all views are nearly fronto-parallel (max tilt {np.nanmax(tilts):.1f} deg < "
                   f"{params.fronto_parallel_deg:g} deg): the focal length is ill-determined; tilt the "
                   f"target by 30-50 deg in some views")
    if sigma is not None and sigma.get("fx") is not None and sigma.get("fx_value"):
        rel = sigma["fx"] / sigma["fx_value"]
        if np.isfinite(rel) and rel > params.max_focal_rel_sigma:
            out.append(f"focal length poorly determined: sigma(fx)/fx = {100 * rel:.2f}% "
                       f"(> {100 * params.max_focal_rel_sigma:.2f}%)")
    w, h = image_size
    cw, ch = params.corner_fraction * w, params.corner_fraction * h
    q = np.asarray(q_inliers, float).reshape(-1, 2)
    corners = {"top-left": (q[:, 0] < cw) & (q[:, 1] < ch),
               "top-right": (q[:, 0] > w - cw) & (q[:, 1] < ch),
               "bottom-left": (q[:, 0] < cw) & (q[:, 1] > h - ch),
               "bottom-right": (q[:, 0] > w - cw) & (q[:, 1] > h - ch)}
    empty = [k for k, m in corners.items() if not m.any()]
    if empty:
        out.append(f"image corner(s) never covered ({', '.join(empty)}; corner = {100 * params.corner_fraction:.0f}% "
                   f"of width and height): distortion there is extrapolated; move the target into the corners")
    if model == "splined":
        c = coverage_counts(q, image_size, params.spline_grid)
        frac = float((c > 0).mean())
        if frac < params.spline_coverage:
            out.append(f"splined model: only {100 * frac:.0f}% of the {params.spline_grid[0]}x{params.spline_grid[1]} "
                       f"knot cells hold data (< {100 * params.spline_coverage:.0f}%): the spline is held by the "
                       f"regulariser there; cover the whole image or use opencv8")
    return out
