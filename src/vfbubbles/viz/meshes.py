"""Meshes the renderer draws, made as pyvista ``PolyData``: triangle meshes and obstacle walls."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vfbubbles.core.frames import UniformGrid

if TYPE_CHECKING:
    import pyvista as pv


def obstacle_mesh(grid: UniformGrid, solid: np.ndarray) -> pv.PolyData:
    """The boundary of the solid cells of ``grid``: one quad per face between a solid cell and a
    fluid cell or the outside, wound so that its normal points out of the solid.

    Args:
        grid: The grid.
        solid: Bool per cell, ``grid.shape``.

    Returns:
        The surface (no points when there is no solid cell).

    Raises:
        ValueError: ``solid`` does not have the grid's shape.
    """
    import pyvista as pv

    solid = np.asarray(solid, dtype=bool)
    if solid.shape != grid.shape:
        raise ValueError(
            f"obstacles: solid has shape {solid.shape}, expected the grid's {grid.shape}"
        )
    if not solid.any():
        return pv.PolyData()
    n = np.asarray(grid.shape)
    quads = []
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        pad = [(0, 0)] * 3
        pad[a] = (1, 1)
        s = np.pad(solid, pad)
        lower = np.take(s, np.arange(n[a] + 1), axis=a)  # the cell below each plane of faces
        upper = np.take(s, np.arange(1, n[a] + 2), axis=a)
        for out_up, mask in ((True, lower & ~upper), (False, upper & ~lower)):
            base = np.argwhere(mask)  # point index of the face's low corner
            if base.size == 0:
                continue
            eb, ec = np.eye(3, dtype=np.int64)[b], np.eye(3, dtype=np.int64)[c]
            corners = [base, base + eb, base + eb + ec, base + ec]  # counter-clockwise around +a
            quads.append(np.stack(corners if out_up else corners[::-1], axis=1))
    q = np.concatenate(quads)  # (k, 4, 3) point indices
    flat = np.ravel_multi_index(q.reshape(-1, 3).T, tuple(n + 1))
    ids, inverse = np.unique(flat, return_inverse=True)
    points = grid.origin + np.column_stack(np.unravel_index(ids, tuple(n + 1))) * grid.cell_size
    cells = np.empty((q.shape[0], 5), dtype=np.int64)
    cells[:, 0] = 4
    cells[:, 1:] = inverse.reshape(-1, 4)
    return pv.PolyData(points.astype(np.float64), faces=cells.ravel())


def polydata(v: np.ndarray, f: np.ndarray) -> pv.PolyData:
    """A pyvista triangle mesh of vertices ``v`` ``(m, 3)`` float, m, and faces ``f`` ``(k, 3)`` int
    (vertex indices)."""
    import pyvista as pv

    cells = np.empty((f.shape[0], 4), dtype=np.int64)
    cells[:, 0] = 3
    cells[:, 1:] = f
    return pv.PolyData(np.asarray(v, dtype=np.float64), faces=cells.ravel())
