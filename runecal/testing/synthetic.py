"""Synthetic dot observations with known truth, without images (tests, benchmarks, the loop's hook).

- :func:`planar_dot_grid`: a sheet of circular dots (stand-in for a RUNE board).
- :func:`sample_views`: board poses that fill a camera's image at varied tilts.
- :func:`ellipse_centre_observations`: what a conic-fitting detector reports for each dot: the
  centre of the ellipse fitted to the *distorted* image of the dot's outline. Under
  perspective this is not the projected circle centre (perspective bias), and under
  distortion the outline is not even a conic (the paper, end of section 3.2).
- :class:`SyntheticRelocalizer`: the stage-3 hook done on the same geometry: undistort the
  outline with the current model, fit the (true) conic, move the conic centre to the image of
  the circle centre using the current pose, distort back.

Symbols: ``P`` dots, ``V`` views, ``S`` outline samples per dot.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import Camera, R_from_r, distort_normalized, transform_points
from ..observations import Observations
from ..render.poses import look_at_pose

__all__ = ["planar_dot_grid", "sample_views", "circle_image_centres", "ellipse_centre_observations",
           "SyntheticRelocalizer"]


def planar_dot_grid(sheet: tuple[float, float] = (297.0, 210.0), spacing: float = 12.0,
                    radius: float = 2.5, margin: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    """Dots on a regular grid on a sheet.

    Returns
    -------
    points : (P, 3) float, mm, board frame (z = 0)
    radii : (P,) float, mm
    """
    xs = np.arange(margin, sheet[0] - margin + 1e-9, spacing)
    ys = np.arange(margin, sheet[1] - margin + 1e-9, spacing)
    gx, gy = np.meshgrid(xs, ys)
    p = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    return p, np.full(len(p), float(radius))


def sample_views(camera: Camera, sheet: tuple[float, float], n: int, rng: np.random.Generator,
                 tilt_deg: tuple[float, float] = (10.0, 50.0), fill: tuple[float, float] = (0.5, 0.9)) -> np.ndarray:
    """Board poses ``rt_cam_board`` (n, 6) that put the sheet in view at varied tilts and places.

    Parameters
    ----------
    camera : Camera
    sheet : (float, float), mm
        Sheet (width, height); the board frame's origin is its top-left corner.
    n : int
    rng : numpy.random.Generator
    tilt_deg : (float, float), degrees
        Range of the angle between the optical axis and the board normal.
    fill : (float, float)
        Range of the fraction of the image width the sheet spans (before tilt).
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    w, h = camera.size
    centre = np.array([sheet[0] / 2, sheet[1] / 2])
    out = []
    while len(out) < n:
        tilt = np.radians(rng.uniform(*tilt_deg))
        az = rng.uniform(0, 2 * np.pi)
        roll = rng.uniform(-0.5, 0.5)
        z = camera.fx * sheet[0] / (rng.uniform(*fill) * w)
        # aim the sheet centre at a random place of the image (inside the central 60 %)
        u = rng.uniform(0.2 * w, 0.8 * w)
        v = rng.uniform(0.2 * h, 0.8 * h)
        xy = camera.unproject(np.array([[u, v]]))[0]
        rt = look_at_pose(np.array([xy[0] * z, xy[1] * z, z]), centre, tilt, az, roll)
        corners = np.array([[0, 0, 0], [sheet[0], 0, 0], [0, sheet[1], 0], [sheet[0], sheet[1], 0]])
        if np.all(transform_points(rt, corners)[:, 2] > 0.2 * z):
            out.append(rt)
    return np.array(out)


def circle_image_centres(K: np.ndarray, rt_cam_board: np.ndarray, centres: np.ndarray, radii: np.ndarray):
    """Centres of the exact pinhole images (ellipses) of board circles and of their centres.

    Parameters
    ----------
    K : (3, 3) float
    rt_cam_board : (6,) float
    centres : (P, 3) float, mm, board frame (z = 0)
    radii : (P,) float, mm

    Returns
    -------
    ellipse_centre : (P, 2) float, pixels (undistorted)
        Centre of the conic ``C = H^-T C_b H^-1`` with ``H = K [r1 r2 t]``.
    centre_image : (P, 2) float, pixels (undistorted)
        Image of the circle's centre: the point the detector should report.
    """
    Rt = R_from_r(rt_cam_board[:3])
    H = K @ np.c_[Rt[:, 0], Rt[:, 1], rt_cam_board[3:6]]
    Hi = np.linalg.inv(H)
    cx, cy = centres[:, 0], centres[:, 1]
    Cb = np.zeros((len(centres), 3, 3))
    Cb[:, 0, 0] = Cb[:, 1, 1] = 1.0
    Cb[:, 0, 2] = Cb[:, 2, 0] = -cx
    Cb[:, 1, 2] = Cb[:, 2, 1] = -cy
    Cb[:, 2, 2] = cx ** 2 + cy ** 2 - radii ** 2
    C = Hi.T[None] @ Cb @ Hi[None]
    e = -np.linalg.solve(C[:, :2, :2], C[:, :2, 2:3])[..., 0]
    ph = np.c_[cx, cy, np.ones(len(cx))] @ H.T
    return e, ph[:, :2] / ph[:, 2:3]


def _outlines(camera: Camera, rt: np.ndarray, centres: np.ndarray, radii: np.ndarray, S: int) -> np.ndarray:
    """(P, S, 2) pixels: the distorted image of each dot's outline."""
    th = np.linspace(0, 2 * np.pi, S, endpoint=False)
    ring = np.stack([np.cos(th), np.sin(th), np.zeros(S)], axis=-1)
    pts = centres[:, None, :] + radii[:, None, None] * ring[None]
    return camera.project_board(rt, pts.reshape(-1, 3)).reshape(len(centres), S, 2)


def _fit_conic_centres(q: np.ndarray) -> np.ndarray:
    """(P, S, 2) outline samples -> (P, 2) centres of the least-squares conics (normalised)."""
    m = q.mean(axis=1, keepdims=True)
    s = np.sqrt(((q - m) ** 2).sum(-1).mean(-1))[:, None, None]
    x = (q - m) / s
    X, Y = x[..., 0], x[..., 1]
    D = np.stack([X * X, X * Y, Y * Y, X, Y, np.ones_like(X)], axis=-1)
    _, _, Vt = np.linalg.svd(D, full_matrices=False)
    a, b, c, d, e, _ = np.moveaxis(Vt[:, -1], -1, 0)
    den = 4 * a * c - b * b
    u0 = (b * e - 2 * c * d) / den
    v0 = (b * d - 2 * a * e) / den
    return np.c_[u0, v0] * s[:, 0] + m[:, 0]


def _in_image(q: np.ndarray, size, margin: float) -> np.ndarray:
    w, h = size
    return np.all(np.isfinite(q), axis=-1) & (q[..., 0] > margin - 0.5) & (q[..., 0] < w - 0.5 - margin) & \
        (q[..., 1] > margin - 0.5) & (q[..., 1] < h - 0.5 - margin)


def ellipse_centre_observations(camera: Camera, points: np.ndarray, radii: np.ndarray, rt_cam_board: np.ndarray,
                                sigma_px: float, rng: np.random.Generator, samples: int = 48,
                                margin_px: float = 3.0) -> tuple[Observations, list[np.ndarray]]:
    """What a conic-fitting detector reports: biased ellipse centres of the distorted dots, plus noise.

    Parameters
    ----------
    camera : Camera
        The true camera.
    points : (P, 3) float, mm; radii : (P,) float, mm
    rt_cam_board : (V, 6) float
    sigma_px : float, pixels
        Centre noise per coordinate (drawn once per dot and view).
    rng : numpy.random.Generator
    samples : int
        Outline samples per dot.
    margin_px : float
        Dots whose whole outline is not this far inside the image are not seen.

    Returns
    -------
    observations : Observations
    noise : list of V (N_i, 2) float, pixels
        The noise added (re-used by :class:`SyntheticRelocalizer`, like a fixed image).
    """
    pi, qs, noise, rad = [], [], [], []
    for rt in np.asarray(rt_cam_board, float).reshape(-1, 6):
        out = _outlines(camera, rt, points, radii, samples)
        ok = np.all(_in_image(out, camera.size, margin_px), axis=1)
        idx = np.flatnonzero(ok)
        c = _fit_conic_centres(out[idx]) if len(idx) else np.zeros((0, 2))
        n = rng.normal(0.0, sigma_px, c.shape)
        pi.append(idx)
        qs.append(c + n)
        noise.append(n)
        rad.append(np.sqrt(np.ptp(out[idx], axis=1).prod(axis=1)) / 2 if len(idx) else np.zeros(0))
    obs = Observations(point_index=tuple(pi), q=tuple(qs), image_size=camera.size,
                       q_ellipse=tuple(qs), dot_radius_px=tuple(rad))
    return obs, noise


@dataclass
class SyntheticRelocalizer:
    """Stage-3 hook on synthetic geometry (no image): re-localise with the current model.

    For each dot seen in the initial observations: undistort its true (distorted) outline with
    the current camera, fit the conic (a true conic when the model is right), replace its
    centre by the image of the circle centre predicted by the current pose and camera matrix
    (removing the perspective bias), distort back with the current model, add the same noise
    as the initial observation.

    Attributes
    ----------
    camera_true : Camera
    points : (P, 3) float, mm; radii : (P,) float, mm
    rt_true : (V, 6) float
    initial : Observations
        Which dots each view sees.
    noise : list of V (N_i, 2) float, pixels
    samples : int
    calls : int
        Number of times the hook ran.
    """

    camera_true: Camera
    points: np.ndarray
    radii: np.ndarray
    rt_true: np.ndarray
    initial: Observations
    noise: list
    samples: int = 48
    calls: int = field(default=0)

    def __call__(self, camera: Camera, rt_cam_board: np.ndarray) -> Observations:
        self.calls += 1
        qs = []
        for v in range(self.initial.n_views):
            idx = self.initial.point_index[v]
            if not np.all(np.isfinite(rt_cam_board[v])) or len(idx) == 0:
                qs.append(self.initial.q[v])
                continue
            out = _outlines(self.camera_true, self.rt_true[v], self.points[idx], self.radii[idx], self.samples)
            und = camera.undistort_pixels(out.reshape(-1, 2)).reshape(out.shape)
            e_meas = _fit_conic_centres(und)
            e_model, c_model = circle_image_centres(camera.K, rt_cam_board[v], self.points[idx], self.radii[idx])
            c_und = e_meas - (e_model - c_model)
            q = camera.normalized_to_pixel(_distort(camera, c_und))
            qs.append(q + self.noise[v])
        return self.initial.with_q(qs)


def _distort(camera: Camera, q_und: np.ndarray) -> np.ndarray:
    Kinv = np.linalg.inv(camera.K)
    xy = np.c_[q_und, np.ones(len(q_und))] @ Kinv.T
    return distort_normalized(xy[:, :2] / xy[:, 2:3], camera.dist)
