"""Detector stage ``pose``: the board's and each tag's pose from the decoded dots.

Without a camera the focal length voted by stage ``focal`` is first refined from the decoded
tags' homographies (:func:`refine_focal`); the board -> camera pose is then fitted to all the
tags' dots and each tag's own pose to its dots (:func:`tag_poses`, :func:`pose_from_points`:
planar IPPE + Levenberg-Marquardt on undistorted normalized ellipse centres). Stage ``centers``
uses the board pose to remove the perspective bias and fits it again from the corrected centres.

Poses are ``rt_cam_board`` (6,): Rodrigues vector (rad) and translation (mm).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .s05_focal import FocalEstimate, focal_from_homographies, pinhole_camera

__all__ = ["pose_from_points", "refine_focal", "tag_poses"]


def refine_focal(tags: list, camera, focal: FocalEstimate | None, size):
    """The focal length refined from the decoded tags' homographies (uncalibrated detection).

    Parameters
    ----------
    tags : list of TagDetection
        Their ``homography`` refer to ``camera``.
    camera : Camera
        The pinhole camera of the voted (or fallback) focal length.
    focal : FocalEstimate or None
        Stage ``focal``'s vote.
    size : (int, int)
        Image ``(width, height)``, pixels.

    Returns
    -------
    tags, camera, focal
        Unchanged when the refined value is not finite or outside ``(0.2, 20) max(size)``;
        otherwise the tags' homographies re-expressed for the refined pinhole camera, that
        camera, and ``focal`` with ``refined`` set (a falsy estimate carrying its reason
        when the vote gave none).
    """
    f_ref = focal_from_homographies([d.homography for d in tags], camera.K[:2, 2])
    if np.isfinite(f_ref) and 0.2 * max(size) < f_ref < 20 * max(size):
        if focal is None or not focal:
            focal = FocalEstimate(focal=math.nan, principal_point=camera.K[:2, 2].copy(),
                                  reason=focal.reason if focal is not None else "")
        focal = replace(focal, refined=float(f_ref))
        cam2 = pinhole_camera(f_ref, size)
        Kr = cam2.K @ np.linalg.inv(camera.K)
        tags = [replace(d, homography=(Kr @ d.homography) / (Kr @ d.homography)[2, 2]) for d in tags]
        camera = cam2
    return tags, camera, focal


def tag_poses(tags: list, dot_xyz: np.ndarray, x_norm: np.ndarray):
    """Stage ``pose``: the board pose from all the tags' dots, and each tag's pose.

    Parameters
    ----------
    tags : list of TagDetection
    dot_xyz : (P, 3) float, mm
        The target's dots (``target.dot_xyz``).
    x_norm : (N, 2) float
        Undistorted normalized images of all the image's ellipse centres.

    Returns
    -------
    rt_cam_board : (6,) float or None
    tags : list of TagDetection
        With ``rt_cam_tag`` set (a copy of the board pose for a single tag).
    """
    idx_img = np.concatenate([d.dot_index_image for d in tags])
    idx_tgt = np.concatenate([d.dot_index for d in tags])
    rt_board = pose_from_points(dot_xyz[idx_tgt], x_norm[idx_img])
    new_tags = []
    for d in tags:
        if len(tags) == 1:  # the same points
            rt_tag = None if rt_board is None else rt_board.copy()
        else:
            rt_tag = pose_from_points(dot_xyz[d.dot_index], x_norm[d.dot_index_image])
        new_tags.append(replace(d, rt_cam_tag=rt_tag))
    return rt_board, new_tags


def pose_from_points(xyz: np.ndarray, x_norm: np.ndarray, rt0: np.ndarray | None = None) -> np.ndarray | None:
    """Pose ``rt_cam_board`` (6,) from board points (M, 3) mm and their undistorted normalized images.

    Planar IPPE (OpenCV) followed by Levenberg-Marquardt refinement; None if it fails. With
    ``rt0`` (a nearby pose, e.g. the whole board's for one of its tags) the refinement starts
    there instead (the same least-squares minimum, in fewer iterations).
    """
    import cv2

    if len(xyz) < 4:
        return None
    obj = np.ascontiguousarray(xyz, np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(x_norm, np.float64).reshape(-1, 1, 2)
    I3 = np.eye(3)
    try:
        if rt0 is not None and np.all(np.isfinite(rt0)):
            r, t = (np.array(rt0[:3], np.float64).reshape(3, 1), np.array(rt0[3:], np.float64).reshape(3, 1))
        else:
            ok, r, t = cv2.solvePnP(obj, img, I3, None, flags=cv2.SOLVEPNP_IPPE)
            if not ok:
                return None
        r, t = cv2.solvePnPRefineLM(obj, img, I3, None, r, t)
    except cv2.error:
        return None
    rt = np.concatenate([r.ravel(), t.ravel()])
    return rt if np.all(np.isfinite(rt)) else None
