"""Figures for the campaign stage (see robotrack.plots)."""

from __future__ import annotations

__all__: list[str] = []
