"""The tracking drawn on the recording: ``overlay.mp4``, a video to scrub through.

:func:`draw_overlay` draws one frame (pure: an array in, a BGR array out);
:func:`write_overlay` streams a whole recording through it into an MPEG-4 file (OpenCV's
``VideoWriter``, codec ``mp4v``), frame by frame, so memory does not grow with the run.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from ..errors import RobotrackError

__all__ = ["CENTERLINE_BGR", "HEAD_BGR", "INTERPOLATED_BGR", "draw_overlay", "write_overlay"]

#: Colours (B, G, R): a measured centerline, an interpolated one, the head's disc.
CENTERLINE_BGR = (0, 255, 255)
INTERPOLATED_BGR = (0, 165, 255)
HEAD_BGR = (0, 0, 255)
#: Sub-pixel drawing: coordinates in 1/16 px.
_SHIFT = 4


def _to_8bit(frame: np.ndarray, bit_depth: int) -> np.ndarray:
    """A grey frame as uint8: integers scaled from ``bit_depth`` bits, floats clipped."""
    a = np.asarray(frame)
    if a.dtype == np.uint8:
        return a
    if np.issubdtype(a.dtype, np.integer):
        top = float(2 ** max(int(bit_depth), 1) - 1)
        return np.clip(a.astype(np.float32) * (255.0 / top), 0, 255).round().astype(np.uint8)
    return np.clip(np.nan_to_num(a.astype(np.float32)), 0, 255).round().astype(np.uint8)


def draw_overlay(
    frame: np.ndarray,
    points_px: np.ndarray,
    index: int,
    flag: str,
    *,
    bit_depth: int = 8,
) -> np.ndarray:
    """One frame with its tracking drawn on.

    Parameters
    ----------
    frame : ndarray (h, w)
        The grey frame (any integer dtype of ``bit_depth`` bits, or float grey levels).
    points_px : ndarray (N, 2)
        Its centerline head→tail, pixels (x = column, y = row); NaN: none drawn.
    index : int
        The frame number written in the top-left corner.
    flag : str
        The frame's flag ("ok", "no_robot", "interpolated:...", ...), written beside it.
    bit_depth : int
        Significant bits of an integer ``frame``.

    Returns
    -------
    ndarray (h, w, 3) uint8
        BGR image.
    """
    img = cv2.cvtColor(_to_8bit(frame, bit_depth), cv2.COLOR_GRAY2BGR)
    h, w = img.shape[:2]
    pts = np.asarray(points_px, float)
    if pts.size and np.isfinite(pts).all():
        fixed = np.round(pts * (1 << _SHIFT)).astype(np.int32).reshape(-1, 1, 2)
        colour = INTERPOLATED_BGR if flag.startswith("interpolated") else CENTERLINE_BGR
        cv2.polylines(img, [fixed], False, colour, 1, cv2.LINE_AA, _SHIFT)
        radius = max(2, round(0.012 * max(h, w)))
        cv2.circle(img, tuple(int(v) for v in fixed[0, 0]), radius << _SHIFT, HEAD_BGR, -1,
                   cv2.LINE_AA, _SHIFT)  # fmt: skip
    scale = max(0.35, min(h, w) / 400.0)
    text = f"#{index} {flag}"
    org = (4, 4 + int(round(14 * scale / 0.5)))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def write_overlay(
    frames: Iterable[np.ndarray],
    points_px: np.ndarray,
    flags: Sequence[str],
    path: str | os.PathLike,
    *,
    fps: float,
    bit_depth: int | None = None,
) -> Path:
    """Write every frame with its tracking drawn on (:func:`draw_overlay`) as MPEG-4.

    Parameters
    ----------
    frames : iterable of ndarray (h, w)
        The recording, read in order (a :class:`~robotrack.readers.Recording` streams).
    points_px : ndarray (T, N, 2)
        Centerlines head→tail per frame, pixels; NaN rows where none.
    flags : sequence of str (T,)
        Per-frame flags.
    path : path-like
        The video (``.mp4``); written beside it under a temporary name, then renamed.
        Its frames have the recording's size, except that an odd width or height is
        padded by one pixel (repeating the last column or row): MPEG-4 needs even sides.
    fps : float
        Frame rate of the video, frames per second.
    bit_depth : int, optional
        Significant bits of integer frames (default: the recording's, else 8).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    RobotrackError
        OpenCV cannot write the file, or the recording has more frames than centerlines.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    depth = int(bit_depth or getattr(frames, "bit_depth", 8) or 8)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix or '.mp4'}")
    writer = None
    try:
        for i, frame in enumerate(frames):
            if i >= len(points_px):
                raise RobotrackError("more frames than tracked frames", path=path)
            img = draw_overlay(frame, points_px[i], i, flags[i], bit_depth=depth)
            if img.shape[0] % 2 or img.shape[1] % 2:  # MPEG-4 frames have even sides
                pad_b, pad_r = img.shape[0] % 2, img.shape[1] % 2
                img = cv2.copyMakeBorder(img, 0, pad_b, 0, pad_r, cv2.BORDER_REPLICATE)
            if writer is None:
                writer = _open_writer(tmp, fps, img.shape[1], img.shape[0], path)
            writer.write(img)
    except BaseException:
        if writer is not None:
            writer.release()
        tmp.unlink(missing_ok=True)
        raise
    if writer is None:
        raise RobotrackError("no frames to write", path=path)
    writer.release()
    os.replace(tmp, path)
    return path


def _open_writer(tmp: Path, fps: float, width: int, height: int, path: Path) -> cv2.VideoWriter:
    writer = cv2.VideoWriter(
        str(tmp), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height)
    )
    if not writer.isOpened():
        writer.release()
        raise RobotrackError("OpenCV cannot write an mp4v video here", path=path)
    return writer
