"""Built-in mixture-model multi-fluid SPH (Ren et al. 2014 family) with gas sources and escape.

Public API: :class:`SphParams` and its parts, :func:`params_from_dict`, :class:`SphSolver`,
:func:`simulate_sph`, :func:`dambreak_params`.
"""

from .params import (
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
from .scenes import dambreak_params
from .simulate import simulate_sph
from .solver import SphSolver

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
