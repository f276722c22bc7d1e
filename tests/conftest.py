"""Shared test fixtures: paths to the real data beside the checkout, a seeded RNG."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parents[1]
REALDATA = REPO.parent / "shared" / "realdata"


@pytest.fixture(scope="session")
def realdata() -> Path:
    """``../shared/realdata`` beside the checkout (skips when it is absent)."""
    if not REALDATA.is_dir():
        pytest.skip("../shared/realdata is not beside this checkout")
    return REALDATA


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator; tests that need other seeds make their own."""
    return np.random.default_rng(20261213)


@pytest.fixture(autouse=True, scope="session")
def _checksum_cache(tmp_path_factory):
    """The tests' own checksum cache (never the user's ~/.cache), for subprocesses too."""
    folder = tmp_path_factory.mktemp("robotrack-cache")
    old = os.environ.get("ROBOTRACK_CACHE_DIR")
    os.environ["ROBOTRACK_CACHE_DIR"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("ROBOTRACK_CACHE_DIR", None)
    else:
        os.environ["ROBOTRACK_CACHE_DIR"] = old
