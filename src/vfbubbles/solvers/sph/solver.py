"""The mixture-model SPH solver: state (struct of arrays) and the time step.

One step (weakly compressible SPH, symplectic Euler, adaptive time step):

1. neighbour lists (cell grid of ``vfbubbles.sph``; radius ``h + skin``, rebuilt when a particle
   has moved half the skin, particles then re-ordered by cell for memory locality);
2. number density, Tait pressure, surface normal (``kernels.density_pressure``);
3. the time step ``dt = min(max_dt, cfl 2r / (c_max + v_max), 0.25 sqrt(2r / a_max),
   0.125 (h/2)^2 / nu)`` (``c_max`` the largest sound speed present: the gas
   phase is ``sqrt(gas_stiffness rho_liquid / rho_gas)`` times faster than the liquid);
4. pressure, viscosity and gravity accelerations;
5. mixture model (when more than one phase is present): drift velocities and the limited,
   conservative fraction fluxes (``kernels.drift_velocities``, ``fraction_*``), on a longer
   step of their own (``_mixture_dt``: every few acoustic steps, and at every frame); reactions;
   masses and rest densities follow the fractions;
6. integration (particle centres kept a radius inside the domain box);
7. escape of gas at the free surface; gas emission from nozzles.

With ``SphParams.pressure = "dfsph"`` the step is divergence-free SPH instead (Bender and
Koschier 2015, as SPlisHSPlasH's ``TimeStepDFSPH``; :meth:`SphSolver._step_dfsph`,
``dfsph_kernels``): one neighbour pass (each pair found and stored once, on a slab grid,
``rowgrid``) with the number density and DFSPH factor, a divergence solve, the non-pressure
accelerations (viscosity, gravity), a step limited by the largest speed only
(``cfl 2r / v_max``, no sound speed), a constant-density solve, then steps 5 to 7 as above.
Both solves are Jacobi iterations with SPlisHSPlasH's iteration bounds and warm start, to
``SphParams.density_error`` and ``divergence_error``; the pair loops sum by fixed blocks of
particles (``DFSPH_BLOCKS``), so no two threads write one place; mixtures keep
the number-density formulation (the density ratio is ``n_i``, so every particle is held at its
rest volume; the pressure velocity change ignores the particles' different rest densities).

Every fluid particle has the same volume ``V0 = (2r)^3``; its mass is ``V0 rho0_i`` with
``rho0_i = sum_k alpha_ki rho_k``. Phase volumes ``V0 sum_i alpha_ki`` change only by sources
(nozzles, reactions) and escape, all counted.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from vfbubbles.core import sph
from vfbubbles.core.frames import ParticleFrame
from vfbubbles.solvers.sph import dfsph_kernels as D
from vfbubbles.solvers.sph import kernels as K
from vfbubbles.solvers.sph.boundary import boundary_particles, inside_solids
from vfbubbles.solvers.sph.params import SphParams, validate
from vfbubbles.solvers.sph.rowgrid import RowGrid

#: Tait exponent of the equation of state.
GAMMA = 7.0
#: Verlet skin of the neighbour lists as a fraction of the support radius h.
SKIN = 0.15
#: Random candidate points per emitted particle, and the smallest gap to other particles at which
#: a nozzle emits (a fraction of the spacing 2r; the pressure then makes room).
EMIT_CANDIDATES = 16
#: Fewer fluid particles than this run the kernels on one thread.
PARALLEL_MIN = 16000
EMIT_MIN_GAP = 0.5
#: Time constant of the velocity damping while the initial fluid settles (``settle``), s.
SETTLE_DAMPING_TIME = 0.02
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
#: DFSPH's pair loops run over this many fixed blocks of particles, each with its own
#: accumulator (``dfsph_kernels.dfsph_source``): race free, and independent of the thread count.
DFSPH_BLOCKS = 8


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


class SphSolver:
    """Mixture-model multi-fluid SPH (see the module docstring).

    Args:
        params: The parameters.

    Attributes:
        params: The parameters.
        time: Simulated time, s.
        n_steps: Steps taken.
        gas_injected_m3: Gas volume emitted by nozzles, m^3.
        gas_produced_m3: Gas volume made by reactions, m^3.
        gas_escaped_m3: Gas volume escaped at the free surface, m^3.
        gas_initial_m3: Gas volume in the initial fluid blocks, m^3.
        particle_id: (n,) int64.  particle_x: (n, 3) m.  particle_v: (n, 3) m/s.
        particle_alpha: (n, K) 1.  particle_rest_density: (n,) kg/m^3.  particle_a: (n, 3) m/s^2.
        particle_drift: (n, K, 3) m/s, drift of each phase relative to ``particle_v``.
        particle_n: (n,) relative number density.  particle_p: (n,) Pa.
        boundary_x: (m, 3) m.  boundary_volume: (m,) m^3.
    """

    def __init__(self, params: SphParams, settle: bool = True) -> None:
        validate(params)
        self.params = params
        p = params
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
        # particle centres stay a radius inside the box, as on the initial lattice: a particle
        # without pressure (a splash, n < 1) gets no wall force and would else reach the wall
        self.clamp_lo = self.box_lo + p.particle_radius
        self.clamp_hi = self.box_hi - p.particle_radius
        self.rng = np.random.default_rng(p.seed)
        self.time = 0.0
        self.n_steps = 0
        self.gas_injected_m3 = 0.0
        self.gas_produced_m3 = 0.0
        self.gas_escaped_m3 = 0.0
        self.nozzle_owed = np.zeros(len(p.nozzles))
        self._rebuilds = DFSPH_REORDER_EVERY  # list rebuilds since the last re-ordering
        self._csr_valid = False  # DFSPH: whether offsets/nbr match the pair rows
        self._init_boundary()
        self._init_fluid()
        self.gas_initial_m3 = self.gas_volume_m3()
        self._dt_last = p.max_dt
        self._mix_dt = 0.0
        #: Iterations of the last DFSPH constant-density and divergence solves.
        self.dfsph_iterations = (0, 0)
        if settle and p.settle_time > 0:
            self.settle(p.settle_time)

    # -- setup ---------------------------------------------------------------------------------

    def _init_boundary(self) -> None:
        p = self.params
        self.boundary_x = boundary_particles(p)
        # boundary particles continue the fluid's lattice at least a support deep: each stands
        # for the lattice volume, like a fluid particle
        self.boundary_volume = np.full(self.boundary_x.shape[0], self.vk)
        if self.boundary_x.shape[0]:
            self.boundary_grid = sph.CellGrid.build(self.boundary_x, self.h * (1 + SKIN))
        else:
            self.boundary_grid = None
        if p.pressure == "dfsph":  # the fused DFSPH pass walks a slab grid of the walls
            self.boundary_rows = RowGrid.build(self.boundary_x, self.h)
            self.boundary_rows_volume = self.boundary_volume[self.boundary_rows.order].copy()
            self.boundary_rows_near = self.boundary_rows.reach_mask()
            self._pair_cap = DFSPH_PAIR_CAP

    def _init_fluid(self) -> None:
        p = self.params
        s = p.spacing
        xs, alphas = [], []
        for block in p.fluid_blocks:
            lo = np.asarray(block.lo, dtype=np.float64)
            hi = np.asarray(block.hi, dtype=np.float64)
            n = np.maximum(np.floor((hi - lo) / s + 1e-9).astype(np.int64), 0)
            axes = [lo[c] + (np.arange(n[c]) + 0.5) * s for c in range(3)]
            g = np.stack([a.reshape(-1) for a in np.meshgrid(*axes, indexing="ij")], axis=1)
            xs.append(g)
            alphas.append(np.tile(np.asarray(block.alpha, dtype=np.float64), (g.shape[0], 1)))
        nk = len(p.phases.names)
        x = np.concatenate(xs) if xs else np.zeros((0, 3))
        alpha = np.concatenate(alphas) if alphas else np.zeros((0, nk))
        keep = ~inside_solids(p, x)
        keep &= np.all((x >= self.box_lo) & (x <= self.box_hi), axis=1)
        if x.shape[0]:  # where blocks overlap, the later block's particle wins
            key = np.round(x / (0.5 * s)).astype(np.int64)
            _, last_rev = np.unique(key[::-1], axis=0, return_index=True)
            last = np.zeros(x.shape[0], dtype=bool)
            last[x.shape[0] - 1 - last_rev] = True
            keep &= last
        x = x[keep]
        if p.lattice_jitter > 0 and x.shape[0]:
            # a perfect cubic lattice is a crystal: under hydrostatic pressure its particles
            # cannot pass each other, so a gas pocket narrower than the kernel stays stuck
            x = x + self.rng.normal(0.0, p.lattice_jitter * s, x.shape)
            x = np.clip(x, self.clamp_lo, self.clamp_hi)
        self.particle_x = np.ascontiguousarray(x)
        self.particle_alpha = np.ascontiguousarray(alpha[keep])
        n = self.particle_x.shape[0]
        self.particle_id = np.arange(n, dtype=np.int64)
        self._next_id = n
        self.particle_v = np.zeros((n, 3))
        self.particle_a = np.zeros((n, 3))
        self.particle_v_mix = np.zeros((n, 3))
        self._alloc_scratch()
        self._update_rest_density()
        self._lists_valid = False

    def _alloc_scratch(self) -> None:
        n = self.particle_x.shape[0]
        nk = len(self.params.phases.names)
        self.particle_rest_density = np.empty(n)
        self.particle_stiffness = np.empty(n)
        self.particle_nu = np.empty(n)
        self.particle_hold = np.zeros(n)
        self.particle_n = np.ones(n)
        self.particle_p = np.zeros(n)
        self.particle_normal = np.zeros((n, 3))
        self.particle_c2 = np.zeros(n)
        self.particle_inertia = np.empty(n)
        self.particle_pn2 = np.zeros(n)
        self.particle_inv_n = np.ones(n)
        self.particle_drift = np.zeros((n, nk, 3))
        self.particle_limit = np.ones(n)
        self.particle_alpha_new = np.empty((n, nk))
        self.particle_galpha = np.zeros((n, nk, 3))
        self._grad_ready = False  # particle_galpha holds the fraction gradients of these particles
        self.particle_a_mix = np.zeros((n, 3))
        self.particle_flux = np.empty((n, nk))
        self.particle_sum = np.empty((n, nk))
        self.particle_scratch = np.zeros(n)
        self.particle_flag = np.zeros(n, dtype=np.uint8)
        if self.params.pressure == "dfsph":
            self.particle_gsum = np.zeros((n, 3))
            self.particle_gb = np.zeros((n, 3))
            self.particle_factor = np.zeros(n)
            self.particle_count = np.zeros(n, dtype=np.int64)
            self.particle_m = np.zeros(n, dtype=np.int64)
            self.particle_kappa = np.zeros(n)
            self.particle_kappa_sum = np.zeros(n)
            self.particle_zero3 = np.zeros((n, 3))
            # warm start: the last step's summed kappa times dt^2 (density) and dt (divergence)
            self.particle_kappa_ws = np.zeros(n)
            self.particle_kappa_ws_v = np.zeros(n)
            # the pair loops' accumulators (zero between kernels) and the particle range that
            # each block of particles reaches through its pairs (set by the neighbour pass)
            self.particle_acc = np.zeros((DFSPH_BLOCKS, n, 7))
            self.particle_div = np.zeros(n)
            self.block_lo = (np.arange(DFSPH_BLOCKS + 1, dtype=np.int64) * n) // DFSPH_BLOCKS
            self.block_bot = self.block_lo[:-1].copy()
            self.block_top = self.block_lo[1:] - 1

    def _update_rest_density(self) -> None:
        K.mixture_rest_density(self.particle_alpha, self.phase_density, self.particle_rest_density)
        b = self.params.sound_speed**2 * self.rho_ref
        ag = self.particle_alpha[:, self.ig]
        self.particle_stiffness[:] = b * (1.0 - ag * (1.0 - self.params.gas_stiffness))
        nu = self.params.viscosity
        self.particle_nu[:] = nu * (1.0 - ag * (1.0 - self.params.gas_viscosity))

    # -- neighbours ----------------------------------------------------------------------------

    @staticmethod
    def _query(grid: sph.CellGrid, q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
        return K.build_neighbours(q, float(r), grid.origin, grid.cell_size, grid.dims,
                                  grid.cell_start, grid.order, grid.points)  # fmt: skip

    def _permute(self, order: np.ndarray) -> None:
        for name in ("particle_x", "particle_v", "particle_a", "particle_alpha", "particle_id",
                     "particle_drift", "particle_v_mix"):  # fmt: skip
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[order]))
        warm = None
        if self.params.pressure == "dfsph":
            warm = (self.particle_kappa_ws[order], self.particle_kappa_ws_v[order])
        kept = self._fraction_step_fields(lambda a: a[order])
        self._alloc_scratch()
        if warm is not None:
            self.particle_kappa_ws, self.particle_kappa_ws_v = warm
        self._restore_fraction_step_fields(kept)
        self._update_rest_density()

    def _fraction_step_fields(self, remap) -> dict:
        """What the last fraction step left that a frame's gas velocity reads (the filtered
        slip acceleration and, where made, the fraction gradients), ``remap``-ped as the
        particles are being re-ordered, thinned or extended."""
        kept = {"particle_a_mix": remap(self.particle_a_mix)}
        if self._grad_ready:
            kept["particle_galpha"] = remap(self.particle_galpha)
        return kept

    def _restore_fraction_step_fields(self, kept: dict) -> None:
        """Put back :meth:`_fraction_step_fields` after ``_alloc_scratch``."""
        for name, value in kept.items():
            setattr(self, name, np.ascontiguousarray(value))
        self._grad_ready = "particle_galpha" in kept

    def _ensure_neighbours(self) -> None:
        if self.params.pressure == "dfsph":
            self._dfsph_neighbours()
            return
        n = self.particle_x.shape[0]
        if self._lists_valid:
            d2 = K.max_displacement2(self.particle_x, self.particle_x_ref)
            if 4.0 * d2 < (SKIN * self.h) ** 2:
                return
        r = self.h * (1.0 + SKIN)
        if n:
            grid = sph.CellGrid.build(self.particle_x, r)
            self._permute(grid.order)  # cell order: neighbours near in memory
            grid.order = np.arange(n, dtype=np.int64)
            grid.points = self.particle_x
            self.offsets, self.nbr = self._query(grid, self.particle_x, r)
        else:
            self.offsets, self.nbr = np.zeros(1, np.int64), np.zeros(0, np.int64)
        self._query_boundary(r)
        self.particle_x_ref = self.particle_x.copy()
        self._lists_valid = True

    def _query_boundary(self, r: float) -> None:
        n = self.n_particles
        if self.boundary_grid is not None and n:
            self.boffsets, self.bnbr = self._query(self.boundary_grid, self.particle_x, r)
        else:
            self.boffsets, self.bnbr = np.zeros(n + 1, np.int64), np.zeros(0, np.int64)

    def _dfsph_neighbours(self) -> None:
        """DFSPH's neighbour pass (``dfsph_kernels.dfsph_neighbours``): its steps move particles
        about 0.4 spacings, past any useful skin, so the pairs within the support are found
        afresh every step (with the number density and the DFSPH factor, in one walk of a slab
        grid), and the particles re-ordered by cell every few steps."""
        n = self.n_particles
        grid = RowGrid.build(self.particle_x, self.h)
        self._rebuilds += 1
        if self._rebuilds >= DFSPH_REORDER_EVERY and n:
            self._permute(grid.order)  # cell order: neighbours near in memory
            grid.order = np.arange(n, dtype=np.int64)
            grid.points = self.particle_x
            self._rebuilds = 0
        rank = np.empty(n, dtype=np.int64)
        rank[grid.order] = np.arange(n, dtype=np.int64)
        b = self.boundary_rows
        while True:
            cap = self._pair_cap
            if getattr(self, "pair_j", None) is None or self.pair_j.shape[0] != n * cap:
                self.pair_j = np.zeros(n * cap, dtype=np.int32)
                self.pair_grad = np.zeros((n * cap, 3), dtype=np.float32)
            D.dfsph_neighbours(self.kind, self.h, self.vk, self.particle_x, rank, grid.origin,
                               grid.cell_size, grid.slab, grid.dims, grid.cell_start, grid.order,
                               grid.points, b.origin, b.cell_size, b.slab, b.dims, b.cell_start,
                               b.points, self.boundary_rows_volume, self.boundary_rows_near,
                               cap, self.block_lo,
                               self.block_bot, self.block_top, self.particle_acc, self.pair_j,
                               self.pair_grad, self.particle_m, self.particle_gsum,
                               self.particle_gb, self.particle_factor, self.particle_count,
                               self.particle_n, self.particle_inv_n, self.particle_v,
                               self.particle_div)  # fmt: skip
            most = int(self.particle_m.max()) if n else 0
            if most <= cap:
                break
            self._pair_cap = most + 8  # a crowded particle: room for all, and repeat
        self.pair_start = np.arange(n + 1, dtype=np.int64) * cap
        self._lists_valid = True
        self._csr_valid = False

    def _neighbour_lists(self) -> None:
        """Make ``offsets, nbr`` (fluid, self included) and ``boffsets, bnbr`` (boundary) valid:
        the CSR lists of the mixture, escape and drift kernels (DFSPH builds them from its pair
        rows only when a step needs them)."""
        if self.params.pressure != "dfsph" or self._csr_valid:
            return
        n = self.n_particles
        self.offsets = np.zeros(n + 1, dtype=np.int64)
        self.nbr = np.empty(n + 2 * int(self.particle_m.sum()), dtype=np.int64)
        D.pairs_to_lists(self.pair_start, self.particle_m, self.pair_j, self.offsets, self.nbr)
        self._query_boundary(self.h)
        self._csr_valid = True

    # -- the step ------------------------------------------------------------------------------

    @property
    def n_particles(self) -> int:
        """Number of fluid particles."""
        return int(self.particle_x.shape[0])

    def gas_volume_m3(self) -> float:
        """Gas volume held by the particles, ``V0 sum_i alpha_gi``, m^3."""
        return float(self.v0 * self.particle_alpha[:, self.ig].sum())

    def phase_volumes_m3(self) -> np.ndarray:
        """Volume of each phase held by the particles, (K,) m^3."""
        return self.v0 * self.particle_alpha.sum(axis=0)

    def _mixed(self) -> bool:
        """Whether more than one phase is present (else the mixture terms vanish)."""
        if self.n_particles == 0:
            return False
        return K.phases_present(self.particle_alpha) > 1

    def _time_step(self, sound: bool = True) -> float:
        """The adaptive step (module docstring): the CFL limit on the flow speed plus, with
        ``sound`` (WCSPH), the largest sound speed present; force and viscosity limits."""
        p = self.params
        s = p.spacing
        dt = p.max_dt
        if self.n_particles:
            c = math.sqrt(float(self.particle_c2.max())) if sound else 0.0
            v = math.sqrt(float(np.einsum("ij,ij->i", self.particle_v, self.particle_v).max()))
            a = math.sqrt(float(np.einsum("ij,ij->i", self.particle_a, self.particle_a).max()))
            if c + v > 0:
                dt = min(dt, p.cfl * s / (c + v))
            if a > 0:
                dt = min(dt, 0.25 * math.sqrt(s / a))
        hh = 0.5 * self.h
        if p.viscosity > 0:
            dt = min(dt, 0.125 * hh * hh / p.viscosity)
        return max(dt, p.min_dt)

    def step(self, dt_cap: float | None = None) -> float:
        """One adaptive time step, at most ``dt_cap`` s when given; returns dt, s."""
        threads = numba.get_num_threads()
        if self.n_particles < PARALLEL_MIN:  # thread start-up would cost more than it saves
            numba.set_num_threads(1)
        try:
            return self._step(dt_cap)
        finally:
            numba.set_num_threads(threads)

    def _step(self, dt_cap: float | None) -> float:
        p = self.params
        if p.pressure == "dfsph":
            return self._step_dfsph(dt_cap)
        self._ensure_neighbours()
        h, v0 = self.h, self.vk
        if self.n_particles:
            self._density_pressure(self._mixed())
        dt = self._time_step()
        if dt_cap is not None:
            dt = min(dt, dt_cap)
        if self.n_particles:
            K.accelerations(self.kind, h, v0, self.particle_nu, self.gravity, self.particle_x,
                            self.particle_v, self.particle_pn2, self.particle_inv_n,
                            self.particle_rest_density, self.particle_inertia, self.offsets,
                            self.nbr, self.boundary_x,
                            self.boffsets, self.bnbr, self.boundary_volume,
                            self.particle_a)  # fmt: skip
        return self._finish_step(dt, dt_cap, self.particle_a)

    def _density_pressure(self, mixed: bool) -> None:
        """``kernels.density_pressure`` on the CSR lists of the current step."""
        K.density_pressure(self.kind, self.h, self.vk, self.particle_x, self.offsets, self.nbr,
                           self.boundary_x, self.boffsets, self.bnbr, self.boundary_volume,
                           self.particle_stiffness, GAMMA, self.particle_rest_density,
                           self.particle_n, self.particle_p, self.particle_normal,
                           self.particle_c2, self.particle_inertia, self.particle_pn2,
                           self.particle_inv_n, mixed)  # fmt: skip

    def _finish_step(self, dt: float, dt_cap: float | None, accel: np.ndarray) -> float:
        """The end of a step after the pressure solve, for both solvers: the mixture on its own
        step, reactions, rest densities, ``v += dt accel`` and ``x += dt v``, escape, emission,
        the clock. Returns ``dt``."""
        if self.n_particles:
            self._mix_dt += dt
            if self._mix_dt >= self._mixture_dt() or (dt_cap is not None and dt >= dt_cap):
                # fractions move far slower than sound: they are transported on their own,
                # longer step (every few acoustic steps, and at the end of every frame)
                if self._mixed():
                    self._mixture(self._mix_dt)
                else:
                    self.particle_v_mix[:] = self.particle_v
                self._mix_dt = 0.0
            self._react(dt)
            self._update_rest_density()
            K.integrate(dt, self.clamp_lo, self.clamp_hi, accel, self.particle_v,
                        self.particle_x)  # fmt: skip
            if self.params.escape.enabled:
                self._escape()
        self._emit(dt)
        self.time += dt
        self.n_steps += 1
        self._dt_last = dt
        return dt

    def _step_dfsph(self, dt_cap: float | None) -> float:
        """One DFSPH step (Bender and Koschier 2015, Algorithm 1; SPlisHSPlasH's order):
        neighbours; number density and DFSPH factor; divergence solve (with the last step's dt);
        non-pressure accelerations; the CFL step ``dt = min(max_dt, cfl 2r / v_max,
        0.25 sqrt(2r / a_max), 0.125 (h/2)^2 / nu)``; ``v += dt a``; constant-density solve;
        mixture, reactions; ``x += dt v``; escape, emission."""
        p = self.params
        self._ensure_neighbours()
        h = self.h
        n = self.n_particles
        if n:
            mixed = self._mixed()
            if mixed:  # the smoothed-mixture inertia and the normals need the CSR lists
                self._neighbour_lists()
                self._density_pressure(mixed)
            else:  # one phase: inertia is the rest density, no normals (no escape)
                self.particle_inertia[:] = self.particle_rest_density
                self.particle_normal[:] = 0.0
            it_v = self._dfsph_solve(False, self._dt_last, DFSPH_MIN_ITER_V, DFSPH_MAX_ITER_V,
                                     p.divergence_error / self._dt_last)  # fmt: skip
            D.nonpressure_accelerations(h, self.particle_nu, self.gravity, self.particle_x,
                                        self.particle_v, self.particle_inv_n,
                                        self.particle_rest_density, self.particle_inertia,
                                        self.pair_start, self.particle_m, self.pair_j,
                                        self.pair_grad, self.block_lo, self.block_bot,
                                        self.block_top, self.particle_acc,
                                        self.particle_a)  # fmt: skip
        dt = self._time_step(sound=False)
        if dt_cap is not None:
            dt = min(dt, dt_cap)
        if n:
            D.add_scaled(dt, self.particle_a, self.particle_v)
            it_p = self._dfsph_solve(True, dt, DFSPH_MIN_ITER, DFSPH_MAX_ITER, p.density_error)
            self.dfsph_iterations = (it_p, it_v)
            # pressure for output and the mixture's pressure drift: kappa = p / (rho0 n^2)
            np.multiply(self.particle_kappa_sum, self.particle_rest_density, out=self.particle_p)
            self.particle_p *= self.particle_n
            self.particle_p *= self.particle_n
        # v already holds its update: integrate with zero acceleration
        return self._finish_step(dt, dt_cap, self.particle_zero3)

    def _dfsph_solve(self, density: bool, dt: float, min_iter: int, max_iter: int,
                     eta: float) -> int:  # fmt: skip
        """Jacobi iterations of the constant-density (``density``) or divergence solve until the
        mean source is at most ``eta`` (and at least ``min_iter`` of them); returns their number."""
        n = self.n_particles
        kappa = self.particle_kappa
        blocks = (self.block_lo, self.block_bot, self.block_top, self.particle_acc)
        args = (self.particle_n, self.pair_start, self.particle_m, self.pair_j, self.pair_grad,
                self.particle_gb, self.particle_factor, self.particle_count, self.particle_v,
                *blocks, kappa)  # fmt: skip
        uargs = (dt, self.clamp_lo, self.clamp_hi, self.particle_x, self.pair_start, self.particle_m,
                 self.pair_j, self.pair_grad, self.particle_gsum, kappa, *blocks,
                 self.particle_v)  # fmt: skip
        ws = self.particle_kappa_ws if density else self.particle_kappa_ws_v
        scale = dt * dt if density else dt
        # warm start (SPlisHSPlasH's): half the last step's kappa where the source is positive
        if density:
            D.dfsph_source(density, dt, DFSPH_MIN_NEIGHBOURS, *args)
            positive = kappa > 0.0
        else:  # the neighbour pass had the velocities of the divergence solve's first source
            positive = (self.particle_div > 0.0) & (self.particle_factor > 0.0)
            positive &= self.particle_count >= DFSPH_MIN_NEIGHBOURS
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
            self.particle_kappa_sum[:] = total
        return it

    def _mixture_dt(self) -> float:
        """Longest fraction-transport step: ``0.2 * 2r / (2 max_speed)`` (drift Courant number)
        and ``0.2 (h/2)^2 / D`` (explicit diffusion), s; the flux limiter keeps fractions
        bounded whatever the step."""
        d = self.params.drift
        lim = 0.2 * self.params.spacing / (2.0 * d.max_speed)
        if d.diffusion > 0:
            lim = min(lim, 0.2 * (0.5 * self.h) ** 2 / d.diffusion)
        return lim

    def _mixture(self, dt: float) -> None:
        d = self.params.drift
        self._neighbour_lists()
        # the slip term's acceleration Du/Dt, averaged over the fraction step: the velocity change
        # since the last fraction update (the acoustic steps' accelerations are noisy)
        np.subtract(self.particle_v, self.particle_v_mix, out=self.particle_a_mix)
        if d.accel_time > dt:
            # low-passed further: particle_v_mix is an exponential average of the velocity with
            # time constant accel_time, and (v - v_mix) w / dt its lagged derivative (exact for
            # a constant acceleration)
            w = dt / d.accel_time
            self.particle_a_mix *= w / dt
            self.particle_v_mix += dt * self.particle_a_mix
        else:
            self.particle_a_mix /= dt
            self.particle_v_mix[:] = self.particle_v
        muscl = d.slip_scheme == "muscl"
        if d.tau_pressure > 0 or muscl:
            self._fraction_gradients()
        if d.tau_pressure > 0:  # the pressure term as drift velocities (slip is a pair term)
            self._drift(0.0, self.particle_drift, reuse_grad=True)
        else:
            self.particle_drift[:] = 0.0
        hold = self.particle_hold
        if d.hindered_by == "kernel":
            K.smoothed_gas_fraction(self.kind, self.h, self.vk, self.ig, self.particle_x,
                                    self.particle_alpha, self.particle_n, self.offsets, self.nbr,
                                    hold)  # fmt: skip
        else:
            hold[:] = self.particle_alpha[:, self.ig]
        args = (self.kind, self.h, self.vk, dt, d.diffusion, d.tau, d.hindrance, muscl,
                self.phase_density, self.gravity, self.particle_x, self.particle_alpha,
                self.particle_galpha, self.particle_drift, self.particle_a_mix, hold,
                self.offsets, self.nbr)  # fmt: skip
        K.fraction_outflow(*args, self.particle_flux, self.particle_sum, self.particle_limit)
        K.fraction_update(*args, self.particle_limit, self.particle_flux, self.particle_sum,
                          self.particle_alpha_new)  # fmt: skip
        self.particle_alpha, self.particle_alpha_new = self.particle_alpha_new, self.particle_alpha

    def _fraction_gradients(self) -> None:
        """``kernels.fraction_gradients`` into ``particle_galpha`` (current neighbour lists)."""
        self._neighbour_lists()
        K.fraction_gradients(self.kind, self.h, self.vk, self.particle_x, self.particle_alpha,
                             self.particle_n, self.offsets, self.nbr,
                             self.particle_galpha)  # fmt: skip
        self._grad_ready = True

    def _drift(self, tau: float, out: np.ndarray, reuse_grad: bool = False) -> None:
        """Drift velocities (``kernels.drift_velocities``) with slip coefficient ``tau`` into
        ``out`` (n, K, 3) m/s.

        With ``reuse_grad``, the pressure term takes the fraction gradients of the last fraction
        step where they are kept (``tau_pressure p grad alpha`` is a small correction to the
        slip: a gradient one fraction step old is as good); else they are made afresh.
        """
        d = self.params.drift
        if d.tau_pressure > 0 and not (reuse_grad and self._grad_ready):
            self._fraction_gradients()
        K.drift_velocities(tau, d.tau_pressure, d.max_speed, self.gravity, self.phase_density,
                           self.particle_alpha, self.particle_rest_density, self.particle_p,
                           self.particle_a_mix, self.particle_galpha, out)  # fmt: skip

    def _react(self, dt: float) -> None:
        p = self.params
        for r in p.reactions:
            ip = p.phase_index(r.product) if r.product else -1
            K.react(dt, p.phase_index(r.a), p.phase_index(r.b), self.ig, ip, r.rate, r.gas_share,
                    self.particle_alpha, self.particle_scratch)  # fmt: skip
            self.gas_produced_m3 += self.v0 * float(self.particle_scratch.sum())

    def _escape(self) -> None:
        e = self.params.escape
        self._neighbour_lists()
        count = K.escape(self.ig, self.up, e.alpha, e.surface_density, self.h, self.particle_x,
                         self.particle_alpha, self.particle_n, self.particle_normal, self.offsets,
                         self.nbr, self.particle_flag)  # fmt: skip
        if count:
            self.gas_escaped_m3 += self.v0 * count
            self._keep(self.particle_flag == 0)

    def _keep(self, mask: np.ndarray) -> None:
        for name in ("particle_x", "particle_v", "particle_a", "particle_alpha", "particle_id",
                     "particle_drift", "particle_v_mix"):  # fmt: skip
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[mask]))
        kept = self._fraction_step_fields(lambda a: a[mask])
        self._alloc_scratch()
        self._restore_fraction_step_fields(kept)
        self._update_rest_density()
        self._lists_valid = False

    def _emit(self, dt: float) -> None:
        p = self.params
        s = p.spacing
        new_x, new_v = [], []
        for k, nz in enumerate(p.nozzles):
            t0, t1 = max(self.time, nz.start), min(self.time + dt, nz.stop)
            if t1 > t0:
                self.nozzle_owed[k] += nz.gas_rate * (t1 - t0)
            if self.nozzle_owed[k] < self.v0:
                continue
            d = np.asarray(nz.direction, dtype=np.float64)
            d /= np.linalg.norm(d)
            e1 = np.cross(d, [1.0, 0.0, 0.0])
            if np.linalg.norm(e1) < 0.1:
                e1 = np.cross(d, [0.0, 1.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(d, e1)
            c = np.asarray(nz.position, dtype=np.float64) + 0.5 * s * d
            reach = nz.radius + s
            near = np.all(np.abs(self.particle_x - c) < reach, axis=1)
            others = self.particle_x[near]
            placed: list[np.ndarray] = []
            while self.nozzle_owed[k] >= self.v0 and len(placed) < 64:
                # the best of a few random points of the opening: the one farthest from others
                rr = nz.radius * np.sqrt(self.rng.random(EMIT_CANDIDATES))
                th = 2.0 * math.pi * self.rng.random(EMIT_CANDIDATES)
                cand = c + rr[:, None] * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
                cand = np.clip(cand, self.clamp_lo, self.clamp_hi)
                pts = np.concatenate([others, np.asarray(placed).reshape(-1, 3)])
                if pts.shape[0]:
                    d2 = ((cand[:, None, :] - pts[None, :, :]) ** 2).sum(-1).min(axis=1)
                    best = int(np.argmax(d2))
                    if d2[best] < (EMIT_MIN_GAP * s) ** 2:
                        break  # no room this step; the owed volume waits
                else:
                    best = 0
                placed.append(cand[best])
                new_x.append(cand[best])
                new_v.append(nz.speed * d)
                self.nozzle_owed[k] -= self.v0
                self.gas_injected_m3 += self.v0
        if new_x:
            m = len(new_x)
            nk = len(p.phases.names)
            alpha = np.zeros((m, nk))
            alpha[:, self.ig] = 1.0
            self.particle_x = np.ascontiguousarray(np.concatenate([self.particle_x, new_x]))
            self.particle_v = np.ascontiguousarray(np.concatenate([self.particle_v, new_v]))
            self.particle_a = np.concatenate([self.particle_a, np.zeros((m, 3))])
            self.particle_alpha = np.ascontiguousarray(np.concatenate([self.particle_alpha, alpha]))
            ids = np.arange(self._next_id, self._next_id + m, dtype=np.int64)
            self._next_id += m
            self.particle_id = np.concatenate([self.particle_id, ids])
            self.particle_drift = np.concatenate([self.particle_drift, np.zeros((m, nk, 3))])
            self.particle_v_mix = np.concatenate([self.particle_v_mix, np.asarray(new_v)])
            # new particles: no slip acceleration or fraction gradients until the next fraction
            # step
            kept = self._fraction_step_fields(
                lambda a: np.concatenate([a, np.zeros((m, *a.shape[1:]))])
            )
            self._alloc_scratch()
            self._restore_fraction_step_fields(kept)
            self._update_rest_density()
            self._lists_valid = False

    def settle(self, duration: float, damping_time: float = SETTLE_DAMPING_TIME) -> int:
        """Relax the initial fluid (e.g. a jittered lattice) before the run starts.

        Steps the solver for ``duration`` s without nozzles, reactions, escape or drift, its
        velocities damped by ``exp(-dt / damping_time)`` every step, then starts the clock
        again: time 0, no steps, the fluid at rest where it settled.

        Returns:
            Number of settling steps.
        """
        p = self.params
        drift = dataclasses.replace(p.drift, tau=0.0, tau_pressure=0.0, diffusion=0.0)
        escape = dataclasses.replace(p.escape, enabled=False)
        self.params = dataclasses.replace(p, nozzles=(), reactions=(), drift=drift, escape=escape)
        steps = 0
        try:
            while self.time < duration - 1e-12:
                dt = self.step(dt_cap=duration - self.time)
                self.particle_v *= math.exp(-dt / damping_time)
                steps += 1
        finally:
            self.params = p
        self.time = 0.0
        self.n_steps = 0
        self.particle_v[:] = 0.0
        self.particle_v_mix[:] = 0.0
        self.particle_a[:] = 0.0
        self._mix_dt = 0.0
        self._dt_last = p.max_dt
        self._grad_ready = False
        self.invalidate_neighbours()
        return steps

    def advance(self, t_end: float, on_step=None, interval: float = 0.0) -> int:
        """Step until ``time >= t_end`` (the last step is shortened to land on it).

        Args:
            t_end: Target time, s.
            on_step: Optional ``on_step(frame: ParticleFrame)`` called after steps.
            interval: With ``on_step``: 0 calls it after every step; else after the first step
                past each multiple of ``interval`` s and after the step that lands on
                ``t_end`` (for ``t_end`` a multiple of ``interval``, exactly
                ``(t_end - time) / interval`` calls), s.

        Returns:
            Number of steps taken.
        """

        def next_due() -> float:  # the first multiple of interval after the current time
            return (math.floor(self.time / interval + 1e-9) + 1) * interval

        taken = 0
        due = next_due() if interval > 0 else 0.0
        while self.time < t_end - 1e-12:
            self.step(dt_cap=t_end - self.time)
            taken += 1
            if on_step is None:
                continue
            if interval > 0:
                if self.time < due - 1e-12 and self.time < t_end - 1e-12:
                    continue
                due = next_due()
            on_step(self.frame())
        return taken

    def invalidate_neighbours(self) -> None:
        """Force a neighbour-list rebuild (and cell re-ordering) at the next step."""
        self._lists_valid = False

    # -- output --------------------------------------------------------------------------------

    def frame(self) -> ParticleFrame:
        """The current state as a ``ParticleFrame`` (fluid particles only, in id order)."""
        order = self._id_order()
        v = self.particle_v[order]  # the gathers below are new arrays: the frame owns them
        # the drift is pointwise but for the pressure term's gradients, which need the
        # neighbour lists unless the last fraction step's are kept
        needs_lists = self.params.drift.tau_pressure > 0 and not self._grad_ready
        if (self._lists_valid or not needs_lists) and self.n_particles and self._mixed():
            drift = self._frame_drift()
            # slip and pressure terms, for output; the gradients of the last fraction step
            self._drift(self.params.drift.tau, drift, reuse_grad=True)
            v_gas = v + drift[order, self.ig, :]
        else:
            v_gas = v + 0.0  # v plus a zero drift, as a new array
        return ParticleFrame(
            time=float(self.time),
            particle_id=self.particle_id[order],
            particle_x=self.particle_x[order],
            particle_v=v,
            particle_alpha=self.particle_alpha[order],
            particle_mass=self.v0 * self.particle_rest_density[order],
            particle_rest_density=self.particle_rest_density[order],
            smoothing_length=float(self.h),
            particle_v_gas=v_gas,
        )

    def _id_order(self) -> np.ndarray:
        """``argsort(particle_id)``: the last call's while it still sorts the ids.

        A coupled run builds a frame every step; the id order only changes where particles are
        re-ordered, emitted or removed, and checking it is a gather where sorting is a sort.
        Ids are unique, so any order that sorts them is the stable argsort.
        """
        order = getattr(self, "_frame_order", None)
        ids = self.particle_id
        if order is not None and order.shape == ids.shape:
            g = ids[order]
            if bool(np.all(g[1:] > g[:-1])):
                return order
        order = np.argsort(ids, kind="stable")
        self._frame_order = order
        return order

    def _frame_drift(self) -> np.ndarray:
        """Zeroed scratch like ``particle_drift`` for the output drift (kept between frames)."""
        buf = getattr(self, "_frame_drift_buf", None)
        if buf is None or buf.shape != self.particle_drift.shape:
            buf = np.zeros_like(self.particle_drift)
            self._frame_drift_buf = buf
        else:
            buf.fill(0.0)
        return buf

    # -- checkpoint ----------------------------------------------------------------------------

    def state(self) -> dict:
        """Everything needed to continue the run bit for bit, as arrays."""
        st = self._state()
        if self.params.pressure == "dfsph":  # the solves' warm start
            st["particle_kappa_ws"] = self.particle_kappa_ws
            st["particle_kappa_ws_v"] = self.particle_kappa_ws_v
            st["dfsph_rebuilds"] = np.array(self._rebuilds, dtype=np.int64)
        if self._grad_ready:  # the frames' gas velocities read them (``frame``)
            st["particle_galpha"] = self.particle_galpha
        return st

    def _state(self) -> dict:
        return {
            "particle_id": self.particle_id,
            "particle_x": self.particle_x,
            "particle_v": self.particle_v,
            "particle_a": self.particle_a,
            "particle_alpha": self.particle_alpha,
            "particle_drift": self.particle_drift,
            "particle_v_mix": self.particle_v_mix,
            "scalars": np.array([self.time, self.gas_injected_m3, self.gas_produced_m3,
                                 self.gas_escaped_m3, self.gas_initial_m3, self._dt_last,
                                 self._mix_dt]),
            "counters": np.array([self.n_steps, self._next_id], dtype=np.int64),
            "nozzle_owed": self.nozzle_owed,
            "rng_state": np.frombuffer(
                repr(self.rng.bit_generator.state).encode(), dtype=np.uint8
            ),
        }  # fmt: skip

    def load_state(self, st: dict) -> None:
        """Restore :meth:`state` (same params)."""
        import ast

        for name in ("particle_id", "particle_x", "particle_v", "particle_a", "particle_alpha",
                     "particle_drift", "particle_v_mix"):  # fmt: skip
            setattr(self, name, np.ascontiguousarray(st[name]))
        (self.time, self.gas_injected_m3, self.gas_produced_m3, self.gas_escaped_m3,
         self.gas_initial_m3, self._dt_last, self._mix_dt) = (float(v) for v in st["scalars"])  # fmt: skip
        self.n_steps, self._next_id = (int(v) for v in st["counters"])
        self.nozzle_owed = np.array(st["nozzle_owed"], dtype=np.float64)
        self.rng.bit_generator.state = ast.literal_eval(bytes(st["rng_state"]).decode())
        self._alloc_scratch()
        if self.params.pressure == "dfsph" and "particle_kappa_ws" in st:
            self.particle_kappa_ws = np.array(st["particle_kappa_ws"], dtype=np.float64)
            self.particle_kappa_ws_v = np.array(st["particle_kappa_ws_v"], dtype=np.float64)
            self._rebuilds = int(st["dfsph_rebuilds"])
        if "particle_galpha" in st:
            self.particle_galpha = np.array(st["particle_galpha"], dtype=np.float64)
            self._grad_ready = True
        self._update_rest_density()
        self._lists_valid = False
