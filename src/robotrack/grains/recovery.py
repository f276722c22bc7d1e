"""The burrow's closing behind the robot (:func:`fit_recovery`): an exponential recovery
``v(s) = plateau - depth * exp(-s / l)`` fitted to the phi map's profile along the robot's
axis, giving the recovery distance ``l`` (mm)."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from scipy.optimize import OptimizeWarning, curve_fit

from ..errors import RobotrackError

__all__ = ["fit_recovery"]

#: The quantities whose profile :func:`fit_recovery` fits.
_VALUES = {"phi_over_phi_o", "area_fraction"}


def _recovery_model(s: np.ndarray, plateau: float, depth: float, ell: float) -> np.ndarray:
    return plateau - depth * np.exp(-s / ell)


def fit_recovery(
    phi_map: pd.DataFrame,
    *,
    band_mm: float,
    value: str = "phi_over_phi_o",
    min_area_mm2: float = 1.0,
) -> dict[str, float]:
    """Fit the burrow's closing behind the robot: ``v(s) = plateau - depth * exp(-s / l)``.

    Parameters
    ----------
    phi_map : pandas.DataFrame
        A map in the robot's frame (:data:`MAP_COLUMNS`), x negative behind the head.
    band_mm : float
        Half width of the band about the robot's axis that is averaged, mm.
    value : str
        ``"phi_over_phi_o"`` (count based) or ``"area_fraction"``.
    min_area_mm2 : float
        Least medium area of a distance bin to use it, mm².

    Returns
    -------
    dict
        ``recovery_distance_mm`` (``l``, mm), ``recovery_depth``, ``recovery_plateau`` (in
        the units of ``value``, dimensionless); NaN when the profile cannot be fitted,
        shows no depletion, or its length runs to a bound (0.25 mm, or twice the profile's
        length).

    Raises
    ------
    RobotrackError
        An unknown ``value``.

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> from robotrack.grains import fit_recovery
    >>> x = -np.arange(0.5, 30.0, 1.0)  # cell centres behind the head, mm
    >>> af = 0.6 - 0.3 * np.exp(x / 6.0)  # closing over 6 mm
    >>> pmap = pd.DataFrame({"x_mm": x, "y_mm": 0.0, "n_grains": 1.0, "medium_area_mm2": 4.0,
    ...                      "number_density_mm2": 0.25, "area_fraction": af,
    ...                      "phi_over_phi_o": np.nan, "n_frames": 10})
    >>> fit = fit_recovery(pmap, band_mm=2.0, value="area_fraction")
    >>> round(fit["recovery_distance_mm"], 3), round(fit["recovery_depth"], 3)
    (6.0, 0.3)
    """
    if value not in _VALUES:
        raise RobotrackError(f"unknown value {value!r} (known: {', '.join(sorted(_VALUES))})")
    nan = {
        "recovery_distance_mm": float("nan"),
        "recovery_depth": float("nan"),
        "recovery_plateau": float("nan"),
    }
    m = phi_map[(phi_map["x_mm"] < 0) & (phi_map["y_mm"].abs() <= band_mm)]
    if m.empty:
        return nan
    if value == "phi_over_phi_o":
        if m["phi_over_phi_o"].isna().all():
            return nan
        ref = (m["number_density_mm2"] / m["phi_over_phi_o"]).dropna()
        ref = float(ref.iloc[0]) if len(ref) else float("nan")
        grp = m.groupby("x_mm").agg(n=("n_grains", "sum"), a=("medium_area_mm2", "sum"))
        grp = grp[grp["a"] >= min_area_mm2]
        prof = grp["n"] / grp["a"] / ref
    else:
        m = m.assign(g=m["area_fraction"] * m["medium_area_mm2"])
        grp = m.groupby("x_mm").agg(g=("g", "sum"), a=("medium_area_mm2", "sum"))
        grp = grp[grp["a"] >= min_area_mm2]
        prof = grp["g"] / grp["a"]
    prof = prof.dropna()
    if len(prof) < 4:
        return nan
    s = -prof.index.to_numpy(float)
    v = prof.to_numpy(float)
    span = float(s.max() - s.min())
    lo_l, hi_l = 0.25, max(1.0, 2.0 * span)
    p0 = [float(np.median(v[s >= np.median(s)])), max(1e-3, float(v.max() - v.min())), span / 4]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            popt, _ = curve_fit(
                _recovery_model,
                s,
                v,
                p0=p0,
                bounds=([0.0, 0.0, lo_l], [10.0, 10.0, hi_l]),
                maxfev=5000,
            )
    except (RuntimeError, ValueError):
        return nan
    # a length at a bound, or no depletion at all, is no recovery that was measured
    if not (lo_l * 1.01 < popt[2] < hi_l * 0.99) or popt[1] <= 1e-3:
        return nan
    return {
        "recovery_distance_mm": float(popt[2]),
        "recovery_depth": float(popt[1]),
        "recovery_plateau": float(popt[0]),
    }
