"""The benchmark scripts' JSON output: the tables they print, with when and where.

Each script (``bench_track.py``, ``bench_grains.py``, ``bench_crosscheck.py``,
``bench_readers.py``, ``bench_batch.py``) prints its tables as before and, with
``--json PATH`` (default ``docs/validation/<script>.json``; ``--json none`` writes nothing),
writes the same tables as JSON::

    {"script": "bench_grains", "argv": [...], "mode": "...", "date": "2026-12-21T...Z",
     "machine": {"cpu": ..., "cores_available": 2, "load_average": [...], ...},
     "versions": {"robotrack": ..., "python": ..., "numpy": ...}, "commit": "...",
     "elapsed_s": 123.4,
     "tables": [{"key": ..., "title": ..., "columns": [...], "rows": [[...], ...],
                 "notes": [...]}]}

The docs' validation page (``docs/_ext/benchtables.py``) turns these files into its tables
when the site is built. Markdown tables a script prints are captured as they are printed
(:meth:`Results.capture`; cells kept as the printed text): a ``## heading`` line names the
next table, a ``| a | b |`` line followed by ``|---|`` starts it, the other lines under the
heading are its notes. Scripts that print
fixed-width tables add theirs with :meth:`Results.table`.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DIR = REPO / "docs" / "validation"

__all__ = ["Results", "add_json_option", "stamped"]


def add_json_option(parser: Any, script: str) -> None:
    """``--json PATH`` on an argparse parser (default ``docs/validation/<script>.json``)."""
    parser.add_argument(
        "--json",
        default=str(DEFAULT_DIR / f"{script}.json"),
        metavar="PATH",
        help="write the printed tables as JSON here ('none': do not write); "
        "default docs/validation/%(prog)s.json",
    )


def stamped(results: Results, data: dict[str, Any]) -> dict[str, Any]:
    """A script's own JSON dict with when, where and with what it was measured (the keys of
    :meth:`Results.as_dict` but ``tables``; ``results`` made when the script started), for
    the scripts that write their results in a form of their own (``bench_flow``,
    ``bench_kernels``, ``bench_grain_kernels``): ``docs/_ext/benchtables.py`` makes their
    tables."""
    meta = results.as_dict()
    del meta["tables"]
    return {**meta, **data}


def _cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def _memory_gb() -> float | None:
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 1024**2, 1)
    return None


def _commit() -> str | None:
    """The checkout's commit, ``-dirty`` when the measured code (src/, benchmarks/) has
    uncommitted changes."""

    def git(*args: str) -> str:
        try:
            out = subprocess.run(
                ["git", "-C", str(REPO), *args], capture_output=True, text=True, timeout=10
            )
        except (OSError, subprocess.SubprocessError):
            return ""
        return out.stdout.strip()

    commit = git("rev-parse", "--short=10", "HEAD")
    if commit and git("status", "--porcelain", "--", "src", "benchmarks", "setup.py"):
        commit += "-dirty"
    return commit or None


def _versions() -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("robotrack", "numpy", "opencv-python-headless", "scipy", "numba", "trackpy"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def _split_row(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


class Results:
    """The tables of one benchmark run, written as JSON by :meth:`write`."""

    def __init__(self, script: str, *, mode: str = "", argv: Sequence[str] | None = None):
        self.script = script
        self.mode = mode
        self.argv = list(sys.argv[1:] if argv is None else argv)
        self.tables: list[dict[str, Any]] = []
        self._t0 = time.perf_counter()
        self._date = datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")

    # -- tables ------------------------------------------------------------------------
    def table(
        self,
        key: str,
        title: str,
        columns: Sequence[str],
        rows: Sequence[Sequence[Any]],
        *,
        notes: Sequence[str] = (),
    ) -> dict[str, Any]:
        """Add a table (cells are numbers or text, as the script printed them)."""
        t = {
            "key": key,
            "title": title,
            "columns": list(columns),
            "rows": [[_jsonable(c) for c in r] for r in rows],
            "notes": list(notes),
        }
        self.tables.append(t)
        return t

    def note(self, text: str) -> None:
        """A line printed after the last table (e.g. a goal met or not)."""
        if self.tables:
            self.tables[-1]["notes"].append(text)

    @contextlib.contextmanager
    def capture(self) -> Iterator[None]:
        """Record the markdown tables printed to stdout inside the block (still printed)."""
        parser = _MarkdownTables(self)
        tee = _Tee(sys.stdout, parser.feed)
        old, sys.stdout = sys.stdout, tee
        try:
            yield
        finally:
            sys.stdout = old
            tee.flush_lines()

    # -- output ------------------------------------------------------------------------
    def as_dict(self) -> dict[str, Any]:
        load = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
        return {
            "script": self.script,
            "argv": self.argv,
            "mode": self.mode,
            "date": self._date,
            "elapsed_s": round(time.perf_counter() - self._t0, 1),
            "commit": _commit(),
            "machine": {
                "cpu": _cpu_model(),
                "cpu_count": os.cpu_count(),
                "cores_available": cores,
                "memory_gb": _memory_gb(),
                "system": f"{platform.system()} {platform.release()}",
                "load_average_at_end": [round(x, 2) for x in load] if load else None,
            },
            "versions": _versions(),
            "tables": self.tables,
        }

    def write(self, path: str | os.PathLike | None) -> Path | None:
        """Write the JSON (atomically); ``None`` or ``"none"``: nothing."""
        if path is None or str(path).lower() == "none":
            return None
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".part")
        tmp.write_text(json.dumps(self.as_dict(), indent=1, allow_nan=False) + "\n")
        os.replace(tmp, p)
        print(f"(tables written to {p})", file=sys.stderr)
        return p


def _jsonable(value: Any) -> Any:
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        value = value.item()
    if isinstance(value, float) and value != value:  # NaN
        return None
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        return str(value)
    if isinstance(value, int | float | str | bool) or value is None:
        return value
    return str(value)


class _Tee(io.TextIOBase):
    """A stdout that also hands every complete line to ``on_line``."""

    def __init__(self, out: Any, on_line: Any):
        self._out, self._on_line, self._buf = out, on_line, ""

    def write(self, s: str) -> int:
        self._out.write(s)
        self._buf += s
        *lines, self._buf = self._buf.split("\n")
        for line in lines:
            self._on_line(line)
        return len(s)

    def flush(self) -> None:
        self._out.flush()

    def flush_lines(self) -> None:
        if self._buf:
            self._on_line(self._buf)
            self._buf = ""


class _MarkdownTables:
    """Markdown tables out of printed lines (see the module docstring).

    Every ``#`` heading starts an entry; the lines before its table and after it are its
    notes; a second table under the same heading gets an entry of its own.
    """

    def __init__(self, results: Results):
        self.results = results
        self.current: dict[str, Any] | None = None
        self.pending: list[str] | None = None  # a header line waiting for its |---| line
        self.open = False  # inside a table's rows

    def _new(self, title: str) -> dict[str, Any]:
        key = _slug(title) or f"table{len(self.results.tables) + 1}"
        if any(t["key"] == key for t in self.results.tables):
            key = f"{key}_{len(self.results.tables) + 1}"
        return self.results.table(key, title, [], [])

    def feed(self, line: str) -> None:
        s = line.strip()
        if s.startswith("#"):
            self.current, self.pending = self._new(s.lstrip("#").strip()), None
            self.open = False
            return
        if s.startswith("|") and re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", s):
            if self.pending is not None:
                if self.current is None or self.current["columns"]:
                    self.current = self._new(self.current["title"] if self.current else "")
                self.current["columns"] = self.pending
                self.pending, self.open = None, True
            return
        if s.startswith("|"):
            if self.open and self.current is not None:
                self.current["rows"].append(_split_row(s))
            else:
                self.pending = _split_row(s)
            return
        if self.pending is not None and self.current is not None:
            self.current["notes"].append(" | ".join(self.pending))
        self.pending, self.open = None, False
        if s:
            if self.current is None:
                self.current = self._new("")
            self.current["notes"].append(s)


def _slug(text: str) -> str:
    text = re.sub(r"\(.*?\)", "", text).lower()
    return "_".join(re.findall(r"[a-z0-9]+", text))[:40]
