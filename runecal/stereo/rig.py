"""The stereo rig and its files: ``rig.yaml`` (OpenCV FileStorage) and the ROS / Kalibr exports.

``rig.yaml`` holds OpenCV's names so that any OpenCV program can read it:
``K1 D1 K2 D2`` (intrinsics; 1 = left, 2 = right), ``R T`` (left -> right:
``p_right = R p_left + T``, mm), ``E F`` (essential, fundamental for undistorted pixels),
``R1 R2 P1 P2 Q`` (``cv2.stereoRectify``), the image sizes, RMS values (per point *and* per
coordinate, named so), sigmas and provenance.

Exports:

* ROS stereo ``camera_info`` pair (``left.yaml``, ``right.yaml``; ``camera_calibration_parsers``
  format; the projection matrices' ``Tx = -fx' B`` in *metres*, as ROS expects);
* Kalibr ``camchain.yaml`` (``cam0`` = left, ``cam1`` = right with
  ``T_cn_cnm1 = T_cam1_cam0``, which maps left to right coordinates, in metres).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..camera import Camera, R_from_r, filestorage_extras
from ..errors import CameraFileError

__all__ = ["Rig", "write_rig", "read_rig", "ros_camera_info_pair", "write_ros_camera_info_pair",
           "kalibr_camchain", "write_kalibr_camchain"]


@dataclass(frozen=True)
class Rig:
    """Two cameras and the rigid transform between them.

    Attributes
    ----------
    camera_left, camera_right : Camera
    rt_right_left : (6,) float
        Left camera -> right camera (Rodrigues rad, mm): ``p_right = R p_left + t``.
    extra : dict
        Other fields read from or to be written to ``rig.yaml`` (RMS, sigmas, provenance).
    """

    camera_left: Camera
    camera_right: Camera
    rt_right_left: np.ndarray
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        rt = np.asarray(self.rt_right_left, float).ravel()
        if rt.shape != (6,) or not np.all(np.isfinite(rt)):
            raise ValueError(f"rt_right_left must be 6 finite numbers, got {self.rt_right_left!r}")
        object.__setattr__(self, "rt_right_left", rt)
        object.__setattr__(self, "extra", dict(self.extra))

    @property
    def R(self) -> np.ndarray:
        """(3, 3) rotation left -> right (OpenCV ``R``)."""
        return R_from_r(self.rt_right_left[:3])

    @property
    def T(self) -> np.ndarray:
        """(3,) translation left -> right, mm (OpenCV ``T``); the left centre in right coordinates."""
        return self.rt_right_left[3:].copy()

    @property
    def baseline_mm(self) -> float:
        """Distance between the optical centres, mm."""
        return float(np.linalg.norm(self.rt_right_left[3:]))


def _dist(cam: Camera) -> np.ndarray:
    return np.asarray(cam.dist, float) if len(cam.dist) else np.zeros(5)


def write_rig(path: str | Path, rig: Rig, rectification=None, extra: Mapping[str, Any] | None = None) -> None:
    """Write ``rig.yaml`` (OpenCV FileStorage; format by extension), atomically.

    Parameters
    ----------
    path : path-like
        Usually ``rig.yaml``.
    rig : Rig
    rectification : runecal.stereo.geometry.Rectification, optional
        Computed with default parameters when omitted (needs equal image sizes; skipped
        otherwise).
    extra : mapping, optional
        Further fields (merged over ``rig.extra``): numbers, strings, arrays, or dicts/lists
        (stored as JSON strings).
    """
    import cv2

    from .. import __version__
    from ..fileio import atomic_path
    from .geometry import essential_matrix, fundamental_matrix, rectify

    cl, cr = rig.camera_left, rig.camera_right
    if rectification is None and tuple(cl.size) == tuple(cr.size):
        rectification = rectify(cl, cr, rig.rt_right_left)
    fields: dict[str, Any] = dict(rig.extra)
    fields.update(extra or {})
    fields.setdefault("runecal_version", __version__)
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        try:
            fs.write("image_width", int(cl.size[0]))
            fs.write("image_height", int(cl.size[1]))
            fs.write("image_width_2", int(cr.size[0]))
            fs.write("image_height_2", int(cr.size[1]))
            fs.write("K1", cl.K)
            fs.write("D1", _dist(cl).reshape(-1, 1))
            fs.write("K2", cr.K)
            fs.write("D2", _dist(cr).reshape(-1, 1))
            fs.write("lens_model_1", cl.lens_model)
            fs.write("lens_model_2", cr.lens_model)
            fs.write("R", rig.R)
            fs.write("T", rig.T.reshape(3, 1))
            fs.write("E", essential_matrix(rig.rt_right_left))
            fs.write("F", fundamental_matrix(cl, cr, rig.rt_right_left))
            fs.write("rt_right_left", rig.rt_right_left.reshape(6, 1))
            fs.write("baseline_mm", rig.baseline_mm)
            if rectification is not None:
                for key in ("R1", "R2", "P1", "P2", "Q"):
                    fs.write(key, np.asarray(getattr(rectification, key), float))
                fs.write("roi1", np.asarray(rectification.roi1, float).reshape(1, 4))
                fs.write("roi2", np.asarray(rectification.roi2, float).reshape(1, 4))
            for key, val in fields.items():
                if isinstance(val, (bool, np.bool_, int, np.integer)):
                    fs.write(key, int(val))
                elif isinstance(val, (float, np.floating)):
                    fs.write(key, float(val))
                elif isinstance(val, str):
                    fs.write(key, val)
                elif isinstance(val, (dict, list, tuple)) and not _numeric(val):
                    fs.write(key, json.dumps(val, default=_json_default, sort_keys=True))
                else:
                    arr = np.asarray(val, dtype=float)
                    fs.write(key, arr.reshape(arr.shape[0], -1) if arr.ndim >= 1 else arr.reshape(1, 1))
        finally:
            fs.release()


def _numeric(val) -> bool:
    try:
        np.asarray(val, dtype=float)
        return True
    except (TypeError, ValueError):
        return False


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    return str(o)


def read_rig(path: str | Path):
    """Read ``rig.yaml``.

    Returns
    -------
    rig : Rig
        Other fields are in ``rig.extra`` (matrices as arrays, scalars, strings).
    rectification : Rectification or None
        When ``R1 R2 P1 P2 Q`` are present.

    Raises
    ------
    CameraFileError
        If the file is missing, unreadable, or lacks ``K1 D1 K2 D2 R T`` or the image size.
    """
    import cv2

    from .geometry import Rectification, r_from_R

    path = Path(path)
    if not path.is_file():
        raise CameraFileError(f"rig file not found: {path}")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as e:
        raise CameraFileError(f"cannot parse rig file {path}: {str(e).strip().splitlines()[-1]}") from None
    try:
        if not fs.isOpened():
            raise CameraFileError(f"cannot open rig file {path}")

        def mat(key, shape=None, required=True):
            m = fs.getNode(key).mat()
            if m is None:
                if required:
                    raise CameraFileError(f"{path}: missing {key}")
                return None
            m = np.asarray(m, float)
            if shape is not None and m.size != int(np.prod(shape)):
                raise CameraFileError(f"{path}: {key} has shape {m.shape}, expected {shape}")
            return m.reshape(shape) if shape is not None else m

        def num(key, default=None):
            node = fs.getNode(key)
            if node.empty():
                if default is None:
                    raise CameraFileError(f"{path}: missing {key}")
                return default
            return node.real()

        w1, h1 = int(num("image_width")), int(num("image_height"))
        w2, h2 = int(num("image_width_2", w1)), int(num("image_height_2", h1))
        K1, K2 = mat("K1", (3, 3)), mat("K2", (3, 3))
        D1, D2 = mat("D1").ravel(), mat("D2").ravel()
        R, T = mat("R", (3, 3)), mat("T", (3,))
        try:
            cl = Camera(K=K1, dist=D1, size=(w1, h1), name="left")
            cr = Camera(K=K2, dist=D2, size=(w2, h2), name="right")
        except ValueError as e:
            raise CameraFileError(f"{path}: {e}") from None
        known = {"image_width", "image_height", "image_width_2", "image_height_2", "K1", "K2", "D1", "D2",
                 "R", "T", "R1", "R2", "P1", "P2", "Q", "roi1", "roi2"}
        extra = filestorage_extras(fs, known)
        rect = None
        if not fs.getNode("P1").empty():
            roi1 = mat("roi1", (4,), required=False)
            roi2 = mat("roi2", (4,), required=False)
            P2 = mat("P2", (3, 4))
            rect = Rectification(R1=mat("R1", (3, 3)), R2=mat("R2", (3, 3)), P1=mat("P1", (3, 4)), P2=P2,
                                 Q=mat("Q", (4, 4)),
                                 roi1=tuple(int(v) for v in (roi1 if roi1 is not None else (0, 0, w1, h1))),
                                 roi2=tuple(int(v) for v in (roi2 if roi2 is not None else (0, 0, w2, h2))),
                                 size=(w1, h1), horizontal=bool(abs(P2[0, 3]) >= abs(P2[1, 3])))
        try:
            rig = Rig(camera_left=cl, camera_right=cr, rt_right_left=np.r_[r_from_R(R), T], extra=extra)
        except ValueError as e:
            raise CameraFileError(f"{path}: {e}") from None
        return rig, rect
    finally:
        fs.release()


# ------------------------------------------------------------------------------------------
# Exports
# ------------------------------------------------------------------------------------------

def _ros_model(cam: Camera) -> tuple[str, np.ndarray]:
    d = np.asarray(cam.dist, float)
    if len(d) == 0:
        return "plumb_bob", np.zeros(5)
    if len(d) <= 5:
        return "plumb_bob", np.r_[d, np.zeros(5 - len(d))]
    if len(d) == 8:
        return "rational_polynomial", d
    if np.allclose(d[8:], 0):
        return "rational_polynomial", d[:8]
    raise ValueError(f"ROS camera_info cannot hold the thin-prism terms of {cam.lens_model} "
                     f"(s1..s4 = {d[8:].tolist()}); calibrate with opencv8 or opencv5 for ROS")


def _ros_yaml(name: str, cam: Camera, R: np.ndarray, P: np.ndarray) -> str:
    model, d = _ros_model(cam)

    def block(key, rows, cols, data):
        vals = ", ".join(f"{float(v):.12g}" for v in np.asarray(data, float).ravel())
        return f"{key}:\n  rows: {rows}\n  cols: {cols}\n  data: [{vals}]\n"

    return (f"image_width: {cam.size[0]}\nimage_height: {cam.size[1]}\ncamera_name: {name}\n"
            + block("camera_matrix", 3, 3, cam.K) + f"distortion_model: {model}\n"
            + block("distortion_coefficients", 1, len(d), d) + block("rectification_matrix", 3, 3, R)
            + block("projection_matrix", 3, 4, P))


def ros_camera_info_pair(rig: Rig, rectification, names: tuple[str, str] = ("left", "right")) -> tuple[str, str]:
    """ROS ``camera_info`` YAML texts of the left and right camera.

    The rectification matrices are ``R1``/``R2``; the projection matrices ``P1``/``P2`` with the
    translation column converted from mm to metres (ROS's ``Tx = -fx' B``, B in metres).

    Raises
    ------
    ValueError
        If a camera uses thin-prism coefficients (``opencv12``), which ROS cannot represent.
    """
    out = []
    for name, cam, R, P in ((names[0], rig.camera_left, rectification.R1, rectification.P1),
                            (names[1], rig.camera_right, rectification.R2, rectification.P2)):
        P = np.array(P, float, copy=True)
        P[:, 3] /= 1000.0
        out.append(_ros_yaml(name, cam, R, P))
    return out[0], out[1]


def write_ros_camera_info_pair(folder: str | Path, rig: Rig, rectification,
                               names: tuple[str, str] = ("left", "right")) -> tuple[Path, Path]:
    """Write ``<folder>/left.yaml`` and ``<folder>/right.yaml`` (ROS camera_info); returns the paths."""
    from ..fileio import write_text

    folder = Path(folder)
    texts = ros_camera_info_pair(rig, rectification, names)
    paths = (folder / f"{names[0]}.yaml", folder / f"{names[1]}.yaml")
    for p, t in zip(paths, texts):
        write_text(p, t)
    return paths


def _k3_shift_px(cam: Camera, d4: np.ndarray) -> float:
    """Largest pixel move (over a grid of the image) caused by dropping the coefficients past 4."""
    w, h = cam.size
    u, v = np.meshgrid(np.linspace(0, w - 1, 33), np.linspace(0, h - 1, 25))
    q = np.c_[u.ravel(), v.ravel()]
    xy = cam.unproject(q)
    ok = np.all(np.isfinite(xy), axis=1)
    q4 = cam.replace(dist=d4).project(np.c_[xy[ok], np.ones(ok.sum())])
    return float(np.max(np.linalg.norm(q4 - q[ok], axis=1))) if ok.any() else float("nan")


def _kalibr_cam(cam: Camera, label: str) -> tuple[list[str], str]:
    from ..calibrate.export import export_refusal

    why = export_refusal(cam, "kalibr")
    if why:
        raise ValueError(f"{label}: {why}")
    d4 = np.r_[np.asarray(cam.dist, float), np.zeros(4)][:4]
    fmt = lambda a: "[" + ", ".join(f"{float(v):.12g}" for v in a) + "]"  # noqa: E731
    return (["  camera_model: pinhole", f"  intrinsics: {fmt([cam.fx, cam.fy, cam.cx, cam.cy])}",
             "  distortion_model: radtan", f"  distortion_coeffs: {fmt(d4)}",
             f"  resolution: [{cam.size[0]}, {cam.size[1]}]"], "")


def kalibr_camchain(rig: Rig, topics: tuple[str, str] = ("/cam0/image_raw", "/cam1/image_raw")) -> tuple[str, str]:
    """Kalibr ``camchain.yaml`` text: ``cam0`` left, ``cam1`` right with ``T_cn_cnm1`` (metres).

    ``T_cn_cnm1`` of ``cam1`` is the 4x4 ``T_cam1_cam0``: it maps left-camera coordinates to the
    right camera, i.e. ``[R T; 0 1]`` with ``T`` in metres. As in the mono export, a camera
    that ``radtan`` (k1 k2 p1 p2) cannot represent exactly is refused, naming the model to
    calibrate with; ``cam_overlaps`` lists the other camera (both see the board together).

    Returns
    -------
    text : str
    note : str
        ``""`` or what was dropped (also written as comments in ``text``).

    Raises
    ------
    ValueError
        If a camera's distortion has any term past p2 (k3 of opencv5 included).
    """
    from .. import __version__

    l0, n0 = _kalibr_cam(rig.camera_left, "cam0")
    l1, n1 = _kalibr_cam(rig.camera_right, "cam1")
    notes = [n for n in (n0, n1) if n]
    lines = [f"# written by runecal {__version__}"] + notes + ["cam0:"] + l0 + [
        "  cam_overlaps: [1]", f"  rostopic: {topics[0]}", "cam1:", "  T_cn_cnm1:"]
    T = np.eye(4)
    T[:3, :3] = rig.R
    T[:3, 3] = rig.T / 1000.0
    for row in T:
        lines.append("  - [" + ", ".join(f"{float(v):.15g}" for v in row) + "]")
    lines += l1 + ["  cam_overlaps: [0]", f"  rostopic: {topics[1]}"]
    return "\n".join(lines) + "\n", "; ".join(n.lstrip("# ") for n in notes)


def write_kalibr_camchain(path: str | Path, rig: Rig) -> Path:
    """Write a Kalibr camchain (see :func:`kalibr_camchain`); returns the path."""
    from ..fileio import write_text

    write_text(path, kalibr_camchain(rig)[0])
    return Path(path)
