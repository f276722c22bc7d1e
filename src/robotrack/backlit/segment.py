"""Segmentation of the robot in a background-normalised darkness image.

Pure functions over numpy arrays (OpenCV does the pixel work):

* :func:`auto_thresholds` picks a hysteresis pair on the darkness (0 = back-light): the low
  threshold outlines the silhouette, the high one certifies that a component is a real dark
  body and not noise. Both sit well above the noise (a robust MAD estimate) and, because the
  body of the robot is translucent and fainter than the magnet, are set relative to the
  *body* contrast (the median darkness of everything clearly above the noise, which is
  mostly body), not the magnet's.
* :func:`segment` takes the 8-connected components of the low mask by their outer contours
  (``cv2.findContours``; each filled inside its bounding box), discards components too
  small or never reaching the high threshold (noise, debris, bead texture), and chooses the
  robot by size and by continuity with the previous position. Holes in the chosen
  silhouette are filled (it is its outer contour, filled); their area is reported (a large
  hole means the body touches itself).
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
    # Outer contours of the 8-connected components (cheaper than labelling with
    # statistics); each candidate is filled from its contour inside its bounding box.
    contours, _ = cv2.findContours(low, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cands = []  # (area, x, y, w, h, filled, centroid)
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        if w * h < min_area_px:
            continue
        filled = np.zeros((h, w), np.uint8)
        cv2.drawContours(filled, [c], -1, 1, thickness=cv2.FILLED, offset=(-x, -y))
        inside = cv2.bitwise_and(filled, low[y : y + h, x : x + w])
        area = cv2.countNonZero(inside)
        if area < min_area_px or area > max_area_px:
            continue
        # contrast test: the component must reach the high threshold somewhere
        if cv2.minMaxLoc(dark[y : y + h, x : x + w], mask=inside)[1] <= thresholds.high:
            continue
        m = cv2.moments(inside, binaryImage=True)
        cent = (x + m["m10"] / m["m00"], y + m["m01"] / m["m00"])
        if previous is not None and np.isfinite(max_jump_px):
            if np.hypot(cent[0] - previous[0], cent[1] - previous[1]) > max_jump_px:
                continue
        cands.append((area, x, y, w, h, filled, cent))
    if not cands:
        return None
    areas = np.array([c[0] for c in cands], float)
    cents = np.array([c[6] for c in cands], float)
    score = areas.copy()
    if previous is not None:
        d = np.hypot(cents[:, 0] - previous[0], cents[:, 1] - previous[1])
        scale = np.sqrt(previous_area_px) if previous_area_px else 10.0
        score = score * np.exp(-((d / (2.0 * scale)) ** 2))
        if previous_area_px:
            score = score * np.exp(-(np.log(areas / previous_area_px) ** 2) / 0.5)
    area, x, y, w, h, filled, cent = cands[int(np.argmax(score))]
    hole = cv2.countNonZero(filled) - area
    H, W = dark.shape
    edge = x == 0 or y == 0 or x + w >= W or y + h >= H
    return Segmentation(
        mask=filled.astype(bool),
        box=(y, x, y + h, x + w),
        area_px=int(area),
        hole_area_px=int(hole),
        centroid=(float(cent[0]), float(cent[1])),
        touches_edge=bool(edge),
        n_candidates=len(cands),
    )
