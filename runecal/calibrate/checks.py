"""Session-quality checks: weak sessions are warned about, never silently accepted.

- too few views;
- all views nearly fronto-parallel (the focal length is then ill-determined: a change of
  focal is absorbed by the board distance);
- corners of the image never covered by a dot (the distortion there is extrapolated);
- for the splined model, knot cells without data (the spline is then held only by the
  regulariser).

Degenerate sessions are refused, not warned about (:func:`session_degeneracy` before the
solve, :func:`solution_degeneracy` after it, :func:`rig_degeneracy` for a stereo pair set): each
returns the reason, or None, and the workflow raises
:class:`runecal.errors.DegenerateSessionError` with it.

- views that are one view (every dot within :data:`SAME_VIEW_PX` of its position in another
  view: a static board photographed again, or the same file twice);
- Zhang's constraint system (two equations per view's homography on the image of the
  absolute conic ``B = K^-T K^-1``, plus zero skew) of numerical rank below 3 (singular
  values below :data:`RANK_TOL` of the largest) [Zhang 2000, eqs. 8-9]: rank 5 fixes ``B``
  up to scale, i.e. ``fx, fy, cx, cy``; with the principal point held at the image centre
  (the initialisation's fallback) rank 3 still fixes ``fx, fy``; below that nothing does;
- a solution whose 1-sigma focal length exceeds :data:`MAX_REL_SIGMA_FOCAL` of itself, or any
  non-finite intrinsic sigma (the normal equations are singular);
- a stereo rig whose two cameras saw the same images (every dot of every pair within
  :data:`SAME_VIEW_PX` in the left and right images): the baseline is then 0.

References
----------
Z. Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11), 2000.
"""

from __future__ import annotations

import numpy as np

from ..camera import R_from_r

__all__ = ["view_tilts_deg", "coverage_counts", "session_warnings", "SAME_VIEW_PX", "RANK_TOL",
           "MAX_REL_SIGMA_FOCAL", "distinct_views", "zhang_constraint_rank", "session_degeneracy",
           "solution_degeneracy", "rig_degeneracy", "RUNE43_MAX_ERRORS", "GEOMETRY_TOL_SPACING",
           "tag_needs_geometry", "tags_to_drop"]

#: Two views whose common dots differ by less than this RMS, pixels, are one view: the
#: detector's centre noise is 0.01-0.1 px, a moved board or camera shifts dots by many pixels.
SAME_VIEW_PX = 0.5
#: Relative singular value below which Zhang's system counts as rank-deficient (exactly
#: repeated homographies give ~1e-16; a real session >= 1e-3).
RANK_TOL = 1e-6
#: Largest accepted sigma(fx)/fx and sigma(fy)/fy of a solution (a usable calibration has
#: 0.01-1 %; :attr:`CalibrationParams.max_focal_rel_sigma` warns from 1 %).
MAX_REL_SIGMA_FOCAL = 0.1
#: Fewest common dots for two views to be compared.
_MIN_COMMON = 4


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


def _common_rms(pa, qa, pb, qb) -> float:
    """RMS per point of the pixel difference over the points two views share (inf if < 4)."""
    common, ia, ib = np.intersect1d(np.asarray(pa), np.asarray(pb), return_indices=True)
    if len(common) < _MIN_COMMON:
        return float("inf")
    d = np.asarray(qa, float)[ia] - np.asarray(qb, float)[ib]
    ok = np.all(np.isfinite(d), axis=1)
    if ok.sum() < _MIN_COMMON:
        return float("inf")
    return float(np.sqrt(np.mean(np.sum(d[ok] ** 2, axis=1))))


def distinct_views(point_index, q, tol_px: float = SAME_VIEW_PX) -> list[int]:
    """Indices of one representative per group of views that are the same view.

    Parameters
    ----------
    point_index : sequence of V (N_v,) int
        Target point of each observation.
    q : sequence of V (N_v, 2) float, pixels
    tol_px : float, pixels
        Views closer than this (RMS per point over their common points) are one view.

    Returns
    -------
    list of int
        The first view of each group, in input order.
    """
    reps: list[int] = []
    sizes = [int(np.max(point_index[v])) + 1 for v in range(len(q)) if len(q[v])]
    if not sizes:
        return reps
    # each representative's points at their target index (NaN where it has none): one view is
    # compared with every representative at once (_common_rms over the shared points)
    dense = np.full((len(sizes), max(sizes), 2), np.nan)
    for v in range(len(q)):
        if len(q[v]) == 0:
            continue
        d = dense[len(reps)]
        d[np.asarray(point_index[v])] = np.asarray(q[v], float)
        if len(reps):
            diff = dense[:len(reps)] - d
            ok = np.all(np.isfinite(diff), axis=2)
            n = ok.sum(1)
            ss = np.where(ok, (diff ** 2).sum(2), 0.0).sum(1)
            with np.errstate(invalid="ignore", divide="ignore"):
                rms = np.where(n >= _MIN_COMMON, np.sqrt(ss / np.maximum(n, 1)), np.inf)
            if np.any(rms < tol_px):
                d[:] = np.nan  # not a representative: its row is reused
                continue
        reps.append(v)
    return reps


def zhang_constraint_rank(homographies, image_size: tuple[int, int]) -> tuple[int, float]:
    """Numerical rank of Zhang's linear system for ``B = K^-T K^-1`` (with zero skew).

    Parameters
    ----------
    homographies : sequence of (3, 3) float
        Board (x, y, 1), mm -> pixel (u, v, 1), one per view.
    image_size : (int, int)
        ``(width, height)``, pixels (used to condition: pixels are centred and scaled by the
        larger side before the system is built).

    Returns
    -------
    rank : int
        Of the 6 unknowns of ``b``; 5 determines ``fx, fy, cx, cy``.
    ratio : float
        Second-smallest over largest singular value (0 when fewer than 5 rows).
    """
    w, h = image_size
    s = float(max(w, h))
    Ninv = np.linalg.inv(np.array([[s, 0.0, (w - 1) / 2.0], [0.0, s, (h - 1) / 2.0], [0.0, 0.0, 1.0]]))

    def v(H, i, j):
        return np.array([H[0, i] * H[0, j], H[0, i] * H[1, j] + H[1, i] * H[0, j], H[1, i] * H[1, j],
                         H[2, i] * H[0, j] + H[0, i] * H[2, j], H[2, i] * H[1, j] + H[1, i] * H[2, j],
                         H[2, i] * H[2, j]])

    rows = [np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])]  # zero skew: B12 = 0
    for H in homographies:
        Hn = Ninv @ np.asarray(H, float)
        Hn = Hn / np.linalg.norm(Hn[:, :2])
        rows += [v(Hn, 0, 1), v(Hn, 0, 0) - v(Hn, 1, 1)]
    V = np.array([r / np.linalg.norm(r) if np.linalg.norm(r) > 0 else r for r in rows])
    sv = np.linalg.svd(V, compute_uv=False)
    if len(sv) < 6 or not np.all(np.isfinite(sv)) or sv[0] == 0:
        return int(np.sum(sv > RANK_TOL * (sv[0] if len(sv) else 1))), 0.0
    ratio = float(sv[-2] / sv[0])
    return int(np.sum(sv > RANK_TOL * sv[0])), ratio


def session_degeneracy(observations, points: np.ndarray, focal_given: bool = False) -> str | None:
    """Why these views cannot determine the intrinsics, or None.

    Parameters
    ----------
    observations : Observations
    points : (P, 3) float, mm, board frame
        Target points (planar, z = 0).
    focal_given : bool
        The focal length is fixed by the caller: one distinct view is then enough for Zhang's
        rank (only the principal point remains), so the rank test is skipped.
    """
    from .zhang import homography_dlt

    obs = observations
    used = [v for v in range(obs.n_views) if len(obs.q[v])]
    if not used:
        return "no view holds a target point"
    reps = distinct_views([obs.point_index[v] for v in used], [obs.q[v] for v in used])
    reps = [used[i] for i in reps]
    if len(used) > 1 and len(reps) == 1:
        return (f"the {len(used)} views are one view (every dot within {SAME_VIEW_PX:g} px of its position in the "
                f"first view): move the target or the camera between views")
    if focal_given:
        return None
    P = np.asarray(points, float)
    Hs = []
    for v in reps:
        pi = np.asarray(obs.point_index[v])
        if len(pi) < 4:
            continue
        H = homography_dlt(P[pi, :2], np.asarray(obs.q[v], float))
        if H is not None:
            Hs.append(H)
    if not Hs:
        return None
    rank, ratio = zhang_constraint_rank(Hs, obs.image_size)
    if rank < 3:
        return (f"the {len(reps)} distinct view(s) constrain only {max(rank - 1, 0)} of the pinhole parameters "
                f"(rank {rank} of Zhang's system; fx and fy need 3 even with the principal point at the image "
                f"centre): add views at other tilts")
    return None


def solution_degeneracy(sigma: dict, camera) -> str | None:
    """Why a solved calibration is not determined by its data, or None.

    Parameters
    ----------
    sigma : dict of str -> float
        1-sigma of each intrinsic (``fx``, ``fy``, ``cx``, ``cy``, ...), pixels (empty for the
        splined model: not checked).
    camera : Camera
        The solution.
    """
    if not sigma:
        return None
    for k in ("fx", "fy", "cx", "cy"):
        if k in sigma and not np.isfinite(sigma[k]):
            return f"sigma({k}) is not finite: the views do not determine the intrinsics (singular normal equations)"
    for k, f in (("fx", camera.fx), ("fy", camera.fy)):
        if k in sigma and sigma[k] > MAX_REL_SIGMA_FOCAL * abs(f):
            return (f"sigma({k}) = {sigma[k]:.3g} px is {100 * sigma[k] / abs(f):.0f} % of {k} = {f:.1f} px "
                    f"(> {100 * MAX_REL_SIGMA_FOCAL:.0f} %): the views do not determine the focal length; "
                    f"add views at 30-50 deg tilt")
    return None


def rig_degeneracy(left, right, names=None) -> str | None:
    """Why a set of stereo pairs cannot give a rig, or None.

    Parameters
    ----------
    left, right : Observations-like
        ``point_index`` and ``q`` per pair (same number of pairs, same order).
    names : sequence of str, optional
        Pair names for the message.
    """
    n = min(len(left.q), len(right.q))
    compared = same = 0
    for v in range(n):
        if len(left.q[v]) == 0 or len(right.q[v]) == 0:
            continue
        d = _common_rms(left.point_index[v], left.q[v], right.point_index[v], right.q[v])
        if not np.isfinite(d):
            continue
        compared += 1
        same += d < SAME_VIEW_PX
    if compared and same == compared:
        return (f"the left and right images are the same in all {compared} pair(s) (every dot within {SAME_VIEW_PX:g} px): "
                f"give each camera's own images (the baseline would be 0)")
    return None


# ------------------------------------------------------------------------------------------
# RUNE-43 acceptance for calibration
# ------------------------------------------------------------------------------------------

#: A RUNE-43 tag decoded with more corrected errors than this is used by calibration only when
#: the board geometry verifies it (:func:`tags_to_drop`). RUNE-43 (d = 13) corrects up to 6
#: errors, but a word with 7 or more errors is miscorrected to a wrong codeword at distance
#: >= 13 - t from it, i.e. with few "corrected" errors only when t is large; a uniformly
#: random word decodes with <= 3 errors with probability 4.9e-5 (<= 6: 2.7e-2;
#: reports/codes.md). RUNE-129 (d = 30) needs no bound: 0 wrong ids beyond capability.
RUNE43_MAX_ERRORS = 3
#: Geometry check: the tag's dots must lie within this fraction of its median image dot
#: spacing of where the trusted tags of the same view put them (a wrong id moves the tag to
#: another tag's place on the board, tens of spacings away).
GEOMETRY_TOL_SPACING = 0.3
#: Fewest trusted dots for the geometry check's homography.
_MIN_TRUSTED_DOTS = 8


def tag_needs_geometry(family: str, errors: int, guided: bool = False) -> bool:
    """Whether a decoded tag must be verified by the board geometry before calibration uses it.

    Board-guided tags (found at the place the layout predicts from a decoded neighbour) carry
    that evidence already; RUNE-129 tags never need it; RUNE-43 tags above
    :data:`RUNE43_MAX_ERRORS` do.
    """
    return (not guided) and family == "rune43" and int(errors) > RUNE43_MAX_ERRORS


def tags_to_drop(tags, points: np.ndarray, camera=None) -> list[tuple[int, str]]:
    """The tags of one view that calibration must not use, with the reason.

    Parameters
    ----------
    tags : sequence of (family, id, errors, guided, point_index (N,) int, xy (N, 2) float px)
        The view's decoded tags: target point of each dot and its image position.
    points : (P, 3) float, mm, board frame
        Target points.
    camera : Camera, optional
        The camera the detector used: image points are undistorted with it before the
        homography is fitted (without one, pixels are used as they are).

    Returns
    -------
    list of (position in ``tags``, reason)
    """
    from .zhang import homography_dlt

    doubtful = [k for k, t in enumerate(tags) if tag_needs_geometry(t[0], t[2], t[3])]
    if not doubtful:
        return []
    P = np.asarray(points, float)

    def image_plane(xy):
        xy = np.asarray(xy, float).reshape(-1, 2)
        return xy if camera is None else camera.unproject(xy)

    trusted = [k for k in range(len(tags)) if k not in doubtful]
    pi = np.concatenate([np.asarray(tags[k][4], int) for k in trusted]) if trusted else np.zeros(0, int)
    xy = np.concatenate([np.asarray(tags[k][5], float).reshape(-1, 2) for k in trusted]) if trusted else np.zeros((0, 2))
    ok = np.all(np.isfinite(xy), axis=1)
    H = homography_dlt(P[pi[ok], :2], image_plane(xy[ok])) if ok.sum() >= _MIN_TRUSTED_DOTS else None
    out = []
    for k in doubtful:
        fam, tid, err = tags[k][0], tags[k][1], int(tags[k][2])
        head = f"{fam} tag {tid} decoded with {err} errors (> {RUNE43_MAX_ERRORS})"
        if H is None:
            out.append((k, f"{head}: no other tag in the view to verify its place; not used"))
            continue
        q = image_plane(tags[k][5])
        pk = np.asarray(tags[k][4], int)
        fin = np.all(np.isfinite(q), axis=1)
        if fin.sum() < 4:
            out.append((k, f"{head}: too few dots to verify; not used"))
            continue
        ph = np.c_[P[pk[fin], :2], np.ones(int(fin.sum()))] @ H.T
        pred = ph[:, :2] / ph[:, 2:3]
        err_px = np.linalg.norm(pred - q[fin], axis=1)
        d = np.linalg.norm(q[fin][:, None] - q[fin][None], axis=2)
        d[d == 0] = np.inf
        spacing = float(np.median(d.min(axis=1)))
        if not np.isfinite(spacing) or np.median(err_px) > GEOMETRY_TOL_SPACING * spacing:
            out.append((k, f"{head}: its dots are {np.median(err_px) / spacing:.1f} dot spacings from where the "
                           f"other tags place them; not used"))
    return out
