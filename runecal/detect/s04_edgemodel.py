"""Detector stage ``edgemodel``: the accurate dot centre from a blurred-edge intensity model.

The band's pixel values around each candidate (from stage ``dualconic``'s ellipse) are fitted
with a blurred filled ellipse (:func:`fit_edge_model`: Gauss-Newton on centre, shape, paper level
and gradient, step and edge sigma, Huber-weighted), in which the neighbouring candidates' blurred
edges are part of the model instead of leaking into the fit. This removes the dual conic's
~0.01 px pixel-phase bias and reaches the noise floor.

Vectorised over dots with an ``(N, m)`` padded sample layout; the only Python loop is over
Gauss-Newton iterations. Compiled kernel: when built, the fit runs in
``runecal/_native/_edgefit.c`` (``runecal._native.edgefit``), the band pixels in ``_bandfit.c``;
the numpy code here is the reference (results equal up to floating-point rounding).

Pixel coordinates follow docs/conventions.md. Symbols: ``N`` dots, ``S`` samples.
"""

from __future__ import annotations

import numpy as np

from .._native import edgefit
from .dots import EllipseParams
from .s03_dualconic import band_values, ellipse_of
from .conics import normalize_conic
from .neighbours import pairs_within

__all__ = ["N_UNKNOWNS", "ROBUST_FROM", "FREEZE_FROM", "fit_edge_model", "refine_edge_model"]


def refine_edge_model(gray: np.ndarray, conic: np.ndarray, alive: np.ndarray, residual: np.ndarray,
                      contrast: np.ndarray, n_edge: np.ndarray, polarity: np.ndarray,
                      params: EllipseParams) -> None:
    """Stage ``edgemodel``: fit the blurred-edge model to the ``alive`` dots, in place.

    Parameters
    ----------
    gray : (H, W) uint8 or float32, grey levels
    conic : (N, 3, 3) float
        Stage ``dualconic``'s conics; a dot's fitted conic replaces it.
    alive : (N,) bool
        The dots to fit; a dot whose fit gives no finite ellipse is set False.
    residual, contrast, n_edge : (N,) arrays
        Replaced by the fit's (see :func:`fit_edge_model`) for the fitted dots.
    polarity : (N,) int
    params : EllipseParams
        ``band_px``, ``model_iterations``, ``model_tol_px``.
    """
    idx = np.flatnonzero(alive)
    got = band_values(gray, conic[idx], params.band_px) if len(idx) else None
    if got is None:
        return
    (grp, xy, pix, val), (cn, ax, an) = got
    Cm, con, _, res, ne = fit_edge_model(grp, xy, val, len(idx), cn, ax, an, polarity[idx], pixel=pix,
                                         iterations=params.model_iterations, tol_px=params.model_tol_px)
    cm, am = ellipse_of(Cm, normalize=False)[1:3]
    good = np.all(np.isfinite(cm), 1) & np.all(np.isfinite(am), 1)
    conic[idx[good]] = Cm[good]
    residual[idx], contrast[idx], n_edge[idx] = res, con, ne
    alive[idx[~good]] = False


#: Unknowns of the edge model per dot: centre (2), centred quadratic form M (3), paper level,
#: step height, edge sigma, paper gradient (2).
N_UNKNOWNS = 10


#: First Gauss-Newton iteration with Huber weights (earlier ones would down-weight the edge
#: pixels of a still misplaced edge and slow convergence).
ROBUST_FROM = 1


#: First iteration after which a converged dot may stop (see fit_edge_model, tol_px).
FREEZE_FROM = 1


def _edge_distance(x, y, m00, m01, m11):
    """Signed distance (px, negative inside) of centred points to the ellipse
    ``q^T M q = 1``: ``(f - 1) / |grad f|`` with ``f = sqrt(q^T M q)``.

    Exact for circles; for ellipses its error is second order in the distance and point
    symmetric, so it does not move the centre.
    """
    mx = m00 * x + m01 * y
    my = m01 * x + m11 * y
    f = np.sqrt(np.maximum(x * mx + y * my, 0.0))
    g = np.sqrt(mx * mx + my * my)
    return np.where(g > 1e-12, (f - 1.0) * f / np.maximum(g, 1e-12),
                    -1.0 / np.sqrt(np.maximum(m00 + m11, 1e-12)))


def _nested(center, axes, polarity):
    """(N,) bool: a candidate whose centre lies inside another candidate's ellipse (or the
    other's inside it), e.g. the ring edges of a concentric marker. Such edges are fitted
    without the neighbour model (their filled-ellipse images would contradict each other)."""
    n = len(center)
    out = np.zeros(n, bool)
    if n < 2:
        return out
    i, j, _ = pairs_within(center, float(np.max(axes[:, 0])))
    if len(i):
        d = np.linalg.norm(center[i] - center[j], axis=1)
        nest = d < np.maximum(axes[i, 1], axes[j, 1])
        out[i[nest]] = True
        out[j[nest]] = True
    return out


def _dup_pairs(pixel, flat, keep):
    """Ordered pairs ``(receiver, source)`` of flat padded-sample indices that share a pixel.

    ``pixel`` (S,) is each sample's pixel identity, ``flat`` (S,) its index in the padded
    ``(n, m)`` layout, ``keep`` (S,) bool the samples that take part in the neighbour model.
    A pixel seen by k dots gives k (k - 1) pairs; k is 2-3 in the gaps between dots.
    """
    pixel = np.asarray(pixel)
    empty = np.zeros(0, np.intp)
    order = np.argsort(pixel, kind="stable")
    ps = pixel[order]
    if len(ps) < 2:
        return empty, empty
    same = ps[1:] == ps[:-1]
    dup = np.zeros(len(ps), bool)
    dup[1:] |= same
    dup[:-1] |= same
    sel = order[dup & keep[order]]  # kept duplicated samples, sorted by pixel
    if len(sel) < 2:
        return empty, empty
    p2 = pixel[sel]
    first = np.ones(len(sel), bool)
    first[1:] = p2[1:] != p2[:-1]
    rid = np.cumsum(first) - 1
    rs = np.flatnonzero(first)
    rl = np.diff(np.append(rs, len(sel)))
    loc = np.arange(len(sel)) - rs[rid]
    L = rl[rid]
    recv, src = [], []
    for o in range(1, int(rl.max())):
        i = np.flatnonzero(o < L)
        recv.append(i)
        src.append(rs[rid[i]] + (loc[i] + o) % L[i])
    if not recv:
        return empty, empty
    f = flat[sel]
    return f[np.concatenate(recv)], f[np.concatenate(src)]


def _edge_terms(x, y, m00, m01, m11):
    """``d, mx, my, 1/|M q|, f`` of :func:`_edge_distance` (shared with the Jacobian)."""
    mx = m00 * x + m01 * y
    my = m01 * x + m11 * y
    f = np.sqrt(np.maximum(x * mx + y * my, 0.0))
    g = np.sqrt(mx * mx + my * my)
    inv_g = 1.0 / np.maximum(g, 1e-12)
    d = np.where(g > 1e-12, (f - 1.0) * f * inv_g, -1.0 / np.sqrt(np.maximum(m00 + m11, 1e-12)))
    return d, mx, my, inv_g, f


def fit_edge_model(group, xy, value, n, center, axes, angle, polarity, pixel=None,
                   iterations: int = 3, sigma0: float = 0.8, tol_px: float = 1e-3):
    """Fit a blurred filled ellipse to the pixel values around each dot (Gauss-Newton).

    Model of pixel ``q`` near dot ``i`` (grey levels):
    ``I(q) = P_i + g_i . (q - c_ref) - A_i Phi(-d_i(q) / s_i) - O(q)``, with ``d_i`` the signed
    distance to the ellipse (centre ``c_i``, centred quadratic form ``M_i``), ``Phi`` the unit
    normal CDF (a step blurred by a Gaussian PSF and the pixel box, ``s_i`` the combined
    sigma), ``P_i`` the paper level, ``g_i`` its local gradient (illumination), ``A_i`` the
    step (negative for light dots) and ``O(q)`` the modelled ink of the *other* candidates
    that reach the pixel (their own current fits), so that a neighbour's blurred edge is
    explained rather than absorbed into this dot's edge. This is the maximum-likelihood
    estimate under white noise; it reaches the Cramer-Rao bound of the edge (see
    scripts/bench_ellipses.py) where the dual-conic fit [2] carries a pixel-phase bias of
    ~0.01 px. Huber weights (3 robust sigmas) limit unmodelled clutter.

    Implementation: the samples are laid out as an ``(n, m)`` array (``m`` the largest
    sample count, zero-weight padding), so every per-dot parameter broadcasts as an
    ``(n, 1)`` column and the normal equations of all dots are one batched product of the
    weighted ``(n, 11, m)`` Jacobian-and-residual block. The neighbour term only concerns
    pixels shared by several dots' bands; it is a sum over precomputed pairs of them. A dot
    stops iterating once a robust step has moved its centre by less than ``tol_px``; its
    residual and weights are those of its last evaluation (before that last sub-``tol_px``
    step); the dots still moving after ``iterations`` are evaluated once more at their final
    parameters.

    Parameters
    ----------
    group : (S,) int, sorted ascending
        Dot index of each sample.
    xy : (S, 2) float, pixels
        Sample positions (pixel centres; may be undistorted positions, see
        :func:`runecal.loop.conic.relocalize`).
    value : (S,) float, grey levels
    n : int
        Number of dots.
    center, axes, angle : (n, 2), (n, 2), (n,) float
        Initial ellipses (within ~0.3 px).
    polarity : (n,) int
        +1 dark dots, -1 light dots (sign of the initial step).
    pixel : (S,) int, optional
        Pixel identity of each sample (e.g. flat index); enables the neighbour model.
    iterations : int
        Largest number of Gauss-Newton iterations.
    sigma0 : float, pixels
        Initial edge sigma.
    tol_px : float, pixels, default 1e-3
        A dot whose centre step (from the second iteration on, once the Huber weights are
        in use) is below this is converged and frozen; the steps that follow such a step are
        ~5x smaller still (reports/ellipses.md). 0 runs every dot for ``iterations``.

    Returns
    -------
    conic : (n, 3, 3) float
        Normalised conics (NaN where the fit failed).
    contrast : (n,) float, grey levels
        ``A_i * polarity_i``.
    sigma : (n,) float, pixels
        Edge sigma ``s_i``.
    residual : (n,) float, pixels
        RMS over 16 angular sectors of the sector's mean edge offset implied by the
        intensity residuals (``sum J_d r / sum J_d^2``): how far the edge departs from the
        fitted ellipse. NaN with fewer than 8 populated sectors.
    n_used : (n,) int
        Samples with non-zero weight.
    """
    # the compiled kernel of the same algorithm (runecal/_native/_edgefit.c), when available
    out = edgefit.fit_edge_model(group, xy, value, n, center, axes, angle, polarity, pixel=pixel,
                                 iterations=iterations, sigma0=sigma0, tol_px=tol_px,
                                 robust_from=ROBUST_FROM, freeze_from=FREEZE_FROM)
    if out is not None:
        return out
    return _fit_edge_model_numpy(group, xy, value, n, center, axes, angle, polarity, pixel=pixel,
                                 iterations=iterations, sigma0=sigma0, tol_px=tol_px)


def _fit_edge_model_numpy(group, xy, value, n, center, axes, angle, polarity, pixel=None,
                          iterations: int = 3, sigma0: float = 0.8, tol_px: float = 1e-3):
    """numpy implementation of :func:`fit_edge_model` (the reference of the compiled kernel)."""
    from scipy.special import ndtr

    group = np.asarray(group, np.intp)
    S = len(group)
    n = int(n)
    pol = np.asarray(polarity, float)
    center = np.asarray(center, float).reshape(n, 2)
    axes = np.asarray(axes, float).reshape(n, 2)
    ang = np.asarray(angle, float).reshape(n)
    a, b = axes[:, 0], axes[:, 1]
    c, s_ = np.cos(ang), np.sin(ang)
    # M = Rot diag(1/a^2, 1/b^2) Rot^T
    th = np.empty((n, N_UNKNOWNS))
    th[:, 0:2] = center
    th[:, 2] = c * c / a ** 2 + s_ * s_ / b ** 2
    th[:, 3] = c * s_ * (1 / a ** 2 - 1 / b ** 2)
    th[:, 4] = s_ * s_ / a ** 2 + c * c / b ** 2
    th[:, 7] = sigma0
    th[:, 8:10] = 0.0
    counts = np.bincount(group, minlength=n)[:n]
    # padded (n, m) layout: sample k of dot i at [i, k]; du, dv relative to the start centre
    m = max(int(counts.max()) if n else 1, 1)
    starts = np.cumsum(counts) - counts
    flat = group * m + (np.arange(S) - starts[group])
    DU = np.zeros(n * m)
    DV = np.zeros(n * m)
    VAL = np.zeros(n * m)
    VALID = np.zeros(n * m)
    DU[flat] = xy[:, 0] - center[group, 0]
    DV[flat] = xy[:, 1] - center[group, 1]
    VAL[flat] = value
    VALID[flat] = 1.0
    DU, DV, VAL, VALID = (z.reshape(n, m) for z in (DU, DV, VAL, VALID))
    vb = VALID > 0
    # initial levels: paper outside, ink inside
    d0 = _edge_terms(DU, DV, th[:, 2:3], th[:, 3:4], th[:, 4:5])[0]
    out_m = (d0 > 1.2) & vb
    in_m = (d0 < -0.8) & vb
    cnt_o, cnt_i = out_m.sum(1), in_m.sum(1)
    P = (VAL * out_m).sum(1) / np.maximum(cnt_o, 1)
    Ink = (VAL * in_m).sum(1) / np.maximum(cnt_i, 1)
    vmin = np.where(vb, VAL * pol[:, None], np.inf).min(1)
    th[:, 5] = P
    th[:, 6] = P - np.where(cnt_i > 0, Ink, vmin * pol)
    ok = counts >= 3 * N_UNKNOWNS
    use_nb = pixel is not None and n > 1
    if use_nb:
        nested = _nested(center, axes, polarity)
        recv, src = _dup_pairs(pixel, flat, ~nested[group])
        use_nb = len(recv) > 0
        own_all = np.zeros((n, m))
    W = VALID.copy()  # weights of each dot's last evaluation
    R = np.zeros((n, m))  # residuals of each dot's last evaluation
    JD = np.zeros((n, m))  # d model / d edge offset, ditto
    eye = np.eye(N_UNKNOWNS)
    lam = 1e-3
    act = np.flatnonzero(ok)
    # one Jacobian block for all iterations (fresh large arrays cost page faults)
    K_all = np.empty((len(act), N_UNKNOWNS + 1, m))
    for it in range(int(iterations)):
        na = len(act)
        if na == 0:
            break
        # rows of the dots still iterating (views while all of them are)
        rows = slice(None) if na == n else act
        t = th[rows]
        du, dv, vl = DU[rows], DV[rows], VALID[rows]
        x = du - (t[:, 0:1] - center[rows, 0:1])
        y = dv - (t[:, 1:2] - center[rows, 1:2])
        m00, m01, m11 = t[:, 2:3], t[:, 3:4], t[:, 4:5]
        d, mx, my, inv_g, f = _edge_terms(x, y, m00, m01, m11)
        sg = np.maximum(t[:, 7:8], 0.05)
        A = t[:, 6:7]
        z = d * (-1.0 / sg)
        cov = ndtr(z)
        dIdd = np.exp(-0.5 * z * z)
        dIdd *= A / (sg * np.sqrt(2 * np.pi))  # dI/dd = A phi(z) / s
        r = VAL[rows] - (t[:, 5:6] + t[:, 8:9] * du + t[:, 9:10] * dv)
        r += A * cov
        if use_nb:
            own_all[rows] = A * cov
            r += np.bincount(recv, own_all.ravel()[src], n * m).reshape(n, m)[rows]
        # robust scale per dot (after the first pass; mean |r| of a normal = 0.8 sigma) and
        # Huber weights at 3 sigma
        if it >= ROBUST_FROM:
            ar = np.abs(r)
            k = 3.0 * np.maximum(1.25 * (ar * vl).sum(1) / np.maximum(counts[rows], 1), 0.5)[:, None]
            w = np.minimum(k / np.maximum(ar, 1e-12), 1.0)
            w *= vl
            W[rows] = w
            rw = np.sqrt(w)
        else:
            rw = vl
        R[rows] = r
        JD[rows] = dIdd
        # weighted Jacobian rows (times sqrt w) and residual, (na, 11, m). Of
        # d = (F - sqrt F) / G, F = q^T M q, G = |M q|, analytically:
        # dd = ((1 - 1 / (2 sqrt F)) dF - d dG) / G, dG = (mx dmx + my dmy) / G
        dw = dIdd * rw
        c1 = (1.0 - 0.5 / np.maximum(f, 1e-6)) * inv_g
        c1 *= dw
        c2 = d * inv_g
        c2 *= inv_g
        c2 *= dw
        c1x, c1y = c1 * x, c1 * y
        aa = c1x - c2 * mx
        bb = c1y - c2 * my
        K = K_all[:na]
        # centre: dF = -2 (M q), dmx = -(m00, m01), dmy = -(m01, m11)
        c1x += aa
        c1y += bb
        np.negative(m00 * c1x + m01 * c1y, out=K[:, 0])
        np.negative(m01 * c1x + m11 * c1y, out=K[:, 1])
        # form: dF = (x^2, 2xy, y^2), dmx = (x, y, 0), dmy = (0, x, y)
        np.multiply(x, aa, out=K[:, 2])
        np.multiply(y, aa, out=K[:, 3])
        K[:, 3] += x * bb
        np.multiply(y, bb, out=K[:, 4])
        K[:, 5] = rw  # paper level
        np.multiply(cov, -rw, out=K[:, 6])  # step
        np.multiply(dw, d * (-1.0 / sg), out=K[:, 7])  # edge sigma
        np.multiply(du, rw, out=K[:, 8])  # paper gradient
        np.multiply(dv, rw, out=K[:, 9])
        np.multiply(r, rw, out=K[:, 10])
        Gm = K @ np.swapaxes(K, 1, 2)
        H = Gm[:, :N_UNKNOWNS, :N_UNKNOWNS]
        g = Gm[:, :N_UNKNOWNS, N_UNKNOWNS]
        dg = np.einsum("nii->ni", H)
        H = H + (lam * dg)[:, :, None] * eye + 1e-9 * eye * np.maximum(dg.max(1), 1e-12)[:, None, None]
        okh = np.all(np.isfinite(H), axis=(1, 2)) & np.all(dg[:, :2] > 0, 1)
        H[~okh] = eye
        g[~okh] = 0.0
        step = np.linalg.solve(H, g[..., None])[..., 0]
        # keep steps sane: centre within 1 px, sigma positive, form positive definite
        sn = np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2)
        big = sn > 1.0
        step[big] *= (1.0 / sn[big])[:, None]
        th_new = t + step
        pd = (th_new[:, 2] > 0) & (th_new[:, 4] > 0) & \
            (th_new[:, 2] * th_new[:, 4] - th_new[:, 3] ** 2 > 0) & (th_new[:, 7] > 0.05)
        upd = okh & pd
        th[act[upd]] = th_new[upd]
        ok[act[~okh]] = False
        # a dot whose robust step was tiny has converged; one whose normal equations failed
        # is dropped (a rejected, non-definite step is retried: the weights and the
        # neighbours change)
        done = ~okh | (upd & (sn < tol_px) if it >= max(ROBUST_FROM, FREEZE_FROM) else False)
        act = act[~done]
    if len(act):
        # dots that were still moving when the iterations ran out: evaluate them again at
        # their final parameters (the others' last evaluation was at a sub-tol_px distance)
        rows = act
        t = th[rows]
        du, dv = DU[rows], DV[rows]
        x = du - (t[:, 0:1] - center[rows, 0:1])
        y = dv - (t[:, 1:2] - center[rows, 1:2])
        d = _edge_terms(x, y, t[:, 2:3], t[:, 3:4], t[:, 4:5])[0]
        sg = np.maximum(t[:, 7:8], 0.05)
        z = d * (-1.0 / sg)
        own = t[:, 6:7] * ndtr(z)
        r = VAL[rows] - (t[:, 5:6] + t[:, 8:9] * du + t[:, 9:10] * dv)
        r += own
        if use_nb:
            own_all[rows] = own
            r += np.bincount(recv, own_all.ravel()[src], n * m).reshape(n, m)[rows]
        R[rows] = r
        JD[rows] = np.exp(-0.5 * z * z) * (t[:, 6:7] / (sg * np.sqrt(2 * np.pi)))
    # residual per angular sector, from each dot's last evaluation
    x = DU - (th[:, 0:1] - center[:, 0:1])
    y = DV - (th[:, 1:2] - center[:, 1:2])
    sector = ((np.arctan2(y, x) + np.pi) * (16 / (2 * np.pi))).astype(np.intp) % 16
    sector += (16 * np.arange(n))[:, None]
    key = sector.ravel()
    wj = W * JD
    wjj = wj * JD
    sw = np.bincount(key, wjj.ravel(), n * 16)
    sd = np.bincount(key, (wj * R).ravel(), n * 16)
    with np.errstate(invalid="ignore", divide="ignore"):
        # sector offset of the edge (px): r ~ J_d dd  ->  dd = sum J r / sum J^2; only sectors
        # with at least one edge pixel's worth of information
        thr = 0.05 * np.maximum(wjj.sum(1) / 16, 1e-12)
        mean_d = np.where(sw > np.repeat(thr, 16), sd / sw, np.nan).reshape(n, 16)
    fin = np.isfinite(mean_d)
    nbs = fin.sum(1)
    residual = np.sqrt((np.where(fin, mean_d, 0.0) ** 2).sum(1) / np.maximum(nbs, 1))
    residual = np.where(nbs >= 8, residual, np.nan)
    Mq = np.zeros((n, 3, 3))
    M00, M01, M11, cu, cv = th[:, 2], th[:, 3], th[:, 4], th[:, 0], th[:, 1]
    Mq[:, 0, 0], Mq[:, 0, 1], Mq[:, 1, 0], Mq[:, 1, 1] = M00, M01, M01, M11
    Mq[:, 0, 2] = Mq[:, 2, 0] = -(M00 * cu + M01 * cv)
    Mq[:, 1, 2] = Mq[:, 2, 1] = -(M01 * cu + M11 * cv)
    Mq[:, 2, 2] = M00 * cu * cu + 2 * M01 * cu * cv + M11 * cv * cv - 1.0
    C = normalize_conic(Mq)
    fine = ok & np.all(np.isfinite(th), 1)
    C[~fine] = np.nan
    n_used = ((W > 0.5) & vb).sum(1).astype(int)
    return C, th[:, 6] * pol, th[:, 7], residual, n_used
