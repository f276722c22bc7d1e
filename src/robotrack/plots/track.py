"""Figures of the track stage: shapes over the run, one cycle co-moving, the curtain plot
(the paper's Fig. 6a), tail lateral displacement, contact sheet of tracked frames; and
:func:`track_figures`, every figure of a run (with the kymographs of :mod:`.kymograph`).

Every function takes ``ax=None`` (a new column-wide figure, :mod:`._style`, when omitted) and
returns the Axes; the centerlines are the ``centerlines.csv`` table (``frame, t_s, i, x_mm,
y_mm``) or, as before, a (T, N, 2) array with its times. Lengths in mm, image coordinates
(x = column / px_per_mm, y = row / px_per_mm, y down the image).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from ._lines import lines_through
from ._style import new_axes

__all__ = [
    "CURTAIN_FRAMES",
    "TRACK_FIGURES",
    "plot_contact_sheet",
    "plot_curtain",
    "plot_cycle_shapes",
    "plot_shapes",
    "plot_tail_lateral",
    "track_figures",
]


def _arrays(centerlines: Any, t_s: Any) -> tuple[np.ndarray, np.ndarray]:
    """(T, N, 2) points (NaN rows for frames without a centerline) and their times (s), from
    a ``centerlines.csv`` table (every frame from its first to its last) or from arrays."""
    if isinstance(centerlines, pd.DataFrame):
        from ..backlit.shape import centerline_points

        frames, t, pts = centerline_points(centerlines)
        if frames.size == 0:
            return np.full((0, 2, 2), np.nan), np.zeros(0)
        full = np.arange(frames[0], frames[-1] + 1)
        out = np.full((full.size, pts.shape[1], 2), np.nan)
        out[frames - frames[0]] = pts
        times = np.interp(full, frames, t) if frames.size > 1 else t.copy()
        return out, times
    if t_s is None:
        raise ValueError("t_s (s) is needed with an array of centerlines")
    return np.asarray(centerlines, float), np.asarray(t_s, float)


def _valid(points_mm: np.ndarray) -> np.ndarray:
    return np.isfinite(points_mm).all(axis=(1, 2))


def _every(t_s: np.ndarray, interval_s: float) -> np.ndarray:
    """Indices of frames about ``interval_s`` apart."""
    if len(t_s) == 0:
        return np.zeros(0, int)
    dt = float(np.median(np.diff(t_s))) if len(t_s) > 1 else interval_s
    step = max(1, int(round(interval_s / dt))) if dt > 0 else 1
    return np.arange(0, len(t_s), step)


def plot_shapes(
    points_mm: Any, t_s: np.ndarray | None = None, *, interval_s: float = 0.01, ax: Any = None
) -> Any:
    """Tracked shapes over the run coloured by time (the paper's Fig. 1e).

    Parameters
    ----------
    points_mm : ndarray (T, N, 2) or pandas.DataFrame
        Centerlines head→tail, mm (NaN rows skipped), or the ``centerlines.csv`` table
        (``frame, t_s, i, x_mm, y_mm``).
    t_s : ndarray (T,), optional
        Frame times, s (with an array only).
    interval_s : float
        Time between plotted shapes, s (the paper uses 10 ms).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    import matplotlib as mpl

    points_mm, t_s = _arrays(points_mm, t_s)
    with new_axes(ax, height_in=2.3) as ax:
        ok = _valid(points_mm)
        if not ok.any():
            ax.text(0.5, 0.5, "nothing tracked", ha="center", transform=ax.transAxes)
            return ax
        idx = [i for i in _every(t_s, interval_s) if ok[i]]
        norm = mpl.colors.Normalize(vmin=float(t_s[0]), vmax=float(t_s[-1]))
        cmap = mpl.colormaps["viridis"]
        for i in idx:
            p = points_mm[i]
            ax.plot(p[:, 0], p[:, 1], color=cmap(norm(t_s[i])), lw=0.6)
            ax.plot(p[0, 0], p[0, 1], "o", color=cmap(norm(t_s[i])), ms=1.8)
        sm = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
        ax.figure.colorbar(sm, ax=ax, label="t (s)", aspect=30, pad=0.02)
        ax.set_aspect("equal", adjustable="datalim")
        if not ax.yaxis_inverted():
            ax.invert_yaxis()
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm, down the image)")
        ax.set_title(f"Tracked shapes every {interval_s * 1e3:.3g} ms (dot = head)")
        return ax


def _body_frame(points_mm: np.ndarray, heading_deg: float) -> np.ndarray:
    """Points relative to each frame's centroid, rotated so the heading points along +x."""
    h = math.radians(heading_deg)
    ex = np.array([math.cos(h), math.sin(h)])
    ey = np.array([-ex[1], ex[0]])
    rel = points_mm - points_mm.mean(axis=1, keepdims=True)
    return np.stack([rel @ ex, rel @ ey], axis=-1)


def plot_cycle_shapes(
    points_mm: Any,
    t_s: np.ndarray | None = None,
    *,
    f_hz: float | None = None,
    heading_deg: float | None = None,
    summary: Any = None,
    interval_s: float = 0.01,
    ax: Any = None,
) -> Any:
    """Shapes over one cycle in the frame co-moving with the centroid (the paper's Fig. 2).

    The cycle is the one in the middle of the run; shapes are rotated so that the swimming
    direction (``heading_deg``) points to the right.

    Parameters
    ----------
    points_mm : ndarray (T, N, 2) or pandas.DataFrame
        Centerlines head→tail (mm) or the ``centerlines.csv`` table.
    t_s : ndarray (T,), optional
        Frame times, s (with an array only).
    f_hz, heading_deg : float, optional
        Stroke frequency (Hz) and direction of travel (degrees, ``atan2(dy, dx)`` in image
        coordinates); by default ``f_Hz`` and ``heading_deg`` of ``summary``.
    summary : mapping, optional
        The run's summary.
    interval_s : float
        Unused (kept for the older call); up to 40 shapes of the cycle are drawn.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    import matplotlib as mpl

    points_mm, t_s = _arrays(points_mm, t_s)
    f_hz = _value(f_hz, summary, "f_Hz")
    heading_deg = _value(heading_deg, summary, "heading_deg")
    with new_axes(ax, height_in=2.0) as ax:
        ok = _valid(points_mm)
        if not ok.any() or not np.isfinite(f_hz) or not np.isfinite(heading_deg) or f_hz <= 0:
            ax.text(0.5, 0.5, "no cycle measured", ha="center", transform=ax.transAxes)
            return ax
        period = 1.0 / f_hz
        t_mid = float(np.median(t_s[ok]))
        sel = ok & (t_s >= t_mid - 0.5 * period) & (t_s < t_mid + 0.5 * period)
        idx = np.flatnonzero(sel)
        if idx.size > 40:
            idx = idx[np.linspace(0, idx.size - 1, 40).round().astype(int)]
        body = _body_frame(points_mm[idx], heading_deg)
        cmap = mpl.colormaps["plasma"]
        for j, p in enumerate(body):
            phase = ((t_s[idx[j]] - t_s[idx[0]]) / period) % 1.0
            ax.plot(p[:, 0], p[:, 1], color=cmap(phase), lw=0.7)
        sm = mpl.cm.ScalarMappable(norm=mpl.colors.Normalize(0, 1), cmap=cmap)
        ax.figure.colorbar(sm, ax=ax, label="phase in the cycle (t f)", aspect=30, pad=0.02)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("along the swimming axis (mm, head to the right)")
        ax.set_ylabel("lateral (mm)")
        ax.set_title(f"One cycle, co-moving with the centroid (f = {f_hz:.3g} Hz)")
        return ax


#: Frames of reference of the curtain plot (``frame=``).
CURTAIN_FRAMES = ("lab", "comoving")
_NICE = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)


def _table(centerlines: Any, t_s: np.ndarray | None) -> pd.DataFrame:
    """The centerline table of a DataFrame or of (T, N, 2) points and their times."""
    if isinstance(centerlines, pd.DataFrame):
        return centerlines
    pts = np.asarray(centerlines, float)
    if pts.ndim != 3 or pts.shape[-1] != 2:
        raise ValueError("centerlines: a DataFrame or an array of shape (T, N, 2)")
    if t_s is None:
        raise ValueError("t_s (s) is needed with an array of centerlines")
    t = np.asarray(t_s, float)
    ok = np.flatnonzero(np.isfinite(pts).all(axis=(1, 2)))
    n = pts.shape[1]
    return pd.DataFrame(
        {"frame": np.repeat(ok, n), "t_s": np.repeat(t[ok], n), "i": np.tile(np.arange(n), ok.size),
         "x_mm": pts[ok, :, 0].ravel(), "y_mm": pts[ok, :, 1].ravel()}
    )  # fmt: skip


def _value(given: float | None, summary: Any, key: str) -> float:
    """A keyword's value, else the summary's ``key``, else NaN."""
    if given is not None:
        return float(given)
    if summary is not None and key in summary:
        try:
            return float(summary[key])
        except (TypeError, ValueError):
            return float("nan")
    return float("nan")


def _nice_up(x: float) -> float:
    """The smallest of 1, 1.5, 2, 2.5, 3, 4, 5, 6, 8 times a power of ten that is >= x."""
    if not (np.isfinite(x) and x > 0):
        return 1.0
    e = math.floor(math.log10(x))
    for m in (*_NICE, 10.0):
        if m * 10.0**e >= x * (1 - 1e-9):
            return m * 10.0**e
    return 10.0 ** (e + 1)  # pragma: no cover


def _frame_step(frames: np.ndarray, t: np.ndarray, interval_s: float) -> tuple[int, float]:
    """Frames between snapshots about ``interval_s`` apart, and the frame interval (s)."""
    if frames.size < 2:
        return 1, float(interval_s)
    dt = float(np.median(np.diff(t) / np.diff(frames)))
    return (max(1, int(round(interval_s / dt))) if dt > 0 else 1), dt


def _antinodes(x: np.ndarray, y: np.ndarray, prominence: float):
    """Local extrema of y along the body (interior points), refined by a parabola through the
    extremum and its neighbours: ((x, y) of the maxima, (x, y) of the minima)."""
    from scipy.signal import find_peaks

    out = []
    for sign in (1.0, -1.0):
        idx, _ = find_peaks(sign * y, prominence=prominence)
        xs, ys = [], []
        for j in idx:
            y0, y1, y2 = y[j - 1], y[j], y[j + 1]
            den = y0 - 2 * y1 + y2
            d = 0.5 * (y0 - y2) / den if den != 0 else 0.0
            d = float(np.clip(d, -0.5, 0.5))
            xs.append(x[j] + d * ((x[j + 1] - x[j]) if d > 0 else (x[j] - x[j - 1])))
            ys.append(y1 - 0.25 * (y0 - y2) * d)
        out.append((np.asarray(xs, float), np.asarray(ys, float)))
    return out[0], out[1]


def _curtain_rows(bf: pd.DataFrame, *, interval_s: float, f_hz: float, cycles: float,
                  max_rows: int) -> tuple[np.ndarray, float]:  # fmt: skip
    """Frames of the curtain's snapshots (``interval_s`` apart, about ``cycles`` cycles in
    the middle of the run, at most ``max_rows``) and the time between them (s)."""
    times = bf.groupby("frame")["t_s"].first()
    frames, t = times.index.to_numpy(int), times.to_numpy(float)
    step, dt = _frame_step(frames, t, interval_s)
    span = float(t[-1] - t[0])
    dur = cycles / f_hz if (np.isfinite(f_hz) and f_hz > 0) else span
    dur = min(dur, (max_rows - 1) * step * dt, span)
    t_mid = 0.5 * (t[0] + t[-1])
    lo = t_mid - 0.5 * dur
    first = frames[np.searchsorted(t, lo - 1e-9 * max(span, 1.0))]
    pick = (frames >= first) & ((frames - first) % step == 0) & (t <= lo + dur + 0.5 * dt)
    return frames[pick][:max_rows], step * dt


def plot_curtain(
    centerlines: Any,
    t_s: np.ndarray | None = None,
    *,
    summary: Any = None,
    heading_deg: float | None = None,
    v_phi_mm_s: float | None = None,
    U_r_mm_s: float | None = None,
    f_hz: float | None = None,
    interval_s: float = 0.01,
    frame: str = "lab",
    cycles: float = 2.0,
    amplitude_rows: float = 2.0,
    max_rows: int = 48,
    lateral_scale: float = 1.0,
    ax: Any = None,
) -> Any:
    """Curtain plot (the paper's Fig. 6a): snapshots stacked by time, the antinodes marked
    and the lines of slope U_r (through the head) and of the wave (through the antinodes).

    Each snapshot is drawn at the height of its time t (s, upwards), position along the
    swimming direction horizontally (mm, head to the right), its lateral displacement
    (co-moving frame, :func:`robotrack.backlit.shape.body_frame`) added vertically, scaled so
    that the largest peak-to-peak lateral displacement of the snapshots spans at least
    ``amplitude_rows`` row spacings. The data aspect is fixed, so the scale is a true
    exaggeration factor (lateral mm drawn ×K as long as a mm along the horizontal axis) and
    is stated on the vertical axis's label. The antinodes (local extrema of the lateral
    displacement along each snapshot; ▲ crests, ▼ troughs) are marked; the dashed lines
    of the wave pass through each crest's and each trough's antinodes, the solid line
    through the head. In the lab frame their slopes dx/dt are ``U_r`` (head) and
    ``U_r - v_phi`` (the wave travels towards the tail at ``v_phi`` relative to the body);
    in the co-moving frame (positions along the axis from the smooth centroid track) ``0``
    and ``-v_phi``.

    Parameters
    ----------
    centerlines : pandas.DataFrame or ndarray (T, N, 2)
        ``centerlines.csv`` (``frame, t_s, i, x_mm, y_mm``; mm, s), or centerlines head→tail
        (mm, NaN rows skipped) with their times ``t_s``.
    t_s : ndarray (T,), optional
        Frame times, s (with an array of centerlines only).
    summary : mapping, optional
        The run's summary (``summary.csv`` row, ``TrackResult.summary``): ``v_phi_mm_s``,
        ``U_r_mm_s``, ``f_Hz`` are read from it unless given as keywords.
    heading_deg : float, optional
        Accepted for the older call; unused (the axis comes from the centerlines).
    v_phi_mm_s, U_r_mm_s : float, optional
        Phase velocity of the body wave and forward speed, mm/s (NaN: that line is omitted).
    f_hz : float, optional
        Stroke frequency, Hz (the window of ``cycles`` cycles; the co-moving frame).
    interval_s : float
        Time between snapshots, s (the paper: 10 ms), rounded to whole frame intervals.
    frame : {"lab", "comoving"}
        Horizontal position in the lab (along the smooth track's path) or from the smooth
        centroid track (the frame moving with the robot).
    cycles : float
        Length of the window drawn, in cycles (in the middle of the run; at most the run).
    amplitude_rows : float
        Drawn peak-to-peak lateral displacement, in row spacings (at least; the factor is
        rounded up to 1, 1.5, 2, 2.5, 3, 4, 5, 6, 8 × 10^n).
    max_rows : int
        Most snapshots drawn (the window is shortened to hold them).
    lateral_scale : float
        Extra factor on the lateral scale.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
        Artists by ``gid``: ``snapshot_<frame>`` (each snapshot), ``head``, ``antinodes_max``,
        ``antinodes_min`` (markers), ``U_r`` and ``v_phi_max_<j>``, ``v_phi_min_<j>`` (lines).
    """
    del heading_deg  # the older call's keyword: the axis comes from the centerlines
    if frame not in CURTAIN_FRAMES:
        raise ValueError(f"frame must be one of {', '.join(CURTAIN_FRAMES)}, got {frame!r}")
    if not amplitude_rows > 0 or not lateral_scale > 0 or int(max_rows) < 2:
        raise ValueError("amplitude_rows and lateral_scale must be > 0, max_rows >= 2")
    from ..backlit.shape import body_frame

    v_phi = _value(v_phi_mm_s, summary, "v_phi_mm_s")
    U_r = _value(U_r_mm_s, summary, "U_r_mm_s")
    f = _value(f_hz, summary, "f_Hz")
    with new_axes(ax, height_in=4.2) as ax:
        bf = body_frame(_table(centerlines, t_s), f_hz=f if np.isfinite(f) else None)
        if bf["frame"].nunique() < 2:
            ax.text(0.5, 0.5, "nothing tracked", ha="center", transform=ax.transAxes)
            return ax
        rows, row_dt = _curtain_rows(bf, interval_s=interval_s, f_hz=f, cycles=cycles,
                                     max_rows=int(max_rows))  # fmt: skip
        sel = bf[bf["frame"].isin(rows)].sort_values(["frame", "i"])
        n = int(sel["i"].max()) + 1
        t_row = sel.groupby("frame")["t_s"].first().to_numpy(float)
        X = sel["forward_mm" if frame == "lab" else "axial_mm"].to_numpy(float).reshape(-1, n)
        Y = sel["lateral_mm"].to_numpy(float).reshape(-1, n)
        p2p = max(float(np.ptp(Y)), 1e-9)
        # the data aspect that fills the axes box, then the (nice) exaggeration factor
        t_ext = float(np.ptp(t_row)) + row_dt * (1.0 + amplitude_rows)
        pos, fig = ax.get_position(), ax.figure
        box = (pos.height * fig.get_figheight()) / max(pos.width * fig.get_figwidth(), 1e-9)
        aspect = box * 1.05 * max(float(np.ptp(X)), 1e-9) / max(t_ext, 1e-12)
        factor = _nice_up(amplitude_rows * row_dt / p2p * aspect * lateral_scale)
        D = t_row[:, None] + (factor / aspect) * Y  # drawn heights: s of the vertical axis
        for k, fr in enumerate(rows):
            ax.plot(X[k], D[k], color="0.15", lw=0.6, gid=f"snapshot_{fr}")
        ax.plot(X[:, 0], D[:, 0], "o", color="C0", ms=2.2, gid="head", zorder=3)
        peaks = [_antinodes(X[k], D[k], 0.04 * factor / aspect * p2p) for k in range(len(rows))]
        crests = [np.concatenate([p[0][c] for p in peaks]) for c in (0, 1)]
        troughs = [np.concatenate([p[1][c] for p in peaks]) for c in (0, 1)]
        ax.plot(*crests, "^", color="C3", ms=2.6, gid="antinodes_max", zorder=3)
        ax.plot(*troughs, "v", color="C2", ms=2.6, gid="antinodes_min", zorder=3)
        lab = frame == "lab"
        handles = []
        if np.isfinite(U_r):
            handles.append(_head_line(ax, X[:, 0], D[:, 0], U_r if lab else 0.0, row_dt))
            handles[-1].set_label(
                f"head: $U_r$ = {_speed(U_r)} mm/s" + ("" if lab else " (subtracted)")
            )
        if np.isfinite(v_phi):
            slope = (U_r - v_phi) if lab else -v_phi
            lam = v_phi / f if (np.isfinite(f) and f > 0) else float("nan")
            spread = 0.2 * float(np.median(np.ptp(X, axis=1)))
            for fam, (px, py) in (("max", crests), ("min", troughs)):
                lines = lines_through(px, py, slope=slope, period=abs(lam), spread=spread,
                                      min_points=2)  # fmt: skip
                for j, line in enumerate(lines):
                    y01 = np.array([line.t_min - 0.5 * row_dt, line.t_max + 0.5 * row_dt])
                    ax.plot(line.intercept + slope * y01, y01, "--", color="C1", lw=0.9,
                            gid=f"v_phi_{fam}_{j}")  # fmt: skip
            if np.isfinite(slope):
                rel = "slope $U_r - v_\\phi$" if lab else "slope $-v_\\phi$"
                (h,) = ax.plot([], [], "--", color="C1", lw=0.9)
                h.set_label(f"antinodes ▲▼: $v_\\phi$ = {_speed(v_phi)} mm/s ({rel})")
                handles.append(h)
        ax.set_aspect(aspect, adjustable="datalim")
        ax.set_xlabel("position along the swimming direction (mm)" if lab
                      else "position along the swimming axis, co-moving (mm)")  # fmt: skip
        ax.set_ylabel(f"t (s); lateral displacement ×{factor:g}")
        title = f"Curtain plot, snapshots every {row_dt * 1e3:.3g} ms"
        if handles:
            ax.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.0, 1.0),
                      borderaxespad=0.3, title=title, alignment="left")  # fmt: skip
        else:
            ax.set_title(title)
        return ax


def _speed(v: float) -> str:
    """A speed for a label: 3 significant digits, at most to 0.01 mm/s (no 3.6e-05)."""
    return f"{v:.3g}" if abs(v) >= 0.01 else f"{v:.2f}"


def _head_line(ax: Any, x: np.ndarray, y: np.ndarray, slope: float, row_dt: float) -> Any:
    """The line of slope ``slope`` (dx/dy) through the drawn head positions (least squares)."""
    y01 = np.array([float(y.min()) - 0.5 * row_dt, float(y.max()) + 0.5 * row_dt])
    icpt = float(np.mean(x - slope * y))
    (h,) = ax.plot(icpt + slope * y01, y01, "-", color="C0", lw=1.0, alpha=0.8, gid="U_r")
    return h


def plot_tail_lateral(
    t_s: Any, tail_lateral_mm: Any, *, A_r_mm: float, f_hz: float | None = None, ax: Any = None
) -> Any:
    """Tail lateral displacement against time with the fitted amplitude ``±A_r``.

    Parameters
    ----------
    t_s, tail_lateral_mm : array-like (T,)
        Frame times (s) and the tail's lateral displacement (mm): the ``t_s`` and
        ``tail_lateral_mm`` columns of ``frames.csv``.
    A_r_mm : float
        Tail amplitude, mm (dashed at the mean ± A_r).
    f_hz : float, optional
        Stroke frequency, Hz (in the legend).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    t_s = np.asarray(t_s, float)
    tail_lateral_mm = np.asarray(tail_lateral_mm, float)
    with new_axes(ax, height_in=1.8) as ax:
        ok = np.isfinite(tail_lateral_mm)
        ax.plot(t_s[ok], tail_lateral_mm[ok], ".-", color="C0", ms=2, lw=0.6, label="tail")
        if ok.any() and np.isfinite(A_r_mm):
            m = float(np.mean(tail_lateral_mm[ok]))
            for s in (1, -1):
                ax.axhline(m + s * A_r_mm, color="C3", ls="--", lw=0.8)
            label = f"$A_r$ = {A_r_mm:.3g} mm" + (f", f = {f_hz:.3g} Hz" if f_hz else "")
            ax.plot([], [], "C3--", lw=0.8, label=label)
        from matplotlib.ticker import MaxNLocator

        # no 2.5 steps: the tick labels' width must not change with the axes' height, or
        # the constrained layout (computed before the final ticks) can clip the label
        ax.yaxis.set_major_locator(MaxNLocator(5, steps=[1, 2, 5, 10]))
        ax.set_xlabel("t (s)")
        ax.set_ylabel("tail lateral (mm)")
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=2, borderaxespad=0.2)
        return ax


def plot_contact_sheet(
    tiles: list[np.ndarray],
    centerlines_px: list[np.ndarray | None],
    labels: list[str],
    *,
    ncols: int = 4,
    ax: Any = None,
) -> Any:
    """Contact sheet: image crops with the tracked centerline drawn (head marked).

    Parameters
    ----------
    tiles : list of 2-D arrays
        Crops of frames (any grey dtype), all the same shape.
    centerlines_px : list of (N, 2) arrays or None
        Centerline in each crop's pixel coordinates (x = column, y = row).
    labels : list of str
        Caption of each tile (frame number, flag).
    ncols : int
        Tiles per row.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    height = 4.2
    if tiles:  # the sheet's own aspect at a page's width, plus the title
        h, w = tiles[0].shape
        nc = max(1, min(ncols, len(tiles)))
        height = min(8.0, 7.0 * math.ceil(len(tiles) / nc) * h / (nc * w) + 0.35)
    with new_axes(ax, width="double", height_in=height) as ax:
        return _contact_sheet(ax, tiles, centerlines_px, labels, ncols)


def _contact_sheet(ax: Any, tiles: list, centerlines_px: list, labels: list, ncols: int) -> Any:
    if not tiles:
        ax.text(0.5, 0.5, "no frames", ha="center", transform=ax.transAxes)
        return ax
    h, w = tiles[0].shape
    ncols = max(1, min(ncols, len(tiles)))
    nrows = int(math.ceil(len(tiles) / ncols))
    sheet = np.full((nrows * h, ncols * w), np.nan)
    for j, tile in enumerate(tiles):
        r, c = divmod(j, ncols)
        t = tile.astype(float)
        lo, hi = np.percentile(t, [1, 99.5])
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = (t - lo) / max(hi - lo, 1e-9)
    ax.imshow(sheet, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    for j, (cl, lab) in enumerate(zip(centerlines_px, labels)):
        r, c = divmod(j, ncols)
        if cl is not None and np.isfinite(cl).all():
            ax.plot(cl[:, 0] + c * w, cl[:, 1] + r * h, "-", color="C1", lw=0.8)
            ax.plot(cl[0, 0] + c * w, cl[0, 1] + r * h, "o", color="C3", ms=2.5)
        ax.text(c * w + 3, r * h + 3, lab, color="yellow", fontsize=7, va="top")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title("Tracked centerline on the frames (red dot = head)")
    return ax


#: Figure files of a tracked run (``figures/<stem>.<format>``), in the order drawn.
TRACK_FIGURES = ("shapes", "cycle_shapes", "curtain", "tail_lateral", "kymograph", "contact_sheet")


def track_figures(
    centerlines: pd.DataFrame,
    frames: pd.DataFrame,
    summary: Any,
    *,
    contact_sheet: tuple[list, list, list] | None = None,
) -> dict[str, Any]:
    """Every figure of a tracked run, drawn (not saved): ``{stem: Figure}``.

    Parameters
    ----------
    centerlines : pandas.DataFrame
        ``centerlines.csv`` (``TrackResult.centerlines``).
    frames : pandas.DataFrame
        ``frames.csv`` (``TrackResult.frames``): ``t_s``, ``tail_lateral_mm``.
    summary : mapping
        The ``summary.csv`` row (``TrackResult.summary``): ``f_Hz``, ``heading_deg``,
        ``A_r_mm``, ``v_phi_mm_s``, ``U_r_mm_s``.
    contact_sheet : (tiles, centerlines_px, labels), optional
        The arguments of :func:`plot_contact_sheet` (crops of the recording, which only the
        stage reads); without them there is no ``contact_sheet`` figure.

    Returns
    -------
    dict of str to matplotlib Figure
        Keys from :data:`TRACK_FIGURES`; save each with
        ``robotrack.plots._save.save_figure(fig, folder, stem, formats=..., dpi=PNG_DPI)``
        and close it (``matplotlib.pyplot.close(fig)``).
    """
    from .kymograph import plot_kymographs

    out = {
        "shapes": plot_shapes(centerlines).figure,
        "cycle_shapes": plot_cycle_shapes(centerlines, summary=summary).figure,
        "curtain": plot_curtain(centerlines, summary=summary).figure,
        "tail_lateral": plot_tail_lateral(
            frames["t_s"],
            frames["tail_lateral_mm"],
            A_r_mm=_value(None, summary, "A_r_mm"),
            f_hz=_value(None, summary, "f_Hz"),
        ).figure,  # fmt: skip
        "kymograph": plot_kymographs(centerlines, summary)[0].figure,
    }
    if contact_sheet is not None:
        out["contact_sheet"] = plot_contact_sheet(*contact_sheet).figure
    return out
