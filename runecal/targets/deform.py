"""How a printed, mounted sheet differs from its description: ``SheetDeformation``.

A printer does not print at exactly 100 %, and not at the same scale along and across the paper
feed (a laser printer's x and y scales typically differ from 1 by 0.05-0.3 %). Paper taped to a
board, or a foam board, is not flat: it bows by 0.5-3 mm over A4. Both move every dot's centre
away from where ``Target.dot_xyz`` says it is, by far more than a good detector's centre noise
(0.1 % of 297 mm is 0.3 mm, several pixels at arm's length).

The model maps a point's *designed* board coordinates ``(x, y, 0)`` (the description, mm, board
frame of docs/conventions.md) to where the physical point is::

    p = (scale_x * x,  scale_y * y,  h(x, y))

with the height field (mm, along the board's +z, i.e. away from a camera that looks at the
print) a polynomial in the sheet's normalised coordinates

    s = 2 x / W - 1,   t = 2 y / H - 1        (W, H = sheet size, so s, t in [-1, 1])

    h(x, y) = sum over terms (i, j) of  c_ij * s**i * t**j,   2 <= i + j <= order

Terms of degree 0 and 1 (a shift and a tilt of the whole sheet) are left out: a board pose
absorbs them, so no session can tell them apart from the pose. ``bow_x``/``bow_y`` name the
common special case: ``c_20 = -bow_x`` (with the constant that makes h vanish at the edges
dropped, as above), i.e. the sheet's middle column sits ``bow_x`` mm nearer the camera than its
left and right edges. mrcal's ``calobject_warp`` has the same shape (a parabola in x and in y).

The in-plane stretch that bending an inextensible sheet would cause is of second order
(``8 b**2 / (3 L)``: 0.036 mm for a 2 mm bow over 297 mm) and is not modelled.

Symbols: ``K`` points, ``D`` deformation parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SheetDeformation", "height_terms", "FLAT"]


def height_terms(order: int) -> tuple[tuple[int, int], ...]:
    """Monomials ``(i, j)`` (``s**i t**j``) of the height field up to ``order`` (degree >= 2).

    Parameters
    ----------
    order : int
        Highest total degree; 0 or 1 mean a flat sheet (no terms).

    Returns
    -------
    terms : tuple of (int, int)
        Ordered by degree, then by decreasing power of ``s``: order 2 gives
        ``((2, 0), (1, 1), (0, 2))``.
    """
    if not isinstance(order, (int, np.integer)) or order < 0:
        raise ValueError(f"order must be an int >= 0, got {order!r}")
    return tuple((i, d - i) for d in range(2, int(order) + 1) for i in range(d, -1, -1))


@dataclass(frozen=True)
class SheetDeformation:
    """Print scale and non-flatness of one physical sheet (see the module docstring).

    Attributes
    ----------
    sheet_size : (float, float), mm
        ``(W, H)`` of the sheet, which sets the normalisation of the height field.
    scale_x, scale_y : float
        Printed length / designed length along the board's x and y (1.001 = printed 0.1 %
        large).
    height : tuple of ((int, int), float)
        Height-field coefficients ``((i, j), c_ij)`` in mm, ``i + j >= 2``.
    """

    sheet_size: tuple[float, float]
    scale_x: float = 1.0
    scale_y: float = 1.0
    height: tuple[tuple[tuple[int, int], float], ...] = field(default=())

    def __post_init__(self) -> None:
        try:
            W, H = (float(v) for v in self.sheet_size)
        except (TypeError, ValueError):
            raise ValueError(f"sheet_size must be (width, height) in mm, got {self.sheet_size!r}") from None
        if not (np.isfinite(W) and np.isfinite(H) and W > 0 and H > 0):
            raise ValueError(f"sheet_size must be positive and finite, got {self.sheet_size!r}")
        object.__setattr__(self, "sheet_size", (W, H))
        for name in ("scale_x", "scale_y"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and 0.5 < v < 2.0):
                raise ValueError(f"{name} must be a finite scale in (0.5, 2), got {v!r}")
            object.__setattr__(self, name, float(v))
        terms = []
        for item in self.height:
            try:
                (i, j), c = item
                i, j, c = int(i), int(j), float(c)
            except (TypeError, ValueError):
                raise ValueError(f"height terms must be ((i, j), c_mm), got {item!r}") from None
            if i < 0 or j < 0 or i + j < 2 or not np.isfinite(c):
                raise ValueError(f"height term (({i}, {j}), {c}) needs i, j >= 0, i + j >= 2 and a finite c")
            terms.append(((i, j), c))
        if len({t for t, _ in terms}) != len(terms):
            raise ValueError("height terms must not repeat a monomial")
        object.__setattr__(self, "height", tuple(terms))

    @classmethod
    def bowed(cls, sheet_size: tuple[float, float], bow_x: float = 0.0, bow_y: float = 0.0, twist: float = 0.0,
              scale_x: float = 1.0, scale_y: float = 1.0) -> "SheetDeformation":
        """A sheet bowed like paper taped to a board.

        Parameters
        ----------
        bow_x, bow_y : float, mm
            How much nearer the camera (towards -z) the sheet's middle is than its left/right
            (``bow_x``) or top/bottom (``bow_y``) edges: ``h = -bow_x s**2 - bow_y t**2``.
        twist : float, mm
            Saddle: ``h += twist * s * t`` (the corners (1, 1) and (-1, -1) move ``twist`` mm
            away from the camera, the other two towards it).
        """
        terms = [((2, 0), -float(bow_x)), ((1, 1), float(twist)), ((0, 2), -float(bow_y))]
        return cls(sheet_size, scale_x, scale_y, tuple(t for t in terms if t[1] != 0.0))

    @property
    def is_flat(self) -> bool:
        """True when the deformation is the identity."""
        return self.scale_x == 1.0 and self.scale_y == 1.0 and not any(c != 0.0 for _, c in self.height)

    def normalized(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(s, t)`` of designed points ``xy`` ((K, 2) mm, board frame)."""
        xy = np.asarray(xy, float)
        W, H = self.sheet_size
        return 2.0 * xy[..., 0] / W - 1.0, 2.0 * xy[..., 1] / H - 1.0

    def heights(self, xy: np.ndarray) -> np.ndarray:
        """Height ``h`` (mm, along +z of the board) at designed points ``xy`` ((K, 2) mm)."""
        s, t = self.normalized(xy)
        h = np.zeros(np.shape(s))
        for (i, j), c in self.height:
            h += c * s ** i * t ** j
        return h

    def height_gradient(self, xy: np.ndarray) -> np.ndarray:
        """``(dh/dx, dh/dy)`` at designed points ``xy``: (K, 2), mm per mm."""
        s, t = self.normalized(xy)
        W, H = self.sheet_size
        gx = np.zeros(np.shape(s))
        gy = np.zeros(np.shape(s))
        for (i, j), c in self.height:
            if i:
                gx += c * i * s ** (i - 1) * t ** j
            if j:
                gy += c * j * s ** i * t ** (j - 1)
        return np.stack([gx * 2.0 / W, gy * 2.0 / H], axis=-1)

    def apply(self, p_design: np.ndarray) -> np.ndarray:
        """Physical positions of designed board points.

        Parameters
        ----------
        p_design : (K, 3) or (K, 2) float, mm, board frame
            Designed positions (z, if given, must be 0: points on the sheet).

        Returns
        -------
        p : (K, 3) float, mm, board frame
        """
        p_design = np.asarray(p_design, float)
        if p_design.ndim != 2 or p_design.shape[1] not in (2, 3):
            raise ValueError(f"p_design must be (K, 2) or (K, 3), got shape {p_design.shape}")
        xy = p_design[:, :2]
        out = np.empty((len(p_design), 3))
        out[:, 0] = self.scale_x * xy[:, 0]
        out[:, 1] = self.scale_y * xy[:, 1]
        out[:, 2] = self.heights(xy) + (p_design[:, 2] if p_design.shape[1] == 3 else 0.0)
        return out

    def bow_mm(self) -> tuple[float, float]:
        """``(bow_x, bow_y)``: minus the ``s**2`` and ``t**2`` coefficients (mm)."""
        d = dict(self.height)
        return -d.get((2, 0), 0.0), -d.get((0, 2), 0.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``{"sheet_size", "scale_x", "scale_y", "height": [[i, j, c_mm], ...]}``."""
        return {"sheet_size": list(self.sheet_size), "scale_x": self.scale_x, "scale_y": self.scale_y,
                "height": [[i, j, c] for (i, j), c in self.height],
                "model": "p = (scale_x x, scale_y y, sum c_ij s^i t^j), s = 2x/W - 1, t = 2y/H - 1, mm"}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SheetDeformation":
        """Inverse of :meth:`to_dict`; malformed input raises ``ValueError``."""
        if not isinstance(d, dict):
            raise ValueError(f"a deformation must be a JSON object, got {type(d).__name__}")
        try:
            height = tuple(((int(i), int(j)), float(c)) for i, j, c in d.get("height", []))
            return cls(tuple(d["sheet_size"]), float(d.get("scale_x", 1.0)), float(d.get("scale_y", 1.0)), height)
        except (KeyError, TypeError) as e:
            raise ValueError(f"malformed deformation: {e}") from None


#: The identity on an A4 landscape sheet (a placeholder where a size is needed).
FLAT = SheetDeformation((297.0, 210.0))
