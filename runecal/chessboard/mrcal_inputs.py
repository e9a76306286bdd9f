"""Chessboard observations from a mrcal ``.cameramodel``'s optimisation inputs.

mrcal stores every input of its solve inside the model file: the corners it saw
(``observations_board``: frames x rows x columns x (u, v, weight), pixels), the board's corner
spacing (metres) and, after a solve, its own board warp (``calobject_warp``, metres). Reading
them lets runecal solve the very same observations (with its own deformation model, robust
stage and uncertainty) and compare with mrcal's answer.

Board frame: mrcal's chessboard object has corner ``(row j, column i)`` at
``(i * spacing, j * spacing, 0)``, x along the columns, y along the rows, z into the board:
runecal's board frame (docs/conventions.md), in millimetres here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..observations import Observations
from ..errors import InputFileError

__all__ = ["MrcalBoardSession", "read_mrcal_board_session"]


@dataclass(frozen=True)
class MrcalBoardSession:
    """The chessboard observations of one camera of a mrcal solve.

    Attributes
    ----------
    observations : Observations
        One view per board observation of the camera; corners with weight <= 0 (mrcal's
        outliers and missing corners) left out.
    points : (P, 3) float, mm, board frame
        Corner ``k = j * Nw + i`` at ``(i s, j s, 0)``.
    grid : (int, int)
        ``(Nw, Nh)`` corners per row and per column.
    spacing_mm : float
    grid_extent_mm : (float, float)
        ``((Nw - 1) s, (Nh - 1) s)``: the extent mrcal's warp is normalised over.
    lensmodel : str
        mrcal's lens model of the solve.
    intrinsics : (I,) float
        mrcal's solved intrinsics.
    warp_mm : (2,) float or None
        mrcal's ``calobject_warp`` in mm: ``dz = warp_x (1 - s**2) + warp_y (1 - t**2)``
        with ``s, t`` the corner grid normalised to [-1, 1].
    n_outliers : int
        Corners mrcal marked as outliers (weight <= 0) among the detected ones.
    """

    observations: Observations
    points: np.ndarray
    grid: tuple[int, int]
    spacing_mm: float
    grid_extent_mm: tuple[float, float]
    lensmodel: str
    intrinsics: np.ndarray
    warp_mm: np.ndarray | None
    n_outliers: int


def read_mrcal_board_session(path: str | Path, icam: int = 0) -> MrcalBoardSession:
    """Read camera ``icam``'s chessboard observations from a mrcal ``.cameramodel``.

    Raises
    ------
    InputFileError
        The file is not a mrcal model, carries no optimisation inputs, or has no board
        observations of that camera.
    """
    import mrcal

    path = Path(path)
    try:
        model = mrcal.cameramodel(str(path))
    except Exception as e:  # mrcal raises plain Exceptions on malformed files
        raise InputFileError(f"{path}: not a readable mrcal camera model ({str(e).splitlines()[0] if str(e) else e})") from None
    oi = model.optimization_inputs()
    if not oi or oi.get("observations_board") is None:
        raise InputFileError(f"{path}: the model carries no chessboard observations (optimization_inputs)")
    ob = np.asarray(oi["observations_board"], float)
    idx = np.asarray(oi["indices_frame_camintrinsics_camextrinsics"], int)
    spacing = 1000.0 * float(oi["calibration_object_spacing"])
    _, Nh, Nw, _ = ob.shape
    jj, ii = np.mgrid[0:Nh, 0:Nw]
    points = np.c_[ii.ravel() * spacing, jj.ravel() * spacing, np.zeros(Nh * Nw)]
    sel = np.flatnonzero(idx[:, 1] == icam)
    if not len(sel):
        raise InputFileError(f"{path}: no board observations of camera {icam}")
    pidx, qs, ws, names = [], [], [], []
    n_out = 0
    for k in sel:
        o = ob[k].reshape(-1, 3)
        ok = o[:, 2] > 0
        n_out += int(np.sum((o[:, 2] <= 0) & (o[:, 0] >= 0)))
        pidx.append(np.flatnonzero(ok))
        qs.append(o[ok, :2])
        ws.append(o[ok, 2])
        names.append(f"frame{int(idx[k, 0]):03d}")
    size = tuple(int(v) for v in np.asarray(oi["imagersizes"])[icam])
    obs = Observations(point_index=tuple(pidx), q=tuple(qs), image_size=size, weight=tuple(ws), names=tuple(names))
    warp = oi.get("calobject_warp")
    return MrcalBoardSession(
        observations=obs, points=points, grid=(Nw, Nh), spacing_mm=spacing,
        grid_extent_mm=((Nw - 1) * spacing, (Nh - 1) * spacing), lensmodel=str(oi["lensmodel"]),
        intrinsics=np.asarray(oi["intrinsics"][icam], float).copy(),
        warp_mm=None if warp is None else 1000.0 * np.asarray(warp, float).copy(), n_outliers=n_out)
