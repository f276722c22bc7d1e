"""robotrack: tracking and force-model pipeline for magnetoelastic robots.

Turns high-speed recordings of a magnet-headed elastic robot swimming in water and
burrowing in water-saturated granular beds into the measurements of Biswas et al.,
"Dynamics of magnetoelastic robots in water-saturated granular beds", and fits that
paper's Lighthill force model.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _pkg_version

from .config import load_config
from .errors import RobotrackError

try:
    __version__ = _pkg_version("robotrack")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"


def open(path, **kwargs):  # the pims-style entry point shadows open() on purpose
    """Open a recording lazily; see :func:`robotrack.readers.open_recording`."""
    from .readers import open_recording

    return open_recording(path, **kwargs)


#: Public names imported on first use (``robotrack.fit`` loads the model, not the trackers).
_LAZY = {
    "fit": ("fitting", "fit"),
    "FitResult": ("fitting", "FitResult"),
    "run_batch": ("batch", "run_batch"),
    "BatchResult": ("batch", "BatchResult"),
}


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        module, attr = _LAZY[name]
        value = getattr(import_module(f"{__name__}.{module}"), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BatchResult",
    "FitResult",
    "RobotrackError",
    "__version__",
    "fit",
    "load_config",
    "open",
    "run_batch",
]
