"""Input files of the workflows: the one place where folders are expanded into image files."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from ..errors import InputFileError

__all__ = ["IMAGE_EXTENSIONS", "list_images"]

#: File extensions taken from a folder (case-insensitive).
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".pnm", ".webp")


def list_images(paths: Sequence[str | os.PathLike]) -> list[str]:
    """Expand files and folders (non-recursive, sorted, by :data:`IMAGE_EXTENSIONS`).

    Raises
    ------
    InputFileError
        If a path does not exist.
    """
    out: list[str] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out.extend(str(q) for q in sorted(p.iterdir())
                       if q.is_file() and q.suffix.lower() in IMAGE_EXTENSIONS)
        elif p.exists():
            out.append(str(p))
        else:
            raise InputFileError(f"no such image file or folder: {p}")
    return out
