"""runecal: camera calibration with RUNE-Tag targets."""

__version__ = "0.1.0"
__all__ = ["__version__"]
