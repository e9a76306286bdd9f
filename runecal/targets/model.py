"""The target description every runecal command reads: ``Target`` and its JSON form.

A target is a printed sheet (board frame: origin at the sheet's top-left corner, x right, y down
the sheet, z into it; mm; see docs/conventions.md) carrying either RUNE tags (filled black dots)
or a chessboard (black squares). Stages exchange it as this frozen dataclass of arrays.

Symbols: ``T`` tags, ``K`` dots, ``M`` chessboard corners, ``S`` black squares.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import TargetFileError

__all__ = ["FAMILIES", "TagPlacement", "Target", "read_target", "write_target", "target_from_dict"]

#: RUNE families: name -> (layers, symbols per sector alphabet q)
FAMILIES = {"rune43": (1, 2), "rune129": (3, 7)}

#: Ratio ring radius / dot radius of the original generator (the paper's 1/kappa).
RING_TO_DOT = 17.8


@dataclass(frozen=True)
class TagPlacement:
    """One RUNE tag on the sheet.

    Attributes
    ----------
    family : str
        ``"rune43"`` or ``"rune129"``.
    id : int
        runecal id: full message index of the canonically rotated codeword.
    center : (2,) float, mm, board frame
    radius : float, mm
        Radius ``R`` of the outer ring of dot centres.
    codeword : (43,) int
        Symbols as printed, sector 0 first (canonical rotation): RUNE-43 in {0, 1},
        RUNE-129 in Z_7.
    """

    family: str
    id: int
    center: np.ndarray
    radius: float
    codeword: np.ndarray

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"family must be one of {sorted(FAMILIES)}, got {self.family!r}")
        object.__setattr__(self, "center", np.asarray(self.center, float).reshape(2))
        object.__setattr__(self, "codeword", np.asarray(self.codeword, int).reshape(43))
        object.__setattr__(self, "radius", float(self.radius))
        object.__setattr__(self, "id", int(self.id))


@dataclass(frozen=True)
class Target:
    """A printable calibration target.

    Attributes
    ----------
    name : str
    kind : str
        ``"rune"`` or ``"chessboard"``.
    sheet_size : (float, float), mm
        Sheet ``(width, height)``; the board frame's origin is its top-left corner.
    tags : tuple of TagPlacement, length T (empty for a chessboard)
    dot_tag : (K,) int
        Index into ``tags`` of each dot.
    dot_layer : (K,) int
        Layer 0 (innermost) .. 2; always 0 for RUNE-43.
    dot_sector : (K,) int
        Sector 0..42.
    dot_xyz : (K, 3) float, mm, board frame
        Dot centres (z = 0).
    dot_radius : (K,) float, mm
    corner_xyz : (M, 3) float, mm, board frame
        Chessboard inner corners, row-major (OpenCV's order: along x first).
    corners_shape : (int, int)
        Inner corners ``(columns, rows)`` (OpenCV ``patternSize``); (0, 0) for RUNE.
    square : float, mm
        Chessboard square size (0 for RUNE).
    squares : (S, 4, 2) float, mm, board frame
        Black squares to print (corner polygons, counter-clockwise on the print).
    meta : dict
        Provenance (runecal version, command, parameters).
    """

    name: str
    kind: str
    sheet_size: tuple[float, float]
    tags: tuple[TagPlacement, ...] = ()
    dot_tag: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    dot_layer: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    dot_sector: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    dot_xyz: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    dot_radius: np.ndarray = field(default_factory=lambda: np.zeros(0))
    corner_xyz: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    corners_shape: tuple[int, int] = (0, 0)
    square: float = 0.0
    squares: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 2)))
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in ("rune", "chessboard"):
            raise ValueError(f"kind must be 'rune' or 'chessboard', got {self.kind!r}")
        conv = {
            "dot_tag": (int, (-1,)), "dot_layer": (int, (-1,)), "dot_sector": (int, (-1,)),
            "dot_xyz": (float, (-1, 3)), "dot_radius": (float, (-1,)),
            "corner_xyz": (float, (-1, 3)), "squares": (float, (-1, 4, 2)),
        }
        for name, (dt, shape) in conv.items():
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=dt).reshape(shape))
        K = len(self.dot_xyz)
        for name in ("dot_tag", "dot_layer", "dot_sector", "dot_radius"):
            if len(getattr(self, name)) != K:
                raise ValueError(f"{name} has {len(getattr(self, name))} entries, dot_xyz has {K}")
        object.__setattr__(self, "tags", tuple(self.tags))
        object.__setattr__(self, "sheet_size", (float(self.sheet_size[0]), float(self.sheet_size[1])))
        object.__setattr__(self, "corners_shape", (int(self.corners_shape[0]), int(self.corners_shape[1])))
        if K and (self.dot_tag.min() < 0 or self.dot_tag.max() >= len(self.tags)):
            raise ValueError("dot_tag refers to a tag that does not exist")

    @property
    def family(self) -> str | None:
        """The RUNE family when all tags share one, else None (chessboards: None)."""
        fams = {t.family for t in self.tags}
        return fams.pop() if len(fams) == 1 else None

    @property
    def points(self) -> np.ndarray:
        """(K, 3) or (M, 3) float, mm: the calibration points (dots or corners)."""
        return self.dot_xyz if self.kind == "rune" else self.corner_xyz

    def tag_index(self, family: str, tag_id: int) -> int | None:
        """Index in ``tags`` of the tag with this family and id, or None."""
        for i, t in enumerate(self.tags):
            if t.family == family and t.id == int(tag_id):
                return i
        return None

    def dot_index(self, tag: int, layer: int, sector: int) -> int | None:
        """Index of the dot of tag index ``tag`` at (layer, sector), or None if that slot is empty."""
        m = np.flatnonzero((self.dot_tag == tag) & (self.dot_layer == layer) & (self.dot_sector == sector))
        return int(m[0]) if len(m) else None

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (see ``docs/targets.md``)."""
        from .. import __version__

        d: dict[str, Any] = {
            "runecal": __version__,
            "format": "runecal-target-1",
            "name": self.name,
            "kind": self.kind,
            "units": "mm",
            "frame": "board: origin top-left of sheet, x right, y down the sheet, z into the sheet",
            "sheet_size": list(self.sheet_size),
        }
        if self.kind == "rune":
            d["family"] = self.family
            d["tags"] = [{"family": t.family, "id": t.id, "center": t.center.tolist(), "radius": t.radius,
                          "codeword": t.codeword.tolist()} for t in self.tags]
            d["dots"] = [{"tag": int(self.tags[k].id), "tag_index": int(k), "layer": int(l), "sector": int(s),
                          "xyz": [float(v) for v in p], "radius": float(r)}
                         for k, l, s, p, r in zip(self.dot_tag, self.dot_layer, self.dot_sector,
                                                  self.dot_xyz, self.dot_radius)]
        else:
            d["corners_shape"] = list(self.corners_shape)
            d["square"] = self.square
            d["corners"] = [[float(v) for v in p] for p in self.corner_xyz]
            d["squares"] = self.squares.tolist()
        d["meta"] = self.meta
        return d


def target_from_dict(d: dict[str, Any], source: str = "target") -> Target:
    """Build a :class:`Target` from its JSON form, raising TargetFileError if malformed."""
    try:
        kind = d["kind"]
        if kind == "rune":
            tags = tuple(TagPlacement(family=t["family"], id=t["id"], center=t["center"], radius=t["radius"],
                                      codeword=t["codeword"]) for t in d["tags"])
            dots = d["dots"]
            return Target(
                name=d.get("name", ""), kind=kind, sheet_size=tuple(d["sheet_size"]), tags=tags,
                dot_tag=[x["tag_index"] for x in dots], dot_layer=[x["layer"] for x in dots],
                dot_sector=[x["sector"] for x in dots], dot_xyz=[x["xyz"] for x in dots],
                dot_radius=[x["radius"] for x in dots], meta=d.get("meta", {}))
        if kind == "chessboard":
            return Target(name=d.get("name", ""), kind=kind, sheet_size=tuple(d["sheet_size"]),
                          corner_xyz=d["corners"], corners_shape=tuple(d["corners_shape"]),
                          square=float(d["square"]), squares=np.asarray(d["squares"], float).reshape(-1, 4, 2),
                          meta=d.get("meta", {}))
        raise TargetFileError(f"{source}: unknown target kind {kind!r}")
    except TargetFileError:
        raise
    except (KeyError, TypeError, ValueError) as e:
        raise TargetFileError(f"{source}: malformed target description ({type(e).__name__}: {e})") from None


def read_target(path: str | Path, validate: bool = True) -> Target:
    """Read a target JSON file written by ``runecal target``.

    Parameters
    ----------
    path : path-like
    validate : bool, default True
        Refuse a target no command can use (:func:`runecal.targets.check.validate_target`:
        non-finite or non-positive sizes, radii and coordinates, duplicate tag ids, layers,
        sectors or symbols out of range), the first checks of ``runecal target check``. Every
        command reads targets this way; ``target check`` itself reads with False and lists
        every problem.

    Raises
    ------
    TargetFileError
        Missing, not JSON, malformed, or (``validate``) not a usable target; one line naming
        the first problem.
    """
    from ..fileio import read_json

    d = read_json(path, what="target file")
    if not isinstance(d, dict):
        raise TargetFileError(f"{path}: a target file holds a JSON object")
    target = target_from_dict(d, source=str(path))
    if validate:
        from .check import validate_target

        why = validate_target(target)
        if why:
            raise TargetFileError(f"{path}: not a usable target: {why} (`runecal target check {path} --json-only` "
                                  "lists every problem)")
    return target


def write_target(path: str | Path, target: Target) -> None:
    """Write ``target`` as JSON (atomically)."""
    from ..fileio import write_json

    write_json(path, target.to_dict())
