"""The laser-sheet renderer: deterministic, truth consistent with the image, burrow closes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robotrack.synth import truth_path, write_synth
from robotrack.synth.grains import render_grains, robot_mask, truth_in_box

PPM = 12.0
SHAPE = (150, 260)  # rows, columns: non-square
#: Largest departure of the settled bed's area fraction from the requested phi.
PHI_TOL = 0.03
#: Overlap allowed between two discs, mm (touching allowed, overlap not).
OVERLAP_TOL_MM = 1e-4


def _render(**kw):
    opts = dict(n_frames=3, px_per_mm=PPM, width=SHAPE[1], height=SHAPE[0], seed=11)
    opts.update(kw)
    return render_grains(**opts)


def test_deterministic_and_shapes():
    a = _render().array()
    b = _render().array()
    c = _render(seed=12).array()
    assert a.shape == (3, *SHAPE) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_discs_do_not_overlap_and_many_touch():
    res = _render(robot=False, burrow=False, phi=0.6)
    d = np.asarray(res.truth["frames"][0]["discs"])
    dx = d[:, None, 0] - d[None, :, 0]
    dy = d[:, None, 1] - d[None, :, 1]
    gap = np.hypot(dx, dy) - (d[:, None, 2] + d[None, :, 2])
    np.fill_diagonal(gap, np.inf)
    assert gap.min() > -OVERLAP_TOL_MM
    touching = (gap < 0.01).any(axis=1).mean()
    assert touching > 0.5  # most grains touch a neighbour
    radii = d[:, 2]
    assert radii.max() <= 1.0 + 1e-9 and radii.min() >= 0.6 * 0.25 - 1e-9


@pytest.mark.parametrize("phi", [0.2, 0.6])
def test_area_fraction_of_settled_bed(phi):
    res = _render(robot=False, burrow=False, phi=phi, width=400, height=240)
    frame = res.truth["frames"][0]
    assert abs(frame["area_fraction"] - phi) < PHI_TOL


def test_image_matches_truth_discs():
    res = _render(robot=False, burrow=False, noise=0.0, striations=0.0, blur=0.5)
    img = next(iter(res.frames())).astype(float)
    d = np.asarray(res.truth["frames"][0]["discs"]) * PPM
    inner = d[(d[:, 2] > 4) & (d[:, 0] > 10) & (d[:, 0] < SHAPE[1] - 10)]
    inner = inner[(inner[:, 1] > 10) & (inner[:, 1] < SHAPE[0] - 10)]
    centre = img[np.rint(inner[:, 1]).astype(int), np.rint(inner[:, 0]).astype(int)]
    cover = np.zeros(SHAPE, bool)
    yy, xx = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    for x, y, r in d:
        cover |= (xx - x) ** 2 + (yy - y) ** 2 <= (r + 2) ** 2
    assert centre.min() > 3 * np.median(img[~cover])


def test_robot_silhouette_dark_and_grain_free():
    res = _render(width=420, height=180)
    img = next(iter(res.frames()))
    f0 = res.truth["frames"][0]
    mask = robot_mask(f0["robot"], img.shape, PPM)
    assert mask.sum() > 0.5 * 32 * 1.63 * PPM**2
    assert np.median(img[mask]) < 0.2 * np.percentile(img, 95)
    pts = np.asarray(f0["robot"]["centerline_mm"])
    half = np.asarray(f0["robot"]["half_width_mm"])
    for x, y, r in f0["discs"]:
        assert (np.hypot(pts[:, 0] - x, pts[:, 1] - y) - half).min() >= r - 1e-6


def test_burrow_lower_behind_head_and_closes():
    res = _render(
        n_frames=30,
        width=480,
        height=200,
        phi=0.6,
        robot={"speed_mm_s": 30.0, "head_x_mm": 12.0},
        burrow={"depth": 0.8, "recovery_time_s": 0.2},
    )
    frames = res.truth["frames"]
    shape = (200, 480)
    hx, hy = frames[0]["robot"]["head_mm"]
    near = (hx - 4.5, hy - 4, hx - 1.5, hy + 4)  # just behind the head at t = 0
    far = (hx + 10, hy - 4, hx + 14, hy + 4)  # ahead: settled
    a0 = truth_in_box(frames[0], near, px_per_mm=PPM, shape=shape)["area_fraction"]
    af = truth_in_box(frames[0], far, px_per_mm=PPM, shape=shape)["area_fraction"]
    a_end = truth_in_box(frames[-1], near, px_per_mm=PPM, shape=shape)["area_fraction"]
    assert a0 < 0.75 * af
    assert a_end > a0 + 0.05  # the burrow closes once the head has moved on


def test_truth_in_box_matches_fine_raster():
    res = _render(robot=False, burrow=False)
    f0 = res.truth["frames"][0]
    box = (2.0, 1.5, 15.0, 10.0)
    t = truth_in_box(f0, box, px_per_mm=PPM, shape=SHAPE, supersample=8)
    assert t["medium_area_mm2"] == pytest.approx(13.0 * 8.5, rel=1e-3)
    d = np.asarray(f0["discs"])
    inside = (d[:, 0] >= 2) & (d[:, 0] < 15) & (d[:, 1] >= 1.5) & (d[:, 1] < 10)
    assert t["n_grains"] == int(inside.sum())


def test_write_and_cli(tmp_path):
    from click.testing import CliRunner

    from robotrack.cli import cli

    out = tmp_path / "laser.tif"
    res = CliRunner().invoke(
        cli,
        ["synth", "grains", str(out), "--frames", "3", "--width", "200", "--height", "120",
         "--px-per-mm", "10", "--phi", "0.5", "--no-burrow", "--seed", "4"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    truth = json.loads(truth_path(out).read_text())
    assert truth["kind"] == "grains" and len(truth["frames"]) == 3
    assert truth["px_per_mm"] == 10 and truth["fps"] == 100
    from robotrack import open as rt_open

    with rt_open(out) as rec:
        assert len(rec) == 3 and rec.frame_shape == (120, 200)
    # 12-bit output
    r12 = _render(n_frames=1, bit_depth=12)
    img = next(iter(r12.frames()))
    assert img.dtype == np.uint16 and img.max() < 4096 and img.max() > 1000
    write_synth(r12, tmp_path / "x12.npy")
