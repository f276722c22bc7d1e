"""Compare two output folders of robotrack (e.g. a campaign before and after a change).

``python benchmarks/compare_outputs.py BEFORE AFTER [--rtol 1e-9] [--json OUT.json]``

Every CSV table under BEFORE is compared with the same path under AFTER: byte-identical, or
else cell by cell (same columns and rows; numbers equal to ``--rtol`` relative, text equal),
listing each differing column with its largest relative difference. ``run.json`` sidecars,
``done.json`` markers and figures are not compared (they hold times, paths and versions).
Exit status 0 when every table is identical or within the tolerance, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd


def compare_table(a: Path, b: Path, rtol: float) -> dict:
    """The comparison of one CSV table: ``status`` identical | close | different | missing."""
    if not b.is_file():
        return {"status": "missing"}
    if a.read_bytes() == b.read_bytes():
        return {"status": "identical"}
    da, db = pd.read_csv(a), pd.read_csv(b)
    added = [c for c in db.columns if c not in da.columns]
    if added and list(db.columns[: len(da.columns)]) == list(da.columns) and len(da) == len(db):
        # columns appended at the end: compare the ones both have
        res = compare_table_frames(da, db[list(da.columns)], rtol)
        res["added_columns"] = added
        if res["status"] == "identical":
            res["status"] = "added"
        return res
    if list(da.columns) != list(db.columns) or len(da) != len(db):
        return {
            "status": "different",
            "why": f"shape {da.shape} vs {db.shape}, columns equal: "
            f"{list(da.columns) == list(db.columns)}",
        }
    return compare_table_frames(da, db, rtol)


def compare_table_frames(da: pd.DataFrame, db: pd.DataFrame, rtol: float) -> dict:
    """Cell-by-cell comparison of two tables with the same columns and rows."""
    if da.equals(db):
        return {"status": "identical"}
    columns = {}
    worst = "close"
    for col in da.columns:
        x, y = da[col], db[col]
        if pd.api.types.is_numeric_dtype(x) and pd.api.types.is_numeric_dtype(y):
            xv, yv = x.to_numpy(float), y.to_numpy(float)
            same_nan = np.array_equal(np.isnan(xv), np.isnan(yv))
            ok = np.isfinite(xv) & np.isfinite(yv)
            diff = np.abs(xv[ok] - yv[ok])
            scale = np.maximum(np.abs(xv[ok]), np.abs(yv[ok]))
            rel = np.where(scale > 0, diff / np.where(scale > 0, scale, 1), 0.0)
            r = float(rel.max()) if rel.size else 0.0
            if r > 0 or not same_nan:
                columns[col] = {"max_rel_diff": r, "n_differ": int((rel > 0).sum()),
                                "nan_pattern_equal": bool(same_nan)}  # fmt: skip
                if r > rtol or not same_nan:
                    worst = "different"
        else:
            eq = (x.astype(str) == y.astype(str)) | (x.isna() & y.isna())
            if not eq.all():
                columns[col] = {"n_differ": int((~eq).sum())}
                worst = "different"
    return {"status": worst, "columns": columns}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    ap.add_argument("--rtol", type=float, default=1e-9)
    ap.add_argument("--json", type=Path, default=None, help="Write the comparison here.")
    args = ap.parse_args(argv)
    tables = sorted(p.relative_to(args.before) for p in args.before.rglob("*.csv"))
    extra = sorted(
        p.relative_to(args.after) for p in args.after.rglob("*.csv")
        if not (args.before / p.relative_to(args.after)).exists()
    )  # fmt: skip
    report = {str(t): compare_table(args.before / t, args.after / t, args.rtol) for t in tables}
    counts: dict[str, int] = {}
    for name, res in report.items():
        counts[res["status"]] = counts.get(res["status"], 0) + 1
        if res["status"] != "identical":
            note = (
                f"columns added: {', '.join(res['added_columns'])}"
                if "added_columns" in res
                else ""
            )
            print(f"{res['status']:>9}  {name}  {res.get('why', '')}{note}")
            for col, c in res.get("columns", {}).items():
                print(f"           {col}: {c}")
    for name in extra:
        print(f"      new  {name}")
    print(", ".join(f"{v} {k}" for k, v in sorted(counts.items())) + f", {len(extra)} new")
    if args.json is not None:
        args.json.write_text(json.dumps({"tables": report, "new": [str(e) for e in extra],
                                         "rtol": args.rtol}, indent=1))  # fmt: skip
    return 0 if all(r["status"] in ("identical", "close", "added") for r in report.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
