"""Target geometry: RUNE tag dots, single-tag sheets, multi-tag boards and chessboards.

Every length is in millimetres in the board frame (origin at the sheet's top-left corner, ``x``
right, ``y`` down the sheet, ``z`` into it; see ``docs/conventions.md``).

RUNE geometry (identical to the original generator, ``RUNETagGenerator/runetaggenerator.cpp``
of the reference implementation, and to Sec. 3 of [1]):

* ``R`` is the radius of the outer ring of dot centres. The 43 sectors sit at
  ``theta_s = 2 pi s / 43``, counter-clockwise from ``+x`` as seen on the print, so the dot of
  sector ``s`` on a ring of radius ``r`` is at ``(cx + r cos theta_s, cy - r sin theta_s)``.
* RUNE-129: layer ``l = 0, 1, 2`` (0 innermost) has ring radius ``R (4 + l) / 6`` and dot radius
  ``(ring radius) / 17.8`` (the paper's ``1 / kappa``). Slot ``3 s + l``. Symbol ``x`` in Z_7 of
  sector ``s`` is drawn as ``c = x + 1`` (1..7): inner dot iff bit 4 of ``c``, middle iff bit 2,
  outer iff bit 1; an empty sector (no dot) is read as an erasure (``c = 0``).
* RUNE-43: one ring at ``R``, dot radius ``R / 17.8``; a dot is the binary symbol 1.

The original generator defines ``M_PI`` as 3.141592; with the exact pi used here its dots differ
from ours by at most ``R * 42 * 2 * 6.5e-7 / 43`` (64 nm at ``R = 50`` mm), below print resolution.

References
----------
.. [1] F. Bergamasco, A. Albarelli, L. Cosmo, E. Rodola, A. Torsello, "An Accurate and Robust
   Artificial Marker based on Cyclic Codes", IEEE TPAMI 38(12), 2016.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from .model import FAMILIES, RING_TO_DOT, TagPlacement, Target

__all__ = [
    "SHEETS", "N_SECTORS", "SheetStyle", "SheetAnnotations",
    "family_name", "ring_radius", "dot_radius_of", "sector_angles", "outer_dot_spacing",
    "layers_of_symbol", "symbol_of_layers", "tag_dots", "n_layers",
    "rune_tag", "rune_board", "chessboard", "parse_sheet", "sheet_annotations", "default_tag_id",
]

#: Number of sectors of every RUNE family (the code length n of [1]).
N_SECTORS = 43

#: Paper sizes, mm, landscape ``(width, height)`` (ISO 216 and US Letter/Legal/Tabloid).
SHEETS: dict[str, tuple[float, float]] = {
    "A5": (210.0, 148.0),
    "A4": (297.0, 210.0),
    "A3": (420.0, 297.0),
    "A2": (594.0, 420.0),
    "Letter": (279.4, 215.9),
    "Legal": (355.6, 215.9),
    "Tabloid": (431.8, 279.4),
}


@dataclass(frozen=True)
class SheetStyle:
    """How the annotation strip (scale bar and "print at 100%" text) is laid out.

    Attributes
    ----------
    footer : float, mm, default 14.0
        Height of the strip reserved at the bottom of every sheet. Increase it for a larger
        ``font_size``; the pattern is kept at least one margin above it.
    bottom_pad : float, mm, default 3.5
        White kept below the strip's last text baseline (printers cannot print at the edge).
    font_size : float, mm, default 2.5
        Text height (Helvetica). Larger for posters read from afar.
    scale_bar : float, mm, default 100.0
        Length of the scale bar; halved until it fits inside the sheet's margins.
    bar_thickness : float, mm, default 1.0
        Height of the black bar.
    tick_length : float, mm, default 1.5
        Length of the ticks drawn above the bar every tenth of its length (1.5 x at 0, 1/2, 1).
    tick_width : float, mm, default 0.25
        Width of a tick.
    """

    footer: float = 14.0
    bottom_pad: float = 3.5
    font_size: float = 2.5
    scale_bar: float = 100.0
    bar_thickness: float = 1.0
    tick_length: float = 1.5
    tick_width: float = 0.25


@dataclass(frozen=True)
class SheetAnnotations:
    """Scale bar and text to print on a sheet (shared by the SVG and PDF writers).

    Attributes
    ----------
    rects : (N, 4) float, mm, board frame
        Filled black rectangles ``(x, y, width, height)``, ``(x, y)`` their top-left corner:
        the bar first, then its ticks.
    bar_length : float, mm
        Length of the scale bar (``rects[0, 2]``).
    texts : tuple of (float, float, float, str)
        ``(x, y_baseline, font_size, text)`` in mm, left-aligned.
    """

    rects: np.ndarray
    bar_length: float
    texts: tuple[tuple[float, float, float, str], ...]


# ---------------------------------------------------------------------------------------------
# Geometry of one tag
# ---------------------------------------------------------------------------------------------

def family_name(family: Any) -> str:
    """Name (``"rune43"`` or ``"rune129"``) of a family given by name or as a coding family object."""
    name = family if isinstance(family, str) else getattr(family, "name", None)
    if not isinstance(name, str):
        raise TypeError(f"family must be a name or a runecal.coding family, got {type(family).__name__}")
    key = name.lower().replace("-", "").replace("_", "")
    if key not in FAMILIES:
        raise ValueError(f"unknown RUNE family {name!r}; expected one of {sorted(FAMILIES)}")
    return key


def _coding_family(family: Any):
    """The runecal.coding family object (imported lazily: geometry alone does not need it)."""
    if not isinstance(family, str) and hasattr(family, "codeword"):
        return family
    from ..coding import get_family

    return get_family(family_name(family))


def n_layers(family: Any) -> int:
    """Number of concentric rings of ``family`` (1 for RUNE-43, 3 for RUNE-129)."""
    return FAMILIES[family_name(family)][0]


def ring_radius(family: Any, layer: int | np.ndarray, radius: float) -> np.ndarray | float:
    """Radius of the ring of dot centres of ``layer``.

    Parameters
    ----------
    family : str or family
    layer : int or (K,) int
        0 (innermost) .. layers - 1.
    radius : float, mm
        Outer ring radius ``R``.

    Returns
    -------
    float or (K,) float, mm
        ``R (4 + l) / 6`` for RUNE-129 (the generator's ``(L + l + 1) / (2 L)`` with L = 3),
        ``R`` for RUNE-43.
    """
    L = n_layers(family)
    layer = np.asarray(layer)
    if np.any((layer < 0) | (layer >= L)):
        raise ValueError(f"layer must be in 0..{L - 1} for {family_name(family)}, got {layer}")
    out = radius * (L + layer + 1) / (2.0 * L) if L > 1 else radius * np.ones(layer.shape)
    return float(out) if out.ndim == 0 else out


def dot_radius_of(family: Any, layer: int | np.ndarray, radius: float) -> np.ndarray | float:
    """Dot radius on ``layer``, mm: ring radius / 17.8 (``RING_TO_DOT``, the paper's 1/kappa)."""
    return ring_radius(family, layer, radius) / RING_TO_DOT


def sector_angles() -> np.ndarray:
    """(43,) float, rad: ``theta_s = 2 pi s / 43``, counter-clockwise from +x on the print."""
    return 2.0 * np.pi * np.arange(N_SECTORS) / N_SECTORS


def outer_dot_spacing(radius: float) -> float:
    """Centre-to-centre distance of adjacent dots on the outer ring, mm: ``2 R sin(pi / 43)``."""
    return 2.0 * radius * np.sin(np.pi / N_SECTORS)


def layers_of_symbol(family: Any, symbol: int) -> tuple[bool, ...]:
    """Which layers carry a dot for ``symbol`` (innermost first).

    RUNE-129: ``c = symbol + 1``; inner iff bit 4, middle iff bit 2, outer iff bit 1
    (the original ``Coding::unpack``). RUNE-43: one layer, a dot iff the symbol is 1.
    ``symbol = -1`` is an empty sector (no dot; read back as an erasure).
    """
    fam = family_name(family)
    s = int(symbol)
    if fam == "rune43":
        if s not in (-1, 0, 1):
            raise ValueError(f"rune43 symbols are 0 or 1 (-1 = empty), got {symbol}")
        return (s == 1,)
    if not -1 <= s <= 6:
        raise ValueError(f"rune129 symbols are 0..6 (-1 = empty), got {symbol}")
    c = s + 1
    return (bool(c & 4), bool(c & 2), bool(c & 1))


def symbol_of_layers(family: Any, present: Sequence[bool]) -> int:
    """Inverse of :func:`layers_of_symbol`: the symbol read from per-layer dots (-1 = erasure)."""
    fam = family_name(family)
    present = [bool(p) for p in present]
    if len(present) != n_layers(fam):
        raise ValueError(f"{fam} has {n_layers(fam)} layers, got {len(present)} flags")
    if fam == "rune43":
        return 1 if present[0] else 0
    c = 4 * present[0] + 2 * present[1] + present[2]
    return c - 1


def tag_dots(family: Any, codeword: Sequence[int], center: Sequence[float] = (0.0, 0.0),
             radius: float = 50.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The printed dots of one tag.

    Parameters
    ----------
    family : str or family
        ``"rune43"`` or ``"rune129"``.
    codeword : (43,) int
        Symbols as printed, sector 0 first (RUNE-43: 0/1; RUNE-129: 0..6; -1 = leave the
        sector empty, which a reader sees as an erasure).
    center : (2,) float, mm, board frame
        Tag centre ``(cx, cy)``.
    radius : float, mm
        Outer ring radius ``R``.

    Returns
    -------
    layer : (K,) int
        0 innermost.
    sector : (K,) int
        0..42.
    xyz : (K, 3) float, mm, board frame
        ``(cx + r cos theta_s, cy - r sin theta_s, 0)`` with ``r`` the layer's ring radius.
    dot_radius : (K,) float, mm
        Ring radius / 17.8.

    Dots come in slot order (``slot = layers * sector + layer``), as in ``RUNE_direct`` files.
    """
    fam = family_name(family)
    cw = np.asarray(codeword).reshape(-1)
    if cw.shape != (N_SECTORS,):
        raise ValueError(f"codeword must have {N_SECTORS} symbols, got shape {np.shape(codeword)}")
    if not np.all(np.equal(np.mod(cw, 1), 0)):
        raise ValueError("codeword symbols must be integers")
    radius = float(radius)
    if not np.isfinite(radius) or radius <= 0:
        raise ValueError(f"radius must be a positive length in mm, got {radius}")
    cx, cy = (float(v) for v in np.asarray(center, float).reshape(2))
    present = np.array([layers_of_symbol(fam, s) for s in cw.astype(int)], bool)  # (43, L)
    sector, layer = np.nonzero(present)  # row-major: sector-major, layer within: slot order
    theta = sector_angles()[sector]
    r = ring_radius(fam, layer, radius) if len(layer) else np.zeros(0)
    xyz = np.column_stack([cx + r * np.cos(theta), cy - r * np.sin(theta), np.zeros(len(r))])
    return layer.astype(int), sector.astype(int), xyz.reshape(-1, 3), np.asarray(r, float) / RING_TO_DOT


# ---------------------------------------------------------------------------------------------
# Sheets
# ---------------------------------------------------------------------------------------------

def parse_sheet(sheet: Any, landscape: bool = True) -> tuple[float, float]:
    """A sheet size ``(width, height)`` in mm from a name (``"A4"``), ``"WxH"`` or a pair.

    Named sizes are landscape unless ``landscape`` is False; explicit sizes are used as given.
    """
    if isinstance(sheet, str):
        for k, v in SHEETS.items():
            if k.lower() == sheet.strip().lower():
                return v if landscape else (v[1], v[0])
        parts = sheet.lower().replace("mm", "").split("x")
        try:
            w, h = (float(p) for p in parts)
        except ValueError:
            raise ValueError(f"sheet must be one of {sorted(SHEETS)} or WIDTHxHEIGHT in mm, got {sheet!r}") from None
    else:
        try:
            w, h = (float(v) for v in sheet)
        except (TypeError, ValueError):
            raise ValueError(f"sheet must be a name or (width, height) in mm, got {sheet!r}") from None
    if not (np.isfinite(w) and np.isfinite(h) and w > 0 and h > 0):
        raise ValueError(f"sheet size must be positive, got {w} x {h} mm")
    return (w, h)


def default_tag_id(family: Any) -> int:
    """The id used when none is given: the smallest valid id of the family."""
    return int(_coding_family(family).ids[0])


def _check_id(fam_obj: Any, fam: str, tag_id: Any) -> int:
    try:
        i = int(tag_id)
    except (TypeError, ValueError):
        raise ValueError(f"tag id must be an integer, got {tag_id!r}") from None
    if i != tag_id and not (isinstance(tag_id, str) and str(i) == tag_id.strip()):
        raise ValueError(f"tag id must be an integer, got {tag_id!r}")
    ids = np.asarray(fam_obj.ids)
    k = np.searchsorted(ids, i)
    if k >= len(ids) or ids[k] != i:
        raise ValueError(f"{i} is not a valid {fam} id (valid ids: {len(ids)} values from {ids[0]} to {ids[-1]})")
    return i


def _meta(params: dict[str, Any]) -> dict[str, Any]:
    from .. import __version__

    return {"runecal": __version__, "generator": "runecal target", "params": params}


def _assemble(name: str, sheet: tuple[float, float], fam: str, fam_obj: Any, ids: Sequence[int],
              centers: np.ndarray, radius: float, meta: dict[str, Any]) -> Target:
    tags, dt, dl, ds, dx, dr = [], [], [], [], [], []
    for k, (tid, c) in enumerate(zip(ids, centers)):
        cw = np.asarray(fam_obj.codeword(int(tid)), int)
        tags.append(TagPlacement(family=fam, id=int(tid), center=c, radius=radius, codeword=cw))
        layer, sector, xyz, rho = tag_dots(fam, cw, c, radius)
        dt.append(np.full(len(layer), k)); dl.append(layer); ds.append(sector); dx.append(xyz); dr.append(rho)
    return Target(name=name, kind="rune", sheet_size=sheet, tags=tuple(tags), dot_tag=np.concatenate(dt),
                  dot_layer=np.concatenate(dl), dot_sector=np.concatenate(ds), dot_xyz=np.concatenate(dx),
                  dot_radius=np.concatenate(dr), meta=meta)


def _positive(value: Any, what: str, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number in mm, got {value!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{what} must be {'non-negative' if allow_zero else 'positive'} (mm), got {value!r}")
    return v


def rune_tag(family: Any = "rune129", tag_id: int | None = None, radius: float = 50.0,
             margin: float | None = None, name: str | None = None,
             style: SheetStyle = SheetStyle()) -> Target:
    """One RUNE tag on a sheet just large enough for it, its quiet zone and the annotations.

    Parameters
    ----------
    family : str, default ``"rune129"``
    tag_id : int, optional
        A valid runecal id of ``family`` (default: :func:`default_tag_id`).
    radius : float, mm, default 50
        Outer ring radius ``R``.
    margin : float, mm, optional
        White between the outer dots' edge and the sheet edge. Default ``max(10, 4 R sin(pi/43))``
        (at least two outer-ring dot spacings, enough for detection).
    name : str, optional
        Default ``"{family}_{id}"``.
    style : SheetStyle
        Annotation strip layout; the sheet is at least wide enough for the scale bar.

    Returns
    -------
    Target
        Sheet ``(w, h)``: ``w = ceil(max(2 (R + R/17.8 + margin), style.scale_bar + 2 margin))``,
        ``h = ceil(2 (R + R/17.8 + margin)) + style.footer`` (whole mm); the tag centred in the
        area above the annotation strip.
    """
    fam = family_name(family)
    fam_obj = _coding_family(fam)
    tid = default_tag_id(fam) if tag_id is None else _check_id(fam_obj, fam, tag_id)
    radius = _positive(radius, "radius")
    margin = max(10.0, 2.0 * outer_dot_spacing(radius)) if margin is None else _positive(margin, "margin", True)
    outer = radius * (1.0 + 1.0 / RING_TO_DOT)
    # whole millimetres (at least ``margin`` of white on every side), tag centred above the strip
    w = float(np.ceil(max(2.0 * (outer + margin), style.scale_bar + 2.0 * margin) - 1e-9))
    h = float(np.ceil(2.0 * (outer + margin) - 1e-9)) + style.footer
    center = np.array([[w / 2.0, (h - style.footer) / 2.0]])
    params = {"kind": "tag", "family": fam, "id": tid, "radius": radius, "margin": margin, "style": asdict(style)}
    return _assemble(name or f"{fam}_{tid}", (w, h), fam, fam_obj, [tid], center, radius, _meta(params))


def _board_radius(cell: float, gap: float | None) -> float:
    """Largest R with ``2 R (1 + 1/17.8) + gap <= cell`` (gap None: two dot spacings)."""
    k = 2.0 * (1.0 + 1.0 / RING_TO_DOT)
    if gap is None:
        return cell / (k + 4.0 * np.sin(np.pi / N_SECTORS))
    return (cell - gap) / k


def _parse_grid(grid: Any) -> tuple[int, int]:
    if isinstance(grid, str):
        parts = grid.lower().split("x")
    else:
        parts = list(grid)
    try:
        c, r = (int(p) for p in parts)
        if str(c) != str(parts[0]).strip() or str(r) != str(parts[1]).strip():
            raise ValueError
    except (TypeError, ValueError):
        raise ValueError(f"grid must be COLSxROWS (e.g. 3x2), got {grid!r}") from None
    if c < 1 or r < 1:
        raise ValueError(f"grid must have at least one column and one row, got {grid!r}")
    return c, r


def rune_board(family: Any = "rune129", sheet: Any = "A4", ids: Sequence[int] | None = None,
               grid: Any = None, radius: float | None = None, margin: float = 10.0,
               gap: float | None = None, landscape: bool = True, name: str | None = None,
               style: SheetStyle = SheetStyle(), min_radius: float = 5.0) -> Target:
    """Several distinct RUNE tags laid out in a grid filling a sheet.

    Tags sit at the centres of equal cells tiling the sheet inside ``margin`` and above the
    annotation strip, row-major from the top-left (x first), so a calibration sees dots out
    to the sheet's corners.

    Parameters
    ----------
    family : str, default ``"rune129"``
    sheet : str or (float, float), default ``"A4"``
        A name in :data:`SHEETS`, ``"WxH"`` or ``(width, height)`` in mm.
    ids : sequence of int, optional
        Distinct valid ids, one per cell, row-major. Default: the smallest ids of the family.
    grid : (int, int) or ``"CxR"``, optional
        Columns, rows. Default: with ``ids``, the factorisation of ``len(ids)`` giving the
        largest radius; without, the grid of at least 6 tags giving the largest radius.
    radius : float, mm, optional
        Outer ring radius; default the largest that fits the cells, rounded down to 0.1 mm.
    margin : float, mm, default 10
        White border at the sheet edges (printers cannot print there).
    gap : float, mm, optional
        Minimum white between the outer dots of neighbouring tags; default two outer-ring dot
        spacings (``4 R sin(pi / 43)``).
    landscape : bool, default True
        Orientation for a named sheet (ignored for an explicit size).
    name : str, optional
    style : SheetStyle
    min_radius : float, mm, default 5
        Smallest radius accepted (below it the sheet is too small for the grid).

    Raises
    ------
    ValueError
        Unknown family or sheet, invalid or repeated ids, a grid/ids mismatch, or a sheet too
        small for the grid or the requested radius.
    """
    fam = family_name(family)
    fam_obj = _coding_family(fam)
    w, h = parse_sheet(sheet, landscape)
    margin = _positive(margin, "margin", True)
    gap = None if gap is None else _positive(gap, "gap", True)
    aw, ah = w - 2.0 * margin, h - 2.0 * margin - style.footer
    if aw <= 0 or ah <= 0:
        raise ValueError(f"sheet {w:g} x {h:g} mm is too small for margin {margin:g} mm and the annotation strip")
    if ids is not None:
        ids = [_check_id(fam_obj, fam, i) for i in ids]
        if len(ids) == 0:
            raise ValueError("ids must not be empty")
        if len(set(ids)) != len(ids):
            raise ValueError(f"ids must be distinct, got {ids}")
    if grid is not None:
        cols, rows = _parse_grid(grid)
        if ids is not None and len(ids) != cols * rows:
            raise ValueError(f"grid {cols}x{rows} has {cols * rows} cells but {len(ids)} ids were given")
    else:
        n = len(ids) if ids is not None else None
        cands = [(c, r) for c in range(1, 13) for r in range(1, 13)
                 if (c * r == n if n is not None else c * r >= 6)]
        if not cands:
            raise ValueError(f"cannot lay out {n} tags in a grid of at most 12 x 12")
        # largest radius; among equal radii the fewest cells, then more columns
        cols, rows = max(cands, key=lambda g: (round(_board_radius(min(aw / g[0], ah / g[1]), gap), 9),
                                               -g[0] * g[1], g[0]))
    cw, ch = aw / cols, ah / rows
    r_max = _board_radius(min(cw, ch), gap)
    if radius is None:
        radius = np.floor(r_max * 10.0 + 1e-9) / 10.0
        if radius < min_radius:
            raise ValueError(f"sheet {w:g} x {h:g} mm is too small for a {cols}x{rows} grid: "
                             f"the radius would be {r_max:.2f} mm < {min_radius:g} mm")
    else:
        radius = _positive(radius, "radius")
        if radius > r_max + 1e-9:
            raise ValueError(f"radius {radius:g} mm does not fit a {cols}x{rows} grid on a {w:g} x {h:g} mm sheet "
                             f"(largest: {r_max:.2f} mm)")
    n_cells = cols * rows
    if ids is None:
        all_ids = np.asarray(fam_obj.ids)
        if len(all_ids) < n_cells:
            raise ValueError(f"{fam} has only {len(all_ids)} ids, the grid needs {n_cells}")
        ids = [int(i) for i in all_ids[:n_cells]]
    jj, ii = np.divmod(np.arange(n_cells), cols)
    centers = np.column_stack([margin + (ii + 0.5) * cw, margin + (jj + 0.5) * ch])
    params = {"kind": "board", "family": fam, "sheet": sheet if isinstance(sheet, str) else [w, h],
              "sheet_size": [w, h], "landscape": bool(landscape), "grid": [cols, rows], "ids": list(ids),
              "radius": float(radius), "margin": margin, "gap": gap, "style": asdict(style)}
    name = name or f"{fam}_{cols}x{rows}_{sheet if isinstance(sheet, str) else f'{w:g}x{h:g}'}"
    return _assemble(name, (w, h), fam, fam_obj, ids, centers, float(radius), _meta(params))


def chessboard(inner: Any = (9, 6), square: float = 25.0, margin: float | None = None,
               name: str | None = None, sheet: Any = None, landscape: bool = True,
               style: SheetStyle = SheetStyle()) -> Target:
    """A plain chessboard for the comparison experiments.

    Parameters
    ----------
    inner : (int, int) or ``"CxR"``, default (9, 6)
        Inner corners ``(columns, rows)`` (OpenCV ``patternSize``); ``columns + 1`` by
        ``rows + 1`` squares. Both at least 2.
    square : float, mm, default 25
    margin : float, mm, optional
        White around the squares (the quiet zone the corner finder needs). Default
        ``max(10, square / 2)``, or 10 with ``sheet`` (then a minimum: the board is centred).
    name : str, optional
    sheet : str or (float, float), optional
        Put the board on this sheet (centred in the area above the annotation strip) instead
        of a sheet just large enough; the default margin is then 10 mm.
    landscape : bool, default True
        Orientation of a named ``sheet``.
    style : SheetStyle

    Returns
    -------
    Target
        ``corner_xyz`` row-major along x first (corner ``(i, j)`` at index ``j * columns + i``,
        at ``origin + ((i + 1) square, (j + 1) square)``), the order
        ``cv2.findChessboardCorners`` reports on a fronto-parallel view; the top-left square is
        black; ``squares`` lists the black squares, counter-clockwise on the print.
    """
    cols, rows = _parse_grid(inner)
    if cols < 2 or rows < 2:
        raise ValueError(f"a chessboard needs at least 2x2 inner corners, got {cols}x{rows}")
    square = _positive(square, "square")
    bw, bh = (cols + 1) * square, (rows + 1) * square
    m = (max(10.0, square / 2.0) if sheet is None else 10.0) if margin is None else _positive(margin, "margin", True)
    if sheet is None:
        w = float(np.ceil(max(bw + 2.0 * m, style.scale_bar + 2.0 * m) - 1e-9))
        h = float(np.ceil(bh + 2.0 * m - 1e-9)) + style.footer
        ox, oy = (w - bw) / 2.0, (h - style.footer - bh) / 2.0
    else:
        w, h = parse_sheet(sheet, landscape)
        aw, ah = w - 2.0 * m, h - 2.0 * m - style.footer
        if bw > aw + 1e-9 or bh > ah + 1e-9:
            raise ValueError(f"a {cols + 1}x{rows + 1}-square board of {square:g} mm squares ({bw:g} x {bh:g} mm) "
                             f"does not fit a {w:g} x {h:g} mm sheet with margin {m:g} mm")
        ox, oy = m + (aw - bw) / 2.0, m + (ah - bh) / 2.0
    jj, ii = np.divmod(np.arange(cols * rows), cols)
    corners = np.column_stack([ox + (ii + 1) * square, oy + (jj + 1) * square, np.zeros(cols * rows)])
    sq = []
    for j in range(rows + 1):
        for i in range(cols + 1):
            if (i + j) % 2 == 0:
                x0, y0, x1, y1 = ox + i * square, oy + j * square, ox + (i + 1) * square, oy + (j + 1) * square
                # counter-clockwise as seen on the print (y down): TL, BL, BR, TR
                sq.append([[x0, y0], [x0, y1], [x1, y1], [x1, y0]])
    params = {"kind": "chessboard", "inner": [cols, rows], "square": square, "margin": m,
              "sheet": None if sheet is None else (sheet if isinstance(sheet, str) else [w, h]),
              "landscape": bool(landscape), "style": asdict(style)}
    return Target(name=name or f"chessboard_{cols}x{rows}_{square:g}mm", kind="chessboard", sheet_size=(w, h),
                  corner_xyz=corners, corners_shape=(cols, rows), square=square,
                  squares=np.asarray(sq, float).reshape(-1, 4, 2), meta=_meta(params))


# ---------------------------------------------------------------------------------------------
# Annotations
# ---------------------------------------------------------------------------------------------

def _summary(target: Target) -> str:
    if target.kind == "chessboard":
        c, r = target.corners_shape
        return f"chessboard {c}x{r} inner corners, square {target.square:.3f} mm"
    ids = [t.id for t in target.tags]
    radii = sorted({round(t.radius, 6) for t in target.tags})
    idtxt = ", ".join(str(i) for i in ids) if len(ids) <= 12 else ", ".join(str(i) for i in ids[:12]) + ", ..."
    rtxt = ", ".join(f"{r:.3f}" for r in radii)
    return f"{target.family or 'mixed'} | id{'s' if len(ids) > 1 else ''} {idtxt} | R = {rtxt} mm"


def sheet_annotations(target: Target, style: SheetStyle | None = None) -> SheetAnnotations:
    """Scale bar and text lines for ``target``, placed in the strip at the bottom of its sheet.

    The bar is ``style.scale_bar`` long (halved until it fits between 5 mm side borders), ticked
    every tenth; the text says "print at 100% / actual size, no scaling", the family, ids and
    ``R`` (or the chessboard's size) and the runecal version.
    """
    from .. import __version__

    if style is None:
        st = target.meta.get("params", {}).get("style") if isinstance(target.meta, dict) else None
        try:
            style = SheetStyle(**st) if isinstance(st, dict) else SheetStyle()
        except TypeError:
            style = SheetStyle()
    w, h = target.sheet_size
    side = 5.0
    L = float(style.scale_bar)
    while L > w - 2 * side and L > 1e-3:
        L /= 2.0
    x0 = (w - L) / 2.0 if L < 0.6 * w else side + 5.0 if side + 5.0 + L < w - side else side
    fs = style.font_size
    y_text2 = h - style.bottom_pad
    y_text1 = y_text2 - 1.4 * fs
    y_bar = y_text1 - 1.2 * fs - style.bar_thickness
    rects = [[x0, y_bar, L, style.bar_thickness]]
    for k in range(11):
        x = x0 + k * L / 10.0 - style.tick_width / 2.0
        x = min(max(x, x0), x0 + L - style.tick_width)
        tl = style.tick_length * (1.5 if k in (0, 5, 10) else 1.0)
        rects.append([x, y_bar - tl, style.tick_width, tl])
    if x0 + L + 2.0 + 4.0 * fs < w - side:  # bar label right of the bar, else above its left end
        label = (x0 + L + 2.0, y_bar + style.bar_thickness, fs, f"{L:g} mm")
    else:
        label = (x0 + 1.0, y_bar - 1.6 * style.tick_length, fs, f"{L:g} mm")
    lines = ["PRINT AT 100% / ACTUAL SIZE, NO SCALING - check the bar",
             f"{target.name} | {_summary(target)} | runecal {__version__}"]
    texts = [label]
    for y, text in zip((y_text1, y_text2), lines):
        # Helvetica averages ~0.55 em per character: shrink a line that would overflow the sheet
        f = min(fs, (w - x0 - side) / (0.55 * max(len(text), 1)))
        texts.append((x0, y, f, text))
    texts = tuple(texts)
    return SheetAnnotations(rects=np.asarray(rects, float), bar_length=L, texts=texts)
