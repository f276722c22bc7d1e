"""Running the grain detection over a recording's frames: in this thread or by a pool of
worker threads (:func:`_segmented`), with the allocator set to reuse freed frame-sized
buffers (:func:`_reuse_freed_memory`), and the default number of workers
(:func:`available_cores`)."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

from ..errors import RobotrackError
from .segmentation import Segmentation, segment_grains

#: glibc ``mallopt`` parameters: allocations up to this size come from the heap, not fresh
#: ``mmap`` pages, and freed heap memory up to the trim threshold is kept for reuse.
_MMAP_THRESHOLD = 32 << 20
_TRIM_THRESHOLD = 128 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_allocator_tuned = False


def available_cores() -> int:
    """The cores this process may run on (``len(os.sched_getaffinity(0))``; where that is
    not available, ``os.cpu_count()``), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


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


def _segmented(
    frames: Iterable[Any], ppm: float, seg_kw: dict[str, Any], workers: int, path: Any
) -> Iterator[tuple[int, np.ndarray, Segmentation]]:
    """Yield ``(index, frame, segmentation)`` in order; with ``workers > 1`` the frames are
    segmented by a pool of ``workers`` threads, with at most ``2 * workers`` frames in
    flight, so memory does not grow with the recording.

    Threads, not processes: the segmentation's work is OpenCV calls and compiled kernels
    that release the GIL (the Python between them is ~2 ms a frame), so threads scale like
    processes without a worker's start-up (~1 s of imports and kernel loading each) or the
    frames and masks pickled to and from it. OpenCV's own threads are set to 1 meanwhile
    (one frame per core), and the GIL's switch interval to 0.5 ms.
    """

    def check(i, frame):
        frame = np.asarray(frame)
        if frame.ndim != 2:
            raise RobotrackError(f"frame {i} is not a 2-D grey image", path=path)
        return frame

    if workers <= 1:
        for i, frame in enumerate(frames):
            frame = check(i, frame)
            yield i, frame, segment_grains(frame, px_per_mm=ppm, **seg_kw)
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
                fut = pool.submit(segment_grains, frame, px_per_mm=ppm, **seg_kw)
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
