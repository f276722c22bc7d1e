"""The flow stage (issue 17) on renders of known flows: the renderer's truth, the linker,
the flow map, the noise-corrected temperature, the co-moving frame and bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from robotrack.errors import RobotrackError
from robotrack.flow import (
    MAP_COLUMNS,
    PLANE_COLUMNS,
    SUMMARY_COLUMNS,
    TRACK_COLUMNS,
    VELOCITY_COLUMNS,
    flow_summary_columns,
    link_grains,
    measure_flow,
)
from robotrack.synth.flow import flow_velocity, render_flow, robot_track, score_tracks, truth_table

PPM, FPS = 10.0, 50.0
LINKS_CORRECT, STEPS_RECOVERED, MAP_RMS, T_REL = 0.99, 0.95, 0.05, 0.30


def _map_rms(res, truth) -> float:
    """RMS error of the cells with >= 20 samples against the true field at their samples,
    as a fraction of the top speed (lab frame)."""
    vel = res.velocities
    u, v = flow_velocity(truth, vel["x_mm"], vel["y_mm"])
    idx = res.grid.index(vel["x_mm"].to_numpy(), vel["y_mm"].to_numpy())
    n = res.grid.count(idx)
    with np.errstate(invalid="ignore"):
        tu, tv = res.grid.count(idx, u) / n, res.grid.count(idx, v) / n
    fm = res.flow_map
    ok = (fm["n"] >= 20).to_numpy()
    assert ok.sum() >= 10
    err = np.hypot(fm["u_mm_s"].to_numpy() - tu, fm["v_mm_s"].to_numpy() - tv)[ok]
    return float(np.sqrt(np.mean(err**2)) / truth["flow"]["speed_mm_s"])


@pytest.fixture(scope="module")
def translation():
    r = render_flow(flow="translation", n_frames=30, width=256, height=160, seed=4)
    return r, r.array()


def test_render_truth_ids_velocities_and_jitter():
    r = render_flow(flow="shear", n_frames=12, width=160, height=96, seed=2, jitter_mm=0.03)
    t = truth_table(r.truth)
    assert list(t.columns) == ["frame", "t_s", "particle", "x_mm", "y_mm", "r_mm", "u_mm_s",
                               "v_mm_s"]  # fmt: skip
    u, v = flow_velocity(r.truth, t["x_mm"], t["y_mm"])
    # the truth's velocity is the field at the advected (un-jittered) position: the field
    # at the grain's own position differs by the shear rate times the offset (~0.05 mm)
    assert np.allclose(t["v_mm_s"], 0.0)
    assert np.sqrt(np.mean((t["u_mm_s"] - u) ** 2)) < 0.3
    assert np.abs(t["u_mm_s"]).max() <= r.truth["flow"]["speed_mm_s"] * 1.15
    # successive steps: mean = the field's, spread about it = the jitter's known variance
    t = t.sort_values(["particle", "frame"])
    same = (t["particle"].diff() == 0) & (t["frame"].diff() == 1)
    du = t["x_mm"].diff()[same] * FPS - t["u_mm_s"].shift()[same]
    dv = t["y_mm"].diff()[same] * FPS
    step_var = 0.5 * (np.var(du) + np.var(dv))
    assert step_var == pytest.approx(r.truth["T_step_mm2_s2"], rel=0.1)
    assert r.truth["T_mm2_s2"] == pytest.approx((0.03 * FPS) ** 2)
    frames = r.array()
    assert frames.shape == (12, 96, 160) and frames.dtype == np.uint8


def _noisy_detections(truth, sigma_mm, rng):
    t = truth_table(truth)
    t["x_mm"] += rng.normal(0, sigma_mm, len(t))
    t["y_mm"] += rng.normal(0, sigma_mm, len(t))
    t["r_mm"] *= 1 + rng.normal(0, 0.03, len(t))
    return t.drop(columns=["particle", "u_mm_s", "v_mm_s", "t_s"]).sample(frac=1, random_state=1)


@pytest.mark.parametrize("method", ["predictive", "trackpy"])
def test_link_grains_dense_bed(method, rng):
    # phi 0.55, 3 px a frame, the detections the truth with 0.3 px of localisation noise
    r = render_flow(flow="vortex", n_frames=10, phi=0.55, width=256, height=160, seed=7)
    det = _noisy_detections(r.truth, 0.03, rng)
    tracks = link_grains(det, max_step_mm=0.5, fps=FPS, method=method)
    assert list(tracks.columns[:6]) == TRACK_COLUMNS
    assert tracks["frame"].is_monotonic_increasing
    assert tracks["t_s"].to_numpy() == pytest.approx(tracks["frame"].to_numpy() / FPS)
    s = score_tracks(tracks, r.truth)
    assert s["link_correct_fraction"] >= LINKS_CORRECT
    assert s["steps_recovered_fraction"] >= STEPS_RECOVERED


def test_link_grains_gaps_and_bad_tables():
    det = pd.DataFrame({"frame": [0, 0, 1, 1, 3], "x_mm": [1.0, 2.0, 1.1, 2.1, 1.2],
                        "y_mm": [1.0] * 5, "r_mm": [0.3] * 5})  # fmt: skip
    tr = link_grains(det)
    assert tr["particle"].tolist() == [0, 1, 0, 1, 2]  # frame 2 missing: the tracks end
    assert tr["t_s"].isna().all()
    with pytest.raises(RobotrackError, match="lack columns r_mm"):
        link_grains(det.drop(columns="r_mm"))
    with pytest.raises(RobotrackError, match="must be > 0"):
        link_grains(det, max_step_mm=0.0)
    with pytest.raises(RobotrackError, match="unknown linking method"):
        link_grains(det, method="nearest")


def test_measure_flow_translation_accuracy_and_tables(translation):
    r, frames = translation
    res = measure_flow(frames, px_per_mm=PPM, fps=FPS, jobs=1)
    s = score_tracks(res.tracks, r.truth)
    assert s["link_correct_fraction"] >= LINKS_CORRECT
    assert s["steps_recovered_fraction"] >= STEPS_RECOVERED
    assert _map_rms(res, r.truth) <= MAP_RMS
    assert list(res.tracks.columns) == TRACK_COLUMNS
    assert list(res.velocities.columns) == VELOCITY_COLUMNS
    assert list(res.flow_map.columns) == MAP_COLUMNS
    assert list(res.summary.index) == SUMMARY_COLUMNS
    assert len(res.velocities) == res.summary["n_links"] > 0
    assert res.summary["map_frame"] == "lab" and res.parameters["map_frame"] == "lab"
    assert res.summary["speed_mean_mm_s"] == pytest.approx(r.truth["flow"]["speed_mm_s"], rel=0.05)
    # velocities: the link's step at its middle
    v = res.velocities
    assert np.isclose(v["t_s"], (v["frame"] + 0.5) / FPS).all()
    assert res.flow_map["phi_over_phi_o"].isna().all()  # no reference


def test_temperature_noise_correction(translation):
    """The naive single-step variance is mostly localisation noise; the corrected one is
    the jitter's."""
    r, frames = translation
    res = measure_flow(frames, px_per_mm=PPM, fps=FPS, jobs=2)
    t_true = r.truth["T_mm2_s2"]
    assert abs(res.summary["T_naive_mm2_s2"] / t_true - 1) > 0.6
    assert res.summary["T_mm2_s2"] == pytest.approx(t_true, rel=T_REL)
    assert 0 < res.summary["localisation_noise_mm"] * PPM < 0.5  # px


def test_roi_limits_the_grains_and_the_map(translation):
    r, frames = translation
    res = measure_flow(frames[:6], px_per_mm=PPM, fps=FPS, roi=(15.0, 12.0, 5.0, 2.0), jobs=1)
    tr = res.tracks
    assert tr["x_mm"].between(5.0, 15.0).all() and tr["y_mm"].between(2.0, 12.0).all()
    fm = res.flow_map
    assert fm["x_mm"].between(4.0, 16.0).all() and fm["y_mm"].between(1.0, 13.0).all()
    assert res.parameters["roi_mm"] == [5.0, 2.0, 15.0, 12.0]
    with pytest.raises(RobotrackError, match="outside the frame"):
        measure_flow(frames[:3], px_per_mm=PPM, fps=FPS, roi=(5.0, 2.0, 40.0, 12.0))


@pytest.mark.parametrize("flow", ["rotation", "shear"])
def test_measure_flow_gradients(flow):
    r = render_flow(flow=flow, n_frames=25, width=256, height=160, seed=5)
    res = measure_flow(r.array(), px_per_mm=PPM, fps=FPS, jobs=2)
    s = score_tracks(res.tracks, r.truth)
    assert s["link_correct_fraction"] >= LINKS_CORRECT
    assert _map_rms(res, r.truth) <= MAP_RMS


@pytest.fixture(scope="module")
def burrow(tmp_path_factory):
    r = render_flow(flow="burrow", n_frames=14, width=640, height=240, phi=0.55, seed=3,
                    speed_mm_s=15.0)  # fmt: skip
    folder = tmp_path_factory.mktemp("track")
    robot_track(r.truth).to_csv(folder / "frames.csv", index=False)
    return r, r.array(), folder


def test_follow_track_co_moving_map(burrow):
    r, frames, folder = burrow
    res = measure_flow(frames, px_per_mm=PPM, fps=FPS, follow_track=folder, reference=frames)
    s = res.summary
    assert s["map_frame"] == "robot" and s["robot_found_fraction"] == 1.0
    assert s["robot_speed_mm_s"] == pytest.approx(15.0, rel=0.01)
    fm = res.flow_map
    far = (fm["n"] >= 20) & ((fm["x_mm"] < -40) | (fm["y_mm"].abs() > 8))
    # the bed at rest in the lab streams past the robot at its speed
    assert far.sum() >= 10
    assert fm.loc[far, "u_mm_s"].median() == pytest.approx(-15.0, rel=0.05)
    assert fm.loc[far, "lab_speed_mm_s"].median() < 1.0
    assert s["flow_speed_head_mm_s"] > 2 * s["flow_speed_tail_mm_s"]  # pushed at the head
    # a reference: phi/phi_o, the bed's (the burrow's own frames) ~1 far from the robot
    assert fm.loc[far, "phi_over_phi_o"].median() == pytest.approx(1.0, abs=0.15)
    # the velocities stay in the lab frame
    assert res.velocities["u_mm_s"].abs().median() < 2.0


def test_summary_columns_for_the_batch(burrow):
    r, frames, folder = burrow
    res = measure_flow(frames[:6], px_per_mm=PPM, fps=FPS, follow_track=folder)
    cols = flow_summary_columns(res)
    assert list(cols) == PLANE_COLUMNS
    assert cols["flow_T_mm2_s2"] == res.summary["T_mm2_s2"]
    assert cols["flow_map_frame"] == "robot"
    assert flow_summary_columns(res.summary) == cols


def test_bad_input(burrow, tmp_path):
    r, frames, folder = burrow
    with pytest.raises(RobotrackError, match="single frame"):
        measure_flow(frames[:1], px_per_mm=PPM, fps=FPS)
    with pytest.raises(RobotrackError, match="no grains found"):
        measure_flow(np.zeros((3, 60, 80), np.uint8), px_per_mm=PPM, fps=FPS)
    with pytest.raises(RobotrackError, match="frame rate is unknown"):
        measure_flow(frames[:3], px_per_mm=PPM)
    with pytest.raises(RobotrackError, match="either --follow or --follow-track"):
        measure_flow(frames[:3], px_per_mm=PPM, fps=FPS, follow=True, follow_track=folder)
    track = pd.read_csv(folder / "frames.csv")
    for name, bad, match in (
        ("late", track.assign(frame=track["frame"] + 100), "head in 0 of the recording's 14"),
        ("far", track.assign(head_x_mm=track["head_x_mm"] + 500), "outside the frame"),
        ("cols", track.drop(columns="tail_y_mm"), "lacks columns tail_y_mm"),
    ):
        path = tmp_path / f"{name}.csv"
        bad.to_csv(path, index=False)
        with pytest.raises(RobotrackError, match=match) as err:
            measure_flow(frames, px_per_mm=PPM, fps=FPS, follow_track=path)
        assert str(path) in str(err.value)


def test_too_fast_grains_warn_with_the_linked_fraction():
    r = render_flow(flow="translation", n_frames=6, width=200, height=120, seed=4,
                    speed_mm_s=12 / PPM * FPS)  # 12 px a frame  # fmt: skip
    res = measure_flow(r.array(), px_per_mm=PPM, fps=FPS, jobs=1)
    assert res.summary["linked_fraction"] < 0.8
    assert "% of the detections are linked" in res.warnings[0]
    assert res.summary["warning"].startswith("only ")
    # given the speed, the prediction follows them
    res = measure_flow(r.array(), px_per_mm=PPM, fps=FPS, jobs=1, max_step_mm=1.4)
    assert res.summary["linked_fraction"] > 0.85
    assert not any("linked" in w for w in res.warnings)
