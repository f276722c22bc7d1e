"""Grain detection and the grains stage, against renders with known truth and a real slice."""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
import pandas as pd
import pytest

from robotrack import RobotrackError, load_config
from robotrack import grains as G
from robotrack.grains import blobs, illumination, markers, measurement, splitting
from robotrack.grains._morphology import _dilate_at, _ellipse
from robotrack.synth import write_synth
from robotrack.synth.grains import render_grains, robot_mask, truth_in_box

PPM = 12.0
W, H = 400, 240  # non-square frames
#: Relative error of the grain count (issue 4).
COUNT_TOL = 0.02
#: Absolute error of the area fraction (issue 4).
AF_TOL = 0.02
#: Relative error of phi/phi_o (issue 4).
RATIO_TOL = 0.03
#: Median centroid error of the grains, pixels (of the size detection works at).
CENTROID_TOL_PX = 0.3
#: Median relative error of the grains' equivalent radii.
RADIUS_TOL = 0.03
#: Head position error of the robot found in a laser frame, mm.
HEAD_TOL_MM = 3.0
#: Heading error of the robot found in a laser frame, degrees.
HEADING_TOL_DEG = 10.0
#: Relative error of the medium area in a box moving with the robot.
MEDIUM_TOL = 0.10
#: Relative count error on clusters of three mutually tangent equal small grains (no gap
#: at all between them: the blur fuses them into one trefoil) at 10 px/mm.
TREFOIL_COUNT_TOL = 0.1
#: Relative count error on pairs of touching grains of 8.5 and 4.6 px at 10 px/mm (one grain
#: in the 180 of the test frames, half a percent).
BUMP_COUNT_TOL = 0.005
#: Relative count error on pairs of touching grains of 7 and 2.2 px at 10 px/mm (the small
#: one at the smallest scale searched).
TINY_COUNT_TOL = 0.03
#: Relative count error on frames blurred to a Gaussian sigma of 2 px (twice the sharp
#: renders').
BLUR_COUNT_TOL = 0.05
#: Relative count error of grains half of them dim (0.38-0.46 of the bright ones' level, near
#: the core threshold) crossed by dark striations (30 % deep, 2 px wide, every 13 px).
STRIATED_COUNT_TOL = 0.05

CFG = load_config()
RMIN, RMAX = G.default_radii_mm(CFG)


def _render(phi, seed, **kw):
    opts = dict(n_frames=1, phi=phi, px_per_mm=PPM, width=W, height=H, seed=seed,
                robot=False, burrow=False)  # fmt: skip
    opts.update(kw)
    return render_grains(**opts)


def _inset_box(inset=1.5):
    return (inset, inset, W / PPM - inset, H / PPM - inset)


def _measure(frame, box_mm, **kw):
    seg = G.segment_grains(frame, px_per_mm=PPM, min_radius_mm=RMIN, max_radius_mm=RMAX, **kw)
    box = G.Box.from_corners(*box_mm)
    return seg, G.box_measure(seg, box.pixel_mask(frame.shape, PPM), box, px_per_mm=PPM)


def _bed_errors(phi, seeds=(1, 2), change=None, **render_kw):
    """Renders of a bed at ``phi`` (one frame per seed, ``render_kw`` for the renderer,
    ``change``, if given, applied to each frame), measured in the inset box: the relative
    count error over them, each frame's absolute area-fraction error, and the
    segmentations."""
    n_true = n_det = 0
    af_err, segs = [], []
    for seed in seeds:
        res = _render(phi, seed, **render_kw)
        frame = next(iter(res.frames()))
        if change is not None:
            frame = change(frame)
        truth = truth_in_box(res.truth["frames"][0], _inset_box(), px_per_mm=PPM, shape=(H, W))
        seg, m = _measure(frame, _inset_box())
        n_true += truth["n_grains"]
        n_det += m["n_grains"]
        af_err.append(abs(m["area_fraction"] - truth["area_fraction"]))
        segs.append(seg)
    return abs(n_det - n_true) / n_true, af_err, segs


@pytest.mark.parametrize("phi", [0.2, 0.4, 0.62])
def test_count_and_area_fraction_bounds(phi):
    count_err, af_err, _ = _bed_errors(phi)
    assert max(af_err) <= AF_TOL
    assert count_err <= COUNT_TOL


@functools.cache
def _upstream():
    """``benchmarks/upstream_figures.py``: readers of the upstream annotated figures (shared
    with ``bench_grains.py real``), loaded once."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "upstream_figures.py"
    spec = importlib.util.spec_from_file_location("upstream_figures", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _centroid_and_radius_errors(res, seg, ppm, margin_px):
    """Median distance (px) from each true disc at least ``margin_px`` inside the frame to
    the nearest detection, and the median relative error of that detection's radius."""
    d = np.asarray(res.truth["frames"][0]["discs"]) * ppm
    g = seg.grains[["x_px", "y_px", "r_px"]].to_numpy()
    h, w = seg.grain_mask.shape
    m = margin_px
    d = d[(d[:, 0] > m) & (d[:, 0] < w - m) & (d[:, 1] > m) & (d[:, 1] < h - m)]
    dist = np.hypot(d[:, None, 0] - g[None, :, 0], d[:, None, 1] - g[None, :, 1])
    j = dist.argmin(axis=1)
    rel = (g[j, 2] - d[:, 2]) / d[:, 2]
    return float(np.median(dist[np.arange(len(d)), j])), float(np.median(rel))


def test_radii_and_centroids_match_truth():
    res = _render(0.5, 3)
    frame = next(iter(res.frames()))
    seg, _ = _measure(frame, _inset_box())
    dist, rel = _centroid_and_radius_errors(res, seg, PPM, 20)
    assert dist < CENTROID_TOL_PX
    assert abs(rel) < RADIUS_TOL


def test_phi_over_phi_o_against_reference_file(tmp_path):
    ref = _render(0.6, 21, n_frames=2)
    meas = _render(0.35, 22, n_frames=2)
    write_synth(ref, tmp_path / "ref.tif")
    write_synth(meas, tmp_path / "meas.tif")
    g = G.measure_grains(
        tmp_path / "meas.tif", px_per_mm=PPM, reference=tmp_path / "ref.tif", plane_mm=5.0
    )
    s = g.summary
    inset = RMAX  # the whole-frame box is inset by the largest radius
    lo = -0.5 / PPM + inset
    box = (lo, lo, (W - 0.5) / PPM - inset, (H - 0.5) / PPM - inset)
    t_ref = [truth_in_box(f, box, px_per_mm=PPM, shape=(H, W)) for f in ref.truth["frames"]]
    t_meas = [truth_in_box(f, box, px_per_mm=PPM, shape=(H, W)) for f in meas.truth["frames"]]
    dens_ref = sum(t["n_grains"] for t in t_ref) / sum(t["medium_area_mm2"] for t in t_ref)
    dens = np.mean([t["n_grains"] / t["medium_area_mm2"] for t in t_meas])
    assert abs(s["phi_over_phi_o_mean"] / (dens / dens_ref) - 1) <= RATIO_TOL
    assert s["phi_mean"] == pytest.approx(0.6 * s["phi_over_phi_o_mean"])
    assert s["plane_mm"] == 5.0
    series = g.grains
    assert list(series.columns[: len(G.GRAINS_COLUMNS)]) == G.GRAINS_COLUMNS
    assert (series["plane_mm"] == 5.0).all()
    t_af = np.mean([t["area_fraction"] for t in t_meas])
    assert abs(s["area_fraction_mean"] - t_af) <= AF_TOL


def test_reference_roi_and_no_reference():
    res = _render(0.55, 31, n_frames=2, width=480)
    frames = res.array()
    roi = (1.5, 1.5, 19.0, 18.5)
    ref_roi = (20.0, 1.5, 38.5, 18.5)
    s = G.measure_grains(frames, px_per_mm=PPM, fps=50.0, roi=roi, reference_roi=ref_roi).summary
    shape = frames.shape[1:]
    tr = [truth_in_box(f, roi, px_per_mm=PPM, shape=shape) for f in res.truth["frames"]]
    tq = [truth_in_box(f, ref_roi, px_per_mm=PPM, shape=shape) for f in res.truth["frames"]]
    d_ref = sum(t["n_grains"] for t in tq) / sum(t["medium_area_mm2"] for t in tq)
    d = np.mean([t["n_grains"] / t["medium_area_mm2"] for t in tr])
    assert abs(s["phi_over_phi_o_mean"] / (d / d_ref) - 1) <= RATIO_TOL
    g2 = G.measure_grains(frames, px_per_mm=PPM, fps=50.0, roi=roi)
    assert math.isnan(g2.summary["phi_over_phi_o_mean"])
    series = g2.grains
    assert series["phi_over_phi_o"].isna().all() and series["phi"].isna().all()
    assert series["t_s"].tolist() == pytest.approx([0.0, 0.02])


def _track_from_truth(truth):
    rows = []
    for f in truth["frames"]:
        pts = np.asarray(f["robot"]["centerline_mm"])
        rows.append({"frame": f["frame"], "t_s": f["t_s"], "head_x_mm": pts[0, 0],
                     "head_y_mm": pts[0, 1], "tail_x_mm": pts[-1, 0], "tail_y_mm": pts[-1, 1]})  # fmt: skip
    return pd.DataFrame(rows)


@pytest.mark.parametrize("ppm", [PPM, 2 * PPM])  # (at 24 px/mm the frames are reduced 2x)
def test_robot_found_in_laser_frame(ppm):
    scale = ppm / PPM
    res = render_grains(n_frames=6, phi=0.6, px_per_mm=ppm, width=int(480 * scale),
                        height=int(220 * scale), seed=5)  # fmt: skip
    frames = res.array()
    model = {"length_mm": 32.0, "head_length_mm": 2.0, "neck_length_mm": 4.0,
             "head_half_width_mm": 1.5, "neck_half_width_mm": 1.63}  # fmt: skip
    prev = None
    for frame, truth in zip(frames, res.truth["frames"]):
        seg = G.segment_grains(frame, px_per_mm=ppm, min_radius_mm=RMIN, max_radius_mm=RMAX)
        assert seg.extra["reduction"] == (1 if ppm == PPM else 2)
        rob = G.find_robot(seg, px_per_mm=ppm, body_half_width_mm=0.815, min_area_mm2=13.0,
                           model=model, previous=prev)  # fmt: skip
        assert rob is not None
        prev = rob
        hx, hy = truth["robot"]["head_mm"]
        assert math.hypot(rob.head_mm[0] - hx, rob.head_mm[1] - hy) <= HEAD_TOL_MM
        assert abs(math.degrees(rob.heading_rad)) <= HEADING_TOL_DEG
        true_mask = robot_mask(truth["robot"], frame.shape, ppm)
        overlap = (rob.mask & true_mask).sum() / true_mask.sum()
        assert overlap > 0.85
        assert (rob.mask & ~true_mask).sum() < 0.45 * true_mask.sum()


def test_moving_box_follows_track(tmp_path):
    res = render_grains(n_frames=8, phi=0.6, px_per_mm=PPM, width=480, height=220, seed=6,
                        burrow={"depth": 0.7})  # fmt: skip
    frames = res.array()
    track = _track_from_truth(res.truth)
    track.to_csv(tmp_path / "frames.csv", index=False)
    follow = (10.0, 8.0, 8.0)
    g = G.measure_grains(frames, px_per_mm=PPM, fps=100.0, follow=follow,
                         follow_track=tmp_path / "frames.csv")  # fmt: skip
    s, series = g.summary, g.grains
    n_true = n_det = 0
    for (_, row), truth in zip(series.iterrows(), res.truth["frames"]):
        hx, hy = truth["robot"]["centerline_mm"][0]
        heading = math.atan2(hy - track["tail_y_mm"][row.frame], hx - track["tail_x_mm"][row.frame])
        box = G.Box(hx - 10 * math.cos(heading), hy - 10 * math.sin(heading), 8, 8, heading)
        d = np.asarray(truth["discs"])
        n_true += int(box.contains(d[:, 0], d[:, 1]).sum())
        n_det += row.n_grains
        assert row.head_x_mm == pytest.approx(hx)
        # medium area: the box less the robot's true silhouette
        m_true = box.pixel_mask(frames.shape[1:], PPM) & ~robot_mask(
            truth["robot"], frames.shape[1:], PPM
        )
        assert abs(row.medium_area_mm2 / (m_true.sum() / PPM**2) - 1) <= MEDIUM_TOL
    assert abs(n_det - n_true) / n_true <= COUNT_TOL
    assert s["map_frame"] == "robot"
    assert s["robot_speed_mm_s"] == pytest.approx(20.0, rel=0.01)  # from the track
    pmap = g.phi_map
    assert list(pmap.columns[: len(G.MAP_COLUMNS)]) == G.MAP_COLUMNS
    # the burrow: lower area fraction just behind the head than far ahead of it
    near = pmap[(pmap.x_mm < 0) & (pmap.x_mm > -8) & (pmap.y_mm.abs() < 4)]
    ahead = pmap[(pmap.x_mm > 4) & (pmap.y_mm.abs() < 8)]
    w_near = np.average(near.area_fraction, weights=near.medium_area_mm2)
    w_ahead = np.average(ahead.area_fraction, weights=ahead.medium_area_mm2)
    assert w_near < 0.8 * w_ahead


def test_invert_dark_grains_on_bright_field():
    res = _render(0.5, 41)
    frame = next(iter(res.frames()))
    dark = (255 - frame).astype(np.uint8)
    _, m_bright = _measure(frame, _inset_box())
    _, m_dark = _measure(dark, _inset_box(), invert=True)
    assert abs(m_dark["n_grains"] - m_bright["n_grains"]) <= COUNT_TOL * m_bright["n_grains"]
    assert abs(m_dark["area_fraction"] - m_bright["area_fraction"]) <= AF_TOL
    with pytest.raises(RobotrackError, match="--invert"):
        G.measure_grains(dark[None], px_per_mm=PPM, fps=10.0)
    s = G.measure_grains(dark[None], px_per_mm=PPM, fps=10.0, invert=True).summary
    assert s["n_grains_mean"] > 0


def test_bad_input_messages():
    rng = np.random.default_rng(3)
    blank = (20 + 2 * rng.standard_normal((2, H, W))).clip(0, 255).astype(np.uint8)
    with pytest.raises(RobotrackError, match="no grains"):
        G.measure_grains(blank, px_per_mm=PPM, fps=10.0)
    frames = _render(0.5, 51).array()
    with pytest.raises(RobotrackError, match="outside the frame"):
        G.measure_grains(frames, px_per_mm=PPM, fps=10.0, roi=(1, 1, 80, 5))
    with pytest.raises(RobotrackError, match="not both"):
        G.measure_grains(frames, px_per_mm=PPM, fps=10.0, roi=(1, 1, 5, 5), follow=(5, 5, 5))
    with pytest.raises(RobotrackError, match="jobs"):
        G.measure_grains(frames, px_per_mm=PPM, jobs=0)
    with pytest.raises(RobotrackError, match="method"):
        G.measure_grains(frames, px_per_mm=PPM, method="hough")
    with pytest.raises(RobotrackError, match="fps"):
        G.measure_grains(frames, px_per_mm=PPM, fps=-1.0)
    with pytest.raises(RobotrackError, match="2-D"):
        G.locate_grains(frames, px_per_mm=PPM)
    with pytest.raises(RobotrackError, match="min radius"):
        G.segment_grains(frames[0], px_per_mm=PPM, min_radius_mm=1.0, max_radius_mm=0.5)
    with pytest.raises(RobotrackError, match="method"):
        G.segment_grains(frames[0], px_per_mm=PPM, min_radius_mm=0.1, max_radius_mm=1.0,
                         method="hough")  # fmt: skip


def test_cli_end_to_end(tmp_path, capsys):
    from click.testing import CliRunner

    from robotrack.cli import cli, main

    res = render_grains(n_frames=4, phi=0.6, px_per_mm=PPM, width=360, height=200, seed=61)
    write_synth(res, tmp_path / "laser.tif")
    out = tmp_path / "out"
    r = CliRunner().invoke(
        cli,
        ["grains", str(tmp_path / "laser.tif"), "--out", str(out), "--px-per-mm", "12",
         "--follow", "8", "8", "6", "--reference-roi", "1.5", "1.5", "9", "6",
         "--plane-mm", "0"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    for name in ("grains.csv", "detections.csv", "phi_map.csv", "summary.csv", "run.json"):
        assert (out / name).is_file()
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs == ["fig4_frame_detections.png", "fig4_phi_map.png", "fig4_phi_time.png",
                    "fig4_time_average.png"]  # fmt: skip
    det = pd.read_csv(out / "detections.csv")
    assert list(det.columns) == G.DETECTION_COLUMNS and set(det.frame) == {0, 1, 2, 3}
    # the Python API with the same options writes the same tables, byte for byte
    g = G.measure_grains(tmp_path / "laser.tif", px_per_mm=12.0, follow=(8, 8, 6),
                         reference_roi=(1.5, 1.5, 9, 6), plane_mm=0.0)  # fmt: skip
    assert g.save(tmp_path / "api") == tmp_path / "api"
    for name in ("grains.csv", "detections.csv", "phi_map.csv", "summary.csv"):
        assert (tmp_path / "api" / name).read_bytes() == (out / name).read_bytes(), name
    assert sorted(p.name for p in (tmp_path / "api" / "figures").iterdir()) == figs
    g.save(tmp_path / "pdf", figure_format="pdf")
    assert sorted(p.name for p in (tmp_path / "pdf" / "figures").iterdir()) == [
        f.replace(".png", ".pdf") for f in figs
    ]
    pd.testing.assert_frame_equal(g.detections, det)
    pd.testing.assert_frame_equal(g.grains, pd.read_csv(out / "grains.csv"), check_dtype=False)
    summ = pd.read_csv(out / "summary.csv")
    assert list(summ.columns[: len(G.SUMMARY_COLUMNS)]) == G.SUMMARY_COLUMNS
    assert summ.n_frames[0] == 4 and summ.phi_over_phi_o_mean.notna()[0]
    with pytest.raises(SystemExit) as exc:
        main(["grains", str(tmp_path / "laser.tif"), "--out", str(tmp_path / "o2"),
              "--px-per-mm", "12", "--roi", "0", "0", "999", "5"])  # fmt: skip
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "outside the frame" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as exc:
        main(["grains", str(tmp_path / "laser.tif"), "--out", str(tmp_path / "o3"),
              "--px-per-mm", "12", "--reduction", "half"])  # fmt: skip
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--reduction" in err and "Traceback" not in err
    # (an explicit factor is used and recorded)
    r = CliRunner().invoke(
        cli,
        ["grains", str(tmp_path / "laser.tif"), "--out", str(tmp_path / "o4"), "--px-per-mm",
         "12", "--reduction", "2", "--no-figures"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    import json

    run = json.loads((tmp_path / "o4" / "run.json").read_text())
    assert run["parameters"]["reduction"] == 2


def test_locate_grains_counts_match_truth():
    n_true = n_found = 0
    for phi, seed in ((0.3, 1), (0.55, 2)):
        res = _render(phi, seed, width=300, height=180)
        frame = next(iter(res.frames()))
        d = G.locate_grains(frame, px_per_mm=PPM)
        assert list(d.columns) == G.LOCATE_COLUMNS
        seg = G.segment_grains(frame, px_per_mm=PPM, min_radius_mm=RMIN, max_radius_mm=RMAX)
        np.testing.assert_array_equal(d["x_px"], seg.grains["x_px"])
        np.testing.assert_array_equal(d["r_mm"], seg.grains["r_px"] / PPM)
        box = (1.5, 1.5, 300 / PPM - 1.5, 180 / PPM - 1.5)
        truth = truth_in_box(res.truth["frames"][0], box, px_per_mm=PPM, shape=(180, 300))
        n_true += truth["n_grains"]
        b = G.Box.from_corners(*box)
        n_found += int(b.contains(d["x_mm"].to_numpy(), d["y_mm"].to_numpy()).sum())
    assert abs(n_found - n_true) / n_true <= COUNT_TOL
    empty = G.locate_grains(np.zeros((40, 60), np.uint8), px_per_mm=PPM)
    assert len(empty) == 0 and list(empty.columns) == G.LOCATE_COLUMNS


@pytest.mark.parametrize(
    "module", ["stage", "segmentation", "boxes", "maps", "recovery", "robot", "tables"]
)
def test_docstring_examples_run(module):
    import doctest
    import importlib

    mod = importlib.import_module(f"robotrack.grains.{module}")
    result = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def _no_fps_recordings(tmp_path):
    """Three frames of a bed with the robot as a TIFF stack and as a folder of PNG images,
    neither with a frame rate."""
    import tifffile

    frames = render_grains(n_frames=3, phi=0.6, px_per_mm=PPM, width=360, height=200,
                           seed=62).array()  # fmt: skip
    tifffile.imwrite(tmp_path / "stack.tif", frames, photometric="minisblack")
    (tmp_path / "images").mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / "images" / f"img_{i:03d}.png"), f)
    return frames, [tmp_path / "stack.tif", tmp_path / "images"]


def test_no_frame_rate_leaves_times_blank(tmp_path, capsys):
    from robotrack.cli import main
    from robotrack.grains.quality import NO_FRAME_RATE_NOTE

    frames, paths = _no_fps_recordings(tmp_path)
    timed = G.measure_grains(frames, px_per_mm=PPM, fps=50.0)
    timed_series = pd.read_csv(timed.save(tmp_path / "timed", figures=False) / "grains.csv")
    for k, path in enumerate(paths):
        out = tmp_path / f"out{k}"
        figures = ["--no-figures"] if k == 0 else []  # (the figures drawn against frames)
        with pytest.raises(SystemExit) as exc:
            main(["grains", str(path), "--out", str(out), "--px-per-mm", str(PPM), *figures])
        err = capsys.readouterr().err
        assert exc.value.code == 0, err
        assert err.count(NO_FRAME_RATE_NOTE) == 1
        series = pd.read_csv(out / "grains.csv")
        assert series["t_s"].isna().all() and series["frame"].tolist() == [0, 1, 2]
        summary = pd.read_csv(out / "summary.csv")
        for col in ("fps", "robot_speed_mm_s", "recovery_time_s"):
            assert summary[col].isna().all(), col
        assert NO_FRAME_RATE_NOTE in summary["warning"][0]
        assert (out / "figures" / "fig4_phi_time.png").is_file() == (k == 1)
        # everything else as with a frame rate
        pd.testing.assert_frame_equal(
            series.drop(columns="t_s"), timed_series.drop(columns="t_s"), check_dtype=False
        )
        assert (out / "detections.csv").read_bytes() == timed.detections_path.read_bytes()
    g = G.measure_grains(paths[0], px_per_mm=PPM)
    assert NO_FRAME_RATE_NOTE in g.warnings and g.grains["t_s"].isna().all()
    assert NO_FRAME_RATE_NOTE not in timed.warnings


def test_jobs_default_to_the_available_cores(tmp_path, monkeypatch):
    import os

    from click.testing import CliRunner

    from robotrack.cli import cli
    from robotrack.grains import stage

    used = []

    def spy(frames, ppm, seg_kw, workers, path):
        used.append(workers)
        return segmented(frames, ppm, seg_kw, workers, path)

    segmented = stage._segmented
    monkeypatch.setattr(stage, "_segmented", spy)
    frames = _render(0.5, 63, n_frames=2, width=200, height=120).array()
    np.save(tmp_path / "f.npy", frames)
    cores = len(os.sched_getaffinity(0))
    r = CliRunner().invoke(cli, ["grains", str(tmp_path / "f.npy"), "--out",
                                 str(tmp_path / "a"), "--px-per-mm", "12", "--fps", "10",
                                 "--no-figures"])  # fmt: skip
    assert r.exit_code == 0, r.output
    G.measure_grains(frames, px_per_mm=PPM, fps=10.0)
    G.measure_grains(frames, px_per_mm=PPM, fps=10.0, jobs=1)
    assert used == [cores, cores, 1]


def test_real_orbeez_slice(realdata, tmp_path):
    path = realdata / "hydrogel_lasersheet_orbeez" / "raw" / "orbeez_slice.tif"
    import tifffile

    img = tifffile.imread(path)
    # beads about 25 px across: take them as the config's largest (2 mm): 12 px/mm
    seg = G.segment_grains(img, px_per_mm=12.0, min_radius_mm=RMIN, max_radius_mm=RMAX)
    n = len(seg.grains)
    # about 110-120 discs are visible by eye (some cut by the edges, some dim), plus glints
    # (140 found: two glints of 9-10 px between beads are kept since measured radii down to
    # 1.4 px are, and pieces of beads cut by the frame's edge are no longer split off)
    assert 95 <= n <= 145
    assert G.polarity_score(seg) >= 0.88
    r_mm = seg.grains["r_px"] / 12.0
    assert 0.6 < r_mm.median() < 1.0
    frac = seg.grain_mask.mean()
    assert 0.5 < frac < 0.75
    s = G.measure_grains(path, px_per_mm=12.0, fps=1.0).summary
    assert s["n_frames"] == 1 and s["n_grains_mean"] > 60
    with pytest.raises(RobotrackError, match="--invert"):
        G.measure_grains(path, px_per_mm=12.0, fps=1.0, invert=True)


def test_worker_threads_give_the_same_outputs():
    res = _render(0.5, 41, n_frames=5, height=200)
    frames = res.array()
    one = G.measure_grains(frames, px_per_mm=PPM, fps=50.0, jobs=1)
    two = G.measure_grains(frames, px_per_mm=PPM, fps=50.0, jobs=2)
    pd.testing.assert_frame_equal(one.grains, two.grains)
    pd.testing.assert_frame_equal(one.detections, two.detections)
    assert one.detections_path.read_bytes() == two.detections_path.read_bytes()


def test_warns_when_grains_are_too_small_to_split(tmp_path):
    coarse = _render(0.5, 42, px_per_mm=5.0, n_frames=1, height=200)
    fine = _render(0.5, 42, px_per_mm=16.0, n_frames=1, height=200)
    g_coarse = G.measure_grains(coarse.array(), px_per_mm=5.0, fps=10.0)
    g_coarse.save(tmp_path / "c", figures=False)
    s_coarse = g_coarse.summary
    s_fine = G.measure_grains(fine.array(), px_per_mm=16.0, fps=10.0).summary
    assert s_coarse["median_radius_px"] < G.MIN_RESOLVED_RADIUS_PX
    assert "px/mm" in s_coarse["warning"]
    assert s_fine["warning"] is None
    import json

    sidecar = json.loads((tmp_path / "c" / "run.json").read_text())
    assert sidecar["results"]["warning"] == s_coarse["warning"]


def test_warns_when_grains_are_larger_than_the_radius_range():
    # grains up to ~1 mm in radius with --max-radius 0.45 mm (or a scale too small): the
    # larger ones are dropped, and the stage says how much of the bright area went
    frames = _render(0.5, 9, n_frames=1).array()
    fine = G.measure_grains(frames, px_per_mm=PPM).summary
    small = G.measure_grains(frames, px_per_mm=PPM, max_radius=0.45).summary
    assert fine["too_large_area_fraction"] == 0.0 and fine["warning"] is None
    assert small["too_large_area_fraction"] > 0.2
    assert "--max-radius" in small["warning"]


def test_single_image_needs_no_frame_rate(tmp_path, capsys):
    # one PNG of a slice (colour: the green of the fluorescence): grains without --fps,
    # its time 0 and the frame rate empty in the outputs
    from robotrack.cli import main

    frame = next(iter(_render(0.5, 8, n_frames=1).frames()))
    bgr = np.dstack([frame // 4, frame, frame // 8])
    cv2.imwrite(str(tmp_path / "slice.png"), bgr)
    with pytest.raises(SystemExit) as exc:
        main(["grains", str(tmp_path / "slice.png"), "--out", str(tmp_path / "o"),
              "--px-per-mm", str(PPM), "--no-figures"])  # fmt: skip
    assert exc.value.code == 0, capsys.readouterr().err
    series = pd.read_csv(tmp_path / "o" / "grains.csv")
    assert series.t_s.tolist() == [0.0] and series.n_grains[0] > 50
    assert np.isnan(pd.read_csv(tmp_path / "o" / "summary.csv").fps[0])


def test_warns_when_frames_are_blurred_or_noisy():
    # each frame's edge width and smoothing are in grains.csv and their medians in the
    # summary; blurred frames warn of fused grains, noisy ones of missed dim grains (their
    # extra smoothing is not taken for the camera's blur), sharp quiet frames do not warn
    runs = {}
    for name, kw in (("sharp", {}), ("blurred", {"blur": 2.5}), ("noisy", {"noise": 50.0})):
        res = _render(0.5, 3, n_frames=2, **kw)
        g = G.measure_grains(res.array(), px_per_mm=PPM, fps=10.0)
        runs[name] = (g.summary, g.grains)
    summary, series = runs["sharp"]
    assert summary["warning"] is None
    assert series["smooth_px"].tolist() == pytest.approx([0.8, 0.8])
    assert series["edge_sigma_px"].between(0.6, 1.3).all()
    summary, series = runs["blurred"]
    assert summary["edge_sigma_px"] >= 1.5
    assert "blurred" in summary["warning"] and "noisy" not in summary["warning"]
    summary, series = runs["noisy"]
    assert (series["smooth_px"] > 1.6).all()
    assert "noisy" in summary["warning"] and "blurred" not in summary["warning"]


def _greedy_suppress(px, py, rr):
    """The sequential greedy non-maximum suppression (blobs sorted strongest first)."""
    keep = np.ones(len(px), bool)
    for i in range(len(px)):
        if keep[i]:
            for j in range(i + 1, len(px)):
                if math.hypot(px[j] - px[i], py[j] - py[i]) < 0.8 * (rr[i] + rr[j]):
                    keep[j] = False
    return keep


def test_blob_suppression_equals_greedy():
    rng = np.random.default_rng(5)
    for n in (0, 1, 2, 40, 300):
        px = rng.integers(0, 90, n).astype(float)
        py = rng.integers(0, 60, n).astype(float)
        rr = rng.choice([1.8, 2.8, 4.4, 6.9], n)
        np.testing.assert_array_equal(blobs._suppress(px, py, rr), _greedy_suppress(px, py, rr))


def test_dilation_at_points_equals_opencv():
    import cv2

    rng = np.random.default_rng(6)
    img = rng.random((37, 53)).astype(np.float32)  # non-square
    ys, xs = np.nonzero(np.ones(img.shape, bool))  # every pixel, the frame's edges too
    for radius in (1, 2, 4):
        full = cv2.dilate(img, _ellipse(radius))
        np.testing.assert_array_equal(_dilate_at(img, ys, xs, radius), full[ys, xs])


@pytest.mark.parametrize("phi", [0.4, 0.6])
def test_low_resolution_counts_touching_small_grains(phi):
    # at 8 px/mm (median section radius ~5.5 px, where the stage warns) the blur fills the
    # gaps between touching grains above the global threshold and their distance peaks
    # merge: the valley test of the core, the grains beyond every marker's reach and the
    # blobs nested under a cluster's response find them (before: 2.6 % low at phi 0.4)
    ppm = 8.0
    box = (1.5, 1.5, W / ppm - 1.5, H / ppm - 1.5)
    n_true = n_det = 0
    for seed in (3, 4, 5, 6):
        res = _render(phi, seed, px_per_mm=ppm)
        frame = next(iter(res.frames()))
        t = truth_in_box(res.truth["frames"][0], box, px_per_mm=ppm, shape=(H, W))
        seg = G.segment_grains(frame, px_per_mm=ppm, min_radius_mm=RMIN, max_radius_mm=RMAX)
        b = G.Box.from_corners(*box)
        m = G.box_measure(seg, b.pixel_mask(frame.shape, ppm), b, px_per_mm=ppm)
        n_true += t["n_grains"]
        n_det += m["n_grains"]
    assert abs(n_det - n_true) / n_true <= COUNT_TOL


def _clusters(seed, kind, ppm, w=380, h=220, spacing_mm=4.0):
    """A frame of isolated clusters of touching grains drawn by the renderer
    (``robotrack.synth.grains``' frame drawing, blur 0.9 px, noise 3): ``"pair"``, a grain of
    0.5 mm radius with one of 0.28 mm touching it at a random angle; ``"bump"``, the same
    with radii 0.85 and 0.46 mm; ``"tiny"``, with radii 0.7 and 0.22 mm; ``"trefoil"``, three mutually tangent grains of 0.6 mm
    (radii +-10 %). Returns the frame and the discs (mm)."""
    from robotrack.synth.grains import _draw_frame

    rng = np.random.default_rng(seed)
    discs = []
    for cy in np.arange(spacing_mm / 2, h / ppm - spacing_mm / 2, spacing_mm):
        for cx in np.arange(spacing_mm / 2, w / ppm - spacing_mm / 2, spacing_mm):
            a = rng.uniform(0, 2 * np.pi)
            if kind in ("pair", "bump", "tiny"):
                big, sml = {"pair": (0.5, 0.28), "bump": (0.85, 0.46), "tiny": (0.7, 0.22)}[kind]
                rb, rs = big * rng.uniform(0.9, 1.1), sml * rng.uniform(0.9, 1.1)
                d = rb + rs
                discs += [(cx, cy, rb), (cx + d * np.cos(a), cy + d * np.sin(a), rs)]
            else:
                r = 0.6 * rng.uniform(0.9, 1.1)
                for k in range(3):
                    t = a + 2 * np.pi * k / 3
                    d = 2 * r / np.sqrt(3)
                    discs.append((cx + d * np.cos(t), cy + d * np.sin(t), r))
    discs = np.array(discs)
    frame = _draw_frame(
        discs,
        rng.uniform(0.7, 1.0, len(discs)),
        rng.uniform(0, 6.3, (len(discs), 2)),
        None,
        np.ones((h, w), np.float32),
        px_per_mm=ppm,
        fluid_level=0.08,
        blur=0.9,
        noise=3.0,
        level=220.0,
        bit_depth=8,
        rng=rng,
    )
    return frame, discs


def test_dim_grains_crossed_by_striations_are_not_split():
    # a dim grain's core breaks along dark streaks at the global threshold; the cracks are
    # healed inside thick grains (before: 17 % too many grains on these frames)
    from robotrack.synth.grains import _draw_frame

    ppm, w, h = 20.0, 420, 260
    n_true = n_det = 0
    for seed in (1, 2, 3, 4):
        rng = np.random.default_rng(seed)
        cx, cy = np.meshgrid(np.arange(1.2, w / ppm - 1.0, 2.2), np.arange(1.2, h / ppm - 1.0, 2.2))
        k = cx.size
        discs = np.column_stack([
            cx.ravel() + rng.uniform(-0.2, 0.2, k),
            cy.ravel() + rng.uniform(-0.2, 0.2, k),
            rng.uniform(0.6, 0.9, k),
        ])  # fmt: skip
        dim = rng.random(k) < 0.5
        bright = np.where(dim, rng.uniform(0.38, 0.46, k), rng.uniform(0.85, 1.0, k))
        yy, xx = np.mgrid[0:h, 0:w]
        illum = np.where((yy + 0.1 * xx) % 13.0 < 2.0, 0.7, 1.0).astype(np.float32)
        frame = _draw_frame(discs, bright, rng.uniform(0, 6.3, (k, 2)), None, illum,
                            px_per_mm=ppm, fluid_level=0.08, blur=0.9, noise=3.0, level=220.0,
                            bit_depth=8, rng=rng)  # fmt: skip
        seg = G.segment_grains(frame, px_per_mm=ppm, min_radius_mm=RMIN, max_radius_mm=RMAX)
        n_true += k
        n_det += len(seg.grains)
    assert abs(n_det - n_true) / n_true <= STRIATED_COUNT_TOL


def _cluster_count_error(kind: str, ppm: float = 10.0) -> float:
    """Relative count error over two frames of :func:`_clusters` of ``kind``."""
    n_true = n_det = 0
    for seed in (1, 2):
        frame, discs = _clusters(seed, kind, ppm)
        seg = G.segment_grains(frame, px_per_mm=ppm, min_radius_mm=RMIN, max_radius_mm=RMAX)
        n_true += len(discs)
        n_det += len(seg.grains)
    return abs(n_det - n_true) / n_true


def test_small_grain_touching_a_larger_one_is_found():
    # a 2.8 px grain touching a 5 px one at 10 px/mm: the larger one's scale-space response
    # covers the small one's (found as a nested blob; before: 21 % of the grains missed)
    assert _cluster_count_error("pair") <= COUNT_TOL


def test_medium_grain_touching_a_larger_one_is_found():
    # a 4.6 px grain touching an 8.5 px one at 10 px/mm, fused to it (no seam): its blob is
    # outside the larger one's disc, a grain though larger than texture could be (before:
    # 1.7 % of the grains missed)
    assert _cluster_count_error("bump") <= BUMP_COUNT_TOL


def test_tiny_grain_touching_a_larger_one_is_found():
    # a 2.2 px grain touching a 7 px one at 10 px/mm adds under 8 % to the core's area, too
    # little for the region to be searched by area; it reaches 3-4 px beyond the larger
    # one's disc (before: 18 % of the grains missed)
    assert _cluster_count_error("tiny") <= TINY_COUNT_TOL


def test_soft_small_spots_are_kept():
    # small beads drawn as soft spots (Gaussian, 2 px radius of gyration: 1.7 px at half
    # their level, under the 1.8 px floor of the scales searched), on a non-square frame
    # with noise (before: 18 % of them dropped as too small)
    rng = np.random.default_rng(11)
    h, w, ppm = 150, 230, 10.0
    gy, gx = np.meshgrid(np.arange(8.0, h - 8, 9.0), np.arange(8.0, w - 8, 9.0), indexing="ij")
    cy = gy.ravel() + rng.uniform(-1.5, 1.5, gy.size)
    cx = gx.ravel() + rng.uniform(-1.5, 1.5, gx.size)
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.zeros((h, w))
    for y0, x0, a in zip(cy, cx, rng.uniform(120, 220, cy.size)):
        img += a * np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / 2.0**2)
    frame = np.clip(img + 20 + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
    seg = G.segment_grains(frame, px_per_mm=ppm, min_radius_mm=RMIN, max_radius_mm=RMAX)
    assert abs(len(seg.grains) - cy.size) / cy.size <= COUNT_TOL


def test_noisy_frames_keep_dim_grains():
    # noise 20 grey levels (grains 220 x 0.65-1.0 above the fluid, sheet fall-off): the
    # dim grains are 3-4 noise sigmas above the floor, pure noise makes blobs of under 2
    # (before: 3.2 % of the grains dropped at phi 0.62, area fraction 0.021 low)
    for phi in (0.4, 0.62):
        count_err, af_err, _ = _bed_errors(phi, noise=20.0)
        assert max(af_err) <= AF_TOL
        assert count_err <= COUNT_TOL


def test_very_noisy_frames_are_smoothed_for_their_noise():
    # noise 40 grey levels (a fifth of the grains' median level): unsmoothed, noise split
    # grains at their dim edges and texture and broke the cores of dim ones (before: 26-28 %
    # count error, the area fraction 0.07-0.28 off); smoothed for their noise the frames are
    # within the bounds, and frames of ordinary noise are not smoothed more
    for phi in (0.4, 0.62):
        count_err, af_err, segs = _bed_errors(phi, noise=40.0)
        assert max(af_err) <= AF_TOL
        assert count_err <= COUNT_TOL
        assert all(s.extra["smooth_px"] > 1.0 for s in segs)
    seg, _ = _measure(next(iter(_render(0.62, 1).frames())), _inset_box())
    assert seg.extra["smooth_px"] == pytest.approx(0.8)


def test_shot_noise_of_a_loose_bed_is_measured_on_its_grains():
    # photon (Poisson) noise, 30 photons at full scale: the grains are far noisier than the
    # dark floor that most of a loose bed's pixels show, so the noise is measured on the
    # grains for the smoothing (before: the frame's noise, 7.5 % too many grains at phi 0.2)
    rng = np.random.default_rng(4)

    def shot(frame):
        counts = rng.poisson(frame.astype(float) / 255.0 * 30.0) * (255.0 / 30.0)
        return np.clip(counts, 0, 255).astype(np.uint8)

    for phi in (0.2, 0.62):
        count_err, af_err, segs = _bed_errors(phi, change=shot)
        assert max(af_err) <= AF_TOL
        assert all(s.extra["smooth_px"] > 1.0 for s in segs)
        assert count_err <= COUNT_TOL


def test_blurred_frames_are_detected_at_their_blur():
    # rendered with a blur of 2 px instead of 0.9: the gaps between touching grains fill
    # in over wider necks than the valley test's 2 px and larger grains fuse; the grains'
    # edge widths show the blur and the frame is detected again with those scales widened
    # (before: 12-13 % of the grains missed, the area fraction 0.06-0.09 low)
    for phi in (0.4, 0.62):
        count_err, af_err, segs = _bed_errors(phi, blur=2.0)
        assert max(af_err) <= AF_TOL
        assert count_err <= BLUR_COUNT_TOL
        assert all(s.extra.get("blur_scale", 1.0) > 1.0 for s in segs)
    # the sharp renders are detected with the scales as they are
    seg, _ = _measure(next(iter(_render(0.62, 1).frames())), _inset_box())
    assert seg.extra["blur_scale"] == 1.0


def test_pure_noise_has_no_grains():
    # white noise of 5-30 grey levels, flat or on a gradient: no grain anywhere
    rng = np.random.default_rng(9)
    ramp = np.linspace(0.0, 60.0, W)[None, :]
    for sigma in (5.0, 15.0, 30.0):
        for base in (40.0, 40.0 + ramp):
            frame = np.clip(base + rng.normal(0, sigma, (H, W)), 0, 255).astype(np.uint8)
            seg = G.segment_grains(frame, px_per_mm=PPM, min_radius_mm=RMIN, max_radius_mm=RMAX)
            assert len(seg.grains) == 0


def test_three_touching_small_grains_are_split():
    # three mutually tangent 6 px grains at 10 px/mm, fused by the blur into one trefoil
    # (before: 39 % of the grains missed)
    assert _cluster_count_error("trefoil") <= TREFOIL_COUNT_TOL


def test_seed_labels_are_the_nearest_seed_disc():
    # every extent pixel within a seed's reach goes to the seed disc whose edge is nearest
    # (brute force over all seeds); pixels out of every reach, or off the extent, stay 0
    rng = np.random.default_rng(7)
    shape = (41, 67)  # non-square
    ext = (rng.random(shape) < 0.8).astype(np.uint8)
    x = rng.integers(0, 67, 30).astype(float)
    y = rng.integers(0, 41, 30).astype(float)
    d = rng.uniform(0.5, 7.0, 30)
    lab = splitting._seed_labels(ext, x, y, d)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    rad = np.maximum(d - splitting._SEED_OFFSET, 0.0) + 0.4
    reach = splitting._SEED_OFFSET + 3.0 + 0.25 * d
    e = np.hypot(yy[None] - y[:, None, None], xx[None] - x[:, None, None]) - rad[:, None, None]
    e = np.maximum(e, 0.0)
    e[e > reach[:, None, None]] = np.inf
    best = e.min(axis=0)
    covered = np.isfinite(best) & (ext > 0)
    assert ((lab > 0) == covered).all()
    got = np.take_along_axis(e, np.maximum(lab - 1, 0)[None], axis=0)[0]
    np.testing.assert_allclose(got[covered], best[covered], atol=1e-5)


def test_envelope_lookup_equals_opencv_resize():
    import cv2

    rng = np.random.default_rng(8)
    small = rng.random((9, 23)).astype(np.float32)
    shape = (40, 101)
    full = cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)
    ys, xs = np.nonzero(np.ones(shape, bool))
    env = illumination._Envelope(small, shape)
    np.testing.assert_allclose(env.at(ys, xs), full[ys, xs], atol=1e-3)


def test_fixed_point_detection_rows_read_back():
    import io

    from robotrack.grains._detections import _fixed_rows

    rng = np.random.default_rng(9)
    vals = rng.uniform(-50.0, 300.0, (37, 4))
    vals[3, 1] = np.nan  # written empty
    vals[5, 0] = -1e-7  # rounds to zero: no minus sign
    dec = np.array([5, 5, 3, 0], np.int64)
    text = _fixed_rows(12, vals, dec).decode("ascii")
    back = pd.read_csv(io.StringIO(text), header=None).to_numpy(float)
    assert (back[:, 0] == 12).all()
    ok = np.isfinite(vals)
    np.testing.assert_array_equal(np.isfinite(back[:, 1:]), ok)
    err = np.abs(back[:, 1:] - vals)[ok]
    assert (err <= (0.5 * 10.0 ** -dec.astype(float) + 1e-9)[np.nonzero(ok)[1]]).all()
    assert text.splitlines()[5].split(",")[1] == "0.00000"


def _reference_texture_fill(core, n, thr):
    """The texture-hole rule written plainly (scipy labels, per-component tests): fill each
    4-connected component of the shallow pixels (outside the core, at or above
    ``_TEXTURE_DEPTH * thr``) that touches neither the frame's edge nor a deep pixel, whose
    darkest level is at least ``_TEXTURE_DEPTH`` of the brightest level within 2 px (the
    valley test's disc) of it, and that has a pixel within 4 px of core 4 px deep."""
    import cv2
    from scipy import ndimage

    t = np.float32(markers._TEXTURE_DEPTH * thr)
    shallow = (core == 0) & (n >= t)
    deep = (core == 0) & (n < t)
    lab, nl = ndimage.label(shallow)  # 4-connected (the default structure)
    near_deep = ndimage.binary_dilation(deep)  # (4-neighbours)
    disc4 = np.zeros((7, 7), np.uint8)
    oy, ox = np.mgrid[-3:4, -3:4]
    disc4[oy**2 + ox**2 < 16] = 1
    deep_core = cv2.erode(core, disc4)
    thick = cv2.dilate(deep_core, _ellipse(4)) > 0
    ndil = cv2.dilate(n, _ellipse(2))
    out = core.copy()
    h, w = core.shape
    for k in range(1, nl + 1):
        m = lab == k
        ys, xs = np.nonzero(m)
        if ys.min() == 0 or xs.min() == 0 or ys.max() == h - 1 or xs.max() == w - 1:
            continue
        if (m & near_deep).any() or not (m & thick).any():
            continue
        if n[m].min() >= markers._TEXTURE_DEPTH * ndil[m].max():
            out[m] = 1
    return out


def test_texture_holes_filled_by_the_rule():
    # textured discs (bright rims, dim speckled centres, dark streaks) on a noisy floor:
    # the compiled flood fill fills exactly the holes the plainly written rule fills
    import cv2

    rng = np.random.default_rng(11)
    shape = (53, 91)  # non-square
    filled_any = 0
    for _ in range(12):
        img = rng.normal(0.05, 0.04, shape).astype(np.float32)
        yy, xx = np.mgrid[: shape[0], : shape[1]]
        for _ in range(6):
            cy, cx, r = rng.uniform(0, shape[0]), rng.uniform(0, shape[1]), rng.uniform(4, 11)
            rr = np.hypot(yy - cy, xx - cx)
            level = rng.uniform(0.5, 1.0)
            inside = rr < r
            tex = level * (0.75 + 0.25 * (rr / r)) * (1 - 0.5 * (rng.random(shape) < 0.15))
            img[inside] = np.maximum(img[inside], tex[inside].astype(np.float32))
        img = cv2.GaussianBlur(img, (0, 0), 0.8)
        thr = 0.45
        core = (img > thr).astype(np.uint8)
        ndil = cv2.dilate(img, _ellipse(markers._VALLEY_RADIUS_PX))
        want = _reference_texture_fill(core, img, thr)
        got = markers._fill_texture_holes(core.copy(), img, ndil, thr)
        np.testing.assert_array_equal(got, want)
        filled_any += int((want != core).any())
    assert filled_any >= 3  # (the renders do have texture holes to fill)


#: Relative difference of the grains' total area between a frame reduced 4x and as it is.
REDUCED_AREA_TOL = 0.02

#: Least fraction of the beads MATLAB marked (white dots burned into the upstream figure)
#: that lie inside exactly one detected grain (none missed, none split).
MARKED_ONCE_MIN = 0.85


def test_reduced_frames_keep_positions_counts_and_areas():
    # beads drawn large (36 px/mm: the largest radius 47 px) are detected on the frame
    # reduced 4 times; positions, radii, areas and masks come back in the frame's pixels
    ppm = 36.0
    w, h = 541, 383  # non-square, not a multiple of the reduction (the masks are padded)
    res = render_grains(n_frames=1, phi=0.5, px_per_mm=ppm, width=w, height=h, seed=3,
                        robot=False, burrow=False)  # fmt: skip
    frame = next(iter(res.frames()))
    assert G.reduction_factor(ppm, RMAX) == 4
    seg = G.segment_grains(frame, px_per_mm=ppm, min_radius_mm=RMIN, max_radius_mm=RMAX)
    assert seg.extra["reduction"] == 4
    assert seg.grain_mask.shape == frame.shape and seg.dark_mask.shape == frame.shape
    box_mm = (1.5, 1.5, w / ppm - 1.5, h / ppm - 1.5)
    box = G.Box.from_corners(*box_mm)
    m = G.box_measure(seg, box.pixel_mask(frame.shape, ppm), box, px_per_mm=ppm)
    truth = truth_in_box(res.truth["frames"][0], box_mm, px_per_mm=ppm, shape=(h, w))
    assert abs(m["n_grains"] - truth["n_grains"]) / truth["n_grains"] <= COUNT_TOL
    assert abs(m["area_fraction"] - truth["area_fraction"]) <= AF_TOL
    dist, rel = _centroid_and_radius_errors(res, seg, ppm, 60)
    assert dist < CENTROID_TOL_PX * 4  # (in pixels of the size detection works at)
    assert abs(rel) < RADIUS_TOL
    # (the same frame as it is, for the sizes: the areas are in the frame's pixels)
    full = G.segment_grains(
        frame, px_per_mm=ppm, min_radius_mm=RMIN, max_radius_mm=RMAX, reduction=1
    )
    assert full.extra["reduction"] == 1
    ratio = seg.grains["area_px"].sum() / full.grains["area_px"].sum()
    assert abs(ratio - 1) < REDUCED_AREA_TOL
    with pytest.raises(RobotrackError, match="reduction"):
        G.segment_grains(frame, px_per_mm=ppm, min_radius_mm=RMIN, max_radius_mm=RMAX,
                         reduction=0)  # fmt: skip


def test_real_slice_drawn_large_beads_found_once(realdata):
    # a full slice of the same kind of beads (upstream MATLAB figure, the image drawn about
    # 3x larger than the raw slice: beads ~70 px across, striated, some dim), with a white
    # dot burned in at each bead MATLAB detected: each dot should lie in exactly one grain
    up = _upstream()
    img, dots = up.matlab_slice(realdata / "hydrogel_lasersheet_orbeez" / "annotated_figures")
    assert len(dots) >= 50
    seg = G.segment_grains(
        img, px_per_mm=up.MATLAB_PX_PER_MM, min_radius_mm=RMIN, max_radius_mm=RMAX
    )
    inside = up.points_in_grains(dots, seg.grains).sum(axis=1)
    assert (inside == 1).mean() >= MARKED_ONCE_MIN
    assert G.polarity_score(seg) >= 0.88


def _speckled_grain(seed: int) -> np.ndarray:
    """A 17 px grain with three dark speckles (0.45 of its level, 3 px across 6) 9 px from
    its centre, and a 13 px and a 6 px grain touching, at 20 px/mm (72 x 120 px)."""
    rng = np.random.default_rng(seed)
    h, w = 72, 120
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.zeros((h, w), np.float32)
    for cx, cy, r, v in ((36, 36, 17, 1.0), (82, 30, 13, 0.9), (101, 30, 6, 0.8)):
        img = np.maximum(img, v * np.clip(r - np.hypot(xx - cx, yy - cy) + 0.5, 0, 1))
    for ang in rng.uniform(0, 2 * np.pi) + np.array([0.0, 2.1, 4.2]):
        img[np.hypot(xx - 36 - 9 * np.cos(ang), yy - 36 - 9 * np.sin(ang)) < 3.0] *= 0.45
    img = cv2.GaussianBlur(20 + 180 * img, (0, 0), 0.9) + rng.normal(0, 3, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def test_speckled_large_grain_is_one_grain():
    # the speckles leave holes in the large grain's core, whose distance maxima split it into
    # pieces; their union is a disc and is joined, the touching pair is not (before: 4
    # grains instead of 3 in three of the eight frames)
    for seed in range(8):
        seg = G.segment_grains(
            _speckled_grain(seed), px_per_mm=20.0, min_radius_mm=RMIN, max_radius_mm=RMAX
        )
        assert len(seg.grains) == 3


def test_pieces_of_a_disc_are_joined_touching_discs_are_not():
    # a 16 px disc in two labels (cut along a chord 6 px from its centre), one in five
    # sectors (any two of them less round than each), a 14 px and a 5 px disc touching
    # (radii 1 : 0.36, a union almost as round as the most disc-like allowed)
    h, w = 70, 150  # non-square
    yy, xx = np.mgrid[0:h, 0:w]
    hl = np.zeros((h, w), np.int32)
    a = np.hypot(xx - 20, yy - 35) <= 16
    hl[a & (xx < 26)] = 1
    hl[a & (xx >= 26)] = 2
    b = np.hypot(xx - 60, yy - 35) <= 16
    sector = np.minimum((np.arctan2(yy - 35, xx - 60) + np.pi) // (2 * np.pi / 5), 4)
    hl[b] = 3 + sector[b].astype(np.int32)
    hl[np.hypot(xx - 110, yy - 35) <= 14] = 8
    hl[np.hypot(xx - 129, yy - 35) <= 5] = 9
    area, sx, sy = (np.bincount(hl.ravel(), v.ravel(), 10) for v in (np.ones_like(xx), xx, yy))
    area[0] = sx[0] = sy[0] = 0.0
    root = measurement._merge_pieces(area, sx, sy, hl, 20.0)
    assert root is not None
    assert root[1] == root[2]
    assert len(set(root[3:8])) == 1
    assert list(root[[0, 8, 9]]) == [0, 8, 9]
    assert root[1] != root[3]


#: Least fraction of the 3-D scan's bead centres (red markers on the upstream slice
#: renders) that lie inside exactly one detected grain (388 of 399 = 0.972; 382 = 0.957
#: before the core's threshold was lowered to 0.9 of Otsu's: dim beads were missed).
SCAN_CENTRES_ONCE_MIN = 0.96


def test_real_scan_slices_hold_each_bead_centre_once(realdata):
    # five slices of one 3-D scan of the beads (upstream matplotlib renders, beads ~45 px
    # across, reduced 2x), with a red marker at each bead centre the upstream 3-D detector
    # placed near the slice: each marker should lie inside exactly one grain, and no grain
    # hold two
    folder = realdata / "hydrogel_lasersheet_orbeez" / "annotated_figures"
    c = _upstream().scan_centres(folder, min_radius_mm=RMIN, max_radius_mm=RMAX)
    assert c["centres"] >= 300
    assert c["once"] / c["centres"] >= SCAN_CENTRES_ONCE_MIN
    assert c["double"] == 0


#: Relative error of the pixel noise estimate.
NOISE_TOL = 0.15


def test_noise_estimate_ignores_striations_either_way():
    # Gaussian noise (sigma 3 grey levels) under streaks 2 px wide every 6 px: the estimate
    # is the noise whether the streaks run along the rows or along the columns
    rng = np.random.default_rng(12)
    h, w = 180, 260  # non-square
    streaks = np.where(np.arange(w) % 6 < 2, -40.0, 0.0)
    img = 120.0 + streaks[None, :] + rng.normal(0.0, 3.0, (h, w))
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    for frame in (img, np.ascontiguousarray(img.T)):
        assert abs(illumination._noise_sigma(frame) / 3.0 - 1) <= NOISE_TOL
