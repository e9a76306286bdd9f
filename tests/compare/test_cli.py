"""runecal compare / chessboard from the command line: outputs and clean errors."""

import numpy as np
import pytest

from runecal.camera import Camera, write_camera
from runecal.cli import main
from runecal.testing import data_dir

DATA = data_dir() / "opencv-stereo-chessboard"


def test_compare_cli(tmp_path, capsys):
    K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
    write_camera(tmp_path / "a.yaml", Camera(K=K, dist=np.zeros(5), size=(640, 480)))
    write_camera(tmp_path / "b.yaml", Camera(K=K * [[1.001], [1.001], [1]], dist=np.zeros(5), size=(640, 480)))
    assert main(["compare", str(tmp_path / "a.yaml"), str(tmp_path / "b.yaml"), "--report", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "at infinity" in out and "80.0 px" in out and "not available" in out
    assert (tmp_path / "r" / "index.html").is_file()
    assert main(["compare", str(tmp_path / "a.yaml")]) == 2
    assert "exactly two" in capsys.readouterr().err
    assert main(["compare", str(tmp_path / "a.yaml"), str(tmp_path / "zzz.yaml")]) == 2
    assert "not found" in capsys.readouterr().err


@pytest.mark.skipif(not DATA.is_dir(), reason="real chessboard photos not present")
def test_chessboard_cli_errors_and_mono(tmp_path, capsys):
    assert main(["chessboard", "--board", "9x6", "--square", "2q", str(DATA), "-o", str(tmp_path / "c.yaml")]) == 2
    assert "square must be" in capsys.readouterr().err
    assert main(["chessboard", "--board", "9x6", "-o", str(tmp_path / "c.yaml")]) == 2
    assert "no images" in capsys.readouterr().err
    files = [str(p) for p in sorted(DATA.glob("left0*.jpg"))]
    assert main(["chessboard", "--board", "9x6", "--detector", "classic", *files, "-o", str(tmp_path / "c.yaml")]) == 0
    out = capsys.readouterr().out
    assert "found in 9/9" in out and "1 square" in out and (tmp_path / "c.cameramodel").is_file()
