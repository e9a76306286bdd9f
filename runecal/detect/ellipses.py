"""The dot stages chained: ``candidates`` -> ``dualconic`` -> ``edgemodel`` (timed together as
``ellipses`` in :attr:`runecal.detect.pipeline.ImageDetections.timings_ms`).

:func:`find_ellipses` runs them on a whole image: stage ``candidates``
(:mod:`runecal.detect.s02_candidates`), then the sub-pixel fits, ``dualconic``
(:mod:`runecal.detect.s03_dualconic`, ``refine_iterations`` passes) and ``edgemodel``
(:mod:`runecal.detect.s04_edgemodel`, with ``model_fit``); candidates whose sub-pixel fit fails
are kept with their stage-``candidates`` ellipse under the conditions of
``EllipseParams.keep_unrefined``. :func:`refine_ellipses` and :func:`refine_ellipses_aligned` run
the sub-pixel fits on given ellipses.

Pixel coordinates follow docs/conventions.md. Symbols: ``N`` candidates.

References
----------
.. [1] F. Bergamasco et al., "An Accurate and Robust Artificial Marker based on Cyclic Codes",
   IEEE PAMI 38(12), 2016, sec. 2.1 (dot candidates).
.. [2] J.-N. Ouellet, P. Hebert, "Precise ellipse estimation without contour point extraction",
   Machine Vision and Applications 21(1), 2009.
"""

from __future__ import annotations

import numpy as np

from .conics import ellipse_perimeter
from .dots import EllipseParams, Ellipses
from .s01_image import gray_native
from .s02_candidates import find_candidates
from .s03_dualconic import band_samples, ellipse_of, refine_dual_conic
from .s04_edgemodel import refine_edge_model

__all__ = ["find_ellipses", "refine_ellipses", "refine_ellipses_aligned"]


def refine_ellipses(image, ellipses: Ellipses, params: EllipseParams = EllipseParams()) -> Ellipses:
    """Stages ``dualconic`` and ``edgemodel`` (with ``params.model_fit``): sub-pixel ellipses.

    Parameters
    ----------
    image : (H, W) or (H, W, 3|4) array
        The image the candidates came from (any type accepted by
        :func:`runecal.detect.s01_image.as_gray`).
    ellipses : Ellipses
        Initial ellipses (stage ``candidates``, or any approximate ones: centre within ~1 px, axes within
        ~1 px, so that the true edge lies in the band).
    params : EllipseParams

    Returns
    -------
    Ellipses
        The refined candidates that passed the sub-pixel filters (``max_residual_px``,
        ``min_contrast``, size, axis ratio, ``max_center_shift_px``), in input order. Use
        :func:`refine_ellipses_aligned` to keep one row per input.
    """
    out, ok = refine_ellipses_aligned(image, ellipses, params)
    res = out.subset(ok)
    if not res:
        return Ellipses.empty(f"no candidate survived refinement ({len(ellipses)} tried)")
    return res


def refine_ellipses_aligned(image, ellipses: Ellipses, params: EllipseParams = EllipseParams()):
    """:func:`refine_ellipses` keeping one row per input.

    Returns
    -------
    refined : Ellipses
        Length N (same as ``ellipses``); rows that failed hold NaN geometry.
    ok : (N,) bool
        Rows that passed the sub-pixel filters.
    """
    if not isinstance(ellipses, Ellipses):
        raise TypeError(f"ellipses must be an Ellipses, got {type(ellipses).__name__}")
    if not isinstance(params, EllipseParams):
        raise TypeError(f"params must be an EllipseParams, got {type(params).__name__}")
    gray = gray_native(image, params.max_image_pixels)
    n = len(ellipses)
    if n == 0:
        return ellipses, np.zeros(0, bool)
    center0 = ellipses.center
    C, residual, contrast, n_edge, alive = refine_dual_conic(gray, ellipses, params)
    if params.model_fit:
        refine_edge_model(gray, C, alive, residual, contrast, n_edge, ellipses.polarity, params)
    Cn, cn, ax, an = ellipse_of(np.where(alive[:, None, None], C, np.nan))
    out = Ellipses(center=cn, axes=ax, angle=an, conic=Cn, residual=residual,
                   contrast=contrast, n_edge=n_edge, polarity=ellipses.polarity)
    a, b = out.axes[:, 0], out.axes[:, 1]
    shift = np.linalg.norm(out.center - center0, axis=1)
    with np.errstate(invalid="ignore"):
        ok = alive & np.isfinite(a) & np.isfinite(residual)
        ok &= (b >= params.min_axis_px) & (a <= params.axis_limit())
        ok &= b >= params.min_axis_ratio * a
        ok &= residual <= params.max_residual_px
        ok &= contrast >= params.min_contrast
        ok &= shift <= np.maximum(params.max_center_shift_px, 0.25 * b)
    return out, ok


def find_ellipses(image, params: EllipseParams = EllipseParams()) -> Ellipses:
    """Stages ``candidates``, ``dualconic`` and ``edgemodel``: dot candidates as (sub-pixel) ellipses.

    Parameters
    ----------
    image : (H, W) uint8/uint16/float grey, or (H, W, 3|4) BGR(A) colour
        See :func:`runecal.detect.s01_image.as_gray` for the accepted types and scaling.
    params : EllipseParams

    Returns
    -------
    Ellipses
        The candidates (refined if ``params.refine``); empty and falsy, with a reason, when the
        image holds nothing dot-like (including an empty or constant image).

    Raises
    ------
    ValueError
        If ``image`` is not an image array.
    TypeError
        If ``params`` is not an :class:`EllipseParams`.
    """
    if not isinstance(params, EllipseParams):
        raise TypeError(f"params must be an EllipseParams, got {type(params).__name__}")
    gray = gray_native(image, params.max_image_pixels)
    if gray.size == 0:
        return Ellipses.empty("empty image")
    if min(gray.shape) < 8:
        return Ellipses.empty(f"image too small ({gray.shape[1]}x{gray.shape[0]})")
    cand = find_candidates(gray, params)
    if not cand:
        return cand
    if not params.refine:
        # contrast from the band gradients, no fit
        smp = band_samples(gray, cand.conic, params.band_px)
        if smp is not None:
            grp, xy, grad, _, normal = smp
            g = (grad * normal).sum(1) * cand.polarity[grp]
            con = np.bincount(grp, g, len(cand)) / ellipse_perimeter(cand.axes)
            cand = Ellipses(center=cand.center, axes=cand.axes, angle=cand.angle,
                            conic=cand.conic, residual=cand.residual, contrast=con,
                            n_edge=cand.n_edge, polarity=cand.polarity)
        res = cand.subset(cand.contrast >= params.min_contrast)
        return res if res else Ellipses.empty("no candidate with min_contrast")
    if not params.keep_unrefined:
        return refine_ellipses(gray, cand, params)
    out, ok = refine_ellipses_aligned(gray, cand, params)
    keep = ok.copy()
    fb = np.flatnonzero(~ok)
    residual, contrast = out.residual.copy(), out.contrast.copy()
    if len(fb):
        # candidates the sub-pixel fit failed on: their stage-candidates ellipse, with a residual
        # that fails max_residual_px (see EllipseParams.keep_unrefined) and the band-gradient
        # contrast of the stage-candidates edge (min_contrast still applies)
        sub = cand.subset(fb)
        smp = band_samples(gray, sub.conic, params.band_px)
        if smp is not None:
            grp, _, grad, _, normal = smp
            g = (grad * normal).sum(1) * sub.polarity[grp]
            con = np.bincount(grp, g, len(sub)) / ellipse_perimeter(sub.axes)
            floor = 2.0 * params.max_residual_px
            r2 = out.residual[fb]
            with np.errstate(invalid="ignore"):
                residual[fb] = np.where(np.isfinite(r2), np.maximum(r2, floor), floor)
            contrast[fb] = con
            # clutter (noise, texture) reaches min_contrast too: an unrefined dot must show a
            # real edge, 3 min_contrast and a fifth of the refined dots' median step
            ref = out.contrast[ok]
            need = max(3.0 * params.min_contrast, 0.2 * float(np.median(ref))) \
                if len(ref) else np.inf
            keep[fb] = con >= need
    use = ok[:, None]
    res = Ellipses(center=np.where(use, out.center, cand.center),
                   axes=np.where(use, out.axes, cand.axes),
                   angle=np.where(ok, out.angle, cand.angle),
                   conic=np.where(ok[:, None, None], out.conic, cand.conic),
                   residual=residual, contrast=contrast,
                   n_edge=np.where(ok, out.n_edge, cand.n_edge),
                   polarity=cand.polarity).subset(keep)
    if not res:
        return Ellipses.empty(f"no candidate survived refinement ({len(cand)} tried)")
    return res
