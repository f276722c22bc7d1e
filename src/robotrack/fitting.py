"""The force-model fit of a campaign (the ``robotrack fit`` stage).

:func:`fit` takes a summary table (one row per run: the batch's ``summary.csv``, a table of
your own, or a DataFrame), keeps the usable back-lit runs (saying which rows it skipped and
why), takes the substrate friction ``mu_k`` from the configuration, a number, or the onset of
motion in the B sweeps, fits one added-mass fraction ``phi`` per bed depth
(:func:`robotrack.model.fit_beds`) and computes every run's forces, Reynolds numbers and model
speed (:func:`robotrack.model.forces`). It returns a :class:`FitResult`; only
:meth:`FitResult.save` writes (``fit.csv``, ``forces.csv``, ``mu_k.csv``, ``figures/``,
``run.json``, exactly what ``robotrack fit`` writes).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import model
from .config import resolve_config
from .errors import RobotrackError

__all__ = [
    "FORCES_INPUT_COLUMNS",
    "REQUIRED_COLUMNS",
    "FitError",
    "FitResult",
    "fit",
    "parse_mu_k",
]

#: Columns the summary table must have (units in the names).
REQUIRED_COLUMNS = ["h_b_cm", "f_Hz", "B_mT", "A_r_mm", "v_phi_mm_s", "U_r_mm_s"]
FORCES_INPUT_COLUMNS = REQUIRED_COLUMNS

#: The fit's figures: file stem -> plot function of :mod:`robotrack.plots.model`.
_FIGURES = {
    "fig5_reynolds": "plot_reynolds",
    "fig7_forces": "plot_forces",
    "fig8_speeds": "plot_speeds",
}


class FitError(RobotrackError):
    """The fit could not be made; ``warnings`` holds the problems found before it gave up.

    Attributes
    ----------
    warnings : tuple of str
        Rows skipped, sweeps without an onset, ... (what :attr:`FitResult.warnings` would
        have held), in the order found.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike | None = None,
        warnings: Iterable[str] = (),
    ) -> None:
        super().__init__(message, path=path)
        self.warnings = tuple(warnings)


@dataclass(frozen=True)
class FitResult:
    """The force model fitted to a campaign (what :func:`fit` returns).

    Attributes
    ----------
    fit : pandas.DataFrame
        ``fit.csv``, one row per bed depth, :data:`robotrack.model.FIT_COLUMNS`: ``h_b_cm``
        (cm), ``phi`` and ``phi_err`` (dimensionless), ``eta_m_mPa_s`` (mPa s), ``n_runs``,
        ``rms_residual_mm_s`` (mm/s), ``mu_k``, ``note`` (why a bed was not fitted).
    forces : pandas.DataFrame
        ``forces.csv``, one row per run used: the summary's columns, then
        :data:`robotrack.model.FORCE_COLUMNS` (forces in N, Reynolds numbers, model speeds
        in mm/s).
    mu_k : float
        Substrate friction coefficient used (dimensionless).
    mu_k_table : pandas.DataFrame or None
        ``mu_k.csv`` (one row per B sweep, :data:`robotrack.model.MU_K_COLUMNS`) when
        ``mu_k="onset"``, else None.
    notes : tuple of str
        Everything worth knowing about the rows (skipped, ignored) and the fit, as
        ``run.json`` records it.
    warnings : tuple of str
        The notes that are problems (what ``robotrack fit`` prints on stderr): skipped
        rows, sweeps without an onset, beds not fitted.
    parameters : dict
        What ``run.json`` records: ``mu_k_option``, ``mu_k``, ``config``, ``summary``.
    inputs : tuple of str
        Files ``run.json`` checksums (the summary CSV and the config file, when given as
        paths).

    Examples
    --------
    >>> import robotrack as rt
    >>> f = rt.fit("campaign/summary.csv", mu_k="onset")  # doctest: +SKIP
    >>> f.fit[["h_b_cm", "phi", "phi_err"]]  # doctest: +SKIP
    >>> f.save("campaign/fit")  # doctest: +SKIP
    PosixPath('campaign/fit')
    """

    fit: pd.DataFrame
    forces: pd.DataFrame
    mu_k: float
    mu_k_table: pd.DataFrame | None
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    parameters: dict[str, Any] = field(default_factory=dict)
    inputs: tuple[str, ...] = ()

    def save(
        self,
        out_dir: str | os.PathLike,
        *,
        figures: bool = True,
        figure_format: str | Iterable[str] = ("png",),
    ) -> Path:
        """Write ``fit.csv``, ``forces.csv``, ``mu_k.csv`` (onset only), ``figures/`` and
        ``run.json`` into ``out_dir`` (created), as ``robotrack fit`` does.

        Parameters
        ----------
        out_dir : path-like
            Output folder.
        figures : bool
            Draw ``figures/fig5_reynolds``, ``fig7_forces`` and ``fig8_speeds``.
        figure_format : str or iterable of str
            ``"png"``, ``"pdf"``, ``"svg"`` or several.

        Returns
        -------
        pathlib.Path
            ``out_dir``.
        """
        from .plots._save import check_figure_formats
        from .report import write_csv, write_sidecar

        formats = check_figure_formats(figure_format)
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        if self.mu_k_table is not None:
            write_csv(self.mu_k_table, out / "mu_k.csv", columns=model.MU_K_COLUMNS)
        write_csv(self.fit, out / "fit.csv", columns=model.FIT_COLUMNS)
        write_csv(self.forces, out / "forces.csv", columns=list(self.forces.columns))
        if figures:
            _draw_figures(self.forces, out / "figures", formats)
        parameters = dict(self.parameters)
        parameters = {
            "mu_k_option": parameters.pop("mu_k_option", None),
            "mu_k": parameters.pop("mu_k", self.mu_k),
            "figures": figures,
            **parameters,
        }
        write_sidecar(
            out / "run.json",
            command="fit",
            parameters=parameters,
            inputs=list(self.inputs),
            results={
                "mu_k": self.mu_k,
                "beds": [
                    {
                        "h_b_cm": r["h_b_cm"],
                        "phi": r["phi"],
                        "phi_err": r["phi_err"],
                        "note": r["note"],
                    }  # fmt: skip
                    for _, r in self.fit.iterrows()
                ],
                "n_runs_used": len(self.forces),
                "notes": list(self.notes),
            },
        )
        return out


def parse_mu_k(value: Any) -> float | str | None:
    """Check a ``mu_k`` value: ``None``, ``"onset"`` or a number >= 0 (dimensionless).

    Raises
    ------
    RobotrackError
        Anything else (the message names ``--mu-k``).
    """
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


def fit(
    summary: str | os.PathLike | pd.DataFrame,
    *,
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    mu_k: float | str | None = None,
) -> FitResult:
    """Fit the force model to a summary table: one ``phi`` per bed depth, every run's forces.

    Parameters
    ----------
    summary : path-like or pandas.DataFrame
        One row per run with ``h_b_cm`` (cm), ``f_Hz`` (Hz), ``B_mT`` (mT), ``A_r_mm`` (mm),
        ``v_phi_mm_s`` and ``U_r_mm_s`` (mm/s); other columns pass through to ``forces``.
        Rows whose ``status`` is not ``ok`` or with missing, non-numeric or impossible values
        are skipped (a warning names them: CSV line numbers, or row labels of a DataFrame);
        rows whose ``kind`` is not ``backlit`` are ignored (a note).
    config : path-like, mapping or None
        A TOML file, a loaded configuration, or the default (:func:`robotrack.load_config`).
    mu_k : float, "onset" or None
        Substrate friction coefficient (dimensionless). ``"onset"``: from the onset of
        motion in each B sweep (runs at one ``h_b_cm`` and ``f_Hz`` with two or more
        ``B_mT``), the median over sweeps; None: the config's ``model.mu_k``.

    Returns
    -------
    FitResult
        ``fit``, ``forces``, ``mu_k``, ``mu_k_table``, ``notes``, ``warnings``; nothing is
        written until :meth:`FitResult.save`.

    Raises
    ------
    RobotrackError
        The table cannot be read or lacks a column, or ``mu_k`` is not a number >= 0 nor
        ``"onset"``.
    FitError
        No usable row, or no usable B sweep for ``"onset"`` (its ``warnings`` say what
        was found before).

    Examples
    --------
    >>> import robotrack as rt
    >>> f = rt.fit("campaign/summary.csv", mu_k="onset")  # doctest: +SKIP
    >>> f.mu_k, f.fit.loc[:, ["h_b_cm", "phi"]]  # doctest: +SKIP
    >>> f.forces[["run_id", "T_r_N", "U_model_mm_s"]]  # doctest: +SKIP
    >>> f.save("campaign/fit", figures=True)  # doctest: +SKIP
    """
    cfg = resolve_config(config)
    mu_opt = parse_mu_k(mu_k)
    raw, from_file = _read_summary(summary)
    where = os.fspath(summary) if from_file else None  # type: ignore[arg-type]
    notes: list[str] = []
    warnings: list[str] = []
    runs = _clean(raw, from_file, where, notes, warnings)
    mu_table = None
    if mu_opt == "onset":
        mu_table, mu = _mu_k_onset(runs, cfg, where, notes, warnings)
    else:
        mu = float(cfg["model"]["mu_k"]) if mu_opt is None else float(mu_opt)
    fit_table = model.fit_beds(runs, config=cfg, mu_k=mu)
    for i, row in fit_table.iterrows():
        if not np.isfinite(row["phi"]):
            bed_rows = runs.index[np.isclose(runs["h_b_cm"], row["h_b_cm"])]
            msg = (
                f"bed h_b={row['h_b_cm']:g} cm not fitted: {row['note']} "
                f"({_labels(raw, bed_rows, from_file)})"
            )
            fit_table.loc[i, "note"] = msg
            notes.append(msg)
            warnings.append(msg)
    phi_by_bed = {float(b): float(p) for b, p in zip(fit_table["h_b_cm"], fit_table["phi"])}
    forces = model.forces(runs, phi=phi_by_bed, config=cfg, mu_k=mu)
    # forces.csv's columns: the summary's, in its order, then the model's
    columns = list(raw.columns) + [c for c in model.FORCE_COLUMNS if c not in raw.columns]
    columns += [c for c in forces.columns if c not in columns]
    inputs = [where] if where is not None else []
    if isinstance(config, str | os.PathLike):
        inputs.append(os.fspath(config))
    return FitResult(
        fit=fit_table,
        forces=forces[columns],
        mu_k=mu,
        mu_k_table=mu_table,
        notes=tuple(notes),
        warnings=tuple(warnings),
        parameters={
            "mu_k_option": mu_opt,
            "mu_k": mu,
            "config": cfg,
            "summary": where if from_file else "<DataFrame>",
        },
        inputs=tuple(inputs),
    )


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
    """The table and whether it came from a file (for line numbers in the messages)."""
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
    df: pd.DataFrame, from_file: bool, where: str | None, notes: list[str], warnings: list[str]
) -> pd.DataFrame:
    """Check the columns and drop unusable rows, appending a message for each kind of problem.

    Returns the usable rows, the required columns as float; raises :class:`FitError` when
    none is left.
    """
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise RobotrackError(
            f"summary table lacks column(s) {', '.join(missing)} "
            f"(needs {', '.join(REQUIRED_COLUMNS)})",
            path=where,
        )
    raw = df

    def skip(mask: pd.Series, why: str) -> None:
        nonlocal df
        mask = mask.to_numpy(dtype=bool)
        if mask.any():
            rows = _labels(raw, df.index[mask], from_file)
            msg = f"skipped {int(mask.sum())} row(s), {why}: {rows}"
            notes.append(msg)
            warnings.append(msg)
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
        raise FitError(
            "no usable runs in the summary table" + (f" ({'; '.join(notes)})" if notes else ""),
            path=where,
            warnings=warnings,
        )
    return df


def _mu_k_onset(
    runs: pd.DataFrame,
    cfg: Mapping[str, Any],
    where: str | None,
    notes: list[str],
    warnings: list[str],
) -> tuple[pd.DataFrame, float]:
    """``mu_k`` from the onset of motion: the per-sweep table and the median over sweeps."""
    table = model.mu_k_onset_table(runs, config=cfg)
    for _, row in table[table["note"] != ""].iterrows():
        msg = f"onset sweep h_b={row['h_b_cm']:g} cm, f={row['f_Hz']:g} Hz: {row['note']}"
        notes.append(msg)
        warnings.append(msg)
    valid = table["mu_k"].dropna()
    if valid.empty:
        why = (
            "no B sweep (runs at one h_b and f with two or more B_mT)"
            if table.empty
            else "no B sweep has both a non-advancing and an advancing run"
        )
        raise FitError(f"--mu-k onset: {why}", path=where, warnings=warnings)
    return table, float(np.median(valid))


def _draw_figures(forces: pd.DataFrame, folder: Path, formats: tuple[str, ...]) -> list[Path]:
    """Figs. 5, 7 and 8 of the paper, one panel per bed depth."""
    from matplotlib.figure import Figure

    from .plots import model as plots
    from .plots._save import save_figure

    beds = sorted(float(b) for b in forces["h_b_cm"].unique()) or [0.0]
    written: list[Path] = []
    for stem, func in _FIGURES.items():
        fig = Figure(figsize=(4.2 * len(beds), 3.6), layout="constrained")
        axes = fig.subplots(1, len(beds), squeeze=False)[0]
        for ax, b in zip(axes, beds):
            getattr(plots, func)(forces, h_b_cm=b, ax=ax)
        written.extend(save_figure(fig, folder, stem, formats=formats, dpi=110))
    return written
