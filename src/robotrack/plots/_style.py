"""Journal sizing of the figures: column widths, 7–9 pt fonts, thin lines.

A figure function that creates its own figure (``ax=None``) draws it inside
:func:`new_axes` / :func:`new_figure`, so that its text, lines and ticks take the sizes of
:data:`JOURNAL_RC` and the figure is as wide as a journal column (:data:`SINGLE_COLUMN_IN`,
85 mm) or a page (:data:`DOUBLE_COLUMN_IN`). Given an Axes, a function draws with the
caller's style. Save the figures with :func:`robotrack.plots._save.save_figure` at
:data:`PNG_DPI` for a PNG that stays sharp at that size.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = [
    "DOUBLE_COLUMN_IN",
    "JOURNAL_RC",
    "PNG_DPI",
    "SINGLE_COLUMN_IN",
    "figure_width",
    "journal_axes",
    "new_axes",
    "new_figure",
]

#: Width of a single journal column, inches (85 mm).
SINGLE_COLUMN_IN = 3.35
#: Width of a double column (full page width), inches (178 mm).
DOUBLE_COLUMN_IN = 7.0
#: Resolution of the PNGs of column-sized figures, dots per inch (a 670 px wide column: sharp
#: on screen and in the report, files half the size of 300 dpi ones; print takes the vector
#: PDF, ``--figure-format pdf``).
PNG_DPI = 200

#: Matplotlib settings of the figures: 7–8 pt text, 0.6 pt axes, 1 pt data lines.
JOURNAL_RC: dict[str, Any] = {
    "font.size": 8.4,  # so that "small" (x 0.833) is 7 pt; labels and titles are set to 8
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "figure.titlesize": 9,
    "axes.linewidth": 0.6,
    "lines.linewidth": 1.0,
    "lines.markersize": 3.0,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.minor.width": 0.4,
    "ytick.minor.width": 0.4,
    "xtick.major.size": 2.5,
    "ytick.major.size": 2.5,
    "xtick.minor.size": 1.5,
    "ytick.minor.size": 1.5,
    "legend.frameon": False,
    "legend.handlelength": 1.6,
    "patch.linewidth": 0.6,
    "axes.titlepad": 4.0,
    "axes.labelpad": 2.5,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "svg.fonttype": "path",
}

_WIDTHS = {"single": SINGLE_COLUMN_IN, "double": DOUBLE_COLUMN_IN}


def figure_width(width: str | float) -> float:
    """Width in inches: ``"single"`` (a column), ``"double"`` (a page) or a number."""
    if isinstance(width, str):
        if width not in _WIDTHS:
            raise ValueError(f"width must be 'single', 'double' or inches, got {width!r}")
        return _WIDTHS[width]
    value = float(width)
    if not value > 0:
        raise ValueError(f"width must be positive, got {width!r}")
    return value


@contextmanager
def new_figure(
    nrows: int = 1,
    ncols: int = 1,
    *,
    width: str | float = "single",
    height_in: float = 2.6,
    **subplots_kw: Any,
) -> Iterator[tuple[Any, Any]]:
    """``(fig, axes)`` of a new journal-sized figure; draw inside the ``with`` block.

    Parameters
    ----------
    nrows, ncols : int
        Panels (``plt.subplots``; ``axes`` is one Axes or an array as there).
    width : "single", "double" or float
        Figure width, a column, a page or inches.
    height_in : float
        Figure height, inches.
    """
    import matplotlib
    import matplotlib.pyplot as plt

    with matplotlib.rc_context(JOURNAL_RC):
        fig, axes = plt.subplots(
            nrows, ncols, figsize=(figure_width(width), float(height_in)), layout="constrained",
            **subplots_kw,
        )  # fmt: skip
        yield fig, axes


@contextmanager
def new_axes(
    ax: Any = None, *, width: str | float = "single", height_in: float = 2.6
) -> Iterator[Any]:
    """The given Axes as it is, or the Axes of a new journal-sized figure (drawn in style).

    ``with new_axes(ax) as ax: ...`` draws on the caller's Axes with the caller's style, or,
    when ``ax`` is None, on a new figure of :func:`new_figure` inside :data:`JOURNAL_RC`.
    """
    if ax is not None:
        yield ax
        return
    with new_figure(width=width, height_in=height_in) as (_, new):
        yield new


def journal_axes(
    *, width: str | float = "single", height_in: float = 2.6
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator of a plot function ``f(..., ax=None)``: called without an Axes, it draws on
    a new journal-sized figure inside :data:`JOURNAL_RC` (:func:`new_axes`); called with one,
    it draws there as it is."""

    def decorate(func: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(func)
        def wrapper(*args: Any, ax: Any = None, **kwargs: Any) -> Any:
            if ax is not None:
                return func(*args, ax=ax, **kwargs)
            with new_axes(None, width=width, height_in=height_in) as new:
                return func(*args, ax=new, **kwargs)

        return wrapper

    return decorate
