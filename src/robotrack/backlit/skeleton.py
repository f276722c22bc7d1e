"""Centerline of a silhouette: skeleton, longest path, ends, ordering, resampling, sub-pixel.

Pure functions over numpy arrays. :func:`extract_centerline` takes a filled silhouette (a
tight box) and the darkness image around it and returns an ordered curve of ``n_points``
points equidistant in arc length:

1. Zhang-Suen thinning of the silhouette (on the tight box only), then the staircase
   corners it leaves are removed: a one-pixel-wide, 8-connected skeleton;
2. the longest geodesic path through the skeleton pixels (8-neighbours, steps 1 and
   sqrt 2) is found with two Dijkstra sweeps - spurs and side branches are dropped by
   construction;
3. about one body radius is trimmed at each end (thinning forks and bends there) and each
   end is continued to the silhouette's boundary: the mid-line of the silhouette is
   followed in half-radius steps (chord centres), then a straight line along the local
   tangent meets the boundary where the darkness falls to half the local body contrast
   (sub-pixel);
4. the curve is smoothed (cubic Savitzky-Golay over about two body diameters), resampled,
   and each interior point is moved along its normal to the darkness-weighted centre of the
   body's cross-profile (sub-pixel ridge), then resampled equidistantly again;
5. for ordering, each end gets a score: mean half-width times mean darkness over the last
   ``end_fraction`` of the length. The robot's head (magnet and thickened neck) is the
   wider, darker end.

Steps 1-5 are compiled kernels (Cython, ``_*_nb`` in ``_kernels``, built when the package is
installed): as numpy calls, their few hundred small operations a frame cost ~1.4 ms in call
overhead alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ._kernels import _centerline_nb, _longest_path_nb, _mask_path_nb, _resample_nb

__all__ = [
    "Centerline",
    "extract_centerline",
    "longest_path",
    "resample_curve",
    "tls_rms",
]


@dataclass
class Centerline:
    """A centerline in the pixel coordinates of the darkness image it was found in.

    Attributes
    ----------
    points : ndarray (n_points, 2)
        ``(x, y)`` = (column, row) at pixel centres, first end to last end, pixels.
    length_px : float
        Arc length, pixels.
    radius_px : ndarray (n_points,)
        Half-width of the silhouette at each point (distance transform), pixels.
    end_scores : tuple of float
        Head-likeness of the first and last end (width x darkness); the head is the larger.
    """

    points: np.ndarray
    length_px: float
    radius_px: np.ndarray
    end_scores: tuple[float, float]

    def reversed(self) -> Centerline:
        """The same curve ordered from the other end."""
        return Centerline(
            self.points[::-1].copy(),
            self.length_px,
            self.radius_px[::-1].copy(),
            (self.end_scores[1], self.end_scores[0]),
        )


def resample_curve(points: np.ndarray, n: int) -> np.ndarray:
    """Resample a polyline to ``n`` points equidistant in arc length.

    Parameters
    ----------
    points : ndarray (m, 2)
        Polyline vertices (any length unit).
    n : int
        Number of output points.

    Returns
    -------
    ndarray (n, 2)
        Same unit; the first and last points are kept.
    """
    return _resample_nb(np.ascontiguousarray(points, dtype=float), int(n))


def tls_rms(points: np.ndarray) -> float:
    """RMS perpendicular distance of points from their total-least-squares line.

    Parameters
    ----------
    points : ndarray (n, 2)
        Any length unit.

    Returns
    -------
    float
        Same unit; zero for collinear points.
    """
    p = points - points.mean(axis=0)
    cov = p.T @ p / len(p)
    return float(np.sqrt(max(np.linalg.eigvalsh(cov)[0], 0.0)))


def longest_path(skel: np.ndarray) -> np.ndarray:
    """Longest geodesic path through a skeleton (two Dijkstra sweeps, 8-neighbour steps of
    1 and sqrt 2 pixels): spurs and side branches are dropped by construction.

    Parameters
    ----------
    skel : ndarray of bool (h, w)
        One-pixel-wide skeleton.

    Returns
    -------
    ndarray (m, 2) of int
        ``(row, col)`` of the path's pixels in order; empty when the skeleton is empty.
    """
    return _longest_path_nb(np.ascontiguousarray(skel, dtype=bool))


def extract_centerline(
    mask: np.ndarray,
    dark: np.ndarray,
    *,
    offset: tuple[int, int] = (0, 0),
    n_points: int = 50,
    refine: bool = True,
    end_fraction: float = 0.15,
) -> Centerline | None:
    """Ordered, sub-pixel centerline of a silhouette.

    Parameters
    ----------
    mask : ndarray of bool (h, w)
        Filled silhouette in a tight box.
    dark : ndarray of float32 (H, W)
        Darkness image (dimensionless) containing the box, with room around it.
    offset : (row0, col0)
        Position of ``mask``'s top-left pixel in ``dark``, pixels.
    n_points : int
        Number of output points.
    refine : bool
        Move points to the sub-pixel ridge of the darkness.
    end_fraction : float
        Fraction of the length at each end used for the head/tail scores.

    Returns
    -------
    Centerline or None
        ``None`` when the silhouette is too small to have a centerline. Points are in
        ``dark``'s pixel coordinates (x = column, y = row, pixel centres).
    """
    r0, c0 = offset
    # junctions of the skeleton on the path (a fork near an end: the corners of the
    # magnet, the eyes of a fish): the path is cut back to the junction at each end
    pad, path_rc, junction = _mask_path_nb(np.ascontiguousarray(mask, dtype=bool))
    if len(path_rc) < 3:
        return None
    dt = cv2.distanceTransform(pad, cv2.DIST_L2, 5)
    out, length, radius, s0, s1, ok = _centerline_nb(
        path_rc, junction, dt,
        np.ascontiguousarray(dark, dtype=np.float32), int(r0), int(c0), int(n_points),
        bool(refine), float(end_fraction),
    )  # fmt: skip
    if not ok:
        return None
    return Centerline(out, float(length), radius, (float(s0), float(s1)))
