"""What a run folder gives the pictures: bubble files, the inputs of a frame, domain and obstacles.

The names of the folder are those of :mod:`vfbubbles.io.runfolder`:

- :func:`bubble_files`: the bubble frame files of a run, by index;
- :func:`frame_inputs`: the bubble, surface and foam files of one frame;
- :func:`bubble_extent`: the box around the bubbles of some frames (when no domain is known);
- :func:`domain_of_run`, :func:`obstacles_of_run`: the grid and the solid cells of the source the
  run was made from (``run.json``), when it is still there;
- :func:`domain_box`: the box the pictures show.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vfbubbles.core.frames import FrameError, UniformGrid
from vfbubbles.io.ply import read_bubbles_ply
from vfbubbles.io.runfolder import (
    BUBBLES,
    FOAM,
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
    """The input files of one frame that exist, by folder: ``BUBBLES``, ``SURFACES``, ``FOAM``.

    Args:
        out_dir: Run folder.
        index: Frame index.

    Returns:
        ``{folder name: path}`` of those of ``OUT/<folder>/frame_NNNNNN.ply`` that are files.
    """
    name = frame_name(index, PLY)
    found = {}
    for folder in (BUBBLES, SURFACES, FOAM):
        p = out_dir / folder / name
        if p.is_file():
            found[folder] = p
    return found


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


def _run_source(out_dir: Path):
    """The source of a run (``run.json``'s ``source``), opened; None when it is not there."""
    from vfbubbles.io.cache import FrameCache, is_cache
    from vfbubbles.io.readers import open_source

    try:
        source = json.loads((out_dir / RUN_JSON).read_text())["source"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    try:
        return FrameCache.open(source) if is_cache(source) else open_source(source)
    except (FrameError, OSError, ValueError) as e:
        log.warning(
            "render: cannot open the run's source %s (%s); no obstacles or domain", source, e
        )
        return None


def domain_of_run(out_dir: str | os.PathLike) -> UniformGrid | None:
    """The grid of the source a run was made from (``OUT/run.json``), when it is still there."""
    src = _run_source(Path(out_dir))
    return None if src is None else getattr(src, "grid", None)


def obstacles_of_run(out_dir: str | os.PathLike) -> tuple[UniformGrid, np.ndarray] | None:
    """The solid cells of a run's source (first frame), for the ``obstacles`` of
    :func:`vfbubbles.viz.render.render_frames`.

    Args:
        out_dir: Run folder holding ``run.json``.

    Returns:
        ``(grid, cell_solid)`` (bool ``grid.shape``), or None when the source is gone, has no grid
        or no solid cell.
    """
    src = _run_source(Path(out_dir))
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
        out_dir: Run folder (its ``run.json`` names the source, whose grid is the domain).
        domain: A grid or ``(lo, hi)`` (m), or None.
        obstacles: ``(grid, bool cell mask)`` (the grid is the domain) or a pyvista mesh (its
            bounds widen the bubbles' box), or None.
        plys: Bubble files whose bubbles' box (:func:`bubble_extent`) is the last resort.

    Returns:
        ``(lo, hi)``: lower and upper corner, (3,) float64, m: ``domain``, else the obstacles'
        grid, else the run's source grid, else the box around the bubbles (and an obstacle mesh).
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
