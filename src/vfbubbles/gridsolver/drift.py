"""The gas-liquid slip (drift-flux closure): drag balances the net force on the gas.

Per unit gas volume the gas feels ``f = -grad p + rho_g g`` (pressure from the projection, so it
holds buoyancy ``-(rho_m - rho_g) g`` in still liquid and the dynamic pressure gradients of the
flow around obstacles). The slip ``s = u_g - u_l`` is where Schiller-Naumann drag on bubbles of
diameter d balances f: ``(3/4) Cd(Re) rho_l |s| s / d = f``. The phase velocities follow from the
volumetric mixture velocity j: ``u_g = j + (1 - a) s``, ``u_l = j - a s``.
"""

from __future__ import annotations

import numpy as np

from . import kernels as k
from .params import FluidParams


def slip_velocity(
    face_force: list[np.ndarray],
    face_kind: list[np.ndarray],
    fluids: FluidParams,
    face_slip_prev: list[np.ndarray] | None = None,
) -> list[np.ndarray]:
    """Slip velocity on every face (per axis, m/s along +axis; 0 on fixed faces).

    Args:
        face_force: Net force per unit gas volume per axis, N/m^3.
        face_kind: Face kinds per axis, int8.
        fluids: Densities, viscosity and bubble diameter.
        face_slip_prev: The previous slip (start of the Newton iterations), or None.
    """
    out = []
    for a, (f, kind) in enumerate(zip(face_force, face_kind, strict=True)):
        s = np.zeros_like(f) if face_slip_prev is None else face_slip_prev[a].copy()
        k.slip_schiller_naumann(
            f, kind, fluids.bubble_diameter, fluids.liquid_density, fluids.liquid_viscosity, s
        )
        out.append(s)
    return out


def terminal_velocity(fluids: FluidParams, gas_fraction: float = 0.0) -> float:
    """Rise speed (m/s) of the gas relative to the liquid in a still mixture of ``gas_fraction``.

    The buoyancy per unit gas volume is ``(rho_m - rho_g) |g|`` with the mixture density
    ``rho_m`` of that gas fraction.
    """
    rho_m = gas_fraction * fluids.gas_density + (1.0 - gas_fraction) * fluids.liquid_density
    g = float(np.linalg.norm(fluids.gravity))
    return float(
        k.drag_balance_speed(
            (rho_m - fluids.gas_density) * g,
            fluids.bubble_diameter,
            fluids.liquid_density,
            fluids.liquid_viscosity,
        )
    )
