"""``robotrack grains``: grains, number density, area fraction and phi/phi_o in laser frames.

Click only: the options are parsed, :func:`robotrack.grains.measure_grains` measures,
:meth:`robotrack.grains.GrainsResult.save` writes, and the summary is printed.
"""

from __future__ import annotations

import click
import numpy as np

from ..errors import RobotrackError
from ._options import figure_format_option

__all__ = ["command"]


def _reduction(text: str) -> int | str:
    """``--reduction``: "auto" or an integer >= 1 (a bad value is a one-line error)."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise RobotrackError(
            f"--reduction must be 'auto' or an integer >= 1, got {text!r}"
        ) from None


def _floats(n: int):
    return click.FLOAT if n == 1 else click.Tuple([float] * n)


@click.command(
    "grains", help="Detect grains in laser-sheet frames: counts, area fraction and phi/phi_o."
)
@click.argument("recording", type=click.Path(exists=False))
@click.option("--out", "out_dir", required=True, type=click.Path(), help="Output folder.")
@click.option("--px-per-mm", type=float, default=None, help="Image scale, pixels per mm.")
@click.option("--fps", type=float, default=None, help="Frame rate, Hz (default: the file's).")
@click.option(
    "--roi",
    type=_floats(4),
    default=None,
    metavar="X0 Y0 X1 Y1",
    help="Box fixed in the image, mm (default: the whole frame).",
)
@click.option(
    "--follow",
    type=_floats(3),
    default=None,
    metavar="BEHIND_MM LENGTH_MM WIDTH_MM",
    help="Box moving with the robot: centred BEHIND_MM behind the head, rotated with it.",
)
@click.option(
    "--follow-track",
    type=click.Path(),
    default=None,
    help="frames.csv of 'robotrack track' on a back-lit recording of the same run: head and "
    "heading for --follow.",
)
@click.option("--reference", type=click.Path(), default=None, help="Recording of the settled bed.")
@click.option(
    "--reference-roi",
    type=_floats(4),
    default=None,
    metavar="X0 Y0 X1 Y1",
    help="Undisturbed region of the same frames, mm.",
)
@click.option("--invert", is_flag=True, help="Dark grains on a bright field.")
@click.option("--plane-mm", type=float, default=None, help="Laser plane above the robot, mm.")
@click.option("--min-radius", type=float, default=None, help="Smallest section radius, mm.")
@click.option("--max-radius", type=float, default=None, help="Largest section radius, mm.")
@click.option("--map-cell", type=float, default=2.0, show_default=True, help="Map cell, mm.")
@click.option(
    "--method",
    type=click.Choice(["seeded", "watershed"]),
    default="seeded",
    show_default=True,
    help="Splitting of touching grains.",
)
@click.option(
    "--robot/--no-robot",
    default=None,
    help="Look for the robot's dark silhouette (default: yes, unless --plane-mm is not 0).",
)
@click.option(
    "--reduction",
    type=str,
    default="auto",
    show_default=True,
    help="Reduce frames by this integer factor before detection ('auto': by the largest "
    "radius in pixels, none under 22 px; 1: never).",
)
@click.option("--config", type=click.Path(), default=None, help="Config file (TOML).")
@click.option("--no-figures", is_flag=True, help="Skip the figures.")
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Frames segmented in parallel (worker threads; default: one per available core).",
)
@figure_format_option()
def command(
    recording: str,
    out_dir: str,
    px_per_mm: float | None,
    fps: float | None,
    roi,
    follow,
    follow_track,
    reference,
    reference_roi,
    invert: bool,
    plane_mm: float | None,
    min_radius: float | None,
    max_radius: float | None,
    map_cell: float,
    method: str,
    robot: bool | None,
    reduction: str,
    config,
    no_figures: bool,
    jobs: int | None,
    figure_format: tuple[str, ...],
) -> None:
    """Count grains in a box (fixed or following the robot) and compare with a reference."""
    from ..grains import measure_grains

    res = measure_grains(
        recording,
        px_per_mm=px_per_mm,
        fps=fps,
        roi=roi,
        follow=follow,
        follow_track=follow_track,
        reference=reference,
        reference_roi=reference_roi,
        invert=invert,
        plane_mm=plane_mm,
        min_radius=min_radius,
        max_radius=max_radius,
        map_cell=map_cell,
        method=method,
        robot=robot,
        reduction=_reduction(reduction),
        jobs=jobs,
        config=config,
    )
    res.save(out_dir, figures=not no_figures, figure_format=figure_format or ("png",))
    summary = res.summary

    def fmt(v):
        return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.3f}"

    if summary.get("warning"):
        click.echo(f"warning: {summary['warning']}", err=True)
    click.echo(
        f"{summary['n_frames']} frames: {fmt(summary['n_grains_mean'])} grains in the box, "
        f"area fraction {fmt(summary['area_fraction_mean'])}, "
        f"phi/phi_o {fmt(summary['phi_over_phi_o_mean'])}, phi {fmt(summary['phi_mean'])} "
        f"-> {out_dir}"
    )
