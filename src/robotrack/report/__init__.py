"""Report writers: atomic CSV/JSON writes, fixed-column tables, run sidecars.

(:func:`checksum`, the inputs' identity in the sidecars, lives with the readers:
:mod:`robotrack.readers.checksum`; :func:`fixed_columns` in :mod:`robotrack._columns`.)

Only this module, the readers, the writers of recordings and the CLI touch the disk.
Every write goes to a temporary file in the destination folder and is renamed into place,
so an interrupted run never leaves a half-written table.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._columns import fixed_columns
from ..readers.checksum import CACHE_DIR_ENV, checksum
from ._kernels import _format_rows_nb

__all__ = [
    "CACHE_DIR_ENV",
    "AtomicFile",
    "atomic_write_bytes",
    "atomic_write_text",
    "checksum",
    "fixed_columns",
    "format_rows",
    "read_json",
    "write_csv",
    "write_json",
    "write_sidecar",
]


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


class AtomicFile:
    """A binary file written through a temporary file beside ``path``, for a file written
    in pieces (a table streamed frame by frame): :meth:`commit` renames it into place
    (synced first, with the usual permissions); leaving a ``with`` block without committing,
    or :meth:`discard`, deletes it, so ``path`` is never half written.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self._tmp = tempfile.mkstemp(
            prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent
        )
        try:
            os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
            self._fh = os.fdopen(fd, "wb")
        except BaseException:
            os.close(fd)
            Path(self._tmp).unlink(missing_ok=True)
            raise
        self.done = False

    def write(self, data: bytes) -> None:
        self._fh.write(data)

    def commit(self) -> Path:
        """Sync the data and rename the temporary file to ``path``."""
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        os.replace(self._tmp, self.path)
        self.done = True
        return self.path

    def discard(self) -> None:
        """Delete the temporary file (nothing happens after :meth:`commit`)."""
        if not self.done:
            self._fh.close()
            Path(self._tmp).unlink(missing_ok=True)
            self.done = True

    def __enter__(self) -> AtomicFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and an atomic rename."""
    with AtomicFile(path) as fh:
        fh.write(data)
        return fh.commit()


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_csv(
    df: pd.DataFrame | None,
    path: str | os.PathLike,
    *,
    columns: Sequence[str] | None = None,
    decimals: Mapping[str, int] | None = None,
) -> Path:
    """Write a table as CSV atomically, with its documented ``columns`` even when empty.

    ``decimals``: for a table of only numeric columns, every float column named in it is
    written rounded to that many decimals (trailing zeros dropped, at least one kept; NaN
    empty) by a compiled formatter, ~10x faster than the shortest round-trip text; other
    tables, or float columns not named, are written as pandas writes them.
    """
    if columns is not None:
        df = fixed_columns(df, columns)
    elif df is None:
        df = pd.DataFrame()
    if decimals is not None:
        data = _fixed_point_csv(df, decimals)
        if data is not None:
            return atomic_write_bytes(path, data)
    text = _numeric_csv(df)
    if text is None:
        text = df.to_csv(index=False, lineterminator="\n")
    return atomic_write_text(path, text)


def _fixed_point_csv(df: pd.DataFrame, decimals: Mapping[str, int]) -> bytes | None:
    """CSV bytes of an all-numeric table: integer columns exact, float columns at
    ``decimals[name]`` decimals; ``None`` when a column is neither (bool, text, ...), a float
    column has no entry, or a value is too large for the fixed-point text."""
    if len(df) == 0 or any("," in str(c) or '"' in str(c) for c in df.columns):
        return None
    cols, places = [], []
    for name in df.columns:
        v = df[name].to_numpy()
        if v.dtype.kind in "iu" and (v.dtype.kind != "u" or v.dtype.itemsize < 8):
            if v.size and np.abs(v.astype(np.float64)).max() >= 2.0**53:
                return None
            cols.append(v.astype(np.float64))
            places.append(-1)
        elif v.dtype == np.float64 and name in decimals:
            cols.append(v)
            places.append(int(decimals[name]))
        else:
            return None
    body = format_rows(np.column_stack(cols), places)
    if body is None:
        return None
    return (",".join(map(str, df.columns)) + "\n").encode() + body


def format_rows(
    values: np.ndarray, places: Sequence[int], *, fixed_width: bool = False
) -> bytes | None:
    """CSV rows (ASCII bytes, one per row of ``values``) by a compiled fixed-point formatter.

    Parameters
    ----------
    values : ndarray (n, k)
        The numbers, float64.
    places : sequence of int (k,)
        Decimals of each column; a negative entry writes the column as integers.
    fixed_width : bool
        False: trailing zeros dropped (one kept: ``2.5``, ``0.0``), NaN empty, infinities
        as ``inf``, ``None`` returned when a value needs more than 18 digits. True: exactly
        ``places[j]`` decimals (no point for 0), and a value that is not finite or needs
        more than 18 digits written empty (for tables written frame by frame).

    Returns
    -------
    bytes or None
    """
    body, ok = _format_rows_nb(
        np.ascontiguousarray(values, dtype=np.float64), np.asarray(places, np.int64),
        bool(fixed_width),
    )  # fmt: skip
    return body.tobytes() if ok else None


def _numeric_csv(df: pd.DataFrame) -> str | None:
    """The CSV text ``df.to_csv(index=False)`` writes, for tables of only integer, bool and
    float64 columns (the large per-point tables), about twice as fast: floats as ``repr``
    (the shortest text that reads back exactly, as pandas writes them), NaN as empty.
    ``None`` for any other table."""
    if len(df) < 1000 or not all(
        isinstance(c, str) and not any(ch in c for ch in ',"\n') for c in df.columns
    ):
        return None
    cols = []
    for name in df.columns:
        v = df[name].to_numpy()
        if v.dtype.kind in "iub":
            cols.append(list(map(str, v.tolist())))
        elif v.dtype == np.float64:
            txt = list(map(repr, v.tolist()))
            for j in np.flatnonzero(np.isnan(v)).tolist():
                txt[j] = ""
            cols.append(txt)
        else:
            return None
    return ",".join(df.columns) + "\n" + "\n".join(map(",".join, zip(*cols))) + "\n"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        value = float(obj)
        return value if np.isfinite(value) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def write_json(obj: Any, path: str | os.PathLike) -> Path:
    """Write ``obj`` as indented JSON atomically (numpy types and NaN handled)."""
    text = json.dumps(_jsonable(obj), indent=2, sort_keys=False, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def read_json(path: str | os.PathLike) -> Any:
    """Read a JSON file."""
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def write_sidecar(
    path: str | os.PathLike,
    *,
    command: str,
    parameters: Mapping[str, Any],
    inputs: Sequence[str | os.PathLike] = (),
    results: Mapping[str, Any] | None = None,
    checksums: Mapping[str, str] | None = None,
) -> Path:
    """Write a run sidecar (``run.json``): parameters, version and input checksums.

    Parameters
    ----------
    path : path-like
        Where to write, usually ``OUT/run.json``.
    command : str
        The stage that produced the outputs (``"track"``, ``"grains"``, ``"fit"`` ...).
    parameters : mapping
        Every parameter that affects the result (calibration, options, config).
    inputs : sequence of path-like
        Input files or folders; each is checksummed.
    results : mapping, optional
        Headline results worth having beside the parameters.
    checksums : mapping, optional
        Already computed :func:`checksum` values by ``os.fspath(input)`` (e.g. hashed in a
        thread while the stage ran); the other inputs are hashed here.
    """
    from .. import __version__

    known = dict(checksums or {})
    record = {
        "robotrack_version": __version__,
        "command": command,
        "created_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "python": platform.python_version(),
        "inputs": [
            {
                "path": os.fspath(Path(p).resolve()),
                "checksum": known.get(os.fspath(p)) or checksum(p),
            }
            for p in inputs
        ],
        "parameters": dict(parameters),
    }
    if results is not None:
        record["results"] = dict(results)
    return write_json(record, path)
