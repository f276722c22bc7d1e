"""The grains stage as functions a notebook calls: :func:`locate_grains` (one frame -> a
table of its grains in mm) and :func:`measure_grains` (a laser-sheet recording -> counts,
area fraction and phi/phi_o in a box, the phi map, the recovery fit: a
:class:`GrainsResult`, whose :meth:`~GrainsResult.save` writes what ``robotrack grains``
writes). ``robotrack grains`` and the batch call these."""

from __future__ import annotations

import contextlib
import os
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import RobotrackError
from ._detections import _copy_into, _DetectionSpool, _remove_spool
from ._measure import _FrameLoop, _open, _Settings, _settings, _summary
from ._parallel import _reuse_freed_memory, _segmented
from .boxes import Box
from .segmentation import default_radii_mm, segment_grains
from .tables import DETECTION_COLUMNS, GRAINS_COLUMNS, MAP_COLUMNS, SUMMARY_COLUMNS

__all__ = ["LOCATE_COLUMNS", "GrainsResult", "locate_grains", "measure_grains"]

#: Columns of :func:`locate_grains` (one row per grain).
LOCATE_COLUMNS = ["x_mm", "y_mm", "r_mm", "brightness", "x_px", "y_px", "r_px", "area_px"]

#: File names of the figures :meth:`GrainsResult.save` draws (without their suffix).
_FIGURES = ("fig4_frame_detections", "fig4_time_average", "fig4_phi_time", "fig4_phi_map")


def locate_grains(
    frame: np.ndarray,
    *,
    px_per_mm: float,
    min_radius: float | None = None,
    max_radius: float | None = None,
    invert: bool = False,
    method: str = "seeded",
    reduction: int | str = "auto",
    config: Any = None,
) -> pd.DataFrame:
    """Find the grains of one laser-sheet frame.

    Parameters
    ----------
    frame : numpy.ndarray
        One 2-D grey frame (any integer or float dtype, grey levels): bright grains on a
        dark field (``invert`` for dark grains on a bright one).
    px_per_mm : float
        Image scale, pixels per mm.
    min_radius, max_radius : float, optional
        Smallest and largest equivalent section radius kept, mm (default: from the config's
        grain diameters, :func:`robotrack.grains.default_radii_mm`).
    invert : bool
        Dark grains on a bright field.
    method : {"seeded", "watershed"}
        Splitting of touching grains (see :func:`robotrack.grains.segment_grains`).
    reduction : int or "auto"
        Integer factor the frame is reduced by before detection ("auto": by the largest
        radius in pixels, :func:`robotrack.grains.reduction_factor`; 1: never).
    config : dict or path-like, optional
        Loaded configuration or a TOML file (default: the packaged one); only for the
        default radii.

    Returns
    -------
    pandas.DataFrame
        One row per grain, columns :data:`LOCATE_COLUMNS`: ``x_mm``, ``y_mm`` (centroid,
        mm; pixel (row r, column c) has its centre at ``(c, r) / px_per_mm``), ``r_mm``
        (equivalent radius ``sqrt(area / pi)``, mm), ``brightness`` (mean grey level of the
        grain's core, the frame's own units), ``x_px``, ``y_px``, ``r_px`` (the same in
        pixels) and ``area_px`` (pixels). Empty (with the columns) when none is found.

    Raises
    ------
    RobotrackError
        A frame that is not 2-D, a scale that is not positive, radii not ordered
        ``0 < min < max``, an unknown method or a bad reduction.

    Examples
    --------
    >>> from robotrack.grains import locate_grains
    >>> from robotrack.synth import render_grains
    >>> res = render_grains(n_frames=1, px_per_mm=12.0, width=240, height=160, phi=0.4,
    ...                     robot=False, burrow=False, seed=1)
    >>> frame = next(iter(res.frames()))
    >>> d = locate_grains(frame, px_per_mm=12.0)
    >>> list(d.columns[:4])
    ['x_mm', 'y_mm', 'r_mm', 'brightness']
    >>> bool(abs(len(d) / len(res.truth["frames"][0]["discs"]) - 1) < 0.1)
    True
    """
    from ..config import resolve_config

    f = np.asarray(frame)
    if f.ndim != 2:
        raise RobotrackError(f"expected a 2-D grey frame, got shape {f.shape}")
    if px_per_mm is None or not float(px_per_mm) > 0:
        raise RobotrackError(f"px_per_mm must be > 0, got {px_per_mm}")
    ppm = float(px_per_mm)
    if min_radius is None or max_radius is None:
        dmin, dmax = default_radii_mm(resolve_config(config))
        min_radius = dmin if min_radius is None else min_radius
        max_radius = dmax if max_radius is None else max_radius
    seg = segment_grains(
        f,
        px_per_mm=ppm,
        min_radius_mm=float(min_radius),
        max_radius_mm=float(max_radius),
        invert=invert,
        method=method,
        reduction=reduction,
    )
    g = seg.grains
    return pd.DataFrame(
        {
            "x_mm": g["x_px"].to_numpy(float) / ppm,
            "y_mm": g["y_px"].to_numpy(float) / ppm,
            "r_mm": g["r_px"].to_numpy(float) / ppm,
            "brightness": g["brightness"].to_numpy(float),
            "x_px": g["x_px"].to_numpy(float),
            "y_px": g["y_px"].to_numpy(float),
            "r_px": g["r_px"].to_numpy(float),
            "area_px": g["area_px"].to_numpy(float),
        },
        columns=LOCATE_COLUMNS,
    )


@dataclass(frozen=True, repr=False)
class GrainsResult:
    """The grains stage's result for one recording (:func:`measure_grains`).

    Attributes
    ----------
    grains : pandas.DataFrame
        ``grains.csv``: one row per frame, :data:`robotrack.grains.GRAINS_COLUMNS` first
        (``frame``; ``t_s``, s, blank without a frame rate; ``n_grains`` in the box;
        ``medium_area_mm2``, mm², the box less the robot; ``number_density_mm2``, per mm²;
        ``area_fraction``; ``phi_over_phi_o``; ``phi``; ``plane_mm``, mm), then
        ``robot_found``, ``head_x_mm``, ``head_y_mm`` (mm), ``edge_sigma_px``,
        ``smooth_px`` (px at the size detection works at) and ``phi_over_phi_o_area``.
    phi_map : pandas.DataFrame
        ``phi_map.csv``: one row per grid cell, :data:`robotrack.grains.MAP_COLUMNS` (cell
        centre ``x_mm``, ``y_mm``; in the robot's frame when ``summary["map_frame"]`` is
        ``"robot"``: x along the heading from the head).
    summary : pandas.Series
        ``summary.csv``'s row: :data:`robotrack.grains.SUMMARY_COLUMNS` then ``fps`` (Hz,
        NaN when unknown), ``px_per_mm``, ``median_radius_px``, ``reduction``,
        ``edge_sigma_px``, ``smooth_px``, ``too_large_area_fraction`` and ``warning`` (the
        warnings joined by "; ", None without any).
    warnings : tuple of str
        The run's warnings and notes (also in ``summary["warning"]``).
    parameters : dict
        What ``run.json`` records: calibration, options, radii, reduction, config.
    first_frame : numpy.ndarray
        The first frame (for the detections figure).
    first_detections : pandas.DataFrame
        Its grains: ``x_mm``, ``y_mm``, ``r_mm`` (mm).
    first_box : Box or None
        Its measurement box (mm).
    time_average : numpy.ndarray of float
        The mean of all frames (grey levels).
    inputs : tuple of str
        The input files (recording, reference, track) ``run.json`` checksums.
    detections_path : pathlib.Path
        The spooled ``detections.csv`` (a temporary file in ``TMPDIR``, deleted when the
        result is garbage-collected; copies of the result share it).
    """

    grains: pd.DataFrame
    phi_map: pd.DataFrame
    summary: pd.Series
    warnings: tuple[str, ...]
    parameters: dict[str, Any]
    first_frame: np.ndarray = field(repr=False)
    first_detections: pd.DataFrame = field(repr=False)
    first_box: Box | None
    time_average: np.ndarray = field(repr=False)
    inputs: tuple[str, ...]
    detections_path: Path = field(repr=False)

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"<GrainsResult {s['n_frames']} frames, {s['n_grains_mean']:.1f} grains in the box, "
            f"area fraction {s['area_fraction_mean']:.3f}, phi/phi_o "
            f"{s['phi_over_phi_o_mean']:.3f}, {len(self.warnings)} warning(s)>"
        )

    @cached_property
    def detections(self) -> pd.DataFrame:
        """``detections.csv``: one row per grain per frame,
        :data:`robotrack.grains.DETECTION_COLUMNS` (``frame``; ``x_mm``, ``y_mm``,
        ``r_mm`` to 1e-5 mm; ``brightness`` to 1e-4 grey levels). Read from the spooled
        file on first use (it can be large: one row per grain per frame)."""
        df = pd.read_csv(self.detections_path)
        return df[DETECTION_COLUMNS]

    def save(
        self,
        out_dir: str | os.PathLike,
        *,
        figures: bool = True,
        figure_format: str | Sequence[str] = ("png",),
    ) -> Path:
        """Write what ``robotrack grains`` writes into ``out_dir`` (created).

        ``grains.csv``, ``detections.csv``, ``phi_map.csv``, ``summary.csv``, ``run.json``
        and, with ``figures``, ``figures/fig4_frame_detections``, ``fig4_time_average``,
        ``fig4_phi_time`` and ``fig4_phi_map`` in each of ``figure_format`` ("png", "pdf",
        "svg"). Returns the folder.
        """
        from ..plots._save import check_figure_formats
        from ..report import write_csv, write_sidecar

        formats = check_figure_formats(figure_format) if figures else ()
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        summary = self.summary.to_dict()
        write_csv(self.grains, out / "grains.csv", columns=GRAINS_COLUMNS)
        _copy_into(self.detections_path, out / "detections.csv")
        write_csv(self.phi_map, out / "phi_map.csv", columns=MAP_COLUMNS)
        write_csv(pd.DataFrame([summary]), out / "summary.csv", columns=SUMMARY_COLUMNS)
        if figures:
            self._figures(out / "figures", formats)
        write_sidecar(
            out / "run.json",
            command="grains",
            parameters=self.parameters,
            inputs=list(self.inputs),
            results=summary,
        )
        return out

    def _figures(self, fig_dir: Path, formats: tuple[str, ...]) -> None:
        # (figures without pyplot: no backend is chosen or changed, e.g. in a notebook)
        from matplotlib.figure import Figure

        from ..plots import grains as P
        from ..plots._save import save_figure

        ppm = float(self.parameters["px_per_mm"])
        has_ref = bool(np.isfinite(self.summary["reference_number_density_mm2"]))
        value = "phi_over_phi_o" if has_ref else "area_fraction"
        plane = self.parameters["plane_mm"]
        draw = {
            "fig4_frame_detections": lambda ax: P.plot_detections(
                self.first_frame, self.first_detections, ppm, self.first_box, ax=ax
            ),
            "fig4_time_average": lambda ax: P.plot_time_average(self.time_average, ppm, ax=ax),
            "fig4_phi_time": lambda ax: P.plot_phi_time({plane: self.grains}, ax=ax),
            "fig4_phi_map": lambda ax: P.plot_phi_map(
                self.phi_map, value=value, frame=self.summary["map_frame"], ax=ax
            ),
        }
        for stem in _FIGURES:
            fig = Figure(figsize=(6.4, 4.0))
            draw[stem](fig.subplots())
            fig.tight_layout()
            save_figure(fig, fig_dir, stem, formats=formats, dpi=110)


def measure_grains(
    recording: Any,
    *,
    px_per_mm: float | None = None,
    fps: float | None = None,
    roi: Sequence[float] | None = None,
    follow: Sequence[float] | None = None,
    follow_track: str | os.PathLike | None = None,
    reference: Any = None,
    reference_roi: Sequence[float] | None = None,
    invert: bool = False,
    plane_mm: float | None = None,
    min_radius: float | None = None,
    max_radius: float | None = None,
    map_cell: float = 2.0,
    method: str = "seeded",
    robot: bool | None = None,
    reduction: int | str = "auto",
    jobs: int | None = None,
    config: Any = None,
) -> GrainsResult:
    """Detect the grains of a laser-sheet recording and measure the medium in a box.

    Every frame's grains are detected (:func:`robotrack.grains.segment_grains`), counted
    by centroid in a box fixed in the image or moving with the robot (its dark silhouette
    excluded from the medium), and added to a phi map; against a settled reference,
    ``phi/phi_o = (n/A) / (n_o/A_o)`` and ``phi = reference_phi * phi/phi_o``. Frames are
    streamed (a few in flight); the detections are spooled to a temporary file, so memory
    does not grow with the recording beyond one row a frame.

    Parameters
    ----------
    recording : path-like, Recording, or sequence of 2-D arrays
        The laser-sheet recording (any format :func:`robotrack.open` reads), an open
        :class:`robotrack.readers.Recording`, or frames (an array ``(n, h, w)`` or a list).
    px_per_mm : float, optional
        Image scale, pixels per mm (default: ``camera.px_per_mm`` of the config).
    fps : float, optional
        Frame rate, Hz (default: the recording's, else ``camera.fps``). Without one, a
        recording of several frames is measured all the same: ``t_s`` is blank, and so are
        the robot's speed and the recovery time, with a note among the warnings.
    roi : (x0, y0, x1, y1), optional
        Measurement box fixed in the image, mm. Default: the whole frame, inset by the
        largest grain radius (grains cut by the frame edge would bias counts).
    follow : (behind_mm, length_mm, width_mm), optional
        A box moving with the robot: centred ``behind_mm`` behind the head on the robot's
        axis, ``length_mm`` along it and ``width_mm`` across (mm), rotated with the robot.
    follow_track : path-like, optional
        ``frames.csv`` of ``robotrack track`` on a back-lit recording of the same run:
        head and heading from it (``head_*``/``tail_*`` columns, mm) for ``follow``.
    reference : path-like, Recording, or sequence of 2-D arrays, optional
        A recording of the settled bed: ``n_o / A_o`` over all its frames (in ``roi`` if
        given, else the inset whole frame).
    reference_roi : (x0, y0, x1, y1), optional
        An undisturbed region of the same frames (mm), pooled over all frames.
    invert : bool
        Dark grains on a bright field.
    plane_mm : float, optional
        Height of the laser plane above the robot's plane, mm (carried into the tables).
    min_radius, max_radius : float, optional
        Range of equivalent section radii kept, mm (default from the config's grain sizes,
        :func:`robotrack.grains.default_radii_mm`).
    map_cell : float
        Cell size of the phi map, mm.
    method : {"seeded", "watershed"}
        Splitting of touching grains (see :func:`robotrack.grains.segment_grains`).
    robot : bool, optional
        Look for the robot's dark silhouette in the frames (excluded from the medium,
        origin of the map). Default: yes, unless ``plane_mm`` is given and not 0 (the robot
        is only in the sheet in its own plane) or ``follow_track`` gives it.
    reduction : int or "auto"
        Integer factor frames are reduced by before detection ("auto": from the largest
        radius in pixels, :func:`robotrack.grains.reduction_factor`; 1: none).
    jobs : int, optional
        Frames segmented at once by a pool of worker threads (default None: one per
        available core, ``len(os.sched_getaffinity(0))``; 1: in this thread). The results
        do not depend on it. While the pool runs, OpenCV's threads are set to 1 and the
        GIL's switch interval to 0.5 ms (both restored afterwards).
    config : dict or path-like, optional
        Loaded configuration or a TOML file (default: the packaged one).

    Returns
    -------
    GrainsResult
        The tables (``grains``, ``detections``, ``phi_map``, ``summary``), ``warnings``
        and ``parameters``; ``save(out_dir)`` writes them.

    Raises
    ------
    RobotrackError
        Bad options (one line naming the problem), an unreadable or empty recording, frames
        of another size, a box outside the frame, the wrong polarity, no grains at all.

    Notes
    -----
    On glibc the process's allocator is set to reuse freed frame-sized buffers (once per
    process; see :mod:`robotrack.grains._parallel`).

    Examples
    --------
    >>> import numpy as np
    >>> from robotrack.grains import measure_grains
    >>> from robotrack.synth import render_grains
    >>> rec = render_grains(n_frames=3, fps=50.0, px_per_mm=12.0, width=240, height=160,
    ...                     phi=0.5, robot=False, burrow=False, seed=2)
    >>> g = measure_grains(rec.array(), px_per_mm=12.0, fps=50.0, roi=(2, 2, 18, 11),
    ...                    reference_roi=(2, 2, 18, 11), jobs=1)
    >>> g.grains["t_s"].tolist()
    [0.0, 0.02, 0.04]
    >>> float(g.summary["phi_over_phi_o_mean"])
    1.0
    >>> g.warnings
    ()
    """
    from ..config import resolve_config

    cfg = resolve_config(config)
    _reuse_freed_memory()
    if fps is not None and not float(fps) > 0:
        raise RobotrackError(f"fps must be positive, got {fps}")
    opts = dict(
        px_per_mm=px_per_mm,
        roi=roi,
        follow=follow,
        follow_track=follow_track,
        reference=reference,
        reference_roi=reference_roi,
        invert=bool(invert),
        plane_mm=plane_mm,
        min_radius=min_radius,
        max_radius=max_radius,
        map_cell=map_cell,
        method=method,
        robot=robot,
        reduction=reduction,
        jobs=jobs,
    )
    s = _settings(cfg, opts)
    with contextlib.ExitStack() as stack:
        frames, fps_used, rec_path = _open(recording, fps)
        if isinstance(recording, str | os.PathLike):
            stack.callback(frames.close)
        if fps_used is None:
            fps_used = cfg.get("camera", {}).get("fps")
        n_total = len(frames)
        if n_total == 0:
            raise RobotrackError("the recording has no frames", path=rec_path)
        spool = stack.enter_context(_DetectionSpool(s.ppm))
        loop = _FrameLoop(s, fps_used, n_total, rec_path)
        for i, frame, seg in _segmented(frames, s.ppm, s.seg_kw, s.workers, rec_path):
            loop.add(i, frame, seg, spool)
        if spool.n_rows == 0:
            raise RobotrackError(
                "no grains found in any frame (check --px-per-mm, --min-radius/--max-radius "
                "and --invert)",
                path=rec_path,
            )
        tables = _summary(loop, spool, reference, s, fps_used)[:4]
        spool.commit()
        inputs = tuple(
            os.fspath(Path(p).resolve())
            for p in (rec_path, reference, follow_track)
            if isinstance(p, str | os.PathLike)
        )
        result = _result(loop, spool, tables, s, opts, fps_used, cfg, inputs)
        weakref.finalize(result, _remove_spool, spool.folder)
    return result


def _result(
    loop: _FrameLoop,
    spool: _DetectionSpool,
    tables: tuple[pd.DataFrame, pd.DataFrame, dict[str, Any], list[str]],
    s: _Settings,
    o: dict[str, Any],
    fps_used: float | None,
    cfg: dict[str, Any],
    inputs: tuple[str, ...],
) -> GrainsResult:
    """The :class:`GrainsResult` of a finished run (``tables``: the series, the phi map,
    the summary row and the warnings; ``o``: the options as given)."""
    from .._columns import fixed_columns

    ref = o["reference"]
    parameters = {
        "px_per_mm": s.ppm,
        "fps": float(fps_used) if fps_used is not None else float("nan"),
        "roi_mm": list(o["roi"]) if o["roi"] is not None else None,
        "follow_mm": list(s.follow) if s.follow is not None else None,
        "follow_track": os.fspath(o["follow_track"]) if o["follow_track"] is not None else None,
        "reference": _source_name(ref),
        "reference_roi_mm": list(o["reference_roi"]) if o["reference_roi"] is not None else None,
        "invert": bool(o["invert"]),
        "plane_mm": s.plane_mm,
        "min_radius_mm": s.rmin,
        "max_radius_mm": s.rmax,
        "map_cell_mm": o["map_cell"],
        "method": o["method"],
        "reduction": s.k_used,
        "robot": s.look_for_robot,
        "config": cfg,
    }
    series, pmap, summary, warnings = tables
    frame, det, box = loop.first
    return GrainsResult(
        grains=fixed_columns(series, GRAINS_COLUMNS),
        phi_map=pmap,
        summary=pd.Series(summary, dtype=object),
        warnings=tuple(warnings),
        parameters=parameters,
        first_frame=frame,
        first_detections=det,
        first_box=box,
        time_average=loop.mean_img / max(1, len(loop.rows)),
        inputs=inputs,
        detections_path=spool.path,
    )


def _source_name(source: Any) -> str | None:
    """How ``run.json`` names a recording given as a path, a Recording or frames."""
    if source is None:
        return None
    if isinstance(source, str | os.PathLike):
        return os.fspath(source)
    path = getattr(source, "path", None)
    return os.fspath(path) if path is not None else "<frames in memory>"
