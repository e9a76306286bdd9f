"""What an N-camera rig calibration consumes: per frame and per camera, the target points seen.

A *frame* is one instant at which every camera of the rig may have taken a picture of the
(static for that instant) board. Any camera may miss any frame, or see only part of the
board; every dot seen by any camera is kept, so each (frame, camera) holds its own index list
(empty when that camera saw nothing or took no picture).

Symbols: ``F`` frames, ``C`` cameras, ``P`` target points, ``N_fc`` points seen by camera
``c`` in frame ``f``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..camera import Camera, compose_rt, transform_points

__all__ = ["FrameObservations", "frame_key", "match_frames", "synthetic_frame_observations"]


@dataclass(frozen=True)
class FrameObservations:
    """Target points seen by the cameras of a rig, frame by frame.

    Attributes
    ----------
    camera_names : tuple of C str
        Unique camera labels, in the rig's order.
    sizes : tuple of C (int, int)
        Image ``(width, height)`` of each camera, pixels.
    point_index : tuple of F tuples of C (N_fc,) int
        Indices into the target's points (P, 3) seen by camera ``c`` in frame ``f``.
    q : tuple of F tuples of C (N_fc, 2) float, pixels, that camera's image
    frame_names : tuple of F str
        Frame labels (the matched file stem, usually).
    """

    camera_names: tuple
    sizes: tuple
    point_index: tuple
    q: tuple
    frame_names: tuple = ()

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.camera_names)
        C = len(names)
        if C < 1:
            raise ValueError("a rig needs at least one camera")
        if len(set(names)) != C:
            raise ValueError(f"camera names must be unique, got {list(names)}")
        sizes = []
        for s in self.sizes:
            w, h = int(s[0]), int(s[1])
            if w <= 0 or h <= 0:
                raise ValueError(f"image sizes must be positive (width, height), got {s}")
            sizes.append((w, h))
        if len(sizes) != C:
            raise ValueError(f"{len(sizes)} image sizes for {C} cameras")
        if len(self.point_index) != len(self.q):
            raise ValueError(f"point_index has {len(self.point_index)} frames, q {len(self.q)}")
        pi_all, q_all = [], []
        for f, (pf, qf) in enumerate(zip(self.point_index, self.q)):
            if len(pf) != C or len(qf) != C:
                raise ValueError(f"frame {f}: need one entry per camera ({C}), got {len(pf)} and {len(qf)}")
            pis, qs = [], []
            for c in range(C):
                a = np.asarray(pf[c], dtype=int).reshape(-1)
                b = np.asarray(qf[c], dtype=float).reshape(-1, 2)
                if len(a) != len(b):
                    raise ValueError(f"frame {f} camera {names[c]}: {len(a)} point indices but {len(b)} pixels")
                if len(np.unique(a)) != len(a):
                    raise ValueError(f"frame {f} camera {names[c]}: a target point is observed twice")
                if len(a) and a.min() < 0:
                    raise ValueError(f"frame {f} camera {names[c]}: negative point index")
                pis.append(a)
                qs.append(b)
            pi_all.append(tuple(pis))
            q_all.append(tuple(qs))
        F = len(pi_all)
        fn = tuple(str(n) for n in self.frame_names) if len(self.frame_names) else tuple(
            f"frame{i:03d}" for i in range(F))
        if len(fn) != F:
            raise ValueError(f"frame_names has {len(fn)} entries for {F} frames")
        object.__setattr__(self, "camera_names", names)
        object.__setattr__(self, "sizes", tuple(sizes))
        object.__setattr__(self, "point_index", tuple(pi_all))
        object.__setattr__(self, "q", tuple(q_all))
        object.__setattr__(self, "frame_names", fn)

    @property
    def n_frames(self) -> int:
        return len(self.q)

    @property
    def n_cameras(self) -> int:
        return len(self.camera_names)

    def counts(self) -> np.ndarray:
        """(F, C) int: points seen by each camera in each frame."""
        return np.array([[len(a) for a in pf] for pf in self.point_index], int).reshape(-1, self.n_cameras)

    def camera_index(self, name: str) -> int:
        """Index of the camera called ``name``.

        Raises
        ------
        ValueError
            If there is no such camera.
        """
        try:
            return self.camera_names.index(str(name))
        except ValueError:
            raise ValueError(f"no camera {name!r} (have: {', '.join(self.camera_names)})") from None

    def common(self, f: int, a: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points of frame ``f`` seen by both cameras ``a`` and ``b``.

        Returns
        -------
        point_index : (M,) int
        q_a, q_b : (M, 2) float, pixels
        """
        ia_, ib_ = self.point_index[f][a], self.point_index[f][b]
        common, ia, ib = np.intersect1d(ia_, ib_, assume_unique=True, return_indices=True)
        return common, self.q[f][a][ia], self.q[f][b][ib]

    def select_frames(self, frames: Sequence[int]) -> "FrameObservations":
        """Keep the given frames (in this order)."""
        frames = [int(f) for f in frames]
        return FrameObservations(self.camera_names, self.sizes, tuple(self.point_index[f] for f in frames),
                                 tuple(self.q[f] for f in frames), tuple(self.frame_names[f] for f in frames))

    def select_cameras(self, cameras: Sequence[int | str]) -> "FrameObservations":
        """Keep the given cameras (indices or names, in this order); every frame is kept."""
        idx = [c if isinstance(c, (int, np.integer)) else self.camera_index(c) for c in cameras]
        return FrameObservations(tuple(self.camera_names[c] for c in idx), tuple(self.sizes[c] for c in idx),
                                 tuple(tuple(pf[c] for c in idx) for pf in self.point_index),
                                 tuple(tuple(qf[c] for c in idx) for qf in self.q), self.frame_names)


# ------------------------------------------------------------------------------------------
# Matching files of several cameras into frames
# ------------------------------------------------------------------------------------------

_SPLIT = re.compile(r"[_\-. ]+")


def frame_key(stem: str, camera_name: str = "", constant: frozenset = frozenset()) -> str:
    """The frame key of one file stem: its tokens without the camera's name and constant words.

    The stem is split at ``_ - . space``; a token equal (case-insensitively) to the camera's
    name, or in ``constant`` (non-numeric tokens shared by every file of that camera, such as
    ``img`` or ``left``), is dropped. ``cam0_0001`` and ``cam1_0001`` (cameras ``cam0``,
    ``cam1``) both give ``0001``; ``img_0001`` in two folders gives ``0001``; a timestamp stem
    is its own key.
    """
    toks = [t for t in _SPLIT.split(stem.lower()) if t]
    name = camera_name.lower()
    keep = [t for t in toks if t != name and t not in constant]
    if not keep and toks:  # never reduce a stem to nothing (e.g. a camera's only file)
        keep = [t for t in toks if t != name] or toks
    return "_".join(keep)


def match_frames(files: Sequence[Sequence[str]], camera_names: Sequence[str]) -> tuple[list[str], list[list[int]]]:
    """Group the files of several cameras into frames by their stems.

    Parameters
    ----------
    files : sequence of C sequences of str
        Each camera's file paths (images, or names recorded in a detections file).
    camera_names : sequence of C str

    Returns
    -------
    keys : list of F str
        Frame keys, sorted (numerically when every key is a number).
    index : list of F lists of C int
        ``index[f][c]``: position of frame ``f``'s file in ``files[c]``, or -1 when that camera
        has no file for the frame.

    Raises
    ------
    ValueError
        If two files of one camera give the same key (the names cannot be matched), or the
        lengths disagree.
    """
    if len(files) != len(camera_names):
        raise ValueError(f"{len(files)} file lists for {len(camera_names)} cameras")
    per_cam: list[dict[str, int]] = []
    for c, (fl, name) in enumerate(zip(files, camera_names)):
        stems = [os.path.splitext(os.path.basename(str(p)))[0] for p in fl]
        tok_sets = [set(t for t in _SPLIT.split(s.lower()) if t) for s in stems]
        constant = frozenset(t for t in (set.intersection(*tok_sets) if tok_sets else set()) if not t.isdigit())
        keys: dict[str, int] = {}
        for i, s in enumerate(stems):
            k = frame_key(s, str(name), constant)
            if k in keys:
                raise ValueError(f"camera {name}: {fl[keys[k]]} and {fl[i]} give the same frame key {k!r}; "
                                 "name the files so that each frame has one file per camera")
            keys[k] = i
        per_cam.append(keys)
    all_keys = set().union(*[set(d) for d in per_cam]) if per_cam else set()
    if all(k.isdigit() for k in all_keys):
        order = sorted(all_keys, key=lambda k: (int(k), k))
    else:
        order = sorted(all_keys)
    index = [[per_cam[c].get(k, -1) for c in range(len(files))] for k in order]
    return order, index


# ------------------------------------------------------------------------------------------
# Synthetic observations
# ------------------------------------------------------------------------------------------

def synthetic_frame_observations(cameras: Sequence[Camera], rt_cam_ref: np.ndarray, points: np.ndarray,
                                 rt_ref_board: np.ndarray, sigma_px: float, rng: np.random.Generator,
                                 names: Sequence[str] | None = None, margin_px: float = 0.0,
                                 drop: Sequence[tuple[int, int]] = ()) -> FrameObservations:
    """Project target points through a known rig, add Gaussian noise, drop points out of frame.

    Parameters
    ----------
    cameras : sequence of C Camera
        True cameras.
    rt_cam_ref : (C, 6) float
        True reference -> camera transforms (Rodrigues rad, mm); the reference camera's row is zero.
    points : (P, 3) float, mm, board frame
    rt_ref_board : (F, 6) float
        True board -> reference-camera pose of each frame.
    sigma_px : float, pixels
        Noise standard deviation on each coordinate (per coordinate, not per point).
    rng : numpy.random.Generator
    names : sequence of C str, optional
        Camera names (default ``cam0``, ``cam1``, ...).
    margin_px : float, pixels
        Keep only points at least this far inside the image.
    drop : sequence of (frame, camera)
        Views in which that camera takes no picture (no observation).

    Returns
    -------
    FrameObservations
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    if not sigma_px >= 0:
        raise ValueError(f"sigma_px must be >= 0, got {sigma_px}")
    rt_cam_ref = np.asarray(rt_cam_ref, float).reshape(-1, 6)
    if len(rt_cam_ref) != len(cameras):
        raise ValueError(f"rt_cam_ref has {len(rt_cam_ref)} rows for {len(cameras)} cameras")
    points = np.asarray(points, float)
    poses = np.asarray(rt_ref_board, float).reshape(-1, 6)
    dropped = {(int(f), int(c)) for f, c in drop}
    PI, Q = [], []
    for f, rt in enumerate(poses):
        pis, qs = [], []
        for c, cam in enumerate(cameras):
            rt_cb = compose_rt(rt_cam_ref[c], rt)
            p_cam = transform_points(rt_cb, points)
            q = cam.project(p_cam)
            w, h = cam.size
            ok = np.all(np.isfinite(q), axis=1) & (p_cam[:, 2] > 0)
            ok &= (q[:, 0] >= -0.5 + margin_px) & (q[:, 0] <= w - 0.5 - margin_px)
            ok &= (q[:, 1] >= -0.5 + margin_px) & (q[:, 1] <= h - 0.5 - margin_px)
            if (f, c) in dropped:
                ok[:] = False
            idx = np.flatnonzero(ok)
            pis.append(idx)
            qs.append(q[idx] + rng.normal(0.0, sigma_px, (len(idx), 2)))
        PI.append(tuple(pis))
        Q.append(tuple(qs))
    names = tuple(names) if names is not None else tuple(f"cam{c}" for c in range(len(cameras)))
    return FrameObservations(names, tuple(cam.size for cam in cameras), tuple(PI), tuple(Q))
