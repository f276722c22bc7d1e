"""Force model: Lighthill thrust against head, body and substrate drag (the paper's Force Analysis).

Every function is pure and vectorised over numpy arrays (inputs broadcast against each other).

Units
-----
At the public boundary lengths are in **mm**, speeds in **mm/s** and frequencies in **Hz**
(the units of the tracking tables); everything is converted to SI inside, and the results are
in SI: forces in **N**, viscosities in **Pa s**, densities in **kg/m^3**, areas in **m^2**;
Reynolds numbers, drag coefficients, volume fractions and friction coefficients are
dimensionless. Model speeds are returned in **mm/s**. Function names carry the unit where it is
not one of these (``cross_section_m2``, ``displaced_mass_mg``).

Equations (conventions fixed by issue 5)
----------------------------------------
- ``S = pi d^2/4``; thrust ``T_r = pi^2 f^2 rho S A_r^2 [1 - (U/v_phi)^2]``.
- ``eta_m = eta_w (1 - phi/phi_c)^(-2.5 phi_c)`` (Krieger-Dougherty), ``rho = (1-phi) rho_w + phi rho_g``.
- ``Re_head = rho U L_s/eta_m``, ``Re_body = rho (2 pi A_r f) L_s/eta_m``, ``L_s = k d`` (``k`` =
  ``model.reynolds_length_diameters``, 2).
- ``C_D(Re) = a/Re + b`` (``a`` = ``model.drag_viscous_coeff`` = 24, ``b`` =
  ``model.drag_inertial_coeff`` = 0.35).
- ``D_h = 1/2 C_D(Re_head) rho_w S_h U^2``, ``S_h = pi D_m^2/4``;
  ``D_b = 1/2 C_D(Re_body) rho S' U^2``, ``S' = 2 A_r d``; ``D_s = mu_k W_b``,
  ``W_b = (m_m - rho_w V_m) g``, ``V_m = pi D_m^2 h_m/4``.

The drags are evaluated in the algebraically equivalent form that never divides by a speed:
``D_h = 1/2 rho_w S_h (a eta_m |U|/(rho L_s) + b U^2)`` and
``D_b = 1/2 U^2 (a eta_m d/(pi f L_s) + 2 b rho A_r d)``, so they vanish smoothly at ``U = 0``
(and ``D_b`` stays finite at ``A_r = 0``).

Force balance
-------------
``T_r(U) - D_h(U) - D_b(U) - D_s`` is, with these forms, *exactly* a downward parabola in ``U``
for ``U >= 0``: ``e - alpha U - c U^2`` with ``e = T_r(0) - D_s``,
``alpha = 1/2 a rho_w S_h eta_m/(rho L_s) >= 0`` and
``c = T_r(0)/v_phi^2 + 1/2 b rho_w S_h + D_b/U^2 >= 0``. It is strictly decreasing on
``[0, v_phi)`` and negative at ``v_phi``, so there is exactly one root there when ``e > 0`` and
none otherwise; :func:`model_speed` takes that root in closed form
(``U = 2 e/(alpha + sqrt(alpha^2 + 4 c e))``, free of cancellation) and returns 0 where
``T_r(0) <= D_s``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from .config import resolve_config
from .errors import RobotrackError

__all__ = [
    "FIT_COLUMNS",
    "FORCE_COLUMNS",
    "MU_K_COLUMNS",
    "body_drag",
    "buoyant_weight",
    "cross_section_m2",
    "displaced_mass_mg",
    "drag_coefficient",
    "fit_beds",
    "fit_phi",
    "forces",
    "head_drag",
    "medium_density",
    "medium_viscosity",
    "model_speed",
    "mu_k_from_onset",
    "mu_k_onset_table",
    "onset_amplitude",
    "reynolds_body",
    "reynolds_head",
    "substrate_drag",
    "thrust",
    "v_phi_euler_bernoulli",
]

_MM = 1e-3  # m per mm
_MG = 1e-6  # kg per mg
_MPA_S = 1e-3  # Pa s per mPa s

#: Columns :func:`forces` adds to a run table (units in the names; Re dimensionless).
FORCE_COLUMNS = [
    "phi",
    "eta_m_mPa_s",
    "rho_m_kg_m3",
    "T_r_N",
    "D_h_N",
    "D_b_N",
    "D_s_N",
    "Re_head",
    "Re_body",
    "U_model_mm_s",
    "v_phi_eb_mm_s",
]

#: Columns of the per-bed fit table (:func:`fit_beds`).
FIT_COLUMNS = [
    "h_b_cm",
    "phi",
    "phi_err",
    "eta_m_mPa_s",
    "n_runs",
    "rms_residual_mm_s",
    "phi_lo",
    "phi_hi",
    "phi_err_profile",
    "eta_m_lo_mPa_s",
    "eta_m_hi_mPa_s",
    "rho_m_kg_m3",
    "Re_head_mean",
    "Re_body_mean",
    "mu_k",
    "fitted",
    "note",
]

#: Columns of the onset table (:func:`mu_k_onset_table`).
MU_K_COLUMNS = ["f_Hz", "A_on_mm", "mu_k", "h_b_cm", "n_runs", "A_stop_mm", "A_go_mm", "note"]


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------


def _config(config: Mapping[str, Any] | str | os.PathLike | None) -> Mapping[str, Any]:
    """The nested config dict: ``None`` -> default, a path -> loaded, a mapping -> as is."""
    return resolve_config(config, validate=False)  # called per function: no re-validation


def _si(config: Mapping[str, Any] | str | os.PathLike | None) -> dict[str, float]:
    """The model's constants in SI units, from the config."""
    cfg = _config(config)
    robot, medium, model = cfg["robot"], cfg["medium"], cfg["model"]
    d = float(robot["body_diameter_mm"]) * _MM
    return {
        "d": d,
        "D_m": float(robot["magnet_diameter_mm"]) * _MM,
        "h_m": float(robot["magnet_height_mm"]) * _MM,
        "m_m": float(robot["magnet_mass_mg"]) * _MG,
        "E": float(robot["youngs_modulus_MPa"]) * 1e6,
        "rho_r": float(robot["body_density_kg_m3"]),
        "rho_w": float(medium["water_density_kg_m3"]),
        "eta_w": float(medium["water_viscosity_mPa_s"]) * _MPA_S,
        "rho_g": float(medium["grain_density_kg_m3"]),
        "phi_c": float(medium["phi_c"]),
        "mu_k": float(model["mu_k"]),
        "g": float(model["gravity_m_s2"]),
        "a": float(model["drag_viscous_coeff"]),
        "b": float(model["drag_inertial_coeff"]),
        "L_s": float(model["reynolds_length_diameters"]) * d,
        "onset": float(model["onset_speed_mm_s"]),
    }


def _arr(x: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(x, dtype=float)


# --------------------------------------------------------------------------------------------
# geometry and medium
# --------------------------------------------------------------------------------------------


def cross_section_m2(d_mm: ArrayLike) -> NDArray[np.float64]:
    """Circular cross-section ``pi d^2/4``.

    Parameters
    ----------
    d_mm : array_like
        Diameter, mm.

    Returns
    -------
    ndarray
        Area, m^2.
    """
    d = _arr(d_mm) * _MM
    return np.pi * d**2 / 4.0


def medium_viscosity(phi: ArrayLike, *, config=None) -> NDArray[np.float64]:
    """Krieger-Dougherty viscosity ``eta_w (1 - phi/phi_c)^(-2.5 phi_c)``.

    Parameters
    ----------
    phi : array_like
        Volume fraction (dimensionless), ``0 <= phi < phi_c``; 0 is water.
    config : dict or path, optional
        Configuration (``medium.water_viscosity_mPa_s``, ``medium.phi_c``); default when None.

    Returns
    -------
    ndarray
        Viscosity, Pa s; ``inf`` where ``phi >= phi_c``, NaN where ``phi < 0``.
    """
    p = _si(config)
    return _viscosity(_arr(phi), p)


def _viscosity(phi: NDArray[np.float64], p: Mapping[str, float]) -> NDArray[np.float64]:
    phi_c = p["phi_c"]
    base = 1.0 - phi / phi_c
    with np.errstate(divide="ignore", invalid="ignore"):
        eta = p["eta_w"] * np.power(np.where(base > 0, base, 1.0), -2.5 * phi_c)
    eta = np.where(base > 0, eta, np.inf)
    return np.where(phi < 0, np.nan, eta)


def medium_density(phi: ArrayLike, *, config=None) -> NDArray[np.float64]:
    """Suspension density ``(1 - phi) rho_w + phi rho_g``.

    Parameters
    ----------
    phi : array_like
        Volume fraction (dimensionless).
    config : dict or path, optional
        Configuration; default when None.

    Returns
    -------
    ndarray
        Density, kg/m^3.
    """
    p = _si(config)
    return _density(_arr(phi), p)


def _density(phi: NDArray[np.float64], p: Mapping[str, float]) -> NDArray[np.float64]:
    return (1.0 - phi) * p["rho_w"] + phi * p["rho_g"]


def reynolds_head(U_mm_s: ArrayLike, *, phi: ArrayLike = 0.0, config=None) -> NDArray[np.float64]:
    """Head Reynolds number ``rho U L_s/eta_m`` (``L_s`` = ``reynolds_length_diameters`` x d).

    Parameters
    ----------
    U_mm_s : array_like
        Swimming speed, mm/s (its magnitude is used).
    phi : array_like
        Volume fraction (dimensionless).
    config : dict or path, optional
        Configuration; default when None.

    Returns
    -------
    ndarray
        Re (dimensionless).
    """
    p = _si(config)
    phi = _arr(phi)
    return _density(phi, p) * np.abs(_arr(U_mm_s)) * _MM * p["L_s"] / _viscosity(phi, p)


def reynolds_body(
    f_hz: ArrayLike, A_r_mm: ArrayLike, *, phi: ArrayLike = 0.0, config=None
) -> NDArray[np.float64]:
    """Body Reynolds number ``rho (2 pi A_r f) L_s/eta_m`` (lateral tail speed).

    Parameters
    ----------
    f_hz : array_like
        Oscillation frequency, Hz.
    A_r_mm : array_like
        Stroke (tail) amplitude, mm.
    phi : array_like
        Volume fraction (dimensionless).
    config : dict or path, optional
        Configuration; default when None.

    Returns
    -------
    ndarray
        Re (dimensionless).
    """
    p = _si(config)
    phi = _arr(phi)
    u_body = 2.0 * np.pi * np.abs(_arr(A_r_mm)) * _MM * _arr(f_hz)
    return _density(phi, p) * u_body * p["L_s"] / _viscosity(phi, p)


def drag_coefficient(Re: ArrayLike, *, config=None) -> NDArray[np.float64]:
    """Drag coefficient ``C_D = a/Re + b`` (``a`` = 24, ``b`` = 0.35 by default).

    Parameters
    ----------
    Re : array_like
        Reynolds number (dimensionless); ``Re = 0`` gives ``inf``.
    config : dict or path, optional
        Configuration (``model.drag_viscous_coeff``, ``model.drag_inertial_coeff``).

    Returns
    -------
    ndarray
        C_D (dimensionless).
    """
    p = _si(config)
    Re = _arr(Re)
    with np.errstate(divide="ignore"):
        return p["a"] / Re + p["b"]


# --------------------------------------------------------------------------------------------
# forces
# --------------------------------------------------------------------------------------------


def thrust(
    f_hz: ArrayLike,
    A_r_mm: ArrayLike,
    U_mm_s: ArrayLike,
    v_phi_mm_s: ArrayLike,
    *,
    phi: ArrayLike = 0.0,
    config=None,
) -> NDArray[np.float64]:
    """Lighthill thrust at the tail ``pi^2 f^2 rho S A_r^2 [1 - (U/v_phi)^2]``.

    Parameters
    ----------
    f_hz : array_like
        Oscillation frequency, Hz.
    A_r_mm : array_like
        Stroke amplitude, mm.
    U_mm_s : array_like
        Swimming speed, mm/s (0 gives the thrust at rest).
    v_phi_mm_s : array_like
        Phase velocity of the body wave, mm/s (``inf`` allowed).
    phi : array_like
        Volume fraction of the medium (dimensionless); sets ``rho``.
    config : dict or path, optional
        Configuration (``robot.body_diameter_mm`` ...); default when None.

    Returns
    -------
    ndarray
        Thrust, N.
    """
    p = _si(config)
    return _thrust(_arr(f_hz), _arr(A_r_mm), _arr(U_mm_s), _arr(v_phi_mm_s), _arr(phi), p)


def _thrust0(f, A_mm, phi, p) -> NDArray[np.float64]:
    S = np.pi * p["d"] ** 2 / 4.0
    return np.pi**2 * f**2 * _density(phi, p) * S * (A_mm * _MM) ** 2


def _thrust(f, A_mm, U_mm, v_mm, phi, p) -> NDArray[np.float64]:
    return _thrust0(f, A_mm, phi, p) * (1.0 - (U_mm / v_mm) ** 2)


def _head_alpha_beta(phi, p) -> tuple[NDArray[np.float64], float]:
    """``D_h = alpha |U| + beta U^2`` (U in m/s): alpha in N s/m, beta in N s^2/m^2."""
    S_h = np.pi * p["D_m"] ** 2 / 4.0
    alpha = 0.5 * p["rho_w"] * S_h * p["a"] * _viscosity(phi, p) / (_density(phi, p) * p["L_s"])
    beta = 0.5 * p["rho_w"] * S_h * p["b"]
    return alpha, beta


def _body_gamma(f, A_mm, phi, p) -> NDArray[np.float64]:
    """``D_b = gamma U^2`` (U in m/s), gamma in N s^2/m^2; ``a/Re`` term written without Re."""
    d, A = p["d"], np.abs(A_mm) * _MM
    f = np.asarray(f, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        visc = np.where(
            f > 0,
            p["a"] * _viscosity(phi, p) * d / (np.pi * np.where(f > 0, f, 1.0) * p["L_s"]),
            np.inf,
        )
    return 0.5 * (visc + 2.0 * p["b"] * _density(phi, p) * A * d)


def head_drag(U_mm_s: ArrayLike, *, phi: ArrayLike = 0.0, config=None) -> NDArray[np.float64]:
    """Head drag ``1/2 C_D(Re_head) rho_w S_h U^2``, ``S_h = pi D_m^2/4``.

    Evaluated as ``1/2 rho_w S_h (a eta_m |U|/(rho L_s) + b U^2)``, which is the same for
    ``U > 0`` and goes to 0 linearly (no singularity) as ``U -> 0``.

    Parameters
    ----------
    U_mm_s : array_like
        Swimming speed, mm/s.
    phi : array_like
        Volume fraction (dimensionless).
    config : dict or path, optional
        Configuration; default when None.

    Returns
    -------
    ndarray
        Drag magnitude, N (>= 0).
    """
    p = _si(config)
    U = np.abs(_arr(U_mm_s)) * _MM
    alpha, beta = _head_alpha_beta(_arr(phi), p)
    return alpha * U + beta * U**2


def body_drag(
    f_hz: ArrayLike, A_r_mm: ArrayLike, U_mm_s: ArrayLike, *, phi: ArrayLike = 0.0, config=None
) -> NDArray[np.float64]:
    """Body drag ``1/2 C_D(Re_body) rho S' U^2``, ``S' = 2 A_r d``.

    Evaluated as ``1/2 U^2 (a eta_m d/(pi f L_s) + 2 b rho A_r d)`` (``A_r`` cancels in the
    viscous part), the same value for ``A_r, f > 0``.

    Parameters
    ----------
    f_hz : array_like
        Oscillation frequency, Hz.
    A_r_mm : array_like
        Stroke amplitude, mm.
    U_mm_s : array_like
        Swimming speed, mm/s.
    phi : array_like
        Volume fraction (dimensionless).
    config : dict or path, optional
        Configuration; default when None.

    Returns
    -------
    ndarray
        Drag magnitude, N (>= 0; 0 at ``U = 0``).
    """
    p = _si(config)
    U = _arr(U_mm_s) * _MM
    gamma = _body_gamma(_arr(f_hz), _arr(A_r_mm), _arr(phi), p)
    with np.errstate(invalid="ignore"):
        return np.where(U == 0, 0.0, gamma * U**2)


def displaced_mass_mg(*, config=None) -> float:
    """Mass of water displaced by the magnet ``rho_w V_m``, ``V_m = pi D_m^2 h_m/4``, in mg."""
    p = _si(config)
    return p["rho_w"] * np.pi * p["D_m"] ** 2 * p["h_m"] / 4.0 / _MG


def buoyant_weight(*, config=None) -> float:
    """Buoyant weight of the magnet ``W_b = (m_m - rho_w V_m) g``.

    Parameters
    ----------
    config : dict or path, optional
        Configuration (``robot.magnet_*``, ``medium.water_density_kg_m3``,
        ``model.gravity_m_s2``); default when None.

    Returns
    -------
    float
        W_b, N.
    """
    p = _si(config)
    return _buoyant_weight(p)


def _buoyant_weight(p: Mapping[str, float]) -> float:
    V_m = np.pi * p["D_m"] ** 2 * p["h_m"] / 4.0
    return (p["m_m"] - p["rho_w"] * V_m) * p["g"]


def substrate_drag(*, mu_k: ArrayLike | None = None, config=None) -> NDArray[np.float64]:
    """Substrate (friction) drag ``D_s = mu_k W_b``.

    Parameters
    ----------
    mu_k : array_like, optional
        Kinetic friction coefficient (dimensionless); ``model.mu_k`` when None.
    config : dict or path, optional
        Configuration; default when None.

    Returns
    -------
    ndarray
        D_s, N.
    """
    p = _si(config)
    mu = p["mu_k"] if mu_k is None else _arr(mu_k)
    return np.asarray(mu * _buoyant_weight(p), dtype=float)


def v_phi_euler_bernoulli(f_hz: ArrayLike, *, config=None) -> NDArray[np.float64]:
    """Euler-Bernoulli phase velocity ``(E I/(rho_r A))^(1/4) sqrt(2 pi f)``.

    ``I = pi d^4/64`` and ``A = pi d^2/4`` for the body diameter ``d``.

    Parameters
    ----------
    f_hz : array_like
        Oscillation frequency, Hz.
    config : dict or path, optional
        Configuration (``robot.youngs_modulus_MPa``, ``robot.body_density_kg_m3``,
        ``robot.body_diameter_mm``); default when None.

    Returns
    -------
    ndarray
        Phase velocity, mm/s.
    """
    p = _si(config)
    d = p["d"]
    inertia = np.pi * d**4 / 64.0
    area = np.pi * d**2 / 4.0
    f = _arr(f_hz)
    with np.errstate(invalid="ignore"):
        v = (p["E"] * inertia / (p["rho_r"] * area)) ** 0.25 * np.sqrt(2.0 * np.pi * f)
    return v / _MM


# --------------------------------------------------------------------------------------------
# force balance
# --------------------------------------------------------------------------------------------


def model_speed(
    f_hz: ArrayLike,
    A_r_mm: ArrayLike,
    v_phi_mm_s: ArrayLike,
    *,
    phi: ArrayLike = 0.0,
    config=None,
    mu_k: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Speed solving ``T_r(U) = D_h(U) + D_b(U) + D_s`` on ``0 <= U < v_phi``.

    The balance is a strictly decreasing function of ``U`` on ``[0, v_phi)`` (see the module
    docstring), so the root is unique and is taken in closed form; ``U = 0`` where
    ``T_r(0) <= D_s`` (no forward motion).

    Parameters
    ----------
    f_hz : array_like
        Oscillation frequency, Hz.
    A_r_mm : array_like
        Stroke amplitude, mm.
    v_phi_mm_s : array_like
        Phase velocity, mm/s (> 0; ``inf`` allowed).
    phi : array_like
        Volume fraction of the medium (dimensionless), ``0 <= phi < phi_c``; broadcasts against
        the other inputs (e.g. ``phi[:, None]`` against runs).
    config : dict or path, optional
        Configuration; default when None.
    mu_k : array_like, optional
        Friction coefficient (dimensionless); ``model.mu_k`` when None.

    Returns
    -------
    ndarray
        Model speed, mm/s; NaN where an input is NaN.
    """
    p = _si(config)
    mu = p["mu_k"] if mu_k is None else _arr(mu_k)
    return _model_speed(_arr(f_hz), _arr(A_r_mm), _arr(v_phi_mm_s), _arr(phi), mu, p)


def _model_speed(f, A_mm, v_mm, phi, mu, p) -> NDArray[np.float64]:
    T0 = _thrust0(f, A_mm, phi, p)
    D_s = mu * _buoyant_weight(p)
    alpha, beta = _head_alpha_beta(phi, p)
    gamma = _body_gamma(f, A_mm, phi, p)
    v = v_mm * _MM
    e = T0 - D_s
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        c = T0 / v**2 + beta + gamma
        root = 2.0 * e / (alpha + np.sqrt(alpha**2 + 4.0 * c * np.where(e > 0, e, 0.0)))
        U = np.where(e > 0, root, 0.0) / _MM
    bad = np.isnan(e) | np.isnan(c) | np.isnan(alpha) | np.isnan(v)
    return np.where(bad, np.nan, U)


# --------------------------------------------------------------------------------------------
# per-run force table
# --------------------------------------------------------------------------------------------


def _phi_per_row(runs: pd.DataFrame, phi) -> NDArray[np.float64]:
    if isinstance(phi, Mapping):
        if "h_b_cm" not in runs.columns:
            raise RobotrackError("a phi per bed needs an h_b_cm column")
        beds = runs["h_b_cm"].to_numpy(dtype=float)
        out = np.array([phi.get(b, 0.0 if b == 0 else np.nan) for b in beds], dtype=float)
        return out
    return np.broadcast_to(_arr(phi), (len(runs),)).astype(float)


def forces(
    runs: pd.DataFrame,
    *,
    phi: ArrayLike | Mapping[float, float] = 0.0,
    config=None,
    mu_k: ArrayLike | None = None,
) -> pd.DataFrame:
    """Forces, Reynolds numbers and model speed for each run (the paper's Figs. 5, 7 and 8).

    Forces and Reynolds numbers are evaluated at the **measured** speed ``U_r_mm_s`` (as in the
    paper's Fig. 7); ``U_model_mm_s`` is the force-balance speed (:func:`model_speed`).

    Parameters
    ----------
    runs : DataFrame
        One row per run with ``f_Hz`` (Hz), ``A_r_mm`` (mm), ``v_phi_mm_s`` and ``U_r_mm_s``
        (mm/s); ``h_b_cm`` (cm) when ``phi`` is a mapping. Other columns pass through.
    phi : float, array_like or mapping
        Volume fraction: one value, one per row, or ``{h_b_cm: phi}`` (water, ``h_b_cm = 0``,
        defaults to 0; a bed missing from the mapping gets NaN).
    config : dict or path, optional
        Configuration; default when None.
    mu_k : float, optional
        Friction coefficient (dimensionless); ``model.mu_k`` when None.

    Returns
    -------
    DataFrame
        ``runs`` plus :data:`FORCE_COLUMNS`: ``phi``, ``eta_m_mPa_s``, ``rho_m_kg_m3``,
        ``T_r_N``, ``D_h_N``, ``D_b_N``, ``D_s_N`` (N), ``Re_head``, ``Re_body``
        (dimensionless), ``U_model_mm_s`` and ``v_phi_eb_mm_s`` (mm/s).
    """
    cfg = _config(config)
    p = _si(cfg)
    mu = p["mu_k"] if mu_k is None else float(mu_k)
    out = runs.copy()
    ph = _phi_per_row(runs, phi)
    f = runs["f_Hz"].to_numpy(dtype=float)
    A = runs["A_r_mm"].to_numpy(dtype=float)
    v = runs["v_phi_mm_s"].to_numpy(dtype=float)
    U = runs["U_r_mm_s"].to_numpy(dtype=float)
    out["phi"] = ph
    out["eta_m_mPa_s"] = _viscosity(ph, p) / _MPA_S
    out["rho_m_kg_m3"] = _density(ph, p)
    out["T_r_N"] = _thrust(f, A, U, v, ph, p)
    out["D_h_N"] = head_drag(U, phi=ph, config=cfg)
    out["D_b_N"] = body_drag(f, A, U, phi=ph, config=cfg)
    out["D_s_N"] = np.full(len(runs), mu * _buoyant_weight(p))
    out["Re_head"] = reynolds_head(U, phi=ph, config=cfg)
    out["Re_body"] = reynolds_body(f, A, phi=ph, config=cfg)
    out["U_model_mm_s"] = _model_speed(f, A, v, ph, mu, p)
    out["v_phi_eb_mm_s"] = v_phi_euler_bernoulli(f, config=cfg)
    return out


# --------------------------------------------------------------------------------------------
# friction from the onset of motion
# --------------------------------------------------------------------------------------------


def _onset_bounds(A_r_mm, U_r_mm_s, threshold_mm_s: float) -> tuple[float, float]:
    A = _arr(A_r_mm).ravel()
    U = _arr(U_r_mm_s).ravel()
    ok = np.isfinite(A) & np.isfinite(U)
    A, U = A[ok], U[ok]
    go = U >= threshold_mm_s
    if not np.any(~go):
        raise RobotrackError(
            f"no run that does not advance (every U_r >= {threshold_mm_s:g} mm/s): "
            "the onset amplitude is below the smallest A_r of the sweep"
        )
    if not np.any(go):
        raise RobotrackError(
            f"no run that advances (every U_r < {threshold_mm_s:g} mm/s): "
            "the onset amplitude is above the largest A_r of the sweep"
        )
    return float(np.max(A[~go])), float(np.min(A[go]))


def onset_amplitude(
    A_r_mm: ArrayLike, U_r_mm_s: ArrayLike, *, threshold_mm_s: float | None = None, config=None
) -> float:
    """Onset stroke amplitude of a B sweep at one frequency.

    The mean of the largest ``A_r`` of a run that does not advance (``U_r < threshold``) and
    the smallest ``A_r`` of a run that does.

    Parameters
    ----------
    A_r_mm : array_like
        Stroke amplitudes of the sweep's runs, mm.
    U_r_mm_s : array_like
        Their measured speeds, mm/s.
    threshold_mm_s : float, optional
        Onset speed, mm/s; ``model.onset_speed_mm_s`` (0.5) when None.
    config : dict or path, optional
        Configuration; default when None.

    Returns
    -------
    float
        A_on, mm.

    Raises
    ------
    RobotrackError
        When the sweep has no non-advancing run or no advancing run.
    """
    thr = _si(config)["onset"] if threshold_mm_s is None else float(threshold_mm_s)
    stop, go = _onset_bounds(A_r_mm, U_r_mm_s, thr)
    return 0.5 * (stop + go)


def mu_k_from_onset(
    f_hz: ArrayLike, A_on_mm: ArrayLike, *, phi: ArrayLike = 0.0, config=None
) -> NDArray[np.float64]:
    """Friction coefficient from the onset of motion, ``mu_k = T_r(U=0; f, A_on)/W_b``.

    At ``U = 0`` the head and body drags vanish, so the robot starts to move when the thrust at
    rest equals the substrate drag ``mu_k W_b``.

    Parameters
    ----------
    f_hz : array_like
        Frequency of the sweep, Hz.
    A_on_mm : array_like
        Onset amplitude (:func:`onset_amplitude`), mm.
    phi : array_like
        Volume fraction of the medium (dimensionless), which only sets ``rho`` in ``T_r``.
    config : dict or path, optional
        Configuration; default when None.

    Returns
    -------
    ndarray
        mu_k (dimensionless).
    """
    p = _si(config)
    return _thrust0(_arr(f_hz), _arr(A_on_mm), _arr(phi), p) / _buoyant_weight(p)


def mu_k_onset_table(runs: pd.DataFrame, *, config=None) -> pd.DataFrame:
    """``mu_k`` from every B sweep of a run table (one row per bed depth and frequency).

    A sweep is the runs of one ``(h_b_cm, f_Hz)`` with at least two distinct ``B_mT``. ``T_r``
    at rest is evaluated with the water density (``phi = 0``); in the beds the suspension
    density differs by less than 0.5 %.

    Parameters
    ----------
    runs : DataFrame
        Columns ``h_b_cm`` (cm), ``f_Hz`` (Hz), ``B_mT`` (mT), ``A_r_mm`` (mm), ``U_r_mm_s``
        (mm/s).
    config : dict or path, optional
        Configuration (``model.onset_speed_mm_s``); default when None.

    Returns
    -------
    DataFrame
        :data:`MU_K_COLUMNS`: ``f_Hz``, ``A_on_mm`` (mm), ``mu_k``, ``h_b_cm``, ``n_runs``,
        ``A_stop_mm`` (largest non-advancing A_r, mm), ``A_go_mm`` (smallest advancing A_r,
        mm), ``note`` (why a sweep gave no value; empty otherwise).
    """
    cfg = _config(config)
    thr = _si(cfg)["onset"]
    rows = []
    for (h_b, f), grp in runs.groupby(["h_b_cm", "f_Hz"], sort=True):
        if grp["B_mT"].nunique() < 2:
            continue
        row = {"f_Hz": f, "h_b_cm": h_b, "n_runs": len(grp), "note": ""}
        try:
            stop, go = _onset_bounds(grp["A_r_mm"], grp["U_r_mm_s"], thr)
        except RobotrackError as exc:
            row.update(A_on_mm=np.nan, mu_k=np.nan, A_stop_mm=np.nan, A_go_mm=np.nan)
            row["note"] = str(exc)
        else:
            a_on = 0.5 * (stop + go)
            row.update(A_on_mm=a_on, A_stop_mm=stop, A_go_mm=go)
            row["mu_k"] = float(mu_k_from_onset(f, a_on, config=cfg))
            if stop > go:
                row["note"] = "non-monotone sweep: a run stalls at a larger A_r than one advances"
        rows.append(row)
    return pd.DataFrame(rows, columns=MU_K_COLUMNS)


# --------------------------------------------------------------------------------------------
# fit of phi per bed
# --------------------------------------------------------------------------------------------


def _phi_grid(phi_c: float) -> NDArray[np.float64]:
    """Scan grid on [0, phi_c): uniform, plus points crowding towards phi_c (eta diverges)."""
    uniform = np.linspace(0.0, phi_c, 400, endpoint=False)
    crowd = phi_c * (1.0 - np.exp(-np.linspace(0.0, 16.0, 240)))
    grid = np.unique(np.concatenate([uniform, crowd]))
    return grid[grid < phi_c]


def _parabola_vertex(x0, x1, x2, y0, y1, y2):
    """Abscissa of the vertex of the parabola through three points, clipped to [x0, x2]."""
    d0, d2 = x0 - x1, x2 - x1
    num = d0**2 * (y2 - y1) - d2**2 * (y0 - y1)
    den = d0 * (y2 - y1) - d2 * (y0 - y1)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = x1 + 0.5 * num / den
    x = np.where(np.isfinite(x), x, x1)
    return np.clip(x, x0, x2)


def fit_phi(
    f_hz: ArrayLike,
    A_r_mm: ArrayLike,
    v_phi_mm_s: ArrayLike,
    U_r_mm_s: ArrayLike,
    *,
    config=None,
    mu_k: float | None = None,
    n_boot: int = 400,
    seed: int = 0,
) -> dict[str, Any]:
    """Fit one volume fraction to a bed's runs: ``min over phi of sum (U_model - U_r)^2``.

    The sum of squares is scanned on a grid over ``[0, phi_c)`` (denser towards ``phi_c``,
    where the viscosity diverges), and the three lowest local minima of the scan are refined by
    bounded scalar minimisation (:func:`scipy.optimize.minimize_scalar`); the lowest wins.

    The uncertainty is a bootstrap over runs (``n_boot`` resamples with replacement, seeded):
    each resample's minimum is located on the scan grid plus a fine grid around the estimate and
    refined by a parabola through the three nearest points. A bootstrap over runs stays honest
    when the scatter grows with the speed (as a relative error does). The profile-likelihood
    half-width (``Delta chi^2 = 1`` with ``sigma^2 = SSE_min/(n - 1)``), which assumes equal
    errors on every run, is reported beside it as ``phi_err_profile``.

    Parameters
    ----------
    f_hz, A_r_mm, v_phi_mm_s, U_r_mm_s : array_like
        The bed's runs: frequency (Hz), stroke amplitude (mm), phase velocity and measured
        speed (mm/s); finite values.
    config : dict or path, optional
        Configuration; default when None.
    mu_k : float, optional
        Friction coefficient (dimensionless); ``model.mu_k`` when None.
    n_boot : int
        Number of bootstrap resamples.
    seed : int
        Seed of the bootstrap's ``numpy.random.default_rng``.

    Returns
    -------
    dict
        ``phi``; ``phi_err`` (bootstrap standard deviation); ``phi_lo``, ``phi_hi`` (the
        bootstrap's 15.9 and 84.1 percentiles, a 1-sigma interval); ``phi_err_profile``
        (all dimensionless); ``sse_mm2_s2``; ``rms_residual_mm_s`` (mm/s); ``n_runs``; ``note``
        (empty, or why a value is NaN).
    """
    from scipy.optimize import brentq, minimize_scalar

    p = _si(config)
    mu = p["mu_k"] if mu_k is None else float(mu_k)
    f, A, v, U_r = (np.ravel(_arr(x)) for x in (f_hz, A_r_mm, v_phi_mm_s, U_r_mm_s))
    n = len(U_r)
    nan = float("nan")
    res: dict[str, Any] = {
        "phi": nan,
        "phi_err": nan,
        "phi_lo": nan,
        "phi_hi": nan,
        "phi_err_profile": nan,
        "sse_mm2_s2": nan,
        "rms_residual_mm_s": nan,
        "n_runs": n,
        "note": "",
    }
    if n == 0:
        res["note"] = "no runs"
        return res
    if not np.all(np.isfinite(np.concatenate([f, A, v, U_r]))):
        res["note"] = "non-finite input"
        return res
    if not np.any(U_r >= p["onset"]):
        res["note"] = f"no advancing run (every U_r < {p['onset']:g} mm/s): phi is not constrained"
        return res
    if not np.any(_thrust0(f, A, 0.0, p) > mu * _buoyant_weight(p)):
        res["note"] = (
            "the model predicts no motion for any run (T_r(0) <= D_s): phi is not constrained"
        )
        return res

    def sq_resid(phi):
        U = _model_speed(f, A, v, np.asarray(phi, dtype=float)[..., None], mu, p)
        return (U - U_r) ** 2

    def sse(phi):
        return np.sum(sq_resid(phi), axis=-1)

    phi_c = p["phi_c"]
    grid = _phi_grid(phi_c)
    s = sse(grid)
    is_min = np.r_[s[0] <= s[1], (s[1:-1] <= s[:-2]) & (s[1:-1] <= s[2:]), s[-1] <= s[-2]]
    cand = np.flatnonzero(is_min)
    cand = cand[np.argsort(s[cand], kind="stable")][:3]
    best_phi, best_s = float(grid[cand[0]]), float(s[cand[0]])
    for i in cand:
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        r = minimize_scalar(
            lambda x: float(sse(x)), bounds=(lo, hi), method="bounded", options={"xatol": 1e-10}
        )
        if r.fun < best_s:
            best_phi, best_s = float(r.x), float(r.fun)
    res.update(phi=best_phi, sse_mm2_s2=best_s, rms_residual_mm_s=float(np.sqrt(best_s / n)))
    if n < 3:
        res["note"] = f"{n} run(s) only: no uncertainty"
        return res

    # profile likelihood (equal errors): Delta chi^2 = 1 edges
    sigma2 = best_s / (n - 1)

    def delta(x):
        return (float(sse(x)) - best_s) / sigma2 - 1.0

    def edge(points):
        inner = best_phi
        for x in points:
            if delta(x) >= 0:
                return float(brentq(delta, min(x, inner), max(x, inner), xtol=1e-12))
            inner = x
        return None

    if sigma2 > 0:
        lo = edge(grid[grid < best_phi][::-1])
        hi = edge(np.r_[grid[grid > best_phi], phi_c * (1.0 - 1e-12)])
        lo = 0.0 if lo is None else lo
        hi = phi_c if hi is None else hi
        res["phi_err_profile"] = 0.5 * (hi - lo)
    else:
        res["phi_err_profile"] = 0.0

    # bootstrap over runs
    fine = np.linspace(max(best_phi - 0.03, 0.0), min(best_phi + 0.03, phi_c), 601)
    bgrid = np.unique(np.concatenate([grid, fine[fine < phi_c]]))
    R = sq_resid(bgrid)  # (grid, runs)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    counts = np.zeros((n_boot, n))
    np.add.at(counts, (np.arange(n_boot)[:, None], idx), 1.0)
    sb = R @ counts.T  # (grid, boot)
    k = np.argmin(sb, axis=0)
    k = np.clip(k, 1, len(bgrid) - 2)
    cols = np.arange(n_boot)
    phi_b = _parabola_vertex(
        bgrid[k - 1], bgrid[k], bgrid[k + 1], sb[k - 1, cols], sb[k, cols], sb[k + 1, cols]
    )
    res["phi_err"] = float(np.std(phi_b, ddof=1))
    res["phi_lo"], res["phi_hi"] = (float(x) for x in np.percentile(phi_b, [15.87, 84.13]))
    return res


def fit_beds(runs: pd.DataFrame, *, config=None, mu_k: float | None = None) -> pd.DataFrame:
    """Fit one ``phi`` per bed depth ``h_b_cm > 0`` (:func:`fit_phi`); water is ``phi = 0``.

    Water (``h_b_cm == 0``) is not fitted: its row has ``phi = 0``, ``phi_err = 0``,
    ``fitted = False`` and the residual of the model at ``phi = 0``.

    Parameters
    ----------
    runs : DataFrame
        Columns ``h_b_cm`` (cm), ``f_Hz`` (Hz), ``A_r_mm`` (mm), ``v_phi_mm_s``, ``U_r_mm_s``
        (mm/s), finite.
    config : dict or path, optional
        Configuration; default when None.
    mu_k : float, optional
        Friction coefficient (dimensionless); ``model.mu_k`` when None.

    Returns
    -------
    DataFrame
        :data:`FIT_COLUMNS`: ``h_b_cm``, ``phi``, ``phi_err``, ``eta_m_mPa_s`` (mPa s),
        ``n_runs``, ``rms_residual_mm_s`` (mm/s), ``phi_lo``, ``phi_hi``, ``eta_m_lo_mPa_s``,
        ``eta_m_hi_mPa_s`` (mPa s, at the interval edges), ``rho_m_kg_m3`` (kg/m^3),
        ``Re_head_mean``, ``Re_body_mean`` (mean over the bed's runs at the fitted phi and the
        measured speeds), ``mu_k`` (used), ``fitted`` (bool), ``note``.
    """
    cfg = _config(config)
    p = _si(cfg)
    mu = p["mu_k"] if mu_k is None else float(mu_k)
    rows = []
    for h_b, grp in runs.groupby("h_b_cm", sort=True):
        f = grp["f_Hz"].to_numpy(dtype=float)
        A = grp["A_r_mm"].to_numpy(dtype=float)
        v = grp["v_phi_mm_s"].to_numpy(dtype=float)
        U = grp["U_r_mm_s"].to_numpy(dtype=float)
        if float(h_b) == 0.0:
            resid = _model_speed(f, A, v, 0.0, mu, p) - U
            r = {
                "phi": 0.0,
                "phi_err": 0.0,
                "phi_lo": 0.0,
                "phi_hi": 0.0,
                "phi_err_profile": 0.0,
                "n_runs": len(grp),
                "rms_residual_mm_s": float(np.sqrt(np.mean(resid**2))),
                "note": "water: phi = 0 by definition (not fitted)",
            }
            fitted = False
        else:
            r = fit_phi(f, A, v, U, config=cfg, mu_k=mu)
            fitted = bool(np.isfinite(r["phi"]))
        phi = r["phi"]
        row = {
            "h_b_cm": float(h_b),
            "phi": phi,
            "phi_err": r["phi_err"],
            "eta_m_mPa_s": float(_viscosity(np.asarray(phi), p)) / _MPA_S,
            "n_runs": int(r["n_runs"]),
            "rms_residual_mm_s": r["rms_residual_mm_s"],
            "phi_lo": r["phi_lo"],
            "phi_hi": r["phi_hi"],
            "phi_err_profile": r["phi_err_profile"],
            "eta_m_lo_mPa_s": float(_viscosity(np.asarray(r["phi_lo"]), p)) / _MPA_S,
            "eta_m_hi_mPa_s": float(_viscosity(np.asarray(r["phi_hi"]), p)) / _MPA_S,
            "rho_m_kg_m3": float(_density(np.asarray(phi), p)),
            "Re_head_mean": float(np.mean(reynolds_head(U, phi=phi, config=cfg))),
            "Re_body_mean": float(np.mean(reynolds_body(f, A, phi=phi, config=cfg))),
            "mu_k": mu,
            "fitted": fitted,
            "note": r["note"],
        }
        rows.append(row)
    return pd.DataFrame(rows, columns=FIT_COLUMNS)
