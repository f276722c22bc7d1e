"""The campaign's tables, from the runs' results: pure functions, no disk.

:func:`summary_table` gives ``summary.csv`` (one row per run, in manifest order, with the stage
metrics), :func:`aggregate_conditions` ``conditions.csv`` (back-lit runs, mean and sample std
over trials per condition) and :func:`aggregate_planes` ``planes.csv`` (laser runs, per
condition and laser plane). Their columns are fixed (:data:`SUMMARY_COLUMNS`,
:data:`CONDITION_COLUMNS`, :data:`PLANES_COLUMNS`) and kept when a table is empty; a manifest
cell left blank (``plane_mm``) stays empty, never 0.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from ..backlit.kinematics import METRICS
from .manifest import Run

__all__ = [
    "CONDITION_COLUMNS",
    "CONDITION_METRICS",
    "PLANES_COLUMNS",
    "SUMMARY_COLUMNS",
    "TRACK_METRICS",
    "aggregate_conditions",
    "aggregate_planes",
    "summary_table",
]

#: Track summary metrics carried into ``summary.csv`` (``f_Hz`` renamed ``f_measured_Hz``).
TRACK_METRICS = tuple("f_measured_Hz" if m == "f_Hz" else m for m in METRICS)
_RUN_COLUMNS = ("n_frames", "n_tracked", "fps", "px_per_mm")
_GRAINS_COLUMNS = ("phi_over_phi_o_mean", "area_fraction_mean")
#: ``summary.csv``: one row per manifest row, in manifest order.
SUMMARY_COLUMNS = (
    ("run_id", "path", "kind", "h_b_cm", "f_Hz", "B_mT", "trial", "plane_mm", "status", "error")
    + _RUN_COLUMNS
    + TRACK_METRICS
    + tuple(f"{m}_err" for m in TRACK_METRICS)
    + _GRAINS_COLUMNS
)
#: Metrics averaged over trials in ``conditions.csv``.
CONDITION_METRICS = (
    "A_r_mm",
    "A_b_mm",
    "v_phi_mm_s",
    "U_r_mm_s",
    "f_measured_Hz",
    "wavelength_mm",
    "length_mm",
)
#: ``conditions.csv``: back-lit runs, mean and sample std over trials per (h_b, f, B).
CONDITION_COLUMNS = ("h_b_cm", "f_Hz", "B_mT", "n_trials", "n_failed") + tuple(
    f"{m}_{s}" for m in CONDITION_METRICS for s in ("mean", "std")
)
#: ``planes.csv``: laser runs, mean and sample std over trials per (h_b, f, B, plane).
PLANES_COLUMNS = (
    "h_b_cm",
    "f_Hz",
    "B_mT",
    "plane_mm",
    "n_trials",
    "n_failed",
    "phi_over_phi_o_mean",
    "phi_over_phi_o_std",
    "area_fraction_mean",
    "area_fraction_std",
)


def summary_table(runs: Sequence[Run], results: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    """``summary.csv``: one row per run, in manifest order, with :data:`SUMMARY_COLUMNS`.

    Parameters
    ----------
    runs : sequence of Run
    results : mapping
        ``run_id`` -> result of :func:`~robotrack.batch.executors.execute_run` (missing: the
        run did not finish).

    Returns
    -------
    pandas.DataFrame
        Conditions (``plane_mm`` empty where the manifest left it blank), status (ok |
        error), error, and the stage metrics: the track summary
        (its ``f_Hz`` as ``f_measured_Hz``) for back-lit runs, ``phi_over_phi_o_mean`` and
        ``area_fraction_mean`` for laser runs.
    """
    records = []
    for run in runs:
        res = results.get(run.run_id)
        rec: dict[str, Any] = {
            "run_id": run.run_id,
            "path": run.display_path,
            "kind": run.kind,
            "h_b_cm": run.h_b_cm,
            "f_Hz": run.f_Hz,
            "B_mT": run.B_mT,
            "trial": run.trial,
            "plane_mm": run.plane_mm,
            "status": "error" if res is None else res["status"],
            "error": "not run (interrupted)" if res is None else (res.get("error") or ""),
        }
        row = dict(res.get("row") or {}) if res is not None else {}
        if "f_Hz" in row:
            row["f_measured_Hz"] = row.pop("f_Hz")
        if "f_Hz_err" in row:
            row["f_measured_Hz_err"] = row.pop("f_Hz_err")
        for col in SUMMARY_COLUMNS[10:]:
            value = row.get(col)
            rec[col] = np.nan if value is None else value
        records.append(rec)
    df = pd.DataFrame.from_records(records, columns=list(SUMMARY_COLUMNS))
    for col in SUMMARY_COLUMNS[10:]:
        df[col] = pd.to_numeric(df[col], errors="coerce").astype("float64")
    df["trial"] = df["trial"].astype("int64")
    df["plane_mm"] = df["plane_mm"].astype("float64")  # a blank (None) cell: NaN, written empty
    return df


def _agg(
    summary: pd.DataFrame,
    kind: str,
    keys: list[str],
    metrics: Sequence[str],
    columns: Sequence[str],
) -> pd.DataFrame:
    """Mean and sample std of ``metrics`` over the ok runs of ``kind``, per ``keys`` group."""
    rows = summary[summary["kind"] == kind]
    if rows.empty:
        return pd.DataFrame(columns=list(columns))
    out = []
    for key, group in rows.groupby(keys, sort=True, dropna=False):  # a blank key is a group
        ok = group[group["status"] == "ok"]
        rec = dict(zip(keys, key if isinstance(key, tuple) else (key,)))
        rec["n_trials"] = int(len(ok))
        rec["n_failed"] = int(len(group) - len(ok))
        for m in metrics:
            values = pd.to_numeric(ok[m], errors="coerce").dropna()
            rec[f"{m}_mean"] = float(values.mean()) if len(values) else np.nan
            rec[f"{m}_std"] = float(values.std(ddof=1)) if len(values) > 1 else np.nan
        out.append(rec)
    return pd.DataFrame.from_records(out, columns=list(columns))


def aggregate_conditions(summary: pd.DataFrame) -> pd.DataFrame:
    """``conditions.csv``: back-lit runs averaged over trials for each (h_b, f, B).

    Returns
    -------
    pandas.DataFrame
        :data:`CONDITION_COLUMNS`: the condition, ``n_trials`` (ok runs), ``n_failed``, and
        ``<metric>_mean`` / ``<metric>_std`` (sample standard deviation over trials, empty
        with fewer than two) for each of :data:`CONDITION_METRICS` (units as in the name).
    """
    return _agg(
        summary, "backlit", ["h_b_cm", "f_Hz", "B_mT"], CONDITION_METRICS, CONDITION_COLUMNS
    )


def aggregate_planes(summary: pd.DataFrame) -> pd.DataFrame:
    """``planes.csv``: laser runs averaged over trials for each (h_b, f, B, plane_mm).

    Returns
    -------
    pandas.DataFrame
        :data:`PLANES_COLUMNS`: the mean over trials of each run's mean φ/φ_o and area
        fraction (dimensionless), with the sample standard deviation over trials; runs whose
        ``plane_mm`` is blank form their own group, with ``plane_mm`` empty (sorted last).
    """
    df = _agg(
        summary.rename(
            columns={
                "phi_over_phi_o_mean": "phi_over_phi_o",
                "area_fraction_mean": "area_fraction",
            }
        ),
        "laser",
        ["h_b_cm", "f_Hz", "B_mT", "plane_mm"],
        ("phi_over_phi_o", "area_fraction"),
        PLANES_COLUMNS,
    )
    return df
