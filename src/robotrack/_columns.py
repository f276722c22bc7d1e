"""Tables with their documented columns (a pure helper of every stage's tables)."""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

__all__ = ["fixed_columns"]


def fixed_columns(df: pd.DataFrame | None, columns: Sequence[str]) -> pd.DataFrame:
    """Return ``df`` with exactly the documented ``columns`` first, in order.

    Missing columns are added (empty), extra columns are kept after the fixed ones, and an
    empty or ``None`` table still has every documented column.
    """
    if df is None:
        df = pd.DataFrame()
    df = df.copy()
    for col in columns:
        if col not in df.columns:
            df[col] = pd.Series(dtype="float64")
    extra = [c for c in df.columns if c not in columns]
    return df[list(columns) + extra]
