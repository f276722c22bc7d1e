"""The robot in a laser-sheet frame: its dark silhouette found in the detection's dark mask
(:func:`find_robot`), rebuilt from its centre line and known half widths (the silhouette
model), or its head and heading taken from a back-lit track (:func:`robot_from_track`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd

from ._morphology import _ellipse
from .segmentation import Segmentation

__all__ = ["Robot", "find_robot", "robot_from_track"]


@dataclass
class Robot:
    """The robot in one frame.

    Attributes
    ----------
    head_mm : (float, float)
        The head's position ``(x, y)``, mm (the front end of the magnet).
    heading_rad : float
        The direction the head points to, radians from +x (image coordinates: +y down).
    mask : numpy.ndarray of bool, optional
        Its silhouette, frame-sized (None when taken from a track).
    """

    head_mm: tuple[float, float]
    heading_rad: float
    mask: np.ndarray | None = None

    @property
    def axis(self) -> np.ndarray:
        """The unit vector of the heading, ``(cos, sin)``."""
        return np.array([math.cos(self.heading_rad), math.sin(self.heading_rad)])


def find_robot(
    seg: Segmentation,
    *,
    px_per_mm: float,
    body_half_width_mm: float,
    min_area_mm2: float,
    head_half_width_mm: float = 1.5,
    previous: Robot | None = None,
    model: dict[str, float] | None = None,
) -> Robot | None:
    """Find the robot as the largest dark region thick enough to hold its body.

    The dark mask is opened with a disc of 90 % of the body's half width (pixels of fluid
    between settled grains do not survive, the robot's body does); the largest remaining
    region of at least ``min_area_mm2`` is the silhouette. Its thick part (inscribed radius
    at least 80 % of ``head_half_width_mm``: the magnet and the neck) gives the head: the
    front end of the thick part along the silhouette's long axis; the heading points from the
    silhouette's centroid towards the thick part (with ``previous`` given, it keeps the
    previous frame's sense). With ``model`` (``length_mm``, ``head_length_mm``,
    ``neck_length_mm``, ``head_half_width_mm``, ``neck_half_width_mm``) the silhouette is
    rebuilt from its centre line and those half widths, so that voids of a burrow next to
    the body are not taken for the robot, and a dark region is taken for the robot only if
    it is long (extent along its axis at least 35 % of the length) and the rebuilt
    silhouette, shrunk by 1.5 px, is at least 92 % dark, its head and neck too (a winding
    chain of voids in a loose bed is not).

    Parameters
    ----------
    seg : Segmentation
        The frame's detections (its ``dark_mask``).
    px_per_mm : float
        Image scale, pixels per mm.
    body_half_width_mm : float
        Half the elastic body's diameter, mm.
    min_area_mm2 : float
        Least area of a dark region to be the robot, mm².
    head_half_width_mm : float
        Half the magnet's diameter, mm.
    previous : Robot, optional
        The robot in the previous frame (keeps the heading's sense).
    model : dict, optional
        The robot's lengths and half widths, mm (keys above) for the silhouette model.

    Returns
    -------
    Robot or None
        ``None`` when no region is large enough (or, with ``model``, none is the robot).

    Examples
    --------
    >>> import math
    >>> from robotrack.grains import find_robot, segment_grains
    >>> from robotrack.synth import render_grains
    >>> res = render_grains(n_frames=1, px_per_mm=12.0, width=480, height=220, seed=5)
    >>> seg = segment_grains(next(iter(res.frames())), px_per_mm=12.0, min_radius_mm=0.125,
    ...                      max_radius_mm=1.3)
    >>> rob = find_robot(seg, px_per_mm=12.0, body_half_width_mm=0.815, min_area_mm2=13.0)
    >>> hx, hy = res.truth["frames"][0]["robot"]["head_mm"]
    >>> math.hypot(rob.head_mm[0] - hx, rob.head_mm[1] - hy) < 3.0  # mm
    True
    """
    dark_mask = seg.dark_mask
    dark = dark_mask.astype(np.uint8)
    rad = max(1, int(0.9 * body_half_width_mm * px_per_mm))
    k = max(1, rad // 4)
    h, w = dark.shape
    small = cv2.resize(dark, (max(1, w // k), max(1, h // k)), interpolation=cv2.INTER_AREA)
    opened = cv2.morphologyEx(small, cv2.MORPH_OPEN, _ellipse(max(1, rad // k)))
    nlab, lab, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    if nlab <= 1:
        return None
    areas = stats[1:, cv2.CC_STAT_AREA] * (k * k) / px_per_mm**2
    length = float(model["length_mm"]) if model is not None else None
    # (each region is worked on in its bounding box at full resolution, with a margin of
    # background: the up-sampling's dilation, and the distance transform's nearest
    # background pixel, stay inside it)
    grow = max(1, k // 2) + 2
    mask = win = None
    for best in np.argsort(-areas)[:5] + 1:
        area = areas[best - 1]
        if area < min_area_mm2:
            break
        comp = (lab == best).astype(np.uint8)
        if k > 1:
            comp = cv2.resize(comp, (w, h), interpolation=cv2.INTER_NEAREST)
        bx, by, bw, bh = cv2.boundingRect(comp)
        x0, y0 = max(0, bx - grow), max(0, by - grow)
        x1, y1 = min(w, bx + bw + grow), min(h, by + bh + grow)
        comp = comp[y0:y1, x0:x1]
        if k > 1:
            comp = cv2.dilate(comp, _ellipse(max(1, k // 2)))
        cand = comp.astype(bool) & dark_mask[y0:y1, x0:x1]
        ys, xs = np.nonzero(cand)
        if len(xs) < 10:
            continue
        pts = np.column_stack([xs + x0, ys + y0]).astype(float)
        c = pts.mean(axis=0)
        evals, evecs = np.linalg.eigh(np.cov((pts - c).T))
        axis = evecs[:, int(np.argmax(evals))]
        extent = float(np.ptp((pts - c) @ axis)) / px_per_mm
        # a long body (the model's coverage test below rejects chains of voids)
        if length is not None and extent < 0.35 * length:
            continue
        mask, win = cand, (y0, x0)
        break
    if mask is None:
        return None
    y0, x0 = win
    # the thick part (magnet and neck): inscribed radius near the head's half width
    padded = np.pad(mask.astype(np.uint8), 1)  # the frame's edge is not inside the robot
    inside = cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1]
    thick_thr = 0.8 * head_half_width_mm * px_per_mm
    thick = inside >= thick_thr
    if not thick.any():
        if model is not None:
            return None  # no magnet-sized part: not the robot
        thick = inside >= 0.8 * float(inside.max())
    ty, tx = np.nonzero(thick)
    tpts = np.column_stack([tx + x0, ty + y0]).astype(float)
    if previous is not None:
        sense = 1.0 if float(axis @ previous.axis) >= 0 else -1.0
    else:
        sense = 1.0 if float((tpts.mean(axis=0) - c) @ axis) >= 0 else -1.0
    axis = axis * sense
    # the head: the front end of the thick part, where the magnet's centre line ends
    proj = (tpts - c) @ axis
    front = tpts[proj >= proj.max() - 1.0].mean(axis=0)
    head_px = front + axis * (0.2 * thick_thr)
    if model is not None:
        full = _model_mask(
            mask, inside, (y0, x0), head_px, axis, px_per_mm, body_half_width_mm, model, dark_mask
        )
        if full is None:
            return None
    else:
        full = _in_frame(mask, win, (h, w))
    return Robot(
        head_mm=(float(head_px[0] / px_per_mm), float(head_px[1] / px_per_mm)),
        heading_rad=float(math.atan2(axis[1], axis[0])),
        mask=full,
    )


def _in_frame(window: np.ndarray, origin: tuple[int, int], shape: tuple[int, int]) -> np.ndarray:
    """A frame-sized bool mask (``shape``) holding ``window`` at ``origin`` (row, column)."""
    y0, x0 = origin
    full = np.zeros(shape, bool)
    full[y0 : y0 + window.shape[0], x0 : x0 + window.shape[1]] = window
    return full


def _model_mask(
    mask: np.ndarray,
    inside: np.ndarray,
    origin: tuple[int, int],
    head_px: np.ndarray,
    axis: np.ndarray,
    ppm: float,
    body_half_mm: float,
    model: dict[str, float],
    dark_mask: np.ndarray,
) -> np.ndarray | None:
    """The robot's silhouette (frame-sized) rebuilt from its centre line and known half
    widths.

    Voids of the bed next to the body merge into the dark region; the centre line (the
    lateral median of the silhouette's core in 1-mm steps behind the head) with the robot's
    half widths (magnet, neck, body) keeps only the robot, so a burrow stays medium.
    ``mask`` and ``inside`` (its distance transform) are the dark region's window of the
    frame at ``origin`` (row, column); ``dark_mask`` is the frame's.
    """
    y0, x0 = origin
    hh, ww = dark_mask.shape
    core = inside >= 0.8 * body_half_mm * ppm
    cy, cx = np.nonzero(core & mask)
    if len(cx) < 5:
        return _in_frame(mask, origin, (hh, ww))
    lat = np.array([-axis[1], axis[0]])
    rel = np.column_stack([cx + x0, cy + y0]) - head_px
    u = -(rel @ axis) / ppm  # distance behind the head, mm
    v = (rel @ lat) / ppm
    length = float(model["length_mm"])
    edges = np.arange(0.0, length + 1.0, 1.0)
    idx = np.digitize(u, edges) - 1
    ok = (idx >= 0) & (idx < len(edges) - 1)
    # (the median of each 1-mm bin: its values sorted, the middle one or the mean of the
    # middle two, as numpy.median)
    bins, vals = idx[ok], v[ok]
    order = np.lexsort((vals, bins))
    bins, vals = bins[order], vals[order]
    ks, first, counts = np.unique(bins, return_index=True, return_counts=True)
    if not len(ks):
        return _in_frame(mask, origin, (hh, ww))
    lo = vals[first + (counts - 1) // 2]
    hi = vals[first + counts // 2]
    lats = np.where(counts % 2 == 1, lo, (lo + hi) / 2.0)
    centres = 0.5 * (edges[ks] + edges[ks + 1])
    s = np.arange(0.0, min(length, centres.max() + 0.5) + 1e-9, 0.25)
    vs = np.interp(s, centres, lats)
    vs[s < 1.0] = 0.0
    head_len = float(model["head_length_mm"])
    neck_len = float(model["neck_length_mm"])
    half = np.where(
        s <= head_len,
        model["head_half_width_mm"],
        np.where(s <= head_len + neck_len, model["neck_half_width_mm"], body_half_mm),
    )
    pts = head_px[None, :] - np.outer(s * ppm, axis) + np.outer(vs * ppm, lat)
    # drawn in the window of the frame that holds the model and the dark region (the
    # circles' centres and radii in 1/16 px, as drawn in the whole frame)
    reach = float(half.max()) * ppm + 3.0
    wx0 = max(0, min(x0, math.floor(pts[:, 0].min() - reach)))
    wy0 = max(0, min(y0, math.floor(pts[:, 1].min() - reach)))
    wx1 = min(ww, max(x0 + mask.shape[1], math.ceil(pts[:, 0].max() + reach) + 1))
    wy1 = min(hh, max(y0 + mask.shape[0], math.ceil(pts[:, 1].max() + reach) + 1))
    out = np.zeros((wy1 - wy0, wx1 - wx0), np.uint8)
    body = np.zeros((wy1 - wy0, wx1 - wx0), np.uint8)
    front_len = float(model["head_length_mm"]) + float(model["neck_length_mm"])
    for (x, y), h, sk in zip(pts, half, s):
        c = (round(x * 16) - 16 * wx0, round(y * 16) - 16 * wy0)
        cv2.circle(out, c, round((h * ppm + 1.0) * 16), 1, -1, shift=4)
        inner_r = round(max(h * ppm - 1.5, 1.0) * 16)
        cv2.circle(body, c, inner_r, 2 if sk <= front_len else 1, -1, shift=4)
    # the robot is dark all over: its model silhouette (shrunk by the blur) must be dark,
    # the head and neck above all; a winding chain of voids is not
    inner = body > 0
    front = body == 2
    if not inner.any() or not front.any():
        return None
    dark = dark_mask[wy0:wy1, wx0:wx1]
    if dark[inner].mean() < 0.92 or dark[front].mean() < 0.92:
        return None
    # (the model's pixels in the dark region: its window lies inside the drawing's)
    mh, mw = mask.shape
    drawn = out[y0 - wy0 : y0 - wy0 + mh, x0 - wx0 : x0 - wx0 + mw].astype(bool)
    return _in_frame(drawn & mask, origin, (hh, ww))


def robot_from_track(track: pd.DataFrame, frame: int) -> Robot | None:
    """The robot's head and heading in one frame from a back-lit track (``frames.csv``).

    Parameters
    ----------
    track : pandas.DataFrame
        ``frames.csv`` of ``robotrack track``: ``frame``, ``head_x_mm``, ``head_y_mm``,
        ``tail_x_mm``, ``tail_y_mm`` (mm); the heading points from the tail to the head.
    frame : int
        The frame's index.

    Returns
    -------
    Robot or None
        Without a mask; ``None`` when the frame is missing or was not tracked.

    Examples
    --------
    >>> import pandas as pd
    >>> from robotrack.grains import robot_from_track
    >>> track = pd.DataFrame({"frame": [0], "head_x_mm": [30.0], "head_y_mm": [10.0],
    ...                       "tail_x_mm": [0.0], "tail_y_mm": [10.0]})
    >>> rob = robot_from_track(track, 0)
    >>> rob.head_mm, rob.heading_rad
    ((30.0, 10.0), 0.0)
    >>> robot_from_track(track, 1) is None
    True
    """
    row = track[track["frame"] == frame]
    if row.empty:
        return None
    r = row.iloc[0]
    vals = [r.get(k) for k in ("head_x_mm", "head_y_mm", "tail_x_mm", "tail_y_mm")]
    if any(v is None or not np.isfinite(v) for v in vals):
        return None
    hx, hy, tx, ty = (float(v) for v in vals)
    return Robot(head_mm=(hx, hy), heading_rad=math.atan2(hy - ty, hx - tx), mask=None)
