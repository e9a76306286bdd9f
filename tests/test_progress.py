"""Progress is shown on a terminal only: bars for the detection passes and each loop pass, a
status line for the solves; nothing at all when stderr is a file or a pipe."""

import io
import sys

import numpy as np

from runecal.detect.pipeline import progress_bar
from runecal.workflows.mono import status_line


class _Terminal(io.StringIO):
    def isatty(self):
        return True


class _Log(io.StringIO):
    def isatty(self):
        return False


def test_nothing_is_drawn_into_a_log(monkeypatch):
    log = _Log()
    monkeypatch.setattr(sys, "stderr", log)
    assert progress_bar(10, "detect") is None
    status_line("calibrate: solving", True)
    assert log.getvalue() == ""


def test_bars_and_status_on_a_terminal(monkeypatch):
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    bar = progress_bar(3, "detect (pass 2)")
    for _ in range(3):
        bar.update(1)
    bar.close()
    assert "detect (pass 2)" in term.getvalue() and "0/3" in term.getvalue()
    assert progress_bar(1, "one image") is None and progress_bar(5, "off", enabled=False) is None
    status_line("calibrate: solving (12 views, opencv5)", True)
    assert term.getvalue().endswith("calibrate: solving (12 views, opencv5)")


def test_each_loop_pass_has_its_bar(monkeypatch):
    from runecal.observations import Observations
    from runecal.loop.relocalize import image_relocalizer
    from runecal.camera import Camera, builtin_camera, r_from_R
    from runecal.render import Look, render_view
    from runecal.targets.layout import rune_tag

    tag = rune_tag("rune129", radius=50.0)
    big = builtin_camera("strong")
    cam = Camera(K=big.K - np.array([[0, 0, 40], [0, 0, 40], [0, 0, 0]]), dist=big.dist, size=(320, 240))
    ray = np.r_[cam.unproject(np.array([[160.0, 120.0]]))[0], 1.0]
    rts, imgs, idx, q = [], [], [], []
    for k in range(2):
        rt = np.r_[r_from_R(np.eye(3)), ray * (600.0 + 40 * k) - np.r_[tag.tags[0].center, 0.0]]
        img, tr = render_view(tag, cam, rt, Look(), np.random.default_rng(k))
        v = np.flatnonzero(tr.dot_visible)
        rts.append(rt), imgs.append(img), idx.append(v), q.append(tr.dot_xy[v])
    obs = Observations(point_index=tuple(idx), q=tuple(q), image_size=cam.size)
    hook = image_relocalizer(lambda v: imgs[v], tag, obs, progress=True)
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    hook(cam, np.array(rts))
    hook(cam, np.array(rts))
    text = term.getvalue()
    assert "loop pass 1" in text and "loop pass 2" in text and "0/2 " in text
