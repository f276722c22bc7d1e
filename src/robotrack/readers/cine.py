"""Phantom (Vision Research) .cine reader: 8/16-bit, packed 10/12-bit, old and new headers.

The header is decoded with the named field tables of :mod:`._cine_format`. Each image is
read straight from its offset (``np.fromfile``), after skipping the annotation block in
front of it. Unpacked images are stored bottom-up (positive ``biHeight``) and are flipped;
packed 10/12-bit images are stored top-down (checked against Phantom PCC's own TIFF export
of ``packed_10.cine`` and against pims' reading of ``dt_test.cine``).

Packed 10-bit pixels are 10-bit codes of a companding curve; like Phantom's own software,
the reader returns them linearised to 12 bits through Vision Research's 10-to-12-bit table
(``bit_depth`` 12, dtype uint16). :meth:`CineRecording.read_codes` gives the stored codes.
Raw colour (Bayer) files are refused; interpolated colour (24/48-bit) becomes grayscale.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from ..errors import RobotrackError
from . import _cine_format as F
from ._base import Recording, to_gray

__all__ = ["LUT10_TO_12", "CineRecording", "pack10", "pack12", "unpack10", "unpack12"]

# Vision Research's linearisation table for packed 10-bit cine images: 10-bit code ->
# 12-bit linear value, stored as base-36 differences between successive entries.
_LUT_DELTAS = (
    "2311111111111101111111111111111011111111111111101111111111111110"
    "1111111111111111011111111111111101111111111111111011111111111111"
    "1011111111111101111111111111111121111111112111111211112111211121"
    "1121121121121121211212121121212121212122121221212212212212212221"
    "2221222122222122222221222222222222222222222223222222232222232223"
    "2223222322322322322323232232323232323232332323233233233233233323"
    "3323332333332333333332333333333333333333343333333343333433334333"
    "4334333433434334343343434343434343434434344344344344344434443444"
    "4344444434444444444444444444444444454444454444544454445445445445"
    "4454545445454545454554545455455455455455545554555545555554555555"
    "5555555555555555555655555565555655565556556556556565565656565656"
    "5656565665665656656665666566656666566666666566666666666666766666"
    "6667666676666766676676676676766767676767676767676776767767767776"
    "7776777677777677777777777677777877777777777877777877778777877877"
    "8778778787877878787878878787887887887887888788887888887888888888"
    "8888888888888888988888988889888988988988988989898898988v00000000"
)
_DIGITS = "0123456789abcdefghijklmnopqrstuvwxyz"
LUT10_TO_12: np.ndarray = np.cumsum([_DIGITS.index(c) for c in _LUT_DELTAS]).astype(np.uint16)
LUT10_TO_12.setflags(write=False)

_MAX_SIDE = 1 << 16  # pixels; larger images are treated as a corrupt header
_SUPPORTED_BITS = (8, 16, 24, 48)
_MAX_ANNOTATION = 1 << 20  # bytes
_HAVE_PREAD = hasattr(os, "pread")


def _groups(
    buf: np.ndarray, n_pixels: int, pixels: int, nbytes: int, *, widen: bool = True
) -> np.ndarray:
    """Whole groups of ``nbytes`` bytes holding ``pixels`` pixels each (zero-padded)."""
    n_groups = -(-n_pixels // pixels)
    need = n_groups * nbytes
    b = np.asarray(buf, dtype=np.uint8)[:need]
    if b.size < need:
        b = np.concatenate([b, np.zeros(need - b.size, np.uint8)])
    b = b.reshape(n_groups, nbytes)
    return b.astype(np.uint16) if widen else b


def unpack10(buf: np.ndarray, n_pixels: int) -> np.ndarray:
    """Unpack big-endian 10-bit pixels (4 pixels in 5 bytes) to ``n_pixels`` uint16 codes."""
    b = _groups(buf, n_pixels, 4, 5, widen=False)
    b0, b1, b2, b3 = (b[:, k].astype(np.uint16) for k in range(4))
    out = np.empty((b.shape[0], 4), dtype=np.uint16)
    out[:, 0] = (b0 << 2) | (b1 >> 6)
    out[:, 1] = ((b1 & 0x3F) << 4) | (b2 >> 4)
    out[:, 2] = ((b2 & 0x0F) << 6) | (b3 >> 2)
    out[:, 3] = ((b3 & 0x03) << 8) | b[:, 4]
    return out.reshape(-1)[:n_pixels]


def _pad(values: np.ndarray, group: int) -> np.ndarray:
    v = np.asarray(values, dtype=np.uint16).ravel()
    extra = -v.size % group
    return np.concatenate([v, np.zeros(extra, np.uint16)]) if extra else v


def pack10(codes: np.ndarray) -> bytes:
    """Inverse of :func:`unpack10` (``codes`` < 1024); the last group is zero-padded and
    the output cut to ``ceil(10 * n / 8)`` bytes."""
    n = np.asarray(codes).size
    c = _pad(codes, 4).reshape(-1, 4)
    out = np.empty((c.shape[0], 5), dtype=np.uint8)
    out[:, 0] = c[:, 0] >> 2
    out[:, 1] = ((c[:, 0] & 0x03) << 6) | (c[:, 1] >> 4)
    out[:, 2] = ((c[:, 1] & 0x0F) << 4) | (c[:, 2] >> 6)
    out[:, 3] = ((c[:, 2] & 0x3F) << 2) | (c[:, 3] >> 8)
    out[:, 4] = c[:, 3] & 0xFF
    return out.tobytes()[: (10 * n + 7) // 8]


def unpack12(buf: np.ndarray, n_pixels: int) -> np.ndarray:
    """Unpack big-endian 12-bit pixels (2 pixels in 3 bytes) to ``n_pixels`` uint16."""
    b = _groups(buf, n_pixels, 2, 3)
    out = np.empty((b.shape[0], 2), dtype=np.uint16)
    out[:, 0] = (b[:, 0] << 4) | (b[:, 1] >> 4)
    out[:, 1] = ((b[:, 1] & 0x0F) << 8) | b[:, 2]
    return out.reshape(-1)[:n_pixels]


def pack12(values: np.ndarray) -> bytes:
    """Inverse of :func:`unpack12` (``values`` < 4096); an odd last pixel is zero-padded."""
    n = np.asarray(values).size
    v = _pad(values, 2).reshape(-1, 2)
    out = np.empty((v.shape[0], 3), dtype=np.uint8)
    out[:, 0] = v[:, 0] >> 4
    out[:, 1] = ((v[:, 0] & 0x0F) << 4) | (v[:, 1] >> 8)
    out[:, 2] = v[:, 1] & 0xFF
    return out.tobytes()[: (12 * n + 7) // 8]


def _finite_positive(value: object) -> float | None:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def _recorded_rate(setup: dict) -> float | None:
    """Recording frame rate (Hz): ``dFrameRate`` (newer files), else ``FrameRate``, else the
    16-bit ``FrameRate16`` of the oldest files."""
    for key in ("dFrameRate", "FrameRate", "FrameRate16"):
        rate = _finite_positive(setup.get(key))
        if rate is not None and rate < 1e9:
            return rate
    return None


def _save_decimation(setup: dict) -> float:
    """Every n-th recorded image was saved (``fDecimation``; 1 when absent or implausible)."""
    d = _finite_positive(setup.get("fDecimation"))
    return d if d is not None and 1 <= d <= 1e6 else 1.0


class CineRecording(Recording):
    """A Phantom .cine file opened lazily; see :func:`robotrack.readers.open_recording`."""

    format = "cine"

    def __init__(self, path: str | os.PathLike, *, fps: float | None = None) -> None:
        path = Path(path)
        self._fh = None
        try:
            file_size = path.stat().st_size
            with open(path, "rb") as fh:
                head = fh.read(min(file_size, 1 << 17))  # headers + SETUP (< 64 KiB)
        except OSError as exc:
            raise RobotrackError(f"cannot read the file ({exc.strerror})", path=path) from None
        hdr, bmi, setup, tags_end = self._parse_headers(path, head, file_size)
        self._header, self._bitmap, self._setup = hdr, bmi, setup
        n = int(hdr["ImageCount"])
        if n == 0:
            raise RobotrackError("the cine file has no images (ImageCount is 0)", path=path)

        width, height = int(bmi["biWidth"]), abs(int(bmi["biHeight"]))
        if not (0 < width <= _MAX_SIDE and 0 < height <= _MAX_SIDE):
            raise RobotrackError(
                f"corrupt cine header: implausible image size {width}x{height}", path=path
            )
        bits, compression = int(bmi["biBitCount"]), int(bmi["biCompression"])
        cfa = int(setup.get("CFA", 0) or 0)
        real_bpp = int(setup.get("RealBPP", 0) or 0)
        if compression == F.BI_PACKED10 or (bits == 10 and compression == F.BI_RGB):
            self._pixel_format, stored_bits, dtype, bit_depth = "packed10", 10, np.uint16, 12
        elif compression == F.BI_PACKED12 or (bits == 12 and compression == F.BI_RGB):
            self._pixel_format, stored_bits, dtype, bit_depth = "packed12", 12, np.uint16, 12
        elif compression == F.BI_RGB and bits in _SUPPORTED_BITS:
            stored_bits = bits
            dtype = np.uint8 if bits in (8, 24) else np.uint16
            self._pixel_format = {8: "mono8", 16: "mono16", 24: "bgr24", 48: "bgr48"}[bits]
            container = 8 if bits in (8, 24) else 16
            bit_depth = real_bpp if 0 < real_bpp <= container else container
        else:
            raise RobotrackError(
                f"unsupported cine pixel format (biBitCount {bits}, biCompression "
                f"{compression}); supported: 8/16-bit, packed 10/12-bit, 24/48-bit colour",
                path=path,
            )
        raw_colour = (cfa & 0xFF) != 0 and stored_bits in (8, 10, 12, 16)
        if raw_colour or int(hdr["Compression"]) == 2:
            why = f"CFA code {cfa & 0xFF}" if raw_colour else "header Compression 2"
            raise RobotrackError(
                f"raw colour (Bayer, {why}) cine files are not supported: "
                "export the recording as grayscale or as interpolated colour from Phantom PCC",
                path=path,
            )
        if int(hdr["Compression"]) == 1:
            raise RobotrackError("JPEG-compressed cine files are not supported", path=path)
        n_pixels = width * height
        self._image_bytes = (n_pixels * stored_bits + 7) // 8
        self._width, self._height, self._n_pixels = width, height, n_pixels
        self._bottom_up = int(bmi["biHeight"]) > 0 and stored_bits not in (10, 12)

        bi_size_image = int(bmi["biSizeImage"])
        if 0 < bi_size_image < self._image_bytes:
            raise RobotrackError(
                f"corrupt cine header: biSizeImage {bi_size_image} is smaller than "
                f"{width}x{height} pixels at {stored_bits} bits ({self._image_bytes} bytes)",
                path=path,
            )
        self._offsets = self._read_offsets(path, hdr, n, file_size)
        # annotation sizes of the first and last image, checked for plausibility
        for k in {0, n - 1}:
            ann = int(np.fromfile(path, dtype="<u4", count=1, offset=int(self._offsets[k]))[0])
            if (
                ann < 8
                or ann > _MAX_ANNOTATION
                or self._offsets[k] + ann + self._image_bytes > (file_size)
            ):
                raise RobotrackError(
                    f"corrupt or truncated cine file: annotation block of {ann} bytes before "
                    f"image {k} does not fit",
                    path=path,
                )

        off_table = int(hdr["OffImageOffsets"])
        self._times, self._exposures = self._read_tagged_blocks(head, path, tags_end, off_table)
        header_fps = self._header_fps(setup)
        metadata = self._metadata(hdr, setup, real_bpp)
        self._fh = open(path, "rb")  # kept open for the recording's life
        super().__init__(
            path,
            n_frames=n,
            frame_shape=(height, width),
            dtype=dtype,
            bit_depth=bit_depth,
            fps=fps if fps is not None else header_fps,
            metadata=metadata,
        )

    # -- header ---------------------------------------------------------------------
    def _read_offsets(self, path: Path, hdr: dict, n: int, file_size: int) -> np.ndarray:
        """The image offsets table: 64-bit entries (all known files); 32-bit entries of
        old files are accepted when the 64-bit reading is implausible and they are not."""
        off_table = int(hdr["OffImageOffsets"])
        first_error: RobotrackError | None = None
        for entry in (8, 4):
            if off_table + n * entry > file_size:
                err = RobotrackError(
                    f"truncated cine file: the image offsets table ({n} entries at byte "
                    f"{off_table}) ends past the end of the file ({file_size} bytes)",
                    path=path,
                )
            else:
                offsets = np.fromfile(
                    path, dtype="<i8" if entry == 8 else "<u4", count=n, offset=off_table
                ).astype(np.int64)
                err = self._check_offsets(path, offsets, off_table + n * entry, file_size)
                if err is None:
                    return offsets
            first_error = first_error or err
        raise first_error

    def _check_offsets(
        self, path: Path, offsets: np.ndarray, data_start: int, file_size: int
    ) -> RobotrackError | None:
        if int(offsets.min()) < data_start:
            return RobotrackError(
                "corrupt cine header: an image offset points into the header", path=path
            )
        last = int(offsets.max())
        if last + 8 + self._image_bytes > file_size:
            return RobotrackError(
                f"truncated cine file: image data ends past the end of the file "
                f"({file_size} bytes; the last image starts at byte {last})",
                path=path,
            )
        gaps = np.diff(np.sort(offsets))
        if gaps.size and int(gaps.min()) < 8 + self._image_bytes:
            return RobotrackError(
                "corrupt cine header: image offsets overlap (two images closer than "
                f"{8 + self._image_bytes} bytes)",
                path=path,
            )
        return None

    @staticmethod
    def _parse_headers(path: Path, head: bytes, file_size: int):
        size_hdr = F.table_size(F.CINEFILEHEADER)
        if len(head) < 2 or head[:2] != F.CINE_MAGIC:
            raise RobotrackError("not a Phantom cine file (no 'CI' magic)", path=path)
        if len(head) < size_hdr:
            raise RobotrackError(
                f"truncated cine header ({len(head)} of {size_hdr} bytes)", path=path
            )
        hdr = F.unpack_table(F.CINEFILEHEADER, head)
        if hdr["Headersize"] != size_hdr:
            raise RobotrackError(
                f"corrupt cine header: header size {hdr['Headersize']} (expected {size_hdr})",
                path=path,
            )
        off_bmi, off_setup, off_table = (
            int(hdr["OffImageHeader"]),
            int(hdr["OffSetup"]),
            int(hdr["OffImageOffsets"]),
        )
        size_bmi = F.table_size(F.BITMAPINFOHEADER)
        if not (size_hdr <= off_bmi and off_bmi + size_bmi <= off_setup < off_table):
            raise RobotrackError(
                "corrupt cine header: inconsistent offsets "
                f"(image header {off_bmi}, setup {off_setup}, image offsets {off_table})",
                path=path,
            )
        if off_table > file_size or off_setup + 144 > len(head):
            raise RobotrackError(
                f"truncated cine file: header offsets point past the end ({file_size} bytes)",
                path=path,
            )
        bmi = F.unpack_table(F.BITMAPINFOHEADER, head, off_bmi)
        if bmi.get("biSize") != size_bmi:
            raise RobotrackError(
                f"corrupt cine header: bitmap header size {bmi.get('biSize')} "
                f"(expected {size_bmi})",
                path=path,
            )
        first = F.unpack_table(F.SETUP, head, off_setup, limit=144)
        if first.get("Mark") != b"ST":
            raise RobotrackError("corrupt cine header: setup block has no 'ST' mark", path=path)
        length = int(first["Length"])
        if length < 144 or off_setup + length > off_table:
            raise RobotrackError(
                f"corrupt cine header: setup length {length} does not fit before the image "
                f"offsets at byte {off_table}",
                path=path,
            )
        if off_setup + length > len(head):
            raise RobotrackError("corrupt cine header: setup block too long", path=path)
        setup = F.unpack_table(F.SETUP, head, off_setup, limit=length)
        return hdr, bmi, setup, off_setup + length

    def _read_tagged_blocks(self, head: bytes, path: Path, start: int, stop: int):
        """TIME64 per image (seconds since 1970) and exposure per image (s), if present."""
        n = int(self._header["ImageCount"])
        times = exposures = None
        buf = head if stop <= len(head) else np.fromfile(path, np.uint8, stop).tobytes()
        pos = start
        while pos + 8 <= min(stop, len(buf)):
            size, kind, _reserved = struct.unpack_from("<IHH", buf, pos)
            if size < 8 or pos + size > stop:
                break
            if kind == F.TAG_TIME_ONLY and (size - 8) // 8 >= n:
                t = np.frombuffer(buf, "<u8", n, pos + 8)
                times = (t >> np.uint64(32)).astype(np.float64) + (
                    t & np.uint64(0xFFFFFFFF)
                ).astype(np.float64) / 2**32
            elif kind == F.TAG_EXPOSURE_ONLY and (size - 8) // 4 >= n:
                exposures = np.frombuffer(buf, "<u4", n, pos + 8).astype(np.float64) / 2**32
            elif kind == F.TAG_RANGE_DATA:
                break
            pos += size
        return times, exposures

    @staticmethod
    def _header_fps(setup: dict) -> float | None:
        """Frames per second of the images in the file (Hz)."""
        rate = _recorded_rate(setup)
        if rate is None:
            return None
        # saved with decimation: only every n-th recorded image is in the file
        return rate / _save_decimation(setup)

    def _metadata(self, hdr: dict, setup: dict, real_bpp: int) -> dict:
        shutter_ns = setup.get("ShutterNs") or 0
        shutter_us = setup.get("Shutter") or 0
        exposure_s = shutter_ns * 1e-9 if shutter_ns else (shutter_us * 1e-6 or None)
        model = F.decode_text(setup.get("CameraModel"))
        recorded = _recorded_rate(setup)
        md: dict = {
            "camera_model": model or f"Phantom (CameraVersion {setup.get('CameraVersion')})",
            "camera_version": setup.get("CameraVersion"),
            "serial": setup.get("Serial"),
            "firmware_version": setup.get("FirmwareVersion"),
            "software_version": setup.get("SoftwareVersion"),
            "trigger_time": F.time64_to_iso(int(hdr["TriggerTime"])),
            "exposure_s": exposure_s,
            "first_image_number": int(hdr["FirstImageNo"]),
            "total_image_count": int(hdr["TotalImageCount"]),
            "frame_rate_recorded_hz": recorded,
            "save_decimation": _save_decimation(setup),
            "real_bpp_header": real_bpp or None,
            "pixel_format": self._pixel_format,
            "bit_count": int(self._bitmap["biBitCount"]),
            "bi_compression": int(self._bitmap["biCompression"]),
            "black_level": setup.get("BlackLevel"),
            "white_level": setup.get("WhiteLevel"),
            "cfa": setup.get("CFA"),
            "header_version": int(hdr["Version"]),
            "setup_length": int(setup["Length"]),
            "description": F.decode_text(setup.get("Description"))
            or F.decode_text(setup.get("DescriptionOld")),
        }
        if self._pixel_format == "packed10":
            md["linearisation"] = "Phantom 10-bit to 12-bit table"
            for key in ("black_level", "white_level"):
                v = md[key]
                if v is not None and 0 <= v < 1024:
                    md[key] = int(LUT10_TO_12[v])
        if self._times is not None and len(self._times) > 1:
            md["frame_interval_s_timestamps"] = float(np.median(np.diff(self._times)))
        if self._exposures is not None and np.any(self._exposures > 0):
            md["exposure_s_measured"] = float(np.median(self._exposures))
        return md

    # -- frames -----------------------------------------------------------------------
    @property
    def frame_times_s(self) -> np.ndarray | None:
        """Per-frame timestamps (s) relative to the trigger, from the file's time block."""
        if self._times is None:
            return None
        trig = F.time64_to_seconds(int(self._header["TriggerTime"]))
        return (self._times - trig)[np.asarray(self._indices)]

    def _pread(self, size: int, offset: int) -> bytes:
        """``size`` bytes at ``offset``; positional (thread-safe) where the OS has pread."""
        fh = self._fh
        if _HAVE_PREAD:
            return os.pread(fh.fileno(), size, offset)
        fh.seek(offset)
        return fh.read(size)

    def _raw_bytes(self, index: int) -> np.ndarray:
        off = int(self._offsets[index])
        word = self._pread(4, off)
        ann = struct.unpack("<I", word)[0] if len(word) == 4 else 0
        if ann < 8 or ann > _MAX_ANNOTATION:
            raise RobotrackError(
                f"corrupt cine file: bad annotation block before image {index}", path=self.path
            )
        data = self._pread(self._image_bytes, off + ann)
        if len(data) != self._image_bytes:
            raise RobotrackError(f"truncated cine file: image {index} is cut off", path=self.path)
        return np.frombuffer(data, dtype=np.uint8)

    def read_codes(self, index: int) -> np.ndarray:
        """The stored pixel values of frame ``index`` of this (view of the) recording,
        before linearisation (equal to ``self[index]`` except for packed 10-bit files)."""
        n = len(self._indices)
        if not -n <= index < n:
            raise IndexError(f"frame index {index} out of range for {n} frames")
        self._check_open()
        return self._decode(self._indices[index], linearise=False)

    def _decode(self, index: int, *, linearise: bool = True) -> np.ndarray:
        data = self._raw_bytes(index)
        h, w = self._height, self._width
        fmt = self._pixel_format
        if fmt == "mono8":
            img = data.reshape(h, w)
        elif fmt == "mono16":
            img = data.view("<u2").reshape(h, w)
        elif fmt == "packed10":
            codes = unpack10(data, self._n_pixels).reshape(h, w)
            img = np.take(LUT10_TO_12, codes) if linearise else codes
        elif fmt == "packed12":
            img = unpack12(data, self._n_pixels).reshape(h, w)
        elif fmt == "bgr24":
            img = to_gray(data.reshape(h, w, 3), order="bgr")
        else:  # bgr48
            img = to_gray(data.view("<u2").reshape(h, w, 3), order="bgr")
        if self._bottom_up:
            img = img[::-1]
        return np.ascontiguousarray(img, dtype=self.dtype)

    def _read(self, index: int) -> np.ndarray:
        return self._decode(index)

    def _close_source(self) -> None:
        if getattr(self, "_fh", None) is not None:
            self._fh.close()
            self._fh = None
