"""Detector stage ``focal``: focal length without a camera (Bergamasco et al. 2016, section 2.2).

The principal point is guessed at the image centre. For each of ``n_focal`` focal lengths
(geometrically spaced over ``[f_min, f_max]``) every dot's conic gives two feasible plane normals
(eq. (2)); only at the true focal length do the normals of coplanar dots coincide (the paper's
Fig. 4). Normals are voted into a 2D accumulator on the hemisphere (each dot at most once per
bin); the bin with the most dots wins and the estimate is the median, over the winning dots, of
the focal lengths at which each voted there (Fig. 5).

Nearly circular dots carry no focal information (a fronto-parallel tag looks the same at any
focal length) and are left out; a tag seen almost frontally therefore gives no estimate — which
is harmless, since the focal length then hardly matters for the ring search — and the estimate
is reported as falsy with its reason. The pipeline refines the vote afterwards from the decoded
tags' homographies (:func:`focal_from_homographies`, Zhang's constraints with a known principal
point), which is far more precise whenever the tag is tilted.

Symbols: ``N`` dots, ``F`` focal lengths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..camera import Camera
from .conics import plane_normals

__all__ = ["FocalParams", "FocalEstimate", "estimate_focal", "focal_from_homographies", "pinhole_camera"]


@dataclass(frozen=True)
class FocalParams:
    """Parameters of the focal-length vote (stage ``focal``).

    Attributes
    ----------
    f_min, f_max : float, default 0.3 and 5.0, image widths
        Range of focal lengths tried, as multiples of ``max(width, height)`` (0.3 ~ a 120 deg
        fisheye-free wide angle, 5 ~ a 11 deg telephoto). Widen it for exotic lenses.
    n_focal : int, default 60
        Focal lengths tried (geometric spacing). More gives a finer vote at linear cost.
    bin_deg : float, default 3.0, degrees
        Accumulator bin size (on the hemisphere of normals). Raise it for noisy, tiny dots.
    min_eccentricity : float, default 0.03
        Dots with ``1 - b/a`` below this (tilt below ~14 deg) do not vote.
    min_votes : int, default 6
        Fewest dots in the winning bin for an estimate.
    fallback : float, default 1.2, image widths
        Focal length (multiple of ``max(width, height)``) used when there is no estimate.
    """

    f_min: float = 0.3
    f_max: float = 5.0
    n_focal: int = 60
    bin_deg: float = 3.0
    min_eccentricity: float = 0.03
    min_votes: int = 6
    fallback: float = 1.2

    def __post_init__(self) -> None:
        if not 0 < self.f_min < self.f_max:
            raise ValueError(f"need 0 < f_min < f_max, got {self.f_min}, {self.f_max}")
        if self.n_focal < 2:
            raise ValueError(f"n_focal must be >= 2, got {self.n_focal}")
        if not 0 < self.bin_deg < 45:
            raise ValueError(f"bin_deg must be in (0, 45), got {self.bin_deg}")
        if self.min_votes < 2:
            raise ValueError(f"min_votes must be >= 2, got {self.min_votes}")
        if self.fallback <= 0:
            raise ValueError(f"fallback must be positive, got {self.fallback}")


@dataclass(frozen=True)
class FocalEstimate:
    """Result of the focal vote; falsy (with ``reason``) when there is no estimate.

    Attributes
    ----------
    focal : float, pixels
        Estimated focal length (the vote's; NaN without an estimate).
    principal_point : (2,) float, pixels
        Assumed principal point (image centre, ``((w - 1)/2, (h - 1)/2)``).
    votes : int
        Dots in the winning bin.
    voters : int
        Dots that voted (eccentric enough).
    normal : (3,) float
        Winning plane normal, camera frame (NaN without an estimate).
    spread : float, pixels
        Interquartile range of the winning dots' focal lengths.
    refined : float, pixels
        Focal length refined from the decoded tags' homographies (NaN if not done).
    reason : str
    """

    focal: float
    principal_point: np.ndarray
    votes: int = 0
    voters: int = 0
    normal: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    spread: float = math.nan
    refined: float = math.nan
    reason: str = ""

    def __bool__(self) -> bool:
        return bool(np.isfinite(self.focal))

    @property
    def best(self) -> float:
        """The refined focal length when available, else the vote."""
        return self.refined if np.isfinite(self.refined) else self.focal


def _hemisphere_bins(m: np.ndarray, bin_rad: float, shift: float) -> np.ndarray:
    """Bin ids of unit normals (..., 3), z > 0, on a Lambert equal-area grid."""
    k = np.sqrt(2.0 / (1.0 + np.clip(m[..., 2], -1 + 1e-9, 1)))
    X = k * m[..., 0]
    Y = k * m[..., 1]
    ix = np.floor(X / bin_rad + shift).astype(np.int64)
    iy = np.floor(Y / bin_rad + shift).astype(np.int64)
    return (ix + 4096) * 8192 + (iy + 4096)


def estimate_focal(conic_px: np.ndarray, size, params: FocalParams = FocalParams()) -> FocalEstimate:
    """Vote for the focal length from dot conics (section 2.2).

    Parameters
    ----------
    conic_px : (N, 3, 3) float
        Pixel conics of the dot candidates (distortion ignored).
    size : (int, int)
        Image ``(width, height)``.
    params : FocalParams

    Returns
    -------
    FocalEstimate
    """
    w, h = int(size[0]), int(size[1])
    if w <= 0 or h <= 0:
        raise ValueError(f"size must be positive (width, height), got {size}")
    pp = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    C = np.asarray(conic_px, float).reshape(-1, 3, 3)
    scale = max(w, h)
    # eccentric dots only: 1 - b/a from the conic's 2x2 part
    with np.errstate(all="ignore"):
        ev = np.linalg.eigvalsh(C[:, :2, :2])
        ratio = np.sqrt(np.abs(ev[:, 0] / ev[:, 1]))  # b/a (eigenvalues ~ 1/a^2, 1/b^2)
        ratio = np.minimum(ratio, 1 / ratio)
    voters = np.flatnonzero(np.isfinite(ratio) & (1 - ratio >= params.min_eccentricity))
    if len(voters) < params.min_votes:
        return FocalEstimate(focal=math.nan, principal_point=pp, voters=len(voters),
                             reason=f"only {len(voters)} eccentric dots (tag too frontal?)")
    C = C[voters]
    fs = scale * np.geomspace(params.f_min, params.f_max, params.n_focal)
    N, F = len(C), len(fs)
    # eq. (1): Q = K^T C K with K = [[f, 0, cx], [0, f, cy], [0, 0, 1]], all f at once
    # K^T C K in closed form: (C K) has columns f c0, f c1, cx c0 + cy c1 + c2, and K^T acts on
    # the rows the same way (C symmetric)
    f_ = fs[:, None, None]
    c0, c1, c2 = C[None, :, :, 0], C[None, :, :, 1], C[None, :, :, 2]  # (1, N, 3) columns
    CK = np.stack([f_ * c0, f_ * c1, np.broadcast_to(pp[0] * c0 + pp[1] * c1 + c2, (F, N, 3))], -1)  # (F, N, 3, 3)
    r0, r1, r2 = CK[:, :, 0, :], CK[:, :, 1, :], CK[:, :, 2, :]
    Q = np.stack([f_ * r0, f_ * r1, pp[0] * r0 + pp[1] * r1 + r2], -2).reshape(-1, 3, 3)
    Q /= np.linalg.norm(Q.reshape(-1, 9), axis=1)[:, None, None]
    m, ok = plane_normals(Q)  # (F*N, 2, 3)
    m = m.reshape(F, N, 2, 3)
    ok = ok.reshape(F, N)
    fi = np.broadcast_to(np.arange(F)[:, None, None], (F, N, 2))
    di = np.broadcast_to(np.arange(N)[None, :, None], (F, N, 2))
    good = np.broadcast_to(ok[:, :, None], (F, N, 2))
    bin_rad = math.radians(params.bin_deg)
    best = None
    for shift in (0.0, 0.5):  # two staggered grids: a cluster on a bin edge still wins once
        b = _hemisphere_bins(m, bin_rad, shift)[good]
        d = di[good]
        f = fi[good]
        mflat_s = m[good]
        # each dot votes at most once per bin
        key = np.unique(b * N + d)
        bins, counts = np.unique(key // N, return_counts=True)
        j = int(np.argmax(counts))
        if best is None or counts[j] > best[1]:
            best = (bins[j], counts[j], b, d, f, mflat_s)
    bin_id, count, b, d, f, mflat = best
    if count < params.min_votes:
        return FocalEstimate(focal=math.nan, principal_point=pp, votes=int(count), voters=N,
                             reason=f"winning bin has only {count} dots")
    sel = b == bin_id
    d_sel, f_sel = d[sel], f[sel]
    # per dot: median focal index among its votes in the bin; then the median over dots
    # (grouped: sort by dot, then focal; the median of each run, as np.median takes it)
    vals = fs[f_sel]
    order = np.lexsort((vals, d_sel))
    ds, vs = d_sel[order], vals[order]
    starts = np.flatnonzero(np.r_[True, ds[1:] != ds[:-1]])
    cnt = np.diff(np.r_[starts, len(ds)])
    per_dot = 0.5 * (vs[starts + (cnt - 1) // 2] + vs[starts + cnt // 2])
    focal = float(np.median(per_dot))
    q1, q3 = np.percentile(per_dot, [25, 75])
    normal = mflat[sel].mean(0)
    normal = normal / np.linalg.norm(normal)
    return FocalEstimate(focal=focal, principal_point=pp, votes=int(count), voters=N, normal=normal,
                         spread=float(q3 - q1))


def focal_from_homographies(H: list, principal_point, min_tilt_deg: float = 8.0) -> float:
    """Focal length from board -> undistorted-pixel homographies with a known principal point.

    With the image centred on the principal point and square pixels, the image of the absolute
    conic is ``w = diag(1, 1, f^2)`` up to scale; each homography ``[h1 h2 h3]`` gives Zhang's two
    linear constraints in ``1/f^2``: ``h1^T w h2 = 0`` and ``h1^T w h1 = h2^T w h2``.

    Parameters
    ----------
    H : list of (3, 3) float
        Homographies board (mm) -> pixels.
    principal_point : (2,) float, pixels
    min_tilt_deg : float, degrees
        Homographies of views tilted less than this are ignored (they do not constrain f).

    Returns
    -------
    float, pixels; NaN when no view constrains the focal length.
    """
    cx, cy = np.asarray(principal_point, float)
    T = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
    a, b = [], []
    for Hk in H:
        M = T @ np.asarray(Hk, float)
        M = M / np.linalg.norm(M[:, :2])
        h1, h2 = M[:, 0], M[:, 1]
        # (h1x h2x + h1y h2y) / f^2 + h1z h2z = 0
        a.append(h1[0] * h2[0] + h1[1] * h2[1])
        b.append(h1[2] * h2[2])
        # (|h1xy|^2 - |h2xy|^2) / f^2 + h1z^2 - h2z^2 = 0
        a.append(h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2)
        b.append(h1[2] ** 2 - h2[2] ** 2)
    a = np.asarray(a)
    b = np.asarray(b)
    if not len(a):
        return math.nan
    # least squares for w = 1/f^2:  a w = -b
    den = float(a @ a)
    if den <= 0:
        return math.nan
    winv = -float(a @ b) / den
    if not winv > 0:
        return math.nan
    f = 1.0 / math.sqrt(winv)
    # tilt check: with this f, the plane normal's angle to the optical axis
    tilts = []
    for Hk in H:
        M = np.diag([1 / f, 1 / f, 1.0]) @ T @ np.asarray(Hk, float)
        r1 = M[:, 0] / np.linalg.norm(M[:, 0])
        r2 = M[:, 1] / np.linalg.norm(M[:, 1])
        n = np.cross(r1, r2)
        tilts.append(math.degrees(math.acos(min(1.0, abs(n[2]) / np.linalg.norm(n)))))
    if max(tilts) < min_tilt_deg:
        return math.nan
    return f


def pinhole_camera(focal: float, size) -> Camera:
    """The camera of a focal length alone: pinhole, no distortion, principal point at the image
    centre ``((w - 1) / 2, (h - 1) / 2)``.

    Parameters
    ----------
    focal : float, pixels
    size : (int, int)
        ``(width, height)``, pixels.
    """
    w, h = size
    K = np.array([[focal, 0, (w - 1) / 2.0], [0, focal, (h - 1) / 2.0], [0, 0, 1]])
    return Camera(K=K, dist=np.zeros(0), size=(w, h), name="estimated")
