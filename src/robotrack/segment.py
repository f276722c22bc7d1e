"""Segmentation of the robot in a background-normalised darkness image.

Pure functions over numpy arrays (OpenCV does the pixel work):

* :func:`auto_thresholds` picks a hysteresis pair on the darkness (0 = back-light): the low
  threshold outlines the silhouette, the high one certifies that a component is a real dark
  body and not noise. Both sit well above the noise (a robust MAD estimate) and, because the
  body of the robot is translucent and fainter than the magnet, are set relative to the
  *body* contrast (the median darkness of everything clearly above the noise, which is
  mostly body), not the magnet's.
* :func:`segment` labels the low mask (8-connected), discards components too small or never
  reaching the high threshold (noise, debris, bead texture), and chooses the robot by size
  and by continuity with the previous position. Holes in the chosen silhouette are filled;
  their area is reported (a large hole means the body touches itself).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Segmentation", "Thresholds", "auto_thresholds", "noise_sigma", "segment"]


@dataclass(frozen=True)
class Thresholds:
    """Hysteresis thresholds on the darkness (dimensionless, 0 = back-light)."""

    low: float
    high: float
    noise: float
    body_contrast: float


@dataclass
class Segmentation:
    """The chosen silhouette.

    Attributes
    ----------
    mask : ndarray of bool
        Filled silhouette in the tight box ``box`` (holes filled).
    box : tuple of int
        ``(row0, col0, row1, col1)`` of ``mask`` in the coordinates of the input image.
    area_px : int
        Silhouette area before hole filling, pixels.
    hole_area_px : int
        Area of the filled holes, pixels.
    centroid : tuple of float
        ``(x, y)`` = (column, row) of the silhouette's centroid, pixels.
    touches_edge : bool
        The silhouette touches the edge of the input image.
    n_candidates : int
        Number of components that passed the size and contrast tests.
    """

    mask: np.ndarray
    box: tuple[int, int, int, int]
    area_px: int
    hole_area_px: int
    centroid: tuple[float, float]
    touches_edge: bool
    n_candidates: int


def noise_sigma(dark: np.ndarray, *, step: int = 2) -> float:
    """Robust noise level of a darkness image (MAD of the values, dimensionless).

    The back-light dominates the image, so the median absolute deviation of all pixels is
    the noise of the background.
    """
    v = dark[::step, ::step].ravel()
    med = np.median(v)
    return float(1.4826 * np.median(np.abs(v - med)))


def _otsu(values: np.ndarray) -> float:
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < 1e-6:
        return hi
    q = np.round((values - lo) / (hi - lo) * 255).astype(np.uint8).reshape(1, -1)
    t, _ = cv2.threshold(q, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    return lo + float(t) / 255 * (hi - lo)


def auto_thresholds(
    dark: np.ndarray,
    *,
    floor: float = 0.03,
    noise_k_low: float = 5.0,
    noise_k_high: float = 8.0,
    body_fraction: float = 0.4,
) -> Thresholds:
    """Automatic hysteresis thresholds from a darkness image containing the robot.

    Parameters
    ----------
    dark : ndarray (h, w)
        Darkness (dimensionless) of a frame or a region around the robot, already smoothed
        as it will be when segmenting.
    floor : float
        Smallest allowed low threshold (dimensionless).
    noise_k_low, noise_k_high : float
        The thresholds are at least this many noise standard deviations.
    body_fraction : float
        The low threshold is at least this fraction of the body contrast.

    Returns
    -------
    Thresholds
    """
    sigma = max(noise_sigma(dark), 1e-4)
    v = dark[::2, ::2].ravel()
    # Everything clearly above the noise: robot (mostly body, the magnet is short) and
    # little else. Its median is the *body* contrast even when the magnet is much darker
    # (Otsu alone would then split magnet from body and lose the faint body).
    fg = v[v > max(noise_k_high * sigma, floor)]
    if fg.size:
        body = float(np.median(fg))
    else:
        body = max(_otsu(np.clip(v, -1.0, 1.0)), noise_k_low * sigma, floor)
    low = max(floor, noise_k_low * sigma, body_fraction * body)
    high = max(low * 1.25, noise_k_high * sigma)
    return Thresholds(low=low, high=high, noise=sigma, body_contrast=body)


def segment(
    dark: np.ndarray,
    thresholds: Thresholds,
    *,
    min_area_px: float,
    max_area_px: float = np.inf,
    previous: tuple[float, float] | None = None,
    previous_area_px: float | None = None,
    max_jump_px: float = np.inf,
) -> Segmentation | None:
    """Choose the robot's silhouette in a darkness image.

    Parameters
    ----------
    dark : ndarray of float32 (h, w)
        Darkness (dimensionless), smoothed.
    thresholds : Thresholds
        From :func:`auto_thresholds`.
    min_area_px, max_area_px : float
        Plausible silhouette area range, pixels.
    previous : (x, y), optional
        Centroid of the robot in the previous frame in this image's pixel coordinates.
    previous_area_px : float, optional
        Its silhouette area, pixels.
    max_jump_px : float
        A candidate farther than this from ``previous`` is rejected, pixels.

    Returns
    -------
    Segmentation or None
        ``None`` when no component qualifies (no robot).
    """
    low = (dark > thresholds.low).view(np.uint8)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(low, connectivity=8)
    if n <= 1:
        return None
    areas = stats[1:, cv2.CC_STAT_AREA].astype(float)
    ok = (areas >= min_area_px) & (areas <= max_area_px)
    if previous is not None and np.isfinite(max_jump_px):
        dist = np.hypot(cents[1:, 0] - previous[0], cents[1:, 1] - previous[1])
        ok &= dist <= max_jump_px
    idx = np.flatnonzero(ok) + 1
    if idx.size == 0:
        return None
    # Contrast test: the component must reach the high threshold somewhere.
    good = []
    for i in idx:
        x, y, w, h = stats[i, :4]
        sub = labels[y : y + h, x : x + w] == i
        if float(dark[y : y + h, x : x + w][sub].max()) > thresholds.high:
            good.append(i)
    if not good:
        return None
    good = np.asarray(good)
    score = stats[good, cv2.CC_STAT_AREA].astype(float)
    if previous is not None:
        d = np.hypot(cents[good, 0] - previous[0], cents[good, 1] - previous[1])
        scale = np.sqrt(previous_area_px) if previous_area_px else 10.0
        score = score * np.exp(-((d / (2.0 * scale)) ** 2))
        if previous_area_px:
            ratio = stats[good, cv2.CC_STAT_AREA] / previous_area_px
            score = score * np.exp(-(np.log(ratio) ** 2) / 0.5)
    best = int(good[int(np.argmax(score))])
    x, y, w, h = (int(v) for v in stats[best, :4])
    sub = (labels[y : y + h, x : x + w] == best).astype(np.uint8)
    area = int(stats[best, cv2.CC_STAT_AREA])
    filled = _fill_holes(sub)
    hole = int(filled.sum()) - area
    H, W = dark.shape
    edge = x == 0 or y == 0 or x + w >= W or y + h >= H
    return Segmentation(
        mask=filled.astype(bool),
        box=(y, x, y + h, x + w),
        area_px=area,
        hole_area_px=hole,
        centroid=(float(cents[best, 0]), float(cents[best, 1])),
        touches_edge=bool(edge),
        n_candidates=len(good),
    )


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    """Fill the holes of a binary uint8 mask (flood fill of the outside from a border)."""
    h, w = mask.shape
    pad = np.zeros((h + 2, w + 2), np.uint8)
    pad[1:-1, 1:-1] = mask
    ff = pad.copy()
    cv2.floodFill(ff, np.zeros((h + 4, w + 4), np.uint8), (0, 0), 1)
    holes = ff[1:-1, 1:-1] == 0
    return (mask.astype(bool) | holes).astype(np.uint8)
