"""Tone response, colour channel and dot gain (runecal.detect.response, DetectParams.response).

The images are made here from linear float renders (``Look(dtype='float32')``, continuous PSF:
the optics blur before the pixels integrate, as in a camera): read noise in linear light, then
the tone curve, then 8-bit quantisation. The truth is the renderer's projected dot centre.
"""

import numpy as np
import pytest

from runecal.detect import DetectParams, detect_image
from runecal.detect.ellipses import find_ellipses
from runecal.detect.response import (encode, estimate_response, linearize, parse_response,
                                     select_channel)
from runecal.render import Look, look_at_pose, render_view


NOISE = 1.5  # grey levels, linear light


_VIEWS = {}


def _linear_view(tg, camera, blur, seed, tilt=30.0):
    """(linear image with read noise, truth); each view rendered once per session."""
    key = (id(tg), id(camera), blur, seed, tilt)
    if key not in _VIEWS:
        _VIEWS[key] = _render_linear(tg, camera, blur, seed, tilt)
    return _VIEWS[key]


def _render_linear(tg, camera, blur, seed, tilt):
    rng = np.random.default_rng(seed)
    rt = look_at_pose((0.0, 0.0, 420), tg.tags[0].center,
                      np.radians(tilt), np.radians(rng.uniform(0, 180)), np.radians(rng.uniform(0, 360)))
    img, truth = render_view(tg, camera, rt, Look(dtype="float32", blur_sigma_px=blur, noise_sigma=0.0,
                                                  psf="continuous"), rng)
    return np.clip(img + rng.normal(0, NOISE / 255, img.shape), 0, 1), truth


def _file(lin, curve):
    return np.clip(np.rint(255 * encode(lin, curve)), 0, 255).astype(np.uint8)


def _rms(det, truth):
    b = det.board
    e = np.linalg.norm(b.xy - truth.dot_xy[b.point_index], axis=1)
    return float(np.sqrt(np.mean(e ** 2)))


def test_parse_and_validate():
    assert parse_response("linear").is_linear and parse_response("gamma:1").is_linear
    assert parse_response("sRGB").kind == "srgb"
    assert parse_response("gamma:2.2").gamma == 2.2 and parse_response("gamma:2.2").name == "gamma:2.2"
    for bad in ("gamma", "gamma:x", "gamma:9", "log", ""):
        with pytest.raises(ValueError):
            parse_response(bad)
    with pytest.raises(ValueError):
        DetectParams(response="gamma:0")
    with pytest.raises(ValueError):
        DetectParams(channel="alpha")
    with pytest.raises(ValueError):
        linearize(np.zeros((4, 4), np.uint8), "auto")


@pytest.mark.parametrize("curve", ["srgb", "gamma:2.2", "gamma:1.8"])
def test_linearize_inverts_the_curve(curve):
    lin = np.linspace(0, 1, 4001).reshape(1, -1)
    # the uint8 and uint16 look-up tables and the float formula agree with the exact inverse
    # to within the quantisation of the encoded value (half a code value times the slope)
    for dtype, full in ((np.uint8, 255), (np.uint16, 65535)):
        e = encode(lin, curve)
        q = np.rint(e * full).astype(dtype)
        back = linearize(q, curve) / 255.0
        de = 0.5 / full
        slope = np.abs(np.gradient(lin[0], e[0]))
        assert np.all(np.abs(back[0] - lin[0]) <= slope * de * 1.01 + 1e-6)
    f = linearize(encode(lin, curve).astype(np.float32), curve) / 255.0
    np.testing.assert_allclose(f, lin, atol=2e-6)
    # colour (BGR) input: BT.601 grey of equal channels is that grey
    q8 = np.rint(255 * encode(lin, curve)).astype(np.uint8)
    bgr = np.repeat(q8[..., None], 3, axis=2)
    np.testing.assert_allclose(linearize(bgr, curve), linearize(q8, curve), atol=1e-4)


@pytest.mark.parametrize("curve, gamma", [("gamma:2.2", 2.2), ("srgb", 2.3), ("linear", 1.0)])
def test_estimate_recovers_the_exponent(camera, tag129, curve, gamma):
    lin, _ = _linear_view(tag129, camera, 1.0, seed=3)
    img = _file(lin, curve)
    est = estimate_response(img, find_ellipses(img))
    assert est.determined, est.reason
    # sRGB is a power law 2.4 with a linear toe: about 2.2-2.4 over paper and ink levels; the
    # estimator's own bias on clean renders is ~0.05-0.15 (model error, blur 0.4-1.2 px)
    assert abs(est.gamma - gamma) < 3 * est.gamma_sigma + 0.15, est
    # the edge sigma: the PSF (1.0 px) combined with the pixel box (1/12 px^2)
    assert abs(est.blur_px - np.hypot(1.0, np.sqrt(1 / 12))) < 0.08


def test_auto_linearises_srgb_and_leaves_linear_images_alone(camera, tag129):
    lin, truth = _linear_view(tag129, camera, 1.0, seed=3)
    # a linear image: 'auto' finds no camera curve and is bit-identical to 'linear'
    img = _file(lin, "linear")
    a = detect_image(img, tag129, camera=camera)
    b = detect_image(img, tag129, camera=camera, params=DetectParams(response="linear"))
    assert a.response == "linear" and a.response_estimate is not None
    assert np.array_equal(a.board.xy, b.board.xy)
    clean = _rms(a, truth)
    # the same view as a camera's sRGB file: 'auto' undoes the curve, as accurate as linear
    jpg = _file(lin, "srgb")
    d = detect_image(jpg, tag129, camera=camera)
    assert d and d.response.startswith("gamma:") and 2.0 < float(d.response[6:]) < 2.7, d.response
    assert abs(d.blur_px - np.hypot(1.0, np.sqrt(1 / 12))) < 0.1
    # noise: the sRGB file's quantisation steps are coarser on the paper (slope 0.45)
    assert _rms(d, truth) < max(1.5 * clean, clean + 0.004), (_rms(d, truth), clean)
    s = detect_image(jpg, tag129, camera=camera, params=DetectParams(response="srgb"))
    assert _rms(s, truth) < max(1.5 * clean, clean + 0.004)


def test_colour_and_16_bit_go_through_every_stage(camera, tag129):
    lin, truth = _linear_view(tag129, camera, 1.0, seed=3)
    g8 = _file(lin, "srgb")
    g16 = np.clip(np.rint(65535 * encode(lin, "srgb")), 0, 65535).astype(np.uint16)
    ref = detect_image(g8, tag129, camera=camera, params=DetectParams(response="srgb"))
    assert ref
    for img in (g16, np.repeat(g8[..., None], 3, axis=2), np.repeat(g16[..., None], 4, axis=2)):
        d = detect_image(img, tag129, camera=camera, params=DetectParams(response="srgb"))
        assert d and d.tags[0].id == tag129.tags[0].id
        # 8 vs 16 bits: the 8-bit quantisation (0.29 code values RMS) moves centres by < 0.01 px
        common, i, j = np.intersect1d(ref.board.point_index, d.board.point_index, return_indices=True)
        assert len(common) >= 0.9 * len(ref.board)
        assert np.max(np.abs(ref.board.xy[i] - d.board.xy[j])) < 0.02
    # a lens with lateral colour: red and blue magnified about the image centre; green is exact
    h, w = g8.shape
    import cv2

    def magnify(ch, m):
        A = np.array([[m, 0, (1 - m) * (w - 1) / 2], [0, m, (1 - m) * (h - 1) / 2]])
        return cv2.warpAffine(ch, A, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    bgr = np.dstack([magnify(g8, 1.004), g8, magnify(g8, 0.996)])
    assert select_channel(bgr, "green") is not None and np.array_equal(select_channel(bgr, "green"), g8)
    dg = detect_image(bgr, tag129, camera=camera, params=DetectParams(response="srgb", channel="green"))
    assert dg.channel == "green" and np.array_equal(dg.board.xy, ref.board.xy)
    dy = detect_image(bgr, tag129, camera=camera, params=DetectParams(response="srgb"))
    assert _rms(dy, truth) > _rms(dg, truth)  # BT.601 grey mixes the three magnifications


def test_detections_json_reports_what_was_estimated(camera, tag129, tmp_path):
    from runecal.detect.io import detections_to_dict

    lin, _ = _linear_view(tag129, camera, 1.0, seed=3)
    d = detect_image(_file(lin, "gamma:2.2"), tag129, camera=camera)
    (im,) = detections_to_dict([d], tag129)["images"]
    assert im["response"] == d.response and im["channel"] == "gray"
    assert im["response_estimate"]["determined"] and abs(im["response_estimate"]["gamma"] - 2.2) < 0.3
    assert 0.9 < im["blur_px"] < 1.2 and "noise_sigma" in im and "denoised" in im


def test_dot_gain_does_not_bias_centres(camera, tag129):
    """Printed dots thicker or thinner than the target says (ink spread +-0.15 mm on dots of
    1-3 mm): the dot stages fit the printed outline (the radius is free) and stage ``centers``'
    pole of the vanishing line is the same for every circle concentric with the dot, so the
    projected centres carry no bias."""
    from dataclasses import replace

    errs = {}
    for g in (-0.15, 0.0, 0.15):
        printed = replace(tag129, dot_radius=tag129.dot_radius + g)
        e = []
        for k in range(2):
            rt = look_at_pose((0.0, 0.0, 420), tag129.tags[0].center, np.radians(40), np.radians(30 + 90 * k))
            img, truth = render_view(printed, camera, rt, Look(), np.random.default_rng(k))
            d = detect_image(img, tag129, camera=camera, params=DetectParams(response="linear"))
            assert d and d.centre_kind == "projected"
            e.append(d.board.xy - truth.dot_xy[d.board.point_index])
        errs[g] = np.concatenate(e)
    # the perspective bias at 40 deg is ~0.1-0.3 px: a wrong radius in the correction would
    # leave a part of it; the mean error stays at the noise level (~0.01 px / sqrt(140))
    for g, e in errs.items():
        assert np.all(np.abs(e.mean(axis=0)) < 0.004), (g, e.mean(axis=0))
    rms = {g: float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))) for g, e in errs.items()}
    assert max(rms[-0.15], rms[0.15]) < 1.3 * rms[0.0] + 0.002, rms


def test_pole_of_a_concentric_circle_is_the_same_centre():
    from runecal.camera import R_from_r
    from runecal.detect.s11_centers import circle_center_image

    K = np.array([[1100.0, 0, 511.5], [0, 1100.0, 383.5], [0, 0, 1]])
    R = R_from_r(np.array([0.5, -0.3, 0.2]))
    t = np.array([30.0, -20.0, 400.0])
    H = K @ np.column_stack([R[:, 0], R[:, 1], t])  # board plane (mm) -> pixels
    c = np.array([12.0, -7.0])
    q = H @ np.array([*c, 1.0])
    q = q[:2] / q[2]
    Hi = np.linalg.inv(H)
    for r in (2.0, 2.15, 1.85, 3.0):
        Q = np.array([[1, 0, -c[0]], [0, 1, -c[1]], [-c[0], -c[1], c @ c - r * r]])
        C = Hi.T @ Q @ Hi
        np.testing.assert_allclose(circle_center_image(C, K, R[:, 2]), q, atol=1e-9)


def test_refine_dots_undoes_the_response(camera, tag129):
    """The calibration loop's blurred-disc fit (refine_dots) is in linear light too."""
    from runecal.loop.refine import RefineParams, refine_dots

    lin, truth = _linear_view(tag129, camera, 1.0, seed=3)
    jpg = _file(lin, "srgb")
    rt = truth.rt_cam_board
    out = {}
    for resp in ("linear", "srgb"):
        r = refine_dots(jpg, camera, rt, tag129.dot_xyz, tag129.dot_radius, RefineParams(response=resp))
        e = np.linalg.norm(r.xy[r.ok] - truth.dot_xy[r.ok], axis=1)
        out[resp] = (float(np.sqrt(np.mean(e ** 2))), float(np.median(r.sigma_px[r.ok])))
        assert r.ok.sum() >= 0.9 * len(tag129.dot_xyz)
    # in linear light the fitted edge sigma is the PSF's combined with the pixel box; the
    # encoded edge is not a blurred step
    assert abs(out["srgb"][1] - np.hypot(1.0, np.sqrt(1 / 12))) < 0.1, out
    assert out["srgb"][0] <= out["linear"][0] + 0.001, out
    with pytest.raises(ValueError):
        RefineParams(response="auto")
