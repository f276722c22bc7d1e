"""A whole campaign: manifest → per-run stage outputs → aggregated tables, figures, report.

The pieces are kept apart so that each can be tested on its own:

* :func:`read_manifest` / :func:`scan_directory` / :func:`load_runs` turn a manifest CSV or a
  folder of recordings (named after the config's ``batch.filename_pattern``) into a list of
  :class:`Run`, reporting *every* problem at once with its line number
  (:class:`ManifestError`).
* :func:`plan` decides which runs are already complete (their ``done.json`` marker, written
  last, holds the same input checksum and parameters hash) and may be skipped.
* :func:`execute_run` runs one recording through its stage (``track`` for back-lit runs,
  ``grains`` for laser runs) in a worker; it never raises: a failure becomes
  ``status="error"`` with the reason.
* :func:`execute` runs the tasks serially, in a process pool or on a Dask cluster and yields
  the results as they finish.
* :func:`summary_table`, :func:`aggregate_conditions` and :func:`aggregate_planes` are pure
  functions over the results.
* :func:`run_batch` ties it together and writes ``summary.csv``, ``conditions.csv``,
  ``planes.csv``, ``fit/``, ``figures/``, ``report.html`` and ``run.json`` in the output folder.

Every file is written atomically (temporary file, then rename) through :mod:`robotrack.report`,
so an interrupted batch leaves no half-written table, and re-running it resumes.
"""

from __future__ import annotations

import csv
import gc
import hashlib
import importlib
import inspect
import json
import math
import os
import re
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import __version__
from ..backlit.kinematics import METRICS
from ..errors import RobotrackError
from ..report import checksum, read_json, write_csv, write_json, write_sidecar

__all__ = [
    "CONDITION_COLUMNS",
    "CONDITION_METRICS",
    "DEFAULT_RUNNERS",
    "EXECUTORS",
    "KINDS",
    "MANIFEST_COLUMNS",
    "PLANES_COLUMNS",
    "REQUIRED_COLUMNS",
    "SUMMARY_COLUMNS",
    "TRACK_METRICS",
    "BatchResult",
    "ManifestError",
    "Run",
    "aggregate_conditions",
    "aggregate_planes",
    "execute",
    "execute_run",
    "load_runs",
    "make_tasks",
    "params_hash",
    "plan",
    "read_manifest",
    "run_batch",
    "run_id_for",
    "scan_directory",
    "summary_table",
]

#: Kinds of recording and the stage that processes each.
KINDS = ("backlit", "laser")
#: Ways of running the tasks.
EXECUTORS = ("serial", "process", "dask")
#: Manifest columns that must be present (or supplied by the filename pattern).
REQUIRED_COLUMNS = ("path", "kind", "h_b_cm", "f_Hz", "B_mT", "trial")
#: Every column a manifest may have; others are ignored.
MANIFEST_COLUMNS = REQUIRED_COLUMNS + ("plane_mm", "fps", "px_per_mm", "roi_mm", "reference")
#: Stage runners, as ``"module:function"`` (resolved inside the worker).
DEFAULT_RUNNERS: dict[str, str] = {
    "backlit": "robotrack.cli.track_cmd:run_track",
    "laser": "robotrack.cli.grains_cmd:run_grains",
    "fit": "robotrack.cli.fit_cmd:run_fit",
}

#: Track summary metrics carried into ``summary.csv`` (``f_Hz`` renamed ``f_measured_Hz``).
TRACK_METRICS = tuple("f_measured_Hz" if m == "f_Hz" else m for m in METRICS)
_RUN_COLUMNS = ("n_frames", "n_tracked", "fps", "px_per_mm")
_GRAINS_COLUMNS = ("phi_over_phi_o_mean", "area_fraction_mean")
#: ``summary.csv``: one row per manifest row, in manifest order.
SUMMARY_COLUMNS = (
    ("run_id", "path", "kind", "h_b_cm", "f_Hz", "B_mT", "trial", "plane_mm", "status", "error")
    + _RUN_COLUMNS
    + TRACK_METRICS
    + tuple(f"{m}_err" for m in TRACK_METRICS)
    + _GRAINS_COLUMNS
)
#: Metrics averaged over trials in ``conditions.csv``.
CONDITION_METRICS = (
    "A_r_mm",
    "A_b_mm",
    "v_phi_mm_s",
    "U_r_mm_s",
    "f_measured_Hz",
    "wavelength_mm",
    "length_mm",
)
#: ``conditions.csv``: back-lit runs, mean and sample std over trials per (h_b, f, B).
CONDITION_COLUMNS = ("h_b_cm", "f_Hz", "B_mT", "n_trials", "n_failed") + tuple(
    f"{m}_{s}" for m in CONDITION_METRICS for s in ("mean", "std")
)
#: ``planes.csv``: laser runs, mean and sample std over trials per (h_b, f, B, plane).
PLANES_COLUMNS = (
    "h_b_cm",
    "f_Hz",
    "B_mT",
    "plane_mm",
    "n_trials",
    "n_failed",
    "phi_over_phi_o_mean",
    "phi_over_phi_o_std",
    "area_fraction_mean",
    "area_fraction_std",
)

_PATTERN_FIELDS = ("kind", "h_b_cm", "f_Hz", "B_mT", "trial", "plane_mm")
_DONE = "done.json"
_ERROR = "error.json"


# --------------------------------------------------------------------------------------------
# Manifest
# --------------------------------------------------------------------------------------------


class ManifestError(RobotrackError):
    """Every problem found in a manifest, each with its line number.

    Attributes
    ----------
    problems : list of str
        One line per problem (``"line 4: f_Hz is not a number: 'six'"``).
    """

    def __init__(self, problems: Sequence[str], *, path: str | os.PathLike | None = None) -> None:
        self.problems = list(problems)
        n = len(self.problems)
        head = f"{n} problem{'s' if n != 1 else ''} in the manifest"
        super().__init__(head + ":\n" + "\n".join(self.problems), path=path)


@dataclass(frozen=True)
class Run:
    """One recording of the campaign and how to process it.

    Attributes
    ----------
    run_id : str
        Stable, readable and unique name (``hb1_f6_B4_t1_backlit``), the folder under ``runs/``.
    line : int
        Line of the manifest (0 for a file found by the filename pattern).
    path : str
        The recording, absolute.
    display_path : str
        The path as written in the manifest (or relative to the scanned folder).
    kind : str
        ``"backlit"`` (tracked) or ``"laser"`` (grains).
    h_b_cm, f_Hz, B_mT : float
        Bed depth (cm), drive frequency (Hz), field amplitude (mT).
    trial : int
        Trial number of the condition.
    plane_mm : float
        Height of the laser plane above the robot's plane, mm (0 for back-lit runs).
    fps, px_per_mm : float or None
        Calibration (frames/s, pixels/mm); ``None`` lets the stage take it from the config or file.
    roi_mm : tuple of 4 floats or None
        Measurement box ``(x0, y0, x1, y1)`` in mm (laser runs).
    reference : str or None
        Absolute path of a reference recording: the settled bed for laser runs, the
        background for back-lit runs.
    """

    run_id: str
    line: int
    path: str
    display_path: str
    kind: str
    h_b_cm: float
    f_Hz: float
    B_mT: float
    trial: int
    plane_mm: float = 0.0
    fps: float | None = None
    px_per_mm: float | None = None
    roi_mm: tuple[float, float, float, float] | None = None
    reference: str | None = None


def _fmt(value: float) -> str:
    """Compact number for a run id: 1.0 -> '1', 0.5 -> '0p5', -2 -> 'm2'."""
    value = float(value)
    text = str(int(value)) if value.is_integer() else f"{value:.6g}"
    return text.replace("-", "m").replace(".", "p")


def run_id_for(
    kind: str, h_b_cm: float, f_Hz: float, B_mT: float, trial: int, plane_mm: float = 0.0
) -> str:
    """The run id of a recording: ``hb{h_b}_f{f}_B{B}_t{trial}_{kind}`` (+ ``_z{plane}`` for laser).

    Parameters
    ----------
    kind : str
        ``"backlit"`` or ``"laser"``.
    h_b_cm, f_Hz, B_mT : float
        Bed depth (cm), frequency (Hz) and field (mT).
    trial : int
        Trial number.
    plane_mm : float
        Laser plane height, mm; part of the id for laser runs only.

    Returns
    -------
    str
    """
    rid = f"hb{_fmt(h_b_cm)}_f{_fmt(f_Hz)}_B{_fmt(B_mT)}_t{int(trial)}_{kind}"
    if kind == "laser":
        rid += f"_z{_fmt(plane_mm)}"
    return rid


def _pattern_regex(pattern: str) -> re.Pattern[str]:
    parts = re.split(r"\{([^{}]*)\}", pattern)
    out, seen = [], set()
    for i, part in enumerate(parts):
        if i % 2 == 0:
            out.append(re.escape(part))
            continue
        if part not in _PATTERN_FIELDS:
            raise RobotrackError(
                f"batch.filename_pattern: unknown field {{{part}}} "
                f"(known: {', '.join('{' + f + '}' for f in _PATTERN_FIELDS)})"
            )
        if part in seen:
            out.append(f"(?P={part})")
        else:
            seen.add(part)
            out.append(f"(?P<{part}>[A-Za-z]+)" if part == "kind" else f"(?P<{part}>[-+0-9.p]+)")
    return re.compile("".join(out) + r"\Z")


def _pattern_values(regex: re.Pattern[str] | None, relpath: str) -> dict[str, str]:
    if regex is None:
        return {}
    for candidate in (relpath, Path(relpath).name):
        m = regex.match(candidate)
        if m:
            return {k: v.replace("p", ".") if k != "kind" else v for k, v in m.groupdict().items()}
    return {}


def _number(
    text: str, name: str, problems: list[str], where: str, *, integer: bool = False
) -> float | None:
    try:
        value = float(text)
    except ValueError:
        problems.append(f"{where}: {name} is not a number: {text!r}")
        return None
    if not math.isfinite(value):
        problems.append(f"{where}: {name} must be finite, got {text!r}")
        return None
    if integer and not value.is_integer():
        problems.append(f"{where}: {name} must be a whole number, got {text!r}")
        return None
    return value


def _validate_row(
    values: Mapping[str, str], where: str, line: int, base: Path, config: Mapping[str, Any]
) -> tuple[Run | None, list[str]]:
    problems: list[str] = []
    get = {k: (values.get(k) or "").strip() for k in MANIFEST_COLUMNS}
    quiet = set((values.get("__quiet__") or "").split(","))  # reported once as a column
    shown = get["path"]
    path: Path | None = None
    if not shown:
        problems.append(f"{where}: path is empty")
    else:
        path = Path(shown).expanduser()
        if not path.is_absolute():
            path = base / path
        if not path.exists():
            problems.append(f"{where}: recording not found: {shown}")
    kind = get["kind"].lower()
    if not kind and "kind" in quiet:
        pass
    elif not kind:
        problems.append(f"{where}: kind is empty (backlit or laser)")
    elif kind not in KINDS:
        problems.append(f"{where}: unknown kind {get['kind']!r} (backlit or laser)")
    nums: dict[str, float | None] = {}
    limits = {
        "h_b_cm": (lambda v: v >= 0, "must be >= 0"),
        "f_Hz": (lambda v: v > 0, "must be > 0"),
        "B_mT": (lambda v: v >= 0, "must be >= 0"),
        "trial": (lambda v: v >= 0, "must be >= 0"),
        "plane_mm": (lambda v: True, ""),
        "fps": (lambda v: v > 0, "must be > 0"),
        "px_per_mm": (lambda v: v > 0, "must be > 0"),
    }
    for name, (test, msg) in limits.items():
        text = get[name]
        if not text:
            if name in REQUIRED_COLUMNS and name not in quiet:
                problems.append(f"{where}: {name} is empty")
            nums[name] = None
            continue
        value = _number(text, name, problems, where, integer=name == "trial")
        if value is not None and not test(value):
            problems.append(f"{where}: {name} {msg}, got {text!r}")
            value = None
        nums[name] = value
    roi = None
    if get["roi_mm"]:
        bits = [b for b in re.split(r"[\s,;]+", get["roi_mm"]) if b]
        vals = [_number(b, "roi_mm", problems, where) for b in bits]
        if len(bits) != 4:
            problems.append(f"{where}: roi_mm needs 4 numbers 'x0 y0 x1 y1', got {get['roi_mm']!r}")
        elif all(v is not None for v in vals):
            x0, y0, x1, y1 = (float(v) for v in vals)  # type: ignore[arg-type]
            if not (x1 > x0 and y1 > y0):
                problems.append(f"{where}: roi_mm needs x1 > x0 and y1 > y0, got {get['roi_mm']!r}")
            else:
                roi = (x0, y0, x1, y1)
    reference = None
    if get["reference"]:
        ref = Path(get["reference"]).expanduser()
        if not ref.is_absolute():
            ref = base / ref
        if not ref.exists():
            problems.append(f"{where}: reference not found: {get['reference']}")
        reference = os.fspath(ref.resolve())
    if kind == "laser" and nums.get("px_per_mm") is None and not get["px_per_mm"]:
        if config.get("camera", {}).get("px_per_mm") is None:
            problems.append(
                f"{where}: px_per_mm is needed for a laser run (none here nor in the config)"
            )
    if problems:
        return None, problems
    if not kind or any(nums[c] is None for c in ("h_b_cm", "f_Hz", "B_mT", "trial")):
        return None, []  # a missing column, reported once for the whole manifest
    plane = nums["plane_mm"] or 0.0
    run = Run(
        run_id=run_id_for(
            kind, nums["h_b_cm"], nums["f_Hz"], nums["B_mT"], int(nums["trial"]), plane
        ),  # type: ignore[arg-type]
        line=line,
        path=os.fspath(path.resolve()),  # type: ignore[union-attr]
        display_path=shown,
        kind=kind,
        h_b_cm=float(nums["h_b_cm"]),  # type: ignore[arg-type]
        f_Hz=float(nums["f_Hz"]),  # type: ignore[arg-type]
        B_mT=float(nums["B_mT"]),  # type: ignore[arg-type]
        trial=int(nums["trial"]),  # type: ignore[arg-type]
        plane_mm=float(plane),
        fps=nums["fps"],
        px_per_mm=nums["px_per_mm"],
        roi_mm=roi,
        reference=reference,
    )
    return run, []


def _finish(
    raw: list[tuple[int, str, dict[str, str]]],
    header_problems: list[str],
    base: Path,
    config: Mapping[str, Any],
    source: str | os.PathLike,
) -> list[Run]:
    problems = list(header_problems)
    runs: list[Run] = []
    seen_id: dict[str, str] = {}
    seen_path: dict[tuple[str, str], str] = {}
    for line, where, values in raw:
        run, found = _validate_row(values, where, line, base, config)
        problems.extend(found)
        if run is None:
            continue
        if run.run_id in seen_id:
            problems.append(
                f"{where}: duplicate run {run.run_id} (same kind, conditions, trial and plane "
                f"as {seen_id[run.run_id]})"
            )
            continue
        key = (run.path, run.kind)
        if key in seen_path:
            problems.append(f"{where}: the same recording as {seen_path[key]}: {run.display_path}")
            continue
        seen_id[run.run_id] = where
        seen_path[key] = where
        runs.append(run)
    if problems:
        raise ManifestError(problems, path=source)
    if not runs:
        raise ManifestError(["no recordings listed"], path=source)
    return runs


def _read_csv_rows(path: Path) -> tuple[list[str], list[tuple[int, dict[str, str]]]]:
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header: list[str] | None = None
            rows: list[tuple[int, dict[str, str]]] = []
            for cells in reader:
                if not any(c.strip() for c in cells) or cells[0].lstrip().startswith("#"):
                    continue
                if header is None:
                    header = [c.strip() for c in cells]
                    continue
                values = dict(zip(header, cells, strict=False))
                if len(cells) > len(header):
                    values["__extra__"] = ",".join(cells[len(header) :])
                rows.append((reader.line_num, values))
    except FileNotFoundError:
        raise RobotrackError("manifest not found", path=path) from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RobotrackError(f"cannot read the manifest ({exc})", path=path) from None
    return header or [], rows


def read_manifest(
    path: str | os.PathLike,
    *,
    config: Mapping[str, Any],
    pattern: str | None = None,
) -> list[Run]:
    """Read and validate a manifest CSV.

    Parameters
    ----------
    path : path-like
        The manifest: columns path, kind (backlit | laser), h_b_cm, f_Hz, B_mT, trial and
        optionally plane_mm (mm, default 0), fps (frames/s), px_per_mm, roi_mm
        (``"x0 y0 x1 y1"``, mm) and reference; paths absolute or relative to its folder.
    config : mapping
        The loaded configuration (``camera.px_per_mm`` may supply a laser run's scale).
    pattern : str, optional
        Filename pattern (``hb{h_b_cm}cm_f{f_Hz}Hz_B{B_mT}mT_t{trial}.cine``); fills values a
        row leaves empty from the file's name. Values in the manifest override it.

    Returns
    -------
    list of Run
        In manifest order.

    Raises
    ------
    ManifestError
        Listing every problem (missing file or column, unknown kind, duplicate run, bad
        number) with its line number; nothing has been run.
    """
    path = Path(path)
    header, rows = _read_csv_rows(path)
    regex = _pattern_regex(pattern) if pattern else None
    pattern_fields = set(regex.groupindex) if regex is not None else set()
    problems = []
    if not header:
        raise ManifestError(["line 1: no header row"], path=path)
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    for col in missing:
        if col == "path" or col not in pattern_fields:
            problems.append(f"line 1: missing required column {col!r}")
    raw = []
    for line, values in rows:
        where = f"line {line}"
        if "__extra__" in values:
            problems.append(f"{where}: more cells than header columns")
        merged = dict(_pattern_values(regex, (values.get("path") or "").strip()))
        merged.update({k: v for k, v in values.items() if v is not None and v.strip()})
        raw.append((line, where, merged))
    for col in (c for c in missing if c != "path" and c in pattern_fields):
        lacking = [line for line, _, merged in raw if not merged.get(col)]
        if lacking:
            shown = ", ".join(str(n) for n in lacking[:10]) + (" ..." if len(lacking) > 10 else "")
            problems.append(
                f"line 1: missing required column {col!r} (the file names on lines {shown} "
                f"do not match the pattern {pattern!r} that could give it)"
            )
    for _, _, merged in raw:
        merged["__quiet__"] = ",".join(missing)
    if any("missing required column 'path'" in p for p in problems):
        raise ManifestError(problems, path=path)
    return _finish(raw, problems, path.parent, config, path)


def scan_directory(
    folder: str | os.PathLike, *, config: Mapping[str, Any], pattern: str | None = None
) -> list[Run]:
    """Find a campaign's recordings in a folder by the config's filename pattern.

    Files (or image folders) whose path relative to ``folder`` (or whose name) matches
    ``pattern`` (default ``config["batch"]["filename_pattern"]``) are runs; the pattern's
    fields ({kind}, {h_b_cm}, {f_Hz}, {B_mT}, {trial}, {plane_mm}) give their conditions,
    ``kind`` defaulting to backlit. A ``manifest.csv`` in the folder overrides (and adds to)
    what the names say.

    Returns
    -------
    list of Run

    Raises
    ------
    ManifestError
        Listing every problem.
    """
    folder = Path(folder)
    pattern = pattern or config.get("batch", {}).get("filename_pattern")
    if not pattern:
        raise RobotrackError("batch.filename_pattern is not set in the config", path=folder)
    regex = _pattern_regex(pattern)
    raw: dict[str, tuple[int, str, dict[str, str]]] = {}
    for entry in sorted(folder.rglob("*")):
        rel = entry.relative_to(folder).as_posix()
        values = _pattern_values(regex, rel)
        if not values:
            continue
        values.setdefault("kind", "backlit")
        values["path"] = rel
        raw[os.fspath(entry.resolve())] = (0, rel, values)
    manifest = folder / "manifest.csv"
    if manifest.is_file():
        _, rows = _read_csv_rows(manifest)
        for line, values in rows:
            shown = (values.get("path") or "").strip()
            key = os.fspath((folder / shown).resolve()) if shown else f"#{line}"
            old = raw.get(key, (0, "", {}))[2]
            merged = dict(old)
            merged.update({k: v for k, v in values.items() if v is not None and v.strip()})
            raw[key] = (line, f"manifest.csv line {line}", merged)
    if not raw:
        raise ManifestError([f"no file matches the pattern {pattern!r}"], path=folder)
    return _finish(list(raw.values()), [], folder, config, folder)


def load_runs(
    source: str | os.PathLike, *, config: Mapping[str, Any], pattern: str | None = None
) -> list[Run]:
    """Runs from a manifest CSV or a folder (see :func:`read_manifest`, :func:`scan_directory`)."""
    source = Path(source)
    pattern = pattern or config.get("batch", {}).get("filename_pattern")
    if source.is_dir():
        return scan_directory(source, config=config, pattern=pattern)
    if not source.exists():
        raise RobotrackError("no such manifest or folder", path=source)
    return read_manifest(source, config=config, pattern=pattern)


# --------------------------------------------------------------------------------------------
# Planning and resume
# --------------------------------------------------------------------------------------------


def _run_parameters(run: Run, config: Mapping[str, Any], figures: bool) -> dict[str, Any]:
    params: dict[str, Any] = {
        "kind": run.kind,
        "fps": run.fps,
        "px_per_mm": run.px_per_mm,
        "figures": bool(figures),
        "config": config,
        "robotrack_version": __version__,
    }
    if run.kind == "laser":
        params.update(roi_mm=run.roi_mm, plane_mm=run.plane_mm, reference=run.reference)
    else:
        params.update(background=run.reference, f_nominal_Hz=run.f_Hz)
    return params


def params_hash(params: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of a run's parameters (everything that affects its outputs)."""
    text = json.dumps(params, sort_keys=True, default=str, separators=(",", ":"))
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def _inputs(run: Run) -> list[str]:
    return [run.path] + ([run.reference] if run.reference else [])


def make_tasks(
    runs: Sequence[Run],
    out_dir: str | os.PathLike,
    *,
    config: Mapping[str, Any],
    figures: bool = True,
    runners: Mapping[str, str | Callable[..., Any]] | None = None,
    threads: int | None = None,
) -> list[dict[str, Any]]:
    """One picklable task per run for :func:`execute_run`.

    Parameters
    ----------
    runs : sequence of Run
    out_dir : path-like
        The batch's output folder; each run writes into ``out_dir/runs/<run_id>``.
    config : mapping
        The loaded configuration, handed to the stages.
    figures : bool
        Whether the stages draw their figures.
    runners : mapping, optional
        ``{"backlit": ..., "laser": ...}`` stage functions or ``"module:function"`` names;
        :data:`DEFAULT_RUNNERS` by default.
    threads : int, optional
        Threads each worker's OpenCV may use (``None``: leave as is).
    """
    names = dict(DEFAULT_RUNNERS)
    names.update(runners or {})
    out = Path(out_dir)
    tasks = []
    for run in runs:
        params = _run_parameters(run, config, figures)
        tasks.append(
            {
                "run": asdict(run),
                "run_dir": os.fspath(out / "runs" / run.run_id),
                "runner": names[run.kind],
                "config": dict(config),
                "figures": bool(figures),
                "params": params,
                "params_hash": params_hash(params),
                "threads": threads,
            }
        )
    return tasks


def _complete(task: Mapping[str, Any]) -> dict[str, Any] | None:
    """The done marker if the run's outputs are complete and still valid, else None."""
    run_dir = Path(task["run_dir"])
    marker = run_dir / _DONE
    if not marker.is_file():
        return None
    try:
        done = read_json(marker)
    except (OSError, ValueError):
        return None
    if done.get("params_hash") != task["params_hash"]:
        return None
    for name in done.get("outputs", []):
        if not (run_dir / name).exists():
            return None
    expected = done.get("inputs", {})
    for p in _inputs(Run(**_run_kwargs(task["run"]))):
        if p not in expected or not Path(p).exists() or checksum(p) != expected[p]:
            return None
    return done


def _run_kwargs(run: Mapping[str, Any]) -> dict[str, Any]:
    kw = dict(run)
    if kw.get("roi_mm") is not None:
        kw["roi_mm"] = tuple(kw["roi_mm"])
    return kw


def plan(
    tasks: Sequence[Mapping[str, Any]], *, force: bool = False, threads: int = 4
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Split tasks into those to run and the results of those already complete.

    A run is complete when its ``done.json`` (written last) exists, every output it lists
    exists, and its input checksums and parameters hash equal the current ones.

    Returns
    -------
    todo : list of dict
        Tasks to run.
    skipped : list of dict
        Results (as from :func:`execute_run`, with ``skipped=True``) of the complete runs.
    """
    if force:
        return [dict(t) for t in tasks], []
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        dones = list(pool.map(_complete, tasks))
    todo, skipped = [], []
    for task, done in zip(tasks, dones):
        if done is None:
            todo.append(dict(task))
        else:
            skipped.append(
                {
                    "run_id": task["run"]["run_id"],
                    "status": "ok",
                    "error": "",
                    "row": done.get("result", {}),
                    "elapsed_s": done.get("elapsed_s", float("nan")),
                    "peak_rss_mb": done.get("peak_rss_mb", float("nan")),
                    "pid": None,
                    "skipped": True,
                }
            )
    return todo, skipped


# --------------------------------------------------------------------------------------------
# One run (in a worker)
# --------------------------------------------------------------------------------------------


def _resolve(runner: str | Callable[..., Any]) -> Callable[..., Any]:
    if callable(runner):
        return runner
    module, _, name = str(runner).partition(":")
    return getattr(importlib.import_module(module), name)


def _accepts(func: Callable[..., Any], name: str) -> bool:
    """Whether ``func`` takes the keyword ``name`` (explicitly or through ``**options``)."""
    try:
        params = inspect.signature(func).parameters
    except (TypeError, ValueError):
        return False
    return name in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is pd.NaT or (not isinstance(value, str | int | float | bool) and pd.isna(value)):
        return None
    return value


def _row_dict(row: Any) -> dict[str, Any]:
    if row is None:
        return {}
    if isinstance(row, pd.DataFrame):
        row = row.iloc[0].to_dict() if len(row) else {}
    elif isinstance(row, pd.Series):
        row = row.to_dict()
    return {str(k): _plain(v) for k, v in dict(row).items()}


def _reason(exc: BaseException) -> str:
    if isinstance(exc, RobotrackError):
        text = str(exc)
    else:
        text = f"{exc.__class__.__name__}: {exc}"
    return " ".join(text.split()) or exc.__class__.__name__


def _peak_rss_mb() -> float:
    try:
        import resource

        kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return kb / (1024.0 * 1024.0) if sys.platform == "darwin" else kb / 1024.0
    except (ImportError, OSError):  # pragma: no cover - not on Linux
        return float("nan")


def execute_run(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one recording through its stage; never raises for a bad recording.

    The run's folder is emptied first, the stage writes its outputs there, and ``done.json``
    (input checksums, parameters hash, the summary row) is written last, so a run cut off
    half-way is redone on the next batch.

    Parameters
    ----------
    task : mapping
        From :func:`make_tasks`.

    Returns
    -------
    dict
        ``run_id``, ``status`` (ok | error), ``error`` (the reason, one line), ``row`` (the
        stage's summary row), ``elapsed_s`` (wall, s), ``cpu_s`` (CPU time of the worker
        process's threads, s), ``peak_rss_mb`` (peak resident memory of the worker process
        so far, MB), ``pid``, ``skipped`` (False).
    """
    t0 = time.perf_counter()
    c0 = time.process_time()
    run = Run(**_run_kwargs(task["run"]))
    run_dir = Path(task["run_dir"])
    result: dict[str, Any] = {
        "run_id": run.run_id,
        "status": "ok",
        "error": "",
        "row": {},
        "elapsed_s": float("nan"),
        "peak_rss_mb": float("nan"),
        "pid": os.getpid(),
        "skipped": False,
    }
    threads = task.get("threads")
    if threads:
        try:
            import cv2

            cv2.setNumThreads(int(threads))
        except ImportError:  # pragma: no cover - opencv is a dependency
            pass
    try:
        if run_dir.exists():
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True)
        inputs = {p: checksum(p) for p in _inputs(run)}
        runner = _resolve(task["runner"])
        cfg = task["config"]
        if run.kind == "backlit":
            extra = {"f_nominal": run.f_Hz} if _accepts(runner, "f_nominal") else {}
            row = runner(
                run.path,
                run_dir,
                px_per_mm=run.px_per_mm,
                fps=run.fps,
                config=cfg,
                background=run.reference,
                figures=task["figures"],
                **extra,
            )
        else:
            px = run.px_per_mm if run.px_per_mm is not None else cfg["camera"].get("px_per_mm")
            row = runner(
                run.path,
                run_dir,
                px_per_mm=px,
                roi=run.roi_mm,
                reference=run.reference,
                plane_mm=run.plane_mm,
                fps=run.fps,
                config=cfg,
                figures=task["figures"],
            )
        row = _row_dict(row)
        outputs = sorted(p.name for p in run_dir.iterdir() if not p.name.startswith("."))
        elapsed = time.perf_counter() - t0
        result["row"] = row
        result["elapsed_s"] = elapsed
        result["peak_rss_mb"] = _peak_rss_mb()
        write_json(
            {
                "run_id": run.run_id,
                "kind": run.kind,
                "inputs": inputs,
                "params_hash": task["params_hash"],
                "parameters": task["params"],
                "outputs": outputs,
                "result": row,
                "elapsed_s": elapsed,
                "peak_rss_mb": result["peak_rss_mb"],
                "robotrack_version": __version__,
            },
            run_dir / _DONE,
        )
    except Exception as exc:  # one bad recording never stops the batch
        result["status"] = "error"
        result["error"] = _reason(exc)
        result["row"] = {}
        try:
            write_json(
                {
                    "run_id": run.run_id,
                    "error": result["error"],
                    "traceback": traceback.format_exc(),
                },
                run_dir / _ERROR,
            )
        except Exception:
            pass
    finally:
        if "matplotlib.pyplot" in sys.modules:
            sys.modules["matplotlib.pyplot"].close("all")
        gc.collect()
    result["elapsed_s"] = time.perf_counter() - t0
    result["cpu_s"] = time.process_time() - c0
    result["peak_rss_mb"] = _peak_rss_mb()
    return result


def _crashed(task: Mapping[str, Any], why: str) -> dict[str, Any]:
    return {
        "run_id": task["run"]["run_id"],
        "status": "error",
        "error": why,
        "row": {},
        "elapsed_s": float("nan"),
        "peak_rss_mb": float("nan"),
        "pid": None,
        "skipped": False,
    }


# --------------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------------


def _limit_threads(threads: int | None) -> dict[str, str | None]:
    saved: dict[str, str | None] = {}
    if not threads:
        return saved
    for var in (
        "OMP_NUM_THREADS",
        "OPENBLAS_NUM_THREADS",
        "MKL_NUM_THREADS",
        "NUMEXPR_NUM_THREADS",
    ):
        saved[var] = os.environ.get(var)
        os.environ[var] = str(threads)
    return saved


def _restore(saved: Mapping[str, str | None]) -> None:
    for var, value in saved.items():
        if value is None:
            os.environ.pop(var, None)
        else:
            os.environ[var] = value


def _execute_process(tasks: Sequence[dict[str, Any]], jobs: int) -> Iterator[dict[str, Any]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = multiprocessing.get_context("spawn")
    pending = list(tasks)
    attempts: dict[str, int] = {}
    while pending:
        pool = ProcessPoolExecutor(max_workers=max(1, min(jobs, len(pending))), mp_context=ctx)
        retry: list[dict[str, Any]] = []
        try:
            futures = {pool.submit(execute_run, t): t for t in pending}
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    yield fut.result()
                except BrokenProcessPool:
                    rid = task["run"]["run_id"]
                    attempts[rid] = attempts.get(rid, 0) + 1
                    if attempts[rid] >= 2:
                        yield _crashed(
                            task, "the worker process died (crashed or killed, e.g. out of memory)"
                        )
                    else:
                        retry.append(task)
        except BaseException:
            # interrupted (Ctrl-C, SIGTERM) or the consumer stopped: stop the workers now;
            # their unfinished runs have no done.json and are redone on the next batch
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        pending = retry


def _execute_dask(
    tasks: Sequence[dict[str, Any]], jobs: int, scheduler: str | None, client: Any
) -> Iterator[dict[str, Any]]:
    try:
        import distributed
    except ImportError:
        raise RobotrackError(
            "--executor dask needs the optional extra: pip install 'robotrack[dask]'"
        ) from None
    own_client = own_cluster = None
    if client is None:
        if scheduler:
            try:
                client = own_client = distributed.Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise RobotrackError(
                    f"cannot reach the Dask scheduler at {scheduler} ({exc})"
                ) from None
        else:
            own_cluster = distributed.LocalCluster(
                n_workers=max(1, jobs), threads_per_worker=1, processes=True, dashboard_address=None
            )
            client = own_client = distributed.Client(own_cluster)
    try:
        futures = {
            client.submit(
                execute_run, t, key=f"robotrack-{t['run']['run_id']}-{os.getpid()}-{time.time_ns()}"
            ): t
            for t in tasks
        }
        try:
            for fut in distributed.as_completed(list(futures)):
                try:
                    yield fut.result()
                except Exception as exc:
                    yield _crashed(futures[fut], f"the Dask worker failed: {_reason(exc)}")
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
    finally:
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()


def execute(
    tasks: Sequence[dict[str, Any]],
    *,
    executor: str = "process",
    jobs: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
) -> Iterator[dict[str, Any]]:
    """Run tasks and yield their results as they finish (in completion order).

    Parameters
    ----------
    tasks : sequence of dict
        From :func:`make_tasks`.
    executor : {"serial", "process", "dask"}
        In this process, in a pool of ``jobs`` worker processes, or on a Dask cluster.
    jobs : int, optional
        Worker processes (default: all cores); for Dask without ``scheduler``/``client``, the
        workers of a local cluster.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``).
    client : distributed.Client, optional
        An existing Dask client (used instead of ``scheduler``).
    """
    if executor not in EXECUTORS:
        raise RobotrackError(f"unknown executor {executor!r} (one of {', '.join(EXECUTORS)})")
    jobs = jobs or _cpu_count()
    if not tasks:
        return
    if executor == "serial":
        for task in tasks:
            yield execute_run(task)
    elif executor == "process":
        yield from _execute_process(tasks, jobs)
    else:
        yield from _execute_dask(tasks, jobs, scheduler, client)


def _cpu_count() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


# --------------------------------------------------------------------------------------------
# Aggregation (pure)
# --------------------------------------------------------------------------------------------


def summary_table(runs: Sequence[Run], results: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    """``summary.csv``: one row per run, in manifest order, with :data:`SUMMARY_COLUMNS`.

    Parameters
    ----------
    runs : sequence of Run
    results : mapping
        ``run_id`` -> result of :func:`execute_run` (missing: the run did not finish).

    Returns
    -------
    pandas.DataFrame
        Conditions, status (ok | error), error, and the stage metrics: the track summary
        (its ``f_Hz`` as ``f_measured_Hz``) for back-lit runs, ``phi_over_phi_o_mean`` and
        ``area_fraction_mean`` for laser runs.
    """
    records = []
    for run in runs:
        res = results.get(run.run_id)
        rec: dict[str, Any] = {
            "run_id": run.run_id,
            "path": run.display_path,
            "kind": run.kind,
            "h_b_cm": run.h_b_cm,
            "f_Hz": run.f_Hz,
            "B_mT": run.B_mT,
            "trial": run.trial,
            "plane_mm": run.plane_mm,
            "status": "error" if res is None else res["status"],
            "error": "not run (interrupted)" if res is None else (res.get("error") or ""),
        }
        row = dict(res.get("row") or {}) if res is not None else {}
        if "f_Hz" in row:
            row["f_measured_Hz"] = row.pop("f_Hz")
        if "f_Hz_err" in row:
            row["f_measured_Hz_err"] = row.pop("f_Hz_err")
        for col in SUMMARY_COLUMNS[10:]:
            value = row.get(col)
            rec[col] = np.nan if value is None else value
        records.append(rec)
    df = pd.DataFrame.from_records(records, columns=list(SUMMARY_COLUMNS))
    for col in SUMMARY_COLUMNS[10:]:
        df[col] = pd.to_numeric(df[col], errors="coerce").astype("float64")
    df["trial"] = df["trial"].astype("int64")
    return df


def _agg(
    summary: pd.DataFrame,
    kind: str,
    keys: list[str],
    metrics: Sequence[str],
    columns: Sequence[str],
) -> pd.DataFrame:
    rows = summary[summary["kind"] == kind]
    if rows.empty:
        return pd.DataFrame(columns=list(columns))
    out = []
    for key, group in rows.groupby(keys, sort=True):
        ok = group[group["status"] == "ok"]
        rec = dict(zip(keys, key if isinstance(key, tuple) else (key,)))
        rec["n_trials"] = int(len(ok))
        rec["n_failed"] = int(len(group) - len(ok))
        for m in metrics:
            values = pd.to_numeric(ok[m], errors="coerce").dropna()
            rec[f"{m}_mean"] = float(values.mean()) if len(values) else np.nan
            rec[f"{m}_std"] = float(values.std(ddof=1)) if len(values) > 1 else np.nan
        out.append(rec)
    return pd.DataFrame.from_records(out, columns=list(columns))


def aggregate_conditions(summary: pd.DataFrame) -> pd.DataFrame:
    """``conditions.csv``: back-lit runs averaged over trials for each (h_b, f, B).

    Returns
    -------
    pandas.DataFrame
        :data:`CONDITION_COLUMNS`: the condition, ``n_trials`` (ok runs), ``n_failed``, and
        ``<metric>_mean`` / ``<metric>_std`` (sample standard deviation over trials, empty
        with fewer than two) for each of :data:`CONDITION_METRICS` (units as in the name).
    """
    return _agg(
        summary, "backlit", ["h_b_cm", "f_Hz", "B_mT"], CONDITION_METRICS, CONDITION_COLUMNS
    )


def aggregate_planes(summary: pd.DataFrame) -> pd.DataFrame:
    """``planes.csv``: laser runs averaged over trials for each (h_b, f, B, plane_mm).

    Returns
    -------
    pandas.DataFrame
        :data:`PLANES_COLUMNS`: the mean over trials of each run's mean φ/φ_o and area
        fraction (dimensionless), with the sample standard deviation over trials.
    """
    df = _agg(
        summary.rename(
            columns={
                "phi_over_phi_o_mean": "phi_over_phi_o",
                "area_fraction_mean": "area_fraction",
            }
        ),
        "laser",
        ["h_b_cm", "f_Hz", "B_mT", "plane_mm"],
        ("phi_over_phi_o", "area_fraction"),
        PLANES_COLUMNS,
    )
    return df


# --------------------------------------------------------------------------------------------
# The whole batch
# --------------------------------------------------------------------------------------------


@dataclass
class BatchResult:
    """What :func:`run_batch` did.

    Attributes
    ----------
    summary, conditions, planes : pandas.DataFrame
        The tables written to ``summary.csv``, ``conditions.csv`` and ``planes.csv``.
    n_ok, n_error, n_skipped : int
        Runs that succeeded (including skipped ones), failed, and were skipped as complete.
    report : pathlib.Path or None
        ``report.html``.
    fit_error : str
        Why the fit failed ("" when it ran or there was nothing to fit).
    figure_errors : list of str
        Campaign figures that could not be drawn, and why.
    results : dict
        ``run_id`` -> result of :func:`execute_run` (timings, peak memory, worker pid).
    """

    summary: pd.DataFrame
    conditions: pd.DataFrame
    planes: pd.DataFrame
    n_ok: int
    n_error: int
    n_skipped: int
    report: Path | None
    fit_error: str = ""
    figure_errors: list[str] = field(default_factory=list)
    results: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def failed(self) -> bool:
        """True when any run, or the fit, failed."""
        return self.n_error > 0 or bool(self.fit_error)


def _fit(
    summary: pd.DataFrame,
    out: Path,
    config: Mapping[str, Any],
    figures: bool,
    runner: str | Callable[..., Any],
    log: Callable[[str], None] | None = None,
    mu_k: float | str | None = None,
) -> tuple[str, bool]:
    """Run the fit on the ok back-lit rows; returns (error, ran)."""
    rows = summary[(summary["kind"] == "backlit") & (summary["status"] == "ok")]
    fit_dir = out / "fit"
    if rows.empty:
        return "", False
    try:
        if fit_dir.exists():
            shutil.rmtree(fit_dir)
        func = _resolve(runner)
        kwargs: dict[str, Any] = {"config": config, "figures": figures}
        if mu_k is not None:
            kwargs["mu_k"] = mu_k
        if "warn" in inspect.signature(func).parameters:
            kwargs["warn"] = (lambda msg: log(f"fit: {msg}")) if log is not None else _ignore
        func(rows.reset_index(drop=True), fit_dir, **kwargs)
    except Exception as exc:  # the tables and report are still written
        return _reason(exc), False
    return "", True


def _ignore(_: str) -> None:
    pass


def _log(log: Callable[[str], None] | None, text: str) -> None:
    if log is not None:
        log(text)


def run_batch(
    runs: Sequence[Run],
    out_dir: str | os.PathLike,
    *,
    config: Mapping[str, Any],
    executor: str = "process",
    jobs: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    force: bool = False,
    figures: bool = True,
    runners: Mapping[str, str | Callable[..., Any]] | None = None,
    progress: Callable[[dict[str, Any], int, int], None] | None = None,
    log: Callable[[str], None] | None = None,
    source: str | os.PathLike | None = None,
    mu_k: float | str | None = None,
) -> BatchResult:
    """Run a campaign and write every table, figure and the report.

    Parameters
    ----------
    runs : sequence of Run
        From :func:`load_runs`.
    out_dir : path-like
        Output folder: ``runs/<run_id>/``, ``summary.csv``, ``conditions.csv``,
        ``planes.csv``, ``fit/``, ``figures/``, ``report.html``, ``run.json``.
    config : mapping
        The loaded configuration.
    executor, jobs, scheduler, client
        See :func:`execute`.
    force : bool
        Redo runs even when they are complete.
    figures : bool
        Draw the stages' and the campaign's figures.
    runners : mapping, optional
        Replacement stage functions (``backlit``, ``laser``, ``fit``); see :func:`make_tasks`.
    progress : callable, optional
        Called as ``progress(result, n_done, n_total)`` after each run (skipped ones first).
    log : callable, optional
        Receives messages (one line each) about the aggregate steps.
    source : path-like, optional
        The manifest or folder, recorded in ``run.json``.
    mu_k : float, "onset" or None
        Substrate friction for the fit (see :func:`robotrack.cli.fit_cmd.run_fit`); None
        takes the config's ``model.mu_k``.

    Returns
    -------
    BatchResult
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    jobs = jobs or _cpu_count()
    names = dict(DEFAULT_RUNNERS)
    names.update(runners or {})
    threads = max(1, _cpu_count() // jobs) if executor == "process" else None
    tasks = make_tasks(runs, out, config=config, figures=figures, runners=names, threads=threads)
    todo, skipped = plan(tasks, force=force)
    results: dict[str, dict[str, Any]] = {}
    total = len(tasks)
    for res in skipped:
        results[res["run_id"]] = res
        if progress is not None:
            progress(res, len(results), total)
    saved = _limit_threads(threads) if executor == "process" else {}
    try:
        for res in execute(todo, executor=executor, jobs=jobs, scheduler=scheduler, client=client):
            results[res["run_id"]] = res
            if progress is not None:
                progress(res, len(results), total)
    finally:
        _restore(saved)

    summary = summary_table(runs, results)
    write_csv(summary, out / "summary.csv", columns=SUMMARY_COLUMNS)
    conditions = aggregate_conditions(summary)
    write_csv(conditions, out / "conditions.csv", columns=CONDITION_COLUMNS)
    planes = aggregate_planes(summary)
    write_csv(planes, out / "planes.csv", columns=PLANES_COLUMNS)
    _log(log, "fitting the force model ...")
    fit_error, fit_ran = _fit(summary, out, config, figures, names["fit"], log, mu_k)
    if fit_error:
        _log(log, f"fit failed: {fit_error}")
    figure_errors: list[str] = []
    fig_files: list[str] = []
    if figures:
        _log(log, "drawing the campaign figures ...")
        fig_files, figure_errors = _campaign_figures(summary, conditions, out, fit_ran)
        for err in figure_errors:
            _log(log, f"figure not drawn: {err}")
    n_error = int((summary["status"] == "error").sum())
    n_ok = int((summary["status"] == "ok").sum())
    elapsed = time.perf_counter() - t0
    write_sidecar(
        out / "run.json",
        command="batch",
        parameters={
            "source": None if source is None else os.fspath(Path(source).resolve()),
            "executor": executor,
            "jobs": jobs,
            "scheduler": scheduler,
            "force": force,
            "figures": figures,
            "mu_k": mu_k,
            "config": config,
        },
        inputs=[source] if source is not None and Path(source).is_file() else [],
        results={
            "n_runs": total,
            "n_ok": n_ok,
            "n_error": n_error,
            "n_skipped": len(skipped),
            "fit_error": fit_error,
            "elapsed_s": elapsed,
            "runs": {
                rid: {k: r.get(k) for k in ("status", "elapsed_s", "peak_rss_mb", "skipped")}
                for rid, r in sorted(results.items())
            },
        },
    )
    from ..htmlreport import write_report

    report = write_report(
        out,
        summary=summary,
        conditions=conditions,
        planes=planes,
        figures=fig_files,
        fit_error=fit_error,
        figure_errors=figure_errors,
        n_skipped=len(skipped),
        source=None if source is None else os.fspath(source),
    )
    return BatchResult(
        summary=summary,
        conditions=conditions,
        planes=planes,
        n_ok=n_ok,
        n_error=n_error,
        n_skipped=len(skipped),
        report=report,
        fit_error=fit_error,
        figure_errors=figure_errors,
        results=results,
    )


def _read_centerlines(out: Path, run_id: str) -> pd.DataFrame | None:
    path = out / "runs" / run_id / "centerlines.csv"
    if not path.is_file():
        return None
    try:
        return pd.read_csv(path, usecols=["frame", "t_s", "i", "x_mm", "y_mm"])
    except (OSError, ValueError):
        return None


def _campaign_figures(
    summary: pd.DataFrame, conditions: pd.DataFrame, out: Path, fit_ran: bool
) -> tuple[list[str], list[str]]:
    """Draw Fig. 3, Fig. 4e and the shape overlays; copy the fit's figures. Returns rel paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import campaign as cplots
    from ..report import atomic_write_bytes

    figdir = out / "figures"
    if figdir.exists():
        shutil.rmtree(figdir)
    figdir.mkdir(parents=True)
    files: list[str] = []
    errors: list[str] = []

    def save(fig: Any, name: str) -> None:
        import io

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        atomic_write_bytes(figdir / name, buf.getvalue())
        files.append(f"figures/{name}")

    def attempt(name: str, draw: Callable[[], Any]) -> None:
        try:
            fig = draw()
            if fig is not None:
                save(fig, name)
        except Exception as exc:  # a figure never stops the batch
            plt.close("all")
            errors.append(f"{name}: {_reason(exc)}")

    backlit_ok = summary[(summary["kind"] == "backlit") & (summary["status"] == "ok")]
    laser_ok = summary[(summary["kind"] == "laser") & (summary["status"] == "ok")]
    metrics = (("A_r_mm", "A_r"), ("A_b_mm", "A_b"), ("U_r_mm_s", "U_r"))

    def fig3(x: str) -> Any:
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), layout="constrained")
        for ax, (metric, _) in zip(axes, metrics):
            cplots.plot_condition_metric(conditions, metric, x=x, ax=ax)
        return fig

    if len(backlit_ok):
        for x in ("B_mT", "f_Hz"):
            attempt(f"fig3_vs_{x.split('_')[0]}.png", lambda x=x: fig3(x))
    if len(laser_ok):
        attempt("fig4e_phi_planes.png", lambda: cplots.plot_phi_planes(laser_ok).figure)
    if fit_ran:
        fit_figs = out / "fit" / "figures"
        if fit_figs.is_dir():
            for png in sorted(fit_figs.glob("*.png")):
                atomic_write_bytes(figdir / png.name, png.read_bytes())
                files.append(f"figures/{png.name}")

    def shapes_figure(shapes: list[tuple[Any, pd.DataFrame]], h_b: float) -> Any:
        ncol = min(4, len(shapes))
        nrow = math.ceil(len(shapes) / ncol)
        fig, axes = plt.subplots(
            nrow, ncol, figsize=(3.4 * ncol, 2.6 * nrow), squeeze=False, layout="constrained"
        )
        for ax, (row, cl) in zip(axes.flat, shapes):
            cplots.plot_shape_overlay(cl, f_Hz=float(row["f_Hz"]), ax=ax)
            ax.set_title(f"f = {row['f_Hz']:g} Hz, B = {row['B_mT']:g} mT", fontsize=9)
        for ax in list(axes.flat)[len(shapes) :]:
            ax.set_axis_off()
        fig.suptitle(f"Shapes over one cycle, co-moving frame, h_b = {h_b:g} cm")
        return fig

    for h_b, group in backlit_ok.groupby("h_b_cm", sort=True):
        picks = group.sort_values(["f_Hz", "B_mT", "trial"]).drop_duplicates(["f_Hz", "B_mT"])
        shapes = []
        for _, row in picks.head(12).iterrows():
            cl = _read_centerlines(out, row["run_id"])
            if cl is not None and len(cl):
                shapes.append((row, cl))
        if shapes:
            attempt(f"shapes_hb{_fmt(h_b)}.png", lambda s=shapes, h=h_b: shapes_figure(s, h))
    return files, errors
