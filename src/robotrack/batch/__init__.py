"""A whole campaign: manifest -> per-run stage outputs -> aggregated tables, figures, report.

The pieces live in modules of their own, so that each can be read and tested alone:

* :mod:`~robotrack.batch.manifest`: :func:`read_manifest`, :func:`scan_directory` and
  :func:`load_runs` turn a manifest CSV or a folder of recordings (named after the config's
  ``batch.filename_pattern``) into a list of :class:`Run`, reporting *every* problem at once
  with its line number (:class:`ManifestError`); :func:`run_id_for` names the runs.
* :mod:`~robotrack.batch.tasks`: :func:`make_tasks` (one picklable task per run, with
  :func:`params_hash`) and :func:`plan`, which finds the runs already complete (their
  ``done.json`` marker, written last, holds the same input checksums and parameters hash).
* :mod:`~robotrack.batch.runners`: :data:`DEFAULT_RUNNERS`, the stage each kind of run goes
  through (tracking for back-lit runs, grains for laser runs, the fit), called as functions.
* :mod:`~robotrack.batch.executors`: :func:`execute_run` runs one recording in a worker and
  never raises (a failure becomes ``status="error"`` with the reason); :func:`execute` runs
  the tasks serially, in a process pool or on a Dask cluster.
* :mod:`~robotrack.batch.aggregate`: :func:`summary_table`, :func:`aggregate_conditions` and
  :func:`aggregate_planes`, pure functions over the results.
* :mod:`~robotrack.batch.figures`: the campaign's figures.
* :mod:`~robotrack.batch.campaign`: :func:`run_batch` ties it together and writes
  ``summary.csv``, ``conditions.csv``, ``planes.csv``, ``fit/``, ``figures/``, ``report.html``
  and ``run.json`` in the output folder, returning a :class:`BatchResult`.

Every file is written atomically (temporary file, then rename) through :mod:`robotrack.report`,
so an interrupted batch leaves no half-written table, and re-running it resumes.
"""

from __future__ import annotations

from .aggregate import (
    CONDITION_COLUMNS,
    CONDITION_METRICS,
    PLANES_COLUMNS,
    SUMMARY_COLUMNS,
    TRACK_METRICS,
    aggregate_conditions,
    aggregate_planes,
    summary_table,
)
from .campaign import BatchResult, run_batch
from .executors import EXECUTORS, execute, execute_run
from .manifest import (
    KINDS,
    MANIFEST_COLUMNS,
    REQUIRED_COLUMNS,
    ManifestError,
    Run,
    load_runs,
    read_manifest,
    run_id_for,
    scan_directory,
)
from .runners import DEFAULT_RUNNERS
from .tasks import make_tasks, params_hash, plan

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
