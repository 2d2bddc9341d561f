"""What a run folder gives the pictures: bubble files, the inputs of a frame, domain and obstacles.

The names of the folder are those of :mod:`vfbubbles.io.runfolder`:

- :func:`bubble_files`: the bubble frame files of a run, by index;
- :func:`frame_inputs`: the bubble, surface, foam and large-bubble files of one frame;
- :func:`bubble_extent`: the box around the bubbles of some frames (when no domain is known);
- :func:`domain_of_run`, :func:`obstacles_of_run`: the grid and the solid cells of the run, from
  the run folder itself (``run.json``'s ``domain`` and ``obstacles.npy``, see
  :mod:`vfbubbles.io.run_domain`), so a moved run folder keeps them; for runs that did not record
  them, from the source the run was made from (``run.json``'s ``source``, a relative path being
  relative to the run folder), when it is still there;
- :func:`domain_box`: the box the pictures show.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from vfbubbles.core.frames import FrameError, UniformGrid
from vfbubbles.io.ply import LARGE_ID_FIELD, read_bubbles_ply, read_mesh_ply
from vfbubbles.io.run_domain import DOMAIN, grid_from_record, read_obstacles
from vfbubbles.io.runfolder import (
    BUBBLES,
    FOAM,
    LARGE,
    RUN_JSON,
    SURFACES,
    frame_files,
    frame_name,
)

log = logging.getLogger("vfbubbles")

#: Extension of the per-frame mesh and bubble files, and of the pictures.
PLY = "ply"
PNG = "png"
#: Padding of the bubbles' box, as a fraction of its side.
EXTENT_PAD = 0.02


def bubble_files(out_dir: str | os.PathLike) -> list[tuple[int, Path]]:
    """``(index, path)`` of every ``OUT/bubbles/frame_NNNNNN.ply``, by index.

    Raises:
        FileNotFoundError: there is no bubble folder.
    """
    folder = Path(out_dir) / BUBBLES
    if not folder.is_dir():
        raise FileNotFoundError(f"no bubble folder {folder} (expected {BUBBLES}/frame_NNNNNN.ply)")
    return frame_files(folder, PLY)


def frame_inputs(out_dir: Path, index: int) -> dict[str, Path]:
    """The input files of one frame that exist, by folder: ``BUBBLES``, ``SURFACES``, ``FOAM``,
    ``LARGE``.

    Args:
        out_dir: Run folder.
        index: Frame index.

    Returns:
        ``{folder name: path}`` of those of ``OUT/<folder>/frame_NNNNNN.ply`` that are files.
    """
    name = frame_name(index, PLY)
    found = {}
    for folder in (BUBBLES, SURFACES, FOAM, LARGE):
        p = out_dir / folder / name
        if p.is_file():
            found[folder] = p
    return found


def frame_up_to_date(picture: Path, out_dir: Path, index: int) -> bool:
    """Whether ``picture`` exists and is at least as new as every input file of frame ``index``
    (:func:`frame_inputs`) of the run folder ``out_dir``."""
    try:
        t = picture.stat().st_mtime_ns
        return all(t >= p.stat().st_mtime_ns for p in frame_inputs(out_dir, index).values())
    except FileNotFoundError:
        return False


class FrameFiles(NamedTuple):
    """One frame of a run folder as the renderers read it (:func:`read_frame`).

    Attributes:
        bubbles: The bubble file's columns (:func:`vfbubbles.io.ply.read_bubbles_ply`).
        time: The frame's time, s.
        surface: The liquid surface ``(vertices (m, 3) m, faces (k, 3))``, or None.
        foam: The foam ``(vertices, faces, bubble_id per face)``, or None (no file, or one
            without ``bubble_id``: its bubbles are drawn as spheres).
        large: The large bubbles ``(vertices, faces, large_id per face)``, or None (no file);
            the liquid surface's cavities, turned to face out of the gas.
    """

    bubbles: dict[str, np.ndarray]
    time: float
    surface: tuple[np.ndarray, np.ndarray] | None
    foam: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    large: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def read_frame(out_dir: Path, index: int, what: str) -> FrameFiles:
    """The bubbles, liquid surface and foam of frame ``index`` of a run folder.

    Args:
        out_dir: Run folder.
        index: Frame index (``OUT/bubbles/frame_NNNNNN.ply`` must exist).
        what: Who reads it (``"render"``, ``"final render"``), the start of messages.

    Raises:
        FileNotFoundError: the frame has no bubble file.
    """
    files = frame_inputs(out_dir, index)
    if BUBBLES not in files:
        raise FileNotFoundError(
            f"{what}: no bubble file {out_dir / BUBBLES / frame_name(index, PLY)}"
        )
    cols, time = read_bubbles_ply(files[BUBBLES])
    surface = foam = None
    if SURFACES in files:
        v, f, _ = read_mesh_ply(files[SURFACES])
        surface = (v, f)
    if FOAM in files:
        v, f, fields = read_mesh_ply(files[FOAM])
        owner = fields.get("bubble_id")
        if owner is None:
            log.warning("%s: %s has no bubble_id; its bubbles are drawn as spheres", what,
                        files[FOAM])  # fmt: skip
        else:
            foam = (v, f, np.asarray(owner).reshape(-1))
    large = None
    if LARGE in files:
        v, f, fields = read_mesh_ply(files[LARGE])  # large_id per face (io.ply.PIECE_FIELDS)
        owner = fields.get(LARGE_ID_FIELD)
        owner = np.zeros(len(f), np.int64) if owner is None else np.asarray(owner, np.int64)
        large = (v, f, owner.reshape(-1))
    return FrameFiles(cols, time, surface, foam, large)


def bubble_extent(plys: list[Path]) -> tuple[np.ndarray, np.ndarray]:
    """Box around the bubbles (centre +- radius) of all ``plys``, padded by ``EXTENT_PAD``.

    Args:
        plys: Bubble files (``io.ply.write_bubbles_ply``).

    Returns:
        ``(lo, hi)``, (3,) float64, m; the unit box when there is no bubble at all.
    """
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for p in plys:
        cols, _ = read_bubbles_ply(p)
        if cols["x"].size == 0:
            continue
        pos = np.column_stack([cols["x"], cols["y"], cols["z"]]).astype(np.float64)
        r = cols["radius"].astype(np.float64)[:, None]
        lo = np.minimum(lo, (pos - r).min(axis=0))
        hi = np.maximum(hi, (pos + r).max(axis=0))
    if not np.all(np.isfinite(lo)):  # no bubble at all
        return np.zeros(3), np.ones(3)
    span = hi - lo
    pad = np.where(span > 0, EXTENT_PAD * span, 0.5 * max(float(span.max()), 1e-3))
    return lo - pad, hi + pad


def _run_record(out_dir: Path) -> dict[str, Any]:
    """``OUT/run.json`` read; empty when it is missing or unreadable (a run without a record)."""
    try:
        run = json.loads((out_dir / RUN_JSON).read_text())
    except (OSError, ValueError):
        return {}
    return run if isinstance(run, dict) else {}


def _recorded_grid(out_dir: Path, run: dict[str, Any]) -> UniformGrid | None:
    """The grid of ``run.json``'s ``domain``; None when the run did not record one.

    Raises:
        FrameError: The record is malformed (the message names ``run.json``).
    """
    record = run.get(DOMAIN)
    return None if record is None else grid_from_record(record, f"{out_dir / RUN_JSON}: {DOMAIN}")


def _run_source(out_dir: Path, run: dict[str, Any]):
    """The source of a run (``run.json``'s ``source``), opened; None when it is not there.

    A relative ``source`` is relative to the run folder (a scene run's ``flow.zarr``), not to the
    working directory, so it is found wherever the run folder lies.
    """
    from vfbubbles.io.cache import FrameCache, is_cache
    from vfbubbles.io.readers import open_source

    source = run.get("source")
    if not isinstance(source, str) or not source:
        return None
    path = out_dir / source  # an absolute source stays as it is
    try:
        return FrameCache.open(path) if is_cache(path) else open_source(path)
    except (FrameError, OSError, ValueError) as e:
        log.warning("render: cannot open the run's source %s (%s); no obstacles or domain", path, e)
        return None


def domain_of_run(out_dir: str | os.PathLike) -> UniformGrid | None:
    """The grid a run was made on: ``run.json``'s ``domain`` when recorded, else the grid of the
    source it names, when that is still there (None otherwise).

    Raises:
        FrameError: ``run.json``'s ``domain`` is malformed.
    """
    out = Path(out_dir)
    run = _run_record(out)
    grid = _recorded_grid(out, run)
    if grid is not None:
        return grid
    src = _run_source(out, run)
    return None if src is None else getattr(src, "grid", None)


def obstacles_of_run(out_dir: str | os.PathLike) -> tuple[UniformGrid, np.ndarray] | None:
    """The solid cells of a run (first frame), for the ``obstacles`` of
    :func:`vfbubbles.viz.render.render_frames`.

    A run that recorded its ``domain`` in ``run.json`` keeps its solid cells in
    ``OUT/obstacles.npy`` (none there: no solid cell), so the answer does not depend on where the
    run folder lies or whether its source still exists. Older runs: the source's first frame.

    Args:
        out_dir: Run folder holding ``run.json``.

    Returns:
        ``(grid, cell_solid)`` (bool ``grid.shape``), or None when there is no solid cell, or
        the run recorded no domain and its source is gone or has no grid.

    Raises:
        FrameError: ``run.json``'s ``domain`` is malformed.
        CheckpointError: ``obstacles.npy`` is corrupt or not a bool mask of the grid's shape.
    """
    out = Path(out_dir)
    run = _run_record(out)
    grid = _recorded_grid(out, run)
    if grid is not None:
        solid = read_obstacles(out, grid.shape)
        return None if solid is None or not solid.any() else (grid, solid)
    src = _run_source(out, run)
    grid = None if src is None else getattr(src, "grid", None)
    if grid is None or getattr(src, "kind", "grid") != "grid":  # particle data: no solid cells
        return None
    try:
        indices = np.asarray(src.indices)
        solid = src.frame(int(indices[0])).cell_solid if indices.size else None
    except (AttributeError, IndexError, OSError, ValueError) as e:
        log.warning("render: cannot read the solid cells of the run's source (%s)", e)
        return None
    if solid is None or not np.any(solid):
        return None
    return grid, np.asarray(solid, dtype=bool)


def domain_box(
    out_dir: Path,
    domain: UniformGrid | tuple[Sequence[float], Sequence[float]] | None,
    obstacles: Any,
    plys: list[Path],
) -> tuple[np.ndarray, np.ndarray]:
    """The domain box of the pictures: the first of these that is known.

    Args:
        out_dir: Run folder (:func:`domain_of_run`: its recorded domain, else its source's grid).
        domain: A grid or ``(lo, hi)`` (m), or None.
        obstacles: ``(grid, bool cell mask)`` (the grid is the domain) or a pyvista mesh (its
            bounds widen the bubbles' box), or None.
        plys: Bubble files whose bubbles' box (:func:`bubble_extent`) is the last resort.

    Returns:
        ``(lo, hi)``: lower and upper corner, (3,) float64, m: ``domain``, else the obstacles'
        grid, else the run's grid (:func:`domain_of_run`), else the box around the bubbles (and an
        obstacle mesh).
    """
    if isinstance(domain, UniformGrid):
        return domain.origin.copy(), domain.upper
    if domain is not None:
        lo, hi = (np.asarray(a, dtype=np.float64).reshape(3) for a in domain)
        if not np.all(hi > lo):
            raise ValueError(f"render: domain upper corner {hi} must be above the lower {lo}")
        return lo, hi
    if (
        isinstance(obstacles, tuple)
        and len(obstacles) == 2
        and isinstance(obstacles[0], UniformGrid)
    ):
        return obstacles[0].origin.copy(), obstacles[0].upper
    grid = domain_of_run(out_dir)
    if grid is not None:
        return grid.origin.copy(), grid.upper
    lo, hi = bubble_extent(plys)
    bounds = getattr(obstacles, "bounds", None)
    if bounds is not None and getattr(obstacles, "n_points", 0):
        b = np.asarray(bounds, dtype=np.float64)
        lo, hi = np.minimum(lo, b[0::2]), np.maximum(hi, b[1::2])
    return lo, hi
