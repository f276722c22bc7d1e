"""The stage runners a batch calls for each run: the API's stage functions, then their ``save``.

:func:`track_runner` calls :func:`robotrack.backlit.track`, :func:`laser_runner`
:func:`robotrack.grains.measure_grains` and :func:`fit_runner` :func:`robotrack.fitting.fit`
(each imported when first called, so reading a manifest does not load the trackers). A runner
takes the recording (or, for the fit, the summary table) and the run's folder, calls
the stage, writes the stage's outputs into the folder and returns the run's summary row. The
batch looks them up in :data:`DEFAULT_RUNNERS` (by kind: ``backlit``, ``laser``, ``fit``);
``run_batch(..., runners={...})`` replaces any of them with another callable of the same
signature (the tests' stand-in stages do).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["DEFAULT_RUNNERS", "fit_runner", "laser_runner", "track_runner"]


def track_runner(
    recording: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    px_per_mm: float | str | None = None,
    fps: float | None = None,
    config: Mapping[str, Any] | None = None,
    background: str | os.PathLike | None = None,
    figures: bool = True,
    f_nominal: float | None = None,
    figure_format: Sequence[str] = ("png",),
) -> Any:
    """Track a back-lit run and write ``robotrack track``'s outputs into ``out_dir``.

    Parameters
    ----------
    recording : path-like
    out_dir : path-like
        The run's folder.
    px_per_mm : float or "auto", optional
        Image scale, px/mm (None: the config's; "auto": from the robot's length).
    fps : float, optional
        Frame rate, frames/s (None: the config's, else the file's).
    config : mapping, optional
        The loaded configuration.
    background : path-like, optional
        Background image or recording.
    figures : bool
        Draw the run's figures.
    f_nominal : float, optional
        Drive frequency from the manifest, Hz.
    figure_format : sequence of str
        Formats of the figures (``"png"``, ``"pdf"``, ``"svg"``).

    Returns
    -------
    pandas.Series
        The run's ``summary.csv`` row (:attr:`robotrack.backlit.TrackResult.summary`).
    """
    from ..backlit.stage import track

    result = track(
        recording,
        px_per_mm=px_per_mm,
        fps=fps,
        config=config,
        background=background,
        f_nominal=f_nominal,
        jobs=1,  # one stream per run: the batch's parallelism is its workers
    )
    result.save(out_dir, figures=figures, figure_format=figure_format)
    return result.summary


def laser_runner(
    recording: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    px_per_mm: float | None,
    roi: Sequence[float] | None = None,
    reference: str | os.PathLike | None = None,
    plane_mm: float | None = None,
    fps: float | None = None,
    config: Mapping[str, Any] | None = None,
    figures: bool = True,
    figure_format: Sequence[str] = ("png",),
) -> Any:
    """Measure the grains of a laser-sheet run and write ``robotrack grains``'s outputs.

    Parameters
    ----------
    recording : path-like
    out_dir : path-like
        The run's folder.
    px_per_mm : float
        Image scale, px/mm.
    roi : 4 floats, optional
        Measurement box ``(x0, y0, x1, y1)``, mm.
    reference : path-like, optional
        Recording of the settled bed (for phi/phi_o).
    plane_mm : float, optional
        Height of the laser plane above the robot's plane, mm.
    fps : float, optional
        Frame rate, frames/s.
    config : mapping, optional
    figures : bool
    figure_format : sequence of str

    Returns
    -------
    pandas.Series
        The run's ``summary.csv`` row (:attr:`robotrack.grains.GrainsResult.summary`).
    """
    from ..grains.stage import measure_grains

    result = measure_grains(
        recording,
        px_per_mm=px_per_mm,
        fps=fps,
        roi=roi,
        reference=reference,
        plane_mm=plane_mm,
        jobs=1,  # one thread of detection per run: the batch's parallelism is its workers
        config=config,
    )
    result.save(out_dir, figures=figures, figure_format=figure_format)
    return result.summary


def fit_runner(
    summary: pd.DataFrame,
    out_dir: str | os.PathLike,
    *,
    config: Mapping[str, Any] | None = None,
    mu_k: float | str | None = None,
    figures: bool = True,
    warn: Callable[[str], None] | None = None,
    figure_format: Sequence[str] = ("png",),
) -> Any:
    """Fit the force model to the campaign's ok back-lit rows and write ``fit/``.

    Parameters
    ----------
    summary : pandas.DataFrame
        Rows of ``summary.csv``.
    out_dir : path-like
        The batch's ``fit/`` folder.
    config : mapping, optional
    mu_k : float, "onset" or None
        See :func:`robotrack.fitting.fit`.
    figures : bool
    warn : callable, optional
        Receives each of the fit's warnings.
    figure_format : sequence of str

    Returns
    -------
    robotrack.fitting.FitResult
    """
    from ..fitting import FitError, fit

    try:
        result = fit(summary, config=config, mu_k=mu_k)
    except FitError as exc:
        for message in exc.warnings if warn is not None else ():
            warn(message)
        raise
    for message in result.warnings if warn is not None else ():
        warn(message)
    result.save(Path(out_dir), figures=figures, figure_format=figure_format)
    return result


#: The stage runner of each kind of run, and of the fit.
DEFAULT_RUNNERS: dict[str, Callable[..., Any]] = {
    "backlit": track_runner,
    "laser": laser_runner,
    "fit": fit_runner,
}
