"""The built-in Eulerian liquid-gas grid solver (a drift-flux mixture model on a MAC grid).

Public API: ``GridSolverParams`` (and its parts), ``params_from_dict`` (from a TOML table),
``GridSolver`` (state and stepping) and ``simulate_grid`` (a run into a frame cache). See
``solver`` for the model.
"""

from vfbubbles.solvers.grid.drift import terminal_velocity
from vfbubbles.solvers.grid.params import (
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
from vfbubbles.solvers.grid.simulate import checkpoint_path, simulate_grid
from vfbubbles.solvers.grid.solver import GridSolver, StepReport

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
