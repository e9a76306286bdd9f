"""ctypes binding of the compiled edge-model kernel (``runecal/detect/_edgefit.c``).

The kernel is built as the extension module ``runecal.detect._edgefit`` (``setup.py``,
optional: without a C compiler it is simply missing) and called through ctypes; it computes
exactly what :func:`runecal.detect.s04_edgemodel._fit_edge_model_numpy` computes (same algorithm and
order of operations; results equal up to floating-point rounding).

``RUNECAL_NATIVE=0`` in the environment disables it (read at every call, so tests can switch
it). Nothing here raises at import: a missing or unloadable library makes :func:`available`
return False.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import threading

import numpy as np

__all__ = ["available", "built", "fit_edge_model_native", "isa", "isa_of", "library_path",
           "load_error"]

_ABI = 4
#: Compiled copy to run: 0 the best the CPU has, 1 the baseline one, 2 at most AVX2 (tests
#: compare them).
_ISA = 0
_lib = None
_worksize = None
_isa_of = None
_path: str | None = None
_tls = threading.local()  # per-thread workspace (the kernel runs without the GIL)
_error: str | None = None
_loaded = False
_load_lock = threading.Lock()


def _load():
    global _loaded
    with _load_lock:
        if not _loaded:
            _load_locked()
            _loaded = True


def _load_locked():
    global _lib, _worksize, _isa_of, _path, _error
    try:
        spec = importlib.util.find_spec("runecal.detect._edgefit")
        if spec is None or not spec.origin or not os.path.isfile(spec.origin):
            _error = "runecal.detect._edgefit is not built"
            return
        lib = ctypes.CDLL(spec.origin)
        _path = spec.origin
        abi = lib.runecal_edgefit_abi
        abi.argtypes = []
        abi.restype = ctypes.c_int64
        if abi() != _ABI:
            _error = f"runecal.detect._edgefit has ABI {abi()}, expected {_ABI} (rebuild it)"
            return
        ws = lib.runecal_edgefit_worksize
        ws.argtypes = [ctypes.c_int64, ctypes.c_int64]
        ws.restype = ctypes.c_int64
        fn = lib.runecal_edgefit
        vp, i64 = ctypes.c_void_p, ctypes.c_int64
        fn.argtypes = [i64, i64, vp, vp, vp, vp, vp, vp, vp, vp, i64, ctypes.c_double,
                       ctypes.c_double, i64, i64, vp, vp, i64]
        fn.restype = ctypes.c_int64
        isa = lib.runecal_edgefit_isa
        isa.argtypes = [ctypes.c_int64]
        isa.restype = ctypes.c_int64
        _worksize, _isa_of, _lib = ws, isa, fn
    except Exception as e:  # noqa: BLE001 - any failure means "not available"
        _lib = None
        _error = f"{type(e).__name__}: {e}"


def built() -> bool:
    """Whether the compiled kernel is built and loads (whatever ``RUNECAL_NATIVE`` says)."""
    if not _loaded:
        _load()
    return _lib is not None


def available() -> bool:
    """Whether the compiled kernel is loaded and not disabled by ``RUNECAL_NATIVE=0``."""
    if os.environ.get("RUNECAL_NATIVE", "").strip() == "0":
        return False
    return built()


def isa_of(mode: int = 0) -> str | None:
    """The compiled copy that ``mode`` (0 the best for this CPU, 1 baseline, 2 at most AVX2)
    selects: ``'avx512'``, ``'avx2'`` or ``'baseline'``; None when the kernel is not built."""
    if not built():
        return None
    return {1: "baseline", 2: "avx2", 3: "avx512"}.get(int(_isa_of(mode)), "?")


def isa() -> str | None:
    """The compiled copy in use (see :func:`isa_of`); None when not available."""
    return isa_of(_ISA) if available() else None


def library_path() -> str | None:
    """Path of the loaded shared library (None when not built)."""
    built()
    return _path if _lib is not None else None


def load_error() -> str | None:
    """Why the kernel is not built or does not load (None when it loads)."""
    built()
    return _error


#: Largest workspace kept between calls (bytes); a larger one is allocated for the call only.
_KEEP_BYTES = 64 << 20


def _workspace(nbytes: int) -> np.ndarray:
    """This thread's workspace of at least ``nbytes`` (kept between calls, so that its pages
    stay mapped: faulting them in again costs ~0.1 ms per image)."""
    buf = getattr(_tls, "buf", None)
    if buf is not None and buf.nbytes >= nbytes:
        return buf
    if nbytes > _KEEP_BYTES:
        return np.empty(nbytes, np.uint8)
    buf = _tls.buf = np.empty(min(int(nbytes * 1.25) + 4096, _KEEP_BYTES), np.uint8)
    return buf


def _f64(a, shape):
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(shape))


_from_buffer, _addressof = ctypes.c_char.from_buffer, ctypes.addressof


def _addr(a: np.ndarray) -> int:
    """Address of a C-contiguous array's data (the buffer protocol is 4x faster than
    ``a.ctypes.data``, which it falls back to for read-only or empty arrays)."""
    try:
        return _addressof(_from_buffer(a))
    except (TypeError, ValueError, BufferError):
        return a.ctypes.data


def fit_edge_model_native(group, xy, value, n, center, axes, angle, polarity, pixel=None,
                          iterations: int = 3, sigma0: float = 0.8, tol_px: float = 1e-3):
    """:func:`runecal.detect.s04_edgemodel.fit_edge_model` by the compiled kernel.

    Same arguments and return values. Returns None (the caller then runs the numpy version)
    when the kernel is not available or the input is outside what it handles: ``group`` not
    sorted or out of range, or, with the neighbour model, non-finite centres or axes.
    """
    if not available():
        return None
    from .s04_edgemodel import FREEZE_FROM as _FREEZE_FROM, N_UNKNOWNS as _NP, ROBUST_FROM as _ROBUST_FROM

    try:
        group = np.ascontiguousarray(np.asarray(group).astype(np.int64, copy=False).reshape(-1))
        S = len(group)
        n = int(n)
        xy = _f64(xy, (S, 2))
        value = _f64(value, (S,))
        center = _f64(center, (n, 2))
        axes = _f64(axes, (n, 2))
        angle = _f64(angle, (n,))
        pol = _f64(polarity, (n,))
        if pixel is not None:
            pixel = np.ascontiguousarray(np.asarray(pixel).astype(np.int64, copy=False).reshape(S))
            if n > 1 and not (np.isfinite(center).all() and np.isfinite(axes).all()):
                return None
    except (ValueError, TypeError):
        return None
    out = np.empty(22 * n)  # th (n, 10), conic (n, 3, 3), contrast, residual, n_used (int64)
    work = _workspace(_worksize(n, S))
    rc = _lib(n, S, _addr(group), _addr(xy), _addr(value), _addr(center), _addr(axes),
              _addr(angle), _addr(pol), None if pixel is None else _addr(pixel), int(iterations),
              float(sigma0), float(tol_px), _ROBUST_FROM, _FREEZE_FROM, _addr(work), _addr(out),
              _ISA)
    if rc != 0:
        return None
    th = out[:10 * n].reshape(n, _NP)
    return (out[10 * n:19 * n].reshape(n, 3, 3), out[19 * n:20 * n], th[:, 7],
            out[20 * n:21 * n], out[21 * n:].view(np.int64))
