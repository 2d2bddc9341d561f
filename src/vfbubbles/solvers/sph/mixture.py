"""The mixture model of the SPH solver: drift of the phases, fraction transport, reactions.

Fractions move far slower than sound, so they are transported on a longer step of their own
(:meth:`Mixture.transport_dt`; every few acoustic steps, and at the end of every frame): drift
velocities (slip under ``g - Du/Dt``, a pressure term, diffusion) drive antisymmetric, limited
pair fluxes (``kernels.fraction_outflow``, ``fraction_update``), so each phase's volume is
conserved exactly and fractions stay in [0, 1].
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vfbubbles.solvers.sph import kernels as K
from vfbubbles.solvers.sph.model import SphModel
from vfbubbles.solvers.sph.neighbours import NeighbourCache
from vfbubbles.solvers.sph.state import ParticleState

#: Courant number of the fraction step on the drift speed, and its explicit-diffusion number.
DRIFT_COURANT = 0.2
DIFFUSION_NUMBER = 0.2


class Mixture:
    """Drift and fraction transport of the particles ``particles``.

    Args:
        model: The fixed model data.
        particles: The particle state (its arrays are read and written in place).
        lists: ``lists()``: the CSR neighbour lists of the current particles.
    """

    def __init__(self, model: SphModel, particles: ParticleState,
                 lists: Callable[[], NeighbourCache]) -> None:  # fmt: skip
        self.model = model
        self.s = particles
        self.lists = lists

    def transport_dt(self) -> float:
        """Longest fraction-transport step: ``0.2 * 2r / (2 max_speed)`` (drift Courant number)
        and ``0.2 (h/2)^2 / D`` (explicit diffusion), s; the flux limiter keeps fractions
        bounded whatever the step."""
        p = self.model.params
        d = p.drift
        lim = DRIFT_COURANT * p.spacing / (2.0 * d.max_speed)
        if d.diffusion > 0:
            lim = min(lim, DIFFUSION_NUMBER * (0.5 * self.model.h) ** 2 / d.diffusion)
        return lim

    def fraction_gradients(self) -> None:
        """``kernels.fraction_gradients`` into ``galpha`` (current neighbour lists)."""
        m, s = self.model, self.s
        nl = self.lists()
        K.fraction_gradients(m.kind, m.h, m.vk, s.x, s.alpha, s.n, nl.offsets, nl.nbr, s.galpha)
        s.galpha_valid = True

    def drift(self, tau: float, out: np.ndarray, reuse_grad: bool = False) -> None:
        """Drift velocities (``kernels.drift_velocities``) with slip coefficient ``tau`` into
        ``out`` (n, K, 3) m/s.

        With ``reuse_grad``, the pressure term takes the fraction gradients of the last fraction
        step where they are kept (``tau_pressure p grad alpha`` is a small correction to the
        slip: a gradient one fraction step old is as good); else they are made afresh.
        """
        m, s = self.model, self.s
        d = m.params.drift
        if d.tau_pressure > 0 and not (reuse_grad and s.galpha_valid):
            self.fraction_gradients()
        K.drift_velocities(tau, d.tau_pressure, d.max_speed, m.gravity, m.phase_density, s.alpha,
                           s.rest_density, s.p, s.a_mix, s.galpha, out)  # fmt: skip

    def slip_acceleration(self, dt: float) -> None:
        """The slip term's acceleration Du/Dt into ``a_mix``, averaged over the fraction step
        ``dt`` (s): the velocity change since the last fraction update (the acoustic steps'
        accelerations are noisy)."""
        s = self.s
        d = self.model.params.drift
        np.subtract(s.v, s.v_mix, out=s.a_mix)
        if d.accel_time > dt:
            # low-passed further: v_mix is an exponential average of the velocity with time
            # constant accel_time, and (v - v_mix) w / dt its lagged derivative (exact for a
            # constant acceleration)
            w = dt / d.accel_time
            s.a_mix *= w / dt
            s.v_mix += dt * s.a_mix
        else:
            s.a_mix /= dt
            s.v_mix[:] = s.v

    def transport(self, dt: float) -> None:
        """One fraction step of ``dt`` s: slip acceleration, drift, hindering gas fraction,
        limited pair fluxes; ``alpha`` then holds the new fractions."""
        m, s = self.model, self.s
        d = m.params.drift
        nl = self.lists()
        self.slip_acceleration(dt)
        muscl = d.slip_scheme == "muscl"
        if d.tau_pressure > 0 or muscl:
            self.fraction_gradients()
        if d.tau_pressure > 0:  # the pressure term as drift velocities (slip is a pair term)
            self.drift(0.0, s.drift, reuse_grad=True)
        else:
            s.drift[:] = 0.0
        hold = s.hold
        if d.hindered_by in ("kernel", "resolved"):
            K.smoothed_gas_fraction(m.kind, m.h, m.vk, m.ig, s.x, s.alpha, s.n, nl.offsets,
                                    nl.nbr, hold)  # fmt: skip
        else:
            hold[:] = s.alpha[:, m.ig]
        f = K.FluxInputs(m.kind, m.h, m.vk, dt, d.diffusion, d.tau, d.hindrance, muscl,
                         m.phase_density, m.gravity, s.x, s.alpha, s.galpha, s.drift, s.a_mix,
                         hold, nl.offsets, nl.nbr, d.hindered_by == "resolved")  # fmt: skip
        K.fraction_outflow(f, s.flux, s.sum, s.limit)
        K.fraction_update(f, s.limit, s.flux, s.sum, s.alpha_new)
        s.alpha, s.alpha_new = s.alpha_new, s.alpha

    def react(self, dt: float) -> list[float]:
        """The reactions of ``SphParams.reactions`` over ``dt`` s; returns the gas volume each
        made, m^3."""
        m, s = self.model, self.s
        p = m.params
        made = []
        for r in p.reactions:
            ip = p.phase_index(r.product) if r.product else -1
            K.react(dt, p.phase_index(r.a), p.phase_index(r.b), m.ig, ip, r.rate, r.gas_share,
                    s.alpha, s.scratch)  # fmt: skip
            made.append(m.v0 * float(s.scratch.sum()))
        return made

    def escaping(self) -> int:
        """Flag (``flag``) the gas particles that escape at the free surface
        (``kernels.escape``); returns their number."""
        m, s = self.model, self.s
        e = m.params.escape
        nl = self.lists()
        return K.escape(m.ig, m.up, e.alpha, e.surface_density, m.h, s.x, s.alpha, s.n, s.normal,
                        nl.offsets, nl.nbr, s.flag)  # fmt: skip
