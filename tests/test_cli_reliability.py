"""What runecal promises on bad input (docs/bad_input.md), command by command.

Every case runs a real command on small generated files: an output that is also an input is
refused and the input keeps its bytes; a huge image is refused from its header, before any
decoding; SIGTERM stops the workers and exits 143; an output set is replaced together or not
at all; bad camera and target files are refused on read with the field named; degenerate
sessions fail with the reason; RUNE-43 tags read with many errors are used only when the
geometry confirms them.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from runecal.camera import Camera, builtin_camera, write_camera
from runecal.cli import main
from runecal.errors import ImageFileError, OutputFileError
from runecal.fileio import OutputSet, remove_stale_temporaries, write_json
from runecal.targets.layout import rune_board, rune_tag
from runecal.targets.model import write_target

# -- small generated inputs ---------------------------------------------------------------


def _png(width: int, height: int, bits: int = 8, ctype: int = 0, rows: int | None = None) -> bytes:
    """A PNG of ``rows`` zero rows (default: all) whose header says ``width x height``."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ch = {0: 1, 2: 3, 4: 2, 6: 4}[ctype]
    row = b"\0" * (1 + width * ch * bits // 8)
    comp = zlib.compressobj(9)
    n = height if rows is None else rows
    data = b"".join(comp.compress(row) for _ in range(n)) + comp.flush()
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, bits, ctype, 0, 0, 0))
            + chunk(b"IDAT", data) + chunk(b"IEND", b""))


SMALL = Camera(K=np.array([[400.0, 0, 159.5], [0, 400.0, 119.5], [0, 0, 1]]), dist=np.array([-0.05, 0, 0, 0, 0]),
               size=(320, 240), name="small")


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A RUNE-129 tag target, a 320x240 camera and 4 rendered views of it."""
    from runecal.render import Look, sample_poses, write_session

    d = tmp_path_factory.mktemp("rel")
    target = rune_tag("rune129", radius=30.0)
    write_target(d / "tag.json", target)
    write_camera(d / "small.yaml", SMALL)
    rng = np.random.default_rng(0)
    write_session(d / "views", target, SMALL, sample_poses(SMALL, target, 4, rng), Look(), rng, progress=False)
    return d


@pytest.fixture(scope="module")
def board_dets(tmp_path_factory):
    """A RUNE-129 A4 board and a detections.json of 10 synthetic views (noise 0.05 px)."""
    from runecal.observations import synthetic_observations
    from runecal.testing.synthetic import sample_views

    d = tmp_path_factory.mktemp("reldet")
    target = rune_board("rune129", "A4")
    write_target(d / "board.json", target)
    cam = builtin_camera("mild")
    P = target.points
    rts = sample_views(cam, target.sheet_size, 10, np.random.default_rng(5))
    obs = synthetic_observations(cam, P, rts, 0.05, np.random.default_rng(6))

    def image(v):
        idx = obs.point_index[v]
        tags = []
        for k, t in enumerate(target.tags):
            m = target.dot_tag[idx] == k
            dots = [{"layer": int(target.dot_layer[i]), "sector": int(target.dot_sector[i]), "xy": list(map(float, q)),
                     "xy_ellipse": list(map(float, q)), "residual": 0.0} for i, q in zip(idx[m], obs.q[v][m])]
            tags.append({"family": t.family, "id": int(t.id), "rotation": 0, "errors": 0, "erasures": 0,
                         "margin": 10, "dots": dots})
        return {"path": f"img{v:02d}.png", "size": list(cam.size), "tags": tags}

    doc = {"runecal": "test", "format": "runecal-detections-1", "target": {}, "images": [image(v) for v in range(10)]}
    write_json(d / "det.json", doc)
    same = dict(doc, images=[dict(image(0), path=f"same{v}.png") for v in range(5)])
    write_json(d / "same.json", same)
    return d


def _bytes(p: Path) -> bytes:
    return Path(p).read_bytes()


def _err(capsys) -> str:
    return capsys.readouterr().err


# -- inputs are never overwritten ---------------------------------------------------------


def test_calibrate_refuses_outputs_that_are_inputs(board_dets, capsys):
    d = board_dets
    before_det, before_t = _bytes(d / "det.json"), _bytes(d / "board.json")
    # -o det.yaml would write det.json (camera.json sibling) over the detections read
    assert main(["calibrate", "--target", str(d / "board.json"), str(d / "det.json"), "-o", str(d / "det.yaml")]) == 2
    assert "also an input" in _err(capsys)
    # -o board.yaml would write board.json over the target
    assert main(["calibrate", "--target", str(d / "board.json"), str(d / "det.json"), "-o", str(d / "board.yaml")]) == 2
    assert "also an input" in _err(capsys)
    assert _bytes(d / "det.json") == before_det and _bytes(d / "board.json") == before_t
    assert not (d / "det.yaml").exists() and not (d / "board.yaml").exists()


def test_detect_refuses_target_or_image_as_output(session, capsys):
    d = session
    img = sorted((d / "views").glob("view_*.png"))[0]
    before_t, before_i = _bytes(d / "tag.json"), _bytes(img)
    assert main(["detect", "--target", str(d / "tag.json"), str(img), "-o", str(d / "tag.json"), "-j", "1"]) == 2
    assert "also an input" in _err(capsys)
    assert main(["detect", "--target", str(d / "tag.json"), str(d / "views"), "-o", str(img), "-j", "1"]) == 2
    assert "also an input" in _err(capsys)
    assert _bytes(d / "tag.json") == before_t and _bytes(img) == before_i


def test_chessboard_keeps_an_unrelated_sibling_json(tmp_path, capsys):
    other = tmp_path / "X.json"
    other.write_text('{"something": "else"}\n')
    (tmp_path / "a.png").write_bytes(_png(64, 48))
    assert main(["chessboard", "--board", "9x6", str(tmp_path / "a.png"), "-o", str(tmp_path / "X.yaml")]) == 2
    err = _err(capsys)
    assert "refusing to replace" in err and "--force" in err
    assert other.read_text() == '{"something": "else"}\n'


def test_target_output_refuses_a_foreign_json_unless_forced(tmp_path, capsys):
    foreign = tmp_path / "t.json"
    foreign.write_text("[1, 2, 3]\n")
    assert main(["target", "tag", "--family", "rune43", "--radius", "20", "-o", str(tmp_path / "t")]) == 2
    assert foreign.read_text() == "[1, 2, 3]\n"
    capsys.readouterr()
    assert main(["target", "tag", "--family", "rune43", "--radius", "20", "-o", str(tmp_path / "t"), "--force"]) == 0
    assert json.loads(foreign.read_text())["format"] == "runecal-target-1"
    # an earlier target is replaced without --force (the overwrite policy)
    assert main(["target", "tag", "--family", "rune43", "--radius", "25", "-o", str(tmp_path / "t")]) == 0
    assert json.loads(foreign.read_text())["tags"][0]["radius"] == 25.0


# -- images: the header first -------------------------------------------------------------


def test_bomb_is_refused_from_its_header_before_decoding(tmp_path, monkeypatch):
    import cv2

    from runecal.imageio import read_image

    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(_png(30000, 30000, rows=64))  # header says 900 MP; a few KB on disk
    deep = tmp_path / "deep.png"
    deep.write_bytes(_png(20000, 20000, bits=16, ctype=6, rows=16))

    def no_decoding(*a, **k):
        raise AssertionError("the decoder was called")

    monkeypatch.setattr(cv2, "imdecode", no_decoding)
    with pytest.raises(ImageFileError, match=r"30000 x 30000 = 900\.0 MP .*above the limit of 250 MP"):
        read_image(bomb)
    # the real size and depth of a 16-bit RGBA header: 400 MP, 3.2 GB decoded
    with pytest.raises(ImageFileError, match=r"20000 x 20000 = 400\.0 MP \(16-bit RGBA png, 3\.2 GB decoded\)"):
        read_image(deep)
    # the limit is a parameter
    small = tmp_path / "s.png"
    small.write_bytes(_png(100, 80))
    with pytest.raises(ImageFileError, match="8000 pixels|0.008 MP"):
        read_image(small, max_pixels=7999)


def test_detect_skips_a_bomb_and_writes_nothing(tmp_path, session, capsys):
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(_png(30000, 30000, rows=64))
    out = tmp_path / "det.json"
    out.write_text('{"format": "runecal-detections-1", "images": []}\n')
    before = _bytes(out)
    assert main(["detect", "--target", str(session / "tag.json"), str(bomb), "-o", str(out), "-j", "1"]) == 1
    err = _err(capsys)
    assert "30000 x 30000" in err and "nothing written" in err
    assert _bytes(out) == before
    # --max-pixels: a real view above the limit is refused the same way
    img = sorted((session / "views").glob("view_*.png"))[0]
    assert main(["detect", "--target", str(session / "tag.json"), str(img), "-o", str(out), "-j", "1",
                 "--max-pixels", "1000"]) == 1
    assert "320 x 240" in _err(capsys) and _bytes(out) == before


def test_codec_noise_does_not_precede_our_message(tmp_path, session, capfd):
    good = _png(64, 48, rows=48)
    bad = tmp_path / "corrupt.png"
    bad.write_bytes(good[:60] + b"x" * 30 + good[90:])  # IDAT CRC broken: libpng complains
    assert main(["detect", "--target", str(session / "tag.json"), str(bad), "-o", str(tmp_path / "o.json"),
                 "-j", "1"]) == 1
    err = capfd.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and all(ln.startswith(("detect:", "runecal detect:")) for ln in lines), err
    assert "cannot decode image" in lines[0]


def test_chessboard_tiny_image_and_bomb_are_clear_errors(tmp_path, capsys):
    (tmp_path / "one.png").write_bytes(_png(1, 1))
    assert main(["chessboard", "--board", "9x6", str(tmp_path / "one.png"), "-o", str(tmp_path / "c.yaml")]) == 2
    err = _err(capsys)
    assert "1 x 1 pixels, too small" in err and "internal error" not in err
    (tmp_path / "bomb.png").write_bytes(_png(30000, 30000, rows=8))
    assert main(["chessboard", "--board", "9x6", str(tmp_path / "bomb.png"), "-o", str(tmp_path / "c.yaml")]) == 2
    err = _err(capsys)
    assert "30000 x 30000" in err and "internal error" not in err


# -- SIGTERM ------------------------------------------------------------------------------


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs /proc")
def test_sigterm_stops_workers_and_exits_143(tmp_path, session):
    many = tmp_path / "many"
    many.mkdir()
    views = sorted((session / "views").glob("view_*.png"))
    for i in range(120):
        os.symlink(views[i % len(views)], many / f"v{i:03d}.png")
    out = tmp_path / "det.json"
    p = subprocess.Popen([sys.executable, "-m", "runecal", "detect", "--target", str(session / "tag.json"),
                          str(many), "-j", "2", "-o", str(out), "--no-progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while len(_children(p.pid)) < 2 and p.poll() is None and time.monotonic() - t0 < 60:
        time.sleep(0.02)
    kids = _children(p.pid)
    assert len(kids) >= 2, "the workers never started"
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err.decode()
    assert b"terminated" in err and b"Traceback" not in err
    deadline = time.monotonic() + 10
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(k) for k in kids), "a worker outlived SIGTERM"
    assert not out.exists()
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".runecal-tmp-")]


# -- output sets --------------------------------------------------------------------------


def test_output_set_is_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    b.write_text("old b")

    def fail(tmp):
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        with OutputSet() as s:
            s.add(a, "new a")
            s.add(b, fail)
            s.commit()
    assert a.read_text() == "old a" and b.read_text() == "old b"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["a.txt", "b.txt"]
    # a rename that fails (the destination became a folder) is reported with what was replaced
    with OutputSet() as s:
        s.add(a, "new a")
        s.add(b, "new b")
        b.unlink()
        b.mkdir()
        (b / "x").write_text("keep")
        with pytest.raises(OutputFileError, match=r"b\.txt.*already replaced: .*a\.txt"):
            s.commit()
    assert a.read_text() == "new a" and (b / "x").read_text() == "keep"
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".runecal-tmp-")]


def test_failed_report_leaves_previous_calibration(board_dets, tmp_path, capsys):
    d = board_dets
    out = tmp_path / "cam.yaml"
    write_camera(out, builtin_camera("small"))
    before = _bytes(out)
    (tmp_path / "rep").write_text("a file where the report folder should go")
    rc = main(["calibrate", "--target", str(d / "board.json"), str(d / "det.json"), "-o", str(out),
               "--iterations", "0", "--report", str(tmp_path / "rep"), "--quiet"])
    assert rc == 2 and "not a folder" in _err(capsys).replace("exists and is not", "not a folder")
    assert _bytes(out) == before
    assert not (tmp_path / "cam.json").exists() and not (tmp_path / "cam.cameramodel").exists()
    # the same run with a usable report folder writes all four together
    rc = main(["calibrate", "--target", str(d / "board.json"), str(d / "det.json"), "-o", str(out),
               "--iterations", "0", "--report", str(tmp_path / "rep2"), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert _bytes(out) != before
    assert (tmp_path / "cam.json").is_file() and (tmp_path / "cam.cameramodel").is_file()
    assert (tmp_path / "rep2" / "index.html").is_file()


def test_detect_failures_leave_previous_outputs(tmp_path, session, capsys):
    out = tmp_path / "det.json"
    img = sorted((session / "views").glob("view_*.png"))[0]
    assert main(["detect", "--target", str(session / "tag.json"), str(img), "-o", str(out), "-j", "1"]) == 0
    before = _bytes(out)
    capsys.readouterr()
    # no readable image: exit 1, the old file kept
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    assert main(["detect", "--target", str(session / "tag.json"), str(tmp_path / "junk.png"), "-o", str(out),
                 "-j", "1"]) == 1
    assert _bytes(out) == before
    # --draw into a path that is a file: exit 2 before detection, the old file kept
    (tmp_path / "drawn").write_text("file")
    assert main(["detect", "--target", str(session / "tag.json"), str(img), "-o", str(out), "-j", "1",
                 "--draw", str(tmp_path / "drawn")]) == 2
    assert "not a folder" in _err(capsys)
    assert _bytes(out) == before


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path, session):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = tmp_path / f".runecal-tmp-{dead}-det.json"
    stale.write_bytes(b"x" * 1000)
    mine = tmp_path / f".runecal-tmp-{os.getpid()}-other.json"
    mine.write_bytes(b"y")
    # the next write into that folder removes the dead process's temporary, not a live one's
    write_json(tmp_path / "det.json", {"a": 1})
    assert not stale.exists() and mine.exists()
    stale.write_bytes(b"x")
    assert remove_stale_temporaries(tmp_path) == [stale] and mine.exists()


# -- camera and target files validated on read -------------------------------------------


@pytest.mark.parametrize("field,value,expect", [
    ("fx", float("nan"), "fx"), ("fx", 0.0, "fx"), ("fy", -400.0, "fy"),
    ("k1", float("inf"), "k1"), ("cx", float("nan"), "cx")])
def test_bad_camera_values_are_refused_on_read(tmp_path, session, capsys, field, value, expect):
    import cv2

    K = SMALL.K.copy()
    dist = SMALL.dist.copy()
    pos = {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2)}
    if field in pos:
        K[pos[field]] = value
    else:
        dist[0] = value
    p = tmp_path / "bad.yaml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 320)
    fs.write("image_height", 240)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", dist.reshape(-1, 1))
    fs.release()
    img = sorted((session / "views").glob("view_*.png"))[0]
    assert main(["detect", "--target", str(session / "tag.json"), str(img), "--camera", str(p), "-o",
                 str(tmp_path / "o.json"), "-j", "1"]) == 2
    err = _err(capsys)
    assert expect in err and err.count("\n") == 1
    assert main(["compare", str(p), str(session / "small.yaml")]) == 2
    assert expect in _err(capsys)


def test_unparsable_camera_file_message(tmp_path, capsys):
    p = tmp_path / "c.yaml"
    p.write_bytes(b"\x00\x01 binary junk")
    assert main(["compare", str(p), str(p)]) == 2
    err = _err(capsys)
    assert "cannot parse camera file" in err and "exception set" not in err and "OpenCV(" not in err


def _bad_target(tmp_path, how):
    d = json.loads((Path(__file__).parents[1] / "targets" / "rune129_a4.json").read_text())
    if how == "negative radius":
        d["tags"][0]["radius"] = -5.0
    elif how == "nan radius":
        d["dots"][3]["radius"] = float("nan")
    elif how == "duplicate id":
        d["tags"][1]["id"] = d["tags"][0]["id"]
    elif how == "nan coordinate":
        d["dots"][7]["xyz"][0] = float("nan")
    p = tmp_path / "bad_target.json"
    p.write_text(json.dumps(d))
    return p


@pytest.mark.parametrize("how,expect", [("negative radius", "radius must be a positive"),
                                        ("nan radius", "radius must be a positive"),
                                        ("duplicate id", "appears twice"),
                                        ("nan coordinate", "non-finite coordinate")])
def test_bad_targets_are_refused_by_every_command(tmp_path, board_dets, session, capsys, how, expect):
    t = _bad_target(tmp_path, how)
    img = sorted((session / "views").glob("view_*.png"))[0]
    runs = [["detect", "--target", str(t), str(img), "-o", str(tmp_path / "o.json"), "-j", "1"],
            ["calibrate", "--target", str(t), str(board_dets / "det.json"), "-o", str(tmp_path / "c.yaml")],
            ["render", "--target", str(t), "--views", "1", "-o", str(tmp_path / "r"), "--quiet"]]
    for argv in runs:
        assert main(argv) == 2, argv[0]
        err = _err(capsys)
        assert expect in err and err.count("\n") == 1, (argv[0], err)
    assert main(["target", "check", str(t), "--json-only"]) == 1
    assert expect in capsys.readouterr().out


def test_target_size_options_are_bounded(tmp_path, capsys):
    for r in ("1e-9", "1e9", "nan"):
        assert main(["target", "tag", "--radius", r, "-o", str(tmp_path / "t")]) == 2
        assert "--radius must be between" in _err(capsys)
    assert not (tmp_path / "t.json").exists()


def test_output_parent_that_is_a_file(tmp_path, board_dets, capsys):
    (tmp_path / "f").write_text("x")
    assert main(["calibrate", "--target", str(board_dets / "board.json"), str(board_dets / "det.json"),
                 "-o", str(tmp_path / "f" / "cam.yaml")]) == 2
    err = _err(capsys)
    assert "is not a folder" in err and "Errno" not in err


# -- degenerate sessions fail -------------------------------------------------------------


def test_five_identical_views_fail_with_the_reason(board_dets, tmp_path, capsys):
    d = board_dets
    rc = main(["calibrate", "--target", str(d / "board.json"), str(d / "same.json"), "-o", str(tmp_path / "c.yaml"),
               "--quiet"])
    assert rc == 1
    assert "the 5 views are one view" in _err(capsys)
    assert not (tmp_path / "c.yaml").exists()


def test_stereo_with_the_same_images_on_both_sides_fails(board_dets, tmp_path, capsys):
    d = board_dets
    rc = main(["stereo", "--target", str(d / "board.json"), "--left", str(d / "det.json"), "--right",
               str(d / "det.json"), "-o", str(tmp_path / "rig.yaml"), "--quiet"])
    assert rc == 1
    assert "left and right images are the same" in _err(capsys)
    assert not (tmp_path / "rig.yaml").exists()


def test_sigma_explosion_is_refused():
    from runecal.calibrate.checks import MAX_REL_SIGMA_FOCAL, solution_degeneracy

    cam = builtin_camera("mild")
    assert solution_degeneracy({"fx": 1.0, "fy": 1.0, "cx": 1.0, "cy": 1.0}, cam) is None
    why = solution_degeneracy({"fx": 1.01 * MAX_REL_SIGMA_FOCAL * cam.fx, "fy": 1.0}, cam)
    assert why and "sigma(fx)" in why
    assert "not finite" in solution_degeneracy({"fx": 1.0, "fy": float("nan")}, cam)


# -- render into an existing session folder -----------------------------------------------


def test_render_replaces_an_earlier_session(tmp_path, session, capsys):
    out = tmp_path / "s"

    def render(folder, views):
        return main(["render", "--target", str(session / "tag.json"), "--camera", str(session / "small.yaml"),
                     "-o", str(folder), "--quiet", "--views", str(views)])

    assert render(out, 3) == 0
    assert render(out, 1) == 0
    assert sorted(p.name for p in out.glob("view_*")) == ["view_000.png"]
    from runecal.render import read_truth

    truths, _ = read_truth(out)
    assert [Path(t.image).name for t in truths] == ["view_000.png"]
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert render(other, 1) == 2
    assert "holds no runecal session" in _err(capsys)
    assert (other / "notes.txt").read_text() == "mine" and not (other / "truth.json").exists()


# -- RUNE-43: many corrected errors need the geometry -------------------------------------


def test_rune43_tags_read_with_many_errors_need_the_geometry():
    from runecal.calibrate.checks import RUNE43_MAX_ERRORS, tags_to_drop

    target = rune_board("rune43", "A4")
    cam = builtin_camera("mild")
    rt = np.array([0.2, -0.1, 0.05, -150.0, -100.0, 600.0])
    q = cam.project_board(rt, target.points)
    tags = []
    for k, t in enumerate(target.tags[:3]):
        idx = np.flatnonzero(target.dot_tag == k)
        tags.append(["rune43", t.id, 0, False, idx, q[idx]])
    assert tags_to_drop(tags, target.points, cam) == []
    # right place, many errors: the other tags place it, kept
    tags[2][2] = RUNE43_MAX_ERRORS + 2
    assert tags_to_drop(tags, target.points, cam) == []
    # a wrong id: the dots seen at tag 2's place are claimed for tag 5's points
    wrong = np.flatnonzero(target.dot_tag == 5)
    n = min(len(wrong), len(tags[2][4]))
    tags[2] = ["rune43", target.tags[5].id, RUNE43_MAX_ERRORS + 2, False, wrong[:n], tags[2][5][:n]]
    drop = tags_to_drop(tags, target.points, cam)
    assert [k for k, _ in drop] == [2] and "dot spacings" in drop[0][1]
    # board-guided tags carry their own evidence; RUNE-129 needs no bound
    tags[2][3] = True
    assert tags_to_drop(tags, target.points, cam) == []
    # alone in the view there is nothing to verify it against
    alone = [["rune43", target.tags[0].id, RUNE43_MAX_ERRORS + 1, False, tags[0][4], tags[0][5]]]
    assert [k for k, _ in tags_to_drop(alone, target.points, cam)] == [0]
    assert tags_to_drop([["rune129", 1, 12, False, tags[0][4], tags[0][5]]], target.points, cam) == []
