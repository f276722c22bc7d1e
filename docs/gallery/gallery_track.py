"""Gallery: the figures of a tracked run, drawn from its tables, PNG + PDF.

Usage (from the repository, with robotrack installed)::

    python docs/gallery/gallery_track.py [RUN_DIR] [--out DIR]

``RUN_DIR`` is an output folder of ``robotrack track`` (``centerlines.csv``, ``frames.csv``,
``summary.csv``), e.g. of the bundled run::

    robotrack track sample_videos/hb1cm_f6Hz_B4mT_t1.avi --out /tmp/t1 --px-per-mm 6 --fps 100
    python docs/gallery/gallery_track.py /tmp/t1

Without ``RUN_DIR`` the figures are drawn from the bundled run's ground truth
(``sample_videos/hb1cm_f6Hz_B4mT_t1.avi.truth.json``: the renderer's exact centerlines and
metrics, the kinematics of :func:`robotrack.backlit.kinematics.run_kinematics` for the tail's
trace), so the script needs nothing but the repository. The figures go to ``DIR``
(default ``docs/gallery/images``) as ``<name>.png`` (150 dpi) and ``<name>.pdf``.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from robotrack.plots import track as tp
from robotrack.plots._save import save_figure
from robotrack.plots.campaign import kymograph_name, plot_condition_kymograph

HERE = Path(__file__).resolve().parent
SAMPLE = HERE.parents[1] / "sample_videos" / "hb1cm_f6Hz_B4mT_t1.avi.truth.json"


def from_truth(path: Path) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """Tables of a run from a renderer's truth file (centerlines, frames, summary)."""
    from robotrack.backlit.kinematics import run_kinematics

    truth = json.loads(path.read_text())
    pts, t = np.asarray(truth["centerlines"], float), np.asarray(truth["t_s"], float)
    T, n, _ = pts.shape
    centerlines = pd.DataFrame(
        {"frame": np.repeat(np.arange(T), n), "t_s": np.repeat(t, n),
         "i": np.tile(np.arange(n), T), "x_mm": pts[..., 0].ravel(), "y_mm": pts[..., 1].ravel()}
    )  # fmt: skip
    summary, per_frame = run_kinematics(pts, t, fps=float(truth["fps"]))
    frames = pd.DataFrame({"t_s": t, "tail_lateral_mm": per_frame["tail_lateral_mm"]})
    return centerlines, frames, {**summary, **truth["metrics"]}


def from_run(run: Path) -> tuple[pd.DataFrame, pd.DataFrame, pd.Series]:
    """Tables of a ``robotrack track`` output folder."""
    return (
        pd.read_csv(run / "centerlines.csv"),
        pd.read_csv(run / "frames.csv"),
        pd.read_csv(run / "summary.csv").iloc[0],
    )


def _condition_stem(run: Path | None) -> str:
    """``kymograph_<condition>`` from a run folder named like the bundled recordings
    (``hb1cm_f6Hz_B4mT_t1``; the bundled run when None), else ``kymograph_condition``."""
    m = re.search(r"hb([\dp.]+)cm_f([\dp.]+)Hz_B([\dp.]+)mT", run.name if run else SAMPLE.name)
    if m is None:
        return "kymograph_condition"
    h, f, b = (float(g.replace("p", ".")) for g in m.groups())
    return kymograph_name(h, f, b)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", nargs="?", type=Path, help="output folder of robotrack track")
    ap.add_argument("--out", type=Path, default=HERE / "images")
    args = ap.parse_args()
    centerlines, frames, summary = from_run(args.run) if args.run else from_truth(SAMPLE)
    figures = tp.track_figures(centerlines, frames, summary)
    for stem, fig in figures.items():
        for path in save_figure(fig, args.out, stem, formats=("png", "pdf"), dpi=150):
            print(path)
        plt.close(fig)
    # the curtain plot in the co-moving frame (slopes 0 and -v_phi), and the kymograph of a
    # condition as the campaign report draws it (4 cycles)
    extra = {
        "curtain_comoving": tp.plot_curtain(centerlines, summary=summary, frame="comoving"),
        _condition_stem(args.run): plot_condition_kymograph(
            centerlines, f_Hz=float(summary["f_Hz"]), v_phi_mm_s=float(summary["v_phi_mm_s"])
        ),
    }
    for stem, ax in extra.items():
        for path in save_figure(ax.figure, args.out, stem, formats=("png", "pdf"), dpi=150):
            print(path)
        plt.close(ax.figure)


if __name__ == "__main__":
    main()
