"""Cost of the primary (grid solver) and of the bubble model per frame on the pipe scene (Fig. 6).

The ``pipe`` scene (``src/vfbubbles/workflow/scenes/pipe.toml``: 20 x 20 x 100 cells, water:gas 7:3 at
the inlet, a box obstacle) is run with ``vfbubbles.solvers.grid.GridSolver`` at 25 frames/s and at
least 5 solver steps a frame (more where the CFL limit asks: the step count is printed). After
``--warmup`` frames (numba compiled, the flow past the obstacle set up), ``--frames`` frames are
timed: the solver steps plus the frame's cell-centre fields (``GridSolver.frame``); writing the
cache is not timed.

The Eulerian bubble model (``vfbubbles.models.eulerian.model.run_eulerian`` with the scene's ``[bubbles]``
parameters, 5 substeps a frame) then runs over all those frames, its numba kernels warmed on a
throw-away model first, and is timed over the same frames (bubbles as views, ``copy=False``, as
``benchmarks/eulerian_secondary.py`` does).

Prints ``primary_ms_per_frame=<median>``, ``bubbles_ms_per_frame=<median>`` and, last,
``overhead_percent=<100*bubbles/primary>``. The paper: the bubble model adds under 4%.

The bubble model's kernels run on numba's thread pool (``NUMBA_NUM_THREADS``, printed); on a
machine whose cores other work keeps busy a pool of two can be several times slower than one
thread, so the figure depends on the load: compare with ``benchmarks/eulerian_secondary.py``
run at the same time.
"""

from __future__ import annotations

import argparse
import statistics
import time
import tomllib
from importlib import resources

import numba

from vfbubbles import EulerianParams, run_eulerian
from vfbubbles.solvers.grid import GridSolver, params_from_dict

FPS = 25.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warmup", type=int, default=25, help="frames before timing (default 25)")
    ap.add_argument("--frames", type=int, default=20, help="frames timed (default 20)")
    args = ap.parse_args()
    scene = tomllib.loads(
        resources.files("vfbubbles.workflow.scenes").joinpath("pipe.toml").read_text()
    )
    params = params_from_dict(scene["solver"], "pipe.toml [solver]")
    steps_per_frame = int(scene["scene"]["steps_per_frame"])
    bubble_params = EulerianParams(**scene.get("bubbles", {}))

    solver = GridSolver(params)
    frames = [(0, solver.frame(0.0))]
    primary_ms, steps = [], []
    n_total = args.warmup + args.frames
    for i in range(1, n_total + 1):
        t0 = time.perf_counter()
        reports = solver.advance_to(i / FPS, steps_per_frame)
        frame = solver.frame(i / FPS)
        dt = time.perf_counter() - t0
        frames.append((i, frame))
        if i > args.warmup:
            primary_ms.append(dt * 1e3)
            steps.append(len(reports))

    warm = run_eulerian(solver.grid, iter(frames[:4]), bubble_params, copy=False)
    for _ in warm:
        pass
    bubble_ms, counts = [], []
    it = run_eulerian(solver.grid, iter(frames), bubble_params, copy=False)
    for i in range(len(frames)):
        t0 = time.perf_counter()
        result = next(it)
        dt = time.perf_counter() - t0
        if i > args.warmup:
            bubble_ms.append(dt * 1e3)
            counts.append(result.stats["n_small"] + result.stats["n_medium"])

    primary = statistics.median(primary_ms)
    bubbles = statistics.median(bubble_ms)
    print(f"grid={list(params.domain.cells)} frames_timed={len(primary_ms)} fps={FPS:g}")
    print(f"solver_steps_per_frame_min={min(steps)} max={max(steps)} (at least {steps_per_frame})")
    print(f"live_bubbles_median={int(statistics.median(counts))} substeps={bubble_params.substeps}")
    print(f"numba_threads={numba.get_num_threads()}")
    print(f"primary_ms_per_frame={primary:.1f}")
    print(f"bubbles_ms_per_frame={bubbles:.2f}")
    print(f"overhead_percent={100.0 * bubbles / primary:.2f}")


if __name__ == "__main__":
    main()
