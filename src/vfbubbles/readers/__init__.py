"""Frame sequences from disk, whatever wrote them: the reader is chosen by what the path holds.

Every source has the same face: ``kind`` (``"grid"``), ``grid``, ``phases``, ``indices``,
``times``, ``len()`` and ``frame(index)``, which reads one frame lazily.

| what the path is | reader |
| --- | --- |
| a vfbubbles frame cache (Zarr folder) | ``vfbubbles.cache.FrameCache`` |
| an OpenFOAM case folder | ``vfbubbles.readers.openfoam.OpenFOAMCase`` (foamlib) |
"""

from __future__ import annotations

import os
from pathlib import Path

from ..frames import FrameError

SOURCE_KINDS = ("vfbubbles cache", "OpenFOAM case")


#: Names ``--map`` accepts: what the bubble model needs from a source.
MAP_KEYS = ("alpha_g", "c_g", "u_liquid", "u_gas", "rho_gas", "rho_liquid", "solid")


def parse_map(text: str | None) -> dict[str, str] | None:
    """``"alpha_g=alpha.air,u_liquid=U.water"`` -> ``{"alpha_g": "alpha.air", ...}``, checked."""
    if not text:
        return None
    out = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise ValueError(f"--map {text!r}: expected NAME=FIELD pairs separated by commas")
        if key not in MAP_KEYS:
            raise ValueError(f"--map: unknown name {key!r}; expected one of {list(MAP_KEYS)}")
        out[key] = value
    return out


def open_source(
    path: str | os.PathLike,
    gas: str | None = None,
    cell_size: float | None = None,
    field_map: dict[str, str] | None = None,
):
    """Open a frame sequence for the bubble model.

    Args:
        path: A vfbubbles cache or an OpenFOAM case folder.
        gas: Name of the gas phase where the source has several candidates (OpenFOAM); default:
            the lighter phase.
        field_map: For sources whose field names cannot be guessed (VTK, EnSight): which stored
            field is each of ``MAP_KEYS``.
        cell_size: Resample onto a uniform grid of this cell size (m) even when the mesh is
            uniform; default: map a uniform mesh exactly, resample others at their smallest cell.

    Raises:
        FrameError: the path does not exist or is none of the kinds above.
    """
    from ..cache import FrameCache, is_cache
    from .openfoam import OpenFOAMCase, is_openfoam_case

    p = Path(path)
    if not p.exists():
        raise FrameError(f"{p}: no such file or directory")
    if is_cache(p):
        for name, value in (("--gas", gas), ("--cell-size", cell_size), ("--map", field_map)):
            if value is not None:
                raise FrameError(f"{p}: {name} applies to OpenFOAM cases, not to a vfbubbles cache")
        return FrameCache.open(p)
    if is_openfoam_case(p):
        if field_map:
            raise FrameError(
                f"{p}: --map applies to VTK and EnSight sources; OpenFOAM fields are named by phase"
            )
        return OpenFOAMCase(p, gas=gas, cell_size=cell_size)
    raise FrameError(
        f"{p}: not a frame sequence vfbubbles reads; expected one of: {', '.join(SOURCE_KINDS)}"
    )


def describe(source) -> list[tuple[str, str]]:
    """(label, value) lines about a source, for ``vfbubbles info``."""
    if hasattr(source, "describe"):
        return source.describe()
    g = source.grid
    ph = source.phases
    t = source.times
    rho = ", ".join(f"{n} {r:.4g} kg/m3" for n, r in zip(ph.names, ph.rest_density, strict=True))
    open_faces = [f for f, b in g.boundary.items() if b == "open"]
    return [
        ("source", f"vfbubbles frame cache {source.path}"),
        (
            "frames",
            f"{source.kind}, {len(source)}: " + (f"{t[0]:g} .. {t[-1]:g} s" if len(t) else "none"),
        ),
        ("phases", f"{', '.join(ph.names)}; gas: {ph.gas_name}"),
        ("densities", rho),
        ("grid", f"{g.shape}, cells {g.cell_size.tolist()} m, origin {g.origin.tolist()} m"),
        ("open faces", ", ".join(open_faces) or "none"),
    ]
