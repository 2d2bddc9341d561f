"""The pressure solvers of the SPH step, one per scheme, behind one small interface.

A :class:`PressureSolver` owns what its scheme needs beyond the particle state: how it finds
neighbours, how it makes the pressure and the non-pressure forces, and the step it allows. The
solver picks one at construction (``SphParams.pressure``; :func:`make_pressure_solver`):

* :class:`WcsphPressure`: weakly compressible SPH, Tait equation of state on Verlet lists, a
  step limited by the sound speed (this module);
* ``dfsph.DfsphPressure``: divergence-free SPH (Bender and Koschier 2015), pair rows found
  afresh every step, two Jacobi solves, a step limited by the flow speed only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

from vfbubbles.solvers.sph import kernels as K
from vfbubbles.solvers.sph.model import SphModel
from vfbubbles.solvers.sph.neighbours import NeighbourCache
from vfbubbles.solvers.sph.state import ParticleState

#: Tait exponent of the equation of state.
GAMMA = 7.0
#: The time step's force limit ``FORCE_DT sqrt(2r / a_max)`` and viscous limit
#: ``VISCOUS_DT (h/2)^2 / nu``.
FORCE_DT = 0.25
VISCOUS_DT = 0.125


class PressureSolver(Protocol):
    """One pressure scheme. ``lists`` is the neighbour cache the other kernels read."""

    lists: NeighbourCache

    def resized(self, order: np.ndarray | None) -> None:
        """Follow a re-ordering (``order``, the new order of the old rows) or, with None, an
        addition or removal of particles (the state is already remapped)."""

    def find_neighbours(self, reorder: Callable[[np.ndarray], None]) -> None:
        """Make the neighbour data of the current particles; ``reorder(order)`` re-orders the
        particles by cell where the scheme does so."""

    def csr_lists(self) -> NeighbourCache:
        """``lists``, made valid for the current particles (after :meth:`find_neighbours`)."""

    def advance_velocities(self, dt_cap: float | None, dt_last: float) -> tuple[float, np.ndarray]:
        """Pressure and non-pressure forces of one step (after :meth:`find_neighbours`).

        Args:
            dt_cap: Longest step allowed, s (None: no cap).
            dt_last: The last step, s.

        Returns:
            ``(dt, accel)``: the step, s, and the acceleration ((n, 3) m/s^2) that the
            integration still adds to the velocities.
        """

    def checkpoint(self) -> dict:
        """The scheme's part of ``SphSolver.state`` (arrays)."""

    def restore(self, st: dict) -> None:
        """Put back :meth:`checkpoint` (after ``resized(None)``)."""


def time_step(model: SphModel, s: ParticleState, sound: bool) -> float:
    """The adaptive step ``min(max_dt, cfl 2r / (c_max + v_max), FORCE_DT sqrt(2r / a_max),
    VISCOUS_DT (h/2)^2 / nu)``, at least ``min_dt``, s; without ``sound`` (DFSPH) ``c_max`` is
    left out."""
    p = model.params
    sp = p.spacing
    dt = p.max_dt
    if s.count:
        c = math.sqrt(float(s.c2.max())) if sound else 0.0
        v = math.sqrt(float(np.einsum("ij,ij->i", s.v, s.v).max()))
        a = math.sqrt(float(np.einsum("ij,ij->i", s.a, s.a).max()))
        if c + v > 0:
            dt = min(dt, p.cfl * sp / (c + v))
        if a > 0:
            dt = min(dt, FORCE_DT * math.sqrt(sp / a))
    hh = 0.5 * model.h
    if p.viscosity > 0:
        dt = min(dt, VISCOUS_DT * hh * hh / p.viscosity)
    return max(dt, p.min_dt)


def capped(dt: float, dt_cap: float | None) -> float:
    """``dt``, at most ``dt_cap`` where given, s."""
    return dt if dt_cap is None else min(dt, dt_cap)


def density_pressure(model: SphModel, s: ParticleState, lists: NeighbourCache, mixed: bool) -> None:
    """``kernels.density_pressure`` of the particles ``s`` on the CSR ``lists``: number density,
    Tait pressure, normals, inertial density, sound speed."""
    K.density_pressure(model.kind, model.h, model.vk, s.x, lists.offsets, lists.nbr,
                       model.boundary_x, lists.boffsets, lists.bnbr, model.boundary_volume,
                       s.stiffness, GAMMA, s.rest_density, s.n, s.p, s.normal, s.c2, s.inertia,
                       s.pn2, s.inv_n, mixed)  # fmt: skip


class WcsphPressure:
    """Weakly compressible SPH: Tait pressure on the relative number density, Verlet lists."""

    def __init__(self, model: SphModel, particles: ParticleState) -> None:
        self.model = model
        self.s = particles
        self.lists = NeighbourCache(model)

    def resized(self, order: np.ndarray | None) -> None:
        """Nothing of its own follows the particles."""

    def find_neighbours(self, reorder: Callable[[np.ndarray], None]) -> None:
        """The Verlet lists (``NeighbourCache.update_verlet``)."""
        self.lists.update_verlet(self.s, reorder)

    def csr_lists(self) -> NeighbourCache:
        """The Verlet lists."""
        return self.lists

    def advance_velocities(self, dt_cap: float | None, dt_last: float) -> tuple[float, np.ndarray]:
        """Density and pressure, the step (sound speed included), pressure, viscosity and
        gravity accelerations into ``a``."""
        m, s, nl = self.model, self.s, self.lists
        if s.count:
            density_pressure(m, s, nl, s.mixed())
        dt = capped(time_step(m, s, sound=True), dt_cap)
        if s.count:
            K.accelerations(m.kind, m.h, m.vk, s.nu, m.gravity, s.x, s.v, s.pn2, s.inv_n,
                            s.rest_density, s.inertia, nl.offsets, nl.nbr, m.boundary_x,
                            nl.boffsets, nl.bnbr, m.boundary_volume, s.a)  # fmt: skip
        return dt, s.a

    def checkpoint(self) -> dict:
        """Nothing: the lists are rebuilt after a restore."""
        return {}

    def restore(self, st: dict) -> None:
        """Nothing to restore."""
