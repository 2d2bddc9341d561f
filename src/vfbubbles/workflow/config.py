"""Bubble-model parameters from a TOML file, validated with a clear message for every wrong key.

A config file holds the fields of ``EulerianParams`` at the top level or in a ``[bubbles]``
table, for example::

    [bubbles]
    theta1 = 0.3
    theta2 = 0.1
    velocity = "gas"      # "auto", "liquid" or "gas"
    substeps = 5
    min_volume = 1e-10    # m^3
    seed = 7
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from pathlib import Path

from vfbubbles.models.eulerian.model import EulerianParams

_TYPES = {"theta1": float, "theta2": float, "velocity": str, "substeps": int, "min_volume": float,
          "seed": int, "eps": float, "kernel": str, "spawn_jitter": float}  # fmt: skip


def _model_class(model: str):
    if model == "lagrangian":
        from vfbubbles.models.lagrangian.model import LagrangianParams

        return LagrangianParams
    return EulerianParams


class ConfigError(ValueError):
    """A wrong config file: the message names the file, the key and what was expected."""


def has_type(value, want: type) -> bool:
    """Whether a TOML value is of the type a key wants: an int serves for a float, a bool only for
    a bool (Python's ``bool`` is an ``int``)."""
    if isinstance(value, bool):
        return want is bool
    return isinstance(value, want) or (want is float and isinstance(value, int))


def load_params(path: str | os.PathLike, overrides: dict | None = None, model: str = "eulerian"):
    """Parameters from a TOML file, then ``overrides`` (e.g. command-line options) on top.

    ``model`` is ``"eulerian"`` (``EulerianParams``, grid data) or ``"lagrangian"``
    (``LagrangianParams``, particle data).

    Raises:
        ConfigError: unreadable file, unknown key, wrong type or value.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    except OSError as e:  # a directory, no permission, ...
        raise ConfigError(f"{path}: cannot read config file ({e.strerror or e})") from None
    if "bubbles" in data:
        extra = sorted(set(data) - {"bubbles"})
        if extra:
            raise ConfigError(
                f"{path}: unknown top-level keys {extra}; put parameters in [bubbles]"
            )
        data = data["bubbles"]
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: bubbles = {data!r}; expected a [bubbles] table")
    return params_from_dict(data, str(path), overrides, model)


def params_from_dict(
    data: dict, where: str = "config", overrides: dict | None = None, model: str = "eulerian"
):
    """Validated ``EulerianParams`` or ``LagrangianParams`` from a plain dict (keys as the fields).

    For the Lagrangian model, ``velocity = "liquid"`` means the nearest particle's velocity.
    """
    cls = _model_class(model)
    known = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for key, value in data.items():
        if key not in known:
            raise ConfigError(f"{where}: unknown key {key!r}; expected one of {sorted(known)}")
        want = _TYPES[key]
        if not has_type(value, want):
            raise ConfigError(
                f"{where}: {key} = {value!r} is a {type(value).__name__}, expected {want.__name__}"
            )
        values[key] = value
    for k, v in (overrides or {}).items():
        if v is None:
            continue
        if k not in known:
            raise ConfigError(f"{where}: option {k} does not apply to the {model} bubble model")
        values[k] = v
    if model == "lagrangian" and values.get("velocity") == "liquid":
        values["velocity"] = "nearest"
    if values.get("seed", 0) < 0:  # numpy's own message would not name the seed
        raise ConfigError(f"{where}: seed = {values['seed']}: expected an integer >= 0")
    try:
        return cls(**values)
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None
