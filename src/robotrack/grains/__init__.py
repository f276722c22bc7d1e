"""The laser-sheet stage: grains detected in every frame, counted in boxes, phi/phi_o.

:func:`segment_grains` finds the grains of one frame; :func:`find_robot` the robot's dark
silhouette; :class:`Box`, :func:`box_measure` and :class:`PhiMap` measure the medium around
it; :func:`fit_recovery` the burrow's closing. See the modules of this package.
"""

from __future__ import annotations

from ._core import *  # noqa: F403
from ._core import (  # noqa: F401  (used by the tests; to move with the package's split)
    _SEED_OFFSET,
    _SMOOTH_SIGMA_PX,
    _TEXTURE_DEPTH,
    _VALLEY_RADIUS_PX,
    _dilate_at,
    _ellipse,
    _Envelope,
    _fill_texture_holes,
    _merge_pieces,
    _noise_sigma,
    _seed_labels,
    _suppress,
)
from ._core import __all__ as _core_all

__all__ = list(_core_all)
