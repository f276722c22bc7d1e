"""Independent renderers for the accuracy cross-check (benchmarks only, not part of the package).

Written without reading ``robotrack.synth`` or the tracker/grain-detector sources, from the
issue texts (#3, #4) and the paper only, so that the cross-check does not share their blind spots.

Robot
    The centerline comes from a travelling *curvature* wave integrated along arc length,
    kappa(s, t) = kappa0 w(s) sin(k s - omega t), plus a rigid yaw oscillation of the whole body
    and a small lateral sway of the centroid; the body is inextensible by construction. The
    silhouette is a rounded-rectangle magnet (3 mm across x 2 mm along), a neck of about 2 d
    tapering to d over a few mm, and a rod of d = 1.63 mm ending in a round cap, 32 mm in total.
    The rod is a translucent cylinder (Beer-Lambert path through a circle of the local radius,
    transmission 0.6-0.8 on its axis, a thin refraction-darkened rim); the magnet is nearly opaque.
    Optics: exposure (motion) blur from sub-frames, Gaussian PSF, radial + elliptic off-centre
    vignetting, an LED-panel ripple, slow illumination drift and a little flicker, static dust
    specks, faint bead outlines (refractive-index mismatch of the bed), a few small moving
    debris/bubbles, Poisson shot noise + Gaussian read noise, 8-bit quantisation; lossy
    compression happens when the frames are written to .mp4/.avi.

Grains
    Polydisperse sections of 0.5-2 mm spheres packed (random placement + overlap relaxation) to a
    target area fraction, many touching; per-bead brightness, a bright rim and speckle inside,
    a dark seam where beads touch, laser striations at an angle, sheet fall-off along one axis,
    a dim fluid background, Gaussian blur and shot/read noise.

Ground truth is computed here from the exact shapes with the issue-3 definitions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = [
    "GrainCase",
    "RobotCase",
    "RobotGeometry",
    "calibrate",
    "centerline",
    "grain_truth",
    "render_grains",
    "render_robot",
    "robot_truth",
]


# ---------------------------------------------------------------------------------------------
# Robot: body model
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RobotGeometry:
    """Robot dimensions in mm (from the paper)."""

    length_mm: float = 32.0
    d_mm: float = 1.63
    magnet_across_mm: float = 3.0
    magnet_along_mm: float = 2.0
    neck_mm: float = 2.0 * 1.63
    neck_taper_mm: float = 4.0  # neck reaches d after this length behind the magnet

    def radius(self, s: np.ndarray) -> np.ndarray:
        """Half-width of the silhouette (mm) at arc length ``s`` (mm) from the head front."""
        s = np.asarray(s, float)
        r = np.full_like(s, self.d_mm / 2)
        m = s <= self.magnet_along_mm
        r[m] = self.magnet_across_mm / 2
        n = (s > self.magnet_along_mm) & (s < self.magnet_along_mm + self.neck_taper_mm)
        u = (s[n] - self.magnet_along_mm) / self.neck_taper_mm
        # smooth taper from neck_mm/2 to d/2
        r[n] = self.d_mm / 2 + (self.neck_mm - self.d_mm) / 2 * 0.5 * (1 + np.cos(np.pi * u))
        # round tail cap: tip exactly at s = L
        rc = self.d_mm / 2
        c = s > self.length_mm - rc
        r[c] = np.sqrt(np.clip(rc**2 - (s[c] - (self.length_mm - rc)) ** 2, 0, None))
        return r


@dataclass
class RobotCase:
    """One robot recording. Lengths mm, times s, angles degrees, grey levels 0-255."""

    name: str
    f_Hz: float
    A_r_target_mm: float
    U_mm_s: float
    heading_deg: float
    px_per_mm: float
    fps: float
    noise_sigma: float
    ext: str = ".mp4"
    n_cycles: int = 4
    wavenumber_per_L: float = 1.0  # body wavelengths per body length (curvature wave)
    rigid_share: float = 0.3  # relative weight of the rigid yaw oscillation
    sway_mm: float = 0.3  # lateral centroid sway amplitude
    body_transmission: float = 0.7
    bead_texture: bool = False
    n_debris: int = 3
    n_dust: int = 40
    seed: int = 0
    exposure_s: float = 0.002
    psf_sigma_px: float = 1.0
    free_tail: bool = True  # curvature -> 0 at the tail tip (False: curved right to the tip)
    tail_relax_mm: float = 4.0  # length over which the curvature falls to 0 at the tail
    turn_deg_s: float = 0.0  # slow turn: heading changes at this rate, the path is a circle arc
    vignette: float = 1.0  # depth scale of the vignetting (1: corner down to ~40 % of centre)
    geometry: RobotGeometry = field(default_factory=RobotGeometry)
    # filled by calibrate(): curvature amplitude (1/mm) and yaw amplitude (rad)
    kappa0: float = 0.0
    yaw0: float = 0.0
    phase0: float = 0.0

    @property
    def n_frames(self) -> int:
        # one frame more than n_cycles periods, so the frames span exactly n_cycles whole cycles
        return int(round(self.n_cycles * self.fps / self.f_Hz)) + 1


def centerline(case: RobotCase, t: np.ndarray | float, n: int = 400) -> np.ndarray:
    """Exact centerline(s), head (index 0) to tail, ``n`` points equidistant in arc length.

    Parameters
    ----------
    case : RobotCase
    t : float or array of float
        Time(s) in s.
    n : int
        Number of points.

    Returns
    -------
    numpy.ndarray
        Shape (len(t), n, 2) (or (n, 2) for scalar t): x, y in mm (y points down the image).
    """
    scalar = np.ndim(t) == 0
    t = np.atleast_1d(np.asarray(t, float))
    g = case.geometry
    L = g.length_mm
    s = np.linspace(0.0, L, n)
    ds = s[1] - s[0]
    om = 2 * np.pi * case.f_Hz
    k = 2 * np.pi * case.wavenumber_per_L / L
    # curvature envelope: zero over the magnet, ramping over the (stiffer) neck, slowly rising
    s0 = g.magnet_along_mm
    ramp = np.clip((s - s0) / (g.neck_taper_mm + 2.0), 0, 1)
    w = np.sin(0.5 * np.pi * ramp) ** 2 * (0.7 + 0.6 * s / L)
    if case.free_tail:  # free elastic end: no bending moment or shear, kappa = kappa' = 0 at s = L
        w = w * np.sin(0.5 * np.pi * np.clip((L - s) / case.tail_relax_mm, 0, 1)) ** 2
    ph = case.phase0 - om * t[:, None]
    kappa = case.kappa0 * w[None, :] * np.sin(k * s[None, :] + ph)
    # tangent angle by trapezoid integration
    theta = np.concatenate(
        [np.zeros((len(t), 1)), np.cumsum(0.5 * (kappa[:, 1:] + kappa[:, :-1]) * ds, axis=1)],
        axis=1,
    )
    theta = theta - theta.mean(axis=1, keepdims=True)
    yaw = case.yaw0 * np.sin(case.phase0 - om * t + 0.6)
    h0 = np.deg2rad(case.heading_deg)
    wt = np.deg2rad(case.turn_deg_s)
    head = (h0 + wt * t)[:, None]
    # body points forward (head first) along the heading: tangent from head to tail is heading+pi
    ang = head + np.pi + theta + yaw[:, None]
    dx = np.cos(ang)
    dy = np.sin(ang)
    x = np.concatenate(
        [np.zeros((len(t), 1)), np.cumsum(0.5 * (dx[:, 1:] + dx[:, :-1]) * ds, axis=1)], axis=1
    )
    y = np.concatenate(
        [np.zeros((len(t), 1)), np.cumsum(0.5 * (dy[:, 1:] + dy[:, :-1]) * ds, axis=1)], axis=1
    )
    x -= x.mean(axis=1, keepdims=True)
    y -= y.mean(axis=1, keepdims=True)
    e = np.stack([np.cos(head[:, 0]), np.sin(head[:, 0])], axis=1)  # (nt, 2)
    nrm = np.stack([-e[:, 1], e[:, 0]], axis=1)
    sway = case.sway_mm * np.sin(case.phase0 - om * t + 1.1)
    if wt == 0:
        path = case.U_mm_s * t[:, None] * e
    else:  # circle arc of radius U / turn rate
        rr = case.U_mm_s / wt
        path = rr * np.stack(
            [np.sin(h0 + wt * t) - np.sin(h0), np.cos(h0) - np.cos(h0 + wt * t)], 1
        )
    c = path + sway[:, None] * nrm
    pts = np.stack([x, y], axis=-1) + c[:, None, :]
    return pts[0] if scalar else pts


def _tail_amp(case: RobotCase) -> float:
    tt = np.linspace(0, 1 / case.f_Hz, 64, endpoint=False)
    p = centerline(case, tt, n=200)
    e = np.array([np.cos(np.deg2rad(case.heading_deg)), np.sin(np.deg2rad(case.heading_deg))])
    nrm = np.array([-e[1], e[0]])
    lat = p[:, -1, :] @ nrm
    return 0.5 * (lat.max() - lat.min())


def calibrate(case: RobotCase) -> RobotCase:
    """Scale curvature and yaw amplitudes so the tail amplitude is about ``A_r_target_mm``."""
    L = case.geometry.length_mm
    base_k = 1.0 / L * (1 - case.rigid_share)
    base_y = 0.25 * case.rigid_share

    # first crossing of the target (the amplitude is not monotonic once the body coils)
    def amp(m: float) -> float:
        case.kappa0, case.yaw0 = base_k * m, base_y * m
        return _tail_amp(case)

    lo, hi, step = 0.0, None, 0.25
    m = 0.0
    while m < 60:
        m += step
        if amp(m) >= case.A_r_target_mm:
            hi = m
            break
        lo = m
    if hi is None:
        raise ValueError(f"{case.name}: tail amplitude {case.A_r_target_mm} mm not reachable")
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if amp(mid) < case.A_r_target_mm:
            lo = mid
        else:
            hi = mid
    amp(0.5 * (lo + hi))
    return case


# ---------------------------------------------------------------------------------------------
# Robot: ground truth with the issue-3 definitions
# ---------------------------------------------------------------------------------------------
def _tls_rms(p: np.ndarray) -> np.ndarray:
    """RMS perpendicular distance of points (..., n, 2) from their total-least-squares line."""
    q = p - p.mean(axis=-2, keepdims=True)
    cov = np.einsum("...ni,...nj->...ij", q, q) / q.shape[-2]
    ev = np.linalg.eigvalsh(cov)
    return np.sqrt(np.clip(ev[..., 0], 0, None))


def robot_truth(case: RobotCase, *, n_points: int = 200, oversample: int = 16) -> dict:
    """Ground-truth kinematics of ``case`` (issue-3 definitions, computed from exact shapes).

    Returns a dict with f_Hz, A_r_mm (continuous in time), A_r_sampled_mm (frame times only),
    A_b_mm (continuous curve), A_b_50pt_mm (50 equidistant points), wavelength_mm, v_phi_mm_s,
    v_phi_weighted_mm_s (amplitude-weighted phase fit),
    phase_fit_rms_rad (residual of the weighted fit),
    U_r_mm_s, heading_deg (swimming axis, degrees, image coordinates), length_mm.
    """
    f = case.f_Hz
    T = case.n_cycles / f
    nt = int(case.n_cycles * oversample * max(8, round(case.fps / f)))
    tt = np.arange(nt) * (T / nt)
    p = centerline(case, tt, n=n_points)
    com = p.mean(axis=1)
    # swimming axis: centroid travel over whole cycles, else time-mean orientation
    disp = centerline(case, np.array([T]), n=n_points).mean(axis=1)[0] - com[0]
    if np.hypot(*disp) > 1e-6 * case.geometry.length_mm:
        e = disp / np.hypot(*disp)
        U = float(np.hypot(*disp) / T)
    else:
        q = (p - com[:, None, :]).reshape(-1, 2)
        w, v = np.linalg.eigh(q.T @ q)
        e = v[:, -1]
        hv = p[:, 0].mean(0) - p[:, -1].mean(0)
        if e @ hv < 0:
            e = -e
        U = 0.0
    # the frame moving with the robot (issue 3): track = centroid averaged over the cycle
    # centred at each instant (removes the periodic sway exactly), axis = direction of the
    # centroid's displacement over that cycle (turns with a turning robot); a fixed axis
    # adds the path's bend to the tail's swing (d_turn40: A_r 4.98 instead of 4.53 mm)
    spc = nt // case.n_cycles
    half = spc // 2
    t_ext = np.arange(-half, nt + half + 1) * (T / nt)
    com_ext = centerline(case, t_ext, n=n_points).mean(axis=1)
    wts = np.ones(spc + 1)
    wts[0] = wts[-1] = 0.5
    wts /= spc
    track = np.stack([np.convolve(com_ext[:, j], wts, mode="valid") for j in range(2)], 1)[:nt]
    step = (com_ext[spc:] - com_ext[:-spc])[:nt]
    if U > 0:
        e_t = step / np.hypot(step[:, 0], step[:, 1])[:, None]
        U = float(np.mean(np.hypot(step[:, 0], step[:, 1]))) * f  # path speed
    else:
        e_t = np.repeat(e[None, :], nt, axis=0)
    n_t = np.column_stack([-e_t[:, 1], e_t[:, 0]])
    nrm = np.array([-e[1], e[0]])
    lat = np.einsum("tnk,tk->tn", p - track[:, None, :], n_t)
    tail = lat[:, -1]
    per = tail.reshape(case.n_cycles, -1)
    A_r = float(np.mean(0.5 * (per.max(1) - per.min(1))))
    # frame-sampled version
    tf = np.arange(case.n_frames) / case.fps
    pf = centerline(case, tf, n=n_points)
    latf = (pf[:, -1] - com[0]) @ nrm
    spf = case.fps / f
    amps = []
    for c in range(int(len(tf) // spf)):
        seg = latf[int(round(c * spf)) : int(round((c + 1) * spf))]
        if len(seg) > 1:
            amps.append(0.5 * (seg.max() - seg.min()))
    A_r_s = float(np.mean(amps)) if amps else np.nan
    # A_b of the continuous curve (dense points; N-independent) and of 50 equidistant points
    # (robotrack's default sampling; the end points weigh 1/50 each, which raises it by 1-3 %)
    tw = tf[: int(round(case.n_cycles * case.fps / f))]  # frames of whole cycles
    A_b = float(np.mean(_tls_rms(centerline(case, tw, n=2000))))
    A_b_50 = float(np.mean(_tls_rms(centerline(case, tw, n=50))))
    # phase of the lateral displacement at f against mean axial position (co-moving frame)
    ax = np.einsum("tnk,tk->tn", p - com[:, None, :], e_t).mean(axis=0)
    Y = (lat * np.exp(-2j * np.pi * f * tt)[:, None]).mean(axis=0)
    amp = np.abs(Y)
    phs = np.unwrap(np.angle(Y))
    order = np.argsort(ax)
    ax_o, ph_o, amp_o = ax[order], phs[order], amp[order]
    ph_o = np.unwrap(ph_o)
    wts = amp_o**2
    A = np.vstack([ax_o, np.ones_like(ax_o)]).T
    sw = np.sqrt(wts)
    slope_w, icpt = np.linalg.lstsq(A * sw[:, None], ph_o * sw, rcond=None)[0]
    slope_u = np.linalg.lstsq(A, ph_o, rcond=None)[0][0]
    res = ph_o - (slope_w * ax_o + icpt)
    # the literal reading of issue 3 (a straight-line fit of phase against axial position, all
    # points equal) is the reference; the amplitude-weighted fit is reported beside it because
    # the two differ by 1-2 % (up to ~10 % for rigid-rotation strokes) on the same exact shapes
    lam = 2 * np.pi / abs(slope_u)
    lam_w = 2 * np.pi / abs(slope_w)
    length = float(np.mean(np.sum(np.hypot(*np.diff(pf, axis=1).transpose(2, 0, 1)), axis=1)))
    return {
        "f_Hz": f,
        "A_r_mm": A_r,
        "A_r_sampled_mm": A_r_s,
        "A_b_mm": A_b,
        "A_b_50pt_mm": A_b_50,
        "wavelength_mm": float(lam),
        "v_phi_mm_s": float(f * lam),
        "v_phi_weighted_mm_s": float(f * lam_w),
        "phase_fit_rms_rad": float(np.sqrt(np.average(res**2, weights=wts))),
        "U_r_mm_s": U,
        "heading_deg": float(np.rad2deg(np.arctan2(e[1], e[0])) % 360),
        "length_mm": length,
    }


# ---------------------------------------------------------------------------------------------
# Robot: optics
# ---------------------------------------------------------------------------------------------
def _outline(pts: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Closed silhouette outline (mm) of a centerline with half-widths ``r``."""
    tng = np.gradient(pts, axis=0)
    tng /= np.hypot(tng[:, 0], tng[:, 1])[:, None]
    nrm = np.stack([-tng[:, 1], tng[:, 0]], axis=1)
    left = pts + nrm * r[:, None]
    right = pts - nrm * r[:, None]
    return np.concatenate([left, right[::-1]], axis=0)


def _frame_layout(case: RobotCase, margin_mm: float = 7.0) -> tuple[int, int, np.ndarray]:
    """Frame size (width, height px) and the mm offset that puts the whole run in view."""
    tt = np.linspace(0, case.n_frames / case.fps, 60)
    p = centerline(case, tt, n=100).reshape(-1, 2)
    lo = p.min(0) - margin_mm
    hi = p.max(0) + margin_mm
    size = (hi - lo) * case.px_per_mm
    w = int(np.ceil(size[0] / 16) * 16)
    h = int(np.ceil(size[1] / 16) * 16)
    w, h = max(w, 160), max(h, 160)
    # centre the run in the frame
    off = lo - ((np.array([w, h]) / case.px_per_mm) - (hi - lo)) / 2
    return w, h, off


def render_robot(case: RobotCase):
    """Render ``case``.

    Returns
    -------
    frames : list of numpy.ndarray
        uint8 frames (height, width).
    truth_cl : numpy.ndarray
        (n_frames, 2000, 2) exact centerlines in mm in IMAGE coordinates (x = col / px_per_mm,
        y = row / px_per_mm, pixel centres), at mid-exposure of each frame.
    """
    rng = np.random.default_rng(case.seed)
    g = case.geometry
    k = case.px_per_mm
    W, H, off = _frame_layout(case)
    S = 3  # supersampling
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    xm, ym = xx / k, yy / k
    Wm, Hm = W / k, H / k
    # --- static illumination: off-centre radial + elliptic vignetting, LED-panel ripple
    cx, cy = Wm * rng.uniform(0.35, 0.65), Hm * rng.uniform(0.35, 0.65)
    rot = rng.uniform(0, np.pi)
    u = (xm - cx) * np.cos(rot) + (ym - cy) * np.sin(rot)
    v = -(xm - cx) * np.sin(rot) + (ym - cy) * np.cos(rot)
    diag = np.hypot(Wm, Hm) / 2
    r2 = (u / (0.9 * diag)) ** 2 + (v / (0.6 * diag)) ** 2
    vign = 1.0 - case.vignette * (0.22 * r2 + 0.08 * ((xm - cx) ** 2 + (ym - cy) ** 2) / diag**2)
    pitch = rng.uniform(5.0, 9.0)  # LED pitch in mm
    ripple = 1.0 + 0.015 * np.cos(2 * np.pi * xm / pitch) * np.cos(2 * np.pi * ym / pitch)
    illum = (rng.uniform(185, 215) * vign * ripple).astype(np.float32)
    # --- static transmission: dust specks and (optionally) faint bead outlines
    static = np.ones((H, W), np.float32)
    for _ in range(case.n_dust):
        x0, y0 = rng.uniform(0, W), rng.uniform(0, H)
        rad = rng.uniform(0.05, 0.25) * k
        dark = rng.uniform(0.3, 0.9)
        cv2.circle(
            static, (int(x0 * 16), int(y0 * 16)), max(1, int(rad * 16)), 1 - dark, -1,
            cv2.LINE_AA, 4,
        )  # fmt: skip
    if case.bead_texture:
        tex = np.zeros((H, W), np.float32)
        n_b = int(Wm * Hm / 1.2)
        for _ in range(n_b):
            x0, y0 = rng.uniform(0, W), rng.uniform(0, H)
            rad = rng.uniform(0.25, 1.0) * k
            cv2.circle(
                tex,
                (int(x0 * 16), int(y0 * 16)),
                int(rad * 16),
                float(rng.choice([-1, 1]) * rng.uniform(0.5, 1.0)),
                1,
                cv2.LINE_AA,
                4,
            )
        tex = cv2.GaussianBlur(tex, (0, 0), 0.7)
        static *= 1 + 0.035 * tex
    static = cv2.GaussianBlur(static, (0, 0), 0.6)
    # --- moving debris / bubbles: small, robot-like darkness
    deb = []
    for _ in range(case.n_debris):
        deb.append(
            dict(
                p=np.array([rng.uniform(0, Wm), rng.uniform(0, Hm)]),
                v=rng.normal(0, 2.0, 2),
                r=rng.uniform(0.2, 0.45),
                a=rng.uniform(0.4, 0.85),
                bubble=rng.random() < 0.4,
            )
        )
    # --- noise model at the background level: shot (Poisson) + read (Gaussian)
    sig = case.noise_sigma
    bg = float(illum.mean())
    sig_r = 0.4 * sig
    gain = bg / max(sig**2 - sig_r**2, 1e-9) if sig > 0 else None  # electrons per grey level
    drift_amp = rng.uniform(0.03, 0.06)
    drift_ph = rng.uniform(0, 2 * np.pi)
    T_rec = case.n_frames / case.fps
    frames, truth = [], []
    sub = np.array([-1 / 3, 0.0, 1 / 3]) * min(case.exposure_s, 0.5 / case.fps)
    tau_b = case.body_transmission
    a_axis = -np.log(tau_b)  # absorbance on the rod axis
    for j in range(case.n_frames):
        t = j / case.fps
        absb = np.zeros((H, W), np.float32)
        for dt in sub:
            pts = centerline(case, t + dt, n=600) - off
            sarc = np.linspace(0, g.length_mm, 600)
            absb += _body_absorbance(pts, sarc, g, k, S, H, W, a_axis) / len(sub)
        truth.append(centerline(case, t, n=2000) - off)
        img = illum * static * np.exp(-absb)
        for dbr in deb:
            pos = dbr["p"] + dbr["v"] * t
            pos = np.mod(pos, [Wm, Hm])
            d2 = (xm - pos[0]) ** 2 + (ym - pos[1]) ** 2
            if dbr["bubble"]:  # dark ring with a bright centre
                ring = np.exp(-((np.sqrt(d2) - dbr["r"]) ** 2) / (2 * (0.06) ** 2))
                img = (
                    img
                    * (1 - dbr["a"] * ring)
                    * (1 + 0.15 * np.exp(-d2 / (2 * (0.3 * dbr["r"]) ** 2)))
                )
            else:
                img = img * (1 - dbr["a"] * np.exp(-d2 / (2 * (0.6 * dbr["r"]) ** 2)))
        drift = 1 + drift_amp * np.sin(2 * np.pi * t / (3 * T_rec) + drift_ph)
        flick = 1 + 0.01 * rng.standard_normal()
        img = img * (drift * flick)
        img = cv2.GaussianBlur(img, (0, 0), case.psf_sigma_px)
        if gain is not None:
            img = rng.poisson(np.clip(img, 0, None) * gain) / gain + rng.normal(0, sig_r, img.shape)
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return frames, np.array(truth)


def _body_absorbance(pts, sarc, g, k, S, H, W, a_axis):
    """Absorbance image of the robot (rod: translucent cylinder; magnet: nearly opaque)."""
    r = g.radius(sarc)
    lo = np.floor(pts.min(0) * k - 4 * k).astype(int)
    hi = np.ceil(pts.max(0) * k + 4 * k).astype(int)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [W, H])
    if np.any(hi <= lo):
        return np.zeros((H, W), np.float32)
    w, h = hi - lo

    # high-res coordinates: u = (x*k - lo + 0.5)*S - 0.5
    def hr(p):
        return ((p * k - lo + 0.5) * S - 0.5) * 16

    body_mask = np.zeros((h * S, w * S), np.uint8)
    sel = sarc >= g.magnet_along_mm * 0.5
    poly = _outline(pts[sel], r[sel])
    cv2.fillPoly(body_mask, [np.rint(hr(poly)).astype(np.int32)], 255, cv2.LINE_8, 4)
    # distance inside the rod (high-res px) -> fraction of the local radius
    dist = cv2.distanceTransform(body_mask, cv2.DIST_L2, 5) / (S * k)  # mm from the edge
    # chord through a cylinder of radius d/2 (flat-topped where the neck is thicker)
    rloc = g.d_mm / 2
    u = np.clip(1 - dist / rloc, 0, 1)
    chord = np.sqrt(np.clip(1 - u**2, 0, 1))
    rim = np.exp(-dist / 0.08)
    ab = (a_axis * chord + 0.35 * rim) * (body_mask > 0)
    # magnet: rounded rectangle across the head, nearly opaque
    head_mask = np.zeros_like(body_mask)
    p0 = pts[0]
    tng = pts[min(30, len(pts) - 1)] - p0
    tng /= np.hypot(*tng)
    nr = np.array([-tng[1], tng[0]])
    a, b = g.magnet_across_mm / 2, g.magnet_along_mm
    cr = 0.35  # corner radius mm
    ang = np.linspace(0, np.pi / 2, 8)
    corners = []
    for (cx, cy, a0) in [
        (b - cr, a - cr, 0.0), (cr, a - cr, np.pi / 2), (cr, -a + cr, np.pi),
        (b - cr, -a + cr, 1.5 * np.pi),
    ]:  # fmt: skip
        for q in ang + a0:
            corners.append((cx + cr * np.cos(q), cy + cr * np.sin(q)))
    corners = np.array(corners)
    hp = p0 + corners[:, :1] * tng + corners[:, 1:] * nr
    cv2.fillPoly(head_mask, [np.rint(hr(hp)).astype(np.int32)], 255, cv2.LINE_8, 4)
    ab = np.maximum(ab, 3.0 * (head_mask > 0))
    small = cv2.resize(ab.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    out = np.zeros((H, W), np.float32)
    out[lo[1] : hi[1], lo[0] : hi[0]] = small
    return out


# ---------------------------------------------------------------------------------------------
# Grains
# ---------------------------------------------------------------------------------------------
@dataclass
class GrainCase:
    """One laser-sheet recording: area fraction, scale (px/mm), frame size (px)."""

    name: str
    phi: float
    px_per_mm: float
    width: int = 512
    height: int = 384
    n_frames: int = 3
    noise_sigma: float = 5.0
    seed: int = 0
    stripe_angle_deg: float = 8.0
    fps: float = 50.0
    edge_dark: bool = True  # beads darken over the last 8 % of the radius (a seam where they touch)


def _pack(rng, phi, Wm, Hm, margin=2.5):
    """Non-overlapping polydisperse discs (x, y, r mm) at area fraction ``phi`` in a padded box."""
    Wp, Hp = Wm + 2 * margin, Hm + 2 * margin
    area = Wp * Hp
    rs = []
    tot = 0.0
    while tot < phi * area:
        D = rng.uniform(0.5, 2.0)  # sphere diameter
        zr = rng.uniform(0.0, 0.6)  # section height / sphere radius
        r = 0.5 * D * np.sqrt(1 - zr**2)
        rs.append(r)
        tot += np.pi * r * r
    r = np.array(rs)
    n = len(r)
    p = np.column_stack([rng.uniform(0, Wp, n), rng.uniform(0, Hp, n)])
    # overlap relaxation (periodic box), with a slight gap target so discs just touch
    for it in range(400):
        tree = cKDTree(np.mod(p, [Wp, Hp]), boxsize=[Wp, Hp])
        pairs = tree.query_pairs(2 * r.max())
        if not pairs:
            break
        pr = np.array(list(pairs))
        dvec = p[pr[:, 1]] - p[pr[:, 0]]
        dvec -= np.round(dvec / [Wp, Hp]) * [Wp, Hp]
        dist = np.hypot(dvec[:, 0], dvec[:, 1]) + 1e-9
        ov = r[pr[:, 0]] + r[pr[:, 1]] + 0.01 - dist
        m = ov > 0
        if not m.any():
            break
        push = (0.5 * ov[m] / dist[m])[:, None] * dvec[m]
        np.add.at(p, pr[m, 0], -push)
        np.add.at(p, pr[m, 1], push)
        if it > 300 and ov[m].max() < 0.02:
            break
    p = np.mod(p, [Wp, Hp]) - margin
    return np.column_stack([p, r])


def render_grains(case: GrainCase):
    """Render ``case``.

    Returns
    -------
    frames : list of numpy.ndarray
        uint8 frames (height, width); bright beads on a dim fluid.
    discs : list of numpy.ndarray
        Per frame, (n, 3) discs x_mm, y_mm, r_mm in image coordinates (x = col / px_per_mm).
    """
    rng = np.random.default_rng(case.seed)
    k = case.px_per_mm
    H, W = case.height, case.width
    Wm, Hm = W / k, H / k
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    # sheet: enters from the left, falls off along x, Gaussian-ish across y; striations
    fall = np.exp(-xx / (W * rng.uniform(1.2, 2.0))) * (
        1 - 0.25 * ((yy - H * rng.uniform(0.3, 0.7)) / H) ** 2
    )
    ang = np.deg2rad(case.stripe_angle_deg)
    perp = -xx * np.sin(ang) + yy * np.cos(ang)
    stri = np.zeros_like(perp)
    for _ in range(12):
        stri += rng.uniform(0.2, 1.0) * np.cos(
            2 * np.pi * perp / rng.uniform(2.0, 14.0) + rng.uniform(0, 6.3)
        )
    stri = 1 + 0.12 * stri / 6
    # fine streak texture along the sheet direction (like the real slice)
    streak = rng.standard_normal((H, W)).astype(np.float32)
    kx = max(3, int(0.8 * k)) | 1
    rotm = cv2.getRotationMatrix2D((W / 2, H / 2), case.stripe_angle_deg, 1.0)
    streak = cv2.blur(streak, (kx * 3, 1))
    streak = cv2.warpAffine(streak, rotm, (W, H), borderMode=cv2.BORDER_REFLECT)
    streak = streak / (streak.std() + 1e-6)
    frames, truths = [], []
    for _j in range(case.n_frames):
        discs = _pack(rng, case.phi, Wm, Hm)
        img = np.zeros((H, W), np.float32)
        speck = ndimage.gaussian_filter(rng.standard_normal((H, W)), 0.08 * k)
        speck /= speck.std() + 1e-9
        for x0, y0, r0 in discs:
            cxp, cyp, rp = x0 * k, y0 * k, r0 * k
            x_lo, x_hi = int(max(0, np.floor(cxp - rp - 2))), int(min(W, np.ceil(cxp + rp + 3)))
            y_lo, y_hi = int(max(0, np.floor(cyp - rp - 2))), int(min(H, np.ceil(cyp + rp + 3)))
            if x_lo >= x_hi or y_lo >= y_hi:
                continue
            dx = xx[y_lo:y_hi, x_lo:x_hi] - cxp
            dy = yy[y_lo:y_hi, x_lo:x_hi] - cyp
            rr = np.sqrt(dx * dx + dy * dy)
            cover = np.clip(rp - rr + 0.5, 0, 1)  # anti-aliased disc
            q = rr / rp
            bright = rng.uniform(0.55, 1.0)
            rim_h = rng.uniform(0.0, 0.35)  # bright rim on some beads
            prof = 1 + rim_h * np.exp(-((q - 0.88) ** 2) / 0.004)
            if case.edge_dark:  # slightly dark edge -> seam between touching beads
                prof = prof * np.clip((1 - q) / 0.08, 0.35, 1.0)
            tex = 1 + 0.12 * speck[y_lo:y_hi, x_lo:x_hi] + 0.10 * streak[y_lo:y_hi, x_lo:x_hi]
            img[y_lo:y_hi, x_lo:x_hi] += cover * bright * prof * tex
        img = 35 + 190 * img * fall * stri
        img += 8 * fall * (1 + 0.3 * streak)  # fluid glow
        img = cv2.GaussianBlur(img, (0, 0), 0.9)
        sig = case.noise_sigma
        if sig > 0:
            gain = 120.0 / (0.6 * sig**2)
            img = rng.poisson(np.clip(img, 0, None) * gain) / gain + rng.normal(
                0, 0.6 * sig, img.shape
            )
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        truths.append(discs)
    return frames, truths


def grain_truth(
    discs: np.ndarray,
    width_mm: float,
    height_mm: float,
    roi: tuple[float, float, float, float] | None = None,
) -> dict:
    """Count (centroid in box) and exact area fraction of discs in the box (mm)."""
    x0, y0, x1, y1 = roi if roi is not None else (0.0, 0.0, width_mm, height_mm)
    x, y, r = discs.T
    inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
    # exact-enough area fraction: rasterise the discs at 0.01 mm
    step = 0.01
    nx, ny = int(round((x1 - x0) / step)), int(round((y1 - y0) / step))
    mask = np.zeros((ny, nx), bool)
    gx = x0 + (np.arange(nx) + 0.5) * step
    gy = y0 + (np.arange(ny) + 0.5) * step
    for xc, yc, rc in discs:
        i0, i1 = np.searchsorted(gx, [xc - rc, xc + rc])
        j0, j1 = np.searchsorted(gy, [yc - rc, yc + rc])
        if i0 >= i1 or j0 >= j1:
            continue
        sub = (gx[None, i0:i1] - xc) ** 2 + (gy[j0:j1, None] - yc) ** 2 <= rc * rc
        mask[j0:j1, i0:i1] |= sub
    af = mask.mean()
    area = (x1 - x0) * (y1 - y0)
    return {
        "n_grains": int(inside.sum()),
        "area_fraction": float(af),
        "number_density_mm2": float(inside.sum() / area),
        "n_grains_r_ge_0p25": int((inside & (r >= 0.25)).sum()),
    }
