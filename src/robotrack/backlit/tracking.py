"""Streaming per-frame tracking of the robot over a recording.

:func:`track` walks the frames once, in order, and keeps only the small per-frame results
(the centerline, a flag), so memory does not grow with the recording except for those rows.
Per frame it

1. computes the background-normalised darkness (:mod:`robotrack.backlit.background`) in a region of
   interest: the previous silhouette's box grown by ``roi_margin_mm`` (the whole frame when
   the robot is not known yet or was lost);
2. segments the robot (:mod:`robotrack.backlit.segment`), choosing it among the components by size
   and continuity with the previous frame;
3. extracts the sub-pixel centerline (:mod:`robotrack.backlit.skeleton`) and orders it head→tail:
   by continuity with the previous centerline while the robot is followed, and by the
   head-likeness of the ends (the magnet end is wider and darker) when a chain of followed
   frames starts. After the pass, every chain is turned as a whole (so the head never flips
   within a chain): by its frames' majority when the ends' width x darkness contrast is
   decisive ("magnet"), else so that the head leads the centroid's travel ("motion"; a
   worm's ends look alike), else by the majority anyway ("fallback");
4. flags failures instead of producing garbage: ``no_robot``, ``touches_border`` (the
   silhouette touches the frame's edge, so part of the robot may be outside),
   ``self_contact`` (a hole enclosed by the body), ``no_centerline`` and ``bad_length``
   (length far from the run's median, e.g. merged with debris). Gaps of at most
   ``max_interpolated_frames`` failed frames between tracked frames are filled by linear
   interpolation and flagged ``interpolated:<reason>``.

The background is estimated before the pass from an evenly spaced subsample of frames
(random access), unless one is given.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from .._cores import sharing_cores
from . import background as _bg
from . import segment as _seg
from . import skeleton as _sk
from ._kernels import _mean_distances

__all__ = ["HEAD_HINTS", "HEAD_RULES", "TrackResult", "estimate_scale", "track"]

#: Allowed values of the ``head`` option.
HEAD_HINTS = ("auto", "left", "right", "up", "down")
#: How ``workers > 1`` run: worker processes forked from a server that has imported the
#: tracker (~0.7 s of a core, overlapping the background estimate), or threads of this
#: process (nothing to start, but the per-frame Python holds the GIL about a third of the
#: time: on two cores they gained 1.1-1.6x where processes gain ~1.9x).
EXECUTORS = ("auto", "process", "thread")
#: "auto": processes from this many frames per stream, else threads (a fresh process pays
#: ~0.7 s of a core for the workers' fork server, which threads lose to the GIL only over
#: a few thousand frames; below ~600 a worker would hardly be up before the end)
PROCESS_MIN_FRAMES_PER_STREAM = 2500

FLAG_OK = "ok"

#: Values of ``info["head_rule"]``: which rule ordered the (longest) chain head→tail.
HEAD_RULES = ("magnet", "motion", "fallback", "user", "none")
#: Frames at the start of a chain over which the ends' contrast is measured.
HEAD_CONTRAST_FRAMES = 20
#: The wider/darker rule is decisive when the median log(head score / tail score) over those
#: frames is at least this (a 35 % width x darkness contrast; a worm's ends: ~0.1, the
#: robot's magnet: ~0.7, a zebrafish's head: > 2) ...
MAGNET_MIN_LOG_CONTRAST = 0.3
#: ... and at least this fraction of those frames agree on which end it is.
MAGNET_MIN_AGREEMENT = 0.75
#: Clear net travel: the centroid moved at least this many body lengths from the chain's start.
MOTION_MIN_TRAVEL_LENGTHS = 0.2
#: The leading end decides when the mean cosine between the tail→head chord and the travel
#: over the frames up to clear travel is at least this (else: fallback to wider/darker).
MOTION_MIN_COS = 0.3


@dataclass
class TrackResult:
    """Per-frame tracking results (pixel units; see :func:`track`).

    Attributes
    ----------
    points_px : ndarray (T, n_points, 2)
        Centerline ``(x, y)`` = (column, row) at pixel centres, head→tail, pixels; NaN where
        the frame is neither tracked nor interpolated.
    tracked : ndarray of bool (T,)
        The centerline was measured in this frame (not interpolated).
    flags : list of str (T,)
        ``"ok"`` or the reason the frame failed; ``"interpolated:<reason>"`` when filled.
    length_px : ndarray (T,)
        Centerline arc length, pixels (NaN when not available).
    background : ndarray (h, w)
        The background used, grey levels.
    info : dict
        Thresholds, number of chains and head decisions, etc. (JSON-serialisable).
    """

    points_px: np.ndarray
    tracked: np.ndarray
    flags: list[str]
    length_px: np.ndarray
    background: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.tracked.size)

    @property
    def valid(self) -> np.ndarray:
        """Frames with a centerline (tracked or interpolated)."""
        return np.isfinite(self.points_px[:, 0, 0])


def _blur_sigma(d_px: float) -> float:
    return float(np.clip(0.08 * d_px, 0.7, 2.0))


def _gauss(img: np.ndarray, sigma: float) -> np.ndarray:
    return cv2.GaussianBlur(img, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REPLICATE)


def _load_background(
    frames: Sequence[np.ndarray],
    n_samples: int,
    fill_px: int,
    min_area_px: float = 0.0,
    d_px: float | None = None,
) -> np.ndarray:
    idx = _bg.sample_indices(len(frames), n_samples=n_samples)
    stack = np.stack([np.asarray(frames[int(i)]) for i in idx])  # native dtype: faster sort
    bg = _bg.estimate_background(
        stack, method="auto", fill_size_px=fill_px, min_fill_area_px=min_area_px
    )
    if d_px is None:
        return bg
    # second pass: the median of the samples in which the robot does not cover a pixel
    # (masks grown by the blur and 0.15 body diameter)
    sigma = _blur_sigma(d_px)
    # (dark patches narrower than 3 px are noise, not the robot)
    return _bg.mask_background(stack, bg, margin_px=0.15 * d_px, blur_sigma_px=sigma,
                               speck_px=3)  # fmt: skip


def _min_area_px(px_per_mm: float, body_diameter_mm: float, length_mm: float) -> float:
    """Smallest silhouette taken for the robot, pixels (also the smallest dark patch of the
    background that is filled as a static robot rather than kept as dust)."""
    return max(15.0, 0.08 * length_mm * body_diameter_mm * px_per_mm * px_per_mm)


def estimate_scale(
    frames: Sequence[np.ndarray],
    *,
    length_mm: float,
    background: np.ndarray | None = None,
    n_samples: int = 9,
) -> float:
    """Image scale from the robot's known length: median skeleton length / ``length_mm``.

    Parameters
    ----------
    frames : sequence of 2-D arrays
        The recording (random access).
    length_mm : float
        The robot's length, mm.
    background : ndarray, optional
        Background grey levels; estimated when omitted.
    n_samples : int
        Number of evenly spaced frames measured.

    Returns
    -------
    float
        Pixels per mm.

    Raises
    ------
    ValueError
        When the robot is not found in any of the sampled frames.
    """
    h, w = np.asarray(frames[0]).shape
    bgd = background if background is not None else _load_background(frames, 41, max(h, w) // 8)
    lengths = []
    for i in _bg.sample_indices(len(frames), n_samples=n_samples):
        frame = np.asarray(frames[int(i)])
        d = _gauss(_bg.darkness(frame, bgd, gain=_bg.frame_gain(frame, bgd)), 1.0)
        th = _seg.auto_thresholds(d)
        seg = _seg.segment(d, th, min_area_px=20)
        if seg is None or seg.touches_edge:
            continue
        cl = _sk.extract_centerline(seg.mask, d, offset=seg.box[:2], n_points=50)
        if cl is not None:
            lengths.append(cl.length_px)
    if not lengths:
        raise ValueError("the robot was not found in the sampled frames")
    return float(np.median(lengths) / length_mm)


class _Tracker:
    def __init__(self, *, shape, background, px_per_mm, body_diameter_mm, length_mm,
                 head_diameter_mm, roi_margin_mm, n_points, head,
                 allow_border=False) -> None:  # fmt: skip
        self.allow_border = bool(allow_border)
        self.H, self.W = shape
        self.bg = background
        self.inv_bg = (1.0 / background).astype(np.float32)
        k = float(px_per_mm)
        self.k = k
        self.d_px = body_diameter_mm * k
        self.L_px = length_mm * k
        self.sigma = _blur_sigma(self.d_px)
        self.min_area = _min_area_px(k, body_diameter_mm, length_mm)
        self.max_area = 6.0 * self.L_px * max(head_diameter_mm, body_diameter_mm) * k
        self.margin = int(np.ceil(roi_margin_mm * k))
        # the window's margin follows how far the silhouette's box moves from frame to
        # frame (twice the largest recent move plus half a diameter, at least a diameter),
        # up to roi_margin_mm; unknown at first: the full margin
        self.box_motion: float | None = None
        self.n_points = n_points
        self.head = head
        self.thresholds: _seg.Thresholds | None = None
        self.prev_box: tuple[int, int, int, int] | None = None
        self.prev_centroid: tuple[float, float] | None = None
        self.prev_area: float | None = None
        self.prev_points: np.ndarray | None = None
        self.prev_age = 0
        self.chain = -1

    # ------------------------------------------------------------------------------------
    def _dark(self, frame: np.ndarray, gain: float, box: tuple[int, int, int, int]):
        r0, c0, r1, c1 = box
        d = _bg.darkness(frame[r0:r1, c0:c1], self.inv_bg[r0:r1, c0:c1], gain=gain, reciprocal=True)
        return _gauss(d, self.sigma)

    def _window_margin(self) -> int:
        if self.box_motion is None:
            return self.margin
        want = 2.0 * self.box_motion + 0.5 * self.d_px
        return int(min(self.margin, np.ceil(max(want, self.d_px))))

    def _roi(self) -> tuple[int, int, int, int]:
        if self.prev_box is None:
            return (0, 0, self.H, self.W)
        r0, c0, r1, c1 = self.prev_box
        m = self._window_margin()
        return (max(r0 - m, 0), max(c0 - m, 0), min(r1 + m, self.H), min(c1 + m, self.W))

    def _find(self, frame: np.ndarray, gain: float):
        roi = self._roi()
        full = roi == (0, 0, self.H, self.W)
        for attempt in range(2):
            d = self._dark(frame, gain, roi)
            if self.thresholds is None:
                th0 = _seg.auto_thresholds(d)
                seg0 = _seg.segment(d, th0, min_area_px=self.min_area, max_area_px=self.max_area)
                if seg0 is None:
                    return None, d, roi
                # thresholds again in a window around the robot (body contrast dominates)
                r0, c0, r1, c1 = seg0.box
                m = self.margin
                win = d[max(r0 - m, 0) : r1 + m, max(c0 - m, 0) : c1 + m]
                th = _seg.auto_thresholds(win)
            else:
                th = self.thresholds
            prev = None
            if self.prev_centroid is not None and not full:
                prev = (self.prev_centroid[0] - roi[1], self.prev_centroid[1] - roi[0])
            seg = _seg.segment(
                d, th, min_area_px=self.min_area, max_area_px=self.max_area,
                previous=prev, previous_area_px=self.prev_area,
            )  # fmt: skip
            if seg is not None:
                sr0, sc0, sr1, sc1 = seg.box
                at_roi_edge = seg.touches_edge
                at_frame_edge = (
                    (sr0 == 0 and roi[0] == 0)
                    or (sc0 == 0 and roi[1] == 0)
                    or (sr1 >= d.shape[0] and roi[2] == self.H)
                    or (sc1 >= d.shape[1] and roi[3] == self.W)
                )
                if at_roi_edge and not at_frame_edge and not full:
                    roi, full = (0, 0, self.H, self.W), True
                    continue
                seg.touches_edge = bool(at_frame_edge)
                if self.thresholds is None:
                    self.thresholds = th
                return seg, d, roi
            if full or attempt == 1:
                return None, d, roi
            roi, full = (0, 0, self.H, self.W), True
        return None, None, roi

    # ------------------------------------------------------------------------------------
    def step(self, frame: np.ndarray) -> dict[str, Any]:
        gain = _bg.frame_gain(frame, self.bg)
        seg, d, roi = self._find(frame, gain)
        out: dict[str, Any] = {
            "flag": FLAG_OK, "points": None, "length": np.nan, "vote": 0, "contrast": 0.0
        }  # fmt: skip
        self.prev_age += 1
        if seg is None:
            out["flag"] = "no_robot"
            self._lose()
            return out
        r0, c0 = roi[0], roi[1]
        sr0, sc0, sr1, sc1 = seg.box
        box = (sr0 + r0, sc0 + c0, sr1 + r0, sc1 + c0)
        if self.prev_box is not None:
            move = float(max(abs(a - b) for a, b in zip(box, self.prev_box)))
            # the largest recent move, forgotten slowly (a cycle of a slow stroke)
            self.box_motion = move if self.box_motion is None else max(move, 0.97 * self.box_motion)
        self.prev_box = box
        self.prev_centroid = (seg.centroid[0] + c0, seg.centroid[1] + r0)
        self.prev_area = float(seg.area_px)
        if seg.touches_edge:
            out["flag"] = "touches_border"
            if not self.allow_border:
                return out
        if seg.hole_area_px > max(4.0, 0.25 * self.d_px**2):
            out["flag"] = "self_contact"
            return out
        cl = _sk.extract_centerline(seg.mask, d, offset=(sr0, sc0), n_points=self.n_points)
        if cl is None:
            out["flag"] = "no_centerline"
            return out
        pts = cl.points + np.array([c0, r0], float)
        morph_first = cl.end_scores[0] >= cl.end_scores[1]
        if self.prev_points is not None and self.prev_age <= 10:
            direct, rev = _mean_distances(pts, self.prev_points)
            first_is_head = direct <= rev
        else:
            self.chain += 1
            first_is_head = self._initial_head(pts, morph_first)
        if not first_is_head:
            pts = pts[::-1]
        out["vote"] = 1 if first_is_head == morph_first else -1
        s0, s1 = (max(float(v), 1e-9) for v in cl.end_scores)
        out["contrast"] = float(np.log(s0 / s1)) * (1.0 if first_is_head else -1.0)
        out["chain"] = self.chain
        out["points"] = pts
        out["length"] = cl.length_px
        self.prev_points = pts
        self.prev_age = 0
        return out

    def _initial_head(self, pts: np.ndarray, morph_first: bool) -> bool:
        a, b = pts[0], pts[-1]
        if self.head == "left":
            return bool(a[0] <= b[0])
        if self.head == "right":
            return bool(a[0] >= b[0])
        if self.head == "up":
            return bool(a[1] <= b[1])
        if self.head == "down":
            return bool(a[1] >= b[1])
        return morph_first

    def _lose(self) -> None:
        self.prev_box = None
        self.box_motion = None
        self.prev_centroid = None
        self.prev_area = None


def track(
    frames: Sequence[np.ndarray],
    *,
    px_per_mm: float,
    body_diameter_mm: float = 1.63,
    length_mm: float = 32.0,
    head_diameter_mm: float = 3.26,
    n_points: int = 50,
    max_interpolated_frames: int = 3,
    roi_margin_mm: float = 8.0,
    background: np.ndarray | None = None,
    head: str = "auto",
    n_background: int = 41,
    length_tolerance: float = 0.2,
    workers: int = 1,
    allow_border: bool = False,
    executor: str = "auto",
) -> TrackResult:
    """Track the robot in every frame of a recording.

    Parameters
    ----------
    frames : sequence of 2-D arrays
        The recording: ``len``, random access (background subsample) and iteration (the
        pass). A :class:`robotrack.readers.Recording` or an ``(T, h, w)`` array.
    px_per_mm : float
        Image scale, pixels per mm.
    body_diameter_mm, length_mm, head_diameter_mm : float
        Robot dimensions, mm (plausible silhouette areas, smoothing scale).
    n_points : int
        Centerline points, head (0) to tail (n_points - 1).
    max_interpolated_frames : int
        Longest run of failed frames between tracked ones that is filled by interpolation.
    roi_margin_mm : float
        Margin of the search window around the previous silhouette, mm.
    background : ndarray (h, w), optional
        Back-light grey levels (e.g. from a background recording); estimated when omitted.
    head : {"auto", "left", "right", "up", "down"}
        How the head is chosen for each chain of followed frames. "auto": the wider,
        darker end (the magnet) when the ends' contrast is decisive over the chain's first
        frames, else the end that leads the centroid's travel, else (no clear travel) the
        wider, darker end; ``info["head_rule"]`` says which ("magnet", "motion",
        "fallback"; "user" for a side hint, "none" when nothing was tracked). A side:
        the end nearer that side of the image when a chain starts.
    n_background : int
        Frames in the background subsample.
    length_tolerance : float
        Frames whose length differs from the run's median by more than this fraction are
        flagged ``bad_length``.
    workers : int
        Parallel streams: the recording is cut into chunks (at least 150 frames, up to four
        per stream) tracked in parallel, each stream taking the next chunk when it is free
        (each reopens the file, or gets its part of an in-memory array), joined by
        continuity; this thread is one of the streams. 1 = a single streaming pass. Used
        only when there are at least 150 frames per stream.
    allow_border : bool
        Measure the centerline even when the silhouette touches the frame's edge (e.g. an
        animal whose snout is cut by the frame); such frames keep the flag
        ``touches_border`` but count as tracked. By default they are failures.
    executor : {"auto", "process", "thread"}
        What the other streams are (:data:`EXECUTORS`): worker processes forked from a
        server that imports the tracker once (~0.7 s of a core; a worker joins in when it
        is up), or threads of this process (nothing to start; the GIL limits them).
        "auto": processes from :data:`PROCESS_MIN_FRAMES_PER_STREAM` frames per stream,
        else threads.

    Returns
    -------
    TrackResult
    """
    if head not in HEAD_HINTS:
        raise ValueError(f"head must be one of {HEAD_HINTS}, got {head!r}")
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    n = len(frames)
    if n == 0:
        raise ValueError("the recording has no frames")
    first = np.asarray(frames[0])
    if first.ndim != 2:
        raise ValueError(f"frames must be 2-D grey images, got shape {first.shape}")
    shape = first.shape
    fill_px = int(np.ceil(2.5 * max(head_diameter_mm, body_diameter_mm) * px_per_mm)) | 1
    workers = max(1, int(workers))
    source = _source(frames)
    parallel = workers > 1 and n >= 150 * workers and source is not None
    if executor == "auto":
        executor = "process" if n >= PROCESS_MIN_FRAMES_PER_STREAM * workers else "thread"
    # this thread is one of the streams: workers - 1 others. Worker processes are started
    # first (from a thread: starting the fork server blocks until it has imported the
    # tracker), so that they import while this one estimates the background
    starter = _PoolStarter(workers - 1) if parallel and executor == "process" else None
    pool = None
    if parallel and executor == "thread":
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(max_workers=workers - 1, thread_name_prefix="robotrack-track")
    t0 = time.perf_counter()
    try:
        if starter is not None:
            starter.start()
        if background is None:
            # a dark patch smaller than the smallest silhouette is static dust, not the robot
            min_area = _min_area_px(px_per_mm, body_diameter_mm, length_mm)
            background = _load_background(
                frames, n_background, fill_px, min_area, d_px=body_diameter_mm * px_per_mm
            )
        else:
            background = np.maximum(np.asarray(background, dtype=np.float32), 1e-3)
            if background.shape != shape:
                raise ValueError(
                    f"background shape {background.shape} differs from the frames' {shape}"
                )
        t_background = time.perf_counter() - t0
        # the worker processes join the pass when they are up (this thread starts at once)
        streams = starter if starter is not None else pool
        res = _track(frames, streams, source, shape, background, n, workers, px_per_mm=px_per_mm,
                      body_diameter_mm=body_diameter_mm, length_mm=length_mm,
                      head_diameter_mm=head_diameter_mm, n_points=n_points,
                      max_interpolated_frames=max_interpolated_frames,
                      roi_margin_mm=roi_margin_mm, head=head,
                      length_tolerance=length_tolerance, allow_border=allow_border)  # fmt: skip
        res.info["timing_s"] = {"background": round(t_background, 4), **res.info["timing_s"]}
        if starter is not None and starter.error is not None:  # this process did it all
            res.info["worker_error"] = f"{type(starter.error).__name__}: {starter.error}"
        return res
    finally:
        # every job is done (or failed) here. A worker process still starting is waited for
        # (a process exiting under a starting worker makes it print a traceback); "auto"
        # uses processes only for recordings long enough for them to be up well before
        if starter is not None:
            starter.join()
            pool = starter.pool
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


class _PoolStarter(threading.Thread):
    """Creates the worker pool in the background; :meth:`when_ready` hands it on. When it
    cannot be created, nobody gets it and this process does all the work."""

    def __init__(self, workers: int) -> None:
        super().__init__(name="robotrack-pool-starter", daemon=True)
        self.workers = workers
        self.pool = None
        self.error: BaseException | None = None
        self.ready: list = []  # a warm-up future per worker: done once it is up
        self._lock = threading.Lock()
        self._created = False
        self._waiting: list = []

    def when_ready(self, fn) -> None:
        """Call ``fn(pool, ready_futures)`` once the pool exists (now, if it does); not at
        all if it could not be created."""
        with self._lock:
            if not self._created:
                self._waiting.append(fn)
                return
        if self.pool is not None:
            fn(self.pool, self.ready)

    def run(self) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        try:
            # "forkserver": forking this process (OpenCV and reader threads may be running)
            # can deadlock; a fork server that has imported the tracker (and SciPy's
            # BLAS/LAPACK for its kernels) forks workers cheaply (each spawned process would
            # import numpy, OpenCV, SciPy and the tracker anew)
            if "forkserver" in mp.get_all_start_methods():
                ctx = mp.get_context("forkserver")
                ctx.set_forkserver_preload(["robotrack._preload"])
            else:  # Windows: no fork server
                ctx = mp.get_context("spawn")
            self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
            # spawns the processes now; each finished warm-up says a worker is ready (jobs
            # are given to the pool only then: a job queued for a process that is still
            # starting could not be taken back when this process runs out of work first)
            self.ready = [self.pool.submit(_warm_up) for _ in range(self.workers)]
        except BaseException as exc:  # noted in the result's info; this process does it all
            self.error = exc
        with self._lock:
            self._created = True
            waiting, self._waiting = self._waiting, []
        if self.pool is not None:
            for fn in waiting:
                fn(self.pool, self.ready)


def _warm_up() -> None:
    cv2.setNumThreads(1)


def _track(frames, pool, source, shape, background, n, workers, *, px_per_mm, body_diameter_mm,
           length_mm, head_diameter_mm, n_points, max_interpolated_frames, roi_margin_mm, head,
           length_tolerance, allow_border) -> TrackResult:  # fmt: skip
    tracker_kw = dict(
        shape=shape, px_per_mm=px_per_mm, body_diameter_mm=body_diameter_mm,
        length_mm=length_mm, head_diameter_mm=head_diameter_mm, roi_margin_mm=roi_margin_mm,
        n_points=n_points, head=head, allow_border=allow_border,
    )  # fmt: skip
    t0 = time.perf_counter()
    if pool is not None:
        pts, lengths, flags, contrast, chains, n_chains, thresholds, chunk_times = _track_parallel(
            frames, pool, source, background, tracker_kw, n, workers
        )
    else:
        tracker = _Tracker(background=background, **tracker_kw)
        out = _run_chunk(tracker, frames, 0, n)
        pts, lengths, flags, contrast, chains = out
        n_chains, thresholds = tracker.chain + 1, tracker.thresholds
        chunk_times = None
    t_pass = time.perf_counter() - t0
    tracked = np.isfinite(lengths)
    # Head/tail: each chain is turned as a whole (never a flip inside a chain).
    rules, turned = _orient_chains(pts, chains, contrast, head)
    # Length outliers.
    if tracked.any():
        med = float(np.median(lengths[tracked]))
        bad = tracked & (np.abs(lengths - med) > length_tolerance * med)
        for i in np.flatnonzero(bad):
            flags[i] = "bad_length"
        pts[bad] = np.nan
        lengths[bad] = np.nan
        tracked &= ~bad
    else:
        med = float("nan")
    n_interp = _interpolate(pts, lengths, tracked, flags, int(max_interpolated_frames))
    th = thresholds
    info = {
        "thresholds": None
        if th is None
        else {"low": th.low, "high": th.high, "noise": th.noise, "body_contrast": th.body_contrast},
        "n_chains": int(n_chains),
        "chains_turned": int(turned),
        "head_rule": _main_rule(rules, chains),
        "head_rules": [
            {"chain": int(c), "n_frames": int(np.sum(chains == c)), **r} for c, r in rules.items()
        ],
        "median_length_px": med,
        "n_interpolated": int(n_interp),
        "blur_sigma_px": _blur_sigma(body_diameter_mm * px_per_mm),
        "workers": workers if pool is not None else 1,
        # "process" / "thread" (None: one stream)
        "executor": None
        if pool is None
        else ("process" if isinstance(pool, _PoolStarter) else "thread"),  # fmt: skip
        # wall-clock seconds: the background estimate and the per-frame pass (decoding
        # included; with workers, from handing out the chunks to joining them)
        # (and per worker chunk: its frames, CPU and wall seconds)
        "timing_s": {
            "frame_pass": round(t_pass, 4),
            **({"chunks": chunk_times} if chunk_times else {}),
        },
    }
    return TrackResult(pts, tracked, flags, lengths, background, info)


def _run_chunk(tracker: _Tracker, frames, a: int, b: int):
    """Track frames ``a..b-1`` with ``tracker``; per-frame arrays of the chunk."""
    m = b - a
    pts = np.full((m, tracker.n_points, 2), np.nan)
    lengths = np.full(m, np.nan)
    flags = ["no_frame"] * m
    contrast = np.zeros(m)  # log(head score / tail score) as oriented in the pass
    chains = np.full(m, -1, int)
    it = iter(frames) if (a == 0 and b == len(frames)) else iter(frames[a:b])
    for j, frame in enumerate(it):
        if j >= m:
            break
        res = tracker.step(np.asarray(frame))
        flags[j] = res["flag"]
        if res["points"] is not None:
            pts[j] = res["points"]
            lengths[j] = res["length"]
            contrast[j] = res["contrast"]
            chains[j] = res["chain"]
    return pts, lengths, flags, contrast, chains


def _source(frames) -> tuple[str, Any] | None:
    """How a worker process gets the frames: reopen the file, or a pickled array chunk."""
    path = getattr(frames, "path", None)
    if path is not None and hasattr(frames, "fps"):
        # (a view of a recording: the file's frames it shows)
        indices = getattr(frames, "_indices", range(len(frames)))
        return ("path", (str(path), getattr(frames, "fps", None), indices))
    if isinstance(frames, np.ndarray):
        return ("array", None)
    return None


class _Readers:
    """The recording each stream (thread) keeps open from one of its chunks to the next:
    reopening costs a video ~20 ms (its frame count is checked) and the skip to the chunk's
    first frame then starts from the file's beginning. :meth:`close` closes those it opened.
    """

    def __init__(self) -> None:
        self._local = threading.local()
        self._lock = threading.Lock()
        self._opened: list = []

    def lend(self, recording) -> None:
        """This thread reads ``recording`` (already open, not closed here) for its chunks."""
        self._local.rec = recording

    def get(self, path: str, fps: float | None, indices: range):
        """The recording ``path`` as the view of the file's frames ``indices``."""
        rec = getattr(self._local, "rec", None)
        if rec is None or str(rec.path) != path:
            from ..readers import open_recording

            rec = open_recording(path, fps=fps)
            self._local.rec = rec
            with self._lock:
                self._opened.append(rec)
        if rec._indices != indices:
            rec = rec[:]  # a view sharing the open file
            rec._indices = indices
        return rec

    def close(self) -> None:
        with self._lock:
            opened, self._opened = self._opened, []
        for rec in opened:
            rec.close()

    def __enter__(self) -> _Readers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: a worker process's readers (closed with the process, which ends with the pool)
_WORKER_READERS = _Readers()


def _chunk_worker(args):
    """A chunk in a worker process (OpenCV single-threaded: the processes share the cores)."""
    cv2.setNumThreads(1)
    return _chunk(args, _WORKER_READERS)


def _chunk(args, readers: _Readers):
    source, kind, a, b, background, tracker_kw, thresholds = args
    cpu0, wall0 = time.thread_time(), time.perf_counter()
    tracker = _Tracker(background=background, **tracker_kw)
    tracker.thresholds = thresholds
    if kind == "path":
        path, fps, indices = source
        out = _run_chunk(tracker, readers.get(path, fps, indices), a, b)
    else:  # the chunk itself was sent
        out = _run_chunk(tracker, source, 0, len(source))
    timing = {"first_frame": a, "frames": b - a, "pid": os.getpid(),
              "thread": threading.current_thread().name,
              "cpu_s": round(time.thread_time() - cpu0, 4),
              "wall_s": round(time.perf_counter() - wall0, 4)}  # fmt: skip
    return (*out, tracker.chain + 1, timing)


def _track_parallel(frames, pool, source, background, tracker_kw, n, workers):
    kind, src = source
    # thresholds from the start of the run, shared by all chunks
    probe = _Tracker(background=background, **tracker_kw)
    for i in range(min(n, 25)):
        probe.step(np.asarray(frames[i]))
        if probe.thresholds is not None:
            break
    # more chunks than processes, handed out one at a time as each finishes (this process
    # starts before the workers are up, and the processes share the cores with the
    # checksum): nobody waits long for a slower one at the end
    n_chunks = int(np.clip(n // 150, workers, 4 * workers))
    bounds = np.linspace(0, n, n_chunks + 1).round().astype(int)
    jobs = []
    for j in range(n_chunks):
        a, b = int(bounds[j]), int(bounds[j + 1])
        chunk = src if kind == "path" else np.asarray(frames[a:b])
        jobs.append((chunk, kind, a, b, background, tracker_kw, probe.thresholds))
    with _Readers() as readers:
        if kind == "path":
            readers.lend(frames)  # this thread reads the caller's recording
        parts = _run_chunks(pool, jobs, workers - 1, readers)
    pts = np.concatenate([p[0] for p in parts])
    lengths = np.concatenate([p[1] for p in parts])
    flags = [f for p in parts for f in p[2]]
    contrast = np.concatenate([p[3] for p in parts])
    chains = []
    offset = 0
    for p in parts:
        c = p[4].copy()
        c[c >= 0] += offset
        chains.append(c)
        offset += p[5]
    chains = np.concatenate(chains)
    # join the chains across the chunk boundaries by continuity (as the serial pass would)
    for j in range(1, n_chunks):
        cut = int(bounds[j])
        before = np.flatnonzero(chains[:cut] >= 0)
        after = np.flatnonzero(chains[cut:] >= 0)
        if before.size == 0 or after.size == 0:
            continue
        i1, i2 = int(before[-1]), cut + int(after[0])
        if i2 - i1 > 10:
            continue
        c1, c2 = chains[i1], chains[i2]
        direct = np.mean(np.hypot(*(pts[i2] - pts[i1]).T))
        rev = np.mean(np.hypot(*(pts[i2][::-1] - pts[i1]).T))
        sel = chains == c2
        if rev < direct:
            pts[sel] = pts[sel][:, ::-1]
            contrast[sel] = -contrast[sel]
        chains[sel] = c1
    n_chains = len(np.unique(chains[chains >= 0]))
    return pts, lengths, flags, contrast, chains, n_chains, probe.thresholds, [p[6] for p in parts]


def _run_chunks(pool, jobs: list, n_procs: int, readers: _Readers) -> list:
    """Results of ``_chunk`` for every job: the ``n_procs`` workers of ``pool`` (threads or
    processes) and this thread take the next job as soon as they are free (each worker has
    at most one job queued). A job whose worker died (a broken pool: a process killed, out
    of memory) is done here instead; any other error is raised. This thread and worker
    threads read through ``readers`` (processes through their own)."""
    from concurrent.futures import BrokenExecutor, ThreadPoolExecutor

    cond = threading.Condition()
    state = {"next": 0, "finished": 0}
    parts: list = [None] * len(jobs)
    errors: list[BaseException] = []
    retry: list[int] = []  # jobs of a broken pool, for this thread

    def take(*, here: bool = False) -> int | None:
        with cond:
            if errors:
                return None
            if here and retry:
                return retry.pop()
            j = state["next"]
            if j >= len(jobs):
                return None
            state["next"] = j + 1
            return j

    def finish(j: int, part=None, error: BaseException | None = None) -> None:
        with cond:
            parts[j] = part
            if error is not None:
                errors.append(error)
            state["finished"] += 1
            cond.notify_all()

    # threads share this process's OpenCV settings (single-threaded below); processes set
    # their own
    threads = isinstance(pool, ThreadPoolExecutor)
    fn = _chunk_worker if not threads else (lambda job: _chunk(job, readers))  # or a starter

    def submit(executor) -> None:
        j = take()
        if j is None:
            return
        try:
            fut = executor.submit(fn, jobs[j])
        except BaseException:  # pool broken or shut down: this thread does the job
            give_back(j)
            return
        fut.add_done_callback(lambda f, j=j: done(f, j, executor))

    def give_back(j: int) -> None:
        with cond:
            retry.append(j)
            cond.notify_all()

    def done(fut, j: int, executor) -> None:
        exc = None if fut.cancelled() else fut.exception()
        if fut.cancelled() or isinstance(exc, BrokenExecutor):
            give_back(j)  # and this worker takes no more
            return
        finish(j, None if exc else fut.result(), exc)
        submit(executor)

    def attach(executor, ready) -> None:  # worker processes: each takes a job once it is up
        for fut in ready:
            fut.add_done_callback(lambda f: submit(executor))

    with sharing_cores(threads=threads):
        if isinstance(pool, _PoolStarter):
            pool.when_ready(attach)
        else:
            for _ in range(n_procs):
                submit(pool)
        while True:
            j = take(here=True)
            if j is None:  # nothing left to start: wait for the workers' jobs (or retries)
                with cond:
                    cond.wait_for(lambda: state["finished"] >= state["next"] or retry or errors)
                    if not retry or errors:
                        break
                continue
            try:
                finish(j, _chunk(jobs[j], readers))
            except BaseException as exc:
                finish(j, error=exc)
    if errors:
        raise errors[0]
    return parts


def _orient_chains(pts, chains, contrast, head: str):
    """Turn each chain as a whole so that its first point is the head (``pts`` in place).

    ``head`` other than "auto": the user's side hint already decided (rule "user").
    "auto": "magnet" when the ends' width x darkness contrast over the chain's first
    :data:`HEAD_CONTRAST_FRAMES` frames is decisive (then the majority of the chain's frames
    says which end); else "motion": the end that leads the centroid's travel (up to the
    first frame with clear net travel); else "fallback": the majority of the frames' wider,
    darker end. Returns ``({chain: {"rule": ..., statistics}}, n_turned)``.
    """
    rules: dict[int, dict[str, Any]] = {}
    turned = 0
    for c in np.unique(chains[chains >= 0]):
        idx = np.flatnonzero(chains == c)
        if head != "auto":
            rules[int(c)] = {"rule": "user"}
            continue
        lc = contrast[idx]
        first = lc[:HEAD_CONTRAST_FRAMES]
        med = float(np.median(first))
        agree = float(np.mean(np.sign(first) == np.sign(med))) if med != 0 else 0.0
        stats: dict[str, Any] = {"log_contrast": med, "agreement": agree}
        flip = bool(np.sum(np.sign(lc)) < 0)
        if abs(med) >= MAGNET_MIN_LOG_CONTRAST and agree >= MAGNET_MIN_AGREEMENT:
            rule = "magnet"
        else:
            rule = "fallback"
            p = pts[idx]
            com = p.mean(axis=1)
            length = float(np.median(np.sum(np.hypot(*np.diff(p, axis=1).transpose(2, 0, 1)),
                                            axis=1)))  # fmt: skip
            dist = np.hypot(*(com - com[0]).T)
            far = np.flatnonzero(dist >= MOTION_MIN_TRAVEL_LENGTHS * length)
            stats["travel_lengths"] = float(dist.max() / length) if length > 0 else 0.0
            if far.size:
                j = int(far[0])
                u = (com[j] - com[0]) / dist[j]
                chord = p[: j + 1, 0] - p[: j + 1, -1]
                norm = np.hypot(*chord.T)
                cos = chord[norm > 0] @ u / norm[norm > 0]
                lead = float(np.mean(cos)) if cos.size else 0.0
                stats.update(lead_cos=lead, travel_frames=j)
                if abs(lead) >= MOTION_MIN_COS:
                    rule, flip = "motion", lead < 0
        if flip:
            pts[idx] = pts[idx][:, ::-1]
            turned += 1
        rules[int(c)] = {"rule": rule, "turned": flip, **stats}
    return rules, turned


def _main_rule(rules: dict[int, dict[str, Any]], chains: np.ndarray) -> str:
    """The rule that ordered the chain with the most frames ("none" without any chain)."""
    if not rules:
        return "none"
    best = max(rules, key=lambda c: int(np.sum(chains == c)))
    return str(rules[best]["rule"])


def _interpolate(pts, lengths, tracked, flags, max_gap: int) -> int:
    """Fill runs of at most ``max_gap`` failed frames between tracked frames (in place)."""
    if max_gap <= 0:
        return 0
    idx = np.flatnonzero(tracked)
    filled = 0
    for a, b in zip(idx[:-1], idx[1:]):
        gap = b - a - 1
        if gap < 1 or gap > max_gap:
            continue
        for j in range(a + 1, b):
            w = (j - a) / (b - a)
            pts[j] = (1 - w) * pts[a] + w * pts[b]
            lengths[j] = (1 - w) * lengths[a] + w * lengths[b]
            flags[j] = f"interpolated:{flags[j]}"
            filled += 1
    return filled
