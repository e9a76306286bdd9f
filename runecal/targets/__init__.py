"""Targets: RUNE tags, multi-tag boards and chessboards; their JSON/SVG/PDF and RUNE_direct forms."""

from .model import FAMILIES, RING_TO_DOT, TagPlacement, Target, read_target, target_from_dict, write_target

__all__ = ["FAMILIES", "RING_TO_DOT", "TagPlacement", "Target", "read_target", "target_from_dict", "write_target"]
