"""Phase densities from OpenFOAM's thermophysical models: equations of state and species.

A phase's density is one equation of state of OpenFOAM's specie library (``EQUATIONS_OF_STATE``,
the formulas of OpenFOAM's ``*::rho(p, T)``), read from ``thermophysicalProperties.<phase>``:

- ``mixture pureMixture``: the ``mixture`` entry (a regex keyword such as ``"(mixture|air)"``
  matches it) holds ``specie { molWeight }`` and ``equationOfState { ... }``.
- ``mixture multiComponentMixture``: the ``species`` list, one entry per species (regex keywords
  too), and the species' mass fractions ``Y_s`` per cell. OpenFOAM mixes species by mass
  fraction: the molar mass ``1 / W = sum_s Y_s / W_s`` (exact for ``perfectGas`` and
  ``incompressiblePerfectGas``, whose density is all in ``W``). Species of other equations of
  state are read where all species have the same coefficients (the tutorials' liquids);
  otherwise the file is refused.
- ``mixture reactingMixture``: the same, with the species listed in ``foamChemistryFile`` and
  their properties in ``foamChemistryThermoFile``.

Or, for the incompressible solvers, a constant ``rho`` of ``transportProperties``
(``rhoConst``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.openfoam.dictionaries import (
    Dictionary,
    etc_dirs,
    read_dictionary,
    resolve_path,
)
from vfbubbles.io.readers.text import printable

#: Universal gas constant, J/(kmol K), OpenFOAM's ``RR`` (1e3 NA k: v1912 computes
#: 8314.4700665 from its constants, 8e-9 apart: far below the 6 digits p and T are written with).
R_UNIVERSAL = 8314.47

#: Equations of state read, and their coefficients (entries of ``equationOfState { }``).
EQUATIONS_OF_STATE = {
    "rhoConst": ("rho",),
    "perfectFluid": ("R", "rho0"),
    "perfectGas": (),
    "incompressiblePerfectGas": ("pRef",),
    "adiabaticPerfectFluid": ("p0", "rho0", "gamma", "B"),
    "Boussinesq": ("rho0", "T0", "beta"),
    "rPolynomial": ("C",),
}
#: Those whose density depends on the pressure, on the temperature, on the molar mass.
_NEEDS_P = {"perfectFluid", "perfectGas", "adiabaticPerfectFluid", "rPolynomial"}
_NEEDS_T = {"perfectFluid", "perfectGas", "incompressiblePerfectGas", "Boussinesq", "rPolynomial"}
_NEEDS_W = {"perfectGas", "incompressiblePerfectGas"}
#: Coefficients of OpenFOAM's rPolynomial: 1/rho = C0 + C1 T + C2 T^2 - C3 p - C4 p T.
_R_POLYNOMIAL_TERMS = 5
MIXTURES = ("pureMixture", "multiComponentMixture", "reactingMixture")


@dataclass(frozen=True)
class EquationOfState:
    """One equation of state with its coefficients.

    Attributes:
        kind: Its OpenFOAM name (a key of ``EQUATIONS_OF_STATE``).
        coeffs: Its coefficients by name (SI units; ``C`` of rPolynomial is a tuple).
        molar_mass: ``specie { molWeight }``, kg/kmol; None where the kind does not use it.
    """

    kind: str
    coeffs: dict = field(default_factory=dict)
    molar_mass: float | None = None

    @property
    def needs_p(self) -> bool:
        return self.kind in _NEEDS_P

    @property
    def needs_T(self) -> bool:
        return self.kind in _NEEDS_T

    def density(self, p, T, molar_mass=None):
        """Density, kg/m^3, at pressure ``p`` (Pa) and temperature ``T`` (K), scalars or per cell.

        Args:
            p: Pressure (ignored where the kind does not use it: may be None).
            T: Temperature (likewise).
            molar_mass: A mixture's molar mass in place of ``self.molar_mass`` (kg/kmol).
        """
        c = self.coeffs
        w = self.molar_mass if molar_mass is None else molar_mass
        match self.kind:
            case "rhoConst":
                return c["rho"]
            case "perfectFluid":
                return c["rho0"] + p / (c["R"] * T)
            case "perfectGas":
                return p * w / (R_UNIVERSAL * T)
            case "incompressiblePerfectGas":
                return c["pRef"] * w / (R_UNIVERSAL * T)
            case "adiabaticPerfectFluid":
                return c["rho0"] * ((p + c["B"]) / (c["p0"] + c["B"])) ** (1.0 / c["gamma"])
            case "Boussinesq":
                return c["rho0"] * (1.0 - c["beta"] * (T - c["T0"]))
            case "rPolynomial":
                c0, c1, c2, c3, c4 = c["C"]
                return 1.0 / (c0 + c1 * T + c2 * T * T - c3 * p - c4 * p * T)
        raise AssertionError(self.kind)  # pragma: no cover - kinds are checked when read

    def text(self) -> str:
        """``perfectGas (M 28.9 kg/kmol)``, ``rhoConst (rho 1000)``: for ``vfbubbles info``."""
        parts = [f"{k} {_short(v)}" for k, v in self.coeffs.items()]
        if self.kind in _NEEDS_W and self.molar_mass is not None:
            parts.append(f"M {self.molar_mass:g} kg/kmol")
        return f"{self.kind} ({', '.join(parts)})" if parts else self.kind

    def same_law(self, other: EquationOfState) -> bool:
        """Same kind and coefficients (the molar mass aside)."""
        return self.kind == other.kind and self.coeffs == other.coeffs


def _short(v) -> str:
    if isinstance(v, tuple):
        return "(" + " ".join(f"{x:g}" for x in v) + ")"
    return f"{v:g}"


@dataclass(frozen=True)
class PhaseThermo:
    """What gives one phase its density.

    Attributes:
        phase: The phase's name.
        source: Where it was read (``FILE`` or ``FILE: entry water/rho``), for messages.
        eos: The equation of state of each species (one, for a pure phase).
        species: The species' names; () for a pure phase.
        inert: The species whose mass fraction is one minus the others' where its field is not
            written (``inertSpecie``); None for none.
        mixture: ``pureMixture``, ``multiComponentMixture``, ``reactingMixture``, or ``rho`` for
            a density of ``transportProperties``.
    """

    phase: str
    source: str
    eos: tuple[EquationOfState, ...]
    species: tuple[str, ...] = ()
    inert: str | None = None
    mixture: str = "pureMixture"

    @property
    def needs_p(self) -> bool:
        return any(e.needs_p for e in self.eos)

    @property
    def needs_T(self) -> bool:
        return any(e.needs_T for e in self.eos)

    @property
    def kind(self) -> str:
        """The equation of state's name (the species share one)."""
        return self.eos[0].kind

    def density(self, p, T, Y: np.ndarray | None = None):
        """Density, kg/m^3, scalars or per cell.

        Args:
            p: Pressure, Pa (None where no equation of state needs it).
            T: Temperature, K (likewise).
            Y: Mass fractions of ``species``, shape (n_cells, S), for a multi-component phase.
        """
        if not self.species:
            return self.eos[0].density(p, T)
        if self.kind in _NEEDS_W:
            w = np.array([e.molar_mass for e in self.eos])
            total = Y.sum(axis=1)
            inv = (Y / w).sum(axis=1)
            # OpenFOAM normalises by the sum of the mass fractions it mixes (specie::operator+=)
            mixture_w = total / np.where(inv > 0, inv, 1.0)
            return self.eos[0].density(p, T, mixture_w)
        return self.eos[0].density(p, T)

    def text(self) -> str:
        """One line for ``vfbubbles info``: the law, its coefficients, its species."""
        if not self.species:
            return f"{self.eos[0].text()} [{self.source}]"
        if self.kind in _NEEDS_W:
            masses = ", ".join(f"{s} {e.molar_mass:g}" for s, e in zip(self.species, self.eos,
                                                                         strict=True))  # fmt: skip
            law = f"{self.kind} of {self.mixture} (M/(kg/kmol): {masses}; mixed by mass fraction)"
        else:
            law = f"{self.eos[0].text()} for all of {self.mixture} {', '.join(self.species)}"
        return f"{law} [{self.source}]"


def constant_density(phase: str, rho: float, source: str) -> PhaseThermo:
    """A phase of constant density (``rho`` of ``transportProperties``)."""
    if not (np.isfinite(rho) and rho > 0):
        raise FrameError(f"{source}: rho is {rho:g}, expected > 0 kg/m^3")
    return PhaseThermo(phase, source, (EquationOfState("rhoConst", {"rho": rho}),), mixture="rho")


def read_phase_thermo(path: Path, phase: str, case: Path) -> PhaseThermo:
    """The thermophysical model of ``phase`` from ``thermophysicalProperties.<phase>``.

    Args:
        path: The file.
        phase: The phase's name.
        case: The case folder (for includes and ``<constant>/...`` file names).

    Raises:
        FrameError: naming the file and entry for a mixture, an equation of state or a thermo
            type that is not read, and for a missing coefficient.
    """
    d = read_dictionary(path, case)
    thermo_type = d.need("thermoType")
    if not isinstance(thermo_type, Dictionary):
        raise FrameError(f"{d.where('thermoType')} is {printable(thermo_type)!r}: the one-word form "
                         "of old OpenFOAM versions is not read; expected thermoType { type ...; "
                         "mixture ...; equationOfState ...; }")  # fmt: skip
    if "properties" in thermo_type:
        raise FrameError(f"{thermo_type.where('properties')} ({printable(thermo_type['properties'])}"
                         "): liquidProperties are not read; vfbubbles reads an equationOfState "
                         f"({', '.join(EQUATIONS_OF_STATE)})")  # fmt: skip
    mixture = thermo_type.word("mixture")
    kind = thermo_type.word("equationOfState")
    if kind not in EQUATIONS_OF_STATE:
        raise FrameError(f"{thermo_type.where('equationOfState')} is {printable(kind)!r}: not "
                         f"supported (supported: {', '.join(EQUATIONS_OF_STATE)})")  # fmt: skip
    if mixture == "pureMixture":
        return PhaseThermo(phase, str(path), (_eos(kind, d.sub("mixture")),))
    if mixture == "multiComponentMixture":
        species = _species(d, "species")
        return _mixture(phase, path, mixture, kind, species, d, d)
    if mixture == "reactingMixture":
        chemistry = _linked(d, "foamChemistryFile", path, case)
        thermo = _linked(d, "foamChemistryThermoFile", path, case)
        return _mixture(phase, path, mixture, kind, _species(chemistry, "species"), thermo, d)
    raise FrameError(f"{thermo_type.where('mixture')} is {printable(mixture)!r}: not supported "
                     f"(supported: {', '.join(MIXTURES)})")  # fmt: skip


def _linked(d: Dictionary, key: str, path: Path, case: Path) -> Dictionary:
    """The dictionary file an entry names (``foamChemistryFile "<constant>/reactions.gas"``)."""
    name = d.need(key)
    if not isinstance(name, str):
        raise FrameError(f"{d.where(key)} is {printable(name)!r}, expected a file name")
    return read_dictionary(resolve_path(name.strip('"'), path, case, etc_dirs()), case)


def _species(d: Dictionary, key: str) -> tuple[str, ...]:
    names = d.need(key)
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise FrameError(f"{d.where(key)} is {printable(names)!r}, expected a list of species "
                         "names ( a b )")  # fmt: skip
    return tuple(names)


def _mixture(
    phase: str,
    path: Path,
    mixture: str,
    kind: str,
    species: tuple[str, ...],
    thermo: Dictionary,
    d: Dictionary,
) -> PhaseThermo:
    """A multi-component phase: each species' entry of ``thermo``, ``inertSpecie`` of ``d``."""
    eos = tuple(_eos(kind, thermo.sub(s)) for s in species)
    if kind not in _NEEDS_W and not all(e.same_law(eos[0]) for e in eos):
        raise FrameError(f"{path}: the species {', '.join(species)} have different {kind} "
                         "coefficients; vfbubbles mixes species by mass fraction only for "
                         "perfectGas and incompressiblePerfectGas, or where all species have the "
                         "same coefficients")  # fmt: skip
    if kind == "incompressiblePerfectGas" and not all(e.same_law(eos[0]) for e in eos):
        raise FrameError(f"{path}: the species have different pRef; expected one reference "
                         "pressure for the phase")  # fmt: skip
    inert = d.get("inertSpecie")
    if inert is not None and inert not in species:
        raise FrameError(f"{d.where('inertSpecie')} is {printable(inert)!r}, not one of the "
                         f"species {', '.join(species)}")  # fmt: skip
    return PhaseThermo(phase, str(path), eos, species, inert, mixture)


def _eos(kind: str, spec: Dictionary) -> EquationOfState:
    """The equation of state ``kind`` with the coefficients of one species' entry ``spec``."""
    coeffs: dict = {}
    if EQUATIONS_OF_STATE[kind]:
        block = spec.sub("equationOfState")
        for name in EQUATIONS_OF_STATE[kind]:
            if kind == "rPolynomial":
                coeffs[name] = _polynomial(block, name)
            else:
                coeffs[name] = block.number(name)
    molar_mass = spec.sub("specie").number("molWeight") if kind in _NEEDS_W else None
    if molar_mass is not None and not molar_mass > 0:
        raise FrameError(f"{spec.sub('specie').where('molWeight')} is {molar_mass:g}, expected > 0")
    return EquationOfState(kind, coeffs, molar_mass)


def _polynomial(block: Dictionary, name: str) -> tuple[float, ...]:
    value = block.need(name)
    try:
        c = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        c = ()
    if len(c) != _R_POLYNOMIAL_TERMS:
        raise FrameError(f"{block.where(name)} is {printable(value)!r}, expected "
                         f"{_R_POLYNOMIAL_TERMS} numbers (C0 .. C4)")  # fmt: skip
    return c
