"""``runecal detect`` end to end: files and folders, JSON schema, bad images skipped, overlays."""

import json

import cv2
import numpy as np
import pytest

from runecal.cli import main
from runecal.targets import write_target

from runecal.render import look_at_pose
from runecal.testing.images import render_dot_scene


def test_detect_command(tmp_path, camera, tag129, rng, capsys):
    from runecal.camera import write_camera
    tpath = tmp_path / "t.json"
    write_target(tpath, tag129)
    cpath = tmp_path / "cam.yaml"
    write_camera(cpath, camera)
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    truths = {}
    for k, tilt in enumerate((10.0, 40.0)):
        rt = look_at_pose((0.0, 0.0, 430), tag129.tags[0].center, np.radians(tilt))
        img, (tr,) = render_dot_scene(camera, [(tag129, rt)], rng)
        cv2.imwrite(str(imgs / f"v{k}.png"), img)
        truths[f"v{k}.png"] = tr["xy"]
    (imgs / "empty.png").write_bytes(b"")
    (imgs / "corrupt.jpg").write_bytes(b"\xff\xd8 this is not a jpeg")
    cv2.imwrite(str(imgs / "colour16.png"), np.zeros((768, 1024, 3), np.uint16))
    out = tmp_path / "det.json"
    draw = tmp_path / "draw"
    rc = main(["detect", "--target", str(tpath), "--camera", str(cpath), "--no-progress",
               "--draw", str(draw), str(imgs), "-o", str(out), "-j", "2"])
    assert rc == 0
    d = json.loads(out.read_text())
    from runecal.detect import read_detections
    assert read_detections(out)["images"] == d["images"]
    assert d["runecal"] and d["target"]["ids"] == [tag129.tags[0].id]
    by = {p["path"].split("/")[-1]: p for p in d["images"]}
    assert by["empty.png"]["skipped"] and by["corrupt.jpg"]["skipped"]
    assert not by["colour16.png"]["tags"]
    for name, xy in truths.items():
        im = by[name]
        assert im["size"] == [1024, 768]
        (tag,) = im["tags"]
        for key in ("family", "id", "original_id", "rotation", "errors", "erasures", "margin", "dots",
                    "homography", "rt_cam_tag"):
            assert key in tag
        assert tag["id"] == tag129.tags[0].id
        dots = tag["dots"]
        assert {"layer", "sector", "xy", "xy_ellipse", "residual"} <= set(dots[0])
        q = np.array([x["xy"] for x in dots])
        idx = [tag129.dot_index(0, x["layer"], x["sector"]) for x in dots]
        assert np.sqrt(((q - xy[idx]) ** 2).sum(1).mean()) < 0.06
        assert (draw / (name[:-4] + ".detect.png")).exists()
    assert "skipped" in capsys.readouterr().err


def test_detect_command_bad_arguments(tmp_path, tag129, capsys):
    tpath = tmp_path / "t.json"
    write_target(tpath, tag129)
    assert main(["detect", "--target", str(tpath), str(tmp_path / "nope.png"), "-o", str(tmp_path / "o.json")]) == 2
    assert "no such image" in capsys.readouterr().err
    assert main(["detect", "--target", str(tmp_path / "missing.json"), str(tmp_path), "-o", "o.json"]) == 2
    img = tmp_path / "a.png"
    cv2.imwrite(str(img), np.full((50, 60), 200, np.uint8))
    assert main(["detect", "--target", str(tpath), "--focal", "-5", str(img), "-o", str(tmp_path / "o.json")]) == 2


def test_detect_command_response_and_channel(tmp_path, camera, tag129, rng, capsys):
    from runecal.camera import write_camera
    from runecal.detect.response import encode

    tpath = tmp_path / "t.json"
    write_target(tpath, tag129)
    cpath = tmp_path / "cam.yaml"
    write_camera(cpath, camera)
    rt = look_at_pose((0.0, 0.0, 430), tag129.tags[0].center, np.radians(20))
    img, _ = render_dot_scene(camera, [(tag129, rt)], rng, blur=1.0)
    # a colour camera file: the linear render sRGB-encoded, three equal channels
    e = np.clip(np.rint(255 * encode(img / 255.0, "srgb")), 0, 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "c.png"), np.dstack([e, e, e]))
    out = tmp_path / "det.json"
    assert main(["detect", "--target", str(tpath), "--camera", str(cpath), "--no-progress", "--response", "srgb",
                 "--channel", "green", str(tmp_path / "c.png"), "-o", str(out)]) == 0
    (im,) = json.loads(out.read_text())["images"]
    assert im["response"] == "srgb" and im["channel"] == "green" and im["tags"]
    assert im["blur_px"] is not None and 0.8 < im["blur_px"] < 1.4
    assert json.loads(out.read_text())["params"]["response"] == "srgb"
    capsys.readouterr()
    rc = main(["detect", "--target", str(tpath), "--response", "gamma:x", str(tmp_path / "c.png"), "-o",
               str(tmp_path / "o.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "response" in err[0]
    with pytest.raises(SystemExit) as ex:  # argparse's own choice check: usage and one error line
        main(["detect", "--target", str(tpath), "--channel", "alpha", str(tmp_path / "c.png"), "-o", "o.json"])
    assert ex.value.code == 2 and "channel" in capsys.readouterr().err.strip().splitlines()[-1]
