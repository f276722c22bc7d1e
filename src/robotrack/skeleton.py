"""Centerline of a silhouette: skeleton, longest path, ends, ordering, resampling, sub-pixel.

Pure functions over numpy arrays. :func:`extract_centerline` takes a filled silhouette (a
tight box) and the darkness image around it and returns an ordered curve of ``n_points``
points equidistant in arc length:

1. ``skimage.morphology.skeletonize`` thins the silhouette (on the tight box only);
2. the skeleton pixels become a graph (8-neighbours, weights 1 and sqrt 2) and the longest
   geodesic path is found with two Dijkstra sweeps (``scipy.sparse.csgraph``) - spurs and
   side branches are dropped by construction;
3. about one body radius is trimmed at each end (thinning forks and bends there) and each
   end is continued to the silhouette's boundary: the mid-line of the silhouette is
   followed in half-radius steps (chord centres), then a straight line along the local
   tangent meets the boundary where the darkness falls to half the local body contrast
   (sub-pixel);
4. the curve is smoothed (cubic Savitzky-Golay over about two body diameters), resampled,
   and each interior point is moved along its normal to the darkness-weighted centre of the
   body's cross-profile (sub-pixel ridge), then resampled equidistantly again;
5. for ordering, each end gets a score: mean half-width times mean darkness over the last
   ``end_fraction`` of the length. The robot's head (magnet and thickened neck) is the
   wider, darker end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from scipy.ndimage import maximum_filter1d
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from skimage.morphology import skeletonize

__all__ = [
    "Centerline",
    "extract_centerline",
    "longest_path",
    "resample_curve",
    "tls_rms",
]


@dataclass
class Centerline:
    """A centerline in the pixel coordinates of the darkness image it was found in.

    Attributes
    ----------
    points : ndarray (n_points, 2)
        ``(x, y)`` = (column, row) at pixel centres, first end to last end, pixels.
    length_px : float
        Arc length, pixels.
    radius_px : ndarray (n_points,)
        Half-width of the silhouette at each point (distance transform), pixels.
    end_scores : tuple of float
        Head-likeness of the first and last end (width x darkness); the head is the larger.
    """

    points: np.ndarray
    length_px: float
    radius_px: np.ndarray
    end_scores: tuple[float, float]

    def reversed(self) -> Centerline:
        """The same curve ordered from the other end."""
        return Centerline(
            self.points[::-1].copy(),
            self.length_px,
            self.radius_px[::-1].copy(),
            (self.end_scores[1], self.end_scores[0]),
        )


def resample_curve(points: np.ndarray, n: int) -> np.ndarray:
    """Resample a polyline to ``n`` points equidistant in arc length.

    Parameters
    ----------
    points : ndarray (m, 2)
        Polyline vertices (any length unit).
    n : int
        Number of output points.

    Returns
    -------
    ndarray (n, 2)
        Same unit; the first and last points are kept.
    """
    points = np.asarray(points, dtype=float)
    d = points[1:] - points[:-1]
    seg = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    s = np.empty(len(points))
    s[0] = 0.0
    np.cumsum(seg, out=s[1:])
    if s[-1] <= 0:
        return np.repeat(points[:1], n, axis=0)
    if seg.min(initial=np.inf) <= 1e-9:
        keep = np.empty(len(points), bool)
        keep[0] = True
        keep[1:] = seg > 1e-9
        s, points = s[keep], points[keep]
    u = _unit_grid(n) * s[-1]
    out = np.empty((n, 2))
    out[:, 0] = np.interp(u, s, points[:, 0])
    out[:, 1] = np.interp(u, s, points[:, 1])
    return out


@lru_cache(maxsize=256)
def _unit_grid_cached(n: int) -> np.ndarray:
    g = np.linspace(0.0, 1.0, n)
    g.flags.writeable = False
    return g


def _unit_grid(n: int) -> np.ndarray:
    """``linspace(0, 1, n)`` (cached, read-only)."""
    return _unit_grid_cached(int(n))


def _cross_offsets(r_e: float) -> np.ndarray:
    """41 offsets across the body, pixels: ±(1.6 radii + 2 px), for an end's cross-profile."""
    return (_unit_grid(41) * 2.0 - 1.0) * (1.6 * r_e + 2)


def _median(a: np.ndarray) -> float:
    """Median of a small 1-D array (``np.median`` without its per-call overhead)."""
    a = np.ravel(a)
    n = a.size
    if n == 0:
        return float("nan")
    h = n // 2
    if n % 2:
        return float(np.partition(a, h)[h])
    p = np.partition(a, (h - 1, h))
    return 0.5 * (float(p[h - 1]) + float(p[h]))


def _unit_weights(prof: np.ndarray, contrast: float) -> np.ndarray:
    """Soft silhouette of a profile: 0 below 0.3, 1 above 0.7 of the body contrast."""
    w = (prof - np.float32(0.3 * contrast)) * np.float32(1.0 / (0.4 * contrast))
    np.maximum(w, 0.0, out=w)
    np.minimum(w, 1.0, out=w)
    return w


def _tangents(pts: np.ndarray) -> np.ndarray:
    """Unit tangents of a polyline (central differences, one-sided at the ends)."""
    t = np.empty_like(pts)
    t[1:-1] = pts[2:] - pts[:-2]
    t[0] = pts[1] - pts[0]
    t[-1] = pts[-1] - pts[-2]
    norm = np.sqrt(t[:, 0] * t[:, 0] + t[:, 1] * t[:, 1])
    t /= np.maximum(norm, 1e-9)[:, None]
    return t


def _end_tangent(ss: np.ndarray, p: np.ndarray, deg: int) -> np.ndarray:
    """Unit tangent at ``s = 0`` of a least-squares polynomial of degree ``deg`` fitted to
    points ``p`` (k, 2) against arc length ``ss`` (k,) (the end is at 0)."""
    v = np.vander(ss, deg + 1)
    coef = np.linalg.solve(v.T @ v, v.T @ p)  # rows: highest power first
    u = coef[-2].copy()
    u /= max(float(np.hypot(u[0], u[1])), 1e-9)
    return u


def tls_rms(points: np.ndarray) -> float:
    """RMS perpendicular distance of points from their total-least-squares line.

    Parameters
    ----------
    points : ndarray (n, 2)
        Any length unit.

    Returns
    -------
    float
        Same unit; zero for collinear points.
    """
    p = points - points.mean(axis=0)
    cov = p.T @ p / len(p)
    return float(np.sqrt(max(np.linalg.eigvalsh(cov)[0], 0.0)))


_OFFSETS = ((0, 1, 1.0), (1, -1, np.sqrt(2)), (1, 0, 1.0), (1, 1, np.sqrt(2)))


def longest_path(skel: np.ndarray) -> np.ndarray:
    """Longest geodesic path through a skeleton (two Dijkstra sweeps).

    Parameters
    ----------
    skel : ndarray of bool (h, w)
        One-pixel-wide skeleton.

    Returns
    -------
    ndarray (m, 2) of int
        ``(row, col)`` of the path's pixels in order; empty when the skeleton is empty.
    """
    rr, cc = np.nonzero(skel)
    n = rr.size
    if n == 0:
        return np.zeros((0, 2), int)
    if n == 1:
        return np.array([[rr[0], cc[0]]])
    h, w = skel.shape
    index = np.full((h + 2, w + 2), -1, np.int64)
    index[rr + 1, cc + 1] = np.arange(n)
    src, dst, wts = [], [], []
    for dr, dc, wt in _OFFSETS:
        nb = index[rr + 1 + dr, cc + 1 + dc]
        ok = nb >= 0
        src.append(np.flatnonzero(ok))
        dst.append(nb[ok])
        wts.append(np.full(int(ok.sum()), wt))
    src, dst, wts = np.concatenate(src), np.concatenate(dst), np.concatenate(wts)
    graph = csr_matrix((wts, (src, dst)), shape=(n, n))
    d0 = dijkstra(graph, directed=False, indices=0)
    d0[~np.isfinite(d0)] = -1
    a = int(np.argmax(d0))
    da, pred = dijkstra(graph, directed=False, indices=a, return_predecessors=True)
    da[~np.isfinite(da)] = -1
    b = int(np.argmax(da))
    path = [b]
    while path[-1] != a:
        p = pred[path[-1]]
        if p < 0:
            break
        path.append(int(p))
    path = np.asarray(path[::-1])
    return np.column_stack([rr[path], cc[path]])


def _simple_path(skel: np.ndarray, nb: np.ndarray) -> np.ndarray | None:
    """Ordered pixels of a skeleton that is a single open curve (no junction), by tracing
    its contour (OpenCV) from one end to the other; ``None`` for any other skeleton."""
    on = skel.view(np.uint8) > 0
    deg = nb[on]
    if deg.size < 3 or np.any(deg >= 4) or np.count_nonzero(deg == 2) != 2:
        return None
    contours, _ = cv2.findContours(skel.view(np.uint8).copy(), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)  # fmt: skip
    if len(contours) != 1:
        return None
    c = contours[0][:, 0, :]  # (x, y)
    ends = np.flatnonzero(nb[c[:, 1], c[:, 0]] == 2)
    if ends.size < 2:
        return None
    a, b = int(ends[0]), int(ends[1])
    seg = c[a : b + 1]
    if len(seg) != deg.size:
        return None
    return np.column_stack([seg[:, 1], seg[:, 0]])


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``img`` (float32) at (x=col, y=row); 0 outside. Same shape as
    ``x``, float32."""
    shape = np.shape(x)
    mx = np.asarray(x, np.float32).reshape(1, -1)
    my = np.asarray(y, np.float32).reshape(1, -1)
    src = img if img.dtype == np.float32 else img.astype(np.float32)
    out = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.reshape(shape)


@lru_cache(maxsize=64)
def _savgol_parts(window: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Savitzky-Golay interior weights (correlation kernel of the centre value, a column)
    and the hat matrix of the polynomial fit to a window (used for the half-windows at both
    ends, like ``mode="interp"``)."""
    u = np.arange(window, dtype=float) - (window - 1) / 2
    v = np.vander(u, order + 1)
    hat = v @ np.linalg.pinv(v)
    weights = hat[window // 2].reshape(-1, 1).copy()
    return weights, hat


def _arc(points: np.ndarray) -> np.ndarray:
    d = points[1:] - points[:-1]
    s = np.empty(len(points))
    s[0] = 0.0
    np.cumsum(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]), out=s[1:])
    return s


def _extend_end(
    dark: np.ndarray,
    pts: np.ndarray,
    reach: float,
    level: float,
    back: float,
    *,
    steer_r: float = 0.0,
    contrast: float = 1.0,
) -> np.ndarray:
    """Points continuing ``pts`` beyond its end to where darkness drops below ``level``.

    The direction is the end tangent of a quadratic fitted (against arc length) to the
    last ``back`` pixels; with ``steer_r`` > 0 the silhouette's mid-line is first followed
    towards the tip (:func:`_steer`, steps of half a radius), and only the last bit is a
    straight line along the current tangent. No polynomial is extrapolated: a quadratic
    continuation curls a free (straight) tail tip back, -2 to -5 % of its lateral swing
    on the independent cross-check renderer, a cubic one overshoots and is noisy. The tip
    is where the darkness falls to half the local plateau (at least ``level``), sub-pixel
    by linear interpolation. Returns (m, 2) points, the last one on the boundary,
    possibly none.
    """
    s = _arc(pts)
    total = s[-1]
    sel = s >= total - back
    if sel.sum() < 3:
        sel = np.zeros(len(pts), bool)
        sel[-3:] = True
    ss = s[sel] - total
    deg = 2 if sel.sum() >= 5 else 1
    t = np.arange(0.0, reach, 0.25)
    # tangent at the end of the fit, continued as a straight line from the path's end
    scale = max(float(-ss[0]), 1e-9)  # conditioning: fit against s / scale
    u = _end_tangent(ss / scale, pts[sel], deg)
    end = pts[-1].astype(float)
    if steer_r > 0:
        p0, u0 = _steer(dark, end, u, steer_r, contrast, 3.0 * steer_r + 2.0)
        out = _march(dark, p0, u0, t, level)
        if out is not None:
            return np.vstack([end, out])
    out = _march(dark, end, u, t, level)
    return np.zeros((0, 2)) if out is None else out


def _march(
    dark: np.ndarray, p0: np.ndarray, u: np.ndarray, t: np.ndarray, level: float
) -> np.ndarray | None:
    """Points ``p0 + t u`` up to where the darkness falls to half its running maximum (at
    least ``level``), the last one sub-pixel; ``None`` when ``p0`` is already outside."""
    xs = p0[0] + t * u[0]
    ys = p0[1] + t * u[1]
    vals = _sample(dark, xs, ys)
    plateau = np.maximum.accumulate(vals)
    below = np.flatnonzero(vals < np.maximum(0.5 * plateau, level))
    if below.size == 0:
        return np.column_stack([xs[1:], ys[1:]])
    k = int(below[0])
    if k == 0:
        return None
    level = max(0.5 * plateau[k], level)
    v0, v1 = vals[k - 1], vals[k]
    frac = (v0 - level) / (v0 - v1) if v0 != v1 else 0.0
    tip = [xs[k - 1] + frac * (xs[k] - xs[k - 1]), ys[k - 1] + frac * (ys[k] - ys[k - 1])]
    return np.vstack([np.column_stack([xs[1:k], ys[1:k]]), tip])


def _steer(
    dark: np.ndarray, p: np.ndarray, u: np.ndarray, r_e: float, contrast: float, reach: float
) -> tuple[np.ndarray, np.ndarray]:
    """Follow the silhouette's mid-line from ``p`` (direction ``u``) towards the tip.

    Steps of half a radius; at each step the point is moved to the middle of the soft
    silhouette's chord perpendicular to the current direction, and the direction is the
    chord of the last step. Stops where the chord is narrower than one radius (about 0.13
    radius from a round tip) or the ridge is fainter than half the body contrast, so only
    the last bit is a straight continuation. Returns the last point and direction, pixels.
    """
    step = max(0.5 * r_e, 0.5)
    offs = _cross_offsets(r_e)
    d_off = float(offs[1] - offs[0])
    px, py = float(p[0]), float(p[1])
    ux, uy = float(u[0]), float(u[1])
    walked = 0.0
    while walked < reach:
        qx, qy = px + step * ux, py + step * uy
        nx, ny = -uy, ux
        prof = _sample(dark, qx + nx * offs, qy + ny * offs)
        wts = _unit_weights(prof, contrast)
        tot = float(wts.sum())
        if tot * d_off < r_e or float(prof.max()) < 0.5 * contrast:
            break
        shift = min(max(float(wts @ offs) / tot, -0.5 * step), 0.5 * step)
        qx, qy = qx + nx * shift, qy + ny * shift
        vx, vy = qx - px, qy - py
        norm = max(math.hypot(vx, vy), 1e-9)
        ux, uy = vx / norm, vy / norm
        px, py = qx, qy
        walked += step
    return np.array([px, py]), np.array([ux, uy])


def _smooth(points: np.ndarray, window: int) -> np.ndarray:
    """Cubic Savitzky-Golay smoothing along a polyline (ends fitted, as ``mode="interp"``)."""
    m = len(points)
    win = min(window | 1, m - 1 if (m - 1) % 2 == 1 else m - 2)
    if win < 5:
        return points
    weights, hat = _savgol_parts(win, 3)
    points = np.ascontiguousarray(points, dtype=float)
    # interior: correlation with the centre weights, edges replicated (like mode="nearest")
    out = cv2.filter2D(points, -1, weights, borderType=cv2.BORDER_REPLICATE)
    h = win // 2
    out[:h] = hat[:h] @ points[:win]
    out[-h:] = hat[-h:] @ points[-win:]
    return out


def extract_centerline(
    mask: np.ndarray,
    dark: np.ndarray,
    *,
    offset: tuple[int, int] = (0, 0),
    n_points: int = 50,
    refine: bool = True,
    end_fraction: float = 0.15,
) -> Centerline | None:
    """Ordered, sub-pixel centerline of a silhouette.

    Parameters
    ----------
    mask : ndarray of bool (h, w)
        Filled silhouette in a tight box.
    dark : ndarray of float32 (H, W)
        Darkness image (dimensionless) containing the box, with room around it.
    offset : (row0, col0)
        Position of ``mask``'s top-left pixel in ``dark``, pixels.
    n_points : int
        Number of output points.
    refine : bool
        Move points to the sub-pixel ridge of the darkness.
    end_fraction : float
        Fraction of the length at each end used for the head/tail scores.

    Returns
    -------
    Centerline or None
        ``None`` when the silhouette is too small to have a centerline. Points are in
        ``dark``'s pixel coordinates (x = column, y = row, pixel centres).
    """
    r0, c0 = offset
    pad = np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), bool)
    pad[1:-1, 1:-1] = mask
    skel = skeletonize(pad)
    # neighbour count (+1) of every skeleton pixel: 2 = end, >= 4 = junction
    nb = cv2.filter2D(skel.view(np.uint8), cv2.CV_16S, np.ones((3, 3), np.float32))
    path_rc = _simple_path(skel, nb)
    if path_rc is None:
        path_rc = longest_path(skel)
    if len(path_rc) < 3:
        return None
    dt = cv2.distanceTransform(pad.view(np.uint8), cv2.DIST_L2, 5)
    rad_path = dt[path_rc[:, 0], path_rc[:, 1]].astype(float)
    pts = np.column_stack([path_rc[:, 1] + c0 - 1, path_rc[:, 0] + r0 - 1]).astype(float)
    r_med = _median(rad_path) if rad_path.size else 1.0
    r_med = max(r_med, 1.0)
    # Resample the pixel path at ~1 px spacing and smooth it.
    s = _arc(pts)
    total = s[-1]
    if total < 2.0:
        return None
    # junctions of the skeleton on the path (a fork near an end: the corners of the
    # magnet, the eyes of a fish): the path is cut back to the junction at each end
    junction_s = s[nb[path_rc[:, 0], path_rc[:, 1]] >= 4]
    m = max(int(np.ceil(total)) + 1, 8)
    pts = resample_curve(pts, m)
    rad = np.interp(np.linspace(0, s[-1], m), s, rad_path)
    # Trim the ends (forks and bends of the thinning): the largest radius near each end,
    # or back to a junction within three such radii of the end.
    step = total / (m - 1)
    n_end = max(3, int(round(3.0 * r_med / step)))
    trim = []
    for j, ends in enumerate((rad[:n_end], rad[::-1][:n_end])):
        r_max = float(np.max(ends))
        cut = r_max
        from_end = junction_s if j == 0 else total - junction_s
        near = from_end[from_end <= 3.0 * r_max]
        if near.size:
            cut = max(cut, float(near.max()))
        trim.append(int(round(min(cut, total / 5.0) / step)))
    a, b = trim[0], m - trim[1]
    if b - a >= 5:
        pts, rad = pts[a:b], rad[a:b]
    pts = _smooth(pts, int(round(4.0 * r_med / step)))
    if refine:
        # sub-pixel ridge of the trimmed path, before extending it (every station has a
        # full cross-profile there)
        n_st = int(np.clip(_arc(pts)[-1] / max(2.0, 0.5 * r_med), 12, 150))
        pts = resample_curve(pts, n_st)
        rad_st = _sample(dt, pts[:, 0] - c0 + 1, pts[:, 1] - r0 + 1)
        contrast = _median(_sample(dark, pts[:, 0], pts[:, 1]))
        pts = _refine(dark, pts, np.maximum(rad_st, 1.0), max(contrast, 1e-3))
        rad = np.maximum(_sample(dt, pts[:, 0] - c0 + 1, pts[:, 1] - r0 + 1), 1.0)
    # Local contrast for the end levels (ridge darkness near each end).
    ridge = _sample(dark, pts[:, 0], pts[:, 1])
    k = max(3, len(pts) // 8)
    # a slender end (not wider than the body: a tail) is followed along its mid-line to
    # the tip; a wide end (the magnet, a fish's head with its eyes) is met by the tangent
    r_body = _median(rad)
    ends = []
    for seg_pts, seg_rad, seg_ridge in (
        (pts[::-1], rad[::-1], ridge[::-1]),
        (pts, rad, ridge),
    ):
        r_e = max(_median(seg_rad[-k:]), 1.0)
        level = 0.25 * _median(seg_ridge[-k:])
        reach = 4.0 * max(r_e, float(np.max(seg_rad))) + 4.0
        ends.append(
            _extend_end(
                dark,
                seg_pts,
                reach,
                level,
                back=3.0 * r_e + 2.0,
                steer_r=r_e if refine and r_e <= 1.1 * r_body else 0.0,
                contrast=max(4.0 * level, 1e-3),
            )
        )
    curve = np.vstack([ends[0][::-1], pts, ends[1]])
    out = resample_curve(curve, n_points)
    if refine:
        contrast = _median(ridge)
        r_ends = (_median(rad[:k]), _median(rad[-k:]))
        out = _refine_ends(dark, out, r_ends, max(contrast, 1e-3))
    length = float(_arc(out)[-1])
    radius = _sample(dt, out[:, 0] - c0 + 1, out[:, 1] - r0 + 1)
    peak = _sample(dark, out[:, 0], out[:, 1])
    ke = max(2, int(round(end_fraction * n_points)))
    s0 = float(np.mean(radius[:ke]) * np.mean(peak[:ke]))
    s1 = float(np.mean(radius[-ke:]) * np.mean(peak[-ke:]))
    return Centerline(out, length, radius, (s0, s1))


def _refine_ends(
    dark: np.ndarray, pts: np.ndarray, r_ends: tuple[float, float], contrast: float
) -> np.ndarray:
    """Move each extrapolated end sideways onto the middle of the silhouette near the tip.

    The cross-profile is taken 0.6 radius inside the tip, perpendicular to the end's
    tangent; the points within about two radii of the tip are shifted by the measured
    offset, tapering to zero.
    """
    out = pts.copy()
    s = _arc(pts)
    total = s[-1]
    for end, r_e in ((0, r_ends[0]), (1, r_ends[1])):
        r_e = max(r_e, 1.0)
        p = pts if end == 1 else pts[::-1]
        dist_from_tip = total - s if end == 1 else s
        dist_from_tip = dist_from_tip if end == 1 else dist_from_tip
        tip = p[-1]
        u = p[-1] - p[-2]
        u /= max(np.hypot(*u), 1e-9)
        nrm = np.array([-u[1], u[0]])
        station = tip - u * 0.6 * r_e
        offs = _cross_offsets(r_e)
        prof = _sample(dark, station[0] + nrm[0] * offs, station[1] + nrm[1] * offs)
        wts = _unit_weights(prof, contrast)
        tot = float(wts.sum())
        if tot <= 0:
            continue
        shift = min(max(float(wts @ offs) / tot, -r_e), r_e)
        taper = np.clip(1.0 - dist_from_tip / (2.0 * r_e), 0.0, 1.0)
        out += taper[:, None] * nrm[None, :] * shift
    return out


def _refine(
    dark: np.ndarray, pts: np.ndarray, radius: np.ndarray, contrast: float, n_iter: int = 2
) -> np.ndarray:
    """Move points along their normals to the darkness-weighted centre of the cross-profile.

    Parameters are pixel coordinates (x, y) of a polyline, the local radius at each point
    (pixels) and the body's darkness contrast (dimensionless). Each iteration recomputes the normals, so a profile that starts oblique (a
    skeleton bent into a corner of the magnet) turns towards the perpendicular.
    """
    n = len(pts)
    local = maximum_filter1d(radius, size=11, mode="nearest")
    halfw = 1.3 * local + 2.0
    n_off = int(np.ceil(2 * float(halfw.max()) / 0.5)) | 1
    unit = _unit_grid(n_off) * 2.0 - 1.0
    offs = unit[None, :] * halfw[:, None]
    win = max(5, (n // 10) | 1)
    for _ in range(n_iter):
        tan = _tangents(_smooth(pts, win) if n >= 9 else pts)
        nrm = np.empty_like(tan)
        nrm[:, 0] = -tan[:, 1]
        nrm[:, 1] = tan[:, 0]
        xs = pts[:, 0, None] + nrm[:, 0, None] * offs
        ys = pts[:, 1, None] + nrm[:, 1, None] * offs
        prof = _sample(dark, xs, ys)
        # soft silhouette (0 below 0.3, 1 above 0.7 of the body contrast): its centroid is
        # the middle of the chord, not pulled towards the darker magnet
        wts = _unit_weights(prof, contrast)
        tot = wts.sum(axis=1, dtype=float)
        shift = np.where(tot > 0, (wts * offs).sum(axis=1) / np.maximum(tot, 1e-12), 0.0)
        lim = 0.6 * halfw
        shift = np.minimum(np.maximum(shift, -lim), lim)
        new = pts + nrm * shift[:, None]
        if n >= 9:
            new = _smooth(new, 5)
        pts = resample_curve(new, n)
    return pts
