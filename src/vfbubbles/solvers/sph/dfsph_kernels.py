"""Numba kernels of the DFSPH pressure solver (Bender and Koschier 2015; SPlisHSPlasH's
``TimeStepDFSPH``), in the number-density formulation of ``kernels`` (inputs before outputs).

The density ratio is the relative number density ``n_i = V0 sum_j W_ij + sum_b psi_b W_ib``
(1 at rest, whatever the particle's rest density). Pressure acts through a stiffness
``kappa_i`` (m^2/s^2) as the velocity change ``dv_i = -dt [V0 sum_j (kappa_i + kappa_j)
grad_i W_ij + kappa_i sum_b psi_b grad_i W_ib]`` (Akinci boundary: the wall carries the
particle's own kappa). Per step the pair gradients ``g_ij = V0 grad_i W_ij`` (zero outside the
support) are stored once per step and pair (half pairs, at the lower index), as the positions
do not change within the two solves; the DFSPH
factor is ``1 / (|G_i|^2 + sum_j |g_ij|^2)``, ``G_i = sum_j g_ij + sum_b psi_b grad_i W_ib``.
With the source ``s_i`` (the density error to remove) the Jacobi update is
``kappa_i = s_i factor_i / dt^2`` (constant-density solve, ``s_i = max(n_i + dt Dn_i/Dt - 1,
0)``) or ``kappa_i = s_i factor_i / dt`` (divergence solve, ``s_i = max(Dn_i/Dt, 0)``, zero for
particles with fewer than ``min_count`` neighbours), and
``Dn_i/Dt = sum_j g_ij . (v_i - v_j) + sum_b psi_b grad_i W_ib . v_i``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from vfbubbles.core import sph
from vfbubbles.solvers.sph.kernels import (
    approach_speed,
    pair_offset,
    pair_viscosity,
    shape_dw,
    shape_w,
    sigma,
)
from vfbubbles.solvers.sph.rowgrid import SlabGrid, column_span, walk_bounds

# -- argument groups of the neighbour pass (numba-supported named tuples) ------------------------
# Inside a parallel loop numba (0.68) loses writes into an array reached through a named tuple
# (see ``models.lagrangian.kernels``), so the parallel kernels take every array out of its tuple,
# one assignment a line, before the loop; the loop bodies are those of plain arrays.


class KernelConsts(NamedTuple):
    """The SPH kernel of the pass."""

    kind: int  #: ``core.sph`` kernel code.
    h: float  #: Support radius, m.
    v0: float  #: Rest volume ``V0`` of a fluid particle (``SphModel.vk``), m^3.


class FluidParticles(NamedTuple):
    """The fluid particles the pass reads (n particles, in the particle order)."""

    x: np.ndarray  #: Positions, (n, 3) float64, m.
    rank: np.ndarray  #: Each particle's row in the slab grid's sorted order, (n,) int64.
    v: np.ndarray  #: Velocities, (n, 3) float64, m/s.


class Walls(NamedTuple):
    """The boundary particles of the pass."""

    grid: SlabGrid  #: Their slab grid.
    volume: np.ndarray  #: Boundary volumes ``psi_b`` in the grid's sorted order, (nb,) float64,
    #: m^3.
    near: np.ndarray  #: ``RowGrid.reach_mask`` of the grid, (nx, ny, nz) uint8.


class Blocks(NamedTuple):
    """The fixed particle blocks of the pair loops (B blocks, n particles)."""

    lo: np.ndarray  #: First particle of each block, (B + 1,) int64.
    bot: np.ndarray  #: Lowest particle each block reaches through its pairs, (B,) int64.
    top: np.ndarray  #: Highest particle each block reaches, (B,) int64.
    acc: np.ndarray  #: The blocks' accumulators (zero between kernels), (B, n, >= 7) float64.


class PairOut(NamedTuple):
    """The pair rows the pass writes (row ``i`` at ``i cap``)."""

    cap: int  #: Room per particle.
    j: np.ndarray  #: Other end of each pair, (n cap,) int32.
    grad: np.ndarray  #: ``g_ij = V0 grad_i W_ij``, (n cap, 3) float32, 1/m.
    m: np.ndarray  #: Pairs found per particle (``> cap``: the row overflowed), (n,) int64.


class DensityOut(NamedTuple):
    """The per-particle sums the pass writes (n particles)."""

    gsum: np.ndarray  #: ``G_i``, (n, 3) float64, 1/m.
    gb: np.ndarray  #: ``sum_b psi_b grad_i W_ib``, (n, 3) float64, 1/m.
    factor: np.ndarray  #: DFSPH factor (0: out of the solve), (n,) float64, m^2.
    count: np.ndarray  #: Neighbours, fluid and wall, (n,) int64.
    n: np.ndarray  #: Relative number density ``n_i``, (n,) float64.
    inv_n: np.ndarray  #: ``1 / n_i``, (n,) float64.
    div: np.ndarray  #: ``Dn_i/Dt``, (n,) float64, 1/s.


@njit(cache=True, inline="always")
def _boundary_sums(kind, h, q0, q1, q2, b_origin, b_cs, b_slab, b_dims, b_cell_start, b_pts,
                   b_volume, b_near):  # fmt: skip
    """``sum_b psi_b W_ib / sigma`` (kernel shape only), ``sum_b psi_b grad_i W_ib`` and the
    number of boundary particles within ``h`` of the point ``q`` (slab-grid walk; none where
    ``b_near``, ``RowGrid.reach_mask``, says the cell has no boundary particle near it)."""
    h2 = h * h
    inv_h = 1.0 / h
    sgd = sigma(kind, h) * inv_h
    b0 = b1 = b2 = sb = 0.0
    cnt = 0
    cx = min(max(sph.cell_coord(q0, b_origin[0], 1.0 / b_cs), 0), b_near.shape[0] - 1)
    cy = min(max(sph.cell_coord(q1, b_origin[1], 1.0 / b_cs), 0), b_near.shape[1] - 1)
    cz = min(max(sph.cell_coord(q2, b_origin[2], 1.0 / b_cs), 0), b_near.shape[2] - 1)
    if b_near[cx, cy, cz] == 0:  # most of the fluid: far from every wall
        return sb, b0, b1, b2, cnt
    rp, x0, x1, y0, y1 = walk_bounds(q0, q1, h, b_origin, b_cs, b_dims)
    for ix in range(x0, x1 + 1):
        for iy in range(y0, y1 + 1):
            k0, k1 = column_span(q0, q1, q2, rp, ix, iy, b_origin, b_cs, b_slab, b_dims,
                                 b_cell_start)  # fmt: skip
            for k in range(k0, k1):
                dx, dy, dz = pair_offset(b_pts, q0, q1, q2, k)
                r2 = dx * dx + dy * dy + dz * dz
                if r2 >= h2:
                    continue
                r = max(math.sqrt(r2), 1e-300)  # dW/dr is 0 at r = 0: a zero gradient
                sb += b_volume[k] * shape_w(kind, r * inv_h)
                f = b_volume[k] * sgd * shape_dw(kind, r * inv_h) / r
                b0 += f * dx
                b1 += f * dy
                b2 += f * dz
                cnt += 1
    return sb, b0, b1, b2, cnt


@njit(cache=True, inline="always")
def _put3(out, i, a0, a1, a2):
    """``out[i] = (a0, a1, a2)`` for an (n, 3) array."""
    out[i, 0] = a0
    out[i, 1] = a1
    out[i, 2] = a2


@njit(cache=True, inline="always")
def _find_pairs(q0, q1, q2, ki, h, h2, base, cap, origin, cs, slab, dims, cell_start, pts,
                pair_j):  # fmt: skip
    """The sorted points after rank ``ki`` within ``h`` (``h2 = h^2``) of ``q`` into
    ``pair_j[base : base + min(m, cap)]`` (sorted indices); returns their number ``m``."""
    m = 0
    rp, x0, x1, y0, y1 = walk_bounds(q0, q1, h, origin, cs, dims)
    for ix in range(x0, x1 + 1):
        for iy in range(y0, y1 + 1):
            k0, k1 = column_span(q0, q1, q2, rp, ix, iy, origin, cs, slab, dims, cell_start)
            # hits first, without branches (a mispredicted one per candidate costs more than
            # the arithmetic); past ``cap`` they overwrite the last slot
            for k in range(max(k0, ki + 1), k1):
                dx, dy, dz = pair_offset(pts, q0, q1, q2, k)
                pair_j[base + min(m, cap - 1)] = k
                m += dx * dx + dy * dy + dz * dz < h2
    return m


@njit(cache=True, parallel=True)
def pair_pass(kc, fluid, grid, blocks, rows):
    """The fluid half of :func:`dfsph_neighbours`: the pair rows, each particle's fluid sums
    into its block's accumulator (components 0-6: kernel sum, ``G_i``, ``sum |g_ij|^2``, pair
    count, ``Dn_i/Dt``) and the blocks' particle ranges.

    Args:
        kc: The kernel (:class:`KernelConsts`).
        fluid: Positions, grid ranks and velocities (:class:`FluidParticles`).
        grid: The fluid's slab grid (:class:`SlabGrid`).
        blocks: Blocks and accumulators (:class:`Blocks`); ``bot``, ``top`` are written.
        rows: Output, the pair rows (:class:`PairOut`).
    """
    kind, h, v0 = kc.kind, kc.h, kc.v0
    particle_x = fluid.x
    particle_rank = fluid.rank
    particle_v = fluid.v
    origin = grid.origin
    cs = grid.cs
    slab = grid.slab
    dims = grid.dims
    cell_start = grid.cell_start
    order = grid.order
    pts = grid.points
    block_lo = blocks.lo
    block_bot = blocks.bot
    block_top = blocks.top
    acc = blocks.acc
    cap = rows.cap
    pair_j = rows.j
    pair_grad = rows.grad
    particle_m = rows.m
    h2 = h * h
    inv_h = 1.0 / h
    sgd = sigma(kind, h) * inv_h
    w0 = shape_w(kind, 0.0)
    nb = block_lo.shape[0] - 1
    for b in prange(nb):
        bot = block_lo[b]
        top = block_lo[b + 1] - 1
        for i in range(block_lo[b], block_lo[b + 1]):
            q0, q1, q2 = particle_x[i, 0], particle_x[i, 1], particle_x[i, 2]
            vi0, vi1, vi2 = particle_v[i, 0], particle_v[i, 1], particle_v[i, 2]
            base = i * cap
            m = _find_pairs(q0, q1, q2, particle_rank[i], h, h2, base, cap, origin, cs, slab, dims,
                            cell_start, pts, pair_j)  # fmt: skip
            particle_m[i] = m
            s = w0  # the particle itself
            g0 = g1 = g2 = sq = dv = 0.0
            for t in range(base, base + min(m, cap)):
                k = pair_j[t]
                dx, dy, dz = pair_offset(pts, q0, q1, q2, k)
                r = max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-300)  # 0: zero gradient
                qq = r * inv_h
                w = shape_w(kind, qq)
                f = v0 * sgd * shape_dw(kind, qq) / r
                a0 = f * dx
                a1 = f * dy
                a2 = f * dz
                a2s = a0 * a0 + a1 * a1 + a2 * a2
                j = order[k]
                pair_j[t] = j
                _put3(pair_grad, t, a0, a1, a2)
                s += w
                g0 += a0
                g1 += a1
                g2 += a2
                sq += a2s
                acc[b, j, 0] += w
                acc[b, j, 1] -= a0
                acc[b, j, 2] -= a1
                acc[b, j, 3] -= a2
                acc[b, j, 4] += a2s
                acc[b, j, 5] += 1.0
                c = a0 * (vi0 - particle_v[j, 0]) + a1 * (vi1 - particle_v[j, 1])
                c += a2 * (vi2 - particle_v[j, 2])
                dv += c
                acc[b, j, 6] += c
                bot = min(bot, j)
                top = max(top, j)
            acc[b, i, 0] += s
            acc[b, i, 1] += g0
            acc[b, i, 2] += g1
            acc[b, i, 3] += g2
            acc[b, i, 4] += sq
            acc[b, i, 5] += m
            acc[b, i, 6] += dv
        block_bot[b] = bot
        block_top[b] = top


@njit(cache=True, parallel=True)
def gather_pass(kc, fluid, walls, blocks, out):
    """The second half of :func:`dfsph_neighbours`: each particle's block sums (clearing the
    accumulators) and wall sums, into the outputs.

    Args:
        kc: The kernel (:class:`KernelConsts`).
        fluid: Positions and velocities (:class:`FluidParticles`; ``rank`` is not read).
        walls: The boundary particles (:class:`Walls`).
        blocks: Blocks and accumulators after :func:`pair_pass` (:class:`Blocks`).
        out: Output, the per-particle sums (:class:`DensityOut`).
    """
    kind, h, v0 = kc.kind, kc.h, kc.v0
    particle_x = fluid.x
    particle_v = fluid.v
    b_origin = walls.grid.origin
    b_cs = walls.grid.cs
    b_slab = walls.grid.slab
    b_dims = walls.grid.dims
    b_cell_start = walls.grid.cell_start
    b_pts = walls.grid.points
    b_volume = walls.volume
    b_near = walls.near
    block_bot = blocks.bot
    block_top = blocks.top
    acc = blocks.acc
    particle_gsum = out.gsum
    particle_gb = out.gb
    particle_factor = out.factor
    particle_count = out.count
    particle_n = out.n
    particle_inv_n = out.inv_n
    particle_div = out.div
    sg = sigma(kind, h)
    sgd = sg * (1.0 / h)
    for i in prange(particle_x.shape[0]):
        s = _gather(acc, block_bot, block_top, i, 0)
        g0 = _gather(acc, block_bot, block_top, i, 1)
        g1 = _gather(acc, block_bot, block_top, i, 2)
        g2 = _gather(acc, block_bot, block_top, i, 3)
        sq = _gather(acc, block_bot, block_top, i, 4)
        cnt = int(_gather(acc, block_bot, block_top, i, 5) + 0.5)
        dv = _gather(acc, block_bot, block_top, i, 6)
        sb, b0, b1, b2, bc = _boundary_sums(kind, h, particle_x[i, 0], particle_x[i, 1],
                                            particle_x[i, 2], b_origin, b_cs, b_slab, b_dims,
                                            b_cell_start, b_pts, b_volume,
                                            b_near)  # fmt: skip
        _put3(particle_gb, i, b0, b1, b2)
        g0 += b0
        g1 += b1
        g2 += b2
        _put3(particle_gsum, i, g0, g1, g2)
        ss = g0 * g0 + g1 * g1 + g2 * g2 + sq
        particle_factor[i] = 1.0 / ss if ss > 1e-9 * sgd * sgd * v0 * v0 else 0.0
        particle_count[i] = cnt + bc
        n = sg * (v0 * s + sb)
        particle_n[i] = n
        particle_inv_n[i] = 1.0 / n
        particle_div[i] = dv + b0 * particle_v[i, 0] + b1 * particle_v[i, 1] + b2 * particle_v[i, 2]


def dfsph_neighbours(
    kc: KernelConsts,
    fluid: FluidParticles,
    grid: SlabGrid,
    walls: Walls,
    blocks: Blocks,
    rows: PairOut,
    out: DensityOut,
) -> None:
    """The neighbour search, number density and DFSPH factor in one pass over slab grids
    (``rowgrid.RowGrid``, as :class:`SlabGrid`) of the fluid (``grid.order`` maps its sorted
    points to particles, ``fluid.rank`` back) and the boundary (``walls``: its volumes in its
    sorted order and its ``RowGrid.reach_mask``).

    Each pair of fluid particles within ``h`` of each other is found and stored once, by the
    one earlier in the grid's order (in a column, only the sorted points after the particle's
    own are searched): particle i's pairs are ``rows.j[i cap : i cap + rows.m[i]]`` with their
    gradients ``g_ij`` (``rows.grad``), and every kernel that uses them gives each pair's share
    to both particles (``g_ji = -g_ij``). A particle with more than ``cap`` pairs reports its
    full count in ``rows.m`` (the caller grows ``cap`` and repeats). The particles are taken in
    fixed blocks (``blocks.lo``); the other end's shares go to the block's accumulator
    ``blocks.acc[b]`` (scratch, all zero between kernels: each reader clears what it read), and
    the range of particles each block touched is written to ``blocks.bot``, ``blocks.top`` for
    the kernels of the step.

    Also (``out``, :class:`DensityOut`) ``G_i``, ``sum_b psi_b grad_i W_ib``, the DFSPH factor
    ``1 / (|G_i|^2 + sum_j |g_ij|^2)``, the neighbour count (fluid and boundary), the relative
    number density ``n_i = V0 sum_j W_ij + sum_b psi_b W_ib`` (self included), ``1 / n_i`` and,
    from the velocities ``fluid.v``, its rate of change ``Dn_i/Dt`` of the module docstring
    (the divergence solve's first source).
    """
    pair_pass(kc, fluid, grid, blocks, rows)
    gather_pass(kc, fluid, walls, blocks, out)


@njit(cache=True)
def pairs_to_lists(pair_start, particle_m, pair_j, offsets, nbr):
    """CSR neighbour lists (self first, then every neighbour within ``h``) from the half pairs
    of :func:`dfsph_neighbours`, for the kernels that take ``offsets, nbr``.

    Args:
        offsets: Output, (n + 1,) int64.
        nbr: Output, (2 sum(particle_m) + n,) int64.
    """
    n = particle_m.shape[0]
    deg = np.ones(n, np.int64)
    for i in range(n):
        deg[i] += particle_m[i]
        for k in range(pair_start[i], pair_start[i] + particle_m[i]):
            deg[pair_j[k]] += 1
    offsets[0] = 0
    for i in range(n):
        offsets[i + 1] = offsets[i] + deg[i]
        nbr[offsets[i]] = i
        deg[i] = offsets[i] + 1  # next free slot
    for i in range(n):
        for k in range(pair_start[i], pair_start[i] + particle_m[i]):
            j = pair_j[k]
            nbr[deg[i]] = j
            deg[i] += 1
            nbr[deg[j]] = i
            deg[j] += 1


@njit(cache=True)  # not numba-inlined: that breaks the parfor reduction of dfsph_source
def _gather(acc, block_bot, block_top, i, c):
    """Sum over the blocks of ``acc[b, i, c]`` (those whose range reaches particle ``i``),
    clearing what it read (the accumulators are zero between kernels)."""
    t = 0.0
    for b in range(block_top.shape[0]):
        if block_bot[b] <= i <= block_top[b]:
            t += acc[b, i, c]
            acc[b, i, c] = 0.0
    return t


@njit(cache=True, parallel=True)
def dfsph_source(density, dt, min_count, particle_n, pair_start, particle_m, pair_j, pair_grad,
                 particle_gb, particle_factor, particle_count, particle_v, block_lo, block_bot,
                 block_top, acc, particle_kappa):  # fmt: skip
    """The source ``s_i`` and ``kappa_i`` (particle_kappa, (n,) m^2/s^2) of the constant-density
    (``density`` True) or divergence solve, from the current velocities; returns ``sum_i s_i``
    (1 for the density solve, 1/s for the divergence solve).

    Each half pair gives ``g_ij . (v_i - v_j)`` to both i and j (``g_ji . (v_j - v_i)`` is the
    same number). The rows are split in fixed blocks (``block_lo``, (B + 1,)), each summing into
    its own accumulator ``acc[b]`` (component 0; zero between kernels, over the particles
    ``block_bot[b]..block_top[b]`` of :func:`dfsph_neighbours`), so that no two threads write one
    place and the sums do not depend on the number of threads."""
    nb = block_top.shape[0]
    for b in prange(nb):
        for i in range(block_lo[b], block_lo[b + 1]):
            vi0, vi1, vi2 = particle_v[i, 0], particle_v[i, 1], particle_v[i, 2]
            d = 0.0
            for k in range(pair_start[i], pair_start[i] + particle_m[i]):
                j = pair_j[k]
                c = (
                    pair_grad[k, 0] * (vi0 - particle_v[j, 0])
                    + pair_grad[k, 1] * (vi1 - particle_v[j, 1])
                    + pair_grad[k, 2] * (vi2 - particle_v[j, 2])
                )
                d += c
                acc[b, j, 0] += c
            acc[b, i, 0] += d
    scale = 1.0 / (dt * dt) if density else 1.0 / dt
    total = 0.0
    for i in prange(particle_v.shape[0]):
        d = particle_gb[i, 0] * particle_v[i, 0] + particle_gb[i, 1] * particle_v[i, 1]
        d += particle_gb[i, 2] * particle_v[i, 2] + _gather(acc, block_bot, block_top, i, 0)
        if density:
            s = max(particle_n[i] + dt * d - 1.0, 0.0)
        elif particle_count[i] < min_count:
            s = 0.0  # particle deficiency (free surface): no divergence solve, as SPlisHSPlasH
        else:
            s = max(d, 0.0)
        particle_kappa[i] = s * particle_factor[i] * scale
        total += s
    return total


@njit(cache=True, inline="always")
def _sub_scaled3(acc, b, j, f, g0, g1, g2):
    """``acc[b, j, 0:3] -= f g`` (the other end's share of a pair)."""
    acc[b, j, 0] -= f * g0
    acc[b, j, 1] -= f * g1
    acc[b, j, 2] -= f * g2


@njit(cache=True, inline="always")
def _add3(acc, b, i, a0, a1, a2):
    """``acc[b, i, 0:3] += a`` (a particle's own summed share)."""
    acc[b, i, 0] += a0
    acc[b, i, 1] += a1
    acc[b, i, 2] += a2


@njit(cache=True, parallel=True)
def dfsph_update(dt, lo, hi, particle_x, pair_start, particle_m, pair_j, pair_grad,
                 particle_gsum, particle_kappa, block_lo, block_bot, block_top, acc, particle_v):  # fmt: skip
    """``v_i -= dt (kappa_i G_i + sum_j kappa_j g_ij)``: the pressure velocity change of the
    module docstring; a half pair gives ``kappa_j g_ij`` to i and ``-kappa_i g_ij`` to j, summed
    by blocks as in :func:`dfsph_source`. A velocity that would carry the particle out of the
    box ``[lo, hi]`` in ``dt`` is cut to land on it, so that the position clamp of
    ``kernels.integrate`` does not undo what the solve assumed."""
    nb = block_top.shape[0]
    for b in prange(nb):
        for i in range(block_lo[b], block_lo[b + 1]):
            ki = particle_kappa[i]
            a0 = a1 = a2 = 0.0
            for k in range(pair_start[i], pair_start[i] + particle_m[i]):
                j = pair_j[k]
                kj = particle_kappa[j]
                g0, g1, g2 = pair_grad[k, 0], pair_grad[k, 1], pair_grad[k, 2]
                a0 += kj * g0
                a1 += kj * g1
                a2 += kj * g2
                _sub_scaled3(acc, b, j, ki, g0, g1, g2)
            _add3(acc, b, i, a0, a1, a2)
    for i in prange(particle_v.shape[0]):
        ki = particle_kappa[i]
        for c in range(3):
            a = ki * particle_gsum[i, c] + _gather(acc, block_bot, block_top, i, c)
            particle_v[i, c] -= dt * a
            x = particle_x[i, c]
            xn = x + dt * particle_v[i, c]
            if xn < lo[c]:
                particle_v[i, c] = min((lo[c] - x) / dt, 0.0)
            elif xn > hi[c]:
                particle_v[i, c] = max((hi[c] - x) / dt, 0.0)


@njit(cache=True, parallel=True)
def nonpressure_accelerations(h, particle_nu, gravity, particle_x, particle_v, particle_inv_n,
                              particle_rest_density, particle_inertia, pair_start, particle_m,
                              pair_j, pair_grad, block_lo, block_bot, block_top, acc,
                              particle_a):  # fmt: skip
    """Viscosity and gravity accelerations, m/s^2, as in ``kernels.accelerations`` without the
    pressure (viscosity ``10 sum_j nu_ij (v_ij . x_ij) / (n_j (|x_ij|^2 + 0.01 h^2)) g_ij``, the
    pair viscosity ``kernels.pair_viscosity`` of ``particle_nu``;
    weight ``g rho0_i / rhobar_i``), on the stored half pairs (j gets ``-(v_ij . x_ij) /
    (n_i (...)) g_ij``), summed by blocks as in :func:`dfsph_source`."""
    eps = 0.01 * h * h
    nb = block_top.shape[0]
    for b in prange(nb):
        for i in range(block_lo[b], block_lo[b + 1]):
            xi0, xi1, xi2 = particle_x[i, 0], particle_x[i, 1], particle_x[i, 2]
            vi0, vi1, vi2 = particle_v[i, 0], particle_v[i, 1], particle_v[i, 2]
            ini, nui = particle_inv_n[i], particle_nu[i]
            av0 = av1 = av2 = 0.0
            for k in range(pair_start[i], pair_start[i] + particle_m[i]):
                j = pair_j[k]
                dx, dy, dz = pair_offset(particle_x, xi0, xi1, xi2, j)
                vd = approach_speed(particle_v, vi0, vi1, vi2, j, dx, dy, dz)
                vf = pair_viscosity(nui, particle_nu[j]) * vd / (dx * dx + dy * dy + dz * dz + eps)
                g0, g1, g2 = pair_grad[k, 0], pair_grad[k, 1], pair_grad[k, 2]
                fi = vf * particle_inv_n[j]
                av0 += fi * g0
                av1 += fi * g1
                av2 += fi * g2
                fj = vf * ini
                _sub_scaled3(acc, b, j, fj, g0, g1, g2)
            _add3(acc, b, i, av0, av1, av2)
    cv = 10.0
    for i in prange(particle_x.shape[0]):
        gw = particle_rest_density[i] / particle_inertia[i]
        for c in range(3):
            particle_a[i, c] = gw * gravity[c] + cv * _gather(acc, block_bot, block_top, i, c)


@njit(cache=True, parallel=True)
def add_scaled(dt, particle_a, particle_v):
    """``v += dt a``."""
    for i in prange(particle_v.shape[0]):
        particle_v[i, 0] += dt * particle_a[i, 0]
        particle_v[i, 1] += dt * particle_a[i, 1]
        particle_v[i, 2] += dt * particle_a[i, 2]
