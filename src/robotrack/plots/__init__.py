"""Figures. Every function takes ``ax=None`` (a new figure when omitted) and returns the Axes.

Submodules: :mod:`.track` (shapes, the curtain plot, tail displacement, contact sheet, and
:func:`.track.track_figures`, every figure of a run), :mod:`.kymograph` (curvature and
lateral displacement against arc length and time), :mod:`.grains` (detections,
time-averaged image, phi/phi_o series and map), :mod:`.model` (Re, forces, measured vs model
speeds) and :mod:`.campaign` (the paper's Fig. 3 over a campaign, shape overlays, a
condition's kymograph).

A figure a function creates itself is sized for a journal column (3.35 in, 7–8 pt text;
:mod:`._style`); a figure is written to disk only by :func:`._save.save_figure` (PNG, PDF
with TrueType fonts embedded, SVG with text as paths), at :data:`._style.PNG_DPI` for PNGs of
column-sized figures.
"""

from __future__ import annotations

__all__: list[str] = []
