"""Meshes of other simulators onto our uniform grid: exact mapping or conservative resampling.

A mesh is read as axis-aligned box cells (hexahedra whose 8 corners are the corners of their
bounding box, as blockMesh, snappyHexMesh's base mesh and most structured exports write them).

- A mesh whose cells are all the same box on one lattice maps onto a ``UniformGrid`` exactly: each
  source cell goes to the grid cell whose centre is its centre (checked, never assumed from the
  file order).
- Any other box mesh (graded blocks, cut-out obstacles) is resampled onto a uniform grid by exact
  box overlap: a target cell t gets the gas volume ``G_t = sum_i |t ∩ i| alpha_i`` and
  ``alpha_t = G_t / V_t``, so the total gas volume is conserved exactly (to rounding). Velocities
  and mass fractions are overlap-weighted (``c_t`` as gas mass over mixture mass). Target cells no
  source cell overlaps are solid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from vfbubbles.core.failures import check_cells
from vfbubbles.core.frames import FrameError, UniformGrid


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


def box_mesh_from_polymesh(
    points: np.ndarray,
    faces: list[np.ndarray],
    owner: np.ndarray,
    neighbour: np.ndarray,
    where: str,
) -> BoxMesh:
    """Box cells from an OpenFOAM polyMesh (points, faces, owner, neighbour).

    Raises:
        FrameError: when a cell is not an axis-aligned box (it cannot be mapped or resampled yet).
    """
    points = np.asarray(points, dtype=np.float64)
    owner = np.asarray(owner, dtype=np.int64)
    neighbour = np.asarray(neighbour, dtype=np.int64)
    n_cells = int(max(owner.max(initial=-1), neighbour.max(initial=-1))) + 1
    sizes = np.fromiter((len(f) for f in faces), dtype=np.int64, count=len(faces))
    flat = (
        np.concatenate([np.asarray(f, dtype=np.int64) for f in faces])
        if faces
        else np.zeros(0, np.int64)
    )
    face_of = np.repeat(np.arange(len(faces)), sizes)
    cell_of = np.concatenate([owner[face_of], neighbour[face_of[face_of < neighbour.size]]])
    pt = np.concatenate([flat, flat[face_of < neighbour.size]])
    pairs = np.unique(cell_of * points.shape[0] + pt)
    cell = pairs // points.shape[0]
    pid = pairs % points.shape[0]
    counts = np.bincount(cell, minlength=n_cells)
    lo = np.full((n_cells, 3), np.inf)
    hi = np.full((n_cells, 3), -np.inf)
    np.minimum.at(lo, cell, points[pid])
    np.maximum.at(hi, cell, points[pid])
    size = hi - lo
    tol = 1e-6 * size[cell]
    p = points[pid]
    corner = (np.abs(p - lo[cell]) <= tol) | (np.abs(p - hi[cell]) <= tol)
    bad = (counts != 8) | (
        np.bincount(cell, weights=(~corner.all(axis=1)).astype(float), minlength=n_cells) > 0
    )
    if bad.any():
        first = int(np.argmax(bad))
        raise FrameError(
            f"{where}: {int(bad.sum())} of {n_cells} cells are not axis-aligned boxes (first: cell "
            f"{first} with {int(counts[first])} points); only box (hex) meshes can be read yet"
        )
    return BoxMesh(lo, hi)


def uniform_mapping(mesh: BoxMesh, rtol: float = 1e-6) -> tuple[UniformGrid, np.ndarray] | None:
    """The uniform grid a mesh is, and for each grid cell (C order) its source cell; else None."""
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


def resample_grid(mesh: BoxMesh, cell_size: float | np.ndarray | None = None) -> UniformGrid:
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


def overlap_matrix(mesh: BoxMesh, grid: UniformGrid) -> sp.csr_matrix:
    """Overlap volumes ``|t ∩ i|``, shape (grid cells, source cells), m^3."""
    per_axis = [
        _axis_overlaps(
            mesh.cell_lo[:, a], mesh.cell_hi[:, a], grid.origin[a], grid.cell_size[a], grid.shape[a]
        )
        for a in range(3)
    ]
    # combine the 1D overlaps of each source cell: a small outer product per cell, vectorised by
    # grouping on the source index (each axis list is sorted by source)
    starts = [np.searchsorted(s, np.arange(mesh.n_cells + 1)) for s, _, _ in per_axis]
    n = [np.diff(st) for st in starts]
    total = n[0] * n[1] * n[2]
    src = np.repeat(np.arange(mesh.n_cells), total)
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
    cols = src
    return sp.csr_matrix((vol, (rows, cols)), shape=(grid.n_cells, mesh.n_cells))


class Resampler:
    """Conservative resampling of cell fields of a box mesh onto a uniform grid (see module doc)."""

    def __init__(self, mesh: BoxMesh, grid: UniformGrid):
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
