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

cimport numpy as cnp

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

cnp.import_array()

# --------------------------------------------------------------------------------------
# background: darkness and flicker gain of a frame. The frame dtypes compiled here are
# those of the readers; another dtype is converted to float32 first, as ``np.float32``
# converts each value in the expressions below. The background is float32 (float64 also
# compiled; another dtype converted to the type numba gave ``float32 op background``).
# Arrays are read through their data pointers and strides (crops are strided).

ctypedef fused frame_t:
    uint8_t
    uint16_t
    int16_t
    float
    double

ctypedef fused bg_t:
    float
    double


cdef void _darkness_c(const frame_t* f, Py_ssize_t fs0, Py_ssize_t fs1, const bg_t* b,
                      Py_ssize_t bs0, Py_ssize_t bs1, Py_ssize_t h, Py_ssize_t w,
                      float scale, float* out) noexcept nogil:
    """``1 - float32(frame) * inv * scale`` into ``out`` (h, w): float32 arithmetic when
    ``inv`` is float32, else float64 rounded to float32 (as numba typed it)."""
    cdef Py_ssize_t r, c
    cdef const frame_t* fr
    cdef const bg_t* br
    cdef float* orow
    for r in range(h):
        fr = <const frame_t*>(<const char*>f + r * fs0)
        br = <const bg_t*>(<const char*>b + r * bs0)
        orow = out + r * w
        if fs1 == sizeof(frame_t) and bs1 == sizeof(bg_t):  # rows contiguous: vectorised
            for c in range(w):
                orow[c] = <float>1.0 - <float>fr[c] * br[c] * scale
        else:
            for c in range(w):
                orow[c] = <float>1.0 - (<float>(<const frame_t*>(<const char*>fr + c * fs1))[0]
                                        * (<const bg_t*>(<const char*>br + c * bs1))[0] * scale)


cdef Py_ssize_t _gain_c(const frame_t* f, Py_ssize_t fs0, Py_ssize_t fs1, const bg_t* b,
                        Py_ssize_t bs0, Py_ssize_t bs1, Py_ssize_t h, Py_ssize_t w,
                        Py_ssize_t step, float* r) noexcept nogil:
    """``float32(frame) / bg`` (rounded to float32) on a grid of every ``step``-th row and
    column into ``r``; the count, or -1 at a zero of ``bg`` (numba raised
    ZeroDivisionError)."""
    cdef Py_ssize_t i = 0, j, k = 0
    cdef bg_t d
    while i < h:
        j = 0
        while j < w:
            d = (<const bg_t*>(<const char*>b + i * bs0 + j * bs1))[0]
            if d == 0:
                return -1
            r[k] = <float>(<const frame_t*>(<const char*>f + i * fs0 + j * fs1))[0] / d
            k += 1
            j += step
        i += step
    return k


cdef Py_ssize_t _run(const frame_t* f, cnp.ndarray frame, cnp.ndarray bg, float scale,
                     float* out, Py_ssize_t step, float* r) noexcept:
    """Darkness into ``out`` (``r`` NULL), or the gain grid into ``r`` (its count)."""
    cdef Py_ssize_t fs0 = frame.strides[0], fs1 = frame.strides[1], k = 0
    cdef Py_ssize_t bs0 = bg.strides[0], bs1 = bg.strides[1]
    cdef Py_ssize_t h = frame.shape[0], w = frame.shape[1]
    cdef const float* b32 = <const float*>cnp.PyArray_DATA(bg)
    cdef const double* b64 = <const double*>cnp.PyArray_DATA(bg)
    cdef bint single = cnp.PyArray_TYPE(bg) == cnp.NPY_FLOAT32
    with nogil:
        if r == NULL:
            if single:
                _darkness_c(f, fs0, fs1, b32, bs0, bs1, h, w, scale, out)
            else:
                _darkness_c(f, fs0, fs1, b64, bs0, bs1, h, w, scale, out)
        elif single:
            k = _gain_c(f, fs0, fs1, b32, bs0, bs1, h, w, step, r)
        else:
            k = _gain_c(f, fs0, fs1, b64, bs0, bs1, h, w, step, r)
    return k


cdef Py_ssize_t _dispatch(cnp.ndarray frame, cnp.ndarray bg, float scale, float* out,
                          Py_ssize_t step, float* r) noexcept:
    """:func:`_run` for the frame's dtype (one of those :func:`_typed` leaves)."""
    cdef int t = cnp.PyArray_TYPE(frame)
    cdef void* d = cnp.PyArray_DATA(frame)
    if t == cnp.NPY_UINT8:
        return _run(<const uint8_t*>d, frame, bg, scale, out, step, r)
    if t == cnp.NPY_UINT16:
        return _run(<const uint16_t*>d, frame, bg, scale, out, step, r)
    if t == cnp.NPY_INT16:
        return _run(<const int16_t*>d, frame, bg, scale, out, step, r)
    if t == cnp.NPY_FLOAT32:
        return _run(<const float*>d, frame, bg, scale, out, step, r)
    return _run(<const double*>d, frame, bg, scale, out, step, r)


cdef inline bint _native(cnp.ndarray a, int t) noexcept:
    return cnp.PyArray_TYPE(a) == t and cnp.PyArray_ISNOTSWAPPED(a)


cdef tuple _typed(frame, bg, str what):
    """``frame`` and ``bg`` as 2-D arrays of the compiled types (converted otherwise)."""
    cdef cnp.ndarray f = frame if cnp.PyArray_CheckExact(frame) else np.asarray(frame)
    cdef cnp.ndarray b = bg if cnp.PyArray_CheckExact(bg) else np.asarray(bg)
    if f.ndim != 2 or b.ndim != 2:
        raise ValueError(f"{what}: 2-D frame and background expected")
    if b.shape[0] < f.shape[0] or b.shape[1] < f.shape[1]:
        raise ValueError(f"{what}: the background is smaller than the frame")
    if not (_native(f, cnp.NPY_UINT8) or _native(f, cnp.NPY_UINT16)
            or _native(f, cnp.NPY_INT16) or _native(f, cnp.NPY_FLOAT32)
            or _native(f, cnp.NPY_FLOAT64)):
        f = np.asarray(f, np.float32)
    if not (_native(b, cnp.NPY_FLOAT32) or _native(b, cnp.NPY_FLOAT64)):
        b = np.asarray(b, np.promote_types(np.float32, b.dtype).newbyteorder("="))
    return f, b


def _darkness_nb(frame, inv_background, scale):
    """``1 - frame * inv_background * scale`` as float32 (h, w), in one pass; ``scale``
    float32, ``inv_background`` float32 (h, w) (or float64), ``frame`` (h, w) any numeric
    dtype (may be a strided crop)."""
    cdef cnp.ndarray f, b, out
    f, b = _typed(frame, inv_background, "darkness")
    out = np.empty((f.shape[0], f.shape[1]), np.float32)
    _dispatch(f, b, scale, <float*>cnp.PyArray_DATA(out), 1, NULL)
    return out


def _gain_nb(frame, background, step):
    """Median (the upper one for an even count) of ``frame / background`` (each quotient
    rounded to float32; NaN sorts last) on a grid of every ``step``-th row and column; a
    float."""
    cdef Py_ssize_t st = step, k, i, h, w
    cdef cnp.ndarray f, b
    cdef float* r
    cdef double* a
    cdef float g
    if st <= 0:
        raise ValueError("step must be positive")
    f, b = _typed(frame, background, "gain")
    h, w = f.shape[0], f.shape[1]
    k = ((h + st - 1) // st) * ((w + st - 1) // st)
    if k <= 0:
        raise IndexError("gain of an empty frame")
    r = <float*>malloc(<size_t>k * sizeof(float))
    a = <double*>malloc(<size_t>k * sizeof(double))
    if r == NULL or a == NULL:
        free(r)
        free(a)
        raise MemoryError()
    k = _dispatch(f, b, 1.0, NULL, st, r)
    if k < 0:
        free(r)
        free(a)
        raise ZeroDivisionError("division by zero")
    with nogil:
        for i in range(k):
            a[i] = r[i]  # the float32 values, exactly
        g = <float>_select(a, k // 2, 0, k - 1, 1)  # np.partition(r, k // 2)[k // 2]
        free(r)
        free(a)
    return g


# --------------------------------------------------------------------------------------
# tracking


cdef inline bint _c_double(a) noexcept:
    return (cnp.PyArray_CheckExact(a) and _native(a, cnp.NPY_FLOAT64)
            and cnp.PyArray_IS_C_CONTIGUOUS(a))


def _mean_distances(a, b):
    """Mean distance of the points of ``a`` to those of ``b`` (both (n, 2) float64), in
    order and with ``a`` reversed."""
    cdef cnp.ndarray av = a if _c_double(a) else np.ascontiguousarray(a, np.float64)
    cdef cnp.ndarray bv = b if _c_double(b) else np.ascontiguousarray(b, np.float64)
    cdef const double* p
    cdef const double* q
    cdef Py_ssize_t n, i
    cdef double direct = 0.0, rev = 0.0
    if av.ndim != 2 or bv.ndim != 2 or av.shape[1] != 2 or bv.shape[1] != 2:
        raise ValueError("(n, 2) point arrays expected")
    n = av.shape[0]
    if bv.shape[0] < n:
        raise ValueError("b has fewer points than a")
    if n == 0:
        raise ZeroDivisionError("division by zero")
    p = <const double*>cnp.PyArray_DATA(av)
    q = <const double*>cnp.PyArray_DATA(bv)
    with nogil:
        for i in range(n):
            direct += hypot(p[2 * i] - q[2 * i], p[2 * i + 1] - q[2 * i + 1])
            rev += hypot(p[2 * (n - 1 - i)] - q[2 * i], p[2 * (n - 1 - i) + 1] - q[2 * i + 1])
    return direct / n, rev / n
