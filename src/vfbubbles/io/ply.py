"""Per-frame outputs: bubble PLY files and the statistics CSV, written atomically.

Every file is written to a temporary name in the same directory and renamed into place, so an
interrupted run never leaves a half-written file behind.
"""

from __future__ import annotations

import csv
import hashlib
import io
import os
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from plyfile import PlyData, PlyElement, PlyElementParseError

from vfbubbles.core.categories import BubbleKind
from vfbubbles.core.failures import CheckpointError

# re-exported for the modules that import it from here; the name's home is io.runfolder
from vfbubbles.io.runfolder import frame_name as frame_name

#: Per-vertex properties of a bubble PLY file, in file order: (name, PLY dtype, unit).
PLY_PROPERTIES = (
    ("x", "f4", "m"),
    ("y", "f4", "m"),
    ("z", "f4", "m"),
    ("vx", "f4", "m/s"),
    ("vy", "f4", "m/s"),
    ("vz", "f4", "m/s"),
    ("radius", "f4", "m"),
    ("volume", "f8", "m^3"),
    ("id", "u4", "1"),
    ("kind", "u1", "0 small, 1 medium"),
    ("age", "f4", "s"),
)


#: The process's file-creation mask, read once at import (``os.umask`` can only be read by
#: setting it): files written atomically get the mode ``open()`` would give them.
UMASK = os.umask(0)
os.umask(UMASK)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> str:
    """Write ``data`` to ``path`` through a temporary file in the same directory and a rename;
    returns the SHA-256 of ``data`` (hex), for the run folder's manifest."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~UMASK)  # mkstemp makes 0600; give what open() would
        os.replace(tmp, path)
        return hashlib.sha256(data).hexdigest()
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        if e.errno is not None and e.filename is None:  # a full disk fails on write: name the file
            raise OSError(e.errno, e.strerror, str(path)) from e
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez`` of ``arrays`` written atomically (:func:`atomic_write_bytes`): a killed run
    leaves the old file or the new one, never a partial one (no fsync: it guards against power
    loss only, and costs more than a frame's steps)."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def read_npz(path: str | os.PathLike, what: str = "file") -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file, read into memory.

    Raises:
        CheckpointError: it is truncated or corrupt; the message names ``what`` and ``path``.
        OSError: it cannot be read (missing, permission): its ``errno`` names the cause.
    """
    try:
        with np.load(path) as z:
            return {name: z[name] for name in z.files}
    except (ValueError, EOFError, zipfile.BadZipFile) as e:
        raise CheckpointError(f"truncated or corrupt {what} {path} ({e})") from None


def resume_checkpoint(
    out: Path, path: Path, key: str, expected: str, done: np.ndarray, mismatch: str
) -> dict[str, np.ndarray]:
    """The solver checkpoint ``path`` to continue the cache at ``out`` (holding the frames
    ``done``) from, checked: it exists and reads, its ``key`` array is ``expected`` and it stands
    at a frame the cache holds with every frame before it (a run killed between writing a frame
    and its checkpoint leaves the checkpoint one frame behind: the frame is rewritten
    identically). Else a ``ValueError`` that says which, ``mismatch`` naming what a wrong
    ``key`` means (e.g. ``"other solver parameters"``)."""
    if not path.is_file():
        raise ValueError(f"{out}: cannot resume: no solver checkpoint {path} (run without resume)")
    try:
        st = read_npz(path, "solver checkpoint")
    except CheckpointError as e:  # OS errors keep their errno
        raise CheckpointError(f"{out}: cannot resume: {e}; run without resume") from None
    if str(st.get(key)) != expected:
        raise ValueError(
            f"{out}: cannot resume: checkpoint {path} was written with {mismatch} "
            "(run without resume)"
        )
    at = int(st["frame_index"])
    if list(done[: at + 1]) != list(range(at + 1)):
        raise ValueError(
            f"{out}: cannot resume: checkpoint is at frame {at}, the cache holds frames "
            f"{list(done)[:3]}..{int(done.max())} (run without resume)"
        )
    return st


def sphere_radius(volume: np.ndarray) -> np.ndarray:
    """Radius of a sphere of the given volume, ``(3 V / (4 pi))^(1/3)``."""
    return np.cbrt(3.0 * np.asarray(volume) / (4.0 * np.pi))


def bubbles_ply_bytes(bubbles: dict[str, np.ndarray], time: float) -> bytes:
    """Binary little-endian PLY of one frame's bubbles (see ``PLY_PROPERTIES``).

    Args:
        bubbles: ``id`` (n,) int, ``x`` (n, 3) m, ``v`` (n, 3) m/s, ``volume`` (n,) m^3, ``kind``
            (n,) int, ``birth`` (n,) s.
        time: Time of the frame, s (the age is ``time - birth``).
    """
    time = float(time)  # a numpy scalar's repr ("np.float64(...)") would not read back
    n = int(bubbles["id"].shape[0])
    if n and int(bubbles["id"].max()) > np.iinfo(np.uint32).max:
        raise OverflowError("bubble ids beyond 2^32 - 1 do not fit the PLY 'uint' property")
    vertex = np.empty(n, dtype=[(name, dt) for name, dt, _ in PLY_PROPERTIES])
    for a, name in enumerate("xyz"):
        vertex[name] = bubbles["x"][:, a]
        vertex["v" + name] = bubbles["v"][:, a]
    vertex["radius"] = sphere_radius(bubbles["volume"])
    vertex["volume"] = bubbles["volume"]
    vertex["id"] = bubbles["id"]
    vertex["kind"] = bubbles["kind"]
    vertex["age"] = time - bubbles["birth"]
    comments = [
        "vfbubbles bubbles",
        f"time {time!r}",
        "kind " + " ".join(f"{k.value}={k.label}" for k in BubbleKind),
        "units " + " ".join(f"{name}:{unit.replace(' ', '_')}" for name, _, unit in PLY_PROPERTIES),
    ]
    buf = io.BytesIO()
    PlyData(
        [PlyElement.describe(vertex, "vertex")], text=False, byte_order="<", comments=comments
    ).write(buf)
    return buf.getvalue()


def write_bubbles_ply(path: str | os.PathLike, bubbles: dict[str, np.ndarray], time: float) -> str:
    """Write one frame's bubbles as PLY, atomically; returns the file's SHA-256 (hex)."""
    return atomic_write_bytes(path, bubbles_ply_bytes(bubbles, time))


def read_bubbles_ply(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], float]:
    """Read a bubble PLY file written by :func:`write_bubbles_ply`.

    Returns:
        ``(columns, time)``: every per-vertex property by name, and the frame time (s).
    """
    ply = PlyData.read(str(path))
    v = ply["vertex"].data
    return {name: np.asarray(v[name]) for name in v.dtype.names}, _comment_time(ply.comments)


#: The longest PLY header :func:`read_ply_time` reads (ours are under 1 kB).
MAX_HEADER_BYTES = 1 << 16


def read_ply_time(path: str | os.PathLike) -> float:
    """The frame time (s) of a bubble PLY file, from its header alone (nan when it names none).

    Raises:
        ValueError: the file has no PLY header within :data:`MAX_HEADER_BYTES`.
    """
    lines = _header_lines(path)
    return _comment_time([ln[len("comment ") :] for ln in lines if ln.startswith("comment ")])


def _header_lines(path: str | os.PathLike) -> list[str]:
    """The lines of a PLY file's header before ``end_header``.

    Raises:
        ValueError: the file has no PLY header within :data:`MAX_HEADER_BYTES`.
    """
    with open(path, "rb") as f:
        head = f.read(MAX_HEADER_BYTES)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise ValueError(f"{path}: not a PLY file (no header)")
    return head[:end].decode("ascii", "replace").splitlines()


def _comment_time(comments: Sequence[str]) -> float:
    """The time of a bubble PLY's ``time T`` comment (the last one), nan without one."""
    time = float("nan")
    for c in comments:
        if c.startswith("time "):
            time = float(c.split()[1])
    return time


class StatsCsv:
    """``stats.csv``, one row per frame, rewritten atomically after every row.

    Rewriting the whole (small) file keeps it valid at every moment, so a killed run leaves the
    rows of every finished frame.
    """

    def __init__(
        self, path: str | os.PathLike, columns: Sequence[str], rows: list[dict] | None = None
    ):
        self.path = Path(path)
        self.columns = tuple(columns)
        self.rows: list[dict] = list(rows or [])

    def append(self, row: dict) -> None:
        """Add one row and rewrite the file."""
        self.rows.append(row)
        self.write()

    def write(self) -> None:
        """Write the file from :attr:`rows`."""
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.columns, lineterminator="\n")
        w.writeheader()
        for r in self.rows:
            w.writerow({c: _fmt(r[c]) for c in self.columns})
        atomic_write_bytes(self.path, buf.getvalue().encode())

    @staticmethod
    def read(path: str | os.PathLike) -> list[dict[str, str]]:
        """The rows of a stats file as strings keyed by column."""
        with open(path, newline="") as f:
            return list(csv.DictReader(f))


def _fmt(value) -> str:
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return str(value)


#: Per-vertex id of the large bubble a vertex belongs to, in ``OUT/large/*.ply``
#: (``geometry.large``).
LARGE_ID_FIELD = "large_id"
#: Per-vertex fields that name the piece of a mesh a vertex belongs to (the foam's ``bubble_id``,
#: the large bubbles' ``large_id``: each piece has its own vertices). :func:`read_mesh_ply` gives
#: them per face as well, so a reader asking for the face's bubble gets it whether the file holds
#: it per vertex (as ours do: meshio 5 reads no PLY with per-face properties) or per face (older
#: files).
PIECE_FIELDS = ("bubble_id", LARGE_ID_FIELD)


def _uint_fields(fields: dict[str, np.ndarray] | None, n: int, what: str) -> dict[str, np.ndarray]:
    """``fields`` checked: each shape ``(n,)`` with values in the PLY ``uint`` range.

    Args:
        fields: Integer arrays by name, or None.
        n: The number of vertices or faces they belong to.
        what: ``"vertex"`` or ``"face"``, for messages.
    """
    fields = dict(fields or {})
    for name, a in fields.items():
        if np.shape(a) != (n,):
            raise ValueError(f"{what} field {name} has shape {np.shape(a)}, expected ({n},)")
        if len(a) and (np.min(a) < 0 or np.max(a) > np.iinfo(np.uint32).max):
            raise OverflowError(f"{what} field {name} has values outside the PLY 'uint' range")
    return fields


def mesh_ply_bytes(
    v: np.ndarray,
    f: np.ndarray,
    comment: str = "vfbubbles mesh",
    face_fields: dict[str, np.ndarray] | None = None,
    vertex_fields: dict[str, np.ndarray] | None = None,
) -> bytes:
    """Binary little-endian PLY of a triangle mesh, with optional per-vertex and per-face integer
    fields.

    Args:
        v: Vertices, shape (m, 3), m (stored as float32 ``x y z``).
        f: Triangles as vertex indices, shape (k, 3) (stored as an int32 ``vertex_indices`` list).
        comment: First header comment, saying what the mesh is.
        face_fields: Per-face integer properties by name, each shape (k,), values in
            [0, 2^32) (stored as PLY ``uint``). meshio 5 reads no PLY with a per-face property
            beside ``vertex_indices``: our outputs give per-vertex fields instead.
        vertex_fields: Per-vertex integer properties by name, each shape (m,), values in
            [0, 2^32) (stored as PLY ``uint``, as bubble ids are; e.g. ``bubble_id`` of a foam
            mesh, see :data:`PIECE_FIELDS`).

    Returns:
        The PLY file's bytes.
    """
    v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise ValueError(f"face indices must be in [0, {v.shape[0]}), got {f.min()}..{f.max()}")
    faces = _uint_fields(face_fields, f.shape[0], "face")
    points = _uint_fields(vertex_fields, v.shape[0], "vertex")
    vertex = np.empty(
        v.shape[0], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")] + [(n, "<u4") for n in points]
    )
    for a, name in enumerate("xyz"):
        vertex[name] = v[:, a]
    for name, a in points.items():
        vertex[name] = a
    # The bytes plyfile writes (tests/test_surfaces.py compares them), from packed records: plyfile
    # writes a list property row by row, 74 of the 105 ms a frame of the grid surfaces stage.
    face = np.empty(
        f.shape[0],
        dtype=[("count", "u1"), ("vertex_indices", "<i4", (3,))] + [(n, "<u4") for n in faces],
    )
    face["count"] = 3
    face["vertex_indices"] = f
    for name, a in faces.items():
        face[name] = a
    header = [
        "ply", "format binary_little_endian 1.0", f"comment {comment}", "comment units x:m y:m z:m",
        f"element vertex {v.shape[0]}", "property float x", "property float y", "property float z",
        *(f"property uint {n}" for n in points), f"element face {f.shape[0]}",
        "property list uchar int vertex_indices", *(f"property uint {n}" for n in faces),
        "end_header",
    ]  # fmt: skip
    return ("\n".join(header) + "\n").encode("ascii") + vertex.tobytes() + face.tobytes()


def write_mesh_ply(
    path: str | os.PathLike,
    v: np.ndarray,
    f: np.ndarray,
    comment: str = "vfbubbles mesh",
    face_fields: dict[str, np.ndarray] | None = None,
    vertex_fields: dict[str, np.ndarray] | None = None,
) -> str:
    """Write a triangle mesh as binary PLY, atomically (see :func:`mesh_ply_bytes`); returns
    the file's SHA-256 (hex)."""
    return atomic_write_bytes(path, mesh_ply_bytes(v, f, comment, face_fields, vertex_fields))


class MeshPly(NamedTuple):
    """A triangle mesh PLY as read back (:func:`read_mesh_ply_all`).

    Attributes:
        vertices: (m, 3) float64, m (the file's float32 values).
        faces: (k, 3) int64 vertex indices.
        vertex_fields: The scalar per-vertex properties other than ``x y z``, by name, (m,) each
            in the file's dtype.
        face_fields: The scalar per-face properties, by name, (k,) each in the file's dtype.
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_fields: dict[str, np.ndarray]
    face_fields: dict[str, np.ndarray]


def read_mesh_ply_all(path: str | os.PathLike) -> MeshPly:
    """Read a triangle mesh PLY (as :func:`write_mesh_ply` writes it) with every field as the
    file holds it (per vertex or per face).

    Raises:
        ValueError: a face that is not a triangle.
    """
    try:  # triangles read as a fixed-length list straight from the file
        ply = PlyData.read(str(path), known_list_len={"face": {"vertex_indices": 3}})
    except PlyElementParseError:
        raise ValueError(f"{path}: faces must be triangles") from None
    vd = ply["vertex"].data
    v = np.stack([vd["x"], vd["y"], vd["z"]], axis=1).astype(np.float64).reshape(-1, 3)
    vertex_fields = {
        n: np.asarray(vd[n])
        for n in vd.dtype.names
        if n not in ("x", "y", "z") and vd.dtype[n].shape == ()
    }
    if "face" not in ply:
        return MeshPly(v, np.zeros((0, 3), dtype=np.int64), vertex_fields, {})
    fd = ply["face"].data
    f = np.asarray(fd["vertex_indices"], dtype=np.int64).reshape(-1, 3)
    face_fields = {
        n: np.asarray(fd[n])
        for n in fd.dtype.names
        if n != "vertex_indices" and fd.dtype[n].shape == ()
    }
    return MeshPly(v, f, vertex_fields, face_fields)


def read_mesh_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Read a triangle mesh PLY (as :func:`write_mesh_ply` writes it).

    Returns:
        ``(vertices (m, 3) float64 m, faces (k, 3) int64, face fields by name)``, the fields
        being the scalar per-face properties and the :data:`PIECE_FIELDS` held per vertex,
        given per face (each face's value at its first vertex; e.g. the foam's ``bubble_id``).

    Raises:
        ValueError: a face that is not a triangle, or a piece field that differs between the
            vertices of a face.
    """
    mesh = read_mesh_ply_all(path)
    return mesh.vertices, mesh.faces, face_fields_with_pieces(mesh, path)


def mesh_field_names(path: str | os.PathLike) -> set[str]:
    """The names of the fields :func:`read_mesh_ply` gives per face, from the header alone: the
    face element's scalar properties and the :data:`PIECE_FIELDS` among the vertex element's
    (what a writer asks before it reads every frame, e.g. whether a foam has ``bubble_id``).

    Raises:
        ValueError: the file has no PLY header.
    """
    names, element = set(), None
    for line in _header_lines(path):
        words = line.split()
        if len(words) >= 2 and words[0] == "element":
            element = words[1]
        elif len(words) >= 3 and words[0] == "property" and words[1] != "list":
            if element == "face" or (element == "vertex" and words[-1] in PIECE_FIELDS):
                names.add(words[-1])
    return names


def face_fields_with_pieces(mesh: MeshPly, path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The face fields of ``mesh`` and its :data:`PIECE_FIELDS` held per vertex, given per face
    (:func:`piece_field_per_face`; a field the file holds per face is taken as it is).

    Args:
        mesh: A mesh read by :func:`read_mesh_ply_all`.
        path: The file it was read from, for messages.
    """
    fields = dict(mesh.face_fields)
    for name in PIECE_FIELDS:
        if name in mesh.vertex_fields and name not in fields:
            fields[name] = piece_field_per_face(mesh.vertex_fields[name], mesh.faces, path, name)
    return fields


def piece_field_per_face(
    values: np.ndarray, faces: np.ndarray, path: str | os.PathLike, name: str
) -> np.ndarray:
    """A per-vertex piece field (:data:`PIECE_FIELDS`) given per face.

    Args:
        values: The field per vertex, (m,).
        faces: (k, 3) vertex indices.
        path: The file it was read from, for the message.
        name: The field's name, for the message.

    Returns:
        (k,) the value at each face's vertices, in ``values``' dtype.

    Raises:
        ValueError: the three vertices of a face disagree (not a mesh of separate pieces).
    """
    at = values[faces] if len(faces) else np.zeros((0, 3), dtype=values.dtype)
    if np.any(at != at[:, :1]):
        bad = int(np.flatnonzero(np.any(at != at[:, :1], axis=1))[0])
        raise ValueError(f"{path}: vertex field {name} differs between the vertices of face {bad}")
    return at[:, 0].copy()


def vertex_field_from_faces(faces: np.ndarray, values: np.ndarray, n_vertices: int) -> np.ndarray:
    """A per-face piece field (the foam's owning ``bubble_id``) given per vertex: the writer's
    side of :func:`piece_field_per_face`.

    Args:
        faces: (k, 3) vertex indices.
        values: The field per face, (k,).
        n_vertices: The mesh's number of vertices, m.

    Returns:
        (m,) the value of the faces around each vertex, in ``values``' dtype.

    Raises:
        ValueError: a vertex lies on faces of different values, or on none (the pieces do not
            each have their own vertices).
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    values = np.asarray(values)
    out = np.zeros(n_vertices, dtype=values.dtype)
    seen = np.zeros(n_vertices, dtype=bool)
    flat, per = faces.reshape(-1), np.repeat(values, 3)
    out[flat] = per
    seen[flat] = True
    if not seen.all():
        raise ValueError(f"vertex {int(np.flatnonzero(~seen)[0])} is on no face")
    if np.any(out[flat] != per):
        raise ValueError("a vertex is shared by faces of different pieces")
    return out
