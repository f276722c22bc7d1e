"""Speed of the grain kernels (Cython, ``robotrack.grains._kernels``) against numba, in one run.

The inputs are captured from a real segmentation of 1024 x 512 beds at 10 px/mm (phi 0.6,
about 2000 grains a frame, the README's speed case): every kernel call ``segment_grains``
and ``PhiMap.add`` make is recorded with its arguments. Then, in one process, alternating:

1. each kernel on its captured calls (the sum of one frame's calls; the best of
   ``--repeat`` rounds of this thread's CPU time, so that a shared machine's other work
   does not count; in-place arguments copied fresh outside the timing): Cython against the
   numba kernels of an older ``grains/_kernels.py`` given by ``--numba PATH`` (skipped when
   absent: e.g. a copy of main's file from before the conversion);
2. the whole ``segment_grains`` per frame with the Cython kernels and with the numba ones
   (the stage's modules' kernel names pointed at the numba module), one thread, and two
   threads (a pool of two, as ``robotrack grains -j 2``): wall and CPU time per frame, each
   the median of ``--repeat`` alternating rounds.

Ratios are numba time / Cython time (above 1: Cython faster). Results are checked equal
(kernel outputs bit-identical, detections equal) before any timing. One OpenCV thread.

Run: ``.venv/bin/python benchmarks/bench_grain_kernels.py [--numba PATH] [--json OUT.json]``
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import json
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

# (numba's cache of the compared kernels: a folder of this benchmark's own, where they are
# always loaded under one module name; set before numba is imported)
os.environ.setdefault(
    "NUMBA_CACHE_DIR", str(Path(tempfile.gettempdir()) / "robotrack-bench-grain-kernels")
)

import numpy as np

from _results import Results, stamped
from robotrack import grains as G
from robotrack import load_config
from robotrack.grains import _kernels as CY
from robotrack.synth.grains import render_grains

RMIN, RMAX = G.default_radii_mm(load_config())
PPM = 10.0
KERNELS = sorted(n for n in dir(CY) if n.startswith("_nb_") or n.startswith("_NO_"))


def _stage_modules():
    """The modules of the grains stage that hold kernel names (imported from _kernels)."""
    return [
        m
        for name, m in sorted(sys.modules.items())
        if name.startswith("robotrack.grains") and m is not None and m is not CY
        and any(hasattr(m, k) for k in KERNELS)
    ]  # fmt: skip


def _use(kernels) -> None:
    """Point the stage's modules' kernel names at ``kernels`` (a module)."""
    for m in _stage_modules():
        for k in KERNELS:
            if hasattr(m, k):
                setattr(m, k, getattr(kernels, k))


def _load_numba(path: str | None):
    if not path or not Path(path).is_file():
        return None
    spec = importlib.util.spec_from_file_location("numba_grain_kernels", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # (numba's cache reloads the module by its name)
    spec.loader.exec_module(mod)
    return mod


def _seg(frame):
    return G.segment_grains(frame, px_per_mm=PPM, min_radius_mm=RMIN, max_radius_mm=RMAX)


def _phi_maps(seg, shape):
    """What the stage's maps call per frame: a grid fixed in the image and one moving with
    the robot (rotated, the robot's silhouette excluded)."""
    fixed = G.PhiMap((0.0, shape[1] / PPM), (0.0, shape[0] / PPM), 1.0)
    fixed.add(seg, px_per_mm=PPM)
    moving = G.PhiMap((-20.0, 20.0), (-10.0, 10.0), 1.0)
    robot = np.zeros(shape, bool)
    robot[200:260, 300:700] = True
    moving.add(seg, px_per_mm=PPM, origin_mm=(70.0, 23.0), angle=0.3, robot_mask=robot)


def _capture(frame):
    """Every kernel call of one frame's segmentation and maps: ``[(name, args), ...]``."""
    calls = []
    saved = {m: {k: getattr(m, k) for k in KERNELS if hasattr(m, k)} for m in _stage_modules()}

    def recorder(name, fn):
        def rec(*args):
            calls.append((name, copy.deepcopy(args)))
            return fn(*args)

        return rec

    for m, names in saved.items():
        for k, fn in names.items():
            if k.startswith("_nb_"):
                setattr(m, k, recorder(k, fn))
    try:
        seg = _seg(frame)
        _phi_maps(seg, frame.shape)
    finally:
        for m, names in saved.items():
            for k, fn in names.items():
                setattr(m, k, fn)
    return calls


def _same(a, b) -> bool:
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()
        )
    return a == b


def _time_calls(mod, calls, name) -> float:
    """CPU seconds (this thread's: not the time the machine gives to others) of one frame's
    calls of kernel ``name`` with ``mod``'s kernel."""
    fn = getattr(mod, name)
    total = 0.0
    for n, args in calls:
        if n != name:
            continue
        a = copy.deepcopy(args)  # (in-place kernels get fresh arguments, not timed)
        t = time.thread_time()
        fn(*a)
        total += time.thread_time() - t
    return total


def kernels_table(calls, nb, repeat: int) -> list[dict]:
    names = sorted({n for n, _ in calls})
    # outputs and in-place effects bit-identical before timing
    for n, args in calls:
        a, b = copy.deepcopy(args), copy.deepcopy(args)
        ra, rb = getattr(CY, n)(*a), getattr(nb, n)(*b)
        if not (_same(ra, rb) and _same(list(a), list(b))):
            raise SystemExit(f"{n}: the Cython and numba kernels differ on a captured call")
    rows = []
    for n in names:
        cy_t, nb_t = [], []
        for _ in range(repeat):
            nb_t.append(_time_calls(nb, calls, n))
            cy_t.append(_time_calls(CY, calls, n))
        rows.append({
            "kernel": n,
            "calls_per_frame": sum(1 for c, _ in calls if c == n),
            "numba_ms": 1000 * min(nb_t),
            "cython_ms": 1000 * min(cy_t),
            "ratio": min(nb_t) / min(cy_t) if min(cy_t) > 0 else float("nan"),
        })  # fmt: skip
    return rows


def _per_frame(frames, n, threads: int) -> tuple[float, float]:
    """Wall and CPU (this process's, all threads) seconds per frame of ``segment_grains``
    over ``n`` frames with ``threads`` threads."""
    work = [frames[i % len(frames)] for i in range(n)]
    t, c = time.perf_counter(), time.process_time()
    if threads == 1:
        for f in work:
            _seg(f)
    else:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(_seg, work))
    return (time.perf_counter() - t) / n, (time.process_time() - c) / n


def frame_table(frames, nb, repeat: int, n: int) -> list[dict]:
    rows = []
    for threads in (1, 2):
        got: dict[str, list] = {"cython": [], "numba": []}
        for _ in range(repeat):
            for which in ("numba", "cython") if nb is not None else ("cython",):
                _use(nb if which == "numba" else CY)
                got[which].append(_per_frame(frames, n, threads))
        _use(CY)
        row: dict = {"threads": threads, "frames": n}
        for which, runs in got.items():
            if runs:
                row[f"{which}_wall_ms"] = 1000 * statistics.median(r[0] for r in runs)
                row[f"{which}_cpu_ms"] = 1000 * statistics.median(r[1] for r in runs)
        if nb is not None:
            row["ratio_wall"] = row["numba_wall_ms"] / row["cython_wall_ms"]
            row["ratio_cpu"] = row["numba_cpu_ms"] / row["cython_cpu_ms"]
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--numba", help="path of a numba grains/_kernels.py to compare with")
    ap.add_argument("--repeat", type=int, default=7, help="rounds (default 7)")
    ap.add_argument("--frames", type=int, default=12, help="frames a round (default 12)")
    ap.add_argument("--json", help="write the results to this JSON file")
    args = ap.parse_args()
    meta = Results("bench_grain_kernels", mode="numba compared" if args.numba else "Cython alone")
    import cv2

    from robotrack.grains._parallel import _reuse_freed_memory

    cv2.setNumThreads(1)
    _reuse_freed_memory()  # (as the CLI: freed frame buffers kept for reuse)
    res = render_grains(n_frames=4, phi=0.6, px_per_mm=PPM, width=1024, height=512, seed=9)
    frames = list(res.array())
    nb = _load_numba(args.numba)
    if args.numba and nb is None:
        print(f"(no numba kernels at {args.numba}: Cython timed alone)")
    calls = _capture(frames[0])
    seg_cy = _seg(frames[1])
    out = {"frame": "1024x512, 10 px/mm, phi 0.6", "grains": len(seg_cy.grains),
           "cpus": os.cpu_count(), "load_start": os.getloadavg()[0],
           "kernel_calls_per_frame": len(calls)}  # fmt: skip
    print(f"## Grain kernels: 1024x512 frames at 10 px/mm, {len(seg_cy.grains)} grains, "
          f"{len(calls)} kernel calls a frame, load {os.getloadavg()[0]:.1f}")  # fmt: skip
    if nb is not None:
        _use(nb)
        for f in frames:  # (numba compiles or loads its cache: not timed)
            _seg(f)
        seg_nb = _seg(frames[1])
        _use(CY)
        if not seg_nb.grains.equals(seg_cy.grains):
            raise SystemExit("the detections differ between the Cython and numba kernels")
        rows = kernels_table(calls, nb, args.repeat)
        out["kernels"] = rows
        print("\n| kernel | calls a frame | numba ms/frame | Cython ms/frame | numba / Cython |")
        print("|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['kernel']} | {r['calls_per_frame']} | {r['numba_ms']:.3f} | "
                  f"{r['cython_ms']:.3f} | {r['ratio']:.2f} |")  # fmt: skip
        tn = sum(r["numba_ms"] for r in rows)
        tc = sum(r["cython_ms"] for r in rows)
        print(f"| all kernels | {len(calls)} | {tn:.2f} | {tc:.2f} | {tn / tc:.2f} |")
        out["kernels_total"] = {"numba_ms": tn, "cython_ms": tc, "ratio": tn / tc}
    for f in frames:
        _seg(f)
    rows = frame_table(frames, nb, args.repeat, args.frames)
    out["segment_grains"] = rows
    print("\n| segment_grains | Cython wall ms/frame | Cython CPU ms/frame | numba wall ms/frame "
          "| numba CPU ms/frame | numba / Cython (wall) | numba / Cython (CPU) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        nbc = (f"{r['numba_wall_ms']:.1f} | {r['numba_cpu_ms']:.1f} | {r['ratio_wall']:.3f} | "
               f"{r['ratio_cpu']:.3f}" if "ratio_cpu" in r else "- | - | - | -")  # fmt: skip
        print(
            f"| {r['threads']} thread{'s' if r['threads'] > 1 else ''} | "
            f"{r['cython_wall_ms']:.1f} | {r['cython_cpu_ms']:.1f} | {nbc} |"
        )
    out["load_end"] = os.getloadavg()[0]
    print(
        f"(kernels: the best of {args.repeat} rounds of this thread's CPU time; frames: the "
        f"median of {args.repeat} alternating rounds of {args.frames} frames, CPU = this "
        f"process's, all threads; load {out['load_end']:.1f} at the end)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(stamped(meta, out), indent=2) + "\n")


if __name__ == "__main__":
    main()
