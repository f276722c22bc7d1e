"""The flow map: mean velocity, fluctuations and granular temperature on a square grid.

The map is built from the spooled links and tracks in passes that each read them once,
block by block (memory does not grow with the recording):

1. **Mean flow.** Every link (a grain's step from frame ``k`` to ``k + 1``) is a velocity
   sample ``u = step * fps`` at the step's midpoint; the samples are binned into square
   cells: ``n``, the mean ``u_mm_s, v_mm_s`` and the standard deviations about it.
2. **Density.** The detections' centres per cell and frame the cell was in view, for the
   number density and ``phi / phi_o`` against a reference.
3. **Temperature.** Each sample's residual ``R = u - U(x)`` about the local mean flow ``U``
   (interpolated bilinearly between the cells' means, so that a gradient across a cell
   does not count as fluctuation) is paired with the same grain's next residual. A
   measured position is the true one plus a localisation error ``e`` (the detection's),
   so a step's residual is ``R_k = w_k + (e_{k+1} - e_k) * fps``: with ``w`` the true
   velocity fluctuation (uncorrelated from step to step) and ``e`` independent from frame
   to frame, ``E[R_k^2] = T + 2 s^2`` and ``E[R_k R_{k+1}] = -s^2`` (``s^2 = var(e)
   fps^2``): the error enters successive steps with opposite signs. Hence

   ``T = E[R_k^2] + 2 E[R_k R_{k+1}] = E[(R_k + R_{k+1})^2] - E[R_k^2]``,

   the two-step velocity variance minus the one-step one, free of the static localisation
   error. Per cell and component: the mean over the pairs whose middle point is in the cell
   of ``(R_a^2 + R_b^2) / 2 + 2 R_a R_b``; ``T_mm2_s2`` is the mean of the two components.
   Pairs with a residual beyond :data:`OUTLIER_SPREAD` standard deviations of their cell's
   velocities are left out (wrong links, jumps of a detection).
   ``T_naive_mm2_s2`` (``(R_a^2 + R_b^2) / 2``, the plain variance of single-step
   velocities) is kept beside it: at small fluctuations it is mostly localisation noise.
   What the correction cannot tell from noise: a true anticorrelation of successive steps
   (a grain rattling in its cage) is removed with it (caged jitter of 5 frames' memory:
   -11 %), and a localisation error that persists over frames (a grain's neighbours
   biasing its split the same way) is not removed.

In the robot's co-moving frame (``follow``) positions are taken relative to the head's
path (smoothed over half a second, :data:`robotrack.flow.stage.PATH_HALF_WINDOW_S`) and
rotated by the run's mean heading (``x_mm`` along it, forward; ``y_mm`` across),
velocities relative to the robot's mean velocity (a least-squares line through the head
positions) and rotated alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ._spool import Spool

__all__ = ["MAP_COLUMNS", "Grid", "MapFrame"]

#: Columns of ``flow_map.csv`` (one row per grid cell, row by row from the top left).
MAP_COLUMNS = [
    "x_mm",
    "y_mm",
    "n",
    "u_mm_s",
    "v_mm_s",
    "speed_mm_s",
    "u_std_mm_s",
    "v_std_mm_s",
    "T_mm2_s2",
    "phi_over_phi_o",
    "n_pairs",
    "T_naive_mm2_s2",
    "lab_speed_mm_s",
    "density_mm2",
    "fluidised",
]


@dataclass(frozen=True)
class Grid:
    """A square grid: lower-left corner ``(x0, y0)`` mm, ``cell`` mm, ``nx`` by ``ny``."""

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int

    @classmethod
    def covering(cls, x0: float, y0: float, x1: float, y1: float, cell: float) -> Grid:
        """The grid of ``cell`` mm cells centred on the box ``x0..x1, y0..y1`` mm."""
        nx = max(1, math.ceil((x1 - x0) / cell - 1e-9))
        ny = max(1, math.ceil((y1 - y0) / cell - 1e-9))
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        return cls(cx - 0.5 * nx * cell, cy - 0.5 * ny * cell, float(cell), nx, ny)

    @property
    def size(self) -> int:
        return self.nx * self.ny

    def index(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat cell index of points (mm), -1 outside the grid."""
        with np.errstate(invalid="ignore"):
            i = np.floor((np.asarray(x) - self.x0) / self.cell)
            j = np.floor((np.asarray(y) - self.y0) / self.cell)
        ok = (i >= 0) & (i < self.nx) & (j >= 0) & (j < self.ny)
        out = np.full(np.shape(i), -1, np.int64)
        out[ok] = (j[ok] * self.nx + i[ok]).astype(np.int64)
        return out

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres (mm), flat, row by row."""
        xc = self.x0 + (np.arange(self.nx) + 0.5) * self.cell
        yc = self.y0 + (np.arange(self.ny) + 0.5) * self.cell
        gx, gy = np.meshgrid(xc, yc)
        return gx.ravel(), gy.ravel()

    def count(self, idx: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        ok = idx >= 0
        w = None if weights is None else weights[ok]
        return np.bincount(idx[ok], weights=w, minlength=self.size).astype(float)

    def interpolate(self, values: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of per-cell ``values`` (flat; NaN cells take their
        nearest defined cell's value) at points (mm); the edge cells' values beyond their
        centres."""
        from scipy import ndimage

        grid = np.asarray(values, float).reshape(self.ny, self.nx)
        bad = ~np.isfinite(grid)
        if bad.all():
            return np.zeros(np.shape(x))
        if bad.any():
            _, (iy, ix) = ndimage.distance_transform_edt(bad, return_indices=True)
            grid = grid[iy, ix]
        fx = (np.asarray(x) - self.x0) / self.cell - 0.5
        fy = (np.asarray(y) - self.y0) / self.cell - 0.5
        return ndimage.map_coordinates(grid, [fy, fx], order=1, mode="nearest")


class MapFrame:
    """The frame the map is drawn in: the lab (``heads=None``) or the robot's.

    Parameters
    ----------
    heads : ndarray (n_frames, 2) or None
        The head's position per frame, mm (NaN where unknown).
    heading_rad : float
        The robot's mean heading, radians from +x.
    velocity_mm_s : (float, float)
        The robot's mean velocity, mm/s (lab frame).
    """

    def __init__(
        self,
        heads: np.ndarray | None = None,
        heading_rad: float = 0.0,
        velocity_mm_s: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.heads = None if heads is None else np.asarray(heads, float).reshape(-1, 2)
        self.heading_rad = float(heading_rad)
        self.velocity = np.asarray(velocity_mm_s, float)
        self._c, self._s = math.cos(self.heading_rad), math.sin(self.heading_rad)

    @property
    def comoving(self) -> bool:
        return self.heads is not None

    @property
    def name(self) -> str:
        return "robot" if self.comoving else "lab"

    def _head(self, frames: np.ndarray, mid: bool) -> np.ndarray:
        f = np.asarray(frames, np.int64)
        h = self.heads[np.clip(f, 0, len(self.heads) - 1)]
        if mid:
            h2 = self.heads[np.clip(f + 1, 0, len(self.heads) - 1)]
            h = np.where(np.isfinite(h) & np.isfinite(h2), 0.5 * (h + h2), np.fmax(h, h2))
        return h

    def positions(self, frames: np.ndarray, x: np.ndarray, y: np.ndarray, *, mid: bool = False):
        """Map coordinates (mm) of lab points of ``frames`` (``mid``: of links from frame
        ``k`` to ``k + 1``, relative to the head's mean position), and where defined."""
        if not self.comoving:
            return x, y, np.ones(len(x), bool)
        h = self._head(frames, mid)
        dx, dy = x - h[:, 0], y - h[:, 1]
        return self._c * dx + self._s * dy, -self._s * dx + self._c * dy, np.isfinite(dx)

    def to_lab(self, frames: np.ndarray, xi: np.ndarray, eta: np.ndarray):
        """Lab coordinates (mm) of map points, per frame (inverse of :meth:`positions`)."""
        if not self.comoving:
            return xi, eta
        h = self._head(frames, False)
        return h[:, 0] + self._c * xi - self._s * eta, h[:, 1] + self._s * xi + self._c * eta

    def velocities(self, u: np.ndarray, v: np.ndarray):
        """Map-frame velocities (mm/s) of lab velocities."""
        if not self.comoving:
            return u, v
        du, dv = u - self.velocity[0], v - self.velocity[1]
        return self._c * du + self._s * dv, -self._s * du + self._c * dv

    def lab_velocities(self, u: np.ndarray, v: np.ndarray):
        """Lab velocities (mm/s) of map-frame velocities."""
        if not self.comoving:
            return u, v
        return (
            self._c * u - self._s * v + self.velocity[0],
            self._s * u + self._c * v + self.velocity[1],
        )


#: Pairs with a residual beyond this many standard deviations of their cell's velocities
#: (the deviation itself computed over the residuals within that many plain deviations)
#: are left out of the temperature: a wrong link (a jump to a neighbour) is not a
#: fluctuation of the medium, and adds tens to hundreds of times a fluctuation's square.
#: On the renders this drops 1-3 % of the pairs (0.2 % of the true positions' pairs:
#: Gaussian fluctuations lose under 1 % of their variance).
OUTLIER_SPREAD = 3.5

#: Columns of the links spool: the link's first frame, the particle, its midpoint and step,
#: and the change of the section's radius (a fraction of the larger).
LINK_COLUMNS = ["frame", "particle", "x_mm", "y_mm", "dx_mm", "dy_mm", "dr"]

#: Links whose section radius changes by more than this fraction of the larger are left
#: out of the temperature: the detection changed (touching grains fused or split, a grain
#: leaving the sheet), and its centroid jumped with it. Links change by 1.4 % (median),
#: under 6 % for 95 % of them on the renders; with this test (and the clip above) the
#: rotation's temperature went from +47 % of the truth to +20 %.
STEADY_RADIUS = 0.15
#: Columns of the tracks spool.
TRACK_SPOOL_COLUMNS = ["frame", "particle", "x_mm", "y_mm", "r_mm"]


def _samples(block: np.ndarray, mframe: MapFrame, fps: float):
    """Map positions and velocities of a block of links; rows where defined."""
    f = block[:, 0]
    x, y, ok = mframe.positions(f, block[:, 2], block[:, 3], mid=True)
    u, v = mframe.velocities(block[:, 4] * fps, block[:, 5] * fps)
    return f, block[:, 1], x, y, u, v, ok


def mean_flow(links: Spool, mframe: MapFrame, grid: Grid, fps: float) -> dict[str, np.ndarray]:
    """Pass 1: per-cell sample counts and sums of the velocities and their squares."""
    acc = {k: np.zeros(grid.size) for k in ("n", "su", "sv", "suu", "svv")}
    for _, _, block in links.blocks():
        _, _, x, y, u, v, ok = _samples(block, mframe, fps)
        idx = np.where(ok, grid.index(x, y), -1)
        acc["n"] += grid.count(idx)
        acc["su"] += grid.count(idx, u)
        acc["sv"] += grid.count(idx, v)
        acc["suu"] += grid.count(idx, u * u)
        acc["svv"] += grid.count(idx, v * v)
    return acc


def _residuals(block, mframe: MapFrame, grid: Grid, fps: float, mean):
    f, p, x, y, u, v, ok = _samples(block, mframe, fps)
    ok &= block[:, 6] <= STEADY_RADIUS
    f, p, x, y, u, v = f[ok], p[ok], x[ok], y[ok], u[ok], v[ok]
    ru = u - grid.interpolate(mean[0], x, y)
    rv = v - grid.interpolate(mean[1], x, y)
    return f, p, x, y, ru, rv


def clipped_spread(
    links: Spool,
    mframe: MapFrame,
    grid: Grid,
    fps: float,
    mean: tuple[np.ndarray, np.ndarray],
    spread: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Pass 2: each cell's standard deviation of the residuals about the local mean flow,
    per component, over the residuals within :data:`OUTLIER_SPREAD` times ``spread`` (the
    plain standard deviation): the tails of wrong links and jumps left out."""
    n = [np.zeros(grid.size), np.zeros(grid.size)]
    ss = [np.zeros(grid.size), np.zeros(grid.size)]
    lim = [OUTLIER_SPREAD * np.nan_to_num(s, nan=np.inf) for s in spread]
    for _, _, block in links.blocks():
        _, _, x, y, ru, rv = _residuals(block, mframe, grid, fps, mean)
        idx = grid.index(x, y)
        cell = np.maximum(idx, 0)
        for c, r in enumerate((ru, rv)):
            keep = np.where((idx >= 0) & (np.abs(r) <= lim[c][cell]), idx, -1)
            n[c] += grid.count(keep)
            ss[c] += grid.count(keep, r * r)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(ss[0] / n[0]), np.sqrt(ss[1] / n[1])


def temperature(
    links: Spool,
    mframe: MapFrame,
    grid: Grid,
    fps: float,
    mean: tuple[np.ndarray, np.ndarray],
    spread: tuple[np.ndarray, np.ndarray],
) -> dict[str, np.ndarray]:
    """Pass 3: per-cell sums over pairs of successive links of one grain of the corrected
    (``sq``) and naive (``sn``) variance terms, their count ``np``; the global sums of
    ``R_a R_b`` (``cross``) and pairs (``pairs``) for the localisation error, and the pairs
    left out as outliers (``outliers``: a residual beyond :data:`OUTLIER_SPREAD` times its
    cell's standard deviation ``spread``, :func:`clipped_spread`)."""
    acc = {k: np.zeros(grid.size) for k in ("np", "sq", "sn")}
    cross = pairs = outliers = 0.0
    lim_u = OUTLIER_SPREAD * np.nan_to_num(spread[0], nan=np.inf)
    lim_v = OUTLIER_SPREAD * np.nan_to_num(spread[1], nan=np.inf)
    for f0, _, block in links.blocks(overlap=1):
        f, p, x, y, ru, rv = _residuals(block, mframe, grid, fps, mean)
        o = np.lexsort((f, p))
        f, p, x, y, ru, rv = f[o], p[o], x[o], y[o], ru[o], rv[o]
        pair = (p[1:] == p[:-1]) & (f[1:] == f[:-1] + 1) & (f[1:] >= f0)
        a = np.flatnonzero(pair)
        b = a + 1
        idx = grid.index(0.5 * (x[a] + x[b]), 0.5 * (y[a] + y[b]))
        good = idx >= 0
        cell = np.maximum(idx, 0)
        for r, lim in ((ru, lim_u), (rv, lim_v)):
            good &= (np.abs(r[a]) <= lim[cell]) & (np.abs(r[b]) <= lim[cell])
        outliers += float((~good & (idx >= 0)).sum())
        a, b, idx = a[good], b[good], idx[good]
        naive = 0.25 * (ru[a] ** 2 + ru[b] ** 2 + rv[a] ** 2 + rv[b] ** 2)
        prod = 0.5 * (ru[a] * ru[b] + rv[a] * rv[b])
        acc["np"] += grid.count(idx)
        acc["sn"] += grid.count(idx, naive)
        acc["sq"] += grid.count(idx, naive + 2.0 * prod)
        cross += float(prod.sum())
        pairs += len(a)
    acc["cross"] = np.array(cross)
    acc["pairs"] = np.array(pairs)
    acc["outliers"] = np.array(outliers)
    return acc


def density(
    tracks: Spool,
    mframe: MapFrame,
    grid: Grid,
    region: tuple[float, float, float, float],
    robot_frames: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pass 2: detections per cell and the cell-frames in view (cells whose centre lies in
    the analysed ``region`` of the image, mm, in the lab; less the frames the robot covered
    it: ``robot_frames`` per cell, or None)."""
    counts = np.zeros(grid.size)
    cover = np.zeros(grid.size)
    xc, yc = grid.centres()
    x0, y0, x1, y1 = region
    for f0, f1, block in tracks.blocks():
        x, y, ok = mframe.positions(block[:, 0], block[:, 2], block[:, 3])
        counts += grid.count(np.where(ok, grid.index(x, y), -1))
        frames = np.arange(f0, f1)
        if mframe.comoving:
            ff = np.repeat(frames, grid.size)
            lx, ly = mframe.to_lab(ff, np.tile(xc, len(frames)), np.tile(yc, len(frames)))
            inside = (lx >= x0) & (lx <= x1) & (ly >= y0) & (ly <= y1)
            cover += inside.reshape(len(frames), grid.size).sum(axis=0)
        else:
            inside = (xc >= x0) & (xc <= x1) & (yc >= y0) & (yc <= y1)
            cover += inside * float(len(frames))
    if robot_frames is not None:
        cover = np.maximum(cover - robot_frames, 0.0)
    return counts, cover


def map_table(
    grid: Grid,
    mframe: MapFrame,
    acc: dict[str, np.ndarray],
    temp: dict[str, np.ndarray],
    counts: np.ndarray,
    cover: np.ndarray,
    *,
    reference_density_mm2: float | None,
    fluidised_mm_s: float,
    min_samples: int,
) -> pd.DataFrame:
    """The flow map (:data:`MAP_COLUMNS`) from the passes' sums."""
    n = acc["n"]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = acc["su"] / n
        v = acc["sv"] / n
        u_std = np.sqrt(np.maximum(acc["suu"] / n - u * u, 0.0) * n / (n - 1))
        v_std = np.sqrt(np.maximum(acc["svv"] / n - v * v, 0.0) * n / (n - 1))
        t_corr = temp["sq"] / temp["np"]
        t_naive = temp["sn"] / temp["np"]
        dens = counts / (cover * grid.cell**2)
    u_std[n < 2] = np.nan
    v_std[n < 2] = np.nan
    lu, lv = mframe.lab_velocities(u, v)
    lab_speed = np.hypot(lu, lv)
    xc, yc = grid.centres()
    enough = n >= min_samples
    with np.errstate(invalid="ignore"):
        fluid = enough & (
            (lab_speed >= fluidised_mm_s) | (np.sqrt(np.maximum(t_corr, 0)) >= fluidised_mm_s)
        )
    ref = reference_density_mm2
    return pd.DataFrame(
        {
            "x_mm": xc,
            "y_mm": yc,
            "n": n.astype(np.int64),
            "u_mm_s": u,
            "v_mm_s": v,
            "speed_mm_s": np.hypot(u, v),
            "u_std_mm_s": u_std,
            "v_std_mm_s": v_std,
            "T_mm2_s2": t_corr,
            "phi_over_phi_o": dens / ref if ref else np.full(grid.size, np.nan),
            "n_pairs": temp["np"].astype(np.int64),
            "T_naive_mm2_s2": t_naive,
            "lab_speed_mm_s": lab_speed,
            "density_mm2": dens,
            "fluidised": fluid.astype(np.int64),
        }
    )[MAP_COLUMNS]
