"""JSON, SVG and PDF forms of targets agree with the geometry to 1e-6 mm; check_target."""

import re
from pathlib import Path
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from runecal.targets import layout
from runecal.targets.check import check_target
from runecal.targets.model import read_target, write_target
from runecal.targets.pdf import MM_PER_PT, bezier_circle_error, read_pdf, target_pdf, write_pdf
from runecal.targets.svg import read_svg, write_svg

TOL = 1e-6  # mm: far below a printer's 0.01 mm resolution, far above float round-off


def _targets():
    return {
        "tag129": layout.rune_tag("rune129", radius=50.0),
        "tag43": layout.rune_tag("rune43", radius=33.3),
        "board129_a4": layout.rune_board("rune129", "A4"),
        "board43_letter": layout.rune_board("rune43", "Letter", landscape=False),
        "chess": layout.chessboard((9, 6), 25.0, sheet="A4"),
    }


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    d = tmp_path_factory.mktemp("targets")
    out = {}
    for k, t in _targets().items():
        stem = d / k
        write_target(f"{stem}.json", t)
        write_svg(f"{stem}.svg", t)
        write_pdf(f"{stem}.pdf", t)
        out[k] = (stem, t)
    return out


@pytest.mark.parametrize("key", ["tag129", "tag43", "board129_a4", "board43_letter", "chess"])
def test_json_round_trip(written, key):
    stem, t = written[key]
    r = read_target(f"{stem}.json")
    assert r.kind == t.kind and r.sheet_size == t.sheet_size and r.name == t.name
    np.testing.assert_array_equal(r.dot_xyz, t.dot_xyz)  # JSON floats are exact (repr round trip)
    np.testing.assert_array_equal(r.dot_radius, t.dot_radius)
    np.testing.assert_array_equal(r.corner_xyz, t.corner_xyz)
    assert [(x.id, tuple(x.center)) for x in r.tags] == [(x.id, tuple(x.center)) for x in t.tags]
    assert r.meta["params"] == t.meta["params"]


@pytest.mark.parametrize("key", ["tag129", "tag43", "board129_a4", "board43_letter", "chess"])
def test_svg_matches_json(written, key):
    stem, t = written[key]
    # parse independently of read_svg
    root = ET.parse(f"{stem}.svg").getroot()
    w, h = t.sheet_size
    assert root.get("width") == f"{w:.7f}".rstrip("0").rstrip(".") + "mm"
    assert abs(float(root.get("height")[:-2]) - h) < TOL
    assert np.allclose([float(v) for v in root.get("viewBox").split()], [0, 0, w, h], atol=TOL, rtol=0)
    ns = "{http://www.w3.org/2000/svg}"
    circ = np.array([[float(c.get(a)) for a in ("cx", "cy", "r")] for c in root.iter(ns + "circle")]).reshape(-1, 3)
    want = np.column_stack([t.dot_xyz[:, :2], t.dot_radius])
    assert circ.shape == want.shape
    assert np.abs(circ - want).max(initial=0) <= TOL
    s = read_svg(f"{stem}.svg")
    assert np.abs(s.circles - want).max(initial=0) <= TOL
    if t.kind == "chessboard":
        assert s.polygons.shape == t.squares.shape
        assert np.abs(s.polygons - t.squares).max() <= TOL
    text = " ".join(x.text for x in root.iter(ns + "text")).lower()
    assert "print at 100%" in text and "no scaling" in text and "100 mm" in text
    if t.kind == "rune":
        assert t.family in text and all(str(x.id) in text for x in t.tags)
        assert f"r = {t.tags[0].radius:.3f} mm" in text


@pytest.mark.parametrize("key", ["tag129", "tag43", "board129_a4", "board43_letter", "chess"])
def test_pdf_matches_json(written, key):
    stem, t = written[key]
    data = Path(f"{stem}.pdf").read_bytes()
    assert data.startswith(b"%PDF-1.4") and data.rstrip().endswith(b"%%EOF")
    # MediaBox in points, 1 pt = 25.4/72 mm
    mb = [float(v) for v in re.search(rb"/MediaBox \[([^\]]*)\]", data).group(1).split()]
    w, h = t.sheet_size
    assert abs(mb[2] * MM_PER_PT - w) < TOL and abs(mb[3] * MM_PER_PT - h) < TOL
    p = read_pdf(f"{stem}.pdf")
    assert p.xref_ok
    want = np.column_stack([t.dot_xyz[:, :2], t.dot_radius])
    assert p.circles.shape == want.shape
    assert np.abs(p.circles - want).max(initial=0) <= TOL
    # the drawn Bezier curves stay within the stated bound of each circle (<< 1 um)
    if len(want):
        assert np.all(p.circle_error <= bezier_circle_error(8) * t.dot_radius * 1.01 + 1e-7)
        assert p.circle_error.max() < 1e-3
    if t.kind == "chessboard":
        quads = np.array([q for q in p.polygons if len(q) == 4])
        for sq in t.squares:
            assert np.min(np.max(np.abs(quads - sq), axis=(1, 2))) <= TOL
    text = " ".join(p.texts).lower()
    assert "print at 100%" in text and "100 mm" in text
    # the scale bar: a filled rectangle exactly 100 mm long
    bars = [q for q in p.polygons if len(q) == 4 and abs(np.ptp(q[:, 0]) - 100.0) < TOL and np.ptp(q[:, 1]) < 2]
    assert bars


def test_bezier_bound():
    """Stated bound: 8 arcs deviate by <= 4.3e-6 r (12 nm for R = 50 mm outer dots)."""
    e8 = bezier_circle_error(8)
    assert 4.0e-6 < e8 < 4.3e-6
    assert bezier_circle_error(4) == pytest.approx(2.725e-4, rel=1e-2)
    assert e8 * 50 / 17.8 < 1.3e-5
    assert e8 * 235 < 1e-3


@pytest.mark.parametrize("key", ["tag129", "tag43", "board129_a4", "board43_letter", "chess"])
def test_check_target_passes(written, key):
    stem, _ = written[key]
    res = check_target(f"{stem}.json")
    assert res, res.problems
    assert res.deviations["svg"] <= TOL and res.deviations["pdf"] <= TOL
    assert res.lines[-1] == "OK"


def test_check_target_catches_disagreement(tmp_path):
    t = layout.rune_tag("rune129", radius=40.0)
    write_target(tmp_path / "a.json", t)
    write_svg(tmp_path / "a.svg", t)
    # a PDF with one dot moved by 2 um
    xyz = t.dot_xyz.copy()
    xyz[5, 0] += 2e-3
    moved = type(t)(**{**{f: getattr(t, f) for f in t.__dataclass_fields__}, "dot_xyz": xyz})
    (tmp_path / "a.pdf").write_bytes(target_pdf(moved))
    res = check_target(tmp_path / "a.json")
    assert not res and any(p.startswith("pdf: circles") for p in res.problems)
    # JSON whose codeword is not the printed dots: drop a dot
    keep = np.arange(len(t.dot_xyz)) != 3
    fields = {f: getattr(t, f) for f in t.__dataclass_fields__}
    for f in ("dot_tag", "dot_layer", "dot_sector", "dot_xyz", "dot_radius"):
        fields[f] = getattr(t, f)[keep]
    broken = type(t)(**fields)
    write_target(tmp_path / "b.json", broken)
    write_svg(tmp_path / "b.svg", broken)
    write_pdf(tmp_path / "b.pdf", broken)
    res = check_target(tmp_path / "b.json")
    assert not res and any("codeword" in p for p in res.problems)
    # missing files
    write_target(tmp_path / "c.json", t)
    res = check_target(tmp_path / "c.json")
    assert not res and any("missing" in p for p in res.problems)
    assert check_target(tmp_path / "c.json", files=False)
    assert not check_target(tmp_path / "b.json", files=False)
