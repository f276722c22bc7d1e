# Shared inline helpers of the back-lit stage's Cython kernels (cimported by the
# ``_kernels*.pyx`` modules of this package; only inline functions and structs, so there is
# no module of its own): a pool of scratch buffers freed at the end of a kernel call, and
# Python's, NumPy's and numba's scalar semantics (max/min, integer power, median and
# partition) that the kernels reproduce exactly.

from libc.math cimport NAN, isnan
from libc.stdint cimport int64_t
from libc.stdlib cimport free, malloc, realloc
from libc.string cimport memcpy

# --------------------------------------------------------------------------------------
# scratch memory: every buffer of one kernel call comes from a pool freed at its end


cdef struct Pool:
    void** ptr
    Py_ssize_t n
    Py_ssize_t cap


cdef inline void* _alloc(Pool* pool, Py_ssize_t nbytes) except NULL nogil:
    cdef void* p
    cdef void** grown
    if pool.n == pool.cap:
        grown = <void**>realloc(pool.ptr, (2 * pool.cap + 16) * sizeof(void*))
        if grown == NULL:
            with gil:
                raise MemoryError()
        pool.ptr = grown
        pool.cap = 2 * pool.cap + 16
    p = malloc(nbytes if nbytes > 0 else 1)
    if p == NULL:
        with gil:
            raise MemoryError()
    pool.ptr[pool.n] = p
    pool.n += 1
    return p


cdef inline double* _dalloc(Pool* pool, Py_ssize_t n) except NULL nogil:
    return <double*>_alloc(pool, n * <Py_ssize_t>sizeof(double))


cdef inline Pool _pool() noexcept nogil:
    cdef Pool pool
    pool.ptr = NULL
    pool.n = 0
    pool.cap = 0
    return pool


cdef inline void _release(Pool* pool) noexcept nogil:
    cdef Py_ssize_t i
    for i in range(pool.n):
        free(pool.ptr[i])
    free(pool.ptr)
    pool.ptr = NULL
    pool.n = 0
    pool.cap = 0


# --------------------------------------------------------------------------------------
# Python's and numba's scalar semantics


cdef inline double _max(double a, double b) noexcept nogil:
    """Python's ``max(a, b)``: ``b`` only when ``b > a``."""
    return b if b > a else a


cdef inline double _min(double a, double b) noexcept nogil:
    """Python's ``min(a, b)``: ``b`` only when ``b < a``."""
    return b if b < a else a


cdef inline int64_t _imax(int64_t a, int64_t b) noexcept nogil:
    return b if b > a else a


cdef inline int64_t _imin(int64_t a, int64_t b) noexcept nogil:
    return b if b < a else a


cdef inline double _np_maximum(double a, double b) noexcept nogil:
    """``np.maximum(a, b)`` (a NaN wins)."""
    if isnan(a) or isnan(b):
        return a if isnan(a) else b
    return a if a >= b else b


cdef inline double _ipow(double a, int64_t b) noexcept nogil:
    """``a ** b`` for an integer ``b >= 0`` by repeated squaring (numba's integer power)."""
    cdef double r = 1.0
    while b != 0:
        if b & 1:
            r *= a
        b >>= 1
        a *= a
    return r


cdef inline int64_t _pymod(int64_t a, int64_t b) noexcept nogil:
    """Python's ``a % b`` for ``b > 0``."""
    cdef int64_t r = a % b
    return r + b if r < 0 else r


cdef inline double _amax(const double* a, Py_ssize_t n) noexcept nogil:
    """``a.max()`` as numba computes it (the first NaN is returned); ``n >= 1``."""
    cdef double best = a[0], v
    cdef Py_ssize_t i
    if isnan(best):
        return best
    for i in range(1, n):
        v = a[i]
        if isnan(v):
            return v
        if v > best:
            best = v
    return best


cdef inline double _mean(const double* a, Py_ssize_t n) noexcept nogil:
    """``a.mean()`` as numba computes it: the sum in order, over the count."""
    cdef double c = 0.0
    cdef Py_ssize_t i
    if n == 0:
        return NAN
    for i in range(n):
        c += a[i]
    return c / n


# numba's np.median / np.partition: quickselect with a median-of-three pivot
cdef inline bint _lt_nan(double a, double b) noexcept nogil:
    """NaN sorts last (``np.partition``)."""
    if isnan(a):
        return False
    if isnan(b):
        return True
    return a < b


cdef inline Py_ssize_t _partition(double* A, Py_ssize_t low, Py_ssize_t high,
                           bint nan_last) noexcept nogil:
    cdef Py_ssize_t mid = (low + high) >> 1, i, j
    cdef double pivot, t
    if (_lt_nan(A[mid], A[low]) if nan_last else A[mid] < A[low]):
        t = A[low]; A[low] = A[mid]; A[mid] = t
    if (_lt_nan(A[high], A[mid]) if nan_last else A[high] < A[mid]):
        t = A[high]; A[high] = A[mid]; A[mid] = t
    if (_lt_nan(A[mid], A[low]) if nan_last else A[mid] < A[low]):
        t = A[low]; A[low] = A[mid]; A[mid] = t
    pivot = A[mid]
    t = A[high]; A[high] = A[mid]; A[mid] = t
    i = low
    j = high - 1
    while True:
        while i < high and (_lt_nan(A[i], pivot) if nan_last else A[i] < pivot):
            i += 1
        while j >= low and (_lt_nan(pivot, A[j]) if nan_last else pivot < A[j]):
            j -= 1
        if i >= j:
            break
        t = A[i]; A[i] = A[j]; A[j] = t
        i += 1
        j -= 1
    t = A[i]; A[i] = A[high]; A[high] = t
    return i


cdef inline double _select(double* a, Py_ssize_t k, Py_ssize_t low, Py_ssize_t high,
                    bint nan_last) noexcept nogil:
    """The k-th smallest of ``a[low:high + 1]`` (``a`` reordered)."""
    cdef Py_ssize_t i = _partition(a, low, high, nan_last)
    while i != k:
        if i < k:
            low = i + 1
        else:
            high = i - 1
        i = _partition(a, low, high, nan_last)
    return a[k]


cdef inline double _median(Pool* pool, const double* x, Py_ssize_t n) except? -1.0 nogil:
    """``np.median(x)`` as numba computes it (the mean of the two middle values for an
    even count)."""
    cdef double* a
    cdef Py_ssize_t low = 0, high = n - 1, half = n >> 1, k, i
    if n == 0:
        return NAN
    a = _dalloc(pool, n)
    memcpy(a, x, n * sizeof(double))
    if n & 1:
        return _select(a, half, low, high, False)
    k = half - 1
    while True:
        i = _partition(a, low, high, False)
        if i < k:
            low = i + 1
        elif i > k + 1:
            high = i - 1
        elif i == k:
            _select(a, k + 1, i + 1, high, False)
            break
        else:
            _select(a, k, low, i - 1, False)
            break
    return (a[k] + a[k + 1]) / 2


