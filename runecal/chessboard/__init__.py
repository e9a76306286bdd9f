"""Chessboard detection: images -> ordered inner corners with their evidence -> observations.

``detect`` turns images into ordered inner corners with their evidence
(:class:`ChessboardDetection`) and those into :class:`~runecal.observations.Observations`, the
type every calibration stage reads; ``mrcal_inputs`` reads the chessboard observations stored
in a mrcal ``.cameramodel``. Calibrating from them (mono and stereo) is
:mod:`runecal.workflows.chessboard`.
"""

from .detect import (ChessboardDetection, ChessboardParams, board_target, chessboard_observations,
                     detect_chessboard, detect_chessboard_files, draw_detection, parse_board,
                     parse_square, read_gray)

__all__ = [
    "ChessboardParams", "ChessboardDetection", "parse_board", "parse_square", "board_target",
    "detect_chessboard", "detect_chessboard_files", "read_gray", "chessboard_observations",
    "draw_detection",
]
