"""A case's polyMesh: from ``constant/polyMesh``, or put together from its processors' meshes.

A decomposed case normally keeps the mesh it was decomposed from in ``constant/polyMesh``; that
one is read. Where it is gone, the processors' meshes are joined without writing anything:
processor point i is case point ``pointProcAddressing[i]``, cell i case cell
``cellProcAddressing[i]``. Each processor's internal faces stay internal; its boundary faces,
the faces between processors among them, stay faces of the cell that owns them there. So every
cell has all its faces, each once, facing out of it: what the mesh readers of
``vfbubbles.io.readers.mesh`` take, and the cells (and their order) are those of the case.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.openfoam.files import (
    data,
    existing,
    file_bytes,
    header_class,
    is_binary,
    without_comments,
)

#: The polyMesh files read.
MESH_FILES = ("points", "faces", "owner", "neighbour", "boundary")
#: The ``FoamFile { ... }`` header of a file (no nested braces in it).
_HEADER = re.compile(rb"FoamFile\s*\{[^}]*\}")


@dataclass
class PolyMesh:
    """The arrays of an OpenFOAM polyMesh.

    Attributes:
        points: (n_points, 3) float64, m.
        faces: Each face's point indices (a list of int arrays).
        owner: (n_faces,) int64: each face's owner cell.
        neighbour: (n_internal_faces,) int64: the other cell of each internal face (internal
            faces come first).
        patches: Boundary patches, ``(name, type, first face, face count)``.
        where: The folder(s) it was read from, for messages.
    """

    points: np.ndarray
    faces: list
    owner: np.ndarray
    neighbour: np.ndarray
    patches: list[tuple[str, str, int, int]]
    where: str


def read_polymesh(folder: Path) -> PolyMesh:
    """The polyMesh in ``folder`` (``CASE/constant/polyMesh``)."""
    for name in MESH_FILES:
        if existing(folder / name) is None:
            raise FrameError(f"{folder / name}: no such file (the mesh)")
    points = np.asarray(data(existing(folder / "points")), dtype=np.float64)
    faces = _faces(existing(folder / "faces"))
    owner = np.asarray(data(existing(folder / "owner")), dtype=np.int64)
    neighbour = np.asarray(data(existing(folder / "neighbour")), dtype=np.int64)
    patches = []
    for name, p in data(existing(folder / "boundary")):
        try:
            patches.append((name, str(p.get("type")), int(p["startFace"]), int(p["nFaces"])))
        except (KeyError, TypeError, ValueError):
            raise FrameError(f"{folder / 'boundary'}: patch {name} has no startFace and "
                             "nFaces") from None  # fmt: skip
    if points.ndim != 2 or points.shape[1:] != (3,):
        raise FrameError(f"{folder / 'points'}: expected a list of 3D points")
    return PolyMesh(points, list(faces), owner, neighbour, patches, str(folder))


def _faces(path: Path) -> list:
    """The faces of a ``faces`` file: a ``faceList`` (ASCII), or the ``faceCompactList`` binary
    files hold (offsets and point indices; foamlib gives the two lists as they are)."""
    if not is_binary(path):
        return _ascii_faces(path)
    faces = data(path)
    if header_class(path) != "faceCompactList":
        return list(faces)
    try:
        offsets, flat = (np.asarray(a, dtype=np.int64) for a in faces)
    except (TypeError, ValueError):
        offsets = flat = np.zeros(0, np.int64)
    if offsets.ndim != 1 or offsets.size == 0 or offsets[0] != 0 or offsets[-1] != flat.size:
        raise FrameError(f"{path}: a faceCompactList must hold face offsets and point indices")
    return np.split(flat, offsets[1:-1])


def _ascii_faces(path: Path) -> list:
    """An ASCII ``faceList``, ``N ( 4(a b c d) 5(a b c d e) ... )``, read here: foamlib reads
    triangles and quads fast, but takes minutes over a list with longer faces (split hexes,
    polyhedra)."""
    body = without_comments(file_bytes(path))
    header = _HEADER.search(body)
    if header:
        body = body[header.end() :]
    try:
        values = np.array(body.replace(b"(", b" ").replace(b")", b" ").split(), dtype=np.int64)
    except ValueError:
        raise FrameError(f"{path}: expected a list of faces N ( 4(a b c d) ... )") from None
    if values.size == 0:
        raise FrameError(f"{path}: expected a list of faces N ( 4(a b c d) ... )")
    count, values = int(values[0]), values[1:]
    faces = []
    i = 0
    for _ in range(count):
        n = int(values[i]) if i < values.size else 0
        if n < 3 or i + 1 + n > values.size:
            raise FrameError(f"{path}: face {len(faces)} is cut short or has {n} points (the "
                             f"list says {count} faces)")  # fmt: skip
        faces.append(values[i + 1 : i + 1 + n])
        i += 1 + n
    if i != values.size:
        raise FrameError(f"{path}: holds more than the {count} faces its count says")
    return faces


def joined_polymesh(processors: list[Path], cells: list[np.ndarray]) -> PolyMesh:
    """The case's mesh from its processors' meshes (module doc).

    Args:
        processors: The ``processorN`` folders.
        cells: Each processor's ``cellProcAddressing``.
    """
    parts = [read_polymesh(p / "constant" / "polyMesh") for p in processors]
    point_maps = []
    for p, part in zip(processors, parts, strict=True):
        path = p / "constant" / "polyMesh" / "pointProcAddressing"
        if existing(path) is None:
            raise FrameError(f"{path}: no such file (needed to join the processors' meshes: "
                             "constant/polyMesh of the case is missing)")  # fmt: skip
        m = np.asarray(data(existing(path)), dtype=np.int64)
        if m.shape != (part.points.shape[0],):
            raise FrameError(f"{path}: {m.size} entries for {part.points.shape[0]} points")
        point_maps.append(m)
    n_points = int(max(m.max(initial=-1) for m in point_maps)) + 1
    points = np.zeros((n_points, 3))
    for m, part in zip(point_maps, parts, strict=True):
        points[m] = part.points
    internal, boundary = [], []
    own_i, nbr_i, own_b = [], [], []
    patches = []
    for part, m, c in zip(parts, point_maps, cells, strict=True):
        n_int = part.neighbour.size
        internal += [m[np.asarray(f)] for f in part.faces[:n_int]]
        own_i.append(c[part.owner[:n_int]])
        nbr_i.append(c[part.neighbour])
        start = len(boundary)
        boundary += [m[np.asarray(f)] for f in part.faces[n_int:]]
        own_b.append(c[part.owner[n_int:]])
        patches += [(name, kind, first - n_int + start, n) for name, kind, first, n in part.patches]
    n_internal = len(internal)
    patches = [(name, kind, first + n_internal, n) for name, kind, first, n in patches]
    return PolyMesh(
        points,
        internal + boundary,
        np.concatenate(own_i + own_b),
        np.concatenate(nbr_i),
        patches,
        f"{processors[0].parent}/processor*/constant/polyMesh (joined)",
    )
