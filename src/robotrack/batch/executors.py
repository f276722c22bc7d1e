"""Running a batch's tasks: one run in a worker, and the serial, process-pool and Dask executors.

:func:`execute_run` runs one recording through its stage runner in a worker; it never raises
for a bad recording (a failure becomes ``status="error"`` with the reason, and an
``error.json`` in the run's folder). :func:`execute` runs the tasks serially, in a pool of
worker processes (a worker that dies is retried once), or on a Dask cluster, and yields the
results as they finish.
"""

from __future__ import annotations

import gc
import inspect
import math
import os
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import __version__
from ..errors import RobotrackError
from ..report import checksum, write_json
from .manifest import Run
from .tasks import DONE_MARKER, ERROR_MARKER, _inputs, _run_kwargs

__all__ = ["EXECUTORS", "execute", "execute_run"]

#: Ways of running the tasks.
EXECUTORS = ("serial", "process", "dask")


def _accepts(func: Callable[..., Any], name: str) -> bool:
    """Whether ``func`` takes the keyword ``name`` (explicitly or through ``**options``)."""
    try:
        params = inspect.signature(func).parameters
    except (TypeError, ValueError):
        return False
    return name in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def _plain(value: Any) -> Any:
    """A JSON-ready scalar: numpy scalars as Python ones, NaN/NaT/NA as None."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is pd.NaT or (not isinstance(value, str | int | float | bool) and pd.isna(value)):
        return None
    return value


def _row_dict(row: Any) -> dict[str, Any]:
    """A stage's summary row (dict, Series or one-row DataFrame) as a plain dict."""
    if row is None:
        return {}
    if isinstance(row, pd.DataFrame):
        row = row.iloc[0].to_dict() if len(row) else {}
    elif isinstance(row, pd.Series):
        row = row.to_dict()
    return {str(k): _plain(v) for k, v in dict(row).items()}


def _reason(exc: BaseException) -> str:
    """Why a run failed, on one line (a RobotrackError's message, else the type too)."""
    if isinstance(exc, RobotrackError):
        text = str(exc)
    else:
        text = f"{exc.__class__.__name__}: {exc}"
    return " ".join(text.split()) or exc.__class__.__name__


def _peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB."""
    try:
        import resource

        kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return kb / (1024.0 * 1024.0) if sys.platform == "darwin" else kb / 1024.0
    except (ImportError, OSError):  # pragma: no cover - not on Linux
        return float("nan")


def _call_runner(task: Mapping[str, Any], run: Run, run_dir: Path) -> Any:
    """Call the task's stage runner on the run (the keywords its kind takes); its row."""
    runner = task["runner"]
    cfg = task["config"]
    formats = tuple(task.get("figure_format") or ("png",))
    extra: dict[str, Any] = {}
    if formats != ("png",) and _accepts(runner, "figure_format"):
        extra["figure_format"] = formats
    if run.kind == "backlit":
        if _accepts(runner, "f_nominal"):
            extra["f_nominal"] = run.f_Hz
        return runner(
            run.path,
            run_dir,
            px_per_mm=run.px_per_mm,
            fps=run.fps,
            config=cfg,
            background=run.reference,
            figures=task["figures"],
            **extra,
        )
    px = run.px_per_mm if run.px_per_mm is not None else cfg["camera"].get("px_per_mm")
    return runner(
        run.path,
        run_dir,
        px_per_mm=px,
        roi=run.roi_mm,
        reference=run.reference,
        plane_mm=run.plane_mm,
        fps=run.fps,
        config=cfg,
        figures=task["figures"],
        **extra,
    )


def execute_run(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one recording through its stage; never raises for a bad recording.

    The run's folder is emptied first, the stage writes its outputs there, and ``done.json``
    (input checksums, parameters hash, the summary row) is written last, so a run cut off
    half-way is redone on the next batch.

    Parameters
    ----------
    task : mapping
        From :func:`~robotrack.batch.tasks.make_tasks`.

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
        row = _row_dict(_call_runner(task, run, run_dir))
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
            run_dir / DONE_MARKER,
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
                run_dir / ERROR_MARKER,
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
    """The result of a run whose worker died."""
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


def _limit_threads(threads: int | None) -> dict[str, str | None]:
    """Cap the BLAS/OpenMP threads of the workers about to start; the previous values."""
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
    """Undo :func:`_limit_threads`."""
    for var, value in saved.items():
        if value is None:
            os.environ.pop(var, None)
        else:
            os.environ[var] = value


def _execute_process(tasks: Sequence[dict[str, Any]], jobs: int) -> Iterator[dict[str, Any]]:
    """Run the tasks in ``jobs`` spawned worker processes; a run whose worker died is retried
    once in a fresh pool, then reported as crashed."""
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
    """Run the tasks on a Dask cluster: the given client, the scheduler at ``scheduler``, or a
    local cluster of ``jobs`` worker processes (closed afterwards)."""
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
        From :func:`~robotrack.batch.tasks.make_tasks`.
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
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)
