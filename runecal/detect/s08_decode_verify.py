"""Detector stage ``decode_verify``: decode, align and verify ring readings (Bergamasco et al.
2016, section 2.3).

A :class:`~runecal.detect.s07_rings.RingCandidate` (slots read present / empty / unreadable)
becomes a word of 43 symbols (sectors with an unreadable slot, and empty RUNE-129 sectors, are
erasures), which the family's cyclic-code decoder corrects (errors + erasures,
``2t + e <= d - 1``) and aligns (the rotation: observed position ``j`` is printed sector
``(j + rotation) % 43``).

A decoded word is then *verified* against the target: a homography board (mm) -> undistorted
normalized image is fitted to the dots read where the codeword has a dot, every dot of the tag
is re-projected, detected dots are re-associated (recovering dots the first reading missed),
dots inconsistent with the fit (residual > ``outlier_k`` robust sigmas) are dropped, and the
detection is accepted only if enough of the expected visible dots agree, the fit residual is
small, few dots sit in slots the codeword leaves empty, and the fit keeps the print's handedness
(:func:`mirrored`: a camera never sees the print mirrored). This is what keeps natural photos
free of detections.

Symbols: ``D`` dots of one detection, ``N`` image dots, ``L`` layers, ``S = 43`` sectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..targets.model import FAMILIES, RING_TO_DOT
from .conics import apply_h, fit_homography
from .layout import SECTORS, layer_radii, slot_coordinates
from .s06_planes import match_slots
from .s07_rings import RingCandidate

__all__ = ["TagParams", "TagDetection", "TagVerifier", "mirrored"]


#: Default ``TagParams.match_min_known`` per family (symbols): about 16-22 bits of evidence.
_MATCH_MIN_KNOWN = {"rune43": 16, "rune129": 8}


def mirrored(H: np.ndarray, point) -> bool:
    """Whether the homography ``H`` (board -> image) reverses orientation at board ``point``.

    The board frame (x right, y down the print) and the image (u right, v down) have the same
    handedness, and a camera sees the printed side: a real view maps a small circle around any
    board point to a curve of the same turning sense, ``det J > 0`` with ``J`` the Jacobian of
    ``H`` there (``det J = det H / w^3``, whatever the scale of ``H``). A reading with
    ``det J <= 0`` labels the dots as the print seen in a mirror: a codeword whose reversal is
    a rotation of itself decodes that way with no error, every dot on the wrong slot.
    """
    x = np.array([float(point[0]), float(point[1]), 1.0])
    w = float(H[2] @ x)
    with np.errstate(all="ignore"):
        return not (np.linalg.det(H) / w ** 3 > 0)


@dataclass(frozen=True)
class TagParams:
    """Parameters of decoding and verification (stage ``decode_verify``) and of the board-guided
    search (stage ``board``: ``board_guided``, ``guide_tol``).

    Attributes
    ----------
    assoc_tol : float, default 0.5, dot radii
        A detected dot is associated with a tag dot when its centre, mapped to the board by the
        fitted homography, is within this many dot radii of it. Lower it in dense clutter.
    size_tol : float, default 0.35
        Largest relative error of an associated dot's radius on the board (rectified by the
        homography) against the printed radius.
    outlier_k : float, default 4.0, robust sigmas
        Dots whose fit residual exceeds this many robust sigmas (1.4826 MAD, floored at
        ``sigma_floor``) are dropped.
    sigma_floor : float, default 0.02, dot radii
        Floor of the robust sigma (the residual of perfect dots is noise only).
    max_rms : float, default 0.12, dot radii
        Largest RMS residual of the final homography fit (board frame, in printed dot radii).
        The dominant guard against false positives; raise it only for strongly distorted lenses
        used without a camera file.
    min_fraction : float, default 0.5
        Fewest associated dots, as a fraction of the tag's dots expected inside the image.
        Lower it (e.g. 0.3) to accept heavily occluded RUNE-129 tags at some false-positive risk.
    min_dots : int, default 10
        Fewest associated dots, absolute.
    max_spurious : float, default 0.15
        Largest number of detected dots in slots the codeword leaves empty, as a fraction of the
        associated dots.
    min_margin : int, default 1, symbols
        Smallest decision margin accepted (:attr:`TagDetection.margin` of a decoded or
        target-matched reading).
    infer_occlusion : bool, default True
        A slot read as empty is taken for an erasure (not a 0 symbol) unless the image there
        looks like paper: brightness within ``paper_tol`` of the tag's paper level and little
        texture. Occluders then cost erasures (1 unit of the ``2t + e <= d - 1`` budget) instead
        of errors (2 units).
    paper_tol : float, default 0.3, fraction of the paper-ink contrast
        Largest tolerance of the paper test. The paper level is a plane fitted over the tag
        (the gaps between the layers of the sectors that show a dot: illumination gradients
        and vignetting are followed); the tolerance is ``paper_noise_k`` times the spread of
        those paper samples, clipped to ``[paper_tol_min, paper_tol]`` times the contrast. A
        grey card or a hand (0.1-0.75 of full scale on paper of 0.85) is then not paper; an
        occluder as light as the paper cannot be told from it.
    paper_tol_min : float, default 0.1, fraction of the paper-ink contrast
        Smallest tolerance of the paper test (JPEG ringing, residual shading).
    paper_noise_k : float, default 4.0, robust sigmas of the paper samples
    target_match : bool, default True
        When the cyclic-code decoder gives up (more erasures than ``d - 1``, e.g. a sparse
        RUNE-43 word under a large occluder), match the word against the *target's* codewords
        at all 43 rotations instead: accepted if the best (tag, rotation) disagrees in at most
        ``match_max_errors`` of at least ``match_min_known`` read symbols and every other one
        disagrees in ``match_margin`` more. The restricted codebook (the target's few tags)
        keeps this safe; the geometric verification still applies. Turn it off to use the
        code alone.
    match_max_errors : int, default 1, symbols
        Errors allowed in a target match with at least ``match_min_known + 4`` read symbols;
        with fewer, the match must be exact.
    match_min_known : int or None, default None, symbols
        Fewest read (non-erased) symbols for a target match. None: 16 for RUNE-43 (16 bits) and
        8 for RUNE-129 (8 x log2 7 = 22 bits; a tag 70% hidden shows ~12 sectors).
    match_margin : int, default 6, symbols
        Smallest lead of the best (tag, rotation) over the next in disagreeing symbols.
    match_margin_exact : int, default 4, symbols
        The same lead when the best agrees with every read symbol: a wrong rotation would then
        need that many read symbols wrong at once, each a specific wrong value, and the
        geometric verification (dots in the codeword's empty slots) still follows.
    board_guided : bool, default True
        On a multi-tag board, once a tag is decoded the board layout predicts where every other
        tag lies: each missing tag is then looked for at its predicted place (starting from the
        homography of the nearest decoded tag, associated at ``guide_tol``, refitted, associated
        again at ``assoc_tol``) and accepted by the same geometric checks as a decoded tag
        (enough of the expected dots, fit residual, few dots in the codeword's empty slots),
        without a ring search or decoding. This finds tags that cannot be decoded on their own
        (cut by the image border, tiny or heavily foreshortened) and saves the search for them.
        Such detections have ``guided = True``.
    guide_tol : float, default 1.2, dot radii
        Association tolerance of the prediction from a neighbouring tag (its homography carries
        no lens distortion when the camera is only guessed).
    """

    assoc_tol: float = 0.5
    size_tol: float = 0.35
    outlier_k: float = 4.0
    sigma_floor: float = 0.02
    max_rms: float = 0.12
    min_fraction: float = 0.5
    min_dots: int = 10
    max_spurious: float = 0.15
    min_margin: int = 1
    infer_occlusion: bool = True
    paper_tol: float = 0.3
    paper_tol_min: float = 0.1
    paper_noise_k: float = 4.0
    target_match: bool = True
    match_max_errors: int = 1
    match_min_known: int | None = None
    match_margin: int = 6
    match_margin_exact: int = 4
    board_guided: bool = True
    guide_tol: float = 1.2

    def __post_init__(self) -> None:
        for name in ("assoc_tol", "size_tol", "outlier_k", "sigma_floor", "max_rms", "guide_tol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 < self.paper_tol_min <= self.paper_tol:
            raise ValueError(f"paper_tol_min must be in (0, paper_tol], got {self.paper_tol_min}")
        if not self.paper_noise_k > 0:
            raise ValueError(f"paper_noise_k must be positive, got {self.paper_noise_k}")
        if not 0 <= self.min_fraction <= 1:
            raise ValueError(f"min_fraction must be in [0, 1], got {self.min_fraction}")
        if self.min_dots < 4:
            raise ValueError(f"min_dots must be >= 4, got {self.min_dots}")
        if self.max_spurious < 0:
            raise ValueError(f"max_spurious must be >= 0, got {self.max_spurious}")
        if self.match_min_known is not None and self.match_min_known < 1:
            raise ValueError(f"match_min_known must be >= 1 or None, got {self.match_min_known}")


@dataclass(frozen=True)
class TagDetection:
    """One detected, decoded and verified tag.

    Attributes
    ----------
    family : str
    id : int
        runecal id (canonical rotation numbering).
    original_id : int
        The original implementation's numbering.
    rotation : int
        Observed position ``j`` of the reading is printed sector ``(j + rotation) % 43``.
    errors : int
        Read symbols that disagree with the accepted codeword: those the cyclic-code decoder
        corrected, or (``TagParams.target_match``) those of the best target match (a partly
        read sector counts when a read slot disagrees). For a ``guided`` tag: its dots found
        in slots the codeword leaves empty (equal to ``n_spurious``).
    erasures : int
        Erased symbols of the read word (a slot unreadable or inferred occluded, or a RUNE-129
        sector read with no dot). For a ``guided`` tag: sectors of the tag with none of its dots associated,
        ``43 - (sectors with an associated dot)``.
    margin : int, symbols
        Decision margin ``D2 - D1`` (:attr:`runecal.coding.Decoding.margin`): ``D1`` the
        disagreements (non-erased symbols) with the accepted codeword, ``D2`` with the
        nearest *other* codeword of the family over all rotations; exact when the decoder
        searched exhaustively (RUNE-43 by default), else its lower bound ``d - e - 2 D1``
        (RUNE-129). For a target match, ``D2`` is over the target's codewords only (the second
        best of the two best rotations of each of its tags). 0 for a ``guided`` tag.
    tag_index : int
        Index into ``target.tags``.
    dot_layer, dot_sector : (D,) int
        Each dot's slot on the print.
    dot_index : (D,) int
        Index into ``target.dot_xyz`` (and ``target.points``).
    dot_index_image : (D,) int
        Index into the image's ellipses.
    xy : (D, 2) float, pixels
        Best estimate of the projected dot centre (bias-corrected when a pose is known;
        see ``centre_kind``).
    xy_ellipse : (D, 2) float, pixels
        Fitted ellipse centres.
    conic : (D, 3, 3) float
        Pixel conics of the dots.
    residual : (D,) float, pixels
        Ellipse-fit residuals (:attr:`runecal.detect.dots.Ellipses.residual`).
    fit_residual : (D,) float, dot radii
        Distance of each dot from the fitted homography's prediction, on the board.
    homography : (3, 3) float
        Board frame (x, y mm, tag plane z = 0) -> undistorted pixels (``K H_normalized``).
    rms_px : float, pixels
        Per-point RMS of the homography fit, in undistorted pixels.
    n_expected : int
        Dots of the tag expected inside the image.
    n_spurious : int
        Detected dots found in slots the codeword leaves empty.
    rt_cam_tag : (6,) float or None
        Pose board -> camera from this tag's dots alone (Rodrigues rad, mm), with the camera
        or focal-length estimate used.
    centre_kind : str
        ``"ellipse"`` (xy = ellipse centres) or ``"projected"`` (bias-corrected).
    guided : bool
        Found by stage ``board`` from the board layout and a decoded neighbour
        (``TagParams.board_guided``), not decoded on its own: ``rotation`` is then 0 (board
        orientation) and ``errors``, ``erasures`` and ``margin`` have the meanings given above
        for guided tags (no word was read).
    """

    family: str
    id: int
    original_id: int
    rotation: int
    errors: int
    erasures: int
    margin: int
    tag_index: int
    dot_layer: np.ndarray
    dot_sector: np.ndarray
    dot_index: np.ndarray
    dot_index_image: np.ndarray
    xy: np.ndarray
    xy_ellipse: np.ndarray
    conic: np.ndarray
    residual: np.ndarray
    fit_residual: np.ndarray
    homography: np.ndarray
    rms_px: float
    n_expected: int
    n_spurious: int
    rt_cam_tag: np.ndarray | None = None
    centre_kind: str = "ellipse"
    guided: bool = False

    def __len__(self) -> int:
        return len(self.dot_index)


class TagVerifier:
    """Stage ``decode_verify`` for one image: callable on ring candidates (``verify`` of
    :func:`runecal.detect.s07_rings.find_rings`); a :class:`TagDetection` or None.

    Also the checks that stage ``board`` (:class:`runecal.detect.s09_board.BoardCompleter`)
    applies to predicted tags: :meth:`associate`, :meth:`finish`, :meth:`reject`.

    Parameters
    ----------
    target : runecal.targets.Target
    planes : runecal.detect.s06_planes.DotPlanes
        The image's dots in normalized coordinates.
    ellipses : Ellipses
        The image's dots (pixel centres, conics, residuals).
    camera : runecal.camera.Camera
        Camera (or focal-length estimate) the normalized coordinates refer to.
    in_image : callable
        Whether normalized points (with their dot radius) can be read (see find_rings).
    params : TagParams
    """

    def __init__(self, target, planes, ellipses, camera, in_image, params: TagParams = TagParams(),
                 gray=None):
        from ..coding import get_family

        self.target = target
        self.planes = planes
        self.ellipses = ellipses
        self.camera = camera
        self.in_image = in_image
        self.params = params
        self.fams = {}
        self.tables = {}
        for fam in {t.family for t in target.tags}:
            f = get_family(fam)
            self.fams[fam] = f
            L = FAMILIES[fam][0]
            self.tables[fam] = np.array(
                [int(f.symbol_from_layers(np.array([(b >> l) & 1 for l in range(L)], bool)))
                 for b in range(2 ** L)], int)
        self.tree = planes.index()
        self.good = self.tree.good if self.tree is not None else np.zeros(0, np.int64)
        self.used = np.zeros(len(planes), bool)
        self.rejections: dict[str, int] = {}
        # tag index -> its empty slots (_empty_slots): geometry of the target, kept with it
        self._empty_cache = target.__dict__.setdefault("_runecal_empty_slots", {})
        self._match_cache: dict = {}  # family -> _target_codewords
        self._gray_src = gray
        self._gray = None
        self._grey_done = None  # (ny, nx) bool: its converted tiles, when _gray is converted by tiles

    def _sample(self, q: np.ndarray) -> np.ndarray:
        """Grey levels (bilinear) at pixel points (M, 2); NaN outside the image."""
        import cv2

        m = q.astype(np.float32).reshape(-1, 1, 2)
        out = cv2.remap(self._grey_at(m.reshape(-1, 2)), m[..., 0], m[..., 1], cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
        return out.reshape(-1)

    def _grey_at(self, q: np.ndarray) -> np.ndarray:
        """The image in grey levels (:func:`runecal.detect.s01_image.as_gray`), converted at
        least where ``cv2.remap`` reads the points ``q`` (M, 2) float32.

        A large integer grey or uint8 colour image, which ``as_gray`` converts pixel by pixel,
        is converted in ``_GREY_TILE`` tiles as the points reach them (each tile once; the tags'
        samples cover a fraction of a large image), into an image whose other pixels are
        never read; a small one (``_GREY_WHOLE_PIXELS``) and a float image, whose conversion
        depends on all its pixels, are converted whole, once."""
        from .s01_image import as_gray

        if self._gray is not None and self._grey_done is None:
            return self._gray  # converted whole
        src = self._gray_src
        if self._gray is None:
            if not (_converts_per_pixel(src) and src.shape[0] * src.shape[1] > _GREY_WHOLE_PIXELS):
                self._gray = as_gray(src)
                return self._gray
            h, w = src.shape[:2]
            self._gray = np.empty((h, w), np.float32)  # pages are touched only where converted
            self._grey_done = np.zeros((-(-h // _GREY_TILE), -(-w // _GREY_TILE)), bool)
        h, w = src.shape[:2]
        T = _GREY_TILE
        box = _sample_box(q, w, h)
        if box is not None:
            u0, v0, u1, v1 = box
            todo = np.argwhere(~self._grey_done[v0 // T:(v1 - 1) // T + 1, u0 // T:(u1 - 1) // T + 1])
            for ty, tx in todo + (v0 // T, u0 // T):
                a, b = int(ty) * T, int(tx) * T
                self._gray[a:a + T, b:b + T] = as_gray(src[a:a + T, b:b + T])
                self._grey_done[ty, tx] = True
        return self._gray

    def _to_px(self, H: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Pixels (M, 2) of tag-reference points ``t`` (M, 2) under ``H`` (tag-reference -> normalized)."""
        from ..camera import distort_normalized

        x = apply_h(H, t)
        if np.any(self.camera.dist):  # (a guessed pinhole camera has none)
            x = distort_normalized(x, self.camera.dist)
        return self.camera.normalized_to_pixel(x)

    def _paper_level(self, H: np.ndarray, family: str, sectors: np.ndarray) -> float:
        """Grey level of the paper of a tag, NaN if it cannot be measured.

        Sampled in the gaps between (and just outside) the layers of the sectors in ``sectors``
        (observed positions holding a detected dot): those points are paper whenever the sector
        is visible, whatever the codeword, and are at least ~0.8 dot radii from any dot edge. The
        empty slots themselves are no good under a large occluder, which hides most of them.
        """

        if len(sectors) < 2:
            return math.nan
        r = layer_radii(family)
        gaps = np.concatenate([(r[:-1] + r[1:]) / 2, [r[-1] + 0.1]]) if len(r) > 1 \
            else np.array([r[0] - 0.1, r[0] + 0.1])
        th = 2 * np.pi * np.asarray(sectors, float) / SECTORS
        t = (gaps[:, None, None] * np.stack([np.cos(th), -np.sin(th)], -1)[None]).reshape(-1, 2)
        v = self._sample(self._to_px(H, t))
        return float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan

    def _occluded(self, cand: RingCandidate) -> np.ndarray:
        """(L, 43) bool: empty slots whose image does not look like paper (section 2.3 erasures).

        An empty slot is occluded unless its centre and 4 points at 0.6 dot radii around it all
        lie within the paper test's tolerance of the local paper level
        (:meth:`_paper_plane`); the ink level is the median at the centres of the slots read.
        Only those points are sampled, the paper plane first: a reading whose paper cannot be
        measured, or shows less than 10 grey levels of contrast, has no occluded slot.
        """
        st = cand.slot_state
        empty = st == 0
        present = st == 1
        occ = np.zeros_like(empty)
        if self._gray_src is None or not empty.any() or not present.any():
            return occ
        fit = self._paper_plane(cand.H, cand.family, present)
        if fit is None:
            return occ
        coef, sigma_p = fit
        t = slot_coordinates(cand.family)  # (L, 43, 2)
        ink = np.nanmedian(self._sample(self._to_px(cand.H, t[present])))
        contrast = coef[0] - ink
        if not contrast > 10:
            return occ
        r = (layer_radii(cand.family) / RING_TO_DOT)[:, None] * np.ones((1, SECTORS))
        # centre and 4 points at 0.6 dot radii
        offs = np.array([[0, 0], [0.6, 0], [-0.6, 0], [0, 0.6], [0, -0.6]])
        pts = t[empty][:, None, :] + r[empty][:, None, None] * offs  # (E, 5, 2)
        v = self._sample(self._to_px(cand.H, pts.reshape(-1, 2))).reshape(-1, 5)
        paper = coef[0] + pts[..., 0] * coef[1] + pts[..., 1] * coef[2]  # (E, 5) local paper level
        p = self.params
        tol = float(np.clip(p.paper_noise_k * sigma_p, p.paper_tol_min * contrast, p.paper_tol * contrast))
        with np.errstate(invalid="ignore"):
            looks_paper = (np.abs(v - paper) < tol).all(axis=-1)
        occ[empty] = ~looks_paper
        return occ

    def _paper_plane(self, H: np.ndarray, family: str, present: np.ndarray):
        """Paper level over a tag as a plane in tag-reference coordinates, and its spread.

        Sampled next to each dot read (``present``, (L, 43) bool): on its sector's radius,
        half-way to the neighbouring layers (or as far beyond the innermost and outermost
        layers), points that are paper whenever that dot is visible, whatever the codeword,
        ~0.8 dot radii or more from any dot edge; an occluder that hides the tag's centre or a
        neighbouring layer does not reach them as it reaches a sector's other gaps. A
        least-squares plane ``a + b t_x + c t_y`` (an illumination gradient or vignetting
        across the tag) is refitted without the samples beyond 3 robust sigmas (a dot edge, an
        occluder's edge). Returns ``((a, b, c), sigma)`` with ``sigma`` the robust spread
        (1.4826 MAD, at least 0.5) of the kept samples, grey levels; None with fewer than 6
        finite samples.
        """

        r = layer_radii(family)
        if len(r) > 1:
            mid = (r[:-1] + r[1:]) / 2
            lo = np.concatenate([[r[0] - (mid[0] - r[0])], mid])  # (L,) gap inside layer l
            hi = np.concatenate([mid, [r[-1] + (r[-1] - mid[-1])]])  # (L,) gap outside it
        else:
            lo, hi = np.array([r[0] - 0.1]), np.array([r[0] + 0.1])
        l_d, j_d = np.nonzero(present)
        if len(l_d) < 3:
            return None
        th = 2 * np.pi * j_d.astype(float) / SECTORS
        u = np.stack([np.cos(th), -np.sin(th)], -1)
        t = np.concatenate([lo[l_d, None] * u, hi[l_d, None] * u])
        v = self._sample(self._to_px(H, t))
        fin = np.isfinite(v)
        if fin.sum() < 6:
            return None
        t, v = t[fin], v[fin]
        A = np.column_stack([np.ones(len(t)), t])
        keep = np.ones(len(v), bool)
        for _ in range(2):
            coef = np.linalg.lstsq(A[keep], v[keep], rcond=None)[0]
            res = v - A @ coef
            sig = 1.4826 * float(np.median(np.abs(res[keep] - np.median(res[keep]))))
            keep = np.abs(res) <= 3 * max(sig, 1.0)
            if keep.sum() < 6:
                return None
        return coef, max(sig, 0.5)

    def reject(self, why: str):
        """Count a rejected reading under ``why`` (:attr:`rejections`); returns None."""
        self.rejections[why] = self.rejections.get(why, 0) + 1
        return None

    def word(self, cand: RingCandidate) -> np.ndarray:
        """Observed symbols (43,) of a reading; -1 = erasure."""
        return self._word(cand, self._occluded(cand) if self.params.infer_occlusion else None)

    def _word(self, cand: RingCandidate, occluded: np.ndarray | None) -> np.ndarray:
        """Symbols (43,) of a reading, -1 where a slot is unreadable or in ``occluded`` ((L, 43)
        bool, :meth:`_occluded`; None: no occlusion analysis)."""
        L = cand.slot_state.shape[0]
        bits = np.zeros(SECTORS, int)
        for l in range(L):
            bits |= (cand.slot_state[l] == 1).astype(int) << l
        sym = self.tables[cand.family][bits]
        bad = cand.slot_state < 0
        if occluded is not None:
            bad = bad | occluded
        sym[np.any(bad, axis=0)] = -1
        return sym

    def __call__(self, cand: RingCandidate):
        fam = self.fams.get(cand.family)
        if fam is None:
            return self.reject("family not in target")
        # fast path: a reading that decodes with no correction needs no occlusion analysis
        word = self._word(cand, None)
        dec = fam.decode(word)
        occ = None
        if not (dec and dec.errors == 0) and self.params.infer_occlusion:
            occ = self._occluded(cand)
            if occ.any():  # (else the same word, the same decoding)
                word = self._word(cand, occ)
                dec = fam.decode(word)
        if not dec and self.params.target_match:
            dec = self._match_target(word, cand.family, fam, cand, occ)
        if not dec:
            return self.reject("undecodable")
        if int(dec.margin) < self.params.min_margin:
            return self.reject("low margin")
        ti = self.target.tag_index(cand.family, int(dec.id))
        if ti is None:
            return self.reject("id not in target")
        return self._verify(cand, dec, ti)

    def _match_target(self, word: np.ndarray, family: str, fam, cand: RingCandidate | None = None,
                      occ: np.ndarray | None = None):
        """Nearest codeword of the target's tags over all rotations (see ``target_match``).

        With the reading ``cand``, a sector that is only partly read (an occluder's edge cuts
        it: some slots read, the others erased) also counts: a hypothesis disagrees with it
        when a read slot disagrees with the codeword's slot there. Such a sector counts as the
        fraction of its slots read towards ``match_min_known``; at least half of that must be
        wholly read sectors. ``occ`` is the reading's :meth:`_occluded` when already computed.
        """
        from types import SimpleNamespace

        p = self.params
        known = word >= 0
        min_known = p.match_min_known
        if min_known is None:
            min_known = _MATCH_MIN_KNOWN[family]
        L = FAMILIES[family][0]
        slot_known = slot_bit = None
        if cand is not None and L > 1:
            st = cand.slot_state
            if occ is None:
                occ = self._occluded(cand) if p.infer_occlusion else np.zeros(st.shape, bool)
            slot_known = (st == 1) | ((st == 0) & ~occ)  # (L, 43)
            slot_bit = st == 1
            # (a sector read all empty is impossible on RUNE-129: something paper-like hides it)
            partial = slot_known.any(axis=0) & ~slot_known.all(axis=0) & ~known
        else:
            partial = np.zeros(SECTORS, bool)
        n_known = int(known.sum())
        # a partly read sector counts by its share of read slots (1 of 3: a third of a symbol)
        n_eff = n_known + (float(slot_known[:, partial].sum()) / L if partial.any() else 0.0)
        if n_eff < min_known or n_known < min_known / 2:
            return None
        max_err = p.match_max_errors if n_eff >= min_known + 4 else 0
        codes = self._target_codewords(family)
        if codes is None:
            return None
        ids, cw_rot, cw_idx, inv = codes
        mism = ((cw_rot != word) & known).sum(2)  # (T, 43): per tag and rotation
        if partial.any():
            pj = np.flatnonzero(partial)
            cw_bits = inv[cw_idx[:, :, pj]]  # (T, 43, P, L)
            dis = (cw_bits != slot_bit[:, pj].T) & slot_known[:, pj].T
            mism = mism + dis.any(axis=3).sum(2)
        best = []
        for tid, m in zip(ids, mism):
            for r in np.argsort(m)[:2]:
                best.append((int(m[r]), tid, int(r)))
        best.sort()
        if best[0][0] > max_err:
            return None
        need = p.match_margin_exact if best[0][0] == 0 else p.match_margin
        if len(best) > 1 and best[1][0] - best[0][0] < need:
            return None
        e, tid, rot = best[0]
        return SimpleNamespace(id=tid, original_id=int(fam.original_id(tid)), rotation=rot, errors=e,
                               erasures=int((~known).sum()),
                               margin=int(best[1][0] - e) if len(best) > 1 else int(known.sum()))

    def _target_codewords(self, family: str):
        """The target's tags of ``family`` for :meth:`_match_target` (computed once per family).

        Returns ``(ids, cw_rot, cw_idx, inv)`` or None without such tags: ``ids`` the tag ids
        (T), ``cw_rot`` (T, 43, 43) int the codeword symbol of each tag at ``[rotation, j]``
        (printed sector ``(j + rotation) % 43``), ``cw_idx`` the same clipped to the rows of
        ``inv``, ``inv`` (q, L) bool the layer bits of each symbol (inverse of the bits ->
        symbol table).
        """
        if family not in self._match_cache:
            tags = [t for t in self.target.tags if t.family == family]
            codes = None
            if tags:
                L = FAMILIES[family][0]
                j = np.arange(SECTORS)
                rots = (j[None, :] + j[:, None]) % SECTORS  # [rotation, j] -> printed sector
                cw = np.stack([np.asarray(t.codeword) for t in tags])
                inv = np.zeros((int(self.tables[family].max()) + 1, L), bool)
                for b, sym in enumerate(self.tables[family]):
                    if sym >= 0:
                        inv[sym] = [(b >> l) & 1 for l in range(L)]
                cw_rot = cw[:, rots]
                codes = ([t.id for t in tags], cw_rot, np.clip(cw_rot, 0, len(inv) - 1), inv)
            self._match_cache[family] = codes
        return self._match_cache[family]

    # -- verification ---------------------------------------------------------------------
    def associate(self, Hb: np.ndarray, xy_b: np.ndarray, rad_b: np.ndarray, tol: float | None = None):
        """Nearest unused image dot to each board point under homography ``Hb`` (board -> norm).

        ``xy_b`` (M, 2) board points, mm; ``rad_b`` (M,) their dot radii, mm; ``tol`` the
        association tolerance in dot radii (default ``TagParams.assoc_tol``).

        Returns (image dot index or -1 (M,), board residual in dot radii (M,)).
        """
        p = self.params
        M = len(xy_b)
        out = np.full(M, -1)
        res = np.full(M, np.inf)
        if self.tree is None or M == 0:
            return out, res
        x = apply_h(Hb, xy_b)
        fin = np.all(np.isfinite(x), axis=1)
        if not fin.any():
            return out, res
        idx = np.flatnonzero(fin)
        win, dots, d = match_slots(self.planes, self.tree, self.good, self.used, Hb, x[idx], xy_b[idx], rad_b[idx],
                                   p.assoc_tol if tol is None else tol, p.size_tol)
        out[idx[win]] = dots
        res[idx[win]] = d
        return out, res

    def _verify(self, cand: RingCandidate, dec, ti: int):
        tg = self.target
        tag = tg.tags[ti]
        rot = int(dec.rotation)
        sel = np.flatnonzero(tg.dot_tag == ti)
        lay = tg.dot_layer[sel]
        sec = tg.dot_sector[sel]
        # observed position of each printed sector: j = (s - rotation) % 43
        j = (sec - rot) % SECTORS
        seed = cand.slot_dot[lay, j]
        m = seed >= 0
        if m.sum() < 6:
            return self.reject("too few consistent dots")
        # the reading's grid, re-expressed from the board: printed sector s sits at observed
        # position s - rotation, i.e. tag-reference = rotation by -theta_rot of (board - c) / R
        thr = 2 * np.pi * rot / SECTORS
        c_, s_ = math.cos(thr), math.sin(thr)
        A = np.array([[tag.radius * c_, tag.radius * s_, tag.center[0]],
                      [-tag.radius * s_, tag.radius * c_, tag.center[1]], [0.0, 0.0, 1.0]])
        Hb = cand.H @ np.linalg.inv(A)
        Hb = Hb / Hb[2, 2]
        return self.finish(cand.family, Hb, ti, dec, seed=np.where(m, seed, -1))

    def finish(self, family: str, Hb: np.ndarray, ti: int, dec, seed: np.ndarray | None = None,
                guided: bool = False):
        """Re-associate every dot of tag ``ti`` under ``Hb`` (board -> normalized), drop
        outliers, refit, and apply the acceptance checks; ``seed`` (D,) is the reading's dot of
        each tag dot (-1 none), None when there was no reading.

        ``dec`` gives ``id``, ``original_id``, ``rotation``, ``errors``, ``erasures`` and
        ``margin`` (a :class:`runecal.coding.Decoding` or the same fields); with ``guided``
        (stage ``board``) ``errors`` and ``erasures`` are replaced as :class:`TagDetection`
        describes. Returns the :class:`TagDetection`, or None (the rejection counted) when a
        check fails; an accepted tag's dots are marked used."""
        p = self.params
        tg = self.target
        tag = tg.tags[ti]
        sel = np.flatnonzero(tg.dot_tag == ti)
        lay = tg.dot_layer[sel]
        sec = tg.dot_sector[sel]
        xy_b = tg.dot_xyz[sel, :2]
        rad_b = tg.dot_radius[sel]
        rot = int(dec.rotation)
        # re-associate every tag dot, drop outliers, refit
        img, res = self.associate(Hb, xy_b, rad_b)
        ok = img >= 0
        if ok.sum() < max(6, p.min_dots // 2):
            return self.reject("too few dots after association")
        r = res[ok]
        sigma = max(1.4826 * np.median(np.abs(r - np.median(r))), p.sigma_floor)
        keep = ok.copy()
        keep[ok] = r <= np.median(r) + p.outlier_k * sigma
        # the reading's grid was fitted to exactly these dots: when association adds and drops
        # nothing, a refit would return the same homography (same points, same image-space
        # least squares), so the association stands
        if not (seed is not None and np.array_equal(img, seed) and keep.sum() == ok.sum()):
            H2 = fit_homography(xy_b[keep], self.planes.x0[img[keep]])
            if H2 is None:
                return self.reject("degenerate fit")
            Hb = H2
            img, res = self.associate(Hb, xy_b, rad_b)
            ok = img >= 0
            if ok.any():  # the same robust cut on the final association
                r = res[ok]
                sigma = max(1.4826 * np.median(np.abs(r - np.median(r))), p.sigma_floor)
                bad = np.flatnonzero(ok)[r > np.median(r) + p.outlier_k * sigma]
                ok[bad] = False
                img[bad] = -1
        if mirrored(Hb, tag.center):
            return self.reject("mirrored reading")
        n = int(ok.sum())
        # expected visible dots: inside the image by the fitted homography
        xn = apply_h(Hb, xy_b)
        fin = np.all(np.isfinite(xn), axis=1)
        vis = np.zeros(len(sel), bool)
        if fin.any():
            # tag-reference radii for the in-image test: the dot radius relative to R
            t_ref = (xy_b - tag.center) / tag.radius
            Hr = Hb @ np.array([[tag.radius, 0, tag.center[0]], [0, tag.radius, tag.center[1]], [0, 0, 1]])
            vis[fin] = self.in_image(xn[fin], Hr, t_ref[fin], rad_b[fin] / tag.radius)
        if p.infer_occlusion and self._gray_src is not None:
            vis &= ~self._hidden(Hb, xy_b, tag, ti, family, ok, vis)
        n_exp = int(vis.sum())
        if n < p.min_dots:
            return self.reject("too few dots")
        if n < p.min_fraction * n_exp:
            return self.reject("too few of the expected dots")
        resid = res[ok]
        rms = float(np.sqrt(np.mean(resid ** 2)))
        if rms > p.max_rms:
            return self.reject("fit residual too large")
        # spurious dots in slots the codeword leaves empty
        n_spur = self._spurious(Hb, tag, ti, family)
        if n_spur > p.max_spurious * n:
            return self.reject("dots in empty slots")
        img_ok = img[ok]
        self.used[img_ok] = True
        ell = self.ellipses
        K = self.camera.K
        Hpx = K @ Hb
        Hpx = Hpx / Hpx[2, 2]
        # per-point RMS in undistorted pixels
        und = self.camera.normalized_to_pixel(self.planes.x0[img_ok])
        pred = apply_h(Hpx, xy_b[ok])
        rms_px = float(np.sqrt(np.mean(np.sum((und - pred) ** 2, axis=1))))
        xy_e = np.asarray(ell.center, float)[img_ok]
        if guided:
            errors, erasures = n_spur, int(SECTORS - len(np.unique(sec[ok])))
        else:
            errors, erasures = int(dec.errors), int(dec.erasures)
        return TagDetection(
            family=family, id=int(dec.id), original_id=int(dec.original_id), rotation=rot,
            errors=errors, erasures=erasures, margin=int(dec.margin), tag_index=ti,
            dot_layer=lay[ok].astype(int), dot_sector=sec[ok].astype(int), dot_index=sel[ok].astype(int),
            dot_index_image=img_ok.astype(int), xy=xy_e.copy(), xy_ellipse=xy_e,
            conic=np.asarray(ell.conic, float)[img_ok], residual=np.asarray(ell.residual, float)[img_ok],
            fit_residual=resid, homography=Hpx, rms_px=rms_px, n_expected=n_exp, n_spurious=n_spur,
            guided=guided)

    def _hidden(self, Hb, xy_b, tag, ti, family, ok, vis) -> np.ndarray:
        """Missing tag dots whose image is neither ink nor paper (under an occluder)."""
        from ..camera import distort_normalized

        miss = vis & ~ok
        hidden = np.zeros(len(xy_b), bool)
        if not miss.any() or not ok.any():
            return hidden
        def px(xy):
            x = apply_h(Hb, xy)
            return self.camera.normalized_to_pixel(distort_normalized(x, self.camera.dist))

        ink = np.nanmedian(self._sample(px(xy_b[ok])))
        # paper: between the layers of the printed sectors whose dots were found
        Hr = Hb @ np.array([[tag.radius, 0, tag.center[0]], [0, tag.radius, tag.center[1]], [0, 0, 1]])
        sec = self.target.dot_sector[self.target.dot_tag == ti][ok]
        paper = self._paper_level(Hr, family, np.unique(sec))
        contrast = paper - ink
        if not contrast > 10:
            return hidden
        # a missing dot is genuinely missing (not hidden) if its slot shows paper, or shows a
        # dark blob with paper around it (a dot the dot stages failed on); anything else is hidden
        mi = np.flatnonzero(miss)
        ang = np.linspace(0, 2 * np.pi, 6, endpoint=False)
        ring = xy_b[mi, None, :] + 1.8 * (np.linalg.norm(xy_b[mi] - tag.center, axis=1) / RING_TO_DOT)[:, None, None] \
            * np.stack([np.cos(ang), np.sin(ang)], -1)[None]
        vc = self._sample(px(xy_b[mi]))
        vr = self._sample(px(ring.reshape(-1, 2))).reshape(len(mi), -1)
        tol = self.params.paper_tol * contrast
        with np.errstate(invalid="ignore"):
            is_paper = np.abs(vc - paper) < tol
            is_dot = (np.abs(vc - ink) < tol) & np.all(np.abs(vr - paper) < tol, axis=1)
        hidden[mi] = ~(is_paper | is_dot)
        return hidden

    def _empty_slots(self, tag, ti: int, family: str):
        """Board positions (M, 2) mm and dot radii (M,) of the slots the codeword leaves empty
        (computed once per tag)."""
        cache = self._empty_cache
        if ti not in cache:
            cache[ti] = self._empty_slots_of(tag, ti, family)
        return cache[ti]

    def _empty_slots_of(self, tag, ti: int, family: str):

        tg = self.target
        L = FAMILIES[family][0]
        radii = layer_radii(family) * tag.radius
        full = np.ones((L, SECTORS), bool)
        sel = tg.dot_tag == ti
        full[tg.dot_layer[sel], tg.dot_sector[sel]] = False  # True where empty
        l_e, s_e = np.nonzero(full)
        th = 2 * np.pi * s_e / SECTORS
        xy = np.column_stack([tag.center[0] + radii[l_e] * np.cos(th), tag.center[1] - radii[l_e] * np.sin(th)])
        return xy.reshape(-1, 2), radii[l_e] / RING_TO_DOT

    def _spurious(self, Hb: np.ndarray, tag, ti: int, family: str) -> int:
        """Detected dots in the slots of tag ``ti`` that the codeword leaves empty."""
        xy, rad = self._empty_slots(tag, ti, family)
        if not len(xy):
            return 0
        img, _ = self.associate(Hb, xy, rad)
        return int((img >= 0).sum())


def _converts_per_pixel(image) -> bool:
    """Whether :func:`runecal.detect.s01_image.as_gray` converts ``image`` pixel by pixel
    (integer grey, uint8 colour), so that a crop converts to the crop of the conversion."""
    return isinstance(image, np.ndarray) and image.dtype.kind in "biu" \
        and (image.ndim == 2 or image.dtype == np.uint8)


def _sample_box(q: np.ndarray, width: int, height: int):
    """``(u0, v0, u1, v1)`` (pixels, end exclusive) of the image box that holds every pixel
    ``cv2.remap`` reads for the points ``q`` (M, 2) float32 (their bilinear neighbours inside
    the image); None when there is none (every point a pixel or more out of the image).

    ``cv2.remap`` rounds a coordinate to 1/32 pixel, so a point ``u`` reads pixels
    ``floor(u)`` to ``floor(u) + 2`` at most; the box keeps one more on each side."""
    fin = q[np.isfinite(q).all(1)]
    if not len(fin):
        return None
    lo, hi = fin.min(0), fin.max(0)
    u0, v0 = min(max(math.floor(lo[0]) - 1, 0), width), min(max(math.floor(lo[1]) - 1, 0), height)
    u1, v1 = min(max(math.floor(hi[0]) + 4, 0), width), min(max(math.floor(hi[1]) + 4, 0), height)
    return (u0, v0, u1, v1) if u1 > u0 and v1 > v0 else None


#: Tile side (pixels) of the grey conversion of :meth:`TagVerifier._grey_at`, and the image
#: size (pixels) up to which it converts the whole image at once: below it the conversion
#: costs less than the tiles' bookkeeping over a detection's 20-40 samplings (~30 us each).
_GREY_TILE = 256
_GREY_WHOLE_PIXELS = 4_000_000
