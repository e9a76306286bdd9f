"""RUNE_direct descriptors: format, round trip, and the original loader's rejections."""

import numpy as np
import pytest

from runecal.coding import get_family
from runecal.errors import TargetFileError
from runecal.targets import layout
from runecal.targets.rune_direct import direct_text, parse_direct, read_direct, write_direct, write_direct_all


def _lines(text):
    return text.splitlines()


@pytest.mark.parametrize("fam,slots,layers", [("rune129", 129, 3), ("rune43", 43, 1)])
def test_format(fam, slots, layers):
    F = get_family(fam)
    tid = int(F.ids[7])
    t = layout.rune_tag(fam, tid, radius=37.5, name="my tag")
    lines = _lines(direct_text(t))
    assert lines[:10] == ["RUNE_direct", "my_tag", "37.5", "mm", str(slots), "17.8", str(layers), "1.3", "-1",
                          str(F.original_id(tid))]
    recs = lines[10:]
    assert len(recs) == slots
    cx0, cy0 = t.tags[0].center
    word = F.codeword(tid)
    for slot, rec in enumerate(recs):
        s, l = divmod(slot, layers)
        present = layout.layers_of_symbol(fam, int(word[s]))[l]
        tok = rec.split()
        if not present:
            assert tok == ["0"]
            continue
        assert tok[0] == "1" and len(tok) == 10
        C = np.array([float(v) for v in tok[1:]]).reshape(3, 3)
        r = layout.ring_radius(fam, l, 37.5)
        th = 2 * np.pi * s / 43
        cx, cy = r * np.cos(th), r * np.sin(th)  # tag-centred, y up
        expect = np.array([[1, 0, -cx], [0, 1, -cy], [-cx, -cy, cx * cx + cy * cy - (r / 17.8) ** 2]])
        np.testing.assert_allclose(C, expect, rtol=0, atol=1e-9)
        k = t.dot_index(0, l, s)
        assert abs((t.dot_xyz[k, 0] - cx0) - cx) < 1e-9 and abs((cy0 - t.dot_xyz[k, 1]) - cy) < 1e-9


@pytest.mark.parametrize("fam", ["rune129", "rune43"])
def test_round_trip(tmp_path, fam):
    rng = np.random.default_rng(7)
    F = get_family(fam)
    for tid in rng.choice(F.ids, 3, replace=False):
        R = float(rng.uniform(10, 150))
        t = layout.rune_tag(fam, int(tid), radius=R)
        write_direct(tmp_path / "d.txt", t)
        r = read_direct(tmp_path / "d.txt")
        assert r.tags[0].id == t.tags[0].id and r.tags[0].radius == pytest.approx(R, abs=1e-9)
        np.testing.assert_array_equal(r.tags[0].codeword, t.tags[0].codeword)
        assert r.sheet_size == pytest.approx(t.sheet_size, abs=1e-9)
        assert np.abs(r.dot_xyz - t.dot_xyz).max() < 1e-6
        assert np.abs(r.dot_radius - t.dot_radius).max() < 1e-6
        assert r.meta["params"]["direct_max_deviation_mm"] < 1e-9
        assert r.meta["generator"] == "runecal target" and r.meta["params"]["kind"] == "import-direct"
        # and writes back the same descriptor
        a, b = parse_direct(direct_text(r)), parse_direct(direct_text(t))
        assert a.idx == b.idx and np.array_equal(a.present, b.present)
        assert np.nanmax(np.abs(a.centers - b.centers)) < 1e-9 and np.nanmax(np.abs(a.radii - b.radii)) < 1e-9


def test_board_export_one_file_per_tag(tmp_path):
    b = layout.rune_board("rune129", "A4", grid=(2, 1))
    paths = write_direct_all(tmp_path / "b", b)
    assert [p.name for p in paths] == [f"b_{x.id}.txt" for x in b.tags]
    for p, tag in zip(paths, b.tags):
        r = read_direct(p)
        assert r.tags[0].id == tag.id
        # tag-centred: the same dots relative to the centre
        sel = b.dot_tag == b.tag_index("rune129", tag.id)
        np.testing.assert_allclose(r.dot_xyz[:, :2] - r.tags[0].center, b.dot_xyz[sel, :2] - tag.center, atol=1e-6)


def test_reads_six_digit_files_like_the_original_writes(tmp_path):
    """The original generator writes C++ default precision (6 significant digits)."""
    t = layout.rune_tag("rune129", radius=50.0)
    lines = _lines(direct_text(t))
    six = lines[:10] + [" ".join(v if v in ("0", "1") else f"{float(v):.6g}" for v in rec.split()) for rec in lines[10:]]
    (tmp_path / "six.txt").write_text("\n".join(six) + "\n\n")
    r = read_direct(tmp_path / "six.txt")
    assert r.tags[0].id == t.tags[0].id
    assert 1e-7 < r.meta["params"]["direct_max_deviation_mm"] < 5e-3  # k = cx^2+cy^2-rho^2 to 6 digits
    assert np.abs(r.dot_xyz - t.dot_xyz).max() < 1e-9  # nominal geometry is kept


def _write(tmp_path, lines, name="x.txt"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_rejections(tmp_path):
    F = get_family("rune129")
    t = layout.rune_tag("rune129", int(F.ids[3]), radius=50.0)
    base = _lines(direct_text(t))
    recs = base[10:]

    # wrong idx
    bad = base[:9] + [str(int(base[9]) + 1)] + recs
    with pytest.raises(TargetFileError, match="idx"):
        read_direct(_write(tmp_path, bad))
    # one symbol error: flip a whole sector to another symbol -> decodable, but a correction
    word = F.codeword(t.tags[0].id).copy()
    s = 11
    word[s] = (word[s] + 1) % 7
    t2 = layout.rune_tag("rune129", int(F.ids[3]), radius=50.0)
    alt = list(recs)
    lay, sec, xyz, rho = layout.tag_dots("rune129", word, (0, 0), 50.0)
    for l in range(3):
        k = np.flatnonzero((sec == s) & (lay == l))
        if len(k):
            cx, cy, r = xyz[k[0], 0], -xyz[k[0], 1], rho[k[0]]
            cx, cy, r = float(cx), float(cy), float(r)
            alt[3 * s + l] = f"1 1.0 0.0 {-cx!r} 0.0 1.0 {-cy!r} {-cx!r} {-cy!r} {cx * cx + cy * cy - r * r!r}"
        else:
            alt[3 * s + l] = "0"
    with pytest.raises(TargetFileError, match="correct"):
        read_direct(_write(tmp_path, base[:10] + alt))
    # an empty sector is an erasure: not clean
    alt = list(recs)
    alt[3 * s:3 * s + 3] = ["0", "0", "0"]
    with pytest.raises(TargetFileError, match="erasure"):
        read_direct(_write(tmp_path, base[:10] + alt))
    # not a descriptor / truncated / not a circle / foreign layout / wrong layers / ratio
    with pytest.raises(TargetFileError, match="RUNE_direct"):
        read_direct(_write(tmp_path, ["RUNE_other"] + base[1:]))
    with pytest.raises(TargetFileError, match="ends before"):
        read_direct(_write(tmp_path, base[:50]))
    k = next(i for i, r in enumerate(recs) if r.startswith("1"))
    alt = list(recs)
    tok = alt[k].split()
    tok[5] = "2.0"  # C[1,1] != 1: an ellipse
    alt[k] = " ".join(tok)
    with pytest.raises(TargetFileError, match="not a circle"):
        read_direct(_write(tmp_path, base[:10] + alt))
    alt = list(recs)
    tok = alt[k].split()
    cx, cy = -float(tok[3]) + 0.5, -float(tok[6])  # centre moved 0.5 mm along x, same radius
    rho2 = float(tok[3]) ** 2 + float(tok[6]) ** 2 - float(tok[9])
    tok[3] = tok[7] = repr(-cx)
    tok[9] = repr(cx * cx + cy * cy - rho2)
    alt[k] = " ".join(tok)
    with pytest.raises(TargetFileError, match="off the RUNE geometry"):
        read_direct(_write(tmp_path, base[:10] + alt))
    with pytest.raises(TargetFileError, match="layers"):
        read_direct(_write(tmp_path, base[:6] + ["2"] + base[7:]))
    with pytest.raises(TargetFileError, match="radius ratio"):
        read_direct(_write(tmp_path, base[:5] + ["16"] + base[6:]))
    with pytest.raises(TargetFileError, match="one descriptor per file"):
        read_direct(_write(tmp_path, base + base))
    with pytest.raises(TargetFileError, match="not found"):
        read_direct(tmp_path / "nope.txt")


def test_units_are_converted(tmp_path):
    t = layout.rune_tag("rune43", radius=40.0)
    lines = _lines(direct_text(t))
    cm = lines[:2] + ["4", "cm"] + lines[4:10]
    for rec in lines[10:]:
        tok = rec.split()
        if tok[0] == "1":
            v = [float(x) for x in tok[1:]]
            v = [v[0], v[1], v[2] / 10, v[3], v[4], v[5] / 10, v[6] / 10, v[7] / 10, v[8] / 100]
            rec = "1 " + " ".join(repr(x) for x in v)
        cm.append(rec)
    p = _write(tmp_path, cm)
    d = parse_direct(p.read_text())
    assert d.radius == pytest.approx(40.0) and d.unit == "cm"
    r = read_direct(p)
    assert r.tags[0].radius == pytest.approx(40.0)
    assert np.abs(r.dot_xyz - t.dot_xyz).max() < 1e-6
