"""A scene end to end: primary simulation, bubbles, surfaces, foam, USD, pictures and video.

``run_scene`` is what ``vfbubbles simulate`` and ``vfbubbles demo`` call. Into ``OUT/`` it
writes, stage by stage (each stage's files atomically, so ``resume=True`` continues an interrupted
run where it stopped):

1. ``flow.zarr``: the primary simulation's frame cache (``solvers.grid`` or ``solvers.sph``);
2. ``bubbles/``, ``stats.csv``, ``run.json``: the bubble model (``pipeline.add_bubbles``);
3. ``surfaces/``, ``foam/``: per-frame meshes (``outputs``);
4. ``scene.usdc``: one USD stage of the whole run (``usd.write_usd``), Z up, with the pictures'
   camera (the scene's ``[render]`` table);
5. ``frames/``, ``video.mp4``, ``stats.png``: pictures (``render``, ``video``).
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vfbubbles.core.failures import MAX_FRAMES, MAX_SUBSTEPS, check_count
from vfbubbles.io import runfolder as rf
from vfbubbles.io.ply import atomic_write_bytes
from vfbubbles.viz.camera import camera_from_dict
from vfbubbles.viz.views import final_from_dict
from vfbubbles.workflow.outputs import Progress, stage, timed_outputs
from vfbubbles.workflow.run_modes import (
    Mode,
    differences,
    mode_of,
    refusal,
    refuse_foreign,
    run_session,
)
from vfbubbles.workflow.scene import Scene, SolverKind

log = logging.getLogger("vfbubbles")

#: The camera of a scene run, kept for ``vfbubbles render``.
RENDER_JSON = rf.RENDER_JSON

#: Stages of a run, in order.
STAGES = ("simulate", "bubbles", "surfaces", "foam", "usd", "render")


@dataclass
class SceneRunSummary:
    """What ``run_scene`` wrote.

    Attributes:
        out: Output folder.
        scene: The scene run.
        written: Output name -> path (``flow``, ``bubbles``, ``stats``, ``surfaces``, ``foam``,
            ``usd``, ``frames``, ``video``, ``stats_plot``), for what was written.
        seconds: Wall seconds per stage.
        primary: The primary solver's summary dict.
        stats: The bubble model's ``stats.csv`` rows (empty without bubbles).
    """

    out: Path
    scene: Scene
    written: dict[str, Path] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    primary: dict = field(default_factory=dict)
    stats: list[dict] = field(default_factory=list)


def simulate_primary(
    scene: Scene, out: Path, frames: int | None = None, resume: bool = False,
    progress: Progress | None = None,
) -> dict:  # fmt: skip
    """Run the scene's primary solver into the frame cache ``out``; returns its summary dict."""
    n = check_count(scene.frames if frames is None else frames, "frames", 1, MAX_FRAMES)
    mod = scene.solver_module()
    if scene.solver is SolverKind.GRID:
        steps = scene.steps_per_frame or 1
        return mod.simulate_grid(scene.solver_params, out, n, scene.fps, steps, progress=progress,
                                 resume=resume)  # fmt: skip
    return mod.simulate_sph(scene.solver_params, out, n, scene.fps, progress=progress,
                            resume=resume)  # fmt: skip


def simulate_coupled(
    scene: Scene, out: Path, flow: Path, frames: int | None = None,
    progress: Progress | None = None, steps_per_frame: int | None = None,
) -> tuple[dict, list[dict], float]:  # fmt: skip
    """The SPH scene with the Lagrangian bubble model inside the loop, at every primary step
    (or ``steps_per_frame`` times a frame: after the first primary step past each
    ``1 / (fps steps_per_frame)`` s, the paper's 8 a frame being far fewer than the weakly
    compressible solver's steps).

    Writes the flow cache ``flow`` and, at every stored frame, ``OUT/bubbles/`` and a
    ``stats.csv`` row, as the offline run does (``run.json`` says ``"coupled": true``).

    Returns:
        ``(primary summary, stats rows, bubble-model wall seconds)``.
    """
    from vfbubbles import __version__
    from vfbubbles.geometry.large import LargeParams, LargeTracker
    from vfbubbles.models.coupled import CoupledBubbles
    from vfbubbles.solvers.sph.simulate import phases_of
    from vfbubbles.workflow.bubble_frames import BubbleFrameWriter, write_run_json

    if scene.solver is not SolverKind.SPH:
        raise ValueError(f"{scene.name}: coupled mode needs an SPH scene, not {scene.solver}")
    if steps_per_frame is not None:
        check_count(steps_per_frame, "coupled steps per frame", 1, MAX_SUBSTEPS)
    interval = 1.0 / (scene.fps * steps_per_frame) if steps_per_frame else 0.0
    mod = scene.solver_module()
    n = scene.frames if frames is None else frames
    run = {"vfbubbles": __version__, "model": "lagrangian", "coupled": True,
           "coupled_steps_per_frame": steps_per_frame,
           "source": str(flow.resolve()), "params": scene.bubble_params.to_dict(),
           "scene": scene.name, "quality": str(scene.quality)}  # fmt: skip
    phases = phases_of(scene.solver_params)
    model = CoupledBubbles(phases, scene.bubble_params)
    run["large"] = LargeParams().to_dict()
    tracker = LargeTracker(scene.bubble_params.theta2, phases=phases)
    writer = BubbleFrameWriter(out, run, checkpoint=False, large=tracker)
    writer.clear()
    first = mod.SphSolver(scene.solver_params).frame()
    writer.write(model.step(first), index=0, frame=first)

    def on_step(frame) -> None:
        result = model.step(frame)
        f = frame.time * scene.fps
        if abs(f - round(f)) < 1e-6:  # the solver lands on every stored frame's time
            writer.write(result, index=round(f), frame=frame)

    write_run_json(out, run)
    primary = mod.simulate_sph(scene.solver_params, flow, n, scene.fps, progress=progress,
                               on_step=on_step, on_step_interval=interval)  # fmt: skip
    return primary, writer.stats.rows, model.seconds


#: The manifest's stage of the primary simulation's frame cache.
SIMULATE = "simulate"


def record_flow(folder: rf.RunFolder, flow: Path) -> None:
    """Record every file of the finished frame cache ``flow`` in the manifest (stage
    ``simulate``), so that a later run can tell a whole cache from a damaged one."""
    for path in sorted(p for p in flow.rglob("*") if p.is_file()):
        if folder.manifest.digest(SIMULATE, path) != (digest := rf.file_digest(path)):
            folder.manifest.record(SIMULATE, path, digest)


def flow_is_whole(folder: rf.RunFolder, flow: Path) -> bool:
    """Whether every file the manifest records of the frame cache ``flow`` is there with its
    bytes; a damaged cache is simulated again from the first frame (the solver keeps no state of
    the frames before its last), which gives the same bytes."""
    for name in folder.manifest.files.get(SIMULATE, {}):
        if not folder.manifest.verified(SIMULATE, folder.path / name):
            log.warning("%s is missing or altered: the primary simulation runs again",
                        folder.path / name)  # fmt: skip
            return False
    return True


def up_axis(scene: Scene) -> str:
    """The scene's vertical axis: ``[render] up``, else the axis gravity lies along, else z."""
    if "up" in scene.render:
        return str(scene.render["up"])
    sp = scene.solver_params
    g = getattr(sp, "gravity", None)
    if g is None:
        g = getattr(getattr(sp, "fluids", None), "gravity", None)
    if g is None or not np.any(g):
        return "z"
    return "xyz"[int(np.argmax(np.abs(g)))]


def run_scene(
    scene: Scene,
    out: str | Path,
    frames: int | None = None,
    bubbles: bool = True,
    pictures: bool = True,
    resume: bool = False,
    progress: Callable[[str], Progress | None] | None = None,
    coupled: bool = False,
    coupled_steps: int | None = None,
    overwrite: bool = False,
    extend: bool = False,
) -> SceneRunSummary:
    """Run a scene end to end.

    Args:
        scene: A loaded scene (``scene.load_scene``).
        out: Output folder.
        frames: Number of frames (frame 0 is the initial state); default the scene's.
        bubbles: Run the bubble model and everything after it; False stops after the primary.
        pictures: Render frames, video and the statistics plot.
        resume: Continue the run in ``out`` (the same scene, settings and frames): every stage
            checks its finished files and makes what is missing or corrupt. Without it, ``out``
            must be new, empty or hold this same run (which is then completed); another run
            there is refused (``workflow.run_modes``).
        progress: Called with a stage name (``STAGES``); returns that stage's
            ``(done, total)`` callback or None.
        coupled: SPH scenes: run the bubble model inside the primary loop, one secondary step
            per primary step (:func:`simulate_coupled`), instead of afterwards on the frames.
        coupled_steps: With ``coupled``: secondary steps per frame instead of one per primary
            step (the paper: 8).
        overwrite: Replace the run in ``out``: it is moved aside and deleted once this one
            finishes.
        extend: Continue the run in ``out`` (the same scene and settings) to more frames: the
            primary solver goes on from its last frame, the bubble model from its.

    Returns:
        A ``SceneRunSummary``.

    Raises:
        core.failures.FinishedWorkError: ``out`` holds another run and no flag says what to do.
        core.failures.FolderBusy: another run is writing into ``out``.
    """
    if coupled and (resume or not bubbles):
        raise ValueError("coupled mode runs primary and bubbles together from the start: "
                         "no --resume or --no-bubbles with it")  # fmt: skip
    with run_session(out) as folder:
        identity = scene_identity(scene, frames, coupled, coupled_steps)
        mode = mode_of(resume=resume, extend=extend, overwrite=overwrite)
        resume = _scene_plan(folder, identity, mode)
        if coupled and resume:
            raise refusal(folder, "a coupled scene run, which cannot be continued")
        folder.manifest.set_identity("scene", identity)
        return _run_scene(scene, folder.path, frames, bubbles, pictures, resume, progress,
                          coupled, coupled_steps, mode is Mode.EXTEND)  # fmt: skip


def scene_identity(scene: Scene, frames: int | None, coupled: bool, coupled_steps) -> dict:
    """What makes two scene runs the same run: the scene, its solver parameters, the frames,
    the coupling, the outputs and the camera (the bubble parameters are in ``run.json``)."""
    import dataclasses
    import hashlib

    solver = hashlib.sha256(repr(scene.solver_params).encode()).hexdigest()
    return {"scene": scene.name, "quality": str(scene.quality), "fps": scene.fps,
            "frames": scene.frames if frames is None else frames,
            "steps_per_frame": scene.steps_per_frame, "solver_params_sha256": solver,
            "coupled": coupled, "coupled_steps": coupled_steps,
            "outputs": dataclasses.asdict(scene.outputs), "render": scene.render}  # fmt: skip


def _scene_plan(folder, identity: dict, mode) -> bool:
    """Whether the scene run continues the work in ``folder`` (else it starts from nothing);
    refuses another run's work, or moves it aside with ``overwrite``."""
    refuse_foreign(folder)  # never moved aside, never deleted: not a run's files
    if mode is Mode.OVERWRITE:
        folder.move_aside()
        return False
    recorded = folder.manifest.identity("scene")
    if recorded is None:
        if folder.has_work() or (folder.path / rf.FLOW).exists():
            raise refusal(folder, "output files of an unknown run")
        return False
    # the view ([render]) decides only the stage's camera and the pictures, which have their own
    # inputs (the stage, the previews and the final frames are made again when it changes): a
    # new view goes on with the same simulation
    diff = differences(recorded, identity, ignore=("frames", "render"))
    if diff:
        raise refusal(folder, f"a scene run with other settings ({'; '.join(diff[:3])})")
    old, new = recorded["frames"], identity["frames"]
    if new != old and not (mode is Mode.EXTEND and new > old):
        raise refusal(folder, f"a scene run of {old} frames, this one asks {new}")
    if mode is Mode.FRESH:
        log.info("%s holds this same scene run: checking and completing it", folder.path)
    return True


def _run_scene(
    scene: Scene, out: Path, frames, bubbles, pictures, resume, progress, coupled, coupled_steps,
    extend,
) -> SceneRunSummary:  # fmt: skip
    """:func:`run_scene` in its locked folder, ``resume`` decided."""
    from vfbubbles.io.cache import FrameCache
    from vfbubbles.workflow.pipeline import add_bubbles

    summary = SceneRunSummary(out, scene)
    flow = out / "flow.zarr"
    if coupled:
        summary.primary, summary.stats, bubble_s = stage(
            "simulate", progress, summary.seconds,
            lambda bar: simulate_coupled(scene, out, flow, frames, bar, coupled_steps))  # fmt: skip
        summary.seconds["bubbles (in the loop)"] = bubble_s
        summary.seconds["simulate"] -= bubble_s
        summary.written["flow"] = flow
    else:
        folder = rf.RunFolder.of(out)
        again = resume and not flow_is_whole(folder, flow)
        if again:  # ours (the manifest records it), and damaged past what its reader can tell
            shutil.rmtree(flow)
        summary.primary = stage("simulate", progress, summary.seconds,
                                 lambda bar: simulate_primary(scene, flow, frames,
                                                              resume and not again, bar))  # fmt: skip
        record_flow(folder, flow)
        summary.written["flow"] = flow
        if not bubbles:
            return summary
        run = stage("bubbles", progress, summary.seconds, lambda bar: add_bubbles(
            flow, out, scene.bubble_params, resume=resume and not extend, extend=extend,
            progress=bar))  # fmt: skip
        summary.stats = run.stats
    summary.written["bubbles"] = out / rf.BUBBLES
    summary.written["stats"] = out / rf.STATS_CSV
    cache = FrameCache.open(flow)
    # finished meshes are kept where the manifest vouches for them (a fresh folder has none)
    # the stage's camera is the pictures' ([render] less its up, which is up_axis)
    stage_camera = camera_from_dict(scene.render, f"{scene.name}: render")
    written = timed_outputs(out, cache, scene.outputs, scene.bubble_params.theta2, scene.fps,
                            up_axis(scene), True, progress, summary.seconds,
                            camera=stage_camera)  # fmt: skip
    summary.written.update(written)
    if not pictures:
        return summary
    camera = {"up": up_axis(scene), **scene.render}
    atomic_write_bytes(out / RENDER_JSON, json.dumps(camera, indent=2).encode())
    written = stage("render", progress, summary.seconds,
                     lambda bar: render_outputs(out, camera, scene.fps, progress=bar))  # fmt: skip
    summary.written.update(written)
    final = final_from_dict(scene.render, f"{scene.name}: render")
    if final.final:  # [render] final = true: the physically based frames after the previews
        from vfbubbles.viz.final_render import Settings, final_outputs

        settings = Settings(samples=final.samples)

        def frames(bar):  # a stage bar takes (done, total); the frame seconds are left out
            tick = None if bar is None else (lambda done, total, seconds: bar(done, total))
            return final_outputs(out, camera, settings, last=final.final_last or None,
                                 fps=scene.fps, progress=tick)  # fmt: skip

        written = stage("final", progress, summary.seconds, frames)
        summary.written.update(written)
    return summary


def render_outputs(
    out: Path,
    camera: dict | None = None,
    fps: float = 25.0,
    size: tuple[int, int] = (1280, 720),
    force: bool = False,
    progress: Progress | None = None,
) -> dict:
    """Frames (pyvista), video and statistics plot of a run folder.

    Args:
        out: The run folder (``bubbles/`` written; ``surfaces/``, ``foam/`` drawn when there).
        camera: A ``[render]`` table (``render.camera_from_dict`` keys, ``up`` included, and
            the view's ``thin``, ``clip``, ``colour``, ``speed_max``); None for the one saved by
            ``run_scene`` in ``OUT/render.json``, else automatic.
        fps: Video frames per second.
        size: Picture width and height, pixels.
        force: Redraw pictures that are newer than their inputs.
        progress: ``(done, total)`` callback of the frames.

    Returns:
        ``frames``, ``video``, ``stats_plot`` paths.
    """
    with run_session(out) as folder:
        return _render_outputs(folder.path, camera, fps, size, force, progress)


def _render_outputs(out: Path, camera, fps, size, force, progress) -> dict:
    """:func:`render_outputs` in its locked folder."""
    from vfbubbles.viz.render import (
        camera_from_dict,
        obstacles_of_run,
        render_frames,
        view_from_dict,
    )
    from vfbubbles.viz.stats_plot import plot_stats
    from vfbubbles.viz.video import write_video

    saved = out / RENDER_JSON
    if camera is None and saved.exists():
        camera = json.loads(saved.read_text())
    table = dict(camera or {})
    up = table.pop("up", None)
    cam = camera_from_dict(table, f"{out}: render")
    view = view_from_dict(table, f"{out}: render")  # thin, clip, colour: what is drawn
    render_frames(out, camera=cam, up=up, size=size, obstacles=obstacles_of_run(out),
                  progress=progress, force=force, view=view)  # fmt: skip
    return {"frames": out / "frames", "video": write_video(out, fps=fps),
            "stats_plot": plot_stats(out)}  # fmt: skip
