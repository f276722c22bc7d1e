"""The house rules, as tests: sizes of files and functions, and the intended layering.

* no source file over 1200 lines, no function over 150 lines of code, no file of the
  command-line package over 250 lines (it holds only click code);
* readers never import the stages; the stages never import the command line or the batch,
  and import the report writers only in their results' ``save`` (and the helpers it calls);
  the model never imports OpenCV; the stages' computing modules do not write files: only the
  readers' and writers' modules, the report writers, the plots' writer and the results'
  ``save`` (the modules named below) touch the disk.
"""

from __future__ import annotations

import ast
import io
import tokenize
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "src" / "robotrack"
STAGES = ("backlit", "grains", "flow", "model", "fitting")


def _modules() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py") if "__pycache__" not in p.parts)


def _name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Absolute names of the robotrack modules (and cv2) a module imports, anywhere in it."""
    tree = ast.parse(path.read_text())
    here = _name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def _code_lines(lines: list[str], node: ast.AST) -> int:
    """Lines of a function holding code: no blank, comment or docstring lines."""
    body = getattr(node, "body", [])
    doc: set[int] = set()
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        if isinstance(body[0].value.value, str):
            doc = set(range(body[0].lineno, body[0].end_lineno + 1))
    text = "\n".join(lines[node.lineno - 1 : node.end_lineno])
    code: set[int] = set()
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
            tokenize.ENDMARKER}  # fmt: skip
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type not in skip:
            code.update(range(tok.start[0] + node.lineno - 1, tok.end[0] + node.lineno))
    return len(code - doc)


def _in(name: str, packages: tuple[str, ...]) -> bool:
    return any(name == f"robotrack.{p}" or name.startswith(f"robotrack.{p}.") for p in packages)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_sizes(path):
    lines = path.read_text().splitlines()
    limit = 250 if path.parent.name == "cli" else 1200
    assert len(lines) <= limit, f"{len(lines)} lines"
    tree = ast.parse("\n".join(lines))
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            n = _code_lines(lines, node)
            assert n <= 150, f"{node.name} (line {node.lineno}): {n} lines of code"


def test_layering():
    problems = []
    for path in _modules():
        name, imported = _name(path), _imports(path)
        robot = {m for m in imported if m.startswith("robotrack")}
        if _in(name, ("readers",)):
            bad = {m for m in robot if _in(m, (*STAGES, "batch", "cli", "plots", "synth"))}
            problems += [f"{name} (a reader) imports {m}" for m in bad]
        if _in(name, STAGES):
            bad = {m for m in robot if _in(m, ("cli", "batch"))}
            problems += [f"{name} (a stage) imports {m}" for m in bad]
            if not any(name == d or name.startswith(d + ".") for d in DISK):
                problems += [f"{name} (a stage) imports robotrack.report ({m}) outside save()"
                             for m in _report_imports_outside_save(path)]  # fmt: skip
        if _in(name, ("model", "fitting")) and any(m.split(".")[0] == "cv2" for m in imported):
            problems.append(f"{name} (the model) imports cv2")
    assert not problems, "\n".join(sorted(problems))


#: Modules that may touch the disk: readers and writers of recordings, the report writers,
#: the figure writer, the results' ``save`` and the temporary spools of per-grain tables.
DISK = (
    "robotrack.readers",
    "robotrack.writers",
    "robotrack.report",
    "robotrack.plots._save",
    "robotrack.htmlreport",
    "robotrack.config",
    "robotrack.cli",
    "robotrack.batch",
    "robotrack.synth",
    "robotrack.backlit.overlay",  # the overlay video's writer (TrackResult.write_overlay_video)
    "robotrack.grains._detections",  # the temporary spool of the per-grain table
    "robotrack.flow._spool",  # the same for the flow's tracks
)
#: Calls that write (or create) files.
WRITES = {"savefig", "to_csv", "write_text", "write_bytes", "imwrite", "mkdir", "makedirs",
          "rename", "unlink", "rmtree", "VideoWriter", "save", "savez",
          "tofile", "copyfile", "copy2", "copyfileobj", "mkstemp", "NamedTemporaryFile"}  # fmt: skip


def _writes_outside_save(path: Path) -> list[str]:
    """Write calls in a module outside functions named ``save``/``_save*``/``write*``."""
    tree = ast.parse(path.read_text())
    found = []

    def visit(node, allowed):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            allowed = allowed or _saving(node.name)
        if isinstance(node, ast.Call) and not allowed:
            f = node.func
            callee = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if callee in WRITES or (callee == "open" and _opens_for_writing(node)):
                found.append(f"{_name(path)}:{node.lineno} {callee}()")
        for child in ast.iter_child_nodes(node):
            visit(child, allowed)

    visit(tree, False)
    return found


def _saving(name: str) -> bool:
    """A function allowed to write: a result's ``save`` and the helpers it calls."""
    return name == "save" or name.startswith(("_save", "write", "_write"))


def _report_imports_outside_save(path: Path) -> list[str]:
    """robotrack.report imports of a module that are not inside a save-family function."""
    found = []

    def visit(node, allowed):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            allowed = allowed or _saving(node.name)
        if isinstance(node, ast.ImportFrom) and not allowed:
            mod = node.module or ""
            names = [a.name for a in node.names]
            if (
                mod.endswith("report")
                or mod.startswith(("report", "robotrack.report"))
                or (node.level and mod == "" and "report" in names)
            ):
                found.append(f"line {node.lineno}")
        for child in ast.iter_child_nodes(node):
            visit(child, allowed)

    visit(ast.parse(path.read_text()), False)
    return found


def _opens_for_writing(call: ast.Call) -> bool:
    modes = [a for a in call.args[1:2]] + [k.value for k in call.keywords if k.arg == "mode"]
    return any(isinstance(m, ast.Constant) and set(str(m.value)) & set("wax+") for m in modes)


def test_only_the_writers_touch_the_disk():
    problems = []
    for path in _modules():
        name = _name(path)
        if any(name == d or name.startswith(d + ".") for d in DISK):
            continue
        problems += _writes_outside_save(path)
    assert not problems, "\n".join(problems)
