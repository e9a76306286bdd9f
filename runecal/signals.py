"""SIGTERM handled like Ctrl-C: stop the worker processes, remove temporaries, exit 143.

SIGINT from a terminal reaches the whole process group, so forked workers stop by themselves;
SIGTERM (``kill PID``, a job scheduler, ``timeout``) reaches the main process only, and workers
left alone would keep computing, and hold the caller's stdout open, for minutes. The handler
installed by :func:`sigterm_handling` terminates every child process, then raises
:class:`runecal.errors.Terminated` in the main process so that the pipeline unwinds through its
``finally`` blocks (temporaries of :mod:`runecal.fileio` are removed) and the CLI exits
``128 + SIGTERM = 143``. A forked worker that inherits the handler dies at once, as under the
default action.
"""

from __future__ import annotations

import contextlib
import os
import signal
from typing import Iterator

from .errors import Terminated

__all__ = ["sigterm_handling", "stop_children", "terminated", "EXIT_SIGTERM"]

#: Exit status after SIGTERM (the shell's 128 + signal number).
EXIT_SIGTERM = 128 + int(signal.SIGTERM)

_owner_pid: int | None = None
_received = False


def terminated() -> bool:
    """Whether SIGTERM reached this process during :func:`sigterm_handling` (the exception the
    handler raises can be swallowed where Python ignores exceptions, e.g. in an at-fork hook;
    the CLI then reads this flag)."""
    return _received


def _children_of(pid: int) -> list[int]:
    """Pids whose parent is ``pid`` (from /proc; empty where /proc is missing)."""
    out = []
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            out = [int(x) for x in f.read().split()]
    except OSError:
        try:
            for d in os.listdir("/proc"):
                if d.isdigit():
                    try:
                        with open(f"/proc/{d}/stat") as f:
                            if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                                out.append(int(d))
                    except (OSError, IndexError, ValueError):
                        pass
        except OSError:
            pass
    return out


def stop_children() -> None:
    """Terminate every child process of this process (multiprocessing workers and others)."""
    import multiprocessing as mp

    for p in mp.active_children():
        with contextlib.suppress(Exception):
            p.terminate()
    for pid in _children_of(os.getpid()):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGTERM)


_forking = False
_pending = False


def _before_fork() -> None:
    global _forking
    _forking = True


def _after_fork_parent() -> None:
    # Python ignores (and prints) an exception raised inside an at-fork hook, so a SIGTERM
    # that arrived while a worker was being forked is delivered again once the fork is done
    global _forking, _pending
    _forking = False
    if _pending:
        _pending = False
        import threading

        # sent from another thread a moment later, so that the handler runs outside this hook
        pid = os.getpid()
        t = threading.Timer(0.02, os.kill, (pid, signal.SIGTERM))
        t.daemon = True
        t.start()


def _after_fork_child() -> None:
    global _forking, _pending
    _forking = _pending = False


os.register_at_fork(before=_before_fork, after_in_parent=_after_fork_parent, after_in_child=_after_fork_child)


def _on_sigterm(signum, frame) -> None:
    global _received, _pending
    if os.getpid() != _owner_pid:
        # a forked worker inherited this handler: end as the default action would
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        return
    _received = True
    if _forking:
        _pending = True
        return
    stop_children()
    raise Terminated()


@contextlib.contextmanager
def sigterm_handling() -> Iterator[None]:
    """Install the SIGTERM handler for the duration (main thread only; elsewhere a no-op)."""
    global _owner_pid
    try:
        old = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread
        yield
        return
    global _received
    prev_owner, _owner_pid = _owner_pid, os.getpid()
    _received = False
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
        _owner_pid = prev_owner
