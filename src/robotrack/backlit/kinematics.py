"""Run kinematics from head→tail centerlines: f, A_r, A_b, v_phi, U_r and their spread.

Pure functions over numpy arrays (mm, s). Definitions (tracking issue, "Kinematics"; the
paper's quantities in the frame moving with the robot):

* **centroid**: mean of the (arc-length equidistant) centerline points of a frame;
  **orientation**: the TLS direction of a frame's points, pointing tail→head.
* **f** (``f_Hz``): dominant frequency of the tail's lateral displacement. It is found on
  the tail's displacement from the centroid, across the mean orientation, by a
  least-squares (Lomb-Scargle) periodogram that tolerates missing frames, refined to the
  exact maximum of the least-squares sinusoid fit.
* The run is cut into **blocks** of whole cycles (one cycle, or as many as needed to have
  at least ``min_block_samples`` frames and the frames for the harmonic fit). The
  centroid's **smooth track** is a cubic polynomial in time (lower order for runs of fewer
  than 4 cycles) fitted over the whole run together with the stroke's harmonics, so the
  stroke's own oscillation (recoil) is not part of it.
* **Co-moving frame** ("in the frame moving with the robot"): at every frame, the
  **swimming axis** is the smooth track's direction of travel at that instant (it turns
  with a turning robot) when the robot advances (over the run, more than
  ``min_advance_mm``), otherwise its block's mean orientation; **lateral displacement** is
  the signed distance from the axis line through the smooth track's point of that frame
  (normal = axis turned +90° in image coordinates), the **axial position** the distance
  along the axis from the frame's centroid. For a robot swimming straight this is one fixed
  axis and line; for a turning one a fixed axis would add the path's own bend to the
  tail's lateral swing (and the chord would shorten U_r).
* ``A_r_mm``: half the peak-to-peak of the harmonic fit (up to ``n_harmonics``, within
  Nyquist) of the tail's lateral displacement in each block, averaged over blocks; each
  harmonic above the fundamental is scaled by ``sqrt(max(0, 1 - 2 se² / |c|²))`` (``|c|``
  its block-mean amplitude, ``se`` the larger of the noise from the fits' residuals and
  from the coefficients' scatter over blocks): a harmonic lost in the noise counts zero,
  since tracking noise in an unneeded harmonic can only widen the peak-to-peak.
* ``A_b_mm``: RMS distance of a frame's points from their TLS line, averaged over frames.
* ``wavelength_mm``: ``λ = 2π / |dφ/dx|``, with φ the phase of each point's lateral
  displacement at f (unwrapped along the body) and x its mean axial position (along the
  axis, not the arc), a straight-line fit over **all** points with equal weights (end
  points half: trapezoid rule, independent of the number of points), except
  that a point whose amplitude is comparable to its noise (a node, the pivot of a rigid
  rotation: its phase is undetermined) is weighted down by ``|z|² / (|z|² + 9 σ²)``. The
  weight is a smooth function of the data: a hard amplitude cut (e.g. 10 % of the
  largest) makes λ jump when a point crosses it, by a factor of 1.5 for a stroke with a
  large rigid share. λ per block, averaged over blocks; ``v_phi = f λ``.
* ``U_r_mm_s``: the forward speed in the co-moving frame, the path length of the smooth
  track over the whole cycles divided by their duration (for a straight run, the
  centroid's displacement over whole cycles per unit time); when the robot does not
  advance, the net centroid velocity along the mean orientation (0 within noise).
* ``heading_deg``: direction of travel over the run (the smooth track's chord), or the mean
  orientation, ``atan2(dy, dx)`` in image coordinates (y down).
* ``<metric>_err``: standard deviation of the metric over blocks (spread over cycles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import minimize_scalar

__all__ = ["METRICS", "dominant_frequency", "frame_table", "run_kinematics"]

#: Run metrics, in the order of ``summary.csv``.
METRICS = (
    "f_Hz",
    "A_r_mm",
    "A_b_mm",
    "v_phi_mm_s",
    "U_r_mm_s",
    "wavelength_mm",
    "length_mm",
    "heading_deg",
)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.hypot(v[..., 0], v[..., 1])
    return v / np.maximum(n, 1e-12)[..., None]


def _orientation(points: np.ndarray) -> np.ndarray:
    """TLS direction of each frame's points (T, 2), oriented tail→head."""
    c = points - points.mean(axis=1, keepdims=True)
    sxx = np.mean(c[..., 0] ** 2, axis=1)
    syy = np.mean(c[..., 1] ** 2, axis=1)
    sxy = np.mean(c[..., 0] * c[..., 1], axis=1)
    ang = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    v = np.column_stack([np.cos(ang), np.sin(ang)])
    ht = points[:, 0] - points[:, -1]
    sign = np.sign(np.einsum("ij,ij->i", v, ht))
    sign[sign == 0] = 1
    return v * sign[:, None]


def _bend_rms(points: np.ndarray) -> np.ndarray:
    """RMS distance from the TLS line per frame (T,), same unit as the points."""
    c = points - points.mean(axis=1, keepdims=True)
    sxx = np.mean(c[..., 0] ** 2, axis=1)
    syy = np.mean(c[..., 1] ** 2, axis=1)
    sxy = np.mean(c[..., 0] * c[..., 1], axis=1)
    tr, det = sxx + syy, sxx * syy - sxy**2
    lam_min = 0.5 * tr - np.sqrt(np.maximum(0.25 * tr**2 - det, 0.0))
    return np.sqrt(np.maximum(lam_min, 0.0))


def _centroid_harmonics(f: float, fps: float, span: float, n_max: int = 3) -> list[int]:
    """Harmonics of f whose aliases (sampled at fps) are distinct from 0 and each other."""
    res = 1.5 / max(span, 1e-9)
    used = [0.0]
    ks = []
    for k in range(1, n_max + 1):
        a = abs((k * f + 0.5 * fps) % fps - 0.5 * fps)
        if all(abs(a - u) > res for u in used):
            ks.append(k)
            used.append(a)
    return ks or [1]


def _design(t: np.ndarray, f: float, n_harm, *, trend: bool) -> np.ndarray:
    cols = [np.ones_like(t)]
    if trend:
        cols.append(t)
    ks = range(1, n_harm + 1) if isinstance(n_harm, int) else n_harm
    for k in ks:
        w = 2 * np.pi * k * f * t
        cols += [np.cos(w), np.sin(w)]
    return np.column_stack(cols)


def _ls_rss(t: np.ndarray, y: np.ndarray, f: float) -> float:
    """Residual sum of squares of a sinusoid at ``f`` with offset and linear trend."""
    x = _design(t, f, 1, trend=True)
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = y - x @ coef
    return float(r @ r)


def _lomb_scargle(t: np.ndarray, y: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Classical Lomb-Scargle periodogram (unnormalised), vectorised in chunks."""
    out = np.empty(omega.size)
    for a in range(0, omega.size, 256):
        w = omega[a : a + 256, None]
        tau = np.arctan2(np.sin(2 * w * t).sum(axis=1), np.cos(2 * w * t).sum(axis=1)) / (
            2 * w[:, 0]
        )
        arg = w * (t[None, :] - tau[:, None])
        c, s = np.cos(arg), np.sin(arg)
        yc, ys = c @ y, s @ y
        cc, ss = (c * c).sum(axis=1), (s * s).sum(axis=1)
        out[a : a + 256] = 0.5 * (yc**2 / np.maximum(cc, 1e-12) + ys**2 / np.maximum(ss, 1e-12))
    return out


def dominant_frequency(
    t: np.ndarray, y: np.ndarray, *, f_min: float | None = None, f_max: float | None = None
) -> float:
    """Dominant frequency of a (possibly gappy) signal.

    Parameters
    ----------
    t : ndarray
        Sample times, s.
    y : ndarray
        Signal (any unit).
    f_min, f_max : float, optional
        Search range, Hz (default: one cycle over the span up to the Nyquist frequency of
        the median sampling interval).

    Returns
    -------
    float
        Frequency, Hz (NaN when it cannot be determined).
    """
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    if t.size < 6:
        return float("nan")
    span = t[-1] - t[0]
    dt = float(np.median(np.diff(t)))
    if span <= 0 or dt <= 0:
        return float("nan")
    f_lo = f_min if f_min is not None else 0.8 / span
    f_hi = f_max if f_max is not None else 0.5 / dt
    if f_hi <= f_lo:
        return float("nan")
    tc = t - t.mean()
    yd = y - np.polyval(np.polyfit(tc, y, 2), tc)
    if np.std(yd) <= 0:
        return float("nan")
    coarse = _fft_peak(t, yd - yd.mean(), dt, f_lo, f_hi)
    if coarse is None:  # irregular sampling: Lomb-Scargle on a grid
        n_grid = int(np.clip(10 * (f_hi - f_lo) * span, 200, 20000))
        freqs = np.linspace(f_lo, f_hi, n_grid)
        power = _lomb_scargle(tc, yd - yd.mean(), 2 * np.pi * freqs)
        j = int(np.argmax(power))
        peak, step = float(freqs[j]), float(freqs[1] - freqs[0])
    else:
        peak, step = coarse
    lo, hi = max(peak - 2 * step, f_lo), min(peak + 2 * step, f_hi)
    res = minimize_scalar(
        lambda f: _ls_rss(tc, y, f), bounds=(lo, hi), method="bounded",
        options={"xatol": 1e-7 * max(peak, 1e-3)},
    )  # fmt: skip
    return float(res.x)


def _fft_peak(
    t: np.ndarray, y: np.ndarray, dt: float, f_lo: float, f_hi: float
) -> tuple[float, float] | None:
    """Coarse spectral peak of samples on a regular grid (a few missing): the periodogram of
    the series with the missing samples interpolated, zero-padded 10x (the Lomb-Scargle
    periodogram of regular samples, ~100x cheaper). Returns (frequency, grid step) in Hz, or
    ``None`` when the samples are not on a grid of step ``dt`` or more than 10 % are missing.
    """
    k = (t - t[0]) / dt
    ki = np.round(k).astype(np.int64)
    if np.max(np.abs(k - ki)) > 1e-3 or ki[-1] + 1 > 1.1 * t.size:
        return None
    grid = np.interp(np.arange(ki[-1] + 1), ki, y)
    n_pad = 1 << int(math.ceil(math.log2(10 * grid.size)))
    power = np.abs(np.fft.rfft(grid, n=n_pad)) ** 2
    freqs = np.fft.rfftfreq(n_pad, d=dt)
    band = np.flatnonzero((freqs >= f_lo) & (freqs <= f_hi))
    if band.size == 0:
        return None
    j = int(band[np.argmax(power[band])])
    return float(freqs[j]), float(freqs[1] - freqs[0])


def _n_harm(fps: float, f: float, n_harmonics: int) -> int:
    return int(max(1, min(n_harmonics, math.floor(0.45 * fps / f))))


def _half_p2p(coef: np.ndarray, n_harm: int) -> float:
    ph = np.linspace(0, 2 * np.pi, 512, endpoint=False)
    y = np.zeros_like(ph)
    for k in range(1, n_harm + 1):
        y += coef[2 * k - 1] * np.cos(k * ph) + coef[2 * k] * np.sin(k * ph)
    return float(0.5 * (y.max() - y.min()))


def _wavelength(
    coef_c: np.ndarray, coef_s: np.ndarray, axial: np.ndarray, noise2: np.ndarray | None = None
) -> float:
    """λ (mm) from the phase of each point's lateral displacement at f against its axial
    position: a straight-line fit of the phase unwrapped along the body, every point with
    the same weight (the two end points half: the trapezoid rule, so that the fit stands for
    the integral along the body and does not depend on the number of points) as long as its
    amplitude is well above the noise. A point whose
    amplitude is comparable to the noise (a node, the pivot of a rigid rotation) has an
    undetermined phase: it is weighted by ``|z|² / (|z|² + 9 σ²)`` (σ² = ``noise2``, the
    noise power of its complex amplitude), i.e. half weight at 3 σ. This weight is a smooth
    function of the data, so no point drops in or out of the fit abruptly."""
    z = coef_c - 1j * coef_s
    a2 = np.abs(z) ** 2
    if a2.max() <= 0:
        return float("inf")
    n2 = np.zeros_like(a2) if noise2 is None else np.asarray(noise2, float)
    # exactly vanishing amplitudes (noise-free shapes) have no phase at all
    w = a2 / (a2 + 9.0 * n2 + 1e-12 * a2.max())
    w[[0, -1]] *= 0.5  # trapezoid rule: the fit approximates the integral along the body
    keep = w > 1e-3
    if np.sum(w[keep]) < 3.0:
        return float("inf")
    phase = np.unwrap(np.angle(z[keep]))
    slope = np.polyfit(axial[keep], phase, 1, w=np.sqrt(w[keep]))[0]
    return float("inf") if abs(slope) < 1e-9 else float(2 * np.pi / abs(slope))


def run_kinematics(
    points_mm: np.ndarray,
    t_s: np.ndarray,
    *,
    fps: float,
    f_nominal: float | None = None,
    n_harmonics: int = 5,
    min_block_samples: int = 8,
    min_advance_mm: float = 0.8,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Kinematics of a run from its centerlines.

    The steps: the frames' own geometry (:func:`_frame_geometry`), the frequency of the
    tail's swing (:func:`dominant_frequency`), the net motion (:func:`_net_motion`), the
    blocks of whole cycles (:func:`_block_layout`), the smooth centroid track
    (:class:`_SmoothTrack`), the measures of each block (:func:`_measure_blocks`), the run
    metrics over the blocks (:func:`_run_metrics`) and the per-frame tail lateral
    displacement (:func:`_tail_lateral`).

    Parameters
    ----------
    points_mm : ndarray (T, N, 2)
        Centerlines head→tail, mm; NaN rows for frames without a centerline.
    t_s : ndarray (T,)
        Frame times, s.
    fps : float
        Frame rate, frames per second.
    f_nominal : float, optional
        Nominal drive frequency, Hz; the measured f is checked against it.
    n_harmonics : int
        Harmonics used to fit a cycle's waveform (limited by the Nyquist frequency).
    min_block_samples : int
        A block of whole cycles holds at least this many frames.
    min_advance_mm : float
        The robot advances when the centroid's net displacement over the run exceeds this
        (mm); otherwise the axis is the mean body orientation.

    Returns
    -------
    summary : dict
        The :data:`METRICS` and their ``_err`` (NaN when not measurable), plus ``n_cycles``,
        ``n_blocks``, ``advancing`` and ``f_check``.
    per_frame : dict of ndarray (T,)
        ``tail_lateral_mm``, ``bend_rms_mm``, ``length_mm``, ``com_x_mm``, ``com_y_mm``.
    """
    pts = np.asarray(points_mm, float)
    t = np.asarray(t_s, float)
    T = len(t)
    summary: dict[str, Any] = {m: float("nan") for m in METRICS}
    summary.update({f"{m}_err": float("nan") for m in METRICS})
    summary.update({"n_cycles": 0, "n_blocks": 0, "advancing": False, "f_check": "none"})
    valid = np.isfinite(pts).all(axis=(1, 2))
    com = np.full((T, 2), np.nan)
    bend = np.full(T, np.nan)
    length = np.full(T, np.nan)
    tail_lat = np.full(T, np.nan)
    per_frame = {
        "tail_lateral_mm": tail_lat,
        "bend_rms_mm": bend,
        "length_mm": length,
        "com_x_mm": com[:, 0],
        "com_y_mm": com[:, 1],
    }
    if valid.sum() < 2:
        return summary, per_frame
    P = pts[valid]
    tv = t[valid]
    com_v, bend[valid], length[valid], orient = _frame_geometry(P)
    com[valid] = com_v
    per_frame["com_x_mm"], per_frame["com_y_mm"] = com[:, 0], com[:, 1]
    o_mean = _unit(orient.sum(axis=0))
    summary["length_mm"] = float(np.mean(length[valid]))
    summary["A_b_mm"] = float(np.mean(bend[valid]))

    # frequency from the tail's displacement from the centroid, across the mean orientation
    n_mean = np.array([-o_mean[1], o_mean[0]])
    f = dominant_frequency(tv, (P[:, -1] - com_v) @ n_mean)
    if f_nominal is not None and f_nominal > 0:
        summary["f_check"] = _f_check(f, f_nominal)
    span = tv[-1] - tv[0]
    nh, ks_c, v_glob, advancing = _net_motion(tv, com_v, f, fps, span, n_harmonics,
                                              min_advance_mm)  # fmt: skip
    summary["advancing"] = advancing
    if not np.isfinite(f):
        axis = _unit(v_glob) if advancing else o_mean
        summary["U_r_mm_s"] = float(v_glob @ axis)
        summary["heading_deg"] = math.degrees(math.atan2(axis[1], axis[0]))
        return summary, per_frame
    summary["f_Hz"] = f
    layout = _block_layout(span, f, fps, nh, min_block_samples)
    summary["n_cycles"] = layout.n_cyc
    smooth = _SmoothTrack(tv, com_v, f, ks_c, layout.n_cyc, span)
    # the co-moving frame of every frame: axis along the smooth track's direction of travel
    # at that instant (it turns with a turning robot), or, when the robot does not advance,
    # the mean body orientation of the frame's block
    track_v = smooth.pos(tv)
    ex_v = _unit(smooth.vel(tv)) if advancing else np.repeat(o_mean[None, :], len(tv), axis=0)
    per, block_id = _measure_blocks(P, tv, com_v, orient, length[valid], track_v, ex_v,
                                    f=f, fps=fps, ks_c=ks_c, layout=layout,
                                    advancing=advancing)  # fmt: skip
    summary["n_blocks"] = len(per["A_r"])
    if not per["A_r"]:
        return summary, per_frame
    _run_metrics(summary, per, smooth, tv, v_glob, o_mean, f=f, fps=fps, nh=layout.nh,
                 n_cyc=layout.n_cyc, advancing=advancing)  # fmt: skip
    tail_lat[valid] = _tail_lateral(P, tv, track_v, ex_v, block_id, advancing)
    return summary, per_frame


def _frame_geometry(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per frame (of frames with a centerline): centroid (T, 2), bend RMS (T,), arc length
    (T,) and orientation (T, 2), in the points' unit."""
    com_v = P.mean(axis=1)
    bend = _bend_rms(P)
    length = np.hypot(*np.moveaxis(np.diff(P, axis=1), -1, 0)).sum(axis=1)
    return com_v, bend, length, _orientation(P)


def _f_check(f: float, f_nominal: float) -> str:
    """``f_check``: the measured frequency against the nominal one (Hz), within 5 %."""
    if not np.isfinite(f):
        return "not measured"
    if abs(f - f_nominal) <= 0.05 * f_nominal:
        return "ok"
    return f"differs from nominal {f_nominal:g} Hz"


def _net_motion(
    tv: np.ndarray, com_v: np.ndarray, f: float, fps: float, span: float, n_harmonics: int,
    min_advance_mm: float,
) -> tuple[int, list[int], np.ndarray, bool]:  # fmt: skip
    """The net centroid velocity (mm/s) with the stroke's oscillation fitted out, and
    whether the robot advances; also the harmonics of the fits (``nh`` for the tail, ``ks_c``
    for the centroid)."""
    nh = _n_harm(fps, f, n_harmonics) if np.isfinite(f) else 0
    tc = tv - tv.mean()
    ks_c = _centroid_harmonics(f, fps, span) if nh else []
    x = _design(tc, f, ks_c, trend=True) if nh else _design(tc, 1.0, 0, trend=True)
    coef, *_ = np.linalg.lstsq(x, com_v, rcond=None)
    v_glob = coef[1]
    return nh, ks_c, v_glob, bool(np.hypot(*v_glob) * span > min_advance_mm)


@dataclass(frozen=True)
class _Layout:
    """The blocks of whole cycles: harmonics of the tail fit, cycles per block, whole
    cycles in the run, a block's duration (s) and the number of blocks."""

    nh: int
    k_cyc: int
    n_cyc: int
    block_len: float
    n_blocks: int


def _block_layout(span: float, f: float, fps: float, nh: int, min_block_samples: int) -> _Layout:
    spc = fps / f
    # a block holds whole cycles, at least min_block_samples frames and enough frames for the
    # harmonic fit of the tail (2 nh + 1 coefficients, with some redundancy)
    # (the harmonics are limited so that one cycle can hold their fit when it has the frames)
    nh = max(1, min(nh, int((spc - 3.0) // 2)))
    k_cyc = max(1, int(math.ceil(max(min_block_samples, 2 * nh + 3) / spc - 1e-6)))
    # whole cycles in the span; the span's own last frame closes a cycle, so one frame
    # interval of slack keeps a cycle that a slightly low f would otherwise cut
    n_cyc = int(math.floor((span + 1.0 / fps) * f + 1e-9))
    block_len = k_cyc / f
    n_blocks = max(1, int(math.floor((span + 1.0 / fps) / block_len + 1e-9)))
    if n_cyc < k_cyc:
        block_len = span + 1.0 / fps
    return _Layout(nh, k_cyc, n_cyc, block_len, n_blocks)


class _SmoothTrack:
    """The centroid's smooth track over the whole run: a low-order polynomial in time (slow
    turns) fitted together with the stroke's harmonics; the swimming axis at any time is its
    direction of travel. Positions in mm, velocities in mm/s."""

    def __init__(self, tv, com_v, f: float, ks_c: list[int], n_cyc: int, span: float) -> None:
        tc = tv - tv.mean()
        self.tm, self.half = float(tv.mean()), max(0.5 * span, 1e-9)
        self.deg = 3 if n_cyc >= 4 else (2 if n_cyc >= 2 else 1)
        xs_ = np.column_stack(
            [((tv - self.tm) / self.half) ** j for j in range(self.deg + 1)]
            + [c for c in _design(tc, f, ks_c, trend=False).T[1:]]
        )
        self.poly = np.linalg.lstsq(xs_, com_v, rcond=None)[0][: self.deg + 1]

    def pos(self, tt) -> np.ndarray:
        u = (np.atleast_1d(tt) - self.tm) / self.half
        return sum(self.poly[j][None, :] * (u**j)[:, None] for j in range(self.deg + 1))

    def vel(self, tt) -> np.ndarray:
        u = (np.atleast_1d(tt) - self.tm) / self.half
        return (
            sum(j * self.poly[j][None, :] * (u ** (j - 1))[:, None] for j in range(1, self.deg + 1))
            / self.half
        )


def _measure_blocks(P, tv, com_v, orient, length_v, track_v, ex_v, *, f, fps, ks_c, layout,
                    advancing) -> tuple[dict[str, list], np.ndarray]:  # fmt: skip
    """Each block's measures: tail amplitude and harmonic coefficients, wavelength, bend,
    speed along its axis, heading, length and the tail's phase; and each frame's block (-1
    outside). A robot that does not advance gets each block's mean orientation as its
    axis (written into ``ex_v``)."""
    nh = layout.nh
    per = {m: [] for m in ("f", "A_r", "A_b", "lam", "U", "head", "len")}
    t0 = tv[0]
    block_id = np.full(len(tv), -1)
    for b in range(layout.n_blocks):
        a, e = t0 + b * layout.block_len, t0 + (b + 1) * layout.block_len
        sel = (tv >= a - 1e-9) & (tv < e - 1e-9)
        expected = layout.block_len * fps
        if sel.sum() < max(6, 0.6 * expected, 2 * nh + 3):
            continue
        tb = tv[sel] - 0.5 * (a + e)
        Pb = P[sel]
        cb = com_v[sel]
        xb = _design(tb, f, ks_c if len(tb) > 2 * len(ks_c) + 4 else nh, trend=True)
        cf, *_ = np.linalg.lstsq(xb, cb, rcond=None)
        V = cf[1]
        if not advancing:
            ex_v[sel] = _unit(orient[sel].sum(axis=0))
        ex = ex_v[sel]
        ey = np.column_stack([-ex[:, 1], ex[:, 0]])
        lat = np.einsum("tnk,tk->tn", Pb - track_v[sel][:, None, :], ey)
        axial = np.einsum("tnk,tk->tn", Pb - cb[:, None, :], ex)
        xh = _design(tb, f, nh, trend=False)
        ch, *_ = np.linalg.lstsq(xh, lat, rcond=None)  # (1 + 2 nh, N)
        res = lat - xh @ ch
        dof = max(len(tb) - xh.shape[1], 1)
        se2 = 2.0 * np.sum(res**2, axis=0) / dof / len(tb)  # variance of a coefficient (N,)
        per["A_r"].append(_half_p2p(ch[:, -1], nh))
        per.setdefault("tail_coef", []).append(ch[:, -1])
        per.setdefault("tail_se2", []).append(float(se2[-1]))
        per["lam"].append(_wavelength(ch[1], ch[2], axial.mean(axis=0), 2.0 * se2))
        per["A_b"].append(float(np.mean(_bend_rms(Pb))))
        ex_mid = _unit(ex.sum(axis=0))
        per["U"].append(float(V @ ex_mid))
        per["head"].append(math.atan2(ex_mid[1], ex_mid[0]))
        per["len"].append(float(np.mean(length_v[sel])))
        # phase of the tail's fundamental at a common time origin (for the local frequency)
        per["f"].append(math.atan2(-ch[2, -1], ch[1, -1]) - 2 * np.pi * f * 0.5 * (a + e))
        per.setdefault("tmid", []).append(0.5 * (a + e))
        block_id[sel] = b
    return per, block_id


def _mean_err(values) -> tuple[float, float]:
    """Mean and sample standard deviation of the finite values (NaN when too few)."""
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    if v.size == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else float("nan")


def _denoised_amplitudes(coefs: np.ndarray, tail_se2: list[float], nh: int) -> list[float]:
    """Each block's A_r with its harmonics above the fundamental as far as the run shows
    them above the noise.

    Blocks are whole cycles, so their coefficients add coherently: noise in a harmonic only
    ever widens the peak-to-peak (+5-9 % on small, noisy strokes with all of them kept), and
    dropping a real one biases the other way. Each harmonic of the blocks is scaled by
    g = sqrt(max(0, 1 - 2 se² / |c|²)), |c| its block-mean amplitude and se the noise of one
    component of that mean, so that |g c|² is the noise-corrected power of the harmonic (0
    for a harmonic lost in the noise). The noise is judged twice, from the fits' residuals
    (white noise) and from the scatter of the coefficients over the blocks (tracking errors
    correlated from frame to frame, which the residuals underrate); the larger counts.
    """
    nb = len(coefs)
    se2_res = float(np.mean(tail_se2)) / nb
    mean_c = coefs.mean(axis=0)
    gain = np.ones(coefs.shape[1])
    for k in range(2, nh + 1):
        c2 = float(np.sum(mean_c[2 * k - 1 : 2 * k + 1] ** 2))
        se2 = se2_res
        if nb >= 3:
            v = coefs[:, 2 * k - 1 : 2 * k + 1].var(axis=0, ddof=1)
            se2 = max(se2, 0.5 * float(v.sum()) / nb)
        g = math.sqrt(max(0.0, 1.0 - 2.0 * se2 / c2)) if c2 > 0 else 0.0
        gain[2 * k - 1 : 2 * k + 1] = g
    return [_half_p2p(gain * c, nh) for c in coefs]


def _run_metrics(summary, per, smooth: _SmoothTrack, tv, v_glob, o_mean, *, f, fps, nh, n_cyc,
                 advancing) -> None:  # fmt: skip
    """The run metrics and their spreads over the blocks, into ``summary``."""
    if nh > 1 and per.get("tail_coef"):
        per["A_r"] = _denoised_amplitudes(np.asarray(per["tail_coef"]), per["tail_se2"], nh)
    summary["A_r_mm"], summary["A_r_mm_err"] = _mean_err(per["A_r"])
    _, summary["A_b_mm_err"] = _mean_err(per["A_b"])
    # U_r over the whole run of whole cycles (least sensitive to the stroke's own
    # oscillation): in the co-moving frame the forward speed is the speed along the smooth
    # track, so its path length over the span divided by the span (the chord, for a turning
    # robot, would be shorter); when the robot does not advance, the net velocity along the
    # mean orientation (zero within noise). The spread comes from the blocks.
    t0 = tv[0]
    if advancing:
        t_end = t0 + max(n_cyc, 1) / f if n_cyc >= 1 else tv[-1]
        tq = np.linspace(t0, min(t_end, tv[-1] + 1.0 / fps), 513)
        speed = np.hypot(*smooth.vel(tq).T)
        summary["U_r_mm_s"] = float(np.trapezoid(speed, tq) / max(tq[-1] - tq[0], 1e-12))
    else:
        summary["U_r_mm_s"] = float(v_glob @ o_mean)
    _, summary["U_r_mm_s_err"] = _mean_err(per["U"])
    lam, lam_err = _mean_err(per["lam"])
    summary["wavelength_mm"], summary["wavelength_mm_err"] = lam, lam_err
    summary["v_phi_mm_s"] = f * lam
    summary["v_phi_mm_s_err"] = f * lam_err
    if len(per["f"]) >= 3:
        # local frequency between consecutive blocks from the advance of the tail's phase
        ph = np.unwrap(np.asarray(per["f"]))
        t_mid = np.asarray(per["tmid"])
        f_loc = f + np.diff(ph) / (2 * np.pi * np.diff(t_mid))
        summary["f_Hz_err"] = float(np.std(f_loc, ddof=1))
    _, summary["length_mm_err"] = _mean_err(per["len"])
    h = np.asarray(per["head"])
    mc, ms = np.cos(h).mean(), np.sin(h).mean()
    summary["heading_deg"] = math.degrees(math.atan2(ms, mc))
    if advancing:  # the chord of the smooth track (direction of travel over the run)
        chord = (smooth.pos(tv[-1]) - smooth.pos(tv[0]))[0]
        summary["heading_deg"] = math.degrees(math.atan2(chord[1], chord[0]))
    if h.size > 1:
        r = min(np.hypot(mc, ms), 1.0)
        summary["heading_deg_err"] = math.degrees(math.sqrt(max(-2 * math.log(r), 0.0)))


def _tail_lateral(P, tv, track_v, ex_v, block_id, advancing: bool) -> np.ndarray:
    """The tail's lateral displacement of every frame (with a centerline) in its co-moving
    frame, mm; frames outside the blocks take the axis of the nearest block when the robot
    does not advance."""
    if not advancing:
        inb = np.flatnonzero(block_id >= 0)
        near = inb[np.clip(np.searchsorted(tv[inb], tv), 0, len(inb) - 1)]
        left = inb[np.clip(np.searchsorted(tv[inb], tv) - 1, 0, len(inb) - 1)]
        near = np.where(np.abs(tv[left] - tv) < np.abs(tv[near] - tv), left, near)
        ex_v = np.where((block_id >= 0)[:, None], ex_v, ex_v[near])
    ey_v = np.column_stack([-ex_v[:, 1], ex_v[:, 0]])
    return np.einsum("tk,tk->t", P[:, -1] - track_v, ey_v)


def frame_table(
    points_mm: np.ndarray,
    t_s: np.ndarray,
    tracked: np.ndarray,
    flags: list[str],
    per_frame: dict[str, np.ndarray],
) -> pd.DataFrame:
    """The ``frames.csv`` table (one row per frame; units in the column names).

    Parameters
    ----------
    points_mm : ndarray (T, N, 2)
        Centerlines head→tail, mm (NaN where missing).
    t_s : ndarray (T,)
        Frame times, s.
    tracked : ndarray of bool (T,)
        Measured (not interpolated) frames.
    flags : list of str
        Per-frame flag.
    per_frame : dict
        From :func:`run_kinematics`.

    Returns
    -------
    DataFrame
        ``frame, t_s, tracked, flag, head_x_mm, head_y_mm, tail_x_mm, tail_y_mm, com_x_mm,
        com_y_mm, length_mm, tail_lateral_mm, bend_rms_mm``.
    """
    T = len(t_s)
    return pd.DataFrame(
        {
            "frame": np.arange(T),
            "t_s": np.asarray(t_s, float),
            "tracked": np.asarray(tracked, bool).astype(int),
            "flag": list(flags),
            "head_x_mm": points_mm[:, 0, 0],
            "head_y_mm": points_mm[:, 0, 1],
            "tail_x_mm": points_mm[:, -1, 0],
            "tail_y_mm": points_mm[:, -1, 1],
            "com_x_mm": per_frame["com_x_mm"],
            "com_y_mm": per_frame["com_y_mm"],
            "length_mm": per_frame["length_mm"],
            "tail_lateral_mm": per_frame["tail_lateral_mm"],
            "bend_rms_mm": per_frame["bend_rms_mm"],
        }
    )
