"""Make printable calibration targets, import/export RUNE_direct descriptors, check targets.

    runecal target tag        [--family rune129] [--id ID] [--radius 50] [--margin MM] -o NAME [--direct]
    runecal target board      [--family rune129] [--sheet A4|A3|Letter|WxH] [--portrait] [--grid 3x2]
                              [--ids 1,2,3] [--radius MM] [--margin 10] [--gap MM] -o NAME [--direct]
    runecal target chessboard [--inner 9x6] [--square 25] [--margin MM] [--sheet A4] -o NAME
    runecal target import-direct FILE.txt -o NAME [--margin MM]
    runecal target check NAME.json [--json-only]

Every maker writes NAME.json (the description every other command reads: family, tags with id,
centre and radius, every dot with tag, layer, sector, centre x,y,z in mm and radius; or the
chessboard corners), NAME.svg and NAME.pdf at exact physical scale, with a scale bar and the
notice "print at 100% / actual size, no scaling". Print the PDF at 100% (no "fit to page")
and measure the scale bar. Lengths are mm in the board frame (origin top-left of the sheet,
x right, y down; see docs/conventions.md and docs/targets.md).

Ids: every id is a different codeword, i.e. a different pattern of dots. A RUNE-43 tag has one
dot per sector with the symbol 1, 13 to 30 of its 43 sectors depending on the id; a RUNE-129
sector holds 0 to 3 dots (its symbol's layers), 57 to 90 per tag. Every dot is a calibration
point and a reading of the code, so by default `tag` and `board` use the densest ids (most
dots; ties by the smaller id): RUNE-43 30 dots per tag (id 15471 first), RUNE-129 90 (id
289862 first). --id / --ids choose others (any valid id; `target check` names the ids).

--direct also writes NAME_<id>.txt, the original RUNE-Tag implementation's RUNE_direct
descriptor of each tag. `check` re-reads NAME.json, NAME.svg and NAME.pdf, checks they agree to
1e-6 mm and that every tag's dots are a clean codeword of its id, and prints e.g.:

    targets/rune129_tag.json: rune129 target 'rune129_tag', 1 tag(s) (ids 360), R = 50 mm, 74 dots, sheet 135 x 149 mm
    geometry: 74 dots match the RUNE geometry of their tags (max deviation 0 mm)
    codes: 1 of 1 tags are clean codewords of their ids (0 errors, 0 erasures, rotation 0)
    svg: 74 circles match the JSON to 4.9e-08 mm; page 135.000 x 149.000 mm
    pdf: 74 circles match the JSON to 4.2e-08 mm (Bezier within 1.2e-05 mm of the circles); page ...
    OK

Exit status 0 when everything agrees, 1 when `check` finds a problem, 2 on bad input.

Files: NAME.json, NAME.svg and NAME.pdf are written together (all or none). An existing
NAME.json that is not a runecal target is kept unless --force; the input of import-direct is
never replaced. --radius must be 2 mm to 10 m (smaller dots do not print).
"""

from __future__ import annotations

import argparse

HELP = "make RUNE tags, boards and chessboards (JSON + SVG + PDF); RUNE_direct; check a target"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="what", metavar="KIND", required=True)

    def outputs(p):
        from ..fileio import add_force_argument

        p.add_argument("-o", "--output", required=True, metavar="NAME",
                       help="output name: writes NAME.json, NAME.svg, NAME.pdf")
        p.add_argument("--name", help="target name recorded in the files (default: from NAME)")
        add_force_argument(p)

    p = sub.add_parser("tag", help="one RUNE tag on a sheet just large enough")
    p.add_argument("--family", default="rune129", help="rune129 (default) or rune43")
    p.add_argument("--id", type=int, default=None,
                   help="runecal tag id (default: the family's densest id, the most dots)")
    p.add_argument("--radius", type=float, default=50.0, help="outer ring radius R in mm (default 50)")
    p.add_argument("--margin", type=float, default=None,
                   help="white around the outer dots in mm (default max(10, 2 dot spacings))")
    p.add_argument("--direct", action="store_true", help="also write NAME_<id>.txt (RUNE_direct)")
    outputs(p)

    p = sub.add_parser("board", help="several distinct RUNE tags filling a sheet")
    p.add_argument("--family", default="rune129", help="rune129 (default) or rune43")
    p.add_argument("--sheet", default="A4", help="A5, A4, A3, A2, Letter, Legal, Tabloid or WxH in mm (default A4)")
    p.add_argument("--portrait", action="store_true", help="portrait orientation of a named sheet")
    p.add_argument("--grid", default=None, help="COLSxROWS (default: the grid of >= 6 tags with the largest R)")
    p.add_argument("--ids", default=None,
                   help="comma-separated distinct ids, row-major (default: the densest ids, the most dots)")
    p.add_argument("--radius", type=float, default=None, help="outer ring radius in mm (default: largest that fits)")
    p.add_argument("--margin", type=float, default=10.0, help="white border at the sheet edge, mm (default 10)")
    p.add_argument("--gap", type=float, default=None,
                   help="min white between neighbouring tags, mm (default 2 dot spacings)")
    p.add_argument("--direct", action="store_true", help="also write NAME_<id>.txt for every tag")
    outputs(p)

    p = sub.add_parser("chessboard", help="a plain chessboard (for comparisons)")
    p.add_argument("--inner", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    p.add_argument("--square", type=float, default=25.0, help="square size in mm (default 25)")
    p.add_argument("--margin", type=float, default=None, help="white around the squares, mm (default max(10, square/2))")
    p.add_argument("--sheet", default=None, help="centre the board on this sheet (default: just large enough)")
    p.add_argument("--portrait", action="store_true", help="portrait orientation of a named sheet")
    outputs(p)

    p = sub.add_parser("import-direct", help="a RUNE_direct descriptor -> NAME.json/.svg/.pdf")
    p.add_argument("file", help="RUNE_direct text file")
    p.add_argument("--margin", type=float, default=None, help="white around the outer dots in mm")
    outputs(p)

    p = sub.add_parser("check", help="re-read NAME.json/.svg/.pdf and check they agree")
    p.add_argument("json", help="target JSON written by runecal target")
    p.add_argument("--tol", type=float, default=1e-6, help="tolerance in mm (default 1e-6)")
    p.add_argument("--json-only", action="store_true", help="check the JSON alone (no SVG/PDF next to it)")


#: Smallest accepted tag radius R, mm: its dots (R / 17.8 at the outer ring, smaller inside)
#: would otherwise be below a printer's ~0.1 mm dot.
MIN_RADIUS_MM = 2.0
#: Largest accepted length (radius, margin, gap), mm: 10 m, beyond any print.
MAX_LENGTH_MM = 10000.0


def dense_ids(family: str, n: int) -> list[int]:
    """The ``n`` ids of ``family`` whose codewords carry the most dots (ties: smaller id first).

    A tag's dot count is the sum over its 43 sectors of the layers its symbol fills
    (:func:`runecal.targets.layout.layers_of_symbol`): RUNE-43 13-30, RUNE-129 57-90.
    """
    import numpy as np

    from ..coding.codes import get_family
    from ..targets.layout import family_name, layers_of_symbol

    fam = family_name(family)
    code = get_family(fam)
    ids = np.asarray(code.ids)
    per_symbol = np.array([sum(layers_of_symbol(fam, s)) for s in range(code.q)])
    words = code.all_codewords()[ids]
    n_dots = per_symbol[words].sum(axis=1)
    order = np.lexsort((ids, -n_dots))
    if n > len(order):
        raise ValueError(f"{fam} has only {len(order)} ids, {n} needed")
    return [int(i) for i in ids[order[:n]]]


def _stem(output: str) -> str:
    return output[:-5] if output.lower().endswith(".json") else output


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..targets import layout

    if args.what == "check":
        from ..targets.check import check_target

        res = check_target(args.json, tol=args.tol, files=not args.json_only)
        for line in res.lines:
            print(line)
        for p in res.problems:
            print(f"  problem: {p}")
        return 0 if res else 1

    from ..fileio import check_outputs, check_replaceable

    stem = _stem(args.output)
    name = args.name or Path(stem).name
    for opt in ("radius", "margin", "gap"):
        v = getattr(args, opt, None)
        lo = MIN_RADIUS_MM if opt == "radius" else 0.0
        if v is not None and not (lo <= v <= MAX_LENGTH_MM):
            raise ValueError(f"--{opt} must be between {lo:g} and {MAX_LENGTH_MM:g} mm, got {v:g}")
    outputs = [f"{stem}.json", f"{stem}.svg", f"{stem}.pdf"]
    check_outputs(outputs, [getattr(args, "file", None)])
    check_replaceable(outputs[0], ["runecal-target-1"], args.force, what="target")
    if args.what == "tag":
        tag_id = args.id if args.id is not None else dense_ids(args.family, 1)[0]
        t = layout.rune_tag(args.family, tag_id, radius=args.radius, margin=args.margin, name=name)
    elif args.what == "board":
        ids = None
        if args.ids:
            try:
                ids = [int(v) for v in args.ids.replace(" ", "").split(",") if v]
            except ValueError:
                raise ValueError(f"--ids must be comma-separated integers, got {args.ids!r}") from None
        kw = dict(sheet=args.sheet, radius=args.radius, margin=args.margin, gap=args.gap,
                  landscape=not args.portrait, name=name)
        grid = args.grid
        if ids is None:  # the layout's grid, filled with the densest ids
            t0 = layout.rune_board(args.family, ids=None, grid=grid, **kw)
            c, r = t0.meta["params"]["grid"]
            grid, ids = f"{c}x{r}", dense_ids(args.family, c * r)
        t = layout.rune_board(args.family, ids=ids, grid=grid, **kw)
    elif args.what == "chessboard":
        t = layout.chessboard(args.inner, square=args.square, margin=args.margin, name=name, sheet=args.sheet,
                              landscape=not args.portrait)
    elif args.what == "import-direct":
        from ..targets.rune_direct import read_direct

        t = read_direct(args.file, margin=args.margin, name=args.name or Path(stem).name)
    else:  # pragma: no cover - argparse restricts the choices
        raise ValueError(f"unknown target kind {args.what!r}")

    from ..targets.pdf import write_pdf
    from ..targets.svg import write_svg

    from dataclasses import replace

    meta = dict(t.meta)
    meta["command"] = "runecal target " + args.what
    meta["cli_args"] = {k: v for k, v in vars(args).items() if not k.startswith("_") and k != "force"}
    t = replace(t, meta=meta)
    from ..fileio import OutputSet, json_text

    if getattr(args, "direct", False):
        check_outputs([f"{stem}_{x.id}.txt" for x in t.tags], [getattr(args, "file", None)])
    # JSON, SVG, PDF (and RUNE_direct files) are one output set: renamed together once all are written
    with OutputSet() as out:
        out.add(outputs[0], json_text(t.to_dict()))
        out.add(outputs[1], lambda tmp: write_svg(tmp, t))
        out.add(outputs[2], lambda tmp: write_pdf(tmp, t))
        if getattr(args, "direct", False):
            from ..targets.rune_direct import write_direct

            for i, x in enumerate(t.tags):
                out.add(f"{stem}_{x.id}.txt", lambda tmp, i=i: write_direct(tmp, t, i))
        written = out.commit()
    w, h = t.sheet_size
    if t.kind == "rune":
        ids = ", ".join(str(x.id) for x in t.tags)
        print(f"{t.name}: {t.family}, {len(t.tags)} tag(s) (ids {ids}), R = {t.tags[0].radius:g} mm, "
              f"{len(t.dot_xyz)} dots, sheet {w:g} x {h:g} mm")
    else:
        c, r = t.corners_shape
        print(f"{t.name}: chessboard {c}x{r} inner corners, square {t.square:g} mm, sheet {w:g} x {h:g} mm")
    print("wrote " + ", ".join(written))
    print("print at 100% / actual size (no scaling) and check the scale bar")
    return 0
