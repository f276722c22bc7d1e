"""The grains stage's tables: the fixed columns of ``detections.csv``, ``grains.csv``,
``phi_map.csv`` and ``summary.csv`` (units in the names), and :func:`summarize`, the summary
row from the per-frame series."""

from __future__ import annotations

from typing import Any

import pandas as pd

__all__ = ["DETECTION_COLUMNS", "GRAINS_COLUMNS", "MAP_COLUMNS", "SUMMARY_COLUMNS", "summarize"]

#: Columns of ``detections.csv`` (one row per grain per frame).
DETECTION_COLUMNS = ["frame", "x_mm", "y_mm", "r_mm", "brightness"]
#: Columns of ``grains.csv`` (one row per frame).
GRAINS_COLUMNS = [
    "frame",
    "t_s",
    "n_grains",
    "medium_area_mm2",
    "number_density_mm2",
    "area_fraction",
    "phi_over_phi_o",
    "phi",
    "plane_mm",
]
#: Columns of ``phi_map.csv`` (one row per grid cell).
MAP_COLUMNS = [
    "x_mm",
    "y_mm",
    "n_grains",
    "medium_area_mm2",
    "number_density_mm2",
    "area_fraction",
    "phi_over_phi_o",
    "n_frames",
]
#: Columns of ``summary.csv`` (one row).
SUMMARY_COLUMNS = [
    "n_frames",
    "plane_mm",
    "n_grains_mean",
    "n_grains_std",
    "medium_area_mm2_mean",
    "number_density_mm2_mean",
    "area_fraction_mean",
    "area_fraction_std",
    "phi_over_phi_o_mean",
    "phi_over_phi_o_std",
    "phi_mean",
    "phi_std",
    "phi_area_over_phi_o_mean",
    "reference_number_density_mm2",
    "reference_area_fraction",
    "reference_phi",
    "robot_found_fraction",
    "robot_speed_mm_s",
    "map_frame",
    "recovery_distance_mm",
    "recovery_time_s",
    "recovery_depth",
    "recovery_plateau",
]


def summarize(
    series: pd.DataFrame,
    *,
    plane_mm: float | None,
    reference: tuple[float, float] | None,
    reference_phi: float,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One summary row (:data:`SUMMARY_COLUMNS`) from the per-frame series.

    Parameters
    ----------
    series : pandas.DataFrame
        The per-frame table (``grains.csv``'s columns).
    plane_mm : float or None
        The laser plane's height above the robot's, mm.
    reference : (float, float) or None
        The settled reference's number density (per mm²) and area fraction.
    reference_phi : float
        phi of the settled reference (dimensionless).
    extra : dict, optional
        More entries (they replace those of the same name).

    Returns
    -------
    dict
        Means and sample standard deviations over the frames (NaN when a column has no
        values; std 0 for one frame), the reference's entries, then ``extra``.

    Examples
    --------
    >>> import pandas as pd
    >>> from robotrack.grains import summarize
    >>> series = pd.DataFrame({"n_grains": [10, 12], "area_fraction": [0.5, 0.54]})
    >>> row = summarize(series, plane_mm=0.0, reference=(0.2, 0.6), reference_phi=0.6)
    >>> row["n_grains_mean"], round(row["phi_area_over_phi_o_mean"], 6)
    (11.0, 0.866667)
    """

    def stat(col: str, fn: str) -> float:
        v = series[col].dropna() if col in series else pd.Series(dtype=float)
        if v.empty:
            return float("nan")
        return float(v.mean()) if fn == "mean" else float(v.std(ddof=1)) if len(v) > 1 else 0.0

    row: dict[str, Any] = {
        "n_frames": len(series),
        "plane_mm": plane_mm,
        "n_grains_mean": stat("n_grains", "mean"),
        "n_grains_std": stat("n_grains", "std"),
        "medium_area_mm2_mean": stat("medium_area_mm2", "mean"),
        "number_density_mm2_mean": stat("number_density_mm2", "mean"),
        "area_fraction_mean": stat("area_fraction", "mean"),
        "area_fraction_std": stat("area_fraction", "std"),
        "phi_over_phi_o_mean": stat("phi_over_phi_o", "mean"),
        "phi_over_phi_o_std": stat("phi_over_phi_o", "std"),
        "phi_mean": stat("phi", "mean"),
        "phi_std": stat("phi", "std"),
        "phi_area_over_phi_o_mean": (
            stat("area_fraction", "mean") / reference[1] if reference else float("nan")
        ),
        "reference_number_density_mm2": reference[0] if reference else float("nan"),
        "reference_area_fraction": reference[1] if reference else float("nan"),
        "reference_phi": reference_phi,
    }
    row.update(extra or {})
    return row
