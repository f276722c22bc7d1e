"""Small image helpers shared by the steps of the grain detection: disc structuring
elements and their offsets, a dilation evaluated at a few pixels, a reduced mask brought
back to full size, and a frame in a type OpenCV's filters take."""

from __future__ import annotations

import cv2
import numpy as np


def _ellipse(radius: int) -> np.ndarray:
    radius = max(1, int(radius))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def _offsets(radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column offsets (int64) of the pixels of :func:`_ellipse`."""
    oy, ox = np.nonzero(_ellipse(radius))
    return (oy - radius).astype(np.int64), (ox - radius).astype(np.int64)


def _cv_frame(f: np.ndarray) -> np.ndarray:
    """``f`` as OpenCV's filters take it: its own type when uint8, uint16, int16 or float32,
    else converted to float32."""
    if f.dtype in (np.uint8, np.uint16, np.int16, np.float32):
        return f
    return f.astype(np.float32)


def _dilate_at(img: np.ndarray, ys: np.ndarray, xs: np.ndarray, radius: int) -> np.ndarray:
    """``cv2.dilate(img, _ellipse(radius))`` evaluated at the pixels ``(ys, xs)`` only
    (pixels outside the frame are ignored, as by OpenCV's default border)."""
    h, w = img.shape
    oy, ox = np.nonzero(_ellipse(radius))
    oy, ox = oy - radius, ox - radius
    yy = ys[:, None] + oy[None, :]
    xx = xs[:, None] + ox[None, :]
    inside = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
    v = img[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]
    v = np.where(inside, v, -np.inf)
    return v.max(axis=1)


def _enlarge_mask(mask: np.ndarray, k: int, shape: tuple[int, int]) -> np.ndarray:
    """A mask of a frame reduced by ``k`` brought back to ``shape`` (each pixel a k x k
    block; rows and columns the reduction left out repeat the last ones)."""
    big = np.repeat(np.repeat(mask, k, axis=0), k, axis=1)
    h, w = shape
    if big.shape != (h, w):
        big = np.pad(big, ((0, h - big.shape[0]), (0, w - big.shape[1])), mode="edge")
    return big
