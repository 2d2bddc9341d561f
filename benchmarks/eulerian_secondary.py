"""Eulerian secondary simulation cost per frame on the paper's Fig. 6 grid.

A 20 x 20 x 100 grid with the gas fraction near 0.3 and a swirling, rising flow
(``vfbubbles.solvers.synthetic``), run until the live bubble count is steady (at least 139,000, the
paper's Fig. 6 count), then timed over frames of 5 substeps each: correction (Eq. 9, Eq. 10,
deletion, spawning), advection, the time interpolation of the fields and the per-frame
statistics. Reading the frames and writing files are outside the timing.

Each frame's bubbles are taken as views (``run_eulerian(..., copy=False)``), valid until the next
frame is asked for: the use of a writer that writes every frame before going on, as the pipeline
does; a copy of every bubble per frame (``copy=True``, the default) costs about 2-3 ms more.

The paper: 33 ms per frame on an NVIDIA GTX 980. Our target: at most 10 ms on two CPU cores.
The last line is ``ms_per_frame=<median>``. With ``--scaling`` it first prints, for a quarter,
once and four times the cells (the cross-section scaled, the height kept), at one and at two
threads, the cost per bubble per step (``ns_per_bubble_step``) and the speed-up from one thread
to two.
"""

from __future__ import annotations

import argparse
import statistics
import time

from scaling import thread_scaling
from vfbubbles import EulerianBubbleModel, EulerianParams, run_eulerian
from vfbubbles.solvers.synthetic import swirl_frame, swirl_grid

PAPER_MS = 33.0
PAPER_BUBBLES = 139_000
SUBSTEPS = 5  # the paper's Fig. 6


def measure(
    shape: tuple[int, int, int], warmup: int, n_frames: int
) -> tuple[list[float], list[int]]:
    """Milliseconds per frame and live bubbles of each timed frame on the swirl grid ``shape``."""
    grid = swirl_grid(shape)
    params = EulerianParams(substeps=SUBSTEPS)
    n_total = warmup + n_frames
    frames = [(i, swirl_frame(grid, i / 25.0)) for i in range(n_total)]
    model = EulerianBubbleModel(grid, params)
    times, counts = [], []
    it = run_eulerian(grid, iter(frames), params, model=model, copy=False)
    for i in range(n_total):
        t0 = time.perf_counter()
        result = next(it)
        dt = time.perf_counter() - t0
        if i >= warmup:
            times.append(dt * 1e3)
            counts.append(result.stats["n_small"] + result.stats["n_medium"])
    return times, counts


def scaling(warmup: int, n_frames: int) -> None:
    """Cost per bubble per step at a quarter, once and four times the grid, and the speed-up
    from one thread to two (``scaling.thread_scaling``)."""

    def time_shape(shape):
        times, counts = measure(shape, warmup, n_frames)
        bubbles = statistics.median(counts)
        return statistics.median(times), bubbles, f"grid={shape} bubbles={int(bubbles)}"

    thread_scaling(swirl_grid().shape, time_shape, "bubble", SUBSTEPS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warmup", type=int, default=30, help="frames before timing (default 30)")
    ap.add_argument("--frames", type=int, default=40, help="frames timed (default 40)")
    ap.add_argument("--scaling", action="store_true",
                    help="first time a quarter, once and four times the grid at one and two "
                         "threads (cost per bubble per step, thread speed-up)")  # fmt: skip
    args = ap.parse_args()
    if args.scaling:
        scaling(args.warmup, args.frames)
    shape = swirl_grid().shape
    times, counts = measure(shape, args.warmup, args.frames)
    ms = statistics.median(times)
    print(f"grid={shape} substeps={SUBSTEPS} frames_timed={len(times)}")
    print(f"live_bubbles_min={min(counts)} live_bubbles_median={int(statistics.median(counts))} "
          f"(paper Fig. 6: {PAPER_BUBBLES})")  # fmt: skip
    print(f"ms_per_frame_p10={sorted(times)[len(times) // 10]:.2f} "
          f"ms_per_frame_p90={sorted(times)[(9 * len(times)) // 10]:.2f}")  # fmt: skip
    print(f"paper_gpu_ms_per_frame={PAPER_MS} speedup_vs_paper={PAPER_MS / ms:.2f}")
    if min(counts) < PAPER_BUBBLES:
        print(f"WARNING: fewer live bubbles than the paper's {PAPER_BUBBLES}")
    print(f"ms_per_frame={ms:.2f}")


if __name__ == "__main__":
    main()
