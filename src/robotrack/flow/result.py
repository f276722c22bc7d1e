"""The flow stage's result: its tables, summary, and the one method that writes them."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ._spool import Spool
from .linking import TRACK_COLUMNS
from .maps import MAP_COLUMNS, Grid, MapFrame

__all__ = [
    "PLANE_COLUMNS",
    "SUMMARY_COLUMNS",
    "VELOCITY_COLUMNS",
    "FlowResult",
    "flow_summary_columns",
]

#: Columns of ``velocities.csv`` (one row per link: a grain's step from ``frame`` to the
#: next; ``t_s``, ``x_mm``, ``y_mm`` at the step's middle, lab frame).
VELOCITY_COLUMNS = ["frame", "t_s", "particle", "x_mm", "y_mm", "u_mm_s", "v_mm_s"]

#: Columns of ``summary.csv`` (one row).
SUMMARY_COLUMNS = [
    "n_frames",
    "n_tracks",
    "track_length_median_frames",
    "linked_fraction",
    "speed_mean_mm_s",
    "speed_max_mm_s",
    "T_mm2_s2",
    "fluidised_area_mm2",
    "flow_speed_head_mm_s",
    "flow_speed_tail_mm_s",
    "n_detections",
    "n_links",
    "T_naive_mm2_s2",
    "T_outlier_fraction",
    "localisation_noise_mm",
    "fluidised_fraction",
    "fluidised_threshold_mm_s",
    "map_frame",
    "robot_found_fraction",
    "robot_speed_mm_s",
    "reference_density_mm2",
    "cell_mm",
    "max_step_mm",
    "median_radius_mm",
    "px_per_mm",
    "fps",
    "warning",
]

#: Columns a campaign's ``planes.csv`` gains from a laser run's flow (:func:`flow_summary_columns`).
PLANE_COLUMNS = [
    "flow_n_tracks",
    "flow_linked_fraction",
    "flow_speed_mean_mm_s",
    "flow_speed_max_mm_s",
    "flow_T_mm2_s2",
    "flow_fluidised_area_mm2",
    "flow_speed_head_mm_s",
    "flow_speed_tail_mm_s",
    "flow_map_frame",
]

#: Figures :meth:`FlowResult.save` draws (stems in ``figures/``).
FIGURES = ("flow_mean", "flow_speed", "flow_temperature")

_MAP_DECIMALS = {
    "x_mm": 4,
    "y_mm": 4,
    "u_mm_s": 4,
    "v_mm_s": 4,
    "speed_mm_s": 4,
    "u_std_mm_s": 4,
    "v_std_mm_s": 4,
    "T_mm2_s2": 5,
    "phi_over_phi_o": 5,
    "T_naive_mm2_s2": 5,
    "lab_speed_mm_s": 4,
    "density_mm2": 5,
}


def flow_summary_columns(summary: FlowResult | Mapping[str, Any] | pd.Series) -> dict[str, Any]:
    """The flow's summary as the columns a campaign's ``planes.csv`` gains
    (:data:`PLANE_COLUMNS`, from a :class:`FlowResult` or its ``summary``)."""
    s = summary.summary if isinstance(summary, FlowResult) else summary
    out = {}
    for col in PLANE_COLUMNS:
        key = col[len("flow_") :]
        if key in ("speed_head_mm_s", "speed_tail_mm_s"):
            key = "flow_" + key
        out[col] = s.get(key, np.nan)
    return out


@dataclass(frozen=True)
class FlowResult:
    """The medium's flow measured in a laser-sheet recording.

    Attributes
    ----------
    flow_map : pandas.DataFrame
        ``flow_map.csv``: :data:`robotrack.flow.maps.MAP_COLUMNS`, one row per grid cell
        (lab frame, or the robot's when followed: ``summary["map_frame"]``).
    summary : pandas.Series
        ``summary.csv``'s row (:data:`SUMMARY_COLUMNS`).
    parameters : dict
        What ``run.json`` records.
    warnings : tuple of str
        The stage's warnings (also ``summary["warning"]``, joined).
    background : numpy.ndarray or None
        The time-averaged frame in the map's frame, for the figures (grey levels).
    background_extent_mm : (x0, x1, y0, y1)
        Its extent, mm (the map's coordinates).
    grid : robotrack.flow.maps.Grid or None
        The map's grid (``grid.index(x, y)`` is a point's row of ``flow_map``).
    map_frame : robotrack.flow.maps.MapFrame or None
        The map's frame (``positions``, ``velocities``: lab -> map coordinates).

    Notes
    -----
    ``tracks`` (``tracks.csv``) and ``velocities`` (``velocities.csv``) are read on demand
    from the tables spooled while the recording streamed (they grow with it).
    """

    flow_map: pd.DataFrame
    summary: pd.Series
    parameters: dict[str, Any]
    warnings: tuple[str, ...] = ()
    background: np.ndarray | None = None
    background_extent_mm: tuple[float, float, float, float] = (0.0, 1.0, 1.0, 0.0)
    grid: Grid | None = None
    map_frame: MapFrame | None = None
    _tracks: Spool | None = field(default=None, repr=False)
    _links: Spool | None = field(default=None, repr=False)
    _tmp: Any = field(default=None, repr=False)
    _inputs: tuple[str, ...] = field(default=(), repr=False)
    _timings: dict[str, float] = field(default_factory=dict, repr=False, compare=False)

    @property
    def fps(self) -> float:
        return float(self.parameters["fps"])

    def _track_rows(self, b: np.ndarray) -> np.ndarray:
        return np.column_stack([b[:, 0], b[:, 0] / self.fps, b[:, 1], b[:, 2], b[:, 3], b[:, 4]])

    def _velocity_rows(self, b: np.ndarray) -> np.ndarray:
        fps = self.fps
        return np.column_stack(
            [
                b[:, 0],
                (b[:, 0] + 0.5) / fps,
                b[:, 1],
                b[:, 2],
                b[:, 3],
                b[:, 4] * fps,
                b[:, 5] * fps,
            ]
        )

    @staticmethod
    def _table(spool: Spool | None, rows, columns: list[str], ints: tuple[str, ...]):
        if spool is None:
            return pd.DataFrame({c: pd.Series(dtype=float) for c in columns})
        out = pd.DataFrame(rows(spool.read(0, spool.n_frames)), columns=columns)
        for c in ints:
            out[c] = out[c].astype(np.int64)
        return out

    @property
    def tracks(self) -> pd.DataFrame:
        """``tracks.csv``: :data:`robotrack.flow.TRACK_COLUMNS`, one row per detection."""
        return self._table(self._tracks, self._track_rows, TRACK_COLUMNS, ("frame", "particle"))

    @property
    def velocities(self) -> pd.DataFrame:
        """``velocities.csv``: :data:`VELOCITY_COLUMNS`, one row per link (lab frame)."""
        return self._table(
            self._links, self._velocity_rows, VELOCITY_COLUMNS, ("frame", "particle")
        )

    def save(
        self,
        out_dir: str | os.PathLike,
        *,
        figures: bool = True,
        figure_format: str | Iterable[str] = ("png",),
    ) -> Path:
        """Write what ``robotrack flow`` writes: ``tracks.csv``, ``velocities.csv``,
        ``flow_map.csv``, ``summary.csv``, ``figures/`` (:data:`FIGURES`) and ``run.json``.

        Returns
        -------
        pathlib.Path
            ``out_dir``.
        """
        from ..plots._save import check_figure_formats
        from ..report import write_csv, write_sidecar

        formats = check_figure_formats(figure_format)
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        track_places = [-1, 7, -1, 5, 5, 5]
        velocity_places = [-1, 7, -1, 5, 5, 4, 4]
        for name, spool, rows, header, places in (
            ("tracks.csv", self._tracks, self._track_rows, TRACK_COLUMNS, track_places),
            ("velocities.csv", self._links, self._velocity_rows, VELOCITY_COLUMNS, velocity_places),
        ):
            if spool is None:
                write_csv(None, out / name, columns=header)
            else:
                spool.write_csv(out / name, header, rows, places)
        write_csv(self.flow_map, out / "flow_map.csv", columns=MAP_COLUMNS, decimals=_MAP_DECIMALS)
        write_csv(pd.DataFrame([self.summary]), out / "summary.csv", columns=SUMMARY_COLUMNS)
        if figures:
            self.draw_figures(out / "figures", formats)
        write_sidecar(
            out / "run.json",
            command="flow",
            parameters=self.parameters,
            inputs=list(self._inputs),
            results=dict(self.summary),
        )
        return out

    def draw_figures(self, folder: str | os.PathLike, formats: Iterable[str] = ("png",)) -> None:
        """The mean flow as arrows on the time-averaged image, the speed map and the
        temperature map (:data:`FIGURES`) into ``folder`` (``formats``: png, pdf, svg)."""
        from matplotlib.figure import Figure

        from ..plots import flow as P
        from ..plots._save import save_figure

        frame = str(self.summary.get("map_frame", "lab"))
        min_n = int(self.parameters.get("min_samples", 20))
        draw = {
            "flow_mean": lambda ax: P.plot_flow(
                self.flow_map,
                background=self.background,
                extent=self.background_extent_mm,
                frame=frame,
                min_samples=min_n,
                ax=ax,
            ),
            "flow_speed": lambda ax: P.plot_flow_map(
                self.flow_map, value="speed_mm_s", frame=frame, min_samples=min_n, ax=ax
            ),
            "flow_temperature": lambda ax: P.plot_flow_map(
                self.flow_map, value="T_mm2_s2", frame=frame, min_samples=min_n, ax=ax
            ),
        }
        for stem in FIGURES:
            # (a Figure without pyplot: a notebook's backend is left alone)
            fig = Figure(figsize=(6.4, 4.0))
            draw[stem](fig.subplots())
            fig.tight_layout()
            save_figure(fig, folder, stem, formats=formats)
