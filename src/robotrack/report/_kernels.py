"""Compiled kernel of the table writers: fixed-point CSV rows (numba, GIL-free).

Python's float formatting took 1.5-4 ms for a frame's 2000 grains and held the GIL; this
writes the same text in ~0.1 ms. Not a public module.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _put_uint(buf, pos, q):
    """Decimal digits of ``q`` >= 0 at ``buf[pos:]``; the new position."""
    if q == 0:
        buf[pos] = 48
        return pos + 1
    start = pos
    while q > 0:
        buf[pos] = 48 + q % 10
        q //= 10
        pos += 1
    i, j = start, pos - 1
    while i < j:
        buf[i], buf[j] = buf[j], buf[i]
        i += 1
        j -= 1
    return pos


@numba.njit(cache=True, nogil=True)
def _format_rows_nb(values, places, fixed_width):
    """Rows of ``values`` (n, k) as CSV bytes (see :func:`format_rows`). Returns (bytes as
    uint8, ok)."""
    n, k = values.shape
    buf = np.empty(n * (k * 24 + 1) + 1, np.uint8)
    pos = 0
    for r in range(n):
        for j in range(k):
            if j:
                buf[pos] = 44  # ","
                pos += 1
            v = values[r, j]
            if np.isnan(v) or (fixed_width and np.isinf(v)):
                continue
            if np.isinf(v):
                if v < 0:
                    buf[pos] = 45
                    pos += 1
                buf[pos], buf[pos + 1], buf[pos + 2] = 105, 110, 102  # "inf"
                pos += 3
                continue
            d = places[j]
            scale = 10.0 ** max(d, 0)
            a = abs(v) * scale
            if a >= 9.0e17:
                if fixed_width:
                    continue
                return buf[:0], False
            q = np.int64(np.rint(a))
            if v < 0 and q != 0:
                buf[pos] = 45  # "-"
                pos += 1
            if d < 0:
                pos = _put_uint(buf, pos, q)
                continue
            p10 = np.int64(1)
            for _ in range(d):
                p10 *= 10
            pos = _put_uint(buf, pos, q // p10)
            if fixed_width and d == 0:
                continue
            buf[pos] = 46  # "."
            pos += 1
            frac = q % p10
            digits = max(d, 1)
            # the fraction with its leading zeros, then trailing zeros dropped (one kept)
            for i in range(digits - 1, -1, -1):
                buf[pos + i] = 48 + frac % 10
                frac //= 10
            end = pos + digits
            while not fixed_width and end > pos + 1 and buf[end - 1] == 48:
                end -= 1
            pos = end
        buf[pos] = 10  # "\n"
        pos += 1
    return buf[:pos], True
