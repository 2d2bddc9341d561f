"""Frame sequences from disk, whatever wrote them: the reader is chosen by what the path holds.

Every source has the same face: ``kind`` (``"grid"``), ``grid``, ``phases``, ``indices``,
``times``, ``len()`` and ``frame(index)``, which reads one frame lazily.

| what the path is | reader |
| --- | --- |
| a vfbubbles frame cache (Zarr folder) | ``vfbubbles.io.cache.FrameCache`` |
| an OpenFOAM case folder | ``vfbubbles.io.readers.openfoam.OpenFOAMCase`` (foamlib) |
| a VTK or EnSight file: ``.pvd``, ``.vtu.series`` (any ``.series``), ``.vtu``, ``.vti``, ``.vtk``, ``.vtm``, ``.case``, ... | ``vfbubbles.io.readers.vtk.VTKSeries`` (pyvista) |
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

from vfbubbles.core.frames import FrameError

_V = TypeVar("_V")

SOURCE_KINDS = (
    "vfbubbles cache",
    "OpenFOAM case",
    "VTK or EnSight file (.pvd, .series, .vtu, .vti, .vtk, .vtm, .case)",
)


#: Keys of ``field_map`` for grid sources: what the bubble model needs from them.
MAP_KEYS = ("alpha_g", "c_g", "u_liquid", "u_gas", "rho_gas", "rho_liquid", "solid")
#: Keys of ``field_map`` for particle files (see ``readers.particles``).
PARTICLE_MAP_KEYS = ("velocity", "velocity_gas", "alpha_g", "mass", "rest_density", "id", "h")


def _parse_pairs(
    text: str | None, value_of: Callable[[str, bool, str], _V]
) -> dict[str, _V] | None:
    """``"a=1,b=2"`` -> ``{"a": value_of("a", True, "1"), ...}``; None for no text.

    ``value_of(name, had "=", value)`` gets each item stripped of blanks, checks it and returns
    the value to keep (it raises ``ValueError`` on a bad item).
    """
    if not text:
        return None
    out: dict[str, _V] = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        out[name.strip()] = value_of(name.strip(), bool(sep), value.strip())
    return out


def parse_map(text: str | None) -> dict[str, str] | None:
    """``"alpha_g=alpha.air,u_liquid=U.water"`` -> ``{"alpha_g": "alpha.air", ...}``, checked."""

    def field(key: str, sep: bool, value: str) -> str:
        if not sep or not key or not value:
            raise ValueError(f"field_map {text!r}: expected NAME=FIELD pairs separated by commas")
        if key not in MAP_KEYS and key not in PARTICLE_MAP_KEYS:
            raise ValueError(
                f"field_map: unknown name {key!r}; expected one of {list(MAP_KEYS)} (grid data) "
                f"or {list(PARTICLE_MAP_KEYS)} (particle files)"
            )
        return value

    return _parse_pairs(text, field)


def parse_densities(text: str | None) -> dict[str, float] | None:
    """``"water=1000,air=1.2"`` -> ``{"water": 1000.0, "air": 1.2}`` (kg/m^3, > 0)."""

    def density(name: str, sep: bool, value: str) -> float:
        try:
            rho = float(value)
        except ValueError:
            rho = -1.0
        if not sep or not name or not rho > 0:
            raise ValueError(
                f"densities {text!r}: expected NAME=KG_PER_M3 pairs, e.g. water=1000,air=1.2"
            )
        return rho

    return _parse_pairs(text, density)


def parse_faces(text: str | None) -> list[str] | None:
    """``"y-,y+"`` -> ``["y-", "y+"]``, checked against the face names."""
    if not text:
        return None
    from vfbubbles.core.frames import FACES

    faces = [f.strip() for f in text.split(",") if f.strip()]
    bad = [f for f in faces if f not in FACES]
    if bad:
        raise ValueError(
            f"open_faces {text!r}: unknown faces {bad}; expected some of {list(FACES)}"
        )
    return faces


@dataclass(frozen=True)
class SourceOptions:
    """How to read a source: the options of ``open_source`` (None: what the source says).

    Attributes:
        gas: Name of the gas phase where the source has several candidates (OpenFOAM, VTK);
            default: the lighter phase (VTK: a phase named like air or gas first).
        cell_size: Resample onto a uniform grid of this cell size (m) even when the mesh is
            uniform; default: map a uniform mesh exactly, resample others at their smallest cell.
        field_map: For sources whose field names cannot be guessed (VTK, EnSight, particle
            files): which stored field is each of ``MAP_KEYS`` (``PARTICLE_MAP_KEYS``).
        densities: Phase rest densities (name -> kg/m^3) for sources that do not carry them
            (VTK, EnSight, particle files).
        open_faces: Faces of the domain where bubbles leave (VTK and EnSight hold no boundary
            types; OpenFOAM cases and our caches say it themselves).
        smoothing_length: SPH kernel support radius (m) for particle files without an ``h`` field.
        allow_outside: Let a series file (``.pvd``, ``.series``, EnSight ``.case``) name files
            by absolute paths or outside its own folder; default: such entries are refused.
        fraction_tolerance: OpenFOAM cases: how far phase fractions may lie outside [0, 1],
            and their sum off 1, as solver round-off (clipped or renormalised and counted in
            ``GridFrame.clipped_cells``; beyond it a frame is refused); default
            ``openfoam.FRACTION_TOLERANCE`` (1e-3).
    """

    gas: str | None = None
    cell_size: float | None = None
    field_map: dict[str, str] | None = None
    densities: dict[str, float] | None = None
    open_faces: list[str] | None = None
    smoothing_length: float | None = None
    allow_outside: bool = False
    fraction_tolerance: float | None = None

    def refuse(self, where: str, kind: str, *names: str) -> None:
        """Raise when one of the options ``names`` is set: it does not apply to ``kind``."""
        for name in names:
            if getattr(self, name) is not None:
                raise FrameError(f"{where}: {name} does not apply to {kind}")


def open_source(path: str | os.PathLike, options: SourceOptions | None = None, **fields: Any):
    """Open a frame sequence for the bubble model.

    Args:
        path: A vfbubbles cache, an OpenFOAM case folder, a VTK or EnSight file, or a particle
            file pattern.
        options: How to read it (``SourceOptions``); default: all guessed.
        **fields: ``SourceOptions`` fields given one by one (``gas="air"``), on top of
            ``options``.

    Raises:
        FrameError: the path does not exist or is none of the kinds above, or an option is set
            that does not apply to it.
        TypeError: a keyword that is no ``SourceOptions`` field.
    """
    from vfbubbles.io.cache import FrameCache, is_cache
    from vfbubbles.io.readers.openfoam import FRACTION_TOLERANCE, OpenFOAMCase, is_openfoam_case
    from vfbubbles.io.readers.particles import ParticleFiles, is_particle_pattern

    o = replace(options or SourceOptions(), **fields)
    if is_particle_pattern(str(path)) and not Path(path).exists():
        o.refuse(str(path), "particle files", "fraction_tolerance")
        return ParticleFiles(str(path), o.densities, gas=o.gas, field_map=o.field_map,
                             smoothing_length=o.smoothing_length)  # fmt: skip
    p = Path(path)
    if not p.exists():
        raise FrameError(f"{p}: no such file or directory")
    if is_cache(p):
        o.refuse(str(p), "a vfbubbles cache (it holds its own grid, phases and boundaries)",
                 "gas", "cell_size", "field_map", "densities", "open_faces",
                 "fraction_tolerance")  # fmt: skip
        return FrameCache.open(p)
    if is_openfoam_case(p):
        o.refuse(str(p), "an OpenFOAM case (fields are named by phase; densities and patches come "
                 "from the case)", "field_map", "densities", "open_faces")  # fmt: skip
        tolerance = FRACTION_TOLERANCE if o.fraction_tolerance is None else o.fraction_tolerance
        return OpenFOAMCase(p, gas=o.gas, cell_size=o.cell_size, fraction_tolerance=tolerance)
    from vfbubbles.io.readers.vtk import is_vtk_source

    if is_vtk_source(p):
        from vfbubbles.io.readers.vtk import VTKSeries

        o.refuse(str(p), "a VTK or EnSight source (its fractions are taken as written)",
                 "fraction_tolerance")  # fmt: skip
        return VTKSeries(p, gas=o.gas, cell_size=o.cell_size, field_map=o.field_map,
                         densities=o.densities, open_faces=o.open_faces,
                         allow_outside=o.allow_outside)  # fmt: skip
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
