"""ctypes wrapper of the compiled contour sums of stage candidates (``runecal/_native/_contours.c``).

The kernel is the library :data:`~runecal._native.loader.CONTOURS`; the numpy code of
``runecal.detect.s02_candidates`` (``_contour_moments``, ``_contour_residual_numpy``) is the
reference, with the same sums in the same order (equal bit for bit). Both functions return None
(the caller then runs numpy) when the kernel is not available.
"""

from __future__ import annotations

import ctypes

import numpy as np

from .loader import CONTOURS

__all__ = ["contour_moments", "contour_residual"]

_VP, _I64 = ctypes.c_void_p, ctypes.c_int64


def _fn(name: str, argtypes):
    """The kernel's function ``name`` (all return int64), or None when it cannot run."""
    return CONTOURS.function(name, argtypes, ctypes.c_int64)


def _f64(a, shape):
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(shape))


def contour_moments(lens, pts):
    """``_contour_moments`` of the polygons of ``lens`` (n,) consecutive vertices of ``pts``
    ((P, 2) int32, concatenated cv2 contours): the six moments as an (n, 6) array, or None
    when the kernel cannot run."""
    fn = _fn("runecal_contours_moments", [_I64, _VP, _VP, _VP])
    if fn is None:
        return None
    lens = np.ascontiguousarray(lens, np.int64)
    pts = np.ascontiguousarray(pts, np.int32)
    out = np.empty((len(lens), 6))
    fn(len(lens), lens.ctypes.data, pts.ctypes.data, out.ctypes.data)
    return out


def contour_residual(lens, pts, cu, cv, M00, M01, M11):
    """The contour residual of ``s02_candidates._candidates_from`` (see the .c file), or None."""
    fn = _fn("runecal_contours_residual", [_I64] + [_VP] * 8)
    if fn is None:
        return None
    n = len(lens)
    lens = np.ascontiguousarray(lens, np.int64)
    pts = np.ascontiguousarray(pts, np.int32)
    a = [_f64(v, (n,)) for v in (cu, cv, M00, M01, M11)]
    out = np.empty(n)
    fn(n, lens.ctypes.data, pts.ctypes.data, *(v.ctypes.data for v in a), out.ctypes.data)
    return out
