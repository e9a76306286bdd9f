"""One task per image in forked worker processes, results in the order of the tasks.

Used by the detector (:func:`runecal.detect.detect_paths`) and the renderer
(:func:`runecal.render.write_session`): each yields its results as they come, for a progress
bar, while at most two tasks per worker are in flight, so the memory held by finished results
waiting for their turn does not grow with the number of images.
"""

from __future__ import annotations

from typing import Any, Callable, Iterator, Sequence

__all__ = ["ordered_map", "cpu_seconds"]


def cpu_seconds() -> float:
    """CPU time (user + system, seconds) of this process and of its finished worker processes
    (a worker's time counts once its pool has shut down and reaped it)."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def ordered_map(fn: Callable[[Any], Any], tasks: Sequence, jobs: int) -> Iterator:
    """``fn(task)`` for each task, yielded in the order of ``tasks``.

    Parameters
    ----------
    fn : callable
        A module-level function of one task (it is sent to the workers by name).
    tasks : sequence
        The tasks; each is sent to a worker (with the ``fork`` start method where the platform
        has it, so large read-only arguments are not copied).
    jobs : int
        Worker processes. With ``jobs <= 1`` or fewer than two tasks, ``fn`` runs in this
        process.

    Yields
    ------
    object
        ``fn(task)``, in order; an exception in a worker is raised here, at its task.
    """
    if int(jobs) <= 1 or len(tasks) < 2:
        yield from (fn(t) for t in tasks)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    with ProcessPoolExecutor(max_workers=int(jobs), mp_context=ctx) as ex:
        ahead = 2 * int(jobs)
        pending = [ex.submit(fn, t) for t in tasks[:ahead]]
        for k in range(len(tasks)):
            r = pending.pop(0).result()
            if k + ahead < len(tasks):
                pending.append(ex.submit(fn, tasks[k + ahead]))
            yield r
