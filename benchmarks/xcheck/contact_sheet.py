"""Contact sheet of a few frames with robotrack's tracked centerline overlaid (for checking by eye).

Usage: python benchmarks/xcheck/contact_sheet.py RECORDING.tif OUT_DIR SHEET.png [N_FRAMES] [ZOOM]
(OUT_DIR is a ``robotrack track`` output folder: summary.csv + centerlines.csv + frames.csv).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import tifffile


def _read(rec: Path) -> np.ndarray:
    if rec.suffix.lower() in (".tif", ".tiff"):
        return tifffile.imread(rec)
    cap = cv2.VideoCapture(str(rec))
    out = []
    while True:
        ok, im = cap.read()
        if not ok:
            break
        out.append(cv2.cvtColor(im, cv2.COLOR_BGR2GRAY))
    cap.release()
    return np.array(out)


def contact_sheet(rec: Path, out: Path, png: Path, n: int = 8, zoom: int = 3) -> None:
    frames = _read(rec)
    k = float(pd.read_csv(out / "summary.csv")["px_per_mm"].iloc[0])
    cl = pd.read_csv(out / "centerlines.csv")
    fr = pd.read_csv(out / "frames.csv")
    idx = np.linspace(0, len(frames) - 1, n).astype(int)
    tiles = []
    for j in idx:
        im = cv2.cvtColor(frames[j], cv2.COLOR_GRAY2BGR)
        im = cv2.resize(im, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)
        g = cl[cl.frame == j].sort_values("i")
        flag = fr.loc[fr.frame == j, "flag"].astype(str).tolist()
        if len(g):
            p = g[["x_mm", "y_mm"]].to_numpy() * k  # pixel centres
            q = np.rint(((p + 0.5) * zoom - 0.5) * 16).astype(np.int32)
            cv2.polylines(im, [q], False, (0, 0, 255), 1, cv2.LINE_AA, 4)
            cv2.circle(im, tuple(q[0]), 4 * 16, (0, 255, 0), -1, cv2.LINE_AA, 4)  # head
            cv2.circle(im, tuple(q[-1]), 3 * 16, (255, 0, 0), -1, cv2.LINE_AA, 4)  # tail
        cv2.putText(im, f"{j} {flag[0] if flag else ''}", (3, 14), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, (0, 160, 255), 1)  # fmt: skip
        tiles.append(im)
    cols = 2
    rows = [np.hstack(tiles[i : i + cols]) for i in range(0, len(tiles), cols)]
    if rows[-1].shape != rows[0].shape:
        pad = np.zeros_like(rows[0])
        pad[:, : rows[-1].shape[1]] = rows[-1]
        rows[-1] = pad
    cv2.imwrite(str(png), np.vstack(rows))


if __name__ == "__main__":
    a = sys.argv[1:]
    contact_sheet(Path(a[0]), Path(a[1]), Path(a[2]), *(int(v) for v in a[3:5]))
