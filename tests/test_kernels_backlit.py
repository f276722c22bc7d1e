"""The back-lit stage's compiled kernels (robotrack.backlit._kernels) on tiny, non-square
inputs against plain numpy / scipy references written here."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy import ndimage, signal
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from robotrack.backlit import _kernels as K

#: kernels whose reference sums or divides in another order than the kernel
FLOAT_TOL = 1e-9
#: bilinear samples of a float32 image (the reference interpolates in float64 too)
SAMPLE_TOL = 1e-6


def _bar_dark(h=23, w=41, r0=11.0, half=3.0, x0=6.0, x1=33.0, level=0.8):
    """Darkness of a horizontal bar (rows r0 +- half, columns x0..x1: half darkness there)
    with edges one pixel wide."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    d = np.clip(half + 0.5 - np.abs(yy - r0), 0, 1) * np.clip(
        np.minimum(xx - x0, x1 - xx) + 0.5, 0, 1
    )
    return (level * d).astype(np.float32)


def _blob(rng, h, w):
    """A random silhouette of thick strokes, its border rows and columns empty."""
    img = np.zeros((h, w), np.uint8)
    for _ in range(2):
        pts = rng.integers([2, 2], [w - 2, h - 2], size=(3, 2)).astype(np.int32)
        cv2.polylines(img, [pts], False, 1, thickness=int(rng.integers(2, 6)))
    img[[0, -1], :] = 0
    img[:, [0, -1]] = 0
    return img


# -- background -------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16, np.float32, np.float64, np.int32])
def test_darkness_is_the_float32_expression(rng, dtype):
    frame = rng.integers(0, 250, (9, 14)).astype(dtype)
    inv = (1.0 / rng.uniform(50, 250, (9, 14))).astype(np.float32)
    scale = np.float32(1.0 / 1.07)
    ref = np.float32(1.0) - frame.astype(np.float32) * inv * scale
    out = K._darkness_nb(frame, inv, scale)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, ref)
    swapped = frame.astype(frame.dtype.newbyteorder("S"))  # non-native byte order
    np.testing.assert_array_equal(K._darkness_nb(swapped, inv, scale), ref)
    crop = (slice(2, 8), slice(3, 11))  # a strided crop, as the tracker passes
    np.testing.assert_array_equal(K._darkness_nb(frame[crop], inv[crop], scale), ref[crop])
    ref64 = np.float32(1.0) - frame.astype(np.float32) * inv.astype(np.float64) * scale
    np.testing.assert_array_equal(
        K._darkness_nb(frame, inv.astype(np.float64), scale), ref64.astype(np.float32)
    )


@pytest.mark.parametrize("step", [1, 3, 16])
def test_gain_is_the_upper_median_of_the_grid(rng, step):
    frame = rng.integers(0, 4096, (37, 53)).astype(np.uint16)
    bg = rng.uniform(500, 4000, (37, 53)).astype(np.float32)
    grid = (frame[::step, ::step].astype(np.float32) / bg[::step, ::step]).ravel()
    ref = np.sort(grid)[grid.size // 2]  # the upper median for an even count
    assert K._gain_nb(frame, bg, step) == float(ref)
    even = frame[:, :52], bg[:, :52]  # 37 x 52: an even count on a step-1 grid
    grid = (even[0].astype(np.float32) / even[1]).ravel()
    assert K._gain_nb(*even, 1) == float(np.sort(grid)[grid.size // 2])
    with pytest.raises(ZeroDivisionError):
        K._gain_nb(frame, np.zeros_like(bg), step)


def test_mean_distances(rng):
    a, b = rng.normal(0, 5, (13, 2)), rng.normal(0, 5, (13, 2))
    direct, rev = K._mean_distances(a, b)
    assert direct == pytest.approx(np.hypot(*(a - b).T).mean(), rel=FLOAT_TOL)
    assert rev == pytest.approx(np.hypot(*(a[::-1] - b).T).mean(), rel=FLOAT_TOL)


# -- thinning and the longest path ---------------------------------------------------------


def _zhang_suen(img: np.ndarray) -> np.ndarray:
    """Zhang & Suen (1984) as published: every set pixel tested in each sub-iteration,
    the deletions applied together, until neither sub-iteration deletes."""
    img = img.astype(np.uint8).copy()
    h, w = img.shape
    while True:
        changed = False
        for second in (0, 1):
            dele = []
            for r in range(1, h - 1):
                for c in range(1, w - 1):
                    if not img[r, c]:
                        continue
                    p = [img[r - 1, c], img[r - 1, c + 1], img[r, c + 1], img[r + 1, c + 1],
                         img[r + 1, c], img[r + 1, c - 1], img[r, c - 1], img[r - 1, c - 1]]  # fmt: skip
                    b = sum(p)
                    a = sum(p[k] == 0 and p[(k + 1) % 8] == 1 for k in range(8))
                    p2, _, p4, _, p6, _, p8, _ = p
                    if second == 0:
                        cond = p2 * p4 * p6 == 0 and p4 * p6 * p8 == 0
                    else:
                        cond = p2 * p4 * p8 == 0 and p2 * p6 * p8 == 0
                    if 2 <= b <= 6 and a == 1 and cond:
                        dele.append((r, c))
            for r, c in dele:
                img[r, c] = 0
            changed |= bool(dele)
        if not changed:
            return img


def _thin_corners(img: np.ndarray) -> np.ndarray:
    """In raster order, a pixel that turns a corner between two 4-neighbours goes when its
    set neighbours are one 8-connected group (``ndimage.label`` of the 3x3 ring)."""
    img = img.copy()
    for r in range(1, img.shape[0] - 1):
        for c in range(1, img.shape[1] - 1):
            if not img[r, c]:
                continue
            ring = img[r - 1 : r + 2, c - 1 : c + 2].copy()
            ring[1, 1] = 0
            n, e, s, w_ = ring[0, 1], ring[1, 2], ring[2, 1], ring[1, 0]
            if n * e + e * s + s * w_ + w_ * n == 0 or ring.sum() < 2:
                continue
            if ndimage.label(ring, structure=np.ones((3, 3)))[1] == 1:
                img[r, c] = 0
    return img


def test_skeletonize_is_zhang_suen_with_corners_removed(rng):
    for h, w in ((9, 14), (17, 23), (26, 19), (31, 45)):
        mask = _blob(rng, h, w)
        ref = _thin_corners(_zhang_suen(mask)).astype(bool)
        np.testing.assert_array_equal(K._skeletonize_nb(mask), ref)
        np.testing.assert_array_equal(K._skeletonize_nb(mask.astype(bool)), ref)


def test_skeleton_of_a_bar_is_its_midline():
    """Where scikit-image's thinning and this one agree: a bar thins to its middle row."""
    from skimage.morphology import skeletonize

    mask = np.zeros((11, 30), bool)
    mask[3:8, 4:26] = True
    ours = K._skeletonize_nb(mask)
    theirs = skeletonize(mask)
    # the middle row from two pixels inside each end; scikit-image keeps a spur at one end
    assert ours[5, 6:23].all() and theirs[5, 6:23].all()
    assert ours[:, 6:23].sum() == 17 and theirs[:, 6:23].sum() == 17
    assert ours.sum() == 17


def _graph(skel: np.ndarray):
    """The skeleton's pixels as a graph: 8-neighbours, steps 1 and sqrt 2."""
    rr, cc = np.nonzero(skel)
    index = -np.ones(skel.shape, int)
    index[rr, cc] = np.arange(rr.size)
    rows, cols, wts = [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == dc == 0:
                continue
            r2, c2 = rr + dr, cc + dc
            ok = (r2 >= 0) & (r2 < skel.shape[0]) & (c2 >= 0) & (c2 < skel.shape[1])
            ok[ok] = index[r2[ok], c2[ok]] >= 0
            rows.append(np.nonzero(ok)[0])
            cols.append(index[r2[ok], c2[ok]])
            wts.append(np.full(ok.sum(), np.hypot(dr, dc)))
    n = rr.size
    g = coo_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), (n, n))
    return g.tocsr(), index


def test_longest_path_against_csgraph_dijkstra(rng):
    for h, w in ((13, 21), (24, 17), (30, 44)):
        skel = K._skeletonize_nb(_blob(rng, h, w))
        if skel.sum() < 3:
            continue
        g, index = _graph(skel)
        # the sweeps' distances and predecessors (node order: row-major, as np.nonzero)
        rr, cc = np.nonzero(skel)
        dist, pred = K._dijkstra_nb(np.pad(index, 1, constant_values=-1), rr, cc, 3)
        np.testing.assert_allclose(dist, dijkstra(g, indices=3), rtol=0, atol=FLOAT_TOL)
        has = pred >= 0
        step = np.hypot(rr[has] - rr[pred[has]], cc[has] - cc[pred[has]])
        np.testing.assert_allclose(dist[has], dist[pred[has]] + step, rtol=0, atol=FLOAT_TOL)
        path = K._longest_path_nb(skel)
        assert path.dtype == np.int64 and path.shape[1] == 2
        steps = np.abs(np.diff(path, axis=0))
        assert steps.max() == 1 and steps.sum(axis=1).min() >= 1  # 8-neighbours in order
        nodes = index[path[:, 0], path[:, 1]]
        d0 = dijkstra(g, indices=0)
        finite = np.isfinite(d0)
        assert d0[nodes[0]] == pytest.approx(d0[finite].max(), abs=FLOAT_TOL)  # sweep 1
        da = dijkstra(g, indices=nodes[0])
        length = np.hypot(*np.diff(path, axis=0).T).sum()
        assert da[nodes[-1]] == pytest.approx(da[np.isfinite(da)].max(), abs=FLOAT_TOL)
        assert length == pytest.approx(da[nodes[-1]], abs=FLOAT_TOL)  # a shortest path


def test_mask_path_pads_and_finds_junctions(rng):
    mask = _blob(rng, 19, 27)[1:-1, 1:-1].astype(bool)
    pad, path, junction = K._mask_path_nb(mask)
    np.testing.assert_array_equal(pad, np.pad(mask, 1).astype(np.uint8))
    skel = K._skeletonize_nb(pad)
    np.testing.assert_array_equal(path, K._longest_path_nb(skel))
    ring = np.ones((3, 3))
    ring[1, 1] = 0
    nb = ndimage.convolve(skel.astype(int), ring, mode="constant")
    np.testing.assert_array_equal(junction, nb[path[:, 0], path[:, 1]] >= 3)


# -- polylines ------------------------------------------------------------------------------


def test_resample_is_interp_on_arc_length(rng):
    p = np.cumsum(rng.normal(0, 2, (17, 2)), axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    np.testing.assert_allclose(K._arc_nb(p), s, rtol=0, atol=FLOAT_TOL)
    for n in (2, 9, 40):
        u = np.linspace(0, s[-1], n)
        ref = np.column_stack([np.interp(u, s, p[:, 0]), np.interp(u, s, p[:, 1])])
        out = K._resample_nb(p, n)
        np.testing.assert_allclose(out, ref, rtol=0, atol=FLOAT_TOL)
        np.testing.assert_array_equal(out[[0, -1]], p[[0, -1]])  # the ends exactly


@pytest.mark.parametrize(("m", "window"), [(31, 9), (12, 7), (12, 40), (8, 5), (30, 14)])
def test_smooth_is_savgol_interp(rng, m, window):
    p = np.cumsum(rng.normal(0, 1, (m, 2)), axis=0)
    win = min(window | 1, m - 1 if (m - 1) % 2 else m - 2)
    ref = signal.savgol_filter(p, win, 3, axis=0, mode="interp")
    np.testing.assert_allclose(K._smooth_nb(p, window), ref, rtol=0, atol=FLOAT_TOL)
    hat = K._savgol_hat(win, 3)
    for i in (0, win // 2, win - 1):
        coeffs = signal.savgol_coeffs(win, 3, pos=i, use="dot")
        np.testing.assert_allclose(hat[i], coeffs, rtol=0, atol=FLOAT_TOL)
    np.testing.assert_array_equal(K._smooth_nb(p[:5], window), p[:5])  # too short: as is


def test_end_tangent_is_polyfit_slope(rng):
    for deg, k in ((1, 3), (2, 6), (2, 11)):
        ss = np.sort(rng.uniform(-1, 0, k))
        ss[-1] = 0.0
        p = np.column_stack([3 * ss + 0.4 * ss**2, -ss + 0.2 * ss**2]) + rng.normal(0, 0.01, (k, 2))
        slope = np.polyfit(ss, p, deg)[deg - 1]
        ux, uy = K._end_tangent_nb(ss, p, deg)
        np.testing.assert_allclose([ux, uy], slope / np.hypot(*slope), rtol=0, atol=FLOAT_TOL)


# -- sampling across and along the body -------------------------------------------------


def _sample(img, x, y):
    return ndimage.map_coordinates(img.astype(np.float64), [np.atleast_1d(y), np.atleast_1d(x)],
                                   order=1, mode="grid-constant", cval=0.0)  # fmt: skip


def test_bilinear_samples_and_chord(rng):
    dark = rng.uniform(0, 1, (13, 22)).astype(np.float32)
    pts = np.column_stack([rng.uniform(-1.5, 23, 40), rng.uniform(-1.5, 14, 40)])
    ref = _sample(dark, pts[:, 0] + 0.25, pts[:, 1] - 0.5)
    np.testing.assert_allclose(K._bil_points(dark, pts, 0.25, -0.5), ref, atol=SAMPLE_TOL)
    qx, qy, nx, ny, half, n_off, contrast = 10.3, 6.2, 0.6, 0.8, 4.5, 19, 0.7
    o = np.linspace(-half, half, n_off)
    v = _sample(dark, qx + nx * o, qy + ny * o)
    wgt = np.clip((v - 0.3 * contrast) / (0.4 * contrast), 0, 1)
    shift, width, peak = K._chord_shift(dark, qx, qy, nx, ny, half, n_off, contrast)
    assert shift == pytest.approx((wgt * o).sum() / wgt.sum(), abs=SAMPLE_TOL)
    assert width == pytest.approx(wgt.sum() * (o[1] - o[0]), abs=SAMPLE_TOL)
    assert peak == pytest.approx(v.max(), abs=SAMPLE_TOL)


def test_march_stops_at_the_half_darkness_edge():
    dark = _bar_dark()  # half darkness at columns 6 and 33
    pts, ok = K._march_nb(dark, 20.1, 11.0, 1.0, 0.0, 30.0, 0.1)  # crossing between samples
    assert ok and pts[-1, 0] == pytest.approx(33.0, abs=0.01) and pts[-1, 1] == 11.0
    np.testing.assert_allclose(np.diff(pts[:-1, 0]), 0.25)
    pts, ok = K._march_nb(dark, 2.0, 11.0, 1.0, 0.0, 30.0, 0.1)  # starts outside
    assert not ok and pts.shape == (0, 2)


def test_refine_and_extend_on_a_bar():
    dark = _bar_dark()
    x = np.linspace(12, 27, 12)
    pts = np.column_stack([x, np.full(12, 11.7)])  # 0.7 px off the middle
    out = K._refine_nb(dark, pts, np.full(12, 3.0), 0.8, 2)
    np.testing.assert_allclose(out[:, 1], 11.0, atol=0.05)  # onto the ridge
    mid = np.column_stack([x, np.full(12, 11.0)])
    for steer in (0.0, 3.0):  # along the tangent / following the mid-line
        ext = K._extend_end_nb(dark, mid, 20.0, 0.2, 11.0, steer, 0.8)
        assert ext[-1, 0] == pytest.approx(33.0, abs=0.05)
        np.testing.assert_allclose(ext[:, 1], 11.0, atol=0.05)
    tilted = mid.copy()
    tilted[:2, 1] += 0.6  # the first end off the middle
    out = K._refine_ends_nb(dark, tilted, 3.0, 3.0, 0.8)
    assert out[0, 1] == pytest.approx(11.0, abs=0.05)
    assert 11.0 < out[1, 1] < 11.6  # tapering
    np.testing.assert_array_equal(out[5:-5], tilted[5:-5])  # beyond two radii: unchanged


def test_centerline_of_a_bar():
    dark = _bar_dark()
    mask = dark > 0.4
    r0, c0 = 5, 3
    box = mask[r0:18, c0:38]
    pad, path, junction = K._mask_path_nb(box)
    dt = cv2.distanceTransform(pad, cv2.DIST_L2, 5)
    out, length, radius, s0, s1, ok = K._centerline_nb(
        path, junction, dt, dark, r0, c0, 20, True, 0.15
    )
    assert ok and out.shape == (20, 2) and radius.shape == (20,)
    assert sorted([out[0, 0], out[-1, 0]]) == pytest.approx([6.0, 33.0], abs=0.05)
    np.testing.assert_allclose(out[:, 1], 11.0, atol=0.1)
    assert length == pytest.approx(np.hypot(*np.diff(out, axis=0).T).sum(), rel=FLOAT_TOL)
    # the radius: the distance transform (padded box) at the points
    ref = _sample(dt, out[:, 0] + 1 - c0, out[:, 1] + 1 - r0)
    np.testing.assert_allclose(radius, ref, rtol=0, atol=SAMPLE_TOL)
    assert s0 == pytest.approx(s1, rel=0.05)  # both ends alike
    short = K._centerline_nb(path[:2], junction[:2], dt, dark, r0, c0, 20, True, 0.15)
    assert short[-1] is False and short[0].shape == (20, 2)
