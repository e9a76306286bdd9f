"""The chessboard path on OpenCV's real stereo sample photos: runecal's calibration machinery.

Expected ranges: plain OpenCV (findChessboardCorners + cornerSubPix 5 px half-window +
calibrateCamera, opencv5) gives per-point RMS 0.195 px (left) / 0.207 px (right) and fx 532.8 /
537.5 px on these photos (command in reports/chessboard_real.md); the README's 0.41 / 0.46 px
come from an 11 px half-window that reaches the neighbouring corners. Our calibration of the
same corners must land in the same place: RMS within 0.15-0.30 px, fx within 3 sigma-ish of
OpenCV's (sigma_fx ~ 0.45 px; tolerance 2 px also covers the different rejection).
"""

import numpy as np
import pytest

from runecal.testing import data_dir

DATA = data_dir() / "opencv-stereo-chessboard"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="real chessboard photos not present")


@pytest.mark.parametrize("side,fx_cv", [("left", 532.8), ("right", 537.5)])
def test_mono_real(side, fx_cv, tmp_path):
    from runecal.camera import read_camera
    from runecal.chessboard.detect import ChessboardParams
    from runecal.workflows.chessboard import run_chessboard

    files = sorted(str(p) for p in DATA.glob(f"{side}*.jpg"))
    out = run_chessboard(files, "9x6", None, str(tmp_path / "cam.yaml"),
                         det_params=ChessboardParams(method="classic"))
    r = out.result
    assert sum(bool(d) for d in out.detections) == 13
    assert 0.15 < r.rms_per_point_px < 0.30
    assert abs(r.rms_per_coordinate_px * np.sqrt(2) - r.rms_per_point_px) < 1e-12
    assert abs(r.camera.fx - fx_cv) < 2.0
    assert 0 < r.sigma["fx"] < 2.0
    cam = read_camera(tmp_path / "cam.yaml")
    assert np.allclose(cam.K, r.camera.K) and cam.extra["sigma_fx"] == pytest.approx(r.sigma["fx"])
    assert (tmp_path / "cam.cameramodel").is_file()
    assert "1 square" in out.notes[0]


def test_stereo_real_does_not_depend_on_the_unit(tmp_path):
    """The same pairs and intrinsics with and without --square; lengths scale by the square."""
    import cv2

    from runecal.workflows.chessboard import run_chessboard_stereo

    L = sorted(str(p) for p in DATA.glob("left*.jpg"))
    R = sorted(str(p) for p in DATA.glob("right*.jpg"))
    out = run_chessboard_stereo(L, R, "9x6", None, str(tmp_path / "rig.yaml"), report=str(tmp_path / "rep"))
    mm = run_chessboard_stereo(L, R, "9x6", "25mm", None)
    res, res_mm = out.result, mm.result
    assert res and len(out.pairs) == 13
    assert res.pair_used.sum() == res_mm.pair_used.sum() == 13
    np.testing.assert_allclose(res.rig.camera_left.K, res_mm.rig.camera_left.K, rtol=1e-7)
    np.testing.assert_allclose(res.rig.rt_right_left[3:] * 25.0, res_mm.rig.rt_right_left[3:], rtol=1e-6)
    assert 0.1 < res.rms_per_point_px < 0.5
    # README: almost purely horizontal baseline of about 3.3 squares
    t = res.rig.rt_right_left[3:]
    assert 3.2 < np.linalg.norm(t) < 3.45 and abs(t[0]) / np.linalg.norm(t) > 0.99
    # no key named *_mm holds squares; the stereo report is runecal stereo's
    text = (tmp_path / "rig.yaml").read_text()
    assert "_mm:" not in text and "length_unit: squares" in text
    fs = cv2.FileStorage(str(tmp_path / "rig.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("baseline_squares").real() == pytest.approx(np.linalg.norm(t))
    fs.release()
    assert (tmp_path / "rep" / "rectified_pair.png").is_file() and (tmp_path / "rep" / "per_pair.png").is_file()
    assert '_mm"' not in (tmp_path / "rep" / "report.json").read_text()
    # one mrcal model per camera whose extrinsics give the rig's transform
    import mrcal

    ml = mrcal.cameramodel(str(tmp_path / "rig_mrcal" / "left.cameramodel"))
    mr = mrcal.cameramodel(str(tmp_path / "rig_mrcal" / "right.cameramodel"))
    assert np.linalg.norm(mrcal.compose_rt(mr.rt_cam_ref(), mrcal.invert_rt(ml.rt_cam_ref()))[3:]) == \
        pytest.approx(np.linalg.norm(t))
