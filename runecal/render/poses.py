"""Pose samplers for realistic calibration sessions (mono and stereo).

A session covers the whole image, corners included: each view's target is aimed at a cell of
a jittered grid over the image and then pulled towards the principal point just enough to be
fully in frame; a chosen fraction of views is left partly out of frame on purpose. Tilt is the
angle between the board normal and the optical axis; the board always faces the camera.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera, R_from_r, compose_rt, r_from_R, transform_points
from ..targets.model import Target

__all__ = ["tilt_rotation", "look_at_pose", "sample_poses", "sample_stereo_rig", "sample_stereo_poses", "compose_rt",
           "in_frame_fraction"]

#: Margin (pixels) a fully in-frame view keeps between every point and the image border.
_IN_FRAME_MARGIN_PX = 8.0


def in_frame_fraction(camera: Camera, target: Target, rt_cam_board: np.ndarray, margin_px: float = _IN_FRAME_MARGIN_PX) -> float:
    """Fraction of the target's points (dots or corners) projected inside the image by ``margin_px``."""
    pts = target.points
    if not len(pts):
        return 0.0
    pc = transform_points(rt_cam_board, pts)
    q = camera.project(pc)
    W, H = camera.size
    ok = np.isfinite(q).all(axis=1)
    if np.any(camera.dist):  # points beyond the distortion's fold are not seen
        with np.errstate(invalid="ignore", divide="ignore"):
            ok &= np.linalg.norm(camera.unproject(np.where(ok[:, None], q, 0.0)) - pc[:, :2] / pc[:, 2:3], axis=1) < 1e-7
    with np.errstate(invalid="ignore"):
        ok &= (q[:, 0] >= margin_px - 0.5) & (q[:, 0] <= W - 0.5 - margin_px) & (q[:, 1] >= margin_px - 0.5) & (q[:, 1] <= H - 0.5 - margin_px)
    return float(ok.mean())


def _extent(target: Target) -> tuple[np.ndarray, float]:
    pts = target.points[:, :2] if len(target.points) else np.array([[0, 0], list(target.sheet_size)], float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = float(target.dot_radius.max()) if len(target.dot_radius) else 0.0
    return 0.5 * (lo + hi), float(np.hypot(*(hi - lo))) + 2 * pad


def tilt_rotation(tilt: float, tilt_axis: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Board -> camera rotation of a board tilted away from fronto-parallel.

    ``R = R_from_r(a tilt) R_from_r((0, 0, roll))`` with ``a = (cos tilt_axis, sin tilt_axis, 0)``:
    the board is first rolled about its own normal, then turned by ``tilt`` about the in-plane
    axis ``a``. With all angles zero the board faces the camera (board x, y along image u, v).

    Parameters
    ----------
    tilt : float, radians
        Angle between the board normal and the optical axis.
    tilt_axis : float, radians
        Direction of the tilt axis in the image plane, from the camera's x axis.
    roll : float, radians
        In-plane rotation about the board normal.

    Returns
    -------
    R : (3, 3) float
    """
    axis = np.array([np.cos(tilt_axis), np.sin(tilt_axis), 0.0])
    return R_from_r(axis * tilt) @ R_from_r(np.array([0.0, 0.0, roll]))


def look_at_pose(centre_cam, centre_board=(0.0, 0.0), tilt: float = 0.0, tilt_axis: float = 0.0,
                 roll: float = 0.0) -> np.ndarray:
    """Board pose that puts the board point ``centre_board`` at the camera point ``centre_cam``.

    The rotation is :func:`tilt_rotation` ``(tilt, tilt_axis, roll)``; the translation follows
    from ``R (x, y, 0) + t = centre_cam``. ``centre_cam = (0, 0, d)`` looks at the board point
    from ``d`` along the optical axis.

    Parameters
    ----------
    centre_cam : (3,) float, mm, camera frame
    centre_board : (2,) float, mm, board frame (z = 0); a (3,) point's z is ignored
    tilt, tilt_axis, roll : float, radians
        As :func:`tilt_rotation`.

    Returns
    -------
    rt_cam_board : (6,) float
        Rodrigues vector (radians) and translation (mm).
    """
    R = tilt_rotation(tilt, tilt_axis, roll)
    c = np.asarray(centre_board, float).ravel()
    return np.concatenate([r_from_R(R), np.asarray(centre_cam, float) - R @ np.array([c[0], c[1], 0.0])])


def _pose_at(camera: Camera, angles: tuple[float, float, float], c_board: np.ndarray, q: np.ndarray,
             depth: float) -> np.ndarray:
    """:func:`look_at_pose` with ``c_board`` on the line of sight of pixel ``q`` at ``depth`` mm."""
    m = camera.unproject(np.asarray(q, float)[None])[0]
    if not np.all(np.isfinite(m)):
        m = camera.pixel_to_normalized(np.asarray(q, float)[None])[0]
    return look_at_pose(depth * np.array([m[0], m[1], 1.0]), c_board, *angles)


def sample_poses(camera: Camera, target: Target, n: int, rng: np.random.Generator,
                 distance: tuple[float, float] | None = None, tilt_deg: tuple[float, float] = (0.0, 60.0),
                 coverage: str = "full", out_of_frame_fraction: float = 0.1,
                 roll_deg: tuple[float, float] = (-180.0, 180.0)) -> np.ndarray:
    """Board poses for a calibration session.

    Parameters
    ----------
    camera : Camera
    target : Target
    n : int
        Number of views.
    rng : numpy.random.Generator
    distance : (lo, hi) mm or None
        Range of the depth of the target's centre. None: the pattern's image spans 45%..100%
        of the smaller image side (from its size and the focal length).
    tilt_deg : (lo, hi) degrees
        Angle between the board normal and the optical axis, uniform in this range.
    coverage : {'full', 'centre'}
        ``'full'``: aim each view at a cell of a jittered grid over the whole image (corners
        included); ``'centre'``: near the principal point.
    out_of_frame_fraction : float in [0, 1]
        Fraction of views (rounded) deliberately left with 10-50% of the points outside.
    roll_deg : (lo, hi) degrees
        In-plane rotation range.

    Returns
    -------
    rt_cam_board : (n, 6) float
        Board -> camera poses (Rodrigues rad, mm).
    """
    if not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be an int >= 0, got {n!r}")
    if coverage not in ("full", "centre"):
        raise ValueError(f"coverage must be 'full' or 'centre', got {coverage!r}")
    if not 0.0 <= out_of_frame_fraction <= 1.0:
        raise ValueError(f"out_of_frame_fraction must be in [0, 1], got {out_of_frame_fraction!r}")
    lo_t, hi_t = (float(v) for v in tilt_deg)
    if not 0.0 <= lo_t <= hi_t < 85.0:
        raise ValueError(f"tilt_deg must satisfy 0 <= lo <= hi < 85, got {tilt_deg!r}")
    W, H = camera.size
    c_board, extent = _extent(target)
    f = 0.5 * (camera.fx + camera.fy)
    if distance is None:
        distance = (f * extent / min(W, H), f * extent / (0.45 * min(W, H)))
    d_lo, d_hi = (float(v) for v in distance)
    if not 0 < d_lo <= d_hi:
        raise ValueError(f"distance must be (lo, hi) mm with 0 < lo <= hi, got {distance!r}")
    n_out = int(round(out_of_frame_fraction * n))
    out_views = set(rng.permutation(n)[:n_out].tolist()) if n else set()
    n_in = max(1, n - n_out)
    gx = max(1, int(np.ceil(np.sqrt(n_in * W / H))))
    gy = max(1, int(np.ceil(n_in / gx)))
    # The four corner cells first (the corners matter most for distortion), the rest shuffled.
    corner_cells = sorted({0, gx - 1, (gy - 1) * gx, gy * gx - 1})
    rest = [c for c in range(gx * gy) if c not in corner_cells]
    cells = np.concatenate([rng.permutation(corner_cells), rng.permutation(rest)]).astype(int)
    j_in = 0
    pp = np.array([camera.cx, camera.cy])
    poses = np.zeros((n, 6))
    for i in range(n):
        best, best_score = None, -np.inf
        for attempt in range(30):
            angles = (np.deg2rad(rng.uniform(lo_t, hi_t)), rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(*roll_deg)))
            R = tilt_rotation(*angles)
            depth = rng.uniform(d_lo, d_hi) * (1.1 ** (attempt // 10))
            if i in out_views:  # aim at a random point of the border
                side = rng.integers(4)
                s = rng.uniform(0.1, 0.9)
                aim = [np.array([s * W, 0]), np.array([s * W, H - 1]), np.array([0, s * H]), np.array([W - 1, s * H])][side]
            elif coverage == "full":
                k = cells[j_in % len(cells)]
                aim = np.array([(k % gx + rng.uniform()) / gx * W, (k // gx + rng.uniform()) / gy * H])
                if k in corner_cells:  # aim at the corner itself, then pull in just enough
                    aim = np.array([0.0 if k % gx == 0 else W - 1.0, 0.0 if k // gx == 0 else H - 1.0])
            else:
                aim = pp + rng.uniform(-0.1, 0.1, 2) * np.array([W, H])
            # Face the camera: flip the tilt towards the line of sight if needed.
            rt = _pose_at(camera, angles, c_board, aim, depth)
            n_cam = R[:, 2]
            if n_cam @ rt[3:] <= 0.2 * np.linalg.norm(rt[3:]):
                continue
            # Pull towards the principal point until the wanted visibility is reached.
            for step in np.linspace(0.0, 1.0, 21):
                q = aim + step * (pp - aim)
                rt = _pose_at(camera, angles, c_board, q, depth)
                frac = in_frame_fraction(camera, target, rt)
                if i in out_views:
                    if 0.5 <= frac < 0.9:
                        score = 2.0
                        break
                    score = -abs(frac - 0.7)
                else:
                    if frac == 1.0:
                        if step > 0:  # bisect back towards the aim: as far out as possible
                            lo_s, hi_s = step - 0.05, step
                            for _ in range(6):
                                mid = 0.5 * (lo_s + hi_s)
                                rt_mid = _pose_at(camera, angles, c_board, aim + mid * (pp - aim), depth)
                                if in_frame_fraction(camera, target, rt_mid) == 1.0:
                                    hi_s, rt = mid, rt_mid
                                else:
                                    lo_s = mid
                            step = hi_s
                        score = 2.0 - step  # prefer views far out (corner coverage)
                        break
                    score = frac - 1.0
            if score > best_score:
                best, best_score = rt, score
            if score >= 1.0:
                break
        poses[i] = best if best is not None else rt
        if i not in out_views:
            j_in += 1
    return poses


def sample_stereo_rig(baseline_mm: float = 120.0, rng: np.random.Generator | None = None,
                      vergence_deg: float = 2.0, jitter_deg: float = 0.5, jitter_mm: float = 1.0) -> np.ndarray:
    """A stereo rig: ``rt_right_left`` (left-camera coordinates -> right camera).

    The right camera sits ``baseline_mm`` along the left camera's +x axis, toed in by
    ``vergence_deg`` (rotation about y towards the left camera's axis), plus a random rotation
    of up to ``jitter_deg`` and an offset of up to ``jitter_mm`` per axis when ``rng`` is given.

    Returns
    -------
    rt_right_left : (6,) float
        As OpenCV ``stereoCalibrate``'s R, T: ``p_right = R p_left + t``.
    """
    if not baseline_mm > 0:
        raise ValueError(f"baseline_mm must be > 0, got {baseline_mm!r}")
    r = np.array([0.0, -np.deg2rad(vergence_deg), 0.0])
    C = np.array([float(baseline_mm), 0.0, 0.0])
    if rng is not None:
        r = r + np.deg2rad(jitter_deg) * rng.uniform(-1, 1, 3)
        C = C + jitter_mm * rng.uniform(-1, 1, 3)
    R = R_from_r(r)
    return np.concatenate([r_from_R(R), -R @ C])


def sample_stereo_poses(camera_left: Camera, camera_right: Camera, rt_right_left: np.ndarray, target: Target,
                        n: int, rng: np.random.Generator, **kwargs) -> np.ndarray:
    """Left-camera board poses that both cameras see (same arguments as :func:`sample_poses`).

    Views that should be fully in frame must be so in both cameras (up to 60 redraws each);
    the right camera's poses are ``compose_rt(rt_right_left, rt_left_board)``.

    Returns
    -------
    rt_left_board : (n, 6) float
    """
    frac_out = float(kwargs.pop("out_of_frame_fraction", 0.1))
    if not 0.0 <= frac_out <= 1.0:
        raise ValueError(f"out_of_frame_fraction must be in [0, 1], got {frac_out!r}")
    out_views = set(rng.permutation(n)[:int(round(frac_out * n))].tolist()) if n else set()
    out = np.zeros((n, 6))
    for i in range(n):
        best, best_score = None, -np.inf
        for _ in range(60):
            rt = sample_poses(camera_left, target, 1, rng, out_of_frame_fraction=float(i in out_views), **kwargs)[0]
            fl = in_frame_fraction(camera_left, target, rt)
            fr = in_frame_fraction(camera_right, target, compose_rt(rt_right_left, rt))
            score = min(fl, fr)
            if score > best_score:
                best, best_score = rt, score
            if fl < 1.0 or fr == 1.0:  # an out-of-frame view, or both see everything
                if fr >= 0.5:
                    best = rt
                    break
        out[i] = best
    return out
