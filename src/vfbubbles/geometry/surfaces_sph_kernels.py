"""Numba kernels of the anisotropic-kernel surface of SPH particles (Yu and Turk 2013).

Reference: J. Yu and G. Turk, "Reconstructing surfaces of particle-based fluids using anisotropic
kernels", ACM Transactions on Graphics 32(1), article 5, 2013 (below "YT13"); equation numbers
refer to that paper. :mod:`vfbubbles.surfaces_sph` drives these kernels and documents the
parameters; everything here works on plain float64/int64 arrays.

Neighbour statistics walk the uniform cell grid of :class:`vfbubbles.core.sph.CellGrid` (points sorted by
cell, cells of one z-row contiguous) with the same row pruning as :func:`vfbubbles.core.sph.radius_count`.
The colour field is evaluated plane by plane: particles are sorted by the first grid plane their
ellipsoid's bounding box reaches, and each x-plane of grid nodes (one ``prange`` iteration) sums the
particles whose box spans it, so no two threads ever write the same node.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from vfbubbles.core.sph import SLACK, axis_gap, axis_range

#: Normalisation of the splat kernel ``P(q) = SIGMA_P (1 - q^2)^3`` on the unit ball (3D).
SIGMA_P = 315.0 / (64.0 * math.pi)


@njit(cache=True, inline="always")
def smoothing_weight(d, r):
    """Isotropic weight of the neighbour statistics, YT13 Eq. (11): ``w = 1 - (d / r)^3``, d < r.

    Args:
        d: Distance between two particles, m.
        r: Neighbourhood radius, m.

    Returns:
        The dimensionless weight, 0 for ``d >= r``.
    """
    if d >= r:
        return 0.0
    q = d / r
    return 1.0 - q * q * q


@njit(cache=True, inline="always")
def splat_profile(q2):
    """Normalised splat kernel of YT13 Eq. (7) with ``P(q) = 315 / (64 pi) (1 - q^2)^3`` (q < 1).

    ``int_{R^3} P(|y|) dy = 1``, so ``W(r, G) = det(G) P(|G r|)`` integrates to 1 for any
    non-singular ``G`` (YT13 Eq. 14).

    Args:
        q2: Squared normalised distance ``|G r|^2``, dimensionless.

    Returns:
        ``P``, dimensionless (per unit normalised volume).
    """
    if q2 >= 1.0:
        return 0.0
    t = 1.0 - q2
    return SIGMA_P * t * t * t


@njit(cache=True)
def _moments_one(i, q0, q1, q2, r, origin, cs, dims, cell_start, order, pts, mean, cov, count):
    """Weighted mean and covariance of the neighbours of sorted point ``i`` (YT13 Eqs. 10-11)."""
    inv = 1.0 / cs
    nx, ny, nz = dims[0], dims[1], dims[2]
    ox, oy, oz = origin[0], origin[1], origin[2]
    r2 = r * r
    rp = r * (1.0 + SLACK) + SLACK * cs
    x0, x1 = axis_range(q0, rp, ox, inv, nx)
    y0, y1 = axis_range(q1, rp, oy, inv, ny)
    z0, z1 = axis_range(q2, rp, oz, inv, nz)
    ws = 0.0
    m0 = 0.0
    m1 = 0.0
    m2 = 0.0
    c00 = 0.0
    c01 = 0.0
    c02 = 0.0
    c11 = 0.0
    c12 = 0.0
    c22 = 0.0
    nb = 0
    if z0 <= z1:
        for ix in range(x0, x1 + 1):
            gx = axis_gap(q0, ox + ix * cs, ox + (ix + 1) * cs)
            for iy in range(y0, y1 + 1):
                gy = axis_gap(q1, oy + iy * cs, oy + (iy + 1) * cs)
                if gx * gx + gy * gy > rp * rp:
                    continue
                row = (ix * ny + iy) * nz
                for k in range(cell_start[row + z0], cell_start[row + z1 + 1]):
                    dx = pts[k, 0] - q0
                    dy = pts[k, 1] - q1
                    dz = pts[k, 2] - q2
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 >= r2:
                        continue
                    w = smoothing_weight(math.sqrt(d2), r)
                    ws += w
                    m0 += w * dx
                    m1 += w * dy
                    m2 += w * dz
                    c00 += w * dx * dx
                    c01 += w * dx * dy
                    c02 += w * dx * dz
                    c11 += w * dy * dy
                    c12 += w * dy * dz
                    c22 += w * dz * dz
                    if k != i:
                        nb += 1
    count[i] = nb
    if ws <= 0.0:  # cannot happen for a query that is itself a point, kept for safety
        ws = 1.0
    m0 /= ws
    m1 /= ws
    m2 /= ws
    mean[i, 0] = q0 + m0
    mean[i, 1] = q1 + m1
    mean[i, 2] = q2 + m2
    # C = E_w[d d^T] - E_w[d] E_w[d]^T with d = x_j - x_i (the same as about the weighted mean).
    cov[i, 0, 0] = c00 / ws - m0 * m0
    cov[i, 0, 1] = c01 / ws - m0 * m1
    cov[i, 0, 2] = c02 / ws - m0 * m2
    cov[i, 1, 1] = c11 / ws - m1 * m1
    cov[i, 1, 2] = c12 / ws - m1 * m2
    cov[i, 2, 2] = c22 / ws - m2 * m2
    cov[i, 1, 0] = cov[i, 0, 1]
    cov[i, 2, 0] = cov[i, 0, 2]
    cov[i, 2, 1] = cov[i, 1, 2]


@njit(cache=True, parallel=True)
def neighbour_moments(r, origin, cs, dims, cell_start, order, pts, mean, cov, count):
    """Weighted neighbour mean and covariance of every particle, YT13 Eqs. (10)-(11).

    With ``w_ij = 1 - (|x_i - x_j| / r)^3`` for ``|x_i - x_j| < r`` (the particle itself included,
    ``w_ii = 1``)::

        x_i^w = sum_j w_ij x_j / sum_j w_ij
        C_i   = sum_j w_ij (x_j - x_i^w)(x_j - x_i^w)^T / sum_j w_ij

    The queries are the grid's own points in cell order (``pts``), for memory locality; the
    outputs are in that order too (row ``k`` belongs to input particle ``order[k]``).

    Args:
        r: Neighbourhood radius, m.
        origin, cs, dims, cell_start, order, pts: The :class:`vfbubbles.core.sph.CellGrid` of the
            particles (``pts``: positions in cell order, (n, 3) float64, m).
        mean: Output ``x_i^w``, (n, 3) float64, m, in cell order.
        cov: Output ``C_i``, (n, 3, 3) float64, m^2, in cell order.
        count: Output number of neighbours within ``r``, the particle itself excluded, (n,) int64,
            in cell order.
    """
    for k in prange(pts.shape[0]):
        _moments_one(k, pts[k, 0], pts[k, 1], pts[k, 2], r, origin, cs, dims, cell_start, order,
                     pts, mean, cov, count)  # fmt: skip


@njit(cache=True)
def sym_eigen3(a, w, v):
    """Eigen-decomposition of a symmetric 3 x 3 matrix by cyclic Jacobi rotations.

    ``a = V diag(w) V^T`` with orthonormal columns of ``V``; eigenvalues sorted in decreasing order.

    Args:
        a: The matrix, (3, 3) float64 (overwritten: it ends up nearly diagonal).
        w: Output eigenvalues, (3,) float64, decreasing.
        v: Output eigenvectors as columns, (3, 3) float64.
    """
    for p in range(3):
        for q in range(3):
            v[p, q] = 1.0 if p == q else 0.0
    for _sweep in range(32):
        off = a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2] + a[1, 2] * a[1, 2]
        diag = a[0, 0] * a[0, 0] + a[1, 1] * a[1, 1] + a[2, 2] * a[2, 2]
        if off <= 1e-32 * diag or off == 0.0:
            break
        for pair in range(3):
            if pair == 0:
                p, q = 0, 1
            elif pair == 1:
                p, q = 0, 2
            else:
                p, q = 1, 2
            apq = a[p, q]
            if apq == 0.0:
                continue
            theta = (a[q, q] - a[p, p]) / (2.0 * apq)
            if theta >= 0.0:
                t = 1.0 / (theta + math.sqrt(theta * theta + 1.0))
            else:
                t = -1.0 / (-theta + math.sqrt(theta * theta + 1.0))
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # A <- A P
                akp = a[k, p]
                akq = a[k, q]
                a[k, p] = c * akp - s * akq
                a[k, q] = s * akp + c * akq
            for k in range(3):  # A <- P^T A
                apk = a[p, k]
                aqk = a[q, k]
                a[p, k] = c * apk - s * aqk
                a[q, k] = s * apk + c * aqk
            for k in range(3):  # V <- V P
                vkp = v[k, p]
                vkq = v[k, q]
                v[k, p] = c * vkp - s * vkq
                v[k, q] = s * vkp + c * vkq
    for k in range(3):
        w[k] = a[k, k]
    # Sort decreasing (three elements: a small insertion sort, moving eigenvector columns along).
    for k in range(1, 3):
        j = k
        while j > 0 and w[j] > w[j - 1]:
            tw = w[j]
            w[j] = w[j - 1]
            w[j - 1] = tw
            for m in range(3):
                tv = v[m, j]
                v[m, j] = v[m, j - 1]
                v[m, j - 1] = tv
            j -= 1


@njit(cache=True, parallel=True)
def sym_eigen3_many(a, w, v):
    """:func:`sym_eigen3` of each matrix of ``a`` (n, 3, 3) into ``w`` (n, 3) and ``v`` (n, 3, 3)."""
    for i in prange(a.shape[0]):
        b = a[i].copy()
        sym_eigen3(b, w[i], v[i])


@njit(cache=True, parallel=True)
def anisotropy_matrices(cov, count, h, k_r, k_s, k_n, n_eps, g, det_g, extent):
    """Anisotropy matrices ``G_i`` of YT13 Eqs. (12)-(15) from the neighbour covariances.

    With the eigen-decomposition ``C_i = R diag(s1, s2, s3) R^T`` (``s1 >= s2 >= s3``) and the
    clamped eigenvalues ``S = diag(s1, max(s2, s1 / k_r), max(s3, s1 / k_r))``::

        S~ = k_s S / det(S)^(1/3)   if N_i > N_eps
        S~ = k_n I                  otherwise
        G_i = (1 / h) R S~^{-1} R^T

    YT13 write ``S~ = k_s S`` with ``k_s = 1400`` in their scenes' length units; normalising by
    ``det(S)^(1/3)`` instead makes ``k_s`` unit-free and gives every non-isolated particle the
    kernel volume ``k_s^3`` times that of the isotropic kernel of radius ``h`` (the shape alone
    follows the neighbourhood). The kernel of particle ``i`` is the ellipsoid
    ``|G_i (x - x_i)| < 1`` with semi-axes ``h S~_kk`` along the columns of ``R``.

    Args:
        cov: Neighbour covariances ``C_i``, (n, 3, 3) float64, m^2.
        count: Neighbour counts ``N_i``, (n,) int64.
        h: Isotropic kernel support radius, m.
        k_r: Largest ratio of the first to the other eigenvalues.
        k_s: Eigenvalue scale, dimensionless.
        k_n: Isotropic stretch of particles with ``N_i <= N_eps``.
        n_eps: ``N_eps``, the neighbour count up to which a particle is treated as isolated.
        g: Output ``G_i``, (n, 3, 3) float64, 1/m (symmetric).
        det_g: Output ``det G_i``, (n,) float64, 1/m^3.
        extent: Output half-extents of the kernel's bounding box along x, y, z, (n, 3) float64, m.
    """
    for i in prange(cov.shape[0]):
        w = np.empty(3)
        rot = np.empty((3, 3))
        st = np.empty(3)
        if count[i] > n_eps:
            a = cov[i].copy()
            sym_eigen3(a, w, rot)
            s1 = max(w[0], 0.0)
            st[0] = s1
            st[1] = max(w[1], s1 / k_r)
            st[2] = max(w[2], s1 / k_r)
            # Volume normalisation: det S~ = k_s^3 (0 when all neighbours coincide).
            scale = k_s / (st[0] * st[1] * st[2]) ** (1.0 / 3.0) if st[2] > 0.0 else 0.0
            for k in range(3):
                st[k] *= scale
            if not st[2] > 0.0:  # all neighbours coincide: fall back to the isolated kernel
                for k in range(3):
                    st[k] = k_n
        else:
            for p in range(3):
                for q in range(3):
                    rot[p, q] = 1.0 if p == q else 0.0
            for k in range(3):
                st[k] = k_n
        d = 1.0
        for k in range(3):
            d *= 1.0 / (h * st[k])
        det_g[i] = d
        for p in range(3):
            e2 = 0.0
            for q in range(3):
                gs = 0.0
                ms = 0.0
                for k in range(3):
                    gs += rot[p, k] * rot[q, k] / st[k]
                    ms += rot[p, k] * rot[q, k] * st[k]
                g[i, p, q] = gs / h
                ms *= h  # (G^-1)_pq
                e2 += ms * ms
            extent[i, p] = math.sqrt(e2)  # max of x_p over the ellipsoid: |row p of G^-1|


@njit(cache=True, parallel=True)
def smooth_centres(x, mean, lam, out):
    """Laplacian smoothing of the kernel centres, YT13 Eq. (6): ``(1 - lam) x_i + lam x_i^w``."""
    for i in prange(x.shape[0]):
        for c in range(3):
            out[i, c] = (1.0 - lam) * x[i, c] + lam * mean[i, c]


@njit(cache=True, parallel=True)
def inflate_centres(x, smoothed, mean, mu, out):
    """Taubin's inflation pass with no overshoot (a departure from YT13, see
    :mod:`vfbubbles.surfaces_sph`)::

        c_i = xs_i + mu (xs_i - xs_i^w),  d = c_i - x_i,  d1 = xs_i - x_i
        out_i = x_i + d - min(d . d1, 0) / |d1|^2 d1

    ``xs_i`` are the smoothed centres (YT13 Eq. 6) and ``xs_i^w`` their weighted neighbour mean
    (Eq. 10, over the smoothed centres). The last step removes any part of the net displacement
    that points against the smoothing step, so no centre ends up beyond its particle on the far
    side of where smoothing pulled it (which opens gaps near sharp corners).

    Args:
        x: Particle positions, (n, 3) float64, m.
        smoothed: Smoothed centres ``xs``, (n, 3) float64, m.
        mean: Weighted neighbour means of ``smoothed``, (n, 3) float64, m.
        mu: Inflation weight, >= 0.
        out: Output centres, (n, 3) float64, m.
    """
    for i in prange(x.shape[0]):
        dot = 0.0
        n1 = 0.0
        d = np.empty(3)
        for c in range(3):
            d[c] = smoothed[i, c] + mu * (smoothed[i, c] - mean[i, c]) - x[i, c]
            d1 = smoothed[i, c] - x[i, c]
            dot += d[c] * d1
            n1 += d1 * d1
        f = dot / n1 if (dot < 0.0 and n1 > 0.0) else 0.0
        for c in range(3):
            out[i, c] = x[i, c] + d[c] - f * (smoothed[i, c] - x[i, c])


@njit(cache=True)
def first_planes(centre, extent, origin0, cs, nx, first, last):
    """Range of grid x-planes ``[first, last]`` that each kernel's bounding box reaches (clamped;
    ``first > last`` when none)."""
    for i in range(centre.shape[0]):
        lo = math.ceil((centre[i, 0] - extent[i, 0] - origin0) / cs)
        hi = math.floor((centre[i, 0] + extent[i, 0] - origin0) / cs)
        first[i] = min(max(lo, 0), nx)
        last[i] = min(max(hi, -1), nx - 1)


@njit(cache=True, parallel=True)
def splat_colour(centre, g, det_g, volume, extent, origin, cs, field, plane_start, order, width):
    """Colour field of YT13 Eq. (5) at the grid nodes, plane-parallel (no write conflicts)::

        phi(x) = sum_j V_j W(x - xbar_j, G_j),  W(r, G) = det(G) P(|G r|)

    with ``V_j = m_j / rho_j`` and ``P`` the normalised kernel of :func:`splat_profile`. Node
    ``(a, b, c)`` sits at ``origin + (a, b, c) * cs``. Particle ``j`` contributes only to the nodes
    in its ellipsoid's bounding box ``xbar_j +- extent_j``.

    Args:
        centre: Kernel centres ``xbar_j``, (n, 3) float64, m.
        g: Anisotropy matrices ``G_j``, (n, 3, 3) float64, 1/m.
        det_g: ``det G_j``, (n,) float64, 1/m^3.
        volume: ``V_j``, (n,) float64, m^3.
        extent: Bounding-box half-extents, (n, 3) float64, m.
        origin: Position of node (0, 0, 0), (3,) float64, m.
        cs: Node spacing, m.
        field: Output (accumulated into, so zero it first), (nx, ny, nz) float32, dimensionless.
        plane_start: Particles whose box starts at plane ``a`` are
            ``order[plane_start[a]:plane_start[a + 1]]``, (nx + 1,) int64.
        order: Particle indices sorted by first plane, (n,) int64.
        width: Largest number of planes one box spans, int.
    """
    nx, ny, nz = field.shape
    inv = 1.0 / cs
    for a in prange(nx):
        px = origin[0] + a * cs
        for b0 in range(max(a - width + 1, 0), a + 1):
            for k in range(plane_start[b0], plane_start[b0 + 1]):
                j = order[k]
                dx = px - centre[j, 0]
                if abs(dx) > extent[j, 0]:
                    continue
                cy = centre[j, 1]
                cz = centre[j, 2]
                ey = extent[j, 1]
                ez = extent[j, 2]
                y0 = max(math.ceil((cy - ey - origin[1]) * inv), 0)
                y1 = min(math.floor((cy + ey - origin[1]) * inv), ny - 1)
                z0 = max(math.ceil((cz - ez - origin[2]) * inv), 0)
                z1 = min(math.floor((cz + ez - origin[2]) * inv), nz - 1)
                g00, g01, g02 = g[j, 0, 0], g[j, 0, 1], g[j, 0, 2]
                g11, g12, g22 = g[j, 1, 1], g[j, 1, 2], g[j, 2, 2]
                amp = volume[j] * det_g[j]
                ux = g00 * dx
                vx = g01 * dx
                wx = g02 * dx
                for yb in range(y0, y1 + 1):
                    dy = origin[1] + yb * cs - cy
                    uy = ux + g01 * dy
                    vy = vx + g11 * dy
                    wy = wx + g12 * dy
                    for zb in range(z0, z1 + 1):
                        dz = origin[2] + zb * cs - cz
                        u = uy + g02 * dz
                        v = vy + g12 * dz
                        w = wy + g22 * dz
                        q2 = u * u + v * v + w * w
                        if q2 < 1.0:
                            field[a, yb, zb] += amp * splat_profile(q2)
