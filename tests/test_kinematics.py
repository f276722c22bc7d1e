"""Kinematics on exact centerlines from the renderer's ground truth (no image involved)."""

from __future__ import annotations

import numpy as np
import pytest

from robotrack.backlit.kinematics import METRICS, dominant_frequency, frame_table, run_kinematics
from robotrack.synth import render_robot

# One tolerance per quantity (relative unless said otherwise). On exact shapes the
# estimators must be much better than the tracking bounds of the issue.
REL_TOL = {"f_Hz": 0.002, "A_r_mm": 0.01, "A_b_mm": 0.01, "v_phi_mm_s": 0.01,
           "U_r_mm_s": 0.01, "wavelength_mm": 0.01, "length_mm": 0.002}  # fmt: skip
HEADING_TOL_DEG = 0.5
U_ZERO_TOL_MM_S = 0.05


def _truth(**kw):
    res = render_robot(**kw)  # frames are never rendered: only the truth is used
    tr = res.truth
    return np.asarray(tr["centerlines"]), np.asarray(tr["t_s"]), res.fps, tr["metrics"]


def _check(summary, metrics, skip=()):
    for m in REL_TOL:
        if m in skip:
            continue
        assert summary[m] == pytest.approx(metrics[m], rel=REL_TOL[m]), m
    d = (summary["heading_deg"] - metrics["heading_deg"] + 180) % 360 - 180
    assert abs(d) < HEADING_TOL_DEG


@pytest.mark.parametrize(
    "kw",
    [
        dict(f_hz=6.0, amplitude_mm=4.0, speed_mm_s=20.0, heading_deg=30.0, fps=100.0,
             n_frames=120),
        # undersampled stroke: 2.7 frames per cycle
        dict(f_hz=18.5, amplitude_mm=1.5, speed_mm_s=35.0, heading_deg=-120.0, fps=50.0,
             n_frames=150, wavelength_mm=30.0),
    ],
)  # fmt: skip
def test_metrics_match_truth(kw):
    pts, t, fps, metrics = _truth(px_per_mm=6.0, width=64, height=40, **kw)
    summary, per_frame = run_kinematics(pts, t, fps=fps, f_nominal=kw["f_hz"])
    _check(summary, metrics)
    assert summary["f_check"] == "ok"
    assert summary["advancing"]
    for m in METRICS:
        assert np.isfinite(summary[f"{m}_err"]), m
    # tail lateral displacement oscillates with about the amplitude
    lat = per_frame["tail_lateral_mm"]
    assert 0.5 * np.ptp(lat) == pytest.approx(metrics["A_r_mm"], rel=0.1)


def test_not_advancing_uses_orientation():
    pts, t, fps, metrics = _truth(
        px_per_mm=6.0, width=64, height=40, f_hz=2.0, amplitude_mm=6.0, speed_mm_s=0.0,
        heading_deg=100.0, fps=60.0, n_frames=200,
    )  # fmt: skip
    summary, _ = run_kinematics(pts, t, fps=fps)
    assert not summary["advancing"]
    assert abs(summary["U_r_mm_s"]) < U_ZERO_TOL_MM_S
    _check(summary, metrics, skip=("U_r_mm_s",))


def test_gaps_are_tolerated(rng):
    pts, t, fps, metrics = _truth(
        px_per_mm=6.0, width=64, height=40, f_hz=5.0, amplitude_mm=3.0, speed_mm_s=10.0,
        fps=100.0, n_frames=150,
    )  # fmt: skip
    pts = pts.copy()
    drop = rng.choice(len(t), size=15, replace=False)
    pts[drop] = np.nan
    summary, per_frame = run_kinematics(pts, t, fps=fps)
    _check(summary, metrics, skip=("A_b_mm",))
    assert np.isnan(per_frame["tail_lateral_mm"][drop]).all()
    df = frame_table(pts, t, np.isfinite(pts[:, 0, 0]), ["ok"] * len(t), per_frame)
    assert list(df.columns)[:4] == ["frame", "t_s", "tracked", "flag"]
    assert df["tracked"].sum() == len(t) - 15


def test_turning_robot_measured_in_the_co_moving_frame():
    # a slow turn changes nothing in the frame moving with the robot: the metrics equal
    # those of the same stroke swimming straight (a fixed axis would add the path's bend to
    # the tail's swing: -5 % A_r, -7 % v_phi here); the heading is the chord of the run
    kw = dict(px_per_mm=6.0, width=64, height=40, f_hz=4.0, amplitude_mm=4.0, speed_mm_s=40.0,
              fps=100.0, n_frames=150, heading_deg=-60.0)  # fmt: skip
    straight = _truth(turn_deg_s=0.0, **kw)[3]
    pts, t, fps, metrics = _truth(turn_deg_s=12.0, **kw)
    summary, per_frame = run_kinematics(pts, t, fps=fps)
    assert summary["advancing"]
    for m in ("A_r_mm", "A_b_mm", "v_phi_mm_s", "U_r_mm_s"):
        assert summary[m] == pytest.approx(straight[m], rel=REL_TOL[m]), m
    d = (summary["heading_deg"] - metrics["heading_deg"] + 180) % 360 - 180
    assert abs(d) < HEADING_TOL_DEG
    lat = per_frame["tail_lateral_mm"]
    assert 0.5 * np.ptp(lat) == pytest.approx(straight["A_r_mm"], rel=0.1)


def test_wavelength_of_a_mostly_rigid_stroke_is_stable(rng):
    # 60 % of the tail's swing from rigid pitching: the phase along the body is far from
    # linear and the amplitude nearly vanishes near the pivot; tracking-sized noise must not
    # move λ (a hard 10 % amplitude cut moved it by up to 11 % here)
    pts, t, fps, _ = _truth(px_per_mm=6.0, width=64, height=40, f_hz=5.0, amplitude_mm=5.0,
                            speed_mm_s=0.0, rigid_fraction=0.6, fps=100.0, n_frames=100,
                            heading_deg=210.0)  # fmt: skip
    exact = run_kinematics(pts, t, fps=fps)[0]
    assert np.isfinite(exact["v_phi_mm_s"])
    for _ in range(3):
        noisy = run_kinematics(pts + rng.normal(0.0, 0.02, pts.shape), t, fps=fps)[0]
        assert noisy["v_phi_mm_s"] == pytest.approx(exact["v_phi_mm_s"], rel=REL_TOL["v_phi_mm_s"])


def test_whole_cycles_all_counted():
    # 101 frames at 100 fps span 4.9995 cycles of a 4.9995 Hz stroke: with the frame
    # interval that the last frame closes, that is 5 whole cycles (as in the truth); a
    # frequency a hair below 5 Hz must not drop one
    pts, t, fps, metrics = _truth(
        px_per_mm=6.0,
        width=64,
        height=40,
        f_hz=4.9995,
        amplitude_mm=3.0,
        speed_mm_s=10.0,
        fps=100.0,
        n_frames=101,
    )
    summary, _ = run_kinematics(pts, t, fps=fps)
    assert summary["n_cycles"] == metrics["n_cycles"] == 5
    assert summary["n_blocks"] == 5


def test_nothing_tracked_gives_nan():
    pts = np.full((20, 50, 2), np.nan)
    summary, _ = run_kinematics(pts, np.arange(20) / 50.0, fps=50.0)
    assert all(np.isnan(summary[m]) for m in METRICS)


def test_dominant_frequency_sub_bin(rng):
    t = np.arange(90) / 30.0
    y = 2.0 * np.sin(2 * np.pi * 4.37 * t + 0.4) + rng.normal(0, 0.1, t.size)
    assert dominant_frequency(t, y) == pytest.approx(4.37, rel=2e-3)
