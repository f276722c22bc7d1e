"""Benchmark ``robotrack batch``: -j 2 against -j 1, peak memory per worker, runs per minute.

Usage::

    python benchmarks/bench_batch.py            # 40 recordings of 1024x512 x 1000 frames
    python benchmarks/bench_batch.py --quick    # 8 recordings of 512x256 x 200 frames

The recordings are rendered once with ``robotrack.synth`` into a cache folder outside the
repository (``/tmp/robotrack_bench_batch`` by default; reused when present) as MJPG .avi.
Both batches run the real stages (``track`` on every recording, then ``fit``) with
``--force`` and without figures (``--figures`` to include them), through the same code path
as the CLI. Peak memory is each worker process's peak resident set size
(``resource.getrusage``), so it includes the imported libraries. The table is also written
as JSON (``--json PATH``, default ``docs/validation/bench_batch.json``, read by the docs'
validation page).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from _results import Results, add_json_option

GOAL_SPEEDUP = 1.8
GOAL_MEMORY_MB = 500.0


def _render_one(job: tuple[str, dict]) -> str:
    from robotrack import synth

    path, options = job
    if not Path(path).exists():
        tmp = Path(path).with_name(".part_" + Path(path).name)
        synth.write_synth(synth.render_robot(**options), tmp)
        os.replace(tmp, path)
        truth = synth.truth_path(tmp)
        if truth.exists():
            os.replace(truth, synth.truth_path(path))
    return path


def _campaign(cache: Path, *, n_runs: int, width: int, height: int, frames: int, ext: str) -> Path:
    folder = cache / f"{n_runs}x{width}x{height}x{frames}{ext.replace('.', '_')}"
    folder.mkdir(parents=True, exist_ok=True)
    manifest = folder / "manifest.csv"
    px_per_mm = width / 128.0  # 128 mm field of view: 8 px/mm at 1024 px
    lines = ["path,kind,h_b_cm,f_Hz,B_mT,trial,plane_mm,fps,px_per_mm,roi_mm,reference"]
    jobs = []
    conditions = [(h, f) for h in (0, 1, 2, 3) for f in (3.0, 6.0, 9.0, 12.0, 15.0)]
    for i in range(n_runs):
        h_b, f = conditions[i % len(conditions)]
        trial = i // len(conditions) + 1
        name = f"hb{h_b}cm_f{f:g}Hz_B4mT_t{trial}{ext}"
        options = {
            "n_frames": frames,
            "fps": 200.0,
            "px_per_mm": px_per_mm,
            "width": width,
            "height": height,
            "f_hz": f,
            "amplitude_mm": 4.0 - 0.15 * f - 0.3 * h_b,
            "wavelength_mm": 200.0 / f + 10.0,
            "speed_mm_s": max(0.0, 12.0 - 2.0 * h_b),
            "heading_deg": (37.0 * i) % 360.0,
            "seed": 1000 + i,
        }
        jobs.append((os.fspath(folder / name), options))
        lines.append(f"{name},backlit,{h_b},{f:g},4,{trial},0,200,{px_per_mm:g},,")
    todo = [j for j in jobs if not Path(j[0]).exists()]
    if todo:
        print(f"rendering {len(todo)} recordings into {folder} ...", flush=True)
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=os.cpu_count()) as pool:
            for k, path in enumerate(pool.map(_render_one, todo), 1):
                print(f"  [{k}/{len(todo)}] {Path(path).name}", flush=True)
        print(f"rendered in {time.perf_counter() - t0:.0f} s", flush=True)
    manifest.write_text("\n".join(lines) + "\n")
    return manifest


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="8 x 512x256 x 200 frames")
    parser.add_argument("--n-runs", type=int, default=None)
    parser.add_argument("--width", type=int, default=None)
    parser.add_argument("--height", type=int, default=None)
    parser.add_argument("--frames", type=int, default=None)
    parser.add_argument("--ext", default=".avi", help="recording format (.avi, .tif, .cine ...)")
    parser.add_argument("--cache", type=Path, default=Path("/tmp/robotrack_bench_batch"))
    parser.add_argument("--figures", action="store_true", help="also draw every figure")
    add_json_option(parser, "bench_batch")
    args = parser.parse_args()
    results = Results("bench_batch")
    quick = (8, 512, 256, 200)
    full = (40, 1024, 512, 1000)
    n_runs, width, height, frames = quick if args.quick else full
    n_runs = args.n_runs or n_runs
    width, height, frames = args.width or width, args.height or height, args.frames or frames

    from robotrack import batch, load_config

    manifest = _campaign(
        args.cache, n_runs=n_runs, width=width, height=height, frames=frames, ext=args.ext
    )
    config = load_config()
    runs = batch.read_manifest(manifest, config=config)
    rows = {}
    with tempfile.TemporaryDirectory(prefix="robotrack_bench_batch_") as tmp:
        for jobs in (1, 2):
            out = Path(tmp) / f"j{jobs}"
            t0 = time.perf_counter()
            res = batch.run_batch(
                runs,
                out,
                config=config,
                executor="process",
                jobs=jobs,
                force=True,
                figures=args.figures,
            )
            wall = time.perf_counter() - t0
            peaks: dict[int, float] = {}
            for r in res.results.values():
                if r.get("pid") is not None:
                    peaks[r["pid"]] = max(peaks.get(r["pid"], 0.0), r["peak_rss_mb"])
            per_run = [r["elapsed_s"] for r in res.results.values()]
            cpu = [r.get("cpu_s", float("nan")) for r in res.results.values()]
            rows[jobs] = {
                "wall_s": wall,
                "runs_per_min": 60.0 * len(runs) / wall,
                "peak_mb": max(peaks.values()) if peaks else float("nan"),
                "workers": len(peaks),
                "ok": res.n_ok,
                "error": res.n_error,
                "mean_run_s": sum(per_run) / max(1, len(per_run)),
                "mean_cpu_s": sum(cpu) / max(1, len(cpu)),
            }
            errors = res.summary[res.summary["status"] == "error"]
            for _, e in errors.head(3).iterrows():
                print(f"  j{jobs} error {e['run_id']}: {e['error']}", file=sys.stderr)
            load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
            print(f"-j {jobs}: {wall:.1f} s (load average {load})", flush=True)

    print()
    print(
        f"load average (1, 5, 15 min) at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())}"
    )
    print(
        f"campaign: {len(runs)} recordings of {width}x{height} x {frames} frames ({args.ext}), "
        f"{os.cpu_count()} cores, figures {'on' if args.figures else 'off'}"
    )
    print(f"{'jobs':>4} {'wall s':>8} {'runs/min':>9} {'s/run':>7} {'cpu s/run':>10} "
          f"{'peak MB/worker':>15} {'workers':>8} {'ok':>4} {'err':>4}")  # fmt: skip
    for jobs, r in rows.items():
        print(
            f"{jobs:>4} {r['wall_s']:>8.1f} {r['runs_per_min']:>9.2f} {r['mean_run_s']:>7.1f} "
            f"{r['mean_cpu_s']:>10.1f} {r['peak_mb']:>15.0f} {r['workers']:>8d} {r['ok']:>4d} "
            f"{r['error']:>4d}"
        )
    speedup = rows[1]["wall_s"] / rows[2]["wall_s"]
    peak = max(r["peak_mb"] for r in rows.values())
    lines = [
        f"speed-up -j 2 / -j 1: {speedup:.2f}x (goal >= {GOAL_SPEEDUP}x) "
        f"{'MET' if speedup >= GOAL_SPEEDUP else 'NOT MET'}",
        f"peak memory per worker: {peak:.0f} MB (goal < {GOAL_MEMORY_MB:.0f} MB) "
        f"{'MET' if peak < GOAL_MEMORY_MB else 'NOT MET'}",
    ]
    for line in lines:
        print(line)
    campaign = (
        f"{len(runs)} recordings of {width}x{height} x {frames} frames ({args.ext}), "
        f"figures {'on' if args.figures else 'off'}"
    )
    results.mode = ("quick: " if args.quick else "") + campaign
    results.table(
        "jobs",
        f"robotrack batch, -j 1 and -j 2: {campaign}",
        ["jobs", "wall s", "runs/min", "s/run", "CPU s/run", "peak MB/worker", "workers", "ok",
         "errors"],
        [[j, round(r["wall_s"], 1), round(r["runs_per_min"], 2), round(r["mean_run_s"], 1),
          round(r["mean_cpu_s"], 1), round(r["peak_mb"]), r["workers"], r["ok"], r["error"]]
         for j, r in rows.items()],
        notes=lines,
    )  # fmt: skip
    results.write(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
