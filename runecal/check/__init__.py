"""Checking a calibration on new photos: is the camera still the one that was calibrated?

Public API::

    ref = reference_from_camera(read_camera("camera.yaml"), read_json("camera.json"))
    res = check_observations(ref, observations, target.points, CheckParams(), recalibration=result_b)
    res.verdict, res.exit_code   # "consistent" 0 / "degraded" 3 / "invalid" 4

See docs/check.md for the tests and their levels.
"""

from .core import (EXIT_CODES, VERDICTS, CellTest, CheckParams, CheckResult, GlobalTest, ParamChange, ParamTest,
                   Reference, SpatialTest, ViewFit, cell_names, check_observations, fit_pose, fit_poses, global_test,
                   parameter_test, recalibration_test, reference_from_camera, spatial_test)

__all__ = ["EXIT_CODES", "VERDICTS", "CellTest", "CheckParams", "CheckResult", "GlobalTest", "ParamChange",
           "ParamTest", "Reference", "SpatialTest", "ViewFit", "cell_names", "check_observations", "fit_pose",
           "fit_poses", "global_test", "parameter_test", "recalibration_test", "reference_from_camera",
           "spatial_test"]
