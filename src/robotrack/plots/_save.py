"""Writing a figure to disk in one or more formats (the only place figures are saved).

PNG for a quick look (110 dpi), vector PDF and SVG for a paper: PDF with its fonts embedded as
TrueType (``pdf.fonttype`` 42, which journals ask for), SVG with its text as paths (no font is
needed to view it). Each file is written atomically (:func:`robotrack.report.atomic_write_bytes`).
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import RobotrackError

__all__ = ["FIGURE_FORMATS", "check_figure_formats", "save_figure"]

#: Formats a figure can be written in (``--figure-format``).
FIGURE_FORMATS = ("png", "pdf", "svg")

_RC = {"pdf.fonttype": 42, "ps.fonttype": 42, "svg.fonttype": "path"}


def check_figure_formats(formats: str | Iterable[str] | None) -> tuple[str, ...]:
    """The figure formats, checked: a name or names from :data:`FIGURE_FORMATS`.

    Parameters
    ----------
    formats : str, iterable of str or None
        ``"png"``, ``("png", "pdf")``, ...; None or empty: PNG only.

    Returns
    -------
    tuple of str
        Lower-case, duplicates removed, in the order given.

    Raises
    ------
    RobotrackError
        An unknown format.
    """
    if formats is None:
        return ("png",)
    if isinstance(formats, str):
        formats = (formats,)
    out: list[str] = []
    for f in formats:
        name = str(f).strip().lower().lstrip(".")
        if name not in FIGURE_FORMATS:
            raise RobotrackError(
                f"unknown figure format {f!r} (choose from {', '.join(FIGURE_FORMATS)})"
            )
        if name not in out:
            out.append(name)
    return tuple(out) or ("png",)


def save_figure(
    fig: Any,
    folder: str | os.PathLike,
    stem: str,
    *,
    formats: str | Iterable[str] | None = ("png",),
    dpi: float = 110,
    **savefig_kw: Any,
) -> list[Path]:
    """Write ``fig`` as ``folder/stem.<format>`` for each format; returns the paths written.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    folder : path-like
        Created if missing.
    stem : str
        File name without its suffix (``"curtain"``).
    formats : str or iterable of str
        From :data:`FIGURE_FORMATS`.
    dpi : float
        Resolution of raster output, dots per inch.
    **savefig_kw
        Passed to ``Figure.savefig`` (e.g. ``bbox_inches="tight"``).
    """
    import matplotlib

    from ..report import atomic_write_bytes

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    with matplotlib.rc_context(_RC):
        for fmt in check_figure_formats(formats):
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=dpi, **savefig_kw)
            written.append(atomic_write_bytes(folder / f"{stem}.{fmt}", buf.getvalue()))
    return written
