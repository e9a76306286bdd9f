"""An N-camera rig and its files: ``rig.yaml``, mrcal ``.cameramodel``s, Kalibr camchain, ROS camera_info.

``rig.yaml`` (OpenCV FileStorage) holds ``n_cameras``, ``reference`` (the reference camera's
name) and a sequence ``cameras``; each element has ``name``, ``image_width``, ``image_height``,
``lens_model``, ``K`` (3x3), ``D`` (Nx1, OpenCV order), ``rt_cam_ref`` (6x1: Rodrigues rad then
mm, reference -> this camera), ``R_cam_ref`` (3x3) and ``T_cam_ref`` (3x1, mm) -- so that
``p_cam = R_cam_ref p_ref + T_cam_ref`` -- plus the camera's sigmas and RMS. A sequence
``pairs`` gives, for every two cameras ``a < b``, ``R``/``T`` mapping ``a`` to ``b`` (as OpenCV
``stereoCalibrate``'s with ``a`` the left camera), the baseline and their sigmas. Other fields
(RMS, noise, parameters, inputs) are at the top level.

Exports:

* one mrcal ``.cameramodel`` per camera, with ``rt_cam_ref`` as its extrinsics (mm), so any
  two of them form a stereo pair for ``mrcal-stereo`` and ``mrcal.compose_rt(rt_b_ref,
  mrcal.invert_rt(rt_a_ref))`` is the pair's transform;
* Kalibr ``camchain.yaml``: ``cam0..camN-1`` in the rig's order, ``T_cn_cnm1`` (4x4, metres)
  mapping camera ``n-1`` coordinates to camera ``n``, ``cam_overlaps`` (the cameras that shared
  frames with it); only for lens models Kalibr's ``pinhole-radtan`` holds exactly (k1 k2 p1 p2);
* ROS ``camera_info`` per camera (``camera_calibration_parsers`` format, unrectified:
  ``R = I``, ``P = [K | 0]``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..camera import Camera, R_from_r, compose_rt, invert_rt
from ..errors import CameraFileError

__all__ = ["MultiRig", "write_multi_rig", "read_multi_rig", "write_cameramodels", "cameramodel",
           "kalibr_camchain_multi", "ros_camera_info_multi", "ros_name"]


@dataclass(frozen=True)
class MultiRig:
    """Several cameras rigidly mounted together.

    Attributes
    ----------
    cameras : tuple of C Camera
    names : tuple of C str
        Unique camera names.
    rt_cam_ref : (C, 6) float
        Reference camera -> camera (Rodrigues rad, mm); the reference's row is zero.
    reference : int
        Index of the reference camera.
    extra : dict
        Other fields read from or to be written to ``rig.yaml``.
    """

    cameras: tuple
    names: tuple
    rt_cam_ref: np.ndarray
    reference: int = 0
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        names = tuple(str(n) for n in self.names)
        rt = np.asarray(self.rt_cam_ref, float).reshape(-1, 6)
        if not (len(cams) == len(names) == len(rt)) or not cams:
            raise ValueError(f"need as many cameras, names and rt_cam_ref rows (>= 1), got {len(cams)}, "
                             f"{len(names)}, {len(rt)}")
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique, got {list(names)}")
        if not np.all(np.isfinite(rt)):
            raise ValueError("rt_cam_ref must be finite")
        if not 0 <= int(self.reference) < len(cams):
            raise ValueError(f"reference {self.reference} out of range for {len(cams)} cameras")
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "rt_cam_ref", rt)
        object.__setattr__(self, "reference", int(self.reference))
        object.__setattr__(self, "extra", dict(self.extra))

    @classmethod
    def from_result(cls, res, extra: Mapping[str, Any] | None = None) -> "MultiRig":
        """The rig of a successful :class:`runecal.rig.MultiRigResult`."""
        if not res:
            raise ValueError(f"the rig solve failed: {res.reason}")
        return cls(res.cameras, res.camera_names, res.rt_cam_ref, res.reference, extra or {})

    def index(self, name: str | int) -> int:
        if isinstance(name, (int, np.integer)):
            return int(name)
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"no camera {name!r} (have: {', '.join(self.names)})") from None

    def rt_between(self, a: str | int, b: str | int) -> np.ndarray:
        """(6,) camera ``a`` -> camera ``b`` (``p_b = R p_a + t``; rad, mm)."""
        ia, ib = self.index(a), self.index(b)
        return compose_rt(self.rt_cam_ref[ib], invert_rt(self.rt_cam_ref[ia]))

    def centre_in_ref(self, c: str | int) -> np.ndarray:
        """(3,) optical centre of camera ``c`` in reference-camera coordinates, mm."""
        rt = self.rt_cam_ref[self.index(c)]
        return -R_from_r(rt[:3]).T @ rt[3:]


# ------------------------------------------------------------------------------------------
# rig.yaml
# ------------------------------------------------------------------------------------------

def _dist(cam: Camera) -> np.ndarray:
    return np.asarray(cam.dist, float) if len(cam.dist) else np.zeros(5)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    return str(o)


def _write_value(fs, key: str, val) -> None:
    if isinstance(val, (bool, np.bool_, int, np.integer)):
        fs.write(key, int(val))
    elif isinstance(val, (float, np.floating)):
        fs.write(key, float(val))
    elif isinstance(val, str):
        fs.write(key, val)
    else:
        try:
            arr = np.asarray(val, dtype=float)
        except (TypeError, ValueError):
            fs.write(key, json.dumps(val, default=_json_default, sort_keys=True))
            return
        if isinstance(val, dict):
            fs.write(key, json.dumps(val, default=_json_default, sort_keys=True))
            return
        fs.write(key, arr.reshape(arr.shape[0], -1) if arr.ndim >= 1 else arr.reshape(1, 1))


def write_multi_rig(path: str | Path, rig: MultiRig, extra: Mapping[str, Any] | None = None,
                    camera_extra: Sequence[Mapping[str, Any]] | None = None,
                    pairs: Sequence[Mapping[str, Any]] | None = None) -> None:
    """Write ``rig.yaml`` (OpenCV FileStorage; format by extension), atomically.

    Parameters
    ----------
    path : path-like
    rig : MultiRig
    extra : mapping, optional
        Top-level fields (merged over ``rig.extra``): numbers, strings, arrays, dicts/lists
        (stored as JSON strings).
    camera_extra : sequence of C mappings, optional
        Fields added to each camera's entry (sigmas, RMS).
    pairs : sequence of mappings, optional
        Entries of the ``pairs`` sequence (keys ``a``, ``b`` names, ``rt_b_a``, sigmas...);
        ``R`` and ``T`` are derived from ``rt_b_a``.
    """
    import cv2

    from .. import __version__
    from ..fileio import atomic_path

    fields: dict[str, Any] = dict(rig.extra)
    fields.update(extra or {})
    fields.setdefault("runecal_version", __version__)
    cex = list(camera_extra or [{} for _ in rig.cameras])
    if len(cex) != len(rig.cameras):
        raise ValueError(f"camera_extra has {len(cex)} entries for {len(rig.cameras)} cameras")
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        try:
            fs.write("n_cameras", len(rig.cameras))
            fs.write("reference", rig.names[rig.reference])
            fs.write("convention", "p_cam = R_cam_ref p_ref + T_cam_ref; rt_cam_ref = Rodrigues (rad) then T (mm); "
                                   "pairs: p_b = R p_a + T")
            fs.startWriteStruct("cameras", cv2.FileNode_SEQ)
            for c, (cam, name) in enumerate(zip(rig.cameras, rig.names)):
                rt = rig.rt_cam_ref[c]
                fs.startWriteStruct("", cv2.FileNode_MAP)
                fs.write("name", name)
                fs.write("image_width", int(cam.size[0]))
                fs.write("image_height", int(cam.size[1]))
                fs.write("lens_model", cam.lens_model)
                fs.write("K", cam.K)
                fs.write("D", _dist(cam).reshape(-1, 1))
                fs.write("rt_cam_ref", rt.reshape(6, 1))
                fs.write("R_cam_ref", R_from_r(rt[:3]))
                fs.write("T_cam_ref", rt[3:].reshape(3, 1))
                for k, v in cex[c].items():
                    _write_value(fs, k, v)
                fs.endWriteStruct()
            fs.endWriteStruct()
            if pairs:
                fs.startWriteStruct("pairs", cv2.FileNode_SEQ)
                for p in pairs:
                    fs.startWriteStruct("", cv2.FileNode_MAP)
                    for k, v in p.items():
                        if k == "rt_b_a":
                            rt = np.asarray(v, float)
                            fs.write("R", R_from_r(rt[:3]))
                            fs.write("T", rt[3:].reshape(3, 1))
                        _write_value(fs, k, v)
                    fs.endWriteStruct()
                fs.endWriteStruct()
            for key, val in fields.items():
                _write_value(fs, key, val)
        finally:
            fs.release()


def _node_value(node):
    if node.isString():
        return node.string()
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return node.real()
    m = node.mat()
    return None if m is None else np.asarray(m, float)


def read_multi_rig(path: str | Path) -> MultiRig:
    """Read ``rig.yaml`` written by :func:`write_multi_rig`.

    Returns
    -------
    MultiRig
        Top-level fields other than the cameras are in ``extra`` (``extra["cameras_extra"]``:
        per camera, the other fields of its entry).

    Raises
    ------
    CameraFileError
        If the file is missing, unreadable, or lacks a camera's ``K``, ``D``, size or
        ``rt_cam_ref``.
    """
    import cv2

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
        seq = fs.getNode("cameras")
        if seq.empty() or not seq.isSeq():
            raise CameraFileError(f"{path}: no 'cameras' sequence (a stereo rig.yaml is read by runecal.stereo.read_rig)")
        cams, names, rts, cex = [], [], [], []
        known = {"name", "image_width", "image_height", "K", "D", "rt_cam_ref", "R_cam_ref", "T_cam_ref"}
        for i in range(seq.size()):
            n = seq.at(i)

            def need(key):
                v = n.getNode(key)
                if v.empty():
                    raise CameraFileError(f"{path}: camera {i} lacks {key}")
                return v

            name = need("name").string()
            K = need("K").mat()
            D = need("D").mat()
            rt = need("rt_cam_ref").mat()
            w, h = int(need("image_width").real()), int(need("image_height").real())
            try:
                cams.append(Camera(K=np.asarray(K, float), dist=np.asarray(D, float).ravel(), size=(w, h), name=name))
            except ValueError as e:
                raise CameraFileError(f"{path}: camera {name}: {e}") from None
            names.append(name)
            rts.append(np.asarray(rt, float).ravel())
            ex = {}
            for key in n.keys():
                if key not in known:
                    ex[key] = _node_value(n.getNode(key))
            cex.append(ex)
        extra: dict[str, Any] = {"cameras_extra": cex}
        for key in fs.root().keys():
            if key in ("cameras", "pairs", "n_cameras"):
                continue
            extra[key] = _node_value(fs.getNode(key))
        ref_name = extra.pop("reference", names[0] if names else "")
        try:
            ref = names.index(ref_name)
        except ValueError:
            raise CameraFileError(f"{path}: reference {ref_name!r} is not one of the cameras") from None
        try:
            return MultiRig(tuple(cams), tuple(names), np.array(rts), ref, extra)
        except ValueError as e:
            raise CameraFileError(f"{path}: {e}") from None
    finally:
        fs.release()


# ------------------------------------------------------------------------------------------
# mrcal
# ------------------------------------------------------------------------------------------

_MRCAL = {0: "LENSMODEL_PINHOLE", 4: "LENSMODEL_OPENCV4", 5: "LENSMODEL_OPENCV5", 8: "LENSMODEL_OPENCV8",
          12: "LENSMODEL_OPENCV12"}


def cameramodel(cam: Camera, rt_cam_ref: np.ndarray):
    """``mrcal.cameramodel`` of one camera with ``rt_cam_ref`` (mm) as its extrinsics."""
    import mrcal

    D = len(cam.dist)
    intr = np.r_[cam.fx, cam.fy, cam.cx, cam.cy, np.asarray(cam.dist, float)]
    return mrcal.cameramodel(intrinsics=(_MRCAL[D], intr), imagersize=np.array(cam.size, dtype=np.int32),
                             rt_cam_ref=np.asarray(rt_cam_ref, float))


def write_cameramodels(folder: str | Path, rig: MultiRig, note: str = "") -> list[Path]:
    """Write ``<folder>/<name>.cameramodel`` for every camera, atomically; returns the paths."""
    from .. import __version__
    from ..fileio import atomic_path

    folder = Path(folder)
    out = []
    for cam, name, rt in zip(rig.cameras, rig.names, rig.rt_cam_ref):
        p = folder / f"{_file_name(name)}.cameramodel"
        with atomic_path(p) as tmp:
            cameramodel(cam, rt).write(str(tmp), note=f"runecal {__version__}: camera {name} of a "
                                                      f"{len(rig.cameras)}-camera rig, reference "
                                                      f"{rig.names[rig.reference]}, extrinsics in mm. {note}".strip())
        out.append(p)
    return out


def _file_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", name) or "camera"


# ------------------------------------------------------------------------------------------
# Kalibr, ROS
# ------------------------------------------------------------------------------------------

def kalibr_camchain_multi(rig: MultiRig, overlaps: Sequence[Sequence[int]] | None = None,
                          topics: Sequence[str] | None = None) -> str:
    """Kalibr ``camchain.yaml`` text of the rig (``cam0..`` in the rig's order; metres).

    ``camN.T_cn_cnm1`` is the 4x4 ``T_camN_camN-1``: it maps camera ``N-1`` coordinates to camera
    ``N`` (``[R t; 0 1]``, t in metres). ``cam_overlaps`` lists the cameras each one shared
    frames with (``overlaps``; default: every other camera).

    Raises
    ------
    ValueError
        If a camera's lens model is not exactly Kalibr's ``pinhole-radtan`` (k1 k2 p1 p2):
        ``opencv5`` with k3 != 0, or any non-zero term past k3. It names ``--model opencv4``.
    """
    from .. import __version__

    C = len(rig.cameras)
    for cam, name in zip(rig.cameras, rig.names):
        d = np.asarray(cam.dist, float)
        if len(d) > 4 and np.any(d[4:]):
            raise ValueError(f"Kalibr's pinhole-radtan holds k1 k2 p1 p2 only; camera {name} ({cam.lens_model}) has "
                             f"non-zero terms past p2 ({', '.join(f'{v:.3g}' for v in d[4:] if v)}): calibrate with "
                             "--model opencv4 for a Kalibr export")
    if overlaps is None:
        overlaps = [[j for j in range(C) if j != i] for i in range(C)]
    topics = list(topics) if topics is not None else [f"/{ros_name(n)}/image_raw" for n in rig.names]
    fmt = lambda a: "[" + ", ".join(f"{float(v):.15g}" for v in a) + "]"  # noqa: E731
    lines = [f"# written by runecal {__version__}: {C}-camera rig; T_cn_cnm1 maps cam(n-1) to cam(n), metres"]
    for i, (cam, name) in enumerate(zip(rig.cameras, rig.names)):
        d4 = np.r_[np.asarray(cam.dist, float), np.zeros(4)][:4]
        lines += [f"cam{i}:", f"  # runecal camera {name}"]
        if i > 0:
            rt = rig.rt_between(i - 1, i)
            T = np.eye(4)
            T[:3, :3] = R_from_r(rt[:3])
            T[:3, 3] = rt[3:] / 1000.0
            lines.append("  T_cn_cnm1:")
            lines += ["  - " + fmt(row) for row in T]
        lines += [f"  cam_overlaps: [{', '.join(str(int(j)) for j in overlaps[i])}]", "  camera_model: pinhole",
                  f"  intrinsics: {fmt([cam.fx, cam.fy, cam.cx, cam.cy])}", "  distortion_model: radtan",
                  f"  distortion_coeffs: {fmt(d4)}", f"  resolution: [{cam.size[0]}, {cam.size[1]}]",
                  f"  rostopic: {topics[i]}"]
    return "\n".join(lines) + "\n"


def ros_name(name: str) -> str:
    """A ROS-legal ``camera_name``: letters, digits and underscores, not starting with a digit."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", str(name))
    if not s or s[0].isdigit():
        s = "cam_" + s
    return s


def ros_camera_info_multi(rig: MultiRig) -> list[tuple[str, str]]:
    """ROS ``camera_info`` YAML of every camera: list of ``(ros_name, text)``.

    Raises
    ------
    ValueError
        If a camera's lens model has no ROS distortion model (thin-prism ``opencv12`` terms).
    """
    from ..calibrate.export import ros_camera_info

    out = []
    seen = set()
    for cam, name in zip(rig.cameras, rig.names):
        rn = ros_name(name)
        if rn in seen:
            raise ValueError(f"camera names {name!r} and another map to the same ROS name {rn!r}")
        seen.add(rn)
        d = np.asarray(cam.dist, float)
        if len(d) == 12 and not np.any(d[8:]):
            cam = cam.replace(dist=d[:8])
        text, why = ros_camera_info(cam, name=rn)
        if text is None:
            raise ValueError(f"camera {name}: {why}")
        out.append((rn, text))
    return out
