"""Foam membranes (power-diagram clipping of icospheres): radical-plane caps, power cells,
closed manifold pieces, untouched isolated bubbles, ids per face; the Numba kernels against the
pure-Python clip (``vfbubbles.geometry.foam_reference``); the foam selection against brute
force."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from vfbubbles.geometry import foam_kernels
from vfbubbles.geometry import foam_reference as ref
from vfbubbles.geometry.foam import (
    foam_mesh,
    foam_selection,
    icosphere,
    mesh_range,
    neighbour_lists,
    touching_pairs,
)


def power(x: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    """Power distance of points ``x`` to the sphere ``(c, r)``."""
    return np.sum((x - c) ** 2, axis=-1) - r * r


def pieces(vertices, faces, fid):
    """Per bubble id: (its vertices, its faces reindexed to them)."""
    out = {}
    for i in np.unique(fid):
        f = faces[fid == i]
        used = np.unique(f)
        remap = np.full(len(vertices), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        out[int(i)] = (vertices[used], remap[f])
    return out


def assert_closed_manifold(f: np.ndarray) -> None:
    """Every undirected edge in exactly two faces, every directed edge once (oriented)."""
    und = Counter()
    dirs = Counter()
    for a, b, c in f:
        for u, v in ((a, b), (b, c), (c, a)):
            und[(min(u, v), max(u, v))] += 1
            dirs[(u, v)] += 1
    assert set(und.values()) == {2}
    assert set(dirs.values()) == {1}


def assert_in_power_cells(vertices, fid, faces, centres, radii, ids):
    for k, i in enumerate(ids):
        vi = vertices[np.unique(faces[fid == i])]
        own = power(vi, centres[k], radii[k])
        for j in range(len(ids)):
            if j != k:
                assert np.all(own <= power(vi, centres[j], radii[j]) + 1e-9)


def volume(v: np.ndarray, f: np.ndarray) -> float:
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6)


def test_icosphere_counts_and_closed():
    for s in range(3):
        v, f = icosphere(s)
        assert len(v) == 10 * 4**s + 2 and len(f) == 20 * 4**s
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-14)
        assert_closed_manifold(f)
        assert volume(v, f) > 0


def test_two_overlapping_spheres_caps_on_radical_plane_and_power_cells():
    centres = np.array([[0.0, 0.0, 0.0], [1.5e-3, 0.2e-3, -0.1e-3]])
    radii = np.array([1.0e-3, 0.8e-3])
    ids = np.array([7, 3], dtype=np.int64)
    v, f, fid = foam_mesh(centres, radii, ids, subdivisions=3)
    assert set(np.unique(fid)) == {3, 7}
    ps = pieces(v, f, fid)
    for k, i in enumerate(ids):
        vi, fi = ps[int(i)]
        assert_closed_manifold(fi)
        assert volume(vi, fi) > 0
        # vertices off the sphere are cap vertices: on the radical plane
        off = np.abs(np.linalg.norm(vi - centres[k], axis=1) - radii[k]) > 1e-12
        assert off.sum() > 3
        g = power(vi[off], centres[0], radii[0]) - power(vi[off], centres[1], radii[1])
        assert np.all(np.abs(g) <= 1e-9)
    assert_in_power_cells(v, fid, f, centres, radii, ids)


def test_non_touching_bubbles_stay_whole_icospheres():
    centres = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    radii = np.array([1.0, 1.5])
    ids = np.array([0, 1], dtype=np.int64)
    v, f, fid = foam_mesh(centres, radii, ids, subdivisions=2)
    assert len(touching_pairs(centres, radii)) == 0
    assert len(v) == 2 * 162 and len(f) == 2 * 320
    ps = pieces(v, f, fid)
    for k in range(2):
        vi, fi = ps[k]
        assert len(vi) == 162 and len(fi) == 320
        np.testing.assert_allclose(np.linalg.norm(vi - centres[k], axis=1), radii[k], rtol=1e-14)
        assert_closed_manifold(fi)


def test_face_bubble_id_names_each_faces_bubble():
    centres = np.array([[0.0, 0.0, 0.0], [1.2, 0.0, 0.0], [10.0, 0.0, 0.0]])
    radii = np.array([1.0, 1.0, 0.5])
    ids = np.array([11, 22, 33], dtype=np.int64)
    v, f, fid = foam_mesh(centres, radii, ids)
    assert fid.dtype == np.int64 and f.dtype == np.int64 and v.dtype == np.float64
    assert len(fid) == len(f)
    for k, i in enumerate(ids):
        vi = v[np.unique(f[fid == i])]
        # every vertex is within its own bubble's sphere and near its centre
        assert np.all(np.linalg.norm(vi - centres[k], axis=1) <= radii[k] * (1 + 1e-12))
    # pieces do not share vertices
    owners = [set(np.unique(f[fid == i]).tolist()) for i in ids]
    assert not (owners[0] & owners[1]) and not (owners[1] & owners[2])


def test_equal_spheres_membrane_is_mid_plane():
    centres = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    radii = np.array([0.8, 0.8])
    ids = np.array([0, 1], dtype=np.int64)
    v, f, fid = foam_mesh(centres, radii, ids, subdivisions=3)
    ps = pieces(v, f, fid)
    for k in range(2):
        vi, fi = ps[k]
        assert_closed_manifold(fi)
        off = np.abs(np.linalg.norm(vi - centres[k], axis=1) - radii[k]) > 1e-12
        np.testing.assert_allclose(vi[off, 0], 0.5, atol=1e-12)
        side = vi[:, 0] - 0.5
        assert np.all(side <= 1e-12) if k == 0 else np.all(side >= -1e-12)
    # the two pieces mirror each other: same volume
    assert volume(*ps[0]) == pytest.approx(volume(*ps[1]), rel=1e-9)


def test_three_stacked_bubbles_cap_clipped_by_third_plane():
    centres = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0]])
    radii = np.array([0.8, 0.8, 0.8])
    ids = np.array([0, 1, 2], dtype=np.int64)
    v, f, fid = foam_mesh(centres, radii, ids, subdivisions=3)
    assert_in_power_cells(v, fid, f, centres, radii, ids)
    for _, (vi, fi) in pieces(v, f, fid).items():
        assert_closed_manifold(fi)
        assert volume(vi, fi) > 0


@pytest.mark.parametrize("seed", [0, 1])
def test_random_cluster_power_cells_and_closed(seed):
    rng = np.random.default_rng(seed)
    n = 20
    centres = rng.uniform(0.0, 4e-3, size=(n, 3))
    radii = rng.uniform(0.6e-3, 1.2e-3, size=n)
    ids = rng.permutation(1000)[:n].astype(np.int64)
    assert len(touching_pairs(centres, radii)) > n  # overlapping cluster
    v, f, fid = foam_mesh(centres, radii, ids, subdivisions=2)
    assert_in_power_cells(v, fid, f, centres, radii, ids)
    for _, (vi, fi) in pieces(v, f, fid).items():
        assert_closed_manifold(fi)
        assert volume(vi, fi) > 0


def test_touching_pairs_matches_brute_force():
    rng = np.random.default_rng(3)
    c = rng.uniform(0, 5, size=(30, 3))
    r = rng.uniform(0.3, 1.0, size=30)
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    brute = [(a, b) for a in range(30) for b in range(a + 1, 30) if d[a, b] < r[a] + r[b]]
    assert [tuple(p) for p in touching_pairs(c, r)] == brute


def test_empty_and_single():
    v, f, fid = foam_mesh(np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64))
    assert v.shape == (0, 3) and f.shape == (0, 3) and fid.shape == (0,)
    v, f, fid = foam_mesh(np.zeros((1, 3)), np.ones(1), np.array([5]), subdivisions=1)
    assert len(v) == 42 and len(f) == 80 and set(fid) == {5}


def test_small_bubble_inside_big_one_has_no_faces():
    centres = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    _v, f, fid = foam_mesh(centres, np.array([1.0, 0.2]), np.array([4, 9]))
    assert set(fid) == {4}
    assert_closed_manifold(f)
    with pytest.raises(ValueError):
        foam_mesh(centres, np.array([1.0, -0.2]), np.array([4, 9]))
    with pytest.raises(ValueError):
        foam_mesh(np.array([[0.0, 0.0, np.nan], [0.1, 0.0, 0.0]]), np.ones(2), np.array([4, 9]))


@pytest.mark.parametrize("seed", range(8))
def test_dense_clusters_all_subdivisions(seed):
    rng = np.random.default_rng(100 + seed)
    n = 25
    centres = rng.uniform(0.0, 3e-3, size=(n, 3))
    radii = rng.uniform(0.3e-3, 1.5e-3, size=n)
    ids = np.arange(n, dtype=np.int64)
    v, f, fid = foam_mesh(centres, radii, ids, subdivisions=seed % 4)
    assert_in_power_cells(v, fid, f, centres, radii, ids)
    for _, (vi, fi) in pieces(v, f, fid).items():
        assert_closed_manifold(fi)
        assert volume(vi, fi) > 0


# --- the Numba kernels against the pure-Python clip (geometry/foam_reference.py) ------------


def assert_same_as_reference(centres, radii, subdivisions):
    """Same pieces as the pure-Python clip: counts, faces (exactly), vertices (to rounding)."""
    n = len(radii)
    ids = np.arange(100, 100 + n, dtype=np.int64)
    v, f, fid = foam_mesh(centres, radii, ids, subdivisions=subdivisions)
    rv, rf, rfid = ref.reference_foam_mesh(centres, radii, ids, subdivisions=subdivisions)
    assert v.shape == rv.shape and f.shape == rf.shape
    np.testing.assert_array_equal(fid, rfid)
    np.testing.assert_array_equal(f, rf)
    scale = float(np.abs(centres).max() + radii.max())
    np.testing.assert_allclose(v, rv, rtol=0, atol=1e-11 * scale)
    # per piece: same vertex and face counts
    for k, (pv, pf) in enumerate(ref.reference_pieces(centres, radii, subdivisions)):
        assert np.count_nonzero(fid == ids[k]) == len(pf)
        assert len(np.unique(f[fid == ids[k]])) == len(pv)


@pytest.mark.parametrize("seed", range(6))
def test_kernels_match_reference_on_random_clusters(seed):
    rng = np.random.default_rng(200 + seed)
    n = 40
    centres = rng.uniform(0.0, 4e-3, size=(n, 3))
    radii = rng.uniform(0.3e-3, 1.4e-3, size=n)
    assert_same_as_reference(centres, radii, subdivisions=seed % 4)


def test_kernels_match_reference_benchmark_like_foam():
    rng = np.random.default_rng(0)
    n = 300
    centres = rng.uniform(0, 0.1 * (n / 2000) ** (1 / 3), (n, 3))
    radii = rng.uniform(0.002, 0.004, n)
    assert_same_as_reference(centres, radii, subdivisions=2)


def test_kernels_match_reference_with_vertices_on_planes():
    # rb^2 = ra^2 + d^2 puts the radical plane through a's centre: icosphere vertices with
    # x == 0 lie on it (the tolerance rule); equal spheres at +-t/|(t, 0, 1)| put a's
    # icosahedron vertices (t, 0, +-1)/|.| onto the mid plane
    t = (1.0 + 5.0**0.5) / 2.0
    d = t / np.hypot(t, 1.0)
    cases = [
        (np.array([[0.0, 0.0, 0.0], [0.7, 0.0, 0.0]]), np.array([1.0, np.hypot(1.0, 0.7)])),
        (np.array([[-d, 0.0, 0.0], [d, 0.0, 0.0]]), np.array([1.0, 1.0])),
        (
            np.array([[0.0, 0.0, 0.0], [0.7, 0.0, 0.0], [0.0, 0.0, 0.9]]),
            np.array([1.0, np.hypot(1.0, 0.7), np.hypot(1.0, 0.9)]),
        ),
    ]
    for centres, radii in cases:
        for s in range(4):
            assert_same_as_reference(centres, radii, s)
            v, f, fid = foam_mesh(centres, radii, np.arange(len(radii)), subdivisions=s)
            for _, (vi, fi) in pieces(v, f, fid).items():
                assert_closed_manifold(fi)
                assert volume(vi, fi) > 0
    # a lattice foam: many planes through vertices and edges at once
    g = np.arange(4) * 1.6
    centres = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    assert_same_as_reference(centres, np.ones(len(centres)), subdivisions=2)


def alloc(cap_v, cap_f):
    return np.empty((cap_v, 3)), np.empty((cap_f, 3), np.int64), np.empty(cap_f, np.int64)


def test_many_threads_chunks_same_as_one():
    rng = np.random.default_rng(5)
    n = 3000
    centres = rng.uniform(0, 0.1 * (n / 2000) ** (1 / 3), (n, 3))
    radii = rng.uniform(0.002, 0.004, n)
    ids = rng.permutation(n).astype(np.int64)
    v, f, fid = foam_mesh(centres, radii, ids)
    ptr, nbr = neighbour_lists(touching_pairs(centres, radii), n)
    uv, uf = icosphere(2)
    args = (centres, radii, ids, ptr, nbr, uv, uf)
    # one chunk, large; then tiny workspaces and outputs, grown again and again on the way
    big = foam_kernels.mesh_chunk(0, n, *args, 400, 800, *alloc(10**6, 2 * 10**6), 0, 0)
    assert big[0] == n
    for room in (0, 1, 100):
        v1, f1, fid1 = mesh_range(0, n, args, room)
        np.testing.assert_array_equal(v, v1)
        np.testing.assert_array_equal(f, f1)
        np.testing.assert_array_equal(fid, fid1)
    a, tv, tf = foam_kernels.mesh_chunk(0, n, *args, 8, 8, *alloc(1000, 1000), 0, 0)
    assert 0 < a < n and tv <= 1000 and tf <= 1000
    assert np.count_nonzero(np.isin(fid, ids[:a])) == tf
    assert_closed_manifold(f[np.isin(fid, ids[:30])])


def test_neighbour_lists_ascending_csr():
    pairs = np.array([[0, 3], [1, 2], [0, 1], [2, 3]])
    ptr, nbr = neighbour_lists(pairs, 5)
    assert ptr.tolist() == [0, 2, 4, 6, 8, 8]
    assert nbr.tolist() == [1, 3, 0, 2, 1, 3, 0, 2]


# --- foam_selection -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_foam_selection_matches_brute_force(seed):
    rng = np.random.default_rng(300 + seed)
    n = 60
    centres = rng.uniform(0.0, 1.0, size=(n, 3))
    radii = rng.uniform(0.02, 0.12, size=n)
    surface = rng.uniform(0.0, 1.0, size=(40, 3))
    surface[:, 2] = 0.8
    brute = ref.reference_touching(centres, radii)
    got = foam_selection(centres, radii)
    assert got.dtype == np.bool_ and got.shape == (n,)
    np.testing.assert_array_equal(got, brute)
    assert 0 < brute.sum() < n
    for depth in (0.05, 0.2, 0.5):
        brute = ref.reference_touching(centres, radii) & ref.reference_near_surface(
            centres, surface, depth
        )
        np.testing.assert_array_equal(foam_selection(centres, radii, surface, depth), brute)
    # depth exactly the distance to the nearest vertex counts as within
    a = int(np.flatnonzero(ref.reference_touching(centres, radii))[0])
    dmin = float(np.min(np.linalg.norm(surface - centres[a], axis=1)))
    assert foam_selection(centres, radii, surface, dmin)[a]
    assert not foam_selection(centres, radii, surface, np.nextafter(dmin, 0))[a]


def test_foam_selection_edge_cases():
    centres = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    radii = np.array([0.6, 0.6, 1.0])
    assert foam_selection(centres, radii).tolist() == [True, True, False]
    assert foam_selection(centres, radii, np.zeros((0, 3)), 1.0).tolist() == [False] * 3
    assert foam_selection(centres[:0], radii[:0]).shape == (0,)
    with pytest.raises(ValueError):
        foam_selection(centres, radii, np.zeros((1, 3)), None)
    with pytest.raises(ValueError):
        foam_selection(centres, radii, None, 1.0)
