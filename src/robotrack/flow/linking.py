"""Linking grains detected in successive laser-sheet frames into tracks.

:class:`GrainLinker` links one frame at a time (streaming: it keeps only the previous
frame), :func:`link_grains` links a whole table of detections. Each grain of the previous
frame is predicted where its neighbours' last steps carry it (the median step of its
:data:`NEIGHBOURS` nearest grains linked in the previous frame, within ``4 max_step``: the
local mean flow, robust to a wrong link among them; no step known: where it was), and is
joined to the detection nearest that prediction, the cost being the squared distance plus
the squared difference of section radii (a grain keeps its section from frame to frame;
neighbours in a polydisperse bed rarely have the same). Pairs farther apart than
``max_step_mm`` from the prediction, or whose radii differ by more than ``radius_tolerance``
of the larger, are never joined. Conflicts are resolved by repeatedly accepting the pairs
that are each other's cheapest (greedy minimum cost). The frame's links then predict once
more (the median step of each grain's linked neighbours in *this* frame), and the frame is
linked again from those predictions: this recovers the first frames, where no step is known
yet, and grains whose neighbourhood changed speed.

``method="trackpy"`` links with trackpy's linker (:func:`trackpy.linking.link_iter`, its
``"recursive"`` subnet solver) fed with the same neighbour prediction, the radius as a third
coordinate; it is kept for comparison (``benchmarks/bench_flow.py``): as accurate at 3 px
a frame, 2-4 times slower; see ``docs/stages/flow.rst``.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from ..errors import RobotrackError

__all__ = [
    "LINK_METHODS",
    "NEIGHBOURS",
    "TRACK_COLUMNS",
    "GrainLinker",
    "TrackStream",
    "link_grains",
    "make_linker",
]

#: Linking methods of :func:`link_grains`.
LINK_METHODS = ("predictive", "trackpy")
#: Columns of ``tracks.csv`` (one row per detected grain per frame).
TRACK_COLUMNS = ["frame", "t_s", "particle", "x_mm", "y_mm", "r_mm"]
#: Neighbours whose median step predicts a grain's next position.
NEIGHBOURS = 8
#: Candidates looked at per predicted grain (the nearest detections).
_CANDIDATES = 4


def _cheapest_pairs(i: np.ndarray, j: np.ndarray, cost: np.ndarray, n_i: int, n_j: int):
    """Greedy minimum-cost matching of candidate pairs ``(i, j, cost)``: pairs that are
    each other's cheapest are accepted, round after round. Returns, for each ``i``, its
    ``j`` or -1."""
    match = np.full(n_i, -1, np.int64)
    while len(cost):
        o = np.lexsort((cost, i))
        i, j, cost = i[o], j[o], cost[o]
        first = np.r_[True, i[1:] != i[:-1]]
        best_j = np.full(n_i, -1, np.int64)
        best_j[i[first]] = j[first]
        o = np.lexsort((cost, j))
        jo = j[o]
        first = np.r_[True, jo[1:] != jo[:-1]]
        best_i = np.full(n_j, -1, np.int64)
        best_i[jo[first]] = i[o][first]
        mutual = (best_j[i] == j) & (best_i[j] == i)
        if not mutual.any():
            break
        match[i[mutual]] = j[mutual]
        taken = np.zeros(n_j, bool)
        taken[j[mutual]] = True
        keep = (match[i] < 0) & ~taken[j]
        i, j, cost = i[keep], j[keep], cost[keep]
    return match


def _median_steps(
    xy_known: np.ndarray, steps: np.ndarray, xy: np.ndarray, radius: float
) -> np.ndarray:
    """Median step (n, 2) of the :data:`NEIGHBOURS` nearest known steps within ``radius``
    of each point; NaN where none."""
    out = np.full((len(xy), 2), np.nan)
    if len(xy_known) == 0 or len(xy) == 0:
        return out
    k = min(NEIGHBOURS, len(xy_known))
    d, j = cKDTree(xy_known).query(xy, k=k, distance_upper_bound=radius)
    d, j = d.reshape(len(xy), k), j.reshape(len(xy), k)
    ok = np.isfinite(d)
    count = ok.sum(axis=1)
    has = count > 0
    jj = np.where(ok, j, 0)
    lo = np.maximum(count - 1, 0) // 2  # the middle one(s) of the valid, sorted first
    hi = count // 2
    for c in range(2):
        v = np.sort(np.where(ok, steps[jj, c], np.inf), axis=1)
        m = 0.5 * (np.take_along_axis(v, lo[:, None], 1) + np.take_along_axis(v, hi[:, None], 1))
        out[has, c] = m[has, 0]
    return out


class GrainLinker:
    """Links grains frame by frame; keeps only the previous frame.

    Parameters
    ----------
    max_step_mm : float
        Largest distance between a grain's predicted and detected positions, mm.
    radius_tolerance : float
        Largest difference of section radii of a linked pair, as a fraction of the larger
        (dimensionless).
    radius_weight : float
        Weight of the radii's difference against the distance in the cost (dimensionless).

    Notes
    -----
    :meth:`add` takes one frame's detections and returns their particle ids and, for each,
    the index of the detection of the previous frame it is linked to (-1 for a new track).
    Particle ids count up from 0 in order of appearance.
    """

    def __init__(
        self, *, max_step_mm: float, radius_tolerance: float = 0.5, radius_weight: float = 1.0
    ) -> None:
        if not (np.isfinite(max_step_mm) and max_step_mm > 0):
            raise RobotrackError(f"the largest step must be > 0 mm, got {max_step_mm}")
        if not radius_tolerance > 0:
            raise RobotrackError(f"the radius tolerance must be > 0, got {radius_tolerance}")
        self.max_step_mm = float(max_step_mm)
        self.radius_tolerance = float(radius_tolerance)
        self.radius_weight = float(radius_weight)
        self._xy = np.zeros((0, 2))
        self._r = np.zeros(0)
        self._step = np.zeros((0, 2))
        self._pid = np.zeros(0, np.int64)
        self.n_particles = 0

    def _candidates(self, pred: np.ndarray, xy: np.ndarray, r: np.ndarray, tree: cKDTree):
        k = min(_CANDIDATES, len(xy))
        d, j = tree.query(pred, k=k, distance_upper_bound=self.max_step_mm)
        d, j = d.reshape(len(pred), k), j.reshape(len(pred), k)
        i = np.broadcast_to(np.arange(len(pred))[:, None], d.shape)
        ok = np.isfinite(d)
        i, j, d = i[ok], j[ok], d[ok]
        rp = self._r[i]
        dr = np.abs(rp - r[j])
        ok = dr <= self.radius_tolerance * np.maximum(rp, r[j])
        i, j, d, dr = i[ok], j[ok], d[ok], dr[ok]
        return i, j, d * d + (self.radius_weight * dr) ** 2

    def _match(self, pred: np.ndarray, xy: np.ndarray, r: np.ndarray, tree: cKDTree):
        i, j, cost = self._candidates(pred, xy, r, tree)
        return _cheapest_pairs(i, j, cost, len(pred), len(xy))

    def add(self, xy_mm: np.ndarray, r_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link one frame.

        Parameters
        ----------
        xy_mm : ndarray (n, 2)
            Detected centres, mm.
        r_mm : ndarray (n,)
            Section radii, mm.

        Returns
        -------
        particle : ndarray of int64 (n,)
        previous : ndarray of int64 (n,)
            Index into the previous frame's detections, -1 for a grain not linked.
        """
        xy = np.asarray(xy_mm, float).reshape(-1, 2)
        r = np.asarray(r_mm, float).reshape(-1)
        n = len(xy)
        prev = np.full(n, -1, np.int64)
        if len(self._xy) and n:
            known = np.isfinite(self._step[:, 0])
            radius = 4.0 * self.max_step_mm
            step = _median_steps(self._xy[known], self._step[known], self._xy, radius)
            step = np.where(np.isfinite(step), step, 0.0)
            tree = cKDTree(xy)
            match = self._match(self._xy + step, xy, r, tree)
            m = match >= 0
            if m.any():  # predict again from this frame's links, and link again
                now = _median_steps(self._xy[m], xy[match[m]] - self._xy[m], self._xy, radius)
                step = np.where(np.isfinite(now), now, step)
                match = self._match(self._xy + step, xy, r, tree)
                m = match >= 0
            prev[match[m]] = np.flatnonzero(m)
        linked = prev >= 0
        pid = np.empty(n, np.int64)
        pid[linked] = self._pid[prev[linked]]
        n_new = int(n - linked.sum())
        pid[~linked] = np.arange(self.n_particles, self.n_particles + n_new)
        self.n_particles += n_new
        steps = np.full((n, 2), np.nan)
        steps[linked] = xy[linked] - self._xy[prev[linked]]
        self._xy, self._r, self._step, self._pid = xy, r, steps, pid
        return pid, prev


class _TrackpyLinker:
    """The same interface as :class:`GrainLinker`, linking with trackpy's linker fed with
    the neighbour prediction (radius as a third coordinate, weighted as in the cost)."""

    def __init__(self, *, max_step_mm: float, radius_weight: float = 1.0, **_: float) -> None:
        self.max_step_mm = float(max_step_mm)
        self.radius_weight = float(radius_weight)
        self._known_xy = np.zeros((0, 2))
        self._known_step = np.zeros((0, 2))
        self._prev_xy = np.zeros((0, 2))
        self._prev_lab = np.zeros(0, np.int64)
        self.n_particles = 0
        self._queue: list[tuple[int, np.ndarray]] = []
        self._gen: Iterator | None = None

    def _predict(self, t1, particles):
        pos = np.array([p.pos for p in particles], float).reshape(-1, 3)
        step = _median_steps(self._known_xy, self._known_step, pos[:, :2], 4 * self.max_step_mm)
        pos[:, :2] += np.where(np.isfinite(step), step, 0.0)
        return pos

    def _feed(self):
        while True:
            yield self._queue.pop(0)

    def add(self, xy_mm: np.ndarray, r_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from trackpy.linking import link_iter

        xy = np.asarray(xy_mm, float).reshape(-1, 2)
        r = np.asarray(r_mm, float).reshape(-1)
        if self._gen is None:
            self._t = 0
            self._gen = link_iter(
                self._feed(), self.max_step_mm, predictor=self._predict, link_strategy="recursive"
            )
        self._queue.append((self._t, np.column_stack([xy, self.radius_weight * r])))
        self._t += 1
        _, labels = next(self._gen)
        lab = np.asarray(labels, np.int64)
        prev = np.full(len(xy), -1, np.int64)
        common, ia, ib = np.intersect1d(self._prev_lab, lab, return_indices=True)
        prev[ib] = ia
        self._known_xy, self._known_step = xy[ib], xy[ib] - self._prev_xy[ia]
        self._prev_xy, self._prev_lab = xy, lab
        self.n_particles = max(self.n_particles, int(lab.max()) + 1 if len(lab) else 0)
        return lab, prev


def make_linker(
    method: str, *, max_step_mm: float, radius_tolerance: float = 0.5
) -> GrainLinker | _TrackpyLinker:
    """A streaming linker of ``method`` (:data:`LINK_METHODS`)."""
    if method not in LINK_METHODS:
        raise RobotrackError(
            f"unknown linking method {method!r} (choose from {', '.join(LINK_METHODS)})"
        )
    if method == "trackpy":
        import trackpy

        trackpy.quiet()
        return _TrackpyLinker(max_step_mm=max_step_mm)
    return GrainLinker(max_step_mm=max_step_mm, radius_tolerance=radius_tolerance)


class TrackStream:
    """A linker of ``method`` whose particle ids stay unique across its restarts: a frame
    with no detections (or :meth:`restart`) ends every track.

    Parameters are those of :func:`make_linker`.
    """

    def __init__(self, method: str, *, max_step_mm: float, radius_tolerance: float = 0.5):
        self._kw = {"max_step_mm": max_step_mm, "radius_tolerance": radius_tolerance}
        self.method = method
        self._linker = make_linker(method, **self._kw)
        self._offset = 0

    @property
    def n_particles(self) -> int:
        return self._offset + self._linker.n_particles

    def restart(self) -> None:
        self._offset += self._linker.n_particles
        self._linker = make_linker(self.method, **self._kw)

    def add(self, xy_mm: np.ndarray, r_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`GrainLinker.add`."""
        if len(xy_mm) == 0:
            self.restart()
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        pid, prev = self._linker.add(xy_mm, r_mm)
        return pid + self._offset, prev


def link_grains(
    detections: pd.DataFrame,
    *,
    max_step_mm: float | None = None,
    fps: float | None = None,
    method: str = "predictive",
    radius_tolerance: float = 0.5,
) -> pd.DataFrame:
    """Link per-frame grain detections into tracks.

    Parameters
    ----------
    detections : pandas.DataFrame
        One row per grain per frame: ``frame`` (int), ``x_mm``, ``y_mm``, ``r_mm``
        (centre and section radius, mm), as in ``detections.csv`` of ``robotrack grains``
        or :func:`robotrack.locate_grains` with a ``frame`` column. Other columns are kept.
    max_step_mm : float, optional
        Largest distance between a grain's predicted and detected positions from one frame
        to the next, mm. Default: the median section radius of the detections.
    fps : float, optional
        Frame rate, Hz, for the ``t_s`` column (NaN without it).
    method : {"predictive", "trackpy"}
        The linker (see :mod:`robotrack.flow.linking`).
    radius_tolerance : float
        Largest difference of section radii of a linked pair, as a fraction of the larger.

    Returns
    -------
    pandas.DataFrame
        :data:`TRACK_COLUMNS` (``particle``: an id stable across the frames a grain is
        linked in, int), then the detections' other columns; sorted by frame (frames in
        increasing order; a frame missing from the table breaks every track).
    """
    need = {"frame", "x_mm", "y_mm", "r_mm"}
    if not need <= set(detections.columns):
        missing = ", ".join(sorted(need - set(detections.columns)))
        raise RobotrackError(f"the detections lack columns {missing}")
    det = detections.sort_values("frame", kind="stable").reset_index(drop=True)
    if max_step_mm is None:
        if det.empty:
            raise RobotrackError("no detections to link")
        max_step_mm = float(np.median(det["r_mm"]))
    stream = TrackStream(method, max_step_mm=max_step_mm, radius_tolerance=radius_tolerance)
    pid = np.full(len(det), -1, np.int64)
    frames = det["frame"].to_numpy()
    xy = det[["x_mm", "y_mm"]].to_numpy(float)
    r = det["r_mm"].to_numpy(float)
    last = None
    bounds = np.flatnonzero(np.r_[True, frames[1:] != frames[:-1], True])[: len(det) + 1]
    for a, b in zip(bounds[:-1], bounds[1:]):
        if last is not None and frames[a] != last + 1:  # a missing frame: tracks end
            stream.restart()
        pid[a:b], _ = stream.add(xy[a:b], r[a:b])
        last = frames[a]
    out = det.copy()
    out["particle"] = pid
    out["t_s"] = frames / float(fps) if fps else np.nan
    rest = [c for c in out.columns if c not in TRACK_COLUMNS]
    return out[TRACK_COLUMNS + rest]
