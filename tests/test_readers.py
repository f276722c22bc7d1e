"""Reader contract suite: every format written by ``write_recording`` to ``tmp_path`` and
read back, plus every real Phantom .cine in ``../shared/realdata`` against its references
(PCC-exported first frame TIFF, PCC XML header, pims readout), plus the error cases."""

from __future__ import annotations

import hashlib
import json
import os
import xml.etree.ElementTree as ET
from datetime import datetime
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from robotrack import RobotrackError
from robotrack import open as rt_open
from robotrack.readers import (
    CineRecording,
    FolderRecording,
    NpyRecording,
    TiffRecording,
    VideoRecording,
    open_recording,
)
from robotrack.readers.cine import LUT10_TO_12, pack10, pack12, unpack10, unpack12
from robotrack.writers import write_recording

# -- tolerances (one per quantity) -------------------------------------------------------
FPS_REL_TOL = 1e-6  # frame rate read back vs written (containers store it as a rational)
LOSSY_MEAN_ABS_TOL = 3.0  # grey levels (8-bit): mean |read - written| for MJPG / mp4v
TIFF_CORR_MIN = 0.9999  # Pearson r between our frame 0 and PCC's exported TIFF
TIFF_SLOPE_REL_TOL = 0.05  # TIFF / frame slope vs 2**(16 - bit_depth) (SOURCES.md)
TIFF_RESIDUAL_MAX_COUNTS = 1.5  # max |TIFF - linear fit| expressed in raw counts
TIMESTAMP_REL_TOL = 0.05  # 1/fps vs the median interval of the cine's own timestamps

SHAPE = (37, 53)  # tiny, non-square, odd
N_FRAMES = 7
FPS = 123.5


def _noise_frames(rng: np.random.Generator, dtype, high: int) -> list[np.ndarray]:
    return [rng.integers(0, high, SHAPE, dtype=dtype) for _ in range(N_FRAMES)]


def _smooth_frames(dtype=np.uint8, scale: int = 1) -> list[np.ndarray]:
    """A moving dark blob on a bright gradient: what a codec can compress well."""
    yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]].astype(float)
    out = []
    for i in range(N_FRAMES):
        cx, cy = 10 + 4 * i, 18 + 2 * np.sin(i)
        img = 170 + 40 * xx / SHAPE[1] - 110 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / 40)
        out.append((np.clip(img, 0, 255) * scale).astype(dtype))
    return out


# name: (file name, frames factory, write options, lossless, expected dtype, bit depth)
def _spec(name: str, rng: np.random.Generator):
    u8 = _noise_frames(rng, np.uint8, 256)
    u12 = _noise_frames(rng, np.uint16, 4096)
    u16 = _noise_frames(rng, np.uint16, 65536)
    on_curve = [LUT10_TO_12[rng.integers(0, 1024, SHAPE)] for _ in range(N_FRAMES)]
    specs = {
        "tif8": ("rec.tif", u8, {}, True, np.uint8, 8),
        "tif16": ("rec.tiff", u12, {"bit_depth": 12}, True, np.uint16, 12),
        "npy8": ("rec.npy", u8, {}, True, np.uint8, 8),
        "npy16": ("rec.npy", u16, {}, True, np.uint16, 16),
        "folder_png8": ("frames", u8, {}, True, np.uint8, 8),
        "folder_png16": ("frames", u12, {"bit_depth": 12}, True, np.uint16, 12),
        "folder_tif16": ("frames", u16, {"image_format": "tif"}, True, np.uint16, 16),
        "cine8": ("rec.cine", u8, {}, True, np.uint8, 8),
        "cine16": ("rec.cine", u16, {}, True, np.uint16, 16),
        "cine12_in_16": ("rec.cine", u12, {"bit_depth": 12}, True, np.uint16, 12),
        "cine_packed10": ("rec.cine", on_curve, {"packing": "10"}, True, np.uint16, 12),
        "cine_packed12": ("rec.cine", u12, {"packing": "12"}, True, np.uint16, 12),
        "avi_ffv1": ("rec.avi", u8, {"codec": "FFV1"}, True, np.uint8, 8),
        "mkv_ffv1": ("rec.mkv", u8, {}, True, np.uint8, 8),
        "avi_mjpg": ("rec.avi", _smooth_frames(), {}, False, np.uint8, 8),
        "mp4": ("rec.mp4", _smooth_frames(), {}, False, np.uint8, 8),
        "mov_from_uint16": (
            "rec.mov",
            _smooth_frames(np.uint16, 16),
            {"bit_depth": 12},
            False,
            np.uint8,
            8,
        ),
    }
    return specs[name]


SPECS = [
    "tif8",
    "tif16",
    "npy8",
    "npy16",
    "folder_png8",
    "folder_png16",
    "folder_tif16",
    "cine8",
    "cine16",
    "cine12_in_16",
    "cine_packed10",
    "cine_packed12",
    "avi_ffv1",
    "mkv_ffv1",
    "avi_mjpg",
    "mp4",
    "mov_from_uint16",
]
FORMAT_OF = {".tif": "tiff", ".tiff": "tiff", ".npy": "npy", "": "folder", ".cine": "cine"}
CLASS_OF = {
    "tiff": TiffRecording,
    "npy": NpyRecording,
    "folder": FolderRecording,
    "cine": CineRecording,
    "video": VideoRecording,
}


def _expected_frames(frames: list[np.ndarray], opts: dict, dtype) -> list[np.ndarray]:
    """What the reader should return: 8-bit scaling for video, even-size padding."""
    out = []
    for f in frames:
        if dtype == np.uint8 and f.dtype == np.uint16:
            bd = opts.get("bit_depth", 16)
            f = np.clip(np.rint(f * (255.0 / (2**bd - 1))), 0, 255).astype(np.uint8)
        out.append(f)
    return out


@pytest.fixture(params=SPECS)
def written(request, tmp_path):
    rng = np.random.default_rng(sum(map(ord, request.param)))
    fname, frames, opts, lossless, dtype, bits = _spec(request.param, rng)
    path = write_recording(tmp_path / fname, iter(frames), fps=FPS, **opts)
    fmt = FORMAT_OF.get(Path(fname).suffix, "video")
    expected = _expected_frames(frames, opts, dtype)
    return request.param, path, fmt, expected, lossless, dtype, bits


def _crop(frame: np.ndarray) -> np.ndarray:
    return frame[: SHAPE[0], : SHAPE[1]]


def test_contract_attributes(written):
    name, path, fmt, expected, lossless, dtype, bits = written
    with open_recording(path) as rec:
        assert isinstance(rec, CLASS_OF[fmt])
        assert rec.format == fmt
        assert rec.path == path
        assert len(rec) == N_FRAMES == rec.n_frames
        if fmt == "video":  # codecs need even sizes: padded by one row / column
            assert rec.frame_shape == (SHAPE[0] + 1, SHAPE[1] + 1)
        else:
            assert rec.frame_shape == SHAPE
        assert rec.dtype == np.dtype(dtype)
        assert rec.bit_depth == bits
        assert rec.fps == pytest.approx(FPS, rel=FPS_REL_TOL)
        assert isinstance(rec.metadata, dict)
        json.dumps(rec.metadata)  # serialisable


def test_contract_frames(written):
    name, path, fmt, expected, lossless, dtype, bits = written
    with open_recording(path) as rec:
        by_index = [rec[i] for i in range(len(rec))]
        for frame in by_index:
            assert frame.ndim == 2 and frame.dtype == np.dtype(dtype)
            assert frame.shape == rec.frame_shape
        if fmt == "video" and lossless:
            for frame in by_index:  # the padding repeats the last row / column
                np.testing.assert_array_equal(frame[-1, :], frame[-2, :])
                np.testing.assert_array_equal(frame[:, -1], frame[:, -2])
        got = [_crop(f) for f in by_index]
        if lossless:
            for g, e in zip(got, expected, strict=True):
                np.testing.assert_array_equal(g, e)
        else:
            err = np.mean([np.abs(g.astype(float) - e).mean() for g, e in zip(got, expected)])
            assert err < LOSSY_MEAN_ABS_TOL
            # and the frames are not all the same picture (the blob moves)
            assert np.abs(got[0].astype(float) - got[-1]).mean() > 2 * err
        # iteration (the sequential fast path) gives exactly the indexed frames
        for a, b in zip(rec, by_index, strict=True):
            np.testing.assert_array_equal(a, b)
        # random access out of order, backwards
        for i in (5, 1, 6, 0, 3):
            np.testing.assert_array_equal(rec[i], by_index[i])


def test_contract_negative_index_and_bounds(written):
    _, path, *_ = written
    with open_recording(path) as rec:
        np.testing.assert_array_equal(rec[-1], rec[N_FRAMES - 1])
        np.testing.assert_array_equal(rec[-N_FRAMES], rec[0])
        np.testing.assert_array_equal(rec[np.int64(2)], rec[2])
        for bad in (N_FRAMES, -N_FRAMES - 1, 10**6):
            with pytest.raises(IndexError):
                rec[bad]
        with pytest.raises(TypeError):
            rec[1.5]


def test_contract_slicing_is_lazy_and_keeps_attributes(written):
    _, path, fmt, *_ = written
    with open_recording(path) as rec:
        view = rec[1:6:2]
        assert type(view) is type(rec)
        assert len(view) == 3
        for attr in ("path", "format", "fps", "frame_shape", "dtype", "bit_depth", "metadata"):
            assert getattr(view, attr) == getattr(rec, attr)
        for k, i in enumerate((1, 3, 5)):
            np.testing.assert_array_equal(view[k], rec[i])
        np.testing.assert_array_equal(view[-1], rec[5])
        for a, i in zip(view, (1, 3, 5), strict=True):
            np.testing.assert_array_equal(a, rec[i])
        inner = view[1:]
        assert len(inner) == 2
        np.testing.assert_array_equal(inner[0], rec[3])
        backwards = rec[::-1]
        np.testing.assert_array_equal(backwards[0], rec[-1])
        assert [f.sum() for f in backwards] == [rec[i].sum() for i in range(N_FRAMES - 1, -1, -1)]
        assert len(rec[10:]) == 0
        with pytest.raises(IndexError):
            view[3]


def test_contract_close_and_context_manager(written):
    _, path, *_ = written
    rec = open_recording(path)
    view = rec[2:]
    first = rec[0]
    assert first.shape == rec.frame_shape
    with rec as same:
        assert same is rec
    with pytest.raises(RobotrackError, match="closed"):
        rec[0]
    with pytest.raises(RobotrackError, match="closed"):
        next(iter(view))
    rec.close()  # closing twice is fine
    with open_recording(path) as rec2:
        it = iter(rec2)
        next(it)
        rec2.close()  # closed in the middle of an iteration
        with pytest.raises(RobotrackError, match="closed"):
            next(it)


def test_contract_pickles_by_path(written):
    import pickle

    _, path, *_ = written
    with open_recording(path) as rec:
        view = rec[1:6:2]
        copy = pickle.loads(pickle.dumps(view))
        try:
            assert type(copy) is type(rec) and len(copy) == 3 and copy.fps == rec.fps
            np.testing.assert_array_equal(copy[1], rec[3])
        finally:
            copy.close()


def test_contract_fps_override(written):
    _, path, *_ = written
    with open_recording(path, fps=77.0) as rec:
        assert rec.fps == 77.0
        assert rec[1:].fps == 77.0
    with pytest.raises(RobotrackError, match="fps"):
        open_recording(path, fps=-1)


def test_robotrack_open_is_open_recording(tmp_path, rng):
    path = write_recording(tmp_path / "a.npy", _noise_frames(rng, np.uint8, 256), fps=FPS)
    with rt_open(path) as rec:
        assert isinstance(rec, NpyRecording) and len(rec) == N_FRAMES


# -- colour inputs become grayscale ------------------------------------------------------
def _colour_frames(rng) -> list[np.ndarray]:
    return [rng.integers(0, 256, (*SHAPE, 3), dtype=np.uint8) for _ in range(3)]


def test_colour_npy_becomes_gray(tmp_path, rng):
    rgb = np.stack(_colour_frames(rng))
    np.save(tmp_path / "c.npy", rgb)
    with open_recording(tmp_path / "c.npy", fps=10) as rec:
        assert rec.frame_shape == SHAPE and rec.dtype == np.uint8
        np.testing.assert_array_equal(rec[1], cv2.cvtColor(rgb[1], cv2.COLOR_RGB2GRAY))


def test_colour_png_folder_becomes_gray(tmp_path, rng):
    frames = _colour_frames(rng)  # interpreted as BGR by OpenCV
    for i, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"img{i}.png"), f)
    with open_recording(tmp_path) as rec:
        assert rec.fps is None  # no robotrack_meta.json
        np.testing.assert_array_equal(rec[2], cv2.cvtColor(frames[2], cv2.COLOR_BGR2GRAY))


def test_single_image_is_a_one_frame_recording(tmp_path, rng):
    # a PNG, a BMP or a JPEG on its own (a photographed bed, one slice): one grey frame,
    # no frame rate unless given; colour becomes grey like a folder's images
    frames = _colour_frames(rng)  # interpreted as BGR by OpenCV
    cv2.imwrite(str(tmp_path / "one.png"), frames[0])
    cv2.imwrite(str(tmp_path / "grey.bmp"), frames[1][:, :, 0])
    cv2.imwrite(str(tmp_path / "one.jpg"), frames[2])
    with open_recording(tmp_path / "one.png") as rec:
        assert rec.format == "image" and len(rec) == 1 and rec.fps is None
        assert rec.frame_shape == SHAPE and rec.dtype == np.uint8
        np.testing.assert_array_equal(rec[0], cv2.cvtColor(frames[0], cv2.COLOR_BGR2GRAY))
    with open_recording(tmp_path / "grey.bmp", fps=2.0) as rec:
        assert rec.fps == 2.0
        np.testing.assert_array_equal(rec[0], frames[1][:, :, 0])
    with open_recording(tmp_path / "one.jpg") as rec:
        jpeg = cv2.cvtColor(cv2.imread(str(tmp_path / "one.jpg")), cv2.COLOR_BGR2GRAY)
        np.testing.assert_array_equal(rec[0], jpeg)
    (tmp_path / "bad.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(RobotrackError) as exc:
        open_recording(tmp_path / "bad.png")
    assert "cannot decode" in _one_line(exc, tmp_path / "bad.png")


def test_colour_tiff_becomes_gray(tmp_path, rng):
    frames = _colour_frames(rng)
    with tifffile.TiffWriter(tmp_path / "c.tif") as tw:
        for f in frames:
            tw.write(f, photometric="rgb")
    with open_recording(tmp_path / "c.tif", fps=5) as rec:
        assert len(rec) == 3 and rec.frame_shape == SHAPE
        np.testing.assert_array_equal(rec[0], cv2.cvtColor(frames[0], cv2.COLOR_RGB2GRAY))


def test_colour_video_becomes_gray(tmp_path):
    frames = [np.dstack([f, f, f]) for f in _smooth_frames()]
    path = tmp_path / "c.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 20.0, (54, 38), True)
    for f in frames:
        w.write(np.pad(f, ((0, 1), (0, 1), (0, 0)), mode="edge"))
    w.release()
    with open_recording(path) as rec:
        assert rec.frame_shape == (38, 54) and rec.dtype == np.uint8 and rec.fps == 20.0
        np.testing.assert_array_equal(_crop(rec[3]), frames[3][:, :, 0])


MJPG_DECODER_TOL = 3  # grey levels: luma decoded directly vs FFmpeg's BGR -> gray


def test_mjpg_read_as_jpeg_packets(tmp_path, monkeypatch):
    """MJPG frames come from the encoded packets (decoded straight to gray), agree with
    FFmpeg's decoding, in any access order; a packet that fails falls back to FFmpeg."""
    path = write_recording(tmp_path / "m.avi", _smooth_frames(), fps=FPS)
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    ffmpeg = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        ffmpeg.append(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
    cap.release()
    with open_recording(path) as rec:
        assert rec.metadata["decoder"] == "jpeg-packets" and rec.metadata["codec"] == "MJPG"
        seq = list(rec)
        assert len(seq) == len(ffmpeg) == N_FRAMES
        for a, b in zip(seq, ffmpeg):
            assert np.abs(a.astype(int) - b).max() <= MJPG_DECODER_TOL
        for i in (6, 2, 5, 0, 1, 5, 5, 3):  # backwards, repeats: exactly the sequential frames
            np.testing.assert_array_equal(rec[i], seq[i])
    import robotrack.readers.video as video_mod

    real_read = video_mod._RawJPEG.read
    monkeypatch.setattr(video_mod._RawJPEG, "read",
                        lambda self, i: None if i == 4 else real_read(self, i))  # fmt: skip
    with open_recording(path) as rec:
        got = list(rec)
        assert rec._src.raw is None  # gave up on the packets at frame 4
        np.testing.assert_array_equal(got[4], ffmpeg[4])
        np.testing.assert_array_equal(got[-1], ffmpeg[-1])


# -- folder specifics ----------------------------------------------------------------------
def test_folder_natural_sort(tmp_path):
    for k in (10, 2, 1):
        cv2.imwrite(str(tmp_path / f"frame{k}.png"), np.full(SHAPE, k, np.uint8))
    with open_recording(tmp_path) as rec:
        assert [int(f[0, 0]) for f in rec] == [1, 2, 10]
        assert [p.name for p in rec.files] == ["frame1.png", "frame2.png", "frame10.png"]


def test_folder_ignores_hidden_and_other_files(tmp_path):
    for k in (1, 2):
        cv2.imwrite(str(tmp_path / f"frame{k}.png"), np.full(SHAPE, k, np.uint8))
    (tmp_path / "._frame1.png").write_bytes(b"\x00\x05\x16\x07 resource fork")
    (tmp_path / "notes.txt").write_text("hello")
    with open_recording(tmp_path) as rec:
        assert len(rec) == 2 and [int(f[0, 0]) for f in rec] == [1, 2]


def test_folder_meta_file_gives_fps(tmp_path, rng):
    path = write_recording(tmp_path / "f", _noise_frames(rng, np.uint8, 256), fps=FPS)
    meta = json.loads((path / "robotrack_meta.json").read_text())
    assert meta["fps"] == FPS and meta["n_frames"] == N_FRAMES
    (path / "robotrack_meta.json").unlink()
    with open_recording(path) as rec:
        assert rec.fps is None


# -- video frame counts that lie -------------------------------------------------------------
class _LyingCapture:
    """Wraps cv2.VideoCapture, reporting a wrong CAP_PROP_FRAME_COUNT."""

    offset = 0
    _real = cv2.VideoCapture

    def __init__(self, *args):
        self._cap = self._real(*args)

    def get(self, prop):
        value = self._cap.get(prop)
        if prop == cv2.CAP_PROP_FRAME_COUNT:
            return max(value + self.offset, 0)
        return value

    def __getattr__(self, name):
        return getattr(self._cap, name)


@pytest.mark.parametrize("offset", [+5, -3, -(10**6)])
def test_video_wrong_frame_count_is_corrected(tmp_path, monkeypatch, offset):
    frames = _smooth_frames()
    path = write_recording(tmp_path / "v.avi", frames, fps=FPS, codec="FFV1")
    import robotrack.readers.video as video_mod

    lying = type("Lying", (_LyingCapture,), {"offset": offset})
    monkeypatch.setattr(video_mod.cv2, "VideoCapture", lying)
    with open_recording(path) as rec:
        assert len(rec) == N_FRAMES
        np.testing.assert_array_equal(_crop(rec[-1]), frames[-1])
        assert sum(1 for _ in rec) == N_FRAMES


# -- packing helpers ---------------------------------------------------------------------------
@pytest.mark.parametrize("n", [4, 7, 37 * 53])
def test_pack_unpack_round_trip(rng, n):
    codes = rng.integers(0, 1024, n).astype(np.uint16)
    buf10 = np.frombuffer(pack10(codes), np.uint8)
    assert buf10.size == (10 * n + 7) // 8
    np.testing.assert_array_equal(unpack10(buf10, n), codes)
    vals = rng.integers(0, 4096, n).astype(np.uint16)
    buf12 = np.frombuffer(pack12(vals), np.uint8)
    assert buf12.size == (12 * n + 7) // 8
    np.testing.assert_array_equal(unpack12(buf12, n), vals)


def test_packed_bit_order_is_big_endian():
    # pixel 0 = 0b1000000001 -> bytes 0b10000000, 0b01...
    buf = np.frombuffer(pack10(np.array([0b1000000001, 0, 0, 0x3FF])), np.uint8)
    assert list(buf) == [0b10000000, 0b01000000, 0, 0b00000011, 0xFF]
    buf = np.frombuffer(pack12(np.array([0xABC, 0x123])), np.uint8)
    assert list(buf) == [0xAB, 0xC1, 0x23]


def test_lut_is_monotonic_12_bit():
    assert LUT10_TO_12.shape == (1024,)
    assert np.all(np.diff(LUT10_TO_12.astype(int)) >= 0)
    assert LUT10_TO_12[0] >= 0 and LUT10_TO_12[-1] == 4095
    # black and white levels of the packed sample files map to PCC's 12-bit levels
    assert (LUT10_TO_12[64], LUT10_TO_12[1014]) == (64, 4064)


# -- real Phantom files ------------------------------------------------------------------------
CINE_DIR = "cine_phantom_samples"
REAL_CINES = [
    "CineFiles_jl/8bpp",
    "CineFiles_jl/12bpp",
    "CineFiles_jl/cam_1",
    "CineFiles_jl/packed_10",
    "CineFiles_jl/dt_test",
    "pims/cine_781",
    "pims/cine_legacy",
]
WITH_TIFF_XML = [
    "CineFiles_jl/8bpp",
    "CineFiles_jl/12bpp",
    "CineFiles_jl/cam_1",
    "CineFiles_jl/packed_10",
]
# Frame count of packed_10.cine, which pims cannot read: from SOURCES.md ("3 frames 128x128").
PACKED_10_FRAMES = 3


def _pims(realdata: Path) -> dict:
    return json.loads((realdata / CINE_DIR / "pims_reference_readout.json").read_text())


def _xml(path: Path) -> dict[str, str]:
    root = ET.parse(path).getroot()
    out: dict[str, str] = {}
    for el in root.iter():
        if el.text is not None and el.tag not in out:
            out[el.tag] = el.text
    trig = root.find("CineFileHeader/TriggerTime")
    out["TriggerDate"], out["TriggerClock"] = trig.find("Date").text, trig.find("Time").text
    return out


def _sha(frame: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(frame).tobytes()).hexdigest()


@pytest.mark.parametrize("name", REAL_CINES)
def test_real_cine_vs_pims_and_header(realdata, name):
    ref = _pims(realdata).get(f"{name}.cine")
    with open_recording(realdata / CINE_DIR / f"{name}.cine") as rec:
        assert rec.format == "cine"
        md = rec.metadata
        assert md["camera_model"]
        assert md["exposure_s"] > 0
        assert datetime.fromisoformat(md["trigger_time"]).year >= 2008
        # fps: the header rate, divided by the save decimation; agrees with the timestamps
        assert rec.fps == pytest.approx(md["frame_rate_recorded_hz"] / md["save_decimation"])
        if "frame_interval_s_timestamps" in md and len(rec) > 2:
            assert 1 / rec.fps == pytest.approx(
                md["frame_interval_s_timestamps"], rel=TIMESTAMP_REL_TOL
            )
        frame0 = rec[0]
        last = rec[-1]
        assert last.shape == rec.frame_shape
        if "error" in ref:  # pims cannot read packed_10.cine; robotrack must
            assert name.endswith("packed_10") and len(rec) == PACKED_10_FRAMES
            assert rec.frame_shape == (128, 128)
            return
        assert len(rec) == ref["n_frames"]
        assert rec.frame_shape == tuple(ref["frame0_shape"])
        assert md["first_image_number"] == ref["first_image_no"]
        assert md["real_bpp_header"] == ref["real_bpp"]
        assert md["frame_rate_recorded_hz"] == ref["frame_rate_header"]
        if md["pixel_format"] == "packed10":
            # pims returns the stored 10-bit codes; robotrack linearises them to 12 bits
            codes = rec.read_codes(0)
            assert _sha(codes.astype(ref["dtype"])) == ref["frame0_sha256"]
            np.testing.assert_array_equal(frame0, LUT10_TO_12[codes])
            assert rec.bit_depth == 12
            assert rec.read_codes(-1).mean() == pytest.approx(ref["last_frame_mean"], abs=1e-4)
        else:
            assert str(rec.dtype) == ref["dtype"]
            assert rec.bit_depth == ref["real_bpp"]
            assert _sha(frame0) == ref["frame0_sha256"]
            assert (int(frame0.min()), int(frame0.max())) == (ref["frame0_min"], ref["frame0_max"])
            assert last.mean() == pytest.approx(ref["last_frame_mean"], abs=1e-4)


@pytest.mark.parametrize("name", WITH_TIFF_XML)
def test_real_cine_vs_pcc_tiff_and_xml(realdata, name):
    base = realdata / CINE_DIR / name
    xml = _xml(base.with_suffix(".xml"))
    with open_recording(base.with_suffix(".cine")) as rec:
        # XML header export: size, frame rate, exposure, first image number, bit depth
        assert rec.frame_shape == (int(xml["biHeight"]), int(xml["biWidth"]))
        xml_fps = float(xml.get("FrameRateDouble") or xml["FrameRate"])
        assert rec.fps == pytest.approx(xml_fps, rel=FPS_REL_TOL)
        assert rec.metadata["exposure_s"] == pytest.approx(int(xml["ShutterNs"]) * 1e-9)
        assert rec.metadata["first_image_number"] == int(xml["FirstImageNo"])
        assert rec.metadata["serial"] == int(xml["Serial"])
        assert rec.bit_depth == int(xml["RealBPP"])
        assert len(rec) >= int(xml["ImageCount"])  # PCC exported the header of a sub-range
        # trigger time: PCC prints local time; time zones shift it by whole hours only
        hms_ms, us = xml["TriggerClock"].split()  # "14:53:32.338 196.00": ms, then us
        local = datetime.strptime(
            f"{xml['TriggerDate']} {hms_ms}{us.split('.')[0]}", "%a %b %d %Y %H:%M:%S.%f"
        )
        ours = datetime.fromisoformat(rec.metadata["trigger_time"]).replace(tzinfo=None)
        shift = (ours - local).total_seconds()
        assert abs(shift) <= 14 * 3600
        assert abs(shift - 3600 * round(shift / 3600)) < 1e-5
        # first frame vs PCC's exported TIFF: TIFF ~ frame * 2**(16 - bit_depth) + offset
        tif = tifffile.imread(base.with_suffix(".tif")).astype(np.float64)
        frame = rec[0].astype(np.float64)
        assert tif.shape == frame.shape
        m = (tif > 0) & (tif < 65535)  # PCC clips at black and white
        assert m.mean() > 0.5
        slope, offset = np.polyfit(frame[m], tif[m], 1)
        r = np.corrcoef(frame[m], tif[m])[0, 1]
        assert r > TIFF_CORR_MIN
        assert slope == pytest.approx(2.0 ** (16 - rec.bit_depth), rel=TIFF_SLOPE_REL_TOL)
        residual = np.abs(slope * frame[m] + offset - tif[m]).max() / slope
        assert residual < TIFF_RESIDUAL_MAX_COUNTS
        # the orientation matters: upside down the match is lost
        flipped = frame[::-1]
        assert np.corrcoef(flipped[m], tif[m])[0, 1] < 0.9


def test_real_packed10_needs_linearisation(realdata):
    """Without the 10->12-bit table the packed file does not match PCC's export."""
    base = realdata / CINE_DIR / "CineFiles_jl" / "packed_10"
    tif = tifffile.imread(base.with_suffix(".tif")).astype(np.float64)
    with open_recording(base.with_suffix(".cine")) as rec:
        codes = rec.read_codes(0).astype(np.float64)
    m = (tif > 0) & (tif < 65535)
    assert np.corrcoef(codes[m], tif[m])[0, 1] < TIFF_CORR_MIN


# -- errors ------------------------------------------------------------------------------------
def _one_line(exc: pytest.ExceptionInfo, path: Path) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    assert os.fspath(path) in msg
    return msg


def _cine(tmp_path: Path, rng, name="c.cine", **opts) -> Path:
    frames = _noise_frames(rng, np.uint16, 4096)
    return write_recording(tmp_path / name, frames, fps=FPS, bit_depth=12, **opts)


def test_error_missing_file(tmp_path):
    with pytest.raises(RobotrackError) as exc:
        open_recording(tmp_path / "nope.cine")
    assert "no such file" in _one_line(exc, tmp_path / "nope.cine")


def test_error_unknown_extension(tmp_path):
    p = tmp_path / "x.xyz"
    p.write_bytes(b"hello")
    with pytest.raises(RobotrackError) as exc:
        open_recording(p)
    msg = _one_line(exc, p)
    assert "unknown recording format" in msg and ".cine" in msg and ".tif" in msg


def test_error_wrong_magic(tmp_path, rng):
    p = _cine(tmp_path, rng)
    data = bytearray(p.read_bytes())
    data[:2] = b"XX"
    p.write_bytes(bytes(data))
    with pytest.raises(RobotrackError) as exc:
        open_recording(p)
    assert "not a Phantom cine file" in _one_line(exc, p)
    q = tmp_path / "text.cine"
    q.write_text("this is no cine file at all\n")
    with pytest.raises(RobotrackError, match="not a Phantom cine file"):
        open_recording(q)


@pytest.mark.parametrize("keep", [1, 30, 60, 2000, -100, -1])
def test_error_truncated_cine(tmp_path, rng, keep):
    p = _cine(tmp_path, rng)
    data = p.read_bytes()
    p.write_bytes(data[:keep] if keep > 0 else data[:keep])
    with pytest.raises(RobotrackError) as exc:
        open_recording(p)
    msg = _one_line(exc, p)
    assert "truncated" in msg or "corrupt" in msg or "not a Phantom" in msg


@pytest.mark.parametrize(
    ("table", "field", "value", "words"),
    [
        ("CINEFILEHEADER", "Headersize", 50, "header size"),
        ("CINEFILEHEADER", "OffSetup", 10, "inconsistent offsets"),
        ("CINEFILEHEADER", "OffImageOffsets", 10**9, "truncated"),
        ("BITMAPINFOHEADER", "biSize", 12, "bitmap header size"),
        ("BITMAPINFOHEADER", "biWidth", 0, "image size"),
        ("BITMAPINFOHEADER", "biHeight", 10**6, "image size"),
        ("BITMAPINFOHEADER", "biBitCount", 7, "unsupported cine pixel format"),
        ("BITMAPINFOHEADER", "biSizeImage", 100, "biSizeImage"),
        ("SETUP", "Mark", b"XX", "'ST' mark"),
        ("SETUP", "Length", 60000, "setup length"),
    ],
)
def test_error_corrupt_header_fields(tmp_path, rng, table, field, value, words):
    import struct

    from robotrack.readers import _cine_format as F

    p = _cine(tmp_path, rng)
    data = bytearray(p.read_bytes())
    base = {"CINEFILEHEADER": 0, "BITMAPINFOHEADER": 44, "SETUP": 84}[table]
    pos, fmt = F.field_offsets(getattr(F, table))[field]
    struct.pack_into("<" + fmt, data, base + pos, value)
    p.write_bytes(bytes(data))
    with pytest.raises(RobotrackError) as exc:
        open_recording(p)
    assert words in _one_line(exc, p)


def test_error_offsets_point_outside(tmp_path, rng):
    import struct

    from robotrack.readers import _cine_format as F

    p = _cine(tmp_path, rng)
    data = bytearray(p.read_bytes())
    off_table = F.unpack_table(F.CINEFILEHEADER, bytes(data))["OffImageOffsets"]
    struct.pack_into("<q", data, off_table + 8 * 2, 100)  # image 2 "inside the header"
    p.write_bytes(bytes(data))
    with pytest.raises(RobotrackError, match="points into the header"):
        open_recording(p)


def test_error_zero_frames_cine(tmp_path, rng):
    import struct

    from robotrack.readers import _cine_format as F

    p = _cine(tmp_path, rng)
    data = bytearray(p.read_bytes())
    pos, _ = F.field_offsets(F.CINEFILEHEADER)["ImageCount"]
    struct.pack_into("<I", data, pos, 0)
    p.write_bytes(bytes(data))
    with pytest.raises(RobotrackError) as exc:
        open_recording(p)
    assert "no images" in _one_line(exc, p)


def test_error_zero_frames_other_formats(tmp_path):
    np.save(tmp_path / "empty.npy", np.zeros((0, *SHAPE), np.uint8))
    with pytest.raises(RobotrackError) as exc:
        open_recording(tmp_path / "empty.npy")
    assert "no frames" in _one_line(exc, tmp_path / "empty.npy")
    bad = tmp_path / "empty.avi"
    bad.write_bytes(b"")
    with pytest.raises(RobotrackError, match="cannot open the video|no readable frames"):
        open_recording(bad)


def test_error_raw_colour_cine_refused(tmp_path, rng):
    p = _cine(tmp_path, rng, cfa=3)  # a Bayer pattern code, as colour Phantoms write
    with pytest.raises(RobotrackError) as exc:
        open_recording(p)
    msg = _one_line(exc, p)
    assert "colour" in msg and "Bayer" in msg and "not supported" in msg


def test_error_uninterpolated_colour_header_refused(tmp_path, rng):
    import struct

    p = _cine(tmp_path, rng)
    data = bytearray(p.read_bytes())
    struct.pack_into("<H", data, 4, 2)  # CINEFILEHEADER.Compression = 2 (raw colour)
    p.write_bytes(bytes(data))
    with pytest.raises(RobotrackError, match="Bayer, header Compression 2"):
        open_recording(p)


def test_error_folder_mixed_sizes(tmp_path):
    cv2.imwrite(str(tmp_path / "f1.png"), np.zeros(SHAPE, np.uint8))
    cv2.imwrite(str(tmp_path / "f2.png"), np.zeros(SHAPE, np.uint8))
    cv2.imwrite(str(tmp_path / "f3.png"), np.zeros((SHAPE[0] + 1, SHAPE[1]), np.uint8))
    with pytest.raises(RobotrackError) as exc:
        open_recording(tmp_path)
    msg = _one_line(exc, tmp_path / "f3.png")
    assert "same size" in msg


@pytest.mark.parametrize("ext", ["jpg", "bmp", "tif"])
def test_error_folder_mixed_sizes_other_types(tmp_path, ext):
    for i, shape in enumerate([SHAPE, SHAPE, (SHAPE[0], SHAPE[1] + 2)]):
        cv2.imwrite(str(tmp_path / f"im{i}.{ext}"), np.full(shape, 100, np.uint8))
    with pytest.raises(RobotrackError) as exc:
        open_recording(tmp_path)
    assert "same size" in _one_line(exc, tmp_path / f"im2.{ext}")


def test_error_folder_without_images(tmp_path):
    (tmp_path / "notes.txt").write_text("no images here")
    with pytest.raises(RobotrackError) as exc:
        open_recording(tmp_path)
    assert "no images" in _one_line(exc, tmp_path)


def test_error_corrupt_tiff_and_npy(tmp_path):
    t = tmp_path / "bad.tif"
    t.write_bytes(b"II*\x00garbage")
    with pytest.raises(RobotrackError) as exc:
        open_recording(t)
    _one_line(exc, t)
    n = tmp_path / "bad.npy"
    n.write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(RobotrackError) as exc:
        open_recording(n)
    _one_line(exc, n)
    np.save(tmp_path / "flat.npy", np.zeros(10))
    with pytest.raises(RobotrackError, match="not frames"):
        open_recording(tmp_path / "flat.npy")


def test_contiguous_tiff_read_at_offsets_and_truncation(tmp_path, rng):
    """A contiguous uncompressed stack is read at computed offsets (no page parsing), same
    frames as tifffile; one cut short is refused when opened."""
    frames = rng.integers(0, 65535, (5, *SHAPE), dtype=np.uint16)
    path = tmp_path / "s.tif"
    tifffile.imwrite(path, frames, byteorder=">")  # big-endian: the reader converts
    with open_recording(path, fps=5) as rec:
        assert rec._block is not None and rec.dtype == np.uint16
        for i in (4, 0, 2):
            np.testing.assert_array_equal(rec[i], frames[i])
            assert rec[i].dtype.isnative
    with tifffile.TiffFile(path) as tif:
        end = tif.series[0].dataoffset + 3 * frames[0].nbytes  # two and a half frames
    cut = tmp_path / "cut.tif"
    cut.write_bytes(path.read_bytes()[: end - frames[0].nbytes // 2])
    with pytest.raises(RobotrackError, match="truncated") as exc:
        open_recording(cut, fps=5)
    _one_line(exc, cut)


# -- cine layouts of other cameras / older software, crafted from a written file ----------------
def _layout(path: Path):
    from robotrack.readers import _cine_format as F

    data = bytearray(path.read_bytes())
    hdr = F.unpack_table(F.CINEFILEHEADER, bytes(data))
    n = hdr["ImageCount"]
    offsets = np.frombuffer(bytes(data), "<i8", n, hdr["OffImageOffsets"]).copy()
    return data, hdr, offsets


@pytest.fixture
def ref_and_copy(tmp_path, rng):
    """A written cine (``ref.cine``) and its frames."""
    frames = _noise_frames(rng, np.uint16, 4096)
    ref = write_recording(tmp_path / "ref.cine", frames, fps=FPS, bit_depth=12)
    return ref, frames


def test_cine_32_bit_offsets_table(tmp_path, ref_and_copy):
    ref, frames = ref_and_copy
    data, hdr, offsets = _layout(ref)
    table = hdr["OffImageOffsets"]
    data[table : table + 8 * len(offsets)] = b"\0" * (8 * len(offsets))
    data[table : table + 4 * len(offsets)] = offsets.astype("<u4").tobytes()
    old = tmp_path / "old32.cine"
    old.write_bytes(bytes(data))
    with open_recording(old) as rec:
        assert len(rec) == N_FRAMES
        np.testing.assert_array_equal(rec[-1], frames[-1])


def test_cine_overlapping_offsets_refused(tmp_path, ref_and_copy):
    ref, _ = ref_and_copy
    data, hdr, offsets = _layout(ref)
    offsets[3] = offsets[2] + 100
    data[hdr["OffImageOffsets"] : hdr["OffImageOffsets"] + 8 * len(offsets)] = offsets.astype(
        "<i8"
    ).tobytes()
    bad = tmp_path / "bad.cine"
    bad.write_bytes(bytes(data))
    with pytest.raises(RobotrackError, match="overlap"):
        open_recording(bad)


def test_cine_large_annotation_blocks(tmp_path, ref_and_copy):
    """Cameras that write text annotations: the image starts after the block's own size."""
    ref, frames = ref_and_copy
    data, hdr, offsets = _layout(ref)
    image_bytes = SHAPE[0] * SHAPE[1] * 2
    head = bytes(data[: offsets[0]])
    body, new_offsets, pos = [], [], offsets[0]
    for i, off in enumerate(offsets):
        extra = 40 + 8 * i  # growing, so each image has its own annotation size
        ann = (
            (8 + extra).to_bytes(4, "little")
            + bytes(range(extra))
            + image_bytes.to_bytes(4, "little")
        )
        body.append(ann + bytes(data[off + 8 : off + 8 + image_bytes]))
        new_offsets.append(pos)
        pos += len(body[-1])
    table = hdr["OffImageOffsets"]
    head = bytearray(head)
    head[table : table + 8 * len(offsets)] = np.array(new_offsets, "<i8").tobytes()
    out = tmp_path / "annotated.cine"
    out.write_bytes(bytes(head) + b"".join(body))
    with open_recording(out) as rec:
        for got, want in zip(rec, frames, strict=True):
            np.testing.assert_array_equal(got, want)


def test_cine_short_legacy_setup(tmp_path, ref_and_copy):
    """Old files have a shorter SETUP: fields past its Length are absent, not misread."""
    import struct

    from robotrack.readers import _cine_format as F

    ref, frames = ref_and_copy
    data, hdr, _ = _layout(ref)
    pos, _ = F.field_offsets(F.SETUP)["Length"]
    struct.pack_into("<H", data, hdr["OffSetup"] + pos, 5692)  # as cine_legacy.cine
    old = tmp_path / "old.cine"
    old.write_bytes(bytes(data))
    with open_recording(old) as rec:
        assert rec.metadata["setup_length"] == 5692
        assert rec.metadata["camera_model"].startswith("Phantom (CameraVersion")
        assert rec.fps == round(FPS)  # only the integer FrameRate field exists
        assert rec.bit_depth == 12
        np.testing.assert_array_equal(rec[4], frames[4])


def test_cine_interpolated_colour_becomes_gray(tmp_path, rng):
    import struct

    from robotrack.readers import _cine_format as F

    bgr = [rng.integers(0, 256, (*SHAPE, 3), dtype=np.uint8) for _ in range(3)]
    # write the BGR bytes as an 8-bit image three times as wide, then declare 24 bits
    wide = [f.reshape(SHAPE[0], SHAPE[1] * 3) for f in bgr]
    p = write_recording(tmp_path / "colour.cine", wide, fps=FPS)
    data = bytearray(p.read_bytes())
    base = F.unpack_table(F.CINEFILEHEADER, bytes(data))["OffImageHeader"]
    offs = F.field_offsets(F.BITMAPINFOHEADER)
    struct.pack_into("<i", data, base + offs["biWidth"][0], SHAPE[1])
    struct.pack_into("<H", data, base + offs["biBitCount"][0], 24)
    p.write_bytes(bytes(data))
    with open_recording(p) as rec:
        assert rec.frame_shape == SHAPE and rec.dtype == np.uint8
        assert rec.metadata["pixel_format"] == "bgr24"
        np.testing.assert_array_equal(rec[1], cv2.cvtColor(bgr[1], cv2.COLOR_BGR2GRAY))


def test_imagej_stack_behind_one_ifd_is_memory_mapped(tmp_path, rng):
    """ImageJ writes stacks beyond 4 GB as one IFD followed by all frames."""
    import struct

    data = rng.integers(0, 255, (5, *SHAPE), dtype=np.uint8)
    full = tmp_path / "ij.tif"
    tifffile.imwrite(full, data, imagej=True, metadata={"axes": "TYX", "finterval": 0.01})
    raw = bytearray(full.read_bytes())
    with tifffile.TiffFile(full) as tif:
        first_ifd = tif.pages[0].offset
    n_tags = struct.unpack_from("<H", raw, first_ifd)[0]
    struct.pack_into("<I", raw, first_ifd + 2 + 12 * n_tags, 0)  # end the IFD chain
    one = tmp_path / "one_ifd.tif"
    one.write_bytes(bytes(raw))
    with open_recording(one) as rec:
        assert rec.metadata["pages"] == 1 and len(rec) == 5
        assert rec.fps == pytest.approx(100.0)  # from ImageJ finterval
        np.testing.assert_array_equal(np.stack(list(rec)), data)
        np.testing.assert_array_equal(rec[-2], data[3])


def _mutate(data: bytes, rng: np.random.Generator, header_bytes: int) -> bytes:
    d = bytearray(data)
    mode = rng.integers(0, 3)
    if mode == 0:  # random bytes in the header region
        for _ in range(rng.integers(1, 8)):
            d[rng.integers(0, min(len(d), header_bytes))] = rng.integers(0, 256)
    elif mode == 1:  # cut anywhere
        d = d[: rng.integers(0, len(d))]
    else:  # a random 8-byte word (offsets, sizes, counts)
        p = rng.integers(0, min(len(d), header_bytes))
        d[p : p + 8] = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
    return bytes(d)


@pytest.mark.parametrize("ext", [".cine", ".tif", ".npy"])
def test_broken_files_give_robotrack_errors_only(tmp_path, ext):
    """Seeded corruption of written files: either readable or a RobotrackError, never
    another exception (which the CLI would report as an internal error)."""
    rng = np.random.default_rng(7)
    frames = _noise_frames(rng, np.uint16, 4096)
    src = write_recording(tmp_path / f"src{ext}", frames, fps=FPS, bit_depth=12)
    data = src.read_bytes()
    header = {".cine": 12000, ".tif": 400, ".npy": 128}[ext]
    outcomes = {"ok": 0, "refused": 0}
    for k in range(120):
        p = tmp_path / f"broken{k}{ext}"
        p.write_bytes(_mutate(data, rng, header))
        try:
            with open_recording(p) as rec:
                for frame in rec:
                    assert frame.shape == rec.frame_shape
            outcomes["ok"] += 1
        except RobotrackError as exc:
            assert "\n" not in str(exc)
            outcomes["refused"] += 1
    assert outcomes["refused"] > 10  # the corruption is real


@pytest.mark.parametrize("name", ["r.cine", "p.cine", "r.tif", "r.npy", "frames", "r.avi"])
def test_iteration_memory_does_not_grow_with_length(tmp_path, name):
    """Reading frame by frame never holds the recording: the peak of traced (numpy)
    allocations while iterating stays a few frames, far below the file size."""
    import tracemalloc

    n, shape = 60, (96, 128)
    rng = np.random.default_rng(3)
    dtype = np.uint8 if name.endswith(".avi") else np.uint16
    high = 256 if dtype == np.uint8 else 4096
    opts = {"codec": "FFV1"} if name.endswith(".avi") else {}
    if name == "p.cine":
        opts = {"packing": "12"}
    frames = (rng.integers(0, high, shape, dtype=dtype) for _ in range(n))
    path = write_recording(tmp_path / name, frames, fps=FPS, **opts)
    frame_bytes = shape[0] * shape[1] * np.dtype(dtype).itemsize
    with open_recording(path) as rec:
        tracemalloc.start()
        try:
            total = 0
            for frame in rec:
                total += int(frame[0, 0])
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert peak < 12 * frame_bytes < n * frame_bytes / 4
