"""Stages ``planes`` and ``rings`` (section 2.1): plane normals of eq. (2), rectification, ring
search on exact conics."""

import numpy as np
import pytest

from runecal.camera import Camera, R_from_r, builtin_camera
from runecal.detect.conics import plane_normals
from runecal.detect.layout import slot_coordinates
from runecal.detect.s06_planes import dot_planes, normalized_conics
from runecal.detect.s07_rings import RingParams, find_rings, rectify_conics, rotation_with_axis

from runecal.render import look_at_pose


def circle_conic(K, R, t, c, rho):
    """Pixel conic of a board circle (centre c (3,), radius rho mm) under pinhole K, pose R, t."""
    H = K @ np.column_stack([R[:, 0], R[:, 1], R @ c + t])
    Hi = np.linalg.inv(H)
    return Hi.T @ np.diag([1.0, 1.0, -rho ** 2]) @ Hi


def test_plane_normals_recover_the_true_normal(rng):
    K = builtin_camera("small").K
    cam = Camera(K=K, dist=[], size=(1024, 768))
    worst = 0.0
    for _ in range(300):
        r = rng.normal(size=3)
        r *= rng.uniform(0.05, 1.1) / np.linalg.norm(r)
        R = R_from_r(r)
        if R[2, 2] < 0.35:
            continue
        t = np.array([*rng.uniform(-60, 60, 2), rng.uniform(300, 900)])
        c = np.array([*rng.uniform(-40, 40, 2), 0.0])
        dp = dot_planes(circle_conic(K, R, t, c, 2.5)[None], cam)
        assert dp.ok[0]
        ang = np.degrees(np.arccos(np.clip(dp.normals[0] @ R[:, 2], -1, 1)))
        worst = max(worst, ang.min())
        # rectified by the true normal, the conic is the circle scaled by the plane distance
        Rr = rotation_with_axis(R[:, 2][None])
        cc, rr = rectify_conics(dp.Q, Rr)
        X = Rr[0].T @ (R @ c + t)
        np.testing.assert_allclose(cc[0], X[:2] / X[2], atol=1e-9)
        np.testing.assert_allclose(rr[0], 2.5 / X[2], rtol=1e-9)
    assert worst < 1e-4  # degrees: exact conics give the exact normal


def test_plane_normals_flag_non_ellipses():
    Q = np.diag([1.0, 1.0, 1.0])[None]  # no real points
    _, ok = plane_normals(Q)
    assert not ok[0]


def test_distorted_conics_move_to_normalized_coordinates(rng):
    cam = builtin_camera("mild")  # k1 = -0.1
    R, t = R_from_r([0.3, -0.2, 0.1]), np.array([20.0, -10.0, 600.0])
    c = np.array([80.0, 60.0, 0.0])
    # sample the distorted image of the circle, fit a pixel conic, compare the normalized one
    th = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    pts = c + 3.0 * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
    q = cam.project(pts @ R.T + t)
    from runecal.detect.conics import fit_conic_points
    C = fit_conic_points(q[None])[0]
    Q, x0 = normalized_conics(C[None], cam)
    xs = cam.unproject(q)
    val = np.einsum("ni,ij,nj->n", np.column_stack([xs, np.ones(len(xs))]), Q[0],
                    np.column_stack([xs, np.ones(len(xs))]))
    # points of the undistorted circle image lie on Q to first order (relative to Q's scale)
    assert np.max(np.abs(val)) < 0.02
    ang = np.degrees(np.arccos(np.clip(plane_normals(Q)[0][0] @ R[:, 2], -1, 1))).min()
    assert ang < 1.0


class _Ell:
    """Exact ellipses of the projected dots (stand-in for the dot stages' output)."""

    def __init__(self, C, center):
        self.conic = C
        self.center = center
        self.residual = np.zeros(len(C))


def exact_dots(target, camera, rt, extra=0, rng=None):
    R = R_from_r(rt[:3])
    t = rt[3:]
    C = np.array([circle_conic(camera.K, R, t, p, r) for p, r in zip(target.dot_xyz, target.dot_radius)])
    ctr = camera.project_board(rt, target.dot_xyz)
    if extra:
        # clutter: random circles of similar size anywhere in the image, wrong orientation
        for _ in range(extra):
            u, v = rng.uniform([50, 50], [970, 710])
            a = rng.uniform(2, 8)
            Cc = np.array([[1, 0, -u], [0, 1, -v], [-u, -v, u * u + v * v - a * a]])
            C = np.concatenate([C, Cc[None]])
            ctr = np.concatenate([ctr, [[u, v]]])
    return C, ctr


@pytest.mark.parametrize("family", ["rune129", "rune43"])
@pytest.mark.parametrize("tilt", [0.0, 35.0, 60.0])
def test_ring_search_finds_and_reads_the_tag(family, tilt, tag129, tag43, rng):
    from runecal.detect.s08_decode_verify import TagVerifier
    target = tag129 if family == "rune129" else tag43
    cam = Camera(K=builtin_camera("small").K, dist=[], size=(1024, 768))
    rt = look_at_pose((0.0, 0.0, 420), target.tags[0].center, np.radians(tilt), np.radians(30), np.radians(17))
    C, ctr = exact_dots(target, cam, rt, extra=40, rng=rng)
    planes = dot_planes(C, cam)
    ell = _Ell(C, ctr)
    calls = []

    def in_image(x, H, t, r):
        return np.ones(len(x), bool)

    ver = TagVerifier(target, planes, ell, cam, in_image)

    def verify(cand):
        calls.append(cand.members)
        return ver(cand)

    stats = {}
    found = find_rings(planes, [family], verify, in_image, RingParams(), stats=stats)
    assert len(found) == 1
    d = found[0]
    assert d.id == target.tags[0].id
    K = len(target.dot_xyz)
    assert len(d) == K and d.errors == 0 and d.erasures == 0
    # each dot of the tag is assigned to itself (exact conics, images indices 0..K-1)
    np.testing.assert_array_equal(d.dot_index_image, d.dot_index)
    # never the same ring twice, and few readings (pruning before decoding)
    assert len(calls) == len(set(calls))
    assert stats["verified"] <= 5


def test_slot_grid_geometry():
    t = slot_coordinates("rune129")
    assert t.shape == (3, 43, 2)
    np.testing.assert_allclose(np.linalg.norm(t, axis=-1), np.array([4, 5, 6])[:, None] / 6 * np.ones(43))
    # sector 1 is counter-clockwise on the print from sector 0: y decreases (y down)
    assert t[2, 1, 1] < 0 and abs(t[2, 0, 1]) < 1e-12


def test_params_validate():
    with pytest.raises(ValueError):
        RingParams(normal_tol_deg=0)
    with pytest.raises(ValueError):
        RingParams(min_dots=2)


def _planes_of(x0, size, ok):
    from runecal.detect.s06_planes import DotPlanes

    n = len(x0)
    return DotPlanes(Q=np.zeros((n, 3, 3)), x0=x0, normals=np.zeros((n, 2, 3)), size=size, ok=ok)


def test_compiled_dot_index_and_match_slots_equal_the_kdtree_versions(monkeypatch, rng):
    # the grid's nearest dot is cKDTree's, and the compiled match_slots returns the numpy one's
    # slots, dots and distances (including used dots, the size test, far and non-finite queries)
    from scipy.spatial import cKDTree

    from runecal.detect.conics import apply_h
    from runecal.detect.s06_planes import DotIndex, match_slots

    hits = 0
    for trial in range(40):
        n = int(rng.integers(1, 400))
        spread = rng.uniform(0.01, 2.0)
        x0 = rng.uniform(-spread, spread, (n, 2)) * np.array([1.0, rng.uniform(0.05, 1.0)])
        size = rng.uniform(0.2, 1.0, n) * spread / np.sqrt(n)
        ok = rng.random(n) > 0.1
        ok[0] = True
        planes = _planes_of(x0, size, ok)
        good = np.flatnonzero(ok)
        idx = DotIndex(planes, good)
        if idx.lib is None:
            pytest.skip("runecal._native._dotindex is not built")
        m = int(rng.integers(1, 150))
        # predictions near dots, plus some far away
        x = x0[rng.integers(0, n, m)] + rng.normal(0, 0.3 * spread / np.sqrt(n), (m, 2))
        x[: m // 10] = rng.uniform(-5 * spread, 5 * spread, (m // 10, 2))
        _, nn_ref = cKDTree(x0[good]).query(x)
        _, nn = idx.query(x)
        assert np.array_equal(nn, nn_ref)
        H = np.eye(3) + rng.normal(0, 0.05, (3, 3))
        H[2, 2] = 1.0
        t_ref = apply_h(np.linalg.inv(H), x)  # the slots: the dots, with noise, in reference units
        r_ref = np.full(m, float(np.median(size)))
        used = rng.random(n) < 0.2
        for tol, size_tol in ((0.5, 0.35), (1.2, None), (3.0, 0.8)):
            got = match_slots(planes, idx, good, used, H, x, t_ref, r_ref, tol, size_tol)
            ref = match_slots(planes, cKDTree(x0[good]), good, used, H, x, t_ref, r_ref, tol, size_tol)
            assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
            assert np.allclose(got[2], ref[2], rtol=1e-12, atol=1e-13)
            hits += len(got[0])
    assert hits > 1500  # the comparison is about real matches
    # non-finite queries find nothing; RUNECAL_NATIVE=0 falls back to the tree
    assert idx.query(np.array([[np.nan, 0.0]]))[1].shape == (1,)
    monkeypatch.setenv("RUNECAL_NATIVE", "0")
    assert DotIndex(planes, good).lib is None


def test_compiled_plane_normals_match_numpy(monkeypatch, rng):
    # Jacobi (compiled) and LAPACK (numpy) give the same two normals, in either order; a NaN
    # conic and a conic with the wrong signature are not ok in both
    from runecal.detect import conics as CN

    if CN._normals_lib() is None:
        pytest.skip("runecal._native._normals is not built")
    K = builtin_camera("small").K
    Q = []
    for k in range(600):
        r = rng.normal(size=3)
        r *= rng.uniform(0.0 if k % 10 == 0 else 0.05, 1.2) / np.linalg.norm(r)  # some frontal
        t = np.array([rng.uniform(-200, 200), rng.uniform(-150, 150), rng.uniform(300, 2000)])
        C = circle_conic(K, R_from_r(r), t, np.zeros(3), rng.uniform(1, 6))
        q = K.T @ C @ K
        Q.append(q / np.linalg.norm(q))
    Q = np.array(Q)
    Q[3] = np.nan
    Q[4] = np.eye(3)
    m1, ok1 = plane_normals(Q)
    m2, ok2 = CN._plane_normals_numpy(Q)
    assert np.array_equal(ok1, ok2) and ok1.sum() == len(Q) - 2
    d = np.minimum(np.abs(m1 - m2).max((1, 2)), np.abs(m1[:, ::-1] - m2).max((1, 2)))
    assert d[ok1].max() < 1e-10
    monkeypatch.setenv("RUNECAL_NATIVE", "0")
    m3, ok3 = plane_normals(Q)
    assert np.array_equal(m3, m2, equal_nan=True) and np.array_equal(ok3, ok2)


def test_dot_index_k_nearest_equals_the_kdtree(rng):
    # the grid's k nearest neighbours (the ring search's pairs) are cKDTree's: same distances,
    # same dots but where two are equally far (a duplicated dot)
    from scipy.spatial import cKDTree

    from runecal.detect.s06_planes import DotIndex

    for trial in range(30):
        n = int(rng.integers(2, 500))
        x0 = rng.uniform(-1, 1, (n, 2)) * np.array([1.0, rng.uniform(0.05, 1.0)])
        if trial % 5 == 0:
            x0[1] = x0[0]
        planes = _planes_of(x0, np.ones(n), np.ones(n, bool))
        idx = DotIndex(planes, np.arange(n))
        k = min(11, n)
        d1, n1 = idx.query_k(x0, k)
        d2, n2 = cKDTree(x0).query(x0, k=k)
        d2, n2 = d2.reshape(n, k), n2.reshape(n, k)
        assert np.allclose(d1, d2, rtol=0, atol=1e-15)
        # each neighbour is at its distance (so a different dot only where two are equally far)
        assert np.allclose(np.linalg.norm(x0[n1] - x0[:, None], axis=-1), d2, rtol=0, atol=1e-15)
        differ = n1 != n2
        assert differ.sum() <= 2 * n * (trial % 5 == 0)  # only with the duplicated dot


def test_a_tag_read_in_two_parts_counts_once(tag129, rng):
    """The search of a family stops once the target's number of *different* tags is accepted: two
    readings of disjoint dots of one tag (a distortion no homography follows splits its rings)
    count as one tag."""
    from types import SimpleNamespace

    cam = Camera(K=builtin_camera("small").K, dist=[], size=(1024, 768))
    rt = look_at_pose((0.0, 0.0, 420), tag129.tags[0].center, np.radians(20), np.radians(30), np.radians(17))
    C, ctr = exact_dots(tag129, cam, rt)
    planes = dot_planes(C, cam)
    accepted = []

    def verify(cand):  # every reading accepted, taking a few of its dots: tags 0, 0, 1, 1, ...
        res = SimpleNamespace(family="rune129", tag_index=len(accepted) // 2,
                              dot_index_image=np.array(sorted(cand.members))[:5])
        accepted.append(res)
        return res

    found = find_rings(planes, ["rune129"], verify, lambda x, H, t, r: np.ones(len(x), bool), RingParams(),
                       max_tags={"rune129": 2})
    assert [r.tag_index for r in found] == [0, 0, 1]
