"""Imported by the fork server of the tracker's worker processes (not a public module).

It imports the tracker and the readers and loads the tracker's compiled kernels (numba's
on-disk cache) once, so that every worker forked from the server starts ready instead of
importing and loading them anew.
"""

from __future__ import annotations

import numpy as np

from . import readers as _readers  # noqa: F401  (imported for the forked workers)
from . import skeleton as _skeleton
from . import tracking as _tracking  # noqa: F401  (imported for the forked workers)

_mask = np.zeros((9, 31), bool)
_mask[3:6, 2:29] = True
_skeleton.extract_centerline(_mask, _mask.astype(np.float32), offset=(0, 0), n_points=12)
