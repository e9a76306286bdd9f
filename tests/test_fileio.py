"""Atomic writes leave either the old file or the new one, never a partial one."""

import json

import numpy as np
import pytest

from runecal.errors import InputFileError
from runecal.fileio import atomic_path, read_json, write_json


def test_write_json_numpy_and_atomic(tmp_path):
    p = tmp_path / "sub" / "x.json"
    write_json(p, {"a": np.arange(3), "b": np.float64(1.5), "c": np.int64(2), "d": np.bool_(True)})
    assert json.loads(p.read_text()) == {"a": [0, 1, 2], "b": 1.5, "c": 2, "d": True}
    assert [q.name for q in p.parent.iterdir()] == ["x.json"]


def test_failed_write_keeps_old_file(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("boom")
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["x.txt"]


def test_read_json_errors(tmp_path):
    with pytest.raises(InputFileError, match="not found"):
        read_json(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputFileError, match="not valid JSON"):
        read_json(bad)
