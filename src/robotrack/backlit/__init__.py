"""The back-lit stage: a recording of the robot in front of a back-light → its centerlines
and the run's kinematics.

:func:`track` (:mod:`robotrack.backlit.stage`) is the stage a notebook, the CLI and the
batch call; it returns a :class:`TrackResult` whose ``save`` writes ``robotrack track``'s
outputs. The modules it is built from:

* :mod:`~robotrack.backlit.background`: the back-light and the darkness of a frame;
* :mod:`~robotrack.backlit.segment`: the robot's silhouette among dark components;
* :mod:`~robotrack.backlit.skeleton`: the sub-pixel centerline of a silhouette;
* :mod:`~robotrack.backlit.tracking`: the per-frame loop over a recording (pixels);
* :mod:`~robotrack.backlit.kinematics`: f, A_r, A_b, v_phi, U_r from the centerlines (mm);
* :mod:`~robotrack.backlit.overlay`: the tracking drawn on the recording (``overlay.mp4``);
* ``_kernels``: the compiled per-pixel kernels.

The names below are imported on first use (``import robotrack.backlit.tracking`` stays as
light as before).
"""

from __future__ import annotations

from typing import Any

__all__ = ["CENTERLINE_COLUMNS", "FRAME_COLUMNS", "SUMMARY_COLUMNS", "TrackResult", "track"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from . import stage

        return getattr(stage, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
