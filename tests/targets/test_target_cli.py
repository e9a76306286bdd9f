"""`runecal target ...` end to end: files written, check passes, bad input is one clear line."""

import json

import numpy as np
import pytest

from runecal.cli import main
from runecal.coding import get_family
from runecal.targets import layout
from runecal.targets.model import read_target


def test_tag_with_direct_then_check_and_import(tmp_path, capsys):
    F = get_family("rune129")
    tid = int(F.ids[5])
    stem = tmp_path / "t"
    assert main(["target", "tag", "--family", "rune129", "--id", str(tid), "--radius", "50", "-o", str(stem),
                 "--direct"]) == 0
    for ext in (".json", ".svg", ".pdf"):
        assert (tmp_path / f"t{ext}").exists()
    assert (tmp_path / f"t_{tid}.txt").exists()
    d = json.loads((tmp_path / "t.json").read_text())
    assert d["family"] == "rune129" and d["tags"][0]["id"] == tid and d["tags"][0]["radius"] == 50.0
    dot = d["dots"][0]
    assert set(dot) >= {"tag", "layer", "sector", "xyz", "radius"}
    assert d["meta"]["generator"] == "runecal target" and "runecal" in d["meta"]
    t = read_target(tmp_path / "t.json")
    ref = layout.rune_tag("rune129", tid, radius=50.0)
    assert np.abs(t.dot_xyz - ref.dot_xyz).max() == 0
    capsys.readouterr()
    assert main(["target", "check", str(tmp_path / "t.json")]) == 0
    out = capsys.readouterr().out
    assert out.strip().endswith("OK") and "clean codewords" in out
    assert main(["target", "import-direct", str(tmp_path / f"t_{tid}.txt"), "-o", str(tmp_path / "imp")]) == 0
    imp = read_target(tmp_path / "imp.json")
    assert imp.tags[0].id == tid and np.abs(imp.dot_xyz - t.dot_xyz).max() < 1e-6
    assert main(["target", "check", str(tmp_path / "imp.json")]) == 0


def test_board_and_chessboard(tmp_path, capsys):
    F = get_family("rune43")
    ids = [int(i) for i in F.ids[[3, 8, 13, 21]]]
    assert main(["target", "board", "--family", "rune43", "--sheet", "A3", "--grid", "2x2", "--ids",
                 ",".join(map(str, ids)), "-o", str(tmp_path / "b")]) == 0
    b = read_target(tmp_path / "b.json")
    assert [x.id for x in b.tags] == ids and b.sheet_size == (420.0, 297.0)
    assert main(["target", "chessboard", "--inner", "9x6", "--square", "25", "--sheet", "A4",
                 "-o", str(tmp_path / "c")]) == 0
    c = read_target(tmp_path / "c.json")
    assert c.corners_shape == (9, 6) and c.square == 25.0 and len(c.corner_xyz) == 54
    capsys.readouterr()
    assert main(["target", "check", str(tmp_path / "b.json")]) == 0
    assert main(["target", "check", str(tmp_path / "c.json")]) == 0


@pytest.mark.parametrize("argv,needle", [
    (["target", "tag", "--family", "rune77", "-o", "X"], "unknown RUNE family"),
    (["target", "tag", "--id", "1", "-o", "X"], "not a valid rune129 id"),
    (["target", "board", "--sheet", "60x40", "--grid", "5x5", "-o", "X"], "too small"),
    (["target", "board", "--sheet", "Q9", "-o", "X"], "sheet must be"),
    (["target", "board", "--ids", "a,b", "-o", "X"], "--ids"),
    (["target", "chessboard", "--inner", "9x6", "--square", "60", "--sheet", "A4", "-o", "X"], "does not fit"),
    (["target", "check", "NOPE.json"], "not found"),
    (["target", "import-direct", "NOPE.txt", "-o", "X"], "not found"),
])
def test_bad_input_is_one_line(tmp_path, monkeypatch, capsys, argv, needle):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("runecal target: error:") and needle in err
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_check_fails_on_tampered_svg(tmp_path, capsys):
    assert main(["target", "tag", "--family", "rune43", "-o", str(tmp_path / "t")]) == 0
    svg = (tmp_path / "t.svg").read_text()
    i = svg.index('<circle cx="') + len('<circle cx="')
    j = svg.index('"', i)
    (tmp_path / "t.svg").write_text(svg[:i] + repr(float(svg[i:j]) + 1e-5) + svg[j:])
    capsys.readouterr()
    assert main(["target", "check", str(tmp_path / "t.json")]) == 1
    out = capsys.readouterr().out
    assert "problem: svg: circles" in out
