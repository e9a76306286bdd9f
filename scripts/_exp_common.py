"""Caches and report headers of the experiment scripts (not part of the ``runecal`` package).

Used by ``scripts/exp_fig78_calibration.py``, ``scripts/exp_robustness.py``,
``scripts/exp_pose_accuracy.py`` and ``scripts/bench_realism.py`` (each imports it as a
sibling module: a script's own folder is on ``sys.path`` when it runs). What the experiments
share beyond caching and reporting is in :mod:`runecal.testing`. Here: a scratch folder
outside the repository, renders cached by their inputs, detections and calibrations cached
by a hash of the runecal code they depend on, and the header every report starts with.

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
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

# One thread per process: the experiments parallelise over views (``-j``) on shared cores.
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

from runecal.camera import Camera  # noqa: E402
from runecal.targets.model import Target  # noqa: E402
from runecal.testing.metrics import match_grid_order  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

__all__ = ["SCRATCH", "render_cached", "ViewRecord", "code_hash", "cached_result", "rune_detect_cached",
           "rune_two_pass_cached", "rune_usable", "chess_detect_cached", "command_line", "git_revision",
           "report_header"]

#: Scratch folder for rendered images and detections (outside the repository).
SCRATCH = Path(os.environ.get("RUNECAL_EXP", "/tmp/runecal-exp"))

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


def _rune_record(d, time_s: float) -> dict:
    """The cached form of one ``ImageDetections`` (see :func:`rune_detect_cached`)."""
    ok = bool(d) and d.board is not None and len(d.board) > 0
    return {"found": ok, "point_index": np.asarray(d.board.point_index, int) if ok else np.zeros(0, int),
            "xy": np.asarray(d.board.xy, float) if ok else np.zeros((0, 2)),
            "xy_ellipse": np.asarray(d.board.xy_ellipse, float) if ok else np.zeros((0, 2)),
            "rt": np.asarray(d.rt_cam_board, float) if ok and d.rt_cam_board is not None else np.full(6, np.nan),
            "reason": d.reason, "n_tags": len(d.tags), "time_s": float(time_s)}


def _save_rune(f: Path, out: dict) -> None:
    tmp = f.with_name(f".{f.name}.{os.getpid()}.npz")
    np.savez(tmp, found=out["found"], idx=out["point_index"], xy=out["xy"], xye=out["xy_ellipse"], rt=out["rt"],
             reason=out["reason"], n_tags=out["n_tags"], t=out["time_s"])
    os.replace(tmp, f)


def _load_rune(f: Path) -> dict:
    z = np.load(f, allow_pickle=False)
    return {"found": bool(z["found"]), "point_index": z["idx"], "xy": z["xy"], "xy_ellipse": z["xye"],
            "rt": z["rt"], "reason": str(z["reason"]), "n_tags": int(z["n_tags"]), "time_s": float(z["t"])}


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
        return _load_rune(f)
    t0 = time.perf_counter()
    d = detect_image(view.image(), target, camera=camera, path=view.path)
    out = _rune_record(d, time.perf_counter() - t0)
    _save_rune(f, out)
    return out


def rune_two_pass_cached(views: Sequence[ViewRecord], target: Target, jobs: int = 1) -> tuple[list[dict], list[str]]:
    """``runecal calibrate``'s detection of a photo set on cached views (cached next to the images).

    The CLI's own :func:`runecal.workflows.mono.detect_two_pass` with its default parameters: a
    camera-less pass (with the lens scan when it reads too little), a loop-free calibration of
    what it read, and a second pass with that camera. The result of a view depends on the whole
    set, so the cache is keyed on every view's image, the target and the code of the whole
    package (detector and calibration).

    Returns
    -------
    detections : list of dict
        Per view, as :func:`rune_detect_cached`; ``time_s`` is the detector's CPU time of the
        pass kept.
    notes : list of str
        ``detect_two_pass``'s account of the passes.
    """
    from runecal.calibrate import CalibrationParams
    from runecal.workflows.mono import detect_two_pass

    paths = [v.path for v in views]
    key = _key(_target_key(target), paths, code_hash())
    files = [Path(p).with_suffix(f".rune2_{key}.npz") for p in paths]
    notes_file = Path(paths[0]).with_name(f"rune2_{key}.json") if paths else None
    if notes_file is not None and notes_file.is_file() and all(f.is_file() for f in files):
        return [_load_rune(f) for f in files], json.loads(notes_file.read_text())
    dets, notes = detect_two_pass(paths, target, CalibrationParams(), jobs=jobs, progress=False)
    out = [_rune_record(d, d.cpu_ms.get("total", float("nan")) / 1e3) for d in dets]
    for f, o in zip(files, out):
        _save_rune(f, o)
    if notes_file is not None:
        tmp = notes_file.with_name(f".{notes_file.name}.{os.getpid()}")
        tmp.write_text(json.dumps(list(notes)))
        os.replace(tmp, notes_file)
    return out, list(notes)


def rune_usable(det: dict, min_points: int = 12) -> bool:
    """Whether a :func:`rune_detect_cached` result can enter a calibration (found, >= ``min_points`` dots)."""
    return bool(det["found"]) and len(det["point_index"]) >= min_points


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
# Reporting
# ------------------------------------------------------------------------------------------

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
             f"Regenerate: `{command}` ({elapsed_s:.0f} s on this machine, 2 shared cores; "
             f"rendered images, detections and calibrations cached under `{SCRATCH}`, so a re-run is faster; "
             "detections and calibrations are keyed on a hash of the runecal code they depend on, renders on "
             "their inputs only: delete the folder to re-render after a renderer change).", "",
             f"runecal {__version__} (git {git_revision()}), OpenCV {cv2.__version__}, numpy {np.__version__}, "
             f"Python {platform.python_version()}, runecal source hash {code or code_hash()} (other engineers are changing "
             f"runecal/ while these run: the hash names the code the numbers came from). Master seed {seed} (every random draw is "
             f"`numpy.random.default_rng` seeded from it; see the JSON for the derived seeds).", ""]
    lines += list(extra)
    return lines
