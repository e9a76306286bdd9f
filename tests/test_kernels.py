"""The optional compiled kernels (setup.py) are all present when CI asks for them."""

import glob
import os

import pytest

import runecal._native
from runecal._native.loader import LIBRARIES


def test_every_c_file_is_a_library():
    """Each runecal/_native/_<name>.c (what setup.py builds) is one library of the loader."""
    here = os.path.dirname(runecal._native.__file__)
    c_files = {os.path.basename(c)[:-2] for c in glob.glob(os.path.join(here, "_*.c"))}
    assert c_files == {lib.module for lib in LIBRARIES}


def test_kernels_built_when_required():
    """CI sets RUNECAL_REQUIRE_NATIVE=1 to make a missing build an error, not a skip."""
    if os.environ.get("RUNECAL_REQUIRE_NATIVE") != "1":
        pytest.skip("RUNECAL_REQUIRE_NATIVE is not 1")
    from runecal import camera as C
    from runecal.detect import conics, s06_planes, s07_rings, s11_centers
    from runecal.loop import refine

    enabled = os.environ.get("RUNECAL_NATIVE") != "0"
    # every library of runecal/_native/: built, right ABI
    for lib in LIBRARIES:
        assert lib.built(), lib.load_error()
        assert not enabled or lib.available()
    # and every caller finds its functions
    if enabled:
        assert refine._chord_lib() is not None
        assert C._distort_lib() is not None and C._undistort_lib() is not None
        assert s11_centers._centres_lib() is not None and s07_rings._in_image_lib() is not None
        assert s06_planes._match_lib() is not None and conics._normals_lib() is not None
