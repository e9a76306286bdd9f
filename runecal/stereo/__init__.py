"""Stereo rigs: pair observations, joint rigid-rig solve (the two-camera case of runecal.rig), rectification, rig files.

Stages
------
1. :mod:`.observations` -- :class:`RigObservations`: per pair, the dots each camera saw
   (every dot seen by either camera), and :func:`pair_paths` to pair image files.
2. :mod:`.solve` -- :func:`calibrate_rig`: one board pose per pair plus the rigid left -> right
   transform, intrinsics free or fixed, k-sigma rejection of dots and pairs, covariance and the
   sigmas of the baseline and of the relative rotation.
3. :mod:`.geometry` -- rectification (``cv2.stereoRectify``), epipolar error, triangulation.
4. :mod:`.rig` -- :class:`Rig`, ``rig.yaml`` (OpenCV FileStorage), ROS / Kalibr exports.
5. :mod:`.results` -- the ``rig.yaml`` evidence fields and the printed summary of a result.

The ``runecal stereo`` workflow is :mod:`runecal.workflows.stereo`.

Conventions: ``rt_right_left`` maps left-camera coordinates to the right camera
(``p_right = R p_left + t``; OpenCV ``stereoCalibrate``'s ``R, T``); board poses
``rt_left_board`` are board -> left camera; mm, radians, pixels.
"""

from .geometry import (Rectification, RectifyParams, compose_rt, epipolar_distances, essential_matrix,
                       fit_rigid, fundamental_matrix, invert_rt, r_from_R, rectify, rectify_maps, rectify_points,
                       rotation_angle_deg, triangulate)
from .observations import RigObservations, pair_paths, synthetic_rig_observations
from .rig import (Rig, kalibr_camchain, read_rig, ros_camera_info_pair, write_kalibr_camchain, write_rig,
                  write_ros_camera_info_pair)
from .solve import RigParams, RigResult, calibrate_rig, initial_rig, rig_residuals

__all__ = [
    "RigObservations", "pair_paths", "synthetic_rig_observations",
    "RigParams", "RigResult", "calibrate_rig", "initial_rig", "rig_residuals",
    "Rectification", "RectifyParams", "rectify", "rectify_maps", "rectify_points",
    "r_from_R", "compose_rt", "invert_rt", "rotation_angle_deg", "essential_matrix", "fundamental_matrix",
    "epipolar_distances", "triangulate", "fit_rigid",
    "Rig", "write_rig", "read_rig", "ros_camera_info_pair", "write_ros_camera_info_pair",
    "kalibr_camchain", "write_kalibr_camchain",
]
