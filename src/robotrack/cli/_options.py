"""Option groups shared by several commands."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import click

__all__ = ["figure_format_option", "recording_options"]


def recording_options(
    *, frames: int, fps: float, px_per_mm: float, width: int, height: int, min_size: int
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Options of a rendered recording: ``--frames --fps --px-per-mm --width --height``.

    Parameters are the defaults (frames; frames/s; px/mm; px; px) and the smallest frame
    side allowed (px).
    """
    positive = click.FloatRange(min=0, min_open=True)
    options = [
        click.option(
            "--frames",
            "n_frames",
            type=click.IntRange(min=1),
            default=frames,
            show_default=True,
            help="Number of frames.",
        ),
        click.option(
            "--fps", type=positive, default=fps, show_default=True, help="Frame rate, frames/s."
        ),
        click.option(
            "--px-per-mm",
            type=positive,
            default=px_per_mm,
            show_default=True,
            help="Image scale, pixels per mm.",
        ),
        click.option(
            "--width",
            type=click.IntRange(min=min_size),
            default=width,
            show_default=True,
            help="Frame width, pixels.",
        ),
        click.option(
            "--height",
            type=click.IntRange(min=min_size),
            default=height,
            show_default=True,
            help="Frame height, pixels.",
        ),
    ]

    def decorate(func: Callable[..., Any]) -> Callable[..., Any]:
        for option in reversed(options):
            func = option(func)
        return func

    return decorate


def figure_format_option() -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--figure-format png|pdf|svg`` (repeatable; default PNG only) as ``figure_format``."""
    from ..plots._save import FIGURE_FORMATS

    return click.option(
        "--figure-format",
        "figure_format",
        type=click.Choice(FIGURE_FORMATS, case_sensitive=False),
        multiple=True,
        default=(),
        help="Figure file format, repeatable (e.g. --figure-format png --figure-format pdf); "
        "default png. PDF embeds its fonts, SVG draws text as paths.",
    )
