"""The flow around the robot: grains linked between laser-sheet frames, the mean flow mapped.

Run: ``python docs/examples/flow_around_the_robot.py [OUT_DIR]`` (default: a new temporary
folder). Links the grains of a few frames of the bundled laser-sheet clip with
:func:`robotrack.link_grains` (its bed is still: the grains hardly move); then renders a
short clip of a robot burrowing through a bed whose grains it pushes aside and draws back
in behind it (:func:`robotrack.synth.flow.render_flow`, with known jitter), measures its
flow with :func:`robotrack.measure_flow` in the robot's co-moving frame (the robot found in
the laser frames), plots the mean flow and saves what ``robotrack flow --follow`` would
write into ``OUT_DIR/flow``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

import robotrack as rt
from robotrack.plots.flow import plot_flow
from robotrack.synth.flow import render_flow

SAMPLES = Path(__file__).resolve().parents[2] / "sample_videos"


def main(out_dir: Path) -> None:
    # The linker alone: per-frame detections (here of the bundled clip, 12 px/mm, 100 fps)
    # -> tracks, each grain with a particle id that stays the same from frame to frame.
    with rt.open(SAMPLES / "laser_hb1cm_f6Hz_B4mT_t1_z0mm.avi") as rec:
        detections = pd.concat(
            [rt.locate_grains(rec[i], px_per_mm=12.0).assign(frame=i) for i in range(5)],
            ignore_index=True,
        )
    tracks = rt.link_grains(detections, fps=100.0)
    lengths = tracks.groupby("particle").size()
    print(f"bundled clip, 5 frames: {len(tracks)} detections, {int((lengths == 5).sum())} "
          f"grains linked through all five")  # fmt: skip

    # A burrowing robot rendered at 10 px/mm, 50 fps: its head pushes the grains aside and
    # draws them back in behind it; every grain also jitters (a known temperature).
    clip = render_flow(flow="burrow", n_frames=40, phi=0.55, width=480, height=240,
                       px_per_mm=10.0, fps=50.0, speed_mm_s=15.0, seed=1)  # fmt: skip
    f = rt.measure_flow(clip.array(), px_per_mm=10.0, fps=50.0, follow=True)
    s = f.summary
    print(f"{s['n_frames']} frames, {s['n_tracks']} tracks, "
          f"{100 * s['linked_fraction']:.1f} % of the detections linked; map in the "
          f"{s['map_frame']} frame, robot found in {100 * s['robot_found_fraction']:.0f} % "
          f"of the frames at {s['robot_speed_mm_s']:.1f} mm/s (rendered: 15)")  # fmt: skip
    print(f"flow at the head {s['flow_speed_head_mm_s']:.2f} mm/s, behind the tail "
          f"{s['flow_speed_tail_mm_s']:.2f} mm/s; fluidised area "
          f"{s['fluidised_area_mm2']:.0f} mm^2")  # fmt: skip
    print(f"T = {s['T_mm2_s2']:.2f} mm^2/s^2 (rendered jitter's: {clip.truth['T_mm2_s2']:.2f}; "
          f"the naive variance: {s['T_naive_mm2_s2']:.2f})")  # fmt: skip
    print("velocities.csv:", f.velocities.head(3).to_string(), sep="\n")

    fig, ax = plt.subplots(figsize=(6, 3.2))
    plot_flow(f.flow_map, background=f.background, extent=f.background_extent_mm,
              frame=s["map_frame"], ax=ax)  # fmt: skip
    fig.tight_layout()
    fig.savefig(out_dir / "flow_mean.png", dpi=100)
    plt.close(fig)

    folder = f.save(out_dir / "flow", figures=False)
    print("wrote", sorted(p.name for p in Path(folder).iterdir()))


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="robotrack_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
