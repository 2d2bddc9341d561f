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

from vfbubbles.core.params import ParamError, check_table
from vfbubbles.models.eulerian.model import EulerianParams


def _model_class(model: str):
    if model == "lagrangian":
        from vfbubbles.models.lagrangian.model import LagrangianParams

        return LagrangianParams
    return EulerianParams


class ConfigError(ValueError):
    """A wrong config file: the message names the file, the key and what was expected."""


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

    The keys, their types and the choices of enumerated fields are checked through
    :func:`vfbubbles.core.params.check_table` against the parameter class's dataclass fields;
    the values' ranges by the class itself. For the Lagrangian model, ``velocity = "liquid"``
    means the nearest particle's velocity.

    Args:
        data: The table (keys as the fields of the model's parameter class).
        where: Names the source in every message (``"run.toml"``, ``"pipe.toml: bubbles"``).
        overrides: Values that win over the table (command-line options); None values are skipped.
        model: ``"eulerian"`` or ``"lagrangian"``.

    Raises:
        ConfigError: unknown key, wrong type or value.
    """
    cls = _model_class(model)
    known = {f.name for f in dataclasses.fields(cls)}
    table = dict(data) if isinstance(data, dict) else data
    if model == "lagrangian" and table.get("velocity") == "liquid":
        table["velocity"] = "nearest"
    try:  # keys, types and choices from the parameter class's own fields; values as given
        values = check_table(cls, table, where, coerce=False)
    except ParamError as e:
        raise ConfigError(str(e)) from None
    for k, v in (overrides or {}).items():
        if v is None:
            continue
        if k not in known:
            raise ConfigError(f"{where}: option {k} does not apply to the {model} bubble model")
        values[k] = v
    if model == "lagrangian" and values.get("velocity") == "liquid":  # an option's own spelling
        values["velocity"] = "nearest"
    if values.get("seed", 0) < 0:  # numpy's own message would not name the seed
        raise ConfigError(f"{where}: seed = {values['seed']}: expected an integer >= 0")
    try:
        return cls(**values)
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None
