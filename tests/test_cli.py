"""The command-line front end: help for every command, one-line errors, exit codes."""

import subprocess
import sys


from runecal.cli import COMMANDS, build_parser, main


def _run(*args):
    return subprocess.run([sys.executable, "-m", "runecal", *args], capture_output=True, text=True, timeout=120)


def test_top_level_help_lists_available_commands():
    r = _run("--help")
    assert r.returncode == 0
    assert "usage: runecal" in r.stdout
    parser = build_parser()
    names = parser._subparsers._group_actions[0].choices.keys()
    for name in names:
        assert name in r.stdout


def test_every_available_command_has_help():
    parser = build_parser()
    names = list(parser._subparsers._group_actions[0].choices.keys())
    for name in names:
        r = _run(name, "--help")
        assert r.returncode == 0, (name, r.stderr)
        assert f"runecal {name}" in r.stdout


def test_unknown_command_is_an_error():
    r = _run("no-such-command")
    assert r.returncode == 2
    assert "invalid choice" in r.stderr
    assert "Traceback" not in r.stderr


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "usage: runecal" in capsys.readouterr().out


def test_registry_modules_are_named_consistently():
    for name, module in COMMANDS:
        assert module == f"runecal.commands.{name}"
