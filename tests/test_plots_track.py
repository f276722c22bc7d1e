"""The run figures show what they are for, read back from the drawn artists.

The curtain plot (the paper's Fig. 6a) on an exact travelling wave (tests/_waves.py): its
snapshots 10 ms apart, the drawn peak-to-peak at least the set fraction of the row spacing,
the stated exaggeration factor true on the page, antinode markers at the drawn curves'
local extrema and on the crests of the wave, the v_phi lines of slope U_r - v_phi (lab) or
-v_phi (co-moving) through them, the U_r line through the head. Then the other run figures
(journal size, fonts, vector output).
"""

from __future__ import annotations

import re
import zlib

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from _waves import axis_wave
from robotrack.plots import track as tp
from robotrack.plots._save import save_figure
from robotrack.plots._style import SINGLE_COLUMN_IN

F, LAM, U, A, FPS = 6.0, 30.0, 15.0, 3.0, 100.0
V_PHI = F * LAM
SUMMARY = {"f_Hz": F, "v_phi_mm_s": V_PHI, "U_r_mm_s": U, "A_r_mm": A, "heading_deg": 0.0}


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _lines(ax, prefix):
    return [ln for ln in ax.lines if (ln.get_gid() or "").startswith(prefix)]


def _xy(line):
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def _slope(line):
    x, y = _xy(line)
    return float((x[-1] - x[0]) / (y[-1] - y[0]))


def _snapshots(ax):
    """{frame: (x, y)} of the drawn snapshots."""
    return {int(ln.get_gid().split("_")[1]): _xy(ln) for ln in _lines(ax, "snapshot_")}


def _factor(ax):
    return float(re.search(r"×([0-9.]+)", ax.get_ylabel()).group(1))


def test_curtain_rows_amplitude_and_exaggeration():
    table, xi, t = axis_wave(f=F, lam=LAM, U=U, A=A, fps=FPS)
    ax = tp.plot_curtain(table, summary=SUMMARY, amplitude_rows=1.0)
    snaps = _snapshots(ax)
    frames = np.array(sorted(snaps))
    # 10 ms apart (every frame at 100 fps), about two cycles from the middle of the run
    assert np.all(np.diff(frames) == 1)
    assert len(frames) == pytest.approx(2.0 * FPS / F, abs=1.5)
    row = 1.0 / FPS
    # drawn lateral offset of every point = g * lateral, the lateral displacement known
    k, w = 2 * np.pi / LAM, 2 * np.pi * F
    drawn, truth = [], []
    for fr in frames:
        x, y = snaps[fr]
        drawn.append(y - t[fr])
        truth.append(A * np.sin(k * xi - w * t[fr]))
    drawn, truth = np.concatenate(drawn), np.concatenate(truth)
    g = float(drawn @ truth / (truth @ truth))
    assert np.max(np.abs(drawn - g * truth)) < 1e-9  # the lateral displacement, scaled
    assert np.ptp(drawn) >= 1.0 * row  # the set fraction (amplitude_rows) of the spacing
    assert np.ptp(drawn) >= 0.6 * row
    # the stated factor: lateral mm drawn K times as long as a horizontal mm on the page
    ax.figure.canvas.draw()
    (x0, y0), (x1, _), (_, y1) = ax.transData.transform([[0, 0], [1, 0], [0, 1]])
    page = g * (y1 - y0) / (x1 - x0)
    assert page == pytest.approx(_factor(ax), rel=1e-6)


def test_curtain_rows_follow_the_frame_rate():
    # at 150 fps 10 ms is not a whole number of frames: every 2nd frame, 13.3 ms
    table, _, _ = axis_wave(fps=150.0, n_frames=120)
    ax = tp.plot_curtain(table, summary=SUMMARY)
    frames = np.array(sorted(_snapshots(ax)))
    assert set(np.diff(frames)) == {2}
    assert "13.3 ms" in ax.get_legend().get_title().get_text()


@pytest.mark.parametrize("frame", ["lab", "comoving"])
def test_curtain_lines_have_the_measured_slopes(frame):
    table, _, _ = axis_wave(f=F, lam=LAM, U=U, A=A, fps=FPS)
    ax = tp.plot_curtain(table, summary=SUMMARY, frame=frame)
    (head_line,) = _lines(ax, "U_r")
    assert _slope(head_line) == pytest.approx(U if frame == "lab" else 0.0, abs=1e-9)
    waves = _lines(ax, "v_phi_")
    assert len(_lines(ax, "v_phi_max")) >= 2 and len(_lines(ax, "v_phi_min")) >= 2
    expected = U - V_PHI if frame == "lab" else -V_PHI
    for ln in waves:
        assert _slope(ln) == pytest.approx(expected, rel=1e-9)


def _nearest_line_residual(px, py, lines):
    res = []
    for x, y in zip(px, py):
        best = np.inf
        for ln in lines:
            lx, ly = _xy(ln)
            if ly[0] - 1e-9 <= y <= ly[-1] + 1e-9:
                xl = lx[0] + (lx[-1] - lx[0]) * (y - ly[0]) / (ly[-1] - ly[0])
                best = min(best, abs(x - xl))
        res.append(best)
    return np.asarray(res)


def _extremum_of(snaps, x, y, sign):
    """(frame, j) of the snapshot vertex j that the marker (x, y) refines: a local extremum
    of that snapshot's drawn curve (sign +1 maximum, -1 minimum) within half a point spacing
    of the marker, the marker at least as extreme as the vertex, by less than the vertex
    stands out from its neighbours (a parabola through the three)."""
    for fr, (sx, sy) in snaps.items():
        j = (
            np.flatnonzero((sign * (sy[1:-1] - sy[:-2]) >= 0) & (sign * (sy[1:-1] - sy[2:]) >= 0))
            + 1
        )
        for jj in j:
            half = 0.5 * max(abs(sx[jj + 1] - sx[jj]), abs(sx[jj] - sx[jj - 1]))
            rise = sign * (sy[jj] - min(sign * sy[jj - 1], sign * sy[jj + 1]) * sign)
            if abs(x - sx[jj]) <= half + 1e-12 and -1e-12 <= sign * (y - sy[jj]) <= rise:
                return fr, jj
    return None


@pytest.mark.parametrize("frame", ["lab", "comoving"])
def test_curtain_antinodes_at_extrema_and_on_the_lines(frame):
    table, xi, t = axis_wave(f=F, lam=LAM, U=U, A=A, fps=FPS)
    ax = tp.plot_curtain(table, summary=SUMMARY, frame=frame)
    snaps = _snapshots(ax)
    k = 2 * np.pi / LAM
    for fam, sign in (("max", 1.0), ("min", -1.0)):
        (marks,) = _lines(ax, f"antinodes_{fam}")
        px, py = _xy(marks)
        assert px.size >= 20
        for x, y in zip(px, py):
            # at a local extremum of a drawn snapshot
            found = _extremum_of(snaps, x, y, sign)
            assert found is not None, (fam, x, y)
            fr, j = found
            # and on the wave's crest / trough there: k ξ - ω t = ±π/2 (mod 2π)
            sx = snaps[fr][0]
            side = j + 1 if x < sx[j] else j - 1
            xi_m = xi[j] + (x - sx[j]) * (xi[side] - xi[j]) / (sx[side] - sx[j])
            phase = k * xi_m - 2 * np.pi * F * t[fr]
            off = (phase - sign * np.pi / 2 + np.pi) % (2 * np.pi) - np.pi
            assert abs(off) / k < 0.15  # mm along the body (a quarter of the points' spacing)
        # every marker on one of its family's v_phi lines, but for a crest seen in a single
        # snapshot at either end of the window (a line needs two)
        res = _nearest_line_residual(px, py, _lines(ax, f"v_phi_{fam}"))
        rows = np.array([t[f] for f in snaps])
        edge = (py < rows.min() + 1.5 / FPS) | (py > rows.max() - 1.5 / FPS)
        assert np.all(np.isfinite(res) | edge) and np.sum(~np.isfinite(res)) <= 2
        assert np.max(res[np.isfinite(res)]) < 0.05  # mm


def test_curtain_head_line_through_the_heads():
    table, _, t = axis_wave(f=F, lam=LAM, U=U, A=A, fps=FPS)
    ax = tp.plot_curtain(table, summary=SUMMARY)
    (heads,) = _lines(ax, "head")
    hx, hy = _xy(heads)
    snaps = _snapshots(ax)
    # each head marker is its snapshot's first point
    for x, y in snaps.values():
        assert np.min(np.hypot(hx - x[0], hy - y[0])) < 1e-12
    # the line of slope U_r through them (least squares): the head moves at U_r exactly, so
    # a marker is off the line only by U_r times its own drawn lateral offset (this wave's
    # head swings by ±A, drawn a few ms high or low)
    drawn_offset = np.array([snaps[f][1][0] - t[f] for f in sorted(snaps)])
    res = _nearest_line_residual(hx, hy, _lines(ax, "U_r"))
    assert np.all(res <= U * np.ptp(drawn_offset) + 1e-9)
    assert np.max(res) < 0.01 * np.ptp(hx) + 0.2  # mm: on the line at the figure's scale


def test_curtain_old_call_with_arrays_draws_the_same():
    table, _, t = axis_wave()
    pts = np.stack([table["x_mm"], table["y_mm"]], axis=-1).reshape(t.size, -1, 2)
    a = tp.plot_curtain(table, summary=SUMMARY)
    b = tp.plot_curtain(
        pts, t, heading_deg=0.0, v_phi_mm_s=V_PHI, U_r_mm_s=U, f_hz=F
    )  # the call of cli/track_cmd.py:_figures (f_hz from the summary since this change)
    for ga, gb in zip(sorted(ln.get_gid() for ln in a.lines if ln.get_gid()),
                      sorted(ln.get_gid() for ln in b.lines if ln.get_gid())):  # fmt: skip
        assert ga == gb
        la, lb = _lines(a, ga)[0], _lines(b, gb)[0]
        np.testing.assert_allclose(_xy(la), _xy(lb), atol=1e-9)


def test_curtain_missing_values_and_bad_choices():
    table, _, _ = axis_wave()
    ax = tp.plot_curtain(table, v_phi_mm_s=float("nan"), U_r_mm_s=float("nan"), f_hz=F)
    assert not _lines(ax, "U_r") and not _lines(ax, "v_phi_")
    assert _lines(ax, "antinodes_max")  # the markers stay
    with pytest.raises(ValueError, match="frame must be one of"):
        tp.plot_curtain(table, summary=SUMMARY, frame="body")
    empty = tp.plot_curtain(table.iloc[0:0], summary=SUMMARY)
    assert "nothing tracked" in empty.texts[0].get_text()


def test_curtain_on_the_rendered_robot():
    """The project's renderer (envelope, recoil, inextensible body): most antinodes on the
    lines of the true v_phi and U_r, the head on the U_r line."""
    from robotrack.synth import render_robot

    r = render_robot(n_frames=70, fps=100.0, f_hz=6.0, amplitude_mm=3.5, wavelength_mm=28.0,
                     speed_mm_s=12.0, heading_deg=25.0, width=64, height=32, px_per_mm=1.0)  # fmt: skip
    cl = np.asarray(r.truth["centerlines"])
    t = np.asarray(r.truth["t_s"])
    ax = tp.plot_curtain(cl, t, summary=r.truth["metrics"])
    for fam in ("max", "min"):
        (marks,) = _lines(ax, f"antinodes_{fam}")
        res = _nearest_line_residual(*_xy(marks), _lines(ax, f"v_phi_{fam}"))
        assert np.mean(res < 1.0) >= 0.8  # mm; the envelope shifts extrema a little
    hx, hy = _xy(_lines(ax, "head")[0])
    assert _nearest_line_residual(hx, hy, _lines(ax, "U_r")).max() < 0.5


def _texts(fig):
    return [t for t in fig.findobj(matplotlib.text.Text) if t.get_text() and t.get_visible()]


def _run_figures(with_sheet=True):
    table, _, t = axis_wave()
    frames = pd.DataFrame(
        {"t_s": t, "tail_lateral_mm": A * np.sin(2 * np.pi / LAM * 32 - 2 * np.pi * F * t)}
    )
    rng = np.random.default_rng(3)
    sheet = ([rng.random((30, 60)) for _ in range(4)], [None] * 4, [f"#{i}" for i in range(4)])
    return tp.track_figures(table, frames, SUMMARY, contact_sheet=sheet if with_sheet else None)


def test_track_figures_journal_sized_with_7_to_9_pt_text():
    figs = _run_figures()
    assert tuple(figs) == tp.TRACK_FIGURES
    for stem, fig in figs.items():
        width = fig.get_figwidth()
        assert width == pytest.approx(7.0 if stem == "contact_sheet" else SINGLE_COLUMN_IN)
        fig.canvas.draw()
        sizes = {round(t.get_fontsize(), 1) for t in _texts(fig)}
        assert sizes and min(sizes) >= 7 and max(sizes) <= 9, (stem, sizes)
        # nothing drawn outside the page (a clipped label)
        tight = fig.get_tightbbox()
        assert tight.x0 >= -0.01 and tight.y0 >= -0.01, stem
        assert tight.x1 <= fig.get_figwidth() + 0.01 and tight.y1 <= fig.get_figheight() + 0.01


def test_tail_lateral_draws_plus_minus_A_r():
    t = np.arange(100) / FPS
    y = 0.4 + A * np.sin(2 * np.pi * F * t)
    ax = tp.plot_tail_lateral(pd.Series(t), pd.Series(y), A_r_mm=A, f_hz=F)
    levels = sorted(ln.get_ydata()[0] for ln in ax.lines if len(ln.get_ydata()) == 2)
    assert levels == pytest.approx([np.mean(y) - A, np.mean(y) + A])


def test_shapes_take_the_table_or_the_arrays():
    table, _, t = axis_wave()
    pts = np.stack([table["x_mm"], table["y_mm"]], axis=-1).reshape(t.size, -1, 2)
    for plot in (tp.plot_shapes, lambda *a: tp.plot_cycle_shapes(*a, summary=SUMMARY)):
        a, b = plot(table), plot(pts, t)
        assert len(a.lines) == len(b.lines) > 5
        for la, lb in zip(a.lines, b.lines):
            np.testing.assert_allclose(la.get_xydata(), lb.get_xydata())


def test_vector_output_fonts_embedded(tmp_path):
    fig = tp.plot_curtain(axis_wave()[0], summary=SUMMARY).figure
    paths = save_figure(fig, tmp_path, "curtain", formats=("png", "pdf", "svg"))
    assert [p.name for p in paths] == ["curtain.png", "curtain.pdf", "curtain.svg"]
    pdf = (tmp_path / "curtain.pdf").read_bytes()
    # every font a TrueType file embedded in the PDF (no Type 3, no reference to a system font)
    fonts = re.findall(rb"/Subtype\s*/(\w+)", pdf)
    assert b"CIDFontType2" in fonts or b"TrueType" in fonts
    assert b"Type3" not in fonts and b"Type1" not in fonts
    n_fonts = fonts.count(b"CIDFontType2") + fonts.count(b"TrueType")
    assert pdf.count(b"/FontFile2") == n_fonts  # each one's TrueType program embedded
    streams = [zlib.decompress(m) for m in re.findall(rb"stream\r?\n(.*?)endstream", pdf, re.S)
               if m[:1] == b"x"]  # fmt: skip
    assert any(b"Tj" in s or b"TJ" in s for s in streams)  # real text, searchable
    svg = (tmp_path / "curtain.svg").read_text()
    assert "<text" not in svg and "<path" in svg  # text as paths
