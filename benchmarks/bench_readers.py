"""Decode speed of every reader: frames per second, sequential and random access.

Writes one recording per format with :func:`robotrack.writers.write_recording` (larger
frames than the unit tests), then times in this one run:

* ``iter``   - ``for frame in rec`` (the sequential fast path; best of 3 passes after a
  warm-up pass),
* ``random`` - ``rec[i]`` for a shuffled list of indices (seeks),
* ``MB/s``   - decoded bytes per second for ``iter``.

Also reads every real .cine in ``../shared/realdata`` (if present) and, when pims is
installed, compares with pims on the same files. Usage::

    .venv/bin/python benchmarks/bench_readers.py [--frames 200] [--width 640] [--height 480]
        [--json docs/validation/bench_readers.json]

The tables are also written as JSON (``--json``; read by the docs' validation page).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from _results import Results, add_json_option
from robotrack.readers import open_recording
from robotrack.readers.cine import LUT10_TO_12
from robotrack.writers import write_recording

REPO = Path(__file__).resolve().parents[1]
REALDATA = REPO.parent / "shared" / "realdata" / "cine_phantom_samples"


def _frames(n: int, h: int, w: int, dtype, high: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    base = (0.6 + 0.3 * np.sin(xx / 37.0) * np.cos(yy / 23.0)) * (high - 1)
    for i in range(n):
        noise = rng.normal(0, 0.02 * high, (h, w))
        blob = 0.5 * high * np.exp(-((xx - 5 * i % w) ** 2 + (yy - h / 2) ** 2) / 400.0)
        yield np.clip(base + noise - blob, 0, high - 1).astype(dtype)


def _best_pass(frames_iterable_factory, repeats: int = 3) -> tuple[float, int]:
    """Fastest of ``repeats`` timed passes (after one warm-up pass): (seconds, bytes)."""
    best, nbytes = float("inf"), 0
    for k in range(repeats + 1):
        t0 = time.perf_counter()
        nbytes = sum(np.asarray(f).nbytes for f in frames_iterable_factory())
        if k:  # pass 0 warms the OS file cache
            best = min(best, time.perf_counter() - t0)
    return best, nbytes


def _time(rec, order) -> tuple[float, float, float]:
    t_iter, nbytes = _best_pass(lambda: rec)
    t_rand, _ = _best_pass(lambda: (rec[int(i)] for i in order), repeats=1)
    return len(rec) / t_iter, len(order) / t_rand, nbytes / t_iter / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    add_json_option(ap, "bench_readers")
    args = ap.parse_args()
    n, h, w = args.frames, args.height, args.width
    results = Results("bench_readers", mode=f"{n} frames of {w}x{h} px")
    synthetic, real = [], []
    specs = [
        ("cine 8-bit", "r8.cine", np.uint8, 256, {}),
        ("cine 16-bit (12 used)", "r16.cine", np.uint16, 4096, {"bit_depth": 12}),
        ("cine packed 12", "p12.cine", np.uint16, 4096, {"packing": "12"}),
        ("cine packed 10", "p10.cine", np.uint16, 4096, {"packing": "10"}),
        ("tiff 16-bit", "r.tif", np.uint16, 4096, {"bit_depth": 12}),
        ("npy 16-bit", "r.npy", np.uint16, 65536, {}),
        ("folder png 8-bit", "png", np.uint8, 256, {}),
        ("avi MJPG", "r.avi", np.uint8, 256, {}),
        ("avi FFV1", "f.avi", np.uint8, 256, {"codec": "FFV1"}),
        ("mp4 mp4v", "r.mp4", np.uint8, 256, {}),
    ]
    rng = np.random.default_rng(1)
    order = rng.permutation(n)[: min(n, 50)]
    print(f"robotrack readers: {n} frames of {w}x{h} px per format")
    print(f"{'format':<24}{'iter fr/s':>12}{'random fr/s':>14}{'iter MB/s':>12}{'write s':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        for label, name, dtype, high, opts in specs:
            frames = _frames(n, h, w, dtype, high)
            if opts.get("packing") == "10":
                frames = (LUT10_TO_12[(f >> 2).astype(np.int64)] for f in frames)
            t0 = time.perf_counter()
            path = write_recording(Path(tmp) / name, frames, fps=1000.0, **opts)
            t_write = time.perf_counter() - t0
            with open_recording(path) as rec:
                it, rnd, mbs = _time(rec, order)
            print(f"{label:<24}{it:>12.0f}{rnd:>14.0f}{mbs:>12.0f}{t_write:>10.2f}")
            synthetic.append([label, round(it), round(rnd), round(mbs), round(t_write, 2)])
    results.table(
        "formats",
        f"Decode speed per format ({n} frames of {w}x{h} px, written by write_recording)",
        ["format", "iter frames/s", "random frames/s", "iter MB/s", "write s"],
        synthetic,
        notes=["iter: best of 3 sequential passes after a warm-up; random: shuffled rec[i]"],
    )

    if REALDATA.is_dir():
        print("\nreal Phantom files (robotrack vs pims 'iter' fr/s where pims reads them)")
        try:
            import pims

            have_pims = True
        except ImportError:
            have_pims = False
            print("(pims not installed: pip install pims to compare)")
        for path in sorted(REALDATA.rglob("*.cine")):
            with open_recording(path) as rec:
                it, rnd, _ = _time(rec, np.arange(len(rec))[::-1])
                line = f"{path.name:<24}{it:>12.0f}{rnd:>14.0f}"
                real.append([path.name, round(it), round(rnd), ""])
            if have_pims:
                import pims

                try:
                    seq = pims.Cine(str(path))
                    t_pims, _ = _best_pass(lambda seq=seq: (seq[i] for i in range(len(seq))))
                    line += f"   pims {len(seq) / t_pims:>8.0f}"
                    real[-1][-1] = round(len(seq) / t_pims)
                    seq.close()
                except Exception as exc:  # pims cannot read some files (packed_10)
                    line += f"   pims fails: {type(exc).__name__}"
                    real[-1][-1] = f"fails: {type(exc).__name__}"
            print(line)
        results.table(
            "real_cine",
            "Real Phantom files: robotrack against pims",
            ["file", "iter frames/s", "random frames/s", "pims iter frames/s"],
            real,
        )
    results.write(args.json)


if __name__ == "__main__":
    main()
