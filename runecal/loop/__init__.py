"""The calibration loop's image step: dots re-localised with the current camera and pose.

:func:`runecal.calibrate.calibrate` alternates a bundle adjustment with a ``relocalize(camera,
rt_cam_board) -> Observations`` hook. This package holds that hook for real images,
:func:`~runecal.loop.relocalize.image_relocalizer`, and its two image steps:

* :mod:`runecal.loop.refine` (``method='model'``, default): :func:`~runecal.loop.refine.refine_dots`,
  a blurred-disc model fitted in the distorted image with every pixel mapped to the board plane;
* :mod:`runecal.loop.conic` (``method='conic'``): :func:`~runecal.loop.conic.relocalize`,
  re-detection and a conic re-fit in undistorted pixels.

Both reuse the detector's pieces (:mod:`runecal.detect`: grey conversion, tone response, band
sampling, the edge model, the perspective-bias correction) but run after it, inside the loop.
"""

from .refine import RefinedDots, RefineParams, board_plane_map, refine_dots
from .relocalize import image_relocalizer

__all__ = ["RefineParams", "RefinedDots", "board_plane_map", "image_relocalizer", "refine_dots"]
