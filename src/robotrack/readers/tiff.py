"""Multi-page TIFF stacks read page by page with tifffile."""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import tifffile

from ..errors import RobotrackError
from ._base import Recording, to_gray

__all__ = ["TiffRecording"]


def _tiff_timing(tif: tifffile.TiffFile) -> tuple[float | None, int | None]:
    """(fps in Hz, bit depth) from ImageJ metadata or tifffile's JSON description."""
    ij = tif.imagej_metadata or {}
    fps = None
    if ij.get("fps"):
        fps = float(ij["fps"])
    elif ij.get("finterval"):
        fps = 1.0 / float(ij["finterval"])
    desc = tif.pages[0].description if len(tif.pages) else ""
    meta: object = {}
    if desc.startswith("{"):
        try:
            meta = json.loads(desc)
        except ValueError:
            meta = {}
    if not isinstance(meta, dict):
        meta = {}
    if fps is None and isinstance(meta.get("fps"), int | float) and meta["fps"] > 0:
        fps = float(meta["fps"])
    bits = meta.get("bit_depth")
    return fps, (int(bits) if isinstance(bits, int) and bits > 0 else None)


class TiffRecording(Recording):
    """A multi-page TIFF; each page (or each plane of the first series) is a frame."""

    format = "tiff"

    def __init__(self, path: str | os.PathLike, *, fps: float | None = None) -> None:
        path = Path(path)
        self._tif = None
        try:
            tif = tifffile.TiffFile(path)
        except (tifffile.TiffFileError, ValueError, OSError, struct.error) as exc:
            raise RobotrackError(f"not a readable TIFF file ({exc})", path=path) from None
        self._tif = tif
        try:
            pages = tif.pages
            pages.cache = False  # never hold decoded pages
            n = len(pages)
            if n == 0:
                raise RobotrackError("the TIFF file has no images", path=path)
            page0 = pages[0]
            shape = page0.shape
            if len(shape) == 3 and shape[-1] not in (1, 3, 4) and shape[0] > 1 and n == 1:
                # a single page holding a volume: frames along the first axis
                self._planes = shape[0]
            else:
                self._planes = 0
            if self._planes:
                n, h, w = shape[0], shape[1], shape[2]
            else:
                h, w = shape[0], shape[1]
            dtype = page0.dtype
            file_fps, stated_bits = _tiff_timing(tif)
            bits = int(page0.bitspersample)
            if stated_bits is not None and stated_bits <= bits:
                bits = stated_bits
        except RobotrackError:
            tif.close()
            raise
        except Exception as exc:  # corrupt IFDs and the like
            tif.close()
            raise RobotrackError(f"corrupt TIFF file ({exc})", path=path) from None
        metadata = {
            "pages": len(tif.pages),
            "software": page0.software or None,
            "compression": page0.compression.name.lower(),
        }
        if tif.imagej_metadata:
            metadata["imagej"] = {
                k: v for k, v in tif.imagej_metadata.items() if isinstance(v, int | float | str)
            }
        super().__init__(
            path,
            n_frames=n,
            frame_shape=(h, w),
            dtype=dtype,
            bit_depth=bits,
            fps=fps if fps is not None else file_fps,
            metadata=metadata,
        )

    def _page(self, index: int) -> np.ndarray:
        try:
            return self._tif.pages[index].asarray()
        except (ValueError, ImportError, NotImplementedError) as exc:
            # compressions tifffile cannot decode without imagecodecs (e.g. LZW): OpenCV
            import cv2

            ok, imgs = cv2.imreadmulti(
                str(self.path), start=index, count=1, flags=cv2.IMREAD_UNCHANGED
            )
            if not ok or not imgs:
                raise RobotrackError(
                    f"cannot decode page {index} ({exc})", path=self.path
                ) from None
            img = imgs[0]
            if img.ndim == 3:  # OpenCV gives BGR
                img = img[:, :, 2::-1] if img.shape[2] >= 3 else img
            return img

    def _read(self, index: int) -> np.ndarray:
        if self._planes:
            arr = self._page(0)[index]
        else:
            arr = self._page(index)
            if tuple(arr.shape[:2]) != self.frame_shape:
                raise RobotrackError(
                    f"page {index} is {arr.shape[1]}x{arr.shape[0]} pixels, the first page is "
                    f"{self.frame_shape[1]}x{self.frame_shape[0]}",
                    path=self.path,
                )
        arr = to_gray(arr, order="rgb")
        return np.ascontiguousarray(arr, dtype=self.dtype)

    def _close_source(self) -> None:
        if getattr(self, "_tif", None) is not None:
            self._tif.close()
            self._tif = None
