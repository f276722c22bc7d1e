"""Centerline tables of exact travelling waves, for the figure and shape tests.

Two swimmers moving along +x (image coordinates) at speed ``U`` with a body of length ``L``:

* :func:`axis_wave`: points at equal steps of the axial coordinate ξ (0 at the head),
  ``x = x0 + U t - ξ``, ``y = y0 + A sin(k ξ - ω t)``. The centroid's lateral motion is a
  pure harmonic at f and its axial motion is linear, so the co-moving lateral displacement
  is exactly ``A sin(k ξ - ω t)``; its extrema (antinodes) move tailward at ``ω/k`` = f λ.
* :func:`arc_wave`: the tangent angle (head→tail) is ``π + θ0 sin(k s - ω t)`` along the arc
  length s, so the curvature is exactly ``κ = θ0 k cos(k s - ω t)`` and its zero crossings
  move along the body at f λ.
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def _table(x: np.ndarray, y: np.ndarray, t: np.ndarray) -> pd.DataFrame:
    T, n = x.shape
    return pd.DataFrame(
        {
            "frame": np.repeat(np.arange(T), n),
            "t_s": np.repeat(t, n),
            "i": np.tile(np.arange(n), T),
            "x_mm": x.ravel(),
            "y_mm": y.ravel(),
        }
    )


def axis_wave(*, f=6.0, lam=30.0, U=15.0, A=3.0, L=32.0, n=50, fps=100.0, n_frames=80,
              x0=40.0, y0=20.0):  # fmt: skip
    """(table, xi (n,), t (T,)) of the axial wave."""
    t = np.arange(n_frames) / fps
    xi = np.linspace(0.0, L, n)
    k, w = 2 * np.pi / lam, 2 * np.pi * f
    x = x0 + U * t[:, None] - xi[None, :]
    y = y0 + A * np.sin(k * xi[None, :] - w * t[:, None])
    return _table(x, y, t), xi, t


def arc_wave(*, f=6.0, lam=30.0, U=15.0, theta0=0.4, L=32.0, n=60, fps=100.0, n_frames=60,
             x0=40.0, y0=20.0, n_fine=20):  # fmt: skip
    """(table, s (n,), t (T,)) of the arc-length wave (points equidistant in arc length)."""
    t = np.arange(n_frames) / fps
    sf = np.linspace(0.0, L, (n - 1) * n_fine + 1)
    k, w = 2 * np.pi / lam, 2 * np.pi * f
    theta = np.pi + theta0 * np.sin(k * sf[None, :] - w * t[:, None])
    ds = sf[1] - sf[0]
    # trapezoid integration of the unit tangent along the arc
    cx, cy = np.cos(theta), np.sin(theta)
    x = np.concatenate(
        [np.zeros((t.size, 1)), np.cumsum(0.5 * (cx[:, 1:] + cx[:, :-1]) * ds, 1)], 1
    )
    y = np.concatenate(
        [np.zeros((t.size, 1)), np.cumsum(0.5 * (cy[:, 1:] + cy[:, :-1]) * ds, 1)], 1
    )
    x, y = x[:, ::n_fine], y[:, ::n_fine]
    return _table(x0 + U * t[:, None] + x, y0 + y, t), sf[::n_fine], t
