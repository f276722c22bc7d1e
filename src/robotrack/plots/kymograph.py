"""Kymographs of the body wave: curvature and lateral displacement against arc length and time.

The standard picture of an undulation: a quantity along the body (arc length s from the head
to the tail, mm, horizontally) against time (s, upwards), in a diverging colour map centred
on zero, with the body wave's phase lines ``s = s0 + v_phi t`` drawn through the pattern's
zero crossings (a travelling wave's crossings move along the body at its phase velocity).
The quantities come from :mod:`robotrack.backlit.shape`: ``"curvature"`` (κ, 1/mm,
Savitzky–Golay along s) and ``"lateral"`` (lateral displacement in the frame moving with
the robot, mm).

``v_phi`` (``v_phi_mm_s`` of the summary) is measured along the swimming axis; the crossings
move along the arc at ``v_phi ds/dx``, up to ``sqrt(1 + (A k)^2)`` times faster where the
body is steep (k = 2π/λ), so on a large-amplitude stroke the pattern near the tail runs a
little ahead of the lines.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from ._lines import lines_through
from ._style import new_axes, new_figure

__all__ = [
    "KYMOGRAPH_QUANTITIES",
    "Kymograph",
    "kymograph_data",
    "plot_kymograph",
    "plot_kymographs",
    "zero_crossings",
]

#: Quantities a kymograph shows (``quantity=``).
KYMOGRAPH_QUANTITIES = ("curvature", "lateral")

_LABELS = {  # colour bar label, column of the shape table, title
    "curvature": ("κ (1/mm)", "curvature_per_mm", "curvature"),
    "lateral": ("lateral (mm)", "lateral_mm", "lateral displacement"),
}


class Kymograph(NamedTuple):
    """A kymograph's data: ``values[k, j]`` at time ``t_s[k]`` (frame ``frames[k]``, NaN for
    a frame without a centerline) and arc length ``s_mm[j]`` (mm, 0 at the head)."""

    s_mm: np.ndarray
    t_s: np.ndarray
    frames: np.ndarray
    values: np.ndarray
    quantity: str


def _check_quantity(quantity: str) -> None:
    if quantity not in KYMOGRAPH_QUANTITIES:
        raise ValueError(
            f"quantity must be one of {', '.join(KYMOGRAPH_QUANTITIES)}, got {quantity!r}"
        )


def kymograph_data(
    centerlines: pd.DataFrame,
    *,
    quantity: str = "curvature",
    f_hz: float | None = None,
    window_mm: float | None = None,
) -> Kymograph:
    """The grid a kymograph draws, every frame from the first to the last centerline.

    Parameters
    ----------
    centerlines : pandas.DataFrame
        ``frame, t_s, i, x_mm, y_mm`` (mm, s; i = 0 at the head).
    quantity : {"curvature", "lateral"}
        Curvature κ (1/mm, :func:`robotrack.backlit.shape.curvature`) or lateral
        displacement (mm, :func:`robotrack.backlit.shape.body_frame`).
    f_hz : float, optional
        Stroke frequency, Hz (the co-moving frame of ``"lateral"``).
    window_mm : float, optional
        Smoothing window of the curvature along the body, mm.
    """
    from ..backlit.shape import body_frame, curvature

    _check_quantity(quantity)
    if quantity == "curvature":
        table = curvature(centerlines, window_mm=window_mm)
    else:
        f = None if f_hz is None or not np.isfinite(f_hz) else float(f_hz)
        table = body_frame(centerlines, f_hz=f)
    column = _LABELS[quantity][1]
    if len(table) == 0:
        return Kymograph(np.zeros(0), np.zeros(0), np.zeros(0, int), np.zeros((0, 0)), quantity)
    table = table.sort_values(["frame", "i"])
    n = int(table["i"].max()) + 1
    got = table["frame"].to_numpy(int)[::n]
    t_got = table["t_s"].to_numpy(float)[::n]
    frames = np.arange(int(got.min()), int(got.max()) + 1)
    dt = float(np.median(np.diff(t_got) / np.diff(got))) if got.size > 1 else 1.0
    t_s = np.interp(frames, got, t_got) if got.size > 1 else t_got.copy()
    if got.size > 1:  # frames without a centerline: their times on the frame grid
        t_s = np.where(np.isin(frames, got), t_s, t_got[0] + (frames - got[0]) * dt)
    values = np.full((frames.size, n), np.nan)
    values[got - frames[0]] = table[column].to_numpy(float).reshape(-1, n)
    s_mm = np.median(table["s_mm"].to_numpy(float).reshape(-1, n), axis=0)
    return Kymograph(s_mm, t_s, frames, values, quantity)


def zero_crossings(s_mm: np.ndarray, values: np.ndarray, t_s: np.ndarray):
    """Zero crossings along s of each row of a kymograph, linearly interpolated.

    Returns
    -------
    s, t, rising, steepness : ndarray (K,)
        Arc length (mm) and time (s) of each crossing, whether the value rises through
        zero going head→tail, and ``|dvalue/ds|`` there (value unit per mm).
    """
    v = np.asarray(values, float)
    a, b = v[:, :-1], v[:, 1:]
    k, j = np.nonzero(np.isfinite(a) & np.isfinite(b) & ((a < 0) != (b < 0)) & (a != b))
    frac = a[k, j] / (a[k, j] - b[k, j])
    s = s_mm[j] + frac * (s_mm[j + 1] - s_mm[j])
    steep = np.abs(b[k, j] - a[k, j]) / np.maximum(np.abs(s_mm[j + 1] - s_mm[j]), 1e-12)
    return s, np.asarray(t_s, float)[k], b[k, j] > a[k, j], steep


def _edges(c: np.ndarray) -> np.ndarray:
    if c.size == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])


def plot_kymograph(
    centerlines: pd.DataFrame,
    summary: Any = None,
    *,
    quantity: str = "curvature",
    v_phi_mm_s: float | None = None,
    f_hz: float | None = None,
    window_mm: float | None = None,
    cycles: float | None = None,
    cmap: str = "RdBu_r",
    colorbar: bool = True,
    ax: Any = None,
) -> Any:
    """Kymograph of one quantity with the wave's phase lines through its zero crossings.

    Parameters
    ----------
    centerlines : pandas.DataFrame
        ``centerlines.csv`` of a run (``frame, t_s, i, x_mm, y_mm``; mm, s).
    summary : mapping, optional
        The run's summary: ``v_phi_mm_s`` and ``f_Hz`` are read from it unless given.
    quantity : {"curvature", "lateral"}
        What the colours show (see :func:`kymograph_data`).
    v_phi_mm_s : float, optional
        Phase velocity, mm/s: the slope ds/dt of the phase lines (NaN: no lines).
    f_hz : float, optional
        Stroke frequency, Hz (the co-moving frame; the spacing λ = v_phi/f that separates
        one crossing's line from the next).
    window_mm : float, optional
        Smoothing window of the curvature, mm.
    cycles : float, optional
        Draw only this many cycles in the middle of the run (default: the whole run).
    cmap : str
        A diverging colour map; its centre is zero (symmetric limits, the 99th percentile
        of ``|value|``).
    colorbar : bool
        Draw the colour bar (below the panel).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
        Artists by ``gid``: ``kymograph_<quantity>`` (the QuadMesh, rows = frames, columns =
        centerline points) and ``phase_<quantity>_<rise|fall>_<j>`` (the phase lines, data
        in s (mm) horizontally and t (s) vertically).
    """
    from matplotlib.colors import CenteredNorm

    from .track import _value

    _check_quantity(quantity)
    v_phi = _value(v_phi_mm_s, summary, "v_phi_mm_s")
    f = _value(f_hz, summary, "f_Hz")
    with new_axes(ax, height_in=3.0) as ax:
        ky = kymograph_data(centerlines, quantity=quantity, f_hz=f, window_mm=window_mm)
        if ky.values.size == 0 or not np.isfinite(ky.values).any():
            ax.text(0.5, 0.5, "nothing tracked", ha="center", transform=ax.transAxes)
            return ax
        values, t_s = ky.values, ky.t_s
        if cycles is not None and np.isfinite(f) and f > 0:
            mid, half = 0.5 * (t_s[0] + t_s[-1]), 0.5 * float(cycles) / f
            keep = (t_s >= mid - half) & (t_s <= mid + half)
            values, t_s = values[keep], t_s[keep]
        finite = np.abs(values[np.isfinite(values)])
        half_range = float(np.percentile(finite, 99)) if finite.size else 1.0
        mesh = ax.pcolormesh(
            _edges(ky.s_mm), _edges(t_s), np.ma.masked_invalid(values), shading="flat",
            cmap=cmap, norm=CenteredNorm(vcenter=0.0, halfrange=max(half_range, 1e-12)),
            rasterized=True,
        )  # fmt: skip
        mesh.set_gid(f"kymograph_{quantity}")
        label = _LABELS[quantity][0]
        if colorbar:
            ax.figure.colorbar(mesh, ax=ax, location="bottom", label=label, shrink=0.9,
                               aspect=25, pad=0.02)  # fmt: skip
        if np.isfinite(v_phi) and v_phi != 0:
            lam = v_phi / f if np.isfinite(f) and f > 0 else float("nan")
            body = float(ky.s_mm[-1] - ky.s_mm[0])
            s, t, rising, steep = zero_crossings(ky.s_mm, values, t_s)
            # weak crossings (noise about a node, where the pattern is faint) are left out
            strong = steep >= 0.1 * np.percentile(steep, 90) if steep.size else steep
            for fam, sel in (("rise", rising & strong), ("fall", ~rising & strong)):
                lines = lines_through(s[sel], t[sel], slope=v_phi, period=abs(lam),
                                      spread=0.2 * body, weights=steep[sel], min_points=4)  # fmt: skip
                for j, line in enumerate(lines):
                    tt = np.array([line.t_min, line.t_max])
                    ax.plot(line.intercept + v_phi * tt, tt, "--", color="0.1", lw=0.7,
                            gid=f"phase_{quantity}_{fam}_{j}")  # fmt: skip
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(4, integer=True))
        ax.set_xlim(_edges(ky.s_mm)[[0, -1]])
        ax.set_ylim(_edges(t_s)[[0, -1]])
        ax.set_xlabel("arc length s (mm), head → tail")
        ax.set_ylabel("t (s)")
        title = _LABELS[quantity][2]
        if np.isfinite(v_phi):
            title += f", $v_\\phi$ = {v_phi:.3g} mm/s"
        ax.set_title(title)
        return ax


def plot_kymographs(
    centerlines: pd.DataFrame,
    summary: Any = None,
    *,
    v_phi_mm_s: float | None = None,
    f_hz: float | None = None,
    window_mm: float | None = None,
    cycles: float | None = None,
    axes: Any = None,
) -> Any:
    """``kymograph.png``: curvature and lateral displacement side by side (shared time).

    Parameters are those of :func:`plot_kymograph`; ``axes`` is a pair of Axes (default: a
    new column-wide figure). Returns the two Axes (curvature, lateral).
    """
    from .track import _value

    kw = dict(v_phi_mm_s=v_phi_mm_s, f_hz=f_hz, window_mm=window_mm, cycles=cycles)
    if axes is not None:
        a, b = axes
        plot_kymograph(centerlines, summary, quantity="curvature", ax=a, **kw)
        plot_kymograph(centerlines, summary, quantity="lateral", ax=b, **kw)
        return np.array([a, b], dtype=object)
    with new_figure(1, 2, height_in=3.4, sharey=True) as (_, pair):
        plot_kymograph(centerlines, summary, quantity="curvature", ax=pair[0], **kw)
        plot_kymograph(centerlines, summary, quantity="lateral", ax=pair[1], **kw)
        pair[0].set_title("curvature")
        pair[1].set_title("lateral displacement")
        pair[1].set_ylabel("")
        for a in pair:
            a.set_xlabel("arc length s (mm)")
        v_phi = _value(v_phi_mm_s, summary, "v_phi_mm_s")
        if np.isfinite(v_phi):
            pair[0].figure.suptitle(
                "dashed: $s = s_0 + v_\\phi t$ through the zero crossings,\n"
                f"$v_\\phi$ = {v_phi:.3g} mm/s; s = 0 at the head",
                fontsize=7,
            )
        return pair
