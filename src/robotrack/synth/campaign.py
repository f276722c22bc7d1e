"""The sample campaign: a small set of rendered recordings with a manifest, as a lab would have.

:func:`campaign_plan` lists the runs (pure); :func:`render_campaign` renders and writes them.

Back-lit runs (480 x 240 px at 6 px/mm): f = 3, 6, 12 Hz in water (h_b = 0) and in a
1-cm bed (h_b = 1), two trials at 6 Hz in each, and a below-onset run at 1 Hz that
oscillates without advancing; B_o = 4 mT throughout. Strokes follow the paper's trends:
the tail amplitude falls with f (6 -> 3 mm in water, lower in the bed), the phase velocity
is nearly independent of f (about 120-250 mm/s), the rigid share of the stroke grows towards
low f (at most 0.3, see the README caveat on λ). The speed of each run is the force-balance model's
(:func:`robotrack.model.model_speed`) for the run's *truth* A_r and v_phi, with phi = 0 in
water and phi = 0.53 in the bed (the paper's fitted value), so that fitting the campaign
gives back phi ≈ 0.53. Trials differ by seed and by a few per cent in amplitude.

Laser-sheet clips (f = 6 Hz, h_b = 1): the robot's plane (plane_mm = 0, robot and burrow in
the sheet) and 5 mm above (plane_mm = 5, no robot), and a settled-bed reference recording
named in the ``reference`` column. The renderer draws a burrow only behind a robot in the
sheet, so the upper plane is a uniformly, slightly loosened bed (phi = 0.56, phi/phi_o ≈
0.93: less fluidised than the robot's own plane). The ``roi_mm`` box lies just behind the
robot's head.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["MANIFEST_COLUMNS", "campaign_plan", "render_campaign"]

#: Columns of ``manifest.csv`` (in this order).
MANIFEST_COLUMNS = [
    "path",
    "kind",
    "h_b_cm",
    "f_Hz",
    "B_mT",
    "trial",
    "plane_mm",
    "fps",
    "px_per_mm",
    "roi_mm",
    "reference",
]

_WIDTH, _HEIGHT, _PX_PER_MM = 480, 240, 6.0
_LASER_WIDTH, _LASER_HEIGHT, _LASER_PX_PER_MM = 600, 300, 12.0
_PHI_BED = {0: 0.0, 1: 0.53}  # the paper's fitted volume fraction per bed depth
_B_MT = 4.0
_MAX_TRAVEL_MM = 36.0  # keep the run in the 80 x 40 mm field of view
#: (h_b_cm, f_Hz) -> tail amplitude A_r (mm), phase velocity (mm/s), rigid share
_STROKES = {
    (0, 1.0): (6.0, 120.0, 0.3),  # a larger rigid share makes the axial phase ill-conditioned
    (0, 3.0): (5.5, 170.0, 0.3),
    (0, 6.0): (4.5, 200.0, 0.1),
    (0, 12.0): (3.0, 250.0, 0.0),
    (1, 3.0): (4.5, 160.0, 0.3),
    (1, 6.0): (3.6, 185.0, 0.1),
    (1, 12.0): (2.6, 225.0, 0.0),
}
#: B sweep at f = 5 Hz in water (the paper's Fig. 3a, c, e): B (mT) -> A_r (mm); v_phi 180
#: mm/s, rigid share 0.2. The onset lies between 1 and 2 mT (A_r 2.3 -> 2.7 mm), so the
#: onset estimate A_on = 2.5 mm gives back mu_k ~ 0.005 as in the paper.
_B_SWEEP_F_HZ = 5.0
_B_SWEEP = {0.5: 1.6, 1.0: 2.3, 2.0: 2.7, 4.0: 4.8}


def _backlit_runs() -> list[dict[str, Any]]:
    """(h_b, f, trial, heading, fps, file extension, bead texture) of the back-lit runs."""
    rows = [
        # h_b, f, trial, heading_deg, fps, ext
        (0, 1.0, 1, 60.0, 50.0, ".avi"),
        (0, 3.0, 1, 0.0, 50.0, ".avi"),
        (0, 6.0, 1, 180.0, 100.0, ".avi"),
        (0, 6.0, 2, 8.0, 100.0, ".mp4"),
        (0, 12.0, 1, -4.0, 100.0, ".cine"),
        (1, 3.0, 1, 200.0, 50.0, ".avi"),
        (1, 6.0, 1, 25.0, 100.0, ".avi"),
        (1, 6.0, 2, -150.0, 100.0, ".mp4"),
        (1, 12.0, 1, 175.0, 100.0, ".avi"),
    ]
    runs = [
        {"h_b_cm": h, "f_Hz": f, "B_mT": _B_MT, "trial": t, "heading_deg": hd, "fps": fps,
         "ext": ext, "stroke": _STROKES[(h, f)]}
        for h, f, t, hd, fps, ext in rows
    ]  # fmt: skip
    for j, (b_mt, amp) in enumerate(_B_SWEEP.items()):
        runs.append(
            {"h_b_cm": 0, "f_Hz": _B_SWEEP_F_HZ, "B_mT": b_mt, "trial": 1,
             "heading_deg": -30.0 + 70.0 * j, "fps": 50.0, "ext": ".avi",
             "stroke": (amp, 180.0, 0.2)}
        )  # fmt: skip
    return runs


def _name(
    h_b: float, f: float, trial: int, ext: str, *, plane: float | None = None, b_mt: float = _B_MT
) -> str:
    fz = f"{f:g}".replace(".", "p")
    bz = f"{b_mt:g}".replace(".", "p")
    base = f"hb{h_b:g}cm_f{fz}Hz_B{bz}mT_t{trial}"
    if plane is not None:
        base = f"laser_{base}_z{plane:g}mm"
    return base + ext


def campaign_plan(*, seed: int = 0, config: dict | None = None) -> list[dict[str, Any]]:
    """The runs of the sample campaign with their render options and manifest entries.

    Parameters
    ----------
    seed : int
        Base seed; run ``i`` uses ``seed * 1000 + i``.
    config : dict, optional
        Loaded configuration (default :func:`robotrack.load_config`).

    Returns
    -------
    list of dict
        Each with ``name`` (file name), ``kind`` ("backlit" | "laser" | "reference"),
        ``render`` (keyword options for the renderer) and ``manifest`` (the manifest row
        without ``path``/``reference``; ``None`` for the reference clip).
    """
    from ..config import load_config
    from ..model import model_speed
    from .robot import render_robot

    cfg = load_config() if config is None else config
    plan: list[dict[str, Any]] = []
    for i, run in enumerate(_backlit_runs()):
        h_b, f = run["h_b_cm"], run["f_Hz"]
        run_seed = seed * 1000 + i
        amp, v_phi, rigid = run["stroke"]
        jitter = np.random.default_rng([run_seed, 17]).uniform(-0.04, 0.04, 2)
        amp *= 1.0 + jitter[0] * (run["trial"] > 1)
        v_phi *= 1.0 + jitter[1] * (run["trial"] > 1)
        options = {
            "px_per_mm": _PX_PER_MM,
            "width": _WIDTH,
            "height": _HEIGHT,
            "f_hz": f,
            "amplitude_mm": round(float(amp), 4),
            "wavelength_mm": round(float(v_phi) / f, 4),
            "heading_deg": run["heading_deg"],
            "rigid_fraction": rigid,
            "bead_texture": 0.0 if h_b == 0 else 0.03,
            "noise": 2.0 if h_b == 0 else 3.0,
            "fps": run["fps"],
            "seed": run_seed,
        }
        # the truth strokes do not depend on the speed: measure them, then ask the model
        probe = render_robot(n_frames=int(round(3 * run["fps"] / f)), speed_mm_s=0.0, **options)
        m = probe.truth["metrics"]
        v_true = m["v_phi_mm_s"] if m["v_phi_mm_s"] is not None else math.inf
        speed = float(model_speed(f, m["A_r_mm"], v_true, phi=_PHI_BED[h_b], config=cfg))  # mm/s
        speed = round(speed, 4) if speed >= cfg["model"]["onset_speed_mm_s"] else 0.0
        n_cyc = 4 if speed == 0 else int(np.clip(math.floor(_MAX_TRAVEL_MM * f / speed), 3, 8))
        if f <= 1.0:
            n_cyc = 3
        n_frames = int(round(n_cyc * run["fps"] / f))
        options.update(speed_mm_s=speed, n_frames=n_frames)
        plan.append(
            {
                "name": _name(h_b, f, run["trial"], run["ext"], b_mt=run["B_mT"]),
                "kind": "backlit",
                "render": options,
                "manifest": {
                    "kind": "backlit",
                    "h_b_cm": h_b,
                    "f_Hz": f,
                    "B_mT": run["B_mT"],
                    "trial": run["trial"],
                    "plane_mm": 0,
                    "fps": run["fps"],
                    "px_per_mm": _PX_PER_MM,
                    "roi_mm": "",
                },
            }
        )

    # laser-sheet clips at f = 6 Hz in the 1-cm bed
    f, h_b = 6.0, 1
    amp, v_phi, _ = _STROKES[(h_b, f)]
    speed = float(model_speed(f, amp, v_phi, phi=_PHI_BED[h_b], config=cfg))
    w_mm, h_mm = _LASER_WIDTH / _LASER_PX_PER_MM, _LASER_HEIGHT / _LASER_PX_PER_MM
    head_x, head_y = 0.75 * w_mm, 0.5 * h_mm
    roi = f"{head_x - 14:g} {head_y - 5:g} {head_x - 4:g} {head_y + 5:g}"
    common = {
        "px_per_mm": _LASER_PX_PER_MM,
        "width": _LASER_WIDTH,
        "height": _LASER_HEIGHT,
        "fps": 100.0,
        "phi": cfg["grains"]["reference_phi"],
    }
    robot = {
        "head_x_mm": head_x,
        "head_y_mm": head_y,
        "speed_mm_s": round(speed, 4),
        "f_Hz": f,
        "amplitude_mm": amp,
        "wavelength_mm": round(float(v_phi) / f, 4),
    }
    plan.append(
        {
            "name": "laser_settled_reference.avi",
            "kind": "reference",
            "render": {**common, "n_frames": 10, "robot": False, "burrow": False,
                       "seed": seed * 1000 + 100},
            "manifest": None,
        }
    )  # fmt: skip
    # plane 0: the robot and its burrow in the sheet; plane 5 mm above: no robot, a bed
    # loosened everywhere by the strokes below it (the renderer draws a burrow only behind a
    # robot in the sheet)
    for j, (plane, extra) in enumerate(
        [
            (0.0, {"robot": robot, "burrow": {"depth": 0.6}}),
            (5.0, {"robot": False, "burrow": False, "phi": 0.56}),
        ]
    ):
        plan.append(
            {
                "name": _name(h_b, f, 1, ".avi", plane=plane),
                "kind": "laser",
                "render": {**common, "n_frames": 50, **extra, "seed": seed * 1000 + 101 + j},
                "manifest": {
                    "kind": "laser",
                    "h_b_cm": h_b,
                    "f_Hz": f,
                    "B_mT": _B_MT,
                    "trial": 1,
                    "plane_mm": plane,
                    "fps": common["fps"],
                    "px_per_mm": _LASER_PX_PER_MM,
                    "roi_mm": roi,
                },
            }
        )
    return plan


def render_campaign(
    out_dir: str | os.PathLike, *, seed: int = 0, laser: bool = True, config: dict | None = None
) -> pd.DataFrame:
    """Render the sample campaign into ``out_dir`` with ``manifest.csv`` and truth files.

    Parameters
    ----------
    out_dir : path
        Folder to write (created; existing recordings of the same names are replaced).
    seed : int
        Base seed (deterministic output).
    laser : bool
        Also render the laser-sheet clips and their settled reference.
    config : dict, optional
        Loaded configuration.

    Returns
    -------
    pandas.DataFrame
        The manifest (columns :data:`MANIFEST_COLUMNS`, paths relative to ``out_dir``);
        ``attrs["path"]`` is the written ``manifest.csv``.
    """
    from ..report import write_csv
    from . import write_synth
    from .robot import render_robot

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan = campaign_plan(seed=seed, config=config)
    rows = []
    reference = ""
    for run in plan:
        if run["kind"] == "backlit":
            result = render_robot(config=config, **run["render"])
        elif not laser:
            continue
        else:
            from . import render_grains

            result = render_grains(**run["render"])
        writer = {}
        if run["name"].endswith(".cine"):
            writer["exposure_s"] = result.truth["parameters"]["exposure_s"]
        write_synth(result, out / run["name"], **writer)
        if run["kind"] == "reference":
            reference = run["name"]
            continue
        row = {"path": run["name"], **run["manifest"]}
        row["reference"] = reference if run["kind"] == "laser" else ""
        rows.append(row)
    manifest = pd.DataFrame(rows, columns=MANIFEST_COLUMNS)
    path = out / "manifest.csv"
    write_csv(manifest, path, columns=MANIFEST_COLUMNS)
    manifest.attrs["path"] = os.fspath(path)
    return manifest
