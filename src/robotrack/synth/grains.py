"""Renderer of fluorescent laser-sheet sections of a polydisperse granular bed.

The bed is a settled packing of hydrogel spheres (diameters ``diameter_range_mm``) cut by a
laser sheet: each sphere of radius ``R`` whose centre lies at a random height within the
sheet's reach shows as a bright disc of radius ``r = sqrt(R**2 - z**2)`` (``r >= R *
section_min_fraction``; thinner caps hardly fluoresce). The discs are packed directly in 2-D
by random sequential addition, largest first, most of them placed tangent to a disc already
there (so grains touch, never overlap), until the area fraction ``phi`` is reached.

Optional parts:

- a **burrow**: behind the robot's head the bed is thinned, each grain being absent with
  probability ``depth * exp(-s / l) * exp(-eta**2 / (2 w**2))`` (``s`` the distance behind the
  head, ``eta`` the lateral offset, ``l = speed * recovery_time_s``); a grain left behind
  reappears as the head moves on, so the burrow closes over ``recovery_time_s``;
- the **robot**: a dark, non-fluorescent silhouette (magnet head, thickened neck, slender
  body) undulating with a travelling wave and moving at ``speed_mm_s``; grains never overlap it.

Image: each grain's uneven brightness, the sheet's fall-off along its direction of
propagation (+x) and across it, striations (thin dark streaks along the sheet), a dim fluid
glow, Gaussian blur, Gaussian noise and quantisation to ``bit_depth`` bits.

Coordinates: pixel (row r, column c) has its centre at ``(x, y) = (c, r) / px_per_mm`` mm
(y points down the image), as in the rest of robotrack.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from . import SynthResult
from ._optics import add_noise, quantise

__all__ = ["render_grains", "robot_mask", "truth_in_box"]

_BURROW_DEFAULTS = {
    "depth": 0.6,  # largest fraction of grains missing just behind the head (dimensionless)
    "recovery_time_s": 0.3,  # time for the burrow to close by a factor e
    "recovery_distance_mm": 6.0,  # used when the robot does not advance (speed 0)
    "half_width_mm": 3.5,  # Gaussian half width of the burrow across the robot's axis
}
_ROBOT_DEFAULTS = {
    "head_x_mm": None,  # initial head position (default: 70 % of the frame width)
    "head_y_mm": None,  # default: mid-height
    "speed_mm_s": 20.0,  # forward speed along +x
    "f_Hz": 6.0,  # stroke frequency
    "amplitude_mm": 2.5,  # tail amplitude A_r
    "wavelength_mm": 30.0,  # wave length of the travelling wave
    "length_mm": 32.0,  # magnet + body
    "head_half_width_mm": 1.5,  # magnet, 3 mm across
    "head_length_mm": 2.0,  # magnet, 2 mm along
    "neck_half_width_mm": 1.63,  # body thickened to about 2 d near the head
    "neck_length_mm": 4.0,
    "body_half_width_mm": 0.815,  # d / 2
}


def _merge(defaults: dict[str, Any], given: bool | dict[str, Any] | None) -> dict | None:
    if given is None or given is False:
        return None
    out = dict(defaults)
    if isinstance(given, dict):
        unknown = set(given) - set(defaults)
        if unknown:
            raise ValueError(f"unknown parameters {sorted(unknown)}; known: {sorted(defaults)}")
        out.update(given)
    return out


def _pack_discs(
    rng: np.random.Generator,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    phi: float,
    diameter_range_mm: tuple[float, float],
    section_min_fraction: float,
    touch_fraction: float,
) -> np.ndarray:
    """Non-overlapping discs in ``[x0, x1] x [y0, y1]`` (mm) at area fraction ``phi``.

    Returns an ``(n, 3)`` array of x, y, r (mm).
    """
    area = (x1 - x0) * (y1 - y0)
    dmin, dmax = diameter_range_mm
    radii = []
    total = 0.0
    target = phi * area
    while total < target * 1.15:
        big_r = 0.5 * rng.uniform(dmin, dmax, 256)
        zmax = np.sqrt(1.0 - section_min_fraction**2)
        z = rng.uniform(-zmax, zmax, 256) * big_r
        r = np.sqrt(big_r**2 - z**2)
        radii.extend(r.tolist())
        total += float(np.sum(np.pi * r**2))
    radii = np.sort(np.asarray(radii))[::-1]
    rmax = float(radii[0])
    cell = 2.0 * rmax
    nx = max(1, math.ceil((x1 - x0) / cell))
    ny = max(1, math.ceil((y1 - y0) / cell))
    grid: dict[tuple[int, int], list[int]] = {}
    xs: list[float] = []
    ys: list[float] = []
    rs: list[float] = []
    placed_area = 0.0

    def fits(x: float, y: float, r: float) -> bool:
        if x - x0 < -r or x > x1 + r or y < y0 - r or y > y1 + r:
            return False
        cx, cy = int((x - x0) // cell), int((y - y0) // cell)
        for i in range(cx - 1, cx + 2):
            for j in range(cy - 1, cy + 2):
                for k in grid.get((i, j), ()):
                    if (xs[k] - x) ** 2 + (ys[k] - y) ** 2 < (rs[k] + r) ** 2 - 1e-9:
                        return False
        return True

    for r in radii:
        if placed_area >= target:
            break
        r = float(r)
        for _ in range(60):
            if xs and rng.random() < touch_fraction:
                k = int(rng.integers(len(xs)))
                a = rng.uniform(0.0, 2.0 * np.pi)
                dist = rs[k] + r + 1e-6
                x, y = xs[k] + dist * math.cos(a), ys[k] + dist * math.sin(a)
                if not (x0 <= x <= x1 and y0 <= y <= y1):
                    continue
            else:
                x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if fits(x, y, r):
                key = (int((x - x0) // cell), int((y - y0) // cell))
                grid.setdefault(key, []).append(len(xs))
                xs.append(x)
                ys.append(y)
                rs.append(r)
                placed_area += math.pi * r * r
                break
    del nx, ny
    return np.column_stack([xs, ys, rs]) if xs else np.zeros((0, 3))


def _robot_centerline(p: dict[str, Any], t: float) -> tuple[np.ndarray, np.ndarray]:
    """Centerline points (n, 2) mm head -> tail and their half widths (n,) mm at time t."""
    length = float(p["length_mm"])
    s = np.arange(0.0, length + 1e-9, 0.2)
    amp = float(p["amplitude_mm"]) * (s / length) ** 2
    lateral = amp * np.cos(2.0 * np.pi * (p["f_Hz"] * t - s / p["wavelength_mm"]))
    lateral -= lateral[0]
    hx = p["head_x_mm"] + p["speed_mm_s"] * t
    pts = np.column_stack([hx - s, p["head_y_mm"] + lateral])
    half = np.full_like(s, float(p["body_half_width_mm"]))
    half[s <= p["head_length_mm"] + p["neck_length_mm"]] = p["neck_half_width_mm"]
    half[s <= p["head_length_mm"]] = p["head_half_width_mm"]
    return pts, half


def _robot_distance(px: np.ndarray, py: np.ndarray, pts: np.ndarray, half: np.ndarray):
    """Signed distance (mm, negative inside) of points to the robot (a chain of discs)."""
    d = np.full(px.shape, np.inf)
    for (cx, cy), h in zip(pts, half):
        np.minimum(d, np.hypot(px - cx, py - cy) - h, out=d)
    return d


def robot_mask(robot: dict[str, Any] | None, shape: tuple[int, int], px_per_mm: float):
    """Boolean mask (pixel centres inside) of a truth frame's robot silhouette.

    Parameters
    ----------
    robot : dict or None
        ``truth["frames"][i]["robot"]`` (``centerline_mm`` and ``half_width_mm``).
    shape : (int, int)
        Frame shape (rows, columns).
    px_per_mm : float
        Image scale, pixels per mm.
    """
    mask = np.zeros(shape, np.uint8)
    if not robot:
        return mask.astype(bool)
    for (x, y), h in zip(robot["centerline_mm"], robot["half_width_mm"]):
        cv2.circle(
            mask,
            (round(x * px_per_mm * 16), round(y * px_per_mm * 16)),
            round(h * px_per_mm * 16),
            1,
            -1,
            lineType=cv2.LINE_8,
            shift=4,
        )
    return mask.astype(bool)


def truth_in_box(
    frame_truth: dict[str, Any],
    box_mm: tuple[float, float, float, float] | None,
    *,
    px_per_mm: float,
    shape: tuple[int, int],
    supersample: int = 4,
) -> dict[str, float]:
    """True grain count, medium area and area fraction in a box of one truth frame.

    Parameters
    ----------
    frame_truth : dict
        ``truth["frames"][i]``.
    box_mm : (x0, y0, x1, y1) or None
        Box in mm (``None``: the whole frame, pixel edges included).
    px_per_mm : float
        Image scale, pixels per mm.
    shape : (int, int)
        Frame shape (rows, columns), pixels.
    supersample : int
        Sub-samples per pixel side for the areas.

    Returns
    -------
    dict
        ``n_grains`` (centres in the box), ``medium_area_mm2`` (box minus robot),
        ``grain_area_mm2`` and ``area_fraction``.
    """
    h, w = shape
    if box_mm is None:
        box_mm = (-0.5 / px_per_mm, -0.5 / px_per_mm, (w - 0.5) / px_per_mm, (h - 0.5) / px_per_mm)
    x0, y0, x1, y1 = box_mm
    discs = np.asarray(frame_truth["discs"], float).reshape(-1, 3)
    inside = (discs[:, 0] >= x0) & (discs[:, 0] < x1) & (discs[:, 1] >= y0) & (discs[:, 1] < y1)
    step = 1.0 / (px_per_mm * supersample)
    gx = np.arange(x0 + step / 2, x1, step)
    gy = np.arange(y0 + step / 2, y1, step)
    cover = np.zeros((gy.size, gx.size), bool)
    for x, y, r in discs:
        if x + r < x0 or x - r > x1 or y + r < y0 or y - r > y1:
            continue
        ix = slice(np.searchsorted(gx, x - r), np.searchsorted(gx, x + r))
        iy = slice(np.searchsorted(gy, y - r), np.searchsorted(gy, y + r))
        cover[iy, ix] |= (gx[None, ix] - x) ** 2 + (gy[iy, None] - y) ** 2 <= r * r
    medium = np.ones_like(cover)
    robot = frame_truth.get("robot")
    if robot:
        sub = np.zeros(cover.shape, np.uint8)
        for (x, y), hw in zip(robot["centerline_mm"], robot["half_width_mm"]):
            cv2.circle(
                sub,
                (round(((x - x0) / step - 0.5) * 16), round(((y - y0) / step - 0.5) * 16)),
                round(hw / step * 16),
                1,
                -1,
                lineType=cv2.LINE_8,
                shift=4,
            )
        medium = sub == 0
    cell = step * step
    medium_area = float(medium.sum()) * cell
    grain_area = float((cover & medium).sum()) * cell
    return {
        "n_grains": int(inside.sum()),
        "medium_area_mm2": medium_area,
        "grain_area_mm2": grain_area,
        "area_fraction": grain_area / medium_area if medium_area > 0 else float("nan"),
    }


def _striation_field(
    rng: np.random.Generator, h: int, w: int, depth: float, px_per_mm: float
) -> np.ndarray:
    """Multiplicative field of thin dark streaks along the sheet (+x), slightly tilted."""
    field = np.ones((h, w), np.float32)
    if depth <= 0:
        return field
    rows = np.arange(h, dtype=np.float32)[:, None]
    cols = np.arange(w, dtype=np.float32)[None, :]
    n = max(1, int(h / max(3.0, 0.6 * px_per_mm)))
    for _ in range(n):
        y = rng.uniform(0, h)
        slope = math.tan(math.radians(rng.uniform(-1.5, 1.5)))
        width = rng.uniform(0.4, 1.5)
        a = rng.uniform(0.2, 1.0) * depth
        along = 1.0 - 0.5 * (1.0 + np.sin(cols / w * rng.uniform(1, 6) + rng.uniform(0, 6)))
        along = 1.0 - 0.5 * along  # streaks fade in and out along their length
        field *= 1.0 - a * along * np.exp(-0.5 * ((rows - y - slope * cols) / width) ** 2)
    return field


def render_grains(
    *,
    n_frames: int = 20,
    fps: float = 100.0,
    px_per_mm: float = 10.0,
    width: int = 640,
    height: int = 320,
    phi: float = 0.6,
    diameter_range_mm: tuple[float, float] = (0.5, 2.0),
    section_min_fraction: float = 0.6,
    touch_fraction: float = 0.7,
    burrow: bool | dict[str, Any] = True,
    robot: bool | dict[str, Any] = True,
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
    """Render a laser-sheet recording of a settled polydisperse bed, burrow and robot.

    Parameters
    ----------
    n_frames : int
        Number of frames.
    fps : float
        Frame rate, frames per second.
    px_per_mm : float
        Image scale, pixels per mm.
    width, height : int
        Frame size, pixels.
    phi : float
        Area fraction of the settled bed (dimensionless, up to about 0.65).
    diameter_range_mm : (float, float)
        Smallest and largest sphere diameter, mm (uniformly distributed).
    section_min_fraction : float
        Smallest section radius as a fraction of the sphere radius (dimensionless).
    touch_fraction : float
        Share of placements tangent to a grain already placed (dimensionless): contacts.
    burrow : bool or dict
        ``False`` for none, ``True`` for the defaults, or a dict overriding ``depth``,
        ``recovery_time_s``, ``recovery_distance_mm``, ``half_width_mm``.
    robot : bool or dict
        ``False`` for none, ``True`` for the defaults, or a dict overriding ``head_x_mm``,
        ``head_y_mm``, ``speed_mm_s``, ``f_Hz``, ``amplitude_mm``, ``wavelength_mm``,
        ``length_mm`` and the half widths. The robot moves along +x.
    sheet_falloff : float
        Relative loss of sheet intensity across the frame along +x (dimensionless).
    striations : float
        Largest relative depth of the dark streaks (dimensionless, 0 = none).
    brightness_spread : float
        Grains' brightness is uniform in ``[1 - spread, 1]`` (dimensionless).
    fluid_level : float
        Fluorescence of the interstitial fluid relative to a grain (dimensionless).
    blur : float
        Gaussian blur sigma, pixels.
    noise : float
        Gaussian noise sigma, 8-bit grey levels.
    level : float
        Brightest grain's grey level, 8-bit grey levels.
    bit_depth : int
        Output bits per pixel (8 gives uint8, up to 16 gives uint16).
    seed : int
        Seed of the random generator (deterministic output).

    Returns
    -------
    SynthResult
        Frames and truth: ``kind="grains"``, the parameters, ``px_per_mm``, ``fps`` and per
        frame ``t_s``, ``discs`` (``[x_mm, y_mm, r_mm]`` of every visible grain), ``robot``
        (``centerline_mm`` head -> tail, ``half_width_mm``, ``head_mm``, ``heading_deg``) or
        ``None``, ``n_grains`` and ``area_fraction`` (whole frame, robot excluded).
    """
    if not 0 < phi < 0.8:
        raise ValueError(f"phi must be in (0, 0.8), got {phi}")
    rng = np.random.default_rng(seed)
    w_mm, h_mm = width / px_per_mm, height / px_per_mm
    burrow_p = _merge(_BURROW_DEFAULTS, burrow)
    robot_p = _merge(_ROBOT_DEFAULTS, robot)
    if robot_p is not None:
        if robot_p["head_x_mm"] is None:
            robot_p["head_x_mm"] = 0.7 * w_mm
        if robot_p["head_y_mm"] is None:
            robot_p["head_y_mm"] = 0.5 * h_mm
    margin = 0.5 * diameter_range_mm[1]
    discs = _pack_discs(
        rng,
        -margin,
        -margin,
        w_mm + margin,
        h_mm + margin,
        phi,
        diameter_range_mm,
        section_min_fraction,
        touch_fraction,
    )
    # keep discs that touch the frame
    half_px = 0.5 / px_per_mm
    keep = (
        (discs[:, 0] + discs[:, 2] > -half_px)
        & (discs[:, 0] - discs[:, 2] < w_mm - half_px)
        & (discs[:, 1] + discs[:, 2] > -half_px)
        & (discs[:, 1] - discs[:, 2] < h_mm - half_px)
    )
    discs = discs[keep]
    n = len(discs)
    u_keep = rng.random(n)
    brightness = 1.0 - brightness_spread * rng.random(n)
    texture_phase = rng.uniform(0, 2 * np.pi, (n, 2))
    illum = _illumination(rng, height, width, px_per_mm, sheet_falloff, striations)
    frames_truth, present_list = _frames_truth(
        discs, u_keep, robot_p, burrow_p, n_frames=n_frames, fps=fps
    )
    for ft in frames_truth:
        whole = truth_in_box(ft, None, px_per_mm=px_per_mm, shape=(height, width), supersample=2)
        ft["n_grains"] = len(ft["discs"])
        ft["area_fraction"] = whole["area_fraction"]

    params = {
        "n_frames": n_frames,
        "fps": fps,
        "px_per_mm": px_per_mm,
        "width": width,
        "height": height,
        "phi": phi,
        "diameter_range_mm": list(diameter_range_mm),
        "section_min_fraction": section_min_fraction,
        "touch_fraction": touch_fraction,
        "burrow": burrow_p,
        "robot": robot_p,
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
        "kind": "grains",
        "parameters": params,
        "px_per_mm": px_per_mm,
        "fps": fps,
        "frames": frames_truth,
    }

    def frames():
        frng = np.random.default_rng(seed + 1)
        for i in range(n_frames):
            yield _draw_frame(
                discs[present_list[i]],
                brightness[present_list[i]],
                texture_phase[present_list[i]],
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


def _illumination(
    rng: np.random.Generator,
    height: int,
    width: int,
    px_per_mm: float,
    sheet_falloff: float,
    striations: float,
) -> np.ndarray:
    """The sheet's intensity (float32, relative): fall-off along +x and across, streaks."""
    strat = _striation_field(rng, height, width, striations, px_per_mm)
    cols = np.arange(width, dtype=np.float32)[None, :]
    rows = np.arange(height, dtype=np.float32)[:, None]
    sheet = np.exp(np.log(max(1.0 - sheet_falloff, 1e-3)) * cols / max(width - 1, 1))
    sheet = sheet * (1.0 - 0.15 * ((rows - height / 2) / (height / 2)) ** 2)
    return (sheet * strat).astype(np.float32)


def _frames_truth(
    discs: np.ndarray,
    u_keep: np.ndarray,
    robot_p: dict[str, Any] | None,
    burrow_p: dict[str, Any] | None,
    *,
    n_frames: int,
    fps: float,
) -> tuple[list[dict[str, Any]], list[np.ndarray]]:
    """Per frame: the truth (discs present, the robot) and which discs are drawn. A disc is
    absent where the robot's body covers its centre region or, behind the head, where the
    burrow has not yet refilled (depth decaying over the recovery distance)."""
    n = len(discs)
    frames_truth: list[dict[str, Any]] = []
    present_list: list[np.ndarray] = []
    for i in range(n_frames):
        t = i / fps
        present = np.ones(n, bool)
        rob = None
        if robot_p is not None:
            pts, half = _robot_centerline(robot_p, t)
            dist = _robot_distance(discs[:, 0], discs[:, 1], pts, half)
            present &= dist > discs[:, 2]
            head = pts[0]
            rob = {
                "centerline_mm": np.round(pts, 4).tolist(),
                "half_width_mm": np.round(half, 4).tolist(),
                "head_mm": np.round(head, 4).tolist(),
                "heading_deg": 0.0,
            }
            if burrow_p is not None:
                present &= u_keep >= _burrow_depth(discs, head, robot_p, burrow_p)
        present_list.append(present)
        d = discs[present]
        frames_truth.append({"frame": i, "t_s": t, "discs": np.round(d, 5).tolist(), "robot": rob})
    return frames_truth, present_list


def _burrow_depth(
    discs: np.ndarray, head: np.ndarray, robot_p: dict[str, Any], burrow_p: dict[str, Any]
) -> np.ndarray:
    """Probability that each disc is missing from the burrow behind the head (0 ahead)."""
    speed = float(robot_p["speed_mm_s"])
    ell = speed * burrow_p["recovery_time_s"] if speed > 0 else burrow_p["recovery_distance_mm"]
    s_behind = head[0] - discs[:, 0]
    eta = discs[:, 1] - robot_p["head_y_mm"]
    dep = (
        burrow_p["depth"]
        * np.exp(-np.clip(s_behind, 0, None) / max(ell, 1e-9))
        * np.exp(-0.5 * (eta / burrow_p["half_width_mm"]) ** 2)
    )
    dep[s_behind < 0] = 0.0
    return dep


def _draw_frame(
    discs: np.ndarray,
    brightness: np.ndarray,
    phase: np.ndarray,
    robot: dict[str, Any] | None,
    illum: np.ndarray,
    *,
    px_per_mm: float,
    fluid_level: float,
    blur: float,
    noise: float,
    level: float,
    bit_depth: int,
    rng: np.random.Generator,
) -> np.ndarray:
    h, w = illum.shape
    grains = np.zeros((h, w), np.float32)
    for (x, y, r), b, (p1, p2) in zip(discs, brightness, phase):
        cx, cy, rp = x * px_per_mm, y * px_per_mm, r * px_per_mm
        c0, c1 = max(0, int(cx - rp - 1)), min(w, int(cx + rp + 2))
        r0, r1 = max(0, int(cy - rp - 1)), min(h, int(cy + rp + 2))
        if c0 >= c1 or r0 >= r1:
            continue
        xx = np.arange(c0, c1, dtype=np.float32)[None, :] - cx
        yy = np.arange(r0, r1, dtype=np.float32)[:, None] - cy
        dist = np.sqrt(xx * xx + yy * yy)
        cover = np.clip(rp - dist + 0.5, 0.0, 1.0)
        # faint internal texture (dye inhomogeneity)
        tex = 1.0 + 0.05 * np.sin(xx * 0.9 + p1) * np.sin(yy * 0.7 + p2)
        patch = grains[r0:r1, c0:c1]
        np.maximum(patch, cover * b * tex, out=patch)
    img = fluid_level + (1.0 - fluid_level) * grains
    if robot:
        rmask = robot_mask(robot, (h, w), px_per_mm).astype(np.float32)
        rmask = cv2.GaussianBlur(rmask, (0, 0), 0.7)
        img *= 1.0 - 0.95 * rmask
    img *= illum * level
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    return quantise(add_noise(img, noise, rng), bit_depth)
