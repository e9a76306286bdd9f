"""Observations: what a calibration consumes (its first stage).

Per view (image) the target points seen and their measured pixel positions. Stages exchange
them as the frozen :class:`Observations`; nothing downstream looks at detector internals.

Symbols: ``V`` views, ``P`` target points, ``N_i`` points seen in view ``i``, ``N`` all
observations (sum of ``N_i``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

__all__ = ["Observations", "observations_from_detections", "synthetic_observations"]


def _as_views(arrs: Iterable[Any], dtype, tail: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    return tuple(np.asarray(a, dtype=dtype).reshape((-1,) + tail) for a in arrs)


@dataclass(frozen=True)
class Observations:
    """Target points seen in each view.

    Attributes
    ----------
    point_index : tuple of V (N_i,) int
        Index of each observed point into the target's point array ``points`` (P, 3).
    q : tuple of V (N_i, 2) float, pixels
        Measured image positions ``(u, v)`` (best estimate of the projected centre).
    image_size : (int, int)
        ``(width, height)`` in pixels.
    weight : tuple of V (N_i,) float
        Relative weight (1 = nominal noise). Default all ones. A weight ``w`` means the point's
        noise standard deviation is ``sigma / w``.
    names : tuple of V str
        Image paths or labels.
    q_ellipse : tuple of V (N_i, 2) float, pixels, or None
        Raw ellipse centres when the detector reports them (kept for reports).
    radius_px : tuple of V (N_i,) float, pixels, or None
        Approximate dot radius in the image (for re-localisation windows).
    """

    point_index: tuple
    q: tuple
    image_size: tuple[int, int]
    weight: tuple = ()
    names: tuple = ()
    q_ellipse: tuple | None = None
    radius_px: tuple | None = None

    def __post_init__(self) -> None:
        pi = _as_views(self.point_index, int, ())
        q = _as_views(self.q, float, (2,))
        if len(pi) != len(q):
            raise ValueError(f"point_index has {len(pi)} views, q has {len(q)}")
        for i, (a, b) in enumerate(zip(pi, q)):
            if len(a) != len(b):
                raise ValueError(f"view {i}: {len(a)} point indices but {len(b)} pixel positions")
            if len(np.unique(a)) != len(a):
                raise ValueError(f"view {i}: a target point is observed twice")
        w = _as_views(self.weight, float, ()) if len(self.weight) else tuple(np.ones(len(a)) for a in pi)
        if len(w) != len(pi) or any(len(a) != len(b) for a, b in zip(w, pi)):
            raise ValueError("weight must have one entry per observation")
        names = tuple(str(n) for n in self.names) if len(self.names) else tuple(f"view{i:03d}" for i in range(len(pi)))
        if len(names) != len(pi):
            raise ValueError(f"names has {len(names)} entries for {len(pi)} views")
        w_, h_ = int(self.image_size[0]), int(self.image_size[1])
        if w_ <= 0 or h_ <= 0:
            raise ValueError(f"image_size must be positive (width, height), got {self.image_size}")
        object.__setattr__(self, "point_index", pi)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "image_size", (w_, h_))
        for name in ("q_ellipse", "radius_px"):
            val = getattr(self, name)
            if val is not None:
                tail = (2,) if name == "q_ellipse" else ()
                val = _as_views(val, float, tail)
                if len(val) != len(pi) or any(len(a) != len(b) for a, b in zip(val, pi)):
                    raise ValueError(f"{name} must have one entry per observation")
                object.__setattr__(self, name, val)

    # -- sizes ---------------------------------------------------------------------------
    @property
    def n_views(self) -> int:
        return len(self.q)

    @property
    def n_observations(self) -> int:
        return int(sum(len(a) for a in self.q))

    def counts(self) -> np.ndarray:
        """(V,) int: points seen per view."""
        return np.array([len(a) for a in self.q], dtype=int)

    # -- flat views ---------------------------------------------------------------------
    def flat(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """All observations stacked.

        Returns
        -------
        view : (N,) int
        point_index : (N,) int
        q : (N, 2) float, pixels
        weight : (N,) float
        """
        if self.n_views == 0:
            return np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)), np.zeros(0)
        view = np.concatenate([np.full(len(a), i) for i, a in enumerate(self.q)]).astype(int)
        return view, np.concatenate(self.point_index), np.concatenate(self.q), np.concatenate(self.weight)

    # -- subsets ------------------------------------------------------------------------
    def select(self, keep: Sequence[np.ndarray], views: Sequence[int] | None = None) -> "Observations":
        """Keep a subset of the observations.

        Parameters
        ----------
        keep : sequence of V (N_i,) bool
            Observations to keep in each view.
        views : sequence of int, optional
            Views to keep (in this order); default all. Applied after ``keep``.
        """
        if len(keep) != self.n_views:
            raise ValueError(f"keep has {len(keep)} masks for {self.n_views} views")
        keep = [np.asarray(k, bool) for k in keep]
        views = list(range(self.n_views)) if views is None else [int(v) for v in views]

        def pick(arrs):
            return None if arrs is None else tuple(arrs[v][keep[v]] for v in views)

        return Observations(point_index=pick(self.point_index), q=pick(self.q), image_size=self.image_size,
                            weight=pick(self.weight), names=tuple(self.names[v] for v in views),
                            q_ellipse=pick(self.q_ellipse), radius_px=pick(self.radius_px))

    def with_q(self, q: Sequence[np.ndarray], keep: Sequence[np.ndarray] | None = None) -> "Observations":
        """Same points, new pixel positions (optionally dropping some), e.g. after re-localisation."""
        obs = Observations(point_index=self.point_index, q=tuple(q), image_size=self.image_size,
                           weight=self.weight, names=self.names, q_ellipse=self.q_ellipse,
                           radius_px=self.radius_px)
        return obs if keep is None else obs.select(keep)


def observations_from_detections(detections: Mapping[str, Any] | Any, target, min_margin: float | None = None,
                                 base: str | None = None) -> Observations:
    """Build observations from a ``detections.json`` document (or an object with ``to_dict()``).

    Each dot of each decoded tag is mapped to its target point with ``target.tag_index`` and
    ``target.dot_index``; dots of tags not on the target are ignored.

    Parameters
    ----------
    detections : dict (the detections.json schema) or an object with ``to_dict()``
    target : runecal.targets.model.Target
    min_margin : float, optional
        Ignore tags whose decoding margin is below this.
    base : str, optional
        Unused; kept for symmetry with the writer (paths are as written in the file).

    Returns
    -------
    Observations
        Views with no usable dot are kept (empty) so view indices match images; the caller
        decides (the robust stage rejects them with a reason).

    Raises
    ------
    ValueError
        If the document is malformed or images have different sizes.
    """
    d = detections.to_dict() if hasattr(detections, "to_dict") else detections
    if not isinstance(d, Mapping) or "images" not in d:
        raise ValueError("detections must be a detections.json document with an 'images' list")
    sizes = {tuple(int(v) for v in im["size"]) for im in d["images"]}
    if len(sizes) > 1:
        raise ValueError(f"all images of a calibration must have one size, got {sorted(sizes)}")
    if not sizes:
        raise ValueError("detections hold no images")
    size = sizes.pop()
    pidx, qs, qe, names, wts = [], [], [], [], []
    for im in d["images"]:
        seen: dict[int, tuple] = {}
        board = im.get("board") if min_margin is None else None
        if board and board.get("point_index") is not None:
            # the detector's own mapping of every dot to a target point
            for k, xy, xe in zip(board["point_index"], board["xy"], board.get("xy_ellipse", board["xy"])):
                if xy is not None and np.all(np.isfinite(xy)) and 0 <= int(k) < len(target.points):
                    seen.setdefault(int(k), (xy, xe))
        for tag in ([] if seen else im.get("tags", [])):
            if min_margin is not None and float(tag.get("margin", np.inf)) < min_margin:
                continue
            ti = target.tag_index(tag["family"], int(tag["id"]))
            if ti is None:
                continue
            for dot in tag.get("dots", []):
                k = target.dot_index(ti, int(dot["layer"]), int(dot["sector"]))
                if k is None or k in seen:
                    continue
                xy = dot["xy"]
                if xy is None or not np.all(np.isfinite(xy)):
                    continue
                seen[k] = (xy, dot.get("xy_ellipse", xy))
        keys = sorted(seen)
        pidx.append(np.array(keys, int))
        qs.append(np.array([seen[k][0] for k in keys], float).reshape(-1, 2))
        qe.append(np.array([seen[k][1] for k in keys], float).reshape(-1, 2))
        wts.append(np.ones(len(keys)))
        names.append(str(im.get("path", f"view{len(names):03d}")))
    return Observations(point_index=tuple(pidx), q=tuple(qs), image_size=size, weight=tuple(wts),
                        names=tuple(names), q_ellipse=tuple(qe))


def synthetic_observations(camera, points: np.ndarray, rt_cam_board: np.ndarray, sigma_px: float,
                           rng: np.random.Generator, margin_px: float = 0.0) -> Observations:
    """Project ``points`` with a known camera and poses, add Gaussian noise, drop points out of frame.

    Parameters
    ----------
    camera : runecal.camera.Camera
        The true camera.
    points : (P, 3) float, mm, board frame
    rt_cam_board : (V, 6) float
        Board -> camera poses.
    sigma_px : float, pixels
        Standard deviation of the noise on each coordinate.
    rng : numpy.random.Generator
    margin_px : float, pixels
        Keep only points at least this far inside the image.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    w, h = camera.size
    pi, qs = [], []
    for rt in np.asarray(rt_cam_board, float).reshape(-1, 6):
        q = camera.project_board(rt, points)
        ok = np.all(np.isfinite(q), axis=1)
        ok &= (q[:, 0] >= -0.5 + margin_px) & (q[:, 0] <= w - 0.5 - margin_px)
        ok &= (q[:, 1] >= -0.5 + margin_px) & (q[:, 1] <= h - 0.5 - margin_px)
        idx = np.flatnonzero(ok)
        pi.append(idx)
        qs.append(q[idx] + rng.normal(0.0, sigma_px, (len(idx), 2)))
    return Observations(point_index=tuple(pi), q=tuple(qs), image_size=camera.size)
