"""Helpers for runecal's tests, benchmarks and experiments: scenes with known truth and references.

Nothing here is used by the calibration itself; everything is deterministic given its seeded
``numpy.random.Generator``. Modules:

- :mod:`.synthetic` -- dot grids, board poses and the observations a conic-fitting detector
  would report (perspective bias included), without images; :class:`SyntheticRelocalizer`,
  the re-localisation loop's hook on that geometry.
- :mod:`.images` -- small exact dot renderers, independent of :mod:`runecal.render`.
- :mod:`.references` -- brute-force references (exact disc areas, blur before integration)
  and the cameras they are computed for (crops, finer pixels).
- :mod:`.rigs` -- true stereo pairs and three-camera rigs and board poses in front of them.
- :mod:`.targets` -- an ArUco marker and a blank occluding card as targets.
- :mod:`.baselines` -- plain OpenCV mono and stereo calibrations on the same inputs.
- :mod:`.metrics` -- estimate vs truth (intrinsics, plane normals, grid orderings).
- :mod:`.experiments` -- seeded view subsets, summaries, a parallel map.

Board poses that look at a point are :func:`runecal.render.look_at_pose`. The real photos and
reference files some tests and experiments read are found by :func:`data_dir`.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["data_dir"]


def data_dir() -> Path:
    """The folder of real data (photos, reference codes, models) outside the repository.

    Returns
    -------
    pathlib.Path
        ``$RUNECAL_DATA`` when that environment variable is set and not empty; otherwise the
        folder ``shared/data`` beside the repository's checkout (``../shared/data`` from its
        root). The folder may be absent: callers test for what they need (tests skip).
    """
    env = os.environ.get("RUNECAL_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "data"
