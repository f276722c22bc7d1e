"""Benchmark of the flow stage (issue 17): accuracy on renders of known flows, the linkers
side by side, and the speed of the whole ``robotrack flow`` process, in one run.

Sections:

1. ``accuracy``: renders of :mod:`robotrack.synth.flow` at 10 px/mm, 50 fps, grains of
   0.8-1.6 mm moving up to 3 px a frame, area fraction 0.4 and 0.55, every flow
   (translation, rotation, vortex, shear; the burrow behind the robot, followed in its
   co-moving frame and in the lab): links correct, true steps recovered, the flow map's
   RMS error over cells with >= 20 samples (against the true field at the same samples,
   in the map's frame) as a fraction of the top speed, and the temperature (the summary's,
   noise-corrected, and the naive single-step variance) against the jitter's;
2. ``linkers``: our linker against trackpy's (its linker fed with our prediction, and
   trackpy's own ``NearestVelocityPredict``, and no prediction) on the same detections at 3
   and 6 px a frame: links correct, steps recovered, CPU ms per frame;
3. ``speed``: ``robotrack flow`` (a fresh process, its defaults: ``-j`` the available
   cores, figures) on 400 frames of 768 x 384 with about 1100 grains a frame, written once
   as an .avi; frames/s of wall time, and where the time goes (one frame's steps timed in
   this process: reading, detection, linking and spooling, the map's passes, saving).

Run: ``.venv/bin/python benchmarks/bench_flow.py [SECTION ...] [--json FILE]`` (the
``bench`` extra: trackpy). Sections default to all.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from _results import Results, stamped
from robotrack import load_config
from robotrack.flow import _detect as D
from robotrack.flow import link_grains, measure_flow
from robotrack.synth.flow import flow_velocity, render_flow, robot_track, score_tracks

PPM, FPS = 10.0, 50.0
BOUNDS = {"correct": 0.99, "recovered": 0.95, "map_rms": 0.05, "T": 0.30}


def map_error(res, truth) -> tuple[float, int]:
    """RMS error of the map's cells with >= 20 samples against the true field at the same
    samples (in the map's frame), as a fraction of the top speed; and the cells compared."""
    vel = res.velocities
    u, v = np.zeros(len(vel)), np.zeros(len(vel))
    for t, idx in vel.groupby("t_s").indices.items():
        u[idx], v[idx] = flow_velocity(truth, vel["x_mm"].to_numpy()[idx],
                                       vel["y_mm"].to_numpy()[idx], t)  # fmt: skip
    mf = res.map_frame
    x, y, ok = mf.positions(vel["frame"].to_numpy(), vel["x_mm"].to_numpy(),
                            vel["y_mm"].to_numpy(), mid=True)  # fmt: skip
    tu, tv = mf.velocities(u, v)
    idx = np.where(ok, res.grid.index(x, y), -1)
    n = res.grid.count(idx)
    with np.errstate(invalid="ignore"):
        tu_cell = res.grid.count(idx, tu) / n
        tv_cell = res.grid.count(idx, tv) / n
    fm = res.flow_map
    sel = (fm["n"] >= 20).to_numpy()
    err = np.hypot(fm["u_mm_s"].to_numpy() - tu_cell, fm["v_mm_s"].to_numpy() - tv_cell)[sel]
    top = truth["flow"]["speed_mm_s"]
    return float(np.sqrt(np.mean(err**2)) / top), int(sel.sum())


def case(flow: str, phi: float, *, follow=None, n_frames=40, seed=11, **kw) -> dict:
    """One render measured: ``follow`` None (lab), "laser" (``--follow``) or "track"
    (``--follow-track``, the robot's true head and tail as a back-lit track gives them)."""
    size = {"width": 384, "height": 256}
    if flow == "burrow":
        size = {"width": 640, "height": 320, "speed_mm_s": 15.0}
    r = render_flow(flow=flow, n_frames=n_frames, phi=phi, px_per_mm=PPM, fps=FPS, seed=seed,
                    **size, **kw)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        track = None
        if follow == "track":
            track = Path(tmp) / "frames.csv"
            robot_track(r.truth).to_csv(track, index=False)
        res = measure_flow(r.array(), px_per_mm=PPM, fps=FPS, follow=follow == "laser",
                           follow_track=track)  # fmt: skip
    s = score_tracks(res.tracks, r.truth)
    rms, cells = map_error(res, r.truth)
    tt = r.truth["T_mm2_s2"]
    return {
        "flow": flow + {None: "", "laser": " --follow", "track": " --follow-track"}[follow],
        "phi": phi,
        "correct": s["link_correct_fraction"],
        "recovered": s["steps_recovered_fraction"],
        "map_rms": rms,
        "cells": cells,
        "T_truth": tt,
        "T": float(res.summary["T_mm2_s2"]),
        "T_err": float(res.summary["T_mm2_s2"]) / tt - 1,
        "T_naive_err": float(res.summary["T_naive_mm2_s2"]) / tt - 1,
        "loc_px": s["localisation_rms_mm"] * PPM,
        "noise_px": float(res.summary["localisation_noise_mm"]) * PPM,
        "robot_found": float(res.summary["robot_found_fraction"]),
        "T_outliers": float(res.summary["T_outlier_fraction"]),
    }


def accuracy() -> list[dict]:
    rows = []
    for phi in (0.4, 0.55):
        for flow in ("translation", "rotation", "vortex", "shear"):
            rows.append(case(flow, phi))
        for follow in ("track", "laser", None):
            rows.append(case("burrow", phi, follow=follow))
    print("\n## Accuracy (10 px/mm, 50 fps, grains 0.8-1.6 mm, up to 3 px a frame, 40 frames)")
    print(f"bounds: links correct >= {BOUNDS['correct']:.0%}, steps recovered >= "
          f"{BOUNDS['recovered']:.0%}, map RMS <= {BOUNDS['map_rms']:.0%} of the top speed, "
          f"|T error| <= {BOUNDS['T']:.0%}")  # fmt: skip
    print(f"{'flow':26s} {'phi':>5s} {'correct':>8s} {'recov':>7s} {'map rms':>8s} {'cells':>5s} "
          f"{'T':>6s} {'T err':>7s} {'naive':>7s} {'loc px':>6s} {'noise':>6s} {'out':>5s}")  # fmt: skip
    for r in rows:
        flag = "" if (r["correct"] >= BOUNDS["correct"] and r["recovered"] >= BOUNDS["recovered"]
                      and r["map_rms"] <= BOUNDS["map_rms"] and abs(r["T_err"]) <= BOUNDS["T"]) \
            else "  <- out of bounds"  # fmt: skip
        print(f"{r['flow']:26s} {r['phi']:5.2f} {r['correct']:8.4f} {r['recovered']:7.4f} "
              f"{r['map_rms']:8.3f} {r['cells']:5d} {r['T']:6.2f} {r['T_err']:+7.0%} "
              f"{r['T_naive_err']:+7.0%} {r['loc_px']:6.2f} {r['noise_px']:6.2f} "
              f"{r['T_outliers']:5.1%}{flag}"
              + (f" (robot found in {r['robot_found']:.0%} of the frames)"
                 if r["flow"].endswith("--follow") else ""))  # fmt: skip
    return rows


def _detections(flow: str, phi: float, speed_px: float, seed: int, n_frames=25):
    from robotrack.grains import segment_grains

    rmin, rmax = D.detection_radii_mm(load_config())
    r = render_flow(flow=flow, n_frames=n_frames, phi=phi, width=384, height=256, seed=seed,
                    speed_mm_s=speed_px / PPM * FPS)  # fmt: skip
    parts = []
    for i, f in enumerate(r.frames()):
        g = segment_grains(f, px_per_mm=PPM, min_radius_mm=rmin, max_radius_mm=rmax).grains
        parts.append(pd.DataFrame({"frame": i, "x_mm": g["x_px"] / PPM, "y_mm": g["y_px"] / PPM,
                                   "r_mm": g["r_px"] / PPM}))  # fmt: skip
    return pd.concat(parts, ignore_index=True), r.truth


def _trackpy_plain(det, step, predict):
    import trackpy as tp

    tp.quiet()
    d = det.rename(columns={"x_mm": "x", "y_mm": "y"})
    if predict:
        out = tp.predict.NearestVelocityPredict().link_df(d, step, pos_columns=["x", "y"])
    else:
        out = tp.link(d, step, pos_columns=["x", "y"])
    return out.rename(columns={"x": "x_mm", "y": "y_mm"})


def linkers() -> list[dict]:
    import trackpy  # noqa: F401  (imported before the timings)

    rows = []
    print("\n## Linkers on the same detections (384 x 256, 25 frames)")
    print(f"{'flow':12s} {'phi':>5s} {'px/fr':>5s} {'linker':28s} {'correct':>8s} {'recov':>7s} "
          f"{'ms/frame':>8s}")  # fmt: skip
    for flow, phi, speed, step in (("translation", 0.4, 3, 0.6), ("translation", 0.55, 3, 0.6),
                                   ("vortex", 0.4, 3, 0.6), ("translation", 0.4, 6, 0.8),
                                   ("translation", 0.55, 6, 0.8), ("vortex", 0.55, 6, 0.8)):  # fmt: skip
        det, truth = _detections(flow, phi, speed, seed=21)
        n = det["frame"].nunique()
        for name, fn in (
            ("robotrack (predictive)", lambda d, s=step: link_grains(d, max_step_mm=s)),
            ("trackpy + our prediction", lambda d, s=step: link_grains(d, max_step_mm=s,
                                                                       method="trackpy")),
            ("trackpy NearestVelocity", lambda d, s=step: _trackpy_plain(d, s, True)),
            ("trackpy, no prediction", lambda d, s=step: _trackpy_plain(d, s, False)),
        ):  # fmt: skip
            t = time.process_time()
            tr = fn(det)
            ms = (time.process_time() - t) / n * 1000
            s = score_tracks(tr, truth)
            rows.append({"flow": flow, "phi": phi, "px_per_frame": speed, "linker": name,
                         "correct": s["link_correct_fraction"],
                         "recovered": s["steps_recovered_fraction"], "cpu_ms_per_frame": ms})  # fmt: skip
            print(f"{flow:12s} {phi:5.2f} {speed:5d} {name:28s} {s['link_correct_fraction']:8.4f} "
                  f"{s['steps_recovered_fraction']:7.4f} {ms:8.1f}")  # fmt: skip
    return rows


def _speed_recording(folder: Path) -> Path:
    from robotrack.synth import write_synth

    path = folder / "rotation_768x384_400.cine"
    if not path.exists():
        r = render_flow(flow="rotation", n_frames=400, phi=0.45, width=768, height=384, seed=3)
        write_synth(r, path)
    return path


def _where_time_goes(path: Path, cores: int) -> dict:
    """The run's parts timed in this process: start-up (a ``robotrack --version``
    process), pass 1 (reading, detection in ``cores`` threads, linking, spooling) and the
    map's passes (``measure_flow``), the tables and the figures (``save``); and one thread's
    CPU per frame for detection and for linking with spooling."""
    from robotrack import open as rt_open
    from robotrack.flow import stage as S

    exe = Path(sys.executable).with_name("robotrack")
    t = time.perf_counter()
    subprocess.run([str(exe), "--version"], capture_output=True, check=True)
    out = {"startup_s": time.perf_counter() - t}
    with rt_open(path) as rec:
        t = time.perf_counter()
        res = measure_flow(rec, px_per_mm=PPM, jobs=cores)
        out["measure_flow_s"] = time.perf_counter() - t
        out["pass1_s"] = res._timings["pass1_s"]
        out["map_passes_s"] = res._timings["maps_s"]
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            res.save(tmp, figures=False)
            out["save_tables_s"] = time.perf_counter() - t
            t = time.perf_counter()
            res.draw_figures(Path(tmp) / "figures")
            out["figures_s"] = time.perf_counter() - t
        frames = [np.asarray(rec[i]) for i in range(40)]
        t = time.process_time()
        _ = [np.asarray(rec[i]) for i in range(40)]
        out["read_ms"] = (time.process_time() - t) / 40 * 1e3
    cfg = load_config()
    rmin, rmax = D.detection_radii_mm(cfg)
    kw = {"min_radius_mm": rmin, "max_radius_mm": rmax}
    t = time.process_time()
    dets = [D._work(i, f, ppm=PPM, seg_kw=kw, roi=None, robot_kw=None, small_ppm=4.0)
            for i, f in enumerate(frames)]  # fmt: skip
    out["detect_ms"] = (time.process_time() - t) / 40 * 1e3
    with tempfile.TemporaryDirectory() as tmp:
        run = S._Run(tmp, 40, method="predictive", max_step_mm=None, r_max_mm=rmax)
        t = time.process_time()
        for d in dets:
            run.link(d.index, d.xy, d.r)
            S._accumulate_images(run, d, 4.0, 50.0, False)
        out["link_spool_ms"] = (time.process_time() - t) / 40 * 1e3
        run.finish()
    return out


def _peak_rss_mb(args: list[str]) -> float:
    """Peak resident memory (MB) of a ``robotrack`` process run with ``args``."""
    exe = Path(sys.executable).with_name("robotrack")
    code = (
        "import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, "
        "capture_output=True); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
    )
    out = subprocess.run([sys.executable, "-c", code, str(exe), *args], capture_output=True,
                         text=True, check=True)  # fmt: skip
    return int(out.stdout.strip()) / 1024.0


def speed() -> dict:
    from robotrack import open as rt_open
    from robotrack.writers import write_recording

    folder = Path(tempfile.gettempdir()) / "robotrack-bench-flow"
    folder.mkdir(exist_ok=True)
    path = _speed_recording(folder)
    exe = Path(sys.executable).with_name("robotrack")
    out_dir = folder / "out"
    cores = len(os.sched_getaffinity(0))
    t = time.perf_counter()
    proc = subprocess.run(
        [str(exe), "flow", str(path), "--out", str(out_dir), "--px-per-mm", str(PPM)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    wall = time.perf_counter() - t
    if proc.returncode:
        raise SystemExit(proc.stderr)
    short = folder / "rotation_768x384_100.cine"
    if not short.exists():
        with rt_open(path) as rec:
            write_recording(short, (rec[i] for i in range(100)), fps=FPS, bit_depth=8,
                            n_frames=100)  # fmt: skip
    mem = {
        f"peak_rss_{n}_frames_mb": _peak_rss_mb(["flow", str(p), "--out", str(folder / f"m{n}"),
                                                 "--px-per-mm", str(PPM), "--no-figures"])
        for n, p in ((100, short), (400, path))
    }  # fmt: skip
    summary = pd.read_csv(out_dir / "summary.csv").iloc[0]
    steps = _where_time_goes(path, cores)
    n = int(summary["n_frames"])
    res = {
        "frames": n,
        "grains_per_frame": float(summary["n_detections"]) / n,
        "cores": cores,
        "load_average_1min": os.getloadavg()[0],
        "wall_s": wall,
        "frames_per_s": n / wall,
        **steps,
        **mem,
    }
    print(f"\n## Speed: robotrack flow, {n} frames of 768 x 384 (.cine), "
          f"{res['grains_per_frame']:.0f} grains a frame, defaults (-j {cores}); load average "
          f"{res['load_average_1min']:.1f}")  # fmt: skip
    print(f"whole process: {wall:.1f} s wall, {res['frames_per_s']:.1f} frames/s (bound >= 50)")
    print(f"  start-up {steps['startup_s']:.2f} s; measure_flow {steps['measure_flow_s']:.2f} s "
          f"({n / steps['measure_flow_s']:.1f} frames/s: detection, linking and spooling "
          f"{steps['pass1_s']:.2f} s, the map's passes {steps['map_passes_s']:.2f} s); "
          f"tables {steps['save_tables_s']:.2f} s; figures {steps['figures_s']:.2f} s")  # fmt: skip
    print(
        f"  one thread, CPU per frame: reading {steps['read_ms']:.1f} ms, detection "
        f"{steps['detect_ms']:.1f} ms, linking and spooling {steps['link_spool_ms']:.1f} ms"
    )
    print(f"  peak memory (no figures): {mem['peak_rss_100_frames_mb']:.0f} MB for 100 frames, "
          f"{mem['peak_rss_400_frames_mb']:.0f} MB for 400")  # fmt: skip
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sections", nargs="*", default=["accuracy", "linkers", "speed"])
    ap.add_argument("--json", type=Path, default=None, help="Write the results as JSON.")
    args = ap.parse_args()
    meta = Results("bench_flow", mode=" ".join(args.sections))
    out = {}
    for name in args.sections:
        out[name] = {"accuracy": accuracy, "linkers": linkers, "speed": speed}[name]()
    if args.json:  # (with when, where and the load: benchmarks/_results.py)
        args.json.write_text(json.dumps(stamped(meta, out), indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
