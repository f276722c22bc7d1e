"""Accuracy and speed of ``robotrack track`` (tracking issue's bounds), measured in one run.

Accuracy: a sweep of renders (f 1-20 Hz, A_r 1-8 mm, U 0-40 mm/s, headings all round,
6-12 px/mm, 50-200 fps, noise up to 8 grey levels, vignetting, bead texture, .mp4 and MJPG
compression, slow turns) tracked and compared with the renderer's ground truth. Printed per
case: relative errors of f, A_r, A_b, v_phi, U_r (absolute for U = 0), centerline RMS error
in body diameters (mean and worst frame), head/tail flips and failed frames.

Speed: a 1024x512, 1500-frame render written as MJPG .avi, uncompressed TIFF and Phantom
.cine; ``track`` + ``save`` time / decode-only time for the .avi (goal <= 1.5), frames/s on the
TIFF and .cine (goal >= 1000 on 2 cores); one stream, two threads, two processes; each timing the best
of ``--repeat`` runs (the machine is shared); then the first run in a fresh process (the imports,
SciPy's BLAS/LAPACK look-up of the compiled kernels and the fork server's imports are paid
once per process). The
timings are of a first analysis (the input's SHA-256 computed), and, for TIFF and cine, of a
re-run (the checksum from the cache).

Usage::

    python benchmarks/bench_track.py            # sweep + speed
    python benchmarks/bench_track.py --quick    # fewer sweep cases, 300-frame speed test
    python benchmarks/bench_track.py --no-speed

The tables are also written as JSON (``--json PATH``, default
``docs/validation/bench_track.json``, read by the docs' validation page).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _results import Results, add_json_option

BOUNDS = {"f_Hz": 0.02, "A_r_mm": 0.02, "v_phi_mm_s": 0.02, "U_r_mm_s": 0.02, "A_b_mm": 0.05}
U_ZERO_ABS = 0.2  # mm/s
RMS_BOUND_D = 0.1  # body diameters

# name, render parameters, container
CASES = [
    ("f1 A8 U0 slow", dict(f_hz=1.0, amplitude_mm=8.0, speed_mm_s=0.0, heading_deg=45,
                           px_per_mm=6, fps=50, noise=4, wavelength_mm=60), None),
    ("f3 A6 U5", dict(f_hz=3.0, amplitude_mm=6.0, speed_mm_s=5.0, heading_deg=135,
                      px_per_mm=8, fps=100, noise=2, wavelength_mm=50), None),
    ("f6 A4 U20 beads", dict(f_hz=6.0, amplitude_mm=4.0, speed_mm_s=20.0, heading_deg=0,
                             px_per_mm=8, fps=100, noise=4, bead_texture=0.05), None),
    ("f8 A3 U15 mp4", dict(f_hz=8.0, amplitude_mm=3.0, speed_mm_s=15.0, heading_deg=250,
                           px_per_mm=10, fps=100, noise=3), ".mp4"),
    ("f10 A2.5 U25 turn", dict(f_hz=10.0, amplitude_mm=2.5, speed_mm_s=25.0, heading_deg=300,
                               turn_deg_s=8.0, px_per_mm=6, fps=100, noise=4), None),
    ("f12 A2 U30 s8", dict(f_hz=12.0, amplitude_mm=2.0, speed_mm_s=30.0, heading_deg=180,
                           px_per_mm=6, fps=200, noise=8, vignetting=0.5), None),
    ("f15 A1.5 U40 50fps", dict(f_hz=15.0, amplitude_mm=1.5, speed_mm_s=40.0, heading_deg=90,
                                px_per_mm=6, fps=50, noise=4, wavelength_mm=35), None),
    ("f20 A1 U10 avi", dict(f_hz=20.0, amplitude_mm=1.0, speed_mm_s=10.0, heading_deg=20,
                            px_per_mm=12, fps=200, noise=3), ".avi"),
    ("f5 A5 U0 rigid", dict(f_hz=5.0, amplitude_mm=5.0, speed_mm_s=0.0, heading_deg=210,
                            rigid_fraction=0.6, px_per_mm=8, fps=100, noise=6), None),
    ("f4 A7 U12 arc", dict(f_hz=4.0, amplitude_mm=7.0, speed_mm_s=12.0, heading_deg=160,
                           wave_coordinate="arc", px_per_mm=8, fps=100, noise=4,
                           wavelength_mm=40), None),
    ("f6 A4 U10 faint body", dict(f_hz=6.0, amplitude_mm=4.0, speed_mm_s=10.0, heading_deg=60,
                                  body_transmission=0.8, px_per_mm=8, fps=100, noise=6), None),
    ("f2 A5 U8 12px s8 mp4", dict(f_hz=2.0, amplitude_mm=5.0, speed_mm_s=8.0, heading_deg=330,
                                  px_per_mm=12, fps=50, noise=8, bead_texture=0.05,
                                  vignetting=0.5), ".mp4"),
    ("f9 A3 U20 12bit", dict(f_hz=9.0, amplitude_mm=3.0, speed_mm_s=20.0, heading_deg=120,
                             px_per_mm=7, fps=150, noise=5, bit_depth=12, flicker=0.05,
                             light_level=140), None),
]  # fmt: skip
QUICK = [0, 2, 3, 4, 6, 8, 10]


def _geometry(p: dict) -> dict:
    """Frame size and length so the run stays in view with several cycles."""
    k = p["px_per_mm"]
    fps = p["fps"]
    n = int(np.clip(fps * max(5.0 / p["f_hz"], 1.0), 100, 400))
    dur = n / fps
    travel = p["speed_mm_s"] * dur
    h = math.radians(p["heading_deg"])
    extra = 45.0 + 2 * p["amplitude_mm"]
    turn = abs(p.get("turn_deg_s", 0.0)) * dur / 90.0 * travel
    w_mm = abs(math.cos(h)) * travel + extra + turn
    h_mm = abs(math.sin(h)) * travel + extra + turn
    return {"n_frames": n, "width": int(w_mm * k) // 2 * 2, "height": int(h_mm * k) // 2 * 2}


def _run_case(args):
    from robotrack.backlit import tracking
    from robotrack.backlit.kinematics import run_kinematics
    from robotrack.config import load_config
    from robotrack.readers import open_recording
    from robotrack.synth import render_robot, write_synth

    name, params, container, seed = args
    params = dict(params)
    params.update(_geometry(params))
    res = render_robot(seed=seed, **params)
    truth = res.truth
    k = truth["px_per_mm"]
    cfg = load_config()
    d = cfg["robot"]["body_diameter_mm"]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        if container:
            path = Path(tmp) / f"case{container}"
            write_synth(res, path)
            rec = open_recording(path)
            frames = rec
        else:
            rec = None
            frames = res.array()
        tr = tracking.track(frames, px_per_mm=k, n_points=truth["n_points"])
        if rec is not None:
            rec.close()
    t_track = time.perf_counter() - t0
    pts = tr.points_px / k
    tt = np.arange(len(pts)) / res.fps
    summ, _ = run_kinematics(pts, tt, fps=res.fps, f_nominal=params["f_hz"])
    true_cl = np.asarray(truth["centerlines"])
    ok = np.isfinite(pts).all(axis=(1, 2))
    rms = np.sqrt(np.mean(np.sum((pts - true_cl) ** 2, axis=-1), axis=-1))
    d_head = np.hypot(*(pts[:, 0] - true_cl[:, 0]).T)
    d_swap = np.hypot(*(pts[:, 0] - true_cl[:, -1]).T)
    flips = int(np.sum(ok & (d_swap < d_head)))
    m = truth["metrics"]
    errs = {}
    for q in ("f_Hz", "A_r_mm", "A_b_mm", "v_phi_mm_s", "U_r_mm_s"):
        tv, mv = m[q], summ[q]
        if tv is None or not np.isfinite(mv):
            errs[q] = float("nan")
        elif q == "U_r_mm_s" and abs(tv) < 1e-9:
            errs[q] = abs(mv - tv)  # absolute, mm/s
        else:
            errs[q] = (mv - tv) / tv
    return {
        "name": name,
        "size": f"{params['width']}x{params['height']}x{params['n_frames']}",
        "errs": errs,
        "U0": abs(m["U_r_mm_s"]) < 1e-9,
        "rms_d_mean": float(np.nanmean(rms[ok]) / d) if ok.any() else float("nan"),
        "rms_d_max": float(np.nanmax(rms[ok]) / d) if ok.any() else float("nan"),
        "flips": flips,
        "failed": int((~ok).sum()),
        "n": len(pts),
        "fps_track": len(pts) / t_track,
    }


def sweep(indices, workers: int) -> list[dict]:
    jobs = [(CASES[i][0], CASES[i][1], CASES[i][2], 100 + i) for i in indices]
    with ProcessPoolExecutor(max_workers=workers) as ex:
        return list(ex.map(_run_case, jobs))


def print_table(rows: list[dict]) -> bool:
    head = (f"{'case':20s} {'size':>14s} {'f':>7s} {'A_r':>7s} {'A_b':>7s} {'v_phi':>7s} "
            f"{'U_r':>9s} {'rms/d':>6s} {'max/d':>6s} {'flip':>4s} {'fail':>4s}")  # fmt: skip
    print(head)
    print("-" * len(head))
    all_ok = True
    for r in rows:
        e = r["errs"]
        cells = []
        for q in ("f_Hz", "A_r_mm", "A_b_mm", "v_phi_mm_s"):
            bad = not (abs(e[q]) <= BOUNDS[q])
            all_ok &= not bad
            cells.append(f"{100 * e[q]:+6.2f}%" + ("*" if bad else " "))
        if r["U0"]:
            bad = not (abs(e["U_r_mm_s"]) <= U_ZERO_ABS)
            u = f"{e['U_r_mm_s']:.3f}mm/s" + ("*" if bad else " ")
        else:
            bad = not (abs(e["U_r_mm_s"]) <= BOUNDS["U_r_mm_s"])
            u = f"{100 * e['U_r_mm_s']:+8.2f}%" + ("*" if bad else " ")
        all_ok &= not bad
        rms_bad = not (r["rms_d_mean"] <= RMS_BOUND_D)
        all_ok &= not rms_bad and r["flips"] == 0
        print(f"{r['name']:20s} {r['size']:>14s} " + "".join(c[:8] for c in cells)
              + f" {u:>10s} {r['rms_d_mean']:6.3f}{'*' if rms_bad else ' '}{r['rms_d_max']:6.3f} "
              f"{r['flips']:4d} {r['failed']:4d}")  # fmt: skip
    print("(* = outside the issue's bound: 2 % for f, A_r, v_phi, U_r (0.2 mm/s when U = 0), "
          "5 % for A_b, mean centerline RMS <= 0.1 d, no flips)")  # fmt: skip
    return all_ok


def _best(fn, repeat: int):
    """(best wall time s, its result) of ``repeat`` calls: the machine is shared and noisy;
    the best of a few repeats is the least disturbed one."""
    best, out = math.inf, None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        res = fn()
        t = time.perf_counter() - t0
        if t < best:
            best, out = t, res
    return best, out


def speed(n_frames: int, *, repeat: int = 3, folder: str | None = None) -> None:
    import json

    import cv2

    from robotrack.backlit import track
    from robotrack.readers import open_recording
    from robotrack.synth import render_robot, write_synth

    print(f"\n## Speed: 1024x512, {n_frames} frames, 8 px/mm, 100 fps, f = 10 Hz, U = 4 mm/s "
          f"(best of {repeat})")  # fmt: skip
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        tmp = Path(folder) if folder else Path(scratch)
        tmp.mkdir(parents=True, exist_ok=True)
        # MJPG; uncompressed TIFF and Phantom cine
        paths = [tmp / f"speed_{n_frames}{ext}" for ext in (".avi", ".tif", ".cine")]
        if not all(p.exists() for p in paths):
            t0 = time.perf_counter()
            res = render_robot(n_frames=n_frames, fps=100.0, px_per_mm=8.0, width=1024,
                               height=512, f_hz=10.0, amplitude_mm=3.0, speed_mm_s=4.0,
                               noise=3.0, seed=7, motion_blur=False)  # fmt: skip
            for p in paths:
                write_synth(res, p)
            print(f"  render + write: {time.perf_counter() - t0:.1f} s")
            del res

        def decode(path):
            with open_recording(path) as rec:
                return sum(int(frame[0, 0]) for frame in rec)

        def decode_cv(path):  # the usual way: OpenCV's decoding to BGR, then gray
            cap = cv2.VideoCapture(str(path))
            while True:
                ok, frame = cap.read()
                if not ok:
                    break
                cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            cap.release()

        cache_dir = tmp / "checksum_cache"

        def cache(on: bool) -> None:  # a first analysis (no cached checksum) or a re-run
            os.environ["ROBOTRACK_CACHE_DIR"] = str(cache_dir) if on else "off"

        variants = [(1, "thread", False), (2, "thread", False), (2, "process", False),
                    (2, "thread", True), (2, "process", True)]  # fmt: skip
        for path in paths:
            t_dec, _ = _best(lambda p=path: decode(p), repeat)
            t_cv = _best(lambda p=path: decode_cv(p), repeat)[0] if path.suffix == ".avi" else None
            for workers, executor, cached in variants:
                if cached and path.suffix == ".avi":  # (hashing the small .avi costs little)
                    continue
                out = tmp / f"out_{path.stem}_{workers}_{executor}"
                cache(cached)
                if cached:  # settled (the cache takes files not modified in the last 2 s)
                    old = time.time() - 60
                    os.utime(path, (old, old))
                    track(path, px_per_mm=8.0, fps=100.0, jobs=1).save(out, figures=False)

                def run(out=out, workers=workers, executor=executor, path=path):
                    cpu0 = time.process_time()
                    res = track(path, px_per_mm=8.0, fps=100.0, jobs=workers,
                                executor=executor)  # fmt: skip
                    row = res.summary
                    res.save(out, figures=False)
                    cpu = time.process_time() - cpu0  # this process's threads
                    run_json = json.loads((out / "run.json").read_text())
                    return row, cpu, run_json["parameters"]["tracking_info"]["timing_s"]

                t_trk, (row, cpu, timing) = _best(run, repeat)  # all columns of the best run
                t_pass, t_bg = timing["frame_pass"], timing["background"]
                streams = (f"{workers} ({executor}es)" if executor == "process" and workers > 1
                           else (f"{workers} (threads)" if workers > 1 else "1"))  # fmt: skip
                if cached:
                    streams += ", checksum cached"
                rows.append((path.suffix, t_dec, t_cv, streams, t_trk, cpu, t_bg, t_pass,
                             row["n_tracked"]))  # fmt: skip
        # the first run in a fresh process: the imports (and, with processes, the fork
        # server's imports) are paid once per process
        cold = {}
        code = (
            "import sys, time\n"
            "from pathlib import Path\n"
            "from robotrack.backlit import track\n"
            "if __name__ == '__main__':\n"
            "    t0 = time.perf_counter()\n"
            "    track(Path(sys.argv[1]), px_per_mm=8.0, fps=100.0, jobs=2,\n"
            "          executor=sys.argv[3]).save(Path(sys.argv[2]), figures=False)\n"
            "    print(time.perf_counter() - t0)\n"
        )
        script = tmp / "cold_run.py"
        script.write_text(code)
        for path in paths:
            for executor in ("thread", "process"):
                for cached in (False, True):
                    if cached and path.suffix == ".avi":
                        continue
                    cache(cached)
                    best = math.inf
                    for _ in range(max(1, repeat)):
                        done = subprocess.run(
                            [sys.executable, str(script), str(path), str(tmp / "cold_out"),
                             executor],
                            capture_output=True, text=True, check=True,
                        )  # fmt: skip
                        best = min(best, float(done.stdout.split()[-1]))
                    cold[(path.suffix, executor, cached)] = best
        os.environ.pop("ROBOTRACK_CACHE_DIR", None)
    print("  | input | decode only s (frames/s): robotrack reader; OpenCV BGR+gray | streams "
          "| `robotrack track` s (frames/s) | ratio to decode: reader; OpenCV "
          "| CPU s (this process) | background s | frame pass s (frames/s) | tracked |")  # fmt: skip
    print("  |---|---|---|---|---|---|---|---|---|")
    for name, t_dec, t_cv, streams, t_trk, cpu, t_bg, t_pass, n_ok in rows:
        cv_dec = f"; {t_cv:.2f} ({n_frames / t_cv:.0f})" if t_cv else ""
        cv_ratio = f"; {t_trk / t_cv:.2f}" if t_cv else ""
        print(f"  | {name} | {t_dec:.2f} ({n_frames / t_dec:.0f}){cv_dec} | {streams} "
              f"| {t_trk:.2f} ({n_frames / t_trk:.0f}) | {t_trk / t_dec:.2f}{cv_ratio} "
              f"| {cpu:.2f} | {t_bg:.2f} | {t_pass:.2f} ({n_frames / t_pass:.0f}) "
              f"| {n_ok}/{n_frames} |")  # fmt: skip
    print("  first run in a fresh process (in-process time of the call, best of the repeats):")
    for (suffix, executor, cached), t in cold.items():
        note = ", checksum cached" if cached else ""
        print(f"    {suffix}, 2 streams ({executor}{note}): {t:.2f} s "
              f"({n_frames / t:.0f} frames/s)")  # fmt: skip
    print(
        "  goals: MJPG ratio <= 1.5; uncompressed (TIFF, cine) >= 1000 frames/s on 2 cores. "
        "robotrack's reader decodes MJPG packets straight to gray (about 2x OpenCV's "
        "BGR decoding + conversion), which makes the first ratio stricter. "
        "`robotrack track` = the whole stage (background, pass, kinematics, tables, "
        "run.json with the input's SHA-256, hashed while the frames are tracked; no "
        "figures), as a first analysis of the recording, except the rows 'checksum "
        "cached' (a re-run: the SHA-256 from robotrack's checksum cache, as a resumed "
        "batch or a second analysis finds it); streams = this thread plus "
        "workers - 1 worker processes (default) or threads; frame pass = decoding, "
        "segmentation and centerlines of every frame"
    )
    print(
        f"  cores available: {os.cpu_count()}; load average at the end: "
        f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--speed-frames", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=3, help="speed: best of this many runs")
    ap.add_argument(
        "--speed-dir",
        default=None,
        help="speed: keep the rendered recordings here (reused when present)",
    )
    add_json_option(ap, "bench_track")
    args = ap.parse_args()
    mode = "quick" if args.quick else "full"
    mode += ", no sweep" if args.no_sweep else ""
    mode += ", no speed" if args.no_speed else ""
    results = Results("bench_track", mode=mode)
    if not args.no_sweep:
        idx = QUICK if args.quick else range(len(CASES))
        t0 = time.perf_counter()
        rows = sweep(list(idx), args.workers)
        ok = print_table(rows)
        line = (
            f"sweep: {len(rows)} cases in {time.perf_counter() - t0:.0f} s; all within bounds: {ok}"
        )
        print(line)
        _sweep_json(results, rows, line)
    if not args.no_speed:
        with results.capture():
            speed(
                args.speed_frames or (300 if args.quick else 1500),
                repeat=args.repeat,
                folder=args.speed_dir,
            )
    results.write(args.json)


def _sweep_json(results, rows: list[dict], line: str) -> None:
    """The sweep table as JSON: errors in per cent (U_r in mm/s for U = 0)."""
    table = []
    for r in rows:
        e = r["errs"]
        u = e["U_r_mm_s"] if r["U0"] else 100 * e["U_r_mm_s"]
        table.append(
            [r["name"], r["size"]]
            + [round(100 * e[q], 3) for q in ("f_Hz", "A_r_mm", "A_b_mm", "v_phi_mm_s")]
            + [round(u, 3), "mm/s" if r["U0"] else "%", round(r["rms_d_mean"], 4),
               round(r["rms_d_max"], 4), r["flips"], r["failed"]]
        )  # fmt: skip
    results.table(
        "sweep",
        "Accuracy sweep: errors against the renderer's truth",
        ["case", "size (w x h x frames)", "f err %", "A_r err %", "A_b err %", "v_phi err %",
         "U_r err", "U_r unit", "CL RMS / d mean", "CL RMS / d worst", "flips", "failed"],
        table,
        notes=[
            "bounds: 2 % for f, A_r, v_phi, U_r (0.2 mm/s when U = 0), 5 % for A_b, mean "
            "centerline RMS <= 0.1 d, no flips",
            line,
        ],
    )  # fmt: skip


if __name__ == "__main__":
    main()
