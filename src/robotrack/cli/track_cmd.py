"""``robotrack track``: head→tail centerlines in every frame and the run's kinematics.

:func:`run_track` is the stage the batch runner calls; the click ``command`` wraps it.
The recording is streamed once (plus a small evenly spaced subsample for the background and
a dozen frames for the contact sheet); only per-frame rows are kept.

Outputs in ``DIR``: ``summary.csv`` (one row), ``frames.csv`` (one row per frame),
``centerlines.csv`` (one row per point of every frame with a centerline), ``run.json`` and
``figures/*.png``.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import click
import numpy as np
import pandas as pd

from ..backlit.kinematics import METRICS
from ..config import resolve_config
from ..errors import RobotrackError

__all__ = [
    "CENTERLINE_COLUMNS",
    "FRAME_COLUMNS",
    "SUMMARY_COLUMNS",
    "command",
    "run_track",
]

#: ``summary.csv``: calibration, the run metrics, their spreads over cycles, then run facts.
SUMMARY_COLUMNS = (
    ("n_frames", "n_tracked", "fps", "px_per_mm")
    + METRICS
    + tuple(f"{m}_err" for m in METRICS)
    + ("n_interpolated", "n_cycles", "advancing", "f_check", "head_rule")
)
FRAME_COLUMNS = (
    "frame",
    "t_s",
    "tracked",
    "flag",
    "head_x_mm",
    "head_y_mm",
    "tail_x_mm",
    "tail_y_mm",
    "com_x_mm",
    "com_y_mm",
    "length_mm",
    "tail_lateral_mm",
    "bend_rms_mm",
)
CENTERLINE_COLUMNS = ("frame", "t_s", "i", "x_mm", "y_mm")
#: Decimals of the centerline table's float columns (1 nm, 1 ns: far below a pixel and a
#: frame; a compiled fixed-point writer, ~10x faster than the shortest round-trip text).
CENTERLINE_DECIMALS = {"t_s": 9, "x_mm": 6, "y_mm": 6}

_IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp")


def _read_background(path: str | os.PathLike, shape: tuple[int, int]) -> np.ndarray:
    """A background image, or the per-pixel median of a background recording."""
    p = Path(path)
    if p.suffix.lower() in _IMAGE_EXT:
        import cv2

        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise RobotrackError("cannot read the background image", path=p)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        arr = img.astype(np.float32)
    else:
        from ..readers import open_recording

        with open_recording(p, fps=1.0) as rec:
            n = len(rec)
            idx = np.unique(np.linspace(0, n - 1, min(n, 25)).round().astype(int))
            stack = np.stack([np.asarray(rec[int(i)], np.float32) for i in idx])
        arr = np.median(stack, axis=0)
    if arr.shape != tuple(shape):
        raise RobotrackError(
            f"background is {arr.shape[1]}x{arr.shape[0]} px but the recording's frames are "
            f"{shape[1]}x{shape[0]} px",
            path=p,
        )
    if not np.all(np.isfinite(arr)) or float(arr.max()) <= 0:
        raise RobotrackError("background image is empty or invalid", path=p)
    return arr


def _parse_px(px_per_mm: Any) -> float | str | None:
    if px_per_mm is None:
        return None
    if isinstance(px_per_mm, str):
        if px_per_mm.strip().lower() == "auto":
            return "auto"
        try:
            px_per_mm = float(px_per_mm)
        except ValueError:
            raise RobotrackError(
                f"--px-per-mm must be a positive number or 'auto', got {px_per_mm!r}"
            ) from None
    value = float(px_per_mm)
    if not (value > 0 and np.isfinite(value)):
        raise RobotrackError(f"px_per_mm must be positive, got {px_per_mm!r}")
    return value


def run_track(
    recording: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    px_per_mm: float | str | None = None,
    fps: float | None = None,
    config: str | os.PathLike | dict | None = None,
    background: str | os.PathLike | None = None,
    figures: bool = True,
    **options: Any,
) -> dict[str, Any]:
    """Track a back-lit recording and write its tables, figures and sidecar.

    Parameters
    ----------
    recording : path
        Any format :func:`robotrack.readers.open_recording` reads.
    out_dir : path
        Output folder (created).
    px_per_mm : float or "auto", optional
        Image scale, pixels per mm. ``None``: the config's ``[camera] px_per_mm``;
        ``"auto"``: from the robot's length (config ``[robot] length_mm``) and the tracked
        centerline length.
    fps : float, optional
        Frame rate, frames per second. ``None``: the config's ``[camera] fps``, else the
        file's metadata.
    config : path, dict or None
        Configuration file, an already loaded configuration, or the default.
    background : path, optional
        Background image (.png/.tif/...) or a recording of the bare back-light (its
        per-pixel median is used).
    figures : bool
        Write ``figures/*.png``.
    **options
        ``f_nominal`` (Hz), ``n_points``, ``head`` ("auto", "left", "right", "up",
        "down"), ``max_interpolated_frames``, ``roi_margin_mm``, ``n_background``,
        ``workers`` (parallel streams, default 1), ``executor`` ("auto", "process" or "thread",
        see :func:`robotrack.backlit.tracking.track`), ``allow_border``.

    Returns
    -------
    dict
        The ``summary.csv`` row.

    Raises
    ------
    RobotrackError
        Missing calibration, unreadable input, or no robot in any frame (the tables are
        still written, every frame flagged).
    """
    from .. import report
    from ..backlit import tracking as _tr

    allowed = {"f_nominal", "n_points", "head", "max_interpolated_frames", "roi_margin_mm",
               "n_background", "workers", "allow_border", "executor"}  # fmt: skip
    unknown = set(options) - allowed
    if unknown:
        raise RobotrackError(f"unknown track option(s): {', '.join(sorted(unknown))}")
    cfg = resolve_config(config)
    tcfg, cam = cfg["tracking"], cfg["camera"]
    n_points = int(options.get("n_points") or tcfg["n_points"])
    max_interp = options.get("max_interpolated_frames")
    max_interp = int(tcfg["max_interpolated_frames"] if max_interp is None else max_interp)
    roi_margin = float(options.get("roi_margin_mm") or tcfg["roi_margin_mm"])
    head = options.get("head") or "auto"
    if head not in _tr.HEAD_HINTS:
        raise RobotrackError(f"head must be one of {', '.join(_tr.HEAD_HINTS)}, got {head!r}")
    if n_points < 5:
        raise RobotrackError(f"n_points must be >= 5, got {n_points}")
    f_nominal = options.get("f_nominal")
    px = _parse_px(px_per_mm)
    if px is None:
        px = _parse_px(cam.get("px_per_mm"))
    if fps is not None and not (float(fps) > 0):
        raise RobotrackError(f"fps must be positive, got {fps}")
    out = Path(out_dir)
    path = Path(recording)
    # the input's checksum (run.json) is computed in a thread while the frames are tracked:
    # hashing releases the GIL and mostly uses a core that the serial parts leave idle
    with ThreadPoolExecutor(max_workers=1) as hasher:
        digest = hasher.submit(report.checksum, path)
        try:
            row, n_tracked, n_frames, res, out = _run_track(
                path, out, digest, px=px, fps=fps, cfg=cfg, background=background,
                figures=figures, n_points=n_points, max_interp=max_interp,
                roi_margin=roi_margin, head=head, f_nominal=f_nominal, options=options,
            )  # fmt: skip
        finally:
            digest.cancel()
    if n_tracked == 0:
        raise RobotrackError(
            f"no robot was tracked in any of the {n_frames} frames "
            f"(flags: {', '.join(sorted(set(res.flags)))}; see {out / 'frames.csv'})",
            path=path,
        )
    return row


def _run_track(path, out, digest, *, px, fps, cfg, background, figures, n_points, max_interp,
               roi_margin, head, f_nominal, options):  # fmt: skip
    from .. import report
    from ..backlit import tracking as _tr
    from ..backlit.kinematics import frame_table, run_kinematics
    from ..readers import open_recording

    robot, cam = cfg["robot"], cfg["camera"]
    with open_recording(path) as rec:
        rate = fps if fps is not None else cam.get("fps")
        rate = rate if rate is not None else rec.fps
        missing = []
        if px is None:
            missing.append(
                "the image scale (pass --px-per-mm K or --px-per-mm auto, or set "
                "[camera] px_per_mm in the config)"
            )
        if rate is None:
            missing.append("the frame rate (the file has none: pass --fps F or set [camera] fps)")
        if missing:
            raise RobotrackError("missing calibration: " + "; ".join(missing), path=path)
        rate = float(rate)
        n_frames = len(rec)
        shape = tuple(rec.frame_shape)
        bgd = _read_background(background, shape) if background is not None else None
        if px == "auto":
            try:
                px_track = _tr.estimate_scale(rec, length_mm=float(robot["length_mm"]),
                                              background=bgd)  # fmt: skip
            except ValueError:
                raise RobotrackError(
                    "--px-per-mm auto: the robot was not found in the sampled frames", path=path
                ) from None
        else:
            px_track = float(px)
        try:
            res = _tr.track(
                rec, px_per_mm=px_track, body_diameter_mm=float(robot["body_diameter_mm"]),
                length_mm=float(robot["length_mm"]),
                head_diameter_mm=max(float(robot["magnet_diameter_mm"]),
                                     float(robot["neck_diameter_mm"])),
                n_points=n_points, max_interpolated_frames=max_interp,
                roi_margin_mm=roi_margin, background=bgd, head=head,
                n_background=int(options.get("n_background") or 41),
                workers=int(options.get("workers") or 1),
                allow_border=bool(options.get("allow_border", False)),
                executor=str(options.get("executor") or "auto"),
            )  # fmt: skip
        except ValueError as exc:
            raise RobotrackError(str(exc), path=path) from None
        scale = px_track
        if px == "auto" and np.isfinite(res.info["median_length_px"]):
            scale = float(res.info["median_length_px"]) / float(robot["length_mm"])
        t_s = np.arange(n_frames) / rate
        pts_mm = res.points_px / scale
        summ, per_frame = run_kinematics(pts_mm, t_s, fps=rate, f_nominal=f_nominal)
        frames_df = frame_table(pts_mm, t_s, res.tracked, res.flags, per_frame)
        n_tracked = int(res.tracked.sum())
        row = {
            "n_frames": n_frames,
            "n_tracked": n_tracked,
            "fps": rate,
            "px_per_mm": scale,
            **{k: summ[k] for k in SUMMARY_COLUMNS if k in summ},
            "n_interpolated": int(res.info["n_interpolated"]),
            "head_rule": res.info["head_rule"],
        }
        out.mkdir(parents=True, exist_ok=True)
        report.write_csv(pd.DataFrame([row]), out / "summary.csv", columns=SUMMARY_COLUMNS)
        report.write_csv(frames_df, out / "frames.csv", columns=FRAME_COLUMNS)
        report.write_csv(_centerline_table(pts_mm, t_s), out / "centerlines.csv",
                         columns=CENTERLINE_COLUMNS, decimals=CENTERLINE_DECIMALS)  # fmt: skip
        params = {
            "px_per_mm": scale,
            "px_per_mm_source": "auto" if px == "auto" else "given",
            "fps": rate,
            "n_points": n_points,
            "max_interpolated_frames": max_interp,
            "roi_margin_mm": roi_margin,
            "head": head,
            "f_nominal": f_nominal,
            "workers": int(options.get("workers") or 1),
            "executor": str(options.get("executor") or "auto"),
            "allow_border": bool(options.get("allow_border", False)),
            "background": None if background is None else os.fspath(background),
            "robot": dict(robot),
            "tracking_info": res.info,
            "flag_counts": frames_df["flag"].value_counts().to_dict(),
        }
        inputs = [path] + ([Path(background)] if background is not None else [])
        report.write_sidecar(out / "run.json", command="track", parameters=params,
                             inputs=inputs, results=row,
                             checksums={os.fspath(path): digest.result()})  # fmt: skip
        if figures:
            _figures(rec, res, pts_mm, t_s, per_frame, summ, scale, out / "figures")
    return row, n_tracked, n_frames, res, out


def _available_cores() -> int:
    """Cores this process may run on (a cluster job's allocation, not the node's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _centerline_table(pts_mm: np.ndarray, t_s: np.ndarray) -> pd.DataFrame:
    ok = np.flatnonzero(np.isfinite(pts_mm).all(axis=(1, 2)))
    n = pts_mm.shape[1]
    return pd.DataFrame(
        {
            "frame": np.repeat(ok, n),
            "t_s": np.repeat(t_s[ok], n),
            "i": np.tile(np.arange(n), ok.size),
            "x_mm": pts_mm[ok, :, 0].ravel(),
            "y_mm": pts_mm[ok, :, 1].ravel(),
        }
    )


def _figures(rec, res, pts_mm, t_s, per_frame, summ, scale, folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import track as tp

    folder.mkdir(parents=True, exist_ok=True)

    def save(fig, name):
        fig.savefig(folder / name, dpi=110)
        plt.close(fig)

    ax = tp.plot_shapes(pts_mm, t_s)
    save(ax.figure, "shapes.png")
    ax = tp.plot_cycle_shapes(pts_mm, t_s, f_hz=summ["f_Hz"], heading_deg=summ["heading_deg"])
    save(ax.figure, "cycle_shapes.png")
    ax = tp.plot_curtain(pts_mm, t_s, heading_deg=summ["heading_deg"],
                         v_phi_mm_s=summ["v_phi_mm_s"], U_r_mm_s=summ["U_r_mm_s"])  # fmt: skip
    save(ax.figure, "curtain.png")
    ax = tp.plot_tail_lateral(t_s, per_frame["tail_lateral_mm"], A_r_mm=summ["A_r_mm"],
                              f_hz=summ["f_Hz"])  # fmt: skip
    save(ax.figure, "tail_lateral.png")
    # contact sheet: 12 evenly spaced frames, cropped around the robot
    n = len(t_s)
    idx = np.unique(np.linspace(0, n - 1, min(12, n)).round().astype(int))
    valid = np.isfinite(res.points_px).all(axis=(1, 2))
    h, w = rec.frame_shape
    if valid.any():
        allp = res.points_px[valid].reshape(-1, 2)
        pad = 0.15 * max(np.ptp(allp[:, 0]), np.ptp(allp[:, 1]), 20.0)
        size_w = int(min(w, np.ptp(allp[:, 0]) + 2 * pad))
        size_h = int(min(h, np.ptp(allp[:, 1]) + 2 * pad))
        # each tile follows the robot, so it only needs the robot's own extent
        ext = max(float(np.nanmax(res.length_px)) if np.isfinite(res.length_px).any() else 0, 1)
        size_w = int(min(w, max(min(size_w, ext + 2 * pad), 16)))
        size_h = int(min(h, max(min(size_h, ext + 2 * pad), 16)))
    else:
        size_w, size_h = w, h
    tiles, cls, labels = [], [], []
    for i in idx:
        frame = np.asarray(rec[int(i)])
        if valid[i]:
            cx, cy = np.mean(res.points_px[i], axis=0)
        else:
            cx, cy = (w - 1) / 2, (h - 1) / 2
        c0 = int(np.clip(round(cx - size_w / 2), 0, max(w - size_w, 0)))
        r0 = int(np.clip(round(cy - size_h / 2), 0, max(h - size_h, 0)))
        tile = np.zeros((size_h, size_w), np.float32)
        crop = frame[r0 : r0 + size_h, c0 : c0 + size_w]
        tile[: crop.shape[0], : crop.shape[1]] = crop
        tiles.append(tile)
        cls.append(res.points_px[i] - [c0, r0] if valid[i] else None)
        labels.append(f"#{i} {res.flags[i]}")
    ax = tp.plot_contact_sheet(tiles, cls, labels)
    save(ax.figure, "contact_sheet.png")


@click.command(
    "track",
    help="Track the robot in a back-lit recording: centerlines and kinematics "
    "(f, A_r, A_b, v_phi, U_r).",
)
@click.argument("recording", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(path_type=Path),
              help="Output folder.")  # fmt: skip
@click.option("--px-per-mm", "px_per_mm", default=None,
              help="Image scale in pixels per mm, or 'auto' (from the robot's length).")  # fmt: skip
@click.option("--fps", type=float, default=None, help="Frame rate (frames/s).")
@click.option("--config", type=click.Path(path_type=Path), default=None,
              help="Configuration TOML file.")  # fmt: skip
@click.option("--background", type=click.Path(path_type=Path), default=None,
              help="Background image or a recording of the bare back-light.")  # fmt: skip
@click.option("--no-figures", is_flag=True, help="Do not write figures/.")
@click.option("--f-nominal", type=float, default=None, help="Nominal drive frequency (Hz).")
@click.option("--n-points", type=int, default=None, help="Centerline points (default 50).")
@click.option("--head", type=click.Choice(["auto", "left", "right", "up", "down"]),
              default="auto", show_default=True,
              help="Head end: auto = the wider, darker end (magnet) when the ends clearly "
              "differ, else the end leading the motion; or the end nearer that side of the "
              "image.")  # fmt: skip
@click.option("--max-interpolated-frames", type=int, default=None,
              help="Longest gap of failed frames filled by interpolation.")  # fmt: skip
@click.option("--workers", type=int, default=0, show_default=True,
              help="Parallel streams tracking chunks of the recording "
              "(0 = one per available core, at most 4; 1 = a single streaming pass).")  # fmt: skip
@click.option("--executor", type=click.Choice(["auto", "process", "thread"]), default="auto",
              show_default=True,
              help="The parallel streams are worker processes (which import the tracker "
              "first, ~0.7 s of a core) or threads of this process (nothing to start; the "
              "GIL limits them); auto = processes from 2500 frames per stream.")  # fmt: skip
@click.option("--allow-border", is_flag=True,
              help="Measure frames whose silhouette touches the frame's edge (still flagged "
              "touches_border); by default they are failures.")  # fmt: skip
def command(recording, out_dir, px_per_mm, fps, config, background, no_figures, f_nominal,
            n_points, head, max_interpolated_frames, workers, executor,
            allow_border) -> None:  # fmt: skip
    if workers <= 0:
        workers = max(1, min(_available_cores(), 4))
    row = run_track(
        recording, out_dir, px_per_mm=px_per_mm, fps=fps, config=config, background=background,
        figures=not no_figures, f_nominal=f_nominal, n_points=n_points, head=head,
        max_interpolated_frames=max_interpolated_frames, workers=workers,
        allow_border=allow_border, executor=executor,
    )  # fmt: skip
    keys = ("n_tracked", "f_Hz", "A_r_mm", "A_b_mm", "v_phi_mm_s", "U_r_mm_s", "length_mm")
    click.echo(f"tracked {row['n_tracked']}/{row['n_frames']} frames -> {out_dir}")
    click.echo("  " + "  ".join(f"{k}={row[k]:.4g}" for k in keys[1:]))
