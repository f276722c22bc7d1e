"""``robotrack track`` (not yet available)."""

from __future__ import annotations

import click

from .. import RobotrackError


@click.command(
    "track",
    context_settings={"ignore_unknown_options": True},
    help="(not yet available)",
)
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def command(args: tuple[str, ...]) -> None:
    raise RobotrackError("robotrack track is not yet available in this version")
