"""Per-grain tables spooled to a temporary file while a recording streams (not public).

The flow stage's tracks (one row per grain per frame) and links grow with the recording;
they are appended frame by frame as float64 rows to a file in a temporary folder, read back
in blocks of frames (memory stays that of a block), and written as CSV by the result's
``save`` through :class:`robotrack.report.AtomicFile`.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import weakref
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["Spool", "TempFolder"]

#: Frames read back at once.
_BLOCK_FRAMES = 64


class Spool:
    """float64 rows of ``columns`` appended frame by frame to ``folder/name``.

    Frames are appended in order (0, 1, 2, ...), each with any number of rows (0 too);
    the rows' offsets per frame are kept (8 bytes a frame).
    """

    def __init__(self, folder: str | os.PathLike, name: str, columns: list[str]) -> None:
        self.path = Path(folder) / name
        self.columns = list(columns)
        self._fh = open(self.path, "wb")
        self._offsets = [0]
        self.n_rows = 0

    @property
    def n_frames(self) -> int:
        return len(self._offsets) - 1

    def append(self, rows: np.ndarray) -> None:
        """The next frame's rows, an array (n, len(columns))."""
        rows = np.ascontiguousarray(rows, dtype=np.float64).reshape(-1, len(self.columns))
        if len(rows):
            self._fh.write(rows.tobytes())
        self.n_rows += len(rows)
        self._offsets.append(self.n_rows)

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def read(self, f0: int, f1: int) -> np.ndarray:
        """Rows of frames ``f0 .. f1 - 1``, an array (n, len(columns))."""
        self.close()
        f0, f1 = max(0, f0), min(self.n_frames, f1)
        if f1 <= f0:
            return np.zeros((0, len(self.columns)))
        a, b = self._offsets[f0], self._offsets[f1]
        width = len(self.columns)
        with open(self.path, "rb") as fh:
            fh.seek(a * width * 8)
            data = np.fromfile(fh, dtype=np.float64, count=(b - a) * width)
        return data.reshape(-1, width)

    def blocks(self, overlap: int = 0) -> Iterator[tuple[int, int, np.ndarray]]:
        """``(f0, f1, rows)`` for blocks of frames ``f0 .. f1 - 1``, each with the rows of
        the ``overlap`` frames before ``f0`` too."""
        for f0 in range(0, self.n_frames, _BLOCK_FRAMES):
            f1 = min(f0 + _BLOCK_FRAMES, self.n_frames)
            yield f0, f1, self.read(f0 - overlap, f1)

    def frame(self) -> pd.DataFrame:
        """The whole table (for notebooks; it may be large)."""
        return pd.DataFrame(self.read(0, self.n_frames), columns=self.columns)

    def write_csv(
        self,
        path: str | os.PathLike,
        header: list[str],
        rows: Callable[[np.ndarray], np.ndarray],
        places: list[int],
    ) -> Path:
        """Write the table as CSV block by block: ``rows(block)`` gives the output columns
        (``header``), written with ``places`` decimals (negative: integers) by
        :func:`robotrack.report.format_rows`."""
        from ..report import AtomicFile, format_rows

        with AtomicFile(path) as out:
            out.write((",".join(header) + "\n").encode("ascii"))
            for _, _, block in self.blocks():
                values = rows(block)
                if len(values):
                    text = format_rows(values, places)
                    if text is None:  # a value too large for the fixed-point text
                        text = (
                            pd.DataFrame(values)
                            .to_csv(index=False, header=False, lineterminator="\n")
                            .encode("ascii")
                        )
                    out.write(text)
            return out.commit()


class TempFolder:
    """A temporary folder for the spools, removed when this object is collected (or at
    exit), silently."""

    def __init__(self) -> None:
        self.path = tempfile.mkdtemp(prefix="robotrack-flow-")
        self._finalizer = weakref.finalize(self, shutil.rmtree, self.path, True)

    def cleanup(self) -> None:
        self._finalizer()
