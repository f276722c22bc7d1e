"""The back-lit robot renderer: determinism, exact truth, a sane image, and the round trip
through every writable format; the sample-campaign plan."""

from __future__ import annotations

import json
import math
import types

import numpy as np
import pytest

import robotrack
from robotrack.errors import RobotrackError
from robotrack.synth import render_robot
from robotrack.synth._optics import backlight, edge_coverage, quantise
from robotrack.synth.robot import robot_metrics

CFG = robotrack.load_config()
L_MM = CFG["robot"]["length_mm"]
D_MM = CFG["robot"]["body_diameter_mm"]

# one tolerance per quantity
TOL_F_HZ = 1e-12  # truth f is the drive frequency
TOL_U_REL = 1e-6  # centroid advance over whole cycles (exact shapes)
TOL_A_R_REL = 0.01  # tail amplitude vs the envelope parameter (pure travelling wave)
TOL_A_B_MM = 1e-9  # bending amplitude of a rigid rotation
TOL_LAMBDA_REL = 0.01  # axial wavelength vs the parameter ("axis" convention)
TOL_LENGTH_REL = 2e-3  # inextensible body: centerline length
TOL_HEADING_DEG = 1e-6  # direction of travel
TOL_WIDTH_PX = 0.25  # silhouette width at half contrast
TOL_EDGE_PX = 0.2  # position of the head's front edge
TOL_LOSSY_GREY = 6.0  # mean absolute difference after .avi/.mp4 compression

# small, non-square, fast renders (no noise unless a test wants it)
SMALL = dict(width=240, height=96, px_per_mm=6.0, n_frames=12, fps=60.0, f_hz=5.0)
CLEAN = dict(noise=0.0, flicker=0.0, vignetting=0.0, gradient=0.0, bead_texture=0.0)


def _metrics(**kw):
    return render_robot(**{**SMALL, **kw}).truth["metrics"]


def test_frames_are_streamed_and_deterministic():
    a = render_robot(**SMALL, seed=3)
    b = render_robot(**SMALL, seed=3)
    c = render_robot(**SMALL, seed=4)
    assert isinstance(a.frames(), types.GeneratorType)
    fa, fb, fc = a.array(), b.array(), c.array()
    assert fa.shape == (SMALL["n_frames"], SMALL["height"], SMALL["width"])
    assert fa.dtype == np.uint8
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(fa, a.array())  # frames() can be replayed
    assert np.any(fa != fc)
    assert a.truth == b.truth
    json.dumps(a.truth, allow_nan=False)


def test_truth_frequency_speed_heading_and_length():
    for heading in (0.0, 90.0, -135.0, 200.0):
        r = render_robot(**SMALL, heading_deg=heading, speed_mm_s=15.0)
        m = r.truth["metrics"]
        assert abs(m["f_Hz"] - SMALL["f_hz"]) <= TOL_F_HZ
        assert m["U_r_mm_s"] == pytest.approx(15.0, rel=TOL_U_REL)
        expected = (heading + 180.0) % 360.0 - 180.0
        assert abs((m["heading_deg"] - expected + 180.0) % 360.0 - 180.0) < TOL_HEADING_DEG
        cl = np.asarray(r.truth["centerlines"])
        assert cl.shape == (SMALL["n_frames"], r.truth["n_points"], 2)
        lengths = np.hypot(*np.diff(cl, axis=1).T).sum(axis=0)
        np.testing.assert_allclose(lengths, L_MM, rtol=TOL_LENGTH_REL)
        np.testing.assert_allclose(r.truth["head_mm"], cl[:, 0])
        np.testing.assert_allclose(r.truth["tail_mm"], cl[:, -1])
        # the head leads: it lies ahead of the tail along the heading
        e = np.array([math.cos(math.radians(heading)), math.sin(math.radians(heading))])
        assert np.all((cl[:, 0] - cl[:, -1]) @ e > 0.8 * L_MM)


def test_truth_amplitude_wavelength_and_conventions():
    m = _metrics(amplitude_mm=3.0, wavelength_mm=30.0, speed_mm_s=10.0)
    assert m["A_r_mm"] == pytest.approx(3.0, rel=TOL_A_R_REL)
    assert m["wavelength_mm"] == pytest.approx(30.0, rel=TOL_LAMBDA_REL)
    assert m["v_phi_mm_s"] == pytest.approx(m["f_Hz"] * m["wavelength_mm"])
    assert 0 < m["A_b_mm"] < m["A_r_mm"]
    # wave written along the arc: the same λ along the curved body is shorter along the axis
    arc = _metrics(amplitude_mm=3.0, wavelength_mm=30.0, speed_mm_s=10.0, wave_coordinate="arc")
    assert arc["wavelength_mm"] < 30.0 * (1 - TOL_LAMBDA_REL)
    assert arc["A_r_mm"] == pytest.approx(3.0, rel=0.05)
    # bigger strokes bend more
    assert _metrics(amplitude_mm=5.0, wavelength_mm=30.0)["A_b_mm"] > m["A_b_mm"]


def test_rigid_rotation_has_no_bending_and_no_wave():
    m = _metrics(rigid_fraction=1.0, amplitude_mm=4.0, speed_mm_s=0.0, heading_deg=30.0)
    assert m["A_b_mm"] < TOL_A_B_MM
    assert m["A_r_mm"] == pytest.approx(4.0 * (L_MM - 2.0) / (L_MM - 2.0), rel=TOL_A_R_REL)
    assert m["wavelength_mm"] is None and m["v_phi_mm_s"] is None
    # not advancing: the axis is the mean body orientation
    assert abs(m["U_r_mm_s"]) < 1e-9
    assert not m["advancing"]
    assert m["heading_deg"] == pytest.approx(30.0, abs=0.01)


def test_metrics_are_independent_of_frame_sampling():
    """The truth uses the continuous motion, not the frames."""
    a = _metrics(fps=40.0)
    b = _metrics(fps=100.0, n_frames=30)
    for key in ("A_r_mm", "A_b_mm", "wavelength_mm", "U_r_mm_s"):
        assert a[key] == pytest.approx(b[key], rel=1e-6)


def test_metric_helpers_on_a_hand_made_wave():
    """robot_metrics on an analytic shape (no renderer): a pure sine on a straight axis."""
    lam, f, amp, U = 40.0, 4.0, 2.0, 5.0
    xs = np.linspace(0.0, 30.0, 60)

    def shapes(t):
        t = np.asarray(t)[:, None]
        x = U * t - xs[None, :]  # head first along +x
        y = amp * np.cos(2 * np.pi * (f * t - xs[None, :] / lam))
        return np.stack([x, y], -1)

    m = robot_metrics(shapes, f_hz=f, duration_s=2.0, n_points=60)
    assert m["A_r_mm"] == pytest.approx(amp, rel=1e-9)
    assert m["wavelength_mm"] == pytest.approx(lam, rel=1e-6)
    assert m["U_r_mm_s"] == pytest.approx(U, rel=1e-9)
    assert m["heading_deg"] == pytest.approx(0.0, abs=1e-9)
    assert m["n_cycles"] == 8


def _straight(**kw):
    """A straight robot at rest along +x, no noise."""
    opts = {**SMALL, **CLEAN, "amplitude_mm": 0.0, "speed_mm_s": 0.0, "n_frames": 1}
    opts.update(kw)
    r = render_robot(**opts)
    return r, r.array()[0].astype(float)


def test_render_is_dark_robot_on_bright_light_with_the_right_width():
    r, img = _straight(start_mm=(36.0, 8.0))
    k = SMALL["px_per_mm"]
    bg = 200.0
    assert np.median(img) == pytest.approx(bg, abs=1)
    head = np.asarray(r.truth["head_mm"][0]) * k  # (x, y) px
    row = int(round(head[1]))
    # magnet (just behind the head tip) is darker than the translucent body
    magnet = img[row, int(head[0]) - 5]
    body = img[row, int(head[0] - 20 * k)]
    assert magnet < 0.15 * bg
    assert magnet < body < 0.75 * bg
    assert np.all(img[:, : int(head[0] - L_MM * k) - 2] > 0.95 * bg)  # nothing beyond the tail


def test_silhouette_is_anti_aliased_at_the_true_edges():
    """With an opaque robot, 1 - I/bg is the covered fraction of each pixel: its sum across
    the body is the diameter and along the axis ends at the truth head and tail."""
    k = SMALL["px_per_mm"]
    for y0 in (8.0, 8.0 + 0.37 / k, 8.0 + 0.5 / k):
        r, img = _straight(start_mm=(36.0 + 0.23 / k, y0), body_transmission=0.0,
                           magnet_transmission=0.0)  # fmt: skip
        cov = 1.0 - img / 200.0
        head = np.asarray(r.truth["head_mm"][0]) * k
        tail = np.asarray(r.truth["tail_mm"][0]) * k
        for s_mm in (10.0, 20.0, 28.0):
            width = cov[:, int(round(head[0] - s_mm * k))].sum()
            assert width == pytest.approx(D_MM * k, abs=TOL_WIDTH_PX)
        row = int(round(head[1]))
        c_in = int(head[0]) - 3
        front = c_in + 0.5 + cov[row, c_in + 1 :].sum()
        assert front == pytest.approx(head[0], abs=TOL_EDGE_PX)
        c_in = int(tail[0]) + 3
        back = c_in - 0.5 - cov[row, :c_in].sum()
        assert back == pytest.approx(tail[0], abs=TOL_EDGE_PX + 0.3)  # round cap, 1 row
        rows = np.arange(img.shape[0])
        column = cov[:, int(round(head[0] - 15 * k))]
        assert (rows * column).sum() / column.sum() == pytest.approx(head[1], abs=0.05)


def test_sixteen_bit_and_effects():
    r16 = render_robot(**SMALL, bit_depth=16, seed=1)
    r8 = render_robot(**SMALL, bit_depth=8, seed=1)
    a16, a8 = r16.array(), r8.array()
    assert a16.dtype == np.uint16 and r16.bit_depth == 16
    assert np.abs(a16 / 257.0 - a8).mean() < 1.0
    # noise raises the pixel spread of the bare background
    _, quiet = _straight(start_mm=(36.0, 8.0))
    _, noisy = _straight(start_mm=(36.0, 8.0), noise=4.0)
    assert np.std(noisy[-10:, :40] - quiet[-10:, :40]) == pytest.approx(4.0, rel=0.2)
    # vignetting darkens the corners
    light = backlight(40, 80, level=200.0, vignetting=0.3, gradient=0.0)
    assert light[0, 0] == pytest.approx(140.0, rel=0.01)
    assert light[20, 40] == pytest.approx(200.0, rel=0.01)
    assert edge_coverage(np.array([-1.0, 0.0, 0.25, 2.0])).tolist() == [0.0, 0.5, 0.75, 1.0]
    assert quantise(np.array([255.0]), 12)[0] == 4095


def test_bad_parameters_are_user_errors():
    for bad in (
        {"fps": 0.0},
        {"f_hz": -1.0},
        {"bit_depth": 9},
        {"rigid_fraction": 1.5},
        {"wave_coordinate": "diagonal"},
    ):
        with pytest.raises(RobotrackError):
            render_robot(**{**SMALL, **bad})


LOSSLESS = (".tif", ".npy", ".cine", "")
LOSSY = (".avi", ".mp4")


@pytest.mark.parametrize("ext", LOSSLESS + LOSSY)
def test_round_trip_through_every_format(tmp_path, ext):
    from robotrack.synth import truth_path, write_synth

    result = render_robot(**SMALL, seed=2)
    frames = result.array()
    out = tmp_path / f"robot{ext}" if ext else tmp_path / "robot_frames"
    write_synth(result, out)
    assert json.loads(truth_path(out).read_text())["metrics"] == result.truth["metrics"]
    with robotrack.open(out) as rec:
        assert len(rec) == len(frames)
        assert rec.fps == pytest.approx(SMALL["fps"], rel=1e-3)
        back = np.stack([np.asarray(f) for f in rec])
    assert back.shape == frames.shape
    if ext in LOSSLESS:
        np.testing.assert_array_equal(back, frames)
    else:
        assert np.abs(back.astype(float) - frames).mean() < TOL_LOSSY_GREY


@pytest.mark.parametrize(
    ("name", "bit_depth", "options"),
    [("r12.cine", 12, {"packing": "12"}), ("r16.cine", 16, {}), ("r12.tif", 12, {}),
     ("r16.npy", 16, {})],
)  # fmt: skip
def test_round_trip_high_bit_depth(tmp_path, name, bit_depth, options):
    from robotrack.synth import write_synth

    result = render_robot(**{**SMALL, "n_frames": 4}, bit_depth=bit_depth)
    frames = result.array()
    assert frames.max() < 2**bit_depth
    write_synth(result, tmp_path / name, **options)
    with robotrack.open(tmp_path / name) as rec:
        assert rec.bit_depth == bit_depth
        np.testing.assert_array_equal(np.stack([np.asarray(f) for f in rec]), frames)


def test_cli_robot_then_info(tmp_path, capsys):
    from robotrack.cli import main

    out = tmp_path / "x.avi"
    argv = ["synth", "robot", str(out), "--frames", "40", "--fps", "50", "--width", "200",
            "--height", "120", "--px-per-mm", "5"]  # fmt: skip
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    assert (tmp_path / "x.avi.truth.json").is_file()
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["info", str(out), "--json"])
    assert exc.value.code == 0
    info = json.loads(capsys.readouterr().out)
    assert info["n_frames"] == 40
    assert info["fps"] == pytest.approx(50.0)


def test_cli_bad_option_exits_2(tmp_path, capsys):
    from robotrack.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["synth", "robot", str(tmp_path / "y.npy"), "--bit-depth", "9"])
    assert exc.value.code == 2


def test_campaign_plan_is_physical_and_complete():
    from robotrack.model import model_speed
    from robotrack.synth.campaign import campaign_plan

    plan = campaign_plan(seed=0)
    backlit = [p for p in plan if p["kind"] == "backlit"]
    laser = [p for p in plan if p["kind"] == "laser"]
    assert {(p["manifest"]["h_b_cm"], p["manifest"]["f_Hz"]) for p in backlit} >= {
        (0, 3.0), (0, 6.0), (0, 12.0), (1, 3.0), (1, 6.0), (1, 12.0)
    }  # fmt: skip
    assert any(p["render"]["speed_mm_s"] == 0 for p in backlit)  # below onset
    assert any(p["manifest"]["trial"] == 2 for p in backlit)
    assert any(p["name"].endswith(".cine") for p in backlit)
    assert sorted(p["manifest"]["plane_mm"] for p in laser) == [0.0, 5.0]
    assert sum(p["render"]["n_frames"] for p in plan) < 3000
    for p in backlit:
        opts = p["render"]
        m = render_robot(**{**opts, "n_frames": int(round(3 * opts["fps"] / opts["f_hz"]))})
        m = m.truth["metrics"]
        phi = 0.0 if p["manifest"]["h_b_cm"] == 0 else 0.53
        v = m["v_phi_mm_s"] or math.inf
        expected = float(model_speed(opts["f_hz"], m["A_r_mm"], v, phi=phi))
        assert opts["speed_mm_s"] == pytest.approx(expected if expected >= 0.5 else 0.0, abs=1e-3)
        if m["v_phi_mm_s"] is not None:
            assert 100.0 <= m["v_phi_mm_s"] <= 300.0
    water = {p["manifest"]["f_Hz"]: p["render"]["amplitude_mm"] for p in backlit
             if p["manifest"]["h_b_cm"] == 0 and p["manifest"]["trial"] == 1}  # fmt: skip
    assert water[3.0] > water[6.0] > water[12.0]
