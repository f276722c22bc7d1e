"""Open a recording: what it holds, one frame, a lazy slice.

Run: ``python docs/examples/open_recording.py [OUT_DIR]`` (default: a new temporary
folder). Writes ``first_frame.png`` into OUT_DIR and nothing else.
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

SAMPLES = Path(__file__).resolve().parents[2] / "sample_videos"


def main(out_dir: Path) -> None:
    # Any format opens the same way: .cine, .avi/.mp4, a .tif stack, .npy, an image folder.
    with rt.open(SAMPLES / "hb0cm_f12Hz_B4mT_t1.cine") as rec:
        print(f"{rec.format}: {len(rec)} frames of {rec.frame_shape} px at {rec.fps} Hz, "
              f"{rec.dtype} ({rec.bit_depth} bits)")  # fmt: skip
        print("camera:", rec.metadata.get("camera_model"), "| trigger:",
              rec.metadata.get("trigger_time"))  # fmt: skip

        first = rec[0]  # a 2-D numpy array in the file's own dtype
        last = rec[-1]  # negative indices count from the end
        print("first frame: mean grey level", round(float(first.mean()), 1),
              "| last frame:", round(float(last.mean()), 1))  # fmt: skip

        # A slice is a lazy recording too: nothing is read until you iterate.
        every_other = rec[::2]
        darkest = min(float(np.min(frame)) for frame in every_other)
        print(f"{len(every_other)} frames in the slice; darkest pixel {darkest:.0f}")

    # The robot is the dark shape on the bright back-light.
    fig, ax = plt.subplots(figsize=(6, 3))
    h, w = first.shape
    px_per_mm = 6.0  # the sample campaign's scale
    ax.imshow(first, cmap="gray", extent=[0, w / px_per_mm, h / px_per_mm, 0])
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm, down the image)")
    fig.savefig(out_dir / "first_frame.png", dpi=80)
    plt.close(fig)
    print("wrote", out_dir / "first_frame.png")


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="robotrack_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
