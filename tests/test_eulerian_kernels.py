"""Each Eulerian numba kernel against its plain-NumPy reference on random inputs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import reference_eulerian as ref
from vfbubbles import eulerian_kernels as k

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


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_locate_and_scale_matches_reference(seed):
    _, shape, _, origin, dx, x, alpha, permitted, volume, alpha_prev = random_case(seed)
    n = x.shape[0]
    v = volume.copy()
    cell = np.zeros(n, np.int64)
    status = np.zeros(n, np.int8)
    k.locate_and_scale(
        x, alpha_prev, origin, 1 / dx, np.array(shape), alpha, permitted, v, cell, status
    )
    rv, rc, rs = ref.locate_and_scale(x, alpha_prev, volume, origin, dx, shape, alpha, permitted)
    np.testing.assert_array_equal(cell, rc)
    np.testing.assert_allclose(v, rv, rtol=1e-14)
    np.testing.assert_array_equal(status, rs)


@settings(max_examples=80, deadline=None)
@given(seeds, st.sampled_from([0.0, 1e-3]))
def test_cell_corrections_match_sorted_water_filling(seed, min_frac):
    rng, shape, n_cells, origin, dx, x, alpha, permitted, volume, _ = random_case(seed)
    cell = ref.cell_index(x, origin, dx, shape)
    status = (rng.uniform(size=cell.size) < 0.1).astype(np.int8)  # some already deleted
    gas = alpha * np.prod(dx) * rng.uniform(0, 0.05)  # small gas volumes force deletions
    min_volume = min_frac * np.prod(dx)
    share = np.zeros(n_cells)
    spawn = np.zeros(n_cells)
    k.cell_corrections(volume, cell, status, gas, permitted, min_volume, share, spawn)
    rshare, rspawn = ref.cell_corrections(volume, cell, status, gas, permitted, min_volume)
    np.testing.assert_allclose(share, rshare, rtol=1e-12)
    np.testing.assert_allclose(spawn, rspawn, rtol=1e-12)


def test_water_filling_by_hand():
    # Cell gas 0.5, bubbles 0.1, 0.3, 0.6: excess 0.5; equal share 1/6 > 0.1, so 0.1 goes,
    # the other two share 0.4: 0.2 each, leaving 0.1 and 0.4 (sum 0.5 = alpha V).
    volume = np.array([0.3, 0.1, 0.6])
    share = np.zeros(1)
    spawn = np.zeros(1)
    k.cell_corrections(volume, np.zeros(3, np.int64), np.zeros(3, np.int8), np.array([0.5]),
                       np.array([True]), 0.0, share, spawn)  # fmt: skip
    assert share[0] == 0.2
    assert spawn[0] == 0.0
    assert np.allclose((volume - share[0])[volume > share[0]], [0.1, 0.4])


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_apply_spawn_conserve_and_keep_order(seed):
    rng, shape, n_cells, origin, dx, x, alpha, permitted, volume, _ = random_case(seed)
    n = x.shape[0]
    cell = ref.cell_index(x, origin, dx, shape)
    status = np.where(permitted[cell], 0, 2).astype(np.int8)
    gas = alpha * np.prod(dx) * rng.uniform(0, 0.1)
    share, spawn = ref.cell_corrections(volume, cell, status, gas, permitted, 0.0)
    kind = rng.integers(0, 2, n_cells).astype(np.int8)
    cap = n + n_cells
    arrays = dict(
        x=np.zeros((cap, 3)), v=np.zeros((cap, 3)), vol=np.zeros(cap), ap=np.zeros(cap),
        id=np.zeros(cap, np.int64), birth=np.zeros(cap), kind=np.zeros(cap, np.int8),
    )  # fmt: skip
    arrays["x"][:n] = x
    arrays["vol"][:n] = volume
    arrays["id"][:n] = np.arange(n)
    cellb = np.zeros(cap, np.int64)
    cellb[:n] = cell
    st_ = np.zeros(cap, np.int8)
    st_[:n] = status
    removed = np.zeros(4, np.int64)
    m, after = k.apply_and_compact(n, cellb, share, alpha, kind, gas, permitted, arrays["x"],
                                   arrays["v"], arrays["vol"], arrays["ap"], arrays["id"],
                                   arrays["birth"], arrays["kind"], st_, removed)  # fmt: skip
    survivors = (status == 0) & (volume - share[cell] > 0)
    assert m == survivors.sum()
    np.testing.assert_array_equal(arrays["id"][:m], np.arange(n)[survivors])  # order kept
    np.testing.assert_allclose(arrays["vol"][:m], (volume - share[cell])[survivors])
    np.testing.assert_array_equal(arrays["kind"][:m], kind[cell[survivors]])
    np.testing.assert_array_equal(arrays["ap"][:m], alpha[cell[survivors]])
    assert removed[1] + removed[2] == n - m
    n_spawn = int((spawn > 0).sum())
    u = rng.uniform(size=(n_spawn, 3))
    m2 = k.spawn(m, spawn, u, origin, dx, np.array(shape), alpha, kind, 100, 2.5, arrays["x"],
                 arrays["v"], arrays["vol"], arrays["ap"], arrays["id"], arrays["birth"],
                 arrays["kind"], after)  # fmt: skip
    assert m2 == m + n_spawn
    new = slice(m, m2)
    np.testing.assert_array_equal(arrays["id"][new], 100 + np.arange(n_spawn))
    np.testing.assert_array_equal(
        ref.cell_index(arrays["x"][new], origin, dx, shape), np.flatnonzero(spawn)
    )
    assert np.all(arrays["birth"][new] == 2.5)
    # Eq. 1 exactly in every permitted cell after correction and spawning.
    np.testing.assert_allclose(after[permitted], gas[permitted], rtol=1e-9, atol=1e-15)
    per_cell = np.bincount(ref.cell_index(arrays["x"][:m2], origin, dx, shape),
                           weights=arrays["vol"][:m2], minlength=n_cells)  # fmt: skip
    np.testing.assert_allclose(per_cell, after, rtol=1e-12, atol=1e-18)


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_interpolation_and_advection_match_reference(seed):
    rng, shape, n_cells, origin, dx, x, *_ = random_case(seed)
    u = rng.normal(0, 1, (*shape, 3))
    open_faces = rng.uniform(size=6) < 0.5
    solid = rng.uniform(size=n_cells) < 0.2
    out = np.zeros_like(x)
    k.interpolate_velocity(x, u, origin, 1 / dx, np.array(shape), out)
    np.testing.assert_allclose(out, ref.trilinear(u, x, origin, dx, shape), rtol=1e-12, atol=1e-12)
    dt = 0.3 * dx.min()
    q = x.copy()
    v = np.zeros_like(x)
    status = np.zeros(x.shape[0], np.int8)
    gone = k.advect(
        x.shape[0], u, origin, 1 / dx, np.array(shape), open_faces, solid, dt, q, v, status
    )
    rq, rv, rs = ref.advect(x, u, origin, dx, shape, open_faces, solid, dt)
    np.testing.assert_array_equal(status, rs)
    assert gone == (rs == 3).sum()
    kept = rs == 0
    np.testing.assert_allclose(q[kept], rq[kept], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v[kept], rv[kept], rtol=1e-9, atol=1e-9)


def test_trilinear_reproduces_linear_fields():
    shape = (4, 5, 3)
    origin = np.array([0.1, -0.2, 0.3])
    dx = np.array([0.2, 0.1, 0.3])
    centres = (
        origin
        + (np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1) + 0.5) * dx
    )
    a = np.array([[1.0, -2.0, 0.5], [0.3, 0.2, -1.0], [2.0, 0.0, 1.0]])
    u = centres @ a.T
    rng = np.random.default_rng(1)
    lo = origin + 0.5 * dx
    hi = origin + (np.asarray(shape) - 0.5) * dx
    p = lo + rng.uniform(size=(100, 3)) * (hi - lo)  # inside the hull of the centres
    out = np.zeros_like(p)
    k.interpolate_velocity(p, u, origin, 1 / dx, np.array(shape), out)
    np.testing.assert_allclose(out, p @ a.T, rtol=1e-12, atol=1e-12)


def test_water_filling_with_equal_volumes_terminates():
    # Ties at the share used to be able to cycle under rounding; three equal bubbles all go.
    volume = np.array([0.1, 0.1, 0.1, 0.5])
    share = np.zeros(1)
    spawn = np.zeros(1)
    k.cell_corrections(volume, np.zeros(4, np.int64), np.zeros(4, np.int8), np.array([0.2]),
                       np.array([True]), 0.0, share, spawn)  # fmt: skip
    assert share[0] == pytest.approx(0.3)
    rng = np.random.default_rng(0)
    for _ in range(200):  # many identical bubbles, the uniform-flow case
        n = int(rng.integers(2, 40))
        v = np.full(n, rng.uniform(1e-6, 1e-3))
        gas = np.array([rng.uniform(0, v.sum())])
        k.cell_corrections(v, np.zeros(n, np.int64), np.zeros(n, np.int8), gas, np.array([True]),
                           0.0, share, spawn)  # fmt: skip
        left = v - share[0]
        assert left[left > 0].sum() == pytest.approx(gas[0], rel=1e-9, abs=1e-18)
