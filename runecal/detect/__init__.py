"""RUNE-Tag detection (Bergamasco et al., PAMI 2016, sections 2.1-2.3).

Stages (each its own module, each timed by name in :class:`ImageDetections.timings_ms`):

1. ``ellipses``  dot candidates (thresholding, contours, ellipse fit, filters).
2. ``ellipses``/``conics``  sub-pixel dual-conic refinement (Ouellet & Hebert).
3. ``rings``  ring search with a known camera (section 2.1, eqs. (1)-(2)).
4. ``focal``  focal-length estimation without a camera (section 2.2).
5. ``tags``  decoding, alignment, verification (section 2.3).
6. ``centers``  bias-corrected projected dot centres.

``pipeline`` chains them (``detect_image``, ``detect_paths``); ``io`` reads and writes
``detections.json``.
"""

from .focal import FocalEstimate, FocalParams, estimate_focal, focal_from_homographies
from .io import read_detections, write_detections
from .pipeline import BoardObservation, DetectParams, ImageDetections, detect_image, detect_paths
from .rings import RingParams, dot_planes, find_rings
from .tags import TagDetection, TagParams

__all__ = [
    "BoardObservation", "DetectParams", "FocalEstimate", "FocalParams", "ImageDetections",
    "RingParams", "TagDetection", "TagParams", "detect_image", "detect_paths", "dot_planes",
    "estimate_focal", "find_rings", "focal_from_homographies", "read_detections",
    "write_detections",
]
