"""The calibration loop's hook on real images: re-localise dots with the current model and pose.

:func:`image_relocalizer` builds the ``relocalize(camera, rt_cam_board) -> Observations``
callable that :func:`runecal.calibrate.calibrate` drives. Two image steps:

``method='model'`` (default): :func:`runecal.loop.refine.refine_dots`, a blurred-disc model
fitted in the *distorted* image with every pixel mapped to the board plane through the current
camera and pose; the result is the projected circle centre by construction (no ellipse, no
ellipse-centre bias, the blur in the domain where it happens). No re-detection.

``method='conic'``: :func:`runecal.loop.conic.relocalize` (re-detect, undistort each dot's
neighbourhood, re-fit the conic there, remove the perspective bias with the pose, map back).
Kept for comparison: on rendered sessions it makes the calibration worse (its isotropic blur
model in undistorted pixels is wrong under strong distortion; reports/calibration.md).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import numpy as np

from ..camera import Camera, transform_points
from ..observations import Observations

__all__ = ["image_relocalizer"]


def _read_gray(path: str) -> np.ndarray:
    from ..imageio import read_image

    return read_image(path, flags="gray")  # header size checked before decoding


def _on_plane(rt, points, design_xyz, design_radius, idx):
    """The dots of one view as :func:`refine_dots` takes them: centres on the board plane z = 0.

    With the target model's ``points`` (a printed sheet that is scaled or bowed: z != 0, x and y
    off the design), each dot is moved along its camera ray onto the plane z = 0 and its radius
    scaled by the same ratio of distances, so that it projects exactly where the model puts it
    and looks (to first order) as large. The fit's centre offset and radius scale absorb the rest
    (the sheet's local tilt: about a degree at the edge of an A4 sheet bowed by 1.5 mm). Without
    ``points`` (or without a pose): the design dots.
    """
    xyz, rad = design_xyz[idx], design_radius[idx]
    if points is None or not np.all(np.isfinite(rt)) or len(idx) == 0:
        return xyz, rad
    from ..camera import R_from_r

    P = points[idx]
    R = R_from_r(rt[:3])
    C = -R.T @ rt[3:]  # the camera centre in the board frame
    d = P - C
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -C[2] / d[:, 2]  # the ray C + lam d meets z = 0
    flat = P[:, 2] == 0.0  # on the plane already (a flat sheet, a print scale): as they are
    good = np.isfinite(lam) & (lam > 0) & ~flat
    lam = np.where(good, lam, 1.0)
    on = C + lam[:, None] * d
    on[:, 2] = 0.0
    on = np.where(good[:, None], on, np.where(flat[:, None], P, xyz))
    # the dot's distance grows by lam on the plane: its radius there too
    return on, rad * lam


def _refine_view(image: Callable[[], np.ndarray], camera, rt, xyz, radius, rp):
    """The ``model`` step of one view: its dots refined in ``image()`` (None, without reading it,
    for a view without a pose or dots)."""
    from .refine import refine_dots

    if not np.all(np.isfinite(rt)) or len(xyz) == 0:
        return None
    return refine_dots(image(), camera, rt, xyz, radius, rp)


def _refine_task(args):
    """Worker-process form of :func:`_refine_view` (the image read from its path there)."""
    path, camera, rt, xyz, radius, rp = args
    return _refine_view(lambda: _read_gray(path), camera, rt, xyz, radius, rp)


def image_relocalizer(images: Sequence[str] | Callable[[int], np.ndarray], target, initial: Observations,
                      jobs: int = 1, params=None, method: str = "model",
                      weighted: bool = False, progress: bool = False,
                      responses: Sequence[str] | None = None) -> Callable[[Camera, np.ndarray], Observations]:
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
        Worker processes for ``model`` with image paths (the fit is GIL-bound numpy), threads
        otherwise.
    params : runecal.loop.refine.RefineParams (``model``) or
        runecal.detect.dots.EllipseParams (``conic``), optional
    method : {'model', 'conic'}
        The image step (module docstring).
    weighted : bool
        ``model`` only: weight each dot by ``median(sigma) / sigma`` of its predicted centre
        error (:attr:`RefinedDots.centre_sigma_px`, clipped to 0.25..2), so small, blurred or
        crowded dots count less. Off by default (the robust stage assumes one noise level).
    progress : bool
        On a terminal, a bar over the views for each call (one per loop pass).
    responses : sequence of V str, optional
        ``model`` only: each view's tone response as its detection chose it
        (``ImageDetections.response``: ``'linear'``, ``'srgb'``, ``'gamma:<g>'``), undone before
        the fit (the blurred-disc model is in linear light). Default: every view linear.

    Returns
    -------
    callable
        ``(camera, rt_cam_board (V, 6)) -> Observations``; views with NaN poses keep their
        previous observations, dots that fail to re-localise are dropped for that pass.
    """
    if method not in ("model", "conic"):
        raise ValueError(f"method must be 'model' or 'conic', got {method!r}")
    if isinstance(images, Sequence) and len(images) != initial.n_views:
        raise ValueError(f"{len(images)} images for {initial.n_views} views")
    cache: dict[int, np.ndarray] = {}

    def unchanged(v: int):
        """A view's entry when it is not re-measured: its initial dots, all kept, its weights."""
        return initial.q[v], np.ones(len(initial.point_index[v]), bool), initial.weight[v]

    def load(i: int) -> np.ndarray:
        if callable(images):
            return images(i)
        if i not in cache:
            cache[i] = _read_gray(images[i])
        return cache[i]

    if method == "model":
        from .refine import RefineParams

        rp = RefineParams() if params is None else params
        if not isinstance(rp, RefineParams):
            raise TypeError(f"method 'model' needs RefineParams, got {type(rp).__name__}")
        if responses is not None and len(responses) != initial.n_views:
            raise ValueError(f"{len(responses)} responses for {initial.n_views} views")
        from dataclasses import replace as _replace

        rps = [rp if responses is None or responses[v] in (None, "", rp.response) else
               _replace(rp, response=responses[v]) for v in range(initial.n_views)]

        def one(args):
            v, camera, rt, pts = args
            idx = initial.point_index[v]
            xyz, rad = _on_plane(rt, pts, target.dot_xyz, target.dot_radius, idx)
            return finish(v, _refine_view(lambda: load(v), camera, rt, xyz, rad, rps[v]))

        def finish(v, r):
            w0 = initial.weight[v]
            if r is None:
                return unchanged(v)
            ok = r.ok & np.all(np.isfinite(r.xy), axis=1)
            w = w0
            if weighted and ok.any():
                s = r.centre_sigma_px
                w = np.where(ok, np.clip(np.nanmedian(s[ok]) / np.where(ok, s, 1.0), 0.25, 2.0), w0)
            return np.where(ok[:, None], r.xy, initial.q[v]), ok, w
    else:
        from .conic import relocalize as _reloc

        kw = {} if params is None else {"params": params}

        def one(args):
            v, camera, rt, pts = args
            idx = initial.point_index[v]
            if not np.all(np.isfinite(rt)) or len(idx) == 0:
                return unchanged(v)
            p = (target.dot_xyz if pts is None else pts)[idx]
            approx = camera.project_board(rt, p)
            z = transform_points(rt, p)[:, 2]
            rad = target.dot_radius[idx] * camera.fx / np.maximum(z, 1e-9)
            xy, _, _, ok = _reloc(load(v), camera, approx, rad, rt, **kw)
            ok &= np.all(np.isfinite(xy), axis=1)
            return np.where(ok[:, None], xy, initial.q[v]), ok, initial.weight[v]

    use_procs = method == "model" and not callable(images) and jobs > 1

    passes = [0]

    def hook(camera: Camera, rt_cam_board: np.ndarray, points: np.ndarray | None = None) -> Observations:
        from ..detect.pipeline import progress_bar

        if points is not None:
            points = np.asarray(points, float)
            if points.shape != np.shape(target.dot_xyz):
                raise ValueError(f"points must be {np.shape(target.dot_xyz)} (the target's dots), got {points.shape}")
        # views with NaN poses keep their observations: only the others are re-measured
        todo = np.flatnonzero(np.all(np.isfinite(rt_cam_board), axis=1))
        tasks = [(v, camera, rt_cam_board[v], points) for v in range(initial.n_views)]
        if 2 * len(todo) >= initial.n_views:
            passes[0] += 1
            desc = f"loop pass {passes[0]}"
        else:  # the calibration's convergence probe re-measures a few views
            desc = f"loop check ({len(todo)} views)"
        bar = progress_bar(len(todo), desc, unit="view", enabled=progress)

        def ticked(results):
            for r in results:
                if bar is not None:
                    bar.update(1)
                yield r
        run = [tasks[v] for v in todo]
        if use_procs:
            # worker processes: the model fit is many small numpy operations (GIL-bound)
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
            ptasks = [(str(images[v]), camera, rt,
                       *_on_plane(rt, pts, target.dot_xyz, target.dot_radius, initial.point_index[v]), rps[v])
                      for v, camera, rt, pts in run]
            try:
                with ProcessPoolExecutor(max_workers=int(jobs), mp_context=ctx) as ex:
                    refined = list(ticked(ex.map(_refine_task, ptasks)))
            finally:
                if bar is not None:
                    bar.close()
            done = {v: finish(v, r) for (v, _, _, _), r in zip(run, refined)}
        else:
            try:
                if jobs > 1:
                    from concurrent.futures import ThreadPoolExecutor

                    with ThreadPoolExecutor(max_workers=int(jobs)) as ex:
                        done = dict(zip(todo.tolist(), ticked(ex.map(one, run))))
                else:
                    done = dict(zip(todo.tolist(), ticked(one(t) for t in run)))
            finally:
                if bar is not None:
                    bar.close()
        out = [done[v] if v in done else unchanged(v) for v in range(initial.n_views)]
        # the same points with their detection evidence, re-measured
        new = dataclasses.replace(initial, q=tuple(o[0] for o in out), weight=tuple(o[2] for o in out))
        return new.select([o[1] for o in out])

    # the model fit's centres depend on the camera only through the outline's local shape: the
    # calibration may probe a few views for convergence (runecal.calibrate.solve._probe_shift);
    # the conic re-fit's bias correction depends on the model directly
    hook.probe_convergence = method == "model"
    # the hook takes the current target model's points (a deformed sheet) as a third argument
    hook.takes_points = True
    return hook
