"""The source mesh of a VTK series and how it maps onto a uniform grid.

Image data (``.vti``) is a uniform grid already (cell order ``i + nx (j + ny k)``); any other
mesh must be made of axis-aligned boxes and is mapped exactly by cell centres when its cells are
one lattice, else resampled conservatively (``vfbubbles.io.readers.mesh``).
"""

from __future__ import annotations

import numpy as np

from vfbubbles.core.frames import FACES, Boundary, FrameError, UniformGrid
from vfbubbles.io.readers.mesh import BoxMesh, Resampler, resample_grid, uniform_mapping
from vfbubbles.io.readers.vtk_files import Volume

BOX_TYPES = (11, 12)  # VTK_VOXEL, VTK_HEXAHEDRON
_CELL_TYPE_NAMES = {11: "voxel", 12: "hexahedron"}
_CHUNK = 1 << 20  # cells per block when checking box shapes
#: Relative tolerance of the box and lattice checks for double-precision points.
_RTOL = 1e-6


def _cell_arrays(ug) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (n + 1) and connectivity (flat point ids) of an unstructured grid, int64."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    cells = ug.GetCells()
    return (
        vtk_to_numpy(cells.GetOffsetsArray()).astype(np.int64, copy=False),
        vtk_to_numpy(cells.GetConnectivityArray()).astype(np.int64, copy=False),
    )


def _box_cells(ug, where: str, rtol: float = _RTOL) -> tuple[BoxMesh, np.ndarray]:
    """Box cells of an unstructured grid, and the 8 point ids of each cell (n, 8).

    Raises:
        FrameError: a cell is not an axis-aligned box.
    """
    n = int(ug.n_cells)
    types = np.asarray(ug.celltypes)
    offsets, flat = _cell_arrays(ug)
    counts = np.diff(offsets)
    ok = np.isin(types, BOX_TYPES) & (counts == 8)
    if ok.all():
        conn = flat.reshape(n, 8)
        points = np.asarray(ug.points, dtype=np.float64)
        lo = np.empty((n, 3))
        hi = np.empty((n, 3))
        for s in range(0, n, _CHUNK):
            p = points[conn[s : s + _CHUNK]]
            a, b = p.min(axis=1), p.max(axis=1)
            tol = rtol * (b - a)[:, None, :]
            at_lo = np.abs(p - a[:, None, :]) <= tol
            at_hi = np.abs(p - b[:, None, :]) <= tol
            code = (at_hi * np.array([4, 2, 1])).sum(axis=2)
            corners = np.bitwise_or.reduce(1 << code, axis=1) == 255
            good = corners & (at_lo | at_hi).all(axis=(1, 2)) & np.all(b > a, axis=1)
            ok[s : s + _CHUNK] = good
            lo[s : s + _CHUNK], hi[s : s + _CHUNK] = a, b
        if ok.all():
            return BoxMesh(lo, hi), conn
    bad = ~ok
    first = int(np.argmax(bad))
    raise FrameError(
        f"{where}: {int(bad.sum())} of {n} cells are not axis-aligned boxes (first: cell {first}, "
        f"VTK cell type {int(types[first])} with {int(counts[first])} points); only box (hex) "
        "meshes can be read yet"
    )


def _image_geometry(img, where: str) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int]]:
    """Lower corner, spacing and cell counts of image data."""
    dm = np.asarray(getattr(img, "direction_matrix", np.eye(3)))
    if not np.allclose(dm, np.eye(3)):
        raise FrameError(f"{where}: image data with a rotated direction matrix; expected "
                         "axis-aligned cells")  # fmt: skip
    spacing = np.asarray(img.spacing, dtype=np.float64)
    if np.any(spacing <= 0):
        raise FrameError(f"{where}: image spacing {spacing.tolist()}, expected > 0")
    b = img.bounds
    origin = np.array([b[0], b[2], b[4]], dtype=np.float64)
    shape = tuple(int(d) - 1 for d in img.dimensions)
    return origin, spacing, shape


def _image_perm(shape: tuple[int, int, int]) -> np.ndarray:
    """For each grid cell (C order ``[ix, iy, iz]``) its VTK image cell id ``i + nx (j + ny k)``."""
    nx, ny, nz = shape
    return np.arange(nx * ny * nz).reshape(nz, ny, nx).transpose(2, 1, 0).ravel()


def _image_ijk(shape: tuple[int, int, int]) -> np.ndarray:
    """(n, 3) cell indices of the image cells in VTK order."""
    nx, ny, nz = shape
    k, j, i = np.unravel_index(np.arange(nx * ny * nz), (nz, ny, nx))
    return np.stack([i, j, k], axis=1)


def _image_corners(shape: tuple[int, int, int]) -> np.ndarray:
    """(n, 8) point ids of the image cells (VTK order)."""
    ijk = _image_ijk(shape)
    px, py = shape[0] + 1, shape[1] + 1
    off = np.array([[a, b, c] for c in (0, 1) for b in (0, 1) for a in (0, 1)])
    q = ijk[:, None, :] + off[None]
    return q[..., 0] + px * (q[..., 1] + py * q[..., 2])


class SourceMesh:
    """The source mesh of a series (from its first frame) and how it maps onto the grid.

    Attributes:
        image: The mesh is image data.
        n_cells: Number of source cells.
        box: The source cells as boxes (``BoxMesh``), in source cell order.
        grid: The uniform grid the frames are put on, with its open faces.
        perm: For each grid cell (C order) its source cell, (n,) int64; None when resampled.
        resampler: The conservative resampler onto ``grid``; None when mapped exactly.
        kind: ``"uniform"`` (mapped exactly) or ``"resampled"``.
        type_names: What the cells are, for ``describe()``.
    """

    def __init__(self, vol: Volume, where: str, cell_size: float | None, open_faces) -> None:
        import pyvista as pv

        ds = vol.ds
        self.image = isinstance(ds, pv.ImageData)
        self.n_cells = int(ds.n_cells)
        self.corners: np.ndarray | None = None
        if self.image:
            origin, spacing, shape = _image_geometry(ds, where)
            if min(shape) < 1:
                raise FrameError(f"{where}: image data of {list(ds.dimensions)} points is flat; "
                                 "expected 3D cells (at least 2 points along each axis)")  # fmt: skip
            self.key = (origin, spacing, shape)
            self.type_names = f"image cells {list(shape)}"
            ijk = _image_ijk(shape)
            lo = origin + ijk * spacing
            self.box = BoxMesh(lo, lo + spacing)
            mapped = (UniformGrid(origin, spacing, shape), _image_perm(shape))
        else:
            self.box, self.corners = _box_cells(ds, where)
            self.key = (np.asarray(ds.points).copy(), self.corners.copy())
            kinds = sorted({_CELL_TYPE_NAMES[int(t)] for t in np.unique(np.asarray(ds.celltypes))})
            self.type_names = f"box cells ({', '.join(kinds)})"
            mapped = uniform_mapping(self.box, self._rtol(ds, self.box))
        if cell_size is not None:
            mapped = None
        bnd = self._boundary(open_faces, where)
        if mapped is not None:
            g, self.perm = mapped
            self.resampler = None
            self.grid = UniformGrid(g.origin, g.cell_size, g.shape, bnd)
        else:
            g = resample_grid(self.box, cell_size)
            self.perm = None
            self.grid = UniformGrid(g.origin, g.cell_size, g.shape, bnd)
            self.resampler = Resampler(self.box, self.grid)
        self.kind = "uniform" if self.resampler is None else "resampled"

    @staticmethod
    def _rtol(ds, box: BoxMesh) -> float:
        """Relative size tolerance of the lattice check: 1e-6, or what single precision allows."""
        pts = np.asarray(ds.points)
        if pts.dtype.itemsize >= 8 or pts.size == 0:
            return _RTOL
        size = float((box.cell_hi - box.cell_lo).min())
        return max(_RTOL, 4 * float(np.finfo(pts.dtype).eps) * float(np.abs(pts).max()) / size)

    @staticmethod
    def _boundary(open_faces, where: str) -> dict[str, Boundary]:
        """The open faces named (``"y+"``, ...) as a boundary dict; every other face is a wall."""
        out = {}
        for f in open_faces or ():
            if f not in FACES:
                raise FrameError(f"{where}: open face {f!r}; expected some of {list(FACES)}")
            out[f] = Boundary.OPEN
        return out

    def cell_corners(self) -> np.ndarray:
        """(n, 8) point ids of each source cell, to average point data over the cells."""
        if self.corners is None:
            self.corners = _image_corners(self.key[2])
        return self.corners

    def check_same(self, ds, where: str) -> None:
        """The mesh of a later frame must be the first frame's."""
        import pyvista as pv

        if int(ds.n_cells) != self.n_cells:
            raise FrameError(f"{where}: {ds.n_cells} cells, the first frame has {self.n_cells}; "
                             "a changing mesh cannot be read")  # fmt: skip
        if self.image:
            if not isinstance(ds, pv.ImageData):
                raise FrameError(f"{where}: not image data like the first frame")
            o, s, sh = _image_geometry(ds, where)
            o0, s0, sh0 = self.key
            if sh != sh0 or not (np.allclose(o, o0) and np.allclose(s, s0)):
                raise FrameError(f"{where}: the image grid differs from the first frame's")
            return
        pts, conn = self.key
        p = np.asarray(ds.points)
        c = _cell_arrays(ds)[1]
        if p.shape == pts.shape and c.size == conn.size and np.array_equal(c, conn.ravel()):
            if np.array_equal(p, pts):
                return
        box, _ = _box_cells(ds, where)
        tol = _RTOL * (self.box.cell_hi - self.box.cell_lo).min()
        if (np.abs(box.cell_lo - self.box.cell_lo).max() > tol
                or np.abs(box.cell_hi - self.box.cell_hi).max() > tol):  # fmt: skip
            raise FrameError(f"{where}: the cells differ from the first frame's; a moving or "
                             "changing mesh cannot be read")  # fmt: skip
