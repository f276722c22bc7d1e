"""The compiled grain kernels (robotrack.grains._kernels, Cython) against plain references.

Each kernel, or each group of kernels that makes one step, on tiny non-square inputs from a
seeded generator, against the same quantity written plainly with numpy, scipy.ndimage or
OpenCV (dilation-equality peaks, np.nonzero, np.histogram, np.bincount / np.add.at,
fancy-indexed look-up tables, explicit slicing means, O(n^2) loops over pairs). Exact where
the reference does the same arithmetic; else one tolerance per quantity.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy import ndimage

from robotrack.grains import _kernels as K

#: Absolute tolerance of the LoG response against OpenCV's float32 Laplacian (responses
#: of up to ~12 in float32).
LAPLACIAN_ATOL = 1e-5
#: Absolute tolerance of a bilinear sample against scipy's map_coordinates (float32 image).
BILINEAR_ATOL = 1e-6
#: Relative tolerance of a box mean of float grey levels (the sum's order differs).
BOX_MEAN_RTOL = 1e-12

SHAPE = (23, 37)  # non-square, not a multiple of 8 (the mask kernels read words of 8)


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def _img(rng, shape=SHAPE, levels=None) -> np.ndarray:
    """float32 noise in [0, 1); quantised to ``levels`` (plateaus and ties) when given."""
    a = rng.random(shape).astype(np.float32)
    return a if levels is None else (np.floor(a * levels) / levels).astype(np.float32)


def _disc(r: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


# --------------------------------------------------------------------------- peaks, pixels


@pytest.mark.parametrize("levels", [None, 6])
def test_peaks_are_the_dilation_equality_pixels(levels):
    rng = _rng(1)
    img = _img(rng, levels=levels)
    dil = ndimage.grey_dilation(img, footprint=_disc(2).astype(bool), mode="constant", cval=-1)
    thr = np.float32(0.3)
    rows, cols = K._nb_peaks(img, dil, thr, K._NO_REGION, 0, 0)
    want = np.nonzero((img >= thr) & (img >= dil))  # (np.nonzero: raster order)
    np.testing.assert_array_equal(rows, want[0])
    np.testing.assert_array_equal(cols, want[1])
    assert rows.dtype == np.int64 and len(rows) > 3
    # inside a region of a larger frame, the window at (y0, x0)
    region = (rng.random((31, 45)) < 0.6).astype(np.uint8)
    rows, cols = K._nb_peaks(img, dil, thr, region, 5, 3)
    inside = region[5 : 5 + SHAPE[0], 3 : 3 + SHAPE[1]] != 0
    want = np.nonzero((img >= thr) & (img >= dil) & inside)
    np.testing.assert_array_equal(rows, want[0])
    np.testing.assert_array_equal(cols, want[1])


def test_mask_pixels_are_np_nonzero():
    rng = _rng(2)
    for density in (0.0, 0.03, 0.5):
        mask = ((rng.random(SHAPE) < density) * rng.integers(1, 256, SHAPE)).astype(np.uint8)
        rows, cols = K._nb_mask_pixels(mask)
        want = np.nonzero(mask)
        np.testing.assert_array_equal(rows, want[0])
        np.testing.assert_array_equal(cols, want[1])


def test_core_mask_in_float32():
    rng = _rng(3)
    n, dil = _img(rng), _img(rng)
    frac = np.float32(0.6)
    got = K._nb_core(n, dil, 0.45, frac)
    want = (n > np.float32(0.45)) & (n >= frac * dil)  # (float32 * float32: float32)
    assert got.dtype == np.uint8
    np.testing.assert_array_equal(got, want.astype(np.uint8))


def test_nested_mask_is_the_boolean_expression():
    rng = _rng(4)
    resp, lower, upper, comb = (_img(rng, levels=8) for _ in range(4))
    upper[:3] = -np.inf  # (no scale above)
    rdil = cv2.dilate(resp, _disc(2))
    dil = cv2.dilate(comb, _disc(2))
    region = (rng.random(SHAPE) < 0.7).astype(np.uint8)
    thr = np.float32(0.25)
    out = np.full(SHAPE, 7, np.uint8)
    K._nb_nested_mask(resp, rdil, lower, upper, thr, comb, dil, region, out)
    want = ((resp >= rdil) & (resp >= thr) & (resp >= upper) & (resp >= lower)
            & (comb < dil) & (region != 0))  # fmt: skip
    np.testing.assert_array_equal(out, want.astype(np.uint8))
    assert want.any()


# --------------------------------------------------------------------------- scale space


def test_laplacian_running_maximum_over_scales():
    rng = _rng(5)
    h, w = SHAPE
    scales = [np.float32(-s) for s in (0.7, 1.6, 3.1)]
    imgs = [cv2.GaussianBlur(_img(rng), (0, 0), 1.0) for _ in scales]
    best = np.empty(SHAPE, np.float32)
    idx = np.zeros(SHAPE, np.uint8)
    resp = []
    for s, (g, sc) in enumerate(zip(imgs, scales)):
        out = np.empty(SHAPE, np.float32)
        K._nb_laplacian_max(g, sc, best, idx, s, s == 0, out)
        # (4-neighbour Laplacian, reflected edges: OpenCV's ksize 1, BORDER_REFLECT_101)
        lap = cv2.Laplacian(g, cv2.CV_32F, ksize=1, borderType=cv2.BORDER_REFLECT_101)
        np.testing.assert_allclose(out, lap * float(sc), rtol=0, atol=LAPLACIAN_ATOL)
        resp.append(out)
    stack = np.stack(resp)
    np.testing.assert_array_equal(best, stack.max(axis=0))
    np.testing.assert_array_equal(idx, np.argmax(stack, axis=0))  # (the first scale of ties)
    # without a response kept: the same maximum
    best2, idx2 = np.empty(SHAPE, np.float32), np.zeros(SHAPE, np.uint8)
    for s, (g, sc) in enumerate(zip(imgs, scales)):
        K._nb_laplacian_max(g, sc, best2, idx2, s, s == 0, K._NO_RESP)
    np.testing.assert_array_equal(best2, best)
    np.testing.assert_array_equal(idx2, idx)
    assert h > 1 and w > 1


# --------------------------------------------------------------------------- points


def _points(rng, n, w=60.0, h=40.0):
    return rng.uniform(0, w, n), rng.uniform(0, h, n)


def test_cell_grid_is_a_stable_sort_of_the_cells():
    rng = _rng(6)
    xs, ys = _points(rng, 50)
    xs[:5] = xs[5:10]  # (points sharing a cell and position)
    for x0, y0 in ((0.0, 0.0), (float(xs.min()), float(ys.min()))):
        cx, cy, ncx, ncy, order, start = K._nb_cell_grid(xs, ys, 7.5, x0, y0)
        np.testing.assert_array_equal(cx, np.floor((xs - x0) / 7.5).astype(np.int64))
        np.testing.assert_array_equal(cy, np.floor((ys - y0) / 7.5).astype(np.int64))
        assert (ncx, ncy) == (cx.max() + 1, cy.max() + 1)
        key = cy * ncx + cx
        np.testing.assert_array_equal(order, np.argsort(key, kind="stable"))
        counts = np.bincount(key, minlength=ncx * ncy)
        np.testing.assert_array_equal(start, np.concatenate([[0], np.cumsum(counts)]))


def test_near_pairs_are_all_pairs_within_reach():
    rng = _rng(7)
    xs, ys = _points(rng, 70)
    for cell, reach in ((6.0, 6.0), (9.0, 4.5), (0.5, 0.5)):
        pi, pj = K._nb_near_pairs(xs, ys, cell, reach)
        want = {(i, j) for i in range(70) for j in range(i + 1, 70)
                if math.hypot(xs[i] - xs[j], ys[i] - ys[j]) <= reach}  # fmt: skip
        assert set(zip(pi.tolist(), pj.tolist())) == want and len(pi) == len(want)
        assert (np.diff(pi) >= 0).all()  # (ordered by i)
    assert len(K._nb_near_pairs(xs[:1], ys[:1], 5.0, 5.0)[0]) == 0


def test_merged_children_follow_the_rule():
    rng = _rng(8)
    n = 60
    xs, ys = _points(rng, n)
    vals = rng.uniform(1.0, 6.0, n)
    vals[:4] = vals[4:8]  # (equal peaks: the later one is the child)
    dist = (rng.random((45, 65)) * 6).astype(np.float32)
    reach = 9.0
    child = K._nb_merged_children(xs, ys, vals, dist, reach)
    want = np.zeros(n, bool)
    for i in range(n):
        for j in range(i + 1, n):
            dx, dy = xs[i] - xs[j], ys[i] - ys[j]
            sep = math.hypot(dx, dy)
            if sep > reach:
                continue
            merge = sep < 0.9 * max(vals[i], vals[j])
            if not merge and sep < vals[i] + vals[j] + 2.0:
                f = np.arange(1, 8) / 8.0
                line = [ys[i] - dy * f, xs[i] - dx * f]
                saddle = ndimage.map_coordinates(dist, line, order=1, mode="nearest").min()
                merge = saddle >= 0.8 * min(vals[i], vals[j])
            if merge:
                want[i if vals[i] < vals[j] else j] = True  # (of equal ones: the later)
    np.testing.assert_array_equal(child, want)
    assert 0 < want.sum() < n


def test_bilinear_sample_is_map_coordinates():
    rng = _rng(9)
    img = _img(rng)
    h, w = SHAPE
    for x, y in zip(rng.uniform(0, w - 1, 30), rng.uniform(0, h - 1, 30)):
        want = ndimage.map_coordinates(img.astype(float), [[y], [x]], order=1)[0]
        assert abs(K._nb_bilinear(img, x, y) - want) <= BILINEAR_ATOL


def _greedy(px, py, rr):
    keep = np.ones(len(px), bool)
    for j in range(len(px)):
        for i in range(j):
            if keep[i] and math.hypot(px[j] - px[i], py[j] - py[i]) < 0.8 * (rr[i] + rr[j]):
                keep[j] = False
                break
    return keep


def test_suppression_is_the_greedy_loop():
    rng = _rng(10)
    for n in (1, 2, 80):
        px, py = _points(rng, n)
        px, py = np.round(px), np.round(py)  # (duplicates, exact contacts)
        rr = rng.choice([1.8, 2.8, 4.4], n)
        keep = K._nb_suppress(px, py, rr)
        np.testing.assert_array_equal(keep, _greedy(px, py, rr))
    assert 0 < keep.sum() < n


# --------------------------------------------------------------------------- seeds, labels


def test_seed_labels_by_nearest_disc_edge():
    rng = _rng(11)
    h, w = SHAPE
    ext = (rng.random(SHAPE) < 0.8).astype(np.uint8)
    k = 9
    xs, ys = rng.integers(0, w, k), rng.integers(0, h, k)
    rad, reach = rng.uniform(0.4, 4.0, k), rng.uniform(1.0, 5.0, k)
    lab = K._nb_seed_labels(ext, xs, ys, rad, reach)
    yy, xx = np.mgrid[:h, :w]
    want = np.zeros(SHAPE, np.int32)
    best = np.full(SHAPE, np.inf, np.float32)  # (the kernel keeps the best in float32)
    for i in range(k):
        d2 = (xx - xs[i]) ** 2 + (yy - ys[i]) ** 2
        e = np.where(d2 <= rad[i] ** 2, 0.0, np.sqrt(d2) - rad[i])
        take = (ext > 0) & (np.sqrt(d2) <= rad[i] + reach[i]) & (e < best)
        best[take] = e[take]
        want[take] = i + 1
    np.testing.assert_array_equal(lab, want)


def test_label_extent_counts_and_farthest_pixel():
    rng = _rng(12)
    nl = 6
    lab = rng.integers(0, nl + 1, SHAPE).astype(np.int32)
    mask = (rng.random(SHAPE) < 0.5).astype(np.uint8)
    kx, ky = rng.uniform(0, SHAPE[1], nl), rng.uniform(0, SHAPE[0], nl)
    cnt, far = K._nb_label_extent(lab, mask, kx, ky)
    np.testing.assert_array_equal(cnt, np.bincount(lab[mask > 0], minlength=nl + 1))
    yy, xx = np.nonzero(mask)
    ll = lab[yy, xx]
    d2 = np.zeros(nl + 1)
    sel = ll > 0
    np.maximum.at(d2, ll[sel], (xx[sel] - kx[ll[sel] - 1]) ** 2 + (yy[sel] - ky[ll[sel] - 1]) ** 2)
    np.testing.assert_array_equal(far, np.sqrt(d2))


def test_fused_region_and_its_box():
    rng = _rng(13)
    nl = 8
    lab = rng.integers(0, nl + 1, SHAPE).astype(np.int32)
    lab[:4] = lab[-3:] = 1
    core = (rng.random(SHAPE) < 0.3).astype(np.uint8)
    lut = rng.random(nl + 1) < 0.3
    lut[1] = False
    out, box = K._nb_fused_region(lab, core, lut)
    want = lut[lab] | ((lab == 0) & (core != 0))
    np.testing.assert_array_equal(out, want.astype(np.uint8))
    ys, xs = np.nonzero(want)
    np.testing.assert_array_equal(box, [ys.min(), ys.max() + 1, xs.min(), xs.max() + 1])
    _, box = K._nb_fused_region(lab, np.zeros_like(core), np.zeros(nl + 1, bool))
    assert box[0] >= box[1]  # (empty)


def test_relabel_split_by_nearest_blob_of_the_region():
    rng = _rng(14)
    nl = 5
    lab = rng.integers(0, nl + 1, SHAPE).astype(np.int32)
    split = np.array([False, True, False, True, True, False])
    nb = 7
    bown = np.sort(rng.choice([1, 3, 4], nb))
    bx, by = rng.uniform(0, SHAPE[1], nb), rng.uniform(0, SHAPE[0], nb)
    brad, breach = rng.uniform(0, 3, nb), rng.uniform(2, 9, nb)
    order = np.argsort(bown, kind="stable").astype(np.int64)
    start = np.searchsorted(bown[order], np.arange(nl + 2)).astype(np.int64)
    got = lab.copy()
    K._nb_relabel_split(got, split, start, order, bx, by, brad, breach, nl + 1)
    want = lab.copy()
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    for region in np.flatnonzero(split):
        blobs = np.flatnonzero(bown == region)
        px = lab == region
        d = np.stack([np.maximum(np.sqrt((xx - bx[j]) ** 2 + (yy - by[j]) ** 2) - brad[j], 0)
                      for j in blobs])  # fmt: skip
        near = np.argmin(d, axis=0)  # (the first blob of ties)
        ok = np.take_along_axis(d, near[None], 0)[0] <= breach[blobs][near]
        want[px] = np.where(ok, nl + 1 + blobs[near], 0)[px]
    np.testing.assert_array_equal(got, want)


def test_assign_free_gives_pixels_within_the_disc():
    rng = _rng(15)
    lab = (rng.integers(0, 4, SHAPE) * (rng.random(SHAPE) < 0.4)).astype(np.int32)
    ext = (rng.random(SHAPE) < 0.8).astype(np.uint8)
    k = 5
    xs, ys, rad = rng.integers(0, SHAPE[1], k), rng.integers(0, SHAPE[0], k), rng.uniform(1, 5, k)
    got = lab.copy()
    K._nb_assign_free(got, ext, xs, ys, rad, 10)
    want = lab.copy()
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    for i in range(k):
        inside = (xx - xs[i]) ** 2 + (yy - ys[i]) ** 2 <= math.floor((rad[i] + 0.4) ** 2)
        take = inside & (ext > 0) & ((want == 0) | (want >= 10))
        want[take] = 10 + i
    np.testing.assert_array_equal(got, want)
    assert (got >= 10).any()


# --------------------------------------------------------------------------- per-grain sums


def test_half_sums_and_quartile_areas():
    rng = _rng(16)
    nl = 7
    lab = rng.integers(0, nl + 1, SHAPE).astype(np.int32)
    n = _img(rng, levels=10)
    level = np.round(rng.random(nl + 1) * 4).astype(np.float32) / 4
    half = (0.5 * level).astype(np.float32)
    half[0] = np.inf
    area, sx, sy, hl = K._nb_half_sums(lab, n, half, nl + 1)
    ok = n >= half[lab]
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    for got, weights in ((area, ok), (sx, xx * ok), (sy, yy * ok)):
        want = np.bincount(lab.ravel(), weights=weights.ravel(), minlength=nl + 1)
        want[0] = 0
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(hl, np.where(ok, lab, 0))
    for step in (1, 2, 3):
        a25, a75 = K._nb_quartile_areas(lab, n, half, nl + 1, step)
        sub, sn = lab[::step], n[::step].astype(np.float64)
        hv = half.astype(np.float64)[sub]  # (0.5 * hv and 1.5 * hv in float64)
        for got, sel in ((a25, sn >= 0.5 * hv), (a75, sn >= 1.5 * hv)):
            want = np.bincount(sub[sel], minlength=nl + 1).astype(float) * step
            want[0] = 0
            np.testing.assert_array_equal(got, want)


def test_lookup_tables_are_fancy_indexing():
    rng = _rng(17)
    lab = rng.integers(0, 9, SHAPE).astype(np.int32)
    lut = rng.random(9) < 0.5
    np.testing.assert_array_equal(K._nb_lut_mask(lab, lut), lut[lab])
    relut = rng.integers(0, 9, 9).astype(np.int32)
    got = lab.copy()
    K._nb_relabel(got, relut)
    np.testing.assert_array_equal(got, relut[lab])
    moments_lut = rng.integers(-1, 4, 9).astype(np.int64)
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    k = moments_lut[lab]
    want = np.zeros(4)
    np.add.at(want, k[k >= 0], (xx**2 + yy**2)[k >= 0])
    np.testing.assert_array_equal(K._nb_lut_moments(lab, moments_lut, 4), want)


# --------------------------------------------------------------------------- pieces


def test_piece_pairs_by_the_two_disc_moment():
    rng = _rng(18)
    n = 40
    xs, ys = _points(rng, n, 200.0, 120.0)
    area = np.round(rng.uniform(20, 500, n))
    cell, a_min, j_max = 30.0, 300.0, 1.3
    pi, pj = K._nb_piece_pairs(xs, ys, area, cell, a_min, j_max)
    cx, cy = np.floor(xs / cell), np.floor(ys / cell)
    want = []
    for i in range(n):
        for j in range(i + 1, n):
            au = area[i] + area[j]
            if abs(cx[i] - cx[j]) > 1 or abs(cy[i] - cy[j]) > 1 or au < a_min:
                continue
            d2 = (xs[i] - xs[j]) ** 2 + (ys[i] - ys[j]) ** 2
            jl = area[i] ** 2 + area[j] ** 2 + 2 * math.pi * area[i] * area[j] * d2 / au
            if jl <= j_max * au * au:
                want.append((i, j))
    assert sorted(zip(pi.tolist(), pj.tolist())) == sorted(want) and len(want) > 0


def _moment(a, x, y, s2):
    return 2.0 * math.pi * (s2 - (x * x + y * y) / a + a / 6.0) / (a * a)


def _pieces(rng):
    """Regions of a tiny frame: discs (radius 14-17 px), most cut into 2-4 sectors, and
    their pixel counts, column and row sums and sums of x**2 + y**2."""
    yy, xx = np.mgrid[:90, :140]
    regions = []
    for cx, cy in ((25, 25), (70, 28), (112, 30), (30, 68), (80, 66)):
        r = rng.uniform(14, 17)
        inside = np.hypot(xx - cx, yy - cy) < r
        ang = np.arctan2(yy - cy, xx - cx)
        cuts = np.sort(rng.uniform(-np.pi, np.pi, int(rng.integers(1, 4))))
        sector = np.searchsorted(cuts, ang)
        sector[sector == len(cuts)] = 0  # (the sector across the cut at -pi)
        for k in np.unique(sector[inside]):
            regions.append(inside & (sector == k))
    return np.array([[m.sum(), xx[m].sum(), yy[m].sum(), (xx[m] ** 2 + yy[m] ** 2).sum()]
                     for m in regions], float)  # fmt: skip


def test_grow_pieces_takes_the_roundest_union_step_by_step():
    rng = _rng(19)
    a, x, y, s2 = np.ascontiguousarray(_pieces(rng).T)
    m = len(a)
    jm = np.array([_moment(*v) for v in zip(a, x, y, s2)])
    src, dst = np.nonzero(np.hypot(*(np.subtract.outer(v / a, v / a) for v in (x, y))) < 45)
    src, dst = src[src != dst], dst[src != dst]
    order = np.argsort(src, kind="stable")
    nbr = dst[order].astype(np.int64)
    start = np.searchsorted(src[order], np.arange(m + 1)).astype(np.int64)
    a_min, a_max, j_max, most = math.pi * 12**2, math.pi * 20**2, 1.08, 6
    gj, gm = K._nb_grow_pieces(a, x, y, s2, jm, start, nbr, most, a_min, a_max, j_max)
    for s in range(m):  # the plain greedy growth from each region
        mem, tot, jmin, best = [s], np.array([a[s], x[s], y[s], s2[s]]), jm[s], (np.inf, 0)
        while len(mem) < most:
            cands = {int(c) for i in mem for c in nbr[start[i] : start[i + 1]]} - set(mem)
            uj = {c: _moment(*(tot + [a[c], x[c], y[c], s2[c]])) for c in cands}
            if not uj:
                break
            c = next(c for c in _visit_order(mem, nbr, start) if uj[c] == min(uj.values()))
            if tot[0] + a[c] > a_max:
                break
            mem.append(c)
            tot = tot + [a[c], x[c], y[c], s2[c]]
            jmin = min(jmin, jm[c])
            if uj[c] <= j_max and uj[c] < jmin and tot[0] >= a_min:
                best = (uj[c], len(mem))
        if best[1] < 2:
            assert np.isinf(gj[s]) and (gm[s] == -1).all()
        else:
            np.testing.assert_allclose(gj[s], best[0], rtol=1e-12)
            np.testing.assert_array_equal(gm[s][: best[1]], mem[: best[1]])
            assert (gm[s][best[1] :] == -1).all()
    assert np.isfinite(gj).sum() >= 4  # (the cut discs are found again)


def _visit_order(mem, nbr, start):
    """Candidate neighbours in the order the growth meets them (members in order, each
    one's neighbour list in order): of equal unions, the first met wins."""
    seen = []
    for i in mem:
        for c in nbr[start[i] : start[i + 1]]:
            if int(c) not in mem and int(c) not in seen:
                seen.append(int(c))
    return seen


# --------------------------------------------------------------------------- texture holes


def test_fill_texture_fills_closed_shallow_holes_near_deep_core():
    # a thick core with holes: a shallow one inside (filled), one too dark against its
    # edge (kept), one beside a deep pixel (kept), a notch from the frame's edge (kept)
    n = np.full((30, 44), 0.9, np.float32)
    core = np.zeros(n.shape, np.uint8)
    core[2:28, 2:42] = 1
    for (y, x), val in (((8, 10), 0.7), ((8, 24), 0.4), ((20, 10), 0.7)):
        core[y : y + 3, x : x + 3] = 0
        n[y : y + 3, x : x + 3] = val
    n[21, 11] = 0.1  # (a deep pixel in the third hole)
    core[0:6, 30:34] = 0  # (a notch from the frame's edge)
    n[0:6, 30:34] = 0.7
    t = np.float32(0.3)
    ndil = cv2.dilate(n, _disc(2))
    deep_core = cv2.erode(core, _disc(1))
    oy, ox = (v.astype(np.int64) - 2 for v in np.nonzero(_disc(2)))
    got = core.copy()
    filled = K._nb_fill_texture(got, n, ndil, t, deep_core, oy, ox, 0.6)
    # the rule plainly: 4-connected components of the shallow pixels
    shallow = (core == 0) & (n >= t)
    deep = (core == 0) & (n < t)
    lab, nl = ndimage.label(shallow)
    near = cv2.dilate(deep_core, _disc(2)) > 0
    want = core.copy()
    for k in range(1, nl + 1):
        m = lab == k
        ys, xs = np.nonzero(m)
        edge = ys.min() == 0 or xs.min() == 0 or ys.max() == 29 or xs.max() == 43
        if edge or (m & ndimage.binary_dilation(deep)).any() or not (m & near).any():
            continue
        if n[m].min() >= 0.6 * ndil[m].max():
            want[m] = 1
    np.testing.assert_array_equal(got, want)
    assert filled == 1 and want[9, 11] == 1 and want[9, 25] == 0 and want[21, 11] == 0


# --------------------------------------------------------------------------- noise, levels


@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.uint16, np.int16])
def test_pair_difference_histogram(dtype):
    rng = _rng(20)
    info = np.iinfo(dtype)
    sample = rng.integers(info.min, int(info.max) + 1, (31, 43)).astype(dtype)
    level = _img(rng, (31, 43))
    nbins = 256 if np.dtype(dtype).itemsize == 1 else 65536
    for axis in (0, 1):
        for sl in (np.s_[:, :], np.s_[::3, :], np.s_[:, ::4]):  # (strided, as the stage reads)
            s, lv = sample[sl], level[sl]
            got = K._nb_pair_diff_histogram(s, lv, np.float32(0.4), axis, nbins)
            d = np.abs(np.diff(s.astype(np.int64), axis=axis))
            ok = lv > np.float32(0.4)
            both = ok[1:, :] & ok[:-1, :] if axis == 0 else ok[:, 1:] & ok[:, :-1]
            np.testing.assert_array_equal(got, np.bincount(d[both], minlength=nbins))


def test_histogram_of_finite_clipped_values():
    rng = _rng(21)
    v = (rng.random((40, 52)) * 3 - 1).astype(np.float32)
    v[rng.random(v.shape) < 0.05] = np.nan
    v[rng.random(v.shape) < 0.05] = np.inf
    v[rng.random(v.shape) < 0.05] = 1.5  # (the closed last edge)
    for img in (v, v[::2, ::3]):
        got = K._nb_histogram(img, -0.5, 1.5, 256)
        f = img[np.isfinite(img)]
        want, _ = np.histogram(np.clip(f.astype(np.float64), -0.5, 1.5), 256, (-0.5, 1.5))
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16, np.float32, np.float64, np.int32])
def test_box_means_are_slice_means(dtype):
    rng = _rng(22)
    img = (rng.random(SHAPE) * 250).astype(dtype)
    k = 40
    xi = rng.integers(-2, SHAPE[1] + 2, k).astype(np.int64)
    yi = rng.integers(-2, SHAPE[0] + 2, k).astype(np.int64)
    d = rng.choice([0.5, 2.9, 3.0, 4.9, 5.0, 8.0], k)
    got = K._nb_box_means(img, xi, yi, d)
    pad = np.pad(img.astype(np.float64), 2, mode="edge")  # (edge pixels repeated)
    want = np.empty(k)
    for i in range(k):
        half = 2 if d[i] >= 5 else (1 if d[i] >= 3 else 0)
        # (a point outside the frame: its box clipped pixel by pixel)
        ys = np.clip(np.arange(yi[i] - half, yi[i] + half + 1), 0, SHAPE[0] - 1) + 2
        xs = np.clip(np.arange(xi[i] - half, xi[i] + half + 1), 0, SHAPE[1] - 1) + 2
        want[i] = pad[np.ix_(ys, xs)].mean()
    np.testing.assert_allclose(got, want, rtol=BOX_MEAN_RTOL)


# --------------------------------------------------------------------------- the phi map


def test_map_bins_are_np_add_at():
    rng = _rng(23)
    grain = rng.random(SHAPE) < 0.5
    robot = rng.random(SHAPE) < 0.2
    ppm, ox, oy, ang, x0, y0, cell, nx, ny = 4.0, 2.0, 3.0, 0.7, -4.0, -3.0, 0.75, 9, 7
    c, s = math.cos(ang), math.sin(ang)
    for mask in (robot, K._NO_MASK):
        area, gpx = K._nb_map_bins(grain, mask, 2, ppm, ox, oy, c, s, x0, y0, cell, nx, ny)
        yy, xx = np.mgrid[0 : SHAPE[0] : 2, 0 : SHAPE[1] : 2]
        dx, dy = xx / ppm - ox, yy / ppm - oy
        iu = np.floor((dx * c + dy * s - x0) / cell).astype(np.int64)
        iv = np.floor((-dx * s + dy * c - y0) / cell).astype(np.int64)
        ok = (iu >= 0) & (iu < nx) & (iv >= 0) & (iv < ny)
        if mask.size:
            ok &= ~mask[yy, xx]
        want_a, want_g = np.zeros(nx * ny), np.zeros(nx * ny)
        np.add.at(want_a, (iv * nx + iu)[ok], 1.0)
        np.add.at(want_g, (iv * nx + iu)[ok & grain[yy, xx]], 1.0)
        np.testing.assert_array_equal(area, want_a)
        np.testing.assert_array_equal(gpx, want_g)
        assert 0 < want_g.sum() < want_a.sum()


def test_map_cells_and_counts_are_the_unrotated_bins():
    rng = _rng(24)
    grain = rng.random(SHAPE) < 0.5
    for step in (1, 2, 3):
        cells = K._nb_map_cells(SHAPE, step, 4.0, 0.5, -0.25, 1.0, 7, 4)
        yy, xx = np.mgrid[0 : SHAPE[0] : step, 0 : SHAPE[1] : step]
        iu = np.floor((xx / 4.0 - 0.5) / 1.0).astype(np.int64)
        iv = np.floor((yy / 4.0 + 0.25) / 1.0).astype(np.int64)
        ok = (iu >= 0) & (iu < 7) & (iv >= 0) & (iv < 4)
        np.testing.assert_array_equal(cells, np.where(ok, iv * 7 + iu, -1).ravel())
        got = K._nb_count_cells(grain, step, cells, 28)
        sel = (cells >= 0) & grain[yy, xx].ravel()
        np.testing.assert_array_equal(got, np.bincount(cells[sel], minlength=28).astype(float))
        area, _ = K._nb_map_bins(grain, K._NO_MASK, step, 4.0, 0, 0, 1, 0, 0.5, -0.25, 1, 7, 4)
        np.testing.assert_array_equal(area, np.bincount(cells[cells >= 0], minlength=28))
