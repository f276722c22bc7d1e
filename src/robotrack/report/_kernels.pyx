# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Compiled kernel of the table writers: fixed-point CSV rows (Cython, GIL released).

Python's float formatting took 1.5-4 ms for a frame's 2000 grains and held the GIL; this
writes the same text in ~0.1 ms. Compiled ahead of time when the package is installed
(``setup.py``). Not a public module.
"""

import numpy as np

from libc.math cimport isinf, isnan, rint
from libc.stdint cimport int64_t, uint8_t, uint64_t


cdef inline int64_t _floordiv(int64_t a, int64_t b) noexcept nogil:
    """Python's ``a // b`` (floor) for ``b != 0``."""
    cdef int64_t q = a / b
    if (a % b != 0) and ((a < 0) != (b < 0)):
        q -= 1
    return q


cdef inline int64_t _mod(int64_t a, int64_t b) noexcept nogil:
    """Python's ``a % b`` (sign of ``b``) for ``b != 0``."""
    cdef int64_t r = a % b
    if r != 0 and ((r < 0) != (b < 0)):
        r += b
    return r


cdef inline double _ipow(double a, int64_t b) noexcept nogil:
    """``a ** b`` for an integer ``b >= 0`` by repeated squaring (the product order of
    Python's and numba's integer power of a float)."""
    cdef double r = 1.0
    while b != 0:
        if b & 1:
            r *= a
        b >>= 1
        a *= a
    return r


cdef inline Py_ssize_t _put_uint(uint8_t* buf, Py_ssize_t pos, int64_t q) noexcept nogil:
    """Decimal digits of ``q`` >= 0 at ``buf[pos:]``; the new position."""
    cdef Py_ssize_t start, i, j
    cdef uint8_t t
    if q == 0:
        buf[pos] = 48
        return pos + 1
    start = pos
    while q > 0:
        buf[pos] = <uint8_t>(48 + q % 10)
        q //= 10
        pos += 1
    i = start
    j = pos - 1
    while i < j:
        t = buf[i]
        buf[i] = buf[j]
        buf[j] = t
        i += 1
        j -= 1
    return pos


cdef Py_ssize_t _format(const double[:, ::1] values, const int64_t[::1] places,
                        bint fixed_width, uint8_t* buf) noexcept nogil:
    """The rows into ``buf``; the number of bytes, -1 when a value needs more than 18
    digits (and ``fixed_width`` is False)."""
    cdef Py_ssize_t n = values.shape[0], k = values.shape[1]
    cdef Py_ssize_t pos = 0, r, j, i, digits, end, it
    cdef double v, scale, a
    cdef int64_t d, q, p10, frac
    for r in range(n):
        for j in range(k):
            if j:
                buf[pos] = 44  # ","
                pos += 1
            v = values[r, j]
            if isnan(v) or (fixed_width and isinf(v)):
                continue
            if isinf(v):
                if v < 0:
                    buf[pos] = 45
                    pos += 1
                buf[pos] = 105  # "inf"
                buf[pos + 1] = 110
                buf[pos + 2] = 102
                pos += 3
                continue
            d = places[j]
            scale = _ipow(10.0, d if d > 0 else 0)
            a = (-v if v < 0 else v) * scale
            if a >= 9.0e17:
                if fixed_width:
                    continue
                return -1
            q = <int64_t>rint(a)
            if v < 0 and q != 0:
                buf[pos] = 45  # "-"
                pos += 1
            if d < 0:
                pos = _put_uint(buf, pos, q)
                continue
            p10 = 1
            for it in range(d):
                p10 = <int64_t>(<uint64_t>p10 * <uint64_t>10)  # wraps as numba's int64 does
            pos = _put_uint(buf, pos, _floordiv(q, p10))
            if fixed_width and d == 0:
                continue
            buf[pos] = 46  # "."
            pos += 1
            frac = _mod(q, p10)
            digits = d if d > 1 else 1
            # the fraction with its leading zeros, then trailing zeros dropped (one kept)
            for i in range(digits - 1, -1, -1):
                buf[pos + i] = <uint8_t>(48 + _mod(frac, 10))
                frac = _floordiv(frac, 10)
            end = pos + digits
            while not fixed_width and end > pos + 1 and buf[end - 1] == 48:
                end -= 1
            pos = end
        buf[pos] = 10  # "\n"
        pos += 1
    return pos


def _format_rows_nb(values, places, fixed_width):
    """Rows of ``values`` (n, k) float64 as CSV bytes (see
    :func:`robotrack.report.format_rows`), ``places`` (k,) int64 decimals per column.
    Returns (bytes as a uint8 array, ok)."""
    cdef const double[:, ::1] vals = values
    cdef const int64_t[::1] pl = places
    cdef bint fw = fixed_width
    cdef Py_ssize_t n = vals.shape[0], k = vals.shape[1], size
    if pl.shape[0] < k:
        raise IndexError("places: fewer entries than columns")
    out = np.empty(n * (k * 24 + 1) + 1, np.uint8)
    cdef uint8_t[::1] buf = out
    with nogil:
        size = _format(vals, pl, fw, &buf[0])
    if size < 0:
        return out[:0], False
    return out[:size], True
