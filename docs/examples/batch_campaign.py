"""A batch: a small campaign from a manifest to tables and report.html.

Run: ``python docs/examples/batch_campaign.py [OUT_DIR]`` (default: a new temporary
folder). Writes a manifest of two bundled back-lit runs (two trials in water at 6 Hz, one
an MJPG ``.avi``, the other an ``.mp4``), runs :func:`robotrack.run_batch` on it into ``OUT_DIR/campaign``, prints
the trial averages, and runs it again to show that finished runs are reused.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import pandas as pd

import robotrack as rt

SAMPLES = Path(__file__).resolve().parents[2] / "sample_videos"


def main(out_dir: Path) -> None:
    manifest = pd.read_csv(SAMPLES / "manifest.csv")
    trials = (manifest["kind"] == "backlit") & (manifest["f_Hz"] == 6.0) & (manifest["h_b_cm"] == 0)
    runs = manifest[trials].copy()
    runs["path"] = [str(SAMPLES / p) for p in runs["path"]]  # absolute: the manifest moves
    path = out_dir / "manifest.csv"
    runs.to_csv(path, index=False)
    print(runs[["path", "h_b_cm", "f_Hz", "B_mT", "trial"]].to_string(index=False))

    # jobs: worker processes (None = every available core); figures off keeps it short.
    b = rt.run_batch(path, out_dir / "campaign", jobs=2, figures=False)
    print(b.summary[["run_id", "status", "A_r_mm", "U_r_mm_s"]].to_string(index=False))
    print(b.conditions[["h_b_cm", "f_Hz", "n_trials", "A_r_mm_mean", "U_r_mm_s_mean"]]
          .to_string(index=False))  # fmt: skip

    # Run again: every run is complete and unchanged, so it is reused, not redone.
    again = rt.run_batch(path, out_dir / "campaign", jobs=2, figures=False)
    print("second run: same summary:", again.summary.equals(b.summary))
    print("report:", out_dir / "campaign" / "report.html")


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="robotrack_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
