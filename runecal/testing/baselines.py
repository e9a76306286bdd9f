"""Plain OpenCV calibrations: the baselines runecal is compared with, on the same inputs.

- :func:`opencv_chessboard_corners`: OpenCV's chessboard corners in one image, either
  ``findChessboardCornersSB`` (:data:`SB_FLAGS`) or ``findChessboardCorners`` followed by
  ``cornerSubPix``.
- :func:`opencv_calibrate`: ``cv2.calibrateCamera`` with OpenCV's default model (5
  coefficients, ``opencv5``) on per-view point lists.
- :func:`opencv_chessboard_calibrate`: both, on a list of images of one chessboard.
- :func:`opencv_stereo_calibrate`: ``cv2.calibrateCamera`` per camera, then
  ``cv2.stereoCalibrateExtended`` on the views both cameras saw.

OpenCV's RMS is per point (sqrt of the mean squared reprojection distance), in pixels. Board
points are in the board frame (mm or squares); pixel (0, 0) is the centre of the top-left
pixel, as in OpenCV (docs/conventions.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from ..camera import Camera, r_from_R

__all__ = ["SB_FLAGS", "SUBPIX_CRITERIA", "STEREO_CRITERIA", "OpenCVCalibration", "OpenCVStereo",
           "opencv_chessboard_corners", "opencv_calibrate", "opencv_chessboard_calibrate", "opencv_stereo_calibrate"]

#: ``findChessboardCornersSB`` flags of OpenCV's most accurate chessboard detection.
SB_FLAGS = cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_NORMALIZE_IMAGE
#: ``cornerSubPix`` stopping criteria after ``findChessboardCorners`` (30 iterations or 1e-3 px).
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
#: ``stereoCalibrate``'s own default stopping criteria (30 iterations or 1e-6).
STEREO_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 1e-6)


def opencv_chessboard_corners(image: np.ndarray, pattern: tuple[int, int], method: str = "sb",
                              flags: int | None = None, subpix_window: int = 11,
                              subpix_criteria: tuple = SUBPIX_CRITERIA) -> np.ndarray | None:
    """OpenCV's chessboard corners in one grey image.

    Parameters
    ----------
    image : (H, W) uint8
    pattern : (cols, rows)
        Inner corners per row and per column.
    method : {'sb', 'classic'}
        ``'sb'``: ``findChessboardCornersSB``; ``'classic'``: ``findChessboardCorners`` then
        ``cornerSubPix`` with a ``subpix_window`` square window.
    flags : int, optional
        Detection flags; default :data:`SB_FLAGS` for ``'sb'`` and OpenCV's default
        (``CALIB_CB_ADAPTIVE_THRESH | CALIB_CB_NORMALIZE_IMAGE``) for ``'classic'``.
    subpix_window : int, pixels
        ``cornerSubPix`` window side (``'classic'`` only).
    subpix_criteria : tuple
        ``cornerSubPix`` stopping criteria (``'classic'`` only).

    Returns
    -------
    corners : (M, 1, 2) float32, pixels, or None
        In OpenCV's order; None when the board is not found.
    """
    pattern = (int(pattern[0]), int(pattern[1]))
    if method == "sb":
        ok, c = cv2.findChessboardCornersSB(image, pattern, flags=SB_FLAGS if flags is None else int(flags))
        return c.reshape(-1, 1, 2).astype(np.float32) if ok else None
    if method == "classic":
        if flags is None:
            ok, c = cv2.findChessboardCorners(image, pattern)
        else:
            ok, c = cv2.findChessboardCorners(image, pattern, flags=int(flags))
        if not ok:
            return None
        return cv2.cornerSubPix(image, c, (int(subpix_window), int(subpix_window)), (-1, -1),
                                subpix_criteria).reshape(-1, 1, 2)
    raise ValueError(f"method must be 'sb' or 'classic', got {method!r}")


@dataclass(frozen=True)
class OpenCVCalibration:
    """One ``cv2.calibrateCamera`` result.

    Attributes
    ----------
    camera : Camera or None
        K and the 5 distortion coefficients (``opencv5``); ``extra['rms_per_point_px']``
        holds OpenCV's RMS. None when OpenCV could not calibrate (see ``reason``).
    rms_per_point_px : float, pixels
        OpenCV's RMS per point (NaN when it failed).
    n_views : int
        Views passed to OpenCV.
    reason : str
        Why there is no camera ('' when there is one).
    """

    camera: Camera | None
    rms_per_point_px: float
    n_views: int
    reason: str = ""

    def __bool__(self) -> bool:
        return self.camera is not None


def opencv_calibrate(object_points: Sequence[np.ndarray], image_points: Sequence[np.ndarray], size: tuple[int, int],
                     min_views: int = 2, flags: int = 0, name: str = "opencv-calibrateCamera") -> OpenCVCalibration:
    """``cv2.calibrateCamera`` (Zhang's initialisation, then Levenberg-Marquardt) on per-view points.

    Parameters
    ----------
    object_points : V (N_i, 3) float, board frame (mm or squares)
    image_points : V (N_i, 2) float, pixels
    size : (width, height), pixels
    min_views : int
        Fewer views give no camera (reason set).
    flags : int
        ``calibrateCamera`` flags (0: OpenCV's defaults, 5 coefficients).
    name : str
        Name of the returned camera.

    Returns
    -------
    OpenCVCalibration
        No camera when OpenCV raises or returns non-finite values (the reason says which).
    """
    objs = [np.ascontiguousarray(np.asarray(o), np.float32).reshape(-1, 1, 3) for o in object_points]
    imgs = [np.ascontiguousarray(np.asarray(q), np.float32).reshape(-1, 1, 2) for q in image_points]
    if len(objs) != len(imgs):
        raise ValueError(f"object_points and image_points differ in length: {len(objs)} vs {len(imgs)}")
    size = (int(size[0]), int(size[1]))
    if len(objs) < min_views:
        return OpenCVCalibration(None, float("nan"), len(objs), f"{len(objs)} views (OpenCV needs >= {min_views})")
    try:
        rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None, flags=int(flags))
    except cv2.error as e:
        return OpenCVCalibration(None, float("nan"), len(objs),
                                 f"cv2.calibrateCamera failed: {str(e).strip().splitlines()[-1]}")
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))):
        return OpenCVCalibration(None, float("nan"), len(objs), "cv2.calibrateCamera returned non-finite values")
    cam = Camera(K=K, dist=dist.ravel()[:5], size=size, name=name, extra={"rms_per_point_px": float(rms)})
    return OpenCVCalibration(cam, float(rms), len(objs))


def opencv_chessboard_calibrate(images: Sequence[np.ndarray], object_points: np.ndarray, pattern: tuple[int, int],
                                size: tuple[int, int], method: str = "sb", min_views: int = 3,
                                **corner_args) -> tuple[OpenCVCalibration, list]:
    """OpenCV's chessboard pipeline on images of one board: corners, then ``calibrateCamera``.

    Parameters
    ----------
    images : sequence of (H, W) uint8
    object_points : (cols * rows, 3) float, board frame (mm or squares)
        The inner corners in OpenCV's order.
    pattern : (cols, rows)
    size : (width, height), pixels
    method : {'sb', 'classic'}
        See :func:`opencv_chessboard_corners`.
    min_views : int
        Fewer views with corners give no camera.
    **corner_args
        ``flags``, ``subpix_window``, ``subpix_criteria`` of :func:`opencv_chessboard_corners`.

    Returns
    -------
    calibration : OpenCVCalibration
    corners : list of (M, 1, 2) float32 or None
        Per image, in the input order.
    """
    corners = [opencv_chessboard_corners(img, pattern, method, **corner_args) for img in images]
    found = [c for c in corners if c is not None]
    return opencv_calibrate([object_points] * len(found), found, size, min_views=min_views), corners


@dataclass(frozen=True)
class OpenCVStereo:
    """One ``cv2.stereoCalibrateExtended`` result.

    Attributes
    ----------
    camera_left, camera_right : Camera
        The intrinsics after the stereo solve.
    rt_right_left : (6,) float
        ``p_right = R p_left + t`` (Rodrigues radians; ``t`` in the board points' unit).
    rms_per_point_px : float, pixels
        OpenCV's stereo RMS per point.
    pairs : list of int
        The views (indices into the inputs) the stereo solve used.
    dropped_pairs : list of int
        Views removed by the pruning.
    mono_rms_left_px, mono_rms_right_px : float, pixels
        ``calibrateCamera``'s RMS of the last mono calibrations (NaN when intrinsics were given).
    per_view_px : (len(pairs), 2) float, pixels
        OpenCV's per-view RMS in the left and right images.
    """

    camera_left: Camera
    camera_right: Camera
    rt_right_left: np.ndarray
    rms_per_point_px: float
    pairs: list
    dropped_pairs: list = field(default_factory=list)
    mono_rms_left_px: float = float("nan")
    mono_rms_right_px: float = float("nan")
    per_view_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


def opencv_stereo_calibrate(object_points: np.ndarray, corners_left: Sequence[np.ndarray | None],
                            corners_right: Sequence[np.ndarray | None], size_left: tuple[int, int],
                            size_right: tuple[int, int], intrinsics: tuple[Camera, Camera] | None = None,
                            flags: int = cv2.CALIB_USE_INTRINSIC_GUESS, criteria: tuple = STEREO_CRITERIA,
                            prune: bool = False) -> OpenCVStereo:
    """OpenCV's stereo calibration of one chessboard seen by two cameras.

    Each camera is first calibrated alone (``cv2.calibrateCamera``, default flags) on every view
    it has corners in, unless ``intrinsics`` are given; then ``cv2.stereoCalibrateExtended``
    solves the pair on the views both cameras have corners in.

    Parameters
    ----------
    object_points : (M, 3) float, board frame (mm or squares)
    corners_left, corners_right : V (M, 1, 2) or (M, 2) float, pixels, or None
        Per view; None where the camera did not find the board.
    size_left, size_right : (width, height), pixels
        ``stereoCalibrate`` takes the left size for both.
    intrinsics : (Camera, Camera), optional
        Start (or, with ``cv2.CALIB_FIX_INTRINSIC``, keep) these cameras instead of the mono
        calibrations.
    flags : int
        ``stereoCalibrate`` flags.
    criteria : tuple
        ``stereoCalibrate`` stopping criteria (default: OpenCV's).
    prune : bool
        The usual manual clean-up: views whose larger per-view RMS exceeds 3 x the median are
        dropped and both steps are repeated once.

    Returns
    -------
    OpenCVStereo
    """
    obj = np.asarray(object_points).astype(np.float32)
    n = len(corners_left)
    if len(corners_right) != n:
        raise ValueError(f"corners_left and corners_right differ in length: {n} vs {len(corners_right)}")
    both = [v for v in range(n) if corners_left[v] is not None and corners_right[v] is not None]
    dropped: list[int] = []
    mono_rms = [float("nan"), float("nan")]
    for attempt in range(2 if prune else 1):
        if intrinsics is None:
            cams = []
            for k, (cs, size) in enumerate(((corners_left, size_left), (corners_right, size_right))):
                views = [c.astype(np.float32) for v, c in enumerate(cs) if c is not None and v not in dropped]
                rms, K, D, _, _ = cv2.calibrateCamera([obj] * len(views), views, tuple(size), None, None)
                cams.append((K, D.ravel()[:5]))
                mono_rms[k] = float(rms)
        else:
            cams = [(np.asarray(c.K, float), np.asarray(c.dist, float)) for c in intrinsics]
        use = [v for v in both if v not in dropped]
        out = cv2.stereoCalibrateExtended(
            [obj] * len(use), [corners_left[v].astype(np.float32) for v in use],
            [corners_right[v].astype(np.float32) for v in use], cams[0][0], cams[0][1], cams[1][0], cams[1][1],
            tuple(size_left), None, None, flags=int(flags), criteria=criteria)
        rms, K1, D1, K2, D2, R, T = out[:7]
        per_view = np.asarray(out[-1]).reshape(len(use), -1)
        worst = per_view.max(axis=1)
        bad = [use[i] for i in np.flatnonzero(worst > 3 * np.median(worst))]
        if not bad:
            break
        if attempt == 0 and prune:
            dropped = bad
    return OpenCVStereo(Camera(K=K1, dist=D1.ravel(), size=tuple(size_left)),
                        Camera(K=K2, dist=D2.ravel(), size=tuple(size_right)),
                        np.r_[r_from_R(R), T.ravel()], float(rms), use, dropped, mono_rms[0], mono_rms[1], per_view)
