"""Benchmark of grain detection: accuracy, peer (trackpy.locate) and speed, in one run.

Prints these tables:

1. accuracy on renders with touching polydisperse grains, striations and noise at phi from
   0.2 to 0.62 (count error, area-fraction error, phi/phi_o error against a settled
   reference render), against the bounds of issue 4;
2. peer: robotrack against ``trackpy.locate`` on the same renders, counts and frames/s side
   by side (trackpy gets the best of several feature diameters, chosen with the truth; its
   default engine, numba's, as installed here);
3. accuracy against px/mm (8, 10, 12, 20) on our renderer and on the cross-check
   engineer's independent renderer (``benchmarks/xcheck/render.py``: textured beads with
   bright rims and dim edges, angled striations; imported, not edited);
4. the real laser-sheet slice (``../shared/realdata/hydrogel_lasersheet_orbeez``, beads about
   25 px across, taken as 12 px/mm): detections against the ~110-120 beads visible by eye;
   and the upstream figures of the same beads drawn larger (a full slice with MATLAB's
   detections, five slices of a 3-D scan with its bead centres), as they are and reduced;
5. robustness: count and area-fraction errors on the cross-check renderer's beds under
   changes the renders do not have (noise, defocus blur, contrast, offset, illumination,
   bit depth, polarity, JPEG compression, photon noise), on a third, plain renderer of discs
   of uneven brightness, and on trackpy's own feature drawing;
6. speed of ``segment_grains`` on 1024 x 512 frames with about 2000 grains: one thread, a
   pool of two threads (what ``robotrack grains -j 2`` runs), two processes, against
   ``trackpy.locate`` (numba and python engines) on the same frames; first in a fresh
   process with glibc's default allocator, then with freed buffers kept for reuse as the
   CLI sets it;
7. the whole stage (``measure_grains`` and its ``save``) with one thread and with two worker threads.

Run: ``.venv/bin/python benchmarks/bench_grains.py [SECTION ...] [--json PATH]`` (needs the
``bench`` extra for trackpy; sections: accuracy, ours, xcheck, real, robust, speed, stage;
default all). The tables are also written as JSON (default
``docs/validation/bench_grains.json``, read by the docs' validation page).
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
    if have_tp:  # (trackpy's numba engine compiles on its first call: not timed)
        _trackpy_count(ref_frames[0][0], 11)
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


def _xcheck():
    """The cross-check engineer's independent renderer (benchmarks/xcheck/render.py), used
    as it is (not edited here)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from xcheck import render as xr

    return xr


def _ours_case(phi, ppm, seed, n_frames=2):
    w, h = min(1024, int(66.7 * ppm)), min(512, int(40 * ppm))
    res = render_grains(n_frames=n_frames, phi=phi, px_per_mm=ppm, width=w, height=h,
                        seed=seed, robot=False, burrow=False)  # fmt: skip
    box = (1.0, 1.0, w / ppm - 1.0, h / ppm - 1.0)
    tr = [truth_in_box(res.truth["frames"][i], box, px_per_mm=ppm, shape=(h, w))
          for i in range(n_frames)]  # fmt: skip
    truth = [(t["n_grains"], t["medium_area_mm2"], t["area_fraction"]) for t in tr]
    return list(res.array()), truth, box


def _xcheck_case(phi, ppm, seed, n_frames=3):
    xr = _xcheck()
    case = xr.GrainCase(f"b{phi}_{ppm}", phi=phi, px_per_mm=ppm, seed=seed,
                        width=int(51.2 * ppm), height=int(38.4 * ppm), n_frames=n_frames)  # fmt: skip
    frames, discs = xr.render_grains(case)
    w_mm, h_mm = case.width / ppm, case.height / ppm
    box = (1.0, 1.0, w_mm - 1.0, h_mm - 1.0)  # as bench_crosscheck.py: frame inset by 1 mm
    area = (box[2] - box[0]) * (box[3] - box[1])
    tr = [xr.grain_truth(d, w_mm, h_mm, roi=box) for d in discs]
    return frames, [(t["n_grains"], area, t["area_fraction"]) for t in tr], box


def _measure_frames(frames, ppm, box, invert=False):
    b = G.Box.from_corners(*box)
    out = []
    for f in frames:
        seg = G.segment_grains(f, px_per_mm=ppm, min_radius_mm=RMIN, max_radius_mm=RMAX,
                               invert=invert)  # fmt: skip
        out.append((G.box_measure(seg, b.pixel_mask(f.shape, ppm), b, px_per_mm=ppm), seg))
    return out


def renderer_sweep(name: str, make, scales, phis=(0.2, 0.4, 0.6)) -> None:
    """Count, area-fraction and phi/phi_o errors against px/mm on one renderer; the
    reference is a separate phi = 0.6 render at the same scale."""
    print(f"\n## Accuracy on the {name} renderer: count / area fraction / phi/phi_o against "
          "px/mm (box = frame inset by 1 mm; reference: a separate phi=0.6 render)")  # fmt: skip
    print("| px/mm | phi | median r px | warned | n true | n found | count err % | af true | "
          "af found | af err | phi/phi_o true | found | ratio err % | bounds |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for ppm in scales:
        rf, rt, rbox = make(0.6, ppm, 900 + ppm)
        rm = _measure_frames(rf, ppm, rbox)
        d_ref_det = G.reference_density([m for m, _ in rm])[0]
        d_ref_true = sum(t[0] for t in rt) / sum(t[1] for t in rt)
        for phi in phis:
            frames, truth, box = make(phi, ppm, int(100 + 10 * phi + ppm))
            ms = _measure_frames(frames, ppm, box)
            nt = sum(t[0] for t in truth)
            nd = sum(m["n_grains"] for m, _ in ms)
            at = sum(t[1] for t in truth)
            ad = sum(m["medium_area_mm2"] for m, _ in ms)
            af_t = np.mean([t[2] for t in truth])
            af_d = np.mean([m["area_fraction"] for m, _ in ms])
            aerr = max(abs(m["area_fraction"] - t[2]) for (m, _), t in zip(ms, truth))
            rt_ = (nt / at) / d_ref_true
            rd = (nd / ad) / d_ref_det
            cerr, rerr = (nd - nt) / nt, rd / rt_ - 1
            ok = abs(cerr) <= COUNT_BOUND and aerr <= AF_BOUND and abs(rerr) <= RATIO_BOUND
            rmed = float(np.median(np.concatenate([s.grains["r_px"].to_numpy() for _, s in ms])))
            warned = "yes" if rmed < G.MIN_RESOLVED_RADIUS_PX else "no"
            print(f"| {ppm:g} | {phi} | {rmed:.1f} | {warned} | {nt} | {nd} | {100 * cerr:+.1f} | "
                  f"{af_t:.3f} | {af_d:.3f} | {aerr:.3f} | {rt_:.3f} | {rd:.3f} | "
                  f"{100 * rerr:+.1f} | {'ok' if ok else 'FAIL'} |", flush=True)  # fmt: skip


def real_slice() -> None:
    """Detections on the real slice (no ground truth: about 110-120 beads by eye)."""
    from pathlib import Path

    path = (Path(__file__).resolve().parents[1] / ".." / "shared" / "realdata"
            / "hydrogel_lasersheet_orbeez" / "raw" / "orbeez_slice.tif")  # fmt: skip
    if not path.exists():
        print(f"\n(real slice not found at {path})")
        return
    import tifffile

    img = tifffile.imread(path)
    seg = G.segment_grains(img, px_per_mm=12.0, min_radius_mm=RMIN, max_radius_mm=RMAX)
    print(f"\n## Real slice (orbeez_slice.tif, {img.shape[1]}x{img.shape[0]} px at 12 px/mm): "
          f"{len(seg.grains)} detections (about 110-120 beads visible by eye), median r "
          f"{seg.grains['r_px'].median():.1f} px, grain area fraction {seg.grain_mask.mean():.3f}")  # fmt: skip
    upstream_figures(path.parents[1] / "annotated_figures")


def upstream_figures(folder) -> None:
    """The upstream figures of the same beads drawn larger (see ``upstream_figures.py``):
    MATLAB's marked beads found once, and the 3-D scan's bead centres inside exactly one
    grain, on the frames as they are and reduced (``reduction``)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import upstream_figures as up

    if not (folder / "matlab_detect_500.png").exists():
        print(f"\n(upstream figures not found in {folder})")
        return
    img, dots = up.matlab_slice(folder)
    print(f"\n## Real slice drawn large (matlab_detect_500.png, {img.shape[1]}x{img.shape[0]} "
          f"px, beads ~70 px across, taken as {up.MATLAB_PX_PER_MM:g} px/mm; auto reduction "
          f"{G.reduction_factor(up.MATLAB_PX_PER_MM, RMAX)}x): MATLAB's {len(dots)} marked beads")  # fmt: skip
    print("| reduction | detections | marked beads in 0 / 1 / 2 / 3+ grains | found once |")
    print("|---|---|---|---|")
    for red in (1, 2, 3, 4):
        seg = G.segment_grains(img, px_per_mm=up.MATLAB_PX_PER_MM, min_radius_mm=RMIN,
                               max_radius_mm=RMAX, reduction=red)  # fmt: skip
        k = up.points_in_grains(dots, seg.grains).sum(axis=1)
        print(f"| {red} | {len(seg.grains)} | {(k == 0).sum()} / {(k == 1).sum()} / "
              f"{(k == 2).sum()} / {(k >= 3).sum()} | {100 * (k == 1).mean():.0f} % |")  # fmt: skip
    print(f"\n## 3-D scan slices ({', '.join(up.SCAN_SLICES)}; beads ~45 px across, taken as "
          f"{up.SCAN_PX_PER_MM:g} px/mm; auto reduction "
          f"{G.reduction_factor(up.SCAN_PX_PER_MM, RMAX)}x): the scan's bead centres")  # fmt: skip
    print("| reduction | detections per slice | centres | inside exactly one grain | grains "
          "holding two or more |")  # fmt: skip
    print("|---|---|---|---|---|")
    for red in (1, "auto"):
        c = up.scan_centres(folder, min_radius_mm=RMIN, max_radius_mm=RMAX, reduction=red)
        n, once = c["centres"], c["once"]
        print(f"| {red} | {' / '.join(map(str, c['counts']))} | {n} | {once} "
              f"({100 * once / n:.0f} %) | {c['double']} |")  # fmt: skip


_SPEED_FRAMES = None


def _init_worker(frames, reuse=True):
    global _SPEED_FRAMES
    import cv2

    from robotrack.grains._parallel import _reuse_freed_memory

    if reuse:
        _reuse_freed_memory()
    cv2.setNumThreads(1)
    _SPEED_FRAMES = frames


def _work_cpu(n):
    """Wall and CPU seconds per frame of ``n`` frames in this (worker) process, after one
    untimed frame."""
    _seg10(_SPEED_FRAMES[0])
    t = time.perf_counter()
    c = time.process_time()
    for i in range(n):
        _seg10(_SPEED_FRAMES[i % len(_SPEED_FRAMES)])
    return (time.perf_counter() - t) / n, (time.process_time() - c) / n


def _seg10(f, method="seeded"):
    return G.segment_grains(f, px_per_mm=10.0, min_radius_mm=RMIN, max_radius_mm=RMAX,
                            method=method)  # fmt: skip


def _work(i):
    f = _SPEED_FRAMES[i % len(_SPEED_FRAMES)]
    t = time.process_time()
    _seg10(f)
    return time.process_time() - t


def _trackpy_ms(frames, engine="auto"):
    """trackpy.locate's wall and CPU ms per frame (diameter 11 px, 1 OpenCV thread;
    ``engine="auto"`` is trackpy's numba engine when numba is installed, as it is here)."""
    try:
        import trackpy as tp
    except ImportError:
        return float("nan"), float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tp.locate(frames[0], 11, engine=engine)
        t = time.perf_counter()
        c = time.process_time()
        for i in range(4):
            tp.locate(frames[i], 11, engine=engine)
    return 1000 * (time.perf_counter() - t) / 4, 1000 * (time.process_time() - c) / 4


def speed() -> None:
    """segment_grains alone on 1024x512 frames: one thread in a fresh process with glibc's
    default allocator; then, with the freed buffers kept for reuse as the CLI does
    (:func:`robotrack.grains._parallel._reuse_freed_memory`), one thread, a pool of two
    threads (as ``robotrack grains -j 2``), two spawned processes; trackpy.locate with its
    numba and its python engine on the same frames, in this process."""
    import cv2

    from robotrack.grains._parallel import _reuse_freed_memory, _segmented

    res = render_grains(n_frames=4, phi=0.6, px_per_mm=10.0, width=1024, height=512, seed=9)
    frames = res.array()
    n_true = res.truth["frames"][0]["n_grains"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cv2.setNumThreads(1)
    print(f"\n## Speed: 1024x512 frames, {n_true} grains per frame (10 px/mm), "
          f"{os.cpu_count()} CPUs, load average {load:.1f} at the start")  # fmt: skip
    print("(wall: elapsed time; CPU: this process's CPU time per frame, what the frame costs "
          "on an idle core; on a loaded machine wall >> CPU. frames/s on idle cores = cores / "
          "CPU time per frame; vs trackpy = trackpy's CPU ms per frame / this row's; goals: 50 "
          "frames/s on 2 cores, 5x trackpy)")  # fmt: skip
    print("| setting | wall ms/frame | wall frames/s | CPU ms/frame | frames/s on idle cores | "
          "vs trackpy (CPU; numba engine) | vs trackpy python engine | load average |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")

    def row(name, dt, dc, cores, tp_ms, tpp_ms):
        print(f"| {name} | {1000 * dt:.1f} | {1 / dt:.1f} | {1000 * dc:.1f} | "
              f"{cores / dc:.1f} ({cores} core{'s' if cores > 1 else ''}) | "
              f"{tp_ms / (1000 * dc):.1f}x | {tpp_ms / (1000 * dc):.1f}x | "
              f"{os.getloadavg()[0]:.1f} |", flush=True)  # fmt: skip

    def serial(n, method="seeded"):
        _seg10(frames[0], method)
        t = time.perf_counter()
        c = time.process_time()
        for i in range(n):
            _seg10(frames[i % 4], method)
        return (time.perf_counter() - t) / n, (time.process_time() - c) / n

    # (a fresh process with glibc's default allocator: this one has run the other sections,
    # whose large frees raised glibc's dynamic mmap threshold already)
    ctx = mp.get_context("spawn")  # fork after OpenCV has started threads can deadlock
    with ctx.Pool(1, initializer=_init_worker, initargs=(frames, False)) as pool:
        dt, dc = pool.apply(_work_cpu, (20,))
    _reuse_freed_memory()
    tp_wall, tp_cpu = _trackpy_ms(frames)
    tpp_wall, tpp_cpu = _trackpy_ms(frames, "python")
    row("seeded, 1 thread, fresh process, default allocator", dt, dc, 1, tp_cpu, tpp_cpu)
    dt, dc = serial(20)
    row("seeded, 1 thread", dt, dc, 1, tp_cpu, tpp_cpu)
    n = 40
    # (the stage's own frame pool: robotrack.grains._parallel._segmented with two threads)
    seg_kw = {"min_radius_mm": RMIN, "max_radius_mm": RMAX}
    for _ in _segmented(list(frames), 10.0, seg_kw, 2, None):
        pass
    t = time.perf_counter()
    c = time.process_time()
    for _ in _segmented([frames[i % 4] for i in range(n)], 10.0, seg_kw, 2, None):
        pass
    dt = (time.perf_counter() - t) / n
    dc = (time.process_time() - c) / n
    row("seeded, 2 threads (the CLI's -j 2 pool)", dt, dc, 2, tp_cpu, tpp_cpu)
    with ctx.Pool(2, initializer=_init_worker, initargs=(frames,)) as pool:
        pool.map(_work, range(4))
        t = time.perf_counter()
        cpu = pool.map(_work, range(n), chunksize=2)
        dt = (time.perf_counter() - t) / n
    row("seeded, 2 processes (start-up not counted)", dt, float(np.mean(cpu)), 2, tp_cpu,
        tpp_cpu)  # fmt: skip
    dt, dc = serial(4, "watershed")
    row("watershed, 1 thread", dt, dc, 1, tp_cpu, tpp_cpu)
    cv2.setNumThreads(-1)
    print(f"| trackpy.locate(diameter=11), numba engine | {tp_wall:.1f} | {1000 / tp_wall:.1f} | "
          f"{tp_cpu:.1f} | {1000 / tp_cpu:.1f} (1 core) | 1.0x | {tpp_cpu / tp_cpu:.1f}x | "
          f"{os.getloadavg()[0]:.1f} |")  # fmt: skip
    print(f"| trackpy.locate(diameter=11), python engine | {tpp_wall:.1f} | "
          f"{1000 / tpp_wall:.1f} | {tpp_cpu:.1f} | {1000 / tpp_cpu:.1f} (1 core) | "
          f"{tp_cpu / tpp_cpu:.1f}x | 1.0x | {os.getloadavg()[0]:.1f} |")  # fmt: skip


def stage_speed() -> None:
    """The whole stage (measure_grains and its save) over a recording, one thread and two worker threads
    (after a warm-up run: imports and compiled kernels loaded): a bed without the robot (the
    goal's frames) and one with the robot and its burrow in the sheet (the robot's own
    plane: its silhouette is searched for in every frame)."""
    import resource
    import tempfile

    from robotrack.grains import measure_grains

    def cpu():
        a = resource.getrusage(resource.RUSAGE_SELF)
        b = resource.getrusage(resource.RUSAGE_CHILDREN)
        return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime

    n_copies = 60  # (240 frames: a recording's steady rate; the start-up, ~0.15 s of polarity
    # check and output writing, is 9 % of an 80-frame run)
    print(f"\n## Whole stage (measure_grains + save, {4 * n_copies} frames of 1024x512, no figures; -j 1 "
          "and -j 2)")  # fmt: skip
    print("| frames | worker threads | wall frames/s | CPU ms/frame | frames/s on idle cores | "
          "load average |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for robot in (False, True):
        res = render_grains(n_frames=4, phi=0.6, px_per_mm=10.0, width=1024, height=512,
                            seed=9, robot=robot, burrow=robot)  # fmt: skip
        frames = np.concatenate([res.array()] * n_copies)
        with tempfile.TemporaryDirectory() as d:
            measure_grains(frames[:4], px_per_mm=10.0, fps=50.0, robot=robot).save(d, figures=False)
        what = "robot and burrow, searched" if robot else "bed only, no robot search"
        for w in (1, 2):
            with tempfile.TemporaryDirectory() as d:
                t, c = time.perf_counter(), cpu()
                g = measure_grains(frames, px_per_mm=10.0, fps=50.0, jobs=w, robot=robot)
                g.save(d, figures=False)
                dt, dc = time.perf_counter() - t, cpu() - c
            n = len(frames)
            print(f"| {what} | {w} | {n / dt:.1f} | {1000 * dc / n:.0f} | {w * n / dc:.1f} | "
                  f"{os.getloadavg()[0]:.1f} |", flush=True)  # fmt: skip


def _perturbations():
    """Image changes a recording may have that the renders do not (name, function of the
    frame and a generator, and whether the detector is told ``invert``)."""
    import cv2

    def noise(sigma):
        return lambda f, rng: np.clip(f + rng.normal(0, sigma, f.shape), 0, 255).astype(np.uint8)

    def shot(photons):
        def f(img, rng):
            counts = rng.poisson(img.astype(float) / 255.0 * photons)
            return np.clip(counts * (255.0 / photons), 0, 255).astype(np.uint8)

        return f

    def blur(sigma):
        return lambda f, rng: cv2.GaussianBlur(f, (0, 0), sigma)

    def ramp(f, rng):
        return np.clip(f * np.linspace(0.35, 1.0, f.shape[1])[None, :], 0, 255).astype(np.uint8)

    return [
        ("as rendered", lambda f, rng: f, False),
        ("noise +10 grey levels", noise(10.0), False),
        ("noise +15", noise(15.0), False),
        ("noise +25", noise(25.0), False),
        ("noise +35", noise(35.0), False),
        ("photon noise, 50 photons at full scale", shot(50.0), False),
        ("photon noise, 30 photons", shot(30.0), False),
        ("blur +1 px (Gaussian sigma)", blur(1.0), False),
        ("blur +1.5 px", blur(1.5), False),
        ("blur +2 px", blur(2.0), False),
        (
            "contrast x0.25",
            lambda f, rng: np.clip(20 + (f - 35.0) * 0.25, 0, 255).astype(np.uint8),
            False,
        ),
        (
            "brightness +80",
            lambda f, rng: np.clip(f.astype(int) + 80, 0, 255).astype(np.uint8),
            False,
        ),
        ("illumination 0.35-1 across", ramp, False),
        ("16 bit (x257)", lambda f, rng: f.astype(np.uint16) * 257, False),
        ("float32 0-1", lambda f, rng: f.astype(np.float32) / 255.0, False),
        ("inverted (--invert)", lambda f, rng: 255 - f, True),
        (
            "JPEG quality 70",
            lambda f, rng: cv2.imdecode(
                cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 70])[1], 0
            ),
            False,
        ),
    ]


def _plain_discs(phi, ppm, seed, bright_min, width=600, height=400):
    """A third renderer, as plain as can be: non-overlapping discs (radius 0.3-1 mm, placed
    at random until the area fraction is reached), each of its own brightness (uniform from
    ``bright_min`` to 1), drawn anti-aliased at 4x and area-averaged, a faint glow, a
    Gaussian blur of 1 px and photon noise of 80 photons at full scale. Returns the frame
    and the discs (x, y, r mm)."""
    import cv2

    rng = np.random.default_rng(seed)
    w_mm, h_mm = width / ppm, height / ppm
    discs: list[tuple[float, float, float]] = []
    area = 0.0
    for _ in range(200_000):
        if area >= phi * w_mm * h_mm:
            break
        r, x, y = rng.uniform(0.3, 1.0), rng.uniform(-1, w_mm + 1), rng.uniform(-1, h_mm + 1)
        if discs:
            d = np.asarray(discs)
            if np.any(np.hypot(d[:, 0] - x, d[:, 1] - y) < d[:, 2] + r + 0.02):
                continue
        discs.append((x, y, r))
        area += np.pi * r * r
    img = np.full((4 * height, 4 * width), 0.08, np.float32)
    for x, y, r in discs:
        c = (round(x * ppm * 64), round(y * ppm * 64))
        cv2.circle(img, c, round(r * ppm * 64), float(rng.uniform(bright_min, 1.0)), -1,
                   lineType=cv2.LINE_AA, shift=4)  # fmt: skip
    img = cv2.GaussianBlur(cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA),
                           (0, 0), 1.0)  # fmt: skip
    img = rng.poisson(img * 80.0) / 80.0
    return np.clip(img * 220, 0, 255).astype(np.uint8), np.asarray(discs)


def robustness() -> None:
    """Count and area-fraction errors on the cross-check renderer's beds (12 px/mm) under
    changes of the image the renders do not have: noise, photon noise, defocus blur,
    contrast, offsets, illumination, bit depth, polarity, compression; count errors on plain
    discs of uneven brightness (:func:`_plain_discs`); and on trackpy's own feature drawing
    (``trackpy.artificial``: Gaussian spots and hat-edged discs), when trackpy is installed."""
    ppm = 12.0
    print("\n## Robustness: the cross-check renderer's beds at 12 px/mm (2 frames each, box = "
          "frame inset by 1 mm), changed as listed")  # fmt: skip
    print("| change | count err % (phi 0.4 / 0.6) | area-fraction err (phi 0.4 / 0.6) | "
          "edge sigma px | smoothing px | frames re-detected for blur |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    beds = [_xcheck_case(phi, ppm, seed, n_frames=2) for phi, seed in ((0.4, 31), (0.6, 32))]
    for name, change, invert in _perturbations():
        cells, afs, sig, smooth, adapted, total = [], [], [], [], 0, 0
        for k, (frames, truth, box) in enumerate(beds):
            rng = np.random.default_rng(100 + k)
            ms = _measure_frames([change(f, rng) for f in frames], ppm, box, invert=invert)
            nd = sum(m["n_grains"] for m, _ in ms)
            nt = sum(t[0] for t in truth)
            cells.append(f"{100 * (nd - nt) / nt:+.1f}")
            afs.append(
                f"{np.mean([m['area_fraction'] - t[2] for (m, _), t in zip(ms, truth)]):+.3f}"
            )
            sig += [seg.extra.get("edge_sigma_px", np.nan) for _, seg in ms]
            smooth += [seg.extra.get("smooth_px", np.nan) for _, seg in ms]
            adapted += sum(seg.extra.get("blur_scale", 1.0) > 1.0 for _, seg in ms)
            total += len(ms)
        print(f"| {name} | {' / '.join(cells)} | {' / '.join(afs)} | "
              f"{np.nanmedian(sig):.2f} | {np.nanmedian(smooth):.2f} | {adapted} of {total} |",
              flush=True)  # fmt: skip
    print(
        "\n## Robustness: plain discs of uneven brightness (a third renderer: radius 0.3-1 mm, "
        "600x400 px, blur 1 px, photon noise; 2 frames each, box = frame inset by 1 mm)"
    )
    print("| px/mm | bead brightness | count err % (phi 0.2 / 0.45 / 0.6) |")  # fmt: skip
    print("|---|---|---|")
    for ppm_d in (10.0, 16.0):
        for bright_min in (0.6, 0.3):
            cells = []
            for phi in (0.2, 0.45, 0.6):
                nd = nt = 0
                for seed in (1, 2):
                    img, d = _plain_discs(phi, ppm_d, seed, bright_min)
                    h, w = img.shape
                    box = (1.0, 1.0, w / ppm_d - 1.0, h / ppm_d - 1.0)
                    ((m, _),) = _measure_frames([img], ppm_d, box)
                    nd += m["n_grains"]
                    nt += int(((d[:, 0] >= box[0]) & (d[:, 0] < box[2]) & (d[:, 1] >= box[1])
                               & (d[:, 1] < box[3])).sum())  # fmt: skip
                cells.append(f"{100 * (nd - nt) / nt:+.1f}")
            print(f"| {ppm_d:g} | {bright_min:g}-1 of the brightest | {' / '.join(cells)} |",
                  flush=True)  # fmt: skip
    try:
        from trackpy import artificial
    except ImportError:
        print("\n(trackpy not installed: its feature drawing is not run)")
        return
    print("\n## Robustness: trackpy.artificial features (420 x 300 px, 10 px/mm, noise 0-20 "
          "grey levels, peaks 120-220; positions at least `sep` px apart)")  # fmt: skip
    print("| feature | size px | sep px | true | found | err % |")
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(3)
    shape = (300, 420)
    rows = [("gauss", 2, 6, {}), ("gauss", 3, 8, {}), ("gauss", 4, 10, {}),
            ("disc", 4, 8, {"disc_size": 0.7}), ("disc", 5, 10, {"disc_size": 0.6}),
            ("disc", 8, 16, {"disc_size": 0.7})]  # fmt: skip
    for feat, size, sep, kw in rows:
        pos = artificial.gen_nonoverlapping_locations(shape, 600, sep, margin=2 * size)
        img = rng.integers(0, 21, shape).astype(np.uint16)
        for p in pos:
            artificial.draw_feature(img, p, size, max_value=int(rng.uniform(120, 220)),
                                    feat_func=feat, **kw)  # fmt: skip
        img = img.clip(0, 255).astype(np.uint8)
        seg = G.segment_grains(img, px_per_mm=10.0, min_radius_mm=RMIN, max_radius_mm=RMAX)
        m = 8
        inn = ((pos[:, 1] > m) & (pos[:, 1] < shape[1] - m) & (pos[:, 0] > m)
               & (pos[:, 0] < shape[0] - m)).sum()  # fmt: skip
        g = seg.grains
        found = ((g.x_px > m) & (g.x_px < shape[1] - m) & (g.y_px > m)
                 & (g.y_px < shape[0] - m)).sum()  # fmt: skip
        print(f"| {feat} | {size} | {sep} | {inn} | {found} | {100 * (found - inn) / inn:+.1f} |")


SECTIONS = {
    "accuracy": accuracy_and_peer,
    "ours": lambda: renderer_sweep("robotrack (synth.grains)", _ours_case, (8, 10, 12, 20)),
    "xcheck": lambda: renderer_sweep(
        "cross-check (benchmarks/xcheck)", _xcheck_case, (8, 10, 12, 20)
    ),
    "real": real_slice,
    "robust": robustness,
    "speed": speed,
    "stage": stage_speed,
}


def main(argv: list[str] | None = None) -> None:
    """Run the sections named (e.g. ``speed stage``; default: all, in this order), print
    their tables and write them as JSON (``--json``)."""
    import argparse
    import sys

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _results import Results, add_json_option

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sections", nargs="*", metavar="SECTION", help=", ".join(SECTIONS))
    add_json_option(ap, "bench_grains")
    args = ap.parse_args(argv)
    unknown = [s for s in args.sections if s not in SECTIONS]
    if unknown:
        ap.error(f"unknown section(s) {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    sections = args.sections or list(SECTIONS)
    results = Results("bench_grains", mode=" ".join(sections))
    with results.capture():
        for name in sections:
            SECTIONS[name]()
    results.write(args.json)


if __name__ == "__main__":
    main()
