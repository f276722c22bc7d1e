"""Readers of the upstream annotated figures in ``../shared/realdata/hydrogel_lasersheet_orbeez``
(``annotated_figures/``): the image inside each figure and the detections burned into it.

Shared by ``bench_grains.py real`` and ``tests/test_grains.py``; see ``SOURCES.md`` there for
what the figures are.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "MATLAB_PX_PER_MM",
    "SCAN_PX_PER_MM",
    "SCAN_SLICES",
    "matlab_slice",
    "points_in_grains",
    "scan_centres",
    "scan_slice",
]

#: The five slices of the upstream 3-D scan rendered with markers.
SCAN_SLICES = ("010", "250", "500", "750", "1000")
#: The scale the MATLAB slice is taken at: beads ~70 px across as the config's largest
#: (2 mm), px/mm.
MATLAB_PX_PER_MM = 35.0
#: The scale the scan slices are taken at: beads ~45 px across as 2 mm, px/mm.
SCAN_PX_PER_MM = 24.0


def matlab_slice(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """The MATLAB figure's slice (``matlab_detect_500.png``): the grey image inside the
    figure's axes and the white dots MATLAB burned in at the beads it detected (x, y pixels
    of that image; saturated specks of 5-9 px, the bright wall at the left edge excluded)."""
    fig = cv2.imread(str(Path(folder) / "matlab_detect_500.png"), cv2.IMREAD_GRAYSCALE)
    img = np.ascontiguousarray(fig[67:744, 124:935])  # the image inside the figure's axes
    _, _, st, cen = cv2.connectedComponentsWithStats((img >= 250).astype(np.uint8))
    a, bw, bh = st[1:, cv2.CC_STAT_AREA], st[1:, cv2.CC_STAT_WIDTH], st[1:, cv2.CC_STAT_HEIGHT]
    dots = cen[1:][(a >= 5) & (a <= 9) & (bw <= 3) & (bh <= 3) & (cen[1:, 0] > 40)]
    return img, dots


def scan_slice(folder: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """One slice of the 3-D scan (``slice_<name>.png``): the grey image inside the figure's
    white margins, with the red markers painted out, and the markers' centres (x, y pixels
    of that image, at least 8 px inside it): the bead centres the upstream 3-D detector
    placed near this slice."""
    im = cv2.imread(str(Path(folder) / f"slice_{name}.png"), cv2.IMREAD_COLOR)
    b, g, r = (im[..., i].astype(int) for i in range(3))
    red = ((r > 150) & (g < 100) & (b < 100)).astype(np.uint8)
    _, _, _, cen = cv2.connectedComponentsWithStats(red)
    grey = cv2.cvtColor(im, cv2.COLOR_BGR2GRAY)
    grey = cv2.inpaint(grey, cv2.dilate(red, np.ones((3, 3), np.uint8)), 3, cv2.INPAINT_TELEA)
    rows = np.flatnonzero((grey < 240).mean(axis=1) > 0.5)
    cols = np.flatnonzero((grey < 240).mean(axis=0) > 0.5)
    y0, x0 = rows[0] + 1, cols[0] + 1
    img = np.ascontiguousarray(grey[y0 : rows[-1], x0 : cols[-1]])
    h, w = img.shape
    marks = cen[1:] - [x0, y0]
    inside = (marks[:, 0] > 8) & (marks[:, 1] > 8) & (marks[:, 0] < w - 8) & (marks[:, 1] < h - 8)
    return img, marks[inside]


def points_in_grains(pts: np.ndarray, grains) -> np.ndarray:
    """Boolean matrix: point ``i`` (x, y pixels) inside the disc of grain ``j`` (``x_px``,
    ``y_px``, ``r_px`` of a :class:`robotrack.grains.Segmentation`'s table)."""
    gx, gy, gr = (grains[c].to_numpy() for c in ("x_px", "y_px", "r_px"))
    return np.hypot(pts[:, None, 0] - gx[None], pts[:, None, 1] - gy[None]) <= gr[None]


def scan_centres(
    folder: Path, *, min_radius_mm: float, max_radius_mm: float, reduction: int | str = "auto"
) -> dict:
    """Grains detected on each scan slice (at :data:`SCAN_PX_PER_MM`) against the scan's
    bead centres: ``counts`` (detections per slice), ``centres`` (markers), ``once``
    (markers inside exactly one grain) and ``double`` (grains holding two or more)."""
    from robotrack.grains import segment_grains

    out = {"counts": [], "centres": 0, "once": 0, "double": 0}
    for name in SCAN_SLICES:
        img, marks = scan_slice(folder, name)
        seg = segment_grains(
            img,
            px_per_mm=SCAN_PX_PER_MM,
            min_radius_mm=min_radius_mm,
            max_radius_mm=max_radius_mm,
            reduction=reduction,
        )
        inside = points_in_grains(marks, seg.grains)
        out["counts"].append(len(seg.grains))
        out["centres"] += len(marks)
        out["once"] += int((inside.sum(axis=1) == 1).sum())
        out["double"] += int((inside.sum(axis=0) >= 2).sum())
    return out
