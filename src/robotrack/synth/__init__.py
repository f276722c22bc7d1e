"""Renderer of synthetic recordings with known ground truth.

``render_robot`` (back-lit top view of the magnetoelastic robot) and ``render_grains``
(fluorescent laser-sheet sections of a polydisperse bed) are pure functions returning a
:class:`SynthResult`; :func:`write_synth` writes its frames in any writable format and the
truth beside them as ``OUT.truth.json``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SynthResult", "render_grains", "render_robot", "truth_path", "write_synth"]


@dataclass
class SynthResult:
    """A rendered recording and its ground truth.

    Attributes
    ----------
    frames : callable returning an iterable of 2-D arrays
        ``frames()`` yields the frames in order (uint8 or uint16, shape ``(height, width)``);
        it is a callable so that long recordings are streamed, never held whole.
    n_frames : int
        Number of frames ``frames()`` yields.
    fps : float
        Frame rate, frames per second.
    truth : dict
        JSON-serialisable ground truth (units in the key names: mm, s, Hz).
    bit_depth : int
        Significant bits per pixel of the frames.
    """

    frames: Callable[[], Iterable[np.ndarray]]
    n_frames: int
    fps: float
    truth: dict[str, Any] = field(default_factory=dict)
    bit_depth: int = 8

    def array(self) -> np.ndarray:
        """All frames as one ``(n_frames, height, width)`` array (for small renders)."""
        return np.stack(list(self.frames()))


def truth_path(out: str | os.PathLike) -> Path:
    """``OUT.truth.json`` beside a recording ``OUT`` (file or folder)."""
    out = Path(out)
    return out.with_name(out.name.rstrip("/") + ".truth.json")


def write_synth(result: SynthResult, out: str | os.PathLike, **writer_options: Any) -> Path:
    """Write a rendered recording to ``out`` and its truth to ``OUT.truth.json``.

    The format follows ``out``'s extension (.avi, .mp4, .tif, .cine, .npy) or, for a path
    without extension, a folder of numbered PNG images.
    """
    from ..report import write_json
    from ..writers import write_recording

    path = write_recording(
        out,
        result.frames(),
        fps=result.fps,
        bit_depth=result.bit_depth,
        n_frames=result.n_frames,
        **writer_options,
    )
    write_json(result.truth, truth_path(out))
    return Path(path)


def render_robot(case: Any = None, **options: Any) -> SynthResult:
    """Render a back-lit recording of the robot; see :func:`robotrack.synth.robot.render_robot`
    (``case`` a :class:`robotrack.synth.robot.RobotCase`, ``options`` its fields to change)."""
    from .robot import render_robot as _render

    return _render(case, **options)


def render_grains(**options: Any) -> SynthResult:
    """Render a laser-sheet recording of the bed; see :mod:`robotrack.synth.grains`."""
    from .grains import render_grains as _render

    return _render(**options)
