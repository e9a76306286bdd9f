"""Small stand-in targets for the renderer's tests and examples.

``runecal.targets.layout`` (rune_tag, rune_board, chessboard) is the real generator; these
helpers build geometrically equivalent :class:`~runecal.targets.model.Target` objects directly
from the dataclass so the renderer can be tested on its own. Their codewords are *not* valid
code words (random dot patterns): use them for geometry, not for decoding.

Geometry (docs/conventions.md): a tag of radius R has rings of dot centres at ``R (4 + l) / 6``
(l = 0..2; RUNE-43 has its single ring at R), dot radius ``ring / RING_TO_DOT``, sector s at
``theta = 2 pi s / 43`` counter-clockwise on the print, so its centre is
``(cx + r cos theta, cy - r sin theta)`` (y down the sheet).
"""

from __future__ import annotations

import numpy as np

from ..targets.model import RING_TO_DOT, TagPlacement, Target

__all__ = ["random_rune_target", "simple_chessboard", "dots_target"]


def random_rune_target(rng: np.random.Generator, family: str = "rune129", centers=((105.0, 148.5),),
                       radius: float = 60.0, sheet=(210.0, 297.0), name: str = "synthetic-rune") -> Target:
    """RUNE tags with random dot patterns at ``centers`` (mm), outer ring radius ``radius`` mm."""
    tags, d_tag, d_layer, d_sector, d_xyz, d_rad = [], [], [], [], [], []
    for ti, c in enumerate(centers):
        if family == "rune43":
            code = rng.integers(0, 2, 43)
            code[0] = 1
            patterns = [[int(b)] for b in code]
            radii = [radius]
        elif family == "rune129":
            code = rng.integers(0, 7, 43)
            patterns = [[(int(s) + 1) >> lay & 1 for lay in range(3)] for s in code]
            radii = [radius * (4 + lay) / 6 for lay in range(3)]
        else:
            raise ValueError(f"family must be 'rune43' or 'rune129', got {family!r}")
        tags.append(TagPlacement(family=family, id=ti, center=np.asarray(c, float), radius=radius, codeword=code))
        for s in range(43):
            th = 2 * np.pi * s / 43
            for lay, present in enumerate(patterns[s]):
                if not present:
                    continue
                r = radii[lay]
                d_tag.append(ti)
                d_layer.append(lay)
                d_sector.append(s)
                d_xyz.append([c[0] + r * np.cos(th), c[1] - r * np.sin(th), 0.0])
                d_rad.append(r / RING_TO_DOT)
    return Target(name=name, kind="rune", sheet_size=sheet, tags=tuple(tags), dot_tag=d_tag, dot_layer=d_layer,
                  dot_sector=d_sector, dot_xyz=d_xyz, dot_radius=d_rad)


def dots_target(centers, radii, sheet=(100.0, 80.0), name: str = "dots") -> Target:
    """Isolated dots (one pseudo-tag) at ``centers (K, 2)`` mm with ``radii (K,)`` mm."""
    c = np.asarray(centers, float).reshape(-1, 2)
    tag = TagPlacement(family="rune43", id=0, center=c.mean(axis=0), radius=1.0, codeword=np.ones(43, int))
    K = len(c)
    return Target(name=name, kind="rune", sheet_size=sheet, tags=(tag,), dot_tag=np.zeros(K, int),
                  dot_layer=np.zeros(K, int), dot_sector=np.arange(K) % 43,
                  dot_xyz=np.column_stack([c, np.zeros(K)]), dot_radius=np.broadcast_to(radii, (K,)))


def simple_chessboard(inner=(9, 6), square: float = 25.0, margin: float = 20.0, name: str = "chessboard") -> Target:
    """A chessboard with ``inner = (cols, rows)`` inner corners, squares of ``square`` mm."""
    nx, ny = inner
    sq = []
    for j in range(ny + 1):
        for i in range(nx + 1):
            if (i + j) % 2 == 0:
                x0, y0 = margin + i * square, margin + j * square
                sq.append([[x0, y0], [x0 + square, y0], [x0 + square, y0 + square], [x0, y0 + square]])
    corners = [[margin + (i + 1) * square, margin + (j + 1) * square, 0.0] for j in range(ny) for i in range(nx)]
    sheet = (2 * margin + (nx + 1) * square, 2 * margin + (ny + 1) * square)
    return Target(name=name, kind="chessboard", sheet_size=sheet, corner_xyz=corners, corners_shape=(nx, ny),
                  square=square, squares=np.asarray(sq, float))
