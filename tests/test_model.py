"""Force model: the paper's numbers, the equations against hand-written versions, the
force-balance solve against a root finder, and a fit round trip with known phi."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq

from robotrack import RobotrackError, load_config
from robotrack import model as m

# the paper's values (Biswas et al., Force Analysis) and how closely we reproduce them
W_B_PAPER_N = 6.2e-4
W_B_REL_TOL = 0.02
DISPLACED_PAPER_MG = 14.0
DISPLACED_TOL_MG = 0.5
MU_K_PAPER = 0.005  # quoted with one significant figure
MU_K_REL_TOL = 0.10
# hand-written formulas against the module (same equations, different code)
FORMULA_REL_TOL = 1e-10
# force-balance root against scipy's brentq on the force residual
SPEED_ABS_TOL_MM_S = 1e-7
# fit round trip
PHI_TOL = 0.005
COVERAGE_SIGMA = 2.0
COVERAGE_MIN = 0.85  # nominal 95 %; the bootstrap gives 88 %, the equal-error profile 82 %
ROUND_TRIP_SEEDS = 20
NOISE_REL = 0.02
TRUE_PHI = {1.0: 0.53, 2.0: 0.54, 3.0: 0.56}

CFG = load_config()
RHO_W = CFG["medium"]["water_density_kg_m3"]
RHO_G = CFG["medium"]["grain_density_kg_m3"]
ETA_W = CFG["medium"]["water_viscosity_mPa_s"] * 1e-3
D = CFG["robot"]["body_diameter_mm"] * 1e-3
D_M = CFG["robot"]["magnet_diameter_mm"] * 1e-3
G = CFG["model"]["gravity_m_s2"]


def _eta(phi):
    return ETA_W * (1.0 - phi / 0.63) ** (-2.5 * 0.63)


def _rho(phi):
    return (1.0 - phi) * RHO_W + phi * RHO_G


def _forces_by_hand(f, A_mm, U_mm, v_mm, phi, mu_k):
    """The issue's equations, literally (C_D evaluated from Re; U > 0 only)."""
    A, U, v = A_mm * 1e-3, U_mm * 1e-3, v_mm * 1e-3
    S = math.pi * D**2 / 4
    rho, eta = _rho(phi), _eta(phi)
    T = math.pi**2 * f**2 * rho * S * A**2 * (1 - (U / v) ** 2)
    re_head = rho * U * 2 * D / eta
    re_body = rho * (2 * math.pi * A * f) * 2 * D / eta
    D_h = 0.5 * (24 / re_head + 0.35) * RHO_W * (math.pi * D_M**2 / 4) * U**2
    D_b = 0.5 * (24 / re_body + 0.35) * rho * (2 * A * D) * U**2
    V_m = math.pi * D_M**2 * 2e-3 / 4
    D_s = mu_k * (77e-6 - RHO_W * V_m) * G
    return T, D_h, D_b, D_s, re_head, re_body


def _campaign(seed: int, n_per_bed: int = 12) -> pd.DataFrame:
    """Runs at known phi: f 2-16 Hz, A_r 2-6 mm, v_phi 100-300 mm/s, 2 % relative noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for h_b, phi in TRUE_PHI.items():
        f = rng.uniform(2.0, 16.0, n_per_bed)
        A = rng.uniform(2.0, 6.0, n_per_bed)
        v = rng.uniform(100.0, 300.0, n_per_bed)
        U = m.model_speed(f, A, v, phi=phi, config=CFG)
        U = U * (1.0 + NOISE_REL * rng.standard_normal(n_per_bed))
        rows.append(
            pd.DataFrame({"h_b_cm": h_b, "f_Hz": f, "A_r_mm": A, "v_phi_mm_s": v, "U_r_mm_s": U})
        )
    return pd.concat(rows, ignore_index=True)


# --- the paper's numbers ---------------------------------------------------------------------


def test_buoyant_weight_and_displaced_mass_match_the_paper():
    assert m.buoyant_weight(config=CFG) == pytest.approx(W_B_PAPER_N, rel=W_B_REL_TOL)
    assert m.displaced_mass_mg(config=CFG) == pytest.approx(
        DISPLACED_PAPER_MG, abs=DISPLACED_TOL_MG
    )
    # by hand: V_m = pi D_m^2 h_m / 4
    by_hand = (77e-6 - RHO_W * math.pi * D_M**2 * 2e-3 / 4) * G
    assert m.buoyant_weight(config=CFG) == pytest.approx(by_hand, rel=FORMULA_REL_TOL)


def test_mu_k_from_the_onset_at_5_hz_matches_the_paper():
    mu = float(m.mu_k_from_onset(5.0, 2.5, config=CFG))
    assert mu == pytest.approx(MU_K_PAPER, rel=MU_K_REL_TOL)
    T0 = math.pi**2 * 25 * RHO_W * (math.pi * D**2 / 4) * (2.5e-3) ** 2
    assert mu == pytest.approx(T0 / m.buoyant_weight(config=CFG), rel=FORMULA_REL_TOL)


@pytest.mark.parametrize("phi", [0.53, 0.54, 0.56])
def test_krieger_dougherty_viscosities(phi):
    by_hand = 1.0e-3 * (1.0 - phi / 0.63) ** (-1.575)
    assert float(m.medium_viscosity(phi, config=CFG)) == pytest.approx(by_hand, rel=FORMULA_REL_TOL)


def test_viscosity_domain():
    eta = m.medium_viscosity([0.0, 0.63, 0.7, -0.1], config=CFG)
    assert eta[0] == pytest.approx(ETA_W, rel=FORMULA_REL_TOL)
    assert np.isinf(eta[1]) and np.isinf(eta[2]) and np.isnan(eta[3])


# --- the equations against hand-written versions ---------------------------------------------


@pytest.mark.parametrize(
    ("f", "A", "U", "v", "phi"),
    [(5.0, 3.0, 20.0, 200.0, 0.0), (12.0, 2.2, 41.0, 260.0, 0.54), (3.0, 5.5, 4.0, 120.0, 0.56)],
)
def test_forces_and_reynolds_match_the_equations(f, A, U, v, phi):
    T, D_h, D_b, D_s, re_h, re_b = _forces_by_hand(f, A, U, v, phi, 0.005)
    kw = {"phi": phi, "config": CFG}
    assert float(m.thrust(f, A, U, v, **kw)) == pytest.approx(T, rel=FORMULA_REL_TOL)
    assert float(m.head_drag(U, **kw)) == pytest.approx(D_h, rel=FORMULA_REL_TOL)
    assert float(m.body_drag(f, A, U, **kw)) == pytest.approx(D_b, rel=FORMULA_REL_TOL)
    assert float(m.substrate_drag(mu_k=0.005, config=CFG)) == pytest.approx(
        D_s, rel=FORMULA_REL_TOL
    )
    assert float(m.reynolds_head(U, **kw)) == pytest.approx(re_h, rel=FORMULA_REL_TOL)
    assert float(m.reynolds_body(f, A, **kw)) == pytest.approx(re_b, rel=FORMULA_REL_TOL)
    assert float(m.drag_coefficient(re_h, config=CFG)) == pytest.approx(24 / re_h + 0.35)
    assert float(m.medium_density(phi, config=CFG)) == pytest.approx(_rho(phi))


def test_drags_vanish_smoothly_at_rest():
    U = np.array([0.0, 1e-9, 1e-6])
    D_h = m.head_drag(U, phi=0.55, config=CFG)
    assert D_h[0] == 0.0 and np.all(np.isfinite(D_h))
    # linear in U near 0: slope = 1/2 rho_w S_h 24 eta/(rho L_s)
    slope = 0.5 * RHO_W * math.pi * D_M**2 / 4 * 24 * _eta(0.55) / (_rho(0.55) * 2 * D)
    assert D_h[1] / 1e-12 == pytest.approx(slope, rel=1e-6)
    assert m.body_drag(5.0, 0.0, 10.0, config=CFG) > 0  # A_r = 0: the viscous part stays finite
    assert m.body_drag(5.0, 3.0, 0.0, config=CFG) == 0.0


def test_euler_bernoulli_phase_velocity():
    E, rho_r = 0.35e6, 980.0
    I_, A_ = math.pi * D**4 / 64, math.pi * D**2 / 4
    f = np.array([2.0, 5.0, 16.0])
    by_hand = (E * I_ / (rho_r * A_)) ** 0.25 * np.sqrt(2 * math.pi * f) * 1e3
    np.testing.assert_allclose(
        m.v_phi_euler_bernoulli(f, config=CFG), by_hand, rtol=FORMULA_REL_TOL
    )


def test_cross_section():
    assert float(m.cross_section_m2(1.63)) == pytest.approx(math.pi * D**2 / 4, rel=FORMULA_REL_TOL)


# --- force balance -----------------------------------------------------------------------------


def _residual(U, f, A, v, phi, mu_k):
    kw = {"phi": phi, "config": CFG}
    return (
        m.thrust(f, A, U, v, **kw)
        - m.head_drag(U, **kw)
        - m.body_drag(f, A, U, **kw)
        - m.substrate_drag(mu_k=mu_k, config=CFG)
    )


def test_model_speed_matches_a_root_finder(rng):
    n = 40
    f, A = rng.uniform(1.0, 18.0, n), rng.uniform(0.5, 7.0, n)
    v, phi = rng.uniform(80.0, 350.0, n), rng.uniform(0.0, 0.6, n)
    U = m.model_speed(f, A, v, phi=phi, config=CFG, mu_k=0.005)
    assert U.shape == (n,)
    moving = 0
    for i in range(n):
        args = (f[i], A[i], v[i], phi[i], 0.005)
        r0 = float(_residual(0.0, *args))
        if r0 <= 0:
            assert U[i] == 0.0
            continue
        moving += 1
        # the residual decreases on [0, v_phi): one root, which brentq finds independently
        grid = np.linspace(0.0, v[i] * (1 - 1e-9), 200)
        assert np.all(np.diff(_residual(grid, *args)) < 0)
        root = brentq(
            lambda x, a=args: float(_residual(x, *a)), 0.0, v[i] * (1 - 1e-12), xtol=1e-12
        )
        assert U[i] == pytest.approx(root, abs=SPEED_ABS_TOL_MM_S)
        assert 0 < U[i] < v[i]
    assert moving > n // 2


def test_model_speed_zero_below_onset_and_nan_in_nan_out():
    W_b = m.buoyant_weight(config=CFG)
    # the amplitude at which T_r(0) = D_s at 5 Hz with mu_k = 0.005
    S = math.pi * D**2 / 4
    A_on = math.sqrt(0.005 * W_b / (math.pi**2 * 25 * RHO_W * S)) * 1e3
    U = m.model_speed(5.0, [0.5 * A_on, 0.999 * A_on, 1.00001 * A_on, np.nan], 200.0, config=CFG)
    assert U[0] == 0.0 and U[1] == 0.0
    assert 0.0 < U[2] < 0.01  # continuous at the onset
    assert np.isnan(U[3])
    assert m.model_speed(5.0, 3.0, 200.0, mu_k=0.0, config=CFG) > m.model_speed(
        5.0, 3.0, 200.0, mu_k=0.005, config=CFG
    )


def test_model_speed_broadcasts_phi_against_runs():
    phi = np.array([0.0, 0.5, 0.6])
    U = m.model_speed([6.0, 8.0, 12.0, 16.0], 3.0, 200.0, phi=phi[:, None], config=CFG)
    assert U.shape == (3, 4)
    assert np.all(np.diff(U, axis=0) < 0)  # more viscous, slower
    assert m.model_speed(8.0, 3.0, 200.0, phi=0.63, config=CFG) == 0.0


def test_drag_coefficients_come_from_the_config():
    cfg = {**CFG, "model": {**CFG["model"], "drag_viscous_coeff": 0.0}}
    U = 30.0
    by_hand = 0.5 * 0.35 * RHO_W * math.pi * D_M**2 / 4 * (U * 1e-3) ** 2
    assert float(m.head_drag(U, config=cfg)) == pytest.approx(by_hand, rel=FORMULA_REL_TOL)


# --- onset ---------------------------------------------------------------------------------------


def test_onset_amplitude_and_its_failures():
    A = [1.5, 2.0, 2.4, 2.6, 3.0]
    U = [0.0, 0.1, 0.3, 2.0, 5.0]
    assert m.onset_amplitude(A, U, config=CFG) == pytest.approx(2.5)
    with pytest.raises(RobotrackError, match="no run that advances"):
        m.onset_amplitude(A, [0.0] * 5, config=CFG)
    with pytest.raises(RobotrackError, match="no run that does not advance"):
        m.onset_amplitude(A, [1.0] * 5, config=CFG)


def test_onset_table_per_sweep():
    runs = pd.DataFrame(
        {
            "h_b_cm": [0.0] * 4 + [1.0] * 3,
            "f_Hz": [5.0] * 4 + [5.0] * 3,
            "B_mT": [1, 2, 3, 4, 1, 2, 3],
            "A_r_mm": [1.5, 2.4, 2.6, 3.0, 1.0, 1.2, 1.4],
            "U_r_mm_s": [0.0, 0.2, 3.0, 6.0, 0.0, 0.0, 0.1],
        }
    )
    table = m.mu_k_onset_table(runs, config=CFG)
    assert list(table.columns) == m.MU_K_COLUMNS
    water = table[table["h_b_cm"] == 0].iloc[0]
    assert water["A_on_mm"] == pytest.approx(2.5)
    assert water["mu_k"] == pytest.approx(float(m.mu_k_from_onset(5.0, 2.5, config=CFG)))
    bed = table[table["h_b_cm"] == 1].iloc[0]
    assert np.isnan(bed["mu_k"]) and "no run that advances" in bed["note"]


# --- fit -------------------------------------------------------------------------------------------


def test_fit_round_trip_recovers_phi_with_honest_uncertainty():
    covered, total, worst = 0, 0, 0.0
    for seed in range(ROUND_TRIP_SEEDS):
        fit = m.fit_beds(_campaign(seed), config=CFG)
        for h_b, phi in TRUE_PHI.items():
            row = fit[fit["h_b_cm"] == h_b].iloc[0]
            assert row["fitted"] and row["note"] == ""
            err = abs(row["phi"] - phi)
            worst = max(worst, err)
            assert err < PHI_TOL, (seed, h_b, row["phi"])
            assert 0 < row["phi_err"] < PHI_TOL
            assert row["phi_lo"] < row["phi"] < row["phi_hi"]
            covered += err <= COVERAGE_SIGMA * row["phi_err"]
            total += 1
    assert covered / total >= COVERAGE_MIN, (covered, total)


def test_fit_is_the_global_minimum_of_the_sum_of_squares():
    runs = _campaign(101)
    bed = runs[runs["h_b_cm"] == 2.0]
    args = [bed[c].to_numpy() for c in ("f_Hz", "A_r_mm", "v_phi_mm_s", "U_r_mm_s")]
    r = m.fit_phi(*args, config=CFG)
    dense = np.linspace(0.0, 0.63, 20001, endpoint=False)
    U = m.model_speed(args[0], args[1], args[2], phi=dense[:, None], config=CFG)
    sse = np.sum((U - args[3]) ** 2, axis=1)
    assert r["sse_mm2_s2"] <= sse.min() + 1e-9
    assert abs(r["phi"] - dense[np.argmin(sse)]) < 1e-4
    # same seed, same answer
    assert m.fit_phi(*args, config=CFG) == r


def test_fit_reports_a_bed_that_cannot_be_fitted():
    runs = _campaign(7)
    stuck = runs["h_b_cm"] == 2.0
    runs.loc[stuck, "U_r_mm_s"] = 0.1  # no advancing run in that bed
    fit = m.fit_beds(runs, config=CFG)
    row = fit[fit["h_b_cm"] == 2.0].iloc[0]
    assert np.isnan(row["phi"]) and not row["fitted"] and "no advancing run" in row["note"]
    for h_b in (1.0, 3.0):
        assert abs(fit[fit["h_b_cm"] == h_b].iloc[0]["phi"] - TRUE_PHI[h_b]) < PHI_TOL


def test_water_is_phi_zero_not_fitted_and_forces_use_the_fitted_phi():
    runs = _campaign(3)
    water = runs[runs["h_b_cm"] == 1.0].assign(h_b_cm=0.0)
    water["U_r_mm_s"] = m.model_speed(
        water["f_Hz"], water["A_r_mm"], water["v_phi_mm_s"], config=CFG
    )
    runs = pd.concat([water, runs], ignore_index=True)
    fit = m.fit_beds(runs, config=CFG)
    assert list(fit.columns) == m.FIT_COLUMNS
    w = fit[fit["h_b_cm"] == 0].iloc[0]
    assert w["phi"] == 0 and not w["fitted"] and w["rms_residual_mm_s"] < 1e-9
    phi = dict(zip(fit["h_b_cm"], fit["phi"]))
    table = m.forces(runs, phi=phi, config=CFG)
    assert set(m.FORCE_COLUMNS) <= set(table.columns) and len(table) == len(runs)
    one = table.iloc[-1]
    T, D_h, D_b, D_s, re_h, re_b = _forces_by_hand(
        one["f_Hz"], one["A_r_mm"], one["U_r_mm_s"], one["v_phi_mm_s"], phi[3.0], 0.005
    )
    assert one["T_r_N"] == pytest.approx(T, rel=FORMULA_REL_TOL)
    assert one["D_h_N"] == pytest.approx(D_h, rel=FORMULA_REL_TOL)
    assert one["Re_body"] == pytest.approx(re_b, rel=FORMULA_REL_TOL)
    assert one["eta_m_mPa_s"] == pytest.approx(_eta(phi[3.0]) * 1e3, rel=FORMULA_REL_TOL)
