"""``--scaling`` of the bubble benchmarks: the workload at a quarter, once and four times its
size (the cross-section scaled, the height kept), each timed at one and at two threads.

Each benchmark gives :func:`thread_scaling` its base shape and a function that times one shape
and says, per frame, how many units (bubbles or particles) one step works on; printed per size
and thread count: milliseconds per frame, nanoseconds per unit per step, and the speed-up from
one thread to two.
"""

from __future__ import annotations

from collections.abc import Callable

import numba

#: Sizes relative to the benchmark's own workload.
SCALES = (0.25, 1.0, 4.0)


def scaled_shape(base: tuple[int, int, int], scale: float) -> tuple[int, int, int]:
    """``base`` with ``scale`` times its cross-section (the first two axes), its height kept."""
    side = max(1, round(base[0] * scale**0.5))
    return (side, side, base[2])


def thread_scaling(
    base: tuple[int, int, int],
    time_shape: Callable[[tuple[int, int, int]], tuple[float, float, str]],
    unit: str,
    substeps: int,
) -> None:
    """Print the cost of each of :data:`SCALES` at one and two threads.

    Args:
        base: The benchmark's shape (cells or particles per axis).
        time_shape: Times a shape: ``(ms per frame, units per step, text for the line)``.
        unit: What a unit is, for the figure's name (``"bubble"``, ``"particle"``).
        substeps: Secondary steps per frame.
    """
    threads = [t for t in (1, 2) if t <= numba.config.NUMBA_NUM_THREADS]
    for scale in SCALES:
        shape = scaled_shape(base, scale)
        ms = {}
        for t in threads:
            numba.set_num_threads(t)
            ms[t], units, text = time_shape(shape)
            print(f"scale={scale:g} {text} threads={t} ms_per_frame={ms[t]:.2f} "
                  f"ns_per_{unit}_step={ms[t] * 1e6 / (units * substeps):.1f}")  # fmt: skip
        if len(ms) == 2:
            print(f"scale={scale:g} speedup_1_to_2_threads={ms[1] / ms[2]:.2f}")
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
