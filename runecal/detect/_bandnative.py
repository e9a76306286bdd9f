"""ctypes binding of the compiled dual-conic kernel (``runecal/detect/_bandfit.c``).

The kernel is the optional extension module ``runecal.detect._bandfit`` (``setup.py``). It
computes what the numpy code of :mod:`runecal.detect.ellipses` computes, which is the reference:

- :func:`refine_pass`: one dual-conic pass of ``refine_ellipses_aligned`` for all conics,
  i.e. ``_band_samples_numpy`` (band pixels, Sampson distance, Scharr gradient) +
  ``_refine_core`` (gradient test, contrast, ``conics.fit_dual_conics``, sector residual,
  n_edge) + ``ellipse_from_conic`` of the fitted conics, one conic at a time;
- :func:`band_samples`: the band-pixel enumeration of ``_band_samples_numpy`` (same samples,
  same order, same values), plus the pixel values and the ellipses of the conics on request;
- :func:`ellipses`: ``normalize_conic`` + ``ellipse_from_conic``;
- :func:`contour_moments`, :func:`contour_residual`: stage 1's per-vertex sums.

Results equal numpy's up to floating-point rounding (see the .c file). Every function returns
None (the caller then runs numpy) when the kernel is not built, has another ABI version (a stale
build), ``RUNECAL_NATIVE=0`` is set (read at every call), or the image type is not handled
(uint8, float32 and float64 grey images are).
"""

from __future__ import annotations

import ctypes
import sys
import threading

import numpy as np

from .. import kernels

__all__ = ["available", "built", "load_error", "isa", "refine_pass", "band_samples", "ellipses",
           "contour_moments", "contour_residual"]

_MODULE = "runecal.detect._bandfit"
_ABI = 1
_VP, _I64, _DBL = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
_REFINE_ARGS = [_VP, _I64, _I64, _I64, _I64, _VP, _VP, _VP, _VP, _DBL, _DBL,
                _VP, _VP, _VP, _VP, _VP, _VP, _I64]
_ENUM_ARGS = [_VP, _I64, _I64, _I64, _I64, _VP, _DBL, _I64,
              _VP, _VP, _VP, _VP, _VP, _VP, _VP, _VP, _I64]
#: Compiled copy to run: 0 the best the CPU has, 1 the baseline one (tests compare them).
_ISA = 0
_DTYPES = {np.dtype(np.uint8): 1, np.dtype(np.float32): 4, np.dtype(np.float64): 8}
_abi_ok: bool | None = None
_error: str | None = None
_path: str | None = None
_lib = None


def _check_abi() -> bool:
    """Load the library once (whatever ``RUNECAL_NATIVE`` says) and check its ABI version."""
    global _abi_ok, _error, _path, _lib
    if _abi_ok is None:
        import importlib.util
        import os

        lib = None
        try:
            spec = importlib.util.find_spec(_MODULE)
            if spec is not None and spec.origin and os.path.isfile(spec.origin):
                _path = spec.origin
                lib = ctypes.CDLL(spec.origin)
        except (OSError, ImportError) as e:
            lib, _error = None, f"{type(e).__name__}: {e}"
        abi = None
        if lib is None:
            _error = _error or f"{_MODULE} is not built"
        else:
            try:
                fn = lib.runecal_bandfit_abi
                fn.argtypes, fn.restype = [], ctypes.c_int64
                abi = int(fn())
            except AttributeError:
                pass
            if abi != _ABI:
                _error = f"{_MODULE} has ABI {abi}, expected {_ABI} (rebuild it)"
        _abi_ok = lib is not None and abi == _ABI
        _lib = lib if _abi_ok else None
    return _abi_ok


def _library_path() -> str | None:
    """Path of the shared library found (None when not built)."""
    _check_abi()
    return _path


def isa(mode: int | None = None) -> str | None:
    """The compiled copy that ``mode`` (default the module's ``_ISA``: 0 the best for this CPU,
    1 the baseline) selects: ``'avx2-fma'`` or ``'baseline'``; None when not built."""
    if not _check_abi():
        return None
    fn = _lib.runecal_bandfit_isa
    fn.argtypes, fn.restype = [ctypes.c_int64], ctypes.c_int64
    return {1: "baseline", 2: "avx2-fma"}.get(int(fn(_ISA if mode is None else mode)), "?")


def built() -> bool:
    """Whether the kernel is built, loads and has the expected ABI (whatever
    ``RUNECAL_NATIVE`` says)."""
    return _check_abi()


def load_error() -> str | None:
    """Why the kernel is not built or not usable (None when it is)."""
    return None if _check_abi() else _error


def _fn(name: str, argtypes):
    if not _check_abi():
        return None
    return kernels.symbol(_MODULE, name, argtypes, restype=ctypes.c_int64)


def available() -> bool:
    """Whether the kernel is usable now (built, right ABI, not disabled by ``RUNECAL_NATIVE=0``)."""
    return _fn("runecal_bandfit_refine", _REFINE_ARGS) is not None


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
    """One dual-conic pass (``_band_samples`` + ``_refine_core`` + ``ellipse_from_conic``).

    Returns ``(total, conic (n,3,3), residual (n,), contrast (n,), n_edge (n,) int,
    center (n,2), axes (n,2))`` with ``total`` the number of box pixels (0 where
    ``_band_samples`` returns None, the other entries then None), or None when the kernel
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
    conic (``ellipse_from_conic``), as ``Ellipses.from_conics`` derives them; without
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


def contour_moments(lens, pts):
    """``_contour_moments`` of the polygons of ``lens`` (n,) consecutive vertices of ``pts``
    ((P, 2) int32, concatenated cv2 contours): the six moments as an (n, 6) array, or None
    when the kernel cannot run."""
    fn = _fn("runecal_bandfit_moments", [_I64, _VP, _VP, _VP])
    if fn is None:
        return None
    lens = np.ascontiguousarray(lens, np.int64)
    pts = np.ascontiguousarray(pts, np.int32)
    out = np.empty((len(lens), 6))
    fn(len(lens), lens.ctypes.data, pts.ctypes.data, out.ctypes.data)
    return out


def contour_residual(lens, pts, cu, cv, M00, M01, M11):
    """The contour residual of ``_candidates_from`` (see the .c file), or None."""
    fn = _fn("runecal_bandfit_contour_residual", [_I64] + [_VP] * 8)
    if fn is None:
        return None
    n = len(lens)
    lens = np.ascontiguousarray(lens, np.int64)
    pts = np.ascontiguousarray(pts, np.int32)
    a = [_f64(v, (n,)) for v in (cu, cv, M00, M01, M11)]
    out = np.empty(n)
    fn(n, lens.ctypes.data, pts.ctypes.data, *(v.ctypes.data for v in a), out.ctypes.data)
    return out


#: Largest workspace kept between calls (bytes); a larger one is allocated for the call only.
_KEEP_BYTES = 64 << 20
_tls = threading.local()


def _workspace(nbytes: int) -> np.ndarray:
    """A buffer of at least ``nbytes`` for the samples: this thread's cached one when nothing
    else references it any more (no view of an earlier result is alive: the views hold
    references to it), else a new one, which becomes the cached one. Reusing it spares the
    page faults of fresh memory (they cost more than the enumeration itself)."""
    buf = getattr(_tls, "buf", None)
    # 3 references when free: the thread-local slot, ``buf`` and getrefcount's argument
    if buf is not None and buf.nbytes >= nbytes and sys.getrefcount(buf) <= 3:
        return buf
    if nbytes > _KEEP_BYTES:
        return np.empty(nbytes, np.uint8)
    size = nbytes if buf is None else max(nbytes, buf.nbytes)
    buf = _tls.buf = np.empty(min(int(size * 1.25) + 4096, _KEEP_BYTES), np.uint8)
    return buf


def band_samples(gray, conic, band: float, value: bool = False, gradient: bool = True,
                 ellipse: bool = False, geometry: bool = True):
    """The samples of ``_band_samples_numpy`` by the kernel.

    Returns ``(samples, ell)``: ``samples`` is None when no conic has box pixels, else a dict
    with ``group (S,) intp, xy (S,2), index (S,) intp``, ``dist (S,), normal (S,2)`` (with
    ``geometry``), ``grad (S,2)`` (with ``gradient``) and ``value (S,) float`` (with
    ``value``); ``ell`` is None or (with ``ellipse``) ``(center (n,2), axes (n,2),
    angle (n,))`` of ``ellipse_from_conic(conic)``. None as a whole when the kernel cannot
    run (use numpy).

    The sample arrays are views of one buffer (see :func:`_workspace`), which is reused by a
    later call only once all of them are gone.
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
    work = _workspace(sum(step) + 64)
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
