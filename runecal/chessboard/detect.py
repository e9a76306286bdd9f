"""Chessboard corner detection: images -> ordered inner corners (stage 1 of the chessboard path).

Pipeline per image (numbered as in the code):

1. The classic ``cv2.findChessboardCorners`` (adaptive threshold + quad linking) followed by
   ``cv2.cornerSubPix`` with a window sized from the corner spacing. The default: the more
   accurate corners (reports/chessboard_real.md: on rendered boards with known corners
   ``cornerSubPix`` errs by 0.01-0.1 px RMS, SB with ``CALIB_CB_ACCURACY`` by 0.2-0.45 px;
   on OpenCV's stereo photos the classic corners fit with 0.195 / 0.207 px RMS per point
   before any rejection, SB's with 0.256 / 0.250 px).
2. On failure, ``cv2.findChessboardCornersSB`` with ``CALIB_CB_ACCURACY`` (sector-based
   detector with the localized Radon transform refinement [1]; corners already sub-pixel): the
   more robust finder (blur, clutter, low contrast).
3. Canonical ordering (see below), then the evidence the calibration and reports use: which
   detector, corner spacing, the chessboard sharpness (edge width, px) and the colour-parity
   contrast that decided the order.

Corner order
------------
OpenCV returns ``cols * rows`` corners row-major (``patternSize = (cols, rows)``, index
``j * cols + i``), which is the order of :func:`runecal.targets.layout.chessboard`'s
``corner_xyz``. The *grid geometry* of a ``cols != rows`` board fixes which way is "along a
row", and OpenCV fixes the handedness, but a 180-degree turn of the grid maps it onto itself:
the two detectors do not agree on it (on the OpenCV stereo sample photos the SB detector
returns every image in the exact reverse order of the classic one; OpenCV issue #22083). For a
single camera this only changes the recovered pose; for a stereo pair it is fatal.

The squares' colours settle it when ``cols + rows`` is odd (e.g. 9x6): the outer corner squares
on one side are black, on the other white. runecal's convention, the Target's: **corner 0 is the
inner corner touching the black corner square** (the printed top-left square is black), i.e.
interior squares ``(i + j)`` even are dark, with ``i, j`` counting squares from that corner. The
parity contrast (mean brightness of the interior squares expected white minus those expected
black) is measured on the detected grid; when negative the order is reversed (``k -> M - 1 - k``).
On the stereo sample this is OpenCV's classic detector's order.

When ``cols + rows`` is even the board looks the same after a 180-degree turn (colours included):
nothing in the image can choose, OpenCV's own order is kept and ``order_ambiguous`` is set. A
stereo calibration with such a board must check its pairs (or use a board with ``cols + rows``
odd, the usual advice). Square boards (``cols == rows``) add a 90-degree ambiguity, also flagged.

References
----------
.. [1] A. Duda, U. Frese, "Accurate Detection and Localization of Checkerboard Corners for
   Calibration", BMVC 2018 (the algorithm behind ``findChessboardCornersSB``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import InputFileError

__all__ = [
    "ChessboardParams",
    "ChessboardDetection",
    "parse_board",
    "parse_square",
    "board_target",
    "detect_chessboard",
    "detect_chessboard_files",
    "read_gray",
    "chessboard_observations",
    "draw_detection",
]

#: Length units accepted by ``--square`` -> millimetres per unit.
_UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4, "inch": 25.4, "": 1.0}


@dataclass(frozen=True)
class ChessboardParams:
    """Parameters of chessboard corner detection.

    Attributes
    ----------
    method : str, default "auto"
        ``"auto"``: the classic detector + ``cornerSubPix`` (the more accurate corners),
        falling back to SB where it finds nothing; ``"sb"`` or ``"classic"`` to force one
        (e.g. to compare them).
    sb_accuracy : bool, default True
        ``CALIB_CB_ACCURACY``: up-sample and refine corners in SB (better sub-pixel accuracy at
        some cost in time). Turn off only for speed.
    sb_normalize : bool, default True
        ``CALIB_CB_NORMALIZE_IMAGE`` for SB (equalise the histogram first). Keep on unless the
        images are already well exposed and speed matters.
    sb_exhaustive : bool, default False
        ``CALIB_CB_EXHAUSTIVE``: SB's extensive search. Off by default: on the OpenCV stereo
        sample it *loses* one image (right09) that the default search finds; turn on for
        cluttered scenes where SB finds nothing.
    classic_flags : int, default 3
        Flags of the classic detector; 3 = ``CALIB_CB_ADAPTIVE_THRESH | CALIB_CB_NORMALIZE_IMAGE``
        (OpenCV's default). Add ``CALIB_CB_FILTER_QUADS`` (4) for cluttered backgrounds.
    subpix_half_window : int, px, default 5
        Largest half-size of the ``cornerSubPix`` window (window ``2 w + 1`` px). The window used
        is ``min(this, max(2, floor(0.45 * spacing)))`` so that it never reaches the
        neighbouring corners (``spacing``: smallest corner-to-corner distance in the image, px).
        Raise for high-resolution images with large squares.
    subpix_max_iter : int, default 40
        Iteration cap of ``cornerSubPix``.
    subpix_eps : float, px, default 1e-3
        Stop ``cornerSubPix`` when a corner moves less than this.
    canonical_order : bool, default True
        Put corner 0 next to the black corner square (module docstring). Turn off only to get
        OpenCV's raw order, e.g. to study it.
    min_parity_contrast : float, grey levels (0-255), default 20
        Below this absolute contrast between the two colour classes of squares, the colour
        decision is not trusted and ``order_ambiguous`` is set (the order stays OpenCV's).
        Real boards give 100-220; lower it only for very low-contrast prints.
    """

    method: str = "auto"
    sb_accuracy: bool = True
    sb_normalize: bool = True
    sb_exhaustive: bool = False
    classic_flags: int = 3
    subpix_half_window: int = 5
    subpix_max_iter: int = 40
    subpix_eps: float = 1e-3
    canonical_order: bool = True
    min_parity_contrast: float = 20.0

    def __post_init__(self) -> None:
        if self.method not in ("auto", "sb", "classic"):
            raise ValueError(f"method must be 'auto', 'sb' or 'classic', got {self.method!r}")
        if int(self.subpix_half_window) < 1:
            raise ValueError(f"subpix_half_window must be >= 1 px, got {self.subpix_half_window}")
        if int(self.subpix_max_iter) < 1:
            raise ValueError(f"subpix_max_iter must be >= 1, got {self.subpix_max_iter}")
        if not self.subpix_eps > 0:
            raise ValueError(f"subpix_eps must be > 0 px, got {self.subpix_eps}")
        if not self.min_parity_contrast >= 0:
            raise ValueError(f"min_parity_contrast must be >= 0, got {self.min_parity_contrast}")


@dataclass(frozen=True)
class ChessboardDetection:
    """The chessboard found (or not) in one image, with its evidence.

    Falsy when no board was found; ``reason`` then says why.

    Attributes
    ----------
    name : str
        Image path or label.
    image_size : (int, int)
        ``(width, height)``, px.
    pattern : (int, int)
        Inner corners ``(cols, rows)``.
    corners : (M, 2) float, pixels
        ``(u, v)`` of the inner corners in canonical order (``M = cols * rows``); ``(0, 2)``
        when not found. Pixel (0, 0) is the centre of the top-left pixel.
    point_index : (M,) int
        Index of each corner into the target's ``corner_xyz`` (``arange(M)`` when found).
    method : str
        ``"sb"`` or ``"classic"``; ``""`` when not found.
    reason : str
        Why nothing was found ("" when found).
    reversed : bool
        The order was reversed relative to what OpenCV returned (canonical ordering).
    order_ambiguous : bool
        The 180-degree (or 90-degree for square boards) order cannot be decided from the image.
    parity_contrast : float, grey levels
        Mean brightness of interior squares expected white minus those expected black, after
        canonical ordering (positive when decided; NaN when not found).
    spacing_px : float, pixels
        Smallest distance between neighbouring corners.
    subpix_window : int, pixels
        Half-size of the ``cornerSubPix`` window used (0 for SB, which refines itself).
    sharpness_px : float, pixels
        ``cv2.estimateChessboardSharpness``: mean edge width (10 %-90 % rise) over the board;
        about 1-3 px for a focused image, larger when blurred. NaN when not measured.
    """

    name: str
    image_size: tuple[int, int]
    pattern: tuple[int, int]
    corners: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    point_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    method: str = ""
    reason: str = ""
    reversed: bool = False
    order_ambiguous: bool = False
    parity_contrast: float = float("nan")
    spacing_px: float = float("nan")
    subpix_window: int = 0
    sharpness_px: float = float("nan")

    def __post_init__(self) -> None:
        object.__setattr__(self, "corners", np.asarray(self.corners, float).reshape(-1, 2))
        object.__setattr__(self, "point_index", np.asarray(self.point_index, int).reshape(-1))
        if len(self.corners) != len(self.point_index):
            raise ValueError(f"{len(self.corners)} corners but {len(self.point_index)} point indices")

    def __bool__(self) -> bool:
        return len(self.corners) > 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (lists for arrays)."""
        return {"name": self.name, "size": list(self.image_size), "pattern": list(self.pattern),
                "found": bool(self), "method": self.method, "reason": self.reason,
                "reversed": self.reversed, "order_ambiguous": self.order_ambiguous,
                "parity_contrast": self.parity_contrast, "spacing_px": self.spacing_px,
                "subpix_window": self.subpix_window, "sharpness_px": self.sharpness_px,
                "point_index": self.point_index.tolist(), "corners": self.corners.tolist()}


# ------------------------------------------------------------------------------------------
# Argument parsing helpers (shared by the commands)
# ------------------------------------------------------------------------------------------

def parse_board(board: Any) -> tuple[int, int]:
    """Inner corners ``(cols, rows)`` from ``"9x6"`` or a pair.

    Raises
    ------
    ValueError
        If it is not two integers >= 2.
    """
    if isinstance(board, str):
        m = re.fullmatch(r"\s*(\d+)\s*[xX*]\s*(\d+)\s*", board)
        if not m:
            raise ValueError(f"board must be COLSxROWS inner corners (e.g. 9x6), got {board!r}")
        c, r = int(m.group(1)), int(m.group(2))
    else:
        try:
            c, r = (int(v) for v in board)
        except (TypeError, ValueError):
            raise ValueError(f"board must be COLSxROWS inner corners (e.g. 9x6), got {board!r}") from None
    if c < 2 or r < 2:
        raise ValueError(f"a chessboard needs at least 2x2 inner corners, got {c}x{r}")
    return c, r


def parse_square(square: Any) -> tuple[float, str]:
    """Square size from ``"25mm"``, ``"2.5cm"``, ``"1in"``, ``"25"`` (mm) or None.

    Returns
    -------
    size : float
        In millimetres, or 1.0 when ``square`` is None.
    unit : str
        ``"mm"``, or ``"square"`` when the size is unknown (None): every length (pose
        translations, stereo baseline) is then in units of one square.

    Raises
    ------
    ValueError
        If it cannot be parsed or is not positive.
    """
    if square is None:
        return 1.0, "square"
    if isinstance(square, (int, float, np.integer, np.floating)):
        val, unit = float(square), "mm"
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?\d+)?)\s*([a-zA-Z]*)\s*", str(square))
        if not m or m.group(2).lower() not in _UNITS_MM:
            raise ValueError(f"square must be a length such as 25mm, 2.5cm or 1in, got {square!r}")
        val, unit = float(m.group(1)) * _UNITS_MM[m.group(2).lower()], "mm"
    if not (np.isfinite(val) and val > 0):
        raise ValueError(f"square must be positive, got {square!r}")
    return val, unit


def board_target(board: Any, square: Any = None):
    """The :class:`~runecal.targets.model.Target` of a ``--board`` / ``--square`` pair.

    The board frame's origin is the outer corner of the top-left (black) square and the
    "sheet" is the squares' area, ``((cols + 1) s, (rows + 1) s)``: the geometry is the same
    shape whatever the unit, so that a calibration without ``--square`` is the one with it,
    its lengths divided by the square size (a frame whose origin lay far outside the board
    would change pose initialisation and the sheet-deformation basis with the unit).

    Parameters
    ----------
    board : str or (int, int)
        Inner corners, ``"9x6"``.
    square : str, float or None
        As for :func:`parse_square`; None -> 1.0 (unit "square", recorded in ``meta``).

    Returns
    -------
    Target
        Corner ``(i, j)`` (index ``j * cols + i``) at ``((i + 1) s, (j + 1) s, 0)``;
        ``meta["square_unit"]`` is ``"mm"`` or ``"square"``.
    """
    from ..targets.layout import chessboard
    from ..targets.model import Target

    cols, rows = parse_board(board)
    size, unit = parse_square(square)
    t = chessboard(inner=(cols, rows), square=size)
    origin = t.corner_xyz[0, :2] - size  # outer corner of the top-left square
    meta = dict(t.meta)
    meta["square_unit"] = unit
    meta["frame"] = "origin at the outer corner of the top-left (black) square; sheet = the squares' area"
    return Target(name=t.name if unit == "mm" else f"chessboard_{cols}x{rows}_1square", kind=t.kind,
                  sheet_size=((cols + 1) * size, (rows + 1) * size),
                  corner_xyz=t.corner_xyz - np.r_[origin, 0.0], corners_shape=t.corners_shape,
                  square=t.square, squares=np.asarray(t.squares) - origin, meta=meta)


# ------------------------------------------------------------------------------------------
# Detection
# ------------------------------------------------------------------------------------------

def read_gray(path: str | Path) -> np.ndarray:
    """Read an image file as 8-bit grey, (H, W) uint8.

    Raises
    ------
    InputFileError
        If the file is missing or is not an image OpenCV can decode.
    """
    from ..imageio import read_image

    p = Path(path)
    if not p.is_file():
        raise InputFileError(f"image not found: {path}")
    return read_image(p, flags="gray")  # header size checked before decoding


def _to_gray8(image: np.ndarray) -> np.ndarray:
    import cv2

    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3|4), got shape {np.asarray(image).shape}")
    if img.dtype != np.uint8:
        if img.dtype == np.uint16:
            img = (img / 257.0).round().astype(np.uint8)
        elif np.issubdtype(img.dtype, np.floating):
            hi = 1.0 if float(np.nanmax(img, initial=0.0)) <= 1.0 else 255.0
            img = np.clip(np.nan_to_num(img) * (255.0 / hi), 0, 255).round().astype(np.uint8)
        else:
            img = np.clip(img, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def _spacing(corners: np.ndarray, pattern: tuple[int, int]) -> float:
    cols, rows = pattern
    g = corners.reshape(rows, cols, 2)
    d = np.concatenate([np.linalg.norm(np.diff(g, axis=1), axis=-1).ravel(),
                        np.linalg.norm(np.diff(g, axis=0), axis=-1).ravel()])
    return float(d.min())


def _parity_contrast(gray: np.ndarray, corners: np.ndarray, pattern: tuple[int, int]) -> float:
    """Brightness of interior squares with odd ``i + j`` minus even, grey levels.

    Interior square ``(i + 1, j + 1)`` (counting squares from the corner square next to corner
    0) has corners ``(i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)``; its centre is their mean
    and is sampled bilinearly. Positive means corner 0's corner square is black.
    """
    import cv2

    cols, rows = pattern
    g = corners.reshape(rows, cols, 2)
    cen = (g[:-1, :-1] + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:]) / 4.0  # (rows-1, cols-1, 2)
    blur = cv2.GaussianBlur(gray, (3, 3), 0).astype(np.float32)
    vals = cv2.remap(blur, np.ascontiguousarray(cen[..., 0], np.float32),
                     np.ascontiguousarray(cen[..., 1], np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    jj, ii = np.mgrid[0:rows - 1, 0:cols - 1]
    even = (ii + jj) % 2 == 0
    return float(vals[~even].mean() - vals[even].mean())


def detect_chessboard(image: np.ndarray, pattern: Any, params: ChessboardParams = ChessboardParams(),
                      name: str = "") -> ChessboardDetection:
    """Find the inner corners of a chessboard in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array
        Grey or BGR image, indexed ``[row, col]``; uint8 (uint16 and float in [0, 1] are
        converted).
    pattern : (int, int) or str
        Inner corners ``(cols, rows)`` or ``"9x6"``.
    params : ChessboardParams
    name : str
        Label recorded in the result.

    Returns
    -------
    ChessboardDetection
        Falsy, with a reason, when the whole board is not found (partial boards are not
        reported: OpenCV's detectors return all corners or none).

    Raises
    ------
    ValueError
        If ``image`` or ``pattern`` is malformed.
    """
    import cv2

    pattern = parse_board(pattern)
    if not isinstance(params, ChessboardParams):
        raise TypeError(f"params must be ChessboardParams, got {type(params).__name__}")
    gray = _to_gray8(image)
    h, w = gray.shape
    size = (int(w), int(h))
    cols, rows = pattern
    M = cols * rows
    tried = []

    # 1. classic detector + cornerSubPix (window from the corner spacing)
    corners = None
    method = ""
    window = 0
    if params.method in ("auto", "classic"):
        ok, c = cv2.findChessboardCorners(gray, pattern, flags=int(params.classic_flags))
        if ok and c is not None and len(c) == M:
            spacing = _spacing(c.reshape(-1, 2).astype(float), pattern)
            window = int(min(params.subpix_half_window, max(2, np.floor(0.45 * spacing))))
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, int(params.subpix_max_iter),
                    float(params.subpix_eps))
            c = cv2.cornerSubPix(gray, np.ascontiguousarray(c, np.float32), (window, window), (-1, -1), crit)
            corners, method = c.reshape(-1, 2).astype(float), "classic"
        else:
            tried.append("findChessboardCorners")

    # 2. SB detector (sub-pixel by itself), where the classic one found nothing
    if corners is None and params.method in ("auto", "sb"):
        flags = ((cv2.CALIB_CB_ACCURACY if params.sb_accuracy else 0)
                 | (cv2.CALIB_CB_NORMALIZE_IMAGE if params.sb_normalize else 0)
                 | (cv2.CALIB_CB_EXHAUSTIVE if params.sb_exhaustive else 0))
        ok, c = cv2.findChessboardCornersSB(gray, pattern, flags=flags)
        if ok and c is not None and len(c) == M:
            corners, method = c.reshape(-1, 2).astype(float), "sb"
        else:
            tried.append("findChessboardCornersSB")

    if corners is None:
        return ChessboardDetection(name=name, image_size=size, pattern=pattern,
                                   reason=f"no {cols}x{rows} chessboard found by {' or '.join(tried)}")

    # 3. canonical order and evidence
    contrast = _parity_contrast(gray, corners, pattern)
    symmetric = (cols + rows) % 2 == 0
    ambiguous = symmetric or cols == rows
    rev = False
    if params.canonical_order and not symmetric:
        if abs(contrast) < params.min_parity_contrast:
            ambiguous = True
        elif contrast < 0:
            corners, rev, contrast = corners[::-1].copy(), True, -contrast
    sharp = float("nan")
    try:
        res = cv2.estimateChessboardSharpness(gray, pattern, np.ascontiguousarray(corners, np.float32))
        sharp = float(res[0][0])
    except cv2.error:  # pragma: no cover - depends on OpenCV's internal checks
        pass
    return ChessboardDetection(name=name, image_size=size, pattern=pattern, corners=corners,
                               point_index=np.arange(M), method=method, reversed=rev,
                               order_ambiguous=bool(ambiguous), parity_contrast=contrast,
                               spacing_px=_spacing(corners, pattern), subpix_window=window,
                               sharpness_px=sharp)


def _detect_file(args) -> ChessboardDetection:
    path, pattern, params = args
    return detect_chessboard(read_gray(path), pattern, params, name=str(path))


def detect_chessboard_files(paths: Sequence[str | Path], pattern: Any,
                            params: ChessboardParams = ChessboardParams(), jobs: int = 1,
                            progress: bool = False) -> list[ChessboardDetection]:
    """:func:`detect_chessboard` on each image file (named by its path as given), in order.

    Parameters
    ----------
    paths : sequence of str or Path
    pattern : (int, int) or str
    params : ChessboardParams
    jobs : int
        Worker processes (1: in this process). Each image is detected alone, so the result
        does not depend on it.
    progress : bool
        A progress bar on stderr when it is a terminal (never in logs or pipes).

    Raises
    ------
    InputFileError
        If a file is missing or not an image.
    ValueError
        ``jobs`` < 1.
    """
    from ..detect.pipeline import progress_bar

    if int(jobs) < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    tasks = [(p, pattern, params) for p in paths]
    bar = progress_bar(len(tasks), "chessboard corners", enabled=progress)
    out: list[ChessboardDetection] = []
    try:
        if int(jobs) == 1 or len(tasks) < 2:
            for t in tasks:
                out.append(_detect_file(t))
                if bar is not None:
                    bar.update(1)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
            with ProcessPoolExecutor(max_workers=min(int(jobs), len(tasks)), mp_context=ctx) as ex:
                for d in ex.map(_detect_file, tasks):
                    out.append(d)
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


def chessboard_observations(detections: Sequence[ChessboardDetection]):
    """Observations (``runecal.calibrate``) from chessboard detections.

    Parameters
    ----------
    detections : sequence of V ChessboardDetection
        One per image, found or not.

    Returns
    -------
    runecal.observations.Observations
        One view per detection (empty views for images without a board, so view indices match
        images; the calibration's robust stage drops them with a reason); ``point_index`` into
        the target's ``corner_xyz``.

    Raises
    ------
    ValueError
        If there are no detections, or images differ in size or pattern.
    """
    from ..observations import Observations

    dets = list(detections)
    if not dets:
        raise ValueError("no detections given")
    sizes = {d.image_size for d in dets}
    if len(sizes) > 1:
        raise ValueError(f"all images of a calibration must have one size, got {sorted(sizes)}")
    pats = {d.pattern for d in dets}
    if len(pats) > 1:
        raise ValueError(f"detections use different board patterns: {sorted(pats)}")
    return Observations(point_index=tuple(d.point_index for d in dets), q=tuple(d.corners for d in dets),
                        image_size=sizes.pop(), names=tuple(d.name for d in dets))


def draw_detection(image: np.ndarray, det: ChessboardDetection) -> np.ndarray:
    """BGR picture of a detection: OpenCV's corner drawing plus a ring on corner 0.

    Returns
    -------
    (H, W, 3) uint8
    """
    import cv2

    img = _to_gray8(image)
    out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if det:
        cv2.drawChessboardCorners(out, det.pattern, np.ascontiguousarray(det.corners, np.float32).reshape(-1, 1, 2),
                                  True)
        u, v = det.corners[0]
        cv2.circle(out, (int(round(u)), int(round(v))), max(6, int(det.spacing_px / 3)), (0, 0, 255), 2)
    return out
