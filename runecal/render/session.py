"""Write a rendered session (images, camera files, target, truth.json) and read its truth back.

Layout of a mono session folder::

    camera.yaml  target.json  truth.json  view_000.png  view_001.png ...

A stereo session has ``left/`` and ``right/`` (each with ``camera.yaml`` and the views),
``target.json``, ``rig.json`` (``rt_right_left``) and one ``truth.json``. Images are PNG (8 or
16 bit; JPEG-degraded pixels are stored losslessly) or TIFF for ``dtype='float32'``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..camera import Camera, write_camera
from ..errors import InputFileError
from ..fileio import read_json, write_bytes, write_json
from ..parallel import ordered_map
from ..targets.model import Target, write_target
from .look import Look, Print
from .poses import compose_rt
from .scene import ViewTruth, luminance_camera, render_view

__all__ = ["write_session", "read_truth", "read_print", "truth_to_dict", "truth_from_dict"]

TRUTH_FORMAT = "runecal-truth-1"


def truth_to_dict(truth: ViewTruth, target: Target) -> dict[str, Any]:
    """JSON form of one image's truth (see docs/render.md)."""
    d: dict[str, Any] = {"file": truth.image, "camera": truth.camera, "rt_cam_board": truth.rt_cam_board.tolist()}
    if len(target.dot_xyz):
        d["dots"] = [{"index": int(k), "tag": int(target.tags[int(target.dot_tag[k])].id),
                      "tag_index": int(target.dot_tag[k]), "layer": int(target.dot_layer[k]),
                      "sector": int(target.dot_sector[k]),
                      "xy": [float(v) for v in truth.dot_xy[k]] if np.all(np.isfinite(truth.dot_xy[k])) else None,
                      "visible": bool(truth.dot_visible[k]), "in_frame": bool(truth.dot_in_frame[k]),
                      "occluded": bool(truth.dot_occluded[k])} for k in range(len(target.dot_xyz))]
    if len(target.corner_xyz):
        d["corners"] = [{"index": int(k),
                         "xy": [float(v) for v in truth.corner_xy[k]] if np.all(np.isfinite(truth.corner_xy[k])) else None,
                         "visible": bool(truth.corner_visible[k]), "in_frame": bool(truth.corner_in_frame[k]),
                         "occluded": bool(truth.corner_occluded[k])} for k in range(len(target.corner_xyz))]
    return d


def truth_from_dict(d: dict[str, Any]) -> ViewTruth:
    """Inverse of :func:`truth_to_dict`."""
    def pts(items):
        xy = np.array([it["xy"] if it["xy"] is not None else [np.nan, np.nan] for it in items], float).reshape(-1, 2)
        flags = {k: np.array([bool(it[k]) for it in items], bool) for k in ("visible", "in_frame", "occluded")}
        return xy, flags
    dxy, df = pts(d.get("dots", []))
    cxy, cf = pts(d.get("corners", []))
    return ViewTruth(rt_cam_board=d["rt_cam_board"], dot_xy=dxy, dot_visible=df["visible"], dot_in_frame=df["in_frame"],
                     dot_occluded=df["occluded"], corner_xy=cxy, corner_visible=cf["visible"],
                     corner_in_frame=cf["in_frame"], corner_occluded=cf["occluded"], image=d.get("file", ""),
                     camera=d.get("camera", ""))


def _declared_response(look: Look) -> str | None:
    """What a PNG of ``look`` declares about its tone curve (None: a curve PNG cannot name)."""
    if look.tone == "linear" or (look.tone == "gamma" and look.gamma == 1.0):
        return "linear"
    if look.tone == "gamma":
        return f"gamma:{look.gamma:g}"
    if look.tone == "srgb":
        return "srgb"
    return None


def _encode(img: np.ndarray, look: Look | None = None) -> tuple[bytes, str]:
    """Image bytes: TIFF for float32, else PNG declaring its tone response (gAMA / sRGB chunk)."""
    import cv2

    from ..imageio import png_with_response

    ext = ".tiff" if img.dtype == np.float32 else ".png"
    ok, buf = cv2.imencode(ext, img)
    if not ok:  # pragma: no cover
        raise OSError(f"cannot encode a {img.dtype} image as {ext}")
    data = buf.tobytes()
    if ext == ".png" and look is not None:
        data = png_with_response(data, _declared_response(look))
    return data, ext


def _view_streams(seed: int, n_views: int) -> list[np.random.Generator]:
    """One independent generator per view, spawned from ``seed`` (the same for any number of jobs)."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(int(n_views))]


def _render_one(task) -> list[tuple[np.ndarray, ViewTruth]]:
    """Render view ``i`` in every camera: the images and truths of one task of :func:`write_session`."""
    target, cams, names, rt, rt_rl, look, rng, printed = task
    out = []
    for name, cam in zip(names, cams):
        rt_c = rt if name != "right" else compose_rt(rt_rl, rt)
        img, truth = render_view(target, cam, rt_c, look, rng, printed=printed)
        out.append((_encode(img, look), truth))
    return out


def write_session(out_dir: str | Path, target: Target, camera: Camera | Sequence[Camera], poses: np.ndarray,
                  look: Look = Look(), rng: np.random.Generator | None = None, progress: bool = True, *,
                  rt_right_left: np.ndarray | None = None, meta: dict[str, Any] | None = None,
                  printed: Print | None = None, seed: int | None = None, jobs: int = 1) -> Path:
    """Render every pose and write the session folder.

    Parameters
    ----------
    out_dir : path
        Created if needed; files in it are overwritten. With a colour look (``look.color``)
        the images are BGR and ``camera.yaml`` is the camera their BT.601 luminance sees
        (:func:`~runecal.render.scene.luminance_camera`; the green channel's camera is in
        truth.json ``green_cameras``).
    target : Target
    camera : Camera or (Camera, Camera)
        One camera (mono) or ``(left, right)`` for a stereo session (then ``rt_right_left`` is
        required and ``poses`` are left-camera poses).
    poses : (N, 6) float
        ``rt_cam_board`` per view (the left camera's for stereo).
    look : Look
    rng : numpy.random.Generator, optional
        One stream drawn from in view order (left then right image of each view); rendering is
        then sequential. None (and no ``seed``): ``default_rng(0)``.
    progress : bool
        Print one line per image to stderr.
    rt_right_left : (6,) float, stereo only
    meta : dict, optional
        Recorded in truth.json (e.g. the command line, the seed).
    printed : Print, optional
        How the sheet was printed and mounted (print scale, height field, dot gain); every
        view shows the same physical sheet. Recorded in truth.json as ``"deformation"``
        (``SheetDeformation.to_dict()``, or null when flat) and ``"dot_gain_mm"``; read it
        back with :func:`read_print`.
    seed : int, optional
        Instead of ``rng``: every view draws from its own stream, spawned from ``seed``
        (``numpy.random.SeedSequence(seed).spawn``), so the images are the same for any ``jobs``.
    jobs : int
        Worker processes rendering views in parallel (``seed`` only; images are written, and
        progress printed, in view order).

    Returns
    -------
    Path
        The session folder.
    """
    from .. import __version__

    out = Path(out_dir)
    poses = np.asarray(poses, float).reshape(-1, 6)
    stereo = not isinstance(camera, Camera)
    if stereo:
        cams = list(camera)
        if len(cams) != 2 or not all(isinstance(c, Camera) for c in cams):
            raise TypeError("camera must be a Camera or a (left, right) pair of Cameras")
        if rt_right_left is None:
            raise ValueError("a stereo session needs rt_right_left")
        rt_rl = np.asarray(rt_right_left, float).reshape(6)
        names = ["left", "right"]
    else:
        cams = [camera]
        names = ["camera"]
        rt_rl = None
    if seed is not None and rng is not None:
        raise TypeError("pass rng or seed, not both")
    if int(jobs) < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    if seed is None and int(jobs) > 1:
        raise ValueError("rendering in parallel needs a seed (one stream per view); a shared rng is sequential")
    rng = np.random.default_rng(0) if rng is None and seed is None else rng
    if printed is not None and not isinstance(printed, Print):
        raise TypeError(f"printed must be a Print or None, got {type(printed).__name__}")
    out.mkdir(parents=True, exist_ok=True)
    cam_files = {}
    for name, cam in zip(names, cams):
        rel = "camera.yaml" if not stereo else f"{name}/camera.yaml"
        extra = {"rt_right_left": rt_rl.reshape(1, 6)} if stereo and name == "right" else None
        write_camera(out / rel, luminance_camera(cam, look), extra=extra)
        cam_files[name] = rel
    write_target(out / "target.json", target)
    if stereo:
        write_json(out / "rig.json", {"runecal": __version__, "rt_right_left": rt_rl.tolist(),
                                      "convention": "p_right = R(r) p_left + t (OpenCV stereoCalibrate R, T)",
                                      "left": cam_files["left"], "right": cam_files["right"]})
    images = []
    n_img = len(poses) * len(cams)
    streams = _view_streams(seed, len(poses)) if seed is not None else [rng] * len(poses)
    tasks = [(target, cams, names, rt, rt_rl, look, streams[i], printed) for i, rt in enumerate(poses)]
    for i, rendered in enumerate(ordered_map(_render_one, tasks, jobs if seed is not None else 1)):
        for name, ((data, ext), truth) in zip(names, rendered):
            rel = f"view_{i:03d}{ext}" if not stereo else f"{name}/view_{i:03d}{ext}"
            write_bytes(out / rel, data)
            truth = ViewTruth(**{**truth.__dict__, "image": rel, "camera": name})
            entry = truth_to_dict(truth, target)
            entry["view"] = i
            images.append(entry)
            if progress:
                print(f"  [{len(images)}/{n_img}] {rel}: {truth.n_visible} visible points", file=sys.stderr)
    doc = {
        "runecal": __version__,
        "format": TRUTH_FORMAT,
        "meta": dict(meta or {}),
        "look": look.to_dict(),
        "target": {"name": target.name, "kind": target.kind, "file": "target.json"},
        "cameras": {name: {"file": cam_files[name], **luminance_camera(cam, look).to_dict()}
                    for name, cam in zip(names, cams)},
        "stereo": stereo,
        "rt_right_left": None if rt_rl is None else rt_rl.tolist(),
        "pixel_convention": "(0, 0) is the centre of the top-left pixel; xy = (u right, v down)",
        "xy_meaning": "projected centre: image of the dot's (corner's) 3D centre, distortion included",
        "images": images,
    }
    if look.color:
        doc["grey_conversion"] = ("BT.601 luminance of the BGR image (cv2.COLOR_BGR2GRAY: 0.299 R + 0.587 G + "
                                  "0.114 B); xy and camera.yaml follow its geometry")
        doc["green_cameras"] = {name: cam.to_dict() for name, cam in zip(names, cams)}
    if printed is not None:
        doc["deformation"] = None if printed.sheet is None else printed.sheet.to_dict()
        doc["dot_gain_mm"] = printed.dot_gain_mm
        doc["xy_meaning"] += ("; on the sheet as printed and mounted: the designed centre mapped by the "
                              "deformation (scale, height field), then projected")
    write_json(out / "truth.json", doc)
    return out


def _read_truth_doc(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """``(truth.json path, its document)`` of a session folder or truth file, checked to be one."""
    p = Path(path)
    if p.is_dir():
        p = p / "truth.json"
    doc = read_json(p, what="truth file")
    if not isinstance(doc, dict) or doc.get("format") != TRUTH_FORMAT:
        raise InputFileError(f"{p}: not a runecal truth file (format {TRUTH_FORMAT!r} expected)")
    return p, doc


def read_truth(path: str | Path) -> tuple[list[ViewTruth], dict[str, Any]]:
    """Read a session's truth.

    Parameters
    ----------
    path : path
        ``truth.json`` or the session folder holding it.

    Returns
    -------
    truths : list of ViewTruth
        One per image, in file order (stereo: left and right image of view 0, then view 1...);
        ``ViewTruth.image`` and ``.camera`` say which.
    meta : dict
        Everything else in truth.json (version, look, cameras, rig, parameters).

    Raises
    ------
    InputFileError
        If the file is missing or is not a runecal truth file.
    """
    p, doc = _read_truth_doc(path)
    try:
        truths = [truth_from_dict(d) for d in doc["images"]]
    except (KeyError, TypeError, ValueError) as e:
        raise InputFileError(f"{p}: malformed truth entry ({type(e).__name__}: {e})") from None
    meta = {k: v for k, v in doc.items() if k != "images"}
    meta["views"] = [d.get("view") for d in doc["images"]]
    return truths, meta


def read_print(path: str | Path) -> Print:
    """How a session's sheet was printed and mounted, from its truth.json.

    Parameters
    ----------
    path : path
        ``truth.json`` or the session folder holding it.

    Returns
    -------
    Print
        ``Print()`` (exact, flat) for sessions rendered without one; otherwise its
        ``deformation`` (a :class:`~runecal.targets.deform.SheetDeformation`, None when flat)
        and ``dot_gain_mm``.

    Raises
    ------
    InputFileError
        Missing or not a runecal truth file, or a malformed deformation.
    """
    p, doc = _read_truth_doc(path)
    try:
        return Print.from_dict({"deformation": doc.get("deformation"), "dot_gain_mm": doc.get("dot_gain_mm", 0.0)})
    except (TypeError, ValueError) as e:
        raise InputFileError(f"{p}: malformed deformation ({e})") from None
