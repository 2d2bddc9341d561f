"""``substeps = "auto"``: the step count from the flow (``models.time_steps``), on both models."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vfbubbles import EulerianParams, run_eulerian
from vfbubbles.core.failures import MAX_SUBSTEPS
from vfbubbles.models.lagrangian.model import LagrangianParams, run_lagrangian
from vfbubbles.models.lagrangian.reference import DX, PHASES, random_sequence
from vfbubbles.models.time_steps import (
    MAX_MOVE_PER_STEP,
    check_substeps,
    grid_moves,
    particle_moves,
    steps_for,
)
from vfbubbles.solvers.synthetic import swirl_frames, swirl_grid


def test_steps_for_is_the_ceiling_within_bounds():
    assert steps_for(0.0) == 1
    assert steps_for(0.3) == 1
    assert steps_for(1.0) == 1
    assert steps_for(1.01) == 2
    assert steps_for(7.5) == 8
    assert steps_for(1e9) == MAX_SUBSTEPS
    assert steps_for(math.inf) == MAX_SUBSTEPS


def test_check_substeps_takes_auto_or_a_count():
    check_substeps("auto")
    check_substeps(1)
    for bad in ("fast", 0, MAX_SUBSTEPS + 1, 2.5):
        with pytest.raises(ValueError, match="substeps"):
            check_substeps(bad)


def test_grid_moves_takes_the_fastest_axis_where_bubbles_may_be():
    u_a = np.zeros((4, 3))
    u_b = np.zeros((4, 3))
    u_a[0] = (0.1, 0.0, 0.0)  # 0.1 m/s in x, cells 0.01 m: 5 cells in 0.5 s
    u_b[1] = (0.0, -0.3, 0.0)  # 0.3 m/s in y, cells 0.02 m: 7.5 cells
    u_a[2] = (9.0, 9.0, 9.0)  # fast, but where no bubble may be
    where = np.array([True, True, False, False])
    cell = np.array([0.01, 0.02, 0.01])
    assert grid_moves(u_a, u_b, where, cell, 0.5) == pytest.approx(7.5)
    assert grid_moves(u_a, u_b, np.zeros(4, bool), cell, 0.5) == 0.0


def test_particle_moves_uses_the_speed_over_the_spacing():
    u_a = np.array([[0.3, 0.4, 0.0], [5.0, 0.0, 0.0]])  # 0.5 m/s; the second has no gas
    u_b = np.array([[0.0, 0.0, 0.2]])
    got = particle_moves(u_a, u_b, np.array([True, False]), np.array([True]), 0.01, 0.04)
    assert got == pytest.approx(0.5 * 0.04 / 0.01)


def test_grid_auto_picks_the_count_and_equals_that_fixed_count():
    """On the swirl column, ``auto`` takes per frame the count that keeps every move within a
    cell, and its bubbles are those of a run with that count given."""
    grid = swirl_grid((8, 8, 30), 0.01)
    frames = list(swirl_frames(grid, 4, fps=5.0))
    auto = list(run_eulerian(grid, iter(frames), EulerianParams(substeps="auto", min_volume=0.0)))
    steps = [r.stats["substeps"] for r in auto]
    assert steps[0] == 0  # the first frame spawns, no step
    for (_, a), (_, b), n in zip(frames[:-1], frames[1:], steps[1:], strict=True):
        u = [np.abs(f.cell_u_gas if f.cell_u_gas is not None else f.cell_u_liquid) for f in (a, b)]
        gas = (a.cell_alpha_g > 0) | (b.cell_alpha_g > 0)
        if a.cell_solid is not None:
            gas &= ~(a.cell_solid | b.cell_solid)
        fastest = max(float(x[gas].max()) for x in u) * (b.time - a.time) / 0.01
        assert n == max(1, math.ceil(fastest / MAX_MOVE_PER_STEP)) and n > 1
    n = steps[1]
    fixed = list(run_eulerian(grid, iter(frames[:2]), EulerianParams(substeps=n, min_volume=0.0)))
    for key in ("x", "volume", "id"):
        np.testing.assert_array_equal(auto[1].bubbles[key], fixed[1].bubbles[key])


def test_particle_auto_picks_the_count_and_equals_that_fixed_count():
    # the frames 0.2 s apart instead of 0.04: a few spacings a frame
    frames = [(i, dataclasses.replace(f, time=5 * f.time))
              for i, f in random_sequence(5, n_frames=3, churn=False)]  # fmt: skip
    params = dict(min_volume=0.0, correction="persistent")
    auto = list(run_lagrangian(iter(frames), PHASES, LagrangianParams(substeps="auto", **params)))
    n = auto[1].stats["substeps"]
    (_, a), (_, b) = frames[0], frames[1]
    u = [f.particle_v_gas if f.particle_v_gas is not None else f.particle_v for f in (a, b)]
    gas = [f.particle_alpha[:, 1] > 0 for f in (a, b)]
    fastest = max(float(np.sqrt((x[g] ** 2).sum(1)).max()) for x, g in zip(u, gas, strict=True))
    assert n == max(1, math.ceil(fastest * (b.time - a.time) / DX)) and n > 1
    fixed = list(run_lagrangian(iter(frames[:2]), PHASES, LagrangianParams(substeps=n, **params)))
    for key in ("x", "volume", "id"):
        np.testing.assert_array_equal(auto[1].bubbles[key], fixed[1].bubbles[key])


def test_particle_auto_takes_one_step_where_there_is_no_gas():
    """No gas in either frame (an empty frame included): one step, not the cap (the spacing of
    an empty frame is not a number)."""
    frames = [(i, dataclasses.replace(f, particle_alpha=np.stack(
        [np.ones(f.particle_alpha.shape[0]), np.zeros(f.particle_alpha.shape[0])], axis=1)))
        for i, f in random_sequence(3, n_frames=2, churn=False)]  # fmt: skip
    got = list(run_lagrangian(iter(frames), PHASES, LagrangianParams(substeps="auto")))
    assert got[1].stats["substeps"] == 1
