"""The laser-sheet stage: grains detected in every frame, counted in boxes, phi/phi_o.

:func:`locate_grains` finds the grains of one frame (a table in mm) and
:func:`measure_grains` runs the whole stage over a recording (:class:`GrainsResult`, whose
``save`` writes what ``robotrack grains`` writes). The parts: :func:`segment_grains` (the
detection, :mod:`~robotrack.grains.segmentation` and its steps), :func:`find_robot` (the
robot's dark silhouette, :mod:`~robotrack.grains.robot`), :class:`Box` and
:func:`box_measure` (:mod:`~robotrack.grains.boxes`), :class:`PhiMap`
(:mod:`~robotrack.grains.maps`), :func:`fit_recovery` (the burrow's closing,
:mod:`~robotrack.grains.recovery`), the tables' columns (:mod:`~robotrack.grains.tables`).
"""

from __future__ import annotations

from .boxes import Box, box_measure, follow_box, reference_density
from .maps import PhiMap
from .recovery import fit_recovery
from .robot import Robot, find_robot, robot_from_track
from .segmentation import (
    MIN_RESOLVED_RADIUS_PX,
    Segmentation,
    default_radii_mm,
    polarity_score,
    reduction_factor,
    segment_grains,
)
from .stage import LOCATE_COLUMNS, GrainsResult, locate_grains, measure_grains
from .tables import DETECTION_COLUMNS, GRAINS_COLUMNS, MAP_COLUMNS, SUMMARY_COLUMNS, summarize

__all__ = [
    "DETECTION_COLUMNS",
    "GRAINS_COLUMNS",
    "LOCATE_COLUMNS",
    "MAP_COLUMNS",
    "MIN_RESOLVED_RADIUS_PX",
    "SUMMARY_COLUMNS",
    "Box",
    "GrainsResult",
    "PhiMap",
    "Robot",
    "Segmentation",
    "box_measure",
    "default_radii_mm",
    "find_robot",
    "fit_recovery",
    "follow_box",
    "locate_grains",
    "measure_grains",
    "polarity_score",
    "reduction_factor",
    "reference_density",
    "robot_from_track",
    "segment_grains",
    "summarize",
]
