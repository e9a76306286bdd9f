"""The camera effects of a Look: Bayer sensor, electron noise, tone curves, lateral colour,
depth-dependent defocus, motion blur, the photo preset; each against its physics."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from runecal.camera import Camera, R_from_r, read_camera
from runecal.cli import main
from runecal.fileio import read_json
from runecal.render import Look, effects, read_truth, render_view, write_session
from runecal.render.look import LOOKS
from runecal.render.scene import luminance_camera
from runecal.render.synthetic import dots_target
from runecal.targets.model import write_target
from runecal.testing.references import centroid

QUIET = Look(blur_sigma_px=0.6, noise_sigma=0.0, dtype="float32", paper=0.9, ink=0.1, background_level=0.9)
CAM = Camera(K=np.array([[800.0, 0, 199.5], [0, 800.0, 149.5], [0, 0, 1]]), dist=np.zeros(5), size=(400, 300))


def ink(img, look=QUIET):
    return (look.paper - np.asarray(img, float)) / (look.paper - look.ink)


def dot_centroids(cov, xy, half=14):
    out = []
    for q in xy:
        u0, v0 = int(round(q[0])), int(round(q[1]))
        out.append(centroid(cov[v0 - half: v0 + half + 1, u0 - half: u0 + half + 1]) + [u0 - half, v0 - half])
    return np.array(out)


def fronto(tgt, depth=300.0):
    w, h = tgt.sheet_size
    return np.array([0.0, 0.0, 0.0, -w / 2, -h / 2, depth])


@pytest.mark.parametrize("mode", ["bilinear", "ea", "vng"])
def test_bayer_flat_field_stays_flat_and_pattern_is_rggb(mode):
    bgr = np.empty((16, 20, 3))
    bgr[...] = (0.2, 0.5, 0.8)  # B, G, R
    raw = effects.bayer_mosaic(bgr)
    assert raw[0, 0] == 0.8 and raw[1, 1] == 0.2 and raw[0, 1] == raw[1, 0] == 0.5
    dt, scale = (np.uint8, 255) if mode == "vng" else (np.uint16, 65535)
    out = effects.demosaic(np.rint(raw * scale).astype(dt), mode).astype(float) / scale
    assert np.max(np.abs(out[2:-2, 2:-2] - [0.2, 0.5, 0.8])) < 1.0 / scale
    # a neutral flat field through the whole camera: every pixel and channel the same level
    look = Look(noise_sigma=0.0, bayer=mode, tone="srgb")
    flat = effects.sensor(np.full((16, 20, 3), 0.4), look, np.random.default_rng(0))
    assert flat.shape == (16, 20, 3) and flat.dtype == np.uint8
    assert np.ptp(flat[2:-2, 2:-2]) == 0 and abs(int(flat[8, 8, 1]) - round(255 * effects.tone_encode(0.4, look))) <= 1


def test_tone_curves():
    x = np.linspace(0, 1, 2001)
    srgb = Look(tone="srgb")
    # IEC 61966-2-1: 0.5 linear encodes to 0.7354, 0.0031308 is the end of the linear segment
    assert abs(effects.tone_encode(np.array(0.5), srgb) - 0.735357) < 1e-5
    x0 = 0.0031308  # both segments meet there (12.92 x0 = 1.055 x0^(1/2.4) - 0.055 to 1e-7)
    assert abs(effects.tone_encode(np.array(x0 * (1 - 1e-9)), srgb) - effects.tone_encode(np.array(x0 * (1 + 1e-9)), srgb)) < 1e-6
    for k in (0.0, 0.25, 0.6):
        s = Look(tone="scurve", tone_contrast=k)
        y = effects.tone_encode(x, s)
        assert y[0] == 0.0 and abs(y[-1] - 1.0) < 1e-12 and np.all(np.diff(y) > 0)
        assert np.max(np.abs(effects.tone_decode(y, s) - x)) < 1e-9
    s = Look(tone="scurve", tone_contrast=0.25)
    mid = effects.tone_encode(np.array([0.2, 0.25]), srgb)
    # steeper than sRGB at mid-grey (slope 1 + k of the S), flatter near black
    d_s = np.diff(effects.tone_encode(np.array([0.2, 0.25]), s))[0]
    assert d_s > 1.2 * np.diff(mid)[0]
    assert effects.tone_encode(np.array(0.01), s) < effects.tone_encode(np.array(0.01), srgb)
    for t in ("linear", "gamma"):
        assert np.array_equal(effects.tone_encode(x, Look(tone=t)), x)


def test_electron_noise():
    rng = np.random.default_rng(4)
    look = Look(noise_sigma=0.0, full_well_e=5000.0, read_noise_e=4.0, dtype="float32")
    for level in (0.1, 0.7):
        out = effects.sensor(np.full((200, 200), level), look, rng).astype(float)
        want = np.sqrt(level / 5000.0 + (4.0 / 5000.0) ** 2)
        # 40000 samples: the standard deviation is known to 0.35 %; float32 adds nothing
        assert abs(out.std() / want - 1.0) < 0.02 and abs(out.mean() - level) < 4 * want / 200


def test_lateral_colour_moves_red_and_blue_and_truth_follows_luminance():
    """Red magnified by 1.002 about the principal point moves a dot 80 px from it by 0.16 px;
    the BT.601 luminance centroid sits where the luminance camera projects the centre."""
    tgt = dots_target([[20.0, 20.0], [100.0, 70.0], [60.0, 45.0]], [3.0] * 3, sheet=(120.0, 90.0))
    rt = fronto(tgt)
    look = QUIET.replace(ca_red=1.002, ca_blue=0.999)
    img, tr = render_view(tgt, CAM, rt, look)
    assert img.shape == (300, 400, 3)
    green = CAM.project_board(rt, tgt.dot_xyz)
    c = np.array([CAM.cx, CAM.cy])
    cen = {ch: dot_centroids(ink(img[..., ch]), green) for ch in range(3)}
    # pixel-grid aliasing of the blurred 9 px dot: < 0.002 px; bilinear resampling is centroid-exact
    assert np.max(np.abs(cen[1] - green)) < 0.002
    assert np.max(np.abs(cen[2] - (c + 1.002 * (green - c)))) < 0.003
    assert np.max(np.abs(cen[0] - (c + 0.999 * (green - c)))) < 0.003
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    lum = dot_centroids(ink(grey), green)
    a_y = 0.299 * 1.002 + 0.587 + 0.114 * 0.999
    assert np.allclose(tr.dot_xy, c + a_y * (green - c), atol=1e-9)
    assert np.max(np.abs(lum - tr.dot_xy)) < 0.002
    assert np.max(np.abs(green - tr.dot_xy)) > 0.04  # the choice of truth is resolved


def test_depth_defocus_blurs_out_of_focus_band():
    """A board tilted 50 deg about the vertical, focused on its left column: the left dots stay
    sharp, the right ones (farther) blur by the thin-lens radius."""
    cs = [[x, y] for x in (15.0, 105.0) for y in (25.0, 45.0, 65.0)]
    tgt = dots_target(cs, [3.0] * len(cs), sheet=(120.0, 90.0))
    R = R_from_r([0.0, np.deg2rad(50.0), 0.0])
    rt = np.concatenate([[0.0, np.deg2rad(50.0), 0.0], np.array([0.0, 0.0, 320.0]) - R @ [60.0, 45.0, 0.0]])
    z = (R @ np.column_stack([tgt.dot_xyz[:, :2], np.zeros(len(cs))]).T).T[:, 2] + rt[5]
    look = QUIET.replace(aperture_mm=8.0, focus_mm=float(z[0]))
    img, tr = render_view(tgt, CAM, rt, look)
    sharp = render_view(tgt, CAM, rt, QUIET)[0]
    r_px = effects.defocus_radius(z, 8.0, z[0], CAM.fx)
    assert r_px[0] == 0.0 and r_px[-1] > 2.0

    def max_grad(im, q):
        u, v = np.rint(q).astype(int)
        w = np.asarray(im, float)[v - 12: v + 13, u - 12: u + 13]
        return np.abs(np.diff(w, axis=1)).max()

    g = np.array([max_grad(img, q) for q in tr.dot_xy])
    g0 = np.array([max_grad(sharp, q) for q in tr.dot_xy])
    near, far = tr.dot_xy[:, 0] < 200, tr.dot_xy[:, 0] > 200
    assert np.all(g[near] > 0.97 * g0[near])  # in focus: unchanged
    assert np.all(g[far] < 0.6 * g0[far])  # a 2+ px blur disc flattens the edge
    # a symmetric blur moves no centroid by more than the spatial change of the radius allows
    c_blur = dot_centroids(ink(img), tr.dot_xy)
    c_sharp = dot_centroids(ink(sharp), tr.dot_xy)
    assert np.max(np.abs(c_blur - c_sharp)) < 0.05


def test_motion_blur_kernel_and_render():
    for L, a in ((3.0, 0.0), (4.5, 30.0), (2.2, 117.0)):
        k = effects.motion_kernel(L, a)
        n = k.shape[0] // 2
        vv, uu = np.mgrid[-n: n + 1, -n: n + 1]
        assert abs(k.sum() - 1) < 1e-12
        assert abs((k * uu).sum()) < 1e-12 and abs((k * vv).sum()) < 1e-12
        d = np.array([np.cos(np.deg2rad(a)), np.sin(np.deg2rad(a))])
        along = (k * (uu * d[0] + vv * d[1]) ** 2).sum()
        across = (k * (-uu * d[1] + vv * d[0]) ** 2).sum()
        # a uniform segment has variance L^2 / 12; the bilinear split adds <= 1/4 px^2 per axis
        assert abs(along - L * L / 12) < 0.35 and across < 0.35
    tgt = dots_target([[30.0, 30.0], [90.0, 60.0]], [3.0, 3.0], sheet=(120.0, 90.0))
    rt = fronto(tgt)
    a = render_view(tgt, CAM, rt, QUIET)
    b = render_view(tgt, CAM, rt, QUIET.replace(motion_px=5.0, motion_deg=20.0))
    assert np.abs(np.diff(np.asarray(b[0], float), axis=1)).max() < 0.8 * np.abs(np.diff(np.asarray(a[0], float), axis=1)).max()
    assert np.max(np.abs(dot_centroids(ink(b[0]), a[1].dot_xy) - dot_centroids(ink(a[0]), a[1].dot_xy))) < 1e-3


def test_photo_session_writes_luminance_camera(tmp_path):
    tgt = dots_target([[20.0, 20.0], [100.0, 70.0]], [3.0, 3.0], sheet=(120.0, 90.0))
    look = LOOKS["photo"].replace(supersample=2)
    assert look.color and look.bayer == "ea" and look.jpeg_quality is not None
    out = write_session(tmp_path / "s", tgt, CAM, fronto(tgt)[None], look, np.random.default_rng(0), progress=False)
    cam = read_camera(out / "camera.yaml")
    assert np.allclose(cam.K, luminance_camera(CAM, look).K, atol=1e-12) and not np.allclose(cam.K, CAM.K, atol=1e-6)
    truths, meta = read_truth(out)
    assert np.max(np.abs(cam.project_board(truths[0].rt_cam_board, tgt.dot_xyz) - truths[0].dot_xy)) < 1e-9
    assert "BT.601" in meta["grey_conversion"] and meta["green_cameras"]["camera"]["K"] == CAM.to_dict()["K"]
    img = cv2.imread(str(out / truths[0].image), cv2.IMREAD_UNCHANGED)
    assert img.shape == (300, 400, 3)


def test_cli_look_photo_and_bad_values(tmp_path, rune_target, capsys):
    tfile = tmp_path / "t.json"
    write_target(tfile, rune_target)
    rc = main(["render", "--target", str(tfile), "--camera", "builtin:small", "--views", "1", "--supersample", "2",
               "--look", "photo", "--motion-blur", "2", "45", "--jpeg", "80", "-o", str(tmp_path / "out"), "--quiet"])
    assert rc == 0
    lk = read_json(tmp_path / "out" / "truth.json")["look"]
    assert lk["bayer"] == "ea" and lk["motion_px"] == 2.0 and lk["motion_deg"] == 45.0 and lk["jpeg_quality"] == 80
    capsys.readouterr()
    rc = main(["render", "--target", str(tfile), "--bayer", "rggb", "-o", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "bayer" in err


def test_look_presets_match_the_cli_table():
    from runecal.commands.render import LOOK_PRESETS

    assert set(LOOK_PRESETS) == set(LOOKS)
    assert Look.preset("default") == Look()
    with pytest.raises(ValueError, match="unknown look"):
        Look.preset("polaroid")
    with pytest.raises(ValueError, match="read_noise_e"):
        Look(read_noise_e=3.0)
    with pytest.raises(ValueError, match="tone_contrast"):
        Look(tone="scurve", tone_contrast=1.0)


@pytest.mark.parametrize("blur, tol", [(0.6, 0.012), (1.1, 0.001)])
def test_bayer_luminance_centroids_follow_truth(blur, tol):
    """Red and blue sampled at a quarter of the pixels alias a sharp dot: the BT.601 centroid of a
    demosaiced r ~ 4 px dot moves by up to ~0.008 px at blur 0.6 px, by < 3e-4 px at 1.1 px
    (the continuous PSF removes the renderer's own grid aliasing, so the mono image is exact)."""
    rng = np.random.default_rng(5)
    cs = np.array([[x, y] for x in np.linspace(15, 105, 5) for y in np.linspace(15, 75, 4)]) + rng.uniform(-1, 1, (20, 2))
    tgt = dots_target(cs, [1.5] * len(cs), sheet=(120.0, 90.0))
    rt = fronto(tgt)
    for mode in ("bilinear", "ea"):
        img, tr = render_view(tgt, CAM, rt, QUIET.replace(psf="continuous", blur_sigma_px=blur, bayer=mode))
        err = dot_centroids(ink(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)), tr.dot_xy, half=10) - tr.dot_xy
        assert np.max(np.linalg.norm(err, axis=1)) < tol
        assert abs(err.mean(axis=0)).max() < 0.3 * tol  # no systematic (convention) shift
