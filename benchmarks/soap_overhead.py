"""Cost of the Lagrangian bubble model coupled to the built-in SPH solver, on the soap scene.

``vfbubbles.solvers.sph.simulate_sph`` runs the scene ``src/vfbubbles/workflow/scenes/soap.toml`` (its
``[solver]`` table through ``vfbubbles.solvers.sph.params_from_dict``, with the ``[preview]`` tables
deep-merged over the file at ``--quality preview``, the default: ``vfbubbles.workflow.scene.load_scene``)
into a temporary frame cache. Its ``on_step`` callback feeds every primary step's particles to
``vfbubbles.models.coupled.CoupledBubbles`` (the scene's ``[bubbles]`` parameters, one secondary step
per primary step: ``run_lagrangian`` with ``substeps = 1`` over the primary steps), which does
Eqs. 5-8, the advection, the output test, the medium and large bubbles and the statistics.

The gas needs time to rise and spread, so the bubble model joins at ``--start`` simulated
seconds (its first step there spawns the bubbles of the gas present, as a run's first frame
does) and the timing covers the primary steps from then to the last frame. Timed, with timers
wrapped around ``SphSolver`` methods in this process only, per coupled primary step:

* primary: the ``SphSolver.step`` (the solver's own work);
* bubble model: ``CoupledBubbles.step`` inside the callback;
* coupling frame: the ``SphSolver.frame()`` that ``advance`` builds for the callback (only a
  coupled run builds it), counted on the bubble side.

Stored frames, cache writes and checkpoints are not counted. A short run of the same scene into
another temporary cache warms numba first (untimed). On a machine shared with
other jobs the totals swing with its load (numba's parallel kernels wait for descheduled
threads; the bubble model's many small kernels suffer most), so ratios of the medians and 10th percentiles of the
per-step times are printed too, with the load average (they miss the primary's occasional
neighbour-list rebuilds, so the totals are the measure on a quiet machine); ``--threads 1``
avoids the waits.

The same run is then made again with the bubble model at the paper's rate, the scene's
``[bubbles] substeps`` (8) steps a frame (``simulate_sph(on_step_interval=...)``, as
``vfbubbles simulate --coupled --coupled-steps 8``): the weakly compressible solver takes about
220 to 270 steps a frame at preview size, so one bubble step per primary step is some 30 times the
paper's coupling. Printed as ``overhead_percent_8_steps_a_frame=``. The last line is the
every-step figure, ``overhead_percent=<(bubble model + coupling frames) / primary * 100>`` over
the timed steps (primary: every solver step ending after ``--start``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from vfbubbles.core.frames import ParticleFrame
from vfbubbles.models.coupled import CoupledBubbles
from vfbubbles.workflow.scene import Scene, load_scene, scenes_dir

SCENE = scenes_dir() / "soap.toml"


class Timers:
    """Wall-clock timers around ``SphSolver.step`` and ``SphSolver.frame`` (this process only)."""

    def __init__(self) -> None:
        from vfbubbles.solvers.sph import SphSolver

        self.cls = SphSolver
        self.orig_step, self.orig_frame = SphSolver.step, SphSolver.frame
        self.last_step_s = 0.0
        self.last_frame_s = 0.0
        self.n_steps = 0
        self.since: float | None = None  # count primary time of the steps that end after this
        self.primary_s = 0.0
        self.primary_steps = 0
        timers = self

        def step(solver, *args, **kwargs):
            t0 = time.perf_counter()
            try:
                return timers.orig_step(solver, *args, **kwargs)
            finally:
                timers.last_step_s = time.perf_counter() - t0
                timers.n_steps += 1
                if timers.since is not None and solver.time >= timers.since - 1e-12:
                    timers.primary_s += timers.last_step_s
                    timers.primary_steps += 1

        def frame(solver, *args, **kwargs):
            t0 = time.perf_counter()
            try:
                return timers.orig_frame(solver, *args, **kwargs)
            finally:
                timers.last_frame_s = time.perf_counter() - t0

        SphSolver.step, SphSolver.frame = step, frame

    def restore(self) -> None:
        self.cls.step, self.cls.frame = self.orig_step, self.orig_frame


class Coupler:
    """The ``on_step`` callback: one bubble-model step per primary step from ``start`` on, timed."""

    def __init__(self, phases, bparams, timers: Timers, start: float) -> None:
        self.bubbles = CoupledBubbles(phases, bparams)
        self.timers, self.start = timers, start
        self.primary_s: list[float] = []
        self.model_s: list[float] = []
        self.frame_s: list[float] = []
        self.stats: list[dict] = []
        self.n_particles: list[int] = []

    def __call__(self, frame: ParticleFrame) -> None:
        if frame.time < self.start - 1e-12:
            return
        self.primary_s.append(self.timers.last_step_s)  # the step that made this frame
        self.frame_s.append(self.timers.last_frame_s)  # advance() built the frame for this call
        t0 = time.perf_counter()
        result = self.bubbles.step(frame)
        self.model_s.append(time.perf_counter() - t0)
        self.stats.append(result.stats)
        self.n_particles.append(frame.n_particles)


def run(scene: Scene, n_frames: int, start: float, cache: Path,
        steps_per_frame: int | None = None) -> tuple[Coupler, float, dict]:  # fmt: skip
    """``simulate_sph`` of the scene with the coupled bubble model from ``start`` s on, at
    every primary step or ``steps_per_frame`` times a frame."""
    from vfbubbles.solvers import sph as sphsolver
    from vfbubbles.solvers.sph.simulate import phases_of

    params = scene.solver_params
    timers = Timers()
    timers.since = start
    interval = 1.0 / (scene.fps * steps_per_frame) if steps_per_frame else 0.0
    try:
        coupler = Coupler(phases_of(params), scene.bubble_params, timers, start)
        t0 = time.perf_counter()
        summary = sphsolver.simulate_sph(params, cache, n_frames, scene.fps, on_step=coupler,
                                         on_step_interval=interval)  # fmt: skip
        wall = time.perf_counter() - t0
    finally:
        timers.restore()
    summary["primary_steps_all"] = timers.n_steps
    summary["primary_s"] = timers.primary_s
    summary["primary_steps"] = timers.primary_steps
    return coupler, wall, summary


def _p10(xs: list[float]) -> float:
    return sorted(xs)[len(xs) // 10]


def _loadavg() -> str:
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, default=SCENE, help="scene file (default soap.toml)")
    ap.add_argument("--quality", choices=("preview", "full"), default="preview")
    ap.add_argument("--start", type=float, default=0.8,
                    help="simulated time at which the bubble model joins, s (default 0.8)")  # fmt: skip
    ap.add_argument("--frames", type=int, default=None,
                    help="stored frames to simulate, frame 0 included (default: 0.2 s past "
                         "--start, at most the scene's)")  # fmt: skip
    ap.add_argument("--threads", type=int, default=None,
                    help="numba threads (default: all cores)")  # fmt: skip
    ap.add_argument("--warm-frames", type=int, default=2,
                    help="frames of the untimed warm-up run (default 2)")  # fmt: skip
    args = ap.parse_args()
    if args.threads is not None:
        import numba

        numba.set_num_threads(args.threads)
    scene = load_scene(args.scene, args.quality)
    if scene.model != "lagrangian":
        raise SystemExit(f"{args.scene}: scene.solver is {scene.solver.value!r}, expected 'sph'")
    fps = scene.fps
    n_frames = args.frames
    if n_frames is None:
        n_frames = min(scene.frames, round((args.start + 0.2) * fps) + 1)
    if not (n_frames - 1) / fps > args.start:
        raise SystemExit(f"--frames {n_frames} ends at {(n_frames - 1) / fps} s, not after --start")
    load0 = _loadavg()
    with tempfile.TemporaryDirectory(prefix="soap_overhead_") as tmp:
        warm = min(args.warm_frames, n_frames)
        run(scene, warm, 0.0, Path(tmp) / "warm.zarr")  # numba compilation, untimed
        coupler, wall, summary = run(scene, n_frames, args.start, Path(tmp) / "flow.zarr")
        rate = scene.bubble_params.substeps
        paper, _, paper_summary = run(scene, n_frames, args.start, Path(tmp) / "flow8.zarr",
                                      steps_per_frame=rate)  # fmt: skip
    steps = len(coupler.model_s)
    if not steps:
        raise SystemExit("no primary step after --start")
    primary, model, frames = summary["primary_s"], sum(coupler.model_s), sum(coupler.frame_s)
    last = coupler.stats[-1]
    n = coupler.n_particles
    print(f"scene={args.scene.name} solver_params_digest={scene.solver_params.digest()[:12]} "
          f"quality={args.quality} frames={n_frames} fps={fps} "
          f"start_s={args.start} end_s={summary['sim_time_s']:.4f} "
          f"primary_steps_all={summary['primary_steps_all']} timed_steps={steps} "
          f"particles_first={n[0]} particles_last={n[-1]} cpus={os.cpu_count()} "
          f"threads={args.threads or 'all'} "
          f"loadavg_start={load0} loadavg_end={_loadavg()}")  # fmt: skip
    print(f"n_small_first={coupler.stats[0]['n_small']} n_small_last={last['n_small']} "
          f"n_medium_last={last['n_medium']} spawned_total={sum(s['spawned'] for s in coupler.stats)} "
          f"eq1_residual_last={last['eq1_residual']:.4f}")  # fmt: skip
    print(f"per_step_ms median: primary={statistics.median(coupler.primary_s) * 1e3:.3f} "
          f"bubble={statistics.median(coupler.model_s) * 1e3:.3f} "
          f"frame={statistics.median(coupler.frame_s) * 1e3:.3f}; p10: "
          f"primary={_p10(coupler.primary_s) * 1e3:.3f} bubble={_p10(coupler.model_s) * 1e3:.3f} "
          f"frame={_p10(coupler.frame_s) * 1e3:.3f}")  # fmt: skip
    med = statistics.median
    p50 = (med(coupler.model_s) + med(coupler.frame_s)) / med(coupler.primary_s) * 100
    p10 = (_p10(coupler.model_s) + _p10(coupler.frame_s)) / _p10(coupler.primary_s) * 100
    print(f"overhead_percent_median={p50:.2f} overhead_percent_p10={p10:.2f} (from the medians and "
          "10th percentiles of the per-step times: less disturbed by a loaded machine, but blind "
          "to the primary's occasional neighbour rebuilds)")  # fmt: skip
    print(f"wall_s={wall:.3f} timed: primary_s={primary:.3f} bubble_model_s={model:.3f} "
          f"coupling_frames_s={frames:.3f}")  # fmt: skip
    print(f"bubble_model_only_percent={model / primary * 100:.2f}")
    p_model, p_frames = sum(paper.model_s), sum(paper.frame_s)
    p_primary = paper_summary["primary_s"]
    last8 = paper.stats[-1]
    print(f"at the paper's rate, {rate} bubble steps a frame (the scene's [bubbles] substeps): "
          f"bubble_steps={len(paper.model_s)} primary_steps={paper_summary['primary_steps']} "
          f"primary_s={p_primary:.3f} bubble_model_s={p_model:.3f} "
          f"coupling_frames_s={p_frames:.3f} n_small_last={last8['n_small']} "
          f"n_medium_last={last8['n_medium']}")  # fmt: skip
    print(f"overhead_percent_{rate}_steps_a_frame={(p_model + p_frames) / p_primary * 100:.2f}")
    print(f"overhead_percent={(model + frames) / primary * 100:.2f}")


if __name__ == "__main__":
    main()
