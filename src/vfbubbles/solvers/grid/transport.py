"""Conservative, bounded transport of the gas fraction by the mixture flux and the slip.

``d a / dt + div(a j + a (1 - a) s) = 0``, finite volumes on the cells with the Godunov flux of
``F(a) = a j + a (1 - a) s`` on every face (the exact flux of the local Riemann problem, with the
face's j and s). The scheme is monotone for a Courant number ``dt (|j| + |s|) / h`` up to 1 per
axis (``|F'| <= |j| + |s|``) and keeps the states a = 0 and, with a solenoidal j, a = 1, so the
gas fraction stays in [0, 1]; sums of gas volume change only by the boundary fluxes. At a free
surface it lets the gas out of the liquid and keeps the liquid below it.
"""

from __future__ import annotations

import numpy as np

from vfbubbles.solvers.grid import kernels as k
from vfbubbles.solvers.grid.domain import Domain


def transport_gas_fraction(
    cell_alpha: np.ndarray,
    face_j: list[np.ndarray],
    face_slip: list[np.ndarray],
    domain: Domain,
    dt: float,
) -> tuple[np.ndarray, float, float, float]:
    """One step of gas transport.

    Args:
        cell_alpha: Gas volume fraction, (nx, ny, nz) float64.
        face_j: Mixture volumetric velocity per axis (face arrays), m/s.
        face_slip: Slip velocity per axis, m/s.
        domain: Geometry and boundary values.
        dt: Time step, s.

    Returns:
        (new gas fraction, gas volume in, gas volume out, clipped volume), volumes in m^3.
    """
    out = np.empty_like(cell_alpha)
    vin, vout, clipped = k.transport_gas(
        cell_alpha,
        *face_j,
        *face_slip,
        *domain.face_kind,
        *domain.face_gas,
        *domain.face_back,
        domain.cell_solid,
        domain.h,
        float(dt),
        out,
    )
    return out, float(vin), float(vout), float(clipped)


def stable_dt(
    face_j: list[np.ndarray], face_slip: list[np.ndarray], domain: Domain, cfl: float
) -> float:
    """Largest step (s) with Courant number ``cfl`` for the gas transport (inf when still)."""
    rate = 0.0
    for a in range(3):
        speed = np.abs(face_j[a]) + np.abs(face_slip[a]) + np.abs(domain.face_gas[a])
        rate += float(speed.max()) / float(domain.h[a])
    return float("inf") if rate == 0.0 else cfl / rate
