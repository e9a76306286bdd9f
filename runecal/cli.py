"""runecal command-line entry point.

    runecal [--debug] COMMAND [options]

Commands are thin modules under ``runecal.commands``; each defines ``HELP`` (one line), a module
docstring (its ``--help`` text), ``add_arguments(parser)`` and ``run(args) -> int``, and does its
heavy imports inside ``run`` so that ``--help`` and argument errors are instant.

Errors are one line on stderr (``runecal COMMAND: error: ...``) and a non-zero exit: 2 for bad
arguments or input, 1 for a pipeline that could not finish, 130 on Ctrl-C, 143 on SIGTERM
(worker processes stopped, temporaries removed). ``--debug`` shows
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
    ("rig", "runecal.commands.rig"),
    ("chessboard", "runecal.commands.chessboard"),
    ("compare", "runecal.commands.compare"),
    ("check", "runecal.commands.check"),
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


class _LazyCommands(argparse._SubParsersAction):
    """Sub-command action that adds a command's own arguments only when that command is chosen.

    ``runecal --help`` needs each command's one-line ``HELP`` only; ``runecal detect ...`` needs
    detect's arguments only. A command's ``add_arguments`` may import what its defaults come from
    (``calibrate`` imports its parameter dataclass, hence numpy), so calling it for every command
    on every start would charge all of them to each.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._pending: dict[str, object] = {}

    def add_command(self, name: str, mod) -> argparse.ArgumentParser:
        p = self.add_parser(name, help=mod.HELP, description=mod.__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(_run=mod.run, _name=name)
        self._pending[name] = mod
        return p

    def complete(self, name: str) -> argparse.ArgumentParser:
        """Add the arguments of command ``name`` (once) and return its parser."""
        mod = self._pending.pop(name, None)
        if mod is not None:
            mod.add_arguments(self._name_parser_map[name])
        return self._name_parser_map[name]

    def __call__(self, parser, namespace, values, option_string=None):
        if values and values[0] in self._name_parser_map:
            self.complete(values[0])
        super().__call__(parser, namespace, values, option_string)


def build_parser() -> argparse.ArgumentParser:
    """The ``runecal`` parser; a command's own arguments are added when it is parsed.

    ``parser._subparsers._group_actions[0].complete(name)`` adds them up front (for tools that
    inspect a command's parser without parsing).
    """
    parser = argparse.ArgumentParser(
        prog="runecal",
        description="Camera calibration with RUNE-Tag targets: targets -> render -> detect -> calibrate -> report.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"runecal {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", action=_LazyCommands)
    for name, mod in _available_commands():
        sub.add_command(name, mod)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    from .errors import InputFileError, RunecalError, Terminated
    from .signals import EXIT_SIGTERM, sigterm_handling

    try:
        with sigterm_handling():  # SIGTERM: workers stopped, temporaries removed, exit 143
            return int(args._run(args) or 0)
    except KeyboardInterrupt:
        from .fileio import remove_own_temporaries

        remove_own_temporaries()
        print(f"runecal {args._name}: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        from .fileio import remove_own_temporaries

        remove_own_temporaries()
        print(f"runecal {args._name}: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_SIGTERM
    except Exception as e:  # one clear line, never a traceback (unless --debug)
        from .signals import terminated

        if terminated():  # SIGTERM's exception was swallowed (an at-fork hook); what failed is its effect
            from .fileio import remove_own_temporaries

            remove_own_temporaries()
            print(f"runecal {args._name}: terminated (SIGTERM)", file=sys.stderr)
            return EXIT_SIGTERM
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
