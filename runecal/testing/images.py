"""Small exact dot renderers, independent of :mod:`runecal.render`.

The detector's tests check it against images drawn by code that shares nothing with the
renderer it is also benchmarked on:

- :func:`render_dot_scene`: targets' dots (and sheets) as 96-gons through the camera, filled on
  a supersampled canvas and box-averaged, then blur and noise; with per-dot truth.
- :func:`render_dots`: isolated board circles, area-sampled per pixel by back-projecting
  ``ss x ss`` sub-samples onto the board plane.

Pixel convention: pixel (0, 0) is the centre of the top-left pixel; low-res ``q`` is hi-res
``s q + (s - 1) / 2`` (docs/conventions.md). Grey levels are 8-bit digital numbers.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from ..camera import Camera, R_from_r, transform_points
from ..targets.model import Target

__all__ = ["PAPER", "INK", "BACKGROUND", "render_dot_scene", "render_dots"]

#: Grey levels (DN) of :func:`render_dot_scene`: the sheet, the dots and what lies around the sheet.
PAPER, INK, BACKGROUND = 215.0, 35.0, 110.0


def render_dot_scene(camera: Camera, scene: Sequence[tuple[Target, np.ndarray]], rng: np.random.Generator,
                     blur: float = 0.6, noise: float = 2.0, s: int = 4, occluders: Sequence[np.ndarray] = (),
                     sheet: bool = True) -> tuple[np.ndarray, list[dict]]:
    """Render targets' dots through ``camera``: exact to well below 0.01 px per dot.

    Each dot is a 96-gon of its board circle projected through the camera (distortion
    included), filled on an ``s``-times supersampled canvas and box-averaged to the image, then
    blurred and noised.

    Parameters
    ----------
    camera : Camera
    scene : sequence of (Target, (6,) float)
        Targets and their poses ``rt_cam_board`` (radians, mm).
    rng : numpy.random.Generator
        Draws the noise.
    blur : float, pixels
        Gaussian blur sigma applied after box-averaging (0: none).
    noise : float, DN
        Additive Gaussian noise sigma (0: none).
    s : int
        Supersampling factor.
    occluders : sequence of (M, 2) float, pixels
        Polygons filled with grey 150 after the dots.
    sheet : bool
        Draw each target's sheet (grey :data:`PAPER`) on the background (:data:`BACKGROUND`).

    Returns
    -------
    image : (H, W) uint8
    truths : list of dict, one per target
        ``xy`` (K, 2) float, pixels: projected dot centres; ``visible`` (K,) bool: in the image by
        3 px and not under an occluder.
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


def render_dots(camera: Camera, rt: np.ndarray, centers: np.ndarray, radius: float, rng: np.random.Generator,
                blur: float = 0.6, noise: float = 2.0, paper: float = 200.0, ink: float = 40.0, ss: int = 6,
                shading: np.ndarray | None = None) -> np.ndarray:
    """Area-sampled board circles seen by ``camera``.

    Every pixel near a dot is split into ``ss x ss`` sub-samples, each back-projected through
    the camera onto the board plane and tested against the circle; the pixel's coverage is the
    fraction inside (the largest over the dots).

    Parameters
    ----------
    camera : Camera
    rt : (6,) float
        ``rt_cam_board`` (radians, mm).
    centers : (P, 3) float, mm, board frame (z = 0)
    radius : float, mm
    rng : numpy.random.Generator
        Draws the noise.
    blur : float, pixels
        Gaussian blur sigma (0: none).
    noise : float, DN
        Additive Gaussian noise sigma (0: none).
    paper, ink : float, DN
        Grey levels of the background and of the dots.
    ss : int
        Sub-samples per pixel side.
    shading : (H, W) float, optional
        Multiplies the image before blur (illumination).

    Returns
    -------
    image : (H, W) uint8
    """
    w, h = camera.size
    R = R_from_r(rt[:3])
    t = np.asarray(rt[3:], float)
    cover = np.zeros((h, w))
    off = (np.arange(ss) + 0.5) / ss - 0.5
    th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    for c in np.asarray(centers, float):
        q = camera.project_board(rt, c + radius * np.stack([np.cos(th), np.sin(th), 0 * th], -1))
        u0, v0 = np.maximum(np.floor(q.min(0)).astype(int) - 2, 0)
        u1, v1 = np.minimum(np.ceil(q.max(0)).astype(int) + 2, [w - 1, h - 1])
        uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
        shp = uu.shape + (ss, ss)
        su = np.broadcast_to(uu[..., None, None] + off[None, None, None, :], shp).ravel()
        sv = np.broadcast_to(vv[..., None, None] + off[None, None, :, None], shp).ravel()
        d = np.concatenate([camera.unproject(np.stack([su, sv], -1)), np.ones((su.size, 1))], 1)
        pb = ((R[:, 2] @ t) / (d @ R[:, 2]))[:, None] * d - t
        pb = pb @ R
        ins = ((pb[:, :2] - c[:2]) ** 2).sum(1) < radius ** 2
        patch = cover[v0:v1 + 1, u0:u1 + 1]
        np.maximum(patch, ins.reshape(shp[:2] + (ss * ss,)).mean(-1), out=patch)
    img = paper - (paper - ink) * cover
    if shading is not None:
        img = img * shading
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        img = img + rng.normal(0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)
