"""Terminal rise velocity of one resolved gas pocket in still liquid, against Davies and Taylor.

A sphere of gas (``--diameter``, default 2.4 cm, at least ``--across`` = 8 particle spacings
across) is released 3 diameters above the floor of a still tank of the ``soap`` scene's liquid
(its solver settings: phases and densities, kernel, viscosity, drift, sound speed, gas
stiffness; the tank 5 diameters wide, so that the walls slow a cap little, and 8 deep). The
escape of gas at the free surface is off (the pocket is timed before it gets there). Every
``--dt-out`` the benchmark finds the pocket: the particles with ``c_g >= theta2`` (the large
category, the soap scene's ``theta2``), their connected components (particles within 1.5
spacings), the biggest; it prints the time, that component's centroid height and share of the
large particles, and the number of components.

The reference is the spherical-cap law of Davies and Taylor (1950), ``U = 0.707 sqrt(g d)``
with ``d`` the volume-equivalent diameter of the gas (Eotvos number ``rho g d^2 / sigma`` about
80 for 2.4 cm in water: the cap regime, where the law holds within about 10 %, Clift, Grace and
Weber 1978, Fig. 2.5). Our rise velocity is the slope of a straight-line fit of the biggest
component's centroid height from ``--fit-from`` (after the start-up) until it comes within 1.5
diameters of the surface; the slope over the fit's last third is printed beside it
(``u_last_third``: about ``u`` once the rise is terminal, above it while it still accelerates). Gas is counted
as ``V0 sum alpha_g``: its change over the run over the initial volume is printed
(``gas_change``, the issue's 1e-9). The last line is ``rise_ratio=<ours / Davies-Taylor>``
(the issue's target: 0.8 to 1.2).

Measured 2026-12-22 (the issue's figure is not reached). With the default 8 spacings across
(102,400 particles) the weakly compressible step is about 1.5e-5 s (the gas's sound speed,
``sqrt(gas_stiffness rho_l / rho_g)`` = 4.1 times the liquid's), so 0.4 s takes over an hour on
two cores; with ``--pressure dfsph`` the pocket shoots up at 0.75 m/s and breaks into 25 regions
within 0.04 s. With ``--across 4`` (12,800 particles, about 150 s a run), ``--t-end 0.5
--fit-from 0.2``:

* the scene's settings: the pocket's gas slips out as dispersed gas and no particle is large
  after 0.1 s (``rise_ratio=nan``); with ``--drift hindrance=8`` it holds until liquid seeping
  in takes its ``alpha_g`` below 0.989 (``c_g = theta2`` at this density ratio) at 0.36 s;
* ``--drift hindered_by=resolved``: pure gas to the end, ``rise_ratio=0.526``
  (``u_last_third`` 0.217 m/s against ``u`` 0.179: still accelerating); with
  ``--drift hindrance=0`` too, 0.599;
* ``--drift hindered_by=resolved --viscosity 1e-4`` (the scene's 5e-4 puts the law's speed at
  a Reynolds number of about 16, below the cap regime): ``rise_ratio=0.809``, but
  ``u_last_third`` 0.396 m/s, above the law's 0.340: the pocket still accelerates when it nears
  the surface, so this is no terminal velocity; in a tank 14 diameters deep (a larger sound
  speed) the same pocket rose at only 0.08 m/s over 0.4 s. The rise depends on the numerics.

Usage::

    python benchmarks/large_bubble_rise.py [--diameter 0.024] [--across 8] [--t-end 0.4]
        [--pressure wcsph|dfsph] [--drift NAME=VALUE ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from vfbubbles.core.phases import mass_fractions
from vfbubbles.solvers.sph import SphSolver
from vfbubbles.solvers.sph.params import DomainParams, EscapeParams, FluidBlock
from vfbubbles.workflow.scene import load_scene

#: Davies and Taylor (1950): U = DAVIES_TAYLOR sqrt(g d), d the volume-equivalent diameter.
DAVIES_TAYLOR = 0.707
#: Tank width and depth, and the pocket centre's height, in pocket diameters.
TANK_WIDTH = 5.0
TANK_DEPTH = 8.0
RELEASE_HEIGHT = 3.0
#: The velocity fit ends where the pocket's centroid comes this many diameters below the
#: liquid's surface (the surface slows it).
SURFACE_CLEARANCE = 1.5
#: Two large particles closer than this many spacings belong to one pocket.
LINK_SPACINGS = 1.5


def tank_solver(
    diameter: float,
    across: int,
    pressure: str | None,
    drift: dict[str, float | str] | None = None,
    viscosity: float | None = None,
) -> tuple[SphSolver, float]:
    """The soap scene's solver on a still tank with a gas sphere (``drift``: fields of its
    ``DriftParams`` replaced; ``viscosity``: its kinematic viscosity, m^2/s); returns it and
    ``theta2``."""
    scene = load_scene("soap")
    base = scene.solver_params
    base = dataclasses.replace(base, drift=dataclasses.replace(base.drift, **(drift or {})))
    if viscosity is not None:
        base = dataclasses.replace(base, viscosity=viscosity)
    radius = diameter / across / 2.0
    width, depth = TANK_WIDTH * diameter, TANK_DEPTH * diameter
    params = dataclasses.replace(
        base,
        particle_radius=radius,
        domain=DomainParams(
            (0.0, 0.0, 0.0), (width, width, depth + 2 * diameter), base.domain.walls
        ),
        fluid_blocks=(FluidBlock((0.0, 0.0, 0.0), (width, width, depth), (1.0, 0.0)),),
        nozzles=(),
        reactions=(),
        escape=EscapeParams(enabled=False),
        sound_speed=max(base.sound_speed, math.sqrt(100 * 9.81 * depth)),
        settle_time=0.0,
        lattice_jitter=0.0,
        pressure=pressure or base.pressure,
    )
    solver = SphSolver(params)
    centre = np.array([width / 2, width / 2, RELEASE_HEIGHT * diameter])
    inside = np.linalg.norm(solver.particles.x - centre, axis=1) <= diameter / 2
    ig = solver.model.ig
    solver.particles.alpha[inside] = 0.0
    solver.particles.alpha[inside, ig] = 1.0
    solver.model.update_rest_properties(solver.particles)
    solver.gas_initial_m3 = solver.gas_volume_m3()
    return solver, scene.bubble_params.theta2


def pocket(solver: SphSolver, theta2: float) -> tuple[float, float, int]:
    """The biggest connected region of large particles: centroid height, m; its share of the
    large particles; the number of regions."""
    s, m = solver.particles, solver.model
    cg = mass_fractions(s.alpha, m.phase_density)[:, m.ig]
    x = s.x[cg >= theta2]
    if x.shape[0] == 0:
        return math.nan, 0.0, 0
    pairs = cKDTree(x).query_pairs(LINK_SPACINGS * m.params.spacing, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(x.shape[0], x.shape[0])
    )
    n, label = connected_components(graph, directed=False)
    sizes = np.bincount(label)
    big = int(np.argmax(sizes))
    return float(x[label == big, 2].mean()), float(sizes[big] / x.shape[0]), int(n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--diameter", type=float, default=0.024, help="pocket diameter, m")
    ap.add_argument("--across", type=int, default=8, help="particle spacings across the pocket")
    ap.add_argument("--t-end", type=float, default=0.4, help="simulated time, s")
    ap.add_argument("--dt-out", type=float, default=0.02, help="sampling interval, s")
    ap.add_argument("--fit-from", type=float, default=0.1, help="start of the velocity fit, s")
    ap.add_argument("--pressure", choices=("wcsph", "dfsph"), default=None,
                    help="pressure solver (default: the soap scene's)")  # fmt: skip
    ap.add_argument("--drift", action="append", default=[], metavar="NAME=VALUE",
                    help="replace a field of the scene's [solver.drift] (e.g. hindrance=4, hindered_by=resolved)")  # fmt: skip
    ap.add_argument("--viscosity", type=float, default=None,
                    help="kinematic viscosity, m^2/s (default: the scene's, 5e-4: a Reynolds "
                         "number of about 16 for the law's speed, below the cap regime)")  # fmt: skip
    args = ap.parse_args()
    drift: dict[str, float | str] = {}
    for item in args.drift:
        name, _, value = item.partition("=")
        try:
            drift[name] = float(value)
        except ValueError:  # a choice, e.g. hindered_by=resolved
            drift[name] = value

    solver, theta2 = tank_solver(args.diameter, args.across, args.pressure, drift, args.viscosity)
    gas0 = solver.gas_initial_m3
    d = (6.0 * gas0 / math.pi) ** (1.0 / 3.0)
    u_ref = DAVIES_TAYLOR * math.sqrt(9.81 * d)
    print(f"{solver.n_particles} particles, spacing {solver.params.spacing * 1e3:.2f} mm, "
          f"d_eq {d * 100:.2f} cm, Davies-Taylor U {u_ref:.3f} m/s, theta2 {theta2}")  # fmt: skip
    rows = []
    t0 = time.perf_counter()
    n_out = round(args.t_end / args.dt_out)
    for k in range(n_out + 1):
        solver.advance(k * args.dt_out)
        z, share, n = pocket(solver, theta2)
        rows.append((solver.time, z))
        most = float(solver.particles.alpha[:, solver.model.ig].max())
        print(f"t={solver.time:.3f} s  z={z:.4f} m  biggest={share:.2f} of the large particles  "
              f"regions={n}  most alpha_g={most:.4f}  steps={solver.n_steps}", flush=True)  # fmt: skip
    wall = time.perf_counter() - t0
    t, z = np.array(rows).T
    # the fit ends where the pocket comes within SURFACE_CLEARANCE diameters of the surface
    below = z <= TANK_DEPTH * args.diameter - SURFACE_CLEARANCE * args.diameter
    fit = np.flatnonzero((t >= args.fit_from) & np.isfinite(z) & below)
    u = float(np.polyfit(t[fit], z[fit], 1)[0]) if fit.size >= 2 else math.nan
    # the slope over the fit's last third against the whole: near 1 once the rise is terminal
    late = fit[2 * fit.size // 3 :]
    u_late = float(np.polyfit(t[late], z[late], 1)[0]) if late.size >= 2 else math.nan
    change = abs(solver.gas_volume_m3() - gas0) / gas0
    print(f"wall_s={wall:.1f} fit_s={t[fit[0]] if fit.size else math.nan:.3f}.."
          f"{t[fit[-1]] if fit.size else math.nan:.3f} u={u:.4f} u_last_third={u_late:.4f} "
          f"u_davies_taylor={u_ref:.4f} gas_change={change:.3e}")  # fmt: skip
    print(f"rise_ratio={u / u_ref:.3f}")


if __name__ == "__main__":
    main()
