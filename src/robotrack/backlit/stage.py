"""The back-lit stage: :func:`track` a recording → :class:`TrackResult` (tables, warnings).

:func:`track` streams the recording once (plus a small evenly spaced subsample for the
background), measures the head→tail centerline of every frame
(:func:`robotrack.backlit.tracking.track`) and the run's kinematics
(:func:`robotrack.backlit.kinematics.run_kinematics`), and returns them as the tables that
``robotrack track`` writes. It writes nothing: :meth:`TrackResult.save` writes
``summary.csv``, ``frames.csv``, ``centerlines.csv``, ``run.json`` and ``figures/``
(and, when asked, ``overlay.mp4``), exactly as the command does.

The checks of the run's own plausibility are warnings (:attr:`TrackResult.warnings`, the
``warning`` column of ``summary.csv``, ``run.json``): today one, a tracked body length far
from the configured robot's (a wrong ``px_per_mm``, or only part of the body followed).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..config import resolve_config
from ..errors import RobotrackError
from ..readers import Recording
from .kinematics import METRICS

__all__ = [
    "CENTERLINE_COLUMNS",
    "CENTERLINE_DECIMALS",
    "FIGURE_NAMES",
    "FRAME_COLUMNS",
    "LENGTH_WARNING_FRACTION",
    "SUMMARY_COLUMNS",
    "TrackResult",
    "length_warning",
    "track",
]

#: ``summary.csv``: calibration, the run metrics, their spreads over cycles, run facts, and
#: the run's warnings (``"; "``-separated, empty when none).
SUMMARY_COLUMNS = (
    ("n_frames", "n_tracked", "fps", "px_per_mm")
    + METRICS
    + tuple(f"{m}_err" for m in METRICS)
    + ("n_interpolated", "n_cycles", "advancing", "f_check", "head_rule", "warning")
)
#: ``frames.csv``: one row per frame.
FRAME_COLUMNS = (
    "frame",
    "t_s",
    "tracked",
    "flag",
    "head_x_mm",
    "head_y_mm",
    "tail_x_mm",
    "tail_y_mm",
    "com_x_mm",
    "com_y_mm",
    "length_mm",
    "tail_lateral_mm",
    "bend_rms_mm",
)
#: ``centerlines.csv``: one row per point (``i`` = 0 at the head) of every frame with one.
CENTERLINE_COLUMNS = ("frame", "t_s", "i", "x_mm", "y_mm")
#: Decimals of the centerline table's float columns (1 nm, 1 ns: far below a pixel and a
#: frame; a compiled fixed-point writer, ~10x faster than the shortest round-trip text).
CENTERLINE_DECIMALS = {"t_s": 9, "x_mm": 6, "y_mm": 6}
#: The figures :meth:`TrackResult.save` writes (``figures/<name>.<format>``).
#: Stems of the run's figures (``figures/<stem>.png``, and ``.pdf``/``.svg`` when asked).
FIGURE_NAMES = (
    "shapes",
    "cycle_shapes",
    "curtain",
    "tail_lateral",
    "kymograph",
    "contact_sheet",
)
#: A median tracked body length further than this fraction from the configured robot's
#: ``[robot] length_mm`` is a warning (the scale is likely wrong).
LENGTH_WARNING_FRACTION = 0.25
#: Parallel streams of ``jobs=None`` (or 0): the available cores, at most this many.
MAX_AUTO_JOBS = 4
#: Frames in the background subsample unless ``n_background`` is given.
DEFAULT_N_BACKGROUND = 41

_IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp")


@dataclass(frozen=True, eq=False)
class TrackResult:
    """A tracked back-lit run: the tables of ``robotrack track``, its warnings and parameters.

    Lengths in mm (image coordinates: x = column / px_per_mm, y = row / px_per_mm, y down
    the image), times in s. Made by :func:`track`; :meth:`save` writes it.

    Attributes
    ----------
    summary : pandas.Series
        The ``summary.csv`` row (:data:`SUMMARY_COLUMNS`): ``n_frames``, ``n_tracked``,
        ``fps`` (frames/s), ``px_per_mm`` (the scale used, pixels per mm), the run metrics
        ``f_Hz`` (Hz), ``A_r_mm``, ``A_b_mm``, ``v_phi_mm_s`` (mm/s), ``U_r_mm_s`` (mm/s),
        ``wavelength_mm``, ``length_mm``, ``heading_deg`` (degrees) and their ``_err``
        (spread over cycles, same units), ``n_interpolated``, ``n_cycles``, ``advancing``,
        ``f_check``, ``head_rule`` and ``warning`` (the warnings joined by ``"; "``, or "").
    frames : pandas.DataFrame
        ``frames.csv`` (:data:`FRAME_COLUMNS`), one row per frame: ``frame``, ``t_s``,
        ``tracked`` (1 measured, 0 not), ``flag`` ("ok" or why the frame failed), head,
        tail and centroid positions (mm), ``length_mm``, ``tail_lateral_mm`` (in the frame
        moving with the robot), ``bend_rms_mm``.
    centerlines : pandas.DataFrame
        ``centerlines.csv`` (:data:`CENTERLINE_COLUMNS`): ``frame``, ``t_s``, ``i`` (0 at
        the head), ``x_mm``, ``y_mm`` for every frame with a centerline.
    warnings : tuple of str
        What looks wrong with the run (e.g. a tracked length far from the robot's).
    parameters : dict
        What ``run.json`` records as the run's parameters (calibration, options, robot,
        the tracker's ``tracking_info``, flag counts); its ``results`` are the summary row
        and ``warnings`` (a list).
    points_px : numpy.ndarray (T, n_points, 2)
        The centerlines head→tail in pixels (x = column, y = row, at pixel centres); NaN
        rows for frames without one.
    length_px : numpy.ndarray (T,)
        Centerline arc length per frame, pixels (NaN where none).
    recording : pathlib.Path or Recording
        What was tracked: the path, or the open :class:`~robotrack.readers.Recording` that
        was passed (re-read for the contact sheet and the overlay video).
    inputs : tuple of pathlib.Path
        The recording's path, then the background file if one was given.
    checksums : dict
        Input checksums (``"sha256:..."``) by ``os.fspath(path)``, computed while tracking.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from robotrack.backlit import track
    >>> from robotrack.synth import render_robot, write_synth
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> clip = render_robot(n_frames=40, fps=100.0, px_per_mm=6.0, width=280, height=130,
    ...                     f_hz=8.0, amplitude_mm=3.0, speed_mm_s=10.0, seed=5)
    >>> res = track(write_synth(clip, folder / "clip.avi"), px_per_mm=6.0, jobs=1)
    >>> res.frames.shape, res.centerlines.shape, res.warnings
    ((40, 13), (2000, 5), ())
    >>> res.save(folder / "out", figures=False) == folder / "out"
    True
    >>> sorted(p.name for p in (folder / "out").iterdir())
    ['centerlines.csv', 'frames.csv', 'run.json', 'summary.csv']
    """

    summary: pd.Series
    frames: pd.DataFrame
    centerlines: pd.DataFrame
    warnings: tuple[str, ...]
    parameters: dict[str, Any]
    points_px: np.ndarray
    length_px: np.ndarray
    recording: Path | Recording
    inputs: tuple[Path, ...]
    checksums: dict[str, str]

    @property
    def path(self) -> Path:
        """The recording's path."""
        return self.inputs[0]

    @property
    def n_tracked(self) -> int:
        """Frames whose centerline was measured (not interpolated)."""
        return int(self.summary["n_tracked"])

    @property
    def flags(self) -> tuple[str, ...]:
        """Per-frame flags: "ok", why the frame failed, or "interpolated:<why>"."""
        return tuple(self.frames["flag"])

    @property
    def points_mm(self) -> np.ndarray:
        """The centerlines head→tail, mm, (T, n_points, 2); NaN rows where none."""
        return self.points_px / float(self.summary["px_per_mm"])

    def save(
        self,
        out_dir: str | os.PathLike,
        *,
        figures: bool = True,
        figure_format: str | Sequence[str] = ("png",),
        overlay_video: bool = False,
    ) -> Path:
        """Write what ``robotrack track`` writes into ``out_dir`` (created).

        Parameters
        ----------
        out_dir : path-like
            Output folder: ``summary.csv``, ``frames.csv``, ``centerlines.csv``,
            ``run.json`` and ``figures/`` (:data:`FIGURE_NAMES`).
        figures : bool
            Write the figures (they re-read a dozen frames for the contact sheet).
        figure_format : str or sequence of str
            ``"png"``, ``"pdf"``, ``"svg"`` or several.
        overlay_video : bool
            Also write ``overlay.mp4`` (:meth:`write_overlay_video`).

        Returns
        -------
        pathlib.Path
            The output folder.

        Raises
        ------
        RobotrackError
            When no frame was tracked: after writing everything (``frames.csv`` says why
            every frame failed), as the command does.
        """
        from .. import report
        from ..plots._save import check_figure_formats

        formats = check_figure_formats(figure_format) if figures else ()
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        row = self.summary.to_dict()
        report.write_csv(pd.DataFrame([row]), out / "summary.csv", columns=SUMMARY_COLUMNS)
        report.write_csv(self.frames, out / "frames.csv", columns=FRAME_COLUMNS)
        report.write_csv(self.centerlines, out / "centerlines.csv",
                         columns=CENTERLINE_COLUMNS, decimals=CENTERLINE_DECIMALS)  # fmt: skip
        report.write_sidecar(out / "run.json", command="track", parameters=self.parameters,
                             inputs=self.inputs, results={**row, "warnings": list(self.warnings)},
                             checksums=self.checksums)  # fmt: skip
        if figures:
            self._save_figures(out / "figures", formats)
        if overlay_video:
            self.write_overlay_video(out / "overlay.mp4")
        if self.n_tracked == 0:
            flags = ", ".join(sorted(set(self.frames["flag"])))
            raise RobotrackError(
                f"no robot was tracked in any of the {len(self.frames)} frames "
                f"(flags: {flags}; see {out / 'frames.csv'})",
                path=self.path,
            )
        return out

    def write_overlay_video(self, path: str | os.PathLike) -> Path:
        """Write the recording with its tracking drawn on, as an MPEG-4 video (``mp4v``).

        Every frame (grey, as colour) with its centerline (yellow; orange where
        interpolated), the head marked (red disc), and the frame number and flag; at the
        run's frame rate, streamed frame by frame (memory does not grow with the run).

        Parameters
        ----------
        path : path-like
            The video file (``.mp4``), replaced atomically.

        Returns
        -------
        pathlib.Path
        """
        from .overlay import write_overlay

        with self._opened() as rec:
            return write_overlay(
                rec,
                self.points_px,
                self.flags,
                path,
                fps=float(self.summary["fps"]),
            )

    @contextlib.contextmanager
    def _opened(self) -> Iterator[Recording]:
        """The tracked recording, open: the one passed (if still open), else reopened."""
        rec = self.recording
        if isinstance(rec, Recording):
            try:
                rec[0]
            except RobotrackError:  # closed by its owner: reopen the same frames
                reopen, args = rec.__reduce__()
                rec = reopen(*args)
            else:
                yield rec
                return
        else:
            from ..readers import open_recording

            rec = open_recording(rec, fps=float(self.summary["fps"]))
        with rec:
            yield rec

    def _save_figures(self, folder: Path, formats: str | Sequence[str]) -> None:
        # (the backend is the caller's: the CLI's is Agg; a notebook's stays as it is, and
        # each figure is closed once written)
        import matplotlib.pyplot as plt

        from ..plots import track as tp
        from ..plots._save import save_figure
        from ..plots._style import PNG_DPI

        figs = tp.track_figures(
            self.centerlines, self.frames, self.summary, contact_sheet=self._contact_sheet()
        )
        for name, fig in figs.items():
            save_figure(
                fig, folder, name, formats=formats, dpi=150 if name == "contact_sheet" else PNG_DPI
            )
            plt.close(fig)

    def _contact_sheet(self) -> tuple[list[np.ndarray], list[np.ndarray | None], list[str]]:
        """12 evenly spaced frames cropped around the robot: tiles, centerlines, labels."""
        pts = self.points_px
        flags = self.flags
        n = len(pts)
        idx = np.unique(np.linspace(0, n - 1, min(12, n)).round().astype(int))
        valid = np.isfinite(pts).all(axis=(1, 2))
        with self._opened() as rec:
            h, w = rec.frame_shape
            size_w, size_h = _tile_size(pts, valid, self.length_px, w, h)
            tiles, cls, labels = [], [], []
            for i in idx:
                frame = np.asarray(rec[int(i)])
                if valid[i]:
                    cx, cy = np.mean(pts[i], axis=0)
                else:
                    cx, cy = (w - 1) / 2, (h - 1) / 2
                c0 = int(np.clip(round(cx - size_w / 2), 0, max(w - size_w, 0)))
                r0 = int(np.clip(round(cy - size_h / 2), 0, max(h - size_h, 0)))
                tile = np.zeros((size_h, size_w), np.float32)
                crop = frame[r0 : r0 + size_h, c0 : c0 + size_w]
                tile[: crop.shape[0], : crop.shape[1]] = crop
                tiles.append(tile)
                cls.append(pts[i] - [c0, r0] if valid[i] else None)
                labels.append(f"#{i} {flags[i]}")
        return tiles, cls, labels


def _tile_size(
    pts: np.ndarray, valid: np.ndarray, length_px: np.ndarray, w: int, h: int
) -> tuple[int, int]:
    """Contact-sheet tile (width, height), px: the robot's own extent plus a margin."""
    if not valid.any():
        return w, h
    allp = pts[valid].reshape(-1, 2)
    pad = 0.15 * max(np.ptp(allp[:, 0]), np.ptp(allp[:, 1]), 20.0)
    size_w = int(min(w, np.ptp(allp[:, 0]) + 2 * pad))
    size_h = int(min(h, np.ptp(allp[:, 1]) + 2 * pad))
    # each tile follows the robot, so it only needs the robot's own extent
    ext = max(float(np.nanmax(length_px)) if np.isfinite(length_px).any() else 0, 1)
    size_w = int(min(w, max(min(size_w, ext + 2 * pad), 16)))
    size_h = int(min(h, max(min(size_h, ext + 2 * pad), 16)))
    return size_w, size_h


# -- options ----------------------------------------------------------------------------


def _parse_px(px_per_mm: Any) -> float | str | None:
    """``px_per_mm`` checked: a positive number, "auto" or None."""
    if px_per_mm is None:
        return None
    if isinstance(px_per_mm, str):
        if px_per_mm.strip().lower() == "auto":
            return "auto"
        try:
            px_per_mm = float(px_per_mm)
        except ValueError:
            raise RobotrackError(
                f"--px-per-mm must be a positive number or 'auto', got {px_per_mm!r}"
            ) from None
    value = float(px_per_mm)
    if not (value > 0 and np.isfinite(value)):
        raise RobotrackError(f"px_per_mm must be positive, got {px_per_mm!r}")
    return value


def _available_cores() -> int:
    """Cores this process may run on (a cluster job's allocation, not the node's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _streams(jobs: int | None) -> int:
    """Parallel streams for ``jobs``: None or <= 0 → the available cores, at most 4."""
    if jobs is None or int(jobs) <= 0:
        return max(1, min(_available_cores(), MAX_AUTO_JOBS))
    return int(jobs)


@dataclass(frozen=True)
class _Options:
    """The options of one run, checked and completed from the configuration."""

    px: float | str | None
    fps: float | None
    cfg: Mapping[str, Any]
    n_points: int
    max_interp: int
    roi_margin: float
    head: str
    f_nominal: float | None
    n_background: int
    workers: int
    executor: str
    allow_border: bool


def _check_options(
    *, px_per_mm, fps, config, f_nominal, n_points, head, max_interpolated_frames,
    roi_margin_mm, n_background, jobs, executor, allow_border,
) -> _Options:  # fmt: skip
    from . import tracking as _tr

    cfg = resolve_config(config)
    tcfg, cam = cfg["tracking"], cfg["camera"]
    n_points = int(tcfg["n_points"] if n_points is None else n_points)
    max_interp = int(tcfg["max_interpolated_frames"] if max_interpolated_frames is None
                     else max_interpolated_frames)  # fmt: skip
    roi_margin = float(tcfg["roi_margin_mm"] if roi_margin_mm is None else roi_margin_mm)
    head = head or "auto"
    if head not in _tr.HEAD_HINTS:
        raise RobotrackError(f"head must be one of {', '.join(_tr.HEAD_HINTS)}, got {head!r}")
    if executor not in _tr.EXECUTORS:
        raise RobotrackError(
            f"executor must be one of {', '.join(_tr.EXECUTORS)}, got {executor!r}"
        )
    if n_points < 5:
        raise RobotrackError(f"n_points must be >= 5, got {n_points}")
    if max_interp < 0:
        raise RobotrackError(f"max_interpolated_frames must be >= 0, got {max_interp}")
    if not (roi_margin > 0 and math.isfinite(roi_margin)):
        raise RobotrackError(f"roi_margin_mm must be positive, got {roi_margin_mm!r}")
    n_bg = DEFAULT_N_BACKGROUND if n_background is None else int(n_background)
    if n_bg < 1:
        raise RobotrackError(f"n_background must be >= 1, got {n_background!r}")
    px = _parse_px(px_per_mm)
    if px is None:
        px = _parse_px(cam.get("px_per_mm"))
    if fps is not None and not (float(fps) > 0):
        raise RobotrackError(f"fps must be positive, got {fps}")
    return _Options(px=px, fps=None if fps is None else float(fps), cfg=cfg, n_points=n_points,
                    max_interp=max_interp, roi_margin=roi_margin, head=head,
                    f_nominal=f_nominal, n_background=n_bg, workers=_streams(jobs),
                    executor=str(executor), allow_border=bool(allow_border))  # fmt: skip


def _read_background(path: str | os.PathLike, shape: tuple[int, int]) -> np.ndarray:
    """A background image, or the per-pixel median of a background recording."""
    p = Path(path)
    if p.suffix.lower() in _IMAGE_EXT:
        import cv2

        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise RobotrackError("cannot read the background image", path=p)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        arr = img.astype(np.float32)
    else:
        from ..readers import open_recording

        with open_recording(p, fps=1.0) as rec:
            n = len(rec)
            idx = np.unique(np.linspace(0, n - 1, min(n, 25)).round().astype(int))
            stack = np.stack([np.asarray(rec[int(i)], np.float32) for i in idx])
        arr = np.median(stack, axis=0)
    if arr.shape != tuple(shape):
        raise RobotrackError(
            f"background is {arr.shape[1]}x{arr.shape[0]} px but the recording's frames are "
            f"{shape[1]}x{shape[0]} px",
            path=p,
        )
    if not np.all(np.isfinite(arr)) or float(arr.max()) <= 0:
        raise RobotrackError("background image is empty or invalid", path=p)
    return arr


# -- the stage --------------------------------------------------------------------------


def track(
    recording: str | os.PathLike | Recording,
    *,
    px_per_mm: float | str | None = None,
    fps: float | None = None,
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    background: str | os.PathLike | None = None,
    f_nominal: float | None = None,
    n_points: int | None = None,
    head: str = "auto",
    max_interpolated_frames: int | None = None,
    roi_margin_mm: float | None = None,
    n_background: int | None = None,
    jobs: int | None = None,
    executor: str = "auto",
    allow_border: bool = False,
) -> TrackResult:
    """Track the robot in a back-lit recording: its centerlines and the run's kinematics.

    Parameters
    ----------
    recording : path-like or Recording
        Any format :func:`robotrack.open` reads, or a recording it opened (left open).
    px_per_mm : float or "auto", optional
        Image scale, pixels per mm. ``None``: the config's ``[camera] px_per_mm``;
        ``"auto"``: from the robot's length (``[robot] length_mm``) and the median tracked
        centerline length.
    fps : float, optional
        Frame rate, frames per second. ``None``: the config's ``[camera] fps``, else the
        file's.
    config : path, mapping or None
        A configuration file, an already loaded configuration, or the default.
    background : path, optional
        A background image (.png/.jpg/.bmp) or a recording of the bare back-light (its
        per-pixel median is used); estimated from the recording when omitted.
    f_nominal : float, optional
        Nominal drive frequency, Hz; ``f_check`` compares the measured f with it.
    n_points : int, optional
        Centerline points, head to tail (>= 5; default: the config's, 50).
    head : {"auto", "left", "right", "up", "down"}
        The head end: "auto" = the wider, darker end (magnet) when the ends clearly
        differ, else the end leading the motion; or the end nearer that side of the image.
    max_interpolated_frames : int, optional
        Longest gap of failed frames filled by interpolation, frames (default: config's).
    roi_margin_mm : float, optional
        Margin of the search window around the previous silhouette, mm (default: config's).
    n_background : int, optional
        Frames in the background subsample (default 41).
    jobs : int, optional
        Parallel streams tracking chunks (of at least 150 frames) of the recording; None or
        0: one per available core, at most 4; 1: a single streaming pass. The tables agree
        whatever the number, to rounding: a frame just after a chunk's start is measured in
        another window, which changes the last digits (~1e-13 mm).
    executor : {"auto", "process", "thread"}
        What the parallel streams are (:func:`robotrack.backlit.tracking.track`).
    allow_border : bool
        Measure frames whose silhouette touches the frame's edge (still flagged
        ``touches_border``); by default they are failures.

    Returns
    -------
    TrackResult
        The tables (``summary``, ``frames``, ``centerlines``), ``warnings`` and
        ``parameters``; ``save(out_dir)`` writes them. A run where no frame was tracked is
        returned too (every frame flagged); its ``save`` raises after writing.

    Raises
    ------
    RobotrackError
        A bad option, missing calibration (scale or frame rate), an unreadable recording
        or background, or ``px_per_mm="auto"`` with no robot in the sampled frames.

    Examples
    --------
    A synthetic run (:mod:`robotrack.synth`, with its ground truth) tracked from its file:

    >>> import tempfile, pathlib
    >>> from robotrack.backlit import track
    >>> from robotrack.synth import render_robot, write_synth
    >>> clip = render_robot(n_frames=40, fps=100.0, px_per_mm=6.0, width=280, height=130,
    ...                     f_hz=8.0, amplitude_mm=3.0, speed_mm_s=10.0, seed=5)
    >>> path = write_synth(clip, pathlib.Path(tempfile.mkdtemp()) / "clip.avi")
    >>> res = track(path, px_per_mm=6.0, f_nominal=8.0, jobs=1)
    >>> int(res.summary["n_tracked"]), round(float(res.summary["f_Hz"]), 1)
    (40, 8.0)
    >>> res.summary["f_check"], res.summary["head_rule"]
    ('ok', 'magnet')
    >>> abs(res.summary["A_r_mm"] / clip.truth["metrics"]["A_r_mm"] - 1) < 0.02
    True
    """
    opts = _check_options(
        px_per_mm=px_per_mm, fps=fps, config=config, f_nominal=f_nominal, n_points=n_points,
        head=head, max_interpolated_frames=max_interpolated_frames,
        roi_margin_mm=roi_margin_mm, n_background=n_background, jobs=jobs, executor=executor,
        allow_border=allow_border,
    )  # fmt: skip
    from ..readers.checksum import checksum

    path = recording.path if isinstance(recording, Recording) else Path(recording)
    # the input's checksum (run.json) is computed in a thread while the frames are tracked:
    # hashing releases the GIL and mostly uses a core that the serial parts leave idle
    with ThreadPoolExecutor(max_workers=1) as hasher:
        digest = hasher.submit(checksum, path)
        try:
            with _opened(recording) as rec:
                parts = _track_recording(rec, path, opts, background)
            checksums = {os.fspath(path): digest.result()}
        finally:
            digest.cancel()
    inputs = (path,) + ((Path(background),) if background is not None else ())
    return _result(parts, opts, background, recording, inputs, checksums)


@contextlib.contextmanager
def _opened(recording: str | os.PathLike | Recording) -> Iterator[Recording]:
    """The recording, open for the pass: the caller's (left open) or opened here."""
    if isinstance(recording, Recording):
        yield recording
        return
    from ..readers import open_recording

    with open_recording(recording) as rec:
        yield rec


def _track_recording(rec: Recording, path: Path, opts: _Options, background) -> dict[str, Any]:
    """Calibration checked, the per-frame pass, the kinematics: the run's parts."""
    from . import tracking as _tr
    from .kinematics import frame_table, run_kinematics

    robot, cam = opts.cfg["robot"], opts.cfg["camera"]
    rate = opts.fps if opts.fps is not None else cam.get("fps")
    rate = rate if rate is not None else rec.fps
    _check_calibration(opts.px, rate, path)
    rate = float(rate)
    n_frames = len(rec)
    bgd = _read_background(background, tuple(rec.frame_shape)) if background is not None else None
    length_mm = float(robot["length_mm"])
    if opts.px == "auto":
        try:
            px_track = _tr.estimate_scale(rec, length_mm=length_mm, background=bgd)
        except ValueError:
            raise RobotrackError(
                "--px-per-mm auto: the robot was not found in the sampled frames", path=path
            ) from None
    else:
        px_track = float(opts.px)
    try:
        res = _tr.track(
            rec, px_per_mm=px_track, body_diameter_mm=float(robot["body_diameter_mm"]),
            length_mm=length_mm,
            head_diameter_mm=max(float(robot["magnet_diameter_mm"]),
                                 float(robot["neck_diameter_mm"])),
            n_points=opts.n_points, max_interpolated_frames=opts.max_interp,
            roi_margin_mm=opts.roi_margin, background=bgd, head=opts.head,
            n_background=opts.n_background, workers=opts.workers,
            allow_border=opts.allow_border, executor=opts.executor,
        )  # fmt: skip
    except ValueError as exc:
        raise RobotrackError(str(exc), path=path) from None
    scale = px_track
    if opts.px == "auto" and np.isfinite(res.info["median_length_px"]):
        scale = float(res.info["median_length_px"]) / length_mm
    t_s = np.arange(n_frames) / rate
    pts_mm = res.points_px / scale
    summ, per_frame = run_kinematics(pts_mm, t_s, fps=rate, f_nominal=opts.f_nominal)
    frames_df = frame_table(pts_mm, t_s, res.tracked, res.flags, per_frame)
    return {"res": res, "rate": rate, "scale": scale, "t_s": t_s, "pts_mm": pts_mm,
            "summ": summ, "frames": frames_df}  # fmt: skip


def _check_calibration(px: float | str | None, rate: float | None, path: Path) -> None:
    missing = []
    if px is None:
        missing.append(
            "the image scale (pass --px-per-mm K or --px-per-mm auto, or set "
            "[camera] px_per_mm in the config)"
        )
    if rate is None:
        missing.append("the frame rate (the file has none: pass --fps F or set [camera] fps)")
    if missing:
        raise RobotrackError("missing calibration: " + "; ".join(missing), path=path)


def length_warning(
    length_px: np.ndarray, tracked: np.ndarray, px_per_mm: float, robot_length_mm: float
) -> str | None:
    """The warning for a median tracked body length far from the configured robot's.

    Parameters
    ----------
    length_px : ndarray (T,)
        Centerline arc length per frame, pixels.
    tracked : ndarray of bool (T,)
        Frames measured (the others are not counted).
    px_per_mm : float
        The scale used, pixels per mm.
    robot_length_mm : float
        The configured robot's length (``[robot] length_mm``), mm.

    Returns
    -------
    str or None
        The warning, or None when the median is within :data:`LENGTH_WARNING_FRACTION`
        of the robot's length (or nothing was tracked).
    """
    ok = np.asarray(tracked, bool) & np.isfinite(length_px)
    if not ok.any() or not robot_length_mm > 0:
        return None
    tracked_mm = float(np.median(length_px[ok])) / float(px_per_mm)
    off = tracked_mm / float(robot_length_mm) - 1.0
    if abs(off) <= LENGTH_WARNING_FRACTION:
        return None
    return (
        f"the tracked body is {tracked_mm:.1f} mm long, the configured robot "
        f"{robot_length_mm:g} mm ({100 * off:+.0f} %): check --px-per-mm "
        "(or use --px-per-mm auto)"
    )


def _result(parts, opts: _Options, background, recording, inputs, checksums) -> TrackResult:
    """The result of a run from its parts: the summary row, warnings and parameters."""
    res, summ, frames_df, scale = parts["res"], parts["summ"], parts["frames"], parts["scale"]
    robot = opts.cfg["robot"]
    warnings = tuple(
        w
        for w in (length_warning(res.length_px, res.tracked, scale, float(robot["length_mm"])),)
        if w
    )
    row = {
        "n_frames": len(frames_df),
        "n_tracked": int(res.tracked.sum()),
        "fps": parts["rate"],
        "px_per_mm": scale,
        **{k: summ[k] for k in SUMMARY_COLUMNS if k in summ},
        "n_interpolated": int(res.info["n_interpolated"]),
        "head_rule": res.info["head_rule"],
        "warning": "; ".join(warnings),
    }
    params = {
        "px_per_mm": scale,
        "px_per_mm_source": "auto" if opts.px == "auto" else "given",
        "fps": parts["rate"],
        "n_points": opts.n_points,
        "max_interpolated_frames": opts.max_interp,
        "roi_margin_mm": opts.roi_margin,
        "head": opts.head,
        "f_nominal": opts.f_nominal,
        "workers": opts.workers,
        "executor": opts.executor,
        "allow_border": opts.allow_border,
        "background": None if background is None else os.fspath(background),
        "robot": dict(robot),
        "tracking_info": res.info,
        "flag_counts": frames_df["flag"].value_counts().to_dict(),
    }
    return TrackResult(
        summary=pd.Series({k: row[k] for k in SUMMARY_COLUMNS}, dtype=object),
        frames=frames_df,
        centerlines=_centerline_table(parts["pts_mm"], parts["t_s"]),
        warnings=warnings,
        parameters=params,
        points_px=res.points_px,
        length_px=res.length_px,
        recording=recording if isinstance(recording, Recording) else Path(recording),
        inputs=inputs,
        checksums=checksums,
    )


def _centerline_table(pts_mm: np.ndarray, t_s: np.ndarray) -> pd.DataFrame:
    ok = np.flatnonzero(np.isfinite(pts_mm).all(axis=(1, 2)))
    n = pts_mm.shape[1]
    return pd.DataFrame(
        {
            "frame": np.repeat(ok, n),
            "t_s": np.repeat(t_s[ok], n),
            "i": np.tile(np.arange(n), ok.size),
            "x_mm": pts_mm[ok, :, 0].ravel(),
            "y_mm": pts_mm[ok, :, 1].ravel(),
        }
    )
