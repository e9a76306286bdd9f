"""Chessboard detection: synthetic boards with known corners, and OpenCV's real stereo sample photos."""

import numpy as np
import pytest

from runecal.chessboard import (ChessboardParams, board_target, chessboard_observations, detect_chessboard,
                                detect_chessboard_files, parse_board, parse_square)
from runecal.errors import InputFileError
from runecal.testing import data_dir

DATA = data_dir() / "opencv-stereo-chessboard"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason="real chessboard photos not present")


def render_board(pattern, square_px, origin, size=(640, 480), flip=False, blur=1.0, rng=None, noise=2.0):
    """Fronto-parallel board rendered with 8x8 supersampling; returns image and true corners (OpenCV order).

    Square (i, j) (i, j counted from the top-left corner square) is black when i + j is even, as on
    runecal's printed boards. ``flip`` rotates the board by 180 degrees in the image.
    """
    import cv2

    cols, rows = pattern
    w, h = size
    ss = 8
    yy, xx = np.mgrid[0:h * ss, 0:w * ss]
    u = (xx + 0.5) / ss - 0.5
    v = (yy + 0.5) / ss - 0.5
    bu, bv = (u - origin[0]) / square_px, (v - origin[1]) / square_px
    if flip:  # 180 degrees about the board centre
        bu, bv = (cols + 1) - bu, (rows + 1) - bv
    inside = (bu >= 0) & (bu < cols + 1) & (bv >= 0) & (bv < rows + 1)
    black = inside & ((np.floor(bu) + np.floor(bv)) % 2 == 0)
    img = np.where(black, 30.0, 220.0).reshape(h, ss, w, ss).mean(axis=(1, 3))
    img = cv2.GaussianBlur(img, (0, 0), blur)
    if rng is not None:
        img = img + rng.normal(0, noise, img.shape)
    jj, ii = np.divmod(np.arange(cols * rows), cols)
    bu_c, bv_c = ii + 1.0, jj + 1.0
    if flip:
        bu_c, bv_c = (cols + 1) - bu_c, (rows + 1) - bv_c
    q = np.c_[origin[0] + bu_c * square_px, origin[1] + bv_c * square_px]
    return np.clip(img, 0, 255).astype(np.uint8), q


def test_parse_board_and_square():
    assert parse_board("9x6") == (9, 6)
    assert parse_board((7, 5)) == (7, 5)
    assert parse_square("25mm") == (25.0, "mm")
    assert parse_square("2.5cm") == (25.0, "mm")
    assert parse_square("1in") == (25.4, "mm")
    assert parse_square(None) == (1.0, "square")
    for bad in ("9", "9x", "1x6", "axb"):
        with pytest.raises(ValueError, match="board|chessboard"):
            parse_board(bad)
    for bad in ("-1mm", "0", "25furlongs", "mm"):
        with pytest.raises(ValueError, match="square"):
            parse_square(bad)


def test_board_target_order_matches_opencv():
    t = board_target("9x6", "25mm")
    assert t.corners_shape == (9, 6) and t.square == 25.0 and t.meta["square_unit"] == "mm"
    d = np.diff(t.corner_xyz[:, :2], axis=0)
    assert np.allclose(d[:8], [25.0, 0.0])  # along x first, row-major
    assert np.allclose(t.corner_xyz[9] - t.corner_xyz[0], [0.0, 25.0, 0.0])
    t1 = board_target("9x6")
    assert t1.square == 1.0 and t1.meta["square_unit"] == "square"
    # the same shape in either unit: origin at the outer corner of the top-left square, sheet = squares
    np.testing.assert_allclose(t1.corner_xyz * 25.0, t.corner_xyz, atol=1e-12)
    np.testing.assert_allclose(np.multiply(t1.sheet_size, 25.0), t.sheet_size)
    assert np.allclose(t.corner_xyz[0], [25.0, 25.0, 0.0]) and t.sheet_size == (250.0, 175.0)
    assert np.allclose(t.squares[0], [[0, 0], [0, 25], [25, 25], [25, 0]])


def test_default_detector_is_classic_with_spacing_window():
    img, q_true = render_board((9, 6), 40.0, (97.3, 71.8), rng=np.random.default_rng(3))
    det = detect_chessboard(img, "9x6")
    assert det.method == "classic" and det.subpix_window == 5  # min(5, floor(0.45 * 40))
    assert np.linalg.norm(det.corners - q_true, axis=1).max() < 0.2
    small, q_small = render_board((9, 6), 9.0, (197.3, 171.8), rng=np.random.default_rng(3))
    d2 = detect_chessboard(small, "9x6")
    assert d2.method == "classic"
    # 9 px squares: the window shrinks so that it never reaches the neighbouring corners
    assert 2 <= d2.subpix_window < 5 and d2.subpix_window <= 0.45 * 9.0


@pytest.mark.parametrize("flip", [False, True])
@pytest.mark.parametrize("method", ["sb", "classic"])
def test_synthetic_corners_and_canonical_order(method, flip):
    """Corners within 0.1 px of the truth, corner 0 next to the black corner square, either way up."""
    rng = np.random.default_rng(7)
    img, q_true = render_board((9, 6), 40.0, (97.3, 71.8), flip=flip, rng=rng)
    det = detect_chessboard(img, "9x6", ChessboardParams(method=method))
    assert det, det.reason
    assert det.method == method
    assert not det.order_ambiguous
    assert det.parity_contrast > 100  # 190 grey levels of contrast, blurred
    err = np.linalg.norm(det.corners - q_true, axis=1)
    # A wrong order or correspondence errs by >= one square (40 px). Sub-pixel accuracy is the
    # detectors' own: measured on such renders (blur 0.7-2 px, noise 1-2 grey levels, several
    # phases) cornerSubPix is within 0.13 px of the truth, SB with CALIB_CB_ACCURACY has 0.2-0.45 px
    # RMS error (a bias that depends on the sub-pixel phase; see reports/chessboard_real.md).
    bound = 0.2 if method == "classic" else 0.6
    assert err.max() < bound, err.max()
    assert np.array_equal(det.point_index, np.arange(54))


def test_symmetric_board_is_flagged_ambiguous():
    img, _ = render_board((8, 6), 40.0, (97.3, 71.8), rng=np.random.default_rng(1))
    det = detect_chessboard(img, (8, 6))
    assert det and det.order_ambiguous and not det.reversed


def test_nothing_found_is_falsy_with_reason():
    img = np.full((480, 640), 128, np.uint8)
    det = detect_chessboard(img, "9x6")
    assert not det and "no 9x6 chessboard" in det.reason
    assert det.corners.shape == (0, 2)


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="image must be"):
        detect_chessboard(np.zeros((4, 4, 2), np.uint8), "9x6")
    with pytest.raises(InputFileError, match="not found"):
        detect_chessboard_files([tmp_path / "missing.png"], "9x6")
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(InputFileError, match="cannot decode"):
        detect_chessboard_files([tmp_path / "junk.png"], "9x6")
    with pytest.raises(ValueError, match="method"):
        ChessboardParams(method="magic")


@needs_data
def test_real_photos_all_found_and_both_detectors_agree_on_order():
    files = sorted(DATA.glob("*.jpg"))
    assert len(files) == 26
    sb = detect_chessboard_files(files, "9x6", ChessboardParams(method="sb"), jobs=2)
    assert all(sb), [d.reason for d in sb if not d]
    assert {d.method for d in sb} == {"sb"}
    cl = detect_chessboard_files(files, "9x6")
    assert all(cl) and {d.method for d in cl} == {"classic"}
    for a, b in zip(sb, cl):
        # without canonical ordering SB and classic are reversed relative to each other on these photos;
        # with it, the same physical corners: differences are sub-pixel refinement differences only
        assert np.abs(a.corners - b.corners).max() < 2.0
        assert not a.order_ambiguous and a.parity_contrast > 100
    obs = chessboard_observations(sb)
    assert obs.n_views == 26 and obs.image_size == (640, 480) and obs.n_observations == 26 * 54
