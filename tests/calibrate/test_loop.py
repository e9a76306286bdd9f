"""The re-localisation loop removes the ellipse-centre bias under strong distortion."""

import numpy as np
import pytest

from runecal.camera import builtin_camera
from runecal.calibrate import CalibrationParams, calibrate, projection_error_vs_truth
from runecal.testing.synthetic import (SyntheticRelocalizer, circle_image_centres, ellipse_centre_observations,
                                         planar_dot_grid, sample_views)


def test_circle_centre_image_is_exact_under_pinhole():
    cam = builtin_camera("mild")
    K = cam.K
    rt = np.array([0.5, -0.2, 0.1, -150.0, -100.0, 500.0])
    P = np.array([[10.0, 20.0, 0.0], [100.0, 50.0, 0.0]])
    e, c = circle_image_centres(K, rt, P, np.array([1e-6, 8.0]))
    # a vanishing circle's ellipse centre is its centre's image; a large one is biased
    np.testing.assert_allclose(e[0], c[0], atol=1e-6)
    assert np.linalg.norm(e[1] - c[1]) > 0.05
    q = cam.replace(dist=np.zeros(5)).project_board(rt, P)
    np.testing.assert_allclose(c, q, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_loop_lowers_the_error_with_strong_distortion(seed):
    cam = builtin_camera("strong")
    P, rad = planar_dot_grid(spacing=20.0, radius=6.0, margin=15.0)
    rng = np.random.default_rng(seed)
    rts = sample_views(cam, (297.0, 210.0), 20, rng, tilt_deg=(20.0, 55.0))
    sigma = 0.005
    obs, noise = ellipse_centre_observations(cam, P, rad, rts, sigma, rng)
    reloc = SyntheticRelocalizer(cam, P, rad, rts, obs, noise)
    res = calibrate(obs, P, CalibrationParams(max_iterations=6), relocalize=reloc)
    assert res.converged and 1 <= len(res.history) - 1 <= 6 and reloc.calls == len(res.history) - 1
    before = projection_error_vs_truth(res.history[0].camera, cam)[0]
    after = projection_error_vs_truth(res.camera, cam)[0]
    assert after < before / 3, (before, after)
    pp_before = np.hypot(*(res.history[0].camera.K[:2, 2] - cam.K[:2, 2]))
    pp_after = np.hypot(*(res.camera.K[:2, 2] - cam.K[:2, 2]))
    assert pp_after < pp_before
    # after the loop the residuals are the noise: the bias is gone
    assert res.rms_per_coordinate_px == pytest.approx(sigma, rel=0.15)
    assert res.history[0].rms_per_coordinate_px > 1.2 * res.rms_per_coordinate_px
    # iterations are reported and the change shrinks
    ch = [h.change_px for h in res.history[1:]]
    assert ch[-1] < res.params.tol_px and all(np.diff(ch) < 0)


def test_loop_off_keeps_one_record():
    cam = builtin_camera("mild")
    P, rad = planar_dot_grid()
    rng = np.random.default_rng(0)
    rts = sample_views(cam, (297.0, 210.0), 10, rng)
    obs, noise = ellipse_centre_observations(cam, P, rad, rts, 0.05, rng)
    reloc = SyntheticRelocalizer(cam, P, rad, rts, obs, noise)
    res = calibrate(obs, P, CalibrationParams(max_iterations=0), relocalize=reloc)
    assert reloc.calls == 0 and len(res.history) == 1 and res.converged


def _loop_session(seed):
    cam = builtin_camera("strong")
    P, rad = planar_dot_grid(spacing=20.0, radius=6.0, margin=15.0)
    rng = np.random.default_rng(seed)
    rts = sample_views(cam, (297.0, 210.0), 16, rng, tilt_deg=(20.0, 55.0))
    obs, noise = ellipse_centre_observations(cam, P, rad, rts, 0.005, rng)
    return cam, P, obs, SyntheticRelocalizer(cam, P, rad, rts, obs, noise), rng


def test_loop_kept_when_the_dots_it_drops_carry_little_information():
    import dataclasses

    cam, P, obs, reloc, rng = _loop_session(4)
    # a sixth of the dots are small and 10x noisier; the loop drops exactly those (under 90 % of
    # the dots kept) and removes the bias of the others: far more information, so it is kept
    small = tuple(rng.random(len(a)) < 1 / 6 for a in obs.q)
    obs = dataclasses.replace(obs, q=tuple(a + rng.normal(0, 0.05, a.shape) * m[:, None] for a, m in zip(obs.q, small)),
                              dot_radius_px=tuple(np.where(m, 1.5, 5.0) for m in small))

    def relocalize(camera, rt):
        new = reloc(camera, rt)
        keep = [~np.isin(new.point_index[v], obs.point_index[v][small[v]]) for v in range(new.n_views)]
        return new.select(keep)

    res = calibrate(obs, P, CalibrationParams(max_iterations=4), relocalize=relocalize)
    n0, n1 = res.history[0].n_inliers, res.n_inliers
    assert n1 < 0.9 * n0 and len(res.history) > 1
    assert not any("did not clearly lower" in w for w in res.warnings)
    assert projection_error_vs_truth(res.camera, cam)[0] < projection_error_vs_truth(res.history[0].camera, cam)[0]


def test_loop_refused_when_the_dots_it_keeps_carry_less_information():
    cam, P, obs, reloc, rng = _loop_session(5)

    def relocalize(camera, rt):
        # removes only a tenth of each dot's error (bias and noise) and keeps 40 % of the dots:
        # the RMS drops by ~10 %, the information to 0.4 / 0.9^2 ~ 0.5 of the first solve's
        new = reloc(camera, rt)
        assert all(np.array_equal(a, b) for a, b in zip(new.point_index, obs.point_index))
        q = tuple(0.1 * a + 0.9 * b for a, b in zip(new.q, obs.q))
        return new.with_q(q, keep=[rng.random(len(a)) < 0.4 for a in q])

    calls = []
    res = calibrate(obs, P, CalibrationParams(max_iterations=4),
                    relocalize=lambda c, rt: calls.append(1) or relocalize(c, rt))
    assert any("did not clearly lower" in w for w in res.warnings)
    assert res.n_inliers == res.history[0].n_inliers  # the first solve's dots are the result
    assert res.history[1].rms_per_coordinate_px < 0.95 * res.history[0].rms_per_coordinate_px
    # half the information after the first pass: the loop ends there (no probe, no pass 2)
    assert len(calls) == 1 and len(res.history) == 2 and "stopped after its first pass" in res.convergence


def test_a_stable_pass_is_solved_again_without_re_measuring_every_view():
    import runecal.calibrate.solve as solve

    cam, P, obs, reloc, _ = _loop_session(1)
    # pass 1 re-measures every view; the probe then re-measures a few (their dots move by far
    # less than tol_px) and pass 2 solves again on pass 1's centres
    calls = []

    def counted(camera, rt):
        calls.append(int(np.all(np.isfinite(rt), axis=1).sum()))
        return reloc(camera, rt)

    counted.probe_convergence = True  # as the image hook of the model fit says
    res = calibrate(obs, P, CalibrationParams(max_iterations=6), relocalize=counted)
    n_views = obs.n_views
    assert res.converged and "solved again" in res.convergence
    assert calls[0] == n_views and 0 < calls[1] <= max(solve.PROBE_MIN_VIEWS, n_views // 3)
    assert len(calls) == 2 and len(res.history) == 3
    # the same camera as the loop that re-measures every pass (a hook without the attribute),
    # within the loop's own tolerance
    full = calibrate(obs, P, CalibrationParams(max_iterations=6), relocalize=reloc)
    assert "solved again" not in full.convergence
    assert projection_error_vs_truth(res.camera, full.camera, fit_rotation=False)[0] < res.params.tol_px
    assert projection_error_vs_truth(res.camera, cam)[0] < projection_error_vs_truth(res.history[0].camera, cam)[0] / 3


def test_centres_that_keep_moving_are_re_measured_every_pass():
    cam, P, obs, reloc, rng = _loop_session(2)
    calls = []

    def drifting(camera, rt):
        # every call moves each view's dots by a fresh common offset of ~0.01 px: a probe sees
        # them move by more than tol_px / PROBE_MARGIN, so no pass may reuse old centres
        calls.append(int(np.all(np.isfinite(rt), axis=1).sum()))
        new = reloc(camera, rt)
        return new.with_q(tuple(a + rng.normal(0, 0.01, 2) for a in new.q))

    drifting.probe_convergence = True
    res = calibrate(obs, P, CalibrationParams(max_iterations=3), relocalize=drifting)
    assert "solved again" not in res.convergence
    full_passes = sum(c == obs.n_views for c in calls)
    assert full_passes == len(res.history) - 1
