"""The stage-3 hook on real images: re-localise dots with the current model and pose.

:func:`image_relocalizer` wraps ``runecal.detect.centers.relocalize`` (undistort each dot's
neighbourhood with the current model, re-fit the conic where it is a true conic, remove the
perspective bias with the current pose, map back through the distortion) into the
``relocalize(camera, rt_cam_board) -> Observations`` callable that
:func:`runecal.calibrate.calibrate` drives.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from ..camera import Camera, transform_points
from .observations import Observations

__all__ = ["image_relocalizer"]


def image_relocalizer(images: Sequence[str] | Callable[[int], np.ndarray], target, initial: Observations,
                      jobs: int = 1, params=None) -> Callable[[Camera, np.ndarray], Observations]:
    """Build the re-localisation hook for a set of images.

    Parameters
    ----------
    images : sequence of V paths, or callable ``i -> (H, W) image``
        The images of the views, in the order of ``initial``.
    target : runecal.targets.model.Target
        Its ``dot_xyz`` (mm) and ``dot_radius`` (mm) give each dot's predicted position and size.
    initial : Observations
        The dots each view saw in the first detection (the loop re-localises those).
    jobs : int
        Threads (the image work releases the GIL in OpenCV/numpy).
    params : runecal.detect.ellipses.EllipseParams, optional

    Returns
    -------
    callable
        ``(camera, rt_cam_board (V, 6)) -> Observations``; views with NaN poses keep their
        previous observations, dots that fail to re-localise are dropped for that pass.
    """
    from ..detect.centers import relocalize as _reloc

    if isinstance(images, Sequence) and len(images) != initial.n_views:
        raise ValueError(f"{len(images)} images for {initial.n_views} views")
    cache: dict[int, np.ndarray] = {}

    def load(i: int) -> np.ndarray:
        if callable(images):
            return images(i)
        if i not in cache:
            import cv2

            img = cv2.imread(str(images[i]), cv2.IMREAD_GRAYSCALE)
            if img is None:
                from ..errors import InputFileError

                raise InputFileError(f"cannot read image {images[i]}")
            cache[i] = img
        return cache[i]

    kw = {} if params is None else {"params": params}

    def one(args):
        v, camera, rt = args
        idx = initial.point_index[v]
        if not np.all(np.isfinite(rt)) or len(idx) == 0:
            return initial.q[v], np.ones(len(idx), bool)
        p = target.dot_xyz[idx]
        approx = camera.project_board(rt, p)
        z = transform_points(rt, p)[:, 2]
        rad = target.dot_radius[idx] * camera.fx / np.maximum(z, 1e-9)
        xy, _, _, ok = _reloc(load(v), camera, approx, rad, rt, **kw)
        ok &= np.all(np.isfinite(xy), axis=1)
        return np.where(ok[:, None], xy, initial.q[v]), ok

    def hook(camera: Camera, rt_cam_board: np.ndarray) -> Observations:
        tasks = [(v, camera, rt_cam_board[v]) for v in range(initial.n_views)]
        if jobs > 1:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(max_workers=int(jobs)) as ex:
                out = list(ex.map(one, tasks))
        else:
            out = [one(t) for t in tasks]
        return initial.with_q([o[0] for o in out], keep=[o[1] for o in out])

    return hook
