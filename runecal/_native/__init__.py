"""runecal's optional compiled kernels: C files, their ctypes loader and wrappers.

One C file per owning Python module (``_<name>.c``, each naming its owner and the numpy
reference it must match), built by ``setup.py`` as the extension module
``runecal._native._<name>`` when a C compiler exists; :mod:`runecal._native.loader` loads
them all (ABI check, ``RUNECAL_NATIVE=0`` switch, ISA report, load errors, workspaces);
:mod:`~runecal._native.contours`, :mod:`~runecal._native.bandfit` and
:mod:`~runecal._native.edgefit` marshal the kernels of the detector's dot stages. Every
caller keeps its numpy implementation, the reference, for when a kernel is not available.
docs/architecture.md (Compiled kernels) has the overview.
"""
