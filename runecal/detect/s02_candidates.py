"""Detector stage ``candidates``: dot candidates from thresholded contours.

A local mid-level threshold (half-way between the local maximum and minimum over
``block_size_px``, on a 2x downscaled copy; robust to illumination gradients and, unlike a local
mean, not pulled towards the paper where ink is dense), contours of the dark (or light) regions,
an ellipse from each contour's area moments, and filters on size, axis ratio and contour fit
residual ([1] sec. 2.1). A second pass at a deeper level (25 % of the range above the ink)
separates packed dots that touch at the mid-level under steep tilt; it runs only inside the
mid-level blobs that were rejected (their own ink: not the blobs inside their holes, such as the
dots inside the sheet edge), and its blobs not inside a first-pass ellipse are added. The
local max/min are computed once per image and shared by both levels and polarities.

Contour moments by Green's theorem over all contours at once. Compiled kernels: when built,
the contour moments and contour residuals, and for a uint8 image of even size the local range
(downscale, window maximum and minimum) and the threshold (the level image's 2x upscale and the
comparison in one pass over the live tiles), run in
``runecal/_native/_contours.c`` (``runecal._native.contours``); the numpy and OpenCV code here is
their reference (identical results).

Pixel coordinates follow docs/conventions.md. Symbols: ``N`` candidates.

References
----------
.. [1] F. Bergamasco et al., "An Accurate and Robust Artificial Marker based on Cyclic Codes",
   IEEE PAMI 38(12), 2016, sec. 2.1 (dot candidates).
"""

from __future__ import annotations

import numpy as np

from .._native import contours as contour_sums
from .conics import conic_from_ellipse
from .dots import EllipseParams, Ellipses

__all__ = ["find_candidates"]


def find_candidates(gray: np.ndarray, params: EllipseParams) -> Ellipses:
    """Stage ``candidates``: moment ellipses of the ink blobs of every requested polarity.

    Parameters
    ----------
    gray : (H, W) uint8 or float32, grey levels
        From :func:`runecal.detect.s01_image.gray_native`, at least 8x8.
    params : EllipseParams

    Returns
    -------
    Ellipses
        Dark candidates first, then light ones (``params.polarity``); ``residual`` is the
        contour residual, ``contrast`` NaN. Falsy with a reason when none passed the filters.
    """
    signs = {"dark": (1,), "light": (-1,), "both": (1, -1)}[params.polarity]
    rng = _LocalRange(gray, params)  # shared by both polarities and both threshold levels
    return Ellipses.concatenate([_candidates(gray, params, s, rng) for s in signs])


class _LocalRange:
    """Local paper and ink levels for the threshold, computed once per image: the maximum
    (``hi``) and minimum (``lo``) over a ``block_size_px`` window of a 2x area-downscaled copy
    (which also averages the noise); ``f`` is the downscale factor (1 for tiny images)."""

    def __init__(self, gray: np.ndarray, params: EllipseParams):
        import cv2

        h, w = gray.shape
        self.shape = (h, w)
        self.f = f = 2 if min(h, w) >= 32 else 1
        self.u8 = gray.dtype == np.uint8
        # (2x upscaling of a crop with a one-pixel margin is then exact, see _level_image)
        self.exact2 = f == 2 and h % 2 == 0 and w % 2 == 0
        k = max(3, int(params.block_size_px) // f) | 1
        k = min(k, (2 * (min(h // f, w // f) // 2) - 1)) if min(h // f, w // f) < k else k
        k = max(k, 3)
        # compiled (runecal/_native/_contours.c) for an even-sized uint8 image, else OpenCV:
        # the same pixels
        got = contour_sums.local_range(gray, k) if self.u8 and self.exact2 else None
        if got is not None:
            self.hi, self.lo = got
        else:
            small = cv2.resize(gray, (w // f, h // f), interpolation=cv2.INTER_AREA) if f > 1 else gray
            kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
            self.hi = cv2.dilate(small, kernel)
            self.lo = cv2.erode(small, kernel)
        self._tiles = {}

    def live_tiles(self, params: EllipseParams):
        """Boxes ``(u0, v0, u1, v1)`` (full-resolution pixels, end exclusive) of the
        ``_LIVE_TILE`` tiles whose threshold can mark ink (a local range above
        ``2 * threshold_offset`` under them or one small pixel beyond), or None when that is
        most of the image (or a crop's threshold is not bit-identical: odd sizes)."""
        off = float(params.threshold_offset)
        if off in self._tiles:
            return self._tiles[off]
        tiles = None
        h, w = self.shape
        T = _LIVE_TILE
        if (self.f == 1 or self.exact2) and h * w >= 4 * T * T:
            import cv2

            Ts = T // self.f
            # compiled for uint8 (runecal/_native/_contours.c), else OpenCV: the same tiles
            grid = contour_sums.live_tiles(self.hi, self.lo, _live_above(off), Ts) if self.u8 else None
            if grid is None:
                r = cv2.subtract(self.hi, self.lo)
                # the liveness test of _level_image (integer form for uint8)
                live = cv2.compare(r, np.full_like(r, _live_above(off) if self.u8 else 2.0 * off), cv2.CMP_GT)
                live = cv2.dilate(live, np.ones((3, 3), np.uint8))
                sh, sw = live.shape
                ny, nx = -(-sh // Ts), -(-sw // Ts)
                padded = np.zeros((ny * Ts, nx * Ts), np.uint8)
                padded[:sh, :sw] = live
                grid = padded.reshape(ny, Ts, nx, Ts).max(axis=(1, 3)) > 0
            ny, nx = grid.shape
            occ = np.argwhere(grid)
            if 2 * len(occ) < ny * nx:
                tiles = [(int(tx) * T, int(ty) * T, min((int(tx) + 1) * T, w), min((int(ty) + 1) * T, h))
                         for ty, tx in occ]
        self._tiles[off] = tiles
        return tiles


#: Tile side (full-resolution pixels) of the thresholds of large images (``live_tiles``).
_LIVE_TILE = 512


def _level_step(level: float) -> np.ndarray:
    """(256,) uint8: the step ``ceil(level * r)`` of a uint8 level image for each local range r."""
    return np.ceil(np.float32(level) * np.arange(256, dtype=np.float32)).astype(np.uint8)


def _live_above(off: float) -> int:
    """The local range (uint8 grey levels) that a pixel's must exceed for it to be ink: ``2 *
    off`` rounded down (``off`` the ``threshold_offset``; 255, never, from 255 up)."""
    return min(int(np.floor(2 * off)), 255)


def _ink_kernel(rng: _LocalRange, params: EllipseParams, sign: int, level: float, gray, boxes, out,
                origin=(0, 0), mask=None):
    """The compiled threshold (``runecal/_native/_contours.c``): the ink of ``level`` in
    ``boxes`` written into ``out`` (see :func:`runecal._native.contours.threshold`), bit-identical
    to ``cv2.compare`` with :func:`_level_image`; None when it cannot run (no kernel, not a
    uint8 image of even size downscaled 2x)."""
    if not (rng.u8 and rng.exact2):
        return None
    return contour_sums.threshold(rng.hi, rng.lo, _level_step(level), _live_above(float(params.threshold_offset)),
                                  sign, gray, boxes, out, origin, mask)


def _level_image(rng: _LocalRange, params: EllipseParams, sign: int, level: float,
                 box=None) -> np.ndarray:
    """Full-resolution threshold image of ``level`` (or its ``box = (u0, v0, u1, v1)`` crop,
    full-resolution pixels, end exclusive): uint8 for uint8 input (``gray < t`` / ``gray > t``
    is then the exact integer form of the float comparison), float32 otherwise. A crop is
    computed from the local range's pixels under it only (bit-identical to the crop of the
    whole image's)."""
    import cv2

    h, w = rng.shape
    off = float(params.threshold_offset)
    hi, lo = rng.hi, rng.lo
    s0 = (0, 0)  # small-image pixel of hi[0, 0], lo[0, 0]
    if box is not None and (rng.f == 1 or rng.exact2):
        u0, v0, u1, v1 = box
        if rng.f == 1:
            su0, sv0, su1, sv1 = u0, v0, u1, v1
        else:
            # with a one-pixel margin: the 2x upscale of this crop is bit-identical to the
            # same crop of the full upscale (the bilinear weights of an exact 2x are periodic)
            su0, sv0 = max(u0 // 2 - 1, 0), max(v0 // 2 - 1, 0)
            su1, sv1 = min((u1 + 1) // 2 + 1, hi.shape[1]), min((v1 + 1) // 2 + 1, hi.shape[0])
        hi, lo, s0 = hi[sv0:sv1, su0:su1], lo[sv0:sv1, su0:su1], (su0, sv0)
    if rng.u8:
        # t = ceil(lo + level (hi - lo)) = lo + ceil(level r) (dark), hi - ceil(level r)
        # (light), exact for the dyadic levels used; where the local range r is too small
        # nothing is ink: t = 0 (dark) / 255 (light), a level no pixel passes
        r = cv2.subtract(hi, lo)
        stepv = cv2.LUT(r, _level_step(level))
        live = cv2.compare(r, np.full_like(r, _live_above(off)), cv2.CMP_GT) if 2 * off < 255 \
            else np.zeros_like(r)
        if sign > 0:
            t = cv2.bitwise_and(cv2.add(lo, stepv), live)
        else:
            t = cv2.bitwise_or(cv2.subtract(hi, stepv), cv2.bitwise_not(live))
    else:
        hi = hi.astype(np.float32)
        lo = lo.astype(np.float32)
        t = (lo + level * (hi - lo)) if sign > 0 else (hi - level * (hi - lo))
        t[(hi - lo) <= 2.0 * off] = np.float32(-1e6 if sign > 0 else 1e6)
    if box is None:
        return t if rng.f == 1 else cv2.resize(t, (w, h), interpolation=cv2.INTER_LINEAR)
    u0, v0, u1, v1 = box
    if rng.f == 1:
        return t
    if not rng.exact2:
        return cv2.resize(t, (w, h), interpolation=cv2.INTER_LINEAR)[v0:v1, u0:u1]
    su0, sv0 = s0
    up = cv2.resize(t, (2 * t.shape[1], 2 * t.shape[0]), interpolation=cv2.INTER_LINEAR)
    return up[v0 - 2 * sv0:v1 - 2 * sv0, u0 - 2 * su0:u1 - 2 * su0]


def _threshold(gray: np.ndarray, params: EllipseParams, sign: int, level: float = 0.5,
               rng: _LocalRange | None = None):
    """Binary uint8 mask (255 = ink) from a local mid-level threshold ([1] sec. 2.1), on the
    crop of the image that holds all its ink: ``(mask, (u0, v0))``, ``mask[0, 0]`` being image
    pixel ``(u0, v0)``.

    The local paper and ink levels are the maximum and minimum over a ``block_size_px``
    window, taken on a 2x area-downscaled copy (which also averages the noise) and upscaled
    bilinearly; a pixel is ink when it is darker (``sign > 0``) or lighter than the mid-level
    and the local range exceeds ``2 * threshold_offset``. Unlike a local mean, the mid-level
    does not move towards the paper where ink is dense, so the 50 % contour stays at the true
    edge and the gaps between packed dots stay open under tilt. Where the range is too small
    (plain paper, background) nothing is ink: with live tiles (:meth:`_LocalRange.live_tiles`)
    only they are thresholded, and the crop is their bounding box with a one-pixel margin (a
    board view's sheet covers a part of the frame); else (all tiles, or none) the crop is the
    whole image.
    """
    import cv2

    rng = rng if rng is not None else _LocalRange(gray, params)
    tiles = rng.live_tiles(params)
    h, w = rng.shape
    if not tiles:  # every tile (None) or none (an empty list: no ink, nothing to crop)
        box = (0, 0, w, h)
    else:
        t = np.array(tiles)
        box = (max(int(t[:, 0].min()) - 1, 0), max(int(t[:, 1].min()) - 1, 0),
               min(int(t[:, 2].max()) + 1, w), min(int(t[:, 3].max()) + 1, h))
    u0, v0, u1, v1 = box
    out = _ink_kernel(rng, params, sign, level, gray, tiles if tiles is not None else [box],
                      np.zeros((v1 - v0, u1 - u0), np.uint8), (u0, v0))
    if out is not None:
        return out, (u0, v0)
    g = gray if rng.u8 else gray.astype(np.float32)
    op = cv2.CMP_LT if sign > 0 else cv2.CMP_GT
    if tiles is None:
        return cv2.compare(g, _level_image(rng, params, sign, level), op), (0, 0)
    # only the live tiles, bit-identically (see _level_image)
    out = np.zeros((v1 - v0, u1 - u0), np.uint8)
    for a0, b0, a1, b1 in tiles:
        out[b0 - v0:b1 - v0, a0 - u0:a1 - u0] = cv2.compare(g[b0:b1, a0:a1], _level_image(
            rng, params, sign, level, (a0, b0, a1, b1)), op)
    return out, (u0, v0)


def _nearest_index(ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(M,) int: index of the nearest row of ``ref`` ((N, 2), N >= 1) to each row of ``q`` ((M, 2)).

    Exhaustive in blocks of about 1e6 distances (no tree to build or import for the few
    queries of the split pass); the lowest index wins a tie."""
    out = np.empty(len(q), np.intp)
    step = max(1, 1_000_000 // max(len(ref), 1))
    for a in range(0, len(q), step):
        d = ((q[a:a + step, None, :] - ref[None, :, :]) ** 2).sum(-1)
        out[a:a + step] = d.argmin(1)
    return out


def _candidates(gray: np.ndarray, params: EllipseParams, sign: int,
                rng: _LocalRange | None = None) -> Ellipses:
    """Stage ``candidates`` for one polarity: mid-level blobs, then a deeper-threshold pass for the dots that
    merged with a neighbour at the mid-level (packed dots under steep tilt) and were rejected
    as non-elliptical; its new blobs not already inside a first-pass ellipse are added.

    The deeper level's ink is a subset of the mid-level's, so each of its blobs lies inside
    one mid-level blob: the split pass is run only inside the mid-level blobs that were
    rejected (masked to their ink, holes excluded, on the crop that holds them)."""
    import cv2

    rng = rng if rng is not None else _LocalRange(gray, params)
    binary, origin = _threshold(gray, params, sign, 0.5, rng)
    # the crop that holds all the ink: the same contours, hierarchy and order as the whole image's
    contours, hier = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE, offset=origin)
    first, rejected = _candidates_from(contours, hier, gray.shape, params, sign, 0.0)
    if not rejected:
        return first
    h, w = gray.shape
    boxes = np.array([cv2.boundingRect(contours[i]) for i in rejected])
    u0, v0 = max(int(boxes[:, 0].min()) - 1, 0), max(int(boxes[:, 1].min()) - 1, 0)
    u1 = min(int((boxes[:, 0] + boxes[:, 2]).max()) + 1, w)
    v1 = min(int((boxes[:, 1] + boxes[:, 3]).max()) + 1, h)
    b2 = _split_binary(gray, rng, params, sign, contours, hier, rejected, boxes, (u0, v0, u1, v1))
    c2, h2 = cv2.findContours(b2, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE, offset=(u0, v0))
    second, _ = _candidates_from(c2, h2, gray.shape, params, sign, _SPLIT_GROW)
    if not second:
        return first
    if first:
        # drop second-pass blobs whose centre lies inside a first-pass ellipse (the nearest
        # first-pass centre's; brute force in blocks of ~1e6 pairs: the split pass adds few blobs)
        j = _nearest_index(first.center, second.center)
        qh = np.concatenate([second.center, np.ones((len(second), 1))], 1)
        inside = np.einsum("ni,nij,nj->n", qh, first.conic[j], qh) < 0
        second = second.subset(~inside)
        if not second:
            return first
        return Ellipses.concatenate([first, second])
    return second


def _split_binary(gray: np.ndarray, rng: _LocalRange, params: EllipseParams, sign: int, contours,
                  hier, rejected, boxes: np.ndarray, crop) -> np.ndarray:
    """The split pass's ink in the ``crop = (u0, v0, u1, v1)`` of the image: pixels of the
    ``rejected`` blobs (:func:`_draw_blobs`) beyond the ``_SPLIT_LEVEL`` threshold (uint8, 255
    = ink).

    When the blobs' pixels lie in less than half of the crop's ``_SPLIT_TILE``-pixel tiles
    (the thin sheet-edge blob of a board view spans most of a large image), the threshold is
    computed on those tiles only; its crops are bit-identical to the whole crop's (see
    :func:`_level_image`), and so is the result."""
    import cv2

    u0, v0, u1, v1 = crop
    hh, ww = v1 - v0, u1 - u0
    T = _SPLIT_TILE
    ny, nx = -(-hh // T), -(-ww // T)
    padded = np.zeros((ny * T, nx * T), np.uint8)  # whole tiles, for the occupancy below
    mask = padded[:hh, :ww]
    _draw_blobs(mask, contours, hier, rejected, boxes, (u0, v0))
    op = cv2.CMP_LT if sign > 0 else cv2.CMP_GT

    def ink(a0, b0, a1, b1):  # crop pixels [b0:b1, a0:a1]
        t = _level_image(rng, params, sign, _SPLIT_LEVEL, (u0 + a0, v0 + b0, u0 + a1, v0 + b1))
        g = gray[v0 + b0:v0 + b1, u0 + a0:u0 + a1]
        return cv2.bitwise_and(cv2.compare(g if rng.u8 else g.astype(np.float32), t, op),
                               mask[b0:b1, a0:a1])

    occupied = np.argwhere(padded.reshape(ny, T, nx, T).max(axis=(1, 3)) > 0) \
        if rng.f == 1 or rng.exact2 else None
    if occupied is not None:
        boxes = [(u0, v0, u1, v1)] if 2 * len(occupied) >= ny * nx else \
            [(u0 + int(tx) * T, v0 + int(ty) * T, min(u0 + (int(tx) + 1) * T, u1), min(v0 + (int(ty) + 1) * T, v1))
             for ty, tx in occupied]
        b2 = _ink_kernel(rng, params, sign, _SPLIT_LEVEL, gray, boxes, np.zeros((hh, ww), np.uint8), (u0, v0), mask)
        if b2 is not None:
            return b2
    if occupied is None or 2 * len(occupied) >= ny * nx:
        return ink(0, 0, ww, hh)
    b2 = np.zeros((hh, ww), np.uint8)
    for ty, tx in occupied:
        a0, b0 = int(tx) * T, int(ty) * T
        a1, b1 = min(a0 + T, ww), min(b0 + T, hh)
        b2[b0:b1, a0:a1] = ink(a0, b0, a1, b1)
    return b2


#: Tile side (pixels) of the split pass's threshold on large crops (:func:`_split_binary`).
_SPLIT_TILE = 128


def _draw_blobs(mask: np.ndarray, contours, hier, index, boxes: np.ndarray, origin) -> None:
    """Set (255) in ``mask`` the pixels of the outer contours ``index`` without their holes.

    A hole holds other blobs (the dots inside the sheet-edge blob of a board view): they are
    their own candidates, and re-thresholding them inside the holder would repeat their work.
    ``boxes`` (len(index), 4) are the contours' bounding rectangles ``(u, v, w, h)``, ``origin``
    the image pixel of ``mask[0, 0]``. Contours are drawn one by one (a one-contour list:
    drawContours converts the whole list it is given at every call, quadratic in the number of
    contours of a noisy image; filled together, nested contours would cancel out)."""
    import cv2

    link = hier[0]
    for i, (bu, bv, bw, bh) in zip(index, boxes):
        off = (-int(bu), -int(bv))
        blob = np.zeros((int(bh), int(bw)), np.uint8)
        cv2.drawContours(blob, (contours[i],), 0, 255, -1, offset=off)
        j = link[i][2]  # first hole, then its siblings
        while j >= 0:
            # the hole's boundary pixels are ink of the blob: its interior only is cleared
            cv2.drawContours(blob, (contours[j],), 0, 0, -1, offset=off)
            cv2.drawContours(blob, (contours[j],), 0, 255, 1, offset=off)
            j = link[j][0]
        u, v = int(bu) - origin[0], int(bv) - origin[1]
        sub = mask[v:v + int(bh), u:u + int(bw)]
        cv2.bitwise_or(sub, blob, dst=sub)


#: Level (fraction of the local ink-to-paper range above the ink) of the split pass, and the
#: outward offset (pixels) of its 75 %-ink contour from the 50 % edge for a ~0.65 px edge
#: sigma (0.67 sigma), added back to its moment axes.
_SPLIT_LEVEL = 0.25


_SPLIT_GROW = 0.45


def _contour_moments(pts: np.ndarray, grp: np.ndarray, n: int):
    """``m00, m10, m01, m20, m11, m02`` of closed polygons (Green's theorem, as
    ``cv2.moments`` of a contour, orientation-free).

    ``pts`` (P, 2) float vertices of all polygons in order, ``grp`` (P,) sorted polygon index.
    """
    x, y = pts[:, 0], pts[:, 1]
    nxt = np.arange(1, len(pts) + 1)
    last = np.flatnonzero(np.r_[grp[1:] != grp[:-1], True])
    first = np.r_[0, last[:-1] + 1]
    nxt[last] = first
    x1, y1 = x[nxt], y[nxt]
    a = x * y1 - x1 * y
    xs, ys = x + x1, y + y1
    m00 = np.bincount(grp, a, n) / 2
    m10 = np.bincount(grp, a * xs, n) / 6
    m01 = np.bincount(grp, a * ys, n) / 6
    m20 = np.bincount(grp, a * (x * x + x * x1 + x1 * x1), n) / 12
    m11 = np.bincount(grp, a * (xs * ys + x * y + x1 * y1), n) / 24
    m02 = np.bincount(grp, a * (y * y + y * y1 + y1 * y1), n) / 12
    sgn = np.where(m00 < 0, -1.0, 1.0)
    return tuple(v * sgn for v in (m00, m10, m01, m20, m11, m02))


def _contour_residual_numpy(P, n_k, cu, cv_, M00, M01, M11):
    """RMS Sampson distance of each contour's pixels ``P`` (float, the ``n_k[k]`` of contour k
    in turn) to its centred ellipse ``q^T M q = 1``, ``|d|`` capped at 1e6 (see
    :func:`_candidates_from`)."""
    grp = np.repeat(np.arange(len(n_k)), n_k)
    with np.errstate(all="ignore"):
        x = P[:, 0] - cu[grp]
        y = P[:, 1] - cv_[grp]
        mx = M00[grp] * x + M01[grp] * y
        my = M01[grp] * x + M11[grp] * y
        d = (x * mx + y * my - 1.0) / np.maximum(2 * np.sqrt(mx * mx + my * my), 1e-300)
        d = np.where(np.isfinite(d), np.minimum(np.abs(d), 1e6), 1e6)
        return np.sqrt(np.bincount(grp, d * d, len(n_k)) / n_k)


def _candidates_from(contours, hier, shape, params: EllipseParams, sign: int, grow: float):
    """Contours -> moment ellipses -> filters.

    Returns the candidates and the indices of the outer contours of a plausible length
    that did not become one (where the split pass looks)."""
    h, w = shape
    if not contours:
        return Ellipses.empty("no ink regions after thresholding"), []
    outer = hier[0][:, 3] < 0
    # a contour of an ellipse with semi-axes a >= b has ~ 4 * 0.9 * (a + b) >= 7 b pixels
    lmin = max(5, int(4 * params.min_axis_px))
    lmax = 2 * np.pi * params.axis_limit() * 1.5 + 8
    lens = np.fromiter((len(c) for c in contours), int, len(contours))
    plausible = outer & (lens >= lmin)
    keep = np.flatnonzero(plausible & (lens <= lmax))
    if len(keep) > params.max_candidates:
        keep = keep[np.argsort(-lens[keep], kind="stable")[: params.max_candidates]]
    accepted = np.zeros(len(contours), bool)

    def rejected():
        return list(np.flatnonzero(plausible & ~accepted))

    if len(keep) == 0:
        return Ellipses.empty("no contour of a plausible dot size"), rejected()
    n_k = lens[keep]
    Pi = np.concatenate([contours[i].reshape(-1, 2) for i in keep])
    # the compiled moments and residuals (runecal/_native/_contours.c) when available, else
    # numpy: the same sums in the same order, identical results
    mom = contour_sums.contour_moments(n_k, Pi) if Pi.dtype == np.int32 else None
    if mom is not None:
        m00, m10, m01, m20, m11, m02 = mom.T
    else:
        P = Pi.astype(float)
        m00, m10, m01, m20, m11, m02 = _contour_moments(P, np.repeat(np.arange(len(keep)), n_k),
                                                        len(keep))
    good = m00 > 0
    m00s = np.where(good, m00, 1.0)
    cu, cv_ = m10 / m00s, m01 / m00s
    # central second moments of the polygon region -> covariance of a filled ellipse
    # (covariance of a uniform ellipse with semi-axes a, b is diag(a^2, b^2) / 4)
    suu = m20 / m00s - cu * cu
    suv = m11 / m00s - cu * cv_
    svv = m02 / m00s - cv_ * cv_
    tr = suu + svv
    disc = np.sqrt(np.maximum(((suu - svv) / 2) ** 2 + suv ** 2, 0))
    l1, l2 = tr / 2 + disc, tr / 2 - disc
    good &= l2 > 0
    # the contour runs through the centres of the boundary pixels, half a pixel inside the
    # region's true boundary: add it back
    a = 2 * np.sqrt(np.maximum(l1, 0)) + 0.5 + grow
    b = 2 * np.sqrt(np.maximum(l2, 0)) + 0.5 + grow
    ang = 0.5 * np.arctan2(2 * suv, suu - svv)
    good &= (b >= params.min_axis_px) & (a <= params.axis_limit())
    good &= b >= params.min_axis_ratio * a
    # whole ellipse (plus the refinement band) inside the image
    ex = np.sqrt((a * np.cos(ang)) ** 2 + (b * np.sin(ang)) ** 2) + params.band_px + 2
    ey = np.sqrt((a * np.sin(ang)) ** 2 + (b * np.cos(ang)) ** 2) + params.band_px + 2
    good &= (cu - ex >= 0) & (cu + ex <= w - 1) & (cv_ - ey >= 0) & (cv_ + ey <= h - 1)
    # contour residual: RMS Sampson distance of the contour pixels (shifted outwards by the
    # half pixel added above, approximately, by comparing against the ellipse shrunk by 0.5):
    # in centred form, Q = x^T M x - 1, grad Q = 2 M x, M = Rot diag(1/a'^2, 1/b'^2) Rot^T
    ai, bi = np.maximum(a - 0.5, 0.25), np.maximum(b - 0.5, 0.25)
    c, s_ = np.cos(ang), np.sin(ang)
    with np.errstate(all="ignore"):
        M00 = c * c / ai ** 2 + s_ * s_ / bi ** 2
        M01 = c * s_ * (1 / ai ** 2 - 1 / bi ** 2)
        M11 = s_ * s_ / ai ** 2 + c * c / bi ** 2
    res = contour_sums.contour_residual(n_k, Pi, cu, cv_, M00, M01, M11) \
        if mom is not None else None
    if res is None:
        res = _contour_residual_numpy(P, n_k, cu, cv_, M00, M01, M11)
    sel = np.flatnonzero(good & (res <= params.max_contour_residual_px))
    accepted[keep[sel]] = True
    if len(sel) == 0:
        why = "no contour passed the size, axis-ratio and border filters" if not good.any() \
            else "no contour is elliptical within max_contour_residual_px"
        return Ellipses.empty(why), rejected()
    center = np.stack([cu[sel], cv_[sel]], -1)
    axes = np.stack([a[sel], b[sel]], -1)
    angle = ang[sel]
    C = conic_from_ellipse(center, axes, angle)
    angle = np.where(angle <= -np.pi / 2, angle + np.pi, angle)
    return (Ellipses(center=center, axes=axes, angle=angle, conic=C, residual=res[sel],
                     contrast=np.full(len(sel), np.nan), n_edge=n_k[sel],
                     polarity=np.full(len(sel), sign, int)), rejected())
