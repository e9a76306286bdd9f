"""Small exact renderer for the detector's tests (independent of runecal.render).

Each dot is a 96-gon of its board circle projected through the camera (distortion included),
filled on a 4x supersampled canvas and box-averaged, so the image of every dot is exact to
well below 0.01 px; then Gaussian blur and additive Gaussian noise (seeded rng).
Pixel convention: low-res ``q`` is hi-res ``s q + (s - 1) / 2`` (docs/conventions.md).
"""

from __future__ import annotations

import numpy as np
import cv2

from runecal.camera import transform_points

PAPER, INK, BACKGROUND = 215.0, 35.0, 110.0


def look_at_pose(target, distance, tilt_deg=0.0, tilt_axis_deg=0.0, roll_deg=0.0, offset=(0.0, 0.0),
                 center=None):
    """rt_cam_board looking at ``center`` (mm, board; default sheet centre) from ``distance`` mm."""
    from runecal.camera import r_from_R
    c = np.asarray(center if center is not None else np.array(target.sheet_size) / 2, float)
    a, t = np.radians(tilt_axis_deg), np.radians(tilt_deg)
    axis = np.array([np.cos(a), np.sin(a), 0.0])
    Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    Rt = np.eye(3) + np.sin(t) * Kx + (1 - np.cos(t)) * Kx @ Kx
    r = np.radians(roll_deg)
    Rz = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    R = Rt @ Rz
    tvec = np.array([offset[0], offset[1], distance]) - R @ np.array([c[0], c[1], 0.0])
    return np.concatenate([r_from_R(R), tvec])


def render(camera, scene, rng, blur=0.6, noise=2.0, s=4, occluders=(), sheet=True):
    """Render ``scene`` = [(target, rt_cam_board), ...]; returns (uint8 image, truths).

    ``occluders``: list of (M, 2) pixel polygons filled with a mid grey after the tags.
    truths: list per target of dict(xy (K,2) projected centres, visible (K,) bool).
    """
    w, h = camera.size
    canvas = np.full((h * s, w * s), BACKGROUND, np.float32)
    shift = 4
    def poly(q):
        Q = (q * s + (s - 1) / 2.0) * (1 << shift)
        return np.round(Q).astype(np.int32).reshape(-1, 1, 2)
    truths = []
    th = np.linspace(0, 2 * np.pi, 96, endpoint=False)
    for target, rt in scene:
        if sheet:
            W, H = target.sheet_size
            corners = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], float)
            # subdivide edges so distortion bends them
            e = np.concatenate([corners[i] + np.linspace(0, 1, 40, endpoint=False)[:, None] * (corners[(i + 1) % 4] - corners[i]) for i in range(4)])
            pc = transform_points(rt, e)
            if np.all(pc[:, 2] > 0):
                q = camera.project(pc)
                cv2.fillPoly(canvas, [poly(q)], PAPER, lineType=cv2.LINE_8, shift=shift)
        for xyz, r in zip(target.dot_xyz, target.dot_radius):
            pts = xyz + r * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
            pc = transform_points(rt, pts)
            if np.any(pc[:, 2] <= 0):
                continue
            q = camera.project(pc)
            if not np.all(np.isfinite(q)) or np.abs(q).max() > 4 * max(w, h):
                continue
            cv2.fillPoly(canvas, [poly(q)], INK, lineType=cv2.LINE_8, shift=shift)
        xy = camera.project_board(rt, target.dot_xyz)
        truths.append({"xy": xy})
    occ = np.zeros((h * s, w * s), np.uint8)
    for P in occluders:
        cv2.fillPoly(canvas, [poly(np.asarray(P, float))], 150.0, lineType=cv2.LINE_8, shift=shift)
        cv2.fillPoly(occ, [poly(np.asarray(P, float))], 1, lineType=cv2.LINE_8, shift=shift)
    img = cv2.resize(canvas, (w, h), interpolation=cv2.INTER_AREA)
    occ_lo = cv2.resize(occ.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    for t, (target, rt) in zip(truths, scene):
        xy = t["xy"]
        r_px = np.full(len(xy), 3.0)
        inside = np.all(np.isfinite(xy), axis=1) & (xy[:, 0] > r_px) & (xy[:, 0] < w - 1 - r_px) \
            & (xy[:, 1] > r_px) & (xy[:, 1] < h - 1 - r_px)
        vis = inside.copy()
        ui = np.clip(np.round(np.nan_to_num(xy[:, 0])).astype(int), 0, w - 1)
        vi = np.clip(np.round(np.nan_to_num(xy[:, 1])).astype(int), 0, h - 1)
        vis &= occ_lo[vi, ui] < 0.01
        t["visible"] = vis
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        img = img + rng.normal(0, noise, img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), truths
