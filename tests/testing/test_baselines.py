"""runecal.testing.baselines: plain OpenCV calibrations recover an exact camera and rig."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import Camera, compose_rt
from runecal.render import look_at_pose
from runecal.testing.baselines import opencv_calibrate, opencv_chessboard_corners, opencv_stereo_calibrate
from runecal.testing.metrics import intrinsics6, param_errors6

CAM = Camera(K=np.array([[800.0, 0, 321.0], [0, 805.0, 238.0], [0, 0, 1]]), dist=np.array([-0.1, 0.02, 0, 0, 0]),
             size=(640, 480))


def _grid():
    jj, ii = np.divmod(np.arange(9 * 6), 9)
    return np.c_[ii * 20.0, jj * 20.0, np.zeros(54)]


def _poses():
    return [look_at_pose((-10.0 + 10 * k, 5.0, 400.0 + 20 * k), (80.0, 50.0), np.radians(tilt), k * 1.1)
            for k, tilt in enumerate([10, 25, 35, 40, 20, 30])]


def test_intrinsics6_and_opencv_calibrate_recover_an_exact_camera():
    np.testing.assert_allclose(intrinsics6(CAM), [800, 805, 321, 238, -0.1, 0.02])
    pts = _grid()
    qs = [CAM.project_board(rt, pts) for rt in _poses()]
    cal = opencv_calibrate([pts] * len(qs), qs, CAM.size)
    assert cal and cal.reason == "" and cal.n_views == 6 and cal.rms_per_point_px < 1e-3
    assert cal.camera.extra["rms_per_point_px"] == cal.rms_per_point_px
    np.testing.assert_allclose(intrinsics6(cal.camera)[:4], intrinsics6(CAM)[:4], atol=1e-2)
    assert param_errors6(cal.camera, CAM)["k1"] == pytest.approx(0.0, abs=1e-4)
    few = opencv_calibrate([pts], qs[:1], CAM.size)
    assert not few and few.camera is None and "views" in few.reason


def test_opencv_stereo_calibrate_recovers_an_exact_rig():
    pts = _grid()
    rt_rl = np.r_[0.01, -0.05, 0.002, -120.0, 1.0, 2.0]
    right = CAM.replace(K=CAM.K + np.diag([6.0, 4.0, 0.0]))
    ql = [CAM.project_board(rt, pts) for rt in _poses()]
    qr = [right.project_board(compose_rt(rt_rl, rt), pts) for rt in _poses()]
    qr[2] = None  # the right camera missed one view: the pair is not used
    st = opencv_stereo_calibrate(pts, ql, qr, CAM.size, right.size)
    assert st.pairs == [0, 1, 3, 4, 5] and st.dropped_pairs == [] and st.rms_per_point_px < 1e-3
    np.testing.assert_allclose(st.rt_right_left, rt_rl, atol=1e-3)
    np.testing.assert_allclose(st.camera_right.K, right.K, atol=1e-2)


def test_opencv_chessboard_corners_finds_a_rendered_board():
    from runecal.render import Look, render_view
    from runecal.targets.layout import chessboard

    board = chessboard(inner=(9, 6), square=20.0, sheet="A4")
    cam = CAM.replace(dist=np.zeros(5))
    rt = look_at_pose((0.0, 0.0, 600.0), np.array(board.sheet_size) / 2, np.radians(20), np.radians(30))
    img, truth = render_view(board, cam, rt, Look(noise_sigma=1.0), np.random.default_rng(0))
    for method in ("sb", "classic"):
        c = opencv_chessboard_corners(img, board.corners_shape, method)
        assert c is not None and c.shape == (54, 1, 2) and c.dtype == np.float32
        e = np.linalg.norm(c.reshape(-1, 2) - truth.corner_xy, axis=1)
        e_rev = np.linalg.norm(c.reshape(-1, 2)[::-1] - truth.corner_xy, axis=1)
        assert min(e.max(), e_rev.max()) < 0.3
    assert opencv_chessboard_corners(np.full_like(img, 128), board.corners_shape) is None
    with pytest.raises(ValueError):
        opencv_chessboard_corners(img, board.corners_shape, "nope")
