"""``robotrack fit`` and ``robotrack.fit``: outputs and their columns, bad input, mu_k from the
onset, and the API's tables byte-identical to the command's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import robotrack as rt
from robotrack import RobotrackError, fitting, load_config
from robotrack import model as m
from robotrack.cli import main

PHI_TOL = 0.005
NOISE_REL = 0.02
TRUE_PHI = {1.0: 0.53, 2.0: 0.54, 3.0: 0.56}
CFG = load_config()
FIT_CONTRACT = ["h_b_cm", "phi", "phi_err", "eta_m_mPa_s", "n_runs", "rms_residual_mm_s"]
FORCES_CONTRACT = [
    "T_r_N",
    "D_h_N",
    "D_b_N",
    "D_s_N",
    "Re_head",
    "Re_body",
    "U_model_mm_s",
    "v_phi_eb_mm_s",
]
INPUT = ["h_b_cm", "f_Hz", "B_mT", "A_r_mm", "v_phi_mm_s", "U_r_mm_s"]


def _summary(seed: int = 0, n_per_bed: int = 10) -> pd.DataFrame:
    """A batch-like summary: water + three beds at known phi, a B sweep at 5 Hz in water,
    and a laser row (no stroke metrics)."""
    rng = np.random.default_rng(seed)
    parts = []
    for h_b, phi in {0.0: 0.0, **TRUE_PHI}.items():
        f = rng.uniform(2.0, 16.0, n_per_bed)
        A = rng.uniform(2.0, 6.0, n_per_bed)
        v = rng.uniform(100.0, 300.0, n_per_bed)
        U = m.model_speed(f, A, v, phi=phi, config=CFG)
        U = U * (1.0 + NOISE_REL * rng.standard_normal(n_per_bed))
        parts.append(
            pd.DataFrame(
                {"h_b_cm": h_b, "f_Hz": f, "B_mT": 4.0, "A_r_mm": A, "v_phi_mm_s": v}
            ).assign(U_r_mm_s=U)
        )
    A = np.array([1.8, 2.2, 2.4, 2.6, 3.0, 3.5])
    parts.append(
        pd.DataFrame(
            {
                "h_b_cm": 0.0,
                "f_Hz": 5.0,
                "B_mT": np.arange(1.0, 7.0),
                "A_r_mm": A,
                "v_phi_mm_s": 200.0,
                "U_r_mm_s": m.model_speed(5.0, A, 200.0, config=CFG),
            }
        )
    )
    df = pd.concat(parts, ignore_index=True)
    df.insert(0, "run_id", [f"run{i:03d}" for i in range(len(df))])
    df.insert(1, "kind", "backlit")
    df.insert(2, "status", "ok")
    laser = {"run_id": "laser0", "kind": "laser", "status": "ok", "h_b_cm": 1.0, "f_Hz": 6.0}
    return pd.concat([df, pd.DataFrame([laser])], ignore_index=True)


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def test_fit_command_writes_every_output(tmp_path, capsys):
    src = tmp_path / "summary.csv"
    _summary().to_csv(src, index=False)
    out = tmp_path / "fit"
    code, stdout, err = _run(["fit", str(src), "--out", str(out)], capsys)
    assert code == 0, err
    assert err == ""  # nothing wrong with this table (the laser row is expected)
    fit = pd.read_csv(out / "fit.csv")
    assert list(fit.columns[: len(FIT_CONTRACT)]) == FIT_CONTRACT
    for h_b, phi in TRUE_PHI.items():
        row = fit[fit["h_b_cm"] == h_b].iloc[0]
        assert abs(row["phi"] - phi) < PHI_TOL
        assert row["n_runs"] == 10
    assert fit[fit["h_b_cm"] == 0].iloc[0]["phi"] == 0
    forces = pd.read_csv(out / "forces.csv")
    assert list(forces.columns[:9]) == ["run_id", "kind", "status", *INPUT]
    assert set(FORCES_CONTRACT) <= set(forces.columns)
    assert len(forces) == 4 * 10 + 6  # the laser row is not a run of the model
    assert not (out / "mu_k.csv").exists()
    for name in ("fig5_reynolds.png", "fig7_forces.png", "fig8_speeds.png"):
        assert (out / "figures" / name).stat().st_size > 1000
    sidecar = json.loads((out / "run.json").read_text())
    assert sidecar["command"] == "fit"
    assert sidecar["inputs"][0]["checksum"].startswith("sha256:")
    assert sidecar["parameters"]["mu_k"] == CFG["model"]["mu_k"]
    assert "phi = 0.5" in stdout


def test_mu_k_onset_writes_mu_k_csv_and_uses_it(tmp_path, capsys):
    src = tmp_path / "summary.csv"
    _summary().to_csv(src, index=False)
    out = tmp_path / "fit"
    code, _, err = _run(
        ["fit", str(src), "--out", str(out), "--mu-k", "onset", "--no-figures"], capsys
    )
    assert code == 0, err
    table = pd.read_csv(out / "mu_k.csv")
    assert list(table.columns[:3]) == ["f_Hz", "A_on_mm", "mu_k"]
    assert len(table) == 1
    row = table.iloc[0]
    # the sweep's speeds came from mu_k = 0.005 (true onset 2.45 mm): stalls at 2.4, moves at 2.6
    assert row["A_on_mm"] == pytest.approx(2.5)
    assert row["mu_k"] == pytest.approx(float(m.mu_k_from_onset(5.0, 2.5, config=CFG)))
    fit = pd.read_csv(out / "fit.csv")
    assert np.allclose(fit["mu_k"], row["mu_k"])
    assert not (out / "figures").exists()


def test_mu_k_value_option_and_bad_value(tmp_path, capsys):
    src = tmp_path / "summary.csv"
    _summary().to_csv(src, index=False)
    code, _, err = _run(
        ["fit", str(src), "--out", str(tmp_path / "a"), "--mu-k", "0.01", "--no-figures"], capsys
    )
    assert code == 0, err
    forces = pd.read_csv(tmp_path / "a" / "forces.csv")
    assert np.allclose(forces["D_s_N"], 0.01 * m.buoyant_weight(config=CFG))
    code, _, err = _run(["fit", str(src), "--out", str(tmp_path / "b"), "--mu-k", "lots"], capsys)
    assert code == 2
    assert "--mu-k" in err and len(err.strip().splitlines()) == 1


def test_missing_column_is_one_line_error(tmp_path, capsys):
    src = tmp_path / "summary.csv"
    _summary().drop(columns=["v_phi_mm_s"]).to_csv(src, index=False)
    code, _, err = _run(["fit", str(src), "--out", str(tmp_path / "o")], capsys)
    assert code == 2
    assert "v_phi_mm_s" in err and str(src) in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "fit.csv").exists()


def test_missing_file_and_empty_table(tmp_path, capsys):
    code, _, err = _run(["fit", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "not found" in err
    src = tmp_path / "empty.csv"
    pd.DataFrame(columns=INPUT).to_csv(src, index=False)
    code, _, err = _run(["fit", str(src), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "no usable runs" in err


def test_bad_rows_are_named_and_skipped(tmp_path, capsys):
    df = _summary().astype({"U_r_mm_s": object, "A_r_mm": object})
    df.loc[3, "U_r_mm_s"] = "fast"  # non-numeric -> CSV line 5
    df.loc[12, "A_r_mm"] = np.nan  # NaN -> line 14
    df.loc[25, "status"] = "error"  # failed run -> line 27
    src = tmp_path / "summary.csv"
    df.to_csv(src, index=False)
    out = tmp_path / "fit"
    code, _, err = _run(["fit", str(src), "--out", str(out), "--no-figures"], capsys)
    assert code == 0
    assert "non-numeric U_r_mm_s ('fast'): line 5 (run003)" in err
    assert "missing (NaN) A_r_mm: line 14 (run012)" in err
    assert "status is not ok: line 27 (run025)" in err
    forces = pd.read_csv(out / "forces.csv")
    assert len(forces) == 4 * 10 + 6 - 3
    assert not forces["run_id"].isin(["run003", "run012", "run025"]).any()
    fit = pd.read_csv(out / "fit.csv")
    assert abs(fit[fit["h_b_cm"] == 2.0].iloc[0]["phi"] - TRUE_PHI[2.0]) < PHI_TOL


def test_bed_without_advancing_run_is_reported_and_others_fitted(tmp_path, capsys):
    df = _summary()
    stuck = df["h_b_cm"] == 3.0
    df.loc[stuck, "U_r_mm_s"] = 0.0
    src = tmp_path / "summary.csv"
    df.to_csv(src, index=False)
    out = tmp_path / "fit"
    code, stdout, err = _run(["fit", str(src), "--out", str(out), "--no-figures"], capsys)
    assert code == 0
    assert "h_b=3 cm not fitted: no advancing run" in err
    first = int(np.flatnonzero(stuck.to_numpy())[0])
    assert f"line {first + 2} (run{first:03d})" in err
    fit = pd.read_csv(out / "fit.csv")
    bad = fit[fit["h_b_cm"] == 3.0].iloc[0]
    assert np.isnan(bad["phi"]) and "no advancing run" in bad["note"]
    for h_b in (1.0, 2.0):
        assert abs(fit[fit["h_b_cm"] == h_b].iloc[0]["phi"] - TRUE_PHI[h_b]) < PHI_TOL
    assert "h_b = 3 cm: not fitted" in stdout


def test_onset_without_a_usable_sweep(tmp_path, capsys):
    df = _summary()
    df = df[~((df["f_Hz"] == 5.0) & (df["A_r_mm"] < 2.5))]  # the sweep only has advancing runs
    src = tmp_path / "summary.csv"
    df.to_csv(src, index=False)
    code, _, err = _run(["fit", str(src), "--out", str(tmp_path / "o"), "--mu-k", "onset"], capsys)
    assert code == 2
    assert "no run that does not advance" in err  # the sweep's own problem, reported first
    assert "no B sweep has both a non-advancing and an advancing run" in err.splitlines()[-1]


def test_fit_from_python_with_a_dataframe_and_a_config_dict(tmp_path):
    cfg = load_config()
    cfg["model"]["mu_k"] = 0.004
    result = fitting.fit(_summary(), config=cfg)
    assert result.warnings == ()
    assert result.notes == ("ignored 1 row(s) whose kind is not backlit",)
    assert result.mu_k == 0.004 and result.mu_k_table is None
    assert list(result.fit.columns) == m.FIT_COLUMNS
    assert result.parameters["summary"] == "<DataFrame>" and result.inputs == ()
    assert not (tmp_path / "o").exists()  # fit() computes; only save() writes
    assert result.save(tmp_path / "o", figures=False) == tmp_path / "o"
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [
        "fit.csv",
        "forces.csv",
        "run.json",
    ]
    with pytest.raises(RobotrackError, match="lacks column"):
        fitting.fit(_summary().drop(columns=["B_mT"]))
    with pytest.raises(RobotrackError, match="--mu-k"):
        fitting.fit(_summary(), mu_k=-1)
    # skipped rows are warnings (named by row label for a DataFrame), kept in notes too
    df = _summary()
    df.loc[3, "status"] = "error"
    result = fitting.fit(df, config=cfg)
    assert result.warnings == ("skipped 1 row(s), status is not ok: row 3 (run003)",)
    assert result.warnings[0] in result.notes


def test_fit_error_carries_the_warnings_found_before():
    df = _summary()
    df.loc[df["kind"] == "backlit", "status"] = "error"
    with pytest.raises(fitting.FitError, match="no usable runs") as info:
        fitting.fit(df)
    assert len(info.value.warnings) == 1 and "status is not ok" in info.value.warnings[0]


@pytest.mark.parametrize("mu_k", [None, "onset"])
def test_api_save_and_command_write_identical_tables(tmp_path, capsys, mu_k):
    src = tmp_path / "summary.csv"
    df = _summary()
    df.loc[3, "U_r_mm_s"] = np.nan  # a skipped row: the same warning both ways
    df.to_csv(src, index=False)
    cli_out, api_out = tmp_path / "cli", tmp_path / "api"
    figures = mu_k == "onset"  # the figures once (they take seconds; the command's: above)
    argv = ["fit", str(src), "--out", str(cli_out), "--no-figures"]
    argv += [] if mu_k is None else ["--mu-k", mu_k]
    code, _, err = _run(argv, capsys)
    assert code == 0, err
    result = rt.fit(src, mu_k=mu_k)
    assert err == "".join(f"robotrack fit: {w}\n" for w in result.warnings) != ""
    result.save(api_out, figures=figures)
    names = ["fit.csv", "forces.csv"] + ([] if mu_k is None else ["mu_k.csv"])
    assert sorted(p.name for p in cli_out.glob("*.csv")) == sorted(names)
    for name in names:
        assert (api_out / name).read_bytes() == (cli_out / name).read_bytes(), name
    if figures:
        figs = sorted(p.name for p in (api_out / "figures").iterdir())
        assert figs == ["fig5_reynolds.png", "fig7_forces.png", "fig8_speeds.png"]
    else:
        assert not (api_out / "figures").exists()
    a, b = (json.loads((d / "run.json").read_text()) for d in (api_out, cli_out))
    assert a["parameters"] == {**b["parameters"], "figures": figures}
    assert a["results"] == b["results"]
    assert a["inputs"] == b["inputs"] and Path(a["inputs"][0]["path"]) == src.resolve()


def test_config_file_sets_mu_k_and_is_checksummed(tmp_path, capsys):
    src = tmp_path / "summary.csv"
    _summary().to_csv(src, index=False)
    toml = tmp_path / "lab.toml"
    toml.write_text("[model]\nmu_k = 0.003\n")
    out = tmp_path / "o"
    code, _, err = _run(
        ["fit", str(src), "--out", str(out), "--config", str(toml), "--no-figures"], capsys
    )
    assert code == 0, err
    assert np.allclose(pd.read_csv(out / "fit.csv")["mu_k"], 0.003)
    assert len(json.loads((out / "run.json").read_text())["inputs"]) == 2
    toml.write_text("[model]\nmu_k = -1\n")
    code, _, err = _run(["fit", str(src), "--out", str(out), "--config", str(toml)], capsys)
    assert code == 2 and "model.mu_k" in err


def test_plots_return_labelled_axes_even_for_an_unfitted_bed():
    import matplotlib.pyplot as plt

    from robotrack.plots import model as plots

    runs = _summary().query("kind == 'backlit'")
    runs.loc[runs["h_b_cm"] == 3.0, "U_r_mm_s"] = 0.0
    fit = m.fit_beds(runs, config=CFG)
    table = m.forces(runs, phi=dict(zip(fit["h_b_cm"], fit["phi"])), config=CFG)
    for func, ylabel in [
        (plots.plot_reynolds, "Re"),
        (plots.plot_forces, "(N)"),
        (plots.plot_speeds, "(mm/s)"),
    ]:
        for h_b in (None, 0.0, 1.0, 3.0):
            ax = func(table, h_b_cm=h_b)
            assert "(Hz)" in ax.get_xlabel() and ylabel in ax.get_ylabel()
            assert len(ax.lines) >= 2
            plt.close(ax.figure)
    _, ax = plt.subplots()
    assert plots.plot_speeds(table, h_b_cm=1.0, ax=ax) is ax
    plt.close(ax.figure)
