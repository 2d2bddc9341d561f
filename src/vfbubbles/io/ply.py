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
    time = float("nan")
    for c in ply.comments:
        if c.startswith("time "):
            time = float(c.split()[1])
    return {name: np.asarray(v[name]) for name in v.dtype.names}, time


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


def mesh_ply_bytes(
    v: np.ndarray,
    f: np.ndarray,
    comment: str = "vfbubbles mesh",
    face_fields: dict[str, np.ndarray] | None = None,
) -> bytes:
    """Binary little-endian PLY of a triangle mesh, with optional per-face integer fields.

    Args:
        v: Vertices, shape (m, 3), m (stored as float32 ``x y z``).
        f: Triangles as vertex indices, shape (k, 3) (stored as an int32 ``vertex_indices`` list).
        comment: First header comment, saying what the mesh is.
        face_fields: Per-face integer properties by name, each shape (k,), values in
            [0, 2^32) (stored as PLY ``uint``, as bubble ids are; e.g. ``bubble_id`` of a foam
            mesh).

    Returns:
        The PLY file's bytes.
    """
    v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise ValueError(f"face indices must be in [0, {v.shape[0]}), got {f.min()}..{f.max()}")
    fields = dict(face_fields or {})
    for name, a in fields.items():
        if np.shape(a) != (f.shape[0],):
            raise ValueError(f"face field {name} has shape {np.shape(a)}, expected ({len(f)},)")
        if len(a) and (np.min(a) < 0 or np.max(a) > np.iinfo(np.uint32).max):
            raise OverflowError(f"face field {name} has values outside the PLY 'uint' range")
    vertex = np.empty(v.shape[0], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    for a, name in enumerate("xyz"):
        vertex[name] = v[:, a]
    face = np.empty(
        f.shape[0], dtype=[("vertex_indices", "<i4", (3,))] + [(n, "<u4") for n in fields]
    )
    face["vertex_indices"] = f
    for name, a in fields.items():
        face[name] = a
    buf = io.BytesIO()
    PlyData(
        [PlyElement.describe(vertex, "vertex"), PlyElement.describe(face, "face")],
        text=False,
        byte_order="<",
        comments=[comment, "units x:m y:m z:m"],
    ).write(buf)
    return buf.getvalue()


def write_mesh_ply(
    path: str | os.PathLike,
    v: np.ndarray,
    f: np.ndarray,
    comment: str = "vfbubbles mesh",
    face_fields: dict[str, np.ndarray] | None = None,
) -> str:
    """Write a triangle mesh as binary PLY, atomically (see :func:`mesh_ply_bytes`); returns
    the file's SHA-256 (hex)."""
    return atomic_write_bytes(path, mesh_ply_bytes(v, f, comment, face_fields))


def read_mesh_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Read a triangle mesh PLY (as :func:`write_mesh_ply` writes it).

    Returns:
        ``(vertices (m, 3) float64 m, faces (k, 3) int64, face fields by name)``, the fields
        being the scalar per-face properties (e.g. the foam's ``bubble_id``).

    Raises:
        ValueError: a face that is not a triangle.
    """
    try:  # triangles read as a fixed-length list straight from the file
        ply = PlyData.read(str(path), known_list_len={"face": {"vertex_indices": 3}})
    except PlyElementParseError:
        raise ValueError(f"{path}: faces must be triangles") from None
    vd = ply["vertex"].data
    v = np.stack([vd["x"], vd["y"], vd["z"]], axis=1).astype(np.float64).reshape(-1, 3)
    if "face" not in ply:
        return v, np.zeros((0, 3), dtype=np.int64), {}
    fd = ply["face"].data
    f = np.asarray(fd["vertex_indices"], dtype=np.int64).reshape(-1, 3)
    fields = {
        n: np.asarray(fd[n])
        for n in fd.dtype.names
        if n != "vertex_indices" and fd.dtype[n].shape == ()
    }
    return v, f, fields
