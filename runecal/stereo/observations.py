"""What a rig calibration consumes: per image pair, the target points each camera saw.

Every point seen by *either* camera is kept (a point seen only by the right camera still
constrains the right intrinsics, the rig transform and that pair's board pose), so the two
cameras of a pair hold independent index lists. A pair in which one camera saw nothing keeps an
empty list for it.

Symbols: ``V`` pairs, ``P`` target points, ``N_i`` / ``M_i`` points seen by the left / right
camera in pair ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..camera import Camera, transform_points

__all__ = ["RigObservations", "synthetic_rig_observations", "pair_paths"]


def _views(arrs, dtype, tail) -> tuple[np.ndarray, ...]:
    return tuple(np.asarray(a, dtype=dtype).reshape((-1,) + tail) for a in arrs)


@dataclass(frozen=True)
class RigObservations:
    """Target points seen by the two cameras of a rig, pair by pair.

    Attributes
    ----------
    point_index_left : tuple of V (N_i,) int
        Indices into the target's points (P, 3) seen by the left camera in pair ``i``.
    q_left : tuple of V (N_i, 2) float, pixels, left image
    point_index_right : tuple of V (M_i,) int
    q_right : tuple of V (M_i, 2) float, pixels, right image
    size_left, size_right : (int, int)
        Image ``(width, height)`` of each camera, pixels.
    names : tuple of V str
        Pair labels (usually ``"left/img.png|right/img.png"`` or the common stem).
    """

    point_index_left: tuple
    q_left: tuple
    point_index_right: tuple
    q_right: tuple
    size_left: tuple[int, int]
    size_right: tuple[int, int]
    names: tuple = ()

    def __post_init__(self) -> None:
        pl, ql = _views(self.point_index_left, int, ()), _views(self.q_left, float, (2,))
        pr, qr = _views(self.point_index_right, int, ()), _views(self.q_right, float, (2,))
        if not (len(pl) == len(ql) == len(pr) == len(qr)):
            raise ValueError(f"left/right index and pixel lists must have one entry per pair, got "
                             f"{len(pl)}, {len(ql)}, {len(pr)}, {len(qr)}")
        for side, P, Q in (("left", pl, ql), ("right", pr, qr)):
            for i, (a, b) in enumerate(zip(P, Q)):
                if len(a) != len(b):
                    raise ValueError(f"pair {i} {side}: {len(a)} point indices but {len(b)} pixel positions")
                if len(np.unique(a)) != len(a):
                    raise ValueError(f"pair {i} {side}: a target point is observed twice")
                if len(a) and a.min() < 0:
                    raise ValueError(f"pair {i} {side}: negative point index")
        names = tuple(str(n) for n in self.names) if len(self.names) else tuple(f"pair{i:03d}" for i in range(len(pl)))
        if len(names) != len(pl):
            raise ValueError(f"names has {len(names)} entries for {len(pl)} pairs")
        for nm in ("size_left", "size_right"):
            s = getattr(self, nm)
            w, h = int(s[0]), int(s[1])
            if w <= 0 or h <= 0:
                raise ValueError(f"{nm} must be positive (width, height), got {s}")
            object.__setattr__(self, nm, (w, h))
        object.__setattr__(self, "point_index_left", pl)
        object.__setattr__(self, "q_left", ql)
        object.__setattr__(self, "point_index_right", pr)
        object.__setattr__(self, "q_right", qr)
        object.__setattr__(self, "names", names)

    @property
    def n_pairs(self) -> int:
        return len(self.q_left)

    def counts(self) -> np.ndarray:
        """(V, 2) int: points seen by the left and right camera in each pair."""
        return np.array([[len(a), len(b)] for a, b in zip(self.q_left, self.q_right)], int).reshape(-1, 2)

    def side(self, which: str) -> tuple[tuple, tuple, tuple[int, int]]:
        """``(point_index, q, size)`` of ``"left"`` or ``"right"``."""
        if which == "left":
            return self.point_index_left, self.q_left, self.size_left
        if which == "right":
            return self.point_index_right, self.q_right, self.size_right
        raise ValueError(f"which must be 'left' or 'right', got {which!r}")

    def common(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points of pair ``i`` seen by both cameras.

        Returns
        -------
        point_index : (C,) int
        q_left, q_right : (C, 2) float, pixels
        """
        a, b = self.point_index_left[i], self.point_index_right[i]
        common, ia, ib = np.intersect1d(a, b, assume_unique=True, return_indices=True)
        return common, self.q_left[i][ia], self.q_right[i][ib]

    def select(self, pairs: Sequence[int]) -> "RigObservations":
        """Keep the given pairs (in this order)."""
        pairs = [int(p) for p in pairs]
        return RigObservations(
            point_index_left=tuple(self.point_index_left[p] for p in pairs),
            q_left=tuple(self.q_left[p] for p in pairs),
            point_index_right=tuple(self.point_index_right[p] for p in pairs),
            q_right=tuple(self.q_right[p] for p in pairs),
            size_left=self.size_left, size_right=self.size_right,
            names=tuple(self.names[p] for p in pairs))

    @classmethod
    def from_mono(cls, left: Any, right: Any, names: Sequence[str] | None = None) -> "RigObservations":
        """Pair two per-camera observation sets view by view.

        Parameters
        ----------
        left, right : runecal.calibrate.Observations (or any object with ``point_index``, ``q``,
            ``image_size`` and ``names``), with the same number of views in pair order.
        names : sequence of V str, optional
            Pair labels (default ``"<left name>|<right name>"``).
        """
        if len(left.q) != len(right.q):
            raise ValueError(f"left has {len(left.q)} views, right {len(right.q)}: pair them first")
        if names is None:
            ln = getattr(left, "names", None) or [f"left{i:03d}" for i in range(len(left.q))]
            rn = getattr(right, "names", None) or [f"right{i:03d}" for i in range(len(right.q))]
            names = [f"{a}|{b}" for a, b in zip(ln, rn)]
        return cls(point_index_left=tuple(left.point_index), q_left=tuple(left.q),
                   point_index_right=tuple(right.point_index), q_right=tuple(right.q),
                   size_left=tuple(left.image_size), size_right=tuple(right.image_size), names=tuple(names))


def synthetic_rig_observations(cam_left: Camera, cam_right: Camera, rt_right_left: np.ndarray,
                               points: np.ndarray, rt_left_board: np.ndarray, sigma_px: float,
                               rng: np.random.Generator, margin_px: float = 0.0,
                               drop_left: Sequence[int] = (), drop_right: Sequence[int] = ()) -> RigObservations:
    """Project target points through a known rig, add Gaussian noise, drop points out of frame.

    Parameters
    ----------
    cam_left, cam_right : Camera
        True cameras.
    rt_right_left : (6,) float
        True left -> right transform (rad, mm).
    points : (P, 3) float, mm, board frame
    rt_left_board : (V, 6) float
        True board -> left camera pose of each pair.
    sigma_px : float, pixels
        Noise standard deviation on each coordinate (per coordinate, not per point).
    rng : numpy.random.Generator
    margin_px : float, pixels
        Keep only points at least this far inside the image.
    drop_left, drop_right : sequence of int
        Pairs in which that camera "misses the board" entirely (no observation).

    Returns
    -------
    RigObservations
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    if not sigma_px >= 0:
        raise ValueError(f"sigma_px must be >= 0, got {sigma_px}")
    from .geometry import compose_rt

    points = np.asarray(points, float)
    poses = np.asarray(rt_left_board, float).reshape(-1, 6)
    out: dict[str, list] = {"pl": [], "ql": [], "pr": [], "qr": []}
    for v, rt in enumerate(poses):
        for cam, rt_cam, drop, kp, kq in ((cam_left, rt, drop_left, "pl", "ql"),
                                          (cam_right, compose_rt(rt_right_left, rt), drop_right, "pr", "qr")):
            p_cam = transform_points(rt_cam, points)
            q = cam.project(p_cam)
            w, h = cam.size
            ok = np.all(np.isfinite(q), axis=1) & (p_cam[:, 2] > 0)
            ok &= (q[:, 0] >= -0.5 + margin_px) & (q[:, 0] <= w - 0.5 - margin_px)
            ok &= (q[:, 1] >= -0.5 + margin_px) & (q[:, 1] <= h - 0.5 - margin_px)
            if v in set(int(d) for d in drop):
                ok[:] = False
            idx = np.flatnonzero(ok)
            out[kp].append(idx)
            out[kq].append(q[idx] + rng.normal(0.0, sigma_px, (len(idx), 2)))
    return RigObservations(point_index_left=tuple(out["pl"]), q_left=tuple(out["ql"]),
                           point_index_right=tuple(out["pr"]), q_right=tuple(out["qr"]),
                           size_left=cam_left.size, size_right=cam_right.size)


def pair_paths(left: Sequence[str], right: Sequence[str], by: str = "auto") -> tuple[list[tuple[str, str]], list[str]]:
    """Pair left and right image paths by file name or by order.

    Parameters
    ----------
    left, right : sequence of str
        Image paths of each camera.
    by : {"auto", "name", "order"}
        ``name``: pair files with the same file name (or the same stem once a trailing
        ``left``/``right``/``l``/``r``/``0``/``1`` camera tag is removed); ``order``: the i-th with
        the i-th after sorting; ``auto``: by name when every file finds a partner, else by order
        when both lists have the same length.

    Returns
    -------
    pairs : list of (left_path, right_path)
    unpaired : list of str
        Files that found no partner (empty for ``order``).

    Raises
    ------
    ValueError
        If ``by`` is unknown, or pairing by order is asked for lists of different lengths.
    """
    import os
    import re

    if by not in ("auto", "name", "order"):
        raise ValueError(f"by must be 'auto', 'name' or 'order', got {by!r}")

    def key(p: str) -> str:
        stem = os.path.splitext(os.path.basename(p))[0].lower()
        return re.sub(r"([_\-. ]?(left|right|cam[01]|l|r))$", "", stem) or stem

    left, right = sorted(left), sorted(right)
    if by in ("auto", "name"):
        kl = {key(p): p for p in left}
        kr = {key(p): p for p in right}
        if len(kl) == len(left) and len(kr) == len(right):
            common = sorted(set(kl) & set(kr))
            unpaired = [kl[k] for k in sorted(set(kl) - set(kr))] + [kr[k] for k in sorted(set(kr) - set(kl))]
            if by == "name" or (common and not unpaired):
                return [(kl[k], kr[k]) for k in common], unpaired
        elif by == "name":
            raise ValueError("pairing by name is ambiguous: two files of one camera share a name")
    if len(left) != len(right):
        raise ValueError(f"cannot pair by order: {len(left)} left and {len(right)} right images")
    return list(zip(left, right)), []
