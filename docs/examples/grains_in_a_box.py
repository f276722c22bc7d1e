"""Grains in a box: φ/φ_o behind the robot against the settled bed.

Run: ``python docs/examples/grains_in_a_box.py [OUT_DIR]`` (default: a new temporary
folder). Detects the grains of one laser-sheet frame with :func:`robotrack.locate_grains`,
then measures a clip with :func:`robotrack.measure_grains` in a fixed box against the
settled-bed reference, and saves what ``robotrack grains`` would write into
``OUT_DIR/grains``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import robotrack as rt
from robotrack.plots.grains import plot_phi_map

SAMPLES = Path(__file__).resolve().parents[2] / "sample_videos"
PX_PER_MM = 12.0  # the sample laser clips' scale; counts need a median radius >= ~5 px


def main(out_dir: Path) -> None:
    clip = SAMPLES / "laser_hb1cm_f6Hz_B4mT_t1_z0mm.avi"

    # One frame: a table of grains (x_mm, y_mm, r_mm, ...), nothing else.
    with rt.open(clip) as rec:
        frame = rec[0]
    grains = rt.locate_grains(frame, px_per_mm=PX_PER_MM)
    print(f"frame 0: {len(grains)} grains, median radius {grains['r_mm'].median():.2f} mm")

    # A clip: counts in a box fixed in the image (x0 y0 x1 y1 in mm) against the settled
    # bed; the first 20 frames keep the example short.
    with rt.open(clip) as rec:
        g = rt.measure_grains(rec[:20], px_per_mm=PX_PER_MM, fps=100.0,
                              roi=(23.5, 7.5, 33.5, 17.5),
                              reference=SAMPLES / "laser_settled_reference.avi")  # fmt: skip
    s = g.summary
    print(f"phi/phi_o = {s['phi_over_phi_o_mean']:.3f} ± {s['phi_over_phi_o_std']:.3f}, "
          f"phi = {s['phi_mean']:.3f} (phi_o = {s['reference_phi']})")  # fmt: skip
    print("per frame:", g.grains[["frame", "n_grains", "phi_over_phi_o"]].head(3).to_string())

    fig, ax = plt.subplots(figsize=(6, 3))
    plot_phi_map(g.phi_map, frame=s["map_frame"], ax=ax)
    fig.savefig(out_dir / "phi_map.png", dpi=80)
    plt.close(fig)

    folder = g.save(out_dir / "grains", figures=False)
    print("wrote", sorted(p.name for p in Path(folder).iterdir()))


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="robotrack_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
