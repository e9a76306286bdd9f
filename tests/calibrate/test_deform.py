"""The target's print scale and bow, estimated with the camera (runecal.calibrate.deform)."""

import numpy as np
import pytest

from runecal.calibrate.deform import DeformationModel, choose_deformation, fit_deformation
from runecal.observations import synthetic_observations
from runecal.calibrate.solve import CalibrationParams, calibrate
from runecal.testing.synthetic import planar_dot_grid, sample_views
from runecal.calibrate.uncertainty import projection_error_vs_truth
from runecal.camera import Camera
from runecal.targets.deform import SheetDeformation

SHEET = (297.0, 210.0)
CAM = Camera(K=np.array([[900.0, 0, 640], [0, 900.0, 480], [0, 0, 1]]), dist=np.array([-0.35, 0.12, 0, 0, -0.02]),
             size=(1280, 960))
# a laser print taped to a board: 0.21 % x/y scale difference, 1.5 mm / 0.5 mm bow, a slight twist
PRINT = SheetDeformation.bowed(SHEET, bow_x=1.5, bow_y=0.5, twist=0.2, scale_x=1.0012, scale_y=0.9991)
SIGMA_PX = 0.05


def _session(deformation, seed, views=12):
    rng = np.random.default_rng(seed)
    pts, _ = planar_dot_grid(SHEET, spacing=18.0)
    rt = sample_views(CAM, SHEET, views, rng)
    return pts, synthetic_observations(CAM, deformation.apply(pts), rt, SIGMA_PX, rng)


@pytest.fixture(scope="module")
def printed():
    pts, obs = _session(PRINT, 11)
    return pts, obs, calibrate(obs, pts, CalibrationParams(), sheet_size=SHEET)


def test_recovers_print_scale_and_bow_within_their_sigmas(printed):
    _, _, res = printed
    fit = res.deformation
    assert fit is not None and fit.model.scale and (1, 1) in fit.model.terms
    est = fit.deformation
    truth_ratio = PRINT.scale_x / PRINT.scale_y
    assert abs(est.scale_x / est.scale_y - truth_ratio) < 4 * fit.sigma[0]
    h = dict(est.height)
    names = fit.model.param_names
    for term, true in (((2, 0), -1.5), ((1, 1), 0.2), ((0, 2), -0.5)):
        s = fit.sigma[names.index(f"c{term[0]}{term[1]}")]
        assert s < 0.02  # mm: 12 views of 0.05 px noise pin the bow to tens of microns
        assert abs(h[term] - true) < 4 * s, (term, h[term], true, s)
    # terms beyond the truth's are consistent with zero
    for (i, j), c in est.height:
        if i + j > 2:
            assert abs(c) < 4 * fit.sigma[names.index(f"c{i}{j}")]


def test_modelling_the_print_removes_its_bias(printed):
    pts, obs, res = printed
    # equal weights, as OpenCV and mrcal solve: the misfit is taken for outliers
    flat = calibrate(obs, pts, CalibrationParams(deformation="none", view_noise=False), sheet_size=SHEET)
    e_model = projection_error_vs_truth(res.camera, CAM)[0]
    e_flat = projection_error_vs_truth(flat.camera, CAM)[0]
    # the noise alone gives a few hundredths of a pixel; the unmodelled print gives pixels
    assert e_model < 0.1 < 1.0 < e_flat
    assert len(res.rejected_points) < 0.01 * res.n_inliers < len(flat.rejected_points)
    # the reported intrinsic sigmas cover the error
    assert abs(res.camera.fx - CAM.fx) < 4 * res.sigma["fx"]


def test_flat_exact_target_is_taken_as_described():
    pts, obs = _session(SheetDeformation(SHEET), 12, views=10)
    res = calibrate(obs, pts, CalibrationParams(), sheet_size=SHEET)
    if res.deformation is not None:  # BIC may keep a term; it must then be consistent with zero
        assert np.all(np.abs(res.deformation.theta) < 4 * res.deformation.sigma)
    assert projection_error_vs_truth(res.camera, CAM)[0] < 0.1


def test_joint_fit_is_exact_on_noise_free_data():
    rng = np.random.default_rng(3)
    pts, _ = planar_dot_grid(SHEET, spacing=24.0)
    rt = sample_views(CAM, SHEET, 8, rng)
    obs = synthetic_observations(CAM, PRINT.apply(pts), rt, 0.0, rng)
    inl = [np.ones(len(q), bool) for q in obs.q]
    start = np.r_[CAM.fx * 1.002, CAM.fy * 0.999, CAM.cx + 1, CAM.cy - 1, CAM.dist * 0.98]
    fit = fit_deformation(obs, pts, inl, np.ones(8, bool), start, rt + 1e-3, 5, "quadratic", SHEET)
    assert fit.rms_per_coordinate_px < 1e-6
    np.testing.assert_allclose(fit.intrinsics[:4], CAM.K[[0, 1, 0, 1], [0, 1, 2, 2]], atol=1e-5)
    truth_theta = DeformationModel.from_name("quadratic").theta_of(PRINT)
    # a common scale is the pose's gauge: with scale_y fixed at 1 the whole sheet, heights
    # included, comes out in units of the print's y scale
    truth_theta[1:] /= PRINT.scale_y
    np.testing.assert_allclose(fit.theta, truth_theta, atol=1e-7)


def test_auto_refuses_what_the_session_does_not_determine():
    # three nearly fronto-parallel views: the bow trades with the focal length and distance
    rng = np.random.default_rng(5)
    pts, _ = planar_dot_grid(SHEET, spacing=24.0)
    rt = sample_views(CAM, SHEET, 3, rng, tilt_deg=(0.0, 2.0))
    obs = synthetic_observations(CAM, PRINT.apply(pts), rt, SIGMA_PX, rng)
    inl = [np.ones(len(q), bool) for q in obs.q]
    intr = np.r_[CAM.fx, CAM.fy, CAM.cx, CAM.cy, CAM.dist]
    fits = {m: fit_deformation(obs, pts, inl, np.ones(3, bool), intr, rt, 5, m, SHEET)
            for m in ("none", "scale", "quadratic", "cubic", "quartic")}
    chosen, notes = choose_deformation(fits)
    assert chosen in ("none", "scale")
    assert any("not determined" in n for n in notes)


def test_measured_scale_moves_distances_not_intrinsics(printed):
    pts, obs, res = printed
    scaled = calibrate(obs, pts, CalibrationParams(measured_scale=1.001), sheet_size=SHEET)
    assert abs(scaled.camera.fx - res.camera.fx) < 0.05 * res.sigma["fx"]
    ratio = np.linalg.norm(scaled.rt_cam_board[:, 3:], axis=1) / np.linalg.norm(res.rt_cam_board[:, 3:], axis=1)
    np.testing.assert_allclose(ratio, 1.001, rtol=2e-5)
    assert scaled.camera.extra["target_measured_scale"] == 1.001


def test_bad_parameters():
    with pytest.raises(ValueError):
        CalibrationParams(deformation="wobbly")
    with pytest.raises(ValueError):
        CalibrationParams(measured_scale=float("nan"))
    with pytest.raises(ValueError):
        DeformationModel.from_name("sextic")


def test_free_points_absorb_what_no_smooth_sheet_explains():
    from runecal.calibrate.deform import fit_free_points

    rng = np.random.default_rng(8)
    pts, _ = planar_dot_grid(SHEET, spacing=30.0)
    local = rng.normal(0.0, 0.08, pts.shape)  # each dot misplaced by 0.08 mm: beyond any height field
    rt = sample_views(CAM, SHEET, 10, rng)
    obs = synthetic_observations(CAM, PRINT.apply(pts) + local, rt, 0.01, rng)
    inl = [np.ones(len(q), bool) for q in obs.q]
    intr = np.r_[CAM.fx, CAM.fy, CAM.cx, CAM.cy, CAM.dist]
    sheet = fit_deformation(obs, pts, inl, np.ones(10, bool), intr, rt, 5, "quadratic", SHEET)
    free = fit_free_points(obs, pts, inl, np.ones(10, bool), sheet, 5, prior_mm=0.2)
    # the smooth sheet leaves the local errors in the residuals; free points fit down to the noise
    assert sheet.rms_per_coordinate_px > 5 * 0.01
    assert free.rms_per_coordinate_px < 1.5 * 0.01
    from runecal.calibrate.uncertainty import camera_from_intrinsics

    e_sheet = projection_error_vs_truth(camera_from_intrinsics(sheet.intrinsics, CAM.size), CAM)[0]
    e_free = projection_error_vs_truth(camera_from_intrinsics(free.intrinsics, CAM.size), CAM)[0]
    assert e_free < 0.5 * e_sheet
    # the offsets follow the true local errors once the similarity gauge is removed
    est = free.points(pts)
    tru = PRINT.apply(pts) + local
    A = np.c_[est, np.ones(len(est))]
    coef, *_ = np.linalg.lstsq(A, tru, rcond=None)  # best affine map absorbs the gauge
    resid = tru - A @ coef
    assert np.sqrt(np.mean(resid[:, :2] ** 2)) < 0.5 * 0.08


def test_a_scale_only_model_writes_its_files(tmp_path):
    from runecal.calibrate.export import write_outputs
    from runecal.camera import read_camera

    pts, obs = _session(SheetDeformation(SHEET, 1.0012, 0.9991), 13, views=8)
    res = calibrate(obs, pts, CalibrationParams(deformation="scale", max_iterations=0), sheet_size=SHEET)
    write_outputs(res, tmp_path / "camera.yaml")
    cam = read_camera(tmp_path / "camera.yaml")
    assert abs(cam.fx - CAM.fx) < 4 * res.sigma["fx"]


def test_block_arrow_solve_equals_the_dense_solve():
    from runecal.calibrate.deform import _solve_arrow

    rng = np.random.default_rng(0)
    G, V = 11, 7
    n = G + 6 * V
    J = rng.normal(size=(3 * n, n))
    for k in range(V):  # views do not see each other's pose
        rows = slice(3 * G + 18 * k, 3 * G + 18 * k + 18)
        J[:, G + 6 * k:G + 6 * k + 6] = 0.0
        J[rows, G + 6 * k:G + 6 * k + 6] = rng.normal(size=(18, 6))
    M = J.T @ J + 1e-3 * np.eye(n)
    rhs = rng.normal(size=n)
    x = _solve_arrow(M, rhs, G)
    assert np.allclose(x, np.linalg.solve(M, rhs), rtol=1e-9, atol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        Ms = M.copy()
        Ms[G:G + 6, :] = 0.0  # the first view's pose block singular
        Ms[:, G:G + 6] = 0.0
        _solve_arrow(Ms, rhs, G)
