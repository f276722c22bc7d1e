"""Report writers: atomic CSV/JSON writes, fixed-column tables, run sidecars, checksums.

Only this module, the readers, the writers of recordings and the CLI touch the disk.
Every write goes to a temporary file in the destination folder and is renamed into place,
so an interrupted run never leaves a half-written table.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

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


#: Environment variable naming the folder of robotrack's checksum cache; "off" (or empty)
#: turns the cache off. Default: ``$XDG_CACHE_HOME/robotrack``, else ``~/.cache/robotrack``.
CACHE_DIR_ENV = "ROBOTRACK_CACHE_DIR"

#: A file modified less than this long (s) before it was hashed is not cached (it may
#: still have been written to; git's "racy" entries).
_RACY_S = 2.0


def _cache_dir() -> Path | None:
    value = os.environ.get(CACHE_DIR_ENV)
    if value is not None:
        return None if value.strip().lower() in ("", "0", "off", "no", "none") else Path(value)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "robotrack"


def _stat_key(path: Path, algorithm: str) -> list:
    st = path.stat()
    return [str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino, st.st_dev, algorithm]


def _hash_files(path: Path, algorithm: str) -> str:
    h = hashlib.new(algorithm)
    files: Iterable[Path]
    if path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.is_file())
    else:
        files = [path]
    for file in files:
        if path.is_dir():
            h.update(file.relative_to(path).as_posix().encode() + b"\0")
        with open(file, "rb") as fh:
            for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                h.update(block)
    return f"{algorithm}:{h.hexdigest()}"


def checksum(path: str | os.PathLike, *, algorithm: str = "sha256", cache: bool = True) -> str:
    """Checksum of a file, or of a folder's files (sorted names and contents).

    A file's checksum is kept in a cache (:data:`CACHE_DIR_ENV`) under its path, size,
    modification time (ns), inode and device, as git's index does: hashing a recording of
    several GB costs seconds of a core, and re-runs (a resumed batch, a re-analysis) hash
    the same files again. A file modified after it was hashed has another modification
    time and is hashed anew; one modified in the last :data:`_RACY_S` seconds before hashing
    is not cached. (A file rewritten with its old size and modification time restored is
    not detected: pass ``cache=False``, or turn the cache off.) Folders are always hashed.

    Parameters
    ----------
    path : str or os.PathLike
        A file or a folder.
    algorithm : str
        A :mod:`hashlib` algorithm.
    cache : bool
        Use the cache (read and write) for a file.

    Returns
    -------
    str
        ``"<algorithm>:<hex digest>"``, e.g. ``"sha256:..."``.
    """
    path = Path(path)
    folder = _cache_dir() if cache and path.is_file() else None
    if folder is None:
        return _hash_files(path, algorithm)
    key = _stat_key(path, algorithm)
    # one entry per file and algorithm, replaced when the file changes
    name = hashlib.sha1(f"{key[0]}\0{algorithm}".encode(), usedforsecurity=False).hexdigest()
    entry = folder / "checksums" / f"{name}.json"
    try:
        cached = json.loads(entry.read_text(encoding="utf-8"))
        if cached["key"] == key and isinstance(cached["digest"], str):
            return cached["digest"]
    except (OSError, ValueError, KeyError, TypeError):
        pass
    started_ns = time.time_ns()
    digest = _hash_files(path, algorithm)
    settled = key[2] < started_ns - int(_RACY_S * 1e9)
    if settled and _stat_key(path, algorithm) == key:  # unchanged while it was hashed
        try:
            entry.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(entry, json.dumps({"key": key, "digest": digest}))
        except OSError:  # a read-only or full cache folder: no cache
            pass
    return digest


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
