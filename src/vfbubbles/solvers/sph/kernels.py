"""Numba kernels of the mixture-model SPH solver, on plain arrays (inputs before outputs).

Notation: fluid particles i, j with the common kernel volume ``V0`` (m^3: the particle volume
divided by the lattice's kernel sum, so that sums are 1 on the initial lattice), boundary
particles b with volumes ``psi_b`` (Akinci et al. 2012; they sample the solid on the fluid's
lattice, so ``psi_b = V0``), kernel ``W`` of support ``h``
(``vfbubbles.core.sph``), ``grad_i W_ij = grad W(x_i - x_j)``. Neighbour lists are CSR arrays
(``offsets``, ``nbr``) from :func:`build_neighbours`, holding every particle within ``h + skin``
(self included); kernels test ``r < h`` themselves.

Number-density formulation (Solenthaler and Pajarola 2008): the relative number density
``n_i = V0 sum_j W_ij + sum_b psi_b W_ib`` (1 at rest) replaces the mass density, so particles of
very different rest densities ``rho0_i`` see the same kernel sums; the density is
``rho_i = rho0_i n_i``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from vfbubbles.core.sph import WENDLAND2, kernel_dw, radius_count, radius_fill


@njit(cache=True, inline="always")
def shape_w(kind, q):
    """Dimensionless kernel shape ``f(q)``, ``W(r, h) = sigma(h) f(r / h)`` (``vfbubbles.core.sph``).

    Written without branches on ``q`` (the cubic as ``2 max(1 - q, 0)^3 - 8 max(1/2 - q, 0)^3``):
    in the pair loops ``q`` is random, and mispredicted branches cost more than the arithmetic.
    """
    t = max(1.0 - q, 0.0)
    if kind == WENDLAND2:
        t2 = t * t
        return t2 * t2 * (1.0 + 4.0 * q)
    u = max(0.5 - q, 0.0)
    return 2.0 * t * t * t - 8.0 * u * u * u


@njit(cache=True, inline="always")
def shape_dw(kind, q):
    """``df/dq``: ``dW/dr = sigma(h) / h * f'(r / h)`` (no branches on ``q``, as ``shape_w``)."""
    t = max(1.0 - q, 0.0)
    if kind == WENDLAND2:
        return -20.0 * q * t * t * t
    u = max(0.5 - q, 0.0)
    return 24.0 * u * u - 6.0 * t * t


@njit(cache=True, inline="always")
def sigma(kind, h):
    """Normalisation ``sigma(h)`` of :func:`shape_w`, 1/m^3."""
    if kind == WENDLAND2:
        return 21.0 / (2.0 * math.pi * h * h * h)
    return 8.0 / (math.pi * h * h * h)


@njit(cache=True, parallel=True)
def build_neighbours(queries, r, origin, cs, dims, cell_start, order, pts):
    """CSR lists of the points (of a sorted ``vfbubbles.core.sph`` grid) within ``r`` of each query.

    Returns:
        ``(offsets, nbr)``: (nq + 1,) int64 and (total,) int64 point indices.
    """
    nq = queries.shape[0]
    counts = np.empty(nq, np.int64)
    radius_count(queries, r, origin, cs, dims, cell_start, order, pts, counts)
    offsets = np.zeros(nq + 1, np.int64)
    for i in range(nq):
        offsets[i + 1] = offsets[i] + counts[i]
    nbr = np.empty(offsets[nq], np.int64)
    radius_fill(queries, r, origin, cs, dims, cell_start, order, pts, offsets, nbr)
    return offsets, nbr


@njit(cache=True, inline="always")
def pair_viscosity(nui, nuj):
    """Viscosity of a pair, the harmonic mean ``2 nu_i nu_j / (nu_i + nu_j)`` (Hu and Adams
    2006), exactly ``nu_i`` where both are equal; 0 where both are 0."""
    if nuj == nui:
        return nui
    s = nui + nuj
    return 2.0 * nui * nuj / s if s > 0.0 else 0.0


@njit(cache=True, parallel=True)
def density_pressure(kind, h, v0, particle_x, offsets, nbr, boundary_x, boffsets, bnbr,
                     boundary_volume, particle_stiffness, gamma, particle_rest_density,
                     particle_n, particle_p, particle_normal, particle_c2,
                     particle_inertia, particle_pn2, particle_inv_n, mixed):  # fmt: skip
    """Number density, Tait pressure, surface normal, inertial density and sound speed.

    ``n_i = V0 sum_j W_ij + sum_b psi_b W_ib`` (Solenthaler and Pajarola 2008, with Akinci
    boundary volumes); Tait equation of state ``p_i = B_i / gamma (n_i^gamma - 1)``, clamped at 0
    (no tension at the free surface); outward normal ``s_i = -V0 sum_j grad_i W_ij`` (fluid only);
    inertial density, the kernel-smoothed mixture rest density
    ``rhobar_i = (V0 sum_j rho0_j W_ij + rho0_i sum_b psi_b W_ib) / n_i`` (the mixture at the
    kernel's resolution: a gas-rich particle among liquid carries the inertia of the liquid it
    displaces, as an added mass); sound speed ``c_i^2 = B_i n_i^(gamma - 1) / rhobar_i``.

    Args:
        particle_stiffness: ``B_i``, (n,) Pa.
        particle_rest_density: ``rho0_i``, (n,) kg/m^3.
        particle_n: Output, (n,) 1.  particle_p: Output, (n,) Pa.
        particle_normal: Output, (n, 3) 1/m.  particle_c2: Output, (n,) m^2/s^2.
    """
    h2 = h * h
    inv_h = 1.0 / h
    sg = sigma(kind, h)
    sgd = sg * inv_h
    for i in prange(particle_x.shape[0]):
        xi0, xi1, xi2 = particle_x[i, 0], particle_x[i, 1], particle_x[i, 2]
        s = sr = g0 = g1 = g2 = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = nbr[k]
            dx, dy, dz = pair_offset(particle_x, xi0, xi1, xi2, j)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < h2:
                r = math.sqrt(r2)
                w = shape_w(kind, r * inv_h)
                s += w
                if not mixed:
                    continue
                sr += w * particle_rest_density[j]
                if r > 0.0:
                    f = shape_dw(kind, r * inv_h) / r
                    g0 += f * dx
                    g1 += f * dy
                    g2 += f * dz
        sb = 0.0
        for k in range(boffsets[i], boffsets[i + 1]):
            b = bnbr[k]
            dx, dy, dz = pair_offset(boundary_x, xi0, xi1, xi2, b)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < h2:
                sb += boundary_volume[b] * shape_w(kind, math.sqrt(r2) * inv_h)
        sb *= sg
        n = v0 * sg * s + sb
        particle_n[i] = n
        rbar = particle_rest_density[i]
        if mixed:
            rbar = (v0 * sg * sr + particle_rest_density[i] * sb) / n
        particle_inertia[i] = rbar
        bi = particle_stiffness[i]
        p = max(bi / gamma * (n**gamma - 1.0), 0.0)
        particle_p[i] = p
        inv_n = 1.0 / n
        particle_inv_n[i] = inv_n
        particle_pn2[i] = p * inv_n * inv_n
        particle_normal[i, 0] = -v0 * sgd * g0
        particle_normal[i, 1] = -v0 * sgd * g1
        particle_normal[i, 2] = -v0 * sgd * g2
        particle_c2[i] = bi * max(n, 1.0) ** (gamma - 1.0) / rbar


@njit(cache=True, inline="always")
def pair_offset(particle_x, xi0, xi1, xi2, j):
    """``x_i - x_j`` as ``(dx, dy, dz)``, m (``xi*`` the components of ``x_i``)."""
    return xi0 - particle_x[j, 0], xi1 - particle_x[j, 1], xi2 - particle_x[j, 2]


@njit(cache=True, inline="always")
def approach_speed(particle_v, vi0, vi1, vi2, j, dx, dy, dz):
    """``(v_i - v_j) . (dx, dy, dz)``, m^2/s (``vi*`` the components of ``v_i``)."""
    vd = (vi0 - particle_v[j, 0]) * dx + (vi1 - particle_v[j, 1]) * dy
    vd += (vi2 - particle_v[j, 2]) * dz
    return vd


@njit(cache=True, parallel=True)
def accelerations(kind, h, v0, particle_nu, gravity, particle_x, particle_v, particle_pn2,
                  particle_inv_n, particle_rest_density, particle_inertia, offsets, nbr,
                  boundary_x, boffsets, bnbr, boundary_volume, particle_a):  # fmt: skip
    """Pressure, viscosity and gravity accelerations, m/s^2.

    Forces on the particle's mass ``V0 rho0_i`` (weight ``V0 rho0_i g``) accelerate its inertial
    mass ``V0 rhobar_i`` (:func:`density_pressure`); for one phase ``rhobar = rho0``.

    Pressure (Solenthaler and Pajarola 2008, Eq. 8, in relative number densities; boundary
    particles as in Akinci et al. 2012, Eq. 10, with the pressure extrapolated into the wall
    hydrostatically, ``p_b = max(p_i + rhobar_i g . (x_b - x_i), 0)``, Adami et al. 2012):
    ``a_i^p = -(1 / rhobar_i) [V0 sum_j (p_i / n_i^2 + p_j / n_j^2) grad_i W_ij
    + sum_b psi_b (p_i + p_b) / n_i^2 grad_i W_ib]``, pairwise antisymmetric in the forces
    ``m_i a_i = V0 rho0_i a_i``, so momentum is conserved between fluid particles.

    Viscosity (Monaghan 2005 / the "standard" viscosity of SPlisHSPlasH, kinematic ``nu``):
    ``a_i^v = 2 (d + 2) sum_j nu_ij (V0 / n_j) (v_ij . x_ij) / (|x_ij|^2 + 0.01 h^2) grad_i W_ij``
    with the pair viscosity :func:`pair_viscosity`, the harmonic mean of the particles' mixture
    viscosities (Hu and Adams 2006: the interface between a viscous and a
    nearly inviscid phase is as slippery as the inviscid one; ``nu_ij = nu`` for one phase).

    Args:
        particle_nu: ``nu_i``, (n,) m^2/s.
    """
    eps = 0.01 * h * h
    h2 = h * h
    inv_h = 1.0 / h
    sgd = sigma(kind, h) * inv_h  # dW/dr = sgd f'(q)
    for i in prange(particle_x.shape[0]):
        xi0, xi1, xi2 = particle_x[i, 0], particle_x[i, 1], particle_x[i, 2]
        vi0, vi1, vi2 = particle_v[i, 0], particle_v[i, 1], particle_v[i, 2]
        pi_ = particle_pn2[i]
        nui = particle_nu[i]
        ap0 = ap1 = ap2 = av0 = av1 = av2 = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = nbr[k]
            dx, dy, dz = pair_offset(particle_x, xi0, xi1, xi2, j)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 >= h2 or r2 == 0.0:
                continue
            r = math.sqrt(r2)
            f = shape_dw(kind, r * inv_h) / r
            pf = (pi_ + particle_pn2[j]) * f
            ap0 += pf * dx
            ap1 += pf * dy
            ap2 += pf * dz
            vd = approach_speed(particle_v, vi0, vi1, vi2, j, dx, dy, dz)
            vf = pair_viscosity(nui, particle_nu[j]) * vd * particle_inv_n[j] / (r2 + eps) * f
            av0 += vf * dx
            av1 += vf * dy
            av2 += vf * dz
        ab0 = ab1 = ab2 = 0.0
        rhobar = particle_inertia[i]
        inv_n2 = particle_inv_n[i] * particle_inv_n[i]
        pi_full = pi_ / inv_n2  # p_i
        for k in range(boffsets[i], boffsets[i + 1]):
            b = bnbr[k]
            dx, dy, dz = pair_offset(boundary_x, xi0, xi1, xi2, b)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 >= h2 or r2 == 0.0:
                continue
            r = math.sqrt(r2)
            # boundary pressure: the fluid's, extrapolated hydrostatically (Adami et al. 2012)
            pb = max(pi_full - rhobar * (gravity[0] * dx + gravity[1] * dy + gravity[2] * dz), 0.0)
            f = boundary_volume[b] * (pi_ + pb * inv_n2) * shape_dw(kind, r * inv_h) / r
            ab0 += f * dx
            ab1 += f * dy
            ab2 += f * dz
        inv_rho = 1.0 / rhobar
        gw = particle_rest_density[i] * inv_rho
        cp = inv_rho * sgd
        cv = 10.0 * v0 * sgd
        particle_a[i, 0] = gw * gravity[0] - cp * (v0 * ap0 + ab0) + cv * av0
        particle_a[i, 1] = gw * gravity[1] - cp * (v0 * ap1 + ab1) + cv * av1
        particle_a[i, 2] = gw * gravity[2] - cp * (v0 * ap2 + ab2) + cv * av2


@njit(cache=True)
def integrate(dt, lo, hi, particle_a, particle_v, particle_x):
    """Symplectic Euler ``v += dt a``, ``x += dt v``; positions clamped into the box ``[lo, hi]``
    (a velocity component pointing out of a face the particle touches is removed)."""
    for i in range(particle_x.shape[0]):
        for c in range(3):
            v = particle_v[i, c] + dt * particle_a[i, c]
            x = particle_x[i, c] + dt * v
            if x < lo[c]:
                x = lo[c]
                v = max(v, 0.0)
            elif x > hi[c]:
                x = hi[c]
                v = min(v, 0.0)
            particle_v[i, c] = v
            particle_x[i, c] = x


@njit(cache=True)
def max_displacement2(particle_x, particle_x_ref):
    """Largest squared distance of a particle from its position at the last list rebuild, m^2."""
    m = 0.0
    for i in range(particle_x.shape[0]):
        d = 0.0
        for c in range(3):
            e = particle_x[i, c] - particle_x_ref[i, c]
            d += e * e
        m = max(m, d)
    return m


# ----------------------------------------------------------------------------------------------
# Mixture model


@njit(cache=True)
def phases_present(particle_alpha):
    """How many phases have a fraction above 0 in some particle (a loop that stops once every
    phase is seen, where NumPy's ``alpha.max(axis=0)`` walks the (n, K) rows slowly)."""
    n, nk = particle_alpha.shape
    seen = np.zeros(nk, dtype=np.bool_)
    count = 0
    for i in range(n):
        for k in range(nk):
            if not seen[k] and particle_alpha[i, k] > 0.0:
                seen[k] = True
                count += 1
        if count == nk:
            break
    return count


@njit(cache=True, parallel=True)
def smoothed_gas_fraction(kind, h, v0, ig, particle_x, particle_alpha, particle_n, offsets, nbr,
                          particle_hold):  # fmt: skip
    """Kernel-smoothed gas fraction ``alphatilde_g,i = (V0 sum_j alpha_g,j W_ij) / n_i`` (self
    included; ``n_i`` the number density with the walls, :func:`density_pressure`, so a wall
    counts as no gas and empty space above a free surface does not dilute): the gas fraction at
    the kernel's resolution, high only inside a gas region about a kernel wide (a resolved
    bubble, foam), low at a lone gas-rich particle among liquid or in a film along a wall.

    Args:
        ig: Index of the gas phase.
        particle_n: Number density relative to the lattice's, (n,) 1.
        particle_hold: Output, (n,) 1.
    """
    h2 = h * h
    inv_h = 1.0 / h
    c = v0 * sigma(kind, h)
    for i in prange(particle_x.shape[0]):
        xi0, xi1, xi2 = particle_x[i, 0], particle_x[i, 1], particle_x[i, 2]
        sa = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = nbr[k]
            dx, dy, dz = pair_offset(particle_x, xi0, xi1, xi2, j)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < h2:
                sa += shape_w(kind, math.sqrt(r2) * inv_h) * particle_alpha[j, ig]
        particle_hold[i] = min(c * sa / particle_n[i], 1.0)


@njit(cache=True)
def mixture_rest_density(particle_alpha, phase_density, particle_rest_density):
    """``rho0_i = sum_k alpha_ki rho_k`` (Ren et al. 2014, Eq. 3), kg/m^3."""
    n, nk = particle_alpha.shape
    for i in range(n):
        s = 0.0
        for k in range(nk):
            s += particle_alpha[i, k] * phase_density[k]
        particle_rest_density[i] = s


@njit(cache=True, parallel=True)
def fraction_gradients(kind, h, v0, particle_x, particle_alpha, particle_n, offsets, nbr,
                       particle_galpha):  # fmt: skip
    """SPH gradient of every phase's volume fraction,
    ``grad alpha_ki = sum_j (V0 / n_j) (alpha_kj - alpha_ki) grad_i W_ij``.

    Args:
        particle_n: Number density relative to the lattice's, (n,) 1.
        offsets, nbr: CSR neighbour lists (self included, skipped).
        particle_galpha: Output, (n, K, 3) 1/m.
    """
    nk = particle_alpha.shape[1]
    for i in prange(particle_x.shape[0]):
        grad = particle_galpha[i]
        grad[:, :] = 0.0
        xi0, xi1, xi2 = particle_x[i, 0], particle_x[i, 1], particle_x[i, 2]
        for kk in range(offsets[i], offsets[i + 1]):
            j = nbr[kk]
            dx, dy, dz = pair_offset(particle_x, xi0, xi1, xi2, j)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 >= h * h or r2 == 0.0:
                continue
            r = math.sqrt(r2)
            f = v0 / particle_n[j] * kernel_dw(kind, r, h) / r
            for k in range(nk):
                da = particle_alpha[j, k] - particle_alpha[i, k]
                grad[k, 0] += da * f * dx
                grad[k, 1] += da * f * dy
                grad[k, 2] += da * f * dz


@njit(cache=True, parallel=True)
def drift_velocities(tau, tau_p, max_speed, gravity, phase_density, particle_alpha,
                     particle_rest_density, particle_p, particle_a, particle_galpha,
                     particle_drift):  # fmt: skip
    """Drift velocity of each phase relative to the particle (volume-averaged) velocity, m/s.

    Ren et al. (2014), Eq. 7, slip and pressure terms (diffusion is a separate flux, see
    :func:`fraction_fluxes`):
    ``u_k = tau (rho_k - sum_k' c_k' rho_k') (g - a_i) - tau_p p_i (grad alpha_k
    - sum_k' c_k' grad alpha_k')``, with mass fractions ``c_k = alpha_k rho_k / rho0_i`` and the
    fraction gradients of :func:`fraction_gradients`; the pressure term only where ``p_i > 0``.
    (With phase pressures ``p_k = alpha_k p``, the ``alpha_k grad p`` part of Ren's pressure
    term is the mixture's pressure gradient ``rho0 (g - a)`` already in the slip term;
    ``p grad alpha_k`` remains.) Each ``|u_k|`` is capped at ``max_speed``; then the volume
    average is removed, ``u'_k = u_k - sum_k' alpha_k' u_k'``, so the phase volume fluxes of a
    particle sum to zero and fractions keep summing to one at fixed particle volume.

    Args:
        particle_a: Acceleration ``Du/Dt`` of the last step, (n, 3) m/s^2.
        particle_galpha: ``grad alpha_k``, (n, K, 3) 1/m; not read when ``tau_p == 0``.
        particle_drift: Output, (n, K, 3) m/s.
    """
    nk = particle_alpha.shape[1]
    for i in prange(particle_alpha.shape[0]):
        rho_m = particle_rest_density[i]
        rho_c = 0.0
        for k in range(nk):
            rho_c += particle_alpha[i, k] * phase_density[k] * phase_density[k]
        rho_c /= rho_m
        ga0 = gravity[0] - particle_a[i, 0]
        ga1 = gravity[1] - particle_a[i, 1]
        ga2 = gravity[2] - particle_a[i, 2]
        grad = particle_galpha[i]
        pp = tau_p * particle_p[i] if tau_p > 0.0 and particle_p[i] > 0.0 else 0.0
        cg0 = cg1 = cg2 = 0.0
        if pp > 0.0:
            for k in range(nk):
                ck = particle_alpha[i, k] * phase_density[k] / rho_m
                cg0 += ck * grad[k, 0]
                cg1 += ck * grad[k, 1]
                cg2 += ck * grad[k, 2]
        m0 = m1 = m2 = 0.0
        for k in range(nk):
            s = tau * (phase_density[k] - rho_c)
            u0 = s * ga0
            u1 = s * ga1
            u2 = s * ga2
            if pp > 0.0:
                u0 -= pp * (grad[k, 0] - cg0)
                u1 -= pp * (grad[k, 1] - cg1)
                u2 -= pp * (grad[k, 2] - cg2)
            sp = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            if sp > max_speed:
                f = max_speed / sp
                u0 *= f
                u1 *= f
                u2 *= f
            particle_drift[i, k, 0] = u0
            particle_drift[i, k, 1] = u1
            particle_drift[i, k, 2] = u2
            a = particle_alpha[i, k]
            m0 += a * u0
            m1 += a * u1
            m2 += a * u2
        for k in range(nk):
            particle_drift[i, k, 0] -= m0
            particle_drift[i, k, 1] -= m1
            particle_drift[i, k, 2] -= m2


@njit(cache=True, inline="always")
def _face(muscl, particle_alpha, particle_galpha, k, i, j, rx, ry, rz):
    """Phase ``k``'s fraction that particle ``i`` gives a pair flux toward ``j`` (``r = x_j -
    x_i``): ``alpha_ki`` (upwind), or with ``muscl`` its linear reconstruction at the pair's
    midpoint, ``alpha_ki + phi(q) d / 2`` with ``d = alpha_kj - alpha_ki``, the upwind-side
    difference ``e = 2 grad alpha_ki . r - d``, ``q = e / d`` and the monotonized-central
    limiter ``phi(q) = max(0, min(2q, (1 + q) / 2, 2))`` (van Leer 1977): second order where
    the fraction is smooth, first order at its extrema, and always between ``alpha_ki`` and
    ``alpha_kj``, so no new extremum."""
    a = particle_alpha[i, k]
    if not muscl:
        return a
    d = particle_alpha[j, k] - a
    g = particle_galpha[i, k]
    e = 2.0 * (g[0] * rx + g[1] * ry + g[2] * rz) - d
    if d * e <= 0.0:
        return a
    q = e / d
    return a + 0.5 * min(2.0 * q, 0.5 * (1.0 + q), 2.0) * d


#: ``DriftParams.hindered_by = "resolved"``: a pair slips fully while the larger of its two
#: kernel-smoothed gas fractions is at most ``RESOLVED_FROM`` (one gas particle among liquid:
#: 0.32) and not at all from ``RESOLVED_AT`` (the rim of a pocket a kernel wide and more), a
#: smoothstep between (:func:`resolved_share`).
RESOLVED_FROM = 0.36
RESOLVED_AT = 0.5


@njit(cache=True, inline="always")
def resolved_share(hold_i, hold_j):
    """The share of a pair's slip left where its gas may be resolved: 1 while ``max(hold_i,
    hold_j) <= RESOLVED_FROM``, 0 from ``RESOLVED_AT``, ``1 - t^2 (3 - 2t)`` between (``t`` the
    position in that interval). Symmetric in i and j, so the pair fluxes stay antisymmetric."""
    m = max(hold_i, hold_j)
    if m <= RESOLVED_FROM:
        return 1.0
    if m >= RESOLVED_AT:
        return 0.0
    t = (m - RESOLVED_FROM) / (RESOLVED_AT - RESOLVED_FROM)
    return 1.0 - t * t * (3.0 - 2.0 * t)


@njit(cache=True, inline="always")
def _pair_fluxes(kind, h, eps, v0, dt, diff, tau, hindrance, muscl, phase_density, gravity,
                 particle_x, particle_alpha, particle_galpha, particle_drift, particle_a,
                 particle_hold, resolved, i, j, out):  # fmt: skip
    """Volume of each phase k moving from particle i to j in ``dt`` (before limiting) into
    ``out`` (K,) m^3; returns False when j is outside the support.

    Three antisymmetric pair terms (so every phase's volume is conserved exactly), each summing
    to zero over the phases (so fractions keep summing to one at fixed particle volume):

    - slip (Ren et al. 2014, Eq. 7, body-force term; Manninen et al. 1996): phase k slips
      relative to phase l with ``w_kl = tau (rho_k - rho_l) (g - a_ij)``, ``a_ij`` the pair's mean
      acceleration; k moves from i to j in exchange for l where ``w_kl`` points from i to j:
      ``2 dt V0^2 sum_l [alpha_ki alpha_lj (w_kl . grad_i W_ij)^+
      - alpha_kj alpha_li (w_kl . grad_j W_ji)^+]`` (first-order upwind, or with ``muscl`` each
      side's fractions reconstructed to the midpoint, :func:`_face`; the factor 2 makes the
      transport speed ``w`` to first order, as half the neighbours lie upwind); ``w_kl`` is
      hindered by the pair's mean ``particle_hold`` (a gas fraction: the particles' own or
      kernel-smoothed, :func:`smoothed_gas_fraction`), ``(1 - holdbar_ij)^hindrance``
      (Richardson and Zaki 1954: a swarm slips slower than one bubble; where the gas is
      resolved, a gas-rich region rises by its own buoyancy instead of handing its gas to the
      liquid above it); with ``resolved`` also by :func:`resolved_share` of the two
      ``particle_hold`` (no slip at all where the gas is resolved: a pocket keeps its gas);
    - pressure drift: ``dt V0^2 (alpha_ki u_ki + alpha_kj u_kj) . grad_i W_ij`` with the drift
      velocities ``u`` of :func:`drift_velocities` (the SPH divergence of ``alpha_k u_k``,
      Ren et al. 2014, Eq. 9, in conservative pair form);
    - diffusion (Brookshaw Laplacian): ``dt D V0^2 2 (alpha_ki - alpha_kj) |W'(r)| r /
      (r^2 + 0.01 h^2)``.
    """
    dx = particle_x[i, 0] - particle_x[j, 0]
    dy = particle_x[i, 1] - particle_x[j, 1]
    dz = particle_x[i, 2] - particle_x[j, 2]
    r2 = dx * dx + dy * dy + dz * dz
    if r2 >= h * h or r2 == 0.0:
        return False
    r = math.sqrt(r2)
    dw = kernel_dw(kind, r, h)
    f = dw / r
    cd = dt * v0 * v0
    cdiff = diff * 2.0 * (-dw) * r / (r2 + eps)
    # (g - a_ij) . grad_i W_ij
    g0 = gravity[0] - 0.5 * (particle_a[i, 0] + particle_a[j, 0])
    g1 = gravity[1] - 0.5 * (particle_a[i, 1] + particle_a[j, 1])
    g2 = gravity[2] - 0.5 * (particle_a[i, 2] + particle_a[j, 2])
    sg = (g0 * dx + g1 * dy + g2 * dz) * f
    if hindrance > 0.0:  # symmetric in i and j, so the pair fluxes stay antisymmetric
        sg *= (1.0 - 0.5 * (particle_hold[i] + particle_hold[j])) ** hindrance
    if resolved:
        sg *= resolved_share(particle_hold[i], particle_hold[j])
    nk = particle_alpha.shape[1]
    for k in range(nk):
        ai = particle_alpha[i, k]
        aj = particle_alpha[j, k]
        j0 = ai * particle_drift[i, k, 0] + aj * particle_drift[j, k, 0]
        j1 = ai * particle_drift[i, k, 1] + aj * particle_drift[j, k, 1]
        j2 = ai * particle_drift[i, k, 2] + aj * particle_drift[j, k, 2]
        slip = 0.0
        if tau > 0.0:
            for m in range(nk):
                if m == k:
                    continue
                w = tau * (phase_density[k] - phase_density[m]) * sg
                if w > 0.0:  # k from i to j, m back
                    slip += (_face(muscl, particle_alpha, particle_galpha, k, i, j, -dx, -dy, -dz)
                             * _face(muscl, particle_alpha, particle_galpha, m, j, i, dx, dy, dz)
                             * w)  # fmt: skip
                else:
                    slip += (_face(muscl, particle_alpha, particle_galpha, k, j, i, dx, dy, dz)
                             * _face(muscl, particle_alpha, particle_galpha, m, i, j, -dx, -dy, -dz)
                             * w)  # fmt: skip
        out[k] = cd * ((j0 * dx + j1 * dy + j2 * dz) * f + cdiff * (ai - aj) + 2.0 * slip)
    return True


class FluxInputs(NamedTuple):
    """The inputs of the fraction fluxes (:func:`_pair_fluxes`) that both passes of a fraction
    step share (:func:`fraction_outflow`, then :func:`fraction_update`).

    Attributes:
        kind: Kernel code.  h: Support, m.  v0: Kernel volume ``V0``, m^3.  dt: The step, s.
        diff: Diffusivity ``D``, m^2/s.  tau: Slip coefficient, s.
        hindrance: Richardson-Zaki exponent of the slip hindering, 1.
        muscl: Reconstruct the slip's fractions to the pair midpoints (:func:`_face`).
        phase_density: (K,) kg/m^3.  gravity: (3,) m/s^2.
        particle_x: (n, 3) m.  particle_alpha: (n, K) 1.  particle_galpha: (n, K, 3) 1/m.
        particle_drift: Drift velocities, (n, K, 3) m/s.  particle_a: Slip acceleration,
            (n, 3) m/s^2.  particle_hold: Hindering gas fraction, (n,) 1.
        offsets, nbr: CSR neighbour lists, int64.
        resolved: No slip where the gas is resolved (:func:`resolved_share`).
    """

    kind: int
    h: float
    v0: float
    dt: float
    diff: float
    tau: float
    hindrance: float
    muscl: bool
    phase_density: np.ndarray
    gravity: np.ndarray
    particle_x: np.ndarray
    particle_alpha: np.ndarray
    particle_galpha: np.ndarray
    particle_drift: np.ndarray
    particle_a: np.ndarray
    particle_hold: np.ndarray
    offsets: np.ndarray
    nbr: np.ndarray
    resolved: bool = False


@njit(cache=True, inline="always")
def _summed_fluxes(limited, f, particle_limit, i, fl, out):
    """Particle ``i``'s pair fluxes (:func:`_pair_fluxes` of the :class:`FluxInputs` ``f``;
    ``fl`` (K,) scratch) summed over its neighbours into ``out`` (K,) m^3: with ``limited``,
    the limited fluxes ``min(lambda_i, lambda_j) F_ij,k`` (``particle_limit``); else the raw
    outgoing ones."""
    nk = out.shape[0]
    eps = 0.01 * f.h * f.h
    for k in range(nk):
        out[k] = 0.0
    for kk in range(f.offsets[i], f.offsets[i + 1]):
        j = f.nbr[kk]
        if j == i:
            continue
        if _pair_fluxes(f.kind, f.h, eps, f.v0, f.dt, f.diff, f.tau, f.hindrance, f.muscl,
                        f.phase_density, f.gravity, f.particle_x, f.particle_alpha,
                        f.particle_galpha, f.particle_drift, f.particle_a, f.particle_hold,
                        f.resolved, i, j, fl):  # fmt: skip
            if limited:
                lam = min(particle_limit[i], particle_limit[j])
                for k in range(nk):
                    out[k] += lam * fl[k]
            else:
                for k in range(nk):
                    if fl[k] > 0.0:
                        out[k] += fl[k]


@njit(cache=True, parallel=True)
def fraction_outflow(f, particle_flux, particle_sum, particle_limit):
    """Flux limiter: ``lambda_i = min(1, min_k V0 alpha_ki / O_ik)`` with ``O_ik`` the summed
    outgoing raw fluxes of phase k; scaling a pair's fluxes by ``min(lambda_i, lambda_j)`` keeps
    every fraction >= 0 (and the phase fluxes of a pair summing to zero).

    Args:
        f: The :class:`FluxInputs`.
        particle_flux, particle_sum: Scratch, (n, K) m^3.
        particle_limit: Output ``lambda_i``, (n,) 1.
    """
    v0, particle_alpha = f.v0, f.particle_alpha
    nk = particle_alpha.shape[1]
    for i in prange(particle_alpha.shape[0]):
        out = particle_sum[i]
        _summed_fluxes(False, f, particle_limit, i, particle_flux[i], out)
        lam = 1.0
        for k in range(nk):
            if out[k] > 0.0:
                lam = min(lam, v0 * particle_alpha[i, k] / out[k])
        particle_limit[i] = lam


@njit(cache=True, parallel=True)
def fraction_update(f, particle_limit, particle_flux, particle_sum, particle_alpha_new):
    """``alpha_ki' = alpha_ki - (1 / V0) sum_j min(lambda_i, lambda_j) F_ij,k`` (limited pair
    fluxes of :func:`_pair_fluxes`, of the :class:`FluxInputs` ``f``, with the limiter
    ``particle_limit`` of :func:`fraction_outflow`); round-off below 0 is clipped and rows
    renormalised into ``particle_alpha_new`` (n, K)."""
    v0, particle_alpha = f.v0, f.particle_alpha
    nk = particle_alpha.shape[1]
    for i in prange(particle_alpha.shape[0]):
        d = particle_sum[i]
        _summed_fluxes(True, f, particle_limit, i, particle_flux[i], d)
        tot = 0.0
        for k in range(nk):
            a = max(particle_alpha[i, k] - d[k] / v0, 0.0)
            particle_alpha_new[i, k] = a
            tot += a
        for k in range(nk):
            particle_alpha_new[i, k] /= tot


@njit(cache=True, parallel=True)
def react(dt, ia, ib, ig, ip, rate, gas_share, particle_alpha, particle_gas_made):
    """``a + b -> gas (+ product)``: ``r = min(rate alpha_a alpha_b dt, alpha_a, alpha_b)`` of
    each of a and b is consumed; ``2 r gas_share`` becomes gas, the rest product (``ip`` = -1: no
    product, ``gas_share`` = 1). ``particle_gas_made[i]``: gas fraction made, (n,) 1."""
    for i in prange(particle_alpha.shape[0]):
        a = particle_alpha[i, ia]
        b = particle_alpha[i, ib]
        r = min(rate * a * b * dt, a, b)
        if r <= 0.0:
            particle_gas_made[i] = 0.0
            continue
        particle_alpha[i, ia] = a - r
        particle_alpha[i, ib] = b - r
        g = 2.0 * r * gas_share
        particle_alpha[i, ig] += g
        if ip >= 0:
            particle_alpha[i, ip] += 2.0 * r - g
        particle_gas_made[i] = g


#: A fluid neighbour within the support inside the upward cone of this half-angle (cosine)
#: covers a particle: it is not at the free surface.
SURFACE_CONE_COS = math.cos(math.radians(45.0))


@njit(cache=True)
def escape(ig, up, alpha_min, surface_n, h, particle_x, particle_alpha, particle_n,
           particle_normal, offsets, nbr, particle_escaped):  # fmt: skip
    """Mark free-surface particles whose gas escapes; swap their liquid into gassy neighbours.

    A particle i escapes when it is at the free surface and ``alpha_gi >= alpha_min``. At the
    free surface: ``n_i < surface_n``, its outward normal points up (``s_i . up > 0``) and no
    fluid particle j within ``h`` lies above it, ``x_ji . up > SURFACE_CONE_COS |x_ji|``
    (without that last test the bottom of a gas pocket, thin and with liquid below, passes as a
    surface: in the soap scene half the injected gas left at the nozzle). Its liquid volume
    ``V0 (1 - alpha_gi)`` is first exchanged with gas of its neighbours (in neighbour order, each
    giving at most its gas), phase by phase in the proportions of i's liquid, so liquid volumes
    are unchanged; the particle then holds only gas and is removed. Without enough gas around it
    stays. Serial: neighbours are changed.

    Args:
        h: Kernel support radius, m.
        particle_x: Positions, (n, 3) m.

    Returns:
        Number of escaping particles (marked 1 in ``particle_escaped``, (n,) uint8).
    """
    nk = particle_alpha.shape[1]
    count = 0
    for i in range(particle_alpha.shape[0]):
        particle_escaped[i] = 0
    for i in range(particle_alpha.shape[0]):
        ag = particle_alpha[i, ig]
        if ag < alpha_min or particle_n[i] >= surface_n:
            continue
        nrm = particle_normal[i, 0] * up[0] + particle_normal[i, 1] * up[1]
        nrm += particle_normal[i, 2] * up[2]
        if nrm <= 0.0:
            continue
        covered = False
        for kk in range(offsets[i], offsets[i + 1]):
            j = nbr[kk]
            if j == i:
                continue
            d0 = particle_x[j, 0] - particle_x[i, 0]
            d1 = particle_x[j, 1] - particle_x[i, 1]
            d2 = particle_x[j, 2] - particle_x[i, 2]
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            if r2 >= h * h:
                continue
            rise = d0 * up[0] + d1 * up[1] + d2 * up[2]
            if rise > 0.0 and rise * rise > SURFACE_CONE_COS * SURFACE_CONE_COS * r2:
                covered = True
                break
        if covered:
            continue
        need = 1.0 - ag
        avail = 0.0
        for kk in range(offsets[i], offsets[i + 1]):
            j = nbr[kk]
            if j != i and particle_escaped[j] == 0:
                avail += particle_alpha[j, ig]
        if avail < need:
            continue
        rest = need
        for kk in range(offsets[i], offsets[i + 1]):
            if rest <= 0.0:
                break
            j = nbr[kk]
            if j == i or particle_escaped[j] != 0:
                continue
            s = min(particle_alpha[j, ig], rest)
            if s <= 0.0:
                continue
            for k in range(nk):
                if k != ig:
                    particle_alpha[j, k] += s * particle_alpha[i, k] / need
            particle_alpha[j, ig] -= s
            rest -= s
        for k in range(nk):
            particle_alpha[i, k] = 0.0
        particle_alpha[i, ig] = 1.0
        particle_escaped[i] = 1
        count += 1
    return count
