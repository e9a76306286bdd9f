"""Mono camera calibration from RUNE-Tag dot observations.

Public API::

    obs, notes = observations_from_detections(read_json("detections.json"), target)  # runecal.observations
    result = calibrate(obs, target.dot_xyz, CalibrationParams(model="opencv5"), relocalize=None)
    rms, _, _ = projection_error_vs_truth(result.camera, true_camera)

The images -> files workflow is :mod:`runecal.workflows.mono`. See docs/calibrate.md for the
method and the file formats.
"""

from .robust import RejectedPoint, RejectedView
from .solve import LENS_MODEL_CHOICES, CalibrationParams, CalibrationResult, IterationRecord, calibrate
from .uncertainty import (camera_from_intrinsics, intrinsics_covariance, intrinsics_vector,
                          projection_error_vs_truth, projection_uncertainty_map)
from .zhang import ZhangResult, zhang_init

__all__ = ["RejectedPoint", "RejectedView", "LENS_MODEL_CHOICES", "CalibrationParams", "CalibrationResult",
           "IterationRecord", "calibrate", "camera_from_intrinsics", "intrinsics_covariance", "intrinsics_vector",
           "projection_error_vs_truth", "projection_uncertainty_map", "ZhangResult", "zhang_init"]
