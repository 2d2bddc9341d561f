"""DFSPH: the wall sums far from and near the walls and the first divergence source against
brute force, a fast jet stays out of a thin plate."""

from __future__ import annotations

import numpy as np

from vfbubbles.core import sph
from vfbubbles.solvers.sph import (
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


def test_wall_sums_skip_the_fluid_far_from_walls_and_match_brute_force():
    r, n = 0.01, 9
    side = 2 * r * n
    p = SphParams(
        phases=PhaseParams(("water", "air"), (1000.0, 1.2), "air"),
        particle_radius=r,
        domain=DomainParams(lo=(0, 0, 0), hi=(side, side, 2 * side)),
        fluid_blocks=(FluidBlock(lo=(0, 0, 0), hi=(side, side, side), alpha=(1.0, 0.0)),),
        escape=EscapeParams(enabled=False),
        pressure="dfsph",
    )
    solver = SphSolver(p)
    v = np.random.default_rng(5).normal(0, 0.1, solver.particle_v.shape)
    solver.particle_v[:] = v
    solver.find_neighbours()
    x, xb, h = solver.particle_x, solver.model.boundary_x, solver.model.h
    db = np.linalg.norm(x[:, None] - xb[None], axis=-1)
    gb_ref = solver.model.vk * sph.kernel_gradient(x[:, None] - xb[None], h).sum(1)
    far = (db >= h).all(axis=1)
    assert far.sum() > 20 and (~far).sum() > 20  # both branches of the wall walk
    np.testing.assert_allclose(
        solver.pressure.fields.gb, gb_ref, rtol=1e-9, atol=1e-9 * abs(gb_ref).max()
    )
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    n_ref = solver.model.vk * (sph.kernel(d, h).sum(1) + sph.kernel(db, h).sum(1))
    np.testing.assert_allclose(solver.particle_n, n_ref, rtol=1e-12)
    assert (solver.pressure.fields.gb[far] == 0).all()
    # Dn/Dt from the same pass: the divergence solve's first source
    v = solver.particle_v  # re-ordered with the particles
    g = solver.model.vk * sph.kernel_gradient(x[:, None] - x[None], h)
    div_ref = (g * (v[:, None] - v[None])).sum((1, 2)) + (gb_ref * v).sum(1)
    np.testing.assert_allclose(
        solver.pressure.fields.div, div_ref, rtol=1e-9, atol=1e-9 * abs(div_ref).max()
    )
