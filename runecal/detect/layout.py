"""Where a tag's slots are, in tag-reference coordinates (stages ``rings``, ``decode_verify``,
``board`` and the overlay drawing).

Tag-reference coordinates are those of a tag scaled so that its outer ring has radius 1, with
the board's handedness (x right, y down the print), centre at the origin and observed sector
position ``j`` at angle ``2 pi j / 43`` counter-clockwise on the print:
``t = r_l (cos theta_j, -sin theta_j)``.
"""

from __future__ import annotations

import numpy as np

from ..targets.model import FAMILIES

__all__ = ["SECTORS", "layer_radii", "slot_coordinates"]

#: Sectors per tag (both families).
SECTORS = 43


def layer_radii(family: str) -> np.ndarray:
    """Ring radii of a family's layers, as fractions of the outer ring radius ``R``.

    Returns
    -------
    (L,) float
        ``(4 + l) / 6`` for RUNE-129 (``l = 0`` innermost), ``[1]`` for RUNE-43.
    """
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {sorted(FAMILIES)}, got {family!r}")
    n_layers = FAMILIES[family][0]
    if n_layers == 1:
        return np.ones(1)
    return (4.0 + np.arange(n_layers)) / (3.0 + n_layers)


def slot_coordinates(family: str) -> np.ndarray:
    """Slot centres in tag-reference coordinates.

    Returns
    -------
    t : (L, 43, 2) float
        ``t[l, j] = r_l (cos theta_j, -sin theta_j)``, ``theta_j = 2 pi j / 43``, with ``r_l``
        from :func:`layer_radii`.
    """
    r = layer_radii(family)
    th = 2 * np.pi * np.arange(SECTORS) / SECTORS
    return r[:, None, None] * np.stack([np.cos(th), -np.sin(th)], axis=-1)[None]
