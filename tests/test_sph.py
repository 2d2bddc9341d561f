"""SPH kernels (normalisation, gradient moments, against the formulas) and the cell-grid
neighbour search (against brute force and scipy's cKDTree, edge cases included)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from vfbubbles.core import sph
from vfbubbles.models.lagrangian import reference as ref

seeds = st.integers(0, 2**32 - 1)
KERNELS = ["cubic", "wendland2"]


def lattice_around(h: float, spacing: float, offset: np.ndarray) -> np.ndarray:
    """A cubic lattice covering the kernel support around the origin, shifted by ``offset``."""
    n = int(np.ceil(h / spacing)) + 2
    g = np.arange(-n, n + 1) * spacing
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + offset


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_integrates_to_one_on_a_fine_lattice(kernel, seed):
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.01, 2.0)
    dx = h / 10
    pts = lattice_around(h, dx, rng.uniform(0, dx, 3))
    w = sph.kernel(np.linalg.norm(pts, axis=1), h, kernel)
    assert abs(w.sum() * dx**3 - 1.0) < 1e-3


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("frac", [4, 8])
def test_gradient_first_moment_is_minus_identity(kernel, frac):
    # sum_j V_j (x_j - x_i) (x) grad W(x_j - x_i) = -I, i.e. sum_j V_j (x_j - x_i) (x) grad_i W_ij = I
    rng = np.random.default_rng(frac)
    h = 0.37
    dx = h / frac
    r = lattice_around(h, dx, rng.uniform(0, dx, 3))  # x_j - x_i with x_i at the origin
    g = sph.kernel_gradient(r, h, kernel)
    m = dx**3 * np.einsum("ja,jb->ab", r, g)
    np.testing.assert_allclose(m, -np.eye(3), atol=2e-3)
    gi = sph.kernel_gradient(-r, h, kernel)  # grad_i W_ij = grad W(x_i - x_j)
    np.testing.assert_allclose(dx**3 * np.einsum("ja,jb->ab", r, gi), np.eye(3), atol=2e-3)
    # the zeroth moment of the gradient vanishes (odd integrand), to lattice error
    np.testing.assert_allclose(dx**3 * g.sum(0), 0.0, atol=1e-3 / h)


@pytest.mark.parametrize("kernel", KERNELS)
def test_kernel_matches_formula_and_gradient_matches_finite_differences(kernel):
    rng = np.random.default_rng(5)
    h = 0.8
    r = rng.uniform(0, 1.2 * h, 500)
    np.testing.assert_allclose(sph.kernel(r, h, kernel), ref.W[kernel](r, h), rtol=1e-12, atol=0)
    v = rng.normal(size=(200, 3))
    v *= rng.uniform(0.01, 1.1 * h, (200, 1)) / np.linalg.norm(v, axis=1, keepdims=True)
    g = sph.kernel_gradient(v, h, kernel)
    eps = 1e-6
    for a in range(3):
        d = np.zeros(3)
        d[a] = eps
        fd = (sph.kernel(np.linalg.norm(v + d, axis=1), h, kernel)
              - sph.kernel(np.linalg.norm(v - d, axis=1), h, kernel)) / (2 * eps)  # fmt: skip
        np.testing.assert_allclose(g[:, a], fd, rtol=1e-5, atol=1e-6 / h**4)
    assert np.all(sph.kernel_gradient(np.zeros((1, 3)), h, kernel) == 0.0)


@pytest.mark.parametrize("kernel", KERNELS)
def test_kernel_shape(kernel):
    h = 1.3
    # continuous at q = 1/2 (the cubic's knot), zero from q = 1 on, positive and decreasing inside
    w = sph.kernel(np.array([0.5 * h - 1e-12, 0.5 * h + 1e-12, h, 1.5 * h]), h, kernel)
    assert w[0] == pytest.approx(w[1], rel=1e-9)
    assert w[2] == 0.0 and w[3] == 0.0
    r = np.linspace(0, h * (1 - 1e-9), 1000)
    wr = sph.kernel(r, h, kernel)
    assert np.all(wr > 0) and np.all(np.diff(wr) <= 0)
    with pytest.raises(ValueError, match="kernel"):
        sph.kernel(r, h, "gauss")


def check_grid(points, queries, r, cell_size, max_cells=None):
    grid = sph.CellGrid.build(points, cell_size, max_cells)
    # counting sort: every point once, cells in order, stable within a cell
    assert np.array_equal(np.sort(grid.order), np.arange(points.shape[0]))
    off, idx = grid.query_radius(queries, r)
    expect = ref.radius(points, queries, r)
    for j in range(queries.shape[0]):
        np.testing.assert_array_equal(np.sort(idx[off[j] : off[j + 1]]), expect[j])
    ni, nd = grid.nearest(queries)
    ri, rd = ref.nearest(points, queries)
    np.testing.assert_array_equal(ni, ri)  # including ties: the lower index
    np.testing.assert_allclose(nd, rd, rtol=1e-12)
    if points.shape[0]:
        kd, _ = cKDTree(points).query(queries)
        np.testing.assert_allclose(nd, kd, rtol=1e-12)
        ball = cKDTree(points).query_ball_point(queries, r)
        for j in range(queries.shape[0]):
            assert sorted(idx[off[j] : off[j + 1]].tolist()) == sorted(ball[j])
    return grid


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_neighbour_search_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 400))
    lo = rng.uniform(-1, 1, 3)
    ext = rng.uniform(0.05, 1.0, 3)
    points = lo + rng.uniform(size=(n, 3)) * ext
    cell = rng.uniform(0.02, 0.4)
    # queries inside, on the edge of and well outside the points' box
    queries = lo + rng.uniform(-0.5, 1.5, (100, 3)) * ext
    r = cell * rng.uniform(0.2, 2.5)
    check_grid(points, queries, r, cell)


def test_points_and_queries_on_cell_boundaries():
    # A lattice whose points all lie on cell faces, edges and corners, queried at lattice
    # points, face centres and at exactly the radius: every tie and every boundary at once.
    c = 0.25
    g = np.arange(5) * c
    points = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    queries = np.concatenate(
        [points[::7], points[::11] + np.array([c / 2, 0, 0]), [[2 * c, 2 * c, 2 * c]]]
    )
    for r in (c, 2 * c, c / 2):
        check_grid(points, queries, r, c)
    # duplicate points: the nearest is the lower index
    dup = np.concatenate([points, points[::-1]])
    check_grid(dup, queries, c, c)


def test_empty_and_single_point():
    q = np.array([[0.0, 0.0, 0.0], [10.0, -3.0, 2.0]])
    grid = sph.CellGrid.build(np.zeros((0, 3)), 0.1)
    off, idx = grid.query_radius(q, 0.1)
    assert idx.size == 0 and np.all(off == 0)
    i, d = grid.nearest(q)
    assert np.all(i == -1) and np.all(np.isinf(d))
    one = np.array([[0.3, 0.2, 0.1]])
    check_grid(one, q, 0.5, 0.1)
    check_grid(one, one, 0.0, 0.1)  # the point itself at distance 0
    assert grid.query_radius(np.zeros((0, 3)), 1.0)[1].size == 0


def test_outliers_cap_the_cell_count():
    rng = np.random.default_rng(3)
    points = np.concatenate([rng.uniform(0, 1, (300, 3)), [[1e4, -1e4, 5e3]]])
    grid = check_grid(points, rng.uniform(-0.2, 1.2, (50, 3)), 0.05, 0.01, max_cells=5000)
    assert int(np.prod(grid.dims)) <= 5000
    assert grid.cell_size > 0.01
