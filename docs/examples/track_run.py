"""Track a back-lit run and plot its shapes.

Run: ``python docs/examples/track_run.py [OUT_DIR]`` (default: a new temporary folder).
Tracks a bundled sample clip with :func:`robotrack.track`, prints the run's kinematics,
draws its shapes and the curtain, and saves what ``robotrack track`` would write into
``OUT_DIR/track``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import robotrack as rt
from robotrack.plots.track import plot_shapes

SAMPLES = Path(__file__).resolve().parents[2] / "sample_videos"


def main(out_dir: Path) -> None:
    # Calibration is explicit: the image scale (px/mm) and the frame rate (frames/s).
    res = rt.track(SAMPLES / "hb0cm_f6Hz_B4mT_t1.avi", px_per_mm=6.0, fps=100.0,
                   f_nominal=6.0)  # fmt: skip

    s = res.summary  # the summary.csv row, units in the names
    print(f"tracked {s['n_tracked']} of {s['n_frames']} frames, head by rule {s['head_rule']}")
    for name in ("f_Hz", "A_r_mm", "A_b_mm", "v_phi_mm_s", "U_r_mm_s"):
        print(f"  {name:12s} {s[name]:8.3f} ± {s[name + '_err']:.3f}")

    # centerlines.csv as a table: one row per point (frame, t_s, i, x_mm, y_mm).
    cl = res.centerlines
    n_points = int(cl["i"].max()) + 1
    frames = np.sort(cl["frame"].unique())
    points = cl.sort_values(["frame", "i"])[["x_mm", "y_mm"]].to_numpy()
    points = points.reshape(len(frames), n_points, 2)
    t_s = cl.groupby("frame")["t_s"].first().to_numpy()

    fig, ax = plt.subplots(figsize=(7, 3.5))
    plot_shapes(points, t_s, interval_s=0.02, ax=ax)
    fig.savefig(out_dir / "shapes.png", dpi=80)
    plt.close(fig)

    # The tail's lateral swing, frame by frame (frames.csv).
    fr = res.frames
    fig, ax = plt.subplots(figsize=(6, 2.5))
    ax.plot(fr["t_s"], fr["tail_lateral_mm"], ".-")
    ax.axhline(s["A_r_mm"], ls="--")
    ax.axhline(-s["A_r_mm"], ls="--")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tail lateral (mm)")
    fig.savefig(out_dir / "tail_lateral.png", dpi=80)
    plt.close(fig)

    # save() writes exactly what `robotrack track --out OUT_DIR/track` writes.
    folder = res.save(out_dir / "track", figures=False)
    print("wrote", sorted(p.name for p in Path(folder).iterdir()))


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="robotrack_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
