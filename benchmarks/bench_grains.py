"""Benchmark of grain detection: accuracy, peer (trackpy.locate) and speed, in one run.

Prints three tables:

1. accuracy on renders with touching polydisperse grains, striations and noise at phi from
   0.2 to 0.62 (count error, area-fraction error, phi/phi_o error against a settled
   reference render), against the bounds of issue 4;
2. peer: robotrack against ``trackpy.locate`` on the same renders, counts and frames/s side
   by side (trackpy gets the best of several feature diameters, chosen with the truth);
3. speed on 1024 x 512 frames with about 2000 grains, one process and two processes.

Run: ``.venv/bin/python benchmarks/bench_grains.py`` (needs the ``bench`` extra for trackpy).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import warnings

import numpy as np

from robotrack import grains as G
from robotrack import load_config
from robotrack.synth.grains import render_grains, truth_in_box

PPM = 12.0
W, H = 800, 480
PHIS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.62)
SEEDS = (1, 2)
COUNT_BOUND, AF_BOUND, RATIO_BOUND = 0.02, 0.02, 0.03
RMIN, RMAX = G.default_radii_mm(load_config())
INSET = 1.5  # mm, box inset from the frame edges


def _box():
    return (INSET, INSET, W / PPM - INSET, H / PPM - INSET)


def _render(phi, seed, **kw):
    opts = dict(n_frames=1, phi=phi, px_per_mm=PPM, width=W, height=H, seed=seed,
                robot=False, burrow=False)  # fmt: skip
    opts.update(kw)
    res = render_grains(**opts)
    return next(iter(res.frames())), res.truth["frames"][0]


def _robotrack(frame, method="seeded"):
    t = time.process_time()
    seg = G.segment_grains(
        frame, px_per_mm=PPM, min_radius_mm=RMIN, max_radius_mm=RMAX, method=method
    )
    dt = time.process_time() - t
    box = G.Box.from_corners(*_box())
    m = G.box_measure(seg, box.pixel_mask(frame.shape, PPM), box, px_per_mm=PPM)
    return m, dt


def _trackpy_count(frame, diameter):
    import trackpy as tp

    t = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = tp.locate(frame, diameter, invert=False)
    dt = time.process_time() - t
    x, y = f["x"].to_numpy() / PPM, f["y"].to_numpy() / PPM
    x0, y0, x1, y1 = _box()
    n = int(((x >= x0) & (x < x1) & (y >= y0) & (y < y1)).sum())
    return n, dt


def accuracy_and_peer() -> None:
    try:
        import trackpy as tp

        tp.quiet()
        have_tp = True
    except ImportError:
        have_tp = False
    ref_frames = [_render(0.6, 100 + s) for s in SEEDS]
    ref_true = [truth_in_box(t, _box(), px_per_mm=PPM, shape=(H, W)) for _, t in ref_frames]
    ref_det = [_robotrack(f)[0] for f, _ in ref_frames]
    d_ref_true = sum(r["n_grains"] for r in ref_true) / sum(r["medium_area_mm2"] for r in ref_true)
    d_ref_det = G.reference_density(ref_det)[0]

    print("\n## Accuracy (robotrack, seeded split; 800x480 px at 12 px/mm, 2 renders per phi)")
    print("| phi | n true | n found | count err % | af true | af found | af err | "
          "phi/phi_o true | phi/phi_o found | ratio err % | bounds |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    peer_rows = []
    all_ok = True
    for phi in PHIS:
        nt = nd = 0
        af_t, af_d, dts = [], [], []
        tp_counts: dict[int, int] = {}
        tp_dts = []
        area_t = area_d = 0.0
        for seed in SEEDS:
            frame, truth = _render(phi, seed)
            t = truth_in_box(truth, _box(), px_per_mm=PPM, shape=(H, W))
            m, dt = _robotrack(frame)
            nt += t["n_grains"]
            nd += m["n_grains"]
            area_t += t["medium_area_mm2"]
            area_d += m["medium_area_mm2"]
            af_t.append(t["area_fraction"])
            af_d.append(m["area_fraction"])
            dts.append(dt)
            if have_tp:
                for diam in (7, 9, 11, 13, 15, 17):
                    n, dtt = _trackpy_count(frame, diam)
                    tp_counts[diam] = tp_counts.get(diam, 0) + n
                    tp_dts.append(dtt)
        cerr = (nd - nt) / nt
        aerr = max(abs(a - b) for a, b in zip(af_d, af_t))
        rt = (nt / area_t) / d_ref_true
        rd = (nd / area_d) / d_ref_det
        rerr = rd / rt - 1
        ok = abs(cerr) <= COUNT_BOUND and aerr <= AF_BOUND and abs(rerr) <= RATIO_BOUND
        all_ok &= ok
        print(f"| {phi:.2f} | {nt} | {nd} | {100 * cerr:+.2f} | {np.mean(af_t):.4f} | "
              f"{np.mean(af_d):.4f} | {aerr:.4f} | {rt:.4f} | {rd:.4f} | {100 * rerr:+.2f} | "
              f"{'ok' if ok else 'FAIL'} |")  # fmt: skip
        if have_tp:
            best = min(tp_counts, key=lambda k: abs(tp_counts[k] - nt))
            peer_rows.append((phi, nt, nd, tp_counts[best], best, np.mean(dts), np.mean(tp_dts)))
    print(f"\nall within bounds (count {COUNT_BOUND:.0%}, area fraction {AF_BOUND}, "
          f"phi/phi_o {RATIO_BOUND:.0%}): {all_ok}")  # fmt: skip

    if not have_tp:
        print("\n(trackpy not installed: pip install trackpy for the peer table)")
        return
    print("\n## Peer: robotrack vs trackpy.locate (same renders; trackpy's diameter is the best "
          "of 7..17 px chosen with the truth)")  # fmt: skip
    print("| phi | n true | robotrack | err % | trackpy | err % | tp diameter px | "
          "robotrack frames/s (CPU) | trackpy frames/s (CPU) | speed ratio |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for phi, nt, nd, ntp, diam, dt, dtt in peer_rows:
        print(f"| {phi:.2f} | {nt} | {nd} | {100 * (nd - nt) / nt:+.2f} | {ntp} | "
              f"{100 * (ntp - nt) / nt:+.2f} | {diam} | {1 / dt:.1f} | {1 / dtt:.1f} | "
              f"{dtt / dt:.1f}x |")  # fmt: skip


def resolution_sweep() -> None:
    """Count and area-fraction errors at lower scales (smaller grains in pixels)."""
    print("\n## Resolution: count / area-fraction error against px/mm (phi 0.4 and 0.6, "
          "2 renders each, 800x480 px)")  # fmt: skip
    print("| px/mm | grain radius px | phi | n true | n found | count err % | af err |")
    print("|---|---|---|---|---|---|---|")
    for ppm in (8.0, 10.0, 12.0, 16.0):
        for phi in (0.4, 0.6):
            nt = nd = 0
            aerr = 0.0
            for seed in SEEDS:
                res = render_grains(n_frames=1, phi=phi, px_per_mm=ppm, width=W, height=H,
                                    seed=seed, robot=False, burrow=False)  # fmt: skip
                frame = next(iter(res.frames()))
                box = (INSET, INSET, W / ppm - INSET, H / ppm - INSET)
                t = truth_in_box(res.truth["frames"][0], box, px_per_mm=ppm, shape=(H, W))
                seg = G.segment_grains(frame, px_per_mm=ppm, min_radius_mm=RMIN,
                                       max_radius_mm=RMAX)  # fmt: skip
                b = G.Box.from_corners(*box)
                m = G.box_measure(seg, b.pixel_mask(frame.shape, ppm), b, px_per_mm=ppm)
                nt += t["n_grains"]
                nd += m["n_grains"]
                aerr = max(aerr, abs(m["area_fraction"] - t["area_fraction"]))
            print(f"| {ppm:g} | {0.15 * ppm:.1f}-{1.0 * ppm:.1f} | {phi} | {nt} | {nd} | "
                  f"{100 * (nd - nt) / nt:+.2f} | {aerr:.4f} |")  # fmt: skip


_SPEED_FRAMES = None


def _init_worker(frames):
    global _SPEED_FRAMES
    import cv2

    cv2.setNumThreads(1)
    _SPEED_FRAMES = frames


def _work(i):
    f = _SPEED_FRAMES[i % len(_SPEED_FRAMES)]
    t = time.process_time()
    G.segment_grains(f, px_per_mm=10.0, min_radius_mm=RMIN, max_radius_mm=RMAX)
    return time.process_time() - t


def speed() -> None:
    import cv2

    res = render_grains(n_frames=4, phi=0.6, px_per_mm=10.0, width=1024, height=512, seed=9)
    frames = res.array()
    n_true = res.truth["frames"][0]["n_grains"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\n## Speed: 1024x512 frames, {n_true} grains per frame (10 px/mm), "
          f"{os.cpu_count()} CPUs, load average {load:.1f} at the start")  # fmt: skip
    print("(wall: elapsed time; CPU: this process's CPU time, what the frame costs on an idle "
          "core; on a loaded machine wall >> CPU)")  # fmt: skip
    print("| setting | wall ms/frame | wall frames/s | CPU ms/frame | frames/s on idle cores |")
    print("|---|---|---|---|---|")
    for method in ("seeded", "watershed"):
        for threads in (1, 2):
            cv2.setNumThreads(threads)
            G.segment_grains(frames[0], px_per_mm=10.0, min_radius_mm=RMIN,
                             max_radius_mm=RMAX, method=method)  # fmt: skip
            n = 12 if method == "seeded" else 4
            t = time.perf_counter()
            c = time.process_time()
            for i in range(n):
                G.segment_grains(frames[i % 4], px_per_mm=10.0, min_radius_mm=RMIN,
                                 max_radius_mm=RMAX, method=method)  # fmt: skip
            dt = (time.perf_counter() - t) / n
            dc = (time.process_time() - c) / n
            print(f"| {method}, 1 process, OpenCV threads {threads} | {1000 * dt:.1f} | "
                  f"{1 / dt:.1f} | {1000 * dc:.1f} | {1 / dc:.1f} (1 core) |")  # fmt: skip
    cv2.setNumThreads(-1)
    n = 40
    ctx = mp.get_context("spawn")  # fork after OpenCV has started threads can deadlock
    with ctx.Pool(2, initializer=_init_worker, initargs=(frames,)) as pool:
        pool.map(_work, range(4))
        t = time.perf_counter()
        cpu = pool.map(_work, range(n), chunksize=2)
        dt = (time.perf_counter() - t) / n
    dc = float(np.mean(cpu))
    print(f"| seeded, 2 processes (1 thread each) | {1000 * dt:.1f} | {1 / dt:.1f} | "
          f"{1000 * dc:.1f} | {2 / dc:.1f} (2 cores) |")  # fmt: skip
    try:
        import trackpy as tp

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tp.locate(frames[0], 11)
            t = time.perf_counter()
            c = time.process_time()
            for i in range(4):
                tp.locate(frames[i], 11)
            dtt = (time.perf_counter() - t) / 4
            dct = (time.process_time() - c) / 4
        print(f"| trackpy.locate(diameter=11), 1 process | {1000 * dtt:.1f} | {1 / dtt:.1f} | "
              f"{1000 * dct:.1f} | {1 / dct:.1f} (1 core) |")  # fmt: skip
    except ImportError:
        pass


if __name__ == "__main__":
    accuracy_and_peer()
    resolution_sweep()
    speed()
