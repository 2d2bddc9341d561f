"""Physics and invariants of the Eulerian bubble model (paper Sec. 4.2) on whole sequences."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vfbubbles import (
    BubbleKind,
    EulerianBubbleModel,
    EulerianParams,
    FrameError,
    GridFrame,
    UniformGrid,
    run_eulerian,
)
from vfbubbles.core.phases import gas_mass_fraction_two_phase
from vfbubbles.models.base import BubbleModel
from vfbubbles.models.eulerian import kernels as k
from vfbubbles.models.eulerian import reference as ref
from vfbubbles.models.eulerian.model import CELL_MEDIUM
from vfbubbles.models.eulerian.simd import SIMD_ENV
from vfbubbles.solvers.synthetic import swirl_frames, swirl_grid


def run(grid, frames, params, steps=None):
    """All frame results, and every step's (fields, residual) when ``steps`` is a list."""
    hook = None if steps is None else (lambda f, r: steps.append((f, r)))
    return list(run_eulerian(grid, frames, params, on_step=hook))


def random_sequence(seed: int, n_frames: int = 3):
    """Random fields and flows on a small grid: gas regions, solids, open and wall faces."""
    rng = np.random.default_rng(seed)
    shape = tuple(int(s) for s in rng.integers(2, 7, 3))
    dx = rng.uniform(0.01, 0.05, 3)
    bnd = {
        f: ("open" if rng.uniform() < 0.5 else "wall") for f in ("x-", "x+", "y-", "y+", "z-", "z+")
    }
    grid = UniformGrid(rng.uniform(-1, 1, 3), dx, shape, bnd)
    solid = rng.uniform(size=shape) < 0.15
    frames = []
    for i in range(n_frames):
        alpha = np.clip(rng.uniform(0, 1, shape) ** 2, 0, 1)
        alpha[rng.uniform(size=shape) < 0.1] = 1.0  # gas region
        alpha[solid] = 0.0
        u = rng.normal(0, 1, (*shape, 3)) * dx.min() * 5  # up to a few cells a frame
        ug = u + rng.normal(0, 0.5, (*shape, 3)) * dx.min() * 5
        frames.append((i, GridFrame.from_densities(i * 0.2, alpha, 1000.0, 1.2, u, ug, solid)))
    return grid, frames


def forbidden(grid, frame, params):
    c_g = frame.cell_c_g.reshape(-1)
    bad = c_g >= params.theta2
    if frame.cell_solid is not None:
        bad |= frame.cell_solid.reshape(-1)
    return bad


def check_output(grid, frame, params, result):
    """Invariants of every written frame."""
    b = result.bubbles
    assert np.all(b["volume"] > 0)
    assert np.all(b["x"] >= grid.origin) and np.all(b["x"] < grid.upper)
    cell = ref.cell_index(b["x"], grid.origin, grid.cell_size, grid.shape)
    assert not np.any(forbidden(grid, frame, params)[cell]), "bubble in gas region or solid"
    assert np.unique(b["id"]).size == b["id"].size
    assert set(np.unique(b["kind"])) <= {BubbleKind.SMALL, BubbleKind.MEDIUM}


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["liquid", "gas"]))
def test_random_flows_law_holds_exactly_with_no_minimum(seed, velocity):
    grid, frames = random_sequence(seed)
    params = EulerianParams(min_volume=0.0, substeps=3, velocity=velocity, seed=seed)
    steps = []
    results = run(grid, frames, params, steps)
    assert len(steps) == 1 + 3 * (len(frames) - 1)
    assert max(r for _, r in steps) < 1e-9
    for (_, frame), result in zip(frames, results, strict=True):
        check_output(grid, frame, params, result)


DELETION_REASONS = ("deleted_volume", "deleted_popped", "deleted_solid", "deleted_outflow",
                    "deleted_merged")  # fmt: skip


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["liquid", "gas"]))
def test_persistent_correction_holds_eq1_and_accounts_for_every_bubble(seed, velocity):
    """Persistent correction on random flows, min_volume 0: every cell's bubbles sum to its gas
    after every correction (1e-9); each frame's live count is the last one's plus the spawned
    minus the deleted, each deletion under one reason; ids are never reused."""
    grid, frames = random_sequence(seed, n_frames=4)
    params = EulerianParams(min_volume=0.0, substeps=3, velocity=velocity, seed=seed,
                            correction="persistent")  # fmt: skip
    steps = []
    results = run(grid, frames, params, steps)
    assert max(r for _, r in steps) < 1e-9
    gone: set[int] = set()
    live_before = 0
    for (_, frame), result in zip(frames, results, strict=True):
        check_output(grid, frame, params, result)
        st_ = result.stats
        live = st_["n_small"] + st_["n_medium"]
        assert st_["deleted_region"] == st_["deleted_popped"] + st_["deleted_solid"]
        deleted = sum(st_[name] for name in DELETION_REASONS)
        assert live == live_before + st_["spawned"] - deleted
        ids = set(result.bubbles["id"].tolist())
        assert not ids & gone, "an id came back"
        live_before = live
        gone |= set(range(int(max(ids, default=-1)) + 1)) - ids


def test_persistent_bubble_keeps_its_id_through_small_medium_small():
    """A cell turning medium merges its bubbles into its largest (deleted_merged); the medium
    bubble goes on as a small one with the same id when the cell turns small again."""
    grid = uniform_grid((1, 1, 1))
    params = EulerianParams(min_volume=0.0, substeps=2, correction="persistent")
    model = EulerianBubbleModel(grid, params)
    model.start()
    first = model.advance(0, still(grid, 0.0, 0.1))
    assert first.bubbles["id"].tolist() == [0]
    # a second bubble in the cell (as one would arrive with the flow), larger than the first
    b = model.bubbles
    arrays, meta = model.state()
    arrays = {k_: a if k_ == CELL_MEDIUM else np.concatenate([a, a]) for k_, a in arrays.items()}
    arrays["bubble_id"][1] = 1
    arrays["bubble_volume"][1] = 2 * arrays["bubble_volume"][0]
    meta["next_id"] = 2
    model.restore(arrays, meta)
    model.begin_at(0, still(grid, 0.0, 0.1))
    assert b.n == 1 and model.bubbles.n == 2
    medium = model.advance(1, still(grid, 0.1, 0.6))  # medium by its second substep (0.35)
    assert medium.bubbles["id"].tolist() == [1]  # the largest keeps its id
    assert medium.bubbles["kind"].tolist() == [BubbleKind.MEDIUM]
    assert medium.stats["deleted_merged"] == 1
    # a written frame shows the kind of the last correction, one substep before it: the frame
    # after the cell turned small shows the bubble small
    model.advance(2, still(grid, 0.2, 0.1))
    small = model.advance(3, still(grid, 0.3, 0.1))
    assert small.bubbles["id"].tolist() == [1] and small.bubbles["kind"].tolist() == [0]
    assert small.stats["spawned"] == 0
    np.testing.assert_allclose(small.bubbles["volume"], 0.1 * grid.cell_volume, rtol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_random_flows_residual_within_minimum_volume_bound(seed):
    grid, frames = random_sequence(seed)
    params = EulerianParams(min_volume=0.05 * grid.cell_volume, substeps=2, seed=seed)
    steps = []
    run(grid, frames, params, steps)
    for f, r in steps:
        gas = f.cell_gas_volume[f.cell_permitted].sum()
        bound = params.min_volume * f.cell_permitted.sum() / gas if gas > 0 else 0.0
        assert r <= bound * (1 + 1e-9) + 1e-12


def test_synthetic_flow_every_step_and_output_residual():
    grid = swirl_grid()
    params = EulerianParams(min_volume=0.0)
    steps = []
    frames = list(swirl_frames(grid, 6))
    results = run(grid, frames, params, steps)
    assert max(r for _, r in steps) < 1e-9
    for (_, frame), res in zip(frames, results, strict=True):
        check_output(grid, frame, params, res)
        assert res.stats["n_small"] > 0 and res.stats["n_medium"] > 0
        # eq1_residual_output against an independent computation from the written bubbles
        b = res.bubbles
        ok = ~forbidden(grid, frame, params)
        cell = ref.cell_index(b["x"], grid.origin, grid.cell_size, grid.shape)
        per_cell = np.bincount(cell, weights=b["volume"], minlength=grid.n_cells)
        gas = frame.cell_alpha_g.reshape(-1) * grid.cell_volume
        expect = np.abs(per_cell[ok] - gas[ok]).sum() / gas[ok].sum()
        assert res.stats["eq1_residual_output"] == pytest.approx(expect, rel=1e-9, abs=1e-15)
        assert res.stats["gas_volume"] == pytest.approx(gas[ok].sum(), rel=1e-12)
    # the first frame is spawned in place: output equals the law
    assert results[0].stats["eq1_residual_output"] < 1e-9
    # bubbles move, so the written positions no longer satisfy the law exactly
    assert results[-1].stats["eq1_residual_output"] > 1e-3


def test_default_minimum_volume_keeps_residual_small():
    grid = swirl_grid()
    results = run(grid, swirl_frames(grid, 4), EulerianParams())
    for r in results:
        assert r.stats["eq1_residual"] < 1e-3


def test_same_seed_same_bubbles_other_seed_differs():
    grid, frames = random_sequence(7, 4)
    a = run(grid, frames, EulerianParams(seed=3, min_volume=0.0))
    b = run(grid, frames, EulerianParams(seed=3, min_volume=0.0))
    c = run(grid, frames, EulerianParams(seed=4, min_volume=0.0))
    for ra, rb in zip(a, b, strict=True):
        for key in ra.bubbles:
            np.testing.assert_array_equal(ra.bubbles[key], rb.bubbles[key])
        assert ra.stats == rb.stats
    assert not np.array_equal(a[-1].bubbles["x"], c[-1].bubbles["x"])


def uniform_grid(shape=(4, 3, 3), bnd=None):
    return UniformGrid(np.zeros(3), np.full(3, 0.1), shape, bnd or {})


def still(grid, t, alpha, u=(0.0, 0.0, 0.0), solid=None):
    a = np.broadcast_to(np.asarray(alpha, float), grid.shape).copy()
    vel = np.broadcast_to(np.asarray(u, float), (*grid.shape, 3)).copy()
    return GridFrame.from_densities(t, a, 1000.0, 1.2, vel, None, solid)


def test_dissolution_shrinks_bubbles_with_the_gas_fraction():
    grid = uniform_grid()
    alphas = [0.3, 0.25, 0.2, 0.1, 0.05]
    frames = [(i, still(grid, 0.1 * i, a)) for i, a in enumerate(alphas)]
    params = EulerianParams(min_volume=0.0, substeps=4)
    res = run(grid, frames, params)
    n0 = res[0].bubbles["id"].size
    assert n0 == grid.n_cells  # one bubble per cell, spawned at the first frame
    for i, r in enumerate(res):
        assert r.bubbles["id"].size == n0  # no flow: same bubbles, only smaller
        np.testing.assert_array_equal(r.bubbles["id"], res[0].bubbles["id"])
        # the last correction before frame i was at the start of its last substep
        a = alphas[0] if i == 0 else alphas[i - 1] + 0.75 * (alphas[i] - alphas[i - 1])
        np.testing.assert_allclose(r.bubbles["volume"], a * grid.cell_volume, rtol=1e-12)
        assert r.stats["spawned"] == (n0 if r.index == 0 else 0)


def test_eq9_scales_volume_when_a_bubble_changes_cell():
    grid = uniform_grid((2, 1, 1))
    x = np.array([[0.15, 0.05, 0.05]])  # in cell 1
    vol = np.array([2e-4])
    cell = np.zeros(1, np.int32)
    status = np.zeros(1, np.int8)
    k.locate(1, x, grid.origin, 1 / grid.cell_size, np.array(grid.shape), cell)
    perm, start = np.zeros(1, np.int32), np.zeros(3, np.int64)
    k.bucket_by_cell(np.array([0, 1]), False, False, np.array([True, True]), cell, status,
                     np.zeros((1, 2), np.int32), start, perm)  # fmt: skip
    # plenty of gas and no spawning: Eq. 10 leaves the scaled volume as it is
    k.correct_cells(perm, start, np.array([0.2, 0.3]), np.zeros(2, np.int8), np.ones(2),
                    np.array([True, True]), np.zeros(2, bool), np.inf, False, np.zeros(0),
                    np.array([0, 2]),
                    vol, np.array([0.2]), np.zeros(1, np.int8), status, np.zeros(1), np.zeros(1),
                    np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(1, np.int32),
                    np.zeros((1, 5), np.int64))  # fmt: skip
    assert cell[0] == 1 and status[0] == 0
    assert vol[0] == pytest.approx(1.1 * 2e-4, rel=1e-14)


def test_outflow_through_open_face_is_counted_walls_hold():
    for face, expect_out in (("open", True), ("wall", False)):
        grid = uniform_grid((5, 2, 2), {"x+": face})
        frames = [(i, still(grid, 0.1 * i, 0.2, u=(1.0, 0.0, 0.0))) for i in range(6)]
        res = run(grid, frames, EulerianParams(min_volume=0.0))
        out = sum(r.stats["deleted_outflow"] for r in res)
        assert (out > 0) == expect_out
        for (_, f), r in zip(frames, res, strict=True):
            check_output(grid, f, EulerianParams(), r)


def test_bubbles_pop_in_the_gas_region_and_never_enter_solids():
    grid = uniform_grid((3, 3, 8))
    alpha = np.full(grid.shape, 0.2)
    alpha[:, :, 6:] = 1.0  # gas layer on top
    solid = np.zeros(grid.shape, bool)
    solid[1, 1, 3] = True
    alpha[solid] = 0.0
    u = np.zeros((*grid.shape, 3))
    u[..., 2] = 0.5  # rising flow, straight into the gas layer and the obstacle
    frames = [
        (i, GridFrame.from_densities(0.1 * i, alpha, 1000.0, 1.2, u, None, solid)) for i in range(8)
    ]
    params = EulerianParams(min_volume=0.0)
    res = run(grid, frames, params)
    assert sum(r.stats["deleted_region"] for r in res) > 0
    for (_, f), r in zip(frames, res, strict=True):
        check_output(grid, f, params, r)


def test_gas_velocity_required_when_asked():
    grid = uniform_grid()
    frames = [(0, still(grid, 0.0, 0.2))]
    with pytest.raises(FrameError, match="gas velocity"):
        run(grid, frames, EulerianParams(velocity="gas"))


def test_params_validation():
    with pytest.raises(ValueError, match="velocity"):
        EulerianParams(velocity="fast")
    with pytest.raises(ValueError, match="substeps"):
        EulerianParams(substeps=0)
    with pytest.raises(ValueError, match="theta1"):
        EulerianParams(theta1=1.5)
    with pytest.raises(ValueError, match="min_volume"):
        EulerianParams(min_volume=-1.0)


def test_frames_must_advance_in_time():
    grid = uniform_grid()
    frames = [(0, still(grid, 0.0, 0.2)), (1, still(grid, 0.0, 0.2))]
    with pytest.raises(FrameError, match="increasing time"):
        run(grid, frames, EulerianParams())


def test_kind_follows_the_cell_category():
    grid = uniform_grid((2, 1, 1))
    alpha = np.array([0.1, 0.6]).reshape(2, 1, 1)
    f = GridFrame.from_densities(0.0, alpha, 1000.0, 1.2, np.zeros((2, 1, 1, 3)))
    (r,) = run(grid, [(0, f)], EulerianParams(min_volume=0.0))
    cell = ref.cell_index(r.bubbles["x"], grid.origin, grid.cell_size, grid.shape)
    assert list(r.bubbles["kind"][np.argsort(cell)]) == [BubbleKind.SMALL, BubbleKind.MEDIUM]
    assert gas_mass_fraction_two_phase(0.6, 1000.0, 1.2) < 0.1


def same_results(a, b):
    for ra, rb in zip(a, b, strict=True):
        for key in ra.bubbles:
            np.testing.assert_array_equal(ra.bubbles[key], rb.bubbles[key])
        assert ra.stats == rb.stats


def test_scalar_advection_gives_the_same_bits(monkeypatch):
    grid, frames = random_sequence(11, 4)
    params = EulerianParams(seed=2, substeps=3)
    vector = list(run_eulerian(grid, frames, params, model=EulerianBubbleModel(grid, params)))
    scalar = EulerianBubbleModel(grid, params, simd=False)
    same_results(vector, list(run_eulerian(grid, frames, params, model=scalar)))
    monkeypatch.setenv(SIMD_ENV, "0")
    assert not EulerianBubbleModel(grid, params).simd
    monkeypatch.setenv(SIMD_ENV, "1")
    assert EulerianBubbleModel(grid, params).simd


@pytest.mark.parametrize("correction", ["paper", "persistent"])
def test_protocol_advance_state_restore_resume_as_if_never_stopped(correction):
    grid, frames = random_sequence(5, 5)
    params = EulerianParams(seed=9, substeps=2, correction=correction)
    whole = run(grid, frames, params)
    model: BubbleModel = EulerianBubbleModel(grid, params)
    assert model.name == "eulerian"
    first = [model.advance(i, f) for i, f in frames[:3]]
    arrays, meta = model.state()
    json.dumps(meta)  # plain JSON besides the arrays
    again = EulerianBubbleModel(grid, params)
    again.restore({name: a.copy() for name, a in arrays.items()}, json.loads(json.dumps(meta)))
    again.begin_at(*frames[2])
    rest = [again.advance(i, f) for i, f in frames[3:]]
    same_results(whole, first + rest)
    # run_eulerian resumes the same way
    resumed = EulerianBubbleModel(grid, params)
    resumed.restore(arrays, meta)
    same_results(
        whole[3:], list(run_eulerian(grid, frames[3:], params, model=resumed, previous=frames[2]))
    )
