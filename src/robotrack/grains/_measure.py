"""The machinery of :func:`robotrack.grains.measure_grains`: the options checked and turned
into the detection's and the robot search's settings (:func:`_settings`), every frame
measured in a box and added to the maps (:class:`_FrameLoop`), the settled reference
(:func:`_reference`), and the summary row with phi/phi_o, the robot's speed and the
recovery fit (:func:`_summary`). Pure computation: nothing here writes into the user's
folders (the detections are spooled to a temporary file, :mod:`._detections`)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import RobotrackError
from ._detections import _DetectionSpool
from ._parallel import available_cores
from .boxes import Box, box_measure, follow_box, reference_density
from .maps import PhiMap
from .quality import NO_FRAME_RATE_NOTE, _check_polarity, _nanmedian, stage_warnings
from .recovery import fit_recovery
from .robot import Robot, find_robot, robot_from_track
from .segmentation import Segmentation, default_radii_mm, reduction_factor, segment_grains
from .splitting import _METHODS
from .tables import summarize


@dataclass(frozen=True)
class _Settings:
    """The checked options of a run (lengths in mm, scale in px/mm)."""

    ppm: float
    roi: tuple[float, ...] | None
    follow: tuple[float, float, float] | None
    track: pd.DataFrame | None
    reference_roi: tuple[float, ...] | None
    rmin: float
    rmax: float
    k_used: int
    seg_kw: dict[str, Any]
    robot_kw: dict[str, Any]
    look_for_robot: bool
    plane_mm: float | None
    map_cell: float
    reference_phi: float
    robot_length_mm: float
    onset_speed_mm_s: float
    workers: int


def _robot_settings(rob_cfg: dict[str, Any]) -> dict[str, Any]:
    """Keywords of :func:`robotrack.grains.find_robot` from the config's ``[robot]``."""
    return {
        "body_half_width_mm": 0.5 * rob_cfg["body_diameter_mm"],
        "min_area_mm2": 0.25 * rob_cfg["body_diameter_mm"] * rob_cfg["length_mm"],
        "head_half_width_mm": 0.5 * rob_cfg["magnet_diameter_mm"],
        "model": {
            "length_mm": rob_cfg["length_mm"],
            "head_length_mm": rob_cfg["magnet_height_mm"],
            "neck_length_mm": rob_cfg["neck_length_mm"],
            "head_half_width_mm": 0.5 * rob_cfg["magnet_diameter_mm"],
            "neck_half_width_mm": 0.5 * rob_cfg["neck_diameter_mm"],
        },
    }


def _read_track(follow_track: str | os.PathLike) -> pd.DataFrame:
    """A back-lit track (``frames.csv``) with the head and tail columns."""
    try:
        track = pd.read_csv(follow_track)
    except (OSError, ValueError) as exc:
        raise RobotrackError(f"cannot read the track ({exc})", path=follow_track) from None
    need = {"frame", "head_x_mm", "head_y_mm", "tail_x_mm", "tail_y_mm"}
    if not need <= set(track.columns):
        missing = ", ".join(sorted(need - set(track.columns)))
        raise RobotrackError(f"the track lacks columns {missing}", path=follow_track)
    return track


def _check_options(px_per_mm, roi, follow, follow_track, reference, reference_roi, map_cell):
    """The scale, and the boxes' options given together consistently."""
    if px_per_mm is None or not float(px_per_mm) > 0:
        raise RobotrackError("the image scale is missing: give --px-per-mm (or camera.px_per_mm)")
    if roi is not None and (follow is not None or follow_track is not None):
        raise RobotrackError("give either --roi or --follow/--follow-track, not both")
    if follow_track is not None and follow is None:
        raise RobotrackError("--follow-track needs --follow BEHIND_MM LENGTH_MM WIDTH_MM")
    if reference is not None and reference_roi is not None:
        raise RobotrackError("give either --reference or --reference-roi, not both")
    if follow is not None:
        follow = tuple(float(v) for v in follow)
        if len(follow) != 3 or follow[1] <= 0 or follow[2] <= 0:
            raise RobotrackError("--follow needs BEHIND_MM LENGTH_MM WIDTH_MM (sizes > 0)")
    if map_cell <= 0:
        raise RobotrackError(f"map cell must be > 0 mm, got {map_cell}")
    return follow


def _settings(cfg: dict[str, Any], o: dict[str, Any]) -> _Settings:
    """The run's settings from the config and the options ``o`` (the keywords of
    :func:`robotrack.grains.measure_grains`), checked in the order the CLI always has."""
    px_per_mm = o["px_per_mm"]
    if px_per_mm is None:
        px_per_mm = cfg.get("camera", {}).get("px_per_mm")
    follow = _check_options(
        px_per_mm,
        o["roi"],
        o["follow"],
        o["follow_track"],
        o["reference"],
        o["reference_roi"],
        o["map_cell"],
    )
    ppm = float(px_per_mm)
    dmin, dmax = default_radii_mm(cfg)
    rmin = dmin if o["min_radius"] is None else float(o["min_radius"])
    rmax = dmax if o["max_radius"] is None else float(o["max_radius"])
    if not 0 < rmin < rmax:
        raise RobotrackError(f"need 0 < min radius < max radius, got {rmin:g} and {rmax:g} mm")
    k_used = reduction_factor(ppm, rmax, o["reduction"])
    if o["method"] not in _METHODS:
        known = ", ".join(sorted(_METHODS))
        raise RobotrackError(f"unknown detection method {o['method']!r} (known: {known})")
    jobs = o["jobs"]
    if jobs is not None and (
        isinstance(jobs, bool) or not isinstance(jobs, int | np.integer) or jobs < 1
    ):
        raise RobotrackError(f"jobs must be an integer >= 1 (or None: every core), got {jobs!r}")
    track = _read_track(o["follow_track"]) if o["follow_track"] is not None else None
    plane_mm = o["plane_mm"]
    if o["robot"] is None:
        look = plane_mm is None or float(plane_mm) == 0.0 or o["follow_track"] is not None
    else:
        look = bool(o["robot"])
    if follow is not None and o["follow_track"] is None and not look:
        raise RobotrackError("--follow without --follow-track needs the robot in the frames")
    seg_kw = {
        "min_radius_mm": rmin,
        "max_radius_mm": rmax,
        "invert": o["invert"],
        "method": o["method"],
        "reduction": k_used,
    }
    return _Settings(
        ppm=ppm,
        roi=tuple(float(v) for v in o["roi"]) if o["roi"] is not None else None,
        follow=follow,
        track=track,
        reference_roi=(
            tuple(float(v) for v in o["reference_roi"]) if o["reference_roi"] is not None else None
        ),
        rmin=rmin,
        rmax=rmax,
        k_used=k_used,
        seg_kw=seg_kw,
        robot_kw=_robot_settings(cfg["robot"]),
        look_for_robot=look,
        plane_mm=plane_mm,
        map_cell=float(o["map_cell"]),
        reference_phi=float(cfg["grains"]["reference_phi"]),
        robot_length_mm=float(cfg["robot"]["length_mm"]),
        onset_speed_mm_s=float(cfg["model"]["onset_speed_mm_s"]),
        workers=available_cores() if jobs is None else int(jobs),
    )


def _open(recording: Any, fps: float | None):
    """A sequence of frames with ``len``, its fps (None when unknown) and its path (None
    for frames in memory); a path is opened (the caller closes it)."""
    if isinstance(recording, str | os.PathLike):
        from ..readers import open_recording

        rec = open_recording(recording, fps=fps)
        return rec, (fps or rec.fps), Path(recording)
    arr = recording
    return arr, (fps or getattr(arr, "fps", None)), getattr(arr, "path", None)


def _check_box(box_mm: Sequence[float], shape: tuple[int, int], ppm: float, what: str, path):
    x0, y0, x1, y1 = (float(v) for v in box_mm)
    w_mm, h_mm = (shape[1] - 0.5) / ppm, (shape[0] - 0.5) / ppm
    lo = -0.5 / ppm
    if not (x1 != x0 and y1 != y0):
        raise RobotrackError(f"{what} {x0:g} {y0:g} {x1:g} {y1:g} mm has no area", path=path)
    xa, xb = sorted((x0, x1))
    ya, yb = sorted((y0, y1))
    tol = 1e-6
    if xa < lo - tol or ya < lo - tol or xb > w_mm + tol or yb > h_mm + tol:
        raise RobotrackError(
            f"{what} {x0:g} {y0:g} {x1:g} {y1:g} mm is outside the frame "
            f"(x {lo:g}..{w_mm:g} mm, y {lo:g}..{h_mm:g} mm at {ppm:g} px/mm)",
            path=path,
        )


def _whole_frame_box(shape: tuple[int, int], ppm: float, inset_mm: float) -> Box:
    lo = -0.5 / ppm
    w_mm, h_mm = (shape[1] - 0.5) / ppm, (shape[0] - 0.5) / ppm
    inset = min(inset_mm, 0.25 * (w_mm - lo), 0.25 * (h_mm - lo))
    return Box.from_corners(lo + inset, lo + inset, w_mm - inset, h_mm - inset)


class _FrameLoop:
    """Measures the frames one by one: the per-frame rows of ``grains.csv``, the detections
    (spooled), the maps in the image's and the robot's frame, the time-average image, the
    heads for the robot's speed, and the first frame with its detections and box (for the
    figures). Memory does not grow with the recording beyond one row a frame."""

    def __init__(self, s: _Settings, fps: float | None, n_total: int, path: Any) -> None:
        self.s, self.fps, self.path = s, fps, path
        # (no frame rate: times blank, except a single frame's, 0)
        self.blank_times = fps is None and n_total > 1
        self.rows: list[dict[str, Any]] = []
        self.ref_measures: list[dict[str, float]] = []
        self.heads: list[tuple[float, float, float, float]] = []
        self.robot_map = PhiMap(
            (-(s.robot_length_mm + 16.0), 12.0), (-16.0, 16.0), float(s.map_cell)
        )
        self.kept_area_px = self.too_large_px = 0.0
        self.previous: Robot | None = None
        self.first: tuple[np.ndarray, pd.DataFrame, Box | None] | None = None
        self.shape: tuple[int, int] | None = None

    def _start(self, frame: np.ndarray, seg: Segmentation) -> None:
        """The first frame: polarity check, the boxes checked against the frame, the maps."""
        s, path = self.s, self.path
        self.shape = shape = frame.shape
        _check_polarity(frame, seg, s.ppm, s.seg_kw, s.seg_kw["invert"], path)
        self.fixed_box = None
        if s.roi is not None:
            _check_box(s.roi, shape, s.ppm, "box", path)
            self.fixed_box = Box.from_corners(*s.roi)
        elif s.follow is None:
            self.fixed_box = _whole_frame_box(shape, s.ppm, s.rmax)
        if s.reference_roi is not None:
            _check_box(s.reference_roi, shape, s.ppm, "reference box", path)
        h_mm, w_mm = shape[0] / s.ppm, shape[1] / s.ppm
        self.image_map = PhiMap((-0.5 / s.ppm, w_mm), (-0.5 / s.ppm, h_mm), float(s.map_cell))
        box = self.fixed_box
        self.fixed_mask = box.pixel_mask(shape, s.ppm) if box is not None else None
        self.mean_img = np.zeros(shape, np.float64)

    def _robot(self, i: int, seg: Segmentation, t_s: float) -> tuple[Robot | None, Robot | None]:
        """The robot found in the frame (or None) and the head used (found or tracked)."""
        s = self.s
        rob = (
            find_robot(seg, px_per_mm=s.ppm, previous=self.previous, **s.robot_kw)
            if s.look_for_robot
            else None
        )
        head = rob
        if s.track is not None:
            head = robot_from_track(s.track, i)
        if head is not None:
            self.previous = head
            self.heads.append((t_s, head.head_mm[0], head.head_mm[1], head.heading_rad))
        return rob, head

    def add(self, i: int, frame: np.ndarray, seg: Segmentation, spool: _DetectionSpool) -> None:
        """Measure frame ``i`` (its segmentation ``seg``)."""
        s = self.s
        if i == 0:
            self._start(frame, seg)
        elif frame.shape != self.shape:
            raise RobotrackError(f"frame {i} has a different size", path=self.path)
        self.mean_img += frame
        if self.blank_times:
            t_s = float("nan")
        else:
            t_s = i / self.fps if i else 0.0
        rob, head = self._robot(i, seg, t_s)
        rmask = None if rob is None else rob.mask
        row: dict[str, Any] = {"frame": i, "t_s": t_s, "plane_mm": s.plane_mm}
        if s.follow is not None:
            box = follow_box(head, *s.follow) if head is not None else None
            bmask = box.pixel_mask(self.shape, s.ppm) if box is not None else None
        else:
            box, bmask = self.fixed_box, self.fixed_mask
        if box is not None and bmask.any():
            row.update(box_measure(seg, bmask, box, px_per_mm=s.ppm, robot_mask=rmask))
        else:
            row.update(n_grains=np.nan, medium_area_mm2=0.0)
        row["robot_found"] = rob is not None
        row["head_x_mm"] = head.head_mm[0] if head is not None else np.nan
        row["head_y_mm"] = head.head_mm[1] if head is not None else np.nan
        # (the frame's image quality as the detection saw it: its grains' edge width and
        # the smoothing its noise called for, px at the size detection works at)
        row["edge_sigma_px"] = float(seg.extra.get("edge_sigma_px", np.nan))
        row["smooth_px"] = float(seg.extra.get("smooth_px", np.nan))
        self.rows.append(row)
        if s.reference_roi is not None:
            rbox = Box.from_corners(*s.reference_roi)
            self.ref_measures.append(
                box_measure(
                    seg, rbox.pixel_mask(self.shape, s.ppm), rbox, px_per_mm=s.ppm, robot_mask=rmask
                )
            )
        spool.add(i, seg.grains)
        self._add_to_maps(seg, head, rmask)
        if self.first is None:
            self.first = (frame, _detections_mm(seg, s.ppm), box)

    def _add_to_maps(self, seg: Segmentation, head: Robot | None, rmask) -> None:
        s = self.s
        # (the bright area kept as grains and dropped as too large, at the size detection
        # works at: only their ratio is used)
        k_seg = seg.extra.get("reduction", 1)
        self.kept_area_px += float(seg.grains["area_px"].sum()) / (k_seg * k_seg)
        self.too_large_px += float(seg.extra.get("too_large_area_px", 0.0))
        self.image_map.add(seg, px_per_mm=s.ppm, robot_mask=rmask)
        if head is not None:
            self.robot_map.add(
                seg,
                px_per_mm=s.ppm,
                origin_mm=head.head_mm,
                angle=head.heading_rad,
                robot_mask=rmask,
            )


def _detections_mm(seg: Segmentation, ppm: float) -> pd.DataFrame:
    """A frame's grains in mm (``x_mm``, ``y_mm``, ``r_mm``; not rounded)."""
    return pd.DataFrame(
        {
            "x_mm": seg.grains["x_px"] / ppm,
            "y_mm": seg.grains["y_px"] / ppm,
            "r_mm": seg.grains["r_px"] / ppm,
        }
    )


def _measure_reference(frames, s: _Settings, path) -> list[dict[str, float]]:
    """Box measures of every frame of a settled reference recording (in ``roi`` if given,
    else the whole frame inset by the largest radius)."""
    measures = []
    first = None
    for frame in frames:
        seg = segment_grains(frame, px_per_mm=s.ppm, **s.seg_kw)
        if first is None:
            first = seg
            if s.roi is not None:
                _check_box(s.roi, frame.shape, s.ppm, "reference box", path)
        box = Box.from_corners(*s.roi) if s.roi is not None else None
        if box is None:
            box = _whole_frame_box(frame.shape, s.ppm, s.rmax)
        rob = find_robot(seg, px_per_mm=s.ppm, **s.robot_kw)
        measures.append(
            box_measure(
                seg,
                box.pixel_mask(frame.shape, s.ppm),
                box,
                px_per_mm=s.ppm,
                robot_mask=None if rob is None else rob.mask,
            )
        )
    return measures


def _reference(reference: Any, loop: _FrameLoop, s: _Settings) -> tuple[float, float] | None:
    """The reference's number density (per mm²) and area fraction: of a reference
    recording, of ``reference_roi`` in the frames, or None."""
    if reference is not None:
        rframes, _, rpath = _open(reference, None)
        try:
            measures = _measure_reference(rframes, s, rpath)
        finally:
            if hasattr(rframes, "close") and isinstance(reference, str | os.PathLike):
                rframes.close()
        return reference_density(measures)
    if s.reference_roi is not None:
        return reference_density(loop.ref_measures)
    return None


def _robot_speed(heads: list[tuple[float, float, float, float]], onset: float) -> float:
    """Speed of the head along its mean heading, mm/s (least squares); NaN if < 3 frames
    or the times are unknown, 0 below the onset speed ``onset`` (mm/s)."""
    if len(heads) < 3:
        return float("nan")
    h = np.asarray(heads)
    if not np.isfinite(h[:, 0]).all():
        return float("nan")
    ang = math.atan2(np.mean(np.sin(h[:, 3])), np.mean(np.cos(h[:, 3])))
    s = h[:, 1] * math.cos(ang) + h[:, 2] * math.sin(ang)
    t = h[:, 0]
    if np.ptp(t) <= 0:
        return float("nan")
    slope = float(np.polyfit(t, s, 1)[0])
    return slope if abs(slope) >= onset else 0.0


def _phi_columns(series: pd.DataFrame, ref: tuple[float, float] | None, reference_phi: float):
    """phi/phi_o (count based and area based) and phi in the per-frame series (in place)."""
    if ref is not None:
        series["phi_over_phi_o"] = series["number_density_mm2"] / ref[0]
        series["phi"] = reference_phi * series["phi_over_phi_o"]
        series["phi_over_phi_o_area"] = series["area_fraction"] / ref[1]
    else:
        series["phi_over_phi_o"] = np.nan
        series["phi"] = np.nan
        series["phi_over_phi_o_area"] = np.nan


def _map_and_recovery(
    series: pd.DataFrame, loop: _FrameLoop, ref: tuple[float, float] | None, s: _Settings
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """The phi map (in the robot's frame when the robot was found in half the frames or
    more, else the image's) and the summary's robot and recovery entries."""
    found = float(series["head_x_mm"].notna().mean())
    use_robot_map = found >= 0.5
    pmap = (loop.robot_map if use_robot_map else loop.image_map).table(ref[0] if ref else None)
    speed = _robot_speed(loop.heads, s.onset_speed_mm_s)
    rec = {
        "recovery_distance_mm": np.nan,
        "recovery_depth": np.nan,
        "recovery_plateau": np.nan,
    }
    if use_robot_map:
        band = 0.5 * s.follow[2] if s.follow is not None else 5.0
        value = "phi_over_phi_o" if ref is not None else "area_fraction"
        rec = fit_recovery(pmap, band_mm=band, value=value)
    rec_time = (
        rec["recovery_distance_mm"] / abs(speed)
        if np.isfinite(speed) and abs(speed) > 0 and np.isfinite(rec["recovery_distance_mm"])
        else np.nan
    )
    extra = {
        "robot_found_fraction": found,
        "robot_speed_mm_s": speed,
        "map_frame": "robot" if use_robot_map else "image",
        **rec,
        "recovery_time_s": rec_time,
    }
    return pmap, extra


def _summary(
    loop: _FrameLoop,
    spool: _DetectionSpool,
    reference: Any,
    s: _Settings,
    fps: float | None,
) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, Any], list[str], tuple[float, float] | None]:
    """The per-frame series (``grains.csv``), the phi map, the summary row, the warnings
    and the reference's density and area fraction (None without a reference)."""
    series = pd.DataFrame(loop.rows)
    ref = _reference(reference, loop, s)
    _phi_columns(series, ref, s.reference_phi)
    pmap, extra = _map_and_recovery(series, loop, ref, s)
    summary = summarize(
        series, plane_mm=s.plane_mm, reference=ref, reference_phi=s.reference_phi, extra=extra
    )
    summary["fps"] = float(fps) if fps is not None else float("nan")
    summary["px_per_mm"] = s.ppm
    med_r_px = spool.median_radius_px()
    summary["median_radius_px"] = med_r_px
    summary["reduction"] = s.k_used
    summary["edge_sigma_px"] = _nanmedian(series["edge_sigma_px"])
    summary["smooth_px"] = _nanmedian(series["smooth_px"])
    total = loop.kept_area_px + loop.too_large_px
    summary["too_large_area_fraction"] = loop.too_large_px / total if total > 0 else np.nan
    warnings = stage_warnings(
        kept_area_px=loop.kept_area_px,
        too_large_px=loop.too_large_px,
        max_radius_mm=s.rmax,
        px_per_mm=s.ppm,
        median_radius_px=med_r_px,
        reduction=s.k_used,
        edge_sigma_px=summary["edge_sigma_px"],
        smooth_px=summary["smooth_px"],
    )
    if loop.blank_times:
        warnings.append(NO_FRAME_RATE_NOTE)
    summary["warning"] = "; ".join(warnings) if warnings else None
    return series, pmap, summary, warnings, ref
