"""The phi map (:class:`PhiMap`): grain counts, medium area and grain area accumulated over
frames on a grid of cells in mm, fixed in the image or in the robot's frame (origin at the
head, x along the heading), and its table (``phi_map.csv``)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from ._kernels import _NO_MASK, _nb_count_cells, _nb_map_bins, _nb_map_cells
from .segmentation import Segmentation

__all__ = ["PhiMap"]


class PhiMap:
    """Accumulates counts and medium area on a grid (mm) in the robot's or image's frame.

    Parameters
    ----------
    x_range_mm, y_range_mm : (float, float)
        Extent of the grid, mm (in the robot's frame: x along the heading from the head,
        negative behind; y across, to the robot's left in image coordinates).
    cell_mm : float
        Cell size, mm.

    Examples
    --------
    >>> from robotrack.grains import PhiMap, segment_grains
    >>> from robotrack.synth import render_grains
    >>> res = render_grains(n_frames=1, px_per_mm=12.0, width=240, height=160, phi=0.5,
    ...                     robot=False, burrow=False, seed=3)
    >>> seg = segment_grains(next(iter(res.frames())), px_per_mm=12.0, min_radius_mm=0.125,
    ...                      max_radius_mm=1.3)
    >>> pmap = PhiMap((0.0, 20.0), (0.0, 12.0), 4.0)
    >>> pmap.add(seg, px_per_mm=12.0)
    >>> table = pmap.table(reference_density_mm2=None)
    >>> len(table), float(table["medium_area_mm2"].iloc[0])  # 5 x 3 cells of 16 mm²
    (15, 16.0)
    """

    def __init__(
        self, x_range_mm: tuple[float, float], y_range_mm: tuple[float, float], cell_mm: float
    ) -> None:
        self.x_edges = np.arange(x_range_mm[0], x_range_mm[1] + 1e-9, cell_mm)
        self.y_edges = np.arange(y_range_mm[0], y_range_mm[1] + 1e-9, cell_mm)
        shape = (len(self.y_edges) - 1, len(self.x_edges) - 1)
        self.count = np.zeros(shape)
        self.area_px = np.zeros(shape)
        self.grain_px = np.zeros(shape)
        self.frames = np.zeros(shape)
        self.cell = cell_mm
        # (frame shape and scale, area per cell, cell of each subsampled pixel) of the last
        # frame added in image coordinates
        self._static: tuple[Any, Any, Any] = (None, None, None)

    def _bin(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        iu = np.floor((u - self.x_edges[0]) / self.cell).astype(np.int64)
        iv = np.floor((v - self.y_edges[0]) / self.cell).astype(np.int64)
        nx, ny = self.count.shape[1], self.count.shape[0]
        ok = (iu >= 0) & (iu < nx) & (iv >= 0) & (iv < ny)
        return np.where(ok, iv * nx + iu, -1)

    def add(
        self,
        seg: Segmentation,
        *,
        px_per_mm: float,
        origin_mm: tuple[float, float] = (0.0, 0.0),
        angle: float = 0.0,
        robot_mask: np.ndarray | None = None,
    ) -> None:
        """Add one frame's grains and medium.

        Parameters
        ----------
        seg : Segmentation
            The frame's detections.
        px_per_mm : float
            Image scale, pixels per mm.
        origin_mm : (float, float)
            The grid's origin in the image, mm (the robot's head; 0, 0 for a grid fixed in
            the image).
        angle : float
            The grid's x axis from the image's +x, radians (the robot's heading, or 0).
        robot_mask : numpy.ndarray of bool, optional
            The robot's silhouette, not medium.
        """
        c, s = math.cos(angle), math.sin(angle)
        step = 2
        size = self.count.size
        if angle == 0.0 and tuple(origin_mm) == (0.0, 0.0) and robot_mask is None:
            # a grid fixed in the image: the pixels' cells are the same in every frame
            key = (seg.grain_mask.shape, float(px_per_mm))
            if self._static[0] != key:
                cells = _nb_map_cells(
                    seg.grain_mask.shape,
                    step,
                    float(px_per_mm),
                    float(self.x_edges[0]),
                    float(self.y_edges[0]),
                    float(self.cell),
                    self.count.shape[1],
                    self.count.shape[0],
                )
                area0 = np.bincount(cells[cells >= 0], minlength=size).astype(float)
                self._static = (key, area0, cells)
            _, area0, cells = self._static
            area = area0.copy()
            gpx = _nb_count_cells(seg.grain_mask, step, cells, size)
        else:
            # every second pixel in each direction, binned in one compiled pass
            area, gpx = _nb_map_bins(
                seg.grain_mask,
                _NO_MASK if robot_mask is None else robot_mask,
                step,
                float(px_per_mm),
                float(origin_mm[0]),
                float(origin_mm[1]),
                c,
                s,
                float(self.x_edges[0]),
                float(self.y_edges[0]),
                float(self.cell),
                self.count.shape[1],
                self.count.shape[0],
            )
        area *= step * step
        g = seg.grains
        gx = g["x_px"].to_numpy() / px_per_mm - origin_mm[0]
        gy = g["y_px"].to_numpy() / px_per_mm - origin_mm[1]
        gi = self._bin(gx * c + gy * s, -gx * s + gy * c)
        cnt = np.bincount(gi[gi >= 0], minlength=size).astype(float)
        self.area_px += area.reshape(self.count.shape)
        self.grain_px += (gpx * step * step).reshape(self.count.shape)
        self.count += cnt.reshape(self.count.shape)
        self.frames += (area > 0).reshape(self.count.shape)
        self._ppm = px_per_mm

    def table(self, reference_density_mm2: float | None) -> pd.DataFrame:
        """The map as a table with :data:`robotrack.grains.MAP_COLUMNS` (one row per cell):
        cell centre ``x_mm``, ``y_mm``; ``n_grains`` (summed over frames);
        ``medium_area_mm2`` (mm², summed); ``number_density_mm2`` (per mm²);
        ``area_fraction``; ``phi_over_phi_o`` (the density over ``reference_density_mm2``,
        per mm², NaN without it); ``n_frames`` (frames with medium in the cell)."""
        ppm = getattr(self, "_ppm", 1.0)
        xc = 0.5 * (self.x_edges[:-1] + self.x_edges[1:])
        yc = 0.5 * (self.y_edges[:-1] + self.y_edges[1:])
        X, Y = np.meshgrid(xc, yc)
        area = self.area_px / ppm**2
        with np.errstate(invalid="ignore", divide="ignore"):
            dens = np.where(area > 0, self.count / area, np.nan)
            af = np.where(self.area_px > 0, self.grain_px / self.area_px, np.nan)
        ratio = (
            dens / reference_density_mm2 if reference_density_mm2 else np.full_like(dens, np.nan)
        )
        return pd.DataFrame(
            {
                "x_mm": X.ravel(),
                "y_mm": Y.ravel(),
                "n_grains": self.count.ravel(),
                "medium_area_mm2": area.ravel(),
                "number_density_mm2": dens.ravel(),
                "area_fraction": af.ravel(),
                "phi_over_phi_o": ratio.ravel(),
                "n_frames": self.frames.ravel().astype(int),
            }
        )
