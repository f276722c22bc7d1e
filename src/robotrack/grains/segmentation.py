"""Grain detection in one laser-sheet frame: :func:`segment_grains` and its result
:class:`Segmentation`.

Pipeline for one frame (bright grains on a dark field; ``invert`` for dark grains on a
bright one), one module per step:

1. **Illumination correction** (:mod:`robotrack.grains.illumination`): a light smoothing
   against noise (more for a noisy frame), the dark floor subtracted, the result divided by
   a smooth envelope of the grains' plateau level; the core threshold from Otsu's split.
2. **Core and markers** (:mod:`robotrack.grains.markers`): the core mask, less the
   valleys between touching grains, its cracks healed and its texture holes filled; the
   markers are the maxima of its distance transform.
3. **Splitting touching grains** (:mod:`robotrack.grains.splitting`): the extent mask
   divided among the markers (nearest seed disc, or a watershed); regions of small grains
   fused by the blur re-seeded by scale-space blobs (:mod:`robotrack.grains.blobs`).
4. **Per grain** (:mod:`robotrack.grains.measurement`): the plateau level, the half-level
   extent, pieces of textured grains joined, centroid, radius, brightness, the contrast
   test.
5. **Blur.** The frame's blur is measured on its grains' edges; a blurred frame is detected
   again with the blur-bound pixel scales widened (:func:`_segment`).

Large grains in pixels are detected on a frame reduced by an integer factor
(:func:`reduction_factor`). Whole-frame filters are OpenCV's; the steps that were chains of
NumPy passes over flat pixel lists or per-grain loops are compiled kernels
(:mod:`robotrack.grains._kernels`, releasing the GIL: frames can be segmented by threads in
parallel). Every step is a pure function of its arrays.

Coordinates: pixel (row r, column c) has its centre at ``(x, y) = (c, r) / px_per_mm`` mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import pandas as pd

from ..errors import RobotrackError
from ._morphology import _cv_frame, _enlarge_mask
from .illumination import _SMOOTH_SIGMA_PX, _prepare, _Prepared
from .markers import _core_mask, _markers
from .measurement import _measure_regions
from .splitting import _METHODS, _label, _split_fused

__all__ = [
    "MIN_RESOLVED_RADIUS_PX",
    "Segmentation",
    "default_radii_mm",
    "polarity_score",
    "reduction_factor",
    "segment_grains",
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

    Parameters
    ----------
    config : dict
        A loaded configuration (:func:`robotrack.load_config`); its ``medium`` table's
        ``grain_diameter_min_mm`` and ``grain_diameter_max_mm`` (mm).

    Returns
    -------
    (float, float)
        The smallest and largest section radius, mm.

    Examples
    --------
    >>> from robotrack import load_config
    >>> from robotrack.grains import default_radii_mm
    >>> default_radii_mm(load_config())  # beads of 0.5-2 mm
    (0.125, 1.3)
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
        The illumination-corrected image (grain plateau ~ 1, fluid ~ 0; at the size
        detection works at).
    threshold : float
        The core threshold in the normalised image (dimensionless).
    extra : dict
        What the detection measured on the way (see :func:`segment_grains`): among them
        ``reduction``, ``edge_sigma_px``, ``smooth_px``, ``blur_scale`` and
        ``too_large_area_px``.
    """

    grains: pd.DataFrame
    grain_mask: np.ndarray
    dark_mask: np.ndarray
    normalised: np.ndarray
    threshold: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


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
        The factor, at least 1.

    Raises
    ------
    RobotrackError
        For a ``reduction`` that is neither "auto" nor an integer >= 1.

    Examples
    --------
    >>> from robotrack.grains import reduction_factor
    >>> [reduction_factor(ppm, 1.3) for ppm in (10.0, 20.0, 35.0)]
    [1, 2, 4]
    >>> reduction_factor(35.0, 1.3, 1)
    1
    """
    if isinstance(reduction, str) and reduction == "auto":
        if not px_per_mm > 0:
            return 1
        return max(1, int(max_radius_mm * px_per_mm // _WORK_MAX_RADIUS_PX))
    if isinstance(reduction, int | np.integer) and not isinstance(reduction, bool):
        if reduction >= 1:
            return int(reduction)
    raise RobotrackError(f"reduction must be 'auto' or an integer >= 1, got {reduction!r}")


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
        over 11 % of the grains' median level (the contrast a grain needs is then measured
        against the noise left by it).

    Raises
    ------
    RobotrackError
        A frame that is not 2-D, a scale that is not positive, radii not ordered
        ``0 < min < max``, an unknown method or a bad reduction.

    Examples
    --------
    >>> from robotrack.grains import segment_grains
    >>> from robotrack.synth import render_grains
    >>> res = render_grains(n_frames=1, px_per_mm=12.0, width=240, height=160, phi=0.4,
    ...                     robot=False, burrow=False, seed=1)
    >>> frame = next(iter(res.frames()))
    >>> seg = segment_grains(frame, px_per_mm=12.0, min_radius_mm=0.125, max_radius_mm=1.3)
    >>> list(seg.grains.columns)
    ['x_px', 'y_px', 'r_px', 'area_px', 'brightness', 'level']
    >>> seg.grain_mask.shape, seg.extra["reduction"], seg.extra["smooth_px"]
    ((160, 240), 1, 0.8)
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
    r_keep_px = max(_MIN_MEASURED_RADIUS_PX, min_radius_mm * px_per_mm)
    prep = _prepare(frame, r_min_px, r_max_px, r_keep_px, invert)
    smooth = prep.smooth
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
    the size of grains fused by the blur) widened ``blur`` times: core and markers, the
    extent divided among them, fused regions re-seeded, each grain measured."""
    n, thr = prep.n, prep.thr
    extent = n > 0.5 * thr
    core, dist = _core_mask(n, thr, blur)
    found = _markers(dist, prep.r_min_px, prep.r_max_px)
    if found is None:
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
    kx, ky, kd = found
    lab = _label(extent, kx, ky, kd, method)
    lab, kx, ky, kd = _split_fused(
        n, lab, core, dist, extent, kx, ky, kd, prep.r_min_px, blur, method
    )
    grains, grain_mask, measured = _measure_regions(frame, prep, lab, kx, ky, kd, invert)
    return Segmentation(
        grains=grains,
        grain_mask=grain_mask,
        dark_mask=~extent,
        normalised=n,
        threshold=thr,
        extra={
            "half_labels": measured["half_labels"],
            "dmax": measured["dmax"],
            "accepted": measured["accepted"],
            "reduction": 1,
            "edge_sigma_px": measured["edge_sigma_px"],
            "blur_scale": blur,
            "too_large_area_px": measured["too_large_area_px"],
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

    Parameters
    ----------
    seg : Segmentation
        A frame's detections (:func:`segment_grains`).

    Returns
    -------
    float
        The median solidity (dimensionless; 0 without grains).

    Examples
    --------
    >>> from robotrack.grains import polarity_score, segment_grains
    >>> from robotrack.synth import render_grains
    >>> res = render_grains(n_frames=1, px_per_mm=12.0, width=240, height=160, phi=0.5,
    ...                     robot=False, burrow=False, seed=1)
    >>> frame = next(iter(res.frames()))
    >>> kw = dict(px_per_mm=12.0, min_radius_mm=0.125, max_radius_mm=1.3)
    >>> polarity_score(segment_grains(frame, **kw)) > 0.88  # round grains
    True
    >>> polarity_score(segment_grains(255 - frame, **kw)) < 0.88  # the wrong polarity
    True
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
