"""The bundled sample campaign: complete, readable, small, and what the renderer's plan says."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

import robotrack
from robotrack.synth import truth_path
from robotrack.synth.campaign import MANIFEST_COLUMNS

SAMPLES = Path(__file__).resolve().parents[1] / "sample_videos"
MAX_BYTES = 25_000_000  # the "under 25 MB in all"


@pytest.fixture(scope="module")
def manifest() -> pd.DataFrame:
    return pd.read_csv(SAMPLES / "manifest.csv", keep_default_na=False)


def test_manifest_columns_and_kinds(manifest):
    assert list(manifest.columns) == list(MANIFEST_COLUMNS)
    assert set(manifest["kind"]) == {"backlit", "laser"}
    backlit = manifest[manifest["kind"] == "backlit"]
    assert set(backlit["h_b_cm"]) == {0, 1}  # water and one sediment depth
    assert (manifest["kind"] == "laser").sum() == 2
    assert set(manifest.loc[manifest["kind"] == "laser", "plane_mm"]) == {0.0, 5.0}


def test_every_recording_opens_with_its_truth(manifest):
    for row in manifest.itertuples():
        path = SAMPLES / row.path
        assert truth_path(path).is_file(), row.path
        with robotrack.open(path) as rec:
            assert len(rec) > 0
            assert rec.fps == pytest.approx(float(row.fps))
        if row.kind == "laser":
            assert (SAMPLES / row.reference).is_file()


def test_campaign_includes_below_onset_and_field_sweep(manifest):
    import json

    speeds = {
        row.path: json.loads(truth_path(SAMPLES / row.path).read_text())["metrics"]["U_r_mm_s"]
        for row in manifest.itertuples()
        if row.kind == "backlit"
    }
    assert min(speeds.values()) == 0.0  # a run that oscillates without advancing
    sweep = manifest[(manifest["kind"] == "backlit") & (manifest["f_Hz"] == 5.0)]
    assert sweep["B_mT"].nunique() >= 3


def test_samples_are_small():
    total = sum(p.stat().st_size for p in SAMPLES.rglob("*") if p.is_file())
    assert total < MAX_BYTES
