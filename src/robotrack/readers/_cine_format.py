"""Phantom .cine header layout as tables of named fields (shared by reader and writer).

Every structure is a list of ``(name, struct_format)`` pairs, little-endian and packed
(no alignment padding), in file order. The layouts were checked field by field against the
XML headers that Phantom PCC exported for the sample files in ``../shared/realdata``
(frame rate, serial, RealBPP, shutter, black/white levels, camera model).

Structures
----------
``CINEFILEHEADER`` (44 bytes at offset 0), ``BITMAPINFOHEADER`` (40 bytes at
``OffImageHeader``), ``SETUP`` (``Length`` bytes at ``OffSetup``; older files stop earlier,
fields past ``Length`` are absent), then tagged blocks up to ``OffImageOffsets``, then the
image offsets table (64-bit), then per image: an annotation block whose first uint32 is
its size, followed by the pixels.
"""

from __future__ import annotations

import struct
from datetime import UTC, datetime

__all__: list[str] = []

CINE_MAGIC = b"CI"

CINEFILEHEADER: list[tuple[str, str]] = [
    ("Type", "2s"),
    ("Headersize", "H"),
    ("Compression", "H"),  # 0 gray, 1 jpeg, 2 raw (uninterpolated colour)
    ("Version", "H"),  # 0: 32-bit image offsets, 1: 64-bit
    ("FirstMovieImage", "i"),
    ("TotalImageCount", "I"),
    ("FirstImageNo", "i"),
    ("ImageCount", "I"),
    ("OffImageHeader", "I"),
    ("OffSetup", "I"),
    ("OffImageOffsets", "I"),
    ("TriggerTime", "Q"),  # TIME64: low 32 bits fraction of a second (/2**32), high 32 bits seconds
]

BITMAPINFOHEADER: list[tuple[str, str]] = [
    ("biSize", "I"),
    ("biWidth", "i"),
    ("biHeight", "i"),  # positive: rows stored bottom-up
    ("biPlanes", "H"),
    ("biBitCount", "H"),  # 8, 16 (also for packed 10/12), 24/48 interpolated colour
    ("biCompression", "I"),  # 0 none, 256 packed 10-bit, 1024 packed 12-bit
    ("biSizeImage", "I"),
    ("biXPelsPerMeter", "i"),
    ("biYPelsPerMeter", "i"),
    ("biClrUsed", "I"),
    ("biClrImportant", "I"),  # 2**RealBPP in the sample files
]

SETUP: list[tuple[str, str]] = [
    ("FrameRate16", "H"),
    ("Shutter16", "H"),
    ("PostTrigger16", "H"),
    ("FrameDelay16", "H"),
    ("AspectRatio", "H"),
    ("Res7", "H"),
    ("Res8", "H"),
    ("Res9", "B"),
    ("Res10", "B"),
    ("Res11", "B"),
    ("TrigFrame", "B"),
    ("Res12", "B"),
    ("DescriptionOld", "121s"),
    ("Mark", "2s"),  # b"ST"
    ("Length", "H"),  # size of SETUP in bytes
    ("Binning", "H"),
    ("SigOption", "H"),
    ("BinChannels", "h"),
    ("SamplesPerImage", "B"),
    ("BinName", "88s"),  # 8 x char[11]
    ("AnaOption", "H"),
    ("AnaChannels", "h"),
    ("Res6", "B"),
    ("AnaBoard", "B"),
    ("ChOption", "8h"),
    ("AnaGain", "8f"),
    ("AnaUnit", "48s"),  # 8 x char[6]
    ("AnaName", "88s"),  # 8 x char[11]
    ("lFirstImage", "i"),
    ("dwImageCount", "I"),
    ("nQFactor", "h"),
    ("wCineFileType", "H"),
    ("szCinePath", "260s"),  # 4 x char[65]
    ("bMainsFreq", "H"),
    ("bTimeCode", "B"),
    ("bPriority", "B"),
    ("wLeapSecDY", "H"),
    ("dDelayTC", "d"),
    ("dDelayPPS", "d"),
    ("GenBits", "H"),
    ("Res1", "i"),
    ("Res2", "i"),
    ("Res3", "i"),
    ("ImWidth", "H"),
    ("ImHeight", "H"),
    ("EDRShutter16", "H"),
    ("Serial", "I"),
    ("Saturation", "i"),
    ("Res5", "B"),
    ("AutoExposure", "I"),
    ("bFlipH", "i"),
    ("bFlipV", "i"),
    ("Grid", "I"),
    ("FrameRate", "I"),  # frames per second
    ("Shutter", "I"),  # microseconds
    ("EDRShutter", "I"),
    ("PostTrigger", "I"),
    ("FrameDelay", "I"),
    ("bEnableColor", "i"),
    ("CameraVersion", "I"),
    ("FirmwareVersion", "I"),
    ("SoftwareVersion", "I"),
    ("RecordingTimeZone", "i"),  # minutes
    ("CFA", "I"),  # colour filter array code, low byte 0 = monochrome
    ("Bright", "i"),
    ("Contrast", "i"),
    ("Gamma", "i"),
    ("Res21", "I"),
    ("AutoExpLevel", "I"),
    ("AutoExpSpeed", "I"),
    ("AutoExpRect", "4i"),
    ("WBGain", "8f"),
    ("Rotate", "i"),
    ("WBView", "2f"),
    ("RealBPP", "I"),  # real significant bits per pixel
    ("Conv8Min", "I"),
    ("Conv8Max", "I"),
    ("FilterCode", "i"),
    ("FilterParam", "i"),
    ("UF", "28i"),  # IMFILTER: dim, shifts, bias, coef[25]
    ("BlackCalSVer", "I"),
    ("WhiteCalSVer", "I"),
    ("GrayCalSVer", "I"),
    ("bStampTime", "i"),
    ("SoundDest", "I"),
    ("FRPSteps", "I"),
    ("FRPImgNr", "16i"),
    ("FRPRate", "16I"),
    ("FRPExp", "16I"),
    ("MCCnt", "i"),
    ("MCPercent", "64f"),
    ("CICalib", "I"),
    ("CalibWidth", "I"),
    ("CalibHeight", "I"),
    ("CalibRate", "I"),
    ("CalibExp", "I"),
    ("CalibEDR", "I"),
    ("CalibTemp", "I"),
    ("HeadSerial", "4I"),
    ("RangeCode", "I"),
    ("RangeSize", "I"),
    ("Decimation", "I"),
    ("MasterSerial", "I"),
    ("Sensor", "I"),
    ("ShutterNs", "I"),  # exposure in nanoseconds
    ("EDRShutterNs", "I"),
    ("FrameDelayNs", "I"),
    ("ImPosXAcq", "I"),
    ("ImPosYAcq", "I"),
    ("ImWidthAcq", "I"),
    ("ImHeightAcq", "I"),
    ("Description", "4096s"),
    ("RisingEdge", "i"),
    ("FilterTime", "I"),
    ("LongReady", "i"),
    ("ShutterOff", "i"),
    ("Res4", "16s"),
    ("bMetaWB", "i"),
    ("Hue", "i"),
    ("BlackLevel", "i"),
    ("WhiteLevel", "i"),
    ("LensDescription", "256s"),
    ("LensAperture", "f"),
    ("LensFocusDistance", "f"),
    ("LensFocalLength", "f"),
    ("fOffset", "f"),
    ("fGain", "f"),
    ("fSaturation", "f"),
    ("fHue", "f"),
    ("fGamma", "f"),
    ("fGammaR", "f"),
    ("fGammaB", "f"),
    ("fFlare", "f"),
    ("fPedestalR", "f"),
    ("fPedestalG", "f"),
    ("fPedestalB", "f"),
    ("fChroma", "f"),
    ("ToneLabel", "256s"),
    ("TonePoints", "i"),
    ("fTone", "64f"),
    ("UserMatrixLabel", "256s"),
    ("EnableMatrices", "i"),
    ("fUserMatrix", "9f"),
    ("EnableCrop", "i"),
    ("CropRect", "4i"),
    ("EnableResample", "i"),
    ("ResampleWidth", "I"),
    ("ResampleHeight", "I"),
    ("fGain16_8", "f"),
    ("FRPShape", "16I"),
    ("TrigTC", "8s"),
    ("fPbRate", "f"),
    ("fTcRate", "f"),
    ("CineName", "256s"),
    ("fGainR", "f"),
    ("fGainG", "f"),
    ("fGainB", "f"),
    ("cmCalib", "9f"),
    ("fWBTemp", "f"),
    ("fWBCc", "f"),
    ("CalibrationInfo", "1024s"),
    ("OpticalFilter", "1024s"),
    ("GpsInfo", "256s"),
    ("Uuid", "256s"),
    ("CreatedBy", "256s"),
    ("RecBPP", "I"),
    ("LowestFormatBPP", "H"),
    ("LowestFormatQ", "H"),
    ("fToe", "f"),
    ("LogMode", "I"),
    ("CameraModel", "256s"),
    ("WBType", "I"),
    ("fDecimation", "f"),
    ("MagSerial", "I"),
    ("CSSerial", "I"),
    ("dFrameRate", "d"),  # frames per second, double precision (newer files)
    ("SensorMode", "I"),
]

# Tagged blocks after SETUP: (BlockSize uint32, Type uint16, Reserved uint16, data).
TAG_TIME_ONLY = 1002  # TIME64 per image
TAG_EXPOSURE_ONLY = 1003  # uint32 per image, seconds * 2**32
TAG_RANGE_DATA = 1004  # undocumented payload; stop parsing here

# biCompression codes
BI_RGB = 0
BI_PACKED10 = 256
BI_PACKED12 = 1024

# Size of the annotation block the writer puts before each image (only the size field + the
# image size, as in the sample files).
ANNOTATION_SIZE = 8


def _split(fmt: str) -> tuple[int, str]:
    count = "".join(ch for ch in fmt if ch.isdigit())
    return (int(count) if count else 1), fmt[len(count) :]


def table_size(table: list[tuple[str, str]]) -> int:
    """Size in bytes of a packed field table."""
    return struct.calcsize("<" + "".join(fmt for _, fmt in table))


def field_offsets(table: list[tuple[str, str]]) -> dict[str, tuple[int, str]]:
    """``name -> (byte offset, format)`` for a field table."""
    out: dict[str, tuple[int, str]] = {}
    pos = 0
    for name, fmt in table:
        out[name] = (pos, fmt)
        pos += struct.calcsize("<" + fmt)
    return out


def unpack_table(
    table: list[tuple[str, str]], buf: bytes, offset: int = 0, limit: int | None = None
) -> dict[str, object]:
    """Decode ``table`` from ``buf`` at ``offset``; fields ending past ``limit`` bytes
    (counted from ``offset``) or past the buffer are left out."""
    out: dict[str, object] = {}
    end_allowed = len(buf) - offset if limit is None else min(limit, len(buf) - offset)
    for name, (pos, fmt) in field_offsets(table).items():
        size = struct.calcsize("<" + fmt)
        if pos + size > end_allowed:
            break
        values = struct.unpack_from("<" + fmt, buf, offset + pos)
        count, code = _split(fmt)
        if code == "s":
            out[name] = values[0]
        elif count == 1:
            out[name] = values[0]
        else:
            out[name] = tuple(values)
    return out


def pack_table(table: list[tuple[str, str]], values: dict[str, object]) -> bytes:
    """Encode ``table``; fields missing from ``values`` are zero."""
    chunks = []
    for name, fmt in table:
        count, code = _split(fmt)
        value = values.get(name)
        if code == "s":
            chunks.append(struct.pack("<" + fmt, value if value is not None else b""))
        elif count == 1:
            chunks.append(struct.pack("<" + fmt, value if value is not None else 0))
        else:
            seq = value if value is not None else (0,) * count
            chunks.append(struct.pack("<" + fmt, *seq))
    return b"".join(chunks)


def decode_text(raw: object) -> str:
    """A NUL-terminated char array as text (latin-1, stripped)."""
    if not isinstance(raw, bytes):
        return ""
    return raw.split(b"\0", 1)[0].decode("latin-1").strip()


def time64_to_seconds(value: int) -> float:
    """TIME64 (seconds since 1970 in the high 32 bits, fraction/2**32 in the low) -> seconds."""
    return (value >> 32) + (value & 0xFFFFFFFF) / 2**32


def seconds_to_time64(seconds: float) -> int:
    whole = int(seconds // 1)
    frac = min(int(round((seconds - whole) * 2**32)), 2**32 - 1)
    return (whole << 32) | frac


#: TIME64 values before this (1 Jan 1971) mean "no trigger time": a nominal trigger near
#: the epoch that time stamps count from (robotrack writes one when none is given).
UNSET_TIME_BEFORE_S = 365 * 86400


def time64_to_iso(value: int) -> str | None:
    """TIME64 -> ISO 8601 string in UTC (microsecond resolution); None if not set."""
    if time64_to_seconds(value) < UNSET_TIME_BEFORE_S:
        return None
    dt = datetime.fromtimestamp(time64_to_seconds(value), tz=UTC)
    return dt.isoformat()
