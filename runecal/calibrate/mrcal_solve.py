"""Non-linear refinement with mrcal's solver, RUNE dots through mrcal's point path (stage 2b/5).

Formulation (mrcal 2.5, measured on this machine):

- the reference frame is the board: all target points are given as ``points`` and all are
  fixed (``Npoints_fixed = P``); no board "frames" (``do_optimize_frames=False``);
- each view is one ``rt_cam_ref`` (= that view's ``rt_cam_board``) of the single physical
  camera (``icam_intrinsics = 0``, ``icam_extrinsics = view``);
- point observations are sorted by point index; ``point_min_range``/``point_max_range`` are
  required by mrcal and set far outside any plausible range so that they never act;
- mrcal does no outlier rejection on points: :mod:`runecal.calibrate.robust` does it.

mrcal minimises ``sum (w (q - q_hat))^2`` over coordinates; its RMS is per coordinate.

Symbols: ``V`` views in the solve, ``P`` target points, ``N`` observations, ``I`` intrinsics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MRCAL_LENSMODELS", "MrcalSolution", "mrcal_lensmodel", "solve_mrcal", "project_points",
           "build_cameramodel"]

#: runecal model name -> mrcal lens model (splined is configured per image, see mrcal_lensmodel).
MRCAL_LENSMODELS = {"pinhole": "LENSMODEL_PINHOLE", "opencv4": "LENSMODEL_OPENCV4",
                    "opencv5": "LENSMODEL_OPENCV5", "opencv8": "LENSMODEL_OPENCV8",
                    "opencv12": "LENSMODEL_OPENCV12", "splined": "LENSMODEL_SPLINED_STEREOGRAPHIC"}


def mrcal_lensmodel(model: str, fx: float | None = None, image_size: tuple[int, int] | None = None,
                    spline_grid: tuple[int, int] = (16, 12), spline_order: int = 3) -> str:
    """mrcal lens model string for a runecal model name.

    For ``splined`` the field of view is taken from the focal length and the image width
    (plus 10 %) and the knot grid is ``spline_grid`` = (Nx, Ny).
    """
    if model not in MRCAL_LENSMODELS:
        raise ValueError(f"model must be one of {sorted(MRCAL_LENSMODELS)}, got {model!r}")
    if model != "splined":
        return MRCAL_LENSMODELS[model]
    if fx is None or image_size is None:
        raise ValueError("a splined model needs fx and image_size")
    # stereographic projection of the half-width angle; FOV from the widest corner ray
    half = math.atan(math.hypot(image_size[0], image_size[1]) / 2.0 / fx)
    fov = int(math.ceil(math.degrees(2 * half) * 1.1))
    return (f"LENSMODEL_SPLINED_STEREOGRAPHIC_order={spline_order}_Nx={spline_grid[0]}_Ny={spline_grid[1]}"
            f"_fov_x_deg={fov}")


@dataclass(frozen=True)
class MrcalSolution:
    """One mrcal solve.

    Attributes
    ----------
    lensmodel : str
        mrcal lens model string.
    intrinsics : (I,) float
        ``fx fy cx cy`` then the distortion parameters (mrcal's layout = OpenCV's for opencvN).
    rt_cam_board : (V, 6) float
        Board -> camera pose of each view in the solve.
    residuals : (N, 2) float, pixels
        ``q_hat - q`` for each observation, in the order given to :func:`solve_mrcal`.
    rms_per_coordinate_px : float
        mrcal's RMS (unweighted, over the u and v residuals of all observations).
    optimization_inputs : dict
        The inputs of the final mrcal solve (for cameramodel and uncertainty).
    """

    lensmodel: str
    intrinsics: np.ndarray
    rt_cam_board: np.ndarray
    residuals: np.ndarray
    rms_per_coordinate_px: float
    optimization_inputs: dict


def project_points(lensmodel: str, intrinsics: np.ndarray, rt_cam_board: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Project board points seen from one pose with any mrcal lens model.

    Parameters
    ----------
    lensmodel : str
    intrinsics : (I,) float
    rt_cam_board : (6,) float
    points : (M, 3) float, mm, board frame

    Returns
    -------
    q : (M, 2) float, pixels
    """
    import mrcal

    p_cam = mrcal.transform_point_rt(np.asarray(rt_cam_board, float), np.asarray(points, float))
    return mrcal.project(p_cam, lensmodel, np.asarray(intrinsics, float))


def solve_mrcal(lensmodel: str, intrinsics: np.ndarray, rt_cam_board: np.ndarray, points: np.ndarray,
                view: np.ndarray, point_index: np.ndarray, q: np.ndarray, weight: np.ndarray,
                image_size: tuple[int, int], optimize_intrinsics_core: bool = True,
                optimize_distortion: bool = True, optimize_extrinsics: bool = True,
                regularization: bool = False) -> MrcalSolution:
    """Refine intrinsics and per-view poses on fixed target points with ``mrcal.optimize``.

    Parameters
    ----------
    lensmodel : str
        mrcal lens model string (see :func:`mrcal_lensmodel`).
    intrinsics : (I,) float
        Seed.
    rt_cam_board : (V, 6) float
        Seed poses; every view must have observations.
    points : (P, 3) float, mm, board frame
    view : (N,) int
        View (0..V-1) of each observation.
    point_index : (N,) int
        Target point of each observation.
    q : (N, 2) float, pixels
    weight : (N,) float
        Relative weights (1 = nominal).
    image_size : (int, int)
    optimize_intrinsics_core, optimize_distortion, optimize_extrinsics : bool
        Which variables to optimise.
    regularization : bool
        mrcal's regularisation terms (needed by splined models; they bias opencvN models a
        little, so off for those).

    Returns
    -------
    MrcalSolution
    """
    import mrcal

    view = np.asarray(view, np.int32)
    point_index = np.asarray(point_index, np.int32)
    q = np.asarray(q, float)
    rt = np.array(rt_cam_board, float).reshape(-1, 6)
    if len(np.unique(view)) != len(rt):
        raise ValueError(f"every one of the {len(rt)} poses needs observations")
    # mrcal wants the observed points to be 0..M-1 without gaps, first seen in order: keep
    # only the observed target points, renumbered compactly (all of them fixed)
    used, compact = np.unique(point_index, return_inverse=True)
    order = np.lexsort((view, compact))  # observations sorted by point index
    obs = np.c_[q[order], np.asarray(weight, float)[order]]
    idx = np.c_[compact[order], np.zeros(len(order), np.int32), view[order]].astype(np.int32)
    points = np.array(np.asarray(points, float)[used], float)
    intr = np.array(intrinsics, float).reshape(1, -1)
    # ranges only guard against absurd solutions: never active for a real calibration
    dist = np.linalg.norm(rt[:, 3:], axis=1)
    inputs = dict(intrinsics=intr, rt_cam_ref=rt, rt_ref_frame=None, points=points,
                  observations_board=None, indices_frame_camintrinsics_camextrinsics=None,
                  observations_point=obs, indices_point_camintrinsics_camextrinsics=idx,
                  lensmodel=lensmodel, imagersizes=np.array([image_size], np.int32),
                  Npoints_fixed=len(points), point_min_range=1e-3 * float(dist.min()),
                  point_max_range=1e3 * float(dist.max()) + 1e3,
                  do_optimize_frames=False, do_optimize_intrinsics_core=optimize_intrinsics_core,
                  do_optimize_intrinsics_distortions=optimize_distortion,
                  do_optimize_extrinsics=optimize_extrinsics, do_optimize_calobject_warp=False,
                  do_apply_outlier_rejection=False, do_apply_regularization=regularization)
    mrcal.optimize(**inputs)
    intr_out = inputs["intrinsics"][0].copy()
    rt_out = inputs["rt_cam_ref"].copy()
    res = np.empty_like(q)
    for v in range(len(rt_out)):
        m = view == v
        res[m] = project_points(lensmodel, intr_out, rt_out[v], points[compact[m]]) - q[m]
    rms = float(np.sqrt(np.mean(res ** 2))) if len(res) else float("nan")
    return MrcalSolution(lensmodel=lensmodel, intrinsics=intr_out, rt_cam_board=rt_out, residuals=res,
                         rms_per_coordinate_px=rms, optimization_inputs=inputs)


def build_cameramodel(solution: MrcalSolution):
    """``mrcal.cameramodel`` of the solved camera, carrying the optimisation inputs.

    ``icam_extrinsics=0`` must be given explicitly: with one moving camera mrcal cannot infer
    it. The model's extrinsics are then view 0's pose, which is meaningless for a mono
    calibration; they are reset to the identity in the saved file's *geometry* only through
    ``rt_cam_ref``, the uncertainty still uses the solve-time poses.
    """
    import mrcal

    m = mrcal.cameramodel(optimization_inputs=solution.optimization_inputs, icam_intrinsics=0, icam_extrinsics=0)
    m.rt_cam_ref(np.zeros(6))
    return m
