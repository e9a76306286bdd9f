"""ctypes wrapper of the compiled edge-model kernel (``runecal/_native/_edgefit.c``).

The kernel computes exactly what ``runecal.detect.s04_edgemodel._fit_edge_model_numpy`` computes
(same algorithm and order of operations; results equal up to floating-point rounding); it is
the library :data:`~runecal._native.loader.EDGEFIT`. Here: the numpy <-> pointer marshalling
and the per-thread workspace. Nothing raises: :func:`fit_edge_model` returns None whenever
the kernel cannot run.
"""

from __future__ import annotations

import ctypes

import numpy as np

from .loader import EDGEFIT, Workspace

__all__ = ["fit_edge_model", "isa"]

#: Compiled copy to run: 0 the best the CPU has, 1 the baseline one, 2 at most AVX2 (tests
#: compare them).
_ISA = 0
#: Parameters per dot in the kernel's output ``th`` (its layout: centre 2, M 3, paper level,
#: step height, edge sigma, paper gradient 2).
_NP = 10
_VP, _I64, _DBL = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
_FIT_ARGS = [_I64, _I64, _VP, _VP, _VP, _VP, _VP, _VP, _VP, _VP, _I64, _DBL, _DBL, _I64, _I64,
             _VP, _VP, _I64]
_workspace = Workspace()


def isa() -> str | None:
    """The compiled copy in use (``'avx512'``, ``'avx2'`` or ``'baseline'``); None when the
    kernel is not available."""
    return EDGEFIT.isa(_ISA) if EDGEFIT.available() else None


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


def fit_edge_model(group, xy, value, n, center, axes, angle, polarity, pixel=None,
                   iterations: int = 3, sigma0: float = 0.8, tol_px: float = 1e-3, *,
                   robust_from: int, freeze_from: int):
    """``runecal.detect.s04_edgemodel.fit_edge_model`` by the compiled kernel.

    Same arguments and return values, plus the algorithm's iteration constants
    ``robust_from`` (first iteration with Huber weights) and ``freeze_from`` (first iteration
    after which a converged dot may stop), which the numpy reference defines. Returns None
    (the caller then runs the numpy version) when the kernel is not available or the input is
    outside what it handles: ``group`` not sorted or out of range, or, with the neighbour
    model, non-finite centres or axes.
    """
    fit = EDGEFIT.function("runecal_edgefit", _FIT_ARGS, _I64)
    worksize = EDGEFIT.function("runecal_edgefit_worksize", [_I64, _I64], _I64)
    if fit is None or worksize is None:
        return None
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
    work = _workspace.get(worksize(n, S))
    rc = fit(n, S, _addr(group), _addr(xy), _addr(value), _addr(center), _addr(axes),
             _addr(angle), _addr(pol), None if pixel is None else _addr(pixel), int(iterations),
             float(sigma0), float(tol_px), int(robust_from), int(freeze_from), _addr(work),
             _addr(out), _ISA)
    if rc != 0:
        return None
    th = out[:_NP * n].reshape(n, _NP)
    return (out[_NP * n:19 * n].reshape(n, 3, 3), out[19 * n:20 * n], th[:, 7],
            out[20 * n:21 * n], out[21 * n:].view(np.int64))
