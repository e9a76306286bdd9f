"""Build of the optional compiled kernels; all metadata is in pyproject.toml.

``runecal.detect._edgefit`` is the C kernel of ``runecal.detect.ellipses.fit_edge_model``
(loaded through ctypes by ``runecal/detect/_native.py``); ``runecal.detect._chordink`` the
kernel of ``runecal.detect.refine._chord_ink`` (loaded by ``refine._chord_lib``).
``runecal.detect._bandfit`` is the kernel of the stage-2 dual-conic pass of
``runecal.detect.ellipses`` (band pixels, Scharr gradients, dual-conic fit; loaded by
``runecal/detect/_bandnative.py``). They are
optional: without a C compiler the build skips them and the numpy implementations are used. No ``-march=native`` and no
``-ffast-math``: results must not depend on the build machine beyond rounding and the NaN
tests need IEEE semantics. ``-ffp-contract=off`` keeps ``a * b + c`` two roundings, as numpy
has it, on every target (GCC would contract it into an FMA where the ISA has one);
``-fno-math-errno`` and ``-fno-trapping-math`` change no result (errno and FP-exception flags
only) but let the compiler vectorise sqrt and the selects. The AVX2 / AVX-512 copies of the
kernel come from target attributes with run-time dispatch (see the .c file), not from flags.
"""

import os

from setuptools import Extension, setup

#: Flags of every kernel; the vectorised ones (edge model, band fit) add VECTOR_FLAGS.
BASE_FLAGS = ["-O3", "-ffp-contract=off"]
VECTOR_FLAGS = ["-fno-math-errno", "-fno-trapping-math"]


def kernel(name: str, vectorised: bool) -> Extension:
    """The optional extension ``runecal.detect.<name>`` built from ``runecal/detect/<name>.c``."""
    return Extension(f"runecal.detect.{name}", [f"runecal/detect/{name}.c"],
                     extra_compile_args=BASE_FLAGS + (VECTOR_FLAGS if vectorised else []),
                     libraries=["m"] if os.name == "posix" else [], optional=True)


setup(ext_modules=[kernel("_edgefit", True), kernel("_bandfit", True), kernel("_chordink", False)])
