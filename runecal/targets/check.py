"""``runecal target check``: re-read a target's JSON, SVG and PDF and verify they agree.

Checks, each with its largest deviation in mm:

1. the JSON dots are exactly the RUNE geometry of each tag's codeword, centre and radius
   (``layout.tag_dots``), or the chessboard corners/squares are the regular grid;
2. every tag's dots read back (layers present per sector) as a clean codeword of its id:
   decoding finds no error, no erasure, rotation 0 (the codes are checked with
   ``runecal.coding``); ids are distinct; dots stay on the sheet and tags do not overlap;
3. the SVG and the PDF have the sheet size, and every circle (centre, radius) or square of
   the JSON, to ``tol`` (default 1e-6 mm); the PDF's Bezier circles stay within 1 um of the
   true circles; both carry the "print at 100%" text.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .layout import N_SECTORS, n_layers, tag_dots
from .model import RING_TO_DOT, Target, read_target

__all__ = ["TargetCheck", "check_target", "check_geometry", "validate_target", "structure_problems"]


@dataclass(frozen=True)
class TargetCheck:
    """Outcome of :func:`check_target`; truthy iff every check passed.

    Attributes
    ----------
    ok : bool
    problems : tuple of str
        One line per failed check (empty when ok).
    lines : tuple of str
        Human-readable summary, one line per check.
    deviations : dict of str -> float, mm
        Largest deviation found by each comparison (``json_geometry``, ``svg``, ``pdf``,
        ``pdf_bezier``).
    """

    ok: bool
    problems: tuple[str, ...]
    lines: tuple[str, ...]
    deviations: dict = field(default_factory=dict)

    def __bool__(self) -> bool:
        return self.ok

    @property
    def reason(self) -> str:
        """The first problem, or "" when ok."""
        return self.problems[0] if self.problems else ""


def _max(a) -> float:
    a = np.asarray(a, float)
    return float(np.max(a)) if a.size else 0.0


def check_geometry(target: Target, tol: float = 1e-6) -> tuple[list[str], list[str], float]:
    """Geometry and code checks of a target alone (no files): ``(lines, problems, max deviation mm)``."""
    lines: list[str] = []
    problems: list[str] = []
    w, h = target.sheet_size
    if target.kind == "chessboard":
        cols, rows = target.corners_shape
        sq = target.square
        if cols * rows != len(target.corner_xyz):
            problems.append(f"corners_shape {cols}x{rows} but {len(target.corner_xyz)} corners")
            return lines, problems, np.inf
        jj, ii = np.divmod(np.arange(cols * rows), cols)
        o = target.corner_xyz[0, :2] - sq
        expect = np.column_stack([o[0] + (ii + 1) * sq, o[1] + (jj + 1) * sq, np.zeros(cols * rows)])
        dev = _max(np.abs(target.corner_xyz - expect))
        black = [(i, j) for j in range(rows + 1) for i in range(cols + 1) if (i + j) % 2 == 0]
        exp_sq = np.array([[[o[0] + i * sq, o[1] + j * sq], [o[0] + i * sq, o[1] + (j + 1) * sq],
                            [o[0] + (i + 1) * sq, o[1] + (j + 1) * sq], [o[0] + (i + 1) * sq, o[1] + j * sq]]
                           for i, j in black]).reshape(-1, 4, 2)
        if target.squares.shape != exp_sq.shape:
            problems.append(f"{len(target.squares)} black squares, expected {len(exp_sq)}")
        else:
            dev = max(dev, _max(np.abs(target.squares - exp_sq)))
        if dev > tol:
            problems.append(f"chessboard corners/squares are {dev:.3g} mm off a regular {sq:g} mm grid")
        if o[0] < -tol or o[1] < -tol or o[0] + (cols + 1) * sq > w + tol or o[1] + (rows + 1) * sq > h + tol:
            problems.append("the chessboard does not fit on its sheet")
        lines.append(f"geometry: {cols}x{rows} corners and {len(target.squares)} black squares on a regular "
                     f"{sq:g} mm grid (max deviation {dev:.2g} mm)")
        return lines, problems, dev

    from ..coding import get_family

    dev = 0.0
    seen = set()
    for k, t in enumerate(target.tags):
        fam = get_family(t.family)
        if (t.family, t.id) in seen:
            problems.append(f"tag {t.family} {t.id} appears twice")
        seen.add((t.family, t.id))
        sel = np.flatnonzero(target.dot_tag == k)
        layer, sector, xyz, rho = tag_dots(t.family, t.codeword, t.center, t.radius)
        got = (target.dot_layer[sel], target.dot_sector[sel])
        if len(sel) != len(layer) or not (np.array_equal(got[0], layer) and np.array_equal(got[1], sector)):
            problems.append(f"tag {t.id}: its dots are not those of its codeword ({len(sel)} vs {len(layer)})")
        else:
            dk = max(_max(np.abs(target.dot_xyz[sel] - xyz)), _max(np.abs(target.dot_radius[sel] - rho)))
            dev = max(dev, dk)
        # read the code back from the dots actually listed
        L = n_layers(t.family)
        flags = np.zeros((N_SECTORS, L), bool)
        flags[target.dot_sector[sel], target.dot_layer[sel]] = True
        word = np.array([fam.symbol_from_layers(f) for f in flags], int)
        if np.any(word < 0):
            problems.append(f"tag {t.id}: {int(np.sum(word < 0))} empty sectors")
            continue
        dec = fam.decode(word)
        if not dec or dec.id != t.id or dec.errors or dec.erasures or dec.rotation:
            problems.append(f"tag {t.id}: dots read as id {getattr(dec, 'id', None)} with {getattr(dec, 'errors', '?')} "
                            f"errors, {getattr(dec, 'erasures', '?')} erasures, rotation {getattr(dec, 'rotation', '?')}: "
                            "not a clean codeword of its id")
        if not np.array_equal(word, t.codeword) or not np.array_equal(np.asarray(fam.codeword(t.id)), t.codeword):
            problems.append(f"tag {t.id}: codeword differs from the family's canonical codeword")
    if dev > tol:
        problems.append(f"JSON dots are {dev:.3g} mm off the RUNE geometry")
    p, r = target.dot_xyz[:, :2], target.dot_radius
    if len(p) and (np.any(p[:, 0] - r < 0) or np.any(p[:, 1] - r < 0) or np.any(p[:, 0] + r > w)
                   or np.any(p[:, 1] + r > h)):
        problems.append("some dots are off the sheet")
    for a in range(len(target.tags)):
        for b in range(a + 1, len(target.tags)):
            ta, tb = target.tags[a], target.tags[b]
            if np.linalg.norm(ta.center - tb.center) < (ta.radius + tb.radius) * (1 + 1 / RING_TO_DOT):
                problems.append(f"tags {ta.id} and {tb.id} overlap")
    n_ok = len(target.tags) - sum(1 for q in problems if q.startswith("tag "))
    lines.append(f"geometry: {len(target.dot_xyz)} dots match the RUNE geometry of their tags "
                 f"(max deviation {dev:.2g} mm)")
    lines.append(f"codes: {n_ok} of {len(target.tags)} tags are clean codewords of their ids "
                 "(0 errors, 0 erasures, rotation 0)")
    return lines, problems, dev


def structure_problems(target: Target) -> list[str]:
    """Values no target can have: non-finite or non-positive sizes, radii and coordinates,
    out-of-range layers, sectors and symbols, duplicate tag ids (cheap; run before the geometry)."""
    out: list[str] = []
    w, h = target.sheet_size
    if not (np.isfinite(w) and np.isfinite(h) and w > 0 and h > 0):
        out.append(f"sheet_size must be two positive lengths in mm, got {w!r} x {h!r}")
    if target.kind == "chessboard":
        c, r = target.corners_shape
        if c < 2 or r < 2:
            out.append(f"corners_shape must be at least 2x2 inner corners, got {c}x{r}")
        if not (np.isfinite(target.square) and target.square > 0):
            out.append(f"square must be a positive length in mm, got {target.square!r}")
        if not np.all(np.isfinite(target.corner_xyz)):
            out.append("a chessboard corner has a non-finite coordinate")
        return out
    if not target.tags:
        out.append("a RUNE target needs at least one tag")
    seen: set = set()
    for k, t in enumerate(target.tags):
        if not (np.isfinite(t.radius) and t.radius > 0):
            out.append(f"tag {k} (id {t.id}): radius must be a positive length in mm, got {t.radius!r}")
        if not np.all(np.isfinite(t.center)):
            out.append(f"tag {k} (id {t.id}): centre must be finite, got {t.center.tolist()}")
        if (t.family, t.id) in seen:
            out.append(f"tag {t.family} {t.id} appears twice (tag ids must be distinct)")
        seen.add((t.family, t.id))
        q = 2 if t.family == "rune43" else 7
        if np.any(t.codeword < 0) or np.any(t.codeword >= q):
            out.append(f"tag {k} (id {t.id}): codeword symbols must be in 0..{q - 1}")
    bad = np.flatnonzero(~np.all(np.isfinite(target.dot_xyz), axis=1))
    if len(bad):
        out.append(f"dot {bad[0]} has a non-finite coordinate {target.dot_xyz[bad[0]].tolist()}")
    bad = np.flatnonzero(~(np.isfinite(target.dot_radius) & (target.dot_radius > 0)))
    if len(bad):
        out.append(f"dot {bad[0]}: radius must be a positive length in mm, got {float(target.dot_radius[bad[0]])!r}")
    if len(target.dot_xyz):
        if np.any(target.dot_sector < 0) or np.any(target.dot_sector >= N_SECTORS):
            out.append(f"a dot's sector is outside 0..{N_SECTORS - 1}")
        fam_layers = np.array([n_layers(target.tags[k].family) for k in target.dot_tag])
        if np.any(target.dot_layer < 0) or np.any(target.dot_layer >= fam_layers):
            out.append("a dot's layer is outside its family's layers")
        if np.any(np.abs(target.dot_xyz[:, 2]) > 0) and np.all(np.isfinite(target.dot_xyz)):
            out.append("a dot has z != 0 (target points lie on the sheet, z = 0)")
    return out


def validate_target(target: Target) -> str | None:
    """The first reason ``target`` cannot be used by any command, or None.

    :func:`structure_problems`: the checks every command applies on load and ``target check``
    applies first. The print checks (dots are exactly the codeword's geometry, codes read
    back clean, the SVG and PDF agree) stay with ``target check``: a target whose dots were
    measured rather than designed is still usable.
    """
    probs = structure_problems(target)
    return probs[0] if probs else None


def _match_polygons(want: np.ndarray, have: list) -> tuple[int, float]:
    """How many of ``want`` (S, 4, 2) have a polygon in ``have`` and the worst vertex deviation."""
    quads = np.array([p for p in have if len(p) == 4], float).reshape(-1, 4, 2)
    n, worst = 0, 0.0
    for q in want:
        if not len(quads):
            break
        d = np.max(np.abs(quads - q), axis=(1, 2))
        i = int(np.argmin(d))
        if d[i] < 1e-3:
            n += 1
            worst = max(worst, float(d[i]))
    return n, worst


def check_target(path: str | Path, svg: str | Path | None = None, pdf: str | Path | None = None,
                 tol: float = 1e-6, bezier_tol: float = 1e-3, files: bool = True) -> TargetCheck:
    """Check ``NAME.json`` against its ``NAME.svg`` and ``NAME.pdf`` (next to it unless given).

    Parameters
    ----------
    path : path-like
        The target JSON.
    svg, pdf : path-like, optional
        Default: the JSON path with suffix ``.svg`` / ``.pdf``. A missing file is a problem.
    tol : float, mm, default 1e-6
        Largest accepted deviation of any centre, radius, corner or sheet size.
    bezier_tol : float, mm, default 1e-3
        Largest accepted distance of the PDF's Bezier circles from the true circles.
    files : bool, default True
        Compare with the SVG and PDF; False checks the JSON alone (geometry and codes).

    Returns
    -------
    TargetCheck
        Falsy with the problems listed when anything disagrees.

    Raises
    ------
    TargetFileError
        The JSON (or a present SVG/PDF) cannot be read at all.
    """
    from .pdf import read_pdf
    from .svg import read_svg

    path = Path(path)
    target = read_target(path, validate=False)
    svg = Path(svg) if svg is not None else path.with_suffix(".svg")
    pdf = Path(pdf) if pdf is not None else path.with_suffix(".pdf")
    w, h = target.sheet_size
    if target.kind == "rune":
        ids = [t.id for t in target.tags]
        head = (f"{path}: {target.family or 'mixed'} target {target.name!r}, {len(ids)} tag(s) "
                f"(ids {', '.join(map(str, ids[:10]))}{', ...' if len(ids) > 10 else ''}), "
                f"R = {', '.join(sorted({f'{t.radius:g}' for t in target.tags}))} mm, {len(target.dot_xyz)} dots, "
                f"sheet {w:g} x {h:g} mm")
    else:
        c, r = target.corners_shape
        head = f"{path}: chessboard {target.name!r}, {c}x{r} inner corners, square {target.square:g} mm, sheet {w:g} x {h:g} mm"
    structure = structure_problems(target)
    if structure:
        return TargetCheck(ok=False, problems=tuple(structure), lines=(head, f"FAILED: {len(structure)} problem(s)"),
                           deviations={})
    lines, problems, gdev = check_geometry(target, tol)
    lines = [head] + lines
    devs = {"json_geometry": gdev}

    want_c = np.column_stack([target.dot_xyz[:, :2], target.dot_radius])
    for label, f in (("svg", svg), ("pdf", pdf)) if files else ():
        if not f.exists():
            problems.append(f"{label}: {f} is missing")
            lines.append(f"{label}: missing ({f})")
            continue
        shp = read_svg(f) if label == "svg" else read_pdf(f)
        sdev = max(abs(shp.size_mm[0] - w), abs(shp.size_mm[1] - h))
        if label == "svg":
            sdev = max(sdev, _max(np.abs(shp.viewbox - [0, 0, w, h])))
        if sdev > tol:
            problems.append(f"{label}: page is {shp.size_mm[0]:.6f} x {shp.size_mm[1]:.6f} mm, target {w:g} x {h:g}")
        text = " ".join(shp.texts).lower()
        if "print at 100%" not in text:
            problems.append(f"{label}: the 'print at 100%' notice is missing")
        if target.kind == "rune":
            if len(shp.circles) != len(want_c):
                problems.append(f"{label}: {len(shp.circles)} circles, JSON has {len(want_c)} dots")
                d = np.inf
            else:
                d = _max(np.abs(shp.circles - want_c))
                if label == "svg" and len(want_c):
                    exp_ids = np.column_stack([[target.tags[k].id for k in target.dot_tag], target.dot_tag,
                                               target.dot_layer, target.dot_sector])
                    if not np.array_equal(shp.circle_ids, exp_ids):
                        problems.append("svg: circle tag/layer/sector attributes differ from the JSON")
            if d > tol:
                problems.append(f"{label}: circles are {d:.3g} mm off the JSON dots")
            msg = f"{label}: {len(shp.circles)} circles match the JSON to {d:.2g} mm"
            if label == "pdf":
                b = _max(shp.circle_error)
                devs["pdf_bezier"] = b
                msg += f" (Bezier within {b:.2g} mm of the circles)"
                if b > bezier_tol:
                    problems.append(f"pdf: Bezier circles deviate {b:.3g} mm from the true circles")
        else:
            have = list(shp.polygons) if label == "pdf" else list(shp.polygons)
            n, d = _match_polygons(target.squares, have)
            if n != len(target.squares):
                problems.append(f"{label}: {n} of {len(target.squares)} black squares found")
                d = np.inf
            elif d > tol:
                problems.append(f"{label}: squares are {d:.3g} mm off the JSON")
            msg = f"{label}: {n} black squares match the JSON to {d:.2g} mm"
        devs[label] = max(d, sdev)
        if label == "pdf" and not shp.xref_ok:
            problems.append("pdf: the xref table does not point at the objects")
        lines.append(msg + f"; page {shp.size_mm[0]:.3f} x {shp.size_mm[1]:.3f} mm")
    ok = not problems
    lines.append("OK" if ok else f"FAILED: {len(problems)} problem(s)")
    return TargetCheck(ok=ok, problems=tuple(problems), lines=tuple(lines), deviations=devs)
