"""The neighbour cache of the SPH solver: CSR lists of fluid and wall neighbours.

The density, pressure, mixture, drift and escape kernels (``kernels``) walk CSR lists: the
neighbours of fluid particle ``i`` are ``nbr[offsets[i]:offsets[i + 1]]`` (itself included) and
its wall neighbours ``bnbr[boffsets[i]:boffsets[i + 1]]``. WCSPH keeps them as Verlet lists of
radius ``h (1 + SKIN)``, rebuilt when a particle has moved half the skin
(:meth:`NeighbourCache.update_verlet`); DFSPH makes them from its pair rows when a step needs
them (``dfsph.DfsphPressure.lists``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vfbubbles.core import sph
from vfbubbles.solvers.sph import kernels as K
from vfbubbles.solvers.sph.model import SKIN, SphModel
from vfbubbles.solvers.sph.state import ParticleState


def query(grid: sph.CellGrid, q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """CSR lists ``(offsets, nbr)`` of the points of ``grid`` within ``r`` (m) of each query
    point ``q`` ((n, 3) m)."""
    return K.build_neighbours(q, float(r), grid.origin, grid.cell_size, grid.dims,
                              grid.cell_start, grid.order, grid.points)  # fmt: skip


class NeighbourCache:
    """The CSR neighbour lists of the current particles.

    Attributes:
        offsets: Fluid rows, (n + 1,) int64.  nbr: Fluid neighbours (self included), int64.
        boffsets: Wall rows, (n + 1,) int64.  bnbr: Wall neighbours, int64.
        valid: Whether the lists (WCSPH) or the pair rows (DFSPH) are those of the current
            particles; cleared where particles are added or removed, and at frame boundaries.
        x_ref: Positions when the Verlet lists were built, (n, 3) m.
    """

    def __init__(self, model: SphModel) -> None:
        self.model = model
        self.valid = False
        self.offsets = self.nbr = self.boffsets = self.bnbr = self.x_ref = None

    def query_boundary(self, x: np.ndarray, r: float) -> None:
        """Wall lists ``boffsets, bnbr`` of the positions ``x`` ((n, 3) m), radius ``r`` m."""
        n = x.shape[0]
        grid = self.model.boundary_grid
        if grid is not None and n:
            self.boffsets, self.bnbr = query(grid, x, r)
        else:
            self.boffsets, self.bnbr = np.zeros(n + 1, np.int64), np.zeros(0, np.int64)

    def update_verlet(self, s: ParticleState, reorder: Callable[[np.ndarray], None]) -> None:
        """Rebuild the Verlet lists when a particle has moved half the skin (or they are not
        valid); the particles are then re-ordered by cell (``reorder(order)``) first, so
        neighbours are near in memory."""
        h = self.model.h
        if self.valid:
            d2 = K.max_displacement2(s.x, self.x_ref)
            if 4.0 * d2 < (SKIN * h) ** 2:
                return
        r = h * (1.0 + SKIN)
        n = s.count
        if n:
            grid = sph.CellGrid.build(s.x, r)
            reorder(grid.order)
            grid.order = np.arange(n, dtype=np.int64)
            grid.points = s.x
            self.offsets, self.nbr = query(grid, s.x, r)
        else:
            self.offsets, self.nbr = np.zeros(1, np.int64), np.zeros(0, np.int64)
        self.query_boundary(s.x, r)
        self.x_ref = s.x.copy()
        self.valid = True
