"""Targets for experiments that are not RUNE boards: an ArUco marker and a blank occluding card.

Both are :class:`~runecal.targets.model.Target` objects of ``kind='chessboard'`` (the renderer
draws a chessboard's ``squares`` as ink), so :mod:`runecal.render` draws them like any target.
Board frame: x right, y down the sheet, mm.
"""

from __future__ import annotations

import numpy as np

from ..targets.model import Target

__all__ = ["aruco_target", "blank_card"]


def aruco_target(marker_id: int = 0, side_mm: float = 105.6, dictionary: str = "DICT_4X4_50",
                 margin_mm: float | None = None) -> Target:
    """An OpenCV ArUco marker as a runecal ``Target`` the renderer can draw.

    The marker's ``squares`` are its black cells (border included) and its ``corner_xyz`` are
    its 4 outer corners in ArUco's order: top-left, top-right, bottom-right, bottom-left as seen
    on the print.

    Parameters
    ----------
    marker_id : int
        Id in the dictionary.
    side_mm : float, mm
        Outer side of the marker (black border included).
    dictionary : str
        Name of a ``cv2.aruco`` predefined dictionary.
    margin_mm : float, mm, optional
        White quiet zone around the marker; default one quarter of the side.

    Returns
    -------
    Target
        ``corners_shape = (2, 2)``, ``square`` = the cell size (mm), ``meta['aruco']`` with
        the dictionary, id and bits.
    """
    import cv2

    if not side_mm > 0:
        raise ValueError(f"side_mm must be > 0, got {side_mm!r}")
    if not hasattr(cv2.aruco, dictionary):
        raise ValueError(f"unknown ArUco dictionary {dictionary!r}")
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    n_cells = d.markerSize + 2
    bits = cv2.aruco.generateImageMarker(d, int(marker_id), n_cells, borderBits=1)  # (n, n) 0 = black
    m = 0.25 * side_mm if margin_mm is None else float(margin_mm)
    s = side_mm / n_cells
    sq = []
    for r in range(n_cells):
        for c in range(n_cells):
            if bits[r, c] < 128:
                x0, y0, x1, y1 = m + c * s, m + r * s, m + (c + 1) * s, m + (r + 1) * s
                sq.append([[x0, y0], [x0, y1], [x1, y1], [x1, y0]])  # as runecal's chessboard()
    corners = np.array([[m, m, 0.0], [m + side_mm, m, 0.0], [m + side_mm, m + side_mm, 0.0], [m, m + side_mm, 0.0]])
    return Target(name=f"aruco_{dictionary}_{marker_id}_{side_mm:g}mm", kind="chessboard",
                  sheet_size=(side_mm + 2 * m, side_mm + 2 * m), corner_xyz=corners, corners_shape=(2, 2),
                  square=s, squares=np.asarray(sq, float).reshape(-1, 4, 2),
                  meta={"aruco": {"dictionary": dictionary, "id": int(marker_id), "cells": int(n_cells),
                                  "bits": (bits < 128).astype(int).tolist()}, "generator": "runecal.testing.targets"})


def blank_card(width_mm: float, height_mm: float) -> Target:
    """A blank sheet (no ink), painted in front of a target as an occluder.

    Parameters
    ----------
    width_mm, height_mm : float, mm

    Returns
    -------
    Target
    """
    return Target(name=f"card_{width_mm:g}x{height_mm:g}", kind="chessboard", sheet_size=(width_mm, height_mm))
