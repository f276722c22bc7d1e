"""Imported by the fork server of the tracker's worker processes (not a public module).

It imports the tracker and the readers, and looks up the BLAS/LAPACK routines that the
centerline kernels call (which imports ``scipy.linalg``), once, so that every worker forked
from the server starts ready instead of importing them anew.
"""

from __future__ import annotations

from . import readers as _readers  # noqa: F401  (imported for the forked workers)
from .backlit import _kernels
from .backlit import tracking as _tracking  # noqa: F401  (imported for the forked workers)

_kernels._load_linalg()
