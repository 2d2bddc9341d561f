"""What ``vfbubbles info`` says of an OpenFOAM case (``OpenFOAMCase.describe``): its family,
phases, equations of state, densities, mesh, storage, times and how the round-off rules treat
its fractions."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vfbubbles.core.frames import Boundary, FrameError
from vfbubbles.io.readers.text import printable

if TYPE_CHECKING:
    from vfbubbles.io.readers.openfoam.case import OpenFOAMCase

#: ``vfbubbles info`` reads the fractions of every time up to this many values (cells x phases
#: x times); past it the first and last time only.
DESCRIBE_SCAN_LIMIT = 50_000_000


def fraction_report(case: OpenFOAMCase, limit: int = DESCRIBE_SCAN_LIMIT) -> str:
    """How the round-off rules treat the stored times: cells clipped, times refused.

    Args:
        limit: Most fraction values to read (cells x phases x times); past it only the first
            and last time are read, and the line says so.
    """
    n = len(case.storage.times)
    every = case.mesh.n_cells * len(case.phase_names) * n <= limit
    picked = range(n) if every else sorted({0, n - 1})
    counts, refused = [], []
    for i in picked:
        try:
            counts.append((case.storage.times[i].name, case.fractions(i)[1]))
        except FrameError as e:
            refused.append(f"time {case.storage.times[i].name}: {e}")
    clipped = [(t, c) for t, c in counts if c]
    scope = f"the {n} times" if every else "the first and last time (a large case)"
    text = (f"tolerance {case.fraction_tolerance:g}; {len(clipped)} of {scope} clip or "
            "renormalise cells")  # fmt: skip
    if clipped:
        worst = max(clipped, key=lambda tc: tc[1])
        text += (f" ({sum(c for _, c in clipped)} cells in all, most {worst[1]} at time "
                 f"{worst[0]}; stats.csv clipped_cells has them per frame)")  # fmt: skip
    if refused:
        text += f"; {len(refused)} refused, first: {refused[0]}"
    return text


def describe_case(case: OpenFOAMCase) -> list[tuple[str, str]]:
    """What ``vfbubbles info`` prints: (label, value) pairs."""
    lay = case.layout
    rho = ", ".join(
        f"{n} {r:.4g} kg/m3"
        for n, r in zip(case.phases.names, case.phases.rest_density, strict=True)
    )
    here = f"{case.path}/"
    laws = "; ".join(f"{n}: {lay.thermo[n].text()}" for n in case.phase_names).replace(here, "")
    fields_first = " ".join(case.storage.files(0))
    fields_last = " ".join(case.storage.files(len(case) - 1))
    gas = case.phases.gas_name
    velocity = f"U.<liquid> and U.{gas}" if lay.phase_velocities else "U (one mixture velocity)"
    chosen = "named" if case.gas_named else "the lightest"
    guessed = (
        f" (application {printable(case.solver)}: read as {lay.family})" if lay.guessed else ""
    )
    with_d = sum(f"d.{gas}" in case.storage.files(i) for i in range(len(case)))
    diameter = (
        f"d.{gas} at {with_d} of {len(case)} times (GridFrame.cell_diameter)"
        if with_d
        else f"none (no d.{gas})"
    )
    listed = lay.listed_in.relative_to(case.path)
    flow = "a velocity per phase" if lay.phase_velocities else "one mixture velocity U"
    solver = f"{case.solver}, family {lay.family} ({flow}){guessed}; phases in {listed}"
    phases = f"{', '.join(case.phase_names)}; gas: {gas} ({chosen}); the others liquid"
    return [
        ("source", f"OpenFOAM case {case.path}"),
        ("solver", solver),
        ("phases", phases),
        ("equations of state", laws),
        ("densities", f"{rho} (mean at the first frame)"),
        (
            "mesh",
            f"{case.mesh.n_cells} cells from {case.mesh_where.replace(here, '')}, {case.mesh_kind} -> grid "
            f"{case.grid.shape}, cells {np.round(case.grid.cell_size, 6).tolist()} m",
        ),
        (
            "open faces",
            ", ".join(f for f, b in case.grid.boundary.items() if b == Boundary.OPEN) or "none",
        ),
        ("times", f"{len(case.times)}: {case.times[0]:g} .. {case.times[-1]:g} s"),
        ("storage", case.storage.form()),
        ("fields", f"first time: {fields_first}; last time: {fields_last}"),
        ("fractions", fraction_report(case)),
        ("bubble diameter", diameter),
        (
            "bubble model uses",
            f"alpha.{gas}, mass fraction from the densities, {velocity}",
        ),
    ]
