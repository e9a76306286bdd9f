"""SheetDeformation: the map from designed to physical board points."""

import numpy as np
import pytest

from runecal.targets.deform import SheetDeformation, height_terms


def test_height_terms_exclude_pose_gauge():
    assert height_terms(1) == ()
    assert height_terms(2) == ((2, 0), (1, 1), (0, 2))
    assert len(height_terms(4)) == 3 + 4 + 5


def test_bowed_sheet_geometry():
    d = SheetDeformation.bowed((297.0, 210.0), bow_x=2.0, bow_y=0.5, scale_x=1.001, scale_y=0.999)
    p = d.apply(np.array([[0.0, 105.0, 0.0], [148.5, 105.0, 0.0], [297.0, 0.0, 0.0]]))
    np.testing.assert_allclose(p[:, 0], [0.0, 148.5 * 1.001, 297.0 * 1.001])
    np.testing.assert_allclose(p[:, 1], [105.0 * 0.999, 105.0 * 0.999, 0.0])
    # the middle is bow_x nearer the camera (-z) than the left/right edge midpoints
    assert p[1, 2] - p[0, 2] == pytest.approx(2.0)
    assert d.bow_mm() == (2.0, 0.5)


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(3)
    d = SheetDeformation((297.0, 210.0), height=tuple(zip(height_terms(3), rng.normal(0, 1, 7))))
    xy = rng.uniform(0, 200, (20, 2))
    e = 1e-5
    gx = (d.heights(xy + [e, 0]) - d.heights(xy - [e, 0])) / (2 * e)
    gy = (d.heights(xy + [0, e]) - d.heights(xy - [0, e])) / (2 * e)
    np.testing.assert_allclose(d.height_gradient(xy), np.c_[gx, gy], atol=1e-8)


def test_round_trip_and_validation():
    d = SheetDeformation.bowed((210.0, 297.0), bow_x=1.0, twist=0.3, scale_x=1.002)
    assert SheetDeformation.from_dict(d.to_dict()) == d
    assert SheetDeformation((297, 210)).is_flat
    with pytest.raises(ValueError):
        SheetDeformation((297, 210), height=(((1, 0), 1.0),))
    with pytest.raises(ValueError):
        SheetDeformation((297, 210), scale_x=float("nan"))
    with pytest.raises(ValueError):
        SheetDeformation.from_dict({"scale_x": 1.0})
