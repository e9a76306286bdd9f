"""The chessboard path: detect chessboard corners and calibrate with runecal's machinery.

``detect`` turns images into ordered inner corners with their evidence
(:class:`ChessboardDetection`) and those into :class:`~runecal.calibrate.observations.Observations`
for the same calibration, outlier rejection, uncertainty and report as the RUNE path.
"""

from .detect import (ChessboardDetection, ChessboardParams, board_target, chessboard_observations,
                     detect_chessboard, detect_chessboard_files, draw_detection, parse_board,
                     parse_square, read_gray)

__all__ = [
    "ChessboardParams", "ChessboardDetection", "parse_board", "parse_square", "board_target",
    "detect_chessboard", "detect_chessboard_files", "read_gray", "chessboard_observations",
    "draw_detection",
]
