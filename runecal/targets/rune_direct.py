"""The original implementation's ``RUNE_direct`` tag descriptor: write it, read it into a Target.

Format (``RUNETagGenerator`` writes it, ``DigitalMarkerModel(std::ifstream&)`` reads it; every
token is whitespace-separated, one per line in practice)::

    RUNE_direct
    NAME            one token (the C++ reader uses operator>>, so no spaces)
    R               outer ring radius ("world size"; the generator writes marker size / 2)
    mm              unit of R and of every circle below
    129             number of slots (43 for RUNE-43)
    17.8            radius ratio: ring radius / dot radius (the paper's 1/kappa)
    3               layers (1 for RUNE-43)
    1.3             gap factor (dot spacing / dot diameter used to choose 43 sectors)
    -1              max distance (unused by the direct model)
    IDX             the original id (RUNE-129: runecal id mod 7^6, ``CodeFamily.original_id``)
    then one record per slot in slot order (slot = layers * sector + layer):
    0                               empty slot
    1 a b c d e f g h i             a dot: its circle as the conic, row-major,
                                    [1 0 -cx; 0 1 -cy; -cx -cy cx^2+cy^2-rho^2]

``(cx, cy)`` are in a tag-centred frame with y up on the print: ``cx = x - x_c``,
``cy = y_c - y`` for a dot at board ``(x, y)`` of a tag centred at ``(x_c, y_c)``. (The C++ loader
negates the conic's ``(1, 2)``/``(2, 1)`` entries on reading, i.e. works internally y-down.)
The reference loader accepts only 3 layers; RUNE-43 descriptors (43 slots, 1 layer) follow the
same layout for the libraries that read them and for runecal's own round trip.

The original loader rejects a descriptor whose dots are not a clean codeword (it decodes and
refuses any correction) or whose ``IDX`` differs from the index it computes; :func:`read_direct`
does the same, and also checks every circle against the nominal geometry.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import TargetFileError
from .layout import N_SECTORS, family_name, n_layers, rune_tag, tag_dots
from .model import RING_TO_DOT, Target

__all__ = ["DirectDescriptor", "direct_text", "write_direct", "write_direct_all", "parse_direct",
           "read_direct", "GAP_FACTOR"]

#: The generator's gap factor (sector pitch >= 1.3 dot diameters -> 43 sectors).
GAP_FACTOR = 1.3

_UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}


@dataclass(frozen=True)
class DirectDescriptor:
    """A parsed ``RUNE_direct`` file (lengths converted to mm).

    Attributes
    ----------
    name : str
    radius : float, mm
        Outer ring radius R.
    unit : str
        Unit as written in the file.
    n_slots : int
        129 or 43.
    radius_ratio : float
    n_layers : int
    gap_factor : float
    max_distance : float
    idx : int
        The original implementation's id.
    present : (n_slots,) bool
        Slot holds a dot.
    centers : (n_slots, 2) float, mm, tag-centred, y up
        Circle centres (NaN for empty slots).
    radii : (n_slots,) float, mm
        Circle radii (NaN for empty slots).
    """

    name: str
    radius: float
    unit: str
    n_slots: int
    radius_ratio: float
    n_layers: int
    gap_factor: float
    max_distance: float
    idx: int
    present: np.ndarray
    centers: np.ndarray
    radii: np.ndarray

    @property
    def family(self) -> str:
        """``"rune129"`` (129 slots, 3 layers) or ``"rune43"`` (43 slots, 1 layer)."""
        return "rune129" if self.n_layers == 3 else "rune43"


def _g(v: float) -> str:
    """15 significant digits (the C++ default of 6 would round 50 mm tags to 1e-4 mm)."""
    s = format(float(v), ".15g")
    return "0" if s == "-0" else s


def direct_text(target: Target, tag: int = 0) -> str:
    """The ``RUNE_direct`` descriptor of tag index ``tag`` of ``target`` (a str ending in newline).

    Dots are written from the target itself (so a file re-imported from a descriptor writes
    the same circles), converted to the tag-centred y-up frame.
    """
    from ..coding import get_family

    if target.kind != "rune":
        raise ValueError("only RUNE targets have RUNE_direct descriptors")
    if not 0 <= tag < len(target.tags):
        raise ValueError(f"tag index {tag} out of range (target has {len(target.tags)} tags)")
    t = target.tags[tag]
    fam = get_family(t.family)
    L = n_layers(t.family)
    name = re.sub(r"\s+", "_", f"{target.name}_{t.id}" if len(target.tags) > 1 else target.name) or "rune"
    lines = ["RUNE_direct", name, _g(t.radius), "mm", str(L * N_SECTORS), f"{RING_TO_DOT:g}", str(L),
             f"{GAP_FACTOR:g}", "-1", str(fam.original_id(t.id))]
    for s in range(N_SECTORS):
        for layer in range(L):
            k = target.dot_index(tag, layer, s)
            if k is None:
                lines.append("0")
                continue
            cx = target.dot_xyz[k, 0] - t.center[0]
            cy = t.center[1] - target.dot_xyz[k, 1]
            rho = target.dot_radius[k]
            kk = cx * cx + cy * cy - rho * rho
            lines.append(f"1 1.0 0.0 {_g(-cx)} 0.0 1.0 {_g(-cy)} {_g(-cx)} {_g(-cy)} {_g(kk)}")
    return "\n".join(lines) + "\n"


def write_direct(path: str | Path, target: Target, tag: int = 0) -> None:
    """Write :func:`direct_text` of tag index ``tag`` to ``path`` atomically."""
    from ..fileio import write_text

    write_text(path, direct_text(target, tag))


def write_direct_all(prefix: str | Path, target: Target) -> list[Path]:
    """Write one descriptor per tag, ``{prefix}_{id}.txt``; returns the paths written."""
    paths = []
    for i, t in enumerate(target.tags):
        p = Path(f"{prefix}_{t.id}.txt")
        write_direct(p, target, i)
        paths.append(p)
    return paths


def parse_direct(text: str, source: str = "RUNE_direct") -> DirectDescriptor:
    """Parse descriptor text (format checks only; see :func:`read_direct` for code checks).

    Raises
    ------
    TargetFileError
        Not a descriptor, a malformed header or record, or a record that is not a circle.
    """
    tok = text.split()
    pos = 0

    def take(what: str, conv=str):
        nonlocal pos
        if pos >= len(tok):
            raise TargetFileError(f"{source}: RUNE_direct ends before the {what}")
        v = tok[pos]
        pos += 1
        try:
            return conv(v)
        except ValueError:
            raise TargetFileError(f"{source}: cannot read the {what} from {v!r}") from None

    if take("header") != "RUNE_direct":
        raise TargetFileError(f"{source}: not a RUNE_direct descriptor (first token must be RUNE_direct)")
    name = take("name")
    radius = take("world size", float)
    unit = take("unit")
    n_slots = take("number of slots", int)
    ratio = take("radius ratio", float)
    layers = take("number of layers", int)
    gap = take("gap factor", float)
    maxd = take("max distance", float)
    idx = take("idx", int)
    if unit not in _UNITS:
        raise TargetFileError(f"{source}: unknown unit {unit!r} (expected one of {sorted(_UNITS)})")
    if (n_slots, layers) not in ((129, 3), (43, 1)):
        raise TargetFileError(f"{source}: {n_slots} slots in {layers} layers; runecal reads RUNE-129 "
                              "(129 slots, 3 layers) and RUNE-43 (43, 1)")
    if abs(ratio - RING_TO_DOT) > 1e-9:
        raise TargetFileError(f"{source}: radius ratio {ratio:g}; runecal tags use {RING_TO_DOT:g}")
    if not (np.isfinite(radius) and radius > 0):
        raise TargetFileError(f"{source}: world size must be a positive length, got {radius:g}")
    scale = _UNITS[unit]
    present = np.zeros(n_slots, bool)
    centers = np.full((n_slots, 2), np.nan)
    radii = np.full(n_slots, np.nan)
    for i in range(n_slots):
        flag = take(f"record of slot {i}")
        if flag == "0":
            continue
        if flag != "1":
            raise TargetFileError(f"{source}: slot {i} must start with 0 or 1, got {flag!r}")
        C = np.array([take(f"conic of slot {i}", float) for _ in range(9)]).reshape(3, 3)
        tol = 1e-9 * max(1.0, float(np.max(np.abs(C))))
        if (abs(C[0, 0] - 1) > 1e-12 or abs(C[1, 1] - 1) > 1e-12 or abs(C[0, 1]) > 1e-12 or abs(C[1, 0]) > 1e-12
                or abs(C[0, 2] - C[2, 0]) > tol or abs(C[1, 2] - C[2, 1]) > tol):
            raise TargetFileError(f"{source}: slot {i} is not a circle [1 0 -cx; 0 1 -cy; -cx -cy k]")
        cx, cy = -C[0, 2], -C[1, 2]
        rho2 = cx * cx + cy * cy - C[2, 2]
        if not rho2 > 0:
            raise TargetFileError(f"{source}: slot {i} has a circle of non-positive radius")
        present[i] = True
        centers[i] = (cx * scale, cy * scale)
        radii[i] = np.sqrt(rho2) * scale
    if pos != len(tok):
        more = "another descriptor" if tok[pos] == "RUNE_direct" else f"{len(tok) - pos} extra tokens"
        raise TargetFileError(f"{source}: {more} after the {n_slots} slots; import one descriptor per file")
    return DirectDescriptor(name=name, radius=radius * scale, unit=unit, n_slots=n_slots, radius_ratio=ratio,
                            n_layers=layers, gap_factor=gap, max_distance=maxd, idx=idx, present=present,
                            centers=centers, radii=radii)


def read_direct(path: str | Path, margin: float | None = None, tol: float = 1e-4,
                name: str | None = None) -> Target:
    """Read a ``RUNE_direct`` file into a single-tag :class:`Target`.

    Parameters
    ----------
    path : path-like
    margin : float, mm, optional
        Sheet margin, as in :func:`runecal.targets.layout.rune_tag`.
    tol : float, default 1e-4
        Largest accepted distance of a circle (centre and radius) from the nominal geometry,
        as a fraction of R (5 um at R = 50 mm; the reference generator writes 6 significant
        digits, ~1e-5 R).
    name : str, optional
        Target name (default: the descriptor's).

    Returns
    -------
    Target
        The tag on a sheet like ``rune_tag``'s, with the nominal (exact) geometry; the largest
        deviation of the file's circles from it is kept in ``meta["params"]["direct_max_deviation_mm"]``.

    Raises
    ------
    TargetFileError
        Unreadable or malformed file; dots that are not a clean canonical codeword (the
        reference loader refuses any correction); ``IDX`` different from the id of the dots;
        circles off the nominal geometry.
    """
    from ..coding import get_family

    source = str(path)
    try:
        text = Path(path).read_text(encoding="latin-1")
    except FileNotFoundError:
        raise TargetFileError(f"RUNE_direct file not found: {source}") from None
    except OSError as e:
        raise TargetFileError(f"cannot read RUNE_direct file {source}: {e}") from None
    d = parse_direct(text, source)
    fam_name = family_name(d.family)
    fam = get_family(fam_name)
    L = d.n_layers
    flags = d.present.reshape(N_SECTORS, L)
    word = np.array([fam.symbol_from_layers(f) for f in flags], int)
    n_empty = int(np.sum(word < 0))
    if n_empty:
        raise TargetFileError(f"{source}: {n_empty} empty sectors (erasures): not a clean codeword")
    dec = fam.decode(word)
    if not dec:
        raise TargetFileError(f"{source}: the dots do not decode to a {fam_name} codeword")
    if dec.errors or dec.erasures:
        raise TargetFileError(f"{source}: the dots decode only after correcting {dec.errors} errors "
                              f"and {dec.erasures} erasures (a correction is required)")
    tid = int(dec.id)
    if not np.array_equal(np.asarray(fam.codeword(tid)), word):
        raise TargetFileError(f"{source}: the dots are codeword {tid} rotated by {dec.rotation} sectors, "
                              "not its canonical rotation")
    if fam.original_id(tid) != d.idx:
        raise TargetFileError(f"{source}: idx {d.idx} differs from the id of the dots "
                              f"(runecal id {tid}, original id {fam.original_id(tid)})")
    # geometry: every circle at its nominal place (tag-centred, y up)
    layer, sector, xyz, rho = tag_dots(fam_name, word, (0.0, 0.0), d.radius)
    slots = L * sector + layer
    nominal = np.column_stack([xyz[:, 0], -xyz[:, 1]])
    dev = max(float(np.max(np.linalg.norm(d.centers[slots] - nominal, axis=1))),
              float(np.max(np.abs(d.radii[slots] - rho))))
    if dev > tol * d.radius:
        raise TargetFileError(f"{source}: a circle is {dev:.3g} mm off the RUNE geometry for R = {d.radius:g} mm "
                              f"(tolerance {tol * d.radius:.3g} mm)")
    t = rune_tag(fam_name, tid, radius=d.radius, margin=margin, name=name or d.name)
    params = dict(t.meta["params"])
    params.update({"kind": "import-direct", "source": source, "direct_name": d.name, "direct_idx": d.idx,
                   "direct_gap_factor": d.gap_factor, "direct_max_distance": d.max_distance,
                   "direct_max_deviation_mm": dev})
    meta = dict(t.meta, params=params)
    return Target(name=t.name, kind=t.kind, sheet_size=t.sheet_size, tags=t.tags, dot_tag=t.dot_tag,
                  dot_layer=t.dot_layer, dot_sector=t.dot_sector, dot_xyz=t.dot_xyz, dot_radius=t.dot_radius,
                  meta=meta)
