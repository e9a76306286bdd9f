"""Optional compiled kernels (``setup.py`` builds them when a C compiler exists), by ctypes.

:func:`symbol` returns a ctypes function of a built extension module, or None when the module is
not built, cannot be loaded, or ``RUNECAL_NATIVE=0`` is set (read at every call, so tests can
switch it). Callers keep a numpy implementation for None. ``runecal.detect._native`` wraps the
edge-model kernel with its own ABI check; the small elementwise kernels use this.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os

__all__ = ["symbol"]

_cache: dict = {}


def symbol(module: str, name: str, argtypes: list, restype=ctypes.c_int):
    """``module``'s exported C function ``name`` with the given ctypes signature, or None."""
    if os.environ.get("RUNECAL_NATIVE", "").strip() == "0":
        return None
    key = (module, name)
    if key not in _cache:
        fn = None
        try:
            spec = importlib.util.find_spec(module)
            if spec is not None and spec.origin and os.path.isfile(spec.origin):
                fn = getattr(ctypes.CDLL(spec.origin), name)
                fn.argtypes = argtypes
                fn.restype = restype
        except Exception:  # noqa: BLE001 - any failure means "use numpy"
            fn = None
        _cache[key] = fn
    return _cache[key]
