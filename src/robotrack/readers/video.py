"""Video files (.avi, .mp4, .mov, ...) read through OpenCV, converted to grayscale."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ..errors import RobotrackError
from ._base import Recording

__all__ = ["VideoRecording"]

# Forward gaps up to this many frames are skipped with grab() instead of a (slow,
# sometimes inexact) seek. grab() still decodes (~1 ms for a 1024x512 MJPG frame) while a
# seek costs ~15-20 frames' worth, so longer gaps (a sparse subsample such as the
# background's) are cheaper to seek.
_MAX_GRAB_GAP = 16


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
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            cap.release()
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
