"""``robotrack synth robot|grains|campaign``: render synthetic recordings with ground truth."""

from __future__ import annotations

import click

from ..errors import RobotrackError
from ._options import recording_options
from .synth_grains_cmd import command as _grains_command


@click.group("synth", help="Render a synthetic recording (robot or grains) with its ground truth.")
def command() -> None:
    """Render synthetic recordings; every recording OUT gets OUT.truth.json beside it."""


@command.command("robot")
@click.argument("out", type=click.Path(dir_okay=True, writable=True))
@recording_options(frames=100, fps=100.0, px_per_mm=8.0, width=640, height=320, min_size=8)
@click.option(
    "--f",
    "f_hz",
    type=click.FloatRange(min=0, min_open=True),
    default=6.0,
    show_default=True,
    help="Stroke frequency, Hz.",
)
@click.option(
    "--amplitude",
    "amplitude_mm",
    type=click.FloatRange(min=0),
    default=4.0,
    show_default=True,
    help="Tail amplitude A_r of the wave envelope, mm.",
)
@click.option(
    "--wavelength",
    "wavelength_mm",
    type=click.FloatRange(min=0, min_open=True),
    default=45.0,
    show_default=True,
    help="Body wavelength, mm.",
)
@click.option(
    "--speed",
    "speed_mm_s",
    type=float,
    default=20.0,
    show_default=True,
    help="Forward speed, mm/s (0 = oscillates in place).",
)
@click.option(
    "--heading",
    "heading_deg",
    type=float,
    default=0.0,
    show_default=True,
    help="Direction of travel, degrees (atan2(dy, dx), y down the image).",
)
@click.option(
    "--start",
    "start_mm",
    type=(float, float),
    default=None,
    help="Head position at t = 0, 'X_MM Y_MM' (default: run centred in view).",
)
@click.option(
    "--turn",
    "turn_deg_s",
    type=float,
    default=0.0,
    show_default=True,
    help="Slow turn of the heading, degrees/s.",
)
@click.option(
    "--rigid-fraction",
    type=click.FloatRange(0, 1),
    default=0.0,
    show_default=True,
    help="Share of the tail amplitude from rigid pitching near the head.",
)
@click.option(
    "--noise",
    type=click.FloatRange(min=0),
    default=2.0,
    show_default=True,
    help="Sensor noise sigma, 8-bit grey levels.",
)
@click.option(
    "--vignetting",
    type=click.FloatRange(0, 1),
    default=0.3,
    show_default=True,
    help="Back-light fall-off at the corners (fraction).",
)
@click.option(
    "--gradient",
    type=float,
    default=0.1,
    show_default=True,
    help="Back-light linear gradient across the frame (fraction).",
)
@click.option(
    "--flicker",
    type=click.FloatRange(min=0),
    default=0.01,
    show_default=True,
    help="Per-frame relative gain sigma.",
)
@click.option(
    "--bead-texture",
    type=click.FloatRange(min=0),
    default=0.02,
    show_default=True,
    help="Contrast of the index-matched bead rims (0 = clear water).",
)
@click.option(
    "--exposure",
    "exposure_s",
    type=click.FloatRange(min=0),
    default=None,
    help="Exposure time, s (default half the frame interval, at most 2 ms).",
)
@click.option("--no-blur", is_flag=True, help="No motion blur over the exposure.")
@click.option(
    "--wave-coordinate",
    type=click.Choice(["axis", "arc"]),
    default="axis",
    show_default=True,
    help="Wave formula written in axial position or arc length.",
)
@click.option(
    "--bit-depth",
    type=click.Choice(["8", "10", "12", "16"]),
    default="8",
    show_default=True,
    help="Bits per pixel of the output.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
@click.option(
    "--cine-packing",
    type=click.Choice(["none", "10", "12"]),
    default=None,
    help="Pixel packing of a .cine output (10 and 12 need --bit-depth 12).",
)
def robot(out: str, no_blur: bool, bit_depth: str, cine_packing: str | None, **options) -> None:  # fmt: skip
    """Render a back-lit recording of the undulating robot to OUT.

    The extension of OUT picks the format (.avi, .mp4, .tif, .cine, .npy; no extension = a
    folder of PNG images); OUT.truth.json gets the truth centerlines and metrics.
    """
    from ..synth import write_synth
    from ..synth.robot import render_robot

    result = render_robot(motion_blur=not no_blur, bit_depth=int(bit_depth), **options)
    writer = {}
    if cine_packing is not None:
        if not str(out).lower().endswith(".cine"):
            raise RobotrackError("--cine-packing applies to .cine outputs only", path=out)
        writer["packing"] = cine_packing
    if str(out).lower().endswith(".cine"):
        writer["exposure_s"] = result.truth["parameters"]["exposure_s"]
    path = write_synth(result, out, **writer)
    m = result.truth["metrics"]
    click.echo(
        f"wrote {path} ({result.n_frames} frames at {result.fps:g} fps) and its truth: "
        f"f={m['f_Hz']:g} Hz, A_r={m['A_r_mm']:.3f} mm, U_r={m['U_r_mm_s']:.3f} mm/s"
    )


command.add_command(_grains_command, "grains")


@command.command("campaign")
@click.argument("out_dir", type=click.Path(file_okay=False, writable=True))
@click.option("--seed", type=int, default=0, show_default=True, help="Base random seed.")
@click.option("--no-laser", is_flag=True, help="Skip the laser-sheet clips.")
def campaign(out_dir: str, seed: int, no_laser: bool) -> None:
    """Render the sample campaign (back-lit runs, laser-sheet clips, manifest.csv) to OUT_DIR."""
    from ..synth.campaign import render_campaign

    manifest = render_campaign(out_dir, seed=seed, laser=not no_laser)
    click.echo(f"wrote {len(manifest)} recordings and {manifest.attrs.get('path', 'manifest.csv')}")
