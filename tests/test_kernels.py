"""The optional compiled kernels (setup.py) are all present when CI asks for them."""

import os

import pytest


def test_kernels_built_when_required():
    """CI sets RUNECAL_REQUIRE_NATIVE=1 to make a missing build an error, not a skip."""
    if os.environ.get("RUNECAL_REQUIRE_NATIVE") != "1":
        pytest.skip("RUNECAL_REQUIRE_NATIVE is not 1")
    from runecal import camera as C
    from runecal.detect import _bandnative, _native, centers, pipeline, refine, rings

    enabled = os.environ.get("RUNECAL_NATIVE") != "0"
    # runecal/detect/_edgefit.c (edge model) and _bandfit.c (stage 2): built, right ABI
    assert _native.built(), _native.load_error()
    assert not enabled or _native.available()
    assert _bandnative.built(), _bandnative.load_error()
    assert not enabled or _bandnative.available()
    # runecal/detect/_chordink.c (chord ink, distortion, centres, slots, normals)
    if enabled:
        assert refine._chord_lib() is not None
        assert C._distort_lib() is not None and C._undistort_lib() is not None
        assert centers._centres_lib() is not None and pipeline._in_image_lib() is not None
        assert rings._match_lib() is not None and rings._normals_lib() is not None
