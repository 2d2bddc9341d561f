"""vfbubbles: bubbles of every size from volume-fraction multi-fluid simulations.

Implements Ren, Jiang, Li and Lin, "A simple approach for bubble modelling from multiphase fluid
simulation", Computational Visual Media 1(2), 2015.
"""

__version__ = "0.1.0"

from vfbubbles.core.categories import BubbleKind, categorize
from vfbubbles.core.frames import Boundary, FrameError, GridFrame, ParticleFrame, UniformGrid
from vfbubbles.core.phases import Phases, mass_fractions, volume_fractions
from vfbubbles.models.eulerian.model import (
    EulerianBubbleModel,
    EulerianParams,
    VelocitySource,
    run_eulerian,
)
from vfbubbles.models.lagrangian.model import (
    LagrangianBubbleModel,
    LagrangianParams,
    run_lagrangian,
)

__all__ = [
    "Boundary",
    "BubbleKind",
    "EulerianBubbleModel",
    "EulerianParams",
    "FrameError",
    "GridFrame",
    "LagrangianBubbleModel",
    "LagrangianParams",
    "ParticleFrame",
    "Phases",
    "UniformGrid",
    "VelocitySource",
    "__version__",
    "categorize",
    "mass_fractions",
    "run_eulerian",
    "run_lagrangian",
    "volume_fractions",
]
