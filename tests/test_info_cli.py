"""``robotrack info``: human and JSON output, errors as one line with exit status 2, and
every real Phantom .cine's frame count, size and frame rate."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from robotrack.cli import main
from robotrack.writers import write_recording

SHAPE = (37, 53)
FPS = 80.0
JSON_KEYS = {
    "path",
    "format",
    "n_frames",
    "width",
    "height",
    "fps",
    "dtype",
    "bit_depth",
    "metadata",
}
FPS_REL_TOL = 1e-6


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out, err = capsys.readouterr()
    return exc.value.code, out, err


@pytest.fixture
def cine(tmp_path, rng):
    frames = [rng.integers(0, 4096, SHAPE, dtype=np.uint16) for _ in range(6)]
    return write_recording(
        tmp_path / "r.cine", frames, fps=FPS, bit_depth=12, first_image_number=-2
    )


def test_info_json(cine, capsys):
    code, out, err = _run(["info", str(cine), "--json"], capsys)
    assert code == 0 and err == ""
    info = json.loads(out)
    assert set(info) == JSON_KEYS
    assert info["format"] == "cine" and info["n_frames"] == 6
    assert (info["width"], info["height"]) == (SHAPE[1], SHAPE[0])
    assert info["fps"] == FPS and info["dtype"] == "uint16" and info["bit_depth"] == 12
    assert info["metadata"]["first_image_number"] == -2
    assert out.count("\n") == 1  # one JSON object on one line


def test_info_human(cine, capsys):
    code, out, _ = _run(["info", str(cine)], capsys)
    assert code == 0
    lines = dict(
        (k.strip(), v.strip()) for k, v in (ln.split(":", 1) for ln in out.splitlines()[:8])
    )
    assert lines["format"] == "cine" and lines["n_frames"] == "6"
    assert lines["width"] == f"{SHAPE[1]} px" and lines["height"] == f"{SHAPE[0]} px"
    assert lines["fps"] == "80 Hz" and lines["bit_depth"] == "12"
    assert "first_image_number" in out and "metadata:" in out


def test_info_fps_override_and_unknown_fps(tmp_path, rng, capsys):
    folder = tmp_path / "imgs"
    write_recording(folder, [rng.integers(0, 255, SHAPE, dtype=np.uint8)] * 3, fps=FPS)
    (folder / "robotrack_meta.json").unlink()
    code, out, _ = _run(["info", str(folder), "--json"], capsys)
    assert code == 0 and json.loads(out)["fps"] is None
    code, out, _ = _run(["info", str(folder)], capsys)
    assert "fps:        unknown" in out
    code, out, _ = _run(["info", str(folder), "--json", "--fps", "12.5"], capsys)
    assert json.loads(out)["fps"] == 12.5
    code, _, err = _run(["info", str(folder), "--fps", "-3"], capsys)
    assert code == 2 and "fps" in err


def _errors(tmp_path, cine_path):
    missing = tmp_path / "missing.cine"
    unknown = tmp_path / "clip.xyz"
    unknown.write_text("?")
    truncated = tmp_path / "cut.cine"
    truncated.write_bytes(cine_path.read_bytes()[:-500])
    magic = tmp_path / "magic.cine"
    magic.write_bytes(b"XX" + cine_path.read_bytes()[2:])
    empty = tmp_path / "empty.npy"
    np.save(empty, np.zeros((0, *SHAPE), np.uint8))
    mixed = tmp_path / "mixed"
    write_recording(mixed, [np.zeros(SHAPE, np.uint8)] * 2, fps=FPS)
    import cv2

    cv2.imwrite(str(mixed / "frame_000002.png"), np.zeros((5, 7), np.uint8))
    return [
        (missing, "no such file"),
        (unknown, "unknown recording format"),
        (truncated, "truncated"),
        (magic, "not a Phantom cine file"),
        (empty, "no frames"),
        (mixed / "frame_000002.png", "same size"),
    ], mixed


def test_info_errors_are_one_line_exit_2(tmp_path, cine, capsys):
    cases, mixed = _errors(tmp_path, cine)
    for path, words in cases:
        target = mixed if path.parent == mixed else path
        code, out, err = _run(["info", str(target)], capsys)
        assert code == 2, (path, err)
        assert out == ""
        assert err.count("\n") == 1 and err.startswith("robotrack: error: ")
        assert str(path) in err and words in err
        assert "Traceback" not in err


def test_info_debug_shows_traceback(tmp_path, capsys):
    code, _, err = _run(["--debug", "info", str(tmp_path / "missing.avi")], capsys)
    assert code == 2 and "Traceback" in err and "no such file" in err


# -- every real .cine -----------------------------------------------------------------------
CINE_DIR = "cine_phantom_samples"
# Frame counts / sizes / rates: pims readout (peer tool), PCC XML where exported, and
# SOURCES.md for the two facts pims cannot give: packed_10.cine has 3 frames of 128x128,
# cine_781.cine was saved with decimation 10 from 90 000 fps (9 000 fps in the file).
SOURCES_FRAMES = {"CineFiles_jl/packed_10": (3, 128, 128)}
SOURCES_DECIMATION = {"pims/cine_781": 10}
REAL = [
    "CineFiles_jl/8bpp",
    "CineFiles_jl/12bpp",
    "CineFiles_jl/cam_1",
    "CineFiles_jl/packed_10",
    "CineFiles_jl/dt_test",
    "pims/cine_781",
    "pims/cine_legacy",
]


def _expected(realdata, name):
    ref = json.loads((realdata / CINE_DIR / "pims_reference_readout.json").read_text())[
        f"{name}.cine"
    ]
    xml_path = realdata / CINE_DIR / f"{name}.xml"
    if name in SOURCES_FRAMES:
        n, h, w = SOURCES_FRAMES[name]
    else:
        n, (h, w) = ref["n_frames"], ref["frame0_shape"]
    if xml_path.exists():
        root = ET.parse(xml_path).getroot()
        fps = float(root.findtext(".//FrameRateDouble") or root.findtext(".//FrameRate"))
        assert (int(root.findtext(".//biWidth")), int(root.findtext(".//biHeight"))) == (w, h)
    else:
        fps = ref["frame_rate_header"] / SOURCES_DECIMATION.get(name, 1)
    return n, w, h, fps


@pytest.mark.parametrize("name", REAL)
def test_info_on_real_cines(realdata, name, capsys):
    n, w, h, fps = _expected(realdata, name)
    code, out, err = _run(["info", str(realdata / CINE_DIR / f"{name}.cine"), "--json"], capsys)
    assert code == 0, err
    info = json.loads(out)
    assert (info["n_frames"], info["width"], info["height"]) == (n, w, h)
    assert info["fps"] == pytest.approx(fps, rel=FPS_REL_TOL)
    assert info["format"] == "cine" and info["metadata"]["camera_model"].startswith("Phantom")
    code, out, _ = _run(["info", str(realdata / CINE_DIR / f"{name}.cine")], capsys)
    assert f"n_frames:   {n}\n" in out and f"width:      {w} px" in out
