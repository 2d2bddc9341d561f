"""Adding bubbles to a stored simulation: read frames, run the bubble model, write every output.

``add_bubbles`` is what ``vfbubbles bubbles`` calls. It writes into ``OUT/``:

- ``bubbles/frame_NNNNNN.ply``: the bubbles of each frame (see ``writers.PLY_PROPERTIES``);
- ``stats.csv``: one row per frame (see ``models.base.STATS_COLUMNS``);
- ``run.json``: the source, the parameters and the velocity used;
- ``.state/checkpoint.npz``: the bubble model's state after the last finished frame, so that
  ``resume=True`` continues an interrupted run and gives the same files as an uninterrupted one.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vfbubbles import __version__
from vfbubbles.core.frames import FrameError
from vfbubbles.io.ply import (
    StatsCsv,
    atomic_write_bytes,
    atomic_write_npz,
    frame_name,
    read_npz,
    write_bubbles_ply,
)
from vfbubbles.io.readers import open_source
from vfbubbles.models.bubbles import Bubbles
from vfbubbles.models.base import STATS_COLUMNS
from vfbubbles.models.eulerian.model import (
    EulerianBubbleModel,
    EulerianParams,
    resolve_velocity,
    run_eulerian,
)

log = logging.getLogger("vfbubbles")


@dataclass
class RunSummary:
    """What a run wrote.

    Attributes:
        out: Output folder.
        frames: Frame indices written by this call.
        stats: Every ``stats.csv`` row of the run (resumed rows included).
        velocity: Velocity that advected the bubbles (``"liquid"`` or ``"gas"``).
        params: The bubble-model parameters used (``EulerianParams`` / ``LagrangianParams``).
        source: The opened frame source (``vfbubbles.readers.open_source``), for the meshes.
    """

    out: Path
    frames: list[int]
    stats: list[dict]
    velocity: str
    params: Any = None
    source: Any = None


def select_frames(
    indices: np.ndarray,
    times: np.ndarray,
    frames: slice | None = None,
    by_time: slice | None = None,
) -> list[int]:
    """The frame indices picked by a Python slice over the stored frames, and/or by a time range.

    Args:
        indices: Stored frame indices, in time order.
        times: Their times, s.
        frames: Slice over the positions of the stored frames (``5:8``: the 6th to 8th).
        by_time: ``start:stop`` in seconds: frames with ``start <= t < stop`` (either end open).
    """
    if frames is not None and frames.step not in (None, 1):
        raise ValueError(
            f"frames {_fmt_slice(frames)}: a step is not supported, the model needs every frame"
        )
    pos = np.arange(len(indices))[frames if frames is not None else slice(None)]
    if by_time is not None:
        t = np.asarray(times)[pos]
        keep = np.ones(t.size, bool)
        if by_time.start is not None:
            keep &= t >= by_time.start
        if by_time.stop is not None:
            keep &= t < by_time.stop
        pos = pos[keep]
    return [int(indices[p]) for p in pos]


def _fmt_slice(s: slice) -> str:
    a = "" if s.start is None else f"{s.start:g}"
    b = "" if s.stop is None else f"{s.stop:g}"
    return f"{a}:{b}"


def parse_time_range(text: str) -> slice:
    """``"2.5:5"`` -> ``slice(2.5, 5.0)`` (seconds, start included, stop excluded)."""
    try:
        a, b = text.split(":")
        return slice(float(a) if a.strip() else None, float(b) if b.strip() else None)
    except ValueError:
        raise ValueError(f"times {text!r}: expected START:STOP in seconds, e.g. 2.5:5") from None


def parse_slice(text: str) -> slice:
    """``"5:8"`` -> ``slice(5, 8)``; ``"5:"``, ``":8"`` and ``"7"`` (one frame) work too."""
    try:
        if ":" not in text:
            i = int(text)
            return slice(i, i + 1 if i != -1 else None)
        parts = text.split(":")
        if len(parts) > 3:
            raise ValueError
        vals = [int(p) if p.strip() else None for p in parts]
        return slice(*vals)
    except ValueError:
        raise ValueError(
            f"frames {text!r}: expected START:STOP as a Python slice, e.g. 5:8"
        ) from None


class _EulerianRun:
    """The grid model behind one run: results, checkpoint state (Sec. 4.2)."""

    name = "eulerian"

    def __init__(self, cache, params: EulerianParams, first, where: str) -> None:
        self.params = params
        self.grid = cache.grid
        self.use_gas = resolve_velocity(params, first, where)
        self.min_volume = params.resolved_min_volume(cache.grid)
        self.model = EulerianBubbleModel(cache.grid, params)

    def results(self, frames, previous):
        # copy=False: each frame is written before the next is asked for
        return run_eulerian(
            self.grid, frames, self.params, model=self.model, previous=previous, copy=False
        )

    def state(self) -> tuple[dict, dict]:
        m = self.model
        return m.bubbles.state_arrays(), {
            "next_id": m.bubbles.next_id,
            "rng": m.rng.bit_generator.state,
        }

    def restore(self, arrays: dict, meta: dict) -> None:
        self.model.bubbles = Bubbles.from_state_arrays(arrays, meta["next_id"])
        self.model.rng.bit_generator.state = meta["rng"]


class _LagrangianRun:
    """The particle model behind one run (Sec. 4.1)."""

    name = "lagrangian"

    def __init__(self, cache, params, first, where: str) -> None:
        from vfbubbles.models.lagrangian.model import LagrangianBubbleModel
        from vfbubbles.models.lagrangian.model import resolve_velocity as resolve

        self.params = params
        self.phases = cache.phases
        self.use_gas = resolve(params, first, where)
        self.min_volume = params.resolved_min_volume(first)
        self.model = LagrangianBubbleModel(cache.phases, params)

    def results(self, frames, previous):
        from vfbubbles.models.lagrangian.model import run_lagrangian

        return run_lagrangian(frames, self.phases, self.params, model=self.model, previous=previous)

    def state(self) -> tuple[dict, dict]:
        return self.model.state()

    def restore(self, arrays: dict, meta: dict) -> None:
        self.model.restore(arrays, meta)


def resolve_params(kind: str, params=None, config: str | os.PathLike | None = None):
    """The parameters of the model for a source ``kind`` (``"grid"`` or ``"particles"``).

    ``params`` may be a parameter object (checked against the kind), or a dict of overrides
    (command-line options, None values ignored) applied on top of ``config`` (a TOML file).
    """
    from vfbubbles.workflow.config import load_params, params_from_dict

    model = "lagrangian" if kind == "particles" else "eulerian"
    if params is None or isinstance(params, dict):
        if config is not None:
            return load_params(config, params, model)
        return params_from_dict({}, "options", params, model)
    want = "LagrangianParams" if model == "lagrangian" else "EulerianParams"
    if type(params).__name__ != want:
        raise ValueError(
            f"{kind} data runs the {model} model: expected {want}, got {type(params).__name__}"
        )
    return params


def add_bubbles(
    source: str | os.PathLike,
    out: str | os.PathLike,
    params=None,
    frames: slice | None = None,
    resume: bool = False,
    progress: Callable[[int, int, dict], None] | None = None,
    times: slice | None = None,
    gas: str | None = None,
    cell_size: float | None = None,
    field_map: dict[str, str] | None = None,
    densities: dict[str, float] | None = None,
    open_faces: list[str] | None = None,
    smoothing_length: float | None = None,
    config: str | os.PathLike | None = None,
) -> RunSummary:
    """Add bubbles to a stored simulation and write its outputs.

    Grid data runs the Eulerian model (paper Sec. 4.2), particle data the Lagrangian one
    (Sec. 4.1); both write the same files.

    Args:
        source: A vfbubbles frame cache, an OpenFOAM case, a VTK or EnSight file, or a particle
            file pattern (see ``vfbubbles.readers``).
        out: Output folder (created).
        params: ``EulerianParams`` / ``LagrangianParams``, or a dict of overrides on top of
            ``config``; defaults when None.
        frames: Which of the available frames, as a Python slice over their positions.
        resume: Continue after the last finished frame of an earlier run into ``out`` with the
            same source, parameters and frames; start afresh when there is none.
        progress: Called after each frame with ``(done, total, stats_row)``.
        times: Keep the frames with ``times.start <= t < times.stop`` (s).
        gas: Gas phase name; default the lighter phase.
        cell_size: Resample onto a uniform grid of this cell size, m (see ``open_source``).
        field_map: Field names for sources that cannot guess them (see ``open_source``).
        densities: Phase densities for sources without them, kg/m^3 (see ``open_source``).
        open_faces: Open domain faces for sources without boundary types (see ``open_source``).
        smoothing_length: SPH kernel radius of particle files without an ``h`` field, m.
        config: A TOML parameter file (see ``vfbubbles.config``).

    Returns:
        A ``RunSummary``.
    """
    cache = open_source(
        source, gas=gas, cell_size=cell_size, field_map=field_map, densities=densities,
        open_faces=open_faces, smoothing_length=smoothing_length,
    )  # fmt: skip
    params = resolve_params(cache.kind, params, config)
    picked = select_frames(cache.indices, cache.times, frames, times)
    if not picked:
        what = " and ".join(
            f"{name} {_fmt_slice(s)}" for name, s in (("frames", frames), ("times", times)) if s
        )
        raise FrameError(
            f"{source}: {what} select no frame of the {len(cache)} present "
            f"(times {cache.times[0]:g} .. {cache.times[-1]:g} s)"
        )
    out = Path(out)
    first = cache.frame(picked[0])
    runner_cls = _LagrangianRun if cache.kind == "particles" else _EulerianRun
    runner = runner_cls(cache, params, first, f"{source} frame {picked[0]}")
    run = {
        "vfbubbles": __version__,
        "model": runner.name,
        "source": str(Path(source).resolve()),
        "source_kind": type(cache).__name__,
        "gas": cache.phases.gas_name,
        "cell_size": None if cache.grid is None else cache.grid.cell_size.tolist(),
        "field_map": field_map,
        "densities": densities,
        "open_faces": open_faces,
        "frames": picked,
        "params": params.to_dict(),
        "velocity": "gas" if runner.use_gas else "liquid",
        "min_volume_m3": runner.min_volume,
    }
    stats = StatsCsv(out / "stats.csv", STATS_COLUMNS)
    todo = picked
    previous = None
    ckpt = out / ".state" / "checkpoint.npz"
    if resume and ckpt.exists():
        done, rows = _load_checkpoint(ckpt, run, runner)
        stats.rows = rows
        todo = picked[picked.index(done) + 1 :]
        previous = (done, cache.frame(done))
        log.info("resuming after frame %d: %d frames left", done, len(todo))
    out.mkdir(parents=True, exist_ok=True)
    if previous is None:
        _remove_stale(out, picked)
    atomic_write_bytes(out / "run.json", (json.dumps(run, indent=2) + "\n").encode())

    def lazily():
        for i in todo:
            yield i, (first if i == picked[0] else cache.frame(i))

    written = []
    for result in runner.results(lazily(), previous):
        write_bubbles_ply(
            out / "bubbles" / frame_name(result.index, "ply"), result.bubbles, result.time
        )
        stats.append(result.stats)
        _save_checkpoint(ckpt, run, runner, result.index, stats.rows)
        written.append(result.index)
        if progress:
            progress(len(stats.rows), len(picked), result.stats)
    return RunSummary(out, written, stats.rows, run["velocity"], params, cache)


def _remove_stale(out: Path, picked: list[int]) -> None:
    """A fresh run replaces an earlier run's bubble files: drop frames it will not write."""
    keep = {frame_name(i, "ply") for i in picked}
    for f in (out / "bubbles").glob("frame_*.ply"):
        if f.name not in keep:
            f.unlink()
    (out / ".state" / "checkpoint.npz").unlink(missing_ok=True)


def _save_checkpoint(path: Path, run: dict, runner, index: int, rows) -> None:
    arrays, state = runner.state()
    meta = {"run": run, "frame": index, "state": state, "rows": rows}
    atomic_write_npz(path, {"meta": np.array(json.dumps(meta)), **arrays})


def _load_checkpoint(path: Path, run: dict, runner) -> tuple[int, list[dict]]:
    try:
        arrays = read_npz(path)
        meta = json.loads(str(arrays.pop("meta")))
        same = meta["run"] == json.loads(json.dumps(run))
        frame, state, rows = int(meta["frame"]), meta["state"], meta["rows"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise FrameError(
            f"{path}: unreadable checkpoint ({e}); delete it to start afresh"
        ) from None
    if not same:
        raise FrameError(
            f"{path}: the earlier run used other source, frames or parameters; "
            "use a new output folder or run without --resume"
        )
    runner.restore(arrays, state)
    return frame, rows
