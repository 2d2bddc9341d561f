"""The SPH solver's changing state: every per-particle array, as one struct of arrays.

:class:`ParticleState` holds the arrays of the fluid particles, row ``i`` of each the same
particle. They fall in three groups, which behave differently when the particles are
re-ordered by cell, removed (escape) or added (nozzles):

* carried (:data:`CARRIED`): what the run needs from one step to the next; re-ordered with the
  particles;
* the last fraction step's output that a frame's gas velocity reads (``a_mix`` and, while
  ``galpha_valid``, ``galpha``); re-ordered with the particles;
* scratch: written by the kernels of every step before it is read; allocated afresh (with
  the same initial values every time) whenever the particle count or order changes.

The pressure solver's own per-particle arrays (DFSPH's) live with it
(``dfsph.DfsphFields``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vfbubbles.solvers.sph import kernels as K

#: The arrays carried from step to step (re-ordered, thinned and extended with the particles).
CARRIED = ("x", "v", "a", "alpha", "id", "v_mix")


class ParticleState:
    """The fluid particles, struct of arrays (n particles, K phases; all float64 unless said).

    Args:
        x, v, a, alpha, id, v_mix: The carried arrays (:data:`CARRIED`), as documented below;
            the rest is allocated by :meth:`allocate_scratch`.
    """

    #: Positions, (n, 3) float64, m.
    x: np.ndarray
    #: Velocities, (n, 3) float64, m/s.
    v: np.ndarray
    #: Accelerations of the last step, (n, 3) float64, m/s^2 (the time step's force limit).
    a: np.ndarray
    #: Volume fractions of the phases, (n, K) float64, 1 (each row sums to 1).
    alpha: np.ndarray
    #: Particle ids (unique, in creation order), (n,) int64.
    id: np.ndarray
    #: The velocity at the last fraction step, low-passed (``DriftParams.accel_time``), (n, 3)
    #: float64, m/s.
    v_mix: np.ndarray
    #: The slip acceleration ``Du/Dt`` of the last fraction step, (n, 3) float64, m/s^2.
    a_mix: np.ndarray
    #: Fraction gradients ``grad alpha_k`` (``kernels.fraction_gradients``), (n, K, 3) float64,
    #: 1/m; meaningful while ``galpha_valid``.
    galpha: np.ndarray
    #: Whether ``galpha`` holds the fraction gradients of these particles.
    galpha_valid: bool
    #: Drift of each phase relative to ``v`` (the last fraction step's; zero after a re-order),
    #: (n, K, 3) float64, m/s.
    drift: np.ndarray
    #: Mixture rest density ``rho0_i = sum_k alpha_ik rho_k``, (n,) float64, kg/m^3.
    rest_density: np.ndarray
    #: Tait stiffness ``B_i`` (softer with gas, ``SphParams.gas_stiffness``), (n,) float64, Pa.
    stiffness: np.ndarray
    #: Kinematic viscosity (``SphParams.gas_viscosity`` with gas), (n,) float64, m^2/s.
    nu: np.ndarray
    #: Gas fraction that hinders the slip (own or kernel-smoothed), (n,) float64, 1.
    hold: np.ndarray
    #: Relative number density ``n_i`` (1 at rest), (n,) float64, 1.
    n: np.ndarray
    #: Pressure, (n,) float64, Pa.
    p: np.ndarray
    #: Outward surface normal ``-V0 sum_j grad_i W_ij``, (n, 3) float64, 1/m.
    normal: np.ndarray
    #: Squared sound speed, (n,) float64, m^2/s^2.
    c2: np.ndarray
    #: Inertial density (kernel-smoothed mixture rest density), (n,) float64, kg/m^3.
    inertia: np.ndarray
    #: ``p_i / n_i^2``, (n,) float64, Pa.
    pn2: np.ndarray
    #: ``1 / n_i``, (n,) float64, 1.
    inv_n: np.ndarray
    #: The fraction fluxes' limiter of each particle, (n,) float64, 1 (in [0, 1]).
    limit: np.ndarray
    #: The fraction step's output fractions (swapped with ``alpha``), (n, K) float64, 1.
    alpha_new: np.ndarray
    #: Summed fraction outflow of each particle and phase, (n, K) float64, 1.
    flux: np.ndarray
    #: Summed fraction inflow of each particle and phase, (n, K) float64, 1.
    sum: np.ndarray
    #: Per-particle scratch (gas made by a reaction), (n,) float64, 1.
    scratch: np.ndarray
    #: Per-particle flag (escaping), (n,) uint8.
    flag: np.ndarray

    def __init__(self, x: np.ndarray, v: np.ndarray, a: np.ndarray, alpha: np.ndarray,
                 id: np.ndarray, v_mix: np.ndarray) -> None:  # fmt: skip
        self.x, self.v, self.a, self.alpha, self.id, self.v_mix = x, v, a, alpha, id, v_mix
        self.allocate_scratch()

    @property
    def count(self) -> int:
        """Number of particles ``n``."""
        return int(self.x.shape[0])

    @property
    def n_phases(self) -> int:
        """Number of phases ``K``."""
        return int(self.alpha.shape[1])

    def mixed(self) -> bool:
        """Whether more than one phase is present (else the mixture terms vanish)."""
        if self.count == 0:
            return False
        return K.phases_present(self.alpha) > 1

    def allocate_scratch(self) -> None:
        """(Re)allocate every array but the carried ones, at its initial value, and forget the
        fraction gradients."""
        n, nk = self.count, self.n_phases
        self.rest_density = np.empty(n)
        self.stiffness = np.empty(n)
        self.nu = np.empty(n)
        self.hold = np.zeros(n)
        self.n = np.ones(n)
        self.p = np.zeros(n)
        self.normal = np.zeros((n, 3))
        self.c2 = np.zeros(n)
        self.inertia = np.empty(n)
        self.pn2 = np.zeros(n)
        self.inv_n = np.ones(n)
        self.drift = np.zeros((n, nk, 3))
        self.limit = np.ones(n)
        self.alpha_new = np.empty((n, nk))
        self.galpha = np.zeros((n, nk, 3))
        self.galpha_valid = False
        self.a_mix = np.zeros((n, 3))
        self.flux = np.empty((n, nk))
        self.sum = np.empty((n, nk))
        self.scratch = np.zeros(n)
        self.flag = np.zeros(n, dtype=np.uint8)

    def remap(self, carried: Callable[[str, np.ndarray], np.ndarray],
              fraction: Callable[[np.ndarray], np.ndarray]) -> None:  # fmt: skip
        """Re-order, thin or extend the particles.

        Args:
            carried: ``carried(name, array)``: the new array of each carried field (C order).
            fraction: ``fraction(array)``: the new ``a_mix`` and, while valid, ``galpha``.

        The scratch is allocated afresh for the new count.
        """
        kept = {"a_mix": fraction(self.a_mix)}
        if self.galpha_valid:
            kept["galpha"] = fraction(self.galpha)
        for name in CARRIED:
            setattr(self, name, np.ascontiguousarray(carried(name, getattr(self, name))))
        self.allocate_scratch()
        for name, value in kept.items():
            setattr(self, name, np.ascontiguousarray(value))
        self.galpha_valid = "galpha" in kept

    def take(self, index: np.ndarray) -> None:
        """Keep the particles ``index`` (an (n,) bool mask or int64 indices), in that order."""
        self.remap(lambda name, a: a[index], lambda a: a[index])

    def extend(self, new: dict[str, np.ndarray]) -> None:
        """Append ``m`` particles: ``new`` gives the carried fields of the new rows (the rest are
        zero; no slip acceleration or fraction gradients until the next fraction step)."""
        m = next(iter(new.values())).shape[0]

        def rows(name, a):
            return np.concatenate([a, new[name] if name in new else np.zeros((m, *a.shape[1:]))])

        self.remap(rows, lambda a: np.concatenate([a, np.zeros((m, *a.shape[1:]))]))
