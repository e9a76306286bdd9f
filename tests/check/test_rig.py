"""runecal check --rig: per camera and the rig transform, against a synthetic stereo rig."""

import numpy as np
import pytest

from runecal.cli import main
from runecal.render import sample_stereo_poses, sample_stereo_rig
from runecal.stereo import RigParams, calibrate_rig, synthetic_rig_observations, write_rig
from runecal.stereo.pipeline import rig_file_fields

from .conftest import SIGMA, true_camera
from .test_cli import ROOT, TARGET, _detections


def _sides(cl, cr, rt_rl, target, seed, n=10):
    from runecal.calibrate import Observations

    rng = np.random.default_rng(seed)
    poses = sample_stereo_poses(cl, cr, rt_rl, target, n, rng)
    o = synthetic_rig_observations(cl, cr, rt_rl, target.points, poses, SIGMA, rng, margin_px=2.0)
    left = Observations(point_index=o.point_index_left, q=o.q_left, image_size=o.size_left)
    right = Observations(point_index=o.point_index_right, q=o.q_right, image_size=o.size_right)
    return o, left, right


@pytest.fixture(scope="module")
def rig_file(tmp_path_factory, target):
    cl = true_camera()
    cr = cl.replace(K=cl.K + np.diag([3.0, 3.0, 0.0]), name="right")
    rt_rl = sample_stereo_rig(120.0)
    o, _, _ = _sides(cl, cr, rt_rl, target, 40, n=8)
    res = calibrate_rig(o, target.points, cl, cr, RigParams(fix_intrinsics_left=True, fix_intrinsics_right=True))
    assert res
    p = tmp_path_factory.mktemp("rig") / "rig.yaml"
    extra = rig_file_fields(res)
    extra["inputs"] = {"target": str(ROOT / TARGET)}
    write_rig(p, res.rig, extra=extra)
    return p, cl, cr, rt_rl, res


def test_rig_consistent_and_baseline_change(tmp_path, rig_file, target, capsys):
    p, cl, cr, rt_rl, res = rig_file
    _, left, right = _sides(cl, cr, rt_rl, target, 41, n=6)
    dl = _detections(tmp_path / "l" / "d.json", left)
    dr = _detections(tmp_path / "r" / "d.json", right)
    code = main(["check", "--rig", str(p), "--cam", f"left={dl}", "--cam", f"right={dr}", "--no-recalibrate"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "rig transform (intrinsics fixed, 6/6 pairs)" in out
    # the right camera moved 10 baseline sigmas along the baseline (the rig was bumped)
    moved = rt_rl.copy()
    moved[3:] *= 1 + 10 * res.sigma_baseline_mm / np.linalg.norm(rt_rl[3:])
    _, left, right = _sides(cl, cr, moved, target, 42, n=6)
    dl = _detections(tmp_path / "l2" / "d.json", left)
    dr = _detections(tmp_path / "r2" / "d.json", right)
    code = main(["check", "--rig", str(p), "--left", str(dl), "--right", str(dr), "--no-recalibrate",
                 "--json", str(tmp_path / "rig.json")])
    out = capsys.readouterr().out
    assert code == 3, out
    assert "- rig: baseline changed by +" in out
    import json

    doc = json.loads((tmp_path / "rig.json").read_text())
    b = doc["rig"]["baseline_mm"]
    # the change is found within 4 of its combined sigmas
    assert b["change"] == pytest.approx(10 * res.sigma_baseline_mm, abs=4 * np.hypot(b["sigma_rig_file"], b["sigma_new"]))
