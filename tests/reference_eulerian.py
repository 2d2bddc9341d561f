"""Plain-NumPy references for the Eulerian kernels (written for clarity, not speed)."""

from __future__ import annotations

import numpy as np


def cell_index(x: np.ndarray, origin, dx, shape) -> np.ndarray:
    """Linear cell index of points, clamped into the grid."""
    ijk = np.floor((x - origin) / dx).astype(np.int64)
    ijk = np.clip(ijk, 0, np.asarray(shape) - 1)
    return np.ravel_multi_index(tuple(ijk.T), tuple(shape))


def locate_and_scale(x, alpha_prev, volume, origin, dx, shape, cell_alpha, cell_permitted):
    cell = cell_index(x, origin, dx, shape)
    v = (1.0 + cell_alpha[cell] - alpha_prev) * volume
    status = np.where(~cell_permitted[cell], 2, np.where(v <= 0.0, 1, 0)).astype(np.int8)
    return v, cell, status


def cell_corrections(volume, cell, status, cell_gas, cell_permitted, min_volume):
    """Eq. 10 by the sorted form of water filling: delete the smallest while they cannot pay."""
    n_cells = cell_gas.size
    share = np.zeros(n_cells)
    spawn = np.zeros(n_cells)
    alive = status == 0
    for c in range(n_cells):
        if not cell_permitted[c]:
            continue
        vols = np.sort(volume[alive & (cell == c)])
        dv = cell_gas[c] - vols.sum()
        if dv < 0:
            excess = -dv
            left = vols.size
            s = excess / left
            i = 0
            while i < vols.size and vols[i] <= s:
                excess -= vols[i]
                left -= 1
                i += 1
                s = excess / left if left else np.inf
            share[c] = s
        elif dv > 0 and dv >= min_volume:
            spawn[c] = dv
    return share, spawn


def trilinear(u, p, origin, dx, shape):
    """Cell-centred trilinear interpolation with constant extension beyond the outer centres."""
    out = np.zeros((p.shape[0], u.shape[-1]))
    f = (p - origin) / dx - 0.5
    i0 = np.floor(f).astype(int)
    t = f - i0
    lo = np.zeros_like(i0)
    hi = np.asarray(shape) - 1
    t = np.where(i0 < 0, 0.0, np.where(i0 >= hi, 0.0, t))
    i0c = np.clip(i0, lo, hi)
    i1c = np.clip(i0 + 1, lo, hi)
    i1c = np.where(i0 < 0, i0c, i1c)
    for corner in range(8):
        sel = [(corner >> (2 - a)) & 1 for a in range(3)]
        idx = tuple(np.where(sel[a], i1c[:, a], i0c[:, a]) for a in range(3))
        w = np.prod([np.where(sel[a], t[:, a], 1.0 - t[:, a]) for a in range(3)], axis=0)
        out += w[:, None] * u[idx]
    return out


def advect(x, cell_u, origin, dx, shape, open_faces, cell_solid, dt):
    """Returns (new x, v, status) like the kernel."""
    v = trilinear(cell_u, x, origin, dx, shape)
    q = x + dt * v
    lo = origin
    hi = origin + dx * np.asarray(shape)
    gone = np.zeros(x.shape[0], bool)
    for a in range(3):
        below = q[:, a] < lo[a]
        above = q[:, a] >= hi[a]
        gone |= (below & open_faces[2 * a]) | (above & open_faces[2 * a + 1])
        q[below, a] = lo[a]
        q[above, a] = hi[a] - 1e-9 * dx[a]
    blocked = cell_solid[cell_index(q, origin, dx, shape)]
    q[blocked] = x[blocked]
    status = np.where(gone, 3, 0).astype(np.int8)
    return q, (q - x) / dt, status
