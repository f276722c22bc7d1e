"""Medium flow: grains linked between laser-sheet frames, the flow map and its temperature."""

from .linking import LINK_METHODS, TRACK_COLUMNS, GrainLinker, link_grains

__all__ = ["LINK_METHODS", "TRACK_COLUMNS", "GrainLinker", "link_grains"]
