"""What an image file declares about its tone curve, and the renderer's PNGs declaring theirs."""

import cv2
import numpy as np
import pytest

from runecal.imageio import declared_response, png_with_response, read_image


@pytest.mark.parametrize("response, declared", [(None, None), ("linear", "linear"), ("srgb", "srgb"),
                                                ("gamma:2.2", "gamma:2.2000")])
def test_png_chunk_round_trip_keeps_the_pixels(tmp_path, response, declared):
    img = (np.random.default_rng(0).random((20, 30)) * 255).astype(np.uint8)
    data = png_with_response(cv2.imencode(".png", img)[1].tobytes(), response)
    p = tmp_path / "x.png"
    p.write_bytes(data)
    assert declared_response(p) == declared
    np.testing.assert_array_equal(read_image(p), img)


def test_jpeg_is_srgb_and_other_files_declare_nothing(tmp_path):
    img = np.full((16, 16), 128, np.uint8)
    (tmp_path / "x.jpg").write_bytes(cv2.imencode(".jpg", img)[1].tobytes())
    (tmp_path / "x.bmp").write_bytes(cv2.imencode(".bmp", img)[1].tobytes())
    assert declared_response(tmp_path / "x.jpg") == "srgb"
    assert declared_response(tmp_path / "x.bmp") is None
    assert declared_response(tmp_path / "missing.png") is None


def test_rendered_sessions_declare_their_tone_curve(tmp_path):
    from runecal.camera import builtin_camera
    from runecal.render import Look, sample_poses, write_session
    from runecal.targets.layout import rune_tag

    cam = builtin_camera("mild").replace(size=(320, 240))
    cam = cam.replace(K=cam.K * np.array([[0.25], [0.25], [1.0]]))
    tag = rune_tag(family="rune129")
    poses = sample_poses(cam, tag, 1, np.random.default_rng(0))
    for look, want in ((Look(), "linear"), (Look(tone="srgb"), "srgb"), (Look(gamma=2.2), "gamma:2.2000"),
                       (Look(tone="scurve"), None)):
        out = write_session(tmp_path / look.tone / str(look.gamma), tag, cam, poses, look=look, progress=False)
        assert declared_response(out / "view_000.png") == want
