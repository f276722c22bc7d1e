"""Background (back-light) estimation and flicker normalisation.

Pure functions over numpy arrays. The back-light is estimated from a subsample of frames:

* **temporal**: a per-pixel high percentile over the subsample. Where the robot moves away
  at least part of the time, this is the bare back-light.
* **spatial**: where a pixel is dark in most of the subsample (the robot barely moves, or
  stays in view the whole time), the temporal estimate still contains the robot. Those
  pixels are found as being markedly darker than a grey-level closing of the temporal
  estimate (the closing removes dark structures narrower than the structuring element) and
  are replaced by the closing, i.e. filled from the surrounding back-light.

Flicker (a global change of the lamp's brightness from frame to frame) is removed by a robust
per-frame gain: the median ratio of frame to background on a sparse grid of pixels.

The normalised *darkness* ``1 - frame / (gain * background)`` is 0 on the bare back-light and
approaches 1 for an opaque body, whatever the vignetting.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from ._kernels import _darkness_nb, _gain_nb
from .segment import noise_sigma

__all__ = [
    "darkness",
    "estimate_background",
    "frame_gain",
    "mask_background",
    "sample_indices",
]

_METHODS = {"auto", "temporal", "spatial"}


def sample_indices(n_frames: int, *, n_samples: int = 41) -> np.ndarray:
    """Evenly spaced frame indices for the background subsample.

    Parameters
    ----------
    n_frames : int
        Number of frames in the recording.
    n_samples : int
        How many frames to take (fewer when the recording is shorter).

    Returns
    -------
    ndarray of int
        Sorted unique indices in ``[0, n_frames)``.
    """
    if n_frames <= 0:
        return np.zeros(0, dtype=int)
    k = max(1, min(int(n_samples), int(n_frames)))
    return np.unique(np.linspace(0, n_frames - 1, k).round().astype(int))


def estimate_background(
    frames: np.ndarray | Sequence[np.ndarray],
    *,
    method: str = "auto",
    percentile: float = 90.0,
    fill_size_px: int = 61,
    dark_fraction: float = 0.08,
    min_fill_area_px: float = 0.0,
) -> np.ndarray:
    """Estimate the back-light from a subsample of frames.

    Parameters
    ----------
    frames : array (k, h, w) or sequence of 2-D arrays
        The subsample, grey levels in any numeric dtype.
    method : {"auto", "temporal", "spatial"}
        ``"temporal"``: per-pixel percentile only. ``"spatial"``: grey closing of the
        percentile image everywhere. ``"auto"``: the percentile image, with pixels that are
        dark in most frames filled from the closing (see the module docstring).
    percentile : float
        Per-pixel percentile (0-100) over the subsample; high, so that the robot passing
        over a pixel in a minority of frames does not darken it.
    fill_size_px : int
        Side of the structuring element of the closing, pixels; must exceed the widest
        part of the robot (the magnet) seen in the image.
    dark_fraction : float
        A pixel of the percentile image darker than the closing by more than this
        fraction of the closing is treated as covered by the robot in most frames.
    min_fill_area_px : float
        Dark patches (8-connected) smaller than this, pixels, that are at least half as
        dark in the brightest frame of the subsample (per-pixel maximum) as in the
        percentile image are static dust: they are kept in the background
        instead of filled (a filled speck is a dark spot in every darkness image). A robot
        dwelling over a patch uncovers it in some frames, and a robot held still is not
        smaller than its smallest plausible silhouette. 0 fills every patch.

    Returns
    -------
    ndarray of float32, shape (h, w)
        Background grey levels (same scale as the frames), strictly positive.
    """
    if method not in _METHODS:
        raise ValueError(f"method must be one of {sorted(_METHODS)}, got {method!r}")
    stack = np.asarray(frames if isinstance(frames, np.ndarray) else np.stack(list(frames)))
    if stack.ndim == 2:
        stack = stack[None]
    if stack.ndim != 3 or stack.shape[0] == 0:
        raise ValueError("frames must be a non-empty (k, h, w) stack")
    if not np.issubdtype(stack.dtype, np.integer):
        stack = stack.astype(np.float32, copy=False)
    k = stack.shape[0]
    # Per-pixel high percentile (an order statistic of the subsample).
    q = int(np.clip(round(percentile / 100.0 * (k - 1)), 0, k - 1))
    if k > 2:
        q50 = (k - 1) // 2
        temporal = _order_statistic(stack, q)
        # a high percentile of noisy frames is biased up by ~z_q sigma: remove the typical
        # (median over pixels) ratio of the percentile to the per-pixel median (on a
        # quarter of the pixels)
        med = _order_statistic(stack[:, ::2, ::2], q50)
        ratio = float(np.median(temporal[::2, ::2] / np.maximum(med, 1e-3)))
        if np.isfinite(ratio) and 1.0 <= ratio < 1.5:
            temporal /= np.float32(ratio)
    else:
        temporal = np.ascontiguousarray(stack[-1] if k == 1 else stack.max(axis=0), np.float32)
    temporal = temporal.astype(np.float32, copy=False)
    if method == "temporal":
        return np.maximum(temporal, 1e-3)
    size = int(fill_size_px) | 1
    # a square element: OpenCV's separable fast path (an ellipse of this size costs ~30x
    # more); either removes every dark structure narrower than the element
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (size, size))
    # closing of a lightly smoothed image (a local maximum of raw noise would be biased up);
    # replicated borders keep a ramp towards the edge (vignetting) from becoming a valley
    smooth = cv2.GaussianBlur(temporal, (0, 0), sigmaX=1.5, borderType=cv2.BORDER_REPLICATE)
    closed = cv2.morphologyEx(smooth, cv2.MORPH_CLOSE, kernel, borderType=cv2.BORDER_REPLICATE)
    if method == "spatial":
        return np.maximum(closed, 1e-3)
    # covered by a static body: darker than both the local (closing) and the smooth global
    # (low-order polynomial: vignetting, gradients) estimates of the back-light
    surface = _poly_surface(smooth)
    dark = (smooth < closed * (1.0 - dark_fraction)) & (smooth < surface * (1.0 - dark_fraction))
    if min_fill_area_px > 0 and dark.any():
        # static dust: a small patch about as dark in the brightest frame as in the
        # percentile image (a robot dwelling over a patch uncovers it now and then; a robot
        # held still is not small)
        top = cv2.GaussianBlur(
            stack.max(axis=0).astype(np.float32), (0, 0), sigmaX=1.5,
            borderType=cv2.BORDER_REPLICATE,
        )  # fmt: skip
        top_bg = cv2.morphologyEx(top, cv2.MORPH_CLOSE, kernel, borderType=cv2.BORDER_REPLICATE)
        depth = 1.0 - smooth / closed
        depth_top = 1.0 - top / top_bg
        n_lab, lab, stats, _ = cv2.connectedComponentsWithStats(dark.view(np.uint8), connectivity=8)
        s_depth = np.bincount(lab[dark], weights=depth[dark], minlength=n_lab)
        s_top = np.bincount(lab[dark], weights=depth_top[dark], minlength=n_lab)
        dust = (stats[:, cv2.CC_STAT_AREA] < min_fill_area_px) & (2.0 * s_top >= s_depth)
        dust[0] = False
        dark &= ~dust[lab]
    if not dark.any():
        return np.maximum(temporal, 1e-3)
    grow = max(3, size // 8) | 1
    dark = cv2.dilate(
        dark.view(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (grow, grow))
    ).astype(bool)
    out = temporal.copy()
    out[dark] = closed[dark]
    return np.maximum(out, 1e-3)


def _poly_surface(img: np.ndarray, *, degree: int = 4, n_iter: int = 4) -> np.ndarray:
    """Robust least-squares polynomial surface of an image (dark outliers excluded)."""
    h, w = img.shape
    gh, gw = max(8, min(h, 48)), max(8, min(w, 96))
    small = cv2.resize(img, (gw, gh), interpolation=cv2.INTER_AREA).astype(np.float64)
    yy, xx = np.mgrid[0:gh, 0:gw]
    u = (xx + 0.5) / gw * 2 - 1
    v = (yy + 0.5) / gh * 2 - 1
    terms = [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]
    design = np.column_stack([(u**i * v**j).ravel() for i, j in terms])
    z = small.ravel()
    keep = np.ones(z.size, bool)
    for _ in range(n_iter):
        # normal equations with einsum (no multi-threaded BLAS call: on a loaded machine
        # OpenBLAS threads turned this 1 ms fit into ~80 ms)
        dk = design[keep]
        coef = np.linalg.solve(np.einsum("ij,ik->jk", dk, dk), np.einsum("ij,i->j", dk, z[keep]))
        fit = design @ coef
        keep = z > fit * 0.97
        if keep.sum() < len(terms) * 3:
            break
    # evaluated separably: sum_ij c_ij u^i v^j = V C U^T (exact, one matrix product)
    uf = (np.arange(w) + 0.5) / w * 2 - 1
    vf = (np.arange(h) + 0.5) / h * 2 - 1
    cm = np.zeros((degree + 1, degree + 1))
    for c, (i, j) in zip(coef, terms):
        cm[j, i] = c
    out = (
        np.vander(vf, degree + 1, increasing=True)
        @ cm
        @ np.vander(uf, degree + 1, increasing=True).T
    )
    return out.astype(np.float32)


def _order_statistic(stack: np.ndarray, k: int) -> np.ndarray:
    """Per-pixel ``k``-th smallest value (0-based) over axis 0 of a ``(n, h, w)`` stack.

    Unsigned integer stacks (all camera data) use a bit-plane search: from the highest bit
    down, a bit is set when at least ``n - k`` values are >= the candidate - one comparison
    and count per bit of the data's range, 5-10x faster than ``np.partition`` along the
    stack (strided). Other dtypes use ``np.partition``. Returns float32 (h, w).
    """
    n = stack.shape[0]
    if stack.dtype.kind != "u" or n > 65535:
        return np.partition(stack, k, axis=0)[k].astype(np.float32)
    top = int(stack.max())
    acc_dtype = np.uint8 if n <= 255 else np.uint16
    bits = range(max(top.bit_length() - 1, 0), -1, -1)
    need = n - k
    out = np.empty(stack.shape[1:], np.float32)
    # blocks of rows small enough to stay in the cache over all the bit passes (2x faster)
    row_bytes = max(n * int(np.prod(stack.shape[2:], dtype=np.int64)) * stack.itemsize, 1)
    rows = max(1, (1 << 19) // row_bytes)
    for r0 in range(0, stack.shape[1], rows):
        block = stack[:, r0 : r0 + rows]
        res = np.zeros(block.shape[1:], stack.dtype)
        for bit in bits:
            cand = res | stack.dtype.type(1 << bit)
            count = np.sum(block >= cand, axis=0, dtype=acc_dtype)
            np.copyto(res, cand, where=count >= need)
        out[r0 : r0 + rows] = res
    return out


def mask_background(
    frames: np.ndarray | Sequence[np.ndarray],
    background: np.ndarray,
    *,
    margin_px: float,
    blur_sigma_px: float = 1.0,
    n_sigma: float = 2.5,
    min_samples: int = 5,
    speck_px: int = 0,
) -> np.ndarray:
    """Second pass: the back-light from the frames in which the robot does not cover a pixel.

    A high per-pixel percentile is biased where the robot covers a pixel in most of the
    subsample (a slow swimmer dwells over its path's axis): of the bare samples only the
    few brightest are left above the percentile, and a faint body's samples sit within the
    noise of the rest, so the estimate there is too dark by a fraction of the body's
    contrast, which biases every centerline away from that band. Here each frame of the
    subsample is normalised for flicker (:func:`frame_gain`), whatever is darker than
    ``n_sigma`` noise deviations in its (blurred) darkness against ``background`` is masked
    and grown by ``margin_px``, and the back-light is the per-pixel median of the unmasked
    samples. Pixels with fewer than ``min_samples`` of them (covered nearly all the time),
    and pixels no sample covers (nothing biased them; the median is taken only where it
    can differ), keep ``background``.

    Parameters
    ----------
    frames : array (k, h, w) or sequence of 2-D arrays
        The subsample, grey levels.
    background : ndarray (h, w)
        First estimate (:func:`estimate_background`), same grey levels.
    margin_px : float
        Growth of the masks, pixels (blur and edge of the body).
    blur_sigma_px : float
        Gaussian blur of the darkness before thresholding, pixels.
    n_sigma : float
        Threshold in robust noise deviations of each frame's darkness.
    min_samples : int
        Fewest unmasked samples for a per-pixel median.
    speck_px : int
        Dark patches that do not contain a square of this side (odd, pixels) are noise,
        not masked (an opening; the growth is enlarged by half the side to restore the
        body's edge); 0 or 1 masks every pixel above the threshold.

    Returns
    -------
    ndarray of float32, shape (h, w)
        Background grey levels, strictly positive.
    """
    stack = np.asarray(frames if isinstance(frames, np.ndarray) else np.stack(list(frames)))
    bg = np.maximum(np.asarray(background, np.float32), 1e-3)
    k = stack.shape[0]
    if stack.ndim != 3 or k < min_samples:
        return bg
    inv = (1.0 / bg).astype(np.float32)
    rad = max(int(round(margin_px)), 1) + (int(speck_px) // 2 if speck_px > 1 else 0)
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rad + 1, 2 * rad + 1))
    specks = cv2.getStructuringElement(cv2.MORPH_RECT, (int(speck_px) | 1, int(speck_px) | 1))
    gains = np.empty(k)
    masks = np.empty((k, *bg.shape), np.uint8)
    for j in range(k):
        gains[j] = frame_gain(stack[j], bg)
        d = darkness(stack[j], inv, gain=gains[j], reciprocal=True)
        d = cv2.GaussianBlur(d, (0, 0), sigmaX=blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        sig = noise_sigma(d, step=8)
        dark = (d > n_sigma * max(sig, 1e-4)).view(np.uint8)
        if speck_px > 1:
            # noise specks (a few per cent of the pixels exceed the threshold) are no body:
            # an opening removes them; the growth below then also restores the body's edge
            dark = cv2.erode(dark, specks)
        masks[j] = cv2.dilate(dark, grow)
    # only pixels covered in some sample can be biased; the others keep ``background``
    rows, cols = np.nonzero(masks.max(axis=0))
    if rows.size == 0:
        return bg
    vals = stack[:, rows, cols].astype(np.float32) * (1.0 / gains[:, None]).astype(np.float32)
    vals[masks[:, rows, cols].view(bool)] = np.inf
    vals.sort(axis=0)
    cnt = np.isfinite(vals).sum(axis=0)
    lo = np.maximum((cnt - 1) // 2, 0)[None]
    hi = np.maximum(cnt // 2, 0)[None]
    med = 0.5 * (np.take_along_axis(vals, lo, 0)[0] + np.take_along_axis(vals, hi, 0)[0])
    keep = cnt >= min_samples
    out = bg.copy()
    out[rows[keep], cols[keep]] = np.maximum(med[keep], 1e-3)
    return out


def frame_gain(frame: np.ndarray, background: np.ndarray, *, step: int = 16) -> float:
    """Robust global brightness gain of a frame relative to the background (flicker).

    Parameters
    ----------
    frame : ndarray (h, w)
        Grey levels.
    background : ndarray (h, w)
        Background from :func:`estimate_background`.
    step : int
        Sampling step of the sparse pixel grid, pixels.

    Returns
    -------
    float
        Median of ``frame / background`` over the grid (dimensionless, about 1).
        The robot covers a small part of the field, so the median ignores it.
    """
    g = float(_gain_nb(frame, background, int(step)))
    return g if np.isfinite(g) and g > 0 else 1.0


def darkness(
    frame: np.ndarray,
    background: np.ndarray,
    *,
    gain: float = 1.0,
    reciprocal: bool = False,
) -> np.ndarray:
    """Background-normalised darkness ``1 - frame / (gain * background)``.

    Parameters
    ----------
    frame : ndarray (h, w)
        Grey levels (any numeric dtype); may be a crop, with ``background`` the same crop.
    background : ndarray (h, w)
        Background grey levels (float32).
    gain : float
        Flicker gain from :func:`frame_gain` (dimensionless).
    reciprocal : bool
        ``background`` holds ``1 / background`` instead (faster: a multiplication).

    Returns
    -------
    ndarray of float32
        0 on the bare back-light, towards 1 on an opaque body (dimensionless).
    """
    if reciprocal and frame.ndim == 2 and frame.dtype.kind in "uif":
        return _darkness_nb(frame, background, np.float32(1.0 / gain))
    f = frame.astype(np.float32, copy=False)
    if reciprocal:
        d = cv2.multiply(f, background, scale=1.0 / gain, dtype=cv2.CV_32F)
    else:
        d = cv2.divide(f, background, scale=1.0 / gain, dtype=cv2.CV_32F)
    np.subtract(np.float32(1.0), d, out=d)
    return d
