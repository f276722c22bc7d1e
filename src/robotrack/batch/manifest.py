"""A campaign's list of recordings: the manifest CSV or a folder of named files -> :class:`Run`.

:func:`read_manifest` reads a manifest CSV, :func:`scan_directory` finds recordings in a folder
by the config's ``batch.filename_pattern`` (a ``manifest.csv`` there overrides and adds), and
:func:`load_runs` takes either. Every problem is reported at once, each with its line number
(:class:`ManifestError`), before anything runs. :func:`run_id_for` names a run (its folder
under ``runs/``). A cell left blank stays blank (``None`` in :class:`Run`, empty in the tables).
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import RobotrackError

__all__ = [
    "KINDS",
    "MANIFEST_COLUMNS",
    "REQUIRED_COLUMNS",
    "ManifestError",
    "Run",
    "load_runs",
    "read_manifest",
    "run_id_for",
    "scan_directory",
]

#: Kinds of recording and the stage that processes each.
KINDS = ("backlit", "laser")
#: Manifest columns that must be present (or supplied by the filename pattern).
REQUIRED_COLUMNS = ("path", "kind", "h_b_cm", "f_Hz", "B_mT", "trial")
#: Every column a manifest may have; others are ignored.
MANIFEST_COLUMNS = REQUIRED_COLUMNS + ("plane_mm", "fps", "px_per_mm", "roi_mm", "reference")

_PATTERN_FIELDS = ("kind", "h_b_cm", "f_Hz", "B_mT", "trial", "plane_mm")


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
    plane_mm : float or None
        Height of the laser plane above the robot's plane, mm; ``None`` when the manifest
        leaves it blank (a laser run is then measured as in the robot's plane, and its run
        id says ``_z0``).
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
    plane_mm: float | None = None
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
    kind: str, h_b_cm: float, f_Hz: float, B_mT: float, trial: int, plane_mm: float | None = 0.0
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
    plane_mm : float or None
        Laser plane height, mm; part of the id for laser runs only (None: as 0).

    Returns
    -------
    str
    """
    rid = f"hb{_fmt(h_b_cm)}_f{_fmt(f_Hz)}_B{_fmt(B_mT)}_t{int(trial)}_{kind}"
    if kind == "laser":
        rid += f"_z{_fmt(plane_mm or 0.0)}"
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


def _roi(text: str, problems: list[str], where: str) -> tuple[float, float, float, float] | None:
    """A measurement box ``"x0 y0 x1 y1"`` (mm) from a cell, or None with the problem noted."""
    bits = [b for b in re.split(r"[\s,;]+", text) if b]
    vals = [_number(b, "roi_mm", problems, where) for b in bits]
    if len(bits) != 4:
        problems.append(f"{where}: roi_mm needs 4 numbers 'x0 y0 x1 y1', got {text!r}")
        return None
    if any(v is None for v in vals):
        return None
    x0, y0, x1, y1 = (float(v) for v in vals)  # type: ignore[arg-type]
    if not (x1 > x0 and y1 > y0):
        problems.append(f"{where}: roi_mm needs x1 > x0 and y1 > y0, got {text!r}")
        return None
    return (x0, y0, x1, y1)


def _reference(text: str, base: Path, problems: list[str], where: str) -> str:
    """The absolute path of a reference recording (relative to ``base``); notes a missing one."""
    ref = Path(text).expanduser()
    if not ref.is_absolute():
        ref = base / ref
    if not ref.exists():
        problems.append(f"{where}: reference not found: {text}")
    return os.fspath(ref.resolve())


def _validate_row(
    values: Mapping[str, str], where: str, line: int, base: Path, config: Mapping[str, Any]
) -> tuple[Run | None, list[str]]:
    """A :class:`Run` from one row's cells, or None and the row's problems."""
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
    roi = _roi(get["roi_mm"], problems, where) if get["roi_mm"] else None
    reference = _reference(get["reference"], base, problems, where) if get["reference"] else None
    if kind == "laser" and nums.get("px_per_mm") is None and not get["px_per_mm"]:
        if config.get("camera", {}).get("px_per_mm") is None:
            problems.append(
                f"{where}: px_per_mm is needed for a laser run (none here nor in the config)"
            )
    if problems:
        return None, problems
    if not kind or any(nums[c] is None for c in ("h_b_cm", "f_Hz", "B_mT", "trial")):
        return None, []  # a missing column, reported once for the whole manifest
    plane = nums["plane_mm"]  # None when blank: it stays blank in every table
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
        plane_mm=plane,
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
        optionally plane_mm (mm; blank: the robot's plane), fps (frames/s), px_per_mm, roi_mm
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
