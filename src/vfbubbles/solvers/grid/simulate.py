"""Run the grid solver into a frame cache, with per-frame checkpoints for resuming.

Frame ``i`` is the state at ``t = i / fps`` (frame 0 the initial state). After each frame the
solver state is saved to ``<out parent>/.state/<out name>.gridsolver.npz`` (written to a
temporary file, then renamed into place), with the parameters, the frame index and the summary
so far. ``resume=True`` continues after the checkpoint's frame in an existing cache whose checkpoint
matches (same parameters, fps and steps per frame; the checkpoint is at the cache's last frame,
or one behind it after a kill between the two writes); the continuation is the same, to the
byte, as the uninterrupted run.
"""

from __future__ import annotations

import json
import os
import time as _time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vfbubbles.io.cache import CacheWriter, FrameCache, is_cache
from vfbubbles.io.ply import atomic_write_npz, resume_checkpoint
from vfbubbles.solvers.grid.params import GridSolverParams
from vfbubbles.solvers.grid.solver import GridSolver

SUMMARY_KEYS = (
    "time",
    "gas_in",
    "gas_out",
    "gas_volume",
    "clipped",
    "steps",
    "max_divergence",
    "cg_iterations",
    "frame_wall_s",
)


def checkpoint_path(out: str | os.PathLike) -> Path:
    """Where ``simulate_grid`` keeps the solver state of the cache at ``out``."""
    out = Path(out)
    return out.parent / ".state" / f"{out.name}.gridsolver.npz"


def _identity(params: GridSolverParams, fps: float, steps_per_frame: int) -> str:
    return json.dumps(
        {"params": params.to_dict(), "fps": fps, "steps_per_frame": steps_per_frame},
        sort_keys=True,
    )


def _save_checkpoint(path: Path, solver: GridSolver, index: int, ident: str, summary) -> None:
    arrays = solver.state()
    arrays["frame_index"] = np.array(index)
    arrays["identity"] = np.array(ident)
    for key in SUMMARY_KEYS:
        arrays[f"summary_{key}"] = np.asarray(summary[key], dtype=np.float64)
    atomic_write_npz(path, arrays)


def simulate_grid(
    params: GridSolverParams,
    out: str | Path,
    n_frames: int,
    fps: float,
    steps_per_frame: int,
    progress: Callable[[int, int], None] | None = None,
    resume: bool = False,
) -> dict:
    """Simulate and write a grid frame cache (``kind="grid"``) at ``out``.

    Args:
        params: The scene's solver parameters.
        out: Cache directory (replaced unless resuming).
        n_frames: Frames to write, 0..n_frames-1 at ``t = i / fps``; >= 1.
        fps: Frames per second of simulated time, > 0.
        steps_per_frame: Fewest solver steps per frame (more where the CFL limit demands).
        progress: Called as ``progress(frames done, n_frames)`` after every frame.
        resume: Continue an existing cache at ``out`` with the same parameters.

    Returns:
        Summary: ``n_frames``, ``resumed_from`` (first frame computed here), ``wall_s`` (this
        call), ``grid_shape``, and per frame lists (index = frame): ``time`` (s), ``gas_in`` and
        ``gas_out`` (m^3 through the boundary since the previous frame), ``gas_volume`` (m^3 in
        the domain), ``clipped`` (m^3), ``steps``, ``max_divergence`` (largest ``|div j| dt``
        of the frame's steps), ``cg_iterations`` (total) and ``frame_wall_s`` (s, solver and
        writing).

    Raises:
        ValueError: Bad counts, or ``resume`` with a checkpoint that does not match.
    """
    if isinstance(n_frames, bool) or int(n_frames) != n_frames or n_frames < 1:
        raise ValueError(f"simulate_grid: n_frames = {n_frames!r}, expected an integer >= 1")
    if not (isinstance(fps, int | float) and fps > 0 and np.isfinite(fps)):
        raise ValueError(f"simulate_grid: fps = {fps!r}, expected a number > 0")
    if int(steps_per_frame) != steps_per_frame or steps_per_frame < 1:
        raise ValueError(
            f"simulate_grid: steps_per_frame = {steps_per_frame!r}, expected an integer >= 1"
        )
    t_start = _time.perf_counter()
    out = Path(out)
    fps = float(fps)
    ident = _identity(params, fps, int(steps_per_frame))
    solver = GridSolver(params)
    ckpt = checkpoint_path(out)
    attrs = {
        "solver": "vfbubbles.gridsolver",
        "fps": fps,
        "steps_per_frame": int(steps_per_frame),
        "params": params.to_dict(),
    }
    summary: dict[str, list] = {key: [] for key in SUMMARY_KEYS}
    first = 0
    if resume and is_cache(out):
        # the checkpoint is checked before the writer opens the cache (and merges its attrs)
        done = FrameCache.open(out).indices
        if len(done):
            state = resume_checkpoint(
                out,
                ckpt,
                "identity",
                ident,
                np.asarray(done),
                "other parameters, fps or steps per frame",
            )
            at = int(state["frame_index"])
            solver.load_state(state)
            summary = {key: state[f"summary_{key}"].tolist() for key in SUMMARY_KEYS}
            for key in ("steps", "cg_iterations"):
                summary[key] = [int(v) for v in summary[key]]
            first = at + 1
        writer = CacheWriter(out, kind="grid", phases=solver.phases, grid=solver.grid, attrs=attrs)
    else:
        writer = CacheWriter(
            out, kind="grid", phases=solver.phases, grid=solver.grid, attrs=attrs, overwrite=True
        )
    with writer:
        if first == 0:
            t0 = _time.perf_counter()
            writer.write(0, solver.frame(0.0))
            _append(summary, 0.0, 0.0, 0.0, solver.gas_volume(), 0.0, [], _time.perf_counter() - t0)
            _save_checkpoint(ckpt, solver, 0, ident, summary)
            first = 1
            if progress:
                progress(1, n_frames)
        for i in range(first, n_frames):
            t0 = _time.perf_counter()
            t_end = i / fps
            reports = solver.advance_to(t_end, int(steps_per_frame))
            writer.write(i, solver.frame(t_end))
            _append(
                summary,
                t_end,
                sum(r.gas_in for r in reports),
                sum(r.gas_out for r in reports),
                solver.gas_volume(),
                sum(r.clipped for r in reports),
                reports,
                _time.perf_counter() - t0,
            )
            _save_checkpoint(ckpt, solver, i, ident, summary)
            if progress:
                progress(i + 1, n_frames)
    result: dict = {
        "n_frames": int(n_frames),
        "resumed_from": int(first) if resume else 0,
        "wall_s": _time.perf_counter() - t_start,
        "grid_shape": list(solver.domain.shape),
    }
    result.update({key: list(summary[key][:n_frames]) for key in SUMMARY_KEYS})
    return result


def _append(summary, t, vin, vout, vol, clipped, reports, wall) -> None:
    summary["time"].append(float(t))
    summary["gas_in"].append(float(vin))
    summary["gas_out"].append(float(vout))
    summary["gas_volume"].append(float(vol))
    summary["clipped"].append(float(clipped))
    summary["steps"].append(len(reports))
    summary["max_divergence"].append(max((r.max_divergence for r in reports), default=0.0))
    summary["cg_iterations"].append(sum(r.cg_iterations for r in reports))
    summary["frame_wall_s"].append(float(wall))
