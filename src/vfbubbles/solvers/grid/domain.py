"""The solver's geometry: solid cells and the kind and prescribed values of every face.

Built once from ``GridSolverParams``. A cell is solid when its centre lies inside an obstacle
box. A domain face region belongs to an inlet or an outlet when its face centre's two tangential
coordinates lie inside the inlet's (outlet's) box, or always when that has no box; later entries
win. Faces beside a solid cell are walls whatever else they are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfbubbles.core.frames import FACES, UniformGrid
from vfbubbles.solvers.grid import kernels as k
from vfbubbles.solvers.grid.params import Box, GridSolverParams


@dataclass
class Domain:
    """Geometry arrays (struct-of-arrays; ``a`` is the face axis, shapes as in ``kernels``).

    Attributes:
        h: Cell edge lengths, (3,) float64, m.
        shape: Cells (nx, ny, nz).
        cell_solid: Solid flag, (nx, ny, nz) bool.
        face_kind: Per axis, face kinds, int8 (``kernels.FACE_*``).
        face_fixed: Per axis, prescribed normal mixture velocity of fixed faces along +axis, m/s.
        face_gas: Per axis, prescribed gas volume flux of fixed faces along +axis, m/s.
        face_back: Per axis, backflow gas fraction of open faces (-1: zero gradient).
        open_faces: Domain faces (``x-`` ...) that hold at least one outlet face.
    """

    h: np.ndarray
    shape: tuple[int, int, int]
    cell_solid: np.ndarray
    face_kind: list[np.ndarray]
    face_fixed: list[np.ndarray]
    face_gas: list[np.ndarray]
    face_back: list[np.ndarray]
    open_faces: tuple[str, ...]

    def uniform_grid(self, origin: tuple[float, float, float]) -> UniformGrid:
        """The cache's grid: outlet faces open (gas and bubbles leave there), others walls."""
        bnd = {f: ("open" if f in self.open_faces else "wall") for f in FACES}
        return UniformGrid(np.asarray(origin, dtype=np.float64), self.h, self.shape, bnd)


def _face_slot(face: str, shape: tuple[int, int, int]) -> tuple[int, int]:
    axis = "xyz".index(face[0])
    return axis, (0 if face[1] == "-" else shape[axis])


def _face_mask(
    face: str, region: Box | None, shape, h: np.ndarray, origin: np.ndarray
) -> tuple[int, int, np.ndarray]:
    """(axis, face index, mask over the face plane's (other two axes) cells)."""
    axis, m = _face_slot(face, shape)
    others = [d for d in range(3) if d != axis]
    plane = (shape[others[0]], shape[others[1]])
    if region is None:
        return axis, m, np.ones(plane, dtype=bool)
    c0 = origin[others[0]] + (np.arange(plane[0]) + 0.5) * h[others[0]]
    c1 = origin[others[1]] + (np.arange(plane[1]) + 0.5) * h[others[1]]
    in0 = (c0 >= region.lower[others[0]]) & (c0 <= region.upper[others[0]])
    in1 = (c1 >= region.lower[others[1]]) & (c1 <= region.upper[others[1]])
    return axis, m, in0[:, None] & in1[None, :]


def _plane(arr: np.ndarray, axis: int, m: int) -> np.ndarray:
    """A writable view of face plane ``m`` of a face array of ``axis``."""
    return np.moveaxis(arr, axis, 0)[m]


def build_domain(params: GridSolverParams) -> Domain:
    """Solid cells and face kinds / prescribed values from the parameters.

    Raises:
        ValueError: An inlet or outlet region holds no face, or the domain has no fluid cell.
    """
    dom = params.domain
    shape = tuple(dom.cells)
    h = np.asarray(dom.cell_size, dtype=np.float64)
    origin = np.asarray(dom.origin, dtype=np.float64)
    centres = [origin[a] + (np.arange(shape[a]) + 0.5) * h[a] for a in range(3)]
    solid = np.zeros(shape, dtype=bool)
    for box in params.obstacles:
        ins = [(centres[a] >= box.lower[a]) & (centres[a] <= box.upper[a]) for a in range(3)]
        solid |= ins[0][:, None, None] & ins[1][None, :, None] & ins[2][None, None, :]
    if solid.all():
        raise ValueError("grid solver: the obstacles cover every cell; no fluid is left")
    kinds, fixed, gas, back = [], [], [], []
    for a in range(3):
        fs = list(shape)
        fs[a] += 1
        kind = np.full(fs, k.FACE_FLUID, dtype=np.int8)
        _plane(kind, a, 0)[:] = k.FACE_FIXED
        _plane(kind, a, shape[a])[:] = k.FACE_FIXED
        kinds.append(kind)
        fixed.append(np.zeros(fs))
        gas.append(np.zeros(fs))
        back.append(np.full(fs, -1.0))
    open_faces = set()
    for where, entries in (("outlet", params.outlets), ("inlet", params.inlets)):
        for n, e in enumerate(entries):
            axis, m, mask = _face_mask(e.face, e.region, shape, h, origin)
            if not mask.any():
                raise ValueError(
                    f"grid solver: {where} {n} (face {e.face}) covers no face of the grid; "
                    "widen its lower/upper box"
                )
            sign = 1.0 if m == 0 else -1.0  # +axis points into the domain at the lo face
            if where == "outlet":
                _plane(kinds[axis], axis, m)[mask] = k.FACE_OPEN
                b = -1.0 if e.backflow_gas_fraction is None else e.backflow_gas_fraction
                _plane(back[axis], axis, m)[mask] = b
                open_faces.add(e.face)
            else:
                a_in = e.gas_fraction
                j_in = a_in * e.gas_velocity + (1.0 - a_in) * e.liquid_velocity
                _plane(kinds[axis], axis, m)[mask] = k.FACE_FIXED
                _plane(fixed[axis], axis, m)[mask] = sign * j_in
                _plane(gas[axis], axis, m)[mask] = sign * a_in * e.gas_velocity
                _plane(back[axis], axis, m)[mask] = -1.0
    # Faces beside a solid cell are walls.
    for a in range(3):
        near = np.zeros(kinds[a].shape, dtype=bool)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a] = slice(0, shape[a])  # faces 0..n-1 are the lo faces of cells 0..n-1
        hi[a] = slice(1, shape[a] + 1)
        near[tuple(lo)] |= solid
        near[tuple(hi)] |= solid
        kinds[a][near] = k.FACE_FIXED
        fixed[a][near] = 0.0
        gas[a][near] = 0.0
    return Domain(h, shape, solid, kinds, fixed, gas, back, tuple(sorted(open_faces)))


def ghost_pressure(
    domain: Domain, cell_p_hydro: np.ndarray, cell_rho: np.ndarray, up_axis: int, g_up: float
) -> list[np.ndarray]:
    """Pressure outside each open face (a ghost cell one cell away), Pa, per axis.

    Outlets hold the hydrostatic pressure of the fluid inside (``cell_p_hydro``, 0 at the top
    boundary): a side outlet gets that of the cell beside it, a top (bottom) outlet that
    continued one cell up (down). Entries of non-open faces are 0.
    """
    out = []
    n_up = domain.shape[up_axis]
    h_up = float(domain.h[up_axis])
    for a in range(3):
        g = np.zeros(domain.face_kind[a].shape)
        n = domain.shape[a]
        for m in (0, n):
            kind = _plane(domain.face_kind[a], a, m)
            if not (kind == k.FACE_OPEN).any():
                continue
            cell = min(m, n - 1)
            p_in = np.moveaxis(cell_p_hydro, a, 0)[cell]
            if a == up_axis:
                rho_in = np.moveaxis(cell_rho, a, 0)[cell]
                step = rho_in * g_up * h_up
                p_out = p_in - step if m == n_up else p_in + step
            else:
                p_out = p_in
            _plane(g, a, m)[:] = np.where(kind == k.FACE_OPEN, p_out, 0.0)
        out.append(g)
    return out
