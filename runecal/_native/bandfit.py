"""ctypes wrapper of the compiled dual-conic kernel (``runecal/_native/_bandfit.c``).

The kernel is the library :data:`~runecal._native.loader.BANDFIT`. It computes what the numpy
code of :mod:`runecal.detect.s03_dualconic` computes, which is the reference:

- :func:`refine_pass`: one dual-conic pass of ``refine_dual_conic`` for all conics,
  i.e. ``_band_samples_numpy`` (band pixels, Sampson distance, Scharr gradient) +
  ``dual_conic_pass`` (gradient test, contrast, ``conics.fit_dual_conics``, sector residual,
  n_edge) + ``ellipse_from_conic`` of the fitted conics, one conic at a time;
- :func:`band_samples`: the band-pixel enumeration of ``_band_samples_numpy`` (same samples,
  same order, same values), plus the pixel values and the ellipses of the conics on request;
- :func:`ellipses`: ``normalize_conic`` + ``ellipse_from_conic``.

Results equal numpy's up to floating-point rounding (see the .c file). Every function returns
None (the caller then runs numpy) when the kernel is not available (see
:class:`~runecal._native.loader.Library`) or the image type is not handled (uint8, float32 and
float64 grey images are).
"""

from __future__ import annotations

import ctypes

import numpy as np

from .loader import BANDFIT, Workspace

__all__ = ["isa", "refine_pass", "band_samples", "ellipses"]

_VP, _I64, _DBL = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
_REFINE_ARGS = [_VP, _I64, _I64, _I64, _I64, _VP, _VP, _VP, _VP, _DBL, _DBL,
                _VP, _VP, _VP, _VP, _VP, _VP, _I64]
_ENUM_ARGS = [_VP, _I64, _I64, _I64, _I64, _VP, _DBL, _I64,
              _VP, _VP, _VP, _VP, _VP, _VP, _VP, _VP, _I64]
#: Compiled copy to run: 0 the best the CPU has, 1 the baseline one (tests compare them).
_ISA = 0
_DTYPES = {np.dtype(np.uint8): 1, np.dtype(np.float32): 4, np.dtype(np.float64): 8}
#: The sample buffers of :func:`band_samples` (views of it are returned).
_workspace = Workspace()


def isa() -> str | None:
    """The compiled copy in use (``'avx2-fma'`` or ``'baseline'``); None when the kernel is
    not available."""
    return BANDFIT.isa(_ISA) if BANDFIT.available() else None


def _fn(name: str, argtypes):
    """The kernel's function ``name`` (all return int64), or None when it cannot run."""
    return BANDFIT.function(name, argtypes, ctypes.c_int64)


def _image(gray):
    code = _DTYPES.get(gray.dtype) if isinstance(gray, np.ndarray) and gray.ndim == 2 else None
    if code is None:
        return None
    return np.ascontiguousarray(gray), code


def _prepare(name: str, argtypes, gray, conic):
    """``(fn, image, dtype code, n, conic (n, 3, 3) float64)`` for a kernel call on ``gray``,
    or None when the kernel cannot run (not built, disabled, or an image type it does not
    handle)."""
    fn = _fn(name, argtypes)
    im = _image(gray) if fn is not None else None
    if im is None:
        return None
    n = len(conic)
    return fn, im[0], im[1], n, _f64(conic, (n, 3, 3))


def _f64(a, shape):
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(shape))


def refine_pass(gray, conic, center, axes, polarity, band: float, cos_max: float):
    """One dual-conic pass (``_band_samples_numpy`` + ``dual_conic_pass`` + ``ellipse_from_conic``).

    Returns ``(total, conic (n,3,3), residual (n,), contrast (n,), n_edge (n,) int,
    center (n,2), axes (n,2))`` with ``total`` the number of box pixels (0 where
    ``_band_samples_numpy`` returns None, the other entries then None), or None when the kernel
    cannot run (use numpy).
    """
    prep = _prepare("runecal_bandfit_refine", _REFINE_ARGS, gray, conic)
    if prep is None:
        return None
    fn, img, code, n, conic = prep
    center = _f64(center, (n, 2))
    axes = _f64(axes, (n, 2))
    pol = _f64(polarity, (n,))
    out = np.empty(n * 14)
    C, ctr, ax = out[:9 * n], out[9 * n:11 * n], out[11 * n:13 * n]
    res = np.empty(n)
    con = out[13 * n:]
    ne = np.zeros(n, np.int64)
    h, w = img.shape
    rc = fn(img.ctypes.data, code, h, w, n, conic.ctypes.data, center.ctypes.data,
            axes.ctypes.data, pol.ctypes.data, float(band), float(cos_max), C.ctypes.data,
            ctr.ctypes.data, ax.ctypes.data, res.ctypes.data, con.ctypes.data, ne.ctypes.data,
            _ISA)
    if rc < 0:
        return None
    if rc == 0:
        return 0, None, None, None, None, None, None
    return (int(rc), C.reshape(n, 3, 3), res, con, ne.astype(np.intp, copy=False),
            ctr.reshape(n, 2), ax.reshape(n, 2))


def ellipses(conic, normalize: bool = True):
    """``(normalize_conic(conic), center, axes, angle)`` with the ellipse of the normalised
    conic (``ellipse_from_conic``), as ``ellipse_of`` (and ``Ellipses.from_conics``) derive them; without
    ``normalize`` ``(None, center, axes, angle)`` of ``ellipse_from_conic(conic)``. None when
    the kernel cannot run."""
    fn = _fn("runecal_bandfit_ellipses", [_I64, _VP, _VP, _VP])
    if fn is None:
        return None
    n = len(conic)
    conic = _f64(conic, (n, 3, 3))
    Cn = np.empty((n, 3, 3)) if normalize else None
    ell = np.empty((n, 5))
    fn(n, conic.ctypes.data, Cn.ctypes.data if normalize else None, ell.ctypes.data)
    return Cn, ell[:, 0:2], ell[:, 2:4], ell[:, 4]


def band_samples(gray, conic, band: float, value: bool = False, gradient: bool = True,
                 ellipse: bool = False, geometry: bool = True):
    """The samples of ``_band_samples_numpy`` by the kernel.

    Returns ``(samples, ell)``: ``samples`` is None when no conic has box pixels, else a dict
    with ``group (S,) intp, xy (S,2), index (S,) intp``, ``dist (S,), normal (S,2)`` (with
    ``geometry``), ``grad (S,2)`` (with ``gradient``) and ``value (S,) float`` (with
    ``value``); ``ell`` is None or (with ``ellipse``) ``(center (n,2), axes (n,2),
    angle (n,))`` of ``ellipse_from_conic(conic)``. None as a whole when the kernel cannot
    run (use numpy).

    The sample arrays are views of one per-thread buffer (a
    :class:`~runecal._native.loader.Workspace`), which a later call reuses only once all of
    them are gone.
    """
    prep = _prepare("runecal_bandfit_enum", _ENUM_ARGS, gray, conic)
    if prep is None:
        return None
    fn, img, code, n, conic = prep
    h, w = img.shape
    ellbuf = np.empty((n, 5)) if ellipse else None
    ell_p = ellbuf.ctypes.data if ellipse else None
    bound = fn(img.ctypes.data, code, h, w, n, conic.ctypes.data, float(band), -1,
               None, None, None, None, None, None, None, ell_p, _ISA)
    if bound < 0:
        return None
    ell = (ellbuf[:, 0:2], ellbuf[:, 2:4], ellbuf[:, 4]) if ellipse else None
    if bound == 0:
        return None, ell
    # buffers for the upper bound, carved from the workspace
    names = ["group", "xy", "index"] + (["value"] if value else []) + \
        (["grad"] if gradient else []) + (["dist", "normal"] if geometry else [])
    width = {"group": 1, "xy": 2, "index": 1, "value": 1, "grad": 2, "dist": 1, "normal": 2}
    step = [(8 * width[k] * bound + 63) & ~63 for k in names]
    work = _workspace.get(sum(step) + 64)
    base = (-work.ctypes.data) % 64
    arrs = {}
    for k, st in zip(names, step):
        dt = np.int64 if k in ("group", "index") else np.float64
        a = work[base:base + 8 * width[k] * bound].view(dt)
        arrs[k] = a.reshape(bound, 2) if width[k] == 2 else a
        base += st

    def ptr(k):
        return arrs[k].ctypes.data if k in arrs else None

    S = fn(img.ctypes.data, code, h, w, n, conic.ctypes.data, float(band), bound,
           ptr("group"), ptr("xy"), ptr("index"), ptr("value"), ptr("grad"), ptr("dist"),
           ptr("normal"), None, _ISA)
    if S < 0:
        return None
    del work
    out = {}
    for k, a in arrs.items():
        a = a[:S]
        out[k] = a.view(np.intp) if k in ("group", "index") else a
    return out, ell
