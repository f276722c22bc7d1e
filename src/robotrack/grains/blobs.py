"""Scale-space blobs of the grain detection: bright blobs in a region of the normalised
frame as maxima over space and scale of the scale-normalised Laplacian of Gaussian, with
the *nested* blobs a larger blob's response hides (a small grain beside a larger one,
three touching small grains), and their greedy non-maximum suppression. Used to re-seed
regions where the blur fused touching small grains (:mod:`robotrack.grains.splitting`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ._kernels import (
    _NO_RESP,
    _nb_laplacian_max,
    _nb_mask_pixels,
    _nb_nested_mask,
    _nb_peaks,
    _nb_suppress,
)
from ._morphology import _ellipse
from .markers import _TEXTURE_MIN_PX

#: Scale-space blurs from this sigma (pixels) on are done at half resolution.
_LOG_HALF_SIGMA = 3.0
#: Least normalised LoG response of a blob: the smallest float32 above 0.15.
_LOG_MIN = np.nextafter(np.float32(0.15), np.float32(1.0))
#: Least normalised LoG response of a small blob outside the disc of a small grain it is
#: fused to (a grain under _FUSED_MAX_PX in inscribed radius): there the blur spreads the
#: larger grain's light over the small one and the negative surround of the larger one's
#: response lowers the small one's, so a weaker response is a grain; beside a grain that
#: large the full _LOG_MIN is needed (a weak blob at a resolved grain's edge is texture).
_LOG_MIN_SIDE = np.float32(0.08)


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
