"""Figures over a whole campaign: the paper's Fig. 3 and Fig. 4e, and shape overlays.

Every function takes ``ax=None`` (a new column-wide figure when omitted) and returns the Axes; the
batch lays them out and saves them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ._style import journal_axes

__all__ = [
    "kymograph_name",
    "plot_condition_kymograph",
    "plot_condition_metric",
    "plot_phi_planes",
    "plot_shape_overlay",
]

_LABELS = {
    "A_r_mm": "tail amplitude $A_r$ (mm)",
    "A_b_mm": "bending amplitude $A_b$ (mm)",
    "U_r_mm_s": "speed $U_r$ (mm/s)",
    "v_phi_mm_s": r"phase velocity $v_\phi$ (mm/s)",
    "f_measured_Hz": "measured frequency (Hz)",
    "wavelength_mm": r"wavelength $\lambda$ (mm)",
    "length_mm": "length (mm)",
    "B_mT": "field $B$ (mT)",
    "f_Hz": "frequency $f$ (Hz)",
}


def _axes(ax: Any) -> Any:
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(5, 3.8), layout="constrained")
    return ax


def _bed(h_b: float) -> str:
    return "water" if float(h_b) == 0 else f"$h_b$ = {float(h_b):g} cm"


@journal_axes(height_in=2.6)
def plot_condition_metric(
    conditions: pd.DataFrame, metric: str, *, x: str = "B_mT", ax: Any = None
) -> Any:
    """One panel of the paper's Fig. 3: a metric against B or f for each bed depth.

    Parameters
    ----------
    conditions : pandas.DataFrame
        ``conditions.csv``: h_b_cm, f_Hz, B_mT, ``<metric>_mean`` and ``<metric>_std``.
    metric : str
        ``"A_r_mm"``, ``"A_b_mm"``, ``"U_r_mm_s"`` (or any metric of ``conditions.csv``).
    x : {"B_mT", "f_Hz"}
        The swept variable. Lines join conditions that differ only in ``x`` (one per bed
        depth and value of the other variable, e.g. the B sweep at f = 5 Hz); when no such
        sweep exists every condition is drawn as a point.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
        Mean over trials with the standard deviation over trials as error bars.
    """
    if x not in ("B_mT", "f_Hz"):
        raise ValueError(f"x must be 'B_mT' or 'f_Hz', got {x!r}")
    ax = _axes(ax)
    other = "f_Hz" if x == "B_mT" else "B_mT"
    mean, std = f"{metric}_mean", f"{metric}_std"
    df = conditions.dropna(subset=[mean]) if mean in conditions else conditions.iloc[0:0]
    beds = sorted(df["h_b_cm"].unique()) if len(df) else []
    colours = {h: f"C{i % 10}" for i, h in enumerate(beds)}
    groups = [(k, g) for k, g in df.groupby(["h_b_cm", other], sort=True)]
    sweeps = [(k, g) for k, g in groups if g[x].nunique() >= 2]
    markers = "osD^v<>ph*"
    others = sorted(df[other].unique()) if len(df) else []
    unit = "Hz" if other == "f_Hz" else "mT"
    name = "f" if other == "f_Hz" else "B"
    for (h_b, value), g in sweeps or groups:
        g = g.sort_values(x)
        yerr = np.nan_to_num(g[std].to_numpy(dtype=float)) if std in g else None
        ax.errorbar(
            g[x].to_numpy(dtype=float),
            g[mean].to_numpy(dtype=float),
            yerr=yerr,
            color=colours[h_b],
            marker=markers[others.index(value) % len(markers)],
            linestyle="-" if sweeps else "none",
            capsize=3,
            markersize=5,
            label=f"{_bed(h_b)}, {name} = {value:g} {unit}",
        )
    if groups and not sweeps:
        ax.set_title(
            f"no sweep of {'B' if x == 'B_mT' else 'f'}: every condition shown", fontsize=8
        )
    ax.set_xlabel(_LABELS.get(x, x))
    ax.set_ylabel(_LABELS.get(metric, metric))
    if len(df):
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center")
    ax.grid(alpha=0.3)
    return ax


@journal_axes(height_in=2.6)
def plot_phi_planes(summary: pd.DataFrame, *, ax: Any = None) -> Any:
    """The paper's Fig. 4e: φ/φ_o against bed depth for each laser plane.

    Parameters
    ----------
    summary : pandas.DataFrame
        Laser rows of ``summary.csv`` (h_b_cm, plane_mm, phi_over_phi_o_mean, status).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
        For each plane (mm above the robot's plane) the mean over runs of each run's mean
        φ/φ_o, with the standard deviation over runs; the settled bed (φ/φ_o = 1) dashed.
    """
    ax = _axes(ax)
    df = summary.dropna(subset=["phi_over_phi_o_mean"])
    if "status" in df:
        df = df[df["status"] == "ok"]
    planes = sorted(df["plane_mm"].unique())
    width = 0.12 if len(planes) > 1 else 0.0
    for i, plane in enumerate(planes):
        g = df[df["plane_mm"] == plane].groupby("h_b_cm")["phi_over_phi_o_mean"]
        mean, std = g.mean(), g.std(ddof=1).fillna(0.0)
        shift = (i / max(1, len(planes) - 1) - 0.5) * width
        ax.errorbar(
            mean.index.to_numpy(dtype=float) + shift,
            mean.to_numpy(dtype=float),
            yerr=std.to_numpy(dtype=float),
            marker="os^D"[i % 4],
            linestyle="none",
            capsize=3,
            label="robot's plane" if plane == 0 else f"{plane:g} mm above",
        )
    beds = sorted(df["h_b_cm"].unique())
    if beds:
        ax.set_xticks(beds)
        ax.set_xlim(min(beds) - 0.6, max(beds) + 0.6)
    ax.axhline(1.0, color="0.4", linestyle="--", linewidth=1, label=r"settled bed $\phi_o$")
    ax.set_xlabel("bed depth $h_b$ (cm)")
    ax.set_ylabel(r"$\phi/\phi_o$")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return ax


@journal_axes(height_in=2.3)
def plot_shape_overlay(
    centerlines: pd.DataFrame, *, f_Hz: float, n_shapes: int = 10, ax: Any = None
) -> Any:
    """Shapes over one cycle in the frame moving with the robot (the paper's Fig. 2).

    Parameters
    ----------
    centerlines : pandas.DataFrame
        ``centerlines.csv`` of a run: frame, t_s (s), i (0 = head), x_mm, y_mm.
    f_Hz : float
        Drive frequency, Hz: the cycle drawn lasts 1/f, starting mid-recording.
    n_shapes : int
        Number of shapes drawn, evenly spaced in time over the cycle.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
        Centerlines minus their centroid, rotated so that the mean tail→head direction points
        along +x, coloured by time within the cycle; the head is marked.
    """
    import matplotlib.pyplot as plt

    ax = _axes(ax)
    cl = centerlines.dropna(subset=["x_mm", "y_mm"]).sort_values(["frame", "i"])
    times = cl.groupby("frame")["t_s"].first()
    if times.empty or not np.isfinite(f_Hz) or f_Hz <= 0:
        ax.text(0.5, 0.5, "no shapes", transform=ax.transAxes, ha="center", va="center")
        return ax
    t_mid = times.iloc[len(times) // 2]
    t_end = t_mid + 1.0 / f_Hz
    in_cycle = times[(times >= t_mid) & (times < t_end)]
    if len(in_cycle) < n_shapes and len(times) > 1:
        in_cycle = times[times >= times.iloc[0]].iloc[: max(n_shapes, len(in_cycle))]
    idx = np.unique(np.linspace(0, len(in_cycle) - 1, min(n_shapes, len(in_cycle))).round())
    frames = in_cycle.index[idx.astype(int)]
    shapes = [cl[cl["frame"] == fr][["x_mm", "y_mm"]].to_numpy(dtype=float) for fr in frames]
    direction = np.sum([s[0] - s[-1] for s in shapes if len(s) > 1], axis=0)
    angle = np.arctan2(direction[1], direction[0]) if np.any(direction) else 0.0
    rot = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
    cmap = plt.get_cmap("viridis")
    t0 = float(times.loc[frames[0]])
    span = max(float(times.loc[frames[-1]]) - t0, 1e-12)
    for fr, shape in zip(frames, shapes):
        local = (shape - shape.mean(axis=0)) @ rot.T
        colour = cmap((float(times.loc[fr]) - t0) / span)
        ax.plot(local[:, 0], local[:, 1], color=colour, linewidth=1.2)
        ax.plot(local[0, 0], local[0, 1], "o", color=colour, markersize=3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("along body (mm)")
    ax.set_ylabel("lateral (mm)")
    return ax


def _compact(value: float) -> str:
    """1.0 -> '1', 0.5 -> '0p5', -2 -> 'm2' (as the batch's run ids)."""
    value = float(value)
    text = str(int(value)) if value.is_integer() else f"{value:.6g}"
    return text.replace("-", "m").replace(".", "p")


def kymograph_name(h_b_cm: float, f_Hz: float, B_mT: float) -> str:
    """File stem of a condition's kymograph: ``kymograph_hb1_f6_B4`` (numbers as in run ids)."""
    return f"kymograph_hb{_compact(h_b_cm)}_f{_compact(f_Hz)}_B{_compact(B_mT)}"


def plot_condition_kymograph(
    centerlines: pd.DataFrame,
    *,
    f_Hz: float,
    v_phi_mm_s: float,
    quantity: str = "curvature",
    cycles: float | None = 4.0,
    ax: Any = None,
) -> Any:
    """One condition's kymograph for the report: a run's curvature (or lateral displacement)
    against arc length and time, with the wave's phase lines.

    Parameters
    ----------
    centerlines : pandas.DataFrame
        ``centerlines.csv`` of one run of the condition: frame, t_s (s), i (0 = head),
        x_mm, y_mm.
    f_Hz : float
        The run's measured frequency, Hz (``f_Hz`` of its summary row).
    v_phi_mm_s : float
        The run's (or the condition's mean) phase velocity, mm/s: the slope of the lines.
    quantity : {"curvature", "lateral"}
        See :func:`robotrack.plots.kymograph.plot_kymograph`.
    cycles : float or None
        Cycles drawn, from the middle of the run (None: the whole run).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
        As :func:`robotrack.plots.kymograph.plot_kymograph`.
    """
    from .kymograph import plot_kymograph

    return plot_kymograph(
        centerlines, quantity=quantity, v_phi_mm_s=v_phi_mm_s, f_hz=f_Hz, cycles=cycles, ax=ax
    )
