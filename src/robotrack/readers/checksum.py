"""The identity of an input: a file's (or a folder's) checksum, cached under its stat.

Recorded in every output's ``run.json`` and in a batch's resume markers. Hashing reads the
whole file; the cache (:data:`CACHE_DIR_ENV`) keeps a settled file's digest so that re-runs
do not read a recording of several GB again.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path

__all__ = ["CACHE_DIR_ENV", "checksum"]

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
            _write_entry(entry, json.dumps({"key": key, "digest": digest}))
        except OSError:  # a read-only or full cache folder: no cache
            pass
    return digest


def _write_entry(path: Path, text: str) -> None:
    """A cache entry written under a temporary name and renamed into place."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
