"""Geometry of RUNE tags, boards and chessboards (runecal.targets.layout)."""

import numpy as np
import pytest

from runecal.coding import get_family
from runecal.targets import layout
from runecal.targets.layout import chessboard, rune_board, rune_tag, tag_dots

FAMS = ["rune43", "rune129"]


def _expected_dots(fam, word, center, R):
    """The tag geometry of docs/conventions.md written out sector by sector (independent of tag_dots' vectorisation)."""
    out = []
    for s, x in enumerate(word):
        th = 2 * np.pi * s / 43
        if fam == "rune43":
            layers = [(0, R)] if x == 1 else []
        else:
            c = x + 1 if x >= 0 else 0
            layers = [(l, R * (4 + l) / 6) for l, bit in enumerate((4, 2, 1)) if c & bit]
        for l, r in layers:
            out.append((l, s, center[0] + r * np.cos(th), center[1] - r * np.sin(th), r / 17.8))
    return np.array(out, float).reshape(-1, 5)


@pytest.mark.parametrize("fam", FAMS)
@pytest.mark.parametrize("center", [(0.0, 0.0), (123.4, 56.7), (1.0e4, -3.0e3)])
def test_tag_dots_match_the_geometry(fam, center):
    rng = np.random.default_rng(1)
    F = get_family(fam)
    for tid in rng.choice(F.ids, 5, replace=False):
        word = F.codeword(int(tid))
        R = float(rng.uniform(5, 200))
        layer, sector, xyz, rho = tag_dots(fam, word, center, R)
        exp = _expected_dots(fam, word, center, R)
        np.testing.assert_array_equal(layer, exp[:, 0])
        np.testing.assert_array_equal(sector, exp[:, 1])
        # far from the origin the coordinates are ~1e4 mm: relative double precision
        np.testing.assert_allclose(xyz[:, :2], exp[:, 2:4], rtol=0, atol=1e-9 * (1 + abs(center[0])))
        np.testing.assert_array_equal(xyz[:, 2], 0.0)
        np.testing.assert_allclose(rho, exp[:, 4], rtol=1e-14)
        L = 1 if fam == "rune43" else 3
        slots = L * sector + layer
        assert np.all(np.diff(slots) > 0), "dots must come in slot order"


def test_tag_dots_match_the_original_generator_output():
    """Circles printed by the original generator for a 100 mm (R = 50) RUNE-129 tag.

    From the descriptor ``runeTags/R129-1.txt`` of mziccard/RuneTagDrawer (6 significant
    digits, tag-centred, y up): slot -> (cx, cy, cx^2 + cy^2 - rho^2).
    """
    ref = {0: (33.3333, 0.0, 1107.6), 2: (50.0, 0.0, 2492.11), 3: (32.9781, 4.85337, 1107.6),
           5: (49.4672, 7.28006, 2492.11), 7: (39.9, 12.0041, 1730.63), 123: (31.92, -9.60334, 1107.6),
           125: (47.88, -14.405, 2492.11)}
    word = np.zeros(43, int) + 6  # every slot filled: c = 7
    layer, sector, xyz, rho = tag_dots("rune129", word, (0.0, 0.0), 50.0)
    for slot, (cx, cy, k) in ref.items():
        i = slot  # all 129 slots present, in slot order
        assert 3 * sector[i] + layer[i] == slot
        x, y = xyz[i, 0], -xyz[i, 1]  # board y down -> descriptor y up
        assert abs(x - cx) < 1e-4 and abs(y - cy) < 1e-4
        assert abs(x * x + y * y - rho[i] ** 2 - k) < 0.01


@pytest.mark.parametrize("fam", FAMS)
def test_symbol_layers_agree_with_coding(fam):
    F = get_family(fam)
    for s in range(F.q):
        assert layout.layers_of_symbol(fam, s) == tuple(F.symbol_layers(s))
        assert layout.symbol_of_layers(fam, layout.layers_of_symbol(fam, s)) == s
        assert F.symbol_from_layers(layout.layers_of_symbol(fam, s)) == s
    assert not any(layout.layers_of_symbol(fam, -1))


def test_tag_dots_rejects_bad_input():
    with pytest.raises(ValueError, match="43 symbols"):
        tag_dots("rune129", np.zeros(42, int), (0, 0), 50)
    with pytest.raises(ValueError, match="0..6"):
        tag_dots("rune129", np.full(43, 7), (0, 0), 50)
    with pytest.raises(ValueError, match="radius"):
        tag_dots("rune43", np.zeros(43, int), (0, 0), -1)
    with pytest.raises(ValueError, match="unknown RUNE family"):
        tag_dots("rune99", np.zeros(43, int), (0, 0), 50)


@pytest.mark.parametrize("fam", FAMS)
@pytest.mark.parametrize("R", [10.0, 50.0, 120.0])
def test_rune_tag_sheet(fam, R):
    F = get_family(fam)
    t = rune_tag(fam, radius=R)
    assert t.kind == "rune" and len(t.tags) == 1
    tag = t.tags[0]
    assert tag.id in set(F.ids.tolist())
    np.testing.assert_array_equal(tag.codeword, F.codeword(tag.id))
    w, h = t.sheet_size
    outer = R * (1 + 1 / 17.8)
    margin = max(10.0, 4 * R * np.sin(np.pi / 43))
    footer = layout.SheetStyle().footer
    assert h == np.ceil(2 * (outer + margin)) + footer and w == np.ceil(max(2 * (outer + margin), 100 + 2 * margin))
    assert tag.center[0] == pytest.approx(w / 2) and tag.center[1] == pytest.approx((h - footer) / 2)
    p, r = t.dot_xyz[:, :2], t.dot_radius
    # white of at least `margin` around the outer dots on every side (below: then the footer)
    assert np.min(p[:, 0] - r) >= margin - 1e-9 and np.max(p[:, 0] + r) <= w - margin + 1e-9
    assert np.min(p[:, 1] - r) >= margin - 1e-9
    assert np.max(p[:, 1] + r) <= h - layout.SheetStyle().footer - margin + 1e-9
    assert t.meta["generator"] == "runecal target" and t.meta["params"]["id"] == tag.id
    assert "runecal" in t.meta


def test_rune_tag_bad_input():
    F = get_family("rune129")
    bad = int(np.setdiff1d(np.arange(200), F.ids)[0])
    with pytest.raises(ValueError, match="not a valid rune129 id"):
        rune_tag("rune129", bad)
    with pytest.raises(ValueError, match="unknown RUNE family"):
        rune_tag("rune7")
    with pytest.raises(ValueError, match="radius"):
        rune_tag("rune43", radius=0)


def _min_gap(t):
    """Smallest white distance between dots of different tags, mm."""
    best = np.inf
    for a in range(len(t.tags)):
        for b in range(a + 1, len(t.tags)):
            pa, ra = t.dot_xyz[t.dot_tag == a, :2], t.dot_radius[t.dot_tag == a]
            pb, rb = t.dot_xyz[t.dot_tag == b, :2], t.dot_radius[t.dot_tag == b]
            d = np.linalg.norm(pa[:, None] - pb[None], axis=2) - ra[:, None] - rb[None]
            best = min(best, d.min())
    return best


@pytest.mark.parametrize("fam", FAMS)
@pytest.mark.parametrize("sheet,landscape", [("A4", True), ("A3", True), ("Letter", True), ("A4", False),
                                             ((500.0, 350.0), True)])
def test_rune_board_fills_the_sheet(fam, sheet, landscape):
    style = layout.SheetStyle()
    t = rune_board(fam, sheet=sheet, landscape=landscape)
    w, h = t.sheet_size
    if isinstance(sheet, str):
        exp = layout.SHEETS[sheet] if landscape else layout.SHEETS[sheet][::-1]
        assert (w, h) == exp
    ids = [x.id for x in t.tags]
    assert len(ids) >= 6 and len(set(ids)) == len(ids)
    F = get_family(fam)
    assert set(ids) <= set(F.ids.tolist())
    R = t.tags[0].radius
    assert all(x.radius == R for x in t.tags)
    p, r = t.dot_xyz[:, :2], t.dot_radius
    m = 10.0
    assert np.min(p[:, 0] - r) >= m - 1e-9 and np.max(p[:, 0] + r) <= w - m + 1e-9
    assert np.min(p[:, 1] - r) >= m - 1e-9 and np.max(p[:, 1] + r) <= h - m - style.footer + 1e-9
    # neighbouring tags keep two outer dot spacings of white between them
    assert _min_gap(t) >= 4 * R * np.sin(np.pi / 43) - 1e-9
    # the radius is the largest of the chosen grid (to the 0.1 mm rounding)
    cols, rows = t.meta["params"]["grid"]
    with pytest.raises(ValueError, match="does not fit"):
        rune_board(fam, sheet=sheet, landscape=landscape, grid=(cols, rows), radius=R + 0.1)
    # the tags spread over the sheet: dots reach within one cell margin of every side
    assert np.min(p[:, 0]) < w / cols and np.max(p[:, 0]) > w - w / cols


def test_rune_board_grid_ids_and_errors():
    F = get_family("rune129")
    ids = [int(i) for i in F.ids[10:14]]
    t = rune_board("rune129", sheet="A4", ids=ids, grid="2x2")
    assert [x.id for x in t.tags] == ids
    c = np.array([x.center for x in t.tags])
    assert c[0, 1] == c[1, 1] < c[2, 1] == c[3, 1] and c[0, 0] == c[2, 0] < c[1, 0] == c[3, 0]  # row-major
    t2 = rune_board("rune129", sheet="A4", ids=ids)  # grid chosen for 4 ids
    assert np.prod(t2.meta["params"]["grid"]) == 4
    t3 = rune_board("rune129", sheet="A4", grid=(2, 1), radius=30.0, gap=5.0)
    assert t3.tags[0].radius == 30.0 and len(t3.tags) == 2
    with pytest.raises(ValueError, match="distinct"):
        rune_board("rune129", ids=[ids[0], ids[0]])
    with pytest.raises(ValueError, match="cells"):
        rune_board("rune129", ids=ids, grid=(3, 2))
    with pytest.raises(ValueError, match="too small"):
        rune_board("rune129", sheet=(60, 40), grid=(4, 4))
    with pytest.raises(ValueError, match="sheet"):
        rune_board("rune129", sheet="B7")
    with pytest.raises(ValueError, match="grid"):
        rune_board("rune129", grid="3by2")
    with pytest.raises(ValueError, match="not a valid"):
        rune_board("rune129", ids=[-1, 5])


@pytest.mark.parametrize("inner,square,sheet", [((9, 6), 25.0, None), ((9, 6), 25.0, "A4"), ((7, 5), 30.0, None),
                                                ((4, 3), 12.5, (100.0, 100.0))])
def test_chessboard_geometry(inner, square, sheet):
    t = chessboard(inner, square, sheet=sheet)
    cols, rows = inner
    assert t.kind == "chessboard" and t.corners_shape == (cols, rows) and t.square == square
    assert t.corner_xyz.shape == (cols * rows, 3)
    d = np.diff(t.corner_xyz.reshape(rows, cols, 3), axis=1)
    np.testing.assert_allclose(d, np.broadcast_to([square, 0, 0], d.shape), atol=1e-12)
    d = np.diff(t.corner_xyz.reshape(rows, cols, 3), axis=0)
    np.testing.assert_allclose(d, np.broadcast_to([0, square, 0], d.shape), atol=1e-12)
    n_black = ((cols + 1) * (rows + 1) + 1) // 2
    assert t.squares.shape == (n_black, 4, 2)
    # every inner corner is a vertex of exactly two black squares
    verts = t.squares.reshape(-1, 2)
    for c in t.corner_xyz[:, :2]:
        assert np.sum(np.all(np.abs(verts - c) < 1e-9, axis=1)) == 2
    # top-left square is black; squares are counter-clockwise as seen on the print (y down)
    o = t.corner_xyz[0, :2] - square
    assert np.any(np.all(np.abs(t.squares[:, 0] - o) < 1e-9, axis=1))
    x, y = t.squares[..., 0], t.squares[..., 1]
    area = 0.5 * np.sum(x * np.roll(y, -1, 1) - np.roll(x, -1, 1) * y, axis=1)  # > 0: clockwise in x-right/y-down
    assert np.all(area < 0) or np.all(area > 0)
    w, h = t.sheet_size
    assert np.all(t.squares[..., 0] >= 10 - 1e-9) and np.all(t.squares[..., 0] <= w - 10 + 1e-9)
    assert np.all(t.squares[..., 1] >= 10 - 1e-9) and np.all(t.squares[..., 1] <= h - 10 - layout.SheetStyle().footer + 1e-9)


def _render_chessboard(t, px_per_mm):
    """Black squares on white, 4x4 supersampled; pixel (u, v) covers board [u, u+1] / px_per_mm."""
    w, h = t.sheet_size
    ss = 4
    n_u, n_v = int(round(w * px_per_mm)), int(round(h * px_per_mm))
    x = (np.arange(n_u * ss) + 0.5) / (ss * px_per_mm)
    y = (np.arange(n_v * ss) + 0.5) / (ss * px_per_mm)
    black = np.zeros((len(y), len(x)), bool)
    for q in t.squares:
        (x0, y0), (x1, y1) = q.min(axis=0), q.max(axis=0)
        black[np.ix_((y >= y0) & (y < y1), (x >= x0) & (x < x1))] = True
    img = 255.0 * (1.0 - black.reshape(n_v, ss, n_u, ss).mean(axis=(1, 3)))
    return np.round(img).astype(np.uint8)


@pytest.mark.parametrize("inner", [(9, 6), (7, 5)])
def test_chessboard_corner_order_matches_opencv(inner):
    """findChessboardCorners on a fronto-parallel view reports corner_xyz in the same order."""
    import cv2

    s = 3.3  # px / mm (edges off the pixel grid)
    t = chessboard(inner, 20.0)
    img = _render_chessboard(t, s)
    found, q = cv2.findChessboardCorners(img, inner)
    assert found
    q = cv2.cornerSubPix(img, q, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
    expect = t.corner_xyz[:, :2] * s - 0.5  # board mm -> pixel (0,0 = centre of the top-left pixel)
    err = np.linalg.norm(q.reshape(-1, 2) - expect, axis=1)
    assert err.max() < 0.25, err.max()  # px; a reversed order would be off by the board size
    # the sector-based detector finds the same corners but may start from the far end
    # (opencv/opencv#22083); callers using it must compare against corner_xyz[::-1] too
    found, q2 = cv2.findChessboardCornersSB(img, inner)
    assert found
    q2 = q2.reshape(-1, 2)
    assert min(np.abs(q2 - expect).max(), np.abs(q2[::-1] - expect).max()) < 0.25


def test_chessboard_bad_input():
    with pytest.raises(ValueError, match="2x2"):
        chessboard((1, 5))
    with pytest.raises(ValueError, match="does not fit"):
        chessboard((9, 6), 40.0, sheet="A4")
    with pytest.raises(ValueError, match="square"):
        chessboard((9, 6), -3)
