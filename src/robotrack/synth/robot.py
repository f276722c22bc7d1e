"""Back-lit top-view recordings of the magnetoelastic robot with exact ground truth.

Geometry (mm, from the configuration's ``[robot]`` section): a nearly opaque magnet head
``magnet_diameter_mm`` across and ``magnet_height_mm`` along the body, a translucent body of
diameter ``body_diameter_mm`` thickened to ``neck_diameter_mm`` just behind the magnet and
tapering back to ``d`` over ``neck_length_mm``, a rounded tail, ``length_mm`` in all.

Kinematics
----------
In the body frame (axial coordinate ξ from the head tip towards the tail, lateral η) the
body carries a wave travelling from head to tail,

    η(ξ, t) = (1 - r) A(ξ/Ξ) cos(2π (f t - ξ/λ)),   A(u) = A_r (a0 + (1 - a0) u²),

where ``r`` is ``rigid_fraction`` and ``Ξ(t)`` is the body's axial extent, solved at every
instant so that the arc length of the curve stays ``L`` (the body is **inextensible**). With
``wave_coordinate="axis"`` (the default) ξ is the axial position, so ``λ`` is the wavelength
along the swimming axis; with ``"arc"`` the same formula is applied to arc length s and the
axial position integrated from ``dξ/ds = sqrt(1 - (dη/ds)²)`` (then λ along the axis is
shorter than the parameter). A rigid share rotates the whole shape by
``α(t) = α0 cos(2π (f t - L/λ))`` about the point at arc length ``pivot_mm`` near the head,
with ``(L - pivot) sin α0 = r A_r`` so the tail's amplitude stays about ``A_r``. The body
frame moves at ``speed_mm_s`` along the heading (the direction from tail to head),
optionally turning at ``turn_deg_s``. The lateral recoil of the centroid is not removed:
the truth metrics are computed from the exact shapes with the tracking issue's definitions.

Coordinates: x = column / px_per_mm, y = row / px_per_mm with pixel centres at integer
(column, row); y points *down* the image; angles (``heading_deg``) are
``atan2(dy, dx)`` in these coordinates, so 90° points down the image.

Image: back-light with vignetting and gradient × static bead texture (rims of index-matched
beads, jostled near the body) × transmission of the robot (anti-aliased from the exact
distance to the centerline), averaged over sub-frames of the exposure (motion blur), times
a per-frame flicker gain, plus Gaussian noise, quantised to ``bit_depth`` bits.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, fields, replace
from typing import Any

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..config import load_config
from ..errors import RobotrackError
from . import SynthResult
from ._optics import (
    add_noise,
    backlight,
    edge_coverage,
    exposure_offsets,
    flicker_gains,
    quantise,
)
from ._optics import bead_texture as _bead_field

__all__ = ["WAVE_COORDINATES", "RobotCase", "render_robot", "robot_metrics"]

#: Allowed values of ``wave_coordinate``.
WAVE_COORDINATES = ("axis", "arc")

_MAX_SLOPE = 0.95  # |dη/ds| clip of the "arc" convention (keeps dξ/ds real)
_TRUTH_SAMPLES_PER_CYCLE = 128  # time resolution of the truth metrics
_GRID_PX = 0.25  # centerline sample spacing used for rendering, pixels
_TRUTH_GRID = 513  # arc-length samples of the shapes used for the truth metrics
_BLOCK_ELEMENTS = 400_000  # time x grid samples evaluated at once (memory bound)
_BLUR_STEP_PX = 1.0  # largest tail displacement between motion-blur sub-frames, pixels
_DEFAULT_EXPOSURE_S = 0.002  # longest default exposure (high-speed camera, bright LED)


class _Robot:
    """Exact shape of the robot at any time (all lengths in mm)."""

    def __init__(self, *, geometry: dict, f_hz, amplitude_mm, wavelength_mm, speed_mm_s,
                 heading_deg, turn_deg_s, rigid_fraction, envelope_a0, pivot_mm,
                 wave_coordinate, n_grid) -> None:  # fmt: skip
        self.L = float(geometry["length_mm"])
        self.d = float(geometry["body_diameter_mm"])
        self.d_neck = float(geometry["neck_diameter_mm"])
        self.l_neck = float(geometry["neck_length_mm"])
        self.h_m = float(geometry["magnet_height_mm"])
        self.D_m = float(geometry["magnet_diameter_mm"])
        self.f = float(f_hz)
        self.A = float(amplitude_mm)
        self.lam = float(wavelength_mm)
        self.U = float(speed_mm_s)
        self.h0 = math.radians(heading_deg)
        self.w = math.radians(turn_deg_s)
        self.r = float(rigid_fraction)
        self.a0 = float(envelope_a0)
        self.pivot = float(pivot_mm)
        self.conv = wave_coordinate
        self.u = np.linspace(0.0, 1.0, int(n_grid))
        arm = max(self.L - self.pivot, 1e-9)
        self.alpha0 = math.asin(min(self.r * self.A / arm, 0.99))
        self.start = np.zeros(2)

    # -- body frame -------------------------------------------------------------------------
    def _env(self, u):
        return self.A * (self.a0 + (1.0 - self.a0) * u**2)

    def _denv(self, u):
        return self.A * 2.0 * (1.0 - self.a0) * u

    def _axial_arc(self, t, u, xi_len, w):
        """Arc length (T, 1) mm of the wave written along axial extents ``xi_len`` (T, 1)."""
        phase = 2.0 * np.pi * (self.f * t - u * xi_len / self.lam)
        d_eta = w * (
            self._denv(u) * np.cos(phase)
            + self._env(u) * np.sin(phase) * 2.0 * np.pi * xi_len / self.lam
        )
        ds = np.sqrt(xi_len**2 + d_eta**2)
        return np.sum(0.5 * (ds[:, 1:] + ds[:, :-1]) * np.diff(u), axis=1, keepdims=True)

    def body(self, t: np.ndarray):
        """Body-frame shape at times ``t`` (T,): ξ, η and arc length s, each (T, M)."""
        t = np.atleast_1d(np.asarray(t, float))[:, None]
        u = self.u[None, :]
        w = 1.0 - self.r
        if self.conv == "axis":
            # solve S(Ξ) = L: a fixed-point step, then secant steps (S is smooth in Ξ)
            x0 = np.full_like(t, self.L)
            s0 = self._axial_arc(t, u, x0, w)
            x1 = x0 * self.L / s0
            for _ in range(20):
                s1 = self._axial_arc(t, u, x1, w)
                if np.max(np.abs(s1 - self.L)) < 1e-10 * self.L:
                    break
                slope = (s1 - s0) / np.where(x1 != x0, x1 - x0, 1.0)
                slope = np.where(np.abs(slope) > 1e-6, slope, 1.0)
                x0, s0, x1 = x1, s1, x1 - (s1 - self.L) / slope
            xi_len = x1
            phase = 2.0 * np.pi * (self.f * t - u * xi_len / self.lam)
            xi = u * xi_len
            eta = w * self._env(u) * np.cos(phase)
        else:
            s = u * self.L
            phase = 2.0 * np.pi * (self.f * t - s / self.lam)
            slope = w * (
                self._denv(u) / self.L * np.cos(phase)
                + self._env(u) * np.sin(phase) * 2.0 * np.pi / self.lam
            )
            slope = np.clip(slope, -_MAX_SLOPE, _MAX_SLOPE)
            dxi = np.sqrt(1.0 - slope**2)
            du = np.diff(u) * self.L
            xi = np.concatenate(
                [np.zeros_like(t), np.cumsum(0.5 * (dxi[:, 1:] + dxi[:, :-1]) * du, axis=1)], 1
            )
            eta0 = w * self._env(0.0) * np.cos(2.0 * np.pi * self.f * t)
            eta = eta0 + np.concatenate(
                [np.zeros_like(t), np.cumsum(0.5 * (slope[:, 1:] + slope[:, :-1]) * du, axis=1)],
                1,
            )
        seg = np.hypot(np.diff(xi, axis=1), np.diff(eta, axis=1))
        s = np.concatenate([np.zeros_like(t), np.cumsum(seg, axis=1)], 1)
        s *= self.L / s[:, -1:]
        if self.r > 0:
            alpha = self.alpha0 * np.cos(2.0 * np.pi * (self.f * t - self.L / self.lam))
            xp = np.array([np.interp(self.pivot, si, xii) for si, xii in zip(s, xi)])[:, None]
            ep = np.array([np.interp(self.pivot, si, ei) for si, ei in zip(s, eta)])[:, None]
            ca, sa = np.cos(alpha), np.sin(alpha)
            dx, de = xi - xp, eta - ep
            xi, eta = xp + dx * ca - de * sa, ep + dx * sa + de * ca
        return xi, eta, s

    # -- world frame ------------------------------------------------------------------------
    def pose(self, t: np.ndarray):
        """Origin (T, 2) mm and heading (T,) rad of the body frame at times ``t``."""
        t = np.atleast_1d(np.asarray(t, float))
        h = self.h0 + self.w * t
        if abs(self.w) < 1e-12:
            path = self.U * t[:, None] * np.array([math.cos(self.h0), math.sin(self.h0)])
        else:
            path = (self.U / self.w) * np.column_stack(
                [np.sin(h) - math.sin(self.h0), math.cos(self.h0) - np.cos(h)]
            )
        return self.start + path, h

    def world(self, t: np.ndarray):
        """World shape: points (T, M, 2) mm and arc length s (T, M) mm."""
        xi, eta, s = self.body(t)
        origin, h = self.pose(t)
        e = np.stack([np.cos(h), np.sin(h)], -1)[:, None, :]
        n = np.stack([-np.sin(h), np.cos(h)], -1)[:, None, :]
        pts = origin[:, None, :] - xi[..., None] * e + eta[..., None] * n
        return pts, s

    def centerlines(self, t: np.ndarray, n_points: int) -> np.ndarray:
        """(T, n_points, 2) mm, head→tail, equidistant in arc length (computed in blocks of
        times so that memory stays bounded for long runs)."""
        t = np.atleast_1d(np.asarray(t, float))
        q = np.linspace(0.0, self.L, n_points)
        out = np.empty((len(t), n_points, 2))
        block = max(1, _BLOCK_ELEMENTS // len(self.u))
        for b0 in range(0, len(t), block):
            pts, s = self.world(t[b0 : b0 + block])
            for i in range(pts.shape[0]):
                out[b0 + i, :, 0] = np.interp(q, s[i], pts[i, :, 0])
                out[b0 + i, :, 1] = np.interp(q, s[i], pts[i, :, 1])
        return out

    def radius(self, s: np.ndarray) -> np.ndarray:
        """Body radius (mm) at arc length ``s`` behind the magnet."""
        r_b, r_n = 0.5 * self.d, 0.5 * self.d_neck
        x = np.clip((s - self.h_m) / max(self.l_neck, 1e-9), 0.0, 1.0)
        r = r_b + (r_n - r_b) * 0.5 * (1.0 + np.cos(np.pi * x))
        cap0 = self.L - r_b
        cap = np.sqrt(np.clip(r_b**2 - (s - cap0) ** 2, 0.0, None))
        return np.where(s > cap0, cap, r)


# ----------------------------------------------------------------------------------------------
# truth metrics (independent of the tracker; definitions of the tracking issue)
# ----------------------------------------------------------------------------------------------
def _swimming_axis(shapes: np.ndarray) -> tuple[np.ndarray, float, bool]:
    """Swimming axis over whole cycles from shapes (T, N, 2) sampled from t=0 to t=T_whole
    (first and last samples one whole number of cycles apart).

    The direction of travel of the centroid (last minus first); when the centroid does not
    advance (displacement < 1e-6 mm), the time-mean body orientation (TLS direction of each
    shape oriented tail→head, averaged). Returns (unit axis, displacement along it mm,
    advancing flag)."""
    com = shapes.mean(axis=1)
    disp = com[-1] - com[0]
    dist = float(np.hypot(*disp))
    if dist > 1e-6:
        return disp / dist, dist, True
    body = shapes[:-1]  # the last sample repeats the first phase
    _, _, vt = np.linalg.svd(body - body.mean(axis=1, keepdims=True), full_matrices=False)
    v = vt[:, 0, :]
    flip = np.einsum("ij,ij->i", v, body[:, 0] - body[:, -1]) < 0
    v[flip] *= -1.0
    acc = v.sum(axis=0)
    axis = acc / max(np.hypot(*acc), 1e-12)
    return axis, float(np.dot(disp, axis)), False


def _bend_rms(shapes: np.ndarray) -> np.ndarray:
    """RMS perpendicular distance (mm) of each (N, 2) centerline of ``shapes`` (T, N, 2)
    from its total-least-squares line: the smaller singular value of the centred points
    over sqrt(N)."""
    rel = shapes - shapes.mean(axis=1, keepdims=True)
    sv = np.linalg.svd(rel, compute_uv=False)
    return sv[:, -1] / math.sqrt(shapes.shape[1])


def _phase_wavelength(lat: np.ndarray, axial: np.ndarray, t: np.ndarray, f: float) -> float:
    """Wavelength along the axis (mm) from the phase of the lateral displacement at ``f``.

    ``lat`` and ``axial`` are (T, N) lateral and axial positions of the centerline points over
    whole cycles (samples uniform, last sample excluded by the caller). The complex amplitude
    of each point at ``f`` gives its phase; unwrapped along the body, the phase is fitted by
    a straight line against the point's time-mean axial position (every point with a phase,
    i.e. a non-vanishing amplitude). λ = 2π / |slope|; ``inf`` when the phase does not
    advance (a standing pattern: rigid rotation)."""
    z = np.mean(lat * np.exp(-2j * np.pi * f * t)[:, None], axis=0)
    amp = np.abs(z)
    # every point counts (the definition); only an exactly vanishing amplitude has no
    # phase. A 10 % cut made lambda jump when a point crossed it (8 -> 12 % cut: v_phi 1646 ->
    # 1147 mm/s for a stroke with a rigid share of 0.6)
    keep = amp > 1e-9 * amp.max() if amp.max() > 0 else np.zeros_like(amp, bool)
    if keep.sum() < 3:
        return math.inf
    # a standing pattern (every point in phase or in antiphase with the largest one: a rigid
    # rotation about a point of the body) has no travelling wave: its phase steps by pi at
    # the pivot instead of advancing
    ref = z[int(np.argmax(amp))]
    if np.all(np.abs((z[keep] * np.conj(ref)).imag) <= 1e-6 * amp[keep] * abs(ref)):
        return math.inf
    phase = np.unwrap(np.angle(z[keep]))
    x = axial.mean(axis=0)[keep]
    slope = np.polyfit(x, phase, 1)[0]
    return math.inf if abs(slope) < 1e-9 else float(2.0 * np.pi / abs(slope))


def robot_metrics(
    centerline_at, *, f_hz: float, duration_s: float, n_points: int = 50
) -> dict[str, Any]:
    """Run metrics of the tracking issue from exact shapes.

    Parameters
    ----------
    centerline_at : callable
        ``centerline_at(times_s) -> (T, n_points, 2)`` centerlines in mm, head→tail.
    f_hz : float
        Drive frequency, Hz (the truth ``f_Hz``; the tail oscillates exactly at it).
    duration_s : float
        Span of the recording (``n_frames / fps``), s; the metrics use the whole cycles
        from t = 0 within it (the whole span when it holds less than one cycle).
    n_points : int
        Centerline points per shape.

    Returns
    -------
    dict
        ``f_Hz, A_r_mm, A_b_mm, v_phi_mm_s, U_r_mm_s, wavelength_mm, length_mm,
        heading_deg, n_cycles, advancing`` (non-finite λ and v_phi as ``None``).

    Notes
    -----
    Definitions (tracking issue, "Kinematics"): swimming axis = direction of the
    centroid's displacement over whole cycles, or the time-mean body orientation when it
    does not advance; lateral displacement = signed distance from the axis line through the
    mean centroid; ``A_r`` = half the tail's peak-to-peak lateral displacement per cycle,
    averaged over cycles; ``A_b`` = RMS distance of the centerline points from their TLS
    line, averaged over time; ``λ`` from the phase of the lateral displacement at ``f``
    against axial position (along the axis, not the arc), ``v_phi = f λ``; ``U_r`` =
    centroid displacement along the axis over whole cycles / their duration. The centroid is
    the mean of the (arc-length equidistant) centerline points. Time averages use
    ``128`` samples per cycle of the continuous motion, not the frames.
    """
    n_cyc = int(math.floor(duration_s * f_hz + 1e-9))
    if n_cyc >= 1:
        span = n_cyc / f_hz
        n_t = n_cyc * _TRUTH_SAMPLES_PER_CYCLE
    else:
        span = max(duration_s, 1e-9)
        n_t = _TRUTH_SAMPLES_PER_CYCLE
    t = np.linspace(0.0, span, n_t + 1)
    # the frame moving with the robot: shapes from half a cycle before to half a cycle after
    # the span, so that every instant has the whole cycle centred on it
    period = 1.0 / f_hz
    S = n_t // max(n_cyc, 1)  # samples per cycle
    h = S // 2
    t_ext = np.concatenate(
        [t[0] - (np.arange(h, 0, -1) * period / S), t, t[-1] + np.arange(1, h + 1) * period / S]
    )
    shapes_ext = centerline_at(t_ext)
    shapes = shapes_ext[h : h + n_t + 1]
    axis, disp, advancing = _swimming_axis(shapes)
    com_ext = shapes_ext.mean(axis=1)
    com = shapes.mean(axis=1)
    if n_cyc >= 1:
        # track = centroid averaged over the cycle centred at each instant (removes the
        # periodic recoil exactly); axis = direction of the centroid's displacement over that
        # cycle (turns with a turning robot)
        w = np.ones(S + 1)
        w[0] = w[-1] = 0.5
        w /= S
        track = np.stack([np.convolve(com_ext[:, j], w, mode="valid") for j in range(2)], 1)
        step = com_ext[S:] - com_ext[:-S]
        if advancing:
            ax_t = step / np.hypot(step[:, 0], step[:, 1])[:, None]
            disp = float(np.mean(np.hypot(step[:-1, 0], step[:-1, 1]))) * n_cyc  # path length
        else:
            ax_t = np.repeat(axis[None, :], len(t), axis=0)
    else:
        track = np.repeat(com[:-1].mean(axis=0)[None, :], len(t), axis=0)
        ax_t = np.repeat(axis[None, :], len(t), axis=0)
    nrm_t = np.column_stack([-ax_t[:, 1], ax_t[:, 0]])
    lat = np.einsum("tnk,tk->tn", shapes[:-1] - track[:-1, None, :], nrm_t[:-1])
    axial = np.einsum("tnk,tk->tn", shapes[:-1] - com[:-1, None, :], ax_t[:-1])
    tail = lat[:, -1]
    if n_cyc >= 1:
        per = tail.reshape(n_cyc, _TRUTH_SAMPLES_PER_CYCLE)
        a_r = float(np.mean(0.5 * (per.max(axis=1) - per.min(axis=1))))
    else:
        a_r = float(0.5 * (tail.max() - tail.min()))
    a_b = float(np.mean(_bend_rms(shapes[:-1])))
    lam = _phase_wavelength(lat, axial, t[:-1], f_hz)
    seg = np.hypot(*np.moveaxis(np.diff(shapes[:-1], axis=1), -1, 0))
    heading = math.degrees(math.atan2(axis[1], axis[0]))
    return {
        "f_Hz": float(f_hz),
        "A_r_mm": a_r,
        "A_b_mm": a_b,
        "v_phi_mm_s": None if not math.isfinite(lam) else float(f_hz * lam),
        "U_r_mm_s": float(disp / span),
        "wavelength_mm": None if not math.isfinite(lam) else lam,
        "length_mm": float(seg.sum(axis=1).mean()),
        "heading_deg": heading,
        "n_cycles": n_cyc,
        "advancing": bool(advancing),
    }


# ----------------------------------------------------------------------------------------------
# rendering
# ----------------------------------------------------------------------------------------------
def _segment_distance(pts: np.ndarray, s: np.ndarray, q: np.ndarray, idx: np.ndarray):
    """Exact distance (px) from query points q (K, 2) to the polyline ``pts`` (M, 2) near its
    nearest vertex ``idx`` (K,), and the arc length at the foot (same units as ``s``)."""
    m = len(pts)
    best_d = np.full(len(q), np.inf)
    best_s = np.zeros(len(q))
    for off in (-1, 0):
        i0 = np.clip(idx + off, 0, m - 2)
        a, b = pts[i0], pts[i0 + 1]
        ab = b - a
        L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        tt = np.clip(np.einsum("ij,ij->i", q - a, ab) / L2, 0.0, 1.0)
        foot = a + tt[:, None] * ab
        dd = np.hypot(*(q - foot).T)
        better = dd < best_d
        best_d = np.where(better, dd, best_d)
        best_s = np.where(better, s[i0] + tt * (s[i0 + 1] - s[i0]), best_s)
    return best_d, best_s


def _magnet_sdf(q: np.ndarray, centre: np.ndarray, along: np.ndarray, half_along: float,
                half_across: float, rounding: float) -> np.ndarray:  # fmt: skip
    """Signed distance (negative inside) of points q (K, 2) to a rounded rectangle."""
    rel = q - centre
    u = np.abs(rel @ along)
    v = np.abs(rel @ np.array([-along[1], along[0]]))
    qx = u - (half_along - rounding)
    qy = v - (half_across - rounding)
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    inside = np.minimum(np.maximum(qx, qy), 0.0)
    return outside + inside - rounding


def _jostled_texture(texture, pts_px, s_mm, window, *, amplitude_px, decay_px, radius_px):
    """The bead texture in ``window`` (r0, r1, c0, c1) with beads near the body pushed along
    the local normal by ``amplitude_px * exp(-gap / decay_px)`` (gap = distance from the body
    surface, px). The displacement field is smooth, so it is computed on a 4-px grid and
    interpolated."""
    r0, r1, c0, c1 = window
    step = 4
    gr = np.arange(r0, r1 + step, step, dtype=np.float64)
    gc = np.arange(c0, c1 + step, step, dtype=np.float64)
    gcc, grr = np.meshgrid(gc, gr)
    g = np.column_stack([gcc.ravel(), grr.ravel()])
    _, idx = cKDTree(pts_px).query(g)
    vec = g - pts_px[idx]
    nrm = np.maximum(np.hypot(*vec.T), 1e-9)
    w = amplitude_px * np.exp(-np.maximum(nrm - radius_px(s_mm[idx]), 0.0) / decay_px)
    dx = (w * vec[:, 0] / nrm).reshape(gcc.shape).astype(np.float32)
    dy = (w * vec[:, 1] / nrm).reshape(gcc.shape).astype(np.float32)
    # grid node (i, j) sits at pixel (r0 + i*step, c0 + j*step): map pixel -> node coordinates
    rows = ((np.arange(r0, r1) - r0) / step).astype(np.float32)
    cols = ((np.arange(c0, c1) - c0) / step).astype(np.float32)
    mc, mr = np.meshgrid(cols, rows)
    dx_full = cv2.remap(dx, mc, mr, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    dy_full = cv2.remap(dy, mc, mr, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    pc, pr = np.meshgrid(np.arange(c0, c1, dtype=np.float32), np.arange(r0, r1, dtype=np.float32))
    return cv2.remap(
        texture, pc - dx_full, pr - dy_full, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )


def _check(cond: bool, message: str) -> None:
    if not cond:
        raise RobotrackError(message)


@dataclass(frozen=True)
class RobotCase:
    """Everything a back-lit render depends on (units in the descriptions).

    Attributes
    ----------
    n_frames : int
        Number of frames.
    fps : float
        Frame rate, frames per second; frame k is at ``t = k / fps`` s (mid-exposure).
    px_per_mm : float
        Image scale, pixels per mm.
    width, height : int
        Frame size, pixels.
    f_hz : float
        Stroke (drive) frequency, Hz (> 0).
    amplitude_mm : float
        Tail amplitude of the wave envelope ``A_r``, mm.
    wavelength_mm : float
        Wavelength ``λ`` of the body wave, mm (along the axis or the arc, see
        ``wave_coordinate``).
    speed_mm_s : float
        Forward speed ``U`` along the heading, mm/s (0 = oscillates in place).
    heading_deg : float
        Direction of travel (tail→head), degrees, ``atan2(dy, dx)`` with y down the image.
    start_mm : (float, float), optional
        Head position at t = 0, mm; by default chosen so the whole run is centred in view.
    turn_deg_s : float
        Slow turn of the heading, degrees per second.
    rigid_fraction : float
        Share (0..1) of the tail amplitude produced by rigid pitching about ``pivot_mm``.
    noise : float
        Gaussian sensor noise σ, 8-bit grey levels (scaled with the bit depth).
    vignetting, gradient : float
        Back-light fall-off at the corners and linear gradient across the frame,
        dimensionless fractions.
    flicker : float
        Relative σ of the per-frame global gain, dimensionless.
    bead_texture : float
        Contrast of the index-matched bead rims, dimensionless (0 = water, no beads).
    jostle_mm : float
        Peak displacement of beads right at the body (decaying over ~1 mm), mm.
    motion_blur : bool
        Average sub-frames over the exposure.
    exposure_s : float, optional
        Exposure time, s (default half the frame interval, at most 2 ms).
    bit_depth : int
        Output bits per pixel: 8 (uint8) or 10, 12, 16 (uint16).
    seed : int
        Seed of every random choice (texture, flicker, noise).
    n_points : int, optional
        Truth centerline points (default ``tracking.n_points`` of the config).
    light_level : float
        Back-light brightness at the frame centre, 8-bit grey levels.
    body_transmission, magnet_transmission : float
        Fraction of the light passing the body / the magnet (0..1).
    envelope_a0 : float
        Head amplitude as a fraction of the tail amplitude in the envelope ``A(u)``.
    pivot_mm : float, optional
        Arc length of the rigid-pitching pivot, mm (default: the back of the magnet).
    wave_coordinate : {"axis", "arc"}
        Whether the wave formula is written in axial position or in arc length.
    """

    n_frames: int = 100
    fps: float = 100.0
    px_per_mm: float = 8.0
    width: int = 640
    height: int = 320
    f_hz: float = 6.0
    amplitude_mm: float = 4.0
    wavelength_mm: float = 45.0
    speed_mm_s: float = 20.0
    heading_deg: float = 0.0
    start_mm: tuple[float, float] | None = None
    turn_deg_s: float = 0.0
    rigid_fraction: float = 0.0
    noise: float = 2.0
    vignetting: float = 0.3
    gradient: float = 0.1
    flicker: float = 0.01
    bead_texture: float = 0.02
    jostle_mm: float = 0.15
    motion_blur: bool = True
    exposure_s: float | None = None
    bit_depth: int = 8
    seed: int = 0
    n_points: int | None = None
    light_level: float = 200.0
    body_transmission: float = 0.45
    magnet_transmission: float = 0.05
    envelope_a0: float = 0.15
    pivot_mm: float | None = None
    wave_coordinate: str = "axis"

    def check(self) -> None:
        """Raise :class:`~robotrack.errors.RobotrackError` for an impossible value."""
        _check(int(self.n_frames) >= 1, f"n_frames must be >= 1, got {self.n_frames}")
        _check(self.fps > 0, f"fps must be > 0, got {self.fps}")
        _check(self.px_per_mm > 0, f"px_per_mm must be > 0, got {self.px_per_mm}")
        _check(
            int(self.width) >= 8 and int(self.height) >= 8,
            f"frame size {self.width}x{self.height} is too small",
        )
        _check(self.f_hz > 0, f"f_hz must be > 0, got {self.f_hz}")
        _check(self.amplitude_mm >= 0, f"amplitude_mm must be >= 0, got {self.amplitude_mm}")
        _check(self.wavelength_mm > 0, f"wavelength_mm must be > 0, got {self.wavelength_mm}")
        _check(
            0.0 <= self.rigid_fraction <= 1.0,
            f"rigid_fraction must be in [0, 1], got {self.rigid_fraction}",
        )
        _check(self.noise >= 0, f"noise must be >= 0, got {self.noise}")
        _check(
            int(self.bit_depth) in (8, 10, 12, 16),
            f"bit_depth must be 8, 10, 12 or 16, got {self.bit_depth}",
        )
        _check(
            self.wave_coordinate in WAVE_COORDINATES,
            f"wave_coordinate must be one of {WAVE_COORDINATES}",
        )
        _check(
            0 <= self.body_transmission <= 1 and 0 <= self.magnet_transmission <= 1,
            "transmissions must be in [0, 1]",
        )


_CASE_FIELDS = frozenset(f.name for f in fields(RobotCase))


def render_robot(
    case: RobotCase | None = None, *, config: dict | None = None, **changes: Any
) -> SynthResult:
    """Render a back-lit top-view recording of the undulating robot with its ground truth.

    Parameters
    ----------
    case : RobotCase, optional
        The render's parameters (default: ``RobotCase()``).
    config : dict, optional
        Loaded configuration (default :func:`robotrack.load_config`): the robot's geometry,
        the beads' sizes and the default number of truth points.
    **changes
        Fields of :class:`RobotCase` to change (``render_robot(n_frames=40, fps=200.0)``);
        an unknown name is an error.

    Returns
    -------
    SynthResult
        ``frames()`` streams ``(height, width)`` uint8/uint16 frames; ``truth`` holds the
        parameters, per-frame ``centerlines`` ([x_mm, y_mm] head→tail, equidistant in arc
        length), ``head_mm``, ``tail_mm``, ``com_mm``, ``t_s`` and the run ``metrics``
        (see :func:`robot_metrics`).

    Examples
    --------
    >>> from robotrack.synth.robot import render_robot
    >>> res = render_robot(n_frames=3, width=160, height=96, px_per_mm=4.0)
    >>> res.array().shape
    (3, 96, 160)
    """
    unknown = sorted(set(changes) - _CASE_FIELDS)
    _check(not unknown, f"unknown render parameter(s): {', '.join(unknown)}")
    case = replace(case or RobotCase(), **changes)
    case.check()
    cfg = load_config() if config is None else config
    geometry = dict(cfg["robot"])
    n_points = int(cfg["tracking"]["n_points"] if case.n_points is None else case.n_points)
    _check(n_points >= 5, f"n_points must be >= 5, got {n_points}")
    case = replace(
        case, n_frames=int(case.n_frames), width=int(case.width), height=int(case.height),
        bit_depth=int(case.bit_depth), fps=float(case.fps), px_per_mm=float(case.px_per_mm),
        n_points=n_points,
    )  # fmt: skip
    model, clines, in_view = _place_robot(case, geometry)
    duration = case.n_frames / case.fps  # the recording spans n_frames frame intervals
    # the metrics sample the continuous motion densely: a coarser (still exact to < 1 µm)
    # arc-length grid keeps that cheap for long runs
    coarse = copy.copy(model)
    coarse.u = np.linspace(0.0, 1.0, min(len(model.u), _TRUTH_GRID))
    metrics = robot_metrics(
        lambda tt: coarse.centerlines(tt, n_points), f_hz=case.f_hz, duration_s=duration,
        n_points=n_points,
    )  # fmt: skip
    render_frame, exposure, n_sub = _frame_renderer(case, model, geometry, cfg)

    def frames():
        for i in range(case.n_frames):
            yield render_frame(i)

    truth = _robot_truth(case, model, geometry, clines, in_view, metrics, exposure, n_sub)
    return SynthResult(
        frames=frames, n_frames=case.n_frames, fps=case.fps, truth=truth, bit_depth=case.bit_depth
    )


def _place_robot(case: RobotCase, geometry: dict) -> tuple[_Robot, np.ndarray, bool]:
    """The robot's model placed in the frame, its truth centerlines (mm) and whether the
    whole run stays in view."""
    k = case.px_per_mm
    pivot = float(geometry["magnet_height_mm"] if case.pivot_mm is None else case.pivot_mm)
    L = float(geometry["length_mm"])
    n_grid = max(200, int(math.ceil(L * k / _GRID_PX)) + 1)
    model = _Robot(
        geometry=geometry, f_hz=case.f_hz, amplitude_mm=case.amplitude_mm,
        wavelength_mm=case.wavelength_mm, speed_mm_s=case.speed_mm_s,
        heading_deg=case.heading_deg, turn_deg_s=case.turn_deg_s,
        rigid_fraction=case.rigid_fraction, envelope_a0=case.envelope_a0, pivot_mm=pivot,
        wave_coordinate=case.wave_coordinate, n_grid=n_grid,
    )  # fmt: skip
    times = np.arange(case.n_frames) / case.fps
    r_max = 0.5 * max(geometry["magnet_diameter_mm"], geometry["neck_diameter_mm"])
    if case.start_mm is None:
        cl0 = model.centerlines(times, 25)
        lo, hi = cl0.reshape(-1, 2).min(0) - r_max, cl0.reshape(-1, 2).max(0) + r_max
        centre = np.array([(case.width - 1) / 2.0, (case.height - 1) / 2.0]) / k
        model.start = centre - 0.5 * (lo + hi)
    else:
        _check(len(case.start_mm) == 2, "start_mm must be (x_mm, y_mm)")
        model.start = np.asarray(case.start_mm, float)
    clines = model.centerlines(times, case.n_points)
    lo, hi = clines.reshape(-1, 2).min(0) - r_max, clines.reshape(-1, 2).max(0) + r_max
    in_view = bool(
        lo[0] >= 0 and lo[1] >= 0 and hi[0] * k <= case.width - 1 and hi[1] * k <= case.height - 1
    )
    return model, clines, in_view


def _frame_renderer(case: RobotCase, model: _Robot, geometry: dict, cfg: dict):
    """``(render_frame(i) -> frame, exposure_s, n_subframes)``: the seeded static pieces
    (back-light, bead texture, flicker) drawn once, each frame drawn on demand."""
    k, fps, width, height = case.px_per_mm, case.fps, case.width, case.height
    times = np.arange(case.n_frames) / fps
    r_max = 0.5 * max(geometry["magnet_diameter_mm"], geometry["neck_diameter_mm"])
    L = float(geometry["length_mm"])
    rng = np.random.default_rng(case.seed)
    light = backlight(
        height, width, level=case.light_level, vignetting=case.vignetting,
        gradient=case.gradient,
    )  # fmt: skip
    texture, _beads = _bead_field(
        height, width, px_per_mm=k, amplitude=case.bead_texture, rng=rng,
        d_min_mm=cfg["medium"]["grain_diameter_min_mm"],
        d_max_mm=cfg["medium"]["grain_diameter_max_mm"],
    )  # fmt: skip
    gains = flicker_gains(case.n_frames, case.flicker, rng)
    jostle_phase = float(rng.uniform(0.0, 2.0 * np.pi))
    base = light * texture

    exposure = (
        min(0.5 / fps, _DEFAULT_EXPOSURE_S) if case.exposure_s is None else float(case.exposure_s)
    )
    v_max = (
        2.0 * np.pi * case.f_hz * case.amplitude_mm
        + abs(case.speed_mm_s)
        + abs(math.radians(case.turn_deg_s)) * L
    )
    blur_px = v_max * exposure * k
    n_sub = (
        int(np.clip(math.ceil(blur_px / _BLUR_STEP_PX), 1, 8))
        if case.motion_blur and exposure > 0
        else 1
    )
    offsets = exposure_offsets(exposure, n_sub)
    jostle_px = float(case.jostle_mm) * k if case.bead_texture > 0 else 0.0
    decay_px = 1.0 * k
    margin = r_max * k + 2.0 + (3.0 * decay_px if jostle_px > 0 else 0.0)
    r_body_max = r_max * k
    h_m, D_m = float(geometry["magnet_height_mm"]), float(geometry["magnet_diameter_mm"])

    def transmission(pts_px, s_mm, q, idx_cut):
        """Transmission (K,) of the robot at query pixels q for one sub-frame."""
        body, s_b = pts_px[idx_cut:], s_mm[idx_cut:]
        tree = cKDTree(body)
        _, idx = tree.query(q, distance_upper_bound=r_body_max + 2.0)
        near = idx < len(body)
        trans = np.ones(len(q))
        if near.any():
            dist, s_foot = _segment_distance(body, s_b, q[near], idx[near])
            r_px = model.radius(s_foot) * k
            cov = edge_coverage(r_px - dist)
            # a cylinder is a little darker along its middle than at its rim
            h = np.clip(dist / np.maximum(r_px, 1e-9), 0.0, 1.0)
            tb = case.body_transmission ** (0.85 + 0.15 * np.sqrt(1.0 - h**2))
            trans[near] = 1.0 - cov * (1.0 - tb)
        # magnet: rounded rectangle centred half a magnet behind the head tip
        head = pts_px[0]
        back = np.array([np.interp(h_m, s_mm, pts_px[:, 0]), np.interp(h_m, s_mm, pts_px[:, 1])])
        along = head - back
        along /= max(np.hypot(*along), 1e-12)
        sd = _magnet_sdf(q, 0.5 * (head + back), along, 0.5 * h_m * k, 0.5 * D_m * k, 0.15 * k)
        cov_m = edge_coverage(-sd)
        trans *= 1.0 - cov_m * (1.0 - case.magnet_transmission)
        return trans

    def render_frame(i: int) -> np.ndarray:
        t = times[i] + offsets
        pts, s = model.world(t)
        pts_px = pts * k
        idx_cut = int(np.searchsorted(s[0], h_m))
        lo_px = np.floor(pts_px.reshape(-1, 2).min(0) - margin).astype(int)
        hi_px = np.ceil(pts_px.reshape(-1, 2).max(0) + margin).astype(int)
        c0, r0 = max(lo_px[0], 0), max(lo_px[1], 0)
        c1, r1 = min(hi_px[0] + 1, width), min(hi_px[1] + 1, height)
        frame = base.copy()
        if c0 < c1 and r0 < r1:
            shape = (r1 - r0, c1 - c0)
            thick = int(math.ceil(2.0 * (r_body_max + 2.0)))
            step = max(1, int(round(1.0 / _GRID_PX)))
            deficit = np.zeros(shape, np.float64)  # sum over sub-frames of (transmission - 1)
            for j in range(len(t)):
                # candidate pixels of this sub-frame: a thick polyline around its centerline
                band = np.zeros(shape, np.uint8)
                poly = np.rint(pts_px[j, ::step] - (c0, r0)).astype(np.int32)
                poly = np.vstack([poly, np.rint(pts_px[j, -1] - (c0, r0)).astype(np.int32)])
                cv2.polylines(band, [poly], False, 255, thickness=thick)
                rr, cc = np.nonzero(band)
                q = np.column_stack([cc + c0, rr + r0]).astype(np.float64)
                deficit[rr, cc] += transmission(pts_px[j], s[j], q, idx_cut) - 1.0
            roi_trans = (1.0 + deficit / len(t)).astype(np.float32)
            if jostle_px > 0:
                roi_tex = _jostled_texture(
                    texture, pts_px[len(t) // 2], s[len(t) // 2], (r0, r1, c0, c1),
                    amplitude_px=jostle_px
                    * math.cos(2.0 * np.pi * case.f_hz * times[i] + jostle_phase),
                    decay_px=decay_px, radius_px=lambda ss: model.radius(np.clip(ss, h_m, None)) * k,
                )  # fmt: skip
            else:
                roi_tex = texture[r0:r1, c0:c1]
            frame[r0:r1, c0:c1] = light[r0:r1, c0:c1] * roi_tex * roi_trans
        frame *= np.float32(gains[i])
        add_noise(frame, case.noise, np.random.default_rng([int(case.seed), 0x5EED, i]))
        return quantise(frame, case.bit_depth)

    return render_frame, exposure, n_sub


def _robot_truth(case, model, geometry, clines, in_view, metrics, exposure, n_sub) -> dict:
    """The truth file's content: parameters, conventions, metrics and per-frame shapes."""
    pivot = float(geometry["magnet_height_mm"] if case.pivot_mm is None else case.pivot_mm)
    times = np.arange(case.n_frames) / case.fps
    params = {
        "n_frames": case.n_frames, "fps": case.fps, "px_per_mm": case.px_per_mm,
        "width": case.width, "height": case.height,
        "f_hz": float(case.f_hz), "amplitude_mm": float(case.amplitude_mm),
        "wavelength_mm": float(case.wavelength_mm), "speed_mm_s": float(case.speed_mm_s),
        "heading_deg": float(case.heading_deg), "start_mm": [float(v) for v in model.start],
        "turn_deg_s": float(case.turn_deg_s), "rigid_fraction": float(case.rigid_fraction),
        "noise": float(case.noise), "vignetting": float(case.vignetting),
        "gradient": float(case.gradient),
        "flicker": float(case.flicker), "bead_texture": float(case.bead_texture),
        "jostle_mm": float(case.jostle_mm), "motion_blur": bool(case.motion_blur),
        "exposure_s": exposure, "n_subframes": n_sub, "bit_depth": case.bit_depth,
        "seed": int(case.seed),
        "n_points": case.n_points, "light_level": float(case.light_level),
        "body_transmission": float(case.body_transmission),
        "magnet_transmission": float(case.magnet_transmission),
        "envelope_a0": float(case.envelope_a0),
        "pivot_mm": pivot, "wave_coordinate": case.wave_coordinate,
    }  # fmt: skip
    com = clines.mean(axis=1)
    return {
        "kind": "robot",
        "parameters": params,
        "geometry_mm": {key: float(v) for key, v in geometry.items() if key.endswith("_mm")},
        "px_per_mm": case.px_per_mm,
        "fps": case.fps,
        "n_frames": case.n_frames,
        "n_points": case.n_points,
        "width": case.width,
        "height": case.height,
        "in_view": in_view,
        "conventions": (
            "x_mm = column / px_per_mm, y_mm = row / px_per_mm, pixel centres at integer "
            "(column, row), y down the image; heading_deg = atan2(dy, dx); centerlines head->tail "
            "equidistant in arc length; frame k at t = k / fps (mid-exposure); wave formula in "
            f"{'axial position' if case.wave_coordinate == 'axis' else 'arc length'}; "
            "body inextensible"
        ),
        "metrics": metrics,
        "t_s": [round(float(v), 9) for v in times],
        "head_mm": np.round(clines[:, 0], 5).tolist(),
        "tail_mm": np.round(clines[:, -1], 5).tolist(),
        "com_mm": np.round(com, 5).tolist(),
        "centerlines": np.round(clines, 5).tolist(),
    }
