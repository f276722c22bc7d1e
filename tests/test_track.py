"""Tracking end to end on small non-square renders with ground truth, the CLI, and the
real zebrafish / C. elegans clips."""

from __future__ import annotations

import copy
import json
import math

import cv2
import numpy as np
import pandas as pd
import pytest

from robotrack import RobotrackError, report
from robotrack.backlit import CENTERLINE_COLUMNS, FRAME_COLUMNS, SUMMARY_COLUMNS, track, tracking
from robotrack.backlit.kinematics import run_kinematics
from robotrack.cli import main
from robotrack.config import load_config
from robotrack.synth import render_robot, write_synth

# The tracking issue's bounds, one tolerance per quantity.
REL_TOL = {"f_Hz": 0.02, "A_r_mm": 0.02, "v_phi_mm_s": 0.02, "U_r_mm_s": 0.02, "A_b_mm": 0.05}
U_ZERO_ABS_MM_S = 0.2
CENTERLINE_RMS_D = 0.1  # body diameters
D_MM = load_config()["robot"]["body_diameter_mm"]

CASES = {
    "f6_oblique_blur": dict(n_frames=70, fps=100.0, px_per_mm=6.0, width=300, height=200,
                            f_hz=6.0, amplitude_mm=4.0, speed_mm_s=12.0, heading_deg=30.0,
                            noise=4.0, seed=11),
    "f15_undersampled_noisy": dict(n_frames=100, fps=50.0, px_per_mm=6.0, width=440, height=150,
                                   f_hz=15.0, amplitude_mm=1.5, speed_mm_s=20.0,
                                   heading_deg=195.0, noise=8.0, motion_blur=False, seed=12),
    "f3_in_place": dict(n_frames=90, fps=60.0, px_per_mm=6.0, width=130, height=250, f_hz=3.0,
                        amplitude_mm=5.0, speed_mm_s=0.0, heading_deg=100.0, noise=4.0,
                        motion_blur=False, seed=13),
}  # fmt: skip


def _track(kw):
    res = render_robot(**kw)
    frames = res.array()
    tr = tracking.track(frames, px_per_mm=kw["px_per_mm"])
    pts = tr.points_px / kw["px_per_mm"]
    t = np.arange(len(frames)) / res.fps
    summary, per_frame = run_kinematics(pts, t, fps=res.fps, f_nominal=kw["f_hz"])
    return res, frames, tr, pts, summary


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    return request.param, CASES[request.param], *_track(CASES[request.param])


def test_accuracy_bounds(case):
    name, kw, res, _, tr, pts, summary = case
    truth = res.truth["metrics"]
    assert all(f == "ok" for f in tr.flags), name
    for q, tol in REL_TOL.items():
        if q == "U_r_mm_s" and abs(truth[q]) < 1e-9:
            assert abs(summary[q]) <= U_ZERO_ABS_MM_S, name
            continue
        assert summary[q] == pytest.approx(truth[q], rel=tol), (name, q)
    true_cl = np.asarray(res.truth["centerlines"])
    rms = np.sqrt(np.mean(np.sum((pts - true_cl) ** 2, axis=-1), axis=-1))
    assert np.mean(rms) <= CENTERLINE_RMS_D * D_MM, name
    assert summary["f_check"] == "ok"
    d = (summary["heading_deg"] - truth["heading_deg"] + 180) % 360 - 180
    assert abs(d) < 2.0


def test_head_tail_consistent(case):
    name, kw, res, _, tr, pts, _ = case
    true_cl = np.asarray(res.truth["centerlines"])
    d_head = np.hypot(*(pts[:, 0] - true_cl[:, 0]).T)
    d_swap = np.hypot(*(pts[:, 0] - true_cl[:, -1]).T)
    assert np.all(d_head < d_swap), name
    assert np.all(d_head < 2 * D_MM), name


def _empty_frame(kw):
    """A frame with the same back-light and texture but no robot in view."""
    far = dict(kw, n_frames=1, start_mm=(-500.0, -500.0), speed_mm_s=0.0)
    return render_robot(**far).array()[0]


def test_missing_robot_frames_are_flagged_and_short_gaps_interpolated():
    kw = CASES["f3_in_place"]
    res = render_robot(**dict(kw, n_frames=40))
    frames = res.array()
    blank = _empty_frame(kw)
    frames[10] = blank
    frames[20:26] = blank
    tr = tracking.track(frames, px_per_mm=kw["px_per_mm"], max_interpolated_frames=3)
    assert tr.flags[10] == "interpolated:no_robot"
    assert not tr.tracked[10] and np.isfinite(tr.points_px[10]).all()
    assert all(tr.flags[i] == "no_robot" for i in range(20, 26))
    assert np.isnan(tr.points_px[20:26]).all()
    assert tr.tracked[:10].all() and tr.tracked[26:].all()
    # the head stays the head after the gap
    true_cl = np.asarray(res.truth["centerlines"]) * kw["px_per_mm"]
    ok = tr.valid
    assert np.all(
        np.hypot(*(tr.points_px[ok, 0] - true_cl[ok, 0]).T)
        < np.hypot(*(tr.points_px[ok, 0] - true_cl[ok, -1]).T)
    )


def test_robot_leaving_the_frame_is_flagged():
    kw = dict(n_frames=30, fps=100.0, px_per_mm=6.0, width=260, height=120, f_hz=5.0,
              amplitude_mm=3.0, speed_mm_s=400.0, heading_deg=0.0, start_mm=(36.0, 10.0),
              noise=3.0, motion_blur=False, seed=3)  # fmt: skip
    frames = render_robot(**kw).array()
    tr = tracking.track(frames, px_per_mm=6.0)
    assert tr.tracked[:2].all()
    assert "touches_border" in tr.flags
    assert tr.flags[-1] == "no_robot"
    pts = tr.points_px / 6.0
    summary, _ = run_kinematics(pts, np.arange(30) / 100.0, fps=100.0)
    assert set(summary) >= {"f_Hz", "U_r_mm_s"}


@pytest.fixture(scope="module")
def tiny_avi(tmp_path_factory):
    folder = tmp_path_factory.mktemp("avi")
    kw = dict(n_frames=40, fps=100.0, px_per_mm=6.0, width=280, height=130, f_hz=8.0,
              amplitude_mm=3.0, speed_mm_s=10.0, heading_deg=175.0, noise=3.0,
              motion_blur=False, seed=5)  # fmt: skip
    res = render_robot(**kw)
    path = folder / "tiny.avi"
    write_synth(res, path)
    return path, res


def test_cli_end_to_end(tiny_avi, tmp_path):
    path, res = tiny_avi
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["track", str(path), "--out", str(out), "--px-per-mm", "6", "--f-nominal", "8"])
    assert exc.value.code == 0
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns)[: len(SUMMARY_COLUMNS)] == list(SUMMARY_COLUMNS)
    assert summary.loc[0, "n_frames"] == 40 and summary.loc[0, "n_tracked"] == 40
    assert summary.loc[0, "fps"] == pytest.approx(100.0)
    assert summary.loc[0, "f_Hz"] == pytest.approx(8.0, rel=REL_TOL["f_Hz"])
    frames = pd.read_csv(out / "frames.csv")
    assert list(frames.columns) == list(FRAME_COLUMNS)
    assert len(frames) == 40
    cl = pd.read_csv(out / "centerlines.csv")
    assert list(cl.columns) == list(CENTERLINE_COLUMNS)
    assert len(cl) == 40 * 50 and cl["i"].max() == 49
    # head of frame 0 where the truth has it (mm, image coordinates)
    head = cl[(cl.frame == 0) & (cl.i == 0)][["x_mm", "y_mm"]].to_numpy()[0]
    assert np.hypot(*(head - np.asarray(res.truth["head_mm"][0]))) < D_MM
    run = json.loads((out / "run.json").read_text())
    assert run["command"] == "track" and run["inputs"][0]["checksum"].startswith("sha256:")
    # hashed in a thread while tracking: the same digest as hashing the file afterwards
    assert run["inputs"][0]["checksum"] == report.checksum(path)
    # the magnet's contrast decides the head, recorded in both files
    assert summary.loc[0, "head_rule"] == "magnet" == run["results"]["head_rule"]
    assert run["parameters"]["tracking_info"]["head_rules"][0]["rule"] == "magnet"
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs == ["contact_sheet.png", "curtain.png", "cycle_shapes.png", "kymograph.png",
                    "shapes.png", "tail_lateral.png"]  # fmt: skip


def test_track_auto_scale(tiny_avi):
    path, _ = tiny_avi
    row = track(path, px_per_mm="auto").summary
    assert row["px_per_mm"] == pytest.approx(6.0, rel=0.01)
    assert row["length_mm"] == pytest.approx(32.0, rel=0.01)


def test_missing_calibration_message(tmp_path, capsys):
    frames = render_robot(n_frames=5, width=120, height=60, px_per_mm=2.0, seed=1).array()
    path = tmp_path / "frames.npy"
    np.save(path, frames)
    with pytest.raises(SystemExit) as exc:
        main(["track", str(path), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "missing calibration" in err and "--px-per-mm" in err and "--fps" in err
    assert "Traceback" not in err


def test_no_robot_anywhere(tmp_path):
    kw = dict(n_frames=8, fps=50.0, px_per_mm=6.0, width=150, height=90, seed=2,
              motion_blur=False)  # fmt: skip
    frames = np.stack([_empty_frame(kw)] * 8)
    path = tmp_path / "empty.npy"
    np.save(path, frames)
    res = track(path, px_per_mm=6.0, fps=50.0)  # returned: the frames say why
    assert res.n_tracked == 0 and (res.frames["flag"] == "no_robot").all()
    with pytest.raises(RobotrackError, match="no robot was tracked"):
        res.save(tmp_path / "o")  # after writing everything, as the command does
    assert (tmp_path / "o" / "figures" / "shapes.png").is_file()
    flags = pd.read_csv(tmp_path / "o" / "frames.csv")["flag"]
    assert (flags == "no_robot").all() and len(flags) == 8


def _silhouette_checks(frames, tr, min_tracked):
    assert tr.tracked.mean() >= min_tracked
    lengths = tr.length_px[tr.tracked]
    assert np.std(lengths) / np.mean(lengths) < 0.08
    bg = tr.background
    for i in np.flatnonzero(tr.tracked)[::5]:
        d = 1.0 - frames[i].astype(float) / bg
        p = tr.points_px[i]
        vals = d[np.clip(p[:, 1].round().astype(int), 0, d.shape[0] - 1),
                 np.clip(p[:, 0].round().astype(int), 0, d.shape[1] - 1)]  # fmt: skip
        assert np.mean(vals > 0.1) > 0.9  # on the dark body
        n, lab, stats, _ = cv2.connectedComponentsWithStats((d > 0.25).astype(np.uint8))
        big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        extent = max(stats[big, cv2.CC_STAT_WIDTH], stats[big, cv2.CC_STAT_HEIGHT])
        assert tr.length_px[i] > 0.8 * extent
    return lengths


def test_real_celegans(realdata):
    import tifffile

    frames = tifffile.imread(realdata / "worm_celegans_splinebox" / "celegans.tif")
    k = tracking.estimate_scale(frames, length_mm=1.0)  # px per worm length
    tr = tracking.track(frames, px_per_mm=k, length_mm=1.0, body_diameter_mm=0.08,
                        head_diameter_mm=0.08, roi_margin_mm=0.3, head="right")  # fmt: skip
    lengths = _silhouette_checks(frames, tr, min_tracked=0.9)
    assert 70 < np.median(lengths) < 150  # about half the 187-px-wide crop, plus its waves
    # --head right: the head leads (the worm crawls to the right)
    ok = tr.tracked
    assert np.mean(tr.points_px[ok, 0, 0] > tr.points_px[ok, -1, 0]) > 0.9


def _leading_cos(tr):
    """Mean cosine between each frame's tail→head chord and the centroid's net travel."""
    p = tr.points_px[tr.valid]
    com = p.mean(axis=1)
    travel = (com[-1] - com[0]) / np.hypot(*(com[-1] - com[0]))
    chord = p[:, 0] - p[:, -1]
    return float(np.mean(chord @ travel / np.hypot(*chord.T)))


def test_real_celegans_auto_head_leads(realdata, tmp_path):
    # the worm's ends look alike: --head auto must pick the end leading its crawl (right)
    path = realdata / "worm_celegans_splinebox" / "celegans.tif"
    res = track(path, px_per_mm=10.0, fps=10.0)
    row = res.summary
    assert row["head_rule"] == "motion"
    frames = res.frames.dropna(subset=["head_x_mm"])
    assert len(frames) > 0.9 * row["n_frames"]
    assert np.mean(frames.head_x_mm > frames.tail_x_mm) > 0.9
    chord = (
        frames[["head_x_mm", "head_y_mm"]].to_numpy()
        - frames[["tail_x_mm", "tail_y_mm"]].to_numpy()
    )
    com = frames[["com_x_mm", "com_y_mm"]].to_numpy()
    travel = com[-1] - com[0]
    cos = chord @ travel / np.hypot(*chord.T) / np.hypot(*travel)
    assert np.mean(cos) > 0.9


def _uniform_rod(**kw):
    """A render whose ends look alike: magnet as wide as the body, same transmission by default."""
    cfg = copy.deepcopy(load_config())
    cfg["robot"].update(magnet_diameter_mm=D_MM, neck_diameter_mm=D_MM)
    base = dict(n_frames=50, fps=100.0, px_per_mm=6.0, width=300, height=140, f_hz=5.0,
                amplitude_mm=4.0, speed_mm_s=20.0, heading_deg=170.0, noise=3.0,
                body_transmission=0.45, magnet_transmission=0.45, config=cfg, seed=34)  # fmt: skip
    base.update(kw)
    res = render_robot(**base)
    tr = tracking.track(res.array(), px_per_mm=base["px_per_mm"], head_diameter_mm=D_MM)
    head_err = np.hypot(*(tr.points_px[:, 0] / base["px_per_mm"]
                          - np.asarray(res.truth["centerlines"])[:, 0]).T)  # fmt: skip
    return tr, head_err


@pytest.mark.parametrize("magnet_transmission", [0.45, 0.65])
def test_head_from_motion_when_the_ends_look_alike(magnet_transmission):
    # 0.65: the "magnet" is even fainter than the body, so the darker end is the tail
    tr, head_err = _uniform_rod(magnet_transmission=magnet_transmission)
    assert all(f == "ok" for f in tr.flags)
    assert tr.info["head_rule"] == "motion"
    (rule,) = tr.info["head_rules"]
    assert abs(rule["log_contrast"]) < tracking.MAGNET_MIN_LOG_CONTRAST
    if magnet_transmission > 0.45:
        assert rule["turned"]  # the wider/darker end alone would have been the tail
    assert np.all(head_err < 2 * D_MM)
    assert _leading_cos(tr) > 0.9


def test_head_fallback_without_motion_or_contrast():
    tr, _ = _uniform_rod(speed_mm_s=0.0, heading_deg=10.0, seed=35)
    assert tr.info["head_rule"] == "fallback"
    assert tracking.track(np.zeros((3, 40, 60), np.uint8), px_per_mm=6.0).info["head_rule"] == (
        "none"
    )


def test_user_head_hint_is_recorded():
    hint = tracking.track(
        render_robot(**dict(CASES["f6_oblique_blur"], n_frames=10)).array(),
        px_per_mm=6.0, head="left",
    )  # fmt: skip
    assert hint.info["head_rule"] == "user"


def test_real_zebrafish_restrained(realdata):
    import tifffile

    frames = tifffile.imread(realdata / "zebrafish_stytra" / "fish_restrained_200fps.tif")[:60]
    k = tracking.estimate_scale(frames, length_mm=4.0)
    opts = dict(px_per_mm=k, length_mm=4.0, body_diameter_mm=0.3, head_diameter_mm=0.8,
                roi_margin_mm=1.0)  # fmt: skip
    # the snout of the restrained larva reaches the right edge of the frame: flagged ...
    assert set(tracking.track(frames[:5], **opts).flags) == {"touches_border"}
    # ... and measured when asked to
    tr = tracking.track(frames, allow_border=True, **opts)
    _silhouette_checks(frames, tr, min_tracked=0.9)
    ok = tr.tracked
    # automatic head: the wide dark end with the eyes, on the right of the image; the larva
    # does not advance, so the contrast must be decisive on its own
    assert np.all(tr.points_px[ok, 0, 0] > tr.points_px[ok, -1, 0])
    assert tr.info["head_rule"] == "magnet"
    assert math.isfinite(k)


@pytest.mark.parametrize("executor", tracking.EXECUTORS)
def test_parallel_chunks_match_the_serial_pass(executor):
    kw = dict(n_frames=100, fps=100.0, px_per_mm=6.0, width=280, height=140, f_hz=7.0,
              amplitude_mm=3.0, speed_mm_s=8.0, heading_deg=170.0, noise=3.0,
              motion_blur=False, seed=21)  # fmt: skip
    clip = render_robot(**kw).array()
    frames = np.concatenate([clip, clip[::-1], clip])  # 300 continuous frames
    serial = tracking.track(frames, px_per_mm=6.0)
    parallel = tracking.track(frames, px_per_mm=6.0, workers=2, executor=executor)
    assert parallel.info["workers"] == 2 and serial.info["workers"] == 1
    assert len(parallel.info["timing_s"]["chunks"]) == 2
    expected = "thread" if executor == "auto" else executor  # auto: 300 frames are few
    assert parallel.info["executor"] == expected and serial.info["executor"] is None
    np.testing.assert_allclose(parallel.points_px, serial.points_px, atol=1e-3)
    assert parallel.flags == serial.flags


def test_chunks_of_a_broken_worker_pool_are_done_here():
    """A worker pool that breaks (a killed process): its chunks are tracked by this thread,
    the result is the serial pass's."""
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    class BrokenPool:
        def __init__(self):
            self.calls = 0

        def submit(self, fn, *args):
            self.calls += 1
            fut = Future()
            fut.set_exception(BrokenProcessPool("a worker died"))
            return fut

    kw = dict(n_frames=100, fps=100.0, px_per_mm=6.0, width=280, height=140, f_hz=7.0,
              amplitude_mm=3.0, speed_mm_s=8.0, heading_deg=170.0, noise=3.0,
              motion_blur=False, seed=21)  # fmt: skip
    clip = render_robot(**kw).array()
    frames = np.concatenate([clip, clip[::-1], clip, clip[::-1]])  # 400 frames, 2 chunks
    serial = tracking.track(frames, px_per_mm=6.0)
    tracker_kw = dict(shape=frames.shape[1:], px_per_mm=6.0, body_diameter_mm=1.63,
                      length_mm=32.0, head_diameter_mm=3.26, roi_margin_mm=8.0, n_points=50,
                      head="auto", allow_border=False)  # fmt: skip
    pool = BrokenPool()
    out = tracking._track_parallel(frames, pool, ("array", None), serial.background,
                                   tracker_kw, len(frames), 2)  # fmt: skip
    assert pool.calls == 1  # one job given to the worker, given back
    chunks = out[-1]
    assert len(chunks) == 2 and {c["thread"] for c in chunks} == {"MainThread"}
    np.testing.assert_allclose(out[0][serial.tracked], serial.points_px[serial.tracked],
                               atol=1e-3)  # fmt: skip


def test_more_chunks_than_streams_from_a_file(tmp_path):
    """600 frames in a TIFF, 3 streams: 4 chunks handed out as the streams free up, each
    reading the file itself; the result is the serial pass's."""
    import tifffile

    from robotrack.readers import open_recording

    kw = dict(n_frames=100, fps=100.0, px_per_mm=6.0, width=250, height=130, f_hz=6.0,
              amplitude_mm=3.0, speed_mm_s=5.0, heading_deg=10.0, noise=3.0,
              motion_blur=False, seed=5)  # fmt: skip
    clip = render_robot(**kw).array()
    frames = np.concatenate([clip, clip[::-1]] * 3)
    path = tmp_path / "long.tif"
    tifffile.imwrite(path, frames)
    with open_recording(path, fps=100.0) as rec:
        serial = tracking.track(rec, px_per_mm=6.0)
        par = tracking.track(rec, px_per_mm=6.0, workers=3)
    chunks = par.info["timing_s"]["chunks"]
    assert len(chunks) == 4 and sum(c["frames"] for c in chunks) == 600
    assert [c["first_frame"] for c in chunks] == [0, 150, 300, 450]
    np.testing.assert_allclose(par.points_px, serial.points_px, atol=1e-3)
    assert par.flags == serial.flags


@pytest.mark.parametrize("executor", ["thread", "process"])
def test_parallel_chunks_of_a_view_of_a_file(tmp_path, executor):
    """A view (a slice) of a recording tracked in parallel: every stream reads the view's
    frames, not the file's first ones; the streams keep their reader from chunk to chunk,
    and this thread reads through the caller's recording, which stays open."""
    import tifffile

    from robotrack.readers import open_recording

    kw = dict(n_frames=100, fps=100.0, px_per_mm=6.0, width=250, height=130, f_hz=6.0,
              amplitude_mm=3.0, speed_mm_s=5.0, heading_deg=10.0, noise=3.0,
              motion_blur=False, seed=5)  # fmt: skip
    clip = render_robot(**kw).array()
    blank = np.full_like(clip[:50], 200)  # no robot: frames a wrong mapping would read
    path = tmp_path / "long.tif"
    tifffile.imwrite(path, np.concatenate([blank, clip, clip[::-1], clip, blank]))
    with open_recording(path, fps=100.0) as rec:
        view = rec[50:350]
        serial = tracking.track(view, px_per_mm=6.0)
        opened = []
        real_get = tracking._Readers.get

        def get(self, *args):
            out = real_get(self, *args)
            opened.append(out)
            return out

        try:
            tracking._Readers.get = get  # (seen in this process's streams only)
            par = tracking.track(view, px_per_mm=6.0, workers=2, executor=executor)
        finally:
            tracking._Readers.get = real_get
        assert len(rec) == 400 and np.asarray(view[0]).shape == clip.shape[1:]  # still open
    assert serial.tracked.all()
    chunks = par.info["timing_s"]["chunks"]
    assert len(chunks) == 2 and sum(c["frames"] for c in chunks) == 300
    np.testing.assert_allclose(par.points_px, serial.points_px, atol=1e-3)
    assert par.flags == serial.flags
    assert all(o._indices == range(50, 350) for o in opened)


def test_cli_short_run_with_worker_processes_exits_cleanly(tmp_path):
    """A recording finished before its worker process is up: the command still ends with
    status 0 and nothing on stderr (a process exiting under a starting worker made the
    worker print a traceback)."""
    import subprocess
    import sys

    import tifffile

    kw = dict(n_frames=100, fps=100.0, px_per_mm=6.0, width=250, height=130, f_hz=6.0,
              amplitude_mm=3.0, speed_mm_s=5.0, heading_deg=10.0, noise=3.0,
              motion_blur=False, seed=8)  # fmt: skip
    clip = render_robot(**kw).array()
    path = tmp_path / "short.tif"
    tifffile.imwrite(path, np.concatenate([clip, clip[::-1], clip]))
    code = "import sys; from robotrack.cli import main; main(sys.argv[1:])"
    args = [sys.executable, "-c", code, "track", str(path), "--out", str(tmp_path / "o"),
            "--px-per-mm", "6", "--fps", "100", "--no-figures", "--workers", "2",
            "--executor", "process"]  # fmt: skip
    done = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip() == ""
    assert "tracked 300/300 frames" in done.stdout


def test_background_file(tiny_avi, tmp_path):
    path, res = tiny_avi
    kw = dict(res.truth["parameters"])
    kw = {k: kw[k] for k in ("fps", "px_per_mm", "width", "height", "noise", "seed")}
    blank = _empty_frame(dict(kw, motion_blur=False))
    bg_path = tmp_path / "bg.png"
    cv2.imwrite(str(bg_path), blank)
    res = track(path, px_per_mm=6.0, background=bg_path)
    res.save(tmp_path / "o", figures=False)
    row = res.summary
    assert row["n_tracked"] == 40
    assert row["f_Hz"] == pytest.approx(8.0, rel=REL_TOL["f_Hz"])
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["parameters"]["background"] == str(bg_path) and len(run["inputs"]) == 2
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), blank[:20, :20])
    with pytest.raises(RobotrackError, match="background is 20x20 px"):
        track(path, px_per_mm=6.0, background=small)


def test_self_contact_is_flagged(rng):
    frames = np.full((12, 100, 160), 200.0) + rng.normal(0, 2.0, (12, 100, 160))
    ring = np.zeros((100, 160), np.uint8)
    cv2.circle(ring, (80, 50), 25, 1, 8)
    frames[:, ring > 0] *= 0.4
    tr = tracking.track(
        frames.astype(np.uint8), px_per_mm=2.0, background=np.full((100, 160), 200.0)
    )
    assert set(tr.flags) == {"self_contact"}
    assert not tr.tracked.any()


def test_real_phantom_cine_without_a_robot(realdata, tmp_path, capsys):
    """A real Phantom recording (a scene with no robot): read through the .cine reader, every
    frame flagged, one clear line and exit status 2, the tables still written."""
    path = realdata / "cine_phantom_samples" / "CineFiles_jl" / "dt_test.cine"
    out = tmp_path / "o"
    with pytest.raises(SystemExit) as exc:
        main(["track", str(path), "--out", str(out), "--px-per-mm", "6", "--no-figures"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dt_test.cine" in err[0] and "no robot" in err[0]
    frames = pd.read_csv(out / "frames.csv")
    assert len(frames) == 101 and not frames["tracked"].any()
    assert json.loads((out / "run.json").read_text())["parameters"]["fps"] == pytest.approx(24.0)
