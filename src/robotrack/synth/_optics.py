"""Image effects shared by the renderers: back-light, bead texture, flicker, noise, quantisation.

All intensities are in *8-bit grey levels* (0..255 as floats) until :func:`quantise` scales
them to the output bit depth, so ``noise=2.0`` means σ = 2 grey levels of an 8-bit image
whatever the output depth. Everything random takes an explicit
:class:`numpy.random.Generator`; nothing here touches global state.

Pixel convention (shared with the tracker): pixel (row r, column c) has its centre at
``(x, y) = (c, r)`` in pixel units; mm coordinates are pixel coordinates / ``px_per_mm``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "FULL_SCALE_8BIT",
    "add_noise",
    "backlight",
    "bead_texture",
    "draw_bead",
    "edge_coverage",
    "exposure_offsets",
    "flicker_gains",
    "quantise",
]

#: Full scale of the 8-bit grey-level units used for intensities before quantisation.
FULL_SCALE_8BIT = 255.0


def backlight(
    height: int,
    width: int,
    *,
    level: float = 200.0,
    vignetting: float = 0.3,
    gradient: float = 0.1,
    gradient_angle_deg: float = 20.0,
) -> np.ndarray:
    """A smooth LED back-light with radial vignetting and a linear gradient.

    Parameters
    ----------
    height, width : int
        Frame size, pixels.
    level : float
        Brightness at the frame centre, 8-bit grey levels.
    vignetting : float
        Relative fall-off at the frame corners (0 = flat, 0.3 = corners 30 % darker),
        dimensionless; the profile is ``1 - vignetting * (r / r_corner)**2``.
    gradient : float
        Relative brightness change across the frame along ``gradient_angle_deg``
        (0.1 = one side 5 % brighter, the other 5 % darker), dimensionless.
    gradient_angle_deg : float
        Direction of increasing brightness, degrees from the +x (column) axis.

    Returns
    -------
    numpy.ndarray
        ``(height, width)`` float32 brightness, 8-bit grey levels.
    """
    rows = np.arange(height, dtype=np.float64)[:, None]
    cols = np.arange(width, dtype=np.float64)[None, :]
    yc, xc = (height - 1) / 2.0, (width - 1) / 2.0
    r2 = ((cols - xc) ** 2 + (rows - yc) ** 2) / max(xc**2 + yc**2, 1.0)
    a = np.deg2rad(gradient_angle_deg)
    extent = max(abs(np.cos(a)) * width + abs(np.sin(a)) * height, 1.0)
    ramp = ((cols - xc) * np.cos(a) + (rows - yc) * np.sin(a)) / extent
    light = level * (1.0 - vignetting * r2) * (1.0 + gradient * ramp)
    return np.clip(light, 0.0, None).astype(np.float32)


def _ring_profile(dist: np.ndarray, radius: float, width: float) -> np.ndarray:
    """Refraction ring of an index-matched bead: a Gaussian band at the bead's rim."""
    return np.exp(-0.5 * ((dist - radius) / width) ** 2)


def bead_texture(
    height: int,
    width: int,
    *,
    px_per_mm: float,
    amplitude: float,
    rng: np.random.Generator,
    area_fraction: float = 0.6,
    d_min_mm: float = 0.5,
    d_max_mm: float = 2.0,
    exclude: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A static multiplicative texture of faint index-matched bead rims.

    Bead diameters are uniform in ``[d_min_mm, d_max_mm]``; centres are random (overlaps
    allowed: the beads are seen through the whole bed thickness). Each bead shows as a faint
    ring (mostly darker, some brighter) at its rim.

    Parameters
    ----------
    height, width : int
        Frame size, pixels.
    px_per_mm : float
        Image scale, pixels per mm.
    amplitude : float
        Relative contrast of a ring (0.02 = 2 % of the back-light), dimensionless;
        0 gives a flat texture.
    rng : numpy.random.Generator
        Source of randomness.
    area_fraction : float
        Projected area fraction of the beads, dimensionless.
    d_min_mm, d_max_mm : float
        Bead diameter range, mm.
    exclude : numpy.ndarray of bool, optional
        ``(n,)`` mask over the drawn beads (see Returns) of beads to leave out of the
        static texture (they are drawn per frame by the caller, e.g. jostled ones).

    Returns
    -------
    texture : numpy.ndarray
        ``(height, width)`` float32 factor around 1.
    beads : numpy.ndarray
        ``(n, 4)`` float64: centre x, centre y, radius (pixels) and signed contrast of
        every bead, so a caller can redraw some of them displaced.
    """
    tex = np.zeros((height, width), np.float32)
    area_px = height * width
    mean_r = 0.25 * (d_min_mm + d_max_mm) * px_per_mm
    mean_area = np.pi * (mean_r**2 + (0.5 * (d_max_mm - d_min_mm) * px_per_mm) ** 2 / 12.0)
    n = int(round(area_fraction * area_px / max(mean_area, 1e-9))) if amplitude > 0 else 0
    xs = rng.uniform(-2.0, width + 1.0, n)
    ys = rng.uniform(-2.0, height + 1.0, n)
    rs = 0.5 * rng.uniform(d_min_mm, d_max_mm, n) * px_per_mm
    cs = np.where(rng.random(n) < 0.75, -1.0, 1.0) * rng.uniform(0.5, 1.0, n)
    beads = np.column_stack([xs, ys, rs, cs]) if n else np.zeros((0, 4))
    keep = np.ones(n, bool) if exclude is None else ~np.asarray(exclude, bool)
    for i in np.flatnonzero(keep):
        draw_bead(tex, beads[i], 0.0, 0.0)
    return (1.0 + amplitude * np.clip(tex, -1.5, 1.5)).astype(np.float32), beads


def draw_bead(
    canvas: np.ndarray, bead: np.ndarray, dx: float, dy: float, *, ring_px: float = 0.7
) -> None:
    """Add one bead's ring (contrast ``bead[3]``) to ``canvas`` in place, displaced by
    ``(dx, dy)`` pixels. ``canvas`` may be a window; ``bead`` coordinates are relative to it."""
    x, y, r, c = bead
    x += dx
    y += dy
    reach = r + 3.0 * ring_px
    h, w = canvas.shape
    r0, r1 = max(int(np.floor(y - reach)), 0), min(int(np.ceil(y + reach)) + 1, h)
    c0, c1 = max(int(np.floor(x - reach)), 0), min(int(np.ceil(x + reach)) + 1, w)
    if r0 >= r1 or c0 >= c1:
        return
    yy = np.arange(r0, r1)[:, None] - y
    xx = np.arange(c0, c1)[None, :] - x
    canvas[r0:r1, c0:c1] += c * _ring_profile(np.hypot(xx, yy), r, ring_px)


def edge_coverage(signed_dist_px: np.ndarray) -> np.ndarray:
    """Fraction of a unit pixel covered by a shape, from the signed distance of the pixel
    centre to the shape's edge (pixels, positive inside): ``clip(0.5 + d, 0, 1)``.

    Exact for an edge parallel to the pixel grid and symmetric about the edge for any
    orientation, so the 50 % level lies on the true edge (sub-pixel anti-aliasing).
    """
    return np.clip(0.5 + signed_dist_px, 0.0, 1.0)


def flicker_gains(n_frames: int, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """Per-frame global gain of the light source: ``1 + amplitude * N(0, 1)`` (clipped to
    stay positive), dimensionless, ``(n_frames,)``."""
    g = 1.0 + amplitude * rng.standard_normal(n_frames)
    return np.clip(g, 0.5, 1.5)


def exposure_offsets(exposure_s: float, n_sub: int) -> np.ndarray:
    """Times (s) of ``n_sub`` sub-frames spread evenly over an exposure centred on the frame
    time (midpoints of ``n_sub`` equal slices); ``[0.0]`` when ``n_sub == 1``."""
    if n_sub <= 1 or exposure_s <= 0:
        return np.zeros(1)
    return ((np.arange(n_sub) + 0.5) / n_sub - 0.5) * exposure_s


def add_noise(image: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian sensor noise of standard deviation ``sigma`` (8-bit grey levels), in place
    on a float array; returns it."""
    if sigma > 0:
        image += (sigma * rng.standard_normal(image.shape)).astype(image.dtype)
    return image


def quantise(image: np.ndarray, bit_depth: int) -> np.ndarray:
    """Scale 8-bit grey levels to ``bit_depth`` bits, round and clip.

    Returns uint8 for ``bit_depth <= 8`` and uint16 up to 16 bits (values in
    ``0 .. 2**bit_depth - 1``, i.e. the low bits, as cameras store 10/12-bit data).
    """
    if not 1 <= bit_depth <= 16:
        raise ValueError(f"bit_depth must be 1..16, got {bit_depth}")
    top = float(2**bit_depth - 1)
    scaled = np.rint(image * (top / FULL_SCALE_8BIT))
    np.clip(scaled, 0.0, top, out=scaled)
    return scaled.astype(np.uint8 if bit_depth <= 8 else np.uint16)
