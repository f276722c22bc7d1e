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
    """The JSON a benchmark script wrote, or None when it has not been written."""
    path = VALIDATION / f"{script}.json"
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    return data if "tables" in data else _from_results(script, data)


def _from_results(script: str, data: dict[str, Any]) -> dict[str, Any]:
    """A file of the form ``{"results": {row: {column: value}}, "date", "machine"}`` (as
    ``bench_first_run.py`` writes) as one table, a row per key of ``results``."""
    results = data.get("results", {})
    columns: list[str] = []
    for row in results.values():
        columns += [c for c in row if c not in columns]
    rows = [[name] + [row.get(c) for c in columns] for name, row in results.items()]
    machine = data.get("machine", {})
    date = str(data.get("date", "?")).split("+")[0]
    return {
        "script": script,
        "argv": [],
        "mode": "",
        "date": date if date.endswith("Z") else date + "Z",
        "elapsed_s": 0.0,
        "commit": None,
        "machine": {"cpu": machine.get("platform", "?"), "cpu_count": machine.get("cpus")},
        "versions": {"python": machine.get("python")},
        "tables": [{"key": "results", "title": "", "columns": ["", *columns], "rows": rows,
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
        f"on {m.get('cpu', '?')}, {m.get('cores_available', '?')} of "
        f"{m.get('cpu_count', '?')} cores available",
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
