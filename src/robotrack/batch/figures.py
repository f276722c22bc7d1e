"""The campaign's figures: the paper's Fig. 3 and Fig. 4e, shapes per bed, a kymograph per
condition, and the fit's figures.

:func:`campaign_figures` draws them from the campaign's tables into ``OUT/figures/`` (PNG for
the report, and the other formats asked for, through
:func:`robotrack.plots._save.save_figure`) and copies the fit's Figs. 5, 7 and 8 there;
a figure that cannot be drawn is reported, never stops the batch. No pyplot: each figure is a
:class:`matplotlib.figure.Figure` of its own, so a notebook's backend is left alone.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from .executors import _reason
from .manifest import _fmt

__all__ = ["campaign_figures"]

#: Fig. 3's panels: the condition means of these metrics.
_FIG3_METRICS = ("A_r_mm", "A_b_mm", "U_r_mm_s")


def _read_centerlines(out: Path, run_id: str) -> pd.DataFrame | None:
    """A run's ``centerlines.csv`` (the columns the shape overlay needs), or None."""
    path = out / "runs" / run_id / "centerlines.csv"
    if not path.is_file():
        return None
    try:
        return pd.read_csv(path, usecols=["frame", "t_s", "i", "x_mm", "y_mm"])
    except (OSError, ValueError):
        return None


def _fig3(conditions: pd.DataFrame, x: str) -> Any:
    """Fig. 3: A_r, A_b and U_r (condition means) against ``x`` (``B_mT`` or ``f_Hz``)."""
    from matplotlib.figure import Figure

    from ..plots import campaign as cplots

    fig = Figure(figsize=(13, 3.8), layout="constrained")
    for ax, metric in zip(fig.subplots(1, 3), _FIG3_METRICS):
        cplots.plot_condition_metric(conditions, metric, x=x, ax=ax)
    return fig


def _fig4e(laser_ok: pd.DataFrame) -> Any:
    """Fig. 4e: φ/φ_o against bed depth per laser plane (a blank plane drawn as the robot's)."""
    from matplotlib.figure import Figure

    from ..plots import campaign as cplots

    fig = Figure(figsize=(5, 3.8), layout="constrained")
    rows = laser_ok.assign(plane_mm=laser_ok["plane_mm"].fillna(0.0))
    cplots.plot_phi_planes(rows, ax=fig.subplots())
    return fig


def _shapes_figure(shapes: list[tuple[Any, pd.DataFrame]], h_b: float) -> Any:
    """Shapes over one cycle for each (f, B) of one bed depth, one panel each."""
    from matplotlib.figure import Figure

    from ..plots import campaign as cplots

    ncol = min(4, len(shapes))
    nrow = math.ceil(len(shapes) / ncol)
    fig = Figure(figsize=(3.4 * ncol, 2.6 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    for ax, (row, cl) in zip(axes.flat, shapes):
        cplots.plot_shape_overlay(cl, f_Hz=float(row["f_Hz"]), ax=ax)
        ax.set_title(f"f = {row['f_Hz']:g} Hz, B = {row['B_mT']:g} mT", fontsize=9)
    for ax in list(axes.flat)[len(shapes) :]:
        ax.set_axis_off()
    fig.suptitle(f"Shapes over one cycle, co-moving frame, h_b = {h_b:g} cm")
    return fig


def _shapes_of_bed(out: Path, group: pd.DataFrame) -> list[tuple[Any, pd.DataFrame]]:
    """One trial per (f, B) of a bed (at most 12) with its centerlines."""
    picks = group.sort_values(["f_Hz", "B_mT", "trial"]).drop_duplicates(["f_Hz", "B_mT"])
    shapes = []
    for _, row in picks.head(12).iterrows():
        cl = _read_centerlines(out, row["run_id"])
        if cl is not None and len(cl):
            shapes.append((row, cl))
    return shapes


def _close(fig: Any) -> None:
    """Forget a figure drawn through pyplot (the journal-sized ones are), once written."""
    import sys

    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close(fig)


def _kymograph(row: Any, cl: pd.DataFrame) -> Any:
    """One condition's curvature kymograph (its first ok trial), with the wave's phase lines."""
    from ..plots import campaign as cplots

    ax = cplots.plot_condition_kymograph(
        cl, f_Hz=float(row["f_measured_Hz"]), v_phi_mm_s=float(row["v_phi_mm_s"])
    )
    ax.set_title(
        f"h_b = {row['h_b_cm']:g} cm, f = {row['f_Hz']:g} Hz, B = {row['B_mT']:g} mT", fontsize=8
    )
    return ax.figure


def _kymographs_of_conditions(out: Path, backlit_ok: pd.DataFrame) -> list[tuple[str, Any, Any]]:
    """``(stem, row, centerlines)`` of the first ok trial of each back-lit condition whose
    frequency and phase velocity were measured."""
    from ..plots import campaign as cplots

    picks = backlit_ok.sort_values(["h_b_cm", "f_Hz", "B_mT", "trial"])
    picks = picks.drop_duplicates(["h_b_cm", "f_Hz", "B_mT"])
    found = []
    for _, row in picks.iterrows():
        measured = pd.to_numeric(row[["f_measured_Hz", "v_phi_mm_s"]], errors="coerce")
        if not measured.notna().all() or not (measured > 0).all():
            continue
        cl = _read_centerlines(out, row["run_id"])
        if cl is not None and len(cl):
            found.append((cplots.kymograph_name(row["h_b_cm"], row["f_Hz"], row["B_mT"]), row, cl))
    return found


def campaign_figures(
    summary: pd.DataFrame,
    conditions: pd.DataFrame,
    out: Path,
    *,
    fit_ran: bool,
    formats: tuple[str, ...] = ("png",),
) -> tuple[list[str], list[str]]:
    """Draw the campaign's figures into ``out/figures/`` (emptied first).

    Parameters
    ----------
    summary, conditions : pandas.DataFrame
        ``summary.csv`` and ``conditions.csv``.
    out : pathlib.Path
        The batch's output folder (the runs' ``centerlines.csv`` are read from ``runs/``).
    fit_ran : bool
        Copy the fit's figures from ``out/fit/figures``.
    formats : tuple of str
        Formats besides the PNG the report shows (``"pdf"``, ``"svg"``).

    Returns
    -------
    files : list of str
        The figures written, relative to ``out`` (``figures/fig3_vs_B.png`` ...).
    errors : list of str
        ``"<name>: <why>"`` for each figure that could not be drawn.
    """
    from ..plots._save import save_figure
    from ..report import atomic_write_bytes

    figdir = out / "figures"
    if figdir.exists():
        shutil.rmtree(figdir)
    figdir.mkdir(parents=True)
    files: list[str] = []
    errors: list[str] = []

    every = ("png", *(f for f in formats if f != "png"))

    def attempt(stem: str, draw: Callable[[], Any]) -> None:
        try:
            fig = draw()
            try:
                save_figure(fig, figdir, stem, formats=every, dpi=110, bbox_inches="tight")
            finally:
                _close(fig)
            files.append(f"figures/{stem}.png")
        except Exception as exc:  # a figure never stops the batch
            errors.append(f"{stem}.png: {_reason(exc)}")

    backlit_ok = summary[(summary["kind"] == "backlit") & (summary["status"] == "ok")]
    laser_ok = summary[(summary["kind"] == "laser") & (summary["status"] == "ok")]
    if len(backlit_ok):
        for x in ("B_mT", "f_Hz"):
            attempt(f"fig3_vs_{x.split('_')[0]}", lambda x=x: _fig3(conditions, x))
    if len(laser_ok):
        attempt("fig4e_phi_planes", lambda: _fig4e(laser_ok))
    fit_figs = out / "fit" / "figures"
    if fit_ran and fit_figs.is_dir():
        for fig in sorted(p for fmt in every for p in fit_figs.glob(f"*.{fmt}")):
            atomic_write_bytes(figdir / fig.name, fig.read_bytes())
            if fig.suffix == ".png":
                files.append(f"figures/{fig.name}")
    for h_b, group in backlit_ok.groupby("h_b_cm", sort=True):
        shapes = _shapes_of_bed(out, group)
        if shapes:
            attempt(f"shapes_hb{_fmt(h_b)}", lambda s=shapes, h=h_b: _shapes_figure(s, h))
    for stem, row, cl in _kymographs_of_conditions(out, backlit_ok):
        attempt(stem, lambda r=row, c=cl: _kymograph(r, c))
    return files, errors
