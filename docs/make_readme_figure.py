"""Render the README's figure (docs/_static/robotrack_sample.png) with robotrack itself.

Tracks a bundled back-lit sample run and measures a bundled laser-sheet clip with the
command-line tools (into a temporary folder), then draws the run's shapes and the clip's
φ map side by side with :mod:`robotrack.plots`. Run from the repository's root::

    .venv/bin/python docs/make_readme_figure.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from robotrack.plots.grains import plot_phi_map
from robotrack.plots.track import plot_shapes

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_videos"
OUT = REPO / "docs" / "_static" / "robotrack_sample.png"


def _run(*args: str) -> None:
    code = "import sys; from robotrack.cli import main; main(sys.argv[1:])"
    subprocess.run([sys.executable, "-c", code, *args], check=True)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        track, grains = Path(tmp) / "track", Path(tmp) / "grains"
        _run("track", str(SAMPLES / "hb1cm_f6Hz_B4mT_t1.avi"), "--out", str(track),
             "--px-per-mm", "6", "--fps", "100", "--no-figures")  # fmt: skip
        _run("grains", str(SAMPLES / "laser_hb1cm_f6Hz_B4mT_t1_z0mm.avi"), "--out", str(grains),
             "--px-per-mm", "12", "--follow", "6", "12", "10", "--reference",
             str(SAMPLES / "laser_settled_reference.avi"), "--no-figures")  # fmt: skip
        cl = pd.read_csv(track / "centerlines.csv")
        phi_map = pd.read_csv(grains / "phi_map.csv")
        # cells the medium covered in under half of the frames (the frame's edges) are blank
        few = phi_map["n_frames"] < 0.5 * phi_map["n_frames"].max()
        phi_map.loc[few, "phi_over_phi_o"] = np.nan
        frame = pd.read_csv(grains / "summary.csv")["map_frame"].iloc[0]
    n = int(cl["i"].max()) + 1
    points = cl.sort_values(["frame", "i"])[["x_mm", "y_mm"]].to_numpy().reshape(-1, n, 2)
    t_s = cl.groupby("frame")["t_s"].first().to_numpy()

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.4), width_ratios=(1.25, 1))
    plot_shapes(points, t_s, interval_s=0.08, ax=a)
    a.set_title("back-lit, 1-cm bed, 6 Hz: shapes every 80 ms", fontsize=10)
    plot_phi_map(phi_map, frame=frame, ax=b)
    b.images[0].set_clim(0.0, 1.2)
    b.set_title("laser sheet: φ/φ_o moving with the robot", fontsize=10)
    fig.tight_layout()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=90)
    print(f"wrote {OUT} ({OUT.stat().st_size / 1024:.0f} KB)")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
