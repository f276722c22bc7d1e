"""A folder of numbered images (png, tif, tiff, bmp, jpg, jpeg), naturally sorted."""

from __future__ import annotations

import json
import os
import re
import struct
from pathlib import Path

import cv2
import numpy as np

from ..errors import RobotrackError
from ._base import Recording, to_gray

__all__ = [
    "FOLDER_META_NAME",
    "IMAGE_EXTENSIONS",
    "FolderRecording",
    "ImageRecording",
    "natural_key",
]

IMAGE_EXTENSIONS = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg")
FOLDER_META_NAME = "robotrack_meta.json"


def natural_key(name: str) -> list:
    """Sort key that orders ``frame2`` before ``frame10``."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


def _image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from the file header without decoding; None if unknown."""
    ext = path.suffix.lower()
    try:
        with open(path, "rb") as fh:
            head = fh.read(64 * 1024 if ext in (".jpg", ".jpeg") else 32)
    except OSError:
        return None
    if ext == ".png" and head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24:
        return struct.unpack(">II", head[16:24])
    if ext == ".bmp" and head[:2] == b"BM" and len(head) >= 26:
        w, h = struct.unpack("<ii", head[18:26])
        return w, abs(h)
    if ext in (".jpg", ".jpeg") and head[:2] == b"\xff\xd8":
        pos = 2
        while pos + 9 < len(head):
            if head[pos] != 0xFF:
                pos += 1
                continue
            marker = head[pos + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                pos += 2
                continue
            (seg,) = struct.unpack(">H", head[pos + 2 : pos + 4])
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                h, w = struct.unpack(">HH", head[pos + 5 : pos + 9])
                return w, h
            pos += 2 + seg
        return None
    if ext in (".tif", ".tiff"):
        import tifffile

        try:
            with tifffile.TiffFile(path) as tif:
                shape = tif.pages[0].shape
            return shape[1], shape[0]
        except Exception:
            return None
    return None


def _imread(path: Path) -> np.ndarray | None:
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        try:
            return to_gray(tifffile.imread(path, key=0), order="rgb")
        except Exception:  # e.g. a compression that needs imagecodecs: try OpenCV
            pass
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        return None
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    return img


class FolderRecording(Recording):
    """Every image file in a folder, in natural order, as one recording.

    All images must have the same size (checked from their headers when the folder is
    opened). An optional ``robotrack_meta.json`` in the folder gives ``fps`` (Hz) and
    ``bit_depth``.
    """

    format = "folder"

    def __init__(self, path: str | os.PathLike, *, fps: float | None = None) -> None:
        path = Path(path)
        try:
            names = [
                e.name
                for e in os.scandir(path)
                if e.is_file()
                and not e.name.startswith(".")  # hidden files, e.g. macOS "._frame1.png"
                and os.path.splitext(e.name)[1].lower() in IMAGE_EXTENSIONS
            ]
        except OSError as exc:
            raise RobotrackError(f"cannot list the folder ({exc.strerror})", path=path) from None
        if not names:
            raise RobotrackError(
                f"the folder has no images ({', '.join(IMAGE_EXTENSIONS)})", path=path
            )
        names.sort(key=natural_key)
        self._files = [path / n for n in names]
        first = _imread(self._files[0])
        if first is None:
            raise RobotrackError("cannot decode the image", path=self._files[0])
        h, w = first.shape[:2]
        for f in self._files[1:]:
            size = _image_size(f)
            if size is None:
                img = _imread(f)
                if img is None:
                    raise RobotrackError("cannot decode the image", path=f)
                size = (img.shape[1], img.shape[0])
            if tuple(size) != (w, h):
                raise RobotrackError(
                    f"image is {size[0]}x{size[1]} pixels but {self._files[0].name} is {w}x{h}: "
                    "all frames in a folder must have the same size",
                    path=f,
                )
        meta: dict = {}
        meta_file = path / FOLDER_META_NAME
        if meta_file.is_file():
            try:
                meta = json.loads(meta_file.read_text())
            except ValueError:
                raise RobotrackError("corrupt metadata file (not JSON)", path=meta_file) from None
            if not isinstance(meta, dict):
                meta = {}
        super().__init__(
            path,
            n_frames=len(self._files),
            frame_shape=(h, w),
            dtype=first.dtype,
            bit_depth=int(meta.get("bit_depth") or 8 * first.dtype.itemsize),
            fps=fps if fps is not None else meta.get("fps"),
            metadata={"first_file": names[0], "last_file": names[-1]},
        )

    @property
    def files(self) -> list[Path]:
        """The image files of this recording (or view), in frame order."""
        return [self._files[i] for i in self._indices]

    def _read(self, index: int) -> np.ndarray:
        f = self._files[index]
        img = _imread(f)
        if img is None:
            raise RobotrackError("cannot decode the image", path=f)
        if img.shape[:2] != self.frame_shape:
            raise RobotrackError(
                f"image is {img.shape[1]}x{img.shape[0]} pixels, the recording is "
                f"{self.frame_shape[1]}x{self.frame_shape[0]}",
                path=f,
            )
        return img.astype(self.dtype, copy=False)


class ImageRecording(FolderRecording):
    """One image file (``.png``, ``.bmp``, ``.jpg``, ``.jpeg``) as a recording of one frame:
    a photograph of a bed or a single laser-sheet slice. Colour images are converted to
    grey (ITU-R BT.601 luminance). There is no frame rate unless ``fps`` is given."""

    format = "image"

    def __init__(self, path: str | os.PathLike, *, fps: float | None = None) -> None:
        path = Path(path)
        first = _imread(path)
        if first is None:
            raise RobotrackError("cannot decode the image", path=path)
        self._files = [path]
        Recording.__init__(
            self,
            path,
            n_frames=1,
            frame_shape=first.shape[:2],
            dtype=first.dtype,
            bit_depth=8 * first.dtype.itemsize,
            fps=fps,
            metadata={"first_file": path.name, "last_file": path.name},
        )
