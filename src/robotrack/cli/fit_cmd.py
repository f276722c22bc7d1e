"""``robotrack fit``: the force model fitted to a campaign's summary table.

``robotrack fit SUMMARY.csv --out DIR [--config FILE] [--mu-k VALUE|onset] [--no-figures]``

Writes ``DIR/fit.csv`` (one phi per bed depth), ``DIR/forces.csv`` (forces, Reynolds numbers and
model speed per run), ``DIR/mu_k.csv`` (with ``--mu-k onset``), ``DIR/figures/*.png`` and
``DIR/run.json``. The work is :func:`robotrack.fitting.fit`; this module only parses, calls it,
saves and prints.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click
import numpy as np

from .. import fitting
from ._options import figure_format_option

__all__ = ["command"]


def _stderr(message: str) -> None:
    print(f"robotrack fit: {message}", file=sys.stderr)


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
@figure_format_option()
def command(
    summary: Path,
    out_dir: Path,
    config_path: Path | None,
    mu_k: str | None,
    no_figures: bool,
    figure_format: tuple[str, ...],
) -> None:
    try:
        result = fitting.fit(summary, config=config_path, mu_k=mu_k)
    except fitting.FitError as exc:
        for message in exc.warnings:
            _stderr(message)
        raise
    for message in result.warnings:
        _stderr(message)
    result.save(out_dir, figures=not no_figures, figure_format=figure_format or ("png",))
    for _, row in result.fit.iterrows():
        if np.isfinite(row["phi"]):
            click.echo(
                f"h_b = {row['h_b_cm']:g} cm: phi = {row['phi']:.4f} +- {row['phi_err']:.4f}, "
                f"eta_m = {row['eta_m_mPa_s']:.3g} mPa s, n = {int(row['n_runs'])}, "
                f"rms = {row['rms_residual_mm_s']:.3g} mm/s"
            )
        else:
            click.echo(f"h_b = {row['h_b_cm']:g} cm: not fitted")
    click.echo(f"mu_k = {result.mu_k:.4g}; outputs in {out_dir}")
