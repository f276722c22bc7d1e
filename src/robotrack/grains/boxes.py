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
    """A rectangle in mm: centre, size along/across, rotation (radians from +x)."""

    cx: float
    cy: float
    length: float
    width: float
    angle: float = 0.0

    @classmethod
    def from_corners(cls, x0: float, y0: float, x1: float, y1: float) -> Box:
        x0, x1 = sorted((x0, x1))
        y0, y1 = sorted((y0, y1))
        return cls((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, 0.0)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.angle), math.sin(self.angle)
        dx, dy = np.asarray(x) - self.cx, np.asarray(y) - self.cy
        u = dx * c + dy * s
        v = -dx * s + dy * c
        return (np.abs(u) <= self.length / 2) & (np.abs(v) <= self.width / 2)

    def corners(self) -> np.ndarray:
        c, s = math.cos(self.angle), math.sin(self.angle)
        u = np.array([-1, 1, 1, -1]) * self.length / 2
        v = np.array([-1, -1, 1, 1]) * self.width / 2
        return np.column_stack([self.cx + u * c - v * s, self.cy + u * s + v * c])

    def pixel_mask(self, shape: tuple[int, int], px_per_mm: float) -> np.ndarray:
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
    """A box centred ``behind_mm`` behind the head on the robot's axis, oriented with it."""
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

    Parameters
    ----------
    seg : Segmentation
        Detections of the frame.
    box_mask : numpy.ndarray of bool
        The box's pixels (pixel centres inside).
    box : Box
        The box (mm), for counting centroids.
    px_per_mm : float
        Image scale, pixels per mm.
    robot_mask : numpy.ndarray of bool, optional
        The robot's silhouette, excluded from the medium.

    Returns
    -------
    dict
        ``n_grains``, ``medium_area_mm2``, ``number_density_mm2`` (per mm²) and
        ``area_fraction`` (dimensionless).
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
    """Number density (per mm²) and area fraction of a settled reference, pooled over frames
    (total count over total area; area fractions weighted by area)."""
    n = sum(m["n_grains"] for m in measures)
    a = sum(m["medium_area_mm2"] for m in measures)
    if a <= 0 or n == 0:
        raise RobotrackError("the reference has no grains in its region")
    af = sum(m["area_fraction"] * m["medium_area_mm2"] for m in measures) / a
    return n / a, af
