"""Readers of camera recordings: one lazy :class:`Recording` per file, whatever the format.

``open_recording(path)`` picks the reader from the extension:

======================  ==========  =================================================
extension               format      reader
======================  ==========  =================================================
``.cine``               ``cine``    Phantom cine (hand-written, header field tables)
``.avi .mp4 .mov ...``  ``video``   OpenCV ``VideoCapture``
``.tif .tiff``          ``tiff``    tifffile, page by page
``.npy``                ``npy``     numpy memory map
``.png .bmp .jpg ...``  ``image``   one image (OpenCV), one frame
a folder                ``folder``  numbered images (png, tif, bmp, jpg), natural sort
======================  ==========  =================================================
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import RobotrackError
from ._base import Recording
from .cine import CineRecording
from .folder import FolderRecording, ImageRecording
from .npy import NpyRecording
from .tiff import TiffRecording
from .video import VideoRecording

__all__ = [
    "SUPPORTED_EXTENSIONS",
    "CineRecording",
    "FolderRecording",
    "ImageRecording",
    "NpyRecording",
    "Recording",
    "TiffRecording",
    "VideoRecording",
    "open_recording",
]

VIDEO_EXTENSIONS = (".avi", ".mp4", ".mov", ".mkv", ".m4v")
SINGLE_IMAGE_EXTENSIONS = (".png", ".bmp", ".jpg", ".jpeg")
SUPPORTED_EXTENSIONS = (
    ".cine",
    *VIDEO_EXTENSIONS,
    ".tif",
    ".tiff",
    ".npy",
    *SINGLE_IMAGE_EXTENSIONS,
)

_READERS = {".cine": CineRecording, ".tif": TiffRecording, ".tiff": TiffRecording}
_READERS.update({ext: VideoRecording for ext in VIDEO_EXTENSIONS})
_READERS[".npy"] = NpyRecording
_READERS.update({ext: ImageRecording for ext in SINGLE_IMAGE_EXTENSIONS})


def open_recording(path: str | os.PathLike, *, fps: float | None = None) -> Recording:
    """Open a recording lazily.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.cine``, video (``.avi``, ``.mp4``, ``.mov``), multi-page ``.tif``/``.tiff`` or
        ``.npy`` file, a single image (``.png``, ``.bmp``, ``.jpg``: one frame), or a
        folder of numbered images.
    fps : float, optional
        Frame rate in Hz; overrides the one stored in the file (needed where the file has
        none, e.g. an image folder without ``robotrack_meta.json``).

    Returns
    -------
    Recording
        Lazy sequence of 2-D grayscale frames; use as a context manager.

    Raises
    ------
    RobotrackError
        Missing file, unknown extension, corrupt or truncated file, zero frames, or a
        folder with no images or images of different sizes.
    """
    p = Path(path)
    if fps is not None and not (float(fps) > 0):
        raise RobotrackError(f"fps must be positive, got {fps}", path=p)
    if p.is_dir():
        return FolderRecording(p, fps=fps)
    if not p.exists():
        raise RobotrackError("no such file or folder", path=p)
    reader = _READERS.get(p.suffix.lower())
    if reader is None:
        raise RobotrackError(
            f"unknown recording format {p.suffix or '(no extension)'!r}; supported: "
            f"{', '.join(SUPPORTED_EXTENSIONS)} or a folder of images",
            path=p,
        )
    if not p.is_file():
        raise RobotrackError("not a regular file", path=p)
    return reader(p, fps=fps)
