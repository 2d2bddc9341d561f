"""Numba kernels of the grid solver, on plain arrays (inputs before outputs, no I/O).

Staggered (MAC) layout on a grid of ``(nx, ny, nz)`` cells with edge lengths ``h`` (3,) m:
cell arrays are ``(nx, ny, nz)``; the normal velocity of the faces of axis 0 is ``(nx+1, ny, nz)``,
of axis 1 ``(nx, ny+1, nz)``, of axis 2 ``(nx, ny, nz+1)``. Face ``m`` of axis ``a`` lies between
cells ``m-1`` and ``m`` along ``a`` (its "lo" and "hi" cells); faces ``0`` and ``n_a`` are on the
domain boundary. Positions are relative to the domain origin. Every face has a kind:

- ``FACE_FLUID``: its normal velocity is an unknown of the momentum equation and the projection;
- ``FACE_FIXED``: its normal velocity is prescribed (walls and solid faces: 0; inlets);
- ``FACE_OPEN``: a boundary face held at a given (hydrostatic) pressure (outlets).

Loops run in a fixed order and sums never depend on threads: results are deterministic.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FACE_FLUID = 0
FACE_FIXED = 1
FACE_OPEN = 2


@njit(cache=True)
def _face_cells(i, j, k, axis):
    """Where face ``(i, j, k)`` of ``axis`` lies: its index along the axis (0 and n are the
    boundary faces) and the cell on its low side ``(il, jl, kl)`` (the cell ``(i, j, k)`` is on
    its high side)."""
    if axis == 0:
        return i, i - 1, j, k
    if axis == 1:
        return j, i, j - 1, k
    return k, i, j, k - 1


@njit(cache=True)
def face_average(cell_q, axis, face_q):
    """Arithmetic mean of the two cells beside each face; a boundary face takes its one cell.

    Args:
        cell_q: Cell values, (nx, ny, nz) float64.
        axis: Face axis, 0..2.
        face_q: Output, the face array of ``axis``, float64.
    """
    n = cell_q.shape[axis]
    s0, s1, s2 = face_q.shape
    for i in range(s0):
        for j in range(s1):
            for k in range(s2):
                m, il, jl, kl = _face_cells(i, j, k, axis)
                if m == 0:
                    face_q[i, j, k] = cell_q[i, j, k]
                elif m == n:
                    face_q[i, j, k] = cell_q[il, jl, kl]
                else:
                    face_q[i, j, k] = 0.5 * (cell_q[i, j, k] + cell_q[il, jl, kl])


@njit(cache=True)
def godunov_gas_flux(a_lo, a_hi, j, s):
    """Godunov flux of the gas, ``F(a) = a j + a (1 - a) s``, between two states (m/s).

    The exact flux of the Riemann problem with ``a_lo`` below (on the -axis side of) the face and
    ``a_hi`` above it: the minimum of F over ``[a_lo, a_hi]`` when ``a_lo <= a_hi``, else the
    maximum over ``[a_hi, a_lo]``. F is a parabola (concave for s > 0), so the extremum is at an
    end or at ``a* = (j + s) / (2 s)``. With s = 0 this is the upwind flux ``j a_upwind``. At a
    free surface (bubbly liquid below gas, ``a_hi = 1``) the flux is the smaller of the
    liquid's gas flux and j: the gas leaves the liquid and the liquid stays, which a split of
    upwind mixture flux plus drift flux does not give (it pushes liquid into the gas).
    """
    f_lo = a_lo * (j + s) - s * a_lo * a_lo
    f_hi = a_hi * (j + s) - s * a_hi * a_hi
    if a_lo <= a_hi:
        f = f_lo if f_lo < f_hi else f_hi
        if s < 0.0:
            a_star = (j + s) / (2.0 * s)
            if a_lo < a_star < a_hi:
                f_star = a_star * (j + s) - s * a_star * a_star
                if f_star < f:
                    f = f_star
    else:
        f = f_lo if f_lo > f_hi else f_hi
        if s > 0.0:
            a_star = (j + s) / (2.0 * s)
            if a_hi < a_star < a_lo:
                f_star = a_star * (j + s) - s * a_star * a_star
                if f_star > f:
                    f = f_star
    return f


@njit(cache=True)
def _gas_flux_axis(alpha, face_j, face_slip, face_kind, face_gas, face_back, axis, h, dt, net):
    """Add the gas volume fluxes of one axis's faces to ``net``; return (volume in, volume out).

    Flux along +axis through a face, per m^2 and s: the Godunov flux of ``F(a) = a j + a (1 - a) s``
    with the face's j and s (``godunov_gas_flux``); a fixed face carries its prescribed gas flux.
    At an open face the outside cell has the backflow gas fraction (or the inside one's when it
    is negative).
    """
    n = alpha.shape[axis]
    area = h[0] * h[1] * h[2] / h[axis]
    inv_h = 1.0 / h[axis]
    vin = 0.0
    vout = 0.0
    s0, s1, s2 = face_j.shape
    for i in range(s0):
        for j in range(s1):
            for k in range(s2):
                m, il, jl, kl = _face_cells(i, j, k, axis)
                kind = face_kind[i, j, k]
                if kind == FACE_FIXED:
                    flux = face_gas[i, j, k]
                else:
                    if m == 0:
                        a_hi = alpha[i, j, k]
                        b = face_back[i, j, k]
                        a_lo = a_hi if b < 0.0 else b
                    elif m == n:
                        a_lo = alpha[il, jl, kl]
                        b = face_back[i, j, k]
                        a_hi = a_lo if b < 0.0 else b
                    else:
                        a_lo = alpha[il, jl, kl]
                        a_hi = alpha[i, j, k]
                    flux = godunov_gas_flux(a_lo, a_hi, face_j[i, j, k], face_slip[i, j, k])
                if flux == 0.0:
                    continue
                if m > 0:
                    net[il, jl, kl] -= flux * inv_h
                if m < n:
                    net[i, j, k] += flux * inv_h
                vol = flux * area * dt
                if m == 0:
                    if vol > 0.0:
                        vin += vol
                    else:
                        vout -= vol
                elif m == n:
                    if vol > 0.0:
                        vout += vol
                    else:
                        vin -= vol
    return vin, vout


@njit(cache=True)
def transport_gas(
    cell_alpha,
    face_j0,
    face_j1,
    face_j2,
    face_slip0,
    face_slip1,
    face_slip2,
    face_kind0,
    face_kind1,
    face_kind2,
    face_gas0,
    face_gas1,
    face_gas2,
    face_back0,
    face_back1,
    face_back2,
    cell_solid,
    h,
    dt,
    cell_alpha_out,
):
    """One conservative finite-volume step of the gas fraction.

    ``a_new = a + dt * sum_faces(flux in - flux out) / h_axis``: the sum of gas volume over the
    cells changes by exactly the boundary fluxes (up to rounding). Values that rounding or an
    inexact projection push outside [0, 1] are clipped and the clipped volume is returned.

    Args:
        cell_alpha: Gas volume fraction, (nx, ny, nz) float64.
        face_j0, face_j1, face_j2: Mixture volumetric velocity normal to the faces, m/s.
        face_slip0, face_slip1, face_slip2: Gas-liquid slip velocity normal to the faces, m/s.
        face_kind0, face_kind1, face_kind2: Face kinds, int8.
        face_gas0, face_gas1, face_gas2: Prescribed gas flux of fixed faces along +axis, m/s.
        face_back0, face_back1, face_back2: Backflow gas fraction of open faces (< 0: zero
            gradient).
        cell_solid: Solid flag, (nx, ny, nz) bool.
        h: Cell edge lengths, (3,) float64, m.
        dt: Time step, s.
        cell_alpha_out: Output gas fraction, (nx, ny, nz) float64.

    Returns:
        (gas volume in, gas volume out, clipped volume), m^3 (clipped: added minus removed).
    """
    net = np.zeros(cell_alpha.shape)
    vin0, vout0 = _gas_flux_axis(
        cell_alpha, face_j0, face_slip0, face_kind0, face_gas0, face_back0, 0, h, dt, net
    )
    vin1, vout1 = _gas_flux_axis(
        cell_alpha, face_j1, face_slip1, face_kind1, face_gas1, face_back1, 1, h, dt, net
    )
    vin2, vout2 = _gas_flux_axis(
        cell_alpha, face_j2, face_slip2, face_kind2, face_gas2, face_back2, 2, h, dt, net
    )
    vol = h[0] * h[1] * h[2]
    clipped = 0.0
    nx, ny, nz = cell_alpha.shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if cell_solid[i, j, k]:
                    cell_alpha_out[i, j, k] = 0.0
                    continue
                a = cell_alpha[i, j, k] + dt * net[i, j, k]
                if a < 0.0:
                    clipped -= a * vol
                    a = 0.0
                elif a > 1.0:
                    clipped -= (a - 1.0) * vol
                    a = 1.0
                cell_alpha_out[i, j, k] = a
    return vin0 + vin1 + vin2, vout0 + vout1 + vout2, clipped


@njit(cache=True)
def _sample(arr, axis, x0, x1, x2, h):
    """Trilinear value of a face array of ``axis`` at a point (m), clamped to its samples."""
    ix = 0
    iy = 0
    iz = 0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for d in range(3):
        x = x0 if d == 0 else (x1 if d == 1 else x2)
        s = x / h[d] if d == axis else x / h[d] - 0.5
        n = arr.shape[d]
        if n == 1:
            i0 = 0
            t = 0.0
        else:
            if s < 0.0:
                s = 0.0
            elif s > n - 1:
                s = n - 1.0
            i0 = int(s)  # s >= 0 here: truncation is the floor
            if i0 > n - 2:
                i0 = n - 2
            t = s - i0
        if d == 0:
            ix, tx = i0, t
        elif d == 1:
            iy, ty = i0, t
        else:
            iz, tz = i0, t
    jx = ix + 1 if arr.shape[0] > 1 else ix
    jy = iy + 1 if arr.shape[1] > 1 else iy
    jz = iz + 1 if arr.shape[2] > 1 else iz
    c00 = arr[ix, iy, iz] * (1.0 - tx) + arr[jx, iy, iz] * tx
    c10 = arr[ix, jy, iz] * (1.0 - tx) + arr[jx, jy, iz] * tx
    c01 = arr[ix, iy, jz] * (1.0 - tx) + arr[jx, iy, jz] * tx
    c11 = arr[ix, jy, jz] * (1.0 - tx) + arr[jx, jy, jz] * tx
    c0 = c00 * (1.0 - ty) + c10 * ty
    c1 = c01 * (1.0 - ty) + c11 * ty
    return c0 * (1.0 - tz) + c1 * tz


@njit(cache=True)
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True)
def advect_faces(face_j0, face_j1, face_j2, face_kind, axis, h, dt, face_out):
    """Semi-Lagrangian (RK2 back-trace, trilinear) self-advection of one axis's velocities.

    Fixed faces keep their prescribed value. Back-traced points are clamped to the domain.

    Args:
        face_j0, face_j1, face_j2: Mixture velocity normal to the faces of each axis, m/s.
        face_kind: Kinds of the faces of ``axis``, int8.
        axis: The face axis being advected.
        h: Cell edge lengths, (3,) m.
        dt: Time step, s.
        face_out: Output, the advected velocities of ``axis``, m/s.
    """
    nx, ny, nz = face_j0.shape[0] - 1, face_j1.shape[1] - 1, face_j2.shape[2] - 1
    lx, ly, lz = nx * h[0], ny * h[1], nz * h[2]
    src = face_j0 if axis == 0 else (face_j1 if axis == 1 else face_j2)
    s0, s1, s2 = face_out.shape
    for i in range(s0):
        for j in range(s1):
            for k in range(s2):
                if face_kind[i, j, k] == FACE_FIXED:
                    face_out[i, j, k] = src[i, j, k]
                    continue
                x = (i + (0.0 if axis == 0 else 0.5)) * h[0]
                y = (j + (0.0 if axis == 1 else 0.5)) * h[1]
                z = (k + (0.0 if axis == 2 else 0.5)) * h[2]
                u = _sample(face_j0, 0, x, y, z, h)
                v = _sample(face_j1, 1, x, y, z, h)
                w = _sample(face_j2, 2, x, y, z, h)
                xm = _clamp(x - 0.5 * dt * u, 0.0, lx)
                ym = _clamp(y - 0.5 * dt * v, 0.0, ly)
                zm = _clamp(z - 0.5 * dt * w, 0.0, lz)
                u = _sample(face_j0, 0, xm, ym, zm, h)
                v = _sample(face_j1, 1, xm, ym, zm, h)
                w = _sample(face_j2, 2, xm, ym, zm, h)
                xb = _clamp(x - dt * u, 0.0, lx)
                yb = _clamp(y - dt * v, 0.0, ly)
                zb = _clamp(z - dt * w, 0.0, lz)
                face_out[i, j, k] = _sample(src, axis, xb, yb, zb, h)


@njit(cache=True)
def face_forces(face_u, face_kind, face_rho, face_mu, g_axis, h, dt, face_out):
    """Gravity and explicit viscous diffusion ``nu lap(u)`` on the non-fixed faces of one axis.

    ``nu = mu / rho`` of the face; the Laplacian uses the same-axis neighbours, a missing one
    (domain edge) counting as equal (free slip).

    Args:
        face_u: Normal velocity of the faces of one axis, m/s.
        face_kind: Their kinds, int8.
        face_rho: Mixture density at the faces, kg/m^3.
        face_mu: Mixture dynamic viscosity at the faces, Pa s.
        g_axis: Gravity component along the axis, m/s^2.
        h: Cell edge lengths, (3,) m.
        dt: Time step, s.
        face_out: Output velocities, m/s.
    """
    s0, s1, s2 = face_u.shape
    inv2 = (1.0 / (h[0] * h[0]), 1.0 / (h[1] * h[1]), 1.0 / (h[2] * h[2]))
    for i in range(s0):
        for j in range(s1):
            for k in range(s2):
                u = face_u[i, j, k]
                if face_kind[i, j, k] == FACE_FIXED:
                    face_out[i, j, k] = u
                    continue
                lap = 0.0
                if i > 0:
                    lap += (face_u[i - 1, j, k] - u) * inv2[0]
                if i < s0 - 1:
                    lap += (face_u[i + 1, j, k] - u) * inv2[0]
                if j > 0:
                    lap += (face_u[i, j - 1, k] - u) * inv2[1]
                if j < s1 - 1:
                    lap += (face_u[i, j + 1, k] - u) * inv2[1]
                if k > 0:
                    lap += (face_u[i, j, k - 1] - u) * inv2[2]
                if k < s2 - 1:
                    lap += (face_u[i, j, k + 1] - u) * inv2[2]
                nu = face_mu[i, j, k] / face_rho[i, j, k]
                face_out[i, j, k] = u + dt * (g_axis + nu * lap)


@njit(cache=True)
def divergence(face_j0, face_j1, face_j2, cell_solid, h, cell_div):
    """Discrete divergence ``sum_axes (u_hi - u_lo) / h_axis`` per cell (0 in solids), 1/s."""
    nx, ny, nz = cell_div.shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                div = 0.0
                if not cell_solid[i, j, k]:
                    div = (
                        (face_j0[i + 1, j, k] - face_j0[i, j, k]) / h[0]
                        + (face_j1[i, j + 1, k] - face_j1[i, j, k]) / h[1]
                        + (face_j2[i, j, k + 1] - face_j2[i, j, k]) / h[2]
                    )
                cell_div[i, j, k] = div


@njit(cache=True)
def pressure_correct(face_u, face_kind, face_rho, face_pghost, cell_p, axis, h, dt, face_grad):
    """Subtract ``dt / rho grad p`` on one axis's non-fixed faces and store the gradient.

    ``face_grad = dp/dx`` (N/m^3, 0 on fixed faces): with gravity it gives the net force on a
    unit volume of either phase that the drag balances. Open faces use their ghost pressure.

    Args:
        face_u: Normal velocity of the faces of ``axis``, m/s (updated in place).
        face_kind: Their kinds, int8.
        face_rho: Mixture density at the faces, kg/m^3.
        face_pghost: Pressure outside each open face (ghost cell), Pa.
        cell_p: Pressure per cell, Pa.
        axis: Face axis.
        h: Cell edge lengths, (3,) m.
        dt: Time step, s.
        face_grad: Output, Pa/m.
    """
    n = cell_p.shape[axis]
    s0, s1, s2 = face_u.shape
    for i in range(s0):
        for j in range(s1):
            for k in range(s2):
                kind = face_kind[i, j, k]
                if kind == FACE_FIXED:
                    face_grad[i, j, k] = 0.0
                    continue
                m, il, jl, kl = _face_cells(i, j, k, axis)
                if m == 0:
                    dp = cell_p[i, j, k] - face_pghost[i, j, k]
                elif m == n:
                    dp = face_pghost[i, j, k] - cell_p[il, jl, kl]
                else:
                    dp = cell_p[i, j, k] - cell_p[il, jl, kl]
                grad = dp / h[axis]
                face_u[i, j, k] -= dt * grad / face_rho[i, j, k]
                face_grad[i, j, k] = grad


@njit(cache=True)
def slip_schiller_naumann(
    face_force_gas,
    face_force_liq,
    face_alpha,
    face_kind,
    bubble,
    droplet,
    bubbly_below,
    droplets_above,
    face_slip_bubble,
    face_slip_droplet,
    face_slip,
):
    """Gas-liquid slip ``s = u_g - u_l`` where drag balances the driving force (Schiller-Naumann).

    Bubbles in liquid: ``(3/4) Cd(Re) rho_l |s| s / d_b = f_gas`` (Re with the liquid's density
    and viscosity); droplets in gas: ``(3/4) Cd(Re) rho_g |s| (-s) / d_d = f_liq`` (Re with the
    gas's). ``Cd = 24/Re (1 + 0.15 Re^0.687)`` for Re <= 1000, 0.44 above. The slip is the bubble
    one for face gas fraction <= ``bubbly_below``, the droplet one >= ``droplets_above``, blended
    linearly between. Each speed is found by Newton's method from the face's previous value
    (``drag_balance_speed_from``); a regime with weight 0 is not computed (its slip is 0).

    Args:
        face_force_gas: ``-dp/dx + rho_g g`` per axis component, N/m^3.
        face_force_liq: ``-dp/dx + rho_l g``, N/m^3.
        face_alpha: Gas fraction at the faces (mean of the two cells).
        face_kind: Face kinds, int8 (fixed faces get 0).
        bubble: (diameter m, continuous density kg/m^3, continuous viscosity Pa s) of bubbles.
        droplet: The same for droplets (continuous phase: the gas).
        bubbly_below: Gas fraction of pure bubble drag.
        droplets_above: Gas fraction of pure droplet drag.
        face_slip_bubble: In: previous bubble slip; out: the bubble slip, m/s.
        face_slip_droplet: In: previous droplet slip; out: the droplet slip, m/s.
        face_slip: Output, the blended slip along +axis, m/s.
    """
    s0, s1, s2 = face_force_gas.shape
    for i in range(s0):
        for j in range(s1):
            for k in range(s2):
                if face_kind[i, j, k] == FACE_FIXED:
                    face_slip_bubble[i, j, k] = 0.0
                    face_slip_droplet[i, j, k] = 0.0
                    face_slip[i, j, k] = 0.0
                    continue
                a = face_alpha[i, j, k]
                w = (droplets_above - a) / (droplets_above - bubbly_below)
                w = 1.0 if w > 1.0 else (0.0 if w < 0.0 else w)
                sb = 0.0
                sd = 0.0
                if w > 0.0:
                    f = face_force_gas[i, j, k]
                    sb = drag_balance_speed_from(
                        abs(f), abs(face_slip_bubble[i, j, k]), bubble[0], bubble[1], bubble[2]
                    )
                    sb = sb if f > 0.0 else -sb
                if w < 1.0:
                    f = face_force_liq[i, j, k]
                    sd = drag_balance_speed_from(
                        abs(f), abs(face_slip_droplet[i, j, k]), droplet[0], droplet[1], droplet[2]
                    )
                    sd = -sd if f > 0.0 else sd  # the liquid moves along f: s = u_g - u_l
                face_slip_bubble[i, j, k] = sb
                face_slip_droplet[i, j, k] = sd
                face_slip[i, j, k] = w * sb + (1.0 - w) * sd


@njit(cache=True)
def drag_per_volume(speed, diameter, rho_liquid, mu_liquid):
    """Schiller-Naumann drag per unit gas volume at a slip speed, N/m^3."""
    if speed <= 0.0:
        return 0.0
    cd = 0.44
    if mu_liquid > 0.0:
        re = rho_liquid * speed * diameter / mu_liquid
        if re <= 1000.0:
            cd = 24.0 / re * (1.0 + 0.15 * re**0.687)
    return 0.75 * cd * rho_liquid * speed * speed / diameter


@njit(cache=True)
def drag_balance_speed(force, diameter, rho_liquid, mu_liquid):
    """The slip speed (m/s) whose drag per unit gas volume equals ``force`` (N/m^3, >= 0)."""
    return drag_balance_speed_from(force, 0.0, diameter, rho_liquid, mu_liquid)


@njit(cache=True)
def drag_balance_speed_from(force, start, diameter, rho_liquid, mu_liquid):
    """``drag_balance_speed`` by Newton's method on the speed from ``start`` (m/s; <= 0: none).

    The drag ``D(s)`` is increasing and convex (its log-log slope is between 1, Stokes, and 2,
    Newton regime), so Newton's iterates never leave s > 0 and, after the first, decrease to the
    root; without a start value the Newton-regime speed starts it. Stops at a relative change of
    1e-13 or after 30 iterations (the 0.1% step of Cd at Re = 1000 is met by the last iterate).
    """
    if force <= 0.0:
        return 0.0
    s = start
    if s <= 0.0:
        s = math.sqrt(force * diameter / (0.75 * 0.44 * rho_liquid))
    for _ in range(30):
        slope = 2.0
        cd = 0.44
        if mu_liquid > 0.0:
            re = rho_liquid * s * diameter / mu_liquid
            if re <= 1000.0:
                q = 0.15 * re**0.687
                cd = 24.0 / re * (1.0 + q)
                slope = 1.0 + 0.687 * q / (1.0 + q)
        d = 0.75 * cd * rho_liquid * s * s / diameter
        step = (d - force) * s / (d * slope)
        s_new = s - step
        if s_new <= 0.0:
            s_new = 0.5 * s
        if abs(s_new - s) <= 1e-13 * s_new:
            return s_new
        s = s_new
    return s


@njit(cache=True)
def _column_cell(m, a, b, axis):
    """The cell ``(i, j, k)`` at ``m`` along ``axis`` and ``a``, ``b`` along the other two."""
    if axis == 0:
        return m, a, b
    if axis == 1:
        return a, m, b
    return a, b, m


@njit(cache=True)
def hydrostatic_pressure(cell_rho, up_axis, g_up, h_up, cell_p):
    """Discrete hydrostatic pressure of each cell column along the up axis, 0 at the top boundary.

    ``p_top = rho_top g h / 2``; going down ``p_k = p_{k+1} + (rho_k + rho_{k+1}) / 2 g h``, the
    balance the projection holds exactly for a still, horizontally uniform column.

    Args:
        cell_rho: Mixture density, (nx, ny, nz) kg/m^3.
        up_axis: The axis of gravity.
        g_up: Magnitude of gravity, m/s^2 (>= 0).
        h_up: Cell edge along the up axis, m.
        cell_p: Output, Pa.
    """
    nx, ny, nz = cell_rho.shape
    n = cell_rho.shape[up_axis]
    na = ny if up_axis == 0 else nx  # the first of the two axes across the column
    nb = ny if up_axis == 2 else nz  # the second
    for a in range(na):
        for b in range(nb):
            prev_rho = 0.0
            prev_p = 0.0
            for m in range(n - 1, -1, -1):
                i, j, k = _column_cell(m, a, b, up_axis)
                r = cell_rho[i, j, k]
                if m == n - 1:
                    p = 0.5 * r * g_up * h_up
                else:
                    p = prev_p + 0.5 * (r + prev_rho) * g_up * h_up
                cell_p[i, j, k] = p
                prev_rho = r
                prev_p = p


@njit(cache=True)
def cell_centre_velocities(
    face_j0, face_j1, face_j2, face_s0, face_s1, face_s2, cell_alpha, cell_solid, u_liq, u_gas
):
    """Liquid and gas velocities at cell centres from the mixture flux and the slip.

    ``u_g = j + (1 - a) s`` and ``u_l = j - a s`` (so that ``a u_g + (1 - a) u_l = j``), with the
    face values averaged to the centre; 0 in solids.

    Args:
        face_j0, face_j1, face_j2: Mixture volumetric velocity on the faces, m/s.
        face_s0, face_s1, face_s2: Slip velocity on the faces, m/s.
        cell_alpha: Gas fraction, (nx, ny, nz).
        cell_solid: Solid flag, (nx, ny, nz) bool.
        u_liq: Output, (nx, ny, nz, 3) m/s.
        u_gas: Output, (nx, ny, nz, 3) m/s.
    """
    nx, ny, nz = cell_alpha.shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if cell_solid[i, j, k]:
                    for d in range(3):
                        u_liq[i, j, k, d] = 0.0
                        u_gas[i, j, k, d] = 0.0
                    continue
                a = cell_alpha[i, j, k]
                for d in range(3):
                    if d == 0:
                        jc = 0.5 * (face_j0[i, j, k] + face_j0[i + 1, j, k])
                        sc = 0.5 * (face_s0[i, j, k] + face_s0[i + 1, j, k])
                    elif d == 1:
                        jc = 0.5 * (face_j1[i, j, k] + face_j1[i, j + 1, k])
                        sc = 0.5 * (face_s1[i, j, k] + face_s1[i, j + 1, k])
                    else:
                        jc = 0.5 * (face_j2[i, j, k] + face_j2[i, j, k + 1])
                        sc = 0.5 * (face_s2[i, j, k] + face_s2[i, j, k + 1])
                    u_liq[i, j, k, d] = jc - a * sc
                    u_gas[i, j, k, d] = jc + (1.0 - a) * sc


@njit(cache=True)
def dot(a, b):
    """Serial dot product of two (n,) float64 vectors (fixed order: deterministic)."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(cache=True)
def axpy_pair(x, p, r, q, alpha):
    """``x += alpha p`` and ``r -= alpha q`` in place (CG update); returns ``|r|^2``."""
    s = 0.0
    for i in range(x.shape[0]):
        x[i] += alpha * p[i]
        r[i] -= alpha * q[i]
        s += r[i] * r[i]
    return s


@njit(cache=True)
def xpby(z, beta, p):
    """``p = z + beta p`` in place."""
    for i in range(p.shape[0]):
        p[i] = z[i] + beta * p[i]
