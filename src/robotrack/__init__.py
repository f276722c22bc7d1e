"""robotrack: tracking and force-model pipeline for magnetoelastic robots.

Turns high-speed recordings of a magnet-headed elastic robot swimming in water and
burrowing in water-saturated granular beds into the measurements of Biswas et al.,
"Dynamics of magnetoelastic robots in water-saturated granular beds", and fits that
paper's Lighthill force model.

The whole API a notebook needs::

    import robotrack as rt
    rec = rt.open("run.cine")                          # a lazy, pims-like recording
    res = rt.track("run.cine", px_per_mm=8.0)          # back-lit: centerlines, kinematics
    d = rt.locate_grains(frame, px_per_mm=12.0)        # one laser-sheet frame -> grains
    g = rt.measure_grains("laser.avi", px_per_mm=12.0, roi=(30, 15, 70, 35))
    f = rt.fit("summary.csv", mu_k="onset")            # the force model, one phi per bed
    b = rt.run_batch("manifest.csv", "out/")           # a whole campaign

Each result holds its tables as pandas DataFrames and writes them with ``save(folder)``;
the command line (``robotrack track|grains|fit|batch``) calls exactly these functions.
Names are imported on first use, so ``import robotrack`` stays fast.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _pkg_version
from typing import TYPE_CHECKING, Any

from .config import load_config
from .errors import RobotrackError

try:
    __version__ = _pkg_version("robotrack")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

#: public name -> module that defines it (imported on first use)
_LAZY = {
    "track": "robotrack.backlit.stage",
    "TrackResult": "robotrack.backlit.stage",
    "locate_grains": "robotrack.grains.stage",
    "measure_grains": "robotrack.grains.stage",
    "GrainsResult": "robotrack.grains.stage",
    "fit": "robotrack.fitting",
    "FitResult": "robotrack.fitting",
    "run_batch": "robotrack.batch",
    "BatchResult": "robotrack.batch",
}

__all__ = [
    "BatchResult",
    "FitResult",
    "GrainsResult",
    "RobotrackError",
    "TrackResult",
    "__version__",
    "fit",
    "load_config",
    "locate_grains",
    "measure_grains",
    "open",
    "run_batch",
    "track",
]

if TYPE_CHECKING:  # for type checkers and editors: the same names, eagerly
    from .backlit.stage import TrackResult, track
    from .batch import BatchResult, run_batch
    from .fitting import FitResult, fit
    from .grains.stage import GrainsResult, locate_grains, measure_grains


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'robotrack' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def open(path, **kwargs):  # the pims-style entry point shadows open() on purpose
    """Open a recording lazily; see :func:`robotrack.readers.open_recording`."""
    from .readers import open_recording

    return open_recording(path, **kwargs)
