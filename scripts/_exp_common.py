"""Shared helpers of the "case for RUNE" experiments (runecal issue 6, last part).

Used by ``scripts/exp_fig78_calibration.py``, ``scripts/exp_robustness.py`` and
``scripts/exp_pose_accuracy.py``. Nothing here is part of the ``runecal`` package: these are
small adapters around its public API (targets, renderer, detector, calibration, chessboard
path) plus the bookkeeping every experiment needs (a scratch cache outside the repository,
seeded view pools, plain OpenCV baselines, parameter tables, report headers).

Symbols: ``V`` views, ``P`` target points, ``N_i`` points seen in view ``i``.
Units: mm on targets, pixels in images, degrees in reports; pixel (0, 0) is the centre of the
top-left pixel (docs/conventions.md).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

# One thread per process: the experiments parallelise over views (``-j``) on shared cores.
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from runecal.camera import Camera, R_from_r  # noqa: E402
from runecal.targets.model import Target  # noqa: E402

__all__ = ["SCRATCH", "PARAM6", "aruco_target", "blank_card", "normal_angle_deg", "match_grid_order",
           "subset_draws", "intrinsics6", "param_errors6", "opencv_calibrate", "observations_from_lists",
           "render_cached", "ViewRecord", "code_hash", "cached_result", "rune_detect_cached", "rune_usable",
           "rough_camera", "second_pass_replaces", "chess_detect_cached", "run_tasks",
           "command_line", "git_revision", "report_header", "mean_std", "robust_summary"]

#: Scratch folder for rendered images and detections (outside the repository).
SCRATCH = Path(os.environ.get("RUNECAL_EXP", "/tmp/runecal-exp"))

#: The intrinsics the paper's Fig. 7 and 8 plot.
PARAM6 = ("fx", "fy", "cx", "cy", "k1", "k2")


# ------------------------------------------------------------------------------------------
# Targets: an ArUco marker and a blank occluding card as runecal Targets
# ------------------------------------------------------------------------------------------

def aruco_target(marker_id: int = 0, side_mm: float = 105.6, dictionary: str = "DICT_4X4_50",
                 margin_mm: float | None = None) -> Target:
    """An OpenCV ArUco marker as a runecal ``Target`` the renderer can draw.

    The renderer draws a chessboard's ``squares`` as ink, so the marker becomes a
    ``kind='chessboard'`` target whose ``squares`` are its black cells (border included) and
    whose ``corner_xyz`` are its 4 outer corners in ArUco's order: top-left, top-right,
    bottom-right, bottom-left as seen on the print (board frame: x right, y down the sheet).

    Parameters
    ----------
    marker_id : int
        Id in the dictionary.
    side_mm : float, mm
        Outer side of the marker (black border included).
    dictionary : str
        Name of a ``cv2.aruco`` predefined dictionary.
    margin_mm : float, mm, optional
        White quiet zone around the marker; default one quarter of the side.

    Returns
    -------
    Target
        ``corners_shape = (2, 2)``, ``square`` = the cell size (mm), ``meta['aruco']`` with
        the dictionary, id and bits.
    """
    import cv2

    if not side_mm > 0:
        raise ValueError(f"side_mm must be > 0, got {side_mm!r}")
    if not hasattr(cv2.aruco, dictionary):
        raise ValueError(f"unknown ArUco dictionary {dictionary!r}")
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    n_cells = d.markerSize + 2
    bits = cv2.aruco.generateImageMarker(d, int(marker_id), n_cells, borderBits=1)  # (n, n) 0 = black
    m = 0.25 * side_mm if margin_mm is None else float(margin_mm)
    s = side_mm / n_cells
    sq = []
    for r in range(n_cells):
        for c in range(n_cells):
            if bits[r, c] < 128:
                x0, y0, x1, y1 = m + c * s, m + r * s, m + (c + 1) * s, m + (r + 1) * s
                sq.append([[x0, y0], [x0, y1], [x1, y1], [x1, y0]])  # as runecal's chessboard()
    corners = np.array([[m, m, 0.0], [m + side_mm, m, 0.0], [m + side_mm, m + side_mm, 0.0], [m, m + side_mm, 0.0]])
    return Target(name=f"aruco_{dictionary}_{marker_id}_{side_mm:g}mm", kind="chessboard",
                  sheet_size=(side_mm + 2 * m, side_mm + 2 * m), corner_xyz=corners, corners_shape=(2, 2),
                  square=s, squares=np.asarray(sq, float).reshape(-1, 4, 2),
                  meta={"aruco": {"dictionary": dictionary, "id": int(marker_id), "cells": int(n_cells),
                                  "bits": (bits < 128).astype(int).tolist()}, "generator": "scripts/_exp_common.py"})


def blank_card(width_mm: float, height_mm: float) -> Target:
    """A blank sheet (no ink) used as an occluder painted in front of a target."""
    return Target(name=f"card_{width_mm:g}x{height_mm:g}", kind="chessboard", sheet_size=(width_mm, height_mm))


# ------------------------------------------------------------------------------------------
# Geometry and bookkeeping
# ------------------------------------------------------------------------------------------

def normal_angle_deg(rt_est: np.ndarray, rt_true: np.ndarray) -> float:
    """Angle (degrees) between the recovered and the true target-plane normals.

    The paper's Delta alpha (Sec. 3.1): arc-cosine of the dot product of the last columns of
    the two rotation matrices, computed as ``atan2(|n1 x n2|, n1 . n2)`` (accurate for tiny
    angles, where ``arccos`` loses half the digits). NaN when ``rt_est`` is not finite.
    """
    a = np.asarray(rt_est, float).ravel()
    if a.shape != (6,) and a.shape != (3,):
        raise ValueError(f"rt_est must be a (6,) pose or (3,) rotation, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        return float("nan")
    n1 = R_from_r(a[:3])[:, 2]
    n2 = R_from_r(np.asarray(rt_true, float).ravel()[:3])[:, 2]
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(n1, n2)), float(n1 @ n2))))


def match_grid_order(corners: np.ndarray, truth_xy: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, float]:
    """Re-order detected grid corners to the truth, over the grid's symmetries.

    A chessboard with an even number of squares along both sides (or a square one) has
    orderings OpenCV cannot tell apart; they all describe the same planar point set, so a
    calibration does not care, but comparing corners with the truth must try them.

    Parameters
    ----------
    corners : (M, 2) float, pixels
    truth_xy : (M, 2) float, pixels
    shape : (cols, rows)

    Returns
    -------
    corners : (M, 2) float, pixels
        In the truth's order.
    rms_px : float
        sqrt(mean |corner - truth|^2) for the best ordering.
    """
    cols, rows = (int(v) for v in shape)
    c = np.asarray(corners, float).reshape(rows, cols, 2)
    cands = [c, c[::-1, ::-1]]
    if cols == rows:
        t = c.transpose(1, 0, 2)
        cands += [t[::-1], t[:, ::-1], c[::-1], c[:, ::-1], t, t[::-1, ::-1]]
    best, best_e = None, np.inf
    tru = np.asarray(truth_xy, float).reshape(-1, 2)
    for k in cands:
        k = k.reshape(-1, 2)
        e = float(np.sqrt(np.mean(np.sum((k - tru) ** 2, axis=1))))
        if e < best_e:
            best, best_e = k, e
    return best, best_e


def subset_draws(n_pool: int, n: int, repeats: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``repeats`` random subsets of ``n`` distinct views out of ``n_pool`` (each sorted).

    Returns an empty list when ``n > n_pool``.
    """
    if n < 1 or repeats < 0 or n_pool < 0:
        raise ValueError(f"need n >= 1, repeats >= 0, n_pool >= 0, got {n}, {repeats}, {n_pool}")
    if n > n_pool:
        return []
    return [np.sort(rng.choice(n_pool, size=n, replace=False)) for _ in range(repeats)]


def intrinsics6(camera: Camera) -> np.ndarray:
    """(6,) float: fx, fy, cx, cy (pixels), k1, k2 of an OpenCV-model camera."""
    d = np.zeros(2)
    dist = np.asarray(camera.dist, float).ravel()
    d[:min(2, len(dist))] = dist[:2]
    return np.array([camera.fx, camera.fy, camera.cx, camera.cy, d[0], d[1]])


def param_errors6(camera: Camera, truth: Camera) -> dict[str, float]:
    """Estimate minus truth of :data:`PARAM6`."""
    return dict(zip(PARAM6, (intrinsics6(camera) - intrinsics6(truth)).tolist()))


def observations_from_lists(point_index: Sequence[np.ndarray], q: Sequence[np.ndarray], size: tuple[int, int],
                            names: Sequence[str] | None = None):
    """``runecal.calibrate.Observations`` from per-view index and pixel lists."""
    from runecal.calibrate import Observations

    return Observations(point_index=tuple(np.asarray(a, int) for a in point_index),
                        q=tuple(np.asarray(a, float).reshape(-1, 2) for a in q), image_size=tuple(size),
                        names=tuple(names) if names is not None else ())


def opencv_calibrate(point_index: Sequence[np.ndarray], q: Sequence[np.ndarray], points: np.ndarray,
                     size: tuple[int, int]) -> tuple[Camera | None, float, str]:
    """Plain ``cv2.calibrateCamera`` (Zhang + LM, opencv5, default flags), as the paper used.

    Parameters
    ----------
    point_index : V (N_i,) int
        Indices into ``points``.
    q : V (N_i, 2) float, pixels
    points : (P, 3) float, mm, board frame
    size : (width, height)

    Returns
    -------
    camera : Camera or None
        None when OpenCV fails (the reason is returned).
    rms_per_point_px : float
        OpenCV's RMS (per point).
    reason : str
    """
    import cv2

    objs = [np.ascontiguousarray(points[np.asarray(i, int)], np.float32).reshape(-1, 1, 3) for i in point_index]
    imgs = [np.ascontiguousarray(np.asarray(a, float), np.float32).reshape(-1, 1, 2) for a in q]
    if len(objs) < 2:
        return None, float("nan"), f"{len(objs)} views (OpenCV needs >= 2)"
    try:
        rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, tuple(int(v) for v in size), None, None)
    except cv2.error as e:
        return None, float("nan"), f"cv2.calibrateCamera failed: {str(e).strip().splitlines()[-1]}"
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))):
        return None, float("nan"), "cv2.calibrateCamera returned non-finite values"
    return Camera(K=K, dist=dist.ravel()[:5], size=tuple(size), name="opencv-calibrateCamera"), float(rms), ""


def mean_std(x: Iterable[float]) -> tuple[float, float, int]:
    """Mean, sample std (ddof=1; NaN for fewer than 2) and count of the finite values."""
    a = np.asarray([v for v in x if v is not None and np.isfinite(v)], float)
    if not len(a):
        return float("nan"), float("nan"), 0
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else float("nan"), int(len(a))


def robust_summary(x: Iterable[float]) -> dict[str, float]:
    """Median, 25th/75th percentile and count of the finite values (NaN when none)."""
    a = np.asarray([v for v in x if v is not None and np.isfinite(v)], float)
    if not len(a):
        return {"median": float("nan"), "p25": float("nan"), "p75": float("nan"), "n": 0}
    p25, med, p75 = np.percentile(a, [25, 50, 75])
    return {"median": float(med), "p25": float(p25), "p75": float(p75), "n": int(len(a))}


# ------------------------------------------------------------------------------------------
# Cached rendering and detection (scratch folder, keyed by everything that makes a view)
# ------------------------------------------------------------------------------------------

def _key(*parts) -> str:
    h = hashlib.sha1(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()
    return h[:16]


def _target_key(t: Target) -> str:
    return _key(t.name, t.sheet_size, t.points.round(9).tolist(), t.squares.round(9).tolist(),
                t.dot_radius.round(9).tolist())


def _camera_key(c: Camera) -> str:
    return _key(np.asarray(c.K).round(12).tolist(), np.asarray(c.dist).round(12).tolist(), list(c.size))


@dataclass(frozen=True)
class ViewRecord:
    """One rendered view in the cache.

    Attributes
    ----------
    path : str
        PNG file (8-bit grey).
    rt_cam_board : (6,) float
        True pose of the (first) target.
    point_xy : (P, 2) float, pixels
        True projected points (dots or corners) of the first target.
    point_visible : (P,) bool
    """

    path: str
    rt_cam_board: np.ndarray
    point_xy: np.ndarray
    point_visible: np.ndarray

    def image(self) -> np.ndarray:
        import cv2

        img = cv2.imread(self.path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise OSError(f"cannot read cached image {self.path}")
        return img


def render_cached(folder: str | Path, placements: Sequence[tuple[Target, np.ndarray]], camera: Camera,
                  look, seed: Sequence[int]) -> ViewRecord:
    """Render (or load from the cache) one view of ``placements`` (the first is measured).

    The file name is a hash of the targets, poses, camera, look and seed, so a changed input
    never reuses a stale image. ``seed`` seeds ``numpy.random.default_rng`` for the render.
    """
    import cv2

    from runecal.render import render_scene

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key = _key([(_target_key(t), np.asarray(rt, float).round(12).tolist()) for t, rt in placements],
               _camera_key(camera), look.to_dict(), list(seed))
    png, npz = folder / f"{key}.png", folder / f"{key}.npz"
    if png.is_file() and npz.is_file():
        z = np.load(npz)
        return ViewRecord(str(png), z["rt"], z["xy"], z["vis"])
    img, truths = render_scene(camera, [(t, np.asarray(rt, float)) for t, rt in placements], look,
                               np.random.default_rng(list(seed)))
    tr = truths[0]
    kind = placements[0][0].kind
    xy, vis = (tr.dot_xy, tr.dot_visible) if kind == "rune" else (tr.corner_xy, tr.corner_visible)
    tmp = folder / f".{key}.{os.getpid()}.png"
    cv2.imwrite(str(tmp), img)
    os.replace(tmp, png)
    tmpz = folder / f".{key}.{os.getpid()}.npz"
    np.savez(tmpz, rt=tr.rt_cam_board, xy=xy, vis=vis)
    os.replace(tmpz, npz)
    return ViewRecord(str(png), tr.rt_cam_board, xy, vis)


def rune_detect_cached(view: ViewRecord, target: Target, camera: Camera | None = None) -> dict:
    """``runecal.detect.detect_image`` on a cached view (cached next to the image).

    Returns
    -------
    dict with ``found`` (bool), ``point_index`` (N,) int, ``xy`` (N, 2) px (bias-corrected
    when a pose was known), ``xy_ellipse`` (N, 2) px, ``rt`` (6,) board pose from the detector
    (NaN when none), ``reason``, ``n_tags``, ``time_s``.
    """
    from runecal.detect import detect_image

    tag = "cam" + _camera_key(camera) if camera is not None else "nocam"
    code = code_hash(("detect", "coding", "camera.py"))
    f = Path(view.path).with_suffix(f".rune_{_key(_target_key(target), tag, code)}.npz")
    if f.is_file():
        z = np.load(f, allow_pickle=False)
        return {"found": bool(z["found"]), "point_index": z["idx"], "xy": z["xy"], "xy_ellipse": z["xye"],
                "rt": z["rt"], "reason": str(z["reason"]), "n_tags": int(z["n_tags"]), "time_s": float(z["t"])}
    t0 = time.perf_counter()
    d = detect_image(view.image(), target, camera=camera, path=view.path)
    dt = time.perf_counter() - t0
    ok = bool(d) and d.board is not None and len(d.board) > 0
    out = {"found": ok, "point_index": np.asarray(d.board.point_index, int) if ok else np.zeros(0, int),
           "xy": np.asarray(d.board.xy, float) if ok else np.zeros((0, 2)),
           "xy_ellipse": np.asarray(d.board.xy_ellipse, float) if ok else np.zeros((0, 2)),
           "rt": np.asarray(d.rt_cam_board, float) if ok and d.rt_cam_board is not None else np.full(6, np.nan),
           "reason": d.reason, "n_tags": len(d.tags), "time_s": dt}
    tmp = f.with_name(f".{f.name}.{os.getpid()}.npz")
    np.savez(tmp, found=out["found"], idx=out["point_index"], xy=out["xy"], xye=out["xy_ellipse"], rt=out["rt"],
             reason=out["reason"], n_tags=out["n_tags"], t=dt)
    os.replace(tmp, f)
    return out


def rune_usable(det: dict, min_points: int = 12) -> bool:
    """Whether a :func:`rune_detect_cached` result can enter a calibration (found, >= ``min_points`` dots)."""
    return bool(det["found"]) and len(det["point_index"]) >= min_points


def rough_camera(dets: Sequence[dict], points: np.ndarray, size: tuple[int, int]) -> Camera:
    """``runecal calibrate``'s first-pass camera: a loop-free calibration from first-pass detections.

    ``dets``: usable :func:`rune_detect_cached` results (see :func:`rune_usable`). Raises what
    ``runecal.calibrate.calibrate`` raises (``CalibrationError``, ``ValueError``) when they cannot
    be calibrated.
    """
    from runecal.calibrate import CalibrationParams, calibrate

    obs = observations_from_lists([d["point_index"] for d in dets], [d["xy"] for d in dets], size)
    return calibrate(obs, points, CalibrationParams(max_iterations=0)).camera


def second_pass_replaces(first: Sequence[dict], second: Sequence[dict]) -> list[bool]:
    """Per view, whether the second-pass detection replaces the first (``runecal calibrate``'s rule).

    ``runecal.calibrate.pipeline.second_pass_better``: the second detection must have dots, no
    fewer tags and at least 90 % of the first one's dots.
    """
    from runecal.calibrate.pipeline import second_pass_better

    if len(first) != len(second):
        raise ValueError(f"first and second pass differ in length: {len(first)} vs {len(second)}")
    return [bool(d2["found"]) and second_pass_better(d1["n_tags"], len(d1["point_index"]), d2["n_tags"],
                                                     len(d2["point_index"])) for d1, d2 in zip(first, second)]


def chess_detect_cached(view: ViewRecord, pattern: tuple[int, int], method: str) -> dict:
    """``runecal.chessboard.detect_chessboard`` (``method`` 'classic' or 'sb') on a cached view.

    Returns
    -------
    dict with ``found``, ``corners`` (M, 2) px in the truth's order (grid symmetries resolved
    with the truth, see :func:`match_grid_order`), ``corner_rms_px`` vs truth, ``reason``,
    ``time_s``.
    """
    from runecal.chessboard import ChessboardParams, detect_chessboard

    f = Path(view.path).with_suffix(f".chess_{pattern[0]}x{pattern[1]}_{method}_{code_hash(('chessboard',))}.npz")
    if f.is_file():
        z = np.load(f)
        return {"found": bool(z["found"]), "corners": z["c"], "corner_rms_px": float(z["e"]),
                "reason": str(z["reason"]), "time_s": float(z["t"])}
    t0 = time.perf_counter()
    d = detect_chessboard(view.image(), tuple(pattern), ChessboardParams(method=method), name=view.path)
    dt = time.perf_counter() - t0
    if d:
        c, e = match_grid_order(d.corners, view.point_xy, pattern)
    else:
        c, e = np.zeros((0, 2)), float("nan")
    out = {"found": bool(d), "corners": c, "corner_rms_px": e, "reason": d.reason, "time_s": dt}
    tmp = f.with_name(f".{f.name}.{os.getpid()}.npz")
    np.savez(tmp, found=out["found"], c=c, e=e, reason=d.reason, t=dt)
    os.replace(tmp, f)
    return out


_CODE_HASH: dict = {}


def code_hash(parts: Sequence[str] = ()) -> str:
    """Hash of the ``runecal`` sources (all, or the sub-packages / modules named in ``parts``).

    Cached results are reused only with the same code: calibrations are keyed on the whole
    package, detections on the detector's sub-packages. Computed once per process.
    """
    parts = tuple(parts)
    if parts not in _CODE_HASH:
        h = hashlib.sha1()
        base = ROOT / "runecal"
        files = sorted(base.rglob("*.py")) if not parts else sorted(
            f for p in parts for f in ((base / p).rglob("*.py") if (base / p).is_dir() else [base / p]))
        for f in files:
            if f.is_file():
                h.update(str(f.relative_to(ROOT)).encode())
                h.update(f.read_bytes())
        _CODE_HASH[parts] = h.hexdigest()[:16]
    return _CODE_HASH[parts]


def cached_result(folder: str | Path, key_parts, fn: Callable[[], dict]) -> dict:
    """``fn()`` (a JSON-able dict), cached under ``folder`` by ``key_parts`` and :func:`code_hash`.

    Used for calibrations, which are cheap to store and slow to redo; a change anywhere in
    ``runecal/`` (other engineers' work) invalidates the cache.
    """
    from runecal.fileio import write_json

    folder = Path(folder)
    f = folder / f"{_key(code_hash(), key_parts)}.json"
    if f.is_file():
        try:
            return json.loads(f.read_text())
        except (OSError, ValueError):
            pass
    out = fn()
    folder.mkdir(parents=True, exist_ok=True)
    write_json(f, out, indent=None)
    return json.loads(f.read_text())  # the same types as a cache hit (lists, floats)


# ------------------------------------------------------------------------------------------
# Running and reporting
# ------------------------------------------------------------------------------------------

def run_tasks(fn: Callable, tasks: Sequence, jobs: int = 1, progress: str = "") -> list:
    """``[fn(t) for t in tasks]``, in ``jobs`` forked processes when ``jobs > 1`` (order kept)."""
    tasks = list(tasks)
    t0 = time.perf_counter()
    if jobs <= 1 or len(tasks) <= 1:
        out = []
        for i, t in enumerate(tasks):
            out.append(fn(t))
            if progress and (i + 1) % max(1, len(tasks) // 10) == 0:
                print(f"  {progress}: {i + 1}/{len(tasks)} ({time.perf_counter() - t0:.0f} s)", flush=True)
        return out
    import multiprocessing as mp

    with mp.get_context("fork").Pool(int(jobs)) as pool:
        out = []
        for i, r in enumerate(pool.imap(fn, tasks, chunksize=1)):
            out.append(r)
            if progress and (i + 1) % max(1, len(tasks) // 10) == 0:
                print(f"  {progress}: {i + 1}/{len(tasks)} ({time.perf_counter() - t0:.0f} s)", flush=True)
        return out


def command_line(script: str, argv: Sequence[str]) -> str:
    """The command that regenerates a report, runnable from the repository root."""
    return " ".join([".venv/bin/python", f"scripts/{Path(script).name}"] + [shlex.quote(a) for a in argv])


def git_revision() -> str:
    """``git rev-parse --short HEAD`` plus ``+dirty`` when the code differs from it (read-only git calls).

    Only the code counts (``runecal/``, ``scripts/``, the build files): a report being rewritten by
    the run itself does not make the tree dirty.
    """
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "runecal", "scripts",
                                "setup.py", "pyproject.toml"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def report_header(title: str, command: str, seed: int, elapsed_s: float, extra: Sequence[str] = (),
                  code: str | None = None) -> list[str]:
    """Markdown lines every report starts with: title, command, seed, versions, time.

    ``code``: the :func:`code_hash` the numbers came from (default: the current code).
    """
    import cv2

    from runecal import __version__

    lines = [f"# {title}", "",
             f"Regenerate: `cd /work/main && {command}` ({elapsed_s:.0f} s on this machine, 2 shared cores; "
             f"rendered images, detections and calibrations cached under `{SCRATCH}`, so a re-run is faster; "
             "detections and calibrations are keyed on a hash of the runecal code they depend on, renders on "
             "their inputs only: delete the folder to re-render after a renderer change).", "",
             f"runecal {__version__} (git {git_revision()}), OpenCV {cv2.__version__}, numpy {np.__version__}, "
             f"Python {platform.python_version()}, runecal source hash {code or code_hash()} (other engineers are changing "
             f"runecal/ while these run: the hash names the code the numbers came from). Master seed {seed} (every random draw is "
             f"`numpy.random.default_rng` seeded from it; see the JSON for the derived seeds).", ""]
    lines += list(extra)
    return lines
