"""The coupled bubble model gives exactly the offline model's results on the same primary steps."""

from __future__ import annotations

import numpy as np
import pytest

from vfbubbles.core.frames import FrameError
from vfbubbles.models.coupled import CoupledBubbles
from vfbubbles.models.lagrangian.model import LagrangianParams, run_lagrangian
from vfbubbles.models.lagrangian.reference import PHASES, random_sequence


@pytest.mark.parametrize("seed", [3, 11])
def test_coupled_equals_offline_with_one_substep(seed):
    steps = random_sequence(seed, n_frames=5)
    params = LagrangianParams(substeps=8, min_volume=0.0, seed=seed)
    offline = list(run_lagrangian(steps, PHASES, LagrangianParams(substeps=1, min_volume=0.0,
                                                                  seed=seed)))  # fmt: skip
    model = CoupledBubbles(PHASES, params)
    for (_, frame), ref in zip(steps, offline, strict=True):
        got = model.step(frame)
        assert got.stats == ref.stats
        for name in ref.bubbles:
            np.testing.assert_array_equal(got.bubbles[name], ref.bubbles[name])
    assert model.n_steps == 5 and model.seconds > 0


def test_coupled_rejects_time_going_back():
    steps = random_sequence(2, n_frames=2)
    model = CoupledBubbles(PHASES, LagrangianParams(min_volume=0.0))
    model.step(steps[1][1])
    with pytest.raises(FrameError, match="increasing time"):
        model.step(steps[0][1])
