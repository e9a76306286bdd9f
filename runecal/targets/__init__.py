"""Targets: RUNE tags, multi-tag boards and chessboards; their JSON/SVG/PDF and RUNE_direct forms.

``model`` holds the description every command reads (:class:`Target`); ``layout`` makes targets
(``rune_tag``, ``rune_board``, ``chessboard``); ``svg``/``pdf`` print them at exact scale;
``rune_direct`` reads and writes the original implementation's descriptor; ``check`` verifies
that a target's files agree with its geometry and codes. See docs/targets.md.
"""

from .check import check_target
from .layout import SHEETS, chessboard, rune_board, rune_tag, tag_dots
from .model import FAMILIES, RING_TO_DOT, TagPlacement, Target, read_target, target_from_dict, write_target
from .rune_direct import read_direct, write_direct

__all__ = ["FAMILIES", "RING_TO_DOT", "SHEETS", "TagPlacement", "Target", "check_target", "chessboard",
           "read_direct", "read_target", "rune_board", "rune_tag", "tag_dots", "target_from_dict",
           "write_direct", "write_target"]
