"""The top-level API: every public name resolves, lazily, to the stage that defines it."""

from __future__ import annotations

import subprocess
import sys

import pytest

import robotrack as rt


@pytest.mark.parametrize("name", rt.__all__)
def test_every_public_name_resolves(name):
    assert getattr(rt, name) is not None
    assert name in dir(rt)


def test_names_are_the_stages_own():
    from robotrack.backlit.stage import TrackResult, track
    from robotrack.batch import BatchResult, run_batch
    from robotrack.fitting import FitResult, fit
    from robotrack.grains.stage import GrainsResult, locate_grains, measure_grains

    assert (rt.track, rt.TrackResult) == (track, TrackResult)
    assert (rt.locate_grains, rt.measure_grains, rt.GrainsResult) == (
        locate_grains,
        measure_grains,
        GrainsResult,
    )
    assert (rt.fit, rt.FitResult, rt.run_batch, rt.BatchResult) == (
        fit,
        FitResult,
        run_batch,
        BatchResult,
    )


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'tracks'"):
        rt.tracks  # noqa: B018


def test_import_is_light():
    """``import robotrack`` loads no stage, OpenCV, pandas or matplotlib (the CLI's --help
    and a notebook's first cell stay fast); the first use of a name loads its stage."""
    code = (
        "import sys, robotrack\n"
        "heavy = [m for m in ('cv2', 'pandas', 'matplotlib', 'scipy', 'robotrack.backlit',"
        " 'robotrack.grains', 'robotrack.batch') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
        "robotrack.track\n"
        "print('robotrack.backlit.stage' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    first, second = out.stdout.splitlines()
    assert first == ""
    assert second == "True"
