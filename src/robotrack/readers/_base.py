"""The :class:`Recording` base class shared by every format reader."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RobotrackError

__all__ = ["Recording"]


class Recording:
    """A lazy, read-only sequence of 2-D grayscale frames (pims-like).

    Frames are read on demand; the file is never loaded at once. Indexing with an ``int``
    returns one frame as a 2-D :class:`numpy.ndarray` in the file's own dtype (negative
    indices count from the end); indexing with a ``slice`` returns a lazy view, another
    :class:`Recording` of the same class sharing the open file. Iterating reads the frames
    sequentially (the fast path for every format).

    Attributes
    ----------
    path : pathlib.Path
        The file or folder that was opened.
    format : str
        ``"cine"``, ``"video"``, ``"tiff"``, ``"folder"`` or ``"npy"``.
    fps : float or None
        Frame rate in frames per second (Hz): the ``fps=`` given to
        :func:`~robotrack.readers.open_recording`, else the file's, else None.
    frame_shape : tuple of int
        ``(height, width)`` in pixels.
    dtype : numpy.dtype
        dtype of the returned frames.
    bit_depth : int
        Number of significant bits per pixel (e.g. 12 for a 12-bit camera in uint16).
    metadata : dict
        What the file says about itself (camera model, trigger time as an ISO 8601
        string, ``exposure_s`` in seconds, ``first_image_number`` ...), JSON-serialisable.
    """

    format: str = ""

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        n_frames: int,
        frame_shape: tuple[int, int],
        dtype: np.dtype | type,
        bit_depth: int,
        fps: float | None,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        self.path = Path(path)
        if n_frames <= 0:
            self._close_source()
            raise RobotrackError("the recording has no frames", path=self.path)
        self._indices = range(int(n_frames))
        self.frame_shape = (int(frame_shape[0]), int(frame_shape[1]))
        self.dtype = np.dtype(dtype)
        self.bit_depth = int(bit_depth)
        if fps is not None:
            fps = float(fps)
            if not np.isfinite(fps) or fps <= 0:
                fps = None
        self.fps = fps
        self.metadata = dict(metadata or {})
        self._state = {"closed": False}  # shared by all views of the same file

    # -- to be provided by subclasses -------------------------------------------------
    def _read(self, index: int) -> np.ndarray:  # pragma: no cover - abstract
        """Frame ``index`` (0-based, of the whole file) as a 2-D array."""
        raise NotImplementedError

    def _iter_indices(self, indices: range) -> Iterator[np.ndarray]:
        """Frames ``indices`` in order; subclasses override with a sequential fast path."""
        for i in indices:
            yield self._read(i)

    def _close_source(self) -> None:
        """Release the file handle(s)."""

    # -- sequence protocol ------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._indices)

    def _check_open(self) -> None:
        if self._state["closed"]:
            raise RobotrackError("the recording is closed", path=self.path)

    def __getitem__(self, key: int | slice) -> np.ndarray | Recording:
        if isinstance(key, slice):
            view = object.__new__(type(self))  # shares the open file (not a reopen)
            view.__dict__.update(self.__dict__)
            view._indices = self._indices[key]
            view.metadata = dict(self.metadata)
            return view
        if isinstance(key, bool | np.bool_) or not isinstance(key, int | np.integer):
            raise TypeError(f"frame index must be an int or a slice, not {type(key).__name__}")
        n = len(self._indices)
        i = int(key)
        if i < -n or i >= n:
            raise IndexError(f"frame index {i} out of range for a recording of {n} frames")
        self._check_open()
        return self._read(self._indices[i])

    def __iter__(self) -> Iterator[np.ndarray]:
        self._check_open()
        if self._indices.step < 0:
            frames = (self._read(i) for i in self._indices)
        else:
            frames = self._iter_indices(self._indices)
        for frame in frames:
            yield frame
            self._check_open()  # closed while iterating: stop with a clear error

    @property
    def n_frames(self) -> int:
        """Number of frames (same as ``len()``)."""
        return len(self)

    @property
    def first_index(self) -> int:
        """Index in the whole file of this recording's (or view's) first frame."""
        return self._indices[0] if len(self._indices) else 0

    def close(self) -> None:
        """Close the file; a closed recording (and its views) can no longer be read."""
        if not self._state["closed"]:
            self._state["closed"] = True
            self._close_source()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __reduce__(self):
        """Pickle by path (for process pools): the copy reopens the file, same view."""
        return (_reopen, (type(self), str(self.path), self.fps, self._indices))

    def __repr__(self) -> str:
        h, w = self.frame_shape
        fps = "unknown" if self.fps is None else f"{self.fps:g}"
        return (
            f"<{type(self).__name__} {self.path.name!s} format={self.format} "
            f"frames={len(self)} {w}x{h} {self.dtype} {self.bit_depth}-bit fps={fps}>"
        )


def _reopen(cls: type, path: str, fps: float | None, indices: range) -> Recording:
    rec = cls(path, fps=fps)
    rec._indices = indices
    return rec


def to_gray(frame: np.ndarray, *, order: str = "rgb") -> np.ndarray:
    """Convert a colour frame (H, W, 3|4) to grayscale (H, W) with ITU-R BT.601 luminance
    weights (0.299 R + 0.587 G + 0.114 B), keeping the dtype; 2-D frames pass through."""
    import cv2

    if frame.ndim == 2:
        return frame
    if frame.ndim == 3 and frame.shape[2] == 1:
        return frame[:, :, 0]
    if frame.ndim != 3 or frame.shape[2] not in (3, 4):
        raise ValueError(f"cannot convert a frame of shape {frame.shape} to grayscale")
    rgb = frame[:, :, :3]
    if rgb.dtype in (np.uint8, np.uint16, np.float32):
        code = cv2.COLOR_RGB2GRAY if order == "rgb" else cv2.COLOR_BGR2GRAY
        return cv2.cvtColor(np.ascontiguousarray(rgb), code)
    w = np.array([0.299, 0.587, 0.114] if order == "rgb" else [0.114, 0.587, 0.299])
    gray = rgb.astype(np.float64) @ w
    if np.issubdtype(frame.dtype, np.integer):
        info = np.iinfo(frame.dtype)
        gray = np.clip(np.rint(gray), info.min, info.max)
    return gray.astype(frame.dtype)
