"""``robotrack info RECORDING [--json] [--fps F]``: what a recording holds."""

from __future__ import annotations

import json
import math

import click

__all__ = ["command", "describe"]


def describe(path: str, *, fps: float | None = None) -> dict:
    """The facts ``robotrack info`` prints, as a JSON-serialisable dict.

    Keys: ``path, format, n_frames, width, height, fps`` (Hz or None), ``dtype``,
    ``bit_depth`` and ``metadata`` (the reader's metadata dict).
    """
    from ..readers import open_recording

    with open_recording(path, fps=fps) as rec:
        h, w = rec.frame_shape
        return {
            "path": str(rec.path),
            "format": rec.format,
            "n_frames": len(rec),
            "width": w,
            "height": h,
            "fps": rec.fps,
            "dtype": str(rec.dtype),
            "bit_depth": rec.bit_depth,
            "metadata": _jsonable(rec.metadata),
        }


def _jsonable(value: object) -> object:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, bytes):
        return value.decode("latin-1")
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _human(info: dict) -> str:
    fps = "unknown" if info["fps"] is None else f"{info['fps']:g} Hz"
    lines = [
        f"path:       {info['path']}",
        f"format:     {info['format']}",
        f"n_frames:   {info['n_frames']}",
        f"width:      {info['width']} px",
        f"height:     {info['height']} px",
        f"fps:        {fps}",
        f"dtype:      {info['dtype']}",
        f"bit_depth:  {info['bit_depth']}",
    ]
    md = info["metadata"]
    if md:
        lines.append("metadata:")
        width = max(len(k) for k in md)
        for key, value in md.items():
            if value is None or value == "":
                continue
            lines.append(f"  {key.ljust(width)}  {value}")
    return "\n".join(lines)


@click.command(
    "info",
    help="Show a recording's format, frame count, size, frame rate, dtype, bit depth and "
    "metadata. RECORDING is a .cine, .avi/.mp4/.mov, .tif, .npy file or an image folder.",
)
@click.argument("recording", type=click.Path(path_type=str))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead.")
@click.option(
    "--fps",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Frame rate in Hz, overriding the file's.",
)
def command(recording: str, as_json: bool, fps: float | None) -> None:
    info = describe(recording, fps=fps)
    if as_json:
        click.echo(json.dumps(info, allow_nan=False))
    else:
        click.echo(_human(info))
