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
otherwise (``vfbubbles.io.readers.mesh``), as OpenFOAM meshes are. EnSight stores single precision:
its meshes are mapped with a tolerance of that precision. The mesh must be the same at every frame.
VTK files carry no boundary types: every face of the grid is a wall unless ``open_faces`` names it.

Fields are cell data. A field that is only point data (node values, as CFX and some Fluent
exports write) is averaged over the 8 corners of each cell, as VTK's ``point_data_to_cell_data``
does; ``describe()`` says so.

Field names, when ``field_map`` does not give them (matched case-insensitively; the phase names
come from the field names):

| what | guessed from |
| --- | --- |
| gas fraction ``alpha_g`` | ``alpha.<gas>`` (``gas``), ``alpha_g``, ``alpha.air``, ``alpha.gas``, ``alpha.vapour``, ...; ``<gas>.Volume Fraction`` (CFX); of two ``alpha.<name>`` fields the lighter phase; ``1 - alpha.<liquid>`` when that is the only fraction (interFoam) |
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

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import Boundary, FrameError, GridFrame
from vfbubbles.io.readers.text import printable_names
from vfbubbles.io.readers.vtk_fields import (
    GAS_NAMES,
    LIQUID_NAMES,
    available_fields,
    check_fraction,
    lookup_field,
    read_field,
    resolve_fields,
)
from vfbubbles.io.readers.vtk_files import (
    FILE_READERS,
    SUFFIXES,
    Volume,
    pick_volume,
    read_ensight,
    read_file,
    scan_index,
)
from vfbubbles.io.readers.vtk_mesh import BOX_TYPES, SourceMesh

#: Names kept importable from here: the constants of the pieces this reader is made of.
__all__ = ["BOX_TYPES", "FILE_READERS", "GAS_NAMES", "LIQUID_NAMES", "SUFFIXES", "VTKSeries",
           "is_vtk_source"]  # fmt: skip


def is_vtk_source(path: str | Path) -> bool:
    """A file whose suffix is one ``VTKSeries`` reads (``.pvd``, ``.vtu.series``, ``.vtu``, ...)."""
    p = Path(path)
    return p.is_file() and p.suffix.lower() in SUFFIXES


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
        *,
        gas: str | None = None,
        cell_size: float | None = None,
        field_map: dict[str, str] | None = None,
        densities: dict[str, float] | None = None,
        open_faces: Iterable[str] | None = None,
        allow_outside: bool = False,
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
            allow_outside: Follow files that a series (``.pvd``, ``.series``, ``.case``) names
                by an absolute path or outside its own folder (``../``); default: refuse them.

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
                raise FrameError(f"{self.path}: field_map: unknown name {key!r}; expected one of "
                                 f"{list(MAP_KEYS)}")  # fmt: skip
        self._map = dict(field_map or {})
        self._densities = {str(k): float(v) for k, v in (densities or {}).items()}
        for k, v in self._densities.items():
            if not (np.isfinite(v) and v > 0):
                raise FrameError(f"{self.path}: density of {k} is {v}, expected > 0 kg/m3")
        self.format, self._entries, self._ensight = scan_index(self.path, allow_outside)
        if not self._entries:
            raise FrameError(f"{self.path}: lists no files; expected at least one frame")
        order = np.argsort([t for t, _ in self._entries], kind="stable")
        self._entries = [self._entries[i] for i in order]
        self.times = np.array([t for t, _ in self._entries], dtype=np.float64)
        self.indices = np.arange(len(self._entries), dtype=np.int64)
        self._cache: tuple[int, Volume] | None = None
        vol = self._load(0)
        where = self._where(0, vol.file)
        if self.format == "file" and "TimeValue" in vol.ds.field_data:
            tv = np.asarray(vol.ds.field_data["TimeValue"]).ravel()
            if tv.size and np.isfinite(tv[0]):
                self.times = np.array([float(tv[0])])
        self._first = vol
        self._mesh = SourceMesh(vol, where, cell_size, open_faces)
        self.grid = self._mesh.grid
        self.mesh_kind = self._mesh.kind
        choice = resolve_fields(vol.ds, self._map, self._densities, gas, where,
                                lambda name, key: self._field(vol, name, 1, 0, key))  # fmt: skip
        self._names = choice.names
        self._rho_const = choice.rho_const
        self._nominal = choice.nominal
        self.gas_name, self.liquid_name = choice.gas_name, choice.liquid_name
        self.fields = dict(choice.names)
        self.phases = choice.phases

    # -- structure ------------------------------------------------------------------------------

    def _where(self, index: int, file: Path | None = None) -> str:
        t = self.times[index]
        f = file if file is not None else self._entries[index][1][0]
        return f"{f} (frame {index}, time {t:g})"

    def _load(self, index: int) -> Volume:
        """The volume dataset of frame ``index`` (the last one read is kept)."""
        if self._cache is not None and self._cache[0] == index:
            return self._cache[1]
        files = self._entries[index][1]
        where = self._where(index)
        if self.format == "ensight":
            parts = [(self.path, read_ensight(self._ensight, self._entries[index][0], where))]
        else:
            for f in files:
                if not f.is_file():
                    raise FrameError(f"{self.path}: frame {index} (time {self.times[index]:g}) "
                                     f"names {f}, which does not exist")  # fmt: skip
            parts = [(f, read_file(f, self._where(index, f))) for f in files]
        vol = pick_volume(parts, where)
        self._cache = (index, vol)
        return vol

    # -- fields ---------------------------------------------------------------------------------

    def _at(self, index: int) -> str:
        """Which frame, for error messages."""
        return f"at frame {index} (time {self.times[index]:g})"

    def _field(self, vol: Volume, name: str, n_comp: int, index: int, key: str,
               required: bool = True) -> np.ndarray | None:  # fmt: skip
        """A field of frame ``index`` in source cell order (``vtk_fields.read_field``)."""
        return read_field(vol, self._mesh, name, n_comp, key, self._at(index), required)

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
            name_l = lookup_field(available_fields(vol.ds), [names["alpha_l"]], 1)
            if name_l is None and a_g is None:
                name_l = names["alpha_l"]  # required: raises naming it
            if name_l is not None:
                a_l = self._field(vol, name_l, 1, index, "liquid fraction")
        if a_g is None:
            a_l = check_fraction(a_l, names["alpha_l"], vol.file, self._at(index))
            a_g = 1.0 - a_l
        else:
            a_g = check_fraction(a_g, names["alpha_g"], vol.file, self._at(index))
            if a_l is None:
                a_l = 1.0 - a_g
            else:
                a_l = check_fraction(a_l, names["alpha_l"], vol.file, self._at(index))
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
            c_field = check_fraction(c_field, names["c_g"], vol.file, self._at(index))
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
        avail = available_fields(vol.ds)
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
                f"cell data: {printable_names(cell, ' ') or 'none'}; point data: "
                f"{printable_names(point, ' ') or 'none'}",
            ),
            ("bubble model uses", ", ".join(uses)),
        ]
