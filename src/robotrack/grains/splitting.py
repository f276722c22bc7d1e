"""Step 3 of the grain detection: splitting touching grains.

The extent mask (the normalised image above half the core threshold) is divided among the
markers by the nearest seed disc (an additively weighted Voronoi diagram, exact distances
in each seed's window, :func:`_seed_labels`) or a watershed
(``skimage.segmentation.watershed``). Regions larger than their inscribed disc (small
grains fused by the blur) are re-seeded by scale-space (LoG) blobs
(:mod:`robotrack.grains.blobs`), with the marker scale tied to the region's inscribed
radius so that texture seeds nothing; blobs *nested* under a larger one's response (a small
grain beside a larger one, three touching small grains) count too. Core pixels that no
marker reaches (a grain whose distance peak was merged into a touching neighbour's) are
searched for blobs too: one there, whole in the frame and thick for its scale, is a grain
(:func:`_split_fused`).
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from ._kernels import (
    _nb_assign_free,
    _nb_fused_region,
    _nb_label_extent,
    _nb_relabel_split,
    _nb_seed_labels,
)
from ._morphology import _dilate_at, _ellipse
from .blobs import _LOG_MIN, _log_blobs

#: Divisions of the extent mask among the markers (``method`` of
#: :func:`robotrack.grains.segment_grains`).
_METHODS = {"seeded", "watershed"}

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


#: A region whose core is this many times its inscribed disc is taken as fused grains.
_FUSED_RATIO = 1.3
#: Largest grain radius (pixels) for which fused regions are split into LoG blobs.
_FUSED_MAX_PX = 7.0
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
#: Least LoG scale radius of a blob in a fused region, as a fraction of the region's
#: inscribed radius.
_BLOB_MIN_SCALE = 0.5
#: Least distance to the core's edge of a blob in core pixels no marker reaches, as a
#: fraction of its scale radius, for it to be a grain.
_FREE_MIN_THICK = 0.75


def _label(
    extent: np.ndarray, kx: np.ndarray, ky: np.ndarray, kd: np.ndarray, method: str
) -> np.ndarray:
    """The extent mask (bool) divided among the markers at ``kx``, ``ky`` (pixels) of
    inscribed radii ``kd`` (pixels) by ``method``: the label image (int32, marker ``k`` is
    ``k + 1``, 0 none)."""
    ext8 = extent.view(np.uint8)
    if method == "watershed":
        from skimage.segmentation import watershed

        markers = np.zeros(extent.shape, np.int32)
        mx = np.clip(np.rint(kx).astype(np.intp), 0, extent.shape[1] - 1)
        my = np.clip(np.rint(ky).astype(np.intp), 0, extent.shape[0] - 1)
        markers[my, mx] = np.arange(1, len(kx) + 1)
        markers[~extent] = 0  # markers must lie in the extent mask
        dist_ext = cv2.distanceTransform(ext8, cv2.DIST_L2, 5)
        return watershed(-dist_ext, markers, mask=extent).astype(np.int32)
    return _seed_labels(ext8, kx, ky, kd)


class _Regions(NamedTuple):
    """The shapes of the labelled regions (one entry per marker): core area (pixels),
    inscribed radius ``dk`` (pixels, of the core with thin dark streaks closed), the area of
    that disc, and whether the region is *fused* (several grains of one size) or *bumpy*
    (a small grain may be fused to its side)."""

    core_area: np.ndarray
    dk: np.ndarray
    disc_area: np.ndarray
    fused: np.ndarray
    bumpy: np.ndarray


def _region_shapes(
    lab: np.ndarray, core: np.ndarray, kx: np.ndarray, ky: np.ndarray, kd: np.ndarray
) -> _Regions:
    """How far each region's core exceeds its inscribed disc (:class:`_Regions`)."""
    core_area, far = _nb_label_extent(lab, core, np.ascontiguousarray(kx), np.ascontiguousarray(ky))
    core_area, far = core_area[1:], far[1:]
    # (the inscribed radius here is that of the core with thin dark streaks closed, so
    # that striations across a grain do not make it look fused)
    closed = cv2.morphologyEx(core, cv2.MORPH_CLOSE, _ellipse(1))
    dclosed = cv2.distanceTransform(closed, cv2.DIST_L2, 5)
    mxi = np.clip(np.rint(kx).astype(np.intp), 0, lab.shape[1] - 1)
    myi = np.clip(np.rint(ky).astype(np.intp), 0, lab.shape[0] - 1)
    dk = np.maximum(kd, _dilate_at(dclosed, myi, mxi, 1))
    disc_area = np.pi * np.maximum(dk, 1.0) ** 2
    fused = core_area > _FUSED_RATIO * disc_area
    # a region a little larger than its inscribed disc, or reaching well beyond it, may be a
    # grain with a small one fused to its side
    bumpy = (core_area > _BUMP_RATIO * disc_area) | (far - dk > _PROTRUSION_PX)
    return _Regions(core_area, dk, disc_area, fused, bumpy)


class _Blobs(NamedTuple):
    """LoG blobs in the fused regions (:func:`robotrack.grains.blobs._log_blobs`) and what
    each may be: x, y (pixels), seed radius ``bd``, scale radius ``br`` (pixels), the region
    under it (``owner``, 0: none), and the masks of :func:`_blob_roles`."""

    bx: np.ndarray
    by: np.ndarray
    bd: np.ndarray
    owner: np.ndarray
    comparable: np.ndarray
    outside: np.ndarray
    free: np.ndarray


def _blob_roles(
    blobs: tuple,
    lab: np.ndarray,
    kx: np.ndarray,
    ky: np.ndarray,
    reg: _Regions,
    dist: np.ndarray,
    fused_max: float,
) -> _Blobs:
    """What each blob may be: *comparable* (about as large as its region's inscribed disc:
    one of fused grains of one size), *outside* (a small grain beside its region's disc),
    *free* (a grain in core pixels no marker reaches)."""
    bx, by, bd, br_, _strength, nested = blobs
    core_area, dk, disc_area = reg.core_area, reg.dk, reg.disc_area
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
    sep = np.hypot(bx - np.concatenate([[0.0], kx])[owner], by - np.concatenate([[0.0], ky])[owner])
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
    hh, ww = lab.shape
    inframe = (bx >= br_) & (by >= br_) & (bx <= ww - 1 - br_) & (by <= hh - 1 - br_)
    outside = small & side & inframe & (sep >= reach + 0.5 * br_)
    # a blob in the unreached core, as thick as its scale (not a thin tail of a grain
    # beyond its marker's reach), small enough to have been fused by the blur, is a grain
    # (and whole in the frame)
    free = (owner == 0) & small & strong & inframe & (dist[byi, bxi] >= _FREE_MIN_THICK * br_)
    return _Blobs(bx, by, bd, owner, comparable, outside, free)


def _split_fused(
    n: np.ndarray,
    lab: np.ndarray,
    core: np.ndarray,
    dist: np.ndarray,
    extent: np.ndarray,
    kx: np.ndarray,
    ky: np.ndarray,
    kd: np.ndarray,
    r_min_px: float,
    blur: float,
    method: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Regions far larger than their inscribed disc are touching grains fused by the blur
    (small grains in a dense bed): their grains are found as scale-space (LoG) blobs
    instead, and so are grains in core pixels no marker reaches. Returns the label image
    (``lab`` changed in place for ``"seeded"``) and the markers ``kx``, ``ky``, ``kd``
    (pixels) it was divided among. ``blur`` widens the size of grains fused by the blur
    (``_FUSED_MAX_PX``)."""
    fused_max = _FUSED_MAX_PX * blur
    reg = _region_shapes(lab, core, kx, ky, kd)
    # core pixels that no marker reaches: a grain whose distance peak was merged into a
    # neighbour's (small touching grains, fused by the blur into one thick core) lies there;
    # it is found as a blob too
    region, bbox = _nb_fused_region(lab, core, np.concatenate([[False], reg.bumpy]))
    if not bbox[0] < bbox[1]:
        return lab, kx, ky, kd
    found = _log_blobs(n, region, bbox, dist, r_min_px, float(kd.max()))
    b = _blob_roles(found, lab, kx, ky, reg, dist, fused_max)
    lab, kx, ky, kd = _seed_fused_blobs(lab, extent, kx, ky, kd, reg, b, method)
    return _seed_free_blobs(lab, extent, kx, ky, kd, b, method)


def _seed_fused_blobs(
    lab: np.ndarray,
    extent: np.ndarray,
    kx: np.ndarray,
    ky: np.ndarray,
    kd: np.ndarray,
    reg: _Regions,
    b: _Blobs,
    method: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The markers of fused regions replaced by their comparable blobs (fused grains of
    one size), and the outside blobs added to bumpy regions (small grains beside a large
    one); the regions divided again among them."""
    owner = b.owner
    n_comp = np.bincount(owner[b.comparable], minlength=len(kx) + 1)
    n_out = np.bincount(owner[b.outside], minlength=len(kx) + 1)
    replace = np.zeros(len(kx) + 1, bool)
    replace[1:] = reg.fused & (n_comp[1:] >= 2)  # a region of fused grains of one size
    add = np.zeros(len(kx) + 1, bool)
    add[1:] = reg.bumpy & ~replace[1:] & (n_out[1:] >= 1)  # small grains beside a large one
    use = (replace[owner] & (b.comparable | b.outside)) | (add[owner] & b.outside)
    split = replace | add
    if not split.any():
        return lab, kx, ky, kd
    # a region that gains grains keeps its own marker, as one of its blobs
    aid = np.flatnonzero(add[1:])
    bxs = np.concatenate([b.bx[use], kx[aid]])
    bys = np.concatenate([b.by[use], ky[aid]])
    bds = np.concatenate([b.bd[use], kd[aid]])
    bown = np.concatenate([owner[use], aid + 1])
    if method == "seeded":
        # (the split regions' labels stay, without pixels: not renumbered)
        _relabel_split(lab, split, bxs, bys, bds, bown)
        kx = np.concatenate([kx, bxs])
        ky = np.concatenate([ky, bys])
        kd = np.concatenate([kd, bds])
        return lab, kx, ky, kd
    keep_old = ~split[1:]
    kx = np.concatenate([kx[keep_old], bxs])
    ky = np.concatenate([ky[keep_old], bys])
    kd = np.concatenate([kd[keep_old], bds])
    return _label(extent, kx, ky, kd, method), kx, ky, kd


def _seed_free_blobs(
    lab: np.ndarray,
    extent: np.ndarray,
    kx: np.ndarray,
    ky: np.ndarray,
    kd: np.ndarray,
    b: _Blobs,
    method: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The free blobs (grains in core pixels no marker reaches) added as markers."""
    new = b.free
    if not new.any():
        return lab, kx, ky, kd
    nx, ny, nd = b.bx[new], b.by[new], b.bd[new]
    if method == "seeded":
        # the unlabelled extent pixels within each new seed's reach
        _nb_assign_free(
            lab,
            extent.view(np.uint8),
            nx.astype(np.intp).astype(np.int64),
            ny.astype(np.intp).astype(np.int64),
            np.maximum(nd - _SEED_OFFSET, 0.0) + _SEED_OFFSET + 3.0 + 0.25 * nd,
            len(kx) + 1,
        )
    kx = np.concatenate([kx, nx])
    ky = np.concatenate([ky, ny])
    kd = np.concatenate([kd, nd])
    if method != "seeded":
        lab = _label(extent, kx, ky, kd, method)
    return lab, kx, ky, kd
