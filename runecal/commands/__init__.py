"""Thin command-line front ends over the runecal API (one module per command).

Shared by the commands: the ``-j/--jobs`` option. Its default is every core this process may
use (``os.process_cpu_count()``, else ``os.cpu_count()``); the environment variable
``RUNECAL_JOBS`` overrides that default, ``-j N`` overrides both. Results do not depend on it:
each image is processed alone, in any worker, the same way.
"""

import os

#: Environment variable that sets the default number of worker processes.
JOBS_ENV = "RUNECAL_JOBS"


def machine_jobs() -> int:
    """Cores this process may run on (at least 1)."""
    count = getattr(os, "process_cpu_count", os.cpu_count)()
    return max(1, int(count or 1))


def add_jobs_argument(parser, what: str = "worker processes") -> None:
    """Add ``-j/--jobs`` (default None: resolved by :func:`resolve_jobs` when the command runs)."""
    parser.add_argument("-j", "--jobs", type=int, default=None,
                        help=f"{what} (default: ${JOBS_ENV} if set, else the machine's cores, "
                             f"{machine_jobs()} here)")


def resolve_jobs(jobs: int | None) -> int:
    """``jobs`` if given, else ``$RUNECAL_JOBS``, else :func:`machine_jobs`.

    Raises
    ------
    ValueError
        If ``jobs`` or ``$RUNECAL_JOBS`` is not a positive integer.
    """
    if jobs is None:
        env = os.environ.get(JOBS_ENV, "").strip()
        if not env:
            return machine_jobs()
        try:
            jobs = int(env)
        except ValueError:
            raise ValueError(f"{JOBS_ENV} must be a positive integer, got {env!r}") from None
        if jobs < 1:
            raise ValueError(f"{JOBS_ENV} must be a positive integer, got {env!r}")
        return jobs
    if int(jobs) < 1:
        raise ValueError(f"-j must be >= 1, got {jobs}")
    return int(jobs)
