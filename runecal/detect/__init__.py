"""RUNE-Tag detection (Bergamasco et al., PAMI 2016, sections 2.1-2.3).

The stages, in the order :func:`~runecal.detect.pipeline.detect_image` runs them (one module
each; what each passes to the next):

=====  ==================  ===========================  ==========================================
 no.   stage               module                       gives
=====  ==================  ===========================  ==========================================
 1     ``image``           ``s01_image``                grey image (channel, denoised)
 2     ``candidates``      ``s02_candidates``           :class:`~.dots.Ellipses` (moment ellipses)
 3     ``dualconic``       ``s03_dualconic``            sub-pixel conics (dual-conic fit)
 4     ``edgemodel``       ``s04_edgemodel``            accurate conics (blurred-edge model)
 5     ``focal``           ``s05_focal``                :class:`FocalEstimate` (no camera only)
 6     ``planes``          ``s06_planes``               :class:`~.s06_planes.DotPlanes`
 7     ``rings``           ``s07_rings``                :class:`~.s07_rings.RingCandidate` readings
 8     ``decode_verify``   ``s08_decode_verify``        :class:`TagDetection` (decoded, verified)
 9     ``board``           ``s09_board``                more :class:`TagDetection` (board-guided)
 10    ``pose``            ``s10_pose``                 ``rt_cam_board``, ``rt_cam_tag``
 11    ``centers``         ``s11_centers``              bias-corrected ``xy``, refitted pose
=====  ==================  ===========================  ==========================================

Stages 2-4 are chained by :func:`~runecal.detect.ellipses.find_ellipses` (run twice when the
tone response is estimated, :mod:`~runecal.detect.response`); stages 8 and 9 are callbacks of
stage 7 (every new reading is verified, every accepted tag is followed by the board-guided
search). The per-image times (``ImageDetections.timings_ms``, detections.json's
``timings_ms``) keep the keys of the file format: ``ellipses`` (stages 1-4), ``focal``,
``planes``, ``rings``, ``tags`` (stages 8-9), ``pose``, ``centers``, ``total``.

Shared modules: ``dots`` (:class:`~.dots.Ellipses`, :class:`~.dots.EllipseParams`), ``conics``
(conic and plane geometry), ``layout`` (slot positions of a tag), ``response`` (tone response
and colour channel); ``pipeline`` chains the stages (``detect_image``, ``detect_paths``) and
``io`` reads and writes ``detections.json``. The calibration loop's image step, which reuses
these pieces after detection, is :mod:`runecal.loop`.
"""

from .io import read_detections, write_detections
from .pipeline import BoardObservation, DetectParams, ImageDetections, detect_image, detect_paths, redetect_paths
from .s05_focal import FocalEstimate, FocalParams, estimate_focal, focal_from_homographies, pinhole_camera
from .s06_planes import dot_planes
from .s07_rings import RingParams, find_rings
from .s08_decode_verify import TagDetection, TagParams

__all__ = [
    "BoardObservation", "DetectParams", "FocalEstimate", "FocalParams", "ImageDetections",
    "RingParams", "TagDetection", "TagParams", "detect_image", "detect_paths", "dot_planes",
    "estimate_focal", "find_rings", "focal_from_homographies", "pinhole_camera", "read_detections",
    "redetect_paths", "write_detections",
]
