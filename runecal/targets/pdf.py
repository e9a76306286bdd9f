"""PDF form of a target, at exact physical scale, written without any dependency; and a reader.

A single-page PDF 1.4 whose ``MediaBox`` is the sheet in points (1 pt = 25.4/72 mm). The
content stream (uncompressed, so it can be inspected) first sets the matrix
``[72/25.4 0 0 -72/25.4 0 H_pt] cm`` so that every coordinate after it is in millimetres in the
board frame (x right, y down the sheet). Dots are filled closed paths of
``PdfParams.bezier_segments`` cubic Bezier arcs; the arc over an angle ``d`` uses the usual
control distance ``k r`` with ``k = 4/3 tan(d/4)``, which puts the segment's end points and
mid-point on the circle and deviates outward in between by at most ``r * e(d)``:
``e = 2.7e-4`` for 4 arcs, ``4.2e-6`` for 8 (the default: 12 nm for the 2.8 mm outer dots of an
``R = 50`` mm tag, below 1 um for any dot up to 235 mm radius), see :func:`bezier_circle_error`.
Chessboard squares are filled 4-vertex polygons, the scale bar and ticks filled rectangles, the
text Helvetica (a standard font, not embedded).
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import TargetFileError
from .layout import SheetStyle, sheet_annotations
from .model import Target

__all__ = ["PdfParams", "target_pdf", "write_pdf", "read_pdf", "PdfShapes", "bezier_circle_error",
           "MM_PER_PT"]

#: Millimetres per PostScript point.
MM_PER_PT = 25.4 / 72.0


@dataclass(frozen=True)
class PdfParams:
    """How circles and numbers are written.

    Attributes
    ----------
    bezier_segments : int, default 8
        Cubic arcs per circle (>= 4). Radial error <= ``r * bezier_circle_error(n)``:
        4.2e-6 r for 8; use 16 (6.6e-8 r) only for dots larger than ~200 mm.
    decimals : int, default 7
        Decimals of every coordinate in mm (7: rounding <= 5e-8 mm).
    """

    bezier_segments: int = 8
    decimals: int = 7


def bezier_circle_error(n_segments: int, samples: int = 2001) -> float:
    """Maximum relative radial error ``max |p(t)| / r - 1`` of the n-arc Bezier circle.

    Evaluated numerically on ``samples`` parameter values of one arc (all arcs are congruent).
    """
    d = 2.0 * np.pi / n_segments
    k = 4.0 / 3.0 * np.tan(d / 4.0)
    p0 = np.array([1.0, 0.0]); p3 = np.array([np.cos(d), np.sin(d)])
    p1 = p0 + k * np.array([0.0, 1.0]); p2 = p3 - k * np.array([-np.sin(d), np.cos(d)])
    t = np.linspace(0.0, 1.0, samples)[:, None]
    b = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3
    return float(np.max(np.abs(np.linalg.norm(b, axis=1) - 1.0)))


def _fmt(v: float, decimals: int) -> str:
    s = f"{float(v):.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _pdf_string(text: str) -> str:
    b = text.encode("latin-1", "replace").decode("latin-1")
    return "(" + b.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)") + ")"


def _circle_path(cx: float, cy: float, r: float, n: int, f) -> str:
    """``m``/``c``/``h`` operators of an n-arc Bezier circle (mm, board frame)."""
    d = 2.0 * np.pi / n
    k = 4.0 / 3.0 * np.tan(d / 4.0) * r
    a = d * np.arange(n + 1)
    px, py = cx + r * np.cos(a), cy + r * np.sin(a)
    tx, ty = -np.sin(a), np.cos(a)  # unit tangents
    parts = [f"{f(px[0])} {f(py[0])} m"]
    for i in range(n):
        j = i + 1
        parts.append(f"{f(px[i] + k * tx[i])} {f(py[i] + k * ty[i])} {f(px[j] - k * tx[j])} {f(py[j] - k * ty[j])} "
                     f"{f(px[j])} {f(py[j])} c")
    parts.append("h f")
    return " ".join(parts)


def target_pdf(target: Target, style: SheetStyle | None = None, params: PdfParams = PdfParams()) -> bytes:
    """The PDF file (bytes) for ``target``; see the module docstring."""
    from .. import __version__

    if params.bezier_segments < 4:
        raise ValueError(f"bezier_segments must be >= 4, got {params.bezier_segments}")
    w, h = target.sheet_size
    f = lambda v: _fmt(v, params.decimals)  # noqa: E731
    s = 72.0 / 25.4
    ann = sheet_annotations(target, style)
    lines = [f"% runecal {__version__} target {target.name}: board frame in mm after the cm below",
             "q", f"{s:.12f} 0 0 {-s:.12f} 0 {h * s:.9f} cm",
             f"1 g 0 0 {f(w)} {f(h)} re f", "0 g"]
    if target.kind == "rune":
        for p, r in zip(target.dot_xyz, target.dot_radius):
            lines.append(_circle_path(p[0], p[1], r, params.bezier_segments, f))
    else:
        for q in target.squares:
            lines.append(f"{f(q[0, 0])} {f(q[0, 1])} m " + " ".join(f"{f(x)} {f(y)} l" for x, y in q[1:]) + " h f")
    for x, y, rw, rh in ann.rects:
        lines.append(f"{f(x)} {f(y)} {f(rw)} {f(rh)} re f")
    for x, y, fs, text in ann.texts:
        lines.append(f"BT /F1 {f(fs)} Tf 1 0 0 -1 {f(x)} {f(y)} Tm {_pdf_string(text)} Tj ET")
    lines.append("Q")
    content = ("\n".join(lines) + "\n").encode("latin-1")

    title = _pdf_string(f"runecal target {target.name}")
    objs = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        (f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {w * s:.7f} {h * s:.7f}] /Contents 4 0 R "
         f"/Resources << /Font << /F1 5 0 R >> >> >>").encode(),
        f"<< /Length {len(content)} >>\nstream\n".encode() + content + b"endstream",
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>",
        f"<< /Title {title} /Producer (runecal {__version__}) /Creator (runecal target) >>".encode("latin-1"),
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objs, start=1):
        offsets.append(len(out))
        out += f"{i} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objs) + 1}\n0000000000 65535 f \n".encode()
    for off in offsets:
        out += f"{off:010d} 00000 n \n".encode()
    out += f"trailer\n<< /Size {len(objs) + 1} /Root 1 0 R /Info 6 0 R >>\nstartxref\n{xref}\n%%EOF\n".encode()
    return bytes(out)


def write_pdf(path: str | Path, target: Target, style: SheetStyle | None = None,
              params: PdfParams = PdfParams()) -> None:
    """Write :func:`target_pdf` to ``path`` atomically."""
    from ..fileio import write_bytes

    write_bytes(path, target_pdf(target, style, params))


# ---------------------------------------------------------------------------------------------
# Reader (enough of PDF to check what we wrote, and simple files like it)
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PdfShapes:
    """Filled shapes read back from a one-page PDF, in mm in the board frame (y down).

    Attributes
    ----------
    size_mm : (float, float)
        Page (MediaBox) size in mm.
    circles : (N, 3) float, mm
        ``(cx, cy, r)`` of every filled closed all-Bezier path: centre = mean of the arc end
        points, r = their mean distance to it; document order.
    circle_error : (N,) float, mm
        Largest distance from the circle of points sampled along each path (the Bezier bound).
    polygons : list of (V, 2) float arrays, mm
        Every other filled path (straight segments, ``re`` rectangles).
    texts : tuple of str
    xref_ok : bool
        Every object offset in the xref table points at its ``N 0 obj`` header.
    """

    size_mm: tuple[float, float]
    circles: np.ndarray
    circle_error: np.ndarray
    polygons: list
    texts: tuple[str, ...]
    xref_ok: bool


_TOKEN = re.compile(rb"\s*(?:(%[^\r\n]*)|(\((?:\\.|[^\\)])*\))|(/[^\s/\[\]()<>]+)|([-+]?(?:\d+\.?\d*|\.\d+))|"
                    rb"(\[|\])|([A-Za-z'\"*]+))", re.S)


def _tokens(data: bytes):
    pos = 0
    n = len(data)
    while pos < n:
        m = _TOKEN.match(data, pos)
        if not m or m.end() == pos:
            if data[pos:].strip() == b"":
                return
            raise ValueError(f"cannot tokenise content stream at byte {pos}")
        pos = m.end()
        com, string, name, num, brk, op = m.groups()
        if com is not None:
            continue
        if string is not None:
            yield ("str", string[1:-1])
        elif name is not None:
            yield ("name", name)
        elif num is not None:
            yield ("num", float(num))
        elif brk is not None:
            yield ("brk", brk)
        else:
            yield ("op", op.decode())


def _unescape(b: bytes) -> str:
    return re.sub(rb"\\(.)", rb"\1", b).decode("latin-1")


def read_pdf(path: str | Path, samples_per_arc: int = 16) -> PdfShapes:
    """Parse a PDF target written by :func:`write_pdf` (TargetFileError if unreadable)."""
    source = str(path)
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise TargetFileError(f"pdf file not found: {source}") from None
    except OSError as e:
        raise TargetFileError(f"cannot read pdf {source}: {e}") from None
    try:
        if not data.startswith(b"%PDF-"):
            raise ValueError("not a PDF file")
        mb = re.search(rb"/MediaBox\s*\[\s*([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s*\]", data)
        if not mb:
            raise ValueError("no MediaBox")
        x0, y0, x1, y1 = (float(v) for v in mb.groups())
        h_pt = y1 - y0
        # xref check
        xref_ok = True
        sx = re.search(rb"startxref\s+(\d+)", data)
        if sx:
            xpos = int(sx.group(1))
            xm = re.match(rb"xref\s+(\d+)\s+(\d+)\s+", data[xpos:])
            if not xm:
                xref_ok = False
            else:
                first, count = int(xm.group(1)), int(xm.group(2))
                rows = data[xpos + xm.end():].split(b"\n")
                for i in range(count):
                    off, _gen, kind = rows[i].split()[:3]
                    if kind == b"n" and not data[int(off):].startswith(f"{first + i} 0 obj".encode()):
                        xref_ok = False
        else:
            xref_ok = False
        cm = re.search(rb"/Contents\s+(\d+)\s+0\s+R", data)
        if not cm:
            raise ValueError("page has no /Contents")
        om = re.search(rb"(?:^|[\r\n])" + cm.group(1) + rb"\s+0\s+obj\s*<<(.*?)>>\s*stream\r?\n", data, re.S)
        if not om:
            raise ValueError("content stream object not found")
        lm = re.search(rb"/Length\s+(\d+)", om.group(1))
        start = om.end()
        stream = data[start:start + int(lm.group(1))] if lm else data[start:data.index(b"endstream", start)]
        if b"/FlateDecode" in om.group(1):
            stream = zlib.decompress(stream)
    except (ValueError, IndexError, zlib.error) as e:
        raise TargetFileError(f"{source}: malformed pdf ({e})") from None

    ctm = np.eye(3)
    stack = []
    operands: list = []
    subpaths: list[list] = []  # each: list of ("m"|"l"|"c", points (k, 2) in user space)
    circles, errs, polys, texts = [], [], [], []

    def to_mm(pts: np.ndarray, m: np.ndarray) -> np.ndarray:
        pts = np.asarray(pts, float).reshape(-1, 2)
        dev = pts @ m[:2, :2] + m[2, :2]  # PDF row-vector convention [x y 1] * M
        return np.column_stack([(dev[:, 0] - x0) * MM_PER_PT, (h_pt - (dev[:, 1] - y0)) * MM_PER_PT])

    def bezier(p0, p1, p2, p3, n):
        t = np.linspace(0.0, 1.0, n)[:, None]
        return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3

    def fill():
        for sp in subpaths:
            segs = [(op, to_mm(p, ctm)) for op, p in sp]
            if len(segs) < 2 or segs[0][0] != "m":
                continue
            if all(op == "c" for op, _ in segs[1:]) and len(segs) >= 5:
                ends = np.array([segs[0][1][0]] + [p[2] for _, p in segs[1:]])
                if np.linalg.norm(ends[0] - ends[-1]) < 1e-6:
                    ends = ends[:-1]
                c = ends.mean(axis=0)
                r = float(np.mean(np.linalg.norm(ends - c, axis=1)))
                prev, dev = segs[0][1][0], 0.0
                for _, p in segs[1:]:
                    b = bezier(prev, p[0], p[1], p[2], samples_per_arc)
                    dev = max(dev, float(np.max(np.abs(np.linalg.norm(b - c, axis=1) - r))))
                    prev = p[2]
                circles.append([c[0], c[1], r]); errs.append(dev)
            else:
                pts = np.concatenate([p.reshape(-1, 2)[-1:] if op != "m" else p for op, p in segs])
                polys.append(pts)

    try:
        for kind, val in _tokens(stream):
            if kind != "op":
                operands.append(val if kind != "str" else _unescape(val))
                continue
            op, args = val, operands
            operands = []
            if op == "q":
                stack.append(ctm.copy())
            elif op == "Q":
                ctm = stack.pop()
            elif op == "cm":
                a, b, c, d, e, f = args[-6:]
                ctm = np.array([[a, b, 0.0], [c, d, 0.0], [e, f, 1.0]]) @ ctm
            elif op == "m":
                subpaths.append([("m", np.array([args[-2:]]))])
            elif op == "l":
                subpaths[-1].append(("l", np.array([args[-2:]])))
            elif op == "c":
                subpaths[-1].append(("c", np.array(args[-6:]).reshape(3, 2)))
            elif op == "re":
                x, y, rw, rh = args[-4:]
                subpaths.append([("m", np.array([[x, y]])), ("l", np.array([[x + rw, y]])),
                                 ("l", np.array([[x + rw, y + rh]])), ("l", np.array([[x, y + rh]]))])
            elif op in ("f", "F", "f*", "b", "B", "b*", "B*"):
                fill(); subpaths = []
            elif op in ("S", "s", "n"):
                subpaths = []
            elif op == "Tj":
                texts.append(args[-1])
    except (ValueError, IndexError, TypeError) as e:
        raise TargetFileError(f"{source}: cannot interpret pdf content ({e})") from None
    return PdfShapes(size_mm=((x1 - x0) * MM_PER_PT, h_pt * MM_PER_PT),
                     circles=np.asarray(circles, float).reshape(-1, 3), circle_error=np.asarray(errs, float),
                     polygons=polys, texts=tuple(texts), xref_ok=xref_ok)
