"""Settings while parallel streams of one stage share the cores (not a public module)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

import cv2

#: GIL switch interval while threads of this process share the work, seconds. A thread
#: coming back from a GIL-free call (OpenCV, the compiled kernels) waits for the GIL while
#: another runs Python; at the default 5 ms those waits serialise the threads (grains, 80
#: frames: 27 frames/s with two threads, 49 at 0.5 ms; tracking: 1.48x -> 1.69x).
THREAD_SWITCH_INTERVAL_S = 0.0005


@contextlib.contextmanager
def sharing_cores(*, threads: bool) -> Iterator[None]:
    """OpenCV single-threaded (each stream has a core) and, with ``threads``, the short GIL
    switch interval; both restored on exit."""
    cv_threads = cv2.getNumThreads()
    switch = sys.getswitchinterval()
    cv2.setNumThreads(1)
    if threads:
        sys.setswitchinterval(min(switch, THREAD_SWITCH_INTERVAL_S))
    try:
        yield
    finally:
        cv2.setNumThreads(cv_threads)
        sys.setswitchinterval(switch)
