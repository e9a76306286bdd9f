"""runecal check --rig: per camera and the rig transform, against a synthetic stereo rig."""

import numpy as np
import pytest

from runecal.cli import main
from runecal.render import sample_stereo_poses, sample_stereo_rig
from runecal.stereo import RigParams, calibrate_rig, synthetic_rig_observations, write_rig
from runecal.stereo.results import rig_file_fields

from .conftest import SIGMA, true_camera
from .test_cli import ROOT, TARGET, _detections


def _sides(cl, cr, rt_rl, target, seed, n=10):
    from runecal.observations import Observations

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
    assert "rig transforms to left (intrinsics fixed, 6/6 frames)" in out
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
    assert "- rig: right: baseline changed by +" in out
    import json

    doc = json.loads((tmp_path / "rig.json").read_text())
    b = doc["rig"]["cameras"]["right"]["baseline_mm"]
    # the change is found within 4 of its combined sigmas
    assert b["change"] == pytest.approx(10 * res.sigma_baseline_mm, abs=4 * np.hypot(b["sigma_rig_file"], b["sigma_new"]))


def test_three_camera_rig_names_the_moved_camera(tmp_path, target, capsys):
    """A runecal rig file of 3 cameras; cam2 moved by 10 of its baseline sigmas -> exit 3, cam2 named."""
    from runecal.observations import Observations
    from runecal.render import sample_poses
    from runecal.rig import MultiRig, MultiRigParams, calibrate_multi_rig, synthetic_frame_observations, write_multi_rig
    from runecal.rig.results import rig_file_fields as multi_fields

    cams = [true_camera().replace(name=n) for n in ("cam0", "cam1", "cam2")]
    rt = np.array([[0, 0, 0, 0, 0, 0], [0, 0.02, 0, -60.0, 0, 0], [0, -0.02, 0, 60.0, 0, 0]], float)
    names = ("cam0", "cam1", "cam2")

    def frames(rt_cam_ref, seed, n):
        rng = np.random.default_rng(seed)
        poses = sample_poses(cams[0], target, n, rng, out_of_frame_fraction=0.0)
        return synthetic_frame_observations(cams, rt_cam_ref, target.points, poses, SIGMA, rng, names=names,
                                            margin_px=2.0)

    res = calibrate_multi_rig(frames(rt, 50, 8), target.points, cams, MultiRigParams(fix_intrinsics=names))
    assert res
    top, per_cam, pairs = multi_fields(res)
    top["inputs"] = {"target": str(ROOT / TARGET)}
    path = tmp_path / "rig3.yaml"
    write_multi_rig(path, MultiRig.from_result(res), extra=top, camera_extra=per_cam)
    moved = rt.copy()
    moved[2, 3:] *= 1 + 10 * res.sigma_baseline_mm[2] / np.linalg.norm(rt[2, 3:])
    fo = frames(moved, 51, 6)
    args = ["check", "--rig", str(path), "--no-recalibrate", "--json", str(tmp_path / "r.json")]
    for c, n in enumerate(names):
        obs = Observations(point_index=[fo.point_index[f][c] for f in range(fo.n_frames)],
                           q=[fo.q[f][c] for f in range(fo.n_frames)], image_size=cams[c].size)
        args += ["--cam", f"{n}={_detections(tmp_path / n / 'd.json', obs)}"]
    code = main(args)
    out = capsys.readouterr().out
    assert code == 3, out
    assert "- rig: cam2: baseline changed by +" in out and "cam1: baseline changed" not in out
    import json

    doc = json.loads((tmp_path / "r.json").read_text())
    assert set(doc["rig"]["cameras"]) == {"cam1", "cam2"} and doc["rig"]["reference"] == "cam0"
    assert abs(doc["rig"]["cameras"]["cam1"]["baseline_mm"]["z"]) < 4


def test_rig_of_a_bowed_print_checked_as_the_rig_file_records_it(tmp_path, target, capsys):
    """rig.yaml records the sheet its solve used (target_deformation); new frames of the same
    bowed print are consistent against it, not against the flat design."""
    from runecal.check.core import sheet_from_record
    from runecal.check.rig import load_rig
    from runecal.stereo.observations import synthetic_rig_observations as synth
    from runecal.targets.deform import SheetDeformation

    sheet = SheetDeformation.bowed(target.sheet_size, bow_x=2.0, bow_y=-1.0, scale_x=1.0015)
    printed = sheet.apply(target.points)
    cl = true_camera()
    cr = cl.replace(K=cl.K + np.diag([3.0, 3.0, 0.0]), name="right")
    rt_rl = sample_stereo_rig(120.0)

    def sides(seed, n):
        from runecal.observations import Observations

        rng = np.random.default_rng(seed)
        poses = sample_stereo_poses(cl, cr, rt_rl, target, n, rng)
        o = synth(cl, cr, rt_rl, printed, poses, SIGMA, rng, margin_px=2.0)
        return o, (Observations(point_index=o.point_index_left, q=o.q_left, image_size=o.size_left),
                   Observations(point_index=o.point_index_right, q=o.q_right, image_size=o.size_right))

    o, _ = sides(60, 8)
    res = calibrate_rig(o, printed, cl, cr, RigParams(fix_intrinsics_left=True, fix_intrinsics_right=True))
    assert res
    p = tmp_path / "rig.yaml"
    extra = rig_file_fields(res)
    extra["inputs"] = {"target": str(ROOT / TARGET)}
    extra["target_deformation"] = sheet.to_dict()
    write_rig(p, res.rig, extra=extra)
    back = sheet_from_record(load_rig(p).extra.get("target_deformation"))
    assert back is not None and back.bow_mm() == pytest.approx(sheet.bow_mm()) and back.scale_x == sheet.scale_x
    _, (left, right) = sides(61, 6)
    dl = _detections(tmp_path / "l" / "d.json", left)
    dr = _detections(tmp_path / "r" / "d.json", right)
    args = ["check", "--rig", str(p), "--cam", f"left={dl}", "--cam", f"right={dr}", "--no-recalibrate"]
    code = main(args)
    out = capsys.readouterr().out
    assert code == 0, out
    assert "target as the calibration measured the print" in out
    code = main(args + ["--designed-target"])
    out = capsys.readouterr().out
    assert code in (3, 4), out


def test_stereo_records_the_sheet_it_solved_on(tmp_path, target):
    """runecal stereo on detections of a bowed print: rig.yaml carries the sheet the mono stage
    estimated, which check --rig reads back."""
    from runecal.check.core import sheet_from_record
    from runecal.check.rig import load_rig
    from runecal.observations import Observations
    from runecal.targets.deform import SheetDeformation
    from runecal.workflows.stereo import run_stereo

    sheet = SheetDeformation.bowed(target.sheet_size, bow_x=2.5, bow_y=-1.5)
    cl = true_camera()
    cr = cl.replace(K=cl.K + np.diag([3.0, 3.0, 0.0]), name="right")
    rt_rl = sample_stereo_rig(120.0)
    rng = np.random.default_rng(70)
    poses = sample_stereo_poses(cl, cr, rt_rl, target, 14, rng)
    o = synthetic_rig_observations(cl, cr, rt_rl, sheet.apply(target.points), poses, SIGMA, rng, margin_px=2.0)
    dl = _detections(tmp_path / "l" / "d.json", Observations(point_index=o.point_index_left, q=o.q_left,
                                                             image_size=o.size_left))
    dr = _detections(tmp_path / "r" / "d.json", Observations(point_index=o.point_index_right, q=o.q_right,
                                                             image_size=o.size_right))
    run_stereo([str(dl)], [str(dr)], str(ROOT / TARGET), str(tmp_path / "rig.yaml"), progress=False)
    back = sheet_from_record(load_rig(tmp_path / "rig.yaml").extra.get("target_deformation"))
    assert back is not None
    bx, by = back.bow_mm()
    assert abs(bx - 2.5) < 0.2 and abs(by + 1.5) < 0.2
