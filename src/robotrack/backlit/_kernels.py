"""Compiled per-frame kernels of the back-lit stage (numba, GIL-free).

The centerline's steps (:mod:`robotrack.backlit.skeleton`: thinning, longest path, end
extension, sub-pixel ridge), the darkness and flicker gain of a frame
(:mod:`robotrack.backlit.background`) and the head/tail match between frames
(:mod:`robotrack.backlit.tracking`). One frame's centerline is a few hundred small steps;
as numpy calls their per-call overhead was ~1.4 ms a frame. Not a public module.
"""

from __future__ import annotations

import heapq
import math

import numba
import numpy as np

# --------------------------------------------------------------------------------------
# skeleton
# Compiled kernels (numba). One frame's centerline is a few hundred small steps (profiles
# across the body, arc-length resampling, short polynomial fits); as numpy calls their
# per-call overhead was ~1.4 ms a frame, compiled they take a fraction of that. Each kernel
# follows the step of the same name described in the module docstring.

_JIT = {"cache": True, "nogil": True}


@numba.njit(**_JIT)
def _bil(img, x, y):
    """Bilinear sample of ``img`` at (x=col, y=row), pixel centres at integers; 0 outside
    (as ``cv2.remap`` with INTER_LINEAR and a constant 0 border)."""
    h, w = img.shape
    if not (x > -1.0 and x < w and y > -1.0 and y < h):  # also NaN
        return 0.0
    x0 = int(math.floor(x))
    y0 = int(math.floor(y))
    fx = x - x0
    fy = y - y0
    v00 = v01 = v10 = v11 = 0.0
    if y0 >= 0:
        if x0 >= 0:
            v00 = img[y0, x0]
        if x0 + 1 < w:
            v01 = img[y0, x0 + 1]
    if y0 + 1 < h:
        if x0 >= 0:
            v10 = img[y0 + 1, x0]
        if x0 + 1 < w:
            v11 = img[y0 + 1, x0 + 1]
    return (v00 * (1.0 - fx) + v01 * fx) * (1.0 - fy) + (v10 * (1.0 - fx) + v11 * fx) * fy


@numba.njit(**_JIT)
def _bil_points(img, pts, dx, dy):
    """Samples of ``img`` at the points ``pts`` (n, 2) shifted by (dx, dy) pixels."""
    out = np.empty(pts.shape[0])
    for i in range(pts.shape[0]):
        out[i] = _bil(img, pts[i, 0] + dx, pts[i, 1] + dy)
    return out


@numba.njit(**_JIT)
def _arc_nb(p):
    s = np.empty(p.shape[0])
    s[0] = 0.0
    for i in range(1, p.shape[0]):
        s[i] = s[i - 1] + math.hypot(p[i, 0] - p[i - 1, 0], p[i, 1] - p[i - 1, 1])
    return s


@numba.njit(**_JIT)
def _resample_nb(p, n):
    """``n`` points equidistant in arc length along the polyline ``p`` (ends kept)."""
    m = p.shape[0]
    out = np.empty((n, 2))
    s = _arc_nb(p)
    total = s[m - 1]
    if m == 1 or total <= 0.0:
        for k in range(n):
            out[k, 0] = p[0, 0]
            out[k, 1] = p[0, 1]
        return out
    j = 0
    for k in range(n):
        u = total * k / (n - 1) if n > 1 else 0.0
        while j < m - 2 and s[j + 1] < u:
            j += 1
        seg = s[j + 1] - s[j]
        t = (u - s[j]) / seg if seg > 1e-9 else 1.0
        t = min(max(t, 0.0), 1.0)
        out[k, 0] = p[j, 0] + t * (p[j + 1, 0] - p[j, 0])
        out[k, 1] = p[j, 1] + t * (p[j + 1, 1] - p[j, 1])
    out[n - 1, 0] = p[m - 1, 0]
    out[n - 1, 1] = p[m - 1, 1]
    return out


@numba.njit(**_JIT)
def _savgol_hat(win, order):
    """Hat matrix (win, win) of the least-squares polynomial of degree ``order`` over a
    window of ``win`` equally spaced samples (row i: weights giving the fit at sample i)."""
    v = np.empty((win, order + 1))
    for i in range(win):
        u = (i - (win - 1) / 2.0) / ((win - 1) / 2.0)  # scaled to [-1, 1]: conditioning
        for k in range(order + 1):
            v[i, k] = u ** (order - k)
    a = v.T @ v
    return v @ np.linalg.solve(a, v.T)


@numba.njit(**_JIT)
def _smooth_nb(p, window):
    """Cubic Savitzky-Golay smoothing along a polyline; the half-windows at both ends are
    the window's polynomial fit (as ``scipy.signal.savgol_filter(mode="interp")``)."""
    m = p.shape[0]
    lim = m - 1 if (m - 1) % 2 == 1 else m - 2
    win = min(window | 1, lim)
    if win < 5:
        return p.copy()
    hat = _savgol_hat(win, 3)
    h = win // 2
    out = np.empty_like(p)
    for i in range(h, m - h):
        ax = 0.0
        ay = 0.0
        for j in range(win):
            ax += hat[h, j] * p[i - h + j, 0]
            ay += hat[h, j] * p[i - h + j, 1]
        out[i, 0] = ax
        out[i, 1] = ay
    for i in range(h):
        ax = ay = bx = by = 0.0
        for j in range(win):
            ax += hat[i, j] * p[j, 0]
            ay += hat[i, j] * p[j, 1]
            bx += hat[win - h + i, j] * p[m - win + j, 0]
            by += hat[win - h + i, j] * p[m - win + j, 1]
        out[i, 0] = ax
        out[i, 1] = ay
        out[m - h + i, 0] = bx
        out[m - h + i, 1] = by
    return out


@numba.njit(**_JIT)
def _tangents_nb(p):
    n = p.shape[0]
    t = np.empty_like(p)
    for i in range(n):
        a = max(i - 1, 0)
        b = min(i + 1, n - 1)
        tx = p[b, 0] - p[a, 0]
        ty = p[b, 1] - p[a, 1]
        norm = max(math.hypot(tx, ty), 1e-9)
        t[i, 0] = tx / norm
        t[i, 1] = ty / norm
    return t


@numba.njit(**_JIT)
def _soft(v, contrast):
    """Soft silhouette of a darkness value: 0 below 0.3, 1 above 0.7 of the body contrast."""
    return min(max((v - 0.3 * contrast) / (0.4 * contrast), 0.0), 1.0)


@numba.njit(**_JIT)
def _chord_shift(dark, qx, qy, nx, ny, half, n_off, contrast):
    """Across the body at (qx, qy) along the unit normal (nx, ny), offsets -half..half in
    ``n_off`` steps: (centroid offset of the soft silhouette, its total weight x step,
    maximum darkness). The centroid is the middle of the chord, pixels."""
    tot = 0.0
    acc = 0.0
    peak = -1e30
    d_off = 2.0 * half / (n_off - 1)
    for k in range(n_off):
        o = -half + k * d_off
        v = _bil(dark, qx + nx * o, qy + ny * o)
        peak = max(peak, v)
        w = _soft(v, contrast)
        tot += w
        acc += w * o
    shift = acc / tot if tot > 0.0 else 0.0
    return shift, tot * d_off, peak


@numba.njit(**_JIT)
def _refine_nb(dark, pts, radius, contrast, n_iter):
    """Move points along their normals to the middle of the soft silhouette's chord."""
    n = pts.shape[0]
    halfw = np.empty(n)
    n_off = np.empty(n, np.int64)
    for i in range(n):  # maximum filter over 11 points ("nearest" edges), 1.3 r + 2
        r = radius[i]
        for j in range(max(i - 5, 0), min(i + 6, n)):
            r = max(r, radius[j])
        halfw[i] = 1.3 * r + 2.0
        n_off[i] = int(math.ceil(2.0 * halfw[i] / 1.0)) | 1  # samples 1 px apart at most
    win = max(5, (n // 10) | 1)
    for _ in range(n_iter):
        tan = _tangents_nb(_smooth_nb(pts, win) if n >= 9 else pts)
        new = np.empty_like(pts)
        for i in range(n):
            nx, ny = -tan[i, 1], tan[i, 0]
            shift, _w, _p = _chord_shift(dark, pts[i, 0], pts[i, 1], nx, ny, halfw[i],
                                         n_off[i], contrast)  # fmt: skip
            lim = 0.6 * halfw[i]
            shift = min(max(shift, -lim), lim)
            new[i, 0] = pts[i, 0] + nx * shift
            new[i, 1] = pts[i, 1] + ny * shift
        if n >= 9:
            new = _smooth_nb(new, 5)
        pts = _resample_nb(new, n)
    return pts


@numba.njit(**_JIT)
def _end_tangent_nb(ss, p, deg):
    """Unit tangent at s = 0 of the least-squares polynomial of degree ``deg`` through the
    points ``p`` (k, 2) against arc length ``ss`` (k,), the end at 0."""
    k = ss.shape[0]
    v = np.empty((k, deg + 1))
    for i in range(k):
        for j in range(deg + 1):
            v[i, j] = ss[i] ** (deg - j)
    coef = np.linalg.solve(v.T @ v, v.T @ p)
    ux, uy = coef[deg - 1, 0], coef[deg - 1, 1]
    norm = max(math.hypot(ux, uy), 1e-9)
    return ux / norm, uy / norm


@numba.njit(**_JIT)
def _march_nb(dark, px, py, ux, uy, reach, level):
    """Points (px, py) + t (ux, uy), t = 0.25, 0.5, ... < reach, up to where the darkness
    falls below half its running maximum (at least ``level``), the last one sub-pixel on
    that crossing. Returns (points, ok); ok is False when (px, py) is already outside."""
    n_t = int(math.ceil(reach / 0.25))
    xs = np.empty(n_t)
    ys = np.empty(n_t)
    vals = np.empty(n_t)
    plateau = -1e30
    for k in range(n_t):
        t = 0.25 * k
        xs[k] = px + t * ux
        ys[k] = py + t * uy
        vals[k] = _bil(dark, xs[k], ys[k])
        plateau = max(plateau, vals[k])
        if vals[k] < max(0.5 * plateau, level):
            if k == 0:
                return np.zeros((0, 2)), False
            lev = max(0.5 * plateau, level)
            v0, v1 = vals[k - 1], vals[k]
            frac = (v0 - lev) / (v0 - v1) if v0 != v1 else 0.0
            out = np.empty((k, 2))
            for j in range(1, k):
                out[j - 1, 0] = xs[j]
                out[j - 1, 1] = ys[j]
            out[k - 1, 0] = xs[k - 1] + frac * (xs[k] - xs[k - 1])
            out[k - 1, 1] = ys[k - 1] + frac * (ys[k] - ys[k - 1])
            return out, True
    out = np.empty((max(n_t - 1, 0), 2))
    for j in range(1, n_t):
        out[j - 1, 0] = xs[j]
        out[j - 1, 1] = ys[j]
    return out, True


@numba.njit(**_JIT)
def _steer_nb(dark, px, py, ux, uy, r_e, contrast, reach):
    """Follow the silhouette's mid-line from (px, py), direction (ux, uy), towards the tip
    in steps of half a radius; stops where the chord is narrower than one radius or the
    ridge fainter than half the body contrast. Returns the last point and direction."""
    step = max(0.5 * r_e, 0.5)
    half = 1.6 * r_e + 2.0
    walked = 0.0
    while walked < reach:
        qx, qy = px + step * ux, py + step * uy
        nx, ny = -uy, ux
        shift, width, peak = _chord_shift(dark, qx, qy, nx, ny, half, 41, contrast)
        if width < r_e or peak < 0.5 * contrast:
            break
        shift = min(max(shift, -0.5 * step), 0.5 * step)
        qx, qy = qx + nx * shift, qy + ny * shift
        vx, vy = qx - px, qy - py
        norm = max(math.hypot(vx, vy), 1e-9)
        ux, uy = vx / norm, vy / norm
        px, py = qx, qy
        walked += step
    return px, py, ux, uy


@numba.njit(**_JIT)
def _extend_end_nb(dark, pts, reach, level, back, steer_r, contrast):
    """Points continuing ``pts`` beyond its last point to the silhouette's boundary (see
    :func:`_extend_end`)."""
    m = pts.shape[0]
    s = _arc_nb(pts)
    total = s[m - 1]
    first = m
    for i in range(m):
        if s[i] >= total - back:
            first = i
            break
    if m - first < 3:
        first = max(m - 3, 0)
    k = m - first
    deg = 2 if k >= 5 else 1
    scale = max(total - s[first], 1e-9)
    ss = np.empty(k)
    for i in range(k):
        ss[i] = (s[first + i] - total) / scale
    ux, uy = _end_tangent_nb(ss, pts[first:], deg)
    ex, ey = pts[m - 1, 0], pts[m - 1, 1]
    if steer_r > 0.0:
        px, py, vx, vy = _steer_nb(dark, ex, ey, ux, uy, steer_r, contrast, 3.0 * steer_r + 2.0)
        out, ok = _march_nb(dark, px, py, vx, vy, reach, level)
        if ok:
            full = np.empty((out.shape[0] + 1, 2))
            full[0, 0] = ex
            full[0, 1] = ey
            full[1:] = out
            return full
    out, ok = _march_nb(dark, ex, ey, ux, uy, reach, level)
    return out


@numba.njit(**_JIT)
def _refine_ends_nb(dark, pts, r_first, r_last, contrast):
    """Move each extrapolated end sideways onto the middle of the silhouette near its tip
    (profile 0.6 radius inside the tip; points within two radii shifted, tapering)."""
    n = pts.shape[0]
    out = pts.copy()
    s = _arc_nb(pts)
    total = s[n - 1]
    for end in range(2):
        r_e = max(r_last if end == 1 else r_first, 1.0)
        if end == 1:
            tx, ty = pts[n - 1, 0], pts[n - 1, 1]
            ux, uy = tx - pts[n - 2, 0], ty - pts[n - 2, 1]
        else:
            tx, ty = pts[0, 0], pts[0, 1]
            ux, uy = tx - pts[1, 0], ty - pts[1, 1]
        norm = max(math.hypot(ux, uy), 1e-9)
        ux, uy = ux / norm, uy / norm
        nx, ny = -uy, ux
        shift, width, _p = _chord_shift(dark, tx - ux * 0.6 * r_e, ty - uy * 0.6 * r_e, nx, ny,
                                        1.6 * r_e + 2.0, 41, contrast)  # fmt: skip
        if width <= 0.0:
            continue
        shift = min(max(shift, -r_e), r_e)
        for i in range(n):
            dist = total - s[i] if end == 1 else s[i]
            taper = min(max(1.0 - dist / (2.0 * r_e), 0.0), 1.0)
            out[i, 0] += taper * nx * shift
            out[i, 1] += taper * ny * shift
    return out


# 8-neighbours in circular order from north (P2..P9 of Zhang & Suen): (d_row, d_col)
_NB_DR = np.array([-1, -1, 0, 1, 1, 1, 0, -1])
_NB_DC = np.array([0, 1, 1, 1, 0, -1, -1, -1])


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


#: the deletion test as a table: [sub-iteration, neighbourhood code], the code's bit k set
#: when neighbour P(k+2) is (ring order from north)
_ZS_LUT = np.array(
    [[_zs_removable(*((code >> k) & 1 for k in range(8)), second) for code in range(256)]
     for second in range(2)],
    dtype=np.uint8,
)  # fmt: skip


@numba.njit(**_JIT)
def _nb_code(img, r, c):
    """Neighbourhood code of pixel (r, c): bit k = neighbour P(k+2) (see ``_ZS_LUT``)."""
    return (img[r - 1, c] | (img[r - 1, c + 1] << 1) | (img[r, c + 1] << 2)
            | (img[r + 1, c + 1] << 3) | (img[r + 1, c] << 4) | (img[r + 1, c - 1] << 5)
            | (img[r, c - 1] << 6) | (img[r - 1, c - 1] << 7))  # fmt: skip


@numba.njit(**_JIT)
def _skeletonize_nb(mask):
    """Zhang-Suen thinning of a bool image whose border rows and columns are empty.

    Only pixels on the current boundary are examined (a list refreshed from the
    neighbours of the deleted ones), so a pass costs the perimeter, not the area.
    """
    h, w = mask.shape
    img = np.zeros((h, w), np.uint8)
    lut = _ZS_LUT
    n_on = 0
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            if mask[r, c]:
                img[r, c] = 1
                n_on += 1
    cand = np.empty((n_on + 1, 2), np.int64)
    n = 0
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            if img[r, c] and (img[r - 1, c] == 0 or img[r + 1, c] == 0 or img[r, c - 1] == 0
                              or img[r, c + 1] == 0):  # fmt: skip
                cand[n, 0] = r
                cand[n, 1] = c
                n += 1
    mark = np.zeros((h, w), np.uint8)  # 1: in the candidate list
    for i in range(n):
        mark[cand[i, 0], cand[i, 1]] = 1
    dele = np.empty((n_on + 1, 2), np.int64)
    changed = True
    while changed:
        changed = False
        for second in range(2):
            nd = 0
            for i in range(n):
                r, c = cand[i, 0], cand[i, 1]
                if img[r, c] and lut[second, _nb_code(img, r, c)]:
                    dele[nd, 0] = r
                    dele[nd, 1] = c
                    nd += 1
            if nd == 0:
                continue
            changed = True
            for i in range(nd):
                img[dele[i, 0], dele[i, 1]] = 0
            # new candidates: the remaining ones and the neighbours of the deleted pixels
            m = 0
            for i in range(n):
                r, c = cand[i, 0], cand[i, 1]
                if img[r, c]:
                    cand[m, 0] = r
                    cand[m, 1] = c
                    m += 1
                else:
                    mark[r, c] = 0
            for i in range(nd):
                for k in range(8):
                    r, c = dele[i, 0] + _NB_DR[k], dele[i, 1] + _NB_DC[k]
                    if img[r, c] and mark[r, c] == 0:
                        mark[r, c] = 1
                        cand[m, 0] = r
                        cand[m, 1] = c
                        m += 1
            n = m
    _thin_corners_nb(img)
    return img > 0


@numba.njit(**_JIT)
def _thin_corners_nb(img):
    """Removes, in place, the skeleton pixels that only turn a corner between two
    4-neighbours that touch diagonally anyway (Zhang-Suen leaves such staircases), when
    the removal keeps the 8-connectivity: a one-pixel-wide 8-connected skeleton."""
    h, w = img.shape
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            if img[r, c] == 0:
                continue
            p2, p3, p4, p5 = img[r - 1, c], img[r - 1, c + 1], img[r, c + 1], img[r + 1, c + 1]
            p6, p7, p8, p9 = img[r + 1, c], img[r + 1, c - 1], img[r, c - 1], img[r - 1, c - 1]
            if p2 * p4 + p4 * p6 + p6 * p8 + p8 * p2 == 0:
                continue
            # 8-connectivity is kept when the set neighbours form one 8-connected run
            b = p2 + p3 + p4 + p5 + p6 + p7 + p8 + p9
            if b >= 2 and _runs8(p2, p3, p4, p5, p6, p7, p8, p9) == 1:
                img[r, c] = 0
    return img


@numba.njit(**_JIT)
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


@numba.njit(**_JIT)
def _dijkstra_nb(index, rr, cc, src):
    """Geodesic distances (8-neighbours, steps 1 and sqrt 2) from node ``src`` over the
    skeleton pixels (rr, cc), ``index`` the padded map pixel -> node (-1: none); and each
    node's predecessor on its shortest path."""
    n = rr.shape[0]
    dist = np.full(n, np.inf)
    pred = np.full(n, -1, np.int64)
    dist[src] = 0.0
    heap = [(0.0, src)]
    sq2 = math.sqrt(2.0)
    while len(heap) > 0:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        r, c = rr[u] + 1, cc[u] + 1
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if dr == 0 and dc == 0:
                    continue
                v = index[r + dr, c + dc]
                if v < 0:
                    continue
                nd = d + (sq2 if dr != 0 and dc != 0 else 1.0)
                if nd < dist[v]:
                    dist[v] = nd
                    pred[v] = u
                    heapq.heappush(heap, (nd, v))
    return dist, pred


@numba.njit(**_JIT)
def _longest_path_nb(skel):
    """(row, col) of the longest geodesic path through a skeleton: the farthest pixel from
    the first one, then the farthest from that, the path between the two."""
    h, w = skel.shape
    index = np.full((h + 2, w + 2), -1, np.int64)
    n = 0
    for r in range(h):
        for c in range(w):
            if skel[r, c]:
                n += 1
    rr = np.empty(n, np.int64)
    cc = np.empty(n, np.int64)
    k = 0
    for r in range(h):
        for c in range(w):
            if skel[r, c]:
                rr[k] = r
                cc[k] = c
                index[r + 1, c + 1] = k
                k += 1
    if n == 0:
        return np.zeros((0, 2), np.int64)
    d0, _ = _dijkstra_nb(index, rr, cc, 0)
    a = _argmax_finite(d0)
    da, pred = _dijkstra_nb(index, rr, cc, a)
    b = _argmax_finite(da)
    m = 1
    v = b
    while v != a and pred[v] >= 0:
        v = pred[v]
        m += 1
    out = np.empty((m, 2), np.int64)
    v = b
    for i in range(m - 1, -1, -1):  # a ... b
        out[i, 0] = rr[v]
        out[i, 1] = cc[v]
        v = pred[v]
    return out


@numba.njit(**_JIT)
def _argmax_finite(d):
    best = 0
    for i in range(d.shape[0]):
        if np.isfinite(d[i]) and d[i] > d[best]:
            best = i
    return best


@numba.njit(**_JIT)
def _mask_path_nb(mask):
    """Step 1-2 in one call: the silhouette padded by one empty pixel (uint8), the longest
    path of its skeleton ((row, col) in the padded box) and which path pixels are
    junctions of the skeleton (three or more skeleton neighbours)."""
    h, w = mask.shape
    pad = np.zeros((h + 2, w + 2), np.uint8)
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                pad[r + 1, c + 1] = 1
    skel = _skeletonize_nb(pad)
    path = _longest_path_nb(skel)
    junction = np.zeros(path.shape[0], np.bool_)
    for i in range(path.shape[0]):
        r, c = path[i, 0], path[i, 1]
        k = 0
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if (dr != 0 or dc != 0) and skel[r + dr, c + dc]:
                    k += 1
        junction[i] = k >= 3
    return pad, path, junction


@numba.njit(**_JIT)
def _centerline_nb(path_rc, junction, dt, dark, r0, c0, n_points, refine, end_fraction):
    """Steps 3-5 of the module docstring on a skeleton path.

    ``path_rc`` (m, 2) int: (row, col) of the longest path in the padded box; ``junction``
    (m,) bool: path pixels that are skeleton junctions; ``dt`` float32: distance transform
    of the padded silhouette; ``dark`` float32: darkness image; (r0, c0): the box's offset
    in ``dark``. Returns (points (n_points, 2), length, radius (n_points,), score_first,
    score_last, ok), pixels of ``dark``.
    """
    m0 = path_rc.shape[0]
    pts = np.empty((m0, 2))
    rad_path = np.empty(m0)
    for i in range(m0):
        pts[i, 0] = path_rc[i, 1] + c0 - 1
        pts[i, 1] = path_rc[i, 0] + r0 - 1
        rad_path[i] = dt[path_rc[i, 0], path_rc[i, 1]]
    fail = (np.zeros((n_points, 2)), 0.0, np.zeros(n_points), 0.0, 0.0, False)
    r_med = max(np.median(rad_path), 1.0)
    s = _arc_nb(pts)
    total = s[m0 - 1]
    if total < 2.0:
        return fail
    junction_s = s[junction]
    # resample the pixel path at ~1 px spacing
    m = max(int(math.ceil(total)) + 1, 8)
    pts = _resample_nb(pts, m)
    rad = np.interp(np.linspace(0.0, total, m), s, rad_path)
    # trim the ends (forks and bends of the thinning): the largest radius near each end,
    # or back to a junction within three such radii of the end
    step = total / (m - 1)
    n_end = max(3, int(round(3.0 * r_med / step)))
    n_end = min(n_end, m)
    trims = np.zeros(2, np.int64)
    for j in range(2):
        r_max = rad[:n_end].max() if j == 0 else rad[m - n_end :].max()
        cut = r_max
        for js in junction_s:
            d_end = js if j == 0 else total - js
            if d_end <= 3.0 * r_max:
                cut = max(cut, d_end)
        trims[j] = int(round(min(cut, total / 5.0) / step))
    a, b = trims[0], m - trims[1]
    if b - a >= 5:
        pts = pts[a:b].copy()
        rad = rad[a:b].copy()
    pts = _smooth_nb(pts, int(round(4.0 * r_med / step)))
    if refine:
        # sub-pixel ridge of the trimmed path, before extending it
        n_st = int(min(max(_arc_nb(pts)[-1] / max(2.0, 0.5 * r_med), 12.0), 150.0))
        pts = _resample_nb(pts, n_st)
        rad_st = np.maximum(_bil_points(dt, pts, 1.0 - c0, 1.0 - r0), 1.0)
        contrast = np.median(_bil_points(dark, pts, 0.0, 0.0))
        pts = _refine_nb(dark, pts, rad_st, max(contrast, 1e-3), 2)
        rad = np.maximum(_bil_points(dt, pts, 1.0 - c0, 1.0 - r0), 1.0)
    ridge = _bil_points(dark, pts, 0.0, 0.0)
    n = pts.shape[0]
    k = min(max(3, n // 8), n)
    # a slender end (not wider than the body: a tail) is followed along its mid-line to the
    # tip; a wide end (the magnet, a fish's head with its eyes) is met by the tangent
    r_body = np.median(rad)
    r_max_all = rad.max()
    parts = []
    for end in range(2):
        if end == 0:
            seg_pts = pts[::-1].copy()
            r_e = max(np.median(rad[:k]), 1.0)
            level = 0.25 * np.median(ridge[:k])
        else:
            seg_pts = pts
            r_e = max(np.median(rad[n - k :]), 1.0)
            level = 0.25 * np.median(ridge[n - k :])
        reach = 4.0 * max(r_e, r_max_all) + 4.0
        steer_r = r_e if (refine and r_e <= 1.1 * r_body) else 0.0
        parts.append(_extend_end_nb(dark, seg_pts, reach, level, 3.0 * r_e + 2.0, steer_r,
                                    max(4.0 * level, 1e-3)))  # fmt: skip
    e0, e1 = parts[0], parts[1]
    curve = np.empty((e0.shape[0] + n + e1.shape[0], 2))
    for i in range(e0.shape[0]):
        curve[i] = e0[e0.shape[0] - 1 - i]
    curve[e0.shape[0] : e0.shape[0] + n] = pts
    curve[e0.shape[0] + n :] = e1
    out = _resample_nb(curve, n_points)
    if refine:
        contrast = np.median(ridge)
        out = _refine_ends_nb(dark, out, np.median(rad[:k]), np.median(rad[n - k :]),
                              max(contrast, 1e-3))  # fmt: skip
    length = _arc_nb(out)[-1]
    radius = _bil_points(dt, out, 1.0 - c0, 1.0 - r0)
    peak = _bil_points(dark, out, 0.0, 0.0)
    ke = min(max(2, int(round(end_fraction * n_points))), n_points)
    s0 = radius[:ke].mean() * peak[:ke].mean()
    s1 = radius[n_points - ke :].mean() * peak[n_points - ke :].mean()
    return out, length, radius, s0, s1, True


# --------------------------------------------------------------------------------------
# background
# compiled per-frame kernels (numba, cached on disk; they release the GIL, so the tracker's
# threads run them in parallel)
@numba.njit(cache=True, nogil=True)
def _darkness_nb(frame, inv_background, scale):
    """``1 - frame * inv_background * scale`` as float32, in one pass."""
    h, w = frame.shape
    out = np.empty((h, w), np.float32)
    for r in range(h):
        for c in range(w):
            out[r, c] = np.float32(1.0) - np.float32(frame[r, c]) * inv_background[r, c] * scale
    return out


@numba.njit(cache=True, nogil=True)
def _gain_nb(frame, background, step):
    """Median (the upper one for an even count) of ``frame / background`` on a grid of
    every ``step``-th row and column."""
    h, w = frame.shape
    nr, nc = (h + step - 1) // step, (w + step - 1) // step
    r = np.empty(nr * nc, np.float32)
    k = 0
    for i in range(0, h, step):
        for j in range(0, w, step):
            r[k] = np.float32(frame[i, j]) / background[i, j]
            k += 1
    k = r.size // 2
    return np.partition(r, k)[k]


# --------------------------------------------------------------------------------------
# tracking
@numba.njit(cache=True, nogil=True)
def _mean_distances(a, b):
    """Mean distance of the points of ``a`` to those of ``b`` (both (n, 2)), in order and
    with ``a`` reversed."""
    n = a.shape[0]
    direct = 0.0
    rev = 0.0
    for i in range(n):
        direct += math.hypot(a[i, 0] - b[i, 0], a[i, 1] - b[i, 1])
        rev += math.hypot(a[n - 1 - i, 0] - b[i, 0], a[n - 1 - i, 1] - b[i, 1])
    return direct / n, rev / n
