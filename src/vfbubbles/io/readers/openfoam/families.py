"""Solver families: where a case lists its phases, what gives each its density, which velocities.

| family | solvers (``application``) | phases listed in | densities | velocity |
| --- | --- | --- | --- | --- |
| Euler-Euler | twoPhaseEulerFoam, reactingTwoPhaseEulerFoam, reactingMultiphaseEulerFoam | ``phaseProperties``: ``phases (air water);`` | ``thermophysicalProperties.<phase>`` | ``U.<phase>`` |
| Euler-Euler | multiphaseEulerFoam (v1912) | ``transportProperties``: ``phases ( air { rho 1; ... } ... );`` | its ``rho`` entries | ``U.<phase>`` |
| VOF | interFoam, interIsoFoam, multiphaseInterFoam | ``transportProperties``: ``phases (water air);`` and ``water { rho ...; }``, or ``phases ( water { rho ...; } ... );`` | their ``rho`` | ``U`` (mixture) |
| compressible VOF | compressibleInterFoam, compressibleMultiphaseInterFoam | ``thermophysicalProperties``: ``phases (water air);`` | ``thermophysicalProperties.<phase>`` | ``U`` (mixture) |
| drift-flux | driftFluxFoam | ``transportProperties``: ``phases (dispersed continuous);`` | their ``rho`` | ``U`` (mixture) |

A case of another ``application`` is read by the first layout its ``constant/`` files fit (in
the table's order), and ``vfbubbles info`` says it was guessed. A drift-flux case is read only
where its dispersed phase (the first listed) is a gas: the lighter one, or the one named.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.openfoam.dictionaries import Dictionary, read_dictionary
from vfbubbles.io.readers.openfoam.files import existing
from vfbubbles.io.readers.openfoam.thermo import (
    PhaseThermo,
    constant_density,
    read_phase_thermo,
)
from vfbubbles.io.readers.text import printable, printable_names

EULER = "Euler-Euler"
VOF = "VOF"
COMPRESSIBLE_VOF = "compressible VOF"
DRIFT_FLUX = "drift-flux"
#: The solvers of each family (OpenFOAM v1912 names; the ``DyM`` names of older versions too).
SOLVERS = {
    EULER: ("twoPhaseEulerFoam", "reactingTwoPhaseEulerFoam", "multiphaseEulerFoam",
            "reactingMultiphaseEulerFoam"),
    VOF: ("interFoam", "interIsoFoam", "multiphaseInterFoam", "interDyMFoam",
          "multiphaseInterDyMFoam"),
    COMPRESSIBLE_VOF: ("compressibleInterFoam", "compressibleMultiphaseInterFoam",
                       "compressibleInterDyMFoam"),
    DRIFT_FLUX: ("driftFluxFoam",),
}  # fmt: skip


@dataclass(frozen=True)
class Layout:
    """How a case holds its phases.

    Attributes:
        family: One of ``EULER``, ``VOF``, ``COMPRESSIBLE_VOF``, ``DRIFT_FLUX``.
        solver: The case's ``application``.
        guessed: The application is none of ``SOLVERS``: the family was read off the files.
        phases: The phase names in the case's order.
        thermo: Each phase's density law, by name.
        listed_in: The file that lists the phases.
        phase_velocities: One ``U.<phase>`` per phase (Euler-Euler); else one mixture ``U``.
    """

    family: str
    solver: str
    guessed: bool
    phases: tuple[str, ...]
    thermo: dict[str, PhaseThermo]
    listed_in: Path
    phase_velocities: bool

    @property
    def dispersed(self) -> str | None:
        """The drift-flux dispersed phase (the first listed); None for other families."""
        return self.phases[0] if self.family == DRIFT_FLUX else None


def family_of(solver: str) -> str | None:
    """The family of an ``application``; None for one not in ``SOLVERS``."""
    for family, names in SOLVERS.items():
        if solver in names:
            return family
    return None


def read_layout(case: Path, solver: str) -> Layout:
    """The phases of a case and their densities, as its family lists them (module doc).

    Args:
        case: The case folder.
        solver: Its ``application``.

    Raises:
        FrameError: naming the file and entry that is missing or not read, and what is.
    """
    family = family_of(solver)
    guessed = family is None
    if family is None:
        family = _guess(case, solver)
    const = case / "constant"
    if family == EULER:
        if existing(const / "phaseProperties") is not None:
            names, listed = _phase_list(read_dictionary(const / "phaseProperties", case))
            thermo = {n: read_phase_thermo(_thermo_file(const, n), n, case) for n in names}
        else:  # multiphaseEulerFoam of v1912: phases ( air { rho 1; ... } ... )
            names, listed, thermo = _transport_phases(case)
    elif family == COMPRESSIBLE_VOF:
        names, listed = _phase_list(read_dictionary(const / "thermophysicalProperties", case))
        thermo = {n: read_phase_thermo(_thermo_file(const, n), n, case) for n in names}
    else:
        names, listed, thermo = _transport_phases(case)
    return Layout(family, solver, guessed, names, thermo, listed, family == EULER)


def _guess(case: Path, solver: str) -> str:
    """The family whose files a case of an unknown ``application`` has."""
    const = case / "constant"
    if existing(const / "phaseProperties") is not None:
        return EULER
    if existing(const / "transportProperties") is not None:
        return VOF
    if existing(const / "thermophysicalProperties") is not None:
        return COMPRESSIBLE_VOF
    known = ", ".join(n for names in SOLVERS.values() for n in names)
    raise FrameError(f"{case / 'system' / 'controlDict'}: application {printable(solver)!r} is "
                     "not a solver vfbubbles reads, and constant/ has no phaseProperties, "
                     f"transportProperties or thermophysicalProperties (read: {known})")  # fmt: skip


def _thermo_file(const: Path, phase: str) -> Path:
    path = const / f"thermophysicalProperties.{phase}"
    if existing(path) is None:
        raise FrameError(f"{path}: no such file (the density law of phase {printable(phase)})")
    return existing(path)


def _phase_list(d: Dictionary) -> tuple[tuple[str, ...], Path]:
    """``phases (air water);`` of a dictionary, checked."""
    names = d.need("phases")
    if isinstance(names, list) and names and all(isinstance(n, str) for n in names):
        return _checked(tuple(names), d), d.path
    raise FrameError(f"{d.where('phases')} is {printable(names)!r}, expected a list of phase "
                     "names (air water)")  # fmt: skip


def _checked(names: tuple[str, ...], d: Dictionary) -> tuple[str, ...]:
    if len(names) < 2 or len(set(names)) != len(names):
        raise FrameError(f"{d.where('phases')} lists [{printable_names(names)}], expected at least "
                         "two different phases")  # fmt: skip
    return names


def _transport_phases(case: Path) -> tuple[tuple[str, ...], Path, dict[str, PhaseThermo]]:
    """Phases and constant densities of ``transportProperties``: ``phases (water air);`` with
    ``water { rho ...; }``, or the list form ``phases ( water { rho ...; } ... );``."""
    path = case / "constant" / "transportProperties"
    d = read_dictionary(path, case)
    listed = d.need("phases")
    if isinstance(listed, list) and listed and all(_named_dict(e) for e in listed):
        names = _checked(tuple(e[0] for e in listed), d)
        thermo = {}
        for name, entries in listed:
            sub = Dictionary(entries, d.path, ("phases", name))
            thermo[name] = constant_density(name, sub.number("rho"), sub.where("rho"))
        return names, d.path, thermo
    names, _ = _phase_list(d)
    thermo = {}
    for name in names:
        sub = d.sub(name)
        thermo[name] = constant_density(name, sub.number("rho"), sub.where("rho"))
    return names, d.path, thermo


def _named_dict(e) -> bool:
    """An element ``air { ... }`` of a list, as foamlib gives it: (name, dict)."""
    return isinstance(e, tuple) and len(e) == 2 and isinstance(e[0], str) and isinstance(e[1], dict)
