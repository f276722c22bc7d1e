"""A batch's tasks: one picklable task per run, its parameters hash, and which runs are done.

:func:`make_tasks` turns each :class:`~robotrack.batch.manifest.Run` into a task for
:func:`~robotrack.batch.executors.execute_run` (the run, its folder, its stage runner, the
config, and :func:`params_hash` of everything that affects its outputs). :func:`plan` splits
the tasks into those to run and those already complete: a run is complete when its
``done.json`` marker (written last, :data:`DONE_MARKER`) exists, lists outputs that all exist,
and holds the current input checksums and parameters hash. That is how a batch resumes.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

from .. import __version__
from ..report import checksum, read_json
from .manifest import Run
from .runners import DEFAULT_RUNNERS

__all__ = ["DONE_MARKER", "ERROR_MARKER", "make_tasks", "params_hash", "plan"]

#: Written last into a run's folder when it succeeded: inputs, parameters hash, summary row.
DONE_MARKER = "done.json"
#: Written into a run's folder when it failed: the reason and the traceback.
ERROR_MARKER = "error.json"


def _run_parameters(
    run: Run, config: Mapping[str, Any], figures: bool, figure_format: tuple[str, ...] = ("png",)
) -> dict[str, Any]:
    """Everything that affects a run's outputs (hashed by :func:`params_hash`; the figure
    formats only when not the default PNG, so that runs done before they existed resume)."""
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
    if figures and tuple(figure_format) != ("png",):
        params["figure_format"] = list(figure_format)
    return params


def params_hash(params: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of a run's parameters (everything that affects its outputs)."""
    text = json.dumps(params, sort_keys=True, default=str, separators=(",", ":"))
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def _inputs(run: Run) -> list[str]:
    """The files a run reads (checksummed in its done marker)."""
    return [run.path] + ([run.reference] if run.reference else [])


def make_tasks(
    runs: Sequence[Run],
    out_dir: str | os.PathLike,
    *,
    config: Mapping[str, Any],
    figures: bool = True,
    runners: Mapping[str, Callable[..., Any]] | None = None,
    threads: int | None = None,
    figure_format: tuple[str, ...] = ("png",),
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
        ``{"backlit": ..., "laser": ...}``: stage functions replacing those of
        :data:`~robotrack.batch.runners.DEFAULT_RUNNERS` (see that module for their signature).
    threads : int, optional
        Threads each worker's OpenCV may use (``None``: leave as is).
    figure_format : tuple of str
        Formats of the runs' figures (``"png"``, ``"pdf"``, ``"svg"``).
    """
    names = dict(DEFAULT_RUNNERS)
    names.update(runners or {})
    for kind, runner in names.items():
        if not callable(runner):
            raise TypeError(f"the {kind} runner must be a callable, got {runner!r}")
    out = Path(out_dir)
    tasks = []
    for run in runs:
        params = _run_parameters(run, config, figures, figure_format)
        tasks.append(
            {
                "run": asdict(run),
                "run_dir": os.fspath(out / "runs" / run.run_id),
                "runner": names[run.kind],
                "config": dict(config),
                "figures": bool(figures),
                "figure_format": tuple(figure_format),
                "params": params,
                "params_hash": params_hash(params),
                "threads": threads,
            }
        )
    return tasks


def _complete(task: Mapping[str, Any]) -> dict[str, Any] | None:
    """The done marker if the run's outputs are complete and still valid, else None."""
    run_dir = Path(task["run_dir"])
    marker = run_dir / DONE_MARKER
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
    """``Run(**...)`` keywords from a task's ``run`` dict (roi_mm back to a tuple)."""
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
