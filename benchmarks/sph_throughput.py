"""Built-in SPH solver against SPlisHSPlasH (DFSPH) on the same dam break, same run, same machine.

The scene is SPlisHSPlasH's bundled ``DamBreakModel.json`` at particle radius 0.0125 m (about
59,000 particles): a 1 x 1 x 1 m water block at the left wall of a 4 x 3 x 1.5 m box, gravity
-9.81 m/s^2 along y. Ours is ``vfbubbles.solvers.sph.SphSolver(dambreak_params(0.0125))``; both
geometries are printed so a reader sees whether they match.

Each solver runs ``--seconds`` of simulated time from rest. Timed: from the end of the first step
to the end of the run (SPlisHSPlasH: from its first step callback; scene loading, boundary maps,
particle sampling and our numba compilation are outside; ours is warmed by a short untimed run of
its own first). Reported for each: particles, steps, ``particle_updates_per_second`` (particles x
timed steps / timed wall seconds) and ``wall_per_sim_second`` (timed wall seconds / timed
simulated seconds). Both take their own adaptive (CFL) steps, so the second figure is the one
that compares the work to simulate the same motion. Process CPU seconds (all threads) per
simulated second and steps per simulated second are printed too (``cpu_speed_ratio``: a machine
shared with other jobs disturbs it less than the wall-clock ratio), with the load average at the
start and end.

SPlisHSPlasH runs in a subprocess (``benchmarks/splishsplash_dambreak.py``: ``LD_PRELOAD`` for
the wheel, ``runSimulation()`` with a per-step callback). It needs the ``bench`` extra
(``pip install -e '.[bench]'``); ``--ours-only`` skips it.
Ours runs the pressure solver of ``dambreak_params`` (DFSPH, as the scene file; the same
tolerances); ``--pressure wcsph`` runs the weakly compressible one instead
(``SphParams.pressure``); ``steps_per_sim_second`` is in ``ours_extra``.

Target: ``speed_ratio`` at least 1.0 (SPlisHSPlasH DFSPH took about 41 s per simulated second on
two cores here). The last line is ``speed_ratio=<their wall per simulated second / ours>``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from splishsplash_dambreak import (
    PARTICLE_RADIUS,
    bundled_scene,
    run_splishsplash,
    scene_geometry,
)

REFERENCE_WALL_PER_SIM_SECOND = 41.0  # SPlisHSPlasH DFSPH, two cores, full dam break (issue 6)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    try:
        import numpy as np

        if isinstance(v, np.ndarray):
            return _fmt(v.tolist())
    except ImportError:  # pragma: no cover
        pass
    return str(v)


def _loadavg() -> str:
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


def our_geometry(params) -> dict:
    """Box, water block and gravity of our ``dambreak_params``, as SPlisHSPlasH's are printed.

    Our fluid block holds the particle centres; SPlisHSPlasH's block is the water's outline with
    centres at least one radius inside, so ``water_lo``/``water_hi`` here are ours widened by one
    particle radius (``fill_lo``/``fill_hi`` are our block as given).
    """
    r = float(params.particle_radius)
    fb = params.fluid_blocks[0]
    return {
        "box_lo": list(params.domain.lo),
        "box_hi": list(params.domain.hi),
        "water_lo": [v - r for v in fb.lo],
        "water_hi": [v + r for v in fb.hi],
        "gravity": list(params.gravity),
        "fill_lo": list(fb.lo),
        "fill_hi": list(fb.hi),
        "fluid_blocks": len(params.fluid_blocks),
        "walls": "".join(params.domain.walls),
        "support": float(params.support),
        "sound_speed": float(params.sound_speed),
        "max_dt": float(params.max_dt),
        "cfl": float(params.cfl),
    }


def run_ours(seconds: float, radius: float, warm_seconds: float, threads: int | None,
             pressure: str | None = None) -> dict:  # fmt: skip
    """Our solver on the dam break: warm (untimed), then ``seconds`` simulated, timed
    (``pressure``: ``SphParams.pressure``, default that of ``dambreak_params``)."""
    import dataclasses

    import numba

    from vfbubbles.solvers.sph import SphSolver, dambreak_params

    if threads is not None:
        numba.set_num_threads(int(threads))

    params = dambreak_params(particle_radius=radius)
    if pressure is not None:
        params = dataclasses.replace(params, pressure=pressure)
    warm = SphSolver(params)
    t0 = time.perf_counter()
    warm.advance(warm_seconds)  # numba compilation and caches, untimed
    warm_wall = time.perf_counter() - t0
    del warm
    t0 = time.perf_counter()
    solver = SphSolver(params)
    setup = time.perf_counter() - t0
    solver.step()  # the first step stays out of the timing, as SPlisHSPlasH's does
    t_sim0, steps0 = float(solver.time), int(solver.n_steps)
    t0, c0 = time.perf_counter(), time.process_time()
    solver.advance(seconds)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = int(solver.n_steps) - steps0
    span = float(solver.time) - t_sim0
    n = int(solver.n_particles)
    return {
        "solver": "vfbubbles.sphsolver",
        "particles": n,
        "steps_total": int(solver.n_steps),
        "steps_timed": steps,
        "sim_seconds_total": float(solver.time),
        "sim_seconds_timed": span,
        "wall_seconds_timed": wall,
        "cpu_seconds_timed": cpu,
        "setup_seconds": setup,
        "warm_seconds": warm_wall,
        "wall_per_sim_second": wall / span,
        "particle_updates_per_second": n * steps / wall,
        "geometry": our_geometry(params),
        "pressure": params.pressure,
        "steps_per_sim_second": steps / span,
    }


def report(tag: str, res: dict) -> None:
    keys = ("particles", "steps_timed", "sim_seconds_timed", "wall_seconds_timed",
            "particle_updates_per_second", "wall_per_sim_second")  # fmt: skip
    print(f"{tag}: solver={res['solver']!r} " + " ".join(f"{k}={_fmt(res[k])}" for k in keys))
    extra = ("cpu_seconds_timed", "steps_total", "sim_seconds_total", "setup_seconds", "warm_seconds",
             "first_step_seconds", "particle_radius", "pressure", "steps_per_sim_second")  # fmt: skip
    print(f"{tag}_extra: " + " ".join(f"{k}={_fmt(res[k])}" for k in extra if k in res))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.25,
                    help="simulated seconds per solver (default 0.25)")  # fmt: skip
    ap.add_argument("--radius", type=float, default=PARTICLE_RADIUS,
                    help=f"particle radius, m (default {PARTICLE_RADIUS})")  # fmt: skip
    ap.add_argument("--warm-seconds", type=float, default=0.005,
                    help="simulated seconds of our untimed warm-up run (default 0.005)")  # fmt: skip
    ap.add_argument("--threads", type=int, default=None,
                    help="threads of each solver (SPlisHSPlasH's OMP_NUM_THREADS, numba's "
                         "set_num_threads; default: all cores)")  # fmt: skip
    ap.add_argument("--pressure", choices=("wcsph", "dfsph"), default=None,
                    help="our pressure solver (default: that of dambreak_params)")  # fmt: skip
    ap.add_argument("--ours-only", action="store_true", help="skip SPlisHSPlasH")
    ap.add_argument("--theirs-only", action="store_true", help="skip our solver")
    args = ap.parse_args()
    print(f"loadavg_start={_loadavg()} seconds={args.seconds} particle_radius={args.radius} "
          f"cpus={os.cpu_count()} threads={args.threads or 'all'} "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')} "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'unset')}")  # fmt: skip
    theirs = ours = None
    if not args.ours_only:
        theirs = run_splishsplash(args.seconds, args.radius, threads=args.threads)
        report("splishsplash", theirs)
        g = theirs["geometry"]
    else:
        import json

        try:
            g = scene_geometry(json.loads(bundled_scene().read_text()))
        except SystemExit as e:  # pysplishsplash not installed: nothing to compare with
            print(f"splishsplash_geometry: n/a ({e})")
            g = None
    if g is not None:
        print("splishsplash_geometry: " + " ".join(f"{k}={_fmt(v)}" for k, v in g.items()))
    if not args.theirs_only:
        ours = run_ours(args.seconds, args.radius, args.warm_seconds, args.threads,
                        args.pressure)  # fmt: skip
        report("ours", ours)
        print("ours_geometry: " + " ".join(f"{k}={_fmt(v)}" for k, v in ours["geometry"].items()))
    print(
        f"loadavg_end={_loadavg()} (1/5/15 min; the timings are only as good as the machine is idle)"
    )
    if ours is not None and g is not None:
        og = ours["geometry"]
        same = all(
            len(g[k]) == len(og[k])
            and all(abs(a - b) < 1e-9 for a, b in zip(g[k], og[k], strict=True))
            for k in ("box_lo", "box_hi", "water_lo", "water_hi", "gravity")
        )
        print(f"geometry_match={same}")
    if theirs is not None and ours is not None:
        print(f"particles_match={theirs['particles'] == ours['particles']}")
        print(f"particle_update_ratio={ours['particle_updates_per_second'] / theirs['particle_updates_per_second']:.3f} "
              f"(ours / theirs; reference SPlisHSPlasH wall per simulated second on two cores: "
              f"{REFERENCE_WALL_PER_SIM_SECOND} s)")  # fmt: skip
        cpu_t = theirs["cpu_seconds_timed"] / theirs["sim_seconds_timed"]
        cpu_o = ours["cpu_seconds_timed"] / ours["sim_seconds_timed"]
        print(f"cpu_per_sim_second: theirs={cpu_t:.4g} ours={cpu_o:.4g} cpu_speed_ratio={cpu_t / cpu_o:.3f} "
              f"steps_per_sim_second: theirs={theirs['steps_timed'] / theirs['sim_seconds_timed']:.4g} "
              f"ours={ours['steps_timed'] / ours['sim_seconds_timed']:.4g}")  # fmt: skip
        print(f"speed_ratio={theirs['wall_per_sim_second'] / ours['wall_per_sim_second']:.3f}")


if __name__ == "__main__":
    main()
