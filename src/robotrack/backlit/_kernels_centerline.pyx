# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Compiled kernels of the centerline's steps 3-5 (:mod:`robotrack.backlit.skeleton`):
resampling, trimming and smoothing of the skeleton path, the sub-pixel ridge, the ends
continued to the silhouette's boundary and the head/tail scores, GIL released.

One frame's centerline is a few hundred small steps (profiles across the body, arc-length
resampling, short polynomial fits); as numpy calls their per-call overhead was ~1.4 ms a
frame. Compiled ahead of time when the package is installed (``setup.py``); the names are
re-exported by :mod:`robotrack.backlit._kernels`. Not a public module.

The arithmetic is that of the plain expressions as written (no fused multiply-adds, see
``setup.py``): Python's ``max``/``min``, ``round`` half to even (``rint``), NumPy's
``median``, ``interp``, ``linspace`` and ``maximum`` as numba implements them, and the
small least-squares fits (``v @ solve(v.T @ v, v.T)``) through the BLAS/LAPACK routines
numba calls for them (SciPy's ``dgemm`` and ``dgesv``, with the same arguments), so the
results are bit for bit those of the numba kernels this module replaced.
"""

import numpy as np

from cpython.pycapsule cimport PyCapsule_GetName, PyCapsule_GetPointer
from libc.math cimport ceil, floor, hypot, isfinite, isnan, rint
from libc.stdint cimport int64_t, uint8_t
from libc.string cimport memcpy, memset

from ._kcommon cimport (
    Pool, _alloc, _amax, _dalloc, _imax, _imin, _max, _mean, _median, _min, _np_maximum,
    _ipow, _pool, _pymod, _release,
)

# --------------------------------------------------------------------------------------
# numpy's interp and linspace, as numba has them

cdef Py_ssize_t _search(double key, const double* arr, Py_ssize_t length,
                        Py_ssize_t guess) noexcept nogil:
    """NumPy's ``binary_search_with_guess`` (of ``np.interp``), as numba has it."""
    cdef Py_ssize_t imin = 0, imax = length, i, imid
    if key > arr[length - 1]:
        return length
    elif key < arr[0]:
        return -1
    if length <= 4:
        i = 1
        while i < length and key >= arr[i]:
            i += 1
        return i - 1
    if guess > length - 3:
        guess = length - 3
    if guess < 1:
        guess = 1
    if key < arr[guess]:
        if key < arr[guess - 1]:
            imax = guess - 1
            if guess > 8 and key >= arr[guess - 8]:
                imin = guess - 8
        else:
            return guess - 1
    else:
        if key < arr[guess + 1]:
            return guess
        elif key < arr[guess + 2]:
            return guess + 1
        else:
            imin = guess + 2
            if guess < length - 8 - 1 and key < arr[guess + 8]:
                imax = guess + 8
    while imin < imax:
        imid = imin + ((imax - imin) >> 1)
        if key >= arr[imid]:
            imin = imid + 1
        else:
            imax = imid
    return imin - 1


cdef int _interp(const double* x, Py_ssize_t nx, const double* xp, const double* fp,
                 Py_ssize_t nxp, double* out) except -1 nogil:
    """``np.interp(x, xp, fp)`` as numba computes it."""
    cdef Py_ssize_t i, j = 0
    cdef double xv, slope, r
    if nxp == 0:
        with gil:
            raise ValueError("array of sample points is empty")
    if nxp == 1:
        for i in range(nx):
            out[i] = fp[0]
        return 0
    for i in range(nx):
        xv = x[i]
        if isnan(xv):
            out[i] = xv
            continue
        j = _search(xv, xp, nxp, j)
        if j == -1:
            out[i] = fp[0]
        elif j == nxp:
            out[i] = fp[nxp - 1]
        elif j == nxp - 1:
            out[i] = fp[j]
        elif xp[j] == xv:
            out[i] = fp[j]
        else:
            slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
            r = slope * (xv - xp[j]) + fp[j]
            if isnan(r):
                r = slope * (xv - xp[j + 1]) + fp[j + 1]
                if isnan(r) and fp[j] == fp[j + 1]:
                    r = fp[j]
            out[i] = r
    return 0


cdef void _linspace(double start, double stop, Py_ssize_t num, double* out) noexcept nogil:
    """``np.linspace(start, stop, num)`` as numba computes it."""
    cdef Py_ssize_t i, div = num - 1
    cdef double step
    if num == 0:
        return
    if div > 0:
        step = (stop - start) / div
        for i in range(num):
            out[i] = start + i * step
    else:
        out[0] = start
    if num > 1:
        out[num - 1] = stop


# --------------------------------------------------------------------------------------
# BLAS / LAPACK: SciPy's dgemm and dgesv (the routines numba calls for `@` and solve)

ctypedef void (*dgemm_t)(char*, char*, int*, int*, int*, double*, double*, int*, double*,
                         int*, double*, double*, int*) noexcept nogil
ctypedef void (*dgesv_t)(int*, int*, double*, int*, int*, double*, int*,
                         int*) noexcept nogil

cdef dgemm_t _dgemm = NULL
cdef dgesv_t _dgesv = NULL


cdef inline int _need_linalg() except -1:
    if _dgemm == NULL or _dgesv == NULL:
        _load_linalg()
    return 0


def _load_linalg():
    """Look up SciPy's ``dgemm`` and ``dgesv`` (imports ``scipy.linalg`` once)."""
    global _dgemm, _dgesv
    from scipy.linalg import cython_blas, cython_lapack

    cap = cython_blas.__pyx_capi__["dgemm"]
    _dgemm = <dgemm_t>PyCapsule_GetPointer(cap, PyCapsule_GetName(cap))
    cap = cython_lapack.__pyx_capi__["dgesv"]
    _dgesv = <dgesv_t>PyCapsule_GetPointer(cap, PyCapsule_GetName(cap))


cdef int _gemm(char ta, char tb, int m, int n, int k, const double* a, int lda,
               const double* b, int ldb, double* c, int ldc) except -1 nogil:
    """``c = op(a) op(b)`` (column-major ``dgemm`` with alpha 1, beta 0)."""
    cdef double one = 1.0, zero = 0.0
    if k == 0:
        memset(c, 0, m * n * sizeof(double))
        return 0
    _dgemm(&ta, &tb, &m, &n, &k, &one, <double*>a, &lda, <double*>b, &ldb, &zero, c, &ldc)
    return 0


cdef int _check_finite(const double* a, Py_ssize_t n) except -1 nogil:
    cdef Py_ssize_t i
    for i in range(n):
        if not isfinite(a[i]):
            with gil:
                raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    return 0


cdef int _gesv(Pool* pool, int n, int nrhs, double* a, double* b) except -1 nogil:
    """Solve ``a x = b`` in place (``a`` (n, n) and ``b`` (n, nrhs) column-major)."""
    cdef int info = 0, lda = n
    cdef int* ipiv = <int*>_alloc(pool, n * <Py_ssize_t>sizeof(int))
    _dgesv(&n, &nrhs, a, &lda, ipiv, b, &lda, &info)
    if info != 0:
        with gil:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
    return 0


# --------------------------------------------------------------------------------------
# images (float32), polylines (m, 2) as (x, y) pairs in C order


cdef struct Img:
    const float* d
    Py_ssize_t h
    Py_ssize_t w


cdef inline double _bil(Img img, double x, double y) noexcept nogil:
    """Bilinear sample of ``img`` at (x=col, y=row), pixel centres at integers; 0 outside
    (as ``cv2.remap`` with INTER_LINEAR and a constant 0 border)."""
    cdef Py_ssize_t h = img.h, w = img.w
    cdef int64_t x0, y0
    cdef double fx, fy, v00 = 0.0, v01 = 0.0, v10 = 0.0, v11 = 0.0
    if not (x > -1.0 and x < w and y > -1.0 and y < h):  # also NaN
        return 0.0
    x0 = <int64_t>floor(x)
    y0 = <int64_t>floor(y)
    fx = x - x0
    fy = y - y0
    if y0 >= 0:
        if x0 >= 0:
            v00 = img.d[y0 * w + x0]
        if x0 + 1 < w:
            v01 = img.d[y0 * w + x0 + 1]
    if y0 + 1 < h:
        if x0 >= 0:
            v10 = img.d[(y0 + 1) * w + x0]
        if x0 + 1 < w:
            v11 = img.d[(y0 + 1) * w + x0 + 1]
    return (v00 * (1.0 - fx) + v01 * fx) * (1.0 - fy) + (v10 * (1.0 - fx) + v11 * fx) * fy


cdef void _bil_pts(Img img, const double* pts, Py_ssize_t n, double dx, double dy,
                   double* out) noexcept nogil:
    """Samples of ``img`` at the points ``pts`` shifted by (dx, dy) pixels."""
    cdef Py_ssize_t i
    for i in range(n):
        out[i] = _bil(img, pts[2 * i] + dx, pts[2 * i + 1] + dy)


cdef void _arc(const double* p, Py_ssize_t m, double* s) noexcept nogil:
    """Arc length at each vertex (``m >= 1``)."""
    cdef Py_ssize_t i
    s[0] = 0.0
    for i in range(1, m):
        s[i] = s[i - 1] + hypot(p[2 * i] - p[2 * i - 2], p[2 * i + 1] - p[2 * i - 1])


cdef int _resample_into(Pool* pool, const double* p, Py_ssize_t m, Py_ssize_t n,
                        double* out) except -1 nogil:
    """``n`` points equidistant in arc length along the polyline ``p`` (ends kept)."""
    cdef double* s = _dalloc(pool, m)
    cdef double total, u, seg, t
    cdef Py_ssize_t j = 0, k
    _arc(p, m, s)
    total = s[m - 1]
    if m == 1 or total <= 0.0:
        for k in range(n):
            out[2 * k] = p[0]
            out[2 * k + 1] = p[1]
        return 0
    for k in range(n):
        u = total * k / (n - 1) if n > 1 else 0.0
        while j < m - 2 and s[j + 1] < u:
            j += 1
        seg = s[j + 1] - s[j]
        t = (u - s[j]) / seg if seg > 1e-9 else 1.0
        t = _min(_max(t, 0.0), 1.0)
        out[2 * k] = p[2 * j] + t * (p[2 * j + 2] - p[2 * j])
        out[2 * k + 1] = p[2 * j + 1] + t * (p[2 * j + 3] - p[2 * j + 1])
    if n > 0:
        out[2 * n - 2] = p[2 * m - 2]
        out[2 * n - 1] = p[2 * m - 1]
    return 0


cdef double* _resample(Pool* pool, const double* p, Py_ssize_t m,
                       Py_ssize_t n) except NULL nogil:
    cdef double* out = _dalloc(pool, 2 * n)
    _resample_into(pool, p, m, n, out)
    return out


cdef int _savgol_hat_c(Pool* pool, int win, int order, double* hat) except -1 nogil:
    """Hat matrix (win, win) of the least-squares polynomial of degree ``order`` over a
    window of ``win`` equally spaced samples (row i: weights giving the fit at sample i):
    ``v @ solve(v.T @ v, v.T)``, by the BLAS/LAPACK calls numba made for it."""
    cdef int q = order + 1, i, k
    cdef double u
    cdef double* v = _dalloc(pool, win * q)
    cdef double* a = _dalloc(pool, q * q)
    cdef double* af = _dalloc(pool, q * q)
    cdef double* bf = _dalloc(pool, win * q)
    for i in range(win):
        u = (i - (win - 1) / 2.0) / ((win - 1) / 2.0)  # scaled to [-1, 1]: conditioning
        for k in range(q):
            v[i * q + k] = _ipow(u, order - k)
    _gemm(c'n', c't', q, q, win, v, q, v, q, a, q)  # a = v.T @ v (C order)
    _check_finite(a, q * q)
    _check_finite(v, win * q)
    for i in range(q):  # Fortran-order copies: a, and v.T (whose F order is v's C order)
        for k in range(q):
            af[i + k * q] = a[i * q + k]
    memcpy(bf, v, win * q * sizeof(double))
    _gesv(pool, q, win, af, bf)  # bf = solve(a, v.T), (q, win) Fortran order
    _gemm(c't', c'n', win, win, q, bf, q, v, q, hat, win)  # hat = v @ bf (C order)
    return 0


cdef int _smooth_c(Pool* pool, const double* p, Py_ssize_t m, int64_t window,
                   double* out) except -1 nogil:
    """Cubic Savitzky-Golay smoothing along a polyline; the half-windows at both ends are
    the window's polynomial fit (as ``scipy.signal.savgol_filter(mode="interp")``)."""
    cdef int64_t lim = m - 1 if _pymod(m - 1, 2) == 1 else m - 2
    cdef int64_t win = _imin(window | 1, lim), h
    cdef double* hat
    cdef Py_ssize_t i, j
    cdef double ax, ay, bx, by
    if win < 5:
        memcpy(out, p, 2 * m * sizeof(double))
        return 0
    hat = _dalloc(pool, win * win)
    _savgol_hat_c(pool, <int>win, 3, hat)
    h = win // 2
    for i in range(h, m - h):
        ax = 0.0
        ay = 0.0
        for j in range(win):
            ax += hat[h * win + j] * p[2 * (i - h + j)]
            ay += hat[h * win + j] * p[2 * (i - h + j) + 1]
        out[2 * i] = ax
        out[2 * i + 1] = ay
    for i in range(h):
        ax = ay = bx = by = 0.0
        for j in range(win):
            ax += hat[i * win + j] * p[2 * j]
            ay += hat[i * win + j] * p[2 * j + 1]
            bx += hat[(win - h + i) * win + j] * p[2 * (m - win + j)]
            by += hat[(win - h + i) * win + j] * p[2 * (m - win + j) + 1]
        out[2 * i] = ax
        out[2 * i + 1] = ay
        out[2 * (m - h + i)] = bx
        out[2 * (m - h + i) + 1] = by
    return 0


cdef void _tangents(const double* p, Py_ssize_t n, double* t) noexcept nogil:
    cdef Py_ssize_t i, a, b
    cdef double tx, ty, norm
    for i in range(n):
        a = i - 1 if i >= 1 else 0
        b = i + 1 if i + 1 < n - 1 else n - 1
        tx = p[2 * b] - p[2 * a]
        ty = p[2 * b + 1] - p[2 * a + 1]
        norm = _max(hypot(tx, ty), 1e-9)
        t[2 * i] = tx / norm
        t[2 * i + 1] = ty / norm


cdef inline double _soft(double v, double contrast) noexcept nogil:
    """Soft silhouette of a darkness value: 0 below 0.3, 1 above 0.7 of the body contrast."""
    return _min(_max((v - 0.3 * contrast) / (0.4 * contrast), 0.0), 1.0)


cdef (double, double, double) _chord(Img dark, double qx, double qy, double nx, double ny,
                                     double half, int64_t n_off,
                                     double contrast) noexcept nogil:
    """Across the body at (qx, qy) along the unit normal (nx, ny), offsets -half..half in
    ``n_off`` steps: (centroid offset of the soft silhouette, its total weight x step,
    maximum darkness). The centroid is the middle of the chord, pixels."""
    cdef double tot = 0.0, acc = 0.0, peak = -1e30, d_off, o, v, w
    cdef int64_t k
    d_off = 2.0 * half / (n_off - 1)
    for k in range(n_off):
        o = -half + k * d_off
        v = _bil(dark, qx + nx * o, qy + ny * o)
        peak = _max(peak, v)
        w = _soft(v, contrast)
        tot += w
        acc += w * o
    return (acc / tot if tot > 0.0 else 0.0), tot * d_off, peak


cdef double* _refine_c(Pool* pool, Img dark, double* pts, Py_ssize_t n, const double* radius,
                       double contrast, int n_iter) except NULL nogil:
    """Move points along their normals to the middle of the soft silhouette's chord."""
    cdef double* halfw = _dalloc(pool, n)
    cdef int64_t* n_off = <int64_t*>_alloc(pool, n * <Py_ssize_t>sizeof(int64_t))
    cdef double* sm
    cdef double* tan
    cdef double* new
    cdef double* new2
    cdef double r, nx, ny, shift, lim
    cdef Py_ssize_t i, j
    cdef int64_t win
    cdef int it
    for i in range(n):  # maximum filter over 11 points ("nearest" edges), 1.3 r + 2
        r = radius[i]
        for j in range(_imax(i - 5, 0), _imin(i + 6, n)):
            r = _max(r, radius[j])
        halfw[i] = 1.3 * r + 2.0
        n_off[i] = (<int64_t>ceil(2.0 * halfw[i] / 1.0)) | 1  # samples 1 px apart at most
    win = _imax(5, (n // 10) | 1)
    for it in range(n_iter):
        if n >= 9:
            sm = _dalloc(pool, 2 * n)
            _smooth_c(pool, pts, n, win, sm)
        else:
            sm = pts
        tan = _dalloc(pool, 2 * n)
        _tangents(sm, n, tan)
        new = _dalloc(pool, 2 * n)
        for i in range(n):
            nx = -tan[2 * i + 1]
            ny = tan[2 * i]
            shift = _chord(dark, pts[2 * i], pts[2 * i + 1], nx, ny, halfw[i], n_off[i],
                           contrast)[0]
            lim = 0.6 * halfw[i]
            shift = _min(_max(shift, -lim), lim)
            new[2 * i] = pts[2 * i] + nx * shift
            new[2 * i + 1] = pts[2 * i + 1] + ny * shift
        if n >= 9:
            new2 = _dalloc(pool, 2 * n)
            _smooth_c(pool, new, n, 5, new2)
            new = new2
        pts = _resample(pool, new, n, n)
    return pts


cdef int _end_tangent_c(Pool* pool, const double* ss, const double* p, Py_ssize_t k, int deg,
                        double* ux, double* uy) except -1 nogil:
    """Unit tangent at s = 0 of the least-squares polynomial of degree ``deg`` through the
    points ``p`` (k, 2) against arc length ``ss`` (k,), the end at 0:
    ``solve(v.T @ v, v.T @ p)`` by the BLAS/LAPACK calls numba made for it."""
    cdef int q = deg + 1, i, j
    cdef double* v = _dalloc(pool, k * q)
    cdef double* a = _dalloc(pool, q * q)
    cdef double* b = _dalloc(pool, q * 2)
    cdef double* af = _dalloc(pool, q * q)
    cdef double* bf = _dalloc(pool, q * 2)
    cdef double cx, cy, norm
    for i in range(k):
        for j in range(q):
            v[i * q + j] = _ipow(ss[i], deg - j)
    _gemm(c'n', c't', q, q, <int>k, v, q, v, q, a, q)  # v.T @ v
    _gemm(c'n', c't', 2, q, <int>k, p, 2, v, q, b, 2)  # v.T @ p
    _check_finite(a, q * q)
    _check_finite(b, q * 2)
    for i in range(q):
        for j in range(q):
            af[i + j * q] = a[i * q + j]
        bf[i] = b[2 * i]
        bf[i + q] = b[2 * i + 1]
    _gesv(pool, q, 2, af, bf)
    cx = bf[deg - 1]
    cy = bf[deg - 1 + q]
    norm = _max(hypot(cx, cy), 1e-9)
    ux[0] = cx / norm
    uy[0] = cy / norm
    return 0


cdef int _march_c(Pool* pool, Img dark, double px, double py, double ux, double uy,
                  double reach, double level, double** out,
                  Py_ssize_t* n_out) except -1 nogil:
    """Points (px, py) + t (ux, uy), t = 0.25, 0.5, ... < reach, up to where the darkness
    falls below half its running maximum (at least ``level``), the last one sub-pixel on
    that crossing. Returns ok (1), or 0 when (px, py) is already outside (no points)."""
    cdef int64_t n_t = _imax(<int64_t>ceil(reach / 0.25), 0), k, j
    cdef double* xs = _dalloc(pool, n_t)
    cdef double* ys = _dalloc(pool, n_t)
    cdef double* vals = _dalloc(pool, n_t)
    cdef double* o
    cdef double plateau = -1e30, t, lev, v0, v1, frac
    for k in range(n_t):
        t = 0.25 * k
        xs[k] = px + t * ux
        ys[k] = py + t * uy
        vals[k] = _bil(dark, xs[k], ys[k])
        plateau = _max(plateau, vals[k])
        if vals[k] < _max(0.5 * plateau, level):
            if k == 0:
                out[0] = NULL
                n_out[0] = 0
                return 0
            lev = _max(0.5 * plateau, level)
            v0 = vals[k - 1]
            v1 = vals[k]
            frac = (v0 - lev) / (v0 - v1) if v0 != v1 else 0.0
            o = _dalloc(pool, 2 * k)
            for j in range(1, k):
                o[2 * j - 2] = xs[j]
                o[2 * j - 1] = ys[j]
            o[2 * k - 2] = xs[k - 1] + frac * (xs[k] - xs[k - 1])
            o[2 * k - 1] = ys[k - 1] + frac * (ys[k] - ys[k - 1])
            out[0] = o
            n_out[0] = k
            return 1
    k = _imax(n_t - 1, 0)
    o = _dalloc(pool, 2 * k)
    for j in range(1, n_t):
        o[2 * j - 2] = xs[j]
        o[2 * j - 1] = ys[j]
    out[0] = o
    n_out[0] = k
    return 1


cdef (double, double, double, double) _steer_c(Img dark, double px, double py, double ux,
                                               double uy, double r_e, double contrast,
                                               double reach) noexcept nogil:
    """Follow the silhouette's mid-line from (px, py), direction (ux, uy), towards the tip
    in steps of half a radius; stops where the chord is narrower than one radius or the
    ridge fainter than half the body contrast. Returns the last point and direction."""
    cdef double step = _max(0.5 * r_e, 0.5), half = 1.6 * r_e + 2.0, walked = 0.0
    cdef double qx, qy, nx, ny, shift, width, peak, vx, vy, norm
    while walked < reach:
        qx = px + step * ux
        qy = py + step * uy
        nx = -uy
        ny = ux
        shift, width, peak = _chord(dark, qx, qy, nx, ny, half, 41, contrast)
        if width < r_e or peak < 0.5 * contrast:
            break
        shift = _min(_max(shift, -0.5 * step), 0.5 * step)
        qx = qx + nx * shift
        qy = qy + ny * shift
        vx = qx - px
        vy = qy - py
        norm = _max(hypot(vx, vy), 1e-9)
        ux = vx / norm
        uy = vy / norm
        px = qx
        py = qy
        walked += step
    return px, py, ux, uy


cdef int _extend_end_c(Pool* pool, Img dark, const double* pts, Py_ssize_t m, double reach,
                       double level, double back, double steer_r, double contrast,
                       double** out, Py_ssize_t* n_out) except -1 nogil:
    """Points continuing ``pts`` beyond its last point to the silhouette's boundary: along
    the mid-line (``steer_r`` > 0: a slender end) then straight on the end's tangent to
    where the darkness falls (see :func:`_march_c`)."""
    cdef double* s = _dalloc(pool, m)
    cdef double* ss
    cdef double* o
    cdef double* full
    cdef double total, scale, ux = 0.0, uy = 0.0, ex, ey, px, py, vx, vy
    cdef Py_ssize_t first = m, i, k, n_o
    cdef int deg, ok
    _arc(pts, m, s)
    total = s[m - 1]
    for i in range(m):
        if s[i] >= total - back:
            first = i
            break
    if m - first < 3:
        first = _imax(m - 3, 0)
    k = m - first
    deg = 2 if k >= 5 else 1
    scale = _max(total - s[first], 1e-9)
    ss = _dalloc(pool, k)
    for i in range(k):
        ss[i] = (s[first + i] - total) / scale
    _end_tangent_c(pool, ss, pts + 2 * first, k, deg, &ux, &uy)
    ex = pts[2 * m - 2]
    ey = pts[2 * m - 1]
    if steer_r > 0.0:
        px, py, vx, vy = _steer_c(dark, ex, ey, ux, uy, steer_r, contrast, 3.0 * steer_r + 2.0)
        ok = _march_c(pool, dark, px, py, vx, vy, reach, level, &o, &n_o)
        if ok:
            full = _dalloc(pool, 2 * (n_o + 1))
            full[0] = ex
            full[1] = ey
            if n_o > 0:
                memcpy(full + 2, o, 2 * n_o * sizeof(double))
            out[0] = full
            n_out[0] = n_o + 1
            return 0
    _march_c(pool, dark, ex, ey, ux, uy, reach, level, out, n_out)
    return 0


cdef void _refine_ends_c(Pool* pool, Img dark, const double* pts, Py_ssize_t n, double r_first,
                         double r_last, double contrast, double* out,
                         double* s) noexcept nogil:
    """Move each extrapolated end sideways onto the middle of the silhouette near its tip
    (profile 0.6 radius inside the tip; points within two radii shifted, tapering);
    ``s``: scratch of ``n``."""
    cdef double total, r_e, tx, ty, ux, uy, norm, nx, ny, shift, width, _p, dist, taper
    cdef Py_ssize_t i
    cdef int end
    memcpy(out, pts, 2 * n * sizeof(double))
    if n < 2:
        return
    _arc(pts, n, s)
    total = s[n - 1]
    for end in range(2):
        r_e = _max(r_last if end == 1 else r_first, 1.0)
        if end == 1:
            tx = pts[2 * n - 2]
            ty = pts[2 * n - 1]
            ux = tx - pts[2 * n - 4]
            uy = ty - pts[2 * n - 3]
        else:
            tx = pts[0]
            ty = pts[1]
            ux = tx - pts[2]
            uy = ty - pts[3]
        norm = _max(hypot(ux, uy), 1e-9)
        ux = ux / norm
        uy = uy / norm
        nx = -uy
        ny = ux
        shift, width, _p = _chord(dark, tx - ux * 0.6 * r_e, ty - uy * 0.6 * r_e, nx, ny,
                                  1.6 * r_e + 2.0, 41, contrast)
        if width <= 0.0:
            continue
        shift = _min(_max(shift, -r_e), r_e)
        for i in range(n):
            dist = total - s[i] if end == 1 else s[i]
            taper = _min(_max(1.0 - dist / (2.0 * r_e), 0.0), 1.0)
            out[2 * i] += taper * nx * shift
            out[2 * i + 1] += taper * ny * shift


# --------------------------------------------------------------------------------------
# the centerline (steps 3-5 of robotrack.backlit.skeleton)


cdef struct Curve:
    double* pts
    double* rad
    Py_ssize_t n


cdef int _trimmed_path(Pool* pool, const int64_t[:, ::1] prc, const uint8_t* junction, Img dt,
                       int64_t r0, int64_t c0, Curve* cv, double* r_med_out) except -1 nogil:
    """The pixel path in ``dark``'s coordinates resampled at ~1 px, its radius, the ends
    trimmed (forks and bends of the thinning) and smoothed. 0 when the path is too short."""
    cdef Py_ssize_t m0 = prc.shape[0], i, m, nj = 0, n_end, a, b
    cdef double* pts0
    cdef double* rad_path
    cdef double* s
    cdef double* js
    cdef double* pts
    cdef double* rad
    cdef double* sm
    cdef double r_med, total, step, r_max, cut, d_end
    cdef int64_t trims[2]
    cdef int j
    if m0 == 0:
        return 0
    pts0 = _dalloc(pool, 2 * m0)
    rad_path = _dalloc(pool, m0)
    s = _dalloc(pool, m0)
    js = _dalloc(pool, m0)
    for i in range(m0):
        pts0[2 * i] = <double>(prc[i, 1] + c0 - 1)
        pts0[2 * i + 1] = <double>(prc[i, 0] + r0 - 1)
        rad_path[i] = dt.d[prc[i, 0] * dt.w + prc[i, 1]]
    r_med = _max(_median(pool, rad_path, m0), 1.0)
    r_med_out[0] = r_med
    _arc(pts0, m0, s)
    total = s[m0 - 1]
    if total < 2.0:
        return 0
    for i in range(m0):
        if junction[i]:
            js[nj] = s[i]
            nj += 1
    # resample the pixel path at ~1 px spacing
    m = _imax(<int64_t>ceil(total) + 1, 8)
    pts = _resample(pool, pts0, m0, m)
    rad = _dalloc(pool, m)
    _linspace(0.0, total, m, rad)
    _interp(rad, m, s, rad_path, m0, rad)
    # trim the ends (forks and bends of the thinning): the largest radius near each end,
    # or back to a junction within three such radii of the end
    step = total / (m - 1)
    n_end = _imax(3, <int64_t>rint(3.0 * r_med / step))
    n_end = _imin(n_end, m)
    for j in range(2):
        r_max = _amax(rad, n_end) if j == 0 else _amax(rad + m - n_end, n_end)
        cut = r_max
        for i in range(nj):
            d_end = js[i] if j == 0 else total - js[i]
            if d_end <= 3.0 * r_max:
                cut = _max(cut, d_end)
        trims[j] = <int64_t>rint(_min(cut, total / 5.0) / step)
    a = trims[0]
    b = m - trims[1]
    if b - a >= 5:
        pts = pts + 2 * a
        rad = rad + a
        m = b - a
    sm = _dalloc(pool, 2 * m)
    _smooth_c(pool, pts, m, <int64_t>rint(4.0 * r_med / step), sm)
    cv.pts = sm
    cv.rad = rad
    cv.n = m
    return 1


cdef int _ridge(Pool* pool, Img dt, Img dark, int64_t r0, int64_t c0, double r_med,
                Curve* cv) except -1 nogil:
    """Sub-pixel ridge of the trimmed path, before extending it; new radii."""
    cdef double* s = _dalloc(pool, cv.n)
    cdef double* pts
    cdef double* rad_st
    cdef double* rad
    cdef double contrast
    cdef Py_ssize_t n_st, i
    _arc(cv.pts, cv.n, s)
    n_st = <Py_ssize_t>(_min(_max(s[cv.n - 1] / _max(2.0, 0.5 * r_med), 12.0), 150.0))
    pts = _resample(pool, cv.pts, cv.n, n_st)
    rad_st = _dalloc(pool, n_st)
    _bil_pts(dt, pts, n_st, 1.0 - c0, 1.0 - r0, rad_st)
    for i in range(n_st):
        rad_st[i] = _np_maximum(rad_st[i], 1.0)
    rad = _dalloc(pool, n_st)
    _bil_pts(dark, pts, n_st, 0.0, 0.0, rad)
    contrast = _median(pool, rad, n_st)
    pts = _refine_c(pool, dark, pts, n_st, rad_st, _max(contrast, 1e-3), 2)
    _bil_pts(dt, pts, n_st, 1.0 - c0, 1.0 - r0, rad)
    for i in range(n_st):
        rad[i] = _np_maximum(rad[i], 1.0)
    cv.pts = pts
    cv.rad = rad
    cv.n = n_st
    return 0


cdef int _extended(Pool* pool, Img dark, Curve* cv, const double* ridge, bint refine,
                   Py_ssize_t k, Py_ssize_t n_points, double* out) except -1 nogil:
    """Both ends continued to the silhouette's boundary (a slender end, a tail, followed
    along its mid-line to the tip; a wide end, the magnet, met by the tangent), the whole
    resampled to ``n_points`` into ``out``."""
    cdef Py_ssize_t n = cv.n, i, nc
    cdef double* pts = cv.pts
    cdef double* rad = cv.rad
    cdef double* seg
    cdef double* curve
    cdef double* parts[2]
    cdef Py_ssize_t n_parts[2]
    cdef double r_body, r_max_all, r_e, level, reach, steer_r
    cdef int end
    r_body = _median(pool, rad, n)
    r_max_all = _amax(rad, n)
    for end in range(2):
        if end == 0:
            seg = _dalloc(pool, 2 * n)
            for i in range(n):
                seg[2 * i] = pts[2 * (n - 1 - i)]
                seg[2 * i + 1] = pts[2 * (n - 1 - i) + 1]
            r_e = _max(_median(pool, rad, k), 1.0)
            level = 0.25 * _median(pool, ridge, k)
        else:
            seg = pts
            r_e = _max(_median(pool, rad + n - k, k), 1.0)
            level = 0.25 * _median(pool, ridge + n - k, k)
        reach = 4.0 * _max(r_e, r_max_all) + 4.0
        steer_r = r_e if (refine and r_e <= 1.1 * r_body) else 0.0
        _extend_end_c(pool, dark, seg, n, reach, level, 3.0 * r_e + 2.0, steer_r,
                      _max(4.0 * level, 1e-3), &parts[end], &n_parts[end])
    nc = n_parts[0] + n + n_parts[1]
    curve = _dalloc(pool, 2 * nc)
    for i in range(n_parts[0]):
        curve[2 * i] = parts[0][2 * (n_parts[0] - 1 - i)]
        curve[2 * i + 1] = parts[0][2 * (n_parts[0] - 1 - i) + 1]
    memcpy(curve + 2 * n_parts[0], pts, 2 * n * sizeof(double))
    if n_parts[1] > 0:
        memcpy(curve + 2 * (n_parts[0] + n), parts[1], 2 * n_parts[1] * sizeof(double))
    _resample_into(pool, curve, nc, n_points, out)
    return 0


cdef int _centerline_c(Pool* pool, const int64_t[:, ::1] prc, const uint8_t* junction, Img dt,
                       Img dark, int64_t r0, int64_t c0, Py_ssize_t n_points, bint refine,
                       double end_fraction, double* out, double* radius,
                       double* res) except -1 nogil:
    """Steps 3-5 into ``out`` (n_points, 2) and ``radius``; ``res``: length, score_first,
    score_last. 1 when done, 0 when the path is too short."""
    cdef Curve cv
    cdef double r_med = 0.0, contrast
    cdef double* ridge
    cdef double* peak
    cdef double* ends
    cdef Py_ssize_t n, k, ke
    if not _trimmed_path(pool, prc, junction, dt, r0, c0, &cv, &r_med):
        return 0
    if refine:
        _ridge(pool, dt, dark, r0, c0, r_med, &cv)
    n = cv.n
    ridge = _dalloc(pool, n)
    _bil_pts(dark, cv.pts, n, 0.0, 0.0, ridge)
    k = _imin(_imax(3, n // 8), n)
    _extended(pool, dark, &cv, ridge, refine, k, n_points, out)
    peak = _dalloc(pool, _imax(n_points, 1))
    if refine:
        contrast = _median(pool, ridge, n)
        ends = _dalloc(pool, 2 * n_points)
        _refine_ends_c(pool, dark, out, n_points, _median(pool, cv.rad, k),
                       _median(pool, cv.rad + n - k, k), _max(contrast, 1e-3), ends, peak)
        memcpy(out, ends, 2 * n_points * sizeof(double))
    _arc(out, n_points, peak)
    res[0] = peak[n_points - 1]
    _bil_pts(dt, out, n_points, 1.0 - c0, 1.0 - r0, radius)
    _bil_pts(dark, out, n_points, 0.0, 0.0, peak)
    ke = _imin(_imax(2, <int64_t>rint(end_fraction * n_points)), n_points)
    res[1] = _mean(radius, ke) * _mean(peak, ke)
    res[2] = _mean(radius + n_points - ke, ke) * _mean(peak + n_points - ke, ke)
    return 1

# --------------------------------------------------------------------------------------
# Python entry points


cdef Img _img(const float[:, ::1] a):
    cdef Img img
    img.d = &a[0, 0] if a.shape[0] > 0 and a.shape[1] > 0 else NULL
    img.h = a.shape[0]
    img.w = a.shape[1]
    return img


cdef object _points(const double* p, Py_ssize_t n):
    """A new (n, 2) float64 array with the points ``p``."""
    out = np.empty((n, 2))
    cdef double[:, ::1] o = out
    if n > 0:
        memcpy(&o[0, 0], p, 2 * n * sizeof(double))
    return out


def _arc_nb(p):
    """Arc length at each vertex of the polyline ``p`` (m, 2)."""
    cdef const double[:, ::1] pv = np.ascontiguousarray(p, np.float64)
    out = np.empty(pv.shape[0])
    cdef double[::1] o = out
    if pv.shape[0] > 0:
        _arc(&pv[0, 0], pv.shape[0], &o[0])
    return out


def _resample_nb(p, n):
    """``n`` points equidistant in arc length along the polyline ``p`` (m, 2) float64
    (ends kept)."""
    cdef const double[:, ::1] pv = p
    cdef Py_ssize_t m = pv.shape[0], nn = n
    cdef Pool pool = _pool()
    if m == 0:
        raise ValueError("resampling an empty polyline")
    if nn < 0:
        raise ValueError("negative number of points")
    out = np.empty((nn, 2))
    cdef double[:, ::1] o = out
    try:
        with nogil:
            _resample_into(&pool, &pv[0, 0], m, nn, &o[0, 0] if nn > 0 else NULL)
    finally:
        _release(&pool)
    return out


def _savgol_hat(win, order):
    """Hat matrix (win, win) of the least-squares polynomial of degree ``order`` over
    ``win`` equally spaced samples."""
    cdef int w = win, q = order
    cdef Pool pool = _pool()
    _need_linalg()
    out = np.empty((w, w))
    cdef double[:, ::1] o = out
    try:
        with nogil:
            _savgol_hat_c(&pool, w, q, &o[0, 0])
    finally:
        _release(&pool)
    return out


def _smooth_nb(p, window):
    """Cubic Savitzky-Golay smoothing along the polyline ``p`` (m, 2) float64 over
    ``window`` samples (made odd, at most the length); ends as
    ``scipy.signal.savgol_filter(mode="interp")``."""
    cdef const double[:, ::1] pv = np.ascontiguousarray(p, np.float64)
    cdef int64_t wn = window
    cdef Pool pool = _pool()
    _need_linalg()
    out = np.empty((pv.shape[0], 2))
    if pv.shape[0] == 0:
        return out
    cdef double[:, ::1] o = out
    try:
        with nogil:
            _smooth_c(&pool, &pv[0, 0], pv.shape[0], wn, &o[0, 0])
    finally:
        _release(&pool)
    return out


def _chord_shift(dark, qx, qy, nx, ny, half, n_off, contrast):
    """(centroid offset, weight x step, peak darkness) of the soft silhouette across the
    body at (qx, qy) along the unit normal (nx, ny); ``dark`` float32."""
    cdef const float[:, ::1] d = dark
    return _chord(_img(d), qx, qy, nx, ny, half, n_off, contrast)


def _bil_points(img, pts, dx, dy):
    """Bilinear samples of the float32 image ``img`` at ``pts`` (n, 2) + (dx, dy)."""
    cdef const float[:, ::1] d = img
    cdef const double[:, ::1] pv = np.ascontiguousarray(pts, np.float64)
    out = np.empty(pv.shape[0])
    cdef double[::1] o = out
    if pv.shape[0] > 0:
        _bil_pts(_img(d), &pv[0, 0], pv.shape[0], dx, dy, &o[0])
    return out


def _refine_nb(dark, pts, radius, contrast, n_iter):
    """``pts`` (n, 2) moved ``n_iter`` times along their normals to the middle of the soft
    silhouette's chord (``radius`` (n,): the body's half-width)."""
    cdef const float[:, ::1] d = dark
    cdef double[:, ::1] pv = np.array(pts, np.float64, order="C")
    cdef const double[::1] rv = np.ascontiguousarray(radius, np.float64)
    cdef Py_ssize_t n = pv.shape[0]
    cdef double c = contrast
    cdef int it = n_iter
    cdef double* res
    cdef Pool pool = _pool()
    cdef Img im = _img(d)
    _need_linalg()
    out = np.empty((n, 2))
    if n == 0:
        return out
    cdef double[:, ::1] o = out
    try:
        with nogil:
            res = _refine_c(&pool, im, &pv[0, 0], n, &rv[0], c, it)
            memcpy(&o[0, 0], res, 2 * n * sizeof(double))
    finally:
        _release(&pool)
    return out


def _end_tangent_nb(ss, p, deg):
    """Unit tangent at s = 0 of the least-squares polynomial of degree ``deg`` through
    ``p`` (k, 2) against ``ss`` (k,)."""
    cdef const double[::1] sv = np.ascontiguousarray(ss, np.float64)
    cdef const double[:, ::1] pv = np.ascontiguousarray(p, np.float64)
    cdef double ux = 0.0, uy = 0.0
    cdef Pool pool = _pool()
    _need_linalg()
    try:
        _end_tangent_c(&pool, &sv[0], &pv[0, 0], sv.shape[0], deg, &ux, &uy)
    finally:
        _release(&pool)
    return ux, uy


def _march_nb(dark, px, py, ux, uy, reach, level):
    """(points, ok) from (px, py) along (ux, uy) to where the darkness falls."""
    cdef const float[:, ::1] d = dark
    cdef double* o
    cdef Py_ssize_t n_o
    cdef int ok
    cdef Pool pool = _pool()
    try:
        ok = _march_c(&pool, _img(d), px, py, ux, uy, reach, level, &o, &n_o)
        out = _points(o, n_o)
    finally:
        _release(&pool)
    return out, bool(ok)


def _extend_end_nb(dark, pts, reach, level, back, steer_r, contrast):
    """Points continuing ``pts`` (m, 2) beyond its last point to the silhouette's
    boundary."""
    cdef const float[:, ::1] d = dark
    cdef const double[:, ::1] pv = np.ascontiguousarray(pts, np.float64)
    cdef double* o
    cdef Py_ssize_t n_o
    cdef Pool pool = _pool()
    _need_linalg()
    try:
        _extend_end_c(&pool, _img(d), &pv[0, 0], pv.shape[0], reach, level, back, steer_r,
                      contrast, &o, &n_o)
        out = _points(o, n_o)
    finally:
        _release(&pool)
    return out


def _refine_ends_nb(dark, pts, r_first, r_last, contrast):
    """``pts`` (n, 2) with each end moved sideways onto the silhouette's middle."""
    cdef const float[:, ::1] d = dark
    cdef const double[:, ::1] pv = np.ascontiguousarray(pts, np.float64)
    cdef Py_ssize_t n = pv.shape[0]
    cdef Pool pool = _pool()
    out = np.empty((n, 2))
    if n == 0:
        return out
    cdef double[:, ::1] o = out
    cdef double* s
    try:
        s = _dalloc(&pool, n)
        _refine_ends_c(&pool, _img(d), &pv[0, 0], n, r_first, r_last, contrast, &o[0, 0], s)
    finally:
        _release(&pool)
    return out


def _centerline_nb(path_rc, junction, dt, dark, r0, c0, n_points, refine, end_fraction):
    """Steps 3-5 of :mod:`robotrack.backlit.skeleton` on a skeleton path.

    ``path_rc`` (m, 2) int64: (row, col) of the longest path in the padded box;
    ``junction`` (m,) bool: path pixels that are skeleton junctions; ``dt`` float32:
    distance transform of the padded silhouette; ``dark`` float32: darkness image;
    (r0, c0): the box's offset in ``dark``. Returns (points (n_points, 2), length, radius
    (n_points,), score_first, score_last, ok), pixels of ``dark``.
    """
    cdef const int64_t[:, ::1] prc = np.ascontiguousarray(path_rc, np.int64)
    cdef const uint8_t[::1] jv = _u8(junction)
    cdef const float[:, ::1] dtv = np.ascontiguousarray(dt, np.float32)
    cdef const float[:, ::1] dv = np.ascontiguousarray(dark, np.float32)
    cdef int64_t rr0 = r0, cc0 = c0
    cdef Py_ssize_t npt = n_points
    cdef bint ref = refine
    cdef double ef = end_fraction
    cdef double res[3]
    cdef int ok = 0
    cdef Pool pool = _pool()
    cdef Img dti = _img(dtv)
    cdef Img dki = _img(dv)
    if npt < 1:
        raise ValueError("n_points must be at least 1")
    if jv.shape[0] < prc.shape[0]:
        raise ValueError("junction: fewer entries than path pixels")
    _need_linalg()
    out = np.empty((npt, 2))
    radius = np.empty(npt)
    cdef double[:, ::1] o = out
    cdef double[::1] rv = radius
    try:
        with nogil:
            ok = _centerline_c(&pool, prc, &jv[0] if jv.shape[0] > 0 else NULL, dti, dki,
                               rr0, cc0, npt, ref, ef, &o[0, 0], &rv[0], res)
    finally:
        _release(&pool)
    if not ok:
        return np.zeros((npt, 2)), 0.0, np.zeros(npt), 0.0, 0.0, False
    return out, res[0], radius, res[1], res[2], True


cdef object _u8(a):
    """A bool or uint8 array as C-contiguous uint8 (bool viewed, no copy)."""
    a = np.ascontiguousarray(a)
    if a.dtype == np.bool_:
        return a.view(np.uint8)
    if a.dtype != np.uint8:
        return (a != 0).view(np.uint8)
    return a
