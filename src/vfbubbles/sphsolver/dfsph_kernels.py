"""Numba kernels of the DFSPH pressure solver (Bender and Koschier 2015; SPlisHSPlasH's
``TimeStepDFSPH``), in the number-density formulation of ``kernels`` (inputs before outputs).

The density ratio is the relative number density ``n_i = V0 sum_j W_ij + sum_b psi_b W_ib``
(1 at rest, whatever the particle's rest density). Pressure acts through a stiffness
``kappa_i`` (m^2/s^2) as the velocity change ``dv_i = -dt [V0 sum_j (kappa_i + kappa_j)
grad_i W_ij + kappa_i sum_b psi_b grad_i W_ib]`` (Akinci boundary: the wall carries the
particle's own kappa). Per step the pair gradients ``g_ij = V0 grad_i W_ij`` (zero outside the
support) are stored once, as the positions do not change within the two solves; the DFSPH
factor is ``1 / (|G_i|^2 + sum_j |g_ij|^2)``, ``G_i = sum_j g_ij + sum_b psi_b grad_i W_ib``.
With the source ``s_i`` (the density error to remove) the Jacobi update is
``kappa_i = s_i factor_i / dt^2`` (constant-density solve, ``s_i = max(n_i + dt Dn_i/Dt - 1,
0)``) or ``kappa_i = s_i factor_i / dt`` (divergence solve, ``s_i = max(Dn_i/Dt, 0)``, zero for
particles with fewer than ``min_count`` neighbours), and
``Dn_i/Dt = sum_j g_ij . (v_i - v_j) + sum_b psi_b grad_i W_ib . v_i``.
"""

from __future__ import annotations

import math

from numba import njit, prange

from .. import sph
from .kernels import shape_dw, shape_w, sigma
from .rowgrid import column_range


@njit(cache=True, parallel=True)
def dfsph_neighbours(kind, h, v0, particle_x, origin, cs, slab, dims, cell_start, order, pts,
                     b_origin, b_cs, b_slab, b_dims, b_cell_start, b_pts, b_volume, cap, pair_j,
                     pair_grad, particle_m, particle_gsum, particle_gb, particle_factor,
                     particle_count, particle_n, particle_inv_n):  # fmt: skip
    """The neighbour search, number density and DFSPH factor in one pass over slab grids
    (``rowgrid.RowGrid``: cell edge ``cs``, slab thickness ``slab``) of the fluid (``order``
    maps its sorted points ``pts`` to particles) and the boundary (``b_volume``: the boundary
    volumes in its sorted order).

    Writes the fluid neighbours within ``h`` (self excluded) of particle i to
    ``pair_j[i cap : i cap + particle_m[i]]`` (int32) with their gradients ``g_ij``
    (pair_grad, (n cap, 3) float32 1/m); a particle with more than ``cap`` neighbours stores
    the first ``cap`` and reports its full count in ``particle_m`` (the caller grows ``cap``
    and repeats). Also ``G_i`` (particle_gsum), ``sum_b psi_b grad_i W_ib`` (particle_gb),
    the DFSPH factor, the neighbour count (fluid and boundary), the relative number density
    ``n_i = V0 sum_j W_ij + sum_b psi_b W_ib`` (particle_n; self included) and ``1 / n_i``.
    """
    h2 = h * h
    inv_h = 1.0 / h
    sg = sigma(kind, h)
    sgd = sg * inv_h
    w0 = shape_w(kind, 0.0)
    for i in prange(particle_x.shape[0]):
        q0, q1, q2 = particle_x[i, 0], particle_x[i, 1], particle_x[i, 2]
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        sq = 0.0
        m = 0
        z = 0
        base = i * cap
        # fluid: 3 x 3 columns, in each the slabs within reach in z
        rp = h * (1.0 + sph.SLACK) + sph.SLACK * cs
        inv_c = 1.0 / cs
        x0, x1 = sph.axis_range(q0, rp, origin[0], inv_c, dims[0])
        y0, y1 = sph.axis_range(q1, rp, origin[1], inv_c, dims[1])
        for ix in range(x0, x1 + 1):
            gx = sph.axis_gap(q0, origin[0] + ix * cs, origin[0] + (ix + 1) * cs)
            for iy in range(y0, y1 + 1):
                gy = sph.axis_gap(q1, origin[1] + iy * cs, origin[1] + (iy + 1) * cs)
                lo, hi = column_range(q2, rp * rp - gx * gx - gy * gy, origin[2], 1.0 / slab,
                                      dims[2])  # fmt: skip
                if lo > hi:
                    continue
                row = (ix * dims[1] + iy) * dims[2]
                # hits first, without branches (a mispredicted one per candidate costs more
                # than the arithmetic); past ``cap`` they overwrite the last slot, and the count
                # tells the caller to grow the rows
                for k in range(cell_start[row + lo], cell_start[row + hi + 1]):
                    dx = q0 - pts[k, 0]
                    dy = q1 - pts[k, 1]
                    dz = q2 - pts[k, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    pair_j[base + min(m, cap - 1)] = k
                    m += (r2 < h2) & (r2 > 0.0)
                    z += r2 == 0.0
        s = z * w0  # the particle itself (and any exactly on it)
        for t in range(base, base + min(m, cap)):
            k = pair_j[t]
            dx = q0 - pts[k, 0]
            dy = q1 - pts[k, 1]
            dz = q2 - pts[k, 2]
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            qq = r * inv_h
            s += shape_w(kind, qq)
            f = v0 * sgd * shape_dw(kind, qq) / r
            a0 = f * dx
            a1 = f * dy
            a2 = f * dz
            pair_j[t] = order[k]
            pair_grad[t, 0] = a0
            pair_grad[t, 1] = a1
            pair_grad[t, 2] = a2
            g0 += a0
            g1 += a1
            g2 += a2
            sq += a0 * a0 + a1 * a1 + a2 * a2
        particle_m[i] = m
        cnt = m
        # boundary: the same walk over its (static) grid
        b0 = 0.0
        b1 = 0.0
        b2 = 0.0
        sb = 0.0
        rp = h * (1.0 + sph.SLACK) + sph.SLACK * b_cs
        inv_c = 1.0 / b_cs
        x0, x1 = sph.axis_range(q0, rp, b_origin[0], inv_c, b_dims[0])
        y0, y1 = sph.axis_range(q1, rp, b_origin[1], inv_c, b_dims[1])
        for ix in range(x0, x1 + 1):
            gx = sph.axis_gap(q0, b_origin[0] + ix * b_cs, b_origin[0] + (ix + 1) * b_cs)
            for iy in range(y0, y1 + 1):
                gy = sph.axis_gap(q1, b_origin[1] + iy * b_cs, b_origin[1] + (iy + 1) * b_cs)
                lo, hi = column_range(q2, rp * rp - gx * gx - gy * gy, b_origin[2],
                                      1.0 / b_slab, b_dims[2])  # fmt: skip
                if lo > hi:
                    continue
                row = (ix * b_dims[1] + iy) * b_dims[2]
                for k in range(b_cell_start[row + lo], b_cell_start[row + hi + 1]):
                    dx = q0 - b_pts[k, 0]
                    dy = q1 - b_pts[k, 1]
                    dz = q2 - b_pts[k, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 >= h2:
                        continue
                    r = math.sqrt(r2)
                    sb += b_volume[k] * shape_w(kind, r * inv_h)
                    cnt += 1
                    if r2 == 0.0:
                        continue
                    f = b_volume[k] * sgd * shape_dw(kind, r * inv_h) / r
                    b0 += f * dx
                    b1 += f * dy
                    b2 += f * dz
        particle_gb[i, 0] = b0
        particle_gb[i, 1] = b1
        particle_gb[i, 2] = b2
        g0 += b0
        g1 += b1
        g2 += b2
        particle_gsum[i, 0] = g0
        particle_gsum[i, 1] = g1
        particle_gsum[i, 2] = g2
        ss = g0 * g0 + g1 * g1 + g2 * g2 + sq
        particle_factor[i] = 1.0 / ss if ss > 1e-9 * sgd * sgd * v0 * v0 else 0.0
        particle_count[i] = cnt
        n = sg * (v0 * s + sb)
        particle_n[i] = n
        particle_inv_n[i] = 1.0 / n


@njit(cache=True, parallel=True)
def pairs_to_lists(cap, particle_m, pair_j, offsets, nbr):
    """CSR neighbour lists (self first, then the stored pairs) from the pair rows of
    :func:`dfsph_neighbours`, for the kernels that take ``offsets, nbr``: ``offsets`` (n + 1,)
    must hold the running sum of ``particle_m + 1``; ``nbr`` (offsets[n],) int64."""
    for i in prange(particle_m.shape[0]):
        o = offsets[i]
        nbr[o] = i
        for m in range(particle_m[i]):
            nbr[o + 1 + m] = pair_j[i * cap + m]


@njit(cache=True, parallel=True)
def dfsph_source(density, dt, min_count, particle_n, offsets, particle_m, pair_j, pair_grad,
                 particle_gb,
particle_factor, particle_count, particle_v, particle_kappa):  # fmt: skip
    """The source ``s_i`` and ``kappa_i`` (particle_kappa, (n,) m^2/s^2) of the constant-density
    (``density`` True) or divergence solve, from the current velocities; returns ``sum_i s_i``
    (1 for the density solve, 1/s for the divergence solve)."""
    scale = 1.0 / (dt * dt) if density else 1.0 / dt
    total = 0.0
    for i in prange(particle_v.shape[0]):
        vi0, vi1, vi2 = particle_v[i, 0], particle_v[i, 1], particle_v[i, 2]
        d = particle_gb[i, 0] * vi0 + particle_gb[i, 1] * vi1 + particle_gb[i, 2] * vi2
        for k in range(offsets[i], offsets[i] + particle_m[i]):
            j = pair_j[k]
            d += (
                pair_grad[k, 0] * (vi0 - particle_v[j, 0])
                + pair_grad[k, 1] * (vi1 - particle_v[j, 1])
                + pair_grad[k, 2] * (vi2 - particle_v[j, 2])
            )
        if density:
            s = max(particle_n[i] + dt * d - 1.0, 0.0)
        elif particle_count[i] < min_count:
            s = 0.0  # particle deficiency (free surface): no divergence solve, as SPlisHSPlasH
        else:
            s = max(d, 0.0)
        particle_kappa[i] = s * particle_factor[i] * scale
        total += s
    return total


@njit(cache=True, parallel=True)
def dfsph_update(dt, lo, hi, particle_x, offsets, particle_m, pair_j, pair_grad, particle_gsum,
                 particle_kappa, particle_v):  # fmt: skip
    """``v_i -= dt (kappa_i G_i + sum_j kappa_j g_ij)``: the pressure velocity change of the
    module docstring (reads only kappa, writes only v_i: race free). A velocity that would carry
    the particle out of the box ``[lo, hi]`` in ``dt`` is cut to land on it, so that the position
    clamp of ``kernels.integrate`` does not undo what the solve assumed."""
    for i in prange(particle_v.shape[0]):
        ki = particle_kappa[i]
        a0 = ki * particle_gsum[i, 0]
        a1 = ki * particle_gsum[i, 1]
        a2 = ki * particle_gsum[i, 2]
        for k in range(offsets[i], offsets[i] + particle_m[i]):
            kj = particle_kappa[pair_j[k]]
            a0 += kj * pair_grad[k, 0]
            a1 += kj * pair_grad[k, 1]
            a2 += kj * pair_grad[k, 2]
        particle_v[i, 0] -= dt * a0
        particle_v[i, 1] -= dt * a1
        particle_v[i, 2] -= dt * a2
        for c in range(3):
            x = particle_x[i, c]
            xn = x + dt * particle_v[i, c]
            if xn < lo[c]:
                particle_v[i, c] = min((lo[c] - x) / dt, 0.0)
            elif xn > hi[c]:
                particle_v[i, c] = max((hi[c] - x) / dt, 0.0)


@njit(cache=True, parallel=True)
def nonpressure_accelerations(h, nu, gravity, particle_x, particle_v, particle_inv_n,
                              particle_rest_density, particle_inertia, offsets, particle_m,
                              pair_j, pair_grad, particle_a):  # fmt: skip
    """Viscosity and gravity accelerations, m/s^2, as in ``kernels.accelerations`` without the
    pressure (viscosity ``10 nu sum_j (v_ij . x_ij) / (n_j (|x_ij|^2 + 0.01 h^2)) g_ij``;
    weight ``g rho0_i / rhobar_i``), on the stored pair gradients."""
    eps = 0.01 * h * h
    for i in prange(particle_x.shape[0]):
        xi0, xi1, xi2 = particle_x[i, 0], particle_x[i, 1], particle_x[i, 2]
        vi0, vi1, vi2 = particle_v[i, 0], particle_v[i, 1], particle_v[i, 2]
        av0 = 0.0
        av1 = 0.0
        av2 = 0.0
        for k in range(offsets[i], offsets[i] + particle_m[i]):
            j = pair_j[k]
            dx = xi0 - particle_x[j, 0]
            dy = xi1 - particle_x[j, 1]
            dz = xi2 - particle_x[j, 2]
            vd = (vi0 - particle_v[j, 0]) * dx + (vi1 - particle_v[j, 1]) * dy
            vd += (vi2 - particle_v[j, 2]) * dz
            vf = vd * particle_inv_n[j] / (dx * dx + dy * dy + dz * dz + eps)
            av0 += vf * pair_grad[k, 0]
            av1 += vf * pair_grad[k, 1]
            av2 += vf * pair_grad[k, 2]
        gw = particle_rest_density[i] / particle_inertia[i]
        cv = 10.0 * nu
        particle_a[i, 0] = gw * gravity[0] + cv * av0
        particle_a[i, 1] = gw * gravity[1] + cv * av1
        particle_a[i, 2] = gw * gravity[2] + cv * av2


@njit(cache=True, parallel=True)
def add_scaled(dt, particle_a, particle_v):
    """``v += dt a``."""
    for i in prange(particle_v.shape[0]):
        particle_v[i, 0] += dt * particle_a[i, 0]
        particle_v[i, 1] += dt * particle_a[i, 1]
        particle_v[i, 2] += dt * particle_a[i, 2]
