"""Run the SPH solver and write its frames to a particle cache, with resume."""

from __future__ import annotations

import os
import time as _time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import ParticleFrame, UniformGrid
from vfbubbles.core.phases import Phases
from vfbubbles.solvers.driver import FRAME_INDEX, Checkpoint, open_cache, run_frames
from vfbubbles.solvers.sph.params import SphParams
from vfbubbles.solvers.sph.solver import SphSolver


def checkpoint_path(out: str | os.PathLike) -> Path:
    """Where ``simulate_sph`` keeps the solver state of the cache at ``out`` (beside it, as the
    grid solver's: ``<out parent>/.state/<out name>.sphsolver.npz``)."""
    out = Path(out)
    return out.parent / ".state" / f"{out.name}.sphsolver.npz"


def phases_of(params: SphParams) -> Phases:
    """The cache's ``Phases`` for ``params``."""
    ph = params.phases
    return Phases(ph.names, np.asarray(ph.rest_density, dtype=np.float64), params.gas_index)


def domain_grid(params: SphParams) -> UniformGrid:
    """A ``UniformGrid`` of the domain box with cells of about the kernel support."""
    lo = np.asarray(params.domain.lo, dtype=np.float64)
    ext = np.asarray(params.domain.hi, dtype=np.float64) - lo
    shape = tuple(int(v) for v in np.maximum(np.round(ext / params.support), 1))
    return UniformGrid(lo, ext / np.asarray(shape), shape)


def simulate_sph(
    params: SphParams,
    out: str | os.PathLike,
    n_frames: int,
    fps: float,
    progress: Callable[[int, int], None] | None = None,
    resume: bool = False,
    on_step: Callable[[ParticleFrame], None] | None = None,
    on_step_interval: float = 0.0,
) -> dict:
    """Simulate and write frames ``0 .. n_frames - 1`` (frame i at ``t = i / fps``) to ``out``.

    Frame 0 is the initial state. After each frame the solver state is checkpointed atomically
    (:func:`checkpoint_path`, temp file then ``os.replace``); with ``resume`` and identical
    params the run continues after the last checkpointed frame, giving the same frames as an
    uninterrupted run. Without ``resume`` an existing cache at ``out`` is replaced.

    Args:
        params: Solver parameters.
        out: Cache directory.
        n_frames: Number of frames (>= 1).
        fps: Frames per second, 1/s.
        progress: Optional ``progress(frames_done, n_frames)``.
        resume: Continue an interrupted run.
        on_step: Optional ``on_step(frame)`` after every solver step (coupled mode).
        on_step_interval: Call ``on_step`` only after the first step past each multiple of this
            many seconds and at every stored frame (``SphSolver.advance``); 0: every step, s.

    Returns:
        Summary: ``frames``, ``steps``, ``sim_time_s``, ``wall_s``, ``n_particles``,
        ``gas_injected_m3`` (nozzles), ``gas_produced_m3`` (reactions), ``gas_escaped_m3``,
        ``gas_in_particles_m3``, ``gas_balance_rel_error`` and ``resumed_from`` (the first
        frame computed by this call when resuming, else 0; as the grid solver's).
    """
    if n_frames < 1:
        raise ValueError(f"n_frames = {n_frames}: expected >= 1")
    if not fps > 0:
        raise ValueError(f"fps = {fps}: expected > 0")
    out = Path(out)
    digest = params.digest()
    attrs = {
        "solver": "vfbubbles.sphsolver",
        "params": params.to_dict(),
        "params_digest": digest,
        "fps": float(fps),
    }
    checkpoint = Checkpoint(checkpoint_path(out), "digest", digest, "other solver parameters")
    state = checkpoint.load(out, resume)
    solver = SphSolver(params, settle=state is None)  # a resumed run loads its settled state
    writer = open_cache(out, resume, kind="particles", phases=phases_of(params),
                        grid=domain_grid(params), attrs=attrs)  # fmt: skip
    t0 = _time.perf_counter()
    start, steps0 = 0, 0
    if state is not None:
        solver.load_state(state)
        start = int(state[FRAME_INDEX]) + 1
        steps0 = solver.n_steps

    def advance(i: int, t_end: float) -> None:
        solver.invalidate_neighbours()  # frame boundaries rebuild lists, as a resumed run
        solver.advance(t_end, on_step=on_step, interval=on_step_interval)

    with writer:
        run_frames(solver, writer, checkpoint, n_frames, fps, start, advance, progress=progress)
    wall = _time.perf_counter() - t0
    source = solver.gas_injected_m3 + solver.gas_produced_m3 + solver.gas_initial_m3
    held = solver.gas_volume_m3()
    err = abs(source - held - solver.gas_escaped_m3) / max(source, 1e-300) if source > 0 else 0.0
    return {
        "frames": n_frames,
        "steps": solver.n_steps,
        "steps_this_run": solver.n_steps - steps0,
        "sim_time_s": solver.time,
        "wall_s": wall,
        "n_particles": solver.n_particles,
        "gas_initial_m3": solver.gas_initial_m3,
        "gas_injected_m3": solver.gas_injected_m3,
        "gas_produced_m3": solver.gas_produced_m3,
        "gas_escaped_m3": solver.gas_escaped_m3,
        "gas_in_particles_m3": held,
        "gas_balance_rel_error": err,
        "resumed_from": start if resume else 0,
    }
