"""runecal.render.look_at_pose and the scenes of runecal.testing built on it."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import R_from_r, transform_points
from runecal.render import look_at_pose, tilt_rotation
from runecal.testing.rigs import bridged_poses, grid_points, stereo_board_poses


@pytest.mark.parametrize("tilt, axis, roll", [(0.0, 0.0, 0.0), (0.5, 0.3, 0.0), (1.1, 2.0, -2.5), (0.2, -1.0, 3.0)])
def test_look_at_pose_puts_the_board_point_at_the_camera_point(tilt, axis, roll):
    c_cam, c_board = np.array([12.0, -30.0, 450.0]), np.array([80.0, 55.0])
    rt = look_at_pose(c_cam, c_board, tilt, axis, roll)
    np.testing.assert_allclose(transform_points(rt, np.array([[*c_board, 0.0]]))[0], c_cam, atol=1e-9)
    R = R_from_r(rt[:3])
    np.testing.assert_allclose(R, tilt_rotation(tilt, axis, roll), atol=1e-12)
    # the tilt is the angle between the board normal and the optical axis
    assert np.degrees(np.arccos(np.clip(R[2, 2], -1, 1))) == pytest.approx(np.degrees(tilt), abs=1e-7)
    # the tilt axis lies in the image plane at angle ``axis``: it is the rotation's fixed in-plane direction
    a = np.array([np.cos(axis), np.sin(axis), 0.0])
    np.testing.assert_allclose(tilt_rotation(tilt, axis) @ a, a, atol=1e-12)


def test_look_at_pose_ignores_the_z_of_a_3d_board_point():
    np.testing.assert_array_equal(look_at_pose((0, 0, 300.0), (10.0, 20.0, 0.0), 0.3, 0.1, 0.2),
                                  look_at_pose((0, 0, 300.0), (10.0, 20.0), 0.3, 0.1, 0.2))


def test_rig_poses_face_the_cameras():
    pts = grid_points()
    for poses in (stereo_board_poses(20, np.random.default_rng(0), pts),
                  bridged_poses(10, np.random.default_rng(1), pts)[0]):
        for rt in poses:
            pc = transform_points(rt, pts)
            assert np.all(pc[:, 2] > 300)
            assert R_from_r(rt[:3])[2, 2] > np.cos(np.radians(41))
