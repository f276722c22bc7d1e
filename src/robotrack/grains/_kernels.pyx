# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False
# cython: cdivision=True
"""Compiled per-frame kernels of the grain detection (Cython, compiled at install, GIL-free).

Each replaces a chain of whole-frame numpy passes (boolean indexing, fancy indexing of flat
pixel lists, bincounts) or a per-grain loop by one pass over the frame or over each grain's
window. Every loop runs without the GIL (frames are segmented by threads in parallel).
Not a public module: the stage's modules call them.

Types: int32 labels, uint8 masks (numpy bool arrays are read and written through uint8 views),
float32 images, int64 / float64 per-grain arrays, all C-contiguous (as the stage passes
them; the noise estimate's samples and the Otsu histogram's may be strided). The frame's own
grey levels (box means, the noise estimate) come in the frame's dtype (fused types).

Results are bit for bit those of the numba kernels these replaced (docs/stages/
kernels.rst): the arithmetic is that of the plain Python expressions as numba typed
them (a float32 pixel times a Python float is float64, ``float32 * float32`` stays float32),
``//`` and ``%`` only ever see non-negative operands (C division is then Python's),
``int(x)`` truncates, ``math.floor(x)`` is :func:`_floor_i`, ``min`` / ``max`` keep the first
argument unless the second is strictly smaller / larger (Python's rule), ``math.hypot`` is
libm's ``hypot`` as in numba, and numpy's stable argsort of cell keys is a counting sort.
"""

import numpy as np

cimport numpy as cnp
from libc.math cimport INFINITY, hypot, isfinite, sqrt
from libc.stdint cimport int8_t, int16_t, int32_t, int64_t, uint8_t, uint16_t, uint64_t
from libc.stdlib cimport calloc, free, malloc, realloc
from libc.string cimport memcpy

cnp.import_array()

_NO_REGION = np.zeros((0, 0), np.uint8)
_NO_MASK = np.zeros((0, 0), np.bool_)
_NO_RESP = np.zeros((0, 0), np.float32)

# the grey levels of a frame read as they are (other dtypes: as float64, the same sums)
ctypedef fused frame_t:
    uint8_t
    uint16_t
    int16_t
    float
    double

# integer grey levels of up to 16 bits (the noise estimate's histogram of differences)
ctypedef fused grey_t:
    uint8_t
    int8_t
    uint16_t
    int16_t

ctypedef fused real_t:
    float
    double

cdef double _PI = 3.141592653589793  # math.pi


# --------------------------------------------------------------------------- helpers

cdef inline double _dmin(double a, double b) noexcept nogil:
    """Python's ``min(a, b)``: ``b`` only when strictly smaller."""
    return b if b < a else a


cdef inline double _dmax(double a, double b) noexcept nogil:
    """Python's ``max(a, b)``: ``b`` only when strictly larger."""
    return b if b > a else a


cdef inline int64_t _floor_i(double v) noexcept nogil:
    """``math.floor(v)`` (an int) for a finite ``v`` in the int64 range: the truncation, less
    one for a negative non-integer (libm's floor is a call on the baseline x86-64 target)."""
    cdef int64_t t = <int64_t> v
    return t - 1 if t > v else t


cdef inline Py_ssize_t _imin(Py_ssize_t a, Py_ssize_t b) noexcept nogil:
    return b if b < a else a


cdef inline Py_ssize_t _imax(Py_ssize_t a, Py_ssize_t b) noexcept nogil:
    return b if b > a else a


cdef Py_ssize_t _strides(Py_ssize_t n, Py_ssize_t step) except -1:
    """How many of ``range(0, n, step)`` (``step`` >= 1)."""
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    return (n + step - 1) // step if n > 0 else 0


cdef inline void *_data(object a) noexcept:
    """The data of a C-contiguous numpy array (which the caller holds)."""
    return cnp.PyArray_DATA(<cnp.ndarray> a)


def _bool_u8(a):
    """A C-contiguous uint8 view (bool arrays as they are; other dtypes: ``a != 0``)."""
    a = np.ascontiguousarray(a)
    if a.dtype == np.bool_:
        return a.view(np.uint8)
    if a.dtype == np.uint8:
        return a
    return (a != 0).view(np.uint8)


cdef struct Grid:
    int64_t *cx      # each point's cell column and row
    int64_t *cy
    int64_t *order   # the points in cell order (stable)
    int64_t *start   # cell c's run: order[start[c]:start[c + 1]]
    Py_ssize_t ncx   # the grid's size
    Py_ssize_t ncy


cdef tuple _cell_grid(
    const double *xs, const double *ys, Py_ssize_t n, double cell, double x0, double y0,
    Grid *g,
):
    """Points binned into square cells of side ``cell`` from ``(x0, y0)`` (``n >= 1``, at or
    right of / below the origin: truncation is then the floor). The order within a cell is
    the points' own (a counting sort: numpy's stable argsort of the cell keys). Fills ``g``
    and returns the arrays it points into ``(cx, cy, ncx, ncy, order, start)``."""
    cdef Py_ssize_t i, c, k, ncx = 0, ncy = 0
    cx_a, cy_a, order_a = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
    g.cx, g.cy = <int64_t *> _data(cx_a), <int64_t *> _data(cy_a)
    g.order = <int64_t *> _data(order_a)
    with nogil:
        for i in range(n):
            g.cx[i] = <int64_t> ((xs[i] - x0) / cell)
            g.cy[i] = <int64_t> ((ys[i] - y0) / cell)
            if i == 0 or g.cx[i] >= ncx:
                ncx = g.cx[i] + 1
            if i == 0 or g.cy[i] >= ncy:
                ncy = g.cy[i] + 1
    g.ncx, g.ncy = ncx, ncy
    start_a, pos_a = np.zeros(ncx * ncy + 1, np.int64), np.empty(ncx * ncy + 1, np.int64)
    g.start = <int64_t *> _data(start_a)
    cdef int64_t *pos = <int64_t *> _data(pos_a)
    with nogil:
        for i in range(n):
            g.start[g.cy[i] * ncx + g.cx[i] + 1] += 1
        for c in range(ncx * ncy):
            g.start[c + 1] += g.start[c]
        for c in range(ncx * ncy + 1):
            pos[c] = g.start[c]
        for i in range(n):
            k = g.cy[i] * ncx + g.cx[i]
            g.order[pos[k]] = i
            pos[k] += 1
    return cx_a, cy_a, ncx, ncy, order_a, start_a


cdef int _push(int64_t **buf, Py_ssize_t *cap, Py_ssize_t n, int64_t i, int64_t j) noexcept nogil:
    """Append the pair ``(i, j)`` at ``n`` to a growing buffer of pairs; -1 out of memory."""
    cdef int64_t *b
    if n == cap[0]:
        b = <int64_t *> realloc(buf[0], 4 * cap[0] * sizeof(int64_t))
        if b == NULL:
            return -1
        buf[0] = b
        cap[0] *= 2
    buf[0][2 * n] = i
    buf[0][2 * n + 1] = j
    return 0


cdef tuple _near_pairs(const double *xs, const double *ys, Py_ssize_t n, double cell, double reach):
    """Pairs ``(i, j)`` (two int64 arrays), ``i < j``, in the same or adjacent cells of a grid
    ``cell`` wide and at most ``reach`` apart, ordered by ``i``, then cell by cell row by row,
    then ``j``."""
    cdef Grid g
    cdef Py_ssize_t i, j, t, c, gx, gy, k = 0, cap = 256
    cdef double r2 = reach * reach, dx, dy
    cdef int rc = 0
    if n < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    grid = _cell_grid(xs, ys, n, _dmax(cell, 1.0), 0.0, 0.0, &g)
    cdef int64_t *buf = <int64_t *> malloc(2 * cap * sizeof(int64_t))
    if buf == NULL:
        raise MemoryError()
    with nogil:
        for i in range(n):
            for gy in range(_imax(g.cy[i] - 1, 0), _imin(g.cy[i] + 2, g.ncy)):
                for gx in range(_imax(g.cx[i] - 1, 0), _imin(g.cx[i] + 2, g.ncx)):
                    c = gy * g.ncx + gx
                    for t in range(g.start[c], g.start[c + 1]):
                        j = g.order[t]
                        if j <= i:
                            continue
                        dx = xs[i] - xs[j]
                        dy = ys[i] - ys[j]
                        if dx * dx + dy * dy <= r2 and rc == 0:
                            rc = _push(&buf, &cap, k, i, j)
                            k += 1
    if rc < 0:
        free(buf)
        raise MemoryError()
    pairs = np.empty((k, 2), np.int64)
    memcpy(_data(pairs), buf, 2 * k * sizeof(int64_t))
    free(buf)
    return pairs[:, 0].copy(), pairs[:, 1].copy()


cdef object _flat_rows_cols(const int64_t *flat, Py_ssize_t k, Py_ssize_t w):
    """Rows and columns of the first ``k`` flat indices (row length ``w``)."""
    rows = np.empty(k, np.int64)
    cols = np.empty(k, np.int64)
    cdef int64_t[::1] r = rows
    cdef int64_t[::1] c = cols
    cdef Py_ssize_t i
    with nogil:
        for i in range(k):
            r[i] = flat[i] // w
            c[i] = flat[i] - r[i] * w
    return rows, cols


cdef inline double _bilinear(
    const float *img, Py_ssize_t h, Py_ssize_t w, double x, double y,
) noexcept nogil:
    cdef Py_ssize_t x0 = _imin(_imax(_floor_i(x), 0), w - 1)
    cdef Py_ssize_t y0 = _imin(_imax(_floor_i(y), 0), h - 1)
    cdef Py_ssize_t x1 = _imin(x0 + 1, w - 1)
    cdef Py_ssize_t y1 = _imin(y0 + 1, h - 1)
    cdef double fx = x - x0
    cdef double fy = y - y0
    cdef double top = img[y0 * w + x0] * (1.0 - fx) + img[y0 * w + x1] * fx
    cdef double bot = img[y1 * w + x0] * (1.0 - fx) + img[y1 * w + x1] * fx
    return top * (1.0 - fy) + bot * fy


# --------------------------------------------------------------------------- peaks, blobs

def _nb_peaks(
    const float[:, ::1] img, const float[:, ::1] dil, double thr, const uint8_t[:, ::1] region,
    Py_ssize_t y0, Py_ssize_t x0,
):
    """Raster-ordered (rows, cols) of the pixels of ``img`` at or above ``thr`` that equal
    its dilation ``dil`` (local maxima), and are set in ``region`` (a frame-sized mask with
    ``img`` its window at ``(y0, x0)``; an empty mask: everywhere). (Branch-free inner
    loops: every pixel is written, the count advanced only at peaks.)"""
    cdef Py_ssize_t h = img.shape[0], w = img.shape[1], rw = region.shape[1], i, y, x, k = 0
    cdef const float *a = &img[0, 0]
    cdef const float *b = &dil[0, 0]
    cdef const uint8_t *rr
    cdef float v
    flat = np.empty(h * w, np.int64)
    cdef int64_t *out = <int64_t *> _data(flat)
    with nogil:
        if region.shape[0] == 0:
            for i in range(h * w):
                v = a[i]
                out[k] = i
                k += (v >= thr) & (v >= b[i])
        else:
            for y in range(h):
                rr = &region[0, 0] + (y + y0) * rw + x0
                for x in range(w):
                    v = a[y * w + x]
                    out[k] = y * w + x
                    k += (v >= thr) & (v >= b[y * w + x]) & (rr[x] != 0)
    return _flat_rows_cols(out, k, w)


def _nb_bilinear(const float[:, ::1] img, double x, double y):
    """Bilinear sample of ``img`` at column ``x``, row ``y`` (inside the frame)."""
    return _bilinear(&img[0, 0], img.shape[0], img.shape[1], x, y)


def _nb_cell_grid(const double[::1] xs, const double[::1] ys, double cell, double x0, double y0):
    """Points binned into square cells of side ``cell`` (from (x0, y0)): each point's cell
    column and row, the grid's size, the points in cell order (stable), and where each
    cell's run starts in that order (``start[c]:start[c + 1]``)."""
    cdef Grid g
    if xs.shape[0] == 0:
        raise ValueError("no points")
    return _cell_grid(&xs[0], &ys[0], xs.shape[0], cell, x0, y0, &g)


def _nb_near_pairs(const double[::1] xs, const double[::1] ys, double cell, double reach):
    """Pairs ``(i, j)``, ``i < j``, of points (``xs, ys``) in the same or adjacent cells of
    a grid of cells ``cell`` wide and at most ``reach`` apart, ordered by ``i`` (and for
    one ``i`` by cell, row by row)."""
    return _near_pairs(&xs[0], &ys[0], xs.shape[0], cell, reach)


def _nb_merged_children(
    const double[::1] xs, const double[::1] ys, const double[::1] vals,
    const float[:, ::1] dist, double reach,
):
    """Which distance peaks merge into a larger one (see :func:`_merge_peaks`): pairs closer
    than ``reach`` (:func:`_nb_near_pairs`), merged when closer than 0.9 of the larger
    value, or when within the sum of their values plus 2 px and the distance transform
    along the segment between them stays at 0.8 of the smaller value or more."""
    cdef Py_ssize_t n = xs.shape[0], h = dist.shape[0], w = dist.shape[1], p, q, i, j
    cdef double dx, dy, sep, vi, vj, dmax, dmin, saddle, f, v
    cdef bint merge
    child = np.zeros(n, np.bool_)
    cdef uint8_t *ch = <uint8_t *> _data(child)
    cdef const float *d = &dist[0, 0]
    pi_a, pj_a = _near_pairs(&xs[0], &ys[0], n, reach, reach)
    cdef const int64_t *pi = <int64_t *> _data(pi_a)
    cdef const int64_t *pj = <int64_t *> _data(pj_a)
    cdef Py_ssize_t npair = len(pi_a)
    with nogil:
        for p in range(npair):
            i = pi[p]
            j = pj[p]
            dx = xs[i] - xs[j]
            dy = ys[i] - ys[j]
            sep = sqrt(dx * dx + dy * dy)
            vi = vals[i]
            vj = vals[j]
            dmax = _dmax(vi, vj)
            dmin = _dmin(vi, vj)
            merge = sep < 0.9 * dmax
            if not merge and sep < vi + vj + 2.0:
                saddle = INFINITY
                for q in range(1, 8):
                    f = q / 8.0
                    v = _bilinear(d, h, w, xs[i] - dx * f, ys[i] - dy * f)
                    saddle = _dmin(saddle, v)
                merge = saddle >= 0.8 * dmin
            if merge:
                # the smaller peak (the later one of equal peaks) is the child
                if vi < vj or (vi == vj and i > j):
                    ch[i] = 1
                else:
                    ch[j] = 1
    return child


def _nb_suppress(const double[::1] px, const double[::1] py, const double[::1] rr):
    """Sequential greedy suppression (see :func:`_suppress`) over a grid of cells as wide as
    the largest conflict distance."""
    cdef Py_ssize_t n = px.shape[0], i, j, t, c, gx, gy
    cdef double rmax, xmin, ymin
    cdef Grid g
    keep_arr = np.ones(n, np.bool_)
    cdef uint8_t *keep = <uint8_t *> _data(keep_arr)
    if n == 0:
        return keep_arr
    rmax, xmin, ymin = rr[0], px[0], py[0]
    for i in range(1, n):  # (numpy's max and min: no NaN here)
        rmax = _dmax(rmax, rr[i])
        xmin = _dmin(xmin, px[i])
        ymin = _dmin(ymin, py[i])
    # (the order is stable: each cell's blobs strongest first)
    grid = _cell_grid(&px[0], &py[0], n, _dmax(1.6 * rmax, 1.0), xmin, ymin, &g)
    with nogil:
        for j in range(n):
            for gy in range(_imax(g.cy[j] - 1, 0), _imin(g.cy[j] + 2, g.ncy)):
                for gx in range(_imax(g.cx[j] - 1, 0), _imin(g.cx[j] + 2, g.ncx)):
                    c = gy * g.ncx + gx
                    for t in range(g.start[c], g.start[c + 1]):
                        i = g.order[t]
                        if i >= j:
                            break
                        if keep[i]:
                            if hypot(px[j] - px[i], py[j] - py[i]) < 0.8 * (rr[i] + rr[j]):
                                keep[j] = 0
                                break
                    if not keep[j]:
                        break
                if not keep[j]:
                    break
    return keep_arr


def _nb_laplacian_max(
    const float[:, ::1] g, double scale, float[:, ::1] best, uint8_t[:, ::1] idx, Py_ssize_t s,
    bint first, float[:, ::1] resp,
):
    """The scale-normalised response ``scale * laplacian(g)`` (4-neighbour, reflected edges,
    as ``cv2.Laplacian`` with ksize 1) folded into a running maximum ``best`` and the index
    ``idx`` of the scale that gave it (the first scale wins ties); in place. The response
    itself is written to ``resp`` too unless that is empty. (The four neighbours are summed
    in float32, the rest in float64, as numba typed it.)"""
    cdef Py_ssize_t h = g.shape[0], w = g.shape[1], y, x, xa, xb
    cdef bint keep = resp.shape[0] > 0
    cdef const float *gp = &g[0, 0]
    cdef const float *row
    cdef const float *above
    cdef const float *below
    cdef float *bp = &best[0, 0]
    cdef uint8_t *ip = &idx[0, 0]
    cdef float *rp = &resp[0, 0] if keep else NULL
    cdef float nsum
    cdef double r
    cdef uint8_t si = <uint8_t> s
    with nogil:
        for y in range(h):
            row = gp + y * w
            above = gp + (y - 1 if y > 0 else _imin(1, h - 1)) * w
            below = gp + (y + 1 if y < h - 1 else _imax(h - 2, 0)) * w
            for x in range(w):
                xa = x - 1 if x > 0 else _imin(1, w - 1)
                xb = x + 1 if x < w - 1 else _imax(w - 2, 0)
                nsum = above[x] + below[x]
                nsum = nsum + row[xa]
                nsum = nsum + row[xb]
                r = (nsum - 4.0 * row[x]) * scale
                if keep:
                    rp[y * w + x] = <float> r
                if first or r > bp[y * w + x]:
                    bp[y * w + x] = <float> r
                    ip[y * w + x] = si


def _nb_nested_mask(
    const float[:, ::1] resp, const float[:, ::1] rdil, const float[:, ::1] lower,
    const float[:, ::1] upper, double thr, const float[:, ::1] comb, const float[:, ::1] dil,
    const uint8_t[:, ::1] region, uint8_t[:, ::1] out,
):
    """``out`` (uint8, in place) = the pixels of one scale's response ``resp`` that equal
    its dilation ``rdil`` (a local maximum at this scale), at or above ``thr`` and the
    responses ``lower`` and ``upper`` of the scales below and above (a maximum in scale),
    where the maximum over scales ``comb`` is under its dilation ``dil`` (not a peak of its
    own) and ``region`` is set. Arrays of one shape, C-contiguous. (Branch-free.)"""
    cdef Py_ssize_t npx = resp.shape[0] * resp.shape[1], f
    cdef const float *r = &resp[0, 0]
    cdef const float *rd = &rdil[0, 0]
    cdef const float *lo = &lower[0, 0]
    cdef const float *up = &upper[0, 0]
    cdef const float *cb = &comb[0, 0]
    cdef const float *dl = &dil[0, 0]
    cdef const uint8_t *rg = &region[0, 0]
    cdef uint8_t *o = &out[0, 0]
    cdef float v
    with nogil:
        for f in range(npx):
            v = r[f]
            o[f] = ((v >= rd[f]) & (v >= thr) & (v >= up[f]) & (v >= lo[f])
                    & (cb[f] < dl[f]) & (rg[f] != 0))


def _nb_mask_pixels(const uint8_t[:, ::1] mask):
    """Rows and columns of the pixels set in ``mask`` (uint8, C-contiguous, mostly 0)."""
    cdef Py_ssize_t npx = mask.shape[0] * mask.shape[1], f, b, k = 0
    cdef const uint8_t *m = &mask[0, 0]
    cdef uint64_t word
    with nogil:
        for f in range(0, npx - 7, 8):  # (eight pixels at a time: most words are 0)
            memcpy(&word, m + f, 8)
            if word != 0:
                for b in range(f, f + 8):
                    k += m[b] != 0
        for f in range(npx - npx % 8, npx):
            k += m[f] != 0
    flat = np.empty(k, np.int64)
    cdef int64_t *out = <int64_t *> _data(flat)
    k = 0
    with nogil:
        for f in range(0, npx - 7, 8):
            memcpy(&word, m + f, 8)
            if word != 0:
                for b in range(f, f + 8):
                    if m[b] != 0:
                        out[k] = b
                        k += 1
        for f in range(npx - npx % 8, npx):
            if m[f] != 0:
                out[k] = f
                k += 1
    return _flat_rows_cols(out, k, mask.shape[1])


# --------------------------------------------------------------------------- core, texture

def _nb_core(const float[:, ::1] n, const float[:, ::1] dil, double thr, float frac):
    """uint8 mask of the pixels of ``n`` above ``thr`` and at least ``frac`` times ``dil``
    (the local maximum). (Branch-free; ``thr`` is taken to float32 and ``frac * dil`` is a
    float32 product, as numba typed it for the float32 ``frac`` the stage passes.)"""
    cdef Py_ssize_t npx = n.shape[0] * n.shape[1], f
    cdef float t = <float> thr
    cdef const float *a = &n[0, 0]
    cdef const float *b = &dil[0, 0]
    res = np.empty((n.shape[0], n.shape[1]), np.uint8)
    cdef uint8_t *out = <uint8_t *> _data(res)
    with nogil:
        for f in range(npx):
            out[f] = (a[f] > t) & (a[f] >= frac * b[f])
    return res


def _nb_fill_texture(
    uint8_t[:, ::1] core, const float[:, ::1] n, const float[:, ::1] ndil, double t,
    const uint8_t[:, ::1] deep_core, const int64_t[::1] oy4, const int64_t[::1] ox4,
    double depth,
):
    """Fill, in place, the holes of ``core`` (uint8) that :func:`_fill_texture_holes`
    fills: the 4-connected components of the *shallow* pixels (outside the core, at or
    above ``t``) that touch neither the frame's edge nor a deep pixel (outside the core and
    under ``t``: a component beside one is part of a gap to the fluid), whose darkest level
    is at least ``depth`` times the brightest level near their pixels (``ndil``: ``n``
    dilated by the valley test's disc), and with a ``deep_core`` pixel within the offsets
    ``(oy4, ox4)`` of one of their pixels. One flood fill per component (the deep pixels,
    most of the fluid, are never flooded); a fill never changes another component or the
    tests (which read ``n`` and ``deep_core`` only). Returns the number of holes filled."""
    cdef Py_ssize_t h = core.shape[0], w = core.shape[1], npx = h * w, no = oy4.shape[0]
    cdef Py_ssize_t i0, i, j, k, q, o, y, x, yy, xx, e, nb, filled = 0
    cdef Py_ssize_t nbr[4]
    cdef bint ok, thick
    cdef double hole_min, edge_max
    if npx == 0:
        return 0
    cdef uint8_t *c = &core[0, 0]
    cdef const float *v = &n[0, 0]
    cdef const float *vd = &ndil[0, 0]
    cdef const uint8_t *deep = &deep_core[0, 0]
    cdef const int64_t *dy4 = &oy4[0]
    cdef const int64_t *dx4 = &ox4[0]
    cdef uint8_t *seen = <uint8_t *> calloc(npx, sizeof(uint8_t))
    cdef int32_t *comp = <int32_t *> malloc(npx * sizeof(int32_t))
    if seen == NULL or comp == NULL:
        free(seen)
        free(comp)
        raise MemoryError()
    with nogil:
        for i0 in range(npx):
            if c[i0] != 0 or seen[i0] or v[i0] < t:
                continue
            seen[i0] = 1
            comp[0] = <int32_t> i0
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
                # (a neighbour across the frame's left or right edge is the row's other
                # end: only for a pixel at the edge, whose component is rejected anyway)
                nbr[0] = i - w
                nbr[1] = i + w
                nbr[2] = i - 1
                nbr[3] = i + 1
                for e in range(4):
                    nb = nbr[e]
                    if nb < 0 or nb >= npx or c[nb] != 0 or seen[nb]:
                        continue
                    if v[nb] < t:
                        ok = False
                        continue
                    seen[nb] = 1
                    comp[k] = <int32_t> nb
                    k += 1
            if not ok:
                continue
            hole_min = INFINITY
            edge_max = -INFINITY
            for q in range(k):
                hole_min = _dmin(hole_min, v[comp[q]])
                edge_max = _dmax(edge_max, vd[comp[q]])
            if hole_min < depth * edge_max:
                continue
            thick = False
            for q in range(k):
                i = comp[q]
                y = i // w
                x = i - y * w
                for o in range(no):
                    yy = y + dy4[o]
                    xx = x + dx4[o]
                    if 0 <= yy < h and 0 <= xx < w and deep[yy * w + xx]:
                        thick = True
                        break
                if thick:
                    break
            if thick:
                for q in range(k):
                    c[comp[q]] = 1
                filled += 1
        free(seen)
        free(comp)
    return filled


# --------------------------------------------------------------------------- noise, levels

def _nb_pair_diff_histogram(
    const grey_t[:, :] sample, const float[:, :] level, double above, Py_ssize_t axis,
    Py_ssize_t nbins,
):
    """Histogram (``nbins`` bins of 1) of the absolute differences of the integer grey
    levels of neighbours along ``axis`` of ``sample`` where ``level`` (same shape) is over
    ``above`` at both."""
    cdef Py_ssize_t h = sample.shape[0], w = sample.shape[1], y, x
    cdef Py_ssize_t dy = 1 if axis == 0 else 0
    cdef Py_ssize_t dx = 1 - dy
    cdef Py_ssize_t s0 = sample.strides[0], s1 = sample.strides[1]
    cdef Py_ssize_t l0 = level.strides[0], l1 = level.strides[1]
    cdef Py_ssize_t ds = dy * s0 + dx * s1, dl = dy * l0 + dx * l1
    cdef const char *sp = <const char *> &sample[0, 0]
    cdef const char *lp = <const char *> &level[0, 0]
    cdef const char *sa
    cdef const char *la
    cdef int64_t d
    res = np.zeros(nbins, np.int64)
    cdef int64_t *hist = <int64_t *> _data(res)
    with nogil:
        for y in range(h - dy):
            for x in range(w - dx):
                la = lp + y * l0 + x * l1
                if (<const float *> la)[0] > above and (<const float *> (la + dl))[0] > above:
                    sa = sp + y * s0 + x * s1
                    d = <int64_t> (<const grey_t *> sa)[0]
                    d -= <int64_t> (<const grey_t *> (sa + ds))[0]
                    hist[d if d >= 0 else -d] += 1
    return res


def _nb_histogram(const real_t[:, :] img, double lo, double hi, Py_ssize_t bins):
    """Histogram of the finite values of ``img`` clipped to ``[lo, hi]``, ``bins`` equal
    bins (the last one closed, as ``numpy.histogram``)."""
    cdef Py_ssize_t h = img.shape[0], w = img.shape[1], s0 = img.strides[0]
    cdef Py_ssize_t s1 = img.strides[1], y, x, i
    cdef const char *p = <const char *> &img[0, 0]
    cdef double scale = bins / (hi - lo)
    cdef double v
    res = np.zeros(bins, np.int64)
    cdef int64_t *hist = <int64_t *> _data(res)
    with nogil:
        for y in range(h):
            for x in range(w):
                v = (<const real_t *> (p + y * s0 + x * s1))[0]
                if not isfinite(v):
                    continue
                v = _dmin(_dmax(v, lo), hi)
                i = <Py_ssize_t> ((v - lo) * scale)
                hist[_imin(i, bins - 1)] += 1
    return res


def _box_means_t(
    const frame_t[:, ::1] img, const int64_t[::1] xi, const int64_t[::1] yi,
    const double[::1] d,
):
    cdef Py_ssize_t h = img.shape[0], w = img.shape[1], k, oy, ox, yy, xx, half
    cdef const frame_t *p = &img[0, 0]
    cdef double s
    res = np.empty(xi.shape[0], np.float64)
    cdef double[::1] out = res
    with nogil:
        for k in range(xi.shape[0]):
            half = 2 if d[k] >= 5.0 else (1 if d[k] >= 3.0 else 0)
            s = 0.0
            for oy in range(-half, half + 1):
                yy = _imin(_imax(yi[k] + oy, 0), h - 1)
                for ox in range(-half, half + 1):
                    xx = _imin(_imax(xi[k] + ox, 0), w - 1)
                    s += p[yy * w + xx]
            out[k] = s / ((2 * half + 1) * (2 * half + 1))
    return res


_BOX_DTYPES = {np.dtype(t) for t in (np.uint8, np.uint16, np.int16, np.float32, np.float64)}


def _nb_box_means(img, xi, yi, d):
    """Mean of ``img`` over a square at each point (5 px across for ``d >= 5``, 3 px for
    ``d >= 3``, else 1 px), the frame's edge pixels repeated beyond it. (Summed in float64:
    images of other dtypes are read as float64, the same values.)"""
    img = np.ascontiguousarray(img)
    if img.dtype not in _BOX_DTYPES:
        img = img.astype(np.float64)
    return _box_means_t(img, xi, yi, d)


# --------------------------------------------------------------------------- seeds, labels

def _nb_seed_labels(
    const uint8_t[:, ::1] ext, const int64_t[::1] xs, const int64_t[::1] ys,
    const double[::1] rad, const double[::1] reach,
):
    """Nearest-seed-disc labels (int32, 0 none) of the extent pixels: pixel ``p`` goes to the
    seed ``k`` (label ``k + 1``) whose disc (centre ``xs[k], ys[k]``, radius ``rad[k]``) has
    the nearest edge, among the seeds whose edge is within ``reach[k]`` of ``p``. Exact
    Euclidean distances, one window per seed. (The nearest distance so far is kept in
    float32 and compared with the float64 one, as numba typed it.)"""
    cdef Py_ssize_t h = ext.shape[0], w = ext.shape[1], k, y, x, m, span
    cdef int64_t cx, cy, dy, dx, d2
    cdef double rk, lim, lim2, rk2, rem, e
    cdef const uint8_t *ep = &ext[0, 0]
    res = np.zeros((h, w), np.int32)
    best_arr = np.full((h, w), np.inf, np.float32)
    cdef int32_t *lab = <int32_t *> _data(res)
    cdef float *best = <float *> _data(best_arr)
    with nogil:
        for k in range(xs.shape[0]):
            cx = xs[k]
            cy = ys[k]
            rk = rad[k]
            lim = rk + reach[k]
            m = <Py_ssize_t> lim + 1
            lim2 = lim * lim
            rk2 = rk * rk
            for y in range(_imax(cy - m, 0), _imin(cy + m + 1, h)):
                dy = y - cy
                rem = lim2 - dy * dy
                if rem < 0.0:
                    continue
                span = <Py_ssize_t> sqrt(rem)  # (the window's row: the pixels within lim)
                for x in range(_imax(cx - span, 0), _imin(cx + span + 1, w)):
                    if ep[y * w + x] == 0:
                        continue
                    dx = x - cx
                    d2 = dx * dx + dy * dy
                    e = 0.0 if d2 <= rk2 else sqrt(<double> d2) - rk
                    if e < best[y * w + x]:
                        best[y * w + x] = <float> e
                        lab[y * w + x] = <int32_t> (k + 1)
    return res


def _nb_label_extent(
    const int32_t[:, ::1] lab, const uint8_t[:, ::1] mask, const double[::1] kx,
    const double[::1] ky,
):
    """Per label (0..len(kx); 0: unlabelled), the pixels where ``mask`` (uint8, 0 or 1) is
    set, and the largest distance (pixels) from the label's marker (``kx``, ``ky``; labels
    1..len(kx)) to one of them (0 without any)."""
    cdef Py_ssize_t h = lab.shape[0], w = lab.shape[1], y, x, nk = kx.shape[0] + 1
    cdef int32_t k
    cdef double dx, dy
    cdef const int32_t *lp = &lab[0, 0]
    cdef const uint8_t *mp = &mask[0, 0]
    cdef const double *px = &kx[0]
    cdef const double *py = &ky[0]
    cnt_arr = np.zeros(nk, np.int64)
    d2_arr = np.zeros(nk)
    cdef int64_t *cnt = <int64_t *> _data(cnt_arr)
    cdef double *d2 = <double *> _data(d2_arr)
    with nogil:
        for y in range(h):
            for x in range(w):
                k = lp[y * w + x]
                if mp[y * w + x]:
                    cnt[k] += 1
                    if k > 0:
                        dx = x - px[k - 1]
                        dy = y - py[k - 1]
                        d2[k] = _dmax(d2[k], dx * dx + dy * dy)
        for x in range(nk):
            d2[x] = sqrt(d2[x])
    return cnt_arr, d2_arr


def _nb_fused_region(const int32_t[:, ::1] lab, const uint8_t[:, ::1] core, fused_lut):
    """The pixels of the regions flagged in ``fused_lut`` and the core pixels no label
    reaches (uint8 mask), with their bounding box ``(y0, y1, x0, x1)`` (end exclusive;
    empty: y0 >= y1)."""
    lut_arr = _bool_u8(fused_lut)
    cdef const uint8_t *lut = <const uint8_t *> _data(lut_arr)
    cdef Py_ssize_t h = lab.shape[0], w = lab.shape[1], y, x, xa, xb
    cdef Py_ssize_t y0 = h, y1 = 0, x0 = w, x1 = 0
    cdef const int32_t *lp = &lab[0, 0]
    cdef const uint8_t *cp = &core[0, 0]
    cdef int32_t lv
    cdef uint8_t o, row
    res = np.zeros((h, w), np.uint8)
    cdef uint8_t *out = <uint8_t *> _data(res)
    with nogil:
        for y in range(h):
            row = 0
            for x in range(w):
                lv = lp[y * w + x]
                o = lut[lv] | ((lv == 0) & (cp[y * w + x] != 0))
                out[y * w + x] = o
                row |= o
            if row:
                y0 = _imin(y0, y)
                y1 = y + 1
                xa = 0
                while out[y * w + xa] == 0:
                    xa += 1
                xb = w - 1
                while out[y * w + xb] == 0:
                    xb -= 1
                x0 = _imin(x0, xa)
                x1 = _imax(x1, xb + 1)
    return res, np.array([y0, y1, x0, x1], np.int64)


def _nb_relabel_split(
    int32_t[:, ::1] lab, split, const int64_t[::1] start, const int64_t[::1] order,
    const double[::1] bx, const double[::1] by, const double[::1] brad,
    const double[::1] breach, int64_t first,
):
    """Replace the markers of the ``split`` regions by their blobs, in place: a split
    region's pixel goes to the nearest seed disc among the region's own blobs
    (``order[start[L]:start[L + 1]]``), within that blob's reach (label ``first + j`` for
    blob ``j``; 0 beyond); other pixels keep their labels."""
    split_arr = _bool_u8(split)
    cdef const uint8_t *sp = <const uint8_t *> _data(split_arr)
    cdef Py_ssize_t h = lab.shape[0], w = lab.shape[1], y, x, t, j, bj
    cdef int32_t *lp = &lab[0, 0]
    cdef int32_t lv
    cdef double bd, dx, dy, d
    with nogil:
        for y in range(h):
            for x in range(w):
                lv = lp[y * w + x]
                if not sp[lv]:
                    continue
                bd = INFINITY
                bj = -1
                for t in range(start[lv], start[lv + 1]):
                    j = order[t]
                    dx = x - bx[j]
                    dy = y - by[j]
                    d = sqrt(dx * dx + dy * dy) - brad[j]
                    if d < 0.0:
                        d = 0.0
                    if d < bd:
                        bd = d
                        bj = j
                lp[y * w + x] = <int32_t> (first + bj) if bj >= 0 and bd <= breach[bj] else 0


def _nb_assign_free(
    int32_t[:, ::1] lab, const uint8_t[:, ::1] ext, const int64_t[::1] xs,
    const int64_t[::1] ys, const double[::1] rad, int64_t first,
):
    """Give the unlabelled extent pixels within ``rad[k]`` (+ 0.4 px) of seed ``k`` to it
    (label ``first + k``; in place; a later seed takes pixels an earlier new seed took)."""
    cdef Py_ssize_t h = lab.shape[0], w = lab.shape[1], k, y, x, m
    cdef int64_t key, dy, dx
    cdef double r
    cdef int32_t *lp = &lab[0, 0]
    cdef const uint8_t *ep = &ext[0, 0]
    with nogil:
        for k in range(xs.shape[0]):
            r = rad[k] + 0.4
            key = _floor_i(r * r)
            m = <Py_ssize_t> sqrt(<double> key)
            for y in range(_imax(ys[k] - m, 0), _imin(ys[k] + m + 1, h)):
                dy = y - ys[k]
                for x in range(_imax(xs[k] - m, 0), _imin(xs[k] + m + 1, w)):
                    dx = x - xs[k]
                    if dx * dx + dy * dy > key or not ep[y * w + x]:
                        continue
                    if lp[y * w + x] == 0 or lp[y * w + x] >= first:
                        lp[y * w + x] = <int32_t> (first + k)


# --------------------------------------------------------------------------- per-grain sums

def _nb_half_sums(
    const int32_t[:, ::1] lab, const float[:, ::1] n, const float[::1] half_level,
    Py_ssize_t nl1,
):
    """Per label: pixels at or above its half level (``half_level[0]`` must be infinite:
    unlabelled pixels never count), and their column and row sums; the label image of those
    pixels (0 elsewhere)."""
    cdef Py_ssize_t h = lab.shape[0], w = lab.shape[1], y, x
    cdef const int32_t *lp = &lab[0, 0]
    cdef const float *v = &n[0, 0]
    cdef const float *hv = &half_level[0]
    cdef int32_t lv
    cdef bint ok
    area_arr = np.zeros(nl1)
    sx_arr = np.zeros(nl1)
    sy_arr = np.zeros(nl1)
    hl_arr = np.empty((h, w), np.int32)
    cdef double *area = <double *> _data(area_arr)
    cdef double *sx = <double *> _data(sx_arr)
    cdef double *sy = <double *> _data(sy_arr)
    cdef int32_t *hl = <int32_t *> _data(hl_arr)
    with nogil:
        for y in range(h):
            for x in range(w):
                lv = lp[y * w + x]
                ok = v[y * w + x] >= hv[lv]
                hl[y * w + x] = lv if ok else 0
                area[lv] += ok
                sx[lv] += x if ok else 0
                sy[lv] += y if ok else 0
        if nl1 > 0:
            area[0] = sx[0] = sy[0] = 0.0
    return area_arr, sx_arr, sy_arr, hl_arr


def _nb_quartile_areas(
    const int32_t[:, ::1] lab, const float[:, ::1] n, const float[::1] half_level,
    Py_ssize_t nl1, Py_ssize_t step,
):
    """Per label, its pixels at or above half and at or above 1.5 times its half level (a
    quarter and three quarters of its level), counted on every ``step``-th row and scaled
    by ``step`` (an estimate: the edge widths they give are pooled over the grains). (The
    levels ``0.5 * hv`` and ``1.5 * hv`` in float64, as numba typed them.)"""
    cdef Py_ssize_t h = lab.shape[0], w = lab.shape[1], y, x, yy, nrow = _strides(h, step)
    cdef const int32_t *lp = &lab[0, 0]
    cdef const float *nv = &n[0, 0]
    cdef const float *hp = &half_level[0]
    cdef int32_t lv
    cdef float v, hv
    a25_arr = np.zeros(nl1)
    a75_arr = np.zeros(nl1)
    cdef double *a25 = <double *> _data(a25_arr)
    cdef double *a75 = <double *> _data(a75_arr)
    with nogil:
        for yy in range(nrow):
            y = yy * step
            for x in range(w):
                lv = lp[y * w + x]
                if lv == 0:  # (label 0's counts are set to 0 below)
                    continue
                v = nv[y * w + x]
                hv = hp[lv]
                a25[lv] += v >= 0.5 * hv
                a75[lv] += v >= 1.5 * hv
        if nl1 > 0:
            a25[0] = a75[0] = 0.0
    return a25_arr * step, a75_arr * step


def _nb_lut_mask(const int32_t[:, ::1] lab, lut):
    """``lut[lab]`` for a boolean look-up table (a boolean image)."""
    lut_arr = _bool_u8(lut)
    cdef const uint8_t *lt = <const uint8_t *> _data(lut_arr)
    cdef Py_ssize_t npx = lab.shape[0] * lab.shape[1], f
    cdef const int32_t *lp = &lab[0, 0]
    res = np.empty((lab.shape[0], lab.shape[1]), np.bool_)
    cdef uint8_t *out = <uint8_t *> _data(res)
    with nogil:
        for f in range(npx):
            out[f] = lt[lp[f]]
    return res


def _nb_relabel(int32_t[:, ::1] lab, const int32_t[::1] lut):
    """``lab = lut[lab]`` in place (int32 labels)."""
    cdef Py_ssize_t npx = lab.shape[0] * lab.shape[1], f
    cdef int32_t *lp = &lab[0, 0]
    cdef const int32_t *lt = &lut[0]
    with nogil:
        for f in range(npx):
            lp[f] = lt[lp[f]]


# --------------------------------------------------------------------------- pieces of grains

def _nb_piece_pairs(
    const double[::1] xs, const double[::1] ys, const double[::1] area, double cell,
    double a_min, double j_max,
):
    """Pairs ``(i, j)``, ``i < j``, of regions (centroids ``xs, ys``, pixel counts
    ``area``) that could be pieces of one disc: together at least ``a_min`` pixels, and the
    least normalised polar moment their union can have (each a disc, their centroids as they
    are: ``(Ai**2 + Aj**2 + 2 pi Ai Aj d**2 / A) / A**2``, exact for two discs) at most
    ``j_max``. Among the pairs in adjacent cells of a grid ``cell`` wide (the largest
    grain's radius: farther pairs cannot be)."""
    cdef Py_ssize_t q, k = 0
    cdef int64_t i, j
    cdef double ai, aj, au, dx, dy, jl
    pi_a, pj_a = _near_pairs(&xs[0], &ys[0], xs.shape[0], cell, INFINITY)
    cdef int64_t *pi = <int64_t *> _data(pi_a)
    cdef int64_t *pj = <int64_t *> _data(pj_a)
    cdef Py_ssize_t npair = len(pi_a)
    with nogil:
        for q in range(npair):
            i = pi[q]
            j = pj[q]
            ai = area[i]
            aj = area[j]
            au = ai + aj
            if au < a_min:
                continue
            dx = xs[i] - xs[j]
            dy = ys[i] - ys[j]
            jl = ai * ai + aj * aj + 2.0 * _PI * ai * aj * (dx * dx + dy * dy) / au
            if jl <= j_max * au * au:  # (kept pairs moved to the front, in order)
                pi[k] = i
                pj[k] = j
                k += 1
    return pi_a[:k].copy(), pj_a[:k].copy()


def _nb_lut_moments(const int32_t[:, ::1] hl, const int64_t[::1] lut, Py_ssize_t m):
    """The sum of ``x**2 + y**2`` over the pixels of each label ``L`` of ``hl`` with
    ``lut[L] >= 0`` (at index ``lut[L]`` of ``m`` sums)."""
    cdef Py_ssize_t h = hl.shape[0], w = hl.shape[1], y, x
    cdef const int32_t *lp = &hl[0, 0]
    cdef const int64_t *lt = &lut[0]
    cdef int64_t k, yy
    res = np.zeros(m)
    cdef double *s2 = <double *> _data(res)
    with nogil:
        for y in range(h):
            yy = y * y
            for x in range(w):
                k = lt[lp[y * w + x]]
                if k >= 0:
                    s2[k] += x * x + yy
    return res


def _nb_grow_pieces(
    const double[::1] a, const double[::1] x, const double[::1] y, const double[::1] s2,
    const double[::1] jm, const int64_t[::1] start, const int64_t[::1] nbr,
    Py_ssize_t max_members, double a_min, double a_max, double j_max,
):
    """Groups of regions that are one disc's pieces (see :func:`_merge_pieces`): from each
    region, neighbours (``nbr[start[i]:start[i + 1]]``) are added one at a time, each time
    the one that makes the union roundest, up to ``max_members`` or ``a_max`` pixels; the
    group is the longest run from the start whose union is rounder than each of its members
    and than ``j_max`` and has ``a_min`` pixels or more (two members at least; small
    fragments of the grain are taken in while the union stays that round). Returns each
    group's moment and its members (rows of ``max_members``, -1 padded)."""
    cdef Py_ssize_t m = a.shape[0], s, cnt, q, t, r, best_n
    cdef int64_t i, c, bc
    cdef double ta, tx, ty, t2, jmin, best_j, bj, ua, ux, uy, uj
    cdef bint dup
    gj_arr = np.full(m, np.inf)
    gm_arr = np.full((m, max_members), -1, np.int64)
    cdef double[::1] gj = gj_arr
    cdef int64_t[:, ::1] gm = gm_arr
    cdef int64_t *mem = <int64_t *> malloc(_imax(max_members, 1) * sizeof(int64_t))
    if mem == NULL:
        raise MemoryError()
    with nogil:
        for s in range(m):
            mem[0] = s
            cnt = 1
            ta = a[s]
            tx = x[s]
            ty = y[s]
            t2 = s2[s]
            jmin = jm[s]
            best_j = INFINITY
            best_n = 0
            while cnt < max_members:
                bc = -1
                bj = INFINITY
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
                        uj = (2.0 * _PI * (t2 + s2[c] - (ux * ux + uy * uy) / ua + ua / 6.0)
                              / (ua * ua))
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
                jmin = _dmin(jmin, jm[bc])
                # (the most members whose union is a disc rounder than each of them)
                if bj <= j_max and bj < jmin and ta >= a_min:
                    best_j = bj
                    best_n = cnt
            if best_n < 2:
                continue
            gj[s] = best_j
            for q in range(best_n):
                gm[s, q] = mem[q]
        free(mem)
    return gj_arr, gm_arr


# --------------------------------------------------------------------------- the phi map

def _nb_map_bins(
    grain_mask, robot_mask, Py_ssize_t step, double ppm, double ox, double oy, double c,
    double s, double x0, double y0, double cell, Py_ssize_t nx, Py_ssize_t ny,
):
    """Pixels (every ``step``-th in each direction) of the medium (not in ``robot_mask``; an
    empty mask: none) and of grains in each cell of a grid (``nx`` by ``ny`` cells of
    ``cell`` mm from ``(x0, y0)``) in a frame rotated by ``(c, s) = (cos, sin)`` about the
    origin ``(ox, oy)`` mm."""
    gm_arr, rm_arr = _bool_u8(grain_mask), _bool_u8(robot_mask)
    cdef Py_ssize_t h = gm_arr.shape[0], w = gm_arr.shape[1], y, x, yy, xx, k
    cdef Py_ssize_t nrow = _strides(h, step), ncol = _strides(w, step)
    cdef const uint8_t *gm = <const uint8_t *> _data(gm_arr)
    cdef const uint8_t *rm = <const uint8_t *> _data(rm_arr)
    cdef bint has_robot = rm_arr.shape[0] > 0
    cdef int64_t iu, iv
    cdef double dx, dy
    area_arr = np.zeros(nx * ny)
    gpx_arr = np.zeros(nx * ny)
    cdef double *area = <double *> _data(area_arr)
    cdef double *gpx = <double *> _data(gpx_arr)
    with nogil:
        for yy in range(nrow):
            y = yy * step
            dy = y / ppm - oy
            for xx in range(ncol):
                x = xx * step
                if has_robot and rm[y * w + x]:
                    continue
                dx = x / ppm - ox
                iu = _floor_i((dx * c + dy * s - x0) / cell)
                if iu < 0 or iu >= nx:  # (iv only where iu is in the grid)
                    continue
                iv = _floor_i((-dx * s + dy * c - y0) / cell)
                if iv < 0 or iv >= ny:
                    continue
                k = iv * nx + iu
                area[k] += 1.0
                if gm[y * w + x]:
                    gpx[k] += 1.0
    return area_arr, gpx_arr


def _nb_map_cells(
    shape, Py_ssize_t step, double ppm, double x0, double y0, double cell, Py_ssize_t nx,
    Py_ssize_t ny,
):
    """The cell (``iv * nx + iu``; -1 outside the grid) of every ``step``-th pixel in each
    direction for a grid in image coordinates (the bins :func:`_nb_map_bins` gives them with
    no rotation and the origin at 0: the same arithmetic)."""
    cdef Py_ssize_t h = shape[0], w = shape[1], yy, xx, j = 0
    cdef Py_ssize_t nrow = _strides(h, step), ncol = _strides(w, step)
    cdef int64_t iu, iv
    cdef double dx, dy
    res = np.full(nrow * ncol, -1, np.int64)
    cdef int64_t *out = <int64_t *> _data(res)
    with nogil:
        for yy in range(nrow):
            dy = (yy * step) / ppm
            for xx in range(ncol):
                dx = (xx * step) / ppm
                iu = _floor_i((dx - x0) / cell)
                iv = _floor_i((dy - y0) / cell)
                if 0 <= iu < nx and 0 <= iv < ny:
                    out[j] = iv * nx + iu
                j += 1
    return res


def _nb_count_cells(grain_mask, Py_ssize_t step, const int64_t[::1] cells, Py_ssize_t size):
    """Grain pixels (every ``step``-th in each direction) per cell of ``cells``."""
    gm_arr = _bool_u8(grain_mask)
    cdef Py_ssize_t h = gm_arr.shape[0], w = gm_arr.shape[1], yy, xx, j = 0
    cdef Py_ssize_t nrow = _strides(h, step), ncol = _strides(w, step)
    cdef const uint8_t *gm = <const uint8_t *> _data(gm_arr)
    cdef const int64_t *cp = &cells[0]
    cdef int64_t k
    res = np.zeros(size)
    cdef double *gpx = <double *> _data(res)
    with nogil:
        for yy in range(nrow):
            for xx in range(ncol):
                k = cp[j]
                if k >= 0 and gm[yy * step * w + xx * step]:
                    gpx[k] += 1.0
                j += 1
    return res
