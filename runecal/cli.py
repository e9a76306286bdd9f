"""runecal command-line entry point.

    runecal [--debug] COMMAND [options]

Commands are thin modules under ``runecal.commands``; each defines ``HELP`` (one line), a module
docstring (its ``--help`` text), ``add_arguments(parser)`` and ``run(args) -> int``, and does its
heavy imports inside ``run`` so that ``--help`` and argument errors are instant.

Errors are one line on stderr (``runecal COMMAND: error: ...``) and a non-zero exit: 2 for bad
arguments or input, 1 for a pipeline that could not finish, 130 on Ctrl-C. ``--debug`` shows
the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__

__all__ = ["main", "COMMANDS"]

#: (command name, module) in the order shown by ``runecal --help``: the pipeline order.
COMMANDS = [
    ("target", "runecal.commands.target"),
    ("render", "runecal.commands.render"),
    ("detect", "runecal.commands.detect"),
    ("calibrate", "runecal.commands.calibrate"),
    ("stereo", "runecal.commands.stereo"),
    ("chessboard", "runecal.commands.chessboard"),
    ("compare", "runecal.commands.compare"),
    ("demo", "runecal.commands.demo"),
]


def _available_commands():
    for name, modname in COMMANDS:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:
            if e.name == modname:  # not written yet
                continue
            raise
        yield name, mod


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="runecal",
        description="Camera calibration with RUNE-Tag targets: targets -> render -> detect -> calibrate -> report.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"runecal {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, mod in _available_commands():
        p = sub.add_parser(name, help=mod.HELP, description=mod.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run, _name=name)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    from .errors import InputFileError, RunecalError

    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print(f"runecal {args._name}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # one clear line, never a traceback (unless --debug)
        if args.debug:
            raise
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        if isinstance(e, (InputFileError, ValueError, TypeError, OSError)):
            code = 2
        elif isinstance(e, RunecalError):
            code = 1
        else:
            msg = f"internal error ({type(e).__name__}): {msg} (re-run with --debug for the traceback)"
            code = 1
        print(f"runecal {args._name}: error: {msg}", file=sys.stderr)
        return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
