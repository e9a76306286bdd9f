"""Worker count: the ``-j`` default and its overrides, and results independent of ``-j``.

Every image is processed alone (detection, and the calibration loop's image step), so a run
with one worker and a run with two must give the same numbers, not merely close ones.
"""

import json

import cv2
import numpy as np
import pytest

from runecal.commands import JOBS_ENV, machine_jobs, resolve_jobs


def test_default_jobs_is_the_machine_and_the_environment_overrides_it(monkeypatch):
    import os

    monkeypatch.delenv(JOBS_ENV, raising=False)
    n = (os.process_cpu_count() if hasattr(os, "process_cpu_count") else os.cpu_count()) or 1
    assert resolve_jobs(None) == machine_jobs() == n
    assert resolve_jobs(3) == 3
    monkeypatch.setenv(JOBS_ENV, "5")
    assert resolve_jobs(None) == 5
    assert resolve_jobs(1) == 1  # -j beats the environment
    for bad in ("0", "-2", "two"):
        monkeypatch.setenv(JOBS_ENV, bad)
        with pytest.raises(ValueError, match=JOBS_ENV):
            resolve_jobs(None)
    with pytest.raises(ValueError, match="-j"):
        resolve_jobs(0)


def _strip_timings(o):
    if isinstance(o, dict):
        return {k: _strip_timings(v) for k, v in o.items() if k not in ("timings_ms", "cpu_ms", "command")}
    if isinstance(o, list):
        return [_strip_timings(v) for v in o]
    return o


def test_detect_gives_the_same_numbers_with_one_or_two_workers(tmp_path, capsys):
    from runecal.camera import builtin_camera
    from runecal.cli import main
    from runecal.targets import write_target
    from runecal.targets.layout import rune_tag

    from runecal.render import look_at_pose
    from runecal.testing.images import render_dot_scene

    cam = builtin_camera("small")
    tag = rune_tag("rune129", radius=50.0)
    tpath = tmp_path / "t.json"
    write_target(tpath, tag)
    rng = np.random.default_rng(7)
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for k, (tilt, axis) in enumerate(((5.0, 0.0), (35.0, 60.0), (50.0, 200.0))):
        rt = look_at_pose((0.0, 0.0, 450), tag.tags[0].center, np.radians(tilt), np.radians(axis))
        img, _ = render_dot_scene(cam, [(tag, rt)], rng)
        cv2.imwrite(str(imgs / f"v{k}.png"), img)
    out = {}
    for j in (1, 2):
        path = tmp_path / f"det{j}.json"
        assert main(["detect", "--target", str(tpath), "--no-progress", str(imgs), "-o", str(path),
                     "-j", str(j)]) == 0
        out[j] = json.loads(path.read_text())
    assert sum(len(im["tags"]) for im in out[1]["images"]) == 3  # every view read
    assert _strip_timings(out[1]) == _strip_timings(out[2])


def test_relocalizer_gives_the_same_centres_with_one_or_two_workers(tmp_path):
    from runecal.observations import Observations
    from runecal.loop.relocalize import image_relocalizer
    from runecal.camera import Camera, builtin_camera
    from runecal.render import Look, look_at_pose, render_view
    from runecal.targets.layout import rune_tag

    tag = rune_tag("rune129", radius=50.0)
    big = builtin_camera("strong")
    cam = Camera(K=big.K - np.array([[0, 0, 40], [0, 0, 40], [0, 0, 0]]), dist=big.dist, size=(320, 240))
    rng = np.random.default_rng(3)
    paths, idx, q, rts = [], [], [], []
    for i, tilt in enumerate((15.0, 35.0, 50.0)):
        ray = np.r_[cam.unproject(np.array([[160.0, 120.0]]))[0], 1.0]
        rt = look_at_pose(ray * 600.0, tag.tags[0].center, np.deg2rad(tilt), np.arctan2(0.8, 0.6))
        img, tr = render_view(tag, cam, rt, Look(blur_sigma_px=0.6, noise_sigma=2.0), rng)
        paths.append(str(tmp_path / f"v{i}.png"))
        cv2.imwrite(paths[-1], img)
        k = np.flatnonzero(tr.dot_visible)
        idx.append(k), q.append(tr.dot_xy[k] + rng.normal(0, 0.1, (len(k), 2))), rts.append(rt)
    obs = Observations(point_index=tuple(idx), q=tuple(q), image_size=cam.size)
    res = [image_relocalizer(paths, tag, obs, jobs=j)(cam, np.array(rts)) for j in (1, 2)]
    assert sum(len(a) for a in res[0].q) >= 0.9 * sum(len(a) for a in q)
    for a, b, ia, ib in zip(res[0].q, res[1].q, res[0].point_index, res[1].point_index):
        assert np.array_equal(ia, ib) and np.array_equal(a, b)
