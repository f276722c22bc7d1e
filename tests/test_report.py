"""Report writers: atomic writes, fixed columns, checksums, sidecars; CLI error handling."""

from __future__ import annotations

import json
import os

import numpy as np
import pandas as pd
import pytest

import robotrack
from robotrack import report
from robotrack.cli import main


def test_write_csv_keeps_columns_when_empty(tmp_path):
    path = report.write_csv(None, tmp_path / "t.csv", columns=["a_mm", "b_mm_s"])
    assert path.read_text().strip() == "a_mm,b_mm_s"
    assert list(pd.read_csv(path).columns) == ["a_mm", "b_mm_s"]


def test_write_csv_orders_fixed_columns_first(tmp_path):
    df = pd.DataFrame({"extra": [1], "b": [2.0], "a": [3.0]})
    out = pd.read_csv(report.write_csv(df, tmp_path / "t.csv", columns=["a", "b", "c"]))
    assert list(out.columns) == ["a", "b", "c", "extra"]
    assert out.loc[0, "a"] == 3.0
    assert np.isnan(out.loc[0, "c"])


def test_write_csv_numeric_fast_path_matches_pandas(tmp_path, rng):
    """Large numeric tables take the fast writer; its text is pandas' text, byte for byte."""
    n = 1500
    x = rng.normal(0, 50, n) * 10.0 ** rng.integers(-8, 8, n)
    x[[0, 1, 2, 3, 4]] = [np.nan, np.inf, -np.inf, -0.0, 0.1 + 0.2]
    df = pd.DataFrame(
        {
            "frame": np.repeat(np.arange(n // 3), 3),
            "i": rng.integers(-5, 5, n).astype(np.int32),
            "ok": rng.random(n) < 0.5,
            "x_mm": x,
            "t_s": np.arange(n) / 7.0,
        }
    )
    assert report._numeric_csv(df) is not None
    text = report.write_csv(df, tmp_path / "t.csv").read_text()
    assert text == df.to_csv(index=False, lineterminator="\n")
    # a text column: pandas writes it
    df["flag"] = "ok"
    assert report._numeric_csv(df) is None
    assert report.write_csv(df, tmp_path / "u.csv").read_text() == df.to_csv(
        index=False, lineterminator="\n"
    )


FIXED_POINT_TOL = 0.5e-6  # half the last decimal of 6


def test_write_csv_fixed_point_decimals(tmp_path, rng):
    """Float columns named in ``decimals`` are rounded to that many decimals (trailing
    zeros dropped, NaN empty, inf kept), integers exact; anything else goes to pandas."""
    assert report._fixed_point_csv(pd.DataFrame({"b": [True, False]}), {}) is None
    n = 500
    x = rng.normal(0, 300, n)
    x[:6] = [np.nan, np.inf, -np.inf, -1e-9, 2.5, -123.0000004]
    df = pd.DataFrame({"frame": np.arange(n) - 7, "i": np.arange(n) % 3, "x_mm": x})
    path = report.write_csv(df, tmp_path / "f.csv", decimals={"x_mm": 6})
    lines = path.read_text().splitlines()
    assert lines[0] == "frame,i,x_mm"
    assert lines[1:7] == ["-7,0,", "-6,1,inf", "-5,2,-inf", "-4,0,0.0", "-3,1,2.5",
                          "-2,2,-123.0"]  # fmt: skip
    back = pd.read_csv(path)
    np.testing.assert_array_equal(back["frame"], df["frame"])
    np.testing.assert_array_equal(back["i"], df["i"])
    fin = np.isfinite(x)
    np.testing.assert_allclose(back["x_mm"][fin], x[fin], rtol=0, atol=FIXED_POINT_TOL)
    # a float column without decimals, a text column or a huge value: pandas' text
    for bad in (
        df.assign(y=1.5),
        df.assign(flag="ok"),
        df.assign(x_mm=np.where(np.arange(n) == 3, 1e13, x)),
    ):
        assert report._fixed_point_csv(bad, {"x_mm": 6}) is None
    out = report.write_csv(df.assign(flag="ok"), tmp_path / "g.csv", decimals={"x_mm": 6})
    assert out.read_text() == df.assign(flag="ok").to_csv(index=False, lineterminator="\n")


def test_atomic_write_leaves_no_temporary_file(tmp_path):
    report.atomic_write_text(tmp_path / "x.txt", "hello")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.txt"]


def test_atomic_write_gives_usual_permissions(tmp_path):
    path = report.atomic_write_text(tmp_path / "x.txt", "hello")
    assert path.stat().st_mode & 0o777 == 0o666 & ~report._UMASK


def test_atomic_file_written_in_pieces(tmp_path):
    """Pieces appear at ``path`` only on commit; an error inside the ``with`` block leaves
    the old file and no temporary one."""
    target = tmp_path / "t.csv"
    target.write_text("old")
    with pytest.raises(RuntimeError), report.AtomicFile(target) as fh:
        fh.write(b"a,b\n")
        raise RuntimeError("a frame failed")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]
    with report.AtomicFile(target) as fh:
        fh.write(b"a,b\n")
        fh.write(b"1,2\n")
        assert target.read_text() == "old"
        assert fh.commit() == target
    assert target.read_text() == "a,b\n1,2\n"
    assert target.stat().st_mode & 0o777 == 0o666 & ~report._UMASK
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


def test_atomic_write_keeps_old_file_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "x.txt"
    target.write_text("old")

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(report.os, "replace", boom)
    with pytest.raises(OSError):
        report.atomic_write_text(target, "new")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.txt"]


def test_checksum_file_and_folder(tmp_path):
    a = tmp_path / "a.bin"
    a.write_bytes(b"abc")
    assert report.checksum(a) == (
        "sha256:ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    )
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "1.png").write_bytes(b"x")
    first = report.checksum(folder)
    (folder / "1.png").write_bytes(b"y")
    assert report.checksum(folder) != first


def test_checksum_cache(tmp_path, monkeypatch):
    """A settled file's checksum is cached under its stat; a change of the file (size or
    modification time) is hashed anew; a file modified just now, and folders, are not
    cached; the cache can be turned off."""
    import hashlib
    import time

    cache = tmp_path / "cache"
    monkeypatch.setenv(report.CACHE_DIR_ENV, str(cache))
    a = tmp_path / "a.bin"
    a.write_bytes(b"abc")
    sha_abc = "sha256:ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    assert report.checksum(a) == sha_abc
    assert not (cache / "checksums").exists()  # modified just now: not cached
    old = time.time() - 3600
    os.utime(a, (old, old))
    calls = []
    real_new = hashlib.new

    def counting_new(name, *args, **kwargs):
        calls.append(name)
        return real_new(name, *args, **kwargs)

    from robotrack.readers import checksum as checksum_mod

    monkeypatch.setattr(checksum_mod.hashlib, "new", counting_new)
    assert report.checksum(a) == sha_abc and len(calls) == 1  # hashed, then cached
    assert len(list((cache / "checksums").iterdir())) == 1
    assert report.checksum(a) == sha_abc and len(calls) == 1  # from the cache
    assert report.checksum(a, algorithm="sha1").startswith("sha1:") and len(calls) == 2
    a.write_bytes(b"abd")  # same size, new modification time
    os.utime(a, (old + 1, old + 1))
    assert report.checksum(a) == "sha256:" + real_new("sha256", b"abd").hexdigest()
    assert len(calls) == 3
    assert report.checksum(a, cache=False) == report.checksum(a) and len(calls) == 4
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "1.png").write_bytes(b"x")
    os.utime(folder / "1.png", (old, old))
    report.checksum(folder)
    report.checksum(folder)
    assert len(calls) == 6  # folders are hashed every time
    monkeypatch.setenv(report.CACHE_DIR_ENV, "off")
    report.checksum(a)
    assert len(calls) == 7
    # a cache folder that cannot be written: checksums still work
    monkeypatch.setenv(report.CACHE_DIR_ENV, str(a))  # a file, not a folder
    assert report.checksum(a).startswith("sha256:")


def test_sidecar_records_version_parameters_checksum(tmp_path):
    src = tmp_path / "in.bin"
    src.write_bytes(b"abc")
    path = report.write_sidecar(
        tmp_path / "run.json",
        command="track",
        parameters={"px_per_mm": np.float64(8.0), "bad": float("nan")},
        inputs=[src],
    )
    record = json.loads(path.read_text())
    assert record["robotrack_version"] == robotrack.__version__
    assert record["command"] == "track"
    assert record["parameters"] == {"px_per_mm": 8.0, "bad": None}
    assert record["inputs"][0]["checksum"].startswith("sha256:ba7816bf")


def test_cli_user_error_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\nnope = 1\n")

    @robotrack.cli.cli.command("_probe_config", hidden=True)
    def _probe() -> None:
        robotrack.load_config(bad)

    try:
        with pytest.raises(SystemExit) as info:
            main(["_probe_config"])
    finally:
        robotrack.cli.cli.commands.pop("_probe_config", None)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("robotrack: error:")
    assert "robot.nope" in err[0] and str(bad) in err[0]


def test_cli_help_lists_all_commands(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for name in ("info", "synth", "track", "grains", "fit", "batch"):
        assert name in out
