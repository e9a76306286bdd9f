"""Ground-truth renderer: area-sampled images of runecal targets through a distorted camera.

Public API (see docs/render.md):

- :class:`Look` -- how an image looks (blur, noise, light, background, occluders, output type).
- :class:`Print` -- how the sheet was printed and mounted (print scale, height field, dot gain).
- :class:`ViewTruth` -- exact pose, projected dot centres / corners and visibility per image.
- :func:`render_view`, :func:`render_scene` -- one or several targets in one image.
- :func:`sample_poses`, :func:`sample_stereo_rig`, :func:`sample_stereo_poses` -- sessions.
- :func:`look_at_pose`, :func:`tilt_rotation` -- one board pose from a point to look at and tilt angles.
- :func:`write_session`, :func:`read_truth` -- images + camera(s) + target + truth.json.
"""

from .look import PRINTS, Look, Print
from .poses import compose_rt, look_at_pose, sample_poses, sample_stereo_poses, sample_stereo_rig, tilt_rotation
from .scene import ViewTruth, compute_truth, render_scene, render_view
from .session import read_print, read_truth, write_session

__all__ = ["Look", "Print", "PRINTS", "ViewTruth", "render_view", "render_scene", "compute_truth", "sample_poses",
           "sample_stereo_rig", "sample_stereo_poses", "look_at_pose", "tilt_rotation", "compose_rt", "write_session",
           "read_truth", "read_print"]
