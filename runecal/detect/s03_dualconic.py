"""Detector stage ``dualconic``: sub-pixel ellipses from image gradients (Ouellet & Hebert).

For every candidate, the pixels of a band around its ellipse give tangent lines (position +
gradient direction) to which a dual conic is fitted ([2], the paper's [25]); a pixel is used only
if its gradient points along the candidate's own outward normal (within
``max_gradient_angle_deg``). The dual conic carries a pixel-phase bias of ~0.01 px, which stage
``edgemodel`` removes.

Vectorised over candidates and pixels (one flat array of samples). Compiled kernels: when built
(``setup.py``; ``RUNECAL_NATIVE=0`` disables them), one call of ``runecal/_native/_bandfit.c``
(``runecal._native.bandfit``) does a whole pass (band pixels, Scharr gradients, gradient test,
contrast, dual-conic fit, residual) for all candidates; the numpy code here is the reference (the same
samples, results equal up to floating-point rounding).

Pixel coordinates follow docs/conventions.md; images are indexed ``img[v, u]``. Symbols: ``N``
candidates, ``S`` band samples.

References
----------
.. [2] J.-N. Ouellet, P. Hebert, "Precise ellipse estimation without contour point extraction",
   Machine Vision and Applications 21(1), 2009.
"""

from __future__ import annotations

import numpy as np

from .._native import bandfit
from .conics import ellipse_from_conic, ellipse_perimeter, fit_dual_conics, normalize_conic
from .dots import EllipseParams, Ellipses

__all__ = ["band_samples", "band_values", "dual_conic_pass", "ellipse_of", "refine_dual_conic"]


def refine_dual_conic(gray: np.ndarray, ellipses: Ellipses, params: EllipseParams):
    """Stage ``dualconic``: ``params.refine_iterations`` dual-conic passes over the candidates.

    The band is re-centred on the previous pass's fit before each pass.

    Parameters
    ----------
    gray : (H, W) uint8 or float32, grey levels
        From :func:`runecal.detect.s01_image.gray_native`.
    ellipses : Ellipses
        The start (stage ``candidates``, or approximate ellipses: centre and axes within ~1 px).
    params : EllipseParams

    Returns
    -------
    conic : (N, 3, 3) float
        The fitted conics (the start where a candidate failed).
    residual : (N,) float, pixels
        As :attr:`Ellipses.residual` (NaN where never fitted).
    contrast : (N,) float, grey levels
    n_edge : (N,) int
        Band pixels accepted by the gradient test.
    alive : (N,) bool
        Candidates whose every pass gave a finite ellipse.
    """
    n = len(ellipses)
    C = ellipses.conic.copy()
    center, axes = ellipses.center.copy(), ellipses.axes.copy()
    residual = np.full(n, np.nan)
    contrast = np.full(n, np.nan)
    n_edge = np.zeros(n, int)
    alive = np.all(np.isfinite(C), axis=(1, 2))
    cos_max = np.cos(np.radians(params.max_gradient_angle_deg))
    for _ in range(int(params.refine_iterations)):
        idx = np.flatnonzero(alive)
        if len(idx) == 0:
            break
        # the compiled pass (runecal/_native/_bandfit.c) of the numpy code below, if available
        nat = bandfit.refine_pass(gray, C[idx], center[idx], axes[idx],
                                  ellipses.polarity[idx], params.band_px, cos_max)
        if nat is not None:
            if nat[0] == 0:
                alive[:] = False
                break
            _, Cn, res, con, ne, cn, ax = nat
        else:
            smp = _band_samples_numpy(gray, C[idx], params.band_px)
            if smp is None:
                alive[:] = False
                break
            grp, xy, grad, _, normal = smp
            Cn, res, con, ne = dual_conic_pass(grp, xy, grad, normal, len(idx), center[idx],
                                               axes[idx], ellipses.polarity[idx], params,
                                               ellipse_perimeter(axes[idx]))
            cn, ax, _ = ellipse_from_conic(Cn)
        good = np.all(np.isfinite(cn), 1) & np.all(np.isfinite(ax), 1)
        C[idx[good]] = Cn[good]
        center[idx[good]], axes[idx[good]] = cn[good], ax[good]
        residual[idx], contrast[idx], n_edge[idx] = res, con, ne
        alive[idx[~good]] = False
    return C, residual, contrast, n_edge, alive


def _scharr_at(gray: np.ndarray, i: np.ndarray) -> np.ndarray:
    """Scharr gradient (S, 2) float, grey levels per pixel (``d/du, d/dv``, the 3x3 kernel
    normalised by 1/32), at the flat pixel indices ``i`` (S,) of ``gray`` (one pixel of
    margin assumed): eight gathers of the neighbours, no image-wide filter."""
    w = gray.shape[1]
    g = gray.ravel()
    dt = np.int32 if gray.dtype == np.uint8 else np.float64

    def at(o):
        return g[i + o].astype(dt)

    p00, p01, p02 = at(-w - 1), at(-w), at(-w + 1)
    p10, p12 = at(-1), at(1)
    p20, p21, p22 = at(w - 1), at(w), at(w + 1)
    a = p22 - p00
    b = p02 - p20
    out = np.empty((len(i), 2))
    out[:, 0] = 3 * (a + b) + 10 * (p12 - p10)
    out[:, 1] = 3 * (a - b) + 10 * (p21 - p01)
    out *= 1.0 / 32.0
    return out


def band_samples(gray: np.ndarray, conic: np.ndarray, band: float, return_index: bool = False,
                  gradient: bool = True):
    """Pixels within ``band`` of each conic, with Scharr gradients (flat, grouped by conic).

    Returns ``group (S,), xy (S, 2) float px, grad (S, 2) grey/px, dist (S,) px`` (Sampson
    distance to the conic, negative inside), ``normal (S, 2)`` (unit normal of the conic at
    the pixel) and, with ``return_index``, the flat pixel index ``(S,) int``; or None when no
    conic is usable. Samples are in conic order, then row-major within the conic's box.
    ``grad`` is None when ``gradient`` is False.

    Runs the compiled enumerator (``runecal/_native/_bandfit.c``) when it is available, else
    :func:`_band_samples_numpy`, the reference (same samples; values equal up to rounding).
    """
    out = bandfit.band_samples(gray, conic, band, gradient=gradient)
    if out is None:
        return _band_samples_numpy(gray, conic, band, return_index, gradient)
    smp = out[0]
    if smp is None:
        return None
    res = (smp["group"], smp["xy"], smp["grad"] if gradient else None, smp["dist"],
           smp["normal"])
    return res + (smp["index"],) if return_index else res


def _band_samples_numpy(gray: np.ndarray, conic: np.ndarray, band: float,
                        return_index: bool = False, gradient: bool = True):
    """numpy implementation of :func:`band_samples` (the reference of the compiled kernel)."""
    h, w = gray.shape
    center, axes, angle = ellipse_from_conic(conic)
    n = len(conic)
    a, b = axes[:, 0], axes[:, 1]
    ex = np.sqrt((a * np.cos(angle)) ** 2 + (b * np.sin(angle)) ** 2) + band + 1
    ey = np.sqrt((a * np.sin(angle)) ** 2 + (b * np.cos(angle)) ** 2) + band + 1
    ok = np.isfinite(ex + ey + center.sum(1))
    u0 = np.where(ok, np.floor(center[:, 0] - ex), 1).astype(int)
    u1 = np.where(ok, np.ceil(center[:, 0] + ex), 1).astype(int)
    v0 = np.where(ok, np.floor(center[:, 1] - ey), 1).astype(int)
    v1 = np.where(ok, np.ceil(center[:, 1] + ey), 1).astype(int)
    # clip to the interior (the 3x3 gradient needs one pixel of margin)
    u0, v0 = np.maximum(u0, 1), np.maximum(v0, 1)
    u1, v1 = np.minimum(u1, w - 2), np.minimum(v1, h - 2)
    bw = np.where(ok, np.maximum(u1 - u0 + 1, 0), 0)
    bh = np.where(ok, np.maximum(v1 - v0 + 1, 0), 0)
    cnt = bw * bh
    total = int(cnt.sum())
    if total == 0:
        return None
    # Sampson distance to the current conic in centred form: Q(q) = (q-q0)^T M (q-q0) + k,
    # grad Q = 2 M (q - q0), negative inside
    Cn = normalize_conic(conic)
    cc = np.where(ok[:, None], center, 0.0)
    k = Cn[:, 2, 2] + Cn[:, 0, 2] * cc[:, 0] + Cn[:, 1, 2] * cc[:, 1]
    m00, m01, m11 = Cn[:, 0, 0].copy(), Cn[:, 0, 1].copy(), Cn[:, 1, 1].copy()
    bwm, bhm = int(bw.max()), int(bh.max())
    if n * bwm * bhm <= 2 * total + 4096:
        # boxes of similar size: one padded (n, bh, bw) grid, broadcast per conic
        col = np.arange(bwm)
        row = np.arange(bhm)
        x = (u0 - cc[:, 0])[:, None, None] + col[None, None, :]
        y = (v0 - cc[:, 1])[:, None, None] + row[None, :, None]
        c00, c01, c11 = m00[:, None, None], m01[:, None, None], m11[:, None, None]
        mx = c00 * x + c01 * y
        my = c01 * x + c11 * y
        gn = np.sqrt(mx * mx + my * my)
        dist = (x * mx + y * my + k[:, None, None]) / np.maximum(2 * gn, 1e-300)
        keep = np.abs(dist) <= band
        keep &= col[None, None, :] < bw[:, None, None]
        keep &= row[None, :, None] < bh[:, None, None]
        grp, ri, ci = np.nonzero(keep)
        dist, gn = dist[keep], np.maximum(gn[keep], 1e-300)
        normal = np.stack([mx[keep] / gn, my[keep] / gn], -1)
        xy = np.empty((len(grp), 2))
        xy[:, 0] = u0[grp] + ci
        xy[:, 1] = v0[grp] + ri
    else:
        # very different box sizes: flat enumeration of every box pixel
        grp = np.repeat(np.arange(n), cnt)
        start = np.cumsum(cnt) - cnt
        loc = (np.arange(total) - start[grp]).astype(float)
        bwg = bw[grp].astype(float)
        dv_i = np.floor((loc + 0.5) / bwg)  # exact: loc < 2^52, row index = loc // bw
        du_i = loc - dv_i * bwg
        x = (u0 - cc[:, 0])[grp] + du_i  # u - u_c
        y = (v0 - cc[:, 1])[grp] + dv_i  # v - v_c
        c01 = m01[grp]
        mx = m00[grp] * x + c01 * y
        my = c01 * x + m11[grp] * y
        gn = np.sqrt(mx * mx + my * my)
        dist = (x * mx + y * my + k[grp]) / np.maximum(2 * gn, 1e-300)
        sel = np.flatnonzero(np.abs(dist) <= band)
        grp, dist, gn = grp[sel], dist[sel], np.maximum(gn[sel], 1e-300)
        normal = np.stack([mx[sel] / gn, my[sel] / gn], -1)
        xy = np.empty((len(sel), 2))
        xy[:, 0] = x[sel] + cc[:, 0].copy()[grp]
        xy[:, 1] = y[sel] + cc[:, 1].copy()[grp]
    i = (xy[:, 1] * w + xy[:, 0] + 0.5).astype(np.intp)
    grad = _scharr_at(gray, i) if gradient else None
    if return_index:
        return grp, xy, grad, dist, normal, i
    return grp, xy, grad, dist, normal


def dual_conic_pass(group, xy, grad, normal, n, center, axes, polarity, params, perimeter):
    """One dual-conic pass over prepared samples (any pixel frame). Returns
    ``conic (n,3,3), residual (n,), contrast (n,), n_edge (n,)``.

    This (after :func:`_band_samples_numpy`) is the reference of the compiled pass
    ``runecal_bandfit_refine`` (``runecal/_native/_bandfit.c``) that :func:`refine_dual_conic`
    runs when it is available. The calibration loop's ``conic`` step runs it on band pixels
    moved to undistorted pixels (:mod:`runecal.loop.conic`)."""
    pol = polarity.astype(float)[group]
    gu, gv = grad[:, 0], grad[:, 1]
    gmag = np.sqrt(gu * gu + gv * gv)
    # projection of the gradient on the own outward normal, signed by polarity:
    # positive for the candidate's own edge
    gproj = (gu * normal[:, 0] + gv * normal[:, 1]) * pol
    contrast = np.bincount(group, gproj, n) / np.maximum(perimeter, 1e-9)
    cos_max = np.cos(np.radians(params.max_gradient_angle_deg))
    use = np.flatnonzero((gproj > cos_max * gmag) & (gmag > 0))
    g2 = group[use]
    gm = gmag[use]
    nrm = np.empty((len(use), 2))
    nrm[:, 0] = gu[use] / gm
    nrm[:, 1] = gv[use] / gm
    xyu = xy[use]
    wgt = gm * gm  # residual variance ~ 1/|grad|^2 -> weight |grad|^2
    C, dist = fit_dual_conics(g2, xyu, nrm, wgt, n, center, np.maximum(axes[:, 0], 1.0))
    n_edge = np.bincount(g2, minlength=n)
    # residual: departure of the edge from the conic, per angular sector (see Ellipses)
    ctr, _, _ = ellipse_from_conic(C)
    ctr = np.where(np.isfinite(ctr), ctr, center)
    ru = xyu[:, 0] - ctr[:, 0].copy()[g2]
    rv = xyu[:, 1] - ctr[:, 1].copy()[g2]
    sector = ((np.arctan2(rv, ru) + np.pi) * (16 / (2 * np.pi))).astype(int) % 16
    key = g2 * 16 + sector
    dd = np.where(np.isfinite(dist), dist, 0.0)
    sw = np.bincount(key, wgt, n * 16)
    sd = np.bincount(key, wgt * dd, n * 16)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_d = np.where(sw > 0, sd / sw, np.nan).reshape(n, 16)
    fin = np.isfinite(mean_d)
    nb = fin.sum(1)
    residual = np.sqrt(np.where(fin, mean_d, 0.0) ** 2 @ np.ones(16) / np.maximum(nb, 1))
    residual = np.where(nb >= 8, residual, np.nan)
    return C, residual, contrast, n_edge


def ellipse_of(conic, normalize: bool = True):
    """``normalize_conic(conic)`` and ``ellipse_from_conic`` of it (centre, axes, angle), as
    :meth:`Ellipses.from_conics` derives them (without ``normalize``: None and
    ``ellipse_from_conic(conic)``), by the compiled kernel when available (the same
    operations: equal but for the last bit of some angles), else by numpy."""
    out = bandfit.ellipses(conic, normalize)
    if out is None:
        Cn = normalize_conic(conic) if normalize else None
        out = (Cn,) + ellipse_from_conic(Cn if normalize else conic)
    return out


def band_values(gray: np.ndarray, conic: np.ndarray, band: float):
    """The samples of stage ``edgemodel``: band pixels of each conic with their grey values.

    Parameters
    ----------
    gray : (H, W) uint8 or float32, grey levels
    conic : (n, 3, 3) float
    band : float, pixels
        Half-width of the band around each conic.

    Returns
    -------
    samples : tuple
        ``group (S,), xy (S, 2) float px, pixel (S,) int`` (flat pixel index), ``value (S,)``
        float grey levels, in the order of :func:`band_samples`.
    ellipses : tuple
        ``center (n, 2), axes (n, 2), angle (n,)`` of the conics.

    None when no conic has a band pixel. The compiled enumerator (``_bandfit.c``) when it is
    available, else :func:`_band_samples_numpy` (the same samples).
    """
    nat = bandfit.band_samples(gray, conic, band, value=True, gradient=False, ellipse=True,
                               geometry=False)
    if nat is not None:
        smp, ell = nat
        if smp is None:
            return None
        return (smp["group"], smp["xy"], smp["index"], smp["value"]), ell
    smp = _band_samples_numpy(gray, conic, band, return_index=True, gradient=False)
    if smp is None:
        return None
    grp, xy, _, _, _, pix = smp
    return (grp, xy, pix, gray.ravel()[pix].astype(float)), ellipse_from_conic(conic)
