"""Numba kernels of the large bubbles (``geometry.large``): which points a closed mesh encloses.

:func:`points_in_mesh` counts, for every point, the triangles a ray from it crosses (ray parity,
the Jordan curve theorem for a closed surface): odd means inside. The ray leaves along a fixed
direction that no grid-aligned mesh holds edges or faces parallel to (:data:`RAY`), so hits on
an edge or a vertex, where parity counting fails, happen only by exact coincidence. The tests
compare it with a plain-NumPy reference (the same crossings, vectorised) and with the winding
number of analytic shapes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Direction of the parity rays: irrational components, so that the rays of points on a grid
#: (bubble centres, cell centres) pass no edge of a marching-cubes mesh, whose vertices lie on
#: grid lines.
_RAY = np.array([0.8018406, 0.3263672, 0.5005271])
RAY = _RAY / np.linalg.norm(_RAY)


@njit(cache=True)
def _crosses(px, py, pz, dx, dy, dz, a, b, c) -> bool:
    """Whether the ray ``p + t d`` (t > 0) passes through triangle ``a b c`` (Moller-Trumbore)."""
    e1x, e1y, e1z = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    e2x, e2y, e2z = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    hx = dy * e2z - dz * e2y
    hy = dz * e2x - dx * e2z
    hz = dx * e2y - dy * e2x
    det = e1x * hx + e1y * hy + e1z * hz
    if det == 0.0:  # ray parallel to the triangle's plane
        return False
    inv = 1.0 / det
    sx, sy, sz = px - a[0], py - a[1], pz - a[2]
    u = (sx * hx + sy * hy + sz * hz) * inv
    if u < 0.0 or u > 1.0:
        return False
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    if v < 0.0 or u + v > 1.0:
        return False
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    return t > 0.0


@njit(cache=True)
def points_in_mesh(
    points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray, direction: np.ndarray
) -> np.ndarray:
    """Which points a closed triangle mesh encloses, by the parity of ray crossings.

    Args:
        points: Query points, (n, 3) float64, m.
        a, b, c: The triangles' corners, each (k, 3) float64, m (any orientation).
        direction: Unit direction of the rays, (3,) float64 (:data:`RAY`).

    Returns:
        (n,) bool: True where the ray from the point crosses an odd number of triangles.
    """
    n = points.shape[0]
    k = a.shape[0]
    inside = np.zeros(n, np.bool_)
    dx, dy, dz = direction[0], direction[1], direction[2]
    for i in range(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        count = 0
        for j in range(k):
            if _crosses(px, py, pz, dx, dy, dz, a[j], b[j], c[j]):
                count += 1
        inside[i] = count % 2 == 1
    return inside
