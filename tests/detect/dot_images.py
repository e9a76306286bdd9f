"""A small exact dot renderer shared by the ellipse and centre tests.

Independent of ``runecal.render`` on purpose: these stage tests need isolated board circles
through any camera, area-sampled with ``ss x ss`` sub-samples, nothing else.
"""

import cv2
import numpy as np

from runecal.camera import R_from_r


def render_dots(camera, rt, centers, radius, rng, blur=0.6, noise=2.0, paper=200.0, ink=40.0,
                ss=6, shading=None):
    """Area-sampled board circles seen by ``camera``; returns a uint8 image."""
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
