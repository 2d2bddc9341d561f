"""The Lagrangian model's persistent correction (``LagrangianParams.correction = "persistent"``):
Eq. 1 on every particle's local volume after every correction, the kernels against the NumPy
reference, every deleted bubble counted under one reason, ids never reused, bubbles that last."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vfbubbles import BubbleKind
from vfbubbles.models.base import StepCounts, median_age
from vfbubbles.models.lagrangian import kernels as k
from vfbubbles.models.lagrangian import reference as ref
from vfbubbles.models.lagrangian.model import (
    HYSTERESIS_BAND,
    KEEP_FRACTION,
    LagrangianBubbleModel,
    LagrangianCorrection,
    LagrangianParams,
    SmallBubbles,
    run_lagrangian,
)
from vfbubbles.models.lagrangian.reference import DX, PHASES, frame_from, lattice, random_sequence

seeds = st.integers(0, 2**32 - 1)

#: Relative tolerance of Eq. 1 per particle (sums of a few bubbles scaled by one ratio).
EQ1_RTOL = 1e-9

#: Every reason a small bubble is deleted for (``StepCounts``).
REASONS = ("deleted_volume", "deleted_popped", "deleted_solid", "deleted_outflow", "deleted_merged")


def persistent(**kw) -> LagrangianParams:
    return LagrangianParams(**{"substeps": 3, "min_volume": 0.0, "correction": "persistent", **kw})


def run(frames, params, steps=None, model=None, previous=None):
    hook = None if steps is None else (lambda v, r: steps.append(v))
    return list(run_lagrangian(frames, PHASES, params, on_step=hook, model=model,
                               previous=previous))  # fmt: skip


def kind_of(alpha_g, theta1=0.3, theta2=0.1):
    c_g = alpha_g * 1.2 / (alpha_g * 1.2 + (1 - alpha_g) * 1000.0)
    kind = np.where(alpha_g < theta1, 0, 1)
    kind[c_g >= theta2] = 2
    return kind


def written_kind(frame, result, theta1=0.3, theta2=0.1):
    """The categories a written frame used, from its medium bubbles (one per medium particle,
    at the particle); checks they are within the hysteresis band."""
    alpha_g = frame.particle_alpha[:, 1]
    plain = kind_of(alpha_g, theta1, theta2)
    b = result.bubbles
    at = {tuple(x) for x in b["x"][b["kind"] == BubbleKind.MEDIUM].tolist()}
    medium = np.array([tuple(x) in at for x in np.asarray(frame.particle_x).tolist()], bool)
    assert medium.sum() == len(at)
    assert not np.any(medium & (plain == 2))
    kind = np.where(plain == 2, 2, np.where(medium, 1, 0))
    assert np.all(alpha_g[kind == 1] >= theta1 * (1 - HYSTERESIS_BAND))
    assert np.all(alpha_g[kind == 0] < theta1 * (1 + HYSTERESIS_BAND))
    return kind


def check_eq1(
    bubble_x, bubble_volume, particle_x, gas, kind, where, particle_id=None, owner_id=None, h=ref.H
):
    """The bubbles of each small particle sum to its gas ``gas`` (m^3) to ``EQ1_RTOL``: brute
    force, independent of the kernels. A bubble belongs to its owner (``owner_id``, a particle
    id of ``particle_id``; by the model's rebalancing: small and within ``h`` m; its nearest
    particle may be medium: it was handed over instead of merging), else to its nearest
    particle, which must be small."""
    n = particle_x.shape[0]
    if bubble_x.shape[0]:
        near, _ = ref.nearest(particle_x, bubble_x)
        if owner_id is None:
            assert np.all(kind[near] == BubbleKind.SMALL), where
        else:
            order = np.argsort(particle_id)
            near = order[np.searchsorted(particle_id, owner_id, sorter=order)]
            np.testing.assert_array_equal(particle_id[near], owner_id, err_msg=where)
            assert np.all(kind[near] == BubbleKind.SMALL), where
            d = np.sqrt(((particle_x[near] - bubble_x) ** 2).sum(-1))
            assert np.all(d < h * (1 + 1e-12)), where
        per = np.bincount(near, weights=bubble_volume, minlength=n)
    else:
        per = np.zeros(n)
    small = kind == BubbleKind.SMALL
    np.testing.assert_allclose(per[small], gas[small], rtol=EQ1_RTOL, atol=0, err_msg=where)
    assert np.all(bubble_volume > 0), where


# -- Eq. 1 after every correction ---------------------------------------------------------------


@settings(max_examples=20, deadline=None)
@given(seeds, st.sampled_from(["auto", "nearest", "sph"]), st.booleans())
def test_eq1_holds_on_every_particle_after_every_correction(seed, velocity, churn):
    frames = random_sequence(seed, n_frames=4, churn=churn)
    steps = []
    params = persistent(velocity=velocity)
    model = LagrangianBubbleModel(PHASES, params)
    results, owners = [], []
    for r in run_lagrangian(frames, PHASES, params, on_step=lambda v, r: steps.append(v),
                            model=model):  # fmt: skip
        results.append(r)
        owners.append(model.owner_ids.copy())
    assert len(steps) == 1 + 3 * 3
    for v in steps:  # every secondary step, right after its correction
        b, p = v.bubbles, v.particles
        check_eq1(b["x"], b["volume"], p["x"], p["alpha_g"] * p["volume"], p["kind"],
                  f"step at t = {v.time}, s = {v.s}", p["id"], b["owner"])  # fmt: skip
        assert v.eq1_residual <= EQ1_RTOL
    for (_, f), r, own in zip(frames, results, owners, strict=True):  # every written frame
        b = r.bubbles
        small = b["kind"] == BubbleKind.SMALL
        alpha_g = f.particle_alpha[:, 1]
        gas = alpha_g * f.particle_mass / f.particle_rest_density
        kind = written_kind(f, r)
        assert own.shape[0] == int(small.sum())
        check_eq1(b["x"][small], b["volume"][small], f.particle_x, gas, kind,
                  f"frame {r.index}", np.asarray(f.particle_id, np.int64), own)  # fmt: skip
        s = r.stats
        assert s["eq1_residual"] <= EQ1_RTOL and s["eq1_residual_output"] <= EQ1_RTOL
        assert s["small_gas_volume"] == pytest.approx(gas[kind == 0].sum(), rel=1e-12)
        assert s["small_bubble_volume"] == pytest.approx(b["volume"][small].sum(), rel=1e-12)
        assert s["small_bubble_volume"] == pytest.approx(s["small_gas_volume"], rel=EQ1_RTOL)
        # a bubble of exactly alphabar_i V_i at every gas particle: Eq. 5's distance is not 0
        assert s["eq5_l1"] > 0.0 or s["small_gas_volume"] == 0.0


def test_deficits_below_min_volume_are_carried_not_lost():
    x = lattice(4)
    n = x.shape[0]
    vol = DX**3
    alpha = np.full(n, 0.05)
    alpha[:8] = 1e-5  # gas below min_volume: no bubble, and none lost
    frames = [(f, frame_from(0.04 * f, np.arange(n), x, np.zeros((n, 3)), alpha))
              for f in range(2)]  # fmt: skip
    p = persistent(min_volume=1e-3 * vol)
    r0, r1 = run(frames, p)
    gas = alpha * vol
    for r in (r0, r1):
        assert r.stats["n_small"] == n - 8
        # the residual is the carried deficit, exactly
        expect = gas[:8].sum() / gas.sum()
        assert r.stats["eq1_residual_output"] == pytest.approx(expect, rel=1e-9)
    # the gas grows above min_volume: the deficit is seen again and spawned
    alpha2 = alpha.copy()
    alpha2[:8] = 0.01
    f2 = frame_from(0.08, np.arange(n), x, np.zeros((n, 3)), alpha2)
    out = run([*frames, (2, f2)], p)
    assert out[2].stats["n_small"] == n
    assert out[2].stats["eq1_residual_output"] <= EQ1_RTOL


def _gas_at_particle_0(levels, others: float):
    x = lattice(3)
    n = x.shape[0]
    frames = []
    for f, a0 in enumerate(levels):
        alpha = np.full(n, others)
        alpha[0] = a0
        frames.append((f, frame_from(0.04 * f, np.arange(n), x, np.zeros((n, 3)), alpha)))
    return frames, n


def test_bubbles_dissolve_below_half_min_volume_not_below_min_volume():
    """Hysteresis: a bubble spawns at ``min_volume`` of gas and dissolves below half of it,
    where no particle near it has gas to take it."""
    vol = DX**3
    min_volume = 0.01 * vol
    levels = [0.02, 0.008, 0.006, 0.004, 0.02]  # alpha of particle 0, frame by frame
    frames, _ = _gas_at_particle_0(levels, 0.0)
    out = run(frames, persistent(min_volume=min_volume, substeps=1))
    has = [0 in r.bubbles["id"] for r in out]
    assert has == [True, True, True, False, False]  # kept down to 0.5 min_volume, then gone
    assert out[3].stats["deleted_volume"] == 1
    assert out[4].stats["spawned"] == 1  # back above min_volume: a new bubble, a new id
    assert int(out[4].bubbles["id"].max()) == 1
    assert out[3].stats["eq1_residual_output"] == pytest.approx(1.0, rel=1e-9)  # gas, no bubble


def test_a_bubble_whose_gas_goes_joins_a_neighbour_with_gas_instead():
    """Where its particle's gas falls below half ``min_volume`` but a neighbour within h has
    gas (and a bubble), the bubble joins that neighbour: it keeps its id, nothing dissolves."""
    vol = DX**3
    frames, n = _gas_at_particle_0([0.02, 0.004, 0.004], 0.05)
    out = run(frames, persistent(min_volume=0.01 * vol, substeps=1))
    assert all(0 in r.bubbles["id"] for r in out)
    assert sum(r.stats["deleted_volume"] for r in out) == 0
    # particle 0's own gas, below min_volume, is a deficit carried (not spawned)
    expect = 0.004 / (0.004 + 0.05 * (n - 1))
    assert out[1].stats["eq1_residual"] == pytest.approx(expect, rel=1e-9)


# -- kernels against the NumPy reference --------------------------------------------------------


def _model_with_bubbles(seed, nb, rng, params):
    frames = random_sequence(seed, n_frames=2, churn=True)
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
@given(seeds, st.sampled_from([0.0, 0.25, 0.5, 0.75, 1.0]), st.sampled_from(["nearest", "sph"]),
       st.sampled_from([0.0, 1e-3, 0.05]))  # fmt: skip
def test_persistent_step_matches_numpy_reference(seed, s, velocity, min_fraction):
    rng = np.random.default_rng(seed)
    params = persistent(velocity=velocity, min_volume=min_fraction * DX**3)
    nb = int(rng.integers(0, 120))
    model, seg = _model_with_bubbles(seed, nb, rng, params)
    seg.state[:] = rng.integers(-1, 2, seg.n)  # no history, small or medium before the step
    state = seg.state.copy()
    bx = model.small.bubble_x[:nb].copy()
    vol = model.small.bubble_volume[:nb].copy()
    dt = 0.01
    counts = StepCounts()
    res = model.step(seg, s, dt, counts)
    parts = ref.Particles(seg.xa, seg.xb, seg.ua, seg.ub, seg.alpha_a, seg.alpha_b, seg.cga,
                          seg.cgb, seg.vol_a, seg.vol_b, seg.flag)  # fmt: skip
    out = ref.persistent_step(bx, vol, parts, s, dt, seg.h(s), 0.3, 0.1, params.min_volume,
                              KEEP_FRACTION * params.min_volume, sph=velocity == "sph",
                              state=state, band=HYSTERESIS_BAND)  # fmt: skip
    b = model.small
    assert b.n == out["x"].shape[0]
    assert counts.deleted_popped == counts.deleted_region == out["n_popped"]
    assert counts.deleted_merged == out["n_merged"]
    assert counts.deleted_volume == out["n_dissolved"]
    assert counts.spawned == out["spawn_particle"].size
    assert nb + counts.spawned - sum(getattr(counts, r) for r in REASONS) == b.n
    np.testing.assert_allclose(b.bubble_volume[: b.n], out["volume"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(b.bubble_x[: b.n], out["x"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.bubble_v[: b.n], out["v"], rtol=1e-9, atol=1e-12)
    assert res == pytest.approx(out["residual"], rel=1e-9, abs=1e-15)
    assert counts.eq1_residual == res
    assert counts.eq5_l1 == pytest.approx(out["eq5_l1"], rel=1e-9, abs=1e-15)
    kept = np.flatnonzero(out["alive"])
    np.testing.assert_array_equal(b.bubble_id[: kept.size], kept)
    np.testing.assert_array_equal(b.bubble_id[kept.size : b.n], nb + np.arange(b.n - kept.size))
    w = model.work  # the scratch is clean for the next step
    assert not w.a.any() and not w.mark.any() and not w.cnt.any() and not w.vsum.any()


@settings(max_examples=60, deadline=None)
@given(seeds, st.sampled_from([0.0, 0.3, 0.5, 1.0]), st.sampled_from([0.0, 1e-3, 0.05]))
def test_correction_kernels_match_reference(seed, s, min_fraction):
    """The kernels on arbitrary nearest particles and statuses (bubbles at gas-free, medium and
    absent particles included), against ``reference.persistent_correction``."""
    rng = np.random.default_rng(seed)
    frames = random_sequence(seed, n_frames=2, churn=True)
    model = LagrangianBubbleModel(PHASES, persistent())
    seg = model.segment(model.frame_data(0, frames[0][1], True),
                        model.frame_data(1, frames[1][1], True))  # fmt: skip
    parts = ref.Particles(seg.xa, seg.xb, seg.ua, seg.ub, seg.alpha_a, seg.alpha_b, seg.cga,
                          seg.cgb, seg.vol_a, seg.vol_b, seg.flag)  # fmt: skip
    stt = parts.at(s)
    state = rng.integers(-1, 2, seg.n).astype(np.int8)
    want_kind, want_state = ref.hysteresis_kinds(stt, state, 0.3, 0.1, HYSTERESIS_BAND)
    kind = np.empty(seg.n, np.int8)
    k.hysteresis_kinds(s, seg.union, 0.3, 0.1, HYSTERESIS_BAND, state, kind)
    np.testing.assert_array_equal(kind, want_kind)
    np.testing.assert_array_equal(state, want_state)
    nb = int(rng.integers(0, 300))
    present = np.flatnonzero(stt["present"])
    near = rng.choice(present, nb).astype(np.int64)
    in_liquid = rng.uniform(size=nb) > 0.05
    d2 = np.where(in_liquid, 0.25, 4.0) * seg.h(s) ** 2
    status = np.zeros(nb, np.int8)
    pr = k.Pairs(1, np.zeros(max(nb, 1), np.int32), np.zeros(max(nb, 1)), np.zeros(max(nb, 1),
                 np.int64), near, d2)  # fmt: skip
    popped, merged = k.region_split(nb, pr, seg.h(s), status, kind)
    want_status = ref.region_split(near, in_liquid, kind)
    np.testing.assert_array_equal(status, want_status)
    assert popped == (want_status == ref.DEL_REGION).sum()
    assert merged == (want_status == ref.DEL_MERGED).sum()
    volume = rng.uniform(1e-3, 1.0, nb) * DX**3
    min_volume = min_fraction * DX**3
    keep = KEEP_FRACTION * min_volume
    want = ref.persistent_correction(near, volume, status, stt, kind, min_volume, keep)
    vsum = np.zeros(seg.n)
    spawn_i = np.empty(max(seg.n_cand, 1), np.int64)
    spawn_v = np.empty(max(seg.n_cand, 1))
    dissolved, m = k.persistent_correction(nb, near, status, volume, s, seg.union, seg.cand,
                                           seg.n_cand, kind, min_volume, keep, vsum, spawn_i,
                                           spawn_v)  # fmt: skip
    assert not vsum.any()
    np.testing.assert_array_equal(status, want["status"])
    assert dissolved == want["dissolved"]
    np.testing.assert_allclose(volume, want["volume"], rtol=1e-12, atol=0)
    np.testing.assert_array_equal(spawn_i[:m], want["spawn_particle"])
    np.testing.assert_allclose(spawn_v[:m], want["spawn_volume"], rtol=1e-12, atol=0)
    res, gas = k.persistent_residual(nb, near, status, volume, m, spawn_i, spawn_v, s, seg.union,
                                     seg.cand, seg.n_cand, kind, vsum)  # fmt: skip
    assert not vsum.any()
    assert gas == pytest.approx(want["gas"], rel=1e-12)
    assert res == pytest.approx(want["residual"], rel=1e-9, abs=1e-15)
    if min_fraction == 0.0:
        assert res <= EQ1_RTOL


@settings(max_examples=40, deadline=None)
@given(seeds, st.sampled_from([0.0, 0.3, 0.5, 1.0]), st.sampled_from([0.0, 1e-3, 0.05]))
def test_rebalance_kernel_matches_reference(seed, s, min_fraction):
    """``kernels.rebalance_owners`` on the model's scan of random bubbles (many share a
    particle), against ``reference.rebalance_owners``; it moves no bubble and leaves no count."""
    rng = np.random.default_rng(seed)
    params = persistent(min_volume=min_fraction * DX**3)
    nb = int(rng.integers(0, 300))
    model, seg = _model_with_bubbles(seed, nb, rng, params)
    w, b = model.work, model.small
    skin = w.begin(seg, s, nb)
    w.scan(seg, s, 0, nb, skin, b)
    seg.state[:] = rng.integers(-1, 2, seg.n)
    k.hysteresis_kinds(s, seg.union, 0.3, 0.1, HYSTERESIS_BAND, seg.state, seg.kind)
    pr = w.pairs()
    k.region_split(nb, pr, seg.h(s), w.status, seg.kind)
    near = w.near[:nb].copy()
    status = w.status[:nb].copy()
    bx = b.bubble_x[:nb].copy()
    parts = ref.Particles(seg.xa, seg.xb, seg.ua, seg.ub, seg.alpha_a, seg.alpha_b, seg.cga,
                          seg.cgb, seg.vol_a, seg.vol_b, seg.flag)  # fmt: skip
    keep = 0.5 * params.min_volume
    want, want_status = ref.rebalance_owners(bx, near, status, parts.at(s), seg.kind, seg.h(s),
                                             params.min_volume, keep)  # fmt: skip
    owner = near.copy()
    handed, revived = k.rebalance_owners(nb, w.status, b.bubble_x, pr, s, seg.union, seg.kind,
                                         params.min_volume, keep, w.cnt, owner)  # fmt: skip
    np.testing.assert_array_equal(owner, want)
    assert handed == int((want != near).sum())
    assert not w.cnt.any()
    np.testing.assert_array_equal(b.bubble_x[:nb], bx)
    np.testing.assert_array_equal(w.status[:nb], want_status)
    # a merged bubble lives on only where it was handed to a particle
    back = (status == ref.DEL_MERGED) & (want_status == ref.ALIVE)
    assert revived == int(back.sum()) and np.all(want[back] != near[back])
    was_alive = status == ref.ALIVE
    status = want_status
    alive = status == ref.ALIVE
    cnt = np.bincount(want[alive], minlength=seg.n)
    moved = want != near
    # a receiving particle gets one bubble, but for bubbles that would end otherwise
    st0 = parts.at(s)
    g0 = st0["alpha"] * st0["vol"]
    lost = (status == ref.ALIVE) & ((g0[near] <= 0) | (g0[near] < keep)) | back
    free = moved & ~lost  # handed to a particle that had no bubble: one each
    assert np.all(np.bincount(want[free], minlength=seg.n)[want[free]] == 1)
    assert np.all(np.bincount(near[was_alive], minlength=seg.n)[want[free]] == 0)
    assert np.all(cnt[want[moved]] >= 1)
    # a donor had 2 or more bubbles, or too little gas to keep its one
    st_ = parts.at(s)
    g = st_["alpha"] * st_["vol"]
    donor_ok = (np.bincount(near[was_alive], minlength=seg.n)[near] >= 2) | (g[near] <= 0)
    donor_ok |= (g[near] < keep) | np.isin(near, want[moved])  # (or it had received one)
    assert np.all(donor_ok[moved & ~back])


def test_a_surplus_bubble_goes_to_a_neighbour_with_gas_and_none():
    """Particles 0 and 1 (small, with gas) 0.6 apart, h = 1; both bubbles are nearest to 0:
    the first (in bubble order) is handed to 1 and nothing spawns."""
    vol = 0.1
    alpha = np.array([0.05, 0.1])
    al = np.stack([1 - alpha, alpha], 1)
    rho0 = al @ PHASES.rest_density
    from vfbubbles import ParticleFrame

    x = np.array([[0.0, 0, 0], [0.6, 0, 0]])
    frame = ParticleFrame(0.0, np.array([7, 9]), x, np.zeros((2, 3)), al, rho0 * vol, rho0,
                          1.0)  # fmt: skip
    model = LagrangianBubbleModel(PHASES, persistent())
    sb = SmallBubbles.empty()
    sb.n = 2
    sb.bubble_x[:2] = [[0.1, 0, 0], [0.2, 0, 0]]
    sb.bubble_volume[:2] = [0.001, 0.003]
    sb.bubble_id[:2] = [0, 1]
    sb.next_id = 2
    model.small = sb
    (r,) = run([(0, frame)], model.params, model=model)
    s = r.stats
    assert s["spawned"] == 0 and s["n_small"] == 2
    assert s["deleted_volume"] == s["deleted_popped"] == s["deleted_merged"] == 0
    small = r.bubbles["kind"] == BubbleKind.SMALL
    np.testing.assert_array_equal(r.bubbles["id"][small], [0, 1])
    np.testing.assert_array_equal(model.owner_ids, [9, 7])
    np.testing.assert_array_equal(r.bubbles["x"][small], sb.bubble_x[:2])  # nothing moved
    np.testing.assert_allclose(r.bubbles["volume"][small], alpha[[1, 0]] * vol, rtol=1e-14)
    assert s["eq1_residual_output"] <= EQ1_RTOL


# -- every deletion has a reason; ids; ages -----------------------------------------------------


@settings(max_examples=15, deadline=None)
@given(seeds, st.sampled_from(["paper", "persistent"]), st.sampled_from([0.0, 1e-3]))
def test_every_deleted_bubble_has_one_reason_and_ids_are_never_reused(seed, correction, mf):
    frames = random_sequence(seed, n_frames=5)
    p = LagrangianParams(substeps=3, min_volume=mf * DX**3, correction=correction)
    steps = []
    results = run(frames, p, steps)
    live = 0
    seen: dict[int, float] = {}  # id -> birth
    gone: set[int] = set()
    for r in results:
        s = r.stats
        n = s["n_small"]
        assert live + s["spawned"] - sum(s[x] for x in REASONS) == n, r.index
        assert s["deleted_region"] == s["deleted_popped"] + s["deleted_solid"]
        assert s["deleted_solid"] == 0 and s["deleted_outflow"] == 0
        if correction == "paper":
            assert s["deleted_merged"] == 0 and s["eq5_l1"] == s["eq1_residual"]
        live = n
        small = r.bubbles["kind"] == BubbleKind.SMALL
        ids, birth = r.bubbles["id"][small], r.bubbles["birth"][small]
        assert np.unique(ids).size == ids.size
        assert not gone & set(ids.tolist()), "an id came back"
        for i, t in zip(ids.tolist(), birth.tolist(), strict=True):
            assert seen.setdefault(i, t) == t  # a bubble keeps its birth
        gone |= set(seen) - set(ids.tolist())
        assert s["median_age"] == median_age(r.time, r.bubbles["birth"], r.bubbles["kind"])
    for v in steps:  # within frames too: spawned ids are new
        assert np.unique(v.bubbles["id"]).size == v.bubbles["id"].size


def test_deletion_reasons_by_hand():
    """Particles 0 (small), 1 (medium), 2 (large) and 3 (small without gas), h = 1: a bubble
    beside each, and one far from every particle."""
    vol = 0.1
    alpha = [0.05, 0.4, 0.99, 0.0]
    x = [[0, 0, 0], [3, 0, 0], [6, 0, 0], [9, 0, 0]]
    al = np.stack([1 - np.asarray(alpha), np.asarray(alpha)], 1)
    rho0 = al @ PHASES.rest_density
    from vfbubbles import ParticleFrame

    frame = ParticleFrame(0.0, np.arange(4), np.asarray(x, float), np.zeros((4, 3)), al,
                          rho0 * vol, rho0, 1.0)  # fmt: skip
    model = LagrangianBubbleModel(PHASES, persistent())
    sb = SmallBubbles.empty()
    bx = [[0.1, 0, 0], [0.2, 0, 0], [3.1, 0, 0], [6.1, 0, 0], [9.1, 0, 0], [0, 5, 0]]
    sb.n = len(bx)
    sb.bubble_x[: sb.n] = bx
    sb.bubble_volume[: sb.n] = [0.001, 0.003, 0.01, 0.01, 0.01, 0.01]
    sb.bubble_id[: sb.n] = np.arange(sb.n)
    sb.next_id = sb.n
    model.small = sb
    (r,) = run([(0, frame)], model.params, model=model)
    s = r.stats
    assert (s["deleted_popped"], s["deleted_merged"], s["deleted_volume"]) == (2, 1, 1)
    assert s["spawned"] == 0 and s["n_small"] == 2
    small = r.bubbles["kind"] == BubbleKind.SMALL
    np.testing.assert_array_equal(r.bubbles["id"][small], [0, 1])
    # the two bubbles of particle 0 share its gas by their volumes: 1 : 3
    np.testing.assert_allclose(r.bubbles["volume"][small], [0.25 * 0.05 * vol, 0.75 * 0.05 * vol],
                               rtol=1e-14)  # fmt: skip


# -- bubbles that last ------------------------------------------------------------------------


def test_changing_gas_goes_to_the_bubbles_already_there():
    """Particles at rest whose gas rises and falls: the first frame's bubbles stay, each exactly
    its particle's gas, nothing spawned or deleted."""
    x = lattice(6)
    n = x.shape[0]
    rng = np.random.default_rng(3)
    base = rng.uniform(0.01, 0.1, n)
    frames = []
    for f in range(8):
        alpha = base * (1.0 + 0.5 * np.sin(0.7 * f + base * 40))
        frames.append((f, frame_from(0.04 * f, np.arange(n), x, np.zeros((n, 3)), alpha)))
    results = run(frames, persistent(substeps=4))
    ids0 = results[0].bubbles["id"]
    assert ids0.size == n
    for (_, fr), r in zip(frames, results, strict=True):
        np.testing.assert_array_equal(r.bubbles["id"], ids0)
        np.testing.assert_array_equal(r.bubbles["birth"], 0.0)
        gas = fr.particle_alpha[:, 1] * DX**3
        np.testing.assert_allclose(r.bubbles["volume"], gas, rtol=1e-12)
        if r.index:
            assert r.stats["spawned"] == 0 and sum(r.stats[x] for x in REASONS) == 0
            assert r.stats["churn"] == 0.0
    assert results[-1].stats["median_age"] == pytest.approx(0.28)


def test_bubbles_carried_with_their_particles_keep_their_ids():
    """A uniform flow carries particles and bubbles alike: every bubble stays with its particle."""
    x = lattice(6)
    n = x.shape[0]
    v = np.tile([0.05, 0.0, 0.02], (n, 1))
    alpha = np.full(n, 0.05)
    frames = [(f, frame_from(0.04 * f, np.arange(n), x + v * 0.04 * f, v, alpha))
              for f in range(6)]  # fmt: skip
    results = run(frames, persistent(velocity="nearest", substeps=4))
    for r in results[1:]:
        assert r.stats["spawned"] == 0 and r.stats["n_small"] == n
        np.testing.assert_array_equal(r.bubbles["id"], results[0].bubbles["id"])


# -- hysteresis at theta1 ---------------------------------------------------------------------


def hover_frames(levels, other=0.05, shuffle_seed=None):
    """Particles at rest on a lattice, all at ``alpha = other`` but particle 0 (id 0), whose
    alpha is ``levels[f]`` at frame ``f``; with ``shuffle_seed`` the particles' order changes
    every frame (they are matched by id)."""
    x = lattice(3)
    n = x.shape[0]
    rng = np.random.default_rng(shuffle_seed)
    frames = []
    for f, a0 in enumerate(levels):
        alpha = np.full(n, other)
        alpha[0] = a0
        order = rng.permutation(n) if shuffle_seed is not None else np.arange(n)
        frames.append((f, frame_from(0.04 * f, order, x[order], np.zeros((n, 3)), alpha[order])))
    return frames


@pytest.mark.parametrize("shuffle_seed", [None, 5])
def test_a_particle_hovering_at_theta1_keeps_its_small_bubble(shuffle_seed):
    """alpha 0.09, 0.105, 0.095, 0.105 at theta1 = 0.1: never 1.1 theta1, so the particle stays
    small and its bubble keeps its id and birth (without hysteresis it would merge and respawn)."""
    frames = hover_frames([0.09, 0.105, 0.095, 0.105], shuffle_seed=shuffle_seed)
    out = run(frames, persistent(theta1=0.1))
    (_, f0), r0 = frames[0], out[0]
    near, _ = ref.nearest(f0.particle_x, r0.bubbles["x"])
    bid = int(r0.bubbles["id"][np.flatnonzero(f0.particle_id[near] == 0)[0]])
    for (_, f), r in zip(frames, out, strict=True):
        b = r.bubbles
        assert np.all(b["kind"] == BubbleKind.SMALL), r.index  # no medium bubble at all
        assert bid in b["id"].tolist() and b["birth"][b["id"] == bid][0] == 0.0, r.index
        near, _ = ref.nearest(f.particle_x, b["x"][b["id"] == bid])
        assert f.particle_id[near[0]] == 0
        vol = b["volume"][b["id"] == bid][0]
        assert vol == pytest.approx(f.particle_alpha[f.particle_id == 0, 1][0] * DX**3, rel=1e-9)
        if r.index:
            assert r.stats["spawned"] == 0 and sum(r.stats[x] for x in REASONS) == 0
        assert r.stats["eq1_residual_output"] <= EQ1_RTOL


def test_a_medium_particle_stays_medium_above_09_theta1():
    """alpha 0.12 then 0.095 at theta1 = 0.1: it turned medium, and 0.095 >= 0.9 theta1 keeps it
    medium: its medium bubble goes on (same id and birth), no small bubble is spawned at it."""
    frames = hover_frames([0.12, 0.095, 0.095], shuffle_seed=2)
    out = run(frames, persistent(theta1=0.1))
    b0 = out[0].bubbles
    (mid,) = b0["id"][b0["kind"] == BubbleKind.MEDIUM]
    assert mid not in b0["id"][b0["kind"] == BubbleKind.SMALL]  # a new id, never reused
    for r in out:
        b = r.bubbles
        medium = b["kind"] == BubbleKind.MEDIUM
        np.testing.assert_array_equal(b["id"][medium], [mid])
        assert b["birth"][medium][0] == 0.0
        assert r.stats["n_medium"] == 1 and r.stats["n_small"] == 26
        if r.index:
            assert r.stats["spawned"] == 0 and sum(r.stats[x] for x in REASONS) == 0
    # below 0.9 theta1 it turns small: one bubble spawned at it, which goes on with the medium
    # bubble's id and birth (small -> medium -> small keeps the identity)
    back = run(hover_frames([0.12, 0.095, 0.089]), persistent(theta1=0.1))
    assert back[2].stats["n_medium"] == 0 and back[2].stats["spawned"] == 1
    b1, b2 = back[1].bubbles, back[2].bubbles
    (mid,) = b1["id"][b1["kind"] == BubbleKind.MEDIUM]
    assert mid in b2["id"] and b2["birth"][b2["id"] == mid][0] == 0.0


def test_resume_keeps_the_hysteresis_state():
    """A checkpoint while particle 0 sits in the band as a medium particle: the resumed run
    equals the uninterrupted one; a checkpoint that lost the categories would not."""
    frames = hover_frames([0.12, 0.105, 0.105, 0.095], shuffle_seed=4)
    p = persistent(theta1=0.1)
    full = run(frames, p)
    assert all(r.stats["n_medium"] == 1 for r in full)
    first = LagrangianBubbleModel(PHASES, p)
    part1 = run(frames[:2], p, model=first)
    arrays, meta = first.state()
    resumed = LagrangianBubbleModel(PHASES, p)
    resumed.restore(arrays, meta)
    _same(full, part1 + run(frames[2:], p, model=resumed, previous=frames[1]))
    lost = LagrangianBubbleModel(PHASES, p)
    lost.restore({**arrays, "medium_id": np.zeros(0, np.int64),
                  "medium_birth": np.zeros(0)}, meta)  # fmt: skip
    again = run(frames[2:], p, model=lost, previous=frames[1])
    assert again[0].stats["n_medium"] == 0 and again[0].stats["spawned"] == 1


# -- modes, determinism, checkpoints ----------------------------------------------------------


def test_correction_parameter():
    assert LagrangianParams().correction is LagrangianCorrection.PAPER
    assert LagrangianParams(correction="persistent").correction is LagrangianCorrection.PERSISTENT
    assert LagrangianParams(correction="persistent").to_dict()["correction"] == "persistent"
    with pytest.raises(ValueError, match="correction = 'eq6': expected one of"):
        LagrangianParams(correction="eq6")


def test_paper_mode_is_the_default_and_unchanged():
    frames = random_sequence(8, n_frames=3)
    a = run(frames, LagrangianParams(substeps=2))
    b = run(frames, LagrangianParams(substeps=2, correction="paper"))
    c = run(frames, persistent(substeps=2, min_volume=None))
    for x, y in zip(a, b, strict=True):
        assert x.stats == y.stats
        for name in x.bubbles:
            np.testing.assert_array_equal(x.bubbles[name], y.bubbles[name])
    assert a[-1].stats["eq1_residual"] > 1e-3 and c[-1].stats["eq1_residual"] < 1e-3


def _same(xs, ys):
    for a, b in zip(xs, ys, strict=True):
        assert a.stats.keys() == b.stats.keys()
        for key in a.stats:  # NaN (no small bubble) equals NaN
            assert a.stats[key] == b.stats[key] or (
                math.isnan(a.stats[key]) and math.isnan(b.stats[key])
            ), key
        for name in a.bubbles:
            np.testing.assert_array_equal(a.bubbles[name], b.bubbles[name])


@pytest.mark.parametrize("churn", [False, True])
def test_scan_reuse_lists_threads_and_resume_give_identical_output(churn):
    import numba

    frames = random_sequence(21, n_frames=5, churn=churn, shuffle=False)
    p = persistent(min_volume=None)
    full = run(frames, p)
    no_reuse = LagrangianBubbleModel(PHASES, p)
    no_reuse.reuse_scan = False
    lists = LagrangianBubbleModel(PHASES, p)
    lists.work.use_lists = True  # opt-in (the buckets are the default)
    lists.work.list_min_bubbles = 0
    buckets = LagrangianBubbleModel(PHASES, p)
    buckets.work.use_lists = False
    first = LagrangianBubbleModel(PHASES, p)
    part1 = run(frames[:2], p, model=first)
    arrays, meta = first.state()
    resumed = LagrangianBubbleModel(PHASES, p)
    resumed.restore(arrays, meta)
    part2 = run(frames[2:], p, model=resumed, previous=frames[1])
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = run(frames, p)
    finally:
        numba.set_num_threads(old)
    for other in (run(frames, p, model=no_reuse), run(frames, p, model=lists),
                  run(frames, p, model=buckets), part1 + part2, one):  # fmt: skip
        _same(full, other)


@pytest.mark.parametrize("seed", [0, 1])
def test_size_law_on_particles_holds_eq1_and_spawns_several_per_particle(seed):
    """``size_law="lognormal"``: a particle's spawn is several bubbles (median diameter a
    third of the spacing), spread around it; Eq. 1 holds on every particle after every
    correction as with one bubble per spawn."""
    frames = random_sequence(seed, n_frames=3)
    params = persistent(size_law="lognormal", bubble_diameter=DX / 3)
    steps = []
    model = LagrangianBubbleModel(PHASES, params)
    results = list(run_lagrangian(frames, PHASES, params, model=model,
                                  on_step=lambda v, r: steps.append(v)))  # fmt: skip
    for v in steps:
        b, p = v.bubbles, v.particles
        check_eq1(b["x"], b["volume"], p["x"], p["alpha_g"] * p["volume"], p["kind"],
                  f"step at t = {v.time}, s = {v.s}", p["id"], b["owner"])  # fmt: skip
    assert len(results) == 3
    first = steps[0].bubbles  # the first frame's spawn: several bubbles per gas particle
    assert first["id"].size > 2 * np.unique(first["owner"]).size > 0
    with pytest.raises(ValueError, match="persistent"):
        LagrangianParams(size_law="lognormal")


def test_a_particle_bubble_keeps_its_id_through_small_medium_small():
    """Particle 0 alone has gas: small, then medium (its bubble merges into the medium bubble,
    which takes the bubble's id and birth), then small again (the new small bubble goes on with
    that id and birth); ids are never reused and the checkpoint carries the identity."""
    frames, _ = _gas_at_particle_0([0.05, 0.5, 0.5, 0.05, 0.05], 0.0)
    params = persistent(substeps=2)
    out = run(frames, params)
    (first,) = out[0].bubbles["id"]
    births = []
    for r, kind in zip(out, [0, 1, 1, 0, 0], strict=True):
        b = r.bubbles
        assert b["id"].tolist() == [first] and b["kind"].tolist() == [kind], r.index
        births.append(b["birth"][0])
    assert births == [0.0] * 5
    assert out[1].stats["deleted_merged"] == 1 and out[3].stats["spawned"] == 1
    # resumed from the checkpoint of the medium frame: the same ids
    model = LagrangianBubbleModel(PHASES, params)
    head = list(run_lagrangian(frames[:2], PHASES, params, model=model))
    arrays, meta = model.state()
    again = LagrangianBubbleModel(PHASES, params)
    again.restore(arrays, meta)
    tail = run(frames[2:], params, model=again, previous=frames[1])
    assert head[-1].bubbles["id"].tolist() == [first]
    assert [r.bubbles["id"].tolist() for r in tail] == [[first]] * 3
