"""The Lagrangian bubble model inside a primary loop: one secondary step per primary step.

The paper runs the bubble model at every primary step (8 steps a frame in its SPH scenes). A
solver that owns the loop feeds each step's particles to ``CoupledBubbles.step``; the model takes
one secondary step from the previous primary step to this one (``LagrangianBubbleModel.advance``
with ``substeps = 1``, so the results are those of the offline model on the same steps) and
returns the bubbles at that step.
"""

from __future__ import annotations

import dataclasses
import time

from vfbubbles.core.frames import ParticleFrame
from vfbubbles.core.phases import Phases
from vfbubbles.models.lagrangian.model import (
    LagrangianBubbleModel,
    LagrangianFrameResult,
    LagrangianParams,
)


class CoupledBubbles:
    """The Lagrangian bubble model stepped by a primary solver.

    Args:
        phases: The phases of the primary simulation.
        params: Model parameters; ``substeps`` is ignored (one secondary step per primary step).

    Attributes:
        model: The bubble model (``substeps = 1``).
        n_steps: Primary steps fed so far.
        seconds: Wall seconds spent in the bubble model, s.
    """

    def __init__(self, phases: Phases, params: LagrangianParams) -> None:
        self.params = dataclasses.replace(params, substeps=1)
        self.model = LagrangianBubbleModel(phases, self.params)
        self.n_steps = 0
        self.seconds = 0.0

    def step(self, frame: ParticleFrame) -> LagrangianFrameResult:
        """Advance the bubbles to the primary step ``frame`` (its time must increase).

        Returns:
            The bubbles and statistics at ``frame.time``; ``index`` counts primary steps.
        """
        t0 = time.perf_counter()
        result = self.model.advance(self.n_steps, frame)
        self.n_steps += 1
        self.seconds += time.perf_counter() - t0
        return result
