"""Figures for the grains stage (the paper's Fig. 4): detections on a frame, the
time-averaged image, phi/phi_o against time for each plane, and the phi map.

Every function takes ``ax=None`` (a new column-wide figure when omitted) and returns the Axes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from ._style import journal_axes

__all__ = ["plot_detections", "plot_phi_map", "plot_phi_time", "plot_time_average"]


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    return ax


def _extent(shape: tuple[int, int], px_per_mm: float) -> list[float]:
    h, w = shape
    return [-0.5 / px_per_mm, (w - 0.5) / px_per_mm, (h - 0.5) / px_per_mm, -0.5 / px_per_mm]


@journal_axes(height_in=2.6)
def plot_detections(
    frame: np.ndarray,
    detections: pd.DataFrame,
    px_per_mm: float,
    box: Any = None,
    *,
    ax=None,
):
    """A frame with the detected grains (circles, mm) and the measurement box drawn.

    Parameters
    ----------
    frame : numpy.ndarray
        2-D grey frame.
    detections : pandas.DataFrame
        ``x_mm``, ``y_mm``, ``r_mm`` of the grains in this frame.
    px_per_mm : float
        Image scale, pixels per mm.
    box : robotrack.grains.Box, optional
        The measurement box (its ``corners()`` in mm).
    """
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Polygon

    ax = _axes(ax)
    ax.imshow(frame, cmap="gray", extent=_extent(frame.shape, px_per_mm), interpolation="nearest")
    circles = [Circle((x, y), r) for x, y, r in detections[["x_mm", "y_mm", "r_mm"]].to_numpy()]
    ax.add_collection(
        PatchCollection(circles, facecolor="none", edgecolor="tab:red", linewidth=0.6)
    )
    if box is not None:
        ax.add_patch(
            Polygon(box.corners(), closed=True, fill=False, edgecolor="yellow", linestyle="--")
        )
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"{len(detections)} grains detected")
    return ax


@journal_axes(height_in=2.6)
def plot_time_average(mean_image: np.ndarray, px_per_mm: float, *, ax=None):
    """The time-averaged image (the paper's Fig. 4c, d: an exposure over several periods)."""
    ax = _axes(ax)
    ax.imshow(mean_image, cmap="gray", extent=_extent(mean_image.shape, px_per_mm))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title("time-averaged image")
    return ax


@journal_axes(height_in=2.3)
def plot_phi_time(series: Mapping[Any, pd.DataFrame] | pd.DataFrame, *, ax=None):
    """phi/phi_o against time, one line per laser plane (the paper's Fig. 4e).

    Parameters
    ----------
    series : mapping plane_mm -> DataFrame, or a DataFrame
        ``grains.csv`` tables (``t_s`` and ``phi_over_phi_o``; the area fraction is drawn
        instead when there is no reference; against ``frame`` when a table's times are
        blank: no frame rate).
    """
    ax = _axes(ax)
    if isinstance(series, pd.DataFrame):
        series = {
            series["plane_mm"].iloc[0] if "plane_mm" in series and len(series) else None: series
        }
    ylabel = r"$\phi/\phi_o$"
    # (without a frame rate the times are blank: against the frame number instead)
    timed = all(df["t_s"].notna().any() for df in series.values() if len(df))
    xcol, xlabel = ("t_s", "t (s)") if timed else ("frame", "frame")
    for plane, df in series.items():
        label = "plane ?" if plane is None or pd.isna(plane) else f"plane {plane:g} mm"
        if df["phi_over_phi_o"].notna().any():
            ax.plot(df[xcol], df["phi_over_phi_o"], marker="o", ms=3, label=label)
        else:
            ax.plot(df[xcol], df["area_fraction"], marker="o", ms=3, label=label)
            ylabel = r"area fraction (no reference)"
    ax.axhline(1.0 if ylabel.startswith("$") else np.nan, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize="small")
    return ax


@journal_axes(height_in=2.6)
def plot_phi_map(
    phi_map: pd.DataFrame, *, value: str = "phi_over_phi_o", frame: str = "robot", ax=None
):
    """The phi map on its grid (``phi_map.csv``), in the robot's frame or the image's."""
    ax = _axes(ax)
    xs = np.sort(phi_map["x_mm"].unique())
    ys = np.sort(phi_map["y_mm"].unique())
    grid = (
        phi_map.pivot_table(index="y_mm", columns="x_mm", values=value, dropna=False)
        .reindex(index=ys, columns=xs)
        .to_numpy()
    )
    if len(xs) and len(ys):
        dx = xs[1] - xs[0] if len(xs) > 1 else 1.0
        dy = ys[1] - ys[0] if len(ys) > 1 else 1.0
        ext = [xs[0] - dx / 2, xs[-1] + dx / 2, ys[-1] + dy / 2, ys[0] - dy / 2]
        im = ax.imshow(grid, extent=ext, cmap="viridis", interpolation="nearest", aspect="equal")
        label = r"$\phi/\phi_o$" if value == "phi_over_phi_o" else value.replace("_", " ")
        ax.figure.colorbar(im, ax=ax, label=label)
    if frame == "robot":
        ax.set_xlabel("x along the heading from the head (mm)")
        ax.set_ylabel("y across (mm)")
        ax.plot([0], [0], marker="^", color="red")
    else:
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
    ax.set_title("phi map" + (" (moving with the robot)" if frame == "robot" else ""))
    return ax
