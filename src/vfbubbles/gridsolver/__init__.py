"""The built-in Eulerian liquid-gas grid solver (a drift-flux mixture model on a MAC grid).

Public API: ``GridSolverParams`` (and its parts), ``params_from_dict`` (from a TOML table),
``GridSolver`` (state and stepping) and ``simulate_grid`` (a run into a frame cache). See
``solver`` for the model.
"""

from .drift import terminal_velocity
from .params import (
    Box,
    DomainParams,
    FluidParams,
    GasRegion,
    GridSolverParams,
    InitialParams,
    InletParams,
    NumericsParams,
    OutletParams,
    params_from_dict,
)
from .simulate import checkpoint_path, simulate_grid
from .solver import GridSolver, StepReport

__all__ = [
    "Box",
    "DomainParams",
    "FluidParams",
    "GasRegion",
    "GridSolver",
    "GridSolverParams",
    "InitialParams",
    "InletParams",
    "NumericsParams",
    "OutletParams",
    "StepReport",
    "checkpoint_path",
    "params_from_dict",
    "simulate_grid",
    "terminal_velocity",
]
