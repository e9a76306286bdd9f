"""The one loader of runecal's optional compiled kernels (ctypes).

Each C file ``runecal/_native/_<name>.c`` is built by ``setup.py`` (when a C compiler exists) as
the method-less extension module ``runecal._native._<name>``; a :class:`Library` finds that
shared library, loads it once (thread-safe), checks its ABI version (``runecal_<name>_abi()``,
so that a stale build is not called with another signature) and hands out its C functions
with their ctypes signatures. The libraries, one per owning Python module:

========== ================ ==================================================================
library    C file           kernel of
========== ================ ==================================================================
EDGEFIT    ``_edgefit.c``   the edge model (wrapper ``edgefit.py``)
BANDFIT    ``_bandfit.c``   the dual-conic pass (wrapper ``bandfit.py``)
CONTOURS   ``_contours.c``  the candidates' contour sums (wrapper ``contours.py``)
CAMERA     ``_camera.c``    ``runecal.camera`` (distortion and its inverse)
CHORDINK   ``_chordink.c``  the calibration loop's dot fit (``runecal.loop.refine``)
CENTERS    ``_centers.c``   the dot-centre chain
INIMAGE    ``_inimage.c``   the slot readability test
DOTINDEX   ``_dotindex.c``  the grid dot index and slot association
NORMALS    ``_normals.c``   the plane normals of circle cones
========== ================ ==================================================================

Each C file's header comment names its Python owner and the numpy reference it matches.

``RUNECAL_NATIVE=0`` in the environment disables them all; it is read at every call, so tests
can switch it. Nothing here raises: a library that is not built, does not load or has another
ABI version makes :meth:`Library.function` return None, and the caller runs its numpy
reference; :meth:`Library.load_error` says why.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import sys
import threading

import numpy as np

__all__ = ["Library", "Workspace", "LIBRARIES", "EDGEFIT", "BANDFIT", "CONTOURS", "CAMERA",
           "CHORDINK", "CENTERS", "INIMAGE", "DOTINDEX", "NORMALS", "enabled"]


def enabled() -> bool:
    """Whether the compiled kernels may run (``RUNECAL_NATIVE`` is not ``0``; read now)."""
    return os.environ.get("RUNECAL_NATIVE", "").strip() != "0"


class Library:
    """One compiled kernel library, ``runecal._native.<module>``, loaded through ctypes.

    Parameters
    ----------
    module : str
        Extension module name inside ``runecal._native`` (``"_camera"``); the library exports
        ``runecal_<module without the underscore>_abi()``.
    abi : int
        ABI version the Python side is written for (the C file's ``*_ABI_VERSION``).
    isa_names : dict of int to str, optional
        Names of the compiled copies that ``runecal_<name>_isa(mode)`` returns, for libraries
        with run-time ISA dispatch; without it the library has one (baseline) copy.
    """

    def __init__(self, module: str, abi: int, isa_names: dict[int, str] | None = None):
        self.module = module
        self.abi = int(abi)
        self.isa_names = isa_names
        self._prefix = "runecal_" + module.lstrip("_")
        self._lock = threading.Lock()
        self._loaded = False
        self._lib: ctypes.CDLL | None = None
        self._path: str | None = None
        self._error: str | None = None
        self._functions: dict = {}

    def __repr__(self) -> str:
        return f"Library(runecal._native.{self.module}, abi={self.abi})"

    def _load(self) -> ctypes.CDLL | None:
        """The loaded library (None when unusable), loading it on the first call."""
        if not self._loaded:
            with self._lock:
                if not self._loaded:
                    self._lib, self._path, self._error = _open(f"runecal._native.{self.module}",
                                                               self._prefix, self.abi)
                    self._loaded = True
        return self._lib

    def built(self) -> bool:
        """Whether the library is built, loads and has the expected ABI (whatever
        ``RUNECAL_NATIVE`` says)."""
        return self._load() is not None

    def available(self) -> bool:
        """Whether the library is built and not disabled by ``RUNECAL_NATIVE=0``."""
        return enabled() and self.built()

    def load_error(self) -> str | None:
        """Why the library is not usable (not built, does not load, stale ABI); None when it
        is."""
        self._load()
        return self._error

    def library_path(self) -> str | None:
        """Path of the shared library found (None when it is not built)."""
        self._load()
        return self._path

    def function(self, name: str, argtypes: list, restype=ctypes.c_int):
        """The exported C function ``name`` with the given ctypes signature, or None when the
        library is not available (see :meth:`available`) or lacks ``name``."""
        if not enabled():
            return None
        key = (name, tuple(argtypes), restype)
        fn = self._functions.get(key, _MISSING)
        if fn is _MISSING:
            lib = self._load()
            fn = None
            if lib is not None:
                try:
                    fn = lib[name]  # a new function object: its signature is this key's only
                    fn.argtypes, fn.restype = list(argtypes), restype
                except AttributeError:
                    fn = None
            self._functions[key] = fn
        return fn

    def isa(self, mode: int = 0) -> str | None:
        """Name of the compiled copy that dispatch ``mode`` selects on this CPU (0 the best
        the CPU has, 1 the baseline one, 2 at most AVX2 where the library has such a copy);
        ``'baseline'`` for a library without ISA dispatch; None when not built."""
        lib = self._load()
        if lib is None:
            return None
        if self.isa_names is None:
            return "baseline"
        fn = lib[self._prefix + "_isa"]
        fn.argtypes, fn.restype = [ctypes.c_int64], ctypes.c_int64
        return self.isa_names.get(int(fn(int(mode))), "?")


_MISSING = object()


def _open(module: str, prefix: str, abi: int):
    """``(CDLL or None, path or None, error or None)`` of extension module ``module``."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError) as e:
        return None, None, f"{type(e).__name__}: {e}"
    if spec is None or not spec.origin or not os.path.isfile(spec.origin):
        return None, None, f"{module} is not built"
    path = spec.origin
    try:
        lib = ctypes.CDLL(path)
        fn = lib[prefix + "_abi"]
        fn.argtypes, fn.restype = [], ctypes.c_int64
        found = int(fn())
    except (OSError, AttributeError) as e:
        return None, path, f"{type(e).__name__}: {e}"
    if found != abi:
        return None, path, f"{module} has ABI {found}, expected {abi} (rebuild it)"
    return lib, path, None


class Workspace:
    """Per-thread scratch buffers for kernels that need work memory (the kernels run without
    the GIL, so each thread has its own).

    A thread's buffer is kept between calls, so that its pages stay mapped (faulting fresh
    memory in costs more than some kernels' work), and reused once nothing else references it
    any more: results that are views of it stay valid.

    Parameters
    ----------
    keep_bytes : int, default 64 MiB
        Largest buffer kept between calls; a larger one is allocated for the call only.
    """

    def __init__(self, keep_bytes: int = 64 << 20):
        self.keep_bytes = int(keep_bytes)
        self._tls = threading.local()

    def get(self, nbytes: int) -> np.ndarray:
        """A uint8 buffer of at least ``nbytes``: this thread's kept one when it is large
        enough and free, else a new one (kept in its place when at most ``keep_bytes``, with
        a quarter more room)."""
        buf = getattr(self._tls, "buf", None)
        # 3 references when free: the thread-local slot, ``buf`` and getrefcount's argument
        if buf is not None and buf.nbytes >= nbytes and sys.getrefcount(buf) <= 3:
            return buf
        if nbytes > self.keep_bytes:
            return np.empty(nbytes, np.uint8)
        size = nbytes if buf is None else max(nbytes, buf.nbytes)
        buf = self._tls.buf = np.empty(min(int(size * 1.25) + 4096, self.keep_bytes), np.uint8)
        return buf


#: The edge model (wrapper: runecal/_native/edgefit.py).
EDGEFIT = Library("_edgefit", abi=4, isa_names={1: "baseline", 2: "avx2", 3: "avx512"})
#: The dual-conic pass (wrapper: runecal/_native/bandfit.py).
BANDFIT = Library("_bandfit", abi=2, isa_names={1: "baseline", 2: "avx2-fma"})
#: The candidates' contour moments and residuals (wrapper: runecal/_native/contours.py).
CONTOURS = Library("_contours", abi=1)
#: ``runecal.camera``'s distortion and its Newton inverse.
CAMERA = Library("_camera", abi=1)
#: The calibration loop's chord-ink forward model.
CHORDINK = Library("_chordink", abi=2)
#: The dot-centre chain (ellipse -> undistorted conic -> circle centre -> distorted pixel).
CENTERS = Library("_centers", abi=1)
#: The slot readability test (the whole dot inside the image).
INIMAGE = Library("_inimage", abi=1)
#: The grid nearest-dot index and the slot association over it.
DOTINDEX = Library("_dotindex", abi=1)
#: The plane normals of circle cones.
NORMALS = Library("_normals", abi=1)
#: Every compiled kernel library (one per C file of runecal/_native/).
LIBRARIES = (EDGEFIT, BANDFIT, CONTOURS, CAMERA, CHORDINK, CENTERS, INIMAGE, DOTINDEX, NORMALS)
