"""A cell grid whose cells are split into thin slabs along z, for the DFSPH neighbour pass.

The cells are those of ``vfbubbles.core.sph.CellGrid`` (cubes of edge ``cell_size`` over the points'
bounding box, rows of cells along z contiguous), each cut into ``sub`` slabs of height
``cell_size / sub`` along z, bucketed by the same stable counting sort. The points of one
(x, y) column are then sorted by slab, so a query of radius ``r`` visits, in each of the 3 x 3
columns around it, only the slabs within ``sqrt(r^2 - gx^2 - gy^2)`` of it in z (``gx``, ``gy``
the gaps from the query to the column): about 12 h^3 of candidate volume instead of the 27 h^3
of whole cells, for the sphere's 4.2 h^3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit, prange
from scipy import ndimage

from vfbubbles.core import sph

#: Slabs per cell along z.
SUB = 8


class SlabGrid(NamedTuple):
    """A ``rowgrid.RowGrid`` as the kernels walk it (``RowGrid.slabs``)."""

    origin: np.ndarray  #: Lower corner of cell (0, 0, 0), (3,) float64, m.
    cs: float  #: Cell edge in x and y, m.
    slab: float  #: Slab thickness along z, m.
    dims: np.ndarray  #: Cells along x, y and slabs along z, (3,) int64.
    cell_start: np.ndarray  #: Slab ``c`` holds sorted points ``cell_start[c]:cell_start[c+1]``,
    #: (nx ny nzs + 1,) int64.
    order: np.ndarray  #: Point of each sorted row, (n,) int64.
    points: np.ndarray  #: The points in sorted order, (n, 3) float64, m.


@njit(cache=True, parallel=True)
def assign_slabs(points, origin, inv_cell, inv_slab, dims, nzs, cell):
    """Linear slab index ``(ix * ny + iy) * nzs + izs`` of each point, clamped into the grid."""
    nx, ny = dims[0], dims[1]
    for i in prange(points.shape[0]):
        ix = min(max(sph.cell_coord(points[i, 0], origin[0], inv_cell), 0), nx - 1)
        iy = min(max(sph.cell_coord(points[i, 1], origin[1], inv_cell), 0), ny - 1)
        iz = min(max(sph.cell_coord(points[i, 2], origin[2], inv_slab), 0), nzs - 1)
        cell[i] = (ix * ny + iy) * nzs + iz


@njit(cache=True, inline="always")
def column_range(q2, rem, oz, inv_slab, nzs):
    """Slab range ``[lo, hi]`` of a column within ``sqrt(rem)`` of ``q2`` in z (``lo > hi``:
    none)."""
    if rem < 0.0:
        return 1, 0
    reach = math.sqrt(rem) * (1.0 + sph.SLACK)
    lo = max(sph.cell_coord(q2 - reach, oz, inv_slab), 0)
    hi = min(sph.cell_coord(q2 + reach, oz, inv_slab), nzs - 1)
    return lo, hi


@njit(cache=True, inline="always")
def walk_bounds(q0, q1, r, origin, cs, dims):
    """Pruning reach and the ``[x0, x1] x [y0, y1]`` columns a query of radius ``r`` walks:
    ``(rp, x0, x1, y0, y1)``."""
    rp = r * (1.0 + sph.SLACK) + sph.SLACK * cs
    inv_c = 1.0 / cs
    x0, x1 = sph.axis_range(q0, rp, origin[0], inv_c, dims[0])
    y0, y1 = sph.axis_range(q1, rp, origin[1], inv_c, dims[1])
    return rp, x0, x1, y0, y1


@njit(cache=True, inline="always")
def column_span(q0, q1, q2, rp, ix, iy, origin, cs, slab, dims, cell_start):
    """The sorted points ``[k0, k1)`` of column ``(ix, iy)`` in the slabs within reach ``rp`` of
    the query (``k0 >= k1``: none)."""
    gx = sph.axis_gap(q0, origin[0] + ix * cs, origin[0] + (ix + 1) * cs)
    gy = sph.axis_gap(q1, origin[1] + iy * cs, origin[1] + (iy + 1) * cs)
    lo, hi = column_range(q2, rp * rp - gx * gx - gy * gy, origin[2], 1.0 / slab, dims[2])
    if lo > hi:
        return 0, 0
    row = (ix * dims[1] + iy) * dims[2]
    return cell_start[row + lo], cell_start[row + hi + 1]


@dataclass
class RowGrid(sph.CellGrid):
    """Points bucketed by slab (see the module docstring): a ``core.sph.CellGrid`` whose cells
    are cut into ``sub`` slabs along z, so its ``dims[2]`` and ``cell_start`` count slabs.

    Attributes (besides ``CellGrid``'s, ``origin`` to ``points``, slab for cell):
        sub: Slabs per cell (``cell_size`` stays the cell edge in x and y; slabs are
            ``cell_size / sub`` thick).

    The DFSPH kernels walk it (``walk_bounds``, ``column_span``); ``CellGrid``'s cube queries
    do not apply to slabs.
    """

    sub: int = SUB

    def query_radius(self, queries: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
        """Not for slabs: walk it with ``column_span`` (``dfsph_kernels``)."""
        raise NotImplementedError("a RowGrid is walked by slab (dfsph_kernels), not by cube")

    def nearest(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Not for slabs (see :meth:`query_radius`)."""
        raise NotImplementedError("a RowGrid is walked by slab (dfsph_kernels), not by cube")

    @classmethod
    def build(cls, points: np.ndarray, cell_size: float, sub: int = SUB) -> RowGrid:
        """Bucket ``points`` ((n, 3) m) in slabs of cells of edge ``cell_size`` (at least)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        origin, cs, cdims = sph.grid_layout(points, cell_size)
        dims = np.array([cdims[0], cdims[1], cdims[2] * sub], dtype=np.int64)
        cell = np.empty(points.shape[0], np.int64)
        assign_slabs(points, origin, 1.0 / cs, sub / cs, dims, dims[2], cell)
        return cls(origin, cs, dims, *sph.bucket(points, cell, int(np.prod(dims))), int(sub))

    def reach_mask(self) -> np.ndarray:
        """Cells (edge ``cell_size``; (nx, ny, nz) uint8) holding a point or next to one: a
        query of radius at most ``cell_size`` from any other cell finds nothing."""
        nx, ny, nzc = int(self.dims[0]), int(self.dims[1]), int(self.dims[2]) // self.sub
        counts = np.diff(self.cell_start).reshape(nx, ny, nzc, self.sub).sum(axis=3)
        return ndimage.binary_dilation(counts > 0, np.ones((3, 3, 3), bool)).astype(np.uint8)

    @property
    def slab(self) -> float:
        """Slab thickness along z, m."""
        return self.cell_size / self.sub

    def slabs(self) -> SlabGrid:
        """The grid as the DFSPH kernels walk it (its arrays, not copies)."""
        return SlabGrid(
            self.origin, self.cell_size, self.slab, self.dims, self.cell_start, self.order,
            self.points,
        )  # fmt: skip
