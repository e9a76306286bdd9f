"""``detections.json``: writing, reading, and overlays a person can check at a glance.

Schema (``format: runecal-detections-1``; pixel coordinates as in docs/conventions.md)::

    {"runecal": version, "format": ..., "target": {name, families, ids, file},
     "camera": {source, K, dist, size} | null, "params": {...},
     "images": [{"path", "size": [w, h], "reason", "skipped", "n_ellipses",
                 "camera_source", "focal": {focal, refined, votes, reason} | null,
                 "noise_sigma": grey levels | null, "denoised": bool,
                 "channel": "gray" | "green" | "red" | "blue",
                 "response": "linear" | "srgb" | "gamma:<g>" (the curve undone),
                 "response_estimate": {gamma, gamma_sigma, blur_px, n_dots, determined,
                                       reason} | null (response 'auto'),
                 "blur_px": edge-profile sigma, pixels | null,
                 "rt_cam_board": [6] | null, "centre_kind": "projected" | "ellipse",
                 "timings_ms": {stage: wall-clock ms}, "cpu_ms": {"total": CPU ms},
                 "tags": [{"family", "id", "original_id", "rotation", "errors", "erasures",
                           "margin", "tag_index", "rms_px", "n_expected", "n_spurious",
                           "homography": 3x3, "rt_cam_tag": [6] | null,
                           "dots": [{"layer", "sector", "index", "xy": [u, v],
                                     "xy_ellipse": [u, v], "residual", "conic": 3x3}]}],
                 "board": {"point_index": [...], "xy": [[u, v], ...]} | null}]}

``xy`` is the best estimate of the image of the dot's centre (bias-corrected projected centre
when ``centre_kind`` is ``projected``), ``xy_ellipse`` the fitted ellipse's centre.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

__all__ = ["FORMAT", "detections_to_dict", "write_detections", "read_detections", "draw_detections"]

FORMAT = "runecal-detections-1"


def _f(x) -> Any:
    return None if x is None else np.asarray(x, float).tolist()


def _tag_dict(d) -> dict:
    dots = [{"layer": int(l), "sector": int(s), "index": int(i), "xy": [float(a), float(b)],
             "xy_ellipse": [float(c), float(e)], "residual": float(r), "conic": np.asarray(C).tolist()}
            for l, s, i, (a, b), (c, e), r, C in zip(d.dot_layer, d.dot_sector, d.dot_index, d.xy,
                                                     d.xy_ellipse, d.residual, d.conic)]
    return {"family": d.family, "id": int(d.id), "original_id": int(d.original_id),
            "rotation": int(d.rotation), "errors": int(d.errors), "erasures": int(d.erasures),
            "margin": int(d.margin), "tag_index": int(d.tag_index), "rms_px": float(d.rms_px),
            "n_expected": int(d.n_expected), "n_spurious": int(d.n_spurious),
            "centre_kind": d.centre_kind, "homography": np.asarray(d.homography).tolist(),
            "rt_cam_tag": _f(d.rt_cam_tag), "dots": dots}


def _num(x, nd: int = 4):
    """A finite float rounded to ``nd`` decimals, or None."""
    return None if x is None or not np.isfinite(x) else round(float(x), nd)


def _response_dict(est) -> dict | None:
    if est is None:
        return None
    return {"gamma": _num(est.gamma), "gamma_sigma": _num(est.gamma_sigma), "blur_px": _num(est.blur_px),
            "n_dots": int(est.n_dots), "determined": bool(est.determined), "reason": est.reason}


def _image_dict(r) -> dict:
    fe = r.focal
    focal = None if fe is None else {
        "focal": None if not np.isfinite(fe.focal) else float(fe.focal),
        "refined": None if not np.isfinite(fe.refined) else float(fe.refined),
        "principal_point": _f(fe.principal_point), "votes": int(fe.votes), "voters": int(fe.voters),
        "reason": fe.reason}
    cam = None if r.camera is None else {"K": r.camera.K.tolist(), "dist": r.camera.dist.tolist(),
                                         "size": list(r.camera.size)}
    board = None if r.board is None else {"point_index": r.board.point_index.tolist(),
                                          "xy": r.board.xy.tolist(),
                                          "xy_ellipse": r.board.xy_ellipse.tolist()}
    return {"path": r.path, "size": [int(r.size[0]), int(r.size[1])], "reason": r.reason,
            "skipped": bool(r.skipped), "n_ellipses": int(r.n_ellipses),
            "camera_source": r.camera_source, "camera": cam, "focal": focal,
            "noise_sigma": None if not np.isfinite(r.noise_sigma) else round(float(r.noise_sigma), 3),
            "denoised": bool(r.denoised),
            "channel": getattr(r, "channel", "gray"), "response": getattr(r, "response", "linear"),
            "response_estimate": _response_dict(getattr(r, "response_estimate", None)),
            "blur_px": _num(getattr(r, "blur_px", float("nan"))),
            "rt_cam_board": _f(r.rt_cam_board), "centre_kind": r.centre_kind,
            "timings_ms": {k: round(float(v), 3) for k, v in r.timings_ms.items()},
            "cpu_ms": {k: round(float(v), 3) for k, v in getattr(r, "cpu_ms", {}).items()},
            "tags": [_tag_dict(d) for d in r.tags], "board": board}


def detections_to_dict(dets: Sequence, target, params=None, target_path: str | None = None,
                       camera=None, command: str | None = None) -> dict:
    """The JSON form of a batch (see the module docstring)."""
    from .. import __version__

    tgt = {"name": target.name, "families": sorted({t.family for t in target.tags}),
           "ids": [int(t.id) for t in target.tags], "n_points": int(len(target.points))}
    if target_path is not None:
        tgt["file"] = str(target_path)
    out = {"runecal": __version__, "format": FORMAT, "target": tgt,
           "camera": None if camera is None else camera.to_dict(),
           "params": None if params is None else asdict(params),
           "images": [_image_dict(r) for r in dets]}
    if command is not None:
        out["command"] = command
    return out


def write_detections(path, dets: Iterable, target, params=None, on_image: Callable | None = None,
                     **kw) -> int:
    """Write ``detections.json`` atomically, one image at a time.

    ``dets`` may be a generator (e.g. :func:`runecal.detect.pipeline.iter_detect_paths`): each
    detection is converted and written when it arrives and then dropped, so memory does not
    grow with the number of images. The file appears under ``path`` only once complete; it is
    the text :func:`detections_to_dict` gives as JSON (extra keywords: see there).

    Parameters
    ----------
    on_image : callable ``(ImageDetections) -> None``, optional
        Called with each detection after it is written (summary lines, overlays, counts).

    Returns
    -------
    int
        Images written.
    """
    from ..fileio import atomic_path, json_text

    head = json_text(detections_to_dict([], target, params, **kw), indent=None)
    cut = head.index('"images": []') + len('"images": [')  # top level: keys inside strings are escaped
    n = 0
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        f.write(head[:cut])
        for r in dets:
            f.write((", " if n else "") + json_text(_image_dict(r), indent=None).rstrip("\n"))
            n += 1
            if on_image is not None:
                on_image(r)
        f.write(head[cut:])
    return n


def read_detections(path) -> dict:
    """Read ``detections.json`` back as a dict (arrays as lists; see the module docstring).

    Raises
    ------
    runecal.errors.InputFileError
        If the file is missing, not JSON, or not a runecal detections file.
    """
    from ..errors import InputFileError
    from ..fileio import read_json

    d = read_json(path, what="detections file")
    if not isinstance(d, dict) or "images" not in d or not isinstance(d["images"], list):
        raise InputFileError(f"{path}: not a runecal detections file (no 'images' list)")
    for im in d["images"]:
        if not isinstance(im, dict) or "path" not in im or "tags" not in im:
            raise InputFileError(f"{path}: malformed image entry")
    return d


def draw_detections(image: np.ndarray, det, target=None) -> np.ndarray:
    """An 8-bit BGR overlay: dots (green: projected centre, red: ellipse), slots, ids.

    Parameters
    ----------
    image : (H, W) or (H, W, 3|4) array
    det : ImageDetections
    target : Target, optional
        When given, every slot of each detected tag is drawn (grey circles) from the homography.

    Returns
    -------
    (H, W, 3) uint8
    """
    import cv2

    from ..camera import distort_normalized
    from .conics import apply_h
    from .layout import layer_radii
    from .s01_image import as_gray

    g = as_gray(image, max_pixels=10 ** 9)
    vis = cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    sh = 4
    s = 1 << sh

    def P(q):
        return (int(round(q[0] * s)), int(round(q[1] * s)))

    cam = det.camera
    for d in det.tags:
        if target is not None and cam is not None:
            tag = target.tags[d.tag_index]
            th = 2 * np.pi * np.arange(43) / 43
            for rl in layer_radii(d.family) * tag.radius:
                xy = np.column_stack([tag.center[0] + rl * np.cos(th), tag.center[1] - rl * np.sin(th)])
                qu = apply_h(d.homography, xy)
                q = cam.normalized_to_pixel(distort_normalized(cam.pixel_to_normalized(qu), cam.dist))
                for p in q:
                    if np.all(np.isfinite(p)):
                        cv2.circle(vis, P(p), 3 * s, (160, 160, 160), 1, cv2.LINE_AA, sh)
        for (u, v), (ue, ve) in zip(d.xy, d.xy_ellipse):
            cv2.circle(vis, P((ue, ve)), 2 * s, (0, 0, 255), 1, cv2.LINE_AA, sh)
            cv2.drawMarker(vis, (int(round(u)), int(round(v))), (0, 220, 0), cv2.MARKER_CROSS, 6, 1)
        c = np.mean(d.xy, axis=0)
        label = f"{d.family} id {d.id} ({d.original_id}) rot {d.rotation} e{d.errors}/x{d.erasures}"
        cv2.putText(vis, label, (int(c[0]) - 120, int(c[1])), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(vis, label, (int(c[0]) - 120, int(c[1])), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    (0, 255, 255), 1, cv2.LINE_AA)
    if not det.tags:
        cv2.putText(vis, det.reason or "no tags", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.7,
                    (0, 0, 255), 2, cv2.LINE_AA)
    return vis


def write_overlay(folder, det, image, target=None) -> Path:
    """Write ``<folder>/<image stem>.detect.png`` and return its path."""
    import cv2

    from ..fileio import write_bytes

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / (Path(det.path).stem + ".detect.png")
    ok, buf = cv2.imencode(".png", draw_detections(image, det, target))
    if ok:
        write_bytes(out, buf.tobytes())
    return out
