"""Static dust stays in the background, only robot-sized static patches are filled, and the
second (masked) pass removes the bias where a faint body dwells."""

from __future__ import annotations

import numpy as np

from robotrack.backlit.background import darkness, estimate_background, mask_background
from robotrack.backlit.tracking import _min_area_px

BG_REL_TOL = 0.02  # relative error of the back-light estimate
DARK_TOL = 0.03  # darkness of the bare back-light (dust included), dimensionless
DWELL_TOL = 0.01  # relative bias of the back-light over a band the body dwells on


def _scene(rng, n=30, h=70, w=110):
    yy, xx = np.mgrid[0:h, 0:w]
    light = 200.0 * (1 - 0.3 * (((xx - w / 2) / w) ** 2 + ((yy - h / 2) / h) ** 2))
    speck = (xx - 80) ** 2 + (yy - 50) ** 2 <= 2.5**2  # static dust: part of the back-light
    light[speck] *= 0.4
    frames = np.empty((n, h, w), np.float32)
    for i in range(n):
        img = light.copy()
        img[25:35, 10:50] *= 0.4  # a body that never moves (400 px)
        c = 55 + int(30 * np.sin(2 * np.pi * i / n))  # a blob that moves across
        img[8:18, c : c + 8] *= 0.3
        if i >= 2:  # a small part of the robot that dwells there in all but two frames
            img[50:56, 20:30] *= 0.5
        frames[i] = img + rng.normal(0, 2.0, (h, w))
    return frames, light, speck


def test_dust_speck_is_kept_static_body_filled(rng):
    frames, light, speck = _scene(rng)
    bg = estimate_background(frames, fill_size_px=31, min_fill_area_px=150)
    rel = np.abs(bg - light) / light
    assert rel[speck].mean() < BG_REL_TOL  # the speck is in the background...
    assert abs(float(darkness(frames[0], bg)[speck].mean())) < DARK_TOL  # ...so not in the darkness
    assert rel[25:35, 10:50].max() < BG_REL_TOL  # the static body is filled
    assert rel[50:56, 20:30].mean() < BG_REL_TOL  # so is the small patch the robot uncovers
    # without the area limit the speck is filled too and shows up as a dark spot
    bg0 = estimate_background(frames, fill_size_px=31)
    assert float(darkness(frames[0], bg0)[speck].mean()) > 0.3


def test_min_area_is_the_smallest_silhouette():
    # 0.08 of the body's outline area L x d, at least 15 px
    assert _min_area_px(10.0, 1.63, 32.0) == 0.08 * 32.0 * 1.63 * 100.0
    assert _min_area_px(0.5, 1.63, 32.0) == 15.0


def _dwell_scene(rng, n=40, h=60, w=100, noise=6.0):
    yy, xx = np.mgrid[0:h, 0:w]
    light = 200.0 * (1 - 0.3 * (((xx - w / 2) / w) ** 2 + ((yy - h / 2) / h) ** 2))
    frames = np.empty((n, h, w), np.float32)
    for i in range(n):
        img = light.copy()
        # a faint body (15 % darker) over the same band in 3 frames out of 4, elsewhere else
        r0 = 25 if i % 4 else 5
        img[r0 : r0 + 8, 20:80] *= 0.85
        frames[i] = img + rng.normal(0, noise, (h, w))
    return frames, light


def test_mask_background_removes_the_dwell_bias(rng):
    frames, light = _dwell_scene(rng)
    first = estimate_background(frames, fill_size_px=31)
    band = np.s_[27:31, 25:75]
    # the high percentile over a band covered 3/4 of the time is biased dark
    bias_first = float(np.mean(first[band] / light[band])) - float(np.median(first / light))
    assert bias_first < -2.0 * DWELL_TOL
    second = mask_background(frames, first, margin_px=2.0)
    bias = float(np.mean(second[band] / light[band])) - float(np.median(second / light))
    assert abs(bias) < DWELL_TOL
    assert np.median(np.abs(second / light - 1)) < BG_REL_TOL
