"""Step 4 of the grain detection: measuring each grain of the labelled frame.

Each grain's plateau level is measured in its core (a box mean at its marker), and the
grain is the part of its region above half that level (so bright and dim grains, and
blurred edges, are measured alike: the half-level contour of a blurred edge lies on the
edge). At scales where grains are large enough for their texture to break their core into
pieces (several markers in one grain), regions whose union is a disc rounder than each of
them are joined (a grain is a disc already: no union with its neighbours is rounder).
Centroid, equivalent radius ``sqrt(area / pi)`` and brightness follow; a grain must stand 3
noise sigmas (of the noise left by the smoothing) above the floor. The frame's blur is
measured on its grains' edges (step 5 uses it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from ._kernels import (
    _nb_box_means,
    _nb_grow_pieces,
    _nb_half_sums,
    _nb_lut_mask,
    _nb_lut_moments,
    _nb_piece_pairs,
    _nb_quartile_areas,
    _nb_relabel,
)
from .illumination import _Prepared

#: Least contrast of a grain above the dark floor, in noise sigmas. Frames of pure noise
#: (white, 5-30 grey levels, flat or with a gradient) give thousands of blobs a frame of at
#: most 1.9 sigmas; 3 leaves a margin of 1.5 over them. (4, before, dropped dim grains in
#: noisy frames: on our renders with noise 20 grey levels 3 % of the grains, with 30 half.)
_MIN_CONTRAST = 3.0
#: Grains (inscribed radius, pixels) whose edges measure the image's blur, and how many are
#: needed for it.
_EDGE_MIN_RADIUS_PX = 4.0
_EDGE_MIN_GRAINS = 20
#: Rows sampled for the edge widths: every second one.
_EDGE_ROW_STEP = 2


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


def _levels(
    frame: np.ndarray,
    n: np.ndarray,
    kx: np.ndarray,
    ky: np.ndarray,
    kd: np.ndarray,
    invert: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Each grain's plateau level (in ``n``, float32) and raw brightness (grey levels of
    ``frame``), label-indexed (entry 0: no grain)."""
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
    return level, bright


def _edge_sigma(a25: np.ndarray, a75: np.ndarray, dmax_l: np.ndarray) -> float:
    """The image's blur: the median width of the grains' edges from a quarter to three
    quarters of their level, in Gaussian sigmas (1.349 sigma for a blurred step edge),
    pixels; NaN with fewer than ``_EDGE_MIN_GRAINS`` grains of ``_EDGE_MIN_RADIUS_PX``
    (``a25``, ``a75``: each region's area above a quarter and three quarters of its level;
    ``dmax_l``: its inscribed radius)."""
    wide = (dmax_l >= _EDGE_MIN_RADIUS_PX) & (a75 > 0)
    return (
        float(np.median(np.sqrt(a25[wide] / np.pi) - np.sqrt(a75[wide] / np.pi))) / 1.349
        if wide.sum() >= _EDGE_MIN_GRAINS
        else float("nan")
    )


def _join_pieces(
    area: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    hl: np.ndarray,
    level: np.ndarray,
    bright: np.ndarray,
    r_max_px: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pieces of one textured grain (several markers in it) joined (:func:`_merge_pieces`):
    ``hl``, ``level`` and ``bright`` changed in place; returns the area and the column and
    row sums of the grains."""
    nl = area.size - 1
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
    return area, sx, sy


def _measure_regions(
    frame: np.ndarray,
    prep: _Prepared,
    lab: np.ndarray,
    kx: np.ndarray,
    ky: np.ndarray,
    kd: np.ndarray,
    invert: bool,
) -> tuple[pd.DataFrame, np.ndarray, dict[str, Any]]:
    """The grains of the label image ``lab`` (markers ``kx``, ``ky``, ``kd``, pixels): the
    grains table of :class:`robotrack.grains.Segmentation`, the grain mask, and the
    ``extra`` entries ``half_labels``, ``dmax``, ``accepted``, ``edge_sigma_px`` and
    ``too_large_area_px``."""
    n, env, noise, r_max_px = prep.n, prep.env, prep.noise, prep.r_max_px
    nl = len(kx)
    dmax_l = np.zeros(nl + 1)
    dmax_l[1:] = kd
    level, bright = _levels(frame, n, kx, ky, kd, invert)
    # per-grain sums over the pixels of each region at or above half its grain's level
    half_level = 0.5 * level
    half_level[0] = np.inf
    area, sx, sy, hl = _nb_half_sums(lab, n, half_level, nl + 1)
    a25, a75 = _nb_quartile_areas(lab, n, half_level, nl + 1, _EDGE_ROW_STEP)
    edge_sigma = _edge_sigma(a25, a75, dmax_l)
    area, sx, sy = _join_pieces(area, sx, sy, hl, level, bright, r_max_px)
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
    extra = {
        "half_labels": hl,
        "dmax": dmax_l,
        "accepted": ok,
        "edge_sigma_px": edge_sigma,
        "too_large_area_px": float(area[too_large].sum()),
    }
    return grains, grain_mask, extra
