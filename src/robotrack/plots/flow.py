"""Figures of the flow stage: the mean flow as arrows on the time-averaged image (the
quantitative counterpart of the paper's Fig. 4c, d), and maps of a flow-map column (the
speed, the granular temperature).

Every function takes ``ax=None`` (a new figure when omitted) and returns the Axes.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["plot_flow", "plot_flow_map"]

_LABELS = {
    "speed_mm_s": "speed (mm/s)",
    "lab_speed_mm_s": "speed in the lab (mm/s)",
    "T_mm2_s2": r"granular temperature $T$ (mm$^2$/s$^2$)",
    "T_naive_mm2_s2": r"naive $T$ (mm$^2$/s$^2$)",
    "phi_over_phi_o": r"$\phi/\phi_o$",
    "density_mm2": r"grains per mm$^2$",
}


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    return ax


def _grid(flow_map: pd.DataFrame, value: str, min_samples: int):
    """``(xs, ys, grid)``: the map's cell centres and ``value`` on them (NaN where fewer
    than ``min_samples``), rows by increasing y."""
    xs = np.sort(flow_map["x_mm"].unique())
    ys = np.sort(flow_map["y_mm"].unique())
    m = flow_map.assign(_v=flow_map[value].where(flow_map["n"] >= min_samples))
    grid = (
        m.pivot_table(index="y_mm", columns="x_mm", values="_v", dropna=False)
        .reindex(index=ys, columns=xs)
        .to_numpy(float)
    )
    return xs, ys, grid


def _label_axes(ax, frame: str) -> None:
    if frame == "robot":
        ax.set_xlabel("x along the heading from the head (mm)")
        ax.set_ylabel("y across (mm)")
        ax.plot([0], [0], marker="^", color="red", ms=6, ls="none")
    else:
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")


def plot_flow(
    flow_map: pd.DataFrame,
    *,
    background: np.ndarray | None = None,
    extent: tuple[float, float, float, float] | None = None,
    frame: str = "lab",
    min_samples: int = 20,
    ax=None,
):
    """The mean flow as arrows (one per cell with ``min_samples`` samples or more) on the
    time-averaged image.

    Parameters
    ----------
    flow_map : pandas.DataFrame
        ``flow_map.csv`` (``x_mm``, ``y_mm``, ``n``, ``u_mm_s``, ``v_mm_s``).
    background : numpy.ndarray, optional
        The time-averaged image (grey levels), drawn over ``extent``.
    extent : (x0, x1, y0, y1), optional
        The background's extent, mm (map coordinates; y0 at the top row).
    frame : {"lab", "robot"}
        The map's frame (axis labels; the head at the origin in the robot's).
    min_samples : int
        Cells with fewer velocity samples get no arrow.
    """
    ax = _axes(ax)
    if background is not None and extent is not None:
        ax.imshow(background, cmap="gray", extent=extent, interpolation="bilinear")
    ok = (flow_map["n"] >= min_samples) & flow_map["u_mm_s"].notna()
    m = flow_map[ok]
    if len(m):
        speed = np.hypot(m["u_mm_s"], m["v_mm_s"])
        q = ax.quiver(
            m["x_mm"],
            m["y_mm"],
            m["u_mm_s"],
            m["v_mm_s"],
            speed,
            cmap="plasma",
            angles="xy",
            pivot="mid",
            width=0.004,
        )
        ax.figure.colorbar(q, ax=ax, label="speed (mm/s)")
    xs, ys = flow_map["x_mm"], flow_map["y_mm"]
    if len(xs):
        cell = float(np.diff(np.sort(xs.unique()))[:1].sum()) or 1.0
        ax.set_xlim(xs.min() - cell / 2, xs.max() + cell / 2)
        ax.set_ylim(ys.max() + cell / 2, ys.min() - cell / 2)
    ax.set_aspect("equal")
    _label_axes(ax, frame)
    where = " (moving with the robot)" if frame == "robot" else ""
    ax.set_title(f"mean flow{where}: {int(ok.sum())} cells")
    return ax


def plot_flow_map(
    flow_map: pd.DataFrame,
    *,
    value: str = "speed_mm_s",
    frame: str = "lab",
    min_samples: int = 20,
    ax=None,
):
    """A column of the flow map on its grid (cells with fewer than ``min_samples``
    velocity samples blank): the speed, the granular temperature, phi/phi_o, ..."""
    ax = _axes(ax)
    xs, ys, grid = _grid(flow_map, value, min_samples)
    if len(xs) and len(ys):
        dx = xs[1] - xs[0] if len(xs) > 1 else 1.0
        dy = ys[1] - ys[0] if len(ys) > 1 else 1.0
        ext = [xs[0] - dx / 2, xs[-1] + dx / 2, ys[-1] + dy / 2, ys[0] - dy / 2]
        im = ax.imshow(
            grid,
            extent=ext,
            cmap="viridis",
            interpolation="nearest",
            aspect="equal",
            origin="upper",
        )
        ax.figure.colorbar(im, ax=ax, label=_LABELS.get(value, value.replace("_", " ")))
    _label_axes(ax, frame)
    where = " (moving with the robot)" if frame == "robot" else ""
    ax.set_title(_LABELS.get(value, value).split(" (")[0] + where)
    return ax
