"""The ready-made targets in ``targets/`` are what targets/README.md says: re-running each command
of its table regenerates every committed file byte for byte."""

import re
import shlex
from pathlib import Path

import pytest

from runecal.cli import main

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "targets" / "README.md"


def _commands() -> list[list[str]]:
    cmds = re.findall(r"`runecal (target [^`]+)`", README.read_text())
    return [shlex.split(c) for c in cmds if " -o targets/" in c]


def test_readme_lists_every_ready_made_target():
    stems = {a[a.index("-o") + 1].removeprefix("targets/") for a in _commands()}
    committed = {p.stem for p in (ROOT / "targets").glob("*.json")}
    assert committed and stems == committed


@pytest.mark.parametrize("argv", _commands(), ids=lambda a: a[a.index("-o") + 1])
def test_ready_made_target_regenerates_byte_for_byte(argv, tmp_path, monkeypatch):
    # run from a scratch root, as the README's commands run from the repository root (the JSON
    # records the output path it was given)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "targets").mkdir()
    assert main(argv) == 0
    out = tmp_path / "targets"
    made = sorted(p.name for p in out.iterdir())
    assert made, "the command wrote nothing"
    for name in made:
        committed = ROOT / "targets" / name
        assert committed.is_file(), f"{name} is not committed in targets/"
        assert (out / name).read_bytes() == committed.read_bytes(), f"{name} differs from targets/{name}"
