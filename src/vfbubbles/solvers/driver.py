"""One frame/checkpoint loop for every built-in primary solver (grid and SPH).

A primary solver writes frame ``i`` (its state at ``t = i / fps``, frame 0 the initial state) to
a frame cache and, after every frame, a checkpoint of its state beside the cache (``.state/``,
written to a temporary file and renamed into place). A run with ``resume`` continues after the
checkpoint's frame in a cache whose checkpoint carries the same identity (parameters, fps, ...),
and its frames are the same, to the byte, as those of an uninterrupted run.

The loop (:func:`run_frames`) only orders the work; what a solver does between two frames is its
own ``advance`` (``GridSolver.advance_to``, ``SphSolver.advance``), handed in as a callable.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from vfbubbles.core.frames import GridFrame, ParticleFrame
from vfbubbles.io.cache import CacheWriter, FrameCache, is_cache
from vfbubbles.io.ply import atomic_write_npz, resume_checkpoint

#: Key of the frame index in every solver checkpoint.
FRAME_INDEX = "frame_index"


class PrimarySolver(Protocol):
    """What the loop needs of a primary solver: its current frame and a checkpointable state."""

    def frame(self) -> GridFrame | ParticleFrame:
        """The solver's current state as a stored frame."""
        ...

    def state(self) -> dict[str, np.ndarray]:
        """Every array needed to continue the run bit for bit."""
        ...

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        """Continue from a :meth:`state` (a checkpoint)."""
        ...


@dataclass(frozen=True)
class Checkpoint:
    """Where a run keeps its solver checkpoint and what makes two runs the same.

    Attributes:
        path: The checkpoint file (``.npz``).
        key: Name of the identity array in the checkpoint (``"identity"``, ``"digest"``).
        identity: The run's identity string (parameters, fps, steps per frame, ...).
        mismatch: What a different identity means, for the error (``"other parameters"``).
    """

    path: Path
    key: str
    identity: str
    mismatch: str

    def load(self, out: Path, resume: bool) -> dict[str, np.ndarray] | None:
        """The checked checkpoint to continue the cache ``out`` from, or None for a fresh run
        (no ``resume``, or no cache or no frame yet). Checked before the cache is opened for
        writing, which merges its attributes."""
        if not (resume and is_cache(out)):
            return None
        done = FrameCache.open(out).indices
        if not len(done):
            return None
        return resume_checkpoint(
            out, self.path, self.key, self.identity, np.asarray(done), self.mismatch
        )

    def save(self, solver: PrimarySolver, index: int, extra: dict[str, np.ndarray]) -> None:
        """Write the solver's state at frame ``index``, its identity and ``extra`` arrays."""
        arrays = {**solver.state(), FRAME_INDEX: np.array(index), self.key: np.array(self.identity)}
        atomic_write_npz(self.path, {**arrays, **extra})


def open_cache(out: Path, resume: bool, **cache: object) -> CacheWriter:
    """The frame-cache writer at ``out``: appending to the cache there when ``resume``, else
    replacing any (``cache``: the ``CacheWriter`` keyword arguments: kind, phases, grid, attrs)."""
    if resume and is_cache(out):
        return CacheWriter(out, **cache)
    return CacheWriter(out, **cache, overwrite=True)


def run_frames(
    solver: PrimarySolver,
    writer: CacheWriter,
    checkpoint: Checkpoint,
    n_frames: int,
    fps: float,
    start: int,
    advance: Callable[[int, float], None],
    after: Callable[[int], dict[str, np.ndarray]] = lambda i: {},
    progress: Callable[[int, int], None] | None = None,
) -> None:
    """Write frames ``start .. n_frames - 1`` with a checkpoint after each.

    Args:
        solver: The primary solver, at frame ``start - 1`` (or fresh when ``start`` is 0).
        writer: The open frame-cache writer (closed by the caller).
        checkpoint: Where and how the state is saved after every frame.
        n_frames: Frames of the whole run.
        fps: Frames per second, 1/s.
        start: First frame to write (0 for a fresh run: the initial state, no advance).
        advance: ``advance(i, t_end)`` takes the solver from frame ``i - 1`` to ``t_end = i / fps``.
        after: ``after(i)``, called once frame ``i`` is written, returns the arrays saved in its
            checkpoint beside the state (the run's summary so far).
        progress: Called as ``progress(frames done, n_frames)`` after every frame.
    """
    if progress is not None and start > 0:
        progress(start, n_frames)
    for i in range(start, n_frames):
        if i > 0:
            advance(i, i / fps)
        writer.write(i, solver.frame())
        checkpoint.save(solver, i, after(i))
        if progress is not None:
            progress(i + 1, n_frames)
