"""robotrack.backlit.shape: co-moving coordinates and curvature of centerline tables."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from _waves import axis_wave
from robotrack.backlit.kinematics import run_kinematics
from robotrack.backlit.shape import (
    BODY_FRAME_COLUMNS,
    CURVATURE_COLUMNS,
    body_frame,
    centerline_points,
    curvature,
)
from robotrack.errors import RobotrackError

F, LAM, U, A = 5.0, 30.0, 15.0, 3.0  # 100 fps: half a period is 10 frames


def _wide(df, column):
    return df.pivot(index="frame", columns="i", values=column).to_numpy()


@pytest.mark.parametrize("speed", [U, 0.0])
def test_body_frame_of_an_exact_wave(speed):
    table, xi, t = axis_wave(f=F, lam=LAM, U=speed, A=A)
    bf = body_frame(table, f_hz=F)
    assert tuple(bf.columns) == BODY_FRAME_COLUMNS
    k, w = 2 * np.pi / LAM, 2 * np.pi * F
    np.testing.assert_allclose(_wide(bf, "lateral_mm"), A * np.sin(k * xi - w * t[:, None]),
                               atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(_wide(bf, "axial_mm"), np.tile(xi.mean() - xi, (t.size, 1)),
                               atol=1e-9)  # fmt: skip
    forward = _wide(bf, "axial_mm") + speed * (t - t[0])[:, None]
    np.testing.assert_allclose(_wide(bf, "forward_mm"), forward, atol=1e-6)
    seg = np.hypot(np.diff(_wide(table, "x_mm"), axis=1), np.diff(_wide(table, "y_mm"), axis=1))
    np.testing.assert_allclose(_wide(bf, "s_mm")[:, 1:], np.cumsum(seg, axis=1), atol=1e-12)


@pytest.mark.parametrize("turn", [0.0, 25.0])
def test_body_frame_lateral_is_the_kinematics_tail_lateral(turn):
    """The same co-moving frame as frames.csv's tail_lateral_mm (a turning robot too)."""
    from robotrack.synth import render_robot

    r = render_robot(n_frames=90, fps=100.0, f_hz=6.0, amplitude_mm=3.0, wavelength_mm=30.0,
                     speed_mm_s=15.0, heading_deg=30.0, turn_deg_s=turn, width=64, height=32,
                     px_per_mm=1.0)  # fmt: skip
    cl, t = np.asarray(r.truth["centerlines"]), np.asarray(r.truth["t_s"])
    summary, per_frame = run_kinematics(cl, t, fps=100.0)
    T, n, _ = cl.shape
    table = pd.DataFrame({"frame": np.repeat(np.arange(T), n), "t_s": np.repeat(t, n),
                          "i": np.tile(np.arange(n), T), "x_mm": cl[..., 0].ravel(),
                          "y_mm": cl[..., 1].ravel()})  # fmt: skip
    bf = body_frame(table, f_hz=summary["f_Hz"])
    tail = _wide(bf, "lateral_mm")[:, -1]
    np.testing.assert_allclose(tail, per_frame["tail_lateral_mm"], atol=0.01)  # mm


def test_centerline_points_and_bad_tables():
    table, _, t = axis_wave(n_frames=10)
    table.loc[(table["frame"] == 3) & (table["i"] == 7), "x_mm"] = np.nan
    frames, times, pts = centerline_points(table.sample(frac=1.0, random_state=1))
    assert list(frames) == [f for f in range(10) if f != 3]
    np.testing.assert_allclose(times, t[frames])
    assert pts.shape == (9, 50, 2) and np.isfinite(pts).all()
    with pytest.raises(RobotrackError, match="lacks column"):
        centerline_points(table.drop(columns="t_s"))
    empty = body_frame(table.iloc[0:0])
    assert tuple(empty.columns) == BODY_FRAME_COLUMNS and len(empty) == 0
    assert tuple(curvature(table.iloc[0:0]).columns) == CURVATURE_COLUMNS


def test_curvature_of_a_circle_and_its_sign():
    R = 12.0
    theta = np.linspace(0.2, 2.6, 40)  # counterclockwise in (x, y): κ = +1/R
    for sign in (1.0, -1.0):
        table = pd.DataFrame({"frame": 0, "t_s": 0.0, "i": np.arange(theta.size),
                              "x_mm": R * np.cos(theta), "y_mm": sign * R * np.sin(theta)})  # fmt: skip
        kappa = curvature(table, window_mm=5.0)["curvature_per_mm"].to_numpy()
        # the smoothing's own bias (a cubic over 0.4 R of the arc): < 1 % inside, 3 % at
        # the ends (fitted to the end windows)
        np.testing.assert_allclose(kappa[5:-5], sign / R, rtol=0.01)
        np.testing.assert_allclose(kappa, sign / R, rtol=0.03)


def test_curvature_bad_options():
    table, _, _ = axis_wave(n_frames=3)
    with pytest.raises(RobotrackError, match="polyorder"):
        curvature(table, polyorder=1)
    with pytest.raises(RobotrackError, match="window_mm"):
        curvature(table, window_mm=0.0)
    with pytest.raises(RobotrackError, match="too few"):
        curvature(table[table["i"] < 4])
