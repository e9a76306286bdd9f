"""SVG form of a target, at exact physical scale, and a reader for checking it.

The document is ``width="Wmm" height="Hmm"`` with ``viewBox="0 0 W H"``, so one user unit is one
millimetre and user coordinates are the board frame (x right, y down the sheet). Dots are
``<circle>`` elements with exact ``cx``, ``cy``, ``r`` (7 decimals: rounding <= 5e-8 mm) and
``data-tag``/``data-layer``/``data-sector`` attributes; chessboard squares are ``<polygon>``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from ..errors import TargetFileError
from .layout import SheetStyle, sheet_annotations
from .model import Target

__all__ = ["target_svg", "write_svg", "read_svg", "SvgShapes"]

_NS = "http://www.w3.org/2000/svg"


def _f(v: float) -> str:
    """A length in mm with 7 decimals, trailing zeros stripped (never ``-0``)."""
    s = f"{float(v):.7f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def target_svg(target: Target, style: SheetStyle | None = None) -> str:
    """The SVG document (str) for ``target``; see the module docstring for its structure."""
    w, h = target.sheet_size
    ann = sheet_annotations(target, style)
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="{_NS}" version="1.1" width="{_f(w)}mm" height="{_f(h)}mm" viewBox="0 0 {_f(w)} {_f(h)}">',
        f"<title>{escape(target.name)}</title>",
        f"<desc>runecal target {escape(target.name)} ({target.kind}); units mm, board frame: origin top-left, "
        f"x right, y down. Print at 100% / actual size, no scaling.</desc>",
        f'<rect id="sheet" x="0" y="0" width="{_f(w)}" height="{_f(h)}" fill="#ffffff"/>',
    ]
    if target.kind == "rune":
        out.append('<g id="dots" fill="#000000" stroke="none">')
        for k, l, s, p, r in zip(target.dot_tag, target.dot_layer, target.dot_sector, target.dot_xyz,
                                 target.dot_radius):
            out.append(f'<circle cx="{_f(p[0])}" cy="{_f(p[1])}" r="{_f(r)}" data-tag="{target.tags[k].id}" '
                       f'data-tag-index="{int(k)}" data-layer="{int(l)}" data-sector="{int(s)}"/>')
        out.append("</g>")
    else:
        out.append('<g id="squares" fill="#000000" stroke="none">')
        for q in target.squares:
            pts = " ".join(f"{_f(x)},{_f(y)}" for x, y in q)
            out.append(f'<polygon points="{pts}"/>')
        out.append("</g>")
    out.append('<g id="annotations" fill="#000000" stroke="none">')
    for x, y, rw, rh in ann.rects:
        out.append(f'<rect x="{_f(x)}" y="{_f(y)}" width="{_f(rw)}" height="{_f(rh)}"/>')
    for x, y, fs, text in ann.texts:
        out.append(f'<text x="{_f(x)}" y="{_f(y)}" font-family="Helvetica, Arial, sans-serif" '
                   f'font-size="{_f(fs)}">{escape(text)}</text>')
    out.append("</g>")
    out.append(f"<!-- runecal {escape(str(target.meta.get('runecal', '')))}; "
               f"generator {escape(str(target.meta.get('generator', '')))} -->")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def write_svg(path: str | Path, target: Target, style: SheetStyle | None = None) -> None:
    """Write :func:`target_svg` to ``path`` atomically."""
    from ..fileio import write_text

    write_text(path, target_svg(target, style))


@dataclass(frozen=True)
class SvgShapes:
    """Shapes read back from an SVG written by :func:`write_svg`.

    Attributes
    ----------
    size_mm : (float, float)
        ``width``/``height`` attributes, mm.
    viewbox : (4,) float
    circles : (N, 3) float, mm, board frame
        ``(cx, cy, r)`` of every ``<circle>`` in the ``dots`` group, document order.
    circle_ids : (N, 4) int
        ``(tag id, tag index, layer, sector)`` from the data attributes.
    polygons : (S, 4, 2) float, mm
        Every 4-vertex ``<polygon>`` of the ``squares`` group.
    texts : tuple of str
    """

    size_mm: tuple[float, float]
    viewbox: np.ndarray
    circles: np.ndarray
    circle_ids: np.ndarray
    polygons: np.ndarray
    texts: tuple[str, ...]


def _mm(value: str | None, what: str, source: str) -> float:
    if value is None or not value.endswith("mm"):
        raise TargetFileError(f"{source}: svg {what} must be given in mm, got {value!r}")
    return float(value[:-2])


def read_svg(path: str | Path) -> SvgShapes:
    """Parse an SVG target (as written by :func:`write_svg`), raising TargetFileError if unreadable."""
    import xml.etree.ElementTree as ET

    source = str(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise TargetFileError(f"svg file not found: {source}") from None
    except (OSError, ET.ParseError) as e:
        raise TargetFileError(f"{source}: cannot parse svg ({e})") from None
    ns = {"s": _NS}
    try:
        size = (_mm(root.get("width"), "width", source), _mm(root.get("height"), "height", source))
        vb = np.array([float(v) for v in root.get("viewBox", "").split()], float)
        if vb.shape != (4,):
            raise ValueError("viewBox must have 4 numbers")
        circles, ids = [], []
        for g in root.findall("s:g", ns):
            if g.get("id") == "dots":
                for c in g.findall("s:circle", ns):
                    circles.append([float(c.get("cx")), float(c.get("cy")), float(c.get("r"))])
                    ids.append([int(c.get(a)) for a in ("data-tag", "data-tag-index", "data-layer", "data-sector")])
        polys = []
        for g in root.findall("s:g", ns):
            if g.get("id") == "squares":
                for p in g.findall("s:polygon", ns):
                    pts = [[float(v) for v in xy.split(",")] for xy in p.get("points").split()]
                    polys.append(pts)
        texts = tuple(t.text or "" for t in root.iter(f"{{{_NS}}}text"))
        return SvgShapes(size_mm=size, viewbox=vb, circles=np.asarray(circles, float).reshape(-1, 3),
                         circle_ids=np.asarray(ids, int).reshape(-1, 4),
                         polygons=np.asarray(polys, float).reshape(-1, 4, 2), texts=texts)
    except TargetFileError:
        raise
    except (TypeError, ValueError, AttributeError) as e:
        raise TargetFileError(f"{source}: malformed runecal svg ({e})") from None
