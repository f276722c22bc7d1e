# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Compiled per-frame kernels of the back-lit stage (Cython, GIL released).

The darkness and flicker gain of a frame (:mod:`robotrack.backlit.background`) and the
head/tail match between frames (:mod:`robotrack.backlit.tracking`) are here; the
centerline's kernels (:mod:`robotrack.backlit.skeleton`) are in ``_kernels_skeleton``
(thinning, longest path) and ``_kernels_centerline`` (ends, sub-pixel ridge, scores) and
re-exported from this module. All are compiled ahead of time when the package is installed
(``setup.py``), so nothing is compiled at run time; every per-frame loop runs without the
GIL, so the tracker's threads run them in parallel. Not a public module.
"""

import numpy as np

from libc.math cimport hypot
from libc.stdint cimport int16_t, uint8_t, uint16_t
from libc.stdlib cimport free, malloc

from ._kcommon cimport _select

from ._kernels_centerline import (  # noqa: F401  (re-exported)
    _arc_nb, _bil_points, _centerline_nb, _chord_shift, _end_tangent_nb, _extend_end_nb,
    _load_linalg, _march_nb, _refine_ends_nb, _refine_nb, _resample_nb, _savgol_hat,
    _smooth_nb,
)
from ._kernels_skeleton import (  # noqa: F401  (re-exported)
    _CORNER_LUT, _ZS_LUT, _dijkstra_nb, _longest_path_nb, _mask_path_nb, _runs8,
    _skeletonize_nb, _thin_corners_nb, _zs_removable,
)

# --------------------------------------------------------------------------------------
# background: darkness and flicker gain of a frame. The frame dtypes compiled here are
# those of the readers; another dtype is converted to float32 first, as ``np.float32``
# converts each value in the expressions below. The background is float32 (float64 also
# compiled; another dtype converted to the type numba gave ``float32 op background``).

ctypedef fused frame_t:
    uint8_t
    uint16_t
    int16_t
    float
    double

ctypedef fused bg_t:
    float
    double


cdef void _darkness_c(const frame_t[:, :] frame, const bg_t[:, :] inv, float scale,
                      float[:, ::1] out) noexcept nogil:
    """``1 - float32(frame) * inv * scale``: float32 arithmetic when ``inv`` is float32,
    else float64 rounded to float32 (as numba typed it)."""
    cdef Py_ssize_t r, c
    for r in range(frame.shape[0]):
        for c in range(frame.shape[1]):
            out[r, c] = <float>1.0 - <float>frame[r, c] * inv[r, c] * scale


cdef int _gain_c(const frame_t[:, :] frame, const bg_t[:, :] bg, Py_ssize_t step,
                 float* r) except -1 nogil:
    """``float32(frame) / bg`` (rounded to float32) on a grid of every ``step``-th row and
    column into ``r``; the count."""
    cdef Py_ssize_t h = frame.shape[0], w = frame.shape[1], i = 0, j, k = 0
    while i < h:
        j = 0
        while j < w:
            if bg[i, j] == 0:
                with gil:
                    raise ZeroDivisionError("division by zero")
            r[k] = <float>frame[i, j] / bg[i, j]
            k += 1
            j += step
        i += step
    return k


cdef object _run(const frame_t[:, :] f, bg, float scale, float[:, ::1] out, Py_ssize_t step,
                 float* r):
    """Darkness into ``out`` (``r`` NULL), or the gain grid into ``r``; the grid's count."""
    cdef const float[:, :] b32
    cdef const double[:, :] b64
    cdef int k = 0
    if bg.dtype == np.float32:
        b32 = bg
        with nogil:
            if r == NULL:
                _darkness_c(f, b32, scale, out)
            else:
                k = _gain_c(f, b32, step, r)
    else:
        b64 = bg
        with nogil:
            if r == NULL:
                _darkness_c(f, b64, scale, out)
            else:
                k = _gain_c(f, b64, step, r)
    return k


cdef object _dispatch(frame, bg, float scale, float[:, ::1] out, Py_ssize_t step, float* r):
    """:func:`_run` for the frame's dtype."""
    dt = frame.dtype
    if dt == np.uint8:
        return _run[uint8_t](frame, bg, scale, out, step, r)
    if dt == np.uint16:
        return _run[uint16_t](frame, bg, scale, out, step, r)
    if dt == np.int16:
        return _run[int16_t](frame, bg, scale, out, step, r)
    if dt == np.float32:
        return _run[float](frame, bg, scale, out, step, r)
    return _run[double](frame, bg, scale, out, step, r)


cdef tuple _typed(frame, bg, str what):
    frame = np.asarray(frame)
    bg = np.asarray(bg)
    if frame.ndim != 2 or bg.ndim != 2:
        raise ValueError(f"{what}: 2-D frame and background expected")
    if bg.shape[0] < frame.shape[0] or bg.shape[1] < frame.shape[1]:
        raise ValueError(f"{what}: the background is smaller than the frame")
    if frame.dtype not in (np.uint8, np.uint16, np.int16, np.float32, np.float64):
        frame = frame.astype(np.float32)
    if bg.dtype not in (np.float32, np.float64):
        bg = bg.astype(np.promote_types(np.float32, bg.dtype))
    return frame, bg


def _darkness_nb(frame, inv_background, scale):
    """``1 - frame * inv_background * scale`` as float32 (h, w), in one pass; ``scale``
    float32, ``inv_background`` float32 (h, w) (or float64), ``frame`` (h, w) any numeric
    dtype (may be a strided crop)."""
    frame, inv_background = _typed(frame, inv_background, "darkness")
    out = np.empty(frame.shape, np.float32)
    _dispatch(frame, inv_background, scale, out, 1, NULL)
    return out


def _gain_nb(frame, background, step):
    """Median (the upper one for an even count) of ``frame / background`` (each quotient
    rounded to float32; NaN sorts last) on a grid of every ``step``-th row and column; a
    float."""
    cdef Py_ssize_t st = step, k, i
    cdef float[::1] r
    cdef double* a
    cdef float g
    if st <= 0:
        raise ValueError("step must be positive")
    frame, background = _typed(frame, background, "gain")
    h, w = frame.shape
    grid = np.empty(((h + st - 1) // st) * ((w + st - 1) // st) + 1, np.float32)
    r = grid
    empty = np.empty((1, 1), np.float32)
    k = _dispatch(frame, background, 1.0, empty, st, &r[0])
    if k <= 0:
        raise IndexError("gain of an empty frame")
    a = <double*>malloc(<size_t>k * sizeof(double))  # the float32 values, exactly
    if a == NULL:
        raise MemoryError()
    with nogil:
        for i in range(k):
            a[i] = r[i]
        g = <float>_select(a, k // 2, 0, k - 1, 1)  # np.partition(r, k // 2)[k // 2]
        free(a)
    return g


# --------------------------------------------------------------------------------------
# tracking


def _mean_distances(a, b):
    """Mean distance of the points of ``a`` to those of ``b`` (both (n, 2) float64), in
    order and with ``a`` reversed."""
    cdef const double[:, :] av = a
    cdef const double[:, :] bv = b
    cdef Py_ssize_t n = av.shape[0], i
    cdef double direct = 0.0, rev = 0.0
    if bv.shape[0] < n:
        raise ValueError("b has fewer points than a")
    if n == 0:
        raise ZeroDivisionError("division by zero")
    with nogil:
        for i in range(n):
            direct += hypot(av[i, 0] - bv[i, 0], av[i, 1] - bv[i, 1])
            rev += hypot(av[n - 1 - i, 0] - bv[i, 0], av[n - 1 - i, 1] - bv[i, 1])
    return direct / n, rev / n
