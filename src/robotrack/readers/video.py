"""Video files (.avi, .mp4, .mov, ...) read through OpenCV, converted to grayscale.

OpenCV's and FFmpeg's own messages are silenced when this module is imported (a broken file
must give robotrack's one-line error and nothing else on stderr, in a notebook too):
:func:`quiet_native_logging` sets FFmpeg's log level to quiet (``OPENCV_FFMPEG_LOGLEVEL``,
which OpenCV reads when it first opens a video, and ``av_log_set_level`` in the loaded
libavutil, for a process that opened one before) and OpenCV's to silent (its
``[ WARN ]`` lines). A variable the user set
(``OPENCV_FFMPEG_LOGLEVEL``, ``OPENCV_LOG_LEVEL``) is left as it is. Videos are opened
through FFmpeg; only when it refuses a file are OpenCV's other readers tried, with the
process's stderr muted meanwhile (OpenCV's AVI parser prints raw bytes of a broken header
with ``fprintf``, beyond any log level).
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ..errors import RobotrackError
from ._base import Recording

__all__ = ["VideoRecording", "quiet_native_logging"]

#: FFmpeg's AV_LOG_QUIET.
_AV_LOG_QUIET = -8
#: The variables the user set (left alone).
_USER_LOG_LEVELS = {k: k in os.environ for k in ("OPENCV_FFMPEG_LOGLEVEL", "OPENCV_LOG_LEVEL")}

# Forward gaps up to this many frames are skipped with grab() instead of a (slow,
# sometimes inexact) seek. grab() still decodes (~1 ms for a 1024x512 MJPG frame) while a
# seek costs ~15-20 frames' worth, so longer gaps (a sparse subsample such as the
# background's) are cheaper to seek.
_MAX_GRAB_GAP = 16


def _libavutil_paths() -> list[str]:
    """The libavutil shared libraries loaded in this process (Linux), else OpenCV's wheel's."""
    found: list[str] = []
    with contextlib.suppress(OSError):
        with open("/proc/self/maps") as maps:
            for line in maps:
                path = line.split()[-1] if " /" in line else ""
                if "libavutil" in os.path.basename(path) and path not in found:
                    found.append(path)
    if not found:
        libs = Path(cv2.__file__).resolve().parent.parent
        found = sorted(glob.glob(str(libs / "opencv_*.libs" / "libavutil*")))
    return found


def quiet_native_logging() -> None:
    """Silence OpenCV's and FFmpeg's own logging (unless the user set their variables).

    Called when :mod:`robotrack.readers` is imported; safe to call again.
    """
    # OpenCV reads OPENCV_FFMPEG_LOGLEVEL when it first opens a video (in this process and in
    # the worker processes it starts); a process that opened one before keeps FFmpeg's level
    # of then, which only av_log_set_level changes
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", str(_AV_LOG_QUIET))
    os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")
    if not _USER_LOG_LEVELS["OPENCV_LOG_LEVEL"]:
        with contextlib.suppress(Exception):
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    if not _USER_LOG_LEVELS["OPENCV_FFMPEG_LOGLEVEL"]:
        for path in _libavutil_paths():
            with contextlib.suppress(OSError, AttributeError):
                ctypes.CDLL(path).av_log_set_level(ctypes.c_int(_AV_LOG_QUIET))


@contextlib.contextmanager
def _stderr_muted() -> Iterator[None]:
    """The process's stderr (file descriptor 2) to /dev/null meanwhile (native prints)."""
    with contextlib.suppress(Exception):
        sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _open_capture(path: Path) -> cv2.VideoCapture | None:
    """An opened capture: FFmpeg's, else (a file FFmpeg refuses) any of OpenCV's readers."""
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if cap.isOpened():
        return cap
    cap.release()
    with _stderr_muted():
        cap = cv2.VideoCapture(str(path))
        if cap.isOpened():
            return cap
        cap.release()
    return None


quiet_native_logging()


def _to_gray(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 2:
        return frame
    if frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2GRAY)
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)


class _Capture:
    """The OpenCV capture and its read position, shared by a recording and its views."""

    def __init__(self, cap: cv2.VideoCapture) -> None:
        self.cap = cap
        self.pos = 0  # index of the frame the next cap.read() returns; -1 unknown
        self.raw: _RawJPEG | None = None


#: Codecs whose every frame is a whole JPEG image (intra-only).
_JPEG_CODECS = {"MJPG", "mjpg", "AVI1", "MJPA", "JPEG", "jpeg", "dmb1", "AVRn"}


class _RawJPEG:
    """The encoded frames of an intra-only JPEG video (OpenCV's FFmpeg raw packet mode),
    decoded by ``cv2.imdecode`` straight to grayscale (libjpeg skips the colour: ~2x faster
    than decoding to BGR and converting).

    Packets are read forward only (a packet costs ~0.03 ms: no decoding); a backward jump
    rewinds to the start: FFmpeg's seeks are not frame-exact in this mode.
    """

    def __init__(self, path: Path, shape: tuple[int, int]) -> None:
        self.cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
        self.shape = shape
        self.pos = 0
        if not self.cap.isOpened() or not self.cap.set(cv2.CAP_PROP_FORMAT, -1):
            self.close()

    def close(self) -> None:
        if self.cap is not None:
            self.cap.release()
            self.cap = None

    def read(self, index: int) -> np.ndarray | None:
        """Frame ``index`` as grayscale, or ``None`` when its packet does not decode."""
        if self.cap is None:
            return None
        if index < self.pos:
            if not self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0):
                return None
            self.pos = 0
        while self.pos < index:
            if not self.cap.grab():
                return None
            self.pos += 1
        ok, buf = self.cap.read()
        if not ok or buf is None or buf.size == 0:
            return None
        self.pos += 1
        img = cv2.imdecode(buf.reshape(-1), cv2.IMREAD_GRAYSCALE)
        if img is None or img.shape != self.shape:
            return None
        return img


class VideoRecording(Recording):
    """A video container opened with :class:`cv2.VideoCapture`.

    The frame count from the container (``CAP_PROP_FRAME_COUNT``) is checked by decoding the
    last frame and probing one past it; when it is wrong the frames are counted by grabbing
    (no decoding) through the file once. Random access seeks; forward steps and iteration
    read sequentially. Intra-only JPEG videos (MJPG .avi) are read as encoded packets and
    decoded straight to grayscale (:class:`_RawJPEG`), falling back to FFmpeg's decoding
    for good at the first packet that does not decode on its own.
    """

    format = "video"

    def __init__(self, path: str | os.PathLike, *, fps: float | None = None) -> None:
        path = Path(path)
        self._src = None
        cap = _open_capture(path)
        if cap is None:
            raise RobotrackError("cannot open the video (unknown codec or corrupt file)", path=path)
        self._src = _Capture(cap)
        ok, first = cap.read()
        if not ok or first is None:
            self._close_source()
            raise RobotrackError("the video has no readable frames", path=path)
        self._src.pos = 1
        first = _to_gray(first)
        claimed = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        n = self._count_frames(claimed)
        container_fps = float(cap.get(cv2.CAP_PROP_FPS) or 0) or None
        fourcc = int(cap.get(cv2.CAP_PROP_FOURCC) or 0)
        codec = "".join(chr((fourcc >> 8 * k) & 0xFF) for k in range(4)).strip("\0 ")
        if codec in _JPEG_CODECS:
            raw = _RawJPEG(path, first.shape[:2])
            check = raw.read(0)
            # the packets are the frames: frame 0 decoded both ways agrees (luma vs the
            # BGR->gray conversion: a grey level or two)
            if check is not None and np.abs(check.astype(np.int16) - first).max() <= 3:
                self._src.raw = raw
            else:
                raw.close()
        metadata = {
            "codec": codec or None,
            "container_frame_count": claimed,
            "container_fps": container_fps,
            # how frames are decoded: "jpeg-packets" (each packet decoded to grayscale by
            # cv2.imdecode) or "ffmpeg" (OpenCV's FFmpeg decoding, converted to grayscale)
            "decoder": "jpeg-packets" if self._src.raw is not None else "ffmpeg",
        }
        super().__init__(
            path,
            n_frames=n,
            frame_shape=first.shape[:2],
            dtype=first.dtype,
            bit_depth=8 * first.dtype.itemsize,
            fps=fps if fps is not None else container_fps,
            metadata=metadata,
        )

    def _seek(self, index: int) -> None:
        src = self._src
        if index == src.pos:
            return
        if src.pos >= 0 and 0 < index - src.pos <= _MAX_GRAB_GAP:
            while src.pos < index:
                if not src.cap.grab():
                    src.pos = -1
                    return
                src.pos += 1
            return
        src.cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        src.pos = index

    def _count_frames(self, claimed: int) -> int:
        src = self._src
        if claimed > 0:
            self._seek(claimed - 1)
            ok, _ = src.cap.read()
            if ok:
                extra = 0
                while src.cap.grab():  # container under-reports: count the rest
                    extra += 1
                src.pos = -1
                return claimed + extra
        # the claim is wrong (or absent): count by grabbing from the start
        src.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
        n = 0
        while src.cap.grab():
            n += 1
        src.pos = -1
        return n

    def _read(self, index: int) -> np.ndarray:
        raw = self._src.raw
        if raw is not None:
            frame = raw.read(index)
            if frame is not None:
                return frame
            # a packet that does not decode on its own (an empty or broken chunk): from
            # now on decode every frame through FFmpeg, as without the fast path
            raw.close()
            self._src.raw = None
        self._seek(index)
        ok, frame = self._src.cap.read()
        if not ok or frame is None:
            self._src.pos = -1
            raise RobotrackError(f"cannot decode frame {index} of the video", path=self.path)
        self._src.pos = index + 1
        return _to_gray(frame)

    def _iter_indices(self, indices: range) -> Iterator[np.ndarray]:
        for i in indices:
            yield self._read(i)  # sequential: _seek() grabs forward, never seeks back

    def _close_source(self) -> None:
        if getattr(self, "_src", None) is not None:
            if self._src.raw is not None:
                self._src.raw.close()
                self._src.raw = None
            self._src.cap.release()
            self._src.cap = None
