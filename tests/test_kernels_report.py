"""The compiled CSV row formatter (robotrack.report._kernels) against Python's formatting."""

from __future__ import annotations

import numpy as np

from robotrack.report import _kernels, format_rows

_format_rows_nb = _kernels._format_rows_nb


def _py_value(v: float, d: int, fixed_width: bool) -> str:
    """Python's text of one value: ``f"{v:.{d}f}"`` (integers for d < 0), no ``-0``;
    trailing zeros dropped with one kept unless ``fixed_width``; NaN (and, fixed width,
    infinities) empty."""
    if np.isnan(v) or (fixed_width and np.isinf(v)):
        return ""
    if np.isinf(v):
        return "inf" if v > 0 else "-inf"
    s = f"{v:.{max(d, 0)}f}"
    if float(s) == 0.0:
        s = s.lstrip("-")
    if d < 0 or (fixed_width and d == 0):
        return s
    if d == 0:
        return s + ".0"
    if not fixed_width:
        s = s.rstrip("0")
        if s.endswith("."):
            s += "0"
    return s


def _py_rows(values: np.ndarray, places, fixed_width: bool) -> bytes:
    return "".join(
        ",".join(_py_value(float(v), int(d), fixed_width) for v, d in zip(row, places)) + "\n"
        for row in values
    ).encode()


def _values(rng, n: int, places: np.ndarray) -> np.ndarray:
    """Values away from rounding ties: an integer number of units of the last decimal plus
    at most 0.3 unit, over many magnitudes and both signs."""
    unit = 10.0 ** -np.maximum(places, 0)
    q = rng.integers(-(10**9), 10**9, (n, len(places))) // 10 ** rng.integers(0, 9, (n, 1))
    return (q + rng.uniform(-0.3, 0.3, q.shape)) * unit


def test_format_rows_matches_python(rng):
    places = np.array([0, 1, 2, 3, 6, 9, -1], np.int64)
    vals = _values(rng, 37, places)
    vals[0] = 0.0
    vals[1] = -0.0
    vals[2, :] = -1e-12  # rounds to zero: no "-0"
    vals[3, 1] = np.nan
    vals[4, 2] = np.inf
    vals[5, 3] = -np.inf
    for fixed_width in (False, True):
        body, ok = _format_rows_nb(vals, places, fixed_width)
        assert ok and body.dtype == np.uint8
        assert body.tobytes() == _py_rows(vals, places, fixed_width)
        assert format_rows(vals, places, fixed_width=fixed_width) == body.tobytes()


def test_format_rows_trailing_zeros_and_halves():
    vals = np.array([[2.5, 2.5, 0.125, 10.0, 1.05], [-2.5, 3.0, -0.375, 100.0, 7.0]])
    places = [1, 3, 2, 0, 4]
    assert format_rows(vals, places) == b"2.5,2.5,0.12,10.0,1.05\n-2.5,3.0,-0.38,100.0,7.0\n"
    assert (
        format_rows(vals, places, fixed_width=True)
        == b"2.5,2.500,0.12,10,1.0500\n-2.5,3.000,-0.38,100,7.0000\n"
    )  # 0.125 and 0.375 are exact binary halves: rounded half to even, as Python does


def test_format_rows_too_many_digits_and_empty():
    big = np.array([[1.0, 2e12]])
    assert format_rows(big, [3, 6]) is None  # 2e18 units of 1e-6: more than 18 digits
    assert format_rows(big, [3, 6], fixed_width=True) == b"1.000,\n"
    assert format_rows(np.zeros((0, 3)), [1, 2, 3]) == b""
    assert format_rows(np.zeros((2, 0)), []) == b"\n\n"
