"""The Lagrangian bubble model inside a primary loop: one secondary step per primary step.

The paper runs the bubble model at every primary step (8 steps a frame in its SPH scenes). A
solver that owns the loop feeds each step's particles to ``CoupledBubbles.step``; the model takes
one secondary step from the previous primary step to this one (``run_lagrangian`` with
``substeps = 1`` over the sequence of primary steps, so the results are those of the offline
model on the same steps) and returns the bubbles at that step.
"""

from __future__ import annotations

import dataclasses
import time

from vfbubbles.core.frames import ParticleFrame
from vfbubbles.core.phases import Phases
from vfbubbles.models.lagrangian.model import (
    LagrangianFrameResult,
    LagrangianParams,
    run_lagrangian,
)


class _Feed:
    """A one-slot iterator: the next primary step, pushed by ``CoupledBubbles.step``."""

    def __init__(self) -> None:
        self.item: tuple[int, ParticleFrame] | None = None

    def __iter__(self) -> _Feed:
        return self

    def __next__(self) -> tuple[int, ParticleFrame]:
        item, self.item = self.item, None
        if item is None:
            raise StopIteration
        return item


class CoupledBubbles:
    """The Lagrangian bubble model stepped by a primary solver.

    Args:
        phases: The phases of the primary simulation.
        params: Model parameters; ``substeps`` is ignored (one secondary step per primary step).

    Attributes:
        n_steps: Primary steps fed so far.
        seconds: Wall seconds spent in the bubble model, s.
    """

    def __init__(self, phases: Phases, params: LagrangianParams) -> None:
        self.params = dataclasses.replace(params, substeps=1)
        self._feed = _Feed()
        self._results = run_lagrangian(self._feed, phases, self.params)
        self.n_steps = 0
        self.seconds = 0.0

    def step(self, frame: ParticleFrame) -> LagrangianFrameResult:
        """Advance the bubbles to the primary step ``frame`` (its time must increase).

        Returns:
            The bubbles and statistics at ``frame.time``; ``index`` counts primary steps.
        """
        t0 = time.perf_counter()
        self._feed.item = (self.n_steps, frame)
        result = next(self._results)
        self.n_steps += 1
        self.seconds += time.perf_counter() - t0
        return result
