"""``.npy`` arrays of frames, memory-mapped (``mmap_mode="r"``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..errors import RobotrackError
from ._base import Recording, to_gray

__all__ = ["NpyRecording", "npy_meta_path"]


def npy_meta_path(path: Path) -> Path:
    """The optional metadata sidecar of ``x.npy``: ``x.npy.json`` (holds ``fps``)."""
    return path.with_name(path.name + ".json")


class NpyRecording(Recording):
    """A 3-D ``(n, height, width)`` or 4-D ``(n, height, width, 3|4)`` RGB(A) array."""

    format = "npy"

    def __init__(self, path: str | os.PathLike, *, fps: float | None = None) -> None:
        path = Path(path)
        try:
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
        except Exception as exc:  # numpy raises several types on a corrupt header
            text = " ".join(str(exc).split())[:120]
            raise RobotrackError(f"not a readable .npy array ({text})", path=path) from None
        if not isinstance(arr, np.ndarray):
            raise RobotrackError("a .npz archive is not a recording; use .npy", path=path)
        if arr.ndim == 2:
            arr = arr[None]
        if not (arr.ndim == 3 or (arr.ndim == 4 and arr.shape[3] in (1, 3, 4))):
            raise RobotrackError(
                f"array of shape {arr.shape} is not frames: expected (n, height, width) or "
                "(n, height, width, 3|4)",
                path=path,
            )
        if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise RobotrackError(f"unsupported array dtype {arr.dtype}", path=path)
        self._arr = arr
        meta: dict = {}
        side = npy_meta_path(path)
        if side.is_file():
            try:
                meta = json.loads(side.read_text())
            except ValueError:
                raise RobotrackError("corrupt metadata sidecar (not JSON)", path=side) from None
        file_fps = meta.get("fps") if isinstance(meta, dict) else None
        bit_depth = meta.get("bit_depth") if isinstance(meta, dict) else None
        super().__init__(
            path,
            n_frames=arr.shape[0],
            frame_shape=arr.shape[1:3],
            dtype=arr.dtype,
            bit_depth=int(bit_depth or 8 * arr.dtype.itemsize),
            fps=fps if fps is not None else file_fps,
            metadata={"array_shape": list(arr.shape)},
        )

    def _read(self, index: int) -> np.ndarray:
        frame = np.asarray(self._arr[index])
        return np.array(to_gray(frame, order="rgb"), dtype=self.dtype, copy=True)

    def _close_source(self) -> None:
        arr = getattr(self, "_arr", None)
        if arr is not None:
            mm = getattr(arr, "_mmap", None)
            self._arr = None
            del arr
            if mm is not None:
                try:
                    mm.close()
                except (BufferError, ValueError):  # still referenced elsewhere
                    pass
