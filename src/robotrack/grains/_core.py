"""Grain detection and medium measurement in laser-sheet frames (pure functions).

Pipeline of :func:`segment_grains` for one frame (bright grains on a dark field; ``invert``
for dark grains on a bright one):

1. **Illumination correction.** A light Gaussian smoothing against noise (0.8 px; more,
   up to 1.7 px, for a frame whose noise on the grains is over 11 % of their level); the dark floor
   (fluid glow, sheet fall-off) is a grey-level *opening* with a disc larger than the
   largest grain, computed on a down-sampled copy (OpenCV) and subtracted (a white
   top-hat); the result is divided by a smooth *envelope* of the grains' plateau level
   (a large-scale dilation), so the sheet's fall-off and slow brightness changes cancel.
2. **Segmentation.** 0.9 of a global Otsu threshold of the normalised image (clipped to a
   sane range; beads dimmer than their neighbours lie just under the split) gives the core
   mask, less the pixels in a *valley* (darker than 0.6 of the
   brightest pixel within 2 px: the blur-filled gap between touching small grains) and
   with the cracks of thick grains healed (a dim grain crossed by a dark streak); a lower
   threshold gives the grains' full extent.
3. **Splitting touching grains.** Holes of the core mask that stay above 0.6 of the level
   at their edge (in grains of 4 px or more) are the grain's texture and are filled.
   Markers are the local maxima of the core mask's Euclidean distance transform (OpenCV);
   two maxima are merged when the distance transform does not drop between them (an
   elongated grain or a noisy edge, not two grains). The extent mask is divided among the
   markers by the nearest seed disc (an additively weighted Voronoi diagram, exact
   distances in each seed's window) or a watershed (``skimage.segmentation.watershed``).
   Regions larger than their inscribed disc (small grains fused by the blur) are re-seeded
   by scale-space (LoG) blobs, with the marker scale tied to the region's inscribed radius
   so that texture seeds nothing; blobs *nested* under a larger one's response (a small
   grain beside a larger one, three touching small grains) are maxima in space and scale of
   each small scale's own response. Core
   pixels that no marker reaches (a grain whose distance peak was merged into a touching
   neighbour's) are searched for blobs too: one there, whole in the frame and thick for its
   scale, is a grain.
4. **Per grain.** Each grain's own plateau level is measured in its core, and the grain is
   the part of its region above half that level (so bright and dim grains, and blurred
   edges, are measured alike: the half-level contour of a blurred edge lies on the edge).
   At scales where grains are large enough for their texture to break their core into
   pieces (several markers in one grain), regions whose union is a disc rounder than each
   of them are joined (a grain is a disc already: no union with its neighbours is rounder).
   Centroid, equivalent radius ``sqrt(area / pi)`` and brightness follow; a grain must
   stand 3 noise sigmas (of the noise left by the smoothing) above the floor.
5. **Blur.** The frame's blur is measured on its grains' edges; a blurred frame is
   detected again with the blur-bound pixel scales widened.

Whole-frame filters are OpenCV's; the steps that were chains of NumPy passes over flat pixel
lists or per-grain loops are compiled numba kernels (``_nb_*``, ``nogil``: frames can be
segmented by threads in parallel). Every step is a pure function of its arrays.

The measurement functions count grains by centroid in a box fixed in the image or moving
with the robot, with the robot's dark silhouette excluded from the medium area, and give the
number density, the area fraction (Delesse: the area fraction of a planar section estimates
the volume fraction), and ``phi/phi_o = (n/A) / (n_o/A_o)`` against a settled reference.

Coordinates: pixel (row r, column c) has its centre at ``(x, y) = (c, r) / px_per_mm`` mm.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import pandas as pd
from scipy import ndimage
from scipy.optimize import OptimizeWarning, curve_fit

from ..errors import RobotrackError
from ._kernels import (
    _NO_MASK,
    _NO_REGION,
    _NO_RESP,
    _nb_assign_free,
    _nb_box_means,
    _nb_core,
    _nb_count_cells,
    _nb_fill_texture,
    _nb_fused_region,
    _nb_grow_pieces,
    _nb_half_sums,
    _nb_histogram,
    _nb_label_extent,
    _nb_laplacian_max,
    _nb_lut_mask,
    _nb_lut_moments,
    _nb_map_bins,
    _nb_map_cells,
    _nb_mask_pixels,
    _nb_merged_children,
    _nb_nested_mask,
    _nb_pair_diff_histogram,
    _nb_peaks,
    _nb_piece_pairs,
    _nb_quartile_areas,
    _nb_relabel,
    _nb_relabel_split,
    _nb_seed_labels,
    _nb_suppress,
)

__all__ = [
    "DETECTION_COLUMNS",
    "MIN_RESOLVED_RADIUS_PX",
    "GRAINS_COLUMNS",
    "MAP_COLUMNS",
    "SUMMARY_COLUMNS",
    "Box",
    "PhiMap",
    "Robot",
    "Segmentation",
    "box_measure",
    "default_radii_mm",
    "find_robot",
    "fit_recovery",
    "follow_box",
    "polarity_score",
    "reduction_factor",
    "reference_density",
    "robot_from_track",
    "segment_grains",
    "summarize",
]

#: Columns of ``detections.csv`` (one row per grain per frame).
DETECTION_COLUMNS = ["frame", "x_mm", "y_mm", "r_mm", "brightness"]
#: Columns of ``grains.csv`` (one row per frame).
GRAINS_COLUMNS = [
    "frame",
    "t_s",
    "n_grains",
    "medium_area_mm2",
    "number_density_mm2",
    "area_fraction",
    "phi_over_phi_o",
    "phi",
    "plane_mm",
]
#: Columns of ``phi_map.csv`` (one row per grid cell).
MAP_COLUMNS = [
    "x_mm",
    "y_mm",
    "n_grains",
    "medium_area_mm2",
    "number_density_mm2",
    "area_fraction",
    "phi_over_phi_o",
    "n_frames",
]
#: Columns of ``summary.csv`` (one row).
SUMMARY_COLUMNS = [
    "n_frames",
    "plane_mm",
    "n_grains_mean",
    "n_grains_std",
    "medium_area_mm2_mean",
    "number_density_mm2_mean",
    "area_fraction_mean",
    "area_fraction_std",
    "phi_over_phi_o_mean",
    "phi_over_phi_o_std",
    "phi_mean",
    "phi_std",
    "phi_area_over_phi_o_mean",
    "reference_number_density_mm2",
    "reference_area_fraction",
    "reference_phi",
    "robot_found_fraction",
    "robot_speed_mm_s",
    "map_frame",
    "recovery_distance_mm",
    "recovery_time_s",
    "recovery_depth",
    "recovery_plateau",
]


#: Median grain radius (pixels) below which the count is not reliable and the stage warns:
#: touching small grains are fused by the blur. Benchmarks on two independent renderers
#: (benchmarks/bench_grains.py): counts within 2 % at a median radius of 5.1 px and more
#: (our plain discs at 8 px/mm: -1.7 to 0 %; textured beads at 10 px/mm, 5.4-5.7 px: -0.8
#: to -1.0 %), 1.4-5 % low at 4.4-4.7 px (textured beads at 8 px/mm); 6 px leaves a margin.
MIN_RESOLVED_RADIUS_PX = 6.0

#: Smallest grain radius searched for, pixels: the floor of the markers' and the scale-space
#: blobs' scales (a disc of 1.8 px radius covers about 10 pixels; anything smaller is noise,
#: dust or a glint).
_MIN_RADIUS_PX = 1.8
#: Smallest *measured* equivalent radius (half-level area) of a grain kept, pixels. Lower than
#: _MIN_RADIUS_PX: a small section beside a larger grain loses its contact side to the
#: neighbour's region (2-3 px sections touching 5-8 px ones measured 1.6-1.8 px), and a
#: small bead drawn as a soft spot measures less than its light's extent (a Gaussian spot of
#: 2 px radius of gyration, 1.7 px). A 1.4 px disc still covers 6 pixels, and the contrast
#: test rejects noise.
_MIN_MEASURED_RADIUS_PX = 1.4


def default_radii_mm(config: dict[str, Any]) -> tuple[float, float]:
    """Default (min, max) section radius, mm, from the config's grain diameters.

    A planar section of a sphere of radius ``R`` cut at height ``z`` has radius
    ``sqrt(R**2 - z**2)``, smaller than ``R``; caps thinner than half the smallest sphere's
    radius are rare, dim and too small to be measured, so the lower cut is half the smallest
    sphere radius. The upper cut leaves 30 % room above the largest sphere radius (soft
    grains flatten at contacts; blur widens them).
    """
    med = config["medium"]
    return 0.25 * med["grain_diameter_min_mm"], 0.65 * med["grain_diameter_max_mm"]


@dataclass
class Segmentation:
    """Grains found in one frame.

    Attributes
    ----------
    grains : pandas.DataFrame
        One row per grain: ``x_px``, ``y_px`` (centroid, pixels), ``r_px`` (equivalent
        radius, pixels), ``area_px`` (pixels), ``brightness`` (mean grey level of the
        grain's core in the input frame, the frame's own units), ``level`` (plateau level
        relative to the local envelope, dimensionless).
    grain_mask : numpy.ndarray of bool
        Pixels belonging to accepted grains (the half-level area).
    dark_mask : numpy.ndarray of bool
        Pixels below the extent threshold (fluid, robot).
    normalised : numpy.ndarray of float32
        The illumination-corrected image (grain plateau ~ 1, fluid ~ 0).
    """

    grains: pd.DataFrame
    grain_mask: np.ndarray
    dark_mask: np.ndarray
    normalised: np.ndarray
    threshold: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


def _ellipse(radius: int) -> np.ndarray:
    radius = max(1, int(radius))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def _offsets(radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column offsets (int64) of the pixels of :func:`_ellipse`."""
    oy, ox = np.nonzero(_ellipse(radius))
    return (oy - radius).astype(np.int64), (ox - radius).astype(np.int64)


@dataclass
class _Envelope:
    """The grains' plateau level above the floor (grey levels), kept at the reduced
    resolution it is computed at; :meth:`at` interpolates it at full-resolution pixels as
    ``cv2.resize`` (bilinear, pixel centres aligned) would."""

    small: np.ndarray
    shape: tuple[int, int]

    def at(self, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
        sh, sw = self.small.shape
        h, w = self.shape
        yy = (np.asarray(ys, float) + 0.5) * (sh / h) - 0.5
        xx = (np.asarray(xs, float) + 0.5) * (sw / w) - 0.5
        return ndimage.map_coordinates(self.small, [yy, xx], order=1, mode="nearest")


#: The core's threshold as a fraction of Otsu's split of the normalised image (clipped to
#: 0.2-0.6): beads dimmer than their neighbours (lit less, deeper in the sheet) have
#: plateaus of 0.2-0.4 of the envelope, at or under the split; the valley test, not the
#: threshold, separates touching grains. 3-D scan slices: 382 -> 388 of 399 bead centres
#: in exactly one grain (0.8: 392, with 6 more detections on the orbeez slice's glints and
#: bright line); cross-check beds at 8 px/mm, phi 0.4: -2.2 -> -1.6 %; our renders as before.
_CORE_OTSU_FRACTION = 0.9

#: Sigma of the light smoothing of every frame, px.
_SMOOTH_SIGMA_PX = 0.8


def _cv_frame(f: np.ndarray) -> np.ndarray:
    """``f`` as OpenCV's filters take it: its own type when uint8, uint16, int16 or float32,
    else converted to float32."""
    if f.dtype in (np.uint8, np.uint16, np.int16, np.float32):
        return f
    return f.astype(np.float32)


def _normalise(
    frame: np.ndarray, r_max_px: float, invert: bool, smooth: float = _SMOOTH_SIGMA_PX
) -> tuple[np.ndarray, _Envelope]:
    """Illumination-corrected float32 image (dark floor 0, local grain plateau ~1) and the
    envelope it was divided by (grey levels above the floor); the frame is first smoothed
    by a Gaussian of ``smooth`` px (sigma)."""
    f = np.asarray(frame)
    if f.ndim != 2:
        raise RobotrackError(f"expected a 2-D grey frame, got shape {f.shape}")
    f = _cv_frame(f)
    # the light smoothing straight from the frame's own type into float32 (the Gaussian
    # kernel cv2.GaussianBlur takes for this sigma in float32: the same output, one pass
    # fewer); inverting after it is the same as before it (the kernel sums to 1)
    ker = cv2.getGaussianKernel(2 * math.ceil(3.0 * smooth) + 1, smooth, cv2.CV_32F)
    s = cv2.sepFilter2D(np.ascontiguousarray(f), cv2.CV_32F, ker, ker)
    if invert:
        s = cv2.subtract(float(f.max()), s, dst=s)
    h, w = s.shape
    k = max(1, int(r_max_px // 3))
    sw, sh = max(1, w // k), max(1, h // k)
    small = cv2.resize(s, (sw, sh), interpolation=cv2.INTER_AREA) if k > 1 else s
    rad = max(1, math.ceil(1.3 * r_max_px / k))
    ker = _ellipse(rad)
    floor = cv2.dilate(cv2.erode(small, ker, borderType=cv2.BORDER_REFLECT), ker)
    floor = cv2.GaussianBlur(floor, (0, 0), max(1.0, rad / 2))
    top = small - floor
    env = cv2.dilate(top, _ellipse(max(1, math.ceil(2.5 * r_max_px / k))))
    env = cv2.GaussianBlur(env, (0, 0), max(1.0, 1.5 * rad))
    good = env[env > 0]
    eps = max(float(np.median(good)) * 0.2 if good.size else 1.0, 1e-6)
    env = cv2.max(env, float(eps))
    inv = cv2.divide(1.0, env)  # (the reciprocal at low resolution: a product per pixel)
    if k > 1:
        floor = cv2.resize(floor, (w, h), interpolation=cv2.INTER_LINEAR)
        inv = cv2.resize(inv, (w, h), interpolation=cv2.INTER_LINEAR)
    # (in place: no new full-frame arrays)
    out = cv2.multiply(cv2.subtract(s, floor, dst=s), inv, dst=s)
    return out, _Envelope(env, (h, w))


#: Least contrast of a grain above the dark floor, in noise sigmas. Frames of pure noise
#: (white, 5-30 grey levels, flat or with a gradient) give thousands of blobs a frame of at
#: most 1.9 sigmas; 3 leaves a margin of 1.5 over them. (4, before, dropped dim grains in
#: noisy frames: on our renders with noise 20 grey levels 3 % of the grains, with 30 half.)
_MIN_CONTRAST = 3.0


def _noise_sigma(frame: np.ndarray, level: np.ndarray | None = None, above: float = 0.0) -> float:
    """Pixel noise sigma (grey levels) from the median absolute neighbour difference, along
    the rows and along the columns, the smaller of the two: laser striations (and a bead's
    streaks) run along the sheet, so differences across them measure the streaks, not the
    noise, whichever way the camera is turned. With ``level`` (an image of the frame's
    shape), only of neighbours both where it is over ``above`` (too few pairs: 1e-6)."""
    f = np.asarray(frame)
    step_r = max(1, f.shape[0] // 64)
    step_c = max(1, f.shape[1] // 64)
    rows, cols = f[::step_r, :], f[:, ::step_c]
    if level is None:
        # (a frame one pixel wide or high has neighbours along one axis only)
        found = (_mad_diff(rows, 1), _mad_diff(cols, 0))
    else:
        found = (
            _mad_diff(rows, 1, level[::step_r, :], above),
            _mad_diff(cols, 0, level[:, ::step_c], above),
        )
    sigmas = [s for s in found if s is not None]
    return min(sigmas) if sigmas else 1e-6


#: Pixel noise, relative to the grains' median level, left by the smoothing: frames with
#: more than 0.04 x 2 sqrt(pi) x 0.8 = 11 % before it are smoothed more than 0.8 px
#: (:func:`_smoothing_for_noise`). Noise splits grains at their dim edges and texture and
#: drops dim ones: on the cross-check beds at 12 px/mm, phi 0.6, noise +25 grey levels
#: (21 %) lost 27 % of the grains, +15 (14 %) split 25 and missed 39 of 894; smoothed for
#: their noise (and re-detected at their blur, :data:`_BLUR_ADAPT_SMOOTHED_SIGMA_PX`) they
#: lose 3 %, and miss 9 and split 7. (0.03: small grains fused at +25; 0.05: +15 left as
#: it was.) The real slices have 2-12 %. The noise is the larger of the
#: frame's and the grains' own (photon noise is larger on the grains than on the floor).
_SMOOTH_NOISE_TARGET = 0.04

#: Most smoothing a noisy frame gets, px (sigma): more fuses small touching grains. (The
#: cross-check beds at phi 0.6 with photon noise of 30 photons at full scale: -1.7 % with
#: 1.5 px, -3.0 % with 1.7, -8.1 % with 2; our renders with noise 50 grey levels at
#: phi 0.62: +4.9 %, +0.7 %, +2.5 %.)
_SMOOTH_MAX_PX = 1.7


def _smoothing_for_noise(noise: float, env: _Envelope) -> float:
    """Smoothing sigma (px) that brings white pixel noise of ``noise`` grey levels down to
    :data:`_SMOOTH_NOISE_TARGET` of the grains' median level (``env``, grey levels above the
    floor): a Gaussian of sigma s leaves 1 / (2 sqrt(pi) s) of it. At least
    :data:`_SMOOTH_SIGMA_PX`, at most :data:`_SMOOTH_MAX_PX`. (The level is the median
    where there are grains: the envelope above the floor it is clipped to, so that empty
    parts of a sparse bed or the robot's silhouette do not lower it.)"""
    v = env.small
    lo = float(v.min()) if v.size else 0.0
    v = v[v > lo]
    level = float(np.median(v)) if v.size else lo
    if not level > 0:
        return _SMOOTH_SIGMA_PX
    s = noise / level / (2.0 * math.sqrt(math.pi) * _SMOOTH_NOISE_TARGET)
    return float(min(max(s, _SMOOTH_SIGMA_PX), _SMOOTH_MAX_PX))


def _mad_diff(
    sample: np.ndarray, axis: int, level: np.ndarray | None = None, above: float = 0.0
) -> float | None:
    """Noise sigma (grey levels) from the median absolute difference of neighbours along
    ``axis`` of ``sample`` (None: no neighbours along it; with ``level``, an image of
    ``sample``'s shape, of the neighbours both where it is over ``above``, None with under
    100 pairs)."""
    if sample.shape[axis] < 2 or sample.size == 0:
        return None
    if sample.dtype.kind in "ui" and sample.dtype.itemsize <= 2:
        # integer grey levels: the median of the integer differences from their histogram
        # (the same value as numpy.median, without the sort)
        if level is None:
            d = np.abs(np.diff(sample.astype(np.int32), axis=axis)).ravel()
            c = np.cumsum(np.bincount(d))
        else:
            nbins = 256 if sample.dtype.itemsize == 1 else 65536
            c = np.cumsum(_nb_pair_diff_histogram(sample, level, np.float32(above), axis, nbins))
        m = int(c[-1]) if len(c) else 0
        if level is not None and m < 100:
            return None
        lo = int(np.searchsorted(c, (m - 1) // 2, side="right"))
        hi = int(np.searchsorted(c, m // 2, side="right"))
        med = 0.5 * (lo + hi)
    else:
        d = np.abs(np.diff(sample.astype(np.float32), axis=axis))
        if level is not None:
            ok = level > above
            d = d[ok[1:, :] & ok[:-1, :] if axis == 0 else ok[:, 1:] & ok[:, :-1]]
            if d.size < 100:
                return None
        med = float(np.median(d))
    return max(med * 1.4826 / math.sqrt(2.0), 1e-6)


def _class_split(sample: np.ndarray) -> float:
    """Otsu's threshold of a sample of the normalised image, clipped to 0.2-0.6 (a sane
    split between the floor, 0, and the grains' plateau, ~1)."""
    return float(np.clip(_otsu(sample), 0.2, 0.6))


def _otsu(values: np.ndarray) -> float:
    """Otsu's threshold of the finite values of a 2-D array (256 bins on -0.5..1.5)."""
    hist = _nb_histogram(values, -0.5, 1.5, 256)
    if hist.sum() == 0:
        return 0.5
    edges = np.linspace(-0.5, 1.5, 257)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(hist).astype(float)
    w1 = w0[-1] - w0
    m0 = np.cumsum(hist * centres)
    mt = m0[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mt * w0 / w0[-1] - m0) ** 2 / (w0 * w1 / w0[-1])
    between[~np.isfinite(between)] = 0
    return float(centres[int(np.argmax(between))])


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


_METHODS = {"seeded", "watershed"}


#: A region whose core is this many times its inscribed disc is taken as fused grains.
_FUSED_RATIO = 1.3
#: Largest grain radius (pixels) for which fused regions are split into LoG blobs.
_FUSED_MAX_PX = 7.0
#: Least inscribed radius (pixels) of the core around a hole for the hole to be texture.
_TEXTURE_MIN_PX = 4.0
#: Least level of a texture hole's darkest pixel, as a fraction of the brightest level at
#: its edge (gaps between touching blurred grains drop lower).
_TEXTURE_DEPTH = 0.6
#: A region whose core is this many times its inscribed disc holds several grains (two
#: equal touching discs: 2).
_MULTI_RATIO = 1.8
#: A region whose core is this many times its inscribed disc may have small grains fused to
#: its side.
_BUMP_RATIO = 1.08
#: A region whose core reaches this far (pixels) beyond its inscribed disc, measured from its
#: marker, may have a small grain fused to its side too: a grain of 2 px radius touching a
#: 7 px one adds under 8 % to the core's area (under _BUMP_RATIO) but reaches 3-4 px beyond
#: the larger one's disc; a disc's own outline (noise, texture, a little flattening) stays
#: within 1-2 px of it.
_PROTRUSION_PX = 2.5
#: Grains (inscribed radius, pixels) whose edges measure the image's blur, and how many are
#: needed for it.
_EDGE_MIN_RADIUS_PX = 4.0
_EDGE_MIN_GRAINS = 20
#: Rows sampled for the edge widths: every second one.
_EDGE_ROW_STEP = 2
#: Edge width (Gaussian sigma, pixels: a quarter to three quarters of a grain's level over
#: 1.349) of the images the detector's pixel scales are made for: about 1 px (our renders
#: and the cross-check renderer's, blur 0.9 px plus the light smoothing: 0.65-1.17, lower
#: in dense beds where touching grains cut each other's edges short).
_SHARP_EDGE_SIGMA_PX = 1.0
#: From this edge width on (pixels) a frame is detected again with the blur-bound pixel
#: scales widened by its ratio to _SHARP_EDGE_SIGMA_PX. The real slices measure 1.07-1.45
#: at the size detection works at (one 3-D scan slice 1.8); from 1.3 on, two of them were
#: re-detected and their textured beads split at glints.
_BLUR_ADAPT_SIGMA_PX = 1.5
#: The same for a frame smoothed for its noise (:func:`_smoothing_for_noise`): its grains'
#: edges are as wide as the smoothing makes them, and it has no sharp glints to split at.
#: (Cross-check beds at 12 px/mm, phi 0.6, noise +25 grey levels: 75 of 894 grains missed
#: with 1.5, 40 with 1.1-1.3.)
_BLUR_ADAPT_SMOOTHED_SIGMA_PX = 1.2
#: Least distance to the core's edge of a blob in core pixels no marker reaches, as a
#: fraction of its scale radius, for it to be a grain.
_FREE_MIN_THICK = 0.75
#: Scale-space blurs from this sigma (pixels) on are done at half resolution.
_LOG_HALF_SIGMA = 3.0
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
#: Least normalised LoG response of a blob: the smallest float32 above 0.15.
_LOG_MIN = np.nextafter(np.float32(0.15), np.float32(1.0))
#: Least normalised LoG response of a small blob outside the disc of a small grain it is
#: fused to (a grain under _FUSED_MAX_PX in inscribed radius): there the blur spreads the
#: larger grain's light over the small one and the negative surround of the larger one's
#: response lowers the small one's, so a weaker response is a grain; beside a grain that
#: large the full _LOG_MIN is needed (a weak blob at a resolved grain's edge is texture).
_LOG_MIN_SIDE = np.float32(0.08)
#: Least LoG scale radius of a blob in a fused region, as a fraction of the region's
#: inscribed radius.
_BLOB_MIN_SCALE = 0.5


def _suppress(px: np.ndarray, py: np.ndarray, rr: np.ndarray) -> np.ndarray:
    """Greedy non-maximum suppression of blobs sorted strongest first: a blob is dropped when
    a stronger kept blob is closer than 0.8 of the sum of their radii (two grains' centres
    are at least the sum of their radii apart). Compiled (:func:`_nb_suppress`): the
    sequential greedy rule, the rivals looked up on a grid of cells."""
    if len(px) < 2:
        return np.ones(len(px), bool)
    return _nb_suppress(
        np.ascontiguousarray(px, np.float64),
        np.ascontiguousarray(py, np.float64),
        np.ascontiguousarray(rr, np.float64),
    )


def _log_blobs(
    n: np.ndarray,
    region: np.ndarray,
    bbox: np.ndarray,
    dist: np.ndarray,
    r_min_px: float,
    r_max_px: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bright blobs in ``region`` (uint8 mask, bounding box ``bbox`` = y0, y1, x0, x1): maxima
    over space and scale of the scale-normalised Laplacian of Gaussian (sigma = r / sqrt(2)
    for radii r from ``r_min_px`` to ``r_max_px``). Returns x, y (pixels), a radius for the
    seeds, the blob's scale radius (pixels), its strength (the normalised LoG response) and
    whether it is *nested*.

    Blobs are the spatial maxima of the maximum response over the scales (at or above
    ``_LOG_MIN_SIDE``; the caller keeps those at or above ``_LOG_MIN`` for most uses), and,
    at the full-resolution scales, the maxima in space and scale of that scale's own response
    that the maximum over scales hides (*nested*: a small grain beside a larger one, or three
    touching small grains, whose larger-scale response spreads over them). Greedy
    suppression among all of them, strongest first."""
    radii = np.geomspace(max(r_min_px, 1.5), max(r_max_px, r_min_px + 1.0), 5)
    empty = (np.zeros(0),) * 5 + (np.zeros(0, bool),)
    ya, yb, xa, xb = (int(v) for v in bbox)
    if ya >= yb:
        return empty
    # only in the bounding box of the fused regions, with a margin of three sigmas; the
    # scales are blurred incrementally (each blur adds to the previous one: short kernels)
    h, w = n.shape
    pad = int(math.ceil(3 * radii[-1] / math.sqrt(2.0)))
    ya, yb = max(0, ya - pad), min(h, yb + pad)
    xa, xb = max(0, xa - pad), min(w, xb + pad)
    g = np.ascontiguousarray(n[ya:yb, xa:xb])
    ch, cw = g.shape
    # the running maximum over scales and the scale that gave it (one compiled pass per
    # scale: Laplacian, maximum and arg-maximum), at full and at half resolution; the
    # full-resolution responses are kept (for the nested blobs)
    best = np.empty((ch, cw), np.float32)
    idx = np.zeros((ch, cw), np.uint8)
    besth = idxh = gh = None
    n_full = n_half = 0
    sig_prev = 0.0
    full_scales = [s for s, r in enumerate(radii) if r / math.sqrt(2.0) < _LOG_HALF_SIGMA]
    resp: dict[int, np.ndarray] = {}
    for s, r in enumerate(radii):
        sig = r / math.sqrt(2.0)
        if sig < _LOG_HALF_SIGMA:
            g = cv2.GaussianBlur(g, (0, 0), math.sqrt(sig**2 - sig_prev**2))
            out = np.empty((ch, cw), np.float32)
            _nb_laplacian_max(g, np.float32(-(sig**2)), best, idx, s, n_full == 0, out)
            resp[s] = out
            n_full += 1
        else:
            # large scales at half resolution (the grain scale: a blob of sigma >= 3 px is
            # sampled well at half the pixels; pyrDown's own blur is sigma 1 px); their
            # running maximum is brought back to full resolution once
            if gh is None:
                gh = cv2.pyrDown(g)
                sig_prev = math.sqrt(sig_prev**2 + 1.0)
                besth = np.empty(gh.shape, np.float32)
                idxh = np.zeros(gh.shape, np.uint8)
            gh = cv2.GaussianBlur(gh, (0, 0), 0.5 * math.sqrt(max(sig**2 - sig_prev**2, 0.01)))
            _nb_laplacian_max(
                gh, np.float32(-(sig**2) / 4.0), besth, idxh, s, n_half == 0, _NO_RESP
            )
            n_half += 1
        sig_prev = sig
    up = None
    if n_half:
        up = np.ascontiguousarray(cv2.pyrUp(besth)[:ch, :cw])
        comb = cv2.max(best, up) if n_full else up
    else:
        comb = best
    thr = min(_LOG_MIN, _LOG_MIN_SIDE)
    dil = cv2.dilate(comb, _ellipse(2))
    py, px = _nb_peaks(comb, dil, thr, region, ya, xa)
    # each peak's scale: of the larger of the full- and half-resolution maxima at it (the
    # full-resolution scales, the smaller ones, win ties)
    si = idx[py, px]
    if n_half and len(py):
        hy = np.minimum((py + 1) // 2, gh.shape[0] - 1)
        hx = np.minimum((px + 1) // 2, gh.shape[1] - 1)
        sh = idxh[hy, hx]
        si = np.where(best[py, px] >= besth[hy, hx], si, sh) if n_full else sh
    strength = comb[py, px]
    nested = np.zeros(len(py), bool)
    # nested blobs: maxima in space and scale of the full-resolution scales' own responses,
    # where the maximum over scales is not itself a peak (a larger blob's response covers
    # them); the scale above the last of them is the half-resolution maximum
    parts_y, parts_x, parts_s, parts_v = [py], [px], [si], [strength]
    reg = np.ascontiguousarray(region[ya:yb, xa:xb])
    mask = np.empty((ch, cw), np.uint8)
    for s in full_scales:
        above = resp.get(s + 1, up)
        if above is None:
            above = np.full((ch, cw), -np.inf, np.float32)
        below = resp.get(s - 1, resp[s])
        # (not where the maximum over scales has its own peak)
        rdil = cv2.dilate(resp[s], _ellipse(2))
        _nb_nested_mask(resp[s], rdil, below, above, thr, comb, dil, reg, mask)
        ny, nx = _nb_mask_pixels(mask)
        parts_y.append(ny)
        parts_x.append(nx)
        parts_s.append(np.full(len(ny), s, np.uint8))
        parts_v.append(resp[s][ny, nx])
        nested = np.concatenate([nested, np.ones(len(ny), bool)])
    py = np.concatenate(parts_y)
    px = np.concatenate(parts_x)
    if len(py) == 0:
        return empty
    si = np.concatenate(parts_s)
    rr = radii[si].astype(np.float32).astype(float)
    strength = np.concatenate(parts_v).astype(float)
    py, px = py + ya, px + xa
    # (a weak blob is of use only as a small grain beside another, under _TEXTURE_MIN_PX)
    useful = (strength >= _LOG_MIN) | (rr < _TEXTURE_MIN_PX)
    py, px, rr, strength, nested = (a[useful] for a in (py, px, rr, strength, nested))
    order = np.argsort(-strength, kind="stable")
    px, py, rr, strength, nested = (a[order] for a in (px, py, rr, strength, nested))
    keep = _suppress(px, py, rr)
    px, py, rr, strength, nested = (a[keep] for a in (px, py, rr, strength, nested))
    d = np.minimum(rr, dist[py, px].astype(float))
    return px.astype(float), py.astype(float), d, rr, strength, nested


def _box_means(
    imgs: Sequence[np.ndarray],
    xi: np.ndarray,
    yi: np.ndarray,
    d: np.ndarray,
) -> list[np.ndarray]:
    """Mean of each image in ``imgs`` (all of one shape) over a square at each point: 5 px
    across (3 px for grains of inscribed radius < 5 px, 1 px below 3 px), clipped at the
    frame's edge (compiled, :func:`_nb_box_means`)."""
    xi = np.asarray(xi, np.int64)
    yi = np.asarray(yi, np.int64)
    d = np.asarray(d, np.float64)
    return [_nb_box_means(np.ascontiguousarray(img), xi, yi, d) for img in imgs]


#: Seeds are the grains' inscribed discs shrunk by this many pixels.
_SEED_OFFSET = 2.5


def _seed_labels(ext: np.ndarray, x: np.ndarray, y: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Divide the extent mask (uint8) among grains by the nearest seed disc; returns the label
    image (int32, grain ``k`` is ``k + 1``, 0 none).

    Each grain's seed is a disc at its marker, of its inscribed radius ``d`` less a constant
    (and 0.4 px, so that the disc is the pixels a drawn disc of that radius would cover); a
    pixel goes to the seed whose edge is nearest. With a constant offset the boundary
    between two touching discs of any sizes passes through their contact point (an
    additively weighted Voronoi diagram), so polydisperse neighbours are split where they
    touch, not half way between their centres. Pixels farther than the offset plus
    ``3 + d / 4`` pixels from every seed's edge stay unassigned. Exact distances in one
    compiled pass over each seed's window (:func:`_nb_seed_labels`).
    """
    h, w = ext.shape
    if len(x) == 0:
        return np.zeros((h, w), np.int32)
    d = np.asarray(d, np.float64)
    xi = np.clip(np.rint(np.asarray(x)), 0, w - 1).astype(np.int64)
    yi = np.clip(np.rint(np.asarray(y)), 0, h - 1).astype(np.int64)
    rad = np.maximum(d - _SEED_OFFSET, 0.0) + 0.4
    reach = _SEED_OFFSET + 3.0 + 0.25 * d
    return _nb_seed_labels(ext, xi, yi, rad, reach)


def _relabel_split(
    lab: np.ndarray,
    split: np.ndarray,
    bx: np.ndarray,
    by: np.ndarray,
    bd: np.ndarray,
    bown: np.ndarray,
) -> None:
    """Replace the markers of the ``split`` regions by their blobs (in place).

    The pixels of a split region are divided among that region's own blobs (``bown``: the
    region of each blob) by the nearest seed disc, as in :func:`_seed_labels` but among the
    region's few blobs only; blob ``j`` gets label ``split.size + j`` (after every old
    label: the split regions' own labels are left without pixels). Other pixels keep their
    labels.
    """
    bown = np.asarray(bown, np.int64)
    order = np.argsort(bown, kind="stable")
    start = np.searchsorted(bown[order], np.arange(split.size + 1)).astype(np.int64)
    bd = np.asarray(bd, np.float64)
    _nb_relabel_split(
        lab,
        np.ascontiguousarray(split, np.bool_),
        start,
        order.astype(np.int64),
        np.asarray(bx, np.float64),
        np.asarray(by, np.float64),
        np.maximum(bd - _SEED_OFFSET, 0.0),
        _SEED_OFFSET + 3.0 + 0.25 * bd,
        split.size,
    )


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


#: Largest grain radius (pixels) per unit of reduction: frames whose largest radius
#: (``max_radius_mm`` at ``px_per_mm``) is ``k`` times this or more are reduced ``k`` times.
_WORK_MAX_RADIUS_PX = 11.0


def reduction_factor(px_per_mm: float, max_radius_mm: float, reduction: int | str = "auto") -> int:
    """The integer factor :func:`segment_grains` reduces frames by: for ``reduction="auto"``
    the largest radius in pixels over 11, rounded down, at least 1 (so none under 22 px of
    largest radius: 1.3 mm up to 16.9 px/mm; 2 at 20 px/mm, 4 at 35 px/mm; 1 when
    ``px_per_mm`` is not positive), else ``reduction`` itself.

    The detector's fixed pixel scales (the light blur, the valley test's neighbourhood,
    crack healing, the seed offset, the size under which touching grains are fused by the
    blur) are those of grains 2-20 px in radius, where it is validated (8-20 px/mm). On
    beads drawn larger their striations, cracks and glints are resolved into features as
    large as small grains and split them (a real slice with beads ~70 px across: 57 % of
    the beads found once unreduced, 93 % reduced 4 times). Reduced by area averaging to a
    largest radius of 11-22 px the texture averages out while the grains keep their
    shapes; sections measuring under 1.4 px of radius at the reduced size are not kept.

    Parameters
    ----------
    px_per_mm : float
        Image scale, pixels per mm.
    max_radius_mm : float
        Largest equivalent section radius kept, mm.
    reduction : int or "auto"
        The ``reduction`` option: "auto", or an integer >= 1 returned as it is.

    Returns
    -------
    int

    Raises
    ------
    RobotrackError
        For a ``reduction`` that is neither "auto" nor an integer >= 1.
    """
    if isinstance(reduction, str) and reduction == "auto":
        if not px_per_mm > 0:
            return 1
        return max(1, int(max_radius_mm * px_per_mm // _WORK_MAX_RADIUS_PX))
    if isinstance(reduction, int | np.integer) and not isinstance(reduction, bool):
        if reduction >= 1:
            return int(reduction)
    raise RobotrackError(f"reduction must be 'auto' or an integer >= 1, got {reduction!r}")


def _enlarge_mask(mask: np.ndarray, k: int, shape: tuple[int, int]) -> np.ndarray:
    """A mask of a frame reduced by ``k`` brought back to ``shape`` (each pixel a k x k
    block; rows and columns the reduction left out repeat the last ones)."""
    big = np.repeat(np.repeat(mask, k, axis=0), k, axis=1)
    h, w = shape
    if big.shape != (h, w):
        big = np.pad(big, ((0, h - big.shape[0]), (0, w - big.shape[1])), mode="edge")
    return big


#: A union of regions is one grain's pieces when its normalised polar moment
#: (:func:`_polar_moment`) is at most this (a disc: 1; a digitised disc with a rough edge:
#: up to about 1.03; two touching discs of radii 1 and 0.3, the most unequal pair kept
#: apart: 1.08).
_PIECE_DISC_J = 1.08
#: Least equivalent radius (pixels) of a union of pieces: grains of 12 px radius or more
#: are textured enough to fall apart (3 times _TEXTURE_MIN_PX); smaller ones are whole, or
#: fused, and a small grain beside a larger one makes a union of about that moment. Pieces
#: are looked for only when grains that large are common: ``r_max_px`` (by default 1.3
#: times the largest sphere radius) at least 1.5 times this (20 px/mm: 26 px; not at 10 or
#: 12 px/mm, where no grain was found in pieces and the search would cost 2-3 % of a frame).
_PIECE_MIN_PX = 12.0
#: Candidate pieces: pairs whose union could have a normalised polar moment below this
#: (two equal touching discs: 1.5, of radii 1 and 0.5: 1.26; two adjacent fifths of a disc:
#: 1.17, quarters: 1.22).
_PIECE_PAIR_J = 1.3
#: Most pieces of one grain.
_PIECE_MAX = 6


def _polar_moment(area, sx, sy, s2):
    """Normalised polar moment of inertia ``2 pi I / A**2`` of pixel sets from their pixel
    count ``A``, column and row sums and sum of ``x**2 + y**2`` (pixel squares: each adds
    its own 1/6): 1 for a disc, more for any other shape (the disc has the least moment for
    its area)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        inertia = s2 - (sx * sx + sy * sy) / area + area / 6.0
        return 2.0 * np.pi * inertia / (area * area)


def _merge_pieces(
    area: np.ndarray, sx: np.ndarray, sy: np.ndarray, hl: np.ndarray, r_max_px: float
) -> np.ndarray | None:
    """The root label of each label after joining the pieces of textured grains (``None``:
    nothing joined).

    A large grain whose texture (dark speckle, a streak across it, a bright rim around a dim
    centre) leaves holes in its core can get several markers, each with a piece of it
    (``area``, ``sx``, ``sy``: each label's pixels in ``hl`` and their column and row sums).
    Regions are one grain's pieces when their union is a disc, rounder than each piece
    (:func:`_polar_moment` at most ``_PIECE_DISC_J`` and below every piece's), of
    ``_PIECE_MIN_PX`` to ``r_max_px`` in equivalent radius. A grain is a disc already: its
    union with touching grains is not rounder than it. Groups of up to ``_PIECE_MAX``
    regions are grown from each region over the pairs whose union could be round from their
    areas and centroids alone (:func:`_nb_piece_pairs`, moment under ``_PIECE_PAIR_J``: two
    adjacent fifths of a disc, less round than each, are candidates too), the roundest union
    first (:func:`_nb_grow_pieces`); disjoint groups are joined, the roundest first.
    """
    if r_max_px < 1.5 * _PIECE_MIN_PX:
        return None
    a_min = math.pi * _PIECE_MIN_PX**2
    ids = np.flatnonzero(area > 0)
    if ids.size < 2:
        return None
    cx = sx[ids] / area[ids]
    cy = sy[ids] / area[ids]
    pi_, pj_ = _nb_piece_pairs(cx, cy, area[ids], float(r_max_px), 0.25 * a_min, _PIECE_PAIR_J)
    if pi_.size == 0:
        return None
    # the second moments of the candidates only
    cand, inv = np.unique(np.concatenate([pi_, pj_]), return_inverse=True)
    lab_c = ids[cand]
    lut = np.full(area.size, -1, np.int64)
    lut[lab_c] = np.arange(cand.size)
    s2c = _nb_lut_moments(hl, lut, cand.size)
    ia, ib = inv[: pi_.size], inv[pi_.size :]
    # neighbour lists of the candidates (both ways)
    src = np.concatenate([ia, ib])
    dst = np.concatenate([ib, ia])
    order = np.argsort(src, kind="stable")
    nbr = dst[order]
    start = np.searchsorted(src[order], np.arange(cand.size + 1))
    ac, xc, yc = area[lab_c], sx[lab_c], sy[lab_c]
    jm = _polar_moment(ac, xc, yc, s2c)
    a_max = math.pi * r_max_px**2
    gj, gm = _nb_grow_pieces(
        ac, xc, yc, s2c, jm, start, nbr, _PIECE_MAX, a_min, a_max, _PIECE_DISC_J
    )
    found = np.flatnonzero(np.isfinite(gj))
    if found.size == 0:
        return None
    root = np.arange(area.size)
    used = np.zeros(cand.size, bool)
    for g in found[np.argsort(gj[found], kind="stable")]:
        mem = gm[g][gm[g] >= 0]
        if used[mem].any():
            continue
        used[mem] = True
        root[lab_c[mem]] = lab_c[mem[0]]
    return root


def segment_grains(
    frame: np.ndarray,
    *,
    px_per_mm: float,
    min_radius_mm: float,
    max_radius_mm: float,
    invert: bool = False,
    method: str = "seeded",
    reduction: int | str = "auto",
) -> Segmentation:
    """Detect grains (bright discs on a dark field) in one frame.

    Parameters
    ----------
    frame : numpy.ndarray
        2-D grey frame, any integer or float dtype (grey levels).
    px_per_mm : float
        Image scale, pixels per mm.
    min_radius_mm, max_radius_mm : float
        Smallest and largest equivalent section radius kept, mm.
    invert : bool
        Dark grains on a bright field.
    method : {"seeded", "watershed"}
        Division of touching grains among their markers: ``"seeded"`` (default) gives each
        pixel to the nearest seed disc (one OpenCV distance transform, exact for touching
        discs, fast); ``"watershed"`` floods the extent mask's distance transform
        (``skimage.segmentation.watershed``; follows irregular necks, slower).
    reduction : int or "auto"
        Integer factor the frame is reduced by (area averaging) before detection: "auto"
        (default) is :func:`reduction_factor` (1 unless the largest grain radius is 22 px
        or more); 1 works on the frame as it is. Positions, radii and areas are returned in
        the frame's own pixels, the masks at its size; ``extra["reduction"]`` is the factor
        and ``normalised`` and the other ``extra`` images are at the reduced size.

    Returns
    -------
    Segmentation
        ``extra["edge_sigma_px"]`` is the image's blur measured on the grains' edges (the
        median width from a quarter to three quarters of a grain's level, in Gaussian
        sigmas, pixels of the size detection works at; NaN with fewer than 20 grains of
        4 px or more); from 1.5 px on the frame is detected again with the pixel scales
        bound to the blur (the valley test's neighbourhood, the size of grains fused by the
        blur) widened by its ratio to 1 px, the sharp images' width: ``extra["blur_scale"]``
        (1 for a sharp frame). ``extra["too_large_area_px"]`` is the area (px, at the size
        detection works at) of the bright regions dropped for being larger than
        ``max_radius_mm``. ``extra["smooth_px"]`` is the sigma (px) of the Gaussian
        smoothing the frame was detected after: 0.8, more for a frame whose pixel noise is
        over 11 % of the grains' median level (:func:`_smoothing_for_noise`; the contrast a
        grain needs is then measured against the noise left by it).
    """
    k = reduction_factor(px_per_mm, max_radius_mm, reduction)
    f = np.asarray(frame)
    if k == 1 or f.ndim != 2 or min(f.shape) < 2 * k:
        return _segment(f, px_per_mm, min_radius_mm, max_radius_mm, invert, method)
    h, w = f.shape
    f = _cv_frame(f)
    small = cv2.resize(
        np.ascontiguousarray(f[: h // k * k, : w // k * k]),
        (w // k, h // k),
        interpolation=cv2.INTER_AREA,
    )
    seg = _segment(small, px_per_mm / k, min_radius_mm, max_radius_mm, invert, method)
    g = seg.grains
    g["x_px"] = (g["x_px"] + 0.5) * k - 0.5
    g["y_px"] = (g["y_px"] + 0.5) * k - 0.5
    g["r_px"] = g["r_px"] * k
    g["area_px"] = g["area_px"] * (k * k)
    seg.grain_mask = _enlarge_mask(seg.grain_mask, k, (h, w))
    seg.dark_mask = _enlarge_mask(seg.dark_mask, k, (h, w))
    seg.extra["reduction"] = k
    return seg


@dataclass(frozen=True)
class _Prepared:
    """What :func:`_segment_at` needs that does not depend on the blur: the normalised
    image and its envelope (:func:`_normalise`), the noise sigma (grey levels), the core
    threshold, and the radii (pixels) searched for (``r_min_px`` .. ``r_max_px``) and kept
    from (``r_keep_px``)."""

    n: np.ndarray
    env: _Envelope
    noise: float
    thr: float
    r_min_px: float
    r_max_px: float
    r_keep_px: float


def _segment(
    frame: np.ndarray,
    px_per_mm: float,
    min_radius_mm: float,
    max_radius_mm: float,
    invert: bool,
    method: str,
) -> Segmentation:
    """:func:`segment_grains` on a frame as it is (no reduction): smoothed for its noise,
    detected with the pixel scales of a sharp image, and again with them widened when its
    grains' edges show it blurred (:data:`_BLUR_ADAPT_SIGMA_PX`; the illumination
    correction, the noise and the threshold do not depend on the blur and are computed
    once)."""
    if method not in _METHODS:
        known = ", ".join(sorted(_METHODS))
        raise RobotrackError(f"unknown detection method {method!r} (known: {known})")
    if px_per_mm <= 0:
        raise RobotrackError(f"px_per_mm must be > 0, got {px_per_mm}")
    if not 0 < min_radius_mm < max_radius_mm:
        raise RobotrackError(
            f"need 0 < min radius < max radius, got {min_radius_mm} and {max_radius_mm} mm"
        )
    r_min_px = max(_MIN_RADIUS_PX, min_radius_mm * px_per_mm)
    r_max_px = max(r_min_px + 1.0, max_radius_mm * px_per_mm)
    noise = _noise_sigma(frame)
    n, env = _normalise(frame, r_max_px, invert)
    step = (
        slice(None, None, max(1, n.shape[0] // 256)),
        slice(None, None, max(1, n.shape[1] // 256)),
    )
    # the smoothing is for the noise on the grains, where it splits them: shot noise is
    # larger there than on the dark floor that most of a loose bed's pixels show
    thr = _class_split(n[step])
    on_grains = _noise_sigma(frame, n, thr)
    smooth = _smoothing_for_noise(max(noise, on_grains), env)
    if smooth > _SMOOTH_SIGMA_PX:
        n, env = _normalise(frame, r_max_px, invert, smooth)
        thr = _class_split(n[step])
    # (the core's threshold a little under the class split: grains dimmer than their
    # neighbours, e.g. beads lit less deep in the sheet, fall just under it)
    thr *= _CORE_OTSU_FRACTION
    prep = _Prepared(
        n=n,
        env=env,
        # (the noise a grain's level is tested against is that left by the smoothing, in
        # units of the light smoothing's: a Gaussian of sigma s leaves noise ~ 1 / s)
        noise=noise * _SMOOTH_SIGMA_PX / smooth,
        thr=thr,
        r_min_px=r_min_px,
        r_max_px=r_max_px,
        r_keep_px=max(_MIN_MEASURED_RADIUS_PX, min_radius_mm * px_per_mm),
    )
    seg = _segment_at(frame, prep, invert, method, 1.0)
    sigma = seg.extra.get("edge_sigma_px", float("nan"))
    adapt = _BLUR_ADAPT_SIGMA_PX if smooth <= _SMOOTH_SIGMA_PX else _BLUR_ADAPT_SMOOTHED_SIGMA_PX
    if np.isfinite(sigma) and sigma >= adapt:
        seg = _segment_at(frame, prep, invert, method, sigma / _SHARP_EDGE_SIGMA_PX)
        seg.extra["edge_sigma_px"] = sigma
    seg.extra["smooth_px"] = smooth
    return seg


def _segment_at(
    frame: np.ndarray, prep: _Prepared, invert: bool, method: str, blur: float
) -> Segmentation:
    """:func:`_segment` with the blur-bound pixel scales (the valley test's neighbourhood,
    the size of grains fused by the blur) widened ``blur`` times."""
    n, env, noise, thr = prep.n, prep.env, prep.noise, prep.thr
    r_min_px, r_max_px = prep.r_min_px, prep.r_max_px
    low = 0.5 * thr
    # the core: above the threshold and not in a valley (darker than _VALLEY_FRACTION of the
    # brightest pixel within _VALLEY_RADIUS_PX): the blur fills the gaps between touching
    # small grains (the interstice of three, the neck of two) above a global threshold
    ndil = cv2.dilate(n, _ellipse(max(_VALLEY_RADIUS_PX, round(_VALLEY_RADIUS_PX * blur))))
    fused_max = _FUSED_MAX_PX * blur
    core = _heal_cracks(_nb_core(n, ndil, thr, _VALLEY_FRACTION), n, ndil, thr)
    extent = n > low
    core = _fill_texture_holes(core, n, ndil, thr)
    dist = cv2.distanceTransform(core, cv2.DIST_L2, 5)
    m = max(2, round(0.5 * r_min_px))
    # every local-maximum pixel is a candidate (plateaus and ridges give several; they are
    # merged below, never joined by connectivity, which can chain a neck to a grain)
    thr_peak = np.float32(max(1.0, 0.6 * r_min_px))
    py_, px_ = _nb_peaks(dist, cv2.dilate(dist, _ellipse(m)), thr_peak, _NO_REGION, 0, 0)
    npk = len(px_) + 1
    if npk <= 1:
        return Segmentation(
            grains=pd.DataFrame(columns=["x_px", "y_px", "r_px", "area_px", "brightness", "level"]),
            grain_mask=np.zeros(n.shape, bool),
            dark_mask=~extent,
            normalised=n,
            threshold=thr,
            extra={
                "reduction": 1,
                "edge_sigma_px": float("nan"),
                "blur_scale": blur,
                "too_large_area_px": 0.0,
            },
        )
    cents = np.column_stack([px_, py_]).astype(float)
    vals = dist[py_, px_].astype(float)
    keep = _merge_peaks(cents, vals, dist, r_max_px)
    kx, ky, kd = cents[keep, 0], cents[keep, 1], vals[keep]
    ext8 = extent.view(np.uint8)

    def label(kx, ky, kd):
        if method == "watershed":
            from skimage.segmentation import watershed

            markers = np.zeros(n.shape, np.int32)
            mx = np.clip(np.rint(kx).astype(np.intp), 0, n.shape[1] - 1)
            my = np.clip(np.rint(ky).astype(np.intp), 0, n.shape[0] - 1)
            markers[my, mx] = np.arange(1, len(kx) + 1)
            markers[~extent] = 0  # markers must lie in the extent mask
            dist_ext = cv2.distanceTransform(ext8, cv2.DIST_L2, 5)
            return watershed(-dist_ext, markers, mask=extent).astype(np.int32)
        return _seed_labels(ext8, kx, ky, kd)

    lab = label(kx, ky, kd)
    # regions far larger than their inscribed disc are touching grains fused by the blur
    # (small grains in a dense bed): find their grains as scale-space (LoG) blobs instead
    core_area, far = _nb_label_extent(lab, core, np.ascontiguousarray(kx), np.ascontiguousarray(ky))
    core_area, far = core_area[1:], far[1:]
    # (the inscribed radius here is that of the core with thin dark streaks closed, so
    # that striations across a grain do not make it look fused)
    closed = cv2.morphologyEx(core, cv2.MORPH_CLOSE, _ellipse(1))
    dclosed = cv2.distanceTransform(closed, cv2.DIST_L2, 5)
    mxi = np.clip(np.rint(kx).astype(np.intp), 0, n.shape[1] - 1)
    myi = np.clip(np.rint(ky).astype(np.intp), 0, n.shape[0] - 1)
    dk = np.maximum(kd, _dilate_at(dclosed, myi, mxi, 1))
    disc_area = np.pi * np.maximum(dk, 1.0) ** 2
    fused = core_area > _FUSED_RATIO * disc_area
    # a region a little larger than its inscribed disc, or reaching well beyond it, may be a
    # grain with a small one fused to its side
    bumpy = (core_area > _BUMP_RATIO * disc_area) | (far - dk > _PROTRUSION_PX)
    # core pixels that no marker reaches: a grain whose distance peak was merged into a
    # neighbour's (small touching grains, fused by the blur into one thick core) lies there;
    # it is found as a blob too
    region, bbox = _nb_fused_region(lab, core, np.concatenate([[False], bumpy]))
    if bbox[0] < bbox[1]:
        bx, by, bd, br_, _strength, nested = _log_blobs(
            n, region, bbox, dist, r_min_px, float(kd.max())
        )
        # blur fuses touching grains only when they are a few pixels across; larger blobs
        # inside a region are its texture or striations, not grains. A blob is a grain when
        # it is about as large as the region's inscribed disc (fused grains of one size),
        # or when it lies outside that disc (a small grain fused to a larger one's side, of
        # any size up to _FUSED_MAX_PX: a grain's texture lies inside it); a small blob
        # inside a larger grain's disc is its texture.
        # the region under each blob (0: none)
        bxi, byi = bx.astype(np.intp), by.astype(np.intp)
        owner = lab[byi, bxi].astype(np.intp)
        dk0 = np.concatenate([[0.0], dk])
        sep = np.hypot(
            bx - np.concatenate([[0.0], kx])[owner], by - np.concatenate([[0.0], ky])[owner]
        )
        strong = (_strength >= _LOG_MIN) & ~nested
        small = br_ <= fused_max
        # (a nested blob too, in a region that holds several grains' area: the response of
        # the cluster of three touching small grains covers theirs)
        multi = np.concatenate([[False], core_area > _MULTI_RATIO * disc_area])
        comparable = (
            small
            & (_strength >= _LOG_MIN)
            & (~nested | multi[owner])
            & (br_ >= _BLOB_MIN_SCALE * dk0[owner])
        )
        # (outside the disc of the region's own area too: a rim or notch of a large
        # textured grain makes its inscribed disc smaller than the grain)
        r_eq0 = np.concatenate([[0.0], np.sqrt(core_area / np.pi)])
        reach = np.maximum(dk0[owner], r_eq0[owner])
        # (a nested blob counts: the larger grain's response covers the small one's; a weaker
        # response is enough beside a grain small enough to be blurred into it)
        side = (_strength >= _LOG_MIN) | (dk0[owner] <= fused_max)
        # (and whole in the frame: the response of a disc cut by the frame's edge is not a
        # disc's)
        hh, ww = n.shape
        inframe = (bx >= br_) & (by >= br_) & (bx <= ww - 1 - br_) & (by <= hh - 1 - br_)
        outside = small & side & inframe & (sep >= reach + 0.5 * br_)
        n_comp = np.bincount(owner[comparable], minlength=len(kx) + 1)
        n_out = np.bincount(owner[outside], minlength=len(kx) + 1)
        replace = np.zeros(len(kx) + 1, bool)
        replace[1:] = fused & (n_comp[1:] >= 2)  # a region of fused grains of one size
        add = np.zeros(len(kx) + 1, bool)
        add[1:] = bumpy & ~replace[1:] & (n_out[1:] >= 1)  # small grains beside a large one
        use = (replace[owner] & (comparable | outside)) | (add[owner] & outside)
        split = replace | add
        if split.any():
            # a region that gains grains keeps its own marker, as one of its blobs
            aid = np.flatnonzero(add[1:])
            bxs = np.concatenate([bx[use], kx[aid]])
            bys = np.concatenate([by[use], ky[aid]])
            bds = np.concatenate([bd[use], kd[aid]])
            bown = np.concatenate([owner[use], aid + 1])
            if method == "seeded":
                # (the split regions' labels stay, without pixels: not renumbered)
                _relabel_split(lab, split, bxs, bys, bds, bown)
                kx = np.concatenate([kx, bxs])
                ky = np.concatenate([ky, bys])
                kd = np.concatenate([kd, bds])
            else:
                keep_old = ~split[1:]
                kx = np.concatenate([kx[keep_old], bxs])
                ky = np.concatenate([ky[keep_old], bys])
                kd = np.concatenate([kd[keep_old], bds])
                lab = label(kx, ky, kd)
        # a blob in the unreached core, as thick as its scale (not a thin tail of a grain
        # beyond its marker's reach), small enough to have been fused by the blur, is a grain
        # (and whole in the frame)
        new = (owner == 0) & small & strong & inframe & (dist[byi, bxi] >= _FREE_MIN_THICK * br_)
        if new.any():
            nx, ny, nd = bx[new], by[new], bd[new]
            if method == "seeded":
                # the unlabelled extent pixels within each new seed's reach
                _nb_assign_free(
                    lab,
                    ext8,
                    bxi[new].astype(np.int64),
                    byi[new].astype(np.int64),
                    np.maximum(nd - _SEED_OFFSET, 0.0) + _SEED_OFFSET + 3.0 + 0.25 * nd,
                    len(kx) + 1,
                )
            kx = np.concatenate([kx, nx])
            ky = np.concatenate([ky, ny])
            kd = np.concatenate([kd, nd])
            if method != "seeded":
                lab = label(kx, ky, kd)
    nl = len(kx)
    dmax_l = np.zeros(nl + 1)
    dmax_l[1:] = kd
    # each grain's plateau level and raw brightness: box means (3 or 5 px, never wider than
    # the grain) at its marker, so striations and texture average out
    kxi = np.clip(np.rint(kx).astype(np.intp), 0, n.shape[1] - 1)
    kyi = np.clip(np.rint(ky).astype(np.intp), 0, n.shape[0] - 1)
    # (the raw frame is read at the boxes only, not converted whole)
    raw = np.asarray(frame)
    raw_max = float(raw.max()) if invert else None
    lv, br = _box_means([n, raw], kxi, kyi, kd)
    if raw_max is not None:  # inverted grey levels, max - value
        br = np.float32(raw_max) - br
    level = np.concatenate([[0.0], lv]).astype(np.float32)
    bright = np.concatenate([[0.0], br])
    # per-grain sums over the pixels of each region at or above half its grain's level
    half_level = 0.5 * level
    half_level[0] = np.inf
    area, sx, sy, hl = _nb_half_sums(lab, n, half_level, nl + 1)
    a25, a75 = _nb_quartile_areas(lab, n, half_level, nl + 1, _EDGE_ROW_STEP)
    # the image's blur: the median width of the grains' edges from a quarter to three
    # quarters of their level, in Gaussian sigmas (1.349 sigma for a blurred step edge)
    wide = (dmax_l >= _EDGE_MIN_RADIUS_PX) & (a75 > 0)
    edge_sigma = (
        float(np.median(np.sqrt(a25[wide] / np.pi) - np.sqrt(a75[wide] / np.pi))) / 1.349
        if wide.sum() >= _EDGE_MIN_GRAINS
        else float("nan")
    )
    # pieces of one textured grain (several markers in it) are joined
    root = _merge_pieces(area, sx, sy, hl, r_max_px)
    if root is not None:
        _nb_relabel(hl, root.astype(np.int32))
        # (a group's level and brightness: its pieces', weighted by their areas)
        wsum = np.bincount(root, weights=area, minlength=nl + 1)
        grp = wsum > 0
        for v in (level, bright):
            v[grp] = np.bincount(root, weights=area * v, minlength=nl + 1)[grp] / wsum[grp]
        sx, sy = (np.bincount(root, weights=v, minlength=nl + 1) for v in (sx, sy))
        area = wsum
    with np.errstate(invalid="ignore", divide="ignore"):
        x = sx / area
        y = sy / area
    r = np.sqrt(area / np.pi)
    # contrast of each grain above the dark floor, grey levels: pure noise makes "grains"
    # of a few noise sigmas at most
    cyx = np.clip(np.rint(np.nan_to_num(np.column_stack([y, x]))).astype(int), 0, None)
    cyx[:, 0] = np.minimum(cyx[:, 0], n.shape[0] - 1)
    cyx[:, 1] = np.minimum(cyx[:, 1], n.shape[1] - 1)
    contrast = level * env.at(cyx[:, 0], cyx[:, 1])
    visible = contrast >= _MIN_CONTRAST * noise
    ok = (area > 0) & (r >= prep.r_keep_px) & (r <= r_max_px) & visible
    ok[0] = False
    # (regions dropped for being larger than the largest grain: grains larger than the
    # radius range, or a wrong image scale, lose their area here)
    too_large = (r > r_max_px) & visible
    too_large[0] = False
    good_ids = np.flatnonzero(ok)
    grain_mask = _nb_lut_mask(hl, ok)
    grains = pd.DataFrame(
        {
            "x_px": x[good_ids],
            "y_px": y[good_ids],
            "r_px": r[good_ids],
            "area_px": area[good_ids],
            "brightness": bright[good_ids],
            "level": level[good_ids],
        }
    )
    return Segmentation(
        grains=grains,
        grain_mask=grain_mask,
        dark_mask=~extent,
        normalised=n,
        threshold=thr,
        extra={
            "half_labels": hl,
            "dmax": dmax_l,
            "accepted": ok,
            "reduction": 1,
            "edge_sigma_px": edge_sigma,
            "blur_scale": blur,
            "too_large_area_px": float(area[too_large].sum()),
        },
    )


#: Most grains whose solidity is measured for the polarity score.
_POLARITY_SAMPLE = 300


def polarity_score(seg: Segmentation) -> float:
    """How disc-like the segmented grains are: median solidity (dimensionless, ~1 for discs).

    Solidity is a grain's area over its convex hull's. Round grains score near 1; with the
    wrong polarity the "grains" are the interstices between the real ones (concave
    triangles) or the fluid network with the real grains as holes, which score far lower.
    The median is taken over at most ``_POLARITY_SAMPLE`` grains (every k-th one).
    """
    from skimage.measure import regionprops

    if len(seg.grains) == 0:
        return 0.0
    accepted = seg.extra["accepted"]
    hl = seg.extra["half_labels"]
    # a median needs no more than a few hundred grains: every k-th grain of at least 12
    # pixels, spread over the frame (the convex hulls are the slow part)
    area = np.bincount(hl.ravel(), minlength=accepted.size)
    ids = np.flatnonzero(accepted & (area >= 12))
    if ids.size > _POLARITY_SAMPLE:
        ids = ids[:: int(math.ceil(ids.size / _POLARITY_SAMPLE))]
    sel = np.zeros(accepted.size, bool)
    sel[ids] = True
    lab = np.where(sel[hl], hl, 0)
    sol = [p.solidity for p in regionprops(lab) if p.area >= 12]
    return float(np.median(sol)) if sol else 0.0


# --------------------------------------------------------------------------- robot


@dataclass
class Robot:
    """The robot in one frame: head position (mm), heading and silhouette mask."""

    head_mm: tuple[float, float]
    heading_rad: float
    mask: np.ndarray | None = None

    @property
    def axis(self) -> np.ndarray:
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

    Returns
    -------
    Robot or None
        ``None`` when no region is large enough.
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

    Uses ``head_x_mm``, ``head_y_mm``, ``tail_x_mm``, ``tail_y_mm`` (heading from tail to
    head); ``None`` when the frame is missing or was not tracked.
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


# --------------------------------------------------------------------------- boxes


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


# --------------------------------------------------------------------------- maps


class PhiMap:
    """Accumulates counts and medium area on a grid (mm) in the robot's or image's frame.

    Parameters
    ----------
    x_range_mm, y_range_mm : (float, float)
        Extent of the grid, mm (in the robot's frame: x along the heading from the head,
        negative behind; y across, to the robot's left in image coordinates).
    cell_mm : float
        Cell size, mm.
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
        """Add one frame (origin and angle: the robot's head and heading, or 0)."""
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
        """The map as a table with :data:`MAP_COLUMNS` (one row per cell)."""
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


def _recovery_model(s: np.ndarray, plateau: float, depth: float, ell: float) -> np.ndarray:
    return plateau - depth * np.exp(-s / ell)


def fit_recovery(
    phi_map: pd.DataFrame,
    *,
    band_mm: float,
    value: str = "phi_over_phi_o",
    min_area_mm2: float = 1.0,
) -> dict[str, float]:
    """Fit the burrow's closing behind the robot: ``v(s) = plateau - depth * exp(-s / l)``.

    Parameters
    ----------
    phi_map : pandas.DataFrame
        A map in the robot's frame (:data:`MAP_COLUMNS`), x negative behind the head.
    band_mm : float
        Half width of the band about the robot's axis that is averaged, mm.
    value : str
        ``"phi_over_phi_o"`` (count based) or ``"area_fraction"``.
    min_area_mm2 : float
        Least medium area of a distance bin to use it, mm².

    Returns
    -------
    dict
        ``recovery_distance_mm`` (``l``), ``recovery_depth``, ``recovery_plateau``; NaN when
        the profile cannot be fitted, shows no depletion, or its length runs to a bound
        (0.25 mm, or twice the profile's length).
    """
    nan = {
        "recovery_distance_mm": float("nan"),
        "recovery_depth": float("nan"),
        "recovery_plateau": float("nan"),
    }
    m = phi_map[(phi_map["x_mm"] < 0) & (phi_map["y_mm"].abs() <= band_mm)]
    if m.empty:
        return nan
    if value == "phi_over_phi_o":
        if m["phi_over_phi_o"].isna().all():
            return nan
        ref = (m["number_density_mm2"] / m["phi_over_phi_o"]).dropna()
        ref = float(ref.iloc[0]) if len(ref) else float("nan")
        grp = m.groupby("x_mm").agg(n=("n_grains", "sum"), a=("medium_area_mm2", "sum"))
        grp = grp[grp["a"] >= min_area_mm2]
        prof = grp["n"] / grp["a"] / ref
    else:
        m = m.assign(g=m["area_fraction"] * m["medium_area_mm2"])
        grp = m.groupby("x_mm").agg(g=("g", "sum"), a=("medium_area_mm2", "sum"))
        grp = grp[grp["a"] >= min_area_mm2]
        prof = grp["g"] / grp["a"]
    prof = prof.dropna()
    if len(prof) < 4:
        return nan
    s = -prof.index.to_numpy(float)
    v = prof.to_numpy(float)
    span = float(s.max() - s.min())
    lo_l, hi_l = 0.25, max(1.0, 2.0 * span)
    p0 = [float(np.median(v[s >= np.median(s)])), max(1e-3, float(v.max() - v.min())), span / 4]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            popt, _ = curve_fit(
                _recovery_model,
                s,
                v,
                p0=p0,
                bounds=([0.0, 0.0, lo_l], [10.0, 10.0, hi_l]),
                maxfev=5000,
            )
    except (RuntimeError, ValueError):
        return nan
    # a length at a bound, or no depletion at all, is no recovery that was measured
    if not (lo_l * 1.01 < popt[2] < hi_l * 0.99) or popt[1] <= 1e-3:
        return nan
    return {
        "recovery_distance_mm": float(popt[2]),
        "recovery_depth": float(popt[1]),
        "recovery_plateau": float(popt[0]),
    }


def summarize(
    series: pd.DataFrame,
    *,
    plane_mm: float | None,
    reference: tuple[float, float] | None,
    reference_phi: float,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One summary row (:data:`SUMMARY_COLUMNS`) from the per-frame series."""

    def stat(col: str, fn: str) -> float:
        v = series[col].dropna() if col in series else pd.Series(dtype=float)
        if v.empty:
            return float("nan")
        return float(v.mean()) if fn == "mean" else float(v.std(ddof=1)) if len(v) > 1 else 0.0

    row: dict[str, Any] = {
        "n_frames": len(series),
        "plane_mm": plane_mm,
        "n_grains_mean": stat("n_grains", "mean"),
        "n_grains_std": stat("n_grains", "std"),
        "medium_area_mm2_mean": stat("medium_area_mm2", "mean"),
        "number_density_mm2_mean": stat("number_density_mm2", "mean"),
        "area_fraction_mean": stat("area_fraction", "mean"),
        "area_fraction_std": stat("area_fraction", "std"),
        "phi_over_phi_o_mean": stat("phi_over_phi_o", "mean"),
        "phi_over_phi_o_std": stat("phi_over_phi_o", "std"),
        "phi_mean": stat("phi", "mean"),
        "phi_std": stat("phi", "std"),
        "phi_area_over_phi_o_mean": (
            stat("area_fraction", "mean") / reference[1] if reference else float("nan")
        ),
        "reference_number_density_mm2": reference[0] if reference else float("nan"),
        "reference_area_fraction": reference[1] if reference else float("nan"),
        "reference_phi": reference_phi,
    }
    row.update(extra or {})
    return row
