"""The SPH solver's fixed model data: kernel, volumes, phases, gravity, box and walls.

Everything here follows from ``SphParams`` once, at construction (``params`` itself is swapped
for a quieter copy while the initial fluid settles, ``SphSolver.settle``).
"""

from __future__ import annotations

import math

import numpy as np

from vfbubbles.core import sph
from vfbubbles.solvers.sph import kernels as K
from vfbubbles.solvers.sph.boundary import boundary_particles
from vfbubbles.solvers.sph.params import SphParams
from vfbubbles.solvers.sph.state import ParticleState

#: Verlet skin of the neighbour lists as a fraction of the support radius h.
SKIN = 0.15


def lattice_number_density(kind: int, spacing: float, h: float, volume: float) -> float:
    """``V0 sum_j W(x_i - x_j)`` over a cubic lattice of the given spacing (the rest value).

    Kernel sums are divided by it, so a particle inside the initial lattice has the relative
    number density 1 exactly (the lattice error of the kernel, a few per cent at ``h = 2``
    spacings, does not become a rest pressure).
    """
    m = math.ceil(h / spacing) + 1
    g = np.arange(-m, m + 1) * spacing
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return float(volume * sph.kernel(np.linalg.norm(x, axis=1), h, kind).sum())


class SphModel:
    """The fixed data of one run.

    Attributes:
        params: The parameters.
        kind: Kernel code (``core.sph.kernel_code``).
        h: Support radius, m.
        v0: Particle volume ``(2r)^3``, m^3.
        vk: Kernel volume: ``v0`` over the lattice's kernel sum (a particle inside the initial
            lattice has ``n = 1``), m^3.
        phase_density: Rest density of each phase, (K,) float64, kg/m^3.
        ig: Index of the gas phase.
        rho_ref: Densest liquid's rest density (the Tait stiffness' reference), kg/m^3.
        gravity: (3,) float64, m/s^2.
        up: Unit vector against gravity (z without gravity), (3,) float64.
        box_lo, box_hi: Domain box corners, (3,) float64, m.
        clamp_lo, clamp_hi: The box a radius inwards: particle centres stay in it (a particle
            without pressure, a splash with n < 1, gets no wall force), (3,) float64, m.
        boundary_x: Wall particles, (m, 3) float64, m.
        boundary_volume: Their volumes (each the lattice volume ``vk``, as a fluid particle),
            (m,) float64, m^3.
        boundary_grid: ``core.sph.CellGrid`` of the walls (cells ``h (1 + SKIN)``), or None.
    """

    def __init__(self, params: SphParams) -> None:
        p = params
        self.params = p
        self.kind = sph.kernel_code(p.kernel)
        self.h = p.support
        self.v0 = p.particle_volume
        self.vk = self.v0 / lattice_number_density(self.kind, p.spacing, self.h, self.v0)
        self.phase_density = np.asarray(p.phases.rest_density, dtype=np.float64)
        self.ig = p.gas_index
        liquids = [k for k in range(len(p.phases.names)) if k != self.ig]
        self.rho_ref = float(self.phase_density[liquids].max())
        self.gravity = np.asarray(p.gravity, dtype=np.float64)
        gn = float(np.linalg.norm(self.gravity))
        self.up = -self.gravity / gn if gn > 0 else np.array([0.0, 0.0, 1.0])
        self.box_lo = np.asarray(p.domain.lo, dtype=np.float64)
        self.box_hi = np.asarray(p.domain.hi, dtype=np.float64)
        self.clamp_lo = self.box_lo + p.particle_radius
        self.clamp_hi = self.box_hi - p.particle_radius
        self.boundary_x = boundary_particles(p)
        # boundary particles continue the fluid's lattice at least a support deep: each stands
        # for the lattice volume, like a fluid particle
        self.boundary_volume = np.full(self.boundary_x.shape[0], self.vk)
        if self.boundary_x.shape[0]:
            self.boundary_grid = sph.CellGrid.build(self.boundary_x, self.h * (1 + SKIN))
        else:
            self.boundary_grid = None

    @property
    def n_phases(self) -> int:
        """Number of phases ``K``."""
        return len(self.params.phases.names)

    def update_rest_properties(self, s: ParticleState) -> None:
        """Rest density, Tait stiffness and viscosity of each particle from its fractions."""
        p = self.params
        K.mixture_rest_density(s.alpha, self.phase_density, s.rest_density)
        b = p.sound_speed**2 * self.rho_ref
        ag = s.alpha[:, self.ig]
        s.stiffness[:] = b * (1.0 - ag * (1.0 - p.gas_stiffness))
        s.nu[:] = p.viscosity * (1.0 - ag * (1.0 - p.gas_viscosity))
