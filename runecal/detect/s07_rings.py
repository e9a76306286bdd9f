"""Detector stage ``rings``: ring search with a known camera (Bergamasco et al. 2016, section 2.1).

Pairs of nearby dots (stage ``planes``' :class:`~runecal.detect.s06_planes.DotPlanes`) with
compatible plane normals and equal rectified radii span two ring hypotheses each (ring radius
``kappa^-1 = 17.8`` rectified dot radii, through both centres); a slot grid of 43 sectors by L
layers is generated on the image from each hypothesis, refined by a homography fitted to the dots
it reads, and handed as a :class:`RingCandidate` to a verifier (stage ``decode_verify``,
:mod:`runecal.detect.s08_decode_verify`); after each accepted tag an optional ``complete``
callback (stage ``board``, :mod:`runecal.detect.s09_board`) adds the tags the board layout
predicts.

Speed comes from pruning before any reading: a pair is only tried if its two dots are image
neighbours, have compatible normals and rectified radii, are at most a ring diameter apart on the
rectified plane, and subtend a multiple of the sector angle ``2 pi / 43`` on the hypothesised
ring. Dots taken by an accepted tag are never used again, and a reading is only verified once
(readings are hashed by the set of dots they contain).

And from the order of verification, the costly step (decoding, occlusion analysis, the fit to
the target): pairs are read in batches (1, 2, 4, ... up to 256 pairs, best pairs first), and a
batch's readings that hold the dots of most of a tag (``RingParams.strong_fraction``) are
verified at once, most dots first; the others wait until every pair has been read, and are then
verified most dots first until ``RingParams.weak_failures`` fail in a row. With a known camera
the first readings are whole tags and the order changes little; with a guessed one under strong
distortion most readings are wrong hypotheses holding a few stray dots, which no longer come
before the readable tags.

Frames: ``tag-reference`` coordinates, see :mod:`runecal.detect.layout`.

Symbols: ``N`` dots, ``P`` candidate pairs, ``L`` layers (1 or 3), ``S = 43`` sectors.

References
----------
.. [1] F. Bergamasco, A. Albarelli, L. Cosmo, E. Rodola, A. Torsello, "An Accurate and Robust
   Artificial Marker based on Cyclic Codes", IEEE PAMI 38(12), 2016.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from ..camera import Camera, distort_normalized
from ..targets.model import RING_TO_DOT
from .conics import apply_h, conic_center_shape, fit_homography
from .layout import SECTORS, layer_radii, slot_coordinates
from .s06_planes import DotIndex, DotPlanes, match_slots

__all__ = ["RingParams", "RingCandidate", "find_rings", "rectify_conics", "rotation_with_axis",
           "slot_in_image"]


@dataclass(frozen=True)
class RingParams:
    """Parameters of the ring search (stage ``rings``).

    Attributes
    ----------
    neighbours : int, default 10
        Partners per dot considered for a pair (its nearest image neighbours). Raise it for
        heavily occluded or very sparse tags; lower it for speed in dense clutter.
    normal_tol_deg : float, default 14, degrees
        Largest angle between the plane normals of the two dots of a pair (paper: "inner
        product of the relative plane normals above a threshold"). Raise it when the focal
        length is only guessed or the dots are tiny (< 4 px radius).
    radius_ratio : float, default 1.3
        Largest ratio of the two rectified dot radii of a pair (dots of one ring have equal
        rectified radii). Raise it for blurry or tiny dots.
    sector_tol : float, default 0.3, sectors
        Largest distance of the pair's angular separation on the hypothesised ring from a whole
        number of sectors (``2 pi / 43``). Raise it with the normal tolerance.
    read_tol : float, default 0.9, dot radii
        First reading: a dot is taken for a slot if its centre is within this many expected dot
        radii (slots of one layer are 2.6 dot radii apart). Lower it for dense clutter.
    refine_tol : float, default 0.5, dot radii
        Readings after the homography refinement.
    size_tol : float, default 0.35
        Largest relative difference between a dot's rectified radius and the slot's expected
        dot radius. Raise it for strongly blurred dots.
    min_dots : int, default 8
        Fewest dots a reading needs before it is verified.
    max_hypotheses : int, default 4000
        Budget of slot-grid readings per family and image (guards against pathological
        clutter; each costs ~0.1 ms).
    kappa_inv : float, default 17.8
        Ring radius / dot radius of the printed tags (the paper's 1 / kappa). Change it only for
        tags made by another generator.
    max_failures : int, default 0 (off)
        When > 0, a pair is skipped once both its dots were read into this many rings that
        failed verification. This bounds the cost of tags that cannot be read (too small, too
        tilted, a guessed focal length under strong distortion) to a few readings each, at some
        loss of recall: on 30 strong-lens views of an A4 board without a camera file, 2 cut
        the CPU time of the ring search and verification 2.3x (157 -> 149 tags).
        ``runecal calibrate`` uses 2 for its first, camera-less pass.
    strong_fraction : float, default 0.3, fraction of the family's slots (L x 43)
        Readings with at least this many dots (39 of RUNE-129's 129 slots, about half the dots
        of a tag; 13 of RUNE-43's 43) are verified as soon as their batch of pairs is read,
        the others (weak readings: a small, cut or occluded tag, or a wrong hypothesis) only
        once every pair has been read, most dots first. Hypotheses whose first reading holds
        fewer than half this many dots are only refined then. A reading of a whole tag holds
        most of its dots (60-79 of a board's RUNE-129 tags); without a camera file under a
        strong lens (k1 = -0.35) most readings are wrong hypotheses of 20 or fewer stray
        dots, and verifying them in the order read spent up to 650 failed verifications
        before a readable tag. 0 verifies every reading as soon as it is read.
    weak_failures : int, default 150 (0: no limit)
        The weak readings stop being verified after this many failures in a row. On 100
        strong-lens views without a camera file, tags read from weak readings came at most
        98 failures after the previous one; views whose remaining tags cannot be read under
        the guessed camera spent up to 1000 failed verifications.
    """

    neighbours: int = 10
    normal_tol_deg: float = 14.0
    radius_ratio: float = 1.3
    sector_tol: float = 0.3
    read_tol: float = 0.9
    refine_tol: float = 0.5
    size_tol: float = 0.35
    min_dots: int = 8
    max_hypotheses: int = 4000
    kappa_inv: float = RING_TO_DOT
    max_failures: int = 0
    strong_fraction: float = 0.3
    weak_failures: int = 150

    def __post_init__(self) -> None:
        if self.neighbours < 1:
            raise ValueError(f"neighbours must be >= 1, got {self.neighbours}")
        if not 0 < self.normal_tol_deg < 90:
            raise ValueError(f"normal_tol_deg must be in (0, 90), got {self.normal_tol_deg}")
        if self.radius_ratio < 1:
            raise ValueError(f"radius_ratio must be >= 1, got {self.radius_ratio}")
        if not 0 < self.sector_tol <= 0.5:
            raise ValueError(f"sector_tol must be in (0, 0.5], got {self.sector_tol}")
        if self.read_tol <= 0 or self.refine_tol <= 0 or self.size_tol <= 0:
            raise ValueError("read_tol, refine_tol and size_tol must be positive")
        if self.min_dots < 4:
            raise ValueError(f"min_dots must be >= 4, got {self.min_dots}")
        if self.kappa_inv <= 1:
            raise ValueError(f"kappa_inv must be > 1, got {self.kappa_inv}")
        if self.max_failures < 0:
            raise ValueError(f"max_failures must be >= 0, got {self.max_failures}")
        if not 0 <= self.strong_fraction <= 1:
            raise ValueError(f"strong_fraction must be in [0, 1], got {self.strong_fraction}")
        if self.weak_failures < 0:
            raise ValueError(f"weak_failures must be >= 0, got {self.weak_failures}")


def rotation_with_axis(m: np.ndarray) -> np.ndarray:
    """Rotations ``R`` (P, 3, 3) whose third column is the unit vector ``m`` (P, 3).

    The first column is the camera ``x`` axis made orthogonal to ``m`` (the free in-plane angle
    ``alpha`` of eq. (2) fixed this way), so ``R^T`` maps camera rays to a rectified plane with
    the board's handedness.
    """
    m = np.asarray(m, float)
    ex = np.zeros_like(m)
    ex[:, 0] = 1.0
    u1 = ex - m[:, 0:1] * m
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    u2 = np.cross(m, u1)
    return np.stack([u1, u2, m], axis=-1)


def rectify_conics(Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres and radii of conics on the rectified plane ``z' = 1`` of rotations ``R``.

    Parameters
    ----------
    Q : (P, 3, 3) float
        Normalized conics.
    R : (P, 3, 3) float
        Rotations camera <- rectified (``X = R X'``).

    Returns
    -------
    c : (P, 2) float
        Rectified centres (units of the plane's distance along its normal).
    r : (P,) float
        Rectified radii (geometric mean of the semi-axes).
    """
    Qr = np.swapaxes(R, 1, 2) @ Q @ R  # R^T Q R
    c, S = conic_center_shape(Qr)
    with np.errstate(all="ignore"):
        r = np.linalg.det(S) ** -0.25
    return c, r


@dataclass(frozen=True)
class RingCandidate:
    """One slot-grid reading of a hypothesised tag (output of stage ``rings``, input of
    stage ``decode_verify``).

    Attributes
    ----------
    family : str
    slot_dot : (L, 43) int
        Dot index read in each slot (layer, observed sector position), -1 if none.
    slot_state : (L, 43) int8
        1 dot present, 0 slot empty, -1 slot unreadable (outside the image: an erasure).
    H : (3, 3) float
        Homography tag-reference coordinates -> undistorted normalized image coordinates.
    pair : (int, int)
        The two dots that spawned the hypothesis.
    """

    family: str
    slot_dot: np.ndarray
    slot_state: np.ndarray
    H: np.ndarray
    pair: tuple[int, int]

    @property
    def members(self) -> frozenset:
        """The set of dot indices read (the hash that keeps a ring from being decoded twice)."""
        return frozenset(int(i) for i in self.slot_dot.ravel() if i >= 0)

    @property
    def n_dots(self) -> int:
        return int((self.slot_dot >= 0).sum())


class _Reader:
    """Reads slot grids against the detected dots (one per image and family)."""

    def __init__(self, planes: DotPlanes, family: str, params: RingParams, in_image: Callable):
        self.planes = planes
        self.family = family
        self.params = params
        self.in_image = in_image
        self.t = slot_coordinates(family)  # (L, 43, 2)
        self.L = self.t.shape[0]
        self.t_flat = self.t.reshape(-1, 2)
        self.dot_r = (layer_radii(family) / params.kappa_inv)  # (L,) tag-reference dot radii
        self.dot_r_flat = np.repeat(self.dot_r, SECTORS)
        self.tree = planes.index()
        self.good = self.tree.good if self.tree is not None else np.zeros(0, np.int64)

    def read(self, H: np.ndarray, tol: float, used: np.ndarray, light: bool = False,
             border: bool = True):
        """Read all slots of the grid ``H``; returns (slot_dot (L,43), slot_state (L,43)).

        ``light``: a quick first look (no image-border and dot-size checks; states unset).
        ``border``: test which slots lie inside the image (state -1 outside); off for the
        intermediate readings of :meth:`refine`, whose states are not used.
        """
        nslot = len(self.t_flat)
        slot_dot = np.full(nslot, -1)
        state = np.zeros(nslot, np.int8)
        x = apply_h(H, self.t_flat)
        finite = np.all(np.isfinite(x), axis=1)
        inside = np.zeros(nslot, bool)
        if light or not border:
            inside = finite
        elif finite.any():
            inside[finite] = self.in_image(x[finite], H, self.t_flat[finite], self.dot_r_flat[finite])
        state[~inside] = -1
        if self.tree is None or not inside.any():
            return slot_dot.reshape(self.L, SECTORS), state.reshape(self.L, SECTORS)
        idx_in = np.flatnonzero(inside)
        win, dots, _ = match_slots(self.planes, self.tree, self.good, used, H, x[idx_in], self.t_flat[idx_in],
                                   self.dot_r_flat[idx_in], tol, None if light else self.params.size_tol)
        slot_dot[idx_in[win]] = dots
        state[idx_in[win]] = 1
        return slot_dot.reshape(self.L, SECTORS), state.reshape(self.L, SECTORS)

    def read_light_many(self, Hs: np.ndarray, tol: float, used: np.ndarray):
        """Quick first look at several grids at once (no border or size checks).

        Parameters
        ----------
        Hs : (h, 3, 3) float
            Grids (tag-reference -> normalized).

        Returns
        -------
        counts : (h,) int
            Slots answered by an unused dot within ``tol`` slot dot radii.
        slot_dot : (h, L, 43) int
            The dot read in each slot, -1 if none. With ``tol`` below half the slot spacing
            (1.3 dot radii) no dot can answer two slots, so no de-duplication is needed.
        """
        nh = len(Hs)
        nslot = len(self.t_flat)
        slot_dot = np.full((nh, nslot), -1)
        if self.tree is None or nh == 0:
            return np.zeros(nh, int), slot_dot.reshape(nh, self.L, SECTORS)
        th = np.concatenate([self.t_flat, np.ones((nslot, 1))], 1)  # (S, 3)
        xh = th @ np.swapaxes(Hs, 1, 2)  # (h, S, 3)
        with np.errstate(all="ignore"):
            x = xh[..., :2] / xh[..., 2:3]
        fin = np.all(np.isfinite(x), axis=-1)
        x = np.where(fin[..., None], x, 1e9)
        _, nn = self.tree.query(x.reshape(-1, 2), k=1)
        nn = np.minimum(nn, len(self.good) - 1).reshape(nh, nslot)
        cand = self.good[nn]
        with np.errstate(all="ignore"):
            Hi = np.linalg.inv(Hs)
            ch = np.concatenate([self.planes.x0[cand], np.ones((nh, nslot, 1))], -1) \
                @ np.swapaxes(Hi, 1, 2)
            tc = ch[..., :2] / ch[..., 2:3]
            d = np.linalg.norm(tc - self.t_flat[None], axis=-1) / self.dot_r_flat[None]
            hit = fin & (d < tol) & ~used[cand]
        slot_dot[hit] = cand[hit]
        return hit.sum(1), slot_dot.reshape(nh, self.L, SECTORS)

    def refine(self, H: np.ndarray, slot_dot: np.ndarray, used: np.ndarray, iterations: int = 2):
        """Refit ``H`` to the dots of a first reading and reread with ``refine_tol``, until the
        reading no longer changes (at most ``iterations`` times).

        Returns ``(H, slot_dot, slot_state)`` or None when too few dots support the grid.
        """
        p = self.params
        state = None
        for it in range(iterations):
            m = slot_dot.ravel() >= 0
            if m.sum() < max(6, p.min_dots // 2):
                return None
            H2 = fit_homography(self.t_flat[m], self.planes.x0[slot_dot.ravel()[m]])
            if H2 is None:
                return None
            H = H2
            prev = slot_dot
            slot_dot, state = self.read(H, p.refine_tol, used)
            if np.array_equal(slot_dot, prev):  # converged: a refit would give the same H
                break
        if state is None or (slot_dot >= 0).sum() < p.min_dots:
            return None
        return H, slot_dot, state


class _CandidatePairs:
    """Pairs of dots that may lie on one ring, best first, with their averaged rotations.

    The cheap tests (image neighbours, size ratio, compatible plane normals) run on every pair
    at construction and fix the order (best first: close pairs, adjacent slots, in units of dot
    size); the rectification of the two conics and the chord tests run lazily, in chunks, as
    :meth:`__iter__` reaches them. The search usually stops after a few pairs (one decoded tag
    of a board guides the rest), so most pairs are never rectified. The pairs yielded, and
    their order, are those of rectifying every pair first.

    Iterating yields ``(k, w, R (3, 3), c (2, 2), r (2,))``: the two dots, the averaged rotation
    (rectified -> camera), the rectified centres and radii of the two dots.
    """

    _CHUNK = 16

    def __init__(self, planes: DotPlanes, params: RingParams, used: np.ndarray):
        self.planes, self.params = planes, params
        self.n_tested = 0  # pairs rectified so far
        self.gi = self.gj = np.zeros(0, int)
        good = np.flatnonzero(planes.ok & ~used)
        if len(good) < 2:
            return
        x = planes.x0[good]
        sz = planes.size[good]
        k = min(params.neighbours + 1, len(good))
        # scale-free neighbourhood: the nearest neighbours in the image
        index = planes.index() if not used.any() else DotIndex(planes, good)
        dist, nn = index.query_k(x, k)
        i = np.repeat(np.arange(len(good)), k - 1)
        j = nn[:, 1:].ravel()
        dd = dist[:, 1:].ravel()
        keep = np.isfinite(dd) & (j < len(good)) & (i < j)
        # dots of one ring are at most a ring diameter apart (loose in the image: 2.5 x)
        keep &= dd < 2.5 * params.kappa_inv * np.maximum(sz[i], sz[np.minimum(j, len(good) - 1)])
        i, j, dd = i[keep], j[keep], dd[keep]
        # dedupe symmetric pairs found from both ends
        key = i * len(good) + j
        key, first = np.unique(key, return_index=True)
        i, j, dd = i[first], j[first], dd[first]
        if not len(i):
            return
        ratio = sz[i] / sz[j]
        keep = (ratio < 1.6) & (ratio > 1 / 1.6)
        i, j, dd = i[keep], j[keep], dd[keep]
        gi, gj = good[i], good[j]
        # compatible normals: best of the 2 x 2 combinations (paper: inner product threshold)
        ni, nj = planes.normals[gi], planes.normals[gj]
        dots = np.empty((len(gi), 4))
        for a in range(2):  # the four inner products m_i,a . m_j,b, column by column (no einsum)
            for b in range(2):
                dots[:, 2 * a + b] = (ni[:, a, 0] * nj[:, b, 0] + ni[:, a, 1] * nj[:, b, 1]
                                      + ni[:, a, 2] * nj[:, b, 2])
        best = np.argmax(dots, axis=1)
        keep = dots[np.arange(len(best)), best] > math.cos(math.radians(params.normal_tol_deg))
        i, j, gi, gj, dd, best = i[keep], j[keep], gi[keep], gj[keep], dd[keep], best[keep]
        # best first: close pairs (adjacent slots) in units of dot size
        order = np.argsort(dd / np.sqrt(sz[i] * sz[j]), kind="stable")
        self.gi, self.gj, self.best = gi[order], gj[order], best[order]

    def __len__(self) -> int:
        """Pairs that passed the cheap tests (an upper bound of those yielded)."""
        return len(self.gi)

    def _chunk(self, lo: int, hi: int):
        planes, params = self.planes, self.params
        gi, gj, best = self.gi[lo:hi], self.gj[lo:hi], self.best[lo:hi]
        self.n_tested += len(gi)
        a, b = best // 2, best % 2
        m = planes.normals[gi, a] + planes.normals[gj, b]  # rotation average (axis mean)
        m /= np.linalg.norm(m, axis=1, keepdims=True)
        R = rotation_with_axis(m)
        P = len(gi)
        c, r = rectify_conics(np.concatenate([planes.Q[gi], planes.Q[gj]]), np.concatenate([R, R]))
        c = np.stack([c[:P], c[P:]], axis=1)
        r = np.stack([r[:P], r[P:]], axis=1)
        with np.errstate(all="ignore"):
            rr = r[:, 0] / r[:, 1]
            chord = np.linalg.norm(c[:, 0] - c[:, 1], axis=1)
            rho = params.kappa_inv * r.mean(1)
            # angle subtended by the chord on the ring: a whole number of sectors
            n_sec = 2 * np.arcsin(np.clip(chord / (2 * rho), 0, 1)) * SECTORS / (2 * np.pi)
        keep = (np.isfinite(rr) & (rr < params.radius_ratio) & (rr > 1 / params.radius_ratio)
                & (chord < 2 * rho) & (n_sec > 0.5)
                & (np.abs(n_sec - np.round(n_sec)) < params.sector_tol))
        return [(int(gi[q]), int(gj[q]), R[q], c[q], r[q]) for q in np.flatnonzero(keep)]

    def __iter__(self):
        lo, step = 0, self._CHUNK
        while lo < len(self.gi):
            hi = min(lo + step, len(self.gi))
            yield from self._chunk(lo, hi)
            lo, step = hi, 2 * step  # a long search: larger chunks


#: Pairs read together in the first batch of a search (later batches double, up to _MAX_BATCH).
_FIRST_BATCH = 1
_MAX_BATCH = 256


def _hypotheses(R: np.ndarray, c: np.ndarray, r: np.ndarray, family: str, kappa_inv: float):
    """The ring hypotheses of one pair as initial grids ``H`` (tag-reference -> normalized).

    Two centres (either side of the chord, paper Fig. 3b) times one hypothesis per layer the
    pair's ring may be (RUNE-129: 3), the pair's first dot at observed position 0.

    Returns
    -------
    (2 L, 3, 3) float
    """
    rho = kappa_inv * r.mean()
    mid = c.mean(0)
    chord = c[1] - c[0]
    L = np.linalg.norm(chord)
    perp = np.array([-chord[1], chord[0]]) / L
    off = math.sqrt(max(rho * rho - L * L / 4, 0.0))
    radii = layer_radii(family)
    centres = np.stack([mid + off * perp, mid - off * perp])  # (2, 2)
    v = c[0] - centres
    th = np.arctan2(-v[:, 1], v[:, 0])  # CCW as seen on the print (y down)
    ct, st = np.cos(th)[:, None], np.sin(th)[:, None]
    sc = rho / radii[None, :]  # (1, L): rectified outer radius when the pair is on layer l
    A = np.zeros((2, len(radii), 3, 3))
    A[..., 0, 0] = sc * ct
    A[..., 0, 1] = sc * st
    A[..., 1, 0] = -sc * st
    A[..., 1, 1] = sc * ct
    A[..., 0, 2] = centres[:, None, 0]
    A[..., 1, 2] = centres[:, None, 1]
    A[..., 2, 2] = 1.0
    return R @ A.reshape(-1, 3, 3)


def find_rings(planes: DotPlanes, families: Iterable[str], verify: Callable, in_image: Callable,
               params: RingParams = RingParams(), used: np.ndarray | None = None,
               stats: dict | None = None, max_tags: dict | None = None,
               complete: Callable | None = None) -> list:
    """Stage ``rings``: search rings and hand each new reading to ``verify``.

    Readings are verified in the order the module docstring describes (``params.strong_fraction``,
    ``params.weak_failures``).

    Parameters
    ----------
    planes : DotPlanes
        From :func:`runecal.detect.s06_planes.dot_planes`.
    families : iterable of str
        Families to look for.
    verify : callable ``(RingCandidate) -> result or None``
        Stage ``decode_verify`` (:class:`runecal.detect.s08_decode_verify.TagVerifier`). A truthy result must have ``dot_index_image`` ((D,) int): the dots it takes,
        which no later hypothesis may use.
    in_image : callable ``(x (M,2), H, t (M,2), dot_r (M,)) -> (M,) bool``
        Whether a slot (normalized image position ``x``) can be read: False outside the image
        (:func:`slot_in_image`).
    params : RingParams
    used : (N,) bool, optional
        Dots already taken (updated in place).
    stats : dict, optional
        Filled with counters ``pairs`` (pairs rectified), ``readings`` (first readings),
        ``verified``, ``skipped_pairs`` (``params.max_failures``).
    max_tags : dict str -> int, optional
        Most tags of each family that can be present (the target's count): the search of a
        family stops once that many different tags (``tag_index`` of the results) are
        accepted; a tag read in two parts (two readings of disjoint dots of one tag, under a
        distortion that no one homography follows) counts once. It also stops when fewer than
        ``params.min_dots`` unused dots are left.
    complete : callable ``(list of results) -> list of results``, optional
        Called after every accepted result with all results so far; returns further results
        found without a search (stage ``board``: the other tags of a board where the layout
        predicts them, :class:`runecal.detect.s09_board.BoardCompleter`). They count towards ``max_tags`` (by their ``family``) and
        take their dots like any result.

    Returns
    -------
    list
        The accepted results of ``verify``, in the order found.
    """
    n = len(planes)
    used = np.zeros(n, bool) if used is None else used
    results = []
    st = {"pairs": 0, "readings": 0, "verified": 0, "skipped_pairs": 0}
    # how many failed verifications each dot took part in (see RingParams.max_failures)
    failed = np.zeros(n, np.int32)
    max_fail = int(params.max_failures)
    found: dict = {}  # family -> the tags accepted (a tag read in two parts counts once)

    def accept(res):
        nonlocal n_free_all
        results.append(res)
        took = np.asarray(res.dot_index_image, int)
        n_free_all -= int((planes.ok[took] & ~used[took]).sum())
        used[took] = True
        tag = getattr(res, "tag_index", None)
        found.setdefault(res.family, set()).add(len(results) if tag is None else ("tag", tag))

    n_free_all = int((planes.ok & ~used).sum())
    for family in families:
        reader = _Reader(planes, family, params, in_image)
        pairs = _CandidatePairs(planes, params, used)
        seen: set = set()
        budget = params.max_hypotheses
        want = None if max_tags is None else max_tags.get(family)
        it = iter(pairs)
        n_batch = _FIRST_BATCH
        n_hyp = 2 * reader.L  # hypotheses per pair
        n_strong = math.ceil(params.strong_fraction * reader.L * SECTORS)
        pool: list = []  # readings (of reading()) with fewer than n_strong dots
        raw: list = []  # (first-reading count, H, slot_dot, pair) of hypotheses not yet refined
        run = 0  # failed verifications in a row
        order = itertools.count()  # ties of the verification order: first read first
        max_weak = params.weak_failures or math.inf

        def done() -> bool:  # every tag of the family found, or too few dots left for one
            return n_free_all < params.min_dots or (want is not None and len(found.get(family, ())) >= want)

        def exhausted(pair) -> bool:
            """Both dots of ``pair`` took part in ``params.max_failures`` failed verifications."""
            if max_fail and failed[pair[0]] >= max_fail and failed[pair[1]] >= max_fail:
                st["skipped_pairs"] += 1
                return True
            return False

        def reading(H, slot_dot, pair):
            """The refined reading of a grid (its first reading's dots now taken dropped) as
            ``(-dots, order, members, candidate)``, or None when it fails or was verified."""
            sd = np.where(used[np.maximum(slot_dot, 0)], -1, slot_dot)
            got = reader.refine(H, sd, used)
            if got is None:
                return None
            cand = RingCandidate(family=family, slot_dot=got[1], slot_state=got[2], H=got[0],
                                 pair=(int(pair[0]), int(pair[1])))
            key = cand.members
            return None if key in seen else (-len(key), next(order), key, cand)

        def try_reading(cand, key) -> None:
            """Verify ``cand``; an accepted tag takes its dots, and the board its other tags."""
            nonlocal run
            seen.add(key)
            st["verified"] += 1
            res = verify(cand)
            if not res:
                failed[list(key)] += 1
                run += 1
                return
            run = 0
            accept(res)
            if complete is not None:
                for more in complete(list(results)):
                    accept(more)

        def verify_best(heap: list, max_run: float = math.inf) -> None:
            """Verify the readings of ``heap`` (of :func:`reading`) most dots first, each taken
            from it, until ``done`` or ``max_run`` failed verifications in a row."""
            heapq.heapify(heap)
            while heap and not done() and run < max_run:
                item = heapq.heappop(heap)
                key, cand = item[2], item[3]
                if used[cand.pair[0]] or used[cand.pair[1]] or key in seen or exhausted(cand.pair):
                    continue
                if used[list(key)].any():
                    # dots taken by a tag accepted since this reading: read it again without them
                    item = reading(cand.H, cand.slot_dot, cand.pair)
                    if item is not None:
                        heapq.heappush(heap, item)
                    continue
                try_reading(cand, key)

        while budget > 0 and not done():
            # the next batch of pairs whose dots are free
            batch = []
            while len(batch) < min(n_batch, max(budget // n_hyp, 1)):
                nxt = next(it, None)
                if nxt is None:
                    break
                k, w = nxt[0], nxt[1]
                if used[k] or used[w]:
                    continue
                if exhausted((k, w)):
                    continue
                batch.append(nxt)
            if not batch:
                break
            n_batch = min(2 * n_batch, _MAX_BATCH)
            # first reading of every hypothesis of the batch at once: a pair's hypotheses with
            # at least half the dots of its best one go on
            Hs = np.concatenate([_hypotheses(R_p, c_p, r_p, family, params.kappa_inv)
                                 for _, _, R_p, c_p, r_p in batch])
            budget -= len(Hs)
            st["readings"] += len(Hs)
            counts, sds = reader.read_light_many(Hs, params.read_tol, used)
            top = counts.reshape(len(batch), n_hyp).max(1).repeat(n_hyp)
            ok = counts >= np.maximum(params.min_dots // 2, 0.5 * top)
            strong, keys = [], set()
            for h in np.flatnonzero(ok)[np.argsort(-counts[ok], kind="stable")]:
                pair = batch[h // n_hyp][:2]
                if counts[h] < n_strong / 2:  # refined only if the strong ones do not suffice
                    raw.append((int(counts[h]), Hs[h], sds[h], pair))
                    continue
                item = reading(Hs[h], sds[h], pair)
                if item is None or item[2] in keys:
                    continue
                keys.add(item[2])
                (strong if -item[0] >= n_strong else pool).append(item)
            # readings with the dots of most of a tag are verified now, the others (most dots
            # first) once every pair has been read
            verify_best(strong)
        verify_best(pool, max_weak)
        raw.sort(key=lambda r: -r[0])  # stable: in the order read
        for _, H, sd, pair in raw:
            if done() or run >= max_weak:
                break
            if not (used[pair[0]] or used[pair[1]] or exhausted(pair)):
                item = reading(H, sd, pair)
                if item is not None:
                    try_reading(item[3], item[2])
        st["pairs"] += pairs.n_tested
    if stats is not None:
        stats.update(st)
    return results


def _in_image_lib():
    import ctypes

    from .._native.loader import INIMAGE

    vp, f64 = ctypes.c_void_p, ctypes.c_double
    return INIMAGE.function("runecal_in_image",
                            [ctypes.c_int64, vp, vp, vp, vp, vp, vp, f64, f64, vp])


def slot_in_image(camera: Camera):
    """The slot readability test of ``camera`` (``in_image`` of :func:`find_rings` and of
    :class:`runecal.detect.s08_decode_verify.TagVerifier`): the whole expected dot, plus a 1 px
    blur margin, lies inside the image.

    Returns a callable ``(x (M, 2), H, t (M, 2), dot_r (M,)) -> (M,) bool``: ``x`` undistorted
    normalized slot centres, ``H`` tag-reference -> normalized homography, ``t`` the slots in
    tag-reference coordinates and ``dot_r`` their dot radii there. Compiled
    (``runecal_in_image`` in ``runecal/_native/_inimage.c``, the same formulas) when available:
    tests/detect/test_pipeline.py compares the two."""
    w, h = camera.size
    fn = _in_image_lib()
    if fn is not None and len(camera.dist) <= 12:
        from ..camera import distortion_coefficients_12

        K = np.ascontiguousarray(camera.K, float)
        d12 = distortion_coefficients_12(camera.dist)
        kp, dp = K.ctypes.data, d12.ctypes.data

        def in_image_native(x, H, t, dot_r):
            x = np.ascontiguousarray(x, float)
            out = np.empty(len(x), np.bool_)
            fn(len(x), x.ctypes.data, np.ascontiguousarray(H, float).ctypes.data,
               np.ascontiguousarray(t, float).ctypes.data, np.ascontiguousarray(dot_r, float).ctypes.data,
               kp, dp, float(w), float(h), out.ctypes.data)
            return out

        in_image_native.keep = (K, d12)  # the addresses above stay valid
        return in_image_native

    def in_image(x, H, t, dot_r):
        q = camera.normalized_to_pixel(distort_normalized(x, camera.dist))
        t2 = t + np.column_stack([dot_r, np.zeros_like(dot_r)])
        x2h = t2 @ H[:, :2].T + H[:, 2]
        with np.errstate(all="ignore"):
            x2 = x2h[:, :2] / x2h[:, 2:3]
        q2 = camera.normalized_to_pixel(distort_normalized(x2, camera.dist))
        r = np.linalg.norm(q2 - q, axis=1) + 1.0  # + blur margin, px
        with np.errstate(invalid="ignore"):
            return ((q[:, 0] - r >= -0.5) & (q[:, 0] + r <= w - 0.5)
                    & (q[:, 1] - r >= -0.5) & (q[:, 1] + r <= h - 0.5) & (x2h[:, 2] > 0))

    return in_image
