"""``robotrack flow``: the medium's flow from a laser-sheet recording (issue 17).

Parse the options -> :func:`robotrack.flow.measure_flow` -> ``FlowResult.save`` -> print.
"""

from __future__ import annotations

import math

import click

__all__ = ["command"]


def _fmt(v, unit: str = "") -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return "n/a"
    return "n/a" if not math.isfinite(f) else f"{f:.3g}{unit}"


@click.command(
    "flow",
    help="Link the grains between laser-sheet frames and map the medium's flow: tracks, "
    "velocities, the mean flow, its granular temperature and the fluidised area.",
)
@click.argument("recording", type=click.Path())
@click.option("--out", "out_dir", required=True, type=click.Path(), help="Output folder.")
@click.option("--px-per-mm", type=float, default=None, help="Image scale, pixels per mm.")
@click.option("--fps", type=float, default=None, help="Frame rate, Hz (default: the file's).")
@click.option("--roi", type=click.Tuple([float] * 4), default=None, metavar="X0 Y0 X1 Y1",
              help="Part of the image analysed, mm (default: the whole frame).")  # fmt: skip
@click.option("--follow", is_flag=True,
              help="Map the flow in the robot's co-moving frame (the robot found in the "
              "laser frames).")  # fmt: skip
@click.option("--follow-track", type=click.Path(), default=None, metavar="TRACK_DIR",
              help="The same with the head from a back-lit track of the same run "
              "('robotrack track' output folder, or its frames.csv).")  # fmt: skip
@click.option("--cell-mm", type=float, default=None,
              help="Side of the map's cells, mm (default: four median grain radii).")  # fmt: skip
@click.option("--max-step-mm", type=float, default=None,
              help="Largest distance of a grain from its predicted position a frame later, "
              "mm (default: the median grain radius).")  # fmt: skip
@click.option("--reference", type=click.Path(), default=None,
              help="Recording of the settled bed: phi/phi_o per cell.")  # fmt: skip
@click.option("--invert", is_flag=True, help="Dark grains on a bright field.")
@click.option("--method", type=click.Choice(["predictive", "trackpy"]), default="predictive",
              show_default=True, help="The linker.")  # fmt: skip
@click.option("--fluidised-mm-s", type=float, default=1.0, show_default=True,
              help="A cell is fluidised when its lab speed or sqrt(T) reaches this, mm/s.")  # fmt: skip
@click.option("--config", type=click.Path(), default=None, help="Config file (TOML).")
@click.option("--no-figures", is_flag=True, help="Skip the figures.")
@click.option("--figure-format", "figure_format", multiple=True, default=("png",),
              show_default=True, type=click.Choice(["png", "pdf", "svg"]),
              help="Figure format (repeat for several).")  # fmt: skip
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=None,
              help="Frames segmented in parallel (threads; default: the available cores).")  # fmt: skip
def command(recording, out_dir, px_per_mm, fps, roi, follow, follow_track, cell_mm,
            max_step_mm, reference, invert, method, fluidised_mm_s, config, no_figures,
            figure_format, jobs) -> None:  # fmt: skip
    """Measure the flow and write its tables, figures and run.json into ``--out``."""
    from ..flow import measure_flow

    res = measure_flow(
        recording, px_per_mm=px_per_mm, fps=fps, roi=roi, follow=follow,
        follow_track=follow_track, cell_mm=cell_mm, max_step_mm=max_step_mm, config=config,
        jobs=jobs, reference=reference, invert=invert, method=method,
        fluidised_mm_s=fluidised_mm_s,
    )  # fmt: skip
    res.save(out_dir, figures=not no_figures, figure_format=figure_format)
    for w in res.warnings:
        click.echo(f"warning: {w}", err=True)
    s = res.summary
    frame = "robot's frame" if s["map_frame"] == "robot" else "lab frame"
    click.echo(
        f"{s['n_frames']} frames: {s['n_tracks']} tracks (median {_fmt(s['track_length_median_frames'])} "
        f"frames), {_fmt(100 * s['linked_fraction'])} % of the detections linked; mean flow "
        f"{_fmt(s['speed_mean_mm_s'], ' mm/s')} (largest {_fmt(s['speed_max_mm_s'], ' mm/s')}), "
        f"T {_fmt(s['T_mm2_s2'], ' mm^2/s^2')}, fluidised {_fmt(s['fluidised_area_mm2'], ' mm^2')} "
        f"({frame}) -> {out_dir}"
    )
