"""Step 2 of the grain detection: the core mask of the normalised frame and the markers of
its grains.

The core is the normalised image above the core threshold, less the pixels in a *valley*
(darker than 0.6 of the brightest pixel within 2 px: the blur-filled gap between touching
small grains), with the cracks of thick grains healed (a dim grain crossed by a dark
streak) and the holes that stay above 0.6 of the level at their edge (in grains of 4 px or
more: the grain's texture) filled. Markers are the local maxima of the core mask's
Euclidean distance transform (OpenCV); two maxima are merged when the distance transform
does not drop between them (an elongated grain or a noisy edge, not two grains).
"""

from __future__ import annotations

import cv2
import numpy as np

from ._kernels import _NO_REGION, _nb_core, _nb_fill_texture, _nb_merged_children, _nb_peaks
from ._morphology import _ellipse, _offsets

#: A core pixel is darker than this fraction of the brightest pixel within
#: _VALLEY_RADIUS_PX of it is in a valley between grains (not core): the gap between
#: touching grains a few pixels across, filled by the blur above the global threshold,
#: still lies well under the grains' plateaus beside it, while a blurred edge drops
#: below this only in its outer half (the core loses a fraction of a pixel there; the
#: grain's extent is measured at half its own level, not from the core) and texture
#: (speckle, streaks, rims) stays above it.
_VALLEY_FRACTION = np.float32(0.6)
#: Radius (pixels) of the neighbourhood of the valley test: about twice the blur's sigma.
_VALLEY_RADIUS_PX = 2
#: Least inscribed radius (pixels) of the core around a hole for the hole to be texture.
_TEXTURE_MIN_PX = 4.0
#: Least level of a texture hole's darkest pixel, as a fraction of the brightest level at
#: its edge (gaps between touching blurred grains drop lower).
_TEXTURE_DEPTH = 0.6


def _fill_texture_holes(
    core: np.ndarray, n: np.ndarray, ndil: np.ndarray, thr: float
) -> np.ndarray:
    """Fill the holes of the core mask that stay above half the level around them (in
    place; returns ``core``).

    Internal texture (speckle, a bright rim around a dimmer centre, striations across a dim
    grain) leaves holes in the core mask of one grain, whose distance transform then has
    several maxima. By the half-level definition of a grain's extent, a hole whose darkest
    pixel is still above half the brightest level at its edge lies inside the grain; a gap
    between two grains drops below that. (``ndil``: ``n`` dilated by the disc of
    ``_VALLEY_RADIUS_PX``, the brightest level near each pixel.)

    The brightest level at a hole's edge is above the core threshold ``thr``, so a hole with
    a pixel under ``_TEXTURE_DEPTH * thr`` (a gap to the fluid: most holes) cannot be
    filled: only the components of the pixels above that level with no deep pixel beside
    them are flooded and tested (:func:`_nb_fill_texture`). The thickness test reads an
    erosion of the core by a disc of radius 4 px, the pixels at least 4 px from the core's
    edge, instead of a distance transform.
    """
    # (only in grains large enough to show texture: below a few pixels of radius the blur
    # smooths a grain's texture away, and a hole is a gap between grains)
    rad = int(_TEXTURE_MIN_PX)
    oy, ox = np.mgrid[-rad + 1 : rad, -rad + 1 : rad]
    disc = (oy**2 + ox**2 < _TEXTURE_MIN_PX**2).astype(np.uint8)
    deep_core = cv2.erode(core, disc)  # 1 where the core's distance transform is >= 4 px
    _nb_fill_texture(
        core,
        n,
        ndil,
        np.float32(_TEXTURE_DEPTH * thr),
        deep_core,
        *_offsets(rad),
        float(_TEXTURE_DEPTH),
    )
    return core


#: Cracks of the core are healed down to this fraction of the core threshold.
_HEAL_FRACTION = 0.8
#: Steps of the healing (each a one-pixel geodesic dilation: cracks up to twice as wide).
_HEAL_STEPS = 2


def _heal_cracks(core: np.ndarray, n: np.ndarray, ndil: np.ndarray, thr: float) -> np.ndarray:
    """Close the cracks of the core inside thick grains (uint8 mask; returns a new one).

    A dim grain crossed by a dark streak (a striation, the bead's own texture) falls apart
    into pieces of core at a global threshold, whose distance maxima then split it. The core
    is grown by ``_HEAL_STEPS`` one-pixel geodesic dilations into the pixels above
    ``_HEAL_FRACTION`` of the threshold (and not in a valley, as the core), only within
    3 px of core at least 2 px deep: a crack across a grain is healed, while a dim blob
    with little or no core of its own (a grain out of the sheet, a speck) does not grow into
    one, and the valleys between touching grains stay open.
    """
    low = _nb_core(n, ndil, thr * _HEAL_FRACTION, _VALLEY_FRACTION)
    zone = cv2.dilate(cv2.erode(core, _ellipse(2)), _ellipse(3))
    low = cv2.bitwise_and(low, zone, dst=low)
    for _ in range(_HEAL_STEPS):
        core = cv2.bitwise_or(core, cv2.bitwise_and(low, cv2.dilate(core, _ellipse(1))))
    return core


def _merge_peaks(
    pts: np.ndarray, vals: np.ndarray, dist: np.ndarray, r_max_px: float
) -> np.ndarray:
    """Indices of peaks kept after merging peaks of one grain.

    Two distance peaks (``pts``: x, y pixels; ``vals``: their distance values, pixels) are
    one grain when closer than 0.9 of the larger value, or when they are within the sum of
    their values plus 2 px and the distance transform ``dist`` does not drop below 0.8 of
    the smaller value along the segment between them (sampled at 7 points); the smaller
    peak of such a pair is dropped (never transitively through a small peak: a noise peak at
    a neck does not join the two grains it touches). Compiled: :func:`_nb_merged_children`.
    """
    n = len(pts)
    if n < 2:
        return np.arange(n)
    # (pairs farther apart than twice the largest value plus 2 px can neither be close nor
    # candidates)
    reach = min(2.2 * r_max_px, 2.0 * float(vals.max()) + 2.0)
    child = _nb_merged_children(
        np.ascontiguousarray(pts[:, 0], np.float64),
        np.ascontiguousarray(pts[:, 1], np.float64),
        np.ascontiguousarray(vals, np.float64),
        dist,
        float(reach),
    )
    return np.flatnonzero(~child)


def _core_mask(n: np.ndarray, thr: float, blur: float) -> tuple[np.ndarray, np.ndarray]:
    """The core mask (uint8) of the normalised image ``n`` at the core threshold ``thr``
    and its distance transform (float32, pixels), with the valley test's neighbourhood
    widened ``blur`` times."""
    # the core: above the threshold and not in a valley (darker than _VALLEY_FRACTION of the
    # brightest pixel within _VALLEY_RADIUS_PX): the blur fills the gaps between touching
    # small grains (the interstice of three, the neck of two) above a global threshold
    ndil = cv2.dilate(n, _ellipse(max(_VALLEY_RADIUS_PX, round(_VALLEY_RADIUS_PX * blur))))
    core = _heal_cracks(_nb_core(n, ndil, thr, _VALLEY_FRACTION), n, ndil, thr)
    core = _fill_texture_holes(core, n, ndil, thr)
    dist = cv2.distanceTransform(core, cv2.DIST_L2, 5)
    return core, dist


def _markers(
    dist: np.ndarray, r_min_px: float, r_max_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The grains' markers: x, y (pixels) and inscribed radius (the distance transform's
    value, pixels) of the distance peaks kept after :func:`_merge_peaks`; ``None`` when the
    core has no peak."""
    m = max(2, round(0.5 * r_min_px))
    # every local-maximum pixel is a candidate (plateaus and ridges give several; they are
    # merged below, never joined by connectivity, which can chain a neck to a grain)
    thr_peak = np.float32(max(1.0, 0.6 * r_min_px))
    py_, px_ = _nb_peaks(dist, cv2.dilate(dist, _ellipse(m)), thr_peak, _NO_REGION, 0, 0)
    npk = len(px_) + 1
    if npk <= 1:
        return None
    cents = np.column_stack([px_, py_]).astype(float)
    vals = dist[py_, px_].astype(float)
    keep = _merge_peaks(cents, vals, dist, r_max_px)
    return cents[keep, 0], cents[keep, 1], vals[keep]
