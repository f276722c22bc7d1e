"""Journal sizing: a plot function called without an Axes draws a column-wide figure with
7–9 pt text, nothing outside the page; given an Axes it draws there in the caller's style."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from robotrack.plots import campaign, grains, model
from robotrack.plots._style import SINGLE_COLUMN_IN, figure_width, new_figure


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _draws():
    img = np.random.default_rng(2).random((40, 70))
    pmap = pd.DataFrame({"x_mm": np.tile(np.arange(5.0), 4), "y_mm": np.repeat(np.arange(4.0), 5),
                         "phi_over_phi_o": np.linspace(0.7, 1.0, 20)})  # fmt: skip
    series = pd.DataFrame({"t_s": np.arange(10) / 10, "phi_over_phi_o": np.linspace(0.8, 1, 10),
                           "plane_mm": 0.0})  # fmt: skip
    forces = pd.DataFrame({"f_Hz": [2.0, 4.0, 6.0], "Re_head": [50.0, 90.0, 120.0],
                           "Re_body": [300.0, 400.0, 420.0], "h_b_cm": 0.0})  # fmt: skip
    laser = pd.DataFrame({"h_b_cm": [1, 1, 3], "plane_mm": [0, 5, 0], "status": ["ok"] * 3,
                          "phi_over_phi_o_mean": [0.8, 0.95, 0.9]})  # fmt: skip
    cond = pd.DataFrame({"h_b_cm": [0, 0, 1, 1], "f_Hz": [5] * 4, "B_mT": [2, 4, 2, 4],
                         "A_r_mm_mean": [1.0, 2.0, 0.5, 1.5], "A_r_mm_std": [0.1, 0.1, 0.1, 0.2]})  # fmt: skip
    return {
        "time_average": lambda **kw: grains.plot_time_average(img, 6.0, **kw),
        "phi_map": lambda **kw: grains.plot_phi_map(pmap, **kw),
        "phi_time": lambda **kw: grains.plot_phi_time(series, **kw),
        "reynolds": lambda **kw: model.plot_reynolds(forces, **kw),
        "phi_planes": lambda **kw: campaign.plot_phi_planes(laser, **kw),
        "condition_metric": lambda **kw: campaign.plot_condition_metric(cond, "A_r_mm", **kw),
    }


@pytest.mark.parametrize("name", sorted(_draws()))
def test_new_figure_is_journal_sized(name):
    ax = _draws()[name]()
    fig = ax.figure
    assert fig.get_figwidth() == pytest.approx(SINGLE_COLUMN_IN)
    fig.canvas.draw()
    texts = [t for t in fig.findobj(matplotlib.text.Text) if t.get_text() and t.get_visible()]
    sizes = {round(t.get_fontsize(), 1) for t in texts}
    assert min(sizes) >= 7 and max(sizes) <= 9, sizes
    tight = fig.get_tightbbox()
    assert tight.x0 >= -0.01 and tight.x1 <= fig.get_figwidth() + 0.01
    assert tight.y0 >= -0.01 and tight.y1 <= fig.get_figheight() + 0.01


def test_given_axes_are_drawn_on_in_the_callers_style():
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    assert _draws()["reynolds"](ax=ax) is ax
    assert fig.get_figwidth() == 6.4
    assert ax.xaxis.label.get_fontsize() == pytest.approx(10.0)  # matplotlib's default


def test_figure_width_and_new_figure():
    assert figure_width("single") == SINGLE_COLUMN_IN and figure_width("double") == 7.0
    assert figure_width(4) == 4.0
    with pytest.raises(ValueError):
        figure_width("triple")
    with new_figure(1, 2, width="double", height_in=2.0) as (fig, axes):
        assert len(axes) == 2
    assert tuple(fig.get_size_inches()) == (7.0, 2.0)
