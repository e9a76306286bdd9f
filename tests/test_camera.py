"""Camera model and camera files: against OpenCV's own projection and FileStorage."""

import cv2
import numpy as np
import pytest

from runecal.camera import (Camera, R_from_r, Rt_from_rt, builtin_camera, distort_normalized, r_from_R,
                            read_camera, rt_from_Rt, transform_points, undistort_normalized, write_camera)
from runecal.errors import CameraFileError

# Realistic lenses: each distortion stays invertible out to the image corners.
DISTS = {
    "opencv5": [-0.35, 0.15, 0.0008, -0.0004, -0.03],
    "opencv8": [-0.25, 0.08, 0.001, -0.0005, -0.01, 0.05, 0.005, 0.0],
    "opencv12": [-0.25, 0.08, 0.001, -0.0005, -0.01, 0.05, 0.005, 0.0, 0.001, -0.0005, 0.0007, 0.0002],
}


@pytest.mark.parametrize("model", sorted(DISTS))
def test_project_matches_opencv(model):
    rng = np.random.default_rng(1)
    cam = builtin_camera("strong").replace(dist=np.array(DISTS[model]))
    p = rng.uniform([-400, -300, 600], [400, 300, 1500], (500, 3))
    rt = np.array([0.1, -0.2, 0.05, 10.0, -20.0, 30.0])
    q_cv, _ = cv2.projectPoints(p, rt[:3], rt[3:], cam.K, cam.dist)
    q = cam.project_board(rt, p)
    # both are double precision evaluations of the same formula
    assert np.max(np.abs(q - q_cv[:, 0])) < 1e-9
    assert cam.lens_model == model


@pytest.mark.parametrize("model", sorted(DISTS))
def test_unproject_inverts_project(model):
    rng = np.random.default_rng(2)
    cam = builtin_camera("strong").replace(dist=np.array(DISTS[model]))
    # points over the whole image, including the corners
    q = rng.uniform([-0.5, -0.5], [cam.size[0] - 0.5, cam.size[1] - 0.5], (2000, 2))
    q = np.vstack([q, [[-0.5, -0.5], [cam.size[0] - 0.5, cam.size[1] - 0.5]]])
    xy = cam.unproject(q)
    assert np.all(np.isfinite(xy))
    q2 = cam.project(np.column_stack([xy, np.ones(len(xy))]))
    assert np.max(np.abs(q2 - q)) < 1e-9


def test_distortion_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    d = np.array(DISTS["opencv12"])
    xy = rng.uniform(-0.6, 0.6, (200, 2))
    _, J = distort_normalized(xy, d, jacobian=True)
    h = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (distort_normalized(xy + e, d) - distort_normalized(xy - e, d)) / (2 * h)
        assert np.max(np.abs(fd - J[:, :, j])) < 1e-7


def test_no_distortion_undistort_is_identity():
    xy = np.array([[0.1, -0.2], [0.0, 0.0]])
    assert np.array_equal(undistort_normalized(xy, np.zeros(5)), xy)


def test_rotation_converters_round_trip():
    rng = np.random.default_rng(4)
    for _ in range(50):
        r = rng.normal(size=3) * rng.uniform(0, 3)
        R = R_from_r(r)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.allclose(cv2.Rodrigues(r)[0], R, atol=1e-12)
        assert np.allclose(R_from_r(r_from_R(R)), R, atol=1e-12)
        rt = np.concatenate([r, rng.normal(size=3) * 100])
        assert np.allclose(Rt_from_rt(rt)[:3], R)
        assert np.allclose(R_from_r(rt_from_Rt(Rt_from_rt(rt))[:3]), R, atol=1e-12)
        p = rng.normal(size=(5, 3))
        assert np.allclose(transform_points(rt, p), p @ R.T + rt[3:])


def test_camera_file_round_trip_and_opencv_reads_it(tmp_path):
    cam = builtin_camera("mild")
    path = tmp_path / "cam.yaml"
    write_camera(path, cam, {"rms_per_point_px": 0.123, "sigma_fx": 0.5, "note": "hello"})
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert np.allclose(fs.getNode("camera_matrix").mat(), cam.K)
    assert np.allclose(fs.getNode("distortion_coefficients").mat().ravel(), cam.dist)
    assert int(fs.getNode("image_width").real()) == 1280
    fs.release()
    back = read_camera(path)
    assert np.allclose(back.K, cam.K) and np.allclose(back.dist, cam.dist) and back.size == cam.size
    assert back.extra["rms_per_point_px"] == pytest.approx(0.123)
    assert back.extra["note"] == "hello"
    assert back.name == cam.name
    # no temporary file left behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cam.yaml"]


def test_camera_file_errors(tmp_path):
    with pytest.raises(CameraFileError, match="not found"):
        read_camera(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\nimage_width: 10\n")
    with pytest.raises(CameraFileError, match="camera_matrix"):
        read_camera(bad)
    garbage = tmp_path / "garbage.yaml"
    garbage.write_bytes(b"\x00\x01 not yaml {{{")
    with pytest.raises(CameraFileError):
        read_camera(garbage)


def test_camera_rejects_malformed_arguments():
    with pytest.raises(ValueError, match="K must be"):
        Camera(K=np.eye(2), dist=[], size=(10, 10))
    with pytest.raises(ValueError, match="coefficients"):
        Camera(K=np.eye(3), dist=[0.1, 0.2, 0.3], size=(10, 10))
    with pytest.raises(ValueError, match="size"):
        Camera(K=np.eye(3), dist=[], size=(0, 10))


def test_r_from_R_is_exact_for_tiny_and_large_angles():
    rng = np.random.default_rng(5)
    for angle in (1e-9, 1e-7, 1e-5, 1e-3, 0.5, 3.0, np.pi - 1e-4):
        axis = rng.normal(size=3)
        r = axis / np.linalg.norm(axis) * angle
        r2 = r_from_R(R_from_r(r))
        # relative precision on the angle, not an absolute one that hides tiny rotations
        assert np.linalg.norm(r2 - r) <= 1e-9 * max(angle, 1e-3), angle
    # an approximate rotation (e.g. from a homography) maps to its nearest rotation, as in OpenCV
    R = R_from_r([0.3, -0.2, 0.1]) + rng.normal(scale=1e-3, size=(3, 3))
    assert np.allclose(r_from_R(R), cv2.Rodrigues(R)[0].ravel(), atol=1e-9)


def test_compose_and_invert_rt():
    from runecal.camera import compose_rt, invert_rt

    rng = np.random.default_rng(6)
    a = np.r_[rng.normal(size=3), rng.normal(size=3) * 100]
    b = np.r_[rng.normal(size=3), rng.normal(size=3) * 100]
    p = rng.normal(size=(7, 3))
    assert np.allclose(transform_points(compose_rt(a, b), p), transform_points(a, transform_points(b, p)))
    assert np.allclose(transform_points(compose_rt(invert_rt(a), a), p), p, atol=1e-9)


def test_undistort_from_a_guess_is_the_same_inverse():
    from runecal.camera import distort_normalized, undistort_normalized

    cam = builtin_camera("strong")
    rng = np.random.default_rng(8)
    x = rng.uniform(-0.6, 0.6, (500, 2))
    xd = distort_normalized(x, cam.dist)
    plain = undistort_normalized(xd, cam.dist)
    guess = undistort_normalized(xd, cam.dist, x0=x + rng.normal(0, 1e-3, x.shape))
    assert np.max(np.abs(plain - x)) < 1e-12 and np.max(np.abs(guess - x)) < 1e-12
    bad = x.copy()
    bad[:10] = np.nan  # a non-finite guess falls back to the distorted point
    assert np.max(np.abs(undistort_normalized(xd, cam.dist, x0=bad) - x)) < 1e-12


def test_compiled_undistort_matches_numpy():
    from runecal import camera as C

    if C._undistort_lib() is None:
        pytest.skip("runecal._native._camera is not built")
    rng = np.random.default_rng(9)
    for name in ("mild", "strong"):
        cam = builtin_camera(name)
        x = np.concatenate([rng.uniform(-0.7, 0.7, (2000, 2)), rng.uniform(-5, 5, (50, 2))])  # some far outside
        xd = C.distort_normalized(x, cam.dist)
        ref = C._undistort_numpy(xd, np.asarray(cam.dist, float), 20, 1e-14, None)
        got = C.undistort_normalized(xd, cam.dist)  # compiled, from the distorted points
        assert np.array_equal(np.isnan(ref), np.isnan(got))
        fin = np.isfinite(ref)
        assert fin.mean() > 0.9
        assert np.max(np.abs(got[fin] - ref[fin])) < 1e-12
        # from a guess (any shape): the same inverse inside the field (far outside it the
        # distortion folds over and another root may be the nearest)
        g = C.undistort_normalized(xd[:2000].reshape(50, 40, 2), cam.dist, x0=x[:2000].reshape(50, 40, 2))
        assert g.shape == (50, 40, 2) and np.max(np.abs(g.reshape(-1, 2) - ref[:2000])) < 1e-12


def test_compiled_distort_matches_numpy():
    from runecal import camera as C

    if C._distort_lib() is None:
        pytest.skip("runecal._native._camera is not built")
    rng = np.random.default_rng(12)
    for name in ("mild", "strong"):
        dist = np.asarray(builtin_camera(name).dist, float)
        for d in (dist, rng.normal(0, 0.05, 12)):  # also tangential, rational and prism terms
            x = rng.uniform(-0.8, 0.8, (3, 500, 2))
            x[0, :3] = np.nan
            got, J = C.distort_normalized(x, d, jacobian=True)
            ref, Jr = C._distort_numpy(x, C.distortion_coefficients_12(d), True)
            # the same formulas in the same order, no FMA contraction: bit-identical
            assert got.shape == x.shape and J.shape == (3, 500, 2, 2)
            assert np.array_equal(got, ref, equal_nan=True) and np.array_equal(J, Jr, equal_nan=True)
            assert np.array_equal(C.distort_normalized(x, d), ref, equal_nan=True)
