"""Background estimation, flicker gain and darkness on small non-square synthetic stacks."""

from __future__ import annotations

import numpy as np
import pytest

from robotrack.backlit.background import darkness, estimate_background, frame_gain, sample_indices

BG_REL_TOL = 0.02  # relative error of the back-light estimate
GAIN_TOL = 0.005


def _scene(rng, n=30, h=60, w=90):
    yy, xx = np.mgrid[0:h, 0:w]
    light = 200.0 * (1 - 0.3 * (((xx - w / 2) / w) ** 2 + ((yy - h / 2) / h) ** 2))
    frames = np.empty((n, h, w), np.float32)
    for i in range(n):
        img = light.copy()
        img[25:35, 10:40] *= 0.4  # a body that never moves
        c = 45 + int(30 * np.sin(2 * np.pi * i / n))  # a blob that moves across
        img[10:20, c : c + 8] *= 0.3
        frames[i] = img + rng.normal(0, 2.0, (h, w))
    return frames, light


def test_static_body_is_filled_from_surroundings(rng):
    frames, light = _scene(rng)
    bg = estimate_background(frames, fill_size_px=31)
    rel = np.abs(bg - light) / light
    assert rel[25:35, 10:40].max() < BG_REL_TOL  # covered in every frame
    assert rel[10:20].max() < BG_REL_TOL  # covered some of the time
    assert np.median(rel) < 0.01


def test_temporal_only_keeps_the_static_body(rng):
    frames, light = _scene(rng)
    bg = estimate_background(frames, method="temporal")
    assert (bg[28:32, 15:35] / light[28:32, 15:35]).max() < 0.5
    with pytest.raises(ValueError):
        estimate_background(frames, method="bogus")


def test_gain_and_darkness(rng):
    frames, light = _scene(rng)
    bg = estimate_background(frames, fill_size_px=31)
    frame = frames[3] * 1.07
    g = frame_gain(frame, bg)
    assert g == pytest.approx(1.07, abs=GAIN_TOL)
    d = darkness(frame, bg, gain=g)
    assert d.dtype == np.float32
    assert abs(float(np.median(d))) < 0.01
    assert float(d[28:32, 15:35].mean()) == pytest.approx(0.6, abs=0.03)
    d2 = darkness(frame, (1.0 / bg).astype(np.float32), gain=g, reciprocal=True)
    np.testing.assert_allclose(d, d2, atol=1e-5)


def test_sample_indices():
    idx = sample_indices(1000, n_samples=41)
    assert idx[0] == 0 and idx[-1] == 999 and len(idx) == 41
    assert list(sample_indices(3, n_samples=41)) == [0, 1, 2]
    assert sample_indices(0).size == 0


def test_order_statistic_matches_partition():
    from robotrack.backlit.background import _order_statistic

    rng = np.random.default_rng(5)
    for dtype, top in ((np.uint8, 255), (np.uint16, 4095), (np.uint16, 65535)):
        stack = rng.integers(0, top + 1, (9, 13, 22)).astype(dtype)
        for k in (0, 4, 8):
            want = np.partition(stack, k, axis=0)[k].astype(np.float32)
            assert np.array_equal(_order_statistic(stack, k), want)
    floats = rng.random((7, 5, 6)).astype(np.float32)
    assert np.array_equal(_order_statistic(floats, 3), np.partition(floats, 3, axis=0)[3])
