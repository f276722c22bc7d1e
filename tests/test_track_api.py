"""The back-lit stage's Python API (robotrack.backlit.track → TrackResult) against the
command, and the track paper cuts: the body-length warning, the overlay video, the broken
video's one-line message."""

from __future__ import annotations

import copy
import doctest
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import robotrack
from robotrack import RobotrackError
from robotrack.backlit import SUMMARY_COLUMNS, TrackResult, stage, track, tracking
from robotrack.cli import main
from robotrack.synth import render_robot, write_synth

TABLES = ("summary.csv", "frames.csv", "centerlines.csv")
#: Grey levels: the yellow centerline drawn over the dark body brightens it by about 100;
#: away from the drawing, MPEG-4 keeps the frame to a few levels.
DRAWN_MIN_GREY = 50
UNDRAWN_MEAN_GREY = 5
FISH_ROBOT = dict(length_mm=4.0, body_diameter_mm=0.3, magnet_diameter_mm=0.8,
                  neck_diameter_mm=0.8)  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("api")
    kw = dict(n_frames=40, fps=100.0, px_per_mm=6.0, width=280, height=130, f_hz=8.0,
              amplitude_mm=3.0, speed_mm_s=10.0, heading_deg=175.0, noise=3.0,
              motion_blur=False, seed=5)  # fmt: skip
    path = write_synth(render_robot(**kw), folder / "tiny.avi")
    return path, track(path, px_per_mm=6.0, f_nominal=8.0, jobs=1)


def test_api_and_cli_write_identical_tables(tiny, tmp_path):
    path, res = tiny
    assert isinstance(res, TrackResult)
    api = res.save(tmp_path / "api", figures=False)
    assert api == tmp_path / "api"
    with pytest.raises(SystemExit) as exc:
        main(["track", str(path), "--out", str(tmp_path / "cli"), "--px-per-mm", "6",
              "--f-nominal", "8", "--no-figures", "-j", "1"])  # fmt: skip
    assert exc.value.code == 0
    for name in TABLES:
        data = (api / name).read_bytes()
        assert data == (tmp_path / "cli" / name).read_bytes(), name
    a, c = (json.loads((d / "run.json").read_text()) for d in (api, tmp_path / "cli"))
    for run in (a, c):
        run["parameters"]["tracking_info"].pop("timing_s")  # (wall-clock seconds)
    assert a["parameters"] == c["parameters"] and a["results"] == c["results"]
    assert a["inputs"] == c["inputs"]
    # the in-memory tables are the files
    summary = pd.read_csv(api / "summary.csv")
    assert list(summary.columns) == list(SUMMARY_COLUMNS)
    assert list(res.summary.index) == list(SUMMARY_COLUMNS)
    assert summary.loc[0, "n_tracked"] == res.summary["n_tracked"] == 40
    assert summary.loc[0, "f_Hz"] == pytest.approx(res.summary["f_Hz"], rel=1e-12)
    assert np.isnan(summary.loc[0, "warning"]) and res.summary["warning"] == ""
    assert res.warnings == () and a["results"]["warnings"] == []
    frames = pd.read_csv(api / "frames.csv")
    assert np.allclose(frames["head_x_mm"], res.frames["head_x_mm"], rtol=1e-12)
    assert len(res.centerlines) == 40 * 50


def test_an_open_recording_is_tracked_and_left_open(tiny, tmp_path):
    path, res = tiny
    with robotrack.open(path) as rec:
        again = track(rec, px_per_mm=6.0, f_nominal=8.0, jobs=1)
        assert again.recording is rec
        assert np.asarray(rec[3]).shape == (130, 280)  # still open
    pd.testing.assert_frame_equal(again.frames, res.frames)
    # closed by its owner: reopened to be read again (the contact sheet, the overlay)
    with robotrack.open(again.write_overlay_video(tmp_path / "ov.mp4")) as ov:
        assert len(ov) == 40
    with pytest.raises(RobotrackError, match="unknown figure format 'tiff'"):
        again.save(tmp_path / "o", figure_format=("png", "tiff"))
    assert not (tmp_path / "o").exists()  # checked before anything is written


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"head": "front"}, "head must be one of auto, left"),
        ({"executor": "gpu"}, "executor must be one of auto, process, thread"),
        ({"n_points": 3}, "n_points must be >= 5"),
        ({"fps": -1.0}, "fps must be positive"),
        ({"px_per_mm": "big"}, "--px-per-mm must be a positive number or 'auto'"),
        ({"px_per_mm": -2.0}, "px_per_mm must be positive"),
        ({"max_interpolated_frames": -1}, "max_interpolated_frames must be >= 0"),
        ({"roi_margin_mm": 0.0}, "roi_margin_mm must be positive"),
        ({"n_background": 0}, "n_background must be >= 1"),
    ],
)
def test_bad_options_are_clear_errors(tmp_path, options, message):
    kw = {"px_per_mm": 6.0, "fps": 50.0, **options}
    with pytest.raises(RobotrackError, match=message.replace("(", r"\(")):
        track(tmp_path / "not_read.avi", **kw)


def test_missing_calibration_is_an_api_error(tmp_path):
    frames = render_robot(n_frames=5, width=120, height=60, px_per_mm=2.0, seed=1).array()
    np.save(tmp_path / "f.npy", frames)
    with pytest.raises(RobotrackError, match="missing calibration: the image scale"):
        track(tmp_path / "f.npy")


def test_jobs_default_is_the_available_cores_at_most_four(monkeypatch):
    monkeypatch.setattr(stage, "_available_cores", lambda: 16)
    assert stage._streams(None) == stage._streams(0) == 4
    monkeypatch.setattr(stage, "_available_cores", lambda: 2)
    assert stage._streams(None) == 2 and stage._streams(3) == 3


def test_length_warning_threshold():
    tracked = np.ones(5, bool)
    ok = stage.length_warning(np.full(5, 6.0 * 32.0 * 1.24), tracked, 6.0, 32.0)
    off = stage.length_warning(np.full(5, 6.0 * 32.0 * 1.26), tracked, 6.0, 32.0)
    assert ok is None
    assert off == ("the tracked body is 40.3 mm long, the configured robot 32 mm (+26 %): "
                   "check --px-per-mm (or use --px-per-mm auto)")  # fmt: skip
    assert stage.length_warning(np.full(5, np.nan), tracked, 6.0, 32.0) is None


def test_wrong_scale_warns_everywhere(tiny, tmp_path, capsys):
    # the 32 mm robot rendered at 6 px/mm, told 9 px/mm: a 21 mm body
    path, _ = tiny
    out = tmp_path / "o"
    with pytest.raises(SystemExit) as exc:
        main(["track", str(path), "--out", str(out), "--px-per-mm", "9", "--no-figures"])
    assert exc.value.code == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("robotrack: warning: the tracked body is 21.")
    assert "configured robot 32 mm (-33 %): check --px-per-mm" in err[0]
    warning = err[0].removeprefix("robotrack: warning: ")
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns)[-1] == "warning" and summary.loc[0, "warning"] == warning
    run = json.loads((out / "run.json").read_text())
    assert run["results"]["warnings"] == [warning] and run["results"]["warning"] == warning


def _fish_config(tmp_path):
    path = tmp_path / "fish.toml"
    robot = "\n".join(f"{k} = {v}" for k, v in FISH_ROBOT.items())
    path.write_text(f"[robot]\n{robot}\n\n[tracking]\nroi_margin_mm = 1.0\n")
    return path


def test_real_zebrafish_at_a_third_of_its_scale_warns(realdata, tmp_path, capsys):
    """The free-swimming larva (about 4 mm) at its own scale: no warning; at a scale 3x too
    small its tracked body is three times the configured length: a warning naming
    --px-per-mm."""
    path = realdata / "zebrafish_stytra" / "fish_free_500fps.tif"
    with robotrack.open(path, fps=500.0) as rec:
        k = tracking.estimate_scale(rec[:100], length_mm=FISH_ROBOT["length_mm"])
    config = _fish_config(tmp_path)
    for name, px in (("right", k), ("small", k / 3)):
        with pytest.raises(SystemExit) as exc:
            main(["track", str(path), "--out", str(tmp_path / name), "--px-per-mm", str(px),
                  "--fps", "500", "--config", str(config), "--no-figures", "-j", "1"])  # fmt: skip
        assert exc.value.code == 0
        err = capsys.readouterr().err
        summary = pd.read_csv(tmp_path / name / "summary.csv")
        assert summary.loc[0, "n_tracked"] > 0.9 * summary.loc[0, "n_frames"]
        if name == "right":
            assert err == "" and summary["warning"].isna().all()
        else:
            assert err.startswith("robotrack: warning: the tracked body is ")
            assert "configured robot 4 mm (+" in err and "check --px-per-mm" in err
            assert summary.loc[0, "warning"] in err


def test_bundled_samples_do_not_warn():
    """The sample clips' robots have the configured length at their scale (one of each
    format here; the whole campaign's summaries have an empty warning too)."""
    folder = Path(__file__).parents[1] / "sample_videos"
    manifest = pd.read_csv(folder / "manifest.csv")
    backlit = manifest[manifest["kind"] == "backlit"]
    picked = backlit.groupby(backlit["path"].str.rsplit(".", n=1).str[-1]).head(1)
    assert len(picked) == 3  # .avi, .mp4, .cine
    for run in picked.itertuples():
        res = track(folder / run.path, px_per_mm=run.px_per_mm, fps=run.fps, jobs=1)
        assert res.n_tracked == res.summary["n_frames"] and res.warnings == (), run.path


def test_overlay_video(tiny, tmp_path):
    path, res = tiny
    out = res.write_overlay_video(tmp_path / "ov" / "overlay.mp4")
    assert out == tmp_path / "ov" / "overlay.mp4"
    assert [p.name for p in out.parent.iterdir()] == ["overlay.mp4"]  # no partial file left
    with robotrack.open(path) as rec, robotrack.open(out) as ov:
        assert len(ov) == len(rec) == 40 and ov.frame_shape == (130, 280)
        assert ov.fps == pytest.approx(100.0)
        for i in (0, 25):
            a, b = np.asarray(rec[i], int), np.asarray(ov[i], int)
            pts = res.points_px[i, 10:]  # away from the head's red disc
            rows, cols = np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)
            assert np.median(b[rows, cols] - a[rows, cols]) > 2 * DRAWN_MIN_GREY
            assert np.mean(b[rows, cols] - a[rows, cols] > DRAWN_MIN_GREY) > 0.9
            far = np.ones(a.shape, bool)  # away from the centerline and the label
            for x, y in res.points_px[i]:
                far[max(int(y) - 8, 0) : int(y) + 9, max(int(x) - 8, 0) : int(x) + 9] = False
            far[:25, :140] = False
            assert np.abs(b - a)[far].mean() < UNDRAWN_MEAN_GREY


def test_cli_overlay_video(tiny, tmp_path):
    path, _ = tiny
    with pytest.raises(SystemExit) as exc:
        main(["track", str(path), "--out", str(tmp_path), "--px-per-mm", "6", "--no-figures",
              "--overlay-video"])  # fmt: skip
    assert exc.value.code == 0
    with robotrack.open(tmp_path / "overlay.mp4") as ov:
        assert len(ov) == 40


def _broken(path, out, how):
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(7)
    if how == "garbled":  # the stream headers after the main AVI header overwritten
        data[0x58 : 0x58 + 2000] = rng.integers(0, 256, 2000, dtype=np.uint8).tobytes()
    else:  # truncated inside the headers
        data = data[:3000]
    out.write_bytes(bytes(data))
    return out


@pytest.mark.parametrize("how", ["garbled", "truncated"])
def test_broken_avi_gives_one_line(tiny, tmp_path, how):
    """Before: FFmpeg's and OpenCV's own lines, with raw bytes of the file (not UTF-8),
    came before robotrack's message."""
    path = _broken(tiny[0], tmp_path / "broken.avi", how)
    code = "import sys; from robotrack.cli import main; main(sys.argv[1:])"
    commands = [["info", str(path)]]
    if how == "garbled":
        commands.append(["track", str(path), "--out", str(tmp_path / "o"), "--px-per-mm", "6"])
    for args in commands:
        done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True,
                              timeout=120)  # fmt: skip
        assert done.returncode == 2
        err = done.stderr.decode("utf-8")  # valid UTF-8
        assert err.count("\n") == 1 and err.startswith("robotrack: error: "), err
        assert "broken.avi: cannot open the video" in err


def test_broken_avi_after_a_video_was_opened(tiny, tmp_path):
    """In a notebook that opened a video through OpenCV before importing robotrack."""
    path = _broken(tiny[0], tmp_path / "broken.avi", "garbled")
    code = (
        "import sys, cv2\n"
        "cv2.VideoCapture(sys.argv[1]).release()\n"
        "import robotrack\n"
        "try:\n"
        "    robotrack.open(sys.argv[2])\n"
        "except robotrack.RobotrackError as exc:\n"
        "    print(exc)\n"
    )
    done = subprocess.run([sys.executable, "-c", code, str(tiny[0]), str(path)],
                          capture_output=True, timeout=120)  # fmt: skip
    assert done.stderr == b""
    assert b"cannot open the video" in done.stdout


def test_docstring_examples(monkeypatch, tmp_path):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    result = doctest.testmod(stage, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 10 and result.failed == 0


def test_the_robot_config_is_not_changed_by_a_run(tiny):
    cfg = copy.deepcopy(robotrack.load_config())
    before = copy.deepcopy(cfg)
    res = track(tiny[0], px_per_mm=6.0, config=cfg, jobs=1)
    assert cfg == before and res.parameters["robot"] == cfg["robot"]


def test_cli_figure_formats(tiny, tmp_path):
    """--figure-format (repeatable) writes every figure in each format; PDFs embed their
    fonts (TrueType), SVGs draw text as paths; without it only PNGs are written."""
    from robotrack.backlit.stage import FIGURE_NAMES

    path, _ = tiny
    args = ["track", str(path), "--px-per-mm", "6", "-j", "1"]
    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", str(tmp_path / "v"), "--figure-format", "pdf",
              "--figure-format", "svg"])  # fmt: skip
    assert exc.value.code == 0
    written = sorted(p.name for p in (tmp_path / "v" / "figures").iterdir())
    assert written == sorted(f"{n}.{ext}" for n in FIGURE_NAMES for ext in ("pdf", "svg"))
    pdf = (tmp_path / "v" / "figures" / "curtain.pdf").read_bytes()
    assert b"/FontFile2" in pdf and b"/Type3" not in pdf
    assert b"<text" not in (tmp_path / "v" / "figures" / "curtain.svg").read_bytes()
    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", str(tmp_path / "d")])
    assert exc.value.code == 0
    assert sorted(p.suffix for p in (tmp_path / "d" / "figures").iterdir()) == [".png"] * len(
        FIGURE_NAMES
    )
