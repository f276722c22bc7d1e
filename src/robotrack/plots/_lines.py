"""Lines of a given slope through the points of a travelling pattern (antinodes, zero
crossings): the phase lines of the curtain plot and of the kymographs."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["PhaseLine", "lattice_lines", "lines_through", "phase_lines"]


class PhaseLine(NamedTuple):
    """``pos = intercept + slope * t`` for ``t`` in ``[t_min, t_max]``; ``members`` are the
    indices of the points it was fitted through."""

    intercept: float
    slope: float
    t_min: float
    t_max: float
    members: np.ndarray


def phase_lines(
    pos: np.ndarray, t: np.ndarray, *, slope: float, gap: float, min_points: int = 3
) -> list[PhaseLine]:
    """Lines of slope ``slope`` through groups of points that move at that speed.

    The points are grouped by their intercept ``pos - slope * t`` (sorted, split where two
    neighbours differ by more than ``gap``); each group of at least ``min_points`` points at
    as many distinct times gets the least-squares line of that slope (its intercept is the
    group's mean intercept), drawn over the group's time range.

    Parameters
    ----------
    pos, t : ndarray (K,)
        Positions (any length unit) and times (s, or the curtain's vertical unit) of the
        points.
    slope : float
        d pos / d t of the lines (length unit per time unit).
    gap : float
        Largest difference of intercepts within a group (length unit); about a quarter of
        the pattern's spacing.
    min_points : int
        Smallest group that gets a line.
    """
    pos, t = np.asarray(pos, float), np.asarray(t, float)
    ok = np.flatnonzero(np.isfinite(pos) & np.isfinite(t))
    if ok.size == 0 or not np.isfinite(slope):
        return []
    u = pos[ok] - slope * t[ok]
    order = np.argsort(u)
    groups = np.split(order, np.flatnonzero(np.diff(u[order]) > gap) + 1)
    lines = []
    for g in groups:
        if g.size < min_points or np.unique(t[ok][g]).size < min_points:
            continue
        members = ok[g]
        lines.append(
            PhaseLine(float(np.mean(u[g])), float(slope), float(t[members].min()),
                      float(t[members].max()), members)
        )  # fmt: skip
    return lines


def lattice_lines(
    pos: np.ndarray,
    t: np.ndarray,
    *,
    slope: float,
    period: float,
    weights: np.ndarray | None = None,
    min_points: int = 3,
) -> list[PhaseLine]:
    """Lines of slope ``slope`` through a periodic pattern's points (one line per period).

    The lines are ``pos = u0 + n * period + slope * t``; ``u0`` is the (weighted) circular
    mean of the points' intercepts ``pos - slope * t`` modulo ``period``, each point belongs
    to the nearest line, and each line that holds at least ``min_points`` points at as many
    distinct times is returned with the mean intercept of its points (so it passes through
    them) over their time range. Robust to stray points (a noisy crossing near a node),
    which a chain of nearby points cannot join into one group as in :func:`phase_lines`.

    Parameters
    ----------
    pos, t : ndarray (K,)
        Positions (a length unit) and times of the points.
    slope : float
        d pos / d t of the lines.
    period : float
        Spacing of the pattern along ``pos`` at fixed t (the wavelength λ = v_phi / f).
    weights : ndarray (K,), optional
        Weight of each point in ``u0`` (e.g. the steepness of a zero crossing).
    min_points : int
        Fewest points of a line.
    """
    pos, t = np.asarray(pos, float), np.asarray(t, float)
    w = np.ones_like(pos) if weights is None else np.asarray(weights, float)
    ok = np.flatnonzero(np.isfinite(pos) & np.isfinite(t) & np.isfinite(w))
    if ok.size == 0 or not (np.isfinite(slope) and np.isfinite(period) and period > 0):
        return []
    u = pos[ok] - slope * t[ok]
    z = np.sum(w[ok] * np.exp(2j * np.pi * u / period))
    u0 = float(np.angle(z)) * period / (2 * np.pi) if abs(z) > 0 else 0.0
    n = np.round((u - u0) / period).astype(int)
    lines = []
    for m in np.unique(n):
        g = np.flatnonzero(n == m)
        if g.size < min_points or np.unique(t[ok][g]).size < min_points:
            continue
        members = ok[g]
        lines.append(
            PhaseLine(float(np.mean(u[g])), float(slope), float(t[members].min()),
                      float(t[members].max()), members)
        )  # fmt: skip
    return lines


def lines_through(
    pos: np.ndarray,
    t: np.ndarray,
    *,
    slope: float,
    period: float,
    spread: float,
    weights: np.ndarray | None = None,
    min_points: int = 3,
) -> list[PhaseLine]:
    """:func:`lattice_lines` when the pattern's ``period`` is known (finite, > 0), else
    :func:`phase_lines` with ``gap = spread``."""
    if np.isfinite(period) and period > 0:
        return lattice_lines(pos, t, slope=slope, period=period, weights=weights,
                             min_points=min_points)  # fmt: skip
    return phase_lines(pos, t, slope=slope, gap=spread, min_points=min_points)
