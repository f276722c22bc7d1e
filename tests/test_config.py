"""Config loading and validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from robotrack import RobotrackError, load_config
from robotrack.config import default_config

REPO = Path(__file__).resolve().parents[1]


def test_default_has_paper_values():
    cfg = load_config()
    assert cfg["robot"]["magnet_mass_mg"] == 77.0
    assert cfg["robot"]["magnet_diameter_mm"] == 3.0
    assert cfg["robot"]["magnet_height_mm"] == 2.0
    assert cfg["robot"]["body_diameter_mm"] == 1.63
    assert cfg["robot"]["youngs_modulus_MPa"] == 0.35
    assert cfg["robot"]["body_density_kg_m3"] == 980.0
    assert cfg["robot"]["length_mm"] == 32.0
    assert cfg["robot"]["magnetic_moment_A_m2"] == 2.1e-3
    assert cfg["medium"]["grain_density_kg_m3"] == 1004.0
    assert cfg["medium"]["water_density_kg_m3"] == 997.0
    assert cfg["medium"]["water_viscosity_mPa_s"] == 1.0
    assert cfg["medium"]["phi_o"] == 0.6
    assert cfg["medium"]["phi_c"] == 0.63
    assert cfg["model"]["mu_k"] == 0.005


def test_repo_config_is_the_packaged_default():
    text = (REPO / "configs" / "robotrack.toml").read_text()
    packaged = (REPO / "src" / "robotrack" / "data" / "robotrack.toml").read_text()
    assert text == packaged


def test_override_only_sets_given_keys(tmp_path):
    p = tmp_path / "user.toml"
    p.write_text("[robot]\nlength_mm = 30\n[camera]\npx_per_mm = 8.5\n")
    cfg = load_config(p)
    base = default_config()
    assert cfg["robot"]["length_mm"] == 30.0
    assert isinstance(cfg["robot"]["length_mm"], float)
    assert cfg["camera"]["px_per_mm"] == 8.5
    assert cfg["robot"]["body_diameter_mm"] == base["robot"]["body_diameter_mm"]
    assert cfg["medium"] == base["medium"]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[robot]\nlenght_mm = 30\n", "robot.lenght_mm"),
        ("[robots]\nlength_mm = 30\n", "[robots]"),
        ('[robot]\nlength_mm = "long"\n', "robot.length_mm"),
        ("[robot]\nlength_mm = -3\n", "robot.length_mm"),
        ("[medium]\nphi_o = 0.7\n", "phi_o"),
        ("[tracking]\nn_points = 2.5\n", "tracking.n_points"),
        ("[robot\nlength_mm = 3\n", "TOML"),
    ],
)
def test_bad_config_names_the_key(tmp_path, text, needle):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(RobotrackError) as info:
        load_config(p)
    assert needle in str(info.value)
    assert str(p) in str(info.value)


def test_missing_config_file(tmp_path):
    with pytest.raises(RobotrackError, match="not found"):
        load_config(tmp_path / "nope.toml")


def test_resolve_config_accepts_none_path_and_mapping(tmp_path):
    from robotrack.config import resolve_config

    p = tmp_path / "user.toml"
    p.write_text("[robot]\nlength_mm = 30\n")
    assert resolve_config(None) == load_config()
    assert resolve_config(p)["robot"]["length_mm"] == 30.0
    cfg = load_config(p)
    assert resolve_config(cfg) == cfg
    bad = {"robot": {"nope_mm": 1.0}}
    with pytest.raises(RobotrackError, match="robot.nope_mm"):
        resolve_config(bad)
    assert resolve_config(bad, validate=False) is bad
