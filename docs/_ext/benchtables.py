"""Sphinx directive ``bench-tables``: the benchmark scripts' JSON files as tables.

The benchmark scripts in ``benchmarks/`` write what they print to
``docs/validation/<script>.json`` (see ``benchmarks/_results.py``). This directive turns one
file, or some of its tables, into the validation page's tables when the site is built, so no
measured number is ever typed into the docs by hand::

    .. bench-tables:: bench_grains
       :keys: accuracy peer
       :meta:

``:keys:`` picks tables by key (``speed*`` matches every key that starts with ``speed``;
default: every table, in the file's order). ``:meta:`` adds one line saying when, on what
machine, with which command and version the numbers were measured. ``:notes:`` prints the
lines the script printed with each table (goals met or not). A missing file is said in the
page (a grey note), not a build error: the scripts may not have been run yet.

Most scripts write their tables as printed (``benchmarks/_results.py``). Three write results
of their own form, stamped with when and where (``_results.stamped``); their tables are made
here, one function each (:data:`CONVERTERS`): ``bench_flow`` (accuracy, linkers, speed),
``bench_kernels`` (per-call times against numba and library calls, the whole tracker) and
``bench_grain_kernels`` (per-kernel and per-frame times against numba). ``bench_first_run``
writes one table of results per git ref.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from docutils import nodes
from docutils.parsers.rst import Directive, directives

__all__ = ["BenchTables", "setup"]

VALIDATION = Path(__file__).resolve().parents[1] / "validation"
_BOLD = re.compile(r"\*\*(.+?)\*\*")


def load(script: str) -> dict[str, Any] | None:
    """The JSON a benchmark script wrote, with its ``tables``, or None when it has not been
    written."""
    path = VALIDATION / f"{script}.json"
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    if "tables" in data:
        return data
    if script in CONVERTERS:
        meta = {k: data.get(k, d) for k, d in _META.items()}
        return {**meta, "script": script, "tables": CONVERTERS[script](data)}
    return _from_results(script, data)


#: The keys of a stamped file's "when and where", with their defaults.
_META: dict[str, Any] = {"argv": [], "mode": "", "date": "?", "elapsed_s": 0.0,
                         "commit": None, "machine": {}, "versions": {}}  # fmt: skip


def _table(key: str, title: str, columns: list[str], rows: list[list[Any]],
           notes: list[str] | None = None) -> dict[str, Any]:  # fmt: skip
    return {"key": key, "title": title, "columns": columns, "rows": rows, "notes": notes or []}


def _pct(x: Any, *, signed: bool = False, digits: int = 0) -> str:
    if x is None:
        return "–"
    return f"{100 * float(x):{'+' if signed else ''}.{digits}f} %"


def _mark(text: str, ok: bool) -> str:
    """A cell's text, bold when it misses its bound."""
    return text if ok else f"**{text}**"


#: bench_flow's bounds (issue 17): links correct, steps recovered, map RMS / top speed, |T err|.
_FLOW_BOUNDS = {"correct": 0.99, "recovered": 0.95, "map_rms": 0.05, "T": 0.30, "fps": 50.0}


def _flow_tables(data: dict[str, Any]) -> list[dict[str, Any]]:
    """bench_flow.py's sections as tables (a value out of its bound in bold)."""
    b, out = _FLOW_BOUNDS, []
    if data.get("accuracy"):
        rows = []
        for r in data["accuracy"]:
            found = r.get("robot_found")
            flow = r["flow"] + (f" (head found {_pct(found)})" if r["flow"].endswith("--follow")
                                and found is not None else "")  # fmt: skip
            rows.append([
                flow, f"{r['phi']:.2f}",
                _mark(f"{r['correct']:.4f}", r["correct"] >= b["correct"]),
                _mark(f"{r['recovered']:.4f}", r["recovered"] >= b["recovered"]),
                _mark(f"{r['map_rms']:.3f}", r["map_rms"] <= b["map_rms"]), r["cells"],
                f"{r['T']:.2f}", _mark(_pct(r["T_err"], signed=True), abs(r["T_err"]) <= b["T"]),
                _pct(r["T_naive_err"], signed=True), f"{r['loc_px']:.2f}",
                f"{r['noise_px']:.2f}", _pct(r["T_outliers"], digits=1),
            ])  # fmt: skip
        truth = data["accuracy"][0].get("T_truth")
        out.append(_table(
            "accuracy", "Accuracy on renders of known flows (10 px/mm, 50 fps, grains "
            "0.8-1.6 mm, up to 3 px a frame, 40 frames)",
            ["flow", "φ", "links correct", "steps recovered", "map RMS / top speed", "cells",
             f"T (truth {truth:g}) mm²/s²" if truth else "T mm²/s²", "T error",
             "naive T error", "localisation px RMS", "white noise px", "pairs left out of T"],
            rows,
            [f"Bounds (issue #17): links correct ≥ {b['correct']:.0%}, steps recovered ≥ "
             f"{b['recovered']:.0%}, map RMS ≤ {b['map_rms']:.0%} of the top speed, T within "
             f"±{b['T']:.0%}; misses in bold."],
        ))  # fmt: skip
    if data.get("linkers"):
        rows = [[r["flow"], f"{r['phi']:.2f}", r["px_per_frame"], r["linker"],
                 f"{r['correct']:.4f}", f"{r['recovered']:.4f}", f"{r['cpu_ms_per_frame']:.1f}"]
                for r in data["linkers"]]  # fmt: skip
        out.append(_table(
            "linkers", "Linkers on the same detections (384 x 256, 25 frames)",
            ["flow", "φ", "px / frame", "linker", "links correct", "steps recovered",
             "CPU ms / frame"], rows,
        ))  # fmt: skip
    sp = data.get("speed")
    if sp:
        n, fps = sp["frames"], sp["frames_per_s"]
        rows = [
            ["whole process (wall)", f"{sp['wall_s']:.1f} s",
             _mark(f"{fps:.1f} frames/s", fps >= b["fps"])],
            ["start-up (robotrack --version)", f"{sp['startup_s']:.2f} s", ""],
            ["measure_flow", f"{sp['measure_flow_s']:.2f} s",
             f"{n / sp['measure_flow_s']:.1f} frames/s"],
            ["  detection, linking, spooling", f"{sp['pass1_s']:.2f} s", ""],
            ["  the map's passes", f"{sp['map_passes_s']:.2f} s", ""],
            ["tables (save)", f"{sp['save_tables_s']:.2f} s", ""],
            ["the three figures", f"{sp['figures_s']:.2f} s", ""],
            ["reading, one thread", f"{sp['read_ms']:.1f} ms CPU a frame", ""],
            ["detection, one thread", f"{sp['detect_ms']:.1f} ms CPU a frame", ""],
            ["linking and spooling", f"{sp['link_spool_ms']:.1f} ms CPU a frame", ""],
            ["peak memory, 100 frames (--no-figures)", f"{sp['peak_rss_100_frames_mb']:.0f} MB",
             ""],
            ["peak memory, 400 frames (--no-figures)", f"{sp['peak_rss_400_frames_mb']:.0f} MB",
             ""],
        ]  # fmt: skip
        out.append(_table(
            "speed", f"Speed: robotrack flow at its defaults (-j {sp['cores']}, figures) on "
            f"{n} frames of 768 x 384 (.cine), {sp['grains_per_frame']:.0f} grains a frame; "
            f"load average {sp['load_average_1min']:.1f} when it ran",
            ["part", "measured", "rate"], rows,
            [f"Bound (issue #17): ≥ {b['fps']:g} frames/s for the whole process on 2 cores; "
             "in bold when missed."],
        ))  # fmt: skip
    return out


def _kernel_tables(data: dict[str, Any]) -> list[dict[str, Any]]:
    """bench_kernels.py: per call, Cython against numba (when compared) or a library."""
    rows = []
    for name, r in data.get("kernels", {}).items():
        other = next((k[: -len("_us")] for k in r if k.endswith("_us") and k != "cython_us"),
                     None)  # fmt: skip
        same = r.get("identical_frames")
        rows.append([
            name.strip(), f"{r['cython_us']:.1f}",
            other.replace("_", " ") if other else "–",
            f"{r[other + '_us']:.1f}" if other else "–",
            f"{r['ratio_to_' + other]:.2f}" if other else "–",
            f"{same[0]} of {same[1]}" if same else ("equal (checked)" if other == "numba" else "–"),
        ])  # fmt: skip
    out = [_table(
        "kernels", "Per call (best of the rounds; ratio = Cython time / other time, below 1: "
        "Cython faster)",
        ["kernel (inputs)", "Cython µs", "other", "other µs", "ratio", "same result"], rows,
    )]  # fmt: skip
    tr = data.get("track")
    if tr:
        out.append(_table(
            "track", f"The whole tracker (track(), one stream, {tr['frames']} frames of "
            "1024 x 512 at 8 px/mm), kernels swapped alternately in one process",
            ["Cython frames/s", "numba frames/s", "Cython / numba"],
            [[f"{tr['cython_frames_s']:.0f}", f"{tr['numba_frames_s']:.0f}",
              f"{tr['ratio_frames_s']:.2f}"]],
        ))  # fmt: skip
    return out


def _grain_kernel_tables(data: dict[str, Any]) -> list[dict[str, Any]]:
    """bench_grain_kernels.py: each kernel's CPU time a frame, and segment_grains a frame."""
    out = []
    if data.get("kernels"):
        rows = [[r["kernel"], r["calls_per_frame"], f"{r['numba_ms']:.3f}",
                 f"{r['cython_ms']:.3f}", f"{r['ratio']:.2f}"] for r in data["kernels"]]  # fmt: skip
        t = data.get("kernels_total")
        if t:
            rows.append(["**all kernels**", data.get("kernel_calls_per_frame", ""),
                         f"{t['numba_ms']:.2f}", f"{t['cython_ms']:.2f}", f"{t['ratio']:.2f}"])  # fmt: skip
        out.append(_table(
            "kernels", f"Each kernel on its captured calls ({data.get('frame', '')}, "
            f"{data.get('grains', '?')} grains): this thread's CPU ms a frame",
            ["kernel", "calls a frame", "numba ms", "Cython ms", "numba / Cython"], rows,
        ))  # fmt: skip
    rows = []
    for r in data.get("segment_grains", []):
        nb = "ratio_cpu" in r
        rows.append([
            f"{r['threads']} thread{'s' if r['threads'] > 1 else ''}",
            f"{r['cython_wall_ms']:.1f}", f"{r['cython_cpu_ms']:.1f}",
            f"{r['numba_wall_ms']:.1f}" if nb else "–", f"{r['numba_cpu_ms']:.1f}" if nb else "–",
            f"{r['ratio_wall']:.3f}" if nb else "–", f"{r['ratio_cpu']:.3f}" if nb else "–",
        ])  # fmt: skip
    if rows:
        out.append(_table(
            "segment_grains", "segment_grains a frame (median of alternating rounds; CPU = "
            "the process's, all threads)",
            ["threads", "Cython wall ms", "Cython CPU ms", "numba wall ms", "numba CPU ms",
             "numba / Cython (wall)", "numba / Cython (CPU)"], rows,
        ))  # fmt: skip
    return out


#: Scripts whose JSON is of their own form -> the function making its tables.
CONVERTERS = {
    "bench_flow": _flow_tables,
    "bench_kernels": _kernel_tables,
    "bench_grain_kernels": _grain_kernel_tables,
}


#: bench_first_run's columns (seconds, wall clock) and issue #15's goal for a first run.
_FIRST_RUN = {"install_s": "install", "track_first_s": "first track",
              "track_second_s": "second track", "track_nofig_s": "track, no figures",
              "grains_first_s": "first grains", "grains_second_s": "second grains",
              "grains_nofig_s": "grains, no figures"}  # fmt: skip
_FIRST_RUN_GOAL_S = 10.0


def _first_run_rows(results: dict[str, Any]) -> tuple[list[str], list[list[Any]]]:
    """bench_first_run's results: a row per git ref, seconds to 0.1 (first runs over the
    goal in bold)."""
    keys = [k for k in _FIRST_RUN if any(k in r for r in results.values())]
    rows = []
    for ref, r in results.items():
        row: list[Any] = [ref]
        for key in keys:
            v = r.get(key)
            text = "–" if v is None else f"{v:.1f}"
            row.append(_mark(text, v is None or "first" not in key or v <= _FIRST_RUN_GOAL_S))
        rows.append(row)
    return ["git ref", *(f"{_FIRST_RUN[k]} (s)" for k in keys)], rows


def _from_results(script: str, data: dict[str, Any]) -> dict[str, Any]:
    """A file of the form ``{"results": {row: {column: value}}, "date", "machine"}`` (as
    ``bench_first_run.py`` writes) as one table, a row per key of ``results``."""
    results = data.get("results", {})
    rows_label = ""
    if script == "bench_first_run":
        columns, rows = _first_run_rows(results)
        rows_label, columns = columns[0], columns[1:]
    else:
        columns = []
        for row in results.values():
            columns += [c for c in row if c not in columns]
        rows = [[name] + [row.get(c) for c in columns] for name, row in results.items()]
    machine = data.get("machine", {})
    date = str(data.get("date", "?")).split("+")[0]
    load = machine.get("load_average_at_end")
    return {
        "script": script,
        "argv": [a for ref in results for a in ("--ref", ref)] if script == "bench_first_run" else [],
        "mode": "",
        "date": date if date.endswith("Z") else date + "Z",
        "elapsed_s": 0.0,
        "commit": None,
        "machine": {"cpu": machine.get("platform", "?"), "cpu_count": machine.get("cpus"),
                    "load_average_at_end": load},
        "versions": {"python": machine.get("python")},
        "tables": [{"key": "results", "title": "", "columns": [rows_label, *columns], "rows": rows,
                    "notes": []}],
    }  # fmt: skip


def _text(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value).replace("`", "")


def _cell(value: Any) -> nodes.entry:
    """A table cell; ``**x**`` in the printed text becomes bold."""
    para = nodes.paragraph()
    text = _text(value)
    pos = 0
    for m in _BOLD.finditer(text):
        if m.start() > pos:
            para += nodes.Text(text[pos : m.start()])
        para += nodes.strong(text=m.group(1))
        pos = m.end()
    if pos < len(text):
        para += nodes.Text(text[pos:])
    entry = nodes.entry()
    entry += para
    return entry


def _row(values: list[Any], width: int) -> nodes.row:
    row = nodes.row()
    cells = list(values) + [""] * (width - len(values))
    for v in cells[:width]:
        row += _cell(v)
    return row


def table_node(table: dict[str, Any]) -> nodes.table:
    """A docutils table of one JSON table (header row = its columns)."""
    columns = table["columns"]
    width = len(columns)
    node = nodes.table(classes=["bench-table"])
    group = nodes.tgroup(cols=width)
    node += group
    for _ in columns:
        group += nodes.colspec(colwidth=1)
    head = nodes.thead()
    head += _row(columns, width)
    group += head
    body = nodes.tbody()
    for r in table["rows"]:
        body += _row(r, width)
    group += body
    return node


def meta_text(data: dict[str, Any]) -> str:
    """When, where and how the numbers of one file were measured."""
    m = data.get("machine", {})
    v = data.get("versions", {})
    load = m.get("load_average_at_end")
    cmd = " ".join(["python", f"benchmarks/{data['script']}.py", *data.get("argv", [])])
    parts = [
        f"Measured {data['date'].replace('T', ' ').replace('Z', ' UTC')}",
        f"with `{cmd}`" + (f" ({data['elapsed_s']:.0f} s)" if data.get("elapsed_s") else ""),
        f"on {m.get('cpu', '?')}, "
        + (
            f"{m['cores_available']} of {m.get('cpu_count', '?')} cores available"
            if m.get("cores_available")
            else f"{m.get('cpu_count', '?')} cores"
        ),
    ]
    if m.get("memory_gb"):
        parts[-1] += f", {m['memory_gb']:g} GB"
    if load:
        parts.append(f"load average {load[0]:.1f} at the end (the machine is shared)")
    if v.get("robotrack"):
        parts.append(f"robotrack {v['robotrack']}, commit {data.get('commit') or '?'}")
    parts.append(
        f"Python {v.get('python', '?')}" + (f", NumPy {v['numpy']}" if "numpy" in v else "")
    )
    if data.get("mode"):
        parts.append(f"mode: {data['mode']}")
    return "; ".join(parts) + "."


def _matches(key: str, wanted: list[str]) -> bool:
    return any(key.startswith(w[:-1]) if w.endswith("*") else key == w for w in wanted)


class BenchTables(Directive):
    """``.. bench-tables:: SCRIPT`` (see the module docstring)."""

    required_arguments = 1
    has_content = False
    option_spec = {
        "keys": directives.unchanged,
        "meta": directives.flag,
        "notes": directives.flag,
        "titles": directives.flag,
    }

    def run(self) -> list[nodes.Node]:
        script = self.arguments[0]
        env = self.state.document.settings.env
        env.note_dependency(str(VALIDATION / f"{script}.json"))
        data = load(script)
        if data is None:
            note = nodes.paragraph(
                text=f"(Not measured yet: run `python benchmarks/{script}.py`, which writes "
                f"docs/validation/{script}.json.)"
            )
            return [nodes.note("", note)]
        out: list[nodes.Node] = []
        if "meta" in self.options:
            out.append(nodes.paragraph(text=meta_text(data), classes=["bench-meta"]))
        wanted = (self.options.get("keys") or "").split()
        tables = [t for t in data["tables"] if not wanted or _matches(t["key"], wanted)]
        for t in tables:
            if "titles" in self.options and t["title"]:
                out.append(nodes.rubric(text=t["title"].replace("`", "")))
            if t["columns"]:
                out.append(table_node(t))
            if "notes" in self.options:
                for line in t["notes"]:
                    out.append(nodes.paragraph(text=_text(line), classes=["bench-note"]))
        if wanted and not tables:
            out.append(nodes.paragraph(text=f"(No table {' '.join(wanted)} in {script}.json.)"))
        return out


def setup(app: Any) -> dict[str, Any]:
    app.add_directive("bench-tables", BenchTables)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
