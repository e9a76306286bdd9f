"""ctypes wrapper of the compiled contour sums and threshold images of stage candidates
(``runecal/_native/_contours.c``).

The kernel is the library :data:`~runecal._native.loader.CONTOURS`; the numpy code of
``runecal.detect.s02_candidates`` (``_contour_moments``, ``_contour_residual_numpy``;
``_level_image`` with ``cv2.compare``) is the reference, with the same sums in the same order and
OpenCV's fixed-point upscale (equal bit for bit). The functions return None (the caller then runs
numpy and OpenCV) when the kernel is not available.
"""

from __future__ import annotations

import ctypes

import numpy as np

from .loader import CONTOURS

__all__ = ["contour_moments", "contour_residual", "live_tiles", "local_range", "threshold"]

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


def threshold(hi, lo, lut, live_above: int, sign: int, gray, boxes, out, origin=(0, 0), mask=None):
    """Ink of the level image in ``boxes`` (full-resolution ``(u0, v0, u1, v1)``, end
    exclusive) of an even-sized uint8 image ``gray`` (H, W): 255 where ``gray`` is below
    (``sign > 0``) or above the level image upscaled 2x bilinearly (as ``cv2.resize``), else 0,
    written into ``out`` (uint8, its element [0, 0] the image pixel ``origin = (u, v)``;
    left as it is outside the boxes), and 0 where ``mask`` (``out``'s shape) is 0.

    ``hi``, ``lo`` (H / 2, W / 2) uint8: the local maximum and minimum; ``lut`` (256,) uint8: the
    level's step for each range; ``live_above``: the range must exceed it (255: never). Returns
    ``out``, or None when the kernel cannot run."""
    fn = _fn("runecal_contours_threshold", [_I64, _I64, _VP, _VP, _VP, _I64, _I64, _VP, _I64, _VP, _VP,
                                            _I64, _I64, _I64, _VP, _I64])
    if fn is None:
        return None
    h, w = gray.shape
    u8 = [np.ascontiguousarray(a, np.uint8) for a in (hi, lo, lut, gray)]
    if u8[0].shape != (h // 2, w // 2) or u8[1].shape != u8[0].shape or u8[2].shape != (256,):
        raise ValueError("hi and lo must be (H / 2, W / 2) and lut (256,)")
    if out.dtype != np.uint8 or out.ndim != 2 or out.strides[1] != 1:
        raise ValueError("out must be a uint8 image with contiguous rows")
    if mask is not None and (mask.dtype != np.uint8 or mask.shape != out.shape or mask.strides[1] != 1):
        raise ValueError("mask must be a uint8 array of out's shape with contiguous rows")
    b = np.ascontiguousarray(np.asarray(boxes, np.int64).reshape(-1, 4))
    if len(b) and (b[:, 0].min() < origin[0] or b[:, 1].min() < origin[1]
                   or (b[:, 2] - origin[0]).max() > out.shape[1] or (b[:, 3] - origin[1]).max() > out.shape[0]):
        raise ValueError("boxes must lie inside out")
    r = fn(h, w, *(a.ctypes.data for a in u8[:3]), int(live_above), int(sign), u8[3].ctypes.data, len(b),
           b.ctypes.data, out.ctypes.data, int(origin[0]), int(origin[1]), out.strides[0],
           None if mask is None else mask.ctypes.data, 0 if mask is None else mask.strides[0])
    if r != 0:
        raise ValueError(f"threshold kernel refused its arguments ({r}): an even-sized image and boxes inside it")
    return out


def local_range(gray, k: int):
    """``(hi, lo)`` of an even-sized uint8 image ``gray`` (H, W): the maximum and minimum over a
    ``k`` x ``k`` window (``k`` odd; as ``cv2.dilate`` / ``cv2.erode`` with a rectangle) of its
    2x area downscale (as ``cv2.resize`` with ``INTER_AREA``), both (H / 2, W / 2) uint8; None
    when the kernel cannot run."""
    fn = _fn("runecal_contours_local_range", [_I64, _I64, _VP, _I64, _VP, _VP])
    if fn is None:
        return None
    g = np.ascontiguousarray(gray, np.uint8)
    h, w = g.shape
    out = [np.empty((h // 2, w // 2), np.uint8) for _ in range(2)]
    r = fn(h, w, g.ctypes.data, int(k), *(a.ctypes.data for a in out))
    if r != 0:
        raise ValueError(f"local range kernel refused its arguments ({r}): an even-sized image and an odd window")
    return tuple(out)


def live_tiles(hi, lo, live_above: int, tile: int):
    """(ny, nx) bool: the tiles of ``tile`` x ``tile`` pixels of the (H, W) uint8 local range
    ``hi``, ``lo`` (``ny = ceil(H / tile)``, ``nx = ceil(W / tile)``) that hold a pixel whose range
    exceeds ``live_above``, or a neighbour of one (3 x 3, as ``cv2.dilate``); None when the kernel
    cannot run."""
    fn = _fn("runecal_contours_live_tiles", [_I64, _I64, _VP, _VP, _I64, _I64, _I64, _I64, _VP])
    if fn is None:
        return None
    hi, lo = (np.ascontiguousarray(a, np.uint8) for a in (hi, lo))
    if hi.shape != lo.shape or hi.ndim != 2:
        raise ValueError("hi and lo must be images of one shape")
    h, w = hi.shape
    ny, nx = -(-h // tile), -(-w // tile)
    occ = np.empty((ny, nx), np.uint8)
    r = fn(h, w, hi.ctypes.data, lo.ctypes.data, int(live_above), int(tile), ny, nx, occ.ctypes.data)
    if r != 0:
        raise ValueError(f"live tiles kernel refused its arguments ({r})")
    return occ.view(bool)
