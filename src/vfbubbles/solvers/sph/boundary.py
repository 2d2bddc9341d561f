"""Boundary particles (Akinci et al. 2012): walls of the domain box and solid box obstacles.

Boundary particles sit on the fluid lattice (spacing ``2 r``) continued beyond the fluid, in as
many layers as the kernel support needs, so that a fluid particle at a wall has a full kernel
support; each then stands for the lattice volume, like a fluid particle (the solver sets
``psi_b`` so; Akinci's ``psi_b = 1 / sum_b' W_bb'`` is meant for a single surface layer).
"""

from __future__ import annotations

import math

import numpy as np

from vfbubbles.solvers.sph.params import SphParams


def _lattice(lo: np.ndarray, hi: np.ndarray, s: float) -> np.ndarray:
    """Cell centres of a lattice of spacing ``s`` filling the box ``[lo, hi]``, (m, 3) m."""
    n = np.maximum(np.round((hi - lo) / s).astype(np.int64), 0)
    axes = [lo[c] + (np.arange(n[c]) + 0.5) * s for c in range(3)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.reshape(-1) for a in g], axis=1)


def layers(params: SphParams) -> int:
    """Number of boundary layers: enough to cover the kernel support, ``ceil(h / (2 r))``."""
    return math.ceil(params.support / params.spacing - 1e-9)


def wall_particles(params: SphParams) -> np.ndarray:
    """Boundary particles of the walled sides of the domain box, (m, 3) float64, m.

    The lattice of the fluid (cell centres ``lo + (i + 1/2) 2r``) is continued ``layers`` cells
    beyond each walled face; a point belongs to the walls when it lies beyond a walled face and
    beyond no open face.
    """
    s = params.spacing
    lo = np.asarray(params.domain.lo, dtype=np.float64)
    hi = np.asarray(params.domain.hi, dtype=np.float64)
    n_layers = layers(params)
    # keep the lattice aligned with the fluid's: whole cells from lo
    ncell = np.round((hi - lo) / s)
    hi_aligned = lo + ncell * s
    pts = _lattice(lo - n_layers * s, hi_aligned + n_layers * s, s)
    below = pts < lo
    above = pts > hi_aligned
    walled = np.zeros(pts.shape[0], dtype=bool)
    open_ = np.zeros(pts.shape[0], dtype=bool)
    for c, axis in enumerate("xyz"):
        for side, mask in (("-", below[:, c]), ("+", above[:, c])):
            if axis + side in params.domain.walls:
                walled |= mask
            else:
                open_ |= mask
    return np.ascontiguousarray(pts[walled & ~open_])


def solid_particles(params: SphParams) -> np.ndarray:
    """Boundary particles of the solid boxes: lattice points inside each box within ``layers``
    spacings of its surface, (m, 3) float64, m."""
    s = params.spacing
    n_layers = layers(params)
    out = []
    for box in params.solids:
        lo = np.asarray(box.lo, dtype=np.float64)
        hi = np.asarray(box.hi, dtype=np.float64)
        pts = _lattice(lo, hi, s)
        depth = np.minimum(pts - lo, hi - pts).min(axis=1)
        out.append(pts[depth < n_layers * s])
    if not out:
        return np.zeros((0, 3))
    return np.ascontiguousarray(np.concatenate(out))


def inside_solids(params: SphParams, x: np.ndarray) -> np.ndarray:
    """Whether each point is inside a solid box (grown by half a spacing), (n,) bool."""
    mask = np.zeros(x.shape[0], dtype=bool)
    half = 0.5 * params.spacing
    for box in params.solids:
        lo = np.asarray(box.lo) - half
        hi = np.asarray(box.hi) + half
        mask |= np.all((x > lo) & (x < hi), axis=1)
    return mask


def boundary_particles(params: SphParams) -> np.ndarray:
    """All boundary particles (walls, then solids), (m, 3) float64, m."""
    return np.ascontiguousarray(np.concatenate([wall_particles(params), solid_particles(params)]))
