# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Compiled kernels of the centerline's steps 1-2 (:mod:`robotrack.backlit.skeleton`):
Zhang-Suen thinning of a silhouette with its staircase corners removed, and the longest
geodesic path through the skeleton (two Dijkstra sweeps), GIL released.

Compiled ahead of time when the package is installed (``setup.py``); the names are
re-exported by :mod:`robotrack.backlit._kernels`. Not a public module.
"""

import numpy as np

from libc.math cimport INFINITY, isfinite, sqrt
from libc.stdint cimport int64_t, uint8_t
from libc.stdlib cimport free, malloc, realloc
from libc.string cimport memcpy, memset

from ._kcommon cimport Pool, _alloc, _dalloc, _pool, _release

# --------------------------------------------------------------------------------------
# thinning (Zhang-Suen) and the longest path

# 8-neighbours in circular order from north (P2..P9 of Zhang & Suen): (d_row, d_col)
cdef int _NB_DR[8]
cdef int _NB_DC[8]
_NB_DR[:] = [-1, -1, 0, 1, 1, 1, 0, -1]
_NB_DC[:] = [0, 1, 1, 1, 0, -1, -1, -1]


def _zs_removable(p2, p3, p4, p5, p6, p7, p8, p9, second):
    """Zhang-Suen deletion test of a pixel with neighbours P2..P9 (0/1, ring order from
    north) in sub-iteration ``second`` (0 or 1)."""
    b = p2 + p3 + p4 + p5 + p6 + p7 + p8 + p9
    if b < 2 or b > 6:
        return False
    ring = (p2, p3, p4, p5, p6, p7, p8, p9, p2)
    if sum(ring[k] == 0 and ring[k + 1] == 1 for k in range(8)) != 1:
        return False
    if second == 0:
        return p2 * p4 * p6 == 0 and p4 * p6 * p8 == 0
    return p2 * p4 * p8 == 0 and p2 * p6 * p8 == 0


def _runs8(p2, p3, p4, p5, p6, p7, p8, p9):
    """Number of 8-connected groups among a pixel's set neighbours, in ring order from north
    (P2..P9): ring neighbours are 8-adjacent, and so are two edge neighbours 90 degrees
    apart (N and E touch diagonally); corners touch only their ring neighbours."""
    nbr = (p2, p3, p4, p5, p6, p7, p8, p9)
    seen = 0
    groups = 0
    for start in range(8):
        if nbr[start] == 0 or (seen >> start) & 1:
            continue
        groups += 1
        stack = [start]
        seen |= 1 << start
        while len(stack) > 0:
            k = stack.pop()
            for j in range(8):
                if nbr[j] == 0 or (seen >> j) & 1:
                    continue
                d = (j - k) % 8
                adj = d == 1 or d == 7 or (k % 2 == 0 and j % 2 == 0 and (d == 2 or d == 6))
                if adj:
                    seen |= 1 << j
                    stack.append(j)
    return groups


def _corner_removable(p2, p3, p4, p5, p6, p7, p8, p9):
    """The staircase-corner test of :func:`_thin_corners_nb` for a set pixel with
    neighbours P2..P9: it turns a corner between two 4-neighbours, and its removal keeps
    the 8-connectivity (its set neighbours form one 8-connected run)."""
    if p2 * p4 + p4 * p6 + p6 * p8 + p8 * p2 == 0:
        return False
    b = p2 + p3 + p4 + p5 + p6 + p7 + p8 + p9
    return b >= 2 and _runs8(p2, p3, p4, p5, p6, p7, p8, p9) == 1


def _bits(code):
    return tuple((code >> k) & 1 for k in range(8))


#: the deletion test as a table: [sub-iteration, neighbourhood code], the code's bit k set
#: when neighbour P(k+2) is (ring order from north)
_ZS_LUT = np.array(
    [[_zs_removable(*_bits(code), second) for code in range(256)] for second in range(2)],
    dtype=np.uint8,
)
#: the corner test of :func:`_thin_corners_nb` as a table over the neighbourhood code
_CORNER_LUT = np.array([_corner_removable(*_bits(code)) for code in range(256)], np.uint8)

cdef uint8_t _ZS[2][256]
cdef uint8_t _CORNER[256]
for _s in range(2):
    for _c in range(256):
        _ZS[_s][_c] = _ZS_LUT[_s, _c]
for _c in range(256):
    _CORNER[_c] = _CORNER_LUT[_c]


cdef inline int _nb_code(const uint8_t* img, Py_ssize_t w, Py_ssize_t r,
                         Py_ssize_t c) noexcept nogil:
    """Neighbourhood code of pixel (r, c): bit k = neighbour P(k+2) (see ``_ZS_LUT``)."""
    cdef const uint8_t* up = img + (r - 1) * w + c - 1  # the row above, from its west
    cdef const uint8_t* mid = img + r * w + c - 1
    cdef const uint8_t* dn = img + (r + 1) * w + c - 1
    return (up[1] | (up[2] << 1) | (mid[2] << 2) | (dn[2] << 3) | (dn[1] << 4)
            | (dn[0] << 5) | (mid[0] << 6) | (up[0] << 7))


cdef int _skeletonize_c(Pool* pool, const uint8_t* mask, Py_ssize_t h, Py_ssize_t w,
                        uint8_t* img) except -1 nogil:
    """Zhang-Suen thinning of a 0/non-0 image whose border rows and columns are empty, into
    ``img`` (h, w) 0/1; then the staircase corners are removed (:func:`_thin_corners_c`).

    Only pixels on the current boundary are examined (a list refreshed from the
    neighbours of the deleted ones), so a pass costs the perimeter, not the area.
    """
    cdef Py_ssize_t n_on = 0, n = 0, nd, m, i, r, c, rr, cc, k
    cdef int64_t* cand
    cdef int64_t* dele
    cdef uint8_t* mark
    cdef bint changed = True
    cdef int second
    memset(img, 0, h * w)
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            if mask[r * w + c]:
                img[r * w + c] = 1
                n_on += 1
    cand = <int64_t*>_alloc(pool, 2 * (n_on + 1) * <Py_ssize_t>sizeof(int64_t))
    dele = <int64_t*>_alloc(pool, 2 * (n_on + 1) * <Py_ssize_t>sizeof(int64_t))
    mark = <uint8_t*>_alloc(pool, h * w)  # 1: in the candidate list
    memset(mark, 0, h * w)
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            if img[r * w + c] and (img[(r - 1) * w + c] == 0 or img[(r + 1) * w + c] == 0
                                   or img[r * w + c - 1] == 0 or img[r * w + c + 1] == 0):
                cand[2 * n] = r
                cand[2 * n + 1] = c
                n += 1
    for i in range(n):
        mark[cand[2 * i] * w + cand[2 * i + 1]] = 1
    while changed:
        changed = False
        for second in range(2):
            nd = 0
            for i in range(n):
                r = cand[2 * i]
                c = cand[2 * i + 1]
                if img[r * w + c] and _ZS[second][_nb_code(img, w, r, c)]:
                    dele[2 * nd] = r
                    dele[2 * nd + 1] = c
                    nd += 1
            if nd == 0:
                continue
            changed = True
            for i in range(nd):
                img[dele[2 * i] * w + dele[2 * i + 1]] = 0
            # new candidates: the remaining ones and the neighbours of the deleted pixels
            m = 0
            for i in range(n):
                r = cand[2 * i]
                c = cand[2 * i + 1]
                if img[r * w + c]:
                    cand[2 * m] = r
                    cand[2 * m + 1] = c
                    m += 1
                else:
                    mark[r * w + c] = 0
            for i in range(nd):
                for k in range(8):
                    rr = dele[2 * i] + _NB_DR[k]
                    cc = dele[2 * i + 1] + _NB_DC[k]
                    if img[rr * w + cc] and mark[rr * w + cc] == 0:
                        mark[rr * w + cc] = 1
                        cand[2 * m] = rr
                        cand[2 * m + 1] = cc
                        m += 1
            n = m
    _thin_corners_c(img, h, w)
    return 0


cdef void _thin_corners_c(uint8_t* img, Py_ssize_t h, Py_ssize_t w) noexcept nogil:
    """Removes, in place (raster order), the skeleton pixels that only turn a corner
    between two 4-neighbours that touch diagonally anyway (Zhang-Suen leaves such
    staircases), when the removal keeps the 8-connectivity (``_CORNER_LUT``): a
    one-pixel-wide 8-connected skeleton."""
    cdef Py_ssize_t r, c
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            if img[r * w + c] != 0 and _CORNER[_nb_code(img, w, r, c)]:
                img[r * w + c] = 0


cdef struct HeapItem:
    double d
    int64_t u


cdef inline bint _before(HeapItem a, HeapItem b) noexcept nogil:
    """``(a.d, a.u) < (b.d, b.u)``: the order ``heapq`` gives (float, int) tuples."""
    return a.d < b.d or (a.d == b.d and a.u < b.u)


cdef int _dijkstra_c(Pool* pool, const int64_t* index, Py_ssize_t wp, const int64_t* rr,
                     const int64_t* cc, Py_ssize_t n, int64_t src, double* dist,
                     int64_t* pred) except -1 nogil:
    """Geodesic distances (8-neighbours, steps 1 and sqrt 2) from node ``src`` over the
    skeleton pixels (rr, cc), ``index`` the padded map pixel -> node (-1: none; row
    length ``wp``); and each node's predecessor on its shortest path. A binary heap of
    (distance, node), popped in the order of ``heapq`` (no two entries are equal)."""
    cdef Py_ssize_t cap = 8 * n + 16, size = 0, i, child, parent
    cdef HeapItem* heap = <HeapItem*>malloc(cap * sizeof(HeapItem))
    cdef HeapItem* grown
    cdef HeapItem top, last, item
    cdef double sq2 = sqrt(2.0), d, nd
    cdef int64_t u, v, r, c
    cdef int dr, dc
    if heap == NULL:
        with gil:
            raise MemoryError()
    for i in range(n):
        dist[i] = INFINITY
        pred[i] = -1
    dist[src] = 0.0
    heap[0].d = 0.0
    heap[0].u = src
    size = 1
    while size > 0:
        top = heap[0]  # pop
        size -= 1
        if size > 0:
            last = heap[size]
            i = 0
            while True:
                child = 2 * i + 1
                if child >= size:
                    break
                if child + 1 < size and _before(heap[child + 1], heap[child]):
                    child += 1
                if not _before(heap[child], last):
                    break
                heap[i] = heap[child]
                i = child
            heap[i] = last
        d = top.d
        u = top.u
        if d > dist[u]:
            continue
        r = rr[u] + 1
        c = cc[u] + 1
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if dr == 0 and dc == 0:
                    continue
                v = index[(r + dr) * wp + c + dc]
                if v < 0:
                    continue
                nd = d + (sq2 if dr != 0 and dc != 0 else 1.0)
                if nd < dist[v]:
                    dist[v] = nd
                    pred[v] = u
                    if size == cap:  # push
                        grown = <HeapItem*>realloc(heap, 2 * cap * sizeof(HeapItem))
                        if grown == NULL:
                            free(heap)
                            with gil:
                                raise MemoryError()
                        heap = grown
                        cap *= 2
                    item.d = nd
                    item.u = v
                    i = size
                    size += 1
                    while i > 0:
                        parent = (i - 1) >> 1
                        if not _before(item, heap[parent]):
                            break
                        heap[i] = heap[parent]
                        i = parent
                    heap[i] = item
    free(heap)
    return 0


cdef Py_ssize_t _argmax_finite(const double* d, Py_ssize_t n) noexcept nogil:
    cdef Py_ssize_t best = 0, i
    for i in range(n):
        if isfinite(d[i]) and d[i] > d[best]:
            best = i
    return best


cdef int _longest_path_c(Pool* pool, const uint8_t* skel, Py_ssize_t h, Py_ssize_t w,
                         int64_t** out, Py_ssize_t* n_out) except -1 nogil:
    """(row, col) of the longest geodesic path through a skeleton: the farthest pixel from
    the first one, then the farthest from that, the path between the two."""
    cdef Py_ssize_t wp = w + 2, n = 0, k = 0, r, c, i, m
    cdef int64_t* index = <int64_t*>_alloc(pool, (h + 2) * wp * <Py_ssize_t>sizeof(int64_t))
    cdef int64_t* rr
    cdef int64_t* cc
    cdef int64_t* pred
    cdef int64_t* o
    cdef double* dist
    cdef int64_t a, b, v
    for i in range((h + 2) * wp):
        index[i] = -1
    for i in range(h * w):
        if skel[i]:
            n += 1
    out[0] = NULL
    n_out[0] = 0
    if n == 0:
        return 0
    rr = <int64_t*>_alloc(pool, n * <Py_ssize_t>sizeof(int64_t))
    cc = <int64_t*>_alloc(pool, n * <Py_ssize_t>sizeof(int64_t))
    pred = <int64_t*>_alloc(pool, n * <Py_ssize_t>sizeof(int64_t))
    dist = _dalloc(pool, n)
    for r in range(h):
        for c in range(w):
            if skel[r * w + c]:
                rr[k] = r
                cc[k] = c
                index[(r + 1) * wp + c + 1] = k
                k += 1
    _dijkstra_c(pool, index, wp, rr, cc, n, 0, dist, pred)
    a = _argmax_finite(dist, n)
    _dijkstra_c(pool, index, wp, rr, cc, n, a, dist, pred)
    b = _argmax_finite(dist, n)
    m = 1
    v = b
    while v != a and pred[v] >= 0:
        v = pred[v]
        m += 1
    o = <int64_t*>_alloc(pool, 2 * m * <Py_ssize_t>sizeof(int64_t))
    v = b
    for i in range(m - 1, -1, -1):  # a ... b
        o[2 * i] = rr[v]
        o[2 * i + 1] = cc[v]
        v = pred[v]
    out[0] = o
    n_out[0] = m
    return 0


cdef object _u8(a):
    """A bool or uint8 image as C-contiguous uint8 (bool viewed, no copy)."""
    a = np.ascontiguousarray(a)
    if a.dtype == np.bool_:
        return a.view(np.uint8)
    if a.dtype != np.uint8:
        return (a != 0).view(np.uint8)
    return a


# --------------------------------------------------------------------------------------
# Python entry points

def _skeletonize_nb(mask):
    """Zhang-Suen thinning (then the staircase corners removed) of a bool or uint8 image
    whose border rows and columns are empty; bool (h, w)."""
    cdef const uint8_t[:, ::1] m = _u8(mask)
    cdef Py_ssize_t h = m.shape[0], w = m.shape[1]
    cdef Pool pool = _pool()
    out = np.zeros((h, w), np.uint8)
    if h == 0 or w == 0:
        return out.view(bool)
    cdef uint8_t[:, ::1] o = out
    try:
        with nogil:
            _skeletonize_c(&pool, &m[0, 0], h, w, &o[0, 0])
    finally:
        _release(&pool)
    return out.view(bool)


def _thin_corners_nb(img):
    """Removes, in place, the staircase corners of a 0/1 uint8 skeleton; returns it."""
    cdef uint8_t[:, ::1] v = img
    if v.shape[0] > 0 and v.shape[1] > 0:
        _thin_corners_c(&v[0, 0], v.shape[0], v.shape[1])
    return img


def _longest_path_nb(skel):
    """(row, col) int64 (m, 2) of the longest geodesic path through a skeleton (bool or
    uint8); empty when the skeleton is."""
    cdef const uint8_t[:, ::1] s = _u8(skel)
    cdef Py_ssize_t h = s.shape[0], w = s.shape[1], n_o = 0
    cdef int64_t* o = NULL
    cdef Pool pool = _pool()
    try:
        if h > 0 and w > 0:
            with nogil:
                _longest_path_c(&pool, &s[0, 0], h, w, &o, &n_o)
        out = np.empty((n_o, 2), np.int64)
        if n_o > 0:
            memcpy(<void*><size_t>out.ctypes.data, o, 2 * n_o * sizeof(int64_t))
    finally:
        _release(&pool)
    return out


def _dijkstra_nb(index, rr, cc, src):
    """(distances, predecessors) from node ``src`` over the skeleton pixels (rr, cc);
    ``index`` (h + 2, w + 2) int64 maps padded pixels to nodes (-1: none)."""
    cdef const int64_t[:, ::1] ix = index
    cdef const int64_t[::1] r = np.ascontiguousarray(rr, np.int64)
    cdef const int64_t[::1] c = np.ascontiguousarray(cc, np.int64)
    cdef Py_ssize_t n = r.shape[0]
    cdef Pool pool = _pool()
    dist = np.empty(n)
    pred = np.empty(n, np.int64)
    cdef double[::1] dv = dist
    cdef int64_t[::1] pv = pred
    if n == 0:
        return dist, pred
    try:
        _dijkstra_c(&pool, &ix[0, 0], ix.shape[1], &r[0], &c[0], n, src, &dv[0], &pv[0])
    finally:
        _release(&pool)
    return dist, pred


def _mask_path_nb(mask):
    """Steps 1-2 in one call: the silhouette padded by one empty pixel (uint8), the longest
    path of its skeleton ((row, col) int64 in the padded box) and which path pixels are
    junctions of the skeleton (three or more skeleton neighbours, bool)."""
    cdef const uint8_t[:, ::1] m = _u8(mask)
    cdef Py_ssize_t h = m.shape[0], w = m.shape[1], hp = h + 2, wp = w + 2, r, c, i, n_o = 0
    cdef int64_t* path = NULL
    cdef uint8_t* skel
    cdef uint8_t* junc = NULL
    cdef int k, dr, dc
    cdef Pool pool = _pool()
    pad = np.zeros((hp, wp), np.uint8)
    cdef uint8_t[:, ::1] p = pad
    try:
        with nogil:
            for r in range(h):
                for c in range(w):
                    if m[r, c]:
                        p[r + 1, c + 1] = 1
            skel = <uint8_t*>_alloc(&pool, hp * wp)
            _skeletonize_c(&pool, &p[0, 0], hp, wp, skel)
            _longest_path_c(&pool, skel, hp, wp, &path, &n_o)
            junc = <uint8_t*>_alloc(&pool, n_o)
            for i in range(n_o):
                k = 0
                for dr in range(-1, 2):
                    for dc in range(-1, 2):
                        if (dr != 0 or dc != 0) and skel[(path[2 * i] + dr) * wp
                                                         + path[2 * i + 1] + dc]:
                            k += 1
                junc[i] = k >= 3
        path_out = np.empty((n_o, 2), np.int64)
        junction = np.empty(n_o, np.bool_)
        if n_o > 0:
            memcpy(<void*><size_t>path_out.ctypes.data, path, 2 * n_o * sizeof(int64_t))
            memcpy(<void*><size_t>junction.ctypes.data, junc, n_o)
    finally:
        _release(&pool)
    return pad, path_out, junction
