/* The extension-module shell shared by the kernel libraries of runecal/_native/.
 *
 * Every kernel library is built by setup.py as a Python extension module so that setuptools
 * compiles, names and places it like any other (runecal/_native/_<name>.*.so, in place with
 * `pip install -e`); runecal/_native/loader.py then loads it with ctypes and calls its
 * exported C functions directly. The module itself has no methods: importing it does nothing.
 * Define RUNECAL_NO_PYTHON to compile a kernel as plain C (without Python.h).
 */
#ifndef RUNECAL_NATIVE_MODULE_H
#define RUNECAL_NATIVE_MODULE_H

#ifndef RUNECAL_NO_PYTHON
#define PY_SSIZE_T_CLEAN
#include <Python.h>

/* The method-less extension module `name` (e.g. _camera: PyInit__camera) with docstring doc. */
#define RUNECAL_KERNEL_MODULE(name, doc)                                                       \
    static struct PyModuleDef name##_module = {PyModuleDef_HEAD_INIT, #name, doc, -1,         \
                                               NULL, NULL, NULL, NULL, NULL};                 \
    PyMODINIT_FUNC PyInit_##name(void) { return PyModule_Create(&name##_module); }
#else
#define RUNECAL_KERNEL_MODULE(name, doc)
#endif

#endif
