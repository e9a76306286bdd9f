"""Build of the optional compiled kernels; all metadata is in pyproject.toml.

Each ``runecal/_native/_<name>.c`` becomes the extension module ``runecal._native._<name>``,
loaded through ctypes by ``runecal/_native/loader.py`` (which lists the Python owner of each);
``runecal/_native/*.h`` are their shared headers. They are optional: without a C compiler the
build skips them and the numpy implementations are used. No ``-march=native`` and no
``-ffast-math``: results must not depend on the build machine beyond rounding and the NaN
tests need IEEE semantics. ``-ffp-contract=off`` keeps ``a * b + c`` two roundings, as numpy
has it, on every target (GCC would contract it into an FMA where the ISA has one);
``-fno-math-errno`` and ``-fno-trapping-math`` change no result (errno and FP-exception flags
only) but let the compiler vectorise sqrt and the selects. The AVX2 / AVX-512 copies of the
edge-model and band-fit kernels come from target attributes with run-time dispatch (see those
.c files), not from flags.
"""

import glob
import os

from setuptools import Extension, setup

#: Flags of every kernel; the vectorised ones (VECTORISED) add VECTOR_FLAGS.
BASE_FLAGS = ["-O3", "-ffp-contract=off"]
VECTOR_FLAGS = ["-fno-math-errno", "-fno-trapping-math"]
#: Kernels built with VECTOR_FLAGS: the per-sample loops of the edge model and the band fit, the
#: per-vertex sums of the contours.
VECTORISED = ("_edgefit", "_bandfit", "_contours")
HEADERS = sorted(glob.glob("runecal/_native/*.h"))


def kernel(name: str) -> Extension:
    """The optional extension ``runecal._native.<name>`` built from ``runecal/_native/<name>.c``."""
    return Extension(f"runecal._native.{name}", [f"runecal/_native/{name}.c"], depends=HEADERS,
                     extra_compile_args=BASE_FLAGS + (VECTOR_FLAGS if name in VECTORISED else []),
                     libraries=["m"] if os.name == "posix" else [], optional=True)


setup(ext_modules=[kernel(os.path.basename(c)[:-2])
                   for c in sorted(glob.glob("runecal/_native/_*.c"))])
