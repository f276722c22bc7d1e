"""Centerline extraction on drawn silhouettes with a known midline."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from robotrack.backlit.skeleton import extract_centerline, longest_path, resample_curve, tls_rms

CENTERLINE_RMS_TOL_PX = 0.35
LENGTH_REL_TOL = 0.015


def test_longest_path_ignores_spurs():
    sk = np.zeros((20, 40), bool)
    sk[10, 2:38] = True
    sk[4:10, 20] = True  # spur
    path = longest_path(sk)
    assert {tuple(path[0]), tuple(path[-1])} == {(10, 2), (10, 37)}
    assert len(path) == 36
    assert longest_path(np.zeros((5, 5), bool)).shape == (0, 2)


def test_resample_and_tls():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    out = resample_curve(pts, 8)
    seg = np.hypot(*np.diff(out, axis=0).T)
    np.testing.assert_allclose(seg, 1.0, atol=1e-9)
    line = np.column_stack([np.arange(10.0), 2 * np.arange(10.0) + 1])
    assert tls_rms(line) == pytest.approx(0.0, abs=1e-9)
    zig = np.array([[i, (-1) ** i] for i in range(200)], float)
    assert tls_rms(zig) == pytest.approx(1.0, rel=1e-3)


def _draw(h=90, w=170, ss=4, amp=9.0, radius=4.0, head_radius=7.0):
    """Anti-aliased darkness image of a sine band with a wide dark head at the left."""
    x = np.linspace(20, 150, 400)
    y = 45 + amp * np.sin(2 * np.pi * (x - 20) / 110)
    big = np.zeros((h * ss, w * ss), np.uint8)
    poly = np.column_stack([(x + 0.5) * ss, (y + 0.5) * ss]).round().astype(np.int32)
    cv2.polylines(big, [poly], False, 255, thickness=int(2 * radius * ss))
    cv2.circle(big, tuple(poly[0]), int(radius * ss), 255, -1)
    cv2.circle(big, tuple(poly[-1]), int(radius * ss), 255, -1)
    head = np.zeros_like(big)
    cv2.circle(head, tuple(poly[0] + [int(3 * ss), 0]), int(head_radius * ss), 255, -1)
    body = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA) / 255.0
    hd = cv2.resize(head, (w, h), interpolation=cv2.INTER_AREA) / 255.0
    dark = np.maximum(0.5 * body, 0.9 * hd).astype(np.float32)
    # true midline: from the left edge of the head disc to the right cap
    mid = np.column_stack([x, y])
    return dark, mid, head_radius


def test_extract_centerline_subpixel(rng):
    dark, mid, _ = _draw()
    noisy = dark + rng.normal(0, 0.02, dark.shape).astype(np.float32)
    noisy = cv2.GaussianBlur(noisy, (0, 0), 0.8)
    mask = noisy > 0.2
    cl = extract_centerline(mask, noisy, n_points=50)
    assert cl is not None
    pts = cl.points if cl.end_scores[0] > cl.end_scores[1] else cl.points[::-1]
    # head scored as the wide dark end (left)
    assert pts[0, 0] < pts[-1, 0]
    # interior points lie on the true midline (distance to the polyline)
    inner = pts[8:-3]
    dist = np.min(np.hypot(inner[:, None, 0] - mid[None, :, 0],
                           inner[:, None, 1] - mid[None, :, 1]), axis=1)  # fmt: skip
    assert np.sqrt(np.mean(dist**2)) < CENTERLINE_RMS_TOL_PX
    # tail tip at the rounded cap: radius 4 beyond the last midline point
    tail_tip = mid[-1] + [4.0, 0.0]
    assert np.hypot(*(pts[-1] - tail_tip)) < 1.5
    seg = np.hypot(*np.diff(pts, axis=0).T)
    assert np.ptp(seg) < 0.05 * seg.mean()
    assert cl.length_px == pytest.approx(seg.sum(), rel=1e-9)
    # length: the midline, the head disc reaching 4 px before it, the 4 px tail cap
    true_len = np.hypot(*np.diff(mid, axis=0).T).sum() + 4.0 + 4.0
    assert cl.length_px == pytest.approx(true_len, rel=LENGTH_REL_TOL)


def test_extract_centerline_offset_and_empty():
    dark, _, _ = _draw()
    mask = dark > 0.25
    rows, cols = np.nonzero(mask)
    r0, c0 = rows.min(), cols.min()
    sub = mask[r0 : rows.max() + 1, c0 : cols.max() + 1]
    a = extract_centerline(mask, dark)
    b = extract_centerline(sub, dark, offset=(r0, c0))
    np.testing.assert_allclose(a.points, b.points, atol=1e-4)
    tiny = np.zeros((5, 5), bool)
    tiny[2, 2] = True
    assert extract_centerline(tiny, np.zeros((5, 5), np.float32)) is None


TIP_TOL_PX = 0.6


def _draw_free_tip(cap, ss=4, radius=4.0, kappa=0.03, ramp=25.0):
    """Darkness of a band bent at constant curvature ``kappa`` (1/px) whose curvature
    falls linearly to zero over the last ``ramp`` px (a free elastic tail end), with a
    round or flat tail cap. Returns the image, the true tip and the tip's tangent."""
    s = np.arange(0.0, 150.0, 0.25)
    kap = kappa * np.clip((s[-1] - s) / ramp, 0.0, 1.0)
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (kap[1:] + kap[:-1]) * 0.25)]) - 1.0
    mid = np.column_stack([np.cumsum(np.cos(theta)) * 0.25, np.cumsum(np.sin(theta)) * 0.25])
    mid += 12.3 - mid.min(axis=0)
    w, h = (np.ceil(mid.max(axis=0)) + 13).astype(int)
    u = np.array([np.cos(theta[-1]), np.sin(theta[-1])])
    tan = np.column_stack([np.cos(theta), np.sin(theta)])
    nrm = np.column_stack([-tan[:, 1], tan[:, 0]])
    poly = np.vstack([mid + radius * nrm, (mid - radius * nrm)[::-1]])
    big = np.zeros((h * ss, w * ss), np.uint8)
    cv2.fillPoly(big, [((poly + 0.5) * ss).round().astype(np.int32)], 255)
    centre = ((mid[0] + 0.5) * ss).round().astype(int)
    cv2.circle(big, (int(centre[0]), int(centre[1])), int(radius * ss), 255, -1)
    tip = mid[-1].copy()
    if cap == "round":
        end = ((mid[-1] + 0.5) * ss).round().astype(int)
        cv2.circle(big, (int(end[0]), int(end[1])), int(radius * ss), 255, -1)
        tip = mid[-1] + radius * u
    body = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA) / 255.0
    return (0.5 * body).astype(np.float32), tip, u


@pytest.mark.parametrize("cap", ["round", "flat"])
def test_free_straight_tip_end_point(rng, cap):
    # the end must not curl back (the quadratic continuation) nor overshoot sideways
    dark, tip, u = _draw_free_tip(cap)
    dark = cv2.GaussianBlur(dark + rng.normal(0, 0.01, dark.shape).astype(np.float32), (0, 0), 0.7)
    cl = extract_centerline(dark > 0.2, dark, n_points=50)
    assert cl is not None
    near_last = np.hypot(*(cl.points[-1] - tip)) < np.hypot(*(cl.points[0] - tip))
    pts = cl.points if near_last else cl.points[::-1]
    err = pts[-1] - tip
    lateral = abs(err[0] * -u[1] + err[1] * u[0])
    along = err @ u
    assert lateral < TIP_TOL_PX
    assert abs(along) < 2 * TIP_TOL_PX


def _neighbours(skel: np.ndarray) -> np.ndarray:
    """Set 8-neighbours of every pixel."""
    k = np.ones((3, 3), np.float32)
    k[1, 1] = 0
    return cv2.filter2D(skel.astype(np.uint8), cv2.CV_16S, k, borderType=cv2.BORDER_CONSTANT)


@pytest.mark.parametrize("shape", ["band", "thick_head", "tee", "ring"])
def test_thinning_is_one_pixel_wide_and_connected(shape):
    """The compiled Zhang-Suen thinning with its corner clean-up: one 8-connected
    component, no 2x2 block, inside the silhouette; junctions only where the shape forks;
    a ring stays a closed loop (no end)."""
    from robotrack.backlit._kernels import _skeletonize_nb

    img = np.zeros((70, 150), np.uint8)
    x = np.arange(10, 140)
    pts = np.column_stack([x, 35 + 12 * np.sin(x / 17.0)]).astype(np.int32)
    if shape in ("band", "thick_head", "tee"):
        cv2.polylines(img, [pts], False, 1, thickness=9)
    if shape == "thick_head":
        cv2.circle(img, (12, 35), 13, 1, -1)
    if shape == "tee":
        y_band = int(round(35 + 12 * np.sin(75 / 17.0)))  # the stem ends on the band
        cv2.line(img, (75, 66), (75, y_band), 1, thickness=7)
    if shape == "ring":
        cv2.ellipse(img, (75, 35), (50, 22), 10, 0, 360, 1, thickness=8)
    mask = img.astype(bool)
    skel = _skeletonize_nb(mask)
    assert skel.dtype == bool and skel.shape == mask.shape
    assert np.all(mask[skel])
    n_lab, _ = cv2.connectedComponents(skel.astype(np.uint8), connectivity=8)
    assert n_lab - 1 == 1
    blocks = skel[:-1, :-1] & skel[1:, :-1] & skel[:-1, 1:] & skel[1:, 1:]
    assert not blocks.any()
    nb = _neighbours(skel)[skel]
    ends, forks = int(np.sum(nb == 1)), int(np.sum(nb >= 3))
    if shape == "ring":
        assert ends == 0 and forks == 0
    elif shape == "tee":
        assert ends == 3 and 1 <= forks <= 3  # the fork (up to 3 pixels meeting there)
    else:
        assert ends == 2 and forks == 0
    # the longest path of the tee runs along the band, end to end, not up the stem
    if shape == "tee":
        path = longest_path(skel)
        assert abs(int(path[0, 1]) - int(path[-1, 1])) > 100


def test_zhang_suen_table():
    """The deletion table against the conditions of Zhang & Suen (1984), by hand: neighbour
    bits P2 (north) ... P9 (north-west) clockwise."""
    from robotrack.backlit._kernels import _ZS_LUT

    def code(*set_):  # neighbours by name P2..P9
        return sum(1 << (p - 2) for p in set_)

    assert _ZS_LUT.shape == (2, 256)
    for second in (0, 1):
        assert not _ZS_LUT[second, code()]  # isolated pixel: B < 2
        assert not _ZS_LUT[second, code(4)]  # end of a line: B < 2
        assert not _ZS_LUT[second, 255]  # interior: B = 8
        assert not _ZS_LUT[second, code(2, 6)]  # middle of a vertical line: A = 2
    # a pixel on a block's east edge (the block to its west: P2, P6, P7, P8, P9) goes in the
    # first sub-iteration (P4 = 0), not in the second (P2 P6 P8 = 1) ...
    assert _ZS_LUT[0, code(2, 6, 7, 8, 9)] and not _ZS_LUT[1, code(2, 6, 7, 8, 9)]
    # ... and one on its west edge (P2 ... P6) the other way round
    assert _ZS_LUT[1, code(2, 3, 4, 5, 6)] and not _ZS_LUT[0, code(2, 3, 4, 5, 6)]
