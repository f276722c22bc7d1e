"""``robotrack fit``: the force model fitted to a campaign's summary table.

``robotrack fit SUMMARY.csv --out DIR [--config FILE] [--mu-k VALUE|onset] [--no-figures]``

Writes ``DIR/fit.csv`` (one phi per bed depth), ``DIR/forces.csv`` (forces, Reynolds numbers and
model speed per run), ``DIR/mu_k.csv`` (with ``--mu-k onset``), ``DIR/figures/*.png`` and
``DIR/run.json``. :func:`run_fit` does the work and can be called from Python.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import click
import numpy as np
import pandas as pd

from .. import model
from ..config import resolve_config
from ..errors import RobotrackError
from ..report import write_csv, write_sidecar

__all__ = ["FORCES_INPUT_COLUMNS", "REQUIRED_COLUMNS", "command", "parse_mu_k", "run_fit"]

#: Columns SUMMARY.csv must have (units in the names).
REQUIRED_COLUMNS = ["h_b_cm", "f_Hz", "B_mT", "A_r_mm", "v_phi_mm_s", "U_r_mm_s"]
FORCES_INPUT_COLUMNS = REQUIRED_COLUMNS

_FIGURES = {
    "fig5_reynolds.png": "plot_reynolds",
    "fig7_forces.png": "plot_forces",
    "fig8_speeds.png": "plot_speeds",
}


def _stderr(message: str) -> None:
    print(f"robotrack fit: {message}", file=sys.stderr)


def _labels(df: pd.DataFrame, rows: pd.Index, from_file: bool, limit: int = 12) -> str:
    """Human names of rows: CSV line numbers (header = line 1) or index labels, + run_id."""
    names = []
    for idx in rows[:limit]:
        pos = df.index.get_loc(idx)
        name = f"line {pos + 2}" if from_file else f"row {idx}"
        if "run_id" in df.columns and isinstance(df.at[idx, "run_id"], str):
            name += f" ({df.at[idx, 'run_id']})"
        names.append(name)
    more = len(rows) - limit
    return ", ".join(names) + (f" and {more} more" if more > 0 else "")


def _read_summary(summary: str | os.PathLike | pd.DataFrame) -> tuple[pd.DataFrame, bool]:
    if isinstance(summary, pd.DataFrame):
        return summary.reset_index(drop=True), False
    path = Path(summary)
    if not path.is_file():
        raise RobotrackError("summary table not found", path=path)
    try:
        df = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise RobotrackError("summary table is empty", path=path) from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise RobotrackError(f"not a readable CSV table ({exc})", path=path) from None
    return df, True


def _clean(
    df: pd.DataFrame, from_file: bool, where: str | None, warn: Callable[[str], None]
) -> tuple[pd.DataFrame, list[str]]:
    """Check columns, skip unusable rows (with messages); return usable rows and the notes."""
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise RobotrackError(
            f"summary table lacks column(s) {', '.join(missing)} "
            f"(needs {', '.join(REQUIRED_COLUMNS)})",
            path=where,
        )
    notes: list[str] = []
    raw = df

    def skip(mask: pd.Series, why: str) -> None:
        nonlocal df
        mask = mask.to_numpy(dtype=bool)
        if mask.any():
            rows = _labels(raw, df.index[mask], from_file)
            msg = f"skipped {int(mask.sum())} row(s), {why}: {rows}"
            notes.append(msg)
            warn(msg)
            df = df[~mask]

    if "kind" in df.columns:
        kind = df["kind"].astype(str).str.strip().str.lower()
        mask = df["kind"].notna() & (kind != "backlit")
        if mask.any():  # laser runs carry no stroke metrics: expected, not a problem
            notes.append(f"ignored {int(mask.sum())} row(s) whose kind is not backlit")
            df = df[~mask]
    if "status" in df.columns:
        status = df["status"].astype(str).str.strip().str.lower()
        skip(status != "ok", "status is not ok")
    numeric = {}
    for col in REQUIRED_COLUMNS:
        given = df[col]
        values = pd.to_numeric(given, errors="coerce")
        bad = given.notna() & values.isna()
        if bad.any():
            examples = ", ".join(repr(v) for v in given[bad].astype(str).unique()[:3])
            skip(bad, f"non-numeric {col} ({examples})")
            values = values[~bad]
        numeric[col] = values
    df = df.copy()
    for col in REQUIRED_COLUMNS:
        df[col] = numeric[col].reindex(df.index).astype(float)
    values = df[REQUIRED_COLUMNS]
    nan = values.isna().any(axis=1)
    if nan.any():
        cols = sorted({c for c in REQUIRED_COLUMNS if values.loc[nan, c].isna().any()})
        skip(nan, f"missing (NaN) {', '.join(cols)}")
    values = df[REQUIRED_COLUMNS]
    skip(~np.isfinite(values).all(axis=1), "infinite value")
    skip(df["f_Hz"] <= 0, "f_Hz <= 0")
    skip(df["v_phi_mm_s"] <= 0, "v_phi_mm_s <= 0")
    skip(df["A_r_mm"] < 0, "A_r_mm < 0")
    skip(df["h_b_cm"] < 0, "h_b_cm < 0")
    if df.empty:
        raise RobotrackError(
            "no usable runs in the summary table" + (f" ({'; '.join(notes)})" if notes else ""),
            path=where,
        )
    return df, notes


def parse_mu_k(value: Any) -> float | str | None:
    """Check a ``--mu-k`` value: ``None``, ``"onset"`` or a number >= 0 (dimensionless)."""
    if value is None:
        return None
    if isinstance(value, str):
        text = value.strip().lower()
        if text == "onset":
            return "onset"
        try:
            value = float(text)
        except ValueError:
            raise RobotrackError(
                f"--mu-k must be a number >= 0 or 'onset', got {value!r}"
            ) from None
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise RobotrackError(f"--mu-k must be a number >= 0 or 'onset', got {value!r}")
    return value


def _figures(forces: pd.DataFrame, folder: Path) -> list[str]:
    from matplotlib.figure import Figure

    from ..plots import model as plots

    folder.mkdir(parents=True, exist_ok=True)
    beds = sorted(float(b) for b in forces["h_b_cm"].unique()) or [0.0]
    written = []
    for name, func in _FIGURES.items():
        fig = Figure(figsize=(4.2 * len(beds), 3.6), layout="constrained")
        axes = fig.subplots(1, len(beds), squeeze=False)[0]
        for ax, b in zip(axes, beds):
            getattr(plots, func)(forces, h_b_cm=b, ax=ax)
        fig.savefig(folder / name, dpi=110)
        written.append(str(folder / name))
    return written


def run_fit(
    summary: str | os.PathLike | pd.DataFrame,
    out_dir: str | os.PathLike,
    *,
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    mu_k: float | str | None = None,
    figures: bool = True,
    warn: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Fit the force model to a summary table and write the fit's outputs.

    Parameters
    ----------
    summary : path or DataFrame
        One row per run with ``h_b_cm`` (cm), ``f_Hz`` (Hz), ``B_mT`` (mT), ``A_r_mm`` (mm),
        ``v_phi_mm_s`` and ``U_r_mm_s`` (mm/s); other columns pass through. Rows whose
        ``status`` is not ``ok``, whose ``kind`` is not ``backlit``, or with missing,
        non-numeric or impossible values are skipped (and reported).
    out_dir : path
        Output folder (created).
    config : path, dict or None
        Configuration file, nested dict, or the default.
    mu_k : float, "onset" or None
        Friction coefficient (dimensionless); ``"onset"`` infers it from the B sweeps (median
        over sweeps); None takes ``model.mu_k``.
    figures : bool
        Write ``figures/fig5_reynolds.png``, ``fig7_forces.png``, ``fig8_speeds.png``.
    warn : callable, optional
        Receives each problem message; prints to stderr when None.

    Returns
    -------
    dict
        ``fit`` and ``forces`` (DataFrames as written), ``mu_k`` (float used), ``mu_k_table``
        (DataFrame or None), ``notes`` (list of str), ``files`` (list of written paths).

    Raises
    ------
    RobotrackError
        Missing columns, no usable row, a bad ``mu_k``, or no usable B sweep for ``onset``.
    """
    warn = _stderr if warn is None else warn
    cfg = resolve_config(config)
    mu_opt = parse_mu_k(mu_k)
    raw, from_file = _read_summary(summary)
    where = None if not from_file else os.fspath(summary)
    runs, notes = _clean(raw, from_file, where, warn)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[str] = []

    mu_table = None
    if mu_opt == "onset":
        mu_table = model.mu_k_onset_table(runs, config=cfg)
        for _, row in mu_table[mu_table["note"] != ""].iterrows():
            msg = f"onset sweep h_b={row['h_b_cm']:g} cm, f={row['f_Hz']:g} Hz: {row['note']}"
            notes.append(msg)
            warn(msg)
        valid = mu_table["mu_k"].dropna()
        if valid.empty:
            why = (
                "no B sweep (runs at one h_b and f with two or more B_mT)"
                if mu_table.empty
                else "no B sweep has both a non-advancing and an advancing run"
            )
            raise RobotrackError(f"--mu-k onset: {why}", path=where)
        mu = float(np.median(valid))
        files.append(str(write_csv(mu_table, out / "mu_k.csv", columns=model.MU_K_COLUMNS)))
    else:
        mu = float(cfg["model"]["mu_k"]) if mu_opt is None else float(mu_opt)

    fit = model.fit_beds(runs, config=cfg, mu_k=mu)
    for i, row in fit.iterrows():
        if not np.isfinite(row["phi"]):
            bed_rows = runs.index[np.isclose(runs["h_b_cm"], row["h_b_cm"])]
            msg = (
                f"bed h_b={row['h_b_cm']:g} cm not fitted: {row['note']} "
                f"({_labels(raw, bed_rows, from_file)})"
            )
            fit.loc[i, "note"] = msg
            notes.append(msg)
            warn(msg)
    phi_by_bed = {float(b): float(p) for b, p in zip(fit["h_b_cm"], fit["phi"])}
    forces = model.forces(runs, phi=phi_by_bed, config=cfg, mu_k=mu)
    columns = list(raw.columns) + [c for c in model.FORCE_COLUMNS if c not in raw.columns]
    files.append(str(write_csv(fit, out / "fit.csv", columns=model.FIT_COLUMNS)))
    files.append(str(write_csv(forces, out / "forces.csv", columns=columns)))
    if figures:
        files.extend(_figures(forces, out / "figures"))

    inputs = [summary] if from_file else []
    if isinstance(config, str | os.PathLike):
        inputs.append(config)
    results = {
        "mu_k": mu,
        "beds": [
            {"h_b_cm": r["h_b_cm"], "phi": r["phi"], "phi_err": r["phi_err"], "note": r["note"]}
            for _, r in fit.iterrows()
        ],
        "n_runs_used": len(runs),
        "notes": notes,
    }
    write_sidecar(
        out / "run.json",
        command="fit",
        parameters={
            "mu_k_option": mu_opt,
            "mu_k": mu,
            "figures": figures,
            "config": cfg,
            "summary": "<DataFrame>" if not from_file else os.fspath(summary),
        },
        inputs=inputs,
        results=results,
    )
    files.append(str(out / "run.json"))
    return {
        "fit": fit,
        "forces": forces,
        "mu_k": mu,
        "mu_k_table": mu_table,
        "notes": notes,
        "files": files,
    }


@click.command(
    "fit",
    help="Fit the Lighthill force model to SUMMARY.csv (one row per run): one phi per bed "
    "depth, forces, Reynolds numbers and model speeds.",
)
@click.argument("summary", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder (fit.csv, forces.csv, mu_k.csv, figures/, run.json).",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="TOML configuration overriding the defaults.",
)
@click.option(
    "--mu-k",
    "mu_k",
    default=None,
    metavar="VALUE|onset",
    help="Substrate friction coefficient, or 'onset' to infer it from the B sweeps "
    "(default: the config's model.mu_k).",
)
@click.option("--no-figures", is_flag=True, help="Do not draw the figures.")
def command(
    summary: Path, out_dir: Path, config_path: Path | None, mu_k: str | None, no_figures: bool
) -> None:
    result = run_fit(summary, out_dir, config=config_path, mu_k=mu_k, figures=not no_figures)
    for _, row in result["fit"].iterrows():
        if np.isfinite(row["phi"]):
            click.echo(
                f"h_b = {row['h_b_cm']:g} cm: phi = {row['phi']:.4f} +- {row['phi_err']:.4f}, "
                f"eta_m = {row['eta_m_mPa_s']:.3g} mPa s, n = {int(row['n_runs'])}, "
                f"rms = {row['rms_residual_mm_s']:.3g} mm/s"
            )
        else:
            click.echo(f"h_b = {row['h_b_cm']:g} cm: not fitted")
    click.echo(f"mu_k = {result['mu_k']:.4g}; outputs in {out_dir}")
