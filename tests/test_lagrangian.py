"""The Lagrangian bubble model (paper Sec. 4.1): kernels against brute-force references, the
per-step algorithm against a plain-NumPy step, and physics invariants on whole sequences."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from vfbubbles import BubbleKind, FrameError, ParticleFrame
from vfbubbles.models.base import STATS_COLUMNS, StepCounts
from vfbubbles.models.lagrangian import kernels as k
from vfbubbles.models.lagrangian import reference as ref
from vfbubbles.models.lagrangian.model import (
    MEDIUM_ID_BIT,
    LagrangianBubbleModel,
    LagrangianParams,
    SmallBubbles,
    run_lagrangian,
)
from vfbubbles.models.lagrangian.reference import (
    DX,
    PHASES,
    H,
    frame_from,
    lattice,
    random_sequence,
)

seeds = st.integers(0, 2**32 - 1)


def kind_of(alpha_g, theta1=0.3, theta2=0.1):
    c_g = alpha_g * 1.2 / (alpha_g * 1.2 + (1 - alpha_g) * 1000.0)
    kind = np.where(alpha_g < theta1, 0, 1)
    kind[c_g >= theta2] = 2
    return kind


def run(frames, params=None, steps=None, model=None, previous=None):
    params = params or LagrangianParams(substeps=3, min_volume=0.0)
    hook = None if steps is None else (lambda v, r: steps.append(v))
    return list(run_lagrangian(frames, PHASES, params, on_step=hook, model=model,
                               previous=previous))  # fmt: skip


# -- kernels against references -----------------------------------------------------------------


def segment_case(seed, churn=True):
    frames = random_sequence(seed, n_frames=2, churn=churn)
    p = LagrangianParams(substeps=4, min_volume=0.0)
    model = LagrangianBubbleModel(PHASES, p)
    model.min_volume = 0.0
    use_gas = True
    a = model.frame_data(0, frames[0][1], use_gas)
    b = model.frame_data(1, frames[1][1], use_gas)
    return frames, model, model.segment(a, b)


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_union_matches_particles_by_id(seed):
    frames, _, seg = segment_case(seed)
    fa, fb = frames[0][1], frames[1][1]
    a_idx, b_idx = ref.union(fa.particle_id, fb.particle_id)
    np.testing.assert_array_equal(seg.ids, np.where(a_idx >= 0, fa.particle_id[a_idx],
                                                    fb.particle_id[b_idx]))  # fmt: skip
    both = (a_idx >= 0) & (b_idx >= 0)
    only_a = (a_idx >= 0) & (b_idx < 0)
    only_b = a_idx < 0
    np.testing.assert_array_equal(seg.flag, np.select([both, only_a, only_b], [0, 1, 2]))
    span = fb.time - fa.time
    np.testing.assert_array_equal(seg.xa[both], fa.particle_x[a_idx[both]])
    np.testing.assert_array_equal(seg.xb[both], fb.particle_x[b_idx[both]])
    np.testing.assert_allclose(seg.xb[only_a], fa.particle_x[a_idx[only_a]]
                               + span * fa.particle_v[a_idx[only_a]])  # fmt: skip
    np.testing.assert_allclose(seg.xa[only_b], fb.particle_x[b_idx[only_b]]
                               - span * fb.particle_v[b_idx[only_b]])  # fmt: skip
    np.testing.assert_array_equal(seg.alpha_a[both], fa.particle_alpha[a_idx[both], 1])
    np.testing.assert_array_equal(seg.alpha_b[both], fb.particle_alpha[b_idx[both], 1])
    np.testing.assert_array_equal(seg.alpha_a[only_a], seg.alpha_b[only_a])
    np.testing.assert_array_equal(seg.ub[both], fb.particle_v_gas[b_idx[both]])
    c_g = fa.particle_alpha[:, 1] * 1.2 / (fa.particle_alpha @ PHASES.rest_density)
    np.testing.assert_allclose(seg.cga[a_idx >= 0], c_g[a_idx[a_idx >= 0]], rtol=1e-14)
    np.testing.assert_allclose(seg.vol_a[a_idx >= 0], DX**3, rtol=1e-12)
    # candidates: every particle that may spawn at some weight, in index order
    cand = seg.cand[: seg.n_cand]
    assert np.all(np.diff(cand) > 0)
    for s in (0.0, 0.3, 0.5, 0.9, 1.0):
        ag = ref.blend(seg.alpha_a, seg.alpha_b, s)
        cg = ref.blend(seg.cga, seg.cgb, s)
        could = (ag > 0) & ref.small(ag, cg, 0.3, 0.1)
        assert set(np.flatnonzero(could)) <= set(cand.tolist())


@settings(max_examples=40, deadline=None)
@given(seeds, st.sampled_from([0.0, 0.2, 0.5, 0.77, 1.0]), st.sampled_from(["cubic", "wendland2"]))
def test_scan_matches_brute_force(seed, s, kernel):
    _, model, seg = segment_case(seed)
    model.work.kernel = {"cubic": 0, "wendland2": 1}[kernel]
    rng = np.random.default_rng(seed)
    nb = int(rng.integers(0, 120))
    lo, hi = seg.xa.min(0) - H, seg.xa.max(0) + H
    bx = lo + rng.uniform(size=(nb, 3)) * (hi - lo)
    bx[: nb // 4] = ref.blend(seg.xa, seg.xb, s)[rng.integers(0, seg.n, nb // 4)]  # on particles
    model.small = SmallBubbles.empty(max(nb, 1))
    model.small.n = nb
    model.small.bubble_x[:nb] = bx
    model.small.bubble_volume[:nb] = 1e-9
    model.work.cap = 4  # small slots: the overflow and rescan path runs too
    model.work.use_lists = bool(seed % 2)  # candidate lists or the buckets
    model.work.list_min_bubbles = 0
    model.work.reserve_bubbles(nb)
    skin = seg.buckets(s)
    model.work.scan(seg, s, 0, nb, skin, model.small)
    pairs, near = ref.scan(bx, seg.xa, seg.xb, seg.flag, s, seg.h(s), kernel)
    np.testing.assert_array_equal(model.work.near[:nb], near)
    for b in range(nb):
        w = model.work
        q = slice(b * w.cap, b * w.cap + w.pair_n[b])
        got = dict(zip(w.pair_i[q].tolist(), w.pair_w[q].tolist(), strict=True))
        assert got.keys() == pairs[b].keys()
        for i, w in got.items():
            assert w == pytest.approx(pairs[b][i], rel=1e-12)


def _model_with_bubbles(seg_case_seed, nb, rng, params):
    frames, _, _ = segment_case(seg_case_seed)
    model = LagrangianBubbleModel(PHASES, params)
    model.min_volume = params.min_volume
    a = model.frame_data(0, frames[0][1], True)
    b = model.frame_data(1, frames[1][1], True)
    seg = model.segment(a, b)
    lo, hi = seg.xa.min(0), seg.xa.max(0)
    sb = SmallBubbles.empty(max(nb, 1))
    sb.n = nb
    sb.bubble_x[:nb] = lo + rng.uniform(size=(nb, 3)) * (hi - lo)
    sb.bubble_volume[:nb] = rng.uniform(0.0, 0.2, nb) * DX**3
    sb.bubble_id[:nb] = np.arange(nb)
    sb.next_id = nb
    model.small = sb
    return model, seg


@settings(max_examples=40, deadline=None)
@given(seeds, st.sampled_from([0.0, 0.25, 0.5, 0.75]), st.sampled_from(["nearest", "sph"]),
       st.sampled_from([0.0, 0.5, 0.9]))  # fmt: skip
def test_step_matches_numpy_reference(seed, s, velocity, eps):
    rng = np.random.default_rng(seed)
    params = LagrangianParams(eps=eps, velocity=velocity, min_volume=1e-3 * DX**3)
    nb = int(rng.integers(0, 80))
    model, seg = _model_with_bubbles(seed, nb, rng, params)
    bx = model.small.bubble_x[:nb].copy()
    vol = model.small.bubble_volume[:nb].copy()
    dt = 0.01
    counts = StepCounts()
    res = model.step(seg, s, dt, counts)
    parts = ref.Particles(seg.xa, seg.xb, seg.ua, seg.ub, seg.alpha_a, seg.alpha_b, seg.cga,
                          seg.cgb, seg.vol_a, seg.vol_b, seg.flag)  # fmt: skip
    out = ref.step(bx, vol, parts, s, dt, seg.h(s), 0.3, 0.1, eps, params.min_volume,
                   sph=velocity == "sph")  # fmt: skip
    b = model.small
    assert b.n == out["x"].shape[0]
    assert counts.deleted_region == out["n_region"]
    assert counts.deleted_volume == out["n_volume"]
    assert counts.spawned == out["spawn_particle"].size
    np.testing.assert_allclose(b.bubble_volume[: b.n], out["volume"], rtol=1e-9, atol=1e-22)
    np.testing.assert_allclose(b.bubble_x[: b.n], out["x"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.bubble_v[: b.n], out["v"], rtol=1e-9, atol=1e-12)
    assert res == pytest.approx(out["residual"], rel=1e-9, abs=1e-15)
    # ids: survivors keep theirs, the spawned get the next ones, in order
    kept = np.flatnonzero(out["alive"])
    np.testing.assert_array_equal(b.bubble_id[: kept.size], kept)
    np.testing.assert_array_equal(b.bubble_id[kept.size : b.n], nb + np.arange(b.n - kept.size))
    # the scratch is clean for the next step
    w = model.work
    assert not w.a.any() and not w.mark.any() and not w.cnt.any()


def test_compact_and_medium_births():
    status = np.array([0, 1, 0, 2, 0], np.int8)
    ids = np.arange(5)
    x = np.arange(15.0).reshape(5, 3)
    v, vol, birth = -x.copy(), np.arange(5.0) + 1, np.arange(5.0) * 0.1
    m = k.compact(5, status, k.BubbleRows(ids, x, v, vol, birth))
    assert m == 3
    np.testing.assert_array_equal(ids[:3], [0, 2, 4])
    np.testing.assert_array_equal(x[:3], [[0, 1, 2], [6, 7, 8], [12, 13, 14]])
    np.testing.assert_array_equal(vol[:3], [1, 3, 5])
    birth_out = np.empty(4)
    k.medium_births(np.array([2, 5, 9]), np.array([0.1, 0.2, 0.3]), np.array([1, 5, 9, 12]), 7.0,
                    birth_out)  # fmt: skip
    np.testing.assert_array_equal(birth_out, [7.0, 0.2, 0.3, 7.0])


# -- the paper's equations by hand ------------------------------------------------------------


def w_hand(r, h):
    """The cubic spline written out once more, for the hand computations."""
    q = r / h
    s = 8 / (math.pi * h**3)
    return s * (1 - 6 * q * q + 6 * q**3) if q <= 0.5 else (s * 2 * (1 - q) ** 3 if q < 1 else 0.0)


def tiny_frame(alpha, x, t=0.0, h=1.0, vol=0.1):
    n = len(alpha)
    al = np.stack([1 - np.asarray(alpha), np.asarray(alpha)], 1)
    rho0 = al @ PHASES.rest_density
    return ParticleFrame(t, np.arange(n), np.asarray(x, float), np.zeros((n, 3)), al,
                         rho0 * vol, rho0, h)  # fmt: skip


def first_frame_with(frame, bubbles_x, bubbles_v, eps=0.5):
    params = LagrangianParams(eps=eps, min_volume=0.0)
    model = LagrangianBubbleModel(PHASES, params)
    nb = len(bubbles_v)
    sb = SmallBubbles.empty()
    sb.n = nb
    sb.bubble_x[:nb] = bubbles_x
    sb.bubble_volume[:nb] = bubbles_v
    sb.bubble_id[:nb] = np.arange(nb)
    sb.next_id = nb
    model.small = sb
    steps = []
    (res,) = run([(0, frame)], params, steps, model=model)
    return res, steps[0]


def test_eq6_eq7_eq8_by_hand():
    # Particles 0 and 1 (h = 1, V = 0.1, alpha 0.1 and 0.05); one bubble of 0.02 at 0.1 from
    # particle 0 towards 1, so 0.5 from particle 1.
    frame = tiny_frame([0.1, 0.05], [[0, 0, 0], [0.6, 0, 0]])
    res, view = first_frame_with(frame, [[0.1, 0, 0]], [0.02])
    V = 0.1
    w0, w1 = w_hand(0.1, 1.0), w_hand(0.5, 1.0)
    a0 = 0.02 * w0  # Eq. 5 at particle 0 (the bubble's nearest, n_0 = 1)
    vb = 0.02 + (0.1 - a0) * V / 1  # Eq. 6
    a0, a1 = vb * w0, vb * w1  # Eq. 5 again
    assert not (0.1 - a0 > 0.5 * 0.1)  # Eq. 7 fails at particle 0 ...
    assert 0.05 - a1 > 0.5 * 0.05  # ... and holds at particle 1
    v_new = (0.05 - a1) * V  # Eq. 8
    b = res.bubbles
    np.testing.assert_allclose(b["volume"], [vb, v_new], rtol=1e-12)
    np.testing.assert_allclose(b["x"], [[0.1, 0, 0], [0.6, 0, 0]])
    np.testing.assert_array_equal(b["id"], [0, 1])
    assert res.stats["spawned"] == 1
    # Eq. 1 residual with the spawned bubble counted
    e0 = a0 + v_new * w_hand(0.6, 1.0)
    e1 = a1 + v_new * w_hand(0.0, 1.0)
    np.testing.assert_allclose(view.particles["estimate"], [e0, e1], rtol=1e-12)
    expect = (abs(0.1 - e0) * V + abs(0.05 - e1) * V) / ((0.1 + 0.05) * V)
    assert view.eq1_residual == pytest.approx(expect, rel=1e-12)
    assert res.stats["eq1_residual_output"] == pytest.approx(expect, rel=1e-12)


def test_eq6_shares_by_n_and_deletes_at_zero():
    V = 0.1
    # Two bubbles share particle 0 (n_0 = 2): each changes by half of its deficit (Eq. 6).
    frame = tiny_frame([0.2], [[0, 0, 0]])
    res, _ = first_frame_with(frame, [[0.2, 0, 0], [0, 0.3, 0]], [0.01, 0.03])
    a0 = 0.01 * w_hand(0.2, 1.0) + 0.03 * w_hand(0.3, 1.0)
    dv = (0.2 - a0) * V / 2
    v0, v1 = 0.01 + dv, 0.03 + dv
    a0 = v0 * w_hand(0.2, 1.0) + v1 * w_hand(0.3, 1.0)
    assert 0.2 - a0 > 0.5 * 0.2  # still short by more than eps alphabar: Eq. 7 spawns
    np.testing.assert_allclose(res.bubbles["volume"], [v0, v1, (0.2 - a0) * V], rtol=1e-12)
    # A big bubble near particle 0 swamps particle 1's estimate: the tiny bubble whose nearest
    # particle is 1 would change by (alpha_1 - a_1) V_1 < -V_b and is deleted.
    frame = tiny_frame([0.2, 0.01], [[0, 0, 0], [0.6, 0, 0]])
    tiny = np.array([0.6, 0, 0.05])
    res, _ = first_frame_with(frame, [[0.2, 0, 0], tiny], [0.5, 0.001])
    a1 = 0.5 * w_hand(0.4, 1.0) + 0.001 * w_hand(0.05, 1.0)
    assert 0.001 + (0.01 - a1) * V <= 0
    a0 = 0.5 * w_hand(0.2, 1.0) + 0.001 * w_hand(float(np.linalg.norm(tiny)), 1.0)
    assert res.stats["deleted_volume"] == 1 and res.stats["spawned"] == 0
    np.testing.assert_array_equal(res.bubbles["id"], [0])
    np.testing.assert_allclose(res.bubbles["volume"], [0.5 + (0.2 - a0) * V], rtol=1e-12)
    # A particle without bubbles gets one of its whole gas volume (Eq. 7 with a = 0, Eq. 8).
    res, _ = first_frame_with(tiny_frame([0.01], [[0, 0, 0]]), np.zeros((0, 3)), [])
    np.testing.assert_allclose(res.bubbles["volume"], [0.01 * V], rtol=1e-12)


def test_small_bubble_at_medium_particle_is_deleted():
    frame = tiny_frame([0.4, 0.05], [[0, 0, 0], [0.6, 0, 0]])
    res, _ = first_frame_with(frame, [[0.05, 0, 0]], [0.01])
    assert res.stats["deleted_region"] == 1
    assert BubbleKind.SMALL not in res.bubbles["kind"][res.bubbles["id"] == 0]
    med = res.bubbles["kind"] == BubbleKind.MEDIUM
    np.testing.assert_array_equal(res.bubbles["id"][med], [0 | MEDIUM_ID_BIT])
    assert res.bubbles["volume"][med][0] == pytest.approx(0.4 * 0.1)


def test_small_bubble_out_of_the_liquid_pops():
    """A bubble with no particle within h has risen above the free surface: it is deleted."""
    frame = tiny_frame([0.05, 0.05], [[0, 0, 0], [0.6, 0, 0]])  # h = 1
    res, _ = first_frame_with(frame, [[0.3, 0, 0.5], [0.3, 0, 1.2]], [0.01, 0.01])
    assert res.stats["deleted_region"] == 1
    small_ids = res.bubbles["id"][res.bubbles["kind"] == BubbleKind.SMALL]
    assert 0 in small_ids and 1 not in small_ids


# -- invariants on sequences ------------------------------------------------------------------


def nearest_kind(bubble_x, particle_x, kind):
    i, _ = ref.nearest(particle_x, bubble_x)
    return kind[i]


@settings(max_examples=15, deadline=None)
@given(seeds, st.sampled_from(["auto", "nearest", "sph"]))
def test_rules_hold_at_every_step_and_frame(seed, velocity):
    frames = random_sequence(seed, n_frames=3)
    params = LagrangianParams(substeps=3, min_volume=0.0, velocity=velocity)
    steps = []
    results = run(frames, params, steps)
    assert len(steps) == 1 + 3 * 2
    for v in steps:
        b, p = v.bubbles, v.particles
        assert np.all(b["volume"] > 0)
        if b["x"].shape[0]:
            # no small bubble survives a step with its nearest particle outside the small region
            assert np.all(nearest_kind(b["x"], p["x"], p["kind"]) == BubbleKind.SMALL)
        assert np.unique(b["id"]).size == b["id"].size
    for (_, f), r in zip(frames, results, strict=True):
        b = r.bubbles
        assert np.all(b["volume"] > 0)
        assert np.unique(b["id"]).size == b["id"].size
        kind = kind_of(f.particle_alpha[:, 1])
        small = b["kind"] == BubbleKind.SMALL
        if small.any():
            assert np.all(nearest_kind(b["x"][small], f.particle_x, kind) == BubbleKind.SMALL)
        check_medium_and_stats(f, r)


def check_medium_and_stats(f, r):
    """One medium bubble per medium particle: its id, alphabar V, position, velocity."""
    b = r.bubbles
    alpha_g = f.particle_alpha[:, 1]
    kind = kind_of(alpha_g)
    vol = f.particle_mass / f.particle_rest_density
    med = b["kind"] == BubbleKind.MEDIUM
    mi = np.flatnonzero(kind == 1)
    order = np.argsort(b["id"][med])
    expect = np.argsort(f.particle_id[mi] | MEDIUM_ID_BIT)
    np.testing.assert_array_equal(b["id"][med][order], (f.particle_id[mi] | MEDIUM_ID_BIT)[expect])
    np.testing.assert_allclose(b["volume"][med][order], (alpha_g * vol)[mi][expect], rtol=1e-12)
    np.testing.assert_array_equal(b["x"][med][order], f.particle_x[mi][expect])
    np.testing.assert_array_equal(b["v"][med][order], f.particle_v[mi][expect])
    assert set(np.unique(b["kind"])) <= {0, 1}
    np.testing.assert_array_equal(np.sort(r.large["index"]), np.flatnonzero(kind == 2))
    np.testing.assert_array_equal(r.large["id"], f.particle_id[r.large["index"]])
    # stats: the Eulerian columns, gas and bubble volumes, the residual at the written positions
    s = r.stats
    assert tuple(s) == STATS_COLUMNS
    assert s["n_small"] == int((~med).sum()) and s["n_medium"] == int(med.sum())
    assert s["gas_volume"] == pytest.approx((alpha_g * vol)[kind < 2].sum(), rel=1e-12)
    assert s["bubble_volume"] == pytest.approx(b["volume"].sum(), rel=1e-12)
    assert s["deleted_outflow"] == 0
    small_p = kind == 0
    pairs, _ = ref.scan(b["x"][~med], f.particle_x, f.particle_x, np.zeros(f.n_particles, int), 0.0,
                        f.smoothing_length)  # fmt: skip
    a = ref.estimate(pairs, b["volume"][~med], np.ones((~med).sum(), bool), f.n_particles)
    gas = (alpha_g * vol)[small_p].sum()
    expect_res = (np.abs(alpha_g - a) * vol)[small_p].sum() / gas if gas > 0 else 0.0
    assert s["eq1_residual_output"] == pytest.approx(expect_res, rel=1e-9, abs=1e-15)


def still_liquid(n_frames, alpha=0.05, side=10):
    x = lattice(side)
    n = x.shape[0]
    return [(f, frame_from(0.04 * f, np.arange(n), x, np.zeros((n, 3)), np.full(n, alpha)))
            for f in range(n_frames)]  # fmt: skip


def test_still_liquid_settles():
    results = run(still_liquid(12), LagrangianParams())
    n = [r.stats["n_small"] for r in results]
    vol = [r.stats["bubble_volume"] for r in results]
    res = [r.stats["eq1_residual"] for r in results]
    print(
        f"still liquid: eq1_residual per frame {[f'{x:.2e}' for x in res]}, "
        f"n_small {n[-1]}, bubble/gas volume {vol[-1] / results[-1].stats['gas_volume']:.4f}"
    )
    assert res[-1] < 0.1 and results[-1].stats["eq1_residual_output"] < 0.1
    # settled: nothing spawned or deleted any more, count and volume constant
    assert n[-4:] == [n[-1]] * 4
    # the Eq. 6 corrections converge geometrically (a Richardson iteration on Eq. 5)
    assert np.ptp(vol[-4:]) <= 1e-6 * vol[-1]
    assert all(b <= a for a, b in itertools.pairwise(res[1:]))
    assert all(r.stats["spawned"] == 0 and r.stats["deleted_volume"] == 0 for r in results[-4:])
    assert np.all(results[-1].bubbles["x"] == results[0].bubbles["x"][: n[-1]])  # at rest


def test_same_seed_same_output_and_jitter_uses_it():
    frames = random_sequence(11, n_frames=3)
    p = LagrangianParams(substeps=2, spawn_jitter=0.3, seed=4)
    r1, r2 = run(frames, p), run(frames, p)
    r3 = run(frames, LagrangianParams(substeps=2, spawn_jitter=0.3, seed=5))
    for a, b in zip(r1, r2, strict=True):
        assert a.stats == b.stats
        for name in a.bubbles:
            np.testing.assert_array_equal(a.bubbles[name], b.bubbles[name])
    assert not np.array_equal(r1[-1].bubbles["x"], r3[-1].bubbles["x"])


def test_particles_matched_by_id_not_by_order():
    frames = random_sequence(3, n_frames=3, churn=False, shuffle=False)
    rng = np.random.default_rng(0)
    shuffled = []
    for i, (idx, f) in enumerate(frames):
        o = rng.permutation(f.n_particles) if i > 0 else np.arange(f.n_particles)
        shuffled.append((idx, ParticleFrame(f.time, f.particle_id[o], f.particle_x[o],
                                            f.particle_v[o], f.particle_alpha[o],
                                            f.particle_mass[o], f.particle_rest_density[o],
                                            f.smoothing_length, f.particle_v_gas[o])))  # fmt: skip
    p = LagrangianParams(substeps=4)
    steps_a, steps_b = [], []
    ra, rb = run(frames, p, steps_a), run(shuffled, p, steps_b)
    # The union keeps the earlier frame's order, so with only the later frame shuffled the small
    # bubbles are identical; medium ones come in the frame's particle order.
    for a, b in zip(ra[:2], rb[:2], strict=True):
        assert a.stats["gas_volume"] == pytest.approx(b.stats["gas_volume"], rel=1e-12)
        assert {**a.stats, "gas_volume": 0} == {**b.stats, "gas_volume": 0}  # sums in frame order
        oa, ob = np.argsort(a.bubbles["id"]), np.argsort(b.bubbles["id"])
        ns = a.stats["n_small"]
        for name in a.bubbles:
            np.testing.assert_array_equal(a.bubbles[name][:ns], b.bubbles[name][:ns])
            np.testing.assert_array_equal(a.bubbles[name][oa], b.bubbles[name][ob])
    # the particles at every substep are the blends of the same particle in both frames
    for va, vb in zip(steps_a, steps_b, strict=True):
        oa, ob = np.argsort(va.particles["id"]), np.argsort(vb.particles["id"])
        np.testing.assert_allclose(va.particles["x"][oa], vb.particles["x"][ob], rtol=1e-12)
        fa, fb = frames[va.frames[0]][1], frames[va.frames[1]][1]
        pos = fa.particle_x + va.s * (fb.particle_x - fa.particle_x)  # same order in `frames`
        np.testing.assert_allclose(va.particles["x"][oa], pos[np.argsort(fa.particle_id)],
                                   atol=1e-15)  # fmt: skip


def test_particles_in_one_frame_only():
    x = lattice(4)
    n = x.shape[0]
    v = np.tile([0.1, 0, 0], (n, 1))
    alpha = np.full(n, 0.05)
    fa = frame_from(0.0, np.arange(n), x, v, alpha)
    # B: particle 0 left, particle 999 entered; everything moved by v * 0.04
    ids_b = np.concatenate([np.arange(1, n), [999]])
    xb = np.concatenate([x[1:] + v[1:] * 0.04, [[0.5, 0.5, 0.5]]])
    fb = frame_from(0.04, ids_b, xb, v, alpha)
    steps = []
    run([(0, fa), (1, fb)], LagrangianParams(substeps=4), steps)
    for view in steps[1:]:
        ids = set(view.particles["id"].tolist())
        assert (0 in ids) == (view.s < 0.5)
        assert (999 in ids) == (view.s >= 0.5)
        if 0 in ids:  # moves on with its velocity
            j = int(np.flatnonzero(view.particles["id"] == 0)[0])
            np.testing.assert_allclose(view.particles["x"][j], x[0] + v[0] * 0.04 * view.s)
        if 999 in ids:  # on the line that ends at B's position with B's velocity
            j = int(np.flatnonzero(view.particles["id"] == 999)[0])
            np.testing.assert_allclose(view.particles["x"][j],
                                       xb[-1] - v[-1] * 0.04 * (1 - view.s))  # fmt: skip


def test_scan_reuse_and_resume_give_identical_output():
    frames = random_sequence(21, n_frames=5, churn=False, shuffle=False)
    p = LagrangianParams(substeps=3)
    full = run(frames, p)
    m = LagrangianBubbleModel(PHASES, p)
    m.reuse_scan = False
    no_reuse = run(frames, p, model=m)
    first = LagrangianBubbleModel(PHASES, p)
    part1 = run(frames[:2], p, model=first)
    arrays, meta = first.state()
    resumed = LagrangianBubbleModel(PHASES, p)
    resumed.restore(arrays, meta)
    part2 = run(frames[2:], p, model=resumed, previous=frames[1])
    for other in (no_reuse, part1 + part2):
        for a, b in zip(full, other, strict=True):
            assert a.stats == b.stats
            for name in a.bubbles:
                np.testing.assert_array_equal(a.bubbles[name], b.bubbles[name])


def test_medium_bubbles_keep_their_birth():
    x = lattice(4)
    n = x.shape[0]
    alpha = np.full(n, 0.4)
    alpha[:10] = 0.05
    f0 = frame_from(0.0, np.arange(n), x, np.zeros((n, 3)), alpha)
    alpha1 = alpha.copy()
    alpha1[20] = 0.05  # stops being medium
    alpha1[:2] = 0.45  # becomes medium
    f1 = frame_from(0.04, np.arange(n), x, np.zeros((n, 3)), alpha1)
    _, r1 = run([(0, f0), (1, f1)])
    med = r1.bubbles["kind"] == 1
    birth = dict(zip((r1.bubbles["id"][med] & ~MEDIUM_ID_BIT).tolist(),
                     r1.bubbles["birth"][med].tolist(), strict=True))  # fmt: skip
    assert birth[0] == birth[1] == 0.04 and birth[30] == 0.0 and 20 not in birth


def test_velocity_choices_in_a_uniform_flow():
    x = lattice(6)
    n = x.shape[0]
    v, vg = np.tile([0.05, 0, 0], (n, 1)), np.tile([0.05, 0, 0.1], (n, 1))
    alpha = np.full(n, 0.05)
    frames = [(f, frame_from(0.04 * f, np.arange(n), x + v * 0.04 * f, v, alpha, vg))
              for f in range(2)]  # fmt: skip
    for velocity, u in (("nearest", v[0]), ("gas", vg[0]), ("auto", vg[0]), ("sph", vg[0])):
        r0, r1 = run(frames, LagrangianParams(substeps=4, velocity=velocity))
        moved = r1.bubbles["id"][r1.bubbles["kind"] == 0]
        start = dict(zip(r0.bubbles["id"].tolist(), r0.bubbles["x"].tolist(), strict=True))
        old = np.flatnonzero(np.isin(r1.bubbles["id"], moved) & (r1.bubbles["birth"] == 0.0))
        assert old.size > 50  # most first-frame bubbles are still there
        for j in old:
            b = int(r1.bubbles["id"][j])
            np.testing.assert_allclose(r1.bubbles["x"][j] - start[b], u * 0.04, atol=1e-12)
            np.testing.assert_allclose(r1.bubbles["v"][j], u, atol=1e-12)


def test_errors_name_the_problem():
    x = lattice(3)
    n = x.shape[0]
    f = frame_from(0.0, np.arange(n), x, np.zeros((n, 3)), np.full(n, 0.05))
    with pytest.raises(FrameError, match="particle_v_gas"):
        run([(0, f)], LagrangianParams(velocity="gas"))
    with pytest.raises(FrameError, match="increasing time"):
        run([(0, f), (1, f)])
    dup = frame_from(0.04, np.zeros(n, int), x, np.zeros((n, 3)), np.full(n, 0.05))
    with pytest.raises(FrameError, match="repeated ids"):
        run([(0, f), (1, dup)])
    big = frame_from(0.0, np.arange(n) + 2**40, x, np.zeros((n, 3)), np.full(n, 0.4))
    with pytest.raises(FrameError, match="2\\^31"):
        run([(0, big)])
    for bad in (dict(theta1=0), dict(eps=1.0), dict(substeps=0), dict(velocity="liquid"),
                dict(min_volume=-1.0), dict(kernel="gauss"), dict(spawn_jitter=-1)):  # fmt: skip
        with pytest.raises(ValueError):
            LagrangianParams(**bad)
    assert LagrangianParams().resolved_min_volume(f) == pytest.approx(1e-4 * DX**3)


def test_sparse_ids_and_empty_frames():
    frames = random_sequence(8, n_frames=3)
    # ids far apart take the sorting path of the id matching; the bubbles are the same
    sparse = [(i, ParticleFrame(f.time, f.particle_id * 100_003 + 7, f.particle_x, f.particle_v,
                                f.particle_alpha, f.particle_mass, f.particle_rest_density,
                                f.smoothing_length, f.particle_v_gas)) for i, f in frames]  # fmt: skip
    for a, b in zip(run(frames), run(sparse), strict=True):
        ns = a.stats["n_small"]
        assert {**a.stats, "gas_volume": 0} == {**b.stats, "gas_volume": 0}
        for name in ("x", "volume", "id", "birth"):
            np.testing.assert_array_equal(a.bubbles[name][:ns], b.bubbles[name][:ns])
    # a frame without particles deletes every small bubble and holds no medium one
    empty = frame_from(0.08, np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                       np.zeros((0, 3)))  # fmt: skip
    f2 = frames[2][1]
    later = ParticleFrame(0.12, f2.particle_id, f2.particle_x, f2.particle_v, f2.particle_alpha,
                          f2.particle_mass, f2.particle_rest_density, f2.smoothing_length,
                          f2.particle_v_gas)  # fmt: skip
    out = run([*frames[:2], (2, empty), (3, later)])
    assert out[2].stats["n_small"] == 0 and out[2].stats["n_medium"] == 0
    s2 = out[2].stats  # the particles of frame 1 last until half way, then all bubbles go
    assert s2["deleted_region"] > 0
    assert s2["deleted_region"] + s2["deleted_volume"] == out[1].stats["n_small"] + s2["spawned"]
    assert out[3].stats["n_small"] > 0  # and the particles coming back from nowhere get bubbles
    assert np.all(out[3].bubbles["volume"] > 0)


def test_output_does_not_depend_on_the_number_of_threads():
    import numba

    frames = random_sequence(13, n_frames=3)
    p = LagrangianParams(substeps=2, velocity="sph")
    many = run(frames, p)
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = run(frames, p)
    finally:
        numba.set_num_threads(old)
    for a, b in zip(many, one, strict=True):
        assert a.stats == b.stats
        for name in a.bubbles:
            np.testing.assert_array_equal(a.bubbles[name], b.bubbles[name])


@pytest.mark.parametrize("churn", [False, True])
@pytest.mark.parametrize("skin", [0.15, 0.01, 1.0])
def test_candidate_lists_give_the_bucket_scans_output(churn, skin, monkeypatch):
    """Bubbles scanned from candidate lists kept over steps and frames (made again as bubbles
    and particles move, from the buckets where even a new list is too short) give the output
    of scanning the buckets every time, bit for bit."""
    from vfbubbles.models.lagrangian import workspace

    monkeypatch.setattr(workspace, "LIST_SKIN", skin)
    frames = random_sequence(5, n_frames=6, churn=churn, shuffle=False)
    p = LagrangianParams(substeps=4, min_volume=0.0)
    buckets = LagrangianBubbleModel(PHASES, p)
    buckets.work.use_lists = False
    want = run(frames, p, model=buckets)
    lists = LagrangianBubbleModel(PHASES, p)
    lists.work.use_lists = True  # opt-in (the buckets are the default)
    lists.work.list_min_bubbles = 0
    got = run(frames, p, model=lists)
    assert lists.work.lists.owner is lists.small and buckets.work.lists.owner is None
    assert sum(r.stats["n_small"] for r in got) > 100
    for a, b in zip(want, got, strict=True):
        assert a.stats == b.stats
        for name in a.bubbles:
            np.testing.assert_array_equal(a.bubbles[name], b.bubbles[name])


@pytest.mark.parametrize("skin", [0.15, 0.01])
def test_candidate_lists_keep_over_particles_entering(skin, monkeypatch):
    """Particles entering at the end of a frame (as the SPH solver's, in id order) keep the
    lists of the others; the output is the bucket scans', bit for bit."""
    from vfbubbles.models.lagrangian import workspace

    monkeypatch.setattr(workspace, "LIST_SKIN", skin)
    base = random_sequence(6, n_frames=7, churn=False, shuffle=False)
    rng = np.random.default_rng(1)
    frames, new_x, new_ids = [], np.zeros((0, 3)), np.zeros(0, np.int64)
    for i, f in base:
        if i >= 2:  # a few more every frame from the third on, near the gas
            m = int(rng.integers(1, 4))
            new_x = np.concatenate([new_x, rng.uniform(0.02, 0.05, (m, 3))])
            new_ids = np.concatenate([new_ids, 10**6 + new_ids.size + np.arange(m)])
        n = new_ids.size
        frames.append((i, frame_from(f.time, np.concatenate([f.particle_id, new_ids]),
                                     np.concatenate([f.particle_x, new_x]),
                                     np.concatenate([f.particle_v, np.zeros((n, 3))]),
                                     np.concatenate([f.particle_alpha[:, 1], np.full(n, 0.05)]),
                                     np.concatenate([f.particle_v_gas, np.zeros((n, 3))]))))  # fmt: skip
    p = LagrangianParams(substeps=1, min_volume=0.0)
    buckets = LagrangianBubbleModel(PHASES, p)
    buckets.work.use_lists = False
    want = run(frames, p, model=buckets)
    lists = LagrangianBubbleModel(PHASES, p)
    lists.work.use_lists = True  # opt-in (the buckets are the default)
    lists.work.list_min_bubbles = 0
    kept = []
    cand = lists.work.lists
    real = cand.positions

    def positions(seg, s, work):
        grid = cand.grid
        out = real(seg, s, work)
        kept.append(cand.grid is grid)
        return out

    cand.positions = positions
    got = run(frames, p, model=lists)
    assert sum(kept) > len(kept) // 2  # the lists mostly carried on
    for a, b in zip(want, got, strict=True):
        assert a.stats == b.stats
        for name in a.bubbles:
            np.testing.assert_array_equal(a.bubbles[name], b.bubbles[name])


def test_dilate_cells_is_a_max_filter():
    rng = np.random.default_rng(4)
    for (nx, ny, nz), w in itertools.product(((5, 7, 4), (1, 6, 3), (8, 1, 1)), (0, 1, 3, 9)):
        shift = rng.uniform(size=nx * ny * nz)
        g = shift.reshape(nx, ny, nz)
        out = np.empty(nx * ny * nz)
        k.dilate_cells(shift, nx, ny, nz, w, out)
        want = [g[max(i - w, 0) : i + w + 1, max(j - w, 0) : j + w + 1,
                  max(m - w, 0) : m + w + 1].max()
                for i in range(nx) for j in range(ny) for m in range(nz)]  # fmt: skip
        np.testing.assert_array_equal(out, want)
        scipy_max = ndimage.maximum_filter(g, size=2 * w + 1, mode="nearest").reshape(-1)
        np.testing.assert_array_equal(out, scipy_max)
