"""Are the rejected points noise or a systematic misfit?

k-sigma rejection assumes the residuals are noise: a rejected point is an accident (a speck,
a mis-measured dot) and lands anywhere. When the model itself is wrong in one part of the
image or of the target, the rejections pile up there instead: in the outer ring of the image
(a lens model too simple for the image corners: the distortion curve bends away from the
polynomial exactly where the data are sparsest), or on the target's outermost rows and
columns (points biased at the board edge: a corner refinement window that reaches past the
board, a curled or badly printed edge). Rejection then hides a model error rather than
removing outliers, and the remaining RMS looks better than the calibration is.

The test: of the ``N`` observations of the views kept, ``n`` lie in a region (outer ring of
the image: the fifth of all observations farthest from the image centre, by normalised
radius; edge of the target: the outermost row/column of points, those within 10 % of the
points' extent of the bounding box's border). ``K`` points were rejected, ``k`` of them in the
region. Under the noise hypothesis every observation is equally likely to be rejected, so
``k`` follows the hypergeometric law ``H(N, n, K)``; a warning is given when
``P(X >= k) < alpha`` (default 1e-3) with at least ``min_rejected`` rejections in the region.

Rejections can also pile up in the outer ring without any model error: where the dots are
measured worse (smaller and more blurred at the border, lateral colour, demosaicing of
foreshortened dots), their residuals scatter more and more of them cross the k-sigma line.
The two causes differ in the residuals of the points kept there: a lens model too simple for
the corners leaves a *systematic* radial residual (the fitted distortion curve bends away from
the true one: a mean radial offset that changes with the radius), noise leaves none. With the
residuals given, the ring's kept points are split into ``RADIAL_BINS`` bins of image radius;
the mean radial residual of each over its standard error gives
``chi2 = sum (mean / se)^2`` with ``RADIAL_BINS`` degrees of freedom, and a bias below the
chance level ``alpha`` is what names the lens model; otherwise the warning says the dots are
measured worse there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RejectionCluster", "rejection_clusters", "rejection_cluster_warnings", "RADIAL_BINS"]

#: Bins of image radius of the outer ring's radial-bias test (see the module docstring).
RADIAL_BINS = 4
#: Default chance level of the clustering and radial-bias tests.
_ALPHA = 1e-3


@dataclass(frozen=True)
class RejectionCluster:
    """Rejected points concentrated in one region of the image or of the target.

    Attributes
    ----------
    region : str
        ``"image outer ring"`` or ``"target edge"``.
    n_region, n_total : int
        Observations in the region / in the views kept.
    k_region, k_total : int
        Rejected points in the region / in all.
    p_value : float
        ``P(X >= k_region)`` for ``X ~ Hypergeometric(n_total, n_region, k_total)``.
    radial_bias_p : float or None
        Outer ring, with residuals: chance under noise of the kept points' mean radial
        residuals (the module docstring's ``chi2`` test); small: a systematic radial misfit
        (the lens model), large: the points there are only measured worse. None when not tested.
    alpha : float
        The chance level both tests were judged at.
    """

    region: str
    n_region: int
    n_total: int
    k_region: int
    k_total: int
    p_value: float
    radial_bias_p: float | None = None
    alpha: float = _ALPHA

    def message(self) -> str:
        """The warning sentence, with the numbers and what to do."""
        share = 100.0 * self.n_region / max(self.n_total, 1)
        head = (f"rejected points cluster in the {self.region}: {self.k_region} of {self.k_total} rejections among "
                f"the {share:.0f} % of points there (chance under uniform noise {self.p_value:.1g})")
        if self.region == "image outer ring" and self.radial_bias_p is not None and self.radial_bias_p >= self.alpha:
            return (f"{head}, but the points kept there have no systematic radial residual (chance "
                    f"{self.radial_bias_p:.2g}): the dots are measured worse near the image border (smaller, more "
                    "blurred, lateral colour), not a lens-model misfit; closer or sharper views of the corners "
                    "help, a richer lens model does not")
        what = ("a lens model too simple for the image corners: try --model opencv8 (or splined)"
                if self.region == "image outer ring" else
                "points biased at the target's edge (corner window reaching past the board, a curled or "
                "badly printed edge)")
        bias = (f"; the points kept there have a systematic radial residual (chance {self.radial_bias_p:.1g})"
                if self.radial_bias_p is not None else "")
        return f"{head}{bias}; this is a systematic misfit, not noise: {what}"


def _radial_bias_p(q: np.ndarray, res: np.ndarray, r: np.ndarray, centre: np.ndarray) -> float | None:
    """Chance under noise of the mean radial residuals of points ``q`` (residuals ``res``,
    normalised image radii ``r``) in :data:`RADIAL_BINS` bins of radius; None with too few."""
    from scipy.stats import chi2

    d = q - centre
    n = np.linalg.norm(d, axis=1)
    fin = np.all(np.isfinite(res), axis=1) & (n > 0)
    if fin.sum() < 4 * RADIAL_BINS:
        return None
    radial = (res[fin] * d[fin]).sum(1) / n[fin]
    rf = r[fin]
    edges = np.quantile(rf, np.linspace(0.0, 1.0, RADIAL_BINS + 1))
    b = np.clip(np.searchsorted(edges, rf, side="right") - 1, 0, RADIAL_BINS - 1)
    stat = 0.0
    for k in range(RADIAL_BINS):
        x = radial[b == k]
        if len(x) < 3:
            return None
        se = x.std(ddof=1) / np.sqrt(len(x))
        if not se > 0:
            return None
        stat += (x.mean() / se) ** 2
    return float(chi2.sf(stat, RADIAL_BINS))


def _hypergeom_sf(k: int, N: int, n: int, K: int) -> float:
    from scipy.stats import hypergeom

    return float(hypergeom.sf(k - 1, N, n, K))


def rejection_clusters(q, inlier, point_index, points: np.ndarray, image_size: tuple[int, int],
                       views=None, alpha: float = _ALPHA, min_rejected: int = 5,
                       ring_fraction: float = 0.2, edge_fraction: float = 0.1,
                       residuals=None) -> list[RejectionCluster]:
    """Regions where the rejected points are too many for chance.

    Parameters
    ----------
    q : sequence of V (N_v, 2) float, pixels
        Observed positions of each view.
    inlier : sequence of V (N_v,) bool
        False for the rejected points.
    point_index : sequence of V (N_v,) int
        Index of each observation into ``points``.
    points : (P, 3) float, mm, board frame
        Target points.
    image_size : (int, int)
        ``(width, height)``, pixels.
    views : sequence of int, optional
        Views kept by the calibration (default: all); rejected views are not point rejections.
    alpha : float
        Chance level below which a concentration is reported.
    min_rejected : int
        Fewest rejections in a region for a report (a handful of outliers is not a pattern).
    ring_fraction : float in (0, 1)
        Share of the observations, farthest from the image centre, that make the outer ring.
    edge_fraction : float in (0, 0.5)
        Width of the target's edge band as a fraction of the points' extent along each axis.
    residuals : sequence of V (N_v, 2) float, pixels, optional
        Observed minus projected positions: with them an outer-ring cluster is tested for a
        systematic radial residual (``RejectionCluster.radial_bias_p``).

    Returns
    -------
    list of RejectionCluster
        Empty when the rejections look like noise (or there are too few to tell).

    Raises
    ------
    ValueError
        Inconsistent lengths, or fractions out of range.
    """
    if not 0 < ring_fraction < 1 or not 0 < edge_fraction < 0.5:
        raise ValueError(f"ring_fraction must be in (0, 1) and edge_fraction in (0, 0.5), got "
                         f"{ring_fraction}, {edge_fraction}")
    if not len(q) == len(inlier) == len(point_index):
        raise ValueError(f"q, inlier and point_index must have one entry per view, got {len(q)}, {len(inlier)}, "
                         f"{len(point_index)}")
    views = range(len(q)) if views is None else list(views)
    if not len(views):
        return []
    qq = np.concatenate([np.asarray(q[v], float).reshape(-1, 2) for v in views])
    ok = np.concatenate([np.asarray(inlier[v], bool).reshape(-1) for v in views])
    idx = np.concatenate([np.asarray(point_index[v], int).reshape(-1) for v in views])
    if not (len(qq) == len(ok) == len(idx)):
        raise ValueError("q, inlier and point_index of a view differ in length")
    N, K = len(ok), int((~ok).sum())
    if K < min_rejected or N == 0:
        return []
    out = []
    w, h = image_size
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    r = np.linalg.norm((qq - centre) / np.hypot(w / 2.0, h / 2.0), axis=1)
    ring = r >= np.quantile(r, 1.0 - ring_fraction)
    P = np.asarray(points, float)[:, :2]
    lo, hi = P.min(axis=0), P.max(axis=0)
    band = edge_fraction * np.maximum(hi - lo, 1e-12)
    on_edge_point = np.any((P - lo <= band + 1e-9) | (hi - P <= band + 1e-9), axis=1)
    edge = on_edge_point[idx]
    for name, region in (("image outer ring", ring), ("target edge", edge)):
        n, k = int(region.sum()), int((~ok & region).sum())
        if k < min_rejected or n == N:
            continue
        p = _hypergeom_sf(k, N, n, K)
        if p < alpha:
            bias_p = None
            if name == "image outer ring" and residuals is not None:
                rs = np.concatenate([np.asarray(residuals[v], float).reshape(-1, 2) for v in views])
                if len(rs) != N:
                    raise ValueError("residuals of a view differ in length from its points")
                keep = region & ok
                bias_p = _radial_bias_p(qq[keep], rs[keep], r[keep], centre)
            out.append(RejectionCluster(name, n, N, k, K, p, bias_p, alpha))
    return out


def rejection_cluster_warnings(result, points: np.ndarray, **kwargs) -> list[str]:
    """:func:`rejection_clusters` of a :class:`~runecal.calibrate.CalibrationResult`, as warnings."""
    obs = result.observations
    views = np.flatnonzero(np.isfinite(np.asarray(result.rt_cam_board)[:, 0]))
    return [c.message() for c in rejection_clusters(obs.q, result.inlier, obs.point_index, points,
                                                    obs.image_size, views=views, residuals=result.residuals,
                                                    **kwargs)]
