"""Figures for the model stage: Reynolds numbers (the paper's Fig. 5), forces (Fig. 7) and
measured against model speeds (Fig. 8), each against the frequency.

Every function takes a per-run force table (:func:`robotrack.model.forces`, or the ``forces.csv``
of ``robotrack fit``), an optional bed depth ``h_b_cm`` (all beds when None), and ``ax=None``
(a new column-wide figure when omitted); it returns the Axes. Where several runs share a frequency (a B
sweep, trials) every run is drawn as its own marker.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.axes import Axes

from ._style import journal_axes

__all__ = ["plot_forces", "plot_reynolds", "plot_speeds"]


def _axes(ax: Axes | None) -> Axes:
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(5.0, 3.6))
    return ax


def _select(table: pd.DataFrame, h_b_cm: float | None) -> pd.DataFrame:
    if h_b_cm is None or "h_b_cm" not in table.columns:
        return table
    return table[np.isclose(table["h_b_cm"].to_numpy(dtype=float), float(h_b_cm))]


def _title(ax: Axes, table: pd.DataFrame, h_b_cm: float | None) -> None:
    if h_b_cm is not None:
        label = "water" if float(h_b_cm) == 0 else f"$h_b$ = {float(h_b_cm):g} cm"
        if "phi" in table.columns and len(table) and float(h_b_cm) != 0:
            phi = table["phi"].to_numpy(dtype=float)
            if np.isfinite(phi).any():
                label += rf", $\phi$ = {np.nanmean(phi):.3f}"
        ax.set_title(label)


def _beds(table: pd.DataFrame, h_b_cm: float | None) -> list[float | None]:
    if h_b_cm is not None or "h_b_cm" not in table.columns:
        return [h_b_cm]
    return sorted(float(b) for b in table["h_b_cm"].dropna().unique())


def _bed_label(b: float | None, n_beds: int) -> str:
    if b is None or n_beds == 1:
        return ""
    return " (water)" if b == 0 else f" ({b:g} cm)"


@journal_axes(height_in=2.5)
def plot_reynolds(
    forces: pd.DataFrame, *, h_b_cm: float | None = None, ax: Axes | None = None
) -> Axes:
    """Head and body Reynolds numbers against frequency (the paper's Fig. 5).

    Parameters
    ----------
    forces : DataFrame
        Columns ``f_Hz`` (Hz), ``Re_head``, ``Re_body`` (dimensionless), ``h_b_cm`` (cm).
    h_b_cm : float, optional
        The bed to draw; every bed (one colour each) when None.
    ax : Axes, optional
        Where to draw; a new figure when None.

    Returns
    -------
    Axes
    """
    ax = _axes(ax)
    table = _select(forces, h_b_cm)
    beds = _beds(table, h_b_cm)
    for i, b in enumerate(beds):
        t = _select(table, b)
        color = f"C{i}"
        extra = _bed_label(b, len(beds))
        ax.plot(t["f_Hz"], t["Re_head"], "o", color=color, label=f"head{extra}")
        ax.plot(t["f_Hz"], t["Re_body"], "s", mfc="none", color=color, label=f"body{extra}")
    ax.set_yscale("log")
    ax.set_xlabel("$f$ (Hz)")
    ax.set_ylabel("$Re$ (dimensionless)")
    _title(ax, table, h_b_cm)
    if len(table):
        ax.legend(fontsize="small")
    return ax


_FORCES = [
    ("T_r_N", "$T_r$", "o", "C0"),
    ("D_h_N", "$D_h$", "s", "C1"),
    ("D_b_N", "$D_b$", "^", "C2"),
    ("D_s_N", "$D_s$", "", "C3"),
]


@journal_axes(height_in=2.5)
def plot_forces(
    forces: pd.DataFrame, *, h_b_cm: float | None = None, ax: Axes | None = None
) -> Axes:
    """Thrust and the three drag components against frequency (the paper's Fig. 7).

    Forces are the ones of :func:`robotrack.model.forces`, evaluated at the measured speeds;
    the substrate drag (the same for every run) is drawn as a horizontal line.

    Parameters
    ----------
    forces : DataFrame
        Columns ``f_Hz`` (Hz), ``T_r_N``, ``D_h_N``, ``D_b_N``, ``D_s_N`` (N), ``h_b_cm``.
    h_b_cm : float, optional
        The bed to draw; every run of the table when None.
    ax : Axes, optional
        Where to draw; a new figure when None.

    Returns
    -------
    Axes
    """
    ax = _axes(ax)
    table = _select(forces, h_b_cm)
    f = table["f_Hz"].to_numpy(dtype=float)
    for col, label, marker, color in _FORCES:
        y = table[col].to_numpy(dtype=float)
        if col == "D_s_N":
            if np.isfinite(y).any():
                ax.axhline(np.nanmean(y), color=color, ls="--", label=label)
            continue
        ax.plot(f, y, marker, color=color, mfc="none" if col != "T_r_N" else color, label=label)
    positive = table[[c for c, *_ in _FORCES]].to_numpy(dtype=float)
    if np.any(np.isfinite(positive) & (positive > 0)):
        ax.set_yscale("log")
    ax.set_xlabel("$f$ (Hz)")
    ax.set_ylabel("force (N)")
    _title(ax, table, h_b_cm)
    if len(table):
        ax.legend(fontsize="small")
    return ax


@journal_axes(height_in=2.5)
def plot_speeds(
    forces: pd.DataFrame, *, h_b_cm: float | None = None, ax: Axes | None = None
) -> Axes:
    """Measured and model swimming speeds against frequency (the paper's Fig. 8).

    Parameters
    ----------
    forces : DataFrame
        Columns ``f_Hz`` (Hz), ``U_r_mm_s`` (measured) and ``U_model_mm_s`` (force balance at
        the bed's fitted phi), mm/s; ``h_b_cm`` (cm).
    h_b_cm : float, optional
        The bed to draw; every bed (one colour each) when None.
    ax : Axes, optional
        Where to draw; a new figure when None.

    Returns
    -------
    Axes
    """
    ax = _axes(ax)
    table = _select(forces, h_b_cm)
    beds = _beds(table, h_b_cm)
    for i, b in enumerate(beds):
        t = _select(table, b)
        color = f"C{i}"
        extra = _bed_label(b, len(beds))
        ax.plot(t["f_Hz"], t["U_r_mm_s"], "o", color=color, label=f"measured{extra}")
        ax.plot(t["f_Hz"], t["U_model_mm_s"], "x", color=color, label=f"model{extra}")
    ax.set_xlabel("$f$ (Hz)")
    ax.set_ylabel("$U_r$ (mm/s)")
    _title(ax, table, h_b_cm)
    if len(table):
        ax.legend(fontsize="small")
    return ax
