"""Numba kernels of the Eulerian bubble model (paper Sec. 4.2, Algorithm 1).

Plain arrays in, plain arrays out; no I/O and no configuration inside. Cells are addressed by their
linear index ``(ix * ny + iy) * nz + iz``. Each kernel has a plain-NumPy reference in
``tests/reference_eulerian.py`` that the tests compare it against.

Bubble status codes (``vfbubbles.eulerian.Removal`` gives them names): 0 alive, 1 deleted because
its volume reached zero, 2 deleted because its cell does not permit bubbles (``c_g >= theta2`` or
solid), 3 left the domain through an open face.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

ALIVE = 0
DEL_VOLUME = 1
DEL_REGION = 2
DEL_OUTFLOW = 3


@njit(cache=True, inline="always")
def _cell_of(px, py, pz, origin, inv_dx, shape):
    """Linear index of the cell holding a point (clamped into the grid)."""
    ix = int(np.floor((px - origin[0]) * inv_dx[0]))
    iy = int(np.floor((py - origin[1]) * inv_dx[1]))
    iz = int(np.floor((pz - origin[2]) * inv_dx[2]))
    ix = min(max(ix, 0), shape[0] - 1)
    iy = min(max(iy, 0), shape[1] - 1)
    iz = min(max(iz, 0), shape[2] - 1)
    return (ix * shape[1] + iy) * shape[2] + iz


@njit(cache=True, parallel=True)
def locate_and_scale(
    bubble_x, bubble_alpha_prev, origin, inv_dx, shape, cell_alpha, cell_permitted,
    bubble_volume, bubble_cell, bubble_status,
):  # fmt: skip
    """Find each bubble's cell and apply the Eq. 9 volume scaling.

    ``V'_b = (1 + alpha_g,t - alpha_g,t-1) V_b``, where ``alpha_g,t-1`` is the gas fraction of the
    cell the bubble was in at the previous correction and ``alpha_g,t`` that of its cell now
    (paper Eq. 9). A bubble in a cell that does not permit bubbles gets status 2; one whose
    scaled volume is <= 0 gets status 1.

    Args:
        bubble_x: Positions, (n, 3) float64, m.
        bubble_alpha_prev: Gas fraction of each bubble's cell at the previous correction, (n,).
        origin, inv_dx, shape: Grid lower corner (3,) m, inverse cell size (3,) 1/m, cell counts (3,).
        cell_alpha: Gas volume fraction per cell now, (n_cells,).
        cell_permitted: Whether a cell may hold bubbles, (n_cells,) bool.
        bubble_volume: Volumes, (n,) m^3, scaled in place.
        bubble_cell: Output cell index per bubble, (n,) int64.
        bubble_status: Output status per bubble, (n,) int8.
    """
    for b in prange(bubble_x.shape[0]):
        c = _cell_of(bubble_x[b, 0], bubble_x[b, 1], bubble_x[b, 2], origin, inv_dx, shape)
        bubble_cell[b] = c
        v = (1.0 + cell_alpha[c] - bubble_alpha_prev[b]) * bubble_volume[b]
        bubble_volume[b] = v
        if not cell_permitted[c]:
            bubble_status[b] = DEL_REGION
        elif v <= 0.0:
            bubble_status[b] = DEL_VOLUME
        else:
            bubble_status[b] = ALIVE


@njit(cache=True)
def cell_corrections(
    bubble_volume, bubble_cell, bubble_status, cell_gas_volume, cell_permitted, min_volume,
    cell_share, cell_spawn,
):  # fmt: skip
    """Per-cell Eq. 10 correction: how much each bubble of a cell gives up, and what to spawn.

    ``dV = alpha_g V - sum_b V'_b``. Where ``dV < 0`` the excess ``E = -dV`` is shared equally by
    the n bubbles of the cell; a bubble that cannot give its share is deleted and the rest of the
    excess is shared by the others (water filling: the final share ``s`` solves
    ``sum_b min(V_b, s) = E``; bubbles with ``V_b <= s`` are deleted). Where
    ``dV >= min_volume`` and ``dV > 0`` one bubble of volume ``dV`` is to be spawned.

    Args:
        bubble_volume: Volumes after Eq. 9, (n,) m^3.
        bubble_cell: Cell of each bubble, (n,) int64.
        bubble_status: Status per bubble, (n,) int8; only status 0 bubbles count.
        cell_gas_volume: ``alpha_g V`` per cell, (n_cells,) m^3.
        cell_permitted: Whether a cell may hold bubbles, (n_cells,) bool.
        min_volume: Smallest volume spawned, m^3 (0 spawns every positive deficit).
        cell_share: Output volume each surviving bubble of the cell gives up, (n_cells,) m^3.
        cell_spawn: Output volume of the bubble to spawn per cell, 0 for none, (n_cells,) m^3.
    """
    n_cells = cell_gas_volume.shape[0]
    cell_sum = np.zeros(n_cells)
    cell_count = np.zeros(n_cells, dtype=np.int64)
    cell_min = np.full(n_cells, np.inf)
    for b in range(bubble_volume.shape[0]):
        if bubble_status[b] == ALIVE:
            c = bubble_cell[b]
            v = bubble_volume[b]
            cell_sum[c] += v
            cell_count[c] += 1
            if v < cell_min[c]:
                cell_min[c] = v
    n_hard = 0
    for c in range(n_cells):
        cell_share[c] = 0.0
        cell_spawn[c] = 0.0
        if not cell_permitted[c]:
            continue
        dv = cell_gas_volume[c] - cell_sum[c]
        if dv < 0.0:
            share = -dv / cell_count[c]
            cell_share[c] = share
            if share >= cell_min[c]:
                n_hard += 1  # some bubble would reach zero: water filling below
        elif dv > 0.0 and dv >= min_volume:
            cell_spawn[c] = dv
    if n_hard == 0:
        return
    # Water filling where a bubble cannot give its equal share: bucket those cells' bubbles.
    start = np.zeros(n_cells + 1, dtype=np.int64)
    for c in range(n_cells):
        hard = cell_permitted[c] and cell_share[c] > 0.0 and cell_share[c] >= cell_min[c]
        start[c + 1] = start[c] + (cell_count[c] if hard else 0)
    fill = start[:-1].copy()
    idx = np.empty(start[n_cells], dtype=np.int64)
    for b in range(bubble_volume.shape[0]):
        if bubble_status[b] == ALIVE:
            c = bubble_cell[b]
            if start[c + 1] > start[c]:
                idx[fill[c]] = b
                fill[c] += 1
    gone_flag = np.zeros(start[n_cells], dtype=np.bool_)
    for c in range(n_cells):
        lo = start[c]
        hi = start[c + 1]
        if hi == lo:
            continue
        # Fixed point of s = (E - sum_{V_b <= s} V_b) / #{V_b > s}. In exact arithmetic s only
        # grows; the deleted set is kept monotone so rounding cannot make the iteration cycle.
        excess = cell_sum[c] - cell_gas_volume[c]
        gone = 0.0
        left = hi - lo
        share = excess / left
        while True:
            more = False
            for q in range(lo, hi):
                v = bubble_volume[idx[q]]
                if not gone_flag[q] and v <= share:
                    gone_flag[q] = True
                    gone += v
                    left -= 1
                    more = True
            if not more:
                break
            share = (excess - gone) / left if left > 0 else np.inf
            if left == 0:
                break
        cell_share[c] = share


@njit(cache=True)
def apply_and_compact(
    n, bubble_cell, cell_share, cell_alpha, cell_kind, cell_gas_volume, cell_permitted,
    bubble_x, bubble_v, bubble_volume, bubble_alpha_prev, bubble_id, bubble_birth, bubble_kind,
    bubble_status, removed,
):  # fmt: skip
    """Apply each cell's share to its bubbles, drop removed bubbles and record cell state.

    Surviving bubbles are moved to the front of the arrays in their original order. Each survivor
    records its cell's gas fraction (for the next Eq. 9) and its cell's category as its kind.

    Args:
        n: Number of bubbles in use at the front of the arrays.
        bubble_cell: Cell per bubble, (>= n,) int64.
        cell_share: Volume each bubble of a cell gives up, (n_cells,) m^3.
        cell_alpha: Gas fraction per cell, (n_cells,).
        cell_kind: Category per cell (0 small, 1 medium), (n_cells,) int8.
        cell_gas_volume: ``alpha_g V`` per cell, (n_cells,) m^3.
        cell_permitted: Whether a cell may hold bubbles, (n_cells,) bool.
        bubble_*: Bubble state arrays (capacity >= n), compacted in place.
        bubble_status: Status per bubble, (>= n,) int8; updated for bubbles that reach zero.
        removed: Output counts per status code, (4,) int64, incremented.

    Returns:
        ``(n_alive, cell_bubble_volume)``: the bubble count after compaction and the bubble volume
        per cell after the correction, (n_cells,) m^3.
    """
    cell_after = np.zeros(cell_share.shape[0])
    j = 0
    for b in range(n):
        st = bubble_status[b]
        if st == ALIVE:
            c = bubble_cell[b]
            v = bubble_volume[b] - cell_share[c]
            if v <= 0.0:
                st = DEL_VOLUME
                bubble_status[b] = st
            else:
                cell_after[c] += v
                if j != b:
                    bubble_x[j, 0] = bubble_x[b, 0]
                    bubble_x[j, 1] = bubble_x[b, 1]
                    bubble_x[j, 2] = bubble_x[b, 2]
                    bubble_v[j, 0] = bubble_v[b, 0]
                    bubble_v[j, 1] = bubble_v[b, 1]
                    bubble_v[j, 2] = bubble_v[b, 2]
                    bubble_id[j] = bubble_id[b]
                    bubble_birth[j] = bubble_birth[b]
                    bubble_cell[j] = c
                bubble_volume[j] = v
                bubble_alpha_prev[j] = cell_alpha[c]
                bubble_kind[j] = cell_kind[c]
                j += 1
                continue
        removed[st] += 1
    return j, cell_after


@njit(cache=True)
def spawn(
    n, cell_spawn, uniform, origin, dx, shape, cell_alpha, cell_kind, next_id, time,
    bubble_x, bubble_v, bubble_volume, bubble_alpha_prev, bubble_id, bubble_birth, bubble_kind,
    cell_after,
):  # fmt: skip
    """Append one bubble per cell with ``cell_spawn > 0``, at a uniformly random point of the cell.

    Args:
        n: Number of bubbles in use; new bubbles go at ``n, n + 1, ...`` (capacity must suffice).
        cell_spawn: Volume to spawn per cell, 0 for none, (n_cells,) m^3.
        uniform: Uniform [0, 1) numbers, (n_spawn, 3), one row per spawned bubble in cell order.
        origin, dx, shape: Grid lower corner (3,) m, cell size (3,) m, cell counts (3,).
        cell_alpha, cell_kind: Gas fraction and category per cell.
        next_id: Id of the first new bubble; ids increase by one.
        time: Birth time of the new bubbles, s.
        bubble_*: Bubble state arrays, appended to.
        cell_after: Bubble volume per cell, (n_cells,) m^3, incremented by the spawned volume.

    Returns:
        The bubble count after spawning.
    """
    k = 0
    ny = shape[1]
    nz = shape[2]
    for c in range(cell_spawn.shape[0]):
        v = cell_spawn[c]
        if v > 0.0:
            ix = c // (ny * nz)
            iy = (c // nz) % ny
            iz = c % nz
            bubble_x[n, 0] = origin[0] + (ix + uniform[k, 0]) * dx[0]
            bubble_x[n, 1] = origin[1] + (iy + uniform[k, 1]) * dx[1]
            bubble_x[n, 2] = origin[2] + (iz + uniform[k, 2]) * dx[2]
            bubble_v[n, 0] = 0.0
            bubble_v[n, 1] = 0.0
            bubble_v[n, 2] = 0.0
            bubble_volume[n] = v
            bubble_alpha_prev[n] = cell_alpha[c]
            bubble_id[n] = next_id + k
            bubble_birth[n] = time
            bubble_kind[n] = cell_kind[c]
            cell_after[c] += v
            n += 1
            k += 1
    return n


@njit(cache=True, inline="always")
def _axis_weights(p, origin, inv_dx, n):
    """Lower index, upper index and weight of the upper one for cell-centred linear interpolation."""
    f = (p - origin) * inv_dx - 0.5
    i0 = int(np.floor(f))
    if i0 < 0:
        return 0, 0, 0.0
    if i0 >= n - 1:
        return n - 1, n - 1, 0.0
    return i0, i0 + 1, f - i0


@njit(cache=True, inline="always")
def _trilinear3(u, px, py, pz, origin, inv_dx, shape):
    """Trilinear interpolation of a cell-centred 3-vector field, constant beyond the outer centres."""
    i0, i1, tx = _axis_weights(px, origin[0], inv_dx[0], shape[0])
    j0, j1, ty = _axis_weights(py, origin[1], inv_dx[1], shape[1])
    k0, k1, tz = _axis_weights(pz, origin[2], inv_dx[2], shape[2])
    w000 = (1 - tx) * (1 - ty) * (1 - tz)
    w001 = (1 - tx) * (1 - ty) * tz
    w010 = (1 - tx) * ty * (1 - tz)
    w011 = (1 - tx) * ty * tz
    w100 = tx * (1 - ty) * (1 - tz)
    w101 = tx * (1 - ty) * tz
    w110 = tx * ty * (1 - tz)
    w111 = tx * ty * tz
    r0 = 0.0
    r1 = 0.0
    r2 = 0.0
    for a in range(3):
        v = (
            w000 * u[i0, j0, k0, a] + w001 * u[i0, j0, k1, a]
            + w010 * u[i0, j1, k0, a] + w011 * u[i0, j1, k1, a]
            + w100 * u[i1, j0, k0, a] + w101 * u[i1, j0, k1, a]
            + w110 * u[i1, j1, k0, a] + w111 * u[i1, j1, k1, a]
        )  # fmt: skip
        if a == 0:
            r0 = v
        elif a == 1:
            r1 = v
        else:
            r2 = v
    return r0, r1, r2


@njit(cache=True)
def interpolate_velocity(points, cell_u, origin, inv_dx, shape, out):
    """Trilinear interpolation of a cell-centred velocity field at points.

    Args:
        points: (n, 3) float64, m.
        cell_u: Velocity per cell centre, (nx, ny, nz, 3) float64, m/s.
        origin, inv_dx, shape: Grid lower corner (3,) m, inverse cell size (3,) 1/m, counts (3,).
        out: Output velocities, (n, 3) float64, m/s.
    """
    for b in range(points.shape[0]):
        ux, uy, uz = _trilinear3(
            cell_u, points[b, 0], points[b, 1], points[b, 2], origin, inv_dx, shape
        )
        out[b, 0] = ux
        out[b, 1] = uy
        out[b, 2] = uz


@njit(cache=True, inline="always")
def _bounded(q, a, origin, inv_dx, shape, open_faces):
    """Clamp coordinate ``q`` on axis ``a`` into the domain; report whether it left an open face."""
    lo = origin[a]
    hi = origin[a] + shape[a] / inv_dx[a]
    if q < lo:
        return lo, open_faces[2 * a]
    if q >= hi:
        return hi - 1e-9 / inv_dx[a], open_faces[2 * a + 1]
    return q, False


@njit(cache=True, parallel=True)
def advect(
    n, cell_u, origin, inv_dx, shape, open_faces, cell_solid, dt, bubble_x, bubble_v, bubble_status,
):  # fmt: skip
    """Forward-Euler advection with the trilinearly interpolated cell-centred velocity.

    At a wall face the bubble is held inside the domain; at an open face it leaves (status 3).
    A bubble whose step would end in a solid cell stays where it is. ``bubble_v`` is set to the
    displacement over ``dt``, the velocity the bubble really moved with.

    Args:
        n: Number of bubbles in use.
        cell_u: Velocity per cell centre, (nx, ny, nz, 3) float64, m/s.
        origin, inv_dx, shape: Grid lower corner (3,) m, inverse cell size (3,) 1/m, counts (3,).
        open_faces: Open flag per face x-, x+, y-, y+, z-, z+, (6,) bool.
        cell_solid: Solid flag per cell, (n_cells,) bool.
        dt: Time step, s.
        bubble_x: Positions (>= n, 3), m, advanced in place.
        bubble_v: Output velocities (>= n, 3), m/s.
        bubble_status: Output status (>= n,) int8: 0, or 3 for outflow.

    Returns:
        Number of bubbles that left through open faces.
    """
    outflow = 0
    for b in prange(n):
        px = bubble_x[b, 0]
        py = bubble_x[b, 1]
        pz = bubble_x[b, 2]
        ux, uy, uz = _trilinear3(cell_u, px, py, pz, origin, inv_dx, shape)
        qx, gx = _bounded(px + dt * ux, 0, origin, inv_dx, shape, open_faces)
        qy, gy = _bounded(py + dt * uy, 1, origin, inv_dx, shape, open_faces)
        qz, gz = _bounded(pz + dt * uz, 2, origin, inv_dx, shape, open_faces)
        if gx or gy or gz:
            bubble_status[b] = DEL_OUTFLOW
            outflow += 1
            continue
        bubble_status[b] = ALIVE
        if cell_solid[_cell_of(qx, qy, qz, origin, inv_dx, shape)]:
            qx = px
            qy = py
            qz = pz
        bubble_v[b, 0] = (qx - px) / dt
        bubble_v[b, 1] = (qy - py) / dt
        bubble_v[b, 2] = (qz - pz) / dt
        bubble_x[b, 0] = qx
        bubble_x[b, 1] = qy
        bubble_x[b, 2] = qz
    return outflow


@njit(cache=True)
def mark_forbidden(n, bubble_x, origin, inv_dx, shape, cell_permitted, bubble_status):
    """Give status 2 to bubbles in cells that do not permit bubbles. Returns how many."""
    count = 0
    for b in range(n):
        if not cell_permitted[
            _cell_of(bubble_x[b, 0], bubble_x[b, 1], bubble_x[b, 2], origin, inv_dx, shape)
        ]:
            bubble_status[b] = DEL_REGION
            count += 1
    return count


@njit(cache=True)
def compact(
    n, bubble_status, bubble_x, bubble_v, bubble_volume, bubble_alpha_prev, bubble_id,
    bubble_birth, bubble_kind,
):  # fmt: skip
    """Drop bubbles whose status is not 0, keeping the order of the rest. Returns the new count."""
    j = 0
    for b in range(n):
        if bubble_status[b] != ALIVE:
            continue
        if j != b:
            for a in range(3):
                bubble_x[j, a] = bubble_x[b, a]
                bubble_v[j, a] = bubble_v[b, a]
            bubble_volume[j] = bubble_volume[b]
            bubble_alpha_prev[j] = bubble_alpha_prev[b]
            bubble_id[j] = bubble_id[b]
            bubble_birth[j] = bubble_birth[b]
            bubble_kind[j] = bubble_kind[b]
        j += 1
    return j


@njit(cache=True)
def cell_bubble_volume(n, bubble_x, bubble_volume, origin, inv_dx, shape, n_cells):
    """Sum of bubble volumes per cell for bubbles at their current positions, (n_cells,) m^3."""
    out = np.zeros(n_cells)
    for b in range(n):
        out[_cell_of(bubble_x[b, 0], bubble_x[b, 1], bubble_x[b, 2], origin, inv_dx, shape)] += (
            bubble_volume[b]
        )
    return out
