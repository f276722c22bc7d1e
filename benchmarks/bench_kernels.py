"""Speed of the compiled back-lit and report kernels (Cython), against the numba kernels
they replaced and against library calls, measured in one run.

Inputs are realistic: the silhouettes and darkness images the tracker hands to the
centerline kernels on rendered robot frames at 8, 12 and 20 px/mm (captured while
``robotrack.backlit.tracking.track`` runs), darkness and flicker gain of a 1024x512 frame
(whole and a 300x200 crop, the tracker's region of interest), the head/tail match of two
50-point centerlines and ``format_rows`` of a 2000x5 table (a frame's grains).

The numba kernels are imported from copies of the former modules given on the command
line (``--numba-backlit``, ``--numba-report``: e.g. ``git show
<commit>:src/robotrack/backlit/_kernels.py > /tmp/old_backlit_kernels.py``); without them
only the Cython timings are printed. Where both run, their outputs are checked to be equal.
The library rows time scikit-image's thinning (``skeletonize``, ``thin``) and SciPy's
``csgraph.dijkstra`` (two sweeps, graph built per frame) on the same silhouettes, and say
whether their result is the kernel's.

Each timing is the best of ``--repeat`` rounds (the machine is shared), per call in
microseconds; ratio = Cython time / other time (below 1: Cython faster).

Usage::

    python benchmarks/bench_kernels.py --numba-backlit /tmp/old_backlit_kernels.py \\
        --numba-report /tmp/old_report_kernels.py --json /tmp/bench_kernels.json
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _results import Results, stamped
from robotrack.backlit import _kernels as K
from robotrack.report import _kernels as R


def _load(path: str | None, name: str):
    """The module at ``path`` (a numba kernel file), or None when not given or absent."""
    if not path or not Path(path).is_file():
        return None
    # numba's on-disk cache of these copies: its own folder (the cache records the module
    # name a kernel was compiled under); set before numba is first imported
    os.environ.setdefault(
        "NUMBA_CACHE_DIR", str(Path(tempfile.gettempdir()) / "robotrack_bench_numba_cache")
    )
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # (numba's cache needs the module importable by name)
    spec.loader.exec_module(mod)
    return mod


def _per_call_us(fn, calls, repeat: int) -> float:
    """Best over ``repeat`` rounds of the mean time of one call, microseconds; ``calls``:
    the argument tuples of one round."""
    best = math.inf
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        for args in calls:
            fn(*args)
        best = min(best, (time.perf_counter() - t0) / len(calls))
    return best * 1e6


def _equal(a, b) -> bool:
    if isinstance(a, tuple):
        return all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    return a == b or (a != a and b != b)


def capture(px_per_mm: float, n_frames: int) -> dict[str, list[tuple]]:
    """The arguments of the centerline kernels while tracking a rendered robot."""
    from robotrack.backlit import skeleton as sk
    from robotrack.backlit import tracking as tr
    from robotrack.synth import render_robot

    calls: dict[str, list[tuple]] = {"_mask_path_nb": [], "_centerline_nb": []}
    orig = {name: getattr(sk, name) for name in calls}

    def recorder(name):
        def f(*args):
            calls[name].append(args)
            return orig[name](*args)

        return f

    k = px_per_mm
    res = render_robot(n_frames=n_frames, fps=100.0, px_per_mm=k, width=int(64 * k),
                       height=int(30 * k), f_hz=6.0, amplitude_mm=4.0, noise=3.0, seed=3)  # fmt: skip
    frames = np.stack(list(res.frames()))
    for name in calls:
        setattr(sk, name, recorder(name))
    try:
        tr.track(frames, px_per_mm=k)
    finally:
        for name, fn in orig.items():
            setattr(sk, name, fn)
    return calls


def _csgraph_path(skel: np.ndarray) -> np.ndarray:
    """The longest path by SciPy: the skeleton's 8-neighbour graph (steps 1 and sqrt 2),
    two ``dijkstra`` sweeps, the path from the predecessors."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    rr, cc = np.nonzero(skel)
    n = rr.size
    index = np.full((skel.shape[0] + 2, skel.shape[1] + 2), -1)
    index[rr + 1, cc + 1] = np.arange(n)
    src, dst, wts = [], [], []
    for dr, dc in ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)):
        nb = index[rr + 1 + dr, cc + 1 + dc]
        ok = nb >= 0
        src.append(np.nonzero(ok)[0])
        dst.append(nb[ok])
        wts.append(np.full(int(ok.sum()), math.hypot(dr, dc)))
    g = csr_matrix((np.concatenate(wts), (np.concatenate(src), np.concatenate(dst))), (n, n))
    d0 = dijkstra(g, indices=0)
    a = int(np.argmax(np.where(np.isfinite(d0), d0, -1.0)))
    da, pred = dijkstra(g, indices=a, return_predecessors=True)
    b = int(np.argmax(np.where(np.isfinite(da), da, -1.0)))
    path = [b]
    while path[-1] != a and pred[path[-1]] >= 0:
        path.append(int(pred[path[-1]]))
    path = np.array(path[::-1])
    return np.column_stack([rr[path], cc[path]])


def pipeline(old, n_frames: int, rounds: int) -> dict[str, float] | None:
    """frames/s of ``track`` (one stream: background, frame pass) on a 1024x512 render at
    8 px/mm, with the Cython kernels and with the numba ones swapped in, alternating."""
    if old is None:
        return None
    from robotrack.backlit import background as bgm
    from robotrack.backlit import skeleton as sk
    from robotrack.backlit import tracking as tr
    from robotrack.synth import render_robot

    res = render_robot(n_frames=n_frames, fps=100.0, px_per_mm=8.0, width=1024, height=512,
                       f_hz=10.0, amplitude_mm=3.0, speed_mm_s=4.0, noise=3.0, seed=7,
                       motion_blur=False)  # fmt: skip
    frames = np.stack(list(res.frames()))
    names = {sk: ("_mask_path_nb", "_centerline_nb", "_resample_nb", "_longest_path_nb"),
             bgm: ("_darkness_nb", "_gain_nb"), tr: ("_mean_distances",)}  # fmt: skip
    new = {(m, n): getattr(m, n) for m, ns in names.items() for n in ns}
    best = {"cython": math.inf, "numba": math.inf}
    out = {}
    for _ in range(max(1, rounds)):
        for which in ("numba", "cython"):
            for (m, n), fn in new.items():
                setattr(m, n, fn if which == "cython" else getattr(old, n))
            t0 = time.perf_counter()
            r = tr.track(frames, px_per_mm=8.0)
            best[which] = min(best[which], time.perf_counter() - t0)
            out[which] = r.points_px
    for (m, n), fn in new.items():
        setattr(m, n, fn)
    assert np.array_equal(out["cython"], out["numba"], equal_nan=True)
    fps = {k: n_frames / t for k, t in best.items()}
    print(f"  track(), {n_frames} frames 1024x512, one stream (best of {rounds}): Cython "
          f"{fps['cython']:.0f} frames/s, numba {fps['numba']:.0f} frames/s, ratio "
          f"{fps['cython'] / fps['numba']:.3f} (frames/s; same centerlines)")  # fmt: skip
    return {"cython_frames_s": fps["cython"], "numba_frames_s": fps["numba"],
            "ratio_frames_s": fps["cython"] / fps["numba"], "frames": n_frames}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--numba-backlit", default="/tmp/old_backlit_kernels.py",
                    help="copy of the former numba robotrack/backlit/_kernels.py")  # fmt: skip
    ap.add_argument("--numba-report", default="/tmp/old_report_kernels.py",
                    help="copy of the former numba robotrack/report/_kernels.py")  # fmt: skip
    ap.add_argument("--frames", type=int, default=30, help="rendered frames per scale")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--pipeline-frames", type=int, default=300,
                    help="frames of the whole-tracker comparison (0: skip)")  # fmt: skip
    args = ap.parse_args()
    meta = Results("bench_kernels", mode="numba compared" if Path(args.numba_backlit).is_file()
                   else "Cython alone")  # fmt: skip
    old = _load(args.numba_backlit, "_bench_old_backlit_kernels")
    old_r = _load(args.numba_report, "_bench_old_report_kernels")
    rng = np.random.default_rng(0)
    results: dict[str, dict] = {}

    def row(name, new_fn, calls, other_fn=None, other="numba", check=True):
        new_out = [new_fn(*a) for a in calls[:3]]  # (also numba's first calls: cache load)
        entry = {"cython_us": _per_call_us(new_fn, calls, args.repeat)}
        if other_fn is not None:
            other_out = [other_fn(*a) for a in calls[:3]]
            if check:
                assert all(_equal(x, y) for x, y in zip(new_out, other_out)), name
            entry[f"{other}_us"] = _per_call_us(other_fn, calls, args.repeat)
            entry[f"ratio_to_{other}"] = entry["cython_us"] / entry[f"{other}_us"]
        results[name] = entry
        extra = (f" | {other} {entry[f'{other}_us']:9.1f} us | ratio {entry[f'ratio_to_{other}']:.2f}"
                 if other_fn is not None else "")  # fmt: skip
        print(f"  {name:44s} | Cython {entry['cython_us']:9.1f} us{extra}")

    print(f"kernels (best of {args.repeat}; ratio = Cython / other; numba: "
          f"{'loaded' if old else 'not given'})")  # fmt: skip
    for k in (8.0, 12.0, 20.0):
        calls = capture(k, args.frames)
        mp, cl = calls["_mask_path_nb"], calls["_centerline_nb"]
        tag = f"{k:g} px/mm, {len(cl)} frames"
        row(f"_mask_path_nb ({tag})", K._mask_path_nb, mp, old and old._mask_path_nb)
        row(f"_centerline_nb ({tag})", K._centerline_nb, cl, old and old._centerline_nb)
        pads = [(np.pad(np.ascontiguousarray(m[0], bool), 1).astype(np.uint8),) for m in mp]
        skels = [(K._skeletonize_nb(p[0]),) for p in pads]
        row(f"  thinning: _skeletonize_nb ({k:g} px/mm)", K._skeletonize_nb, pads,
            old and old._skeletonize_nb)  # fmt: skip
        row(f"  longest path: _longest_path_nb ({k:g} px/mm)", K._longest_path_nb, skels,
            old and old._longest_path_nb)  # fmt: skip
        # libraries on the same silhouettes: time, and is the result the kernel's?
        from skimage.morphology import skeletonize, thin

        for lib_name, lib in (("skimage skeletonize", skeletonize), ("skimage thin", thin)):

            def lib_fn(p, lib=lib):  # the library's thinning, then the corner clean-up
                return K._thin_corners_nb(lib(p.astype(bool)).astype(np.uint8)).astype(bool)

            same = sum(np.array_equal(lib_fn(p[0]), s[0]) for p, s in zip(pads, skels))
            row(f"  thinning vs {lib_name} ({k:g} px/mm)", K._skeletonize_nb, pads,
                lib_fn, other=lib_name.replace(" ", "_"), check=False)  # fmt: skip
            results[f"  thinning vs {lib_name} ({k:g} px/mm)"]["identical_frames"] = [
                same, len(pads)]  # fmt: skip
            print(f"      {lib_name} (+ corner clean-up) = kernel on {same} of {len(pads)}")
        same = sum(np.array_equal(_csgraph_path(s[0]), K._longest_path_nb(s[0])) for s in skels)
        row(f"  longest path vs scipy csgraph ({k:g} px/mm)", K._longest_path_nb, skels,
            _csgraph_path, other="csgraph", check=False)  # fmt: skip
        results[f"  longest path vs scipy csgraph ({k:g} px/mm)"]["identical_frames"] = [
            same, len(skels)]  # fmt: skip
        print(f"      csgraph path = kernel on {same} of {len(skels)}")

    frame = rng.integers(40, 220, (512, 1024)).astype(np.uint8)
    bg = rng.uniform(150, 230, (512, 1024)).astype(np.float32)
    inv = (1.0 / bg).astype(np.float32)
    scale = np.float32(1 / 1.01)
    crop = (slice(150, 350), slice(400, 700))
    row("_darkness_nb (1024x512 uint8)", K._darkness_nb, [(frame, inv, scale)] * 20,
        old and old._darkness_nb)  # fmt: skip
    row("_darkness_nb (300x200 crop)", K._darkness_nb, [(frame[crop], inv[crop], scale)] * 50,
        old and old._darkness_nb)  # fmt: skip
    f16 = (frame.astype(np.uint16) * 16)[crop]
    row("_darkness_nb (300x200 crop, uint16)", K._darkness_nb, [(f16, inv[crop], scale)] * 50,
        old and old._darkness_nb)  # fmt: skip
    row("_gain_nb (1024x512, step 16)", K._gain_nb, [(frame, bg, 16)] * 50,
        old and old._gain_nb)  # fmt: skip
    a, b = rng.normal(0, 50, (50, 2)), rng.normal(0, 50, (50, 2))
    row("_mean_distances (50 points)", K._mean_distances, [(a, b)] * 200,
        old and old._mean_distances)  # fmt: skip
    vals = np.column_stack([rng.uniform(0, 100, (2000, 4)), rng.integers(0, 99, 2000)])
    places = np.array([6, 6, 6, 6, -1], np.int64)
    for fw in (False, True):
        row(f"_format_rows_nb (2000x5, fixed_width={fw})", R._format_rows_nb,
            [(vals, places, fw)] * 10, old_r and old_r._format_rows_nb)  # fmt: skip
    track_row = pipeline(old, args.pipeline_frames, args.repeat) if args.pipeline_frames else None
    load = os.getloadavg()
    print(f"cores available: {len(os.sched_getaffinity(0))}; load average at the end: "
          f"{load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(stamped(meta,
            {"kernels": results, "track": track_row, "repeat": args.repeat, "frames_per_scale": args.frames,
             "numba": bool(old), "load_average": load}), indent=1))  # fmt: skip
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
