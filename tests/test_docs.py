"""The docs cannot rot: the examples run, the site builds, every option and column is there.

* Each script in ``docs/examples/`` runs on ``sample_videos/`` into a temporary folder, and
  the columns of the tables it saved are documented on the command's user-guide page.
* Every option of every command (click's own list) appears on its user-guide page; every
  column list the stages declare appears on the page of the command that writes it.
* The validation tables' JSON files are there, with when and where they were measured.
* The site builds with warnings as errors (skipped only when Sphinx is not installed).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
GUIDE = DOCS / "guide"
BENCH_SCRIPTS = ("bench_track", "bench_grains", "bench_crosscheck", "bench_readers", "bench_batch",
                 "bench_flow", "bench_kernels", "bench_grain_kernels")  # fmt: skip


def _has_api(*names: str) -> list[str]:
    """The names of ``robotrack``'s top level that are missing."""
    import robotrack

    missing = []
    for name in names:
        try:
            getattr(robotrack, name)
        except (AttributeError, ImportError):
            missing.append(name)
    return missing


def _page(command: str) -> str:
    return (GUIDE / f"{command}.rst").read_text()


def _documented(column: str, text: str) -> bool:
    """A column is documented when its name is written in the page as ``name``, or its
    metric is and the page names the ``<metric>_err`` / ``_mean`` / ``_std`` family."""
    if f"``{column}``" in text:
        return True
    m = re.fullmatch(r"(.+)_(err|mean|std)", column)
    return bool(m and f"``{m.group(1)}``" in text and f"<metric>_{m.group(2)}" in text)


def _undocumented(columns, command: str) -> list[str]:
    text = _page(command)
    return [c for c in columns if not _documented(c, text)]


# -- examples ----------------------------------------------------------------------------------
#: script -> (top-level API names it needs, {output file: user-guide page of its columns})
EXAMPLES = {
    "open_recording.py": (("open",), {"first_frame.png": None}),
    "track_run.py": (
        ("track",),
        {
            "shapes.png": None,
            "track/summary.csv": "track",
            "track/frames.csv": "track",
            "track/centerlines.csv": "track",
            "track/run.json": None,
        },
    ),
    "grains_in_a_box.py": (
        ("open", "locate_grains", "measure_grains"),
        {
            "phi_map.png": None,
            "grains/grains.csv": "grains",
            "grains/detections.csv": "grains",
            "grains/phi_map.csv": "grains",
            "grains/summary.csv": "grains",
        },
    ),
    "fit_campaign.py": (
        ("fit",),
        {"speeds.png": None, "fit/fit.csv": "fit", "fit/mu_k.csv": "fit", "fit/forces.csv": "fit"},
    ),
    "flow_around_the_robot.py": (
        ("open", "locate_grains", "link_grains", "measure_flow"),
        {
            "flow_mean.png": None,
            "flow/tracks.csv": "flow",
            "flow/velocities.csv": "flow",
            "flow/flow_map.csv": "flow",
            "flow/summary.csv": "flow",
            "flow/run.json": None,
        },
    ),
    "batch_campaign.py": (
        ("run_batch",),
        {
            "campaign/summary.csv": "batch",
            "campaign/conditions.csv": "batch",
            "campaign/report.html": None,
        },
    ),
}
#: forces.csv starts with its input columns (the summary passed in), documented as such.
_PASSTHROUGH = {"fit/forces.csv": {"h_b_cm", "f_Hz", "B_mT", "trial", "A_r_mm", "v_phi_mm_s",
                                   "U_r_mm_s"}}  # fmt: skip


@pytest.mark.parametrize("script", sorted(EXAMPLES))
def test_example_runs_and_its_columns_are_documented(script, tmp_path):
    needs, outputs = EXAMPLES[script]
    missing = _has_api(*needs)
    if missing:
        pytest.skip(f"robotrack.{', robotrack.'.join(missing)} not in the API yet (API.md)")
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONWARNINGS="error")
    done = subprocess.run(
        [sys.executable, str(DOCS / "examples" / script), str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip(), "the example prints what it found"
    written = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()}
    for name, page in outputs.items():
        assert name in written, f"{script} did not write {name}"
        if page and name.endswith(".csv"):
            columns = [c for c in pd.read_csv(tmp_path / name, nrows=0).columns
                       if c not in _PASSTHROUGH.get(name, set())]  # fmt: skip
            assert not _undocumented(columns, page), (name, _undocumented(columns, page))


# -- options and declared columns ------------------------------------------------------------
def _commands():
    import click

    from robotrack.cli import cli

    ctx = click.Context(cli)
    out = []

    def walk(cmd, path):
        if isinstance(cmd, click.Group):
            for name in cmd.list_commands(ctx):
                walk(cmd.get_command(ctx, name), [*path, name])
        else:
            out.append((path, cmd))

    walk(cli, [])
    return out


def test_every_option_of_every_command_is_on_its_page():
    import click

    missing = []
    commands = _commands()
    assert {p[0] for p, _ in commands} >= {"info", "synth", "track", "grains", "fit", "batch",
                                           "flow"}  # fmt: skip
    for path, cmd in commands:
        text = _page(path[0])
        for param in cmd.params:
            if not isinstance(param, click.Option) or param.hidden:
                continue
            for flag in param.opts + param.secondary_opts:
                if not re.search(rf"(``|/){re.escape(flag)}(``|[ =\[|/,])", text):
                    missing.append(f"{' '.join(path)} {flag}")
    assert not missing, f"options missing from docs/guide: {missing}"


#: (page, module candidates in order, attribute): the column lists the stages declare. The
#: candidates follow the package as it moves (a list found in none of them is an error).
DECLARED = [
    ("track", ("robotrack.backlit.stage", "robotrack.cli.track_cmd"), "SUMMARY_COLUMNS"),
    ("track", ("robotrack.backlit.stage", "robotrack.cli.track_cmd"), "FRAME_COLUMNS"),
    ("track", ("robotrack.backlit.stage", "robotrack.cli.track_cmd"), "CENTERLINE_COLUMNS"),
    ("grains", ("robotrack.grains",), "DETECTION_COLUMNS"),
    ("grains", ("robotrack.grains",), "GRAINS_COLUMNS"),
    ("grains", ("robotrack.grains",), "MAP_COLUMNS"),
    ("grains", ("robotrack.grains",), "SUMMARY_COLUMNS"),
    ("flow", ("robotrack.flow",), "TRACK_COLUMNS"),
    ("flow", ("robotrack.flow",), "VELOCITY_COLUMNS"),
    ("flow", ("robotrack.flow",), "MAP_COLUMNS"),
    ("flow", ("robotrack.flow",), "SUMMARY_COLUMNS"),
    ("fit", ("robotrack.fitting", "robotrack.model"), "FIT_COLUMNS"),
    ("fit", ("robotrack.fitting", "robotrack.model"), "FORCE_COLUMNS"),
    ("fit", ("robotrack.fitting", "robotrack.model"), "MU_K_COLUMNS"),
    ("batch", ("robotrack.batch",), "MANIFEST_COLUMNS"),
    ("batch", ("robotrack.batch",), "SUMMARY_COLUMNS"),
    ("batch", ("robotrack.batch",), "CONDITION_COLUMNS"),
    ("batch", ("robotrack.batch",), "PLANES_COLUMNS"),
    ("synth", ("robotrack.synth.campaign",), "MANIFEST_COLUMNS"),
]


@pytest.mark.parametrize(("page", "modules", "attr"), DECLARED)
def test_declared_columns_are_on_the_page(page, modules, attr):
    for name in modules:
        try:
            columns = getattr(importlib.import_module(name), attr)
        except (ImportError, AttributeError):
            continue
        assert not _undocumented(columns, page), _undocumented(columns, page)
        return
    pytest.fail(f"{attr} is in none of {modules}: update DECLARED")


# -- validation tables ---------------------------------------------------------------------------
def _bench_json(script: str) -> dict:
    """A benchmark's JSON with its tables, as the docs' extension reads it (some scripts
    write results of their own form, whose tables the extension makes)."""
    spec = importlib.util.spec_from_file_location("_benchtables", DOCS / "_ext" / "benchtables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    data = mod.load(script)
    assert data is not None, f"docs/validation/{script}.json is missing"
    return data


@pytest.mark.parametrize("script", BENCH_SCRIPTS)
def test_validation_json_says_what_when_and_where(script):
    assert json.loads((DOCS / "validation" / f"{script}.json").read_text())["script"] == script
    data = _bench_json(script)
    assert data["script"] == script
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", data["date"])
    assert data["machine"]["cpu_count"] and data["versions"]["robotrack"]
    tables = [t for t in data["tables"] if t["columns"]]
    assert tables and all(t["rows"] for t in tables), "every table has rows"
    assert all(len(r) == len(t["columns"]) for t in tables for r in t["rows"])
    assert f"bench-tables:: {script}" in (DOCS / "validation.rst").read_text()


# -- the site --------------------------------------------------------------------------------
def test_docs_build_without_warnings(tmp_path):
    pytest.importorskip("sphinx")
    pytest.importorskip("numpydoc")
    pytest.importorskip("pydata_sphinx_theme")
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         "-d", str(tmp_path / "doctrees"), str(DOCS), str(tmp_path / "html")],
        capture_output=True, text=True, cwd=REPO, env=env, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, (done.stdout + done.stderr)[-5000:]
    html = tmp_path / "html"
    for page in ("index", "getting_started", "validation", "tried", "changelog", "api/index"):
        assert (html / f"{page}.html").exists(), page
    for command in ("info", "synth", "track", "grains", "fit", "batch", "flow"):
        assert (html / "guide" / f"{command}.html").exists(), command
    validation = (html / "validation.html").read_text()
    assert validation.count('class="bench-table') >= 10  # generated from the JSON files
    for script in BENCH_SCRIPTS:
        assert f"benchmarks/{script}.py" in validation
    assert (html / "api" / "generated" / "robotrack.open.html").exists()


# -- the README ----------------------------------------------------------------------------------
def test_readme_is_short_and_keeps_the_two_command_blocks():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= 300
    for marker in ("<!-- main-command -->", "<!-- test-command -->"):
        i = lines.index(marker)  # .ci/run takes the line after the marker's fence
        assert lines[i + 1] == "```bash" and lines[i + 3] == "```", marker
        assert lines[i + 2].startswith("python3 -m venv .venv && "), marker
    assert (REPO / "docs" / "_static" / "robotrack_sample.png").stat().st_size < 200_000
    assert "(docs/_static/robotrack_sample.png)" in "\n".join(lines)
