"""``robotrack grains``: grains, number density, area fraction and phi/phi_o in laser frames.

:func:`run_grains` is the stage the batch runner calls; the click ``command`` wraps it.
Frames are streamed (a few in flight); detections are written to ``detections.csv`` as
they come; only per-frame rows and fixed-size accumulators (maps, time-average image, a
histogram of radii) are kept.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click
import numpy as np
import pandas as pd

from ..config import resolve_config
from ..errors import RobotrackError

__all__ = ["command", "run_grains"]

#: Solidity below which the segmentation is suspected of having the wrong polarity.
_POLARITY_MIN_SCORE = 0.88


def _open(recording: Any, fps: float | None):
    """A sequence of frames with ``len`` plus its fps (None when unknown) and a path."""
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


def _whole_frame_box(shape: tuple[int, int], ppm: float, inset_mm: float):
    from ..grains import Box

    lo = -0.5 / ppm
    w_mm, h_mm = (shape[1] - 0.5) / ppm, (shape[0] - 0.5) / ppm
    inset = min(inset_mm, 0.25 * (w_mm - lo), 0.25 * (h_mm - lo))
    return Box.from_corners(lo + inset, lo + inset, w_mm - inset, h_mm - inset)


def _measure_reference(
    frames,
    *,
    ppm: float,
    seg_kw: dict[str, Any],
    box_mm: Sequence[float] | None,
    inset_mm: float,
    robot_kw: dict[str, Any],
    path,
) -> tuple[list[dict[str, float]], Any]:
    from ..grains import Box, box_measure, find_robot, segment_grains

    measures = []
    first = None
    for frame in frames:
        seg = segment_grains(frame, px_per_mm=ppm, **seg_kw)
        if first is None:
            first = seg
            if box_mm is not None:
                _check_box(box_mm, frame.shape, ppm, "reference box", path)
        box = Box.from_corners(*box_mm) if box_mm is not None else None
        if box is None:
            box = _whole_frame_box(frame.shape, ppm, inset_mm)
        rob = find_robot(seg, px_per_mm=ppm, **robot_kw)
        measures.append(
            box_measure(
                seg,
                box.pixel_mask(frame.shape, ppm),
                box,
                px_per_mm=ppm,
                robot_mask=None if rob is None else rob.mask,
            )
        )
    return measures, first


def run_grains(
    recording: Any,
    out_dir: str | os.PathLike,
    *,
    px_per_mm: float | None,
    roi: Sequence[float] | None = None,
    follow: Sequence[float] | None = None,
    follow_track: str | os.PathLike | None = None,
    reference: str | os.PathLike | None = None,
    reference_roi: Sequence[float] | None = None,
    invert: bool = False,
    plane_mm: float | None = None,
    fps: float | None = None,
    config: Any = None,
    figures: bool = True,
    min_radius_mm: float | None = None,
    max_radius_mm: float | None = None,
    map_cell_mm: float = 2.0,
    method: str = "seeded",
    robot: bool | None = None,
    workers: int = 1,
    reduction: int | str = "auto",
) -> dict[str, Any]:
    """Detect grains in a laser-sheet recording and write the grains stage's outputs.

    Parameters
    ----------
    recording : path-like or sequence of 2-D arrays
        The laser-sheet recording (any format :func:`robotrack.open` reads), or frames.
    out_dir : path-like
        Output folder (created).
    px_per_mm : float or None
        Image scale, pixels per mm (None: ``camera.px_per_mm`` from the config).
    roi : (x0, y0, x1, y1), optional
        Measurement box fixed in the image, mm. Default: the whole frame, inset by the
        largest grain radius (grains cut by the frame edge would bias counts).
    follow : (behind_mm, length_mm, width_mm), optional
        A box moving with the robot: centred ``behind_mm`` behind the head on the robot's
        axis, ``length_mm`` along it and ``width_mm`` across, rotated with the robot.
    follow_track : path-like, optional
        ``frames.csv`` of ``robotrack track`` on a back-lit recording of the same run:
        head and heading from it (``head_*``/``tail_*`` columns) instead of the laser frame.
    reference : path-like, optional
        A recording of the settled bed: ``n_o / A_o`` over all its frames (in ``roi`` if
        given, else the inset whole frame).
    reference_roi : (x0, y0, x1, y1), optional
        An undisturbed region of the same frames (mm), pooled over all frames.
    invert : bool
        Dark grains on a bright field.
    plane_mm : float, optional
        Height of the laser plane above the robot's plane, mm (carried into the outputs).
    fps : float, optional
        Frame rate, Hz (default: the file's, else ``camera.fps``).
    config : dict or path-like, optional
        Loaded configuration or a TOML file (default: the packaged one).
    figures : bool
        Draw the figures into ``out_dir/figures``.
    min_radius_mm, max_radius_mm : float, optional
        Range of equivalent section radii kept, mm (default from the config's grain sizes).
    map_cell_mm : float
        Cell size of the phi map, mm.
    method : {"seeded", "watershed"}
        Splitting of touching grains (see :func:`robotrack.grains.segment_grains`).
    robot : bool, optional
        Look for the robot's dark silhouette in the frames (excluded from the medium,
        origin of the map). Default: yes, unless ``plane_mm`` is given and not 0 (the robot
        is only in the sheet in its own plane) or ``follow_track`` gives it.
    reduction : int or "auto"
        Integer factor frames are reduced by before detection ("auto": from the largest
        radius in pixels, :func:`robotrack.grains.reduction_factor`; 1: none). See
        :func:`robotrack.grains.segment_grains`.
    workers : int
        Frames segmented at once by a pool of worker threads (1: in this thread). The
        outputs do not depend on it. While the pool runs, OpenCV's threads are set to 1
        and the GIL's switch interval to 0.5 ms (both restored afterwards).

    Returns
    -------
    dict
        The summary row (:data:`robotrack.grains.SUMMARY_COLUMNS`).

    Notes
    -----
    On glibc the process's allocator is set to reuse freed frame-sized buffers
    (:func:`_reuse_freed_memory`, once per process).
    """
    from .. import grains as G
    from ..report import write_csv, write_sidecar

    cfg = resolve_config(config)
    _reuse_freed_memory()
    if px_per_mm is None:
        px_per_mm = cfg.get("camera", {}).get("px_per_mm")
    if px_per_mm is None or not float(px_per_mm) > 0:
        raise RobotrackError("the image scale is missing: give --px-per-mm (or camera.px_per_mm)")
    ppm = float(px_per_mm)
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
    if map_cell_mm <= 0:
        raise RobotrackError(f"map cell must be > 0 mm, got {map_cell_mm}")
    dmin, dmax = G.default_radii_mm(cfg)
    rmin = dmin if min_radius_mm is None else float(min_radius_mm)
    rmax = dmax if max_radius_mm is None else float(max_radius_mm)
    if not 0 < rmin < rmax:
        raise RobotrackError(f"need 0 < min radius < max radius, got {rmin:g} and {rmax:g} mm")
    k_used = G.reduction_factor(ppm, rmax, reduction)
    seg_kw = {
        "min_radius_mm": rmin,
        "max_radius_mm": rmax,
        "invert": invert,
        "method": method,
        "reduction": k_used,
    }
    rob_cfg = cfg["robot"]
    robot_kw = {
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
    reference_phi = float(cfg["grains"]["reference_phi"])
    track = None
    if follow_track is not None:
        try:
            track = pd.read_csv(follow_track)
        except (OSError, ValueError) as exc:
            raise RobotrackError(f"cannot read the track ({exc})", path=follow_track) from None
        need = {"frame", "head_x_mm", "head_y_mm", "tail_x_mm", "tail_y_mm"}
        if not need <= set(track.columns):
            missing = ", ".join(sorted(need - set(track.columns)))
            raise RobotrackError(f"the track lacks columns {missing}", path=follow_track)

    if robot is None:
        look_for_robot = plane_mm is None or float(plane_mm) == 0.0 or follow_track is not None
    else:
        look_for_robot = bool(robot)
    if follow is not None and follow_track is None and not look_for_robot:
        raise RobotrackError("--follow without --follow-track needs the robot in the frames")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        frames, fps_used, rec_path = _open(recording, fps)
        if isinstance(recording, str | os.PathLike):
            stack.callback(frames.close)
        if fps_used is None:
            fps_used = cfg.get("camera", {}).get("fps")
        n_total = len(frames)
        if n_total == 0:
            raise RobotrackError("the recording has no frames", path=rec_path)
        if fps_used is None and n_total > 1:
            raise RobotrackError("the frame rate is unknown: give --fps", path=rec_path)
        # (a single frame, e.g. one image of a slice, needs no frame rate: its time is 0)
        fps_used = float(fps_used) if fps_used is not None else float("nan")

        rows: list[dict[str, Any]] = []
        det_out = stack.enter_context(_DetectionWriter(out / "detections.csv", ppm))
        ref_measures: list[dict[str, float]] = []
        robot_map = G.PhiMap(
            (-(rob_cfg["length_mm"] + 16.0), 12.0), (-16.0, 16.0), float(map_cell_mm)
        )
        image_map = None
        mean_img = None
        first_frame = first_seg = first_box = None
        heads: list[tuple[float, float, float, float]] = []
        kept_area_px = too_large_px = 0.0
        previous = None
        fixed_box = None
        shape = None
        for i, frame, seg in _segmented(frames, ppm, seg_kw, workers, rec_path):
            if i == 0:
                shape = frame.shape
                _check_polarity(frame, seg, ppm, seg_kw, invert, rec_path)
                if roi is not None:
                    _check_box(roi, shape, ppm, "box", rec_path)
                    fixed_box = G.Box.from_corners(*roi)
                elif follow is None:
                    fixed_box = _whole_frame_box(shape, ppm, rmax)
                if reference_roi is not None:
                    _check_box(reference_roi, shape, ppm, "reference box", rec_path)
                h_mm, w_mm = shape[0] / ppm, shape[1] / ppm
                image_map = G.PhiMap((-0.5 / ppm, w_mm), (-0.5 / ppm, h_mm), float(map_cell_mm))
                fixed_mask = fixed_box.pixel_mask(shape, ppm) if fixed_box is not None else None
                # (the time average is drawn only: not accumulated without figures)
                mean_img = np.zeros(shape, np.float64) if figures else None
            elif frame.shape != shape:
                raise RobotrackError(f"frame {i} has a different size", path=rec_path)
            if mean_img is not None:
                mean_img += frame
            t_s = i / fps_used if i else 0.0
            rob = (
                G.find_robot(seg, px_per_mm=ppm, previous=previous, **robot_kw)
                if look_for_robot
                else None
            )
            head = rob
            if track is not None:
                head = G.robot_from_track(track, i)
            if head is not None:
                previous = head
                heads.append((t_s, head.head_mm[0], head.head_mm[1], head.heading_rad))
            rmask = None if rob is None else rob.mask
            row: dict[str, Any] = {"frame": i, "t_s": t_s, "plane_mm": plane_mm}
            if follow is not None:
                box = G.follow_box(head, *follow) if head is not None else None
                bmask = box.pixel_mask(shape, ppm) if box is not None else None
            else:
                box, bmask = fixed_box, fixed_mask
            if box is not None and bmask.any():
                row.update(G.box_measure(seg, bmask, box, px_per_mm=ppm, robot_mask=rmask))
            else:
                row.update(n_grains=np.nan, medium_area_mm2=0.0)
            row["robot_found"] = rob is not None
            row["head_x_mm"] = head.head_mm[0] if head is not None else np.nan
            row["head_y_mm"] = head.head_mm[1] if head is not None else np.nan
            # (the frame's image quality as the detection saw it: its grains' edge width and
            # the smoothing its noise called for, px at the size detection works at)
            row["edge_sigma_px"] = float(seg.extra.get("edge_sigma_px", np.nan))
            row["smooth_px"] = float(seg.extra.get("smooth_px", np.nan))
            rows.append(row)
            if reference_roi is not None:
                rbox = G.Box.from_corners(*reference_roi)
                ref_measures.append(
                    G.box_measure(
                        seg, rbox.pixel_mask(shape, ppm), rbox, px_per_mm=ppm, robot_mask=rmask
                    )
                )
            det_out.add(i, seg.grains)
            # (the bright area kept as grains and dropped as too large, at the size detection
            # works at: only their ratio is used)
            k_seg = seg.extra.get("reduction", 1)
            kept_area_px += float(seg.grains["area_px"].sum()) / (k_seg * k_seg)
            too_large_px += float(seg.extra.get("too_large_area_px", 0.0))
            image_map.add(seg, px_per_mm=ppm, robot_mask=rmask)
            if head is not None:
                robot_map.add(
                    seg,
                    px_per_mm=ppm,
                    origin_mm=head.head_mm,
                    angle=head.heading_rad,
                    robot_mask=rmask,
                )
            if first_frame is None:
                first_frame, first_seg, first_box = frame, seg, box

        if det_out.n_rows == 0:
            raise RobotrackError(
                "no grains found in any frame (check --px-per-mm, --min-radius/--max-radius "
                "and --invert)",
                path=rec_path,
            )
        series = pd.DataFrame(rows)
        ref = None
        if reference is not None:
            rframes, _, rpath = _open(reference, None)
            try:
                measures, _ = _measure_reference(
                    rframes,
                    ppm=ppm,
                    seg_kw=seg_kw,
                    box_mm=roi,
                    inset_mm=rmax,
                    robot_kw=robot_kw,
                    path=rpath,
                )
            finally:
                if hasattr(rframes, "close") and isinstance(reference, str | os.PathLike):
                    rframes.close()
            ref = G.reference_density(measures)
        elif reference_roi is not None:
            ref = G.reference_density(ref_measures)
        if ref is not None:
            series["phi_over_phi_o"] = series["number_density_mm2"] / ref[0]
            series["phi"] = reference_phi * series["phi_over_phi_o"]
            series["phi_over_phi_o_area"] = series["area_fraction"] / ref[1]
        else:
            series["phi_over_phi_o"] = np.nan
            series["phi"] = np.nan
            series["phi_over_phi_o_area"] = np.nan

        found = float(series["head_x_mm"].notna().mean())
        use_robot_map = found >= 0.5
        pmap = (robot_map if use_robot_map else image_map).table(ref[0] if ref else None)
        speed = _robot_speed(heads, float(cfg["model"]["onset_speed_mm_s"]))
        rec = {
            "recovery_distance_mm": np.nan,
            "recovery_depth": np.nan,
            "recovery_plateau": np.nan,
        }
        if use_robot_map:
            band = 0.5 * follow[2] if follow is not None else 5.0
            value = "phi_over_phi_o" if ref is not None else "area_fraction"
            rec = G.fit_recovery(pmap, band_mm=band, value=value)
        rec_time = (
            rec["recovery_distance_mm"] / abs(speed)
            if np.isfinite(speed) and abs(speed) > 0 and np.isfinite(rec["recovery_distance_mm"])
            else np.nan
        )
        summary = G.summarize(
            series,
            plane_mm=plane_mm,
            reference=ref,
            reference_phi=reference_phi,
            extra={
                "robot_found_fraction": found,
                "robot_speed_mm_s": speed,
                "map_frame": "robot" if use_robot_map else "image",
                **rec,
                "recovery_time_s": rec_time,
            },
        )
        summary["fps"] = fps_used
        summary["px_per_mm"] = ppm
        med_r_px = det_out.median_radius_px()
        summary["median_radius_px"] = med_r_px
        summary["reduction"] = k_used
        summary["edge_sigma_px"] = _nanmedian(series["edge_sigma_px"])
        summary["smooth_px"] = _nanmedian(series["smooth_px"])
        warnings = []
        total = kept_area_px + too_large_px
        summary["too_large_area_fraction"] = too_large_px / total if total > 0 else np.nan
        # (first: the cause of the warnings after it when it applies)
        if total > 0 and too_large_px / total > _TOO_LARGE_MAX_FRACTION:
            warnings.append(
                f"{100 * too_large_px / total:.0f} % of the bright area is in regions larger "
                f"than the largest grain radius ({rmax:g} mm = {rmax * ppm:.1f} px) and was "
                "dropped: give a larger --max-radius, or check --px-per-mm"
            )
        # (the resolution the detection worked at: the frames reduced k_used times)
        if med_r_px / k_used < G.MIN_RESOLVED_RADIUS_PX:
            at = f" at the {k_used}x reduced size (--reduction)" if k_used > 1 else ""
            warnings.append(
                f"median grain radius {med_r_px / k_used:.1f} px{at} is under "
                f"{G.MIN_RESOLVED_RADIUS_PX:g} px: touching grains are fused by the blur and "
                "counts are low; record at a higher px/mm"
                + (" or give a smaller --reduction" if k_used > 1 else "")
            )
        warnings += _quality_warnings(summary["edge_sigma_px"], summary["smooth_px"])
        summary["warning"] = "; ".join(warnings) if warnings else None

        write_csv(series, out / "grains.csv", columns=G.GRAINS_COLUMNS)
        det_out.commit()
        write_csv(pmap, out / "phi_map.csv", columns=G.MAP_COLUMNS)
        write_csv(pd.DataFrame([summary]), out / "summary.csv", columns=G.SUMMARY_COLUMNS)
        if figures:
            _figures(
                out / "figures",
                first_frame,
                first_seg,
                first_box,
                mean_img / max(1, len(rows)),
                series,
                pmap,
                ppm=ppm,
                plane_mm=plane_mm,
                map_frame=summary["map_frame"],
                has_ref=ref is not None,
            )
        inputs = [
            p for p in (rec_path, reference, follow_track) if isinstance(p, str | os.PathLike)
        ]
        write_sidecar(
            out / "run.json",
            command="grains",
            parameters={
                "px_per_mm": ppm,
                "fps": fps_used,
                "roi_mm": list(roi) if roi is not None else None,
                "follow_mm": list(follow) if follow is not None else None,
                "follow_track": os.fspath(follow_track) if follow_track is not None else None,
                "reference": os.fspath(reference) if reference is not None else None,
                "reference_roi_mm": list(reference_roi) if reference_roi is not None else None,
                "invert": bool(invert),
                "plane_mm": plane_mm,
                "min_radius_mm": rmin,
                "max_radius_mm": rmax,
                "map_cell_mm": map_cell_mm,
                "method": method,
                "reduction": k_used,
                "robot": look_for_robot,
                "config": cfg,
            },
            inputs=inputs,
            results=summary,
        )
        return summary


def _fixed_rows(frame: int, vals: np.ndarray, decimals: np.ndarray) -> bytes:
    """CSV rows ``frame,v0,v1,...`` (ASCII bytes) of ``vals`` (rows x columns) in fixed point
    with ``decimals[j]`` decimals for column ``j``; a non-finite value is written empty."""
    from ..report import format_rows

    values = np.column_stack([np.full(len(vals), float(frame)), vals])
    return format_rows(values, [-1, *np.asarray(decimals).tolist()], fixed_width=True)


class _DetectionWriter:
    """``detections.csv`` written frame by frame (memory does not grow with the recording)
    through a :class:`robotrack.report.AtomicFile`: renamed into place by :meth:`commit`,
    deleted if the run fails. Positions and radii are written to 1e-5 mm, brightness to
    1e-4 grey levels, by a compiled fixed-point formatter (~0.1 ms for 2000 grains;
    Python's float formatting took 1.5-4 ms and held the GIL). Keeps a histogram of the
    radii (0.01 px bins) for their median."""

    _BIN_PX = 0.01
    _DECIMALS = np.array([5, 5, 5, 4], np.int64)

    def __init__(self, path: Path, ppm: float) -> None:
        from ..grains import DETECTION_COLUMNS
        from ..report import AtomicFile

        self.ppm = ppm
        self.n_rows = 0
        self.hist = np.zeros(0, np.int64)
        self.file = AtomicFile(path)
        self.file.write((",".join(DETECTION_COLUMNS) + "\n").encode("ascii"))

    def add(self, frame: int, grains: pd.DataFrame) -> None:
        r_px = grains["r_px"].to_numpy(float)
        if r_px.size == 0:
            return
        k = np.floor(r_px / self._BIN_PX).astype(np.int64)
        if k.max() >= self.hist.size:
            grow = int(k.max()) + 1 - self.hist.size
            self.hist = np.concatenate([self.hist, np.zeros(grow, np.int64)])
        np.add.at(self.hist, k, 1)
        vals = np.column_stack(
            [
                grains["x_px"].to_numpy(float) / self.ppm,
                grains["y_px"].to_numpy(float) / self.ppm,
                r_px / self.ppm,
                grains["brightness"].to_numpy(float),
            ]
        )
        self.file.write(_fixed_rows(int(frame), vals, self._DECIMALS))
        self.n_rows += r_px.size

    def median_radius_px(self) -> float:
        """Median radius of all detections, pixels (to the histogram's bin)."""
        c = np.cumsum(self.hist)
        k = int(np.searchsorted(c, 0.5 * c[-1]))
        return (k + 0.5) * self._BIN_PX

    def commit(self) -> None:
        self.file.commit()

    def __enter__(self) -> _DetectionWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.file.discard()


#: glibc ``mallopt`` parameters: allocations up to this size come from the heap, not fresh
#: ``mmap`` pages, and freed heap memory up to the trim threshold is kept for reuse.
_MMAP_THRESHOLD = 32 << 20
_TRIM_THRESHOLD = 128 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_allocator_tuned = False


def _reuse_freed_memory() -> None:
    """Keep freed frame-sized buffers for reuse (glibc only; elsewhere nothing is done).

    A frame's segmentation allocates and frees some 15 frame-sized arrays; with glibc's
    defaults each comes as fresh ``mmap`` pages, zeroed by the kernel on first touch
    (~3000 page faults, ~3 ms, a tenth of the frame's CPU time at 1024 x 512). With
    ``M_MMAP_THRESHOLD`` at 32 MB and ``M_TRIM_THRESHOLD`` at 128 MB the freed buffers are
    reused; the process keeps at most its per-frame working set, which does not grow with
    the recording. Done once per process.
    """
    global _allocator_tuned
    if _allocator_tuned:
        return
    _allocator_tuned = True
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)
        libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD)
    except (OSError, AttributeError):  # not glibc (musl has no mallopt parameters)
        pass


def _segmented(frames, ppm: float, seg_kw: dict[str, Any], workers: int, path):
    """Yield ``(index, frame, segmentation)`` in order; with ``workers > 1`` the frames are
    segmented by a pool of ``workers`` threads, with at most ``2 * workers`` frames in
    flight, so memory does not grow with the recording.

    Threads, not processes: the segmentation's work is OpenCV calls and compiled numba
    kernels that release the GIL (the Python between them is ~2 ms a frame), so threads
    scale like processes without a worker's start-up (~1 s of imports and kernel loading
    each) or the frames and masks pickled to and from it. OpenCV's own threads are set to 1
    meanwhile (one frame per core), and the GIL's switch interval to 0.5 ms.
    """
    from .. import grains as G

    def check(i, frame):
        frame = np.asarray(frame)
        if frame.ndim != 2:
            raise RobotrackError(f"frame {i} is not a 2-D grey image", path=path)
        return frame

    if workers <= 1:
        for i, frame in enumerate(frames):
            frame = check(i, frame)
            yield i, frame, G.segment_grains(frame, px_per_mm=ppm, **seg_kw)
        return
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    from .._cores import sharing_cores

    with sharing_cores(threads=True), ThreadPoolExecutor(max_workers=workers) as pool:
        pending: deque = deque()
        try:
            for i, frame in enumerate(frames):
                frame = check(i, frame)
                # (the first frame too: its polarity check runs in this thread while
                # the pool goes on with the next frames; an error stops them)
                fut = pool.submit(G.segment_grains, frame, px_per_mm=ppm, **seg_kw)
                pending.append((i, frame, fut))
                if len(pending) >= 2 * workers:
                    j, f, fut = pending.popleft()
                    yield j, f, fut.result()
            while pending:
                j, f, fut = pending.popleft()
                yield j, f, fut.result()
        finally:
            for _, _, fut in pending:  # stopped early (an error): drop the queued frames
                fut.cancel()


def _check_polarity(frame, seg, ppm, seg_kw, invert, path) -> None:
    from ..grains import polarity_score, segment_grains

    score = polarity_score(seg)
    if score >= _POLARITY_MIN_SCORE:
        return
    other = segment_grains(frame, px_per_mm=ppm, **{**seg_kw, "invert": not invert})
    other_score = polarity_score(other)
    if other_score >= _POLARITY_MIN_SCORE and other_score > score:
        if invert:
            hint = "the grains look brighter than the background: run without --invert"
        else:
            hint = "the grains look darker than the background (wrong polarity): use --invert"
        raise RobotrackError(
            f"{hint} (roundness {score:.2f} as given, {other_score:.2f} inverted)", path=path
        )


#: Median grain-edge width (Gaussian sigma, px) from which the stage warns that the frames
#: are blurred: sharp frames measure 0.65-1.45 px (renders, real slices); the cross-check
#: beds blurred to 1.3 px lose 1.5-2.3 % of their grains, to 1.6-1.9 px 3-10 %
#: (``benchmarks/bench_grains.py robust``).
_BLURRED_EDGE_SIGMA_PX = 1.5

#: Median smoothing (px) from which the stage warns that the frames are noisy: smoothed
#: 1.4 px (noise ~20 % of the grains' level: +25 grey levels, or photon noise of 50
#: photons at full scale) the cross-check beds lose 0.1-3 % of their grains, 1.7 px (the
#: most, noise of 24 % and more: +35, or 30 photons) 2.5-12 %.
_NOISY_SMOOTH_PX = 1.5


#: Fraction of the bright area (grains kept plus regions dropped as larger than the largest
#: grain radius) in dropped regions above which the stage warns: on our renders and the
#: cross-check renderer's at 8-20 px/mm and on the real slices at their own scales it is 0,
#: 2.5 % on one blurred 3-D scan slice; the orbeez slice taken at 8 px/mm instead of 12 (its
#: beads 1.5 times too large in mm) drops 52 %.
_TOO_LARGE_MAX_FRACTION = 0.05


def _nanmedian(values) -> float:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")


def _quality_warnings(edge_sigma_px: float, smooth_px: float) -> list[str]:
    """Warnings for frames too blurred or too noisy for the stated accuracy. The blur is
    the frames' own: the edge width without the part the noise's extra smoothing added
    (sigmas add in quadrature; sharp frames' edges include the light smoothing's 0.8 px)."""
    from ..grains import _SMOOTH_SIGMA_PX

    out = []
    own = edge_sigma_px
    if np.isfinite(smooth_px) and smooth_px > _SMOOTH_SIGMA_PX:
        own = math.sqrt(max(edge_sigma_px**2 - smooth_px**2 + _SMOOTH_SIGMA_PX**2, 0.0))
    if np.isfinite(own) and own >= _BLURRED_EDGE_SIGMA_PX:
        out.append(
            f"the frames are blurred (grain edges {own:.2f} px wide, Gaussian sigma; sharp "
            "frames 0.7-1.45): small touching grains are fused, counts may be several % "
            "low; focus the camera or thin the sheet"
        )
    if np.isfinite(smooth_px) and smooth_px >= _NOISY_SMOOTH_PX:
        out.append(
            f"the frames are noisy (smoothed {smooth_px:.2f} px for their noise): dim grains "
            "may be missed, counts may be several % low; more light or a longer exposure"
        )
    return out


def _robot_speed(heads: list[tuple[float, float, float, float]], onset: float) -> float:
    """Speed of the head along its mean heading, mm/s (least squares); NaN if < 3 frames,
    0 below the onset speed ``onset`` (mm/s)."""
    if len(heads) < 3:
        return float("nan")
    h = np.asarray(heads)
    ang = math.atan2(np.mean(np.sin(h[:, 3])), np.mean(np.cos(h[:, 3])))
    s = h[:, 1] * math.cos(ang) + h[:, 2] * math.sin(ang)
    t = h[:, 0]
    if np.ptp(t) <= 0:
        return float("nan")
    slope = float(np.polyfit(t, s, 1)[0])
    return slope if abs(slope) >= onset else 0.0


def _figures(
    fig_dir: Path,
    frame,
    seg,
    box,
    mean_img,
    series,
    pmap,
    *,
    ppm: float,
    plane_mm,
    map_frame: str,
    has_ref: bool,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import grains as P

    fig_dir.mkdir(parents=True, exist_ok=True)
    det = pd.DataFrame(
        {
            "x_mm": seg.grains["x_px"] / ppm,
            "y_mm": seg.grains["y_px"] / ppm,
            "r_mm": seg.grains["r_px"] / ppm,
        }
    )
    jobs = [
        ("fig4_frame_detections.png", lambda ax: P.plot_detections(frame, det, ppm, box, ax=ax)),
        ("fig4_time_average.png", lambda ax: P.plot_time_average(mean_img, ppm, ax=ax)),
        (
            "fig4_phi_time.png",
            lambda ax: P.plot_phi_time({plane_mm: series}, ax=ax),
        ),
        (
            "fig4_phi_map.png",
            lambda ax: P.plot_phi_map(
                pmap, value="phi_over_phi_o" if has_ref else "area_fraction", frame=map_frame, ax=ax
            ),
        ),
    ]
    for name, draw in jobs:
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        try:
            draw(ax)
            fig.tight_layout()
            fig.savefig(fig_dir / name, dpi=110)
        finally:
            plt.close(fig)


def _reduction(text: str) -> int | str:
    """``--reduction``: "auto" or an integer >= 1 (a bad value is a one-line error)."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise RobotrackError(
            f"--reduction must be 'auto' or an integer >= 1, got {text!r}"
        ) from None


def _floats(n: int):
    return click.FLOAT if n == 1 else click.Tuple([float] * n)


@click.command(
    "grains", help="Detect grains in laser-sheet frames: counts, area fraction and phi/phi_o."
)
@click.argument("recording", type=click.Path(exists=False))
@click.option("--out", "out_dir", required=True, type=click.Path(), help="Output folder.")
@click.option("--px-per-mm", type=float, default=None, help="Image scale, pixels per mm.")
@click.option("--fps", type=float, default=None, help="Frame rate, Hz (default: the file's).")
@click.option(
    "--roi",
    type=_floats(4),
    default=None,
    metavar="X0 Y0 X1 Y1",
    help="Box fixed in the image, mm (default: the whole frame).",
)
@click.option(
    "--follow",
    type=_floats(3),
    default=None,
    metavar="BEHIND_MM LENGTH_MM WIDTH_MM",
    help="Box moving with the robot: centred BEHIND_MM behind the head, rotated with it.",
)
@click.option(
    "--follow-track",
    type=click.Path(),
    default=None,
    help="frames.csv of 'robotrack track' on a back-lit recording of the same run: head and "
    "heading for --follow.",
)
@click.option("--reference", type=click.Path(), default=None, help="Recording of the settled bed.")
@click.option(
    "--reference-roi",
    type=_floats(4),
    default=None,
    metavar="X0 Y0 X1 Y1",
    help="Undisturbed region of the same frames, mm.",
)
@click.option("--invert", is_flag=True, help="Dark grains on a bright field.")
@click.option("--plane-mm", type=float, default=None, help="Laser plane above the robot, mm.")
@click.option("--min-radius", type=float, default=None, help="Smallest section radius, mm.")
@click.option("--max-radius", type=float, default=None, help="Largest section radius, mm.")
@click.option("--map-cell", type=float, default=2.0, show_default=True, help="Map cell, mm.")
@click.option(
    "--method",
    type=click.Choice(["seeded", "watershed"]),
    default="seeded",
    show_default=True,
    help="Splitting of touching grains.",
)
@click.option(
    "--robot/--no-robot",
    default=None,
    help="Look for the robot's dark silhouette (default: yes, unless --plane-mm is not 0).",
)
@click.option(
    "--reduction",
    type=str,
    default="auto",
    show_default=True,
    help="Reduce frames by this integer factor before detection ('auto': by the largest "
    "radius in pixels, none under 22 px; 1: never).",
)
@click.option("--config", type=click.Path(), default=None, help="Config file (TOML).")
@click.option("--no-figures", is_flag=True, help="Skip the figures.")
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Frames segmented in parallel (worker threads; one per core).",
)
def command(
    recording: str,
    out_dir: str,
    px_per_mm: float | None,
    fps: float | None,
    roi,
    follow,
    follow_track,
    reference,
    reference_roi,
    invert: bool,
    plane_mm: float | None,
    min_radius: float | None,
    max_radius: float | None,
    map_cell: float,
    method: str,
    robot: bool | None,
    reduction: str,
    config,
    no_figures: bool,
    jobs: int,
) -> None:
    """Count grains in a box (fixed or following the robot) and compare with a reference."""
    summary = run_grains(
        recording,
        out_dir,
        px_per_mm=px_per_mm,
        roi=roi,
        follow=follow,
        follow_track=follow_track,
        reference=reference,
        reference_roi=reference_roi,
        invert=invert,
        plane_mm=plane_mm,
        fps=fps,
        config=config,
        figures=not no_figures,
        min_radius_mm=min_radius,
        max_radius_mm=max_radius,
        map_cell_mm=map_cell,
        method=method,
        robot=robot,
        workers=jobs,
        reduction=_reduction(reduction),
    )

    def fmt(v):
        return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.3f}"

    if summary.get("warning"):
        click.echo(f"warning: {summary['warning']}", err=True)
    click.echo(
        f"{summary['n_frames']} frames: {fmt(summary['n_grains_mean'])} grains in the box, "
        f"area fraction {fmt(summary['area_fraction_mean'])}, "
        f"phi/phi_o {fmt(summary['phi_over_phi_o_mean'])}, phi {fmt(summary['phi_mean'])} "
        f"-> {out_dir}"
    )
