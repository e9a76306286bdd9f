"""Observations: the target points seen in each view, as every calibration stage exchanges them.

Per view (image) the target points seen, their measured pixel positions, a weight per point
and, when the detector reported it, each point's detection evidence (the dot's ellipse-fit
residual, its tag's decoding errors, erasures and margin). The detector's output becomes
:class:`Observations` through :func:`observations_from_detections` (a ``detections.json``
document or the in-memory detections); chessboard corners, mrcal's board observations and
synthetic projections are built directly. Mono calibration, stereo and rig solves, and the
check read nothing else of the detector.

The evidence is carried and reported; no solve reads it. The ``weight`` is an input of the
solves (the noise of a point is ``sigma / weight``); the robust stage returns the observations
with the weight of every rejected point set to 0 (:meth:`Observations.with_robust_weight`), and
:meth:`Observations.weight_summary` reports how many were down-weighted or rejected.

Symbols: ``V`` views, ``P`` target points, ``N_i`` points seen in view ``i``, ``N`` all
observations (sum of ``N_i``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

__all__ = ["Observations", "WeightSummary", "observations_from_detections", "synthetic_observations"]

#: Evidence fields of :class:`Observations`: name -> (dtype, value when unknown).
EVIDENCE_FIELDS = {"dot_residual_px": (float, np.nan), "tag_errors": (int, -1), "tag_erasures": (int, -1),
                   "tag_margin": (int, -1), "dot_radius_px": (float, np.nan)}


def _as_views(arrs: Iterable[Any], dtype, tail: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    return tuple(np.asarray(a, dtype=dtype).reshape((-1,) + tail) for a in arrs)


#: ``WeightSummary.n_down_weighted`` counts the points weighted under this fraction of the median.
DOWN_WEIGHTED = 0.5


@dataclass(frozen=True)
class WeightSummary:
    """How the weights of a set of observations stand (after the robust stage: its verdicts,
    and the noise model's relative weights, ``CalibrationParams.view_noise``).

    Attributes
    ----------
    n_observations : int
    n_down_weighted : int
        Points weighted under :data:`DOWN_WEIGHTED` times the median weight of the kept points
        (measured at least twice as noisy as the typical point).
    n_rejected : int
        Points with weight 0 (left out of the solve).
    weight_range : (float, float)
        5th and 95th percentiles of the kept points' weights over their median (1, 1 when all
        weigh the same).
    """

    n_observations: int
    n_down_weighted: int
    n_rejected: int
    weight_range: tuple[float, float] = (1.0, 1.0)

    @property
    def fraction_down_weighted(self) -> float:
        return self.n_down_weighted / self.n_observations if self.n_observations else 0.0

    @property
    def fraction_rejected(self) -> float:
        return self.n_rejected / self.n_observations if self.n_observations else 0.0

    def text(self) -> str:
        """One line, e.g. ``robust stage: 12 of 5742 points rejected (0.21 %); weights 0.45-1.62 x
        the median (5-95 %), 310 points (5.40 %) under half of it``."""
        lo, hi = self.weight_range
        return (f"robust stage: {self.n_rejected} of {self.n_observations} points rejected "
                f"({100 * self.fraction_rejected:.2f} %); weights {lo:.2f}-{hi:.2f} x the median (5-95 %), "
                f"{self.n_down_weighted} points ({100 * self.fraction_down_weighted:.2f} %) under half of it")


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
        noise standard deviation is ``sigma / w``; 0 leaves the point out (what the robust
        stage sets for the points it rejects).
    names : tuple of V str
        Image paths or labels.
    q_ellipse : tuple of V (N_i, 2) float, pixels, or None
        Raw ellipse centres when the detector reports them (kept for reports).
    dot_residual_px : tuple of V (N_i,) float, pixels
        Detection evidence: the dot's sub-pixel ellipse-fit residual; NaN when unknown
        (chessboard corners, synthetic points).
    tag_errors, tag_erasures : tuple of V (N_i,) int
        Detection evidence: symbols the decoder corrected / erased in the point's tag (for a
        board-guided tag: dots in empty slots / sectors without a dot); -1 when unknown.
    tag_margin : tuple of V (N_i,) int
        Detection evidence: the decoder's margin of the point's tag (symbols); -1 when unknown.
    dot_radius_px : tuple of V (N_i,) float, pixels
        Detection evidence: the dot's apparent radius in the image (geometric mean of its
        ellipse's semi-axes, :func:`conic_radii`); NaN when unknown. The calibration's noise
        model (``CalibrationParams.view_noise``) reads it: small dots are measured worse.
    """

    point_index: tuple
    q: tuple
    image_size: tuple[int, int]
    weight: tuple = ()
    names: tuple = ()
    q_ellipse: tuple | None = None
    dot_residual_px: tuple | None = None
    tag_errors: tuple | None = None
    tag_erasures: tuple | None = None
    tag_margin: tuple | None = None
    dot_radius_px: tuple | None = None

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
        if self.q_ellipse is not None:
            val = _as_views(self.q_ellipse, float, (2,))
            if len(val) != len(pi) or any(len(a) != len(b) for a, b in zip(val, pi)):
                raise ValueError("q_ellipse must have one entry per observation")
            object.__setattr__(self, "q_ellipse", val)
        for name, (dtype, unknown) in EVIDENCE_FIELDS.items():
            val = getattr(self, name)
            if val is None:
                val = tuple(np.full(len(a), unknown, dtype=dtype) for a in pi)
            else:
                val = _as_views(val, dtype, ())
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

    def evidence_flat(self) -> dict[str, np.ndarray]:
        """The detection evidence of all observations stacked (as :meth:`flat`): name -> (N,) array."""
        out = {}
        for name, (dtype, _) in EVIDENCE_FIELDS.items():
            arrs = getattr(self, name)
            out[name] = np.concatenate(arrs) if len(arrs) else np.zeros(0, dtype)
        return out

    @property
    def has_evidence(self) -> bool:
        """Whether any point carries detection evidence."""
        ev = self.evidence_flat()
        return bool(np.isfinite(ev["dot_residual_px"]).any() or (ev["tag_errors"] >= 0).any())

    def weight_summary(self) -> WeightSummary:
        """How many points are rejected (``w = 0``) or down-weighted, and the spread of the weights
        (see :class:`WeightSummary`)."""
        w = np.concatenate(self.weight) if self.n_views else np.zeros(0)
        kept = w[w > 0]
        med = float(np.median(kept)) if len(kept) else 1.0
        lo, hi = (np.percentile(kept, [5, 95]) / med) if len(kept) else (1.0, 1.0)
        return WeightSummary(n_observations=int(len(w)), n_down_weighted=int(np.sum(kept < DOWN_WEIGHTED * med)),
                             n_rejected=int(np.sum(w == 0)), weight_range=(float(lo), float(hi)))

    # -- subsets and copies -------------------------------------------------------------
    def _fields(self) -> dict[str, Any]:
        return {"point_index": self.point_index, "q": self.q, "image_size": self.image_size, "weight": self.weight,
                "names": self.names, "q_ellipse": self.q_ellipse,
                **{name: getattr(self, name) for name in EVIDENCE_FIELDS}}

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

        f = {k: pick(v) for k, v in self._fields().items() if k not in ("image_size", "names")}
        return Observations(image_size=self.image_size, names=tuple(self.names[v] for v in views), **f)

    def select_views(self, views: Sequence[int]) -> "Observations":
        """Keep whole views (in this order)."""
        return self.select([np.ones(len(a), bool) for a in self.q], views=views)

    def with_q(self, q: Sequence[np.ndarray], keep: Sequence[np.ndarray] | None = None) -> "Observations":
        """Same points, new pixel positions (optionally dropping some), e.g. after re-localisation."""
        obs = Observations(**{**self._fields(), "q": tuple(q)})
        return obs if keep is None else obs.select(keep)

    def with_names(self, names: Sequence[str]) -> "Observations":
        """Same observations, views renamed."""
        return Observations(**{**self._fields(), "names": tuple(names)})

    def with_robust_weight(self, inlier: Sequence[np.ndarray]) -> "Observations":
        """The robust stage's verdicts as weights: each point keeps its weight when it is an
        inlier, weight 0 when rejected (``inlier`` : V (N_i,) bool; a rejected view's points
        are all outliers)."""
        if len(inlier) != self.n_views:
            raise ValueError(f"inlier has {len(inlier)} masks for {self.n_views} views")
        w = tuple(np.where(np.asarray(m, bool), a, 0.0) for a, m in zip(self.weight, inlier))
        return Observations(**{**self._fields(), "weight": w})

    def with_evidence(self, source: "Observations") -> "Observations":
        """These observations with the detection evidence ``source`` holds for the same
        (view, point): view ``i`` of both is the same image (e.g. ``source`` the detector's
        observations, ``self`` the re-localised ones, which may have dropped points)."""
        if source.n_views != self.n_views:
            raise ValueError(f"source has {source.n_views} views, these observations {self.n_views}")
        ev: dict[str, list] = {name: [] for name in EVIDENCE_FIELDS}
        for v in range(self.n_views):
            pos = {int(k): j for j, k in enumerate(source.point_index[v])}
            idx = np.array([pos.get(int(k), -1) for k in self.point_index[v]], int)
            for name, (dtype, unknown) in EVIDENCE_FIELDS.items():
                src = getattr(source, name)[v]
                val = np.full(len(idx), unknown, dtype=dtype)
                val[idx >= 0] = src[idx[idx >= 0]]
                ev[name].append(val)
        return Observations(**{**self._fields(), **{k: tuple(v) for k, v in ev.items()}})


# ------------------------------------------------------------------------------------------
# From the detector's output
# ------------------------------------------------------------------------------------------

#: ``drop_tags(tags, points, camera) -> [(position in tags, reason)]``: the verification of
#: doubtful tags (:func:`runecal.calibrate.checks.tags_to_drop`); each tag is
#: ``(family, id, errors, guided, point_index (N,) int, xy (N, 2) px)``.
DropTags = Callable[[list, np.ndarray, Any], list]


def conic_radii(conics: Sequence) -> np.ndarray:
    """Apparent radii ``sqrt(a b)`` (pixels: the geometric mean of the semi-axes of
    :func:`runecal.detect.conics.ellipse_from_conic`) of 3x3 conic matrices, (N,); NaN for a
    missing entry (None) or one that is not a real ellipse."""
    from .detect.conics import ellipse_from_conic

    out = np.full(len(conics), np.nan)
    have = [i for i, C in enumerate(conics) if C is not None and np.shape(C) == (3, 3)]
    if have:
        out[have] = np.sqrt(np.prod(ellipse_from_conic(np.array([conics[i] for i in have], float))[1], axis=-1))
    return out


def _pick_evidence(cands: list, xy_ellipse) -> tuple:
    """The evidence of the tag dot a board point came from: the candidate with the same
    ellipse centre (the detector copied it), else the first."""
    for xe, ev in cands:
        if np.array_equal(np.asarray(xe, float), np.asarray(xy_ellipse, float)):
            return ev
    return cands[0][1] if cands else (np.nan, -1, -1, -1, np.nan)


def _build(views: list, size, names: list) -> Observations:
    """Observations from per-view ``(point_index, xy, xy_ellipse, evidence)`` lists."""
    f: dict[str, list] = {k: [] for k in ("point_index", "q", "q_ellipse", *EVIDENCE_FIELDS)}
    for keys, xy, xe, ev in views:
        f["point_index"].append(np.array(keys, int))
        f["q"].append(np.array(xy, float).reshape(-1, 2))
        f["q_ellipse"].append(np.array(xe, float).reshape(-1, 2))
        ev = np.array(ev, float).reshape(-1, len(EVIDENCE_FIELDS))
        for j, (name, (dtype, _)) in enumerate(EVIDENCE_FIELDS.items()):
            f[name].append(ev[:, j].astype(dtype))
    return Observations(image_size=size, names=tuple(names), **{k: tuple(v) for k, v in f.items()})


def _camera_of(c):
    from .camera import Camera

    if isinstance(c, dict) and c.get("K") is not None:
        try:
            return Camera(K=np.array(c["K"], float), dist=np.array(c.get("dist", []), float), size=tuple(c["size"]))
        except (KeyError, TypeError, ValueError):
            return None
    return None


def _from_document(d: Mapping[str, Any], target, min_margin: float | None, drop_tags: DropTags | None,
                   keep_empty: bool) -> tuple[Observations, list[str]]:
    if not isinstance(d, Mapping) or "images" not in d:
        raise ValueError("detections must be a detections.json document with an 'images' list")
    sizes = {tuple(int(v) for v in im["size"]) for im in d["images"]}
    if len(sizes) > 1:
        raise ValueError(f"all images of a calibration must have one size, got {sorted(sizes)}")
    if not sizes:
        raise ValueError("detections hold no images")
    size = sizes.pop()
    notes: list[str] = []
    views, names = [], []
    for im in d["images"]:
        tags = []  # (tag, target tag index, [target point of each dot])
        for tag in im.get("tags", []):
            ti = target.tag_index(tag.get("family"), int(tag.get("id", -1)))
            if ti is not None:
                tags.append((tag, ti, [target.dot_index(ti, int(x["layer"]), int(x["sector"]))
                                       for x in tag.get("dots", [])]))
        dropped, gone = set(), set()
        if drop_tags is not None and tags:
            evid = []
            for tag, _, k in tags:
                dots = tag.get("dots", [])
                xy = [x["xy"] if x.get("xy") is not None else [np.nan, np.nan] for x in dots]
                m = [j for j, v in enumerate(k) if v is not None]
                evid.append((tag["family"], int(tag["id"]), int(tag.get("errors", 0)), bool(tag.get("guided", False)),
                             np.array([k[j] for j in m], int), np.array([xy[j] for j in m], float).reshape(-1, 2)))
            for j, why in drop_tags(evid, target.points, _camera_of(im.get("camera"))):
                dropped.add(j)
                gone |= set(evid[j][4].tolist())
                notes.append(f"{im.get('path', '?')}: {why}")
        cands: dict[int, list] = {}
        for j, (tag, _, ks) in enumerate(tags):
            if j in dropped:
                continue
            ev = (int(tag.get("errors", -1)), int(tag.get("erasures", -1)), int(tag.get("margin", -1)))
            dots = tag.get("dots", [])
            radii = conic_radii([dot.get("conic") for dot in dots])
            for dot, k, rad in zip(dots, ks, radii):
                if k is not None:
                    cands.setdefault(k, []).append((dot.get("xy_ellipse", dot["xy"]),
                                                    (float(dot.get("residual", np.nan)),) + ev + (float(rad),)))
        seen: dict[int, tuple] = {}
        board = im.get("board") if min_margin is None else None
        if board and board.get("point_index") is not None:
            # the detector's own mapping of every dot to a target point
            for k, xy, xe in zip(board["point_index"], board["xy"], board.get("xy_ellipse", board["xy"])):
                if (int(k) not in gone and xy is not None and np.all(np.isfinite(xy))
                        and 0 <= int(k) < len(target.points)):
                    seen.setdefault(int(k), (xy, xe, _pick_evidence(cands.get(int(k), []), xe)))
        for j, (tag, _, ks) in enumerate([] if seen else tags):
            if min_margin is not None and float(tag.get("margin", np.inf)) < min_margin:
                continue
            for dot, k in zip(tag.get("dots", []) if j not in dropped else [], ks):
                if k is None or k in seen:
                    continue
                xy = dot["xy"]
                if xy is None or not np.all(np.isfinite(xy)):
                    continue
                xe = dot.get("xy_ellipse", xy)
                seen[k] = (xy, xe, _pick_evidence(cands.get(k, []), xe))
        name = str(im.get("path", f"view{len(names):03d}"))
        if not seen and not keep_empty:
            notes.append(f"{name}: no target dots in detections")
            continue
        keys = sorted(seen)
        views.append((keys, [seen[k][0] for k in keys], [seen[k][1] for k in keys], [seen[k][2] for k in keys]))
        names.append(name)
    return _build(views, size, names), notes


def _from_images(dets: Sequence, target, drop_tags: DropTags | None,
                 keep_empty: bool) -> tuple[Observations, list[str]]:
    from .errors import CalibrationError, InputFileError

    notes: list[str] = []
    views, names, sizes = [], [], set()
    for d in dets:
        b = getattr(d, "board", None)
        if not d or b is None or len(b) == 0:
            if not keep_empty:
                notes.append(f"{d.path}: no target found ({d.reason or 'no dots'})")
                continue
            views.append(([], np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, len(EVIDENCE_FIELDS)))))
            names.append(d.path)
            if not d.skipped and tuple(d.size) != (0, 0):
                sizes.add(tuple(int(v) for v in d.size))
            continue
        ok = np.all(np.isfinite(b.xy), axis=1)
        if drop_tags is not None:
            evid = [(t.family, t.id, t.errors, getattr(t, "guided", False), t.dot_index, t.xy) for t in d.tags]
            for k, why in drop_tags(evid, target.points, getattr(d, "camera", None)):
                ok &= ~np.isin(np.asarray(b.point_index), np.asarray(d.tags[k].dot_index))
                notes.append(f"{d.path}: {why}")
        if not ok.any() and not keep_empty:
            notes.append(f"{d.path}: no target dots left")
            continue
        cands: dict[int, list] = {}
        for t in getattr(d, "tags", ()):  # detections without tags: evidence unknown
            ev = (int(t.errors), int(t.erasures), int(t.margin))
            for k, xe, r, rad in zip(np.asarray(t.dot_index, int), np.asarray(t.xy_ellipse, float),
                                     np.asarray(t.residual), conic_radii(list(np.asarray(t.conic, float)))):
                cands.setdefault(int(k), []).append((xe, (float(r),) + ev + (float(rad),)))
        idx = np.asarray(b.point_index)[ok]
        _, first = np.unique(idx, return_index=True)
        xe = np.asarray(getattr(b, "xy_ellipse", b.xy))[ok][first]
        views.append((idx[first], np.asarray(b.xy)[ok][first], xe,
                      [_pick_evidence(cands.get(int(k), []), e) for k, e in zip(idx[first], xe)]))
        names.append(d.path)
        sizes.add(tuple(int(v) for v in d.size))
    if keep_empty and not sizes:
        raise InputFileError("no readable image")
    if not names:
        raise CalibrationError("the target was found in no image" + (f" ({notes[0]})" if notes else ""))
    if len(sizes) > 1:
        raise InputFileError(f"the images have different sizes: {sorted(sizes)}")
    return _build(views, sizes.pop(), names), notes


def observations_from_detections(detections, target, min_margin: float | None = None,
                                 drop_tags: DropTags | None = None,
                                 keep_empty: bool = True) -> tuple[Observations, list[str]]:
    """Observations from the detector's output, with each point's detection evidence.

    Parameters
    ----------
    detections : dict, object with ``to_dict()``, or sequence of ImageDetections
        A ``detections.json`` document (each dot of each decoded tag is mapped to its target
        point with ``target.tag_index`` and ``target.dot_index``; its ``board`` mapping is used
        when present), or the detector's in-memory results, one per image (their ``board``).
    target : runecal.targets.model.Target
    min_margin : float, optional
        Document only: ignore tags whose decoding margin is below this (the per-tag dots are
        then read, not the board mapping).
    drop_tags : callable, optional
        Verification of doubtful tags (:data:`DropTags`, e.g.
        :func:`runecal.calibrate.checks.tags_to_drop`): the dots of the tags it names are left
        out, with a note each.
    keep_empty : bool
        Keep images without a usable dot as empty views (view ``i`` is then image ``i``);
        otherwise leave them out with a note each.

    Returns
    -------
    observations : Observations
        Names: the image paths as the detections hold them. Evidence: the dot's ellipse-fit
        residual and its tag's errors, erasures and margin.
    notes : list of str
        One line per tag or image left out.

    Raises
    ------
    ValueError
        A malformed document, or its images of different sizes.
    InputFileError
        In-memory detections: no readable image, or images of different sizes.
    CalibrationError
        In-memory detections without ``keep_empty``: the target found in no image.
    """
    if isinstance(detections, Mapping) or hasattr(detections, "to_dict"):
        d = detections.to_dict() if hasattr(detections, "to_dict") else detections
        return _from_document(d, target, min_margin, drop_tags, keep_empty)
    if min_margin is not None:
        raise ValueError("min_margin applies to a detections.json document")
    return _from_images(list(detections), target, drop_tags, keep_empty)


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
