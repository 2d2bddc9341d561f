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


def open_source(path: str | os.PathLike, gas: str | None = None, cell_size: float | None = None):
    """Open a frame sequence for the bubble model.

    Args:
        path: A vfbubbles cache or an OpenFOAM case folder.
        gas: Name of the gas phase where the source has several candidates (OpenFOAM); default:
            the lighter phase.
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
        for name, value in (("--gas", gas), ("--cell-size", cell_size)):
            if value is not None:
                raise FrameError(f"{p}: {name} applies to OpenFOAM cases, not to a vfbubbles cache")
        return FrameCache.open(p)
    if is_openfoam_case(p):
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
