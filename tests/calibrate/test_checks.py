"""Checks of a session before and after the solve (runecal.calibrate.checks)."""

import numpy as np

from runecal.calibrate.checks import SAME_VIEW_PX, _common_rms, distinct_views


def _pairwise_distinct(point_index, q, tol_px=SAME_VIEW_PX):
    """The definition: a view is new unless its common-point RMS to a representative is < tol."""
    reps = []
    for v in range(len(q)):
        if len(q[v]) and not any(_common_rms(point_index[v], q[v], point_index[r], q[r]) < tol_px for r in reps):
            reps.append(v)
    return reps


def test_distinct_views_groups_repeated_views():
    rng = np.random.default_rng(0)
    P = 200
    base = [rng.uniform(0, 1000, (P, 2)) for _ in range(6)]
    pis, qs = [], []
    for k in range(40):
        g = int(rng.integers(6))
        pi = np.sort(rng.choice(P, int(rng.integers(3, 150)), replace=False))
        # the same view seen again: noise well under SAME_VIEW_PX, or moved by 2 px
        shift = 0.0 if rng.random() < 0.6 else 2.0
        q = base[g][pi] + rng.normal(0, 0.05, (len(pi), 2)) + shift
        if rng.random() < 0.1:
            q[0] = np.nan
        pis.append(pi), qs.append(q)
    pis.append(np.zeros(0, int)), qs.append(np.zeros((0, 2)))  # an empty view is no view
    reps = distinct_views(pis, qs)
    assert reps == _pairwise_distinct(pis, qs)
    assert 6 <= len(reps) < 40  # repeats grouped; views sharing < 4 points stay apart
