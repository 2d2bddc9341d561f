"""Reading VTK and EnSight files: series indexes, one file, and the volume blocks of a frame.

The series index of a ``.pvd`` (ParaView collection), ``.*.series`` (ParaView's JSON series) or
``.case`` (EnSight) file says which files make each frame and at which time; ``read_file`` reads
one VTK file, ``pick_volume`` picks the volume cells among the blocks of a frame (see
``vfbubbles.io.readers.vtk`` for the rules). Nothing is rendered.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.text import is_outside, printable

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
#: The frames of a series index: ``[(time (s), files of the frame)]``, in file order.
Entries = list[tuple[float, list[Path]]]


@contextmanager
def vtk_errors() -> Iterator:
    """Catch what VTK prints (readers report a bad file this way and return an empty dataset)."""
    import pyvista as pv

    with pv.vtk_verbosity("off"), pv.VtkErrorCatcher(send_to_logging=False) as catcher:
        yield catcher


def vtk_failure(catcher) -> str | None:
    """The first VTK error (or warning about an error) caught, else None."""
    events = [e for e in catcher.error_events]
    events += [e for e in catcher.warning_events if "error" in str(e.alert).lower()]
    if not events:
        return None
    return printable(" ".join(str(events[0].alert).split()))


def read_file(path: Path, where: str):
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
        with vtk_errors() as catcher:
            reader.Update()
            data = reader.GetOutputDataObject(0)
    except Exception as e:  # a VTK failure raised through pyvista
        raise FrameError(f"{where}: unreadable ({type(e).__name__}: {printable(e)})") from None
    bad = vtk_failure(catcher)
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
class Volume:
    """The volume cells of one frame: one dataset (image or unstructured) and where it came from."""

    ds: object
    file: Path
    blocks: str
    skipped: list[str] = field(default_factory=list)


def pick_volume(parts: list[tuple[Path, object]], where: str) -> Volume:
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
        return Volume(ds, f, name or f.name, skipped)
    from vtkmodules.vtkFiltersCore import vtkAppendFilter

    app = vtkAppendFilter()
    for _, ds, _ in vols:
        app.AddInputData(ds)
    with vtk_errors():
        app.Update()
    merged = pv.wrap(app.GetOutput())
    return Volume(merged, vols[0][2], " + ".join(n or f.name for n, _, f in vols), skipped)


def scan_index(p: Path, allow_outside: bool = False) -> tuple[str, Entries, object | None]:
    """What a file is and the frames it lists.

    Args:
        p: A ``.pvd``, ``.*.series``, ``.case`` or single VTK file.
        allow_outside: Follow entries that are absolute paths or climb out of ``p``'s folder
            (``../``); by default they are refused, so that a series file cannot make a run
            read files elsewhere.

    Returns:
        ``(format, entries, ensight)``: the format (``"pvd"``, ``"series"``, ``"ensight"``,
        ``"file"``), the frames in file order, and the open EnSight reader (None for VTK files).

    Raises:
        FrameError: not a readable index, it names a file that does not exist, or (unless
            ``allow_outside``) one outside its folder.
    """
    suffix = p.suffix.lower()
    if suffix == ".pvd":
        return "pvd", _scan_pvd(p, allow_outside), None
    if suffix == ".series":
        return "series", _scan_series(p, allow_outside), None
    if suffix == ".case":
        return ("ensight", *_scan_ensight(p, allow_outside))
    if suffix in FILE_READERS:
        return "file", [(0.0, [p])], None
    raise FrameError(f"{p}: not a VTK or EnSight file; expected one of {list(SUFFIXES)}")


def _check_inside(index_file: Path, what: str, name: str, allow_outside: bool) -> None:
    """Refuse ``name`` (``what`` of ``index_file``) when it lies outside the file's folder."""
    if not allow_outside and is_outside(name):
        raise FrameError(f"{index_file}: {what} names '{printable(name)}', outside the folder of "
                         f"the series file ({index_file.parent}); refused (allow it with "
                         "--allow-outside)")  # fmt: skip


def _listed(index_file: Path, i: int, t: float, name: str, allow_outside: bool) -> Path:
    """The file entry ``i`` (at time ``t``, s) of ``index_file`` names: inside, and existing."""
    _check_inside(index_file, f"entry {i} (time {t:g})", name, allow_outside)
    f = (index_file.parent / name).resolve()
    if not f.is_file():
        raise FrameError(f"{index_file}: entry {i} (time {t:g}) names {f}, which does not exist")
    return f


def _scan_pvd(path: Path, allow_outside: bool) -> Entries:
    """The frames of a ParaView collection; several parts of one timestep are one frame."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as e:
        raise FrameError(f"{path}: not a readable ParaView collection ({printable(e)})") from None
    sets = root.findall(".//DataSet")
    if root.tag != "VTKFile" or not sets:
        raise FrameError(f"{path}: expected a VTKFile of type Collection with DataSet "
                         "entries (timestep, file)")  # fmt: skip
    frames: dict[float, list[Path]] = {}
    for i, d in enumerate(sets):
        name = d.get("file")
        try:
            t = float(d.get("timestep", i))
        except ValueError:
            raise FrameError(f"{path}: DataSet entry {i} has timestep "
                             f"'{printable(d.get('timestep'))}', expected a number") from None  # fmt: skip
        if not name:
            raise FrameError(f"{path}: DataSet entry {i} has no file attribute")
        frames.setdefault(t, []).append(_listed(path, i, t, name, allow_outside))
    return list(frames.items())


def _scan_series(path: Path, allow_outside: bool) -> Entries:
    """The frames of a ParaView JSON file series."""
    try:
        doc = json.loads(path.read_text())
        listed = [(float(e.get("time", i)), str(e["name"])) for i, e in enumerate(doc["files"])]
    except (ValueError, KeyError, TypeError, AttributeError, OSError) as e:
        raise FrameError(f"{path}: not a readable ParaView file series ({type(e).__name__}: "
                         f"{printable(e)}); expected {{\"file-series-version\": \"1.0\", \"files\": "
                         "[{\"name\": ..., \"time\": ...}]}") from None  # fmt: skip
    return [(t, [_listed(path, i, t, name, allow_outside)]) for i, (t, name) in enumerate(listed)]


#: Sections of an EnSight case file whose lines end in a file name (or a ``*`` pattern).
_ENSIGHT_FILE_SECTIONS = ("GEOMETRY", "VARIABLE")
#: Words an EnSight GEOMETRY line may end in after its file name.
_ENSIGHT_FLAGS = ("change_coords_only", "cstep")


def _ensight_files(path: Path) -> list[str]:
    """The file names (patterns) the GEOMETRY and VARIABLE lines of an EnSight case name."""
    names = []
    section = ""
    for line in path.read_text(errors="replace").splitlines():
        text = line.split("#", 1)[0].strip()
        if text and ":" not in text:
            section = text.upper()
        elif section in _ENSIGHT_FILE_SECTIONS and ":" in text:
            words = [w for w in text.split(":", 1)[1].split() if w.lower() not in _ENSIGHT_FLAGS]
            if words:
                names.append(words[-1])
    return names


def _scan_ensight(path: Path, allow_outside: bool) -> tuple[Entries, object]:
    """The frames of an EnSight case (its first time set) and the open VTK reader."""
    from vtkmodules.vtkIOEnSight import vtkGenericEnSightReader

    try:
        names = _ensight_files(path)
    except OSError as e:
        raise FrameError(f"{path}: not a readable EnSight case ({printable(e)})") from None
    for name in names:
        _check_inside(path, "a GEOMETRY or VARIABLE line", name, allow_outside)

    r = vtkGenericEnSightReader()
    r.SetCaseFileName(str(path))
    r.ReadAllVariablesOn()
    with vtk_errors() as catcher:
        ok = r.CanReadFile(str(path))
        if ok:
            r.UpdateInformation()
    bad = vtk_failure(catcher)
    if not ok or bad:
        raise FrameError(f"{path}: not a readable EnSight case"
                         + (f"; VTK: {bad}" if bad else ""))  # fmt: skip
    sets = r.GetTimeSets()
    times = []
    if sets is not None and sets.GetNumberOfItems() > 0:
        a = sets.GetItem(0)
        times = [float(a.GetValue(i)) for i in range(a.GetNumberOfTuples())]
    return [(t, [path]) for t in times] or [(0.0, [path])], r


def read_ensight(r, time: float, where: str):
    """The dataset of an EnSight case at ``time`` (s), deep-copied out of the reader ``r``."""
    import pyvista as pv

    r.SetTimeValue(float(time))
    try:
        with vtk_errors() as catcher:
            r.Update()
    except Exception as e:
        raise FrameError(f"{where}: unreadable ({type(e).__name__}: {printable(e)})") from None
    bad = vtk_failure(catcher)
    if bad:
        raise FrameError(f"{where}: an EnSight file is missing, truncated or corrupt; VTK: {bad}")
    out = pv.wrap(r.GetOutput())
    if out is None or _n_cells(out) == 0:
        raise FrameError(f"{where}: empty or unreadable (VTK read no cells)")
    return out.copy(deep=True)
