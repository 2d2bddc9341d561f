"""Each Eulerian numba kernel against its plain-NumPy reference on random inputs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vfbubbles.models.eulerian import kernels as k
from vfbubbles.models.eulerian import reference as ref

seeds = st.integers(0, 2**32 - 1)


def random_case(seed: int):
    rng = np.random.default_rng(seed)
    shape = tuple(int(s) for s in rng.integers(1, 6, size=3))
    n_cells = int(np.prod(shape))
    origin = rng.uniform(-1, 1, 3)
    dx = rng.uniform(0.1, 0.5, 3)
    n = int(rng.integers(0, 200))
    x = origin + rng.uniform(0, 1, (n, 3)) * dx * np.asarray(shape)
    alpha = rng.uniform(0, 1, n_cells)
    permitted = rng.uniform(size=n_cells) < 0.8
    volume = rng.uniform(1e-4, 2e-2, n) * np.prod(dx)
    alpha_prev = np.clip(alpha[ref.cell_index(x, origin, dx, shape)] + rng.normal(0, 0.3, n), 0, 1)
    return rng, shape, n_cells, origin, dx, x, alpha, permitted, volume, alpha_prev


def random_bounds(rng, n: int, parts: int) -> np.ndarray:
    """Ascending part bounds over ``range(n)``: the work split must not change any result."""
    inner = np.sort(rng.integers(0, n + 1, parts - 1))
    return np.concatenate([[0], inner, [n]]).astype(np.int64)


def bucket(cell, status, n_cells, permitted=None, bounds=None, counts=None):
    """Run ``bucket_by_cell``; returns ``(perm, cell_start, n_live, n_popped)``."""
    n = cell.shape[0]
    bounds = np.array([0, n], np.int64) if bounds is None else bounds
    part_count = np.zeros((bounds.size - 1, n_cells), np.int32) if counts is None else counts
    cell_start = np.zeros(n_cells + 1, np.int64)
    perm = np.zeros(n, np.int32)
    check = permitted is not None
    n_live, popped = k.bucket_by_cell(
        bounds, counts is not None, check, permitted if check else np.ones(n_cells, bool),
        cell.astype(np.int32), status, part_count, cell_start, perm,
    )  # fmt: skip
    return perm[:n_live], cell_start, n_live, popped


def correct(volume, alpha_prev, status, cell, cell_alpha, cell_kind, gas, permitted, min_volume,
            chunk_cells=None, persistent=False, cell_cap=None):  # fmt: skip
    """Run ``bucket_by_cell`` and ``correct_cells`` on copies; returns all outputs."""
    n_cells = gas.size
    volume, alpha_prev, status = volume.copy(), alpha_prev.copy(), status.copy()
    kind = np.full(volume.shape[0], -1, np.int8)
    perm, cell_start, n_live, _ = bucket(cell, status, n_cells)
    if chunk_cells is None:
        chunk_cells = np.array([0, n_cells], np.int64)
    scaled = np.zeros(n_live)
    work = np.zeros(n_live)
    share = np.full(n_cells, np.nan)
    spawn = np.full(n_cells, np.nan)
    after = np.full(n_cells, np.nan)
    holes = np.full(n_live, -1, np.int32)
    out = np.zeros((chunk_cells.size - 1, 5), np.int64)
    k.correct_cells(
        perm, cell_start, cell_alpha, cell_kind, gas, permitted, np.zeros(n_cells, bool),
        min_volume, persistent, np.zeros(0) if cell_cap is None else cell_cap, chunk_cells,
        volume, alpha_prev, kind, status, scaled, work, share, spawn, after, holes, out,
    )  # fmt: skip
    starts = cell_start[chunk_cells[:-1]]
    freed = np.concatenate(
        [holes[a : a + m] for a, m in zip(starts, out[:, 1:].sum(axis=1), strict=True)]
    )
    return dict(volume=volume, alpha_prev=alpha_prev, kind=kind, status=status, scaled=scaled,
                perm=perm, share=share, spawn=spawn, after=after, holes=freed, out=out)  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_blend_fields_match_reference(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 300))
    frames = [
        dict(alpha=rng.uniform(0, 1, n), c_g=rng.uniform(0, 0.2, n),
             solid=rng.uniform(size=n) < 0.2, u=rng.normal(0, 1, (n, 3)))
        for _ in range(2)
    ]  # fmt: skip
    for s in (0.0, float(rng.uniform(0, 1))):
        a, b = frames
        out = (np.zeros(n), np.zeros(n), np.zeros(n, np.int8), np.zeros(n, bool),
               np.zeros(n, bool), np.full((n, 4), np.nan))  # fmt: skip
        u_b = b["u"] if s else a["u"]
        k.blend_fields(s, a["alpha"], b["alpha"], a["c_g"], b["c_g"], a["solid"], b["solid"],
                       a["u"], u_b, 0.3, 0.1, 2.5, *out)  # fmt: skip
        for got, want in zip(out, ref.blend(a, b, s, 0.3, 0.1, 2.5), strict=True):
            np.testing.assert_array_equal(got if got.ndim == 1 else got[:, :3], want)
        assert np.all(out[-1][:, 3] == 0.0)


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_locate_and_bucket_match_reference(seed):
    rng, shape, n_cells, origin, dx, x, _, permitted, *_ = random_case(seed)
    n = x.shape[0]
    cell = np.full(n, -1, np.int32)
    k.locate(n, x, origin, 1 / dx, np.array(shape), cell)
    np.testing.assert_array_equal(cell, ref.cell_index(x, origin, dx, shape))
    status = np.where(rng.uniform(size=n) < 0.2, 3, 0).astype(np.int8)  # some deleted
    want_perm, want_start, _ = ref.bucket(cell, status, n_cells)
    parts = int(rng.integers(1, 5))
    bounds = random_bounds(rng, n, parts)
    perm, start, n_live, popped = bucket(cell, status.copy(), n_cells, bounds=bounds)
    np.testing.assert_array_equal(perm, want_perm)
    np.testing.assert_array_equal(start, want_start)
    assert n_live == want_perm.size and popped == 0
    # with the counts given, as advect leaves them
    counts = np.zeros((parts, n_cells), np.int32)
    for p in range(parts):
        sel = slice(bounds[p], bounds[p + 1])
        counts[p] = np.bincount(cell[sel][status[sel] == 0], minlength=n_cells)
    given = counts.copy()  # bucket_by_cell overwrites them
    perm, start, *_ = bucket(cell, status.copy(), n_cells, bounds=bounds, counts=counts)
    np.testing.assert_array_equal(perm, want_perm)
    np.testing.assert_array_equal(start, want_start)
    # deleting the bubbles in cells that permit none
    got_status = status.copy()
    want_perm, want_start, want_popped = ref.bucket(cell, status, n_cells, permitted)
    perm, start, n_live, popped = bucket(cell, got_status, n_cells, permitted, bounds=bounds)
    np.testing.assert_array_equal(perm, want_perm)
    np.testing.assert_array_equal(start, want_start)
    assert popped == want_popped.sum()
    np.testing.assert_array_equal(got_status, np.where(want_popped, 2, status))
    # the same with the counts given (the end of a frame, after advect)
    got_status = status.copy()
    perm, start, n_live, popped = bucket(
        cell, got_status, n_cells, permitted, bounds=bounds, counts=given
    )
    np.testing.assert_array_equal(perm, want_perm)
    np.testing.assert_array_equal(start, want_start)
    assert n_live == want_perm.size and popped == want_popped.sum()
    np.testing.assert_array_equal(got_status, np.where(want_popped, 2, status))


def test_size_law_cap_grows_bubbles_to_it_and_spawns_the_rest():
    """One small cell of gas 10 with bubbles of 1 and 3 and a cap of 4: scaled by 2.5 they would
    be 2.5 and 7.5; the second stops at 4, the first grows to 2.5, and 3.5 is spawned. With the
    rest below min_volume they take all of it instead (scaled to sum to 10)."""
    cell = np.zeros(2, np.int32)
    alpha = np.array([0.5])
    kw = dict(chunk_cells=np.array([0, 1], np.int64), persistent=True, cell_cap=np.array([4.0]))
    args = (np.array([1.0, 3.0]), alpha[cell], np.zeros(2, np.int8), cell, alpha,
            np.zeros(1, np.int8), np.array([10.0]), np.array([True]))  # fmt: skip
    got = correct(*args, 0.0, **kw)
    np.testing.assert_allclose(got["volume"], [2.5, 4.0])
    assert got["spawn"][0] == pytest.approx(3.5) and got["out"][0, 0] == 1
    got = correct(*args, 5.0, **kw)  # 3.5 < min_volume: no spawn, the two hold the gas
    np.testing.assert_allclose(got["volume"], [2.5 * 10 / 6.5, 4.0 * 10 / 6.5])
    assert got["spawn"][0] == 0 and got["after"][0] == pytest.approx(10.0)


@settings(max_examples=60, deadline=None)
@given(seeds, st.sampled_from([0.0, 1e-3]), st.booleans())
def test_persistent_correction_matches_reference_and_holds_eq1_per_cell(seed, min_frac, capped):
    """The persistent Eq. 10: every permitted cell's bubbles sum to its gas (to 1e-9, with
    min_volume 0), no bubble is deleted but by dissolving, merging or its region, a medium cell
    keeps one bubble, and the kernel equals the NumPy reference; with a size law's cap, the
    bubbles of a small cell that spawns grew to at most the cap."""
    rng, shape, n_cells, origin, dx, x, alpha, permitted, volume, alpha_prev = random_case(seed)
    n = x.shape[0]
    cell = ref.cell_index(x, origin, dx, shape)
    kind = rng.integers(0, 2, n_cells).astype(np.int8)
    gas = alpha * np.prod(dx) * rng.uniform(0, 0.05)
    gas[rng.uniform(size=n_cells) < 0.1] = 0.0  # some cells lose their gas: bubbles dissolve
    min_volume = min_frac * np.prod(dx)
    dead = rng.uniform(size=n) < 0.1
    status = np.where(dead, 1, 0).astype(np.int8)
    chunk_cells = np.concatenate([[0], np.sort(rng.integers(0, n_cells + 1, 2)), [n_cells]])
    # a cap about the bubbles' own size, so that some grow to it and some cells spawn (with no
    # bubbles, about a cell's gas: the median of nothing is NaN, which no cap is)
    typical = np.median(volume) if n else 0.05 * np.prod(dx)
    cap = rng.uniform(0.5, 2.0, n_cells) * typical if capped else None
    got = correct(volume, alpha_prev, status, cell, alpha, kind, gas, permitted, min_volume,
                  chunk_cells.astype(np.int64), persistent=True, cell_cap=cap)  # fmt: skip
    live = ~dead
    r_vol, _, _, r_status, _, r_spawn, r_after, keep = ref.correct(
        x[live], alpha_prev[live], volume[live], origin, dx, shape, alpha, kind, gas, permitted,
        min_volume, persistent=True, cell_cap=cap,
    )  # fmt: skip
    if capped and min_volume == 0.0:
        scaled, _, _ = ref.locate_and_scale(
            x, alpha_prev, volume, origin, dx, shape, alpha, permitted
        )
        grew = (got["status"] == 0) & (got["spawn"][cell] > 0) & (kind[cell] == 0)
        assert np.all(got["volume"][grew] <= np.maximum(cap[cell], scaled)[grew] * (1 + 1e-12))
    np.testing.assert_array_equal(got["status"][live], r_status)
    kept = np.flatnonzero(live)[keep]
    np.testing.assert_allclose(got["volume"][kept], r_vol[keep], rtol=1e-12)
    np.testing.assert_allclose(got["spawn"], r_spawn, rtol=1e-12)
    np.testing.assert_allclose(got["after"][permitted], r_after[permitted], rtol=1e-9, atol=1e-18)
    alive_after = got["status"] == 0
    if min_volume == 0.0:  # Eq. 1 on every permitted cell, exactly but for rounding
        np.testing.assert_allclose(got["after"][permitted], gas[permitted], rtol=1e-9, atol=0)
        per_cell = np.bincount(cell[alive_after], got["volume"][alive_after], minlength=n_cells)
        np.testing.assert_allclose((per_cell + got["spawn"])[permitted], gas[permitted],
                                   rtol=1e-9, atol=0)  # fmt: skip
    # medium cells hold at most one bubble; no bubble deleted with gas left in a permitted cell
    n_per_cell = np.bincount(cell[alive_after], minlength=n_cells)
    assert np.all(n_per_cell[permitted & (kind == 1)] <= 1)
    scaled = np.zeros(n)
    scaled[got["perm"]] = got["scaled"]
    dissolved = (got["status"] == 1) & live & permitted[cell]
    assert np.all(((gas[cell] == 0) | (scaled <= 0))[dissolved])


@settings(max_examples=80, deadline=None)
@given(seeds, st.sampled_from([0.0, 1e-3]))
def test_correct_cells_match_reference(seed, min_frac):
    rng, shape, n_cells, origin, dx, x, alpha, permitted, volume, alpha_prev = random_case(seed)
    n = x.shape[0]
    cell = ref.cell_index(x, origin, dx, shape)
    kind = rng.integers(0, 2, n_cells).astype(np.int8)
    gas = alpha * np.prod(dx) * rng.uniform(0, 0.05)  # small gas volumes force deletions
    min_volume = min_frac * np.prod(dx)
    dead = rng.uniform(size=n) < 0.1  # some slots are holes already
    status = np.where(dead, 1, 0).astype(np.int8)
    chunk_cells = np.concatenate([[0], np.sort(rng.integers(0, n_cells + 1, 2)), [n_cells]])
    got = correct(volume, alpha_prev, status, cell, alpha, kind, gas, permitted, min_volume,
                  chunk_cells.astype(np.int64))  # fmt: skip
    live = ~dead
    r_vol, r_ap, r_kind, r_status, r_share, r_spawn, r_after, keep = ref.correct(
        x[live], alpha_prev[live], volume[live], origin, dx, shape, alpha, kind, gas, permitted,
        min_volume,
    )  # fmt: skip
    # Eq. 9 (scaled volumes, in run order, where bubbles may live)
    r_scaled, _, _ = ref.locate_and_scale(
        x, alpha_prev, volume, origin, dx, shape, alpha, permitted
    )
    in_ok = permitted[cell[got["perm"]]]
    np.testing.assert_allclose(got["scaled"][in_ok], r_scaled[got["perm"]][in_ok], rtol=1e-14)
    # Eq. 10. The sorted reference and the kernel's fixed point round differently; a share that
    # comes out of cancellation (E - sum of the deleted) is only as exact as the cell's volumes,
    # so the tolerance is relative to the share and to the cell's total bubble volume.
    ok = permitted
    cell_sum = np.bincount(cell[live], weights=np.abs(r_scaled[live]), minlength=n_cells)
    a, b = got["share"][ok], r_share[ok]
    both_inf = np.isinf(a) & np.isinf(b)
    err = np.abs(np.where(both_inf, 0.0, a - b))
    assert np.all(err <= 1e-12 * np.abs(np.where(both_inf, 0.0, b)) + 1e-12 * cell_sum[ok])
    np.testing.assert_allclose(got["spawn"], r_spawn, rtol=1e-12)
    # cell_after, from the reference's own (sorted) water filling: Eq. 1 accuracy
    np.testing.assert_allclose(got["after"][ok], r_after[ok], rtol=1e-9, atol=1e-15)
    # the bubbles: deletions, new volumes, previous gas fraction and kind of the survivors
    np.testing.assert_array_equal(got["status"][live], r_status)
    assert np.all(got["status"][dead] == 1)
    # each survivor gives up its cell's share, exactly (the shares match the reference above)
    scaled = np.zeros(n)
    scaled[got["perm"]] = got["scaled"]
    kept = np.flatnonzero(live)[keep]
    np.testing.assert_array_equal(got["volume"][kept], scaled[kept] - got["share"][cell[kept]])
    np.testing.assert_allclose(got["volume"][kept], r_vol[keep], rtol=1e-7)
    # cell_after is the sum of the survivors' new volumes and the spawned one
    per_cell = np.bincount(cell[kept], got["volume"][kept], minlength=n_cells) + got["spawn"]
    np.testing.assert_allclose(got["after"][ok], per_cell[ok], rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(got["alpha_prev"][live][keep], r_ap[keep])
    np.testing.assert_array_equal(got["kind"][live][keep], r_kind[keep])
    # freed slots: the bubbles deleted now, in cell order (then order in the arrays)
    gone = np.flatnonzero(live)[r_status != 0]
    np.testing.assert_array_equal(got["holes"], gone[np.argsort(cell[gone], kind="stable")])
    out = got["out"].sum(axis=0)
    assert out[0] == (r_spawn > 0).sum()
    assert out[1] == (r_status == 1).sum() and out[2] == (r_status == 2).sum()
    if min_volume == 0.0:  # Eq. 1 exactly in every permitted cell after the correction
        np.testing.assert_allclose(got["after"][ok], gas[ok], rtol=1e-9, atol=1e-15)


def correct_one_cell(volume, gas):
    """The correction of one cell holding ``volume`` (Eq. 9 factor exactly 1)."""
    n = volume.size
    got = correct(volume, np.zeros(n), np.zeros(n, np.int8), np.zeros(n, np.int64), np.zeros(1),
                  np.zeros(1, np.int8), np.array([gas]), np.array([True]), 0.0)  # fmt: skip
    return got["share"][0], got["spawn"][0], got["volume"][got["status"] == 0]


def test_water_filling_by_hand():
    # Cell gas 0.5, bubbles 0.1, 0.3, 0.6: excess 0.5; equal share 1/6 > 0.1, so 0.1 goes,
    # the other two share 0.4: 0.2 each, leaving 0.1 and 0.4 (sum 0.5 = alpha V).
    share, spawn, left = correct_one_cell(np.array([0.3, 0.1, 0.6]), 0.5)
    assert share == 0.2
    assert spawn == 0.0
    assert np.allclose(left, [0.1, 0.4])


def test_water_filling_with_equal_volumes_terminates():
    # Ties at the share used to be able to cycle under rounding; three equal bubbles all go.
    share, _, left = correct_one_cell(np.array([0.1, 0.1, 0.1, 0.5]), 0.2)
    assert share == pytest.approx(0.3)
    rng = np.random.default_rng(0)
    for _ in range(200):  # many identical bubbles, the uniform-flow case
        n = int(rng.integers(2, 40))
        v = np.full(n, rng.uniform(1e-6, 1e-3))
        gas = rng.uniform(0, v.sum())
        _, _, left = correct_one_cell(v, gas)
        assert left.sum() == pytest.approx(gas, rel=1e-9, abs=1e-18)


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_correct_and_spawn_conserve_and_place(seed):
    rng, shape, n_cells, origin, dx, x, alpha, permitted, volume, _ = random_case(seed)
    n = x.shape[0]
    cell = ref.cell_index(x, origin, dx, shape)
    kind = rng.integers(0, 2, n_cells).astype(np.int8)
    gas = alpha * np.prod(dx) * rng.uniform(0, 0.1)
    ap = alpha[cell]  # Eq. 9 factor 1
    got = correct(volume, ap, np.zeros(n, np.int8), cell, alpha, kind, gas, permitted, 0.0)
    spawn = got["spawn"]
    n_spawn = int((spawn > 0).sum())
    u = rng.uniform(size=(n_spawn, 3))
    holes = got["holes"][: int(rng.integers(0, got["holes"].size + 1))]  # some freed slots
    n_new = max(0, n_spawn - holes.size)
    cap = n + n_new
    arrays = dict(x=np.zeros((cap, 3)), v=np.full((cap, 3), np.nan), vol=np.zeros(cap),
                  ap=np.zeros(cap), id=np.arange(cap), birth=np.zeros(cap),
                  kind=np.zeros(cap, np.int8), cell=np.zeros(cap, np.int32),
                  status=np.zeros(cap, np.int8))  # fmt: skip
    arrays["x"][:n] = x
    arrays["vol"][:n] = got["volume"]
    arrays["status"][:n] = got["status"]
    chunk_cells = np.array([0, n_cells // 2, n_cells], np.int64)
    first = np.array([0, (spawn[: n_cells // 2] > 0).sum()], np.int64)
    k.spawn(n, holes, chunk_cells, first, spawn, u, origin, dx, 1 / dx, np.array(shape), alpha,
            kind, 100, 2.5, *arrays.values())  # fmt: skip
    slots = np.concatenate([holes[:n_spawn], n + np.arange(n_new)]).astype(np.int64)
    points, cells = ref.spawn_points(spawn, u, origin, dx, shape)
    np.testing.assert_array_equal(arrays["x"][slots], points)
    np.testing.assert_array_equal(ref.cell_index(points, origin, dx, shape), cells)
    np.testing.assert_array_equal(arrays["cell"][slots], cells)
    np.testing.assert_array_equal(arrays["id"][slots], 100 + np.arange(n_spawn))
    np.testing.assert_array_equal(arrays["vol"][slots], spawn[cells])
    np.testing.assert_array_equal(arrays["ap"][slots], alpha[cells])
    np.testing.assert_array_equal(arrays["kind"][slots], kind[cells])
    assert np.all(arrays["birth"][slots] == 2.5)
    assert np.all(arrays["v"][slots] == 0.0) and np.all(arrays["status"][slots] == 0)
    # Eq. 1 exactly in every permitted cell after correction and spawning, from the positions
    live = arrays["status"] == 0
    per_cell = np.bincount(ref.cell_index(arrays["x"][live], origin, dx, shape),
                           weights=arrays["vol"][live], minlength=n_cells)  # fmt: skip
    np.testing.assert_allclose(per_cell, got["after"], rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(got["after"][permitted], gas[permitted], rtol=1e-9, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_interpolation_and_advection_match_reference(seed):
    rng, shape, n_cells, origin, dx, x, *_ = random_case(seed)
    n = x.shape[0]
    u = rng.normal(0, 1, (*shape, 3))
    u4 = np.zeros((n_cells, 4))
    u4[:, :3] = u.reshape(-1, 3)
    open_faces = rng.uniform(size=6) < 0.5
    solid = rng.uniform(size=n_cells) < 0.2
    out = np.zeros_like(x)
    k.interpolate_velocity(x, u4, origin, 1 / dx, np.array(shape), out)
    np.testing.assert_allclose(out, ref.trilinear(u, x, origin, dx, shape), rtol=1e-12, atol=1e-12)
    scalar = np.zeros_like(x)
    k.interpolate_velocity(x, u4, origin, 1 / dx, np.array(shape), scalar, False)
    np.testing.assert_array_equal(scalar, out)  # the vector corner sums change no bit
    dt = 0.3 * dx.min()
    q = x.copy()
    v = np.full_like(x, np.nan)
    dead = rng.uniform(size=n) < 0.1
    status = np.where(dead, 1, 0).astype(np.int8)
    cell = np.full(n, -1, np.int32)
    parts = int(rng.integers(1, 4))
    bounds = random_bounds(rng, n, parts)
    counts = np.full((parts, n_cells), -1, np.int32)
    gone = k.advect(bounds, u4, origin, 1 / dx, np.array(shape), open_faces, solid, dt, True, q, v,
                    cell, status, counts, True)  # fmt: skip
    rq, rv, rs, _ = ref.advect(x, u, origin, dx, shape, open_faces, solid, dt)
    np.testing.assert_array_equal(status, np.where(dead, 1, rs))
    assert gone == (rs[~dead] == 3).sum()
    kept = ~dead & (rs == 0)
    np.testing.assert_allclose(q[kept], rq[kept], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v[kept], rv[kept], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(cell[kept], ref.cell_index(q[kept], origin, dx, shape))
    np.testing.assert_array_equal(q[~kept], x[~kept])  # the deleted and the departed stay put
    for p in range(parts):
        sel = np.zeros(n, bool)
        sel[bounds[p] : bounds[p + 1]] = True
        np.testing.assert_array_equal(counts[p], np.bincount(cell[sel & kept], minlength=n_cells))
    # without velocity output, v is left alone
    v2 = np.full_like(x, 7.0)
    k.advect(bounds, u4, origin, 1 / dx, np.array(shape), open_faces, solid, dt, False, x.copy(),
             v2, cell, np.where(dead, 1, 0).astype(np.int8), counts, True)  # fmt: skip
    assert np.all(v2 == 7.0)


def test_trilinear_reproduces_linear_fields():
    shape = (4, 5, 3)
    origin = np.array([0.1, -0.2, 0.3])
    dx = np.array([0.2, 0.1, 0.3])
    centres = (
        origin
        + (np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1) + 0.5) * dx
    )
    a = np.array([[1.0, -2.0, 0.5], [0.3, 0.2, -1.0], [2.0, 0.0, 1.0]])
    u4 = np.zeros((int(np.prod(shape)), 4))
    u4[:, :3] = (centres @ a.T).reshape(-1, 3)
    rng = np.random.default_rng(1)
    lo = origin + 0.5 * dx
    hi = origin + (np.asarray(shape) - 0.5) * dx
    p = lo + rng.uniform(size=(100, 3)) * (hi - lo)  # inside the hull of the centres
    out = np.zeros_like(p)
    k.interpolate_velocity(p, u4, origin, 1 / dx, np.array(shape), out)
    np.testing.assert_allclose(out, p @ a.T, rtol=1e-12, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_gather_sorted_matches_reference(seed):
    rng, shape, n_cells, origin, dx, x, _, permitted, volume, alpha_prev = random_case(seed)
    n = x.shape[0]
    cell = ref.cell_index(x, origin, dx, shape).astype(np.int32)
    status = np.where(rng.uniform(size=n) < 0.2, 3, 0).astype(np.int8)
    src = dict(x=x, v=rng.normal(size=(n, 3)), vol=volume, ap=alpha_prev,
               id=rng.permutation(n).astype(np.int64), birth=rng.uniform(size=n),
               kind=rng.integers(0, 2, n).astype(np.int8), cell=cell)  # fmt: skip
    perm, start, n_live, _ = bucket(cell, status.copy(), n_cells, permitted)
    dst = {key: np.zeros_like(a) for key, a in src.items()}
    dst_status = np.full(n, 9, np.int8)
    cell_volume = np.full(n_cells, np.nan)
    n_small, n_medium = k.gather_sorted(n_live, perm, start, *src.values(), *dst.values(),
                                        dst_status, cell_volume)  # fmt: skip
    want_perm, _, _ = ref.bucket(cell, status, n_cells, permitted)
    for key, a in src.items():
        np.testing.assert_array_equal(dst[key][:n_live], a[want_perm])
    assert np.all(dst_status[:n_live] == 0)
    np.testing.assert_array_equal(perm, np.arange(n_live))  # the runs of the sorted arrays
    np.testing.assert_allclose(
        cell_volume, np.bincount(cell[want_perm], volume[want_perm], minlength=n_cells),
        rtol=1e-12, atol=1e-18,
    )  # fmt: skip
    assert n_small == (src["kind"][want_perm] == 0).sum()
    assert n_medium == (src["kind"][want_perm] == 1).sum()


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_eq1_residual_and_cell_volume_match_reference(seed):
    rng, shape, n_cells, origin, dx, x, alpha, permitted, volume, _ = random_case(seed)
    gas = alpha * np.prod(dx)
    after = gas * rng.uniform(0.5, 1.5, n_cells)
    r, g = k.eq1_residual(after, gas, permitted)
    want_r, want_g = ref.eq1_residual(after, gas, permitted)
    assert r == pytest.approx(want_r, rel=1e-12, abs=1e-300)
    assert g == pytest.approx(want_g, rel=1e-12, abs=1e-300)
    status = np.where(rng.uniform(size=x.shape[0]) < 0.2, 2, 0).astype(np.int8)
    got = k.cell_bubble_volume(x.shape[0], x, volume, status, origin, 1 / dx, np.array(shape),
                               n_cells)  # fmt: skip
    live = status == 0
    want = np.bincount(ref.cell_index(x[live], origin, dx, shape), volume[live], minlength=n_cells)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-18)


@settings(max_examples=60, deadline=None)
@given(seeds, st.booleans())
def test_advect_vector_path_matches_scalar_path(seed, velocity):
    # With simd, runs of eight bubbles go through vector lanes and the rest one at a time; with
    # simd False all go one at a time in scalar code. Parts of fewer than eight bubbles use the
    # scalar tail in either case. Every path must give the same bits.
    rng, shape, n_cells, origin, dx, _, *_ = random_case(seed)
    n = int(rng.integers(0, 200))
    x = origin + rng.uniform(-0.05, 1.05, (n, 3)) * dx * np.asarray(shape)
    x = np.clip(x, origin, origin + dx * np.asarray(shape) * (1 - 1e-12))
    u4 = rng.normal(0, 1, (n_cells, 4))
    u4[:, 3] = 0.0
    open_faces = rng.uniform(size=6) < 0.5
    solid = rng.uniform(size=n_cells) < 0.2
    status = np.where(rng.uniform(size=n) < 0.1, 1, 0).astype(np.int8)
    dt = 0.5 * dx.min()
    results = []
    whole, sevens = np.array([0, n]), np.unique(np.append(np.arange(0, n, 7), n))
    for bounds, simd in ((whole, True), (sevens, True), (whole, False), (sevens, False)):
        q, v, cell, st_ = x.copy(), np.full_like(x, 7.0), np.full(n, -1, np.int32), status.copy()
        counts = np.zeros((bounds.size - 1, n_cells), np.int32)
        gone = k.advect(bounds.astype(np.int64), u4, origin, 1 / dx, np.array(shape), open_faces,
                        solid, dt, velocity, q, v, cell, st_, counts, simd)  # fmt: skip
        results.append((gone, q, v, cell, st_, counts.sum(axis=0)))
    for other in results[1:]:
        for a, b in zip(results[0], other, strict=True):
            np.testing.assert_array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(seeds, st.sampled_from([0.0, 1e-3]))
def test_hand_over_fills_holes_from_neighbours_and_matches_reference(seed, min_frac):
    """``fill_holes``: each cell with gas and no bubble that has a neighbour with two or more
    takes one (the nearest; never a medium cell's largest), moved by at most 1.5 cells per axis
    into it; no donor is left empty; cells with no such neighbour stay empty (they spawn);
    kernel equals the reference."""
    rng, shape, n_cells, origin, dx, x, alpha, permitted, volume, _ = random_case(seed)
    n = x.shape[0]
    cell = ref.cell_index(x, origin, dx, shape)
    kind = rng.integers(0, 3, n_cells).astype(np.int8)
    gas = alpha * np.prod(dx)
    gas[rng.uniform(size=n_cells) < 0.2] = 0.0
    min_volume = min_frac * np.prod(dx)
    perm, start, _, _ = bucket(cell, np.zeros(n, np.int8), n_cells)
    r_x, r_cell, r_moved = ref.fill_holes(x[perm], cell[perm], volume[perm], kind, gas, permitted,
                                          min_volume, origin, dx, np.asarray(shape))  # fmt: skip
    got_x, got_cell = x.copy(), cell.copy()
    count = np.zeros(n_cells, np.int32)
    moved = k.fill_holes(perm, start, kind, gas, permitted, min_volume,
                         np.asarray(shape, np.int64), origin, dx, got_x, got_cell, volume,
                         count)  # fmt: skip
    assert moved == r_moved
    np.testing.assert_array_equal(got_cell[perm], r_cell)
    np.testing.assert_array_equal(got_x[perm], r_x)
    # where they stand is the cell they are counted in, and they moved by at most 1.5 cells
    np.testing.assert_array_equal(ref.cell_index(got_x, origin, dx, shape), got_cell)
    assert np.all(np.abs(got_x - x) <= 1.5 * dx + 1e-12)
    before = np.bincount(cell, minlength=n_cells)
    after = np.bincount(got_cell, minlength=n_cells)
    np.testing.assert_array_equal(after, count)
    assert np.all(after[before > 0] >= 1)  # a donor keeps a bubble
    took = (before == 0) & (after == 1)
    assert took.sum() == moved and np.all(after[before == 0] <= 1)
    assert np.all((gas[took] > 0) & (gas[took] >= min_volume) & permitted[took])
    changed = got_cell != cell
    assert np.all(kind[cell[changed]] != 2) and np.all(before[cell[changed]] >= 2)
    for p in np.flatnonzero(changed & (kind[cell] == 1)):  # a medium cell keeps its largest
        mine = cell == cell[p]
        assert (
            volume[p] < volume[mine].max() or np.flatnonzero(mine & (volume == volume[p]))[0] != p
        )


def test_hand_over_takes_the_bubble_nearest_to_the_empty_cell():
    """Two cells along x, both small with gas: the empty one takes, of its neighbour's two
    bubbles, the one nearer to their shared face, put at its mirror image; nothing spawns."""
    shape = np.array([2, 1, 1], np.int64)
    origin, dx = np.zeros(3), np.full(3, 0.1)
    x = np.array([[0.13, 0.05, 0.05], [0.18, 0.05, 0.05]])  # both in cell 1; face at x = 0.1
    cell = ref.cell_index(x, origin, dx, shape)
    perm, start, _, _ = bucket(cell, np.zeros(2, np.int8), 2)
    gas = np.full(2, 1e-4)
    moved = k.fill_holes(perm, start, np.zeros(2, np.int8), gas, np.ones(2, bool), 0.0, shape,
                         origin, dx, x, cell, np.full(2, 1e-6), np.zeros(2, np.int32))  # fmt: skip
    assert moved == 1 and cell.tolist() == [0, 1]
    np.testing.assert_allclose(x[0], [0.07, 0.05, 0.05])  # 0.03 past the face, mirrored
