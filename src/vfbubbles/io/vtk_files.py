"""VTK XML files for ParaView and CFD tools: a run's frames as PolyData, its series as collections.

- ``frame_NNNNNN.vtp``: one frame as VTK XML PolyData (binary, raw appended data, little
  endian, 64-bit block headers). Bubbles are points, each a vertex cell, with every per-bubble
  array of the bubble PLY file as point data (``velocity`` as one 3-vector, the others under
  their PLY names and dtypes: ``radius``, ``volume``, ``id``, ``kind``, ``age``). Meshes (the
  liquid surface, the foam, the large bubbles) are triangles with their fields as point data
  and, for the foam's ``bubble_id`` and the large bubbles' ``large_id`` (one bubble per piece),
  as cell data too. Every file holds the frame time as
  field data ``TimeValue`` (ParaView's name for it).
- ``<series>.pvd``: a VTK collection of a series' frames, one ``DataSet`` per frame with
  ``timestep`` = the frame time, so ParaView opens the series with time.

The bytes depend on the data alone (no time stamp, no path, no version), so identical runs give
identical files. ``workflow.outputs.write_vtk`` writes them atomically, from the PLY files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from vfbubbles.core.categories import BubbleKind
from vfbubbles.io.ply import PLY_PROPERTIES

#: VTK XML type names of the numpy dtypes written (always little endian).
VTK_TYPES = {
    "i1": "Int8",
    "u1": "UInt8",
    "i2": "Int16",
    "u2": "UInt16",
    "i4": "Int32",
    "u4": "UInt32",
    "i8": "Int64",
    "u8": "UInt64",
    "f4": "Float32",
    "f8": "Float64",
}

#: The block header of the appended data: the byte count of each array (``header_type``).
HEADER_DTYPE, HEADER_TYPE = np.dtype("<u8"), "UInt64"

#: Cell connectivity and offsets are Int32 while they fit (half the bytes), else Int64.
INT32_LIMIT = np.iinfo(np.int32).max

#: The bubble PLY's velocity components, written as one 3-vector ``velocity``.
VELOCITY = ("vx", "vy", "vz")

#: The field data array holding the frame time, s (the name ParaView reads).
TIME_VALUE = "TimeValue"

#: The units of the bubble arrays, for the comment at the head of a bubble file (``kind`` has
#: its legend there instead).
BUBBLE_UNITS = "x:m velocity:m/s " + " ".join(
    f"{name}:{unit}"
    for name, _, unit in PLY_PROPERTIES
    if name not in ("x", "y", "z", "kind", *VELOCITY)
)


def _le(values: np.ndarray) -> np.ndarray:
    """``values`` as a contiguous little-endian array of a type VTK names."""
    a = np.ascontiguousarray(values)
    code = f"{a.dtype.kind}{a.dtype.itemsize}"
    if code not in VTK_TYPES:
        raise TypeError(f"no VTK type for dtype {a.dtype}")
    return a.astype(a.dtype.newbyteorder("<"), copy=False)


class _Appended:
    """The raw appended data of one file, built array by array.

    Each array is a ``UInt64`` byte count and the bytes; an array's ``offset`` is where its
    block starts, counted from the first byte after the ``_`` that opens the data.
    """

    def __init__(self) -> None:
        self.blocks: list[bytes] = []
        self.size = 0

    def array(self, name: str, values: np.ndarray, indent: str) -> str:
        """The ``<DataArray>`` element of ``values`` (its block appended).

        Args:
            name: The array's name.
            values: (n,) or (n, c) values; c becomes ``NumberOfComponents``.
            indent: Spaces before the element.
        """
        a = _le(values)
        comps = 1 if a.ndim == 1 else int(a.shape[1])
        raw = a.tobytes()
        offset = self.size
        block = np.array([len(raw)], dtype=HEADER_DTYPE).tobytes() + raw
        self.blocks.append(block)
        self.size += len(block)
        vtk_type = VTK_TYPES[f"{a.dtype.kind}{a.dtype.itemsize}"]
        return (
            f'{indent}<DataArray type="{vtk_type}" Name={quoteattr(name)} '
            f'NumberOfComponents="{comps}" NumberOfTuples="{len(a)}" format="appended" '
            f'offset="{offset}"/>\n'
        )

    def data(self) -> bytes:
        return b"".join(self.blocks)


def _cells(connectivity: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Connectivity and offsets as Int32 while they fit, else Int64."""
    big = len(connectivity) and max(int(connectivity.max()), int(offsets[-1])) > INT32_LIMIT
    dtype = np.int64 if big else np.int32
    return connectivity.astype(dtype), offsets.astype(dtype)


def polydata_bytes(
    points: np.ndarray,
    cells: str,
    connectivity: np.ndarray,
    offsets: np.ndarray,
    point_data: Mapping[str, np.ndarray],
    cell_data: Mapping[str, np.ndarray],
    time: float,
    comment: str,
    vectors: str | None = None,
) -> bytes:
    """A VTK XML PolyData file (``.vtp``) of one piece, binary with raw appended data.

    Args:
        points: (n, 3) point coordinates, m, in the dtype to store (float32 or float64).
        cells: ``"Verts"`` (points as vertex cells) or ``"Polys"`` (polygons).
        connectivity: The cells' point indices, concatenated, int.
        offsets: (c,) one past each cell's last entry in ``connectivity``, int.
        point_data: (n,) or (n, k) arrays by name, each stored in its own dtype.
        cell_data: (c,) or (c, k) arrays by name, each stored in its own dtype.
        time: The frame time, s (field data ``TimeValue``).
        comment: What the file holds (an XML comment at its head; no ``--`` in it).
        vectors: The point array ParaView takes as the vectors (e.g. ``"velocity"``), or None.

    Returns:
        The file's bytes.
    """
    if "--" in comment:
        raise ValueError("an XML comment cannot hold '--'")
    n, c = len(points), len(offsets)
    for what, arrays, count in (("point", point_data, n), ("cell", cell_data, c)):
        for name, a in arrays.items():
            if len(a) != count:
                raise ValueError(f"{what} array {name} has {len(a)} tuples, expected {count}")
    conn, offs = _cells(np.asarray(connectivity).reshape(-1), np.asarray(offsets).reshape(-1))
    app = _Appended()
    time_array = app.array(TIME_VALUE, np.array([float(time)]), "      ")
    attrs = "" if vectors is None else f" Vectors={quoteattr(vectors)}"
    point_arrays = "".join(app.array(k, v, "        ") for k, v in point_data.items())
    cell_arrays = "".join(app.array(k, v, "        ") for k, v in cell_data.items())
    xyz = app.array("Points", np.asarray(points).reshape(-1, 3), "        ")
    conn_xml = app.array("connectivity", conn, "        ")
    offs_xml = app.array("offsets", offs, "        ")
    counts = {"Verts": 0, "Lines": 0, "Strips": 0, "Polys": 0}
    if cells not in counts:
        raise ValueError(f"cells must be Verts or Polys, not {cells}")
    counts[cells] = c
    head = (
        '<?xml version="1.0"?>\n'
        f"<!-- {comment} -->\n"
        f'<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" '
        f'header_type="{HEADER_TYPE}">\n'
        "  <PolyData>\n"
        f"    <FieldData>\n{time_array}    </FieldData>\n"
        f'    <Piece NumberOfPoints="{n}" '
        + " ".join(f'NumberOf{k}="{v}"' for k, v in counts.items())
        + ">\n"
        f"      <PointData{attrs}>\n{point_arrays}      </PointData>\n"
        f"      <CellData>\n{cell_arrays}      </CellData>\n"
        f"      <Points>\n{xyz}      </Points>\n"
        f"      <{cells}>\n{conn_xml}{offs_xml}      </{cells}>\n"
        "    </Piece>\n"
        "  </PolyData>\n"
        '  <AppendedData encoding="raw">\n   _'
    )
    return head.encode("ascii") + app.data() + b"\n  </AppendedData>\n</VTKFile>\n"


def bubbles_vtp_bytes(columns: Mapping[str, np.ndarray], time: float) -> bytes:
    """One frame's bubbles as PolyData: a vertex cell per bubble, every per-bubble array as
    point data.

    Args:
        columns: The bubble PLY's per-vertex properties by name (``io.ply.read_bubbles_ply``):
            ``x y z`` (the points), ``vx vy vz`` (point data ``velocity``, a 3-vector), and every
            other (``radius``, ``volume``, ``id``, ``kind``, ``age``, ...) under its name and dtype.
        time: The frame time, s.
    """
    n = len(columns["x"])
    points = np.stack([columns[a] for a in ("x", "y", "z")], axis=1)
    data: dict[str, np.ndarray] = {}
    grouped = ("x", "y", "z")
    if all(a in columns for a in VELOCITY):
        data["velocity"] = np.stack([columns[a] for a in VELOCITY], axis=1)
        grouped += VELOCITY
    data.update((name, values) for name, values in columns.items() if name not in grouped)
    kinds = " ".join(f"{k.value}={k.label}" for k in BubbleKind)
    comment = f"vfbubbles bubbles; time {float(time)!r} s; kind {kinds}; units {BUBBLE_UNITS}"
    vectors = "velocity" if "velocity" in data else None
    conn = np.arange(n, dtype=np.int64)
    return polydata_bytes(points, "Verts", conn, conn + 1, data, {}, time, comment, vectors)


def mesh_vtp_bytes(
    vertices: np.ndarray,
    faces: np.ndarray,
    time: float,
    comment: str,
    point_data: Mapping[str, np.ndarray] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
) -> bytes:
    """A triangle mesh as PolyData.

    Args:
        vertices: (m, 3) m; stored as float32 (what the mesh PLY holds, so the two agree).
        faces: (k, 3) vertex indices.
        time: The frame time, s.
        comment: What the mesh is (e.g. ``"vfbubbles foam"``).
        point_data: (m,) arrays by name (e.g. the foam's ``bubble_id`` per vertex).
        cell_data: (k,) arrays by name (e.g. the foam's ``bubble_id`` per triangle).
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    points = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
    offsets = 3 * np.arange(1, len(faces) + 1, dtype=np.int64)
    return polydata_bytes(
        points,
        "Polys",
        faces.reshape(-1),
        offsets,
        dict(point_data or {}),
        dict(cell_data or {}),
        time,
        f"{comment}; time {float(time)!r} s; units x:m",
    )


def pvd_bytes(datasets: Sequence[tuple[float, str]]) -> bytes:
    """A VTK collection (``.pvd``) of a series' frames.

    Args:
        datasets: ``(time s, file)`` per frame, in frame order; ``file`` relative to the
            collection (POSIX separators).
    """
    rows = "".join(
        f'    <DataSet timestep="{float(t)!r}" group="" part="0" file={quoteattr(f)}/>\n'
        for t, f in datasets
    )
    return (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
        f"  <Collection>\n{rows}  </Collection>\n"
        "</VTKFile>\n"
    ).encode()
