"""The data model: uniform grids, grid frames and particle frames (struct-of-arrays).

Grid arrays are indexed ``[ix, iy, iz]`` in C order, so the linear cell index is
``(ix * ny + iy) * nz + iz``. Values are cell centred: cell ``(ix, iy, iz)`` has its centre at
``origin + (i + 0.5) * cell_size``. Everything is in SI units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from vfbubbles.core.phases import Phases, gas_mass_fraction_two_phase

FACES = ("x-", "x+", "y-", "y+", "z-", "z+")


class Boundary(StrEnum):
    """What a bubble meets at a face of the domain."""

    WALL = "wall"  # the bubble is held inside the domain
    OPEN = "open"  # the bubble leaves the domain, is deleted and counted as outflow


class FrameError(ValueError):
    """Bad input data: the message names the source, frame, field and what was expected."""


@dataclass(frozen=True)
class UniformGrid:
    """A uniform axis-aligned grid of cells.

    Attributes:
        origin: Lower corner of the domain, shape (3,), float64, m.
        cell_size: Cell edge lengths along x, y, z, shape (3,), float64, m, all > 0.
        shape: Number of cells along x, y, z, tuple of 3 int >= 1.
        boundary: Kind of each face ``x-, x+, y-, y+, z-, z+`` (see ``Boundary``); walls by default.
    """

    origin: np.ndarray
    cell_size: np.ndarray
    shape: tuple[int, int, int]
    boundary: dict[str, Boundary] = field(
        default_factory=lambda: dict.fromkeys(FACES, Boundary.WALL)
    )

    def __post_init__(self) -> None:
        origin = np.asarray(self.origin, dtype=np.float64).reshape(-1)
        size = np.asarray(self.cell_size, dtype=np.float64).reshape(-1)
        if size.size == 1:
            size = np.repeat(size, 3)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "cell_size", size)
        object.__setattr__(self, "shape", tuple(int(n) for n in self.shape))
        if origin.shape != (3,) or not np.all(np.isfinite(origin)):
            raise FrameError(f"grid: origin must be 3 finite numbers, got {origin.tolist()}")
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise FrameError(f"grid: cell_size must be 3 finite numbers > 0, got {size.tolist()}")
        if len(self.shape) != 3 or min(self.shape) < 1:
            raise FrameError(f"grid: shape must be 3 integers >= 1, got {list(self.shape)}")
        bnd = dict.fromkeys(FACES, Boundary.WALL)
        for face, kind in dict(self.boundary).items():
            if face not in FACES:
                raise FrameError(f"grid: unknown face {face!r}, expected one of {list(FACES)}")
            try:
                bnd[face] = Boundary(kind)
            except ValueError:
                raise FrameError(
                    f"grid: face {face} has boundary {kind!r}, expected one of "
                    f"{[b.value for b in Boundary]}"
                ) from None
        object.__setattr__(self, "boundary", bnd)

    @property
    def n_cells(self) -> int:
        """Total number of cells."""
        return self.shape[0] * self.shape[1] * self.shape[2]

    @property
    def cell_volume(self) -> float:
        """Volume of one cell, m^3."""
        return float(np.prod(self.cell_size))

    @property
    def upper(self) -> np.ndarray:
        """Upper corner of the domain, shape (3,), m."""
        return self.origin + self.cell_size * np.asarray(self.shape)

    @property
    def open_faces(self) -> np.ndarray:
        """Open flag per face in ``FACES`` order, shape (6,), bool."""
        return np.array([self.boundary[f] == Boundary.OPEN for f in FACES])

    def cell_centres(self) -> np.ndarray:
        """Cell centres, shape (nx, ny, nz, 3), float64, m."""
        axes = [
            self.origin[a] + (np.arange(self.shape[a]) + 0.5) * self.cell_size[a] for a in range(3)
        ]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    def to_dict(self) -> dict:
        """JSON-serialisable form (used in cache metadata)."""
        return {
            "origin": self.origin.tolist(),
            "cell_size": self.cell_size.tolist(),
            "shape": list(self.shape),
            "boundary": {f: str(b) for f, b in self.boundary.items()},
        }

    @classmethod
    def from_dict(cls, d: dict) -> UniformGrid:
        """Inverse of :meth:`to_dict`."""
        return cls(d["origin"], d["cell_size"], tuple(d["shape"]), d.get("boundary", {}))


def _check_field(
    where: str, name: str, a: np.ndarray, shape: tuple, lo: float | None, hi: float | None
) -> np.ndarray:
    """Return ``a`` as float64 after checking its shape, finiteness and range."""
    a = np.asarray(a)
    if a.shape != shape:
        raise FrameError(f"{where}: field {name} has shape {a.shape}, expected {shape}")
    a = a.astype(np.float64, copy=False)
    bad = ~np.isfinite(a)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise FrameError(
            f"{where}: field {name} has {int(bad.sum())} non-finite values (first at index {first})"
        )
    tol = 1e-9
    if lo is not None and hi is not None:
        out = (a < lo - tol) | (a > hi + tol)
        if out.any():
            first = tuple(int(i) for i in np.argwhere(out)[0])
            raise FrameError(
                f"{where}: field {name} has {int(out.sum())} values outside [{lo}, {hi}] "
                f"(range {a.min():.6g} .. {a.max():.6g}, first at index {first})"
            )
        a = np.clip(a, lo, hi)
    return a


@dataclass
class GridFrame:
    """One stored time of a grid (Eulerian) simulation.

    Attributes:
        time: Simulation time of the frame, s.
        cell_alpha_g: Gas volume fraction per cell, shape (nx, ny, nz), float64, in [0, 1].
        cell_c_g: Gas mass fraction per cell, shape (nx, ny, nz), float64, in [0, 1].
        cell_u_liquid: Liquid (or mixture) velocity per cell centre, shape (nx, ny, nz, 3), float64, m/s.
        cell_u_gas: Gas velocity per cell centre, shape (nx, ny, nz, 3), float64, m/s, or None when
            the simulation has a single velocity.
        cell_solid: Solid (obstacle) flag per cell, shape (nx, ny, nz), bool, or None for no solids.
        cell_diameter: Mean diameter of the gas's dispersed bubbles per cell, shape (nx, ny, nz),
            float64, m (OpenFOAM's ``d.<gas>`` of IATE and population-balance models), or None
            when the source has none. Read by the bubble model's size law.
        clipped_cells: Cells of this frame whose fractions the reader clipped into [0, 1] or
            renormalised to sum 1 (solver round-off within the tolerance); 0 for none.
    """

    time: float
    cell_alpha_g: np.ndarray
    cell_c_g: np.ndarray
    cell_u_liquid: np.ndarray
    cell_u_gas: np.ndarray | None = None
    cell_solid: np.ndarray | None = None
    cell_diameter: np.ndarray | None = None
    clipped_cells: int = 0

    @classmethod
    def from_densities(
        cls,
        time: float,
        cell_alpha_g: np.ndarray,
        liquid_density: np.ndarray | float,
        gas_density: np.ndarray | float,
        cell_u_liquid: np.ndarray,
        cell_u_gas: np.ndarray | None = None,
        cell_solid: np.ndarray | None = None,
    ) -> GridFrame:
        """A frame whose gas mass fraction is derived from phase densities (scalars or per cell)."""
        c_g = gas_mass_fraction_two_phase(cell_alpha_g, liquid_density, gas_density)
        return cls(time, cell_alpha_g, c_g, cell_u_liquid, cell_u_gas, cell_solid)

    def validated(self, grid: UniformGrid, where: str = "frame") -> GridFrame:
        """A copy with float64 arrays, after checking shapes, NaNs and ranges against ``grid``.

        Raises:
            FrameError: naming ``where`` (source and frame), the field and what was expected.
        """
        s = grid.shape
        if not np.isfinite(self.time):
            raise FrameError(f"{where}: time is {self.time}, expected a finite number of seconds")
        solid = None
        if self.cell_solid is not None:
            solid = np.asarray(self.cell_solid)
            if solid.shape != s:
                raise FrameError(f"{where}: field cell_solid has shape {solid.shape}, expected {s}")
            solid = solid.astype(bool, copy=False)
        return GridFrame(
            time=float(self.time),
            cell_alpha_g=_check_field(where, "cell_alpha_g", self.cell_alpha_g, s, 0.0, 1.0),
            cell_c_g=_check_field(where, "cell_c_g", self.cell_c_g, s, 0.0, 1.0),
            cell_u_liquid=_check_field(
                where, "cell_u_liquid", self.cell_u_liquid, (*s, 3), None, None
            ),
            cell_u_gas=None
            if self.cell_u_gas is None
            else _check_field(where, "cell_u_gas", self.cell_u_gas, (*s, 3), None, None),
            cell_solid=solid,
            cell_diameter=None
            if self.cell_diameter is None
            else _check_field(where, "cell_diameter", self.cell_diameter, s, None, None),
            clipped_cells=int(self.clipped_cells),
        )


@dataclass
class ParticleFrame:
    """One stored time of a particle (SPH) simulation. The Lagrangian bubble model reads it.

    Attributes:
        time: Simulation time of the frame, s.
        particle_id: Stable particle id, shape (n,), int64, unique within the frame.
        particle_x: Positions, shape (n, 3), float64, m.
        particle_v: Mixture (or liquid) velocities, shape (n, 3), float64, m/s.
        particle_alpha: Volume fraction of each phase, shape (n, K), float64, rows summing to 1.
        particle_mass: Mass, shape (n,), float64, kg.
        particle_rest_density: Current mixture rest density ``sum_k alpha_k rho_k``, shape (n,),
            float64, kg/m^3.
        smoothing_length: SPH kernel support radius h, m.
        particle_v_gas: Gas-phase velocities, shape (n, 3), float64, m/s, or None.
    """

    time: float
    particle_id: np.ndarray
    particle_x: np.ndarray
    particle_v: np.ndarray
    particle_alpha: np.ndarray
    particle_mass: np.ndarray
    particle_rest_density: np.ndarray
    smoothing_length: float
    particle_v_gas: np.ndarray | None = None

    @property
    def n_particles(self) -> int:
        """Number of particles."""
        return int(np.asarray(self.particle_id).shape[0])

    def particle_volume(self) -> np.ndarray:
        """Particle volume ``V_i = m_i / rho0_i``, shape (n,), m^3 (paper Sec. 4.1)."""
        return np.asarray(self.particle_mass) / np.asarray(self.particle_rest_density)

    def validated(self, phases: Phases, where: str = "frame") -> ParticleFrame:
        """A copy with checked shapes, finiteness, fraction ranges and unique ids."""
        n = self.n_particles
        k = len(phases.names)
        ids = np.asarray(self.particle_id)
        if ids.shape != (n,) or not np.issubdtype(ids.dtype, np.integer):
            raise FrameError(
                f"{where}: field particle_id must be ({n},) integers, got {ids.dtype} {ids.shape}"
            )
        if np.unique(ids).size != n:
            raise FrameError(
                f"{where}: field particle_id has {n - np.unique(ids).size} repeated ids"
            )
        if not (np.isfinite(self.smoothing_length) and self.smoothing_length > 0):
            raise FrameError(
                f"{where}: smoothing_length is {self.smoothing_length}, expected > 0 m"
            )
        alpha = _check_field(where, "particle_alpha", self.particle_alpha, (n, k), 0.0, 1.0)
        sums = alpha.sum(axis=1)
        off = np.abs(sums - 1.0) > 1e-6
        if off.any():
            raise FrameError(
                f"{where}: field particle_alpha has {int(off.sum())} rows not summing to 1 "
                f"(first at particle {int(np.argmax(off))}: {sums[np.argmax(off)]:.6g})"
            )
        mass = _check_field(where, "particle_mass", self.particle_mass, (n,), None, None)
        rho = _check_field(
            where, "particle_rest_density", self.particle_rest_density, (n,), None, None
        )
        for name, arr in (("particle_mass", mass), ("particle_rest_density", rho)):
            if np.any(arr <= 0):
                raise FrameError(f"{where}: field {name} has {int((arr <= 0).sum())} values <= 0")
        return ParticleFrame(
            time=float(self.time),
            particle_id=ids.astype(np.int64, copy=False),
            particle_x=_check_field(where, "particle_x", self.particle_x, (n, 3), None, None),
            particle_v=_check_field(where, "particle_v", self.particle_v, (n, 3), None, None),
            particle_alpha=alpha,
            particle_mass=mass,
            particle_rest_density=rho,
            smoothing_length=float(self.smoothing_length),
            particle_v_gas=None
            if self.particle_v_gas is None
            else _check_field(where, "particle_v_gas", self.particle_v_gas, (n, 3), None, None),
        )
