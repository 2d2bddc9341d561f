"""The domain and the obstacles of a run, kept in the run folder so they travel with it.

A run's pictures need the grid it ran on (the box they show) and its solid cells (the
obstacles drawn). Both used to come from reopening the source named in ``run.json``, which is
lost when the run folder is moved or the source deleted. They are kept in the run folder:

- ``run.json``'s ``"domain"``: :func:`domain_record` of the grid (origin and cell size as JSON
  numbers, which Python writes with ``repr`` and reads back to the same float64, the cell counts,
  the boundary kind of each face); :func:`grid_from_record` gives the grid back, exactly;
- ``OUT/obstacles.npy`` (:data:`OBSTACLES`): the solid cell mask of the first frame, a bool
  array of the grid's shape in numpy's ``.npy`` format (:func:`write_obstacles`,
  :func:`read_obstacles`). ``.npy`` rather than ``.npz``: ``np.save`` writes the same bytes for
  the same array, while a zip entry carries its time. No file means no solid cell.
"""

from __future__ import annotations

import io
import math
import os
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import numpy as np

from vfbubbles.core.failures import CheckpointError
from vfbubbles.core.frames import FACES, FrameError, UniformGrid
from vfbubbles.io.ply import atomic_write_bytes

__all__ = [
    "DOMAIN",
    "OBSTACLES",
    "domain_record",
    "grid_from_record",
    "read_obstacles",
    "write_obstacles",
]

#: The key of the domain record in ``run.json``.
DOMAIN = "domain"
#: The solid cell mask of a run, in its folder.
OBSTACLES = "obstacles.npy"
#: Dimensions of the grid and of its mask.
NDIM = 3
#: The first bytes of every ``.npy`` file (numpy's format, any version).
NPY_MAGIC = b"\x93NUMPY"


def domain_record(grid: UniformGrid) -> dict[str, Any]:
    """The grid as plain JSON values, for ``run.json``'s ``"domain"``.

    Args:
        grid: The run's grid (the source's, after any resampling).

    Returns:
        ``{"origin": [x, y, z], "cell_size": [dx, dy, dz], "shape": [nx, ny, nz],
        "boundary": {face: "wall" | "open"}}``: floats (m), ints and strings only, so
        ``json.dumps`` then ``json.loads`` and :func:`grid_from_record` give the same grid.
    """
    return {
        "origin": [float(x) for x in grid.origin],
        "cell_size": [float(x) for x in grid.cell_size],
        "shape": [int(n) for n in grid.shape],
        "boundary": {face: str(grid.boundary[face].value) for face in FACES},
    }


def _numbers(record: dict, key: str, kind: type, where: str) -> list:
    """``record[key]``: a list of ``NDIM`` numbers of ``kind`` (``bool`` is no number here)."""
    value = record.get(key)
    if (
        not isinstance(value, list)
        or len(value) != NDIM
        or any(isinstance(v, bool) or not isinstance(v, kind) for v in value)
    ):
        what = "integers" if kind is Integral else "numbers"
        raise FrameError(f"{where}: {key} must be a list of {NDIM} {what}, got {value!r}")
    return value


def grid_from_record(record: Any, where: str = DOMAIN) -> UniformGrid:
    """The grid of a :func:`domain_record` (as read back from JSON).

    Args:
        record: The record: ``origin``, ``cell_size`` (3 numbers each, m), ``shape`` (3 integers)
            and optionally ``boundary`` (face -> ``"wall"`` / ``"open"``; walls when absent).
        where: What the record is, for messages (e.g. ``"OUT/run.json: domain"``).

    Returns:
        The ``UniformGrid``, equal to the one recorded.

    Raises:
        FrameError: A field missing or of the wrong kind, or values the grid refuses.
    """
    if not isinstance(record, dict):
        raise FrameError(
            f"{where}: expected an object with origin, cell_size, shape, got {record!r}"
        )
    origin = _numbers(record, "origin", Real, where)
    size = _numbers(record, "cell_size", Real, where)
    shape = _numbers(record, "shape", Integral, where)
    boundary = record.get("boundary", {})
    if not isinstance(boundary, dict):
        raise FrameError(f"{where}: boundary must be an object face -> kind, got {boundary!r}")
    if not all(math.isfinite(v) for v in (*origin, *size)):
        raise FrameError(f"{where}: origin and cell_size must be finite, got {origin}, {size}")
    try:
        return UniformGrid(origin=origin, cell_size=size, shape=tuple(shape), boundary=boundary)
    except FrameError as e:  # "grid: ...": say which record
        raise FrameError(f"{where}: {e}") from None


def write_obstacles(out: str | os.PathLike, cell_solid: np.ndarray | None) -> Path | None:
    """Write a run's solid cell mask to ``out/obstacles.npy`` atomically, or remove a stale one.

    Args:
        out: The run folder.
        cell_solid: Solid flag per cell, (nx, ny, nz) (any dtype; nonzero is solid), or None.

    Returns:
        The file written; None when there is no solid cell (nothing is written, and an
        ``obstacles.npy`` of an earlier run is removed, so it cannot be taken for this run's).

    Raises:
        ValueError: ``cell_solid`` is not 3-D.
    """
    path = Path(out) / OBSTACLES
    solid = None if cell_solid is None else np.ascontiguousarray(cell_solid, dtype=bool)
    if solid is not None and solid.ndim != NDIM:  # C order above: the same header every time
        raise ValueError(f"{path}: cell_solid must be {NDIM}-D (nx, ny, nz), got {solid.shape}")
    if solid is None or not solid.any():
        path.unlink(missing_ok=True)
        return None
    buf = io.BytesIO()
    np.save(buf, solid, allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())
    return path


def read_obstacles(
    out: str | os.PathLike, shape: tuple[int, int, int] | None = None
) -> np.ndarray | None:
    """The solid cell mask of a run (:func:`write_obstacles`).

    Args:
        out: The run folder.
        shape: The grid's cell counts the mask must have; any 3-D shape when None.

    Returns:
        The bool mask, or None when there is no ``out/obstacles.npy`` (no solid cell).

    Raises:
        CheckpointError: The file cannot be read as a ``.npy`` array (truncated, corrupt), or is
            not a bool array of ``shape``; the message names the file and what was expected.
    """
    path = Path(out) / OBSTACLES
    want = f"a bool array of shape {tuple(shape)}" if shape is not None else "a 3-D bool array"
    hint = "delete it to render without obstacles, or rerun"
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as e:
        raise CheckpointError(f"{path}: cannot be read ({e}); expected {want}; {hint}") from None
    if not data.startswith(NPY_MAGIC):  # else np.load guesses a pickle or a zip from the bytes
        raise CheckpointError(f"{path}: not a .npy file; expected {want}; {hint}")
    try:
        solid = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, EOFError) as e:  # truncated header or data: numpy says which
        msg = f"{path}: not a readable .npy file ({e}); expected {want}; {hint}"
        raise CheckpointError(msg) from None
    ok = (
        solid.dtype == np.bool_
        and solid.ndim == NDIM
        and (shape is None or solid.shape == tuple(shape))
    )
    if not ok:
        got = f"{solid.dtype} array of shape {solid.shape}"
        raise CheckpointError(f"{path}: holds a {got}, expected {want}; {hint}")
    return solid
