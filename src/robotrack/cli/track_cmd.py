"""``robotrack track``: head→tail centerlines in every frame and the run's kinematics.

The options are :func:`robotrack.backlit.track`'s keywords; the command calls it, saves
the result (:meth:`robotrack.backlit.TrackResult.save`) and prints the headline numbers.

Outputs in ``DIR``: ``summary.csv`` (one row), ``frames.csv`` (one row per frame),
``centerlines.csv`` (one row per point of every frame with a centerline), ``run.json``,
``figures/*.png`` and, with ``--overlay-video``, ``overlay.mp4``.
"""

from __future__ import annotations

from pathlib import Path

import click

from ._options import figure_format_option

__all__ = ["command"]


@click.command(
    "track",
    help="Track the robot in a back-lit recording: centerlines and kinematics "
    "(f, A_r, A_b, v_phi, U_r).",
)
@click.argument("recording", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(path_type=Path),
              help="Output folder.")  # fmt: skip
@click.option("--px-per-mm", "px_per_mm", default=None,
              help="Image scale in pixels per mm, or 'auto' (from the robot's length).")  # fmt: skip
@click.option("--fps", type=float, default=None, help="Frame rate (frames/s).")
@click.option("--config", type=click.Path(path_type=Path), default=None,
              help="Configuration TOML file.")  # fmt: skip
@click.option("--background", type=click.Path(path_type=Path), default=None,
              help="Background image or a recording of the bare back-light.")  # fmt: skip
@click.option("--no-figures", is_flag=True, help="Do not write figures/.")
@click.option("--f-nominal", type=float, default=None, help="Nominal drive frequency (Hz).")
@click.option("--n-points", type=int, default=None, help="Centerline points (default 50).")
@click.option("--head", type=click.Choice(["auto", "left", "right", "up", "down"]),
              default="auto", show_default=True,
              help="Head end: auto = the wider, darker end (magnet) when the ends clearly "
              "differ, else the end leading the motion; or the end nearer that side of the "
              "image.")  # fmt: skip
@click.option("--max-interpolated-frames", type=int, default=None,
              help="Longest gap of failed frames filled by interpolation.")  # fmt: skip
@click.option("-j", "--jobs", "--workers", "jobs", type=int, default=None,
              help="Parallel streams tracking chunks of at least 150 frames (default and 0: "
              "one per available core, at most 4; 1 = a single streaming pass). The tables "
              "agree to rounding (~1e-13 mm) whatever the number.")  # fmt: skip
@click.option("--executor", type=click.Choice(["auto", "process", "thread"]), default="auto",
              show_default=True,
              help="The parallel streams are worker processes (which import the tracker "
              "first, ~0.7 s of a core) or threads of this process (nothing to start; the "
              "GIL limits them); auto = processes from 2500 frames per stream.")  # fmt: skip
@click.option("--allow-border", is_flag=True,
              help="Measure frames whose silhouette touches the frame's edge (still flagged "
              "touches_border); by default they are failures.")  # fmt: skip
@click.option("--overlay-video", is_flag=True,
              help="Also write overlay.mp4: every frame with its centerline, head, frame "
              "number and flag drawn.")  # fmt: skip
@figure_format_option()
def command(recording, out_dir, px_per_mm, fps, config, background, no_figures, f_nominal,
            n_points, head, max_interpolated_frames, jobs, executor, allow_border,
            overlay_video, figure_format) -> None:  # fmt: skip
    from ..backlit import track

    res = track(
        recording, px_per_mm=px_per_mm, fps=fps, config=config, background=background,
        f_nominal=f_nominal, n_points=n_points, head=head,
        max_interpolated_frames=max_interpolated_frames, jobs=jobs, executor=executor,
        allow_border=allow_border,
    )  # fmt: skip
    res.save(out_dir, figures=not no_figures, figure_format=figure_format or ("png",),
             overlay_video=overlay_video)  # fmt: skip
    for warning in res.warnings:
        click.echo(f"robotrack: warning: {warning}", err=True)
    row = res.summary
    keys = ("f_Hz", "A_r_mm", "A_b_mm", "v_phi_mm_s", "U_r_mm_s", "length_mm")
    click.echo(f"tracked {row['n_tracked']}/{row['n_frames']} frames -> {out_dir}")
    click.echo("  " + "  ".join(f"{k}={row[k]:.4g}" for k in keys))
