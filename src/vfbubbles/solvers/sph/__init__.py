"""Built-in mixture-model multi-fluid SPH (Ren et al. 2014 family) with gas sources and escape.

Every particle carries the volume fractions of all phases (liquids and one gas) and moves with
one velocity; phases move between particles by drift (slip under ``g - Du/Dt``, a pressure term,
diffusion), in antisymmetric, limited pair fluxes, so each phase's volume is conserved exactly
and fractions stay in [0, 1] summing to 1. Particles have one fixed volume ``(2r)^3``; mass and
rest density follow the fractions. Pressure: weakly compressible (Tait) on the relative number
density (Solenthaler and Pajarola 2008), boundary particles after Akinci et al. (2012) with the
hydrostatically extrapolated pressure of Adami et al. (2012). Large density ratios (1000:1 runs)
are made stable by giving each particle the inertia of the kernel-smoothed mixture (a gas-rich
particle among liquid carries the liquid it displaces, as an added mass) and a softer gas
(``gas_stiffness``); gas then rises mainly by the drift of its fraction. Nozzles emit gas
particles, reactions turn two liquids into gas (and a product), gas escapes at the free surface;
all are counted (``gas_injected_m3``, ``gas_produced_m3``, ``gas_escaped_m3``).

Public API: :class:`SphParams` and its parts, :func:`params_from_dict`, :class:`SphSolver`,
:func:`simulate_sph`, :func:`dambreak_params`.
"""

from vfbubbles.solvers.sph.params import (
    DomainParams,
    DriftParams,
    EscapeParams,
    FluidBlock,
    Nozzle,
    PhaseParams,
    Reaction,
    SolidBox,
    SphParams,
    params_from_dict,
)
from vfbubbles.solvers.sph.scenes import dambreak_params
from vfbubbles.solvers.sph.simulate import simulate_sph
from vfbubbles.solvers.sph.solver import SphSolver

__all__ = [
    "DomainParams",
    "DriftParams",
    "EscapeParams",
    "FluidBlock",
    "Nozzle",
    "PhaseParams",
    "Reaction",
    "SolidBox",
    "SphParams",
    "SphSolver",
    "dambreak_params",
    "params_from_dict",
    "simulate_sph",
]
