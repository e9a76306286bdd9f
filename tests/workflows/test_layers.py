"""The workflows sit above the domain packages: they alone expand folders, and the chessboard
detector does not reach up into the rig solvers."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from runecal.errors import InputFileError
from runecal.workflows.files import IMAGE_EXTENSIONS, list_images


def test_list_images_expands_folders_sorted_by_extension(tmp_path):
    for name in ("b.png", "a.JPG", "notes.txt", "c.tiff"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "d.png").write_bytes(b"")
    extra = tmp_path / "sub" / "d.png"
    assert list_images([tmp_path, extra]) == [str(tmp_path / n) for n in ("a.JPG", "b.png", "c.tiff")] + [str(extra)]
    assert ".png" in IMAGE_EXTENSIONS and ".txt" not in IMAGE_EXTENSIONS
    with pytest.raises(InputFileError, match="no such image file or folder"):
        list_images([tmp_path / "missing"])


def test_detect_paths_takes_files_only(tmp_path):
    """A folder given to the detector is one unreadable input, not a glob."""
    from runecal.detect import detect_paths
    from runecal.targets import read_target

    target = read_target(Path(__file__).resolve().parents[2] / "targets" / "rune129_a4.json")
    (tmp_path / "a.png").write_bytes(b"")
    dets = detect_paths([tmp_path], target, progress=False)
    assert len(dets) == 1 and dets[0].skipped and dets[0].path == str(tmp_path)


def _imported(module: str) -> set[str]:
    probe = f"import json, sys, {module}; print(json.dumps(sorted(sys.modules)))"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    return set(json.loads(r.stdout))


def test_chessboard_detection_imports_no_solver_package():
    mods = _imported("runecal.chessboard")
    assert not {m for m in mods if m.split(".")[:2] in (["runecal", "stereo"], ["runecal", "rig"],
                                                        ["runecal", "workflows"])}


def test_observations_import_no_domain_package():
    mods = _imported("runecal.observations")
    assert not {m for m in mods if m.startswith("runecal.") and m.split(".")[1] in
                ("calibrate", "detect", "stereo", "rig", "chessboard", "check", "workflows")}


@pytest.mark.parametrize("module,name", [("mono", "MonoRun"), ("stereo", "StereoRun"), ("rig", "RigRun"),
                                         ("chessboard", "ChessboardRun"), ("chessboard", "ChessboardStereoRun"),
                                         ("check", "CheckRun")])
def test_runs_are_frozen_records(module, name):
    import importlib

    cls = getattr(importlib.import_module(f"runecal.workflows.{module}"), name)
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    fields = {f.name for f in dataclasses.fields(cls)}
    assert {"summary", "notes", "written"} <= fields


def test_inputs_without_images_are_an_input_file_error(tmp_path):
    """A folder without images is the same bad input to every workflow: InputFileError."""
    from runecal.workflows.chessboard import run_chessboard, run_chessboard_stereo
    from runecal.workflows.mono import run_mono

    target = Path(__file__).resolve().parents[2] / "targets" / "rune129_a4.json"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputFileError, match="no images found"):
        run_chessboard([str(empty)], "9x6", "25", str(tmp_path / "c.yaml"))
    with pytest.raises(InputFileError, match="no images found"):
        run_chessboard_stereo([str(empty)], [str(empty)], "9x6", "25", str(tmp_path / "rig.yaml"))
    with pytest.raises(InputFileError, match="no images found"):
        run_mono([str(empty)], str(target), str(tmp_path / "m.yaml"), progress=False)
