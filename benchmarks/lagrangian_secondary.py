"""Lagrangian secondary simulation cost per frame (paper Sec. 4.1, Figs. 3 and 4).

About 200,000 fluid particles on a jittered lattice (spacing 1 cm, kernel support 2 cm: about 33
neighbours) swirl about the vertical axis of a 0.58 x 0.58 x 0.6 m tank. Their gas fraction is
a rising, breathing plume: a medium core (``alpha_g`` up to 0.6) in a thin small-bubble shell, a
trail of fine gas (``alpha_g`` 0.02) below it and a gas layer (``alpha_g = 1``, large) on top,
tuned for about 3,000 small and 6,000 medium bubbles. The run goes on until the small-bubble count
is steady, then frames of 8 substeps are timed: everything the model does for a frame (per-particle
fractions of the new frame, the time interpolation and neighbour buckets, the 8 steps of Eqs. 5-8
and advection, the output test, the medium and large bubbles, the statistics). Making the frames
is outside the timing.

The paper: 56 ms per frame on an NVIDIA GTX 980. Our target: at most 40 ms on two CPU cores.
The last line is ``ms_per_frame=<median>``. With ``--scaling`` it first prints, for a quarter,
once and four times the particles (the cross-section scaled, the height kept), at one and at
two threads, the cost per particle per step (``ns_per_particle_step``) and the speed-up from one
thread to two.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from scaling import thread_scaling
from vfbubbles.core.frames import ParticleFrame
from vfbubbles.core.phases import Phases
from vfbubbles.models.lagrangian.model import (
    LagrangianBubbleModel,
    LagrangianParams,
    run_lagrangian,
)

PAPER_MS = 56.0
PHASES = Phases.two_phase("water", "air", 1000.0, 1.2)
DX = 0.01  # particle spacing, m
SHAPE = (58, 58, 60)  # 201,840 particles
FPS = 25.0


def make_scene(seed: int = 0, shape: tuple[int, int, int] = SHAPE):
    """Lattice positions with jitter, ids shuffled once (ids need not follow memory order)."""
    rng = np.random.default_rng(seed)
    axes = [(np.arange(n) + 0.5) * DX for n in shape]
    x0 = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    x0 += rng.uniform(-0.1, 0.1, x0.shape) * DX
    ids = rng.permutation(x0.shape[0]).astype(np.int64)
    return x0, ids


def frame_at(
    x0: np.ndarray, ids: np.ndarray, t: float, shape: tuple[int, int, int] = SHAPE
) -> ParticleFrame:
    """The particles at time ``t``: a swirl about the tank's axis and the plume's gas fraction
    (the plume's size in particle spacings whatever the tank's ``shape``)."""
    lx, ly, lz = (n * DX for n in shape)
    cx, cy = 0.5 * lx, 0.5 * ly
    rx, ry = x0[:, 0] - cx, x0[:, 1] - cy
    omega = 0.6  # rad/s
    ang = omega * t
    c, s = np.cos(ang), np.sin(ang)
    x = np.empty_like(x0)
    x[:, 0] = cx + c * rx - s * ry
    x[:, 1] = cy + s * rx + c * ry
    x[:, 2] = x0[:, 2]
    v = np.zeros_like(x0)
    v[:, 0] = -omega * (x[:, 1] - cy)
    v[:, 1] = omega * (x[:, 0] - cx)
    # The plume rises through the tank and breathes; the gas moves with the rise velocity.
    zc = 0.4 * lz + 0.05 * np.sin(2 * np.pi * 0.2 * t)
    rise = 0.05 * 2 * np.pi * 0.2 * np.cos(2 * np.pi * 0.2 * t)
    r_core = (1.0 + 0.03 * np.sin(2 * np.pi * 0.5 * t)) * 11.3 * DX
    d = np.sqrt((x[:, 0] - cx - 0.1) ** 2 + (x[:, 1] - cy) ** 2 + (x[:, 2] - zc) ** 2)
    alpha = np.where(d < r_core, 0.6 - 0.2 * d / r_core, 0.0)
    shell = (d >= r_core) & (d < r_core + 2.0 * DX)
    alpha[shell] = 0.05 + 0.2 * (1.0 - (d[shell] - r_core) / (2.0 * DX))
    trail = (np.hypot(x[:, 0] - cx - 0.1, x[:, 1] - cy) < 4.3 * DX) & (x[:, 2] < zc - r_core)
    alpha[trail] = 0.02
    alpha[x0[:, 2] > lz - 1.5 * DX] = 1.0  # the gas layer on top: large
    fr = np.stack([1.0 - alpha, alpha], axis=1)
    rho0 = fr @ PHASES.rest_density
    vg = v.copy()
    vg[:, 2] += np.where(alpha > 0, rise + 0.02, 0.0)  # slip: bubbles rise
    return ParticleFrame(t, ids, x, v, fr, rho0 * DX**3, rho0, 2.0 * DX, vg)


SUBSTEPS = 8  # the paper's Figs. 3 and 4


def measure(shape: tuple[int, int, int], warmup: int, n_frames: int):
    """(milliseconds per timed frame, their stats rows, large particles per frame, particles)."""
    x0, ids = make_scene(shape=shape)
    params = LagrangianParams(substeps=SUBSTEPS)
    n_total = warmup + n_frames
    frames = [(i, frame_at(x0, ids, i / FPS, shape)) for i in range(n_total)]
    model = LagrangianBubbleModel(PHASES, params)
    it = run_lagrangian(iter(frames), PHASES, params, model=model)
    times, rows, n_large = [], [], []
    for i in range(n_total):
        t0 = time.perf_counter()
        result = next(it)
        dt = time.perf_counter() - t0
        if i >= warmup:
            times.append(dt * 1e3)
            rows.append(result.stats)
            n_large.append(result.large["index"].size)
    return times, rows, n_large, x0.shape[0]


def scaling(warmup: int, n_frames: int) -> None:
    """Cost per particle per step at a quarter, once and four times the particles, and the
    speed-up from one thread to two (``scaling.thread_scaling``)."""

    def time_shape(shape):
        times, rows, _, n = measure(shape, warmup, n_frames)
        small = statistics.median(r["n_small"] for r in rows)
        return statistics.median(times), n, f"particles={n} n_small={small:.0f}"

    thread_scaling(SHAPE, time_shape, "particle", SUBSTEPS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warmup", type=int, default=12, help="frames before timing (default 12)")
    ap.add_argument("--frames", type=int, default=20, help="frames timed (default 20)")
    ap.add_argument("--scaling", action="store_true",
                    help="first time a quarter, once and four times the particles at one and two "
                         "threads (cost per particle per step, thread speed-up)")  # fmt: skip
    args = ap.parse_args()
    if args.scaling:
        scaling(args.warmup, args.frames)
    times, rows, n_large, n = measure(SHAPE, args.warmup, args.frames)
    ms = statistics.median(times)
    med = lambda key: statistics.median(r[key] for r in rows)  # noqa: E731
    print(f"particles={n} substeps={SUBSTEPS} frames_timed={len(times)}")
    print(f"n_small_median={med('n_small'):.0f} n_medium_median={med('n_medium'):.0f} "
          f"n_large_particles={statistics.median(n_large):.0f}")  # fmt: skip
    print(f"spawned_per_frame={med('spawned'):.0f} deleted_volume_per_frame={med('deleted_volume'):.0f} "
          f"deleted_region_per_frame={med('deleted_region'):.0f} "
          f"eq1_residual_median={med('eq1_residual'):.4f}")  # fmt: skip
    print(f"ms_per_frame_p10={sorted(times)[len(times) // 10]:.2f} "
          f"ms_per_frame_p90={sorted(times)[(9 * len(times)) // 10]:.2f}")  # fmt: skip
    print(f"paper_gpu_ms_per_frame={PAPER_MS} speedup_vs_paper={PAPER_MS / ms:.2f}")
    print(f"ms_per_frame={ms:.2f}")


if __name__ == "__main__":
    main()
