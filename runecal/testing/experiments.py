"""Bookkeeping shared by the experiments: seeded view subsets, summaries, a parallel map.

Also :func:`observations_from_lists`, the adapter from per-view index and pixel lists to the
:class:`~runecal.observations.Observations` the calibration takes.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable, Sequence

import numpy as np

__all__ = ["subset_draws", "mean_std", "robust_summary", "observations_from_lists", "run_tasks"]


def subset_draws(n_pool: int, n: int, repeats: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Random subsets of ``n`` distinct views out of ``n_pool``.

    Parameters
    ----------
    n_pool : int
    n : int
        Views per subset (>= 1).
    repeats : int
        Number of subsets.
    rng : numpy.random.Generator

    Returns
    -------
    list of ``repeats`` (n,) int
        Each sorted; an empty list when ``n > n_pool``.
    """
    if n < 1 or repeats < 0 or n_pool < 0:
        raise ValueError(f"need n >= 1, repeats >= 0, n_pool >= 0, got {n}, {repeats}, {n_pool}")
    if n > n_pool:
        return []
    return [np.sort(rng.choice(n_pool, size=n, replace=False)) for _ in range(repeats)]


def mean_std(x: Iterable[float]) -> tuple[float, float, int]:
    """Mean, sample standard deviation and count of the finite values.

    Parameters
    ----------
    x : iterable of float (None allowed)

    Returns
    -------
    mean, std : float
        ``std`` with ``ddof = 1`` (NaN for fewer than 2 values; both NaN for none).
    n : int
    """
    a = np.asarray([v for v in x if v is not None and np.isfinite(v)], float)
    if not len(a):
        return float("nan"), float("nan"), 0
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else float("nan"), int(len(a))


def robust_summary(x: Iterable[float]) -> dict[str, float]:
    """Median, 25th / 75th percentiles and count of the finite values.

    Parameters
    ----------
    x : iterable of float (None allowed)

    Returns
    -------
    dict with ``median``, ``p25``, ``p75`` (NaN when there is no value) and ``n``.
    """
    a = np.asarray([v for v in x if v is not None and np.isfinite(v)], float)
    if not len(a):
        return {"median": float("nan"), "p25": float("nan"), "p75": float("nan"), "n": 0}
    p25, med, p75 = np.percentile(a, [25, 50, 75])
    return {"median": float(med), "p25": float(p25), "p75": float(p75), "n": int(len(a))}


def observations_from_lists(point_index: Sequence[np.ndarray], q: Sequence[np.ndarray], size: tuple[int, int],
                            names: Sequence[str] | None = None):
    """Calibration observations from per-view index and pixel lists.

    Parameters
    ----------
    point_index : V (N_i,) int
        Indices into the target's points.
    q : V (N_i, 2) float, pixels
    size : (width, height), pixels
    names : V str, optional

    Returns
    -------
    runecal.observations.Observations
    """
    from ..observations import Observations

    return Observations(point_index=tuple(np.asarray(a, int) for a in point_index),
                        q=tuple(np.asarray(a, float).reshape(-1, 2) for a in q), image_size=tuple(size),
                        names=tuple(names) if names is not None else ())


def run_tasks(fn: Callable, tasks: Sequence, jobs: int = 1, progress: str = "") -> list:
    """``[fn(t) for t in tasks]``, in ``jobs`` forked processes when ``jobs > 1`` (order kept).

    Parameters
    ----------
    fn : callable
        Must be picklable by reference when ``jobs > 1`` (a module-level function).
    tasks : sequence
    jobs : int
    progress : str
        When not empty, a line ``<progress>: i/n (s)`` is printed every tenth of the tasks.

    Returns
    -------
    list
        The results, in the order of ``tasks``.
    """
    tasks = list(tasks)
    t0 = time.perf_counter()
    if jobs <= 1 or len(tasks) <= 1:
        out = []
        for i, t in enumerate(tasks):
            out.append(fn(t))
            if progress and (i + 1) % max(1, len(tasks) // 10) == 0:
                print(f"  {progress}: {i + 1}/{len(tasks)} ({time.perf_counter() - t0:.0f} s)", flush=True)
        return out
    import multiprocessing as mp

    with mp.get_context("fork").Pool(int(jobs)) as pool:
        out = []
        for i, r in enumerate(pool.imap(fn, tasks, chunksize=1)):
            out.append(r)
            if progress and (i + 1) % max(1, len(tasks) // 10) == 0:
                print(f"  {progress}: {i + 1}/{len(tasks)} ({time.perf_counter() - t0:.0f} s)", flush=True)
        return out
