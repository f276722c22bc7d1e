"""Segmentation: thresholds, choice among components, holes, no robot."""

from __future__ import annotations

import cv2
import numpy as np

from robotrack.backlit.segment import auto_thresholds, noise_sigma, segment

NOISE_REL_TOL = 0.15


def _dark(rng, h=70, w=110, sigma=0.02):
    d = rng.normal(0, sigma, (h, w)).astype(np.float32)
    body = np.zeros((h, w), np.uint8)
    cv2.line(body, (15, 35), (90, 40), 1, 7)
    d[body > 0] += 0.45  # translucent body
    cv2.circle(body, (15, 35), 6, 1, -1)
    d[
        (body > 0) & (np.hypot(*np.mgrid[0:h, 0:w][::-1] - np.array([15, 35])[:, None, None]) < 6)
    ] = 0.95
    d[5:8, 100:103] += 0.8  # debris, small
    return d


def test_noise_and_thresholds(rng):
    d = _dark(rng)
    assert noise_sigma(d) == __import__("pytest").approx(0.02, rel=NOISE_REL_TOL)
    th = auto_thresholds(d)
    assert 5 * 0.02 * 0.8 < th.low < 0.45  # above the noise, below the faint body
    assert th.high > th.low


def test_segment_picks_the_body(rng):
    d = _dark(rng)
    th = auto_thresholds(d)
    seg = segment(d, th, min_area_px=50)
    assert seg is not None
    r0, c0, r1, c1 = seg.box
    assert c0 <= 12 and c1 >= 90 and 25 <= r0 and r1 <= 48
    assert not seg.touches_edge
    assert seg.hole_area_px == 0


def test_no_robot_and_continuity(rng):
    d = rng.normal(0, 0.02, (60, 120)).astype(np.float32)
    th = auto_thresholds(_dark(rng))
    assert segment(d, th, min_area_px=50) is None
    # two equal bodies: the one near the previous position wins
    d[10:16, 5:45] += 0.5
    d[40:46, 70:110] += 0.5
    seg = segment(d, th, min_area_px=50, previous=(90.0, 43.0), previous_area_px=240.0)
    assert seg.box[1] >= 65
    seg = segment(d, th, min_area_px=50, previous=(25.0, 13.0), previous_area_px=240.0)
    assert seg.box[1] <= 10


def test_hole_and_edge(rng):
    d = rng.normal(0, 0.02, (60, 90)).astype(np.float32)
    ring = np.zeros((60, 90), np.uint8)
    cv2.circle(ring, (45, 30), 15, 1, 5)
    d[ring > 0] += 0.6
    th = auto_thresholds(d)
    seg = segment(d, th, min_area_px=50)
    assert seg.hole_area_px > 100
    d2 = rng.normal(0, 0.02, (60, 90)).astype(np.float32)
    d2[20:26, 0:40] += 0.6
    seg2 = segment(d2, th, min_area_px=50)
    assert seg2.touches_edge
