"""Camera tone response and colour channel: what the edge model sees (before stage ``candidates``).

The edge model of stage ``edgemodel`` (:func:`runecal.detect.s04_edgemodel.fit_edge_model`) and the per-dot
refinement (:mod:`runecal.loop.refine`) describe a dot as a step of light blurred by the
lens: ``I(q) = P - A Phi(-d(q) / s)`` in *linear* light. A camera's JPEG is not linear: it is
encoded by a tone curve ``E = f(I)`` (sRGB, about ``I ** (1 / 2.2)``), so the observed edge is
``f(P - A Phi(-d / s))``, skewed: the paper side of the edge is compressed, the ink side
stretched, and an iso-level contour of the encoded image sits off the edge by an amount that
grows with the blur. This module undoes ``f`` before the stages that fit edges and centres:

* :func:`parse_response` reads ``DetectParams.response``: ``'linear'`` (no change),
  ``'srgb'`` (IEC 61966-2-1), ``'gamma:<g>'`` (``E = I ** (1 / g)``) or ``'auto'``.
* :func:`linearize` applies the inverse curve (a look-up table on uint8 / uint16, the formula
  on float images) and returns linear grey levels on the 0-255 scale.
* :func:`estimate_response` measures the exponent from the image itself. A blurred step in
  linear light is odd-symmetric about its mid-point (``Phi(z) + Phi(-z) = 1``); encoded by a
  power law it is not. Along the edge of each well-isolated round dot the encoded profile
  ``E(d)`` (``d`` the signed distance to the fitted ellipse, pixels) is fitted with
  ``f_g(k + (P - k) Phi((d - d0) / s))`` for a grid of exponents ``g`` (per dot: ink ``k``,
  paper ``P``, edge offset ``d0``, edge sigma ``s``); the exponent with the smallest total
  residual is the estimate, its curvature the uncertainty, and the dots' median ``s`` the
  image's blur.
* :func:`select_channel` picks the grey conversion: ``'gray'`` is BT.601 luminance
  (``0.299 R + 0.587 G + 0.114 B``, OpenCV's ``COLOR_BGR2GRAY``), or one channel
  (``'green'`` for lenses with strong lateral colour: each channel then has its own,
  consistent geometry).

Pixel coordinates follow docs/conventions.md. Symbols: ``N`` dots used, ``m`` samples per dot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CHANNELS", "Response", "ResponseEstimate", "parse_response", "linearize",
           "estimate_response", "select_channel", "encode"]

#: Accepted ``DetectParams.channel`` values.
CHANNELS = ("gray", "green", "red", "blue")

#: Exponent grid of :func:`estimate_response` (log-spaced).
_GRID = np.exp(np.linspace(np.log(0.5), np.log(3.5), 9))

#: Distance bin of the edge profiles, pixels.
_BIN = 0.2


@dataclass(frozen=True)
class Response:
    """A tone response ``E = f(I)`` (both on [0, 1] of full scale).

    Attributes
    ----------
    kind : str
        ``'linear'``, ``'srgb'``, ``'gamma'`` or ``'auto'`` (estimated per image).
    gamma : float
        Exponent of ``'gamma'`` (``E = I ** (1 / gamma)``); 1 for ``'linear'``; 2.4 for
        ``'srgb'`` (its power segment) and NaN for ``'auto'``.
    """

    kind: str
    gamma: float = 1.0

    @property
    def name(self) -> str:
        """The option string that gives this response (``'gamma:2.2'``, ``'srgb'``, ...)."""
        return f"gamma:{self.gamma:g}" if self.kind == "gamma" else self.kind

    @property
    def is_linear(self) -> bool:
        return self.kind == "linear" or (self.kind == "gamma" and self.gamma == 1.0)


def parse_response(spec) -> Response:
    """Parse ``'linear' | 'srgb' | 'gamma:<g>' | 'auto'`` (or a :class:`Response`).

    Raises
    ------
    ValueError
        For anything else, or an exponent outside [0.2, 5].
    """
    if isinstance(spec, Response):
        return spec
    if not isinstance(spec, str):
        raise ValueError(f"response must be a string, got {type(spec).__name__}")
    s = spec.strip().lower()
    if s in ("linear", "auto"):
        return Response(s, 1.0 if s == "linear" else math.nan)
    if s == "srgb":
        return Response("srgb", 2.4)
    if s.startswith("gamma:"):
        try:
            g = float(s[6:])
        except ValueError:
            g = math.nan
        if not 0.2 <= g <= 5.0:
            raise ValueError(f"response gamma must be a number in [0.2, 5], got {spec!r}")
        return Response("gamma", g)
    raise ValueError(f"response must be 'linear', 'srgb', 'gamma:<g>' or 'auto', got {spec!r}")


def _decode(e: np.ndarray, resp: Response) -> np.ndarray:
    """Linear light in [0, 1] from encoded values ``e`` in [0, 1] (the inverse of :func:`encode`)."""
    e = np.clip(e, 0.0, 1.0)
    if resp.kind == "srgb":
        return np.where(e <= 0.04045, e / 12.92, ((e + 0.055) / 1.055) ** 2.4)
    return e ** resp.gamma


def encode(i: np.ndarray, resp) -> np.ndarray:
    """Encoded values in [0, 1] from linear light ``i`` in [0, 1] (sRGB or a power law)."""
    resp = parse_response(resp)
    i = np.clip(np.asarray(i, float), 0.0, 1.0)
    if resp.kind == "srgb":
        return np.where(i <= 0.0031308, 12.92 * i, 1.055 * i ** (1 / 2.4) - 0.055)
    if resp.kind == "auto":
        raise ValueError("encode needs a known response, not 'auto'")
    return i ** (1.0 / resp.gamma)


def select_channel(image: np.ndarray, channel: str = "gray") -> np.ndarray:
    """The single-channel image the detector works on.

    Parameters
    ----------
    image : (H, W) or (H, W, 3|4) array
        Grey, or BGR(A) colour as from ``cv2.imread``; any dtype :func:`as_gray` accepts.
    channel : {'gray', 'green', 'red', 'blue'}
        ``'gray'`` returns ``image`` unchanged (the dot stages convert colour with BT.601
        luminance, ``cv2.COLOR_BGR2GRAY``); a colour name returns that channel, same dtype. A
        grey image has one channel, which every choice returns.

    Raises
    ------
    ValueError
        For an unknown channel name.
    """
    if channel not in CHANNELS:
        raise ValueError(f"channel must be one of {', '.join(CHANNELS)}, got {channel!r}")
    if channel == "gray" or not isinstance(image, np.ndarray) or image.ndim != 3:
        return image
    if image.shape[2] == 1:
        return image[:, :, 0]
    k = {"blue": 0, "green": 1, "red": 2}[channel]
    return np.ascontiguousarray(image[:, :, k])


def linearize(image, resp, max_pixels: int = 100_000_000) -> np.ndarray:
    """Grey image in linear light, 0-255 scale, float32.

    Parameters
    ----------
    image : (H, W) or (H, W, 3|4) array
        As accepted by :func:`runecal.detect.s01_image.as_gray` (colour is first converted to
        BT.601 grey: the curve is applied to the encoded grey, which for a neutral target,
        where R = G = B, is the same as linearising each channel).
    resp : Response or str
        A known response (not ``'auto'``). ``'linear'`` returns the image unchanged.

    Returns
    -------
    (H, W) float32 (or ``image`` itself for a linear response)
    """
    from .s01_image import as_gray

    resp = parse_response(resp)
    if resp.kind == "auto":
        raise ValueError("linearize needs a known response, not 'auto' (see estimate_response)")
    if resp.is_linear:
        return image
    if isinstance(image, np.ndarray) and image.ndim == 2 and image.dtype in (np.uint8, np.uint16) \
            and image.shape[0] * image.shape[1] <= max_pixels:
        full = 255 if image.dtype == np.uint8 else 65535
        lut = (255.0 * _decode(np.arange(full + 1) / full, resp)).astype(np.float32)
        return lut[image]
    g = as_gray(image, max_pixels)
    return (255.0 * _decode(g.astype(np.float64) / 255.0, resp)).astype(np.float32)


@dataclass(frozen=True)
class ResponseEstimate:
    """What :func:`estimate_response` measured on one image.

    Attributes
    ----------
    gamma : float
        Estimated exponent of ``E = I ** (1 / gamma)`` (NaN when not determined).
    gamma_sigma : float
        Its standard error from the residual's curvature (white-noise model; demosaicing and
        a non-Gaussian PSF add model error, so read it as a lower bound).
    blur_px : float, pixels
        Median edge sigma of the dots (Gaussian PSF and pixel box combined), in linear light at
        the response used.
    n_dots : int
        Dots whose profiles were used.
    determined : bool
        Whether the exponent is determined: enough dots and, with the minimum inside the
        searched range (0.5-3.5), ``gamma_sigma < 0.1 gamma`` or ``gamma - 4 gamma_sigma > 1.3``
        (a compressive curve beyond doubt, if imprecise); or the minimum at 0.5 with every exponent
        from 1.3 up fitting worse by more than 5 sigma (then ``gamma`` = 0.5 means "no camera
        curve": the profiles are at least as symmetric in the image as they are linearised).
    reason : str
        Why not, when not determined.
    """

    gamma: float = math.nan
    gamma_sigma: float = math.nan
    blur_px: float = math.nan
    n_dots: int = 0
    determined: bool = False
    reason: str = ""


def _profiles(gray: np.ndarray, ell, max_dots: int):
    """Edge profiles of the most contrasted well-isolated round dots.

    Every pixel of the square around a dot within ``min(4, 0.8 b)`` of its ellipse and
    farther than that from the outline of any other candidate is a sample; the dots are
    processed together, in batches of at most ``_BOX_BATCH`` box pixels.

    Returns (d (N, m) signed distance to the ellipse, px, positive outside; e (N, m) grey
    levels 0-255; w (N, m) 1 for a sample, 0 for padding), or None.
    """
    c = np.asarray(ell.center, float)
    ax = np.asarray(ell.axes, float)
    ang = np.asarray(ell.angle, float)
    res = np.asarray(ell.residual, float)
    con = np.asarray(ell.contrast, float)
    pol = np.asarray(ell.polarity, int)
    H, W = gray.shape
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (pol > 0) & (ax[:, 1] >= 2.5) & (ax[:, 1] / ax[:, 0] >= 0.4) & (res <= 0.15) \
            & (con >= 20) & np.all(np.isfinite(c), axis=1)
    ok &= (c[:, 0] > ax[:, 0] + 6) & (c[:, 0] < W - 7 - ax[:, 0]) & (c[:, 1] > ax[:, 0] + 6) \
        & (c[:, 1] < H - 7 - ax[:, 0])
    idx = np.flatnonzero(ok)
    if len(idx) < 3:
        return None
    idx = idx[np.argsort(-con[idx], kind="stable")[:max_dots]]
    # per dot: its sampling reach and the half-width of its square
    a_, b_ = ax[idx, 0], ax[idx, 1]
    dmax = np.minimum(4.0, 0.8 * b_)
    half = np.ceil(a_ + dmax).astype(int) + 1
    ds, es, cnt = [], [], []
    start = 0
    while start < len(idx):
        stop = start + 1
        while stop < len(idx) and (stop + 1 - start) * (2 * half[start:stop + 1].max() + 1) ** 2 <= _BOX_BATCH:
            stop += 1
        d, e, n = _dot_samples(gray, c, ax, ang, idx[start:stop], dmax[start:stop], half[start:stop])
        ds.append(d)
        es.append(e)
        cnt.append(n)
        start = stop
    d, e, n = np.concatenate(ds), np.concatenate(es), np.concatenate(cnt)
    keep = n >= 40
    if keep.sum() < 3:
        return None
    # bin each profile by distance (0.2 px): a bin's mean level at its mean distance; the
    # weight is its sample count (the fits below cost ~10x less than on the raw samples)
    nb = int(2 * 4.0 / _BIN) + 1
    dot = np.repeat(np.arange(len(n)), n)
    sel = keep[dot]
    d, e = d[sel], e[sel]
    k = np.cumsum(keep)[dot[sel]] - 1  # the kept dot's row
    N = int(keep.sum())
    b = k * nb + np.clip(((d + 4.0) / _BIN).astype(int), 0, nb - 1)
    Wt = np.bincount(b, minlength=N * nb).astype(float).reshape(N, nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        D = np.where(Wt > 0, np.bincount(b, d, N * nb).reshape(N, nb) / Wt, 0.0)
        E = np.where(Wt > 0, np.bincount(b, e, N * nb).reshape(N, nb) / Wt, 0.0)
    return D, E, Wt


#: Most box pixels (dots x square) of one batch of :func:`_dot_samples`.
_BOX_BATCH = 50_000


def _dot_samples(gray, c, ax, ang, idx, dmax, half):
    """The edge samples of the dots ``idx`` (n,), each in its square of half-width ``half``
    (n,) around its rounded centre, padded to the largest: (d, e, count) with the samples'
    signed distances d (px) and grey levels e of every dot in turn, each in raster order, and
    count (n,) samples per dot."""
    n, h = len(idx), int(half.max())
    g = np.arange(-h, h + 1)
    ci = c[idx]
    u0, v0 = np.round(ci[:, 0]).astype(int), np.round(ci[:, 1]).astype(int)
    uu = (u0[:, None] + g)[:, None, :]  # (n, 1, S)
    vv = (v0[:, None] + g)[:, :, None]  # (n, S, 1)
    inbox = (np.abs(g)[None, :, None] <= half[:, None, None]) & (np.abs(g)[None, None, :] <= half[:, None, None])
    x, y = uu - ci[:, 0, None, None], vv - ci[:, 1, None, None]
    ca = np.array([math.cos(t) for t in ang[idx]])[:, None, None]
    sa = np.array([math.sin(t) for t in ang[idx]])[:, None, None]
    a = ax[idx, 0][:, None, None]
    b = ax[idx, 1][:, None, None]
    # squared semi-axes by numpy's scalar power (for ~0.1 % of values it differs in the last
    # bit from the array square)
    a2 = np.array([t ** 2 for t in ax[idx, 0]])[:, None, None]
    b2 = np.array([t ** 2 for t in ax[idx, 1]])[:, None, None]
    xr, yr = ca * x + sa * y, -sa * x + ca * y
    rho = np.sqrt((xr / a) ** 2 + (yr / b) ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        # first-order distance to the ellipse rho = 1: (rho - 1) / |grad rho|
        d = (rho - 1.0) * rho / np.hypot(xr / a2, yr / b2)
    m = (np.abs(d) <= dmax[:, None, None]) & inbox
    # no sample in another candidate's reach (its outline plus dmax)
    dn = np.hypot(c[None, :, 0] - ci[:, 0, None], c[None, :, 1] - ci[:, 1, None])  # (n, all)
    near = (dn < ax[idx, 0, None] + ax[None, :, 0] + 2 * dmax[:, None] + 2) & (dn > 0)
    rows, js = np.nonzero(near)
    rank = np.arange(len(rows)) - np.searchsorted(rows, rows)  # j's place among row's neighbours
    for r in range(int(rank.max()) + 1 if len(rank) else 0):
        s = rank == r
        i, j = rows[s], js[s]
        m[i] &= np.hypot(uu[i] - c[j, 0, None, None], vv[i] - c[j, 1, None, None]) \
            > (ax[j, 0] + dmax[i])[:, None, None]
    V, U = np.broadcast_to(vv, m.shape)[m], np.broadcast_to(uu, m.shape)[m]
    return d[m], gray[V, U].astype(float), m.sum(axis=(1, 2))


def _ndtr(z: np.ndarray) -> np.ndarray:
    """Unit normal CDF (Abramowitz & Stegun 7.1.26 erf, absolute error < 1.5e-7)."""
    x = np.abs(z) * (1.0 / math.sqrt(2.0))
    t = 1.0 / (1.0 + 0.3275911 * x)
    y = 1.0 - (((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t
               + 0.254829592) * t * np.exp(-x * x)
    return 0.5 + 0.5 * np.copysign(y, z)


def _fit_profiles(D, E, Wt, g, init=None, iterations: int = 8):
    """Fit ``lin = k + (P - k) Phi((d - d0) / s)`` to the linearised profiles (exponent ``g``,
    a float or one per profile, (N,)).

    The linearised samples ``lin = (E / 255) ** g`` are weighted by ``1 / (dlin / dE)^2`` so
    that the residual is that of the encoded values, where the noise is (about) uniform, and
    sums are comparable across ``g``. Levenberg-Marquardt, batched over dots; ``init`` (the
    parameters of a fit at a nearby exponent) starts it there. Returns (weighted SSE per dot
    (N,), s (N,) px, ok (N,), parameters (N, 4) ``(k, P, d0, s)``).
    """
    g = np.broadcast_to(np.asarray(g, float).reshape(-1, 1), (len(D), 1))
    e = np.clip(E / 255.0, 1e-3, 1.0)
    lin = e ** g
    slope = g * e ** (g - 1) / 255.0  # dlin / dE
    w = Wt / slope ** 2
    if init is None:
        inside = Wt * (D < -1.0)
        outside = Wt * (D > 1.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            k = (inside * lin).sum(1) / inside.sum(1)
            P = (outside * lin).sum(1) / outside.sum(1)
        d0 = np.zeros(len(D))
        s = np.ones(len(D))
    else:
        k, P, d0, s = (init[:, i].copy() for i in range(4))
    inv_sqrt2pi = 1.0 / math.sqrt(2 * math.pi)

    def evaluate(k, P, d0, s):
        z = (D - d0[:, None]) / s[:, None]
        Phi = _ndtr(z)
        r = lin - (k[:, None] + (P - k)[:, None] * Phi)
        return z, Phi, r, np.sum(w * r * r, axis=1)

    z, Phi, r, sse = evaluate(k, P, d0, s)
    lam = np.full(len(D), 1e-3)
    eye = np.eye(4)[None]
    for _ in range(iterations):
        phi = np.exp(-0.5 * z * z) * inv_sqrt2pi
        amp = (P - k)[:, None]
        J = np.stack([1.0 - Phi, Phi, -amp * phi / s[:, None], -amp * phi * z / s[:, None]], -1)
        Jw = J * w[..., None]
        JtJ = np.matmul(Jw.transpose(0, 2, 1), J)
        Jtr = np.einsum("nmi,nm->ni", Jw, r)
        A = JtJ + lam[:, None, None] * np.einsum("nii->ni", JtJ)[:, :, None] * eye + 1e-18 * eye
        try:
            step = np.linalg.solve(A, Jtr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        k2, P2, d02 = k + step[:, 0], P + step[:, 1], np.clip(d0 + step[:, 2], -2.0, 2.0)
        s2 = np.clip(s + step[:, 3], 0.2, 4.0)
        z2, Phi2, r2, sse2 = evaluate(k2, P2, d02, s2)
        better = sse2 < sse
        lam = np.where(better, lam * 0.3, lam * 10.0)
        k, P, d0, s = (np.where(better, k2, k), np.where(better, P2, P), np.where(better, d02, d0),
                       np.where(better, s2, s))
        b2 = better[:, None]
        z, Phi, r = np.where(b2, z2, z), np.where(b2, Phi2, Phi), np.where(b2, r2, r)
        sse = np.where(better, sse2, sse)
    ok = np.isfinite(sse) & (P > k) & (s > 0.21) & (s < 3.9)
    return sse, s, ok, np.column_stack([k, P, d0, s])


def estimate_response(gray: np.ndarray, ellipses, max_dots: int = 60,
                      gamma: float | None = None) -> ResponseEstimate:
    """Tone-response exponent and blur from the edge profiles of the detected dots.

    Parameters
    ----------
    gray : (H, W) array, grey levels 0-255 (uint8 or float)
        The encoded image (as the camera wrote it), in which ``ellipses`` were found.
    ellipses : runecal.detect.dots.Ellipses
        Dot candidates of that image (stages ``candidates`` to ``edgemodel``); the ``max_dots``
        most contrasted dots of at least 2.5 px semi-minor axis and axis ratio 0.4, free of
        neighbours within 4 px of their edge, are used.
    max_dots : int, default 60
    gamma : float, optional
        A known exponent: only the blur is measured, at that exponent.

    Returns
    -------
    ResponseEstimate
        ``determined`` False (with a reason) when the profiles do not fix the exponent: too
        few usable dots, or a residual too flat in the exponent.
    """
    prof = _profiles(np.asarray(gray), ellipses, max_dots)
    if prof is None:
        return ResponseEstimate(reason="too few isolated dots of 2.5 px or more for the edge profiles")
    D, E, Wt = prof
    if gamma is not None:
        sse, s, ok, _ = _fit_profiles(D, E, Wt, float(gamma))
        return ResponseEstimate(gamma=float(gamma), blur_px=float(np.median(s[ok])) if ok.any() else math.nan,
                                n_dots=int(ok.sum()), determined=bool(ok.sum() >= 3))
    G, n0 = len(_GRID), len(D)
    # every (exponent, dot) pair is one row of a single batched fit
    sse, _, okg, par = _fit_profiles(np.tile(D, (G, 1)), np.tile(E, (G, 1)), np.tile(Wt, (G, 1)),
                                     np.repeat(_GRID, n0))
    ok = okg.reshape(G, n0).all(axis=0)
    n = int(ok.sum())
    if n < 3:
        return ResponseEstimate(reason="edge profiles could not be fitted", n_dots=n)
    tot = sse.reshape(G, n0)[:, ok].sum(axis=1)
    i = int(np.argmin(tot))
    x = np.log(_GRID)
    dof = max(1.0, float((Wt[ok] > 0).sum()) - 4 * n)  # binned: one squared residual per bin
    s2 = tot[i] / dof  # residual variance (encoded grey levels^2)
    par_i = par.reshape(G, n0, 4)[i]
    if 0 < i < len(_GRID) - 1:
        # a finer step around the grid minimum, then a parabola (in log gamma) through it
        h = (x[i + 1] - x[i]) / 3
        side, _, _, _ = _fit_profiles(np.tile(D, (2, 1)), np.tile(E, (2, 1)), np.tile(Wt, (2, 1)),
                                      np.repeat(np.exp([x[i] - h, x[i] + h]), n0),
                                      init=np.tile(par_i, (2, 1)), iterations=4)
        y0, y1, y2 = side[:n0][ok].sum(), tot[i], side[n0:][ok].sum()
        curv = (y0 - 2 * y1 + y2) / h ** 2
        off = 0.5 * h * (y0 - y2) / (y0 - 2 * y1 + y2) if curv > 0 else 0.0
        lg = x[i] + float(np.clip(off, -h, h))
        g = math.exp(lg)
        # SSE / s2 is a chi^2: var(log g) = 2 / (d2 chi^2 / d lg^2)
        sig = g * math.sqrt(2.0 * s2 / curv) if curv > 0 else math.inf
    else:
        g, sig = float(_GRID[i]), math.inf
    # at the lower end of the range the profiles are not those of a compressive (camera) curve:
    # determined as such when every exponent from 1.3 up fits worse by 5 sigma (chi^2 + 25)
    low_edge = i == 0 and bool(np.all(tot[_GRID >= 1.3] - tot[0] > 25.0 * s2))
    sse, s, okb, _ = _fit_profiles(D, E, Wt, g, init=par_i, iterations=4)
    blur = float(np.median(s[okb])) if okb.any() else math.nan
    # determined: precise (sigma < 10 %), or far enough from linear for the choice to be clear
    # (a camera curve: more than 4 sigma above 1.3; auto then applies it)
    det = bool(np.isfinite(sig) and (sig < 0.1 * g or g - 4 * sig > 1.3)) or low_edge
    if det:
        why = "" if not low_edge else "no compressive tone curve (the profiles are most symmetric as they are)"
    elif not np.isfinite(sig):
        why = "the exponent is at the edge of the searched range 0.5-3.5"
    else:
        why = f"edge profiles do not fix the exponent (gamma {g:.2f} +- {sig:.2f}, blur {blur:.2f} px)"
    return ResponseEstimate(gamma=float(g), gamma_sigma=float(sig), blur_px=blur, n_dots=n, determined=det,
                            reason=why)
