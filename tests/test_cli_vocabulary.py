"""One vocabulary across commands: --quiet, -j, -o/--output, the same --model list."""

import pytest

from runecal.cli import build_parser, main


def _options(name):
    parser = build_parser()
    sub = parser._subparsers._group_actions[0]
    p = sub.complete(name)
    opts = {}
    for a in p._actions:
        for s in a.option_strings:
            opts[s] = a
    return opts


@pytest.mark.parametrize("name", ["detect", "calibrate", "stereo", "rig", "chessboard", "check", "demo", "render"])
def test_quiet_everywhere(name):
    assert "--quiet" in _options(name)


@pytest.mark.parametrize("name", ["detect", "calibrate", "stereo", "rig", "chessboard", "check", "demo", "render",
                                  "compare"])
def test_jobs_everywhere(name):
    assert "-j" in _options(name) and _options(name)["-j"].default is None  # None: the machine's cores


@pytest.mark.parametrize("name", ["calibrate", "chessboard", "demo"])
def test_model_list_is_calibrate_s(name):
    from runecal.calibrate.solve import LENS_MODEL_CHOICES

    assert tuple(_options(name)["--model"].choices) == LENS_MODEL_CHOICES


@pytest.mark.parametrize("name", ["detect", "calibrate", "stereo", "rig", "chessboard", "demo"])
def test_output_is_dash_o(name):
    opts = _options(name)
    assert "-o" in opts and "--output" in opts
    assert opts["-o"].help and any(w in opts["-o"].help for w in ("file", "folder", "JSON", "yaml"))


def test_no_progress_still_works_with_a_deprecation_note(tmp_path, capsys):
    rc = main(["detect", "--target", str(tmp_path / "missing.json"), str(tmp_path), "-o", str(tmp_path / "d.json"),
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "--no-progress is deprecated, use --quiet" in err and "error" in err


@pytest.mark.parametrize("command", ["detect", "calibrate", "stereo", "rig"])
def test_focal_wherever_detection_runs_without_a_camera(command, capsys):
    from runecal.cli import main

    with pytest.raises(SystemExit):
        main([command, "--help"])
    assert "--focal" in capsys.readouterr().out
