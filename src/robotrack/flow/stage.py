"""The flow stage: a laser-sheet recording -> tracks, velocities, flow map and temperature.

:func:`measure_flow` streams the frames: each is segmented (a pool of threads), its grains
are linked to the previous frame's (:class:`robotrack.flow.linking.GrainLinker`) and the
tracks and links are spooled to a temporary file; only per-frame rows (the robot's head)
and fixed-size accumulators (the time-averaged image, the robot's silhouette, a histogram
of radii and of track lengths) are kept. The flow map is then built from the spooled links
(:mod:`robotrack.flow.maps`). ``FlowResult.save`` writes what ``robotrack flow`` writes.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..config import resolve_config
from ..errors import RobotrackError
from . import _detect as D
from . import maps as M
from ._spool import Spool, TempFolder
from .linking import LINK_METHODS, TrackStream
from .result import FlowResult

__all__ = ["FLUIDISED_MM_S", "MIN_LINKED_FRACTION", "MIN_SAMPLES", "measure_flow"]

#: Default threshold of the fluidised area: a cell is fluidised when its grains' mean
#: speed in the lab, or their fluctuation ``sqrt(T)``, is at least this (mm/s; one grain
#: diameter a second, a settled bed's cells measure under 0.3 mm/s on the renders).
FLUIDISED_MM_S = 1.0
#: Cells with fewer velocity samples are left out of the summary, the fluidised area and
#: the figures (they keep their row in the map).
MIN_SAMPLES = 20
#: Fraction of the detections linked below which the stage warns that links are unreliable.
MIN_LINKED_FRACTION = 0.8
#: Co-moving map window around the head, mm: ahead, behind beyond the robot's length, across.
_AHEAD_MM, _BEHIND_MM, _ACROSS_MM = 12.0, 16.0, 16.0
#: Bins of the radii's histogram, mm.
_R_BIN_MM = 0.001


def _open(recording: Any, fps: float | None):
    """Frames with ``len``, their fps (None when unknown) and their path (or None)."""
    if isinstance(recording, str | os.PathLike):
        from ..readers import open_recording

        rec = open_recording(recording, fps=fps)
        return rec, (fps or rec.fps), Path(recording), rec.close
    fr = getattr(recording, "fps", None)
    return recording, (fps or fr), getattr(recording, "path", None), None


def _read_track(follow_track: str | os.PathLike) -> tuple[pd.DataFrame, Path]:
    """A back-lit track: ``frames.csv`` or the folder holding it."""
    path = Path(follow_track)
    if path.is_dir():
        path = path / "frames.csv"
    try:
        track = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise RobotrackError(f"cannot read the track ({exc})", path=path) from None
    need = {"frame", "head_x_mm", "head_y_mm", "tail_x_mm", "tail_y_mm"}
    if not need <= set(track.columns):
        missing = ", ".join(sorted(need - set(track.columns)))
        raise RobotrackError(f"the track lacks columns {missing}", path=path)
    return track, path


def _track_heads(track: pd.DataFrame, n_frames: int, shape, ppm: float, path) -> np.ndarray:
    """Head (x, y mm) and heading (rad) per frame from a back-lit track; checked against
    the recording (its frames covered, its heads inside the field of view)."""
    from ..grains import robot_from_track

    heads = np.full((n_frames, 3), np.nan)
    for i in range(n_frames):
        rob = robot_from_track(track, i)
        if rob is not None:
            heads[i] = (*rob.head_mm, rob.heading_rad)
    found = np.isfinite(heads[:, 0])
    if found.mean() < 0.5:
        raise RobotrackError(
            f"the track does not match the recording: it gives the head in {int(found.sum())} "
            f"of the recording's {n_frames} frames (frames 0..{n_frames - 1})",
            path=path,
        )
    h, w = shape
    lo = -0.5 / ppm
    inside = (
        (heads[found, 0] >= lo)
        & (heads[found, 0] <= (w - 0.5) / ppm)
        & (heads[found, 1] >= lo)
        & (heads[found, 1] <= (h - 0.5) / ppm)
    )
    if inside.mean() < 0.5:
        raise RobotrackError(
            f"the track does not match the recording: its head is outside the frame "
            f"(x {lo:g}..{(w - 0.5) / ppm:g} mm, y {lo:g}..{(h - 0.5) / ppm:g} mm at "
            f"{ppm:g} px/mm) in {int((~inside).sum())} of {int(found.sum())} frames",
            path=path,
        )
    return heads


def _check_roi(roi_box, shape, ppm: float, path) -> None:
    """The ROI (x0, y0, x1, y1 mm, sorted) must lie in the frame, as the grains stage's box."""
    h, w = shape
    lo, tol = -0.5 / ppm, 1e-6
    x0, y0, x1, y1 = roi_box
    if x0 < lo - tol or y0 < lo - tol or x1 > (w - 0.5) / ppm + tol or y1 > (h - 0.5) / ppm + tol:
        raise RobotrackError(
            f"--roi {x0:g} {y0:g} {x1:g} {y1:g} mm is outside the frame (x {lo:g}.."
            f"{(w - 0.5) / ppm:g} mm, y {lo:g}..{(h - 0.5) / ppm:g} mm at {ppm:g} px/mm)",
            path=path,
        )


def _check_options(*, px_per_mm, roi, follow, follow_track, cell_mm, max_step_mm, method, jobs,
                   fluidised_mm_s, min_samples, cfg) -> tuple[float, int]:  # fmt: skip
    if px_per_mm is None:
        px_per_mm = cfg.get("camera", {}).get("px_per_mm")
    if px_per_mm is None or not (math.isfinite(float(px_per_mm)) and float(px_per_mm) > 0):
        raise RobotrackError("the image scale is missing: give --px-per-mm (or camera.px_per_mm)")
    if follow and follow_track is not None:
        raise RobotrackError("give either --follow or --follow-track, not both")
    if roi is not None and (len(roi) != 4 or roi[0] == roi[2] or roi[1] == roi[3]):
        raise RobotrackError("--roi needs X0 Y0 X1 Y1 (mm) of a box with an area")
    for name, v in (("--cell-mm", cell_mm), ("--max-step-mm", max_step_mm)):
        if v is not None and not (math.isfinite(float(v)) and float(v) > 0):
            raise RobotrackError(f"{name} must be > 0, got {v}")
    if not fluidised_mm_s > 0:
        raise RobotrackError(f"the fluidised threshold must be > 0 mm/s, got {fluidised_mm_s}")
    if int(min_samples) < 1:
        raise RobotrackError(f"min_samples must be >= 1, got {min_samples}")
    if method not in LINK_METHODS:
        raise RobotrackError(
            f"unknown linking method {method!r} (choose from {', '.join(LINK_METHODS)})"
        )
    if jobs is None:
        from ..grains._parallel import available_cores

        jobs = available_cores()
    if isinstance(jobs, bool) or not isinstance(jobs, int | np.integer) or int(jobs) < 1:
        raise RobotrackError(f"--jobs must be >= 1, got {jobs}")
    return float(px_per_mm), int(jobs or 1)


class _Run:
    """Pass 1's state: the spools, linking, and the fixed-size accumulators."""

    def __init__(self, folder: str, n_frames: int, *, method: str, max_step_mm, r_max_mm):
        self.tracks = Spool(folder, "tracks.f8", M.TRACK_SPOOL_COLUMNS)
        self.links = Spool(folder, "links.f8", M.LINK_COLUMNS)
        self.method = method
        self.max_step_mm = max_step_mm
        self.stream: TrackStream | None = None
        self.heads = np.full((n_frames, 3), np.nan)
        self.r_hist = np.zeros(int(r_max_mm / _R_BIN_MM) + 2, np.int64)
        self.len_hist = np.zeros(n_frames + 1, np.int64)
        self.lengths = np.zeros(0, np.int64)
        self.prev_xy = np.zeros((0, 2))
        self.prev_r = np.zeros(0)
        self.n_det = 0
        self.occ = None  # the robot's silhouette, head-relative, lab-oriented (frames)
        self.bg = self.bg_n = None

    def link(self, i: int, xy: np.ndarray, r: np.ndarray) -> None:
        if self.stream is None and len(r):
            if self.max_step_mm is None:
                self.max_step_mm = float(np.median(r))
            self.stream = TrackStream(self.method, max_step_mm=self.max_step_mm)
        if self.stream is None:
            pid, prev = np.zeros(0, np.int64), np.zeros(0, np.int64)
        else:
            pid, prev = self.stream.add(xy, r)
        self.tracks.append(np.column_stack([np.full(len(r), float(i)), pid, xy, r]))
        m = prev >= 0
        if i:
            a = self.prev_xy[prev[m]]
            rows = [np.full(int(m.sum()), i - 1.0), pid[m], 0.5 * (a + xy[m]), xy[m] - a]
            rows.append(
                np.abs(r[m] - self.prev_r[prev[m]]) / np.maximum(r[m], self.prev_r[prev[m]])
            )
            self.links.append(np.column_stack(rows))
        lengths = np.ones(len(r), np.int64)
        lengths[m] = self.lengths[prev[m]] + 1
        ended = np.ones(len(self.lengths), bool)
        ended[prev[m]] = False
        np.add.at(self.len_hist, self.lengths[ended], 1)
        self.lengths, self.prev_xy, self.prev_r = lengths, xy, r
        np.add.at(self.r_hist, np.minimum(r / _R_BIN_MM, len(self.r_hist) - 1).astype(int), 1)
        self.n_det += len(r)

    def finish(self) -> None:
        np.add.at(self.len_hist, self.lengths, 1)
        self.lengths = np.zeros(0, np.int64)
        self.tracks.close()
        self.links.close()

    def median_radius_mm(self) -> float:
        c = np.cumsum(self.r_hist)
        return (int(np.searchsorted(c, 0.5 * c[-1])) + 0.5) * _R_BIN_MM if c[-1] else math.nan


def _window(cfg) -> tuple[float, float, float, float]:
    length = float(cfg["robot"]["length_mm"])
    return -(length + _BEHIND_MM), -_ACROSS_MM, _AHEAD_MM, _ACROSS_MM


def _accumulate_images(
    run: _Run, det: D.Detected, small_ppm: float, reach_mm: float, comoving: bool
) -> None:
    """The time-averaged image (lab, or head-relative when following) and the robot's
    silhouette samples (head-relative, lab-oriented), fixed-size."""
    if comoving and det.head is not None:
        size = int(round(2 * reach_mm * small_ppm)) + 1
        if run.bg is None or run.bg.shape != (size, size):
            run.bg, run.bg_n = np.zeros((size, size)), np.zeros((size, size))
        if det.small is not None:
            c = size // 2
            ox = int(round(c - det.head[0] * small_ppm))
            oy = int(round(c - det.head[1] * small_ppm))
            h, w = det.small.shape
            ys, xs = slice(max(0, oy), min(size, oy + h)), slice(max(0, ox), min(size, ox + w))
            src = det.small[ys.start - oy : ys.stop - oy, xs.start - ox : xs.stop - ox]
            run.bg[ys, xs] += src
            run.bg_n[ys, xs] += 1
        if det.robot_xy is not None and len(det.robot_xy):
            nb = int(round(2 * reach_mm / D.OCCUPANCY_BIN_MM)) + 1
            if run.occ is None:
                run.occ = np.zeros((nb, nb))
            k = np.floor(det.robot_xy / D.OCCUPANCY_BIN_MM + nb / 2).astype(int)
            k = k[(k >= 0).all(axis=1) & (k < nb).all(axis=1)]
            np.add.at(run.occ, (k[:, 1], k[:, 0]), 1.0)
    elif det.small is not None and not comoving:
        if run.bg is None:
            run.bg, run.bg_n = np.zeros(det.small.shape), np.zeros(det.small.shape)
        run.bg += det.small
        run.bg_n += 1


def _robot_frames(run: _Run, grid: M.Grid, mframe: M.MapFrame, reach_mm: float, ppm: float):
    """Frames the robot covered each map cell (mean over 4 x 4 points of the cell)."""
    if run.occ is None:
        return None
    step_mm = max(1, int(round(D.OCCUPANCY_BIN_MM * ppm))) / ppm
    scale = (step_mm / D.OCCUPANCY_BIN_MM) ** 2  # area of a sample over a bin's
    xc, yc = grid.centres()
    sub = (np.arange(4) + 0.5) / 4 - 0.5
    total = np.zeros(grid.size)
    nb = run.occ.shape[0]
    c, s = math.cos(mframe.heading_rad), math.sin(mframe.heading_rad)
    for dx in sub:
        for dy in sub:
            xi, eta = xc + dx * grid.cell, yc + dy * grid.cell
            lx, ly = c * xi - s * eta, s * xi + c * eta
            kx = np.floor(lx / D.OCCUPANCY_BIN_MM + nb / 2).astype(int)
            ky = np.floor(ly / D.OCCUPANCY_BIN_MM + nb / 2).astype(int)
            ok = (kx >= 0) & (kx < nb) & (ky >= 0) & (ky < nb)
            total[ok] += run.occ[ky[ok], kx[ok]] * scale
    return total / 16.0


def _background(run: _Run, mframe: M.MapFrame, grid: M.Grid, small_ppm: float, reach_mm: float):
    """The time-averaged image over the map's extent, and that extent (x0, x1, y0, y1)."""
    import cv2

    if run.bg is None:
        return None, (0.0, 1.0, 1.0, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        img = (run.bg / run.bg_n).astype(np.float32)
    x0, y0 = grid.x0, grid.y0
    x1, y1 = x0 + grid.nx * grid.cell, y0 + grid.ny * grid.cell
    if not mframe.comoving:
        ext = (-0.5 / small_ppm, (img.shape[1] - 0.5) / small_ppm)
        return img, (*ext, (img.shape[0] - 0.5) / small_ppm, -0.5 / small_ppm)
    w, h = int(round((x1 - x0) * small_ppm)), int(round((y1 - y0) * small_ppm))
    xi = x0 + (np.arange(w) + 0.5) / small_ppm
    eta = y0 + (np.arange(h) + 0.5) / small_ppm
    gx, gy = np.meshgrid(xi, eta)
    c, s = math.cos(mframe.heading_rad), math.sin(mframe.heading_rad)
    centre = img.shape[0] // 2
    mx = ((c * gx - s * gy) * small_ppm + centre).astype(np.float32)
    my = ((s * gx + c * gy) * small_ppm + centre).astype(np.float32)
    out = cv2.remap(np.nan_to_num(img), mx, my, cv2.INTER_LINEAR, borderValue=0.0)
    return out, (x0, x1, y1, y0)


def _reference_density(reference, *, ppm, seg_kw, inset_mm, jobs) -> float:
    """Detections per mm^2 in a recording of the settled bed (inset whole frame)."""
    frames, _, path, close = _open(reference, None)
    n = area = 0.0
    try:
        for det in D.detect_stream(frames, ppm=ppm, seg_kw=seg_kw, jobs=jobs, path=path):
            h, w = det.shape
            x0, y0 = -0.5 / ppm + inset_mm, -0.5 / ppm + inset_mm
            x1, y1 = (w - 0.5) / ppm - inset_mm, (h - 0.5) / ppm - inset_mm
            if x1 <= x0 or y1 <= y0:
                raise RobotrackError("the reference frames are too small", path=path)
            x, y = det.xy[:, 0], det.xy[:, 1]
            n += float(((x >= x0) & (x < x1) & (y >= y0) & (y < y1)).sum())
            area += (x1 - x0) * (y1 - y0)
    finally:
        if close is not None:
            close()
    if n == 0:
        raise RobotrackError("no grains found in the reference recording", path=path)
    return n / area


#: A head found in the laser frames farther than this from the straight line fitted through
#: the others (mm), or than 4 times their median distance, is not taken (a void of the bed
#: joined to the silhouette moves the head found; the co-moving map would be smeared).
_HEAD_OUTLIER_MM = 1.5


def _clean_heads(heads: np.ndarray, fps: float) -> np.ndarray:
    """The heads found, less those off the straight line of the others (refitted twice)."""
    out = heads.copy()
    for _ in range(3):
        ok = np.isfinite(out[:, 0])
        if ok.sum() < 4:
            return out
        t = np.flatnonzero(ok) / fps
        fx = np.polyval(np.polyfit(t, out[ok, 0], 1), t)
        fy = np.polyval(np.polyfit(t, out[ok, 1], 1), t)
        d = np.hypot(out[ok, 0] - fx, out[ok, 1] - fy)
        bad = d > max(_HEAD_OUTLIER_MM, 4.0 * float(np.median(d)))
        if not bad.any():
            break
        out[np.flatnonzero(ok)[bad]] = np.nan
    return out


#: Half width of the window the head's path is smoothed over (a local straight line), s:
#: the co-moving frame follows the robot's mean motion, not the stroke's oscillation of the
#: head (1.5 periods at 6 Hz) nor the detection's noise.
PATH_HALF_WINDOW_S = 0.25


def _smooth_path(heads: np.ndarray, fps: float) -> np.ndarray:
    """The heads' path (x, y mm per frame) smoothed by a local least-squares line over
    +-:data:`PATH_HALF_WINDOW_S` (at least 2 frames); NaN where fewer than 3 heads."""
    w = max(2, int(round(PATH_HALF_WINDOW_S * fps)))
    ok = np.isfinite(heads[:, 0]).astype(float)
    n = len(heads)
    t = np.arange(n, dtype=float)
    lo, hi = np.clip(np.arange(n) - w, 0, n), np.clip(np.arange(n) + w + 1, 0, n)

    def win(v):  # sums over each frame's window
        c = np.concatenate([[0.0], np.cumsum(v)])
        return c[hi] - c[lo]

    s0, s1, s2 = win(ok), win(ok * t), win(ok * t * t)
    out = np.full((len(heads), 2), np.nan)
    den = s0 * s2 - s1 * s1
    good = (s0 >= 3) & (den > 0)
    for c in range(2):
        x = np.where(ok > 0, heads[:, c], 0.0)
        sx, stx = win(x), win(x * t)
        with np.errstate(invalid="ignore", divide="ignore"):
            slope = (s0 * stx - s1 * sx) / den
            out[:, c] = np.where(good, (sx - slope * s1) / s0 + slope * t, np.nan)
    return out


def _robot_motion(heads: np.ndarray, fps: float) -> tuple[float, tuple[float, float]]:
    """Mean heading (rad) and mean velocity (mm/s, least squares) of the heads found."""
    ok = np.isfinite(heads[:, 0])
    ang = math.atan2(float(np.mean(np.sin(heads[ok, 2]))), float(np.mean(np.cos(heads[ok, 2]))))
    t = np.flatnonzero(ok) / fps
    if ok.sum() < 2:
        return ang, (0.0, 0.0)
    vx = float(np.polyfit(t, heads[ok, 0], 1)[0])
    vy = float(np.polyfit(t, heads[ok, 1], 1)[0])
    return ang, (vx, vy)


def measure_flow(
    recording: Any,
    *,
    px_per_mm: float | None,
    fps: float | None = None,
    roi: Sequence[float] | None = None,
    follow: bool = False,
    follow_track: str | os.PathLike | None = None,
    cell_mm: float | None = None,
    max_step_mm: float | None = None,
    config: Any = None,
    jobs: int | None = None,
    reference: str | os.PathLike | Any | None = None,
    invert: bool = False,
    method: str = "predictive",
    fluidised_mm_s: float = FLUIDISED_MM_S,
    min_samples: int = MIN_SAMPLES,
) -> FlowResult:
    """Link the grains of a laser-sheet recording and map the medium's flow.

    Parameters
    ----------
    recording : path-like or sequence of 2-D arrays
        The laser-sheet recording (any format :func:`robotrack.open` reads), or frames
        (an array, a list; ``fps`` then needed).
    px_per_mm : float or None
        Image scale, pixels per mm (None: ``camera.px_per_mm`` from the config).
    fps : float, optional
        Frame rate, Hz (default: the file's, else ``camera.fps``).
    roi : (x0, y0, x1, y1), optional
        The part of the image analysed, mm (grains whose centre is outside are dropped).
    follow : bool
        Map the flow in the robot's co-moving frame, the robot found in the laser frames
        (its dark silhouette, as ``robotrack grains`` finds it).
    follow_track : path-like, optional
        The same, with the head and heading from a back-lit track of the same run
        (``robotrack track``'s output folder, or its ``frames.csv``).
    cell_mm : float, optional
        Side of the map's square cells, mm (default: four median section radii, to 0.1 mm).
    max_step_mm : float, optional
        Largest distance between a grain's predicted and detected positions from one
        frame to the next, mm (default: the first frame's median section radius).
    config : dict or path-like, optional
        Loaded configuration or a TOML file (default: the packaged one).
    jobs : int, optional
        Frames segmented at once by a pool of threads (None: the available cores).
    reference : path-like or frames, optional
        A recording of the settled bed: ``phi_over_phi_o`` of each cell is its number
        density over the reference's.
    invert : bool
        Dark grains on a bright field.
    method : {"predictive", "trackpy"}
        The linker (:func:`robotrack.flow.link_grains`).
    fluidised_mm_s : float
        Threshold of the fluidised area: cells whose lab-frame mean speed or ``sqrt(T)``
        reaches it, mm/s.
    min_samples : int
        Cells with fewer velocity samples are left out of the summary and figures.

    Returns
    -------
    FlowResult
        ``tracks``, ``velocities``, ``flow_map``, ``summary``; ``save(out_dir)``.

    Raises
    ------
    RobotrackError
        No frames or a single frame, no grains, no grain linked between frames (they move
        more than ``max_step_mm`` a frame), a track that does not match the recording,
        frames of different sizes, a bad option.
    """
    from ..grains._parallel import _reuse_freed_memory

    cfg = resolve_config(config)
    _reuse_freed_memory()  # the grains stage's allocator setting: frame buffers reused
    ppm, jobs = _check_options(
        px_per_mm=px_per_mm, roi=roi, follow=follow, follow_track=follow_track, cell_mm=cell_mm,
        max_step_mm=max_step_mm, method=method, jobs=jobs, fluidised_mm_s=fluidised_mm_s,
        min_samples=min_samples, cfg=cfg,
    )  # fmt: skip
    track = track_path = None
    if follow_track is not None:
        track, track_path = _read_track(follow_track)
    rmin, rmax = D.detection_radii_mm(cfg)
    seg_kw = {"min_radius_mm": rmin, "max_radius_mm": rmax, "invert": bool(invert)}
    roi_box = None
    if roi is not None:
        x0, y0, x1, y1 = (float(v) for v in roi)
        roi_box = (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
    reach = float(cfg["robot"]["length_mm"]) + _BEHIND_MM + 4.0
    small_ppm = D.small_scale(ppm)
    tmp = TempFolder()
    t_start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        stack.callback(lambda: None if getattr(tmp, "keep", False) else tmp.cleanup())
        frames, fps_used, rec_path, close = _open(recording, fps)
        if close is not None:
            stack.callback(close)
        n_frames = len(frames)
        if n_frames == 0:
            raise RobotrackError("the recording has no frames", path=rec_path)
        if n_frames == 1:
            raise RobotrackError(
                "the recording has a single frame: the flow needs two or more", path=rec_path
            )
        if fps_used is None:
            fps_used = cfg.get("camera", {}).get("fps")
        if fps_used is None:
            raise RobotrackError("the frame rate is unknown: give --fps", path=rec_path)
        fps_used = float(fps_used)
        comoving = bool(follow) or track is not None
        run = _Run(tmp.path, n_frames, method=method, max_step_mm=max_step_mm, r_max_mm=rmax)
        stack.callback(run.tracks.close)
        stack.callback(run.links.close)
        shape = None
        stream = D.detect_stream(
            frames,
            ppm=ppm,
            seg_kw=seg_kw,
            roi=roi_box,
            robot_kw=D.robot_options(cfg) if follow else None,
            small_ppm=small_ppm,
            jobs=jobs,
            path=rec_path,
        )
        for det in stream:
            i = det.index
            if shape is None:
                shape = det.shape
                if roi_box is not None:
                    _check_roi(roi_box, shape, ppm, rec_path)
                if track is not None:
                    run.heads = _track_heads(track, n_frames, shape, ppm, track_path)
            if det.head is not None:
                run.heads[i] = det.head
            elif track is not None and np.isfinite(run.heads[i, 0]):
                det.head = tuple(run.heads[i])
            _accumulate_images(run, det, small_ppm, reach, comoving)
            run.link(i, det.xy, det.r)
        run.finish()
        t_pass1 = time.perf_counter()
        result = _build(
        run, cfg, tmp, ppm=ppm, fps=fps_used, shape=shape, roi_box=roi_box,
        comoving=comoving, from_track=track is not None, cell_mm=cell_mm, reference=reference,
        seg_kw=seg_kw, rmax=rmax, jobs=jobs, fluidised_mm_s=float(fluidised_mm_s),
        min_samples=int(min_samples), small_ppm=small_ppm, reach=reach, rec_path=rec_path,
        inputs=[p for p in (rec_path, reference, track_path) if isinstance(p, str | os.PathLike)],
        options={"roi_mm": list(roi_box) if roi_box else None, "follow": bool(follow),
                 "follow_track": os.fspath(track_path) if track_path else None,
                 "reference": os.fspath(reference) if isinstance(reference, str | os.PathLike)
                 else (None if reference is None else "frames"),
                 "invert": bool(invert), "method": method, "jobs": jobs},
        )  # fmt: skip
        tmp.keep = True  # the result's spools live in it until the result is collected
    result._timings.update(pass1_s=t_pass1 - t_start, maps_s=time.perf_counter() - t_pass1)
    return result


def _link_summary(run: _Run) -> dict[str, float]:
    hist = run.len_hist
    lengths = np.arange(len(hist))
    tracks = hist[2:]
    n_tracks = int(tracks.sum())
    linked = int((lengths[2:] * tracks).sum())
    median = math.nan
    if n_tracks:
        c = np.cumsum(tracks)
        median = float(np.searchsorted(c, 0.5 * c[-1]) + 2)
    return {
        "n_tracks": n_tracks,
        "track_length_median_frames": median,
        "linked_fraction": linked / run.n_det if run.n_det else math.nan,
        "n_detections": run.n_det,
        "n_links": run.links.n_rows,
    }


def _build(run: _Run, cfg, tmp, *, ppm, fps, shape, roi_box, comoving, cell_mm, reference,
           seg_kw, rmax, jobs, fluidised_mm_s, min_samples, small_ppm, reach, rec_path,
           inputs, options, from_track) -> FlowResult:  # fmt: skip
    """Pass 2 and 3 (the map from the spools), the summary and the warnings."""
    warnings: list[str] = []
    if run.n_det == 0:
        raise RobotrackError(
            "no grains found in any frame (check --px-per-mm, the config's grain sizes and "
            "--invert)",
            path=rec_path,
        )
    links = _link_summary(run)
    if links["n_links"] == 0:
        raise RobotrackError(
            f"no grain could be linked from one frame to the next: grains move more than "
            f"--max-step-mm ({run.max_step_mm:.3g} mm) a frame, or the frames are not a "
            "sequence",
            path=rec_path,
        )
    if links["linked_fraction"] < MIN_LINKED_FRACTION:
        warnings.append(
            f"only {100 * links['linked_fraction']:.0f} % of the detections are linked: grains "
            f"may move more than --max-step-mm ({run.max_step_mm:.3g} mm) a frame; the links "
            "and the flow are unreliable"
        )
    if comoving and not from_track:
        run.heads = _clean_heads(run.heads, fps)
    found = np.isfinite(run.heads[:, 0])
    robot_found = float(found.mean()) if comoving else math.nan
    heading, velocity = 0.0, (0.0, 0.0)
    if comoving:
        if not found.any():
            raise RobotrackError(
                "--follow: the robot was not found in any frame (or use --follow-track)",
                path=rec_path,
            )
        if robot_found < 0.5:
            warnings.append(
                f"the robot was found in only {100 * robot_found:.0f} % of the frames: the "
                "co-moving map holds those frames only"
            )
        heading, velocity = _robot_motion(run.heads, fps)
        mframe = M.MapFrame(_smooth_path(run.heads, fps), heading, velocity)
    else:
        mframe = M.MapFrame()
    med_r = run.median_radius_mm()
    cell = float(cell_mm) if cell_mm is not None else max(0.1, round(4.0 * med_r, 1))
    h, w = shape
    frame_box = (-0.5 / ppm, -0.5 / ppm, (w - 0.5) / ppm, (h - 0.5) / ppm)
    region = roi_box or frame_box
    grid = M.Grid.covering(*(_window(cfg) if comoving else region), cell)
    acc = M.mean_flow(run.links, mframe, grid, fps)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_u, mean_v = acc["su"] / acc["n"], acc["sv"] / acc["n"]
        spread = (
            np.sqrt(np.maximum(acc["suu"] / acc["n"] - mean_u**2, 0.0)),
            np.sqrt(np.maximum(acc["svv"] / acc["n"] - mean_v**2, 0.0)),
        )
    spread = M.clipped_spread(run.links, mframe, grid, fps, (mean_u, mean_v), spread)
    temp = M.temperature(run.links, mframe, grid, fps, (mean_u, mean_v), spread)
    robot_frames = _robot_frames(run, grid, mframe, reach, ppm) if comoving else None
    counts, cover = M.density(run.tracks, mframe, grid, region, robot_frames)
    ref = None
    if reference is not None:
        ref = _reference_density(reference, ppm=ppm, seg_kw=seg_kw, inset_mm=rmax, jobs=jobs)
    table = M.map_table(
        grid, mframe, acc, temp, counts, cover, reference_density_mm2=ref,
        fluidised_mm_s=fluidised_mm_s, min_samples=min_samples,
    )  # fmt: skip
    summary = _summary(
        table, acc, temp, links, fps=fps, ppm=ppm, n_frames=len(run.heads), cell=cell,
        min_samples=min_samples, fluidised_mm_s=fluidised_mm_s, mframe=mframe,
        robot_found=robot_found, ref=ref, max_step=run.max_step_mm, med_r=med_r,
        robot=cfg["robot"],
    )  # fmt: skip
    n_ok = int((table["n"] >= min_samples).sum())
    if n_ok == 0:
        warnings.append(
            f"no map cell has {min_samples} velocity samples: give a larger --cell-mm or a "
            "longer recording"
        )
    summary["warning"] = "; ".join(warnings) if warnings else None
    background, extent = _background(run, mframe, grid, small_ppm, reach)
    parameters = {
        "px_per_mm": ppm,
        "fps": fps,
        "map_frame": mframe.name,
        "map_frame_description": (
            "co-moving with the robot: x along its mean heading from the head (forward), y "
            "across; velocities relative to its mean velocity"
            if comoving
            else "lab: x = column / px_per_mm, y = row / px_per_mm"
        ),
        "cell_mm": cell,
        "max_step_mm": run.max_step_mm,
        "min_radius_mm": seg_kw["min_radius_mm"],
        "max_radius_mm": seg_kw["max_radius_mm"],
        "fluidised_threshold_mm_s": fluidised_mm_s,
        "min_samples": min_samples,
        "temperature": "noise-corrected: mean of (R_a^2 + R_b^2)/2 + 2 R_a R_b over successive "
        "steps a, b of a grain, R the velocity about the local mean flow",
        **options,
        "config": cfg,
    }
    return FlowResult(
        flow_map=table,
        summary=pd.Series(summary),
        parameters=parameters,
        warnings=tuple(warnings),
        background=background,
        background_extent_mm=extent,
        grid=grid,
        map_frame=mframe,
        _tracks=run.tracks,
        _links=run.links,
        _tmp=tmp,
        _inputs=tuple(os.fspath(p) for p in inputs),
    )


def _summary(table, acc, temp, links, *, fps, ppm, n_frames, cell, min_samples, fluidised_mm_s,
             mframe, robot_found, ref, max_step, med_r, robot) -> dict[str, Any]:  # fmt: skip
    ok = (table["n"] >= min_samples).to_numpy()
    n = table["n"].to_numpy(float)
    lab = table["lab_speed_mm_s"].to_numpy(float)
    tc = table["T_mm2_s2"].to_numpy(float)
    tn = table["T_naive_mm2_s2"].to_numpy(float)
    has_t = ok & np.isfinite(tc)

    def wmean(v, m):
        return float(np.sum(v[m] * n[m]) / np.sum(n[m])) if m.any() else math.nan

    cross, pairs = float(temp["cross"]), float(temp["pairs"])
    noise = math.sqrt(max(-cross / pairs, 0.0)) / fps if pairs else math.nan
    out: dict[str, Any] = {
        "n_frames": n_frames,
        "n_tracks": links["n_tracks"],
        "track_length_median_frames": links["track_length_median_frames"],
        "linked_fraction": links["linked_fraction"],
        "speed_mean_mm_s": wmean(lab, ok),
        "speed_max_mm_s": float(np.max(lab[ok])) if ok.any() else math.nan,
        "T_mm2_s2": wmean(tc, has_t),
        "fluidised_area_mm2": float(table["fluidised"].sum()) * cell * cell,
        "flow_speed_head_mm_s": math.nan,
        "flow_speed_tail_mm_s": math.nan,
        "n_detections": links["n_detections"],
        "n_links": links["n_links"],
        "T_naive_mm2_s2": wmean(tn, has_t),
        "T_outlier_fraction": float(temp["outliers"]) / (pairs + float(temp["outliers"]))
        if pairs
        else math.nan,
        "localisation_noise_mm": noise,
        "fluidised_fraction": float(table["fluidised"].sum()) / ok.sum() if ok.any() else math.nan,
        "fluidised_threshold_mm_s": fluidised_mm_s,
        "map_frame": mframe.name,
        "robot_found_fraction": robot_found,
        "robot_speed_mm_s": float(np.hypot(*mframe.velocity)) if mframe.comoving else math.nan,
        "reference_density_mm2": ref if ref is not None else math.nan,
        "cell_mm": cell,
        "max_step_mm": max_step,
        "median_radius_mm": med_r,
        "px_per_mm": ppm,
        "fps": fps,
    }
    if mframe.comoving:
        x, y = table["x_mm"].to_numpy(), table["y_mm"].to_numpy()
        length, dm = float(robot["length_mm"]), float(robot["magnet_diameter_mm"])
        zones = {
            "head": ok & (x >= 0) & (np.hypot(x, y) <= 2 * dm),
            "tail": ok & (x >= -(length + 2 * dm)) & (x <= -length) & (np.abs(y) <= dm),
        }
        for name, m in zones.items():
            out[f"flow_speed_{name}_mm_s"] = wmean(lab, m)
    return out
