"""write_recording: streaming, every format's file layout, options and errors."""

from __future__ import annotations

import gc
import json
import struct
import weakref
from datetime import UTC, datetime
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from robotrack import RobotrackError
from robotrack.readers import _cine_format as F
from robotrack.readers import open_recording
from robotrack.readers.cine import LUT10_TO_12, pack10, pack12
from robotrack.writers import write_recording

SHAPE = (37, 53)
N_FRAMES = 9
FPS = 250.0
TIME_TOL_S = 1e-6  # TIME64 has 2**-32 s resolution; ISO strings keep microseconds
ALL_OUTPUTS = ["a.avi", "a.mp4", "a.mov", "a.mkv", "a.tif", "a.cine", "a.npy", "frames"]


def _frames(rng, n=N_FRAMES, dtype=np.uint16, high=4096):
    return [rng.integers(0, high, SHAPE, dtype=dtype) for _ in range(n)]


class _Tracked:
    """A generator of frames that checks old frames were released (streaming)."""

    def __init__(self, rng, n=N_FRAMES, dtype=np.uint8, high=256):
        self.rng, self.n, self.dtype, self.high = rng, n, dtype, high
        self.refs: list[weakref.ref] = []
        self.max_alive = 0

    def __iter__(self):
        for _ in range(self.n):
            gc.collect()
            # frame 0 may be kept (it fixes shape and dtype); others must be gone
            alive = sum(r() is not None for r in self.refs[1:-1])
            self.max_alive = max(self.max_alive, alive)
            frame = self.rng.integers(0, self.high, SHAPE, dtype=self.dtype)
            self.refs.append(weakref.ref(frame))
            yield frame


@pytest.mark.parametrize("name", ALL_OUTPUTS)
def test_frames_are_streamed(tmp_path, rng, name):
    gen = _Tracked(rng)
    path = write_recording(tmp_path / name, gen, fps=FPS)
    assert gen.max_alive == 0
    with open_recording(path) as rec:
        assert len(rec) == N_FRAMES and rec.fps == pytest.approx(FPS)
    # nothing temporary left behind
    leftovers = [p.name for p in tmp_path.rglob("*") if ".part" in p.name]
    assert leftovers == []


@pytest.mark.parametrize("name", ALL_OUTPUTS)
def test_n_frames_mismatch_is_an_error(tmp_path, rng, name):
    with pytest.raises(RobotrackError, match="expected 5 frames, got"):
        write_recording(tmp_path / name, iter(_frames(rng, 4, np.uint8, 256)), fps=FPS, n_frames=5)
    with pytest.raises(RobotrackError, match="expected 3 frames"):
        write_recording(tmp_path / name, iter(_frames(rng, 4, np.uint8, 256)), fps=FPS, n_frames=3)
    if name != "frames":  # a failed file write leaves no file
        assert not (tmp_path / name).exists()
    assert [p.name for p in tmp_path.rglob("*") if ".part" in p.name] == []


def test_npy_with_and_without_n_frames_agree(tmp_path, rng):
    frames = _frames(rng)
    a = write_recording(tmp_path / "a.npy", frames, fps=FPS)  # len() known: open_memmap
    b = write_recording(tmp_path / "b.npy", iter(frames), fps=FPS)  # unknown: header last
    np.testing.assert_array_equal(np.load(a), np.stack(frames))
    np.testing.assert_array_equal(np.load(b), np.stack(frames))
    meta = json.loads((tmp_path / "b.npy.json").read_text())
    assert meta["fps"] == FPS and meta["bit_depth"] == 16


def test_tiff_is_multipage_with_fps(tmp_path, rng):
    frames = _frames(rng)
    path = write_recording(tmp_path / "a.tif", frames, fps=FPS, bit_depth=12)
    with tifffile.TiffFile(path) as tif:
        assert len(tif.pages) == N_FRAMES
        desc = json.loads(tif.pages[0].description)
        assert desc["fps"] == FPS and desc["bit_depth"] == 12
        np.testing.assert_array_equal(tif.pages[4].asarray(), frames[4])


def test_folder_png_16_bit_and_meta(tmp_path, rng):
    frames = _frames(rng)
    path = write_recording(tmp_path / "f", frames, fps=FPS, bit_depth=12)
    files = sorted(p.name for p in path.glob("*.png"))
    assert files == [f"frame_{i:06d}.png" for i in range(N_FRAMES)]
    head = (path / files[0]).read_bytes()[:26]
    assert head[24] == 16  # PNG IHDR bit depth
    assert cv2.imread(str(path / files[3]), cv2.IMREAD_UNCHANGED).dtype == np.uint16
    meta = json.loads((path / "robotrack_meta.json").read_text())
    assert meta == {
        "fps": FPS,
        "bit_depth": 12,
        "n_frames": N_FRAMES,
        "frame_shape": list(SHAPE),
        "writer": "robotrack",
    }
    # writing again replaces the earlier frames
    write_recording(path, frames[:3], fps=FPS)
    with open_recording(path) as rec:
        assert len(rec) == 3
    # but a folder that holds other images is refused
    cv2.imwrite(str(path / "holiday.png"), frames[0])
    with pytest.raises(RobotrackError, match="other images"):
        write_recording(path, frames, fps=FPS)


def test_video_scales_uint16_by_bit_depth(tmp_path):
    ramp = np.tile(np.linspace(0, 4095, SHAPE[1] + 1)[: SHAPE[1]], (SHAPE[0], 1))
    frame = np.rint(ramp).astype(np.uint16)
    path = write_recording(tmp_path / "a.avi", [frame] * 3, fps=FPS, bit_depth=12, codec="FFV1")
    with open_recording(path) as rec:
        got = rec[1][: SHAPE[0], : SHAPE[1]]
    np.testing.assert_array_equal(got, np.rint(frame * (255 / 4095)).astype(np.uint8))
    assert got[0, 0] == 0 and got[0, -1] == round(int(frame[0, -1]) * 255 / 4095)


def _parse_cine(path: Path):
    data = path.read_bytes()
    hdr = F.unpack_table(F.CINEFILEHEADER, data)
    bmi = F.unpack_table(F.BITMAPINFOHEADER, data, hdr["OffImageHeader"])
    setup = F.unpack_table(F.SETUP, data, hdr["OffSetup"])
    n = hdr["ImageCount"]
    offsets = np.frombuffer(data, "<i8", n, hdr["OffImageOffsets"])
    return data, hdr, bmi, setup, offsets


def test_cine_layout_like_a_real_cine(tmp_path, rng):
    frames = _frames(rng)
    trig = datetime(2024, 5, 23, 17, 47, 57, 630878, tzinfo=UTC)
    path = write_recording(
        tmp_path / "a.cine",
        frames,
        fps=FPS,
        bit_depth=12,
        trigger_time=trig,
        exposure_s=1.5e-3,
        first_image_number=-4,
        camera_model="Phantom test",
        serial=1234,
    )
    data, hdr, bmi, setup, offsets = _parse_cine(path)
    assert hdr["Type"] == b"CI" and hdr["Headersize"] == 44 and hdr["Version"] == 1
    assert hdr["ImageCount"] == N_FRAMES and hdr["FirstImageNo"] == -4
    assert abs(F.time64_to_seconds(hdr["TriggerTime"]) - trig.timestamp()) < TIME_TOL_S
    assert bmi["biWidth"] == SHAPE[1] and bmi["biHeight"] == SHAPE[0] > 0  # bottom-up
    assert bmi["biBitCount"] == 16 and bmi["biCompression"] == 0
    assert setup["Mark"] == b"ST" and setup["Length"] == F.table_size(F.SETUP)
    assert setup["RealBPP"] == 12 and setup["FrameRate"] == FPS and setup["dFrameRate"] == FPS
    assert setup["ShutterNs"] == 1_500_000 and setup["Serial"] == 1234
    assert hdr["OffSetup"] + setup["Length"] <= hdr["OffImageOffsets"]
    image_bytes = SHAPE[0] * SHAPE[1] * 2
    assert np.all(np.diff(offsets) == 8 + image_bytes)
    for i in (0, N_FRAMES - 1):
        ann = struct.unpack_from("<I", data, offsets[i])[0]
        raw = np.frombuffer(data, "<u2", SHAPE[0] * SHAPE[1], offsets[i] + ann)
        np.testing.assert_array_equal(raw.reshape(SHAPE), frames[i][::-1])  # rows bottom-up
    assert offsets[-1] + 8 + image_bytes == len(data)
    with open_recording(path) as rec:
        md = rec.metadata
        assert md["first_image_number"] == -4 and md["serial"] == 1234
        assert md["camera_model"] == "Phantom test"
        assert md["exposure_s"] == pytest.approx(1.5e-3)
        assert md["exposure_s_measured"] == pytest.approx(1.5e-3, rel=1e-6)
        ours = datetime.fromisoformat(md["trigger_time"])
        assert abs((ours - trig).total_seconds()) < TIME_TOL_S
        np.testing.assert_allclose(
            rec.frame_times_s, (np.arange(N_FRAMES) - 4) / FPS, atol=TIME_TOL_S
        )
        assert rec[3:].frame_times_s[0] == pytest.approx(-1 / FPS, abs=TIME_TOL_S)


def test_cine_packed_layouts(tmp_path, rng):
    # codes whose 12-bit value is unique on the curve (the table has a few flat steps)
    unique_codes = np.unique(LUT10_TO_12, return_index=True)[1]
    codes = [rng.choice(unique_codes, SHAPE) for _ in range(3)]
    on_curve = [LUT10_TO_12[c] for c in codes]
    p10 = write_recording(tmp_path / "p10.cine", on_curve, fps=FPS, packing="10")
    data, hdr, bmi, setup, offsets = _parse_cine(p10)
    assert bmi["biCompression"] == 256 and bmi["biBitCount"] == 16
    assert setup["RealBPP"] == 10  # the file holds 10-bit codes, as Phantom writes them
    n_bytes = (SHAPE[0] * SHAPE[1] * 10 + 7) // 8
    assert bmi["biSizeImage"] == n_bytes
    raw = data[offsets[1] + 8 : offsets[1] + 8 + n_bytes]
    assert raw == pack10(codes[1].ravel())  # rows top-down, as in real packed files
    with open_recording(p10) as rec:
        np.testing.assert_array_equal(rec.read_codes(1), codes[1])
        np.testing.assert_array_equal(rec[1], on_curve[1])
        assert rec.bit_depth == 12

    vals = _frames(rng, 3)
    p12 = write_recording(tmp_path / "p12.cine", vals, fps=FPS, packing="12")
    data, hdr, bmi, setup, offsets = _parse_cine(p12)
    assert bmi["biCompression"] == 1024 and setup["RealBPP"] == 12
    n_bytes = (SHAPE[0] * SHAPE[1] * 12 + 7) // 8
    assert data[offsets[2] + 8 : offsets[2] + 8 + n_bytes] == pack12(vals[2].ravel())


def test_cine_packed10_encodes_off_curve_values_to_nearest_code(tmp_path, rng):
    frame = rng.integers(0, 4096, SHAPE).astype(np.uint16)
    path = write_recording(tmp_path / "p.cine", [frame], fps=FPS, packing="10")
    with open_recording(path) as rec:
        back = rec[0].astype(int)
    # the nearest value on the curve: never further than half the local step
    lut = LUT10_TO_12.astype(int)
    nearest = np.abs(lut[None, :] - frame.reshape(-1, 1).astype(int)).min(axis=1)
    np.testing.assert_array_equal(np.abs(back - frame.astype(int)).ravel(), nearest)


def test_cine_8_bit(tmp_path, rng):
    frames = _frames(rng, 4, np.uint8, 256)
    path = write_recording(tmp_path / "a.cine", frames, fps=FPS, first_image_number=-3)
    _, hdr, bmi, setup, _ = _parse_cine(path)
    assert bmi["biBitCount"] == 8 and setup["RealBPP"] == 8
    assert F.time64_to_iso(hdr["TriggerTime"]) is None  # no trigger time given
    assert F.time64_to_seconds(hdr["TriggerTime"]) < F.UNSET_TIME_BEFORE_S
    with open_recording(path) as rec:
        assert rec.metadata["trigger_time"] is None and rec.metadata["exposure_s"] is None
        # the per-image time stamps still count from the (nominal) trigger
        np.testing.assert_allclose(rec.frame_times_s, (np.arange(4) - 3) / FPS, atol=TIME_TOL_S)
        np.testing.assert_array_equal(rec[2], frames[2])


# -- errors -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ALL_OUTPUTS)
def test_error_parent_is_a_file(tmp_path, rng, name):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(RobotrackError) as exc:
        write_recording(blocker / "sub" / name, _frames(rng, 2, np.uint8, 256), fps=FPS)
    assert "\n" not in str(exc.value) and str(blocker) in str(exc.value)


@pytest.mark.parametrize("name", ["a.avi", "a.cine", "frames"])
def test_error_unwritable_folder(tmp_path, rng, monkeypatch, name):
    import os

    real_access = os.access
    locked = tmp_path / "locked"
    locked.mkdir()
    target = locked / name

    def access(path, mode, *args, **kwargs):  # as for a user without write permission
        if os.fspath(path) in (os.fspath(locked), os.fspath(target)) and mode & os.W_OK:
            return False
        return real_access(path, mode, *args, **kwargs)

    monkeypatch.setattr(os, "access", access)
    if name == "frames":
        target.mkdir()
    with pytest.raises(RobotrackError, match="not writable") as exc:
        write_recording(target, _frames(rng, 2, np.uint8, 256), fps=FPS)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    ("kwargs", "frames", "words"),
    [
        ({"fps": 0}, None, "fps must be positive"),
        ({"fps": "fast"}, None, "fps must be a number"),
        ({"fps": FPS, "n_frames": 0}, None, "n_frames"),
        ({"fps": FPS, "bit_depth": 20}, None, "bit_depth"),
        ({"fps": FPS}, [], "no frames"),
        ({"fps": FPS}, [np.zeros(SHAPE, np.float32)], "uint8 or uint16"),
        ({"fps": FPS}, [np.zeros((*SHAPE, 3), np.uint8)], "2-D"),
        ({"fps": FPS}, [np.zeros(SHAPE, np.uint8), np.zeros((5, 5), np.uint8)], "frame 1"),
        ({"fps": FPS, "packing": "11"}, None, "packing must be one of"),
        ({"fps": FPS, "wobble": 1}, None, "unknown option"),
        ({"fps": FPS, "codec": "MJPG"}, None, "codec= applies only to video"),
        ({"fps": FPS, "bit_depth": 10}, "big", "more than 10 bits"),
        ({"fps": FPS, "trigger_time": "noon"}, None, "trigger_time"),
        ({"fps": FPS, "trigger_time": datetime(2020, 1, 1)}, None, "timezone"),
        ({"fps": FPS, "exposure_s": "long"}, None, "exposure_s must be a number"),
        ({"fps": FPS, "exposure_s": -1e-3}, None, "exposure_s must be between"),
    ],
)
def test_error_bad_arguments_cine(tmp_path, rng, kwargs, frames, words):
    if frames is None:
        frames = _frames(rng, 2)
    elif frames == "big":
        frames = [np.full(SHAPE, 2000, np.uint16)]
    with pytest.raises(RobotrackError, match=words):
        write_recording(tmp_path / "a.cine", frames, **kwargs)
    assert not (tmp_path / "a.cine").exists()


def test_error_unknown_extension_and_codec(tmp_path, rng):
    with pytest.raises(RobotrackError, match="cannot write recordings with extension '.gif'"):
        write_recording(tmp_path / "a.gif", _frames(rng, 2), fps=FPS)
    with pytest.raises(RobotrackError, match="OpenCV cannot write"):
        write_recording(tmp_path / "a.avi", _frames(rng, 2, np.uint8, 256), fps=FPS, codec="ZZZZ")
    with pytest.raises(RobotrackError, match="4-character"):
        write_recording(tmp_path / "a.avi", _frames(rng, 2, np.uint8, 256), fps=FPS, codec="X")
    with pytest.raises(RobotrackError, match="image_format"):
        write_recording(tmp_path / "f", _frames(rng, 2), fps=FPS, image_format="gif")
    with pytest.raises(RobotrackError, match="needs uint16"):
        write_recording(tmp_path / "a.cine", _frames(rng, 2, np.uint8, 256), fps=FPS, packing="12")


@pytest.mark.parametrize(
    ("opts", "dtype", "high"),
    [
        ({}, np.uint8, 256),
        ({"bit_depth": 12}, np.uint16, 4096),
        ({"packing": "12"}, np.uint16, 4096),
    ],
)
def test_cine_written_is_read_by_pims(tmp_path, rng, opts, dtype, high):
    """An independent reader (pims, optional) sees the same frames, size and rate."""
    pims = pytest.importorskip("pims")
    frames = [rng.integers(0, high, (36, 52), dtype=dtype) for _ in range(4)]
    path = write_recording(tmp_path / "a.cine", frames, fps=FPS, exposure_s=1e-4, **opts)
    seq = pims.Cine(str(path))
    try:
        assert len(seq) == 4 and seq.frame_rate == FPS
        for i, f in enumerate(frames):
            np.testing.assert_array_equal(np.asarray(seq[i]), f)
    finally:
        seq.close()


def test_packed10_codes_read_by_pims(tmp_path, rng):
    pims = pytest.importorskip("pims")
    codes = rng.integers(0, 1024, (36, 52))
    path = write_recording(tmp_path / "p.cine", [LUT10_TO_12[codes]], fps=FPS, packing="10")
    seq = pims.Cine(str(path))
    try:
        with open_recording(path) as rec:
            np.testing.assert_array_equal(np.asarray(seq[0]), rec.read_codes(0))
    finally:
        seq.close()
