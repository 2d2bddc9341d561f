"""Adding bubbles to a stored simulation: read frames, run the bubble model, write every output.

``add_bubbles`` is what ``vfbubbles bubbles`` calls. It writes into ``OUT/``:

- ``bubbles/frame_NNNNNN.ply``: the bubbles of each frame (see ``io.ply.PLY_PROPERTIES``);
- ``large/frame_NNNNNN.csv``: the large bubbles of each frame, ids tracked over the frames
  (``geometry.large``);
- ``stats.csv``: one row per frame (see ``models.base.STATS_COLUMNS``);
- ``run.json``: the source, the parameters and the velocity used;
- ``.state/checkpoint.npz``: the bubble model's state after the last finished frame, so that
  ``resume=True`` continues an interrupted run and gives the same files as an uninterrupted one.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vfbubbles import __version__
from vfbubbles.core.frames import FrameError
from vfbubbles.geometry.large import LargeParams, LargeTracker
from vfbubbles.io import runfolder as rf
from vfbubbles.io.readers import open_source
from vfbubbles.io.run_domain import DOMAIN, domain_record, write_obstacles
from vfbubbles.models.base import BubbleModel
from vfbubbles.models.eulerian.model import (
    EulerianBubbleModel,
    resolve_velocity,
)
from vfbubbles.viz.camera import AXIS_NAMES, view_axes
from vfbubbles.workflow.bubble_frames import BubbleFrameWriter, write_frames, write_run_json
from vfbubbles.workflow.run_modes import Mode, check_identities, mode_of, plan_run, run_session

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
        source: The opened frame source (``vfbubbles.io.readers.open_source``), for the meshes.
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


def open_model(cache, params, first, where: str) -> tuple[BubbleModel, bool, float]:
    """The bubble model for a source: Eulerian on grid data (Sec. 4.2), Lagrangian on particle
    data (Sec. 4.1).

    Args:
        cache: The opened frame source (``io.readers.open_source``).
        params: The model's parameters (``EulerianParams`` / ``LagrangianParams``).
        first: The first frame the model will see (it decides the velocity and ``min_volume``).
        where: Names the source and frame in errors.

    Returns:
        ``(model, uses the gas velocity, min_volume in m^3)``.
    """
    if cache.kind == "particles":
        from vfbubbles.models.lagrangian import model as lagrangian

        model = lagrangian.LagrangianBubbleModel(cache.phases, params)
        use_gas = lagrangian.resolve_velocity(params, first, where)
        return model, use_gas, params.resolved_min_volume(first)
    model = EulerianBubbleModel(cache.grid, params)
    use_gas = resolve_velocity(params, first, where)
    return model, use_gas, params.resolved_min_volume(cache.grid)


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
    allow_outside: bool = False,
    extend: bool = False,
    overwrite: bool = False,
    fraction_tolerance: float | None = None,
    large: LargeParams | None = None,
) -> RunSummary:
    """Add bubbles to a stored simulation and write its outputs.

    Grid data runs the Eulerian model (paper Sec. 4.2), particle data the Lagrangian one
    (Sec. 4.1); both write the same files.

    Args:
        source: A vfbubbles frame cache, an OpenFOAM case, a VTK or EnSight file, or a particle
            file pattern (see ``vfbubbles.io.readers``).
        out: Output folder (created).
        params: ``EulerianParams`` / ``LagrangianParams``, or a dict of overrides on top of
            ``config``; defaults when None.
        frames: Which of the available frames, as a Python slice over their positions.
        resume: Continue the run in ``out`` (same source, parameters and frames): finished
            bubble files are checked against the manifest, and the model goes on after the last
            finished frame (or again from the first, where a finished file is missing or
            corrupt); start afresh when ``out`` holds no run. See ``workflow.run_modes``.
        progress: Called after each frame with ``(done, total, stats_row)``.
        times: Keep the frames with ``times.start <= t < times.stop`` (s).
        gas: Gas phase name; default the lighter phase.
        cell_size: Resample onto a uniform grid of this cell size, m (see ``open_source``).
        field_map: Field names for sources that cannot guess them (see ``open_source``).
        densities: Phase densities for sources without them, kg/m^3 (see ``open_source``).
        open_faces: Open domain faces for sources without boundary types (see ``open_source``).
        smoothing_length: SPH kernel radius of particle files without an ``h`` field, m.
        config: A TOML parameter file (see ``vfbubbles.workflow.config``).
        allow_outside: Let a series file (``.pvd``, ``.series``, EnSight ``.case``) name files
            outside its own folder (see ``open_source``).
        extend: Add the frames of ``frames`` / ``times`` that follow the last frame of the run
            in ``out`` (same source and parameters); equals one run over all of them.
        overwrite: Replace the run in ``out``: it is moved aside and deleted once this one
            finishes (``run_bubbles``: once its meshes and stage are written too).
        fraction_tolerance: Solver round-off taken in phase fractions (see ``open_source``);
            None: the reader's default. In ``run.json`` when given.
        large: How the large bubbles are found (``geometry.large.LargeParams``; default its
            defaults); recorded in ``run.json`` (a resumed run needs the same).

    Returns:
        A ``RunSummary``.

    Raises:
        core.failures.FinishedWorkError: ``out`` holds another run and no flag says what to do.
        core.failures.FolderBusy: another run is writing into ``out``.
    """
    cache = open_source(
        source, gas=gas, cell_size=cell_size, field_map=field_map, densities=densities,
        open_faces=open_faces, smoothing_length=smoothing_length, allow_outside=allow_outside,
        fraction_tolerance=fraction_tolerance,
    )  # fmt: skip
    params = resolve_params(cache.kind, params, config)
    large = LargeParams() if large is None else large
    large.validate()
    picked = _picked_frames(source, cache, frames, times)
    mode = mode_of(resume, extend, overwrite)
    with run_session(out) as folder:
        # an extended run starts where the run it extends started: its first frame decides the
        # velocity and min_volume, as in one long run
        start = _start_frame(folder, picked, mode)
        first = cache.frame(start)
        model, use_gas, min_volume = open_model(cache, params, first, f"{source} frame {start}")
        run = {
            "vfbubbles": __version__, "model": model.name, "source": folder.relative(source),
            **_source_record(cache, field_map, densities, open_faces, fraction_tolerance),
            "frames": picked, "params": params.to_dict(),
            "velocity": "gas" if use_gas else "liquid", "min_volume_m3": min_volume,
            "large": large.to_dict(),
        }  # fmt: skip
        plan = plan_run(folder, run, mode, list(cache.indices))
        if mode is Mode.OVERWRITE:
            folder.move_aside()
        run["frames"] = picked = plan.frames
        writer = BubbleFrameWriter(folder, run, large=LargeTracker.of(cache, params.theta2, large))
        done = None if plan.action == "fresh" else _resume_point(writer, model, folder)
        if done is None and plan.action != "fresh":
            model = open_model(cache, params, first, f"{source} frame {start}")[0]
        todo = picked if done is None else picked[picked.index(done) + 1 :]
        if done is not None:
            model.begin_at(done, cache.frame(done))
            log.info("resuming after frame %d: %d frames left", done, len(todo))
        folder.path.mkdir(parents=True, exist_ok=True)
        if done is None:
            writer.clear(keep=picked)
        write_run_json(folder.path, run)
        # the domain and the obstacles travel with the run folder (the renderer's, not the source's)
        write_obstacles(folder.path, first.cell_solid if cache.kind == "grid" else None)

        def lazily():
            for i in todo:
                yield i, (first if i == picked[0] else cache.frame(i))

        def report(result) -> None:
            if progress:
                progress(len(writer.stats.rows), len(picked), result.stats)

        written = write_frames(model, lazily(), writer, progress=report)
        if not todo:
            writer.stats.write()  # nothing left to run: stats.csv as the rows say
    return RunSummary(folder.path, written, writer.stats.rows, run["velocity"], params, cache)


def _picked_frames(source, cache, frames: slice | None, times: slice | None) -> list[int]:
    """The frames ``frames`` and ``times`` select of ``cache``; none is a ``FrameError``."""
    picked = select_frames(cache.indices, cache.times, frames, times)
    if not picked:
        what = " and ".join(
            f"{name} {_fmt_slice(s)}" for name, s in (("frames", frames), ("times", times)) if s
        )
        raise FrameError(
            f"{source}: {what} select no frame of the {len(cache)} present "
            f"(times {cache.times[0]:g} .. {cache.times[-1]:g} s)"
        )
    return picked


def _source_record(cache, field_map, densities, open_faces, fraction_tolerance) -> dict:
    """What ``run.json`` says of the source beside its path: reader, gas, grid and the options
    that told the reader how to read it (``fraction_tolerance`` only when given, so runs with
    the default keep their bytes)."""
    record = {
        "source_kind": type(cache).__name__,
        "gas": cache.phases.gas_name,
        "cell_size": None if cache.grid is None else cache.grid.cell_size.tolist(),
        DOMAIN: None if cache.grid is None else domain_record(cache.grid),
        "field_map": field_map,
        "densities": densities,
        "open_faces": open_faces,
    }
    if fraction_tolerance is not None:
        record["fraction_tolerance"] = fraction_tolerance
    return record


def _start_frame(folder, picked: list[int], mode) -> int:
    """The first frame of the run: that of the run being extended with ``extend``, else the
    first frame picked."""
    if mode is Mode.EXTEND:
        earlier = folder.earlier_run()
        frames = [] if earlier is None else earlier.get("frames") or []
        if frames and isinstance(frames[0], int) and frames[0] < picked[0]:
            return frames[0]
    return picked[0]


def _resume_point(writer: BubbleFrameWriter, model: BubbleModel, folder) -> int | None:
    """The frame to continue after: the checkpoint's, when every bubble file and large-bubble
    table up to it is the one recorded in the manifest; None (start again from the first frame)
    when there is no checkpoint or a finished file is missing, truncated or altered."""
    done = writer.resume(model)
    if done is None:
        return None
    frames = writer.run["frames"]
    for i in frames[: frames.index(done) + 1]:
        # a lost table counts as a lost bubble file: the large bubbles' ids run through the
        # frames, so all of them again
        files = ((rf.LARGE, folder.frame_path(rf.LARGE, i, rf.LARGE_TABLE)),
                 (rf.BUBBLES, folder.frame_path(rf.BUBBLES, i)))  # fmt: skip
        path = next((p for stage, p in files if not folder.manifest.verified(stage, p)), None)
        if path is not None:
            log.warning(
                "%s is missing or not the file this run wrote: the bubbles are made again "
                "from frame %d", path, frames[0],
            )  # fmt: skip
            writer.stats.rows = []
            return None
    return done


@dataclass
class BubblesRunSummary:
    """What :func:`run_bubbles` wrote.

    Attributes:
        bubbles: The bubble model's run (``add_bubbles``).
        written: Output name -> path of the meshes and the stage (``surfaces``, ``foam``, ``vtk``,
            ``usd``).
        up: The simulation's vertical axis (given, or the one found).
        stage_up: The USD stage's up axis, ``"y"`` or ``"z"`` (the data turned onto it).
    """

    bubbles: RunSummary
    written: dict[str, Path]
    up: str
    stage_up: str = "z"


def run_bubbles(
    source: str | os.PathLike,
    out: str | os.PathLike,
    outputs=None,
    up: str | None = None,
    stage_progress: Callable[[str], Callable | None] | None = None,
    stage_up: str = "z",  # workflow.outputs.DEFAULT_STAGE_UP (imported lazily)
    **options: Any,
) -> BubblesRunSummary:
    """What ``vfbubbles bubbles`` does: the bubbles of a stored simulation, then the meshes beside
    them (liquid surface, foam) and the USD stage of the run.

    Args:
        source: As ``add_bubbles``.
        out: The run folder.
        outputs: ``workflow.scene.Outputs``: which meshes and whether the USD stage; default all.
        up: The simulation's vertical axis, ``"x"``, ``"y"`` or ``"z"``; default the domain's
            longest side (as the pictures), z for particle data.
        stage_progress: Called with a stage name (``"bubbles"``, ``"surfaces"``, ``"foam"``,
            ``"vtk"``, ``"usd"``); returns that stage's ``(done, total)`` callback or None.
        stage_up: The USD stage's up axis, ``"y"`` or ``"z"`` (any case): the data is turned a
            quarter turn when ``up`` differs (``io.usd.write_usd``'s ``data_up``).
        options: The other keyword arguments of :func:`add_bubbles` (params, frames, times,
            resume, gas, cell_size, field_map, densities, open_faces, smoothing_length, config).
    """
    from vfbubbles.workflow.outputs import (
        STAGE_UP_AXES,
        output_identities,
        stage,
        timed_outputs,
    )
    from vfbubbles.workflow.scene import Outputs

    outputs = Outputs() if outputs is None else outputs
    if outputs.surface_threshold is not None and not 0.0 < outputs.surface_threshold < 1.0:
        raise ValueError(f"surface_threshold = {outputs.surface_threshold}: expected (0, 1)")
    if stage_up.lower() not in STAGE_UP_AXES:  # refused before any work
        raise ValueError(f"stage_up = {stage_up!r}: a USD stage's up axis is 'y' or 'z'")
    if up is not None and up.lower() not in AXIS_NAMES:
        raise ValueError(f"up = {up!r}: expected one of {list(AXIS_NAMES)}")
    mode = mode_of(*(bool(options.get(k)) for k in ("resume", "extend", "overwrite")))
    seconds: dict[str, float] = {}

    def bubbles(bar) -> RunSummary:
        return add_bubbles(source, out, progress=bar, **options)

    with run_session(out) as folder:
        # refused before any work: meshes or a stage made with other settings
        check_identities(folder, output_identities(outputs), mode)
        s = stage("bubbles", stage_progress, seconds, bubbles)
        grid = s.source.grid
        if up is None:
            up = "z" if grid is None else AXIS_NAMES[view_axes(None, grid.origin, grid.upper)[2]]
        up = up.lower()
        written: dict[str, Path] = {}
        if outputs.surfaces or outputs.foam or outputs.usd or outputs.vtk:
            written = timed_outputs(folder, s.source, outputs, s.params.theta2, None, up, True,
                                    stage_progress, seconds, stage_up=stage_up)  # fmt: skip
    return BubblesRunSummary(s, written, up, stage_up.lower())
