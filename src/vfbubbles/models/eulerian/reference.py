"""Plain-NumPy references for the Eulerian kernels (``kernels``), written for clarity, not speed.

Each function computes what one kernel computes, from the definitions (paper Sec. 4.2, Eqs. 9-10)
rather than the kernels' data layout: whole-array expressions, sorts instead of counting sorts,
the sorted form of water filling. The tests compare the kernels against them; they are also a
readable statement of what the kernels do. Arrays are float64 unless said otherwise; positions
in m, volumes in m^3; cells are linear indices ``(ix * ny + iy) * nz + iz``; status codes as in
``constants`` (0 alive, 1 volume, 2 region, 3 outflow).
"""

from __future__ import annotations

import numpy as np

from vfbubbles.core.categories import BubbleKind, categorize
from vfbubbles.models.eulerian.constants import (
    ALIVE,
    CENTRE,
    DEL_MERGED,
    DEL_OUTFLOW,
    DEL_REGION,
    DEL_VOLUME,
    LARGE,
    MEDIUM,
    WALL_INSET,
)


def cell_index(x: np.ndarray, origin: np.ndarray, dx: np.ndarray, shape) -> np.ndarray:
    """Linear cell index of points, clamped into the grid.

    Args:
        x: Points, (n, 3) m.
        origin: Grid lower corner, (3,) m.
        dx: Cell size, (3,) m.
        shape: Cells per axis, 3 ints.

    Returns:
        (n,) int64.
    """
    ijk = np.floor((x - origin) / dx).astype(np.int64)
    ijk = np.clip(ijk, 0, np.asarray(shape) - 1)
    return np.ravel_multi_index(tuple(ijk.T), tuple(shape))


def blend(a: dict, b: dict, s: float, theta1: float, theta2: float, cell_volume: float) -> tuple:
    """``kernels.blend_fields``: the fields at ``(1 - s) a + s b`` and their categories.

    Args:
        a, b: The two frames: dicts of ``alpha`` (n,), ``c_g`` (n,), ``solid`` (n,) bool and
            ``u`` (n, 3) m/s, over the cells.
        s: Weight of ``b`` in [0, 1]; 0 takes ``a`` as it is.
        theta1, theta2: Category thresholds (``EulerianParams``).
        cell_volume: m^3.

    Returns:
        ``(alpha, gas_volume, kind, permitted, solid, u)`` per cell.
    """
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


def bucket(
    cell: np.ndarray, status: np.ndarray, n_cells: int, permitted: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``kernels.bucket_by_cell``: the live bubbles ordered by cell, stable.

    Args:
        cell: Cell of each bubble, (n,) int.
        status: Status of each bubble, (n,) int8; only status 0 is live.
        n_cells: Number of cells.
        permitted: Optional (n_cells,) bool: live bubbles in cells where it is False are left out.

    Returns:
        ``(perm, cell_start, popped)``: bubble indices by cell (m,) int64, the run bounds
        (n_cells + 1,) int64, and which bubbles were left out by ``permitted`` (n,) bool.
    """
    live = status == ALIVE
    popped = np.zeros_like(live)
    if permitted is not None:
        popped = live & ~permitted[cell]
        live &= ~popped
    idx = np.flatnonzero(live)
    perm = idx[np.argsort(cell[idx], kind="stable")]
    start = np.concatenate([[0], np.cumsum(np.bincount(cell[idx], minlength=n_cells))])
    return perm, start, popped


def locate_and_scale(
    x, alpha_prev, volume, origin, dx, shape, cell_alpha, cell_permitted
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 9 and deletion for bubbles at ``x``.

    Args:
        x: Positions (n, 3) m; ``alpha_prev`` (n,) the gas fraction at each bubble's last
            correction; ``volume`` (n,) m^3.
        origin, dx, shape: The grid (see :func:`cell_index`).
        cell_alpha: Gas fraction per cell now, (n_cells,).
        cell_permitted: Whether a cell may hold bubbles, (n_cells,) bool.

    Returns:
        ``(scaled volume (n,) m^3, cell (n,) int64, status (n,) int8)``, status 0 alive,
        1 volume, 2 region.
    """
    cell = cell_index(x, origin, dx, shape)
    v = (1.0 + cell_alpha[cell] - alpha_prev) * volume
    status = np.where(
        ~cell_permitted[cell], DEL_REGION, np.where(v <= 0.0, DEL_VOLUME, ALIVE)
    ).astype(np.int8)
    return v, cell, status


def cell_corrections(
    volume, cell, status, cell_gas, cell_permitted, min_volume: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 10 by the sorted form of water filling: delete the smallest while they cannot pay.

    Args:
        volume, cell, status: The (scaled) bubbles, as :func:`locate_and_scale` gives them.
        cell_gas: ``alpha_g V`` per cell, (n_cells,) m^3.
        cell_permitted: Whether a cell may hold bubbles, (n_cells,) bool.
        min_volume: Smallest deficit spawned, m^3.

    Returns:
        ``(share, spawn)`` per cell, m^3: the volume each surviving bubble gives up, and the
        volume of the bubble to spawn (0 for none).
    """
    n_cells = cell_gas.size
    share = np.zeros(n_cells)
    spawn = np.zeros(n_cells)
    alive = status == ALIVE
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


def persistent_corrections(
    volume,
    cell,
    status,
    cell_gas,
    cell_permitted,
    cell_kind,
    min_volume: float,
    cell_cap: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The persistent Eq. 10: each cell's bubbles scaled together to hold its gas; a medium cell
    keeps its largest bubble (the first of equals) and the others merge into it; only a cell
    without bubbles spawns.

    Args:
        volume, cell, status: The (scaled) bubbles, as :func:`locate_and_scale` gives them.
        cell_gas: ``alpha_g V`` per cell, (n_cells,) m^3.
        cell_permitted: Whether a cell may hold bubbles, (n_cells,) bool.
        cell_kind: Category per cell, (n_cells,) int8.
        min_volume: Smallest deficit spawned, m^3.
        cell_cap: With a size law, the largest volume a bubble of a small cell grows to on a
            deficit (one already larger keeps its volume), (n_cells,) m^3; what the bubbles
            cannot take is spawned when it reaches ``min_volume``, else they take it too.

    Returns:
        ``(new, spawn, status)``: each bubble's volume after the correction (its input volume
        where it is not corrected), the volume to spawn per cell (0 for none), and the status
        with the merged bubbles marked ``DEL_MERGED``.
    """
    n_cells = cell_gas.size
    new = volume.astype(np.float64).copy()
    spawn = np.zeros(n_cells)
    status = status.copy()
    for c in range(n_cells):
        if not cell_permitted[c]:
            continue
        mine = np.flatnonzero((status == ALIVE) & (cell == c) & (volume > 0))
        if cell_kind[c] == MEDIUM and mine.size > 1:
            big = mine[np.argmax(volume[mine])]
            status[mine[mine != big]] = DEL_MERGED
            mine = np.array([big])
        total = volume[mine].sum()
        gas = cell_gas[c]
        if total > 0 and cell_cap is not None and cell_kind[c] != MEDIUM and gas > total:
            v = volume[mine]
            grown = np.where(v * gas / total > cell_cap[c], np.maximum(v, cell_cap[c]),
                             v * gas / total)  # fmt: skip
            rest = gas - grown.sum()
            if np.any(v * gas / total > cell_cap[c]) and rest > 0 and rest >= min_volume:
                spawn[c] = rest
                new[mine] = grown
            else:
                new[mine] = grown * (gas / grown.sum())
        elif total > 0:
            new[mine] = volume[mine] * (gas / total)
        elif gas > 0 and gas >= min_volume:
            spawn[c] = gas
    return new, spawn, status


def correct(x, alpha_prev, volume, origin, dx, shape, cell_alpha, cell_kind, cell_gas, permitted,
            min_volume, persistent: bool = False, cell_cap=None):  # fmt: skip
    """Eq. 9, deletion, Eq. 10 and the update of the survivors, for live bubbles at ``x``.

    The arguments are those of :func:`locate_and_scale` and :func:`cell_corrections`, with
    ``cell_kind`` (n_cells,) int8 the category per cell; ``persistent`` selects
    :func:`persistent_corrections` instead of the paper's equal shares (with ``cell_cap``,
    its size-law cap).

    Returns ``(volume, alpha_prev, kind, status, share, spawn, cell_after, keep)``: the survivors'
    new state (unchanged entries elsewhere; ``kind`` is that of each bubble's cell), status 0
    alive, 1 volume, 2 region, 5 merged, and which bubbles survive.
    """
    scaled, cell, status = locate_and_scale(
        x, alpha_prev, volume, origin, dx, shape, cell_alpha, permitted
    )
    if persistent:
        v, spawn, status = persistent_corrections(
            scaled, cell, status, cell_gas, permitted, cell_kind, min_volume, cell_cap
        )
        share = np.zeros(cell_gas.size)
    else:
        share, spawn = cell_corrections(scaled, cell, status, cell_gas, permitted, min_volume)
        v = scaled - share[cell]
    keep = (status == ALIVE) & (v > 0)
    status = np.where((status == ALIVE) & ~keep, DEL_VOLUME, status).astype(np.int8)
    new_volume = np.where(keep, v, volume)
    new_alpha_prev = np.where(keep, cell_alpha[cell], alpha_prev)
    after = np.bincount(cell[keep], weights=v[keep], minlength=cell_gas.size) + spawn
    return new_volume, new_alpha_prev, cell_kind[cell], status, share, spawn, after, keep


def spawn_points(spawn, uniform, origin, dx, shape) -> tuple[np.ndarray, np.ndarray]:
    """``kernels.spawn``'s points: cell corner plus ``uniform`` times the cell size.

    Args:
        spawn: Volume to spawn per cell, (n_cells,) m^3, 0 for none.
        uniform: Uniform [0, 1) numbers, (n_spawn, 3), one row per spawning cell in cell order.
        origin, dx, shape: The grid (see :func:`cell_index`).

    Returns:
        ``(points (n_spawn, 3) m, cells (n_spawn,) int64)``.
    """
    cells = np.flatnonzero(spawn)
    ijk = np.stack(np.unravel_index(cells, tuple(shape)), axis=-1)
    return origin + (ijk + uniform) * dx, cells


def eq1_residual(after, gas, permitted) -> tuple[float, float]:
    """``(sum |after - gas| / sum gas, sum gas)`` over permitted cells.

    Args:
        after: Bubble volume per cell, (n_cells,) m^3.
        gas: ``alpha_g V`` per cell, (n_cells,) m^3.
        permitted: Whether a cell may hold bubbles, (n_cells,) bool.
    """
    g = gas[permitted].sum()
    return (np.abs(after[permitted] - gas[permitted]).sum() / g if g > 0 else 0.0), g


def trilinear(u, p, origin, dx, shape) -> np.ndarray:
    """Cell-centred trilinear interpolation with constant extension beyond the outer centres.

    Args:
        u: Cell-centred field, (nx, ny, nz, m).
        p: Points, (n, 3) m.
        origin, dx, shape: The grid (see :func:`cell_index`).

    Returns:
        (n, m).
    """
    out = np.zeros((p.shape[0], u.shape[-1]))
    f = (p - origin) / dx - CENTRE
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


def advect(x, cell_u, origin, dx, shape, open_faces, cell_solid, dt: float) -> tuple:
    """``kernels.advect`` of every bubble: forward Euler, held at walls, gone through open faces,
    kept in place where the step ends in a solid cell.

    Args:
        x: Positions, (n, 3) m.
        cell_u: Velocity, (nx, ny, nz, 3) m/s.
        origin, dx, shape: The grid (see :func:`cell_index`).
        open_faces: Open flag per face x-, x+, y-, y+, z-, z+, (6,) bool.
        cell_solid: Solid flag per cell, (n_cells,) bool.
        dt: Time step, s.

    Returns:
        ``(new x (n, 3) m, v (n, 3) m/s, status (n,) int8 (0 or 3), cell (n,) int64)``.
    """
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
        q[above, a] = hi[a] - WALL_INSET * dx[a]
    blocked = cell_solid[cell_index(q, origin, dx, shape)]
    q[blocked] = x[blocked]
    status = np.where(gone, DEL_OUTFLOW, ALIVE).astype(np.int8)
    return q, (q - x) / dt, status, cell_index(q, origin, dx, shape)


def fill_holes(x, cell, volume, cell_kind, cell_gas, permitted, min_volume: float, origin, dx,
               shape):  # fmt: skip
    """The persistent correction's hand-over (``kernels.fill_holes``), one cell at a time.

    In cell order, a permitted cell with gas (``>= min_volume``, ``> 0``) and no bubble takes,
    among the bubbles of its 26 neighbours that are small, permitted and hold two or more, the
    one nearest to the cell (Euclidean distance to its box; the first in bubble order within a
    neighbour's run, neighbours in cell order, among equals); each coordinate outside the cell
    goes to its mirror image inside, clamped to ``[1e-6, 0.5]`` cells deep. A medium neighbour
    gives only bubbles other than its largest (the first of equals in run order), which it
    keeps: the others would merge into it.

    Args:
        x: Live bubble positions, (n, 3) m (in cell-run order: bubbles of one cell keep their
            relative order); not changed.
        cell: Their cells, (n,) int.
        volume: Their volumes, (n,) m^3.
        cell_kind, cell_gas, permitted: Category, ``alpha_g V`` (m^3) and permission per cell.
        min_volume: Smallest spawned volume, m^3.
        origin, dx, shape: The grid.

    Returns:
        ``(x, cell, moved)``: new positions and cells, and the number handed over.
    """
    from vfbubbles.models.eulerian.kernels import HAND_OVER_MAX_DEPTH, HAND_OVER_MIN_DEPTH

    x = np.array(x, dtype=np.float64)
    cell = np.array(cell)
    n_cells = int(np.prod(shape))
    count = np.bincount(cell, minlength=n_cells)
    ijk = np.stack(np.unravel_index(np.arange(n_cells), tuple(shape)), axis=1)
    order = np.argsort(cell, kind="stable")  # run order

    def largest(c: int) -> int:
        """The bubble a medium cell keeps, -1 for a small cell."""
        if cell_kind[c] != MEDIUM:
            return -1
        mine = order[cell[order] == c]
        return int(mine[np.argmax(volume[mine])])

    moved = 0
    for c in range(n_cells):
        if count[c] or not permitted[c] or not (cell_gas[c] > 0 and cell_gas[c] >= min_volume):
            continue
        lo = origin + ijk[c] * dx
        near = np.all(np.abs(ijk - ijk[c]) <= 1, axis=1)
        donors = near & (count >= 2) & (cell_kind != LARGE) & permitted
        cand = [p for p in order if donors[cell[p]] and p != largest(cell[p])]
        if not cand:
            continue
        cand = np.array(cand)
        out = np.maximum(np.maximum(lo - x[cand], x[cand] - lo - dx), 0.0)
        best = cand[np.argmin((out**2).sum(axis=1))]
        depth = np.clip(out[cand == best][0], HAND_OVER_MIN_DEPTH * dx, HAND_OVER_MAX_DEPTH * dx)
        below = x[best] < lo
        above = x[best] > lo + dx
        x[best] = np.where(below, lo + depth, np.where(above, lo + dx - depth, x[best]))
        count[cell[best]] -= 1
        cell[best] = c
        count[c] += 1
        moved += 1
    return x, cell, moved
