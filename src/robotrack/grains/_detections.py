"""``detections.csv`` spooled frame by frame while a recording is measured: the table of
every grain in every frame is too large to keep in memory for a long recording, so it is
written as it comes to a temporary file (:class:`_DetectionSpool`), which
:meth:`robotrack.grains.GrainsResult.save` copies into place and
:attr:`robotrack.grains.GrainsResult.detections` reads back."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from .tables import DETECTION_COLUMNS


def _fixed_rows(frame: int, vals: np.ndarray, decimals: np.ndarray) -> bytes:
    """CSV rows ``frame,v0,v1,...`` (ASCII bytes) of ``vals`` (rows x columns) in fixed point
    with ``decimals[j]`` decimals for column ``j``; a non-finite value is written empty."""
    from ..report import format_rows

    values = np.column_stack([np.full(len(vals), float(frame)), vals])
    return format_rows(values, [-1, *np.asarray(decimals).tolist()], fixed_width=True)


class _DetectionSpool:
    """``detections.csv`` written frame by frame to a temporary folder (memory does not grow
    with the recording) through a :class:`robotrack.report.AtomicFile`, complete once
    :meth:`commit` has renamed it into place there; :meth:`discard` (or a failure inside a
    ``with`` block) deletes the folder. Positions and radii are written to 1e-5 mm,
    brightness to 1e-4 grey levels, by a compiled fixed-point formatter (~0.1 ms for 2000
    grains; Python's float formatting took 1.5-4 ms and held the GIL). Keeps a histogram of
    the radii (0.01 px bins) for their median.

    The folder is made by :func:`tempfile.mkdtemp` (``TMPDIR`` chooses where).
    """

    _BIN_PX = 0.01
    _DECIMALS = np.array([5, 5, 5, 4], np.int64)

    def __init__(self, ppm: float) -> None:
        from ..report import AtomicFile

        self.ppm = ppm
        self.n_rows = 0
        self.hist = np.zeros(0, np.int64)
        self.folder = Path(tempfile.mkdtemp(prefix="robotrack-detections-"))
        self.path = self.folder / "detections.csv"
        try:
            self.file = AtomicFile(self.path)
            self.file.write((",".join(DETECTION_COLUMNS) + "\n").encode("ascii"))
        except BaseException:
            shutil.rmtree(self.folder, ignore_errors=True)
            raise
        self.committed = False

    def add(self, frame: int, grains: pd.DataFrame) -> None:
        """Append one frame's grains (a :class:`robotrack.grains.Segmentation` table)."""
        r_px = grains["r_px"].to_numpy(float)
        if r_px.size == 0:
            return
        k = np.floor(r_px / self._BIN_PX).astype(np.int64)
        if k.max() >= self.hist.size:
            grow = int(k.max()) + 1 - self.hist.size
            self.hist = np.concatenate([self.hist, np.zeros(grow, np.int64)])
        np.add.at(self.hist, k, 1)
        vals = np.column_stack(
            [
                grains["x_px"].to_numpy(float) / self.ppm,
                grains["y_px"].to_numpy(float) / self.ppm,
                r_px / self.ppm,
                grains["brightness"].to_numpy(float),
            ]
        )
        self.file.write(_fixed_rows(int(frame), vals, self._DECIMALS))
        self.n_rows += r_px.size

    def median_radius_px(self) -> float:
        """Median radius of all detections, pixels (to the histogram's bin)."""
        c = np.cumsum(self.hist)
        k = int(np.searchsorted(c, 0.5 * c[-1]))
        return (k + 0.5) * self._BIN_PX

    def commit(self) -> Path:
        """Finish the file; returns its path."""
        self.file.commit()
        self.committed = True
        return self.path

    def discard(self) -> None:
        self.file.discard()
        shutil.rmtree(self.folder, ignore_errors=True)

    def __enter__(self) -> _DetectionSpool:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is not None or not self.committed:
            self.discard()


def _remove_spool(folder: str | os.PathLike) -> None:
    """Delete a spool's folder (a result's finaliser)."""
    shutil.rmtree(folder, ignore_errors=True)


def _copy_into(src: Path, dst: Path) -> Path:
    """Copy ``src`` to ``dst`` atomically (:class:`robotrack.report.AtomicFile`)."""
    from ..report import AtomicFile

    with AtomicFile(dst) as out, open(src, "rb") as f:
        while chunk := f.read(1 << 20):
            out.write(chunk)
        return out.commit()
