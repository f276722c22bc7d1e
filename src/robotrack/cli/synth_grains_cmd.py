"""``robotrack synth grains OUT``: render a laser-sheet recording of the bed with its truth."""

from __future__ import annotations

import click

from ._options import recording_options

__all__ = ["command"]


@click.command("grains")
@click.argument("out", type=click.Path(dir_okay=True, writable=True))
@recording_options(frames=20, fps=100.0, px_per_mm=10.0, width=640, height=320, min_size=16)
@click.option(
    "--phi",
    type=click.FloatRange(0, 0.7, min_open=True),
    default=0.6,
    show_default=True,
    help="Area fraction of the settled bed.",
)
@click.option(
    "--burrow/--no-burrow",
    default=True,
    show_default=True,
    help="A burrow of lower volume fraction behind the robot, closing over time.",
)
@click.option(
    "--robot/--no-robot",
    default=True,
    show_default=True,
    help="The robot as a dark, moving silhouette.",
)
@click.option(
    "--speed",
    "speed_mm_s",
    type=float,
    default=20.0,
    show_default=True,
    help="Robot's forward speed along +x, mm/s.",
)
@click.option(
    "--striations",
    type=click.FloatRange(0, 1),
    default=0.3,
    show_default=True,
    help="Depth of the laser striations (fraction).",
)
@click.option(
    "--blur",
    type=click.FloatRange(min=0),
    default=0.9,
    show_default=True,
    help="Gaussian blur sigma, pixels.",
)
@click.option(
    "--noise",
    type=click.FloatRange(min=0),
    default=3.0,
    show_default=True,
    help="Sensor noise sigma, 8-bit grey levels.",
)
@click.option(
    "--bit-depth",
    type=click.Choice(["8", "10", "12", "16"]),
    default="8",
    show_default=True,
    help="Bits per pixel of the output.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
def command(
    out: str,
    robot: bool,
    speed_mm_s: float,
    bit_depth: str,
    **options,
) -> None:  # fmt: skip
    """Render a laser-sheet recording of a settled polydisperse bed to OUT.

    The extension of OUT picks the format (.avi, .mp4, .tif, .cine, .npy; no extension = a
    folder of PNG images); OUT.truth.json gets the disc list and robot of every frame.
    """
    from ..synth import write_synth
    from ..synth.grains import render_grains

    result = render_grains(
        robot={"speed_mm_s": speed_mm_s} if robot else False,
        bit_depth=int(bit_depth),
        **options,
    )
    path = write_synth(result, out)
    f0 = result.truth["frames"][0]
    click.echo(
        f"wrote {path} ({result.n_frames} frames at {result.fps:g} fps) and its truth: "
        f"{f0['n_grains']} grains, area fraction {f0['area_fraction']:.3f} in frame 0"
    )
