"""The body's shape along its arc length: co-moving coordinates and curvature of centerlines.

Pure functions over the ``centerlines.csv`` table (columns ``frame, t_s, i, x_mm, y_mm``; ``i``
= 0 at the head; lengths in mm in image coordinates, y down the image; times in s). They
return long tables with one row per centerline point, which the figures (curtain plot,
kymographs) draw and a notebook can pivot (``table.pivot(index="frame", columns="i")``).

* :func:`body_frame`: each point's arc length from the head, its position along the
  swimming axis and its lateral displacement in the frame moving with the robot, with the
  definitions of :mod:`robotrack.backlit.kinematics` (smooth centroid track = low-order
  polynomial in time fitted together with the stroke's harmonics; axis = its direction of
  travel at each instant, or the mean body orientation when the robot does not advance).
* :func:`curvature`: signed curvature κ (1/mm) along each centerline from Savitzky–Golay
  derivatives along the arc length.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..errors import RobotrackError

__all__ = [
    "BODY_FRAME_COLUMNS",
    "CURVATURE_COLUMNS",
    "body_frame",
    "centerline_points",
    "curvature",
]

#: Columns of :func:`body_frame`.
BODY_FRAME_COLUMNS = ("frame", "t_s", "i", "s_mm", "axial_mm", "lateral_mm", "forward_mm")
#: Columns of :func:`curvature`.
CURVATURE_COLUMNS = ("frame", "t_s", "i", "s_mm", "curvature_per_mm")

_NEEDED = ("frame", "t_s", "i", "x_mm", "y_mm")


def centerline_points(centerlines: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frames of a centerline table as arrays.

    Parameters
    ----------
    centerlines : pandas.DataFrame
        ``frame, t_s, i, x_mm, y_mm`` (``centerlines.csv``); frames with a missing or
        non-finite point are left out.

    Returns
    -------
    frames : ndarray of int (F,)
        Frame numbers, increasing.
    t_s : ndarray (F,)
        Their times, s.
    points : ndarray (F, N, 2)
        Centerlines head→tail, mm.

    Raises
    ------
    RobotrackError
        A missing column.
    """
    missing = [c for c in _NEEDED if c not in centerlines.columns]
    if missing:
        raise RobotrackError(f"centerline table lacks column(s) {', '.join(missing)}")
    if len(centerlines) == 0:
        return np.zeros(0, int), np.zeros(0), np.zeros((0, 0, 2))
    df = centerlines[list(_NEEDED)].sort_values(["frame", "i"])
    n = int(df["i"].max()) + 1
    frames, first = np.unique(df["frame"].to_numpy(), return_index=True)
    pts = np.full((frames.size, n, 2), np.nan)
    row = np.searchsorted(frames, df["frame"].to_numpy())
    col = df["i"].to_numpy().astype(int)
    pts[row, col, 0] = df["x_mm"].to_numpy(float)
    pts[row, col, 1] = df["y_mm"].to_numpy(float)
    t = df["t_s"].to_numpy(float)[first]
    ok = np.isfinite(pts).all(axis=(1, 2)) & np.isfinite(t)
    return frames[ok].astype(int), t[ok], pts[ok]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.hypot(v[..., 0], v[..., 1]), 1e-12)[..., None]


def _mean_orientation(points: np.ndarray) -> np.ndarray:
    """Mean TLS direction of the frames' points, oriented tail→head (2,)."""
    c = points - points.mean(axis=1, keepdims=True)
    sxx, syy = np.mean(c[..., 0] ** 2, axis=1), np.mean(c[..., 1] ** 2, axis=1)
    sxy = np.mean(c[..., 0] * c[..., 1], axis=1)
    ang = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    v = np.column_stack([np.cos(ang), np.sin(ang)])
    sign = np.sign(np.einsum("ij,ij->i", v, points[:, 0] - points[:, -1]))
    return _unit((v * np.where(sign == 0, 1.0, sign)[:, None]).sum(axis=0))


def _harmonics(f: float, fps: float, span: float, n_max: int = 3) -> list[int]:
    """Harmonics of f whose aliases at fps are distinct from 0 and from each other."""
    res, used, ks = 1.5 / max(span, 1e-9), [0.0], []
    for k in range(1, n_max + 1):
        a = abs((k * f + 0.5 * fps) % fps - 0.5 * fps)
        if all(abs(a - u) > res for u in used):
            ks.append(k)
            used.append(a)
    return ks


def _smooth_track(t: np.ndarray, com: np.ndarray, f: float):
    """Polynomial (in time) part of a fit of the centroid with the stroke's harmonics."""
    span = float(t[-1] - t[0])
    fps = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1.0
    finite_f = bool(np.isfinite(f) and f > 0)
    n_cyc = int(math.floor((span + 1.0 / fps) * f + 1e-9)) if finite_f else 0
    deg = 3 if n_cyc >= 4 else (2 if n_cyc >= 2 else 1)
    deg = min(deg, max(t.size - 1, 0))
    tm, half = float(t.mean()), max(0.5 * span, 1e-9)
    cols = [((t - tm) / half) ** j for j in range(deg + 1)]
    for k in _harmonics(f, fps, span) if finite_f else []:
        w = 2 * np.pi * k * f * (t - tm)
        cols += [np.cos(w), np.sin(w)]
    x = np.column_stack(cols)
    if x.shape[1] > t.size:  # too few frames for the harmonics: the polynomial alone
        x = x[:, : deg + 1]
    poly = np.linalg.lstsq(x, com, rcond=None)[0][: deg + 1]

    def pos(tt):
        u = (np.atleast_1d(tt) - tm) / half
        return sum(poly[j][None, :] * (u**j)[:, None] for j in range(deg + 1))

    def vel(tt):
        u = (np.atleast_1d(tt) - tm) / half
        out = np.zeros((u.size, 2))
        for j in range(1, deg + 1):
            out += j * poly[j][None, :] * (u ** (j - 1))[:, None] / half
        return out

    return pos, vel


def body_frame(
    centerlines: pd.DataFrame, *, f_hz: float | None = None, min_advance_mm: float = 0.8
) -> pd.DataFrame:
    """Every centerline point in the frame moving with the robot, and along the swimming axis.

    Parameters
    ----------
    centerlines : pandas.DataFrame
        ``frame, t_s, i, x_mm, y_mm`` (mm, s; i = 0 at the head).
    f_hz : float, optional
        Stroke frequency, Hz (``f_Hz`` of the run's summary): the centroid's oscillation at
        f and its harmonics is fitted out of the smooth track. None: measured here, as
        :mod:`robotrack.backlit.kinematics` does (dominant frequency of the tail's
        displacement from the centroid).
    min_advance_mm : float
        The robot advances when the smooth track's chord over the run exceeds this, mm;
        otherwise the swimming axis is the mean body orientation (tail→head).

    Returns
    -------
    pandas.DataFrame
        :data:`BODY_FRAME_COLUMNS`, one row per point of every complete frame:
        ``s_mm`` arc length from the head along the frame's centerline (mm);
        ``axial_mm`` position along the swimming axis (forward, towards the head, positive)
        from the smooth track's point of that instant (mm); ``lateral_mm`` signed distance
        from the axis line through that point (normal = axis turned +90° in image
        coordinates, as ``tail_lateral_mm`` of ``frames.csv``; mm); ``forward_mm`` position
        along the swimming direction in the lab: ``axial_mm`` plus the distance the smooth
        track has travelled since the first frame (mm).
    """
    frames, t, pts = centerline_points(centerlines)
    n = pts.shape[1] if pts.ndim == 3 else 0
    if frames.size < 2 or n < 2:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in BODY_FRAME_COLUMNS})
    com = pts.mean(axis=1)
    o_mean = _mean_orientation(pts)
    f = float("nan") if f_hz is None else float(f_hz)
    if not np.isfinite(f):
        from .kinematics import dominant_frequency

        normal = np.array([-o_mean[1], o_mean[0]])
        f = dominant_frequency(t, (pts[:, -1] - com) @ normal)
    pos, vel = _smooth_track(t, com, f)
    track = pos(t)
    advancing = bool(np.hypot(*(track[-1] - track[0])) > min_advance_mm)
    if advancing:
        ex = _unit(vel(t))
        tq = np.linspace(t[0], t[-1], max(257, 4 * t.size))
        speed = np.hypot(*vel(tq).T)
        path = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(tq))])
        travelled = np.interp(t, tq, path)
    else:
        ex = np.repeat(o_mean[None, :], t.size, axis=0)
        travelled = (track - track[0]) @ o_mean
    ey = np.column_stack([-ex[:, 1], ex[:, 0]])
    rel = pts - track[:, None, :]
    axial = np.einsum("tnk,tk->tn", rel, ex)
    lateral = np.einsum("tnk,tk->tn", rel, ey)
    seg = np.hypot(*np.moveaxis(np.diff(pts, axis=1), -1, 0))
    s = np.concatenate([np.zeros((t.size, 1)), np.cumsum(seg, axis=1)], axis=1)
    return pd.DataFrame(
        {
            "frame": np.repeat(frames, n),
            "t_s": np.repeat(t, n),
            "i": np.tile(np.arange(n), frames.size),
            "s_mm": s.ravel(),
            "axial_mm": axial.ravel(),
            "lateral_mm": lateral.ravel(),
            "forward_mm": (axial + travelled[:, None]).ravel(),
        }
    )


def curvature(
    centerlines: pd.DataFrame, *, window_mm: float | None = None, polyorder: int = 3
) -> pd.DataFrame:
    """Signed curvature along each centerline, from Savitzky–Golay derivatives.

    Each centerline is resampled at equal arc-length steps (the tracker's points already
    are), then x(s) and y(s) are differentiated with a Savitzky–Golay filter (a least-squares
    polynomial of order ``polyorder`` over a window of ``window_mm``, fitted to the end
    windows at the ends) and ``κ = (x' y'' - y' x'') / (x'² + y'²)^{3/2}``. With the
    derivatives taken head→tail in image coordinates (y down the image), κ > 0 where the
    tangent turns clockwise on the screen. The smoothing removes tracking noise, whose
    second derivative would otherwise swamp κ; it attenuates a wave of wavelength λ by less
    than 3 % for ``window_mm`` ≤ λ/6 (polyorder 3).

    Parameters
    ----------
    centerlines : pandas.DataFrame
        ``frame, t_s, i, x_mm, y_mm`` (mm, s; i = 0 at the head).
    window_mm : float, optional
        Length of the smoothing window along the body, mm (rounded to an odd number of
        points, at least ``polyorder + 2``). Default: 1/8 of the median body length.
    polyorder : int
        Order of the local polynomial (2 or more).

    Returns
    -------
    pandas.DataFrame
        :data:`CURVATURE_COLUMNS`: ``s_mm`` arc length from the head (mm, the resampled
        points, as many as the table's), ``curvature_per_mm`` κ (1/mm).

    Raises
    ------
    RobotrackError
        ``polyorder`` < 2, a non-positive window, or too few points per centerline.
    """
    from scipy.signal import savgol_filter

    if int(polyorder) < 2:
        raise RobotrackError(f"polyorder must be >= 2 (a curvature needs y''), got {polyorder}")
    if window_mm is not None and not (float(window_mm) > 0):
        raise RobotrackError(f"window_mm must be positive, got {window_mm}")
    frames, t, pts = centerline_points(centerlines)
    if frames.size == 0:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in CURVATURE_COLUMNS})
    n = pts.shape[1]
    if n < int(polyorder) + 2:
        raise RobotrackError(
            f"{n} points per centerline: too few for a curvature (order {polyorder})"
        )
    seg = np.hypot(*np.moveaxis(np.diff(pts, axis=1), -1, 0))
    s = np.concatenate([np.zeros((frames.size, 1)), np.cumsum(seg, axis=1)], axis=1)
    length = s[:, -1]
    u = np.linspace(0.0, 1.0, n)
    su = length[:, None] * u[None, :]
    xy = np.stack(
        [
            np.stack([np.interp(su[k], s[k], pts[k, :, d]) for k in range(frames.size)])
            for d in (0, 1)
        ],
        axis=-1,
    )
    h = np.maximum(length / (n - 1), 1e-12)[:, None]
    win_mm = 0.125 * float(np.median(length)) if window_mm is None else float(window_mm)
    w = int(round(win_mm / float(np.median(h)))) + 1  # points spanning win_mm
    w = max(w, int(polyorder) + 2)
    w += 1 - w % 2  # odd
    if w > n:
        w = n if n % 2 else n - 1
    d1 = savgol_filter(xy, w, int(polyorder), deriv=1, axis=1, mode="interp") / h[..., None]
    d2 = savgol_filter(xy, w, int(polyorder), deriv=2, axis=1, mode="interp") / h[..., None] ** 2
    num = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
    kappa = num / np.maximum(np.hypot(d1[..., 0], d1[..., 1]), 1e-12) ** 3
    return pd.DataFrame(
        {
            "frame": np.repeat(frames, n),
            "t_s": np.repeat(t, n),
            "i": np.tile(np.arange(n), frames.size),
            "s_mm": su.ravel(),
            "curvature_per_mm": kappa.ravel(),
        }
    )
