"""Imported by the fork server of the tracker's worker processes (not a public module).

It imports the tracker and the readers and loads the tracker's compiled kernels (numba's
on-disk cache) once, so that every worker forked from the server starts ready instead of
importing and loading them anew.
"""

from __future__ import annotations

from . import readers as _readers  # noqa: F401  (imported for the forked workers)
from .backlit import tracking as _tracking

_tracking._load_kernels()
