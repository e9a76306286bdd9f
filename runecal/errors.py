"""Errors raised by runecal when a pipeline cannot go on.

Misuse (a malformed argument) raises ``ValueError``/``TypeError``; an expected "nothing
found" is a falsy value with a reason; only a pipeline that cannot continue raises one of
these. The CLI turns a :class:`RunecalError` into one line on stderr and a non-zero exit
(2 for bad input or output arguments, 1 for a pipeline that cannot finish).
"""

__all__ = [
    "RunecalError",
    "InputFileError",
    "CameraFileError",
    "TargetFileError",
    "ImageFileError",
    "OutputFileError",
    "DetectionError",
    "CalibrationError",
    "DegenerateSessionError",
    "Terminated",
]


class RunecalError(Exception):
    """Base class of every runecal pipeline error."""


class InputFileError(RunecalError):
    """An input file is missing, unreadable or malformed."""


class CameraFileError(InputFileError):
    """A camera file cannot be read, lacks required fields, or holds impossible values."""


class TargetFileError(InputFileError):
    """A target description cannot be read or is inconsistent."""


class ImageFileError(InputFileError):
    """An image cannot be read: not an image, truncated, or larger than the pixel limit."""


class OutputFileError(InputFileError):
    """An output cannot be written: it is also an input, its folder is a file, a rename failed.

    A subclass of :class:`InputFileError` because it is a bad argument of the same kind
    (exit status 2).
    """


class DetectionError(RunecalError):
    """Detection cannot proceed (e.g. no usable image at all)."""


class CalibrationError(RunecalError):
    """Calibration cannot proceed (too few observations, divergence, ...)."""


class DegenerateSessionError(CalibrationError):
    """The views cannot determine the model (identical views, rank-deficient problem, a rig
    whose two cameras saw the same images); the message gives the reason."""


class Terminated(BaseException):
    """Raised in the main process by the CLI's SIGTERM handler (like ``KeyboardInterrupt`` for
    SIGINT): unwinds the pipeline so that temporaries are removed; the CLI exits 143."""
