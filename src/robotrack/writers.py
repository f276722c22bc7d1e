"""Writers of recordings: stream 2-D frames to .avi/.mp4/.mov, .tif, .cine, .npy or a folder.

:func:`write_recording` picks the format from the extension. Frames are consumed one at a
time from any iterable (a generator is fine): memory does not grow with the number of
frames. Every file is written under a temporary name and renamed when complete, so a
failed write never leaves a half-written recording behind. What is written is read back by
:func:`robotrack.readers.open_recording` with the same frames (exactly for the lossless
formats), the same frame rate and the same bit depth.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import shutil
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np

from .errors import RobotrackError
from .readers import _cine_format as F
from .readers.cine import LUT10_TO_12, pack10, pack12
from .readers.folder import FOLDER_META_NAME, IMAGE_EXTENSIONS
from .readers.npy import npy_meta_path

__all__ = ["VIDEO_CODECS", "WRITABLE_EXTENSIONS", "write_recording"]

#: Default FourCC per video container; ``codec=`` overrides ("FFV1" is lossless).
VIDEO_CODECS = {".avi": "MJPG", ".mp4": "mp4v", ".mov": "mp4v", ".mkv": "FFV1"}
WRITABLE_EXTENSIONS = (*VIDEO_CODECS, ".tif", ".tiff", ".cine", ".npy")
_CINE_PACKINGS = ("none", "10", "12")
_SETUP_SOFTWARE_VERSION = 781
_FOLDER_IMAGE_FORMATS = ("png", "tif")
_FRAME_NAME = re.compile(r"^frame_\d+\.(png|tif)$")


def write_recording(
    path: str | os.PathLike,
    frames: Iterable[np.ndarray],
    *,
    fps: float,
    bit_depth: int | None = None,
    n_frames: int | None = None,
    codec: str | None = None,
    **options: object,
) -> Path:
    """Write frames to a recording file (or image folder), streaming.

    Parameters
    ----------
    path : str or os.PathLike
        Output. The extension chooses the format: ``.avi`` (MJPG by default), ``.mp4`` /
        ``.mov`` (mp4v), ``.mkv`` (FFV1), ``.tif``/``.tiff`` (multi-page TIFF, fps and
        bit depth in the JSON description), ``.cine`` (Phantom cine), ``.npy`` (array of
        shape (n, height, width), with ``NAME.npy.json`` holding fps and bit depth), or
        no extension: a folder of ``frame_000000.png`` ... plus ``robotrack_meta.json``.
    frames : iterable of numpy.ndarray
        2-D uint8 or uint16 frames, all the same shape (height, width) in pixels.
    fps : float
        Frame rate in Hz, stored in the file.
    bit_depth : int, optional
        Significant bits of the pixel values (default 8 for uint8, 16 for uint16; 12 for a
        packed 12-bit cine). 8-bit video codecs scale uint16 frames from ``bit_depth``
        bits to 8 bits; formats that store it record it (cine RealBPP, TIFF, npy, folder).
    n_frames : int, optional
        Number of frames to expect (lets ``.npy`` be written in place); when given, a
        different number of frames is an error.
    codec : str, optional
        Video FourCC, e.g. ``"MJPG"``, ``"mp4v"`` or the lossless ``"FFV1"``.
    **options
        Format-specific options. ``.cine``: ``packing`` ("none", "10", "12"),
        ``trigger_time`` (datetime or seconds since 1970, UTC), ``exposure_s`` (s),
        ``first_image_number``, ``camera_model``, ``serial``, ``description``, ``cfa``
        (colour filter array code to record; nonzero makes a raw-colour file, which the
        reader refuses). Folder: ``image_format`` ("png" or "tif").

    Returns
    -------
    pathlib.Path
        The path written.

    Notes
    -----
    Video codecs need even frame sizes: an odd height or width is padded by repeating the
    last row or column, so the video reads back one pixel larger in that direction.
    A packed 10-bit cine stores 10-bit codes of Phantom's companding curve: 12-bit input
    values are encoded to the nearest code, and read back linearised to 12 bits (exact for
    values on the curve, e.g. ``LUT10_TO_12[codes]``).

    Raises
    ------
    RobotrackError
        Unknown extension, bad option, frames of the wrong dtype/shape, or a path that
        cannot be written.
    """
    p = Path(path)
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise RobotrackError(f"fps must be a number, got {fps!r}", path=p) from None
    if not np.isfinite(fps) or fps <= 0:
        raise RobotrackError(f"fps must be positive, got {fps}", path=p)
    if n_frames is not None and int(n_frames) < 1:
        raise RobotrackError(f"n_frames must be at least 1, got {n_frames}", path=p)
    ext = p.suffix.lower()
    if ext and ext not in WRITABLE_EXTENSIONS:
        raise RobotrackError(
            f"cannot write recordings with extension {ext!r}; writable: "
            f"{', '.join(WRITABLE_EXTENSIONS)} or a path without extension (image folder)",
            path=p,
        )
    allowed = {
        ".cine": {
            "packing",
            "trigger_time",
            "exposure_s",
            "first_image_number",
            "camera_model",
            "serial",
            "description",
            "cfa",
        },
        "": {"image_format"},
    }.get(ext, set())
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise RobotrackError(
            f"unknown option(s) for {ext or 'an image folder'}: {', '.join(unknown)}"
            + (f" (allowed: {', '.join(sorted(allowed))})" if allowed else ""),
            path=p,
        )
    if codec is not None and ext not in VIDEO_CODECS:
        raise RobotrackError("codec= applies only to video files", path=p)
    stream = _FrameStream(frames, p, n_frames)
    parent = p.parent if ext else p
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RobotrackError(f"cannot create the folder ({exc.strerror})", path=parent) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RobotrackError("the folder is not writable", path=parent)
    if ext in VIDEO_CODECS:
        _write_video(p, stream, fps=fps, bit_depth=bit_depth, codec=codec or VIDEO_CODECS[ext])
    elif ext in (".tif", ".tiff"):
        _write_tiff(p, stream, fps=fps, bit_depth=bit_depth)
    elif ext == ".cine":
        _write_cine(p, stream, fps=fps, bit_depth=bit_depth, **options)
    elif ext == ".npy":
        _write_npy(p, stream, fps=fps, bit_depth=bit_depth)
    else:
        _write_folder(p, stream, fps=fps, bit_depth=bit_depth, **options)
    return p


class _FrameStream:
    """Iterates the input frames, checking dtype, shape and count."""

    def __init__(self, frames: Iterable[np.ndarray], path: Path, n_frames: int | None) -> None:
        if isinstance(frames, np.ndarray) and frames.ndim == 2:
            frames = [frames]
        self._it = iter(frames)
        self.path = path
        self.expected = None if n_frames is None else int(n_frames)
        if self.expected is None:
            with contextlib.suppress(TypeError):
                self.expected = len(frames)  # type: ignore[arg-type]
        try:
            first = next(self._it)
        except StopIteration:
            raise RobotrackError("no frames to write", path=path) from None
        self.first = self._check(np.asarray(first), 0, None)
        self.shape: tuple[int, int] = self.first.shape
        self.dtype = self.first.dtype
        self.count = 0

    def _check(self, frame: np.ndarray, i: int, shape: tuple[int, int] | None) -> np.ndarray:
        if frame.ndim != 2:
            raise RobotrackError(
                f"frame {i} has shape {frame.shape}; frames must be 2-D (height, width)",
                path=self.path,
            )
        if frame.dtype not in (np.uint8, np.uint16):
            raise RobotrackError(
                f"frame {i} has dtype {frame.dtype}; frames must be uint8 or uint16",
                path=self.path,
            )
        if shape is not None and (frame.shape != shape or frame.dtype != self.dtype):
            raise RobotrackError(
                f"frame {i} is {frame.shape} {frame.dtype}, frame 0 is {shape} {self.dtype}",
                path=self.path,
            )
        if frame.shape[0] < 1 or frame.shape[1] < 1:
            raise RobotrackError(f"frame {i} is empty", path=self.path)
        return frame

    def __iter__(self) -> Iterator[np.ndarray]:
        yield self.first
        self.count = 1
        for frame in self._it:
            yield self._check(np.asarray(frame), self.count, self.shape)
            self.count += 1
        if self.expected is not None and self.count != self.expected:
            raise RobotrackError(
                f"expected {self.expected} frames, got {self.count}", path=self.path
            )

    def default_bit_depth(self, bit_depth: int | None) -> int:
        container = 8 * self.dtype.itemsize
        bd = container if bit_depth is None else int(bit_depth)
        if not 1 <= bd <= container:
            raise RobotrackError(
                f"bit_depth {bd} does not fit {self.dtype} frames (1..{container})",
                path=self.path,
            )
        return bd


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.part")


@contextlib.contextmanager
def _atomic(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` on success."""
    tmp = _tmp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        _unlink(tmp)
        raise RobotrackError(f"cannot write the file ({exc.strerror or exc})", path=path) from None
    except BaseException:
        _unlink(tmp)
        raise


def _unlink(p: Path) -> None:
    with contextlib.suppress(OSError):
        p.unlink()


def _to_8bit(frame: np.ndarray, bit_depth: int) -> np.ndarray:
    if frame.dtype == np.uint8:
        return frame
    scale = 255.0 / (2**bit_depth - 1)
    return np.clip(np.rint(frame * scale), 0, 255).astype(np.uint8)


# -- video ------------------------------------------------------------------------------
def _write_video(path: Path, stream: _FrameStream, *, fps: float, bit_depth, codec: str) -> None:
    import cv2

    if len(codec) != 4:
        raise RobotrackError(f"codec must be a 4-character FourCC, got {codec!r}", path=path)
    bd = stream.default_bit_depth(bit_depth)
    h, w = stream.shape
    pad_h, pad_w = h % 2, w % 2
    with _atomic(path) as tmp:
        # OpenCV picks the container from the extension: keep it on the temporary name
        tmp_video = tmp.with_name(tmp.name + path.suffix)
        writer = cv2.VideoWriter(
            str(tmp_video), cv2.VideoWriter_fourcc(*codec), fps, (w + pad_w, h + pad_h), False
        )
        if not writer.isOpened():
            writer.release()
            _unlink(tmp_video)
            raise RobotrackError(
                f"OpenCV cannot write {path.suffix} video with codec {codec!r}", path=path
            )
        try:
            try:
                for frame in stream:
                    f8 = _to_8bit(frame, bd)
                    if pad_h or pad_w:
                        f8 = np.pad(f8, ((0, pad_h), (0, pad_w)), mode="edge")
                    writer.write(np.ascontiguousarray(f8))
            finally:
                writer.release()
            os.replace(tmp_video, tmp)
        except BaseException:
            _unlink(tmp_video)
            raise


# -- TIFF -------------------------------------------------------------------------------
def _write_tiff(path: Path, stream: _FrameStream, *, fps: float, bit_depth) -> None:
    import tifffile

    bd = stream.default_bit_depth(bit_depth)
    with _atomic(path) as tmp:
        with tifffile.TiffWriter(tmp, bigtiff=False) as tw:
            for frame in stream:
                # contiguous pages of one series; the JSON description (shape, fps,
                # bit_depth) is completed by tifffile when the file is closed
                tw.write(
                    frame,
                    contiguous=True,
                    photometric="minisblack",
                    metadata={"fps": fps, "bit_depth": bd, "writer": "robotrack"},
                )


# -- npy --------------------------------------------------------------------------------
def _write_npy(path: Path, stream: _FrameStream, *, fps: float, bit_depth) -> None:
    bd = stream.default_bit_depth(bit_depth)
    h, w = stream.shape
    with _atomic(path) as tmp:
        if stream.expected is not None:
            mm = np.lib.format.open_memmap(
                tmp, mode="w+", dtype=stream.dtype, shape=(stream.expected, h, w)
            )
            try:
                for i, frame in enumerate(stream):
                    if i >= stream.expected:
                        raise RobotrackError(
                            f"expected {stream.expected} frames, got more", path=path
                        )
                    mm[i] = frame
                mm.flush()
            finally:
                del mm
        else:
            raw = tmp.with_name(tmp.name + ".raw")
            try:
                with open(raw, "wb") as fh:
                    for frame in stream:
                        fh.write(np.ascontiguousarray(frame).tobytes())
                header = {
                    "descr": np.lib.format.dtype_to_descr(stream.dtype),
                    "fortran_order": False,
                    "shape": (stream.count, h, w),
                }
                with open(tmp, "wb") as out, open(raw, "rb") as src:
                    np.lib.format.write_array_header_1_0(out, header)
                    shutil.copyfileobj(src, out, 1 << 22)
            finally:
                _unlink(raw)
    meta = npy_meta_path(path)
    _write_json(meta, {"fps": fps, "bit_depth": bd, "writer": "robotrack"})


def _write_json(path: Path, data: dict) -> None:
    with _atomic(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1) + "\n")


# -- folder of images -------------------------------------------------------------------
def _write_folder(
    path: Path, stream: _FrameStream, *, fps: float, bit_depth, image_format: str = "png"
) -> None:
    import cv2

    if image_format not in _FOLDER_IMAGE_FORMATS:
        raise RobotrackError(
            f"image_format must be one of {', '.join(_FOLDER_IMAGE_FORMATS)}, got {image_format!r}",
            path=path,
        )
    bd = stream.default_bit_depth(bit_depth)
    if not path.is_dir():
        raise RobotrackError("not a folder", path=path)
    try:
        existing = [e.name for e in os.scandir(path) if e.is_file()]
    except OSError as exc:
        raise RobotrackError(f"cannot list the folder ({exc.strerror})", path=path) from None
    foreign = [
        n
        for n in existing
        if os.path.splitext(n)[1].lower() in IMAGE_EXTENSIONS and not _FRAME_NAME.match(n)
    ]
    if foreign:
        raise RobotrackError(
            f"the folder already holds other images (e.g. {sorted(foreign)[0]}); "
            "write the recording into an empty folder",
            path=path,
        )
    for n in existing:  # replace an earlier recording written here
        if _FRAME_NAME.match(n):
            _unlink(path / n)
    _unlink(path / FOLDER_META_NAME)
    count = 0
    for i, frame in enumerate(stream):
        out = path / f"frame_{i:06d}.{image_format}"
        try:
            if image_format == "png":
                ok = cv2.imwrite(str(out), frame)
            else:
                import tifffile

                tifffile.imwrite(out, frame, photometric="minisblack")
                ok = True
        except (OSError, cv2.error) as exc:
            raise RobotrackError(f"cannot write the image ({exc})", path=out) from None
        if not ok:
            raise RobotrackError("cannot write the image", path=out)
        count += 1
    _write_json(
        path / FOLDER_META_NAME,
        {
            "fps": fps,
            "bit_depth": bd,
            "n_frames": count,
            "frame_shape": list(stream.shape),
            "writer": "robotrack",
        },
    )


# -- Phantom cine -----------------------------------------------------------------------
def _time64(value: object, path: Path) -> int:
    if value is None:
        return 0
    if isinstance(value, datetime):
        if value.tzinfo is None:
            raise RobotrackError("trigger_time must be timezone-aware (e.g. UTC)", path=path)
        seconds = value.timestamp()
    else:
        try:
            seconds = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise RobotrackError(
                f"trigger_time must be a datetime or seconds since 1970, got {value!r}",
                path=path,
            ) from None
    if not 0 <= seconds < 2**32:
        raise RobotrackError(f"trigger_time {seconds} s is out of range", path=path)
    return F.seconds_to_time64(seconds)


@functools.cache
def _nearest_codes() -> np.ndarray:
    """For every 12-bit value, the 10-bit code whose linear value is nearest (4096 entries)."""
    lut = LUT10_TO_12.astype(np.int32)
    v = np.arange(4096, dtype=np.int32)
    hi = np.clip(np.searchsorted(lut, v, side="left"), 0, len(lut) - 1)
    lo = np.clip(hi - 1, 0, len(lut) - 1)
    pick_lo = np.abs(lut[lo] - v) < np.abs(lut[hi] - v)
    return np.where(pick_lo, lo, hi).astype(np.uint16)


def _encode_10(frame: np.ndarray) -> np.ndarray:
    """12-bit linear values -> nearest 10-bit code of the Phantom curve."""
    return np.take(_nearest_codes(), frame)


@dataclass(frozen=True)
class _CineLayout:
    """What a .cine file stores, checked: packing, bits, image size and header values."""

    packing: str
    real_bpp: int
    limit: int
    image_bytes: int
    trigger: int
    exposure_s: float | None
    first_no: int
    serial: int
    cfa: int
    camera_model: str
    description: str


def _cine_layout(
    path: Path,
    stream: _FrameStream,
    *,
    bit_depth,
    packing: str,
    trigger_time: object,
    exposure_s: float | None,
    first_image_number: int,
    camera_model: str,
    serial: int,
    description: str,
    cfa: int,
) -> _CineLayout:
    """Check the options of a .cine file against its frames (one-line errors)."""
    packing = str(packing)
    if packing not in _CINE_PACKINGS:
        raise RobotrackError(
            f"packing must be one of {', '.join(_CINE_PACKINGS)}, got {packing!r}", path=path
        )
    h, w = stream.shape
    if packing != "none" and stream.dtype != np.uint16:
        raise RobotrackError(f"packing={packing} needs uint16 frames", path=path)
    if h > 65535 or w > 65535:
        raise RobotrackError("frames larger than 65535 pixels cannot be stored", path=path)
    if packing == "12":
        real_bpp = 12 if bit_depth is None else int(bit_depth)
        if real_bpp > 12:
            raise RobotrackError("packing=12 stores at most 12 bits", path=path)
    elif packing == "10":
        real_bpp = 10  # the file stores 10-bit codes (the reader linearises them to 12 bits)
        if bit_depth not in (None, 12):
            raise RobotrackError("packing=10 takes 12-bit linear input (bit_depth=12)", path=path)
    else:
        real_bpp = stream.default_bit_depth(bit_depth)
    limit = {"none": 2**real_bpp, "12": 4096, "10": 4096}[packing]
    stored_bits = {"none": 8 * stream.dtype.itemsize, "10": 10, "12": 12}[packing]
    trig = _time64(trigger_time, path)
    if exposure_s is not None:
        try:
            exposure_s = float(exposure_s)
        except (TypeError, ValueError):
            raise RobotrackError(
                f"exposure_s must be a number, got {exposure_s!r}", path=path
            ) from None
        if not 0 < exposure_s < 4.0:
            raise RobotrackError(
                f"exposure_s must be between 0 and 4 s, got {exposure_s}", path=path
            )
    try:
        first_no, serial, cfa = int(first_image_number), int(serial), int(cfa)
    except (TypeError, ValueError):
        raise RobotrackError(
            "first_image_number, serial and cfa must be integers", path=path
        ) from None
    return _CineLayout(
        packing=packing,
        real_bpp=real_bpp,
        limit=limit,
        image_bytes=(h * w * stored_bits + 7) // 8,
        trigger=trig,
        exposure_s=exposure_s,
        first_no=first_no,
        serial=serial,
        cfa=cfa,
        camera_model=str(camera_model),
        description=str(description),
    )


def _write_cine_images(part: Path, stream: _FrameStream, lay: _CineLayout, path: Path) -> int:
    """Stream the images (annotation + pixels each) into ``part``; the number written."""
    count = 0
    with open(part, "wb") as fh:
        for frame in stream:
            if int(frame.max()) >= lay.limit:
                raise RobotrackError(
                    f"frame {count} has values up to {int(frame.max())}, more than "
                    f"{lay.real_bpp if lay.packing != '10' else 12} bits",
                    path=path,
                )
            if lay.packing == "10":
                data = pack10(_encode_10(frame).ravel())
            elif lay.packing == "12":
                data = pack12(frame.ravel())
            else:
                data = np.ascontiguousarray(frame[::-1]).astype(
                    "<u2" if frame.dtype == np.uint16 else np.uint8
                )
                data = data.tobytes()
            fh.write(np.array([F.ANNOTATION_SIZE, lay.image_bytes], dtype="<u4").tobytes())
            fh.write(data)
            count += 1
    return count


def _trigger(lay: _CineLayout, fps: float) -> int:
    """The trigger time stored (TIME64). Without one, the time stamps count from a nominal
    trigger just after 1 Jan 1970 (read back as "no trigger time"), late enough that none
    is negative."""
    if lay.trigger:
        return lay.trigger
    return F.seconds_to_time64(float(np.ceil(max(0.0, -lay.first_no / fps))))


def _cine_tags(lay: _CineLayout, n: int, fps: float) -> bytes:
    """The tagged blocks after SETUP: each image's time stamp and exposure."""
    trig_s = F.time64_to_seconds(_trigger(lay, fps))
    times = np.array(
        [F.seconds_to_time64(max(trig_s + (lay.first_no + i) / fps, 0.0)) for i in range(n)],
        dtype="<u8",
    )
    blocks = [_tag_block(F.TAG_TIME_ONLY, times.tobytes())]
    # per-image exposure (s * 2**32); zeros when unknown, as every Phantom file has one
    exposure = lay.exposure_s
    exp_units = 0 if exposure is None else min(int(round(exposure * 2**32)), 2**32 - 1)
    blocks.append(_tag_block(F.TAG_EXPOSURE_ONLY, np.full(n, exp_units, "<u4").tobytes()))
    return b"".join(blocks)


def _cine_headers(
    lay: _CineLayout, n: int, shape: tuple[int, int], itemsize: int, fps: float, path: Path
) -> tuple[bytes, np.ndarray]:
    """CINEFILEHEADER + BITMAPINFOHEADER + SETUP + tags, and the images' offsets."""
    h, w = shape
    size_hdr = F.table_size(F.CINEFILEHEADER)
    size_bmi = F.table_size(F.BITMAPINFOHEADER)
    size_setup = F.table_size(F.SETUP)
    off_setup = size_hdr + size_bmi
    tags = _cine_tags(lay, n, fps)
    off_table = off_setup + size_setup + len(tags)
    first_image = off_table + 8 * n
    offsets = first_image + np.arange(n, dtype=np.int64) * (F.ANNOTATION_SIZE + lay.image_bytes)
    header = F.pack_table(
        F.CINEFILEHEADER,
        {
            "Type": F.CINE_MAGIC,
            "Headersize": size_hdr,
            "Compression": 0,
            "Version": 1,
            "FirstMovieImage": lay.first_no,
            "TotalImageCount": n,
            "FirstImageNo": lay.first_no,
            "ImageCount": n,
            "OffImageHeader": size_hdr,
            "OffSetup": off_setup,
            "OffImageOffsets": off_table,
            "TriggerTime": _trigger(lay, fps),
        },
    )
    bitmap = F.pack_table(
        F.BITMAPINFOHEADER,
        {
            "biSize": size_bmi,
            "biWidth": w,
            "biHeight": h,
            "biPlanes": 1,
            "biBitCount": 8 * itemsize,
            "biCompression": {"none": 0, "10": F.BI_PACKED10, "12": F.BI_PACKED12}[lay.packing],
            "biSizeImage": lay.image_bytes,
            "biClrImportant": 2**lay.real_bpp,
        },
    )
    return header + bitmap + _cine_setup(lay, n, shape, fps, size_setup, path) + tags, offsets


def _cine_setup(
    lay: _CineLayout, n: int, shape: tuple[int, int], fps: float, size: int, path: Path
) -> bytes:
    """The SETUP block: camera, timing and image settings."""
    h, w = shape
    shutter_ns = 0 if lay.exposure_s is None else int(round(float(lay.exposure_s) * 1e9))
    return F.pack_table(
        F.SETUP,
        {
            "FrameRate16": min(int(round(fps)), 65535),
            "Shutter16": min(shutter_ns // 1000, 65535),
            "Mark": b"ST",
            "Length": size,
            "lFirstImage": lay.first_no,
            "dwImageCount": n,
            "ImWidth": w,
            "ImHeight": h,
            "Serial": lay.serial,
            # the SETUP layout written here (10412 bytes, up to SensorMode) is the one
            # of Phantom software 781 (PCC 3.3.781, like pims' cine_781.cine); readers
            # such as pims use this version to know where SETUP ends
            "SoftwareVersion": _SETUP_SOFTWARE_VERSION,
            "FrameRate": int(round(fps)),
            "Shutter": shutter_ns // 1000,
            "CFA": lay.cfa,
            "RealBPP": lay.real_bpp,
            "ShutterNs": shutter_ns,
            "ImWidthAcq": w,
            "ImHeightAcq": h,
            "Description": lay.description.encode("latin-1", "replace")[:4095],
            "BlackLevel": 0,
            "WhiteLevel": 2**lay.real_bpp - 1,
            "fGain": 1.0,
            "fGamma": 1.0,
            "fSaturation": 1.0,
            "CineName": path.stem.encode("latin-1", "replace")[:255],
            "CreatedBy": b"robotrack",
            "RecBPP": lay.real_bpp,
            "CameraModel": lay.camera_model.encode("latin-1", "replace")[:255],
            "fDecimation": 1.0,
            "dFrameRate": fps,
        },
    )


def _write_cine(
    path: Path,
    stream: _FrameStream,
    *,
    fps: float,
    bit_depth,
    packing: str = "none",
    trigger_time: object = None,
    exposure_s: float | None = None,
    first_image_number: int = 0,
    camera_model: str = "robotrack synthetic",
    serial: int = 0,
    description: str = "",
    cfa: int = 0,
) -> None:
    """A Phantom .cine file: the images are streamed to a side file first (their count is
    known only at the end), then the headers, offsets and images are written into place."""
    lay = _cine_layout(
        path, stream, bit_depth=bit_depth, packing=packing, trigger_time=trigger_time,
        exposure_s=exposure_s, first_image_number=first_image_number,
        camera_model=camera_model, serial=serial, description=description, cfa=cfa,
    )  # fmt: skip
    part = path.with_name(f".{path.name}.images.part")
    try:
        n = _write_cine_images(part, stream, lay, path)
        head, offsets = _cine_headers(lay, n, stream.shape, stream.dtype.itemsize, fps, path)
        with _atomic(path) as tmp:
            with open(tmp, "wb") as out, open(part, "rb") as src:
                out.write(head)
                out.write(offsets.astype("<i8").tobytes())
                shutil.copyfileobj(src, out, 1 << 22)
    except OSError as exc:
        raise RobotrackError(f"cannot write the file ({exc.strerror or exc})", path=path) from None
    finally:
        _unlink(part)


def _tag_block(kind: int, payload: bytes) -> bytes:
    return (
        np.array([8 + len(payload)], dtype="<u4").tobytes()
        + np.array([kind, 1], dtype="<u2").tobytes()
        + payload
    )
