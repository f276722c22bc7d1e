"""Compiled per-frame kernels of the grain detection (numba, GIL-free).

Each replaces a chain of whole-frame numpy passes (boolean indexing, fancy indexing of flat
pixel lists, bincounts) by one pass over the frame or over each grain's window; they are
called with fixed dtypes (int32 labels, uint8 masks, float32 images, int64 / float64 per-grain
arrays). Not a public module: the stage's modules call them.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# --------------------------------------------------------------------------- kernels
# Compiled per-frame kernels (numba, GIL-free). Each replaces a chain of whole-frame numpy
# passes (boolean indexing, fancy indexing of flat pixel lists, bincounts) by one pass over
# the frame or over each grain's window; they are called with fixed dtypes (int32 labels,
# uint8 masks, float32 images, int64 / float64 per-grain arrays), one compilation each.

_JIT = {"cache": True, "nogil": True}
_NO_REGION = np.zeros((0, 0), np.uint8)
_NO_MASK = np.zeros((0, 0), np.bool_)
_NO_RESP = np.zeros((0, 0), np.float32)


@numba.njit(**_JIT)
def _nb_peaks(img, dil, thr, region, y0, x0):
    """Raster-ordered (rows, cols) of the pixels of ``img`` at or above ``thr`` that equal
    its dilation ``dil`` (local maxima), and are set in ``region``
    (a frame-sized mask with ``img`` its window at ``(y0, x0)``; an empty mask:
    everywhere). (Branch-free inner loops: every pixel is written, the count advanced only
    at peaks.)"""
    h, w = img.shape
    out = np.empty(h * w, np.int64)
    k = 0
    if region.shape[0] == 0:
        a = img.ravel()
        b = dil.ravel()
        for i in range(a.size):
            v = a[i]
            out[k] = i
            k += (v >= thr) & (v >= b[i])
    else:
        for y in range(h):
            rr = region[y + y0, x0 : x0 + w]
            for x in range(w):
                v = img[y, x]
                out[k] = y * w + x
                k += (v >= thr) & (v >= dil[y, x]) & (rr[x] != 0)
    flat = out[:k]
    rows = flat // w
    return rows, flat - rows * w


@numba.njit(**_JIT)
def _nb_bilinear(img, x, y):
    """Bilinear sample of ``img`` at column ``x``, row ``y`` (inside the frame)."""
    h, w = img.shape
    x0 = min(max(int(math.floor(x)), 0), w - 1)
    y0 = min(max(int(math.floor(y)), 0), h - 1)
    x1 = min(x0 + 1, w - 1)
    y1 = min(y0 + 1, h - 1)
    fx = x - x0
    fy = y - y0
    top = img[y0, x0] * (1.0 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1.0 - fx) + img[y1, x1] * fx
    return top * (1.0 - fy) + bot * fy


@numba.njit(**_JIT)
def _nb_cell_grid(xs, ys, cell, x0, y0):
    """Points binned into square cells of side ``cell`` (from (x0, y0)): each point's cell
    column and row, the grid's size, the points in cell order (stable), and where each
    cell's run starts in that order (``start[c]:start[c + 1]``)."""
    cx = ((xs - x0) / cell).astype(np.int64)
    cy = ((ys - y0) / cell).astype(np.int64)
    ncx = int(cx.max()) + 1
    ncy = int(cy.max()) + 1
    key = cy * ncx + cx
    order = np.argsort(key, kind="mergesort")
    start = np.zeros(ncx * ncy + 1, np.int64)
    for i in range(xs.size):
        start[key[i] + 1] += 1
    for c in range(ncx * ncy):
        start[c + 1] += start[c]
    return cx, cy, ncx, ncy, order, start


@numba.njit(**_JIT)
def _nb_near_pairs(xs, ys, cell, reach):
    """Pairs ``(i, j)``, ``i < j``, of points (``xs, ys``) in the same or adjacent cells of
    a grid of cells ``cell`` wide and at most ``reach`` apart, ordered by ``i`` (and for
    one ``i`` by cell, row by row)."""
    n = xs.size
    buf_i = [0][:0]
    buf_j = [0][:0]
    if n >= 2:
        r2 = reach * reach
        cx, cy, ncx, ncy, order, start = _nb_cell_grid(xs, ys, max(cell, 1.0), 0.0, 0.0)
        for i in range(n):
            for gy in range(max(cy[i] - 1, 0), min(cy[i] + 2, ncy)):
                for gx in range(max(cx[i] - 1, 0), min(cx[i] + 2, ncx)):
                    c = gy * ncx + gx
                    for t in range(start[c], start[c + 1]):
                        j = order[t]
                        if j <= i:
                            continue
                        dx = xs[i] - xs[j]
                        dy = ys[i] - ys[j]
                        if dx * dx + dy * dy <= r2:
                            buf_i.append(i)
                            buf_j.append(j)
    out_i = np.empty(len(buf_i), np.int64)
    out_j = np.empty(len(buf_j), np.int64)
    for k in range(len(buf_i)):
        out_i[k] = buf_i[k]
        out_j[k] = buf_j[k]
    return out_i, out_j


@numba.njit(**_JIT)
def _nb_merged_children(xs, ys, vals, dist, reach):
    """Which distance peaks merge into a larger one (see :func:`_merge_peaks`): pairs closer
    than ``reach`` (:func:`_nb_near_pairs`), merged when closer than 0.9 of the larger
    value, or when within the sum of their values plus 2 px and the distance transform
    along the segment between them stays at 0.8 of the smaller value or more."""
    n = xs.size
    child = np.zeros(n, np.bool_)
    pi, pj = _nb_near_pairs(xs, ys, reach, reach)
    for p in range(pi.size):
        i = pi[p]
        j = pj[p]
        dx = xs[i] - xs[j]
        dy = ys[i] - ys[j]
        sep = math.sqrt(dx * dx + dy * dy)
        vi = vals[i]
        vj = vals[j]
        dmax = max(vi, vj)
        dmin = min(vi, vj)
        merge = sep < 0.9 * dmax
        if not merge and sep < vi + vj + 2.0:
            saddle = np.inf
            for q in range(1, 8):
                f = q / 8.0
                v = _nb_bilinear(dist, xs[i] - dx * f, ys[i] - dy * f)
                saddle = min(saddle, v)
            merge = saddle >= 0.8 * dmin
        if merge:
            # the smaller peak (the later one of equal peaks) is the child
            if vi < vj or (vi == vj and i > j):
                child[i] = True
            else:
                child[j] = True
    return child


@numba.njit(**_JIT)
def _nb_piece_pairs(xs, ys, area, cell, a_min, j_max):
    """Pairs ``(i, j)``, ``i < j``, of regions (centroids ``xs, ys``, pixel counts
    ``area``) that could be pieces of one disc: together at least ``a_min`` pixels, and the
    least normalised polar moment their union can have (each a disc, their centroids as they
    are: ``(Ai**2 + Aj**2 + 2 pi Ai Aj d**2 / A) / A**2``, exact for two discs) at most
    ``j_max``. Among the pairs in adjacent cells of a grid ``cell`` wide (the largest
    grain's radius: farther pairs cannot be)."""
    pi, pj = _nb_near_pairs(xs, ys, cell, np.inf)
    keep = np.zeros(pi.size, np.bool_)
    for p in range(pi.size):
        ai = area[pi[p]]
        aj = area[pj[p]]
        au = ai + aj
        if au < a_min:
            continue
        dx = xs[pi[p]] - xs[pj[p]]
        dy = ys[pi[p]] - ys[pj[p]]
        jl = ai * ai + aj * aj + 2.0 * math.pi * ai * aj * (dx * dx + dy * dy) / au
        keep[p] = jl <= j_max * au * au
    return pi[keep], pj[keep]


@numba.njit(**_JIT)
def _nb_lut_moments(hl, lut, m):
    """The sum of ``x**2 + y**2`` over the pixels of each label ``L`` of ``hl`` with
    ``lut[L] >= 0`` (at index ``lut[L]`` of ``m`` sums)."""
    h, w = hl.shape
    s2 = np.zeros(m)
    for y in range(h):
        yy = y * y
        for x in range(w):
            k = lut[hl[y, x]]
            if k >= 0:
                s2[k] += x * x + yy
    return s2


@numba.njit(**_JIT)
def _nb_grow_pieces(a, x, y, s2, jm, start, nbr, max_members, a_min, a_max, j_max):
    """Groups of regions that are one disc's pieces (see :func:`_merge_pieces`): from each
    region, neighbours (``nbr[start[i]:start[i + 1]]``) are added one at a time, each time
    the one that makes the union roundest, up to ``max_members`` or ``a_max`` pixels; the
    group is the longest run from the start whose union is rounder than each of its members
    and than ``j_max`` and has ``a_min`` pixels or more (two members at least; small
    fragments of the grain are taken in while the union stays that round). Returns each
    group's moment and its members (rows of ``max_members``, -1 padded)."""
    m = a.size
    gj = np.full(m, np.inf)
    gm = np.full((m, max_members), -1, np.int64)
    mem = np.empty(max_members, np.int64)
    for s in range(m):
        mem[0] = s
        cnt = 1
        ta, tx, ty, t2 = a[s], x[s], y[s], s2[s]
        jmin = jm[s]
        best_j = np.inf
        best_n = 0
        while cnt < max_members:
            bc = -1
            bj = np.inf
            for q in range(cnt):
                i = mem[q]
                for t in range(start[i], start[i + 1]):
                    c = nbr[t]
                    dup = False
                    for r in range(cnt):
                        if mem[r] == c:
                            dup = True
                            break
                    if dup:
                        continue
                    ua = ta + a[c]
                    ux = tx + x[c]
                    uy = ty + y[c]
                    uj = (
                        2.0
                        * math.pi
                        * (t2 + s2[c] - (ux * ux + uy * uy) / ua + ua / 6.0)
                        / (ua * ua)
                    )
                    if uj < bj:
                        bj = uj
                        bc = c
            if bc < 0 or ta + a[bc] > a_max:
                break
            mem[cnt] = bc
            cnt += 1
            ta += a[bc]
            tx += x[bc]
            ty += y[bc]
            t2 += s2[bc]
            jmin = min(jmin, jm[bc])
            # (the most members whose union is a disc rounder than each of them)
            if bj <= j_max and bj < jmin and ta >= a_min:
                best_j = bj
                best_n = cnt
        if best_n < 2:
            continue
        gj[s] = best_j
        for q in range(best_n):
            gm[s, q] = mem[q]
    return gj, gm


@numba.njit(**_JIT)
def _nb_seed_labels(ext, xs, ys, rad, reach):
    """Nearest-seed-disc labels (int32, 0 none) of the extent pixels: pixel ``p`` goes to the
    seed ``k`` (label ``k + 1``) whose disc (centre ``xs[k], ys[k]``, radius ``rad[k]``) has
    the nearest edge, among the seeds whose edge is within ``reach[k]`` of ``p``. Exact
    Euclidean distances, one window per seed."""
    h, w = ext.shape
    lab = np.zeros((h, w), np.int32)
    best = np.full((h, w), np.inf, np.float32)
    for k in range(xs.size):
        cx = xs[k]
        cy = ys[k]
        rk = rad[k]
        lim = rk + reach[k]
        m = int(lim) + 1
        lim2 = lim * lim
        rk2 = rk * rk
        for y in range(max(cy - m, 0), min(cy + m + 1, h)):
            dy = y - cy
            rem = lim2 - dy * dy
            if rem < 0.0:
                continue
            span = int(math.sqrt(rem))  # (the window's row: the pixels within lim)
            for x in range(max(cx - span, 0), min(cx + span + 1, w)):
                if ext[y, x] == 0:
                    continue
                dx = x - cx
                d2 = dx * dx + dy * dy
                e = 0.0 if d2 <= rk2 else math.sqrt(d2) - rk
                if e < best[y, x]:
                    best[y, x] = e
                    lab[y, x] = k + 1
    return lab


@numba.njit(**_JIT)
def _nb_label_extent(lab, mask, kx, ky):
    """Per label (0..len(kx); 0: unlabelled), the pixels where ``mask`` (uint8, 0 or 1) is
    set, and the largest distance (pixels) from the label's marker (``kx``, ``ky``; labels
    1..len(kx)) to one of them (0 without any)."""
    cnt = np.zeros(len(kx) + 1, np.int64)
    d2 = np.zeros(len(kx) + 1)
    h, w = lab.shape
    for y in range(h):
        for x in range(w):
            k = lab[y, x]
            if mask[y, x]:
                cnt[k] += 1
                if k > 0:
                    dx = x - kx[k - 1]
                    dy = y - ky[k - 1]
                    d2[k] = max(d2[k], dx * dx + dy * dy)
    return cnt, np.sqrt(d2)


@numba.njit(**_JIT)
def _nb_fused_region(lab, core, fused_lut):
    """The pixels of the regions flagged in ``fused_lut`` and the core pixels no label
    reaches (uint8 mask), with their bounding box ``(y0, y1, x0, x1)`` (end exclusive;
    empty: y0 >= y1)."""
    h, w = lab.shape
    out = np.zeros((h, w), np.uint8)
    y0, y1, x0, x1 = h, 0, w, 0
    for y in range(h):
        row = np.uint8(0)
        for x in range(w):
            lv = lab[y, x]
            o = np.uint8(fused_lut[lv] | ((lv == 0) & (core[y, x] != 0)))
            out[y, x] = o
            row |= o
        if row:
            y0 = min(y0, y)
            y1 = y + 1
            xa = 0
            while out[y, xa] == 0:
                xa += 1
            xb = w - 1
            while out[y, xb] == 0:
                xb -= 1
            x0 = min(x0, xa)
            x1 = max(x1, xb + 1)
    return out, np.array([y0, y1, x0, x1], np.int64)


@numba.njit(**_JIT)
def _nb_relabel_split(lab, split, start, order, bx, by, brad, breach, first):
    """Replace the markers of the ``split`` regions by their blobs, in place: a split
    region's pixel goes to the nearest seed disc among the region's own blobs
    (``order[start[L]:start[L + 1]]``), within that blob's reach (label ``first + j`` for
    blob ``j``; 0 beyond); other pixels keep their labels."""
    h, w = lab.shape
    for y in range(h):
        for x in range(w):
            lv = lab[y, x]
            if not split[lv]:
                continue
            bd = np.inf
            bj = -1
            for t in range(start[lv], start[lv + 1]):
                j = order[t]
                dx = x - bx[j]
                dy = y - by[j]
                d = math.sqrt(dx * dx + dy * dy) - brad[j]
                if d < 0.0:
                    d = 0.0
                if d < bd:
                    bd = d
                    bj = j
            lab[y, x] = first + bj if bj >= 0 and bd <= breach[bj] else 0


@numba.njit(**_JIT)
def _nb_assign_free(lab, ext, xs, ys, rad, first):
    """Give the unlabelled extent pixels within ``rad[k]`` (+ 0.4 px) of seed ``k`` to it
    (label ``first + k``; in place; a later seed takes pixels an earlier new seed took)."""
    h, w = lab.shape
    for k in range(xs.size):
        r = rad[k] + 0.4
        key = math.floor(r * r)
        m = int(math.sqrt(key))
        for y in range(max(ys[k] - m, 0), min(ys[k] + m + 1, h)):
            dy = y - ys[k]
            for x in range(max(xs[k] - m, 0), min(xs[k] + m + 1, w)):
                dx = x - xs[k]
                if dx * dx + dy * dy > key or not ext[y, x]:
                    continue
                if lab[y, x] == 0 or lab[y, x] >= first:
                    lab[y, x] = first + k


@numba.njit(**_JIT)
def _nb_half_sums(lab, n, half_level, nl1):
    """Per label: pixels at or above its half level (``half_level[0]`` must be infinite:
    unlabelled pixels never count), and their column and row sums; the label image of those
    pixels (0 elsewhere)."""
    h, w = lab.shape
    area = np.zeros(nl1)
    sx = np.zeros(nl1)
    sy = np.zeros(nl1)
    hl = np.empty((h, w), np.int32)
    for y in range(h):
        for x in range(w):
            lv = lab[y, x]
            ok = n[y, x] >= half_level[lv]
            hl[y, x] = lv if ok else 0
            area[lv] += ok
            sx[lv] += x if ok else 0
            sy[lv] += y if ok else 0
    area[0] = sx[0] = sy[0] = 0.0
    return area, sx, sy, hl


@numba.njit(**_JIT)
def _nb_quartile_areas(lab, n, half_level, nl1, step):
    """Per label, its pixels at or above half and at or above 1.5 times its half level (a
    quarter and three quarters of its level), counted on every ``step``-th row and scaled
    by ``step`` (an estimate: the edge widths they give are pooled over the grains)."""
    h, w = lab.shape
    a25 = np.zeros(nl1)
    a75 = np.zeros(nl1)
    for y in range(0, h, step):
        for x in range(w):
            lv = lab[y, x]
            v = n[y, x]
            hv = half_level[lv]
            a25[lv] += v >= 0.5 * hv
            a75[lv] += v >= 1.5 * hv
    a25[0] = a75[0] = 0.0
    return a25 * step, a75 * step


@numba.njit(**_JIT)
def _nb_lut_mask(lab, lut):
    """``lut[lab]`` for a boolean look-up table (a boolean image)."""
    out = np.empty(lab.shape, np.bool_)
    a = lab.ravel()
    o = out.ravel()
    for i in range(a.size):
        o[i] = lut[a[i]]
    return out


@numba.njit(**_JIT)
def _nb_relabel(lab, lut):
    """``lab = lut[lab]`` in place (int32 labels)."""
    a = lab.ravel()
    for i in range(a.size):
        a[i] = lut[a[i]]


@numba.njit(**_JIT)
def _nb_laplacian_max(g, scale, best, idx, s, first, resp):
    """The scale-normalised response ``scale * laplacian(g)`` (4-neighbour, reflected edges,
    as ``cv2.Laplacian`` with ksize 1) folded into a running maximum ``best`` and the index
    ``idx`` of the scale that gave it (the first scale wins ties); in place. The response
    itself is written to ``resp`` too unless that is empty."""
    h, w = g.shape
    keep = resp.shape[0] > 0
    for y in range(h):
        ya = y - 1 if y > 0 else min(1, h - 1)
        yb = y + 1 if y < h - 1 else max(h - 2, 0)
        for x in range(w):
            xa = x - 1 if x > 0 else min(1, w - 1)
            xb = x + 1 if x < w - 1 else max(w - 2, 0)
            c = g[y, x]
            r = (g[ya, x] + g[yb, x] + g[y, xa] + g[y, xb] - 4.0 * c) * scale
            if keep:
                resp[y, x] = r
            if first or r > best[y, x]:
                best[y, x] = r
                idx[y, x] = s


@numba.njit(**_JIT)
def _nb_nested_mask(resp, rdil, lower, upper, thr, comb, dil, region, out):
    """``out`` (uint8, in place) = the pixels of one scale's response ``resp`` that equal
    its dilation ``rdil`` (a local maximum at this scale), at or above ``thr`` and the
    responses ``lower`` and ``upper`` of the scales below and above (a maximum in scale),
    where the maximum over scales ``comb`` is under its dilation ``dil`` (not a peak of its
    own) and ``region`` is set. Arrays of one shape, C-contiguous. (Branch-free.)"""
    r = resp.ravel()
    rd = rdil.ravel()
    lo = lower.ravel()
    up = upper.ravel()
    cb = comb.ravel()
    dl = dil.ravel()
    rg = region.ravel()
    o = out.ravel()
    for f in range(r.size):
        v = r[f]
        a = (v >= rd[f]) & (v >= thr) & (v >= up[f]) & (v >= lo[f])
        o[f] = a & (cb[f] < dl[f]) & (rg[f] != 0)


@numba.njit(**_JIT)
def _nb_mask_pixels(mask):
    """Rows and columns of the pixels set in ``mask`` (uint8, C-contiguous, mostly 0)."""
    h, w = mask.shape
    m = mask.ravel()
    n = 0
    for f in range(m.size):
        n += m[f] != 0
    out = np.empty(n, np.int64)
    k = 0
    for f in range(m.size):
        if m[f] != 0:
            out[k] = f
            k += 1
    rows = out // w
    return rows, out - rows * w


@numba.njit(**_JIT)
def _nb_core(n, dil, thr, frac):
    """uint8 mask of the pixels of ``n`` above ``thr`` and at least ``frac`` times ``dil``
    (the local maximum). (Branch-free.)"""
    h, w = n.shape
    out = np.empty((h, w), np.uint8)
    t = np.float32(thr)
    for y in range(h):
        for x in range(w):
            v = n[y, x]
            out[y, x] = (v > t) & (v >= frac * dil[y, x])
    return out


@numba.njit(**_JIT)
def _nb_fill_texture(core, n, ndil, t, deep_core, oy4, ox4, depth):
    """Fill, in place, the holes of ``core`` (uint8) that :func:`_fill_texture_holes`
    fills: the 4-connected components of the *shallow* pixels (outside the core, at or
    above ``t``) that touch neither the frame's edge nor a deep pixel (outside the core and
    under ``t``: a component beside one is part of a gap to the fluid), whose darkest level
    is at least ``depth`` times the brightest level near their pixels (``ndil``: ``n``
    dilated by the valley test's disc), and with a ``deep_core`` pixel within the offsets
    ``(oy4, ox4)`` of one of their pixels. One flood fill per component (the deep pixels, most of the fluid, are
    never flooded); a fill never changes another component or the tests (which read ``n``
    and ``deep_core`` only). Returns the number of holes filled."""
    h, w = core.shape
    c = core.ravel()
    v = n.ravel()
    vd = ndil.ravel()
    seen = np.zeros(h * w, np.uint8)
    comp = np.empty(h * w, np.int32)
    filled = 0
    for i0 in range(h * w):
        if c[i0] != 0 or seen[i0] or v[i0] < t:
            continue
        seen[i0] = 1
        comp[0] = i0
        k = 1
        j = 0
        ok = True
        while j < k:
            i = comp[j]
            j += 1
            y = i // w
            x = i - y * w
            if y == 0 or x == 0 or y == h - 1 or x == w - 1:
                ok = False
            # (a neighbour across the frame's left or right edge is the row's other end:
            # only for a pixel at the edge, whose component is rejected anyway)
            for q in (i - w, i + w, i - 1, i + 1):
                if q < 0 or q >= h * w or c[q] != 0 or seen[q]:
                    continue
                if v[q] < t:
                    ok = False
                    continue
                seen[q] = 1
                comp[k] = q
                k += 1
        if not ok:
            continue
        hole_min = np.inf
        edge_max = -np.inf
        for q in range(k):
            hole_min = min(hole_min, v[comp[q]])
            edge_max = max(edge_max, vd[comp[q]])
        if hole_min < depth * edge_max:
            continue
        thick = False
        for q in range(k):
            i = comp[q]
            y = i // w
            x = i - y * w
            for o in range(oy4.size):
                yy = y + oy4[o]
                xx = x + ox4[o]
                if 0 <= yy < h and 0 <= xx < w and deep_core[yy, xx]:
                    thick = True
                    break
            if thick:
                break
        if thick:
            for q in range(k):
                c[comp[q]] = 1
            filled += 1
    return filled


@numba.njit(**_JIT)
def _nb_pair_diff_histogram(sample, level, above, axis, nbins):
    """Histogram (``nbins`` bins of 1) of the absolute differences of the integer grey
    levels of neighbours along ``axis`` of ``sample`` where ``level`` (same shape) is over
    ``above`` at both."""
    h, w = sample.shape
    hist = np.zeros(nbins, np.int64)
    dy = 1 if axis == 0 else 0
    dx = 1 - dy
    for y in range(h - dy):
        for x in range(w - dx):
            if level[y, x] > above and level[y + dy, x + dx] > above:
                d = np.int64(sample[y, x]) - np.int64(sample[y + dy, x + dx])
                hist[abs(d)] += 1
    return hist


@numba.njit(**_JIT)
def _nb_histogram(img, lo, hi, bins):
    """Histogram of the finite values of ``img`` clipped to ``[lo, hi]``, ``bins`` equal
    bins (the last one closed, as ``numpy.histogram``)."""
    hist = np.zeros(bins, np.int64)
    scale = bins / (hi - lo)
    h, w = img.shape
    for y in range(h):
        for x in range(w):
            v = img[y, x]
            if not np.isfinite(v):
                continue
            v = min(max(v, lo), hi)
            i = int((v - lo) * scale)
            hist[min(i, bins - 1)] += 1
    return hist


@numba.njit(**_JIT)
def _nb_box_means(img, xi, yi, d):
    """Mean of ``img`` over a square at each point (5 px across for ``d >= 5``, 3 px for
    ``d >= 3``, else 1 px), the frame's edge pixels repeated beyond it."""
    h, w = img.shape
    out = np.empty(xi.size)
    for k in range(xi.size):
        half = 2 if d[k] >= 5.0 else (1 if d[k] >= 3.0 else 0)
        s = 0.0
        for oy in range(-half, half + 1):
            yy = min(max(yi[k] + oy, 0), h - 1)
            for ox in range(-half, half + 1):
                xx = min(max(xi[k] + ox, 0), w - 1)
                s += img[yy, xx]
        out[k] = s / ((2 * half + 1) * (2 * half + 1))
    return out


@numba.njit(**_JIT)
def _nb_map_bins(grain_mask, robot_mask, step, ppm, ox, oy, c, s, x0, y0, cell, nx, ny):
    """Pixels (every ``step``-th in each direction) of the medium (not in ``robot_mask``; an
    empty mask: none) and of grains in each cell of a grid (``nx`` by ``ny`` cells of
    ``cell`` mm from ``(x0, y0)``) in a frame rotated by ``(c, s) = (cos, sin)`` about the
    origin ``(ox, oy)`` mm."""
    h, w = grain_mask.shape
    area = np.zeros(nx * ny)
    gpx = np.zeros(nx * ny)
    has_robot = robot_mask.shape[0] > 0
    for y in range(0, h, step):
        dy = y / ppm - oy
        for x in range(0, w, step):
            if has_robot and robot_mask[y, x]:
                continue
            dx = x / ppm - ox
            iu = math.floor((dx * c + dy * s - x0) / cell)
            iv = math.floor((-dx * s + dy * c - y0) / cell)
            if iu < 0 or iu >= nx or iv < 0 or iv >= ny:
                continue
            k = iv * nx + iu
            area[k] += 1.0
            if grain_mask[y, x]:
                gpx[k] += 1.0
    return area, gpx


@numba.njit(**_JIT)
def _nb_map_cells(shape, step, ppm, x0, y0, cell, nx, ny):
    """The cell (``iv * nx + iu``; -1 outside the grid) of every ``step``-th pixel in each
    direction for a grid in image coordinates (the bins :func:`_nb_map_bins` gives them with
    no rotation and the origin at 0: the same arithmetic)."""
    h, w = shape
    out = np.full(((h + step - 1) // step) * ((w + step - 1) // step), -1, np.int64)
    j = 0
    for y in range(0, h, step):
        dy = y / ppm
        for x in range(0, w, step):
            dx = x / ppm
            iu = math.floor((dx - x0) / cell)
            iv = math.floor((dy - y0) / cell)
            if 0 <= iu < nx and 0 <= iv < ny:
                out[j] = iv * nx + iu
            j += 1
    return out


@numba.njit(**_JIT)
def _nb_count_cells(grain_mask, step, cells, size):
    """Grain pixels (every ``step``-th in each direction) per cell of ``cells``."""
    h, w = grain_mask.shape
    gpx = np.zeros(size)
    j = 0
    for y in range(0, h, step):
        for x in range(0, w, step):
            k = cells[j]
            if k >= 0 and grain_mask[y, x]:
                gpx[k] += 1.0
            j += 1
    return gpx


@numba.njit(**_JIT)
def _nb_suppress(px, py, rr):
    """Sequential greedy suppression (see :func:`_suppress`) over a grid of cells as wide as
    the largest conflict distance."""
    n = px.size
    keep = np.ones(n, np.bool_)
    # (the order is stable: each cell's blobs strongest first)
    cx, cy, ncx, ncy, order, start = _nb_cell_grid(px, py, max(1.6 * rr.max(), 1.0),
                                                   px.min(), py.min())  # fmt: skip
    for j in range(n):
        for gy in range(max(cy[j] - 1, 0), min(cy[j] + 2, ncy)):
            for gx in range(max(cx[j] - 1, 0), min(cx[j] + 2, ncx)):
                c = gy * ncx + gx
                for t in range(start[c], start[c + 1]):
                    i = order[t]
                    if i >= j:
                        break
                    if keep[i]:
                        if math.hypot(px[j] - px[i], py[j] - py[i]) < 0.8 * (rr[i] + rr[j]):
                            keep[j] = False
                            break
                if not keep[j]:
                    break
            if not keep[j]:
                break
    return keep
