"""runecal chessboard: the target file of `runecal target chessboard`, exports exact or refused, run options."""

import pytest

from runecal.testing import data_dir

DATA = data_dir() / "opencv-stereo-chessboard"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="real chessboard photos not present")


def test_chessboard_cli_target_file_and_exports(tmp_path, capsys):
    import yaml

    from runecal.cli import main

    assert main(["target", "chessboard", "--inner", "9x6", "--square", "25", "-o", str(tmp_path / "board")]) == 0
    left = sorted(str(p) for p in DATA.glob("left*.jpg"))
    capsys.readouterr()
    # Kalibr cannot hold opencv5's k3: refused before anything runs, nothing written
    rc = main(["chessboard", "--target", str(tmp_path / "board.json"), *left, "-o", str(tmp_path / "out" / "c.yaml"),
               "--export", "kalibr"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "--model opencv4" in err and not (tmp_path / "out").exists()
    rc = main(["chessboard", "--board", "8x6", "--target", str(tmp_path / "board.json"), *left, "-o",
               str(tmp_path / "c.yaml")])
    assert rc == 2 and "disagrees" in capsys.readouterr().err
    rc = main(["chessboard", "--target", str(tmp_path / "board.json"), *left, "-o", str(tmp_path / "out" / "c.yaml"),
               "--model", "opencv4", "--export", "kalibr", "--export", "ros", "--camera-name", "left_cam", "-j", "2",
               "--quiet"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "13 by findChessboardCorners + cornerSubPix" in cap.out and "half-window 5 px" in cap.out
    assert "square size 25 mm" in cap.out and cap.err == ""  # --quiet, not a terminal: nothing on stderr
    kal = yaml.safe_load((tmp_path / "out" / "c_kalibr_camchain.yaml").read_text())["cam0"]
    assert kal["distortion_model"] == "radtan" and len(kal["distortion_coeffs"]) == 4
    assert 525 < kal["intrinsics"][0] < 540  # fx of the left camera (OpenCV: 532.8 px)
    ros = yaml.safe_load((tmp_path / "out" / "c_ros.yaml").read_text())
    assert ros["camera_name"] == "left_cam" and ros["distortion_model"] == "plumb_bob"


def test_chessboard_stereo_fix_intrinsics_takes_camera_files_as_stereo_does(tmp_path, capsys):
    import cv2
    import numpy as np

    from runecal.camera import read_camera
    from runecal.cli import main

    left = sorted(str(p) for p in DATA.glob("left*.jpg"))
    right = sorted(str(p) for p in DATA.glob("right*.jpg"))
    for side, files in (("l", left), ("r", right)):
        assert main(["chessboard", "--board", "9x6", *files, "-o", str(tmp_path / f"{side}.yaml"), "--quiet"]) == 0
    rc = main(["chessboard", "--board", "9x6", "--left", *left, "--right", *right, "-o", str(tmp_path / "rig.yaml"),
               "--fix-intrinsics", str(tmp_path / "l.yaml"), str(tmp_path / "r.yaml"), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    fs = cv2.FileStorage(str(tmp_path / "rig.yaml"), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("K1").mat(), read_camera(tmp_path / "l.yaml").K)
    np.testing.assert_array_equal(fs.getNode("D2").mat().ravel(), read_camera(tmp_path / "r.yaml").dist)
    fs.release()
    capsys.readouterr()
    for bad in (["--fix-intrinsics", str(tmp_path / "l.yaml")], ):
        rc = main(["chessboard", "--board", "9x6", "--left", *left, "--right", *right, "-o",
                   str(tmp_path / "rig2.yaml"), *bad])
        assert rc == 2 and "two camera files" in capsys.readouterr().err
    rc = main(["chessboard", "--board", "9x6", *left, "-o", str(tmp_path / "m.yaml"), "--fix-intrinsics"])
    assert rc == 2 and "stereo" in capsys.readouterr().err
