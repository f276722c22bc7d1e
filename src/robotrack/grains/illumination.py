"""Step 1 of the grain detection: the illumination correction of a laser-sheet frame, its
pixel noise, the smoothing the noise calls for, and the core threshold.

A light Gaussian smoothing against noise (0.8 px; more, up to 1.7 px, for a frame whose
noise on the grains is over 11 % of their level); the dark floor (fluid glow, sheet
fall-off) is a grey-level *opening* with a disc larger than the largest grain, computed on a
down-sampled copy (OpenCV) and subtracted (a white top-hat); the result is divided by a
smooth *envelope* of the grains' plateau level (a large-scale dilation), so the sheet's
fall-off and slow brightness changes cancel. The core threshold is 0.9 of Otsu's split of
the normalised image (clipped to 0.2-0.6). :func:`_prepare` does all of it and returns what
the later steps need (:class:`_Prepared`), none of which depends on the frame's blur.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from ..errors import RobotrackError
from ._kernels import _nb_histogram, _nb_pair_diff_histogram
from ._morphology import _cv_frame, _ellipse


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


@dataclass(frozen=True)
class _Prepared:
    """What :func:`robotrack.grains.segmentation._segment_at` needs that does not depend on
    the blur: the normalised image and its envelope (:func:`_normalise`), the noise sigma
    (grey levels) left by the smoothing, the core threshold, the radii (pixels) searched for
    (``r_min_px`` .. ``r_max_px``) and kept from (``r_keep_px``), and the smoothing's sigma
    (px)."""

    n: np.ndarray
    env: _Envelope
    noise: float
    thr: float
    r_min_px: float
    r_max_px: float
    r_keep_px: float
    smooth: float


def _prepare(
    frame: np.ndarray, r_min_px: float, r_max_px: float, r_keep_px: float, invert: bool
) -> _Prepared:
    """The frame smoothed for its noise and normalised, its noise and its core threshold."""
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
    return _Prepared(
        n=n,
        env=env,
        # (the noise a grain's level is tested against is that left by the smoothing, in
        # units of the light smoothing's: a Gaussian of sigma s leaves noise ~ 1 / s)
        noise=noise * _SMOOTH_SIGMA_PX / smooth,
        thr=thr,
        r_min_px=r_min_px,
        r_max_px=r_max_px,
        r_keep_px=r_keep_px,
        smooth=smooth,
    )
