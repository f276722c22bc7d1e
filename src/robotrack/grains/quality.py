"""Checks of a grains run's input: the polarity of the frames (:func:`_check_polarity`),
and the warnings of frames too blurred, too noisy, at too low a resolution, or with grains
larger than the radius range (:func:`stage_warnings`), each with the thresholds it tests and
where they were measured."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import RobotrackError
from .illumination import _SMOOTH_SIGMA_PX
from .segmentation import MIN_RESOLVED_RADIUS_PX, Segmentation, polarity_score, segment_grains

__all__ = ["NO_FRAME_RATE_NOTE", "stage_warnings"]

#: Solidity below which the segmentation is suspected of having the wrong polarity.
_POLARITY_MIN_SCORE = 0.88

#: Median grain-edge width (Gaussian sigma, px) from which the stage warns that the frames
#: are blurred: sharp frames measure 0.65-1.45 px (renders, real slices); the cross-check
#: beds blurred to 1.3 px lose 1.5-2.3 % of their grains, to 1.6-1.9 px 3-10 %
#: (``benchmarks/bench_grains.py robust``).
_BLURRED_EDGE_SIGMA_PX = 1.5

#: Median smoothing (px) from which the stage warns that the frames are noisy: smoothed
#: 1.4 px (noise ~20 % of the grains' level: +25 grey levels, or photon noise of 50
#: photons at full scale) the cross-check beds lose 0.1-3 % of their grains, 1.7 px (the
#: most, noise of 24 % and more: +35, or 30 photons) 2.5-12 %.
_NOISY_SMOOTH_PX = 1.5

#: Fraction of the bright area (grains kept plus regions dropped as larger than the largest
#: grain radius) in dropped regions above which the stage warns: on our renders and the
#: cross-check renderer's at 8-20 px/mm and on the real slices at their own scales it is 0,
#: 2.5 % on one blurred 3-D scan slice; the orbeez slice taken at 8 px/mm instead of 12 (its
#: beads 1.5 times too large in mm) drops 52 %.
_TOO_LARGE_MAX_FRACTION = 0.05

#: The note of a recording of several frames without a frame rate (the times are blank).
NO_FRAME_RATE_NOTE = "no frame rate: t_s left blank; give --fps for times and speeds"


def _check_polarity(
    frame: np.ndarray, seg: Segmentation, ppm: float, seg_kw: dict[str, Any], invert: bool, path
) -> None:
    """Raise when the grains look like the wrong polarity (``--invert`` or not): the first
    frame's grains are not round (:func:`polarity_score`) and those of the inverted frame
    are."""
    score = polarity_score(seg)
    if score >= _POLARITY_MIN_SCORE:
        return
    other = segment_grains(frame, px_per_mm=ppm, **{**seg_kw, "invert": not invert})
    other_score = polarity_score(other)
    if other_score >= _POLARITY_MIN_SCORE and other_score > score:
        if invert:
            hint = "the grains look brighter than the background: run without --invert"
        else:
            hint = "the grains look darker than the background (wrong polarity): use --invert"
        raise RobotrackError(
            f"{hint} (roundness {score:.2f} as given, {other_score:.2f} inverted)", path=path
        )


def _nanmedian(values) -> float:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")


def _quality_warnings(edge_sigma_px: float, smooth_px: float) -> list[str]:
    """Warnings for frames too blurred or too noisy for the stated accuracy. The blur is
    the frames' own: the edge width without the part the noise's extra smoothing added
    (sigmas add in quadrature; sharp frames' edges include the light smoothing's 0.8 px)."""
    out = []
    own = edge_sigma_px
    if np.isfinite(smooth_px) and smooth_px > _SMOOTH_SIGMA_PX:
        own = math.sqrt(max(edge_sigma_px**2 - smooth_px**2 + _SMOOTH_SIGMA_PX**2, 0.0))
    if np.isfinite(own) and own >= _BLURRED_EDGE_SIGMA_PX:
        out.append(
            f"the frames are blurred (grain edges {own:.2f} px wide, Gaussian sigma; sharp "
            "frames 0.7-1.45): small touching grains are fused, counts may be several % "
            "low; focus the camera or thin the sheet"
        )
    if np.isfinite(smooth_px) and smooth_px >= _NOISY_SMOOTH_PX:
        out.append(
            f"the frames are noisy (smoothed {smooth_px:.2f} px for their noise): dim grains "
            "may be missed, counts may be several % low; more light or a longer exposure"
        )
    return out


def stage_warnings(
    *,
    kept_area_px: float,
    too_large_px: float,
    max_radius_mm: float,
    px_per_mm: float,
    median_radius_px: float,
    reduction: int,
    edge_sigma_px: float,
    smooth_px: float,
) -> list[str]:
    """The warnings of a grains run, the cause of the others first.

    Parameters
    ----------
    kept_area_px, too_large_px : float
        Bright area kept as grains and dropped as larger than the largest radius, summed
        over the frames (pixels at the size detection works at; only their ratio is used).
    max_radius_mm : float
        Largest section radius kept, mm.
    px_per_mm : float
        Image scale, pixels per mm.
    median_radius_px : float
        Median radius of all detections, pixels of the frames.
    reduction : int
        The factor frames were reduced by before detection.
    edge_sigma_px, smooth_px : float
        Medians over the frames of the grains' edge width and of the noise smoothing
        (Gaussian sigmas, pixels at the size detection works at).

    Returns
    -------
    list of str
        One sentence per warning (empty: none).
    """
    warnings = []
    total = kept_area_px + too_large_px
    rmax, ppm, k_used = max_radius_mm, px_per_mm, reduction
    # (first: the cause of the warnings after it when it applies)
    if total > 0 and too_large_px / total > _TOO_LARGE_MAX_FRACTION:
        warnings.append(
            f"{100 * too_large_px / total:.0f} % of the bright area is in regions larger "
            f"than the largest grain radius ({rmax:g} mm = {rmax * ppm:.1f} px) and was "
            "dropped: give a larger --max-radius, or check --px-per-mm"
        )
    # (the resolution the detection worked at: the frames reduced k_used times)
    if median_radius_px / k_used < MIN_RESOLVED_RADIUS_PX:
        at = f" at the {k_used}x reduced size (--reduction)" if k_used > 1 else ""
        warnings.append(
            f"median grain radius {median_radius_px / k_used:.1f} px{at} is under "
            f"{MIN_RESOLVED_RADIUS_PX:g} px: touching grains are fused by the blur and "
            "counts are low; record at a higher px/mm"
            + (" or give a smaller --reduction" if k_used > 1 else "")
        )
    warnings += _quality_warnings(edge_sigma_px, smooth_px)
    return warnings
