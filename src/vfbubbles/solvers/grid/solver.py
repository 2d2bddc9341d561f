"""The liquid-gas mixture solver: state, one time step, frames and checkpoints.

Model (a drift-flux mixture model on a MAC grid, in the spirit of Manninen et al. 1996): the
gas volume fraction ``a`` per cell; the volumetric mixture velocity ``j = a u_g + (1 - a) u_l``
normal to each face, solenoidal because both phases are incompressible; mixture density
``rho = a rho_g + (1 - a) rho_l`` and viscosity likewise. One step of ``dt``:

1. gas transport with ``j^n`` and the slip ``s^n`` (``transport``): conservative and bounded;
2. momentum: semi-Lagrangian self-advection of j, gravity, explicit viscous diffusion with
   ``nu = mu / rho`` of the new densities;
3. projection with the new face densities (``projection``): walls, solids and inlets fix the
   normal velocity, outlets hold the hydrostatic pressure of the fluid inside;
4. slip from the new pressure (``drift``): bubbles in liquid, droplets in gas-rich cells.

Limits: both phases are incompressible and isothermal (no gas expansion with pressure or
heat); walls are free-slip for the tangential velocity (viscous diffusion sees no wall shear);
the gas transport is first order (Godunov) and the momentum advection first-order semi-
Lagrangian, so both are diffusive at coarse resolution; gravity must lie along one axis.

The free surface is where the liquid ends: above it the cells hold gas (``a = 1``); the
projection with the 1000:1 density jump keeps the liquid in hydrostatic balance below it, and
bubbles rising through it leave their gas in the gas region (the drift flux into a full gas cell
is zero, so the surface moves as the liquid gives up its gas).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vfbubbles.core.frames import GridFrame, UniformGrid
from vfbubbles.core.phases import Phases
from vfbubbles.solvers.grid import kernels as k
from vfbubbles.solvers.grid.domain import Domain, build_domain, ghost_pressure
from vfbubbles.solvers.grid.drift import slip_velocity
from vfbubbles.solvers.grid.params import GridSolverParams
from vfbubbles.solvers.grid.projection import PressureSolver
from vfbubbles.solvers.grid.transport import stable_dt, transport_gas_fraction

STATE_ARRAYS = (
    "cell_alpha",
    *(f"face_j{a}" for a in range(3)),
    *(f"face_slip{a}" for a in range(3)),
    *(f"face_slip_bubble{a}" for a in range(3)),
    *(f"face_slip_droplet{a}" for a in range(3)),
    "cell_p",
)


@dataclass
class StepReport:
    """What one step did.

    Attributes:
        dt: Step length, s.
        gas_in: Gas volume that entered through the boundary, m^3.
        gas_out: Gas volume that left, m^3.
        clipped: Gas volume added by clipping fractions to [0, 1] (rounding level), m^3.
        cg_iterations: Iterations of the pressure solve.
        max_divergence: Largest ``|div j| dt`` after the projection (volume fraction per step).
    """

    dt: float
    gas_in: float
    gas_out: float
    clipped: float
    cg_iterations: int
    max_divergence: float


class GridSolver:
    """The solver state (struct-of-arrays) and its time stepping.

    Args:
        params: The scene.

    Attributes:
        params: The parameters.
        domain: Geometry and boundary values.
        grid: The cache grid (outlet faces open).
        phases: Liquid and gas.
        time: Simulated time, s.
        n_steps: Steps taken.
        cell_alpha: Gas volume fraction, (nx, ny, nz) float64.
        face_j: Mixture volumetric velocity normal to the faces, list of 3 face arrays, m/s.
        face_slip: Slip velocity normal to the faces, list of 3 face arrays, m/s.
        face_slip_bubble: The bubble-regime slip (Newton start values), list of 3, m/s.
        face_slip_droplet: The droplet-regime slip, list of 3, m/s.
        cell_p: Pressure, (nx, ny, nz) Pa (0 at the domain top in hydrostatic balance).
    """

    def __init__(self, params: GridSolverParams) -> None:
        self.params = params
        self.domain: Domain = build_domain(params)
        self.grid: UniformGrid = self.domain.uniform_grid(params.domain.origin)
        fl = params.fluids
        self.phases = Phases.two_phase(
            fl.liquid_name, fl.gas_name, fl.liquid_density, fl.gas_density
        )
        self.up = params.up_axis
        self.g = np.asarray(fl.gravity, dtype=np.float64)
        self.g_up = float(abs(self.g[self.up]))
        nm = params.numerics
        self.pressure = PressureSolver(self.domain, nm.pressure_rtol, nm.pressure_maxiter)
        self.time = 0.0
        self.n_steps = 0
        self._initial_state()

    # -- state -----------------------------------------------------------------------------------

    def _initial_state(self) -> None:
        p = self.params
        d = self.domain
        centres = self.grid.cell_centres()
        alpha = np.full(d.shape, p.initial.gas_fraction)
        level = p.initial.liquid_level
        if level is not None:
            lo = centres[..., self.up] - 0.5 * d.h[self.up]
            wet = np.clip((level - lo) / d.h[self.up], 0.0, 1.0)  # liquid-filled part of a cell
            if self.g[self.up] > 0:  # gravity along +axis: the liquid sits at the top
                wet = 1.0 - wet
            alpha = 1.0 - wet * (1.0 - alpha)
        for reg in p.initial.gas_regions:
            inside = np.ones(d.shape, dtype=bool)
            for a in range(3):
                inside &= (centres[..., a] >= reg.region.lower[a]) & (
                    centres[..., a] <= reg.region.upper[a]
                )
            alpha[inside] = reg.gas_fraction
        alpha[d.cell_solid] = 0.0
        self.cell_alpha = alpha
        self.face_j = []
        for a in range(3):
            f = np.full(d.face_kind[a].shape, p.initial.velocity[a])
            fixed = d.face_kind[a] == k.FACE_FIXED
            f[fixed] = d.face_fixed[a][fixed]
            self.face_j.append(f)
        self.cell_p = np.zeros(d.shape)
        self.face_slip_bubble = [np.zeros(kind.shape) for kind in d.face_kind]
        self.face_slip_droplet = [np.zeros(kind.shape) for kind in d.face_kind]
        rho_f, _ = self._face_density_viscosity()
        # The initial velocity made solenoidal (pressure discarded) ...
        self._project(self.face_j, rho_f, 1.0, pressure_only=False, zero_ghost=True)
        # ... and the initial pressure: that of a unit-time gravity impulse, with zero velocity
        # on every fixed face, which is the hydrostatic pressure where the layers are level.
        impulse = []
        for a in range(3):
            f = np.where(d.face_kind[a] == k.FACE_FIXED, 0.0, self.g[a])
            impulse.append(f)
        self.cell_p = self._hydrostatic_cells()
        self._project(impulse, rho_f, 1.0, pressure_only=True)
        self.pressure.invalidate()

    def _cell_density(self) -> np.ndarray:
        fl = self.params.fluids
        rho = self.cell_alpha * fl.gas_density + (1.0 - self.cell_alpha) * fl.liquid_density
        return np.where(self.domain.cell_solid, fl.liquid_density, rho)

    def _face_density_viscosity(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        fl = self.params.fluids
        rho_c = self._cell_density()
        mu_c = self.cell_alpha * fl.gas_viscosity + (1.0 - self.cell_alpha) * fl.liquid_viscosity
        rho_f, mu_f = [], []
        for a in range(3):
            r = np.empty(self.domain.face_kind[a].shape)
            m = np.empty_like(r)
            k.face_average(rho_c, a, r)
            k.face_average(mu_c, a, m)
            rho_f.append(r)
            mu_f.append(m)
        return rho_f, mu_f

    def _hydrostatic_cells(self) -> np.ndarray:
        p = np.zeros(self.domain.shape)
        k.hydrostatic_pressure(
            self._cell_density(), self.up, self.g_up, float(self.domain.h[self.up]), p
        )
        return p

    def _project(
        self,
        face_u: list[np.ndarray],
        rho_f: list[np.ndarray],
        dt: float,
        pressure_only: bool,
        zero_ghost: bool = False,
    ) -> tuple[int, float]:
        """Project ``face_u`` in place (unless ``pressure_only``); update pressure and slip.

        Outlets hold the hydrostatic pressure, or 0 with ``zero_ghost`` (a velocity without
        gravity projected on its own).
        """
        d = self.domain
        div = np.empty(d.shape)
        k.divergence(*face_u, d.cell_solid, d.h, div)
        p_h = self._hydrostatic_cells()
        pghost = ghost_pressure(d, p_h, self._cell_density(), self.up, self.g_up)
        if zero_ghost:
            pghost = [np.zeros_like(g) for g in pghost]
        p, info = self.pressure.solve(div, rho_f, pghost, dt, self.cell_p)
        grads, alphas = [], []
        target = [u.copy() for u in face_u] if pressure_only else face_u
        for a in range(3):
            grad = np.empty_like(target[a])
            k.pressure_correct(target[a], d.face_kind[a], rho_f[a], pghost[a], p, a, d.h, dt, grad)
            grads.append(grad)
            fa = np.empty_like(target[a])
            k.face_average(self.cell_alpha, a, fa)
            alphas.append(fa)
        self.cell_p = p
        self.face_slip = slip_velocity(
            grads, alphas, d.face_kind, self.params.fluids, self.face_slip_bubble,
            self.face_slip_droplet,
        )  # fmt: skip
        k.divergence(*target, d.cell_solid, d.h, div)
        return info.iterations, float(np.abs(div).max()) * dt

    def stable_dt(self) -> float:
        """Largest step (s) the CFL, viscous and ``max_dt`` limits allow now."""
        nm = self.params.numerics
        dt = min(stable_dt(self.face_j, self.face_slip, self.domain, nm.cfl), nm.max_dt)
        fl = self.params.fluids
        nu = max(fl.liquid_viscosity / fl.liquid_density, fl.gas_viscosity / fl.gas_density)
        if nu > 0:
            dt = min(dt, 0.45 / (nu * float(np.sum(1.0 / self.domain.h**2))))
        return dt

    # -- stepping --------------------------------------------------------------------------------

    def step(self, dt: float) -> StepReport:
        """Advance by ``dt`` seconds (the caller keeps ``dt <= stable_dt()``)."""
        d = self.domain
        alpha, vin, vout, clipped = transport_gas_fraction(
            self.cell_alpha, self.face_j, self.face_slip, d, dt
        )
        self.cell_alpha = alpha
        rho_f, mu_f = self._face_density_viscosity()
        new_j = []
        for a in range(3):
            adv = np.empty_like(self.face_j[a])
            k.advect_faces(*self.face_j, d.face_kind[a], a, d.h, dt, adv)
            out = np.empty_like(adv)
            k.face_forces(adv, d.face_kind[a], rho_f[a], mu_f[a], float(self.g[a]), d.h, dt, out)
            new_j.append(out)
        iters, max_div = self._project(new_j, rho_f, dt, pressure_only=False)
        self.face_j = new_j
        self.time += dt
        self.n_steps += 1
        return StepReport(dt, vin, vout, clipped, iters, max_div)

    def advance_to(self, t_end: float, min_steps: int) -> list[StepReport]:
        """Step to ``t_end`` in at least ``min_steps`` equal-or-shorter steps, each CFL-stable.

        The pressure preconditioner is rebuilt at the start, so a run resumed from a checkpoint
        at this time continues exactly as the uninterrupted one.
        """
        self.pressure.invalidate()
        reports = []
        done = 0
        while True:
            remaining = t_end - self.time
            if remaining <= 1e-12 * max(1.0, abs(t_end)):
                break
            n_left = max(min_steps - done, math.ceil(remaining / self.stable_dt() - 1e-9), 1)
            reports.append(self.step(remaining / n_left))
            done += 1
        self.time = float(t_end)
        return reports

    # -- output and checkpoints ------------------------------------------------------------------

    def gas_volume(self) -> float:
        """Gas volume in the domain, m^3."""
        return float(self.cell_alpha.sum() * np.prod(self.domain.h))

    def cell_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """Liquid and gas velocity at cell centres, each (nx, ny, nz, 3) float64, m/s."""
        s = self.domain.shape
        u_l = np.empty((*s, 3))
        u_g = np.empty((*s, 3))
        k.cell_centre_velocities(
            *self.face_j, *self.face_slip, self.cell_alpha, self.domain.cell_solid, u_l, u_g
        )
        return u_l, u_g

    def cell_divergence(self) -> np.ndarray:
        """Discrete divergence of the mixture velocity, (nx, ny, nz) 1/s."""
        div = np.empty(self.domain.shape)
        k.divergence(*self.face_j, self.domain.cell_solid, self.domain.h, div)
        return div

    def frame(self, time: float | None = None) -> GridFrame:
        """The current state as a cache frame (at ``time``, default the solver's time)."""
        u_l, u_g = self.cell_velocities()
        fl = self.params.fluids
        alpha = np.clip(self.cell_alpha, 0.0, 1.0)
        return GridFrame.from_densities(
            self.time if time is None else time, alpha, fl.liquid_density, fl.gas_density,
            u_l, u_g, self.domain.cell_solid.copy(),
        )  # fmt: skip

    def state(self) -> dict[str, np.ndarray]:
        """The arrays a checkpoint holds (copies) plus time and step count."""
        arrays = {
            "cell_alpha": self.cell_alpha,
            **{f"face_j{a}": self.face_j[a] for a in range(3)},
            **{f"face_slip{a}": self.face_slip[a] for a in range(3)},
            **{f"face_slip_bubble{a}": self.face_slip_bubble[a] for a in range(3)},
            **{f"face_slip_droplet{a}": self.face_slip_droplet[a] for a in range(3)},
            "cell_p": self.cell_p,
        }
        out = {name: np.array(v, copy=True) for name, v in arrays.items()}
        out["time"] = np.array(self.time)
        out["n_steps"] = np.array(self.n_steps)
        return out

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore ``state()`` output (shapes checked)."""
        for name in STATE_ARRAYS:
            if name not in state:
                raise ValueError(f"grid solver checkpoint: array {name} is missing")
        if state["cell_alpha"].shape != self.domain.shape:
            raise ValueError(
                f"grid solver checkpoint: cell_alpha has shape {state['cell_alpha'].shape}, "
                f"expected {self.domain.shape}"
            )
        self.cell_alpha = np.array(state["cell_alpha"], dtype=np.float64)
        self.face_j = [np.array(state[f"face_j{a}"], dtype=np.float64) for a in range(3)]
        self.face_slip = [np.array(state[f"face_slip{a}"], dtype=np.float64) for a in range(3)]
        self.face_slip_bubble = [
            np.array(state[f"face_slip_bubble{a}"], dtype=np.float64) for a in range(3)
        ]
        self.face_slip_droplet = [
            np.array(state[f"face_slip_droplet{a}"], dtype=np.float64) for a in range(3)
        ]
        self.cell_p = np.array(state["cell_p"], dtype=np.float64)
        self.time = float(state["time"])
        self.n_steps = int(state["n_steps"])
        self.pressure.invalidate()
