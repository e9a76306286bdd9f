"""Errors raised by runecal when a pipeline cannot go on.

Misuse (a malformed argument) raises ``ValueError``/``TypeError``; an expected "nothing
found" is a falsy value with a reason; only a pipeline that cannot continue raises one of
these. The CLI turns a :class:`RunecalError` into one line on stderr and a non-zero exit.
"""

__all__ = [
    "RunecalError",
    "InputFileError",
    "CameraFileError",
    "TargetFileError",
    "DetectionError",
    "CalibrationError",
]


class RunecalError(Exception):
    """Base class of every runecal pipeline error."""


class InputFileError(RunecalError):
    """An input file is missing, unreadable or malformed."""


class CameraFileError(InputFileError):
    """A camera file cannot be read or lacks required fields."""


class TargetFileError(InputFileError):
    """A target description cannot be read or is inconsistent."""


class DetectionError(RunecalError):
    """Detection cannot proceed (e.g. no usable image at all)."""


class CalibrationError(RunecalError):
    """Calibration cannot proceed (too few observations, divergence, ...)."""
