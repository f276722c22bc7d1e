"""``robotrack flow``: the output contract (files, columns, run.json), the API's tables
byte for byte, and bad input (exit 2, one line)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from robotrack.cli import main
from robotrack.flow import (
    FIGURES,
    MAP_COLUMNS,
    SUMMARY_COLUMNS,
    TRACK_COLUMNS,
    VELOCITY_COLUMNS,
    measure_flow,
)
from robotrack.synth import write_synth
from robotrack.synth.flow import render_flow, robot_track


@pytest.fixture
def run(capsys):
    """``robotrack ARGS`` in this process: (exit status, stdout, stderr)."""

    def _run(*args: str):
        with pytest.raises(SystemExit) as exc:
            main(list(args))
        out, err = capsys.readouterr()
        return exc.value.code, out, err

    return _run


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("flow")
    r = render_flow(flow="rotation", n_frames=8, width=192, height=128, seed=6)
    path = write_synth(r, folder / "rotation.npy")
    return path, r


def test_cli_outputs_and_api_identical(recording, tmp_path, run):
    path, _ = recording
    out = tmp_path / "cli"
    code, stdout, stderr = run("flow", str(path), "--out", str(out), "--px-per-mm", "10", "--fps", "50",
                "-j", "1")  # fmt: skip
    assert code == 0, stderr
    assert stderr == ""
    assert "tracks" in stdout and "lab frame" in stdout
    tables = {"tracks.csv": TRACK_COLUMNS, "velocities.csv": VELOCITY_COLUMNS,
              "flow_map.csv": MAP_COLUMNS, "summary.csv": SUMMARY_COLUMNS}  # fmt: skip
    for name, cols in tables.items():
        df = pd.read_csv(out / name)
        assert list(df.columns) == cols, name
        assert len(df) > 0, name
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(
        f"{s}.png" for s in FIGURES
    )
    side = json.loads((out / "run.json").read_text())
    assert side["command"] == "flow"
    assert side["parameters"]["map_frame"] == "lab"
    assert side["parameters"]["px_per_mm"] == 10.0
    assert side["inputs"][0]["checksum"].startswith("sha256:")
    assert side["results"]["n_frames"] == 8
    # the API writes the same tables, byte for byte
    api = measure_flow(path, px_per_mm=10, fps=50, jobs=2).save(tmp_path / "api", figures=False)
    for name in tables:
        assert (api / name).read_bytes() == (out / name).read_bytes(), name
    assert not (api / "figures").exists()
    tr = pd.read_csv(out / "tracks.csv")
    assert tr["x_mm"].max() < 19.2 and tr["y_mm"].max() < 12.8  # x = column / px_per_mm


def test_cli_follow_track_says_robot_frame(tmp_path, run):
    r = render_flow(flow="burrow", n_frames=5, width=480, height=200, seed=2, speed_mm_s=10.0)
    path = write_synth(r, tmp_path / "burrow.npy")
    track_dir = tmp_path / "track"
    track_dir.mkdir()
    robot_track(r.truth).to_csv(track_dir / "frames.csv", index=False)
    out = tmp_path / "out"
    code, _, stderr = run("flow", str(path), "--out", str(out), "--px-per-mm", "10", "--fps",
                          "50", "--follow-track", str(track_dir), "--no-figures", "--cell-mm",
                          "3")  # fmt: skip
    assert code == 0, stderr
    side = json.loads((out / "run.json").read_text())
    assert side["parameters"]["map_frame"] == "robot"
    assert "co-moving" in side["parameters"]["map_frame_description"]
    assert side["parameters"]["cell_mm"] == 3.0
    assert not (out / "figures").exists()
    assert pd.read_csv(out / "summary.csv")["map_frame"].iloc[0] == "robot"


def _one_line_error(result, *words):
    code, stdout, stderr = result
    assert code == 2, stderr
    assert stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robotrack: error: "), stderr
    for w in words:
        assert w in lines[0]


def test_cli_bad_input(recording, tmp_path, run):
    path, r = recording
    out = str(tmp_path / "o")
    _one_line_error(run("flow", str(tmp_path / "none.avi"), "--out", out, "--px-per-mm", "10"),
                    "none.avi", "no such file")  # fmt: skip
    one = render_flow(flow="rotation", n_frames=1, width=96, height=64)
    one = write_synth(one, tmp_path / "one.npy")
    _one_line_error(run("flow", str(one), "--out", out, "--px-per-mm", "10", "--fps", "50"),
                    "one.npy", "single frame")  # fmt: skip
    _one_line_error(run("flow", str(path), "--out", out, "--fps", "50"), "--px-per-mm")
    track = tmp_path / "frames.csv"
    pd.DataFrame({"frame": [500, 501], "head_x_mm": [1.0, 1.0], "head_y_mm": [1.0, 1.0],
                  "tail_x_mm": [0.0, 0.0], "tail_y_mm": [1.0, 1.0]}).to_csv(track, index=False)  # fmt: skip
    _one_line_error(run("flow", str(path), "--out", out, "--px-per-mm", "10", "--fps", "50",
                         "--follow-track", str(track)), "frames.csv", "does not match")  # fmt: skip
    _one_line_error(run("flow", str(path), "--out", out, "--px-per-mm", "10", "--fps", "50",
                         "--follow", "--follow-track", str(track)), "not both")  # fmt: skip
    _one_line_error(run("flow", str(path), "--out", out, "--px-per-mm", "10", "--fps", "50",
                         "--cell-mm", "0"), "--cell-mm")  # fmt: skip
    assert not Path(out).exists() or not (Path(out) / "tracks.csv").exists()
