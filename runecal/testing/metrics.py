"""Comparisons of estimates with the truth, as the experiments and benchmarks report them.

Units: pixels for image quantities, degrees for angles, the camera's own units for intrinsics.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera, R_from_r

__all__ = ["PARAM6", "intrinsics6", "param_errors6", "normal_angle_deg", "match_grid_order"]

#: The intrinsics the RUNE-Tag paper's calibration figures plot.
PARAM6 = ("fx", "fy", "cx", "cy", "k1", "k2")


def intrinsics6(camera: Camera) -> np.ndarray:
    """fx, fy, cx, cy (pixels), k1, k2 of an OpenCV-model camera.

    Parameters
    ----------
    camera : Camera

    Returns
    -------
    (6,) float
        Missing distortion coefficients are 0.
    """
    d = np.zeros(2)
    dist = np.asarray(camera.dist, float).ravel()
    d[:min(2, len(dist))] = dist[:2]
    return np.array([camera.fx, camera.fy, camera.cx, camera.cy, d[0], d[1]])


def param_errors6(camera: Camera, truth: Camera) -> dict[str, float]:
    """Estimate minus truth of :data:`PARAM6`.

    Parameters
    ----------
    camera, truth : Camera

    Returns
    -------
    dict of str to float
        Pixels for fx, fy, cx, cy; unitless for k1, k2.
    """
    return dict(zip(PARAM6, (intrinsics6(camera) - intrinsics6(truth)).tolist()))


def normal_angle_deg(rt_est: np.ndarray, rt_true: np.ndarray) -> float:
    """Angle between the recovered and the true target-plane normals.

    The arc-cosine of the dot product of the last columns of the two rotation matrices,
    computed as ``atan2(|n1 x n2|, n1 . n2)`` (accurate for tiny angles, where ``arccos`` loses
    half the digits). A roll about the normal does not count.

    Parameters
    ----------
    rt_est : (6,) or (3,) float
        Estimated pose ``rt_cam_board`` or its rotation (Rodrigues, radians).
    rt_true : (6,) or (3,) float
        True pose or rotation.

    Returns
    -------
    angle : float, degrees
        NaN when ``rt_est`` is not finite.
    """
    a = np.asarray(rt_est, float).ravel()
    if a.shape != (6,) and a.shape != (3,):
        raise ValueError(f"rt_est must be a (6,) pose or (3,) rotation, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        return float("nan")
    n1 = R_from_r(a[:3])[:, 2]
    n2 = R_from_r(np.asarray(rt_true, float).ravel()[:3])[:, 2]
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(n1, n2)), float(n1 @ n2))))


def match_grid_order(corners: np.ndarray, truth_xy: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, float]:
    """Re-order detected grid corners to the truth, over the grid's symmetries.

    A chessboard with an even number of squares along both sides (or a square one) has
    orderings OpenCV cannot tell apart; they all describe the same planar point set, so a
    calibration does not care, but comparing corners with the truth must try them.

    Parameters
    ----------
    corners : (M, 2) float, pixels
    truth_xy : (M, 2) float, pixels
    shape : (cols, rows)

    Returns
    -------
    corners : (M, 2) float, pixels
        In the truth's order.
    rms_px : float, pixels
        ``sqrt(mean |corner - truth|^2)`` for the best ordering.
    """
    cols, rows = (int(v) for v in shape)
    c = np.asarray(corners, float).reshape(rows, cols, 2)
    cands = [c, c[::-1, ::-1]]
    if cols == rows:
        t = c.transpose(1, 0, 2)
        cands += [t[::-1], t[:, ::-1], c[::-1], c[:, ::-1], t, t[::-1, ::-1]]
    best, best_e = None, np.inf
    tru = np.asarray(truth_xy, float).reshape(-1, 2)
    for k in cands:
        k = k.reshape(-1, 2)
        e = float(np.sqrt(np.mean(np.sum((k - tru) ** 2, axis=1))))
        if e < best_e:
            best, best_e = k, e
    return best, best_e
