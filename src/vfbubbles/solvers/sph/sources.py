"""Where the SPH solver's particles come from: the initial lattice and the gas nozzles."""

from __future__ import annotations

import math

import numpy as np

from vfbubbles.solvers.sph.boundary import inside_solids
from vfbubbles.solvers.sph.model import SphModel

#: Random candidate points per emitted particle, and the smallest gap to other particles at which
#: a nozzle emits (a fraction of the spacing 2r; the pressure then makes room).
EMIT_CANDIDATES = 16
EMIT_MIN_GAP = 0.5
#: Most particles one nozzle places in one step.
EMIT_MAX_PER_STEP = 64
#: Tolerance of the lattice count per block (a block edge on a lattice plane counts it).
LATTICE_EPS = 1e-9


def initial_lattice(model: SphModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The initial fluid: the ``SphParams.fluid_blocks`` filled with a cubic lattice of spacing
    ``2r`` (outside solids and the box; where blocks overlap, the later block's particle wins),
    jittered by ``lattice_jitter`` spacings (normal draws of ``rng``).

    Returns:
        ``(x, alpha)``: positions, (n, 3) float64, m; fractions, (n, K) float64.
    """
    p = model.params
    s = p.spacing
    xs, alphas = [], []
    for block in p.fluid_blocks:
        lo = np.asarray(block.lo, dtype=np.float64)
        hi = np.asarray(block.hi, dtype=np.float64)
        n = np.maximum(np.floor((hi - lo) / s + LATTICE_EPS).astype(np.int64), 0)
        axes = [lo[c] + (np.arange(n[c]) + 0.5) * s for c in range(3)]
        g = np.stack([a.reshape(-1) for a in np.meshgrid(*axes, indexing="ij")], axis=1)
        xs.append(g)
        alphas.append(np.tile(np.asarray(block.alpha, dtype=np.float64), (g.shape[0], 1)))
    x = np.concatenate(xs) if xs else np.zeros((0, 3))
    alpha = np.concatenate(alphas) if alphas else np.zeros((0, model.n_phases))
    keep = ~inside_solids(p, x)
    keep &= np.all((x >= model.box_lo) & (x <= model.box_hi), axis=1)
    if x.shape[0]:  # where blocks overlap, the later block's particle wins
        key = np.round(x / (0.5 * s)).astype(np.int64)
        _, last_rev = np.unique(key[::-1], axis=0, return_index=True)
        last = np.zeros(x.shape[0], dtype=bool)
        last[x.shape[0] - 1 - last_rev] = True
        keep &= last
    x = x[keep]
    if p.lattice_jitter > 0 and x.shape[0]:
        # a perfect cubic lattice is a crystal: under hydrostatic pressure its particles
        # cannot pass each other, so a gas pocket narrower than the kernel stays stuck
        x = x + rng.normal(0.0, p.lattice_jitter * s, x.shape)
        x = np.clip(x, model.clamp_lo, model.clamp_hi)
    return np.ascontiguousarray(x), np.ascontiguousarray(alpha[keep])


def nozzle_frame(direction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vector ``d`` along ``direction`` and two unit vectors across it, ``(d, e1, e2)``."""
    d = np.asarray(direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    e1 = np.cross(d, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(d, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return d, e1, np.cross(d, e1)


def emit_gas(model: SphModel, x: np.ndarray, rng: np.random.Generator, time: float, dt: float,
             owed: np.ndarray, injected: float) -> tuple[list, list, float]:  # fmt: skip
    """Gas particles from the nozzles over the step ``[time, time + dt]`` s.

    Each nozzle owes its ``gas_rate`` times its open time (``owed``, (nozzles,) m^3, updated in
    place) and pays it in particles of volume ``v0``, each at the best of a few random points of
    its opening (the one farthest from the particles ``x`` and those placed before it; none
    where all are nearer than ``EMIT_MIN_GAP`` spacings: the owed volume waits).

    Returns:
        ``(new_x, new_v, injected)``: the new positions and velocities ((3,) arrays, m and m/s)
        and ``injected`` (m^3) plus their volume.
    """
    p = model.params
    s = p.spacing
    v0 = model.v0
    new_x, new_v = [], []
    for k, nz in enumerate(p.nozzles):
        t0, t1 = max(time, nz.start), min(time + dt, nz.stop)
        if t1 > t0:
            owed[k] += nz.gas_rate * (t1 - t0)
        if owed[k] < v0:
            continue
        d, e1, e2 = nozzle_frame(nz.direction)
        c = np.asarray(nz.position, dtype=np.float64) + 0.5 * s * d
        reach = nz.radius + s
        others = x[np.all(np.abs(x - c) < reach, axis=1)]
        placed: list[np.ndarray] = []
        while owed[k] >= v0 and len(placed) < EMIT_MAX_PER_STEP:
            # the best of a few random points of the opening: the one farthest from others
            rr = nz.radius * np.sqrt(rng.random(EMIT_CANDIDATES))
            th = 2.0 * math.pi * rng.random(EMIT_CANDIDATES)
            cand = c + rr[:, None] * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
            cand = np.clip(cand, model.clamp_lo, model.clamp_hi)
            pts = np.concatenate([others, np.asarray(placed).reshape(-1, 3)])
            if pts.shape[0]:
                d2 = ((cand[:, None, :] - pts[None, :, :]) ** 2).sum(-1).min(axis=1)
                best = int(np.argmax(d2))
                if d2[best] < (EMIT_MIN_GAP * s) ** 2:
                    break  # no room this step; the owed volume waits
            else:
                best = 0
            placed.append(cand[best])
            new_x.append(cand[best])
            new_v.append(nz.speed * d)
            owed[k] -= v0
            injected += v0
    return new_x, new_v, injected
