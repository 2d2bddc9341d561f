"""The gas-liquid slip (drift-flux closure): drag balances the net force on the dispersed phase.

Per unit volume the gas feels ``f_g = -grad p + rho_g g`` and the liquid ``f_l = -grad p + rho_l g``
(pressure from the projection, so ``f_g`` holds the buoyancy ``-(rho_m - rho_g) g`` in still
liquid and the dynamic pressure gradients of the flow around obstacles). In bubbly liquid the
slip ``s = u_g - u_l`` is where Schiller-Naumann drag on bubbles of the bubble diameter balances
``f_g``; in gas-rich cells (above a free surface, spray) it is where the drag on liquid droplets
in the gas balances ``f_l``; in between the two are blended linearly in the gas fraction. The
phase velocities follow from the volumetric mixture velocity j: ``u_g = j + (1 - a) s``,
``u_l = j - a s``.
"""

from __future__ import annotations

import numpy as np

from vfbubbles.solvers.grid import kernels as k
from vfbubbles.solvers.grid.params import FluidParams


def slip_velocity(
    face_grad: list[np.ndarray],
    face_alpha: list[np.ndarray],
    face_kind: list[np.ndarray],
    fluids: FluidParams,
    face_slip_bubble: list[np.ndarray],
    face_slip_droplet: list[np.ndarray],
) -> list[np.ndarray]:
    """Slip velocity on every face (per axis, m/s along +axis; 0 on fixed faces).

    Args:
        face_grad: Pressure gradient normal to the faces per axis, Pa/m.
        face_alpha: Gas fraction at the faces per axis.
        face_kind: Face kinds per axis, int8.
        fluids: Densities, viscosities, diameters, regime fractions and gravity.
        face_slip_bubble: Per axis, the bubble-regime slip: previous values in, new ones out.
        face_slip_droplet: Per axis, the droplet-regime slip: previous values in, new ones out.
    """
    bubble = np.array([fluids.bubble_diameter, fluids.liquid_density, fluids.liquid_viscosity])
    droplet = np.array([fluids.droplet_diameter, fluids.gas_density, fluids.gas_viscosity])
    out = []
    for a in range(3):
        g = fluids.gravity[a]
        s = np.empty_like(face_grad[a])
        k.slip_schiller_naumann(
            -face_grad[a] + fluids.gas_density * g,
            -face_grad[a] + fluids.liquid_density * g,
            face_alpha[a], face_kind[a], bubble, droplet, fluids.bubbly_below,
            fluids.droplets_above, face_slip_bubble[a], face_slip_droplet[a], s,
        )  # fmt: skip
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
