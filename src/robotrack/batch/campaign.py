"""A whole campaign: :func:`run_batch` from a manifest (or folder) to tables, figures and report.

It reads the runs (:mod:`~robotrack.batch.manifest`), plans which are already complete
(:mod:`~robotrack.batch.tasks`), runs the others (:mod:`~robotrack.batch.executors`), writes
``summary.csv``, ``conditions.csv`` and ``planes.csv`` (:mod:`~robotrack.batch.aggregate`),
fits the force model into ``fit/`` (:func:`robotrack.fitting.fit`), draws ``figures/``
(:mod:`~robotrack.batch.figures`), and writes ``report.html`` and ``run.json``, each file
atomically, and returns a :class:`BatchResult`.
"""

from __future__ import annotations

import inspect
import os
import shutil
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from ..config import resolve_config
from ..errors import RobotrackError
from ..plots._save import check_figure_formats
from ..report import write_csv, write_sidecar
from .aggregate import (
    CONDITION_COLUMNS,
    PLANES_COLUMNS,
    SUMMARY_COLUMNS,
    aggregate_conditions,
    aggregate_planes,
    summary_table,
)
from .executors import EXECUTORS, _cpu_count, _limit_threads, _reason, _restore, execute
from .manifest import Run, load_runs
from .runners import DEFAULT_RUNNERS
from .tasks import make_tasks, plan

__all__ = ["BatchResult", "run_batch"]

Progress = Callable[[dict[str, Any], int, int], None]


@dataclass(frozen=True)
class BatchResult:
    """What :func:`run_batch` did and the tables it wrote.

    Attributes
    ----------
    summary : pandas.DataFrame
        ``summary.csv``: one row per run, in manifest order
        (:data:`~robotrack.batch.aggregate.SUMMARY_COLUMNS`; units in the names).
    conditions : pandas.DataFrame
        ``conditions.csv``: back-lit runs, mean and sample std over trials per (h_b, f, B).
    planes : pandas.DataFrame
        ``planes.csv``: laser runs, mean and sample std over trials per (h_b, f, B, plane).
    n_ok, n_error, n_skipped : int
        Runs that succeeded (including reused ones), failed, and were reused as complete.
    report : pathlib.Path or None
        ``report.html``.
    fit_error : str
        Why the fit failed ("" when it ran or there was nothing to fit).
    figure_errors : list of str
        Campaign figures that could not be drawn, and why.
    results : dict
        ``run_id`` -> result of :func:`~robotrack.batch.executors.execute_run` (status,
        timings in s, peak memory in MB, worker pid, whether reused).

    Examples
    --------
    >>> import robotrack as rt
    >>> b = rt.run_batch("sample_videos/manifest.csv", "out/", jobs=2)  # doctest: +SKIP
    >>> b.n_ok, b.n_error, b.failed  # doctest: +SKIP
    (15, 0, False)
    >>> b.conditions[["h_b_cm", "f_Hz", "B_mT", "U_r_mm_s_mean"]]  # doctest: +SKIP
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


def run_batch(
    source: str | os.PathLike | Sequence[Run],
    out_dir: str | os.PathLike,
    *,
    jobs: int | None = None,
    executor: str = "process",
    scheduler: str | None = None,
    force: bool = False,
    figures: bool = True,
    mu_k: float | str | None = None,
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    pattern: str | None = None,
    progress: Progress | None = None,
    log: Callable[[str], None] | None = None,
    client: Any = None,
    runners: Mapping[str, Callable[..., Any]] | None = None,
    manifest: str | os.PathLike | None = None,
    figure_format: str | Sequence[str] = ("png",),
) -> BatchResult:
    """Run a campaign and write every table, figure and the report (``robotrack batch``).

    Parameters
    ----------
    source : path-like or sequence of Run
        A manifest CSV (columns path, kind, h_b_cm, f_Hz, B_mT, trial and optionally
        plane_mm, fps, px_per_mm, roi_mm, reference), a folder whose file names follow
        ``pattern`` (see :func:`~robotrack.batch.manifest.scan_directory`), or runs already
        read by :func:`~robotrack.batch.manifest.load_runs`.
    out_dir : path-like
        Output folder: ``runs/<run_id>/``, ``summary.csv``, ``conditions.csv``,
        ``planes.csv``, ``fit/``, ``figures/``, ``report.html``, ``run.json``.
    jobs : int, optional
        Worker processes (default: the available cores); for Dask without ``scheduler`` or
        ``client``, the workers of a local cluster.
    executor : {"process", "serial", "dask"}
        A pool of worker processes, this process, or a Dask cluster.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``).
    force : bool
        Redo runs even when their outputs are complete (otherwise they are reused).
    figures : bool
        Draw the stages' and the campaign's figures.
    mu_k : float, "onset" or None
        Substrate friction for the fit (dimensionless; see :func:`robotrack.fitting.fit`);
        None: the config's ``model.mu_k``.
    config : path-like, mapping or None
        A TOML file, a loaded configuration, or the default.
    pattern : str, optional
        Filename pattern (``hb{h_b_cm}cm_f{f_Hz}Hz_B{B_mT}mT_t{trial}.cine``); default the
        config's ``batch.filename_pattern``.
    progress : callable, optional
        Called as ``progress(result, n_done, n_total)`` after each run (reused ones first).
    log : callable, optional
        Receives one-line messages about the aggregate steps and the fit's warnings.
    client : distributed.Client, optional
        An existing Dask client (instead of ``scheduler``).
    runners : mapping, optional
        Stage functions replacing those of :data:`~robotrack.batch.runners.DEFAULT_RUNNERS`
        (``backlit``, ``laser``, ``fit``).
    manifest : path-like, optional
        Where runs given as a sequence came from, recorded in ``run.json``.
    figure_format : str or sequence of str
        Formats of every figure, the runs' and the campaign's (``"png"``, ``"pdf"``,
        ``"svg"``); the report shows PNGs, which are always drawn for it.

    Returns
    -------
    BatchResult

    Raises
    ------
    ManifestError
        Every problem of the manifest or folder, before anything runs.
    RobotrackError
        A bad ``config``, ``mu_k``, ``executor`` or ``jobs``, or an unreachable scheduler.

    Examples
    --------
    >>> import robotrack as rt
    >>> b = rt.run_batch("sample_videos/manifest.csv", "campaign/", jobs=2)  # doctest: +SKIP
    >>> b.summary[["run_id", "status", "A_r_mm", "U_r_mm_s"]]  # doctest: +SKIP
    >>> b.report  # doctest: +SKIP
    PosixPath('campaign/report.html')
    """
    from ..fitting import parse_mu_k

    t0 = time.perf_counter()
    cfg = resolve_config(config)
    mu_k = parse_mu_k(mu_k)
    _check_execution(executor, jobs, scheduler)
    formats = check_figure_formats(figure_format)
    if isinstance(source, str | os.PathLike):
        runs = load_runs(source, config=cfg, pattern=pattern)
        manifest = source
    else:
        runs = list(source)
    out = Path(out_dir)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    jobs = jobs or _cpu_count()
    names = {**DEFAULT_RUNNERS, **(runners or {})}
    threads = max(1, _cpu_count() // jobs) if executor == "process" else None
    tasks = make_tasks(runs, out, config=cfg, figures=figures, runners=names, threads=threads,
                       figure_format=formats)  # fmt: skip
    todo, skipped = plan(tasks, force=force)
    results = _run_tasks(todo, skipped, len(tasks), executor, jobs, scheduler, client, threads,
                         progress)  # fmt: skip

    summary = summary_table(runs, results)
    write_csv(summary, out / "summary.csv", columns=SUMMARY_COLUMNS)
    conditions = aggregate_conditions(summary)
    write_csv(conditions, out / "conditions.csv", columns=CONDITION_COLUMNS)
    planes = aggregate_planes(summary)
    write_csv(planes, out / "planes.csv", columns=PLANES_COLUMNS)
    _log(log, "fitting the force model ...")
    fit_error, fit_ran = _fit(summary, out, cfg, figures, names["fit"], log, mu_k, formats)
    if fit_error:
        _log(log, f"fit failed: {fit_error}")
    figure_errors: list[str] = []
    fig_files: list[str] = []
    if figures:
        from .figures import campaign_figures

        _log(log, "drawing the campaign figures ...")
        fig_files, figure_errors = campaign_figures(
            summary, conditions, out, fit_ran=fit_ran, formats=formats
        )
        for err in figure_errors:
            _log(log, f"figure not drawn: {err}")
    n_error = int((summary["status"] == "error").sum())
    n_ok = int((summary["status"] == "ok").sum())
    parameters = {
        "source": None if manifest is None else os.fspath(Path(manifest).resolve()),
        "executor": executor,
        "jobs": jobs,
        "scheduler": scheduler,
        "force": force,
        "figures": figures,
        "figure_format": list(formats),
        "mu_k": mu_k,
        "config": cfg,
    }
    counts = {"n_runs": len(tasks), "n_ok": n_ok, "n_error": n_error, "n_skipped": len(skipped)}
    _write_sidecar(out, parameters, manifest, results, counts, fit_error, time.perf_counter() - t0)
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
        source=None if manifest is None else os.fspath(manifest),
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


def _check_execution(executor: str, jobs: int | None, scheduler: str | None) -> None:
    """The executor, the number of workers and the scheduler, checked before anything runs."""
    if executor not in EXECUTORS:
        raise RobotrackError(f"unknown executor {executor!r} (one of {', '.join(EXECUTORS)})")
    if scheduler and executor != "dask":
        raise RobotrackError("a Dask scheduler needs executor='dask'")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise RobotrackError(f"jobs must be a whole number >= 1, got {jobs!r}")


def _run_tasks(
    todo: list[dict[str, Any]],
    skipped: Iterable[dict[str, Any]],
    total: int,
    executor: str,
    jobs: int,
    scheduler: str | None,
    client: Any,
    threads: int | None,
    progress: Progress | None,
) -> dict[str, dict[str, Any]]:
    """Report the reused runs, run the others; every run's result by run id."""
    results: dict[str, dict[str, Any]] = {}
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
    return results


def _fit(
    summary: pd.DataFrame,
    out: Path,
    config: Mapping[str, Any],
    figures: bool,
    runner: Callable[..., Any],
    log: Callable[[str], None] | None = None,
    mu_k: float | str | None = None,
    formats: tuple[str, ...] = ("png",),
) -> tuple[str, bool]:
    """Run the fit on the ok back-lit rows into ``out/fit``; returns (error, ran)."""
    rows = summary[(summary["kind"] == "backlit") & (summary["status"] == "ok")]
    fit_dir = out / "fit"
    if rows.empty:
        return "", False
    try:
        if fit_dir.exists():
            shutil.rmtree(fit_dir)
        kwargs: dict[str, Any] = {"config": config, "figures": figures}
        if mu_k is not None:
            kwargs["mu_k"] = mu_k
        if formats != ("png",):
            kwargs["figure_format"] = formats
        if "warn" in inspect.signature(runner).parameters:
            kwargs["warn"] = (lambda msg: log(f"fit: {msg}")) if log is not None else _ignore
        runner(rows.reset_index(drop=True), fit_dir, **kwargs)
    except Exception as exc:  # the tables and report are still written
        return _reason(exc), False
    return "", True


def _write_sidecar(
    out: Path,
    parameters: Mapping[str, Any],
    manifest: str | os.PathLike | None,
    results: Mapping[str, Mapping[str, Any]],
    counts: Mapping[str, int],
    fit_error: str,
    elapsed_s: float,
) -> None:
    """The batch's ``run.json``: parameters, the manifest's checksum, counts, per-run times."""
    write_sidecar(
        out / "run.json",
        command="batch",
        parameters=parameters,
        inputs=[manifest] if manifest is not None and Path(manifest).is_file() else [],
        results={
            **counts,
            "fit_error": fit_error,
            "elapsed_s": elapsed_s,
            "runs": {
                rid: {k: r.get(k) for k in ("status", "elapsed_s", "peak_rss_mb", "skipped")}
                for rid, r in sorted(results.items())
            },
        },
    )


def _ignore(_: str) -> None:
    pass


def _log(log: Callable[[str], None] | None, text: str) -> None:
    if log is not None:
        log(text)
