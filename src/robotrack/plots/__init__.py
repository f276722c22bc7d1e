"""Figures. Every function takes ``ax=None`` (a new figure when omitted) and returns the Axes.

Submodules: :mod:`.track` (shapes, curtain plot, tail displacement), :mod:`.grains`
(detections, time-averaged image, phi/phi_o series and map), :mod:`.model` (Re, forces,
measured vs model speeds) and :mod:`.campaign` (the paper's Fig. 3 over a campaign).
"""

from __future__ import annotations

__all__: list[str] = []
