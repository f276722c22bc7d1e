"""Command-line interface: ``robotrack info|synth|track|grains|fit|batch``.

Each command lives in its own module of this package and is registered on :data:`cli`.
Errors in the user's input (:class:`~robotrack.errors.RobotrackError`) are printed as one
line on stderr with exit status 2; ``--debug`` (anywhere on the command line) shows the
traceback instead. Figures are rendered with matplotlib's Agg backend.
"""

from __future__ import annotations

import os
import sys
import traceback

import click

from .. import __version__
from ..errors import RobotrackError

__all__ = ["cli", "main"]

_COMMANDS = {
    "info": "Show a recording's format, size, frame rate, bit depth and metadata.",
    "synth": "Render a synthetic recording (robot or grains) with its ground truth.",
    "track": "Track the robot in a back-lit recording: centerlines and kinematics.",
    "grains": "Detect grains in laser-sheet frames: counts, area fraction and phi/phi_o.",
    "flow": "Link grains between laser-sheet frames: the medium's flow and its temperature.",
    "fit": "Fit the Lighthill force model: one phi per bed depth, forces, Re.",
    "batch": "Run a whole campaign from a manifest to tables, figures and report.html.",
}


class _LazyGroup(click.Group):
    """A group whose commands are imported only when used (fast ``--help``)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(_COMMANDS) + sorted(set(self.commands) - set(_COMMANDS))

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in _COMMANDS:
            return super().get_command(ctx, name)
        import importlib

        module = importlib.import_module(f"{__name__}.{name}_cmd")
        return module.command


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="robotrack")
@click.option("--debug", is_flag=True, help="Show full tracebacks on errors.")
def cli(debug: bool) -> None:
    """robotrack: from high-speed recordings of a magnetoelastic robot to the paper's
    strokes, speeds, volume fractions and fitted force model."""


def _format_error(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return " ".join(line.strip() for line in text) if text else exc.__class__.__name__


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point; exits with 0 on success, 2 on bad input."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args or os.environ.get("ROBOTRACK_DEBUG") == "1"
    args = [a for a in args if a != "--debug"]
    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        rv = cli.main(args=args, prog_name="robotrack", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("robotrack: aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        if debug:
            traceback.print_exc()
        exc.show()
        sys.exit(exc.exit_code)
    except RobotrackError as exc:
        if debug:
            traceback.print_exc()
        click.echo(f"robotrack: error: {_format_error(exc)}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        click.echo("robotrack: interrupted", err=True)
        sys.exit(130)
    except Exception as exc:  # a bug, not bad input: still one line unless --debug
        if debug:
            traceback.print_exc()
        else:
            click.echo(
                f"robotrack: internal error: {exc.__class__.__name__}: {_format_error(exc)} "
                "(run with --debug for the traceback)",
                err=True,
            )
        sys.exit(1)
    if isinstance(rv, int) and rv:
        sys.exit(rv)
    sys.exit(0)
