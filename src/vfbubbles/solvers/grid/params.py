"""Typed parameters of the grid solver (absolute SI units) and their construction from a dict.

``params_from_dict`` builds them from a plain dict (a TOML ``[solver]`` table) through
:func:`vfbubbles.core.params.from_table`: the fields' types and :func:`~vfbubbles.core.params.param`
metadata (unit, bounds, choices) say what each key takes, each class's ``validate`` what ties its
fields together, and every unknown key, wrong type or out-of-range value is a ``ParamError`` (a
``ValueError``) that names where the table came from, the dotted key, what was given and what
was expected. Omitted keys take the defaults written here, once.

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
from dataclasses import asdict, dataclass, field

from vfbubbles.core.failures import check_cells
from vfbubbles.core.frames import FACES
from vfbubbles.core.params import ParamError, from_table, param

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


def _nonempty(v: str) -> str | None:
    return None if v else "a non-empty string"


@dataclass(frozen=True)
class Box:
    """An axis-aligned box.

    Attributes:
        lower: Lower corner (x, y, z), m.
        upper: Upper corner (x, y, z), m, each component > the lower one.
    """

    lower: tuple[float, float, float] = param(unit="m")
    upper: tuple[float, float, float] = param(unit="m")

    def problem(self, key: str, flat: bool = False) -> ParamError | None:
        """The error of a box whose ``upper`` is not above ``lower`` (``flat``: not below), or None.

        Args:
            key: Dotted key of the box's table, named in the error.
            flat: Whether a zero thickness is allowed (the regions of a domain face).
        """
        if any(
            (u < lo) if flat else (u <= lo) for lo, u in zip(self.lower, self.upper, strict=True)
        ):
            rel = ">=" if flat else ">"
            upper = f"{key}.upper" if key else "upper"
            return ParamError(
                upper, list(self.upper), f"each component {rel} lower {list(self.lower)}"
            )
        return None


@dataclass(frozen=True)
class DomainParams:
    """The uniform staggered (MAC) grid.

    Attributes:
        size: Domain edge lengths (Lx, Ly, Lz), m, each > 0.
        cells: Number of cells (nx, ny, nz), each >= 1 (one cell along an axis makes the run 2D).
        origin: Lower corner of the domain, m.
    """

    size: tuple[float, float, float] = param(unit="m", bounds="> 0")
    cells: tuple[int, int, int] = param(bounds=">= 1")
    origin: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="m")

    def validate(self) -> None:
        # a typo in ``cells`` is refused before anything is allocated (``SizeError``, exit 6)
        check_cells(math.prod(float(n) for n in self.cells), f"cells = {list(self.cells)}")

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

    liquid_name: str = param("water", check=_nonempty)
    gas_name: str = param("air", check=_nonempty)
    liquid_density: float = param(1000.0, unit="kg/m^3", bounds="> 0")
    gas_density: float = param(1.2, unit="kg/m^3", bounds="> 0")
    liquid_viscosity: float = param(1.0e-3, unit="Pa s", bounds=">= 0")
    gas_viscosity: float = param(1.8e-5, unit="Pa s", bounds=">= 0")
    bubble_diameter: float = param(3.0e-3, unit="m", bounds="> 0")
    droplet_diameter: float = param(1.0e-4, unit="m", bounds="> 0")
    bubbly_below: float = param(0.3, bounds="[0, 1]")
    droplets_above: float = param(0.7, bounds="[0, 1]")
    gravity: tuple[float, float, float] = param((0.0, 0.0, -9.81), unit="m/s^2")

    def validate(self) -> None:
        """Refuse a liquid not denser than the gas, tilted gravity, crossed blending, one name."""
        if self.liquid_density <= self.gas_density:
            raise ParamError("liquid_density", self.liquid_density,
                             f"a density > gas_density ({self.gas_density})")  # fmt: skip
        if sum(1 for g in self.gravity if g != 0.0) > 1:
            raise ParamError("gravity", list(self.gravity),
                             "a vector along one axis, e.g. [0, 0, -9.81]")  # fmt: skip
        if not self.bubbly_below < self.droplets_above:
            raise ParamError("droplets_above", self.droplets_above,
                             f"a fraction > bubbly_below ({self.bubbly_below})")  # fmt: skip
        if self.liquid_name == self.gas_name:
            raise ParamError("gas_name", self.gas_name, "a name different from liquid_name")


def _check_face_region(region: Box | None) -> None:
    """Raise the error of a face region whose upper corner is below its lower one."""
    err = None if region is None else region.problem("", flat=True)
    if err is not None:
        raise err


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

    face: str = param(choices=FACES)
    region: Box | None = param(None, inline=True)  # noqa: RUF009 (param is a field)
    liquid_velocity: float = param(0.0, unit="m/s")
    gas_velocity: float = param(0.0, unit="m/s")
    gas_fraction: float = param(0.0, bounds="[0, 1]")

    def validate(self) -> None:
        """Refuse a region whose upper corner is below its lower one."""
        _check_face_region(self.region)


@dataclass(frozen=True)
class OutletParams:
    """A region of a domain face held at hydrostatic pressure, where fluid leaves freely.

    Attributes:
        face: Domain face.
        region: The part of the face, or None for all of it.
        backflow_gas_fraction: Gas fraction of what flows back in, in [0, 1]; None: that of the
            cell at the outlet (zero gradient).
    """

    face: str = param(choices=FACES)
    region: Box | None = param(None, inline=True)  # noqa: RUF009 (param is a field)
    backflow_gas_fraction: float | None = param(None, bounds="[0, 1]")

    def validate(self) -> None:
        """Refuse a region whose upper corner is below its lower one."""
        _check_face_region(self.region)


@dataclass(frozen=True)
class GasRegion:
    """A box of the initial state with its own gas fraction.

    Attributes:
        region: The box, m.
        gas_fraction: Gas volume fraction inside it, in [0, 1].
    """

    region: Box = param(inline=True)  # noqa: RUF009 (param is a field)
    gas_fraction: float = param(bounds="[0, 1]")

    def validate(self) -> None:
        """Refuse a box of no volume."""
        err = self.region.problem("")
        if err is not None:
            raise err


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

    liquid_level: float | None = param(None, unit="m")
    gas_fraction: float = param(0.0, bounds="[0, 1]")
    velocity: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="m/s")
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

    cfl: float = param(0.5, bounds="(0, 1]")
    max_dt: float = param(0.01, unit="s", bounds="> 0")
    pressure_rtol: float = param(1.0e-10, bounds="(0, 1e-3]")
    pressure_maxiter: int = param(500, bounds=">= 1")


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

    def validate(self) -> None:
        """Refuse obstacles of no volume and inlets with no outlet."""
        for i, box in enumerate(self.obstacles):
            err = box.problem(f"obstacles[{i}]")
            if err is not None:
                raise err
        if self.inlets and not self.outlets:
            raise ParamError("outlets", [], "at least one outlet where inlets bring fluid in")


def params_from_dict(d: dict, where: str) -> GridSolverParams:
    """Build ``GridSolverParams`` from a plain dict (a TOML ``[solver]`` table).

    Args:
        d: The table. ``domain`` (with ``size`` and ``cells``) is required; all else has defaults.
        where: Where the table came from (e.g. ``"pipe.toml [solver]"``), used in every message.

    Returns:
        The parameters.

    Raises:
        ParamError: (a ``ValueError``) for any unknown key, wrong type or out-of-range value,
            naming ``where``, the dotted key, the given value and what was expected.
    """
    return from_table(GridSolverParams, d, where)
