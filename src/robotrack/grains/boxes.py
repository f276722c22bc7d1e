"""Measurement boxes in mm (:class:`Box`), fixed in the image or moving with the robot
(:func:`follow_box`), and what they hold: count, medium area (the robot's silhouette
excluded), number density and area fraction (:func:`box_measure`; Delesse: the area
fraction of a planar section estimates the volume fraction), and the settled reference's
density pooled over frames (:func:`reference_density`) for ``phi/phi_o = (n/A) / (n_o/A_o)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import RobotrackError
from .robot import Robot
from .segmentation import Segmentation

__all__ = ["Box", "box_measure", "follow_box", "reference_density"]


@dataclass
class Box:
    """A rectangle in mm, possibly rotated.

    Attributes
    ----------
    cx, cy : float
        Centre, mm (image coordinates: x along the columns, y down the rows).
    length, width : float
        Size along and across its axis, mm.
    angle : float
        Rotation of its axis from +x, radians.

    Examples
    --------
    >>> from robotrack.grains import Box
    >>> box = Box.from_corners(1.0, 1.0, 5.0, 3.0)
    >>> (box.cx, box.cy, box.length, box.width)
    (3.0, 2.0, 4.0, 2.0)
    >>> box.contains([2.0, 6.0], [2.0, 2.0]).tolist()
    [True, False]
    >>> int(box.pixel_mask((40, 60), px_per_mm=10.0).sum())  # 41 x 21 pixel centres
    861
    """

    cx: float
    cy: float
    length: float
    width: float
    angle: float = 0.0

    @classmethod
    def from_corners(cls, x0: float, y0: float, x1: float, y1: float) -> Box:
        """The axis-aligned box with opposite corners ``(x0, y0)`` and ``(x1, y1)``, mm."""
        x0, x1 = sorted((x0, x1))
        y0, y1 = sorted((y0, y1))
        return cls((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, 0.0)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether the points ``(x, y)`` (mm) lie in the box (edges included): bool array."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        dx, dy = np.asarray(x) - self.cx, np.asarray(y) - self.cy
        u = dx * c + dy * s
        v = -dx * s + dy * c
        return (np.abs(u) <= self.length / 2) & (np.abs(v) <= self.width / 2)

    def corners(self) -> np.ndarray:
        """The four corners, mm: an array ``(4, 2)`` of ``(x, y)``."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        u = np.array([-1, 1, 1, -1]) * self.length / 2
        v = np.array([-1, -1, 1, 1]) * self.width / 2
        return np.column_stack([self.cx + u * c - v * s, self.cy + u * s + v * c])

    def pixel_mask(self, shape: tuple[int, int], px_per_mm: float) -> np.ndarray:
        """The pixels of a frame of ``shape`` (rows, columns) whose centres lie in the box,
        at ``px_per_mm`` (pixels per mm): a bool mask."""
        cs = self.corners() * px_per_mm
        r0 = max(0, int(math.floor(cs[:, 1].min())))
        r1 = min(shape[0], int(math.ceil(cs[:, 1].max())) + 1)
        c0 = max(0, int(math.floor(cs[:, 0].min())))
        c1 = min(shape[1], int(math.ceil(cs[:, 0].max())) + 1)
        mask = np.zeros(shape, bool)
        if r0 >= r1 or c0 >= c1:
            return mask
        yy, xx = np.mgrid[r0:r1, c0:c1]
        mask[r0:r1, c0:c1] = self.contains(xx / px_per_mm, yy / px_per_mm)
        return mask


def follow_box(robot: Robot, behind_mm: float, length_mm: float, width_mm: float) -> Box:
    """A box moving with the robot: centred ``behind_mm`` behind the head on its axis,
    ``length_mm`` along the axis and ``width_mm`` across it (mm), rotated with it.

    Examples
    --------
    >>> from robotrack.grains import Robot, follow_box
    >>> box = follow_box(Robot(head_mm=(20.0, 10.0), heading_rad=0.0), 5.0, 8.0, 4.0)
    >>> [float(v) for v in (box.cx, box.cy, box.length, box.width, box.angle)]
    [15.0, 10.0, 8.0, 4.0, 0.0]
    """
    ax = robot.axis
    cx = robot.head_mm[0] - behind_mm * ax[0]
    cy = robot.head_mm[1] - behind_mm * ax[1]
    return Box(cx, cy, length_mm, width_mm, robot.heading_rad)


def box_measure(
    seg: Segmentation,
    box_mask: np.ndarray,
    box: Box,
    *,
    px_per_mm: float,
    robot_mask: np.ndarray | None = None,
) -> dict[str, float]:
    """Count, medium area, number density and area fraction of grains in a box.

    A grain is counted when its centroid lies in the box (and not on the robot); the
    medium is the box less the robot's silhouette; the area fraction is the grains' pixels
    over the medium's.

    Parameters
    ----------
    seg : Segmentation
        Detections of the frame (:func:`robotrack.grains.segment_grains`).
    box_mask : numpy.ndarray of bool
        The box's pixels (pixel centres inside: :meth:`Box.pixel_mask`).
    box : Box
        The box (mm), for counting centroids.
    px_per_mm : float
        Image scale, pixels per mm.
    robot_mask : numpy.ndarray of bool, optional
        The robot's silhouette, excluded from the medium.

    Returns
    -------
    dict
        ``n_grains`` (count), ``medium_area_mm2`` (mm²), ``number_density_mm2`` (per mm²;
        NaN for an empty medium) and ``area_fraction`` (dimensionless).

    Examples
    --------
    >>> from robotrack.grains import Box, box_measure, segment_grains
    >>> from robotrack.synth import render_grains
    >>> res = render_grains(n_frames=1, px_per_mm=12.0, width=240, height=160, phi=0.5,
    ...                     robot=False, burrow=False, seed=3)
    >>> frame = next(iter(res.frames()))
    >>> seg = segment_grains(frame, px_per_mm=12.0, min_radius_mm=0.125, max_radius_mm=1.3)
    >>> box = Box.from_corners(2.0, 2.0, 18.0, 11.0)
    >>> m = box_measure(seg, box.pixel_mask(frame.shape, 12.0), box, px_per_mm=12.0)
    >>> list(m)
    ['n_grains', 'medium_area_mm2', 'number_density_mm2', 'area_fraction']
    >>> 0.4 < m["area_fraction"] < 0.6
    True
    """
    medium = box_mask if robot_mask is None else box_mask & ~robot_mask
    npx = int(np.count_nonzero(medium))
    area = npx / px_per_mm**2
    g = seg.grains
    x = g["x_px"].to_numpy() / px_per_mm
    y = g["y_px"].to_numpy() / px_per_mm
    inside = box.contains(x, y)
    if robot_mask is not None and len(x):
        ix = np.clip(np.rint(g["x_px"].to_numpy()).astype(int), 0, box_mask.shape[1] - 1)
        iy = np.clip(np.rint(g["y_px"].to_numpy()).astype(int), 0, box_mask.shape[0] - 1)
        inside &= ~robot_mask[iy, ix]
    count = int(inside.sum())
    frac = float(np.count_nonzero(seg.grain_mask & medium)) / npx if npx else float("nan")
    return {
        "n_grains": count,
        "medium_area_mm2": area,
        "number_density_mm2": count / area if area > 0 else float("nan"),
        "area_fraction": frac,
    }


def reference_density(measures: Sequence[dict[str, float]]) -> tuple[float, float]:
    """Number density and area fraction of a settled reference, pooled over its frames.

    Parameters
    ----------
    measures : sequence of dict
        :func:`box_measure` of each frame.

    Returns
    -------
    (float, float)
        The number density (total count over total medium area, per mm²) and the area
        fraction (the frames' weighted by their medium areas, dimensionless).

    Raises
    ------
    RobotrackError
        No grains, or no medium area, in the reference's region.

    Examples
    --------
    >>> from robotrack.grains import reference_density
    >>> reference_density([{"n_grains": 30, "medium_area_mm2": 100.0, "area_fraction": 0.5},
    ...                    {"n_grains": 10, "medium_area_mm2": 100.0, "area_fraction": 0.3}])
    (0.2, 0.4)
    """
    n = sum(m["n_grains"] for m in measures)
    a = sum(m["medium_area_mm2"] for m in measures)
    if a <= 0 or n == 0:
        raise RobotrackError("the reference has no grains in its region")
    af = sum(m["area_fraction"] * m["medium_area_mm2"] for m in measures) / a
    return n / a, af
