"""Speed as a user meets it: whole processes of the real ``runecal`` CLI -> reports/speed.md + .json.

    .venv/bin/python scripts/bench_speed.py [--quick] [--workdir DIR] [--repeats N]

Every figure is a subprocess run of the installed ``runecal`` console script (or of a plain
OpenCV script for the chessboard baseline), timed from outside: wall clock, and CPU = user +
system time of the child and every worker it waited for (``os.wait4``), so CPU is what the work costs whatever else runs on the machine; the wall
time is inflated by other jobs (the load average at start and end is recorded). Peak memory
is ``ru_maxrss`` of the largest process of the run (same call). Bytecode is cached (in
``WORKDIR/pycache``) as after ``pip install``, and one unrecorded run precedes each series.

Parts:

A. Start-up: ``python -c pass``, ``python -c "import cv2, numpy"``, ``runecal --version``,
   ``runecal detect --help``, a one-image ``runecal detect`` (1280x960, no camera, -j 1) with
   the detection's own CPU time (``cpu_ms.total`` in detections.json).
B. Sessions (builtin strong lens, k1 = -0.35, 1280x960, RUNE-129 A4 six-tag board, blur 0.6 px,
   noise 2): ``runecal calibrate`` with the defaults on 30 views (repeated) and 100 views (once),
   projection error vs truth; OpenCV's best chessboard pipeline (findChessboardCornersSB with
   ACCURACY | EXHAUSTIVE | NORMALIZE_IMAGE, calibrateCamera, 5 coefficients) on an A4 9x6
   chessboard rendered at the same 30 poses with the same look.
C. Detection runs: ``runecal detect -j <cores>`` without a camera on 10 and 300 image entries
   (the 100 views listed three times): images/s, CPU per image, peak memory of the largest
   process; per-image CPU spread (median, p90, max) of the 100 distinct views (the camera-less
   worst case) and, in-process, the same 30 views with the ring search's failure budget
   ``RingParams.max_failures`` 2 (the default is 0: no budget) for the recall / time trade-off.
D. Large photos: one board view at 12 MP (4000x3000) and 24 MP (6000x4000), same lens scaled:
   warm per-image CPU of ``detect_image`` in-process (median of the repeats), and one
   whole-process ``runecal detect`` each (wall, CPU, peak memory = memory per worker);
   ``findChessboardCornersSB`` on the chessboard at the same pose. Dot sizes: one RUNE-129 tag
   at 24 MP at four distances (outer dots 30 to 210 px across), dots read per dot diameter.

Rendered sessions are cached in WORKDIR (default /tmp/runecal_bench_speed) and reused.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from runecal import __version__  # noqa: E402
from runecal.fileio import write_json, write_text  # noqa: E402

RUNECAL = str(Path(sys.executable).with_name("runecal"))
SEED = 17
N_SESSION = 100
BIG = {"12MP": (4000, 3000), "24MP": (6000, 4000)}
DOT_DISTANCES_MM = (1500.0, 600.0, 300.0, 215.0, 150.0, 110.0)

# --------------------------------------------------------------------------------------------
# whole-process measurement
# --------------------------------------------------------------------------------------------


def _env(workdir: Path) -> dict:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(workdir / "pycache")
    env.pop("RUNECAL_JOBS", None)
    return env


def run_once(cmd: list[str], env: dict, cwd: Path | None = None) -> dict:
    """One subprocess: wall s; CPU s = user + sys of it and every descendant it waited for, and
    the peak RSS (MiB) of the largest of those processes, both from ``os.wait4``."""
    import tempfile

    with tempfile.TemporaryFile() as fo, tempfile.TemporaryFile() as fe:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=fo, stderr=fe)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        fo.seek(0), fe.seek(0)
        out, err = fo.read().decode(errors="replace"), fe.read().decode(errors="replace")
    if p.returncode != 0:
        raise RuntimeError(f"{shlex.join(cmd)} failed ({p.returncode}): {err[-2000:]}")
    return {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "max_rss_mib": ru.ru_maxrss / 1024.0,
            "stdout": out, "stderr": err}


def series(cmd: list[str], env: dict, repeats: int, cwd: Path | None = None, warmup: bool = True,
           after=None) -> dict:
    """``repeats`` runs after one unrecorded warm-up; medians and every run."""
    if warmup:
        run_once(cmd, env, cwd)
    runs = []
    for _ in range(repeats):
        r = run_once(cmd, env, cwd)
        if after is not None:
            r.update(after(r))
        runs.append(r)
    keep = [{k: v for k, v in r.items() if k not in ("stdout", "stderr")} for r in runs]
    med = {k: float(np.median([r[k] for r in keep])) for k in keep[0] if isinstance(keep[0][k], (int, float))}
    return {"command": shlex.join(cmd), "repeats": repeats, "median": med, "runs": keep,
            "last_stdout": runs[-1]["stdout"][-3000:]}


# --------------------------------------------------------------------------------------------
# sessions (rendered once, cached)
# --------------------------------------------------------------------------------------------


def _scaled_camera(size):
    from runecal.camera import Camera, builtin_camera

    b = builtin_camera("strong")
    s = size[0] / b.size[0]
    K = b.K.copy()
    K[:2, :2] *= s
    K[0, 2] = (b.K[0, 2] + 0.5) * s - 0.5
    K[1, 2] = (b.K[1, 2] + 0.5) * size[1] / b.size[1] - 0.5
    return Camera(K=K, dist=b.dist.copy(), size=tuple(size), name=f"strong scaled to {size[0]}x{size[1]}")


def _write_images(folder: Path, target, cam, poses, look, seed: int, tag: int):
    import cv2

    from runecal.camera import write_camera
    from runecal.render import render_view
    from runecal.targets.model import write_target

    folder.mkdir(parents=True, exist_ok=True)
    write_target(folder / "target.json", target)
    write_camera(folder / "camera.yaml", cam)
    for i, rt in enumerate(poses):
        f = folder / f"view_{i:03d}.png"
        if not f.exists():
            img, _ = render_view(target, cam, rt, look, np.random.default_rng([seed, i, tag]))
            cv2.imwrite(str(f), img)
    np.save(folder / "poses.npy", poses)


def make_sessions(workdir: Path, n_session: int) -> dict:
    from runecal.camera import builtin_camera
    from runecal.render import Look, sample_poses
    from runecal.targets.layout import chessboard, rune_board, rune_tag

    cam = builtin_camera("strong")
    rune = rune_board(family="rune129", sheet="A4")
    chess = chessboard(inner=(9, 6), square=25.0, sheet="A4")
    look = Look(blur_sigma_px=0.6, noise_sigma=2.0)
    poses = sample_poses(cam, rune, n_session, np.random.default_rng(SEED))
    s = {"strong": workdir / f"strong{n_session}", "strong30": workdir / "strong30", "chess30": workdir / "chess30"}
    _write_images(s["strong"], rune, cam, poses, look, SEED, 0)
    s["strong30"].mkdir(exist_ok=True)
    for name in ["target.json", "camera.yaml"] + [f"view_{i:03d}.png" for i in range(30)]:
        link = s["strong30"] / name
        if not link.exists():
            link.symlink_to(s["strong"] / name)
    _write_images(s["chess30"], chess, cam, poses[:30], look, SEED, 1)
    # large photos: the board filling a good part of the frame, 20 deg tilt
    for key, size in BIG.items():
        big = _scaled_camera(size)
        rt = sample_poses(big, rune, 1, np.random.default_rng(SEED + 1), distance=(420.0, 420.0),
                          tilt_deg=(20.0, 20.0), coverage="centre", out_of_frame_fraction=0.0)
        s[f"board{key}"] = workdir / f"board{key}"
        s[f"chess{key}"] = workdir / f"chess{key}"
        _write_images(s[f"board{key}"], rune, big, rt, look, SEED, 2)
        _write_images(s[f"chess{key}"], chess, big, rt, look, SEED, 3)
    # dot sizes: one RUNE-129 tag (R = 95 mm), fronto-parallel on the axis, at 24 MP; at the
    # nearest distance the whole tag just fits the frame height (outer dots ~210 px across)
    tag = rune_tag("rune129", radius=95.0)
    big = _scaled_camera(BIG["24MP"])
    c = np.asarray(tag.tags[0].center)
    rts = [np.r_[0.0, 0.0, 0.0, -c[0], -c[1], z] for z in DOT_DISTANCES_MM]
    s["dots24MP"] = workdir / "dots24MP"
    _write_images(s["dots24MP"], tag, big, np.array(rts), look, SEED, 4)
    return s


# --------------------------------------------------------------------------------------------
# parts
# --------------------------------------------------------------------------------------------


def _detections(path: Path) -> dict:
    return json.loads(path.read_text())


def part_a(s, env, repeats, out: Path) -> dict:
    img = s["strong"] / "view_000.png"
    det = out / "one.json"
    res = {
        "python": series([sys.executable, "-c", "pass"], env, repeats),
        "import_cv2_numpy": series([sys.executable, "-c", "import cv2, numpy"], env, repeats),
        "version": series([RUNECAL, "--version"], env, repeats),
        "detect_help": series([RUNECAL, "detect", "--help"], env, repeats),
        "detect_one": series([RUNECAL, "detect", "--target", str(s["strong"] / "target.json"), str(img), "-o", str(det),
                              "-j", "1", "--no-progress"], env, repeats,
                             after=lambda r: {"detection_cpu_s": _detections(det)["images"][0]["cpu_ms"]["total"] / 1e3}),
    }
    return res


_CHESS = r"""
import json, sys, cv2, numpy as np
from pathlib import Path
files = sorted(Path(sys.argv[1]).glob("view_*.png"))
cols, rows, sq = 9, 6, 25.0
obj = np.zeros((cols * rows, 3), np.float32)
obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * sq
flags = cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_NORMALIZE_IMAGE
objs, imgs, size = [], [], None
for f in files:
    g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
    size = g.shape[::-1]
    ok, c = cv2.findChessboardCornersSB(g, (cols, rows), flags=flags)
    if ok:
        objs.append(obj); imgs.append(c.reshape(-1, 1, 2).astype(np.float32))
out = {"views": len(files), "found": len(objs)}
if len(objs) >= 3 and sys.argv[2] == "calibrate":
    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None)
    out.update(rms=rms, K=K.tolist(), dist=dist.ravel()[:5].tolist(), size=list(size))
print(json.dumps(out))
"""


def _cal_error(cam_yaml: Path, truth_yaml: Path) -> float:
    from runecal.calibrate import projection_error_vs_truth
    from runecal.camera import read_camera

    return float(projection_error_vs_truth(read_camera(cam_yaml), read_camera(truth_yaml))[0])


def _cal_after(cam_yaml: Path, truth_yaml: Path) -> dict:
    """A calibrate run's projection error and its own per-stage timings (camera.json)."""
    t = json.loads(cam_yaml.with_suffix(".json").read_text()).get("timings", {})
    out = {"projection_error_px": _cal_error(cam_yaml, truth_yaml)}
    for stage in ("detect", "calibrate"):
        for k in ("wall_s", "cpu_s"):
            if stage in t and k in t[stage]:
                out[f"{stage}_{k}"] = float(t[stage][k])
    return out


def _chess_error(stdout: str, truth_yaml: Path) -> dict:
    from runecal.calibrate import projection_error_vs_truth
    from runecal.camera import Camera, read_camera

    d = json.loads(stdout.strip().splitlines()[-1])
    if "K" not in d:
        return {"found": d["found"], "projection_error_px": float("nan")}
    cam = Camera(K=np.array(d["K"]), dist=np.array(d["dist"]), size=tuple(d["size"]))
    return {"found": d["found"], "projection_error_px": float(projection_error_vs_truth(cam, read_camera(truth_yaml))[0])}


def part_b(s, env, repeats, out: Path, extras: set) -> dict:
    res = {}
    cam30 = out / "cal30" / "camera.yaml"
    res["calibrate30"] = series([RUNECAL, "calibrate", "--target", str(s["strong30"] / "target.json"), str(s["strong30"]),
                                 "-o", str(cam30), "--quiet", "--force"], env, repeats, warmup=False,
                                after=lambda r: _cal_after(cam30, s["strong30"] / "camera.yaml"))
    res["chessboard30"] = series([sys.executable, "-c", _CHESS, str(s["chess30"]), "calibrate"], env, repeats, warmup=False,
                                 after=lambda r: _chess_error(r["stdout"], s["chess30"] / "camera.yaml"))
    if "calibrate100" in extras:
        cam100 = out / "cal100" / "camera.yaml"
        res["calibrate100"] = series([RUNECAL, "calibrate", "--target", str(s["strong"] / "target.json"), str(s["strong"]),
                                      "-o", str(cam100), "--quiet", "--force"], env, 1, warmup=False,
                                     after=lambda r: _cal_after(cam100, s["strong"] / "camera.yaml"))
    if "demo" in extras:
        res["demo"] = series([RUNECAL, "demo", "-o", str(out / "demo")], env, 1, warmup=False)
    return res


def part_c(s, env, out: Path, jobs: int, n_big: int) -> dict:
    files = sorted(str(p) for p in s["strong"].glob("view_*.png"))
    res = {}
    for n in (10, n_big):
        lst = (files * (n // len(files) + 1))[:n]
        det = out / f"det{n}.json"
        cmd = [RUNECAL, "detect", "--target", str(s["strong"] / "target.json"), *lst, "-o", str(det),
               "-j", str(jobs), "--no-progress", "--force"]
        r = run_once(cmd, env)
        r.pop("stdout"), r.pop("stderr")
        d = _detections(det)
        ims = d["images"]
        cpu = np.array([im["cpu_ms"]["total"] for im in ims]) / 1e3
        r.update(images=n, images_per_s=n / r["wall_s"], cpu_per_image_s=r["cpu_s"] / n,
                 json_mib=det.stat().st_size / 2 ** 20, tags=int(sum(len(im["tags"]) for im in ims)))
        if n == n_big:
            k = min(len(files), n)
            c = cpu[:k]
            r["distinct"] = {"views": k, "views_read": int(sum(bool(im["tags"]) for im in ims[:k])),
                             "tags": int(sum(len(im["tags"]) for im in ims[:k])),
                             "dots": int(sum(len((im["board"] or {}).get("point_index", [])) for im in ims[:k])),
                             "detect_cpu_median_s": float(np.median(c)), "detect_cpu_p90_s": float(np.percentile(c, 90)),
                             "detect_cpu_max_s": float(c.max()), "max_over_median": float(c.max() / np.median(c)),
                             "slowest10_share": float(np.sort(c)[-10:].sum() / c.sum()),
                             "views_above_3x_median": int((c > 3 * np.median(c)).sum())}
        res[f"detect{n}"] = r
    return res


def part_c_budget(s, n_views: int = 30) -> dict:
    """In-process: the first ``n_views`` views without a camera, ring-search failure budget
    (``max_failures``) 0 and 2, and (``"as_read"``) every reading verified as soon as it is read
    (``strong_fraction`` 0, no ``weak_failures`` limit); dots farther than 3 px from their
    true projection are counted as wrong."""
    from dataclasses import replace

    from runecal.camera import read_camera
    from runecal.detect.pipeline import DetectParams, detect_image
    from runecal.imageio import read_image
    from runecal.targets.model import read_target

    target = read_target(s["strong"] / "target.json")
    cam = read_camera(s["strong"] / "camera.yaml")
    poses = np.load(s["strong"] / "poses.npy")
    files = sorted(s["strong"].glob("view_*.png"))[:n_views]
    imgs = [read_image(f) for f in files]
    detect_image(imgs[0], target)  # warm
    dp = DetectParams()
    out = {}
    for name, rp in (("0", dp.rings), ("2", replace(dp.rings, max_failures=2)),
                     ("as_read", replace(dp.rings, strong_fraction=0.0, weak_failures=0))):
        p = replace(dp, rings=rp)
        c, tags, views, dots, wrong = [], 0, 0, 0, 0
        for i, img in enumerate(imgs):
            d = detect_image(img, target, params=p)
            c.append(d.cpu_ms["total"] / 1e3)
            tags += len(d.tags)
            views += bool(d.tags)
            truth = cam.project_board(poses[i], target.dot_xyz)
            for t in d.tags:
                dots += len(t)
                wrong += int((np.linalg.norm(t.xy_ellipse - truth[t.dot_index], axis=1) > 3).sum())
        c = np.array(c)
        out[name] = {"views": len(imgs), "views_read": views, "tags": tags, "dots": dots, "wrong_dots": wrong,
                     "cpu_median_s": float(np.median(c)), "cpu_p90_s": float(np.percentile(c, 90)),
                     "cpu_max_s": float(c.max()), "max_over_median": float(c.max() / np.median(c)),
                     "cpu_total_s": float(c.sum())}
    return out


def part_d(s, env, out: Path, repeats: int, sb: bool) -> dict:
    from runecal.detect.pipeline import detect_image
    from runecal.imageio import read_image
    from runecal.targets.model import read_target

    res = {}
    for key in BIG:
        folder = s[f"board{key}"]
        target = read_target(folder / "target.json")
        img = read_image(folder / "view_000.png")
        detect_image(img, target)  # warm
        cpu, tags = [], 0
        for _ in range(repeats):
            d = detect_image(img, target)
            cpu.append(d.cpu_ms["total"] / 1e3)
            tags = len(d.tags)
        det = out / f"big{key}.json"
        cmd = [RUNECAL, "detect", "--target", str(folder / "target.json"), str(folder / "view_000.png"), "-o", str(det),
               "-j", "1", "--no-progress", "--force"]
        whole = run_once(cmd, env)
        whole.pop("stdout"), whole.pop("stderr")
        r = {"size": list(BIG[key]), "warm_cpu_median_s": float(np.median(cpu)), "warm_cpu_runs_s": cpu, "tags": tags,
             "tags_in_target": len(target.tags), "whole_process": whole}
        if sb:
            c = run_once([sys.executable, "-c", _CHESS, str(s[f"chess{key}"]), "detect"], env)
            r["chessboard_sb"] = {"wall_s": c["wall_s"], "cpu_s": c["cpu_s"],
                                  "found": json.loads(c["stdout"].strip().splitlines()[-1])["found"]}
        res[key] = r
    # dot sizes at 24 MP: without a camera (the pinhole guess) and with the true one (k1 = -0.35)
    from runecal.camera import read_camera, transform_points

    folder = s["dots24MP"]
    target = read_target(folder / "target.json")
    cam = read_camera(folder / "camera.yaml")
    poses = np.load(folder / "poses.npy")
    rows = []
    for i, rt in enumerate(poses):
        img = read_image(folder / f"view_{i:03d}.png")
        d = detect_image(img, target)
        dc = detect_image(img, target, camera=cam)
        z = transform_points(rt, target.dot_xyz)[:, 2]
        diam = 2 * target.dot_radius * cam.fx / z
        outer = target.dot_layer == target.dot_layer.max()
        q = cam.project_board(rt, target.dot_xyz)
        h, w = img.shape[:2]
        r = diam / 2
        in_frame = (q[:, 0] - r > 3) & (q[:, 0] + r < w - 4) & (q[:, 1] - r > 3) & (q[:, 1] + r < h - 4)
        # an ellipse found for a dot: its centre within a tenth of the dot's radius of the projected
        # centre (under k1 = -0.35 a 400 px dot's ellipse centre is up to ~2 px off it)
        found = 0
        if d.ellipses is not None and len(d.ellipses):
            near = np.linalg.norm(d.ellipses.center[:, None] - q[None], axis=-1).min(0)
            found = int((in_frame & (near < np.maximum(0.1 * r, 1.0))).sum())
        err = None
        if dc.board is not None and len(dc.board):
            e = np.linalg.norm(dc.board.xy - q[dc.board.point_index], axis=1)
            err = [float(np.median(e)), float(e.max())]
        rows.append({"distance_mm": float(rt[5]), "outer_dot_diameter_px": float(np.median(diam[outer])),
                     "dot_diameter_range_px": [float(diam.min()), float(diam.max())],
                     "dots": int(len(target.dot_xyz)), "dots_in_frame": int(in_frame.sum()), "dots_found": found,
                     "dots_read": 0 if d.board is None else int(len(d.board)),
                     "tags": len(d.tags), "cpu_s": d.cpu_ms["total"] / 1e3, "reason": d.reason,
                     "dots_read_camera": 0 if dc.board is None else int(len(dc.board)),
                     "cpu_camera_s": dc.cpu_ms["total"] / 1e3, "centre_error_camera_px": err})
    res["dot_sizes_24MP"] = rows
    return res


# --------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------


def _machine() -> dict:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = Path("/proc/meminfo").read_text().splitlines()[0].split(":", 1)[1].split()[0]
        mem = f"{int(kb) / 2 ** 20:.1f} GiB RAM"
    except OSError:
        pass
    return {"nproc": os.cpu_count(), "process_cpu_count": getattr(os, "process_cpu_count", os.cpu_count)(),
            "cpu_model": model, "memory": mem, "platform": platform.platform(), "python": platform.python_version()}


def _git() -> dict:
    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=30).stdout
        except OSError:
            return ""

    dirty = [ln[3:] for ln in git("status", "--porcelain", "--", "runecal").splitlines() if len(ln) > 3]
    return {"head": git("rev-parse", "HEAD").strip(), "uncommitted_runecal_files": dirty}


def _ok(x: bool) -> str:
    return "met" if x else "**not met**"


def _wall_bound(run: dict, cores: int, target: float) -> str:
    """What a run's CPU says about its wall time on idle cores (a lower bound, not a measurement)."""
    lo = run["cpu_s"] / cores
    return (f"{run['cpu_s']:.1f} s CPU: at least {lo:.1f} s wall on {cores} idle cores, "
            + ("so the CPU alone does not rule the target out" if lo <= target else "so the CPU alone rules the target out"))


def render_md(R: dict) -> str:
    A, B, C, D = R.get("A", {}), R.get("B", {}), R.get("C", {}), R.get("D", {})
    m = R["machine"]
    dirty = R["git"]["uncommitted_runecal_files"]
    L = ["# Speed (whole processes of the real CLI)", "",
         f"runecal {R['runecal']}, commit {R['git']['head'][:10]}"
         + (f" (files changed in the checkout at the start, by work in progress: {', '.join(dirty)})" if dirty else "")
         + f"; {R['date']}; regenerate with `.venv/bin/{R['command']}` ({R['elapsed_s']:.0f} s). "
         f"Raw numbers: reports/speed.json.", "",
         f"Machine: {m['nproc']} cores ({m['cpu_model'] or 'unknown CPU'}), {m['memory']}, {m['platform']}, "
         f"Python {m['python']}. Load average (1, 5, 15 min) at the start "
         f"{', '.join(f'{x:.1f}' for x in R['load_start'])}, at the end {', '.join(f'{x:.1f}' for x in R['load_end'])}: "
         f"the machine was shared, so **CPU time (user + system of the process and its workers) is the primary "
         f"figure**; wall time is what a user of this shared machine waited and is inflated by the other jobs "
         f"(on an idle machine, wall is about CPU / min(workers, cores) for the parallel parts).", "",
         f"Each series: one unrecorded warm-up run, then the median of the runs stated; bytecode cached as after "
         f"pip install. `-j` defaults to the machine's cores ({m['process_cpu_count']} here).", ""]
    if A:
        imp = A["import_cv2_numpy"]["median"]["cpu_s"]
        one = A["detect_one"]["median"]
        L += ["## A. Start-up", "", "| command | runs | wall s | CPU s |", "|---|---|---|---|"]
        for k, label in (("python", "python -c pass"), ("import_cv2_numpy", 'python -c "import cv2, numpy"'),
                         ("version", "runecal --version"), ("detect_help", "runecal detect --help"),
                         ("detect_one", "runecal detect, one 1280x960 image, no camera, -j 1")):
            s = A[k]
            L.append(f"| `{label}` | {s['repeats']} | {s['median']['wall_s']:.3f} | {s['median']['cpu_s']:.3f} |")
        budget = 2 * imp + one["detection_cpu_s"]
        L += ["", f"- `--version` / `detect --help` <= 0.3 s: wall {A['version']['median']['wall_s']:.3f} / "
                  f"{A['detect_help']['median']['wall_s']:.3f} s, CPU {A['version']['median']['cpu_s']:.3f} / "
                  f"{A['detect_help']['median']['cpu_s']:.3f} s: "
                  f"{_ok(max(A['version']['median']['cpu_s'], A['detect_help']['median']['cpu_s']) <= 0.3)} (CPU).",
              f"- one-image detect <= 2 x import(cv2, numpy) + the detection: {one['cpu_s']:.3f} s CPU vs "
              f"2 x {imp:.3f} + {one['detection_cpu_s']:.3f} = {budget:.3f} s: {_ok(one['cpu_s'] <= budget)}. "
              f"The rest of a one-image run is importing runecal's detector (numpy, cv2, its compiled kernels) and "
              f"the tables built on a process's first decode (the GF(7^6) field of the RUNE-129 code).", ""]
    if B:
        c30, cb = B["calibrate30"], B["chessboard30"]
        L += ["## B. Calibration sessions (strong lens, 1280x960, defaults)", "",
              "| run | runs | wall s | CPU s | projection error vs truth, px |", "|---|---|---|---|---|"]
        L.append(f"| `runecal calibrate`, 30 views | {c30['repeats']} | {c30['median']['wall_s']:.1f} | "
                 f"{c30['median']['cpu_s']:.1f} | {c30['median']['projection_error_px']:.4f} |")
        if "calibrate100" in B:
            c100 = B["calibrate100"]
            L.append(f"| `runecal calibrate`, 100 views | 1 | {c100['median']['wall_s']:.1f} | {c100['median']['cpu_s']:.1f} | "
                     f"{c100['median']['projection_error_px']:.4f} |")
        if "demo" in B:
            L.append(f"| `runecal demo` (renders 20 views, then as calibrate) | 1 | {B['demo']['median']['wall_s']:.1f} | "
                     f"{B['demo']['median']['cpu_s']:.1f} | see its output |")
        L.append(f"| OpenCV SB + calibrateCamera, 9x6 chessboard, same 30 poses | {cb['repeats']} | "
                 f"{cb['median']['wall_s']:.1f} | {cb['median']['cpu_s']:.1f} | {cb['median']['projection_error_px']:.4f} "
                 f"({int(cb['runs'][-1]['found'])}/30 views found) |")
        L += ["", f"- RUNE / OpenCV CPU on the same 30 poses: {c30['median']['cpu_s'] / cb['median']['cpu_s']:.2f}x "
                  f"(projection error {c30['median']['projection_error_px'] / cb['median']['projection_error_px']:.3f}x).",
              f"- 30 views <= 6 s wall: {c30['median']['wall_s']:.1f} s wall here: "
              f"{_ok(c30['median']['wall_s'] <= 6)} ({_wall_bound(c30['median'], m['process_cpu_count'], 6)})."]
        if "calibrate100" in B:
            c100 = B["calibrate100"]["median"]
            L.append(f"- 100 views <= 18 s wall: {c100['wall_s']:.1f} s wall here: {_ok(c100['wall_s'] <= 18)} "
                     f"({_wall_bound(c100, m['process_cpu_count'], 18)}).")
        split = [(n, B[k]["median"]) for n, k in (("30 views", "calibrate30"), ("100 views", "calibrate100"))
                 if k in B and "detect_cpu_s" in B[k]["median"]]
        if split:
            L += ["", "Where a calibrate run's time goes (its camera.json `timings`; detect = both detection passes, "
                  "calibrate = the solves, the deformation model, the noise model and the re-localisation loop):", "",
                  "| run | detect wall s | detect CPU s | calibrate wall s | calibrate CPU s |", "|---|---|---|---|---|"]
            L += [f"| {n} | {x['detect_wall_s']:.1f} | {x['detect_cpu_s']:.1f} | {x['calibrate_wall_s']:.1f} | "
                  f"{x['calibrate_cpu_s']:.1f} |" for n, x in split]
        L.append("")
    if C:
        L += ["## C. Detection runs (`runecal detect`, no camera, -j = cores)", "",
              "| image entries | wall s | CPU s | images/s (wall) | CPU s/image | peak RSS of the largest process, MiB | detections.json MiB |",
              "|---|---|---|---|---|---|---|"]
        for k in sorted((k for k in C if k.startswith("detect")), key=lambda k: C[k]["images"]):
            r = C[k]
            L.append(f"| {r['images']} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['images_per_s']:.2f} | "
                     f"{r['cpu_per_image_s']:.3f} | {r['max_rss_mib']:.0f} | {r['json_mib']:.1f} |")
        big = max((C[k] for k in C if k.startswith("detect")), key=lambda r: r["images"])
        small = min((C[k] for k in C if k.startswith("detect")), key=lambda r: r["images"])
        L += ["", f"- Flat memory: peak {small['max_rss_mib']:.0f} MiB at {small['images']} images, "
                  f"{big['max_rss_mib']:.0f} MiB at {big['images']}: "
                  f"{_ok(big['max_rss_mib'] <= 1.1 * small['max_rss_mib'] + 10)} (results are streamed to the file).",
              f"- Throughput at -j {R['jobs']}: {big['images_per_s']:.2f} images/s wall on the shared machine, "
              f"{big['images'] / big['cpu_s']:.2f} images per CPU second.", ""]
        dd = big.get("distinct")
        if dd:
            L += [f"Worst case without a camera ({dd['views']} distinct strong-lens views, CPU of each detection, "
                  f"`cpu_ms.total`): median {dd['detect_cpu_median_s']:.3f} s, p90 {dd['detect_cpu_p90_s']:.3f} s, "
                  f"max {dd['detect_cpu_max_s']:.3f} s = {dd['max_over_median']:.1f}x the median "
                  f"({dd['views_above_3x_median']} views above 3x; the 10 slowest are "
                  f"{100 * dd['slowest10_share']:.0f} % of the run); {dd['views_read']}/{dd['views']} views read, "
                  f"{dd['tags']} tags, {dd['dots']} dots. No image above 3x the median: "
                  f"{_ok(dd['views_above_3x_median'] == 0)}.", ""]
        bud = C.get("budget")
        if bud:
            L += [f"Ring-search failure budget (`RingParams.max_failures`) on the first {bud['0']['views']} of those views, in-process:", "",
                  "| max_failures | views read | tags | CPU median s | CPU max s | max / median | CPU total s |",
                  "|---|---|---|---|---|---|---|"]
            names = {"0": "0 (default)", "2": "2", "as_read": "0, every reading verified as read"}
            for k, v in bud.items():
                L.append(f"| {names.get(k, k)} | {v['views_read']}/{v['views']} | {v['tags']} | "
                         f"{v['cpu_median_s']:.3f} | {v['cpu_max_s']:.2f} | {v['max_over_median']:.1f} | {v['cpu_total_s']:.1f} |")
            L += ["", "The default order verifies the readings that hold most of a tag first (`RingParams."
                  "strong_fraction`) and the others after every pair is read, until `RingParams.weak_failures` fail "
                  "in a row; the `as read` row verifies each reading as it comes (the order before that). A failure "
                  "budget bounds the worst case further but loses tags that are read only after many failed readings "
                  "(a pinhole guess under k1 = -0.35), so `runecal detect` has none (0); `runecal calibrate` uses 2 "
                  "in its camera-less first pass and reads the images again with the rough camera.", ""]
    if D:
        L += ["## D. Large photos (one board view; lens scaled from the strong one)", "",
              "| size | warm CPU s/image (median) | tags | whole `runecal detect` wall s | CPU s | peak RSS MiB (memory per worker) | OpenCV SB CPU s (found) |",
              "|---|---|---|---|---|---|---|"]
        for key in BIG:
            r = D[key]
            sb = r.get("chessboard_sb")
            L.append(f"| {key} ({r['size'][0]}x{r['size'][1]}) | {r['warm_cpu_median_s']:.3f} | {r['tags']}/{r['tags_in_target']} | "
                     f"{r['whole_process']['wall_s']:.2f} | {r['whole_process']['cpu_s']:.2f} | "
                     f"{r['whole_process']['max_rss_mib']:.0f} | "
                     + (f"{sb['cpu_s']:.1f} ({sb['found']}/1)" if sb else "-") + " |")
        L += ["", f"- 12 MP <= 0.120 s CPU warm: {D['12MP']['warm_cpu_median_s']:.3f} s: {_ok(D['12MP']['warm_cpu_median_s'] <= 0.12)}; "
                  f"24 MP <= 0.200 s: {D['24MP']['warm_cpu_median_s']:.3f} s: {_ok(D['24MP']['warm_cpu_median_s'] <= 0.2)}.", "",
              "Dot sizes (one RUNE-129 tag, R = 95 mm, fronto-parallel, 24 MP, the strong lens scaled, k1 = -0.35; "
              "`EllipseParams` defaults: `max_axis_px` None, no limit but the image, `block_size_px` 61). In frame: "
              "dots wholly inside the image (closer than 215 mm the tag overflows it); found: an ellipse within a "
              "tenth of the radius of the projected centre; read: dots of the decoded tag, without a camera (the "
              "pinhole guess) and with the true camera; centre error: read dots with the camera vs the truth:", "",
              "| distance mm | outer dot diameter px | all dots' diameters px | dots in frame / printed | found | "
              "read, no camera | CPU s | read, camera | CPU s | centre error median / max px |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        for r in D["dot_sizes_24MP"]:
            err = r.get("centre_error_camera_px")
            L.append(f"| {r['distance_mm']:.0f} | {r['outer_dot_diameter_px']:.0f} | {r['dot_diameter_range_px'][0]:.0f}-"
                     f"{r['dot_diameter_range_px'][1]:.0f} | {r['dots_in_frame']}/{r['dots']} | {r['dots_found']} | "
                     f"{r['dots_read']} | {r['cpu_s']:.2f} | {r['dots_read_camera']} | {r['cpu_camera_s']:.2f} | "
                     + (f"{err[0]:.3f} / {err[1]:.3f}" if err else "-") + " |")
        L.append("")
    L += ["## Where the time goes", "",
          "- Sessions: `runecal calibrate` runs the camera-less detection on 6 images spread over the session "
          "(twice as many while they read fewer than 5 views), a rough solve, the detection with that camera of "
          "every image (the dot stages reused where the first pass ran), then the re-localisation loop "
          "(`refine_dots` per view in worker processes, its Gauss-Newton evaluation compiled in "
          "runecal/_native/_chordink.c; after its first pass a probe re-measures a sixth of the views and, when "
          "their dots stay put, the next pass only solves again), the mrcal solves and the sheet-deformation "
          "fits (serial, in the parent). Part B's split table gives the detect / calibrate shares; when wall is "
          "close to CPU the other jobs of the shared machine held the second core.",
          "- Camera-less worst case: under a strong lens the pinhole guess is wrong towards the border, and the "
          "ring search verifies many readings there before one decodes (almost all rejected as undecodable); the "
          "verification order bounds most of it, a failure budget the rest at the cost of tags (table in C).",
          ""]
    rows = (R.get("D") or {}).get("dot_sizes_24MP")
    if rows:
        found = [r["dot_diameter_range_px"][1] for r in rows if r["dots_found"] == r["dots_in_frame"]]
        cam = [r["dot_diameter_range_px"][1] for r in rows if r["dots_read_camera"] >= r["dots_in_frame"]]
        ok = [r["outer_dot_diameter_px"] for r in rows if r["dots_read"] == r["dots"]]
        bad = [r["dot_diameter_range_px"][0] for r in rows if r["dots_read"] == 0]
        L.insert(-1, f"- Dot sizes (table in D): at 24 MP every dot in frame was found up to {max(found) if found else 0:.0f} px "
                     f"across and read with the camera up to {max(cam) if cam else 0:.0f} px; without a camera every dot "
                     f"was read up to {max(ok) if ok else 0:.0f} px"
                     + (f", none from {min(bad):.0f} px (the tag then fills the frame, where the pinhole guess "
                        f"misses k1 = -0.35)" if bad else "") + ".")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer runs and images (a check of the script)")
    ap.add_argument("--workdir", default="/tmp/runecal_bench_speed", help="rendered sessions and outputs (cached)")
    ap.add_argument("--repeats", type=int, default=None, help="runs per series (default 5; quick 2)")
    ap.add_argument("--parts", default="ABCD", help="parts to run (default ABCD)")
    ap.add_argument("--session-repeats", type=int, default=None, help="runs of the 30-view calibration (default 3)")
    ap.add_argument("--detect-entries", type=int, default=300, help="image entries of the long detection run")
    ap.add_argument("--skip", default="", help="comma-separated runs of part B to leave out: calibrate100, demo")
    ap.add_argument("--budget-views", type=int, default=30, help="views of the failure-budget comparison")
    ap.add_argument("--out", default=str(ROOT / "reports" / "speed"), help="report stem (.md and .json)")
    ap.add_argument("--render-only", action="store_true", help="rewrite the .md from the .json (no runs)")
    args = ap.parse_args(argv)
    if args.render_only:
        stem = Path(args.out)
        write_text(stem.with_suffix(".md"), render_md(json.loads(stem.with_suffix(".json").read_text())))
        return 0
    t0 = time.perf_counter()
    load0 = os.getloadavg()
    workdir = Path(args.workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    out = workdir / "out"
    out.mkdir(exist_ok=True)
    env = _env(workdir)
    repeats = args.repeats or (2 if args.quick else 5)
    jobs = getattr(os, "process_cpu_count", os.cpu_count)() or 1
    cmd = "python scripts/bench_speed.py " + " ".join(sys.argv[1:] if argv is None else argv)
    # rendered in a child process: a child's peak RSS (os.wait4) starts from its parent's, so
    # this process must not grow by rendering 24 MP images before it measures its children
    import multiprocessing as mp

    with mp.get_context("fork").Pool(1) as pool:
        s = pool.apply(make_sessions, (workdir, N_SESSION))
    R = {"runecal": __version__, "command": cmd, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
         "machine": _machine(), "git": _git(), "load_start": list(load0), "jobs": jobs, "repeats": repeats,
         "seed": SEED, "env": {"PYTHONPYCACHEPREFIX": env["PYTHONPYCACHEPREFIX"]}}
    stem = Path(args.out)

    def save():  # after every part, so that a stopped run leaves what it measured
        R["load_end"] = list(os.getloadavg())
        R["elapsed_s"] = time.perf_counter() - t0
        write_json(stem.with_suffix(".json"), R)
        write_text(stem.with_suffix(".md"), render_md(R))

    if "A" in args.parts:
        R["A"] = part_a(s, env, repeats, out)
        save()
    if "B" in args.parts:
        extras = set() if args.quick else {"calibrate100", "demo"} - set(args.skip.split(","))
        R["B"] = part_b(s, env, args.session_repeats or (1 if args.quick else 3), out, extras)
        save()
    if "C" in args.parts:
        R["C"] = part_c(s, env, out, jobs, 30 if args.quick else args.detect_entries)
        save()
        R["C"]["budget"] = part_c_budget(s, 10 if args.quick else args.budget_views)
        save()
    if "D" in args.parts:
        R["D"] = part_d(s, env, out, 3 if args.quick else repeats, sb=not args.quick)
        save()
    print(f"wrote {stem.with_suffix('.md')} ({R['elapsed_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
