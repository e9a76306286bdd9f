"""Observations: the detection evidence each point carries and the weights the robust stage fills."""

from pathlib import Path

import numpy as np
import pytest

from runecal.calibrate import CalibrationParams, calibrate
from runecal.camera import builtin_camera
from runecal.detect import BoardObservation, ImageDetections, TagDetection, read_detections, write_detections
from runecal.observations import Observations, observations_from_detections, synthetic_observations
from runecal.targets import read_target

TARGET = Path(__file__).resolve().parents[1] / "targets" / "rune129_a4.json"
MAX_RESIDUAL_PX = 0.05  # dots above it are no calibration points (as the detector's board)


@pytest.fixture(scope="module")
def target():
    return read_target(TARGET)


def _tag(target, ti, errors, erasures, margin, rng):
    """A decoded tag of ``target`` with every dot seen, known residuals and known decoder numbers."""
    dots = np.flatnonzero(target.dot_tag == ti)
    xy = 100.0 + 2.0 * target.dot_xyz[dots, :2] + rng.normal(0, 0.1, (len(dots), 2))
    residual = rng.uniform(0.0, 0.04, len(dots))
    residual[0] = 0.2  # a stage-1 fallback: in the tag's dot list, not a calibration point
    n = len(dots)
    t = target.tags[ti]
    return TagDetection(family=t.family, id=t.id, original_id=t.id, rotation=0, errors=errors, erasures=erasures,
                        margin=margin, tag_index=ti, dot_layer=target.dot_layer[dots],
                        dot_sector=target.dot_sector[dots], dot_index=dots, dot_index_image=np.arange(n), xy=xy, xy_ellipse=xy + 0.01,
                        conic=np.zeros((n, 3, 3)), residual=residual, fit_residual=np.zeros(n),
                        homography=np.eye(3), rms_px=0.01, n_expected=n, n_spurious=0)


def _detection(target, path, tags):
    """An ImageDetections whose board is built as the detector builds it (fitted dots, by point)."""
    idx = np.concatenate([t.dot_index for t in tags])
    fitted = np.flatnonzero(np.concatenate([t.residual for t in tags]) <= MAX_RESIDUAL_PX)
    order = fitted[np.argsort(idx[fitted], kind="stable")]
    board = BoardObservation(point_index=idx[order], xy=np.concatenate([t.xy for t in tags])[order],
                             xy_ellipse=np.concatenate([t.xy_ellipse for t in tags])[order])
    return ImageDetections(path=path, size=(1280, 960), tags=tuple(tags), board=board)


@pytest.fixture(scope="module")
def detections(target):
    rng = np.random.default_rng(4)
    one = _detection(target, "a.png", [_tag(target, 0, 2, 1, 9, rng), _tag(target, 3, 0, 4, 12, rng)])
    two = _detection(target, "b.png", [_tag(target, 1, 5, 0, 3, rng)])
    missed = ImageDetections(path="c.png", size=(1280, 960), reason="no tag found")
    return [one, missed, two]


def _truth(dets):
    """Per image: target point -> (residual, errors, erasures, margin) of the dot it came from."""
    out = []
    for d in dets:
        ev = {}
        for t in d.tags:
            for k, r in zip(t.dot_index, t.residual):
                if r <= MAX_RESIDUAL_PX:
                    ev[int(k)] = (float(r), t.errors, t.erasures, t.margin)
        out.append(ev)
    return out


def _evidence(obs, v):
    return list(zip(obs.dot_residual_px[v], obs.tag_errors[v], obs.tag_erasures[v], obs.tag_margin[v]))


def test_in_memory_detections_carry_each_points_evidence(target, detections):
    obs, notes = observations_from_detections(detections, target, keep_empty=False)
    assert obs.names == ("a.png", "b.png") and notes == ["c.png: no target found (no tag found)"]
    truth = [t for t, d in zip(_truth(detections), detections) if d]
    for v in range(obs.n_views):
        assert sorted(truth[v]) == obs.point_index[v].tolist()  # the fallback dot is no point
        for k, ev in zip(obs.point_index[v], _evidence(obs, v)):
            assert ev == truth[v][int(k)]
    assert obs.has_evidence
    np.testing.assert_array_equal(np.concatenate(obs.weight), 1.0)


def test_empty_views_kept_in_order(target, detections):
    obs, notes = observations_from_detections(detections, target, keep_empty=True)
    assert obs.names == ("a.png", "c.png", "b.png") and notes == []
    assert obs.counts()[1] == 0 and len(obs.tag_margin[1]) == 0


def test_detections_json_gives_the_same_observations_and_evidence(target, detections, tmp_path):
    path = tmp_path / "detections.json"
    write_detections(path, detections, target)
    doc = read_detections(path)
    a, _ = observations_from_detections(detections, target, keep_empty=True)
    b, _ = observations_from_detections(doc, target)
    assert a.names == b.names
    for v in range(a.n_views):
        np.testing.assert_array_equal(a.point_index[v], b.point_index[v])
        np.testing.assert_array_equal(a.q[v], b.q[v])
        np.testing.assert_array_equal(a.q_ellipse[v], b.q_ellipse[v])
        assert _evidence(a, v) == _evidence(b, v)
    # without the board mapping (margin filter): the tags' own dots, the fallback dot included
    c, _ = observations_from_detections(doc, target, min_margin=5)
    kept = {int(k) for t in detections[0].tags if t.margin >= 5 for k in t.dot_index}
    assert set(c.point_index[0].tolist()) == kept
    assert set(c.tag_margin[0].tolist()) == {9, 12} and set(c.tag_margin[2].tolist()) == set()


def test_unknown_evidence_is_nan_and_minus_one_and_follows_subsets():
    obs = Observations(point_index=(np.arange(4), np.arange(3)), q=(np.zeros((4, 2)), np.ones((3, 2))),
                       image_size=(640, 480))
    assert np.isnan(np.concatenate(obs.dot_residual_px)).all() and not obs.has_evidence
    assert (np.concatenate(obs.tag_errors) == -1).all() and obs.tag_margin[0].dtype.kind == "i"
    ev = Observations(point_index=obs.point_index, q=obs.q, image_size=obs.image_size,
                      dot_residual_px=(np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.5, 0.6, 0.7])),
                      tag_errors=(np.array([1, 1, 2, 2]), np.array([0, 0, 0])))
    sub = ev.select([np.array([True, False, True, False]), np.array([False, True, True])], views=[1, 0])
    np.testing.assert_array_equal(sub.dot_residual_px[0], [0.6, 0.7])
    np.testing.assert_array_equal(sub.dot_residual_px[1], [0.1, 0.3])
    np.testing.assert_array_equal(sub.tag_errors[1], [1, 2])
    assert (sub.tag_erasures[1] == -1).all()
    # re-localised observations that dropped points get the evidence of the points they kept
    moved = ev.with_q([a + 0.5 for a in ev.q], keep=[np.array([False, True, True, True]), np.ones(3, bool)])
    back = Observations(point_index=moved.point_index, q=moved.q, image_size=moved.image_size).with_evidence(ev)
    np.testing.assert_array_equal(back.dot_residual_px[0], [0.2, 0.3, 0.4])
    np.testing.assert_array_equal(back.tag_errors[0], [1, 2, 2])
    with pytest.raises(ValueError, match="one entry per observation"):
        Observations(point_index=obs.point_index, q=obs.q, image_size=obs.image_size, tag_margin=(np.zeros(4), ()))


@pytest.fixture(scope="module")
def session(target):
    from runecal.render import sample_poses

    cam = builtin_camera("mild")
    rng = np.random.default_rng(11)
    poses = sample_poses(cam, target, 10, rng, distance=(350.0, 600.0), tilt_deg=(5.0, 40.0))
    clean = synthetic_observations(cam, target.points, poses, 0.05, rng, margin_px=5.0)
    q = [a.copy() for a in clean.q]
    injected = set()
    for v in range(clean.n_views):  # 3 gross outliers (4-8 px, >= 50 sigma) per view
        for j in rng.choice(len(q[v]), 3, replace=False):
            ang = rng.uniform(0, 2 * np.pi)
            q[v][j] += rng.uniform(4.0, 8.0) * np.array([np.cos(ang), np.sin(ang)])
            injected.add((v, int(clean.point_index[v][j])))
    return clean.with_q(q), injected


def test_robust_stage_sets_the_weight_of_exactly_the_rejected_points_to_zero(target, session):
    obs, injected = session
    res = calibrate(obs, target.points, CalibrationParams(max_iterations=0, deformation="none"))
    out = res.observations
    zero = {(v, int(k)) for v in range(out.n_views) for k, w in zip(out.point_index[v], out.weight[v]) if w == 0}
    assert zero == {(r.view, r.point) for r in res.rejected_points} == injected
    for v in range(out.n_views):
        np.testing.assert_array_equal(out.weight[v] == 0, ~res.inlier[v])
    s = out.weight_summary()
    assert (s.n_observations, s.n_rejected, s.n_down_weighted) == (obs.n_observations, len(injected), 0)
    assert s.fraction_rejected == pytest.approx(len(injected) / obs.n_observations)
    assert f"{len(injected)} of {obs.n_observations} points rejected" in s.text()
    np.testing.assert_array_equal(np.concatenate(obs.weight), 1.0)  # the input is not touched


def test_evidence_is_carried_not_used(target, session):
    obs, _ = session
    rng = np.random.default_rng(2)
    with_ev = Observations(point_index=obs.point_index, q=obs.q, image_size=obs.image_size,
                           dot_residual_px=tuple(rng.uniform(0, 0.1, len(a)) for a in obs.q),
                           tag_errors=tuple(rng.integers(0, 9, len(a)) for a in obs.q),
                           tag_erasures=tuple(rng.integers(0, 9, len(a)) for a in obs.q),
                           tag_margin=tuple(rng.integers(0, 9, len(a)) for a in obs.q))
    p = CalibrationParams(max_iterations=0, deformation="none")
    a, b = calibrate(obs, target.points, p), calibrate(with_ev, target.points, p)
    np.testing.assert_array_equal(a.intrinsics, b.intrinsics)
    np.testing.assert_array_equal(a.rt_cam_board, b.rt_cam_board)
    for v in range(obs.n_views):
        np.testing.assert_array_equal(b.observations.tag_margin[v], with_ev.tag_margin[v])
        assert np.isnan(a.observations.dot_residual_px[v]).all()
