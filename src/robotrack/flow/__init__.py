"""Medium flow: the grains of laser-sheet frames linked into tracks, the flow map around the
robot and its granular temperature (issue 17, ``robotrack flow``).

:func:`link_grains` links a table of per-frame detections; :func:`measure_flow` streams a
recording through detection, linking and the flow map and returns a :class:`FlowResult`
(``tracks``, ``velocities``, ``flow_map``, ``summary``, ``save``). See
:mod:`robotrack.flow.linking` (the linker), :mod:`robotrack.flow.maps` (the map and the
noise-corrected temperature) and :mod:`robotrack.flow.stage`.
"""

from __future__ import annotations

from .linking import LINK_METHODS, TRACK_COLUMNS, GrainLinker, link_grains
from .maps import MAP_COLUMNS
from .result import (
    FIGURES,
    PLANE_COLUMNS,
    SUMMARY_COLUMNS,
    VELOCITY_COLUMNS,
    FlowResult,
    flow_summary_columns,
)
from .stage import FLUIDISED_MM_S, MIN_SAMPLES, measure_flow

__all__ = [
    "FIGURES",
    "FLUIDISED_MM_S",
    "LINK_METHODS",
    "MAP_COLUMNS",
    "MIN_SAMPLES",
    "PLANE_COLUMNS",
    "SUMMARY_COLUMNS",
    "TRACK_COLUMNS",
    "VELOCITY_COLUMNS",
    "FlowResult",
    "GrainLinker",
    "flow_summary_columns",
    "link_grains",
    "measure_flow",
]
