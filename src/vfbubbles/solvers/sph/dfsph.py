"""Divergence-free SPH (Bender and Koschier 2015, as SPlisHSPlasH's ``TimeStepDFSPH``).

One step (:meth:`DfsphPressure.advance_velocities`, after :meth:`DfsphPressure.find_neighbours`):
one neighbour pass (each pair found and stored once, on a slab grid, ``rowgrid``) with the
number density and DFSPH factor, a divergence solve, the non-pressure accelerations
(viscosity, gravity), a step limited by the largest speed only (``cfl 2r / v_max``, no sound
speed), ``v += dt a``, a constant-density solve. Both solves are Jacobi iterations with
SPlisHSPlasH's iteration bounds and warm start, to ``SphParams.density_error`` and
``divergence_error``; the pair loops sum by fixed blocks of particles (:data:`DFSPH_BLOCKS`),
so no two threads write one place; mixtures keep the number-density formulation (the density
ratio is ``n_i``, so every particle is held at its rest volume; the pressure velocity change
ignores the particles' different rest densities).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vfbubbles.solvers.sph import dfsph_kernels as D
from vfbubbles.solvers.sph.model import SphModel
from vfbubbles.solvers.sph.neighbours import NeighbourCache
from vfbubbles.solvers.sph.pressure import capped, density_pressure, time_step
from vfbubbles.solvers.sph.rowgrid import RowGrid
from vfbubbles.solvers.sph.state import ParticleState

#: DFSPH solver settings (SPlisHSPlasH's defaults; the tolerances are ``SphParams``): iteration
#: bounds, and the fewest neighbours of a particle that takes part in the divergence solve.
DFSPH_MIN_ITER = 2
DFSPH_MAX_ITER = 100
DFSPH_MIN_ITER_V = 1
DFSPH_MAX_ITER_V = 50
DFSPH_MIN_NEIGHBOURS = 20
#: DFSPH re-orders the particles by cell every this many neighbour-list rebuilds.
DFSPH_REORDER_EVERY = 8
#: Initial room for fluid neighbours per particle in DFSPH's pair rows (grown when exceeded).
DFSPH_PAIR_CAP = 48
#: Extra room per particle when the pair rows grow.
DFSPH_PAIR_CAP_MARGIN = 8
#: DFSPH's pair loops run over this many fixed blocks of particles, each with its own
#: accumulator (``dfsph_kernels.dfsph_source``): race free, and independent of the thread count.
DFSPH_BLOCKS = 8


class DfsphFields:
    """DFSPH's own per-particle arrays (n particles, B = ``DFSPH_BLOCKS``), struct of arrays.

    Attributes:
        gsum: ``G_i = sum_j g_ij + sum_b psi_b grad_i W_ib``, (n, 3) float64, 1/m.
        gb: The wall part ``sum_b psi_b grad_i W_ib``, (n, 3) float64, 1/m.
        factor: DFSPH factor ``1 / (|G_i|^2 + sum_j |g_ij|^2)`` (0: out of the solve), (n,)
            float64, m^2.
        count: Neighbours (fluid and wall), (n,) int64.
        m: Pairs stored in the particle's row (``PairRows``), (n,) int64.
        kappa: The solve's current stiffness, (n,) float64, 1/s^2 (density) or 1/s
            (divergence).
        kappa_sum: The density solve's summed kappa (pressure for output), (n,) float64, 1/s^2.
        zero3: Zero acceleration (the velocities already hold the update), (n, 3) float64.
        kappa_ws: Warm start of the density solve: last step's summed kappa times dt^2, (n,)
            float64, 1.
        kappa_ws_v: Warm start of the divergence solve: summed kappa times dt, (n,) float64, 1.
        acc: The pair loops' accumulators (all zero between kernels), (B, n, 7) float64.
        div: ``Dn_i/Dt`` from the neighbour pass (the first divergence source), (n,) float64,
            1/s.
        block_lo: First particle of each block, (B + 1,) int64.
        block_bot, block_top: Particle range each block reaches through its pairs (set by the
            neighbour pass), (B,) int64.
    """

    def __init__(self, n: int) -> None:
        self.gsum = np.zeros((n, 3))
        self.gb = np.zeros((n, 3))
        self.factor = np.zeros(n)
        self.count = np.zeros(n, dtype=np.int64)
        self.m = np.zeros(n, dtype=np.int64)
        self.kappa = np.zeros(n)
        self.kappa_sum = np.zeros(n)
        self.zero3 = np.zeros((n, 3))
        self.kappa_ws = np.zeros(n)
        self.kappa_ws_v = np.zeros(n)
        self.acc = np.zeros((DFSPH_BLOCKS, n, 7))
        self.div = np.zeros(n)
        self.block_lo = (np.arange(DFSPH_BLOCKS + 1, dtype=np.int64) * n) // DFSPH_BLOCKS
        self.block_bot = self.block_lo[:-1].copy()
        self.block_top = self.block_lo[1:] - 1

    @property
    def blocks(self) -> D.Blocks:
        """The pair loops' block arguments ``(block_lo, block_bot, block_top, acc)``."""
        return D.Blocks(self.block_lo, self.block_bot, self.block_top, self.acc)


class PairRows:
    """Each pair within ``h`` once, at the end earlier in the grid's order.

    Attributes:
        cap: Room per particle (grown when a particle has more pairs).
        j: The other end of each pair, row ``i`` at ``i cap``, (n cap,) int32.
        grad: ``g_ij = V0 grad_i W_ij``, (n cap, 3) float32, 1/m.
        start: Row starts ``i cap``, (n + 1,) int64.
    """

    def __init__(self) -> None:
        self.cap = DFSPH_PAIR_CAP
        self.j = self.grad = self.start = None

    def room(self, n: int) -> None:
        """Rows of ``cap`` for ``n`` particles (kept while the size is right)."""
        if self.j is None or self.j.shape[0] != n * self.cap:
            self.j = np.zeros(n * self.cap, dtype=np.int32)
            self.grad = np.zeros((n * self.cap, 3), dtype=np.float32)


class DfsphPressure:
    """The DFSPH pressure solver (module docstring).

    Attributes:
        fields: Its per-particle arrays (:class:`DfsphFields`).
        rows: The pair rows (:class:`PairRows`).
        lists: CSR lists made from the rows when a step needs them (:meth:`csr_lists`).
        iterations: Iterations of the last constant-density and divergence solves.
    """

    def __init__(self, model: SphModel, particles: ParticleState) -> None:
        self.model = model
        self.s = particles
        self.lists = NeighbourCache(model)
        # the fused neighbour pass walks a slab grid of the walls
        self.boundary_rows = RowGrid.build(model.boundary_x, model.h)
        self.walls = D.Walls(
            self.boundary_rows.slabs(),
            model.boundary_volume[self.boundary_rows.order].copy(),
            self.boundary_rows.reach_mask(),
        )
        self.kernel = D.KernelConsts(model.kind, model.h, model.vk)
        self.rows = PairRows()
        self.fields = DfsphFields(particles.count)
        self.rebuilds = DFSPH_REORDER_EVERY  # list rebuilds since the last re-ordering
        self.csr_valid = False  # whether lists.offsets/nbr match the pair rows
        self.iterations = (0, 0)

    def resized(self, order: np.ndarray | None) -> None:
        """Fresh fields; the warm start follows a re-ordering and is cleared otherwise."""
        f = self.fields
        warm = None if order is None else (f.kappa_ws[order], f.kappa_ws_v[order])
        self.fields = DfsphFields(self.s.count)
        if warm is not None:
            self.fields.kappa_ws, self.fields.kappa_ws_v = warm

    def find_neighbours(self, reorder: Callable[[np.ndarray], None]) -> None:
        """The neighbour pass (``dfsph_kernels.dfsph_neighbours``): DFSPH's steps move particles
        about 0.4 spacings, past any useful skin, so the pairs within the support are found
        afresh every step (with the number density and the DFSPH factor, in one walk of a slab
        grid), and the particles re-ordered by cell every few steps."""
        m, s = self.model, self.s
        n = s.count
        grid = RowGrid.build(s.x, m.h)
        self.rebuilds += 1
        if self.rebuilds >= DFSPH_REORDER_EVERY and n:
            reorder(grid.order)  # cell order: neighbours near in memory
            grid.order = np.arange(n, dtype=np.int64)
            grid.points = s.x
            self.rebuilds = 0
        rank = np.empty(n, dtype=np.int64)
        rank[grid.order] = np.arange(n, dtype=np.int64)
        rows = self.rows
        fluid = D.FluidParticles(s.x, rank, s.v)
        slabs = grid.slabs()
        while True:
            f = self.fields
            cap = rows.cap
            rows.room(n)
            D.dfsph_neighbours(self.kernel, fluid, slabs, self.walls, f.blocks,
                               D.PairOut(cap, rows.j, rows.grad, f.m),
                               D.DensityOut(f.gsum, f.gb, f.factor, f.count, s.n, s.inv_n,
                                            f.div))  # fmt: skip
            most = int(f.m.max()) if n else 0
            if most <= cap:
                break
            rows.cap = most + DFSPH_PAIR_CAP_MARGIN  # a crowded particle: room for all, repeat
        rows.start = np.arange(n + 1, dtype=np.int64) * cap
        self.lists.valid = True
        self.csr_valid = False

    def csr_lists(self) -> NeighbourCache:
        """The CSR lists of the mixture, escape and drift kernels, from the pair rows (built
        only when a step needs them)."""
        nl = self.lists
        if self.csr_valid:
            return nl
        n = self.s.count
        nl.offsets = np.zeros(n + 1, dtype=np.int64)
        nl.nbr = np.empty(n + 2 * int(self.fields.m.sum()), dtype=np.int64)
        D.pairs_to_lists(self.rows.start, self.fields.m, self.rows.j, nl.offsets, nl.nbr)
        nl.query_boundary(self.s.x, self.model.h)
        self.csr_valid = True
        return nl

    def advance_velocities(self, dt_cap: float | None, dt_last: float) -> tuple[float, np.ndarray]:
        """One DFSPH step up to the positions (Bender and Koschier 2015, Algorithm 1;
        SPlisHSPlasH's order): divergence solve (with the last step's dt); non-pressure
        accelerations; the CFL step; ``v += dt a``; constant-density solve. The velocities then
        hold their update: the returned acceleration is zero."""
        m, s, f, rows = self.model, self.s, self.fields, self.rows
        p = m.params
        if s.count:
            mixed = s.mixed()
            if mixed:  # the smoothed-mixture inertia and the normals need the CSR lists
                density_pressure(m, s, self.csr_lists(), mixed)
            else:  # one phase: inertia is the rest density, no normals (no escape)
                s.inertia[:] = s.rest_density
                s.normal[:] = 0.0
            it_v = self._solve(False, dt_last, DFSPH_MIN_ITER_V, DFSPH_MAX_ITER_V,
                               p.divergence_error / dt_last)  # fmt: skip
            D.nonpressure_accelerations(m.h, s.nu, m.gravity, s.x, s.v, s.inv_n, s.rest_density,
                                        s.inertia, rows.start, f.m, rows.j, rows.grad,
                                        *f.blocks, s.a)  # fmt: skip
        dt = capped(time_step(m, s, sound=False), dt_cap)
        if s.count:
            D.add_scaled(dt, s.a, s.v)
            it_p = self._solve(True, dt, DFSPH_MIN_ITER, DFSPH_MAX_ITER, p.density_error)
            self.iterations = (it_p, it_v)
            # pressure for output and the mixture's pressure drift: kappa = p / (rho0 n^2)
            np.multiply(f.kappa_sum, s.rest_density, out=s.p)
            s.p *= s.n
            s.p *= s.n
        return dt, f.zero3

    def _solve(self, density: bool, dt: float, min_iter: int, max_iter: int, eta: float) -> int:
        """Jacobi iterations of the constant-density (``density``) or divergence solve until the
        mean source is at most ``eta`` (and at least ``min_iter`` of them); returns their number."""
        m, s, f, rows = self.model, self.s, self.fields, self.rows
        n = s.count
        kappa = f.kappa
        args = (s.n, rows.start, f.m, rows.j, rows.grad, f.gb, f.factor, f.count, s.v,
                *f.blocks, kappa)  # fmt: skip
        uargs = (dt, m.clamp_lo, m.clamp_hi, s.x, rows.start, f.m, rows.j, rows.grad, f.gsum,
                 kappa, *f.blocks, s.v)  # fmt: skip
        ws = f.kappa_ws if density else f.kappa_ws_v
        scale = dt * dt if density else dt
        # warm start (SPlisHSPlasH's): half the last step's kappa where the source is positive
        if density:
            D.dfsph_source(density, dt, DFSPH_MIN_NEIGHBOURS, *args)
            positive = kappa > 0.0
        else:  # the neighbour pass had the velocities of the divergence solve's first source
            positive = (f.div > 0.0) & (f.factor > 0.0)
            positive &= f.count >= DFSPH_MIN_NEIGHBOURS
        np.multiply(ws, (0.5 / scale) * positive, out=kappa)
        total = kappa.copy()
        D.dfsph_update(*uargs)
        err = D.dfsph_source(density, dt, DFSPH_MIN_NEIGHBOURS, *args) / n
        it = 0
        while it < max_iter and (it < min_iter or err > eta):
            total += kappa
            D.dfsph_update(*uargs)
            err = D.dfsph_source(density, dt, DFSPH_MIN_NEIGHBOURS, *args) / n
            it += 1
        np.multiply(total, scale, out=ws)
        if density:
            f.kappa_sum[:] = total
        return it

    def checkpoint(self) -> dict:
        """The solves' warm start and the re-ordering count."""
        return {
            "particle_kappa_ws": self.fields.kappa_ws,
            "particle_kappa_ws_v": self.fields.kappa_ws_v,
            "dfsph_rebuilds": np.array(self.rebuilds, dtype=np.int64),
        }

    def restore(self, st: dict) -> None:
        """Put back :meth:`checkpoint` (where the checkpoint has it)."""
        if "particle_kappa_ws" in st:
            self.fields.kappa_ws = np.array(st["particle_kappa_ws"], dtype=np.float64)
            self.fields.kappa_ws_v = np.array(st["particle_kappa_ws_v"], dtype=np.float64)
            self.rebuilds = int(st["dfsph_rebuilds"])
