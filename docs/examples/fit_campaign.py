"""Fit a campaign: one volume fraction per bed depth, forces, Reynolds numbers.

Run: ``python docs/examples/fit_campaign.py [OUT_DIR]`` (default: a new temporary folder).
The sample campaign was rendered with known strokes and speeds (each run's
``*.truth.json``), its bed at φ = 0.53: a summary table built from those truths, one row
per back-lit run, is what ``robotrack batch`` would measure. :func:`robotrack.fit` should
give φ ≈ 0.53 back and μ_k ≈ 0.005 from the field sweep's onset.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

import robotrack as rt
from robotrack.plots.model import plot_speeds

SAMPLES = Path(__file__).resolve().parents[2] / "sample_videos"


def campaign_summary() -> pd.DataFrame:
    """The columns ``robotrack fit`` needs, from the sample runs' ground truth."""
    manifest = pd.read_csv(SAMPLES / "manifest.csv")
    rows = []
    for run in manifest[manifest["kind"] == "backlit"].itertuples():
        truth = json.loads((SAMPLES / f"{run.path}.truth.json").read_text())["metrics"]
        rows.append({"h_b_cm": run.h_b_cm, "f_Hz": run.f_Hz, "B_mT": run.B_mT,
                     "trial": run.trial, "A_r_mm": truth["A_r_mm"],
                     "v_phi_mm_s": truth["v_phi_mm_s"], "U_r_mm_s": truth["U_r_mm_s"]})  # fmt: skip
    return pd.DataFrame(rows)


def main(out_dir: Path) -> None:
    summary = campaign_summary()
    print(summary.to_string(index=False))

    # mu_k="onset": the friction from the B sweep (the runs below and above the onset).
    f = rt.fit(summary, mu_k="onset")
    print(f"\nmu_k from the onset: {f.mu_k:.4f}")
    print(f.fit[["h_b_cm", "phi", "phi_err", "eta_m_mPa_s", "rms_residual_mm_s"]].to_string())

    fig, ax = plt.subplots(figsize=(5, 3.5))
    plot_speeds(f.forces, ax=ax)  # measured and model U_r against f (the paper's Fig. 8)
    fig.savefig(out_dir / "speeds.png", dpi=80)
    plt.close(fig)

    folder = f.save(out_dir / "fit", figures=False)  # fit.csv, forces.csv, mu_k.csv, run.json
    print("wrote", sorted(p.name for p in Path(folder).iterdir()))


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="robotrack_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
