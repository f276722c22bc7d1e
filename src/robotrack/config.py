"""Configuration: the paper's robot, medium and camera parameters, loaded and validated.

The default lives in ``robotrack/data/robotrack.toml`` (a copy is in ``configs/``). Its keys
and their types *are* the schema: a user file may set any subset of them; an unknown
section or key, a value of the wrong type, or an impossible value is a
:class:`~robotrack.errors.RobotrackError` naming the key.

The loaded configuration is a plain nested ``dict`` (``cfg["robot"]["body_diameter_mm"]``),
so it pickles to worker processes and serialises into run sidecars unchanged.
"""

from __future__ import annotations

import copy
import math
import os
import tomllib
from collections.abc import Mapping
from importlib import resources
from typing import Any

from .errors import RobotrackError

__all__ = ["default_config", "load_config", "resolve_config", "validate_config"]

# Keys that have no default value but may be set (section.key -> type).
_OPTIONAL: dict[str, type] = {
    "camera.px_per_mm": float,
    "camera.fps": float,
}

# Value constraints: section.key -> (test, description of what is allowed).
_POSITIVE = (lambda v: v > 0, "must be > 0")
_NONNEG = (lambda v: v >= 0, "must be >= 0")
_FRACTION = (lambda v: 0 < v < 1, "must be between 0 and 1")
_CONSTRAINTS: dict[str, tuple[Any, str]] = {
    "robot.magnet_mass_mg": _POSITIVE,
    "robot.magnet_diameter_mm": _POSITIVE,
    "robot.magnet_height_mm": _POSITIVE,
    "robot.body_diameter_mm": _POSITIVE,
    "robot.neck_diameter_mm": _POSITIVE,
    "robot.neck_length_mm": _NONNEG,
    "robot.length_mm": _POSITIVE,
    "robot.youngs_modulus_MPa": _POSITIVE,
    "robot.body_density_kg_m3": _POSITIVE,
    "robot.total_mass_g": _POSITIVE,
    "robot.magnetic_moment_A_m2": _POSITIVE,
    "medium.water_density_kg_m3": _POSITIVE,
    "medium.water_viscosity_mPa_s": _POSITIVE,
    "medium.grain_density_kg_m3": _POSITIVE,
    "medium.grain_diameter_min_mm": _POSITIVE,
    "medium.grain_diameter_max_mm": _POSITIVE,
    "medium.phi_o": _FRACTION,
    "medium.phi_c": _FRACTION,
    "model.mu_k": _NONNEG,
    "model.gravity_m_s2": _POSITIVE,
    "model.drag_viscous_coeff": _NONNEG,
    "model.drag_inertial_coeff": _NONNEG,
    "model.reynolds_length_diameters": _POSITIVE,
    "model.onset_speed_mm_s": _NONNEG,
    "camera.px_per_mm": _POSITIVE,
    "camera.fps": _POSITIVE,
    "camera.bit_depth": (lambda v: v == 0 or 1 <= v <= 32, "must be 0 (from the file) or 1..32"),
    "tracking.n_points": (lambda v: v >= 5, "must be >= 5"),
    "tracking.max_interpolated_frames": _NONNEG,
    "tracking.roi_margin_mm": _POSITIVE,
    "grains.reference_phi": _FRACTION,
}

# Relations between keys, checked after merging: (test, message).
_RELATIONS = [
    (
        lambda c: c["medium"]["phi_o"] < c["medium"]["phi_c"],
        "medium.phi_o must be smaller than medium.phi_c",
    ),
    (
        lambda c: c["medium"]["grain_diameter_min_mm"] <= c["medium"]["grain_diameter_max_mm"],
        "medium.grain_diameter_min_mm must not exceed medium.grain_diameter_max_mm",
    ),
]


def _read_toml(path: str | os.PathLike) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise RobotrackError("config file not found", path=path) from None
    except tomllib.TOMLDecodeError as exc:
        raise RobotrackError(f"not a valid TOML file ({exc})", path=path) from None
    except OSError as exc:
        raise RobotrackError(f"cannot read config ({exc.strerror})", path=path) from None


def default_config() -> dict[str, dict[str, Any]]:
    """Return a fresh copy of the packaged default configuration.

    Returns
    -------
    dict
        Nested ``{section: {key: value}}``; units are in the key names.
    """
    text = resources.files("robotrack").joinpath("data/robotrack.toml").read_text("utf-8")
    return tomllib.loads(text)


def _coerce(key: str, value: Any, kind: type, source: str) -> Any:
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise RobotrackError(f"{key} must be a number, got {value!r}", path=source)
        value = float(value)
        if not math.isfinite(value):
            raise RobotrackError(f"{key} must be finite, got {value!r}", path=source)
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise RobotrackError(f"{key} must be a whole number, got {value!r}", path=source)
        return value
    if not isinstance(value, kind):
        raise RobotrackError(f"{key} must be a {kind.__name__}, got {value!r}", path=source)
    return value


def validate_config(
    overrides: Mapping[str, Any], *, base: Mapping[str, Any] | None = None, source: str = "config"
) -> dict[str, dict[str, Any]]:
    """Merge ``overrides`` into ``base`` (the default) and validate the result.

    Parameters
    ----------
    overrides : mapping
        ``{section: {key: value}}`` to apply; only these keys change.
    base : mapping, optional
        The configuration to start from; the packaged default when omitted.
    source : str
        Name used in error messages (usually the config file's path).

    Returns
    -------
    dict
        The merged, validated configuration.

    Raises
    ------
    RobotrackError
        On an unknown section or key, a wrong type, or an impossible value.
    """
    defaults = default_config()
    cfg = copy.deepcopy(dict(base) if base is not None else defaults)
    for section, table in overrides.items():
        if section not in defaults:
            known = ", ".join(sorted(defaults))
            raise RobotrackError(f"unknown section [{section}] (known: {known})", path=source)
        if not isinstance(table, Mapping):
            raise RobotrackError(f"[{section}] must be a table", path=source)
        for key, value in table.items():
            dotted = f"{section}.{key}"
            if key in defaults[section]:
                kind = type(defaults[section][key])
            elif dotted in _OPTIONAL:
                kind = _OPTIONAL[dotted]
            else:
                raise RobotrackError(f"unknown key {dotted}", path=source)
            cfg[section][key] = _coerce(dotted, value, kind, source)
    for section, table in cfg.items():
        for key, value in table.items():
            dotted = f"{section}.{key}"
            test = _CONSTRAINTS.get(dotted)
            if test is not None and not test[0](value):
                raise RobotrackError(f"{dotted} {test[1]}, got {value!r}", path=source)
    for test, message in _RELATIONS:
        if not test(cfg):
            raise RobotrackError(message, path=source)
    return cfg


def load_config(path: str | os.PathLike | None = None) -> dict[str, dict[str, Any]]:
    """Load the default configuration, overridden by the keys a user file sets.

    Parameters
    ----------
    path : str or path-like, optional
        A TOML file; ``None`` gives the packaged default.

    Returns
    -------
    dict
        The validated configuration ``{section: {key: value}}``.
    """
    if path is None:
        return validate_config({}, source="default config")
    return validate_config(_read_toml(path), source=os.fspath(path))


def resolve_config(
    config: str | os.PathLike | Mapping[str, Any] | None, *, validate: bool = True
) -> Mapping[str, Any]:
    """The configuration a stage was handed: ``None`` (default), a TOML path, or a mapping.

    Parameters
    ----------
    config : None, str, path-like or mapping
        ``None`` gives the packaged default; a path is loaded with :func:`load_config`; a
        mapping is a loaded configuration.
    validate : bool
        Validate a mapping against the schema (as a loaded file is). Hot numeric code that is
        handed the same, already validated mapping many times passes ``False``.

    Returns
    -------
    mapping
        ``{section: {key: value}}``.
    """
    if config is None or isinstance(config, str | os.PathLike):
        return load_config(config)
    return validate_config(config, source="config") if validate else config
