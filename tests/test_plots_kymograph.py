"""Kymographs: the pattern's zero crossings move at v_phi, the lines have that slope and pass
through them, the colour map is centred on zero (tests/_waves.py gives exact waves)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest

from _waves import arc_wave, axis_wave
from robotrack.plots import campaign as cp
from robotrack.plots import kymograph as kp

F, LAM, U, FPS = 6.0, 30.0, 15.0, 100.0
V_PHI = F * LAM
SUMMARY = {"f_Hz": F, "v_phi_mm_s": V_PHI, "U_r_mm_s": U}


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _mesh(ax, quantity):
    (mesh,) = [c for c in ax.collections if c.get_gid() == f"kymograph_{quantity}"]
    return mesh


def _grid(mesh):
    """(s centres (mm), t centres (s), values (T, N)) read back from the QuadMesh."""
    coords = np.ma.getdata(mesh.get_coordinates())  # (T + 1, N + 1, 2) cell corners
    s_edges, t_edges = coords[0, :, 0], coords[:, 0, 1]
    values = np.ma.filled(mesh.get_array(), np.nan).reshape(t_edges.size - 1, s_edges.size - 1)
    return 0.5 * (s_edges[1:] + s_edges[:-1]), 0.5 * (t_edges[1:] + t_edges[:-1]), values


def _crossing_speed(s, t, values, lo, hi):
    """Median speed ds/dt of the rising zero crossings between s = lo and hi (mm), each
    linked to the nearest one ahead of it (towards the tail) in the next row; computed here,
    independently of the plot's own crossing code."""
    rows = []
    for v in values:
        j = np.flatnonzero((v[:-1] < 0) & (v[1:] >= 0))
        rows.append(s[j] - v[j] * (s[j + 1] - s[j]) / (v[j + 1] - v[j]))
    dt = float(np.median(np.diff(t)))
    speeds = []
    for a, b in zip(rows[:-1], rows[1:]):
        for z in a[(a > lo) & (a < hi)]:
            ahead = b[(b > z) & (b < z + 0.25 * LAM)]
            if ahead.size:
                speeds.append((ahead.min() - z) / dt)
    return float(np.median(speeds)), len(speeds)


def _phase_lines(ax, quantity):
    return [ln for ln in ax.lines if (ln.get_gid() or "").startswith(f"phase_{quantity}_")]


def test_curvature_kymograph_crossings_move_at_v_phi():
    table, s_true, t = arc_wave(f=F, lam=LAM, U=U, fps=FPS)
    ax = kp.plot_kymograph(table, SUMMARY, quantity="curvature")
    mesh = _mesh(ax, "curvature")
    s, tt, values = _grid(mesh)
    assert values.shape == (t.size, s_true.size)
    np.testing.assert_allclose(tt, t, atol=1e-12)
    np.testing.assert_allclose(s, s_true, atol=5e-3)  # chords of the fine arc
    speed, n = _crossing_speed(s, tt, values, 5.0, 27.0)
    assert n > 30
    assert speed == pytest.approx(V_PHI, rel=0.03)
    # the colour map is diverging and centred on zero
    assert mesh.norm.vmin == pytest.approx(-mesh.norm.vmax)
    assert mesh.norm(0.0) == pytest.approx(0.5)
    assert mesh.get_cmap().name == "RdBu_r"


def test_curvature_kymograph_lines_slope_and_through_the_crossings():
    table, _, t = arc_wave(f=F, lam=LAM, U=U, fps=FPS)
    ax = kp.plot_kymograph(table, SUMMARY, quantity="curvature")
    s, tt, values = _grid(_mesh(ax, "curvature"))
    lines = _phase_lines(ax, "curvature")
    assert len(lines) >= 4
    for ln in lines:
        x, y = np.asarray(ln.get_xdata()), np.asarray(ln.get_ydata())
        assert (x[-1] - x[0]) / (y[-1] - y[0]) == pytest.approx(V_PHI, rel=1e-9)
        rising = "_rise_" in ln.get_gid()
        # at every row the line spans, a crossing of its kind lies on it
        for k in np.flatnonzero((tt >= y[0] - 1e-9) & (tt <= y[-1] + 1e-9)):
            v = values[k]
            j = np.flatnonzero(((v[:-1] < 0) & (v[1:] >= 0)) if rising else
                               ((v[:-1] >= 0) & (v[1:] < 0)))  # fmt: skip
            z = s[j] - v[j] * (s[j + 1] - s[j]) / (v[j + 1] - v[j])
            on_line = x[0] + V_PHI * (tt[k] - y[0])
            assert np.min(np.abs(z - on_line)) < 0.3  # mm


def test_curvature_is_exact_on_the_arc_wave():
    from robotrack.backlit.shape import curvature

    theta0 = 0.4
    table, s_true, t = arc_wave(f=F, lam=LAM, theta0=theta0)
    got = curvature(table).curvature_per_mm.to_numpy().reshape(t.size, -1)
    k = 2 * np.pi / LAM
    exact = theta0 * k * np.cos(k * s_true[None, :] - 2 * np.pi * F * t[:, None])
    inner = slice(4, -4)  # the end windows are extrapolated by the filter
    err = np.abs(got[:, inner] - exact[:, inner]).max()
    assert err < 0.03 * theta0 * k


def test_lateral_kymograph_crossings_move_at_v_phi():
    # a small amplitude: arc length and axial position agree (the wave is in ξ)
    table, _, t = axis_wave(f=F, lam=LAM, U=U, A=0.4, fps=FPS, n_frames=60)
    ax = kp.plot_kymograph(table, SUMMARY, quantity="lateral")
    mesh = _mesh(ax, "lateral")
    s, tt, values = _grid(mesh)
    speed, n = _crossing_speed(s, tt, values, 3.0, 29.0)
    assert n > 30
    assert speed == pytest.approx(V_PHI, rel=0.02)
    assert mesh.norm.vmin == pytest.approx(-mesh.norm.vmax)
    assert len(_phase_lines(ax, "lateral")) >= 4


def test_kymograph_pair_missing_frames_and_choices():
    table, _, t = arc_wave(n_frames=40)
    holes = table[~table["frame"].isin([10, 11, 25])]
    axes = kp.plot_kymographs(holes, SUMMARY)
    assert len(axes) == 2 and axes[0].figure is axes[1].figure
    for ax, q in zip(axes, kp.KYMOGRAPH_QUANTITIES):
        s, tt, values = _grid(_mesh(ax, q))
        assert values.shape[0] == t.size  # every frame from the first to the last
        np.testing.assert_allclose(tt, t, atol=1e-12)
        assert np.isnan(values[[10, 11, 25]]).all() and np.isfinite(values[12]).all()
    with pytest.raises(ValueError, match="quantity must be one of"):
        kp.plot_kymograph(table, SUMMARY, quantity="speed")
    # without v_phi: the pattern, no lines
    ax = kp.plot_kymograph(table, quantity="curvature")
    assert not _phase_lines(ax, "curvature")


def test_campaign_condition_kymograph():
    table, _, _ = arc_wave()
    ax = cp.plot_condition_kymograph(table, f_Hz=F, v_phi_mm_s=V_PHI)
    assert _mesh(ax, "curvature") is not None and _phase_lines(ax, "curvature")
    assert cp.kymograph_name(1.0, 6.0, 0.5) == "kymograph_hb1_f6_B0p5"
