"""Renderer of laser-sheet recordings of a granular bed in a known flow, with its truth.

A polydisperse bed is packed as in :mod:`robotrack.synth.grains` (touching discs, the
sections of spheres cut by the sheet) and every grain is carried by a known velocity field:

- ``"translation"``: the whole bed moves at ``speed_mm_s`` along ``angle_deg``;
- ``"rotation"``: rigid rotation about ``center_mm``, ``speed_mm_s`` at the frame's corner
  farthest from the centre;
- ``"vortex"``: a Lamb-Oseen vortex about ``center_mm`` of core radius ``core_mm``
  (azimuthal speed ``C (1 - exp(-r^2/a^2)) / r``), peak speed ``speed_mm_s`` at
  ``r = 1.121 a``;
- ``"shear"``: simple shear ``u = gamma (y - y_c)``, ``speed_mm_s`` at the top and bottom
  edges, opposite ways;
- ``"burrow"``: the robot's dark silhouette (as drawn by :mod:`robotrack.synth.grains`)
  crosses the bed along +x at ``speed_mm_s``; its head pushes the grains aside in front and
  draws them back in behind (the potential flow of a cylinder of radius ``head_radius_mm``
  moving through the bed: ``U a^2 (cos 2 theta, sin 2 theta) / r^2`` about the head), so the
  burrow the body leaves refills behind it. Grains overlapping the silhouette are out of
  the sheet (not drawn, not in the truth) until it has passed.

The bed is not re-packed as it deforms: where a flow (or the jitter) makes two grains
overlap by more than :data:`OVERLAP_HIDDEN` of the smaller radius, the smaller one has left
the sheet (as grains of a 3-D bed pass above and below each other) and is neither drawn nor
in the truth until the overlap ends.

Each grain also jitters: its offset from the advected position follows
``o[k+1] = a o[k] + jitter_mm * N(0, 1)`` per component and frame (``a = 1 - 1 /
jitter_memory_frames``: random kicks, held near the flow as a grain is held in its cage, so
that touching grains hardly overlap), so its frame-to-frame steps fluctuate about the mean
flow by a known amount. The jitter's granular temperature is ``T = jitter_mm^2 * fps^2``
(per-component variance of the kicks' velocity, mm^2/s^2), in ``truth["T_mm2_s2"]``; the
steps' own variance about the mean flow is ``2 / (1 + a)`` times it (the cage makes
successive steps anticorrelated), in ``truth["T_step_mm2_s2"]``.

Truth per frame: every visible grain's ``id``, position (mm, jitter included), section
radius (mm) and the mean-flow velocity carrying it (mm/s) as an array
``grains`` with columns :data:`TRUTH_COLUMNS`; :func:`truth_table` gives them as one
DataFrame and :func:`flow_velocity` evaluates the field anywhere.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from . import SynthResult
from .grains import (
    _ROBOT_DEFAULTS,
    _draw_frame,
    _merge,
    _pack_discs,
    _robot_centerline,
    _robot_distance,
    _striation_field,
)

__all__ = [
    "FLOWS",
    "TRUTH_COLUMNS",
    "flow_velocity",
    "render_flow",
    "robot_track",
    "score_tracks",
    "truth_table",
]

#: The flows :func:`render_flow` renders.
FLOWS = ("translation", "rotation", "vortex", "shear", "burrow")
#: Columns of each frame's ``truth["frames"][i]["grains"]`` array.
TRUTH_COLUMNS = ("id", "x_mm", "y_mm", "r_mm", "u_mm_s", "v_mm_s")

#: Overlap depth (fraction of the smaller radius) from which the smaller of two overlapping
#: grains is out of the sheet.
OVERLAP_HIDDEN = 0.25

#: Peak of ``(1 - exp(-s^2)) / s`` (the Lamb-Oseen profile in units of the core radius).
_LO_PEAK_S = 1.1209
_LO_PEAK = (1.0 - math.exp(-(_LO_PEAK_S**2))) / _LO_PEAK_S
#: Sub-steps per frame of the burrow flow's integration (midpoint rule).
_SUBSTEPS = 4


def _field(kind: str, p: dict[str, Any], x: np.ndarray, y: np.ndarray, t: float):
    """Mean-flow velocity (mm/s) at points (mm) at time t (s)."""
    if kind == "translation":
        a = math.radians(p["angle_deg"])
        u = np.full(np.shape(x), p["speed_mm_s"] * math.cos(a))
        return u, np.full(np.shape(x), p["speed_mm_s"] * math.sin(a))
    cx, cy = p["center_mm"]
    dx, dy = x - cx, y - cy
    if kind == "rotation":
        return -p["omega_rad_s"] * dy, p["omega_rad_s"] * dx
    if kind == "vortex":
        om = _vortex_omega(p, np.hypot(dx, dy))
        return -om * dy, om * dx
    if kind == "shear":
        return p["rate_s"] * dy, np.zeros(np.shape(x))
    if kind == "burrow":
        hx = p["robot"]["head_x_mm"] + p["robot"]["speed_mm_s"] * t
        dx, dy = x - hx, y - p["robot"]["head_y_mm"]
        r2 = np.maximum(dx * dx + dy * dy, p["head_radius_mm"] ** 2)
        k = p["robot"]["speed_mm_s"] * p["head_radius_mm"] ** 2 / (r2 * r2)
        return k * (dx * dx - dy * dy), k * (2.0 * dx * dy)
    raise ValueError(f"unknown flow {kind!r}; known: {', '.join(FLOWS)}")


def _vortex_omega(p: dict[str, Any], r: np.ndarray) -> np.ndarray:
    """Angular speed (rad/s) of the Lamb-Oseen vortex at radius r (mm)."""
    a = p["core_mm"]
    s2 = np.maximum((r / a) ** 2, 1e-12)
    return p["circulation_mm2_s"] * (-np.expm1(-s2)) / (s2 * a * a)


def _advect(kind: str, p: dict[str, Any], xy0: np.ndarray, t: float, prev: np.ndarray, dt: float):
    """Base positions (mm) at time t: exact for the steady flows, integrated for the burrow
    from ``prev`` (positions at ``t - dt``)."""
    x0, y0 = xy0[:, 0], xy0[:, 1]
    if kind == "translation":
        u, v = _field(kind, p, x0, y0, 0.0)
        return np.column_stack([x0 + u * t, y0 + v * t])
    if kind == "shear":
        u, _ = _field(kind, p, x0, y0, 0.0)
        return np.column_stack([x0 + u * t, y0])
    if kind in ("rotation", "vortex"):
        cx, cy = p["center_mm"]
        dx, dy = x0 - cx, y0 - cy
        om = p["omega_rad_s"] if kind == "rotation" else _vortex_omega(p, np.hypot(dx, dy))
        c, s = np.cos(om * t), np.sin(om * t)
        return np.column_stack([cx + c * dx - s * dy, cy + s * dx + c * dy])
    xy = prev.copy()  # burrow: midpoint rule in sub-steps
    h = dt / _SUBSTEPS
    for j in range(_SUBSTEPS):
        ts = t - dt + j * h
        u, v = _field(kind, p, xy[:, 0], xy[:, 1], ts)
        um, vm = _field(kind, p, xy[:, 0] + 0.5 * h * u, xy[:, 1] + 0.5 * h * v, ts + 0.5 * h)
        xy[:, 0] += h * um
        xy[:, 1] += h * vm
    return xy


def _hide_overlaps(xy: np.ndarray, r: np.ndarray, vis: np.ndarray) -> None:
    """Clear ``vis`` of the smaller grain of every pair overlapping by more than
    :data:`OVERLAP_HIDDEN` of its radius (deepest overlaps first)."""
    from scipy.spatial import cKDTree

    idx = np.flatnonzero(vis)
    if len(idx) < 2:
        return
    pairs = cKDTree(xy[idx]).query_pairs(2.0 * float(r[idx].max()), output_type="ndarray")
    i, j = idx[pairs[:, 0]], idx[pairs[:, 1]]
    depth = (r[i] + r[j] - np.hypot(*(xy[i] - xy[j]).T)) / np.minimum(r[i], r[j])
    deep = depth > OVERLAP_HIDDEN
    for a, b in zip(i[deep][np.argsort(-depth[deep])], j[deep][np.argsort(-depth[deep])]):
        if vis[a] and vis[b]:
            vis[b if r[b] <= r[a] else a] = False


def flow_velocity(
    truth: dict[str, Any], x_mm: np.ndarray, y_mm: np.ndarray, t_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The render's mean-flow velocity at points, lab frame.

    Parameters
    ----------
    truth : dict
        ``render_flow(...).truth``.
    x_mm, y_mm : array_like
        Points, mm.
    t_s : float
        Time, s (only the burrow's field depends on it).

    Returns
    -------
    (u, v) : arrays of float
        Velocity components, mm/s.
    """
    p = truth["flow"]
    return _field(p["kind"], p, np.asarray(x_mm, float), np.asarray(y_mm, float), float(t_s))


def truth_table(truth: dict[str, Any]) -> pd.DataFrame:
    """Every frame's visible grains as one table: ``frame``, ``t_s``, then
    :data:`TRUTH_COLUMNS` (``id`` as ``particle``); mm and mm/s."""
    parts = []
    for f in truth["frames"]:
        g = np.asarray(f["grains"], float).reshape(-1, len(TRUTH_COLUMNS))
        d = pd.DataFrame(g, columns=list(TRUTH_COLUMNS))
        d.insert(0, "t_s", f["t_s"])
        d.insert(0, "frame", f["frame"])
        parts.append(d)
    out = pd.concat(parts, ignore_index=True)
    out["id"] = out["id"].astype(np.int64)
    return out.rename(columns={"id": "particle"})


def _match_frame(xy: np.ndarray, grains: np.ndarray) -> np.ndarray:
    """True id of each detection (its centre inside the nearest true disc), else -1."""
    from scipy.spatial import cKDTree

    out = np.full(len(xy), -1, np.int64)
    if len(xy) == 0 or len(grains) == 0:
        return out
    d, j = cKDTree(grains[:, 1:3]).query(xy)
    ok = d < grains[j, 3]
    out[ok] = grains[j[ok], 0].astype(np.int64)
    return out


def score_tracks(tracks: pd.DataFrame, truth: dict[str, Any]) -> dict[str, float]:
    """Linking scores of ``tracks`` against a :func:`render_flow` truth.

    A detection is the true grain whose disc holds its centre (the nearest). A link is two
    rows of one ``particle`` in successive frames; it is correct when both ends are the same
    true grain. A true step is a grain wholly inside the frame (its disc) in two successive
    frames; it is recovered when a correct link joins them (a grain cut by the frame's
    edge is not measured: its centroid is that of the part seen).

    Parameters
    ----------
    tracks : pandas.DataFrame
        ``frame``, ``particle``, ``x_mm``, ``y_mm`` (e.g. ``FlowResult.tracks``).
    truth : dict
        ``render_flow(...).truth``.

    Returns
    -------
    dict
        ``n_links``, ``link_correct_fraction``, ``n_true_steps``,
        ``steps_recovered_fraction``, ``detections_matched_fraction`` and
        ``localisation_rms_mm`` (per component, detections of grains wholly inside the
        frame).
    """
    p = truth["parameters"]
    w_mm, h_mm = p["width"] / p["px_per_mm"], p["height"] / p["px_per_mm"]
    frames = truth["frames"]
    t = tracks.sort_values(["frame", "particle"]).reset_index(drop=True)
    tid = np.full(len(t), -1, np.int64)
    err = []
    for k, idx in t.groupby("frame").indices.items():
        g = np.asarray(frames[int(k)]["grains"], float).reshape(-1, len(TRUTH_COLUMNS))
        xy = t[["x_mm", "y_mm"]].to_numpy()[idx]
        m = _match_frame(xy, g)
        tid[idx] = m
        pos = {int(i): row for i, row in zip(g[:, 0], g)}
        for (x, y), i in zip(xy, m):
            row = pos.get(int(i))
            if (
                row is not None
                and row[3] < row[1] < w_mm - row[3]
                and row[3] < row[2] < h_mm - row[3]
            ):
                err.append((x - row[1], y - row[2]))
    t = t.assign(tid=tid).sort_values(["particle", "frame"])
    same = (t["particle"].to_numpy()[1:] == t["particle"].to_numpy()[:-1]) & (
        t["frame"].to_numpy()[1:] == t["frame"].to_numpy()[:-1] + 1
    )
    a = t["tid"].to_numpy()[:-1][same]
    b = t["tid"].to_numpy()[1:][same]
    k0 = t["frame"].to_numpy()[:-1][same]
    good = (a == b) & (a >= 0)
    linked = set(zip(k0[good].tolist(), a[good].tolist()))
    n_true = n_rec = 0
    for k in range(len(frames) - 1):
        ids = []
        for f in (frames[k], frames[k + 1]):
            g = np.asarray(f["grains"], float).reshape(-1, len(TRUTH_COLUMNS))
            x, y, r = g[:, 1], g[:, 2], g[:, 3]
            inside = (x >= r) & (x <= w_mm - r) & (y >= r) & (y <= h_mm - r)
            ids.append(g[inside, 0].astype(np.int64))
        both = np.intersect1d(*ids)
        n_true += len(both)
        n_rec += sum((k, int(i)) in linked for i in both)
    e = np.asarray(err, float).reshape(-1, 2)
    return {
        "n_links": int(same.sum()),
        "link_correct_fraction": float(good.mean()) if same.any() else float("nan"),
        "n_true_steps": int(n_true),
        "steps_recovered_fraction": n_rec / n_true if n_true else float("nan"),
        "detections_matched_fraction": float((tid >= 0).mean()) if len(tid) else float("nan"),
        "localisation_rms_mm": float(np.sqrt(np.mean(e**2))) if len(e) else float("nan"),
    }


def robot_track(truth: dict[str, Any]) -> pd.DataFrame:
    """The burrow's robot as a back-lit track would give it (``frames.csv`` of ``robotrack
    track``: ``frame``, ``t_s``, ``head_x_mm``, ``head_y_mm``, ``tail_x_mm``,
    ``tail_y_mm``), for ``--follow-track``."""
    rows = []
    for f in truth["frames"]:
        rob = f.get("robot")
        if rob:
            (hx, hy), (tx, ty) = rob["centerline_mm"][0], rob["centerline_mm"][-1]
            rows.append((f["frame"], f["t_s"], hx, hy, tx, ty))
    cols = ["frame", "t_s", "head_x_mm", "head_y_mm", "tail_x_mm", "tail_y_mm"]
    return pd.DataFrame(rows, columns=cols)


def _flow_params(
    kind: str,
    *,
    w_mm: float,
    h_mm: float,
    speed: float,
    angle_deg: float,
    center_mm: tuple[float, float] | None,
    core_mm: float | None,
    head_radius_mm: float,
    robot: dict[str, Any] | None,
) -> dict[str, Any]:
    c = (0.5 * w_mm, 0.5 * h_mm) if center_mm is None else tuple(map(float, center_mm))
    p: dict[str, Any] = {"kind": kind, "speed_mm_s": speed, "center_mm": list(c)}
    if kind == "translation":
        p["angle_deg"] = float(angle_deg)
    elif kind == "rotation":
        far = max(math.hypot(x - c[0], y - c[1]) for x in (0.0, w_mm) for y in (0.0, h_mm))
        p["omega_rad_s"] = speed / far
    elif kind == "vortex":
        a = 0.25 * min(w_mm, h_mm) if core_mm is None else float(core_mm)
        p["core_mm"] = a
        p["circulation_mm2_s"] = speed * a / _LO_PEAK
    elif kind == "shear":
        p["rate_s"] = speed / (0.5 * h_mm)
    elif kind == "burrow":
        rob = _merge(_ROBOT_DEFAULTS, robot or True)
        rob["speed_mm_s"] = speed
        if rob["head_x_mm"] is None:
            rob["head_x_mm"] = 0.6 * w_mm
        if rob["head_y_mm"] is None:
            rob["head_y_mm"] = 0.5 * h_mm
        p["robot"] = rob
        p["head_radius_mm"] = float(head_radius_mm)
    else:
        raise ValueError(f"unknown flow {kind!r}; known: {', '.join(FLOWS)}")
    return p


def _domain(kind: str, p: dict[str, Any], w_mm: float, h_mm: float, dur: float, m: float):
    """The packed region (x0, y0, x1, y1), mm: every grain that enters the frame."""
    if kind in ("rotation", "vortex"):
        cx, cy = p["center_mm"]
        far = max(math.hypot(x - cx, y - cy) for x in (0.0, w_mm) for y in (0.0, h_mm)) + m
        return cx - far, cy - far, cx + far, cy + far
    reach = p["speed_mm_s"] * dur
    if kind == "translation":
        a = math.radians(p["angle_deg"])
        ux, uy = reach * math.cos(a), reach * math.sin(a)
        return (-m - max(ux, 0), -m - max(uy, 0), w_mm + m - min(ux, 0), h_mm + m - min(uy, 0))
    if kind == "shear":
        return -m - reach, -m, w_mm + m + reach, h_mm + m
    return -m, -m, w_mm + m, h_mm + m


def _illumination(rng, height, width, striations, sheet_falloff, px_per_mm) -> np.ndarray:
    """The sheet's fall-off along +x and across, times the striations (as render_grains)."""
    strat = _striation_field(rng, height, width, striations, px_per_mm)
    cols = np.arange(width, dtype=np.float32)[None, :]
    rows = np.arange(height, dtype=np.float32)[:, None]
    sheet = np.exp(np.log(max(1.0 - sheet_falloff, 1e-3)) * cols / max(width - 1, 1))
    sheet = sheet * (1.0 - 0.15 * ((rows - height / 2) / (height / 2)) ** 2)
    return (sheet * strat).astype(np.float32)


def _simulate(flow, p, discs, rng, *, n_frames, fps, w_mm, h_mm, px_per_mm, jitter_mm, a):
    """Every frame's truth, the visible grains' indices and their positions (mm)."""
    n = len(discs)
    offset = rng.normal(0.0, jitter_mm / math.sqrt(max(1.0 - a * a, 1e-12)), (n, 2))
    xy0 = discs[:, :2].copy()
    base = xy0.copy()
    half_px = 0.5 / px_per_mm
    r = discs[:, 2]
    frames_truth: list[dict[str, Any]] = []
    visible: list[np.ndarray] = []
    positions: list[np.ndarray] = []
    for i in range(n_frames):
        t = i / fps
        if i:
            base = _advect(flow, p, xy0, t, base, 1.0 / fps)
            offset = a * offset + rng.normal(0.0, jitter_mm, (n, 2))
        xy = base + offset
        vis = (
            (xy[:, 0] + r > -half_px)
            & (xy[:, 0] - r < w_mm - half_px)
            & (xy[:, 1] + r > -half_px)
            & (xy[:, 1] - r < h_mm - half_px)
        )
        rob = None
        if flow == "burrow":
            pts, half = _robot_centerline(p["robot"], t)
            vis &= _robot_distance(xy[:, 0], xy[:, 1], pts, half) > r
            rob = {
                "centerline_mm": np.round(pts, 4).tolist(),
                "half_width_mm": np.round(half, 4).tolist(),
                "head_mm": np.round(pts[0], 4).tolist(),
                "heading_deg": 0.0,
            }
        _hide_overlaps(xy, r, vis)
        idx = np.flatnonzero(vis)
        u, v = _field(flow, p, base[idx, 0], base[idx, 1], t)
        grains = np.column_stack([idx.astype(float), xy[idx], r[idx], u, v])
        frames_truth.append({"frame": i, "t_s": t, "grains": grains, "robot": rob})
        visible.append(idx)
        positions.append(xy[idx])
    return frames_truth, visible, positions


def render_flow(
    *,
    flow: str = "translation",
    n_frames: int = 20,
    fps: float = 50.0,
    px_per_mm: float = 10.0,
    width: int = 256,
    height: int = 160,
    phi: float = 0.4,
    diameter_range_mm: tuple[float, float] = (0.8, 1.6),
    speed_mm_s: float | None = None,
    angle_deg: float = 30.0,
    center_mm: tuple[float, float] | None = None,
    core_mm: float | None = None,
    head_radius_mm: float = 2.0,
    robot: dict[str, Any] | None = None,
    jitter_mm: float = 0.02,
    jitter_memory_frames: float = 5.0,
    section_min_fraction: float = 0.6,
    touch_fraction: float = 0.7,
    sheet_falloff: float = 0.35,
    striations: float = 0.3,
    brightness_spread: float = 0.35,
    fluid_level: float = 0.08,
    blur: float = 0.9,
    noise: float = 3.0,
    level: float = 220.0,
    bit_depth: int = 8,
    seed: int = 0,
) -> SynthResult:
    """Render a laser-sheet recording of grains carried by a known flow, with its truth.

    Parameters
    ----------
    flow : {"translation", "rotation", "vortex", "shear", "burrow"}
        The velocity field (see the module's docstring).
    n_frames : int
        Number of frames.
    fps : float
        Frame rate, frames per second.
    px_per_mm : float
        Image scale, pixels per mm.
    width, height : int
        Frame size, pixels.
    phi : float
        Area fraction of the bed (dimensionless).
    diameter_range_mm : (float, float)
        Smallest and largest sphere diameter, mm.
    speed_mm_s : float, optional
        Top speed of the flow, mm/s (the burrow's: the robot's speed). Default: 3 px a frame.
    angle_deg : float
        Direction of the translation, degrees from +x (towards +y, down the image).
    center_mm : (float, float), optional
        Centre of the rotation, the vortex and the shear, mm (default: the frame's centre).
    core_mm : float, optional
        Core radius of the vortex, mm (default: a quarter of the frame's smaller side).
    head_radius_mm : float
        Radius of the cylinder whose potential flow the robot's head drives (burrow), mm.
    robot : dict, optional
        Burrow: overrides of the robot of :func:`robotrack.synth.grains.render_grains`
        (``head_x_mm`` default 60 % of the width, ``head_y_mm``, ``f_Hz``, ...).
    jitter_mm : float
        Standard deviation of each grain's random step per frame and component, mm.
    jitter_memory_frames : float
        Relaxation time of the jitter's offset towards the advected position, frames.
    section_min_fraction, touch_fraction, sheet_falloff, striations, brightness_spread, \
fluid_level, blur, noise, level, bit_depth
        The bed and image of :func:`robotrack.synth.grains.render_grains`.
    seed : int
        Seed of the random generator (deterministic output).

    Returns
    -------
    SynthResult
        ``truth``: ``kind="flow"``, ``flow`` (the field's parameters), ``T_mm2_s2`` and
        ``T_step_mm2_s2`` (the jitter's temperature and its steps', mm^2/s^2),
        ``jitter_mm``, and per frame ``frame``, ``t_s``, ``grains`` (array, columns
        :data:`TRUTH_COLUMNS`), ``robot`` (burrow: as in ``render_grains``; else None).
    """
    if flow not in FLOWS:
        raise ValueError(f"unknown flow {flow!r}; known: {', '.join(FLOWS)}")
    if not 0 < phi < 0.8:
        raise ValueError(f"phi must be in (0, 0.8), got {phi}")
    if jitter_memory_frames < 1:
        raise ValueError("jitter_memory_frames must be >= 1")
    rng = np.random.default_rng(seed)
    w_mm, h_mm = width / px_per_mm, height / px_per_mm
    speed = 3.0 / px_per_mm * fps if speed_mm_s is None else float(speed_mm_s)
    p = _flow_params(
        flow,
        w_mm=w_mm,
        h_mm=h_mm,
        speed=speed,
        angle_deg=angle_deg,
        center_mm=center_mm,
        core_mm=core_mm,
        head_radius_mm=head_radius_mm,
        robot=robot,
    )
    margin = diameter_range_mm[1]
    dur = max(n_frames - 1, 0) / fps
    discs = _pack_discs(
        rng,
        *_domain(flow, p, w_mm, h_mm, dur, margin),
        phi,
        diameter_range_mm,
        section_min_fraction,
        touch_fraction,
    )
    if flow in ("rotation", "vortex"):  # the disc every grain entering the frame comes from
        cx, cy = p["center_mm"]
        far = max(math.hypot(x - cx, y - cy) for x in (0.0, w_mm) for y in (0.0, h_mm))
        discs = discs[np.hypot(discs[:, 0] - cx, discs[:, 1] - cy) <= far + margin]
    n = len(discs)
    brightness = 1.0 - brightness_spread * rng.random(n)
    phase = rng.uniform(0, 2 * np.pi, (n, 2))
    illum = _illumination(rng, height, width, striations, sheet_falloff, px_per_mm)
    a = 1.0 - 1.0 / float(jitter_memory_frames)
    frames_truth, visible, positions = _simulate(
        flow, p, discs, rng, n_frames=n_frames, fps=fps, w_mm=w_mm, h_mm=h_mm,
        px_per_mm=px_per_mm, jitter_mm=jitter_mm, a=a,
    )  # fmt: skip

    params = {
        "flow": flow,
        "n_frames": n_frames,
        "fps": fps,
        "px_per_mm": px_per_mm,
        "width": width,
        "height": height,
        "phi": phi,
        "diameter_range_mm": list(diameter_range_mm),
        "speed_mm_s": speed,
        "jitter_mm": jitter_mm,
        "jitter_memory_frames": jitter_memory_frames,
        "section_min_fraction": section_min_fraction,
        "touch_fraction": touch_fraction,
        "sheet_falloff": sheet_falloff,
        "striations": striations,
        "brightness_spread": brightness_spread,
        "fluid_level": fluid_level,
        "blur": blur,
        "noise": noise,
        "level": level,
        "bit_depth": bit_depth,
        "seed": seed,
    }
    truth = {
        "kind": "flow",
        "parameters": params,
        "px_per_mm": px_per_mm,
        "fps": fps,
        "flow": p,
        "jitter_mm": jitter_mm,
        "T_mm2_s2": jitter_mm**2 * fps**2,
        "T_step_mm2_s2": 2.0 * jitter_mm**2 / (1.0 + a) * fps**2,
        "frames": frames_truth,
    }

    def frames():
        frng = np.random.default_rng(seed + 1)
        for i in range(n_frames):
            idx = visible[i]
            yield _draw_frame(
                np.column_stack([positions[i], discs[idx, 2]]),
                brightness[idx],
                phase[idx],
                frames_truth[i]["robot"],
                illum,
                px_per_mm=px_per_mm,
                fluid_level=fluid_level,
                blur=blur,
                noise=noise,
                level=level,
                bit_depth=bit_depth,
                rng=frng,
            )

    return SynthResult(frames=frames, n_frames=n_frames, fps=fps, truth=truth, bit_depth=bit_depth)
