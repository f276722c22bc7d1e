"""``robotrack batch``: a whole campaign from a manifest (or a folder) to report.html.

Parses the options, reads the runs (:func:`robotrack.batch.load_runs`, so that a bad manifest
is reported line by line before anything runs), calls :func:`robotrack.batch.run_batch` with a
progress display on stderr, and prints what failed and where the report is.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import click

from ..batch import EXECUTORS, ManifestError, load_runs, run_batch
from ..config import load_config
from ..fitting import parse_mu_k
from ._options import figure_format_option


def _clock(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class _Progress:
    """Counts, a bar and an ETA on stderr (rewritten in place on a terminal, one line per run
    otherwise); ``-q`` shows nothing, ``-v`` one line per run with its time and memory."""

    def __init__(self, total: int, *, verbosity: int, stream: TextIO | None = None) -> None:
        self.total = total
        self.verbosity = verbosity
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.t0 = time.monotonic()
        self.n_new = 0
        self.counts = {"ok": 0, "error": 0, "skipped": 0}
        self.pending_newline = False

    def __call__(self, result: dict[str, Any], done: int, total: int) -> None:
        if result.get("skipped"):
            self.counts["skipped"] += 1
        else:
            self.n_new += 1
            self.counts[result["status"]] += 1
        if self.verbosity < 0:
            return
        left = total - done
        rate = (time.monotonic() - self.t0) / self.n_new if self.n_new else None
        eta = "--:--" if rate is None else _clock(rate * left)
        counts = (
            f"ok {self.counts['ok']}  failed {self.counts['error']}  "
            f"reused {self.counts['skipped']}"
        )
        head = f"[{done}/{total}] {100 * done // max(total, 1):3d}%"
        tail = f"elapsed {_clock(time.monotonic() - self.t0)}  ETA {eta}"
        if result["status"] == "error" and not result.get("skipped"):
            self._line(f"{head} FAILED {result['run_id']}: {result['error']}")
        elif self.verbosity > 0 or (not self.tty and not result.get("skipped")):
            extra = ""
            if self.verbosity > 0 and not result.get("skipped"):
                extra = f" ({result['elapsed_s']:.1f} s, peak {result['peak_rss_mb']:.0f} MB)"
            word = "reused" if result.get("skipped") else "done"
            self._line(f"{head} {word} {result['run_id']}{extra}  {counts}  {tail}")
        if self.tty and self.verbosity == 0:
            width = 24
            fill = width * done // max(total, 1)
            bar = "#" * fill + "-" * (width - fill)
            self.stream.write(f"\r[{bar}] {done}/{total}  {counts}  {tail}\x1b[K")
            self.stream.flush()
            self.pending_newline = True

    def _line(self, text: str) -> None:
        if self.pending_newline:
            self.stream.write("\r\x1b[K")
            self.pending_newline = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.pending_newline:
            self.stream.write("\n")
            self.stream.flush()
            self.pending_newline = False


@click.command(
    "batch",
    help="Run a whole campaign: track the back-lit runs, measure grains in the laser runs, fit "
    "the force model, aggregate trials, draw the paper's figures and write report.html.\n\n"
    "MANIFEST_OR_DIR is a manifest CSV (path, kind, h_b_cm, f_Hz, B_mT, trial, plane_mm and "
    "optionally fps, px_per_mm, roi_mm, reference) or a folder whose file names follow the "
    "config's batch.filename_pattern. Completed runs are reused unless --force; the exit "
    "status is 1 when any run failed (everything else is still written), 2 on a bad manifest.",
)
@click.argument("source", metavar="MANIFEST_OR_DIR", type=click.Path(path_type=Path))
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder.",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Worker processes (default: all cores).",
)
@click.option(
    "--executor",
    type=click.Choice(EXECUTORS),
    default=None,
    help="Run in a process pool (default), serially, or on a Dask cluster.",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    default=None,
    help="Dask scheduler address (tcp://host:8786); implies --executor dask.",
)
@click.option("--force", is_flag=True, help="Redo runs even when their outputs are complete.")
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Config file (TOML) overriding the defaults.",
)
@click.option("-q", "--quiet", is_flag=True, help="Only errors and where the report is.")
@click.option("-v", "--verbose", is_flag=True, help="One line per run with its time and memory.")
@click.option(
    "--mu-k",
    "mu_k",
    metavar="VALUE|onset",
    default=None,
    help="Substrate friction for the fit: a number, or 'onset' to infer it from each B sweep "
    "(default: the config's model.mu_k).",
)
@click.option("--no-figures", is_flag=True, help="Skip all figures (tables and report only).")
@figure_format_option()
def command(
    source: Path,
    out_dir: Path,
    jobs: int | None,
    executor: str | None,
    scheduler: str | None,
    force: bool,
    config_path: Path | None,
    quiet: bool,
    verbose: bool,
    mu_k: str | None,
    no_figures: bool,
    figure_format: tuple[str, ...],
) -> None:
    config = load_config(config_path)
    mu_k = parse_mu_k(mu_k)  # a bad value is an error before any work starts
    if executor is None:
        executor = "dask" if scheduler else "process"
    if scheduler and executor != "dask":
        raise click.UsageError("--scheduler needs --executor dask")
    try:
        runs = load_runs(source, config=config)
    except ManifestError as exc:
        click.echo(
            f"robotrack: error: {exc.path or source}: {len(exc.problems)} problem(s):", err=True
        )
        for problem in exc.problems:
            click.echo(f"  {problem}", err=True)
        raise SystemExit(2) from None
    verbosity = -1 if quiet else (1 if verbose else 0)
    progress = _Progress(len(runs), verbosity=verbosity)

    def log(text: str) -> None:
        if verbosity > 0:
            progress._line(text)

    if verbosity >= 0:
        if executor == "serial":
            how = "serial"
        elif scheduler:
            how = f"dask scheduler {scheduler}"
        else:
            how = f"{executor}, {jobs or os.cpu_count()} workers"
        click.echo(
            f"robotrack batch: {len(runs)} runs from {source} -> {out_dir} ({how})", err=True
        )

    def _terminated(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # clean up like Ctrl-C: stop the workers, exit 130

    try:
        previous = signal.signal(signal.SIGTERM, _terminated)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    try:
        result = run_batch(
            runs,
            out_dir,
            config=config,
            executor=executor,
            jobs=jobs,
            scheduler=scheduler,
            force=force,
            figures=not no_figures,
            figure_format=figure_format or ("png",),
            progress=progress,
            log=log,
            manifest=source,
            mu_k=mu_k,
        )
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        progress.close()
    if result.n_error:
        click.echo(f"robotrack: {result.n_error} of {len(runs)} runs failed:", err=True)
        failed = result.summary[result.summary["status"] == "error"]
        for _, row in failed.iterrows():
            click.echo(f"  {row['run_id']} ({row['path']}): {row['error']}", err=True)
    if result.fit_error:
        click.echo(f"robotrack: the fit failed: {result.fit_error}", err=True)
    if verbosity >= 0:
        click.echo(
            f"{result.n_ok} ok, {result.n_error} failed, {result.n_skipped} reused; "
            f"tables in {out_dir}",
            err=True,
        )
    click.echo(f"report: {Path(result.report).resolve() if result.report else '(none)'}")
    if result.failed:
        raise SystemExit(1)
