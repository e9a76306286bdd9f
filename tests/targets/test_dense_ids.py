"""`runecal target tag/board` default to the densest ids: the most dots per tag."""

import json

import numpy as np
import pytest

from runecal.cli import main
from runecal.coding.codes import get_family
from runecal.commands.target import dense_ids
from runecal.targets import layout


@pytest.mark.parametrize("family, most, fewest", [("rune43", 30, 13), ("rune129", 90, 57)])
def test_dense_ids_carry_the_most_dots(family, most, fewest):
    code = get_family(family)
    words = code.all_codewords()[np.asarray(code.ids)]
    # dots per sector: RUNE-43 symbol 1; RUNE-129 the set bits of symbol + 1 (three layers)
    per = np.array([1 if family == "rune43" and s == 1 else 0 for s in range(2)]) if family == "rune43" else \
        np.array([bin(s + 1).count("1") for s in range(7)])
    n = per[words].sum(axis=1)
    assert n.max() == most and n.min() == fewest
    ids = dense_ids(family, 6)
    assert len(set(ids)) == 6
    for i in ids:  # the printed tags themselves have that many dots
        assert len(layout.rune_tag(family, i).dot_xyz) == most


def test_cli_defaults_are_dense(tmp_path, capsys):
    assert main(["target", "tag", "--family", "rune43", "-o", str(tmp_path / "t")]) == 0
    d = json.loads((tmp_path / "t.json").read_text())
    assert len(d["tags"]) == 1 and d["tags"][0]["id"] == dense_ids("rune43", 1)[0]
    assert "30 dots" in capsys.readouterr().out
    assert main(["target", "board", "--family", "rune43", "-o", str(tmp_path / "b")]) == 0
    assert "180 dots" in capsys.readouterr().out  # 6 tags x 30 dots (the smallest ids give 104)
    assert main(["target", "board", "--family", "rune43", "--ids", "22,77", "-o", str(tmp_path / "c")]) == 0
    assert "ids 22, 77" in capsys.readouterr().out
