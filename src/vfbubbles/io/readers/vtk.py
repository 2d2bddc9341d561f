"""VTK and EnSight files as grid frame sequences, read with VTK through pyvista (nothing rendered).

What ``VTKSeries`` reads (``path`` is a file):

| file | frames | times |
| --- | --- | --- |
| ``.pvd`` (ParaView collection) | one per ``timestep``; several ``part`` entries of one timestep are one frame | ``timestep`` |
| ``.vtu.series``, ``.vti.series``, ``.vtm.series``, ... (ParaView's JSON series) | one per entry | ``time`` |
| ``.vtu``, ``.vti``, ``.vtr``, ``.vts``, ``.pvtu``, ``.pvti``, ``.vtk`` (legacy), ``.vtm`` | one | the file's ``TimeValue`` field, else 0 |
| ``.case`` (EnSight Gold / EnSight 6) | one per value of the first time set | its time values |

Which cells: a multiblock file (``.vtm``, EnSight parts, several ``.pvd`` parts) holds the volume
mesh and often boundary patches. The volume is the block named like ``internal`` (foamToVTK,
ParaView's ``internalMesh``) when there is one, else the only block with 3D cells, else all blocks
with 3D cells appended in file order (several fluid zones of a Fluent or CFX export). Surface and
point blocks are skipped.

Mesh: image data (``.vti``) is a uniform grid already and is mapped directly (cell order
``i + nx (j + ny k)``). Any other mesh must be made of axis-aligned boxes (``VTK_HEXAHEDRON`` or
``VTK_VOXEL`` cells whose 8 points are the corners of their bounding box); it is mapped exactly
onto a uniform grid by cell centres when its cells are one lattice, and resampled conservatively
otherwise (``vfbubbles.readers.mesh``), as OpenFOAM meshes are. EnSight stores single precision:
its meshes are mapped with a tolerance of that precision. The mesh must be the same at every frame.
VTK files carry no boundary types: every face of the grid is a wall unless ``open_faces`` names it.

Fields are cell data. A field that is only point data (node values, as CFX and some Fluent
exports write) is averaged over the 8 corners of each cell, as VTK's ``point_data_to_cell_data``
does; ``describe()`` says so.

Field names, when ``field_map`` does not give them (matched case-insensitively; the phase names
come from the field names):

| what | guessed from |
| --- | --- |
| gas fraction ``alpha_g`` | ``alpha.<gas>`` (``--gas``), ``alpha_g``, ``alpha.air``, ``alpha.gas``, ``alpha.vapour``, ...; ``<gas>.Volume Fraction`` (CFX); of two ``alpha.<name>`` fields the lighter phase; ``1 - alpha.<liquid>`` when that is the only fraction (interFoam) |
| liquid fraction | the other ``alpha.<name>`` field when there is one (as written, so that ``c_g`` is the solver's), else ``1 - alpha_g`` |
| ``u_liquid`` | ``U.<liquid>``, ``U.water``, ``U.liquid``, ``<liquid>.Velocity``, ``U`` (mixture), ``Velocity`` |
| ``u_gas`` | ``U.<gas>``, ``U.air``, ``U.gas``, ``<gas>.Velocity``; none: the bubble model uses ``u_liquid`` |
| ``c_g`` | a field ``c_g``; else from the phase densities |
| ``rho_gas``, ``rho_liquid`` | ``densities`` constants first, then ``rho.<phase>``, ``thermo:rho.<phase>``, ``<phase>.Density``, ``rho_gas`` / ``rho_liquid`` |
| ``solid`` | only when mapped: cells where the field is > 0.5 are solid |

The gas mass fraction is ``c_g = a_g rho_g / (a_g rho_g + a_l rho_l)`` per cell, as for OpenFOAM
cases. The rest densities of ``phases`` are the constants or the first frame's mean densities.
"""

from __future__ import annotations

import json
import logging
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import FACES, Boundary, FrameError, GridFrame, UniformGrid
from vfbubbles.core.phases import Phases
from vfbubbles.io.readers.mesh import BoxMesh, Resampler, resample_grid, uniform_mapping

log = logging.getLogger("vfbubbles")

#: One-dataset files and the VTK reader class of each.
FILE_READERS = {
    ".vtu": ("vtkIOXML", "vtkXMLUnstructuredGridReader"),
    ".vti": ("vtkIOXML", "vtkXMLImageDataReader"),
    ".vtr": ("vtkIOXML", "vtkXMLRectilinearGridReader"),
    ".vts": ("vtkIOXML", "vtkXMLStructuredGridReader"),
    ".pvtu": ("vtkIOXML", "vtkXMLPUnstructuredGridReader"),
    ".pvti": ("vtkIOXML", "vtkXMLPImageDataReader"),
    ".pvtr": ("vtkIOXML", "vtkXMLPRectilinearGridReader"),
    ".pvts": ("vtkIOXML", "vtkXMLPStructuredGridReader"),
    ".vtp": ("vtkIOXML", "vtkXMLPolyDataReader"),  # boundary parts of a collection
    ".vtm": ("vtkIOXML", "vtkXMLMultiBlockDataReader"),
    ".vtk": ("vtkIOLegacy", "vtkDataSetReader"),
}
#: File suffixes ``VTKSeries`` opens (``.series`` after a data suffix, as in ``.vtu.series``).
SUFFIXES = (".pvd", ".series", ".case", *FILE_READERS)
GAS_NAMES = ("air", "gas", "vapour", "vapor", "steam")
LIQUID_NAMES = ("water", "liquid", "oil")
BOX_TYPES = (11, 12)  # VTK_VOXEL, VTK_HEXAHEDRON
_CHUNK = 1 << 20  # cells per block when checking box shapes


def is_vtk_source(path: str | Path) -> bool:
    """A file whose suffix is one ``VTKSeries`` reads (``.pvd``, ``.vtu.series``, ``.vtu``, ...)."""
    p = Path(path)
    return p.is_file() and p.suffix.lower() in SUFFIXES


# -- reading files ------------------------------------------------------------------------------


@contextmanager
def _vtk_errors() -> Iterator:
    """Catch what VTK prints (readers report a bad file this way and return an empty dataset)."""
    import pyvista as pv

    with pv.vtk_verbosity("off"), pv.VtkErrorCatcher(send_to_logging=False) as catcher:
        yield catcher


def _failure(catcher) -> str | None:
    """The first VTK error (or warning about an error) caught, else None."""
    events = [e for e in catcher.error_events]
    events += [e for e in catcher.warning_events if "error" in str(e.alert).lower()]
    if not events:
        return None
    text = " ".join(str(events[0].alert).split())
    return text[:200]


def _read_file(path: Path, where: str):
    """Read one VTK file into a pyvista object, refusing unreadable or empty results."""
    import importlib

    import pyvista as pv

    if not path.is_file():
        raise FrameError(f"{where}: {path} does not exist")
    suffix = path.suffix.lower()
    if suffix not in FILE_READERS:
        raise FrameError(f"{where}: {path}: not a VTK file vfbubbles reads "
                         f"({', '.join(FILE_READERS)})")  # fmt: skip
    module, cls = FILE_READERS[suffix]
    reader = getattr(importlib.import_module(f"vtkmodules.{module}"), cls)()
    if suffix == ".vtk":
        for flag in ("Scalars", "Vectors", "Fields", "Tensors", "Normals"):
            getattr(reader, f"ReadAll{flag}On")()
    reader.SetFileName(str(path))
    try:
        with _vtk_errors() as catcher:
            reader.Update()
            data = reader.GetOutputDataObject(0)
    except Exception as e:  # a VTK failure raised through pyvista
        raise FrameError(f"{where}: unreadable ({type(e).__name__}: {str(e)[:160]})") from None
    bad = _failure(catcher)
    if bad is not None:
        raise FrameError(f"{where}: truncated or corrupt; VTK: {bad}")
    obj = pv.wrap(data) if data is not None else None
    if obj is None or _n_cells(obj) == 0:
        raise FrameError(f"{where}: empty or unreadable (VTK read no cells); expected a mesh with "
                         "cell data")  # fmt: skip
    return obj


def _n_cells(obj) -> int:
    import pyvista as pv

    if isinstance(obj, pv.MultiBlock):
        return sum(_n_cells(b) for b in obj if b is not None)
    return int(obj.n_cells)


def _leaves(obj, name: str, source: Path) -> Iterator[tuple[str, object, Path]]:
    """(block path, dataset, file) of each dataset of a (nested) multiblock."""
    import pyvista as pv

    if obj is None:
        return
    if isinstance(obj, pv.MultiBlock):
        for i, (key, block) in enumerate(zip(obj.keys(), obj, strict=True)):
            sub = key or f"block{i}"
            yield from _leaves(block, f"{name}/{sub}" if name else sub, source)
    else:
        yield name, obj, source


def _dimension(ds) -> int:
    """Largest cell dimension of a dataset (3 for volume cells)."""
    import pyvista as pv

    try:  # VTK >= 9.6
        from vtkmodules.vtkCommonDataModel import vtkCellTypeUtilities as vtkCellTypes
    except ImportError:  # pragma: no cover
        from vtkmodules.vtkCommonDataModel import vtkCellTypes

    if ds.n_cells == 0:
        return -1
    if isinstance(ds, pv.PolyData):
        return 2
    if isinstance(ds, pv.ImageData | pv.RectilinearGrid | pv.StructuredGrid):
        return int(sum(d > 1 for d in ds.dimensions))
    types = np.unique(np.asarray(ds.celltypes)) if hasattr(ds, "celltypes") else None
    if types is None:
        return int(max(ds.get_cell(i).dimension for i in range(min(ds.n_cells, 100))))
    return int(max(vtkCellTypes.GetDimension(int(t)) for t in types))


@dataclass
class _Volume:
    """The volume cells of one frame: one dataset (image or unstructured) and where it came from."""

    ds: object
    file: Path
    blocks: str
    skipped: list[str] = field(default_factory=list)


def _volume(parts: list[tuple[Path, object]], where: str) -> _Volume:
    """Pick the volume mesh among the datasets of a frame (see the module doc)."""
    import pyvista as pv

    leaves = [leaf for path, obj in parts for leaf in _leaves(obj, "", path)]
    if not leaves:
        raise FrameError(f"{where}: no dataset in the file")
    is_vol = [_dimension(d) == 3 for _, d, _ in leaves]
    if not any(is_vol):
        kinds = ", ".join(sorted({type(d).__name__ for _, d, _ in leaves}))
        raise FrameError(f"{where}: no 3D cells (only {kinds}); expected a volume mesh")
    internal = [i for i, v in enumerate(is_vol) if v and "internal" in leaves[i][0].lower()]
    keep = internal[:1] or [i for i, v in enumerate(is_vol) if v]
    skipped = [leaves[i][0] or leaves[i][2].name for i in range(len(leaves)) if i not in keep]
    vols = [leaves[i] for i in keep]
    if len(vols) == 1:
        name, ds, f = vols[0]
        if not isinstance(ds, pv.ImageData | pv.UnstructuredGrid):
            ds = ds.cast_to_unstructured_grid()
        return _Volume(ds, f, name or f.name, skipped)
    from vtkmodules.vtkFiltersCore import vtkAppendFilter

    app = vtkAppendFilter()
    for _, ds, _ in vols:
        app.AddInputData(ds)
    with _vtk_errors():
        app.Update()
    merged = pv.wrap(app.GetOutput())
    return _Volume(merged, vols[0][2], " + ".join(n or f.name for n, _, f in vols), skipped)


# -- meshes -------------------------------------------------------------------------------------


def _cell_arrays(ug) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (n + 1) and connectivity (flat point ids) of an unstructured grid, int64."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    cells = ug.GetCells()
    return (
        vtk_to_numpy(cells.GetOffsetsArray()).astype(np.int64, copy=False),
        vtk_to_numpy(cells.GetConnectivityArray()).astype(np.int64, copy=False),
    )


def _box_cells(ug, where: str, rtol: float = 1e-6) -> tuple[BoxMesh, np.ndarray]:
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


class _Mesh:
    """The source mesh of a series (from its first frame) and how it maps onto the grid."""

    def __init__(self, vol: _Volume, where: str, cell_size: float | None, open_faces) -> None:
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
            names = {11: "voxel", 12: "hexahedron"}
            kinds = sorted({names[int(t)] for t in np.unique(np.asarray(ds.celltypes))})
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
            return 1e-6
        size = float((box.cell_hi - box.cell_lo).min())
        return max(1e-6, 4 * float(np.finfo(pts.dtype).eps) * float(np.abs(pts).max()) / size)

    @staticmethod
    def _boundary(open_faces, where: str) -> dict[str, Boundary]:
        out = {}
        for f in open_faces or ():
            if f not in FACES:
                raise FrameError(f"{where}: open face {f!r}; expected some of {list(FACES)}")
            out[f] = Boundary.OPEN
        return out

    def cell_corners(self) -> np.ndarray:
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
        tol = 1e-6 * (self.box.cell_hi - self.box.cell_lo).min()
        if (np.abs(box.cell_lo - self.box.cell_lo).max() > tol
                or np.abs(box.cell_hi - self.box.cell_hi).max() > tol):  # fmt: skip
            raise FrameError(f"{where}: the cells differ from the first frame's; a moving or "
                             "changing mesh cannot be read")  # fmt: skip


# -- field names --------------------------------------------------------------------------------


def _lookup(available: dict[str, int], candidates: Iterable[str], n_comp: int) -> str | None:
    """The first candidate present with ``n_comp`` components (exact name first, then any case)."""
    cands = [c for c in candidates if c]
    for c in cands:
        if available.get(c) == n_comp:
            return c
    lower: dict[str, list[str]] = {}
    for name, k in available.items():
        if k == n_comp:
            lower.setdefault(name.lower(), []).append(name)
    for c in cands:
        hit = lower.get(c.lower())
        if hit:
            return sorted(hit)[0]
    return None


def _phase_fields(available: dict[str, int]) -> dict[str, str]:
    """Phase name -> volume fraction field, from ``alpha.<phase>`` or ``<phase>.Volume Fraction``."""
    out = {}
    for name, k in available.items():
        if k != 1:
            continue
        m = re.fullmatch(r"alpha\.(.+)", name, re.I) or re.fullmatch(
            r"(.+)\.volume\s*fraction", name, re.I
        )
        if m:
            out.setdefault(m.group(1), name)
    return out


def _phase_of(name: str, kinds: str = "alpha|U|rho|thermo:rho") -> str | None:
    m = re.fullmatch(rf"(?:{kinds})\.(.+)", name, re.I)
    if m:
        return m.group(1)
    m = re.fullmatch(r"(.+)\.(?:volume\s*fraction|velocity|density)", name, re.I)
    return m.group(1) if m else None


# -- the series ---------------------------------------------------------------------------------


class VTKSeries:
    """Grid frames from VTK or EnSight files (see the module doc for formats and field names).

    Attributes:
        path: The file opened.
        kind: ``"grid"``.
        format: What the file is (``"pvd"``, ``"series"``, ``"file"``, ``"ensight"``).
        phases: Liquid and gas names and rest densities; ``phases.gas`` is the gas.
        grid: The uniform grid the frames are on.
        mesh_kind: ``"uniform"`` (mapped exactly) or ``"resampled"``.
        fields: Which stored field each of ``alpha_g``, ``alpha_l`` (liquid fraction),
            ``u_liquid``, ``u_gas``, ``c_g``, ``rho_gas``, ``rho_liquid``, ``solid`` is read from
            (None: derived, constant or absent).
        indices: Frame indices, (n,) int64 (0, 1, ...).
        times: Time of each frame, (n,) float64, s.
    """

    kind = "grid"

    def __init__(
        self,
        path: str | Path,
        gas: str | None = None,
        cell_size: float | None = None,
        field_map: dict[str, str] | None = None,
        densities: dict[str, float] | None = None,
        open_faces: Iterable[str] | None = None,
    ) -> None:
        """Open a series and read its first frame's mesh and field names.

        Args:
            path: A ``.pvd``, ``.*.series``, ``.case`` or single VTK file.
            gas: Name of the gas phase (``alpha.<gas>``); default: guessed (see the module doc).
            cell_size: Resample onto a uniform grid of this cell size (m) even when the mesh is
                uniform; default: map a uniform mesh exactly, resample others at their smallest
                cell.
            field_map: Field of each of ``MAP_KEYS`` that is not to be guessed, e.g.
                ``{"alpha_g": "vof", "u_liquid": "velocity"}``.
            densities: Constant phase densities by phase name (or ``"gas"``, ``"liquid"``),
                kg/m^3, e.g. ``{"water": 1000, "air": 1.2}``; they win over density fields that
                are guessed, not over ``field_map``.
            open_faces: Faces of the grid (``"y+"``, ...) where bubbles leave the domain;
                default none (VTK files carry no boundary types).

        Raises:
            FrameError: the file or a file it names is missing, unreadable or empty, holds no box
                mesh, or the fields the bubble model needs cannot be found.
        """
        from vfbubbles.io.readers import MAP_KEYS

        self.path = Path(path)
        if not self.path.is_file():
            raise FrameError(f"{self.path}: no such file")
        for key in field_map or {}:
            if key not in MAP_KEYS:
                raise FrameError(f"{self.path}: --map: unknown name {key!r}; expected one of "
                                 f"{list(MAP_KEYS)}")  # fmt: skip
        self._map = dict(field_map or {})
        self._densities = {str(k): float(v) for k, v in (densities or {}).items()}
        for k, v in self._densities.items():
            if not (np.isfinite(v) and v > 0):
                raise FrameError(f"{self.path}: density of {k} is {v}, expected > 0 kg/m3")
        self._ensight = None
        self.format, self._entries = self._scan()
        if not self._entries:
            raise FrameError(f"{self.path}: lists no files; expected at least one frame")
        order = np.argsort([t for t, _ in self._entries], kind="stable")
        self._entries = [self._entries[i] for i in order]
        self.times = np.array([t for t, _ in self._entries], dtype=np.float64)
        self.indices = np.arange(len(self._entries), dtype=np.int64)
        self._cache: tuple[int, _Volume] | None = None
        vol = self._load(0)
        where = self._where(0, vol.file)
        if self.format == "file" and "TimeValue" in vol.ds.field_data:
            tv = np.asarray(vol.ds.field_data["TimeValue"]).ravel()
            if tv.size and np.isfinite(tv[0]):
                self.times = np.array([float(tv[0])])
        self._first = vol
        self._mesh = _Mesh(vol, where, cell_size, open_faces)
        self.grid = self._mesh.grid
        self.mesh_kind = self._mesh.kind
        self._resolve(vol, gas, where)

    # -- structure ------------------------------------------------------------------------------

    def _scan(self) -> tuple[str, list[tuple[float, list[Path]]]]:
        """(format, [(time, files of the frame)]) of the file opened."""
        p = self.path
        suffix = p.suffix.lower()
        if suffix == ".pvd":
            return "pvd", self._scan_pvd()
        if suffix == ".series":
            return "series", self._scan_series()
        if suffix == ".case":
            return "ensight", self._scan_ensight()
        if suffix in FILE_READERS:
            return "file", [(0.0, [p])]
        raise FrameError(f"{p}: not a VTK or EnSight file; expected one of {list(SUFFIXES)}")

    def _check_listed(self, i: int, t: float, f: Path) -> None:
        if not f.is_file():
            raise FrameError(f"{self.path}: entry {i} (time {t:g}) names {f}, which does not exist")

    def _scan_pvd(self) -> list[tuple[float, list[Path]]]:
        try:
            root = ET.parse(self.path).getroot()
        except (ET.ParseError, OSError) as e:
            raise FrameError(f"{self.path}: not a readable ParaView collection ({e})") from None
        sets = root.findall(".//DataSet")
        if root.tag != "VTKFile" or not sets:
            raise FrameError(f"{self.path}: expected a VTKFile of type Collection with DataSet "
                             "entries (timestep, file)")  # fmt: skip
        frames: dict[float, list[Path]] = {}
        for i, d in enumerate(sets):
            name = d.get("file")
            try:
                t = float(d.get("timestep", i))
            except ValueError:
                raise FrameError(f"{self.path}: DataSet entry {i} has timestep "
                                 f"{d.get('timestep')!r}, expected a number") from None  # fmt: skip
            if not name:
                raise FrameError(f"{self.path}: DataSet entry {i} has no file attribute")
            f = (self.path.parent / name).resolve()
            self._check_listed(i, t, f)
            frames.setdefault(t, []).append(f)
        return list(frames.items())

    def _scan_series(self) -> list[tuple[float, list[Path]]]:
        try:
            doc = json.loads(self.path.read_text())
            files = doc["files"]
            out = []
            for i, e in enumerate(files):
                f = (self.path.parent / str(e["name"])).resolve()
                t = float(e.get("time", i))
                self._check_listed(i, t, f)
                out.append((t, [f]))
        except (ValueError, KeyError, TypeError, OSError) as e:
            raise FrameError(f"{self.path}: not a readable ParaView file series ({type(e).__name__}: "
                             f"{e}); expected {{\"file-series-version\": \"1.0\", \"files\": "
                             "[{\"name\": ..., \"time\": ...}]}") from None  # fmt: skip
        return out

    def _scan_ensight(self) -> list[tuple[float, list[Path]]]:
        from vtkmodules.vtkIOEnSight import vtkGenericEnSightReader

        r = vtkGenericEnSightReader()
        r.SetCaseFileName(str(self.path))
        r.ReadAllVariablesOn()
        with _vtk_errors() as catcher:
            ok = r.CanReadFile(str(self.path))
            if ok:
                r.UpdateInformation()
        bad = _failure(catcher)
        if not ok or bad:
            raise FrameError(f"{self.path}: not a readable EnSight case"
                             + (f"; VTK: {bad}" if bad else ""))  # fmt: skip
        self._ensight = r
        sets = r.GetTimeSets()
        times = []
        if sets is not None and sets.GetNumberOfItems() > 0:
            a = sets.GetItem(0)
            times = [float(a.GetValue(i)) for i in range(a.GetNumberOfTuples())]
        return [(t, [self.path]) for t in times] or [(0.0, [self.path])]

    def _where(self, index: int, file: Path | None = None) -> str:
        t = self.times[index]
        f = file if file is not None else self._entries[index][1][0]
        return f"{f} (frame {index}, time {t:g})"

    def _load(self, index: int) -> _Volume:
        """The volume dataset of frame ``index`` (the last one read is kept)."""
        if self._cache is not None and self._cache[0] == index:
            return self._cache[1]
        files = self._entries[index][1]
        where = self._where(index)
        if self.format == "ensight":
            parts = [(self.path, self._read_ensight(index, where))]
        else:
            for f in files:
                if not f.is_file():
                    raise FrameError(f"{self.path}: frame {index} (time {self.times[index]:g}) "
                                     f"names {f}, which does not exist")  # fmt: skip
            parts = [(f, _read_file(f, self._where(index, f))) for f in files]
        vol = _volume(parts, where)
        self._cache = (index, vol)
        return vol

    def _read_ensight(self, index: int, where: str):
        import pyvista as pv

        r = self._ensight
        r.SetTimeValue(float(self._entries[index][0]))
        try:
            with _vtk_errors() as catcher:
                r.Update()
        except Exception as e:
            raise FrameError(f"{where}: unreadable ({type(e).__name__}: {str(e)[:160]})") from None
        bad = _failure(catcher)
        if bad:
            raise FrameError(
                f"{where}: an EnSight file is missing, truncated or corrupt; VTK: {bad}"
            )
        out = pv.wrap(r.GetOutput())
        if out is None or _n_cells(out) == 0:
            raise FrameError(f"{where}: empty or unreadable (VTK read no cells)")
        return out.copy(deep=True)

    # -- fields ---------------------------------------------------------------------------------

    @staticmethod
    def _available(ds) -> dict[str, int]:
        """Field name -> number of components, cell data first (point data where no cell data)."""
        out: dict[str, int] = {}
        for data in (ds.cell_data, ds.point_data):
            for name in data.keys():
                if name in out or name.startswith("vtk"):
                    continue
                a = np.asarray(data[name])
                out[name] = 1 if a.ndim == 1 else int(a.shape[1])
        return out

    def _resolve(self, vol: _Volume, gas: str | None, where: str) -> None:
        """Which field is what, the phase names and the rest densities (from the first frame)."""
        avail = self._available(vol.ds)
        fmap = self._map
        listing = ", ".join(sorted(avail)) or "none"
        for key, name in fmap.items():
            if name not in avail:
                hit = [a for a in avail if a.lower() == name.lower()]
                if len(hit) != 1:
                    raise FrameError(f"{where}: --map {key}={name}: no field {name!r}; fields: "
                                     f"{listing}")  # fmt: skip
                fmap[key] = hit[0]
            want = 3 if key in ("u_liquid", "u_gas") else 1
            if avail[fmap[key]] != want:
                raise FrameError(f"{where}: --map {key}={fmap[key]}: field has "
                                 f"{avail[fmap[key]]} components, expected {want}")  # fmt: skip
        phase_alpha = _phase_fields(avail)
        by_lower = {k.lower(): k for k in phase_alpha}
        a_g = a_l = None
        gas_name = liquid_name = None
        if "alpha_g" in fmap:
            a_g = fmap["alpha_g"]
            gas_name = _phase_of(a_g, "alpha") or gas or "gas"
        elif gas is not None:
            if gas.lower() in by_lower:
                gas_name = by_lower[gas.lower()]
                a_g = phase_alpha[gas_name]
            elif len(phase_alpha) == 1 and next(iter(by_lower)) not in GAS_NAMES:
                # interFoam: alpha.<liquid> only
                gas_name = gas
            else:
                raise FrameError(f"{where}: --gas {gas!r}: no field alpha.{gas}; phase fractions "
                                 f"found: {sorted(phase_alpha.values()) or 'none'}")  # fmt: skip
        else:
            a_g = _lookup(avail, ["alpha_g"], 1)
            if a_g is not None:
                gas_name = "gas"
            else:
                for g in GAS_NAMES:
                    if g in by_lower:
                        gas_name = by_lower[g]
                        a_g = phase_alpha[gas_name]
                        break
        others = {n: f for n, f in phase_alpha.items() if f != a_g and n != gas_name}
        if a_g is None and gas_name is None and len(phase_alpha) == 2:
            gas_name = self._lighter(vol, avail, list(phase_alpha), where)
            a_g = phase_alpha[gas_name]
            others = {n: f for n, f in phase_alpha.items() if n != gas_name}
        if len(others) == 1:
            liquid_name, a_l = next(iter(others.items()))
            if a_g is None and gas_name is None and liquid_name.lower() not in LIQUID_NAMES:
                liquid_name = a_l = None  # one fraction, not a liquid's: which is it?
        if a_g is None and a_l is None:
            raise FrameError(f"{where}: no gas volume fraction found (tried alpha_g, alpha.air, "
                             f"alpha.gas, alpha.<phase>); fields: {listing}; name it with "
                             "--map alpha_g=FIELD or --gas NAME")  # fmt: skip
        if a_g is None:
            gas_name = gas_name or "gas"
        if liquid_name is None:
            for name in avail:
                ph = _phase_of(name)
                if ph and ph.lower() != gas_name.lower() and ph.lower() in LIQUID_NAMES:
                    liquid_name = ph
                    break
            else:
                liquid_name = "liquid" if gas_name.lower() != "liquid" else "liquid phase"
        if a_l is None and a_g is not None and _phase_of(a_g, "alpha") is not None:
            a_l = f"alpha.{liquid_name}"  # written at some frames only, as OpenFOAM may
        self._names = {"alpha_g": a_g, "alpha_l": a_l}
        self.gas_name, self.liquid_name = gas_name, liquid_name
        vec = 3
        tried = list(dict.fromkeys([f"U.{liquid_name}", "U.water", "U.liquid",
                                    f"{liquid_name}.Velocity", "U", "Velocity"]))  # fmt: skip
        self._names["u_liquid"] = fmap.get("u_liquid") or _lookup(avail, tried, vec)
        if self._names["u_liquid"] is None:
            vectors = ", ".join(sorted(n for n, k in avail.items() if k == 3)) or "none"
            raise FrameError(f"{where}: no liquid velocity found (tried {', '.join(tried)}); "
                             f"vector fields: {vectors}; name it with --map u_liquid=FIELD")  # fmt: skip
        u_gas = fmap.get("u_gas") or _lookup(
            avail, [f"U.{gas_name}", "U.air", "U.gas", f"{gas_name}.Velocity"], vec
        )
        self._names["u_gas"] = None if u_gas == self._names["u_liquid"] else u_gas
        self._names["c_g"] = fmap.get("c_g") or _lookup(avail, ["c_g"], 1)
        self._names["solid"] = fmap.get("solid")
        self._rho_const: dict[str, float] = {}
        for key, ph in (("rho_gas", gas_name), ("rho_liquid", liquid_name)):
            consts = {k.lower(): v for k, v in self._densities.items()}
            const = consts.get(ph.lower(), consts.get(key.split("_")[1]))  # name, else gas/liquid
            self._names[key] = fmap.get(key)
            if self._names[key] is None and const is not None:
                self._rho_const[key] = const
            elif self._names[key] is None:
                self._names[key] = _lookup(avail, self._rho_candidates(ph, key), 1)
        missing = [k for k in ("rho_gas", "rho_liquid")
                   if self._names[k] is None and k not in self._rho_const]  # fmt: skip
        self._nominal = False
        if missing and self._names["c_g"] is None:
            tried = {k: ", ".join(self._rho_candidates(gas_name if k == "rho_gas" else liquid_name, k))
                     for k in missing}  # fmt: skip
            raise FrameError(
                f"{where}: the gas mass fraction needs the phase densities: no "
                + "; no ".join(f"{k} (tried {v})" for k, v in tried.items())
                + f"; fields: {listing}; name them with --map "
                + ",".join(f"{k}=FIELD" for k in missing)
                + " or give the mass fraction with --map c_g=FIELD (Python: VTKSeries(..., "
                f"densities={{{gas_name!r}: ..., {liquid_name!r}: ...}}))"
            )
        for n in self._names.values():
            if n is not None and n not in vol.ds.cell_data and n in vol.ds.point_data:
                log.info("%s: field %s is point data; averaging it over the cells", where, n)
        # rest densities
        rest = []
        for key in ("rho_liquid", "rho_gas"):
            if key in self._rho_const:
                rest.append(self._rho_const[key])
            elif self._names[key] is not None:
                rho = self._field(vol, self._names[key], 1, 0, key)
                rest.append(float(np.mean(rho)))
            else:
                self._nominal = True
                rest.append(1000.0 if key == "rho_liquid" else 1.2)
        if self._nominal:
            log.warning("%s: phase densities unknown; nominal 1000 and 1.2 kg/m3 are recorded "
                        "(the bubble model uses c_g from the data)", where)  # fmt: skip
        self.fields = dict(self._names)
        try:
            self.phases = Phases((liquid_name, gas_name), np.array(rest), 1)
        except ValueError as e:
            raise FrameError(f"{where}: {e}") from None

    @staticmethod
    def _rho_candidates(phase: str, key: str) -> list[str]:
        return [f"rho.{phase}", f"thermo:rho.{phase}", f"{phase}.Density", key]

    def _lighter(self, vol: _Volume, avail, names: list[str], where: str) -> str:
        """Of two phases, the one of lower mean density at the first frame."""
        rho = []
        consts = {k.lower(): v for k, v in self._densities.items()}
        for ph in names:
            if ph.lower() in consts:
                rho.append(consts[ph.lower()])
                continue
            f = _lookup(avail, self._rho_candidates(ph, ""), 1)
            if f is None:
                raise FrameError(f"{where}: phases {names}: cannot tell which is the gas (no "
                                 "density fields); name it with --gas NAME or --map "
                                 "alpha_g=FIELD")  # fmt: skip
            rho.append(float(np.mean(self._field(vol, f, 1, 0, "density"))))
        return names[int(np.argmin(rho))]

    def _field(self, vol: _Volume, name: str, n_comp: int, index: int, key: str,
               required: bool = True) -> np.ndarray | None:  # fmt: skip
        """A field of the frame in source cell order, float64, checked for shape and NaN."""
        ds = vol.ds
        where = f"{vol.file}"
        at = f"at frame {index} (time {self.times[index]:g})"
        if name in ds.cell_data:
            v = np.asarray(ds.cell_data[name], dtype=np.float64)
        elif name in ds.point_data:
            p = np.asarray(ds.point_data[name], dtype=np.float64)
            v = p[self._mesh.cell_corners()].mean(axis=1)
        else:
            if not required:
                return None
            raise FrameError(f"{where}: field {name} ({key}) is missing {at}; fields there: "
                             f"{', '.join(sorted(self._available(ds))) or 'none'}")  # fmt: skip
        n = self._mesh.n_cells
        if v.ndim == 2 and v.shape[1] == 1 and n_comp == 1:
            v = v[:, 0]
        want = (n,) if n_comp == 1 else (n, n_comp)
        if v.shape != want:
            raise FrameError(f"{where}: field {name} ({key}) has shape {v.shape} {at}, expected "
                             f"{want} (one value per cell)")  # fmt: skip
        bad = ~np.isfinite(v)
        if bad.any():
            raise FrameError(f"{where}: field {name} has {int(bad.sum())} non-finite values {at} "
                             f"(first at cell {int(np.argwhere(bad)[0][0])})")  # fmt: skip
        return v

    def _check_range(self, v: np.ndarray, label: str, file: Path, index: int) -> np.ndarray:
        tol = 1e-6
        out = (v < -tol) | (v > 1 + tol)
        if out.any():
            raise FrameError(f"{file}: field {label} has {int(out.sum())} values outside [0, 1] at "
                             f"frame {index} (time {self.times[index]:g}) (range {v.min():.6g} .. "
                             f"{v.max():.6g}, first at cell {int(np.argmax(out))})")  # fmt: skip
        return np.clip(v, 0.0, 1.0)

    def frame(self, index: int) -> GridFrame:
        """Read frame ``index`` (the index-th entry in time order)."""
        n = len(self._entries)
        if not 0 <= index < n:
            raise FrameError(f"{self.path}: no frame {index}; frames are 0..{n - 1}")
        vol = self._load(index)
        where = self._where(index, vol.file)
        if index != 0:
            self._mesh.check_same(vol.ds, where)
        names = self._names

        def get(key: str, n_comp: int = 1, required: bool = True):
            name = names[key]
            return None if name is None else self._field(vol, name, n_comp, index, key, required)

        a_g = get("alpha_g")
        a_l = None
        if names["alpha_l"] is not None:
            name_l = _lookup(self._available(vol.ds), [names["alpha_l"]], 1)
            if name_l is None and a_g is None:
                name_l = names["alpha_l"]  # required: raises naming it
            if name_l is not None:
                a_l = self._field(vol, name_l, 1, index, "liquid fraction")
        if a_g is None:
            a_l = self._check_range(a_l, names["alpha_l"], vol.file, index)
            a_g = 1.0 - a_l
        else:
            a_g = self._check_range(a_g, names["alpha_g"], vol.file, index)
            if a_l is None:
                a_l = 1.0 - a_g
            else:
                a_l = self._check_range(a_l, names["alpha_l"], vol.file, index)
        rho = {}
        for key in ("rho_gas", "rho_liquid"):
            if key in self._rho_const:
                rho[key] = self._rho_const[key]
            elif names[key] is not None:
                r = get(key)
                if np.any(r <= 0):
                    raise FrameError(f"{vol.file}: field {names[key]} has {int((r <= 0).sum())} "
                                     f"densities <= 0 at frame {index} (first at cell "
                                     f"{int(np.argmax(r <= 0))})")  # fmt: skip
                rho[key] = r
        c_field = get("c_g")
        if c_field is not None:
            c_field = self._check_range(c_field, names["c_g"], vol.file, index)
        u_liq = get("u_liquid", 3)
        u_gas = get("u_gas", 3)
        solid = get("solid")
        known = len(rho) == 2
        if known:
            m_g = a_g * rho["rho_gas"]
            m_l = a_l * rho["rho_liquid"]
            m_g, m_l = np.broadcast_to(m_g, a_g.shape), np.broadcast_to(m_l, a_g.shape)
        r = self._mesh.resampler
        if r is None:
            perm = self._mesh.perm
            s = self.grid.shape
            if c_field is not None:
                c_g = c_field[perm]
            else:
                mass = m_g[perm] + m_l[perm]
                c_g = m_g[perm] / mass
            frame = GridFrame(
                float(self.times[index]),
                a_g[perm].reshape(s),
                c_g.reshape(s),
                u_liq[perm].reshape(*s, 3),
                None if u_gas is None else u_gas[perm].reshape(*s, 3),
                None if solid is None else (solid[perm] > 0.5).reshape(s),
            )
        else:
            if c_field is not None and known:
                mix = m_g + m_l
                c_g = r.ratio(c_field * mix, mix)
            elif c_field is not None:
                c_g = r.mean(c_field)
            else:
                c_g = r.ratio(m_g, m_g + m_l)
            cell_solid = r.solid.copy()
            if solid is not None:
                cell_solid |= r.volume_fraction((solid > 0.5).astype(np.float64)) > 0.5
            frame = GridFrame(
                float(self.times[index]),
                np.clip(r.volume_fraction(a_g), 0.0, 1.0),
                c_g,
                r.mean(u_liq),
                None if u_gas is None else r.mean(u_gas),
                cell_solid if cell_solid.any() else None,
            )
        return frame.validated(self.grid, where)

    def __len__(self) -> int:
        return len(self._entries)

    def describe(self) -> list[tuple[str, str]]:
        """What ``vfbubbles info`` prints: (label, value) pairs."""
        what = {
            "pvd": "ParaView collection",
            "series": "ParaView file series",
            "file": "VTK file",
            "ensight": "EnSight case",
        }[self.format]
        files = sorted({f for _, fs in self._entries for f in fs})
        vol = self._first
        n = self._names
        if self._nominal:
            rho = "unknown (nominal 1000 and 1.2 kg/m3 recorded; c_g comes from the data)"
        else:
            src = []
            for key in ("rho_liquid", "rho_gas"):
                src.append("constant" if key in self._rho_const else f"field {n[key]}")
            rho = (
                ", ".join(
                    f"{ph} {r:.4g} kg/m3 ({s})"
                    for ph, r, s in zip(
                        self.phases.names, self.phases.rest_density, src, strict=True
                    )
                )
                + " (at the first frame)"
            )
        avail = self._available(vol.ds)
        cell = sorted(k for k in avail if k in vol.ds.cell_data)
        point = sorted(k for k in avail if k not in vol.ds.cell_data)

        def label(key: str) -> str:
            name = n[key]
            if name in vol.ds.cell_data:
                return name
            if name in vol.ds.point_data:
                return f"{name} (point data, averaged)"
            return f"{name} where written"

        if n["alpha_g"] is not None:
            alpha = f"alpha_g {label('alpha_g')}"
        else:
            alpha = f"alpha_g = 1 - {label('alpha_l')}"
        if n["c_g"] is not None:
            c = f"c_g {label('c_g')}"
        else:
            parts = [
                f"{k} constant" if k in self._rho_const else f"{k} {label(k)}"
                for k in ("rho_gas", "rho_liquid")
            ]
            liq = label("alpha_l") if n["alpha_l"] else "1 - alpha_g"
            if liq.endswith("where written"):
                liq += ", else 1 - alpha_g"
            c = f"c_g from the densities ({', '.join(parts)}; liquid fraction {liq})"
        uses = [alpha, c, f"u_liquid {label('u_liquid')}"]
        uses.append(f"u_gas {label('u_gas')}" if n["u_gas"] else "no gas velocity")
        if n["solid"]:
            uses.append(f"solid {label('solid')} > 0.5")
        t = self.times
        return [
            ("source", f"{what} {self.path} ({len(files)} file{'s' * (len(files) != 1)})"),
            (
                "volume",
                f"{type(vol.ds).__name__} {vol.blocks!r} of {vol.file.name}"
                + (f"; skipped: {', '.join(vol.skipped)}" if vol.skipped else ""),
            ),
            ("phases", f"{', '.join(self.phases.names)}; gas: {self.phases.gas_name}"),
            ("densities", rho),
            (
                "mesh",
                f"{self._mesh.n_cells} {self._mesh.type_names}, {self.mesh_kind} -> grid "
                f"{self.grid.shape}, cells {np.round(self.grid.cell_size, 6).tolist()} m",
            ),
            (
                "open faces",
                ", ".join(f for f, b in self.grid.boundary.items() if b == Boundary.OPEN)
                or "none (VTK files carry no boundary types: every face is a wall)",
            ),
            ("times", f"{len(t)}: {t[0]:g} .. {t[-1]:g} s"),
            (
                "fields",
                f"cell data: {' '.join(cell) or 'none'}; point data: {' '.join(point) or 'none'}",
            ),
            ("bubble model uses", ", ".join(uses)),
        ]
