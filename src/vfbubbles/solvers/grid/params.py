"""Typed parameters of the grid solver (absolute SI units) and their construction from a dict.

``params_from_dict`` builds them from a plain dict (a TOML ``[solver]`` table) and refuses every
unknown key, wrong type or out-of-range value with a ``ValueError`` that names where the table
came from, the dotted key, what was given and what was expected. Omitted keys take defaults.

Table layout (every sub-table optional except ``domain``)::

    [solver.domain]     size = [Lx, Ly, Lz] (m), cells = [nx, ny, nz], origin = [x, y, z] (m)
    [solver.fluids]     liquid / gas names, densities, viscosities, bubble and droplet
                        diameters, bubbly_below / droplets_above, gravity
    [[solver.obstacles]]    lower = [...], upper = [...]  (solid boxes, m)
    [[solver.inlets]]   face = "x-", lower/upper (optional box, m), liquid_velocity,
                        gas_velocity (m/s, into the domain), gas_fraction
    [[solver.outlets]]  face = "x+", lower/upper (optional), backflow_gas_fraction (optional)
    [solver.initial]    liquid_level (m, optional), gas_fraction, velocity = [u, v, w]
    [[solver.initial.gas_regions]]  lower, upper, gas_fraction
    [solver.numerics]   cfl, max_dt, pressure_rtol, pressure_maxiter
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from vfbubbles.core.frames import FACES

__all__ = [
    "Box",
    "DomainParams",
    "FluidParams",
    "GasRegion",
    "GridSolverParams",
    "InitialParams",
    "InletParams",
    "NumericsParams",
    "OutletParams",
    "params_from_dict",
]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box.

    Attributes:
        lower: Lower corner (x, y, z), m.
        upper: Upper corner (x, y, z), m, each component > the lower one.
    """

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]


@dataclass(frozen=True)
class DomainParams:
    """The uniform staggered (MAC) grid.

    Attributes:
        size: Domain edge lengths (Lx, Ly, Lz), m, each > 0.
        cells: Number of cells (nx, ny, nz), each >= 1 (one cell along an axis makes the run 2D).
        origin: Lower corner of the domain, m.
    """

    size: tuple[float, float, float]
    cells: tuple[int, int, int]
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def cell_size(self) -> tuple[float, float, float]:
        """Cell edge lengths, m."""
        return tuple(s / n for s, n in zip(self.size, self.cells, strict=True))  # type: ignore[return-value]


@dataclass(frozen=True)
class FluidParams:
    """The two phases, gravity and the bubbles' drag.

    Attributes:
        liquid_name: Name of the liquid phase (cache metadata).
        gas_name: Name of the gas phase.
        liquid_density: kg/m^3, > gas_density.
        gas_density: kg/m^3, > 0.
        liquid_viscosity: Dynamic viscosity of the liquid, Pa s, >= 0 (drag and momentum).
        gas_viscosity: Dynamic viscosity of the gas, Pa s, >= 0 (momentum).
        bubble_diameter: Bubble diameter in the Schiller-Naumann drag, m, > 0.
        droplet_diameter: Diameter of liquid droplets dispersed in gas (the gas-rich cells above
            a free surface, spray), m, > 0; their drag uses the gas's density and viscosity.
        bubbly_below: Gas fraction up to which the gas is dispersed as bubbles in the liquid, in
            [0, 1).
        droplets_above: Gas fraction from which the liquid is dispersed as droplets in the gas,
            in (bubbly_below, 1]; in between the slip is blended linearly (as OpenFOAM's
            ``linear`` blending of the two dispersed drag laws).
        gravity: Gravity vector, m/s^2; at most one non-zero component (the up axis is its axis).
    """

    liquid_name: str = "water"
    gas_name: str = "air"
    liquid_density: float = 1000.0
    gas_density: float = 1.2
    liquid_viscosity: float = 1.0e-3
    gas_viscosity: float = 1.8e-5
    bubble_diameter: float = 3.0e-3
    droplet_diameter: float = 1.0e-4
    bubbly_below: float = 0.3
    droplets_above: float = 0.7
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)


@dataclass(frozen=True)
class InletParams:
    """A region of a domain face where a mixture of prescribed composition enters.

    Attributes:
        face: Domain face, one of ``x-, x+, y-, y+, z-, z+``.
        region: The part of the face: the boundary faces whose centre has its two tangential
            coordinates inside the box (m; its extent along the normal is ignored), or None
            for the whole face.
        liquid_velocity: Normal liquid velocity into the domain, m/s.
        gas_velocity: Normal gas velocity into the domain, m/s.
        gas_fraction: Gas volume fraction of the entering mixture, in [0, 1]. The volumetric
            mixture flux is ``a u_g + (1 - a) u_l``, the gas flux ``a u_g`` (per m^2 of face).
    """

    face: str
    region: Box | None = None
    liquid_velocity: float = 0.0
    gas_velocity: float = 0.0
    gas_fraction: float = 0.0


@dataclass(frozen=True)
class OutletParams:
    """A region of a domain face held at hydrostatic pressure, where fluid leaves freely.

    Attributes:
        face: Domain face.
        region: The part of the face, or None for all of it.
        backflow_gas_fraction: Gas fraction of what flows back in, in [0, 1]; None: that of the
            cell at the outlet (zero gradient).
    """

    face: str
    region: Box | None = None
    backflow_gas_fraction: float | None = None


@dataclass(frozen=True)
class GasRegion:
    """A box of the initial state with its own gas fraction.

    Attributes:
        region: The box, m.
        gas_fraction: Gas volume fraction inside it, in [0, 1].
    """

    region: Box
    gas_fraction: float


@dataclass(frozen=True)
class InitialParams:
    """The state at t = 0.

    Attributes:
        liquid_level: Height of the free surface along the up axis (a coordinate, m); above it
            the domain holds gas (gas fraction 1). None: liquid everywhere.
        gas_fraction: Gas volume fraction of the liquid below the level, in [0, 1].
        velocity: Initial mixture velocity (made divergence-free by a projection), m/s.
        gas_regions: Boxes with their own gas fraction, applied last in order.
    """

    liquid_level: float | None = None
    gas_fraction: float = 0.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gas_regions: tuple[GasRegion, ...] = ()


@dataclass(frozen=True)
class NumericsParams:
    """Time stepping and the pressure solve.

    Attributes:
        cfl: Courant number of the gas transport (mixture plus slip velocity), in (0, 1]; <= 1
            keeps the gas fraction in [0, 1].
        max_dt: Largest time step, s, > 0.
        pressure_rtol: Relative residual of the pressure solve, in (0, 1e-3].
        pressure_maxiter: Most conjugate-gradient iterations of one pressure solve, >= 1.
    """

    cfl: float = 0.5
    max_dt: float = 0.01
    pressure_rtol: float = 1.0e-10
    pressure_maxiter: int = 500


@dataclass(frozen=True)
class GridSolverParams:
    """Everything the liquid-gas grid solver needs (SI units).

    Attributes:
        domain: The grid.
        fluids: Phases, gravity, drag.
        obstacles: Solid boxes, m (a cell is solid when its centre is inside one).
        inlets: Inflow regions.
        outlets: Outflow regions (their faces are ``open`` in the cache's grid).
        initial: The state at t = 0.
        numerics: Time stepping and pressure solve.
    """

    domain: DomainParams
    fluids: FluidParams = field(default_factory=FluidParams)
    obstacles: tuple[Box, ...] = ()
    inlets: tuple[InletParams, ...] = ()
    outlets: tuple[OutletParams, ...] = ()
    initial: InitialParams = field(default_factory=InitialParams)
    numerics: NumericsParams = field(default_factory=NumericsParams)

    def to_dict(self) -> dict:
        """Plain JSON-serialisable form (cache metadata, checkpoint identity)."""
        return json.loads(json.dumps(asdict(self)))

    @property
    def up_axis(self) -> int:
        """The axis of gravity (2 when there is none)."""
        g = self.fluids.gravity
        nz = [a for a in range(3) if g[a] != 0.0]
        return nz[0] if nz else 2


# -- construction from a dict ------------------------------------------------------------------


class _Reader:
    """Reads one table, recording consumed keys, raising ValueError naming where and the key."""

    def __init__(self, d: Any, where: str, prefix: str) -> None:
        self.where = where
        self.prefix = prefix
        if not isinstance(d, dict):
            self.fail("", d, "a table")
        self.d = d
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, value: Any, expected: str) -> None:
        key = self.key(name) if name else (self.prefix or "(table)")
        raise ValueError(f"{self.where}: {key}: got {value!r}, expected {expected}")

    def has(self, name: str) -> bool:
        return name in self.d

    def raw(self, name: str) -> Any:
        self.used.add(name)
        return self.d[name]

    def number(
        self,
        name: str,
        default: float | None,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        required: bool = False,
    ) -> float | None:
        if name not in self.d:
            if required:
                self.fail(name, None, "a number (required)")
            return default
        v = self.raw(name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            self.fail(name, v, "a finite number")
        v = float(v)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            self.fail(name, v, _range_text(lo, hi, lo_open))
        if hi is not None and v > hi:
            self.fail(name, v, _range_text(lo, hi, lo_open))
        return v

    def integer(self, name: str, default: int, lo: int) -> int:
        if name not in self.d:
            return default
        v = self.raw(name)
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(name, v, "an integer")
        if v < lo:
            self.fail(name, v, f"an integer >= {lo}")
        return int(v)

    def string(self, name: str, default: str, choices: tuple[str, ...] | None = None) -> str:
        if name not in self.d:
            return default
        v = self.raw(name)
        if not isinstance(v, str) or not v:
            self.fail(name, v, "a non-empty string")
        if choices is not None and v not in choices:
            self.fail(name, v, f"one of {list(choices)}")
        return v

    def vector(self, name: str, default: Any, integer: bool = False, positive: bool = False):
        if name not in self.d:
            if default is None:
                self.fail(name, None, "3 numbers (required)")
            return default
        v = self.raw(name)
        kind = "integers" if integer else "numbers"
        what = f"a list of 3 {kind}" + (" > 0" if positive else "")
        if not isinstance(v, list | tuple) or len(v) != 3:
            self.fail(name, v, what)
        for x in v:
            if isinstance(x, bool) or not isinstance(x, int | float):
                self.fail(name, v, what)
            if integer and not isinstance(x, int):
                self.fail(name, v, what)
            if not math.isfinite(x) or (positive and x <= 0):
                self.fail(name, v, what)
        return tuple(int(x) for x in v) if integer else tuple(float(x) for x in v)

    def table(self, name: str) -> _Reader:
        return _Reader(self.raw(name) if name in self.d else {}, self.where, self.key(name))

    def tables(self, name: str) -> list[_Reader]:
        if name not in self.d:
            return []
        v = self.raw(name)
        if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
            self.fail(name, v, "an array of tables ([[...]])")
        return [_Reader(t, self.where, f"{self.key(name)}[{i}]") for i, t in enumerate(v)]

    def done(self, allowed: tuple[str, ...]) -> None:
        for k in self.d:
            if k not in allowed:
                self.fail(k, self.d[k], f"no such key; known keys: {list(allowed)}")
            if k not in self.used:  # allowed but not read: a read of it was skipped
                self.used.add(k)


def _range_text(lo: float | None, hi: float | None, lo_open: bool) -> str:
    left = "(" if lo_open else "["
    if hi is None:
        return f"a number {'>' if lo_open else '>='} {lo}"
    return f"a number in {left}{lo}, {hi}]"


def _names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


def _box(r: _Reader, required: bool, flat: bool = False) -> Box | None:
    """The table's ``lower``/``upper`` box; ``flat`` allows zero thickness (face regions)."""
    if not (r.has("lower") or r.has("upper")):
        if required:
            r.fail("lower", None, "lower = [x, y, z] and upper = [x, y, z] (m)")
        return None
    lower = r.vector("lower", None)
    upper = r.vector("upper", None)
    if any((u < lo) if flat else (u <= lo) for lo, u in zip(lower, upper, strict=True)):
        rel = ">=" if flat else ">"
        r.fail("upper", list(upper), f"each component {rel} lower {list(lower)}")
    return Box(lower, upper)


def _domain(r: _Reader) -> DomainParams:
    size = r.vector("size", None, positive=True)
    cells = r.vector("cells", None, integer=True, positive=True)
    origin = r.vector("origin", (0.0, 0.0, 0.0))
    r.done(_names(DomainParams))
    return DomainParams(size, cells, origin)


def _fluids(r: _Reader) -> FluidParams:
    d = FluidParams()
    gas_density = r.number("gas_density", d.gas_density, 0.0, lo_open=True)
    liquid_density = r.number("liquid_density", d.liquid_density, 0.0, lo_open=True)
    if liquid_density <= gas_density:
        r.fail("liquid_density", liquid_density, f"a density > gas_density ({gas_density})")
    gravity = r.vector("gravity", d.gravity)
    if sum(1 for g in gravity if g != 0.0) > 1:
        r.fail("gravity", list(gravity), "a vector along one axis, e.g. [0, 0, -9.81]")
    out = FluidParams(
        liquid_name=r.string("liquid_name", d.liquid_name),
        gas_name=r.string("gas_name", d.gas_name),
        liquid_density=liquid_density,
        gas_density=gas_density,
        liquid_viscosity=r.number("liquid_viscosity", d.liquid_viscosity, 0.0),
        gas_viscosity=r.number("gas_viscosity", d.gas_viscosity, 0.0),
        bubble_diameter=r.number("bubble_diameter", d.bubble_diameter, 0.0, lo_open=True),
        droplet_diameter=r.number("droplet_diameter", d.droplet_diameter, 0.0, lo_open=True),
        bubbly_below=r.number("bubbly_below", d.bubbly_below, 0.0, 1.0),
        droplets_above=r.number("droplets_above", d.droplets_above, 0.0, 1.0),
        gravity=gravity,
    )
    if not out.bubbly_below < out.droplets_above:
        r.fail(
            "droplets_above", out.droplets_above, f"a fraction > bubbly_below ({out.bubbly_below})"
        )
    if out.liquid_name == out.gas_name:
        r.fail("gas_name", out.gas_name, "a name different from liquid_name")
    r.done(_names(FluidParams))
    return out


def _inlet(r: _Reader) -> InletParams:
    face = r.string("face", "", FACES)
    if not face:
        r.fail("face", None, f"one of {list(FACES)} (required)")
    out = InletParams(
        face=face,
        region=_box(r, False, flat=True),
        liquid_velocity=r.number("liquid_velocity", 0.0),
        gas_velocity=r.number("gas_velocity", 0.0),
        gas_fraction=r.number("gas_fraction", 0.0, 0.0, 1.0),
    )
    r.done(("face", "lower", "upper", "liquid_velocity", "gas_velocity", "gas_fraction"))
    return out


def _outlet(r: _Reader) -> OutletParams:
    face = r.string("face", "", FACES)
    if not face:
        r.fail("face", None, f"one of {list(FACES)} (required)")
    out = OutletParams(
        face=face,
        region=_box(r, False, flat=True),
        backflow_gas_fraction=r.number("backflow_gas_fraction", None, 0.0, 1.0),
    )
    r.done(("face", "lower", "upper", "backflow_gas_fraction"))
    return out


def _initial(r: _Reader) -> InitialParams:
    regions = []
    for t in r.tables("gas_regions"):
        box = _box(t, True)
        regions.append(GasRegion(box, t.number("gas_fraction", None, 0.0, 1.0, required=True)))
        t.done(("lower", "upper", "gas_fraction"))
    out = InitialParams(
        liquid_level=r.number("liquid_level", None),
        gas_fraction=r.number("gas_fraction", 0.0, 0.0, 1.0),
        velocity=r.vector("velocity", (0.0, 0.0, 0.0)),
        gas_regions=tuple(regions),
    )
    r.done(_names(InitialParams))
    return out


def _numerics(r: _Reader) -> NumericsParams:
    d = NumericsParams()
    out = NumericsParams(
        cfl=r.number("cfl", d.cfl, 0.0, 1.0, lo_open=True),
        max_dt=r.number("max_dt", d.max_dt, 0.0, lo_open=True),
        pressure_rtol=r.number("pressure_rtol", d.pressure_rtol, 0.0, 1e-3, lo_open=True),
        pressure_maxiter=r.integer("pressure_maxiter", d.pressure_maxiter, 1),
    )
    r.done(_names(NumericsParams))
    return out


def params_from_dict(d: dict, where: str) -> GridSolverParams:
    """Build ``GridSolverParams`` from a plain dict (a TOML ``[solver]`` table).

    Args:
        d: The table. ``domain`` (with ``size`` and ``cells``) is required; all else has defaults.
        where: Where the table came from (e.g. ``"pipe.toml [solver]"``), used in every message.

    Returns:
        The parameters.

    Raises:
        ValueError: For any unknown key, wrong type or out-of-range value, naming ``where``,
            the dotted key, the given value and what was expected.
    """
    r = _Reader(d, where, "")
    if not r.has("domain"):
        r.fail("domain", None, "a [domain] table with size = [Lx, Ly, Lz] and cells = [nx, ny, nz]")
    domain = _domain(r.table("domain"))
    fluids = _fluids(r.table("fluids"))
    obstacles = []
    for t in r.tables("obstacles"):
        obstacles.append(_box(t, True))
        t.done(("lower", "upper"))
    inlets = tuple(_inlet(t) for t in r.tables("inlets"))
    outlets = tuple(_outlet(t) for t in r.tables("outlets"))
    initial = _initial(r.table("initial"))
    numerics = _numerics(r.table("numerics"))
    r.done(("domain", "fluids", "obstacles", "inlets", "outlets", "initial", "numerics"))
    if inlets and not outlets:
        r.fail("outlets", [], "at least one outlet where inlets bring fluid in")
    return GridSolverParams(
        domain=domain,
        fluids=fluids,
        obstacles=tuple(obstacles),  # type: ignore[arg-type]
        inlets=inlets,
        outlets=outlets,
        initial=initial,
        numerics=numerics,
    )
