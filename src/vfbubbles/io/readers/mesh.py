"""Meshes of other simulators onto our uniform grid: exact mapping or conservative resampling.

A mesh is a set of cells: axis-aligned boxes (``BoxMesh``: blockMesh, structured exports, the
split hexes of snappyHexMesh and refineMesh) or, where some cells are not boxes, a ``PolyhedralMesh``
(polyDualMesh, cfMesh, snapped cells; :mod:`vfbubbles.io.readers.polyhedra`). Both give per-cell
bounding boxes (``cell_lo``, ``cell_hi``), ``centres``, ``volumes`` and ``n_cells``.

- A mesh whose cells are all the same box on one lattice maps onto a ``UniformGrid`` exactly: each
  source cell goes to the grid cell whose centre is its centre (checked, never assumed from the
  file order).
- Any other mesh (graded blocks, cut-out obstacles, refinement, polyhedra) is resampled onto a
  uniform grid by exact overlap volumes ``|t ∩ i|`` (box/box products for boxes, clipping of the
  polyhedron for the others; ``docs/mesh_resampling.md``): a target cell t gets the gas volume
  ``G_t = sum_i |t ∩ i| alpha_i`` and ``alpha_t = G_t / V_t``, so the total gas volume is
  conserved exactly (to rounding). Velocities and mass fractions are overlap-weighted (``c_t`` as
  gas mass over mixture mass). Target cells no source cell overlaps are solid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from vfbubbles.core.failures import check_cells
from vfbubbles.core.frames import UniformGrid
from vfbubbles.io.readers.polyhedra import PolyhedralMesh, polyhedral_mesh, polyhedral_overlaps


@dataclass
class BoxMesh:
    """Cells as axis-aligned boxes.

    Attributes:
        cell_lo: Lower corner of each cell, (n, 3) float64, m.
        cell_hi: Upper corner of each cell, (n, 3) float64, m.
    """

    cell_lo: np.ndarray
    cell_hi: np.ndarray

    @property
    def n_cells(self) -> int:
        return int(self.cell_lo.shape[0])

    @property
    def centres(self) -> np.ndarray:
        """(n, 3) m."""
        return 0.5 * (self.cell_lo + self.cell_hi)

    @property
    def volumes(self) -> np.ndarray:
        """(n,) m^3."""
        return np.prod(self.cell_hi - self.cell_lo, axis=1)


#: What the resampling reads: every cell a box, or some cells polyhedra.
Mesh = BoxMesh | PolyhedralMesh


def mesh_from_polymesh(
    points: np.ndarray,
    faces: list[np.ndarray] | np.ndarray,
    owner: np.ndarray,
    neighbour: np.ndarray,
    where: str,
) -> Mesh:
    """The cells of an OpenFOAM polyMesh: a ``BoxMesh`` when every cell is a box, else a
    ``PolyhedralMesh`` (see :func:`vfbubbles.io.readers.polyhedra.polyhedral_mesh` for the arguments).

    A cell is a box by geometry (its points on its bounding box's faces, its volume the box's),
    so split hexes with hanging nodes are boxes.

    Raises:
        FrameError: a mesh whose indices are out of range or whose polyhedral cells are not
            closed or have a volume <= 0 (one line naming ``where`` and the cell).
    """
    mesh = polyhedral_mesh(points, faces, owner, neighbour, where)
    if mesh.is_box.all():
        return BoxMesh(mesh.cell_lo, mesh.cell_hi)
    return mesh


#: The name the readers have called it by (it no longer refuses polyhedra).
box_mesh_from_polymesh = mesh_from_polymesh


def uniform_mapping(mesh: Mesh, rtol: float = 1e-6) -> tuple[UniformGrid, np.ndarray] | None:
    """The uniform grid a mesh is, and for each grid cell (C order) its source cell; else None
    (also for a mesh with a cell that is not a box)."""
    if isinstance(mesh, PolyhedralMesh) and not mesh.is_box.all():
        return None
    size = mesh.cell_hi - mesh.cell_lo
    d = size.mean(axis=0)
    if not np.all(np.abs(size - d) <= rtol * d):
        return None
    origin = mesh.cell_lo.min(axis=0)
    f = (mesh.centres - origin) / d - 0.5
    ijk = np.rint(f).astype(np.int64)
    if np.abs(f - ijk).max() > 1e-4:
        return None
    shape = tuple(int(s) for s in ijk.max(axis=0) + 1)
    if int(np.prod(shape)) != mesh.n_cells:
        return None  # holes in the lattice: resample instead
    lin = np.ravel_multi_index(tuple(ijk.T), shape)
    perm = np.full(mesh.n_cells, -1, dtype=np.int64)
    perm[lin] = np.arange(mesh.n_cells)
    if np.any(perm < 0):
        return None
    return UniformGrid(origin, d, shape), perm


def resample_grid(mesh: Mesh, cell_size: float | np.ndarray | None = None) -> UniformGrid:
    """The uniform grid over a mesh's bounding box, cells at most ``cell_size`` (default: the
    smallest source cell along each axis), stretched slightly so a whole number of cells fits.

    Raises:
        ValueError: a cell size that is not > 0.
        core.failures.SizeError: the grid would have more cells than ``core.failures.MAX_CELLS``
            or than the memory available holds (checked before anything is allocated).
    """
    lo = mesh.cell_lo.min(axis=0)
    hi = mesh.cell_hi.max(axis=0)
    want = (
        (mesh.cell_hi - mesh.cell_lo).min(axis=0)
        if cell_size is None
        else np.broadcast_to(np.asarray(cell_size, dtype=np.float64), (3,))
    )
    if not np.all(want > 0):  # NaN too
        raise ValueError(f"cell size {want.tolist()}: expected > 0 m")
    # the count is checked as floats first: a tiny cell size overflows any integer type
    counts = np.maximum(1.0, np.ceil((hi - lo) / want * (1 - 1e-9)))
    asked = f"cell_size {_sizes(want)} m" if cell_size is not None else "the smallest source cell"
    check_cells(float(np.prod(counts)), asked)
    shape = counts.astype(np.int64)
    return UniformGrid(lo, (hi - lo) / shape, tuple(int(s) for s in shape))


def _sizes(want: np.ndarray) -> str:
    """A cell size for a message: ``1e-05``, or ``[0.1, 0.1, 0.2]`` where the axes differ."""
    if np.all(want == want[0]):
        return f"{want[0]:g}"
    return "[" + ", ".join(f"{w:g}" for w in want) + "]"


def _axis_overlaps(lo, hi, g0, dx, n):
    """Per source interval [lo, hi): (source, target index, overlap length) along one axis."""
    first = np.clip(np.floor((lo - g0) / dx).astype(np.int64), 0, n - 1)
    last = np.clip(np.ceil((hi - g0) / dx).astype(np.int64) - 1, 0, n - 1)
    span = last - first + 1
    src = np.repeat(np.arange(lo.size), span)
    tgt = np.repeat(first, span) + (np.arange(span.sum()) - np.repeat(np.cumsum(span) - span, span))
    t_lo = g0 + tgt * dx
    length = np.minimum(hi[src], t_lo + dx) - np.maximum(lo[src], t_lo)
    keep = length > 0
    return src[keep], tgt[keep], length[keep]


def _box_overlaps(
    lo: np.ndarray, hi: np.ndarray, grid: UniformGrid
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Overlaps of boxes ``[lo, hi]`` (m, (n, 3)) with the grid: (grid cell, box, volume m^3)."""
    n_cells = lo.shape[0]
    per_axis = [
        _axis_overlaps(lo[:, a], hi[:, a], grid.origin[a], grid.cell_size[a], grid.shape[a])
        for a in range(3)
    ]
    # combine the 1D overlaps of each source cell: a small outer product per cell, vectorised by
    # grouping on the source index (each axis list is sorted by source)
    starts = [np.searchsorted(s, np.arange(n_cells + 1)) for s, _, _ in per_axis]
    n = [np.diff(st) for st in starts]
    total = n[0] * n[1] * n[2]
    src = np.repeat(np.arange(n_cells), total)
    local = np.arange(total.sum()) - np.repeat(np.cumsum(total) - total, total)
    nyz = (n[1] * n[2])[src]
    ia = local // nyz
    ib = (local // n[2][src]) % n[1][src]
    ic = local % n[2][src]
    ix = starts[0][src] + ia
    iy = starts[1][src] + ib
    iz = starts[2][src] + ic
    tx, ty, tz = per_axis[0][1][ix], per_axis[1][1][iy], per_axis[2][1][iz]
    vol = per_axis[0][2][ix] * per_axis[1][2][iy] * per_axis[2][2][iz]
    rows = (tx * grid.shape[1] + ty) * grid.shape[2] + tz
    return rows, src, vol


def overlap_matrix(mesh: Mesh, grid: UniformGrid) -> sp.csr_matrix:
    """Overlap volumes ``|t ∩ i|``, shape (grid cells, source cells), m^3.

    Exact (to rounding) for box cells and, by clipping, for polyhedral cells; each source cell's
    column sums to its volume where it lies within the grid.
    """
    if not isinstance(mesh, PolyhedralMesh):
        rows, cols, vol = _box_overlaps(mesh.cell_lo, mesh.cell_hi, grid)
        return sp.csr_matrix((vol, (rows, cols)), shape=(grid.n_cells, mesh.n_cells))
    boxes = np.flatnonzero(mesh.is_box)
    rows_b, cols_b, vol_b = _box_overlaps(mesh.cell_lo[boxes], mesh.cell_hi[boxes], grid)
    rows_p, cols_p, vol_p = polyhedral_overlaps(mesh, grid, np.flatnonzero(~mesh.is_box))
    rows = np.concatenate([rows_b, rows_p])
    cols = np.concatenate([boxes[cols_b], cols_p])
    vol = np.concatenate([vol_b, vol_p])
    return sp.csr_matrix((vol, (rows, cols)), shape=(grid.n_cells, mesh.n_cells))


class Resampler:
    """Conservative resampling of cell fields of a mesh onto a uniform grid (see module doc)."""

    def __init__(self, mesh: Mesh, grid: UniformGrid):
        self.grid = grid
        self.w = overlap_matrix(mesh, grid)
        self.covered = np.asarray(self.w.sum(axis=1)).ravel()
        self.solid = (self.covered <= 1e-12 * grid.cell_volume).reshape(grid.shape)
        self._inv_cov = np.where(
            self.covered > 0, 1.0 / np.where(self.covered > 0, self.covered, 1), 0
        )

    def volume_fraction(self, alpha: np.ndarray) -> np.ndarray:
        """``alpha_t = sum_i |t ∩ i| alpha_i / V_t``: conserves ``sum alpha V``. (nx, ny, nz)."""
        return (self.w @ alpha / self.grid.cell_volume).reshape(self.grid.shape)

    def mean(self, values: np.ndarray) -> np.ndarray:
        """Overlap-weighted mean over the covered part of each cell; (nx, ny, nz, ...)."""
        out = (self.w @ values) * (self._inv_cov if values.ndim == 1 else self._inv_cov[:, None])
        return out.reshape(*self.grid.shape, *values.shape[1:])

    def ratio(self, num: np.ndarray, den: np.ndarray) -> np.ndarray:
        """``sum |t ∩ i| num_i / sum |t ∩ i| den_i`` (e.g. gas mass over mixture mass)."""
        n = self.w @ num
        d = self.w @ den
        return np.where(d > 0, n / np.where(d > 0, d, 1), 0.0).reshape(self.grid.shape)
