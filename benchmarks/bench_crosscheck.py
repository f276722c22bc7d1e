"""Independent accuracy cross-check of ``robotrack track`` and ``robotrack grains``.

Renders recordings with ``benchmarks/xcheck/render.py`` (a renderer written independently of
``robotrack.synth``: curvature-wave body, rounded-rectangle magnet, translucent rod, Gaussian PSF,
shot + read noise, vignetting, LED ripple, drift, dust, debris, lossy video), runs the CLI on
them and prints per-case truth / measured / error tables, each cell marked against the bounds of
issues #3 and #4.

Usage::

    .venv/bin/python benchmarks/bench_crosscheck.py [--robot] [--grains] [-j 2]
        [--work /tmp/xcheck_runs] [--md /tmp/xcheck_results.md] [--only NAME ...]
        [--json docs/validation/bench_crosscheck.json]

The tables are also written as JSON (``--json``; read by the docs' validation page).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent / "xcheck"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import render as xr

from _results import Results, add_json_option

REPO = Path(__file__).resolve().parents[1]
EXE = str(REPO / ".venv" / "bin" / "robotrack")

# bounds (issue #3, #4)
REL_BOUND = {"f_Hz": 0.02, "A_r_mm": 0.02, "v_phi_mm_s": 0.02, "U_r_mm_s": 0.02, "A_b_mm": 0.05}
U_ZERO_ABS_MM_S = 0.2
CL_RMS_BOUND_D = 0.1
COUNT_BOUND = 0.02
AREA_FRAC_BOUND = 0.02
PHI_RATIO_BOUND = 0.03
GRAIN_ROI_INSET_MM = 1.0
TIMEOUT_S = 150.0  # a CLI run taking longer is reported as hung
D_MM = 1.63

# name, f, A_r, U, heading, px/mm, fps, noise, ext, extra
ROBOT_CASES = [
    xr.RobotCase("r01_f1_U0", 1, 8.0, 0.0, 0, 6, 50, 2, ".avi", n_cycles=3,
                 wavenumber_per_L=0.6, rigid_share=0.3, seed=1),
    xr.RobotCase("r02_f2", 2, 6.0, 3.0, 30, 8, 50, 4, ".mp4", n_cycles=3,
                 wavenumber_per_L=0.6, rigid_share=0.3, seed=2),
    xr.RobotCase("r03_f5_tex", 5, 5.0, 10.0, 90, 10, 100, 3, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.7, rigid_share=0.2, bead_texture=True, seed=3),
    xr.RobotCase("r04_f6_faint", 6, 4.0, 15.0, 200, 8, 100, 6, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.8, rigid_share=0.15, body_transmission=0.8, seed=4),
    xr.RobotCase("r05_f8_s8", 8, 3.0, 20.0, 315, 12, 100, 8, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.9, rigid_share=0.1, seed=5),
    xr.RobotCase("r06_f10_tif", 10, 2.5, 25.0, 135, 6, 200, 5, ".tif", n_cycles=5,
                 wavenumber_per_L=0.9, rigid_share=0.1, seed=6),
    xr.RobotCase("r07_f12", 12, 2.0, 30.0, 180, 10, 200, 8, ".mp4", n_cycles=6,
                 wavenumber_per_L=1.0, rigid_share=0.05, seed=7),
    xr.RobotCase("r08_f15_avi", 15, 1.5, 35.0, 250, 12, 200, 4, ".avi", n_cycles=6,
                 wavenumber_per_L=1.1, rigid_share=0.05, seed=8),
    xr.RobotCase("r09_f20", 20, 1.0, 40.0, 10, 8, 200, 6, ".mp4", n_cycles=8,
                 wavenumber_per_L=1.2, rigid_share=0.0, seed=9),
    xr.RobotCase("r10_f4_U0", 4, 7.0, 0.0, 60, 12, 50, 8, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.6, rigid_share=0.3, seed=10),
    xr.RobotCase("r11_f3_debris", 3, 5.0, 6.0, 290, 9, 60, 3, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.7, rigid_share=0.2, n_debris=8, n_dust=120, seed=11),
    xr.RobotCase("r12_f16_faint_tex", 16, 1.2, 20.0, 160, 7, 160, 7, ".mp4", n_cycles=8,
                 wavenumber_per_L=1.1, rigid_share=0.05, body_transmission=0.8,
                 bead_texture=True, seed=12),
]  # fmt: skip

# one factor changed at a time from a failing case, to tell the causes apart
DIAG_CASES = [
    xr.RobotCase("d10_U0_s2", 4, 7.0, 0.0, 60, 12, 50, 2, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.6, rigid_share=0.3, seed=10),
    xr.RobotCase("d10_U5_s8", 4, 7.0, 5.0, 60, 12, 50, 8, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.6, rigid_share=0.3, seed=10),
    xr.RobotCase("d10_U0_s8_tif", 4, 7.0, 0.0, 60, 12, 50, 8, ".tif", n_cycles=4,
                 wavenumber_per_L=0.6, rigid_share=0.3, seed=10),
    xr.RobotCase("d04_tau07", 6, 4.0, 15.0, 200, 8, 100, 6, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.8, rigid_share=0.15, body_transmission=0.7, seed=4),
    xr.RobotCase("d04_tau08_s2", 6, 4.0, 15.0, 200, 8, 100, 2, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.8, rigid_share=0.15, body_transmission=0.8, seed=4),
    xr.RobotCase("d04_tau06_s8", 6, 4.0, 15.0, 200, 8, 100, 8, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.8, rigid_share=0.15, body_transmission=0.6, seed=4),
    xr.RobotCase("d09_vig05", 20, 1.0, 40.0, 10, 8, 200, 6, ".mp4", n_cycles=8,
                 wavenumber_per_L=1.2, rigid_share=0.0, vignette=0.5, seed=9),
    xr.RobotCase("d09_vig0", 20, 1.0, 40.0, 10, 8, 200, 6, ".mp4", n_cycles=8,
                 wavenumber_per_L=1.2, rigid_share=0.0, vignette=0.0, seed=9),
    xr.RobotCase("d07_s2", 12, 2.0, 30.0, 180, 10, 200, 2, ".mp4", n_cycles=6,
                 wavenumber_per_L=1.0, rigid_share=0.05, seed=7),
    xr.RobotCase("d01_rigid", 1, 6.0, 0.0, 120, 8, 50, 3, ".avi", n_cycles=3,
                 wavenumber_per_L=0.5, rigid_share=0.7, seed=13),
    xr.RobotCase("d07_s2_noblur", 12, 2.0, 30.0, 180, 10, 200, 2, ".tif", n_cycles=6,
                 wavenumber_per_L=1.0, rigid_share=0.05, exposure_s=0.0, seed=7),
    xr.RobotCase("d07_s2_noblur_k20", 12, 2.0, 30.0, 180, 20, 200, 2, ".tif", n_cycles=6,
                 wavenumber_per_L=1.0, rigid_share=0.05, exposure_s=0.0, seed=7),
    xr.RobotCase("d04_tau075_s2", 6, 4.0, 15.0, 200, 8, 100, 2, ".mp4", n_cycles=4,
                 wavenumber_per_L=0.8, rigid_share=0.15, body_transmission=0.75, seed=4),
    xr.RobotCase("d07_s2_curvedtip", 12, 2.0, 30.0, 180, 10, 200, 2, ".mp4", n_cycles=6,
                 wavenumber_per_L=1.0, rigid_share=0.05, free_tail=False, seed=7),
    xr.RobotCase("d12_curvedtip", 16, 1.2, 20.0, 160, 7, 160, 7, ".mp4", n_cycles=8,
                 wavenumber_per_L=1.1, rigid_share=0.05, body_transmission=0.8,
                 bead_texture=True, free_tail=False, seed=12),
    xr.RobotCase("d_turn20", 6, 4.0, 20.0, 45, 8, 100, 4, ".mp4", n_cycles=6,
                 wavenumber_per_L=0.8, rigid_share=0.15, turn_deg_s=20.0, seed=21),
    xr.RobotCase("d_turn40", 5, 5.0, 15.0, 250, 10, 100, 4, ".mp4", n_cycles=5,
                 wavenumber_per_L=0.7, rigid_share=0.2, turn_deg_s=-40.0, seed=22),
    xr.RobotCase("d04_tau08_s2_k12", 6, 4.0, 15.0, 200, 12, 100, 2, ".tif", n_cycles=4,
                 wavenumber_per_L=0.8, rigid_share=0.15, body_transmission=0.8, seed=4),
]  # fmt: skip

GRAIN_CASES = [
    xr.GrainCase(
        f"g_phi{phi:.1f}_k{k}",
        phi=phi,
        px_per_mm=k,
        seed=100 + i,
        width=int(51.2 * k),
        height=int(38.4 * k),
    )
    for i, (phi, k) in enumerate([(p, k) for k in (10, 20) for p in (0.2, 0.4, 0.6)])
] + [  # the same beds with sharp bead edges (no dark seam where beads touch)
    xr.GrainCase(
        f"g_phi{phi:.1f}_k{k}_sharp",
        phi=phi,
        px_per_mm=k,
        seed=104 if phi < 0.5 else 105,
        width=int(51.2 * k),
        height=int(38.4 * k),
        edge_dark=False,
    )
    for k in (10, 20)
    for phi in (0.4, 0.6)
]
GRAIN_REFS = {
    (k, edge): xr.GrainCase(f"g_ref_k{k}" + ("" if edge else "_sharp"), phi=0.6, px_per_mm=k,
                            seed=900 + k, width=int(51.2 * k), height=int(38.4 * k), edge_dark=edge)
    for k in (10, 20) for edge in (True, False)
}  # fmt: skip


# ---------------------------------------------------------------------------------------------
def _run(cmd: list[str], log: Path, timeout_s: float = TIMEOUT_S) -> int:
    """Run one CLI command in its own process group; kill that group if it hangs."""
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)  # fmt: skip
    try:
        out, err = p.communicate(timeout=timeout_s)
        rc = p.returncode
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
        rc = -9
        err += (
            f"\nrobotrack: TIMEOUT: no result after {timeout_s:.0f} s (hung), process group killed"
        )
    log.write_text(" ".join(cmd) + "\n--- stdout\n" + out + "\n--- stderr\n" + err)
    return rc


def _write(path: Path, frames, fps: float) -> None:
    try:
        from robotrack.writers import write_recording

        write_recording(path, frames, fps=fps)
    except ImportError:  # pragma: no cover - older checkouts
        import tifffile

        tifffile.imwrite(path, np.stack(frames))


def run_robot_case(case: xr.RobotCase, work: Path) -> dict:
    """Render, track through the CLI, compare with truth. Returns one result row."""
    xr.calibrate(case)
    truth = xr.robot_truth(case)
    rec = work / f"{case.name}{case.ext}"
    out = work / f"{case.name}_out"
    tcl_path = work / f"{case.name}_truth.npz"
    t0 = time.time()
    if not rec.exists() or not tcl_path.exists():
        frames, tcl = xr.render_robot(case)
        _write(rec, frames, case.fps)
        np.savez_compressed(tcl_path, cl=tcl.astype(np.float32))
        (work / f"{case.name}_truth.json").write_text(json.dumps(truth, indent=1))
    tcl = np.load(tcl_path)["cl"].astype(float)
    t_render = time.time() - t0
    t0 = time.time()
    cmd = [EXE, "track", str(rec), "--out", str(out), "--px-per-mm", str(case.px_per_mm),
           "--fps", str(case.fps), "--no-figures"]  # fmt: skip
    rc = _run(cmd, work / f"{case.name}_track.log")
    hung = rc == -9
    if hung:  # report the hang, then measure accuracy with one worker
        (work / f"{case.name}_track_hung.log").write_text(
            (work / f"{case.name}_track.log").read_text()
        )
        rc = _run([*cmd, "--workers", "1"], work / f"{case.name}_track.log")
    row = {"case": case.name, "rc": rc, "t_render_s": t_render, "t_track_s": time.time() - t0,
           "n_frames": case.n_frames, "truth": truth, "hung": hung,
           "params": dict(f=case.f_Hz, A_r=case.A_r_target_mm, U=case.U_mm_s,
                          heading=case.heading_deg, k=case.px_per_mm, fps=case.fps,
                          noise=case.noise_sigma, ext=case.ext, tau=case.body_transmission,
                          tex=case.bead_texture, seed=case.seed)}  # fmt: skip
    if rc != 0 or not (out / "summary.csv").exists():
        log = (work / f"{case.name}_track.log").read_text().strip().splitlines()
        row["error"] = log[-1] if log else f"exit {rc}"
        return row
    s = pd.read_csv(out / "summary.csv").iloc[0].to_dict()
    row["measured"] = {k: s.get(k, np.nan) for k in
                       ("f_Hz", "A_r_mm", "A_b_mm", "v_phi_mm_s", "U_r_mm_s", "wavelength_mm",
                        "length_mm", "heading_deg", "n_tracked", "n_frames")}  # fmt: skip
    row.update(_centerline_errors(out / "centerlines.csv", tcl, case))
    return row


def _centerline_errors(path: Path, tcl: np.ndarray, case: xr.RobotCase) -> dict:
    if not path.exists():
        return {"cl_err": "no centerlines.csv"}
    cl = pd.read_csv(path)
    if cl.empty:
        return {"cl_rms_curve_d": np.nan, "cl_rms_index_d": np.nan, "flips": 0, "n_cl": 0}
    d_curve, d_index, flips, n = [], [], 0, 0
    for fr, g in cl.groupby("frame"):
        fr = int(fr)
        if fr >= len(tcl):
            continue
        g = g.sort_values("i")
        p = g[["x_mm", "y_mm"]].to_numpy(float)
        if not np.all(np.isfinite(p)):
            continue
        tr = tcl[fr]
        n += 1
        dist, _ = cKDTree(tr).query(p)
        d_curve.append(dist)
        # same fraction of arc length
        idx = np.rint(np.linspace(0, len(tr) - 1, len(p))).astype(int)
        d_index.append(np.hypot(*(p - tr[idx]).T))
        if np.hypot(*(p[0] - tr[-1])) < np.hypot(*(p[0] - tr[0])):
            flips += 1
    if not n:
        return {"cl_rms_curve_d": np.nan, "cl_rms_index_d": np.nan, "flips": 0, "n_cl": 0}
    dc, di = np.concatenate(d_curve), np.concatenate(d_index)
    return {
        "cl_rms_curve_d": float(np.sqrt(np.mean(dc**2)) / D_MM),
        "cl_rms_index_d": float(np.sqrt(np.mean(di**2)) / D_MM),
        "cl_max_curve_d": float(dc.max() / D_MM),
        "flips": flips,
        "n_cl": n,
    }


# ---------------------------------------------------------------------------------------------
def run_grain_ref(case: xr.GrainCase, work: Path) -> dict:
    rec = work / f"{case.name}.tif"
    frames, discs = xr.render_grains(case)
    _write(rec, frames, case.fps)
    W, H = case.width / case.px_per_mm, case.height / case.px_per_mm
    roi = _grain_roi(case)
    tr = [xr.grain_truth(d, W, H, roi=roi) for d in discs]
    area = (roi[2] - roi[0]) * (roi[3] - roi[1])
    return {"path": str(rec), "n": float(np.mean([t["n_grains"] for t in tr])), "area": area}


def _grain_roi(case: xr.GrainCase) -> tuple[float, float, float, float]:
    """Measurement box (mm): the frame inset by GRAIN_ROI_INSET_MM, the same for truth and CLI."""
    W, H = case.width / case.px_per_mm, case.height / case.px_per_mm
    m = GRAIN_ROI_INSET_MM
    return (m, m, W - m, H - m)


def run_grain_case(case: xr.GrainCase, work: Path, ref: dict) -> dict:
    rec = work / f"{case.name}.tif"
    out = work / f"{case.name}_out"
    frames, discs = xr.render_grains(case)
    _write(rec, frames, case.fps)
    W, H = case.width / case.px_per_mm, case.height / case.px_per_mm
    roi = _grain_roi(case)
    area = (roi[2] - roi[0]) * (roi[3] - roi[1])
    tr = [xr.grain_truth(d, W, H, roi=roi) for d in discs]
    cmd = [EXE, "grains", str(rec), "--out", str(out), "--px-per-mm", str(case.px_per_mm),
           "--roi", *map(str, roi), "--reference", ref["path"], "--no-figures"]  # fmt: skip
    rc = _run(cmd, work / f"{case.name}_grains.log")
    row = {"case": case.name, "rc": rc, "phi_target": case.phi, "k": case.px_per_mm}
    if rc != 0 or not (out / "grains.csv").exists():
        log = (work / f"{case.name}_grains.log").read_text().strip().splitlines()
        row["error"] = log[-1] if log else f"exit {rc}"
        return row
    g = pd.read_csv(out / "grains.csv").sort_values("frame")
    n_true = np.array([t["n_grains"] for t in tr], float)
    af_true = np.array([t["area_fraction"] for t in tr])
    ratio_true = (n_true / area) / (ref["n"] / ref["area"])
    n_meas = g["n_grains"].to_numpy(float)[: len(tr)]
    row.update(
        n_true=n_true.mean(), n_meas=n_meas.mean(),
        count_err=float(np.mean(np.abs(n_meas - n_true) / n_true)),
        count_bias=float(np.mean((n_meas - n_true) / n_true)),
        af_true=af_true.mean(), af_meas=float(g["area_fraction"].mean()),
        af_err=float(np.mean(np.abs(g["area_fraction"].to_numpy(float)[: len(tr)] - af_true))),
        ratio_true=float(ratio_true.mean()),
        medium_frac=float((g["medium_area_mm2"] / area).mean()),
        robot_found=float(g["robot_found"].astype(bool).mean()) if "robot_found" in g else np.nan,
        ratio_meas=float(g["phi_over_phi_o"].astype(float).mean()),
        ratio_err=float(np.mean(np.abs(g["phi_over_phi_o"].to_numpy(float)[: len(tr)]
                                       - ratio_true) / ratio_true)),
    )  # fmt: skip
    return row


# ---------------------------------------------------------------------------------------------
def _mark(ok: bool | None) -> str:
    return "" if ok is None else (" ok" if ok else " **FAIL**")


def robot_table(rows: list[dict]) -> str:
    lines = []
    hdr = ("| case | f Hz | A_r mm | U mm/s | head deg | px/mm | fps | sigma | fmt "
           "| tracked | f_Hz | A_r_mm | A_b_mm | v_phi_mm_s | U_r_mm_s | CL rms/d (curve, index) "
           "| flips | heading err deg / length mm |")  # fmt: skip
    lines += [hdr, "|" + "---|" * (hdr.count("|") - 1)]
    for r in rows:
        p = r["params"]
        head = (f"| {r['case']} | {p['f']} | {p['A_r']} | {p['U']} | {p['heading']} | {p['k']} "
                f"| {p['fps']} | {p['noise']} | {p['ext']}")  # fmt: skip
        if "error" in r:
            lines.append(head + f" | FAILED rc={r['rc']}: {r['error'][:120]} |" + " |" * 8)
            continue
        m, t = r["measured"], r["truth"]
        hung = " HUNG, retried --workers 1" if r.get("hung") else ""
        cells = [f"{int(m['n_tracked'])}/{r['n_frames']}{hung}"]
        for q in ("f_Hz", "A_r_mm", "A_b_mm", "v_phi_mm_s", "U_r_mm_s"):
            # A_b: the issue's literal definition over the 50 (default) centerline points; the
            # continuous-curve value (1-3 % lower) is in the truth details
            tv, mv = float(t["A_b_50pt_mm" if q == "A_b_mm" else q]), float(m[q])
            if q == "U_r_mm_s" and tv == 0:
                err = mv - tv
                ok = bool(np.isfinite(err) and abs(err) <= U_ZERO_ABS_MM_S)
                cells.append(f"{tv:.3g} / {mv:.3g} ({err:+.2f} abs){_mark(ok)}")
            else:
                err = (mv - tv) / tv
                ok = bool(np.isfinite(err) and abs(err) <= REL_BOUND[q])
                cells.append(f"{tv:.3g} / {mv:.3g} ({100 * err:+.1f} %){_mark(ok)}")
        c1, c2 = r.get("cl_rms_curve_d", np.nan), r.get("cl_rms_index_d", np.nan)
        ok = bool(np.isfinite(c1) and c1 <= CL_RMS_BOUND_D)
        cells.append(f"{c1:.3f}, {c2:.3f}{_mark(ok)}")
        fl = r.get("flips", 0)
        cells.append(f"{fl}{_mark(fl == 0)}")
        dh = (float(m["heading_deg"]) - float(t["heading_deg"]) + 180) % 360 - 180
        cells.append(f"{dh:+.1f} / {float(m['length_mm']):.2f}")
        lines.append(head + " | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def grain_table(rows: list[dict]) -> str:
    hdr = (
        "| case | phi target | px/mm | n true / meas (err %) | area fraction true / meas (err) "
        "| phi/phi_o true / meas (err %) | medium area / box | 'robot' found |"
    )
    lines = [hdr, "|" + "---|" * (hdr.count("|") - 1)]
    for r in rows:
        head = f"| {r['case']} | {r['phi_target']} | {r['k']}"
        if "error" in r:
            lines.append(head + f" | FAILED rc={r['rc']}: {r['error'][:120]} | | | | |")
            continue
        lines.append(
            head
            + f" | {r['n_true']:.0f} / {r['n_meas']:.0f} ({100 * r['count_bias']:+.1f} %)"
            + _mark(r["count_err"] <= COUNT_BOUND)
            + f" | {r['af_true']:.3f} / {r['af_meas']:.3f} ({r['af_err']:.3f})"
            + _mark(r["af_err"] <= AREA_FRAC_BOUND)
            + f" | {r['ratio_true']:.3f} / {r['ratio_meas']:.3f} ({100 * r['ratio_err']:.1f} %)"
            + _mark(r["ratio_err"] <= PHI_RATIO_BOUND)
            + f" | {r['medium_frac']:.3f} | {r['robot_found']:.2f} |"
        )
    return "\n".join(lines)


def truth_notes(rows: list[dict]) -> str:
    out = [
        "| case | A_r frame-sampled mm | A_b continuous curve mm | v_phi amplitude-weighted fit mm/s | phase-fit rms rad "
        "| wavelength mm | length mm | t render s | t track s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        t = r["truth"]
        out.append(
            f"| {r['case']} | {t['A_r_sampled_mm']:.3f} | {t['A_b_mm']:.3f} | {t['v_phi_weighted_mm_s']:.1f} "
            f"| {t['phase_fit_rms_rad']:.2f} | {t['wavelength_mm']:.1f} "
            f"| {t['length_mm']:.2f} | {r['t_render_s']:.0f} | {r['t_track_s']:.0f} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", action="store_true")
    ap.add_argument("--grains", action="store_true")
    ap.add_argument("--diag", action="store_true", help="one-factor variants of failing cases")
    ap.add_argument("-j", type=int, default=2)
    ap.add_argument("--work", default="/tmp/xcheck_runs")
    ap.add_argument("--md", default="/tmp/xcheck_results.md")
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--retable", action="store_true", help="recompute truth, rebuild tables only")
    add_json_option(ap, "bench_crosscheck")
    a = ap.parse_args(argv)
    if not a.robot and not a.grains and not a.diag:
        a.robot = a.grains = True
    parts = [name for name in ("robot", "diag", "grains") if getattr(a, name)]
    results = Results("bench_crosscheck", mode=" ".join(parts) + (" (--only)" if a.only else ""))
    with results.capture():
        _main(a)
    results.write(a.json)


def _main(a: argparse.Namespace) -> None:
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    md = ["# robotrack cross-check (independent renderer, benchmarks/bench_crosscheck.py)", ""]
    for flag, pool, part in ((a.robot, ROBOT_CASES, "robot"), (a.diag, DIAG_CASES, "diag")):
        if not flag:
            continue
        cases = [c for c in pool if not a.only or c.name in a.only]
        if a.retable:
            rows = json.loads((work / f"{part}_rows.json").read_text())
            by_name = {c.name: c for c in pool}
            for r in rows:
                r["truth"] = xr.robot_truth(xr.calibrate(by_name[r["case"]]))
        else:
            with ProcessPoolExecutor(a.j) as ex:
                rows = list(ex.map(run_robot_case, cases, [work] * len(cases)))
        (work / f"{part}_rows.json").write_text(json.dumps(rows, indent=1, default=float))
        title = {"robot": "Robot sweep", "diag": "Robot, one-factor variants of failing cases"}[
            part
        ]
        head = f"## {title} (`robotrack track`): truth / measured (error)"
        tab = robot_table(rows)
        print(head)
        print(tab)
        print()
        notes = truth_notes(rows)
        print(f"## {title}: truth details")
        print(notes)
        (work / f"{part}.md").write_text(
            "\n".join([head, "", tab, "", "Truth details:", "", notes, ""])
        )
    if a.grains:
        refs = {key: run_grain_ref(c, work) for key, c in GRAIN_REFS.items()}
        cases = [c for c in GRAIN_CASES if not a.only or c.name in a.only]
        with ProcessPoolExecutor(a.j) as ex:
            rows = list(
                ex.map(run_grain_case, cases, [work] * len(cases),
                       [refs[(c.px_per_mm, c.edge_dark)] for c in cases])
            )  # fmt: skip
        (work / "grain_rows.json").write_text(json.dumps(rows, indent=1, default=float))
        tab = grain_table(rows)
        head = "## Grains (`robotrack grains --reference <phi=0.6 render>`)"
        print(head)
        print(tab)
        (work / "grains.md").write_text("\n".join([head, "", tab, ""]))
    for part in ("notes.md", "robot.md", "diag.md", "grains.md"):
        if (work / part).exists():
            md.append((work / part).read_text())
    Path(a.md).write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
