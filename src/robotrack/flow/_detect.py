"""The flow stage's detection stream: grains (and the robot) found in each frame, in order,
by a small pool of threads (not public).

Each frame is segmented by :func:`robotrack.grains.segment_grains`; with ``follow`` the
robot is found in it by :func:`robotrack.grains.find_robot`; a reduced copy of the frame is
kept for the time-averaged image. Threads, not processes: the segmentation's work is OpenCV
calls and compiled kernels that release the GIL, so threads scale without a worker's
start-up or the frames pickled to it; at most ``2 * jobs`` frames are in flight, so memory
does not grow with the recording.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ..errors import RobotrackError

__all__ = ["Detected", "detect_stream", "detection_radii_mm", "robot_options"]

#: Margin (px) a grain's disc keeps from the frame's edge to be kept.
EDGE_MARGIN_PX = 1.0
#: Resolution of the robot's silhouette samples and of the time-averaged image, mm.
OCCUPANCY_BIN_MM = 0.25


def detection_radii_mm(config: dict[str, Any]) -> tuple[float, float]:
    """Smallest and largest section radius searched for, mm: the grains stage's
    (:func:`robotrack.grains.default_radii_mm`)."""
    from ..grains import default_radii_mm

    return default_radii_mm(config)


def robot_options(config: dict[str, Any]) -> dict[str, Any]:
    """Keywords of :func:`robotrack.grains.find_robot` from the config's robot."""
    rob = config["robot"]
    return {
        "body_half_width_mm": 0.5 * rob["body_diameter_mm"],
        "min_area_mm2": 0.25 * rob["body_diameter_mm"] * rob["length_mm"],
        "head_half_width_mm": 0.5 * rob["magnet_diameter_mm"],
        "model": {
            "length_mm": rob["length_mm"],
            "head_length_mm": rob["magnet_height_mm"],
            "neck_length_mm": rob["neck_length_mm"],
            "head_half_width_mm": 0.5 * rob["magnet_diameter_mm"],
            "neck_half_width_mm": 0.5 * rob["neck_diameter_mm"],
        },
    }


@dataclass
class Detected:
    """One frame's detections: centres ``xy`` (n, 2) and radii ``r`` (n,), mm; the robot's
    ``head`` (x, y, heading rad) or None; its silhouette's samples ``robot_xy`` (m, 2),
    mm relative to the head, or None; the frame reduced to ``small`` (float32) or None."""

    index: int
    shape: tuple[int, int]
    xy: np.ndarray
    r: np.ndarray
    head: tuple[float, float, float] | None = None
    robot_xy: np.ndarray | None = None
    small: np.ndarray | None = None


def _work(
    i: int,
    frame: np.ndarray,
    *,
    ppm: float,
    seg_kw: dict[str, Any],
    roi: tuple[float, float, float, float] | None,
    robot_kw: dict[str, Any] | None,
    small_ppm: float | None,
) -> Detected:
    from ..grains import find_robot, segment_grains

    seg = segment_grains(frame, px_per_mm=ppm, **seg_kw)
    g = seg.grains
    x, y, r = (g[c].to_numpy(float) for c in ("x_px", "y_px", "r_px"))
    h, w = frame.shape
    # (a grain cut by the frame's edge is left out: its centroid is that of the part seen)
    m = EDGE_MARGIN_PX - 0.5
    whole = (x - r >= m) & (x + r <= w - 1 - m) & (y - r >= m) & (y + r <= h - 1 - m)
    xy = np.column_stack([x[whole], y[whole]]) / ppm
    r = r[whole] / ppm
    if roi is not None:
        x0, y0, x1, y1 = roi
        keep = (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
        xy, r = xy[keep], r[keep]
    out = Detected(i, frame.shape, xy, r)
    if robot_kw is not None:
        rob = find_robot(seg, px_per_mm=ppm, **robot_kw)
        if rob is not None:
            out.head = (rob.head_mm[0], rob.head_mm[1], rob.heading_rad)
            if rob.mask is not None:
                step = max(1, int(round(OCCUPANCY_BIN_MM * ppm)))
                ys, xs = np.nonzero(rob.mask[::step, ::step])
                out.robot_xy = np.column_stack([xs, ys]) * (step / ppm) - rob.head_mm
    if small_ppm is not None:
        h, w = frame.shape
        k = small_ppm / ppm
        size = (max(1, round(w * k)), max(1, round(h * k)))
        f = frame.astype(np.float32)
        out.small = f if k == 1 else cv2.resize(f, size, interpolation=cv2.INTER_AREA)
    return out


def _checked(frames: Iterable, path) -> Iterator[tuple[int, np.ndarray]]:
    shape = None
    for i, frame in enumerate(frames):
        frame = np.asarray(frame)
        if frame.ndim != 2:
            raise RobotrackError(f"frame {i} is not a 2-D grey image", path=path)
        if shape is None:
            shape = frame.shape
        elif frame.shape != shape:
            raise RobotrackError(f"frame {i} has a different size", path=path)
        yield i, frame


def detect_stream(
    frames: Iterable,
    *,
    ppm: float,
    seg_kw: dict[str, Any],
    roi: tuple[float, float, float, float] | None = None,
    robot_kw: dict[str, Any] | None = None,
    small_ppm: float | None = None,
    jobs: int = 1,
    path=None,
) -> Iterator[Detected]:
    """The frames' :class:`Detected`, in order; ``jobs`` threads (1: in this one).

    While the pool runs, OpenCV's threads are set to 1 and the GIL's switch interval to
    0.5 ms (both restored afterwards), as in the grains stage.
    """
    kw = {"ppm": ppm, "seg_kw": seg_kw, "roi": roi, "robot_kw": robot_kw, "small_ppm": small_ppm}
    if jobs <= 1:
        for i, frame in _checked(frames, path):
            yield _work(i, frame, **kw)
        return
    from concurrent.futures import ThreadPoolExecutor

    from .._cores import sharing_cores

    with sharing_cores(threads=True), ThreadPoolExecutor(max_workers=jobs) as pool:
        pending: deque = deque()
        try:
            for i, frame in _checked(frames, path):
                pending.append(pool.submit(_work, i, frame, **kw))
                if len(pending) >= 2 * jobs:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for fut in pending:  # stopped early (an error): drop the queued frames
                fut.cancel()


def small_scale(ppm: float) -> float:
    """Scale of the time-averaged image, px/mm: the frames' up to 1 / OCCUPANCY_BIN_MM."""
    return min(float(ppm), 1.0 / OCCUPANCY_BIN_MM) if math.isfinite(ppm) else 1.0
