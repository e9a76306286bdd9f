"""Stereo on rendered images: the whole chain (renderer -> detector -> rig solve) against the truth.

The synthetic-observation tests check the solver; this one checks that real detections of
rendered pairs give a rig within its own reported uncertainty, including a pair where the right
camera does not see the board at all (every dot seen by either camera is used).
"""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import Camera, R_from_r, write_camera
from runecal.render import Look, sample_stereo_poses, sample_stereo_rig, write_session
from runecal.stereo import rotation_angle_deg
from runecal.workflows.stereo import run_stereo
from runecal.targets import rune_board, write_target

N_PAIRS = 6


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    d = tmp_path_factory.mktemp("rendered_rig")
    rng = np.random.default_rng(7)
    K = np.array([[1000.0, 0, 399.5], [0, 1000.0, 299.5], [0, 0, 1]])
    cl = Camera(K=K, dist=[-0.08, 0.05, 0, 0, 0], size=(800, 600), name="left")
    cr = Camera(K=K + np.array([[5.0, 0, 3], [0, 5.0, -2], [0, 0, 0]]), dist=[-0.06, 0.03, 0, 0, 0],
                size=(800, 600), name="right")
    rt_rl = sample_stereo_rig(baseline_mm=100.0, rng=rng)
    target = rune_board("rune129", sheet="A5")
    poses = sample_stereo_poses(cl, cr, rt_rl, target, N_PAIRS, rng, distance=(420.0, 560.0),
                                tilt_deg=(10.0, 35.0), out_of_frame_fraction=0.0)
    write_session(d, target, (cl, cr), poses, look=Look(blur_sigma_px=0.6, noise_sigma=2.0), rng=rng,
                  progress=False, rt_right_left=rt_rl)
    # the right camera misses the board in the last pair: replace its image by bare paper
    import cv2

    last = sorted((d / "right").glob("*.png"))[-1]
    cv2.imwrite(str(last), np.full((600, 800), 200, np.uint8))
    write_target(d / "target.json", target)
    write_camera(d / "left.yaml", cl)
    write_camera(d / "right.yaml", cr)
    return d, cl, cr, rt_rl


def test_rendered_rig_recovers_truth_within_its_sigma(rendered):
    d, cl, cr, rt_rl = rendered
    out = run_stereo([str(d / "left")], [str(d / "right")], str(d / "target.json"), str(d / "rig.yaml"),
                     fix_intrinsics=(str(d / "left.yaml"), str(d / "right.yaml")), progress=False)
    res = out.result
    assert res, res.reason
    # the pair the right camera missed still contributes its left dots
    obs = out.observations
    assert len(obs.q_right[-1]) == 0 and len(obs.q_left[-1]) > 100
    assert res.pair_used[-1]
    b_true = float(np.linalg.norm(rt_rl[3:]))
    b_err = abs(res.baseline_mm - b_true)
    rot_err = rotation_angle_deg(R_from_r(res.rig.rt_right_left[:3]), R_from_r(rt_rl[:3]))
    # within 5 reported sigma (the reported sigma is checked against seed spread elsewhere)
    print(f"baseline error {b_err:.5f} mm (sigma {res.sigma_baseline_mm:.5f}), rotation error {rot_err:.5f} deg "
          f"(sigma {res.sigma_rotation_deg:.5f}), dots L/R {sum(map(len, obs.q_left))}/{sum(map(len, obs.q_right))}")
    assert b_err <= 5 * res.sigma_baseline_mm, (b_err, res.sigma_baseline_mm)
    assert rot_err <= 5 * res.sigma_rotation_deg, (rot_err, res.sigma_rotation_deg)
    # and physically small: dots localised to ~0.01-0.02 px give sub-0.05 % baselines
    assert b_err / b_true < 5e-4
    assert (d / "rig.yaml").is_file()
