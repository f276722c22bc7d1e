"""Tests of ``robotrack batch``: manifest checks, fault isolation, resume, executors, report.

The machinery is tested with small stage functions defined here (they read a tiny ``.npy``
"recording" and write the stage's files), so that these tests are fast and exercise the
batch itself; ``test_real_stages_end_to_end`` runs the real stages on tiny renders.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from robotrack import RobotrackError, batch, load_config
from robotrack.cli import cli
from robotrack.plots import campaign
from robotrack.report import write_csv, write_json

# Aggregates (mean, std over trials) against pandas on the same rows: float round-off only.
AGG_TOL = 1e-12


def _count(out_dir: Path, run_id: str) -> None:
    # out_dir = OUT/runs/<run_id>; one line per stage call, appended atomically
    with open(Path(out_dir).parent.parent / "calls.log", "a", encoding="utf-8") as fh:
        fh.write(run_id + "\n")


def _load(recording: str) -> np.ndarray:
    try:
        return np.load(recording, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise RobotrackError(f"cannot decode the recording ({exc})", path=recording) from None


def fake_track(
    recording, out_dir, *, px_per_mm=None, fps=None, config=None, background=None, figures=True
):
    """A stand-in for the back-lit runner (track + save): metrics from the pixels,
    centerlines of a travelling wave."""
    frames = _load(recording)
    if os.environ.get("ROBOTRACK_TEST_INTERRUPT") == Path(out_dir).name:
        raise KeyboardInterrupt
    time.sleep(float(os.environ.get("ROBOTRACK_TEST_SLOW_S", "0")))
    _count(out_dir, Path(out_dir).name)
    n, h, w = frames.shape
    fps = fps or 100.0
    px = px_per_mm or 8.0
    m = frames.reshape(n, -1).mean(axis=1)
    row = {
        "n_frames": n,
        "n_tracked": n,
        "fps": fps,
        "px_per_mm": px,
        "f_Hz": float(np.round(m[0] / 10, 3)),
        "A_r_mm": float(m.mean() / 50),
        "A_b_mm": float(m.std() / 50 + 0.1),
        "v_phi_mm_s": 80.0,
        "U_r_mm_s": float(m.max() / 10),
        "wavelength_mm": 12.0,
        "length_mm": 32.0,
        "heading_deg": 0.0,
    }
    row.update(
        {
            f"{k}_err": 0.01
            for k in (
                "f_Hz",
                "A_r_mm",
                "A_b_mm",
                "v_phi_mm_s",
                "U_r_mm_s",
                "wavelength_mm",
                "length_mm",
                "heading_deg",
            )
        }
    )
    write_csv(pd.DataFrame([row]), Path(out_dir) / "summary.csv")
    s = np.linspace(0, 32, 20)
    t = np.arange(n) / fps
    cl = pd.DataFrame(
        {
            "frame": np.repeat(np.arange(n), s.size),
            "t_s": np.repeat(t, s.size),
            "i": np.tile(np.arange(s.size), n),
            "x_mm": np.tile(s, n) + np.repeat(t, s.size),
            "y_mm": (2 * np.sin(2 * np.pi * (np.tile(s, n) / 12 - 5 * np.repeat(t, s.size)))),
        }
    )
    write_csv(cl, Path(out_dir) / "centerlines.csv")
    write_json({"command": "track"}, Path(out_dir) / "run.json")
    return row


def fake_grains(
    recording,
    out_dir,
    *,
    px_per_mm,
    roi=None,
    follow=None,
    reference=None,
    reference_roi=None,
    invert=False,
    plane_mm=None,
    fps=None,
    config=None,
    figures=True,
):
    """A stand-in for the laser runner (measure_grains + save)."""
    frames = _load(recording)
    _count(out_dir, Path(out_dir).name)
    row = {
        "n_frames": frames.shape[0],
        "fps": fps or 100.0,
        "px_per_mm": px_per_mm,
        "phi_over_phi_o_mean": float(frames.mean() / 255),
        "area_fraction_mean": 0.4,
        "plane_mm": plane_mm,
    }
    write_csv(pd.DataFrame([row]), Path(out_dir) / "summary.csv")
    return row


def fake_fit(summary, out_dir, *, config=None, mu_k=None, figures=True):
    """A stand-in for the fit runner: one row per bed."""
    df = summary if isinstance(summary, pd.DataFrame) else pd.read_csv(summary)
    fit = df.groupby("h_b_cm").agg(n_runs=("U_r_mm_s", "size")).reset_index()
    fit["phi"] = 0.5
    write_csv(fit, Path(out_dir) / "fit.csv")
    return {"n_beds": len(fit)}


#: The stand-in stages, as runners (``run_batch(..., runners=FAKE)``).
FAKE = {"backlit": fake_track, "laser": fake_grains, "fit": fake_fit}


def _recording(path: Path, rng: np.random.Generator, *, level: float) -> Path:
    frames = np.clip(rng.normal(level, 5, size=(6, 12, 20)), 0, 255).astype(np.uint8)
    np.save(path, frames)
    return path


def _campaign(tmp_path: Path, rng: np.random.Generator, *, corrupt: bool = False) -> Path:
    """A manifest of 2 beds x 2 fields x 2 trials back-lit + 2 laser runs."""
    rec = tmp_path / "rec"
    rec.mkdir()
    lines = ["path,kind,h_b_cm,f_Hz,B_mT,trial,plane_mm,fps,px_per_mm,roi_mm,reference"]
    for h_b in (0, 1):
        for b in (2, 4):
            for trial in (1, 2):
                name = f"hb{h_b}cm_f5Hz_B{b}mT_t{trial}.npy"
                _recording(rec / name, rng, level=40 + 10 * b + 20 * h_b + trial)
                lines.append(f"rec/{name},backlit,{h_b},5,{b},{trial},0,100,8,,")
    for plane in (0, 5):
        name = f"laser_hb1_z{plane}.npy"
        _recording(rec / name, rng, level=100 + plane)
        lines.append(f"rec/{name},laser,1,6,4,1,{plane},100,8,2 2 10 10,")
    if corrupt:
        (rec / "broken.npy").write_bytes(b"\x93NUMPY this is not a recording")
        lines.append("rec/broken.npy,backlit,1,5,4,3,0,100,8,,")
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("\n".join(lines) + "\n")
    return manifest


def _ragged_free(folder: Path) -> None:
    """Every CSV parses with one consistent width, and no temporary file is left."""
    assert not list(folder.rglob("*.tmp")), "temporary files left behind"
    for csv_path in folder.rglob("*.csv"):
        text = csv_path.read_text()
        widths = {len(line.split(",")) for line in text.splitlines() if '"' not in line}
        assert len(widths) <= 1, f"ragged CSV {csv_path}"
        pd.read_csv(csv_path)


@pytest.fixture
def cfg():
    return load_config()


def test_run_id_is_readable_and_unique():
    assert batch.run_id_for("backlit", 1, 6, 4, 1) == "hb1_f6_B4_t1_backlit"
    assert batch.run_id_for("backlit", 0.5, 12.5, 4, 2) == "hb0p5_f12p5_B4_t2_backlit"
    assert batch.run_id_for("laser", 1, 6, 4, 1, 5) == "hb1_f6_B4_t1_laser_z5"
    assert batch.run_id_for("laser", 1, 6, 4, 1, 0) != batch.run_id_for("laser", 1, 6, 4, 1, 5)


def test_bad_manifest_lists_every_problem_with_line_numbers(tmp_path, rng, cfg):
    _recording(tmp_path / "a.npy", rng, level=50)
    _recording(tmp_path / "b.npy", rng, level=60)
    manifest = tmp_path / "manifest.csv"
    manifest.write_text(
        "path,kind,h_b_cm,f_Hz,B_mT,trial,plane_mm\n"  # line 1
        "a.npy,backlit,1,5,4,1,0\n"  # 2: fine
        "missing.npy,backlit,1,5,4,2,0\n"  # 3: missing file
        "b.npy,sideways,1,5,4,3,0\n"  # 4: unknown kind
        "a.npy,backlit,1,5,4,1,0\n"  # 5: duplicate of line 2
        "b.npy,backlit,1,five,4,4,0\n"  # 6: bad number
        "b.npy,laser,1,5,4,1,0\n"  # 7: laser without px_per_mm
    )
    with pytest.raises(batch.ManifestError) as info:
        batch.read_manifest(manifest, config=cfg)
    problems = info.value.problems
    joined = "\n".join(problems)
    assert len(problems) == 5, joined
    assert any(p.startswith("line 3:") and "not found" in p for p in problems)
    assert any(p.startswith("line 4:") and "unknown kind" in p for p in problems)
    assert any(p.startswith("line 5:") and "duplicate" in p and "line 2" in p for p in problems)
    assert any(p.startswith("line 6:") and "f_Hz" in p and "number" in p for p in problems)
    assert any(p.startswith("line 7:") and "px_per_mm" in p for p in problems)

    # through the CLI: every problem on its own line, exit status 2, nothing written
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["batch", str(manifest), "--out", str(out)])
    assert res.exit_code == 2, res.output
    for p in problems:
        assert p in res.output
    assert not out.exists()


def test_missing_required_column_is_reported(tmp_path, rng, cfg):
    _recording(tmp_path / "a.npy", rng, level=50)
    manifest = tmp_path / "m.csv"
    manifest.write_text("path,h_b_cm,f_Hz,trial\na.npy,1,5,1\n")
    with pytest.raises(batch.ManifestError) as info:
        batch.read_manifest(manifest, config=cfg)
    problems = info.value.problems
    assert sum("missing required column 'kind'" in p for p in problems) == 1
    assert sum("missing required column 'B_mT'" in p for p in problems) == 1
    assert len(problems) == 2, problems  # reported once per column, not once per row
    # with a filename pattern the column is only missing where the names cannot give it
    pattern = "hb{h_b_cm}cm_f{f_Hz}Hz_B{B_mT}mT_t{trial}.npy"
    with pytest.raises(batch.ManifestError) as info:
        batch.read_manifest(manifest, config=cfg, pattern=pattern)
    problems = info.value.problems
    assert len(problems) == 2, problems
    assert any("'B_mT'" in p and "lines 2 " in p and "pattern" in p for p in problems)
    _recording(tmp_path / "hb1cm_f5Hz_B4mT_t1.npy", rng, level=50)
    manifest.write_text("path,kind\nhb1cm_f5Hz_B4mT_t1.npy,backlit\n")
    (run,) = batch.read_manifest(manifest, config=cfg, pattern=pattern)
    assert run.run_id == "hb1_f5_B4_t1_backlit"


def test_pattern_fills_values_and_manifest_overrides(tmp_path, rng, cfg):
    rec = tmp_path / "day"
    rec.mkdir()
    pattern = "hb{h_b_cm}cm_f{f_Hz}Hz_B{B_mT}mT_t{trial}.npy"
    _recording(rec / "hb1cm_f6Hz_B4mT_t1.npy", rng, level=50)
    _recording(rec / "hb2cm_f0p5Hz_B3.5mT_t2.npy", rng, level=50)
    _recording(rec / "unrelated.npy", rng, level=50)
    runs = batch.scan_directory(rec, config=cfg, pattern=pattern)
    assert [r.run_id for r in runs] == ["hb1_f6_B4_t1_backlit", "hb2_f0p5_B3p5_t2_backlit"]
    # a manifest.csv in the folder overrides the names (here: the field, and the kind of one)
    (rec / "manifest.csv").write_text(
        "path,kind,B_mT,px_per_mm\nhb1cm_f6Hz_B4mT_t1.npy,,5,\n"
        "hb2cm_f0p5Hz_B3.5mT_t2.npy,laser,,9\n"
    )
    runs = {r.run_id: r for r in batch.scan_directory(rec, config=cfg, pattern=pattern)}
    assert set(runs) == {"hb1_f6_B5_t1_backlit", "hb2_f0p5_B3p5_t2_laser_z0"}
    assert runs["hb2_f0p5_B3p5_t2_laser_z0"].px_per_mm == 9.0
    # and a manifest CSV with empty cells takes them from the pattern
    manifest = tmp_path / "m.csv"
    manifest.write_text(
        "path,kind,h_b_cm,f_Hz,B_mT,trial\nday/hb1cm_f6Hz_B4mT_t1.npy,backlit,3,,,\n"
    )
    (run,) = batch.read_manifest(manifest, config=cfg, pattern=pattern)
    assert (run.h_b_cm, run.f_Hz, run.B_mT, run.trial) == (3.0, 6.0, 4.0, 1)


def test_corrupt_recording_fails_alone(tmp_path, rng, cfg):
    manifest = _campaign(tmp_path, rng, corrupt=True)
    runs = batch.read_manifest(manifest, config=cfg)
    out = tmp_path / "out"
    res = batch.run_batch(runs, out, config=cfg, executor="serial", runners=FAKE, figures=False)
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns) == list(batch.SUMMARY_COLUMNS)
    assert len(summary) == len(runs) == 11
    bad = summary[summary["path"] == "rec/broken.npy"]
    assert bad["status"].tolist() == ["error"]
    assert "cannot decode" in bad["error"].iloc[0]
    assert (summary.drop(bad.index)["status"] == "ok").all()
    assert res.n_error == 1 and res.failed
    assert not (out / "runs" / bad["run_id"].iloc[0] / "done.json").exists()
    # the conditions, planes, fit and report are written all the same
    cond = pd.read_csv(out / "conditions.csv")
    assert list(cond.columns) == list(batch.CONDITION_COLUMNS)
    row = cond[(cond.h_b_cm == 1) & (cond.B_mT == 4)].iloc[0]
    assert (row["n_trials"], row["n_failed"]) == (2, 1)
    ok = summary[(summary.h_b_cm == 1) & (summary.B_mT == 4) & (summary.status == "ok")]
    assert abs(row["A_r_mm_mean"] - ok["A_r_mm"].mean()) <= AGG_TOL
    assert abs(row["A_r_mm_std"] - ok["A_r_mm"].std(ddof=1)) <= AGG_TOL
    planes = pd.read_csv(out / "planes.csv")
    assert sorted(planes["plane_mm"]) == [0, 5]
    assert (out / "fit" / "fit.csv").is_file()
    assert "broken.npy" in (out / "report.html").read_text()
    _ragged_free(out)


def test_cli_exit_status_is_1_when_a_run_failed(tmp_path, rng, monkeypatch):
    manifest = _campaign(tmp_path, rng, corrupt=True)
    for kind, runner in FAKE.items():
        monkeypatch.setitem(batch.DEFAULT_RUNNERS, kind, runner)
    out = tmp_path / "out"
    res = CliRunner().invoke(
        cli, ["batch", str(manifest), "--out", str(out), "--executor", "serial", "--no-figures"]
    )
    assert res.exit_code == 1, res.output
    assert "1 of 11 runs failed" in res.output
    assert f"report: {(out / 'report.html').resolve()}" in res.output
    assert (out / "summary.csv").is_file()


def test_interrupted_batch_resumes_without_redoing_finished_runs(tmp_path, rng, cfg, monkeypatch):
    manifest = _campaign(tmp_path, rng)
    runs = batch.read_manifest(manifest, config=cfg)
    out = tmp_path / "out"
    victim = runs[4].run_id
    monkeypatch.setenv("ROBOTRACK_TEST_INTERRUPT", victim)
    with pytest.raises(KeyboardInterrupt):
        batch.run_batch(runs, out, config=cfg, executor="serial", runners=FAKE, figures=False)
    _ragged_free(out)
    assert not (out / "summary.csv").exists()
    finished = [r.run_id for r in runs[:4]]
    assert all((out / "runs" / rid / "done.json").is_file() for rid in finished)
    assert not (out / "runs" / victim / "done.json").exists()
    mtimes = {rid: (out / "runs" / rid / "done.json").stat().st_mtime_ns for rid in finished}
    calls_before = (out / "calls.log").read_text().split()

    monkeypatch.delenv("ROBOTRACK_TEST_INTERRUPT")
    res = batch.run_batch(runs, out, config=cfg, executor="serial", runners=FAKE, figures=False)
    calls_after = (out / "calls.log").read_text().split()[len(calls_before) :]
    assert sorted(calls_after) == sorted(r.run_id for r in runs[4:])
    assert res.n_skipped == 4 and res.n_error == 0
    assert {
        rid: (out / "runs" / rid / "done.json").stat().st_mtime_ns for rid in finished
    } == mtimes
    _ragged_free(out)

    # a third run reuses everything; a changed recording or parameter, or --force, redoes
    res = batch.run_batch(runs, out, config=cfg, executor="serial", runners=FAKE, figures=False)
    assert res.n_skipped == len(runs)
    _recording(Path(runs[0].path), np.random.default_rng(7), level=99)
    res = batch.run_batch(runs, out, config=cfg, executor="serial", runners=FAKE, figures=False)
    assert res.n_skipped == len(runs) - 1
    res = batch.run_batch(runs, out, config=cfg, executor="serial", runners=FAKE, figures=True)
    assert res.n_skipped == 0  # figures on: different parameters
    res = batch.run_batch(
        runs, out, config=cfg, executor="serial", runners=FAKE, figures=True, force=True
    )
    assert res.n_skipped == 0


def test_half_written_run_is_redone(tmp_path, rng, cfg):
    manifest = _campaign(tmp_path, rng)
    runs = batch.read_manifest(manifest, config=cfg)[:2]
    out = tmp_path / "out"
    batch.run_batch(runs, out, config=cfg, executor="serial", runners=FAKE, figures=False)
    run_dir = out / "runs" / runs[1].run_id
    (run_dir / "summary.csv").unlink()  # an output listed in done.json has gone
    (run_dir / "stale.csv").write_text("x\n1\n")
    res = batch.run_batch(runs, out, config=cfg, executor="serial", runners=FAKE, figures=False)
    assert res.n_skipped == 1
    assert (run_dir / "summary.csv").is_file() and not (run_dir / "stale.csv").exists()


def test_serial_process_and_dask_give_identical_results(tmp_path, rng, cfg):
    import distributed  # in the test extra: a missing install must fail, not skip

    manifest = _campaign(tmp_path, rng, corrupt=True)
    runs = batch.read_manifest(manifest, config=cfg)
    texts = {}
    for executor in ("serial", "process", "dask"):
        out = tmp_path / f"out_{executor}"
        if executor == "dask":
            with distributed.LocalCluster(
                n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
            ) as cluster:
                res = batch.run_batch(
                    runs,
                    out,
                    config=cfg,
                    executor="dask",
                    scheduler=cluster.scheduler_address,
                    runners=FAKE,
                    figures=False,
                )
        else:
            res = batch.run_batch(
                runs, out, config=cfg, executor=executor, jobs=2, runners=FAKE, figures=False
            )
        assert res.n_error == 1
        texts[executor] = {
            name: (out / name).read_text()
            for name in ("summary.csv", "conditions.csv", "planes.csv")
        }
        if executor == "process":
            pids = {r["pid"] for r in res.results.values() if r["pid"] is not None}
            assert os.getpid() not in pids
    assert texts["serial"] == texts["process"] == texts["dask"]


def test_campaign_figures_and_report(tmp_path, rng, cfg):
    manifest = _campaign(tmp_path, rng, corrupt=True)
    runs = batch.read_manifest(manifest, config=cfg)
    out = tmp_path / "out"
    stages = {k: v for k, v in FAKE.items() if k != "fit"}  # the real fit on the fake metrics
    res = batch.run_batch(runs, out, config=cfg, executor="serial", runners=stages, figures=True)
    assert res.figure_errors == [] and res.fit_error == ""
    names = sorted(p.name for p in (out / "figures").iterdir())
    # one kymograph per back-lit condition whose frequency and phase velocity were measured
    ok = res.summary[(res.summary["kind"] == "backlit") & (res.summary["status"] == "ok")]
    conditions = ok.drop_duplicates(["h_b_cm", "f_Hz", "B_mT"])
    kymographs = [
        f"{campaign.kymograph_name(r.h_b_cm, r.f_Hz, r.B_mT)}.png" for r in conditions.itertuples()
    ]
    assert len(kymographs) >= 2
    assert names == sorted(
        [
            "fig3_vs_B.png",
            "fig3_vs_f.png",
            "fig4e_phi_planes.png",
            "fig5_reynolds.png",
            "fig7_forces.png",
            "fig8_speeds.png",
            "shapes_hb0.png",
            "shapes_hb1.png",
            *kymographs,
        ]
    )
    fit = pd.read_csv(out / "fit" / "fit.csv")
    assert sorted(fit["h_b_cm"]) == [0.0, 1.0]
    html_text = (out / "report.html").read_text()
    assert "fit/fit.csv" in html_text
    import html as html_module

    for note in json.loads((out / "fit" / "run.json").read_text())["results"]["notes"]:
        assert html_module.escape(note) in html_text
    html = (out / "report.html").read_text()
    for name in names:
        assert f"src='figures/{name}'" in html
    assert "http://" not in html and "https://" not in html  # no external assets
    assert html.count("<tr") >= len(runs)
    sidecar = json.loads((out / "run.json").read_text())
    assert sidecar["command"] == "batch" and sidecar["results"]["n_error"] == 1


def test_plot_functions_return_axes(tmp_path, rng, cfg):
    import matplotlib.pyplot as plt

    from robotrack.plots import campaign

    cond = pd.DataFrame(
        {
            "h_b_cm": [0, 0, 1, 1],
            "f_Hz": [5, 5, 5, 5],
            "B_mT": [2, 4, 2, 4],
            "A_r_mm_mean": [1.0, 2.0, 0.5, 1.5],
            "A_r_mm_std": [0.1, np.nan, 0.1, 0.2],
        }
    )
    ax = campaign.plot_condition_metric(cond, "A_r_mm", x="B_mT")
    assert len(ax.get_lines()) >= 2 and ax.get_xlabel().startswith("field")
    plt.close("all")
    laser = pd.DataFrame(
        {
            "h_b_cm": [1, 1, 3],
            "plane_mm": [0, 5, 0],
            "status": ["ok"] * 3,
            "phi_over_phi_o_mean": [0.8, 0.95, 0.9],
        }
    )
    ax = campaign.plot_phi_planes(laser)
    assert ax.get_ylabel() == r"$\phi/\phi_o$"
    plt.close("all")
    s = np.linspace(0, 30, 10)
    t = np.arange(40) / 100
    cl = pd.DataFrame(
        {
            "frame": np.repeat(np.arange(40), 10),
            "t_s": np.repeat(t, 10),
            "i": np.tile(np.arange(10), 40),
            "x_mm": np.tile(s, 40),
            "y_mm": np.sin(np.tile(s, 40) / 5 - np.repeat(t, 10) * 30),
        }
    )
    ax = campaign.plot_shape_overlay(cl, f_Hz=5.0, n_shapes=8)
    assert len(ax.get_lines()) == 16
    plt.close("all")


_DRIVER = """
import sys
sys.path.insert(0, {tests!r})
import test_batch
from robotrack import batch
batch.DEFAULT_RUNNERS.update(test_batch.FAKE)
from robotrack.cli import main
if __name__ == "__main__":
    main(sys.argv[1:])
"""


@pytest.mark.parametrize(("executor", "sig"), [("serial", "SIGKILL"), ("process", "SIGTERM")])
def test_killed_batch_subprocess_leaves_no_ragged_csv_and_resumes(tmp_path, rng, executor, sig):
    manifest = _campaign(tmp_path, rng)
    out = tmp_path / "out"
    driver = tmp_path / "driver.py"
    driver.write_text(_DRIVER.format(tests=os.fspath(Path(__file__).parent)))
    args = [sys.executable, os.fspath(driver), "batch", os.fspath(manifest), "--out",
            os.fspath(out), "--executor", executor, "-j", "2", "--no-figures", "-q"]  # fmt: skip
    env = dict(os.environ, ROBOTRACK_TEST_SLOW_S="0.25")
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 40
    while len(list(out.glob("runs/*/done.json"))) < 3 and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=30)
    assert proc.returncode != 0
    if sig == "SIGTERM":
        assert proc.returncode == 130, err.decode()
    time.sleep(0.5)  # no worker may outlive the batch and go on writing
    finished = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("runs/*/done.json")}
    calls = (out / "calls.log").read_text().split()
    assert 3 <= len(finished) < 10
    assert not (out / "summary.csv").exists()
    for csv_path in out.rglob("*.csv"):  # whatever is there is whole
        pd.read_csv(csv_path)
    time.sleep(0.3)
    assert (out / "calls.log").read_text().split() == calls

    res = subprocess.run(args, env=os.environ, capture_output=True, timeout=60)
    assert res.returncode == 0, res.stderr.decode()
    redone = (out / "calls.log").read_text().split()[len(calls) :]
    assert not set(redone) & set(finished)
    assert len(redone) == 10 - len(finished)
    assert {p.parent.name: p.stat().st_mtime_ns for p in out.glob("runs/*/done.json")
            if p.parent.name in finished} == finished  # fmt: skip
    _ragged_free(out)
    assert (out / "report.html").is_file()


def test_real_stages_end_to_end(tmp_path):
    """The real track, grains and fit stages on tiny renders, through the CLI with 2 workers."""
    from robotrack import synth

    rec = tmp_path / "rec"
    rec.mkdir()
    lines = ["path,kind,h_b_cm,f_Hz,B_mT,trial,plane_mm,fps,px_per_mm,roi_mm,reference"]
    truth = {}
    for trial, amp in ((1, 3.0), (2, 3.2)):
        name = f"hb0cm_f5Hz_B4mT_t{trial}.avi"
        result = synth.render_robot(
            n_frames=60, fps=100.0, px_per_mm=5.0, width=240, height=112, f_hz=5.0,
            amplitude_mm=amp, wavelength_mm=40.0, speed_mm_s=10.0, seed=trial,
        )  # fmt: skip
        synth.write_synth(result, rec / name)
        truth[f"rec/{name}"] = result.truth
        blank = trial == 2  # plane_mm and fps left blank: the frame rate from the file
        lines.append(f"rec/{name},backlit,0,5,4,{trial},{'' if blank else 0},"
                     f"{'' if blank else 100},5,,")  # fmt: skip
    settled = dict(n_frames=4, px_per_mm=8.0, width=200, height=104, robot=False, burrow=False)
    synth.write_synth(synth.render_grains(**settled, seed=5), rec / "reference.tif")
    synth.write_synth(synth.render_grains(**settled, phi=0.5, seed=6), rec / "laser.tif")
    lines.append("rec/laser.tif,laser,1,5,4,1,0,100,8,2 2 20 10,rec/reference.tif")
    good = (rec / "hb0cm_f5Hz_B4mT_t1.avi").read_bytes()
    (rec / "truncated.avi").write_bytes(good[: len(good) // 50])
    lines.append("rec/truncated.avi,backlit,0,5,4,3,0,100,5,,")
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    res = CliRunner().invoke(
        cli, ["batch", str(manifest), "--out", str(out), "-j", "2", "--no-figures", "-q"]
    )
    assert res.exit_code == 1, res.output
    summary = pd.read_csv(out / "summary.csv").set_index("path")
    assert summary.loc["rec/truncated.avi", "status"] == "error"
    assert summary.loc["rec/truncated.avi", "error"]
    for path in truth:
        assert summary.loc[path, "status"] == "ok", summary.loc[path, "error"]
        assert summary.loc[path, "A_r_mm"] > 0 and summary.loc[path, "n_tracked"] > 0
        assert (out / "runs" / summary.loc[path, "run_id"] / "centerlines.csv").is_file()
    raw = pd.read_csv(out / "summary.csv", keep_default_na=False).set_index("path")
    assert raw.loc["rec/hb0cm_f5Hz_B4mT_t2.avi", "plane_mm"] == ""  # blank stays blank
    assert raw.loc["rec/hb0cm_f5Hz_B4mT_t1.avi", "plane_mm"] == "0.0"
    assert summary.loc["rec/hb0cm_f5Hz_B4mT_t2.avi", "fps"] == 100.0  # the file's
    laser = summary.loc["rec/laser.tif"]
    assert laser["status"] == "ok", laser["error"]
    assert 0 < laser["phi_over_phi_o_mean"] < 1.2
    cond = pd.read_csv(out / "conditions.csv")
    assert cond["n_trials"].tolist() == [2] and cond["n_failed"].tolist() == [1]
    assert (out / "fit" / "fit.csv").is_file() and (out / "report.html").is_file()


def test_progress_shows_counts_and_eta():
    import io

    from robotrack.cli.batch_cmd import _Progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    def result(rid, status="ok", skipped=False):
        return {"run_id": rid, "status": status, "error": "bad file" if status == "error" else "",
                "skipped": skipped, "elapsed_s": 1.0, "peak_rss_mb": 100.0}  # fmt: skip

    for stream, verbosity in ((Tty(), 0), (io.StringIO(), 0), (io.StringIO(), -1)):
        bar = _Progress(3, verbosity=verbosity, stream=stream)
        bar(result("a", skipped=True), 1, 3)
        bar(result("b"), 2, 3)
        bar(result("c", "error"), 3, 3)
        bar.close()
        text = stream.getvalue()
        if verbosity < 0:
            assert text == ""
            continue
        assert "FAILED c: bad file" in text
        assert "ETA" in text and "3/3" in text
        if isinstance(stream, Tty):
            assert "\r" in text and "ok 1  failed 1  reused 1" in text
        else:
            assert "\r" not in text and "done b" in text and "reused 1" in text


def test_mu_k_option_reaches_the_fit(tmp_path, rng, cfg):
    manifest = _campaign(tmp_path, rng)
    runs = batch.read_manifest(manifest, config=cfg)
    seen = []

    def recording_fit(summary, out_dir, *, config=None, mu_k=None, figures=True):
        seen.append(mu_k)
        return fake_fit(summary, out_dir, config=config, mu_k=mu_k, figures=figures)

    stages = {**FAKE, "fit": recording_fit}
    batch.run_batch(runs, tmp_path / "a", config=cfg, executor="serial", runners=stages,
                    figures=False, mu_k="onset")  # fmt: skip
    batch.run_batch(runs, tmp_path / "b", config=cfg, executor="serial", runners=stages,
                    figures=False)  # fmt: skip
    assert seen == ["onset", None]


def _echo_track(recording, out_dir, *, px_per_mm=None, fps=None, config=None, background=None,
                figures=True):  # fmt: skip
    """A back-lit stand-in reporting the calibration it was handed (None stays None)."""
    row = fake_track(recording, out_dir, px_per_mm=1.0, fps=1.0, config=config)
    seen = {"px_per_mm": px_per_mm, "fps": fps, "background": background}
    write_json(seen, Path(out_dir) / "seen.json")
    return {**row, "px_per_mm": px_per_mm, "fps": fps}


def _echo_grains(recording, out_dir, *, px_per_mm, roi=None, reference=None, plane_mm=None,
                 fps=None, config=None, figures=True):  # fmt: skip
    """A laser stand-in reporting what it was handed."""
    row = fake_grains(recording, out_dir, px_per_mm=px_per_mm, fps=1.0, plane_mm=plane_mm)
    seen = {"px_per_mm": px_per_mm, "fps": fps, "roi": roi, "reference": reference,
            "plane_mm": plane_mm}  # fmt: skip
    write_json(seen, Path(out_dir) / "seen.json")
    return {**row, "fps": fps}


def test_blank_manifest_cells_stay_blank_in_every_table(tmp_path, rng):
    rec = tmp_path / "rec"
    rec.mkdir()
    lines = ["path,kind,h_b_cm,f_Hz,B_mT,trial,plane_mm,fps,px_per_mm,roi_mm,reference"]
    for trial in (1, 2):  # back-lit: every optional cell blank
        _recording(rec / f"b{trial}.npy", rng, level=60 + trial)
        lines.append(f"rec/b{trial}.npy,backlit,1,5,4,{trial},,,,,")
    _recording(rec / "z0.npy", rng, level=90)  # laser: blank plane, fps, roi, reference
    lines.append("rec/z0.npy,laser,1,5,4,1,,,8,,")
    _recording(rec / "z5.npy", rng, level=95)
    lines.append("rec/z5.npy,laser,1,5,4,1,5,100,8,2 2 10 10,")
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    stages = {"backlit": _echo_track, "laser": _echo_grains}  # and the real fit
    res = batch.run_batch(manifest, out, executor="serial", runners=stages, figures=True)
    assert res.n_error == 0 and res.fit_error == "", res.summary["error"].tolist()

    # the stages were handed None, not 0 or "nan"
    seen = {p.parent.name: json.loads(p.read_text()) for p in out.glob("runs/*/seen.json")}
    assert seen["hb1_f5_B4_t1_backlit"] == {"px_per_mm": None, "fps": None, "background": None}
    assert seen["hb1_f5_B4_t1_laser_z0"] == {"px_per_mm": 8.0, "fps": None, "roi": None,
                                             "reference": None, "plane_mm": None}  # fmt: skip
    # the tables: the blank cells are empty (never 0, "nan" or "None")
    text = {name: (out / name).read_text() for name in
            ("summary.csv", "conditions.csv", "planes.csv", "fit/forces.csv")}  # fmt: skip
    for name, body in text.items():
        cells = {c for line in body.splitlines() for c in line.split(",")}
        assert not cells & {"nan", "NaN", "None", "<NA>"}, name
    summary = pd.read_csv(out / "summary.csv", keep_default_na=False).set_index("path")
    for path in ("rec/b1.npy", "rec/b2.npy", "rec/z0.npy"):
        assert summary.loc[path, "plane_mm"] == "", path
    for path in ("rec/b1.npy", "rec/b2.npy"):
        assert summary.loc[path, "fps"] == "" and summary.loc[path, "px_per_mm"] == ""
    assert summary.loc["rec/z0.npy", "fps"] == ""
    assert float(summary.loc["rec/z5.npy", "plane_mm"]) == 5.0
    assert float(summary.loc["rec/z5.npy", "fps"]) == 100.0
    planes = pd.read_csv(out / "planes.csv", keep_default_na=False)
    assert planes["plane_mm"].tolist() == ["5.0", ""]  # the blank plane is a group of its own
    forces = pd.read_csv(out / "fit" / "forces.csv", keep_default_na=False)
    assert forces["plane_mm"].tolist() == ["", ""]
    # the report shows them empty too
    html = (out / "report.html").read_text()
    table = html[html.index("<h2>All runs</h2>") :]
    header = re.findall(r"<th[^>]*>([^<]*)</th>", table[: table.index("</thead>")])
    col = header.index("plane_mm")
    for rid, plane in (("hb1_f5_B4_t1_backlit", ""), ("hb1_f5_B4_t1_laser_z0", ""),
                       ("hb1_f5_B4_t1_laser_z5", "5")):  # fmt: skip
        row = table[table.index(f">{rid}</a>") :]
        cells = re.findall(r"<td[^>]*>(.*?)</td>", row[: row.index("</tr>")])
        assert len(cells) == len(header) - 1 and cells[col - 1] == plane, (rid, cells)
        assert not {"nan", "None"} & set(cells)
    table = html[html.index("<p class='meta'>planes.csv</p>") :]
    table = table[: table.index("</table>")]
    rows = [re.findall(r"<td[^>]*>(.*?)</td>", r) for r in table.split("<tr>")[2:]]
    assert [r[3] for r in rows] == ["5", ""]  # h_b, f, B, plane_mm, ...
    assert "fig4e_phi_planes.png" in {p.name for p in (out / "figures").iterdir()}


def test_run_batch_from_the_top_level_with_a_manifest_path(tmp_path, rng, monkeypatch):
    import robotrack as rt

    manifest = _campaign(tmp_path, rng)
    for kind, runner in FAKE.items():
        monkeypatch.setitem(batch.DEFAULT_RUNNERS, kind, runner)
    out = tmp_path / "out"
    res = rt.run_batch(manifest, out, jobs=1, executor="serial", figures=False)
    assert isinstance(res, rt.BatchResult) and res.n_ok == 10 and not res.failed
    again = tmp_path / "again.csv"
    write_csv(res.summary, again, columns=batch.SUMMARY_COLUMNS)
    assert again.read_bytes() == (out / "summary.csv").read_bytes()
    sidecar = json.loads((out / "run.json").read_text())
    assert sidecar["parameters"]["source"] == os.fspath(manifest.resolve())
    assert sidecar["inputs"][0]["path"] == os.fspath(manifest.resolve())
    # a second run reuses every run; the folder source works the same way (pattern + manifest)
    res = rt.run_batch(os.fspath(manifest), out, executor="serial", figures=False)
    assert res.n_skipped == 10
    with pytest.raises(RobotrackError, match="executor"):
        rt.run_batch(manifest, tmp_path / "o2", executor="threads")
    with pytest.raises(RobotrackError, match="--mu-k"):
        rt.run_batch(manifest, tmp_path / "o2", mu_k="lots")
    with pytest.raises(batch.ManifestError):
        rt.run_batch(tmp_path / "rec", tmp_path / "o2", pattern="nothing_{trial}.npy")
    assert not (tmp_path / "o2").exists()  # bad input: nothing written
