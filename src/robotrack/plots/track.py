"""Figures of the track stage: shapes over the run, one cycle co-moving, curtain plot,
tail lateral displacement, contact sheet of tracked frames.

Every function takes ``ax=None`` (a new figure when omitted) and returns the Axes. Lengths
in mm, image coordinates (x = column / px_per_mm, y = row / px_per_mm, y down the image).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "plot_contact_sheet",
    "plot_curtain",
    "plot_cycle_shapes",
    "plot_shapes",
    "plot_tail_lateral",
]


def _axes(ax, figsize=(7, 4)):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=figsize, layout="constrained")
    return ax


def _valid(points_mm: np.ndarray) -> np.ndarray:
    return np.isfinite(points_mm).all(axis=(1, 2))


def _every(t_s: np.ndarray, interval_s: float) -> np.ndarray:
    """Indices of frames about ``interval_s`` apart."""
    if len(t_s) == 0:
        return np.zeros(0, int)
    dt = float(np.median(np.diff(t_s))) if len(t_s) > 1 else interval_s
    step = max(1, int(round(interval_s / dt))) if dt > 0 else 1
    return np.arange(0, len(t_s), step)


def plot_shapes(points_mm: np.ndarray, t_s: np.ndarray, *, interval_s: float = 0.01, ax=None):
    """Tracked shapes over the run coloured by time (the paper's Fig. 1e).

    Parameters
    ----------
    points_mm : ndarray (T, N, 2)
        Centerlines head→tail, mm (NaN rows skipped).
    t_s : ndarray (T,)
        Frame times, s.
    interval_s : float
        Time between plotted shapes, s (the paper uses 10 ms).
    """
    import matplotlib as mpl

    ax = _axes(ax)
    ok = _valid(points_mm)
    idx = [i for i in _every(t_s, interval_s) if ok[i]]
    norm = mpl.colors.Normalize(vmin=float(t_s[0]), vmax=float(t_s[-1]) if len(t_s) else 1.0)
    cmap = mpl.colormaps["viridis"]
    for i in idx:
        p = points_mm[i]
        ax.plot(p[:, 0], p[:, 1], color=cmap(norm(t_s[i])), lw=1.0)
        ax.plot(p[0, 0], p[0, 1], "o", color=cmap(norm(t_s[i])), ms=2.5)
    sm = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
    ax.figure.colorbar(sm, ax=ax, label="t (s)")
    ax.set_aspect("equal", adjustable="datalim")
    if not ax.yaxis_inverted():
        ax.invert_yaxis()
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm, down the image)")
    ax.set_title("Tracked shapes (dot = head)")
    return ax


def _body_frame(points_mm: np.ndarray, heading_deg: float) -> np.ndarray:
    """Points relative to each frame's centroid, rotated so the heading points along +x."""
    h = math.radians(heading_deg)
    ex = np.array([math.cos(h), math.sin(h)])
    ey = np.array([-ex[1], ex[0]])
    rel = points_mm - points_mm.mean(axis=1, keepdims=True)
    return np.stack([rel @ ex, rel @ ey], axis=-1)


def plot_cycle_shapes(
    points_mm: np.ndarray,
    t_s: np.ndarray,
    *,
    f_hz: float,
    heading_deg: float,
    interval_s: float = 0.01,
    ax=None,
):
    """Shapes over one cycle in the frame co-moving with the centroid (the paper's Fig. 2).

    The cycle is the one in the middle of the run; shapes are rotated so that the swimming
    direction (``heading_deg``) points to the right.
    """
    import matplotlib as mpl

    ax = _axes(ax)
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
        ax.plot(p[:, 0], p[:, 1], color=cmap(phase), lw=1.0)
    sm = mpl.cm.ScalarMappable(norm=mpl.colors.Normalize(0, 1), cmap=cmap)
    ax.figure.colorbar(sm, ax=ax, label="phase in the cycle (t f)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("along the swimming axis (mm, head to the right)")
    ax.set_ylabel("lateral (mm)")
    ax.set_title(f"One cycle, co-moving with the centroid (f = {f_hz:.3g} Hz)")
    return ax


def plot_curtain(
    points_mm: np.ndarray,
    t_s: np.ndarray,
    *,
    heading_deg: float,
    v_phi_mm_s: float,
    U_r_mm_s: float,
    interval_s: float = 0.01,
    lateral_scale: float = 1.0,
    ax=None,
):
    """Curtain plot (the paper's Fig. 6a): shapes against time with v_phi and U_r drawn.

    Each shape is drawn at height ``t`` (lab frame, position along the swimming axis
    horizontally), its lateral displacement scaled by ``lateral_scale`` mm per ... and
    converted to time units so that shapes do not overlap. The line of slope ``U_r`` follows
    the head; the line of slope ``U_r - v_phi`` follows a crest of the body wave, which
    travels towards the tail at ``v_phi`` relative to the body.
    """
    ax = _axes(ax, figsize=(7, 6))
    ok = _valid(points_mm)
    if not ok.any() or not np.isfinite(heading_deg):
        ax.text(0.5, 0.5, "nothing tracked", ha="center", transform=ax.transAxes)
        return ax
    h = math.radians(heading_deg)
    ex = np.array([math.cos(h), math.sin(h)])
    ey = np.array([-ex[1], ex[0]])
    idx = [i for i in _every(t_s, interval_s) if ok[i]]
    ref = points_mm[ok].reshape(-1, 2).mean(axis=0)
    dt_plot = float(np.median(np.diff(t_s[idx]))) if len(idx) > 1 else 0.01
    lat_all = np.concatenate([(points_mm[i] - ref) @ ey for i in idx])
    lat_span = float(np.ptp(lat_all)) if lat_all.size else 1.0
    to_t = 2.5 * dt_plot / max(lat_span, 1e-6) * lateral_scale
    for i in idx:
        rel = points_mm[i] - ref
        x, y = rel @ ex, rel @ ey
        y0 = y - np.median(lat_all)
        ax.plot(x, t_s[i] + y0 * to_t, color="0.2", lw=0.8)
        ax.plot(x[0], t_s[i] + y0[0] * to_t, "o", color="C3", ms=2)
    if len(idx) > 1:
        i0 = idx[0]
        head0 = float((points_mm[i0, 0] - ref) @ ex)
        tt = np.array([t_s[idx[0]], t_s[idx[-1]]])
        if np.isfinite(U_r_mm_s):
            ax.plot(
                head0 + U_r_mm_s * (tt - tt[0]), tt, "C0-", lw=2, label=f"U_r = {U_r_mm_s:.3g} mm/s"
            )
        if np.isfinite(v_phi_mm_s) and np.isfinite(U_r_mm_s):
            c = U_r_mm_s - v_phi_mm_s
            mid = float(np.mean((points_mm[i0] - ref) @ ex))
            tt2 = np.array([tt[0], min(tt[1], tt[0] + abs(20.0 / max(abs(c), 1e-6)))])
            ax.plot(mid + c * (tt2 - tt2[0]), tt2, "C1--", lw=2,
                    label=f"v_phi = {v_phi_mm_s:.3g} mm/s (wave, relative to body)")  # fmt: skip
        ax.legend(loc="upper left", fontsize=8)
    ax.set_xlabel("position along the swimming axis (mm)")
    ax.set_ylabel("t (s); shapes offset by their lateral displacement")
    ax.set_title("Curtain plot")
    return ax


def plot_tail_lateral(
    t_s: np.ndarray, tail_lateral_mm: np.ndarray, *, A_r_mm: float, f_hz: float | None = None,
    ax=None,
):  # fmt: skip
    """Tail lateral displacement against time with the fitted amplitude ``±A_r``."""
    ax = _axes(ax, figsize=(8, 3.5))
    ok = np.isfinite(tail_lateral_mm)
    ax.plot(t_s[ok], tail_lateral_mm[ok], ".-", color="C0", ms=3, lw=0.8, label="tail")
    if ok.any() and np.isfinite(A_r_mm):
        m = float(np.mean(tail_lateral_mm[ok]))
        for s in (1, -1):
            ax.axhline(m + s * A_r_mm, color="C3", ls="--", lw=1)
        label = f"A_r = {A_r_mm:.3g} mm" + (f", f = {f_hz:.3g} Hz" if f_hz else "")
        ax.plot([], [], "C3--", label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tail lateral displacement (mm)")
    ax.legend(loc="upper right", fontsize=8)
    return ax


def plot_contact_sheet(
    tiles: list[np.ndarray],
    centerlines_px: list[np.ndarray | None],
    labels: list[str],
    *,
    ncols: int = 4,
    ax=None,
):
    """Contact sheet: image crops with the tracked centerline drawn (head marked).

    Parameters
    ----------
    tiles : list of 2-D arrays
        Crops of frames (any grey dtype), all the same shape.
    centerlines_px : list of (N, 2) arrays or None
        Centerline in each crop's pixel coordinates (x = column, y = row).
    labels : list of str
        Caption of each tile (frame number, flag).
    """
    ax = _axes(ax, figsize=(10, 6))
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
            ax.plot(cl[:, 0] + c * w, cl[:, 1] + r * h, "-", color="C1", lw=1)
            ax.plot(cl[0, 0] + c * w, cl[0, 1] + r * h, "o", color="C3", ms=3)
        ax.text(c * w + 3, r * h + 3, lab, color="yellow", fontsize=7, va="top")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title("Tracked centerline on the frames (red dot = head)")
    return ax
