"""Plain-NumPy references for the Eulerian kernels (written for clarity, not speed)."""

from __future__ import annotations

import numpy as np

from vfbubbles.core.categories import BubbleKind, categorize


def cell_index(x: np.ndarray, origin, dx, shape) -> np.ndarray:
    """Linear cell index of points, clamped into the grid."""
    ijk = np.floor((x - origin) / dx).astype(np.int64)
    ijk = np.clip(ijk, 0, np.asarray(shape) - 1)
    return np.ravel_multi_index(tuple(ijk.T), tuple(shape))


def blend(a, b, s, theta1, theta2, cell_volume):
    """``blend_fields``: ``a`` and ``b`` are dicts of flat ``alpha, c_g, solid, u (n, 3)``."""
    if s == 0.0:
        alpha, c_g, solid, u = a["alpha"], a["c_g"], a["solid"], a["u"]
    else:
        alpha = (1.0 - s) * a["alpha"] + s * b["alpha"]
        c_g = (1.0 - s) * a["c_g"] + s * b["c_g"]
        solid = a["solid"] | b["solid"]
        u = (1.0 - s) * a["u"] + s * b["u"]
    kind = categorize(alpha, c_g, theta1, theta2)
    permitted = (kind != BubbleKind.LARGE) & ~solid
    return alpha, alpha * cell_volume, kind, permitted, solid, u


def bucket(cell, status, n_cells, permitted=None):
    """``bucket_by_cell``: the live bubbles ordered by cell, stable; ``(perm, cell_start, popped)``.

    With ``permitted``, live bubbles in cells where it is False are left out (``popped``).
    """
    live = status == 0
    popped = np.zeros_like(live)
    if permitted is not None:
        popped = live & ~permitted[cell]
        live &= ~popped
    idx = np.flatnonzero(live)
    perm = idx[np.argsort(cell[idx], kind="stable")]
    start = np.concatenate([[0], np.cumsum(np.bincount(cell[idx], minlength=n_cells))])
    return perm, start, popped


def locate_and_scale(x, alpha_prev, volume, origin, dx, shape, cell_alpha, cell_permitted):
    """Eq. 9 and deletion: scaled volume, cell and status (0 alive, 1 volume, 2 region)."""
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


def correct(x, alpha_prev, volume, origin, dx, shape, cell_alpha, cell_kind, cell_gas, permitted,
            min_volume):  # fmt: skip
    """Eq. 9, deletion, Eq. 10 and the update of the survivors, for live bubbles at ``x``.

    Returns ``(volume, alpha_prev, kind, status, share, spawn, cell_after, keep)``: the survivors'
    new state (unchanged entries elsewhere; ``kind`` is that of each bubble's cell), status 0
    alive, 1 volume, 2 region, and which bubbles survive.
    """
    scaled, cell, status = locate_and_scale(
        x, alpha_prev, volume, origin, dx, shape, cell_alpha, permitted
    )
    share, spawn = cell_corrections(scaled, cell, status, cell_gas, permitted, min_volume)
    v = scaled - share[cell]
    keep = (status == 0) & (v > 0)
    status = np.where((status == 0) & ~keep, 1, status).astype(np.int8)
    new_volume = np.where(keep, v, volume)
    new_alpha_prev = np.where(keep, cell_alpha[cell], alpha_prev)
    after = np.bincount(cell[keep], weights=v[keep], minlength=cell_gas.size) + spawn
    return new_volume, new_alpha_prev, cell_kind[cell], status, share, spawn, after, keep


def spawn_points(spawn, uniform, origin, dx, shape):
    """Points of the spawned bubbles: cell corner plus ``uniform`` times the cell size."""
    cells = np.flatnonzero(spawn)
    ijk = np.stack(np.unravel_index(cells, tuple(shape)), axis=-1)
    return origin + (ijk + uniform) * dx, cells


def eq1_residual(after, gas, permitted):
    """``(sum |after - gas| / sum gas, sum gas)`` over permitted cells."""
    g = gas[permitted].sum()
    return (np.abs(after[permitted] - gas[permitted]).sum() / g if g > 0 else 0.0), g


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
    """Returns (new x, v, status, cell) like the kernel."""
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
    return q, (q - x) / dt, status, cell_index(q, origin, dx, shape)
