"""Multi-page TIFF stacks read page by page with tifffile."""

from __future__ import annotations

import json
import os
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


_MAX_SIDE = 1 << 16  # pixels; larger pages are treated as corrupt


class TiffRecording(Recording):
    """A multi-page TIFF: each page is a frame, read on demand with tifffile.

    An uncompressed stack stored as one contiguous block (what tifffile, ImageJ and most
    camera software write; also ImageJ files beyond 4 GB, whose frames have no pages of their
    own) is read frame by frame at computed offsets: no page header is parsed per frame and
    nothing stays mapped. Pages tifffile cannot decode (compressions that need the optional
    imagecodecs package) are read with OpenCV.
    """

    format = "tiff"

    def __init__(self, path: str | os.PathLike, *, fps: float | None = None) -> None:
        path = Path(path)
        self._tif = None
        self._volume = None
        self._block: tuple[int, np.dtype, tuple[int, ...]] | None = None
        self._fh = None
        try:
            tif = tifffile.TiffFile(path)
        except Exception as exc:  # tifffile raises many types on corrupt input
            raise RobotrackError(f"not a readable TIFF file ({_short(exc)})", path=path) from None
        self._tif = tif
        try:
            n, h, w, dtype, bits, page0 = self._layout(tif, path)
            file_fps, stated_bits = _tiff_timing(tif)
            if stated_bits is not None and stated_bits <= bits:
                bits = stated_bits
            compression = getattr(page0.compression, "name", str(page0.compression)).lower()
            metadata = {
                "pages": len(tif.pages),
                "software": page0.software or None,
                "compression": compression,
            }
            if tif.imagej_metadata:
                metadata["imagej"] = {
                    k: v for k, v in tif.imagej_metadata.items() if isinstance(v, int | float | str)
                }
        except RobotrackError:
            self._close_source()
            raise
        except Exception as exc:  # corrupt IFDs and the like
            self._close_source()
            raise RobotrackError(f"corrupt TIFF file ({_short(exc)})", path=path) from None
        super().__init__(
            path,
            n_frames=n,
            frame_shape=(h, w),
            dtype=dtype,
            bit_depth=bits,
            fps=fps if fps is not None else file_fps,
            metadata=metadata,
        )

    def _layout(self, tif: tifffile.TiffFile, path: Path):
        pages = tif.pages
        pages.cache = False  # never hold decoded pages
        n_pages = len(pages)
        if n_pages == 0:
            raise RobotrackError("the TIFF file has no images", path=path)
        page0 = pages[0]
        shape = tuple(page0.shape)
        colour = len(shape) == 3 and shape[-1] in (3, 4) and page0.samplesperpixel > 1
        h, w = (shape[-3], shape[-2]) if colour else (shape[-2], shape[-1])
        if not (0 < h <= _MAX_SIDE and 0 < w <= _MAX_SIDE):
            raise RobotrackError(f"corrupt TIFF file: implausible image size {w}x{h}", path=path)
        n = n_pages
        series = tif.series[0] if tif.series else None
        lead = series.shape[: -3 if colour else -2] if series is not None else ()
        offset = getattr(series, "dataoffset", None) if series is not None else None
        frame_shape = tuple(series.shape[-3:] if colour else series.shape[-2:]) if series else ()
        n_lead = int(np.prod(lead))
        if offset is not None and frame_shape[:2] == (h, w) and n_lead >= n_pages:
            # one contiguous uncompressed block: frame i starts at offset + i * frame bytes
            dtype = np.dtype(series.dtype).newbyteorder(tif.byteorder)
            n = n_lead
            self._block = (int(offset), dtype, frame_shape)
            self._fh = open(path, "rb")  # closed in _close_source
            size = os.fstat(self._fh.fileno()).st_size
            if offset + n * dtype.itemsize * int(np.prod(frame_shape)) > size:
                raise RobotrackError("truncated TIFF file: the image data ends early", path=path)
        elif series is not None and len(series.pages) < int(np.prod(lead)):
            # fewer pages than frames but not one plain block: decode the series once
            mm = series.asarray()
            self._volume = mm.reshape(-1, *mm.shape[-3:] if colour else mm.shape[-2:])
            n = self._volume.shape[0]
        elif len(shape) == 3 and not colour:  # a single page holding a volume
            self._volume = None
            raise RobotrackError(
                f"TIFF page of shape {shape} is a volume, not an image stack", path=path
            )
        return n, h, w, np.dtype(page0.dtype), int(page0.bitspersample), page0

    def _page(self, index: int) -> np.ndarray:
        try:
            page = self._tif.pages[index]
            shape = tuple(page.shape)
        except Exception as exc:
            raise RobotrackError(
                f"corrupt TIFF file: page {index} ({_short(exc)})", path=self.path
            ) from None
        if tuple(shape[:2]) != self.frame_shape and tuple(shape[-2:]) != self.frame_shape:
            raise RobotrackError(
                f"page {index} has shape {shape}, the first page is "
                f"{self.frame_shape[1]}x{self.frame_shape[0]} pixels",
                path=self.path,
            )
        try:
            return page.asarray()
        except Exception as exc:
            # compressions tifffile cannot decode without imagecodecs (e.g. LZW): OpenCV
            import cv2

            ok, imgs = cv2.imreadmulti(
                str(self.path), start=index, count=1, flags=cv2.IMREAD_UNCHANGED
            )
            if not ok or not imgs:
                raise RobotrackError(
                    f"cannot decode page {index} ({_short(exc)})", path=self.path
                ) from None
            img = imgs[0]
            if img.ndim == 3:  # OpenCV gives BGR
                img = img[:, :, 2::-1] if img.shape[2] >= 3 else img
            return img

    def _frame_from_block(self, index: int) -> np.ndarray:
        offset, dtype, shape = self._block
        out = np.empty(shape, dtype)
        view = memoryview(out).cast("B")
        pos = offset + index * view.nbytes
        if hasattr(os, "preadv"):  # one copy, no shared file position
            got = os.preadv(self._fh.fileno(), [view], pos)
        else:
            self._fh.seek(pos)
            got = self._fh.readinto(view)
        if got != view.nbytes:
            raise RobotrackError(f"truncated TIFF file: frame {index}", path=self.path)
        return out

    def _read(self, index: int) -> np.ndarray:
        if self._block is not None:
            arr = self._frame_from_block(index)
            if arr.ndim == 2 and arr.dtype == self.dtype:
                return arr  # already a fresh array of the recording's dtype
        elif self._volume is not None:
            arr = np.asarray(self._volume[index])
        else:
            arr = self._page(index)
        if arr.ndim not in (2, 3) or tuple(arr.shape[:2]) != self.frame_shape:
            raise RobotrackError(
                f"page {index} has shape {arr.shape}, the first page is "
                f"{self.frame_shape[1]}x{self.frame_shape[0]} pixels",
                path=self.path,
            )
        arr = to_gray(arr, order="rgb")
        return np.array(arr, dtype=self.dtype, copy=True)

    def _close_source(self) -> None:
        self._volume = None
        self._block = None
        if getattr(self, "_fh", None) is not None:
            self._fh.close()
            self._fh = None
        if getattr(self, "_tif", None) is not None:
            self._tif.close()
            self._tif = None


def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return (text[:120] + "...") if len(text) > 120 else (text or type(exc).__name__)
