"""compare: a model against itself, and against known focal changes (derivation in runecal.compare.core)."""

import numpy as np
import pytest

from runecal.camera import Camera, write_camera
from runecal.compare import (CompareParams, compare_sessions, load_session, session_from_camera, summary_text,
                             write_report)
from runecal.errors import CameraFileError

F = 1000.0
SIZE = (1280, 960)
CENTER = np.array([(SIZE[0] - 1) / 2, (SIZE[1] - 1) / 2])
R_MAX = float(np.hypot(*CENTER))
# mrcal's rotation fit stops within ~1e-5 rad of the optimum (observed 3e-6): a residual
# rotation d moves a pixel at radius r by about f d (1 + (r / f)^2) -> floor at the corners:
FIT_FLOOR = F * 1e-5 * (1 + (R_MAX / F) ** 2)


def cam(fx=F, fy=F, c=CENTER, dist=(-0.1, 0.05, 0.0005, -0.0003, 0.0), **extra):
    K = np.array([[fx, 0, c[0]], [0, fy, c[1]], [0, 0, 1.0]])
    return Camera(K=K, dist=np.array(dist), size=SIZE, name="t", extra=extra)


def test_model_against_itself_is_zero():
    a = session_from_camera(cam(), "A")
    c = compare_sessions(a, a)
    assert c.pdiff.rotation_deg < np.degrees(1e-5)
    assert c.pdiff.diff.max() < FIT_FLOOR
    c0 = compare_sessions(a, a, CompareParams(intrinsics_only=True))
    assert c0.pdiff.diff.max() < 1e-6  # unproject/project round trip only
    assert all(r.diff == 0 for r in c.rows)


@pytest.mark.parametrize("e", [1e-3, 1e-2, -5e-3])
def test_focal_scale_centred_principal_point(e):
    """fx, fy * (1 + e) moves q to c + (1 + e)(q - c): |diff| = |e| r, no rotation can absorb it."""
    a = session_from_camera(cam(), "A")
    b = session_from_camera(cam(fx=F * (1 + e), fy=F * (1 + e)), "B")
    c = compare_sessions(a, b)
    r = np.linalg.norm(c.pdiff.q - CENTER, axis=-1)
    assert np.abs(c.pdiff.diff - abs(e) * r).max() < FIT_FLOOR
    assert c.pdiff.rotation_deg < np.degrees(1e-5)
    row = {x.name: x for x in c.rows}
    assert row["fx"].diff == pytest.approx(F * e)


def test_focal_scale_offset_principal_point():
    """Principal point c off the focus centre o by d: the fitted rotation absorbs the mean shift e (o - c).

    To first order in the rotation w ~ e d / f a pinhole pixel moves by f w (1 + x^2) (+ f w x y), so
    after the fit diff = e |q - o| up to e |d| (r_o / f)^2 (times ~1; 1.5 allowed) plus the fit floor.
    """
    e = 1e-3
    c_pp = CENTER + np.array([20.5, -9.5])
    a = session_from_camera(cam(c=c_pp), "A")
    b = session_from_camera(cam(fx=F * (1 + e), fy=F * (1 + e), c=c_pp), "B")
    c = compare_sessions(a, b)
    r_o = np.linalg.norm(c.pdiff.q - CENTER, axis=-1)
    bound = 1.5 * e * np.linalg.norm(c_pp - CENTER) * (r_o / F) ** 2 + FIT_FLOOR
    assert np.all(np.abs(c.pdiff.diff - e * r_o) < bound)
    # the rotation needed: about e |d| / f rad
    assert c.pdiff.rotation_deg == pytest.approx(np.degrees(e * np.linalg.norm(c_pp - CENTER) / F), rel=0.1)
    st = c.pdiff.stats("focus")
    assert st["max"] < e * c.pdiff.focus_radius_px + 0.02


def test_sigmas_from_yaml_and_difference_in_sigmas(tmp_path):
    ka = cam(sigma_fx=0.3, sigma_fy=0.4, rms_per_point_px=0.2)
    kb = cam(fx=F + 1.0, sigma_fx=0.4, rms_per_coordinate_px=0.1)
    write_camera(tmp_path / "a.yaml", ka)
    write_camera(tmp_path / "b.yaml", kb)
    a, b = load_session(tmp_path / "a.yaml"), load_session(tmp_path / "b.yaml")
    assert a.sigma == {"fx": 0.3, "fy": 0.4}
    assert a.rms_per_coordinate_px == pytest.approx(0.2 / np.sqrt(2))
    assert b.rms_per_point_px == pytest.approx(0.1 * np.sqrt(2))
    c = compare_sessions(a, b)
    row = {x.name: x for x in c.rows}
    assert row["fx"].diff_sigmas == pytest.approx(1.0 / 0.5)  # 1 px over sqrt(0.3^2 + 0.4^2)
    assert row["fx"].sigma_basis == "both" and row["fy"].sigma_basis == "A only"
    assert np.isnan(row["cx"].diff_sigmas) and row["cx"].sigma_basis == "none"
    assert not c.unc_a and "not available" in c.unc_a.reason
    text = summary_text(c)
    assert "not available" in text and "per point" in text and "160.0 px" in text
    page = write_report(c, tmp_path / "rep")
    assert page.is_file()
    for f in ("projection_diff.png", "uncertainty.png", "compare.json"):
        assert (tmp_path / "rep" / f).is_file()


def test_different_lens_models_and_errors(tmp_path):
    a = session_from_camera(cam(), "A")
    b = session_from_camera(cam(dist=(-0.1, 0.05, 0.0005, -0.0003, 0.0, 0.0, 0.0, 0.0)), "B")
    c = compare_sessions(a, b)
    assert "lens models differ" in c.rows_note and len(c.rows) == 12
    assert c.pdiff.diff.max() < FIT_FLOOR  # same projection: extra coefficients are 0
    small = Camera(K=np.array([[500.0, 0, 319.5], [0, 500, 239.5], [0, 0, 1]]), dist=np.zeros(5), size=(640, 480))
    with pytest.raises(ValueError, match="image sizes"):
        compare_sessions(a, session_from_camera(small, "S"))
    with pytest.raises(CameraFileError, match="not found"):
        load_session(tmp_path / "nope.yaml")
    (tmp_path / "bad.cameramodel").write_text("garbage {")
    with pytest.raises(CameraFileError, match="cannot read"):
        load_session(tmp_path / "bad.cameramodel")
