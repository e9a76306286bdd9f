"""Comparing two calibrations of one camera.

Public API::

    a, b = load_session("rune.cameramodel"), load_session("chessboard.yaml")
    c = compare_sessions(a, b, CompareParams(distance=None))
    print(summary_text(c)); write_report(c, "compare_report/")

See docs/compare.md.
"""

from .core import (RAYLEIGH_95, CompareParams, Comparison, ParamRow, ProjectionDiff, UncertaintyMap,
                   compare_sessions, parameter_table, projection_difference, summary_text, uncertainty_map)
from .report import comparison_to_dict, write_report
from .session import Session, load_session, mrcal_model_from_camera, session_from_camera, session_from_result

__all__ = ["Session", "load_session", "session_from_camera", "session_from_result", "mrcal_model_from_camera",
           "CompareParams", "ParamRow", "ProjectionDiff", "UncertaintyMap", "Comparison", "parameter_table",
           "projection_difference", "uncertainty_map", "compare_sessions", "summary_text", "RAYLEIGH_95",
           "write_report", "comparison_to_dict"]
