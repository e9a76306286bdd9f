"""Camera models (pinhole + OpenCV distortion) and the one camera-file reader/writer.

Conventions (docs/conventions.md): pixel (0, 0) is the centre of the top-left pixel; the camera
frame has x right, y down, z forward; distortion coefficients in OpenCV order
``k1 k2 p1 p2 k3 [k4 k5 k6 [s1 s2 s3 s4]]``.

Symbols used in shapes: ``N`` points, ``D`` distortion coefficients (0, 4, 5, 8 or 12).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import CameraFileError

__all__ = [
    "Camera",
    "LENS_MODELS",
    "distortion_coefficients_12",
    "UNDISTORT_ITERATIONS",
    "UNDISTORT_TOL",
    "distort_normalized",
    "undistort_normalized",
    "Rt_from_rt",
    "rt_from_Rt",
    "R_from_r",
    "r_from_R",
    "compose_rt",
    "invert_rt",
    "transform_points",
    "read_camera",
    "validate_camera",
    "filestorage_extras",
    "write_camera",
    "builtin_camera",
]

#: Lens model name -> number of OpenCV distortion coefficients.
LENS_MODELS = {"pinhole": 0, "opencv4": 4, "opencv5": 5, "opencv8": 8, "opencv12": 12}


def distortion_coefficients_12(dist) -> np.ndarray:
    """The full 12-term OpenCV distortion vector of any lens model.

    The compiled kernels and the numpy reference of the lens model take all twelve
    coefficients ``k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4``; a shorter model's absent terms are 0.

    Parameters
    ----------
    dist : (D,) array_like of float
        OpenCV distortion coefficients, D <= 12 (``Camera.dist``), any shape with D elements.

    Returns
    -------
    (12,) float64 ndarray, C-contiguous
        A new array: ``dist`` followed by zeros.
    """
    dist = np.asarray(dist, float).ravel()
    d = np.zeros(12)
    d[: len(dist)] = dist
    return d


def distort_normalized(xy: np.ndarray, dist: np.ndarray, jacobian: bool = False):
    """Apply OpenCV distortion to normalized image coordinates.

    Parameters
    ----------
    xy : (N, 2) float
        Undistorted normalized coordinates ``(X/Z, Y/Z)``.
    dist : (D,) float
        OpenCV distortion coefficients, D in {0, 4, 5, 8, 12}.
    jacobian : bool
        Also return ``d(xy_distorted)/d(xy)``.

    Returns
    -------
    xy_d : (N, 2) float
        Distorted normalized coordinates.
    J : (N, 2, 2) float, only if ``jacobian``
        ``J[n, i, j] = d xy_d[n, i] / d xy[n, j]``.
    """
    xy = np.asarray(xy, dtype=float)
    d12 = distortion_coefficients_12(dist)
    fn = _distort_lib() if xy.shape[-1:] == (2,) else None
    if fn is not None:
        # compiled, the same formulas in the same order (tests/test_camera.py: equal to numpy);
        # ~10x less call overhead on the detector's 100-1000-point calls
        import ctypes

        dp = ctypes.POINTER(ctypes.c_double)
        flat = np.ascontiguousarray(xy.reshape(-1, 2))
        out = np.empty_like(flat)
        J = np.empty((len(flat), 2, 2)) if jacobian else None
        fn(len(flat), flat.ctypes.data_as(dp), d12.ctypes.data_as(dp), out.ctypes.data_as(dp),
           J.ctypes.data_as(dp) if jacobian else None)
        out = out.reshape(xy.shape)
        return (out, J.reshape(xy.shape[:-1] + (2, 2))) if jacobian else out
    return _distort_numpy(xy, d12, jacobian)


def _distort_lib():
    """The compiled distortion (``runecal_distort`` in ``runecal/_native/_camera.c``) or None
    (not built, or ``RUNECAL_NATIVE=0``)."""
    import ctypes

    from ._native.loader import CAMERA

    dp = ctypes.POINTER(ctypes.c_double)
    return CAMERA.function("runecal_distort", [ctypes.c_int64, dp, dp, dp, dp])


def _distort_numpy(xy: np.ndarray, d12: np.ndarray, jacobian: bool):
    """numpy implementation of :func:`distort_normalized` (the reference; ``d12`` padded)."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d12
    x = xy[..., 0]
    y = xy[..., 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    num = 1 + k1 * r2 + k2 * r4 + k3 * r6
    den = 1 + k4 * r2 + k5 * r4 + k6 * r6
    rad = num / den
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
    out = np.stack([xd, yd], axis=-1)
    if not jacobian:
        return out
    dnum = k1 + 2 * k2 * r2 + 3 * k3 * r4  # d num / d r2
    dden = k4 + 2 * k5 * r2 + 3 * k6 * r4
    drad = (dnum * den - num * dden) / (den * den)  # d rad / d r2
    # d r2/dx = 2x, d r2/dy = 2y
    J = np.empty(xy.shape[:-1] + (2, 2))
    J[..., 0, 0] = rad + x * drad * 2 * x + 2 * p1 * y + p2 * 6 * x + (s1 + 2 * s2 * r2) * 2 * x
    J[..., 0, 1] = x * drad * 2 * y + 2 * p1 * x + p2 * 2 * y + (s1 + 2 * s2 * r2) * 2 * y
    J[..., 1, 0] = y * drad * 2 * x + p1 * 2 * x + 2 * p2 * y + (s3 + 2 * s4 * r2) * 2 * x
    J[..., 1, 1] = rad + y * drad * 2 * y + p1 * 6 * y + 2 * p2 * x + (s3 + 2 * s4 * r2) * 2 * y
    return out, J


def _undistort_lib():
    """The compiled Newton inverse (``runecal_undistort`` in ``runecal/_native/_camera.c``) or
    None (not built, or ``RUNECAL_NATIVE=0``)."""
    import ctypes

    from ._native.loader import CAMERA

    dp = ctypes.POINTER(ctypes.c_double)
    return CAMERA.function("runecal_undistort",
                           [ctypes.c_int64, dp, dp, dp, ctypes.c_int64, ctypes.c_double, dp])


#: Newton iterations and step tolerance of :func:`undistort_normalized` (and of the compiled
#: kernels that invert the distortion the same way).
UNDISTORT_ITERATIONS = 20
UNDISTORT_TOL = 1e-14


def undistort_normalized(xy_d: np.ndarray, dist: np.ndarray, iterations: int = UNDISTORT_ITERATIONS,
                         tol: float = UNDISTORT_TOL, x0: np.ndarray | None = None) -> np.ndarray:
    """Invert :func:`distort_normalized` exactly (Newton's method).

    Starts from ``xy_d`` itself and runs damped Newton steps on ``distort(xy) - xy_d``; converges
    to machine precision wherever the distortion is invertible (inside the lens's useful field).

    Parameters
    ----------
    xy_d : (N, 2) float
        Distorted normalized coordinates.
    dist : (D,) float
        OpenCV distortion coefficients.

    x0 : (N, 2) float, optional
        Starting point (default ``xy_d``): a close guess (e.g. from a neighbour's exact inverse
        and the local Jacobian) saves most iterations; the result is the same.

    Returns
    -------
    xy : (N, 2) float
        Undistorted normalized coordinates; NaN where Newton did not converge.
    """
    xy_d = np.asarray(xy_d, dtype=float)
    dist = np.asarray(dist, float).ravel()
    if not np.any(dist):
        return xy_d.copy()
    fn = _undistort_lib()
    if fn is not None and xy_d.shape[-1:] == (2,) and len(dist) <= 12:
        # the same Newton iteration, per point, compiled (tests/test_camera.py compares them):
        # from the distorted points 12-16x faster than the numpy loop for 130 points (its call
        # overhead), 4-5x for 60k (0.04 vs 0.5-0.7 ms, 6.8-9.6 vs 28-44 ms, small and strong
        # lenses); results equal to 7e-16
        import ctypes

        dp = ctypes.POINTER(ctypes.c_double)
        flat = np.ascontiguousarray(xy_d.reshape(-1, 2))
        guess = flat if x0 is None else \
            np.ascontiguousarray(np.broadcast_to(np.asarray(x0, float), xy_d.shape).reshape(-1, 2))
        d12 = distortion_coefficients_12(dist)
        out = np.empty_like(flat)
        fn(len(flat), flat.ctypes.data_as(dp), guess.ctypes.data_as(dp), d12.ctypes.data_as(dp), int(iterations),
           float(tol), out.ctypes.data_as(dp))
        return out.reshape(xy_d.shape)
    return _undistort_numpy(xy_d, dist, iterations, tol, x0)


def _undistort_numpy(xy_d: np.ndarray, dist: np.ndarray, iterations: int, tol: float,
                     x0: np.ndarray | None) -> np.ndarray:
    """numpy implementation of :func:`undistort_normalized` (the reference)."""
    if x0 is None:
        xy = xy_d.copy()
    else:
        xy = np.array(np.broadcast_to(np.asarray(x0, float), xy_d.shape))
        xy = np.where(np.isfinite(xy), xy, xy_d)
    for _ in range(iterations):
        f, J = distort_normalized(xy, dist, jacobian=True)
        r = f - xy_d
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        det = np.where(np.abs(det) < 1e-12, np.nan, det)
        dx = (J[..., 1, 1] * r[..., 0] - J[..., 0, 1] * r[..., 1]) / det
        dy = (-J[..., 1, 0] * r[..., 0] + J[..., 0, 0] * r[..., 1]) / det
        step = np.stack([dx, dy], axis=-1)
        # damp huge steps (far outside the useful field)
        n = np.linalg.norm(step, axis=-1, keepdims=True)
        step = np.where(n > 0.5, step * (0.5 / np.maximum(n, 1e-300)), step)
        xy = xy - step
        if np.nanmax(np.abs(step), initial=0.0) < tol:
            break
    f = distort_normalized(xy, dist)
    bad = ~(np.linalg.norm(f - xy_d, axis=-1) < 1e-9)
    xy[bad] = np.nan
    return xy


def R_from_r(r: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) from a Rodrigues vector (3,) in radians."""
    r = np.asarray(r, dtype=float).ravel()
    th = math.sqrt(float(r @ r))
    if th < 1e-15:
        return np.eye(3)
    k = r / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * Kx + (1 - math.cos(th)) * (Kx @ Kx)


def r_from_R(R: np.ndarray) -> np.ndarray:
    """Rodrigues vector (3,) in radians from a rotation matrix (3, 3), accurate for tiny angles.

    ``cv2.Rodrigues`` returns exactly zero for rotations below about 1e-5 rad (2e-3 degrees),
    which would hide the rotation errors runecal measures. Here the angle is
    ``atan2(|w| / 2, (trace R - 1) / 2)`` with ``w`` the axial vector of ``R - R^T`` (full
    precision near zero); near pi, where ``w`` vanishes, OpenCV's formula is used.
    """
    R = np.asarray(R, dtype=float)
    # Nearest rotation first (as cv2.Rodrigues does): callers pass approximate rotations, e.g.
    # from a homography decomposition.
    U, _, Vt = np.linalg.svd(R)
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = 0.5 * float(np.linalg.norm(w))
    c = 0.5 * (float(np.trace(R)) - 1.0)
    th = math.atan2(s, c)
    if th > math.pi - 1e-3:
        import cv2

        r, _ = cv2.Rodrigues(R)
        return r.ravel()
    f = 0.5 * (1.0 + th * th / 6.0) if s < 1e-8 else 0.5 * th / s
    return f * w


def compose_rt(rt_AB: np.ndarray, rt_BC: np.ndarray) -> np.ndarray:
    """(6,) ``rt_AC`` = ``rt_AB`` after ``rt_BC``: ``p_A = R_AB (R_BC p_C + t_BC) + t_AB``."""
    a = np.asarray(rt_AB, float).ravel()
    b = np.asarray(rt_BC, float).ravel()
    Ra = R_from_r(a[:3])
    return np.concatenate([r_from_R(Ra @ R_from_r(b[:3])), Ra @ b[3:] + a[3:]])


def invert_rt(rt_AB: np.ndarray) -> np.ndarray:
    """(6,) ``rt_BA`` from ``rt_AB``."""
    a = np.asarray(rt_AB, float).ravel()
    return np.concatenate([-a[:3], -R_from_r(a[:3]).T @ a[3:]])


def Rt_from_rt(rt: np.ndarray) -> np.ndarray:
    """(4, 3) ``Rt`` (rotation on top of translation) from a (6,) ``rt``."""
    rt = np.asarray(rt, dtype=float).ravel()
    return np.vstack([R_from_r(rt[:3]), rt[3:6]])


def rt_from_Rt(Rt: np.ndarray) -> np.ndarray:
    """(6,) ``rt`` from a (4, 3) ``Rt``."""
    Rt = np.asarray(Rt, dtype=float)
    return np.concatenate([r_from_R(Rt[:3]), Rt[3]])


def transform_points(rt_AB: np.ndarray, p_B: np.ndarray) -> np.ndarray:
    """Map points from frame B to frame A: ``p_A = R p_B + t``.

    Parameters
    ----------
    rt_AB : (6,) float
        Rodrigues rotation (rad) and translation (mm), B -> A.
    p_B : (N, 3) float
        Points in frame B.
    """
    rt_AB = np.asarray(rt_AB, float).ravel()
    return np.asarray(p_B, float) @ R_from_r(rt_AB[:3]).T + rt_AB[3:6]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with OpenCV distortion.

    Attributes
    ----------
    K : (3, 3) float
        Camera matrix, pixels.
    dist : (D,) float
        OpenCV distortion coefficients (D in {0, 4, 5, 8, 12}).
    size : (int, int)
        Image ``(width, height)`` in pixels.
    name : str
        Free-form label.
    extra : dict
        Other fields read from or written to the camera file (RMS, sigmas, provenance).
    """

    K: np.ndarray
    dist: np.ndarray
    size: tuple[int, int]
    name: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        if K.shape != (3, 3):
            raise ValueError(f"K must be (3, 3), got shape {K.shape}")
        dist = np.asarray(self.dist, dtype=float).ravel()
        if len(dist) not in (0, 4, 5, 8, 12, 14):
            raise ValueError(f"dist must have 0, 4, 5, 8, 12 or 14 coefficients, got {len(dist)}")
        if len(dist) == 14 and np.any(dist[12:]):
            raise ValueError("tilted-sensor coefficients (tau_x, tau_y) are not supported")
        dist = dist[:12] if len(dist) == 14 else dist
        w, h = (int(self.size[0]), int(self.size[1]))
        if w <= 0 or h <= 0:
            raise ValueError(f"size must be positive (width, height), got {self.size}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "size", (w, h))
        object.__setattr__(self, "extra", dict(self.extra))

    # -- convenience --------------------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def lens_model(self) -> str:
        """``opencv5`` etc. from the number of coefficients (``pinhole`` when none)."""
        return {0: "pinhole", 4: "opencv4", 5: "opencv5", 8: "opencv8", 12: "opencv12"}[len(self.dist)]

    def replace(self, **changes: Any) -> "Camera":
        return dataclasses.replace(self, **changes)

    # -- geometry -----------------------------------------------------------------------
    def normalized_to_pixel(self, xy_d: np.ndarray) -> np.ndarray:
        """(N, 2) distorted normalized coordinates -> (N, 2) pixels."""
        xy_d = np.asarray(xy_d, float)
        K = self.K
        u = K[0, 0] * xy_d[..., 0] + K[0, 1] * xy_d[..., 1] + K[0, 2]
        v = K[1, 1] * xy_d[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def pixel_to_normalized(self, q: np.ndarray) -> np.ndarray:
        """(N, 2) pixels -> (N, 2) distorted normalized coordinates."""
        q = np.asarray(q, float)
        K = self.K
        y = (q[..., 1] - K[1, 2]) / K[1, 1]
        x = (q[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=-1)

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points to pixels.

        Parameters
        ----------
        p_cam : (N, 3) float, mm, camera frame

        Returns
        -------
        q : (N, 2) float, pixels; NaN for points with ``z <= 0``.
        """
        p = np.asarray(p_cam, float)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[..., :2] / np.where(z > 0, z, np.nan)[..., None]
        return self.normalized_to_pixel(distort_normalized(xy, self.dist))

    def project_board(self, rt_cam_board: np.ndarray, p_board: np.ndarray) -> np.ndarray:
        """Project board-frame points seen with pose ``rt_cam_board`` (board -> camera)."""
        return self.project(transform_points(rt_cam_board, p_board))

    def unproject(self, q: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """Pixels -> undistorted normalized coordinates (N, 2) (exact inverse of project);
        ``x0`` an optional starting guess (see :func:`undistort_normalized`)."""
        return undistort_normalized(self.pixel_to_normalized(q), self.dist, x0=x0)

    def undistort_pixels(self, q: np.ndarray) -> np.ndarray:
        """Pixels -> pixels of the same K without distortion."""
        return self.normalized_to_pixel(self.unproject(q))

    def to_dict(self) -> dict:
        """JSON-friendly form (``K`` rows, ``dist`` list, ``size``)."""
        return {"K": self.K.tolist(), "dist": self.dist.tolist(), "size": list(self.size),
                "lens_model": self.lens_model, "name": self.name}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Camera":
        return cls(K=np.array(d["K"], float), dist=np.array(d.get("dist", []), float),
                   size=tuple(d["size"]), name=d.get("name", ""))


# ------------------------------------------------------------------------------------------
# Camera files: OpenCV FileStorage YAML
# ------------------------------------------------------------------------------------------

def filestorage_extras(fs, known) -> dict[str, Any]:
    """Every top-level FileStorage node not in ``known``: numbers, strings and matrices.

    Used by the camera and rig readers so that optional fields (RMS, sigmas, provenance) survive
    a read-write round trip.
    """
    extra: dict[str, Any] = {}
    root = fs.root()
    for key in root.keys():
        if key in known:
            continue
        node = root.getNode(key)
        if node.isReal() or node.isInt():
            extra[key] = node.real()
        elif node.isString():
            extra[key] = node.string()
        elif node.isMap() or node.isSeq():
            m = node.mat()
            if m is not None:
                extra[key] = np.asarray(m, float)
    return extra


def read_camera(path: str | Path) -> Camera:
    """Read a camera file (OpenCV FileStorage YAML/XML/JSON).

    Required fields: ``image_width``, ``image_height``, ``camera_matrix`` (3x3),
    ``distortion_coefficients`` (any of 0/4/5/8/12/14 values). Scalars and matrices besides
    these are kept in ``Camera.extra``.

    Raises
    ------
    CameraFileError
        If the file is missing, unreadable, lacks a required field, or holds values no camera
        has (:func:`validate_camera`).
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise CameraFileError(f"camera file not found: {path}" if not path.exists()
                              else f"camera file {path} is not a file")
    try:
        return _read_camera_fs(path)
    except (cv2.error, SystemError) as e:  # OpenCV raises SystemError on some unparsable input
        raise CameraFileError(f"cannot parse camera file {path}: {_cv_reason(e)}") from None


#: Largest accepted image side in a camera file, pixels (far above any sensor).
MAX_CAMERA_SIDE = 1_000_000


def _cv_reason(e: BaseException) -> str:
    """The informative line of an OpenCV exception (its cause's text for a SystemError)."""
    for err in (e.__cause__, e.__context__, e):
        if err is None:
            continue
        lines = [ln.strip() for ln in str(err).strip().splitlines() if ln.strip()]
        lines = [ln for ln in lines if "returned a result with an exception set" not in ln]
        if lines:
            import re

            m = re.search(r"error: \(-?\d+:[^)]*\) (.*)", lines[-1])
            text = m.group(1) if m else lines[-1]
            return "not an OpenCV FileStorage file (YAML/XML/JSON)" if "Assertion failed" in lines[-1] else text
    return "not an OpenCV FileStorage file (YAML/XML/JSON)"


def validate_camera(cam: Camera, source: str = "camera") -> None:
    """Check that a camera's values can be those of a real camera.

    ``fx``, ``fy`` finite and > 0; ``cx``, ``cy`` and the skew finite; the last row of K
    ``(0, 0, 1)`` and ``K[1, 0] = 0``; every distortion coefficient finite; image size from 1 to
    :data:`MAX_CAMERA_SIDE` pixels.

    Raises
    ------
    CameraFileError
        Naming ``source`` and the first field that fails.
    """
    K = cam.K
    for name, v in (("fx (camera_matrix[0][0])", K[0, 0]), ("fy (camera_matrix[1][1])", K[1, 1])):
        if not np.isfinite(v) or v <= 0:
            raise CameraFileError(f"{source}: focal length {name} must be a positive number of pixels, got {float(v)!r}")
    for name, v in (("cx (camera_matrix[0][2])", K[0, 2]), ("cy (camera_matrix[1][2])", K[1, 2]),
                    ("skew (camera_matrix[0][1])", K[0, 1])):
        if not np.isfinite(v):
            raise CameraFileError(f"{source}: {name} must be finite, got {float(v)!r}")
    if not (K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0 and K[2, 2] == 1):
        raise CameraFileError(f"{source}: camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got rows "
                              f"{K[1].tolist()}, {K[2].tolist()}")
    bad = np.flatnonzero(~np.isfinite(cam.dist))
    if len(bad):
        names = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"]
        raise CameraFileError(f"{source}: distortion_coefficients {names[bad[0]]} (index {bad[0]}) must be finite, "
                              f"got {float(cam.dist[bad[0]])!r}")
    w, h = cam.size
    if w > MAX_CAMERA_SIDE or h > MAX_CAMERA_SIDE:
        raise CameraFileError(f"{source}: image_width/image_height {w} x {h} is not a camera's image size")


def _read_camera_fs(path: Path) -> Camera:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise CameraFileError(f"cannot open camera file {path}")
        K = fs.getNode("camera_matrix").mat()
        D = fs.getNode("distortion_coefficients").mat()
        w = fs.getNode("image_width").real()
        h = fs.getNode("image_height").real()
        if K is None or K.shape != (3, 3):
            raise CameraFileError(f"{path}: missing or malformed camera_matrix (need 3x3)")
        if fs.getNode("image_width").empty() or fs.getNode("image_height").empty():
            raise CameraFileError(f"{path}: missing image_width/image_height")
        dist = np.zeros(0) if D is None else D.ravel().astype(float)
        extra = filestorage_extras(fs, ("camera_matrix", "distortion_coefficients", "image_width", "image_height"))
        name = extra.pop("camera_name", "") if isinstance(extra.get("camera_name"), str) else ""
        if not (np.isfinite(w) and np.isfinite(h)) or w != round(w) or h != round(h):
            raise CameraFileError(f"{path}: image_width/image_height must be whole numbers of pixels, got {w!r}, {h!r}")
        try:
            cam = Camera(K=K, dist=dist, size=(int(round(w)), int(round(h))), name=name, extra=extra)
        except ValueError as e:
            raise CameraFileError(f"{path}: {e}") from None
        validate_camera(cam, str(path))
        return cam
    finally:
        fs.release()


def write_camera(path: str | Path, cam: Camera, extra: Mapping[str, Any] | None = None) -> None:
    """Write a camera file (OpenCV FileStorage, format chosen by extension, usually .yaml).

    ``extra`` (merged over ``cam.extra``) may hold numbers, strings, and numpy arrays; each is
    written as a FileStorage node. ``runecal_version`` is always recorded. The file is written
    to a temporary name and renamed.
    """
    import cv2

    from . import __version__
    from .fileio import atomic_path

    fields: dict[str, Any] = dict(cam.extra)
    fields.update(extra or {})
    fields.setdefault("runecal_version", __version__)
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        try:
            if cam.name:
                fs.write("camera_name", cam.name)
            fs.write("image_width", int(cam.size[0]))
            fs.write("image_height", int(cam.size[1]))
            fs.write("camera_matrix", np.asarray(cam.K, float))
            fs.write("distortion_coefficients", np.asarray(cam.dist, float).reshape(-1, 1))
            for key, val in fields.items():
                if isinstance(val, (bool, np.bool_)):
                    fs.write(key, int(val))
                elif isinstance(val, (int, np.integer)):
                    fs.write(key, int(val))
                elif isinstance(val, (float, np.floating)):
                    fs.write(key, float(val))
                elif isinstance(val, str):
                    fs.write(key, val)
                else:
                    arr = np.asarray(val, dtype=float)
                    fs.write(key, arr.reshape(arr.shape[0], -1) if arr.ndim >= 1 else arr.reshape(1, 1))
        finally:
            fs.release()


def builtin_camera(name: str = "mild") -> Camera:
    """Built-in example cameras used by examples, tests and the demo.

    ``mild``: 1280x960, f = 1000 px, k1 = -0.10 (a good machine-vision lens).
    ``strong``: 1280x960, f = 900 px, k1 = -0.35, k2 = 0.15 (a wide-angle lens with strong
    barrel distortion).
    ``small``: 1024x768, f = 1100 px, mild distortion (the paper's 1024x768 image size).
    """
    if name == "mild":
        return Camera(K=np.array([[1000.0, 0, 641.3], [0, 1000.0, 478.6], [0, 0, 1]]),
                      dist=np.array([-0.10, 0.05, 0.0005, -0.0003, 0.0]), size=(1280, 960),
                      name="builtin-mild")
    if name == "strong":
        return Camera(K=np.array([[900.0, 0, 648.2], [0, 901.5, 471.9], [0, 0, 1]]),
                      dist=np.array([-0.35, 0.15, 0.0008, -0.0004, -0.03]), size=(1280, 960),
                      name="builtin-strong")
    if name == "small":
        return Camera(K=np.array([[1100.0, 0, 511.5], [0, 1100.0, 383.5], [0, 0, 1]]),
                      dist=np.array([-0.08, 0.03, 0.0, 0.0, 0.0]), size=(1024, 768),
                      name="builtin-small")
    raise ValueError(f"unknown built-in camera {name!r} (have: mild, strong, small)")
