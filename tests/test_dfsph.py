"""DFSPH against solids: a fast jet stays out of a thin plate."""

from __future__ import annotations

import numpy as np

from vfbubbles.sphsolver import (
    DomainParams,
    EscapeParams,
    FluidBlock,
    PhaseParams,
    SolidBox,
    SphParams,
    SphSolver,
)


def test_dfsph_a_fast_jet_does_not_pass_a_thin_solid_plate():
    # a block thrown down at 10 m/s onto a plate one particle spacing thick
    r = 0.01
    p = SphParams(
        phases=PhaseParams(("water", "air"), (1000.0, 1.2), "air"),
        particle_radius=r,
        domain=DomainParams(lo=(0, 0, 0), hi=(0.4, 0.4, 1.2)),
        fluid_blocks=(FluidBlock(lo=(0.12, 0.12, 0.8), hi=(0.28, 0.28, 1.0), alpha=(1.0, 0.0)),),
        solids=(SolidBox(lo=(0.05, 0.05, 0.3), hi=(0.35, 0.35, 0.32)),),
        escape=EscapeParams(enabled=False),
        pressure="dfsph",
    )
    solver = SphSolver(p)
    solver.particle_v[:, 2] = -10.0
    last: dict[int, np.ndarray] = {}
    crossed = []

    def over_plate(x):  # inside the plate's footprint, away from its edges
        return (x[..., 0] > 0.08) & (x[..., 0] < 0.32) & (x[..., 1] > 0.08) & (x[..., 1] < 0.32)

    def on_step(f):
        for i, x in zip(f.particle_id.tolist(), f.particle_x, strict=True):
            y = last.get(i)
            if y is not None and over_plate(x) and over_plate(y) and y[2] > 0.31 > x[2]:
                crossed.append(i)
            last[i] = x

    solver.advance(0.3, on_step=on_step)
    assert solver.particle_x[:, 2].min() < 0.2  # the water went round the plate, down
    assert not crossed
