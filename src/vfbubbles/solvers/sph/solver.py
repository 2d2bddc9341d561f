"""The mixture-model SPH solver: the time step over the particle state.

One step (symplectic Euler, adaptive time step):

1. neighbours and pressure forces, by the pressure solver chosen once from
   ``SphParams.pressure`` (``pressure.PressureSolver``):

   * ``"wcsph"`` (``pressure.WcsphPressure``): Verlet lists (cell grid of ``vfbubbles.core.sph``;
     radius ``h + skin``, rebuilt when a particle has moved half the skin, particles then
     re-ordered by cell for memory locality); number density, Tait pressure, surface normal
     (``kernels.density_pressure``); the step ``dt = min(max_dt, cfl 2r / (c_max + v_max),
     0.25 sqrt(2r / a_max), 0.125 (h/2)^2 / nu)`` (``c_max`` the largest sound speed present:
     the gas phase is ``sqrt(gas_stiffness rho_liquid / rho_gas)`` times faster than the
     liquid); pressure, viscosity and gravity accelerations;
   * ``"dfsph"`` (``dfsph.DfsphPressure``): divergence-free SPH (Bender and Koschier 2015, as
     SPlisHSPlasH's ``TimeStepDFSPH``): one neighbour pass with the number density and DFSPH
     factor, a divergence solve, the non-pressure accelerations, a step limited by the largest
     speed only (``cfl 2r / v_max``, no sound speed), a constant-density solve;

2. mixture model (when more than one phase is present): drift velocities and the limited,
   conservative fraction fluxes (``mixture.Mixture``), on a longer step of their own (every few
   acoustic steps, and at every frame); reactions; masses and rest densities follow the
   fractions;
3. integration (particle centres kept a radius inside the domain box);
4. escape of gas at the free surface; gas emission from nozzles (``sources``).

Every fluid particle has the same volume ``V0 = (2r)^3``; its mass is ``V0 rho0_i`` with
``rho0_i = sum_k alpha_ki rho_k``. Phase volumes ``V0 sum_i alpha_ki`` change only by sources
(nozzles, reactions) and escape, all counted.

The pieces: ``model.SphModel`` (the fixed data), ``state.ParticleState`` (the particles, struct
of arrays), ``neighbours.NeighbourCache`` (the CSR lists), the pressure solvers, ``mixture``.
"""

from __future__ import annotations

import ast
import dataclasses
import math

import numba
import numpy as np

from vfbubbles.core.frames import ParticleFrame
from vfbubbles.solvers.sph import kernels as K
from vfbubbles.solvers.sph.dfsph import DfsphPressure
from vfbubbles.solvers.sph.mixture import Mixture
from vfbubbles.solvers.sph.model import SphModel, lattice_number_density
from vfbubbles.solvers.sph.neighbours import NeighbourCache
from vfbubbles.solvers.sph.params import SphParams, validate
from vfbubbles.solvers.sph.pressure import PressureSolver, WcsphPressure
from vfbubbles.solvers.sph.sources import emit_gas, initial_lattice
from vfbubbles.solvers.sph.state import CARRIED, ParticleState

__all__ = ["PRESSURE_SOLVERS", "SphSolver", "lattice_number_density"]

#: Fewer fluid particles than this run the kernels on one thread.
PARALLEL_MIN = 16000
#: Time constant of the velocity damping while the initial fluid settles (``settle``), s.
SETTLE_DAMPING_TIME = 0.02
#: Slack of the clock comparisons (a step that lands on a time lands on it), s.
TIME_EPS = 1e-12
#: The pressure solver of each ``SphParams.pressure``.
PRESSURE_SOLVERS = {"wcsph": WcsphPressure, "dfsph": DfsphPressure}


def _particle_field(name: str, doc: str) -> property:
    """A read-only view of ``particles.<name>`` under its old ``particle_<name>`` name."""
    return property(lambda self: getattr(self.particles, name), doc=doc)


class SphSolver:
    """Mixture-model multi-fluid SPH (see the module docstring).

    Args:
        params: The parameters.
        settle: Relax the initial fluid for ``params.settle_time`` first (:meth:`settle`).

    Attributes:
        model: The fixed model data (``model.SphModel``: kernel, volumes, walls, box).
        particles: The particle state (``state.ParticleState``).
        pressure: The pressure solver of ``params.pressure`` (``PRESSURE_SOLVERS``).
        mixture: The mixture model (``mixture.Mixture``).
        time: Simulated time, s.
        n_steps: Steps taken.
        gas_injected_m3: Gas volume emitted by nozzles, m^3.
        gas_produced_m3: Gas volume made by reactions, m^3.
        gas_escaped_m3: Gas volume escaped at the free surface, m^3.
        gas_initial_m3: Gas volume in the initial fluid blocks, m^3.
        nozzle_owed: Volume each nozzle still owes, (nozzles,) m^3.
        rng: The random draws (lattice jitter, nozzle positions).
    """

    particle_id = _particle_field("id", "Particle ids, (n,) int64.")
    particle_x = _particle_field("x", "Positions, (n, 3) m.")
    particle_v = _particle_field("v", "Velocities, (n, 3) m/s.")
    particle_alpha = _particle_field("alpha", "Volume fractions, (n, K) 1.")
    particle_rest_density = _particle_field("rest_density", "Rest densities, (n,) kg/m^3.")
    particle_n = _particle_field("n", "Relative number densities, (n,) 1.")
    particle_p = _particle_field("p", "Pressures, (n,) Pa.")

    def __init__(self, params: SphParams, settle: bool = True) -> None:
        validate(params)
        self.model = SphModel(params)
        self.rng = np.random.default_rng(params.seed)
        self.time = 0.0
        self.n_steps = 0
        self.gas_injected_m3 = 0.0
        self.gas_produced_m3 = 0.0
        self.gas_escaped_m3 = 0.0
        self.nozzle_owed = np.zeros(len(params.nozzles))
        x, alpha = initial_lattice(self.model, self.rng)
        n = x.shape[0]
        z = np.zeros((n, 3))
        self.particles = ParticleState(x=x, v=z, a=z.copy(), alpha=alpha,
                                       id=np.arange(n, dtype=np.int64), v_mix=z.copy())  # fmt: skip
        self._next_id = n
        self.model.update_rest_properties(self.particles)
        self.pressure: PressureSolver = PRESSURE_SOLVERS[params.pressure](
            self.model, self.particles
        )
        self.mixture = Mixture(self.model, self.particles, self.pressure.csr_lists)
        self.gas_initial_m3 = self.gas_volume_m3()
        self._dt_last = params.max_dt
        self._mix_dt = 0.0
        self._frame_order = self._frame_drift_buf = None
        if settle and params.settle_time > 0:
            self.settle(params.settle_time)

    @property
    def params(self) -> SphParams:
        """The parameters (a quieter copy while :meth:`settle` runs)."""
        return self.model.params

    @property
    def n_particles(self) -> int:
        """Number of fluid particles."""
        return self.particles.count

    def gas_volume_m3(self) -> float:
        """Gas volume held by the particles, ``V0 sum_i alpha_gi``, m^3."""
        return float(self.model.v0 * self.particles.alpha[:, self.model.ig].sum())

    def phase_volumes_m3(self) -> np.ndarray:
        """Volume of each phase held by the particles, (K,) m^3."""
        return self.model.v0 * self.particles.alpha.sum(axis=0)

    # -- particles come and go -------------------------------------------------------------

    def _resized(self, order: np.ndarray | None) -> None:
        """After the particles were remapped: the pressure solver's fields and the rest
        properties follow (``order``: a re-ordering, None: particles added or removed)."""
        self.pressure.resized(order)
        self.model.update_rest_properties(self.particles)
        if order is None:
            self.invalidate_neighbours()

    def reorder(self, order: np.ndarray) -> None:
        """Re-order the particles: row ``i`` becomes the old row ``order[i]`` ((n,) int64)."""
        self.particles.take(order)
        self._resized(order)

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the particles where ``mask`` ((n,) bool) is set."""
        self.particles.take(mask)
        self._resized(None)

    def find_neighbours(self) -> None:
        """Make the pressure solver's neighbour data valid for the current particles (they are
        re-ordered by cell where due)."""
        self.pressure.find_neighbours(self.reorder)

    def neighbour_lists(self) -> NeighbourCache:
        """The CSR neighbour lists of the current particles (``neighbours.NeighbourCache``;
        after :meth:`find_neighbours`)."""
        return self.pressure.csr_lists()

    def invalidate_neighbours(self) -> None:
        """Force a neighbour-list rebuild (and cell re-ordering) at the next step."""
        self.pressure.lists.valid = False

    # -- the step ----------------------------------------------------------------------------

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
        m, s = self.model, self.particles
        self.find_neighbours()
        dt, accel = self.pressure.advance_velocities(dt_cap, self._dt_last)
        if s.count:
            self._mix_dt += dt
            if self._mix_dt >= self.mixture.transport_dt() or (dt_cap is not None and dt >= dt_cap):
                # fractions move far slower than sound: they are transported on their own,
                # longer step (every few acoustic steps, and at the end of every frame)
                if s.mixed():
                    self.mixture.transport(self._mix_dt)
                else:
                    s.v_mix[:] = s.v
                self._mix_dt = 0.0
            for made in self.mixture.react(dt):
                self.gas_produced_m3 += made
            m.update_rest_properties(s)
            K.integrate(dt, m.clamp_lo, m.clamp_hi, accel, s.v, s.x)
            if m.params.escape.enabled:
                self._escape()
        self._emit(dt)
        self.time += dt
        self.n_steps += 1
        self._dt_last = dt
        return dt

    def _escape(self) -> None:
        """Remove the gas particles that escape at the free surface, counting their gas."""
        count = self.mixture.escaping()
        if count:
            self.gas_escaped_m3 += self.model.v0 * count
            self.keep(self.particles.flag == 0)

    def _emit(self, dt: float) -> None:
        """Add the nozzles' gas particles of a step of ``dt`` s (``sources.emit_gas``)."""
        m = self.model
        new_x, new_v, self.gas_injected_m3 = emit_gas(m, self.particles.x, self.rng, self.time,
                                                      dt, self.nozzle_owed,
                                                      self.gas_injected_m3)  # fmt: skip
        if not new_x:
            return
        k = len(new_x)
        alpha = np.zeros((k, m.n_phases))
        alpha[:, m.ig] = 1.0
        ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        self.particles.extend({"x": np.asarray(new_x), "v": np.asarray(new_v), "alpha": alpha,
                               "id": ids, "v_mix": np.asarray(new_v)})  # fmt: skip
        self._resized(None)

    def settle(self, duration: float, damping_time: float = SETTLE_DAMPING_TIME) -> int:
        """Relax the initial fluid (e.g. a jittered lattice) before the run starts.

        Steps the solver for ``duration`` s without nozzles, reactions, escape or drift, its
        velocities damped by ``exp(-dt / damping_time)`` every step, then starts the clock
        again: time 0, no steps, the fluid at rest where it settled.

        Returns:
            Number of settling steps.
        """
        p = self.model.params
        drift = dataclasses.replace(p.drift, tau=0.0, tau_pressure=0.0, diffusion=0.0)
        escape = dataclasses.replace(p.escape, enabled=False)
        self.model.params = dataclasses.replace(p, nozzles=(), reactions=(), drift=drift,
                                                escape=escape)  # fmt: skip
        steps = 0
        try:
            while self.time < duration - TIME_EPS:
                dt = self.step(dt_cap=duration - self.time)
                self.particles.v *= math.exp(-dt / damping_time)
                steps += 1
        finally:
            self.model.params = p
        s = self.particles
        self.time = 0.0
        self.n_steps = 0
        s.v[:] = 0.0
        s.v_mix[:] = 0.0
        s.a[:] = 0.0
        self._mix_dt = 0.0
        self._dt_last = p.max_dt
        s.galpha_valid = False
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
        while self.time < t_end - TIME_EPS:
            self.step(dt_cap=t_end - self.time)
            taken += 1
            if on_step is None:
                continue
            if interval > 0:
                if self.time < due - TIME_EPS and self.time < t_end - TIME_EPS:
                    continue
                due = next_due()
            on_step(self.frame())
        return taken

    # -- output ------------------------------------------------------------------------------

    def frame(self) -> ParticleFrame:
        """The current state as a ``ParticleFrame`` (fluid particles only, in id order)."""
        m, s = self.model, self.particles
        order = self._id_order()
        v = s.v[order]  # the gathers below are new arrays: the frame owns them
        # the drift is pointwise but for the pressure term's gradients, which need the
        # neighbour lists unless the last fraction step's are kept
        needs_lists = m.params.drift.tau_pressure > 0 and not s.galpha_valid
        if (self.pressure.lists.valid or not needs_lists) and s.count and s.mixed():
            drift = self._frame_drift()
            # slip and pressure terms, for output; the gradients of the last fraction step
            self.mixture.drift(m.params.drift.tau, drift, reuse_grad=True)
            v_gas = v + drift[order, m.ig, :]
        else:
            v_gas = v + 0.0  # v plus a zero drift, as a new array
        return ParticleFrame(
            time=float(self.time),
            particle_id=s.id[order],
            particle_x=s.x[order],
            particle_v=v,
            particle_alpha=s.alpha[order],
            particle_mass=m.v0 * s.rest_density[order],
            particle_rest_density=s.rest_density[order],
            smoothing_length=float(m.h),
            particle_v_gas=v_gas,
        )

    def _id_order(self) -> np.ndarray:
        """``argsort(particle_id)``: the last call's while it still sorts the ids.

        A coupled run builds a frame every step; the id order only changes where particles are
        re-ordered, emitted or removed, and checking it is a gather where sorting is a sort.
        Ids are unique, so any order that sorts them is the stable argsort.
        """
        order = self._frame_order
        ids = self.particles.id
        if order is not None and order.shape == ids.shape:
            g = ids[order]
            if bool(np.all(g[1:] > g[:-1])):
                return order
        order = np.argsort(ids, kind="stable")
        self._frame_order = order
        return order

    def _frame_drift(self) -> np.ndarray:
        """Zeroed scratch like ``particles.drift`` for the output drift (kept between frames)."""
        buf = self._frame_drift_buf
        if buf is None or buf.shape != self.particles.drift.shape:
            buf = np.zeros_like(self.particles.drift)
            self._frame_drift_buf = buf
        else:
            buf.fill(0.0)
        return buf

    # -- checkpoint --------------------------------------------------------------------------

    def state(self) -> dict:
        """Everything needed to continue the run bit for bit, as arrays."""
        s = self.particles
        st = {f"particle_{name}": getattr(s, name) for name in CHECKPOINT_FIELDS}
        st["scalars"] = np.array([self.time, self.gas_injected_m3, self.gas_produced_m3,
                                  self.gas_escaped_m3, self.gas_initial_m3, self._dt_last,
                                  self._mix_dt])  # fmt: skip
        st["counters"] = np.array([self.n_steps, self._next_id], dtype=np.int64)
        st["nozzle_owed"] = self.nozzle_owed
        st["rng_state"] = np.frombuffer(repr(self.rng.bit_generator.state).encode(), np.uint8)
        st.update(self.pressure.checkpoint())  # DFSPH: the solves' warm start
        if s.galpha_valid:  # the frames' gas velocities read them (``frame``)
            st["particle_galpha"] = s.galpha
        return st

    def load_state(self, st: dict) -> None:
        """Restore :meth:`state` (same params)."""
        s = self.particles
        for name in CARRIED:
            setattr(s, name, np.ascontiguousarray(st[f"particle_{name}"]))
        (self.time, self.gas_injected_m3, self.gas_produced_m3, self.gas_escaped_m3,
         self.gas_initial_m3, self._dt_last, self._mix_dt) = (float(v) for v in st["scalars"])  # fmt: skip
        self.n_steps, self._next_id = (int(v) for v in st["counters"])
        self.nozzle_owed = np.array(st["nozzle_owed"], dtype=np.float64)
        self.rng.bit_generator.state = ast.literal_eval(bytes(st["rng_state"]).decode())
        s.allocate_scratch()  # the drift too: it is zero after a re-order, as here
        self.pressure.resized(None)
        self.pressure.restore(st)
        if "particle_galpha" in st:
            s.galpha = np.array(st["particle_galpha"], dtype=np.float64)
            s.galpha_valid = True
        self.model.update_rest_properties(s)
        self.invalidate_neighbours()


#: The particle arrays of a checkpoint, in its order (``particle_<name>``).
CHECKPOINT_FIELDS = ("id", "x", "v", "a", "alpha", "drift", "v_mix")
