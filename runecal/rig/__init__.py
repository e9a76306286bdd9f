"""N-camera rigs: frames of several cameras, joint rigid-rig solve, rig files and exports.

Stages
------
1. :mod:`.observations` -- :class:`FrameObservations`: per frame and per camera, the dots
   seen (any camera may miss any frame); :func:`match_frames` groups files into frames by stem.
2. :mod:`.graph` -- the co-visibility graph (cameras sharing frames), its components and the
   maximum spanning tree the initial transforms follow.
3. :mod:`.solve` -- :func:`calibrate_multi_rig`: every camera's intrinsics (free or fixed), one
   board pose per frame, one rigid transform per camera to the reference camera, k-sigma
   rejection of dots and frames, covariance of every extrinsic and of every camera pair.
4. :mod:`.files` -- :class:`MultiRig`, ``rig.yaml`` (OpenCV FileStorage), mrcal
   ``.cameramodel`` per camera, Kalibr ``camchain.yaml``, ROS ``camera_info`` per camera.
5. :mod:`.report` -- the HTML report; :mod:`.results` -- the ``rig.yaml`` fields and the
   printed summary of a result. The ``runecal rig`` workflow is :mod:`runecal.workflows.rig`.

The stereo solve (:func:`runecal.stereo.calibrate_rig`) is :func:`calibrate_multi_rig` with two
cameras, the left one the reference.

Conventions: ``rt_cam_ref`` maps reference-camera coordinates to a camera (``p_cam = R p_ref +
t``); board poses ``rt_ref_board`` are board -> reference camera; mm, radians, pixels.
"""

from .files import (MultiRig, kalibr_camchain_multi, read_multi_rig, ros_camera_info_multi, write_cameramodels,
                    write_multi_rig)
from .graph import components, describe_components, shared_frames, spanning_tree
from .observations import FrameObservations, frame_key, match_frames, synthetic_frame_observations
from .solve import (InitialRig, MultiRigParams, MultiRigResult, PairExtrinsics, calibrate_multi_rig, initial_multi_rig,
                    pair_extrinsics)

__all__ = [
    "FrameObservations", "frame_key", "match_frames", "synthetic_frame_observations",
    "components", "describe_components", "shared_frames", "spanning_tree",
    "MultiRigParams", "MultiRigResult", "PairExtrinsics", "InitialRig", "calibrate_multi_rig", "initial_multi_rig",
    "pair_extrinsics",
    "MultiRig", "write_multi_rig", "read_multi_rig", "write_cameramodels", "kalibr_camchain_multi",
    "ros_camera_info_multi",
]
