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

from vfbubbles.solvers.driver import FRAME_INDEX, Checkpoint, open_cache, run_frames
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
    attrs = {
        "solver": "vfbubbles.gridsolver",
        "fps": fps,
        "steps_per_frame": int(steps_per_frame),
        "params": params.to_dict(),
    }
    summary: dict[str, list] = {key: [] for key in SUMMARY_KEYS}
    checkpoint = Checkpoint(
        checkpoint_path(out), "identity", ident, "other parameters, fps or steps per frame"
    )
    state = checkpoint.load(out, resume)
    first = 0
    if state is not None:
        solver.load_state(state)
        summary = {key: state[f"summary_{key}"].tolist() for key in SUMMARY_KEYS}
        for key in ("steps", "cg_iterations"):
            summary[key] = [int(v) for v in summary[key]]
        first = int(state[FRAME_INDEX]) + 1
    writer = open_cache(out, resume, kind="grid", phases=solver.phases,
                        grid=solver.grid, attrs=attrs)  # fmt: skip
    reports: list = []
    clock = [_time.perf_counter()]  # start of the frame being made, s

    def advance(i: int, t_end: float) -> None:
        clock[0] = _time.perf_counter()
        reports[:] = solver.advance_to(t_end, int(steps_per_frame))

    def after(i: int) -> dict[str, np.ndarray]:
        # frame 0 had no advance: no reports, so its sums are 0 and its time the solver's 0
        gas_in = sum(r.gas_in for r in reports)
        gas_out = sum(r.gas_out for r in reports)
        clipped = sum(r.clipped for r in reports)
        _append(summary, solver.time, gas_in, gas_out, solver.gas_volume(), clipped, reports,
                _time.perf_counter() - clock[0])  # fmt: skip
        return {
            f"summary_{key}": np.asarray(summary[key], dtype=np.float64) for key in SUMMARY_KEYS
        }

    with writer:
        run_frames(solver, writer, checkpoint, n_frames, fps, first, advance, after, progress)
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
