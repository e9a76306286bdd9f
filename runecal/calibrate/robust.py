"""Outlier rejection: k-sigma on dot residuals, then whole bad views (stage 4).

mrcal does no outlier rejection on point observations, so this is done here, around the
solver: solve, classify every observation against the current fit, re-solve on the inliers,
until the classification stops changing. Every rejection carries its reason.

Noise level: ``sigma_hat = 1.4826 * MAD`` of the weighted inlier residual coordinates (robust
to the outliers being rejected), floored at ``min_sigma_px`` so that noise-free data do not
reject points for round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RejectedPoint", "RejectedView", "robust_sigma", "classify_observations"]


@dataclass(frozen=True)
class RejectedPoint:
    """One observation left out of the final solve.

    Attributes
    ----------
    view : int
        View index (into the input observations).
    name : str
        Image name.
    point : int
        Target point index.
    residual_px : float
        |q_hat - q| (pixels) against the fit that rejected it.
    reason : str
    """

    view: int
    name: str
    point: int
    residual_px: float
    reason: str


@dataclass(frozen=True)
class RejectedView:
    """One whole view left out, with why."""

    view: int
    name: str
    reason: str


def robust_sigma(r: np.ndarray, min_sigma_px: float = 0.0) -> float:
    """Per-coordinate noise from residual coordinates ``r`` (any shape): 1.4826 * MAD, floored."""
    r = np.asarray(r, float).ravel()
    r = r[np.isfinite(r)]
    if len(r) == 0:
        return float(min_sigma_px)
    mad = np.median(np.abs(r - np.median(r)))
    return float(max(1.4826 * mad, min_sigma_px))


def _kept(residuals: np.ndarray, weight: np.ndarray, limit: float, min_outlier_px: float) -> np.ndarray:
    """Dots whose weighted 2-D residual is within ``limit``, or whose residual in pixels is
    below ``min_outlier_px`` (a floor in pixels: a weight never makes a small residual an outlier)."""
    e = np.linalg.norm(residuals, axis=1)
    with np.errstate(invalid="ignore"):
        return np.isfinite(e) & ((e * weight <= limit) | (e <= min_outlier_px))


def classify_observations(residuals: list[np.ndarray], weight: list[np.ndarray], view_active: np.ndarray,
                          inlier_prev: list[np.ndarray], k_sigma: float, view_k_sigma: float,
                          max_view_outlier_fraction: float, min_points_per_view: int,
                          min_sigma_px: float, min_outlier_px: float = 0.0) -> tuple[list[np.ndarray], np.ndarray, float, list[str]]:
    """Classify observations against the current fit.

    Parameters
    ----------
    residuals : list of V (N_i, 2) float, pixels
        ``q_hat - q`` of every observation of the active views (ignored for inactive ones).
    weight : list of V (N_i,) float
    view_active : (V,) bool
        Views currently in the solve.
    inlier_prev : list of V (N_i,) bool
        Current inliers (the noise level is estimated on them).
    k_sigma : float
        A dot is an outlier when ``w |r| > k_sigma * sigma_hat`` (|r| the 2-D residual;
        for Gaussian noise P(false rejection) = exp(-k^2/2), 3.4e-4 at k = 4).
    view_k_sigma : float
        A view is rejected when the per-coordinate RMS of its inliers exceeds
        ``max(view_k_sigma * median view RMS, min_outlier_px)``.
    max_view_outlier_fraction : float
        A view is rejected when more than this fraction of its dots are outliers.
    min_points_per_view : int
        A view is rejected when fewer inliers remain.
    min_sigma_px : float
    min_outlier_px : float, pixels
        Residuals below this are never outliers.

    Returns
    -------
    inlier : list of V (N_i,) bool
    view_ok : (V,) bool
    sigma_hat : float, pixels per coordinate
    view_reason : list of V str
        Empty for kept views.
    """
    V = len(residuals)
    pooled = [(residuals[v] * weight[v][:, None])[inlier_prev[v]] for v in range(V) if view_active[v]]
    sigma = robust_sigma(np.concatenate(pooled) if pooled else np.zeros(0), min_sigma_px)
    inlier, view_ok, reasons = [], np.zeros(V, bool), [""] * V
    # a view's RMS is compared with the median view RMS (not with sigma_hat): real centre noise
    # differs between views (dot size, blur, tilt), and comparing with a MAD of pooled
    # residuals would cascade, each rejection lowering the bar for the next
    view_rms = []
    for v in range(V):
        if view_active[v] and len(residuals[v]):
            m = _kept(residuals[v], weight[v], k_sigma * sigma, min_outlier_px)
            if m.any():
                view_rms.append(float(np.sqrt(np.mean((residuals[v][m] * weight[v][m, None]) ** 2))))
    typical = float(np.median(view_rms)) if view_rms else sigma
    view_limit = max(view_k_sigma * typical, min_outlier_px)
    for v in range(V):
        n = len(residuals[v])
        if not view_active[v]:
            inlier.append(np.zeros(n, bool))
            continue
        m = _kept(residuals[v], weight[v], k_sigma * sigma, min_outlier_px)
        inlier.append(m)
        frac_out = 1.0 - m.mean() if n else 1.0
        rms = float(np.sqrt(np.mean((residuals[v][m] * weight[v][m, None]) ** 2))) if m.any() else np.inf
        if m.sum() < min_points_per_view:
            reasons[v] = f"only {int(m.sum())} inlier dots (< {min_points_per_view})"
        elif frac_out > max_view_outlier_fraction:
            reasons[v] = f"{100 * frac_out:.0f}% of its dots are outliers (> {100 * max_view_outlier_fraction:.0f}%)"
        elif rms > view_limit:
            reasons[v] = (f"view RMS {rms:.3f} px per coordinate is {rms / typical:.1f}x the median view RMS "
                          f"{typical:.3f} px (limit max({view_k_sigma:g}x, {min_outlier_px:g} px))")
        else:
            view_ok[v] = True
    return inlier, view_ok, sigma, reasons
