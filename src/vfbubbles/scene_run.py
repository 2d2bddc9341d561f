"""A scene end to end: primary simulation, bubbles, surfaces, foam, USD, pictures and video.

``run_scene`` is what ``vfbubbles simulate`` and ``vfbubbles demo`` call. Into ``OUT/`` it
writes, stage by stage (each stage's files atomically, so ``resume=True`` continues an interrupted
run where it stopped):

1. ``flow.zarr``: the primary simulation's frame cache (``gridsolver`` or ``sphsolver``);
2. ``bubbles/``, ``stats.csv``, ``run.json``: the bubble model (``pipeline.add_bubbles``);
3. ``surfaces/``, ``foam/``: per-frame meshes (``outputs``);
4. ``scene.usdc``: one USD stage of the whole run (``usd.write_usd``);
5. ``frames/``, ``video.mp4``, ``stats.png``: pictures (``render``, ``preview``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from .scene import Scene, SolverKind

log = logging.getLogger("vfbubbles")

#: Stages of a run, in order.
STAGES = ("simulate", "bubbles", "surfaces", "foam", "usd", "render")

Progress = Callable[[int, int], None]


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
    n = scene.frames if frames is None else frames
    if n < 1:
        raise ValueError(f"frames = {n}: expected at least 1")
    mod = scene.solver_module()
    if scene.solver is SolverKind.GRID:
        steps = scene.steps_per_frame or 1
        return mod.simulate_grid(scene.solver_params, out, n, scene.fps, steps, progress=progress,
                                 resume=resume)  # fmt: skip
    return mod.simulate_sph(scene.solver_params, out, n, scene.fps, progress=progress,
                            resume=resume)  # fmt: skip


def up_axis(scene: Scene) -> str:
    """The scene's vertical axis, ``"x"``, ``"y"`` or ``"z"`` (``[render] up``, default z)."""
    return str(scene.render.get("up", "z"))


def run_scene(
    scene: Scene,
    out: str | Path,
    frames: int | None = None,
    bubbles: bool = True,
    pictures: bool = True,
    resume: bool = False,
    progress: Callable[[str], Progress | None] | None = None,
) -> SceneRunSummary:
    """Run a scene end to end.

    Args:
        scene: A loaded scene (``scene.load_scene``).
        out: Output folder.
        frames: Number of frames (frame 0 is the initial state); default the scene's.
        bubbles: Run the bubble model and everything after it; False stops after the primary.
        pictures: Render frames, video and the statistics plot.
        resume: Continue an interrupted run into the same ``out``.
        progress: Called with a stage name (``STAGES``); returns that stage's
            ``(done, total)`` callback or None.

    Returns:
        A ``SceneRunSummary``.
    """
    from .cache import FrameCache

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = SceneRunSummary(out, scene)

    def stage(name: str):
        return progress(name) if progress else None

    def timed(name: str, fn):
        t0 = time.perf_counter()
        result = fn()
        summary.seconds[name] = time.perf_counter() - t0
        bar = bars.get(name)
        if bar is not None and hasattr(bar, "close"):
            bar.close()
        return result

    bars: dict[str, object] = {}
    flow = out / "flow.zarr"
    bars["simulate"] = stage("simulate")
    summary.primary = timed("simulate", lambda: simulate_primary(scene, flow, frames, resume,
                                                                 bars["simulate"]))  # fmt: skip
    summary.written["flow"] = flow
    if not bubbles:
        return summary

    from .pipeline import add_bubbles

    bars["bubbles"] = stage("bubbles")
    bar = bars["bubbles"]
    run = timed("bubbles", lambda: add_bubbles(
        flow, out, scene.bubble_params, resume=resume,
        progress=(lambda d, t, row=None: bar(d, t)) if bar else None))  # fmt: skip
    summary.stats = run.stats
    summary.written["bubbles"] = out / "bubbles"
    summary.written["stats"] = out / "stats.csv"
    cache = FrameCache.open(flow)
    indices = [int(i) for i in cache.indices]

    from .outputs import write_foam, write_surfaces

    bars["surfaces"] = stage("surfaces")
    theta2 = scene.bubble_params.theta2
    timed("surfaces", lambda: write_surfaces(out, cache, indices, scene.outputs.surface_threshold,
                                             theta2, resume, bars["surfaces"]))  # fmt: skip
    summary.written["surfaces"] = out / "surfaces"
    if scene.outputs.foam:
        bars["foam"] = stage("foam")
        timed("foam", lambda: write_foam(out, indices, resume=resume, progress=bars["foam"]))
        summary.written["foam"] = out / "foam"

    from .usd import write_usd

    bars["usd"] = stage("usd")
    summary.written["usd"] = timed("usd", lambda: write_usd(
        out, fps=scene.fps, up_axis=up_axis(scene).upper(), progress=bars["usd"]))  # fmt: skip
    if not pictures:
        return summary
    bars["render"] = stage("render")
    written = timed("render", lambda: render_outputs(out, scene, cache, bars["render"]))
    summary.written.update(written)
    return summary


def render_outputs(out: Path, scene: Scene | None, cache, progress: Progress | None = None) -> dict:
    """Frames, video and statistics plot of a run folder; returns the paths written."""
    from .preview import plot_stats, write_video
    from .render import camera_from_dict, render_frames

    cam_table = dict(scene.render) if scene is not None else {}
    up = cam_table.pop("up", None)
    camera = camera_from_dict(cam_table, f"{scene.path}: render") if scene else None
    solid = None
    if cache.grid is not None and cache.kind == "grid":
        solid = cache.frame(int(cache.indices[0])).cell_solid
    obstacles = (cache.grid, solid) if solid is not None and solid.any() else None
    frames = render_frames(out, camera=camera, up=up, obstacles=obstacles, progress=progress)
    fps = scene.fps if scene is not None else 25.0
    return {
        "frames": out / "frames",
        "video": write_video(out, fps=fps),
        "stats_plot": plot_stats(out),
        "n_frames": len(frames),
    }
