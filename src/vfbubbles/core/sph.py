"""SPH smoothing kernels and a uniform-cell-grid neighbour search (numba).

Kernels have compact support of radius ``h`` (the ``ParticleFrame.smoothing_length``) and the 3D
normalisation ``int W(r, h) dV = 1``. With ``q = |r| / h``:

- cubic spline (Monaghan's M4 written on the support radius):
  ``W = 8 / (pi h^3) * (1 - 6 q^2 + 6 q^3)`` for ``q <= 1/2``, ``8 / (pi h^3) * 2 (1 - q)^3`` for
  ``1/2 < q <= 1``, 0 beyond;
- Wendland C2: ``W = 21 / (2 pi h^3) * (1 - q)^4 (1 + 4 q)`` for ``q <= 1``, 0 beyond.

The gradient is taken with respect to the kernel's argument ``r``: ``grad W(r) = W'(|r|) r / |r|``
(0 at ``r = 0``). In SPH notation ``grad_i W_ij = grad W(x_i - x_j)``, and the first moment on a
lattice of volumes ``V_j`` is ``sum_j V_j (x_j - x_i) (x) grad_i W_ij = I`` (equivalently
``sum_j V_j (x_j - x_i) (x) grad W(x_j - x_i) = -I``).

Neighbour search (``CellGrid``): points are bucketed into cubic cells by a stable counting sort, cell
``(ix, iy, iz)`` having the linear index ``(ix * ny + iy) * nz + iz``, so the cells of one z-row
are contiguous and a query walks a few contiguous runs of the sorted points. Radius queries find
every point with ``|p - q| <= r`` (any ``r``; ``r <= cell_size`` walks at most 3 x 3 rows);
nearest-point queries search rings of cells outwards with exact pruning, ties going to the lower
point index.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

CUBIC = 0  # kernel codes, as the numba functions take them
WENDLAND2 = 1

#: Kernel names accepted by the Python functions and ``LagrangianParams.kernel``.
KERNELS = {"cubic": CUBIC, "wendland2": WENDLAND2}


def kernel_code(kernel: str | int) -> int:
    """The numba code of a kernel given by name (``"cubic"``, ``"wendland2"``) or code."""
    if isinstance(kernel, str):
        try:
            return KERNELS[kernel]
        except KeyError:
            raise ValueError(f"kernel = {kernel!r}: expected one of {list(KERNELS)}") from None
    if int(kernel) not in KERNELS.values():
        raise ValueError(f"kernel = {kernel!r}: expected one of {list(KERNELS)}")
    return int(kernel)


@njit(cache=True, inline="always")
def kernel_sigma(kind, h):
    """Normalisation of ``W`` for support radius ``h`` (m): ``8 / (pi h^3)`` (cubic) or
    ``21 / (2 pi h^3)`` (Wendland C2), 1/m^3."""
    if kind == WENDLAND2:
        return 21.0 / (2.0 * math.pi * h * h * h)
    return 8.0 / (math.pi * h * h * h)


@njit(cache=True, inline="always")
def kernel_w_q(kind, q, sigma):
    """``W`` at ``q = r / h < 1`` given ``sigma = kernel_sigma(kind, h)``: the kernel with its
    constant hoisted out of a loop over many ``q`` at one ``h``, 1/m^3."""
    if kind == WENDLAND2:
        t = 1.0 - q
        t2 = t * t
        return sigma * t2 * t2 * (1.0 + 4.0 * q)
    if q <= 0.5:
        return sigma * (1.0 - 6.0 * q * q + 6.0 * q * q * q)
    t = 1.0 - q
    return sigma * 2.0 * t * t * t


@njit(cache=True, inline="always")
def kernel_w(kind, r, h):
    """``W(r, h)`` of kernel ``kind`` (``CUBIC`` or ``WENDLAND2``), support radius ``h``, 1/m^3."""
    q = r / h
    return 0.0 if q >= 1.0 else kernel_w_q(kind, q, kernel_sigma(kind, h))


@njit(cache=True, inline="always")
def kernel_dw(kind, r, h):
    """``dW/dr`` of kernel ``kind``, 1/m^4 (Wendland C2: ``-210 / (pi h^4) q (1 - q)^3``)."""
    q = r / h
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    if kind == WENDLAND2:
        return -210.0 / (math.pi * h * h * h * h) * q * t * t * t
    sigma = 8.0 / (math.pi * h * h * h * h)
    if q <= 0.5:
        return sigma * (18.0 * q * q - 12.0 * q)
    return -sigma * 6.0 * t * t


@njit(cache=True)
def kernel_values(kind, r, h, out):
    """``out[j] = W(r[j], h)`` for distances ``r`` (n,) m."""
    for j in range(r.shape[0]):
        out[j] = kernel_w(kind, r[j], h)


@njit(cache=True)
def kernel_gradients(kind, rvec, h, out):
    """``out[j] = grad W(rvec[j], h) = W'(|r|) r / |r|`` (0 at r = 0), rvec (n, 3) m, out 1/m^4."""
    for j in range(rvec.shape[0]):
        x, y, z = rvec[j, 0], rvec[j, 1], rvec[j, 2]
        r = math.sqrt(x * x + y * y + z * z)
        if r > 0.0:
            f = kernel_dw(kind, r, h) / r
            out[j, 0] = f * x
            out[j, 1] = f * y
            out[j, 2] = f * z
        else:
            out[j, 0] = 0.0
            out[j, 1] = 0.0
            out[j, 2] = 0.0


def kernel(r: np.ndarray, h: float, kernel: str | int = "cubic") -> np.ndarray:
    """``W(|r|, h)`` for distances (any shape) or for vectors (shape (..., 3) with ``vectors``).

    Args:
        r: Distances, any shape, m.
        h: Support radius, m.
        kernel: ``"cubic"`` or ``"wendland2"``.

    Returns:
        The kernel values, the shape of ``r``, 1/m^3.
    """
    r = np.asarray(r, dtype=np.float64)
    out = np.empty(r.size)
    kernel_values(kernel_code(kernel), np.ascontiguousarray(r).reshape(-1), float(h), out)
    return out.reshape(r.shape)


def kernel_gradient(rvec: np.ndarray, h: float, kernel: str | int = "cubic") -> np.ndarray:
    """``grad W(r, h)`` with respect to ``r`` for vectors ``rvec`` of shape (..., 3), 1/m^4."""
    rvec = np.asarray(rvec, dtype=np.float64)
    flat = np.ascontiguousarray(rvec).reshape(-1, 3)
    out = np.empty_like(flat)
    kernel_gradients(kernel_code(kernel), flat, float(h), out)
    return out.reshape(rvec.shape)


# ---------------------------------------------------------------------------------------------
# Uniform cell grid


@njit(cache=True, inline="always")
def cell_coord(p, o, inv):
    """Cell coordinate of a coordinate (unclamped; may be negative or beyond the grid)."""
    return math.floor((p - o) * inv)  # an int64 in numba, as in Python


@njit(cache=True, inline="always")
def axis_gap(p, lo, hi):
    """Distance from ``p`` to the interval ``[lo, hi]`` (0 inside)."""
    if p < lo:
        return lo - p
    if p > hi:
        return p - hi
    return 0.0


@njit(cache=True)
def bounds(points, lo, hi):
    """Bounding box of ``points`` (n >= 1, 3) into ``lo``, ``hi`` (3,); NumPy's axis-0 min/max
    on an (n, 3) array is several times slower."""
    for c in range(3):
        lo[c] = points[0, c]
        hi[c] = points[0, c]
    for i in range(points.shape[0]):
        for c in range(3):
            p = points[i, c]
            lo[c] = min(lo[c], p)
            hi[c] = max(hi[c], p)


@njit(cache=True, parallel=True)
def assign_cells(points, origin, inv_cell, dims, cell):
    """Linear cell index of each point, clamped into the grid (rounding at the upper bound)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    for i in prange(points.shape[0]):
        ix = min(max(cell_coord(points[i, 0], origin[0], inv_cell), 0), nx - 1)
        iy = min(max(cell_coord(points[i, 1], origin[1], inv_cell), 0), ny - 1)
        iz = min(max(cell_coord(points[i, 2], origin[2], inv_cell), 0), nz - 1)
        cell[i] = (ix * ny + iy) * nz + iz


@njit(cache=True)
def counting_sort(cell, n_cells, cell_start, order):
    """Stable counting sort of points by cell.

    Args:
        cell: Cell of each point, (n,) int64.
        n_cells: Number of cells.
        cell_start: Output: the points of cell ``c`` are ``order[cell_start[c]:cell_start[c+1]]``,
            (n_cells + 1,) int64.
        order: Output: point indices in cell order (within a cell in index order), (n,) int64.
    """
    cell_start[:] = 0
    n = cell.shape[0]
    for i in range(n):
        cell_start[cell[i] + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    pos = cell_start[:n_cells].copy()
    for i in range(n):
        c = cell[i]
        order[pos[c]] = i
        pos[c] += 1


@njit(cache=True, parallel=True)
def gather_rows(src, order, out):
    """``out[k] = src[order[k]]`` for (n, 3) arrays."""
    for k in prange(order.shape[0]):
        i = order[k]
        out[k, 0] = src[i, 0]
        out[k, 1] = src[i, 1]
        out[k, 2] = src[i, 2]


@njit(cache=True, inline="always")
def axis_range(q, r, o, inv, n):
    """Clamped cell range ``[lo, hi]`` along one axis covering ``[q - r, q + r]``."""
    lo = max(cell_coord(q - r, o, inv), 0)
    hi = min(cell_coord(q + r, o, inv), n - 1)
    return lo, hi


@njit(cache=True, inline="always")
def ring_bounds(q0, q1, q2, origin, inv, dims):
    """The rings of cells a nearest-point search walks: ``(cx, cy, cz, m0, m_max)``.

    ``(cx, cy, cz)`` is the query's (unclamped) cell; ring ``m`` is the cells at Chebyshev
    distance ``m`` from it. Rings nearer than ``m0`` hold no cell of the grid and none holds one
    beyond ``m_max``.
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    cx = cell_coord(q0, origin[0], inv)
    cy = cell_coord(q1, origin[1], inv)
    cz = cell_coord(q2, origin[2], inv)
    m0 = max(max(-cx, cx - (nx - 1)), max(max(-cy, cy - (ny - 1)), max(-cz, cz - (nz - 1))))
    m0 = max(m0, 0)
    m_max = max(max(abs(cx), abs(cx - (nx - 1))),
                max(max(abs(cy), abs(cy - (ny - 1))), max(abs(cz), abs(cz - (nz - 1)))))  # fmt: skip
    return cx, cy, cz, m0, m_max


@njit(cache=True, inline="always")
def ring_run(cz, m, nz, full, run):
    """The z-cells ``[za, zb]`` (empty where ``za > zb``) of run ``run`` of a z-row on ring ``m``
    around z-cell ``cz``: with ``full`` the whole row is on the ring (one run), else only its two
    end cells ``cz - m`` and ``cz + m`` are (runs 0 and 1)."""
    if full:
        return max(cz - m, 0), min(cz + m, nz - 1)
    za = cz - m if run == 0 else cz + m
    if za < 0 or za > nz - 1:
        return 1, 0
    return za, za


#: Relative slack of every pruning test: a point is assigned to its cell by rounded arithmetic,
#: so cells are pruned only when clearly out of reach (the distance test itself is exact).
SLACK = 1e-9


@njit(cache=True)
def _radius_one(q0, q1, q2, r, origin, cs, dims, cell_start, order, pts, out, count_only):
    """Points within ``r`` of one query: writes their indices to ``out`` unless ``count_only``."""
    inv = 1.0 / cs
    nx, ny, nz = dims[0], dims[1], dims[2]
    ox, oy, oz = origin[0], origin[1], origin[2]
    r2 = r * r
    rp = r * (1.0 + SLACK) + SLACK * cs  # pruning reach
    x0, x1 = axis_range(q0, rp, ox, inv, nx)
    y0, y1 = axis_range(q1, rp, oy, inv, ny)
    z0, z1 = axis_range(q2, rp, oz, inv, nz)
    m = 0
    if z0 > z1:
        return 0
    for ix in range(x0, x1 + 1):
        gx = axis_gap(q0, ox + ix * cs, ox + (ix + 1) * cs)
        for iy in range(y0, y1 + 1):
            gy = axis_gap(q1, oy + iy * cs, oy + (iy + 1) * cs)
            if gx * gx + gy * gy > rp * rp:
                continue  # the whole z-row is out of reach
            row = (ix * ny + iy) * nz
            for k in range(cell_start[row + z0], cell_start[row + z1 + 1]):
                dx = pts[k, 0] - q0
                dy = pts[k, 1] - q1
                dz = pts[k, 2] - q2
                if dx * dx + dy * dy + dz * dz <= r2:
                    if not count_only:
                        out[m] = order[k]
                    m += 1
    return m


@njit(cache=True, parallel=True)
def radius_count(queries, r, origin, cs, dims, cell_start, order, pts, counts):
    """Number of points within ``r`` of each query, (nq,) int64."""
    dummy = np.empty(0, np.int64)
    for j in prange(queries.shape[0]):
        counts[j] = _radius_one(queries[j, 0], queries[j, 1], queries[j, 2], r, origin, cs, dims,
                                cell_start, order, pts, dummy, True)  # fmt: skip


@njit(cache=True, parallel=True)
def radius_fill(queries, r, origin, cs, dims, cell_start, order, pts, offsets, indices):
    """Indices of the points within ``r`` of query ``j`` into ``indices[offsets[j]:offsets[j+1]]``.

    Within a query the points come in cell order (then point index).
    """
    for j in prange(queries.shape[0]):
        seg = indices[offsets[j] : offsets[j + 1]]
        _radius_one(queries[j, 0], queries[j, 1], queries[j, 2], r, origin, cs, dims, cell_start,
                    order, pts, seg, False)  # fmt: skip


@njit(cache=True)
def nearest_one(q0, q1, q2, origin, cs, dims, cell_start, order, pts):
    """Nearest point to one query: ``(index, squared distance)``; ``(-1, inf)`` with no points.

    Rings of cells at Chebyshev distance ``m`` from the query's (unclamped) cell are searched
    outwards. A point in ring ``m >= 1`` is at least ``(m - 1) cs`` away, so the search stops once
    the best distance is within that bound; rows and cells farther than the best are skipped.
    Ties go to the lower point index.
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    ox, oy, oz = origin[0], origin[1], origin[2]
    inv = 1.0 / cs
    best = np.inf
    bi = -1
    if cell_start[nx * ny * nz] == 0:
        return bi, best
    # Rings nearer than the grid hold no cell; the farthest ring holding one ends the search.
    cx, cy, cz, m0, m_max = ring_bounds(q0, q1, q2, origin, inv, dims)
    for m in range(m0, m_max + 1):
        if m >= 1 and bi >= 0:
            bound = (m - 1) * cs * (1.0 - SLACK)
            if best < bound * bound:  # strict: a tie farther out may have a lower index
                break
        for ix in range(max(cx - m, 0), min(cx + m, nx - 1) + 1):
            gx = axis_gap(q0, ox + ix * cs, ox + (ix + 1) * cs)
            ex = abs(ix - cx) == m
            for iy in range(max(cy - m, 0), min(cy + m, ny - 1) + 1):
                gy = axis_gap(q1, oy + iy * cs, oy + (iy + 1) * cs)
                g2 = (gx * gx + gy * gy) * (1.0 - SLACK)
                if g2 > best:
                    continue
                row = (ix * ny + iy) * nz
                full = ex or abs(iy - cy) == m  # the whole row is on the ring, or its two ends
                for run in range(1 if full else 2):
                    za, zb = ring_run(cz, m, nz, full, run)
                    for iz in range(za, zb + 1):
                        gz = axis_gap(q2, oz + iz * cs, oz + (iz + 1) * cs)
                        if g2 + gz * gz * (1.0 - SLACK) > best:
                            continue
                        for k in range(cell_start[row + iz], cell_start[row + iz + 1]):
                            dx = pts[k, 0] - q0
                            dy = pts[k, 1] - q1
                            dz = pts[k, 2] - q2
                            d2 = dx * dx + dy * dy + dz * dz
                            i = order[k]
                            if d2 < best or (d2 == best and i < bi):
                                best = d2
                                bi = i
    return bi, best


@njit(cache=True, parallel=True)
def nearest_many(queries, origin, cs, dims, cell_start, order, pts, index, dist2):
    """:func:`nearest_one` for each query."""
    for j in prange(queries.shape[0]):
        index[j], dist2[j] = nearest_one(
            queries[j, 0], queries[j, 1], queries[j, 2], origin, cs, dims, cell_start, order, pts
        )


def grid_layout(
    points: np.ndarray, cell_size: float, max_cells: int | None = None
) -> tuple[np.ndarray, float, np.ndarray]:
    """Origin, cell size and dimensions of a grid over the bounding box of ``points`` (n, 3).

    See :func:`layout_from_bounds`.
    """
    n = points.shape[0]
    lo, hi = np.zeros(3), np.zeros(3)
    if n:
        bounds(points, lo, hi)
    return layout_from_bounds(lo, hi, n, cell_size, max_cells)


def layout_from_bounds(
    lo: np.ndarray, hi: np.ndarray, n: int, cell_size: float, max_cells: int | None = None
) -> tuple[np.ndarray, float, np.ndarray]:
    """Origin, cell size and dimensions of a grid over the box ``[lo, hi]`` holding ``n`` points.

    The cell size is ``cell_size`` unless the box would need more than ``max_cells`` cells
    (default ``2 n + 4096``, so that scattered outliers cannot exhaust memory); it then grows
    just enough. Larger cells change no query result, only its cost.

    Returns:
        ``(origin, cell_size, dims)``: (3,) m, m, (3,) int64.
    """
    if not (cell_size > 0 and math.isfinite(cell_size)):
        raise ValueError(f"cell_size = {cell_size}: expected a length > 0")
    max_cells = 2 * n + 4096 if max_cells is None else int(max_cells)
    lo = np.asarray(lo, dtype=np.float64)
    ext = np.maximum(np.asarray(hi, dtype=np.float64) - lo, 0.0)
    if n == 0:
        return np.zeros(3), float(cell_size), np.ones(3, np.int64)
    cs = float(cell_size)
    while True:
        dims = np.floor(ext / cs).astype(np.int64) + 1
        total = float(np.prod(dims.astype(np.float64)))
        if total <= max_cells:
            return lo.copy(), cs, dims
        cs *= max(1.01, (total / max_cells) ** (1.0 / 3.0))


def bucket(points: np.ndarray, cell: np.ndarray, n_cells: int):
    """Points sorted by their cell (stable counting sort): ``(cell_start, order, sorted)``,
    the points of cell ``c`` being ``order[cell_start[c]:cell_start[c + 1]]`` and
    ``sorted[k] = points[order[k]]`` ((n_cells + 1,) int64, (n,) int64, (n, 3) m)."""
    cell_start = np.empty(n_cells + 1, np.int64)
    order = np.empty(points.shape[0], np.int64)
    counting_sort(cell, n_cells, cell_start, order)
    sorted_pts = np.empty_like(points)
    gather_rows(points, order, sorted_pts)
    return cell_start, order, sorted_pts


@dataclass
class CellGrid:
    """Points bucketed in a uniform grid of cubic cells (see the module docstring).

    Attributes:
        origin: Lower corner of cell (0, 0, 0), (3,) float64, m (the points' lower bound).
        cell_size: Cell edge, m.
        dims: Cells along x, y, z, (3,) int64.
        cell_start: Points of cell ``c`` are ``order[cell_start[c]:cell_start[c + 1]]``,
            (n_cells + 1,) int64.
        order: Point indices in cell order, (n,) int64.
        points: The points in cell order (``points[k]`` is input point ``order[k]``), (n, 3) m.
    """

    origin: np.ndarray
    cell_size: float
    dims: np.ndarray
    cell_start: np.ndarray
    order: np.ndarray
    points: np.ndarray

    @classmethod
    def build(cls, points: np.ndarray, cell_size: float, max_cells: int | None = None) -> CellGrid:
        """Bucket ``points`` ((n, 3) m) in cells of edge ``cell_size`` (see :func:`grid_layout`)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        origin, cs, dims = grid_layout(points, cell_size, max_cells)
        cell = np.empty(points.shape[0], np.int64)
        assign_cells(points, origin, 1.0 / cs, dims, cell)
        return cls(origin, cs, dims, *bucket(points, cell, int(np.prod(dims))))

    @property
    def n_points(self) -> int:
        """Number of points."""
        return int(self.order.shape[0])

    def query_radius(self, queries: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
        """Every point within ``r`` (``|p - q| <= r``) of each query.

        Args:
            queries: (nq, 3) m.
            r: Radius, m (any; beyond ``cell_size`` more cells are walked).

        Returns:
            ``(offsets, indices)``: the points near query ``j`` are
            ``indices[offsets[j]:offsets[j + 1]]`` (indices into the input points).
        """
        q = np.ascontiguousarray(queries, dtype=np.float64).reshape(-1, 3)
        counts = np.empty(q.shape[0], np.int64)
        args = (self.origin, self.cell_size, self.dims, self.cell_start, self.order, self.points)
        radius_count(q, float(r), *args, counts)
        offsets = np.zeros(q.shape[0] + 1, np.int64)
        np.cumsum(counts, out=offsets[1:])
        indices = np.empty(int(offsets[-1]), np.int64)
        radius_fill(q, float(r), *args, offsets, indices)
        return offsets, indices

    def nearest(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nearest point to each query.

        Returns:
            ``(index, distance)``: (nq,) int64 (-1 when there are no points; ties to the lower
            index) and (nq,) float64 m (inf when there are no points).
        """
        q = np.ascontiguousarray(queries, dtype=np.float64).reshape(-1, 3)
        index = np.empty(q.shape[0], np.int64)
        d2 = np.empty(q.shape[0])
        nearest_many(q, self.origin, self.cell_size, self.dims, self.cell_start, self.order,
                     self.points, index, d2)  # fmt: skip
        return index, np.sqrt(d2)
